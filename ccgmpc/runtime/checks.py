"""Runtime checks: the solution check, the input projection Π_U and the membership test."""

from __future__ import annotations

import numpy as np

from ccgmpc.data.conic import ConicProblem
from ccgmpc.sets import CCG
from ccgmpc.sets._conic import BlockNormProblem


class InputProjector:
    """Π_U: pull an input radially back into U, used only by the fallback.

    * If U is an ellipsoid {c + G ξ : ‖ξ‖₂ ≤ 1} (one ℓ2 block, no equality rows,
      G square and invertible — the jerk ball of eq. 4.9 is G = r_U I), then with
      ρ = ‖G⁻¹(u − c)‖₂ the result is c + (u − c)/max(ρ, 1): for the ball this is
      radial scaling to radius r_U, the exact Euclidean projection.
    * Otherwise, bisection on t ∈ [0, 1] for the largest t with
      c₀ + t (u − c₀) ∈ U, c₀ the set's central point (a conic membership test
      per step; slow but only on the fallback path).  The result lies in U.
    """

    def __init__(self, U: CCG) -> None:
        self.U = U
        self._ellipsoid = (
            U.is_unconstrained
            and len(U.cones) == 1
            and U.cones[0][0] == "l2"
            and U.G.shape[0] == U.G.shape[1]
            and np.linalg.matrix_rank(U.G) == U.dim
        )
        if self._ellipsoid:
            self._center = U.c
            self._Ginv = np.linalg.inv(U.G)
        else:
            self._center = U.center_point()

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """The input u if it lies in U, else its radial pull-back onto U."""
        w = u - self._center
        if self._ellipsoid:
            rho = float(np.linalg.norm(self._Ginv @ w))
            return u.copy() if rho <= 1.0 else self._center + w / rho
        if self.U.contains(u, tol=0.0):
            return u.copy()
        lo, hi = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if self.U.contains(self._center + mid * w, tol=0.0):
                lo = mid
            else:
                hi = mid
        return self._center + lo * w


class SolutionCheck:
    """How far a returned solution z violates its own constraints: b − A z ∈ K.

    violation(z, b) = max( max |(b − A z)_zero|, max −(b − A z)_nonneg,
    max over second-order blocks of ‖s₁:‖ − s₀ ).  A violation v in these rows
    moves the true successor A x + B u(0) at most v·κ (∞-norm) away from the
    constrained set, κ = ‖A‖∞ + 2 + max_i Σ_j |G_ij| (x(0) row, dynamics row,
    membership rows), which the robust sets absorb while v·κ ≤ ε.
    """

    def __init__(self, problem: ConicProblem) -> None:
        self._A = problem.A.tocsr()
        kinds = np.repeat([k for k, _ in problem.cones], [d for _, d in problem.cones])
        self._zero = np.flatnonzero(kinds == "zero")
        self._nonneg = np.flatnonzero(kinds == "nonneg")
        starts = np.cumsum([0] + [d for _, d in problem.cones])[:-1]
        soc = [(int(st), d) for (k, d), st in zip(problem.cones, starts, strict=True) if k == "soc"]
        self._heads = np.array([st for st, _ in soc], dtype=int)
        tails = [np.arange(st + 1, st + d) for st, d in soc]
        self._tails = np.concatenate(tails) if tails else np.zeros(0, dtype=int)
        self._segments = np.cumsum([0] + [d - 1 for _, d in soc])[:-1].astype(int)

    def violation(self, z: np.ndarray, b: np.ndarray) -> float:
        s = b - self._A @ z
        v = float(np.abs(s[self._zero]).max(initial=0.0))
        v = max(v, float((-s[self._nonneg]).max(initial=0.0)))
        if self._heads.size:
            norms = np.sqrt(np.add.reduceat(s[self._tails] ** 2, self._segments))
            v = max(v, float((norms - s[self._heads]).max()))
        return v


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
        np.subtract(x, self._c, out=self._rhs[: self._n])
        return self._problem.minimise(self._rhs, strict=False)[0]
