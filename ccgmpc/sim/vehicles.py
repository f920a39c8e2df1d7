"""rotorpy parameter sets of the vehicles the simulator flies, and the spec each one matches.

``phantom``      a Phantom-class quadrotor built here to match ``configs/phantom4pro.yaml``;
``hummingbird``  rotorpy's bundled AscTec Hummingbird, spec ``configs/hummingbird.yaml``;
``crazyflie``    rotorpy's bundled Crazyflie 2.0, spec ``configs/crazyflie.yaml``.

The Phantom set takes its mass (1.375 kg) and thrust limit (Tmax = 18 N) from
the spec; the rest are assumptions, each stated where it is set:

* arm d = 0.175 m: half the 350 mm diagonal wheelbase of DJI's Phantom 4 Pro
  specification sheet (which also gives the 1375 g take-off weight);
* inertia: the Hummingbird's, scaled by m·d² (same mass distribution in
  proportion), giving I = diag(0.0106, 0.0107, 0.0205) kg·m²; published
  estimates for 1.2–1.5 kg quadrotors of this size lie in 0.01–0.02 kg·m²;
* rotor: k_η chosen so that four rotors at ω_max = 1000 rad/s give exactly
  Tmax (k_η = Tmax / (4 ω_max²)); k_m/k_η = 0.029 m, the Hummingbird's ratio
  scaled by the propeller diameter (9.4 in against 8 in); motor time constant
  τ_m = 0.03 s (a 9-inch propeller is slower to spin up than the Hummingbird's
  8-inch, 0.005 s, and faster than the Crazyflie's brushed motors, 0.072 s);
* aerodynamics: parasitic and rotor drag, induced inflow and translational
  lift are the Hummingbird's coefficients scaled by the hover thrust per rotor
  (×2.75), parasitic drag by the frontal area (×2);
* body-rate loop of rotorpy's ``cmd_ctbr``: ω̇ = −k_w (ω − ω_cmd) with
  k_w = 30 s⁻¹, a 33 ms rate loop, typical of a tuned autopilot.

rotorpy's Hummingbird keeps rotorpy's own k_w = 1 s⁻¹ (a 1 s body-rate time
constant): with it the vehicle cannot follow rate commands within a tick, and
the measured mismatch shows it.  The derived specs take mass, g and
Tmax = 4 k_η ω_max² from the parameters; T̃, Ω and the position and velocity
limits are the Phantom spec's proportions (T̃ = 0.22 m·g, Ω = 2π rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

VehicleName = Literal["phantom", "hummingbird", "crazyflie"]
VEHICLES: tuple[VehicleName, ...] = ("phantom", "hummingbird", "crazyflie")
CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SPEC_FILES: dict[str, str] = {
    "phantom": "phantom4pro.yaml",
    "hummingbird": "hummingbird.yaml",
    "crazyflie": "crazyflie.yaml",
}
ROTORPY_G = 9.81
"""rotorpy's gravity (m/s²), fixed in its multirotor model."""

PHANTOM_ARM = 0.175
PHANTOM_MASS = 1.375
PHANTOM_MAX_THRUST = 18.0
PHANTOM_OMEGA_MAX = 1000.0


@dataclass(frozen=True)
class SimVehicle:
    """A rotorpy parameter dict (read-only) and the name of the spec it matches."""

    name: str
    params: MappingProxyType
    spec_file: str

    @property
    def max_thrust(self) -> float:
        """Tmax = n k_η ω_max² (N): what the rotors deliver at their speed limit."""
        p = self.params
        return float(p["num_rotors"] * p["k_eta"] * p["rotor_speed_max"] ** 2)

    @property
    def mass(self) -> float:
        """Mass in kg."""
        return float(self.params["mass"])

    def rotor_speed(self, thrust: float) -> float:
        """The equal rotor speed that gives collective ``thrust`` (N), within the speed limits."""
        p = self.params
        w = np.sqrt(max(thrust, 0.0) / (p["num_rotors"] * p["k_eta"]))
        return float(np.clip(w, p["rotor_speed_min"], p["rotor_speed_max"]))


