"""Rich tables and summaries the commands print, and the run figure."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    from rich.console import Console

    from ccgmpc.design.model import Model
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import Trajectory
    from ccgmpc.sim.montecarlo import Campaign


def sets_table(model: Model) -> object:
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


def matrix_table(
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


def run_table(traj: Trajectory) -> object:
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


def run_summary(traj: Trajectory) -> list[str]:
    import numpy as np

    at = traj.reached_terminal_at
    times = traj.solve_times * 1e3
    lines = [
        "reached the terminal set at tick " + (str(at) if at is not None else "— never"),
        f"constraint violations: {traj.violations}",
        f"fallback ticks (no problem solved): {traj.fallback_ticks}",
        f"first choice missed (ladder or fallback): {traj.first_choice_missed_ticks}",
    ]
    if times.size:
        lines.append(f"solve time: max {times.max():.2f} ms, median {np.median(times):.2f} ms")
    return lines


def plot_run(controller: Controller, traj: Trajectory, path: Path) -> Path:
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


def campaign_table(campaign: Campaign) -> object:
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
        (
            "first choice missed (ladder or fallback)",
            ticks(s.runs_first_choice_missed, s.first_choice_missed_ticks),
        ),
        ("constraint violations", ticks(s.runs_violating, s.violations)),
        ("fallback ticks", ticks(s.runs_fallback, s.fallback_ticks)),
        ("ticks to reach (median / max)", f"{median} / {longest}"),
        ("solve time p50 / p99", f"{ms(s.solve_time_p50)} / {ms(s.solve_time_p99)}"),
    ]
    for row in rows:
        table.add_row(*row)
    return table


def handover_line(handover: dict[str, Any]) -> str:
    """One line on the LQR handover: off, on with its certified tolerance τ_c, or allowed by
    the certificate with no τ_c the runtime can certify (every tick then an MPC tick)."""
    if not handover["lqr_allowed"]:
        return f"LQR handover: disabled ({handover['reason']})"
    tau = handover["tolerance"]
    if tau is None:
        return (
            f"LQR handover: allowed ({handover['reason']}), but no handover tolerance τ_c "
            "can be certified at this terminal set (its invariance margin is below the LQR "
            "step's rounding): the MPC keeps every tick"
        )
    return f"LQR handover: allowed ({handover['reason']}), certified tolerance τ_c = {tau:.3g}"


def print_summary(console: Console, facts: dict[str, Any]) -> None:
    """Render :func:`ccgmpc.data.reader.summary`: model, sets, certificate, problems, times."""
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
    console.print(handover_line(facts["handover"]), markup=False)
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
