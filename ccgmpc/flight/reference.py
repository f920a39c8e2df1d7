"""A jerk-limited reference through the waypoints: an exact trajectory of the design model.

The reference is x̄_{k+1} = A x̄_k + B j̄_k with the build's own (A, B) (the
zero-order hold of ṗ = v, v̇ = a − K_d v, ȧ = u, so drag is in it), x̄_0 = [w₀; 0; 0]
at rest at the first waypoint.  The controller regulates e = x − x̄_k with u_e and the
vehicle gets u = j̄_k + u_e, so e⁺ = A e + B u_e + d exactly (docs/flight.md).

**Limits** (:class:`~ccgmpc.data.design.ReferenceLimits`, the budget the build
tightened X and U by):

    ‖(v̄_x, v̄_y)‖ ≤ V_h,  |v̄_z| ≤ V_v,  ‖(ā_x/a_h, ā_y/a_h, ā_z/a_v)‖ ≤ 1,  ‖j̄‖₂ ≤ r_j,

and, with a mission speed, ‖v̄‖₂ ≤ V_mission.  ā is the model's
acceleration state, so the bound holds what the reference uses including the
drag-compensating part K_d v̄.

**One leg** w_i → w_{i+1}, w = (w_{i+1} − w_i)/L: for a horizon of N ticks the
feasibility problem over j̄_0 … j̄_{N−1} (SOCP, Clarabel)

    x̄_{k+1} = A x̄_k + B j̄_k,  x̄_0 = [w_i; 0; 0],  x̄_N = [w_{i+1}; 0; 0],
    P⊥(p̄_k − w_i) = 0   (P⊥ a basis of w's orthogonal complement: p̄_k on the leg),
    the limits above at every k,

is feasible for N + 1 whenever it is for N (rest one more tick first: A [p; 0; 0] =
[p; 0; 0]), so the least N is found by doubling then bisection; at that N the plan
that maximises the summed progress Σ_k wᵀ p̄_k is kept (it cruises at the speed
limit).  Only the positions are held on the line: with an anisotropic drag a sampled
trajectory whose velocity also stays on the line would over-determine the off-line
jerk.  The solve uses the
limits shrunk by :data:`LIMIT_ROOM`; the jerks are clipped to the ball and the whole
plan is re-simulated from them, so every x̄_k is the model's successor of x̄_{k−1}
(up to floating-point rounding), and the simulated states are checked against the
unshrunk limits.  The reference rests at each waypoint (no corner blending).

**Yaw.**  On leg i the heading reference is the yaw of waypoint i + 1, as the
governor's path; the loop flies it as a yaw rate.

Build-free: numpy, scipy and Clarabel.
"""

from __future__ import annotations

from dataclasses import dataclass

import clarabel
import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from ccgmpc.data.design import ReferenceLimits
from ccgmpc.sets._conic import SOLVED
from ccgmpc.sets.solver import clarabel_settings

LIMIT_ROOM = 1e-6
"""Relative room the leg solve leaves below every limit (solver error, the jerk clip)."""
CHECK_TOL = 1e-9
"""Relative slack of the check of the simulated plan against the limits."""
MAX_TICKS = 100_000
"""Longest leg (ticks) the planner searches before giving up."""