def _rotors(d: float) -> dict[str, np.ndarray]:
    s = d * np.sqrt(0.5)
    return {
        "r1": np.array([s, s, 0.0]),
        "r2": np.array([s, -s, 0.0]),
        "r3": np.array([-s, -s, 0.0]),
        "r4": np.array([-s, s, 0.0]),
    }


def _phantom_params() -> dict[str, Any]:
    from rotorpy.vehicles.hummingbird_params import quad_params as hb

    d_hb = float(np.linalg.norm(hb["rotor_pos"]["r1"]))
    inertia_scale = PHANTOM_MASS * PHANTOM_ARM**2 / (hb["mass"] * d_hb**2)
    k_eta = PHANTOM_MAX_THRUST / (4 * PHANTOM_OMEGA_MAX**2)
    hover_ratio = PHANTOM_MASS / hb["mass"]
    omega_ratio = np.sqrt(PHANTOM_MASS / k_eta) / np.sqrt(hb["mass"] / hb["k_eta"])
    aero = hover_ratio / omega_ratio
    return {
        "mass": PHANTOM_MASS,
        "Ixx": hb["Ixx"] * inertia_scale,
        "Iyy": hb["Iyy"] * inertia_scale,
        "Izz": hb["Izz"] * inertia_scale,
        "Ixy": 0.0,
        "Iyz": 0.0,
        "Ixz": 0.0,
        "num_rotors": 4,
        "rotor_radius": 0.12,
        "rotor_pos": _rotors(PHANTOM_ARM),
        "rotor_directions": np.array([1, -1, 1, -1]),
        "rI": np.zeros(3),
        "c_Dx": 2 * hb["c_Dx"],
        "c_Dy": 2 * hb["c_Dy"],
        "c_Dz": 2 * hb["c_Dz"],
        "k_eta": k_eta,
        "k_m": 0.029 * k_eta,
        "k_d": hb["k_d"] * aero,
        "k_z": hb["k_z"] * aero,
        "k_h": hb["k_h"] * hover_ratio,
        "k_flap": 0.0,
        "tau_m": 0.03,
        "rotor_speed_min": 0.0,
        "rotor_speed_max": PHANTOM_OMEGA_MAX,
        "motor_noise_std": 0.0,
        "k_w": 30.0,
        "k_v": 10.0,
        "kp_att": hb["kp_att"],
        "kd_att": hb["kd_att"],
    }


def load_vehicle(name: str) -> SimVehicle:
    """The rotorpy parameters of ``name`` (one of :data:`VEHICLES`); needs rotorpy installed."""
    if name == "phantom":
        params = _phantom_params()
    elif name == "hummingbird":
        from rotorpy.vehicles.hummingbird_params import quad_params

        params = dict(quad_params)
    elif name == "crazyflie":
        from rotorpy.vehicles.crazyflie_params import quad_params

        params = dict(quad_params)
    else:
        raise ValueError(f"vehicle must be one of {', '.join(VEHICLES)}, got {name!r}")
    return SimVehicle(name, MappingProxyType(params), SPEC_FILES[name])


def derived_spec_text(vehicle: SimVehicle) -> str:
    """The spec of a bundled rotorpy vehicle (module docstring): how its config file was made."""
    m, g = vehicle.mass, ROTORPY_G
    return (
        f"# rotorpy's {vehicle.name}: mass and Tmax = 4 k_eta w_max^2 from its parameters,\n"
        "# T~ = 0.22 m g, Omega = 2 pi and the limits in the Phantom spec's proportions.\n"
        "system: {kind: triple_integrator, axes: 3}\n"
        "vehicle:\n"
        f"  mass: {m:.6g}\n"
        f"  max_thrust: {vehicle.max_thrust:.6g}\n"
        f"  rate_thrust: {0.22 * m * g:.4g}\n"
        "  max_rate: 2*pi\n"
        "  position_max: [20, 20, 20]\n"
        "  velocity_max: [10, 10, 6]\n"
        f"  g: {g}\n"
        "controller:\n"
        "  Ts: 0.1\n  N: 4\n  n_horizons: 3\n"
        "  Q: [1000, 1000, 1000, 100, 100, 100, 10, 10, 10]\n"
        "  R: [0.1, 0.1, 0.1]\n"
        "disturbance:\n  Dmax: 0.2\n"
    )
