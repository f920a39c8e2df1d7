"""The jerk-limited reference (flight/reference.py) and the build's reference tightening
(design/reference.py), against independent computations: scipy.linalg.expm for the model,
a cvxpy formulation of the leg problem, the closed-form rest-to-rest time, cvxpy support
functions and closed-form distances for the claims."""

from __future__ import annotations

import dataclasses
from itertools import product

import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg

from ccgmpc.design.model import build_model
from ccgmpc.design.reference import (
    ReferenceBudget,
    reference_claims,
    tightened_sets,
)
from ccgmpc.design.spec import SpecError, spec_from_dict
from ccgmpc.flight.reference import ReferenceLimits, plan_reference
from ccgmpc.sets import CCG

TS = 0.1
DRAG = np.array([0.478, 0.470, 0.975])


def expm_model(drag: np.ndarray, ts: float = TS) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of ṗ = v, v̇ = a − K_d v, ȧ = u by the matrix exponential of [[F, G], [0, 0]]."""
    F = np.zeros((9, 9))
    F[0:3, 3:6] = np.eye(3)
    F[3:6, 3:6] = -np.diag(drag)
    F[3:6, 6:9] = np.eye(3)
    G = np.zeros((9, 3))
    G[6:9] = np.eye(3)
    big = np.zeros((12, 12))
    big[:9, :9], big[:9, 9:] = F, G
    E = scipy.linalg.expm(big * ts)
    return E[:9, :9], E[:9, 9:]


LIMITS = ReferenceLimits((5.0, 1.0), (3.0, 1.5), 4.0, max_speed=4.5)
POINTS = np.array([[0.0, 0.0, -2.0], [12.0, 0.0, -2.0], [12.0, 9.0, -4.0]])


@pytest.fixture(scope="module")
def plan():
    A, B = expm_model(DRAG)
    return plan_reference(A, B, POINTS, [0.0, 0.0, 1.5], LIMITS)


def test_plan_is_an_exact_model_trajectory_at_rest_at_every_waypoint(plan) -> None:
    A, B = expm_model(DRAG)
    x, j = plan.states, plan.jerks
    assert np.abs(x[1:] - (x[:-1] @ A.T + j @ B.T)).max() < 1e-12
    assert np.allclose(x[0], np.r_[POINTS[0], np.zeros(6)], atol=0)
    for end, point in zip(plan.leg_ends, POINTS[1:], strict=True):
        assert np.abs(x[end] - np.r_[point, np.zeros(6)]).max() < 1e-6
    assert plan.at(plan.ticks + 50)[0] == pytest.approx(x[-1], abs=1e-6)
    assert np.all(plan.at(plan.ticks + 5)[1] == 0)


def test_plan_meets_every_limit_and_stays_on_its_legs(plan) -> None:
    x, j = plan.states, plan.jerks
    assert np.linalg.norm(j, axis=1).max() <= LIMITS.jerk * (1 + 1e-9)
    ellipsoid = np.linalg.norm(x[:, 6:9] / [3.0, 3.0, 1.5], axis=1)
    assert ellipsoid.max() <= 1 + 1e-9
    assert np.linalg.norm(x[:, 3:5], axis=1).max() <= 5.0 * (1 + 1e-9)
    assert np.abs(x[:, 5]).max() <= 1.0 * (1 + 1e-9)
    assert np.linalg.norm(x[:, 3:6], axis=1).max() <= 4.5 * (1 + 1e-9)
    starts = (0, *plan.leg_ends[:-1])
    for i, (k0, k1) in enumerate(zip(starts, plan.leg_ends, strict=True)):
        w = (POINTS[i + 1] - POINTS[i]) / np.linalg.norm(POINTS[i + 1] - POINTS[i])
        off = x[k0 : k1 + 1, :3] - POINTS[i]
        assert np.abs(off - np.outer(off @ w, w)).max() < 1e-6
        assert (off @ w).min() > -1e-6
        assert np.all(plan.yaws[k0 + 1 : k1 + 1] == [0.0, 1.5][i])


def cvxpy_leg_scale(A, B, p0, p1, N: int) -> float:
    """min λ such that an N-tick leg exists under every limit times λ, the leg problem
    written out in cvxpy (an independent formulation, limits of LIMITS): N is feasible iff
    λ ≤ 1."""
    w = (p1 - p0) / np.linalg.norm(p1 - p0)
    basis = scipy.linalg.null_space(w.reshape(1, 3)).T
    x, j, lam = cp.Variable((N + 1, 9)), cp.Variable((N, 3)), cp.Variable()
    cons = [x[0] == np.r_[p0, np.zeros(6)], x[N] == np.r_[p1, np.zeros(6)]]
    for k in range(N):
        cons += [x[k + 1] == A @ x[k] + B @ j[k], cp.norm(j[k]) <= lam * 4.0]
    for k in range(N + 1):
        cons += [
            basis @ (x[k, :3] - p0) == 0,
            cp.norm(x[k, 3:5]) <= lam * 5.0,
            cp.abs(x[k, 5]) <= lam * 1.0,
            cp.norm(x[k, 3:6]) <= lam * 4.5,
            cp.norm(cp.multiply(x[k, 6:9], [1 / 3.0, 1 / 3.0, 1 / 1.5])) <= lam,
        ]
    problem = cp.Problem(cp.Minimize(lam), cons)
    problem.solve(solver=cp.CLARABEL)
    return float(lam.value)


def test_each_leg_takes_the_least_feasible_number_of_ticks(plan) -> None:
    A, B = expm_model(DRAG)
    starts = (0, *plan.leg_ends[:-1])
    for i, (k0, k1) in enumerate(zip(starts, plan.leg_ends, strict=True)):
        N = k1 - k0
        assert cvxpy_leg_scale(A, B, POINTS[i], POINTS[i + 1], N - 1) > 1.0
        assert cvxpy_leg_scale(A, B, POINTS[i], POINTS[i + 1], N) <= 1.0


def test_long_leg_without_drag_takes_the_closed_form_time() -> None:
    """Rest to rest over L under speed V, acceleration a, jerk j (V ≥ a²/j, long leg):
    T* = L/V + V/a + a/j; the sampled plan is within three ticks of it."""
    A, B = expm_model(np.zeros(3))
    limits = ReferenceLimits((4.0, 4.0), (2.0, 2.0), 3.0)
    L = 40.0
    plan = plan_reference(A, B, [[0.0, 0.0, 0.0], [L, 0.0, 0.0]], [0.0, 0.0], limits)
    closed_form = L / 4.0 + 4.0 / 2.0 + 2.0 / 3.0
    assert abs(plan.ticks * TS - closed_form) <= 3 * TS


@pytest.mark.parametrize(
    ("points", "limits", "match"),
    [
        ([[0, 0, 0]], ReferenceLimits((1, 1), (1, 1), 1), None),
        ([[0, 0]], ReferenceLimits((1, 1), (1, 1), 1), "points must be"),
        ([[0, 0, 0], [np.nan, 0, 0]], ReferenceLimits((1, 1), (1, 1), 1), "points must be"),
    ],
)
def test_plan_input_checks(points, limits, match) -> None:
    A, B = expm_model(DRAG)
    if match is None:
        single = plan_reference(A, B, points, [0.0], limits)
        assert single.ticks == 0 and single.at(3)[0] == pytest.approx(np.zeros(9))
    else:
        with pytest.raises(ValueError, match=match):
            plan_reference(A, B, points, np.zeros(len(points)), limits)


def test_limits_refuse_non_positive_values() -> None:
    with pytest.raises(ValueError, match="positive finite"):
        ReferenceLimits((1.0, 0.0), (1.0, 1.0), 1.0)


# ------------------------------------------------------------------ the build's tightening
SPEC = {
    "name": "reference-test",
    "system": {"kind": "triple_integrator", "axes": 3},
    "vehicle": {
        "mass": 1.375, "max_thrust": 18.0, "rate_thrust": 3.0, "max_rate": 6.283185307179586,
        "position_max": [20, 20, 20], "velocity_max": [10, 10, 6], "g": 9.8,
    },
    "model": {"drag": DRAG.tolist()},
    "controller": {"Ts": TS, "N": 3, "n_horizons": 2, "Q": [100] * 6 + [10] * 3, "R": [0.1] * 3},
    "disturbance": {"box": {"position": 0.002, "velocity": 0.04, "acceleration": 0.2}},
}  # fmt: skip


def tightened_model(budget: ReferenceBudget, estimate: float = 0.0):
    """The test spec's model with X and U replaced by the reference tightening of ``budget``."""
    spec_dict = dict(SPEC)
    if estimate:
        spec_dict["disturbance"] = {
            **SPEC["disturbance"],
            "estimate": {"bound": estimate, "rate": 0.05},
        }
    model = build_model(spec_from_dict(spec_dict))
    sets = tightened_sets(model.vehicle, budget, model.drag, estimate)
    X = CCG.box(model.vehicle.position_max) * CCG.box(sets.velocity) * sets.acceleration_set()
    return dataclasses.replace(model, X=X, U=CCG.ball(sets.input_radius, 3)), sets


