"""The plant interface of ``ccgmpc fly``: what a plant reports, what it is commanded, and
how a plant factory is called.

A plant is anything with ``reset(x0, yaw)``, ``advance(command)`` and
``estimate()`` (:class:`Plant`); a factory ``f(context: PlantContext) -> Plant`` makes
one.  The linear model and the simulators implement it; the flight loop drives it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ccgmpc.plant.vehicle import CTBR, Vehicle
from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG


@dataclass(frozen=True, eq=False)
class Estimate:
    """What a plant reports: the model state x (NED, [p; v; a]), the heading ψ (rad, NED)
    and, when the plant has one, the attitude (body FRD → NED rotation matrix)."""

    x: np.ndarray
    yaw: float = 0.0
    attitude: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Command:
    """One tick's command: the jerk u (model), its CTBR realisation, the setpoint x̄(r)
    (absolute, NED) and ``next_region``, the set the certificate puts e⁺ = x⁺ − x̄(r) in."""

    u: np.ndarray
    ctbr: CTBR
    setpoint: np.ndarray
    next_region: CCG
    tick: int


class Plant(Protocol):
    """A vehicle to fly: the linear model, or a simulator behind the vehicle interface."""

    def reset(self, x0: np.ndarray, yaw: float) -> None:
        """Start at model state x0 (NED) with heading yaw."""

    def advance(self, command: Command) -> None:
        """Move on by one tick Ts under ``command``."""

    def estimate(self) -> Estimate:
        """The current state estimate."""


@dataclass(frozen=True)
class PlantContext:
    """What a plant factory gets: the controller, the vehicle, the disturbance law of the
    linear plant, a random generator and the plant options of the command line (name →
    text or None, e.g. ``{"wind": "3,0,0", "noise": None}``)."""

    controller: Controller
    vehicle: Vehicle
    disturbance: str = "none"
    rng: np.random.Generator = field(default_factory=np.random.default_rng)
    options: Mapping[str, str | None] = field(default_factory=dict)


PlantFactory = Callable[[PlantContext], Plant]
