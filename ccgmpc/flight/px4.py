"""PX4's conventions: its estimates → the model state x, and a CTBR command → its rates setpoint.

PX4 works in the model's frames (module :mod:`ccgmpc.flight.vehicle`): a z-down world
(NED, or a world-fixed FRD frame of arbitrary heading) and an FRD body whose
thrust acts along −z_B.  The uORB messages (``msg/versioned/*.msg`` of
PX4-Autopilot; the ROS 2 ``px4_msgs`` types carry the same field names) this module
reads or fills:

* ``VehicleOdometry``: ``position`` (m) in ``pose_frame`` (1 NED, 2 FRD world),
  ``q`` = [w, x, y, z] the Hamilton quaternion of the rotation from the FRD body
  to that frame (first value NaN if invalid), ``velocity`` (m/s) in
  ``velocity_frame`` (1 NED, 2 FRD world, 3 FRD body);
* ``VehicleLocalPosition``: ``x, y, z``, ``vx, vy, vz`` and ``ax, ay, az`` (the
  velocity derivative, m/s²) in NED, valid when ``xy_valid``, ``z_valid``,
  ``v_xy_valid`` and ``v_z_valid``;
* ``VehicleAcceleration``: ``xyz``, the specific force f (m/s², gravity
  included, FRD body): f = Rᵀ(a − (0, 0, g)), −g e₃ at hover;
* ``VehicleRatesSetpoint``: ``roll``, ``pitch``, ``yaw`` (rad/s, FRD body rates)
  and ``thrust_body`` ∈ [−1, 1]³, for a multicopter [0, 0, −t] with t the
  normalised throttle demand.  ``timestamp`` and ``reset_integral`` are the
  caller's.

The state x = [p; v; a] holds the total acceleration a = p̈ = v̇, with thrust
acceleration a − (0, 0, g) = −(T/m) z_B (eq. 3.26b).  An odometry message carries
no acceleration, so it needs either a thrust estimate T (N; e.g. the last
throttle through the :class:`ThrustCurve`), giving a = (0, 0, g) − (T/m) R e₃, or
the specific force, giving a = (0, 0, g) + R f.

Onboard-clean: imports numpy, ``ccgmpc.plant`` and ``ccgmpc.flight.vehicle`` only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from ccgmpc.flight.vehicle import state_from_estimate
from ccgmpc.plant.frames import rotation_matrix
from ccgmpc.plant.vehicle import CTBR, Vehicle

POSE_FRAME_NED = 1
POSE_FRAME_FRD = 2
VELOCITY_FRAME_NED = 1
VELOCITY_FRAME_FRD = 2
VELOCITY_FRAME_BODY_FRD = 3
QUATERNION_NORM_TOL = 1e-3
"""| ‖q‖ − 1 | above this rejects a quaternion (a float32 unit quaternion is off by ~1e-7)."""
_E3 = np.array([0.0, 0.0, 1.0])


class Odometry(Protocol):
    """The fields of ``VehicleOdometry`` this module reads (a px4_msgs message, or any object)."""

    pose_frame: int
    position: npt.ArrayLike
    q: npt.ArrayLike
    velocity_frame: int
    velocity: npt.ArrayLike


class LocalPosition(Protocol):
    """The fields of ``VehicleLocalPosition`` this module reads."""

    xy_valid: bool
    z_valid: bool
    v_xy_valid: bool
    v_z_valid: bool
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    ax: float
    ay: float
    az: float


@dataclass(frozen=True)
class ThrustCurve:
    """The collective thrust T(t) = a t² + b t (N) of the normalised throttle t ∈ [0, 1].

    ``a``, ``b`` (N) with b ≥ 0 and 2a + b > 0, so that T′(t) = 2 a t + b, linear in t,
    is positive on (0, 1] and T is strictly increasing from T(0) = 0 to
    ``max_thrust`` T(1) = a + b.  Its inverse on [0, T(1)] is the positive root

        t = 2 T / (b + √(b² + 4 a T)),

    (b² + 4aT ≥ (2a + b)² > 0 there when a < 0).  Fit a and b to thrust-stand data
    (T against throttle), or use :meth:`hover` when PX4's throttle is linear in
    thrust.
    """

    a: float
    b: float

    def __post_init__(self) -> None:
        a, b = _real(self.a), _real(self.b)
        if not (np.isfinite(a) and np.isfinite(b)):
            raise ValueError(f"thrust curve: a and b must be finite, got {self.a!r}, {self.b!r}")
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        if self.b < 0 or 2 * self.a + self.b <= 0:
            raise ValueError(
                f"thrust curve T = a t² + b t must increase on [0, 1] (b ≥ 0, 2a + b > 0), "
                f"got a = {self.a}, b = {self.b}"
            )

    @classmethod
    def hover(cls, hover_throttle: float, hover_thrust: float) -> ThrustCurve:
        """The linear curve through hover: t = t_hover · T/(m g), i.e. a = 0, b = m g/t_hover.

        ``hover_throttle`` t_hover ∈ (0, 1] (PX4's ``MPC_THR_HOVER``, or the hover
        thrust estimate); ``hover_thrust`` m g (N), e.g. ``Vehicle.hover_thrust``.
        """
        t_hover, thrust = _real(hover_throttle), _real(hover_thrust)
        if not 0 < t_hover <= 1:
            raise ValueError(f"hover throttle must be in (0, 1], got {hover_throttle!r}")
        if not (np.isfinite(thrust) and thrust > 0):
            raise ValueError(f"hover thrust must be a positive number of N, got {hover_thrust!r}")
        return cls(0.0, thrust / t_hover)

    @property
    def max_thrust(self) -> float:
        """T(1) = a + b (N), the thrust at full throttle."""
        return self.a + self.b

    def thrust(self, throttle: float) -> float:
        """T(t) = a t² + b t (N); ValueError unless t ∈ [0, 1]."""
        t = _real(throttle)
        if not 0 <= t <= 1:
            raise ValueError(f"throttle must be in [0, 1], got {throttle!r}")
        return self.a * t**2 + self.b * t

    def throttle(self, thrust: float) -> float:
        """The throttle t ∈ [0, 1] with T(t) = ``thrust``, saturated at 1 above T(1).

        ValueError for a negative or non-finite thrust.
        """
        value = _real(thrust)
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"thrust must be a non-negative finite number of N, got {thrust!r}")
        if value >= self.max_thrust:
            return 1.0
        if value == 0:
            return 0.0
        return float(2 * value / (self.b + np.sqrt(self.b**2 + 4 * self.a * value)))


@dataclass(frozen=True, eq=False)
class RatesSetpoint:
    """The fields of PX4's ``VehicleRatesSetpoint`` for a multicopter.

    ``roll``, ``pitch``, ``yaw``: the FRD body rates p, q, r (rad/s);
    ``thrust_body`` = [0, 0, −t], t ∈ [0, 1] the normalised throttle.  ValueError for
    non-finite rates or any other thrust vector.
    """

    roll: float
    pitch: float
    yaw: float
    thrust_body: np.ndarray

    def __post_init__(self) -> None:
        rates = [_real(w) for w in (self.roll, self.pitch, self.yaw)]
        if not np.isfinite(rates).all():
            raise ValueError(f"rates must be finite: {self.roll}, {self.pitch}, {self.yaw}")
        for name, value in zip(("roll", "pitch", "yaw"), rates, strict=True):
            object.__setattr__(self, name, value)
        thrust = _array(self.thrust_body)
        if thrust is None or thrust.shape != (3,) or not np.isfinite(thrust).all():
            raise ValueError(f"thrust_body must be 3 finite numbers, got {self.thrust_body!r}")
        if thrust[0] != 0 or thrust[1] != 0 or not 0 <= -thrust[2] <= 1:
            raise ValueError(f"thrust_body must be [0, 0, -t] with t in [0, 1], got {thrust}")
        thrust = thrust.copy()
        thrust.setflags(write=False)
        object.__setattr__(self, "thrust_body", thrust)

    @property
    def throttle(self) -> float:
        """t = −thrust_body[2]."""
        return float(-self.thrust_body[2])

    def fields(self) -> dict[str, float | list[float]]:
        """The message fields by their PX4 names, e.g. ``for k, v in sp.fields().items():
        setattr(msg, k, v)``."""
        return {
            "roll": self.roll,
            "pitch": self.pitch,
            "yaw": self.yaw,
            "thrust_body": [float(t) for t in self.thrust_body],
        }


def rates_setpoint(command: CTBR, curve: ThrustCurve) -> RatesSetpoint:
    """``VehicleRatesSetpoint`` of a CTBR command: (roll, pitch, yaw) = (p, q, r) and
    thrust_body = [0, 0, −t] with t = ``curve.throttle(command.thrust)``."""
    p, q, r = (float(w) for w in command.body_rates)
    return RatesSetpoint(p, q, r, np.array([0.0, 0.0, -curve.throttle(command.thrust)]))


def thrust_and_rates(setpoint: RatesSetpoint, curve: ThrustCurve) -> tuple[float, np.ndarray]:
    """The collective thrust T(t) (N) and body rates (p, q, r) (rad/s) a setpoint asks for."""
    rates = np.array([setpoint.roll, setpoint.pitch, setpoint.yaw], dtype=float)
    return curve.thrust(setpoint.throttle), rates


def state_from_odometry(
    msg: Odometry,
    vehicle: Vehicle,
    *,
    thrust: float | None = None,
    specific_force: npt.ArrayLike | None = None,
) -> np.ndarray:
    """The model state x = [p; v; a] of a ``VehicleOdometry`` message.

    The world frame is the message's ``pose_frame`` (NED or FRD world, both
    z-down; the spec's boxes must be stated in it).  Velocity in the same world
    frame is used as is, in the body frame (``VELOCITY_FRAME_BODY_FRD``) it is
    rotated, v = R v_B.  Exactly one of ``thrust`` T (N): a = (0, 0, g) − (T/m) R e₃,
    or ``specific_force`` f (``VehicleAcceleration.xyz``, FRD body):
    a = (0, 0, g) + R f.  ValueError for an unknown or mismatched frame, a NaN
    (invalid) field, or a quaternion that is not of unit norm.
    """
    if (thrust is None) == (specific_force is None):
        raise ValueError("odometry: give exactly one of thrust (N) or specific_force (m/s²)")
    if msg.pose_frame not in (POSE_FRAME_NED, POSE_FRAME_FRD):
        raise ValueError(f"odometry: pose_frame must be NED (1) or FRD (2), got {msg.pose_frame}")
    if msg.velocity_frame not in (msg.pose_frame, VELOCITY_FRAME_BODY_FRD):
        raise ValueError(
            f"odometry: velocity_frame {msg.velocity_frame} is neither the pose frame "
            f"({msg.pose_frame}) nor the body frame (3)"
        )
    p = _finite3(msg.position, "position")
    R = _attitude(msg.q)
    v = _finite3(msg.velocity, "velocity")
    if msg.velocity_frame == VELOCITY_FRAME_BODY_FRD:
        v = R @ v
    if thrust is not None:
        return state_from_estimate(p, v, R, thrust, vehicle, "ned")
    a = vehicle.g * _E3 + R @ _finite3(specific_force, "specific_force")
    return np.concatenate([p, v, a])


def state_from_local_position(msg: LocalPosition) -> np.ndarray:
    """x = [x, y, z; vx, vy, vz; ax, ay, az] of a ``VehicleLocalPosition`` message (NED).

    Its (ax, ay, az) is the velocity derivative v̇, the model's a.  ValueError when
    a validity flag is false or a field is not finite.
    """
    invalid = [f for f in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid") if not getattr(msg, f)]
    if invalid:
        raise ValueError(f"local position: {', '.join(invalid)} false")
    names = ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")
    values = [_array(getattr(msg, n)) for n in names]
    bad = [n for n, v in zip(names, values, strict=True) if v is None or not _finite_scalar(v)]
    if bad:
        raise ValueError(f"local position: {', '.join(bad)} not a finite number")
    return np.array([float(v) for v in values])  # type: ignore[arg-type]


def _attitude(q: npt.ArrayLike) -> np.ndarray:
    """R_world/FRD of the message's q = [w, x, y, z] (Hamilton, body → world)."""
    quat = _array(q)
    if quat is None or quat.shape != (4,) or not np.isfinite(quat).all():
        raise ValueError(f"odometry: q must be 4 finite numbers [w, x, y, z], got {q!r}")
    if abs(np.linalg.norm(quat) - 1) > QUATERNION_NORM_TOL:
        raise ValueError(f"odometry: q must be a unit quaternion, ‖q‖ = {np.linalg.norm(quat):.4g}")
    return rotation_matrix(quat)


def _finite3(value: npt.ArrayLike, name: str) -> np.ndarray:
    arr = _array(value)
    if arr is None or arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"odometry: {name} must be 3 finite numbers (NaN: invalid), got {value!r}")
    return arr


def _real(value: object) -> float:
    """``value`` as a float (numpy scalars included), NaN when it is not a number."""
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return float("nan")


def _finite_scalar(value: np.ndarray) -> bool:
    return value.shape == () and bool(np.isfinite(value))


def _array(value: npt.ArrayLike) -> np.ndarray | None:
    """``value`` as a float array, or None when it is not numeric."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
