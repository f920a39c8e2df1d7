"""Calibrate the residual D and the estimate rate δ over many rotorpy flights.

A flight with the external-acceleration estimate â runs the error dynamics
e_{k+1} = A e_k + B u_k + d_e,k with the residual

    d_e,k = d_k − E â_k + S (â_{k+1} − â_k)        (:func:`ccgmpc.sim.mismatch.residual`),

d_k = x_{k+1} − A x_k − B u_k the realised mismatch of the true state.  The
certificate covers the flight iff d_e,k ∈ D, ‖â_k‖∞ ≤ W and ‖â_{k+1} − â_k‖∞ ≤ δ
at every tick.  The external acceleration the tick shows is, as the estimator
reads it (:mod:`ccgmpc.flight.estimator`), y_k = E_pv⁺ d_k,pv; it carries the
thrust and attitude lag too, so its raw per-tick change is noise.  The change the
estimate must be allowed is that of the estimator's own low-pass without the rate
limit, ŷ_0 = y_0, ŷ_{k+1} = ŷ_k + λ (y_k − ŷ_k) (:func:`low_pass`).

Over a sample of flights (:func:`calibration_tasks`: the given missions and hover
flights to a setpoint 2 m up from a position drawn in the region of attraction S_J,
for every wind and seed, flown by :func:`fly_sample` on the executor of
:mod:`ccgmpc.sim.montecarlo`), :meth:`Calibration.of` states, per component i,

    h_i = m · max_k |d_e,k,i|                 (the residual box, margin m ≥ 1),
    δ   = m · max_k ‖ŷ_{k+1} − ŷ_k‖∞          (the rate the estimate needs to follow),
    W   = m · max_k ‖y_k‖∞                    (the bound it needs),

and, since the estimate's own step (up to δ) enters the acceleration rows of d_e,
the acceleration half-widths are at least m · max_k |d_k,a,i| + δ.  The residual
itself depends on the δ the flights ran with (a slower estimate lags further), so
a new δ calls for a new calibration with it: the fragment is a measurement, not a
certificate (``ccgmpc build`` certifies the design for it, or refuses it).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ccgmpc.flight.estimator import DEFAULT_GAIN
from ccgmpc.sim import mismatch

HOVER_ALTITUDE = 2.0
HOVER_FENCE = 20.0
HOVER_CLEARANCE = 0.5
"""m: how far above the ground the lowest start of a hover flight is (:func:`hover_altitude`)."""
"""Half-width (m) of the geofence box of a hover flight, around its setpoint."""


@dataclass(frozen=True)
class FlightSample:
    """One calibration flight: its ``label`` (mission or hover, wind, seed), the residual rows
    d_e,0 … d_e,T−1, the realised d_k, the external accelerations y_k and its fallback ticks."""

    label: str
    residual: np.ndarray
    realised: np.ndarray
    external: np.ndarray
    fallback: int


def external_acceleration(
    d: npt.ArrayLike, A: npt.ArrayLike, acceleration: Sequence[int]
) -> np.ndarray:
    """y_k = E_pv⁺ d_k,pv per row of ``d`` (module docstring; E = (A − I) S)."""
    from ccgmpc.flight.estimator import effect_matrix

    rows = np.atleast_2d(np.asarray(d, dtype=float))
    E = effect_matrix(A, tuple(acceleration))
    pv = [i for i in range(E.shape[0]) if i not in set(acceleration)]
    return rows[:, pv] @ np.linalg.pinv(E[pv]).T


def low_pass(y: npt.ArrayLike, gain: float) -> np.ndarray:
    """ŷ_0 = y_0, ŷ_{k+1} = ŷ_k + λ (y_k − ŷ_k) for the rows y_0 … y_{T−1} (T rows; λ = gain)."""
    rows = np.atleast_2d(np.asarray(y, dtype=float))
    out = np.empty_like(rows)
    if len(rows):
        out[0] = rows[0]
    for k in range(1, len(rows)):
        out[k] = out[k - 1] + gain * (rows[k - 1] - out[k - 1])
    return out


@dataclass(frozen=True)
class Calibration:
    """The residual box ``box`` (quantity → per-axis half-widths), the estimate ``rate`` δ and
    ``bound`` W with the ``margin`` m applied, the unscaled maxima they come from (and the
    raw y_k's largest step, for comparison), and the sample's size (module docstring)."""

    margin: float
    box: dict[str, list[float]]
    rate: float
    bound: float
    residual_max_abs: dict[str, list[float]]
    realised_acceleration_max_abs: list[float]
    external_max_step: float
    external_raw_max_step: float
    external_max_abs: float
    flights: int
    ticks: int
    fallback_ticks: int

    @classmethod
    def of(
        cls,
        samples: Sequence[FlightSample],
        groups: Mapping[str, Sequence[int]],
        margin: float = 1.2,
        gain: float = DEFAULT_GAIN,
    ) -> Calibration:
        """The calibration of ``samples`` with margin ``margin`` ≥ 1 and the estimator's
        low-pass gain λ = ``gain`` (module docstring)."""
        if not samples:
            raise ValueError("no calibration flights")
        if not (np.isfinite(margin) and margin >= 1.0):
            raise ValueError(f"margin must be a number ≥ 1, got {margin!r}")
        d_e = np.vstack([s.residual for s in samples])
        d = np.vstack([s.realised for s in samples])
        steps = [_max_step(low_pass(s.external, gain)) for s in samples]
        raw = max(_max_step(s.external) for s in samples)
        y_max = max(float(np.abs(s.external).max(initial=0.0)) for s in samples)
        slices = mismatch.component_slices(d_e.shape[1], groups)
        worst = {q: np.abs(d_e[:, list(idx)]).max(axis=0) for q, idx in slices.items()}
        acc = list(slices["acceleration"])
        d_a = np.abs(d[:, acc]).max(axis=0)
        rate = margin * float(max(steps))
        box = {q: (margin * w).tolist() for q, w in worst.items()}
        box["acceleration"] = np.maximum(
            margin * worst["acceleration"], margin * d_a + rate
        ).tolist()
        return cls(
            float(margin), box, rate, margin * y_max,
            {q: w.tolist() for q, w in worst.items()}, d_a.tolist(), float(max(steps)), raw, y_max,
            len(samples), len(d_e), sum(s.fallback for s in samples),
        )  # fmt: skip

    def fragment(self) -> dict:
        """The spec fragment: ``disturbance: {box: ..., estimate: {bound: W, rate: δ}}``."""
        return {
            "disturbance": {
                "box": {q: [float(v) for v in h] for q, h in self.box.items()},
                "estimate": {"bound": self.bound, "rate": self.rate},
            }
        }


def _max_step(y: np.ndarray) -> float:
    """max_k ‖y_{k+1} − y_k‖∞ (0 for fewer than two rows)."""
    return float(np.abs(np.diff(y, axis=0)).max(initial=0.0))


def hover_altitude(controller: object) -> float:
    """h = max(HOVER_ALTITUDE, z_max + HOVER_CLEARANCE), z_max the largest downward position
    offset (NED +z) of the sets S_0 … S_J and the terminal set: every start a hover flight
    can draw from the region of attraction, and every position the robust sequence lets it
    take towards the hover point, is then HOVER_CLEARANCE above the ground."""
    c = controller
    down = np.eye(c.n_x)[[c.groups.get("position", (0, 1, 2))[2]]]  # type: ignore[attr-defined]
    sets = [*c.sequence, c.terminal]  # type: ignore[attr-defined]
    z_max = max(float(region.support(down)[0]) for region in sets)
    return max(HOVER_ALTITUDE, z_max + HOVER_CLEARANCE)


def hover_mission_text(
    offset: npt.ArrayLike, max_ticks: int, altitude: float = HOVER_ALTITUDE
) -> str:
    """A NED mission from r + ``offset`` (position, m) to the hover r = (0, 0, −altitude)."""
    p = np.asarray(offset, dtype=float)[:3]
    r = np.array([0.0, 0.0, -altitude])
    start = ", ".join(f"{v:.6g}" for v in r + p)
    lo, hi = r - HOVER_FENCE, np.append(r[:2] + HOVER_FENCE, 0.0)  # NED: z ≤ 0 above ground
    return (
        "frame: ned\n"
        f"geofence: {{min: [{', '.join(map(str, lo))}], max: [{', '.join(map(str, hi))}]}}\n"
        f"start: [{start}]\n"
        f"waypoints:\n  - {{position: [{', '.join(map(str, r))}]}}\n"
        f"max_ticks: {max_ticks}\n"
    )


def calibration_tasks(
    cache: str,
    missions: Sequence[str],
    winds: Sequence[str],
    seeds: Sequence[int],
    hovers: int,
    budget: tuple[float, ...],
    ticks: tuple[int, int, int, int] = (900, 100, 30, 50),
    vehicle: str = "phantom",
    inner: bool = True,
) -> list[tuple[object, ...]]:
    """The flights of a calibration, each (cache, label, mission text, wind, seed, budget,
    ticks, vehicle, inner): every mission file and ``hovers`` hover flights per seed (starts
    drawn from S_J with ``default_rng(seed)``, about the hover point of
    :func:`hover_altitude`), for every wind and seed, on rotorpy's
    ``vehicle`` with the inner loop on or off.  ``ticks`` = (max ticks of a mission, of a
    hover, hold ticks after the goal, pre-flight hover ticks)."""
    from pathlib import Path

    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import start_state

    controller = Controller.load(cache, time_budget=float("inf"))
    altitude = hover_altitude(controller) if hovers else HOVER_ALTITUDE
    flights: list[tuple[str, str, int]] = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        flights += [(Path(m).stem, Path(m).read_text(encoding="utf-8"), seed) for m in missions]
        for i in range(hovers):
            offset = start_state(controller, "interior", rng)
            flights.append((f"hover{i}", hover_mission_text(offset, ticks[1], altitude), seed))
    return [
        (cache, f"{name} {wind} {seed}", text, wind, seed, budget, ticks, vehicle, inner)
        for name, text, seed in flights for wind in winds
    ]  # fmt: skip


def fly_sample(
    cache: str, label: str, mission_text: str, wind: str, seed: int,
    budget: tuple[float, ...], ticks: tuple[int, int, int, int], vehicle: str = "phantom",
    inner: bool = True,
) -> FlightSample:  # fmt: skip
    """Fly one calibration task on rotorpy's ``vehicle`` (the inner loop on or off, the
    estimate with ``budget`` (W, δ) or (W, δ, λ) after a pre-flight hover) and return its
    :class:`FlightSample`; run on a worker."""
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.flight.estimator import EstimatorConfig
    from ccgmpc.flight.loop import fly, make_plant, preflight_estimate
    from ccgmpc.flight.mission import parse_mission
    from ccgmpc.plant.interface import PlantContext
    from ccgmpc.plant.vehicle import Vehicle
    from ccgmpc.runtime import Controller

    artifacts = read_artifacts(cache)
    controller = Controller.from_artifacts(artifacts, time_budget=float("inf"))
    model = Vehicle.from_artifacts(artifacts)
    mission = parse_mission(mission_text, label.split()[0])
    estimator = EstimatorConfig(*budget)
    options = {"vehicle": vehicle, "wind": wind, "inner": "on" if inner else "off"}
    context = PlantContext(controller, model, "none", np.random.default_rng(seed), options)
    plant = make_plant("rotorpy", context)
    max_ticks = ticks[0] if not label.startswith("hover") else ticks[1]
    initial = preflight_estimate(controller, model, mission, plant, estimator, ticks[3])
    log = fly(
        controller, model, mission, plant, plant_name="rotorpy", max_ticks=max_ticks,
        hold_ticks=ticks[2], estimator=estimator, initial_estimate=initial,
    )  # fmt: skip
    _, flight = plant.flight_report(controller, log)  # type: ignore[attr-defined]
    acc = mismatch.component_slices(controller.n_x, controller.groups)["acceleration"]
    d = mismatch.realised(flight.states, flight.inputs, controller.A, controller.B)
    return FlightSample(
        label,
        mismatch.residual(d, flight.estimates, controller.A, acc),
        d,
        external_acceleration(d, controller.A, acc),
        log.violations["fallback"],
    )


def run_calibration(
    tasks: list[tuple[object, ...]],
    groups: Mapping[str, Sequence[int]],
    margin: float,
    workers: int,
    progress: object = None,
) -> tuple[Calibration, list[FlightSample]]:
    """Fly ``tasks`` with :func:`fly_sample` on :func:`ccgmpc.sim.montecarlo.execute`'s local
    process pool (``workers`` processes) and calibrate the flights with ``margin``."""
    from ccgmpc.sim.montecarlo import execute

    samples: list[FlightSample] = []

    def finished(sample: FlightSample) -> None:
        samples.append(sample)
        if callable(progress):
            progress(sample, len(samples), len(tasks))

    execute(tasks, finished, "local", workers, None, run=fly_sample)
    samples.sort(key=lambda s: s.label)
    return Calibration.of(samples, groups, margin), samples
