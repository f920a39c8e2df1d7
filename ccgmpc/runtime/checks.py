"""Runtime checks: the input projection Π_U, membership tests and the successor certificate.

The successor certificate (:class:`SuccessorCertificate`) is what makes a
solver answer count in robust mode: it does not trust the solver's residuals,
it recomputes the true successor x(1) = A x + B u from the input actually
applied and bounds, in exact terms, how far x(1) is from the tightened set
Ŝ_{m−1}.  The proof is in docs/runtime.md ("The successor certificate").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp

from ccgmpc.data.conic import ConeRows, ConicProblem, clarabel_settings
from ccgmpc.runtime.backends import clarabel_solved, is_panic
from ccgmpc.runtime.native import read_only_view
from ccgmpc.sets import CCG
from ccgmpc.sets._conic import INFEASIBLE, BlockNormProblem

_EPS = float(np.finfo(float).eps)
_NORMAL = 2.0**-900


class BlockGauge:
    """g(ξ) = max over the blocks b of ‖ξ_b‖ (‖·‖∞ or ‖·‖₂ per block); 0 for no blocks, ∞ when
    an entry of a block is NaN.  Entries outside every block are ignored.

    Built once from the blocks; g(ξ)² = max over segments s of Σ_{i∈s} ξ_i², with every
    entry of an ℓ∞ block its own segment (max |ξ_i| = √(max ξ_i²)) and every non-empty ℓ2
    block one segment (empty blocks have norm 0 and are dropped): one product, one
    ``np.add.reduceat`` and one maximum.  A single segment is ``math.hypot`` (scaled, within
    an ulp), and a gauge of ℓ∞ blocks only is max |ξ_i|.  When the largest segment sum is
    not in [2⁻⁹⁰⁰, ∞) (zero, an underflow or an overflow of the squares, an infinite or NaN
    entry) ξ is first scaled by a power of two near 1/max|ξ_i| (exact), so 1e154 or 1e307
    entries give the correctly rounded norm, not ∞ (numpy may then warn of the overflow of
    the first, discarded, squares).
    Relative error: at most (d + 3)·u for the largest block of dimension d (u = eps/2),
    the rounding of d squares, d − 1 sums and the root.
    """

    def __init__(self, blocks: Iterable[tuple[str, slice]]) -> None:
        """``weight`` = Σ_b (dim b for ℓ∞, 1 for ℓ2), so ‖ξ‖₂² ≤ weight · g(ξ)² when the blocks
        cover ξ; ``dim_max`` the largest segment."""
        starts: list[int] = []
        order: list[int] = []
        self.dim_max = 0
        self.weight = 0
        for kind, sl in blocks:
            if sl.stop <= sl.start:
                continue
            size = sl.stop - sl.start
            starts.extend(range(len(order), len(order) + size) if kind == "linf" else [len(order)])
            order.extend(range(sl.start, sl.stop))
            self.dim_max = max(self.dim_max, 1 if kind == "linf" else size)
            self.weight += size if kind == "linf" else 1
        self._take = None if order == list(range(len(order))) else np.array(order, dtype=np.intp)
        self._end = len(order)
        self._starts = np.array(starts, dtype=np.intp)
        self._single = len(starts) == 1
        self._linf = len(starts) == len(order) > 1
        self._order = tuple(order)
        self.evaluate = self._evaluator()

    def covers(self, n: int) -> bool:
        """Whether the blocks cover ξ ∈ ℝⁿ exactly once (then g(ξ) < ∞ ⇒ ξ finite)."""
        return sorted(self._order) == list(range(n))

    def __call__(self, xi: np.ndarray) -> float:
        return self.evaluate(xi)

    def _evaluator(self) -> Callable[[np.ndarray], float]:
        """g as a closure over its constants (the hot paths call it directly)."""
        end, take, starts, rescaled = self._end, self._take, self._starts, self._rescaled
        reduceat, sqrt, hypot, inf = np.add.reduceat, math.sqrt, math.hypot, math.inf

        if not end:
            return lambda xi: 0.0
        single = self._single
        if single or self._linf:

            def simple(xi: np.ndarray) -> float:
                v = xi[:end] if take is None else xi[take]
                g = hypot(*v.tolist()) if single else float(np.abs(v).max())
                return g if g == g else inf

            return simple

        def segments(xi: np.ndarray) -> float:
            v = xi[:end] if take is None else xi[take]
            g2 = float(reduceat(v * v, starts).max())
            if _NORMAL <= g2 < inf:
                return sqrt(g2)
            return rescaled(v, g2)

        return segments

    def _rescaled(self, v: np.ndarray, g2: float) -> float:
        """g(v) when the plain sum of squares g2 is zero, subnormal, ∞ or NaN."""
        if g2 != g2:
            return math.inf
        s = float(np.abs(v).max())
        if s == 0.0 or s == math.inf:
            return s
        e = math.frexp(s)[1]
        w = v * math.ldexp(1.0, -(e // 2)) * math.ldexp(1.0, e // 2 - e)
        try:
            return math.ldexp(math.sqrt(float(np.add.reduceat(w * w, self._starts).max())), e)
        except OverflowError:
            return math.inf


@dataclass(frozen=True, eq=False)
class InputConstants:
    """The constants of :class:`InputProjector`'s certified gauge bound for U = {c + G ξ :
    g(ξ) ≤ 1}, G square and invertible (arrays read-only):

        ρ(u) ≤ (ρ̂ · ``rho_scale`` + ``abs`` · (‖u‖∞ + ``c_norm``) + 2⁻¹⁰⁰⁰) · ``inverse``,

    ρ̂ = g(``G_inv`` (u − ``center``)) computed; ``rho_scale`` = 1 + (d + 3)·eps (d the largest
    ℓ2 block), ``abs`` ≥ (n + 1)·eps·√n·‖M‖_F (M = ``G_inv``, the stored G⁻¹), ``c_norm`` =
    ‖c‖∞, ``inverse`` ≥ 1 + √W e/(1 − e) with e ≥ ‖I − M G‖_F and W the block weight;
    ``centred`` when c = 0 (u − c is then u itself)."""

    center: np.ndarray
    G_inv: np.ndarray
    centred: bool
    rho_scale: float
    abs: float
    c_norm: float
    inverse: float


class InputProjector:
    """Π_U: pull an input radially back into U toward a centre point of U.

    * If U = {c + G ξ : ξ ∈ C} is unconstrained with G square and invertible
      (a box, a ball, an ellipsoid, a product of them — the jerk ball of eq. 4.9
      is G = r_U I), membership is decided by a certified bound on the exact gauge
      ρ(u) = g(G⁻¹(u − c)) (u ∈ U ⇔ ρ(u) ≤ 1, g the largest block norm): with M the
      stored floating-point G⁻¹, e ≥ ‖I − M G‖_F (:func:`_defect_bound`), W the block
      weight and ρ̂ the computed g(M(u − c)),

          ρ(u) ≤ (ρ̂ (1 + 2κ) + a (‖u‖∞ + ‖c‖∞) + 2⁻¹⁰⁰⁰) (1 + √W e/(1 − e)),
          a = (n + 1)·eps·√n·‖M‖_F,

      (proof in docs/runtime.md, "Exact input admissibility").  An input whose bound b is
      ≤ 1 is returned unchanged; any other is pulled to c + (u − c)(1 − 4 eps)/b and, if
      need be, further towards c by the excess of its bound until the bound is ≤ 1, so
      every returned input lies in U in exact arithmetic.  For the ball this is the
      Euclidean projection, pulled inward by a few ulps.
    * Otherwise, bisection on t ∈ [0, 1] for the largest t with
      c₀ + t (u − c₀) ∈ U (a conic membership test per step, c₀ a central
      point of U); slow, and U is met only up to that test's tolerance (Clarabel's
      feasibility tolerance, about 10⁻⁸ relative): the returned input is within that
      distance of U, not certified in it.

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
            blocks = BlockGauge(U.blocks())
            self._gauge = blocks.evaluate
            self._centred = not self._center.any()
            n = U.dim
            e = _defect_bound(self._Ginv, np.asarray(U.G, dtype=float))
            if not e < 0.5:
                raise ValueError("the inverse of U's generator matrix is too inaccurate")
            self._rho_scale = 1.0 + (blocks.dim_max + 3) * _EPS
            self._abs = _up((n + 1) * _EPS * math.sqrt(n) * float(np.linalg.norm(self._Ginv)), 4)
            self._c_norm = float(np.abs(self._center).max(initial=0.0))
            self._inverse = _up(1.0 + math.sqrt(blocks.weight) * e / (1.0 - e), 6 + 4)
            if not self._bound(self._center) <= 0.5:
                raise ValueError("U is too small next to its centre for a certified gauge")
        else:
            self._center = U.center_point()

    def constants(self) -> InputConstants | None:
        """The certified gauge bound's constants (:class:`InputConstants`); None when U is not
        in the exact form (then membership is the conic test, not certified)."""
        if not self._exact:
            return None
        return InputConstants(
            read_only_view(self._center), read_only_view(self._Ginv), self._centred,
            self._rho_scale, self._abs, self._c_norm, self._inverse,
        )  # fmt: skip

    def gauge(self, u: np.ndarray) -> float:
        """ρ̂(u), the computed gauge g(M(u − c)) (exact form of U only; class docstring)."""
        return self._gauge(_dot(self._Ginv, u if self._centred else u - self._center))

    def _bound(self, u: np.ndarray, rho: float | None = None, size: float | None = None) -> float:
        """The certified upper bound on the exact gauge ρ(u) of the class docstring (``rho``
        the computed gauge and ``size`` = ‖u‖∞, when known); ``inf`` or NaN for a non-finite
        u.  The rounding of its four operations is in the constant factor (``_inverse``)."""
        rho = self.gauge(u) if rho is None else rho
        size = max(map(abs, u.tolist())) if size is None else size
        return (rho * self._rho_scale + self._abs * (size + self._c_norm) + 2.0**-1000) * (
            self._inverse
        )

    def contains(self, u: np.ndarray) -> bool:
        """u ∈ U: certified (exact arithmetic) by the gauge bound where available, else the
        conic test with tol 0."""
        if not np.isfinite(u).all():
            return False
        if self._exact:
            return bool(self._bound(u) <= 1.0)
        return bool(self.U.contains(u, tol=0.0))

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """The input u if it is certified in U, else its radial pull-back into U.

        Fast path (exact form, a finite sum of the entries, so every entry is finite):
        one gauge and its certified bound b, and when b > 1 the point c + (u − c)(1 − 4 eps)/b,
        checked (and if need be pulled further) by :meth:`_inside`."""
        u = np.asarray(u, dtype=float)
        values = u.tolist()
        if self._exact and math.isfinite(sum(values)):
            rho = self.gauge(u)
            bound = self._bound(u, rho, max(map(abs, values)))
            if bound <= 1.0:
                return u.copy()
            if 0.0 < rho < math.inf:
                return self._inside(self._center + (u - self._center) * ((1.0 - 4 * _EPS) / bound))
        elif self.contains(u):
            return u.copy()
        if np.isnan(u).any():
            return self._center.copy()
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
            return self._inside(self._center + w / self.gauge(self._center + w))
        lo, hi = 0.0, self._reach(w)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self.U.contains(self._center + mid * w, tol=0.0):
                lo = mid
            else:
                hi = mid
        return self._center + lo * w

    def _inside(self, v: np.ndarray) -> np.ndarray:
        """v pulled towards the centre until its certified gauge bound is ≤ 1: each step
        scales v − c by (1 − 4 eps)/bound (the bound is about linear along the ray, and
        at most 1/2 at c), at most 64 steps, then the centre itself."""
        for _ in range(64):
            bound = self._bound(v)
            if bound <= 1.0:
                return v
            v = self._center + (v - self._center) * ((1.0 - 4 * _EPS) / bound)
        return self._center.copy()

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

    A solve that does not end ``Solved`` (a re-used Clarabel solver stalls at
    ``AlmostSolved`` or ``InsufficientProgress`` on some points where a fresh one
    would not) is repeated once with a fresh solver; if that does not end ``Solved``
    either, its iterate ξ̃ goes through :class:`DepthCertificate`, whose value is a
    certified upper bound on depth(x).  So such a point reads as inside only when it
    provably is, and as outside (a safe "no") otherwise.
    """

    def __init__(self, Z: CCG) -> None:
        self._problem = BlockNormProblem(np.vstack([Z.G, Z.A]), Z.cones)
        self._rhs = np.concatenate([np.zeros(Z.dim), Z.b])
        self._c = Z.c
        self._n = Z.dim
        self._Z = Z
        self._certificate: DepthCertificate | None = None

    def depth(self, x: np.ndarray) -> float:
        """min max-block-norm of ξ representing x; ``inf`` when infeasible or unsolved."""
        return self.solve(x)[0]

    def solve(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(depth, ξ): the depth of :meth:`depth` and the solver's minimiser; a solver
        error or panic reads as ``inf`` (not inside)."""
        np.subtract(x, self._c, out=self._rhs[: self._n])
        status, depth, xi = self._attempt(fresh=False)
        if status != clarabel.SolverStatus.Solved and status not in INFEASIBLE:
            status, depth, xi = self._attempt(fresh=True)
        if status == clarabel.SolverStatus.Solved:
            return depth, xi
        if status is None or status in INFEASIBLE or not np.isfinite(xi).all():
            return np.inf, np.zeros(0)
        return self._certified(x, xi), xi

    def _attempt(self, fresh: bool) -> tuple[clarabel.SolverStatus | None, float, np.ndarray]:
        """One solve; a solver error or panic gives status None."""
        try:
            return self._problem.solve(self._rhs, fresh=fresh)
        except Exception:
            return None, np.inf, np.zeros(0)
        except BaseException as exc:
            if not is_panic(exc):
                raise
            return None, np.inf, np.zeros(0)

    def _certified(self, x: np.ndarray, xi: np.ndarray) -> float:
        if self._certificate is None:
            self._certificate = DepthCertificate(self._Z)
        return self._certificate.bound(np.asarray(x, dtype=float), xi)


