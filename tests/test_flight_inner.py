"""The inner attitude and thrust loop against closed forms and finite differences."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ccgmpc.flight.inner import InnerGains, InnerLoop, TickPlan
from ccgmpc.plant.vehicle import Vehicle

VEHICLE = Vehicle(mass=1.375, g=9.8, max_thrust=18.0, rate_thrust=3.0, max_rate=2 * math.pi)
DT = 0.005
G = np.array([0.0, 0.0, VEHICLE.g])


def _frame_of(a_T: np.ndarray, yaw: float = 0.3) -> np.ndarray:
    """An FRD → NED attitude whose thrust axis −z_B is along a_T (built with scipy)."""
    z_B = -a_T / np.linalg.norm(a_T)
    align, _ = Rotation.align_vectors([z_B], [[0.0, 0.0, 1.0]])
    return align.as_matrix() @ Rotation.from_euler("z", yaw).as_matrix()


def _plan(a_T, u, yaw_rate=0.0) -> TickPlan:
    return TickPlan(np.asarray(a_T, dtype=float), np.asarray(u, dtype=float), yaw_rate)


def test_hover_commands_hover():
    loop = InnerLoop(VEHICLE, DT)
    cmd = loop.command(_plan(-G, np.zeros(3)), 0.0, np.eye(3), np.zeros(3), VEHICLE.hover_thrust)
    assert cmd.thrust == pytest.approx(VEHICLE.hover_thrust, rel=1e-12)
    assert np.abs(cmd.body_rates).max() < 1e-12


def test_rates_on_the_plan_turn_the_thrust_axis_as_the_plan_does():
    """Aligned and with the measured rates equal to the command, the body rates make
    ż_B = R (ω × e₃) equal to d z_d/dt, the finite difference of the planned direction."""
    a_T, u = np.array([1.5, -0.8, -9.0]), np.array([2.0, 1.0, -0.5])
    plan = _plan(a_T, u)
    gains = InnerGains(attitude_gain=0.0, rate_damping=0.0)
    loop = InnerLoop(VEHICLE, 1e-7, gains)
    R = _frame_of(a_T)
    cmd = loop.command(plan, 0.0, R, np.zeros(3), VEHICLE.mass * np.linalg.norm(a_T))
    h = 1e-6
    z_d = [-plan.at(t) / np.linalg.norm(plan.at(t)) for t in (-h, h)]
    dz_dt = (z_d[1] - z_d[0]) / (2 * h)
    omega = np.array([cmd.body_rates[0], cmd.body_rates[1], 0.0])
    assert np.abs(R @ np.cross(omega, [0.0, 0.0, 1.0]) - dz_dt).max() < 1e-6


@pytest.mark.parametrize("axis", [np.array([1.0, 0.0, 0.0]), np.array([0.3, -1.0, 0.0])])
def test_tilt_feedback_turns_the_body_towards_the_plan(axis):
    a_T = -G
    theta = 0.05
    R = Rotation.from_rotvec(theta * axis / np.linalg.norm(axis)).as_matrix()
    gains = InnerGains(attitude_gain=10.0, rate_damping=0.0)
    cmd = InnerLoop(VEHICLE, DT, gains).command(
        _plan(a_T, np.zeros(3)), 0.0, R, np.zeros(3), VEHICLE.hover_thrust
    )
    omega = np.array([cmd.body_rates[0], cmd.body_rates[1], 0.0])
    assert np.linalg.norm(omega) == pytest.approx(10.0 * math.sin(theta), rel=1e-9)
    R_next = R @ Rotation.from_rotvec(omega * 1e-3).as_matrix()
    angle = [math.acos(np.clip(M[:, 2] @ [0.0, 0.0, 1.0], -1, 1)) for M in (R, R_next)]
    assert angle[1] < angle[0]


def test_rate_damping_scales_the_rate_error():
    gains = InnerGains(attitude_gain=0.0, rate_damping=0.7)
    R = _frame_of(-G)
    measured = np.array([0.2, -0.1, 0.0])
    cmd = InnerLoop(VEHICLE, DT, gains).command(
        _plan(-G, np.zeros(3)), 0.0, R, measured, VEHICLE.hover_thrust
    )
    assert np.abs(cmd.body_rates[:2] - (-0.7 * measured[:2])).max() < 1e-12


def test_limits_hold_on_huge_errors():
    loop = InnerLoop(VEHICLE, DT, InnerGains(thrust_gain=50.0, attitude_gain=100.0))
    R = Rotation.from_rotvec([2.5, 0.5, 0.0]).as_matrix()
    cmd = loop.command(_plan([0.0, 0.0, -40.0], [300.0, 0.0, -300.0]), 0.02, R, np.zeros(3), 0.0)
    assert cmd.thrust <= VEHICLE.max_thrust
    assert cmd.roll_pitch_rate <= VEHICLE.max_rate * (1 + 1e-12)
    low = loop.command(_plan([0.0, 0.0, -1.0], np.zeros(3)), 0.0, np.eye(3), np.zeros(3), 17.0)
    assert low.thrust == 0.0


def _ramp_lag(gains: InnerGains, tau: float) -> float:
    """|T − T_d| at the end of a ramp, on the motor Ṫ = (T_c − T)/τ integrated exactly over
    each held sub-step (T⁺ = T_c + (T − T_c) e^{−dt/τ})."""
    u = np.array([0.0, 0.0, -5.0])
    plan = _plan(-G, u)
    loop = InnerLoop(VEHICLE, DT, gains)
    T = VEHICLE.hover_thrust
    decay = math.exp(-DT / tau)
    for i in range(20):
        c = loop.command(plan, i * DT, np.eye(3), np.zeros(3), T).thrust
        T = c + (T - c) * decay
    return abs(T - VEHICLE.mass * np.linalg.norm(plan.at(20 * DT)))


def test_thrust_lead_and_feedback_remove_the_motor_lag():
    tau = 0.03
    plain = _ramp_lag(InnerGains(motor_time_constant=0.0, thrust_gain=0.0), tau)
    ramp_rate = VEHICLE.mass * 5.0
    assert plain == pytest.approx(tau * ramp_rate * (1 - math.exp(-0.1 / tau)), rel=0.05)
    led = _ramp_lag(InnerGains(motor_time_constant=tau, thrust_gain=2.0), tau)
    assert led < 0.05 * plain


@pytest.mark.parametrize(
    "field", ["motor_time_constant", "thrust_gain", "rate_damping", "rate_derivative"]
)
def test_bad_gains_are_one_value_error(field):
    with pytest.raises(ValueError, match=field):
        InnerGains(**{field: -1.0})
    with pytest.raises(ValueError, match="period"):
        InnerLoop(VEHICLE, 0.0)


def test_yaw_rate_is_slewed_at_the_yaw_acceleration():
    """A yaw-rate step reaches the loop as a ramp of slope ṙ_max (the rotors' yaw torque is
    small: a step saturated them on rotorpy, thrust 13.5 → 8.9 N, |d_a| = 2.1 m/s²)."""
    loop = InnerLoop(VEHICLE, DT, InnerGains(yaw_acceleration=3.0))
    plan = _plan(-G, np.zeros(3), yaw_rate=1.57)
    rates = [
        loop.command(plan, i * DT, np.eye(3), np.zeros(3), VEHICLE.hover_thrust).body_rates[2]
        for i in range(150)
    ]
    expected = np.minimum(3.0 * DT * np.arange(1, 151), 1.57)
    assert np.abs(np.array(rates) - expected).max() < 1e-12
    down = loop.command(_plan(-G, np.zeros(3)), 0.0, np.eye(3), np.zeros(3), 13.0)
    assert down.body_rates[2] == pytest.approx(1.57 - 3.0 * DT, abs=1e-12)


# The vehicle's rate loop: rotorpy's cmd_ctbr commands α_c = k_w (ω_c − ω) as a moment, the
# motors deliver it through a first-order lag τ_m (τ_m α̇ + α = α_c, ω̇ = α), the command held
# over each sub-step.  Integrated here exactly over each sub-step, independently of the loop.
CRAZYFLIE_RATE_GAIN, CRAZYFLIE_MOTOR = 200.0, 0.072


def _sub_step(h: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """exp over h of the chain θ̇ = ω, ω̇ = α, τ α̇ = α_c − α with α_c held: (Φ, Γ)."""
    from scipy.linalg import expm

    M = np.zeros((4, 4))
    M[0, 1] = M[1, 2] = 1.0
    M[2, 2], M[2, 3] = -1.0 / tau, 1.0 / tau
    E = expm(M * h)
    return E[:3, :3], E[:3, 3]


def _pitch_response(gains: InnerGains, period: float, seconds: float, tilt=0.0, jerk=0.0):
    """(θ, ω) per sub-step of a pitch-only flight under ``gains`` on the Crazyflie's rate loop:
    the body pitched by θ about y_B, the plan a hover (jerk along x: a pitch-rate feed-forward
    −jerk/g), the command from :class:`InnerLoop`, the vehicle integrated by :func:`_sub_step`."""
    Phi, Gam = _sub_step(period, CRAZYFLIE_MOTOR)
    loop = InnerLoop(VEHICLE, period, gains)
    plan = _plan(-G, [jerk, 0.0, 0.0])
    z = np.array([tilt, 0.0, 0.0])
    out = []
    for _ in range(round(seconds / period)):
        R = Rotation.from_rotvec([0.0, z[0], 0.0]).as_matrix()
        cmd = loop.command(plan, 0.0, R, np.array([0.0, z[1], 0.0]), VEHICLE.hover_thrust)
        z = Phi @ z + Gam * CRAZYFLIE_RATE_GAIN * (cmd.body_rates[1] - z[1])
        out.append(z[:2].copy())
    return np.array(out)


def test_the_phantom_keeps_its_gains_and_the_hummingbird_its_rate_gains():
    assert InnerGains.for_vehicle(30.0, 0.03) == InnerGains()
    hb = InnerGains.for_vehicle(1.0, 0.005)
    assert hb == InnerGains(motor_time_constant=0.005)
    with pytest.raises(ValueError, match="rate gain"):
        InnerGains.for_vehicle(0.0, 0.03)


@pytest.mark.parametrize("adapted", [False, True])
def test_rate_step_overshoot_is_the_closed_form_second_order_one(adapted):
    """Without the attitude gain, a pitch-rate feed-forward step is followed as the second-order
    τ_m ω̈ + (1 + k_w k_A) ω̇ + k_w (1 + k_D) ω = k_w (1 + k_D) ω_d: its overshoot is
    exp(−π ζ / √(1 − ζ²)), ζ from the roots of that polynomial (sampled finely, 0.1 ms)."""
    base = InnerGains(motor_time_constant=CRAZYFLIE_MOTOR)
    if adapted:
        base = InnerGains.for_vehicle(CRAZYFLIE_RATE_GAIN, CRAZYFLIE_MOTOR)
    gains = replace(base, attitude_gain=0.0)
    k_w = CRAZYFLIE_RATE_GAIN
    poly = [CRAZYFLIE_MOTOR, 1 + k_w * gains.rate_derivative, k_w * (1 + gains.rate_damping)]
    root = np.roots(poly)[0]
    zeta = -root.real / abs(root)
    assert zeta == pytest.approx(0.35 if adapted else 0.0932, abs=5e-4)
    jerk = -2.0
    rate = _pitch_response(gains, 1e-4, 0.3, jerk=jerk)[:, 1]
    target = -(VEHICLE.mass / VEHICLE.hover_thrust) * jerk
    overshoot = rate.max() / target - 1
    assert overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=0.01)
    if adapted:
        assert rate[-1] == pytest.approx(target, rel=0.01)


def test_the_crazyflie_tilt_diverges_with_the_phantom_gains_and_settles_with_its_own():
    """At rotorpy's 5 ms sub-step, a 0.05 rad pitch error: with the Phantom's gains it grows
    (the tumble of the flights), with the gains for the Crazyflie it decays."""
    own = InnerGains.for_vehicle(CRAZYFLIE_RATE_GAIN, CRAZYFLIE_MOTOR)
    assert own.motor_time_constant == CRAZYFLIE_MOTOR and own.rate_derivative > 0
    phantom = _pitch_response(InnerGains(), DT, 1.0, tilt=0.05)[:, 0]
    settled = _pitch_response(own, DT, 1.0, tilt=0.05)[:, 0]
    assert np.abs(phantom[-40:]).max() > 0.05
    assert np.abs(settled[-40:]).max() < 0.05 * 0.01
