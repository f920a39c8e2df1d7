"""What a moving reference consumes: the tightened X and U of the error dynamics, and claims.

The vehicle flies x = x̄ + e with x̄ an exact model trajectory, x̄⁺ = A x̄ + B j̄, and
u = j̄ + u_e (docs/flight.md, "A reference with velocity").  The reference's budget
(:class:`ReferenceBudget`) bounds what x̄ and j̄ use,

    ‖(v̄_x, v̄_y)‖ ≤ V_h,  |v̄_z| ≤ V_v,
    ā ∈ Ā = {‖(ā_x/a_h, ā_y/a_h, ā_z/a_v)‖ ≤ 1},   a_h = A_h + max(K_x, K_y) V_h,
                                                  a_v = A_v + K_z V_v,
    ‖j̄‖₂ ≤ r_j,

ā being the model's acceleration state, which holds the drag-compensating part
K_d v̄ on top of the path acceleration (A_h, A_v bound the latter).  Ā is an
ellipsoid of revolution, not the cylinder {‖ā_xy‖ ≤ a_h} × [−a_v, a_v]: a climb at
the vertical limit uses all of a_v, but then its horizontal acceleration is small,
and the cylinder's corner (both at once), which no leg needs, is what bounded the
thrust left for the error.  The error then has to live in

    U_e = U ⊖ B(r_j) = B(r_U − r_j)                      (a ball minus a ball),
    V_e = V ⊖ box(V_h, V_h, V_v)                          (box minus box, exact),
    𝔸_e ⊆ 𝔸 ⊖ (Ā ⊕ 𝕎)                                     (𝕎 = box(W), the estimate's),

so that u ∈ U, v ∈ V and the true acceleration e_a + ā − â ∈ 𝔸 for every reference
and estimate within their budgets: the tightenings of the estimate and of the
reference add.

**The polytope Ā_Π ⊇ Ā** (:func:`reference_vertices`).  Let Σ be the regular polygon
of :data:`PROFILE` vertices circumscribing the unit disc with an edge tangent at its
top and bottom, and Π the regular polygon of :data:`POLYGON` vertices circumscribing
the unit disc, one vertex at 45° (:func:`polygon`).  Ā_Π is the hull of the points
(|h| a_h q, z a_v) for the vertices (h, z) of Σ and q of Π.  It holds Ā: for
ā ∈ Ā write (‖ā_xy‖/a_h, ā_z/a_v) = Σ_i λ_i (h_i, z_i), a convex combination of Σ's
vertices, and u = ā_xy/‖ā_xy‖; then ā = Σ_i λ_i (h_i a_h u, z_i a_v) and each
h_i a_h u lies in the disc of radius |h_i| a_h, inside |h_i| a_h Π.

𝔸_e is the ball B(o, r), o = (0, 0, s): with 𝔸 = B((0, 0, g), ρ),

    B(o, r) ⊕ Ā_Π ⊕ (−𝕎) ⊆ 𝔸  ⟺  r ≤ ρ − f(s),  f(s) = max_{t} ‖t + o − (0, 0, g)‖

over the vertex sums t of Ā_Π ⊕ (−𝕎) (a convex function's maximum over a polytope is
at a vertex).  The build takes the s ∈ [0, g] that maximises the horizontal room at
hover r(s)² − s² (a bounded scalar search; any s is sound, the claim below checks the
result).  It needs r(s) > s (hover e = 0 inside 𝔸_e); otherwise no budget of this size
fits the vehicle's thrust.  Every radius keeps :data:`ROUNDING_ROOM` relative room for
the sound containment checks below.

Claims (:func:`reference_claims`), each decided against the untightened sets:

``reference.input``     U_e ⊕ B(r_j) ⊆ U  (the norm bound of a sum of balls is the sum
                        of the radii: exact)
``reference.velocity``  V_e ⊕ box(V_h, V_h, V_v) ⊆ V  (exact support functions)
``reference.thrust``    X_a ⊕ Ā_Π ⊕ (−𝕎) ⊆ 𝔸: the max of the convex ‖· − c‖ over the
                        polytope Ā_Π ⊕ (−𝕎) is attained at a vertex, a vertex of Ā_Π plus
                        one of 𝕎, so the claim is X_a + t ⊆ 𝔸 for those translates t;
                        X_a and 𝔸 are balls, so each containment is the exact distance
                        ‖o + t − c‖ + r ≤ ρ.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import minimize_scalar

from ccgmpc.data.certificate import Claim
from ccgmpc.data.design import ReferenceLimits
from ccgmpc.sets import CCG
from ccgmpc.sets.norms import containment_margin, norm_blocks

if TYPE_CHECKING:
    from ccgmpc.design.model import Model
    from ccgmpc.design.spec import Vehicle

ROUNDING_ROOM = 1e-9
"""Relative room every tightened radius and half-width leaves for the sound checks."""
POLYGON = 16
"""Vertices of the regular polygon Π circumscribing the disc of ā_xy (one at 45°)."""
PROFILE = 32
"""Vertices of the polygon Σ circumscribing Ā's (horizontal, vertical) profile."""

