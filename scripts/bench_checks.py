"""Time the robust-mode acceptance checks of one tick, the current code against the previous one.

Usage::

    python scripts/bench_checks.py [cache/phantom4pro-24cfd3896a83.h5] [--states 4] [--repeat 200]

The cache (built with ``ccgmpc build configs/phantom4pro.yaml --no-codegen`` when missing) is
loaded with ``solver="clarabel"`` and no time budget.  For every problem index m and each kind
in ("boundary", "interior"), ``--states`` start states from
:func:`ccgmpc.sim.linear.start_state` are stepped at the tick whose first choice is m; every
answer the controller checks is recorded (index, state, solution vector).  On each, in this
process and interleaved, the script times

* ``miss``: ``ws.successors[idx].miss(y, zv[hint])``, y = A x + B u the true successor;
* ``project``: ``c._project(u0)``, u0 the answer's first input,

once with the current :mod:`ccgmpc.runtime.checks` and once with ``Legacy*`` below, a verbatim
copy of the previous implementation kept here only as the baseline.  It prints p50/p99 of the
per-call time (the median of ``--repeat`` calls per record), the ratio legacy/current of the
medians, and the largest difference of the two ``miss`` values.
"""

from __future__ import annotations

import argparse
import gc
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ccgmpc.runtime import Controller
from ccgmpc.runtime.checks import _EPS
from ccgmpc.sets import CCG
from ccgmpc.sim.linear import start_state

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CACHE = ROOT / "cache" / "phantom4pro-24cfd3896a83.h5"


# ---------------------------------------------------------------- baseline (previous code)
def legacy_block_gauge(xi: np.ndarray, blocks: tuple[tuple[str, slice], ...]) -> float:
    """BASELINE ONLY: the previous ``_block_gauge`` of ccgmpc/runtime/checks.py."""
    worst = 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        for kind, sl in blocks:
            part = xi[sl]
            if part.size:
                norm = float(np.abs(part).max()) if kind == "linf" else float(np.linalg.norm(part))
                worst = max(worst, norm)
    return worst if not np.isnan(worst) else np.inf


