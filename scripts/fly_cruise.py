"""Fly every bundled mission on rotorpy along the jerk-limited reference and print the figures.

Usage::

    python scripts/fly_cruise.py [--spec configs/phantom4pro-cruise.yaml]
        [--mission configs/missions/square.yaml ...] [--wind none --wind const:3,0,0]
        [--estimate W,DELTA] [--phases] [--json out.json]

For each mission and wind: the build (robust) of the spec, the reference plan through the
mission's waypoints (flight/reference.py, the build's reference limits and the mission's
``max_speed``), the flight (flight/tracking.py) on rotorpy's Phantom with no time budget
(simulated time is not wall time), then, from the simulator's true states and per-tick
peaks: time to goal against the jerk-limited reference time (sim/profile.py, ruckig), the
largest speed per axis against the spec's velocity_max, thrust against Tmax, roll/pitch
rate against Ω, the largest speed on each leg longer than 20 m, whether the goal is held
(every tick of the HOLD after it in F), the violation and fallback counts and the
solve-time percentiles.

``--phases`` also prints, per leg, where the time goes (:func:`leg_phases`): how long the
jerk-limited reference and the plan x̄ each spend accelerating to their top speed on the
leg, cruising at it (within 0.1 %) and braking to rest, and the largest distance between
the vehicle and x̄ on the leg; the flight's own loss is its time to goal less the plan's.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LONG_LEG = 20.0
"""m: legs longer than this must reach the mission's max_speed."""
PREFLIGHT = 50
"""Ticks of the pre-flight hover that initialise the estimate."""
HOLD = 20
"""Ticks flown after the goal; the goal is held if every one of them is an LQR step (e ∈ F)."""
CRUISE = 1e-3
"""A profile cruises while its speed along the leg is within this fraction of its top speed."""
SAMPLE = 1e-3
"""s: the step at which the jerk-limited profile is sampled to find its phases."""


def _phases(speed: np.ndarray, dt: float) -> tuple[float, float, float]:
    """(accelerating, cruising, braking) durations of a rest-to-rest speed profile sampled
    every ``dt``: cruising from the first to the last sample within CRUISE of the top."""
    top = np.flatnonzero(speed >= (1 - CRUISE) * speed.max())
    return top[0] * dt, (top[-1] - top[0]) * dt, (len(speed) - 1 - top[-1]) * dt


def leg_phases(
    plan: Any, points: np.ndarray, true_states: np.ndarray, vehicle: Any,
    velocity_max: np.ndarray, speed: float, Ts: float,
) -> list[dict[str, Any]]:  # fmt: skip
    """Per leg of ``points`` (the plan's waypoints, NED): the phases (:func:`_phases`) of the
    time-optimal jerk-limited rest-to-rest profile (ruckig, the limits of
    :func:`ccgmpc.sim.profile.leg_limits`) and of the plan x̄ along the leg, each profile's
    top speed, and the largest ‖p − p̄‖ of the flight over the leg's ticks."""
    import ruckig

    from ccgmpc.sim.profile import leg_limits

    out = []
    for i, (k0, k1) in enumerate(zip((0, *plan.leg_ends[:-1]), plan.leg_ends, strict=True)):
        delta = points[i + 1] - points[i]
        length = float(np.linalg.norm(delta))
        limits = leg_limits(delta, vehicle, velocity_max, speed)
        inp = ruckig.InputParameter(1)
        inp.current_position, inp.target_position = [0.0], [length]
        inp.current_velocity = inp.current_acceleration = [0.0]
        inp.target_velocity = inp.target_acceleration = [0.0]
        inp.max_velocity, inp.max_acceleration = [limits.speed], [limits.acceleration]
        inp.max_jerk = [limits.jerk]
        profile = ruckig.Trajectory(1)
        ruckig.Ruckig(1).calculate(inp, profile)
        times = np.linspace(0.0, profile.duration, int(np.ceil(profile.duration / SAMPLE)) + 1)
        ref_speed = np.array([profile.at_time(t)[1][0] for t in times])
        along = plan.states[k0 : k1 + 1, 3:6] @ (delta / length)
        n = min(k1 + 1, len(true_states))
        gap = np.linalg.norm(true_states[k0:n, :3] - plan.states[k0:n, :3], axis=1)
        out.append({
            "leg": i + 1,
            "length": round(length, 2),
            "reference": [round(v, 2) for v in _phases(ref_speed, times[1] - times[0])]
            + [round(profile.duration, 2)],
            "reference_top_speed": round(float(ref_speed.max()), 3),
            "plan": [round(v, 2) for v in _phases(along, Ts)] + [round((k1 - k0) * Ts, 2)],
            "plan_top_speed": round(float(along.max()), 3),
            "max_tracking_distance": round(float(gap.max()), 3),
        })  # fmt: skip
    return out


