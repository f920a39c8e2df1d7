"""Fly a mission: the closed loop of governor, controller and vehicle interface on a plant.

One tick k, with the plant's estimate (x, ψ) and, when the loop runs an
:class:`~ccgmpc.flight.estimator.AccelerationEstimator`, the estimate â_k of the
external acceleration (else â_k = 0):

1. the :class:`~ccgmpc.flight.governor.ReferenceGovernor` decides r (and the
   certified index m) from x − [0; 0; −â_k];
2. the controller computes u for e = x − x̄ at tick J − max(m, 1), with the
   equilibrium x̄ = [r; 0; −â_k] (hover at r against â_k: A x̄ − x̄ = −E â_k, E the
   one-tick effect of an external acceleration, so a constant one that â_k has
   found leaves no steady offset);
3. :func:`~ccgmpc.flight.vehicle.command_from_jerk` turns u into a CTBR
   command, with yaw rate ψ̇ = clip(ψ_ref − ψ, ±Ω) (1/s gain, wrapped error);
4. the plant advances one Ts under :class:`Command` (u, CTBR, x̄ and the set
   e⁺ must lie in);
5. the estimator takes the realised mismatch x_{k+1} − A x_k − B u_k of the
   estimates and moves â to â_{k+1} (‖â‖∞ ≤ W, ‖Δâ‖∞ ≤ δ; for a box D its step also
   keeps the acceleration rows of the residual in D where the tick's lag lets it:
   :func:`residual_box`).

The error then obeys e⁺ = A e + B u + (d_k − E â_k) + S(â_{k+1} − â_k), S the
acceleration rows: the design's D has to cover the residual d_k − E â_k, and
the estimate's step δ (docs/flight.md).

A plant is anything with ``reset(x0, yaw)``, ``advance(command)`` and
``estimate()`` (:class:`Plant`).  Plants are made by name from
:data:`PLANTS`: a factory ``f(context: PlantContext) -> Plant``, given as an
object or as ``"module:function"`` (imported on first use, so optional
simulators cost nothing until asked for).  :func:`register_plant` adds one.
``"linear"`` is :class:`LinearPlant`, the design model x⁺ = A x + B u + d with
the disturbance laws of ``ccgmpc run``.
"""

from __future__ import annotations

import csv
import importlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ccgmpc.flight.estimator import AccelerationEstimator, EstimatorConfig
from ccgmpc.flight.governor import ReferenceGovernor, ReferencePath
from ccgmpc.flight.mission import Mission
from ccgmpc.flight.vehicle import command_from_jerk
from ccgmpc.plant.disturbance import DISTURBANCES, MEMBERSHIP_TOL, DisturbanceLaw
from ccgmpc.plant.interface import Command, Estimate, Plant, PlantContext, PlantFactory
from ccgmpc.plant.vehicle import Vehicle
from ccgmpc.runtime import Controller
from ccgmpc.runtime.checks import MembershipSolver
from ccgmpc.sets import CCG

YAW_GAIN = 1.0
"""1/s: the yaw rate commanded per radian of heading error (clipped to ±Ω)."""
RATE_TOL = 1e-9
"""Relative slack of the rate check ‖(p, q)‖ ≤ Ω."""


PLANTS: dict[str, PlantFactory | str] = {
    "linear": "ccgmpc.flight.loop:linear_plant",
    "rotorpy": "ccgmpc.sim.rotorpy_plant:make_plant",
}
"""Plant factories by name; a string ``"module:function"`` is imported on first use."""


def register_plant(name: str, factory: PlantFactory | str) -> None:
    """Make ``factory`` available as ``--sim name``."""
    PLANTS[name] = factory


def make_plant(name: str, context: PlantContext) -> Plant:
    """The plant called ``name``; ValueError for an unknown or unavailable one."""
    factory = PLANTS.get(name)
    if factory is None:
        raise ValueError(f"--sim must be one of {', '.join(sorted(PLANTS))}, got {name!r}")
    if isinstance(factory, str):
        module, _, attr = factory.partition(":")
        try:
            factory = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            raise ValueError(f"--sim {name}: the plant is not available ({err})") from None
        PLANTS[name] = factory
    return factory(context)