def _independent_rows(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(A′, b′) with {ξ : A′ξ = b′} = {ξ : A ξ = b} and A′ of full row rank: (A, b) itself when
    A has full row rank, else A′ = U_rᵀA, b′ = U_rᵀb for the r leading left singular vectors;
    None when A ξ = b has no solution."""
    U, sv, _ = np.linalg.svd(A, full_matrices=False)
    r = int((sv > sv.max(initial=0.0) * 1e-12).sum())
    if r == A.shape[0]:
        return A, b
    Ur = U[:, :r]
    A_r, b_r = Ur.T @ A, Ur.T @ b
    if np.abs(Ur @ b_r - b).max(initial=0.0) > 1e-9 * (1.0 + np.abs(b).max(initial=0.0)):
        return None
    return A_r, b_r


_dot = np.dot
"""Matrix-vector products of the tick's certificates: the same BLAS gemv as ``M @ v`` (so
the same result, bit for bit) with less of numpy's dispatch around it."""


def _up(value: float, operations: int) -> float:
    """value · (1 + (k + 2)·eps): an upper bound on the exact value of a non-negative
    quantity whose floating-point evaluation ``value`` took k = ``operations`` roundings."""
    return value * (1.0 + (operations + 2) * _EPS)


def _defect_bound(A: np.ndarray, X: np.ndarray) -> float:
    """e ≥ ‖I − A X‖_F (exact) for A (p × n) and X (n × p): the computed ‖I − A X‖_F plus
    the bound 2(n + 1)·eps·(√p + ‖|A||X|‖_F) on its rounding (γ_{n+1} per entry)."""
    p, n = A.shape
    E = np.eye(p) - A @ X
    spread = np.linalg.norm(np.abs(A) @ np.abs(X), "fro") + math.sqrt(p)
    return _up(float(np.linalg.norm(E, "fro")), p * p) + 2 * (n + 1) * _EPS * _up(spread, p * p + n)


