"""Clarabel formulations of the CCG queries (no cvxpy: importable by the runtime).

Clarabel solves  min ½xᵀPx + qᵀx  s.t.  A x + s = b,  s ∈ K.  The unit blocks
of ξ become rows of A:  an ℓ∞ block gives ξ_i + s = 1 and −ξ_i + s = 1 with
s ≥ 0; an ℓ2 block of size d gives the second-order cone row (1, ξ_b).
"""

from __future__ import annotations

from collections.abc import Sequence

import clarabel
import numpy as np
import scipy.sparse as sp

from ccgmpc.sets.solver import clarabel_settings

SOLVED = (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)
INFEASIBLE = (clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible)
EMPTY_TOL = 1e-7
"""A set is empty when its depth (min over A ξ = b of the max block norm) exceeds 1 + EMPTY_TOL."""
INFLATE = 1e-6
"""Relative growth of the unit blocks in the fallback of :class:`SupportProblem`."""


def _block_rows(
    cones: Sequence[tuple[str, int]], n_xi: int, t_col: int | None
) -> tuple[list[sp.csc_matrix], list[np.ndarray], list[object]]:
    """Rows expressing ‖ξ_b‖ ≤ 1 (t_col None) or ‖ξ_b‖ ≤ t (t the column t_col)."""
    n_var = n_xi + (0 if t_col is None else 1)
    rows, rhs, cone_list = [], [], []
    linf = np.concatenate(
        [np.arange(start, start + d) for start, (k, d) in _starts(cones) if k == "linf"] or [[]]
    ).astype(int)
    if linf.size:
        sel = sp.csc_matrix(
            (np.ones(linf.size), (np.arange(linf.size), linf)), shape=(linf.size, n_var)
        )
        block = sp.vstack([sel, -sel])
        if t_col is None:
            rhs.append(np.ones(2 * linf.size))
        else:
            tcol = sp.csc_matrix(
                (
                    -np.ones(2 * linf.size),
                    (np.arange(2 * linf.size), np.full(2 * linf.size, t_col)),
                ),
                shape=(2 * linf.size, n_var),
            )
            block = block + tcol
            rhs.append(np.zeros(2 * linf.size))
        rows.append(block)
        cone_list.append(clarabel.NonnegativeConeT(2 * linf.size))
    for start, (kind, d) in _starts(cones):
        if kind != "l2":
            continue
        data = -np.ones(d)
        r = np.arange(1, d + 1)
        c = np.arange(start, start + d)
        head = np.zeros(d + 1)
        if t_col is None:
            head[0] = 1.0
        else:
            data, r, c = np.append(data, -1.0), np.append(r, 0), np.append(c, t_col)
        rows.append(sp.csc_matrix((data, (r, c)), shape=(d + 1, n_var)))
        rhs.append(head)
        cone_list.append(clarabel.SecondOrderConeT(d + 1))
    return rows, rhs, cone_list


def _starts(cones: Sequence[tuple[str, int]]) -> list[tuple[int, tuple[str, int]]]:
    out, start = [], 0
    for kind, d in cones:
        out.append((start, (kind, d)))
        start += d
    return out


class SupportProblem:
    """max gᵀξ s.t. A ξ = b, ξ ∈ C, reusing one solver across objectives (only q changes).

    Sets that are empty or non-empty by a hair (depth within ~1e-5 of 1) make the
    interior-point method stall (``NumericalError``/``MaxIterations``) or report
    infeasibility for some objectives only.  Whenever the solve is not ``Solved``,
    the depth t* = min {max_b ‖ξ_b‖ : A ξ = b} decides: t* > 1 + EMPTY_TOL reads
    as infeasible (as :meth:`CCG.is_empty` does); otherwise the program is solved
    again over blocks of radius ρ = max(t*, 1)(1 + INFLATE): the support of a
    slightly larger set, hence an upper bound (near a tangency of curved faces
    the excess can reach ~√INFLATE times the size of the set).  Support values
    are thus −∞ exactly for the sets that ``is_empty`` calls empty.
    """

    def __init__(self, A: np.ndarray, b: np.ndarray, cones: Sequence[tuple[str, int]]) -> None:
        n_xi = A.shape[1]
        rows, rhs, cone_list = _block_rows(cones, n_xi, None)
        self._A = sp.vstack([sp.csc_matrix(A), *rows]).tocsc()
        self._b = np.concatenate([b, *rhs])
        self._cones = [clarabel.ZeroConeT(A.shape[0]), *cone_list]
        self._P = sp.csc_matrix((n_xi, n_xi))
        self._n = n_xi
        self._n_eq = A.shape[0]
        self._data = (A, b, list(cones))
        self._solver: clarabel.DefaultSolver | None = None
        self._depth: float | None = None
        self._inflated: clarabel.DefaultSolver | None = None

    def maximise(self, g: np.ndarray) -> tuple[bool, np.ndarray]:
        """(feasible, ξ*) for max gᵀξ; ξ* is zeros when infeasible."""
        ok, xi, _ = self.maximise_with_bound(g)
        return ok, xi

    def maximise_with_bound(self, g: np.ndarray) -> tuple[bool, np.ndarray, float]:
        """(feasible, ξ*, u) for max gᵀξ, with u = max(gᵀξ*, dual objective) an upper
        bound on the optimum up to the dual residual (weak duality); u = −inf when
        infeasible.  Clarabel minimises −gᵀξ, so its dual objective d ≤ min and
        −d ≥ max."""
        g = np.asarray(g, dtype=float)
        q = -g
        if self._solver is None:
            self._solver = clarabel.DefaultSolver(
                self._P, q, self._A, self._b, self._cones, clarabel_settings()
            )
        else:
            self._solver.update(q=q)
        sol = self._solver.solve()
        if sol.status in SOLVED:
            xi = np.asarray(sol.x)
            return True, xi, max(float(g @ xi), -float(sol.obj_val_dual))
        return self._fallback(g, sol.status)

    def _fallback(self, g: np.ndarray, status: object) -> tuple[bool, np.ndarray, float]:
        if self._depth is None:
            self._depth = min_block_norm(*self._data)[0]
        if self._depth > 1.0 + EMPTY_TOL:
            return False, np.zeros(self._n), -np.inf
        rho = max(self._depth, 1.0) * (1.0 + INFLATE)
        if self._inflated is None:
            b = self._b.copy()
            b[self._n_eq :] *= rho
            self._inflated = clarabel.DefaultSolver(
                self._P, -g, self._A, b, self._cones, clarabel_settings()
            )
        else:
            self._inflated.update(q=-g)
        sol = self._inflated.solve()
        if sol.status in SOLVED:
            xi = np.asarray(sol.x)
            return True, xi, max(float(g @ xi), -float(sol.obj_val_dual))
        raise RuntimeError(f"Clarabel could not evaluate a support function: {status}")