class LinearPlant:
    """The design model x⁺ = A x + B u + d, d ∈ D drawn by ``disturbance`` (laws of
    :mod:`ccgmpc.sim.linear`; ``worst`` maximises the depth of e⁺ in ``next_region``
    over the vertices of D).  The heading integrates the commanded yaw rate."""

    def __init__(
        self,
        controller: Controller,
        disturbance: str = "none",
        rng: np.random.Generator | None = None,
    ) -> None:
        if disturbance not in DISTURBANCES:
            raise ValueError(
                f"--disturbance must be one of {', '.join(DISTURBANCES)}, got {disturbance!r}"
            )
        self._c = controller
        self._law = DisturbanceLaw(
            controller.D, disturbance, rng if rng is not None else np.random.default_rng()
        )  # type: ignore[arg-type]
        self._solvers: dict[int, MembershipSolver] = {}
        self._x = np.zeros(controller.n_x)
        self._yaw = 0.0
        self.disturbances: list[np.ndarray] = []

    def reset(self, x0: np.ndarray, yaw: float) -> None:
        self._x, self._yaw = np.array(x0, dtype=float), float(yaw)
        self.disturbances = []

    def advance(self, command: Command) -> None:
        c = self._c
        nominal = c.A @ self._x + c.B @ command.u
        depth = self._solver(command.next_region).depth if self._law.kind == "worst" else None
        d = self._law.draw(nominal - command.setpoint, depth)
        self.disturbances.append(d)
        self._x = nominal + d
        self._yaw += c.Ts * float(command.ctbr.body_rates[2])

    def estimate(self) -> Estimate:
        return Estimate(self._x.copy(), self._yaw)

    def _solver(self, target: CCG) -> MembershipSolver:
        key = id(target)
        if key not in self._solvers:
            self._solvers[key] = MembershipSolver(target)
        return self._solvers[key]


def linear_plant(context: PlantContext) -> LinearPlant:
    """The ``linear`` factory; plant options (wind, noise, …) are refused, it has none."""
    given = [name for name, value in context.options.items() if value is not None]
    if given:
        raise ValueError(f"--{given[0]}: not used by --sim linear; drop it or pick another --sim")
    return LinearPlant(context.controller, context.disturbance, context.rng)