def _right_inverse_bound(A: np.ndarray, X: np.ndarray) -> float:
    """β ≥ ‖Y‖₂ for a Y with A Y = I exactly, from an approximate right inverse X (e.g. the
    computed pseudo-inverse); ∞ when X is too inaccurate.

    With E = I − A X (exact), ‖E‖₂ ≤ e < 1 makes Y = X (I − E)⁻¹ a right inverse, and
    ‖Y‖₂ ≤ ‖X‖₂ / (1 − e).  e bounds ‖E‖_F: the computed Ẽ differs from E by at most
    γ_{n+1}(I + |A||X|) entrywise (n the inner dimension); ‖X‖₂ ≤ min(‖X‖_F, √(‖X‖₁‖X‖∞)).
    """
    p, n = A.shape
    e = _defect_bound(A, X)
    absX = np.abs(X)
    x_norm = min(
        _up(float(np.linalg.norm(X, "fro")), n * p),
        _up(math.sqrt(float(absX.sum(axis=0).max()) * float(absX.sum(axis=1).max())), n + p),
    )
    return _up(x_norm / (1.0 - e), 4) if e < 0.5 else math.inf


@dataclass(frozen=True, eq=False)
class DepthConstants:
    """The constants of :class:`DepthCertificate`'s bound for Z ⊂ ℝⁿ (arrays read-only):

        depth(x) ≤ ĝ · ``g_scale`` + ``beta`` (‖r̃‖₂ · ``r_scale`` + 2⁻⁵⁰⁰ + e_r),
        e_r = ``e_scale`` (‖x‖∞ + ``cb_norm`` + ``m_norm`` ĝ · ``g_scale``) + 2⁻¹⁰⁰⁰,

    with r̃ = ``M`` ξ̃ + ``offset`` − [x; 0] computed, ``M`` = [G; A] (q × n_g), ``offset`` =
    [c; −b]; ``beta`` ≥ ‖Y‖₂ for an exact right inverse Y of M (∞ without one: then
    ``available`` is False), ``g_scale`` = 1 + 2κ (κ = (d + 3)u), ``r_scale`` = 1 + (q + 3)·eps,
    ``e_scale`` ≥ (n_g + 2)·eps·√q, ``m_norm`` ≥ ‖M‖∞, ``cb_norm`` = ‖offset‖∞; each sum of the
    bound is rounded up (the class docstring of :class:`DepthCertificate`)."""

    n: int
    M: np.ndarray
    offset: np.ndarray
    available: bool
    beta: float
    g_scale: float
    r_scale: float
    e_scale: float
    m_norm: float
    cb_norm: float


