"""The commands sets, build, info, run and montecarlo.

Each command imports what it needs inside its body, so ``ccgmpc --help`` stays
fast and no command pays for cvxpy unless it uses it.  A command reports a bad
spec as ``error: <one line>`` on stderr with exit code 2 (see :func:`_load`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, NoReturn

import typer

from ccgmpc.cli.app import EXIT_BAD_INPUT, SpecPath, app

if TYPE_CHECKING:
    import numpy as np
    from rich.console import Console

    from ccgmpc.design.model import Model
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import Trajectory
    from ccgmpc.sim.montecarlo import Campaign


def _load(spec_path: Path) -> Model:
    """Load and build the model of ``spec_path``; a bad spec exits with code 2."""
    from ccgmpc.design.model import build_model
    from ccgmpc.design.spec import SpecError, load_spec

    try:
        return build_model(load_spec(spec_path))
    except SpecError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None


@app.command()
def sets(
    spec: SpecPath,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Write the projections of X, U, D to this PNG.")
    ] = None,
) -> None:
    """Show the admissible sets X, U, D (eq. 4.4–4.11), A, B and the LQR gain K."""
    from rich.console import Console

    model = _load(spec)
    console = Console()
    console.print(_sets_table(model))
    console.print(_matrix_table("A (x⁺ = A x + B u + d)", model.A, model.state_labels))
    console.print(_matrix_table("B", model.B, model.input_labels, model.state_labels))
    console.print(
        _matrix_table(
            f"K (LQR u = −K x, A_cl = A − B K, ρ(A_cl) = {model.spectral_radius():.4f})",
            model.K,
            model.state_labels,
            model.input_labels,
        )
    )
    if plot is not None:
        from ccgmpc.plotting import figure_sets

        console.print(f"wrote {figure_sets(model, plot)}")


def _sets_table(model: Model) -> object:
    from rich.table import Table

    table = Table(
        title=f"{model.name}: sets (Ts = {model.Ts} s, N = {model.N}, "
        f"n_horizons = {model.n_horizons})"
    )
    for column in ("set", "dim", "generators", "constraints", "blocks", "interval hull"):
        table.add_column(column)
    x, u = model.state_labels, model.input_labels
    rows = [("X", model.X, x), ("U", model.U, u), ("D", model.D, x)]
    if model.terminal is not None:
        rows.append(("terminal", model.terminal, x))
    for set_name, Z, labels in rows:
        lo, hi = Z.interval_hull()
        hull = "\n".join(
            f"{name}: [{a + 0.0:.4g}, {b + 0.0:.4g}]"
            for name, a, b in zip(labels, lo, hi, strict=True)
        )
        blocks = ", ".join(f"{k}:{d}" for k, d in Z.cones) or "none"
        table.add_row(set_name, str(Z.dim), str(Z.n_generators), str(Z.n_constraints), blocks, hull)
    return table


def _matrix_table(
    title: str,
    M: np.ndarray,
    columns: tuple[str, ...],
    rows: tuple[str, ...] | None = None,
) -> object:
    from rich.table import Table

    table = Table(title=title)
    table.add_column("")
    for c in columns:
        table.add_column(c, justify="right")
    for label, row in zip(rows or columns, M, strict=True):
        table.add_row(label, *(f"{v:.4g}" for v in row))
    return table


# ---------------------------------------------------------------------- run
EXIT_VIOLATION = 1


@app.command()
def run(
    file: Annotated[
        Path,
        typer.Argument(
            help="Cache file written by `ccgmpc build` (.h5), or a YAML spec: its robust "
            "build is taken from cache/ (built first if missing)."
        ),
    ],
    x0: Annotated[
        str | None, typer.Option("--x0", help='Start state as a comma list, e.g. "1,0,0,...".')
    ] = None,
    start: Annotated[
        str,
        typer.Option(
            "--start",
            help="Start when --x0 is not given: boundary, interior (of the region of "
            "attraction) or terminal.",
        ),
    ] = "boundary",
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of the start and disturbance draws.")
    ] = 0,
    disturbance: Annotated[
        str, typer.Option("--disturbance", help="none, random, vertex or worst (d ∈ D).")
    ] = "none",
    steps: Annotated[
        int | None, typer.Option("--steps", help="Ticks to simulate (default n_horizons·N + 10).")
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Write the sequence projections and the trajectory here."),
    ] = None,
    strict: Annotated[
        bool, typer.Option("--strict", help="Stop at the first tick no problem solves.")
    ] = False,
) -> None:
    """Simulate the closed loop x⁺ = A x + B u + d with the compiled controller.

    Exit code 1 if a constraint was violated (or a strict run stopped), 2 for a
    refused file or bad input.
    """
    import numpy as np
    from rich.console import Console

    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import DISTURBANCES, STARTS, simulate, start_state

    def refuse(message: str) -> typer.Exit:
        typer.echo(f"error: {message}", err=True)
        return typer.Exit(EXIT_BAD_INPUT)

    if start not in STARTS:
        raise refuse(f"--start must be one of {', '.join(STARTS)}, got {start!r}")
    if disturbance not in DISTURBANCES:
        raise refuse(f"--disturbance must be one of {', '.join(DISTURBANCES)}, got {disturbance!r}")
    if steps is not None and steps < 0:
        raise refuse(f"--steps must be non-negative, got {steps}")
    if file.suffix in (".yaml", ".yml"):
        file = _cached_build(file)
    try:
        controller = Controller.load(file, strict=strict)
    except (CacheError, ValueError) as err:
        raise refuse(str(err)) from None
    if x0 is None:
        state = start_state(controller, start, seed)  # type: ignore[arg-type]
    else:
        try:
            state = np.array([float(v) for v in x0.split(",")])
        except ValueError:
            raise refuse(f"--x0 must be a comma list of numbers, got {x0!r}") from None
        if state.shape != (controller.n_x,) or not np.isfinite(state).all():
            raise refuse(f"--x0 must have {controller.n_x} finite entries, got {state.size}")
    n_steps = controller.n_horizons * controller.N + 10 if steps is None else steps

    console = Console()
    console.print(f"{controller!r}\n{controller.certificate.summary()}")
    if not controller.handover.lqr_allowed:
        console.print(f"MPC only, no LQR handover: {controller.handover.reason}")
    try:
        traj = simulate(controller, state, n_steps, disturbance, seed)  # type: ignore[arg-type]
    except RuntimeError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(EXIT_VIOLATION) from None
    console.print(_run_table(traj))
    for line in _run_summary(traj):
        console.print(line)
    if plot is not None:
        console.print(f"wrote {_plot_run(controller, traj, plot)}")
    if traj.violations:
        raise typer.Exit(EXIT_VIOLATION)


def _run_table(traj: Trajectory) -> object:
    from rich.table import Table

    table = Table(title=f"closed loop, disturbance: {traj.disturbance}")
    for column in ("k", "mode", "index", "‖u‖", "solve ms", "in X", "in U"):
        table.add_column(column, justify="right")
    for r in traj.records:
        table.add_row(
            str(r.k), r.mode, "-" if r.index is None else str(r.index), f"{r.u_norm:.3f}",
            "-" if r.mode == "lqr" else f"{r.solve_time * 1e3:.2f}",
            "yes" if r.in_X else "[red]NO[/red]", "yes" if r.in_U else "[red]NO[/red]",
        )  # fmt: skip
    return table


def _run_summary(traj: Trajectory) -> list[str]:
    import numpy as np

    at = traj.reached_terminal_at
    times = traj.solve_times * 1e3
    lines = [
        "reached the terminal set at tick " + (str(at) if at is not None else "— never"),
        f"constraint violations: {traj.violations}",
        f"infeasible (fallback) ticks: {traj.infeasible_ticks}",
    ]
    if times.size:
        lines.append(f"solve time: max {times.max():.2f} ms, median {np.median(times):.2f} ms")
    return lines


def _plot_run(controller: Controller, traj: Trajectory, path: Path) -> Path:
    """Sequence projections S_J, S_{J−N}, …, S_0 with the trajectory (thesis Fig. 5.11/5.13)."""
    from matplotlib.figure import Figure

    from ccgmpc.plotting import plot_projection, plot_trajectories

    c = controller
    groups = [idx[:2] for idx in (c.groups.get("position"), c.groups.get("velocity")) if idx]
    panels = groups or [(0, 1)]
    fig = Figure(figsize=(5.2 * len(panels), 4.6), layout="constrained")
    fig.suptitle(f"{c.name}: {c.mode} sequence and closed loop ({traj.disturbance})")
    shown = sorted({*range(c.sequence_length, -1, -c.N), 0}, reverse=True)
    for k, dims in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        names = (c.state_labels[dims[0]], c.state_labels[dims[1]])
        sets = [(c.sequence[j], f"S_{j}" if c.mode == "robust" else f"X_{j}") for j in shown]
        plot_projection(ax, sets, dims, n_dirs=120, axis_labels=names)
        plot_trajectories(ax, traj.states, dims, label="trajectory", color="k", axis_labels=names)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


# ---------------------------------------------------------------------- montecarlo
@app.command()
def montecarlo(
    file: Annotated[
        Path,
        typer.Argument(
            help="Cache file written by `ccgmpc build` (.h5), or a YAML spec: its robust "
            "build is taken from cache/ (built first if missing)."
        ),
    ],
    runs: Annotated[int, typer.Option("--runs", help="Closed-loop runs.")] = 100,
    seed: Annotated[
        int,
        typer.Option(
            "--seed",
            help="Campaign seed; run i draws from item i of SeedSequence(seed).spawn(runs).",
        ),
    ] = 0,
    start: Annotated[
        str,
        typer.Option(
            "--start",
            help="boundary (support point of the region of attraction in a random direction), "
            "interior, terminal, or outside (that support point pushed 5 % outwards: no "
            "guarantee, fallback ticks expected).",
        ),
    ] = "boundary",
    disturbance: Annotated[
        str, typer.Option("--disturbance", help="none, random, vertex or worst (d ∈ D).")
    ] = "random",
    steps: Annotated[int, typer.Option("--steps", help="Ticks per run.")] = 40,
    workers: Annotated[
        int | None,
        typer.Option("--workers", help="Worker processes (default: all cores)."),
    ] = None,
    executor: Annotated[
        str,
        typer.Option(
            "--executor",
            help="local (process pool) or dask (needs the optional extra: distributed).",
        ),
    ] = "local",
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Address of a running Dask scheduler, e.g. tcp://scheduler-host:8786 (with "
            "--executor dask; default: a local cluster of --workers processes).",
        ),
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", help="Directory for runs.csv and summary.json.")
    ] = Path("montecarlo"),
) -> None:
    """Run a Monte Carlo campaign of closed-loop runs and summarise it.

    Writes one row per run to OUT/runs.csv and the summary to OUT/summary.json.
    Exit code 0 when the campaign completes, whatever its outcome (the table and
    the files report it); 2 for a refused file or bad input.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from ccgmpc.sim.montecarlo import run_campaign

    if file.suffix in (".yaml", ".yml"):
        file = _cached_build(file)
    console = Console()
    with Progress(
        "[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
        TimeRemainingColumn(), console=console,
    ) as bar:  # fmt: skip
        task = bar.add_task(f"{start} starts, {disturbance} disturbance", total=runs)
        try:
            campaign = run_campaign(
                file, runs, seed, start, disturbance, steps, workers, executor, scheduler,  # type: ignore[arg-type]
                progress=lambda done, total: bar.update(task, completed=done),
            )  # fmt: skip
        except ValueError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
    console.print(_campaign_table(campaign))
    csv_path, json_path = campaign.write(out)
    console.print(f"wrote {csv_path} and {json_path}")


