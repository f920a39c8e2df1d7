"""The runtime's membership test, ``MembershipSolver``: a reduced-accuracy solve is decided by
the certified depth bound, checked against an independent depth (cvxpy) on both sides.

Regression: on the drag-and-estimate flight config, a re-used Clarabel solver ended 92 of
21,504 boundary-sweep successors at ``AlmostSolved`` and the solver read them as outside,
although cvxpy put them at depth 0.9885 (inside).
"""

from __future__ import annotations

import clarabel
import cvxpy as cp
import numpy as np
import pytest

from ccgmpc.runtime.checks import MembershipSolver
from ccgmpc.sets import CCG
from ccgmpc.sets._conic import BlockNormProblem

Solve = tuple[clarabel.SolverStatus, float, np.ndarray]


def _set() -> CCG:
    """A ball plus a box, sheared: {G ξ + c : ‖ξ₁‖₂ ≤ 1, ‖ξ₂‖∞ ≤ 1}.  Without equality rows
    the depth is the gauge about c, so depth(c + s·d) = s·depth(c + d)."""
    rng = np.random.default_rng(11)
    ball = CCG.ball(1.5, 3, [0.2, -0.1, 0.3])
    box = CCG.box([0.8, 0.5, 1.2])
    return (ball + box).affine_map(np.eye(3) + 0.1 * rng.standard_normal((3, 3)))


def _cvxpy_depth(Z: CCG, x: np.ndarray) -> float:
    xi, t = cp.Variable(Z.n_generators), cp.Variable()
    cons = [Z.G @ xi + Z.c == x]
    if Z.n_constraints:
        cons.append(Z.A @ xi == Z.b)
    start = 0
    for kind, d in Z.cones:
        block = xi[start : start + d]
        cons.append(cp.norm(block, 2 if kind == "l2" else "inf") <= t)
        start += d
    cp.Problem(cp.Minimize(t), cons).solve(solver=cp.CLARABEL)
    return float(t.value)


def _almost_solved(monkeypatch: pytest.MonkeyPatch, perturb: float) -> None:
    """Every solve reports AlmostSolved with its minimiser moved by ``perturb`` per entry."""
    real = BlockNormProblem.solve

    def solve(self: BlockNormProblem, b: np.ndarray) -> Solve:
        status, t, xi = real(self, b)
        assert status == clarabel.SolverStatus.Solved
        return clarabel.SolverStatus.AlmostSolved, t, xi + perturb

    monkeypatch.setattr(BlockNormProblem, "solve", solve)


@pytest.mark.parametrize("depth", [0.9885, 0.999, 1.001, 1.05])
def test_a_reduced_accuracy_solve_is_decided_by_the_certified_bound(
    monkeypatch: pytest.MonkeyPatch, depth: float
) -> None:
    Z = _set()
    rng = np.random.default_rng(5)
    for _ in range(5):
        direction = rng.standard_normal(Z.dim)
        boundary = Z.c + direction / Z.membership_depth(Z.c + direction)
        x = Z.c + depth * (boundary - Z.c)
        reference = _cvxpy_depth(Z, x)
        assert reference == pytest.approx(depth, abs=1e-6)
        _almost_solved(monkeypatch, 1e-12)
        got = MembershipSolver(Z).depth(x)
        monkeypatch.undo()
        assert got >= reference - 1e-9
        assert (got <= 1.0) == (reference < 1.0)


def test_a_wrong_iterate_never_reads_as_inside(monkeypatch: pytest.MonkeyPatch) -> None:
    """An AlmostSolved ξ that does not represent x: the bound accounts for the residual."""
    Z = _set()
    x = Z.c + 0.3 * (Z.G @ np.ones(Z.n_generators)) / Z.n_generators
    assert _cvxpy_depth(Z, x) < 0.5
    _almost_solved(monkeypatch, 0.5)
    assert MembershipSolver(Z).depth(x) > 1.0


def test_a_failed_solve_reads_as_outside(monkeypatch: pytest.MonkeyPatch) -> None:
    Z = _set()

    def fail(self: BlockNormProblem, b: np.ndarray) -> Solve:
        return clarabel.SolverStatus.MaxIterations, 0.0, np.zeros(Z.n_generators)

    monkeypatch.setattr(BlockNormProblem, "solve", fail)
    assert MembershipSolver(Z).depth(Z.c) == np.inf