class DepthCertificate:
    """A certified upper bound on the membership depth of x in Z = {G ξ + c : A ξ = b, ξ ∈ C}
    from any candidate ξ̃ (proof in docs/runtime.md, "The handover certificate").

    With M = [G; A] ((n + p) × n_g, of full row rank), β ≥ ‖Y‖₂ for an exact right inverse Y
    of M (:func:`_right_inverse_bound`) and r = [x − c; b] − M ξ̃ the exact residual,
    ξ** = ξ̃ + Y r satisfies G ξ** + c = x and A ξ** = b, so with g the largest block norm

        depth(x) ≤ g(ξ**) ≤ g(ξ̃) + β ‖r‖₂
                 ≤ ĝ(1 + 2κ) + β (‖r̃‖₂ (1 + (q + 3)·eps) + 2⁻⁵⁰⁰ + √q·e_r),

    ĝ the computed g(ξ̃) (relative error κ = (d + 3)u, d the largest ℓ2 block), r̃ the computed
    residual, q = n + p, and e_r = (n_g + 2)·eps·(‖x‖∞ + max(‖c‖∞, ‖b‖∞) + ‖M‖∞ ĝ(1 + 2κ))
    + 2⁻¹⁰⁰⁰ ≥ the rounding γ_{n_g+2}(|x| + |c| + |b| + |M||ξ̃|) of every entry of r̃
    (|ξ̃_j| ≤ g(ξ̃)).  :meth:`bound` returns this sum, rounded up; ``inf`` when M has no
    certified right inverse (``available`` is then False) or an entry is not finite.
    """

    def __init__(self, Z: CCG) -> None:
        blocks = BlockGauge(Z.blocks())
        if not blocks.covers(Z.n_generators):
            raise ValueError("the cones of Z must cover its generators")
        self._gauge = blocks.evaluate
        self._n = Z.dim
        M = np.ascontiguousarray(np.vstack([Z.G, Z.A]), dtype=float)
        q, n_g = M.shape
        self._M = M
        self._offset = np.concatenate([np.asarray(Z.c, dtype=float), -np.asarray(Z.b, float)])
        self._beta = (
            _up(_right_inverse_bound(M, np.linalg.pinv(M)), 2) if 0 < q <= n_g else math.inf
        )
        self.available = self._beta < math.inf
        self._g_scale = 1.0 + (blocks.dim_max + 3) * _EPS
        self._r_scale = 1.0 + (q + 3) * _EPS
        self._e_scale = _up((n_g + 2) * _EPS * math.sqrt(q), 2)
        self._m_norm = _up(float(np.abs(M).sum(axis=1).max(initial=0.0)), n_g)
        self._cb_norm = float(np.abs(self._offset).max(initial=0.0))

    def constants(self) -> DepthConstants:
        """The bound's constants (:class:`DepthConstants`)."""
        return DepthConstants(
            self._n, read_only_view(self._M), read_only_view(self._offset), self.available,
            self._beta, self._g_scale, self._r_scale, self._e_scale, self._m_norm, self._cb_norm,
        )  # fmt: skip

    def bound(self, x: np.ndarray, xi: np.ndarray, stop: float = math.inf) -> float:
        """The certified upper bound of the class docstring on depth(x), or ``inf``; also
        ``inf`` as soon as ĝ(1 + 2κ) alone exceeds ``stop`` (the bound would too)."""
        if not self.available or xi.shape != (self._M.shape[1],):
            return math.inf
        g = self._gauge(xi) * self._g_scale
        if not g <= stop:
            return math.inf
        r = self._M @ xi
        r += self._offset
        r[: self._n] -= x
        x_norm = float(np.abs(x).max(initial=0.0))
        e_r = self._e_scale * _up(x_norm + self._cb_norm + self._m_norm * g, 4) + 2.0**-1000
        r_norm = math.sqrt(float(r @ r)) * self._r_scale + 2.0**-500
        total = _up(g + self._beta * _up(r_norm + e_r, 1), 3)
        return total if total < math.inf else math.inf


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


