"""Cheap sufficient tests for x ∈ X_0 and for x ∉ X_0 when X_0 is a zonotope plus an ellipsoid.

The certified terminal set Ω_k = F_k ⊕ A_clᵏ Ω₀ is, as a CCG without equality
rows, c + G_l ξ_l + G_e ξ_e with ‖ξ_l‖∞ ≤ 1 (the generators of F_k) and
‖ξ_e‖₂ ≤ 1 (the ellipsoid A_clᵏ Ω₀, G_e square and invertible).  With
y = G_e⁻¹(x − c) and H = G_e⁻¹ G_l,

    x ∈ Ω_k  ⇔  min_{‖ξ_l‖∞ ≤ 1} ‖y − H ξ_l‖₂ ≤ 1,

a six-variable box-constrained least-squares problem on the Phantom spec.  Any
box-feasible ξ_l with ‖y − H ξ_l‖₂ ≤ 1 proves membership (then ξ_e = y − H ξ_l
is a valid ℓ2 block), so the test tries the clipped least-squares point
clip(H⁺y, −1, 1) and a few projected-gradient steps from it; each costs two
small matrix–vector products.

**Exclusion, from the same iterate.**  For ρ > 0 and any unit λ (weak duality of the
box-constrained least-squares problem, ‖v‖₂ ≥ λᵀv and λᵀHξ ≤ ρ‖Hᵀλ‖₁ on the box),

    min_{‖ξ_l‖∞ ≤ ρ} ‖y − H ξ_l‖₂  ≥  λᵀy − ρ‖Hᵀλ‖₁,

and x − c ∈ ρ(Ω_k − c) iff that minimum is at most ρ.  So λᵀy > ρ(1 + ‖Hᵀλ‖₁) proves
that x lies outside Ω_k scaled by ρ about c, i.e. that its membership depth exceeds
ρ; :meth:`BoxEllipsoidTest.decide` uses λ = r/‖r‖ with the last residual r, which is
the dual optimum when ξ_l is the primal one.  In terms of x this is the separating
hyperplane lᵀ(x − c) > ρ h(l) with l = G_e⁻ᵀλ and h the support function of Ω_k − c.
Undecided states (neither certificate found) go to the exact conic test, the last
resort.
"""

from __future__ import annotations

import numpy as np

from ccgmpc.sets import CCG

GRADIENT_STEPS = 8
EXCLUSION_MARGIN = 1e-9
"""Relative margin of the exclusion test over the rounding of its few dot products."""


class BoxEllipsoidTest:
    """The sufficient test of the module docstring for one set; see :meth:`applies`."""

    def __init__(self, F: CCG) -> None:
        if not self.applies(F):
            raise ValueError("the set is not a zonotope plus one full-dimensional ellipsoid")
        ((_, e),) = [(k, sl) for k, sl in F.blocks() if k == "l2"]
        lin = np.concatenate([np.arange(sl.start, sl.stop) for k, sl in F.blocks() if k == "linf"])
        Ge_inv = np.linalg.inv(F.G[:, e])
        self._c = F.c
        self._Ge_inv = Ge_inv
        self._H = Ge_inv @ F.G[:, lin.astype(int)]
        self._H_pinv = np.linalg.pinv(self._H)
        self._step = 1.0 / max(float(np.linalg.norm(self._H, 2)) ** 2, 1e-300)

    @staticmethod
    def applies(F: CCG) -> bool:
        """True for an unconstrained CCG with ℓ∞ blocks and exactly one square invertible
        ℓ2 block."""
        l2 = [sl for k, sl in F.blocks() if k == "l2"]
        if not F.is_unconstrained or len(l2) != 1 or l2[0].stop - l2[0].start != F.dim:
            return False
        return bool(np.linalg.matrix_rank(F.G[:, l2[0]]) == F.dim)

    def __call__(self, x: np.ndarray) -> bool:
        """True only if x is shown to lie in the set (sufficient, never sampled)."""
        return self.decide(x, np.inf) is True

    def decide(self, x: np.ndarray, scale: float) -> bool | None:
        """True if x is shown to lie in the set, False if shown to have a membership depth
        above ``scale`` (> 1; the exclusion of the module docstring, with a relative
        rounding margin of ``EXCLUSION_MARGIN``), None if neither is shown."""
        y = self._Ge_inv @ (x - self._c)
        xi = np.clip(self._H_pinv @ y, -1.0, 1.0)
        for _ in range(GRADIENT_STEPS + 1):
            r = y - self._H @ xi
            rr = float(r @ r)
            if rr <= 1.0:
                return True
            xi = np.clip(xi + self._step * (self._H.T @ r), -1.0, 1.0)
        lam = r / np.sqrt(rr)
        bound = scale * (1.0 + float(np.abs(self._H.T @ lam).sum()))
        return False if float(lam @ y) > bound * (1.0 + EXCLUSION_MARGIN) else None
