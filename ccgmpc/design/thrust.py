"""The thrust claim: the roll/pitch rates stay within Ω wherever the certificate can take x.

By differential flatness (eq. 4.8) the roll/pitch rate is ‖(p, q)‖ = (m/T) ‖u⊥‖ ≤
‖u‖ / ‖a_T‖, a_T = a − (0, 0, g) the thrust acceleration and T = m ‖a_T‖.  With
u ∈ U = {‖u‖ ≤ r_U} the rate is at most Ω whenever

    ‖a_T‖ ≥ r_U / Ω        (= T̃/m for the jerk bound r_U = T̃Ω/m of eq. 4.9),

which X does not imply (its acceleration ball ‖a_T‖ ≤ Tmax/m has no lower
bound).  The closed loop keeps x in S_0 ∪ … ∪ S_J (the robust sequence), so the
claim is min_m min {‖a_T‖ : x ∈ S_m} ≥ r_U/Ω.  Each inner minimum is a
second-order cone program over the CCG S_m = {G ξ + c : A ξ = b, ξ ∈ C}:

    min t   s.t.   ‖E (G ξ + c) − c_g‖₂ ≤ t,   A ξ = b,   ‖ξ_b‖ ≤ 1 per block,

E the acceleration rows and c_g = (0, 0, g).  Clarabel's dual objective is a
lower bound on the minimum by weak duality (any dual-feasible point bounds the
primal from below), so the certified value is min(dual objective, primal value)
minus a slack of 1e-7 relative for the dual residual.  For a planar model (two
axes at constant altitude) a_T = (a_x, a_y, −g) and ‖a_T‖ = √(‖a‖² + g²).

The thrust floor.  The set of states with ‖a_T‖ ≥ r_U/Ω is not convex, but
‖a_T‖ ≥ |g − a_z| ≥ g − a_z, so the half-space

    H = {x : a_z ≤ g − r_U/Ω − δ},   δ = ``FLOOR_MARGIN``,

lies inside it.  The robust sequence is cut by H (:func:`thrust_floor`), and
g − sup {a_z : x ∈ S_m}, with the supremum bounded from above by a support
function with its dual bound (:func:`ccgmpc.sets.halfspace.support_bound`), is a
second sound lower bound on min ‖a_T‖ over S_m; the claim takes the larger of
the two.  δ keeps the claim's margin above the solver error of that bound.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import clarabel
import numpy as np
import scipy.sparse as sp

from ccgmpc.data.certificate import Claim
from ccgmpc.design.reference import upward_reach, vehicle_input_radius
from ccgmpc.sets import CCG, HalfSpace
from ccgmpc.sets._conic import SOLVED, _block_rows
from ccgmpc.sets.halfspace import support_bound
from ccgmpc.sets.solver import clarabel_settings

if TYPE_CHECKING:
    from ccgmpc.design.model import Model

THRUST_CLAIM = "thrust.rate_bound"
DUAL_SLACK = 1e-7
"""Relative slack subtracted from the dual objective (its residual is ~1e-8)."""
FLOOR_MARGIN = 1e-4
"""δ (m/s²): the thrust floor a_z ≤ g − r_U/Ω − δ sits this far inside the claim's bound."""


def thrust_floor(model: Model) -> tuple[HalfSpace, ...]:
    """(H,) with H = {x : a_z ≤ g − r_U/Ω − δ − W − a_v} for a three-axis vehicle with a
    rate limit Ω, else () (module docstring, "The thrust floor").

    W is the bound |â|∞ ≤ W of the external-acceleration estimate and a_v the vertical
    acceleration a moving reference uses (0 without them): the sets hold the error
    state, whose true acceleration e_a + ā − â has a_z at most a_v + W higher
    (:func:`~ccgmpc.design.reference.upward_reach`); the rate bound uses r_U + r_j, the radius
    the total jerk u = j̄ + u_e stays in (:func:`~ccgmpc.design.reference.vehicle_input_radius`).
    """
    v = model.vehicle
    rows = model.groups.get("acceleration", ())
    if v is None or v.max_rate is None or len(rows) != 3:
        return ()
    reach, radius = upward_reach(model), vehicle_input_radius(model)
    normal = np.zeros(model.n_x)
    normal[rows[2]] = 1.0
    return (HalfSpace(normal, float(v.g) - radius / v.max_rate - FLOOR_MARGIN - reach),)


