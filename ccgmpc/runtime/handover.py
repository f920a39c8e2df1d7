"""The certified LQR handover: x ∈ Ω_τ = c + (1 + τ)(Ω − c), proven with rounding included.

:class:`HandoverCertificate` holds the tolerance τ the runtime may use (:func:`lqr_tolerance`,
the build's τ cut so that its rounding and the rounding of u = −K x are covered) and a
:class:`~ccgmpc.runtime.checks.DepthCertificate` of Ω, which turns any candidate generator
vector ξ̃ into a certified upper bound on the membership depth of x.  Every "yes" of the
handover is such a bound ≤ 1 + τ; proofs in docs/runtime.md ("The handover certificate").

**Candidates for a zonotope plus an ellipsoid.**  Ω = c + G_l ξ_l + G_e ξ_e with
‖ξ_l‖∞ ≤ 1 (the generators of F_k) and ‖ξ_e‖₂ ≤ 1 (the ellipsoid A_clᵏ Ω₀, G_e square and
invertible).  With s = 1 + τ, y = G_e⁻¹(x − c)/s and H = G_e⁻¹ G_l,

    depth(x) ≤ s  ⇔  min_{‖ξ_l‖∞ ≤ 1} ‖y − H ξ_l‖₂ ≤ 1,

a six-variable box-constrained least-squares problem on the Phantom spec.  Its iterate ξ_l
gives the candidate ξ̃ = (t ξ_l, G_e⁻¹(x − c − G_l t ξ_l)), computed for t = s(1 − ``SHAVE``)
in place of s so that the rounding allowance fits, which :class:`BoxEllipsoidTest` certifies
against s.  The iterate is the clipped least-squares point clip(H⁺y, −1, 1) and a few
projected-gradient steps from it (two small matrix–vector products each); when that neither
proves nor refutes, a projected Newton refinement on the active set of the bounds (a 6 × 6
solve per step) reaches the minimiser, so the certificate decides states to about 10⁻¹¹ of
the boundary.

**Exclusion, from the same iterate.**  For any unit λ (weak duality of the box-constrained
least-squares problem, ‖v‖₂ ≥ λᵀv and λᵀHξ ≤ ‖Hᵀλ‖₁ on the box),

    min_{‖ξ_l‖∞ ≤ 1} ‖y − H ξ_l‖₂  ≥  λᵀy − ‖Hᵀλ‖₁,

so λᵀy > 1 + ‖Hᵀλ‖₁ proves depth(x) > s; :meth:`BoxEllipsoidTest.decide` uses λ = r/‖r‖
with the last residual r, which is the dual optimum when ξ_l is the primal one.  In terms of
x this is the separating hyperplane lᵀ(x − c) > s h(l) with l = G_e⁻ᵀλ and h the support
function of Ω − c.  A "no" only keeps MPC in control, so it needs no rounding proof; it is
asked to beat its bound by a relative ``EXCLUSION_MARGIN``.  Undecided states go to the
exact conic test, whose minimiser is certified in the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ccgmpc.runtime.checks import DepthCertificate
from ccgmpc.runtime.native import read_only_view
from ccgmpc.sets import CCG

GRADIENT_STEPS = 8
NEWTON_STEPS = 8
EXCLUSION_MARGIN = 1e-9
"""Relative margin of the exclusion test over the rounding of its few dot products."""
SHAVE = 1e-11
"""The candidate is sought for depth ≤ s(1 − SHAVE), so that the certificate's rounding
allowance (about 2·10⁻¹² relative on the default build) fits below s."""

_EPS = float(np.finfo(float).eps)


def _row_norm(M: np.ndarray) -> float:
    """max_i Σ_j |M_ij| as computed (the ∞-norm)."""
    return float(np.abs(M).sum(axis=1).max(initial=0.0))


def lqr_tolerance(F: CCG, tol: float, A: np.ndarray, B: np.ndarray, K: np.ndarray) -> float:
    """τ_c ≤ ``tol``: a depth tolerance under which x ∈ c + (1 + τ_c)(F − c) and u = fl(−K x)
    give A x + B u + d ∈ F for every d ∈ D, given the build's claim A_cl F ⊕ D ⊕ δ·B∞ ⊆ F
    (A_cl = A − B K) with δ = τ ‖A_cl‖∞ ‖G‖∞ (docs/design.md, "Handover tolerance").

    With N_G = ‖G‖∞, N_A = ‖A − B K‖∞ bracketed as N⁻ ≤ N ≤ N⁺ for any floating-point
    evaluation (the build's included; N_A⁻ allows for two roundings of A − B K, the build's
    and this one), δ⁻ = τ N_G⁻ N_A⁻ (1 − 4 eps) ≤ δ, the rounding of
    u and of the build's A_cl bounded by ε_u = (‖B‖∞ n·eps ‖K‖∞ + e_cl) x_max
    (x_max = ‖c‖∞ + 2 N_G ≥ ‖x‖∞ when the depth is at most 2, e_cl = (m + 1)·eps·‖|A| +
    |B||K|‖∞ ≥ ‖fl(A − B K) − (A − B K)‖∞) and k = 1 (2 when F has equality rows, whose
    scaling needs a central point):

        τ_c = min(tol, (δ⁻ − ε_u) / (k N_A⁺ N_G⁺)),

    rounded down, and 0 when δ⁻ ≤ ε_u; ``nan`` (no handover) for that case or a bad tol.
    Proof in docs/runtime.md ("The handover certificate").
    """
    n_x, n_u = B.shape
    A_cl = A - B @ K
    spread = np.abs(A) + np.abs(B) @ np.abs(K)
    err = (n_u + 1) * _EPS * _row_norm(spread) * (1 + (n_x + n_u + 4) * _EPS)
    n_a = _row_norm(A_cl)
    a_hi = (n_a * (1 + (n_x + 2) * _EPS) + err) * (1 + 2 * _EPS)
    a_lo = (n_a * (1 - (n_x + 2) * _EPS) - 2 * err) * (1 - 2 * _EPS)
    n_g = _row_norm(F.G)
    g_hi = n_g * (1 + (F.n_generators + 2) * _EPS)
    g_lo = n_g * (1 - (F.n_generators + 2) * _EPS)
    delta_lo = tol * g_lo * a_lo * (1 - 4 * _EPS)
    x_max = (float(np.abs(F.c).max(initial=0.0)) + 2 * g_hi) * (1 + 4 * _EPS)
    eps_u = _row_norm(B) * _row_norm(K) * x_max * n_x * _EPS * (1 + (n_x + n_u + 8) * _EPS)
    eps_u += err * x_max * (1 + 4 * _EPS)
    k = 2.0 if F.n_constraints else 1.0
    if not (math.isfinite(tol) and tol >= 0 and delta_lo > eps_u):
        return math.nan
    return min(tol, (delta_lo - eps_u) * (1 - 4 * _EPS) / (k * a_hi * g_hi))


class HandoverCertificate:
    """The certified test depth(x) ≤ 1 + τ_c for the terminal set F (module docstring).

    ``tol`` is τ_c of :func:`lqr_tolerance`, adjusted so that ``limit = 1 + tol`` holds
    exactly in floating point; ``accepts(x, ξ̃)`` is True only if the
    :class:`~ccgmpc.runtime.checks.DepthCertificate` bound from the candidate ξ̃ is ≤ limit.
    Without a usable τ_c (or without a certified right inverse of [G; A]) nothing is
    accepted and MPC keeps control.
    """

    def __init__(self, F: CCG, tol: float, A: np.ndarray, B: np.ndarray, K: np.ndarray) -> None:
        self.depth = DepthCertificate(F)
        tau = lqr_tolerance(F, tol, A, B, K)
        limit = 1.0 + tau if tau == tau else -math.inf
        if limit - 1.0 > tau:
            limit = math.nextafter(limit, 0.0)
        self.limit = limit
        self.tol = limit - 1.0

    def accepts(self, x: np.ndarray, xi: np.ndarray) -> bool:
        """True only if the candidate ξ̃ certifies depth(x) ≤ 1 + τ_c."""
        return self.depth.bound(x, xi, self.limit) <= self.limit


def _least_squares_step(Hf: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The least-squares step d of the free columns Hf (n × f) towards the residual r:
    (HfᵀHf)⁻¹Hfᵀr when f ≤ n, else the least-norm solution Hfᵀ(HfHfᵀ)⁻¹r of Hf d = r.  With
    more free entries than rows, as for a terminal set of 171 box generators in ℝ⁹, the
    normal equations are singular.  LinAlgError when the system is singular."""
    if Hf.shape[1] <= Hf.shape[0]:
        return np.linalg.solve(Hf.T @ Hf, Hf.T @ r)
    return Hf.T @ np.linalg.solve(Hf @ Hf.T, r)


