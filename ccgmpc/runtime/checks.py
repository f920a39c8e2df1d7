"""Runtime checks: the input projection Π_U, membership tests and the successor certificate.

The successor certificate (:class:`SuccessorCertificate`) is what makes a
solver answer count in robust mode: it does not trust the solver's residuals,
it recomputes the true successor x(1) = A x + B u from the input actually
applied and bounds, in exact terms, how far x(1) is from the tightened set
Ŝ_{m−1}.  The proof is in docs/runtime.md ("The successor certificate").
"""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp

from ccgmpc.data.conic import ConeRows, ConicProblem, clarabel_settings
from ccgmpc.runtime.backends import clarabel_solved, is_panic
from ccgmpc.sets import CCG
from ccgmpc.sets._conic import BlockNormProblem

_EPS = float(np.finfo(float).eps)


def _block_gauge(xi: np.ndarray, blocks: tuple[tuple[str, slice], ...]) -> float:
    """max over blocks of ‖ξ_b‖ (ℓ∞ or ℓ2 per block); 0 for no blocks."""
    worst = 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        for kind, sl in blocks:
            part = xi[sl]
            if part.size:
                norm = float(np.abs(part).max()) if kind == "linf" else float(np.linalg.norm(part))
                worst = max(worst, norm)
    return worst if not np.isnan(worst) else np.inf


class InputProjector:
    """Π_U: pull an input radially back into U toward a centre point of U.

    * If U = {c + G ξ : ξ ∈ C} is unconstrained with G square and invertible
      (a box, a ball, an ellipsoid, a product of them — the jerk ball of eq. 4.9
      is G = r_U I), the gauge ρ(u) = max_b ‖(G⁻¹(u − c))_b‖ decides membership
      exactly (u ∈ U ⇔ ρ ≤ 1) and the result is c + (u − c)/max(ρ, 1), shrunk
      by a few ulps until the recomputed gauge is ≤ 1, so the returned input
      passes the exact test in floating point.  For the ball this is the
      Euclidean projection.
    * Otherwise, bisection on t ∈ [0, 1] for the largest t with
      c₀ + t (u − c₀) ∈ U (a conic membership test per step, c₀ a central
      point of U); slow, and exact only up to that test's tolerance.

    Huge or non-finite arguments are handled without overflow: the direction
    is computed from u / max|u|, so any u with a finite direction gives a
    finite result on the boundary, and a NaN argument gives the centre.
    """

    def __init__(self, U: CCG) -> None:
        self.U = U
        self._exact = (
            U.is_unconstrained
            and U.G.shape[0] == U.G.shape[1]
            and np.linalg.matrix_rank(U.G) == U.dim
        )
        if self._exact:
            self._center = np.array(U.c, dtype=float)
            self._Ginv = np.linalg.inv(U.G)
            self._blocks = tuple(U.blocks())
        else:
            self._center = U.center_point()

    def gauge(self, u: np.ndarray) -> float:
        """ρ(u) with u ∈ U ⇔ ρ ≤ 1 (exact form of U only; see the class docstring)."""
        return _block_gauge(self._Ginv @ (u - self._center), self._blocks)

    def contains(self, u: np.ndarray) -> bool:
        """u ∈ U, by the exact gauge where available, else the conic test with tol 0."""
        if not np.isfinite(u).all():
            return False
        if self._exact:
            return self.gauge(u) <= 1.0
        return bool(self.U.contains(u, tol=0.0))

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """The input u if it lies in U, else its radial pull-back onto U."""
        u = np.asarray(u, dtype=float)
        if np.isnan(u).any():
            return self._center.copy()
        if np.isfinite(u).all() and self.contains(u):
            return u.copy()
        with np.errstate(over="ignore", invalid="ignore"):
            scale = float(np.abs(u).max())
            if np.isinf(scale):
                return self.saturate(np.where(np.isinf(u), np.sign(u), 0.0), np.inf)
            return self.saturate(u / scale, scale)

    def saturate(self, direction: np.ndarray, scale: float) -> np.ndarray:
        """Π_U(scale · direction) without forming the product (which may overflow).

        ``direction`` must be finite; ``scale`` may be any positive number or inf.
        """
        with np.errstate(over="ignore", invalid="ignore"):
            u = scale * direction
        if np.isfinite(u).all() and self.contains(u):
            return u
        w = direction - self._center / scale
        if not np.isfinite(w).all() or not w.any():
            return self._center.copy()
        if self._exact:
            v = self._center + w / self.gauge(self._center + w)
            while self.gauge(v) > 1.0:
                v = self._center + (v - self._center) * (1.0 - 4 * _EPS)
            return v
        lo, hi = 0.0, self._reach(w)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self.U.contains(self._center + mid * w, tol=0.0):
                lo = mid
            else:
                hi = mid
        return self._center + lo * w

    def _reach(self, w: np.ndarray) -> float:
        """A t with c₀ + t w ∉ U (the bisection's upper end)."""
        t = 1.0
        while self.U.contains(self._center + t * w, tol=0.0) and t < 1e300:
            t *= 2.0
        return t


