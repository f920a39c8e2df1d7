"""The ``fly`` command: a waypoint mission through the reference governor on a plant."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from ccgmpc.cli.app import EXIT_VIOLATION, CacheOrSpecPath, TimeBudget, app, fail, time_budget

if TYPE_CHECKING:
    from ccgmpc.data.design import ReferenceLimits
    from ccgmpc.flight.estimator import EstimatorConfig
    from ccgmpc.flight.loop import FlightLog
    from ccgmpc.flight.reference import ReferencePlan

PLANT_OPTIONS = ("vehicle", "wind", "noise", "delay", "inner")
PREFLIGHT_TICKS = 50
"""Default ticks of the pre-flight hover that initialises the estimate (5 s at Ts = 0.1 s)."""
"""Options handed to the plant factory as text (``PlantContext.options``); plants that
do not use one refuse it."""


def _plant_option(name: str, help_text: str) -> object:
    return typer.Option(f"--{name}", help=f"{help_text} (passed to the plant; not --sim linear).")


@app.command()
def fly(
    file: CacheOrSpecPath,
    mission: Annotated[
        Path, typer.Option("--mission", help="Mission YAML, e.g. configs/missions/square.yaml.")
    ],
    sim: Annotated[
        str, typer.Option("--sim", help="Plant to fly: linear (the design model) or rotorpy.")
    ] = "linear",
    disturbance: Annotated[
        str,
        typer.Option(
            "--disturbance", help="none, random, vertex or worst (d ∈ D; the linear plant)."
        ),
    ] = "none",
    seed: Annotated[int, typer.Option("--seed", help="Seed of the disturbance draws.")] = 0,
    max_ticks: Annotated[
        int | None,
        typer.Option("--max-ticks", help="Stop after this many ticks (default: mission's)."),
    ] = None,
    hold: Annotated[
        int, typer.Option("--hold", help="Ticks to keep flying after the goal is reached.")
    ] = 10,
    every: Annotated[
        int, typer.Option("--every", help="Print every n-th tick in the table (0: no table).")
    ] = 1,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Write the 3-D path, waypoints and regions of attraction."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Directory for ticks.csv and summary.json."),
    ] = None,
    vehicle: Annotated[str | None, _plant_option("vehicle", "Simulated airframe")] = None,
    wind: Annotated[str | None, _plant_option("wind", "Wind model")] = None,
    noise: Annotated[str | None, _plant_option("noise", "Estimate noise")] = None,
    delay: Annotated[str | None, _plant_option("delay", "Estimate delay in ticks, 0 or 1")] = None,
    inner: Annotated[
        str | None, _plant_option("inner", "Inner attitude and thrust loop, on (default) or off")
    ] = None,
    estimate: Annotated[
        str,
        typer.Option(
            "--estimate",
            help="External-acceleration estimate: auto (the build's disturbance.estimate, "
            "none without one), none, or W,DELTA[,GAIN] (m/s², m/s² per tick, low-pass "
            "gain in (0, 1], default 0.3).",
        ),
    ] = "auto",
    preflight: Annotated[
        int,
        typer.Option(
            "--preflight",
            help="Ticks of hover at the start that initialise the estimate before the "
            "mission (0: start from â = 0; ignored without an estimate).",
        ),
    ] = PREFLIGHT_TICKS,
    budget: TimeBudget = None,
) -> None:
    """Fly a waypoint mission: the governor moves the setpoint only where the certificate holds.

    Exit code 1 if a constraint (X, U or the geofence) was violated or the
    certificate was lost (a fallback step), 2 for a refused file or bad input.
    """
    import numpy as np
    from rich.console import Console

    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.flight.governor import ReferenceGovernor, geofence_margin, position_envelope
    from ccgmpc.flight.loop import PLANTS, make_plant, mission_path
    from ccgmpc.flight.mission import MissionError, load_mission
    from ccgmpc.flight.tracking import fly_planned, mission_plan, preflight_planned
    from ccgmpc.plant.disturbance import DISTURBANCES
    from ccgmpc.plant.interface import PlantContext
    from ccgmpc.plant.vehicle import Vehicle
    from ccgmpc.runtime import Controller

    if disturbance not in DISTURBANCES:
        fail(
            ValueError(
                f"--disturbance must be one of {', '.join(DISTURBANCES)}, got {disturbance!r}"
            )
        )
    if sim not in PLANTS:
        fail(ValueError(f"--sim must be one of {', '.join(sorted(PLANTS))}, got {sim!r}"))
    if max_ticks is not None and max_ticks < 1:
        fail(ValueError(f"--max-ticks must be positive, got {max_ticks}"))
    for name, value in (("hold", hold), ("every", every), ("preflight", preflight)):
        if value < 0:
            fail(ValueError(f"--{name} must be non-negative, got {value}"))
    seconds = time_budget(budget)
    try:
        plan = load_mission(mission)
    except MissionError as err:
        fail(err)
    from ccgmpc.cli.design import cache_file

    file = cache_file(file)
    try:
        artifacts = read_artifacts(file)
        controller = Controller.from_artifacts(artifacts, time_budget=seconds, cache_file=file)
        airframe = Vehicle.from_artifacts(artifacts)
        certified = certified_estimate(artifacts)
        estimator = estimator_config(estimate, certified)
        options = dict(zip(PLANT_OPTIONS, (vehicle, wind, noise, delay, inner), strict=True))
        context = PlantContext(
            controller, airframe, disturbance, np.random.default_rng(seed), options
        )
        plant = make_plant(sim, context)
        path = mission_path(plan)
        limits = artifacts.reference
        if limits is None:
            ReferenceGovernor(
                controller, path, plan.max_speed, plan.acceptance_radius, plan.max_acceleration
            )
            reference = None
        else:
            reference = mission_plan(controller, plan, limits)
        fence_margin = geofence_margin(controller, path, *plan.geofence_ned())
    except (CacheError, ValueError) as err:
        fail(err)

    console = Console()
    console.print(f"{controller!r}\n{controller.certificate.summary()}", markup=False)
    console.print(f"backend: {controller.backend_note}", markup=False, soft_wrap=True)
    for claim in controller.certificate.claims:
        if claim.name.startswith("thrust."):
            mark = "PASS" if claim.passed else "FAIL"
            console.print(f"  [{mark}] {claim.statement} ({claim.detail})", markup=False)
    lo, hi = position_envelope(controller)
    fence = "certified" if fence_margin >= 0 else "NOT certified"
    console.print(
        f"geofence {fence}: p = r + e_p with e_p in [{_vec(lo)}, {_vec(hi)}] m (NED; the "
        f"position box is relative to r) keeps {fence_margin:+.3g} m inside the geofence",
        markup=False,
    )
    console.print(estimator_line(estimator, certified), markup=False)
    if reference is not None:
        console.print(reference_line(reference, limits, controller.Ts), markup=False)
    try:
        initial = None
        if estimator is not None and preflight:
            initial = preflight_planned(
                controller, airframe, plan, plant, reference, estimator, preflight
            )
            console.print(
                f"pre-flight hover of {preflight} ticks: â = {_vec(initial)} m/s²", markup=False
            )
        options = dict(
            plant_name=sim, disturbance=disturbance, max_ticks=max_ticks, hold_ticks=hold,
            estimator=estimator, initial_estimate=initial,
        )  # fmt: skip
        log = fly_planned(controller, airframe, plan, plant, reference, **options)
    except ValueError as err:
        fail(err)
    if every:
        console.print(flight_table(log, every))
    for line in flight_summary(log):
        console.print(line, markup=False)
    plant_report = getattr(plant, "flight_report", None)  # rotorpy: true-state figures, mismatch
    extra = plant_report(controller, log, certified) if plant_report is not None else None
    if extra is not None:
        from ccgmpc.sim.rotorpy_plant import plot_traces, report_lines

        for line in report_lines(extra[0]):
            console.print(line, markup=False)
    if plot is not None:
        from ccgmpc.flight.plot import plot_flight

        console.print(f"wrote {plot_flight(controller, plan, log, plot)}", markup=False)
        if extra is not None:
            traces = plot.with_name(f"{plot.stem}-traces{plot.suffix or '.png'}")
            console.print(f"wrote {plot_traces(extra[1], airframe, traces)}", markup=False)
    if out is not None:
        import json

        csv_path, json_path = log.write(out)
        summary = json.loads(json_path.read_text(encoding="utf-8"))
        summary["backend"] = controller.backend_note
        if extra is not None:
            summary["simulator"] = extra[0]
        json_path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        console.print(f"wrote {csv_path} and {json_path}", markup=False)
    if log.constraint_violations or log.violations["fallback"]:
        raise typer.Exit(EXIT_VIOLATION)


def certified_estimate(artifacts: object) -> tuple[float, float, float] | None:
    """(W, δ, λ) of the build's ``disturbance.estimate``: the certified bound and rate and the
    filter gain the spec asks for (the estimator's default without one); None without an
    estimate (none, or a file without it)."""
    from ccgmpc.flight.estimator import DEFAULT_GAIN

    budget = getattr(artifacts, "estimate", None)
    if budget is None:
        return None
    gain = DEFAULT_GAIN if budget.gain is None else float(budget.gain)
    return float(budget.bound), float(budget.rate), gain


def estimator_config(
    text: str, certified: tuple[float, float, float] | None
) -> EstimatorConfig | None:
    """The estimator of ``--estimate``: ``auto`` the build's (None without one), ``none``,
    or ``W,DELTA[,GAIN]``; ValueError in one line otherwise."""
    from ccgmpc.flight.estimator import EstimatorConfig

    if text == "none" or (text == "auto" and certified is None):
        return None
    if text == "auto":
        return EstimatorConfig(*certified)  # type: ignore[misc]
    parts = text.split(",")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        values = []
    if len(values) not in (2, 3):
        raise ValueError(
            f"--estimate must be auto, none or W,DELTA[,GAIN] (two or three numbers), got {text!r}"
        )
    return EstimatorConfig(*values)


def reference_line(plan: ReferencePlan, limits: ReferenceLimits, Ts: float) -> str:
    """The planned reference: its duration and the limits it keeps (the build's)."""
    (v_h, v_v), (a_h, a_v) = limits.speed, limits.acceleration
    return (
        f"reference: planned through the waypoints in {plan.ticks} ticks ({plan.ticks * Ts:.1f} "
        f"s), |v_xy| ≤ {v_h:g}, |v_z| ≤ {v_v:g} m/s, ‖(a_xy/{a_h:.3g}, a_z/{a_v:.3g})‖ ≤ 1 "
        "(m/s²), "
        f"|j| ≤ {limits.jerk:g} m/s³; its jerk is the feed-forward"
    )


def estimator_line(estimator: EstimatorConfig | None, certified: tuple[float, float] | None) -> str:
    """Which estimate the flight runs and whether the build certifies its budget."""
    if estimator is None:
        return "external-acceleration estimate: none (x̄ = [r; 0; 0])"
    cover = (
        "certified by the build"
        if certified is not None
        and estimator.bound <= certified[0]
        and estimator.rate <= certified[1]
        else "NOT certified by the build"
        + ("" if certified is None else f" (its W {certified[0]:g}, δ {certified[1]:g})")
    )
    return (
        f"external-acceleration estimate: |â| ≤ W = {estimator.bound:g} m/s², |Δâ| ≤ "
        f"δ = {estimator.rate:g} m/s² per tick, gain {estimator.gain:g}, x̄ = [r; 0; −â]; {cover}"
    )


def _vec(v: object) -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"  # type: ignore[attr-defined]


def flight_table(log: FlightLog, every: int = 1) -> object:
    """One row per ``every``-th tick (and the last): mode (+ when r advanced), certified
    index m, path position s (m), ‖e_p‖ (m), speed (m/s), thrust T (N), roll/pitch rate
    ‖(p, q)‖ (rad/s), solve time (ms) and the X, U and geofence checks."""
    from rich.table import Table

    table = Table(
        title=f"{log.mission} on {log.plant}, disturbance: {log.disturbance} "
        "(+: setpoint advanced; m: certified index; pq: roll/pitch rate)"
    )
    columns = ("k", "mode", "m", "s", "e_p", "|v|", "T", "pq", "ms")
    for column in (*columns, "X", "U", "fence"):
        table.add_column(column, justify="right")

    def ok(flag: bool) -> str:
        return "yes" if flag else "[red]NO[/red]"

    last = len(log.ticks) - 1
    for r in log.ticks:
        if r.k % every and r.k != last:
            continue
        table.add_row(
            str(r.k), r.mode + ("+" if r.advanced else ""), str(r.certified_index), f"{r.s:.1f}",
            f"{r.error_norm:.2f}", f"{r.speed:.2f}", f"{r.thrust:.1f}", f"{r.roll_pitch_rate:.2f}",
            "-" if r.mode == "lqr" else f"{r.solve_time * 1e3:.1f}",
            ok(r.in_X), ok(r.in_U), ok(r.in_geofence),
        )  # fmt: skip
    return table


def flight_summary(log: FlightLog) -> list[str]:
    """The summary lines: goal, violations, rates and thrust, solve-time percentiles."""
    s = log.summary()
    at = s["goal_reached_at_tick"]
    goal = (
        f"goal reached at tick {at} ({s['goal_reached_at_time']:.1f} s): the final waypoint's "
        "terminal set"
        if at is not None
        else f"goal NOT reached in {s['ticks']} ticks"
    )
    v = s["violations"]
    times = s["solve_time"]
    lines = [
        goal,
        f"path {s['path_length']:.1f} m, setpoint advanced on {s['advances']} ticks; "
        + "modes: "
        + ", ".join(f"{n} {m}" for m, n in s["modes"].items()),
        f"violations: X {v['state']}, U {v['input']}, geofence {v['geofence']}, "
        f"rate > Ω {v['rate']}",
        f"max roll/pitch rate {s['max_roll_pitch_rate']:.3f} rad/s (Ω = {s['rate_limit']:.3f}), "
        f"min thrust {s['min_thrust']:.2f} N",
    ]
    if times["p50"] is not None:
        lines.append(
            "solve time p50 / p90 / p99 / max: "
            + " / ".join(f"{times[k] * 1e3:.2f}" for k in ("p50", "p90", "p99", "max"))
            + " ms"
        )
    return lines