def cvxpy_support(Z: CCG, direction: np.ndarray) -> float:
    xi = cp.Variable(Z.n_generators)
    cons = [cp.norm(xi[sl], "inf" if k == "linf" else 2) <= 1 for k, sl in Z.blocks()]
    problem = cp.Problem(cp.Maximize(direction @ (Z.G @ xi + Z.c)), cons)
    problem.solve(solver=cp.CLARABEL)
    return float(problem.value)


BUDGET = ReferenceBudget((5.0, 1.0), (0.5, 0.3), 4.0)


def test_tightened_sets_leave_room_for_the_reference_by_support_functions() -> None:
    model, sets = tightened_model(BUDGET)
    r_U = 3.0 * 2 * np.pi / 1.375
    for i in range(3):
        e = np.eye(3)[i]
        assert cvxpy_support(model.U, e) + BUDGET.jerk <= r_U + 1e-7
        for sign in (1.0, -1.0):
            h = cvxpy_support(model.X.project([3, 4, 5]).reduce(), sign * e)
            assert h + BUDGET.velocity_box()[i] <= [10, 10, 6][i] + 1e-7
    a_h, a_v = 0.5 + 0.478 * 5.0, 0.3 + 0.975 * 1.0
    assert BUDGET.acceleration_radii(DRAG) == pytest.approx((a_h, a_v))
    rho, g = 18.0 / 1.375, 9.8
    # the true thrust ball holds e_a + ā for every ā on the boundary of the ellipsoid Ā
    # (dense sweep) and every e_a in 𝔸_e (a ball's farthest point is its radius away)
    abar = ellipsoid_surface(a_h, a_v)
    offset = sets.acceleration_center + abar - [0.0, 0.0, g]
    farthest = np.linalg.norm(offset, axis=1).max()
    assert farthest + sets.acceleration_radius <= rho
    assert sets.acceleration_radius > np.linalg.norm(sets.acceleration_center)  # hover inside
    # and the cylinder's corner (full horizontal and vertical at once) is outside Ā: that
    # room is what the ellipsoid frees (the sweep stops short of the thrust ball by < 3 %)
    corner = sets.acceleration_center + np.array([a_h, 0.0, -a_v - g])
    assert np.linalg.norm(corner) + sets.acceleration_radius > rho
    assert farthest + sets.acceleration_radius >= 0.97 * rho


