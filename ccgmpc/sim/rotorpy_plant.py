"""The controller on rotorpy's nonlinear multirotor: a plant in model coordinates.

One tick of length Ts, from the estimate x_k handed to the controller:

1. u_k = the controller's jerk; :func:`~ccgmpc.flight.vehicle.command_from_jerk`
   turns it into a CTBR command (collective thrust T_cmd at the end of the tick,
   its rate Ṫ = m z_Bᵀu, body rates ω_cmd);
2. rotorpy integrates its rigid-body, rotor and drag dynamics over the tick in
   n ≥ Ts·``sim_rate`` sub-steps with its ``cmd_ctbr`` abstraction, the wind
   updated every sub-step.  With an inner loop (``inner`` gains,
   :mod:`ccgmpc.flight.inner`) each sub-step's command comes from it, given the
   plan a(t) = a_k + t u_k of the estimate x_k and the true attitude, body rates
   and rotor thrust at the sub-step's start; without one the body rates are held
   (zero-order hold) and the thrust command is ramped, T(t) = T_cmd − Ṫ (Ts − t),
   sampled at each sub-step's midpoint;
3. the true state is mapped to model coordinates by
   :func:`~ccgmpc.flight.vehicle.state_from_estimate` (position and velocity in
   NED, attitude body FRD → NED, the rotors' collective thrust k_η Σ ω_i²).

rotorpy's world is east-north-up with a forward-left-up body; the conversions
are those of :mod:`ccgmpc.flight.vehicle` (R_NED,FRD = M R_ENU,FLU F), and body
rates map as ω_FLU = diag(1, −1, −1) ω_FRD.  The heading that completes the body
frame of the command is the vehicle's own (its true attitude).

Estimate options, so users can see what breaks: ``noise`` σ adds zero-mean
Gaussian noise of σ times the unit of each state (m, m/s, m/s²) to the estimate;
``delay`` = 1 hands the controller the previous tick's estimate.  The
mismatch d_k is always computed on the true states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ccgmpc.flight.inner import InnerGains, InnerLoop, TickPlan
from ccgmpc.flight.vehicle import body_frame, command_from_jerk, state_from_estimate
from ccgmpc.plant.frames import enu_to_ned_attitude, ned_to_enu, ned_to_enu_attitude
from ccgmpc.plant.interface import Estimate
from ccgmpc.plant.vehicle import CTBR
from ccgmpc.sim.vehicles import SimVehicle
from ccgmpc.sim.wind import WindSpec

ROTORPY_INSTALL = "the rotorpy simulator is an extra: pip install 'ccgmpc[sim]'"
MIN_SIM_RATE = 100.0
_FLU_FRD = np.array([1.0, -1.0, -1.0])
"""Body rates FRD ↔ FLU (an involution): ω_FLU = diag(1, −1, −1) ω_FRD."""


def require_rotorpy() -> None:
    """Raise :class:`ImportError` with the one-line install hint when rotorpy is missing."""
    try:
        import rotorpy.vehicles.multirotor  # noqa: F401
    except ImportError:
        raise ImportError(ROTORPY_INSTALL) from None


def tick_substeps(Ts: float, sim_rate: float) -> tuple[int, float]:
    """(n, Ts/n): the fewest simulator sub-steps per tick Ts at ``sim_rate`` Hz or faster."""
    n = max(1, math.ceil(Ts * sim_rate - 1e-9))
    return n, Ts / n


def rotor_thrust(params: Any, state: dict) -> float:
    """The collective thrust k_η Σ ω_i² (N) of a rotorpy state."""
    return float(params["k_eta"] * np.sum(state["rotor_speeds"] ** 2))


def model_state(params: Any, state: dict, model_vehicle: Any) -> np.ndarray:
    """x ∈ R⁹ (model coordinates, NED) of a rotorpy state: ``state_from_estimate`` of its
    position, velocity, attitude and rotor thrust in rotorpy's ENU/FLU frames."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(state["q"]).as_matrix()
    return state_from_estimate(
        state["x"], state["v"], R, rotor_thrust(params, state), model_vehicle, frame="enu"
    )


