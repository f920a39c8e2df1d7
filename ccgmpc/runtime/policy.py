"""Which backend solves the compiled problems: the one rule behind every entry point.

:meth:`Controller.load`, :meth:`Controller.from_artifacts`, ``ccgmpc info`` and every
command that flies or simulates (``run``, ``fly``, ``montecarlo``, ``calibrate``) call
:func:`choose_backend`, so they report and run the same backend for the same file.

``"auto"`` (the default) takes the fastest backend present: the compiled dense
interior-point solver (:mod:`ccgmpc.runtime.ipm`) when its extension loads, else the
build's generated solvers when a cache file is given and they pass their SHA-256 checks
(:mod:`ccgmpc.runtime.generated`), else Clarabel.  The fast solvers have Clarabel behind
them (:class:`~ccgmpc.runtime.ladder.LadderBackend`).  When the controller polishes,
the interior-point solvers stop at :data:`POLISHED_CLARABEL` / :data:`POLISHED_GENERATED`
(the polish, not the solver, makes u(0) exact).  Whatever the backend, an answer the
successor certificate refuses, or a solve without a verdict, is solved again by Clarabel
with each of :data:`RETRY_CLARABEL` in turn (:func:`retry_factories`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ccgmpc.data.conic import ConicProblem
from ccgmpc.runtime import ipm
from ccgmpc.runtime.backends import (
    POLISHED_CLARABEL,
    POLISHED_GENERATED,
    RETRY_CLARABEL,
    SOLVERS,
    BackendFactory,
    SolverName,
    backend_factory,
)

Choice = SolverName | Literal["auto"]
CHOICES: tuple[Choice, ...] = ("auto", *SOLVERS)


@dataclass(frozen=True)
class BackendChoice:
    """The backend a controller runs: its name (``Controller.solver``; ``"custom"`` for a
    caller's factory), the factory of one backend per problem and thread, and the one-line
    note of which backend runs and why (``Controller.backend_note``, ``ccgmpc info``)."""

    solver: str
    factory: BackendFactory
    note: str


def choose_backend(
    solver: Choice,
    problems: Sequence[ConicProblem],
    *,
    cache_file: str | os.PathLike[str] | None = None,
    polish: bool = True,
    settings: Mapping[str, Any] | None = None,
    time_limit: float | None = None,
    backend: BackendFactory | None = None,
) -> BackendChoice:
    """The backend for ``solver`` (rules in the module docstring).

    ``settings`` override the settings of the named solver (for ``"ipm"`` and
    ``"generated"``, those of the Clarabel behind it); ``time_limit`` (seconds) caps every
    Clarabel solve; ``backend``, when given, is used as it is.  Raises ValueError for an
    unknown name, for ``"ipm"`` without its extension and for ``"generated"`` without a
    cache file; ``"generated"`` whose files do not verify warns and runs Clarabel.
    """
    if backend is not None:
        return BackendChoice("custom", backend, "a custom backend factory on every problem")
    if solver not in CHOICES:
        raise ValueError(f"solver must be one of {CHOICES}, got {solver!r}")
    clarabel = {
        **({} if time_limit is None else {"time_limit": float(time_limit)}),
        **(POLISHED_CLARABEL if polish else {}),
        **(settings or {}),
    }
    if solver in ("clarabel", "qoco", "osqp"):
        own = clarabel if solver == "clarabel" else settings
        return BackendChoice(solver, backend_factory(solver, own), f"{solver} on every problem")
    lib, why = ipm.compiled_library()
    if lib is not None and solver in ("auto", "ipm"):
        tol = ipm.IPM_TOL if polish else ipm.UNPOLISHED_IPM_TOL
        early = ipm.EARLY_TOL if polish else 0.0
        factory = ipm.dense_ipm_factory(
            backend_factory("clarabel", clarabel), tol=tol, early_tol=early
        )
        return BackendChoice("ipm", factory, ipm.IPM_NOTE)
    if solver == "ipm":
        raise ValueError(f"the dense interior-point solver is not available: {why}")
    return _generated_or_clarabel(
        solver, problems, cache_file, polish, clarabel, "" if lib is not None else why
    )


def _generated_or_clarabel(
    solver: Literal["auto", "generated"],
    problems: Sequence[ConicProblem],
    cache_file: str | os.PathLike[str] | None,
    polish: bool,
    clarabel: Mapping[str, Any],
    no_ipm: str,
) -> BackendChoice:
    """The generated solvers when ``cache_file`` holds verified ones, else Clarabel; the
    note ends with why the dense solver is not used (``no_ipm``) when it is missing."""
    from ccgmpc.runtime.generated import generated_factory

    behind = backend_factory("clarabel", clarabel)
    if cache_file is None:
        if solver == "generated":
            raise ValueError("the generated backend needs its cache file: use Controller.load")
        factory, note = None, "portable (Clarabel): no cache file to read generated solvers from"
    else:
        factory, note = generated_factory(
            cache_file,
            problems,
            behind,
            settings=POLISHED_GENERATED if polish else None,
            warn=solver == "generated",
        )
    note += f"; no dense interior-point solver: {no_ipm}" if no_ipm else ""
    if factory is None:
        return BackendChoice("clarabel", behind, note)
    return BackendChoice("generated", factory, note)


def retry_factories(time_limit: float | None) -> tuple[BackendFactory, ...]:
    """The Clarabel retries of the tick, one factory per entry of :data:`RETRY_CLARABEL`,
    each solve capped by ``time_limit`` seconds."""
    cap = {} if time_limit is None else {"time_limit": float(time_limit)}
    return tuple(backend_factory("clarabel", {**cap, **retry}) for retry in RETRY_CLARABEL)