def min_norm_bounds(S: CCG, rows: Sequence[int], center: np.ndarray) -> tuple[float, float]:
    """(lower, primal): lower ≤ min {‖x[rows] − center‖ : x ∈ S} ≤ primal (module docstring).

    ``lower`` is −inf when the solver reports no solution (nothing is certified)
    and +inf for an empty S.
    """
    E = np.asarray(S.G)[list(rows)]
    offset = np.asarray(S.c)[list(rows)] - np.asarray(center, dtype=float)
    n_xi = S.n_generators
    block_rows, block_rhs, block_cones = _block_rows(S.cones, n_xi, None)
    pad = sp.csc_matrix((sum(r.shape[0] for r in block_rows), 1))
    soc = np.zeros((1 + E.shape[0], n_xi + 1))
    soc[0, -1] = -1.0
    soc[1:, :n_xi] = -E
    parts = [sp.csc_matrix(soc), sp.hstack([sp.vstack(block_rows), pad])]
    rhs = [np.r_[0.0, offset], *block_rhs]
    cones = [clarabel.SecondOrderConeT(1 + E.shape[0]), *block_cones]
    if S.n_constraints:
        parts.insert(0, sp.csc_matrix(np.hstack([S.A, np.zeros((S.n_constraints, 1))])))
        rhs.insert(0, S.b)
        cones.insert(0, clarabel.ZeroConeT(S.n_constraints))
    q = np.r_[np.zeros(n_xi), 1.0]
    solver = clarabel.DefaultSolver(
        sp.csc_matrix((n_xi + 1, n_xi + 1)), q, sp.vstack(parts).tocsc(), np.concatenate(rhs),
        cones, clarabel_settings(),
    )  # fmt: skip
    sol = solver.solve()
    if sol.status in (clarabel.SolverStatus.PrimalInfeasible,):
        return np.inf, np.inf
    if sol.status not in SOLVED:
        return -np.inf, np.inf
    primal = max(float(sol.obj_val), 0.0)
    dual = float(sol.obj_val_dual)
    lower = min(dual, primal) - DUAL_SLACK * max(1.0, abs(primal))
    return max(lower, 0.0), primal


def min_thrust_acceleration(model: Model, sets: Sequence[CCG]) -> tuple[float, float, int]:
    """(certified lower bound, primal value, index m of the minimising set) of
    min ‖a_T‖ over the union of ``sets``: per set the larger of the SOCP's dual bound
    and, with three axes, g − (upper bound on sup a_z) (module docstring)."""
    assert model.vehicle is not None
    g = float(model.vehicle.g)
    rows = model.groups["acceleration"]
    planar = len(rows) == 2
    center = np.zeros(2) if planar else np.array([0.0, 0.0, g])
    best = (np.inf, np.inf, 0)
    vertical = np.zeros(model.n_x)
    vertical[rows[-1]] = 1.0
    for m, S in enumerate(sets):
        lower, primal = min_norm_bounds(S, rows, center)
        if planar:
            lower, primal = float(np.hypot(lower, g)), float(np.hypot(primal, g))
        else:
            lower = max(lower, g - support_bound(S, vertical))
        if lower < best[0]:
            best = (lower, primal, m)
    return best


def thrust_certificate(model: Model, sets: Sequence[CCG]) -> tuple[list[Claim], tuple[str, ...]]:
    """The claim ‖a_T‖ ≥ r_U/Ω on S_0 ∪ … ∪ S_J when it is certified, else a note saying
    it is not, with the minimum thrust found (nothing when the spec has no vehicle or no Ω).

    A failed claim is a note, not a failed claim: the MPC's certificate (constraints
    and recursive feasibility under D) does not depend on it, and a robust build
    holds no failed claims.
    """
    v = model.vehicle
    if v is None or v.max_rate is None or "acceleration" not in model.groups:
        return [], ()
    threshold = vehicle_input_radius(model) / v.max_rate
    lower, primal, m = min_thrust_acceleration(model, sets)
    last = len(sets) - 1
    if v.mass is not None:
        found = (
            f"min thrust over S_0 … S_{last} ≥ {v.mass * lower:.4g} N (≈ {v.mass * primal:.4g} N "
            f"attained in S_{m}), T̃ = {v.mass * threshold:.4g} N"
        )
    else:
        found = f"min ‖a_T‖ over S_0 … S_{last} ≥ {lower:.4g} m/s² (≈ {primal:.4g} in S_{m})"
    if lower < threshold:
        return [], (
            f"{THRUST_CLAIM} NOT certified: {found}; where T < T̃ the roll/pitch rate of the "
            "jerk can reach (T̃/T)·Ω > Ω (eq. 4.9)",
        )
    claim = Claim.from_margin(
        THRUST_CLAIM,
        f"roll/pitch rates ≤ Ω on S_0 … S_{last}: ‖a − (0,0,g)‖ ≥ r_U/Ω "
        f"= {threshold:.4g} m/s² (eq. 4.8–4.9)",
        "min ‖a_T‖ over each S_m: SOCP dual bound, or g − sup a_z by a support-function bound "
        "(weak duality), whichever is larger",
        lower - threshold,
        found,
    )
    return [claim], ()
