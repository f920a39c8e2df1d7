"""Closed-loop simulation of a :class:`~ccgmpc.runtime.Controller` on its own model.

The plant is the design model with an additive disturbance,

    x(t+1) = A x(t) + B u(t) + d(t),   d(t) ∈ D,   u(t) = controller.step(x(t), t).u,

where D = {G_D θ + c_D : ‖θ‖∞ ≤ 1} is a zonotope (for the quadrotor
D = {[0; 0; Dmax θ]}, eq. 4.11).  The disturbance laws are

* ``"none"``:   d = 0 (the thesis' simulations);
* ``"random"``: θ uniform in the box [−1, 1]^{n_θ};
* ``"vertex"``: θ a uniformly random vertex of {±1}^{n_θ};
* ``"worst"``:  the vertex whose successor is deepest outside (or least inside)
  the set the guarantee says x(t+1) must lie in, i.e. the maximiser over
  vertices of ``next_set.membership_depth(A x + B u + d)`` (depth > 1 means
  outside).  Membership depth is convex in x⁺, hence in θ, so its maximum over
  the box is attained at a vertex.  The next set is: the terminal set after an
  LQR step; S_{m−1} in robust mode after solving problem m (every d ∈ D keeps
  x⁺ ∈ S_{m−1}); X_{min(j+N, J)−1} in thesis mode after solving problem j
  (problem j is feasible on X_{min(j+N, J)}, and the nominal successor moves one
  set inwards); after a fallback, the set that the tick's first-choice index
  would have used.

Only numpy and the runtime are imported; no cvxpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from ccgmpc.plant.disturbance import DISTURBANCES, MEMBERSHIP_TOL, DisturbanceKind, DisturbanceLaw
from ccgmpc.runtime import Controller, StepResult
from ccgmpc.sets import CCG

StartKind = Literal["boundary", "interior", "terminal", "outside"]
STARTS: tuple[StartKind, ...] = ("boundary", "interior", "terminal", "outside")
BOUNDARY_PULL = 1e-6
"""Boundary starts are pulled this fraction of the way towards the set's centre."""
OUTSIDE_PUSH = 0.05
"""``outside`` starts lie this fraction of (x* − c₀) beyond the boundary point x*."""