@dataclass(frozen=True, eq=False)
class ReferencePlan:
    """x̄_0 … x̄_T (``states``, (T+1, 9)), j̄_0 … j̄_{T−1} (``jerks``), the heading of each
    tick (``yaws``, (T+1,)) and the tick at which each leg ends (``leg_ends``).

    Past T the reference rests: x̄_k = A^{k−T} x̄_T with j̄_k = 0, still a model
    trajectory (x̄_T is [w_n; 0; 0], a fixed point of A, to the leg solve's tolerance,
    about 10⁻⁸)."""

    states: np.ndarray
    jerks: np.ndarray
    yaws: np.ndarray
    leg_ends: tuple[int, ...]
    A: np.ndarray
    B: np.ndarray

    def __post_init__(self) -> None:
        for name in ("states", "jerks", "yaws", "A", "B"):
            arr = np.array(getattr(self, name), dtype=float, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def rest(
        cls, A: npt.ArrayLike, B: npt.ArrayLike, point: npt.ArrayLike, yaw: float
    ) -> ReferencePlan:
        """The plan without a leg: at rest at ``point`` with heading ``yaw`` for every k."""
        x0 = np.r_[np.asarray(point, dtype=float), np.zeros(6)]
        return cls(x0[None, :], np.zeros((0, 3)), np.array([yaw]), (), np.asarray(A), np.asarray(B))

    @property
    def ticks(self) -> int:
        """T, the tick at which the reference reaches the final waypoint."""
        return len(self.jerks)

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(x̄_k, j̄_k, ψ̄_k); past the end x̄ rests at the goal with j̄ = 0."""
        if k < 0:
            raise ValueError(f"the tick must be non-negative, got {k}")
        if k < self.ticks:
            return self.states[k].copy(), self.jerks[k].copy(), float(self.yaws[k])
        x = np.linalg.matrix_power(self.A, k - self.ticks) @ self.states[-1]
        return x, np.zeros(self.jerks.shape[1]), float(self.yaws[-1])


def plan_reference(
    A: npt.ArrayLike,
    B: npt.ArrayLike,
    points: npt.ArrayLike,
    yaws: npt.ArrayLike,
    limits: ReferenceLimits,
) -> ReferencePlan:
    """The minimum-time-per-leg reference of the module docstring through ``points`` (rows,
    NED, m) with ``yaws[i]`` the heading at point i; ValueError if a leg has no plan."""
    Am, Bm = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    pts = np.asarray(points, dtype=float)
    if Am.shape != (9, 9) or Bm.shape != (9, 3):
        raise ValueError(f"the reference needs the 3-axis model (9×9, 9×3), got {Am.shape}")
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1 or not np.isfinite(pts).all():
        raise ValueError(f"points must be finite (n, 3) rows, got shape {pts.shape}")
    headings = np.asarray(yaws, dtype=float)
    if headings.shape != (len(pts),):
        raise ValueError(f"yaws must be {len(pts)} numbers, got shape {headings.shape}")
    jerks: list[np.ndarray] = []
    tick_yaws: list[float] = [float(headings[0])]
    ends: list[int] = []
    for i in range(len(pts) - 1):
        if np.linalg.norm(pts[i + 1] - pts[i]) > 1e-9:
            leg = LegProblem(Am, Bm, pts[i], pts[i + 1], limits)
            leg_jerks = leg.fastest()
            jerks.extend(leg_jerks)
            tick_yaws.extend([float(headings[i + 1])] * len(leg_jerks))
        ends.append(len(jerks))
    j = np.array(jerks).reshape(-1, 3)
    states = simulate(Am, Bm, np.r_[pts[0], np.zeros(6)], j)
    excess = limits.violation(states, j)
    if excess > CHECK_TOL:
        raise ValueError(f"the simulated reference exceeds its limits by {excess:.3g} (relative)")
    return ReferencePlan(states, j, np.array(tick_yaws), tuple(ends), Am, Bm)


def simulate(A: np.ndarray, B: np.ndarray, x0: np.ndarray, jerks: np.ndarray) -> np.ndarray:
    """x̄_0 = x0, x̄_{k+1} = A x̄_k + B j̄_k for the rows of ``jerks``: (T+1, n) states."""
    out = np.empty((len(jerks) + 1, len(x0)))
    out[0] = x0
    for k, jk in enumerate(jerks):
        out[k + 1] = A @ out[k] + B @ jk
    return out


class LegProblem:
    """The leg feasibility SOCP of the module docstring for one leg, any horizon N."""

    def __init__(
        self, A: np.ndarray, B: np.ndarray, start: np.ndarray, end: np.ndarray,
        limits: ReferenceLimits,
    ) -> None:  # fmt: skip
        self.A, self.B = A, B
        self.start, self.end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        self.direction = (self.end - self.start) / np.linalg.norm(self.end - self.start)
        self.limits = limits
        self._shrunk = limits.scaled(1.0 - LIMIT_ROOM)
        self._orth = _orthogonal_basis(self.direction)

    def lower_bound(self) -> int:
        """No plan is shorter than L / (V Ts) ticks, V the largest speed along the leg, nor
        than 3 (A, B reach a rest state from another in no fewer; the leg's ends differ)."""
        w, lim = self.direction, self.limits
        speeds = [lim.speed[0] / max(np.linalg.norm(w[:2]), 1e-12), lim.speed[1] / max(
            abs(w[2]), 1e-12)]  # fmt: skip
        if lim.max_speed is not None:
            speeds.append(lim.max_speed)
        length = float(np.linalg.norm(self.end - self.start))
        return max(3, int(np.floor(length / (min(speeds) * float(self.B[6, 0])))))

    def fastest(self) -> list[np.ndarray]:
        """The jerks of the least feasible N (doubling, then bisection), re-solved at that N
        for the plan furthest ahead (:meth:`solve` with ``ahead``)."""
        lo = self.lower_bound() - 1
        hi = lo + 1
        best = self.solve(hi)
        while best is None:
            lo, hi = hi, 2 * hi
            if hi > MAX_TICKS:
                raise ValueError(
                    f"the leg {self.start} → {self.end} has no reference within {MAX_TICKS} "
                    "ticks under the reference limits"
                )
            best = self.solve(hi)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            found = self.solve(mid)
            if found is None:
                lo = mid
            else:
                hi, best = mid, found
        return self.solve(hi, ahead=True) or best

    def solve(self, N: int, ahead: bool = False) -> list[np.ndarray] | None:
        """The jerks of a feasible N-tick plan whose simulation meets the limits, or None.

        Without ``ahead`` any feasible plan (zero objective); with it the one that
        maximises Σ_k wᵀ p̄_k, the progress summed over the ticks, so the reference
        reaches its speed limit as early as the limits allow and cruises at it."""
        matrix, rhs, cones = self._program(N)
        n = matrix.shape[1]
        P = sp.csc_matrix((n, n))
        q = np.zeros(n)
        if ahead:
            length = float(np.linalg.norm(self.end - self.start))
            q[3 * N :] = -np.tile(np.r_[self.direction, np.zeros(6)], N) / (length * N)
        solver = clarabel.DefaultSolver(P, q, matrix, rhs, cones, clarabel_settings())
        solution = solver.solve()
        if solution.status not in SOLVED:
            return None
        jerks = np.asarray(solution.x)[: 3 * N].reshape(N, 3)
        norms = np.linalg.norm(jerks, axis=1)
        jerks = jerks * np.minimum(1.0, self.limits.jerk / np.maximum(norms, 1e-300))[:, None]
        states = simulate(self.A, self.B, np.r_[self.start, np.zeros(6)], jerks)
        if self.limits.violation(states, jerks) > CHECK_TOL:
            return None
        return list(jerks)

    def _program(self, N: int) -> tuple[sp.csc_matrix, np.ndarray, list]:
        """Variables z = (j̄_0 … j̄_{N−1}, x̄_1 … x̄_N); rows and cones in Clarabel's form
        A z + s = b: the equalities (dynamics, end, line), |v̄_z|, then the SOCs (jerk,
        horizontal velocity, the acceleration ellipsoid, speed)."""
        A, B, lim = self.A, self.B, self._shrunk
        x0 = np.r_[self.start, np.zeros(6)]
        eye9 = np.eye(9)
        inner = sp.eye(N - 1, N, format="csc")

        def states(block: np.ndarray) -> sp.csc_matrix:
            """``block`` (rows × 9) applied to x̄_1 … x̄_{N−1}: (rows·(N−1)) × n."""
            rows = sp.kron(inner, block)
            return sp.hstack([sp.csc_matrix((rows.shape[0], 3 * N)), rows])

        shift = sp.eye(N, N, k=-1, format="csc")
        dynamics = sp.hstack([-sp.kron(sp.eye(N), B), sp.eye(9 * N) - sp.kron(shift, A)])
        last = sp.hstack([sp.csc_matrix((9, 3 * N)), sp.kron(sp.eye(1, N, N - 1), eye9)])
        eq = sp.vstack([dynamics, last, states(self._orth @ eye9[:3])])
        eq_rhs = np.concatenate(
            [A @ x0, np.zeros(9 * (N - 1)), np.r_[self.end, np.zeros(6)],
             np.tile(self._orth @ self.start, N - 1)]
        )  # fmt: skip
        vertical = np.vstack([eye9[5], -eye9[5]])
        vertical_rhs = np.tile([lim.speed[1]] * 2, N - 1)
        jerk_block = sp.csc_matrix(np.vstack([np.zeros((1, 3)), -np.eye(3)]))
        jerk = sp.hstack([sp.kron(sp.eye(N), jerk_block), sp.csc_matrix((4 * N, 9 * N))])
        a_h, a_v = lim.acceleration
        scaled = -np.diag([1 / a_h, 1 / a_h, 1 / a_v]) @ eye9[6:9]
        blocks = [
            (states(np.vstack([np.zeros(9), -eye9[3:5]])), [lim.speed[0], 0.0, 0.0], 3),
            (states(np.vstack([np.zeros(9), scaled])), [1.0, 0.0, 0.0, 0.0], 4),
        ]
        if lim.max_speed is not None:
            speed = np.vstack([np.zeros(9), -eye9[3:6]])
            blocks.append((states(speed), [lim.max_speed, 0.0, 0.0, 0.0], 4))
        matrix = sp.vstack([eq, states(vertical), jerk, *(b[0] for b in blocks)]).tocsc()
        rhs = np.concatenate(
            [eq_rhs, vertical_rhs, np.tile([lim.jerk, 0.0, 0.0, 0.0], N),
             *(np.tile(b[1], N - 1) for b in blocks)]
        )  # fmt: skip
        cones = [
            clarabel.ZeroConeT(eq.shape[0]),
            clarabel.NonnegativeConeT(2 * (N - 1)),
            *[clarabel.SecondOrderConeT(4)] * N,
        ]
        for _, _, size in blocks:
            cones += [clarabel.SecondOrderConeT(size)] * (N - 1)
        return matrix, rhs, cones


def _orthogonal_basis(w: np.ndarray) -> np.ndarray:
    """A 2×3 orthonormal basis of the complement of the unit vector w (rows)."""
    _, _, vt = np.linalg.svd(w.reshape(1, 3))
    return vt[1:]