@dataclass(frozen=True, eq=False)
class BoxEllipsoidConstants:
    """The data of :class:`BoxEllipsoidTest` for Ω = c + G_l ξ_l + G_e ξ_e (module docstring;
    arrays read-only): ``c``; ``lin`` the generator indices of ξ_l (the ℓ∞ blocks) and
    ``e`` the slice of ξ_e (the ℓ2 block); ``G_l``, ``G_e_inv`` = G_e⁻¹, ``H`` = G_e⁻¹ G_l and
    ``H_pinv`` = H⁺ (the start clip(H⁺y, −1, 1)); ``step`` = 1/‖H‖₂², the projected-gradient
    step.  The iteration counts and margins are the module's constants."""

    c: np.ndarray
    lin: np.ndarray
    e: slice
    G_l: np.ndarray
    G_e_inv: np.ndarray
    H: np.ndarray
    H_pinv: np.ndarray
    step: float


class BoxEllipsoidTest:
    """The certified inclusion and the exclusion of the module docstring for one set."""

    def __init__(self, F: CCG) -> None:
        if not self.applies(F):
            raise ValueError("the set is not a zonotope plus one full-dimensional ellipsoid")
        ((_, e),) = [(k, sl) for k, sl in F.blocks() if k == "l2"]
        lin = np.concatenate([np.arange(sl.start, sl.stop) for k, sl in F.blocks() if k == "linf"])
        Ge_inv = np.linalg.inv(F.G[:, e])
        self._c = F.c
        self._e = e
        self._lin = lin.astype(int)
        self._Gl = np.ascontiguousarray(F.G[:, self._lin])
        self._Ge_inv = Ge_inv
        self._H = Ge_inv @ self._Gl
        self._H_pinv = np.linalg.pinv(self._H)
        self._step = 1.0 / max(float(np.linalg.norm(self._H, 2)) ** 2, 1e-300)
        self._depth = DepthCertificate(F)
        self._n_g = F.n_generators

    def constants(self) -> BoxEllipsoidConstants:
        """The test's data (:class:`BoxEllipsoidConstants`)."""
        return BoxEllipsoidConstants(
            read_only_view(np.asarray(self._c, dtype=float)), read_only_view(self._lin), self._e,
            read_only_view(self._Gl), read_only_view(self._Ge_inv), read_only_view(self._H),
            read_only_view(self._H_pinv), self._step,
        )  # fmt: skip

    @staticmethod
    def applies(F: CCG) -> bool:
        """True for an unconstrained CCG with ℓ∞ blocks and exactly one square invertible
        ℓ2 block."""
        l2 = [sl for k, sl in F.blocks() if k == "l2"]
        if not F.is_unconstrained or len(l2) != 1 or l2[0].stop - l2[0].start != F.dim:
            return False
        return bool(np.linalg.matrix_rank(F.G[:, l2[0]]) == F.dim)

    def __call__(self, x: np.ndarray) -> bool:
        """True only if x is certified to lie in the set (depth ≤ 1, rounding included)."""
        return self.decide(x, 1.0) is True

    def decide(self, x: np.ndarray, scale: float) -> bool | None:
        """True if depth(x) ≤ ``scale`` is certified, False if depth(x) > ``scale`` is shown
        (the exclusion of the module docstring), None if neither."""
        w = x - self._c
        y_scale = (self._Ge_inv @ w) / scale
        target = scale * (1.0 - SHAVE)
        y = y_scale / (1.0 - SHAVE)
        xi, r, rr = self._gradient(y)
        if rr <= 1.0 and self._certified(x, w, xi, target, scale):
            return True
        if self._excludes(y_scale, r, rr):
            return False
        xi, r, rr = self._newton(y, xi)
        if self._certified(x, w, xi, target, scale):
            return True
        return False if self._excludes(y_scale, r, rr) else None

    def _gradient(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(ξ_l, r, ‖r‖²): projected gradient from clip(H⁺y), stopping once ‖r‖ ≤ 1."""
        H, lo, hi = self._H, np.maximum, np.minimum
        xi = lo(hi(self._H_pinv @ y, 1.0), -1.0)
        for _ in range(GRADIENT_STEPS):
            r = y - H @ xi
            rr = float(r @ r)
            if rr <= 1.0:
                return xi, r, rr
            xi += self._step * (r @ H)
            lo(hi(xi, 1.0, out=xi), -1.0, out=xi)
        r = y - H @ xi
        return xi, r, float(r @ r)

    def _newton(self, y: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(ξ_l, r, ‖r‖²) after the primal active-set method for the box: the working set W
        holds entries fixed at a bound (first those whose gradient pushes outward); each
        step solves the least-squares problem in the other entries and moves towards its
        solution until an entry meets a bound (which joins W); after a full step the entry
        of W whose gradient pushes inward the most leaves W, and none leaving means the
        minimiser.  The step is :func:`_least_squares_step`.  At most ``NEWTON_STEPS``
        solves."""
        H = self._H
        xi = xi.copy()
        push = H.T @ (y - H @ xi)
        fixed = ((xi >= 1.0) & (push >= 0.0)) | ((xi <= -1.0) & (push <= 0.0))
        for _ in range(NEWTON_STEPS):
            free = ~fixed
            if free.any():
                Hf = H[:, free]
                try:
                    d = _least_squares_step(Hf, y - H @ xi)
                except np.linalg.LinAlgError:
                    break
                xf = xi[free]
                with np.errstate(divide="ignore", invalid="ignore"):
                    room = np.where(d > 0, (1.0 - xf) / d, np.where(d < 0, (-1.0 - xf) / d, np.inf))
                block = int(np.argmin(room))
                if room[block] < 1.0:
                    xf = xf + room[block] * d
                    xf[block] = 1.0 if d[block] > 0 else -1.0
                    xi[free] = np.clip(xf, -1.0, 1.0)
                    fixed[np.flatnonzero(free)[block]] = True
                    continue
                xi[free] = np.clip(xf + d, -1.0, 1.0)
            push = H.T @ (y - H @ xi)
            inward = np.where(fixed, -np.sign(xi) * push, -np.inf)
            leave = int(np.argmax(inward))
            if not inward[leave] > 0.0:
                break
            fixed[leave] = False
        r = y - H @ xi
        return xi, r, float(r @ r)

    def _certified(
        self, x: np.ndarray, w: np.ndarray, xi: np.ndarray, target: float, scale: float
    ) -> bool:
        """The candidate (t ξ_l, G_e⁻¹(x − c − G_l t ξ_l)), t = ``target``, certifies
        depth(x) ≤ ``scale``."""
        full = np.empty(self._n_g)
        xl = target * xi
        full[self._lin] = xl
        full[self._e] = self._Ge_inv @ (w - self._Gl @ xl)
        return self._depth.bound(x, full, scale) <= scale

    def _excludes(self, y: np.ndarray, r: np.ndarray, rr: float) -> bool:
        """λᵀy > (1 + ‖Hᵀλ‖₁)(1 + ``EXCLUSION_MARGIN``) for λ = r/‖r‖."""
        if not rr > 1.0:
            return False
        lam = r / math.sqrt(rr)
        bound = 1.0 + float(np.abs(self._H.T @ lam).sum())
        return float(lam @ y) > bound * (1.0 + EXCLUSION_MARGIN)
