"""The guarantee in flight on rotorpy: the mismatch and the per-flight certificate report,
before (CTBR held over the tick, no estimate) and after (inner loop, estimate, shifted setpoint).

For each spec, wind and seed it flies every bundled mission and ``--hovers`` hover flights
(named hover0, hover1, …; :func:`hover_jobs`), each through the governor once per variant, on
rotorpy's ``--vehicle`` (the Phantom by default), and records, from
``RotorpyPlant.flight_report``: the largest |d| per quantity (the realised
mismatch) and of the residual d − Eâ + SΔâ, ``outside_D_fraction`` (residual ∉ D, exact box
test), the estimate's |â| > W and |Δâ| > δ fractions, X/U violations of the true state and
fallback ticks, whether the goal was reached and held (‖p − goal‖ ≤ 0.1 m and ‖v‖ ≤ 0.1 m/s to
the end of the run), the final distance to the goal and the largest distance and speed over the
last ``END_TICKS`` = 20 states, the acceleration rows' worst tick split into the tick's own lag
and the estimate's step (:func:`acceleration_split`), and whether the guarantee held.

**Hover flights.**  Each starts at r + p, p the position part of a point of the region of
attraction S_J drawn with ``default_rng(seed)`` (the draws of
:func:`ccgmpc.sim.calibration.calibration_tasks`, the same offsets for the same seed), and
hovers at the point r straight above the origin at the altitude h = max(2 m, z_max + 0.5 m),
z_max the largest downward position (NED +z) of the sequence S_0 … S_J and the terminal set
(their support functions).  So every start the region can give, and every position the
robust sequence lets the flight take on its way to r, lies at least 0.5 m above the ground:
for the Phantom flight build z_max = 1.22 m and the hover stays 2 m up; the Crazyflie's and
Hummingbird's regions reach 11.65 m and 10.43 m below their setpoint, so they hover 12.15 m
and 10.93 m up (at 2 m, their starts were drawn below the ground and refused).  The sample
of the region is unchanged: the controller regulates the error e = x − [r; 0; −â], and
neither the model nor D depends on the absolute position; only the ground does, and the
Dryden wind's intensity, which follows the start altitude.

"after" runs the estimate with the build's ``disturbance.estimate`` budget, or with
W = 1.5 m/s², δ = 0.05 m/s² per tick (reported as not certified) when the build declares none,
after a ``--preflight`` hover that initialises it.  The seed draws the hover starts and drives
rotorpy's Dryden gusts and estimate noise: in still air, constant and sinusoidal wind every seed
flies the same mission flights and different hover flights.  A row is keyed by (spec, mission,
wind, seed, variant); ``--merge`` keeps the other flights of an existing ``--out``; the JSON is
rewritten after every flight.  The tables of docs/simulator.md ("The guarantee in flight") were
made by

    python scripts/flight_guarantee.py --specs configs/phantom4pro.yaml --seeds 0 --hovers 0 \
        --jobs 2
    python scripts/flight_guarantee.py --specs configs/phantom4pro-flight.yaml --seeds 0 \
        --max-ticks 900 --variants before --hovers 0 --out before.json   # its flights merged in
    python scripts/flight_guarantee.py --specs configs/phantom4pro-flight.yaml --seeds 0 1 2 \
        --max-ticks 900 --variants after --hovers 2 --jobs 1 --merge
    python scripts/flight_guarantee.py --specs configs/phantom4pro-flight.yaml --seeds 0 1 2 \
        --max-ticks 900 --variants after --hovers 2 --winds dryden-light --jobs 1 \
        --out docs/bench/flight_guarantee_dryden.json   # needs torch: ccgmpc[dryden]

and the Hummingbird and Crazyflie rows (docs/simulator.md, "Hummingbird and Crazyflie in
flight") by

    python scripts/flight_guarantee.py --specs configs/<v>-flight.yaml --vehicle <v> \
        --seeds 0 1 2 --max-ticks 900 --variants after --hovers 2 --jobs 1 --merge

Usage:

    python scripts/flight_guarantee.py [--specs configs/phantom4pro.yaml ...] [--seeds 0 1 2]
        [--vehicle phantom] [--winds none ...] [--hovers 2] [--hover-ticks 300]
        [--max-ticks 500] [--hold 100] [--jobs 1] [--merge]
        [--out docs/bench/flight_guarantee.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WINDS = ("none", "const:3,0,0", "sine:2,0.5")
VARIANTS = ("before", "after")
UNCERTIFIED_BUDGET = (1.5, 0.05)
END_TICKS = 20
"""The end of a flight whose largest distance to the goal and speed a row records: its last
20 states (2 s at Ts = 0.1 s, one period of the sine:2,0.5 gust)."""


def default_specs() -> list[Path]:
    """configs/phantom4pro.yaml, and configs/phantom4pro-flight.yaml when it exists."""
    specs = [ROOT / "configs" / "phantom4pro.yaml"]
    flight = ROOT / "configs" / "phantom4pro-flight.yaml"
    return specs + ([flight] if flight.exists() else [])


def fly_one(job: tuple[str, str, str, str, int, str, int, int, int, str, bool]) -> dict:
    """One flight: (cache file, mission name, mission text, wind, seed, variant, max ticks, hold,
    preflight, rotorpy vehicle, the estimate's filter alone)."""
    from ccgmpc.cli.fly import certified_estimate
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.flight.estimator import EstimatorConfig
    from ccgmpc.flight.loop import fly, make_plant, preflight_estimate
    from ccgmpc.flight.mission import parse_mission
    from ccgmpc.plant.interface import PlantContext
    from ccgmpc.plant.vehicle import Vehicle
    from ccgmpc.runtime import Controller

    cache, name, text, wind, seed, variant, max_ticks, hold, preflight, airframe, plain = job
    artifacts = read_artifacts(cache)
    controller = Controller.from_artifacts(artifacts, time_budget=float("inf"))
    vehicle = Vehicle.from_artifacts(artifacts)
    mission = parse_mission(text, name)
    after = variant == "after"
    certified = certified_estimate(artifacts)
    estimator = EstimatorConfig(*(certified or UNCERTIFIED_BUDGET)) if after else None
    options = {"vehicle": airframe, "wind": wind, "inner": "on" if after else "off"}
    context = PlantContext(controller, vehicle, "none", np.random.default_rng(seed), options)
    plant = make_plant("rotorpy", context)
    start = time.perf_counter()
    initial = (
        preflight_estimate(controller, vehicle, mission, plant, estimator, preflight, plain)
        if estimator is not None
        else None
    )
    log = fly(
        controller, vehicle, mission, plant, plant_name="rotorpy", max_ticks=max_ticks,
        hold_ticks=hold, estimator=estimator, initial_estimate=initial, plain_estimate=plain,
    )  # fmt: skip
    report, flight = plant.flight_report(controller, log, certified)  # type: ignore[attr-defined]
    goal = flight.setpoints[-1]
    mm = report["mismatch"]
    return {
        "spec": artifacts.name,
        "build": Path(cache).name,
        "vehicle": airframe,
        "mission": mission.name,
        "start": None if mission.start is None else [float(v) for v in mission.start],
        "wind": wind,
        "seed": seed,
        "variant": variant,
        "ticks": report["ticks"],
        "max_ticks": max_ticks,
        "hold": hold,
        "preflight": preflight if estimator is not None else 0,
        "plain_estimate": plain,
        "max_abs_d": mm["max_abs"],
        "max_abs_residual": mm["residual_max_abs"],
        "outside_D_fraction": mm["outside_D_fraction"],
        "outside_D_acceleration_fraction": mm["outside_D_acceleration_fraction"],
        "estimate": mm["estimate"],
        "guarantee_held": mm["guarantee_held"],
        "violations_X": report["violations_X"],
        "violations_U": report["violations_U"],
        "fallback": log.violations["fallback"],
        "goal_reached": log.goal_reached,
        "goal_held_from": report["time_to_goal"],
        "goal": [float(v) for v in goal],
        "final_distance": float(np.linalg.norm(flight.states[-1, :3] - goal)),
        "end_max_distance": float(
            np.linalg.norm(flight.states[-END_TICKS:, :3] - goal, axis=1).max()
        ),
        "end_max_speed": float(np.linalg.norm(flight.states[-END_TICKS:, 3:6], axis=1).max()),
        "max_rate": report["limits"]["max_rate"],
        "max_thrust": report["limits"]["max_thrust"],
        "acceleration_rows": acceleration_split(controller, flight),
        "wall_seconds": time.perf_counter() - start,
    }


def acceleration_split(controller: object, flight: object) -> dict | None:
    """The acceleration rows of the residual, d_a,k + (â_{k+1} − â_k): at the tick and axis
    where |d_e,a − c_a| is largest, the residual, its split into the tick's own lag d_a,k
    and the estimate's step, the jerk change |u_k − u_{k−1}|∞ and the tick's peak rotor
    thrust, commanded thrust and roll/pitch rates; and ``at_edge`` the ticks whose residual
    lies within the estimator's room ρ h_a of the boundary of D's acceleration box, where
    it shortened its step (ccgmpc.flight.estimator.EDGE_ROOM); ``outside`` the first 20
    (tick, axis)
    outside it, each split the same way, with the jerk change of that tick and of the one
    before on that axis.  None without an estimate or a box D."""
    from ccgmpc.flight.estimator import EDGE_ROOM
    from ccgmpc.sim.mismatch import realised, residual

    box = controller.D.as_box()  # type: ignore[attr-defined]
    if flight.estimates is None or box is None or not len(flight.inputs):  # type: ignore[attr-defined]
        return None
    acc = list(controller.groups.get("acceleration", (6, 7, 8)))  # type: ignore[attr-defined]
    A, B = controller.A, controller.B  # type: ignore[attr-defined]
    d = realised(flight.states, flight.inputs, A, B)  # type: ignore[attr-defined]
    d_e = residual(d, flight.estimates, A, acc)  # type: ignore[attr-defined]
    centre, half = box[0][acc], box[1][acc]
    depth = np.abs(d_e[:, acc] - centre) - half
    k, i = (int(v) for v in np.unravel_index(np.argmax(depth), depth.shape))
    u = np.asarray(flight.inputs)  # type: ignore[attr-defined]
    tel = flight.telemetry  # type: ignore[attr-defined]
    return {
        "tick": k,
        "axis": "xyz"[i],
        "residual": float(d_e[k, acc[i]]),
        "half_width": float(half[i]),
        "lag": float(d[k, acc[i]]),
        "step": float(flight.estimates[k + 1, i] - flight.estimates[k, i]),  # type: ignore[attr-defined]
        "jerk_change": float(np.abs(u[k] - u[k - 1]).max()) if k else None,
        "thrust": float(tel.thrust[k]),
        "thrust_cmd": float(tel.thrust_cmd[k]),
        "rates": float(tel.rates[k]),
        "rates_cmd": float(tel.rates_cmd[k]),
        "max_abs_lag": float(np.abs(d[:, acc]).max()),
        "at_edge": int((depth >= -2 * EDGE_ROOM * half).any(axis=1).sum()),
        "outside": [
            {
                "tick": int(t),
                "axis": "xyz"[j],
                "residual": float(d_e[t, acc[j]]),
                "lag": float(d[t, acc[j]]),
                "step": float(flight.estimates[t + 1, j] - flight.estimates[t, j]),  # type: ignore[attr-defined]
                "jerk_change": float(u[t, j] - u[t - 1, j]) if t else None,
                "jerk_change_before": float(u[t - 1, j] - u[t - 2, j]) if t > 1 else None,
            }
            for t, j in zip(*np.nonzero(depth > 1e-9), strict=True)
        ][:20],
    }


def row_text(r: dict) -> str:
    """One printed line of a flight."""
    d, res = r["max_abs_d"], r["max_abs_residual"]
    held = "-" if r["goal_held_from"] is None else f"{r['goal_held_from']:.1f}"
    est = r["estimate"]
    est_text = (
        "-"
        if est is None
        else f"{est['max_abs']:.2f}/{100 * est['outside_bound_fraction']:.0f}"
        f"/{100 * est['outside_rate_fraction']:.0f}"
    )
    return (
        f"{r['spec']:<18} {r['mission']:<15} {r['wind']:<12} {r['seed']:>2} {r['variant']:<6} "
        f"{d['position']:.4f} {d['velocity']:.3f} {d['acceleration']:.3f}  "
        f"{res['position']:.4f} {res['velocity']:.3f} {res['acceleration']:.3f}  "
        f"{100 * r['outside_D_fraction']:5.1f} {est_text:>12} "
        f"{r['violations_X']}/{r['violations_U']}/{r['fallback']} {held:>5} "
        f"{r['final_distance']:.3f} {'yes' if r['guarantee_held'] else 'no'}"
    )


HEADER = (
    f"{'spec':<18} {'mission':<15} {'wind':<12} {'sd':>2} {'run':<6} "
    "max|d| p      v     a    residual p  v     a      ∉D %  â/W%/δ%     X/U/fb held  "
    "dist  guar."
)


KEY_FIELDS = ("spec", "mission", "wind", "seed", "variant")


def _key(row: dict) -> tuple:
    return tuple(row[k] for k in KEY_FIELDS)


def _job_key(job: tuple) -> tuple:
    """The key of the row a job will fly: its build's and mission's names, wind, seed, variant."""
    from ccgmpc.flight.mission import parse_mission

    cache, name, text, wind, seed, variant = job[:6]
    return _build_name(cache), parse_mission(text, name).name, wind, seed, variant


@functools.cache
def _build_name(cache: str) -> str:
    from ccgmpc.data.reader import read_artifacts

    return read_artifacts(cache).name


def hover_jobs(cache: str, seeds: list[int], hovers: int, max_ticks: int) -> list[tuple]:
    """(name, mission text, seed) of ``hovers`` hover flights per seed (module docstring): the
    offsets of :func:`ccgmpc.sim.calibration.calibration_tasks`, drawn in S_J with
    ``default_rng(seed)``, around the hover point of :func:`hover_altitude`."""
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.calibration import hover_altitude, hover_mission_text
    from ccgmpc.sim.linear import start_state

    controller = Controller.load(cache, time_budget=float("inf"))
    altitude = hover_altitude(controller)
    if hovers:
        print(f"hover point of {Path(cache).name}: {altitude:.2f} m up", flush=True)
    flights = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        for i in range(hovers):
            offset = start_state(controller, "interior", rng)
            flights.append((f"hover{i}", hover_mission_text(offset, max_ticks, altitude), seed))
    return flights


def flight_jobs(
    cache: str, missions: list[Path], winds: list[str], seeds: list[int], hovers: int,
    variants: list[str], ticks: tuple[int, int, int, int], vehicle: str = "phantom",
    plain: bool = False,
) -> list[tuple]:  # fmt: skip
    """The jobs of one build on rotorpy's ``vehicle``: every mission file and ``hovers`` hover
    flights per seed (named hover0, hover1, …; :func:`hover_jobs`), for every wind, seed and
    variant; ``ticks`` = (max ticks of a mission, of a hover, hold ticks after the goal,
    pre-flight hover ticks)."""
    flights = [(m.stem, m.read_text(encoding="utf-8"), seed) for seed in seeds for m in missions]
    flights += hover_jobs(cache, seeds, hovers, ticks[1])
    jobs = []
    for name, text, seed in sorted(flights, key=lambda f: f[2]):
        max_ticks = ticks[1] if name.startswith("hover") else ticks[0]
        for wind in winds:
            for variant in variants:
                job = (cache, name, text, wind, seed, variant, max_ticks, ticks[2], ticks[3])
                jobs.append((*job, vehicle, plain))
    return jobs


def _write(out: Path, runs: list, rows: list[dict]) -> None:
    """The JSON document, rewritten after every flight (a long run keeps what it flew)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    document = {"runs": runs, "uncertified_budget": UNCERTIFIED_BUDGET, "flights": rows}
    out.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")


def _plain(value: object) -> object:
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return str(value) if isinstance(value, Path) else value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--specs", nargs="+", type=Path, default=None)
    parser.add_argument("--missions", nargs="+", type=Path, default=None)
    parser.add_argument("--winds", nargs="+", default=list(WINDS))
    parser.add_argument(
        "--vehicle", default="phantom", help="rotorpy airframe: phantom, hummingbird, crazyflie"
    )
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--max-ticks", type=int, default=500)
    parser.add_argument("--hovers", type=int, default=2, help="hover flights per seed and wind")
    parser.add_argument("--hover-ticks", type=int, default=300)
    parser.add_argument("--hold", type=int, default=100)
    parser.add_argument("--preflight", type=int, default=50)
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument(
        "--plain-estimate",
        action="store_true",
        help="fly the estimate's filter alone: no one-tick lead for gain 1, no step limit of a "
        "box D (the estimator before issue 20's fix, for comparison; use its own --out)",
    )
    parser.add_argument(
        "--merge", action="store_true", help="keep the other flights already in --out"
    )
    parser.add_argument(
        "--out", type=Path, default=ROOT / "docs" / "bench" / "flight_guarantee.json"
    )
    args = parser.parse_args()

    from ccgmpc.offline.pipeline import build

    specs = args.specs or default_specs()
    missions = args.missions or sorted((ROOT / "configs" / "missions").glob("*.yaml"))
    caches = {spec: str(build(spec, "robust", ROOT / "cache").path) for spec in specs}
    ticks = (args.max_ticks, args.hover_ticks, args.hold, args.preflight)
    options = (
        args.winds, args.seeds, args.hovers, args.variants, ticks, args.vehicle,
        args.plain_estimate,
    )  # fmt: skip
    jobs = [job for spec in specs for job in flight_jobs(caches[spec], missions, *options)]
    keys = [_job_key(job) for job in jobs]
    if len(set(keys)) != len(keys):
        raise SystemExit("two flights share a (spec, mission, wind, seed, variant) key")
    print(HEADER, flush=True)
    runs, kept = [{k: _plain(v) for k, v in vars(args).items()}], []
    if args.merge and args.out.exists():
        old = json.loads(args.out.read_text(encoding="utf-8"))
        flown = set(keys)
        kept = [r for r in old["flights"] if _key(r) not in flown]
        runs = old["runs"] + runs
    rows: list[dict] = []
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for row in pool.map(fly_one, jobs):
            print(row_text(row), flush=True)
            rows.append(row)
            _write(args.out, runs, kept + rows)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
