"""Fly every bundled mission on rotorpy along the jerk-limited reference and print the figures.

Usage::

    python scripts/fly_cruise.py [--spec configs/phantom4pro-cruise.yaml]
        [--mission configs/missions/square.yaml ...] [--wind none --wind const:3,0,0]
        [--estimate W,DELTA] [--json out.json]

For each mission and wind: the build (robust) of the spec, the reference plan through the
mission's waypoints (flight/reference.py, the build's reference limits and the mission's
``max_speed``), the flight (flight/tracking.py) on rotorpy's Phantom with no time budget
(simulated time is not wall time), then, from the simulator's true states and per-tick
peaks: time to goal against the jerk-limited reference time (sim/profile.py, ruckig), the
largest speed per axis against the spec's velocity_max, thrust against Tmax, roll/pitch
rate against Ω, the largest speed on each leg longer than 20 m, whether the goal is held
(every tick of the HOLD after it in F), the violation and fallback counts and the
solve-time percentiles.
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


def fly_one(
    spec: Path, mission_file: Path, wind: str, estimate: str = "none", seed: int = 0
) -> dict[str, Any]:
    """The figures of one flight (module docstring); ``estimate`` ``W,δ`` runs the
    external-acceleration estimate after a pre-flight hover of PREFLIGHT ticks (the build
    certifies it only if its spec has that ``disturbance.estimate``)."""
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.flight.estimator import EstimatorConfig
    from ccgmpc.flight.loop import make_plant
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
    legs = []
    for i, (k0, k1) in enumerate(zip((0, *plan.leg_ends[:-1]), plan.leg_ends, strict=True)):
        length = float(np.linalg.norm(path[i + 1] - path[i]))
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
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
