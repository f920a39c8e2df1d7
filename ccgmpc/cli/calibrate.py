"""``ccgmpc calibrate``: measure the model mismatch in flight and recommend D honestly.

It flies ``--runs`` flights of ``--steps`` ticks, each from a state drawn in
the region of attraction S_J around a hover setpoint 2 m up, on the chosen
plant (or, with ``--mission``, ``--runs`` flights of each mission through the
reference governor on rotorpy; on rotorpy with the inner attitude and thrust loop of
:mod:`ccgmpc.flight.inner`, as ``fly``, and no estimate), and collects the realised
d_k = x_{k+1} − A x_k − B u_k of every tick (:mod:`ccgmpc.sim.mismatch`).  It then reports

* per quantity, the largest |d_k| and the fraction of ticks with d_k ∉ D (the spec's D);
* the centred box holding the ``--quantile`` (default 99.9 %) of the d_k jointly
  (:func:`~ccgmpc.sim.mismatch.quantile_box`), written as a ``disturbance.box``;
* the smallest Dmax of eq. 4.11 (acceleration only) holding that quantile of
  the acceleration parts, with the position and velocity parts it leaves out;
* whether a robust design exists at that Dmax, and at that box (``make_design``).

It never changes the spec: a user copies the recommendation in, or not.  On the
linear plant (``--sim linear``) d_k is drawn uniformly in the spec's D, so the
recommendation recovers D (the check of the implementation).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ccgmpc.cli.app import EXIT_BAD_INPUT, SpecPath, app, fail
from ccgmpc.sim.wind import WIND_HELP

HOVER_ALTITUDE = 2.0
HOVER_STEPS = 100
SIMS = ("linear", "rotorpy")


def design_exists(spec_text: str, disturbance: dict[str, Any]) -> tuple[bool, str]:
    """(True, "") if ``make_design`` finds a robust design for the spec with ``disturbance``;
    (False, the reason in one line) if it raises NoRobustDesign (or another ValueError of
    the design, e.g. D not fitting inside a set) or the spec refuses it.

    The spec text is read as ``ccgmpc build`` read it (YAML 1.2, the spec loader's
    limits); only its ``disturbance`` section is replaced."""
    from ccgmpc.data.documents import load_yaml_document
    from ccgmpc.design.designer import make_design
    from ccgmpc.design.model import build_model
    from ccgmpc.design.spec import MAX_BYTES, MAX_DEPTH, SpecError, spec_from_dict

    try:
        data = load_yaml_document(
            spec_text, name="calibrated", max_bytes=MAX_BYTES, max_depth=MAX_DEPTH,
            error_cls=SpecError,
        )  # fmt: skip
        spec = spec_from_dict({"name": "calibrated", **data, "disturbance": disturbance})
        make_design(build_model(spec))
    except (ValueError, SpecError) as err:  # NoRobustDesign is a ValueError
        return False, " ".join(str(err).split())
    return True, ""


def fly_calibration(
    controller: Any,
    spec_text: str,
    sim: str,
    runs: int,
    steps: int | None,
    seed: int,
    vehicle: str = "phantom",
    wind: str = "none",
    missions: list[Path] | None = None,
    inner: bool = True,
) -> np.ndarray:
    """The realised d_k of ``runs`` flights (rows), from starts drawn in S_J (module docstring),
    or of ``runs`` flights of each mission file through the reference governor (rotorpy);
    ``inner``: rotorpy runs the inner loop (else it holds each tick's CTBR command)."""
    from ccgmpc.sim import mismatch
    from ccgmpc.sim.linear import simulate, start_state

    rng = np.random.default_rng(seed)
    rows = []
    if sim == "linear":
        for _ in range(runs):
            x0 = start_state(controller, "interior", rng)
            traj = simulate(controller, x0, steps, "random", rng)
            rows.append(mismatch.realised(traj.states, traj.inputs, controller.A, controller.B))
        return np.vstack(rows)
    from ccgmpc.offline.pipeline import spec_facts
    from ccgmpc.plant.vehicle import Vehicle
    from ccgmpc.sim.rotorpy_plant import RotorpyPlant, hold, inner_gains
    from ccgmpc.sim.vehicles import load_vehicle
    from ccgmpc.sim.wind import parse_wind

    model_vehicle = Vehicle.from_facts(spec_facts(spec_text, "spec"))
    if missions:
        return _fly_missions(
            controller, model_vehicle, missions, runs, steps, rng, vehicle, wind, inner
        )
    sim_vehicle = load_vehicle(vehicle)
    r = np.array([0.0, 0.0, -HOVER_ALTITUDE])
    ref = np.concatenate([r, np.zeros(6)])
    for run in range(runs):
        plant = RotorpyPlant(
            sim_vehicle, model_vehicle, controller.Ts, parse_wind(wind), seed=seed + run,
            inner=inner_gains(sim_vehicle) if inner else None,
        )  # fmt: skip
        x0 = ref + start_state(controller, "interior", rng)
        flight = hold(controller, plant, x0, r, steps)
        rows.append(mismatch.realised(flight.states, flight.inputs, controller.A, controller.B))
    return np.vstack(rows)


def _fly_missions(
    controller: Any, model_vehicle: Any, missions: list[Path], runs: int, steps: int | None,
    rng: np.random.Generator, vehicle: str, wind: str, inner: bool,
) -> np.ndarray:  # fmt: skip
    from ccgmpc.flight.loop import fly, make_plant
    from ccgmpc.flight.mission import load_mission
    from ccgmpc.plant.interface import PlantContext
    from ccgmpc.sim import mismatch

    rows = []
    for path in missions:
        plan = load_mission(path)
        for _ in range(runs):
            options = {"vehicle": vehicle, "wind": wind, "inner": "on" if inner else "off"}
            plant = make_plant(
                "rotorpy", PlantContext(controller, model_vehicle, "none", rng, options)
            )
            log = fly(controller, model_vehicle, plan, plant, plant_name="rotorpy",
                      max_ticks=steps, hold_ticks=10)  # fmt: skip
            lost = log.violations["fallback"]
            if lost:
                first = next(t.k for t in log.ticks if t.mode == "fallback")
                typer.echo(
                    f"{plan.name}: the certificate was lost on {lost} of {len(log.ticks)} ticks "
                    f"(no problem solved), first at tick {first}"
                )
            tel = plant.telemetry()
            rows.append(mismatch.realised(tel.true_states, tel.inputs, controller.A, controller.B))
    return np.vstack(rows)


def recommend(d: np.ndarray, controller: Any, spec_text: str, quantile: float) -> dict[str, Any]:
    """The figures of the module docstring for the mismatch sample ``d``."""
    from ccgmpc.sim import mismatch

    slices = mismatch.component_slices(controller.n_x, controller.groups)
    report = mismatch.measure(d, controller.D, controller.groups)
    h = mismatch.quantile_box(d, quantile)
    box = {q: [float(v) for v in h[list(idx)]] for q, idx in slices.items()}
    acc = slices["acceleration"]
    dmax = mismatch.quantile_dmax(d, quantile, acc)
    left_out = {q: v for q, v in report.max_norm.items() if q != "acceleration"}
    dmax_ok, dmax_why = design_exists(spec_text, {"Dmax": max(dmax, 0.0)})
    box_ok, box_why = design_exists(spec_text, {"box": box})
    return {
        "samples": len(d),
        "quantile": quantile,
        "spec_D": report.as_dict(),
        "box": box,
        "box_design_exists": box_ok,
        "box_design_reason": box_why,
        "Dmax": dmax,
        "Dmax_leaves_out_max_abs": left_out,
        "Dmax_design_exists": dmax_ok,
        "Dmax_design_reason": dmax_why,
    }


def _print(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    spec_d = result["spec_D"]
    table = Table(title=f"realised mismatch d_k, {result['samples']} ticks")
    for col in ("quantity", "max |d|", f"{100 * result['quantile']:g} % box", "spec D"):
        table.add_column(col, justify="right")
    widths = spec_d["D_half_widths"] or {}
    for q, worst in spec_d["max_abs"].items():
        table.add_row(
            q, f"{worst:.4g}", ", ".join(f"{v:.4g}" for v in result["box"][q]),
            ", ".join(f"{v:.4g}" for v in widths.get(q, [])) or "not a box",
        )  # fmt: skip
    console.print(table)
    console.print(
        f"ticks with d ∉ D (spec): {100 * spec_d['outside_D_fraction']:.1f} %"
        + (
            f"; acceleration part alone outside: "
            f"{100 * spec_d['outside_D_acceleration_fraction']:.1f} %"
            if spec_d["outside_D_acceleration_fraction"] is not None
            else ""
        )
    )
    box = result["box"]
    console.print(
        "recommended disturbance.box: {"
        + ", ".join(f"{q}: [{', '.join(f'{v:.3g}' for v in box[q])}]" for q in box)
        + "}  robust design: "
        + ("exists" if result["box_design_exists"] else f"none ({result['box_design_reason']})")
    )
    left = ", ".join(f"{q} up to {v:.3g}" for q, v in result["Dmax_leaves_out_max_abs"].items())
    console.print(
        f"acceleration only: Dmax = {result['Dmax']:.4g} (leaves out {left})  robust design: "
        + ("exists" if result["Dmax_design_exists"] else f"none ({result['Dmax_design_reason']})")
    )


@app.command()
def calibrate(
    spec: SpecPath,
    sim: Annotated[
        str, typer.Option("--sim", help="Plant: linear (d uniform in D) or rotorpy.")
    ] = ("rotorpy"),
    vehicle: Annotated[
        str, typer.Option("--vehicle", help="rotorpy vehicle: phantom, hummingbird, crazyflie.")
    ] = "phantom",
    wind: Annotated[
        str,
        typer.Option("--wind", help=f"{WIND_HELP}."),
    ] = "none",
    runs: Annotated[int, typer.Option("--runs", help="Flights to fly.")] = 5,
    steps: Annotated[
        int | None,
        typer.Option("--steps", help="Ticks per flight (hover 100; a mission: its max_ticks)."),
    ] = None,
    quantile: Annotated[
        float, typer.Option("--quantile", help="Fraction of the d_k the bounds must hold.")
    ] = 0.999,
    seed: Annotated[int, typer.Option("--seed", help="Seed of starts, d and wind.")] = 0,
    mission: Annotated[
        list[Path] | None,
        typer.Option(
            "--mission",
            help="Fly this mission (repeatable) --runs times through the governor instead of "
            "hover flights from the region of attraction (rotorpy only).",
        ),
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Write the result as JSON here.")] = (
        None
    ),
    inner: Annotated[
        bool,
        typer.Option(
            "--inner/--no-inner",
            help="rotorpy: run the inner attitude and thrust loop (else hold each tick's CTBR).",
        ),
    ] = True,
    residual: Annotated[
        bool,
        typer.Option(
            "--residual",
            help="Calibrate the residual d − Eâ + SΔâ of flights with the estimate instead: "
            "--mission files (default: the bundled ones) and --hovers hover flights, for every "
            "--winds and --seeds, on --workers processes; writes a spec fragment (--fragment).",
        ),
    ] = False,
    winds: Annotated[
        list[str] | None, typer.Option("--winds", help="--residual: winds (repeatable).")
    ] = None,
    seeds: Annotated[
        list[int] | None, typer.Option("--seeds", help="--residual: seeds (repeatable).")
    ] = None,
    hovers: Annotated[
        int, typer.Option("--hovers", help="--residual: hover flights per seed and wind.")
    ] = 2,
    margin: Annotated[
        float, typer.Option("--margin", help="--residual: factor on the measured maxima (≥ 1).")
    ] = 1.2,
    workers: Annotated[int, typer.Option("--workers", help="--residual: processes.")] = 2,
    fragment: Annotated[
        Path | None, typer.Option("--fragment", help="--residual: write the spec fragment here.")
    ] = None,
) -> None:
    """Fly missions, measure the realised mismatch d_k and recommend D (nothing is changed).

    Reports the smallest per-component box holding the quantile of d_k, the
    smallest acceleration-only Dmax, and whether a robust design exists at each.
    With --residual: the residual box, δ and W of :mod:`ccgmpc.sim.calibration`.
    """
    from ccgmpc.cli.design import cached_build
    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.runtime import Controller

    if sim not in SIMS:
        fail(ValueError(f"--sim must be one of {', '.join(SIMS)}, got {sim!r}"))
    if runs < 1 or (steps is not None and steps < 1):
        fail(ValueError(f"--runs and --steps must be positive, got {runs} and {steps}"))
    if not 0.0 < quantile <= 1.0:
        fail(ValueError(f"--quantile must be in (0, 1], got {quantile}"))
    if sim == "rotorpy":
        from ccgmpc.sim.rotorpy_plant import require_rotorpy
        from ccgmpc.sim.vehicles import VEHICLES
        from ccgmpc.sim.wind import WindError, parse_wind

        if vehicle not in VEHICLES:
            fail(ValueError(f"--vehicle must be one of {', '.join(VEHICLES)}, got {vehicle!r}"))
        try:
            require_rotorpy()
            parse_wind(wind).rotorpy(0.01)
        except (ImportError, WindError) as err:
            fail(err)
    if mission and sim != "rotorpy":
        fail(ValueError("--mission: flies on rotorpy only; use --sim rotorpy or drop it"))
    if mission:
        from ccgmpc.flight.mission import MissionError, load_mission

        for m in mission:
            try:
                load_mission(m)
            except MissionError as err:
                fail(err)
    if residual:
        _check_residual_options(sim, margin, hovers, workers, winds or [])
    path = cached_build(spec)
    if residual:
        calibrate_residual(path, spec, mission, winds, seeds, hovers, margin, workers, fragment,
                           out, vehicle, inner)  # fmt: skip
        return
    try:
        controller = Controller.load(path, time_budget=math.inf)  # simulated, not wall, time
        spec_text = read_artifacts(path).spec_text
    except (CacheError, ValueError) as err:
        fail(err)
    try:
        ticks = steps if steps is not None or mission else HOVER_STEPS
        d = fly_calibration(
            controller, spec_text, sim, runs, ticks, seed, vehicle, wind, mission or None, inner
        )
    except (ValueError, RuntimeError) as err:
        fail(err)
    result = recommend(d, controller, spec_text, quantile)
    result.update(
        {"sim": sim, "vehicle": vehicle if sim == "rotorpy" else None, "wind": wind,
         "inner": inner if sim == "rotorpy" else None}
    )  # fmt: skip
    _print(result)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2))
        typer.echo(f"wrote {out}")


