"""What a solver said about one solve, as one enum every backend produces.

Each backend's ``solve(b)`` returns ``(status, words, z, iterations)`` with ``status``
a :class:`SolveStatus` and ``words`` the solver's own status in plain words (kept for
:attr:`~ccgmpc.runtime.controller.StepResult.status`).  The tick's rules read the enum
only, never the words:

* :attr:`SolveStatus.usable` — the solver claims a solution (``SOLVED``,
  ``REDUCED_ACCURACY``).  A claim, not a proof: the successor certificate decides.
* :attr:`SolveStatus.is_verdict` — a solver's certificate that the problem has no
  solution: Clarabel's primal or dual infeasibility certificate, at full or reduced
  accuracy, or OSQP's (also its "inaccurate" one).  Only then does the tick stop
  retrying an index.  The dense solver's Farkas stop (``FARKAS_HINT``) and the
  divergence stop are hints, not verdicts: the index is retried.
"""

from __future__ import annotations

from enum import Enum


class SolveStatus(Enum):
    """The outcome of one solve; the value is its default wording."""

    SOLVED = "solved"
    REDUCED_ACCURACY = "solved to reduced accuracy"
    """Clarabel's ``AlmostSolved``: a solution at the reduced-accuracy tolerances."""
    INACCURATE = "solved only inaccurately"
    """A low-accuracy stop that is no claim of a solution (QOCO and OSQP report it on
    infeasible problems too)."""
    INFEASIBLE_CERTIFIED = "infeasible"
    """A primal infeasibility certificate (Clarabel's, at full or reduced accuracy)."""
    UNBOUNDED_CERTIFIED = "unbounded"
    """A dual infeasibility certificate (Clarabel's)."""
    FARKAS_HINT = "stopped at a Farkas direction"
    """The dense solver's stop once its dual is a Farkas direction to precision: a hint
    of infeasibility, not a verdict."""
    DIVERGED = "iterates diverge"
    ITERATION_LIMIT = "iteration limit reached"
    TIME_LIMIT = "time limit reached"
    NUMERICAL_ERROR = "numerical error"
    NO_PROGRESS = "insufficient progress"
    NOT_SOLVED = "not solved"

    @property
    def usable(self) -> bool:
        """True when the solver claims a solution."""
        return self._value_ in _USABLE_VALUES

    @property
    def is_verdict(self) -> bool:
        """True for a certificate that the problem has no solution (no retry helps)."""
        return self._value_ in _VERDICT_VALUES

    def __bool__(self) -> bool:
        """:attr:`usable`, so that ``ok, words, z, its = backend.solve(b)`` reads ok."""
        return self.usable


_USABLE = frozenset({SolveStatus.SOLVED, SolveStatus.REDUCED_ACCURACY})
_VERDICTS = frozenset({SolveStatus.INFEASIBLE_CERTIFIED, SolveStatus.UNBOUNDED_CERTIFIED})
# The members' values (distinct strings): membership tests on them hash in C, while
# ``member in _USABLE`` calls Enum.__hash__ in Python (a microsecond per tick test).
_USABLE_VALUES = frozenset(s.value for s in _USABLE)
_VERDICT_VALUES = frozenset(s.value for s in _VERDICTS)