FIXES = {
    "reference.input": "lower reference.jerk below the input radius T̃Ω/m",
    "reference.velocity": "lower reference.speed below vehicle.velocity_max",
    "reference.thrust": "lower reference.speed or reference.acceleration (or the estimate bound)",
}
"""How to repair a spec whose reference claim fails, by claim name."""


@dataclass(frozen=True)
class ReferenceBudget:
    """What the reference may use: ``speed`` (V_h, V_v) m/s, ``acceleration`` (A_h, A_v)
    m/s² of the path (drag compensation comes on top), ``jerk`` r_j m/s³."""

    speed: tuple[float, float]
    acceleration: tuple[float, float]
    jerk: float

    def __post_init__(self) -> None:
        values = (*self.speed, *self.acceleration, self.jerk)
        if len(self.speed) != 2 or len(self.acceleration) != 2:
            raise ValueError("reference speed and acceleration are (horizontal, vertical) pairs")
        if not all(np.isfinite(v) and v >= 0 for v in values):
            raise ValueError(f"the reference budget must be non-negative numbers, got {values}")

    def velocity_box(self) -> np.ndarray:
        """(V_h, V_h, V_v): the box that holds every reference velocity."""
        return np.array([self.speed[0], self.speed[0], self.speed[1]])

    def limits(self, drag: np.ndarray) -> ReferenceLimits:
        """The limits the planner keeps: the speeds, Ā's radii and the jerk."""
        return ReferenceLimits(self.speed, self.acceleration_radii(drag), self.jerk)

    def acceleration_radii(self, drag: np.ndarray) -> tuple[float, float]:
        """(a_h, a_v) of Ā: the path acceleration plus the drag compensation K_d v̄."""
        k = np.zeros(3) if len(drag) == 0 else np.asarray(drag, dtype=float)
        return (
            self.acceleration[0] + float(max(k[0], k[1])) * self.speed[0],
            self.acceleration[1] + float(k[2]) * self.speed[1],
        )


@dataclass(frozen=True)
class ReferenceSets:
    """The error's velocity box half-widths, acceleration ball (centre, radius) and input
    radius of the module docstring."""

    velocity: np.ndarray
    acceleration_center: np.ndarray
    acceleration_radius: float
    input_radius: float

    def acceleration_set(self) -> CCG:
        """𝔸_e = B(o, r)."""
        return CCG.ball(self.acceleration_radius, 3, self.acceleration_center)


def tightened_sets(
    vehicle: Vehicle, budget: ReferenceBudget, drag: np.ndarray, estimate_bound: float = 0.0
) -> ReferenceSets:
    """U_e, V_e and 𝔸_e of the module docstring; ValueError ``<field>: <problem>; <fix>``
    when one would be empty or would not hold hover."""
    if vehicle.acceleration_box is not None:
        raise ValueError(
            "reference: the tightening needs the thrust ball; remove vehicle.acceleration_box"
        )
    velocity = (np.asarray(vehicle.velocity_max, dtype=float) - budget.velocity_box()) * (
        1 - ROUNDING_ROOM
    )
    if np.any(velocity <= 0):
        raise ValueError(
            f"reference.speed: {list(budget.speed)} leaves no velocity for the error under "
            f"vehicle.velocity_max {list(vehicle.velocity_max)}; lower it"
        )
    input_radius = (vehicle.jerk_radius() - budget.jerk) * (1 - ROUNDING_ROOM)
    if input_radius <= 0:
        raise ValueError(
            f"reference.jerk: {budget.jerk:g} m/s³ leaves no input for the error; lower it "
            f"below T̃Ω/m = {vehicle.jerk_radius():.4g} m/s³"
        )
    s, radius = _acceleration_ball(vehicle, budget.acceleration_radii(drag), estimate_bound)
    return ReferenceSets(velocity, np.array([0.0, 0.0, s]), radius, input_radius)


