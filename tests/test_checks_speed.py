"""The vectorised acceptance checks against independent computations.

* :class:`BlockGauge` against a block-by-block ``math.hypot`` / ``max |·|`` evaluation
  (``hypot`` scales internally, so it is exact-ish where squares overflow or underflow);
* :meth:`DepthCertificate.bound` against the depth of a separate cvxpy solve: never below
  it, whatever the candidate, and within 1e-7 of it for the representation cvxpy returns;
* :meth:`SuccessorCertificate.miss` with given candidates against dist∞(y, Z) from the
  separate cvxpy formulation of tests/test_boundary.py: never below it, whatever the
  candidate (good, poor, huge, NaN), and tight for a good one.

:class:`InputProjector` is checked in exact rational arithmetic in tests/test_checks_exact.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_boundary import distance
from test_configs import ccg_constraints

from ccgmpc.runtime.checks import (
    BlockGauge,
    DepthCertificate,
    SuccessorCertificate,
    _right_inverse_bound,
)
from ccgmpc.sets import CCG

EPS = float(np.finfo(float).eps)


def brute_gauge(xi: np.ndarray, blocks: list[tuple[str, slice]]) -> float:
    """max over blocks of ‖ξ_b‖, block by block; NaN anywhere in a block → ∞."""
    worst = 0.0
    for kind, sl in blocks:
        part = [float(v) for v in xi[sl]]
        if not part:
            continue
        if any(math.isnan(v) for v in part):
            return math.inf
        norm = max(abs(v) for v in part) if kind == "linf" else math.hypot(*part)
        worst = max(worst, norm)
    return worst


def random_blocks(rng: np.random.Generator) -> tuple[list[tuple[str, slice]], int]:
    """Contiguous blocks of random kinds and sizes 0…5, in order, as CCG.blocks() gives."""
    blocks, start = [], 0
    for _ in range(int(rng.integers(0, 7))):
        size = int(rng.integers(0, 6))
        blocks.append((str(rng.choice(["linf", "l2"])), slice(start, start + size)))
        start += size
    return blocks, start


SPECIAL = (np.nan, np.inf, -np.inf, 1e300, -1e307, 1e154, 3e-170, 0.0, 5e-324)


OVERFLOW = pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")


@OVERFLOW
def test_gauge_equals_block_by_block_norms() -> None:
    rng = np.random.default_rng(0)
    for trial in range(3000):
        blocks, n = random_blocks(rng)
        if trial % 7 == 0:  # the same blocks listed out of order: the gather path
            blocks = blocks[::-1]
        xi = rng.standard_normal(n) * 10.0 ** rng.integers(-200, 200)
        for i in range(n):
            if rng.random() < 0.15:
                xi[i] = SPECIAL[int(rng.integers(len(SPECIAL)))]
        got, want = BlockGauge(blocks)(xi), brute_gauge(xi, blocks)
        if math.isinf(want) or want == 0.0:
            assert got == want, (blocks, xi)
        else:
            assert got == pytest.approx(want, rel=16 * EPS, abs=0.0), (blocks, xi)


@OVERFLOW
def test_gauge_of_no_blocks_and_huge_blocks() -> None:
    assert BlockGauge([])(np.zeros(0)) == 0.0
    assert BlockGauge([("l2", slice(0, 0)), ("linf", slice(0, 0))])(np.zeros(0)) == 0.0
    l2 = BlockGauge([("l2", slice(0, 2))])
    assert l2(np.array([3e200, 4e200])) == pytest.approx(5e200, rel=4 * EPS)
    assert l2(np.array([3e-200, 4e-200])) == pytest.approx(5e-200, rel=4 * EPS)
    assert l2(np.array([1.5e308, 1.5e308])) == math.inf  # the norm itself is not a float
    assert l2(np.array([np.nan, 0.0])) == math.inf
    linf = BlockGauge([("linf", slice(0, 3))])
    assert linf(np.array([1.0, np.nan, -2.0])) == math.inf
    assert linf(np.array([1.0, -1e307, 2.0])) == 1e307


def test_right_inverse_bound_covers_the_pseudo_inverse() -> None:
    """β ≥ ‖A⁺‖₂ = 1/σ_min(A) (the smallest norm of any right inverse), from an independent
    SVD, for well and badly conditioned A; and not looser than √p·(1 + 1e-4) times it."""
    rng = np.random.default_rng(13)
    for cond in (1.0, 1e3, 1e8):
        for p, n in ((1, 4), (5, 12), (20, 30)):
            U, _ = np.linalg.qr(rng.standard_normal((p, p)))
            V, _ = np.linalg.qr(rng.standard_normal((n, p)))
            A = U @ np.diag(np.geomspace(1.0, 1.0 / cond, p)) @ V.T
            beta = _right_inverse_bound(A, np.linalg.pinv(A))
            smallest = np.linalg.svd(A, compute_uv=False)[-1]
            assert beta >= 1.0 / smallest
            assert beta <= math.sqrt(p) * (1 + 1e-4) / smallest


def small_sets() -> list[CCG]:
    """Sets with equality rows, mixed blocks, and no equality rows."""
    rng = np.random.default_rng(3)
    G = rng.standard_normal((3, 7))
    A = rng.standard_normal((2, 7))
    xi0 = np.r_[0.3 * rng.uniform(-1, 1, 3), 0.2 * rng.standard_normal(4)]
    mixed = CCG(G, rng.standard_normal(3), A, A @ xi0, [("linf", 3), ("l2", 2), ("l2", 2)])
    ball_box = CCG(rng.standard_normal((3, 5)), np.zeros(3), cones=[("l2", 3), ("linf", 2)])
    return [mixed, ball_box]


@OVERFLOW
def test_miss_is_never_below_the_true_distance() -> None:
    rng = np.random.default_rng(5)
    for Z in small_sets():
        cert = SuccessorCertificate(Z)
        inner = cert.central_point()
        for scale in (0.0, 0.5, 3.0):
            y = inner + scale * rng.standard_normal(Z.dim)
            truth = distance(Z, y)
            solved = cert.miss(y)
            assert truth - 1e-8 <= solved <= truth + 1e-6
            candidates = [
                rng.standard_normal(Z.n_generators),
                10.0 * rng.standard_normal(Z.n_generators),
                1e200 * rng.standard_normal(Z.n_generators),
                np.full(Z.n_generators, np.nan),
                np.zeros(Z.n_generators + 1),
            ]
            for xi in candidates:
                assert cert.miss(y, xi) >= truth - 1e-8
        assert cert.miss(np.full(Z.dim, np.nan), np.zeros(Z.n_generators)) == math.inf
        assert cert.miss(np.full(Z.dim, np.inf), np.zeros(Z.n_generators)) == math.inf


@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
def test_miss_of_a_representation_is_tight() -> None:
    """At a support point p(l), with the representation of p(l) from a separate solve (to
    its ~1e-9 accuracy), the bound is solver-error sized; pushed out by d along sign(l)
    (dist∞ = d by Hölder, up to the same error) it stays within 1e-7 of the cvxpy
    distance and never below it."""
    rng = np.random.default_rng(7)
    for Z in small_sets():
        cert = SuccessorCertificate(Z)
        for _ in range(3):
            direction = rng.standard_normal(Z.dim)
            p = Z.support_point(direction)
            xi_p = _depth(Z, p)[1]
            assert 0.0 <= cert.miss(p, xi_p) <= 1e-7
            for d in (1e-6, 1e-3):
                y = p + d * np.sign(direction)
                truth = distance(Z, y)
                assert truth == pytest.approx(d, abs=1e-8)
                assert truth - 1e-8 <= cert.miss(y, xi_p) <= truth + 1e-7


def _depth(Z: CCG, x: np.ndarray) -> tuple[float, np.ndarray]:
    """(depth, ξ) of x in Z, ξ a representation G ξ + c = x, A ξ = b with block norms ≤ the
    depth, from a separate cvxpy solve (Clarabel, ~1e-9 accurate)."""
    import cvxpy as cp

    xi, t = cp.Variable(Z.n_generators), cp.Variable()
    cons = [Z.G @ xi + Z.c == x, *ccg_constraints(Z, xi, t)]
    cp.Problem(cp.Minimize(t), cons).solve(solver=cp.CLARABEL)
    return float(t.value), np.asarray(xi.value, dtype=float)


@OVERFLOW
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_depth_bound_is_never_below_the_depth() -> None:
    rng = np.random.default_rng(9)
    for Z in small_sets():
        cert = DepthCertificate(Z)
        assert cert.available
        for scale in (0.1, 1.0, 4.0):
            x = Z.c + scale * rng.standard_normal(Z.dim)
            depth, xi = _depth(Z, x)
            assert depth - 1e-8 <= cert.bound(x, xi) <= depth + 1e-7
            for candidate in (
                rng.standard_normal(Z.n_generators),
                1e200 * rng.standard_normal(Z.n_generators),
                xi + 1e-3 * rng.standard_normal(Z.n_generators),
            ):
                assert cert.bound(x, candidate) >= depth - 1e-8
        assert cert.bound(np.full(Z.dim, np.nan), xi) == math.inf
        assert cert.bound(x, np.full(Z.n_generators, np.nan)) == math.inf
        assert cert.bound(x, np.zeros(Z.n_generators + 1)) == math.inf
    flat = CCG(np.ones((2, 1)), np.zeros(2), cones=[("linf", 1)])  # [G; A] not of full row rank
    assert not DepthCertificate(flat).available
    assert DepthCertificate(flat).bound(np.zeros(2), np.zeros(1)) == math.inf
