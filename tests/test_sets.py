"""Property and closed-form tests of the CCG type (ccgmpc.sets, ccgmpc._conic).

Random sets are small (dimension 1–3, up to three mixed ℓ∞/ℓ2 blocks, up to two
equality rows).  Constrained sets are non-empty by construction: b = A ξ0 for a
ξ0 strictly inside every block.  Hypothesis draws the shape and a seed; numpy
draws the numbers from the seed.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ccgmpc.data.hdf5 import Limits, read_record, write_record
from ccgmpc.sets import CCG, HalfSpace, _conic, sphere_directions

SETTINGS = settings(
    max_examples=int(os.environ.get("CCGMPC_HYPOTHESIS_EXAMPLES", "40")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
RTOL = 1e-6


def assert_close(actual: object, expected: object, rtol: float = RTOL) -> None:
    a, e = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    scale = 1.0 + np.maximum(np.abs(a), np.abs(e))
    assert np.all(np.abs(a - e) <= rtol * scale), f"{a} != {e}"


def assert_le(smaller: object, larger: object, rtol: float = RTOL) -> None:
    s, g = np.asarray(smaller, dtype=float), np.asarray(larger, dtype=float)
    scale = 1.0 + np.maximum(np.abs(s), np.abs(g))
    assert np.all(s <= g + rtol * scale), f"{s} > {g}"


# ---------------------------------------------------------------------- strategies
@dataclass(frozen=True)
class Drawn:
    """A random CCG with a feasible ξ0 (‖ξ0_b‖ ≤ 1/2 in every block)."""

    Z: CCG
    xi0: np.ndarray


def _inside(rng: np.random.Generator, cones: list[tuple[str, int]]) -> np.ndarray:
    parts = []
    for kind, d in cones:
        if kind == "linf":
            parts.append(rng.uniform(-0.5, 0.5, d))
        else:
            v = rng.standard_normal(d)
            parts.append(v / np.linalg.norm(v) * rng.uniform(0.0, 0.5))
    return np.concatenate(parts)


def make_ccg(
    seed: int, dim: int, cones: list[tuple[str, int]], n_con: int, offset: float = 1.0
) -> Drawn:
    rng = np.random.default_rng(seed)
    n_gen = sum(d for _, d in cones)
    G = rng.standard_normal((dim, n_gen))
    c = offset * rng.standard_normal(dim)
    xi0 = _inside(rng, cones)
    if n_con == 0:
        return Drawn(CCG(G, c, cones=cones), xi0)
    A = rng.standard_normal((n_con, n_gen))
    return Drawn(CCG(G, c, A, A @ xi0, cones), xi0)


blocks_st = st.lists(
    st.tuples(st.sampled_from(["linf", "l2"]), st.integers(1, 3)), min_size=1, max_size=3
)
seeds = st.integers(0, 2**32 - 1)


@st.composite
def ccgs(draw: st.DrawFn, dim: int | None = None, constrained: bool | None = None) -> Drawn:
    n = draw(st.integers(1, 3)) if dim is None else dim
    cones = draw(blocks_st)
    n_gen = sum(d for _, d in cones)
    if constrained is None:
        n_con = draw(st.integers(0, min(2, n_gen)))
    elif constrained:
        n_con = draw(st.integers(1, min(2, n_gen)))
    else:
        n_con = 0
    return make_ccg(draw(seeds), n, cones, n_con)


@st.composite
def ccg_pairs(draw: st.DrawFn) -> tuple[Drawn, Drawn]:
    first = draw(ccgs())
    return first, draw(ccgs(dim=first.Z.dim))


def directions(dim: int, m: int = 6, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((m, dim))


def point_of(d: Drawn) -> np.ndarray:
    return d.Z.G @ d.xi0 + d.Z.c


# ---------------------------------------------------------------------- operations
@SETTINGS
@given(ccg_pairs())
def test_minkowski_sum_support_adds(pair: tuple[Drawn, Drawn]) -> None:
    Z, W = pair[0].Z, pair[1].Z
    L = directions(Z.dim)
    assert_close((Z + W).support(L), Z.support(L) + W.support(L))
    assert (Z + W).contains(point_of(pair[0]) + point_of(pair[1]))


@SETTINGS
@given(ccgs(), st.integers(1, 3), seeds)
def test_affine_map_support(d: Drawn, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    R, t = rng.standard_normal((m, d.Z.dim)), rng.standard_normal(m)
    L = directions(m)
    image = d.Z.affine_map(R, t)
    assert_close(image.support(L), d.Z.support(L @ R) + L @ t)
    assert_close((R @ d.Z).support(L), d.Z.support(L @ R))  # ndarray @ CCG
    assert_close((t + (R @ d.Z)).support(L), image.support(L))  # ndarray + CCG
    Ln = directions(d.Z.dim, seed=5)
    assert_close((-d.Z).support(Ln), d.Z.support(-Ln))
    assert image.contains(R @ point_of(d) + t, tol=1e-6)


@SETTINGS
@given(ccg_pairs())
def test_cartesian_support_separates(pair: tuple[Drawn, Drawn]) -> None:
    Z, W = pair[0].Z, pair[1].Z
    L1, L2 = directions(Z.dim, seed=1), directions(W.dim, seed=2)
    P = Z * W
    assert P.dim == Z.dim + W.dim
    assert_close(P.support(np.hstack([L1, L2])), Z.support(L1) + W.support(L2))
    assert P.contains(np.concatenate([point_of(pair[0]), point_of(pair[1])]))


@SETTINGS
@given(ccgs())
def test_feasible_xi_maps_into_the_set(d: Drawn) -> None:
    x = point_of(d)
    assert d.Z.contains(x)
    block_norms = [
        np.abs(d.xi0[sl]).max() if kind == "linf" else np.linalg.norm(d.xi0[sl])
        for kind, sl in d.Z.blocks()
    ]
    # membership depth is the least max block norm over all ξ representing x
    assert d.Z.membership_depth(x) <= max(block_norms) + 1e-6
    assert d.Z.depth()[0] <= max(block_norms) + 1e-6
    assert not d.Z.is_empty()


@SETTINGS
@given(ccg_pairs(), st.booleans())
def test_intersection_inside_both(pair: tuple[Drawn, Drawn], generalised: bool) -> None:
    Z, Y = pair[0].Z, pair[1].Z
    # Make the intersection non-empty: move Y so that it holds a point of Z.
    Y = Y + (point_of(pair[0]) - point_of(pair[1]))
    S_int = Z.intersect(Y)
    assert not S_int.is_empty()
    L = directions(Z.dim, m=8)
    assert_le(S_int.support(L), np.minimum(Z.support(L), Y.support(L)))
    for x in S_int.sample(5, rng=0):
        assert Z.contains(x, tol=1e-6)
        assert Y.contains(x, tol=1e-6)
    if generalised:
        rng = np.random.default_rng(Z.n_generators)
        R = rng.standard_normal((2, Z.dim))
        W = CCG.box([1.0, 1.0], R @ point_of(pair[0]))
        J = Z.intersect(W, R)
        for x in J.sample(4, rng=1):
            assert Z.contains(x, tol=1e-6)
            assert W.contains(R @ x, tol=1e-6)


def test_intersection_of_disjoint_sets_is_empty() -> None:
    Z, Y = CCG.box([1.0, 1.0]), CCG.box([1.0, 1.0], [3.0, 0.0])
    S_int = Z.intersect(Y)
    assert S_int.is_empty()
    assert S_int.support([1.0, 0.0]) == -np.inf
    with pytest.raises(ValueError):
        S_int.center_point()
    with pytest.raises(ValueError):
        S_int.support_point([1.0, 0.0])
    assert S_int.norm_bound() >= 0.0
    # touching boxes share the face x = 1
    T = Z.intersect(CCG.box([1.0, 1.0], [2.0, 0.0]))
    assert not T.is_empty()
    lo, hi = T.interval_hull()
    assert_close(lo, [1.0, -1.0])
    assert_close(hi, [1.0, 1.0])
    for x in T.sample(10, rng=0):
        assert T.contains(x, tol=1e-6)


@pytest.mark.parametrize("eps", [0.0, 1e-9, 3e-8, 2e-7, 1e-6, 1e-4])
@pytest.mark.parametrize("pair", ["boxes", "balls", "ball-box"])
def test_nearly_empty_intersections_are_consistent(eps: float, pair: str) -> None:
    """Sets touching at, or missing by, a hair: no solver error, support = −∞
    exactly when is_empty says so, samples contained."""
    Z, Y = {
        "boxes": (CCG.box([1.0, 1.0]), CCG.box([1.0, 1.0], [2 + eps, 2 + eps])),
        "balls": (CCG.ball(1.0, 2), CCG.ball(1.0, 2, [2 + eps, 0.0])),
        "ball-box": (CCG.ball(1.0, 2), CCG.box([1.0, 1.0], [2 + eps, 0.0])),
    }[pair]
    S_int = Z.intersect(Y)
    h = np.asarray(S_int.support(sphere_directions(2, 12)))
    if S_int.is_empty():
        assert np.all(h == -np.inf)
    else:
        assert np.all(np.isfinite(h))
        assert_le(h[0], 1.0 + 1e-5)  # support along +e1 (the contact point x = 1)
        for x in S_int.sample(4, rng=0):
            assert Z.contains(x, tol=1e-5) and Y.contains(x, tol=1e-5)
    assert S_int.norm_bound() >= 0.0


@pytest.mark.parametrize("a", [-0.5, 0.0, 0.3, 0.9])
def test_ball_cut_by_halfspace(a: float) -> None:
    """Unit disc ∩ {y ≥ a}, the half-space as a generalised intersection with a long
    interval through R = [0 1]; support values are those of a circular segment."""
    disc = CCG.ball(1.0, 2)
    cap = disc.intersect(CCG.box([10.0], [a + 10.0]), R=[[0.0, 1.0]])
    assert_close(cap.support([0.0, -1.0]), -a)
    assert_close(cap.support([0.0, 1.0]), 1.0)
    assert_close(cap.support([1.0, 0.0]), np.sqrt(1 - a**2) if a > 0 else 1.0)
    for theta in np.linspace(0, 2 * np.pi, 13):
        v = np.array([np.cos(theta), np.sin(theta)])
        x = cap.support_point(v)
        assert x[1] >= a - 1e-6 and np.linalg.norm(x) <= 1 + 1e-6
        assert_close(v @ x, cap.support(v))


@SETTINGS
@given(ccgs())
def test_as_cz_is_an_outer_bound(d: Drawn) -> None:
    cz = d.Z.as_cz()
    assert all(kind == "linf" for kind, _ in cz.cones)
    L = directions(d.Z.dim, m=8)
    assert_le(d.Z.support(L), cz.support(L))
    for x in d.Z.sample(4, rng=0):
        assert cz.contains(x, tol=1e-6)


@SETTINGS
@given(ccgs(), st.data())
def test_projection(d: Drawn, data: st.DataObject) -> None:
    dims = data.draw(
        st.lists(st.integers(0, d.Z.dim - 1), min_size=1, max_size=d.Z.dim, unique=True)
    )
    P = d.Z.project(dims)
    x = d.Z.sample(1, rng=0)[0]
    assert P.contains(x[dims], tol=1e-6)
    L = directions(len(dims))
    padded = np.zeros((L.shape[0], d.Z.dim))
    padded[:, dims] = L
    assert_close(P.support(L), d.Z.support(padded))


@SETTINGS
@given(ccgs(), seeds)
def test_reduce_preserves_support(d: Drawn, seed: int) -> None:
    rng = np.random.default_rng(seed)
    Z = d.Z
    # add redundant rows (combinations of the existing ones, or 0 ξ = 0) and a
    # generator that is zero in G and A
    M = rng.standard_normal((2, Z.n_constraints))
    A = np.vstack([Z.A, M @ Z.A, np.zeros((1, Z.n_generators))])
    b = np.concatenate([Z.b, M @ Z.b, [0.0]])
    A = np.hstack([A, np.zeros((A.shape[0], 1))])
    G = np.hstack([Z.G, np.zeros((Z.dim, 1))])
    padded = CCG(G, Z.c, A, b, [*Z.cones, ("l2", 1)])
    reduced = padded.reduce()
    assert reduced.n_generators == Z.n_generators
    assert reduced.n_constraints == np.linalg.matrix_rank(Z.A) if Z.n_constraints else True
    assert reduced.n_constraints <= Z.n_constraints
    L = directions(Z.dim, m=8)
    assert_close(reduced.support(L), Z.support(L))
    assert_close(Z.reduce().support(L), Z.support(L))


def _cvxpy_support(Z: CCG, L: np.ndarray) -> np.ndarray:
    """h_Z(l) for each row l, by a cvxpy conic program (independent of ccgmpc.sets)."""
    import cvxpy as cp

    out = []
    for direction in L:
        xi = cp.Variable(Z.n_generators)
        cons = [Z.A @ xi == Z.b] if Z.n_constraints else []
        cons += [cp.norm(xi[sl], "inf" if kind == "linf" else 2) <= 1 for kind, sl in Z.blocks()]
        prob = cp.Problem(cp.Maximize(direction @ (Z.G @ xi + Z.c)), cons)
        prob.solve(solver=cp.CLARABEL)
        out.append(prob.value)
    return np.array(out)


@SETTINGS
@given(ccgs(), st.integers(1, 4), seeds)
def test_merge_generators_is_an_inner_approximation(d: Drawn, extra: int, seed: int) -> None:
    """Z' = Z.merge_generators(q) ⊆ Z: h_Z'(l) ≤ h_Z(l) (cvxpy), at most q generators, and
    the ℓ2 blocks kept whole."""
    rng = np.random.default_rng(seed)
    Z = d.Z
    G = np.hstack([Z.G, rng.standard_normal((Z.dim, extra + 2))])
    A = np.hstack([Z.A, rng.standard_normal((Z.n_constraints, extra + 2))])
    xi0 = np.concatenate([d.xi0, rng.uniform(-0.5, 0.5, extra + 2)])
    wide = CCG(G, Z.c, A, A @ xi0, [*Z.cones, ("linf", extra + 2)])
    n_l2 = sum(dim for kind, dim in wide.cones if kind == "l2")
    q = n_l2 + int(rng.integers(0, wide.n_generators - n_l2))
    merged = wide.merge_generators(q)
    assert merged.n_generators <= q
    assert [dim for kind, dim in merged.cones if kind == "l2"] == [
        dim for kind, dim in wide.cones if kind == "l2"
    ]
    L = directions(Z.dim, m=6, seed=seed % 1000)
    if merged.is_empty():
        return
    assert_le(merged.support(L), _cvxpy_support(wide, L), rtol=1e-5)
    for x in merged.sample(3, rng=seed):
        assert wide.contains(x, tol=1e-6)


def test_merge_generators_is_exact_for_parallel_generators() -> None:
    """g, 2g and −g/2 merge into 3.5 g: the support Σ|lᵀg_i| (closed form) is unchanged."""
    g = np.array([1.0, -2.0, 0.5])
    G = np.column_stack([g, np.eye(3), 2 * g, -0.5 * g])
    Z = CCG(G, [0.5, 0.0, -1.0])
    merged = Z.merge_generators(4)
    assert merged.n_generators == 4
    L = np.random.default_rng(0).standard_normal((50, 3))
    assert_close(merged.support(L), np.abs(L @ G).sum(axis=1) + L @ Z.c)


def test_merge_generators_loss_is_at_most_twice_the_orthogonal_part() -> None:
    """h_j = λ h_k + r: one merge loses at most 2‖r‖ of support in any unit direction, and
    loses some (the bound has both sides: the loss is positive where the signs differ)."""
    h_k, h_j = np.array([2.0, 0.0]), np.array([0.6, 0.3])
    r = h_j - (h_j @ h_k) / (h_k @ h_k) * h_k
    Z = CCG(np.column_stack([h_k, h_j]), np.zeros(2))
    merged = Z.merge_generators(1)
    angles = np.linspace(0.0, 2 * np.pi, 721)
    L = np.column_stack([np.cos(angles), np.sin(angles)])
    loss = np.abs(L @ Z.G).sum(axis=1) - np.abs(L @ merged.G).sum(axis=1)
    assert np.all(loss >= -1e-12) and loss.max() <= 2 * np.linalg.norm(r) + 1e-12
    assert loss.max() > 0.5 * np.linalg.norm(r)


def test_merge_generators_refusals_and_no_op() -> None:
    Z = CCG.ball(1.0, 3) + CCG.box([1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="ℓ2 blocks alone hold 3"):
        Z.merge_generators(2)
    with pytest.raises(ValueError, match="integer"):
        Z.merge_generators(True)
    with pytest.raises(ValueError, match="integer"):
        Z.merge_generators(4.5)  # type: ignore[arg-type]
    assert Z.merge_generators(6) is Z
    assert Z.merge_generators(3).cones == (("l2", 3),)


def test_reduce_keeps_inconsistent_rows() -> None:
    Z = CCG(np.eye(2), [0.0, 0.0], [[1.0, 0.0], [2.0, 0.0]], [0.5, 1.1])
    assert Z.is_empty()
    assert Z.reduce().is_empty()
    # 0 ξ = 1 alone
    E = CCG(np.eye(2), [0.0, 0.0], [[0.0, 0.0]], [1.0])
    assert E.is_empty() and E.reduce().is_empty()
    # consistent but redundant at very different row scales
    S = CCG(np.eye(2), [0.0, 0.0], [[1e-6, 1e-6], [1e3, 1e3]], [1e-6, 1e3])
    R = S.reduce()
    assert R.n_constraints == 1
    assert_close(R.support([[1.0, 0.0], [1.0, 1.0], [-1.0, -1.0]]), [1.0, 1.0, -1.0])
    # box with a zero half-width loses that generator
    assert CCG.box([1.0, 0.0, 2.0]).n_generators == 2


@SETTINGS
@given(ccgs())
def test_sample_points_are_contained(d: Drawn) -> None:
    X = d.Z.sample(6, rng=3)
    assert X.shape == (6, d.Z.dim)
    for x in X:
        assert d.Z.contains(x, tol=1e-6)


@SETTINGS
@given(ccgs())
def test_support_point_attains_support(d: Drawn) -> None:
    for v in directions(d.Z.dim, m=4):
        x = d.Z.support_point(v)
        assert d.Z.contains(x, tol=1e-6)
        assert_close(v @ x, d.Z.support(v))


@SETTINGS
@given(ccgs())
def test_interval_hull_matches_support(d: Drawn) -> None:
    lo, hi = d.Z.interval_hull()
    E = np.eye(d.Z.dim)
    assert_close(hi, d.Z.support(E))
    assert_close(lo, -np.asarray(d.Z.support(-E)))
    X = d.Z.sample(5, rng=0)
    assert_le(lo, X.min(axis=0))
    assert_le(X.max(axis=0), hi)


@SETTINGS
@given(ccgs())
def test_norm_bound_is_an_upper_bound(d: Drawn) -> None:
    Z = d.Z
    bound = Z.norm_bound()
    pts = np.vstack(
        [Z.sample(20, rng=0), *[Z.support_point(v) for v in sphere_directions(Z.dim, 60)]]
    )
    assert np.linalg.norm(pts, axis=1).max() <= bound * (1 + 1e-9) + 1e-9
    ctr = np.ones(Z.dim)
    R = np.arange(1.0, 1.0 + 2 * Z.dim).reshape(2, Z.dim)
    assert np.linalg.norm(pts - ctr, axis=1).max() <= Z.norm_bound(center=ctr) * (1 + 1e-9)
    b2 = Z.norm_bound(center=[0.5, -0.5], R=R)
    assert np.linalg.norm(pts @ R.T - [0.5, -0.5], axis=1).max() <= b2 * (1 + 1e-9)


def test_norm_bound_is_tight_on_simple_sets() -> None:
    assert_close(CCG.box([1.0, 2.0, 2.0]).norm_bound(), 3.0, rtol=1e-5)
    assert_close(CCG.box([3.0, 4.0]).norm_bound(), 5.0, rtol=1e-5)
    assert_close(CCG.ball(2.0, 3, [1.0, 0.0, 0.0]).norm_bound(), 3.0, rtol=1e-5)
    assert_close(CCG.box([1.0], [-2.0]).norm_bound(), 3.0, rtol=1e-5)
    # a flat set (segment in R^3) falls back to the triangle bound, still sound
    seg = CCG(np.array([[1.0], [1.0], [0.0]]), [0.0, 0.0, 1.0])
    assert seg.norm_bound() >= np.sqrt(3.0) - 1e-12


@SETTINGS
@given(d=ccgs(), which=st.integers(0, 3))
def test_hdf5_round_trip_is_exact(
    tmp_path_factory: pytest.TempPathFactory, d: Drawn, which: int
) -> None:
    Z = [d.Z, CCG.point(d.Z.c), d.Z.intersect(d.Z), d.Z.as_cz()][which]
    path = tmp_path_factory.mktemp("h5") / "set.h5"
    with h5py.File(path, "w") as f:
        write_record(f.create_group("Z"), Z)
    with h5py.File(path, "r") as f:
        back = read_record(f["Z"], CCG, Limits(path.stat().st_size))
    assert back.equals(Z)
    for name in ("G", "c", "A", "b"):
        assert getattr(back, name).shape == getattr(Z, name).shape


def test_hdf5_refuses_other_groups(tmp_path) -> None:
    with h5py.File(tmp_path / "x.h5", "w") as f:
        g = f.create_group("not_a_set")
        with pytest.raises(ValueError):
            read_record(g, CCG, Limits(1 << 20))


# ---------------------------------------------------------------------- closed forms
@SETTINGS
@given(seeds, st.integers(1, 3))
def test_closed_form_boxes_balls_zonotopes(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    L = rng.standard_normal((5, n))
    h, c = rng.uniform(0.0, 2.0, n), rng.standard_normal(n)
    assert_close(CCG.box(h, c).support(L), L @ c + np.abs(L) @ h)
    r = rng.uniform(0.1, 3.0)
    assert_close(CCG.ball(r, n, c).support(L), L @ c + r * np.linalg.norm(L, axis=1))
    G = rng.standard_normal((n, 4))
    assert_close(CCG(G, np.zeros(n)).support(L), np.abs(L @ G).sum(axis=1))
    # ellipsoid {G ξ : ‖ξ‖ ≤ 1}: h = ‖Gᵀ l‖
    E = CCG(G, c, cones=[("l2", 4)])
    assert_close(E.support(L), L @ c + np.linalg.norm(L @ G, axis=1))


@SETTINGS
@given(ccgs(constrained=False))
def test_closed_form_agrees_with_conic_path(d: Drawn) -> None:
    Z = d.Z
    forced = CCG(Z.G, Z.c, np.zeros((1, Z.n_generators)), [0.0], Z.cones)
    assert not forced.is_unconstrained
    L = directions(Z.dim, m=8)
    assert_close(forced.support(L), Z.support(L))
    for v in L[:3]:
        assert_close(v @ forced.support_point(v), Z.support(v))


def test_support_problem_reuse_matches_fresh_solves() -> None:
    """One SupportProblem updated with many objectives gives the fresh answers."""
    d = make_ccg(7, 3, [("linf", 3), ("l2", 3), ("l2", 2)], 3)
    Z = d.Z
    L = sphere_directions(3, 100)
    many = np.asarray(Z.support(L))
    single = np.array([Z.support(v) for v in L[::7]])
    assert_close(many[::7], single, rtol=1e-7)
    problem = _conic.SupportProblem(Z.A, Z.b, Z.cones)
    for v in L[:10]:
        ok, xi, upper = problem.maximise_with_bound(Z.G.T @ v)
        assert ok
        assert_close(v @ (Z.G @ xi) + v @ Z.c, Z.support(v), rtol=1e-7)
        assert upper >= (Z.G.T @ v) @ xi - 1e-12


def test_contains_boundary_and_outside() -> None:
    box, ball = CCG.box([1.0, 2.0]), CCG.ball(2.0, 2, [1.0, 1.0])
    for Z in (box, ball, box.intersect(ball)):
        for v in sphere_directions(2, 16):
            x = Z.support_point(v)
            assert Z.contains(x)
            assert not Z.contains(x + 1e-4 * v)
    assert box.contains([1.0, 2.0]) and not box.contains([1.0 + 1e-5, 2.0])
    assert CCG.point([1.0, 2.0]).contains([1.0, 2.0])
    assert not CCG.point([1.0, 2.0]).contains([1.0, 2.1])


@SETTINGS
@given(ccgs(), seeds)
def test_scale_generators_shrinks(d: Drawn, seed: int) -> None:
    """Factors s ∈ [½, 1] keep G ξ0 + c: ζ = ξ0 / s is in the blocks (‖ξ0_b‖ ≤ ½) and
    A diag(s) ζ = A ξ0 = b.  Factors in [0, 1] may empty the set; then every support is −∞."""
    rng = np.random.default_rng(seed)
    L = directions(d.Z.dim)
    S = d.Z.scale_generators(rng.uniform(0.5, 1.0, d.Z.n_generators))
    assert not S.is_empty() and S.contains(point_of(d), tol=1e-6)
    assert_le(S.support(L), d.Z.support(L))
    T = d.Z.scale_generators(rng.uniform(0.0, 1.0, d.Z.n_generators))
    h_T = np.asarray(T.support(L))
    if T.is_empty():
        assert np.all(h_T == -np.inf)
    else:
        assert np.all(np.isfinite(h_T))
        assert_le(h_T, d.Z.support(L))


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs",
    [
        {"G": np.ones(3), "c": [0.0]},  # G not 2-D
        {"G": np.ones((2, 2)), "c": [0.0]},  # c wrong size
        {"G": [[np.nan, 0.0]], "c": [0.0]},  # NaN
        {"G": np.eye(2), "c": [0.0, np.inf]},  # inf
        {"G": np.eye(2), "c": [0.0, 0.0], "A": [[1.0, 0.0]]},  # A without b
        {"G": np.eye(2), "c": [0.0, 0.0], "A": [[1.0, 0.0, 0.0]], "b": [0.0]},  # A columns
        {"G": np.eye(2), "c": [0.0, 0.0], "A": [[1.0, 0.0]], "b": [0.0, 1.0]},  # b size
        {"G": np.eye(2), "c": [0.0, 0.0], "A": [[1.0, np.nan]], "b": [0.0]},
        {"G": np.eye(2), "c": [0.0, 0.0], "cones": [("linf", 1)]},  # cones too short
        {"G": np.eye(2), "c": [0.0, 0.0], "cones": [("l2", 3)]},  # cones too long
        {"G": np.eye(2), "c": [0.0, 0.0], "cones": [("l1", 2)]},  # bad kind
        {"G": np.eye(2), "c": [0.0, 0.0], "cones": [("l2", -1), ("l2", 3)]},
        {"G": np.eye(2), "c": [0.0, 0.0], "cones": [("l2", 1.5), ("l2", 0.5)]},
    ],
)
def test_constructor_validation(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        CCG(**kwargs)


def test_other_validation() -> None:
    Z = CCG.box([1.0, 1.0])
    with pytest.raises(ValueError):
        CCG.box([-1.0])
    with pytest.raises(ValueError):
        CCG.ball(np.nan, 2)
    with pytest.raises(ValueError):
        Z.support([1.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        Z.support([np.nan, 0.0])
    with pytest.raises(ValueError):
        Z.affine_map(np.eye(3))
    with pytest.raises(ValueError):
        Z + CCG.box([1.0])
    with pytest.raises(ValueError):
        Z.intersect(CCG.box([1.0]))
    with pytest.raises(ValueError):
        Z.project([2])
    with pytest.raises(ValueError):
        Z.contains([0.0])
    with pytest.raises(TypeError):
        Z * 2.0  # type: ignore[operator]
    # frozen, read-only arrays
    with pytest.raises(AttributeError):
        Z.c = np.zeros(2)  # type: ignore[misc]
    with pytest.raises(ValueError):
        Z.G[0, 0] = 5.0
    assert CCG.box([1.0]).support(1.0) == pytest.approx(1.0)  # 0-d direction in R^1


def test_import_does_not_load_cvxpy() -> None:
    code = "import sys, ccgmpc.sets; print('cvxpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ---------------------------------------------------------------------- pycvxset
def _pycvxset_pair(seed: int, dim: int) -> tuple[CCG, object]:
    """A random non-empty ℓ∞ constrained zonotope as a CCG and as a pycvxset object."""
    from pycvxset import ConstrainedZonotope

    n_gen = dim + 2
    Z = make_ccg(seed, dim, [("linf", n_gen)], n_con=1).Z
    return Z, ConstrainedZonotope(G=Z.G, c=Z.c, Ae=Z.A, be=Z.b)


@pytest.mark.parametrize("seed", range(4))
def test_constrained_zonotope_operations_match_pycvxset(seed: int) -> None:
    """Minkowski sum, affine map and intersection: support values agree with pycvxset's
    (its own cvxpy programs), and its containment test accepts our support points."""
    pytest.importorskip(
        "pycvxset", reason="pycvxset is not on this machine's package index (pip finds no version)"
    )
    rng = np.random.default_rng(seed)
    Z, Zp = _pycvxset_pair(seed, 2)
    W, Wp = _pycvxset_pair(seed + 100, 2)
    R = rng.standard_normal((2, 2))
    shift = Z.center_point() - W.center_point()  # W moved onto Z so the intersection is not empty
    pairs = [
        (Z + W, Zp + Wp),
        (Z.affine_map(R), R @ Zp),
        (Z.intersect(W + shift), Zp.intersection(Wp + shift)),
    ]
    L = sphere_directions(2, 16)
    for ours, theirs in pairs:
        assert_close(ours.support(L), theirs.support(L)[0], rtol=1e-5)
        for d in L[::4]:
            assert theirs.contains(ours.support_point(d) * (1 - 1e-6) + 1e-6 * ours.center_point())


# ---------------------------------------------------------------------- zonotopes, norms
def test_zonotope_vertices_and_the_zero_generator_case() -> None:
    from ccgmpc.sets.zonotope import require_zonotope, zonotope_vertices

    V = zonotope_vertices(CCG.box([1.0, 2.0], [0.5, 0.0]))
    assert {tuple(v) for v in V} == {(-0.5, -2.0), (-0.5, 2.0), (1.5, -2.0), (1.5, 2.0)}
    np.testing.assert_array_equal(zonotope_vertices(CCG.point([1.0, 2.0])), [[1.0, 2.0]])
    with pytest.raises(ValueError, match="zonotope"):
        require_zonotope(CCG.ball(1.0, 2))
    with pytest.raises(ValueError, match="limited to 16"):
        require_zonotope(CCG(np.ones((1, 17)), [0.0]))


def test_norm_blocks_read_a_product_of_box_and_ball() -> None:
    from ccgmpc.sets.norms import containment_margin, is_norm_product, norm_blocks

    Z = CCG.box([2.0], [1.0]).cartesian(CCG.ball(3.0, 2, [0.0, 1.0]))
    blocks = norm_blocks(Z)
    assert [b.kind for b in blocks] == ["linf", "l2"]
    x = np.array([2.5, 1.0, -1.0])
    norms = [np.abs(M @ (x - c)).max() if k == "linf" else np.linalg.norm(M @ (x - c))
             for k, M, c in blocks]  # fmt: skip
    np.testing.assert_allclose(norms, [0.75, np.sqrt(5) / 3])
    assert not is_norm_product(Z.intersect(CCG.box([5.0, 5.0, 5.0])))
    margin, _ = containment_margin(CCG.box([1.0, 1.0, 1.0], [1.0, 0.0, 1.0]), Z)
    assert margin == pytest.approx(0.5)  # the x-box [0, 2] fills half of [-1, 3]


# ---------------------------------------------------------------------- half-spaces
def _cvxpy_max(Z: CCG, direction: np.ndarray, H: HalfSpace | None = None) -> float:
    """max lᵀx over Z (∩ H) by an independent cvxpy solve."""
    import cvxpy as cp

    xi = cp.Variable(Z.n_generators)
    x = Z.G @ xi + Z.c
    cons = [cp.norm(xi[sl], "inf" if kind == "linf" else 2) <= 1 for kind, sl in Z.blocks()]
    if Z.n_constraints:
        cons.append(Z.A @ xi == Z.b)
    if H is not None:
        cons.append(H.normal @ x <= H.offset)
    problem = cp.Problem(cp.Maximize(direction @ x), cons)
    problem.solve(solver=cp.CLARABEL)
    return float(problem.value)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n_con", [0, 2])
def test_halfspace_cut_is_exact(seed: int, n_con: int) -> None:
    """h_{Z∩H}(l) equals cvxpy's max lᵀx over Z with hᵀx ≤ β, for a β through the middle."""
    Z = make_ccg(seed, 3, [("linf", 3), ("l2", 2)], n_con).Z
    rng = np.random.default_rng(seed)
    h = rng.standard_normal(3)
    lo, hi = -Z.support(-h), Z.support(h)
    H = HalfSpace(h, lo + 0.4 * (hi - lo))
    cut = H.cut(Z)
    assert cut.n_generators == Z.n_generators + 1
    for direction in [h, -h, *directions(3, 5, seed)]:
        assert_close(cut.support(direction), _cvxpy_max(Z, direction, H))