def _acceleration_ball(
    vehicle: Vehicle, radii: tuple[float, float], W: float
) -> tuple[float, float]:
    """(s, r) of 𝔸_e = B((0, 0, s), r) (module docstring)."""
    rho, g = vehicle.acceleration_radius(), vehicle.g
    shifts = translates(radii, W) - np.array([0.0, 0.0, g])

    def radius(s: float) -> float:
        return rho - float(np.linalg.norm(shifts + np.array([0.0, 0.0, s]), axis=1).max())

    def lost_room(s: float) -> float:
        return s * s - max(radius(s), 0.0) ** 2

    found = minimize_scalar(lost_room, bounds=(0.0, g), method="bounded")
    s = float(found.x)
    r = radius(s) * (1 - ROUNDING_ROOM)
    if not r > s:
        raise ValueError(
            f"reference: the thrust ball (Tmax/m = {rho:.4g} m/s²) cannot hold hover under the "
            f"reference's acceleration (a_h, a_v) = ({radii[0]:.3g}, {radii[1]:.3g}) m/s² and "
            f"the estimate bound W = {W:g}; lower reference.speed or reference.acceleration"
        )
    return s, r


def reference_vertices(a_h: float, a_v: float) -> np.ndarray:
    """The vertices (·, 3) of the polytope Ā_Π ⊇ Ā of the module docstring: Σ's vertices
    (h, z) at the angles π/2 + (2k + 1)π/PROFILE, circumradius 1/cos(π/PROFILE) (an edge
    tangent at the top and the bottom), each a ring |h| a_h Π at height z a_v."""
    angles = np.pi / 2 + (2 * np.arange(PROFILE) + 1) * np.pi / PROFILE
    profile = np.column_stack([np.cos(angles), np.sin(angles)]) / np.cos(np.pi / PROFILE)
    rings = [
        np.column_stack([polygon(abs(h) * a_h), np.full(POLYGON, z * a_v)])
        for h, z in profile
        if h > 0
    ]
    return np.vstack(rings)


def translates(radii: tuple[float, float], W: float) -> np.ndarray:
    """The vertex sums t of Ā_Π ⊕ (−𝕎): each vertex of Ā_Π (:func:`reference_vertices`)
    minus each corner of box(W) (the corners only when W > 0)."""
    vertices = reference_vertices(*radii)
    if not W:
        return vertices
    corners = W * np.array(list(product((-1.0, 1.0), repeat=3)))
    return (vertices[:, None, :] - corners[None, :, :]).reshape(-1, 3)


def _translates_margin(X_a: CCG, shifts: np.ndarray, Z: CCG) -> float:
    """min over t of the margin of X_a + t ⊆ Z for balls X_a = B(o, r), Z = B(c, ρ):
    1 − (‖o + t − c‖ + r)/ρ, exact (both balls read by :func:`norm_blocks`)."""
    (o, r), (c, rho) = _ball(X_a), _ball(Z)
    distances = np.linalg.norm(o + shifts - c, axis=1) + r
    return float(1.0 - distances.max() / rho)


def _ball(Z: CCG) -> tuple[np.ndarray, float]:
    """(centre, radius) of a Euclidean ball; ValueError for any other set."""
    blocks = norm_blocks(Z)
    M = blocks[0].M
    if len(blocks) != 1 or blocks[0].kind != "l2" or not np.allclose(M, M[0, 0] * np.eye(Z.dim)):
        raise ValueError(f"reference: the acceleration set must be a Euclidean ball, got {Z!r}")
    return blocks[0].c, float(1.0 / M[0, 0])


