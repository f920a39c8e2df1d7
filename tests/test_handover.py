"""The certified LQR handover against an independent reference depth.

The reference for a zonotope plus an ellipsoid, c + G_l ξ_l + G_e ξ_e (‖ξ_l‖∞ ≤ 1,
‖ξ_e‖₂ ≤ 1), is scipy's bounded-variable least squares (``lsq_linear(method="bvls")``, an
exact active-set method, not the runtime's projected Newton): with y = G_e⁻¹(x − c) and
H = G_e⁻¹ G_l (both from ``np.linalg.solve``), φ(ρ) = min_{‖ξ‖∞ ≤ ρ} ‖y − H ξ‖₂ is
bracketed by the primal value of the BVLS minimiser and the weak-duality bound
λᵀy − ρ‖Hᵀλ‖₁ (λ the unit residual), and depth(x) ≤ ρ ⇔ φ(ρ) ≤ ρ.  The brackets are
exact up to float rounding (~1e-14), far below the 1e-9 the tests resolve.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from ccgmpc.runtime import Controller
from ccgmpc.runtime.checks import MembershipSolver
from ccgmpc.runtime.handover import BoxEllipsoidTest, HandoverCertificate, lqr_tolerance
from ccgmpc.sets import CCG


class Reference:
    """φ(ρ) brackets and the depth of a zonotope plus an ellipsoid (module docstring)."""

    def __init__(self, F: CCG) -> None:
        lin = [i for k, sl in F.blocks() if k == "linf" for i in range(sl.start, sl.stop)]
        ((_, e),) = [(k, sl) for k, sl in F.blocks() if k == "l2"]
        self.c, self.Ge = F.c, F.G[:, e]
        self.H = np.linalg.solve(self.Ge, F.G[:, lin])

    def phi(self, x: np.ndarray, rho: float) -> tuple[float, float]:
        """(lower, upper) bounds on φ(ρ) at x."""
        y = np.linalg.solve(self.Ge, x - self.c)
        xi = lsq_linear(self.H, y, bounds=(-rho, rho), method="bvls", tol=1e-15).x
        xi = np.clip(xi, -rho, rho)
        r = y - self.H @ xi
        upper = float(np.linalg.norm(r))
        if upper == 0.0:
            return 0.0, 0.0
        lam = r / upper
        return float(lam @ y - rho * np.abs(self.H.T @ lam).sum()), upper

    def inside(self, x: np.ndarray, rho: float) -> bool:
        """depth(x) ≤ ρ, proven by the primal bound (with 1e-12 to spare)."""
        return self.phi(x, rho)[1] <= rho * (1 - 1e-12)

    def outside(self, x: np.ndarray, rho: float) -> bool:
        """depth(x) > ρ, proven by the dual bound (with 1e-12 to spare)."""
        return self.phi(x, rho)[0] > rho * (1 + 1e-12)

    def depth(self, x: np.ndarray, guess: float) -> float:
        """depth(x) by bisection on φ(ρ) ≤ ρ, to a relative 1e-13, from a bracket of
        ``guess``·(1 ± 1e-6) (widened until φ proves it)."""
        lo, hi = guess * (1 - 1e-6), guess * (1 + 1e-6)
        while self.phi(x, hi)[1] > hi:
            hi *= 2
        while lo > 0 and self.phi(x, lo)[1] <= lo:
            lo /= 2
        while hi - lo > 1e-13 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if self.phi(x, mid)[1] <= mid else (mid, hi)
        return hi


def _set(rng: np.random.Generator) -> CCG:
    """c + G_l ξ_l (4 segments) ⊕ G_e B₂ in ℝ³."""
    G_l = rng.normal(size=(3, 4))
    G_e = np.diag([0.5, 0.8, 0.3]) @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
    return CCG(np.hstack([G_l, G_e]), rng.normal(size=3), cones=[("linf", 4), ("l2", 3)])


def _directions(F: CCG, rng: np.random.Generator, n_random: int) -> list[np.ndarray]:
    """Random directions, the axes, and adversarial ones: the zonotope's vertex directions
    (every ξ_l at a bound, where the box constraint is active) and the ellipsoid's axes."""
    n = F.dim
    dirs = [rng.standard_normal(n) for _ in range(n_random)]
    dirs += [s * np.eye(n)[i] for i in range(n) for s in (1.0, -1.0)][: 2 * min(n, 4)]
    lin = [i for k, sl in F.blocks() if k == "linf" for i in range(sl.start, sl.stop)]
    for _ in range(3):
        dirs.append(F.G[:, lin] @ rng.choice([-1.0, 1.0], size=len(lin)))
    ((_, e),) = [(k, sl) for k, sl in F.blocks() if k == "l2"]
    dirs.append(np.linalg.svd(F.G[:, e])[0][:, 0])
    return dirs


