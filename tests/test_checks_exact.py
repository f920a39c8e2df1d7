"""The runtime's admissibility claims in exact rational arithmetic.

* :class:`InputProjector`: every returned input lies in U exactly.  The reference solves
  G ξ = u − c with ``fractions.Fraction`` on the float values of u, c and G (so U is the set
  the floats define) and checks every block norm of ξ ≤ 1 exactly (ℓ2 blocks by their
  squares): over 20,000+ random and adversarial inputs (on the boundary and an ulp either
  side, huge, tiny, subnormal, infinite, NaN) on a ball, a translated ball, a box, a rotated
  ellipsoid, a ball × box product and the default config's jerk ball.
* :meth:`SuccessorCertificate.successor_miss`: the certified miss covers the rounding of
  y = A x + B u.  For a box Z, dist∞(y, Z) = max_i max(0, |y_i − c_i| − r_i) is evaluated
  exactly on the exact successor; states whose computed y is inside the tolerance but whose
  exact y is not are refused, and a y inside by more than the rounding bound is accepted.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from ccgmpc.runtime.checks import InputProjector, SuccessorCertificate
from ccgmpc.sets import CCG

Q = Fraction


def _solve(G: list[list[Fraction]], v: list[Fraction]) -> list[Fraction]:
    """G ξ = v by exact Gauss–Jordan elimination."""
    n = len(v)
    M = [[*row, v[i]] for i, row in enumerate(G)]
    for col in range(n):
        pivot = next(r for r in range(col, n) if M[r][col] != 0)
        M[col], M[pivot] = M[pivot], M[col]
        for r in range(n):
            if r != col and M[r][col] != 0:
                f = M[r][col] / M[col][col]
                M[r] = [a - f * b for a, b in zip(M[r], M[col], strict=True)]
    return [M[i][n] / M[i][i] for i in range(n)]


class ExactU:
    """Exact membership in U = {c + G ξ : block norms of ξ ≤ 1} for the float G and c."""

    def __init__(self, U: CCG) -> None:
        G = [[Q(float(v)) for v in row] for row in U.G]
        n = len(G)
        columns = [_solve(G, [Q(int(i == j)) for i in range(n)]) for j in range(n)]
        self.inverse = [[columns[j][i] for j in range(n)] for i in range(n)]
        self.c = [Q(float(v)) for v in U.c]
        self.blocks = list(U.blocks())

    def squares(self, u: np.ndarray) -> list[Fraction]:
        """The squared block norms of ξ = G⁻¹(u − c) (G⁻¹ inverted exactly), exactly."""
        w = [Q(float(a)) - b for a, b in zip(u, self.c, strict=True)]
        xi = [sum((g * v for g, v in zip(row, w, strict=True)), Q(0)) for row in self.inverse]
        out = []
        for kind, sl in self.blocks:
            part = xi[sl]
            out.append(max(p * p for p in part) if kind == "linf" else sum(p * p for p in part))
        return out

    def contains(self, u: np.ndarray) -> bool:
        return bool(np.isfinite(u).all()) and max(self.squares(u)) <= 1


def _sets() -> list[CCG]:
    rng = np.random.default_rng(0)
    rot = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    return [
        CCG.ball(13.708767943, 3),  # the jerk ball of configs/phantom4pro.yaml
        CCG.ball(2.0, 3).translate([1.0, -2.0, 0.5]),
        CCG.box([1.0, 3.0]),
        CCG(rot @ np.diag([0.5, 2.0, 0.1]), np.array([0.3, 0.0, -0.1]), cones=[("l2", 3)]),
        CCG(np.diag([0.7, 1.3, 0.9]), np.zeros(3), cones=[("l2", 2), ("linf", 1)]),
    ]


def _inputs(U: CCG, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """Random inputs at scales 1e-300 … 1e300, boundary points (in float, so an ulp in or out)
    and their neighbours one ulp towards and away from the centre, and special values."""
    n, c = U.dim, U.c
    out: list[np.ndarray] = []
    special = (np.inf, -np.inf, np.nan, 1e308, -1e300, 1e154, 5e-324, 1e-310, 0.0)
    for s in special:
        out.append(np.full(n, s))
        out.append(np.r_[s, np.zeros(n - 1)])
    while len(out) < count:
        kind = len(out) % 4
        if kind == 0:
            out.append(c + rng.standard_normal(n) * 10.0 ** rng.uniform(-300, 300))
        elif kind == 1:
            out.append(c + rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3))
        else:
            p = U.support_point(rng.standard_normal(n))
            out.append(p if kind == 2 else np.nextafter(p, c + 2 * (p - c)))
    return out


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.parametrize("index", range(5))
def test_every_projected_input_lies_in_U_exactly(index: int) -> None:
    """4,000 inputs per set, 20,000 in all: Π_U(u) ∈ U exactly (and finite); u itself is
    returned when it is inside by a relative 1e-12, the centre for NaN; a pulled-back input
    lies on the ray from c and within a relative 1e-12 of the boundary (not pulled deep)."""
    U = _sets()[index]
    project, exact = InputProjector(U), ExactU(U)
    rng = np.random.default_rng(100 + index)
    for u in _inputs(U, rng, 4000):
        v = project(u)
        assert np.isfinite(v).all() and exact.contains(v), (u, v)
        if np.isnan(u).any():
            assert np.array_equal(v, U.c)
            continue
        if np.isfinite(u).all() and max(exact.squares(u)) <= Q(1 - 1e-12) ** 2:
            assert np.array_equal(v, u)
        elif np.isfinite(u).all() and max(exact.squares(u)) > 1:
            assert max(exact.squares(v)) >= Q(1 - 1e-12) ** 2
            w, d = v - U.c, (u - U.c) / np.abs(u - U.c).max()
            cos = float(w @ d) / (np.linalg.norm(w) * np.linalg.norm(d))
            assert cos == pytest.approx(1.0, abs=1e-12)
        assert project.contains(v)
    assert not project.contains(np.r_[np.inf, np.zeros(U.dim - 1)])
    assert not project.contains(np.full(U.dim, np.nan))


def test_contains_is_sound_at_the_boundary() -> None:
    """``contains`` says yes only for inputs exactly in U, on 2,000 boundary points of the
    jerk ball and their ulp neighbours, and yes to every input a relative 1e-12 inside."""
    U = _sets()[0]
    project, exact = InputProjector(U), ExactU(U)
    rng = np.random.default_rng(7)
    for _ in range(2000):
        p = U.support_point(rng.standard_normal(3))
        for u in (p, np.nextafter(p, 2 * p), np.nextafter(p, 0 * p), (1 - 1e-12) * p):
            if project.contains(u):
                assert exact.contains(u)
        assert project.contains((1 - 1e-12) * p)


def _exact_successor(A: np.ndarray, B: np.ndarray, x: np.ndarray, u: np.ndarray) -> list[Q]:
    n, m = B.shape
    return [
        sum((Q(float(A[i, j])) * Q(float(x[j])) for j in range(n)), Q(0))
        + sum((Q(float(B[i, k])) * Q(float(u[k])) for k in range(m)), Q(0))
        for i in range(n)
    ]


def _box_distance(y: list[Q], c: np.ndarray, r: np.ndarray) -> Q:
    """dist∞(y, c + diag(r)·B∞), exactly."""
    gaps = (abs(yi - Q(float(ci))) - Q(float(ri)) for yi, ci, ri in zip(y, c, r, strict=True))
    return max(Q(0), *gaps)


def test_successor_miss_covers_the_rounding_of_the_successor() -> None:
    """Cancelling products (A x and B u of size 1e8, y of size 1) make fl(A x + B u) miss the
    exact successor by up to ~1e-8.  For each case the box Z is placed so that the computed
    ỹ is at distance tol − s: with s = 1.5 β (β = (n + m)·eps·(‖A‖∞‖x‖∞ + ‖B‖∞‖u‖∞), the
    certificate's bound on that rounding, ≥ γ_{n+m}(|A||x| + |B||u|)) it accepts, and with
    s = β/2 it refuses.
    The exact successor's exact distance is always ≤ the returned miss.  A third case puts
    the boundary half-way between ỹ and the exact y (s = |y − ỹ|/2, exact): the exact
    successor is then outside tol while the miss of ỹ alone is inside, which happens in at
    least 10 of the 300 cases and is refused every time."""
    rng = np.random.default_rng(3)
    n, m = 2, 1
    tol = 1e-6
    r = np.array([0.5, 0.5])
    fooled = 0
    for _ in range(300):
        A = np.array([[1e8 * (1 + rng.random()), rng.random()], [rng.random(), 1.0]])
        B = np.array([[-A[0, 0] * (1 + 1e-9 * rng.standard_normal())], [rng.random()]])
        x = np.array([1.0 + rng.random(), rng.standard_normal()])
        u = np.array([x[0] * (1 + 1e-9 * rng.standard_normal())])
        y_float = A @ x + B @ u
        y_exact = _exact_successor(A, B, x, u)
        norms = np.abs(A).sum(axis=1).max() * np.abs(x).max() + np.abs(B).max() * np.abs(u).max()
        bound = (n + m) * 2.0**-52 * float(norms)
        error = float(y_exact[0] - Q(float(y_float[0])))
        side = 1.0 if error >= 0 else -1.0
        cases = [(1.5 * bound, True), (0.5 * bound, False), (abs(error) / 2, False)]
        for s, accept in cases:
            c = y_float - side * np.array([r[0] + tol - s, 0.0])
            cert = SuccessorCertificate(CCG.box(r).translate(c), (A, B))
            miss = cert.successor_miss(x, u)
            truth = _box_distance(y_exact, c, r)
            assert truth <= Q(miss)
            assert (miss <= tol) is accept, (s, miss, tol)
            if truth > Q(tol) and cert.miss(y_float) <= tol:
                fooled += 1
    assert fooled >= 10


def test_successor_miss_needs_the_dynamics() -> None:
    cert = SuccessorCertificate(CCG.box([1.0, 1.0]))
    with pytest.raises(ValueError, match="dynamics"):
        cert.successor_miss(np.zeros(2), np.zeros(1))
    with pytest.raises(ValueError, match="rows"):
        SuccessorCertificate(CCG.box([1.0, 1.0]), (np.eye(3), np.ones((3, 1))))
    assert math.isinf(
        SuccessorCertificate(CCG.box([1.0, 1.0]), (np.eye(2), np.ones((2, 1)))).successor_miss(
            np.array([np.nan, 0.0]), np.zeros(1)
        )
    )


def test_successor_miss_is_infinite_for_a_non_finite_entry_anywhere() -> None:
    """‖x‖∞ and ‖u‖∞ of the rounding allowance are taken over Python floats, where a NaN
    makes max() depend on its position; whatever they come out as, a NaN or ±∞ in any entry
    of x or u must give an infinite bound (it reaches y = A x + B u through every column of
    a full-rank A and a B without zero columns)."""
    rng = np.random.default_rng(5)
    A = rng.standard_normal((3, 3)) + 3 * np.eye(3)
    B = rng.standard_normal((3, 2))
    cert = SuccessorCertificate(CCG.box([1.0, 1.0, 1.0]), (A, B))
    x, u = np.array([0.1, -0.2, 0.05]), np.array([0.01, -0.02])
    assert cert.successor_miss(x, u) < math.inf
    for bad in (np.nan, np.inf, -np.inf):
        for i in range(3):
            xb = x.copy()
            xb[i] = bad
            assert math.isinf(cert.successor_miss(xb, u)), (bad, "x", i)
        for i in range(2):
            ub = u.copy()
            ub[i] = bad
            assert math.isinf(cert.successor_miss(x, ub)), (bad, "u", i)