@dataclass(frozen=True, eq=False)
class SuccessorConstants:
    """The constants of :class:`SuccessorCertificate` for Z = {G ξ + c : A ξ = b, ξ ∈ C} ⊂ ℝⁿ,
    ξ ∈ ℝ^{n_ξ}, with A its p independent equality rows (arrays read-only; the steps are
    those of the certificate's class docstring, γ = ``gamma``):

    * ``null_map`` = I − A⁺A and ``shift`` = A⁺b (step 1; None when p = 0), ``xi_c`` the
      projected interior representation and ``mu_c`` = g(ξ_c), ``target`` = 1 − γ, and
      ``mu_safe``: below it the rounding of step 2's convex combination is bounded a priori;
    * ``stack`` = [A; G] and ``offset`` = [−b; c], so one product gives r = A ξ* − b and
      G ξ* + c; ``beta`` ≥ ‖Y‖₂ for an exact right inverse Y of A, ``rho`` ≥ the rounding
      of ‖r‖₂, ``r_scale`` = 1 + (p + 4)·eps (step 3: δ = β (‖r̃‖₂ r_scale + ρ), both 0 when
      p = 0), ``g_norm`` ≥ ‖G‖∞;
    * the bound's rounding: ‖y − G ξ* − c‖∞ + ``rounding`` (far + ``size``), ``rounding`` =
      4(n_ξ + 2)·eps, ``size`` ≥ 2(‖G‖∞ + ‖c‖∞) + 2⁻¹⁰⁰⁰;
    * ``y_round`` = (γ_{n+m} ≥ (n + m)·eps, ≥ ‖A_dyn‖∞, ≥ ‖B_dyn‖∞), the rounding of the
      successor A_dyn x + B_dyn u (:meth:`SuccessorCertificate.successor_miss`); None
      without the dynamics;
    * ``empty`` when A ξ = b has no solution (Z is empty: nothing is certified).
    """

    n: int
    n_xi: int
    p: int
    empty: bool
    null_map: np.ndarray | None
    shift: np.ndarray | None
    stack: np.ndarray
    offset: np.ndarray
    xi_c: np.ndarray
    beta: float
    rho: float
    g_norm: float
    r_scale: float
    rounding: float
    target: float
    mu_safe: float
    size: float
    mu_c: float
    gamma: float
    y_round: tuple[float, float, float] | None


