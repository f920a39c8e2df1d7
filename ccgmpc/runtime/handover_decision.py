"""The LQR handover decision x ∈ X_0, in the stages of :class:`~ccgmpc.data.design.Handover`.

1. x outside the interval hull [box_lo, box_hi] of X_0: not inside.
2. A stored inner map G⁺ (X_0 unconstrained, G G⁺ = I): ξ = G⁺(x − c) solves
   G ξ + c = x, so every block norm of ξ ≤ 1 proves x ∈ X_0 (sufficient).
3. X_0 a zonotope plus one ellipsoid: the box least-squares test of
   :mod:`ccgmpc.runtime.handover`, which proves inclusion or exclusion.
4. Otherwise the exact conic membership test: depth ≤ 1 + ``tol`` (a solver
   failure reads as depth ∞, "not inside", so MPC keeps control).
"""

from __future__ import annotations

import numpy as np

from ccgmpc.data.design import Handover
from ccgmpc.runtime.checks import MembershipSolver
from ccgmpc.runtime.handover import BoxEllipsoidTest
from ccgmpc.sets import CCG


class HandoverDecision:
    """The staged test x ∈ X_0 for one terminal set X_0 and its stored :class:`Handover`.

    Immutable after construction; the exact stage uses the caller's (per-thread)
    :class:`MembershipSolver` of X_0.
    """

    def __init__(self, terminal: CCG, handover: Handover) -> None:
        self.terminal = terminal
        self.tol = float(handover.tol)
        self._box_lo = np.ascontiguousarray(handover.box_lo, dtype=float)
        self._box_hi = np.ascontiguousarray(handover.box_hi, dtype=float)
        self._inner_map = _checked_inner_map(terminal, handover.inner_map)
        self._box_ellipsoid: BoxEllipsoidTest | None = None
        if BoxEllipsoidTest.applies(terminal):
            try:  # a sufficient fast test only: without it the exact test decides
                self._box_ellipsoid = BoxEllipsoidTest(terminal)
            except ValueError:
                self._box_ellipsoid = None
        blocks = terminal.blocks()
        self._linf = np.concatenate(
            [np.arange(sl.start, sl.stop) for kind, sl in blocks if kind == "linf"] or [[]]
        ).astype(int)
        self._l2 = tuple(sl for kind, sl in blocks if kind == "l2")

    def contains(self, x: np.ndarray, exact: MembershipSolver) -> bool:
        """x ∈ X_0, decided in the stages of the module docstring."""
        if (x < self._box_lo).any() or (x > self._box_hi).any():
            return False
        if self._inner_map is not None:
            xi = self._inner_map @ (x - self.terminal.c)
            if (self._linf.size == 0 or np.abs(xi[self._linf]).max() <= 1.0) and all(
                float(np.linalg.norm(xi[sl])) <= 1.0 for sl in self._l2
            ):
                return True
        if self._box_ellipsoid is not None:
            verdict = self._box_ellipsoid.decide(x, 1.0 + self.tol)
            if verdict is not None:
                return verdict
        return exact.depth(x) <= 1.0 + self.tol


def _checked_inner_map(F: CCG, inner_map: np.ndarray | None) -> np.ndarray | None:
    """The stored G⁺, refused unless X_0 is unconstrained and G G⁺ = I (so ξ = G⁺(x − c)
    really satisfies G ξ + c = x and stage 2 is sound)."""
    if inner_map is None:
        return None
    M = np.ascontiguousarray(inner_map, dtype=float)
    if (
        not F.is_unconstrained
        or M.shape != (F.n_generators, F.dim)
        or not np.allclose(F.G @ M, np.eye(F.dim), rtol=0.0, atol=1e-9)
    ):
        raise ValueError("the handover's inner map is not a right inverse of X_0's generators")
    return M
