"""The vehicle interface: from a flight-stack estimate to x, and from the jerk u to a CTBR command.

**Frames.**  The translation model (thesis eq. 3.26b) is m v̇ = m g z_I − T R z_I,
and its admissible accelerations form the ball ‖a − (0, 0, g)‖ ≤ Tmax/m of
eq. 4.5, centred at +g on the third axis.  Gravity therefore points along +z:
the model frame is z-down (NED: north, east, down) and the body frame is FRD
(forward, right, down) with the thrust along −z_B.  The state x = [p; v; a]
holds the total acceleration a = p̈ = v̇, and the thrust acceleration is

    a_T = a − (0, 0, g) = −(T/m) z_B,    z_B = R e₃,                    (eq. 3.26b)

so hover at x = 0 means a = 0, a_T = (0, 0, −g), T = m g, z_B = e₃ (level).
The jerk is u = ȧ = ȧ_T.  An ENU simulator (east, north, up world; FLU body,
thrust along +z_B) converts with the involutions M (swap x and y, negate z) for
world vectors and F = diag(1, −1, −1) for body vectors: R_NED/FRD = M R_ENU/FLU F.

**Flatness.**  Differentiating a_T = −(T/m) z_B with ż_B = R (ω × e₃) =
q x_B − p y_B (body rates ω = (p, q, r) in FRD) gives

    u = −(Ṫ/m) z_B − (T/m) (q x_B − p y_B),

hence, with e_T = −z_B the thrust axis,

    Ṫ = m e_Tᵀ u,   p = (m/T) y_Bᵀ u,   q = −(m/T) x_Bᵀ u             (eq. 4.8)

and ‖(p, q)‖ = (m/T) ‖u⊥‖, u⊥ the component of u orthogonal to the thrust
axis.  With ‖u‖ ≤ T̃Ω/m (eq. 4.9) the roll/pitch rate is at most (T̃/T) Ω,
i.e. at most Ω while T ≥ T̃.  The yaw rate r = ψ̇ (e₃ᵀ z_B) turns the heading
at ψ̇ about the vertical when the vehicle is level.  Over one tick the model's
a moves linearly, a(t) = a + t u, so the thrust to hold at the end of the tick
is exactly T⁺ = m ‖a + Ts u − (0, 0, g)‖.

Build-free: imports numpy only (no YAML parser, no cvxpy, no build code).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ccgmpc.plant.frames import FRAMES, Frame, enu_to_ned, enu_to_ned_attitude, rotation_matrix
from ccgmpc.plant.vehicle import CTBR, Vehicle

_E3 = np.array([0.0, 0.0, 1.0])
MIN_THRUST_ACCELERATION = 1e-6
"""‖a_T‖ below this (m/s², free fall) leaves the thrust axis undefined."""


def state_from_estimate(
    p: npt.ArrayLike,
    v: npt.ArrayLike,
    attitude: npt.ArrayLike,
    thrust: float,
    vehicle: Vehicle,
    frame: Frame = "ned",
) -> np.ndarray:
    """The model state x = [p; v; a] ∈ R⁹ (NED) of a flight-stack estimate.

    ``p``, ``v`` world position and velocity; ``attitude`` the body-to-world
    rotation (quaternion [w, x, y, z] or 3×3 matrix); ``thrust`` the collective
    thrust T (N).  ``frame="ned"``: NED world, FRD body; ``"enu"``: ENU world,
    FLU body.  a = (0, 0, g) − (T/m) z_B in NED (module docstring).
    """
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    pos, vel = _vector3(p, "p"), _vector3(v, "v")
    if not (np.isfinite(thrust) and thrust >= 0):
        raise ValueError(f"thrust must be a non-negative finite number of N, got {thrust!r}")
    if frame == "enu":
        pos, vel, R = enu_to_ned(pos), enu_to_ned(vel), enu_to_ned_attitude(attitude)
    else:
        R = rotation_matrix(attitude)
    a = vehicle.g * _E3 - (float(thrust) / vehicle.mass) * R[:, 2]
    return np.concatenate([pos, vel, a])


def command_from_jerk(
    u: npt.ArrayLike,
    x: npt.ArrayLike,
    vehicle: Vehicle,
    Ts: float,
    yaw_rate: float = 0.0,
    *,
    yaw: float = 0.0,
    attitude: npt.ArrayLike | None = None,
) -> CTBR:
    """The CTBR command realising the jerk u from the state x (NED) by differential flatness.

    The thrust axis e_T = a_T/‖a_T‖ follows from x; the heading that completes
    the body frame is ``yaw`` ψ (x_C = (cos ψ, sin ψ, 0)), or the body x axis of
    ``attitude`` (NED/FRD, quaternion or matrix) when given: y_B = z_B × x_C /
    ‖z_B × x_C‖, x_B = y_B × z_B.  Then Ṫ = m e_Tᵀu, p = (m/T) y_Bᵀu,
    q = −(m/T) x_Bᵀu (eq. 4.8), r = ψ̇ e₃ᵀz_B, and the thrust to hold at the end of
    the tick is m ‖a + Ts u − (0, 0, g)‖ (clipped to [0, Tmax]).  ValueError for
    bad shapes, non-finite values or ‖a_T‖ < 1e-6 m/s² (free fall).
    """
    uu, xv = _vector3(u, "u"), np.asarray(x, dtype=float)
    if xv.shape != (9,) or not np.isfinite(xv).all():
        raise ValueError(f"x must be a finite state [p; v; a] of length 9, got shape {xv.shape}")
    if not (np.isfinite(Ts) and Ts > 0) or not np.isfinite(yaw_rate) or not np.isfinite(yaw):
        raise ValueError(f"Ts must be positive, yaw and yaw_rate finite: {Ts}, {yaw}, {yaw_rate}")
    m, g = vehicle.mass, vehicle.g
    a_T = xv[6:9] - g * _E3
    n = float(np.linalg.norm(a_T))
    if n < MIN_THRUST_ACCELERATION:
        raise ValueError(f"x: the thrust acceleration ‖a − (0,0,g)‖ = {n:.1e} m/s² (free fall)")
    e_T = a_T / n
    heading = (
        np.array([np.cos(yaw), np.sin(yaw), 0.0])
        if attitude is None
        else rotation_matrix(attitude)[:, 0]
    )
    x_B, y_B, z_B = _complete_frame(-e_T, heading).T
    T = m * n
    rates = np.array([(m / T) * (y_B @ uu), -(m / T) * (x_B @ uu), yaw_rate * float(z_B[2])])
    thrust = float(np.clip(m * np.linalg.norm(a_T + Ts * uu), 0.0, vehicle.max_thrust))
    return CTBR(thrust, float(m * (e_T @ uu)), rates)


def body_frame(x: npt.ArrayLike, vehicle: Vehicle, yaw: float = 0.0) -> np.ndarray:
    """The body-to-world rotation (NED/FRD) with z_B = −a_T/‖a_T‖ and heading ``yaw``."""
    a_T = np.asarray(x, dtype=float)[6:9] - vehicle.g * _E3
    return _complete_frame(-a_T / np.linalg.norm(a_T), np.array([np.cos(yaw), np.sin(yaw), 0.0]))


def _complete_frame(z_B: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """[x_B y_B z_B] with y_B = z_B × h/‖z_B × h‖ and x_B = y_B × z_B (h the heading; a
    heading parallel to z_B is replaced by a perpendicular one)."""
    y_B = np.cross(z_B, heading)
    if np.linalg.norm(y_B) < 1e-9:
        y_B = np.cross(z_B, np.roll(heading, 1) + _E3)
    y_B /= np.linalg.norm(y_B)
    return np.column_stack([np.cross(y_B, z_B), y_B, z_B])


def _vector3(value: npt.ArrayLike, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return arr
