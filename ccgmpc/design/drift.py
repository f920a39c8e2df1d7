"""A necessary condition for any robust design of a triple integrator: the drift check.

For the quadrotor model the acceleration obeys a⁺ = a + Ts u + d_a with
u ∈ U = {‖u‖₂ ≤ r_U} and d_a the acceleration part of d ∈ D.  If some vertex
v of D_a lies outside Ts·U, then with l = v/‖v‖ an adversary raises lᵀa by at
least ‖v‖ − Ts r_U > 0 every step whatever the controller does, so no bounded
set is robustly invariant and no robust design exists.  Conversely D_a ⊆ Ts·U
is only necessary, not sufficient; the terminal-set claims decide the rest.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ccgmpc.data.certificate import Claim
from ccgmpc.sets.zonotope import zonotope_vertices

if TYPE_CHECKING:
    from ccgmpc.design.model import Model

DRIFT_CLAIM = "spec.drift"


def drift_claim(model: Model) -> Claim | None:
    """The claim D_a ⊆ Ts·U with margin (Ts r_U − max_v ‖v‖) / (Ts r_U), v ∈ vert D_a.

    ``None`` when the model has no acceleration group or no disturbance.  The
    maximum of the convex function ‖·‖ over the zonotope D_a is attained at one
    of the points enumerated by :func:`zonotope_vertices`, so the margin is exact.
    """
    acc = model.groups.get("acceleration")
    if acc is None or model.D.n_generators == 0:
        return None
    Da = model.D.project(list(acc))
    worst = float(np.linalg.norm(zonotope_vertices(Da), axis=1).max())
    authority = model.Ts * model.r_U
    return Claim.from_margin(
        DRIFT_CLAIM,
        "the input can undo the disturbance on the acceleration each step (D_a ⊆ Ts·U)",
        "vertex enumeration of D_a against the ball Ts·U",
        (authority - worst) / authority,
        f"disturbance moves the acceleration by up to {worst:.3f} m/s² per step; "
        f"the input moves it back by at most Ts·r_U = {authority:.3f} m/s²",
    )