def phase_table(figures: dict[str, Any]) -> str:
    """The ``phases`` of one flight as a Markdown table, seconds (reference / plan)."""
    rows = [
        f"{figures['mission']} (wind {figures['wind']}): time to goal "
        f"{figures['time_to_goal']} s, plan {figures['plan_time']} s, jerk-limited reference "
        f"{figures['reference_time']} s\n",
        "| leg | m | accelerating | cruising | braking | leg | top speed (m/s) | max ‖p − p̄‖ |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for leg in figures["phases"]:
        ref, plan = leg["reference"], leg["plan"]
        cells = " | ".join(f"{r:.2f} / {p:.1f}" for r, p in zip(ref, plan, strict=True))
        rows.append(
            f"| {leg['leg']} | {leg['length']:g} | {cells} | {leg['reference_top_speed']:.2f} / "
            f"{leg['plan_top_speed']:.2f} | {leg['max_tracking_distance']:.3f} |"
        )
    return "\n".join(rows)


def fly_one(
    spec: Path, mission_file: Path, wind: str, estimate: str = "none", seed: int = 0
) -> dict[str, Any]:
    """The figures of one flight (module docstring); ``estimate`` ``W,δ`` runs the
    external-acceleration estimate after a pre-flight hover of PREFLIGHT ticks (the build
    certifies it only if its spec has that ``disturbance.estimate``)."""
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.flight.estimator import EstimatorConfig
    from ccgmpc.flight.loop import make_plant, mission_path
    from ccgmpc.flight.mission import load_mission
    from ccgmpc.flight.tracking import fly_reference, mission_plan, preflight_reference_estimate
    from ccgmpc.offline.pipeline import build
    from ccgmpc.plant.interface import PlantContext
    from ccgmpc.plant.vehicle import Vehicle
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.profile import jerk_limited_time

    cache = build(spec, "robust", ROOT / "cache").path
    artifacts = read_artifacts(cache)
    if artifacts.reference is None:
        raise SystemExit(f"{spec}: the build has no reference section")
    controller = Controller.from_artifacts(artifacts, time_budget=math.inf, cache_file=cache)
    vehicle = Vehicle.from_artifacts(artifacts)
    mission = load_mission(mission_file)
    plan = mission_plan(controller, mission, artifacts.reference)
    options = {"wind": None if wind == "none" else wind}
    context = PlantContext(controller, vehicle, "none", np.random.default_rng(seed), options)
    plant = make_plant("rotorpy", context)
    estimator, initial = None, None
    if estimate != "none":
        estimator = EstimatorConfig(*(float(v) for v in estimate.split(",")))
        initial = preflight_reference_estimate(
            controller, vehicle, mission, plant, estimator, PREFLIGHT
        )
    log = fly_reference(
        controller, vehicle, mission, plant, plan, plant_name="rotorpy", hold_ticks=HOLD,
        estimator=estimator, initial_estimate=initial,
    )  # fmt: skip
    tel = plant.telemetry()  # type: ignore[attr-defined]
    path = mission.path_ned()
    velocity_max = _velocity_max(spec)
    speed = mission.max_speed or float(velocity_max.max())
    reference_time = jerk_limited_time(path[0], path[1:], vehicle, velocity_max, speed)
    goal = log.goal_reached_at
    v = tel.true_states[:, 3:6]
    points = mission_path(mission).points  # the plan's legs (a start on w₀ is no leg)
    legs = []
    for i, (k0, k1) in enumerate(zip((0, *plan.leg_ends[:-1]), plan.leg_ends, strict=True)):
        length = float(np.linalg.norm(points[i + 1] - points[i]))
        if length > LONG_LEG:
            legs.append(
                (round(length, 2), round(float(np.linalg.norm(v[k0 : k1 + 1], axis=1).max()), 3))
            )
    return {
        "mission": mission.name,
        "wind": wind,
        "estimate": estimate,
        "estimate_certified": artifacts.estimate is not None,
        "plan_time": round(plan.ticks * controller.Ts, 2),
        "time_to_goal": None if goal is None else round(goal * controller.Ts, 2),
        "reference_time": round(reference_time, 2),
        "ratio": None if goal is None else round(goal * controller.Ts / reference_time, 3),
        "goal_held": goal is not None
        and log.ticks[-1].k >= goal + HOLD
        and all(t.mode == "lqr" for t in log.ticks[goal:]),
        "max_velocity": np.abs(v).max(axis=0).round(3).tolist(),
        "velocity_max": velocity_max.tolist(),
        "max_thrust": round(float(tel.thrust.max()), 3),
        "thrust_limit": vehicle.max_thrust,
        "max_rate": round(float(tel.rates.max()), 3),
        "rate_limit": round(vehicle.max_rate, 3),
        "long_legs": legs,
        "phases": leg_phases(
            plan, points, tel.true_states, vehicle, velocity_max, speed, controller.Ts
        ),
        "violations": log.violations,
        "modes": log.summary()["modes"],
        "solve_ms": {
            k: None if t is None else round(t * 1e3, 3)
            for k, t in log.solve_time_percentiles().items()
        },
    }


def _velocity_max(spec: Path) -> np.ndarray:
    from ccgmpc.design.spec import load_spec

    vehicle = load_spec(spec).vehicle
    assert vehicle is not None
    return np.asarray(vehicle.velocity_max, dtype=float)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", type=Path, default=ROOT / "configs/phantom4pro-cruise.yaml")
    parser.add_argument("--mission", type=Path, action="append")
    parser.add_argument("--wind", action="append")
    parser.add_argument("--estimate", default="none", help="none or W,DELTA")
    parser.add_argument("--phases", action="store_true", help="print where the time goes")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    missions = args.mission or sorted((ROOT / "configs/missions").glob("*.yaml"))
    winds = args.wind or ["none", "const:3,0,0"]
    results = []
    for mission in missions:
        for wind in winds:
            figures = fly_one(args.spec, mission, wind, args.estimate)
            results.append(figures)
            print(json.dumps(figures))
            if args.phases:
                print(phase_table(figures))
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
