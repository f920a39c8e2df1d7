"""The runtime's membership test, ``MembershipSolver``: a stalled solve is retried with a fresh
solver, and one that still does not end ``Solved`` is decided by the certified depth bound,
checked against an independent depth (cvxpy) on both sides.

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

    def solve(self: BlockNormProblem, b: np.ndarray, fresh: bool = False) -> Solve:
        status, t, xi = real(self, b, fresh)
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


def test_a_failed_solve_is_only_as_good_as_its_certified_iterate(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """MaxIterations twice with the iterate ξ̃ = 0: the value is the certified bound of the
    repaired ξ̃ — never below the true depth; c itself certifies (depth 0), a point of true
    depth 0.95 does not (a safe "no"); a solver exception is "no"."""
    Z = _set()
    boundary = Z.c + Z.G[:, 0] / Z.membership_depth(Z.c + Z.G[:, 0])
    near = Z.c + 0.95 * (boundary - Z.c)
    reference = _cvxpy_depth(Z, near)
    assert reference == pytest.approx(0.95, abs=1e-6)

    def fail(self: BlockNormProblem, b: np.ndarray, fresh: bool = False) -> Solve:
        return clarabel.SolverStatus.MaxIterations, 0.0, np.zeros(Z.n_generators)

    monkeypatch.setattr(BlockNormProblem, "solve", fail)
    assert MembershipSolver(Z).depth(Z.c) == pytest.approx(0.0, abs=1e-12)
    got = MembershipSolver(Z).depth(near)
    assert got >= reference and got > 1.0

    def boom(self: BlockNormProblem, b: np.ndarray, fresh: bool = False) -> Solve:
        raise RuntimeError("solver error")

    monkeypatch.setattr(BlockNormProblem, "solve", boom)
    assert MembershipSolver(Z).depth(Z.c) == np.inf


def test_a_stalled_reused_solver_is_retried_fresh(monkeypatch: pytest.MonkeyPatch) -> None:
    """InsufficientProgress on the re-used solver, Solved on a fresh one: the fresh answer."""
    Z = _set()
    x = Z.c + 0.5 * (Z.G @ np.ones(Z.n_generators)) / Z.n_generators
    real = BlockNormProblem.solve
    calls: list[bool] = []

    def stall_once(self: BlockNormProblem, b: np.ndarray, fresh: bool = False) -> Solve:
        calls.append(fresh)
        status, t, xi = real(self, b, fresh)
        if not fresh:
            return clarabel.SolverStatus.InsufficientProgress, 0.0, np.zeros_like(xi)
        return status, t, xi

    monkeypatch.setattr(BlockNormProblem, "solve", stall_once)
    got = MembershipSolver(Z).depth(x)
    assert calls == [False, True]
    assert got == pytest.approx(_cvxpy_depth(Z, x), abs=1e-7)
