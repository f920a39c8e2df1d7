"""The inner attitude and thrust loop: what a flight stack runs at its rate-loop rate.

Over one tick the model moves the thrust acceleration linearly,

    a_T(t) = a_T,k + t u_k,    t ∈ [0, Ts],   a_T,k = a_k − (0, 0, g)     (eq. 3.26b, 4.3)

so the thrust T_d(t) = m ‖a_T(t)‖, its rate Ṫ_d = m e_Tᵀu (e_T = a_T/‖a_T‖) and the
thrust direction z_d(t) = −e_T(t) (FRD: thrust along −z_B) are known at every
instant of the tick.  A CTBR command held over the tick meets them only as well
as the motors and the rate loop follow it: with motors of time constant τ_m the
thrust lags by τ_m Ṫ, and a rate loop ω̇ = k_w (ω_c − ω) leaves the thrust axis
behind by (ω_c − ω)/k_w.  Both show up in the realised mismatch d_a.  Run every
``period`` (a sub-step of the tick), with the measured attitude R (body FRD →
NED), body rates ω (FRD) and collective rotor thrust T, the loop commands

    T_c = clip(T_d(t⁺) + τ_m Ṫ_d + k_T (T_d(t) − T), 0, Tmax)            (lead + thrust feedback)
    ω_d = ω_ff(t⁺) + k_R [Rᵀ(z_B × z_d(t))]_xy                           (rates: eq. 4.8 + attitude)
    ω_c = ω_d + k_D (ω_d − ω_xy) − k_A α̂,  scaled to ‖ω_c‖ ≤ Ω          (rate damping, limit)

with t⁺ = t + period/2 the middle of the sub-step, ω_ff the rates of eq. 4.8,
p = (m/T_d) y_Bᵀu, q = −(m/T_d) x_Bᵀu, on the measured body axes, and the yaw rate
r_c of the tick's CTBR command slewed at most ṙ_max·period per sub-step (the
loop's state, with the last measured rates of α̂, below): a rotor can turn the
vehicle about z_B only by the small drag torque k_m/k_η of its thrust, so a
yaw-rate step asks the rate loop for far more torque than the rotors give
without saturating (on rotorpy's Phantom 1.57 rad/s asks I_zz k_w Δr ≈ 1 N·m
against ≈ 0.13 N·m at hover), and the saturated rotors drop the thrust (to
8.9 N) and tilt the vehicle off the plan (|d_a| = 2.1 m/s²).  z_B × z_d is the
rotation axis that turns z_B towards z_d at a rate proportional to the angle
between them (|z_B × z_d| = sin θ), expressed in the body frame by Rᵀ; its
body-z component is zero.

For a motor that is first order in thrust, Ṫ = (T_c − T)/τ_m, the thrust error
ε = T − T_d obeys ε̇ = −(1 + k_T) ε/τ_m: the lead removes the lag and k_T speeds
the decay.  For a rate loop ω̇ = k_w (ω_c − ω) the attitude error θ obeys
θ̈ + k_w (1 + k_D) θ̇ + k_w (1 + k_D) k_R θ = −ω̇_ff.  The limits keep the
command within Tmax and Ω; what the vehicle then does is measured, not
certified.

**The vehicle's rate loop and motors.**  rotorpy's ``cmd_ctbr`` rate loop commands
the angular acceleration α_c = k_w (ω_c − ω) as a moment I α_c, and the rotors
deliver it through their lag, first order with τ_m (linearised about hover), so
τ_m α̇ + α = α_c, α = ω̇: the inertia cancels, and the mass only sets the hover
point.  With the rate damping the roll/pitch rate then obeys

    τ_m ω̈ + (1 + k_w k_A) ω̇ + k_w (1 + k_D) ω = k_w (1 + k_D) ω_d,

damping ratio ζ = (1 + k_w k_A) / (2 √(τ_m k_w (1 + k_D))), where k_A (s) is the
``rate_derivative`` gain: ω_c −= k_A α̂, α̂ = (ω − ω_prev)/period the measured
rates' change over the last sub-step (the D-term of a rate controller; 0 on the
first sub-step after a reset).  The gains were tuned on rotorpy's Phantom (k_w = 30 s⁻¹,
τ_m = 0.03 s: ζ = 0.37 with k_A = 0); on the Crazyflie (k_w = 200 s⁻¹,
τ_m = 0.072 s) the same gains give ζ = 0.093, and the loop sampled every 5 ms
is unstable: the vehicle tumbles.  :meth:`InnerGains.for_vehicle` therefore
takes τ_m for the thrust lead and the smallest k_A ≥ 0 that gives
ζ ≥ ``MIN_RATE_DAMPING_RATIO`` = 0.35, keeping the Phantom's other gains; the
Phantom (ζ = 0.37) keeps k_A = 0 and its gains exactly.

Build-free: numpy and the plant layer only.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from ccgmpc.flight.vehicle import MIN_THRUST_ACCELERATION
from ccgmpc.plant.vehicle import CTBR, Vehicle

_E3 = np.array([0.0, 0.0, 1.0])
MIN_RATE_DAMPING_RATIO = 0.35
"""ζ of the rate loop with motors that :meth:`InnerGains.for_vehicle` keeps at least (the
Phantom's tuning gives 0.37, module docstring)."""


@dataclass(frozen=True)
class InnerGains:
    """``motor_time_constant`` τ_m (s), ``thrust_gain`` k_T, ``attitude_gain`` k_R (1/s),
    ``rate_damping`` k_D, ``yaw_acceleration`` ṙ_max (rad/s², the slew of the yaw rate),
    ``rate_derivative`` k_A (s, the D-term on the measured rates) (module docstring).
    The defaults are the Phantom's tuning; :meth:`for_vehicle` adapts them to a vehicle."""

    motor_time_constant: float = 0.03
    thrust_gain: float = 2.0
    attitude_gain: float = 15.0
    rate_damping: float = 1.0
    yaw_acceleration: float = 3.0
    rate_derivative: float = 0.0

    def __post_init__(self) -> None:
        names = ("motor_time_constant", "thrust_gain", "attitude_gain", "rate_damping")
        for name in (*names, "yaw_acceleration", "rate_derivative"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"inner loop {name} must be a non-negative number, got {value!r}")

    @classmethod
    def for_vehicle(cls, rate_gain: float, motor_time_constant: float) -> InnerGains:
        """The gains for a vehicle whose rate loop is ω̇ = k_w (ω_c − ω) (``rate_gain`` k_w,
        1/s) through motors of time constant τ_m (``motor_time_constant``, s): the lead
        τ_m, and the smallest k_A ≥ 0 with ζ ≥ MIN_RATE_DAMPING_RATIO at the default k_D
        (module docstring); the other gains are the defaults."""
        k_w, tau = float(rate_gain), float(motor_time_constant)
        if not (np.isfinite(k_w) and k_w > 0 and np.isfinite(tau) and tau >= 0):
            raise ValueError(
                f"rate gain must be positive and motor time constant non-negative: {k_w}, {tau}"
            )
        base = cls(motor_time_constant=tau)
        need = 2.0 * MIN_RATE_DAMPING_RATIO * np.sqrt(tau * k_w * (1.0 + base.rate_damping))
        return replace(base, rate_derivative=float(max(0.0, (need - 1.0) / k_w)))

    def rate_damping_ratio(self, rate_gain: float) -> float:
        """ζ of the rate loop with motors under these gains (module docstring), for a vehicle
        whose rate loop has gain ``rate_gain`` k_w and whose motors lag by the lead τ_m."""
        k_w, tau = float(rate_gain), self.motor_time_constant
        if tau == 0:
            return float("inf")
        return (1.0 + k_w * self.rate_derivative) / (
            2.0 * np.sqrt(tau * k_w * (1.0 + self.rate_damping))
        )


@dataclass(frozen=True, eq=False)
class TickPlan:
    """One tick of the model: a_T(t) = ``thrust_acceleration`` + t·``jerk`` (NED, m/s², m/s³)
    and the body yaw rate ``yaw_rate`` (rad/s) of the tick's CTBR command."""

    thrust_acceleration: np.ndarray
    jerk: np.ndarray
    yaw_rate: float

    @classmethod
    def of_tick(cls, x: npt.ArrayLike, command: CTBR, u: npt.ArrayLike, g: float) -> TickPlan:
        """The plan of the tick that starts at model state x under jerk u and its ``command``."""
        xv = np.asarray(x, dtype=float)
        return cls(xv[6:9] - g * _E3, np.asarray(u, dtype=float), float(command.body_rates[2]))

    def at(self, t: float) -> np.ndarray:
        """a_T(t)."""
        return self.thrust_acceleration + t * self.jerk


class InnerLoop:
    """The loop of the module docstring for one vehicle, run every ``period`` seconds;
    ``yaw_rate`` is the last commanded yaw rate r_c (rad/s, 0 at the start), and the last
    measured roll/pitch rates are kept for the rate derivative (none at the start)."""

    def __init__(self, vehicle: Vehicle, period: float, gains: InnerGains | None = None) -> None:
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"inner loop period must be a positive number of s, got {period!r}")
        self.vehicle = vehicle
        self.period = float(period)
        self.gains = gains or InnerGains()
        self.yaw_rate = 0.0
        self._last_rates: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the last yaw-rate command and measured rates (a vehicle at rest)."""
        self.yaw_rate = 0.0
        self._last_rates = None

    def command(
        self,
        plan: TickPlan,
        t: float,
        attitude: np.ndarray,
        rates: np.ndarray,
        thrust: float,
    ) -> CTBR:
        """The thrust (N) and body rates (FRD, rad/s) to hold from t to t + period, from the
        measured ``attitude`` (FRD → NED), ``rates`` (FRD) and rotor ``thrust`` (N).

        The returned :class:`CTBR` has ``thrust_rate`` = Ṫ_d, the planned thrust rate.
        """
        v, k = self.vehicle, self.gains
        slew = k.yaw_acceleration * self.period
        self.yaw_rate += float(np.clip(plan.yaw_rate - self.yaw_rate, -slew, slew))
        t_mid = t + 0.5 * self.period
        a_now, a_mid = plan.at(t), plan.at(t_mid)
        n_now, n_mid = float(np.linalg.norm(a_now)), float(np.linalg.norm(a_mid))
        R = np.asarray(attitude, dtype=float)
        measured = np.array(rates, dtype=float)[:2]
        last, self._last_rates = self._last_rates, measured
        if min(n_now, n_mid) < MIN_THRUST_ACCELERATION:
            thrust = float(np.clip(v.mass * n_mid, 0.0, v.max_thrust))
            return CTBR(thrust, 0.0, np.array([0.0, 0.0, self.yaw_rate]))
        e_mid = a_mid / n_mid
        T_mid = v.mass * n_mid
        thrust_rate = float(v.mass * (e_mid @ plan.jerk))
        lead = T_mid + k.motor_time_constant * thrust_rate
        T_c = float(np.clip(lead + k.thrust_gain * (v.mass * n_now - thrust), 0.0, v.max_thrust))
        x_B, y_B, z_B = R.T
        feed = (v.mass / T_mid) * np.array([y_B @ plan.jerk, -(x_B @ plan.jerk)])
        tilt = (R.T @ np.cross(z_B, -a_now / n_now))[:2]
        desired = feed + k.attitude_gain * tilt
        rp = desired + k.rate_damping * (desired - measured)
        if k.rate_derivative and last is not None:
            rp = rp - (k.rate_derivative / self.period) * (measured - last)
        norm = float(np.linalg.norm(rp))
        if norm > v.max_rate:
            rp *= v.max_rate / norm
        return CTBR(T_c, thrust_rate, np.array([rp[0], rp[1], self.yaw_rate]))
