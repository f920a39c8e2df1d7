"""From a validated :class:`~ccgmpc.design.spec.Spec` to the matrices and sets of the MPC.

For a triple integrator with ``axes`` = 3 (thesis §4.2.1) the state is
x = [p; v; a] ∈ R⁹, a the thrust-plus-gravity acceleration (so the flatness map
and the thrust ball keep their meaning), the input is the jerk u ∈ R³ and, with
Ts the sampling time and K_d = diag(``model.drag``) ⪰ 0 a linear drag,

    ṗ = v,  v̇ = a − K_d v,  ȧ = u,   (A, B) its zero-order hold over Ts
    A = [[I, Ts I, Ts²/2 I], [0, I, Ts I], [0, 0, I]],
    B = [Ts³/6 I; Ts²/2 I; Ts I]                    for K_d = 0 (eq. 4.3)

    X = P × V × 𝔸,  P = box(p_max), V = box(v_max)                (eq. 4.4, 4.7)
    𝔸 = {a : ‖a − (0, 0, g)‖₂ ≤ Tmax/m}                          (eq. 4.5–4.6)
    U = {u : ‖u‖₂ ≤ T̃Ω/m}                                         (eq. 4.9–4.10)
    D = {[0; 0; diag(Dmax) θ] : ‖θ‖∞ ≤ 1}                          (eq. 4.11)

or, with ``disturbance.box``, D = box(h_p) × box(h_v) × box(h_a) on the whole
state, zero half-widths contributing no generator.

With ``axes`` = 2 the motion is horizontal at constant altitude, so the
acceleration set is the slice a_z = 0 of the ball of eq. 4.5:
{a ∈ R² : ‖a‖₂ ≤ √((Tmax/m)² − g²)}.  The spec may replace 𝔸 by a box
(``vehicle.acceleration_box``) and T̃Ω/m by ``vehicle.input_radius``.

With an estimate |â|∞ ≤ W (``disturbance.estimate``) the state is the error
e = x − [r; 0; −â] and its acceleration set 𝔸_W is an inner approximation of
the Pontryagin difference 𝔸 ⊖ 𝕎, 𝕎 = box(W), so that e_a − â ∈ 𝔸 for every
â ∈ 𝕎.  𝔸 ⊖ 𝕎 = ∩_w B(c + w, ρ) over the vertices w of 𝕎 (𝔸 = B(c, ρ); the
maximum of a convex function over 𝕎 is at a vertex).  A ball B(o, r) lies in
all of them iff r ≤ ρ − max_w ‖o − c − w‖ (triangle inequality, tight at the
far point).  For the planar slice (c = 0 = hover) the best ball is centred:
r = ρ − √2·W.  For the thrust ball (c = (0, 0, g), hover e_a = 0) the centre o =
(0, 0, s), s ∈ [0, g], gives r(s) = ρ − ‖(W, W, g − s + W)‖, and the build takes
the s that maximises the horizontal room at hover, r(s)² − s²: setting its
derivative to 0 gives

    s = g + W − q,   q = √2·W (g + W) / √(ρ² − (g + W)²),   clipped to [0, g]

(s = g, the untightened centre, when W = 0; the centred ball of radius
ρ − √3·W is the case s = g, which keeps only 0.69 m/s² of upward acceleration at
hover on the Phantom with W = 1.5 against 1.21 here, and 3.75 against 4.49 m/s²
sideways).  If ρ ≤ g + W no ball holds hover (``estimate.hover`` fails) and the
centred ball is used.  A box 𝔸 = box(h) gives box(h − W) exactly.  The radius
(resp. h − W) is reduced by :data:`ROUNDING_ROOM` relative.  P and V are
unchanged: â does not move the equilibrium's p and v.

The LQR is the thesis' dlqr (§4.2.2): P solves the discrete algebraic Riccati
equation P = AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA + Q, K = (R + BᵀPB)⁻¹ BᵀPA, the LQR
input is u = −K x and the closed loop is A_cl = A − B K.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from ccgmpc.data.design import Estimate
from ccgmpc.data.validate import zero_order_hold
from ccgmpc.design.reference import ROUNDING_ROOM, ReferenceBudget, tightened_sets
from ccgmpc.design.spec import LinearSystem, Spec, SpecError, Vehicle
from ccgmpc.sets import CCG

AXIS_NAMES = ("x", "y", "z")


@dataclass(frozen=True)
class Model:
    """The discrete system x⁺ = A x + B u + d, x ∈ X, u ∈ U, d ∈ D, and its LQR.

    ``terminal`` is the terminal set given by a ``linear`` spec (None otherwise);
    ``terminal_terms`` is the spec's number of terms k of the certified Ω_k
    (None: the designer picks the smallest admissible k); ``groups`` maps a
    physical quantity to its state indices; ``vehicle`` is the spec's vehicle section
    (mass, thrust and rate limits; None for a linear system); ``drag`` is K_d's
    diagonal (empty for a linear system) and ``estimate`` the budget (W, δ) of the
    external-acceleration estimate (None: no estimate; X is then not tightened);
    ``reference`` the budget of a moving reference (None: hover at a setpoint), by which
    X and U are tightened; ``max_generators`` the spec's cap on the generators of each
    tightened set of the robust sequence (None: no cap).
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    Ts: float
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    P: np.ndarray
    A_cl: np.ndarray
    N: int
    n_horizons: int
    X: CCG
    U: CCG
    D: CCG
    terminal: CCG | None
    groups: dict[str, tuple[int, ...]]
    state_labels: tuple[str, ...]
    input_labels: tuple[str, ...]
    terminal_terms: int | None = None
    vehicle: Vehicle | None = None
    drag: np.ndarray = field(default_factory=lambda: np.zeros(0))
    estimate: Estimate | None = None
    reference: ReferenceBudget | None = None
    max_generators: int | None = None

    @property
    def n_x(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def n_u(self) -> int:
        """Input dimension."""
        return self.B.shape[1]

    @property
    def r_U(self) -> float:
        """Radius r of U = {u : ‖u‖₂ ≤ r}; ValueError if U is not a centred ℓ2 ball."""
        U = self.U
        r = float(U.G[0, 0]) if U.n_generators else 0.0
        is_ball = (
            U.cones == (("l2", self.n_u),)
            and U.is_unconstrained
            and np.allclose(U.G, r * np.eye(self.n_u))
            and not np.any(U.c)
        )
        if not is_ball:
            raise ValueError(f"U of {self.name!r} is not an ℓ2 ball centred at 0: {U!r}")
        return r

    def spectral_radius(self) -> float:
        """ρ(A_cl), below 1 when the LQR stabilises the nominal system."""
        return float(np.abs(np.linalg.eigvals(self.A_cl)).max())


def triple_integrator(Ts: float, axes: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of eq. 4.3 in closed form for ``axes`` axes, states ordered p, v, a: the
    zero-order hold :func:`~ccgmpc.data.validate.zero_order_hold` without drag."""
    eye = np.eye(axes)
    A1 = np.array([[1.0, Ts, Ts**2 / 2], [0.0, 1.0, Ts], [0.0, 0.0, 1.0]])
    B1 = np.array([[Ts**3 / 6], [Ts**2 / 2], [Ts]])
    return np.kron(A1, eye), np.kron(B1, eye)


def dlqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(K, P) of the infinite-horizon discrete LQR, u = −K x (thesis §4.2.2)."""
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, (P + P.T) / 2


def build_model(spec: Spec) -> Model:
    """The :class:`Model` of a validated spec (matrices eq. 4.3, sets eq. 4.4–4.11, dlqr)."""
    c = spec.controller
    if isinstance(spec.system, LinearSystem):
        system = spec.system
        A, B = np.array(system.A, dtype=float), np.array(system.B, dtype=float)
        n = A.shape[0]
        X, U = system.X.to_ccg(n), system.U.to_ccg(B.shape[1])
        D = CCG.point(np.zeros(n)) if system.D is None else system.D.to_ccg(n)
        terminal = None if system.terminal is None else system.terminal.to_ccg(n)
        groups = {"state": tuple(range(n))}
        state_labels = tuple(f"x{i + 1}" for i in range(n))
        input_labels = tuple(f"u{i + 1}" for i in range(B.shape[1]))
        drag, estimate, reference = np.zeros(0), None, None
    else:
        axes = spec.system.axes
        drag = spec.drag_rates()
        A, B = zero_order_hold(c.Ts, drag)
        X, U, D = _vehicle_sets(spec, axes)
        est = spec.disturbance.estimate if spec.disturbance is not None else None
        estimate = None if est is None else Estimate(est.bound, est.rate)
        reference = None if spec.reference is None else spec.reference.budget()
        terminal = None
        names = AXIS_NAMES[:axes]
        groups = {
            q: tuple(range(k * axes, (k + 1) * axes))
            for k, q in enumerate(("position", "velocity", "acceleration"))
        }
        state_labels = (*names, *(f"v{a}" for a in names), *(f"a{a}" for a in names))
        input_labels = tuple(f"u{a}" for a in names)
    Q, R = np.array(c.Q, dtype=float), np.array(c.R, dtype=float)
    K, P, A_cl = _stabilising_lqr(A, B, Q, R)
    for arr in (A, B, Q, R, K, P, A_cl, drag):
        arr.setflags(write=False)
    return Model(
        name=spec.name, A=A, B=B, Ts=c.Ts, Q=Q, R=R, K=K, P=P, A_cl=A_cl, N=c.N,
        n_horizons=c.n_horizons,
        X=X, U=U, D=D, terminal=terminal, groups=groups,
        state_labels=state_labels, input_labels=input_labels,
        terminal_terms=c.terminal_terms, vehicle=spec.vehicle, drag=drag, estimate=estimate,
        reference=reference, max_generators=c.max_generators,
    )  # fmt: skip


def _stabilising_lqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, P, A − B K) of :func:`dlqr`; a :class:`SpecError` unless ρ(A − B K) < 1."""
    fix = "weight every unstable or marginally stable mode in Q, e.g. positive diagonal entries"
    try:
        K, P = dlqr(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as err:
        problem = f"the LQR Riccati equation has no stabilising solution ({err})"
        raise SpecError("controller.Q", problem, fix) from None
    A_cl = A - B @ K
    rho = float(np.abs(np.linalg.eigvals(A_cl)).max()) if np.all(np.isfinite(A_cl)) else np.inf
    if not rho < 1.0 - 1e-9:
        problem = f"the LQR u = −K x does not stabilise the system (ρ(A − B K) = {rho:.6g})"
        raise SpecError("controller.Q", problem, fix)
    return K, P, A_cl


def _vehicle_sets(spec: Spec, axes: int) -> tuple[CCG, CCG, CCG]:
    """X = P × V × 𝔸_W, U and D of eq. 4.4–4.11 (or the spec's box D) for the triple
    integrator, 𝔸_W the acceleration set tightened by the estimate's bound W (0 without);
    with a ``reference`` V, 𝔸 and U are those of the error, tightened by what the
    reference uses as well (:func:`~ccgmpc.design.reference.tightened_sets`)."""
    v, d = spec.vehicle, spec.disturbance
    assert v is not None and d is not None
    W = 0.0 if d.estimate is None else d.estimate.bound
    D = CCG.box(d.half_widths(axes))
    if spec.reference is not None:
        sets = tightened_sets(v, spec.reference.budget(), spec.drag_rates(), W)
        X = CCG.box(v.position_max) * CCG.box(sets.velocity) * sets.acceleration_set()
        return X, CCG.ball(sets.input_radius, axes), D
    X = CCG.box(v.position_max) * CCG.box(v.velocity_max) * acceleration_set(v, axes, W)
    return X, CCG.ball(v.jerk_radius(), axes), D


def acceleration_set(vehicle: Vehicle, axes: int, bound: float = 0.0) -> CCG:
    """𝔸 of eq. 4.5 (ball, its planar slice, or the spec's box) for ``bound`` = 0; for W > 0
    the inner approximation 𝔸_W of 𝔸 ⊖ box(W) of the module docstring."""
    v, W = vehicle, bound
    if v.acceleration_box is not None:
        h = np.asarray(v.acceleration_box, dtype=float)
        return CCG.box((h - W) * (1 - ROUNDING_ROOM) if W else h)
    if axes == 2:
        radius = float(np.sqrt(v.acceleration_radius() ** 2 - v.g**2))
        return CCG.ball((radius - np.sqrt(2) * W) * (1 - ROUNDING_ROOM) if W else radius, 2)
    rho, g = v.acceleration_radius(), v.g
    if not W:
        return CCG.ball(rho, 3, [0.0, 0.0, g])
    s = g
    if rho > g + W:
        q = np.sqrt(2) * W * (g + W) / np.sqrt(rho**2 - (g + W) ** 2)
        s = float(np.clip(g + W - q, 0.0, g))
    radius = rho - float(np.linalg.norm([W, W, g - s + W]))
    if radius <= 0:
        s, radius = g, rho - np.sqrt(3) * W
    return CCG.ball(radius * (1 - ROUNDING_ROOM), 3, [0.0, 0.0, s])
