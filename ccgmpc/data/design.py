"""Stored value types of a controller design: the estimate budget, the handover rule and the
design itself.

A :class:`Design` is everything the offline stage proves about one spec before
problems are compiled.  It is a plain value: the cache stores it and the
runtime reads it back without any build-side code.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ccgmpc.data.certificate import Certificate
from ccgmpc.sets import CCG

Mode = Literal["robust", "thesis"]


@dataclass(frozen=True)
class Estimate:
    """The budget of an onboard estimate â of the external acceleration (m/s², per axis).

    |â|∞ ≤ ``bound`` (W) and |â⁺ − â|∞ ≤ ``rate`` (δ) per tick.  The controller
    then acts on the error e = x − [r; 0; −â]; the build tightens the acceleration
    set by W and certifies that the acceleration part of D holds the δ-box
    (docs/design.md, "Drag and the external-acceleration estimate").  The
    estimator must saturate â to the bound and rate-limit it to the rate.
    """

    bound: float
    rate: float


@dataclass(frozen=True, eq=False)
class Handover:
    """When the runtime hands over to the LQR u = −K x.

    The LQR acts only if ``lqr_allowed`` (the certificate shows K·F ⊆ U, F ⊆ X
    and F RPI) and x ∈ F.  Membership is decided in stages so that the
    common cases cost microseconds:

    1. x outside the interval hull [box_lo, box_hi] of F: not in F.
    2. ``inner_map`` (F unconstrained, G⁺ a right inverse of its generators):
       ξ = G⁺(x − c) solves G ξ + c = x; if every block norm of ξ is ≤ 1 then
       x ∈ F (sufficient).
    3. For a zonotope plus one ellipsoid, the runtime's box least-squares test
       (:mod:`ccgmpc.runtime.handover`; sufficient).
    4. Otherwise the exact conic membership test with tolerance ``tol``.
    """

    lqr_allowed: bool
    reason: str
    box_lo: np.ndarray
    box_hi: np.ndarray
    inner_map: np.ndarray | None = None
    tol: float = 1e-9


@dataclass(frozen=True, eq=False)
class Design:
    """Terminal set, sequence and certificate of one spec (see docs/architecture.md).

    ``sequence[0]`` is the terminal set X_0 and ``sequence[j]`` the j-step set.
    In robust mode ``tightened[j]`` is Ŝ_j ⊆ sequence[j] ⊖ D for j < J; it is
    empty in thesis mode.
    """

    mode: Mode
    terminal_method: str
    sequence: tuple[CCG, ...]
    tightened: tuple[CCG, ...]
    handover: Handover
    certificate: Certificate
    timings: dict[str, float]
    solver_margin: float
    """ε: how far (∞-norm) a successor may miss Ŝ_j; the robust tightening absorbs it."""

    @property
    def terminal(self) -> CCG:
        return self.sequence[0]

    @property
    def sets(self) -> tuple[CCG, ...]:
        """Every set of the design: the sequence, then the tightened sets."""
        return self.sequence + self.tightened

    @property
    def last_index(self) -> int:
        """J = n_horizons·N, the index of the region of attraction."""
        return len(self.sequence) - 1
