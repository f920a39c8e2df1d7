"""The zonotope-plus-ellipsoid inner test against the exact membership depth."""

from __future__ import annotations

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