def test_inner_test_never_accepts_a_point_outside_and_accepts_most_inside() -> None:
    rng = np.random.default_rng(0)
    F = _set(rng)
    test, ref = BoxEllipsoidTest(F), Reference(F)
    lo, hi = F.interval_hull()
    points = rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), size=(300, 3))
    accepted = np.array([test(x) for x in points])
    assert not any(ref.outside(x, 1.0) for x in points[accepted])
    inside = np.array([ref.inside(x, 0.98) for x in points])
    assert inside.sum() >= 20
    assert accepted[inside].all()


def test_applies_only_to_a_zonotope_plus_one_ellipsoid() -> None:
    rng = np.random.default_rng(1)
    assert BoxEllipsoidTest.applies(_set(rng))
    assert not BoxEllipsoidTest.applies(CCG.box([1.0, 2.0, 3.0]))
    assert not BoxEllipsoidTest.applies(CCG.ball(1.0, 3).minkowski_sum(CCG.ball(2.0, 3)))


def _wide_set(rng: np.random.Generator) -> CCG:
    """c + G_l ξ_l (40 segments, shrinking as A_cl^i D does) ⊕ G_e B₂ in ℝ⁵: more box
    generators than rows, as the terminal set of a full box D (171 in ℝ⁹), where the
    active-set step's normal equations are singular."""
    G_l = rng.normal(size=(5, 40)) * 0.8 ** np.arange(40)
    G_e = np.diag([0.5, 0.8, 0.3, 0.6, 0.4]) @ np.linalg.qr(rng.normal(size=(5, 5)))[0]
    return CCG(np.hstack([G_l, G_e]), rng.normal(size=5), cones=[("linf", 40), ("l2", 5)])


@pytest.mark.parametrize("make", [_set, _wide_set])
def test_exclusion_never_refuses_a_point_within_the_scale_and_refuses_most_outside(make) -> None:
    """``decide(x, ρ) is False`` is a proof (weak duality) that the membership depth exceeds
    ρ, and True a certified depth ≤ ρ: both checked against the reference on both sides."""
    rng = np.random.default_rng(2)
    F = make(rng)
    test, ref = BoxEllipsoidTest(F), Reference(F)
    lo, hi = F.interval_hull()
    points = rng.uniform(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo), size=(400, F.dim))
    for scale in (1.0 + 1e-9, 1.2):
        for x in points:
            verdict = test.decide(x, scale)
            assert verdict is not False or not ref.inside(x, scale)
            assert verdict is not True or not ref.outside(x, scale)
            if ref.inside(x, 0.999 * scale):
                assert verdict is True
        clearly_out = [x for x in points if ref.outside(x, 1.02 * scale)]
        assert len(clearly_out) >= 50
        assert np.mean([test.decide(x, scale) is False for x in clearly_out]) >= 0.9


@pytest.fixture(scope="module")
def ctrl(cache_file: Path) -> Controller:
    return Controller.load(cache_file)


@pytest.fixture(scope="module")
def margin_states(ctrl: Controller) -> list[tuple[np.ndarray, np.ndarray]]:
    """(x₋, x₊) at reference depth (1 + τ_c)(1 ∓ 1e-9) along each of 30 directions (random,
    axes, zonotope vertices, the ellipsoid's major axis), c the centre of X_0."""
    F, ref = ctrl.terminal, Reference(ctrl.terminal)
    limit = 1.0 + ctrl._handover_decision.tol
    pairs = []
    for v in _directions(F, np.random.default_rng(3), 22):
        unit = ref.depth(F.c + v, F.membership_depth(F.c + v))
        pairs.append(tuple(F.c + (limit * (1 + s * 1e-9) / unit) * v for s in (-1.0, 1.0)))
    return pairs