def test_halfspace_margin_decides_containment_from_both_sides() -> None:
    """margin ≥ 0 iff β ≥ h_Z(h) (cvxpy), to within the bound's slack; a contained set is
    returned by ``cut`` unchanged."""
    Z = make_ccg(4, 3, [("l2", 3), ("linf", 2)], 1).Z
    h = np.array([0.3, -1.0, 0.5])
    top = _cvxpy_max(Z, h)
    assert HalfSpace(h, top + 1e-5).margin(Z) > 0
    assert HalfSpace(h, top + 1e-5).cut(Z) is Z
    assert HalfSpace(h, top - 1e-5).margin(Z) < 0
    assert HalfSpace(h, top - 1e-5).margin(Z) == pytest.approx(-1e-5, abs=1e-6)


def test_halfspace_bound_is_above_the_support_of_a_constrained_set() -> None:
    """The certified upper bound sits above every sampled point and the cvxpy maximum."""
    Z = make_ccg(5, 3, [("linf", 4), ("l2", 2)], 2).Z
    h = np.array([1.0, 2.0, -0.5])
    upper, exact = HalfSpace(h, 0.0).upper(Z), _cvxpy_max(Z, h)
    assert upper >= exact - 1e-9
    assert upper >= float((Z.sample(200, 0) @ h).max())
    assert upper <= exact + 2e-7 * max(1.0, abs(exact))