@dataclass(frozen=True, eq=False)
class Telemetry:
    """What the plant recorded: one row per tick k (``true_states`` has T+1 rows).

    ``inputs`` the jerk u_k of each tick (for the mismatch d_k),
    ``thrust`` the largest collective rotor thrust over each tick's sub-steps (N),
    ``thrust_cmd`` the largest commanded thrust over the tick, ``rates`` the
    largest roll/pitch rate ‖(ω_x, ω_y)‖ over the tick's sub-steps (rad/s),
    ``rates_cmd`` the largest commanded ‖(ω_x, ω_y)‖ over the sub-steps.
    ``min_thrust`` the smallest rotor thrust over the tick's sub-steps (N).
    """

    true_states: np.ndarray
    inputs: np.ndarray
    thrust: np.ndarray
    thrust_cmd: np.ndarray
    rates: np.ndarray
    rates_cmd: np.ndarray
    min_thrust: np.ndarray


class RotorpyPlant:
    """rotorpy's ``Multirotor`` driven by CTBR commands from the jerk (module docstring)."""

    def __init__(
        self,
        vehicle: SimVehicle,
        model_vehicle: object,
        Ts: float,
        wind: WindSpec | None = None,
        sim_rate: float = 200.0,
        noise: float = 0.0,
        delay: int = 0,
        seed: int | None = None,
        inner: InnerGains | None = None,
    ) -> None:
        require_rotorpy()
        from rotorpy.vehicles.multirotor import Multirotor

        if sim_rate < MIN_SIM_RATE:
            raise ValueError(f"sim_rate must be ≥ {MIN_SIM_RATE:g} Hz, got {sim_rate}")
        if delay not in (0, 1):
            raise ValueError(f"delay must be 0 or 1 ticks, got {delay}")
        if not (math.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise must be a non-negative number, got {noise}")
        self.vehicle = vehicle
        self.model_vehicle = model_vehicle
        self.Ts = float(Ts)
        self.substeps, self.dt = tick_substeps(self.Ts, sim_rate)
        self.inner = None if inner is None else InnerLoop(model_vehicle, self.dt, inner)  # type: ignore[arg-type]
        self.noise = float(noise)
        self.delay = int(delay)
        self.rng = np.random.default_rng(seed)
        if seed is not None:
            np.random.seed(seed)  # rotorpy's Dryden filter draws from numpy's global generator
        self.wind_spec = wind or WindSpec("none")
        self._params = dict(vehicle.params)
        self._sim = Multirotor(self._params, control_abstraction="cmd_ctbr", aero=True)
        self._wind = None
        self._state: dict | None = None
        self.t = 0.0

    # ------------------------------------------------------------------ frames
    def _attitude_ned(self, state: dict) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        return enu_to_ned_attitude(Rotation.from_quat(state["q"]).as_matrix())

    def _thrust(self, state: dict) -> float:
        return rotor_thrust(self._params, state)

    def model_state(self, state: dict) -> np.ndarray:
        """x ∈ R⁹ (model coordinates) of a rotorpy state dict."""
        return model_state(self._params, state, self.model_vehicle)

    def _initial_state(self, x0: np.ndarray, yaw: float) -> dict:
        """The rotorpy state, body rates zero and heading ``yaw``, whose model state is x0."""
        from scipy.spatial.transform import Rotation

        v = self.model_vehicle
        thrust = v.mass * float(np.linalg.norm(x0[6:9] - np.array([0.0, 0.0, v.g])))
        R = ned_to_enu_attitude(body_frame(x0, v, yaw))
        w = self.vehicle.rotor_speed(thrust)
        return {
            "x": ned_to_enu(x0[0:3]),
            "v": ned_to_enu(x0[3:6]),
            "q": Rotation.from_matrix(R).as_quat(),
            "w": np.zeros(3),
            "wind": np.zeros(3),
            "rotor_speeds": np.full(self._params["num_rotors"], w),
        }

    # ------------------------------------------------------------------ loop
    def reset(self, x0: npt.ArrayLike, yaw: float = 0.0) -> None:
        """Place the vehicle at model state x0 (NED) with heading ``yaw`` (rad), rates zero.

        The wind belongs to the world, not to one flight: it is made at the first reset (at
        that altitude) and it and its clock carry on across later resets, so a mission flown
        after a pre-flight hover on the same plant meets the gust where the hover left it
        instead of a gust restarted at phase zero."""
        x = np.asarray(x0, dtype=float)
        if x.shape != (9,) or not np.isfinite(x).all():
            raise ValueError(f"x0 must be a finite vector of length 9, got {x0!r}")
        if self._wind is None:
            self._wind = self.wind_spec.rotorpy(self.dt, max(float(-x[2]), 0.5))
        self._state = self._initial_state(x, float(yaw))
        if self.inner is not None:
            self.inner.reset()
        self._true = [self.model_state(self._state)]
        self._estimates = [self._observe(self._state)]
        self._inputs: list[np.ndarray] = []
        self._thrusts: list[float] = []
        self._thrust_cmd: list[float] = []
        self._rates: list[float] = []
        self._rates_cmd: list[float] = []
        self._min_thrust: list[float] = []

    def _observe(self, state: dict) -> Any:

        x = self.model_state(state)
        if self.noise:
            x = x + self.noise * self.rng.standard_normal(x.shape)
        R = self._attitude_ned(state)
        return Estimate(x, float(np.arctan2(R[1, 0], R[0, 0])), R)

    def estimate(self) -> Any:
        """The estimate (x, heading, attitude) handed to the controller: the latest, or the
        previous tick's with ``delay`` = 1."""
        if self._state is None:
            raise RuntimeError("call reset(x0) before estimate()")
        return self._estimates[max(0, len(self._estimates) - 1 - self.delay)]

    def flight_report(
        self, controller: Any, log: Any, certified: tuple[float, ...] | None = None
    ) -> tuple[dict, Flight]:
        """(:func:`summarize` of the flight a mission loop flew, the flight) for ``ccgmpc fly``;
        ``certified`` the estimate budget (W, δ[, λ]) the build certifies (None: none)."""
        estimates = None if log.estimator is None else log.estimates
        moving = log.reference_states is not None
        references = log.reference_states if moving else log.references
        flight = flight_of(self, references, tuple(t.mode for t in log.ticks), estimates)
        if moving:
            flight = replace(flight, feedforward=log.feedforward[: len(flight.inputs)])
        budget = None if log.estimator is None else (log.estimator.bound, log.estimator.rate)
        velocity_max = None
        if moving:
            velocity_max = velocity_limits(controller) + np.abs(references[:, 3:6]).max(axis=0)
        report = summarize(
            flight, controller, self.model_vehicle, velocity_max, budget=budget,
            certified=certified,
        )  # fmt: skip
        return report, flight

    def advance(self, command: Any) -> None:
        """Fly one tick under ``command`` (its CTBR; its jerk u is recorded for the mismatch)."""
        self.fly_ctbr(command.ctbr, command.u)

    def fly_ctbr(self, cmd: Any, u: npt.ArrayLike) -> None:
        """Hold the body rates of the CTBR ``cmd`` and ramp its thrust over one tick."""
        if self._state is None or self._wind is None:
            raise RuntimeError("call reset(x0) before advance()")
        state = self._state
        plan = (
            None
            if self.inner is None
            else TickPlan.of_tick(self.estimate().x, cmd, u, self.model_vehicle.g)
        )
        peak_rate, peak_thrust, low_thrust, peak_cmd = 0.0, 0.0, math.inf, -math.inf
        peak_rate_cmd = 0.0
        for i in range(self.substeps):
            sub = self._substep_command(cmd, plan, i * self.dt, state)
            state["wind"] = np.asarray(self._wind.update(self.t, state["x"]), dtype=float)
            control = {"cmd_thrust": sub.thrust, "cmd_w": sub.body_rates * _FLU_FRD}
            state = self._sim.step(state, control, self.dt)
            self.t += self.dt
            peak_rate = max(peak_rate, float(np.linalg.norm(state["w"][:2])))
            now = self._thrust(state)
            low_thrust, peak_thrust = min(low_thrust, now), max(peak_thrust, now)
            peak_cmd = max(peak_cmd, sub.thrust)
            peak_rate_cmd = max(peak_rate_cmd, sub.roll_pitch_rate)
        self._state = state
        true = self.model_state(state)
        if not np.isfinite(true).all():
            raise RuntimeError(f"the simulated vehicle diverged at t = {self.t:.2f} s")
        self._true.append(true)
        self._estimates.append(self._observe(state))
        self._inputs.append(np.asarray(u, dtype=float).copy())
        self._thrusts.append(peak_thrust)
        self._thrust_cmd.append(peak_cmd)
        self._rates.append(peak_rate)
        self._rates_cmd.append(peak_rate_cmd)
        self._min_thrust.append(low_thrust)

    def _substep_command(self, cmd: CTBR, plan: TickPlan | None, t: float, state: dict) -> CTBR:
        """The command held over the sub-step from t: the tick's rates and the thrust ramp
        T_cmd − Ṫ (Ts − t_mid) without an inner loop, else the inner loop's command."""
        if plan is None or self.inner is None:
            t_mid = t + 0.5 * self.dt
            return CTBR(cmd.thrust - cmd.thrust_rate * (self.Ts - t_mid), 0.0, cmd.body_rates)
        return self.inner.command(
            plan, t, self._attitude_ned(state), state["w"] * _FLU_FRD, self._thrust(state)
        )

    def telemetry(self) -> Telemetry:
        """Everything recorded since the last :meth:`reset`."""
        return Telemetry(
            np.array(self._true), np.array(self._inputs).reshape(-1, 3),
            np.array(self._thrusts), np.array(self._thrust_cmd),
            np.array(self._rates), np.array(self._rates_cmd), np.array(self._min_thrust),
        )  # fmt: skip


@dataclass(frozen=True, eq=False)
class Flight:
    """A closed-loop flight: true states x_0 … x_T (model coordinates, absolute),
    the inputs u_0 … u_{T−1}, the setpoint r_k held at each tick (T+1 rows, the
    last repeated), the plant's telemetry, the sampling time and, when the flight
    ran one, the external-acceleration estimates â_0 … â_T (T+1 rows).  Along a planned
    reference ``setpoints`` holds the whole x̄_k (T+1, 9) and ``feedforward`` its jerk j̄_k
    (T, 3), so ``inputs − feedforward`` is the controller's u_e."""

    states: np.ndarray
    inputs: np.ndarray
    setpoints: np.ndarray
    telemetry: Telemetry
    Ts: float
    modes: tuple[str, ...]
    estimates: np.ndarray | None = None
    feedforward: np.ndarray | None = None

    def errors(self) -> np.ndarray:
        """x_k − x̄_k with x̄_k = [r_k; 0; −â_k] (â = 0 without estimates), or x̄_k the planned
        reference shifted by −â_k: the coordinates the controller regulates."""
        out = self.states.copy()
        out[:, : self.setpoints.shape[1]] -= self.setpoints
        if self.estimates is not None:
            out[:, 6:9] += self.estimates
        return out


def hold(
    controller: object,
    plant: RotorpyPlant,
    x0: npt.ArrayLike,
    setpoint: npt.ArrayLike,
    steps: int,
) -> Flight:
    """Hover at r for ``steps`` ticks: u_k = controller.step(x̂_k − [r; 0; 0], k).

    The guarantee covers the flight when x0 − [r; 0; 0] lies in the region of
    attraction and every d_k ∈ D; longer hops need the reference governor.
    """

    r = np.asarray(setpoint, dtype=float)
    ref = np.concatenate([r, np.zeros(6)])
    plant.reset(x0)
    modes = []
    for k in range(steps):
        est = plant.estimate()
        res = controller.step(est.x - ref, k)  # type: ignore[attr-defined]
        modes.append(res.mode)
        cmd = command_from_jerk(
            res.u,
            est.x,
            plant.model_vehicle,
            plant.Ts,
            attitude=est.attitude,  # type: ignore[arg-type]
        )
        plant.fly_ctbr(cmd, res.u)
    tel = plant.telemetry()
    return Flight(
        tel.true_states, tel.inputs, np.tile(r, (steps + 1, 1)), tel,
        plant.Ts, tuple(modes),
    )  # fmt: skip


GOAL_RADIUS = 0.1
"""The goal is reached when ‖p − goal‖ ≤ 0.1 m and ‖v‖ ≤ 0.1 m/s for the rest of the flight."""


def time_to_goal(
    positions: np.ndarray, velocities: np.ndarray, goal: np.ndarray, dt: float
) -> float | None:
    """The first time after which ‖p − goal‖ ≤ GOAL_RADIUS and ‖v‖ ≤ GOAL_RADIUS hold to the end."""
    inside = (np.linalg.norm(positions - goal, axis=1) <= GOAL_RADIUS) & (
        np.linalg.norm(velocities, axis=1) <= GOAL_RADIUS
    )
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return float((outside[-1] + 1 if len(outside) else 0) * dt)


def limit_figures(
    velocities: np.ndarray,
    thrust: np.ndarray,
    rates: np.ndarray,
    vehicle: object,
    velocity_max: npt.ArrayLike,
) -> dict:
    """Largest |v_i|, thrust and roll/pitch rate against the spec's limits, and how often each is
    exceeded (samples with |v_i| > v_max,i, T > Tmax, ‖(ω_x, ω_y)‖ > Ω)."""
    vmax = np.asarray(velocity_max, dtype=float)
    v = vehicle
    return {
        "max_abs_velocity": np.abs(velocities).max(axis=0).tolist(),
        "velocity_limit": vmax.tolist(),
        "velocity_exceeded": int((np.abs(velocities) > vmax * (1 + 1e-6)).any(axis=1).sum()),
        "max_thrust": float(thrust.max(initial=0.0)),
        "thrust_limit": float(v.max_thrust),  # type: ignore[attr-defined]
        "thrust_exceeded": int((thrust > v.max_thrust * (1 + 1e-6)).sum()),  # type: ignore[attr-defined]
        "min_thrust": float(thrust.min(initial=np.inf)),
        "rate_thrust": float(v.rate_thrust),  # type: ignore[attr-defined]
        "max_rate": float(rates.max(initial=0.0)),
        "rate_limit": float(v.max_rate),  # type: ignore[attr-defined]
        "rate_exceeded": int((rates > v.max_rate * (1 + 1e-6)).sum()),  # type: ignore[attr-defined]
    }


def summarize(
    flight: Flight,
    controller: object,
    vehicle: object,
    velocity_max: npt.ArrayLike | None = None,
    budget: tuple[float, float] | None = None,
    certified: tuple[float, ...] | None = None,
) -> dict:
    """The per-run figures: the certificate report of :func:`ccgmpc.sim.mismatch.certificate`
    (the residual mismatch against D, the estimates against ``budget`` (W, δ) and the build's
    ``certified`` budget), X and U violations by the true state, limits, goal reached and
    time to goal, RMS tracking error ‖p − r‖ (module docstrings)."""
    from ccgmpc.sim import mismatch

    c = controller
    err = flight.errors()
    d = mismatch.realised(flight.states, flight.inputs, c.A, c.B)  # type: ignore[attr-defined]
    report = mismatch.certificate(
        d,
        flight.estimates,
        c.A,
        c.D,
        getattr(c, "groups", None),
        budget,
        certified,  # type: ignore[attr-defined]
    )
    tol = 1e-6
    x_viol = sum(not c.X.contains(e, tol) for e in err)  # type: ignore[attr-defined]
    own = flight.inputs if flight.feedforward is None else flight.inputs - flight.feedforward
    u_viol = sum(not c.U.contains(u, tol) for u in own)  # type: ignore[attr-defined]
    tel = flight.telemetry
    goal = flight.setpoints[-1, :3]
    ttg = time_to_goal(flight.states[:, 0:3], flight.states[:, 3:6], goal, flight.Ts)
    rms = float(np.sqrt(np.mean(np.sum(err[:, 0:3] ** 2, axis=1))))
    return {
        "ticks": len(flight.inputs),
        "fallback_ticks": flight.modes.count("fallback"),
        "goal_reached": ttg is not None,
        "time_to_goal": ttg,
        "rms_tracking_error": rms,
        "violations_X": int(x_viol),
        "violations_U": int(u_viol),
        "limits": limit_figures(
            flight.states[:, 3:6],
            tel.thrust,
            tel.rates,
            vehicle,
            velocity_limits(c) if velocity_max is None else velocity_max,
        ),
        "mismatch": report,
    }


def velocity_limits(controller: Any) -> np.ndarray:
    """The velocity half-widths of X: its support function in ±e_i on the velocity axes."""
    idx = controller.groups.get("velocity", (3, 4, 5))
    E = np.eye(controller.n_x)[list(idx)]
    return np.minimum(controller.X.support(E), controller.X.support(-E))


def flight_of(
    plant: RotorpyPlant,
    references: npt.ArrayLike,
    modes: tuple[str, ...],
    estimates: npt.ArrayLike | None = None,
) -> Flight:
    """The :class:`Flight` a mission loop flew on ``plant``, with the setpoint r_k and, when
    given, the estimate â_k of each tick (T+1 rows each)."""
    tel = plant.telemetry()
    T = len(tel.inputs)
    refs = np.asarray(references, dtype=float)[: T + 1]
    refs = np.vstack([refs, np.repeat(refs[-1:], T + 1 - len(refs), axis=0)])
    est = None if estimates is None else np.asarray(estimates, dtype=float)[: T + 1]
    return Flight(tel.true_states, tel.inputs, refs, tel, plant.Ts, tuple(modes[:T]), est)


def make_plant(context: Any) -> RotorpyPlant:
    """The ``rotorpy`` factory of ``ccgmpc fly --sim rotorpy``.

    Options (text, None for the default): ``vehicle`` (phantom), ``wind`` (none),
    ``noise`` σ (0), ``delay`` ticks (0), ``sim_rate`` Hz (200), ``inner`` on or off
    (on: the inner attitude and thrust loop of :mod:`ccgmpc.flight.inner` runs at
    ``sim_rate`` with the gains of :func:`inner_gains`; off: the tick's CTBR command is
    held).  The seed comes from the context's random generator.
    """
    from ccgmpc.sim.vehicles import VEHICLES, load_vehicle
    from ccgmpc.sim.wind import parse_wind

    if getattr(context, "disturbance", "none") != "none":
        raise ValueError(
            f"--disturbance {context.disturbance} draws d ∈ D for the linear plant; on rotorpy "
            "the disturbance is the real one: use --wind and --noise"
        )
    try:
        require_rotorpy()
    except ImportError as err:
        raise ValueError(f"--sim rotorpy: {err}") from None
    opts = {k: v for k, v in context.options.items() if v is not None}
    unknown = sorted(set(opts) - {"vehicle", "wind", "noise", "delay", "sim_rate", "inner"})
    if unknown:
        raise ValueError(f"--{unknown[0]}: not an option of --sim rotorpy")
    name = opts.get("vehicle", "phantom")
    if name not in VEHICLES:
        raise ValueError(f"--vehicle must be one of {', '.join(VEHICLES)}, got {name!r}")

    def number(key: str, default: float) -> float:
        try:
            value = float(opts.get(key, default))
        except ValueError:
            raise ValueError(f"--{key} must be a number, got {opts[key]!r}") from None
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"--{key} must be a non-negative number, got {value}")
        return value

    wind = parse_wind(opts.get("wind", "none"))
    wind.rotorpy(0.01)  # fails now, not mid-flight, when Dryden's torch is missing
    delay = number("delay", 0)
    if delay not in (0, 1):
        raise ValueError(f"--delay must be 0 or 1 ticks, got {opts['delay']}")
    inner = opts.get("inner", "on")
    if inner not in ("on", "off"):
        raise ValueError(f"--inner must be on or off, got {inner!r}")
    sim = load_vehicle(name)
    return RotorpyPlant(
        sim, context.vehicle, context.controller.Ts,
        wind, sim_rate=number("sim_rate", 200.0),
        noise=number("noise", 0.0), delay=int(delay),
        seed=int(context.rng.integers(2**31 - 1)),
        inner=inner_gains(sim) if inner == "on" else None,
    )  # fmt: skip


