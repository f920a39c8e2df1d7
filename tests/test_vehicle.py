"""The vehicle interface against independent computations: rigid-body integration, scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from ccgmpc.flight.vehicle import command_from_jerk, state_from_estimate
from ccgmpc.plant.frames import (
    enu_to_ned,
    enu_to_ned_attitude,
    ned_to_enu,
    ned_to_enu_attitude,
    quaternion,
    rotation_matrix,
)
from ccgmpc.plant.vehicle import Vehicle

VEHICLE = Vehicle(mass=1.375, g=9.8, max_thrust=18.0, rate_thrust=3.0, max_rate=2 * np.pi)
E3 = np.array([0.0, 0.0, 1.0])


def _random_attitude(gen: np.random.Generator, max_tilt: float = 0.8) -> np.ndarray:
    yaw, pitch, roll = gen.uniform(-np.pi, np.pi), *gen.uniform(-max_tilt, max_tilt, 2)
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()


def _ball(gen: np.random.Generator, radius: float) -> np.ndarray:
    d = gen.standard_normal(3)
    return radius * gen.uniform() ** (1 / 3) * d / np.linalg.norm(d)


def _thrust_acceleration_after(R0: np.ndarray, T0: float, cmd, Ts: float) -> np.ndarray:
    """−(T/m) R e₃ after integrating Ṙ = R [ω]×, Ṫ constant, over Ts (scipy, tight tolerance)."""
    w = cmd.body_rates
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    sol = solve_ivp(
        lambda t, r: (r.reshape(3, 3) @ W).ravel(), (0, Ts), R0.ravel(), rtol=1e-12, atol=1e-12
    )
    R = sol.y[:, -1].reshape(3, 3)
    return -((T0 + Ts * cmd.thrust_rate) / VEHICLE.mass) * (R @ E3)


def test_flatness_matches_rigid_body_integration_to_second_order() -> None:
    gen = np.random.default_rng(1)
    for _ in range(20):
        R0 = _random_attitude(gen)
        T0 = gen.uniform(VEHICLE.rate_thrust, VEHICLE.max_thrust)
        a = VEHICLE.g * E3 - (T0 / VEHICLE.mass) * (R0 @ E3)
        x = np.concatenate([gen.standard_normal(6), a])
        u = _ball(gen, VEHICLE.jerk_radius)
        errors = []
        for Ts in (0.02, 0.01):
            cmd = command_from_jerk(u, x, VEHICLE, Ts, attitude=R0)
            target = a - VEHICLE.g * E3 + Ts * u
            errors.append(np.linalg.norm(_thrust_acceleration_after(R0, T0, cmd, Ts) - target))
            assert cmd.thrust == pytest.approx(T0 + Ts * cmd.thrust_rate, abs=50 * Ts**2)
        assert errors[0] < 0.1 * 0.02 * np.linalg.norm(u)  # small against the change Ts·‖u‖
        assert 3.5 < errors[0] / errors[1] < 4.5


def test_body_x_axis_follows_the_attitude() -> None:
    gen = np.random.default_rng(2)
    R0 = _random_attitude(gen)
    a = VEHICLE.g * E3 - (VEHICLE.hover_thrust / VEHICLE.mass) * (R0 @ E3)
    x = np.concatenate([np.zeros(6), a])
    cmd = command_from_jerk([0.0, 0.0, 0.0], x, VEHICLE, 0.1, yaw_rate=0.3, attitude=R0)
    assert np.allclose(cmd.body_rates[:2], 0.0)
    assert cmd.body_rates[2] == pytest.approx(0.3 * R0[2, 2])
    assert cmd.thrust == pytest.approx(VEHICLE.hover_thrust)


def test_rates_stay_below_the_bound_while_thrust_exceeds_rate_thrust() -> None:
    gen = np.random.default_rng(3)
    worst = 0.0
    for _ in range(2000):
        R0 = _random_attitude(gen, 1.2)
        T0 = gen.uniform(VEHICLE.rate_thrust, VEHICLE.max_thrust)
        x = np.concatenate([np.zeros(6), VEHICLE.g * E3 - (T0 / VEHICLE.mass) * (R0 @ E3)])
        cmd = command_from_jerk(_ball(gen, VEHICLE.jerk_radius), x, VEHICLE, 0.1, attitude=R0)
        worst = max(worst, cmd.roll_pitch_rate)
    assert worst <= VEHICLE.max_rate
    # closed-form worst case: T = T̃ and u ⊥ thrust axis with ‖u‖ = T̃Ω/m gives exactly Ω
    R0 = _random_attitude(gen)
    x = np.concatenate(
        [np.zeros(6), VEHICLE.g * E3 - (VEHICLE.rate_thrust / VEHICLE.mass) * (R0 @ E3)]
    )
    u = VEHICLE.jerk_radius * R0[:, 0]
    cmd = command_from_jerk(u, x, VEHICLE, 0.1, attitude=R0)
    assert cmd.roll_pitch_rate == pytest.approx(VEHICLE.max_rate, rel=1e-12)
    assert cmd.body_rates[1] == pytest.approx(-VEHICLE.max_rate, rel=1e-12)
    # below T̃ the bound is exceeded by T̃/T, as eq. 4.9 warns
    x_low = np.concatenate(
        [np.zeros(6), VEHICLE.g * E3 - (0.5 * VEHICLE.rate_thrust / VEHICLE.mass) * (R0 @ E3)]
    )
    low = command_from_jerk(u, x_low, VEHICLE, 0.1, attitude=R0)
    assert low.roll_pitch_rate == pytest.approx(2 * VEHICLE.max_rate, rel=1e-12)


def test_hover_and_forward_acceleration_in_ned() -> None:
    hover = command_from_jerk([0.0, 0.0, 0.0], np.zeros(9), VEHICLE, 0.1)
    assert hover.thrust == pytest.approx(VEHICLE.mass * VEHICLE.g)
    forward = command_from_jerk([1.0, 0.0, 0.0], np.zeros(9), VEHICLE, 0.1)
    assert forward.body_rates[1] < 0  # nose down (FRD pitch) to accelerate north
    up = command_from_jerk([0.0, 0.0, -1.0], np.zeros(9), VEHICLE, 0.1)
    assert up.thrust_rate == pytest.approx(VEHICLE.mass)  # climbing (−z) needs more thrust


def test_quaternions_agree_with_scipy() -> None:
    gen = np.random.default_rng(4)
    for _ in range(50):
        rot = Rotation.random(random_state=gen)
        xyzw = rot.as_quat()
        wxyz = np.array([xyzw[3], *xyzw[:3]])
        assert np.allclose(rotation_matrix(wxyz), rot.as_matrix(), atol=1e-12)
        q = quaternion(rot.as_matrix())
        assert np.allclose(q, wxyz if wxyz[0] >= 0 else -wxyz, atol=1e-12)


def test_enu_estimate_gives_the_same_state_as_ned() -> None:
    gen = np.random.default_rng(5)
    R_enu = _random_attitude(gen)  # body FLU → world ENU
    p, v, T = gen.standard_normal(3), gen.standard_normal(3), 12.0
    # ENU physics: thrust along +z_B(FLU), gravity along −z
    a_enu = (T / VEHICLE.mass) * (R_enu @ E3) - VEHICLE.g * E3
    x = state_from_estimate(p, v, R_enu, T, VEHICLE, frame="enu")
    assert np.allclose(x[:3], [p[1], p[0], -p[2]])
    assert np.allclose(x[3:6], [v[1], v[0], -v[2]])
    assert np.allclose(x[6:], [a_enu[1], a_enu[0], -a_enu[2]])
    x_ned = state_from_estimate(x[:3], x[3:6], enu_to_ned_attitude(R_enu), T, VEHICLE)
    assert np.allclose(x_ned, x)
    assert np.allclose(ned_to_enu(enu_to_ned(p)), p)
    assert np.allclose(ned_to_enu_attitude(enu_to_ned_attitude(R_enu)), R_enu)
    assert np.isclose(np.linalg.det(enu_to_ned_attitude(R_enu)), 1.0)


def test_vehicle_from_the_stored_spec_facts(configs) -> None:
    from ccgmpc.offline.pipeline import spec_facts

    facts = spec_facts((configs / "phantom4pro.yaml").read_text(), "phantom4pro")
    assert Vehicle.from_facts(facts) == VEHICLE
    with pytest.raises(ValueError, match="axes: 3"):
        Vehicle.from_facts(spec_facts((configs / "thesis_planar.yaml").read_text(), "planar"))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: rotation_matrix([0, 0, 0, 0]), "zero"),
        (lambda: rotation_matrix(np.diag([1.0, 1.0, -1.0])), "not a rotation"),
        (lambda: rotation_matrix([1, 0, 0]), "shape"),
        (lambda: command_from_jerk([0, 0, 0], [0] * 6 + [0, 0, 9.8], VEHICLE, 0.1), "free fall"),
        (lambda: command_from_jerk([0, 0, np.nan], np.zeros(9), VEHICLE, 0.1), "u must"),
        (lambda: state_from_estimate([0, 0], [0, 0, 0], [1, 0, 0, 0], 1.0, VEHICLE), "p must"),
        (lambda: Vehicle(1.0, 9.8, 18.0, 20.0, 1.0), "rate_thrust"),
    ],
)
def test_bad_input_is_refused(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()
