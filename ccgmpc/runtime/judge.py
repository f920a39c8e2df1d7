"""The answer judge: which solver answer a tick may apply.

**Exact answer.**  An interior-point answer z is first polished to the KKT point of its
active set (:mod:`ccgmpc.runtime.polish`); the polished z counts only when its KKT check
certifies it.  When it does not and the backend can continue its last solve to a tight
tolerance (the dense solver's ``refine``), the refined answer is polished instead.

**Acceptance** (docs/runtime.md has the proofs).  u = Π_U(u(0)), u(0) pulled exactly
into U (:class:`~ccgmpc.runtime.checks.InputProjector`).

* Robust mode, problem m: accepted iff :class:`~ccgmpc.runtime.checks.SuccessorCertificate`
  certifies that the exact y = A x + B u (its rounding included) lies within
  ε = ``successor_tol`` (∞-distance) of Ŝ_{m−1}.
  Ŝ_{m−1} ⊕ ε·B∞ ⊕ D ⊆ S_{m−1} then gives x⁺ ∈ S_{m−1} for every d ∈ D, whatever
  accuracy the solver reported.  ε is the margin of the certificate's ``sequence.robust``
  claim, capped by the design's solver margin.
* Thesis mode: accepted iff z violates its own constraints by at most ``solution_tol``
  = solver margin / (‖A‖∞ + 2 + max over the design's sets of ‖G‖∞)
  (:class:`~ccgmpc.runtime.checks.SolutionCheck`; a sanity check, thesis mode certifies
  nothing under disturbance).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from ccgmpc.data.conic import ConicProblem
from ccgmpc.data.design import Design
from ccgmpc.runtime.backends import guarded_solve
from ccgmpc.runtime.checks import InputProjector, SolutionCheck, SuccessorCertificate
from ccgmpc.runtime.polish import Polisher


@dataclass(frozen=True, eq=False)
class Answer:
    """An accepted answer: ``u`` = Π_U(u(0)), ``miss`` the certified ∞-distance of
    A x + B u from Ŝ_{m−1} (None in thesis mode) and ``z`` the solution vector."""

    u: np.ndarray
    miss: float | None
    z: np.ndarray


@dataclass(frozen=True, eq=False)
class Exact:
    """The outcome of :func:`exact_answer`: the certified polished z (None when the polish
    did not certify), whether the backend refined, its further iterations and seconds, and
    ``unpolished``: the iterate to judge as it is when no polish certifies — the first
    continuation's (the backend at its own tolerance, after an early stop), None for the
    backend's first answer."""

    z: np.ndarray | None
    refined: bool = False
    iterations: int = 0
    seconds: float = 0.0
    unpolished: Any = None


def polished(polisher: Polisher | None, backend: Any, b: np.ndarray, z: Any) -> np.ndarray | None:
    """The polished z when the polish passes its KKT check, else None (also when it raises
    or there is no polisher)."""
    if polisher is None:
        return None
    try:
        result = polisher.polish(np.asarray(z, dtype=float), b, getattr(backend, "dual", None))
    except Exception:
        return None
    return result.z if result.certified else None


def exact_answer(
    polisher: Polisher | None,
    backend: Any,
    b: np.ndarray,
    z: Any,
    may_refine: bool | Callable[[], bool],
) -> Exact:
    """The polish of z, and while that does not certify, ``may_refine`` holds (a bool, or a
    callable asked before each continuation) and the backend can continue its last solve
    (``refine``, one stage per call, None when it has none left), the polish of each
    refined answer that moved (a stage of no further iteration is not polished again)."""
    first = polished(polisher, backend, b, z)
    refine = getattr(backend, "refine", None)
    allowed = may_refine if callable(may_refine) else lambda: may_refine
    if first is not None or polisher is None or refine is None:
        return Exact(first)
    refined, iterations, seconds, unpolished = False, 0, 0.0, None
    while allowed():
        ts = perf_counter()
        try:
            more = refine()
        except Exception:
            more = None
        seconds += perf_counter() - ts
        if more is None:
            break
        refined, iterations = True, iterations + more[1]
        unpolished = more[0] if unpolished is None else unpolished
        if not more[1]:
            continue  # no further iteration: the iterate whose polish just failed
        found = polished(polisher, backend, b, more[0])
        if found is not None:
            return Exact(found, True, iterations, seconds, unpolished)
    return Exact(None, refined, iterations, seconds, unpolished)


