"""Wind for the rotorpy plant, parsed from one short string.

Vectors are given in the model frame (north, east, down, m/s) and handed to
rotorpy in its east-north-up world frame.

``none``                 still air;
``const:X,Y,Z``          a constant wind vector;
``sine:A,F``             sinusoidal gusts of amplitude A m/s at F Hz on the north
                         and east axes (east a quarter period behind), none vertical;
``dryden-light``,        Dryden turbulence (rotorpy's ``DrydenGust``) with the
``dryden-moderate``      low-altitude intensities of MIL-HDBK-1797: the wind at
                         6 m (20 ft) is W₂₀ = 7.7 m/s (15 kt, light) or 15.4 m/s
                         (30 kt, moderate); σ_w = 0.1 W₂₀ vertically and
                         σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4 horizontally
                         (h in ft, h ≥ 10 ft); the mean wind blows from the north
                         with the log profile W₂₀ ln(h/z₀)/ln(20 ft/z₀), z₀ = 0.15 ft.

rotorpy's Dryden model imports torch; it is the opt-in extra ``ccgmpc[dryden]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ccgmpc.plant.frames import ned_to_enu

DRYDEN_INSTALL = "Dryden wind needs torch: pip install 'ccgmpc[dryden]' (CPU build: torch==2.13.0)"
W20 = {"dryden-light": 7.7, "dryden-moderate": 15.4}
FT = 3.281
Z0_FT = 0.15
WIND_HELP = "none | const:X,Y,Z | sine:A,F | dryden-light | dryden-moderate"


class WindError(ValueError):
    """A wind string that cannot be parsed, or a missing optional dependency."""


@dataclass(frozen=True)
class WindSpec:
    """A parsed wind: ``kind`` and its parameters (model frame, m/s and Hz)."""

    kind: str
    vector: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude: float = 0.0
    frequency: float = 0.0

    def dryden_parameters(self, altitude: float) -> tuple[np.ndarray, np.ndarray]:
        """(mean wind NED, σ NED) of a Dryden class at ``altitude`` m (module docstring)."""
        w20 = W20[self.kind]
        h_ft = max(altitude * FT, 10.0)
        sigma_w = 0.1 * w20
        sigma_uv = sigma_w / (0.177 + 0.000823 * h_ft) ** 0.4
        mean = w20 * math.log(h_ft / Z0_FT) / math.log(20.0 / Z0_FT)
        return np.array([-mean, 0.0, 0.0]), np.array([sigma_uv, sigma_uv, sigma_w])

    def rotorpy(self, dt: float, altitude: float = 2.0) -> Any:
        """A rotorpy wind object with ``update(t, position)`` returning the ENU wind."""
        from rotorpy.wind import default_winds as dw

        if self.kind == "none":
            return dw.NoWind()
        if self.kind == "const":
            return dw.ConstantWind(*ned_to_enu(np.array(self.vector)))
        if self.kind == "sine":
            a, f = self.amplitude, self.frequency
            return dw.SinusoidWind(
                amplitudes=np.array([a, a, 0.0]),
                frequencies=np.array([f, f, f]),
                phase=np.array([0.25 / f, 0.0, 0.0]),
            )
        try:
            from rotorpy.wind.dryden_winds import DrydenGust
        except ImportError:
            raise WindError(DRYDEN_INSTALL) from None
        mean, sigma = self.dryden_parameters(altitude)
        return DrydenGust(dt=dt, avg_wind=ned_to_enu(mean), sig_wind=sigma[[1, 0, 2]],
                          altitude=altitude)  # fmt: skip

    def __str__(self) -> str:
        if self.kind == "const":
            return "const:" + ",".join(f"{v:g}" for v in self.vector)
        if self.kind == "sine":
            return f"sine:{self.amplitude:g},{self.frequency:g}"
        return self.kind


def _numbers(text: str, count: int, form: str) -> list[float]:
    try:
        values = [float(t) for t in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise WindError(f"wind: expected {form} with {count} finite numbers, got {text!r}")
    return values


def parse_wind(text: str) -> WindSpec:
    """Parse one of :data:`WIND_HELP`; :class:`WindError` (one line) otherwise."""
    t = text.strip().lower()
    if t in ("none", "dryden-light", "dryden-moderate"):
        return WindSpec(t)
    if t.startswith("const:"):
        x, y, z = _numbers(t[6:], 3, "const:X,Y,Z")
        return WindSpec("const", (x, y, z))
    if t.startswith("sine:"):
        a, f = _numbers(t[5:], 2, "sine:A,F")
        if a < 0 or f <= 0:
            raise WindError(f"wind: sine needs A ≥ 0 and F > 0, got {text!r}")
        return WindSpec("sine", amplitude=a, frequency=f)
    raise WindError(f"wind: unknown {text!r}; use {WIND_HELP}")
