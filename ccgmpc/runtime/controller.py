"""The online controller: load a compiled cache file, then one conic solve per tick.

`Controller.load(path)` reads the artifacts written by ``ccgmpc build`` and
creates one solver per compiled problem, once.  Each problem is held in
Clarabel form (see :mod:`ccgmpc.data.conic`)

    min ½ zᵀ P z + qᵀ z   s.t.   A z + s = b(x),   s ∈ K,   b(x) = b₀ + B_x x,

so a tick only computes b(x) into a preallocated buffer, hands it to the solver
(``update(b=…)``) and solves; P, q, A and the cones never change.

Control law at tick k with measured state x:

1. **LQR handover.**  If the certificate allows it (``design.handover``) and
   x ∈ X_0, the input is the LQR law u = −K x.  Membership is decided in three
   stages (:class:`~ccgmpc.data.design.Handover`) so the common cases cost
   microseconds: outside the interval hull [box_lo, box_hi] → no; else, when
   an inner map G⁺ is stored, ξ = G⁺(x − c) with every block norm ≤ 1 → yes
   (sufficient, since G ξ + c = x); else the exact conic membership test
   (:class:`MembershipSolver`; a solver failure counts as "not inside", so
   MPC keeps control).
   (Thesis convention §4.2.2: K is the dlqr gain and the closed loop is
   A_cl = A − B K.)  If the handover is not allowed, MPC keeps control and the
   step's ``reason`` says why.
2. **Index rule.**  Thesis mode: problems j = 0 … (n_horizons−1)·N, first choice
   j = max((n_horizons−1)·N − k, 0).  Robust mode: problems m = 1 … J with J = n_horizons·N,
   first choice m = max(J − k, 1).
3. **Solution check.**  A solution counts only if it satisfies its own
   constraints to ``solution_tol`` (:class:`SolutionCheck`): then the true
   successor A x + B u(0) misses the robust constraint set by at most the
   ε = 10⁻⁶ that the tightened sets absorb, so the certificate covers the
   input actually applied, whatever accuracy the solver reported.
4. **Ladder.**  If the first choice is not solved (infeasible or a solver
   failure), the larger indices are tried in increasing order up to the last,
   then the smaller ones in decreasing order.  Guarantee (robust mode): the
   problem at m is feasible for every x ∈ S_m, so if x ∈ S_m for *some*
   m ∈ 1 … J, some problem in the ladder is feasible, whatever tick count the
   caller passes.  In thesis mode the same holds for the nominal sets without
   disturbance.
5. **Fallback.**  If every problem fails: with ``strict=True`` a RuntimeError;
   otherwise u = Π_U(−K x), the LQR input pulled radially back into U (see
   :class:`InputProjector`), with ``mode="fallback"``.

The runtime imports only numpy, scipy, the solvers and the data layer; it never
imports cvxpy (importing it costs about a second).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from time import perf_counter
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from ccgmpc.data.certificate import Certificate
from ccgmpc.data.conic import ConicProblem, clarabel_settings
from ccgmpc.data.design import Design, Handover, Mode
from ccgmpc.runtime.backends import (
    SOLVERS,
    Backend,
    SolverName,
    _ClarabelBackend,
    _OsqpBackend,
    _QocoBackend,
)
from ccgmpc.runtime.checks import InputProjector, MembershipSolver, SolutionCheck
from ccgmpc.sets import CCG

if TYPE_CHECKING:
    from ccgmpc.data.artifacts import Artifacts

StepMode = Literal["lqr", "mpc", "fallback"]


@dataclass(frozen=True, eq=False)
class StepResult:
    """What one :meth:`Controller.step` did.

    ``u`` is the input to apply, shape (n_u,).  ``mode`` is ``"lqr"`` (u = −K x),
    ``"mpc"`` (u = u(0) of problem ``index``) or ``"fallback"`` (every problem
    failed; u = Π_U(−K x)).  ``solve_time`` is the wall time spent inside the
    solver calls of this step (b update plus solve, summed over the ladder);
    ``step_time`` is the whole step.  ``iterations`` sums the interior-point
    iterations.  ``predicted_states`` (N+1, n_x) and ``predicted_inputs``
    (N, n_u) are the solved plan, ``None`` unless ``mode == "mpc"``.
    ``budget_exceeded`` is True when ``solve_time`` exceeded the controller's
    time budget.  ``status`` says what the solver(s) reported and ``reason``
    why this mode and index were used.
    """

    u: np.ndarray
    mode: StepMode
    index: int | None
    status: str
    solve_time: float
    step_time: float
    iterations: int
    predicted_states: np.ndarray | None
    predicted_inputs: np.ndarray | None
    budget_exceeded: bool
    reason: str


class Controller:
    """The compiled MPC of one spec, ready to :meth:`step`.

    Attributes (read-only by convention): ``A, B`` the model x⁺ = A x + B u + d;
    ``K`` the LQR gain with u = −K x and A_cl = A − B K (thesis §4.2.2);
    ``Q, R, P`` the stage and terminal weights; ``N`` the horizon and ``n_horizons`` the
    number of horizons in the sequence; ``X, U, D`` the state, input and
    disturbance sets; ``terminal`` = X_0; ``sequence`` the list X_0 … X_J
    (robust: S_0 … S_J) with J = n_horizons·N; ``certificate`` what the build proved;
    ``mode`` ``"robust"`` or ``"thesis"``; ``handover`` the LQR handover rule;
    ``indices`` the problem indices in ascending order; ``state_labels`` and
    ``groups`` (quantity → state indices, e.g. ``"position"``) for display.
    """

    def __init__(
        self,
        *,
        A: npt.ArrayLike,
        B: npt.ArrayLike,
        K: npt.ArrayLike,
        Q: npt.ArrayLike,
        R: npt.ArrayLike,
        P: npt.ArrayLike,
        N: int,
        n_horizons: int,
        X: CCG,
        U: CCG,
        D: CCG,
        design: Design,
        problems: Sequence[ConicProblem],
        Ts: float = float("nan"),
        name: str = "",
        state_labels: Sequence[str] = (),
        groups: Mapping[str, Sequence[int]] | None = None,
        solver: SolverName = "clarabel",
        time_budget: float | None = None,
        strict: bool = False,
        settings: Mapping[str, Any] | None = None,
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        if time_budget is not None and not (np.isfinite(time_budget) and time_budget > 0):
            raise ValueError(f"time_budget must be a positive number of seconds, got {time_budget}")
        self.A = _frozen(A)
        self.B = _frozen(B)
        self.K = _frozen(K)
        self.Q, self.R, self.P = _frozen(Q), _frozen(R), _frozen(P)
        self.N, self.n_horizons = int(N), int(n_horizons)
        self.X, self.U, self.D = X, U, D
        self.design = design
        self.mode: Mode = design.mode
        self.terminal: CCG = design.terminal
        self.sequence: list[CCG] = list(design.sequence)
        self.certificate: Certificate = design.certificate
        self.handover: Handover = design.handover
        self.Ts = float(Ts)
        self.name = name
        self.state_labels = tuple(state_labels) or tuple(
            f"x{i + 1}" for i in range(self.B.shape[0])
        )
        self.groups = {g: tuple(int(i) for i in idx) for g, idx in (groups or {}).items()}
        self.solver = solver
        self.time_budget = time_budget
        self.strict = strict
        self.n_x, self.n_u = self.B.shape
        if self.A.shape != (self.n_x, self.n_x) or self.K.shape != (self.n_u, self.n_x):
            raise ValueError(
                f"inconsistent model: A {self.A.shape}, B {self.B.shape}, K {self.K.shape}"
            )

        J = self.n_horizons * self.N
        self.sequence_length = J
        expected = list(range(0, J - self.N + 1) if self.mode == "thesis" else range(1, J + 1))
        by_index = {p.index: p for p in problems}
        if sorted(by_index) != expected or len(problems) != len(expected):
            raise ValueError(
                f"{self.mode} mode needs problems for indices {expected[0]}..{expected[-1]}, "
                f"the file holds {sorted(p.index for p in problems)}"
            )
        if len(self.sequence) != J + 1:
            raise ValueError(
                f"the sequence has {len(self.sequence)} sets, expected J + 1 = {J + 1}"
            )
        for p in problems:
            if (p.n_x, p.n_u) != (self.n_x, self.n_u):
                raise ValueError(f"problem {p.index} has n_x={p.n_x}, n_u={p.n_u}")
        self.indices: tuple[int, ...] = tuple(expected)
        self.problems: dict[int, ConicProblem] = {i: by_index[i] for i in expected}

        # Everything a tick touches is precomputed: dense b₀, B_x and a b buffer per
        # problem, slices of u(0), the ladder for every first choice.
        self._b0 = {i: np.ascontiguousarray(p.b0, dtype=float) for i, p in self.problems.items()}
        self._Bx = {i: np.ascontiguousarray(p.Bx, dtype=float) for i, p in self.problems.items()}
        self._bbuf = {i: np.empty_like(b0) for i, b0 in self._b0.items()}
        self._u0 = {i: slice(p.u_slice[0], p.u_slice[0] + p.n_u) for i, p in self.problems.items()}
        self._ladders = {i: self._ladder(i) for i in expected}
        self._checks = {i: SolutionCheck(p) for i, p in self.problems.items()}
        spread = max(float(np.abs(S.G).sum(axis=1).max(initial=0.0)) for S in design.sets)
        self.solution_tol = design.solver_margin / (
            float(np.abs(self.A).sum(axis=1).max()) + 2 + spread
        )
        if solver == "clarabel":
            cs = clarabel_settings(settings)
            self._backends: dict[int, Backend] = {
                i: _ClarabelBackend(p, cs) for i, p in self.problems.items()
            }
        else:
            make = _QocoBackend if solver == "qoco" else _OsqpBackend
            self._backends = {i: make(p, settings or {}) for i, p in self.problems.items()}

        h = self.handover
        self._box_lo = np.ascontiguousarray(h.box_lo, dtype=float)
        self._box_hi = np.ascontiguousarray(h.box_hi, dtype=float)
        self._inner_map = self._checked_inner_map(h.inner_map)
        self._membership = MembershipSolver(self.terminal)
        F = self.terminal
        self._linf = np.concatenate(
            [np.arange(sl.start, sl.stop) for kind, sl in F.blocks() if kind == "linf"] or [[]]
        ).astype(int)
        self._l2 = tuple(sl for kind, sl in F.blocks() if kind == "l2")
        self._project = InputProjector(U)
        self._mpc_reason = (
            "x outside the LQR handover set"
            if h.lqr_allowed
            else f"MPC keeps control, the LQR handover is off: {h.reason}"
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        solver: SolverName = "clarabel",
        time_budget: float | None = None,
        strict: bool = False,
        settings: Mapping[str, Any] | None = None,
    ) -> Controller:
        """Read a cache file written by ``ccgmpc build`` and set up the solvers.

        Raises :class:`ccgmpc.data.artifacts.CacheError` for a file the cache refuses and
        ValueError for artifacts that are inconsistent with the runtime's rules.
        """
        from ccgmpc.runtime.cache import read_artifacts

        return cls.from_artifacts(
            read_artifacts(path),
            solver=solver,
            time_budget=time_budget,
            strict=strict,
            settings=settings,
        )

    @classmethod
    def from_artifacts(
        cls,
        artifacts: Artifacts,
        solver: SolverName = "clarabel",
        time_budget: float | None = None,
        strict: bool = False,
        settings: Mapping[str, Any] | None = None,
    ) -> Controller:
        """A controller from artifacts already in memory (see :meth:`load`)."""
        a = artifacts
        if a.mode != a.design.mode:
            raise ValueError(
                f"artifacts mode {a.mode!r} differs from design mode {a.design.mode!r}"
            )
        return cls(
            A=a.A, B=a.B, K=a.K, Q=a.Q, R=a.R, P=a.P, N=a.N, n_horizons=a.n_horizons,
            X=a.X, U=a.U, D=a.D,
            design=a.design, problems=a.problems, Ts=a.Ts, name=a.name,
            state_labels=a.state_labels, groups=a.groups,
            solver=solver, time_budget=time_budget, strict=strict, settings=settings,
        )  # fmt: skip

    def _ladder(self, first: int) -> tuple[int, ...]:
        """first, then larger indices ascending, then smaller ones descending."""
        lo, hi = self.indices[0], self.indices[-1]
        return (first, *range(first + 1, hi + 1), *range(first - 1, lo - 1, -1))

    # ------------------------------------------------------------------ rules
    def index_for_tick(self, k: int) -> int:
        """First-choice problem index at tick k.

        Thesis: j = max((n_horizons−1)·N − k, 0).  Robust: m = max(J − k, 1), J = n_horizons·N.
        """
        if self.mode == "thesis":
            return max((self.n_horizons - 1) * self.N - k, 0)
        return max(self.sequence_length - k, 1)

    def _checked_inner_map(self, inner_map: np.ndarray | None) -> np.ndarray | None:
        """The stored G⁺, refused unless X_0 is unconstrained and G G⁺ = I (so ξ = G⁺(x − c)
        really satisfies G ξ + c = x and the stage-2 test is sound)."""
        if inner_map is None:
            return None
        F = self.terminal
        M = np.ascontiguousarray(inner_map, dtype=float)
        if (
            not F.is_unconstrained
            or M.shape != (F.n_generators, F.dim)
            or not np.allclose(F.G @ M, np.eye(F.dim), rtol=0.0, atol=1e-9)
        ):
            raise ValueError("the handover's inner map is not a right inverse of X_0's generators")
        return M

    def in_handover_set(self, x: np.ndarray) -> bool:
        """x ∈ X_0, decided in the three stages of the module docstring."""
        if (x < self._box_lo).any() or (x > self._box_hi).any():
            return False
        if self._inner_map is not None:
            xi = self._inner_map @ (x - self.terminal.c)
            if (self._linf.size == 0 or np.abs(xi[self._linf]).max() <= 1.0) and all(
                float(np.linalg.norm(xi[sl])) <= 1.0 for sl in self._l2
            ):
                return True
        return self._membership.depth(x) <= 1.0 + self.handover.tol

    def lqr(self, x: np.ndarray) -> np.ndarray:
        """The LQR input u = −K x."""
        return -(self.K @ x)

    def _check(self, x: npt.ArrayLike, k: int) -> np.ndarray:
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
            raise ValueError(f"the tick k must be a non-negative integer, got {k!r}")
        try:
            xv = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"the state x must be numeric: {exc}") from None
        if xv.shape != (self.n_x,):
            raise ValueError(f"the state x must have shape ({self.n_x},), got {xv.shape}")
        if not np.isfinite(xv).all():
            raise ValueError(f"the state x has non-finite entries: {xv}")
        return xv

    # ------------------------------------------------------------------ the tick
    def step(self, x: npt.ArrayLike, k: int) -> StepResult:
        """The input for state x at tick k (rules in the module docstring).

        Raises ValueError for a state of the wrong shape or with non-finite
        entries and for a tick that is not a non-negative integer; RuntimeError
        when every problem fails and the controller is strict.
        """
        t0 = perf_counter()
        xv = self._check(x, k)
        if self.handover.lqr_allowed and self.in_handover_set(xv):
            u = -(self.K @ xv)
            return StepResult(
                u, "lqr", None, "LQR u = -K x", 0.0, perf_counter() - t0, 0, None, None, False,
                "x inside the LQR handover set",
            )  # fmt: skip

        first = self.index_for_tick(int(k))
        solve_time = 0.0
        iterations = 0
        failures: list[str] = []
        for idx in self._ladders[first]:
            b = self._bbuf[idx]
            np.dot(self._Bx[idx], xv, out=b)
            b += self._b0[idx]
            ts = perf_counter()
            ok, words, z, its = self._backends[idx].solve(b)
            solve_time += perf_counter() - ts
            iterations += its
            zv = np.asarray(z)
            if ok and (v := self._checks[idx].violation(zv, b)) > self.solution_tol:
                ok, words = False, f"solution violates its constraints by {v:.1e}"
            if ok:
                problem = self.problems[idx]
                status = (
                    words if not failures else f"{words} at index {idx}; " + "; ".join(failures)
                )
                reason = self._mpc_reason
                over = self.time_budget is not None and solve_time > self.time_budget
                if over:
                    reason += f"; solve time {solve_time * 1e3:.3g} ms exceeded the budget"
                return StepResult(
                    zv[self._u0[idx]].copy(), "mpc", idx, status, solve_time,
                    perf_counter() - t0, iterations, problem.states(zv), problem.inputs(zv),
                    over, reason,
                )  # fmt: skip
            failures.append(f"index {idx} {words}")

        status = f"all {len(failures)} problems failed (" + "; ".join(failures) + ")"
        if self.strict:
            raise RuntimeError(f"no MPC problem solved at tick {k}: {status}")
        reason = "fallback u = Π_U(-K x): no problem in the ladder was solved"
        over = self.time_budget is not None and solve_time > self.time_budget
        if over:
            reason += f"; solve time {solve_time * 1e3:.3g} ms exceeded the budget"
        u = self._project(-(self.K @ xv))
        return StepResult(
            u, "fallback", None, status, solve_time, perf_counter() - t0, iterations, None, None,
            over, reason,
        )  # fmt: skip

    def __repr__(self) -> str:
        return (
            f"Controller({self.name or 'unnamed'}, mode={self.mode}, solver={self.solver}, "
            f"n_x={self.n_x}, n_u={self.n_u}, N={self.N}, n_horizons={self.n_horizons}, "
            f"problems={self.indices[0]}..{self.indices[-1]})"
        )


def _frozen(value: npt.ArrayLike) -> np.ndarray:
    arr = np.array(value, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr
