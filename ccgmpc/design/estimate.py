"""The claims of an external-acceleration estimate â with |â|∞ ≤ W and |Δâ|∞ ≤ δ per tick.

The controller acts on the error e = x − x̄, x̄ = [r; 0; −â] the equilibrium of
ṗ = v, v̇ = a + â − K_d v, ȧ = u (docs/design.md, "Drag and the
external-acceleration estimate").  The true acceleration is a = e_a − â, so

``estimate.thrust``  e_a − â ∈ 𝔸 for every e_a ∈ X_a and every â ∈ 𝕎 = box(W):
    the max of the convex ‖M(e_a − â − c)‖ over the box 𝕎 is attained at a
    vertex w, so X_a ⊕ (−𝕎) ⊆ 𝔸 iff X_a − w ⊆ 𝔸 for each of the 2^axes
    vertices w; each is decided by :func:`~ccgmpc.sets.norms.containment_margin`
    (exact support functions for a box 𝔸, the sound norm upper bound for a ball).
``estimate.hover``   e = 0 ∈ X (the same containment for the point 0): with
    ``estimate.thrust`` the equilibrium x̄ is admissible for every â ∈ 𝕎.
``estimate.rate``    box(δ) ⊆ D_a: the error dynamics e⁺ = A e + B u + d_e carry
    the step S(â⁺ − â) on the acceleration (S = [0; 0; I]), so the acceleration
    part of D must hold the δ-box.  D of a triple integrator is a box, so this
    holds iff every acceleration half-width, read as exact support functions
    h_D(±e_i), is ≥ δ; the margin is (min_i h_i − δ) / max(min_i h_i, δ).

𝔸 is rebuilt here from the vehicle (:func:`~ccgmpc.design.model.acceleration_set`
without tightening), so the claims check the tightened X the model built
rather than restate its construction.
"""

from __future__ import annotations

from itertools import product
from typing import TYPE_CHECKING

import numpy as np

from ccgmpc.data.certificate import Claim
from ccgmpc.sets import CCG
from ccgmpc.sets.norms import containment_margin

if TYPE_CHECKING:
    from ccgmpc.design.model import Model

FIXES = {
    "estimate.thrust": "lower disturbance.estimate.bound",
    "estimate.hover": "lower disturbance.estimate.bound (hover needs Tmax > m·‖g e₃ + â‖)",
    "estimate.rate": "raise D's acceleration half-widths to at least disturbance.estimate.rate",
}
"""How to repair a spec whose estimate claim fails, by claim name."""


def estimate_claims(model: Model) -> list[Claim]:
    """``estimate.thrust``, ``estimate.hover`` and ``estimate.rate`` (module docstring);
    empty when the model has no estimate."""
    from ccgmpc.design.model import acceleration_set

    estimate, vehicle = model.estimate, model.vehicle
    if estimate is None:
        return []
    assert vehicle is not None
    acc = list(model.groups["acceleration"])
    W, axes = estimate.bound, len(acc)
    true_set = acceleration_set(vehicle, axes)
    X_a = model.X.project(acc)
    corners = W * np.array(list(product((-1.0, 1.0), repeat=axes)))
    fits = [containment_margin(X_a.translate(-w), true_set) for w in corners]
    thrust_margin = min(m for m, _ in fits)
    hover_margin, hover_how = containment_margin(CCG.point(np.zeros(model.n_x)), model.X)
    return [
        Claim.from_margin(
            "estimate.thrust",
            f"e_a − â ∈ 𝔸 for every e ∈ X and |â|∞ ≤ W = {W:g} (the estimate's thrust budget)",
            f"vertex enumeration of box(W), {fits[0][1]}",
            thrust_margin,
        ),
        Claim.from_margin(
            "estimate.hover",
            "e = 0 ∈ X: the shifted equilibrium [r; 0; −â] is admissible for every |â|∞ ≤ W",
            hover_how,
            hover_margin,
        ),
        _rate_claim(model, acc, estimate.rate),
    ]


def _rate_claim(model: Model, acc: list[int], rate: float) -> Claim:
    """box(δ) ⊆ D_a for the box D (module docstring)."""
    eye = np.eye(len(acc))
    h = np.asarray(model.D.project(acc).support(np.vstack([eye, -eye])))
    smallest = float(np.minimum(h[: len(acc)], h[len(acc) :]).min())
    scale = max(smallest, rate)
    return Claim.from_margin(
        "estimate.rate",
        f"box(δ) ⊆ D_a: D holds the estimate's step |Δâ|∞ ≤ δ = {rate:g} on the acceleration",
        "exact support functions of the box D",
        (smallest - rate) / scale if scale > 0 else 0.0,
        f"smallest acceleration half-width of D {smallest:g} m/s², δ = {rate:g} m/s²",
    )
