"""The online controller: load a compiled cache file, then one conic solve per tick.

`Controller.load(path)` reads the artifacts written by ``ccgmpc build`` and
creates one solver per compiled problem, once (per thread, see below).  Each
problem is held in Clarabel form (see :mod:`ccgmpc.data.conic`)

    min ½ zᵀ P z + qᵀ z   s.t.   A z + s = b(x),   s ∈ K,   b(x) = b₀ + B_x x,

so a tick only computes b(x) into a preallocated buffer, hands it to the solver
(``update(b=…)``) and solves; P, q, A and the cones never change.

Control law at tick k with measured state x (docs/runtime.md has the proofs):

1. **Tick.**  ``step(x)`` uses the controller's own tick counter (0 after
   :meth:`Controller.load` and :meth:`Controller.reset`, +1 per step);
   ``step(x, k)`` overrides it and the counter continues from k + 1.
2. **LQR handover.**  If the certificate allows it (``design.handover``) and
   x ∈ X_0, the input is the LQR law u = −K x.  Membership is decided in three
   stages (:class:`~ccgmpc.data.design.Handover`) so the common cases cost
   microseconds: outside the interval hull [box_lo, box_hi] → no; else, when
   an inner map G⁺ is stored, ξ = G⁺(x − c) with every block norm ≤ 1 → yes
   (sufficient, since G ξ + c = x); else, for a zonotope-plus-ellipsoid X_0, the
   box least-squares test of :mod:`ccgmpc.runtime.handover` (sufficient); else the
   exact conic membership test
   (:class:`MembershipSolver`; a solver failure counts as "not inside", so
   MPC keeps control).  (Thesis convention §4.2.2: K is the dlqr gain and the
   closed loop is A_cl = A − B K.)  If the handover is not allowed, MPC keeps
   control and the step's ``reason`` says why.
3. **Index rule.**  Thesis mode: problems j = 0 … (n_horizons−1)·N, first choice
   j = max((n_horizons−1)·N − k, 0).  Robust mode: problems m = 1 … J with
   J = n_horizons·N, first choice m = max(J − k, 1).
4. **Ladder.**  The first choice, then the larger indices ascending, then the
   smaller ones descending — skipping every problem whose region (S_m in
   robust mode, X_{min(j+N,J)} in thesis mode) has an interval hull that
   excludes x, so a state outside every region costs microseconds.  Guarantee
   (robust mode): the problem at m is feasible for every x ∈ S_m, so if
   x ∈ S_m for *some* m, some problem in the ladder is feasible.
5. **Polish** (default; ``polish=False`` at load turns it off).  Each answer is
   first polished to the KKT point of its active set (:mod:`ccgmpc.runtime.polish`);
   a polished answer that passes the KKT check is judged first, then, if it fails
   or is refused, the interior-point answer.  When the polish fails on the answer of
   a solver that can continue its iteration (the dense solver's ``refine``), the
   iteration continues to a tight tolerance and that answer is polished; if that
   fails too the loose answer is judged, with no retry unless it is refused.  When
   the polish fails on the loose first solve of another solver (or on a retry solved
   only to reduced accuracy) and a retry is left, that answer is kept in reserve and
   the next retry tries for an exact one.  The rule below decides acceptance either
   way.
   **Successor certificate** (robust mode).  An answer counts only if its
   u(0), pulled exactly into U (:class:`InputProjector`), gives a true
   successor A x + B u(0) that :class:`SuccessorCertificate` places within the
   certificate's margin ε of Ŝ_{m−1}; Ŝ_{m−1} ⊕ ε·B∞ ⊕ D ⊆ S_{m−1} then gives
   x⁺ ∈ S_{m−1} for every d ∈ D, whatever accuracy the solver reported.  An
   answer that fails, and a solve that ends in anything but a verdict of
   infeasibility, is solved again by Clarabel with each of the settings of
   :data:`~ccgmpc.runtime.backends.RETRY_CLARABEL` in turn.  Thesis mode checks
   the answer's own constraints only (:class:`SolutionCheck`).
6. **Time budget.**  Before each solve the elapsed time is compared with the
   budget (default half of Ts); once it is spent the ladder stops.
7. **Fallback.**  If no problem gives an accepted answer: with ``strict=True``
   a RuntimeError; otherwise u = Π_U(−K x), the LQR input pulled radially
   into U without overflow (finite for every finite x), ``mode="fallback"``.

Every returned u is finite and lies in U (by U's exact gauge test when U is
a box, a ball or an ellipsoid).  A Rust panic inside a solver is a
:class:`~ccgmpc.data.artifacts.CacheError` at load and a failed problem at a
tick.  **Threads:** :meth:`Controller.step` may be called from several threads
at once; each thread gets its own solver workspace (built on its first step),
so results are those of a sequential run.  The tick counter is shared: with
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
from ccgmpc.runtime.backends import (
    POLISHED_CLARABEL,
    POLISHED_GENERATED,
    RETRY_CLARABEL,
    SOLVERS,
    Backend,
    BackendFactory,
    SolverName,
    backend_factory,
    is_panic,
)
from ccgmpc.runtime.checks import (
    InputProjector,
    MembershipSolver,
    SolutionCheck,
    SuccessorCertificate,
)
from ccgmpc.runtime.handover_decision import HandoverDecision
from ccgmpc.runtime.ipm import IPM_NOTE, IPM_TOL, UNPOLISHED_IPM_TOL, dense_ipm_factory
from ccgmpc.runtime.ipm import compiled_library as ipm_library
from ccgmpc.runtime.polish import Polisher
from ccgmpc.sets import CCG

if TYPE_CHECKING:
    from ccgmpc.data.artifacts import Artifacts

StepMode = Literal["lqr", "mpc", "fallback"]

BUDGET_FRACTION = 0.5
"""Default time budget of a tick as a fraction of the sampling time Ts."""

REGION_TOL = 1e-9
"""x is accepted in S_m when its membership depth is ≤ 1 + REGION_TOL (:meth:`in_region`)."""

HULL_SLACK = 1e-6
"""Relative widening of each region's interval hull in the ladder's pre-screen, so that
support values computed to solver accuracy never exclude a state of the region."""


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
    out during the step (the ladder was stopped, or the accepted answer came
    late).  ``status`` says what the solver(s) reported and ``reason`` why this
    mode and index were used.  ``tick`` is the k the step used, and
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


class _Workspace:
    """Everything a tick mutates, one per thread: solvers, b buffers, membership solvers."""

    def __init__(self, ctrl: Controller, first: bool) -> None:
        self.ctrl = ctrl
        self.backends: dict[int, Backend | None] = {}
        for i, p in ctrl.problems.items():
            if first:
                self.backends[i] = ctrl._make(p)
            else:
                self.backend(i, 0)
        self.retries: dict[tuple[int, int], Backend | None] = {}
        self.bbuf = {i: np.empty_like(b0) for i, b0 in ctrl._b0.items()}
        self.successors = (
            {m: SuccessorCertificate(ctrl.design.tightened[m - 1]) for m in ctrl.indices}
            if ctrl.mode == "robust"
            else {}
        )
        self.handover = MembershipSolver(ctrl.terminal)
        self.regions: dict[int, MembershipSolver] = {}

    def backend(self, idx: int, attempt: int) -> Backend | None:
        """The solver of problem ``idx`` for attempt 0 (the controller's backend) or retry
        ``attempt`` ≥ 1 (Clarabel with ``RETRY_CLARABEL[attempt − 1]``), built on first use;
        None when it cannot be built."""
        table: dict[Any, Backend | None] = self.backends if attempt == 0 else self.retries
        key: Any = idx if attempt == 0 else (idx, attempt)
        if key not in table:  # a solver that cannot be built is not tried again
            make = self.ctrl._make if attempt == 0 else self.ctrl._make_retries[attempt - 1]
            try:
                table[key] = make(self.ctrl.problems[idx])
            except Exception:
                table[key] = None
            except BaseException as exc:
                if not is_panic(exc):
                    raise
                table[key] = None
        return table[key]

    def region(self, m: int) -> MembershipSolver:
        if m not in self.regions:
            self.regions[m] = MembershipSolver(self.ctrl.sequence[m])
        return self.regions[m]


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
    ``successor_tol`` the ε within which a successor may miss Ŝ_{m−1} (the
    margin of the certificate's ``sequence.robust`` claim); ``time_budget`` the
    hard budget of a tick in seconds (None: unbounded); ``tick`` the counter
    ``step(x)`` uses.

    ``backend`` replaces the named solver by any factory of
    :class:`~ccgmpc.runtime.backends.Backend` objects (one per problem and
    thread).  An answer the successor certificate rejects, or a solve without a
    verdict, is solved again by Clarabel with each of
    :data:`~ccgmpc.runtime.backends.RETRY_CLARABEL` in turn, whatever the
    backend.  Thread safety: see the module docstring.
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
        backend: BackendFactory | None = None,
        polish: bool = True,
    ) -> None:
        if backend is None and solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        if time_budget is not None and not time_budget > 0:
            raise ValueError(
                f"time_budget must be a positive number of seconds (inf: none), got {time_budget}"
            )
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
        self.backend_note = f"{solver} on every problem"
        self.time_budget = tick_budget(time_budget, self.Ts)
        time_budget = self.time_budget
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
        if self.mode == "robust" and len(design.tightened) < J:
            raise ValueError(f"robust mode needs {J} tightened sets, has {len(design.tightened)}")
        for p in problems:
            if (p.n_x, p.n_u) != (self.n_x, self.n_u):
                raise ValueError(f"problem {p.index} has n_x={p.n_x}, n_u={p.n_u}")
        self.indices: tuple[int, ...] = tuple(expected)
        self.problems: dict[int, ConicProblem] = {i: by_index[i] for i in expected}

        self._b0 = {i: np.ascontiguousarray(p.b0, dtype=float) for i, p in self.problems.items()}
        self._Bx = {i: np.ascontiguousarray(p.Bx, dtype=float) for i, p in self.problems.items()}
        self._ladders = {i: self._ladder(i) for i in expected}
        self._checks = (  # thesis mode's acceptance test; robust mode certifies successors
            {i: SolutionCheck(p) for i, p in self.problems.items()} if self.mode == "thesis" else {}
        )
        self._polishers = {i: Polisher(p) for i, p in self.problems.items()} if polish else {}
        engines = {pol.engine for pol in self._polishers.values()}
        self.polish_note = (
            "off" if not polish else f"{'/'.join(sorted(engines)) or 'none'} active-set polish"
        )
        spread = max(float(np.abs(S.G).sum(axis=1).max(initial=0.0)) for S in design.sets)
        self.solution_tol = design.solver_margin / (
            float(np.abs(self.A).sum(axis=1).max()) + 2 + spread
        )
        robust_claim = [c for c in design.certificate.claims if c.name == "sequence.robust"]
        self.successor_tol = (
            min(design.solver_margin, robust_claim[0].margin)
            if robust_claim
            else design.solver_margin
        )
        self._hulls = {i: self._hull(self._region_index(i)) for i in expected}
        self._xi: dict[int, slice | None] = {}

        budget = {} if time_budget is None else {"time_limit": float(time_budget)}
        if backend is not None:
            self._make: BackendFactory = backend
        else:
            loose = POLISHED_CLARABEL if polish else {}
            extra = {**budget, **loose} if solver in ("clarabel", "ipm") else {}
            if solver == "ipm":
                tol = IPM_TOL if polish else UNPOLISHED_IPM_TOL
                behind = backend_factory("clarabel", {**extra, **(settings or {})})
                self._make = dense_ipm_factory(behind, tol=tol)
            else:
                self._make = backend_factory(solver, {**extra, **(settings or {})})
        self._make_retries: tuple[BackendFactory, ...] = tuple(
            backend_factory("clarabel", {**budget, **retry}) for retry in RETRY_CLARABEL
        )

        h = self.handover
        self._handover_decision = HandoverDecision(self.terminal, h)
        self._project = InputProjector(U)
        self._mpc_reason = (
            "x outside the LQR handover set"
            if h.lqr_allowed
            else f"MPC keeps control, the LQR handover is off: {h.reason}"
        )
        self._tick = 0
        self._tick_lock = threading.Lock()
        self._local = threading.local()
        self._workspace()
        if self.mode == "robust":
            self._locate_generators()

    # ------------------------------------------------------------------ construction
    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        solver: SolverName | Literal["auto"] = "auto",
        time_budget: float | None = None,
        strict: bool = False,
        settings: Mapping[str, Any] | None = None,
        backend: BackendFactory | None = None,
        polish: bool = True,
    ) -> Controller:
        """Read a cache file written by ``ccgmpc build`` and set up the solvers.

        ``time_budget`` (seconds) defaults to ``BUDGET_FRACTION``·Ts; ``math.inf``
        removes it.  Raises
        :class:`ccgmpc.data.artifacts.CacheError` for a file the cache refuses
        or whose problems make a solver panic, and ValueError for artifacts
        that are inconsistent with the runtime's rules.  ``solver="auto"`` uses the
        fastest backend present (:func:`~ccgmpc.runtime.backends.auto_backend`): the
        compiled dense interior-point solver, else the build's generated solvers when
        they exist for this platform and pass their SHA-256 checks, else Clarabel, each
        with Clarabel behind it.  ``"generated"`` asks for the generated solvers (and
        warns when it falls back); ``backend_note`` says which backend runs and why.
        ``polish`` (default on) polishes every interior-point answer and applies the
        polished u(0) when the KKT check certifies it (:attr:`StepResult.polished`);
        the interior-point solvers then stop at :data:`POLISHED_CLARABEL` /
        :data:`POLISHED_GENERATED`, since the polish, not the solver, makes u(0) exact.
        """
        from ccgmpc.data.reader import read_artifacts

        artifacts = read_artifacts(path)
        note = f"{solver} on every problem"
        no_ipm = ""
        if backend is None and solver == "auto":
            lib, why = ipm_library()
            if lib is not None:
                solver, note = "ipm", IPM_NOTE
            else:
                no_ipm = f"; no dense interior-point solver: {why}"
        if backend is None and solver in ("auto", "generated"):
            from ccgmpc.runtime.generated import generated_factory

            loose = POLISHED_CLARABEL if polish else {}
            limit = tick_budget(time_budget, artifacts.Ts)
            budget = {} if limit is None else {"time_limit": limit}
            fallback = backend_factory("clarabel", {**budget, **loose, **(settings or {})})
            backend, note = generated_factory(
                path,
                artifacts.problems,
                fallback,
                settings=POLISHED_GENERATED if polish else None,
                warn=solver == "generated",
            )
            solver = "clarabel" if backend is None else "generated"
            note += no_ipm
        controller = cls.from_artifacts(
            artifacts,
            solver=solver,  # type: ignore[arg-type]
            time_budget=time_budget,
            strict=strict,
            settings=settings,
            backend=backend,
            source=str(path),
            polish=polish,
        )
        controller.backend_note = note
        return controller

    @classmethod
    def from_artifacts(
        cls,
        artifacts: Artifacts,
        solver: SolverName = "clarabel",
        time_budget: float | None = None,
        strict: bool = False,
        settings: Mapping[str, Any] | None = None,
        backend: BackendFactory | None = None,
        source: str = "artifacts",
        polish: bool = True,
    ) -> Controller:
        """A controller from artifacts already in memory (see :meth:`load`)."""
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
                backend=backend, polish=polish,
            )  # fmt: skip
        except BaseException as exc:
            if is_panic(exc):
                raise CacheError(
                    f"{source}: a solver panicked while reading the problems ({exc}); "
                    "rebuild with `ccgmpc build --force`"
                ) from None
            raise

    def _workspace(self) -> _Workspace:
        """This thread's workspace, built on first use.

        The constructor builds the first one and lets a failing backend raise (a panic
        becomes a CacheError at load); later threads mark a failing backend as missing,
        and its problem then fails at every tick of that thread."""
        ws = getattr(self._local, "ws", None)
        if ws is None:
            ws = _Workspace(self, first=not hasattr(self, "_first_workspace"))
            self._first_workspace = True
            self._local.ws = ws
        return ws

    def _locate_generators(self) -> None:
        """Find, once, where each robust problem's solution holds the generator vector ξ of
        its stage set Ŝ_{m−1} (x(1) = G ξ + c).

        Problem m is solved at x = A⁻¹ y_c, y_c = G ξ_c + c the central point of Ŝ_{m−1}
        that the certificate already holds: u = 0 reaches y_c, and y_c ∈ Ŝ_{m−1} ⊆ S_{m−1}
        keeps the rest of the horizon feasible, so the problem is feasible there.  The
        slice is only a hint: :meth:`SuccessorCertificate.miss` certifies any ξ it is
        given, and a tick whose hint does not certify solves for a candidate instead."""
        ws = self._workspace()
        for m, problem in self.problems.items():
            self._xi[m] = None
            backend = ws.backends.get(m)
            try:
                x = np.linalg.solve(self.A, ws.successors[m].central_point())
            except np.linalg.LinAlgError:
                continue
            if backend is None or not np.isfinite(x).all():
                continue
            ok, _, z, _ = self._solve(backend, problem.b(x))
            zv = np.asarray(z, dtype=float) if ok else np.zeros(0)
            if zv.shape == (problem.n_variables,) and np.isfinite(zv).all():
                self._xi[m] = ws.successors[m].locate(zv, problem.states(zv)[1])

    def _ladder(self, first: int) -> tuple[int, ...]:
        """first, then larger indices ascending, then smaller ones descending."""
        lo, hi = self.indices[0], self.indices[-1]
        return (first, *range(first + 1, hi + 1), *range(first - 1, lo - 1, -1))

    def _region_index(self, idx: int) -> int:
        """The sequence index of the set on which problem ``idx`` is feasible."""
        if self.mode == "thesis":
            return min(idx + self.N, self.sequence_length)
        return idx

    def _hull(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """A box containing the region S_m, with no solve: for x = c + G ξ with every block
        norm ≤ 1, |x_i − c_i| ≤ Σ_b ‖G_{i,b}‖_* (ℓ1 for ℓ∞ blocks, ℓ2 for ℓ2 blocks), by
        Hölder; the equality rows only shrink the set.  Widened by ``HULL_SLACK`` relative
        and ``REGION_TOL`` so that rounding never excludes a state of the region."""
        S = self.sequence[m]
        radius = np.zeros(S.dim)
        for kind, sl in S.blocks():
            block = S.G[:, sl]
            radius += np.abs(block).sum(axis=1) if kind == "linf" else np.linalg.norm(block, axis=1)
        pad = HULL_SLACK * radius + REGION_TOL * (1.0 + np.abs(S.c) + radius)
        return np.asarray(S.c - radius - pad, dtype=float), np.asarray(
            S.c + radius + pad, dtype=float
        )

    # ------------------------------------------------------------------ rules
    @property
    def polish(self) -> bool:
        """Whether answers are polished (fixed at construction; see :meth:`load`)."""
        return bool(self._polishers)

    @property
    def tick(self) -> int:
        """The k that ``step(x)`` will use next."""
        return self._tick

    def reset(self, k: int = 0) -> None:
        """Restart the tick counter at k (0: a new flight from the start of the sequence)."""
        self._tick = self._tick_value(k)

    def index_for_tick(self, k: int) -> int:
        """First-choice problem index at tick k.

        Thesis: j = max((n_horizons−1)·N − k, 0).  Robust: m = max(J − k, 1), J = n_horizons·N.
        """
        if self.mode == "thesis":
            return max((self.n_horizons - 1) * self.N - k, 0)
        return max(self.sequence_length - k, 1)

    def in_handover_set(self, x: np.ndarray) -> bool:
        """x ∈ X_0, decided in the stages of :mod:`ccgmpc.runtime.handover_decision`."""
        return self._handover_decision.contains(x, self._workspace().handover)

    def region_depth(self, x: npt.ArrayLike, m: int) -> float:
        """The membership depth of x in S_m (X_m in thesis mode): x ∈ S_m iff ≤ 1."""
        xv = self._state(x)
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

    @staticmethod
    def _tick_value(k: object) -> int:
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
            raise ValueError(f"the tick k must be a non-negative integer, got {k!r}")
        return int(k)

    def _state(self, x: npt.ArrayLike) -> np.ndarray:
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
    def step(self, x: npt.ArrayLike, k: int | None = None) -> StepResult:
        """The input for state x at tick k (rules in the module docstring).

        Without k the controller's own counter is used; either way the counter
        continues from k + 1.  Raises ValueError for a state of the wrong shape
        or with non-finite entries and for a tick that is not a non-negative
        integer; RuntimeError when every problem fails and the controller is
        strict.
        """
        ws = self._workspace()
        t0 = perf_counter()
        xv = self._state(x)
        with self._tick_lock:
            tick = self._tick if k is None else self._tick_value(k)
            self._tick = tick + 1
        if self.handover.lqr_allowed and self.in_handover_set(xv):
            u = self._project(-(self.K @ xv))
            return StepResult(
                u, "lqr", None, "LQR u = -K x", 0.0, perf_counter() - t0, 0, None, None, False,
                "x inside the LQR handover set", tick,
            )  # fmt: skip

        first = self.index_for_tick(tick)
        solve_time = 0.0
        iterations = 0
        failures: list[str] = []
        over = False
        skipped = 0
        for idx in self._ladders[first]:
            lo, hi = self._hulls[idx]
            if (xv < lo).any() or (xv > hi).any():
                skipped += 1
                continue
            b = ws.bbuf[idx]
            with np.errstate(over="ignore", invalid="ignore"):
                np.dot(self._Bx[idx], xv, out=b)
                b += self._b0[idx]
            if not np.isfinite(b).all():
                failures.append(f"index {idx} data overflow at this state")
                continue
            spare: tuple[tuple[np.ndarray, float | None, np.ndarray], str] | None = None
            for attempt in range(1 + len(self._make_retries)):
                if self.time_budget is not None and perf_counter() - t0 > self.time_budget:
                    over = True
                    break
                label = f"index {idx}" + (f" (retry {attempt})" if attempt else "")
                backend = ws.backend(idx, attempt)
                if backend is None:
                    failures.append(f"{label} has no working solver")
                    continue
                ts = perf_counter()
                ok, words, z, its = self._solve(backend, b)
                solve_time += perf_counter() - ts
                iterations += its
                if not ok:
                    failures.append(f"{label} {words}")
                    if words.startswith(("infeasible", "unbounded")):
                        break
                    continue
                polished_z, refined, more, seconds = self._exact_answer(idx, backend, b, z)
                iterations += more
                solve_time += seconds
                answer = self._accept(idx, xv, b, polished_z, ws) if polished_z is not None else ""
                polished = not isinstance(answer, str)
                if not polished:
                    answer = self._accept(idx, xv, b, z, ws)
                    last = attempt == len(self._make_retries) or refined
                    if self._polishers and not last and (attempt == 0 or words != "solved"):
                        # an unpolished answer of the loose first solve, or of a retry that
                        # was only solved to reduced accuracy, is kept in reserve while the
                        # next retry tries for an exact one
                        if not isinstance(answer, str):
                            spare = answer, words
                        failures.append(f"{label} polish not certified")
                        continue
                if isinstance(answer, str):
                    failures.append(f"{label} {answer}")
                    continue
                status = words + (f" at index {idx}; " + "; ".join(failures) if failures else "")
                return self._mpc_result(
                    idx, xv, answer, status, t0, solve_time, iterations, tick, polished
                )
            if spare is not None:
                status = f"{spare[1]} at index {idx}, unpolished; " + "; ".join(failures)
                return self._mpc_result(
                    idx, xv, spare[0], status, t0, solve_time, iterations, tick, False
                )
            if over:
                break

        if over:
            status = (
                f"time budget of {self.time_budget * 1e3:.3g} ms spent: ladder stopped after "
                f"{len(failures)} attempt(s)" + ("; " + "; ".join(failures) if failures else "")
            )
        elif not failures:
            status = f"x outside the interval hull of all {skipped} problem regions"
        else:
            status = f"all {len(failures)} attempts failed (" + "; ".join(failures) + ")"
        if self.strict:
            raise RuntimeError(f"no MPC problem solved at tick {tick}: {status}")
        u = self.fallback_input(xv)
        return StepResult(
            u, "fallback", None, status, solve_time, perf_counter() - t0, iterations, None, None,
            over, "fallback u = Π_U(-K x): no problem gave an accepted answer", tick,
        )  # fmt: skip

    def _mpc_result(
        self,
        idx: int,
        x: np.ndarray,
        answer: tuple[np.ndarray, float | None, np.ndarray],
        status: str,
        t0: float,
        solve_time: float,
        iterations: int,
        tick: int,
        polished: bool,
    ) -> StepResult:
        """The StepResult of an accepted answer (u, successor miss, z) of problem ``idx``."""
        u, miss, z = answer
        late = self.time_budget is not None and perf_counter() - t0 > self.time_budget
        reason = self._mpc_reason + ("; the answer came after the budget" if late else "")
        problem = self.problems[idx]
        return StepResult(
            u, "mpc", idx, status, solve_time, perf_counter() - t0, iterations,
            problem.states(z, x), problem.inputs(z), late, reason, tick, miss, polished,
        )  # fmt: skip

    def _polished_answer(self, idx: int, backend: Any, b: np.ndarray, z: Any) -> Any:
        """The polished z when the polish of problem ``idx`` passes its KKT check, else None.

        A polished answer is applied only if it also passes :meth:`_accept`; otherwise
        (and when the polish fails or raises) the interior-point answer is judged."""
        polisher = self._polishers.get(idx)
        if polisher is None:
            return None
        try:
            result = polisher.polish(np.asarray(z, dtype=float), b, getattr(backend, "dual", None))
        except Exception:
            return None
        return result.z if result.certified else None

    def _exact_answer(
        self, idx: int, backend: Any, b: np.ndarray, z: Any
    ) -> tuple[Any, bool, int, float]:
        """(polished z or None, whether the backend refined, its further iterations, the
        seconds they took): the polish of z, and when that does not certify and the backend
        can continue its last solve to a tighter tolerance (the dense solver's ``refine``),
        the polish of the refined answer."""
        polished = self._polished_answer(idx, backend, b, z)
        refine = getattr(backend, "refine", None)
        if polished is not None or not self._polishers or refine is None:
            return polished, False, 0, 0.0
        ts = perf_counter()
        try:
            more = refine()
        except Exception:
            more = None
        seconds = perf_counter() - ts
        if more is None:
            return None, False, 0, seconds
        return self._polished_answer(idx, backend, b, more[0]), True, more[1], seconds

    @staticmethod
    def _solve(backend: Backend, b: np.ndarray) -> tuple[bool, str, Any, int]:
        """backend.solve(b) with every solver error, Rust panics included, as a failure."""
        try:
            return backend.solve(b)
        except Exception as exc:
            return False, f"solver error ({type(exc).__name__}: {exc})", None, 0
        except BaseException as exc:
            if not is_panic(exc):
                raise
            return False, f"solver panicked ({exc})", None, 0

    def _accept(
        self, idx: int, x: np.ndarray, b: np.ndarray, z: Any, ws: _Workspace
    ) -> tuple[np.ndarray, float | None, np.ndarray] | str:
        """(u, successor miss, z) if the answer z of problem ``idx`` is accepted, else why not.

        u is u(0) pulled exactly into U; robust mode accepts iff the certified miss of
        A x + B u from Ŝ_{idx−1} is ≤ ``successor_tol``, thesis mode iff z violates its own
        constraints by at most ``solution_tol``.
        """
        zv = np.asarray(z, dtype=float)
        if zv.shape != (self.problems[idx].n_variables,) or not np.isfinite(zv).all():
            return "answer is not a finite vector of the problem's size"
        u = self._project(self.problems[idx].first_input(zv))
        if self.mode == "thesis":
            v = self._checks[idx].violation(zv, b)
            if v > self.solution_tol:
                return f"solution violates its constraints by {v:.1e}"
            return u, None, zv
        y = self.A @ x + self.B @ u
        hint = self._xi.get(idx)
        miss = ws.successors[idx].miss(y, zv[hint]) if hint is not None else np.inf
        if miss > self.successor_tol:
            miss = ws.successors[idx].miss(y)
        if miss > self.successor_tol:
            return f"successor misses Ŝ_{idx - 1} by {miss:.1e} > {self.successor_tol:.1e}"
        return u, miss, zv

    def __repr__(self) -> str:
        return (
            f"Controller({self.name or 'unnamed'}, mode={self.mode}, solver={self.solver}, "
            f"n_x={self.n_x}, n_u={self.n_u}, N={self.N}, n_horizons={self.n_horizons}, "
            f"problems={self.indices[0]}..{self.indices[-1]})"
        )


def tick_budget(time_budget: float | None, Ts: float) -> float | None:
    """The hard budget of a tick in seconds, None for none: ``time_budget`` as given
    (``math.inf`` meaning none), or ``BUDGET_FRACTION``·Ts when it is None and Ts is a
    positive number."""
    if time_budget is None and np.isfinite(Ts) and Ts > 0:
        time_budget = BUDGET_FRACTION * Ts
    return None if time_budget is None or np.isinf(time_budget) else float(time_budget)


def _frozen(value: npt.ArrayLike) -> np.ndarray:
    arr = np.array(value, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr
