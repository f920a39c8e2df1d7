"""A certified reference governor: the setpoint r moves along the waypoint path only when safe.

The controller regulates the error e = x − x̄(r), x̄(r) = [r; 0; 0] (hover at r).
Since A x̄ = x̄ for the triple integrator (eq. 4.3), e obeys the model itself:
e⁺ = A e + B u + d, so the robust sequence S_0 = F, S_1, …, S_J of the build
applies to e unchanged: e ∈ S_m means the problem m is feasible and
e⁺ ∈ S_{m−1} for every d ∈ D (``sequence.robust`` claim).

**Rule.**  The governor keeps the path position s (arclength, r = r(s)) and a
certified index m with e ∈ S_m (m = 0: e ∈ F).  Each tick, with state x:

1. *Advance.*  s′ = max {σ ∈ [s, s_cap] : x − x̄(r(σ)) ∈ S_J}, s_cap = the end
   of the path or s + v_max·Ts, by one conic program per path segment
   (:class:`LineProblem`; on a segment the feasible σ form an interval, the
   preimage of the convex S_J under an affine map).  The candidate is accepted
   only if the membership depth of x − x̄(r(s′)) in S_J, recomputed by an
   independent conic program, is ≤ 1 − 10⁻⁶; otherwise it is pulled towards s
   and re-checked.  On acceptance s ← s′ and m ← J.  *Corners:* s_cap is also
   the arclength of the next corner w (a waypoint other than the last) until the
   vehicle has reached it: ‖p − w‖ ≤ the acceptance radius, or x − x̄(w) ∈ F.
   *Smooth setpoint:* with a setpoint acceleration a_max, s_cap ≤ s + Δs⁻ +
   a_max·Ts², Δs⁻ the last tick's advance.
2. *Keep.*  Otherwise r and m stay.
3. The controller solves problem m first (tick k = J − m); after its step,
   m ← i − 1 if it solved problem i, m ← 0 after an LQR step (e ∈ F, which F's
   certified robust invariance keeps).

Holding r at a corner w never stalls the mission: with r = w the step-3 rule
brings e into F within J ticks (invariant below), which releases the hold.  It
keeps the setpoint from turning the corner while the vehicle still lags behind
it: the error vector would turn with it, and the controller answer with a jerk
step of up to 2r_U, whose lag in the vehicle's thrust and attitude is the
largest residual of a flight (docs/simulator.md).  The acceleration limit does
the same for every start of the setpoint: a setpoint that jumps by what S_J
allows moves the error to the edge of S_J in one tick, and the controller
answers with a jerk step.  Both rules only shorten advances, so the invariant
below is untouched, and neither stalls: Δs grows by a_max·Ts² per tick.

**Invariant.**  At every tick e ∈ S_m with 0 ≤ m ≤ J, so some problem of the
ladder is feasible (never the fallback) under every d ∈ D.  s never decreases,
and once s = L (the final waypoint) at most J ticks pass before e ∈ F, where it
stays.  The proof is in docs/flight.md.

**A reference with velocity.**  For a build with a ``reference`` budget the setpoint
does not wait: :class:`TrajectoryGovernor` follows a planned exact model trajectory
x̄_{k+1} = A x̄_k + B j̄_k (``ccgmpc.flight.reference``) and only keeps the certified
index, with the same step-3 rule (:class:`CertifiedIndex`); e = x − x̄_k obeys the
model, so the invariant needs no advance rule (docs/design.md, "A reference with
velocity").

Build-free: numpy, the set layer and the runtime.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import clarabel
import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from ccgmpc.runtime import Controller, StepResult
from ccgmpc.runtime.checks import MembershipSolver
from ccgmpc.sets import CCG
from ccgmpc.sets._conic import SOLVED, _block_rows
from ccgmpc.sets.solver import clarabel_settings

ACCEPT_DEPTH = 1.0 - 1e-6
"""An advance is accepted only if x − x̄(r′) has depth ≤ this in S_J (strictly inside).
Not a geometric margin: on a set with active intersection or cut rows a point deep inside
F can have depth 0.999998 in S_J (the flight config's climb), so a depth margin such as
1 − 10⁻³ stalled that climb; the tick at a pulled-in edge is measured by
``scripts/bench_step.py --pull`` instead."""
LINE_RADIUS = 1.0 - 2e-6
"""The line search looks for the furthest point of depth ≤ this, so that its candidate
usually passes the acceptance check at once."""
PULL_BACK = (1e-6, 1e-4, 1e-2, 0.1, 0.5)
"""Fractions by which a rejected candidate is pulled back towards s before giving up."""
SNAP = 1e-6
"""m: a line-search answer this close to a segment's end is taken as the end (solver error)."""
ENVELOPE_SLACK = 1e-6
"""m added to the support values of the position envelope (their solver error is ~1e-8)."""


@dataclass(frozen=True, eq=False)
class ReferencePath:
    """The polyline through ``points`` (rows, NED, m) parametrised by arclength s ∈ [0, L].

    ``yaws`` (rad, NED) holds the heading of each point; the heading commanded
    on segment i is ``yaws[i + 1]``, the heading of the point it leads to.
    """

    points: np.ndarray
    yaws: np.ndarray

    def __post_init__(self) -> None:
        pts = np.array(self.points, dtype=float, copy=True)
        yaws = np.array(self.yaws, dtype=float, copy=True)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1 or not np.isfinite(pts).all():
            raise ValueError(f"points must be finite (n, 3) rows, got shape {pts.shape}")
        if yaws.shape != (len(pts),) or not np.isfinite(yaws).all():
            raise ValueError(f"yaws must be {len(pts)} finite numbers")
        keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
        pts, yaws = pts[keep], yaws[keep]
        cumulative = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
        for name, arr in (("points", pts), ("yaws", yaws), ("cumulative", cumulative)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def length(self) -> float:
        """L, the total arclength."""
        return float(self.cumulative[-1])

    def segment(self, s: float) -> int:
        """The segment i with cumulative[i] ≤ s < cumulative[i + 1] (the last one at s = L)."""
        if len(self.points) == 1:
            return 0
        return int(
            np.clip(np.searchsorted(self.cumulative, s, side="right") - 1, 0, len(self.points) - 2)
        )

    def at(self, s: float) -> np.ndarray:
        """r(s), the point at arclength s (clipped to [0, L])."""
        if len(self.points) == 1:
            return self.points[0].copy()
        i = self.segment(s)
        d = self.points[i + 1] - self.points[i]
        t = (min(max(s, 0.0), self.length) - self.cumulative[i]) / np.linalg.norm(d)
        return self.points[i] + t * d

    def yaw_at(self, s: float) -> float:
        """The heading commanded at arclength s."""
        return float(self.yaws[min(self.segment(s) + 1, len(self.yaws) - 1)])


@dataclass(frozen=True)
class Decision:
    """What the governor decided at one tick.

    ``s`` the path position, ``reference`` r(s) (3,), ``index`` the certified
    m with x − x̄(r) ∈ S_m, ``tick`` the k to pass to ``Controller.step`` so
    that problem max(m, 1) is the first choice, ``advanced`` whether r moved,
    ``depth`` the depth of x − x̄(r) in S_J when it moved (else nan).
    """

    s: float
    reference: np.ndarray
    index: int
    tick: int
    advanced: bool
    depth: float


class CertifiedIndex:
    """The certified index m with e ∈ S_m (−1: none, after a fallback) of one controller.

    After the controller's step for e: m ← i − 1 if it solved problem i (e⁺ ∈ S_{i−1}
    for every d ∈ D, ``sequence.robust``), m ← 0 after an LQR step (e⁺ ∈ F, robustly
    invariant), m ← −1 after a fallback.
    """

    def __init__(self, controller: Controller) -> None:
        if controller.mode != "robust":
            raise ValueError(
                "the reference governor needs a robust build (its invariant holds under every "
                "d ∈ D); build with --mode robust"
            )
        if controller.n_x != 9:
            raise ValueError(f"the governor needs the 3-axis model (n_x = 9), got {controller.n_x}")
        self.controller = controller
        self.J = controller.sequence_length
        self._region = controller.sequence[self.J]
        self._depth = MembershipSolver(self._region)
        self.index = -1

    def tick(self) -> int:
        """k = J − m puts problem m first; without a certificate (m < 0) problem J."""
        return self.J - max(self.index, 1) if self.index >= 0 else 0

    def record(self, result: StepResult) -> None:
        """Step 3: the certified index after the controller's step (−1 after a fallback)."""
        if result.mode == "lqr":
            self.index = 0
        elif result.mode == "mpc" and result.index is not None:
            self.index = int(result.index) - 1
        else:
            self.index = -1

    def next_region(self, result: StepResult) -> CCG:
        """The set the certificate puts e⁺ in after ``result``: F after LQR, S_{i−1} after i."""
        if result.mode == "lqr":
            return self.controller.terminal
        i = result.index if result.index is not None else max(self.index, 1)
        return self.controller.sequence[i - 1]


class ReferenceGovernor(CertifiedIndex):
    """The rule of the module docstring for one controller and one path.

    ``max_speed`` (m/s) caps the setpoint's speed: s′ ≤ s + max_speed·Ts.
    ``acceptance_radius`` (m) holds r at each corner until the vehicle is that
    close to it or x − x̄(corner) ∈ F (None: no hold); ``max_acceleration`` (m/s²)
    limits the setpoint's acceleration along the path: each advance exceeds the last
    by at most max_acceleration·Ts² (None: no limit).  Needs a robust-mode controller
    (the invariant uses the ``sequence.robust`` claim under every d ∈ D).
    """

    def __init__(
        self,
        controller: Controller,
        path: ReferencePath,
        max_speed: float | None = None,
        acceptance_radius: float | None = None,
        max_acceleration: float | None = None,
    ) -> None:
        super().__init__(controller)
        limits = {
            "max_speed": max_speed,
            "acceptance_radius": acceptance_radius,
            "max_acceleration": max_acceleration,
        }
        for name, value in limits.items():
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        self.path = path
        self.max_speed = max_speed
        self.acceptance_radius = acceptance_radius
        self.max_acceleration = max_acceleration
        self._last_advance = 0.0
        self._lines: dict[int, LineProblem] = {}
        self._terminal = MembershipSolver(controller.terminal)
        self._terminal_hull = controller.handover.box_lo, controller.handover.box_hi
        self._reached = 0
        self.s = 0.0

    @staticmethod
    def setpoint(r: npt.ArrayLike) -> np.ndarray:
        """x̄(r) = [r; 0; 0], hover at r."""
        return np.concatenate([np.asarray(r, dtype=float), np.zeros(6)])

    def region_depth(self, x: npt.ArrayLike, s: float) -> float:
        """The membership depth of x − x̄(r(s)) in S_J (≤ 1 iff inside)."""
        return self._depth.depth(np.asarray(x, dtype=float) - self.setpoint(self.path.at(s)))

    def start(self, x0: npt.ArrayLike) -> Decision:
        """Begin at s = 0; ValueError unless x0 − x̄(r(0)) lies in S_J (then m = J)."""
        self.s, self.index, self._reached, self._last_advance = 0.0, -1, 0, 0.0
        depth = self.region_depth(x0, 0.0)
        if not depth <= ACCEPT_DEPTH:
            raise ValueError(
                f"start: x0 − x̄(r) is outside the region of attraction S_{self.J} (depth "
                f"{depth:.3g} > 1); start nearer the first waypoint, at rest"
            )
        self.index = self.J
        return self.decide(x0)

    def decide(self, x: npt.ArrayLike) -> Decision:
        """Steps 1–2 of the rule for state x: advance r if certified, else keep it.

        After a fallback (m = −1: a plant outside the model broke the invariant) r
        stays until x − x̄(r) is back in S_J, which restores the invariant with m = J.
        """
        xv = np.asarray(x, dtype=float)
        if self.index < 0 and self.region_depth(xv, self.s) <= ACCEPT_DEPTH:
            self.index = self.J
        s_new, depth = self._advance(xv) if self.index >= 0 else (self.s, float("nan"))
        advanced = s_new > self.s
        self._last_advance = s_new - self.s
        if advanced:
            self.s, self.index = s_new, self.J
        return Decision(
            self.s, self.path.at(self.s), self.index, self.tick(), advanced,
            depth if advanced else float("nan"),
        )  # fmt: skip

    @property
    def finished(self) -> bool:
        """r is the final waypoint."""
        return self.s >= self.path.length

    # ------------------------------------------------------------------ the advance
    def _advance(self, x: np.ndarray) -> tuple[float, float]:
        path = self.path
        cap = path.length
        if self.max_speed is not None:
            cap = min(cap, self.s + self.max_speed * self.controller.Ts)
        cap = min(cap, self._corner_cap(x))
        if self.max_acceleration is not None:
            step = self._last_advance + self.max_acceleration * self.controller.Ts**2
            cap = min(cap, self.s + step)
        best, best_depth = self.s, float("nan")
        lo = self.s
        while lo < cap:
            i = path.segment(lo)
            hi = min(cap, float(path.cumulative[i + 1]))
            found = self._furthest_on_segment(x, i, lo, hi)
            if found is None:
                break
            best, best_depth = found
            if best < hi - 1e-9 * max(1.0, hi):
                break
            lo = hi
        return best, best_depth

    def _corner_cap(self, x: np.ndarray) -> float:
        """The arclength of the first corner ahead that the vehicle has not reached (∞ if
        none, or without an acceptance radius); a corner is reached once ‖p − w‖ ≤ the
        acceptance radius or x − x̄(w) ∈ F, and stays reached."""
        if self.acceptance_radius is None:
            return float("inf")
        path = self.path
        corner = max(int(np.searchsorted(path.cumulative, self.s, side="left")), 1)
        while corner < len(path.points) - 1:
            if corner > self._reached:
                w = path.points[corner]
                near = float(np.linalg.norm(x[:3] - w)) <= self.acceptance_radius
                if not near and not self._in_terminal(x - self.setpoint(w)):
                    return float(path.cumulative[corner])
                self._reached = corner
            corner += 1
        return float("inf")

    def _in_terminal(self, e: np.ndarray) -> bool:
        """e ∈ F with depth ≤ ACCEPT_DEPTH: outside F's interval hull (the build's exact
        support values, stored with the handover) it is not, without the conic program
        (a point of depth ≤ 1 − 10⁻⁶ lies inside the hull by 10⁻⁶ of its half-widths)."""
        lo, hi = self._terminal_hull
        if (e < lo).any() or (e > hi).any():
            return False
        return self._terminal.depth(e) <= ACCEPT_DEPTH

    def _furthest_on_segment(
        self, x: np.ndarray, i: int, lo: float, hi: float
    ) -> tuple[float, float] | None:
        """max {σ ∈ [lo, hi] : x − x̄(r(σ)) ∈ S_J}, checked by membership; None if none > lo."""
        if i not in self._lines:
            d = self.path.points[i + 1] - self.path.points[i]
            w = self.setpoint(d / np.linalg.norm(d))
            self._lines[i] = LineProblem(self._region, w, LINE_RADIUS)
        offset = float(self.path.cumulative[i])
        e_start = x - self.setpoint(self.path.points[i])
        t_star = self._lines[i].furthest(e_start, lo - offset, hi - offset)
        if t_star is None:
            return None
        candidate = min(max(t_star + offset, lo), hi)
        if candidate > hi - SNAP:
            candidate = hi
        for pull in (0.0, *PULL_BACK):
            s = candidate - pull * (candidate - lo)
            if s <= lo + 1e-12:
                return None
            depth = self.region_depth(x, s)
            if depth <= ACCEPT_DEPTH:
                return s, depth
        return None


class Trajectory(Protocol):
    """A planned reference: x̄_k, j̄_k, ψ̄_k for every tick k ≥ 0 with x̄_{k+1} = A x̄_k + B j̄_k
    (:class:`~ccgmpc.flight.reference.ReferencePlan`), resting after ``ticks``."""

    @property
    def ticks(self) -> int: ...

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray, float]: ...


@dataclass(frozen=True)
class TrackDecision:
    """What the trajectory governor decided at tick ``k``: the reference ``state`` x̄_k (9,),
    its ``feedforward`` jerk j̄_k, the heading ``yaw`` ψ̄_k, the certified ``index`` m with
    x − x̄_k ∈ S_m (−1: none) and the ``tick`` to pass to ``Controller.step``."""

    k: int
    state: np.ndarray
    feedforward: np.ndarray
    yaw: float
    index: int
    tick: int


class TrajectoryGovernor(CertifiedIndex):
    """The certified index along a planned exact model trajectory x̄ (docs/flight.md).

    The controller regulates e_k = x_k − x̄_k and the vehicle gets u_k = j̄_k + u_e.  As
    x̄_{k+1} = A x̄_k + B j̄_k, e_{k+1} = A e_k + B u_e + d_k: the error obeys the design
    model, so e ∈ S_m gives e⁺ ∈ S_{m−1} for every d ∈ D and the ladder never runs dry;
    once e ∈ F the LQR keeps it there.  x̄ never waits: the invariant needs no advance
    rule.  The start, and every tick after a fallback (m = −1, a plant outside the
    model), takes the largest m with e ∈ S_m (membership depth ≤ ACCEPT_DEPTH, an
    independent conic program per set); the plan keeps its clock meanwhile, still an
    exact trajectory.
    """

    def __init__(self, controller: Controller, plan: Trajectory) -> None:
        super().__init__(controller)
        self.plan = plan
        self._solvers: dict[int, MembershipSolver] = {self.J: self._depth}

    def start(self, x0: npt.ArrayLike) -> TrackDecision:
        """Tick 0; ValueError unless x0 − x̄_0 lies in some S_m (then m is the largest)."""
        self.index = -1
        decision = self.decide(0, x0)
        if decision.index < 0:
            raise ValueError(
                f"start: x0 − x̄_0 is outside every set S_0 … S_{self.J} of the build; start "
                "nearer the first waypoint, at rest"
            )
        return decision

    def decide(self, k: int, x: npt.ArrayLike) -> TrackDecision:
        """x̄_k, j̄_k, ψ̄_k and the certified index for state x at tick k; without one (m < 0)
        the largest m with x − x̄_k ∈ S_m, if any, restores it."""
        state, jerk, yaw = self.plan.at(k)
        if self.index < 0:
            self.index = self._largest_index(np.asarray(x, dtype=float) - state)
        return TrackDecision(k, state, jerk, yaw, self.index, self.tick())

    def _largest_index(self, e: np.ndarray) -> int:
        """max {m : depth of e in S_m ≤ ACCEPT_DEPTH} (an independent conic program per set),
        −1 if none."""
        for m in range(self.J, -1, -1):
            if m not in self._solvers:
                self._solvers[m] = MembershipSolver(self.controller.sequence[m])
            if self._solvers[m].depth(e) <= ACCEPT_DEPTH:
                return m
        return -1

    def finished(self, k: int) -> bool:
        """x̄_k rests at the final waypoint."""
        return k >= self.plan.ticks


class LineProblem:
    """max t s.t. e − t·w ∈ S_ρ, t_lo ≤ t ≤ t_hi, as one reusable Clarabel program.

    With S = {G ξ + c : A ξ = b, ξ ∈ C}: variables (ξ, t), rows G ξ + t w = e − c,
    A ξ = b (zero cone), t ≤ t_hi, −t ≤ −t_lo (non-negative cone) and the blocks
    ‖ξ_b‖ ≤ ρ (``radius``; S_ρ ⊆ S for ρ ≤ 1, the points of depth ≤ ρ); only the
    right-hand side changes between calls.  The set of
    feasible t is an interval (the preimage of a convex set under an affine map).
    """

    def __init__(self, S: CCG, w: np.ndarray, radius: float = 1.0) -> None:
        n_xi = S.n_generators
        rows, rhs, cones = _block_rows(S.cones, n_xi, None)
        pad = sp.csc_matrix((sum(r.shape[0] for r in rows), 1))
        eq = np.block([[S.G, w.reshape(-1, 1)], [S.A, np.zeros((S.n_constraints, 1))]])
        bounds = np.zeros((2, n_xi + 1))
        bounds[:, -1] = (1.0, -1.0)
        self._A = sp.vstack(
            [sp.csc_matrix(eq), sp.csc_matrix(bounds), sp.hstack([sp.vstack(rows), pad])]
        ).tocsc()
        blocks = radius * np.concatenate(rhs)
        self._b = np.concatenate([np.zeros(S.dim), S.b, [0.0, 0.0], blocks])
        self._cones = [
            clarabel.ZeroConeT(S.dim + S.n_constraints),
            clarabel.NonnegativeConeT(2),
            *cones,
        ]
        self._q = np.r_[np.zeros(n_xi), -1.0]
        self._c, self._n, self._m = S.c, S.dim, S.dim + S.n_constraints
        self._solver: clarabel.DefaultSolver | None = None

    def furthest(self, e: np.ndarray, t_lo: float, t_hi: float) -> float | None:
        """The largest feasible t, or None when no t in [t_lo, t_hi] is feasible or the
        solver does not report a solution (the governor then keeps r)."""
        np.subtract(e, self._c, out=self._b[: self._n])
        self._b[self._m : self._m + 2] = (t_hi, -t_lo)
        if self._solver is None:
            P = sp.csc_matrix((self._q.size, self._q.size))
            self._solver = clarabel.DefaultSolver(
                P, self._q, self._A, self._b, self._cones, clarabel_settings()
            )
        else:
            self._solver.update(b=self._b)
        sol = self._solver.solve()
        if sol.status not in SOLVED:
            return None
        return float(sol.x[-1])


def position_envelope(controller: Controller) -> tuple[np.ndarray, np.ndarray]:
    """[lo, hi] ⊇ the positions of S_0 ∪ … ∪ S_J: interval hulls of the position
    projections (exact support values) widened by ENVELOPE_SLACK for solver error."""
    hulls = [S.project(range(3)).interval_hull() for S in controller.sequence]
    lo = np.min([h[0] for h in hulls], axis=0) - ENVELOPE_SLACK
    hi = np.max([h[1] for h in hulls], axis=0) + ENVELOPE_SLACK
    return lo, hi


def geofence_margin(
    controller: Controller, path: ReferencePath, fence_lo: np.ndarray, fence_hi: np.ndarray
) -> float:
    """min distance (m) by which path ⊕ envelope stays inside the geofence box; ≥ 0 means the
    governor's invariant keeps every position p = r + e_p inside the geofence."""
    lo, hi = position_envelope(controller)
    reach_lo = path.points.min(axis=0) + lo
    reach_hi = path.points.max(axis=0) + hi
    return float(min((reach_lo - fence_lo).min(), (fence_hi - reach_hi).min()))
