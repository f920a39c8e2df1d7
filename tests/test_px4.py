"""ccgmpc.flight.px4: PX4 estimates → x, CTBR → VehicleRatesSetpoint, the thrust curve.

The expected values are worked out by hand in each test from the frames of the
messages (NED world, FRD body, q = [w, x, y, z] body → world), not from the module.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ccgmpc.flight.px4 import (
    POSE_FRAME_FRD,
    POSE_FRAME_NED,
    VELOCITY_FRAME_BODY_FRD,
    VELOCITY_FRAME_FRD,
    VELOCITY_FRAME_NED,
    RatesSetpoint,
    ThrustCurve,
    rates_setpoint,
    state_from_local_position,
    state_from_odometry,
    thrust_and_rates,
)
from ccgmpc.flight.vehicle import command_from_jerk
from ccgmpc.plant.vehicle import CTBR, Vehicle

VEHICLE = Vehicle(mass=1.5, g=9.81, max_thrust=30.0, rate_thrust=10.0, max_rate=3.0)
M, G = VEHICLE.mass, VEHICLE.g


def odometry(q, position=(1.0, 2.0, -3.0), velocity=(0.5, 0.0, 0.0), **frames) -> SimpleNamespace:
    """A VehicleOdometry-like message (NED pose and velocity unless ``frames`` says otherwise)."""
    fields = {"pose_frame": POSE_FRAME_NED, "velocity_frame": VELOCITY_FRAME_NED, **frames}
    return SimpleNamespace(position=position, q=q, velocity=velocity, **fields)


def local_position(**changes: object) -> SimpleNamespace:
    fields = dict.fromkeys(("xy_valid", "z_valid", "v_xy_valid", "v_z_valid"), True)
    values = dict(x=1.0, y=-2.0, z=-10.0, vx=0.1, vy=0.2, vz=-0.3, ax=0.4, ay=-0.5, az=0.6)
    return SimpleNamespace(**{**fields, **values, **changes})


def test_hover_level_is_the_origin_of_a() -> None:
    """Level (q = 1) at T = m g: thrust acceleration −g e₃ cancels gravity, a = 0."""
    x = state_from_odometry(odometry([1.0, 0, 0, 0]), VEHICLE, thrust=M * G)
    assert np.allclose(x, [1, 2, -3, 0.5, 0, 0, 0, 0, 0], atol=1e-12)
    # the accelerometer of a hovering vehicle reads −g along z_B
    x_f = state_from_odometry(odometry([1.0, 0, 0, 0]), VEHICLE, specific_force=[0, 0, -G])
    assert np.allclose(x_f, x, atol=1e-12)


def test_thirty_degree_roll_accelerates_east() -> None:
    """Roll φ = 30° about north: q = (cos 15°, sin 15°, 0, 0), z_B = (0, −sin φ, cos φ).
    Holding altitude needs T cos φ = m g, so a = g e₃ − (T/m) z_B = (0, g tan φ, 0)."""
    phi = np.radians(30.0)
    q = [np.cos(phi / 2), np.sin(phi / 2), 0.0, 0.0]
    T = M * G / np.cos(phi)
    x = state_from_odometry(odometry(q), VEHICLE, thrust=T)
    assert np.allclose(x[6:], [0.0, G * np.tan(phi), 0.0], atol=1e-12)
    assert np.allclose(x[6:], [0.0, G / np.sqrt(3.0), 0.0], atol=1e-12)  # tan 30° = 1/√3
    # the specific force is along −z_B only: f = (0, 0, −T/m)
    x_f = state_from_odometry(odometry(q), VEHICLE, specific_force=[0.0, 0.0, -T / M])
    assert np.allclose(x_f, x, atol=1e-12)


def test_yawed_vehicle_rotates_body_velocity() -> None:
    """Heading ψ = 90° (facing east): q = (cos 45°, 0, 0, sin 45°), x_B = east, y_B = south.
    A body velocity (2, 1, 0) (forward 2, right 1) is 2 east and 1 south: NED (−1, 2, 0)."""
    q = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]
    msg = odometry(q, velocity=(2.0, 1.0, 0.0), velocity_frame=VELOCITY_FRAME_BODY_FRD)
    x = state_from_odometry(msg, VEHICLE, thrust=M * G)
    assert np.allclose(x, [1, 2, -3, -1, 2, 0, 0, 0, 0], atol=1e-12)
    # the same message with NED velocity is taken as is; an FRD world frame likewise
    frd = odometry(q, pose_frame=POSE_FRAME_FRD, velocity_frame=VELOCITY_FRAME_FRD)
    assert np.allclose(state_from_odometry(frd, VEHICLE, thrust=M * G)[3:6], [0.5, 0, 0])


def test_float32_message_values_are_accepted() -> None:
    """px4_msgs carry float32: a hover throttle and a setpoint of float32 values."""
    curve = ThrustCurve.hover(np.float32(0.5), np.float32(M * G))
    sp = RatesSetpoint(np.float32(0.1), np.float32(0.0), np.float32(0.0), np.float32([0, 0, -0.5]))
    assert thrust_and_rates(sp, curve)[0] == pytest.approx(M * G, rel=1e-6)
    assert isinstance(sp.fields()["roll"], float)


def test_local_position_is_the_state() -> None:
    x = state_from_local_position(local_position())
    assert x.tolist() == [1.0, -2.0, -10.0, 0.1, 0.2, -0.3, 0.4, -0.5, 0.6]


def test_hover_thrust_curve() -> None:
    """t = t_hover · T/(m g): hover at 0.4, half the hover thrust at 0.2, full at 1 from
    T = m g/0.4 = 2.5 m g on (saturated)."""
    curve = ThrustCurve.hover(0.4, VEHICLE.hover_thrust)
    sp = rates_setpoint(CTBR(M * G, 0.0, [0.0, 0.0, 0.0]), curve)
    fields = sp.fields()
    assert fields.keys() == {"roll", "pitch", "yaw", "thrust_body"}
    assert [fields["roll"], fields["pitch"], fields["yaw"]] == [0.0, 0.0, 0.0]
    assert fields["thrust_body"] == pytest.approx([0.0, 0.0, -0.4], abs=1e-15)
    assert curve.throttle(M * G / 2) == pytest.approx(0.2, abs=1e-15)
    assert curve.max_thrust == pytest.approx(2.5 * M * G)
    assert curve.throttle(3 * M * G) == 1.0


@pytest.mark.parametrize(
    ("a", "b", "thrust", "throttle"),
    [
        (8.0, 4.0, 4.0, 0.5),  # 8t² + 4t − 4 = 4(2t − 1)(t + 1)
        (8.0, 4.0, 12.0, 1.0),  # T(1) = a + b
        (8.0, 4.0, 0.0, 0.0),
        (-2.0, 10.0, 4.5, 0.5),  # concave: 2t² − 10t + 4.5 = 0, t = (10 − √64)/4
        (3.0, 0.0, 0.75, 0.5),  # pure square: t = √(T/a)
    ],
)
def test_quadratic_thrust_curve(a: float, b: float, thrust: float, throttle: float) -> None:
    curve = ThrustCurve(a, b)
    assert curve.throttle(thrust) == pytest.approx(throttle, abs=1e-15)
    assert curve.thrust(throttle) == pytest.approx(thrust, abs=1e-12)


def test_thrust_curve_round_trip_over_its_range() -> None:
    for curve in (ThrustCurve(8.0, 4.0), ThrustCurve(-2.0, 10.0), ThrustCurve(25.0, 0.0)):
        t = np.linspace(0.0, 1.0, 101)
        assert np.allclose([curve.throttle(curve.thrust(s)) for s in t], t, rtol=0, atol=1e-12)


def test_rates_setpoint_of_a_command() -> None:
    """Rates pass through in FRD order (p, q, r) = (roll, pitch, yaw); thrust 4 N on
    T = 8t² + 4t is t = 0.5, so thrust_body = (0, 0, −0.5)."""
    curve = ThrustCurve(8.0, 4.0)
    sp = rates_setpoint(CTBR(4.0, 1.0, [0.1, -0.2, 0.3]), curve)
    assert (sp.roll, sp.pitch, sp.yaw) == (0.1, -0.2, 0.3)
    assert sp.thrust_body.tolist() == [0.0, 0.0, -0.5]
    thrust, rates = thrust_and_rates(sp, curve)
    assert thrust == pytest.approx(4.0, abs=1e-12) and rates.tolist() == [0.1, -0.2, 0.3]
    with pytest.raises(ValueError):
        sp.thrust_body[2] = 0.0  # immutable


def test_flatness_map_through_the_setpoint_and_back() -> None:
    """command_from_jerk → setpoint → (T⁺, p, q) recovers the jerk u independently of the map:
    u⊥ = (T/m)(p y_B − q x_B) with T = m‖a_T‖ the thrust now (eq. 4.8 solved for u), and
    the thrust along e_T from T⁺ = m‖a_T + Ts u‖: (‖a_T‖ + Ts u∥)² + Ts²‖u⊥‖² = (T⁺/m)²."""
    Ts = 0.1
    curve = ThrustCurve(12.0, 14.0)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = np.concatenate([rng.normal(size=6), rng.uniform(-3.0, 3.0, 3)])
        u = rng.normal(scale=2.0, size=3)
        yaw = rng.uniform(-np.pi, np.pi)
        cmd = command_from_jerk(u, x, VEHICLE, Ts, yaw_rate=0.2, yaw=yaw)
        thrust, (p, q, r) = thrust_and_rates(rates_setpoint(cmd, curve), curve)
        a_T = x[6:] - G * np.array([0.0, 0.0, 1.0])
        n = np.linalg.norm(a_T)
        e_T = a_T / n
        z_B = -e_T
        x_C = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        y_B = np.cross(z_B, x_C) / np.linalg.norm(np.cross(z_B, x_C))
        x_B = np.cross(y_B, z_B)
        u_perp = n * (p * y_B - q * x_B)
        u_par = (np.sqrt((thrust / M) ** 2 - Ts**2 * u_perp @ u_perp) - n) / Ts
        assert np.allclose(u_perp + u_par * e_T, u, rtol=0, atol=1e-9)
        assert r == pytest.approx(0.2 * z_B[2], abs=1e-12)


def test_state_round_trip_with_the_flatness_frame() -> None:
    """x → (attitude with z_B = −a_T/‖a_T‖, thrust m‖a_T‖) → odometry → x."""
    from ccgmpc.flight.vehicle import body_frame
    from ccgmpc.plant.frames import quaternion

    rng = np.random.default_rng(5)
    for _ in range(10):
        x = np.concatenate([rng.normal(size=6), rng.uniform(-3.0, 3.0, 3)])
        R = body_frame(x, VEHICLE, yaw=rng.uniform(-np.pi, np.pi))
        T = M * np.linalg.norm(x[6:] - [0.0, 0.0, G])
        msg = odometry(quaternion(R), position=x[:3], velocity=x[3:6])
        assert np.allclose(state_from_odometry(msg, VEHICLE, thrust=T), x, atol=1e-12)
        body = odometry(quaternion(R), x[:3], R.T @ x[3:6], velocity_frame=VELOCITY_FRAME_BODY_FRD)
        f = R.T @ (x[6:] - [0.0, 0.0, G])  # what the accelerometer reads
        assert np.allclose(state_from_odometry(body, VEHICLE, specific_force=f), x, atol=1e-12)


LEVEL = [1.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: ThrustCurve(1.0, -0.5), "must increase"),
        (lambda: ThrustCurve(-3.0, 4.0), "must increase"),
        (lambda: ThrustCurve(float("nan"), 4.0), "finite"),
        (lambda: ThrustCurve("8", None), "finite"),  # type: ignore[arg-type]
        (lambda: ThrustCurve.hover(0.0, 10.0), "hover throttle"),
        (lambda: ThrustCurve.hover(1.2, 10.0), "hover throttle"),
        (lambda: ThrustCurve.hover(0.5, -1.0), "hover thrust"),
        (lambda: ThrustCurve(8.0, 4.0).throttle(-1.0), "non-negative"),
        (lambda: ThrustCurve(8.0, 4.0).throttle(float("nan")), "non-negative"),
        (lambda: ThrustCurve(8.0, 4.0).thrust(1.5), r"\[0, 1\]"),
        (lambda: RatesSetpoint(0.0, 0.0, 0.0, [0.1, 0.0, -0.5]), "thrust_body"),
        (lambda: RatesSetpoint(0.0, 0.0, 0.0, [0.0, 0.0, 0.5]), "thrust_body"),
        (lambda: RatesSetpoint(0.0, 0.0, 0.0, [0.0, -0.5]), "thrust_body"),
        (lambda: RatesSetpoint(float("nan"), 0.0, 0.0, [0.0, 0.0, -0.5]), "finite"),
        (lambda: RatesSetpoint(0.0, 0.0, 0.0, "thrust"), "thrust_body"),
        (lambda: state_from_odometry(odometry(LEVEL), VEHICLE), "exactly one"),
        (
            lambda: state_from_odometry(
                odometry(LEVEL), VEHICLE, thrust=1.0, specific_force=[0] * 3
            ),
            "exactly one",
        ),
        (lambda: state_from_odometry(odometry(LEVEL, pose_frame=0), VEHICLE, thrust=1.0), "pose"),
        (
            lambda: state_from_odometry(
                odometry(LEVEL, pose_frame=POSE_FRAME_FRD), VEHICLE, thrust=1.0
            ),
            "velocity_frame",
        ),
        (
            lambda: state_from_odometry(odometry(LEVEL, (np.nan, 0, 0)), VEHICLE, thrust=1.0),
            "position",
        ),
        (
            lambda: state_from_odometry(odometry([np.nan, 0, 0, 0]), VEHICLE, thrust=1.0),
            "q must be 4 finite",
        ),
        (lambda: state_from_odometry(odometry([2.0, 0, 0, 0]), VEHICLE, thrust=1.0), "unit"),
        (lambda: state_from_odometry(odometry("level"), VEHICLE, thrust=1.0), "q must be"),
        (lambda: state_from_odometry(odometry(LEVEL), VEHICLE, thrust=-1.0), "thrust"),
        (
            lambda: state_from_odometry(odometry(LEVEL), VEHICLE, specific_force=[0, 0]),
            "specific_force",
        ),
        (lambda: state_from_local_position(local_position(xy_valid=False)), "xy_valid"),
        (lambda: state_from_local_position(local_position(az=float("nan"))), "az"),
        (lambda: state_from_local_position(local_position(vx=[1.0, 2.0])), "vx"),
    ],
)
def test_bad_input_is_one_value_error(call, message: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=message) as err:
        call()
    assert "\n" not in str(err.value)