RESIDUAL_WINDS = ("none", "const:3,0,0", "sine:2,0.5")


def _check_residual_options(
    sim: str, margin: float, hovers: int, workers: int, winds: list[str]
) -> None:
    """One-line refusal of the options ``--residual`` cannot fly with."""
    from ccgmpc.sim.wind import WindError, parse_wind

    if sim != "rotorpy":
        fail(ValueError(f"--residual: flies on rotorpy only, got --sim {sim}"))
    if not margin >= 1:
        fail(ValueError(f"--margin must be ≥ 1, got {margin}"))
    if hovers < 0 or workers < 1:
        fail(ValueError(f"--hovers must be ≥ 0 and --workers ≥ 1, got {hovers} and {workers}"))
    for w in winds:
        try:
            parse_wind(w).rotorpy(0.01)
        except WindError as err:
            fail(err)


def calibrate_residual(
    path: Path, spec: Path, missions: list[Path] | None, winds: list[str] | None,
    seeds: list[int] | None, hovers: int, margin: float, workers: int,
    fragment: Path | None, out: Path | None, vehicle: str = "phantom", inner: bool = True,
) -> None:  # fmt: skip
    """``--residual``: fly the calibration of :mod:`ccgmpc.sim.calibration` with the build's
    estimate (W = 1.5, δ = 0.05, λ = 0.3 when it declares none), print and write the fragment
    and whether a robust design exists for it."""
    import yaml

    from ccgmpc.cli.fly import certified_estimate
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.flight.estimator import DEFAULT_BOUND, DEFAULT_GAIN, DEFAULT_RATE
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.calibration import Calibration, calibration_tasks, run_calibration

    artifacts = read_artifacts(path)
    budget = certified_estimate(artifacts) or (DEFAULT_BOUND, DEFAULT_RATE, DEFAULT_GAIN)
    bundled = sorted((Path(__file__).resolve().parents[2] / "configs" / "missions").glob("*.yaml"))
    tasks = calibration_tasks(
        str(path), [str(m) for m in (missions or bundled)], winds or list(RESIDUAL_WINDS),
        seeds or [0, 1], hovers, budget, vehicle=vehicle, inner=inner,
    )  # fmt: skip
    groups = Controller.load(path, time_budget=math.inf).groups

    def progress(sample: Any, done: int, total: int) -> None:
        worst = np.abs(sample.residual).max(axis=0)
        typer.echo(
            f"[{done}/{total}] {sample.label}: {len(sample.residual)} ticks, "
            f"max |d_e| {np.array2string(worst, precision=3)}, fallback {sample.fallback}"
        )

    result, samples = run_calibration(tasks, groups, margin, workers, progress)
    text = yaml.safe_dump(result.fragment(), default_flow_style=None, sort_keys=False)
    ok, why = design_exists(artifacts.spec_text, result.fragment()["disturbance"])
    typer.echo(
        f"# measured on {result.flights} flights of rotorpy's {vehicle} (inner loop "
        f"{'on' if inner else 'off'}), {result.ticks} ticks "
        f"({result.fallback_ticks} fallback), estimate W, δ, λ = {budget}, "
        f"margin ×{margin:g}\n{text}"
        + ("robust design: exists" if ok else f"robust design: none ({why})")
    )
    if fragment is not None:
        fragment.parent.mkdir(parents=True, exist_ok=True)
        fragment.write_text(f"# ccgmpc calibrate {spec} --residual (margin ×{margin:g})\n" + text)
        typer.echo(f"wrote {fragment}")
    if out is not None:
        from dataclasses import asdict

        out.parent.mkdir(parents=True, exist_ok=True)
        per_flight = [
            {"label": s.label, **asdict(Calibration.of([s], groups, 1.0))} for s in samples
        ]
        document = {**asdict(result), "design_exists": ok, "design_reason": why,
                    "flown_budget": budget, "per_flight_unscaled": per_flight}  # fmt: skip
        out.write_text(json.dumps(document, indent=2))
        typer.echo(f"wrote {out}")


__all__ = [
    "EXIT_BAD_INPUT",
    "calibrate",
    "calibrate_residual",
    "design_exists",
    "fly_calibration",
    "recommend",
]
