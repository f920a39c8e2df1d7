"""Backward reachable sequences X_0 … X_J from a terminal set (thesis §4.2.3, §4.4).

``nominal_sequence``
    Algorithm 2: X_j = (A⁻¹X_{j−1} ⊕ (−A⁻¹B)U) ∩ X.  Every x ∈ X_j has a
    u ∈ U with A x + B u ∈ X_{j−1}, *without* disturbance.  ``thesis=True``
    keeps the thesis' construction untouched (so its generator counts
    reproduce); otherwise only the factors of X that the set may leave are
    intersected (an exact reduction, see :func:`intersect_admissible`).
``robust_sequence``
    S_j = X ∩ A⁻¹(Ŝ_{j−1} ⊕ (−B)U) with Ŝ_{j−1} ⊆ S_{j−1} ⊖ D_ε an inner
    Pontryagin difference (:func:`pontryagin_inner`), D_ε = D ⊕ ε·B∞ absorbing
    solver error, optionally cut by half-spaces (the thrust floor).  Every
    x ∈ S_j has a u ∈ U with A x + B u + d ∈ S_{j−1} for every d ∈ D: the
    guarantee holds under disturbance.  Each approximation is an inner one, so
    the guarantee is never overstated.

Also Algorithm 3 (:func:`shrink_thesis`) and Algorithm 4 (:func:`with_obstacle`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ccgmpc.sets import CCG, HalfSpace
from ccgmpc.sets.norms import box_extent, norm_blocks

SHRINK_MARGIN = 1e-7
"""μ: the Γ program of :func:`pontryagin_inner` asks for every shrink ≤ 1 − μ (its
feasibility tolerance is ~1e-9), so a shrink filled to the limit stays below 1."""


class GeneratorCapError(ValueError):
    """``max_generators`` is below the generators of the ℓ2 blocks of a tightened set."""


@dataclass(frozen=True, eq=False)
class PontryaginStep:
    """Ŝ = S ⊖ D approximated from inside by scaling ξ (see :func:`pontryagin_inner`)."""

    set: CCG
    max_shrink: float
    residual: float


def _inverse(A: np.ndarray) -> np.ndarray:
    cond = np.linalg.cond(A)
    if not np.isfinite(cond) or cond > 1e12:
        raise ValueError(f"A is singular (condition number {cond:.2e}); backward sets need A⁻¹")
    return np.linalg.inv(A)


def backward_step(Z: CCG, A_inv: np.ndarray, B: np.ndarray, U: CCG) -> CCG:
    """A⁻¹Z ⊕ (−A⁻¹B)U: the states from which some u ∈ U reaches Z (eq. 4.18)."""
    return Z.affine_map(A_inv) + U.affine_map(-A_inv @ B)


def nominal_sequence(
    A: np.ndarray, B: np.ndarray, X: CCG, U: CCG, terminal: CCG, steps: int, thesis: bool = True
) -> tuple[CCG, ...]:
    """Algorithm 2 from ``terminal`` for ``steps`` steps; X_0 is the terminal set."""
    A_inv = _inverse(A)
    seq = [terminal]
    for _ in range(steps):
        pre = backward_step(seq[-1], A_inv, B, U)
        seq.append(pre.intersect(X) if thesis else intersect_admissible(pre, X).reduce())
    return tuple(seq)


def intersect_admissible(Z: CCG, X: CCG) -> CCG:
    """Z ∩ X, intersecting only the factors of X that Z is not proven to satisfy.

    X is a product of boxes and balls, X = ∩_b {x : ‖M_b(x − c)‖ ≤ 1}.  A box
    coordinate is skipped when exact support functions show Z inside it; a ball
    when the interval-hull vertex bound (an upper bound on the norm) does.  The
    result equals Z ∩ X exactly, with fewer generators and rows.
    """
    out = Z
    for kind, M, c in norm_blocks(X):
        if kind == "linf":
            rows = box_extent(Z, M, c) > 1.0
            if rows.any():
                out = out.intersect(CCG.box(np.ones(rows.sum()), M[rows] @ c), R=M[rows])
        elif _box_norm_bound(Z, M, c) > 1.0:
            out = _intersect_ball(out, M, c)
    return out


def _intersect_ball(Z: CCG, M: np.ndarray, c: np.ndarray) -> CCG:
    """{x ∈ Z : ‖M(x − c)‖₂ ≤ 1} as Z ∩_M (M c + B₂)."""
    return Z.intersect(CCG.ball(1.0, M.shape[0], M @ c), R=M)


def _box_norm_bound(Z: CCG, M: np.ndarray, c: np.ndarray) -> float:
    """max ‖M(x − c)‖₂ over the vertices of the interval hull of M(Z − c) (an upper bound)."""
    lo, hi = Z.affine_map(M, -M @ c).interval_hull()
    return float(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi))))


def pontryagin_inner(S: CCG, D: CCG, margin: float = 0.0) -> PontryaginStep:
    """An inner approximation of S ⊖ (D ⊕ ε B∞), ε = ``margin``, with the generator count of S.

    Find Γ with G Γ = G_D and A Γ = 0 (docs/design.md, "Robust backward step").
    For ‖θ‖∞ ≤ 1 the point x + G_D θ = G(ξ + Γθ) + c keeps A(ξ + Γθ) = b, so
    x + d ∈ S whenever ξ + Γθ stays in the blocks.  Scaling ℓ∞ coordinate i by
    1 − r_i, r_i = Σ_k |Γ_ik|, and ℓ2 block β by 1 − s_β, s_β = Σ_k ‖Γ_βk‖₂,
    guarantees it.  Γ for D
    minimises the generator-length-weighted shrink (a small conic program) and
    is then corrected to satisfy the equations to machine precision; the ε box
    uses the least-norm Γ_ε, and the shrinks add (Γ = [Γ_D, Γ_ε]).  The program
    asks for shrinks ≤ 1 − μ (μ = ``SHRINK_MARGIN``, a hundred times its
    feasibility tolerance), so a shrink it fills to the limit cannot come out
    above 1 by solver error; the result is then checked against 1 exactly, and
    a shrink above 1 refuses D.  Factors
    below 10⁻⁶ are set to 0 and those generators dropped: setting ξ_i = 0 only
    shrinks the set, so the result stays inner, and the solver is spared
    columns of norm 10⁻¹⁰ that would spoil its scaling.
    """
    if D.n_constraints or np.any(D.c):
        raise ValueError("D must be a zonotope centred at the origin")
    M = np.vstack([S.G, S.A])
    pad = np.zeros((S.n_constraints, S.dim))
    T_eps = np.vstack([margin * np.eye(S.dim), pad])
    Gamma_eps = np.linalg.lstsq(M, T_eps, rcond=None)[0]
    room = 1.0 - _block_shrink(S, Gamma_eps)
    T_D = np.vstack([D.G, pad[:, : D.n_generators]])
    Gamma_D = _choose_gamma(S, M, T_D, room - SHRINK_MARGIN)
    Gamma_D = Gamma_D + np.linalg.lstsq(M, T_D - M @ Gamma_D, rcond=None)[0]
    Gamma, T = np.hstack([Gamma_D, Gamma_eps]), np.hstack([T_D, T_eps])
    residual = float(np.abs(M @ Gamma - T).max(initial=0.0))
    shrink = _block_shrink(S, Gamma)
    if shrink.max(initial=0.0) > 1.0:
        raise ValueError(
            f"D does not fit inside S: a generator would shrink by {shrink.max():.3f} > 1"
        )
    factors = np.clip(1.0 - shrink, 0.0, 1.0)
    factors[factors < 1e-6] = 0.0
    scaled = S.scale_generators(factors).reduce()
    return PontryaginStep(scaled, float(shrink.max(initial=0.0)), residual)


def _block_shrink(S: CCG, Gamma: np.ndarray) -> np.ndarray:
    """Per-coordinate shrink: r_i for ℓ∞ coordinates, s_β repeated over ℓ2 block β."""
    shrink = np.empty(S.n_generators)
    for kind, sl in S.blocks():
        if kind == "linf":
            shrink[sl] = np.abs(Gamma[sl]).sum(axis=1)
        else:
            shrink[sl] = np.linalg.norm(Gamma[sl], axis=0).sum()
    return shrink


def _choose_gamma(S: CCG, M: np.ndarray, T: np.ndarray, room: np.ndarray) -> np.ndarray:
    """Γ minimising Σ ‖g_i‖ r_i + Σ ‖G_β‖ s_β s.t. M Γ = T and each shrink ≤ ``room``."""
    if T.shape[1] == 0:
        return np.zeros((S.n_generators, 0))
    import cvxpy as cp

    Gamma = cp.Variable((S.n_generators, T.shape[1]))
    weights = np.linalg.norm(S.G, axis=0) + 1e-9
    cost, limits = [], []
    for kind, sl in S.blocks():
        if kind == "linf":
            r = cp.sum(cp.abs(Gamma[sl]), axis=1)
            cost.append(weights[sl] @ r)
            limits.append(r <= room[sl])
        else:
            s = cp.sum(cp.norm(Gamma[sl], 2, axis=0))
            cost.append(np.linalg.norm(S.G[:, sl], 2) * s)
            limits.append(s <= room[sl.start])
    problem = cp.Problem(cp.Minimize(cp.sum(cp.hstack(cost))), [M @ Gamma == T, *limits])
    problem.solve(solver=cp.CLARABEL)
    if Gamma.value is None or problem.status not in ("optimal", "optimal_inaccurate"):
        raise ValueError(f"D does not fit inside S (Pontryagin step {problem.status})")
    return np.asarray(Gamma.value)


@dataclass(frozen=True, eq=False)
class RobustSequence:
    """S_0 … S_J and the tightened sets Ŝ_0 … Ŝ_{J−1} with their shrink statistics."""

    sets: tuple[CCG, ...]
    tightened: tuple[CCG, ...]
    max_shrink: tuple[float, ...]
    residual: float


def robust_sequence(
    A: np.ndarray,
    B: np.ndarray,
    X: CCG,
    U: CCG,
    D: CCG,
    terminal: CCG,
    steps: int,
    solver_margin: float = 1e-6,
    floors: Sequence[HalfSpace] = (),
    max_generators: int | None = None,
) -> RobustSequence:
    """S_j = X ∩ H_1 ∩ … ∩ H_f ∩ (A⁻¹ Ŝ_{j−1} ⊕ (−A⁻¹B)U), Ŝ_{j−1} ⊆ S_{j−1} ⊖ (D ⊕ ε B∞).

    ε = ``solver_margin``; H_i are the half-spaces ``floors`` (the thrust floor of
    :func:`ccgmpc.design.thrust.thrust_floor`), cut exactly by :meth:`HalfSpace.cut`.
    With ``max_generators``, Ŝ_{j−1} is the inner order reduction
    :meth:`~ccgmpc.sets.CCG.merge_generators` of the Pontryagin step's set, and the
    recursion continues from it.
    A smaller Ŝ_{j−1} or S_j keeps the step's proof: each state of S_j still has a
    u ∈ U with A x + B u + d ∈ S_{j−1} for every d ∈ D.
    """
    A_inv = _inverse(A)
    sets, tight, shrink, residual = [terminal], [], [], 0.0
    for j in range(steps):
        step = pontryagin_inner(sets[-1], D, solver_margin)
        inner = step.set if max_generators is None else _capped(step.set, max_generators, j)
        tight.append(inner)
        shrink.append(step.max_shrink)
        residual = max(residual, step.residual)
        S = intersect_admissible(backward_step(inner, A_inv, B, U), X)
        for H in floors:
            S = H.cut(S)
        sets.append(S.reduce())
    return RobustSequence(tuple(sets), tuple(tight), tuple(shrink), residual)


def _capped(S: CCG, max_generators: int, j: int) -> CCG:
    """S.merge_generators(max_generators), or GeneratorCapError naming the count it needs."""
    balls = sum(dim for kind, dim in S.cones if kind == "l2")
    if balls > max_generators:
        raise GeneratorCapError(
            f"the ℓ2 blocks of Ŝ_{j} alone hold {balls} generators, more than "
            f"max_generators = {max_generators}"
        )
    return S.merge_generators(max_generators)


def shrink_thesis(Z: CCG, groups: Mapping[str, Sequence[int]], e_max: float = 1e-6) -> CCG:
    """Algorithm 3: scale the rows of G by 1 − ε/d(i) against solver error.

    ε is the largest half-width of the box around G·E, E the ``e_max`` box in ξ
    (lines 2–4); d(i) = ‖G_group‖∞ for the row group of i (eq. 4.20).  The result
    is (G', c, A, b) with G'_ij = G_ij(1 − ε/d(i)) (eq. 4.21).  Scaling rows about
    c is an inner approximation only when c ∈ Z and the scaling is uniform;
    the thesis uses it to pick start states, and so does ccgmpc.
    """
    eps = float(np.abs(Z.G).sum(axis=1).max() * e_max)
    factor = np.ones(Z.dim)
    for rows in groups.values():
        idx = np.asarray(rows, dtype=int)
        d = float(np.abs(Z.G[idx]).sum(axis=1).max())
        if d > 0:
            factor[idx] = 1.0 - eps / d
    return CCG(Z.G * factor[:, None], Z.c, Z.A, Z.b, Z.cones)


def with_obstacle(
    sequence: Sequence[CCG],
    k: int,
    obstacle: CCG,
    A: np.ndarray,
    B: np.ndarray,
    U: CCG,
) -> tuple[CCG, ...]:
    """Algorithm 4: O_k = X_k ∩ 𝕆, then O_i = (A O_{i+1} ⊕ B U) ∩ X_i for i < k.

    Sets with index above k are kept (thesis lines 3–4).  This is the thesis'
    construction: states of X_{k+1} need not reach O_k, which is why the thesis
    saw infeasible runs from the boundary.
    """
    if not 0 <= k < len(sequence):
        raise ValueError(f"obstacle index k must be in [0, {len(sequence) - 1}], got {k}")
    out = list(sequence)
    out[k] = sequence[k].intersect(obstacle)
    for i in range(k - 1, -1, -1):
        out[i] = (out[i + 1].affine_map(A) + U.affine_map(B)).intersect(sequence[i])
    return tuple(out)