def inner_gains(vehicle: SimVehicle) -> InnerGains:
    """The inner loop's gains for rotorpy's ``vehicle``: :meth:`InnerGains.for_vehicle` of its
    rate-loop gain k_w (rotorpy's default 1 s⁻¹ when unset) and motor time constant τ_m."""
    return InnerGains.for_vehicle(vehicle.params.get("k_w", 1.0), vehicle.params["tau_m"])


def report_lines(summary: dict) -> list[str]:
    """The summary lines of :func:`summarize`: true-state checks, limits and the mismatch."""
    lim, mm = summary["limits"], summary["mismatch"]
    ttg = summary["time_to_goal"]
    widths = mm["D_half_widths"] or {}
    acc_out = mm["outside_D_acceleration_fraction"]
    return [
        guarantee_line(mm, summary["fallback_ticks"]),
        f"true state: X violations {summary['violations_X']}, U violations "
        f"{summary['violations_U']}; goal (‖p − goal‖, ‖v‖ ≤ {GOAL_RADIUS:g}) "
        + (f"held from {ttg:.1f} s" if ttg is not None else "NOT reached")
        + f"; RMS ‖p − r‖ {summary['rms_tracking_error']:.3f} m",
        f"largest thrust {lim['max_thrust']:.2f} N (Tmax {lim['thrust_limit']:g}), smallest "
        f"{lim['min_thrust']:.2f} N (T̃ {lim['rate_thrust']:g}), largest roll/pitch rate "
        f"{lim['max_rate']:.3f} rad/s (Ω {lim['rate_limit']:.3f}); over a limit: "
        f"v {lim['velocity_exceeded']}, T {lim['thrust_exceeded']}, rate {lim['rate_exceeded']}",
        "mismatch max |d| "
        + ", ".join(
            f"{q} {v:.3g}" + (f" (D ±{max(widths[q]):.3g})" if q in widths else "")
            for q, v in mm["max_abs"].items()
        )
        + "; residual "
        + ", ".join(f"{q} {v:.3g}" for q, v in mm["residual_max_abs"].items())
        + f"; ticks with residual ∉ D {100 * mm['outside_D_fraction']:.1f} %"
        + (f" (acceleration part alone {100 * acc_out:.1f} %)" if acc_out is not None else ""),
    ]


