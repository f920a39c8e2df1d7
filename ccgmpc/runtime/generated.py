"""The generated backend: one custom C interior-point solver per problem, called through ctypes.

At build time :mod:`ccgmpc.offline.codegen` writes, for every problem of a cache file,
a QOCO-algorithm solver specialised to that problem's sparsity and data (QOCOGEN),
compiles it into ``idx_NNN.so`` and records each file's SHA-256 in a manifest.
QOCO's form is

    min ½ zᵀ P z + cᵀ z   s.t.   A_eq z = b_eq,   h − G z ∈ ℝ₊ˡ × Q^{q₁} × … × Q^{q_k},

so the zero-cone rows of A z + s = b(x) become (A_eq, b_eq) and the non-negative
rows, then the second-order rows in their order, become (G, h)
(:func:`qoco_rows`).  A tick only writes b_eq and h; the matrices are constants
compiled into the solver.

QOCO has no infeasibility certificate, so :class:`~ccgmpc.runtime.ladder.LadderBackend` tries the
generated solver first and asks Clarabel whenever it does not report "solved":
Clarabel then decides feasibility for that index as it does on the portable path.

Loading (:func:`generated_factory`) checks, before any ``dlopen``, that the manifest's
own SHA-256 matches the digest stored in the cache file, that the manifest was
made from exactly these problems (a digest of their data), and that every shared
object's SHA-256 matches; any mismatch returns a one-line reason instead of solvers,
and the caller uses the portable backend.
"""

from __future__ import annotations

import ctypes
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ccgmpc.data.codegen_layout import GLUE_ABI, qoco_rows, verify_generated
from ccgmpc.data.conic import ConicProblem
from ccgmpc.runtime.ladder import LadderBackend
from ccgmpc.runtime.status import SolveStatus

QOCO_STATUS: dict[str, tuple[SolveStatus, str]] = {
    "QOCO_UNSOLVED": (SolveStatus.NOT_SOLVED, "not solved"),
    "QOCO_SOLVED": (SolveStatus.SOLVED, "solved"),
    # QOCO has no infeasibility certificate: it reports "inaccurate" on infeasible
    # problems too, so that status is no claim of a solution.
    "QOCO_SOLVED_INACCURATE": (
        SolveStatus.INACCURATE,
        "solved only inaccurately (possibly infeasible)",
    ),
    "QOCO_NUMERICAL_ERROR": (
        SolveStatus.NUMERICAL_ERROR,
        "numerical error (infeasible or ill-posed)",
    ),
    "QOCO_MAX_ITER": (SolveStatus.ITERATION_LIMIT, "iteration limit reached (likely infeasible)"),
}
"""QOCO's statuses by name (the QOCO backend): (status, plain words), in the order of
their codes 0..4 (qoco_custom_solve_status in the generated utils.h)."""
_STATUS: dict[int, tuple[SolveStatus, str]] = dict(enumerate(QOCO_STATUS.values()))
DEFAULT_SETTINGS: dict[str, float] = {
    "max_iters": 50,
    "abstol": 1e-8,
    "reltol": 1e-8,
    "abstol_inacc": 1e-6,
    "reltol_inacc": 1e-6,
}
"""Tolerances of the generated solver (as for the QOCO backend: 1e-7 leaves u(0) visibly
off the Clarabel solution at the thesis' weights)."""


