"""The LQR handover decision x ∈ X_0, in the stages of :class:`~ccgmpc.data.design.Handover`.

Every "yes" is a :class:`~ccgmpc.runtime.handover.HandoverCertificate`: a candidate ξ whose
certified depth bound (rounding included) is ≤ 1 + ``tol``, τ_c of
:func:`~ccgmpc.runtime.handover.lqr_tolerance`.  A "no" only keeps MPC in control.

1. x outside the interval hull [box_lo, box_hi] of X_0: not inside.
2. A stored inner map G⁺ (X_0 unconstrained, G G⁺ ≈ I): the candidate ξ = G⁺(x − c).
3. X_0 a zonotope plus one ellipsoid: the box least-squares test of
   :mod:`ccgmpc.runtime.handover`, which certifies inclusion or proves exclusion.
4. Otherwise the minimiser of the exact conic membership test as the candidate (a
   solver failure gives none, "not inside", so MPC keeps control).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ccgmpc.data.design import Handover
from ccgmpc.runtime.checks import DepthConstants, MembershipSolver
from ccgmpc.runtime.handover import BoxEllipsoidConstants, BoxEllipsoidTest, HandoverCertificate
from ccgmpc.runtime.native import read_only_view
from ccgmpc.sets import CCG


@dataclass(frozen=True, eq=False)
class HandoverConstants:
    """The data of the stages 1–3 of the module docstring (arrays read-only): ``limit`` =
    1 + τ_c (−∞ without a usable τ_c: nothing is accepted), the hull ``box_lo``, ``box_hi``,
    the centre ``c`` of X_0, the checked ``inner_map`` G⁺ (None without one), the constants
    of the depth certificate of X_0 every "yes" is bounded by, and those of the
    box-ellipsoid test (None when X_0 is not a zonotope plus one ellipsoid)."""

    limit: float
    box_lo: np.ndarray
    box_hi: np.ndarray
    c: np.ndarray
    inner_map: np.ndarray | None
    depth: DepthConstants
    box_ellipsoid: BoxEllipsoidConstants | None


class HandoverDecision:
    """The staged test x ∈ X_0 for one terminal set X_0 and its stored :class:`Handover`.

    Immutable after construction; the exact stage uses the caller's (per-thread)
    :class:`MembershipSolver` of X_0.
    """

    def __init__(
        self,
        terminal: CCG,
        handover: Handover,
        closed_loop: tuple[np.ndarray, np.ndarray, np.ndarray],
    ) -> None:
        """``closed_loop`` = (A, B, K) of the model; ``tol`` becomes the certified τ_c."""
        self.terminal = terminal
        self._certificate = HandoverCertificate(terminal, float(handover.tol), *closed_loop)
        self.tol = self._certificate.tol
        self._box_lo = np.ascontiguousarray(handover.box_lo, dtype=float)
        self._box_hi = np.ascontiguousarray(handover.box_hi, dtype=float)
        self._inner_map = _checked_inner_map(terminal, handover.inner_map)
        self._box_ellipsoid: BoxEllipsoidTest | None = None
        if BoxEllipsoidTest.applies(terminal):
            try:  # a sufficient fast test only: without it the exact test decides
                self._box_ellipsoid = BoxEllipsoidTest(terminal)
            except ValueError:
                self._box_ellipsoid = None

    def constants(self) -> HandoverConstants:
        """The stages' data (:class:`HandoverConstants`)."""
        inner, test = self._inner_map, self._box_ellipsoid
        return HandoverConstants(
            self._certificate.limit, read_only_view(self._box_lo), read_only_view(self._box_hi),
            read_only_view(np.asarray(self.terminal.c, dtype=float)),
            None if inner is None else read_only_view(inner), self._certificate.depth.constants(),
            None if test is None else test.constants(),
        )  # fmt: skip

    def contains(self, x: np.ndarray, exact: MembershipSolver) -> bool:
        """x ∈ X_0, decided in the stages of the module docstring; always False, at once,
        when no tolerance τ_c is certified (limit −∞: no stage could be accepted)."""
        if self._certificate.limit == -math.inf:
            return False
        if (x < self._box_lo).any() or (x > self._box_hi).any():
            return False
        inner = self._inner_map
        if inner is not None and self._certificate.accepts(x, inner @ (x - self.terminal.c)):
            return True
        if self._box_ellipsoid is not None:
            verdict = self._box_ellipsoid.decide(x, 1.0 + self.tol)
            if verdict is not None:
                return verdict
        return self._certificate.accepts(x, exact.solve(x)[1])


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