def test_halfspace_refusals() -> None:
    box = CCG.box([1.0, 1.0])
    with pytest.raises(ValueError, match="misses the set"):
        HalfSpace([1.0, 0.0], -2.0).cut(box)
    with pytest.raises(ValueError, match="non-zero normal"):
        HalfSpace([0.0, 0.0], 1.0)
    with pytest.raises(ValueError, match="finite offset"):
        HalfSpace([1.0, 0.0], np.inf)
    with pytest.raises(ValueError, match="R\\^3 against a set in R\\^2"):
        HalfSpace([1.0, 0.0, 0.0], 0.0).cut(box)


def test_inconsistent_equalities_are_empty_without_a_solver() -> None:
    """A ξ = b with b outside the range of A (least-squares residual 0.56, numpy) is empty:
    depth inf and is_empty, where Clarabel alone stops at its iteration limit (the merge of
    a drawn set down to one generator that a hypothesis run found)."""
    A = np.array([[1.50844656], [1.4318436]])
    b = np.array([0.4120771, -0.38361197])
    xi, *_ = np.linalg.lstsq(A, b, rcond=None)
    assert np.linalg.norm(A @ xi - b) > 0.5
    Z = CCG(np.array([[1.0], [2.0]]), np.zeros(2), A, b)
    assert Z.depth()[0] == np.inf and Z.is_empty()
    consistent = CCG(np.array([[1.0], [2.0]]), np.zeros(2), A, A @ np.array([0.5]))
    assert consistent.depth()[0] == pytest.approx(0.5, abs=1e-7) and not consistent.is_empty()


def test_as_box_reads_a_box_and_refuses_other_forms() -> None:
    """``as_box`` gives (c, h) of a box written as one, matching its interval hull from support
    functions, and None for a ball, a rotated box and a constrained set."""
    box = CCG.box([0.3, 0.0, 2.0], center=[1.0, -2.0, 0.5])
    c, h = box.as_box()
    lo, hi = box.interval_hull()
    assert np.allclose(c - h, lo) and np.allclose(c + h, hi)
    R = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    assert CCG.box([1.0, 2.0]).affine_map(R).as_box() is None
    assert CCG.ball(1.0, 2).as_box() is None
    assert CCG.box([1.0, 1.0]).intersect(CCG.box([0.5, 2.0]), np.eye(2)).as_box() is None