class Judge:
    """The acceptance rule of the module docstring for one controller's problems."""

    def __init__(
        self,
        A: np.ndarray,
        design: Design,
        problems: Mapping[int, ConicProblem],
        project: InputProjector,
        hints: Mapping[int, slice | None],
    ) -> None:
        self._problems = problems
        self._project = project
        self._hints = hints
        self.mode = design.mode
        self.solution_tol = solution_tol(design, A)
        self.successor_tol = successor_tol(design)
        self._checks = (
            {i: SolutionCheck(p) for i, p in problems.items()} if self.mode == "thesis" else {}
        )

    def accept(
        self,
        idx: int,
        x: np.ndarray,
        b: np.ndarray,
        z: Any,
        successors: Mapping[int, SuccessorCertificate],
    ) -> Answer | str:
        """The :class:`Answer` if z of problem ``idx`` is accepted, else why not."""
        zv = np.asarray(z, dtype=float)
        if zv.shape != (self._problems[idx].n_variables,) or not np.isfinite(zv).all():
            return "answer is not a finite vector of the problem's size"
        u = self._project(self._problems[idx].first_input(zv))
        if self.mode == "thesis":
            v = self._checks[idx].violation(zv, b)
            if v > self.solution_tol:
                return f"solution violates its constraints by {v:.1e}"
            return Answer(u, None, zv)
        cert, hint = successors[idx], self._hints.get(idx)
        miss = cert.successor_miss(x, u, zv[hint]) if hint is not None else np.inf
        if miss > self.successor_tol:
            miss = cert.successor_miss(x, u)
        if miss > self.successor_tol:
            return f"successor misses Ŝ_{idx - 1} by {miss:.1e} > {self.successor_tol:.1e}"
        return Answer(u, miss, zv)


def solution_tol(design: Design, A: np.ndarray) -> float:
    """Thesis mode's bound on a solution's constraint violation (module docstring)."""
    spread = max(float(np.abs(S.G).sum(axis=1).max(initial=0.0)) for S in design.sets)
    return design.solver_margin / (float(np.abs(A).sum(axis=1).max()) + 2 + spread)


def successor_tol(design: Design) -> float:
    """ε: the margin of the ``sequence.robust`` claim, capped by the solver margin."""
    claims = [c for c in design.certificate.claims if c.name == "sequence.robust"]
    return min(design.solver_margin, claims[0].margin) if claims else design.solver_margin


def locate_hints(
    A: np.ndarray,
    problems: Mapping[int, ConicProblem],
    backends: Mapping[int, Any],
    successors: Mapping[int, SuccessorCertificate],
) -> dict[int, slice | None]:
    """Where each robust problem's solution holds the generator vector ξ of its stage set
    Ŝ_{m−1} (x(1) = G ξ + c), found once at load.

    Problem m is solved at x = A⁻¹ y_c, y_c = G ξ_c + c the central point of Ŝ_{m−1}
    that the certificate already holds: u = 0 reaches y_c, and y_c ∈ Ŝ_{m−1} ⊆ S_{m−1}
    keeps the rest of the horizon feasible, so the problem is feasible there.  The
    slice is only a hint: :meth:`SuccessorCertificate.miss` certifies any ξ it is
    given, and a tick whose hint does not certify solves for a candidate instead."""
    hints: dict[int, slice | None] = {}
    for m, problem in problems.items():
        hints[m] = None
        backend = backends.get(m)
        try:
            x = np.linalg.solve(A, successors[m].central_point())
        except np.linalg.LinAlgError:
            continue
        if backend is None or not np.isfinite(x).all():
            continue
        status, _, z, _ = guarded_solve(backend, problem.b(x))
        zv = np.asarray(z, dtype=float) if status.usable else np.zeros(0)
        if zv.shape == (problem.n_variables,) and np.isfinite(zv).all():
            hints[m] = successors[m].locate(zv, problem.states(zv)[1])
    return hints
