"""A fast solver without an infeasibility certificate, with Clarabel behind it."""

from __future__ import annotations

from typing import Any

import numpy as np

from ccgmpc.runtime.status import SolveStatus


class LadderBackend:
    """The fast solver first; Clarabel whenever the fast one claims no solution.

    The fast solvers (the generated QOCOGEN solvers, the dense interior-point solver)
    cannot certify infeasibility, so their failure is never taken as "infeasible":
    Clarabel answers for that index, and its status (solved, infeasible, …) is what
    the controller's ladder sees.  ``last_used`` is ``name`` or ``"clarabel"`` after
    each call.  A time limit (:meth:`set_time_limit`) reaches Clarabel only when it
    runs; the fast solvers stop after a fixed number of iterations.
    """

    __slots__ = ("_fallback", "_fast", "_limit", "dual", "last_used", "name")

    def __init__(self, fast: Any, fallback: Any, name: str = "generated") -> None:
        self._fast = fast
        self._fallback = fallback
        self.name = name
        self.last_used = name
        self._limit: float | None = None
        self.dual: Any = None
        """The dual y of the solver that answered last (read by the polish)."""

    def set_time_limit(self, seconds: float) -> None:
        """Bound the next solve of Clarabel by ``seconds`` (applied when Clarabel runs)."""
        self._limit = seconds

    def refine(self) -> tuple[Any, int] | None:
        """The fast solver's next continuation of its last solve to a tighter tolerance, when
        it answered last and can continue (:meth:`ccgmpc.runtime.ipm.DenseIPM.refine`);
        None when it cannot."""
        refine = getattr(self._fast, "refine", None)
        if self.last_used != self.name or refine is None:
            return None
        more = refine()
        self.dual = getattr(self._fast, "dual", None)
        return more

    def solve(self, b: np.ndarray) -> tuple[SolveStatus, str, Any, int]:
        status, words, z, its = self._fast.solve(b)
        if status.usable:
            self.last_used = self.name
            self.dual = getattr(self._fast, "dual", None)
            return status, words, z, its
        self.last_used = "clarabel"
        if self._limit is not None and hasattr(self._fallback, "set_time_limit"):
            self._fallback.set_time_limit(self._limit)
        status2, words2, z2, its2 = self._fallback.solve(b)
        self.dual = getattr(self._fallback, "dual", None)
        return status2, f"{words2} (Clarabel; the {self.name} solver: {words})", z2, its + its2
