"""The simulation commands: ``run`` and ``montecarlo``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ccgmpc.cli.app import EXIT_VIOLATION, CacheOrSpecPath, TimeBudget, app, fail, time_budget
from ccgmpc.cli.design import cache_file
from ccgmpc.cli.render import campaign_table, plot_run, run_summary, run_table

EXIT_INTERRUPTED = 130


@app.command()
def run(
    file: CacheOrSpecPath,
    x0: Annotated[
        str | None, typer.Option("--x0", help='Start state as a comma list, e.g. "1,0,0,...".')
    ] = None,
    start: Annotated[
        str,
        typer.Option(
            "--start",
            help="Start when --x0 is not given: boundary, interior (of the region of "
            "attraction), terminal, or outside (the boundary point pushed 5 % outwards).",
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
    budget: TimeBudget = None,
) -> None:
    """Simulate the closed loop x⁺ = A x + B u + d with the compiled controller.

    Exit code 1 if a constraint was violated (or a strict run stopped), 2 for a
    refused file or bad input.
    """
    import numpy as np
    from rich.console import Console

    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.plant.disturbance import DISTURBANCES
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import STARTS, simulate, start_state

    if start not in STARTS:
        fail(ValueError(f"--start must be one of {', '.join(STARTS)}, got {start!r}"))
    if disturbance not in DISTURBANCES:
        fail(
            ValueError(
                f"--disturbance must be one of {', '.join(DISTURBANCES)}, got {disturbance!r}"
            )
        )
    if steps is not None and steps < 0:
        fail(ValueError(f"--steps must be non-negative, got {steps}"))
    seconds = time_budget(budget)
    file = cache_file(file)
    try:
        controller = Controller.load(file, strict=strict, time_budget=seconds)
    except (CacheError, ValueError) as err:
        fail(err)
    if x0 is None:
        state = start_state(controller, start, seed)  # type: ignore[arg-type]
    else:
        try:
            state = np.array([float(v) for v in x0.split(",")])
        except ValueError:
            fail(ValueError(f"--x0 must be a comma list of numbers, got {x0!r}"))
        if state.shape != (controller.n_x,) or not np.isfinite(state).all():
            fail(ValueError(f"--x0 must have {controller.n_x} finite entries, got {state.size}"))
    n_steps = controller.n_horizons * controller.N + 10 if steps is None else steps

    console = Console()
    console.print(f"{controller!r}\n{controller.certificate.summary()}")
    console.print(f"backend: {controller.backend_note}", markup=False, soft_wrap=True)
    if not controller.handover.lqr_allowed:
        console.print(f"MPC only, no LQR handover: {controller.handover.reason}")
    try:
        traj = simulate(controller, state, n_steps, disturbance, seed)  # type: ignore[arg-type]
    except RuntimeError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(EXIT_VIOLATION) from None
    console.print(run_table(traj))
    for line in run_summary(traj):
        console.print(line)
    if plot is not None:
        console.print(f"wrote {plot_run(controller, traj, plot)}")
    if traj.violations:
        raise typer.Exit(EXIT_VIOLATION)


@app.command()
def montecarlo(
    file: CacheOrSpecPath,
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
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Continue the campaign in --out: same settings (checked), finished runs kept.",
        ),
    ] = False,
) -> None:
    """Run a Monte Carlo campaign of closed-loop runs and summarise it.

    Appends one row per run to OUT/runs.csv as the run finishes and writes the
    summary to OUT/summary.json at the end, or when interrupted (Ctrl-C keeps
    the finished runs; --resume continues).  Exit code 0 when the campaign
    completes, whatever its outcome (the table and the files report it); 2 for
    a refused file or bad input; 130 when interrupted.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from ccgmpc.sim.montecarlo import RUNS_CSV, SUMMARY_JSON, run_campaign

    file = cache_file(file)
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
                out=out, resume=resume,
            )  # fmt: skip
        except ValueError as err:
            fail(err)
        except KeyboardInterrupt:
            typer.echo(
                f"interrupted: the finished runs are in {out / RUNS_CSV}; continue with "
                "the same command and --resume",
                err=True,
            )
            raise typer.Exit(EXIT_INTERRUPTED) from None
    console.print(campaign_table(campaign))
    console.print(f"wrote {out / RUNS_CSV} and {out / SUMMARY_JSON}")
