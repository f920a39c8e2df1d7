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

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from ccgmpc.data.artifacts import Artifacts

Frame = Literal["ned", "enu"]
FRAMES: tuple[Frame, ...] = ("ned", "enu")
_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_FRD = np.diag([1.0, -1.0, -1.0])
_E3 = np.array([0.0, 0.0, 1.0])
MIN_THRUST_ACCELERATION = 1e-6
"""‖a_T‖ below this (m/s², free fall) leaves the thrust axis undefined."""


@dataclass(frozen=True)
class Vehicle:
    """Physical parameters of a spec's quadrotor, SI units (thesis eq. 4.5–4.9).

    ``mass`` m (kg), ``g`` (m/s²), ``max_thrust`` Tmax (N, eq. 4.5),
    ``rate_thrust`` T̃ (N, eq. 4.9), ``max_rate`` Ω (rad/s).
    """

    mass: float
    g: float
    max_thrust: float
    rate_thrust: float
    max_rate: float

    def __post_init__(self) -> None:
        for name in ("mass", "g", "max_thrust", "rate_thrust", "max_rate"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"vehicle.{name} must be a positive finite number, got {value!r}")
        if self.rate_thrust > self.max_thrust:
            raise ValueError(
                f"vehicle.rate_thrust {self.rate_thrust} N exceeds max_thrust {self.max_thrust} N"
            )

    @property
    def hover_thrust(self) -> float:
        """m g, the thrust of hover (a = 0)."""
        return self.mass * self.g

    @property
    def jerk_radius(self) -> float:
        """r_U = T̃Ω/m, the radius of U (eq. 4.9)."""
        return self.rate_thrust * self.max_rate / self.mass

    @classmethod
    def from_facts(cls, facts: Mapping[str, Any]) -> Vehicle:
        """The vehicle of the spec facts a build stores (``Artifacts.spec_facts``).

        The facts are what the build's spec parser read, so no YAML is parsed here
        and this module stays build-free.  ValueError when the spec is not a 3-axis
        triple integrator with mass, max_thrust, rate_thrust and max_rate.
        """
        vehicle = facts.get("vehicle")
        if facts.get("kind") != "triple_integrator" or facts.get("axes") != 3 or not vehicle:
            raise ValueError(
                "system: flight needs a 3-axis triple_integrator spec; "
                "use system: {kind: triple_integrator, axes: 3}"
            )
        values = {
            name: vehicle.get(name) for name in ("mass", "max_thrust", "rate_thrust", "max_rate")
        }
        for name, value in values.items():
            if value is None:
                raise ValueError(
                    f"vehicle.{name}: missing; flight needs the physical vehicle (mass, "
                    "max_thrust, rate_thrust, max_rate), not acceleration_box/input_radius"
                )
        return cls(g=float(vehicle["g"]), **{k: float(val) for k, val in values.items()})  # type: ignore[arg-type]

    @classmethod
    def from_artifacts(cls, artifacts: Artifacts) -> Vehicle:
        """The vehicle of a build (see :meth:`from_facts`)."""
        return cls.from_facts(artifacts.spec_facts)


@dataclass(frozen=True, eq=False)
class CTBR:
    """Collective thrust and body rates, the command of most autopilots (PX4 offboard).

    ``thrust`` (N): the collective thrust to hold at the end of the tick,
    m ‖a + Ts u − (0, 0, g)‖, clipped to [0, Tmax]; ``thrust_rate`` (N/s):
    Ṫ = m e_Tᵀ u; ``body_rates`` (rad/s, shape (3,)): (p, q, r) in the FRD body frame.
    """

    thrust: float
    thrust_rate: float
    body_rates: np.ndarray

    def __post_init__(self) -> None:
        rates = np.array(self.body_rates, dtype=float, copy=True)
        rates.setflags(write=False)
        object.__setattr__(self, "body_rates", rates)

    @property
    def roll_pitch_rate(self) -> float:
        """‖(p, q)‖ (rad/s), the quantity eq. 4.9 bounds by Ω while T ≥ T̃."""
        return float(np.hypot(self.body_rates[0], self.body_rates[1]))


def enu_to_ned(vec: npt.ArrayLike) -> np.ndarray:
    """World vector(s) ENU → NED: (e, n, u) ↦ (n, e, −u); rows for an (k, 3) array."""
    return np.asarray(vec, dtype=float) @ _ENU_NED.T


def ned_to_enu(vec: npt.ArrayLike) -> np.ndarray:
    """World vector(s) NED → ENU, the inverse (and same) map of :func:`enu_to_ned`."""
    return np.asarray(vec, dtype=float) @ _ENU_NED.T


def rotation_matrix(attitude: npt.ArrayLike) -> np.ndarray:
    """A body-to-world rotation matrix from a unit quaternion [w, x, y, z] or a 3×3 matrix.

    The quaternion is normalised; ValueError for any other shape, a zero or
    non-finite quaternion, or a matrix that is not a rotation (RᵀR ≠ I or det ≠ 1).
    """
    q = np.asarray(attitude, dtype=float)
    if not np.isfinite(q).all():
        raise ValueError("attitude has non-finite entries")
    if q.shape == (4,):
        n = float(np.linalg.norm(q))
        if n < 1e-9:
            raise ValueError("attitude quaternion is zero")
        w, x, y, z = q / n
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
    if q.shape == (3, 3):
        if not np.allclose(q.T @ q, np.eye(3), atol=1e-6) or np.linalg.det(q) < 0:
            raise ValueError("attitude matrix is not a rotation (needs RᵀR = I, det R = 1)")
        return q.copy()
    raise ValueError(
        f"attitude must be a quaternion [w, x, y, z] or a 3×3 matrix, got shape {q.shape}"
    )


def quaternion(R: npt.ArrayLike) -> np.ndarray:
    """The unit quaternion [w, x, y, z] (w ≥ 0) of a rotation matrix (Shepperd's method)."""
    M = rotation_matrix(R)
    t = np.trace(M)
    candidates = np.array([t, M[0, 0], M[1, 1], M[2, 2]])
    i = int(np.argmax(candidates))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [s / 4, (M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s]
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + 2 * M[0, 0] - t)
        q = [(M[2, 1] - M[1, 2]) / s, s / 4, (M[0, 1] + M[1, 0]) / s, (M[0, 2] + M[2, 0]) / s]
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 + 2 * M[1, 1] - t)
        q = [(M[0, 2] - M[2, 0]) / s, (M[0, 1] + M[1, 0]) / s, s / 4, (M[1, 2] + M[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + 2 * M[2, 2] - t)
        q = [(M[1, 0] - M[0, 1]) / s, (M[0, 2] + M[2, 0]) / s, (M[1, 2] + M[2, 1]) / s, s / 4]
    out = np.asarray(q)
    return out if out[0] >= 0 else -out


def enu_to_ned_attitude(attitude: npt.ArrayLike) -> np.ndarray:
    """R_NED/FRD = M R_ENU/FLU F for a body(FLU)-to-ENU attitude (quaternion or matrix)."""
    return _ENU_NED @ rotation_matrix(attitude) @ _FLU_FRD


def ned_to_enu_attitude(attitude: npt.ArrayLike) -> np.ndarray:
    """R_ENU/FLU = M R_NED/FRD F, the inverse of :func:`enu_to_ned_attitude`."""
    return _ENU_NED @ rotation_matrix(attitude) @ _FLU_FRD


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
