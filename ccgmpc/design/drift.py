"""A necessary condition for any robust design of a triple integrator: the drift check.

For the quadrotor model the acceleration obeys a⁺ = a + Ts u + d_a with
u ∈ U = {‖u‖₂ ≤ r_U} and d_a the acceleration part of d ∈ D, whatever p and v
are: the acceleration rows of (A, B) are [0, 0, I] and Ts·I.  Drag does not
change them (v̇ = a − K_d v, ȧ = u: drag acts on v only), so the check below
holds with drag unchanged; it is skipped for a model whose acceleration rows
differ.  If some vertex v of D_a lies outside Ts·U, then with l = v/‖v‖ an
adversary raises lᵀa by at least ‖v‖ − Ts r_U > 0 every step whatever the
controller does, so no bounded set is robustly invariant and no robust design
exists.  Conversely D_a ⊆ Ts·U is only necessary, not sufficient; the
terminal-set claims decide the rest.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ccgmpc.data.certificate import Claim
from ccgmpc.sets.zonotope import zonotope_vertices

if TYPE_CHECKING:
    from ccgmpc.design.model import Model

DRIFT_CLAIM = "spec.drift"
DECOUPLED_ATOL = 1e-12
"""Largest deviation admitted of the acceleration rows of (A, B) from [0, 0, I] and Ts·I."""


def drift_claim(model: Model) -> Claim | None:
    """The claim D_a ⊆ Ts·U with margin (Ts r_U − max_v ‖v‖) / (Ts r_U), v ∈ vert D_a.

    ``None`` when the model has no acceleration group, no disturbance, or
    acceleration rows other than a⁺ = a + Ts u (module docstring).  The maximum
    of the convex function ‖·‖ over the zonotope D_a is attained at one of the
    points enumerated by :func:`zonotope_vertices`, so the margin is exact.
    """
    acc = model.groups.get("acceleration")
    if acc is None or model.D.n_generators == 0 or not _acceleration_decoupled(model):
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


def _acceleration_decoupled(model: Model) -> bool:
    """The acceleration rows of (A, B) are ([0, 0, I], Ts·I) to :data:`DECOUPLED_ATOL`."""
    rows = list(model.groups["acceleration"])
    A_a, B_a = model.A[rows], model.B[rows]
    deviation = max(
        np.abs(A_a - np.eye(model.n_x)[rows]).max(),
        np.abs(B_a - model.Ts * np.eye(len(rows))).max(),
    )
    return bool(deviation <= DECOUPLED_ATOL)
