"""The tick: the index rule, the ladder over problem indices and the time budget.

**Index rule.**  Thesis mode: problems j = 0 … (n_horizons−1)·N, first choice
j = max((n_horizons−1)·N − k, 0).  Robust mode: problems m = 1 … J, J = n_horizons·N,
first choice m = max(J − k, 1).

**Ladder.**  The first choice, then the larger indices ascending, then the smaller ones
descending, skipping every problem whose region (S_m in robust mode, X_{min(j+N,J)} in
thesis mode) has an interval hull that excludes x.  At each index: the controller's
backend, then the Clarabel retries, until an answer is accepted
(:mod:`ccgmpc.runtime.judge`) or a solve ends in a certified verdict of infeasibility
(:attr:`~ccgmpc.runtime.status.SolveStatus.is_verdict`).  An unpolished answer that
was accepted while a retry is left (of the loose first solve, or of a retry solved only
to reduced accuracy) is kept in reserve while the next retry tries for an exact one.

**Time budget** (:class:`Deadline`).  The time since the step began is compared with
the budget before every solve and every refine and after every judgement: once it is
spent no further solve or refine starts, and an answer judged after the deadline is not
applied (the ladder stops; the step returns the reserve answer if one was accepted in
time, else the fallback).  Every solve that takes a limit (Clarabel's ``time_limit``)
gets the remaining time.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any

import numpy as np

from ccgmpc.data.design import Mode
from ccgmpc.runtime.backends import Backend, guarded_solve
from ccgmpc.runtime.judge import Answer, Judge, exact_answer
from ccgmpc.runtime.polish import Polisher
from ccgmpc.runtime.status import SolveStatus
from ccgmpc.runtime.workspace import Workspace
from ccgmpc.sets import CCG

BUDGET_FRACTION = 0.5
"""Default time budget of a tick as a fraction of the sampling time Ts."""

REGION_TOL = 1e-9
"""x is accepted in S_m when its membership depth is ≤ 1 + REGION_TOL."""

HULL_SLACK = 1e-6
"""Relative widening of each region's interval hull in the ladder's pre-screen, so that
support values computed to solver accuracy never exclude a state of the region."""


def tick_budget(time_budget: float | None, Ts: float) -> float | None:
    """The hard budget of a tick in seconds, None for none: ``time_budget`` as given
    (``math.inf`` meaning none), or ``BUDGET_FRACTION``·Ts when it is None and Ts is a
    positive number."""
    if time_budget is None and np.isfinite(Ts) and Ts > 0:
        time_budget = BUDGET_FRACTION * Ts
    return None if time_budget is None or np.isinf(time_budget) else float(time_budget)


@dataclass(frozen=True)
class Deadline:
    """The budget of one step: ``budget`` seconds (None: unbounded) from ``start``."""

    start: float
    budget: float | None

    def spent(self) -> bool:
        return self.budget is not None and perf_counter() - self.start > self.budget

    def remaining(self) -> float | None:
        """Seconds left (≥ 0), None without a budget."""
        if self.budget is None:
            return None
        return max(self.budget - (perf_counter() - self.start), 0.0)


class IndexRule:
    """The problem indices of one design, the first choice per tick and the ladder."""

    def __init__(self, mode: Mode, N: int, n_horizons: int, sequence: Sequence[CCG]) -> None:
        self.mode = mode
        self.N = N
        self.sequence_length = J = n_horizons * N
        self.indices: tuple[int, ...] = tuple(
            range(0, J - N + 1) if mode == "thesis" else range(1, J + 1)
        )
        self._ladders = {i: self._ladder(i) for i in self.indices}
        self._hulls = {i: _hull(sequence[self.region_index(i)]) for i in self.indices}

    def first(self, k: int) -> int:
        """First-choice index at tick k (module docstring)."""
        if self.mode == "thesis":
            return max(self.sequence_length - self.N - k, 0)
        return max(self.sequence_length - k, 1)

    def region_index(self, idx: int) -> int:
        """The sequence index of the set on which problem ``idx`` is feasible."""
        return min(idx + self.N, self.sequence_length) if self.mode == "thesis" else idx

    def hull(self, idx: int) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi): the widened interval hull of problem ``idx``'s region (:func:`_hull`)."""
        return self._hulls[idx]

    def excludes(self, idx: int, x: np.ndarray) -> bool:
        """True when x lies outside the interval hull of problem ``idx``'s region."""
        lo, hi = self._hulls[idx]
        return bool((x < lo).any() or (x > hi).any())

    def ladder(self, first: int) -> tuple[int, ...]:
        return self._ladders[first]

    def _ladder(self, first: int) -> tuple[int, ...]:
        lo, hi = self.indices[0], self.indices[-1]
        return (first, *range(first + 1, hi + 1), *range(first - 1, lo - 1, -1))


def _hull(S: CCG) -> tuple[np.ndarray, np.ndarray]:
    """A box containing S, with no solve: for x = c + G ξ with every block norm ≤ 1,
    |x_i − c_i| ≤ Σ_b ‖G_{i,b}‖_* (ℓ1 for ℓ∞ blocks, ℓ2 for ℓ2 blocks), by Hölder; the
    equality rows only shrink the set.  Widened by ``HULL_SLACK`` relative and
    ``REGION_TOL`` so that rounding never excludes a state of S."""
    radius = np.zeros(S.dim)
    for kind, sl in S.blocks():
        block = S.G[:, sl]
        radius += np.abs(block).sum(axis=1) if kind == "linf" else np.linalg.norm(block, axis=1)
    pad = HULL_SLACK * radius + REGION_TOL * (1.0 + np.abs(S.c) + radius)
    return np.asarray(S.c - radius - pad, dtype=float), np.asarray(S.c + radius + pad, dtype=float)