@dataclass(frozen=True)
class FlightTick:
    """One tick of a flight (units: m, m/s, N, rad/s, s)."""

    k: int
    mode: str
    index: int | None
    certified_index: int
    s: float
    advanced: bool
    reference: tuple[float, float, float]
    position: tuple[float, float, float]
    error_norm: float
    speed: float
    u_norm: float
    thrust: float
    roll_pitch_rate: float
    yaw_rate: float
    solve_time: float
    in_X: bool
    in_U: bool
    in_geofence: bool
    rate_ok: bool
    status: str
    estimate: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class FlightLog:
    """A flown mission of T ticks: ``ticks``, ``states`` (T+1, 9) the estimates,
    ``references`` (T+1, 3) the setpoint r of each tick (the last row repeats it),
    ``goal_reached_at`` the first tick with r at the final waypoint and e ∈ F, or None,
    ``estimates`` (T+1, 3) the estimate â_k of each tick (the last row â_T, after the
    last tick; zeros without an estimator), ``estimator`` its configuration (None: no
    estimate, â = 0); for a flight along a planned reference (``ccgmpc.flight.tracking``)
    ``reference_states`` (T+1, 9) the reference x̄_k and ``feedforward`` (T, 3) its jerk
    j̄_k (None for the governor's hover setpoints)."""

    mission: str
    plant: str
    disturbance: str
    ticks: tuple[FlightTick, ...]
    states: np.ndarray
    references: np.ndarray
    goal_reached_at: int | None
    path_length: float
    Ts: float
    rate_limit: float
    estimates: np.ndarray
    estimator: EstimatorConfig | None = None
    reference_states: np.ndarray | None = None
    feedforward: np.ndarray | None = None

    @property
    def goal_reached(self) -> bool:
        """True iff the mission ended in the final waypoint's terminal set."""
        return self.goal_reached_at is not None

    @property
    def violations(self) -> dict[str, int]:
        """Ticks with e ∉ X, u ∉ U, p outside the geofence, ‖(p, q)‖ > Ω, fallback steps."""
        t = self.ticks
        return {
            "state": sum(not r.in_X for r in t),
            "input": sum(not r.in_U for r in t),
            "geofence": sum(not r.in_geofence for r in t),
            "rate": sum(not r.rate_ok for r in t),
            "fallback": sum(r.mode == "fallback" for r in t),
        }

    @property
    def constraint_violations(self) -> int:
        """Ticks violating X, U or the geofence (the exit-1 criterion of ``ccgmpc fly``)."""
        v = self.violations
        return v["state"] + v["input"] + v["geofence"]

    def solve_time_percentiles(self) -> dict[str, float | None]:
        """p50, p90, p99 and max of the MPC solve times, in s (None without MPC ticks)."""
        times = np.array([r.solve_time for r in self.ticks if r.mode != "lqr"])
        keys = ("p50", "p90", "p99", "max")
        if times.size == 0:
            return dict.fromkeys(keys)
        values = [*np.percentile(times, [50, 90, 99]), times.max()]
        return {k: float(v) for k, v in zip(keys, values, strict=True)}

    def summary(self) -> dict[str, Any]:
        """The JSON summary: goal flag, tick counts, violations, solve-time percentiles."""
        at = self.goal_reached_at
        return {
            "mission": self.mission,
            "plant": self.plant,
            "disturbance": self.disturbance,
            "goal_reached": self.goal_reached,
            "goal_reached_at_tick": at,
            "goal_reached_at_time": None if at is None else round(at * self.Ts, 9),
            "ticks": len(self.ticks),
            "path_length": self.path_length,
            "advances": sum(r.advanced for r in self.ticks),
            "violations": self.violations,
            "constraint_violations": self.constraint_violations,
            "modes": {m: sum(r.mode == m for r in self.ticks) for m in ("mpc", "lqr", "fallback")},
            "max_roll_pitch_rate": max((r.roll_pitch_rate for r in self.ticks), default=0.0),
            "rate_limit": self.rate_limit,
            "min_thrust": min((r.thrust for r in self.ticks), default=float("nan")),
            "solve_time": self.solve_time_percentiles(),
            "estimator": None if self.estimator is None else asdict(self.estimator),
            "max_abs_estimate": float(np.abs(self.estimates).max(initial=0.0)),
        }

    def write(self, out: str | Path) -> tuple[Path, Path]:
        """Write OUT/ticks.csv (one row per tick) and OUT/summary.json."""
        directory = Path(out)
        directory.mkdir(parents=True, exist_ok=True)
        csv_path, json_path = directory / "ticks.csv", directory / "summary.json"
        rows = [_flat(asdict(r)) for r in self.ticks]
        with csv_path.open("w", newline="", encoding="utf-8") as f:
            names = list(rows[0]) if rows else list(_flat(asdict(_EMPTY_TICK)))
            writer = csv.DictWriter(f, fieldnames=names)
            writer.writeheader()
            writer.writerows(rows)
        json_path.write_text(
            json.dumps(self.summary(), indent=2, default=_plain) + "\n", encoding="utf-8"
        )
        return csv_path, json_path