def test_handover_decides_both_sides_of_the_certified_margin(
    ctrl: Controller, margin_states: list[tuple[np.ndarray, np.ndarray]]
) -> None:
    """On the default build and backend: every state 1e-9 inside the certified margin
    1 + τ_c is handed over (``step`` says "lqr"), every state 1e-9 beyond it is not; the
    reference proves which side each state is on."""
    ref = Reference(ctrl.terminal)
    limit = 1.0 + ctrl._handover_decision.tol
    for inner, outer in margin_states:
        assert ref.inside(inner, limit) and ref.outside(outer, limit)
        assert ctrl.in_handover_set(inner)
        assert not ctrl.in_handover_set(outer)
        assert ctrl.step(inner, 0).mode == "lqr"
        assert ctrl.step(outer, 0).mode != "lqr"


def test_each_certified_stage_is_sound_on_both_sides(
    ctrl: Controller, margin_states: list[tuple[np.ndarray, np.ndarray]]
) -> None:
    """Stage by stage: the box least-squares stage and the exact solver's minimiser never say
    yes beyond the margin, the first says yes to every inner state and the second (a ~1e-8
    accurate minimiser) to every state at 0.99 of the margin.  The inner map's candidate
    ξ = G⁺(x − c), which is not the gauge-optimal representation, is tested on both sides of
    its own margin: x = c + G ξ scaled so that max block norm of ξ is (1 + τ_c)(1 ∓ 1e-9);
    its yes is checked against the reference."""
    F = ctrl.terminal
    ref = Reference(F)
    cert = HandoverCertificate(F, ctrl.handover.tol, ctrl.A, ctrl.B, ctrl.K)
    limit = cert.limit
    box = BoxEllipsoidTest(F)
    solver = MembershipSolver(F)
    for inner, outer in margin_states:
        assert box.decide(inner, limit) is True and box.decide(outer, limit) is not True
        assert not cert.accepts(outer, solver.solve(outer)[1])
        deep = F.c + 0.99 * (inner - F.c)
        assert cert.accepts(deep, solver.solve(deep)[1])
    inner_map = np.linalg.pinv(F.G)
    blocks = list(F.blocks())
    for inner, _ in margin_states:
        xi = inner_map @ (inner - F.c)
        g = max(np.abs(xi[sl]).max() if k == "linf" else np.linalg.norm(xi[sl]) for k, sl in blocks)
        below, above = (F.c + (limit * (1 + s * 1e-9) / g) * (inner - F.c) for s in (-1.0, 1.0))
        assert cert.accepts(below, inner_map @ (below - F.c)) and ref.inside(below, limit)
        assert not cert.accepts(above, inner_map @ (above - F.c))


def test_certified_states_stay_in_the_terminal_set_under_every_vertex_of_D(
    ctrl: Controller, margin_states: list[tuple[np.ndarray, np.ndarray]]
) -> None:
    """One-step invariance at the certified margin: for each state handed over, with the
    input the step returns (−K x unchanged by Π_U), A x + B u + d ∈ X_0 for every vertex d of
    D, and A_cl x + d too, by the reference's primal bound at ρ = 1."""
    ref = Reference(ctrl.terminal)
    D = ctrl.D
    assert D.is_unconstrained and all(kind == "linf" for kind, _ in D.blocks())
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * D.n_generators)).reshape(D.n_generators, -1)
    vertices = (D.G @ signs).T + D.c
    A_cl = ctrl.A - ctrl.B @ ctrl.K
    for inner, _ in margin_states[::3]:
        res = ctrl.step(inner, 0)
        assert res.mode == "lqr"
        assert np.array_equal(res.u, -(ctrl.K @ inner))
        for d in vertices:
            assert ref.inside(ctrl.A @ inner + ctrl.B @ res.u + d, 1.0)
            assert ref.inside(A_cl @ inner + d, 1.0)


def _exact_row_norm(M: np.ndarray) -> Fraction:
    return max(sum((abs(Fraction(float(v))) for v in row), Fraction(0)) for row in M)


