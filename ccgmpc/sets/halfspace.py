"""Half-spaces H = {x : hᵀx ≤ β} against CCGs: a containment test and the exact cut.

A half-space is not bounded, so it is not a CCG; its intersection with a
bounded CCG Z is one.  If ℓ ≤ min {hᵀx : x ∈ Z} then

    Z ∩ H = {x ∈ Z : ℓ ≤ hᵀx ≤ β} = Z ∩_h [ℓ, β],

the generalised intersection (thesis eq. 3.24c) with the interval [ℓ, β], one
ℓ∞ generator and one equality row more than Z.  Any lower bound ℓ gives the
same set, so a sound one makes the cut exact.  Containment Z ⊆ H holds iff
h_Z(h) ≤ β; :meth:`HalfSpace.margin` decides it from an upper bound on h_Z(h): exact
(closed form) for a CCG without equality rows, else a conic bound whose soundness rests
on the solver's dual residual being below :data:`SUPPORT_SLACK` (not derived here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccgmpc.sets.ccg import CCG, ArrayLike

SUPPORT_SLACK = 1e-7
"""Relative slack added to a conic support bound.  It covers a dual iterate whose residual
is ~1e-8 at the solver's tolerances (measured, not derived), so that the weak-duality
bound of an almost-feasible dual still bounds h_Z from above."""


@dataclass(frozen=True, eq=False)
class HalfSpace:
    """H = {x : hᵀx ≤ β}, h = ``normal`` (non-zero, finite) and β = ``offset``."""

    normal: np.ndarray
    offset: float

    def __init__(self, normal: ArrayLike, offset: float) -> None:
        h = np.array(normal, dtype=float).reshape(-1)
        if h.size == 0 or not np.all(np.isfinite(h)) or not np.any(h):
            raise ValueError("a half-space needs a finite, non-zero normal")
        if not np.isfinite(offset):
            raise ValueError(f"a half-space needs a finite offset, got {offset}")
        h.setflags(write=False)
        object.__setattr__(self, "normal", h)
        object.__setattr__(self, "offset", float(offset))

    def upper(self, Z: CCG) -> float:
        """A sound upper bound on h_Z(h) = max {hᵀx : x ∈ Z} (:func:`support_bound`)."""
        self._check_dim(Z)
        return support_bound(Z, self.normal)

    def margin(self, Z: CCG) -> float:
        """β − (upper bound on h_Z(h)): a margin ≥ 0 proves Z ⊆ H."""
        return self.offset - self.upper(Z)

    def cut(self, Z: CCG) -> CCG:
        """Z ∩ H exactly: Z itself when :meth:`margin` proves Z ⊆ H, else Z ∩_h [ℓ, β] with ℓ
        a sound lower bound on min_Z hᵀx (module docstring).

        Raises ``ValueError`` when H misses Z (β < ℓ) or Z is empty.
        """
        if self.margin(Z) >= 0.0:
            return Z
        lower = -support_bound(Z, -self.normal)
        if not np.isfinite(lower):
            raise ValueError("cannot cut an empty set by a half-space")
        if self.offset < lower:
            raise ValueError(
                f"the half-space hᵀx ≤ {self.offset:.6g} misses the set (min hᵀx ≥ {lower:.6g})"
            )
        half = (self.offset - lower) / 2
        return Z.intersect(CCG.box([half], [lower + half]), R=self.normal[None, :])

    def _check_dim(self, Z: CCG) -> None:
        if Z.dim != self.normal.size:
            raise ValueError(f"half-space in R^{self.normal.size} against a set in R^{Z.dim}")


def support_bound(Z: CCG, direction: np.ndarray) -> float:
    """An upper bound on h_Z(l): the closed form (exact) when Z has no equality rows, else
    max(primal, −dual objective) of the conic program plus a relative ``SUPPORT_SLACK``
    (weak duality, sound while the dual residual stays below the slack); −inf for an
    empty Z."""
    value = float(Z._support_upper(np.asarray(direction, dtype=float)[None, :])[0])
    if Z.is_unconstrained or not np.isfinite(value):
        return value
    return value + SUPPORT_SLACK * max(1.0, abs(value))
