"""Stored value types of a controller design: the estimate budget, the reference limits, the
handover rule and the design itself.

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
    estimator must saturate â to the bound and rate-limit it to the rate.  ``gain``
    is the filter's low-pass gain λ the spec asks for (None: the estimator's
    default); the certificate holds for every λ ∈ (0, 1].
    """

    bound: float
    rate: float
    gain: float | None = None


@dataclass(frozen=True)
class ReferenceLimits:
    """The limits a moving reference x̄, j̄ keeps: ``speed`` (V_h, V_v) m/s, bounds on the
    horizontal norm and the vertical magnitude of v̄, ``acceleration`` (a_h, a_v) m/s², the
    semi-axes of the ellipsoid ‖(ā_x/a_h, ā_y/a_h, ā_z/a_v)‖ ≤ 1 that holds the model
    state ā (drag compensation included), and ``jerk``
    r_j = max ‖j̄‖₂ (m/s³); ``max_speed`` bounds ‖v̄‖₂ (None: no bound beyond V_h, V_v).

    A build with a ``reference`` stores them; its X and U are those of the error
    e = x − x̄ and u_e = u − j̄, tightened by these limits (docs/design.md, "A
    reference with velocity")."""

    speed: tuple[float, float]
    acceleration: tuple[float, float]
    jerk: float
    max_speed: float | None = None

    def __post_init__(self) -> None:
        values = (*self.speed, *self.acceleration, self.jerk)
        if self.max_speed is not None:
            values += (self.max_speed,)
        if len(self.speed) != 2 or len(self.acceleration) != 2:
            raise ValueError("reference speed and acceleration are (horizontal, vertical) pairs")
        if not all(np.isfinite(v) and v > 0 for v in values):
            raise ValueError(f"reference limits must be positive finite numbers, got {values}")

    def scaled(self, factor: float) -> ReferenceLimits:
        """Every limit times ``factor``."""
        top = None if self.max_speed is None else self.max_speed * factor
        return ReferenceLimits(
            (self.speed[0] * factor, self.speed[1] * factor),
            (self.acceleration[0] * factor, self.acceleration[1] * factor),
            self.jerk * factor,
            top,
        )

    def violation(self, states: np.ndarray, jerks: np.ndarray) -> float:
        """The largest relative excess of the limits over the rows of ``states`` (·, 9) and
        ``jerks`` (·, 3); ≤ 0 when every limit holds."""
        v, a = states[:, 3:6], states[:, 6:9]
        a_h, a_v = self.acceleration
        ratios = [
            np.linalg.norm(v[:, :2], axis=1) / self.speed[0],
            np.abs(v[:, 2]) / self.speed[1],
            np.linalg.norm(a / np.array([a_h, a_h, a_v]), axis=1),
            np.linalg.norm(jerks, axis=1) / self.jerk,
        ]
        if self.max_speed is not None:
            ratios.append(np.linalg.norm(v, axis=1) / self.max_speed)
        return float(max(np.max(r, initial=0.0) for r in ratios)) - 1.0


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