def test_lqr_tolerance_is_below_the_exact_quotient(ctrl: Controller) -> None:
    """τ_c·‖A − B K‖∞·‖G‖∞ in exact rational arithmetic (A − B K formed exactly) stays below
    the build's δ = τ·N̂_A·N̂_G (its float norms) minus the input rounding, and τ_c is not
    looser than a relative 1e-6 of τ on the default build."""
    F, tol = ctrl.terminal, ctrl.handover.tol
    tau_c = lqr_tolerance(F, tol, ctrl.A, ctrl.B, ctrl.K)
    A = [[Fraction(float(v)) for v in row] for row in ctrl.A]
    B = [[Fraction(float(v)) for v in row] for row in ctrl.B]
    K = [[Fraction(float(v)) for v in row] for row in ctrl.K]
    n, m = ctrl.B.shape
    a_exact = max(
        sum(abs(A[i][j] - sum(B[i][k] * K[k][j] for k in range(m))) for j in range(n))
        for i in range(n)
    )
    g_exact = _exact_row_norm(F.G)
    A_cl_float = ctrl.A - ctrl.B @ ctrl.K
    delta = Fraction(tol) * Fraction(float(np.abs(F.G).sum(axis=1).max()))
    delta *= Fraction(float(np.abs(A_cl_float).sum(axis=1).max()))
    assert Fraction(tau_c) * a_exact * g_exact < delta * (1 - Fraction(1, 10**15))
    assert tol * (1 - 1e-6) <= tau_c <= tol


def test_no_certified_tolerance_means_no_handover() -> None:
    """A tolerance too small for the input's rounding gives no handover at all (limit −∞)."""
    F = CCG.box([1.0, 1.0])
    A, B, K = np.eye(2), np.eye(2), 0.5 * np.eye(2)
    assert lqr_tolerance(F, 1e-20, A, B, K) != lqr_tolerance(F, 1e-20, A, B, K)  # NaN
    cert = HandoverCertificate(F, 1e-20, A, B, K)
    assert not cert.accepts(np.zeros(2), np.zeros(2))
    assert HandoverCertificate(F, 1e-6, A, B, K).accepts(np.zeros(2), np.zeros(2))


def test_without_a_certified_tolerance_no_stage_runs() -> None:
    """No τ_c (its limit −∞): the decision is "no" at once, for a state at the centre of X_0,
    without the exact stage (a solver that fails if called), which could not be accepted
    anyway; with a τ_c the same state is accepted."""
    from ccgmpc.data.design import Handover
    from ccgmpc.runtime.handover_decision import HandoverDecision

    class Refuses:
        def solve(self, x: np.ndarray) -> tuple[float, np.ndarray]:
            raise AssertionError("the exact stage ran")

    F = CCG.box([1.0, 1.0])
    A, B, K = np.eye(2), np.eye(2), 0.5 * np.eye(2)
    hull = dict(box_lo=-np.ones(2), box_hi=np.ones(2), inner_map=None)
    none = HandoverDecision(F, Handover(True, "", tol=1e-20, **hull), (A, B, K))
    assert not none.contains(np.zeros(2), Refuses())  # type: ignore[arg-type]
    some = HandoverDecision(F, Handover(True, "", tol=1e-6, **hull), (A, B, K))
    assert some.contains(np.zeros(2), MembershipSolver(F))


def test_the_box_stage_decides_the_states_next_to_the_terminal_set(ctrl: Controller) -> None:
    """Regression: near the terminal set (problem 1's region, where every tick first asks
    whether x ∈ X_0) about a third of the states once went to the exact conic test, ~0.15 ms
    each.  The box stage decides at least 90 % of them, and every verdict agrees with the
    reference (a yes is inside the certified margin, a no beyond it)."""
    from ccgmpc.sim.linear import start_state

    F, ref = ctrl.terminal, Reference(ctrl.terminal)
    limit = 1.0 + ctrl._handover_decision.tol
    box = BoxEllipsoidTest(F)
    rng = np.random.default_rng(0)
    states = [start_state(ctrl, kind, rng, index=1) for kind in ("boundary", "interior") * 20]
    states += [F.c + 0.999 * (x - F.c) for x in F.sample(20, rng=1)]
    verdicts = [box.decide(x, limit) for x in states]
    for x, verdict in zip(states, verdicts, strict=True):
        assert verdict is not True or not ref.outside(x, limit)
        assert verdict is not False or not ref.inside(x, limit)
    assert sum(v is None for v in verdicts) <= len(states) // 10
    assert sum(v is True for v in verdicts) >= 20
