"""The anchor: rotorpy's own SE3 geometric controller along its own minimum-snap trajectory.

It flies the same vehicle, wind and waypoints as the MPC, so the two can be
compared side by side (``scripts/compare_anchor.py``).  The controller is
rotorpy's ``SE3Control`` with its default gains (position kp = (6.5, 6.5, 15),
kd = (4, 4, 9); attitude gains from the vehicle parameters), commanding rotor
speeds at every simulator step; the reference is rotorpy's ``MinSnap``
polynomial through the start and the waypoints, with its time allocation at
``v_avg`` (default 1 m/s, rotorpy's).  The straight path between waypoints is
first cut into pieces of at most 5 m (:data:`MAX_SEGMENT`): on long segments
rotorpy's min-snap QP is badly conditioned (coefficients of t⁷ over tens of
seconds) and its solution strays far off the path — on a climb-and-traverse with
waypoints 8 m up and a 30 m leg it climbed to 47 m.  The extra keyframes lie on
the path and leave the velocity free, so the trajectory is still rotorpy's
minimum-snap polynomial through the waypoints.
Neither knows the spec's limits: the figures report the largest velocity,
thrust and rate against them.

The recorded states are in model coordinates (NED, a from the rotors' thrust and
the attitude), sampled every Ts, so the figures are computed as for the MPC.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np
import numpy.typing as npt

from ccgmpc.plant.frames import enu_to_ned, ned_to_enu
from ccgmpc.sim.rotorpy_plant import (
    limit_figures,
    model_state,
    require_rotorpy,
    rotor_thrust,
    tick_substeps,
    time_to_goal,
)
from ccgmpc.sim.vehicles import SimVehicle
from ccgmpc.sim.wind import WindSpec

MAX_SEGMENT = 5.0
"""m: the longest straight piece between min-snap keyframes (module docstring)."""


def keyframes(points: np.ndarray, max_segment: float = MAX_SEGMENT) -> np.ndarray:
    """The polyline through ``points`` (rows) with pieces of at most ``max_segment``; repeated
    points (a mission starting at its first waypoint) are dropped."""
    out = [points[0]]
    for a, b in pairwise(points):
        n = int(np.ceil(np.linalg.norm(b - a) / max_segment))
        out += [a + (b - a) * (i / n) for i in range(1, n + 1)]
    return np.array(out)


@dataclass(frozen=True, eq=False)
class AnchorFlight:
    """States x_0 … x_T every Ts (model coordinates), the min-snap reference positions at the
    same instants, the largest thrust and roll/pitch rate over each tick's sub-steps."""

    states: np.ndarray
    reference: np.ndarray
    thrust: np.ndarray
    rates: np.ndarray
    Ts: float
    duration: float


def fly_anchor(
    vehicle: SimVehicle,
    model_vehicle: object,
    start: npt.ArrayLike,
    waypoints: npt.ArrayLike,
    Ts: float,
    steps: int,
    wind: WindSpec | None = None,
    sim_rate: float = 200.0,
    v_avg: float = 1.0,
    v_max: float = 10.0,
    seed: int | None = None,
) -> AnchorFlight:
    """Fly SE3Control along MinSnap(start, waypoints…) for ``steps`` ticks of Ts (NED inputs)."""
    require_rotorpy()
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.trajectories.minsnap import MinSnap
    from rotorpy.vehicles.multirotor import Multirotor

    if seed is not None:
        np.random.seed(seed)
    p0 = np.asarray(start, dtype=float)
    points = np.vstack([p0, np.atleast_2d(np.asarray(waypoints, dtype=float))])
    try:
        traj = MinSnap(ned_to_enu(keyframes(points)), v_avg=v_avg, v_max=v_max, verbose=False)
    except (TypeError, ValueError) as err:  # its QP returned no solution (None) or was singular
        raise RuntimeError(
            f"rotorpy's min-snap found no trajectory at v_avg = {v_avg:.3g} m/s, "
            f"v_max = {v_max:.3g} m/s ({err}); try another --anchor-speed"
        ) from None
    params = dict(vehicle.params)
    sim = Multirotor(params, control_abstraction="cmd_motor_speeds", aero=True)
    ctrl = SE3Control(params)
    n_sub, dt = tick_substeps(Ts, sim_rate)
    hover = vehicle.rotor_speed(vehicle.mass * 9.81)
    state = {
        "x": ned_to_enu(p0), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, hover),
    }  # fmt: skip
    blow = (wind or WindSpec("none")).rotorpy(dt, max(float(-p0[2]), 0.5))

    def model(s: dict) -> np.ndarray:
        return model_state(params, s, model_vehicle)

    states, ref, thrust, rates = [model(state)], [enu_to_ned(traj.update(0.0)["x"])], [], []
    t = 0.0
    for _ in range(steps):
        peak_T, peak_w = 0.0, 0.0
        for _ in range(n_sub):
            state["wind"] = np.asarray(blow.update(t, state["x"]), dtype=float)
            control = ctrl.update(t, state, traj.update(t))
            state = sim.step(state, control, dt)
            t += dt
            peak_T = max(peak_T, rotor_thrust(params, state))
            peak_w = max(peak_w, float(np.linalg.norm(state["w"][:2])))
        states.append(model(state))
        ref.append(enu_to_ned(traj.update(t)["x"]))
        thrust.append(peak_T)
        rates.append(peak_w)
    duration = float(np.sum(getattr(traj, "delta_t", [0.0])))
    return AnchorFlight(
        np.array(states), np.array(ref), np.array(thrust), np.array(rates), Ts, duration
    )


def anchor_summary(flight: AnchorFlight, model_vehicle: object, velocity_max: npt.ArrayLike,
                   goal: npt.ArrayLike) -> dict:  # fmt: skip
    """Time to goal, RMS error against the min-snap reference, limits (as for the MPC)."""
    x = flight.states
    ttg = time_to_goal(x[:, 0:3], x[:, 3:6], np.asarray(goal, dtype=float), flight.Ts)
    rms = float(np.sqrt(np.mean(np.sum((x[:, 0:3] - flight.reference) ** 2, axis=1))))
    return {
        "ticks": len(x) - 1,
        "goal_reached": ttg is not None,
        "time_to_goal": ttg,
        "rms_tracking_error": rms,
        "limits": limit_figures(
            x[:, 3:6], flight.thrust, flight.rates, model_vehicle, velocity_max
        ),
    }
