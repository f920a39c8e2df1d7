"""The zonotope-plus-ellipsoid inner test against the exact membership depth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ccgmpc.runtime.handover import BoxEllipsoidTest
from ccgmpc.sets import CCG


def _set(rng: np.random.Generator) -> CCG:
    """c + G_l ξ_l (4 segments) ⊕ G_e B₂ in ℝ³."""
    G_l = rng.normal(size=(3, 4))
    G_e = np.diag([0.5, 0.8, 0.3]) @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
    return CCG(np.hstack([G_l, G_e]), rng.normal(size=3), cones=[("linf", 4), ("l2", 3)])


def test_inner_test_never_accepts_a_point_outside_and_accepts_most_inside() -> None:
    rng = np.random.default_rng(0)
    F = _set(rng)
    test = BoxEllipsoidTest(F)
    lo, hi = F.interval_hull()
    points = rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), size=(300, 3))
    depths = np.array([F.membership_depth(x) for x in points])
    accepted = np.array([test(x) for x in points])
    assert not (accepted & (depths > 1.0 + 1e-7)).any()
    inside = depths <= 0.98
    assert inside.sum() >= 20
    assert accepted[inside].mean() >= 0.8


def test_applies_only_to_a_zonotope_plus_one_ellipsoid() -> None:
    rng = np.random.default_rng(1)
    assert BoxEllipsoidTest.applies(_set(rng))
    assert not BoxEllipsoidTest.applies(CCG.box([1.0, 2.0, 3.0]))
    assert not BoxEllipsoidTest.applies(CCG.ball(1.0, 3).minkowski_sum(CCG.ball(2.0, 3)))


def test_exclusion_never_refuses_a_point_within_the_scale_and_refuses_most_outside() -> None:
    """``decide(x, ρ) is False`` is a proof (weak duality) that the membership depth exceeds
    ρ: checked against the exact depth, an independent conic solve, on both sides of ρ."""
    rng = np.random.default_rng(2)
    F = _set(rng)
    test = BoxEllipsoidTest(F)
    lo, hi = F.interval_hull()
    points = rng.uniform(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo), size=(400, 3))
    depths = np.array([F.membership_depth(x) for x in points])
    for scale in (1.0 + 1e-9, 1.2):
        verdicts = [test.decide(x, scale) for x in points]
        refused = np.array([v is False for v in verdicts])
        accepted = np.array([v is True for v in verdicts])
        assert not (refused & (depths <= scale)).any()
        assert not (accepted & (depths > 1.0 + 1e-7)).any()
        clearly_out = depths >= 1.02 * scale
        assert clearly_out.sum() >= 50
        assert refused[clearly_out].mean() >= 0.9


def test_exclusion_decides_the_states_next_to_the_terminal_set(cache_file: Path) -> None:
    """Regression: near the terminal set (problem 1's region, where every tick first asks
    whether x ∈ X_0) about a third of the states went to the exact conic test, ~0.15 ms each.
    The exclusion now decides them; every verdict agrees with the exact test."""
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import start_state

    c = Controller.load(cache_file)
    test = BoxEllipsoidTest(c.terminal)
    rng = np.random.default_rng(0)
    scale = 1.0 + c.handover.tol
    states = [start_state(c, kind, rng, index=1) for kind in ("boundary", "interior") * 20]
    verdicts = [test.decide(x, scale) for x in states]
    exact = [c.terminal.membership_depth(x) <= scale for x in states]
    assert all(v is None or v == e for v, e in zip(verdicts, exact, strict=True))
    undecided = sum(v is None for v in verdicts)
    assert undecided <= len(states) // 10, undecided