def legacy_independent_rows(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """BASELINE ONLY: the previous ``_independent_rows`` (always reduces with the SVD)."""
    U, sv, _ = np.linalg.svd(A, full_matrices=False)
    r = int((sv > sv.max(initial=0.0) * 1e-12).sum())
    Ur = U[:, :r]
    A_r, b_r = Ur.T @ A, Ur.T @ b
    if np.abs(Ur @ b_r - b).max(initial=0.0) > 1e-9 * (1.0 + np.abs(b).max(initial=0.0)):
        return None
    return A_r, b_r


class LegacySuccessorCertificate:
    """BASELINE ONLY: the previous ``SuccessorCertificate`` (candidate path of ``miss``)."""

    GAMMA = 1e-9

    def __init__(self, Z: CCG) -> None:
        self._G = np.ascontiguousarray(Z.G, dtype=float)
        self._c = np.ascontiguousarray(Z.c, dtype=float)
        self._Aeq = np.ascontiguousarray(Z.A, dtype=float)
        self._beq = np.ascontiguousarray(Z.b, dtype=float)
        self._blocks = tuple(Z.blocks())
        self._g_norm = float(np.abs(self._G).sum(axis=1).max(initial=0.0))
        self._abs_G = np.abs(self._G)
        reduced = legacy_independent_rows(self._Aeq, self._beq) if self._Aeq.shape[0] else None
        self._empty = bool(self._Aeq.shape[0]) and reduced is None
        if reduced is not None:
            self._Aeq, self._beq = reduced
        if self._Aeq.shape[0] and not self._empty:
            self._pinv = np.linalg.pinv(self._Aeq)
            self._pinv_norm = float(np.linalg.norm(self._pinv, 2))
        else:
            self._pinv = np.zeros((self._G.shape[1], 0))
            self._pinv_norm = 0.0
        _, xi_c = Z.depth()
        self._xi_c = self._project(np.asarray(xi_c, dtype=float))
        self._mu_c = legacy_block_gauge(self._xi_c, self._blocks)

    def _project(self, xi: np.ndarray) -> np.ndarray:
        if self._empty or not self._Aeq.shape[0]:
            return xi
        return xi - self._pinv @ (self._Aeq @ xi - self._beq)

    def representation(self, xi: np.ndarray) -> tuple[np.ndarray, float] | None:
        if self._empty:
            return None
        xi = self._project(xi)
        mu = legacy_block_gauge(xi, self._blocks)
        target = 1.0 - self.GAMMA
        if mu > target:
            if self._mu_c >= target:
                return None
            t = (mu - target) / (mu - self._mu_c)
            xi = (1.0 - t) * xi + t * self._xi_c
        if self._Aeq.shape[0]:
            drift = self._pinv_norm * float(np.linalg.norm(self._Aeq @ xi - self._beq))
            if drift > self.GAMMA:
                return None
        else:
            drift = 0.0
        return xi, self._g_norm * drift

    def miss(self, y: np.ndarray, xi: np.ndarray) -> float:
        if not np.isfinite(y).all():
            return np.inf
        if xi is None or xi.shape != (self._G.shape[1],) or not np.isfinite(xi).all():
            return np.inf
        found = self.representation(xi)
        if found is None:
            return np.inf
        xi_s, allowance = found
        image = self._G @ xi_s + self._c
        size = np.abs(y) + self._abs_G @ np.abs(xi_s) + np.abs(self._c)
        rounding = 4 * (self._G.shape[1] + 2) * _EPS * float(size.max())
        return float(np.abs(y - image).max()) + allowance + rounding


class LegacyInputProjector:
    """BASELINE ONLY: the previous ``InputProjector`` (exact case: G square, invertible)."""

    def __init__(self, U: CCG) -> None:
        self._center = np.array(U.c, dtype=float)
        self._Ginv = np.linalg.inv(U.G)
        self._blocks = tuple(U.blocks())

    def gauge(self, u: np.ndarray) -> float:
        return legacy_block_gauge(self._Ginv @ (u - self._center), self._blocks)

    def contains(self, u: np.ndarray) -> bool:
        if not np.isfinite(u).all():
            return False
        return self.gauge(u) <= 1.0

    def __call__(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        if np.isnan(u).any():
            return self._center.copy()
        if np.isfinite(u).all() and self.contains(u):
            return u.copy()
        with np.errstate(over="ignore", invalid="ignore"):
            scale = float(np.abs(u).max())
            if np.isinf(scale):
                return self.saturate(np.where(np.isinf(u), np.sign(u), 0.0), np.inf)
            return self.saturate(u / scale, scale)

    def saturate(self, direction: np.ndarray, scale: float) -> np.ndarray:
        with np.errstate(over="ignore", invalid="ignore"):
            u = scale * direction
        if np.isfinite(u).all() and self.contains(u):
            return u
        w = direction - self._center / scale
        if not np.isfinite(w).all() or not w.any():
            return self._center.copy()
        v = self._center + w / self.gauge(self._center + w)
        while self.gauge(v) > 1.0:
            v = self._center + (v - self._center) * (1.0 - 4 * _EPS)
        return v


# ---------------------------------------------------------------- measurement
def load(path: Path) -> Controller:
    """The controller of ``path``, building the default config's cache when it is missing."""
    if not path.exists():
        cmd = ["ccgmpc", "build", str(ROOT / "configs" / "phantom4pro.yaml"), "--no-codegen"]
        subprocess.run(cmd, check=True, cwd=ROOT)
    return Controller.load(path, solver="clarabel", time_budget=float("inf"))


def record(c: Controller, states: int, seed: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(index, x, solution vector) of every answer the judge sees while stepping the states."""
    seen: list[tuple[int, np.ndarray, np.ndarray]] = []
    accept = c._judge.accept

    def spy(idx: int, x: np.ndarray, b: np.ndarray, z: Any, successors: Any) -> Any:
        seen.append((idx, x.copy(), np.array(z, dtype=float)))
        return accept(idx, x, b, z, successors)

    c._judge.accept = spy  # type: ignore[method-assign]
    rng = np.random.default_rng(seed)
    try:
        for m in c.indices:
            for kind in ("boundary", "interior"):
                for _ in range(states):
                    c.step(start_state(c, kind, rng, index=m), c.sequence_length - m)
    finally:
        del c._judge.accept
    return seen


def per_call(f: Callable[[], object], repeat: int) -> float:
    """Median seconds of one call of f over ``repeat`` calls."""
    times = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        f()
        times[i] = time.perf_counter() - t0
    return float(np.median(times))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cache", nargs="?", type=Path, default=DEFAULT_CACHE)
    ap.add_argument("--states", type=int, default=4, help="states per index and kind")
    ap.add_argument("--repeat", type=int, default=200, help="timed calls per record")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    c = load(args.cache)
    ws = c._workspace()
    legacy = {m: LegacySuccessorCertificate(c.design.tightened[m - 1]) for m in c.indices}
    legacy_project = LegacyInputProjector(c.U)
    records = record(c, args.states, args.seed)

    rows: dict[str, list[float]] = {k: [] for k in ("miss", "miss_old", "proj", "proj_old")}
    worst_diff, both_inf, accepted = 0.0, 0, 0
    gc.disable()
    try:
        for idx, x, zv in records:
            hint = c._xi.get(idx)
            if hint is None:
                continue
            u0 = c.problems[idx].first_input(zv)
            u = c._project(u0)
            y = c.A @ x + c.B @ u
            xi = zv[hint]
            new, old = ws.successors[idx], legacy[idx]
            rows["miss"].append(per_call(lambda: new.miss(y, xi), args.repeat))  # noqa: B023
            rows["miss_old"].append(per_call(lambda: old.miss(y, xi), args.repeat))  # noqa: B023
            rows["proj"].append(per_call(lambda: c._project(u0), args.repeat))  # noqa: B023
            rows["proj_old"].append(per_call(lambda: legacy_project(u0), args.repeat))  # noqa: B023
            a, b = new.miss(y, xi), old.miss(y, xi)
            if np.isinf(a) and np.isinf(b):
                both_inf += 1
            else:
                worst_diff = max(worst_diff, abs(a - b))
            accepted += bool(a <= c.successor_tol)
    finally:
        gc.enable()

    n = len(rows["miss"])
    print(f"{n} recorded answers ({accepted} certified by the hint, {both_inf} inf in both)")
    print(f"{'check':<28}{'p50 µs':>10}{'p99 µs':>10}{'old p50':>10}{'old p99':>10}{'ratio':>8}")
    for label, key in (("miss(y, zv[hint])", "miss"), ("_project(u0)", "proj")):
        cur, old = np.array(rows[key]) * 1e6, np.array(rows[key + "_old"]) * 1e6
        p50, p99, o50, o99 = (np.percentile(v, q) for v in (cur, old) for q in (50, 99))
        print(f"{label:<28}{p50:>10.2f}{p99:>10.2f}{o50:>10.2f}{o99:>10.2f}{o50 / p50:>8.2f}")
    total = np.array(rows["miss"]) + np.array(rows["proj"])
    total_old = np.array(rows["miss_old"]) + np.array(rows["proj_old"])
    print(
        f"{'acceptance path (sum)':<28}{np.percentile(total, 50) * 1e6:>10.2f}"
        f"{np.percentile(total, 99) * 1e6:>10.2f}{np.percentile(total_old, 50) * 1e6:>10.2f}"
        f"{np.percentile(total_old, 99) * 1e6:>10.2f}"
        f"{np.median(total_old) / np.median(total):>8.2f}"
    )
    print(f"largest |miss − old miss| over finite pairs: {worst_diff:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