class SuccessorCertificate:
    """A certified upper bound on dist∞(y, Z) for Z = {G ξ + c : A ξ = b, ξ ∈ C}.

    ``miss(y, ξ̃)`` takes any candidate ξ̃ (by default the answer of :class:`DistanceSolver`) and
    turns it into a vector ξ* within δ (2-norm) of an exact representation ξ** of a point
    of Z, then returns ‖y − G ξ* − c‖∞ plus allowances (proof in docs/runtime.md):

    1. ξ' = (I − A⁺A) ξ̃ + A⁺b: the projection onto {A ξ = b} (A⁺ the precomputed
       pseudo-inverse; dependent rows, if any, are first replaced by independent ones
       with an SVD).  Any ξ' will do: steps 2–3 re-check what they need.
    2. μ = g(ξ'), g the largest block norm.  If μ > 1 − γ, with ξ_c an interior
       representation (A ξ_c = b, μ_c = g(ξ_c) < 1, from Z's depth problem and the same
       projection), ξ* = ξ' + t (ξ_c − ξ') with t = (μ − (1 − γ)) / (μ − μ_c), and g(ξ*) is
       recomputed; ξ* is kept if g(ξ*) ≤ 1 − γ/2.
    3. With r the computed A ξ* − b, δ = β (‖r‖₂ + ρ) bounds the 2-norm of the exact repair
       ξ** − ξ* (β ≥ ‖Y‖₂ for a right inverse Y of A, ρ the rounding of r); it must be
       ≤ γ/4, so every block norm of ξ** is ≤ 1, and G ξ** moves by at most ‖G‖∞ δ.

    The returned bound is ‖y − G ξ* − c‖∞ + ‖G‖∞ δ + the rounding of the first term.
    ``inf`` when no bound is available (the solver failed, the candidate is not finite,
    or Z has no interior representation and ξ' is outside).
    """

    GAMMA = 1e-9

    def __init__(self, Z: CCG, dynamics: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """``dynamics`` = (A, B) of the model x⁺ = A x + B u, for :meth:`successor_miss`."""
        self._dynamics: tuple[np.ndarray, np.ndarray] | None = None
        if dynamics is not None:
            A_dyn, B_dyn = (np.ascontiguousarray(m, dtype=float) for m in dynamics)
            if A_dyn.shape != (Z.dim, Z.dim) or B_dyn.shape[0] != Z.dim:
                raise ValueError(f"A, B must have {Z.dim} rows and A must be square")
            self._dynamics = (A_dyn, B_dyn)
            self._y_round = (
                _up((A_dyn.shape[1] + B_dyn.shape[1]) * _EPS, 1),
                _up(float(np.abs(A_dyn).sum(axis=1).max()), A_dyn.shape[1]),
                _up(float(np.abs(B_dyn).sum(axis=1).max(initial=0.0)), B_dyn.shape[1]),
            )
        G = np.ascontiguousarray(Z.G, dtype=float)
        self._G, self._c = G, np.ascontiguousarray(Z.c, dtype=float)
        self._n, self._n_xi = G.shape
        self._Aeq = np.ascontiguousarray(Z.A, dtype=float)
        self._beq = np.ascontiguousarray(Z.b, dtype=float)
        blocks = BlockGauge(Z.blocks())
        self._gauge = blocks.evaluate
        if not blocks.covers(self._n_xi):
            raise ValueError("the cones of Z must cover its generators")
        if (blocks.dim_max + 3) * _EPS > self.GAMMA / 4:
            raise ValueError("a block of Z is too large for the certificate's rounding margin")
        self._solver = DistanceSolver(Z)
        self._g_norm = _up(float(np.abs(G).sum(axis=1).max(initial=0.0)), self._n_xi)
        reduced = _independent_rows(self._Aeq, self._beq) if self._Aeq.shape[0] else None
        self._empty = bool(self._Aeq.shape[0]) and reduced is None
        if reduced is not None:
            self._Aeq, self._beq = (np.ascontiguousarray(m) for m in reduced)
        p = self._p = self._Aeq.shape[0] if not self._empty else 0
        if p:
            pinv = np.linalg.pinv(self._Aeq)
            self._null = np.eye(self._n_xi) - pinv @ self._Aeq
            self._shift = pinv @ self._beq
            self._beta = _up(_right_inverse_bound(self._Aeq, pinv), 2)
            xi_norm = math.sqrt(blocks.weight)
            a_norm = _up(float(np.linalg.norm(self._Aeq, "fro")), p * self._n_xi)
            b_norm = _up(float(np.linalg.norm(self._beq)), p)
            self._rho = 2 * (self._n_xi + 1) * _EPS * _up(a_norm * xi_norm + b_norm, 4) + 2.0**-500
        self._stack = np.ascontiguousarray(np.vstack([self._Aeq[:p], G]))
        self._offset = np.concatenate([-self._beq[:p], self._c])
        self._r_scale = 1.0 + (p + 4) * _EPS
        self._round = 4 * (self._n_xi + 2) * _EPS
        self._target = 1.0 - self.GAMMA
        self._mu_safe = self.GAMMA / (4 * _EPS * (4 + 5 * math.sqrt(blocks.weight))) - 1.0
        self._size = 2 * _up(self._g_norm + float(np.abs(self._c).max(initial=0.0)), 2) + 2.0**-1000
        _, xi_c = Z.depth()
        self._xi_c = self._project(np.asarray(xi_c, dtype=float))
        self._mu_c = self._gauge(self._xi_c)

    def constants(self) -> SuccessorConstants:
        """The certificate's constants (:class:`SuccessorConstants`)."""
        p = self._p
        return SuccessorConstants(
            self._n, self._n_xi, p, self._empty,
            read_only_view(self._null) if p else None, read_only_view(self._shift) if p else None,
            read_only_view(self._stack), read_only_view(self._offset), read_only_view(self._xi_c),
            self._beta if p else 0.0, self._rho if p else 0.0, self._g_norm, self._r_scale,
            self._round, self._target, self._mu_safe, self._size, self._mu_c, self.GAMMA,
            self._y_round if self._dynamics is not None else None,
        )  # fmt: skip

    def _project(self, xi: np.ndarray) -> np.ndarray:
        """Step 1: ξ' = (I − A⁺A) ξ + A⁺b (ξ itself without equality rows)."""
        if not self._p:
            return xi
        return self._null @ xi + self._shift

    def _repaired(self, xi: np.ndarray) -> np.ndarray | None:
        """Step 2: ξ* with g(ξ*) ≤ 1 − 3γ/8 (exact value), or None.

        For μ ≤ μ_safe the rounding of the convex combination is bounded a priori;
        above it g(ξ*) is recomputed."""
        if self._p:
            xi = _dot(self._null, xi) + self._shift
        mu = self._gauge(xi)
        if mu <= self._target:
            return xi
        if not (self._mu_c < self._target and mu < math.inf):
            return None
        t = (mu - self._target) / (mu - self._mu_c)
        xi = xi + t * (self._xi_c - xi)
        if mu <= self._mu_safe or self._gauge(xi) <= 1.0 - 0.5 * self.GAMMA:
            return xi
        return None

    def _bound(self, xi: np.ndarray, y: np.ndarray) -> tuple[float, float]:
        """Step 3 and the bound for ξ* = ``xi``: (‖y − G ξ* − c‖∞ + rounding, ‖G‖∞ δ)."""
        w = _dot(self._stack, xi)
        w += self._offset
        image = w[self._p :]
        image -= y
        far = float(np.abs(image, out=image).max())
        rounded = far + self._round * (far + self._size)
        if not self._p:
            return rounded, 0.0
        r = w[: self._p]
        delta = self._beta * (math.sqrt(float(r @ r)) * self._r_scale + self._rho)
        return rounded, (self._g_norm * delta if delta <= 0.25 * self.GAMMA else math.inf)

    def representation(self, xi: np.ndarray) -> tuple[np.ndarray, float] | None:
        """(ξ*, ‖G‖∞ δ): steps 1–3 of the class docstring, or None if impossible."""
        if self._empty or xi.shape != (self._n_xi,):
            return None
        found = self._repaired(xi)
        if found is None:
            return None
        allowance = self._bound(found, self._c)[1]
        return (found, allowance) if allowance < math.inf else None

    def miss(self, y: np.ndarray, candidate: np.ndarray | None = None) -> float:
        """Certified ∞-norm distance bound from y to Z (class docstring); ``inf`` if none.

        With ``candidate`` (any ξ, e.g. the MPC solution's own generator vector for
        this set) the bound is computed from it without a solve; otherwise the
        candidate comes from :class:`DistanceSolver`.  A non-finite y or candidate gives
        ``inf``: NaN and ∞ propagate into the returned sum, which is then mapped to ``inf``.
        """
        if candidate is None:
            if not np.isfinite(y).all():
                return math.inf
            candidate = self._solver.solve(y)
            if candidate is None:
                return math.inf
        if self._empty or candidate.shape != (self._n_xi,):
            return math.inf
        xi = self._repaired(candidate)
        if xi is None:
            return math.inf
        rounded, allowance = self._bound(xi, y)
        total = rounded + allowance
        return total if total < math.inf else math.inf

    def successor_miss(
        self, x: np.ndarray, u: np.ndarray, candidate: np.ndarray | None = None
    ) -> float:
        """Certified bound on dist∞(A x + B u, Z) for the exact successor of (x, u), with
        (A, B) the ``dynamics`` given at construction.

        y = A x + B u is formed in floating point; each entry of the computed ỹ is within
        γ_{n+m}(|A||x| + |B||u|)_i ≤ (n + m)·eps·(‖A‖∞‖x‖∞ + ‖B‖∞‖u‖∞) + 2⁻¹⁰⁰⁰ of the exact
        one, so dist∞(y, Z) ≤ :meth:`miss` (ỹ, candidate) + that bound (rounded up).
        """
        if self._dynamics is None:
            raise ValueError("the certificate was built without the dynamics (A, B)")
        A_dyn, B_dyn = self._dynamics
        gamma, a_norm, b_norm = self._y_round
        y = _dot(A_dyn, x) + _dot(B_dyn, u)
        # ‖x‖∞, ‖u‖∞ over Python floats (exact, as numpy's; a NaN entry, which would make
        # them order-dependent, makes y and so the returned bound ∞ whatever they are)
        x_norm = max(map(abs, x.tolist()), default=0.0)
        u_norm = max(map(abs, u.tolist()), default=0.0)
        rounding = gamma * _up(a_norm * x_norm + b_norm * u_norm, 3) + 2.0**-1000
        total = _up(self.miss(y, candidate) + rounding, 1)
        return total if total < math.inf else math.inf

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
            if self._gauge(xi) > 1.0 + scale:
                continue
            best, where = err, slice(start, start + n)
        return where