@dataclass(frozen=True)
class TickRecord:
    """One tick: the controller's decision and the constraint checks on (x(k), u(k))."""

    k: int
    mode: str
    index: int | None
    u_norm: float
    solve_time: float
    status: str
    in_X: bool
    in_U: bool


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A closed-loop run of T ticks.

    ``states`` (T+1, n_x), ``inputs`` (T, n_u), ``disturbances`` (T, n_x),
    ``records`` one :class:`TickRecord` per tick.  ``reached_terminal_at`` is the
    first t ∈ 0..T with x(t) ∈ X_0, or None.  ``violations`` counts the ticks with
    x(t) ∉ X or u(t) ∉ U, plus one if the final state x(T) ∉ X.
    ``fallback_ticks`` counts the ticks on which no problem was solved;
    ``first_choice_missed_ticks`` the ticks on which the index rule's
    first-choice problem was not solved (recovered by the ladder, or fallen
    back), so it is at least ``fallback_ticks``.
    """

    states: np.ndarray
    inputs: np.ndarray
    disturbances: np.ndarray
    records: tuple[TickRecord, ...]
    reached_terminal_at: int | None
    violations: int
    fallback_ticks: int
    first_choice_missed_ticks: int
    disturbance: DisturbanceKind

    @property
    def solve_times(self) -> np.ndarray:
        """Solver wall time of every MPC or fallback tick (LQR ticks excluded), in s."""
        return np.array([r.solve_time for r in self.records if r.mode != "lqr"])


def next_set(controller: Controller, result: StepResult, k: int) -> CCG:
    """The set the design says x(k+1) lies in after ``result`` (module docstring)."""
    c = controller
    if result.mode == "lqr":
        return c.terminal
    index = c.index_for_tick(k) if result.index is None else result.index
    if c.mode == "robust":
        return c.sequence[index - 1]
    return c.sequence[min(index + c.N, c.sequence_length) - 1]


def simulate(
    controller: Controller,
    x0: npt.ArrayLike,
    steps: int,
    disturbance: DisturbanceKind = "none",
    rng: np.random.Generator | int | None = None,
) -> Trajectory:
    """Run ``steps`` ticks of x⁺ = A x + B u + d from x0 (laws in the module docstring).

    Raises ValueError for an unknown disturbance law, a negative number of steps
    or a bad x0; RuntimeError propagates from a strict controller.
    """
    if disturbance not in DISTURBANCES:
        raise ValueError(f"disturbance must be one of {DISTURBANCES}, got {disturbance!r}")
    if steps < 0:
        raise ValueError(f"steps must be non-negative, got {steps}")
    c = controller
    gen = np.random.default_rng(rng)
    x = np.asarray(x0, dtype=float)
    if x.shape != (c.n_x,) or not np.isfinite(x).all():
        raise ValueError(f"x0 must be a finite vector of length {c.n_x}, got {x0!r}")
    law = DisturbanceLaw(c.D, disturbance, gen)

    states = np.empty((steps + 1, c.n_x))
    inputs = np.empty((steps, c.n_u))
    dist = np.zeros((steps, c.n_x))
    states[0] = x
    records: list[TickRecord] = []
    for k in range(steps):
        res = c.step(x, k)
        u = res.u
        nominal = c.A @ x + c.B @ u
        worst = next_set(c, res, k).membership_depth if disturbance == "worst" else None
        d = law.draw(nominal, worst)
        records.append(
            TickRecord(
                k, res.mode, res.index, float(np.linalg.norm(u)), res.solve_time, res.status,
                c.X.contains(x, MEMBERSHIP_TOL), c.U.contains(u, MEMBERSHIP_TOL),
            )
        )  # fmt: skip
        inputs[k], dist[k] = u, d
        x = nominal + d
        states[k + 1] = x

    reached = next(
        (t for t, s in enumerate(states) if c.terminal.contains(s, MEMBERSHIP_TOL)), None
    )
    violations = sum(not (r.in_X and r.in_U) for r in records)
    violations += int(not c.X.contains(states[-1], MEMBERSHIP_TOL))
    missed = sum(
        r.mode == "fallback" or (r.mode == "mpc" and r.index != c.index_for_tick(r.k))
        for r in records
    )
    return Trajectory(
        states, inputs, dist, tuple(records), reached, violations,
        sum(r.mode == "fallback" for r in records), missed, disturbance,
    )  # fmt: skip


def start_state(
    controller: Controller,
    kind: StartKind = "boundary",
    rng: np.random.Generator | int | None = None,
    index: int | None = None,
) -> np.ndarray:
    """A start state for :func:`simulate`.

    * ``"boundary"``: the support point x* of the region of attraction S_J
      (``sequence[J]``, or ``sequence[index]``) in a random direction, pulled
      inwards to c₀ + (1 − 1e-6)(x* − c₀), c₀ = the set's central point.  As in
      the thesis' Algorithm 3, the small margin keeps the start inside the set
      despite the solver's ~1e-8 error on x*, so the guarantee applies to it.
    * ``"interior"``: one point of ``sequence[J].sample`` (or ``sequence[index]``).
    * ``"terminal"``: one point of ``terminal.sample``.
    * ``"outside"``: that support point pushed outwards, c₀ + (1 + 0.05)(x* − c₀):
      a point strictly outside the region, where no guarantee applies and
      fallback ticks are expected.
    """
    gen = np.random.default_rng(rng)
    region = controller.sequence[controller.sequence_length if index is None else index]
    if kind in ("boundary", "outside"):
        direction = gen.standard_normal(controller.n_x)
        x_star = region.support_point(direction / np.linalg.norm(direction))
        centre = region.center_point()
        scale = 1.0 - BOUNDARY_PULL if kind == "boundary" else 1.0 + OUTSIDE_PUSH
        return centre + scale * (x_star - centre)
    if kind == "interior":
        return region.sample(1, gen)[0]
    if kind == "terminal":
        return controller.terminal.sample(1, gen)[0]
    raise ValueError(f"start kind must be one of {STARTS}, got {kind!r}")
