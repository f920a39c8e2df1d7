"""The MPC against rotorpy's own SE3 controller, side by side on the same missions.

Usage::

    python scripts/compare_anchor.py [--spec configs/phantom4pro.yaml]
        [--mission configs/missions/climb_traverse.yaml ...] [--vehicle phantom]
        [--wind none] [--seed 0] [--anchor-speed V] [--max-ticks N] [--plot FILE] [--json FILE]

For each mission, the MPC flies it on rotorpy through the reference governor
(``ccgmpc fly --sim rotorpy``), and the anchor (:mod:`ccgmpc.sim.anchor`:
SE3Control with default gains along MinSnap through the same start and
waypoints) flies it on the same vehicle and wind.  The min-snap time
allocation uses the MPC's average speed (path length / MPC time to goal)
unless ``--anchor-speed`` is given, so both take about as long.  Printed per
mission: goal reached and time to goal, RMS error (MPC: position against the
governor's setpoint; anchor: against its trajectory), the largest speed per
axis, thrust and roll/pitch rate against the spec's limits, the ticks over each
limit, and for the MPC the X/U violations and the mismatch against D.
``--plot`` draws the paths (in the plane of the two widest axes), thrust and rate
traces with the limits.
The solver has no time budget here (simulated time is not wall time; on a
loaded machine the default budget of Ts/2 would turn slow solves into fallbacks).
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


def fly_both(
    spec: Path,
    mission_file: Path,
    vehicle: str,
    wind: str,
    seed: int,
    speed: float | None,
    max_ticks: int | None = None,
) -> dict[str, Any]:
    """Fly one mission with the MPC and the anchor; their summaries and traces."""
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.flight.loop import fly, make_plant
    from ccgmpc.flight.mission import load_mission
    from ccgmpc.offline.pipeline import build
    from ccgmpc.plant.interface import PlantContext
    from ccgmpc.plant.vehicle import Vehicle
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.anchor import anchor_summary, fly_anchor
    from ccgmpc.sim.rotorpy_plant import velocity_limits
    from ccgmpc.sim.vehicles import load_vehicle
    from ccgmpc.sim.wind import parse_wind

    artifacts = read_artifacts(build(spec, "robust", ROOT / "cache").path)
    controller = Controller.from_artifacts(artifacts, time_budget=math.inf)
    model_vehicle = Vehicle.from_artifacts(artifacts)
    mission = load_mission(mission_file)
    options = {"vehicle": vehicle, "wind": wind}
    context = PlantContext(controller, model_vehicle, "none", np.random.default_rng(seed), options)
    plant = make_plant("rotorpy", context)
    log = fly(
        controller, model_vehicle, mission, plant, plant_name="rotorpy",
        hold_ticks=HOLD_TICKS, max_ticks=max_ticks,
    )  # fmt: skip
    mpc, flight = plant.flight_report(controller, log)  # type: ignore[attr-defined]
    path = mission.path_ned()
    ttg = mpc["time_to_goal"] or len(flight.inputs) * controller.Ts
    v_avg = speed or log.path_length / ttg
    steps = len(flight.inputs)
    anchor = fly_anchor(
        load_vehicle(vehicle), model_vehicle, path[0], path[1:], controller.Ts, steps,
        parse_wind(wind), v_avg=v_avg, v_max=float(velocity_limits(controller).max()), seed=seed,
    )  # fmt: skip
    ref = anchor_summary(anchor, model_vehicle, velocity_limits(controller), path[-1])
    return {
        "mission": mission.name,
        "vehicle": vehicle,
        "wind": wind,
        "anchor_v_avg": v_avg,
        "mpc": mpc,
        "anchor": ref,
        "traces": {
            "Ts": controller.Ts,
            "mpc_p": flight.states[:, :3],
            "anchor_p": anchor.states[:, :3],
            "waypoints": path,
            "mpc_thrust": flight.telemetry.thrust,
            "anchor_thrust": anchor.thrust,
            "mpc_rate": flight.telemetry.rates,
            "anchor_rate": anchor.rates,
            "thrust_limit": model_vehicle.max_thrust,
            "rate_thrust": model_vehicle.rate_thrust,
            "rate_limit": model_vehicle.max_rate,
        },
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
    """The side-by-side table of one mission, as Markdown."""
    m, a = result["mpc"], result["anchor"]
    lm, la = m["limits"], a["limits"]
    rows = [
        ("goal reached", m["goal_reached"], a["goal_reached"], ""),
        ("time to goal (s)", m["time_to_goal"], a["time_to_goal"], ""),
        ("RMS error (m)", m["rms_tracking_error"], a["rms_tracking_error"], ""),
        ("max \\|v\\| N, E, D (m/s)", lm["max_abs_velocity"], la["max_abs_velocity"],
         _fmt(lm["velocity_limit"])),
        ("max thrust (N)", lm["max_thrust"], la["max_thrust"], f"Tmax {lm['thrust_limit']:g}"),
        ("min thrust (N)", lm["min_thrust"], la["min_thrust"], f"T̃ {lm['rate_thrust']:g}"),
        ("max roll/pitch rate (rad/s)", lm["max_rate"], la["max_rate"],
         f"Ω {lm['rate_limit']:.3g}"),
        ("ticks over a velocity limit", lm["velocity_exceeded"], la["velocity_exceeded"], "0"),
        ("ticks over Tmax", lm["thrust_exceeded"], la["thrust_exceeded"], "0"),
        ("ticks over Ω", lm["rate_exceeded"], la["rate_exceeded"], "0"),
        ("X / U violations", f"{m['violations_X']} / {m['violations_U']}", "not checked", "0"),
    ]  # fmt: skip
    mm = m["mismatch"]
    acc = (mm["D_half_widths"] or {}).get("acceleration")
    rows.append((
        "max \\|d\\| p, v, a; ticks with d ∉ D",
        ", ".join(f"{mm['max_abs'][q]:.3g}" for q in ("position", "velocity", "acceleration"))
        + f"; {100 * mm['outside_D_fraction']:.0f} % (a alone "
        f"{100 * (mm['outside_D_acceleration_fraction'] or 0):.0f} %)",
        "–", f"D: a ±{max(acc):g}" if acc else "D: not a box",
    ))  # fmt: skip
    head = (
        f"{result['mission']} ({result['vehicle']}, wind {result['wind']}; "
        f"anchor min-snap at {result['anchor_v_avg']:.2f} m/s)\n\n"
        "| | MPC (ccgmpc) | SE3 + min-snap (rotorpy) | spec limit |\n|---|---|---|---|\n"
    )
    return head + "\n".join(f"| {r[0]} | {_fmt(r[1])} | {_fmt(r[2])} | {r[3]} |" for r in rows)


def plot(results: list[dict[str, Any]], path: Path) -> Path:
    """Paths, thrust and roll/pitch rate against their limits, for each mission."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 3, figsize=(15, 4 * len(results)), squeeze=False)
    for row, res in zip(axes, results, strict=True):
        tr = res["traces"]
        ax = row[0]
        flip = np.array([1.0, 1.0, -1.0])  # north, east, up
        spread = np.ptp(tr["waypoints"] * flip, axis=0)
        h, v = sorted(np.argsort(spread)[-2:], key=lambda i: (i == 2, i))
        names = ("north", "east", "altitude")
        for key, style, label in (("mpc_p", "-", "MPC"), ("anchor_p", "--", "SE3 + min-snap"),
                                  ("waypoints", "ko", "waypoints")):  # fmt: skip
            pts = tr[key] * flip
            ax.plot(pts[:, h], pts[:, v], style, label=label)
        ax.set(xlabel=f"{names[h]} (m)", ylabel=f"{names[v]} (m)", title=f"{res['mission']}: path")
        ax.axis("equal")
        ax.legend()
        for ax, key, limit, unit in (
            (row[1], "thrust", tr["thrust_limit"], "N"),
            (row[2], "rate", tr["rate_limit"], "rad/s"),
        ):
            t = np.arange(1, len(tr[f"mpc_{key}"]) + 1) * tr["Ts"]
            ta = np.arange(1, len(tr[f"anchor_{key}"]) + 1) * tr["Ts"]
            ax.plot(t, tr[f"mpc_{key}"], label="MPC")
            ax.plot(ta, tr[f"anchor_{key}"], "--", label="SE3 + min-snap")
            ax.axhline(limit, color="r", lw=1, label="limit")
            if key == "thrust":
                ax.axhline(tr["rate_thrust"], color="r", lw=1, ls=":", label="T̃")
            what = "thrust" if key == "thrust" else "roll/pitch rate"
            ax.set(xlabel="t (s)", ylabel=f"{key} ({unit})", title=f"largest {what} per tick")
            ax.legend()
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
    parser.add_argument("--anchor-speed", type=float, default=None)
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