@pytest.mark.parametrize("climb", [2.9, 3.0])
def test_tightening_near_the_hover_edge_keeps_hover_and_the_thrust_ball(climb) -> None:
    """A vertical budget that leaves less than 0.3 m/s² of climb still gets a ball that
    holds hover and fits, checked by a sweep of the ellipsoid against the thrust ball."""
    budget = ReferenceBudget((5.0, climb), (0.5, 0.3), 4.0)
    _, sets = tightened_model(budget)
    a_h, a_v = budget.acceleration_radii(DRAG)
    offset = sets.acceleration_center + ellipsoid_surface(a_h, a_v) - [0.0, 0.0, 9.8]
    assert np.linalg.norm(offset, axis=1).max() + sets.acceleration_radius <= 18.0 / 1.375
    assert 0 < sets.acceleration_radius - sets.acceleration_center[2] < 0.3


def ellipsoid_surface(a_h: float, a_v: float, n: int = 181) -> np.ndarray:
    """Points (·, 3) on ‖(ā_xy/a_h, ā_z/a_v)‖ = 1 on an n × n grid of longitude and latitude."""
    lon, lat = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(-np.pi / 2, np.pi / 2, n))
    return np.column_stack(
        [
            (a_h * np.cos(lat) * np.cos(lon)).ravel(),
            (a_h * np.cos(lat) * np.sin(lon)).ravel(),
            (a_v * np.sin(lat)).ravel(),
        ]
    )


def test_reference_claims_hold_for_their_budget_and_fail_for_a_larger_one() -> None:
    model, _ = tightened_model(BUDGET)
    claims = {c.name: c for c in reference_claims(model, BUDGET)}
    assert all(c.passed for c in claims.values()), claims
    larger = ReferenceBudget((5.5, 1.2), (0.8, 0.4), 4.5)
    failed = {c.name: c for c in reference_claims(model, larger)}
    assert all(not c.passed for c in failed.values()), failed
    r_U = 3.0 * 2 * np.pi / 1.375
    assert failed["reference.input"].margin == pytest.approx(
        1 - ((r_U - 4.0) * (1 - 1e-9) + 4.5) / r_U, abs=1e-9
    )
    assert failed["reference.velocity"].margin == pytest.approx(
        1 - (5.0 * (1 - 1e-9) + 5.5) / 10.0, abs=1e-9
    )