def _plain(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else str(value)


def _flat(row: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in row.items():
        if isinstance(value, tuple):
            out.update({f"{key}_{axis}": v for axis, v in zip("xyz", value, strict=True)})
        else:
            out[key] = value
    return out


_EMPTY_TICK = FlightTick(
    0, "", None, 0, 0.0, False, (0.0,) * 3, (0.0,) * 3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    True, True, True, True, "",
)  # fmt: skip


class EstimateTrack:
    """The external-acceleration estimate of a flight and the equilibrium shift it makes:
    ``offset`` = x̄ − [r; 0; 0] = −â on the acceleration rows (zero without an estimator),
    ``history`` the −â of every tick so far (the :class:`FlightLog`'s ``estimates``).
    ``plain``: the filter alone, without the one-tick lead of gain 1 and the step limit of a
    box D (the estimator as it was before them, for comparison)."""

    def __init__(
        self,
        controller: Controller,
        estimator: EstimatorConfig | None,
        initial: npt.ArrayLike | None,
        plain: bool = False,
    ) -> None:
        self._A, self._B = controller.A, controller.B
        self._acc = controller.groups.get("acceleration", (6, 7, 8))
        self._observer: AccelerationEstimator | None = None
        if estimator is not None:
            box = None if plain else residual_box(controller, self._acc)
            trend = 0.0 if plain else None
            self._observer = AccelerationEstimator(
                estimator, controller.A, self._acc, initial, box, trend
            )
        self.offset = estimate_offset(self._observer, controller.n_x, self._acc)
        self.history = [-self.offset[list(self._acc)]]

    def update(self, previous: np.ndarray, x: np.ndarray, u: np.ndarray) -> None:
        """After a tick x_k = ``previous`` → x_{k+1} = ``x`` under u: the observer sees the
        realised mismatch x − A x_k − B u, and the shift follows its new â."""
        if self._observer is not None:
            self._observer.update(x - self._A @ previous - self._B @ u)
            self.offset = estimate_offset(self._observer, len(x), self._acc)
        self.history.append(-self.offset[list(self._acc)])


class TickChecks:
    """The checks every flight loop records per tick, on the true state: e ∈ X and u ∈ U
    (independent membership programs, ``MEMBERSHIP_TOL``), the geofence and the rate limit."""

    def __init__(self, controller: Controller, vehicle: Vehicle, mission: Mission) -> None:
        self._in_X, self._in_U = MembershipSolver(controller.X), MembershipSolver(controller.U)
        self._fence = mission.geofence_ned()
        self._max_rate = vehicle.max_rate

    def record(
        self,
        k: int,
        result: Any,
        certified: int,
        s: float,
        advanced: bool,
        reference: np.ndarray,
        x: np.ndarray,
        e: np.ndarray,
        u: np.ndarray,
        ctbr: Any,
        yaw_rate: float,
        estimate: np.ndarray,
    ) -> FlightTick:
        """The :class:`FlightTick` of tick k: state x, error e, the applied u, its CTBR."""
        p = x[:3]
        lo, hi = self._fence
        return FlightTick(
            k, result.mode, result.index, certified, s, advanced, triple(reference), triple(p),
            float(np.linalg.norm(e[:3])), float(np.linalg.norm(x[3:6])),
            float(np.linalg.norm(u)), ctbr.thrust, ctbr.roll_pitch_rate, yaw_rate,
            result.solve_time, self._in_X.depth(e) <= 1 + MEMBERSHIP_TOL,
            self._in_U.depth(result.u) <= 1 + MEMBERSHIP_TOL,
            bool(np.all(p >= lo) and np.all(p <= hi)),
            ctbr.roll_pitch_rate <= self._max_rate * (1 + RATE_TOL), result.status,
            triple(estimate),
        )  # fmt: skip


def mission_path(mission: Mission) -> ReferencePath:
    """The governor's path (NED): start, then the waypoints, with their headings."""
    yaws = mission.yaws_ned()
    return ReferencePath(mission.path_ned(), np.r_[yaws[0], yaws])


def fly(
    controller: Controller,
    vehicle: Vehicle,
    mission: Mission,
    plant: Plant,
    *,
    plant_name: str = "linear",
    disturbance: str = "none",
    max_ticks: int | None = None,
    hold_ticks: int = 0,
    x0: npt.ArrayLike | None = None,
    estimator: EstimatorConfig | None = None,
    initial_estimate: npt.ArrayLike | None = None,
    plain_estimate: bool = False,
) -> FlightLog:
    """Fly ``mission`` on ``plant`` (the tick of the module docstring).

    Starts hovering at the mission start against ``initial_estimate`` (or at
    ``x0``), stops ``hold_ticks`` after the goal (final waypoint, e ∈ F) or after
    ``max_ticks`` (default the mission's).  ``estimator`` runs the external-
    acceleration estimate (None: â = 0, x̄ = [r; 0; 0]; ``plain_estimate``: its filter alone,
    :class:`EstimateTrack`).  A fallback tick (the
    certificate lost, e.g. by a plant outside the model) is recorded and the
    flight goes on; the governor holds r until x − x̄ is back in S_J.  ValueError
    if the start is outside the region of attraction.
    """
    c = controller
    path = mission_path(mission)
    governor = ReferenceGovernor(
        c, path, mission.max_speed, mission.acceptance_radius, mission.max_acceleration
    )
    track = EstimateTrack(c, estimator, initial_estimate, plain_estimate)
    checks = TickChecks(c, vehicle, mission)
    hover = governor.setpoint(path.at(0.0)) + track.offset
    start = hover if x0 is None else np.asarray(x0, dtype=float)
    plant.reset(start, float(path.yaws[0]))
    est = plant.estimate()
    decision = governor.start(est.x - track.offset)
    limit = mission.max_ticks if max_ticks is None else max_ticks
    ticks: list[FlightTick] = []
    states, refs = [est.x.copy()], []
    goal_at: int | None = None
    k = 0
    while k < limit:
        if k > 0:
            decision = governor.decide(est.x - track.offset)
        setpoint = governor.setpoint(decision.reference) + track.offset
        e = est.x - setpoint
        result = c.step(e, k=decision.tick)
        yaw_rate = yaw_rate_command(path.yaw_at(decision.s) - est.yaw, vehicle.max_rate)
        ctbr = command_from_jerk(
            result.u, est.x, vehicle, c.Ts, yaw_rate, yaw=est.yaw, attitude=est.attitude
        )
        next_region = governor.next_region(result)
        certified = decision.index
        governor.record(result)
        ticks.append(
            checks.record(
                k, result, certified, decision.s, decision.advanced, decision.reference, est.x,
                e, result.u, ctbr, yaw_rate, track.history[-1],
            )
        )  # fmt: skip
        refs.append(decision.reference)
        if goal_at is None and governor.finished and in_terminal(c, e, result.mode):
            goal_at = k
        plant.advance(Command(result.u, ctbr, setpoint, next_region, k))
        previous, est = est, plant.estimate()
        track.update(previous.x, est.x, result.u)
        states.append(est.x.copy())
        k += 1
        if goal_at is not None and k > goal_at + hold_ticks:
            break
    refs.append(refs[-1] if refs else path.at(0.0))
    return FlightLog(
        mission.name, plant_name, disturbance, tuple(ticks), np.array(states), np.array(refs),
        goal_at, path.length, c.Ts, vehicle.max_rate, np.array(track.history), estimator,
    )  # fmt: skip


def preflight_estimate(
    controller: Controller,
    vehicle: Vehicle,
    mission: Mission,
    plant: Plant,
    estimator: EstimatorConfig,
    ticks: int,
    plain_estimate: bool = False,
) -> np.ndarray:
    """â after hovering ``ticks`` ticks at the mission's start with the estimate running from
    â = 0: its initialisation before take-off, for :func:`fly`'s ``initial_estimate`` (which
    then starts the plant hovering at x̄ = [r; 0; −â], as the hover left it)."""
    if ticks < 1:
        raise ValueError(f"the pre-flight hover needs at least one tick, got {ticks}")
    start = mission.start if mission.start is not None else mission.waypoints[0].position
    first = mission.waypoints[0].model_copy(update={"position": list(start)})
    hover = mission.model_copy(update={"start": None, "waypoints": [first], "max_speed": None})
    log = fly(
        controller, vehicle, hover, plant, max_ticks=ticks, hold_ticks=ticks, estimator=estimator,
        plain_estimate=plain_estimate,
    )  # fmt: skip
    return log.estimates[-1].copy()


def residual_box(
    controller: Controller, acceleration: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray] | None:
    """(c_a, h_a) of the design's D on the acceleration rows when D is an axis-aligned box
    (:meth:`~ccgmpc.sets.CCG.as_box`), for the estimator's step (None otherwise)."""
    box = controller.D.as_box()
    if box is None:
        return None
    centre, half = box
    rows = list(acceleration)
    return centre[rows], half[rows]


def estimate_offset(
    observer: AccelerationEstimator | None, n_x: int, acceleration: tuple[int, ...]
) -> np.ndarray:
    """x̄ − [r; 0; 0] = −â on the acceleration rows (zero without an estimator)."""
    out = np.zeros(n_x)
    if observer is not None:
        out[list(acceleration)] = -observer.value
    return out


def in_terminal(controller: Controller, e: np.ndarray, mode: str) -> bool:
    """e ∈ F: the step was an LQR step, or e lies in the terminal set (MEMBERSHIP_TOL)."""
    return mode == "lqr" or controller.terminal.contains(e, MEMBERSHIP_TOL)


def yaw_rate_command(error: float, limit: float) -> float:
    """ψ̇ = clip(YAW_GAIN · wrap(error), ±limit), the heading error wrapped to [−π, π)."""
    wrapped = (error + np.pi) % (2 * np.pi) - np.pi
    return float(np.clip(YAW_GAIN * wrapped, -limit, limit))


def triple(v: np.ndarray) -> tuple[float, float, float]:
    """The first three entries as floats (a FlightTick field)."""
    return float(v[0]), float(v[1]), float(v[2])
