"""The compact form: a compiled problem turned into an exactly equivalent smaller one.

A compiled problem (:mod:`ccgmpc.offline.compile`) solves for z = (u(0..N−1),
x(0..N), w), w the auxiliary variables (generator vectors of the stage sets,
cvxpy's own), with the rows x(0) = x̂ and x(i+1) = A x(i) + B u(i).  The
compact problem solves for a vector y and recovers z = T y + t₀ + T_x x̂
(``ConicProblem.lift``), in three exact steps:

1. **Condensing and input scaling.**  y = (v(0..N−1), x(1), w) with
   u(i) = c_U + G_U v(i) (U = {c_U + G_U ξ : ‖ξ‖ ≤ 1} with G_U square: the
   inputs live on the unit ball), x(0) = x̂ and, for i ≥ 2,
   x(i) = A^{i−1} x(1) + Σ_{j=1}^{i−1} A^{i−1−j} B u(j).  The rows x(0) = x̂
   and x(i+1) = A x(i) + B u(i), i ≥ 1, become 0 = 0 and are dropped; only
   x(1) = A x̂ + B u(0) keeps x̂.  Exactness: the dropped rows have rank N·n_x
   (checked), and the parametrisation is injective with N·n_x fewer degrees of
   freedom, so its range *is* their solution set.  x(0)'s cost x̂ᵀQx̂ is
   constant and dropped; the build checks that no cost term couples x(0) with y,
   so q stays independent of x̂.
2. **Stage-set substitution.**  If some equality rows free of x̂ read
   M x(1) = (terms in other variables) + const with M invertible (x(1) ∈ S
   written with S's generators, the robust constraint x(1) ∈ Ŝ), x(1) is
   replaced by their solution and those rows dropped.
3. **Implied rows.**  A non-negative row aᵀx(i) ≤ β on a single state at a
   stage i ≥ s, where x(s) ∈ S is a stage set, is removed when
   h_{R_i}(a) ≤ β for R_i = A^{i−s} S ⊕ ⊕_{j=s}^{i−1} A^{i−1−j} B U, the
   states reachable from S with inputs in U.  R_i contains every x(i) the
   remaining constraints allow, for every x̂, so the row is implied
   (support-function additivity over Minkowski sums; h_S is the sound upper
   bound of :meth:`CCG._support_upper`, h_U is closed form).  At i = s this is
   x(s) ∈ S ⊆ {aᵀx ≤ β} (Ŝ ⊆ X in robust mode).  Each removal is recorded in
   a certificate claim with its margin β − h_{R_i}(a).

Finally the objective is divided by the largest diagonal entry of its
Hessian in v, so the inputs' curvature is O(1) — the scaling never shrinks R
(the conditioning is reported by :func:`conditioning`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ccgmpc.data.certificate import Claim
from ccgmpc.data.conic import ConeRows, ConicProblem
from ccgmpc.sets import CCG

ZERO_TOL = 1e-12
"""Relative size below which a substituted row counts as 0 = 0."""
PRUNE_TOL = 1e-14
"""Entries of a substituted row below this fraction of its largest entry are dropped."""

StageSet = tuple[int, CCG]


class CompactError(ValueError):
    """The compiled problem does not have the structure the compact form relies on."""


@dataclass(frozen=True)
class Removal:
    """Removed original rows ``rows`` on x(stage), implied with ``margin``.

    ``kind`` is ``"box"`` (one row aᵀx ≤ β; margin β − h_{R_i}(a)) or ``"ball"``
    (a second-order block ‖M x − m‖ ≤ 1; margin 1 − ‖w‖₂, w_k the largest
    |M_k x − m_k| over R_i from two support functions, so ‖w‖₂ bounds ‖M x − m‖₂).
    """

    rows: tuple[int, ...]
    stage: int
    margin: float
    kind: str


@dataclass(frozen=True)
class CompactResult:
    """The compact problem, the rows removed as implied and its certificate claim."""

    problem: ConicProblem
    removals: tuple[Removal, ...]
    claim: Claim | None


@dataclass(frozen=True)
class _Affine:
    """z = T y + t₀ + T_x x̂, with T sparse."""

    T: sp.csc_matrix
    t0: np.ndarray
    Tx: np.ndarray

    def then(self, inner: _Affine) -> _Affine:
        """The map y' ↦ z of y = inner(y', x̂) composed with self."""
        return _Affine(
            sp.csc_matrix(self.T @ inner.T),
            self.T @ inner.t0 + self.t0,
            self.T @ inner.Tx + self.Tx,
        )


def input_scaling(U: CCG) -> tuple[np.ndarray, np.ndarray]:
    """(G_U, c_U) with U = {c_U + G_U ξ : ‖ξ‖ ≤ 1} when U is one unconstrained block
    with square invertible G; the identity and 0 otherwise (no scaling)."""
    if (
        U.is_unconstrained
        and len(U.cones) == 1
        and U.G.shape[0] == U.G.shape[1]
        and np.linalg.matrix_rank(U.G) == U.dim
    ):
        return U.G.copy(), U.c.copy()
    return np.eye(U.dim), np.zeros(U.dim)


def compact(
    problem: ConicProblem,
    A: np.ndarray,
    B: np.ndarray,
    U: CCG,
    stage_sets: Sequence[StageSet] = (),
) -> CompactResult:
    """The compact form of ``problem`` (module docstring, steps 1–3).

    ``A, B`` are the model of the compiled rows, ``U`` the input set and
    ``stage_sets`` the (stage, set) pairs the problem constrains; raises
    :class:`CompactError` when the rows do not match that structure.
    """
    if problem.is_compact:
        raise CompactError(f"problem {problem.index} is already compact")
    n_x, n_u = problem.n_x, problem.n_u
    N = (problem.u_slice[1] - problem.u_slice[0]) // n_u
    if problem.x_slice[1] - problem.x_slice[0] != (N + 1) * n_x or N < 1:
        raise CompactError("u_slice and x_slice do not describe N inputs and N + 1 states")
    G_U, c_U = input_scaling(U)
    step1 = _condensing(problem, A, B, G_U, c_U, N)
    P_full = _full_symmetric(problem.P)
    rows = _substitute(problem, step1)
    _check_dropped_rank(problem, rows, step1, N * n_x)
    affine = _eliminate(problem, step1, rows, P_full, n_x, N)
    rows = _substitute(problem, affine)
    removals = _implied_rows(problem, A, B, U, stage_sets, N)
    keep = np.setdiff1d(rows.keep, [r for rem in removals for r in rem.rows])
    return CompactResult(
        _assemble(problem, affine, P_full, keep, N, n_u),
        removals,
        _claim(problem.index, removals, stage_sets),
    )


# ---------------------------------------------------------------------- step 1
def _condensing(
    p: ConicProblem, A: np.ndarray, B: np.ndarray, G_U: np.ndarray, c_U: np.ndarray, N: int
) -> _Affine:
    """The parametrisation of step 1: y = (v(0..N−1), x(1), w)."""
    n, n_x, n_u = p.n_variables, p.n_x, p.n_u
    u0, x0 = p.u_slice[0], p.x_slice[0]
    structural = np.zeros(n, dtype=bool)
    structural[p.u_slice[0] : p.u_slice[1]] = True
    structural[p.x_slice[0] : p.x_slice[1]] = True
    others = np.flatnonzero(~structural)
    n_y = N * n_u + n_x + others.size
    T = np.zeros((n, n_y))
    t0 = np.zeros(n)
    Tx = np.zeros((n, n_x))
    col_x1 = N * n_u
    for i in range(N):
        T[u0 + i * n_u : u0 + (i + 1) * n_u, i * n_u : (i + 1) * n_u] = G_U
        t0[u0 + i * n_u : u0 + (i + 1) * n_u] = c_U
    Tx[x0 : x0 + n_x] = np.eye(n_x)
    # x(i) = Φ_i x(1) + Σ_j Γ_ij v(j) + γ_i for i ≥ 1
    Phi, Gam, gam = np.eye(n_x), np.zeros((n_x, N * n_u)), np.zeros(n_x)
    for i in range(1, N + 1):
        rows = slice(x0 + i * n_x, x0 + (i + 1) * n_x)
        T[rows, col_x1 : col_x1 + n_x] = Phi
        T[rows, : N * n_u] = Gam
        t0[rows] = gam
        Gam = A @ Gam
        Gam[:, i * n_u : (i + 1) * n_u] += B @ G_U if i < N else 0.0
        Phi, gam = A @ Phi, A @ gam + (B @ c_U if i < N else 0.0)
    T[others, col_x1 + n_x + np.arange(others.size)] = 1.0
    return _Affine(sp.csc_matrix(T), t0, Tx)


@dataclass(frozen=True)
class _Rows:
    """The substituted rows A T, b₀ − A t₀, B_x − A T_x and the indices of the rows kept."""

    A: sp.csr_matrix
    b0: np.ndarray
    Bx: np.ndarray
    keep: np.ndarray


def _substitute(p: ConicProblem, affine: _Affine) -> _Rows:
    """Rows after z = T y + t₀ + T_x x̂; zero-cone rows that read 0 = 0 are not kept,
    nor non-negative rows that read 0 ≤ β with β ≥ 0."""
    A = sp.csr_matrix(p.A @ affine.T)
    b0 = p.b0 - p.A @ affine.t0
    Bx = p.Bx - p.A @ affine.Tx
    scale = max(float(np.abs(p.A).max()), 1.0)
    tol = ZERO_TOL * scale
    row_max = np.abs(A).max(axis=1).toarray().ravel()
    trivial = (row_max <= tol) & (np.abs(Bx).max(axis=1, initial=0.0) <= tol)
    kinds = ConeRows.of(p.cones).kinds
    drop = trivial & (
        ((kinds == "zero") & (np.abs(b0) <= tol)) | ((kinds == "nonneg") & (b0 >= 0.0))
    )
    if (trivial & ~drop & (kinds != "soc")).any():
        raise CompactError(f"problem {p.index}: a substituted row reads 0 = c ≠ 0 (infeasible)")
    return _Rows(A, b0, Bx, np.flatnonzero(~drop))


def _check_dropped_rank(p: ConicProblem, rows: _Rows, affine: _Affine, expected: int) -> None:
    """The dropped rows must have rank N·n_x, the freedom the parametrisation removes
    (module docstring, exactness of step 1)."""
    dropped = np.setdiff1d(np.arange(p.n_rows), rows.keep)
    n_free = affine.T.shape[0] - affine.T.shape[1]
    if dropped.size < expected or n_free != expected:
        raise CompactError(
            f"problem {p.index}: {dropped.size} rows became 0 = 0, expected {expected} "
            "(the rows are not x(0) = x̂ and the model's dynamics)"
        )
    rank = np.linalg.matrix_rank(p.A[dropped].toarray())
    if rank != expected:
        raise CompactError(f"problem {p.index}: dropped rows have rank {rank}, not {expected}")


# ---------------------------------------------------------------------- step 2
def _eliminate(
    p: ConicProblem, step1: _Affine, rows: _Rows, P_full: sp.csc_matrix, n_x: int, N: int
) -> _Affine:
    """Step 2: Gaussian elimination through equality rows.

    *Fixed variables*: an equality row with one variable y_j, whose cost has no
    cross term, fixes y_j = b_r(x̂)/A_rj (cvxpy's copy of x(0) in x(0)ᵀQx(0));
    its cost is then constant and dropped.  *Defined variables*: a variable is
    eligible when it is x(1) or appears in no cone row besides equalities
    (cvxpy's copies of x(i) and u(i)); while some equality row r with B_x[r] = 0
    has an eligible variable, the largest such |A_rj| is the pivot and
    y_j = (b₀[r] − Σ_{k≠j} A_rk y_k)/A_rj is substituted.  Either way row r
    then reads 0 = 0, each substitution is an exact reformulation, and q stays
    independent of x̂ (no cross term, or B_x[r] = 0).
    """
    kinds = ConeRows.of(p.cones).kinds
    A = rows.A.toarray()
    b0, Bx = rows.b0.copy(), rows.Bx.copy()
    alive = np.zeros(p.n_rows, dtype=bool)
    alive[rows.keep] = True
    n_y = A.shape[1]
    H = (step1.T.T @ P_full @ step1.T).toarray()
    tol = ZERO_TOL * max(float(np.abs(A).max()), 1.0)
    S, s0, Sx = np.eye(n_y), np.zeros(n_y), np.zeros((n_y, n_x))
    eligible = ~np.abs(A[alive & (kinds != "zero")]).any(axis=0)
    eligible[N * p.n_u : N * p.n_u + n_x] = True
    while True:
        zero_rows = np.flatnonzero(alive & (kinds == "zero"))
        nnz = (np.abs(A[zero_rows]) > tol).sum(axis=1)
        off_diag = np.abs(H - np.diag(np.diag(H))).max(axis=0, initial=0.0)
        fixed = [
            r
            for r, n in zip(zero_rows, nnz, strict=True)
            if n == 1 and off_diag[int(np.argmax(np.abs(A[r])))] <= tol
        ]
        param_free = zero_rows[np.abs(Bx[zero_rows]).max(axis=1, initial=0.0) <= tol]
        pivots = [
            (float(np.abs(A[r, eligible]).max()), int(r))
            for r in param_free
            if eligible.any() and np.abs(A[r, eligible]).max() > tol
        ]
        if fixed:
            r = int(fixed[0])
            j = int(np.argmax(np.abs(A[r])))
        elif pivots:
            r = max(pivots)[1]
            j = int(np.flatnonzero(eligible)[np.argmax(np.abs(A[r, eligible]))])
        else:
            break
        o = np.delete(np.arange(A.shape[1]), j)
        # y_j = (b₀[r] + B_x[r] x̂ − A[r, o] y_o)/A[r, j], as rank-one updates
        g = -A[r, o] / A[r, j]
        e, ex = b0[r] / A[r, j], Bx[r] / A[r, j]
        col = A[:, j].copy()
        b0 = b0 - col * e
        Bx = Bx - np.outer(col, ex)
        A = A[:, o] + np.outer(col, g)
        Hjo = H[j, o]
        H = H[np.ix_(o, o)] + np.outer(Hjo, g) + np.outer(g, Hjo) + H[j, j] * np.outer(g, g)
        Sj = S[:, j].copy()
        s0, Sx = s0 + Sj * e, Sx + np.outer(Sj, ex)
        S = S[:, o] + np.outer(Sj, g)
        eligible = eligible[o]
        alive[r] = False
    return step1.then(_Affine(sp.csc_matrix(S), s0, Sx))


# ---------------------------------------------------------------------- step 3
def _implied_rows(
    p: ConicProblem,
    A: np.ndarray,
    B: np.ndarray,
    U: CCG,
    stage_sets: Sequence[StageSet],
    N: int,
) -> tuple[Removal, ...]:
    """Single-state box rows and ball blocks implied by the earliest stage set (step 3)."""
    if not stage_sets:
        return ()
    s, S = min(stage_sets, key=lambda st: st[0])
    powers = [np.linalg.matrix_power(A, k) for k in range(N + 1)]
    out: list[Removal] = []
    boxes = [c for c in _state_rows(p, s) if c[0] == "box"]
    if boxes:
        # row r reads aᵀx(i) ≤ b₀[r]; h_{R_i}(a) = h_S((A^{i−s})ᵀa) + Σ_j h_U((A^{i−1−j}B)ᵀa)
        h = np.asarray(S._support_upper(np.array([powers[i - s].T @ M[0] for _, _, i, M in boxes])))
        for k, (_, rows, i, M) in enumerate(boxes):
            a = M[0]
            hk = float(h[k])
            if i > s:
                L = np.array([(powers[i - 1 - j] @ B).T @ a for j in range(s, i)])
                hk += float(np.sum(U._support_upper(L)))
            margin = float(p.b0[rows[0]]) - hk
            if np.isfinite(margin) and margin >= 0.0:
                out.append(Removal(rows, i, margin, "box"))
    for _, rows, i, M in (c for c in _state_rows(p, s) if c[0] == "ball"):
        # max_{x∈R_i} ‖M x − m‖₂ ≤ ‖(max_{x∈R_i} |M_k x − m_k|)_k‖₂, each entry by two
        # support functions of R_i (decomposed as for the box rows)
        m = p.b0[list(rows[1:])]
        L = np.vstack([M, -M])
        h = np.asarray(S._support_upper(L @ powers[i - s]))
        for j in range(s, i):
            h = h + np.asarray(U._support_upper(L @ powers[i - 1 - j] @ B))
        widest = np.maximum(h[: len(M)] - m, h[len(M) :] + m)
        margin = 1.0 - float(np.linalg.norm(widest))
        if np.isfinite(margin) and margin >= 0.0:
            out.append(Removal(rows, i, margin, "ball"))
    return tuple(out)


def _state_rows(p: ConicProblem, s: int) -> list[tuple[str, tuple[int, ...], int, np.ndarray]]:
    """Candidate rows on a single state x(i), i ≥ s, free of x̂: ("box", (r,), i, aᵀ) for a
    non-negative row aᵀx(i) ≤ b₀[r], ("ball", rows, i, M) for a second-order block with
    constant head 1 and tail b₀ − M x(i)."""
    n_x, x0, x1 = p.n_x, p.x_slice[0], p.x_slice[1]
    Acsr = p.A.tocsr()

    def stage_matrix(rows: np.ndarray) -> tuple[int, np.ndarray] | None:
        cols = np.unique(Acsr[rows].indices)
        if cols.size == 0 or cols.min() < x0 or cols.max() >= x1 or np.abs(p.Bx[rows]).any():
            return None
        stage = (cols - x0) // n_x
        if np.ptp(stage) or stage[0] < s:
            return None
        i = int(stage[0])
        return i, Acsr[rows][:, x0 + i * n_x : x0 + (i + 1) * n_x].toarray()

    out: list[tuple[str, tuple[int, ...], int, np.ndarray]] = []
    start = 0
    for kind, dim in p.cones:
        if kind == "nonneg":
            for r in range(start, start + dim):
                found = stage_matrix(np.array([r]))
                if found is not None:
                    out.append(("box", (r,), found[0], found[1]))
        elif kind == "soc" and Acsr[start].nnz == 0 and p.b0[start] == 1.0 and dim > 1:
            tail = np.arange(start + 1, start + dim)
            found = stage_matrix(tail)
            if found is not None and not np.abs(p.Bx[start]).any():
                out.append(("ball", tuple(range(start, start + dim)), found[0], found[1]))
        start += dim
    return out


def _claim(index: int, removals: Sequence[Removal], stage_sets: Sequence[StageSet]) -> Claim | None:
    """One claim per problem listing every removed row with its margin."""
    if not removals:
        return None
    s = min(st for st, _ in stage_sets)
    stages = sorted({r.stage for r in removals})
    tightest = min(removals, key=lambda r: r.margin)
    per_stage = ", ".join(
        f"x({st}): {sum(len(r.rows) for r in removals if r.stage == st)} rows" for st in stages
    )
    detail = (
        f"{per_stage}; tightest: {tightest.kind} rows {tightest.rows[0]}..{tightest.rows[-1]} "
        f"on x({tightest.stage}), margin {tightest.margin:.3e}"
    )
    return Claim.from_margin(
        f"compact_implied_rows_{index}",
        f"problem {index}: {len(removals)} state constraints at stages {stages} are implied by "
        f"x({s}) in its stage set and u in U, and were removed",
        "reachable set R_i = A^(i-s) S + sum_j A^(i-1-j) B U: exact support functions "
        "(sound upper bounds) for box rows, the interval hull of M R_i for ball blocks",
        min(r.margin for r in removals),
        detail,
    )


# ---------------------------------------------------------------------- assembly
def _assemble(
    p: ConicProblem, affine: _Affine, P_full: sp.csc_matrix, keep: np.ndarray, N: int, n_u: int
) -> ConicProblem:
    """The compact ConicProblem: kept rows of the substituted data, rescaled cost."""
    T = affine.T
    H = (T.T @ P_full @ T).toarray()
    coupling = T.T @ (P_full @ affine.Tx)
    if np.abs(coupling).max(initial=0.0) > ZERO_TOL * max(np.abs(H).max(initial=0.0), 1.0):
        raise CompactError(f"problem {p.index}: the cost couples x(0) with the other variables")
    q = T.T @ (P_full @ affine.t0 + p.q)
    diag_v = np.diag(H)[: N * n_u]
    scale = 1.0 / float(diag_v.max()) if diag_v.size and diag_v.max() > 0 else 1.0
    H, q = H * scale, q * scale
    A = sp.csr_matrix(p.A @ T)[keep]
    A = _pruned(A)
    b0 = (p.b0 - p.A @ affine.t0)[keep]
    Bx = (p.Bx - p.A @ affine.Tx)[keep]
    kinds = ConeRows.of(p.cones).kinds[keep]
    cones = _cones_of(p, keep)
    assert sum(d for _, d in cones) == kinds.size
    return ConicProblem(
        index=p.index,
        role=p.role,
        P=sp.csc_matrix(np.triu(_pruned_dense(H))),
        q=q,
        A=sp.csc_matrix(A),
        b0=b0,
        Bx=Bx,
        cones=cones,
        u_slice=p.u_slice,
        x_slice=p.x_slice,
        n_u=p.n_u,
        n_x=p.n_x,
        lift=sp.csc_matrix(T),
        lift_x=affine.Tx,
        lift_0=affine.t0,
    )


def _cones_of(p: ConicProblem, keep: np.ndarray) -> tuple[tuple[str, int], ...]:
    """The cone list restricted to the kept rows (second-order blocks are kept whole)."""
    kept = np.zeros(p.n_rows, dtype=bool)
    kept[keep] = True
    out: list[tuple[str, int]] = []
    start = 0
    for kind, dim in p.cones:
        n = int(kept[start : start + dim].sum())
        if kind == "soc" and n not in (0, dim):
            raise CompactError(f"problem {p.index}: a second-order block lost some rows")
        if n:
            out.append((kind, n))
        start += dim
    return tuple(out)  # type: ignore[return-value]


def conditioning(problem: ConicProblem) -> float:
    """cond of the objective's Hessian restricted to the inputs (v block or u block)."""
    n = problem.u_slice[1] - problem.u_slice[0]
    H = _full_symmetric(problem.P).toarray()
    if problem.is_compact:
        block = H[:n, :n]
    else:
        sl = slice(*problem.u_slice)
        block = H[sl, sl]
    return float(np.linalg.cond(block))


def _full_symmetric(P: sp.spmatrix) -> sp.csc_matrix:
    """P + Pᵀ − diag(P) from its upper triangle."""
    U = sp.triu(P, format="csc")
    return sp.csc_matrix(U + U.T - sp.diags(U.diagonal()))


def _pruned(M: sp.csr_matrix) -> sp.csr_matrix:
    M = sp.csr_matrix(M)
    for r in range(M.shape[0]):
        lo, hi = M.indptr[r], M.indptr[r + 1]
        if hi > lo:
            row = M.data[lo:hi]
            row[np.abs(row) < PRUNE_TOL * np.abs(row).max()] = 0.0
    M.eliminate_zeros()
    return M


def _pruned_dense(H: np.ndarray) -> np.ndarray:
    H = H.copy()
    H[np.abs(H) < PRUNE_TOL * max(np.abs(H).max(initial=0.0), 1e-300)] = 0.0
    return H
