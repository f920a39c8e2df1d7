"""Solver backends: one solver per compiled problem, built once; per tick only b changes.

Each backend takes a :class:`~ccgmpc.data.conic.ConicProblem` and answers
``solve(b) -> (status, words, z, iterations)`` (the :class:`Backend` protocol) with
``status`` a :class:`~ccgmpc.runtime.status.SolveStatus`.  A usable status is only
the solver's opinion: the controller decides with its own certificate whether an
answer is applied.  A backend object is not shared between threads; the controller
builds one set per thread.  Which backend runs is decided in one place,
:func:`ccgmpc.runtime.policy.choose_backend`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Literal, Protocol

import clarabel
import numpy as np
import scipy.sparse as sp

from ccgmpc.data.codegen_layout import qoco_rows
from ccgmpc.data.conic import ConeRows, ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.runtime.generated import QOCO_STATUS
from ccgmpc.runtime.status import SolveStatus

SolverName = Literal["clarabel", "ipm", "qoco", "osqp", "generated"]
SOLVERS: tuple[SolverName, ...] = ("clarabel", "ipm", "qoco", "osqp", "generated")
"""``"ipm"``: the compiled dense interior-point solver with Clarabel behind it
(:mod:`ccgmpc.runtime.ipm`); ``"generated"``: the build's compiled solvers with Clarabel
behind them (:mod:`ccgmpc.runtime.generated`), which only :meth:`Controller.load` can
attach."""

Solve = tuple[SolveStatus, str, Any, int]
"""(status, the solver's status in plain words, z, iterations) of one solve."""

_CLARABEL_STATUS: dict[str, tuple[SolveStatus, str]] = {
    "Solved": (SolveStatus.SOLVED, "solved"),
    "AlmostSolved": (SolveStatus.REDUCED_ACCURACY, "solved to reduced accuracy"),
    "PrimalInfeasible": (SolveStatus.INFEASIBLE_CERTIFIED, "infeasible"),
    "AlmostPrimalInfeasible": (SolveStatus.INFEASIBLE_CERTIFIED, "infeasible (reduced accuracy)"),
    "DualInfeasible": (SolveStatus.UNBOUNDED_CERTIFIED, "unbounded"),
    "AlmostDualInfeasible": (SolveStatus.UNBOUNDED_CERTIFIED, "unbounded (reduced accuracy)"),
    "MaxIterations": (SolveStatus.ITERATION_LIMIT, "iteration limit reached"),
    "MaxTime": (SolveStatus.TIME_LIMIT, "time limit reached"),
    "NumericalError": (SolveStatus.NUMERICAL_ERROR, "numerical error"),
    "InsufficientProgress": (SolveStatus.NO_PROGRESS, "insufficient progress"),
    "CallbackTerminated": (SolveStatus.NOT_SOLVED, "stopped by callback"),
    "Unsolved": (SolveStatus.NOT_SOLVED, "not solved"),
}
"""Clarabel's statuses by name: (status, plain words)."""


class Backend(Protocol):
    """A solver for one compiled problem: ``solve(b)`` for b = b₀ + B_x x.

    Returns (status, words, z, iterations) (:data:`Solve`): the
    :class:`SolveStatus`, the solver's status in plain words, the solution vector z
    (any length-n_z sequence of floats) and the iteration count.  A backend may also
    have ``set_time_limit(seconds)``, which bounds its next solve (the tick calls it
    with the remaining budget), ``dual`` (read by the polish) and ``refine()``.
    """

    def solve(self, b: np.ndarray) -> Solve: ...


BackendFactory = Callable[[ConicProblem], Backend]
"""Builds the backend of one problem (called once per problem and thread)."""

PRECISE_CLARABEL: dict[str, Any] = {
    "static_regularization_constant": 1e-10,
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "tol_ktratio": 1e-8,
    "max_iter": 400,
}
"""Clarabel settings of the first retry when a default answer fails the certificate: the
default static regularisation (1e-8) leaves answers that violate their constraints by a
few 1e-7 near the boundary of the region; 1e-10 with 1e-10 tolerances does not."""

POLISHED_CLARABEL: dict[str, Any] = {"tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "tol_feas": 1e-6}
"""Clarabel's tolerances when the controller polishes (the default): the active-set polish
makes u(0) exact and the successor certificate decides acceptance, so the interior-point
solve only has to find the active set (docs/performance.md has the measurements)."""

POLISHED_GENERATED: dict[str, float] = {"abstol": 1e-6, "reltol": 1e-6}
"""The generated solvers' tolerances when the controller polishes (as above)."""

RETRY_CLARABEL: tuple[dict[str, Any], ...] = (PRECISE_CLARABEL, {"equilibrate_enable": False})
"""The retries, in order, of a problem whose answer fails or whose solve ends without a
verdict.  The second exists because on some boundary states the default and the precise
settings both end in a numerical error while Clarabel without equilibration solves."""


def clarabel_solved(status: object) -> bool:
    """True for the Clarabel statuses whose solution is usable (:data:`_CLARABEL_STATUS`)."""
    return _CLARABEL_STATUS.get(str(status), (SolveStatus.NOT_SOLVED, ""))[0].usable


def guarded_solve(backend: Backend, b: np.ndarray, time_limit: float | None = None) -> Solve:
    """backend.solve(b), its next solve bounded by ``time_limit`` seconds when the backend
    takes a limit, with every solver error, Rust panics included, as a failed solve and
    a status that is not a :class:`SolveStatus` as a numerical error."""
    try:
        if time_limit is not None and hasattr(backend, "set_time_limit"):
            backend.set_time_limit(time_limit)
        status, words, z, its = backend.solve(b)
    except Exception as exc:
        return SolveStatus.NUMERICAL_ERROR, f"solver error ({type(exc).__name__}: {exc})", None, 0
    except BaseException as exc:
        if not is_panic(exc):
            raise
        return SolveStatus.NUMERICAL_ERROR, f"solver panicked ({exc})", None, 0
    if not isinstance(status, SolveStatus):
        return SolveStatus.NUMERICAL_ERROR, f"backend status {status!r} is no SolveStatus", z, its
    return status, words, z, its


def is_panic(exc: BaseException) -> bool:
    """True for a Rust panic surfaced by pyo3 (``PanicException``, a BaseException)."""
    return type(exc).__name__ == "PanicException"


def backend_factory(
    solver: SolverName, settings: Mapping[str, Any] | None = None
) -> BackendFactory:
    """The factory of the named backend with ``settings`` (solver-specific overrides; for
    ``"ipm"`` those of the Clarabel behind it).  ``"ipm"`` raises ValueError when its
    compiled extension is missing."""
    if solver == "clarabel":
        cs = clarabel_settings(settings)
        return lambda problem: _ClarabelBackend(problem, cs)
    if solver == "ipm":
        from ccgmpc.runtime.ipm import dense_ipm_factory

        return dense_ipm_factory(backend_factory("clarabel", settings))
    if solver == "generated":
        raise ValueError("the generated backend needs its cache file: use Controller.load")
    make = _QocoBackend if solver == "qoco" else _OsqpBackend
    options = dict(settings or {})
    return lambda problem: make(problem, options)


class _ClarabelBackend:
    """One Clarabel DefaultSolver for one problem, created once; per tick only b changes
    (and, through :meth:`set_time_limit`, its time limit)."""

    __slots__ = ("_limit", "_settings", "_solver", "dual")

    def __init__(self, problem: ConicProblem, settings: clarabel.DefaultSettings) -> None:
        self.dual: list[float] | None = None
        """The dual vector y of the last solve (read by the active-set polish)."""
        self._settings = settings
        self._limit = float(settings.time_limit)
        cones = clarabel_cones(problem.cones)
        P = sp.triu(problem.P, format="csc")
        self._solver = clarabel.DefaultSolver(
            P, np.asarray(problem.q, dtype=float), problem.A.tocsc(), problem.b0, cones, settings
        )
        if not self._solver.is_data_update_allowed():
            raise ValueError("Clarabel refuses data updates (presolve must stay off)")

    def set_time_limit(self, seconds: float) -> None:
        """Bound the next solves by ``seconds`` of Clarabel's own clock (never above the
        limit of the settings it was built with)."""
        limit = min(float(seconds), float(self._settings.time_limit))
        if limit != self._limit:
            self._limit = limit
            settings = self._solver.get_settings()
            settings.time_limit = max(limit, 0.0)
            self._solver.update(settings=settings)

    def solve(self, b: np.ndarray) -> Solve:
        self._solver.update(b=b)
        sol = self._solver.solve()
        self.dual = sol.z
        status, words = _CLARABEL_STATUS.get(
            str(sol.status), (SolveStatus.NOT_SOLVED, str(sol.status))
        )
        return status, words, sol.x, sol.iterations


class _QocoBackend:
    """One QOCO solver for one problem.

    QOCO's form is min ½zᵀPz + cᵀz s.t. A_eq z = b_eq, h − G z ∈ ℝ₊ˡ × SOC…,
    so the zero-cone rows become (A_eq, b_eq) and the non-negative rows, then
    the second-order rows in their order, become (G, h) (the split of
    :func:`~ccgmpc.data.codegen_layout.qoco_rows`).  Indices are int32.
    The tolerances default to 1e-8 (QOCO's 1e-7 leaves u(0) ~3e-4 off the
    Clarabel solution at the thesis' weights, 1e-9 often ends "inaccurate");
    ``settings`` overrides them.
    """

    __slots__ = ("_cone_rows", "_eq_rows", "_solver", "dual")

    def __init__(self, problem: ConicProblem, settings: Mapping[str, Any]) -> None:
        import qoco

        self.dual = np.zeros(problem.n_rows)
        """The dual y of the last solve in Clarabel's row order (read by the polish)."""

        self._eq_rows, self._cone_rows, n_nonneg, soc = qoco_rows(problem)
        A = problem.A.tocsr()
        n = problem.n_variables
        self._solver = qoco.QOCO()
        self._solver.setup(
            n,
            self._cone_rows.size,
            self._eq_rows.size,
            _int32(sp.triu(problem.P, format="csc")),
            np.asarray(problem.q, dtype=float),
            _int32(A[self._eq_rows].tocsc()) if self._eq_rows.size else None,
            problem.b0[self._eq_rows],
            _int32(A[self._cone_rows].tocsc()) if self._cone_rows.size else None,
            problem.b0[self._cone_rows],
            n_nonneg,
            len(soc),
            np.asarray(soc, dtype=np.int32),
            **{"verbose": False, "abstol": 1e-8, "reltol": 1e-8, **settings},
        )

    def solve(self, b: np.ndarray) -> Solve:
        self._solver.update_vector_data(b=b[self._eq_rows], h=b[self._cone_rows])
        res = self._solver.solve()
        self.dual[self._eq_rows] = res.y
        self.dual[self._cone_rows] = res.z
        status, words = QOCO_STATUS.get(res.status, (SolveStatus.NOT_SOLVED, res.status))
        return status, words, np.array(res.x), res.iters


_OSQP_STATUS: dict[str, tuple[SolveStatus, str]] = {
    "solved": (SolveStatus.SOLVED, "solved"),
    "solved inaccurate": (SolveStatus.INACCURATE, "solved only inaccurately"),
    "primal infeasible": (SolveStatus.INFEASIBLE_CERTIFIED, "infeasible"),
    "primal infeasible inaccurate": (
        SolveStatus.INFEASIBLE_CERTIFIED,
        "infeasible (reduced accuracy)",
    ),
    "dual infeasible": (SolveStatus.UNBOUNDED_CERTIFIED, "unbounded"),
    "maximum iterations reached": (SolveStatus.ITERATION_LIMIT, "iteration limit reached"),
}
"""OSQP's statuses by name: (status, plain words)."""


class _OsqpBackend:
    """One OSQP solver for a polyhedral problem (zero and non-negative cones only).

    OSQP's form is min ½zᵀPz + qᵀz s.t. l ≤ A z ≤ u: a zero row of A z + s = b
    gives l = u = b, a non-negative row gives l = −∞, u = b.  Such problems
    arise when X, U and every sequence set are boxes or zonotopes.  Tolerances
    are tight and solution polishing is on; :class:`SolutionCheck` still decides
    whether a solution is used.
    """

    __slots__ = ("_l", "_solver", "_u", "_zero")

    def __init__(self, problem: ConicProblem, settings: Mapping[str, Any]) -> None:
        import osqp

        if any(kind == "soc" for kind, _ in problem.cones):
            raise ValueError(
                "OSQP solves problems without second-order cones only (X, U and the sets all "
                "boxes or zonotopes); use solver='clarabel'"
            )
        self._zero = ConeRows.of(problem.cones).kinds == "zero"
        self._u = problem.b0.astype(float).copy()
        self._l = np.where(self._zero, self._u, -np.inf)
        self._solver = osqp.OSQP()
        options = {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True}
        options.update({"max_iter": 20_000, **settings})
        self._solver.setup(
            sp.triu(problem.P, format="csc"),
            np.asarray(problem.q, dtype=float),
            problem.A.tocsc(),
            self._l,
            self._u,
            **options,
        )

    def solve(self, b: np.ndarray) -> Solve:
        self._u[:] = b
        self._l[self._zero] = b[self._zero]
        self._solver.update(l=self._l, u=self._u)
        res = self._solver.solve(raise_error=False)
        status, words = _OSQP_STATUS.get(res.info.status, (SolveStatus.NOT_SOLVED, res.info.status))
        return status, words, np.asarray(res.x), int(res.info.iter)


def _int32(M: sp.csc_matrix) -> sp.csc_matrix:
    M = M.tocsc()
    M.indices = M.indices.astype(np.int32)
    M.indptr = M.indptr.astype(np.int32)
    return M