def _campaign_table(campaign: Campaign) -> object:
    from rich.table import Table

    s, cfg = campaign.summary, campaign.settings

    def ms(value: float | None) -> str:
        return "-" if value is None else f"{value * 1e3:.2f} ms"

    def ticks(n_runs: int, n_ticks: int) -> str:
        return f"{n_runs} runs, {n_ticks} ticks"

    where = cfg.scheduler or f"{cfg.executor}, {cfg.workers} workers"
    table = Table(
        title=f"{cfg.runs} runs, {cfg.start} starts, {cfg.disturbance} disturbance, "
        f"{cfg.steps} steps ({where}, "
        f"{campaign.wall_time:.1f} s, {s.runs / campaign.wall_time:.2f} runs/s)"
    )
    table.add_column("metric")
    table.add_column("value", justify="right")
    median = "-" if s.ticks_to_reach_median is None else f"{s.ticks_to_reach_median:g}"
    longest = "-" if s.ticks_to_reach_max is None else str(s.ticks_to_reach_max)
    rows = [
        ("runs", str(s.runs)),
        ("reached terminal set", f"{s.reached} ({100 * s.reached / s.runs:.1f} %)"),
        ("infeasible (first choice not solved)", ticks(s.runs_infeasible, s.infeasible_ticks)),
        ("constraint violations", ticks(s.runs_violating, s.violations)),
        ("fallback ticks", ticks(s.runs_fallback, s.fallback_ticks)),
        ("ticks to reach (median / max)", f"{median} / {longest}"),
        ("solve time p50 / p99", f"{ms(s.solve_time_p50)} / {ms(s.solve_time_p99)}"),
    ]
    for row in rows:
        table.add_row(*row)
    return table