class SolutionCheck:
    """How far a returned solution z violates its own constraints: b − A z ∈ K.

    violation(z, b) = max( max |(b − A z)_zero|, max −(b − A z)_nonneg,
    max over second-order blocks of ‖s₁:‖ − s₀ ).  This is a diagnostic: it is
    *not* a bound on the true successor (the equality rows of a constrained
    set are not preserved by rescaling, see docs/runtime.md), so robust mode
    decides with :class:`SuccessorCertificate` instead.  Thesis mode, which
    certifies nothing under disturbance, uses it as a sanity check.
    """

    def __init__(self, problem: ConicProblem) -> None:
        self._A = problem.A.tocsr()
        self._rows = ConeRows.of(problem.cones)

    def violation(self, z: np.ndarray, b: np.ndarray) -> float:
        v = self._rows.violation(b - self._A @ z)
        return v if np.isfinite(v) else np.inf


class MembershipSolver:
    """The depth of x in Z = {G ξ + c : A ξ = b, ξ ∈ C} with one reusable Clarabel solver.

    depth(x) = min {max block norm of ξ : G ξ = x − c, A ξ = b}, the value of
    :meth:`CCG.membership_depth`, so x ∈ Z iff depth ≤ 1.  Only the right-hand
    side changes between calls, so the solver is built once and updated.
    """

    def __init__(self, Z: CCG) -> None:
        self._problem = BlockNormProblem(np.vstack([Z.G, Z.A]), Z.cones)
        self._rhs = np.concatenate([np.zeros(Z.dim), Z.b])
        self._c = Z.c
        self._n = Z.dim

    def depth(self, x: np.ndarray) -> float:
        """min max-block-norm of ξ representing x; ``inf`` when infeasible or unsolved."""
        return self.solve(x)[0]

    def solve(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(depth, ξ): the depth of :meth:`depth` and the solver's minimiser; a solver
        error or panic reads as ``inf`` (not inside)."""
        np.subtract(x, self._c, out=self._rhs[: self._n])
        try:
            return self._problem.minimise(self._rhs, strict=False)
        except Exception:
            return np.inf, np.zeros(0)
        except BaseException as exc:
            if not is_panic(exc):
                raise
            return np.inf, np.zeros(0)


def _independent_rows(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(A′, b′) with {ξ : A′ξ = b′} = {ξ : A ξ = b} and A′ of full row rank: A′ = U_rᵀA,
    b′ = U_rᵀb for the r leading left singular vectors; None when A ξ = b has no solution."""
    U, sv, _ = np.linalg.svd(A, full_matrices=False)
    r = int((sv > sv.max(initial=0.0) * 1e-12).sum())
    Ur = U[:, :r]
    A_r, b_r = Ur.T @ A, Ur.T @ b
    if np.abs(Ur @ b_r - b).max(initial=0.0) > 1e-9 * (1.0 + np.abs(b).max(initial=0.0)):
        return None
    return A_r, b_r


class DistanceSolver:
    """dist∞(y, Z) = min {t : ‖y − G ξ − c‖∞ ≤ t, A ξ = b, ξ ∈ C}, one reusable Clarabel solver.

    Variables (ξ, t); rows in Clarabel form A z + s = b: A ξ = b (zero cone);
    ±(G ξ − (y − c)) ≤ t (non-negative cone, the only rows that change with y);
    −1 ≤ ξ_i ≤ 1 for ℓ∞ blocks (non-negative); (1, ξ_b) ∈ SOC for ℓ2 blocks.
    The answer is only a candidate: :class:`SuccessorCertificate` certifies it.
    """

    def __init__(self, Z: CCG) -> None:
        n, g = Z.dim, Z.n_generators
        e = np.ones((n, 1))
        rows = [np.hstack([Z.A, np.zeros((Z.n_constraints, 1))])]
        rhs = [Z.b]
        rows += [np.hstack([Z.G, -e]), np.hstack([-Z.G, -e])]
        rhs += [np.zeros(n), np.zeros(n)]
        cones: list[object] = [clarabel.ZeroConeT(Z.n_constraints)]
        linf = [i for kind, sl in Z.blocks() if kind == "linf" for i in range(sl.start, sl.stop)]
        E = np.eye(g + 1)[linf]
        rows += [E, -E]
        rhs += [np.ones(len(linf)), np.ones(len(linf))]
        cones.append(clarabel.NonnegativeConeT(2 * n + 2 * len(linf)))
        for kind, sl in Z.blocks():
            if kind == "l2":
                block = np.zeros((sl.stop - sl.start + 1, g + 1))
                block[1:, sl] = -np.eye(sl.stop - sl.start)
                rows.append(block)
                rhs.append(np.r_[1.0, np.zeros(sl.stop - sl.start)])
                cones.append(clarabel.SecondOrderConeT(sl.stop - sl.start + 1))
        A = sp.csc_matrix(np.vstack(rows))
        self._b = np.concatenate(rhs)
        self._lo = Z.n_constraints
        self._n = n
        self._c = np.asarray(Z.c, dtype=float)
        q = np.zeros(g + 1)
        q[-1] = 1.0
        P = sp.csc_matrix((g + 1, g + 1))
        self._solver = clarabel.DefaultSolver(P, q, A, self._b, cones, clarabel_settings())

    def solve(self, y: np.ndarray) -> np.ndarray | None:
        """The candidate ξ, or None when the solver gives no solution (or fails)."""
        w = y - self._c
        self._b[self._lo : self._lo + self._n] = w
        self._b[self._lo + self._n : self._lo + 2 * self._n] = -w
        try:
            self._solver.update(b=self._b)
            sol = self._solver.solve()
        except Exception:
            return None
        except BaseException as exc:
            if not is_panic(exc):
                raise
            return None
        if not clarabel_solved(sol.status):
            return None
        return np.asarray(sol.x)[:-1]


class SuccessorCertificate:
    """A certified upper bound on dist∞(y, Z) for Z = {G ξ + c : A ξ = b, ξ ∈ C}.

    ``miss(y, ξ̃)`` takes any candidate ξ̃ (by default the answer of :class:`DistanceSolver`) and
    turns it into an exact representation ξ* of a point of Z, then returns
    ‖y − G ξ* − c‖∞ plus a floating-point allowance:

    1. ξ' = ξ − A⁺(A ξ − b): the exact projection onto {A ξ = b} (A⁺ the
       precomputed pseudo-inverse; dependent rows are removed first with an SVD,
       so A has full row rank and A A⁺ = I).
    2. μ = max block norm of ξ'.  With ξ_c an interior representation
       (A ξ_c = b, μ_c = max block norm < 1, from Z's depth problem and the
       same projection), ξ* = (1 − t) ξ' + t ξ_c with
       t = max(0, (μ − (1 − γ)) / (μ − μ_c)) satisfies A ξ* = b and every block
       norm ≤ 1 − γ by convexity of the norms.
    3. The rounding residual r = A ξ* − b is removed by ξ** = ξ* − A⁺ r; its
       block norms grow by at most ‖A⁺‖₂‖r‖₂, which must be ≤ γ, and G ξ**
       moves by at most ‖G‖∞·‖A⁺‖₂‖r‖₂, which is added to the bound.

    So miss(y) ≥ ‖y − G ξ** − c‖∞ with ξ** a valid representation: y lies
    within miss(y) of Z in the ∞-norm.  ``inf`` when no bound is available
    (the solver failed, or Z has no interior representation and ξ' is outside).
    """

    GAMMA = 1e-9

    def __init__(self, Z: CCG) -> None:
        self._G = np.ascontiguousarray(Z.G, dtype=float)
        self._c = np.ascontiguousarray(Z.c, dtype=float)
        self._Aeq = np.ascontiguousarray(Z.A, dtype=float)
        self._beq = np.ascontiguousarray(Z.b, dtype=float)
        self._blocks = tuple(Z.blocks())
        self._solver = DistanceSolver(Z)
        self._g_norm = float(np.abs(self._G).sum(axis=1).max(initial=0.0))
        self._abs_G = np.abs(self._G)
        reduced = _independent_rows(self._Aeq, self._beq) if self._Aeq.shape[0] else None
        self._empty = bool(self._Aeq.shape[0]) and reduced is None
        if reduced is not None:
            self._Aeq, self._beq = reduced
        if self._Aeq.shape[0] and not self._empty:
            self._pinv = np.linalg.pinv(self._Aeq)
            self._pinv_norm = float(np.linalg.norm(self._pinv, 2))
        else:
            self._pinv = np.zeros((self._G.shape[1], 0))
            self._pinv_norm = 0.0
        _, xi_c = Z.depth()
        self._xi_c = self._project(np.asarray(xi_c, dtype=float))
        self._mu_c = _block_gauge(self._xi_c, self._blocks)

    def _project(self, xi: np.ndarray) -> np.ndarray:
        if self._empty or not self._Aeq.shape[0]:
            return xi
        return xi - self._pinv @ (self._Aeq @ xi - self._beq)

    def representation(self, xi: np.ndarray) -> tuple[np.ndarray, float] | None:
        """(ξ*, allowance): steps 1–3 of the class docstring, or None if impossible."""
        if self._empty:
            return None
        xi = self._project(xi)
        mu = _block_gauge(xi, self._blocks)
        target = 1.0 - self.GAMMA
        if mu > target:
            if self._mu_c >= target:
                return None
            t = (mu - target) / (mu - self._mu_c)
            xi = (1.0 - t) * xi + t * self._xi_c
        if self._Aeq.shape[0]:
            drift = self._pinv_norm * float(np.linalg.norm(self._Aeq @ xi - self._beq))
            if drift > self.GAMMA:
                return None
        else:
            drift = 0.0
        return xi, self._g_norm * drift

    def miss(self, y: np.ndarray, candidate: np.ndarray | None = None) -> float:
        """Certified ∞-norm distance bound from y to Z (class docstring); ``inf`` if none.

        With ``candidate`` (any ξ, e.g. the MPC solution's own generator vector for
        this set) the bound is computed from it without a solve; otherwise the
        candidate comes from :class:`DistanceSolver`.
        """
        if not np.isfinite(y).all():
            return np.inf
        xi = self._solver.solve(y) if candidate is None else candidate
        if xi is None or xi.shape != (self._G.shape[1],) or not np.isfinite(xi).all():
            return np.inf
        found = self.representation(xi)
        if found is None:
            return np.inf
        xi_s, allowance = found
        image = self._G @ xi_s + self._c
        size = np.abs(y) + self._abs_G @ np.abs(xi_s) + np.abs(self._c)
        rounding = 4 * (self._G.shape[1] + 2) * _EPS * float(size.max())
        return float(np.abs(y - image).max()) + allowance + rounding

    def central_point(self) -> np.ndarray:
        """G ξ_c + c: the point of Z the repair of step 2 pulls towards."""
        return self._G @ self._xi_c + self._c

    def locate(self, z: np.ndarray, y: np.ndarray, tol: float = 1e-6) -> slice | None:
        """Where a solution vector z holds a generator vector of Z for the point y: the
        contiguous slice s minimising ‖G z[s] + c − y‖∞ among those with that residual,
        ‖A z[s] − b‖∞ and the block norms' excess over 1 all ≤ tol·(1 + ‖y‖∞); None if
        none.  Only a hint for :meth:`miss`, which certifies whatever it is given."""
        n = self._G.shape[1]
        scale = tol * (1.0 + float(np.abs(y).max(initial=0.0)))
        best, where = np.inf, None
        for start in range(z.size - n + 1):
            xi = z[start : start + n]
            err = float(np.abs(self._G @ xi + self._c - y).max(initial=0.0))
            if err >= min(best, scale):
                continue
            if self._Aeq.shape[0] and float(np.abs(self._Aeq @ xi - self._beq).max()) > scale:
                continue
            if _block_gauge(xi, self._blocks) > 1.0 + scale:
                continue
            best, where = err, slice(start, start + n)
        return where
