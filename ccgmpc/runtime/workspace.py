"""Everything a tick mutates, one copy per thread: solvers, b buffers, membership solvers."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ccgmpc.runtime.backends import Backend, is_panic
from ccgmpc.runtime.checks import MembershipSolver, SuccessorCertificate

if TYPE_CHECKING:
    from ccgmpc.runtime.controller import Controller


class Workspace:
    """One thread's solvers and buffers for one controller.

    ``backends[idx]`` is the controller's backend of problem ``idx``; the Clarabel retries,
    the region membership solvers and a failing backend are built on first use.  The
    first workspace of a controller (``first``) lets a failing backend raise, so that a
    panic becomes a CacheError at load; later ones mark it as missing.
    """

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
        self.successors: Mapping[int, SuccessorCertificate] = (
            {
                m: SuccessorCertificate(ctrl.design.tightened[m - 1], (ctrl.A, ctrl.B))
                for m in ctrl.indices
            }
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

    def rhs(self, idx: int, x: np.ndarray) -> np.ndarray | None:
        """b(x) = b₀ + B_x x of problem ``idx`` in this thread's buffer; None on overflow."""
        b = self.bbuf[idx]
        with np.errstate(over="ignore", invalid="ignore"):
            np.dot(self.ctrl._Bx[idx], x, out=b)
            b += self.ctrl._b0[idx]
        return b if np.isfinite(b).all() else None

    def region(self, m: int) -> MembershipSolver:
        """The membership solver of S_m (X_m in thesis mode)."""
        if m not in self.regions:
            self.regions[m] = MembershipSolver(self.ctrl.sequence[m])
        return self.regions[m]
