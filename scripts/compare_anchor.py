"""The MPC against rotorpy's own SE3 controller, side by side on the same missions.

Usage::

    python scripts/compare_anchor.py [--spec configs/phantom4pro.yaml]
        [--mission configs/missions/climb_traverse.yaml ...] [--vehicle phantom]
        [--wind none] [--seed 0] [--anchor-speed V ...] [--max-ticks N] [--plot FILE]
        [--json FILE]

For each mission, the MPC flies it on rotorpy as ``ccgmpc fly --sim rotorpy`` does (the
shipped default backend; along the planned velocity reference when the build has one,
else through the reference governor; with the build's external-acceleration estimate,
initialised by a pre-flight hover, when it certifies one), and the anchor
(:mod:`ccgmpc.sim.anchor`: SE3Control with default gains along MinSnap through the
same start and waypoints) flies it on the same vehicle and wind, once at the speed
that matches the MPC's time to goal (path length / MPC time) and once at every
``--anchor-speed``.  Printed per mission, for every flight: goal reached and held,
time to goal against the jerk-limited reference time through the same waypoints
(:mod:`ccgmpc.sim.profile`: the mission's speed, the thrust ball's acceleration and
the input ball's jerk, at rest at each waypoint), the RMS distance to the *path*
(the polyline through the waypoints, not a setpoint that runs ahead), the largest
speed against the limit, thrust and roll/pitch rate against the spec's limits, the
ticks over any limit, and for the MPC the X/U violations and the mismatch against D.
``--plot`` draws the paths (in the plane of the two widest axes), thrust and rate
traces with the limits.  The solver has no time budget here (simulated time is not
wall time; on a loaded machine the default budget of Ts/2 would turn slow solves
into fallbacks).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MISSIONS = [ROOT / "configs" / "missions" / "climb_traverse.yaml"]
HOLD_TICKS = 60
"""The MPC flies on 6 s after its goal, and the anchor as many ticks: both get time to settle."""
PREFLIGHT_TICKS = 50
"""Ticks of hover that initialise the external-acceleration estimate, as ``ccgmpc fly``."""


def fly_both(
    spec: Path,
    mission_file: Path,
    vehicle: str,
    wind: str,
    seed: int,
    speeds: list[float],
    max_ticks: int | None = None,
) -> dict[str, Any]:
    """Fly one mission with the MPC and the anchor at the matched speed and at ``speeds``."""
    from ccgmpc.cli.fly import certified_estimate, estimator_config
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.design.spec import parse_spec
    from ccgmpc.flight.loop import make_plant
    from ccgmpc.flight.mission import load_mission
    from ccgmpc.flight.tracking import fly_planned, mission_plan, preflight_planned
    from ccgmpc.offline.pipeline import build
    from ccgmpc.plant.interface import PlantContext
    from ccgmpc.plant.vehicle import Vehicle
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.anchor import anchor_summary, fly_anchor
    from ccgmpc.sim.profile import jerk_limited_time
    from ccgmpc.sim.vehicles import load_vehicle
    from ccgmpc.sim.wind import parse_wind

    cache = build(spec, "robust", ROOT / "cache").path
    artifacts = read_artifacts(cache)
    controller = Controller.from_artifacts(artifacts, time_budget=math.inf, cache_file=cache)
    model_vehicle = Vehicle.from_artifacts(artifacts)
    mission = load_mission(mission_file)
    options = {"vehicle": vehicle, "wind": wind}
    context = PlantContext(controller, model_vehicle, "none", np.random.default_rng(seed), options)
    plant = make_plant("rotorpy", context)
    certified = certified_estimate(artifacts)
    estimator = estimator_config("auto", certified)
    reference = (
        None if artifacts.reference is None
        else mission_plan(controller, mission, artifacts.reference)
    )  # fmt: skip
    initial = None
    if estimator is not None:
        initial = preflight_planned(
            controller, model_vehicle, mission, plant, reference, estimator, PREFLIGHT_TICKS
        )
    log = fly_planned(
        controller, model_vehicle, mission, plant, reference, plant_name="rotorpy",
        hold_ticks=HOLD_TICKS, max_ticks=max_ticks, estimator=estimator, initial_estimate=initial,
    )  # fmt: skip
    mpc, flight = plant.flight_report(controller, log, certified)  # type: ignore[attr-defined]
    path = mission.path_ned()
    vmax = np.asarray(parse_spec(artifacts.spec_text, spec.stem).vehicle.velocity_max, float)
    limit = mission.max_speed or float(vmax.max())
    ttg = mpc["time_to_goal"] or len(flight.inputs) * controller.Ts
    steps = len(flight.inputs)
    peaks = (flight.states, flight.telemetry.thrust, flight.telemetry.rates)
    runs = {"MPC (ccgmpc)": _figures(mpc, *peaks, path, model_vehicle, vmax)}
    traces = {"MPC (ccgmpc)": peaks}
    for v_avg in [log.path_length / ttg, *speeds]:
        try:
            anchor = fly_anchor(
                load_vehicle(vehicle), model_vehicle, path[0], path[1:], controller.Ts, steps,
                parse_wind(wind), v_avg=v_avg, v_max=float(vmax.max()), seed=seed,
            )  # fmt: skip
        except RuntimeError as err:
            print(f"SE3 at {v_avg:.2f} m/s: {err}", file=sys.stderr)
            continue
        name = f"SE3 + min-snap at {v_avg:.2f} m/s"
        ref = anchor_summary(anchor, model_vehicle, vmax, path[-1])
        runs[name] = _figures(
            ref, anchor.states, anchor.thrust, anchor.rates, path, model_vehicle, vmax
        )
        traces[name] = (anchor.states, anchor.thrust, anchor.rates)
    return {
        "mission": mission.name,
        "vehicle": vehicle,
        "wind": wind,
        "speed_limit": limit,
        "reference_time": jerk_limited_time(path[0], path[1:], model_vehicle, vmax, limit),
        "mismatch": mpc["mismatch"],
        "violations": (mpc["violations_X"], mpc["violations_U"]),
        "runs": runs,
        "traces": {
            "Ts": controller.Ts,
            "waypoints": path,
            "runs": traces,
            "thrust_limit": model_vehicle.max_thrust,
            "rate_thrust": model_vehicle.rate_thrust,
            "rate_limit": model_vehicle.max_rate,
        },
    }


def _figures(
    summary: dict[str, Any],
    states: np.ndarray,
    thrust: np.ndarray,
    rates: np.ndarray,
    path: np.ndarray,
    vehicle: Any,
    velocity_max: np.ndarray,
) -> dict[str, Any]:
    """The side-by-side figures of one flight from its states and per-tick peaks."""
    from ccgmpc.sim.profile import path_distance

    v = states[1:, 3:6]
    over = (
        (np.abs(v) > velocity_max * (1 + 1e-6)).any(axis=1)
        | (thrust > vehicle.max_thrust * (1 + 1e-6))
        | (rates > vehicle.max_rate * (1 + 1e-6))
    )
    lim = summary["limits"]
    return {
        "goal_held": summary["goal_reached"],
        "time_to_goal": summary["time_to_goal"],
        "rms_path_distance": float(np.sqrt(np.mean(path_distance(states[:, :3], path) ** 2))),
        "max_speed": float(np.linalg.norm(states[:, 3:6], axis=1).max()),
        "max_abs_velocity": lim["max_abs_velocity"],
        "max_thrust": lim["max_thrust"],
        "max_rate": lim["max_rate"],
        "ticks_over_a_limit": int(over.sum()),
    }


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list):
        return ", ".join(f"{x:.2f}" for x in v)
    return str(v)


def table(result: dict[str, Any]) -> str:
    """The side-by-side table of one mission, as Markdown: one column per flight."""
    runs, t_ref = result["runs"], result["reference_time"]
    tr = result["traces"]

    def ratio(run: dict[str, Any]) -> str:
        ttg = run["time_to_goal"]
        return "–" if ttg is None else f"{ttg / t_ref:.2f}×"

    rows: list[tuple[str, list[Any], str]] = [
        ("goal reached and held", [r["goal_held"] for r in runs.values()], ""),
        ("time to goal (s)", [r["time_to_goal"] for r in runs.values()], f"ref. {t_ref:.3g}"),
        ("time / jerk-limited reference", [ratio(r) for r in runs.values()], "≤ 1.25×"),
        ("RMS distance to the path (m)", [r["rms_path_distance"] for r in runs.values()], ""),
        ("max speed (m/s)", [r["max_speed"] for r in runs.values()],
         f"{result['speed_limit']:g}"),
        ("max \\|v\\| N, E, D (m/s)", [r["max_abs_velocity"] for r in runs.values()], ""),
        ("max thrust (N)", [r["max_thrust"] for r in runs.values()],
         f"Tmax {tr['thrust_limit']:g}"),
        ("max roll/pitch rate (rad/s)", [r["max_rate"] for r in runs.values()],
         f"Ω {tr['rate_limit']:.3g}"),
        ("ticks over any limit", [r["ticks_over_a_limit"] for r in runs.values()], "0"),
    ]  # fmt: skip
    vx, vu = result["violations"]
    mm = result["mismatch"]
    others = len(runs) - 1
    rows.append(("X / U violations", [f"{vx} / {vu}", *["not checked"] * others], "0"))
    rows.append((
        "max \\|d\\| p, v, a; ticks with d ∉ D",
        [", ".join(f"{mm['max_abs'][q]:.3g}" for q in ("position", "velocity", "acceleration"))
         + f"; {100 * mm['outside_D_fraction']:.0f} %", *["–"] * others],
        "",
    ))  # fmt: skip
    head = (
        f"{result['mission']} ({result['vehicle']}, wind {result['wind']})\n\n"
        f"| | {' | '.join(runs)} | limit |\n|---|{'---|' * len(runs)}---|\n"
    )
    return head + "\n".join(
        f"| {name} | {' | '.join(_fmt(v) for v in values)} | {lim} |" for name, values, lim in rows
    )


def plot(results: list[dict[str, Any]], path: Path) -> Path:
    """Paths, thrust and roll/pitch rate against their limits, for each mission."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 3, figsize=(15, 4 * len(results)), squeeze=False)
    for row, res in zip(axes, results, strict=True):
        tr = res["traces"]
        flip = np.array([1.0, 1.0, -1.0])  # north, east, up
        spread = np.ptp(tr["waypoints"] * flip, axis=0)
        h, v = sorted(np.argsort(spread)[-2:], key=lambda i: (i == 2, i))
        names = ("north", "east", "altitude")
        for i, (label, (states, thrust, rates)) in enumerate(tr["runs"].items()):
            style = "-" if i == 0 else "--"
            pts = states[:, :3] * flip
            row[0].plot(pts[:, h], pts[:, v], style, label=label)
            t = np.arange(1, len(thrust) + 1) * tr["Ts"]
            row[1].plot(t, thrust, style, label=label)
            row[2].plot(t, rates, style, label=label)
        way = tr["waypoints"] * flip
        row[0].plot(way[:, h], way[:, v], "ko", label="waypoints")
        row[0].set(xlabel=f"{names[h]} (m)", ylabel=f"{names[v]} (m)",
                   title=f"{res['mission']}: path")  # fmt: skip
        row[0].axis("equal")
        for ax, key, limit, unit in (
            (row[1], "thrust", tr["thrust_limit"], "N"),
            (row[2], "rate", tr["rate_limit"], "rad/s"),
        ):
            ax.axhline(limit, color="r", lw=1, label="limit")
            if key == "thrust":
                ax.axhline(tr["rate_thrust"], color="r", lw=1, ls=":", label="T̃")
            what = "thrust" if key == "thrust" else "roll/pitch rate"
            ax.set(xlabel="t (s)", ylabel=f"{key} ({unit})", title=f"largest {what} per tick")
        for ax in row:
            ax.legend(fontsize="small")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", type=Path, default=ROOT / "configs" / "phantom4pro.yaml")
    parser.add_argument("--mission", type=Path, action="append")
    parser.add_argument("--vehicle", default="phantom")
    parser.add_argument("--wind", default="none")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--anchor-speed",
        type=float,
        action="append",
        default=[],
        help="also fly the anchor at this min-snap speed (repeatable)",
    )
    parser.add_argument("--max-ticks", type=int, default=None, help="default: the mission's")
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    try:
        from ccgmpc.sim.rotorpy_plant import require_rotorpy

        require_rotorpy()
    except ImportError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    results = [
        fly_both(
            args.spec, m, args.vehicle, args.wind, args.seed, args.anchor_speed, args.max_ticks
        )
        for m in (args.mission or DEFAULT_MISSIONS)
    ]
    for res in results:
        print(table(res) + "\n")
    if args.plot:
        print(f"wrote {plot(results, args.plot)}")
    if args.json:
        args.json.write_text(
            json.dumps([{k: v for k, v in r.items() if k != "traces"} for r in results], indent=2)
        )
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