class BlockNormProblem:
    """min t s.t. A ξ = b, ‖ξ_b‖ ≤ t for every block, built once for a fixed A.

    Only b changes between :meth:`minimise` calls (Clarabel ``update``), so a
    caller testing many points against one set pays the set-up once.
    """

    def __init__(self, A: np.ndarray, cones: Sequence[tuple[str, int]]) -> None:
        n_xi = A.shape[1]
        rows, rhs, cone_list = _block_rows(cones, n_xi, n_xi)
        t_row = sp.csc_matrix(([-1.0], ([0], [n_xi])), shape=(1, n_xi + 1))
        Aeq = sp.hstack([sp.csc_matrix(A), sp.csc_matrix((A.shape[0], 1))])
        self._M = sp.vstack([Aeq, t_row, *rows]).tocsc()
        self._rhs = np.concatenate([np.zeros(A.shape[0]), [0.0], *rhs])
        self._cones = [clarabel.ZeroConeT(A.shape[0]), clarabel.NonnegativeConeT(1), *cone_list]
        self._m, self._n = A.shape[0], n_xi
        self._solver: clarabel.DefaultSolver | None = None

    def minimise(self, b: np.ndarray, strict: bool = True) -> tuple[float, np.ndarray]:
        """(t*, ξ*); ``inf`` when A ξ = b has no solution in the cones.

        With ``strict`` a solver failure raises ``RuntimeError`` and a
        reduced-accuracy solution is accepted; without it only a full-accuracy
        solution counts and anything else reads as ``inf`` (the caller treats
        the point as outside, which is the safe answer for a handover test).
        """
        status, t, xi = self.solve(b)
        if status == clarabel.SolverStatus.Solved or (strict and status in SOLVED):
            return t, xi
        if status in INFEASIBLE or not strict:
            return np.inf, np.zeros(self._n)
        raise RuntimeError(f"Clarabel could not decide membership/emptiness: {status}")

    def solve(
        self, b: np.ndarray, fresh: bool = False
    ) -> tuple[clarabel.SolverStatus, float, np.ndarray]:
        """(Clarabel's status, t, ξ) of one solve with right-hand side ``b``; t and ξ are the
        solver's last iterate whatever the status (the caller decides what to trust).
        ``fresh`` builds a new solver instead of updating the last one (a re-used Clarabel
        solver sometimes stalls where a new one does not)."""
        self._rhs[: self._m] = b
        if self._solver is None or fresh:
            q = np.zeros(self._n + 1)
            q[-1] = 1.0
            P = sp.csc_matrix((self._n + 1, self._n + 1))
            self._solver = clarabel.DefaultSolver(
                P, q, self._M, self._rhs, self._cones, clarabel_settings()
            )
        else:
            self._solver.update(b=self._rhs)
        sol = self._solver.solve()
        x = np.asarray(sol.x)
        return sol.status, float(x[-1]), x[:-1]


def min_block_norm(
    A: np.ndarray, b: np.ndarray, cones: Sequence[tuple[str, int]]
) -> tuple[float, np.ndarray]:
    """min_ξ max_b ‖ξ_b‖ s.t. A ξ = b (ℓ∞ or ℓ2 per block); ``inf`` if A ξ = b has no solution."""
    if A.shape[1] == 0:
        ok = np.linalg.norm(b) <= 1e-9 * max(1.0, np.abs(b).max(initial=0.0))
        return (0.0 if ok else np.inf), np.zeros(0)
    return BlockNormProblem(A, cones).minimise(b)