def polygon(radius: float) -> np.ndarray:
    """The vertices (POLYGON, 2) of the regular polygon circumscribing the disc of ``radius``,
    one at 45° (the direction of a corner of box(W)): circumradius radius / cos(π/POLYGON)."""
    angles = np.pi / 4 + 2 * np.pi * np.arange(POLYGON) / POLYGON
    return radius / np.cos(np.pi / POLYGON) * np.column_stack([np.cos(angles), np.sin(angles)])


def reference_claims(model: Model, budget: ReferenceBudget) -> list[Claim]:
    """``reference.input``, ``reference.velocity`` and ``reference.thrust`` (module
    docstring) for the model's tightened X and U."""
    from ccgmpc.design.model import acceleration_set

    vehicle = model.vehicle
    if vehicle is None or model.n_x != 9:
        raise ValueError("reference: needs the 3-axis triple integrator with a vehicle")
    vel, acc = list(model.groups["velocity"]), list(model.groups["acceleration"])
    full_input = CCG.ball(vehicle.jerk_radius(), 3)
    input_margin, input_how = containment_margin(model.U + CCG.ball(budget.jerk, 3), full_input)
    velocity_margin, velocity_how = containment_margin(
        model.X.project(vel) + CCG.box(budget.velocity_box()), CCG.box(vehicle.velocity_max)
    )
    a_h, a_v = budget.acceleration_radii(model.drag)
    W = 0.0 if model.estimate is None else model.estimate.bound
    shifts = translates((a_h, a_v), W)
    X_a = model.X.project(acc).reduce()
    thrust_margin = _translates_margin(X_a, shifts, acceleration_set(vehicle, 3))
    return [
        Claim.from_margin(
            "reference.input",
            f"U_e ⊕ B(r_j) ⊆ U: u = j̄ + u_e ∈ U for ‖j̄‖ ≤ r_j = {budget.jerk:g}",
            input_how,
            input_margin,
        ),
        Claim.from_margin(
            "reference.velocity",
            f"V_e ⊕ box(V_h, V_h, V_v) ⊆ V for the reference speed {budget.speed}",
            velocity_how,
            velocity_margin,
        ),
        Claim.from_margin(
            "reference.thrust",
            f"e_a + ā − â ∈ 𝔸 for e ∈ X, ‖(ā_xy/a_h, ā_z/a_v)‖ ≤ 1 (a_h = {a_h:.4g}, "
            f"a_v = {a_v:.4g}) and "
            f"|â|∞ ≤ W = {W:g}",
            f"vertex enumeration of {len(shifts)} translates, exact ball-in-ball distances",
            thrust_margin,
        ),
    ]


def true_state_offsets(model: Model) -> CCG | None:
    """{x − e} on the acceleration rows that reach the thrust: ā − â for ā ∈ Ā (the
    ellipsoid ‖(ā_xy/a_h, ā_z/a_v)‖ ≤ 1, exactly) and |â|∞ ≤ W, as a set on the whole
    state (p and v do not enter the thrust); None with neither a reference nor an
    estimate."""
    W = 0.0 if model.estimate is None else model.estimate.bound
    if model.reference is None and not W:
        return None
    acc = list(model.groups["acceleration"])
    E = np.zeros((model.n_x, len(acc)))
    E[acc, range(len(acc))] = 1.0
    offsets = CCG.box(np.full(len(acc), W)) if W else CCG.point(np.zeros(len(acc)))
    if model.reference is not None:
        a_h, a_v = model.reference.acceleration_radii(model.drag)
        offsets = offsets + CCG.ball(1.0, 3).affine_map(np.diag([a_h, a_h, a_v]))
    return offsets.affine_map(E)


def upward_reach(model: Model) -> float:
    """The most the true a_z = e_a,z + ā_z − â_z exceeds e_a,z: a_v + W (W = 0 without an
    estimate, a_v = 0 without a reference)."""
    W = 0.0 if model.estimate is None else model.estimate.bound
    if model.reference is None:
        return W
    return model.reference.acceleration_radii(model.drag)[1] + W


def vehicle_input_radius(model: Model) -> float:
    """The radius the vehicle's jerk u = j̄ + u_e stays in: r_U + r_j (r_U alone without a
    reference), ≤ T̃Ω/m by ``reference.input``."""
    return model.r_U + (0.0 if model.reference is None else model.reference.jerk)