def guarantee_line(mismatch: dict, fallback: int = 0) -> str:
    """One line: whether the certificate covered this flight, and if not, why; ``fallback``
    ticks (no certified answer in the time budget, or a solver failure) are named too."""
    est = mismatch["estimate"]
    reasons = []
    if mismatch["outside_D_fraction"]:
        reasons.append(f"residual ∉ D on {100 * mismatch['outside_D_fraction']:.1f} % of ticks")
    if est is not None:
        if not est["certified"]:
            reasons.append(
                f"the build does not certify the estimate (W {est['bound']:g}, δ {est['rate']:g})"
            )
        for key, what in (
            ("outside_bound_fraction", "|â| > W"),
            ("outside_rate_fraction", "|Δâ| > δ"),
        ):
            if est[key]:
                reasons.append(f"{what} on {100 * est[key]:.1f} % of ticks")
    lost = f"; but {fallback} fallback ticks (no certified answer in time)" if fallback else ""
    if mismatch["guarantee_held"]:
        held = "guarantee HELD for this flight: every residual in D" + (
            "" if est is None else ", |â| ≤ W and |Δâ| ≤ δ at every tick"
        )
        return held + lost
    return "guarantee NOT covered for this flight: " + "; ".join(reasons) + lost


def plot_traces(flight: Flight, vehicle: Any, path: str | Path) -> Path:
    """Thrust and roll/pitch rate per tick against Tmax, T̃ and Ω (PNG at ``path``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tel = flight.telemetry
    t = np.arange(1, len(tel.thrust) + 1) * flight.Ts
    fig, (ax_t, ax_w) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax_t.plot(t, tel.thrust, label="largest thrust in the tick")
    ax_t.plot(t, tel.min_thrust, label="smallest thrust in the tick")
    ax_t.axhline(vehicle.max_thrust, color="r", lw=1, label="Tmax")
    ax_t.axhline(vehicle.rate_thrust, color="r", lw=1, ls=":", label="T̃")
    ax_t.set(ylabel="thrust (N)")
    ax_t.legend(loc="best")
    ax_w.plot(t, tel.rates, label="largest ‖(ω_x, ω_y)‖ in the tick")
    ax_w.plot(t, tel.rates_cmd, "--", label="commanded")
    ax_w.axhline(vehicle.max_rate, color="r", lw=1, label="Ω")
    ax_w.set(xlabel="t (s)", ylabel="roll/pitch rate (rad/s)")
    ax_w.legend(loc="best")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