def test_thrust_claim_margin_brackets_the_ellipsoid_distance_with_an_estimate() -> None:
    """With an estimate W the claim's worst translate over the polytope Ā_Π ⊕ (−𝕎) lies at
    or beyond the farthest point of the true ellipsoid Ā ⊕ (−𝕎) (sampled densely, with
    every corner of box(W)), and within the polytope's overshoot of it: the margin is
    sound and at most 3 % of ρ conservative."""
    W = 0.5
    model, sets = tightened_model(BUDGET, estimate=W)
    claim = {c.name: c for c in reference_claims(model, BUDGET)}["reference.thrust"]
    a_h, a_v = BUDGET.acceleration_radii(DRAG)
    rho, g = 18.0 / 1.375, 9.8
    abar = ellipsoid_surface(a_h, a_v)
    corners = W * np.array(list(product((-1, 1), repeat=3)))
    worst = max(
        np.linalg.norm(sets.acceleration_center + abar - w - [0.0, 0.0, g], axis=1).max()
        for w in corners
    )
    sampled = 1 - (worst + sets.acceleration_radius) / rho
    assert claim.passed
    assert sampled - 0.03 <= claim.margin <= sampled


def test_reference_polytope_holds_the_ellipsoid_by_support_functions() -> None:
    """h_Π(l) ≥ h_Ā(l) = √(a_h² ‖l_xy‖² + a_v² l_z²) (the ellipsoid's closed-form support
    function) in 2000 random directions, and within the two polygons' overshoot."""
    from ccgmpc.design.reference import reference_vertices

    a_h, a_v = 3.4, 1.2
    V = reference_vertices(a_h, a_v)
    rng = np.random.default_rng(3)
    L = rng.normal(size=(2000, 3))
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    h_true = np.sqrt(a_h**2 * (L[:, 0] ** 2 + L[:, 1] ** 2) + a_v**2 * L[:, 2] ** 2)
    h_poly = (L @ V.T).max(axis=1)
    assert np.all(h_poly >= h_true * (1 - 1e-12))
    assert np.all(h_poly <= h_true / (np.cos(np.pi / 16) * np.cos(np.pi / 32)) * (1 + 1e-12))


@pytest.mark.parametrize(
    ("budget", "match"),
    [
        (ReferenceBudget((10.0, 1.0), (0.5, 0.3), 4.0), "leaves no velocity"),
        (ReferenceBudget((5.0, 1.0), (0.5, 0.3), 14.0), "leaves no input"),
        (ReferenceBudget((5.0, 3.5), (0.5, 0.3), 4.0), "cannot hold hover"),
    ],
)
def test_tightening_refuses_a_budget_the_vehicle_cannot_carry(budget, match) -> None:
    model = build_model(spec_from_dict(SPEC))
    with pytest.raises(ValueError, match=match):
        tightened_sets(model.vehicle, budget, model.drag)


@pytest.mark.parametrize(
    ("reference", "axes", "match"),
    [
        ({"speed": [5, 1], "acceleration": [0.5, 0.3], "jerk": 14}, 3, r"^reference\.jerk: 14"),
        ({"speed": [10, 1], "acceleration": [0.5, 0.3], "jerk": 4}, 3, r"^reference\.speed: "),
        ({"speed": [5, 1], "acceleration": [6, 1], "jerk": 4}, 3, r"^reference: the thrust"),
        ({"speed": [5, 1], "acceleration": [0.5, 0.3], "jerk": 4}, 2, r"^reference: needs"),
        ({"speed": [5], "acceleration": [0.5, 0.3], "jerk": 4}, 3, r"^reference\.speed"),
    ],
)
def test_spec_refuses_a_reference_in_one_line(reference, axes, match) -> None:
    data = {**SPEC, "reference": reference, "system": {"kind": "triple_integrator", "axes": axes}}
    if axes == 2:
        data["controller"] = {**SPEC["controller"], "Q": [100] * 4 + [10] * 2, "R": [0.1] * 2}
        data["vehicle"] = {**SPEC["vehicle"], "position_max": [20, 20], "velocity_max": [10, 10]}
        data["model"] = {"drag": [0.478, 0.470]}
    with pytest.raises(SpecError, match=match) as err:
        spec_from_dict(data)
    assert "\n" not in str(err.value)


def test_spec_reference_reaches_the_model_and_the_planner_limits() -> None:
    reference = {"speed": [5, 1], "acceleration": [0.5, 0.3], "jerk": 4}
    model = build_model(spec_from_dict({**SPEC, "reference": reference}))
    assert model.reference == BUDGET
    assert model.r_U == pytest.approx((3.0 * 2 * np.pi / 1.375 - 4.0) * (1 - 1e-9), rel=1e-12)
    limits = model.reference.limits(model.drag)
    assert limits.acceleration == pytest.approx((0.5 + 0.478 * 5, 0.3 + 0.975))
    assert limits.speed == (5.0, 1.0) and limits.jerk == 4.0
