"""Yardsticks for a flown path: the distance to the path, and the time a jerk-limited
profile needs through the same waypoints.

**Distance to the path.**  For a polyline P = [w₀, w₁, …, w_n] and a point p,
dist(p, P) = min_i min_{t∈[0,1]} ‖p − (w_i + t (w_{i+1} − w_i))‖, the projection on
each segment clipped to it.  The RMS of dist over a flight measures how far the
vehicle strayed from the route itself, not from a setpoint that runs ahead of it.

**The jerk-limited reference time.**  Along a leg of direction w (unit) the vehicle
is limited by

* speed V(w) = min(V_mission, min_i v̄_i/|w_i|), the mission's speed and the spec's
  velocity box;
* acceleration a(w) = √(R² − g²(1 − w₃²)) − g|w₃|, the largest a with both ±a w in
  the thrust ball ‖a − g e₃‖ ≤ R = Tmax/m (thesis eq. 4.5; NED, so w₃ > 0 is down):
  the roots of ‖t w − g e₃‖² = R² are t = g w₃ ± √(g²w₃² + R² − g²);
* jerk r_U = T̃Ω/m (eq. 4.9): the ℓ2 ball of U bounds the jerk along w by r_U.

The reference time is the sum over the legs of the time-optimal rest-to-rest profile
under these three limits (ruckig; at rest at every waypoint, as the governor brings
the setpoint to rest at each corner).  For a leg long enough to cruise, with
V ≥ a²/j, that time is L/V + V/a + a/j.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise
from types import ModuleType

import numpy as np
import numpy.typing as npt

from ccgmpc.plant.vehicle import Vehicle


def path_distance(points: npt.ArrayLike, polyline: npt.ArrayLike) -> np.ndarray:
    """dist(p, P) of every row p of ``points`` to the polyline ``polyline`` (rows)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    w = np.atleast_2d(np.asarray(polyline, dtype=float))
    if w.shape[0] == 1:
        return np.linalg.norm(p - w[0], axis=1)
    best = np.full(p.shape[0], np.inf)
    for a, b in pairwise(w):
        d = b - a
        length2 = float(d @ d)
        t = np.zeros(p.shape[0]) if length2 == 0 else np.clip((p - a) @ d / length2, 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - (a + t[:, None] * d), axis=1))
    return best


@dataclass(frozen=True)
class LegLimits:
    """Speed (m/s), acceleration (m/s²) and jerk (m/s³) limits along one leg."""

    speed: float
    acceleration: float
    jerk: float


def leg_limits(
    direction: npt.ArrayLike, vehicle: Vehicle, velocity_max: npt.ArrayLike, max_speed: float
) -> LegLimits:
    """The limits along the unit ``direction`` (NED) of a leg (module docstring)."""
    w = np.asarray(direction, dtype=float)
    w = w / np.linalg.norm(w)
    box = np.asarray(velocity_max, dtype=float)
    along = [box[i] / abs(w[i]) for i in range(3) if abs(w[i]) > 1e-12]
    R, g = vehicle.max_thrust / vehicle.mass, vehicle.g
    disc = R**2 - g**2 * (1 - w[2] ** 2)
    acceleration = float(np.sqrt(disc) - g * abs(w[2])) if disc > 0 else 0.0
    if acceleration <= 0:
        raise ValueError(f"the thrust ball allows no acceleration along {w.tolist()}")
    return LegLimits(min(float(max_speed), *along), acceleration, vehicle.jerk_radius)


def rest_to_rest_time(length: float, limits: LegLimits) -> float:
    """The time-optimal duration of a rest-to-rest move of ``length`` m (ruckig)."""
    ruckig = _ruckig()
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [float(length)]
    inp.current_velocity = inp.current_acceleration = [0.0]
    inp.target_velocity = inp.target_acceleration = [0.0]
    inp.max_velocity = [limits.speed]
    inp.max_acceleration = [limits.acceleration]
    inp.max_jerk = [limits.jerk]
    trajectory = ruckig.Trajectory(1)
    result = ruckig.Ruckig(1).calculate(inp, trajectory)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise RuntimeError(f"ruckig found no profile for a {length:.3g} m leg ({result})")
    return float(trajectory.duration)


def jerk_limited_time(
    start: npt.ArrayLike,
    waypoints: npt.ArrayLike,
    vehicle: Vehicle,
    velocity_max: npt.ArrayLike,
    max_speed: float,
) -> float:
    """The jerk-limited reference time from ``start`` through ``waypoints`` (NED rows)."""
    points = np.vstack([np.asarray(start, dtype=float), np.atleast_2d(waypoints)])
    total = 0.0
    for a, b in pairwise(points):
        length = float(np.linalg.norm(b - a))
        if length > 1e-9:
            total += rest_to_rest_time(length, leg_limits(b - a, vehicle, velocity_max, max_speed))
    return total


def _ruckig() -> ModuleType:
    try:
        import ruckig
    except ImportError:
        raise ImportError(
            "the jerk-limited reference time needs ruckig: pip install -e '.[sim]'"
        ) from None
    return ruckig