@dataclass
class TickLog:
    """What the ladder of one tick did so far."""

    failures: list[str] = field(default_factory=list)
    solve_time: float = 0.0
    iterations: int = 0
    skipped: int = 0
    over: bool = False
    """The budget ran out: a solve was not started, or an answer came late."""


@dataclass(frozen=True, eq=False)
class Accepted:
    """The answer a tick applies: problem ``index``, the answer, the status words and
    whether u(0) comes from a certified polish."""

    index: int
    answer: Answer
    status: str
    polished: bool


class TickRun:
    """The ladder of one tick at state x (module docstring)."""

    def __init__(
        self,
        rule: IndexRule,
        judge: Judge,
        polishers: Mapping[int, Polisher],
        retries: int,
        ws: Workspace,
        x: np.ndarray,
        deadline: Deadline,
    ) -> None:
        self._rule, self._judge, self._polishers = rule, judge, polishers
        self._retries, self._ws, self._x, self._deadline = retries, ws, x, deadline
        self.log = TickLog()

    def run(self, first: int) -> Accepted | None:
        """The accepted answer of the ladder from ``first``, None when there is none."""
        for idx in self._candidates(first):
            b = self._ws.rhs(idx, self._x)
            if b is None:
                self.log.failures.append(f"index {idx} data overflow at this state")
                continue
            accepted = self._at_index(idx, b)
            if accepted is not None or self.log.over:
                return accepted
        return None

    def _candidates(self, first: int) -> Iterator[int]:
        for idx in self._rule.ladder(first):
            if self._rule.excludes(idx, self._x):
                self.log.skipped += 1
            else:
                yield idx

    def _at_index(self, idx: int, b: np.ndarray) -> Accepted | None:
        """The backend's attempt, then the retries, at one index."""
        log = self.log
        reserve: tuple[Answer, str] | None = None
        for attempt in range(1 + self._retries):
            if self._deadline.spent():
                log.over = True
                break
            label = f"index {idx}" + (f" (retry {attempt})" if attempt else "")
            backend = self._ws.backend(idx, attempt)
            if backend is None:
                log.failures.append(f"{label} has no working solver")
                continue
            status, words, z = self._solve(backend, b)
            if not status.usable:
                log.failures.append(f"{label} {words}")
                if status.is_verdict:
                    break
                continue
            answer, polished, refined = self._verdict(idx, backend, b, z)
            if self._deadline.spent():
                log.failures.append(f"{label} answer judged after the budget")
                log.over = True
                break
            if not polished and self._keeps_trying(attempt, refined, status):
                reserve = (answer, words) if isinstance(answer, Answer) else reserve
                log.failures.append(f"{label} polish not certified")
                continue
            if isinstance(answer, str):
                log.failures.append(f"{label} {answer}")
                continue
            more = f" at index {idx}; " + "; ".join(log.failures) if log.failures else ""
            return Accepted(idx, answer, words + more, polished)
        if reserve is None:
            return None
        status_words = f"{reserve[1]} at index {idx}, unpolished; " + "; ".join(log.failures)
        return Accepted(idx, reserve[0], status_words, False)

    def _keeps_trying(self, attempt: int, refined: bool, status: SolveStatus) -> bool:
        """Whether an unpolished answer waits in reserve for the next retry: the polish is
        on, a retry is left, the backend did not refine, and the answer came from the loose
        first solve or from a retry solved only to reduced accuracy."""
        return (
            bool(self._polishers)
            and attempt < self._retries
            and not refined
            and (attempt == 0 or status is not SolveStatus.SOLVED)
        )

    def _solve(self, backend: Backend, b: np.ndarray) -> tuple[SolveStatus, str, Any]:
        """One guarded solve with the remaining budget as its limit, timed into the log."""
        ts = perf_counter()
        status, words, z, its = guarded_solve(backend, b, self._deadline.remaining())
        self.log.solve_time += perf_counter() - ts
        self.log.iterations += its
        return status, words, z

    def _verdict(
        self, idx: int, backend: Backend, b: np.ndarray, z: Any
    ) -> tuple[Answer | str, bool, bool]:
        """(the judge's verdict, whether it is on the certified polished z, whether the
        backend refined): the polished answer first, then the interior-point one (after an
        early stop, that iteration continued to the backend's own tolerance)."""
        deadline = self._deadline
        exact = exact_answer(
            self._polishers.get(idx), backend, b, z, may_refine=lambda: not deadline.spent()
        )
        self.log.iterations += exact.iterations
        self.log.solve_time += exact.seconds
        successors = self._ws.successors
        if exact.z is not None:
            answer = self._judge.accept(idx, self._x, b, exact.z, successors)
            if isinstance(answer, Answer):
                return answer, True, exact.refined
        loose = z if exact.unpolished is None else exact.unpolished
        return self._judge.accept(idx, self._x, b, loose, successors), False, exact.refined
