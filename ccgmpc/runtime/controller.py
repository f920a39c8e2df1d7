"""The online controller: load a compiled cache file, then one conic solve per tick.

`Controller.load(path)` reads the artifacts written by ``ccgmpc build`` and
creates one solver per compiled problem, once (per thread, see below).  Each
problem is held in Clarabel form (see :mod:`ccgmpc.data.conic`)

    min ½ zᵀ P z + qᵀ z   s.t.   A z + s = b(x),   s ∈ K,   b(x) = b₀ + B_x x,

so a tick only computes b(x) into a preallocated buffer, hands it to the solver
and solves; P, q, A and the cones never change.  docs/runtime.md has the proofs.
One concept per module:

* the state rule (:mod:`ccgmpc.runtime.state`): x must be a real floating-point
  vector of shape (n_x,) with finite entries, else ValueError;
* the LQR handover (:mod:`ccgmpc.runtime.handover_decision`): if the certificate
  allows it and x ∈ X_0, u = Π_U(−K x) (thesis §4.2.2: A_cl = A − B K);
* the tick (:mod:`ccgmpc.runtime.tick`): the index rule, the ladder over indices with
  the Clarabel retries, and the time budget (default half of Ts);
* the answer judge (:mod:`ccgmpc.runtime.judge`): polish, exact answer, and acceptance
  by the successor certificate (robust) or the solution check (thesis);
* the backend (:mod:`ccgmpc.runtime.policy`, the one rule for every entry point) and
  the solver statuses (:mod:`ccgmpc.runtime.status`);
* the fallback: when no problem gives an accepted answer in time, u = Π_U(−K x) pulled
  radially into U without overflow, ``mode="fallback"`` (with ``strict=True`` a
  RuntimeError).

Every returned u is finite and lies in U (by U's exact gauge test when U is a box, a
ball or an ellipsoid).  A Rust panic inside a solver is a
:class:`~ccgmpc.data.artifacts.CacheError` at load and a failed problem at a tick.
**Threads:** :meth:`Controller.step` may be called from several threads at once; each
thread gets its own :class:`~ccgmpc.runtime.workspace.Workspace` (built on its first
step), so results are those of a sequential run.  The tick counter is shared: with
several threads, pass k.

The runtime imports only numpy, scipy, the solvers and the data and set layers;
it never imports cvxpy (importing it costs about a second).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from time import perf_counter
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from ccgmpc.data.artifacts import CacheError
from ccgmpc.data.certificate import Certificate
from ccgmpc.data.conic import ConicProblem
from ccgmpc.data.design import Design, Handover, Mode
from ccgmpc.runtime.backends import BackendFactory, is_panic
from ccgmpc.runtime.checks import InputProjector
from ccgmpc.runtime.handover_decision import HandoverConstants, HandoverDecision
from ccgmpc.runtime.judge import Judge, locate_hints
from ccgmpc.runtime.policy import Choice, choose_backend, retry_factories
from ccgmpc.runtime.polish import Polisher
from ccgmpc.runtime.state import as_state
from ccgmpc.runtime.tick import REGION_TOL, Accepted, Deadline, IndexRule, TickRun, tick_budget
from ccgmpc.runtime.workspace import Workspace
from ccgmpc.sets import CCG

if TYPE_CHECKING:
    from ccgmpc.data.artifacts import Artifacts
    from ccgmpc.runtime.tick import TickLog

StepMode = Literal["lqr", "mpc", "fallback"]


@dataclass(frozen=True, eq=False)
class StepResult:
    """What one :meth:`Controller.step` did.

    ``u`` is the input to apply, shape (n_u,), always finite and in U.
    ``mode`` is ``"lqr"`` (u = −K x), ``"mpc"`` (u = u(0) of problem ``index``,
    pulled exactly into U) or ``"fallback"`` (no problem gave an accepted
    answer, or the time budget ran out; u = Π_U(−K x)).  ``solve_time`` is the
    wall time spent inside the solver calls of this step (b update plus solve,
    summed over the ladder); ``step_time`` is the whole step.  ``iterations``
    sums the interior-point iterations.  ``predicted_states`` (N+1, n_x) and
    ``predicted_inputs`` (N, n_u) are the solved plan, ``None`` unless
    ``mode == "mpc"``.  ``budget_exceeded`` is True when the time budget ran
    out during the step (no further solve was started, or an answer was judged
    after it and not applied; a reserve answer accepted in time may still be).
    ``status`` says what the solver(s) reported and ``reason`` why this mode and
    index were used.  ``tick`` is the k the step used, and
    ``successor_miss`` (robust MPC steps only) the certified bound on the
    ∞-distance of A x + B u from Ŝ_{index−1} (≤ the certificate's margin).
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
    tick: int = 0
    successor_miss: float | None = None
    polished: bool = False
    """True when u(0) comes from the active-set polish and passed the KKT check
    (:mod:`ccgmpc.runtime.polish`); False when the interior-point answer is applied."""


class Controller:
    """The compiled MPC of one spec, ready to :meth:`step`.

    Attributes (read-only by convention): ``A, B`` the model x⁺ = A x + B u + d;
    ``K`` the LQR gain with u = −K x and A_cl = A − B K (thesis §4.2.2);
    ``Q, R, P`` the stage and terminal weights; ``N`` the horizon and
    ``n_horizons`` the number of horizons in the sequence; ``X, U, D`` the
    state, input and disturbance sets; ``terminal`` = X_0; ``sequence`` the
    list X_0 … X_J (robust: S_0 … S_J) with J = ``sequence_length`` =
    n_horizons·N; ``certificate`` what the build proved; ``mode`` ``"robust"``
    or ``"thesis"``; ``handover`` the LQR handover rule; ``indices`` the
    problem indices in ascending order; ``state_labels`` and ``groups``
    (quantity → state indices, e.g. ``"position"``) for display;
    ``successor_tol`` the ε within which a successor may miss Ŝ_{m−1} and
    ``solution_tol`` thesis mode's bound (:mod:`ccgmpc.runtime.judge`);
    ``time_budget`` the budget of a tick in seconds (None: unbounded;
    :mod:`ccgmpc.runtime.tick`); ``tick`` the counter ``step(x)`` uses;
    ``solver`` and ``backend_note`` the backend that runs and why
    (:func:`~ccgmpc.runtime.policy.choose_backend`).

    ``solver`` (default ``"auto"``) names the backend; ``backend`` replaces it by any
    factory of :class:`~ccgmpc.runtime.backends.Backend` objects (one per problem and
    thread); ``cache_file`` lets ``"auto"`` and ``"generated"`` find the build's
    generated solvers.  Whatever the backend, an answer the judge refuses, or a solve
    without a verdict, is solved again by Clarabel with each of
    :data:`~ccgmpc.runtime.backends.RETRY_CLARABEL` in turn.  Thread safety: see the
    module docstring.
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
        solver: Choice = "auto",
        time_budget: float | None = None,
        strict: bool = False,
        settings: Mapping[str, Any] | None = None,
        backend: BackendFactory | None = None,
        polish: bool = True,
        cache_file: str | os.PathLike[str] | None = None,
    ) -> None:
        if time_budget is not None and not time_budget > 0:
            raise ValueError(
                f"time_budget must be a positive number of seconds (inf: none), got {time_budget}"
            )
        self._set_model(A, B, K, Q, R, P, int(N), int(n_horizons), X, U, D, design)
        self.Ts, self.name, self.strict = float(Ts), name, strict
        self.state_labels = tuple(state_labels) or tuple(f"x{i + 1}" for i in range(self.n_x))
        self.groups = {g: tuple(int(i) for i in idx) for g, idx in (groups or {}).items()}
        self.time_budget = tick_budget(time_budget, self.Ts)
        self._rule = IndexRule(self.mode, self.N, self.n_horizons, self.sequence)
        self.sequence_length, self.indices = self._rule.sequence_length, self._rule.indices
        self.problems: dict[int, ConicProblem] = self._indexed(problems)
        self._b0 = {i: np.ascontiguousarray(p.b0, dtype=float) for i, p in self.problems.items()}
        self._Bx = {i: np.ascontiguousarray(p.Bx, dtype=float) for i, p in self.problems.items()}
        self._polishers = {i: Polisher(p) for i, p in self.problems.items()} if polish else {}
        engines = "/".join(sorted({pol.engine for pol in self._polishers.values()})) or "none"
        self.polish_note = f"{engines} active-set polish" if polish else "off"
        self._project = InputProjector(U)
        self._xi: dict[int, slice | None] = {}
        self._judge = Judge(self.A, design, self.problems, self._project, self._xi)
        self.solution_tol, self.successor_tol = self._judge.solution_tol, self._judge.successor_tol
        choice = choose_backend(
            solver, list(self.problems.values()), cache_file=cache_file, polish=polish,
            settings=settings, time_limit=self.time_budget, backend=backend,
        )  # fmt: skip
        self.solver, self.backend_note, self._make = choice.solver, choice.note, choice.factory
        self._make_retries: tuple[BackendFactory, ...] = retry_factories(self.time_budget)
        self._handover_decision = HandoverDecision(
            self.terminal, self.handover, (self.A, self.B, self.K)
        )
        self._mpc_reason = _mpc_reason(self.handover, self._handover_decision.tol)
        self._tick = 0
        self._tick_lock = threading.Lock()
        self._local = threading.local()
        ws = self._workspace()
        if self.mode == "robust":
            self._xi.update(locate_hints(self.A, self.problems, ws.backends, ws.successors))

    def _set_model(
        self, A: npt.ArrayLike, B: npt.ArrayLike, K: npt.ArrayLike, Q: npt.ArrayLike,
        R: npt.ArrayLike, P: npt.ArrayLike, N: int, n_horizons: int, X: CCG, U: CCG, D: CCG,
        design: Design,
    ) -> None:  # fmt: skip
        """The model, the sets and the design, checked for consistency."""
        self.A, self.B, self.K = _frozen(A), _frozen(B), _frozen(K)
        self.Q, self.R, self.P = _frozen(Q), _frozen(R), _frozen(P)
        self.N, self.n_horizons = N, n_horizons
        self.X, self.U, self.D = X, U, D
        self.design = design
        self.mode: Mode = design.mode
        self.terminal: CCG = design.terminal
        self.sequence: list[CCG] = list(design.sequence)
        self.certificate: Certificate = design.certificate
        self.handover: Handover = design.handover
        self.n_x, self.n_u = self.B.shape
        if self.A.shape != (self.n_x, self.n_x) or self.K.shape != (self.n_u, self.n_x):
            raise ValueError(
                f"inconsistent model: A {self.A.shape}, B {self.B.shape}, K {self.K.shape}"
            )
        J = N * n_horizons
        if len(self.sequence) != J + 1:
            n_sets = len(self.sequence)
            raise ValueError(f"the sequence has {n_sets} sets, expected J + 1 = {J + 1}")
        if self.mode == "robust" and len(design.tightened) < J:
            raise ValueError(f"robust mode needs {J} tightened sets, has {len(design.tightened)}")

    def _indexed(self, problems: Sequence[ConicProblem]) -> dict[int, ConicProblem]:
        """The problems by index, refused unless they are exactly those of the index rule
        and have the model's sizes."""
        expected = list(self.indices)
        by_index = {p.index: p for p in problems}
        if sorted(by_index) != expected or len(problems) != len(expected):
            raise ValueError(
                f"{self.mode} mode needs problems for indices {expected[0]}..{expected[-1]}, "
                f"the file holds {sorted(p.index for p in problems)}"
            )
        for p in problems:
            if (p.n_x, p.n_u) != (self.n_x, self.n_u):
                raise ValueError(f"problem {p.index} has n_x={p.n_x}, n_u={p.n_u}")
        return {i: by_index[i] for i in expected}

    # ------------------------------------------------------------------ construction
    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        solver: Choice = "auto",
        time_budget: float | None = None,
        strict: bool = False,
        settings: Mapping[str, Any] | None = None,
        backend: BackendFactory | None = None,
        polish: bool = True,
    ) -> Controller:
        """Read a cache file written by ``ccgmpc build`` and set up the solvers.

        ``time_budget`` (seconds) defaults to ``BUDGET_FRACTION``·Ts; ``math.inf``
        removes it.  Raises :class:`ccgmpc.data.artifacts.CacheError` for a file the
        cache refuses or whose problems make a solver panic, and ValueError for
        artifacts that are inconsistent with the runtime's rules.  ``solver`` is chosen
        by :func:`~ccgmpc.runtime.policy.choose_backend` (``"auto"``: the compiled dense
        interior-point solver, else the build's verified generated solvers, else
        Clarabel; ``"generated"`` warns when it falls back); ``backend_note`` says which
        backend runs and why.  ``polish`` (default on) polishes every interior-point
        answer and applies the polished u(0) when the KKT check certifies it
        (:attr:`StepResult.polished`).
        """
        from ccgmpc.data.reader import read_artifacts

        return cls.from_artifacts(
            read_artifacts(path), solver=solver, time_budget=time_budget, strict=strict,
            settings=settings, backend=backend, source=str(path), polish=polish,
            cache_file=path,
        )  # fmt: skip

    @classmethod
    def from_artifacts(
        cls,
        artifacts: Artifacts,
        solver: Choice = "auto",
        time_budget: float | None = None,
        strict: bool = False,
        settings: Mapping[str, Any] | None = None,
        backend: BackendFactory | None = None,
        source: str = "artifacts",
        polish: bool = True,
        cache_file: str | os.PathLike[str] | None = None,
    ) -> Controller:
        """A controller from artifacts already in memory (see :meth:`load`); pass the
        ``cache_file`` they were read from so that ``"auto"`` chooses as :meth:`load`
        does (without it the generated solvers cannot be found)."""
        a = artifacts
        if a.mode != a.design.mode:
            raise ValueError(
                f"artifacts mode {a.mode!r} differs from design mode {a.design.mode!r}"
            )
        try:
            return cls(
                A=a.A, B=a.B, K=a.K, Q=a.Q, R=a.R, P=a.P, N=a.N, n_horizons=a.n_horizons,
                X=a.X, U=a.U, D=a.D,
                design=a.design, problems=a.problems, Ts=a.Ts, name=a.name,
                state_labels=a.state_labels, groups=a.groups,
                solver=solver, time_budget=time_budget, strict=strict, settings=settings,
                backend=backend, polish=polish, cache_file=cache_file,
            )  # fmt: skip
        except BaseException as exc:
            if is_panic(exc):
                raise CacheError(
                    f"{source}: a solver panicked while reading the problems ({exc}); "
                    "rebuild with `ccgmpc build --force`"
                ) from None
            raise

    def _workspace(self) -> Workspace:
        """This thread's workspace, built on first use (the first one lets a failing
        backend raise: see :class:`~ccgmpc.runtime.workspace.Workspace`)."""
        ws = getattr(self._local, "ws", None)
        if ws is None:
            ws = Workspace(self, first=not hasattr(self, "_first_workspace"))
            self._first_workspace = True
            self._local.ws = ws
        return ws

    # ------------------------------------------------------------------ rules
    @property
    def polish(self) -> bool:
        """Whether answers are polished (fixed at construction; see :meth:`load`)."""
        return bool(self._polishers)

    def polisher(self, m: int) -> Polisher | None:
        """The polish of problem m (None when the controller does not polish)."""
        return self._polishers.get(m)

    def generator_hint(self, m: int) -> slice | None:
        """Where problem m's solution holds the generator vector of Ŝ_{m−1} that the judge
        hands to the successor certificate (located at load; None when none was found)."""
        return self._xi.get(m)

    def region_hull(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi): the widened interval hull of problem m's region; the ladder skips m for a
        state outside it (:class:`~ccgmpc.runtime.tick.IndexRule`)."""
        return self._rule.hull(m)

    def handover_constants(self) -> HandoverConstants:
        """The data of the handover's stages but the exact conic test
        (:class:`~ccgmpc.runtime.handover_decision.HandoverConstants`)."""
        return self._handover_decision.constants()

    @property
    def tick(self) -> int:
        """The k that ``step(x)`` will use next."""
        return self._tick

    def reset(self, k: int = 0) -> None:
        """Restart the tick counter at k (0: a new flight from the start of the sequence)."""
        self._tick = _tick_value(k)

    def index_for_tick(self, k: int) -> int:
        """First-choice problem index at tick k (:class:`~ccgmpc.runtime.tick.IndexRule`).

        Thesis: j = max((n_horizons−1)·N − k, 0).  Robust: m = max(J − k, 1), J = n_horizons·N.
        """
        return self._rule.first(k)

    def in_handover_set(self, x: np.ndarray) -> bool:
        """x ∈ X_0, decided in the stages of :mod:`ccgmpc.runtime.handover_decision`."""
        return self._handover_decision.contains(x, self._workspace().handover)

    def region_depth(self, x: npt.ArrayLike, m: int) -> float:
        """The membership depth of x in S_m (X_m in thesis mode): x ∈ S_m iff ≤ 1."""
        xv = as_state(x, self.n_x)
        if not 0 <= m <= self.sequence_length:
            raise ValueError(f"m must be in 0..{self.sequence_length}, got {m}")
        return self._workspace().region(m).depth(xv)

    def in_region(self, x: npt.ArrayLike, m: int) -> bool:
        """The runtime's membership test x ∈ S_m: depth ≤ 1 + ``REGION_TOL``."""
        return self.region_depth(x, m) <= 1.0 + REGION_TOL

    def lqr(self, x: np.ndarray) -> np.ndarray:
        """The LQR input u = −K x."""
        return -(self.K @ x)

    def fallback_input(self, x: np.ndarray) -> np.ndarray:
        """Π_U(−K x), computed from x / max|x| so that no product overflows."""
        scale = float(np.abs(x).max())
        if scale == 0.0:
            return self._project(np.zeros(self.n_u))
        return self._project.saturate(-(self.K @ (x / scale)), scale)

    # ------------------------------------------------------------------ the tick
    def step(self, x: npt.ArrayLike, k: int | None = None) -> StepResult:
        """The input for state x at tick k (rules in the module docstring).

        Without k the controller's own counter is used; either way the counter
        continues from k + 1.  Raises ValueError for a state that is not a real
        floating-point vector of shape (n_x,) with finite entries
        (:mod:`ccgmpc.runtime.state`) and for a tick that is not a non-negative
        integer; RuntimeError when no problem gives an accepted answer and the
        controller is strict.
        """
        ws = self._workspace()
        deadline = Deadline(perf_counter(), self.time_budget)
        xv = as_state(x, self.n_x)
        tick = self._advance(k)
        if self.handover.lqr_allowed and self.in_handover_set(xv):
            return StepResult(
                self._project(-(self.K @ xv)), "lqr", None, "LQR u = -K x", 0.0,
                perf_counter() - deadline.start, 0, None, None, deadline.spent(),
                "x inside the LQR handover set", tick,
            )  # fmt: skip
        retries = len(self._make_retries)
        run = TickRun(self._rule, self._judge, self._polishers, retries, ws, xv, deadline)
        accepted = run.run(self._rule.first(tick))
        if accepted is None:
            return self._fallback_result(xv, tick, run.log, deadline)
        return self._mpc_result(xv, tick, accepted, run.log, deadline)

    def _advance(self, k: int | None) -> int:
        """The tick this step uses (k, else the counter); the counter moves on to it + 1."""
        with self._tick_lock:
            tick = self._tick if k is None else _tick_value(k)
            self._tick = tick + 1
        return tick

    def _mpc_result(
        self, x: np.ndarray, tick: int, accepted: Accepted, log: TickLog, deadline: Deadline
    ) -> StepResult:
        """The StepResult of an answer accepted in time."""
        answer, problem = accepted.answer, self.problems[accepted.index]
        return StepResult(
            answer.u, "mpc", accepted.index, accepted.status, log.solve_time,
            perf_counter() - deadline.start, log.iterations, problem.states(answer.z, x),
            problem.inputs(answer.z), log.over, self._mpc_reason, tick, answer.miss,
            accepted.polished,
        )  # fmt: skip

    def _fallback_result(
        self, x: np.ndarray, tick: int, log: TickLog, deadline: Deadline
    ) -> StepResult:
        """The fallback Π_U(−K x), or RuntimeError for a strict controller."""
        over = log.over or deadline.spent()
        if log.over and self.time_budget is not None:
            status = (
                f"time budget of {self.time_budget * 1e3:.3g} ms spent: ladder stopped after "
                f"{len(log.failures)} attempt(s)"
                + ("; " + "; ".join(log.failures) if log.failures else "")
            )
        elif not log.failures:
            status = f"x outside the interval hull of all {log.skipped} problem regions"
        else:
            status = f"all {len(log.failures)} attempts failed (" + "; ".join(log.failures) + ")"
        if self.strict:
            raise RuntimeError(f"no MPC problem solved at tick {tick}: {status}")
        return StepResult(
            self.fallback_input(x), "fallback", None, status, log.solve_time,
            perf_counter() - deadline.start, log.iterations, None, None, over,
            "fallback u = Π_U(-K x): no problem gave an accepted answer", tick,
        )  # fmt: skip

    def __repr__(self) -> str:
        return (
            f"Controller({self.name or 'unnamed'}, mode={self.mode}, solver={self.solver}, "
            f"n_x={self.n_x}, n_u={self.n_u}, N={self.N}, n_horizons={self.n_horizons}, "
            f"problems={self.indices[0]}..{self.indices[-1]})"
        )


def _mpc_reason(handover: Handover, tol: float) -> str:
    """Why a tick is an MPC tick: x outside the handover set, or no handover at all (off by
    the certificate, or no tolerance τ_c certifiable at this terminal set)."""
    if not handover.lqr_allowed:
        return f"MPC keeps control, the LQR handover is off: {handover.reason}"
    if not tol >= 0:
        return (
            "MPC keeps control: no LQR handover tolerance τ_c can be certified at this "
            "terminal set (its invariance margin is below the LQR step's rounding)"
        )
    return "x outside the LQR handover set"


def _tick_value(k: object) -> int:
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
        raise ValueError(f"the tick k must be a non-negative integer, got {k!r}")
    return int(k)


def _frozen(value: npt.ArrayLike) -> np.ndarray:
    arr = np.array(value, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr
