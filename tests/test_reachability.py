"""Backward sequences checked by solving for the inputs they promise (independent cvxpy solves)."""

from __future__ import annotations

from collections.abc import Callable
from itertools import product

import cvxpy as cp
import numpy as np
import pytest

from ccgmpc.data.design import Design
from ccgmpc.design.designer import SOLVER_MARGIN, make_design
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


MEMBERSHIP_TOL = 1e-8
"""Tolerance of the membership tests below, a hundredth of the solver margin ε it checks."""


def _solver_errors(dim: int, rng: int) -> np.ndarray:
    """Corners e of 0.9ε·B∞ (±1 and random signs): successor errors that ε must absorb."""
    signs = np.random.default_rng(rng).choice([-1.0, 1.0], size=(2, dim))
    return 0.9 * SOLVER_MARGIN * np.vstack([np.ones(dim), -np.ones(dim), signs])


@pytest.mark.parametrize("j", [1, 5, 12])
def test_robust_successor_lands_in_previous_set_for_every_vertex(
    model: Model, robust: Design, j: int
) -> None:
    """A x + B u + d + e ∈ S_{j−1} for every vertex d of D and solver error e, ‖e‖∞ ≤ 0.9ε,
    u from a separate cvxpy solve into Ŝ_{j−1}, tested at a tolerance below ε."""
    assert MEMBERSHIP_TOL < SOLVER_MARGIN
    S_prev = robust.sequence[j - 1]
    for x in robust.sequence[j].sample(3, rng=j):
        u = _input_into(model, x, robust.tightened[j - 1])
        assert u is not None
        for d in _vertices(model.D):
            for e in _solver_errors(model.n_x, j):
                assert S_prev.contains(model.A @ x + model.B @ u + d + e, tol=MEMBERSHIP_TOL)


@pytest.fixture(scope="module")
def capped(model_of: Callable[[str], Model]) -> tuple[Model, Design]:
    """configs/phantom4pro-flight.yaml, whose spec caps the tightened sets' generators."""
    flight = model_of("phantom4pro-flight")
    assert flight.max_generators is not None
    return flight, make_design(flight, "robust")


def test_capped_sets_keep_the_cap_and_the_robust_step(capped: tuple[Model, Design]) -> None:
    """Every tightened set of the capped build has ≤ max_generators generators, and the
    successor of sampled states of S_J lands in S_{J−1} for every vertex of the full box D
    (512 vertices), u from a separate cvxpy solve into the capped Ŝ_{J−1}."""
    model, design = capped
    assert all(T.n_generators <= model.max_generators for T in design.tightened)
    J = len(design.sequence) - 1
    vertices = _vertices(model.D)
    assert len(vertices) == 2**9
    for x in design.sequence[J].sample(2, rng=J):
        u = _input_into(model, x, design.tightened[J - 1])
        assert u is not None
        for d in vertices:
            assert design.sequence[J - 1].contains(model.A @ x + model.B @ u + d, tol=1e-8)


@pytest.mark.parametrize("j", [1, 5, 12])
def test_membership_tolerance_rejects_a_point_ten_margins_outside(robust: Design, j: int) -> None:
    """The other side: a point 10ε beyond a support point of S_{j−1} (outside by the support
    function) fails the same test, so the test above resolves distances of order ε."""
    S_prev = robust.sequence[j - 1]
    for direction in np.random.default_rng(j).standard_normal((3, S_prev.dim)):
        unit = direction / np.linalg.norm(direction)
        outside = S_prev.support_point(unit) + 10 * SOLVER_MARGIN * unit
        assert unit @ outside > S_prev.support(unit) + 5 * SOLVER_MARGIN
        assert not S_prev.contains(outside, tol=MEMBERSHIP_TOL)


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


def test_algorithm3_shrinks_each_group_about_the_centre(model: Model, thesis: Design) -> None:
    """Eq. 4.20–4.21 from support values: h_{Z'}(±e_i) ∓ c_i = (1 − ε/d(i)) (h_Z(±e_i) ∓ c_i),
    ε the largest half-width of the interval hull of G·E (E the e_max box in ξ), d(i) the
    largest half-width of the box around the group's rows of G·B∞."""
    Z, e_max = thesis.sequence[-1], 1e-3
    small = shrink_thesis(Z, model.groups, e_max)
    lo, hi = CCG.box(np.full(Z.n_generators, e_max)).affine_map(Z.G).interval_hull()
    eps = float(np.max((hi - lo) / 2))
    E = np.eye(Z.dim)
    for rows in model.groups.values():
        idx = list(rows)
        glo, ghi = CCG.box(np.ones(Z.n_generators)).affine_map(Z.G[idx]).interval_hull()
        factor = 1 - eps / float(np.max((ghi - glo) / 2))
        for i in idx:
            for sign in (1.0, -1.0):
                h_small = small.support(sign * E[i]) - sign * Z.c[i]
                h_full = Z.support(sign * E[i]) - sign * Z.c[i]
                assert h_small == pytest.approx(factor * h_full, rel=1e-6, abs=1e-9)


def _obstacle_sets(model: Model, thesis: Design) -> tuple[CCG, tuple[CCG, ...]]:
    obstacle = CCG.box([1.0, 1.0, 1.0, *[200.0] * 6])
    return obstacle, with_obstacle(thesis.sequence, 8, obstacle, model.A, model.B, model.U)


@pytest.mark.parametrize("i", [7, 4, 0])
def test_algorithm4_every_state_has_an_input_into_the_next_obstacle_set(
    model: Model, thesis: Design, i: int
) -> None:
    """x ∈ O_{i+1} ⇒ ∃u ∈ U: A x + B u ∈ O_i (i < k), shown by a separate cvxpy solve
    from states of O_{i+1}: its support points and samples."""
    obstacle, seq = _obstacle_sets(model, thesis)
    assert seq[9] is thesis.sequence[9]
    source = seq[i + 1]
    L = np.random.default_rng(i).standard_normal((3, 9))
    states = np.vstack([source.sample(3, rng=i), [source.support_point(d) for d in L]])
    for x in states:
        assert thesis.sequence[i + 1].contains(x, tol=1e-6)
        if i + 1 == 8:
            assert obstacle.contains(x, tol=1e-6)
        u = _input_into(model, x, seq[i])
        assert u is not None and np.linalg.norm(u) <= model.r_U * (1 + 1e-6)
        assert seq[i].contains(model.A @ x + model.B @ u, tol=1e-5)


def test_algorithm4_states_above_k_need_not_reach_the_obstacle_set(
    model: Model, thesis: Design
) -> None:
    """The thesis keeps X_{k+1} unchanged, so some of its states have no input into O_k."""
    _, seq = _obstacle_sets(model, thesis)
    L = np.random.default_rng(4).standard_normal((12, 9))
    stuck = [
        x for x in (seq[9].support_point(d) for d in L) if _input_into(model, x, seq[8]) is None
    ]
    assert stuck


def test_a_cap_below_the_ball_generators_names_the_field(
    capped: tuple[Model, Design],
) -> None:
    """A cap the ℓ2 blocks alone exceed is refused with the field to raise, not with "reduce
    the disturbance": the capped flight model at 30 (its Ŝ_1 holds 33 ball generators)."""
    from dataclasses import replace

    from ccgmpc.design.designer import NoRobustDesign

    model, _ = capped
    with pytest.raises(NoRobustDesign, match=r"controller\.max_generators: the ℓ2 blocks of Ŝ_"):
        make_design(replace(model, max_generators=30), "robust")
