"""Backward sequences checked by solving for the inputs they promise (independent cvxpy solves)."""

from __future__ import annotations

from collections.abc import Callable
from itertools import product

import cvxpy as cp
import numpy as np
import pytest

from ccgmpc.data.design import Design
from ccgmpc.design.designer import make_design
from ccgmpc.design.model import Model
from ccgmpc.design.reachability import (
    nominal_sequence,
    pontryagin_inner,
    shrink_thesis,
    with_obstacle,
)
from ccgmpc.sets import CCG


@pytest.fixture(scope="module")
def model(model_of: Callable[[str], Model]) -> Model:
    return model_of("phantom4pro")


@pytest.fixture(scope="module")
def robust(model: Model) -> Design:
    return make_design(model, "robust")


@pytest.fixture(scope="module")
def thesis(model: Model) -> Design:
    return make_design(model, "thesis")


def _membership(z: cp.Expression, S: CCG) -> list[cp.Constraint]:
    xi = cp.Variable(S.n_generators)
    cons = [z == S.G @ xi + S.c]
    if S.n_constraints:
        cons.append(S.A @ xi == S.b)
    for kind, sl in S.blocks():
        cons.append(cp.norm(xi[sl], "inf" if kind == "linf" else 2) <= 1)
    return cons


def _input_into(model: Model, x: np.ndarray, target: CCG) -> np.ndarray | None:
    u = cp.Variable(model.n_u)
    prob = cp.Problem(
        cp.Minimize(cp.sum_squares(u)),
        [cp.norm(u, 2) <= model.r_U, *_membership(model.A @ x + model.B @ u, target)],
    )
    prob.solve(solver=cp.CLARABEL)
    return None if u.value is None else np.asarray(u.value)


def _vertices(D: CCG) -> list[np.ndarray]:
    return [D.G @ np.array(s) for s in product((-1.0, 1.0), repeat=D.n_generators)]


def test_thesis_counts_table_5_2(thesis: Design) -> None:
    assert [s.n_generators for s in thesis.sequence] == [39 + 12 * j for j in range(13)]


@pytest.mark.parametrize("j", [1, 6, 12])
def test_nominal_sets_have_the_promised_input(model: Model, thesis: Design, j: int) -> None:
    for x in thesis.sequence[j].sample(4, rng=j):
        u = _input_into(model, x, thesis.sequence[j - 1])
        assert u is not None and np.linalg.norm(u) <= model.r_U * (1 + 1e-7)
        assert thesis.sequence[j - 1].contains(model.A @ x + model.B @ u, tol=1e-5)


@pytest.mark.parametrize("j", [1, 5, 12])
def test_robust_successor_lands_in_previous_set_for_every_vertex(
    model: Model, robust: Design, j: int
) -> None:
    S_prev = robust.sequence[j - 1]
    for x in robust.sequence[j].sample(3, rng=j):
        u = _input_into(model, x, robust.tightened[j - 1])
        assert u is not None
        for d in _vertices(model.D):
            assert S_prev.contains(model.A @ x + model.B @ u + d, tol=1e-6)


def test_tightened_set_is_inside_pontryagin_difference(model: Model, robust: Design) -> None:
    """h_Ŝ(l) + h_D(l) ≤ h_S(l) for all l is necessary for Ŝ ⊕ D ⊆ S."""
    L = np.random.default_rng(3).standard_normal((60, 9))
    for j in (0, 4, 11):
        S, T = robust.sequence[j], robust.tightened[j]
        assert np.all(
            np.asarray(T.support(L)) + np.asarray(model.D.support(L))
            <= np.asarray(S.support(L)) + 1e-7
        )


def test_pontryagin_closed_form_box() -> None:
    """box(1) ⊖ box(0.25) = box(0.75) exactly for a box S (Γ diagonal)."""
    step = pontryagin_inner(CCG.box([1.0, 2.0]), CCG.box([0.25, 0.5]))
    lo, hi = step.set.interval_hull()
    np.testing.assert_allclose(hi, [0.75, 1.5], atol=1e-7)
    np.testing.assert_allclose(lo, [-0.75, -1.5], atol=1e-7)


def test_reduced_nominal_sequence_is_the_same_set(model: Model, thesis: Design) -> None:
    reduced = nominal_sequence(
        model.A, model.B, model.X, model.U, thesis.sequence[0], 12, thesis=False
    )
    assert reduced[-1].n_generators < thesis.sequence[-1].n_generators
    L = np.random.default_rng(1).standard_normal((40, 9))
    np.testing.assert_allclose(
        reduced[-1].support(L), thesis.sequence[-1].support(L), rtol=1e-6, atol=1e-6
    )


def test_region_of_attraction_is_robustly_smaller_than_nominal(
    robust: Design, thesis: Design
) -> None:
    h_rob = robust.sequence[-1].support(np.eye(9)[0])
    h_nom = thesis.sequence[-1].support(np.eye(9)[0])
    assert 0.5 < h_rob < h_nom


def test_algorithm3_scales_rows(model: Model, thesis: Design) -> None:
    Z = thesis.sequence[-1]
    small = shrink_thesis(Z, model.groups, 1e-3)
    eps = np.abs(Z.G).sum(axis=1).max() * 1e-3
    d_pos = np.abs(Z.G[list(model.groups["position"])]).sum(axis=1).max()
    np.testing.assert_allclose(small.G[0], Z.G[0] * (1 - eps / d_pos))
    assert small.support(np.eye(9)[0]) < Z.support(np.eye(9)[0])


def test_algorithm4_obstacle_sets(model: Model, thesis: Design) -> None:
    obstacle = CCG.box([1.0, 1.0, 1.0, *[200.0] * 6])
    seq = with_obstacle(thesis.sequence, 8, obstacle, model.A, model.B, model.U)
    assert seq[9] is thesis.sequence[9]
    for x in seq[8].sample(5, rng=0):
        assert obstacle.contains(x) and thesis.sequence[8].contains(x)
    for x in seq[7].sample(3, rng=1):
        assert thesis.sequence[7].contains(x, tol=1e-6)
