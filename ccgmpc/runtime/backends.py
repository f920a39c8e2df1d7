"""Solver backends: one solver per compiled problem, built once; per tick only b changes.

Each backend takes a :class:`~ccgmpc.data.conic.ConicProblem` and answers
``solve(b) -> (usable, words, z, iterations)`` (the :class:`Backend` protocol).
"Usable" is only the solver's opinion: the controller decides with its own
certificate whether an answer is applied.  A backend object is not shared
between threads; the controller builds one set per thread.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal, Protocol

import clarabel
import numpy as np
import scipy.sparse as sp

from ccgmpc.data.codegen_layout import qoco_rows
from ccgmpc.data.conic import ConeRows, ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.runtime.generated import QOCO_STATUS

SolverName = Literal["clarabel", "ipm", "qoco", "osqp", "generated"]
SOLVERS: tuple[SolverName, ...] = ("clarabel", "ipm", "qoco", "osqp", "generated")
"""``"ipm"``: the compiled dense interior-point solver with Clarabel behind it
(:mod:`ccgmpc.runtime.ipm`); ``"generated"``: the build's compiled solvers with Clarabel
behind them (:mod:`ccgmpc.runtime.generated`), which only :meth:`Controller.load` can
attach."""

# Clarabel statuses: (usable solution, plain words).
_CLARABEL_STATUS: dict[str, tuple[bool, str]] = {
    "Solved": (True, "solved"),
    "AlmostSolved": (True, "solved to reduced accuracy"),
    "PrimalInfeasible": (False, "infeasible"),
    "AlmostPrimalInfeasible": (False, "infeasible (reduced accuracy)"),
    "DualInfeasible": (False, "unbounded"),
    "AlmostDualInfeasible": (False, "unbounded (reduced accuracy)"),
    "MaxIterations": (False, "iteration limit reached"),
    "MaxTime": (False, "time limit reached"),
    "NumericalError": (False, "numerical error"),
    "InsufficientProgress": (False, "insufficient progress"),
    "CallbackTerminated": (False, "stopped by callback"),
    "Unsolved": (False, "not solved"),
}


class Backend(Protocol):
    """A solver for one compiled problem: ``solve(b)`` for b = b₀ + B_x x.

    Returns (usable, words, z, iterations): whether the solver claims a
    solution, its status in plain words, the solution vector z (any length-n_z
    sequence of floats) and the iteration count.
    """

    def solve(self, b: np.ndarray) -> tuple[bool, str, Any, int]: ...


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
    return _CLARABEL_STATUS.get(str(status), (False, ""))[0]


def is_panic(exc: BaseException) -> bool:
    """True for a Rust panic surfaced by pyo3 (``PanicException``, a BaseException)."""
    return type(exc).__name__ == "PanicException"


def auto_backend(cache_file: str | os.PathLike[str], problems: Sequence[ConicProblem]) -> str:
    """Which backend ``Controller.load(solver="auto")`` uses for ``cache_file``, in one
    line (checks the files only; loads no problem): the compiled dense interior-point
    solver when its extension loads (fastest: docs/performance.md), else the generated
    solvers when they verify, else Clarabel."""
    from ccgmpc.runtime.generated import backend_status
    from ccgmpc.runtime.ipm import IPM_NOTE, compiled_library

    lib, why = compiled_library()
    if lib is not None:
        return IPM_NOTE
    return f"{backend_status(cache_file, problems)}; no dense interior-point solver: {why}"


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
    """One Clarabel DefaultSolver for one problem, created once; per tick only b changes."""

    __slots__ = ("_solver", "dual")

    def __init__(self, problem: ConicProblem, settings: clarabel.DefaultSettings) -> None:
        self.dual: list[float] | None = None
        """The dual vector y of the last solve (read by the active-set polish)."""
        cones = clarabel_cones(problem.cones)
        P = sp.triu(problem.P, format="csc")
        self._solver = clarabel.DefaultSolver(
            P, np.asarray(problem.q, dtype=float), problem.A.tocsc(), problem.b0, cones, settings
        )
        if not self._solver.is_data_update_allowed():
            raise ValueError("Clarabel refuses data updates (presolve must stay off)")

    def solve(self, b: np.ndarray) -> tuple[bool, str, list[float], int]:
        self._solver.update(b=b)
        sol = self._solver.solve()
        self.dual = sol.z
        ok, words = _CLARABEL_STATUS.get(str(sol.status), (False, str(sol.status)))
        return ok, words, sol.x, sol.iterations


class _QocoBackend:
    """One QOCO solver for one problem.

    QOCO's form is min ½zᵀPz + cᵀz s.t. A_eq z = b_eq, h − G z ∈ ℝ₊ˡ × SOC…,
    so the zero-cone rows become (A_eq, b_eq) and the non-negative rows, then
    the second-order rows in their order, become (G, h) (the split of
    :func:`~ccgmpc.runtime.generated.qoco_rows`).  Indices are int32.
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

    def solve(self, b: np.ndarray) -> tuple[bool, str, np.ndarray, int]:
        self._solver.update_vector_data(b=b[self._eq_rows], h=b[self._cone_rows])
        res = self._solver.solve()
        self.dual[self._eq_rows] = res.y
        self.dual[self._cone_rows] = res.z
        ok, words = QOCO_STATUS.get(res.status, (False, res.status))
        return ok, words, np.array(res.x), res.iters


_OSQP_STATUS: dict[str, tuple[bool, str]] = {
    "solved": (True, "solved"),
    "solved inaccurate": (False, "solved only inaccurately"),
    "primal infeasible": (False, "infeasible"),
    "primal infeasible inaccurate": (False, "infeasible (reduced accuracy)"),
    "dual infeasible": (False, "unbounded"),
    "maximum iterations reached": (False, "iteration limit reached"),
}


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

    def solve(self, b: np.ndarray) -> tuple[bool, str, np.ndarray, int]:
        self._u[:] = b
        self._l[self._zero] = b[self._zero]
        self._solver.update(l=self._l, u=self._u)
        res = self._solver.solve(raise_error=False)
        ok, words = _OSQP_STATUS.get(res.info.status, (False, res.info.status))
        return ok, words, np.asarray(res.x), int(res.info.iter)


def _int32(M: sp.csc_matrix) -> sp.csc_matrix:
    M = M.tocsc()
    M.indices = M.indices.astype(np.int32)
    M.indptr = M.indptr.astype(np.int32)
    return M