class GeneratedSolver:
    """One compiled solver (``idx_NNN.so``) with its own workspace.

    The shared object exports (see the glue in :mod:`ccgmpc.offline.codegen`)
    ``ccg_abi()`` → :data:`GLUE_ABI`, ``ccg_workspace_size``, ``ccg_dims(int[3])`` →
    (n, m, p), ``ccg_init(ws, max_iters, abstol, reltol, abstol_inacc, reltol_inacc)``
    and ``ccg_solve(ws, b_eq, h, x, y, z, iters)`` → status, with y the equality duals
    and z the cone duals (QOCO: P x + c + A_eqᵀ y + Gᵀ z = 0, z in the cone).  Each
    instance allocates its own workspace, so two controllers never share solver state
    even when the same library is loaded once per process.
    """

    __slots__ = ("_args", "_beq", "_h", "_it", "_lib", "_solve", "_ws", "_x", "_y", "_z", "dims")

    def __init__(self, path: Path, settings: Mapping[str, float] | None = None) -> None:
        self._lib = ctypes.CDLL(str(path))
        lib = self._lib
        abi = int(lib.ccg_abi()) if hasattr(lib, "ccg_abi") else 1
        if abi != GLUE_ABI:
            raise ValueError(f"{path.name} has entry points v{abi}, this ccgmpc needs v{GLUE_ABI}")
        lib.ccg_workspace_size.restype = ctypes.c_size_t
        dims = (ctypes.c_int * 3)()
        lib.ccg_dims(dims)
        self.dims: tuple[int, int, int] = (dims[0], dims[1], dims[2])
        self._ws = ctypes.create_string_buffer(int(lib.ccg_workspace_size()))
        s = {**DEFAULT_SETTINGS, **(settings or {})}
        unknown = set(s) - set(DEFAULT_SETTINGS)
        if unknown:
            raise ValueError(
                f"unknown generated-solver settings {sorted(unknown)}; "
                f"use {sorted(DEFAULT_SETTINGS)}"
            )
        lib.ccg_init.argtypes = [ctypes.c_void_p, ctypes.c_int] + [ctypes.c_double] * 4
        lib.ccg_init(
            self._ws, int(s["max_iters"]), float(s["abstol"]), float(s["reltol"]),
            float(s["abstol_inacc"]), float(s["reltol_inacc"]),
        )  # fmt: skip
        n, m, p = self.dims
        self._beq = np.zeros(max(p, 1))
        self._h = np.zeros(max(m, 1))
        self._x = np.zeros(max(n, 1))
        self._y = np.zeros(max(p, 1))
        self._z = np.zeros(max(m, 1))
        self._it = ctypes.c_int(0)
        self._solve = lib.ccg_solve
        self._solve.restype = ctypes.c_int
        self._solve.argtypes = [ctypes.c_void_p] * 7
        self._args = (
            ctypes.addressof(self._ws),
            self._beq.ctypes.data,
            self._h.ctypes.data,
            self._x.ctypes.data,
            self._y.ctypes.data,
            self._z.ctypes.data,
            ctypes.addressof(self._it),
        )

    def solve(
        self, b_eq: np.ndarray, h: np.ndarray
    ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, int]:
        """(status code, x, y, z, iterations) for the right-hand sides b_eq and h."""
        self._beq[: b_eq.size] = b_eq
        self._h[: h.size] = h
        status = self._solve(*self._args)
        n, m, p = self.dims
        return status, self._x[:n].copy(), self._y[:p], self._z[:m], self._it.value


class _GeneratedBackend:
    """The generated solver of one problem in the ``solve(b)`` protocol of the backends."""

    __slots__ = ("_cone_rows", "_eq_rows", "_solver", "dual")

    def __init__(self, problem: ConicProblem, solver: GeneratedSolver) -> None:
        self._eq_rows, self._cone_rows, _, _ = qoco_rows(problem)
        n, m, p = solver.dims
        if (n, m, p) != (problem.n_variables, self._cone_rows.size, self._eq_rows.size):
            raise ValueError(
                f"generated solver for index {problem.index} has dims {(n, m, p)}, the problem "
                f"needs {(problem.n_variables, self._cone_rows.size, self._eq_rows.size)}"
            )
        self._solver = solver
        self.dual = np.zeros(problem.n_rows)
        """The dual y of the last solve in Clarabel's row order (read by the polish):
        QOCO's equality duals on the zero rows, its cone duals on the others."""

    def solve(self, b: np.ndarray) -> tuple[SolveStatus, str, np.ndarray, int]:
        code, x, y, z, its = self._solver.solve(b[self._eq_rows], b[self._cone_rows])
        self.dual[self._eq_rows] = y
        self.dual[self._cone_rows] = z
        status, words = _STATUS.get(code, (SolveStatus.NOT_SOLVED, f"unknown status {code}"))
        if status.usable and not np.isfinite(x).all():
            status, words = SolveStatus.NUMERICAL_ERROR, "non-finite solution"
        return status, words, x, its


def generated_factory(
    cache_file: str | Path,
    problems: Sequence[ConicProblem],
    fallback: Callable[[ConicProblem], Any],
    settings: Mapping[str, float] | None = None,
    warn: bool = False,
) -> tuple[Callable[[ConicProblem], LadderBackend] | None, str]:
    """A backend factory for the controller: per problem a :class:`LadderBackend` with a
    fresh workspace of the verified generated solver and ``fallback(problem)`` behind it.

    Returns ``(None, reason)`` when the portable backend must be used: files missing,
    stale or failing their SHA-256 checks, or a library that cannot be loaded (every
    one is loaded once here).  Never raises for such files; with ``warn`` a refusal
    also emits a RuntimeWarning.  The second item is the one-line backend note.
    """
    libraries, reason = verify_generated(cache_file, problems)
    if libraries is not None:
        try:
            for problem in problems:
                _GeneratedBackend(problem, GeneratedSolver(libraries[problem.index], settings))
        except (OSError, AttributeError, ValueError) as err:
            libraries, reason = (
                None,
                f"a generated solver cannot be used ({' '.join(str(err).split())})",
            )
    if libraries is None:
        if warn:
            warnings.warn(f"generated backend not used: {reason}", RuntimeWarning, stacklevel=3)
        return None, f"portable (Clarabel): {reason}"
    found = libraries

    def make(problem: ConicProblem) -> LadderBackend:
        solver = GeneratedSolver(found[problem.index], settings)
        return LadderBackend(_GeneratedBackend(problem, solver), fallback(problem))

    return make, f"generated (QOCOGEN, Clarabel behind it): {reason}"