# ---------------------------------------------------------------------- build / info
def _fail(err: Exception) -> NoReturn:
    """Report ``err`` as one ``error: ...`` line on stderr and exit with code 2."""
    typer.echo(f"error: {' '.join(str(err).split())}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


@app.command()
def build(
    spec: SpecPath,
    mode: Annotated[
        Literal["robust", "thesis"],
        typer.Option(help="robust: guarantees under D; thesis: the thesis' nominal sets."),
    ] = "robust",
    cache_dir: Annotated[Path, typer.Option(help="Directory of the HDF5 cache files.")] = Path(
        "cache"
    ),
    force: Annotated[bool, typer.Option(help="Rebuild even if the cache file exists.")] = False,
) -> None:
    """Compute the sets, the certificate and the compiled MPC problems into one HDF5 file.

    The file is cache/<name>-<hash>.h5, keyed by the spec text, the mode, the
    schema and the package version; its path is printed on the last line.
    """
    from rich.console import Console

    from ccgmpc.build.pipeline import BuildError
    from ccgmpc.build.pipeline import build as run_build
    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.design.designer import NoRobustDesign
    from ccgmpc.design.spec import SpecError
    from ccgmpc.runtime.cache import summary

    console = Console()
    with console.status("build") as status:

        def progress(stage: str, seconds: float | None) -> None:
            if seconds is None:
                status.update(f"{stage} …")
            else:
                console.print(f"[green]✓[/green] {stage:<8} {seconds:9.3f} s")

        try:
            report = run_build(spec, mode, cache_dir, force, progress)
        except (SpecError, BuildError, CacheError, NoRobustDesign) as err:
            _fail(err)
    if report.cache_hit:
        console.print(f"cache hit: {report.path} matches the spec, mode and version")
    elif report.rebuilt_because:
        console.print(f"rebuilt ({report.rebuilt_because})", markup=False, highlight=False)
    _print_summary(console, summary(report.artifacts))
    typer.echo(str(report.path))


def _cached_build(spec: Path) -> Path:
    """The robust cache file of ``spec`` in cache/, building it if missing."""
    from ccgmpc.build.pipeline import BuildError
    from ccgmpc.build.pipeline import build as run_build
    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.design.designer import NoRobustDesign
    from ccgmpc.design.spec import SpecError

    try:
        report = run_build(spec, "robust", Path("cache"), False)
    except (SpecError, BuildError, CacheError, NoRobustDesign) as err:
        _fail(err)
    typer.echo(f"{'cache hit' if report.cache_hit else 'built'}: {report.path}")
    return report.path


@app.command()
def info(
    file: Annotated[Path, typer.Argument(help="A cache file written by `ccgmpc build`.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Show what a cache file holds: sets, certificate, problem sizes and build times."""
    import json

    from rich.console import Console

    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.runtime.cache import read_artifacts, summary

    try:
        facts = summary(read_artifacts(file))
    except CacheError as err:
        _fail(err)
    if as_json:
        typer.echo(json.dumps({**facts, "path": str(file)}, indent=2, ensure_ascii=False))
        return
    _print_summary(Console(), facts)
    typer.echo(str(file))


def _print_summary(console: Console, facts: dict[str, Any]) -> None:
    """Render :func:`ccgmpc.runtime.cache.summary`: model, sets, certificate, problems, times."""
    from rich.table import Table

    console.print(
        f"{facts['name']} ({facts['mode']} mode): n_x = {facts['n_x']}, n_u = {facts['n_u']}, "
        f"N = {facts['N']}, n_horizons = {facts['n_horizons']}, Ts = {facts['Ts']} s, "
        f"terminal set: {facts['terminal_method']}",
        markup=False,
        soft_wrap=True,
    )
    sets = Table(title="sets")
    for column in ("set", "dim", "generators", "constraints", "blocks"):
        sets.add_column(column)
    for row in facts["sets"]:
        sets.add_row(*(str(row[c]) for c in ("set", "dim", "generators", "constraints", "blocks")))
    console.print(sets)
    for line in facts["certificate"]:
        console.print(line, markup=False, highlight=False, soft_wrap=True)
    handover = facts["handover"]
    console.print(
        f"LQR handover: {'allowed' if handover['lqr_allowed'] else 'disabled'} "
        f"({handover['reason']})",
        markup=False,
    )
    problems = Table(title="compiled problems (Clarabel form)")
    for column in ("index", "variables", "rows", "cones", "of which SOC"):
        problems.add_column(column, justify="right")
    for p in facts["problems"]:
        problems.add_row(
            f"{p['role']} {p['index']}", str(p["variables"]), str(p["rows"]), str(p["cones"]),
            str(p["soc"]),
        )  # fmt: skip
    console.print(problems)
    times = Table(title="build time")
    times.add_column("stage")
    times.add_column("seconds", justify="right")
    for stage, seconds in facts["timings"].items():
        times.add_row(stage, f"{seconds:.3f}")
    for stage, seconds in facts["design_timings"].items():
        times.add_row(f"  design: {stage}", f"{seconds:.3f}")
    console.print(times)
