"""The vehicle's physical parameters and its command (collective thrust and body rates)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ccgmpc.data.artifacts import Artifacts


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
