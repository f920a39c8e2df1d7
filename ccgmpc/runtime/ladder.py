"""A fast solver without an infeasibility certificate, with Clarabel behind it."""

from __future__ import annotations

from typing import Any

import numpy as np


class LadderBackend:
    """The fast solver first; Clarabel whenever it does not report "solved".

    The fast solvers (the generated QOCOGEN solvers, the dense interior-point solver)
    cannot certify infeasibility, so their failure is never taken as "infeasible":
    Clarabel answers for that index, and its answer (solved, infeasible, …) is what
    the controller's ladder sees.  ``last_used`` is ``name`` or ``"clarabel"`` after
    each call.
    """

    __slots__ = ("_fallback", "_fast", "dual", "last_used", "name")

    def __init__(self, fast: Any, fallback: Any, name: str = "generated") -> None:
        self._fast = fast
        self._fallback = fallback
        self.name = name
        self.last_used = name
        self.dual: Any = None
        """The dual y of the solver that answered last (read by the polish)."""

    def refine(self) -> tuple[Any, int] | None:
        """The fast solver's continuation of its last solve to a tighter tolerance, when it
        answered last and can continue (:meth:`ccgmpc.runtime.ipm.DenseIPM.refine`)."""
        refine = getattr(self._fast, "refine", None)
        if self.last_used != self.name or refine is None:
            return None
        z, its = refine()
        self.dual = getattr(self._fast, "dual", None)
        return z, its

    def solve(self, b: np.ndarray) -> tuple[bool, str, Any, int]:
        ok, words, z, its = self._fast.solve(b)
        if ok:
            self.last_used = self.name
            self.dual = getattr(self._fast, "dual", None)
            return ok, words, z, its
        self.last_used = "clarabel"
        ok2, words2, z2, its2 = self._fallback.solve(b)
        self.dual = getattr(self._fallback, "dual", None)
        return ok2, f"{words2} (Clarabel; the {self.name} solver: {words})", z2, its + its2
