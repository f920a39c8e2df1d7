"""Warm start of the dense solver on closed loops from the edge of S_J, against its cold start.

Usage::

    python scripts/bench_warm_start.py cache/phantom4pro-<hash>.h5 [--index J] [--samples 200]
        [--ticks 10] [--seed 0] [--json docs/bench/bench_warm_start.json]

The loops are those of ``bench_step.py --index J --trajectory TICKS`` (edge starts, the
cruise tick, the ``worst`` disturbance on the linear plant).  At every state a loop visits,
problem J is solved by two :class:`~ccgmpc.runtime.ipm.DenseIPM` objects, in turn:

* cold, as the controller does: ``solve(b)`` from CVXOPT's start;
* warm: from the final iterate (w, s, z) of the previous state of the same loop, which
  ipm.c's ``resume`` continues with the new b (it recomputes h and c from b and skips
  the start; the first state of a loop starts cold).

Printed: iterations (p50/p90/max), solve time (p50/p99, the faster of two passes per
state) and how many answers the C polish certifies, per start.  The load average is in
the JSON.  The figures decide whether a warm start is worth building into the controller
(docs/performance.md, "The tick at index J").
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import gc
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_step import stats, trajectory_states

from ccgmpc.data.conic import ConicProblem
from ccgmpc.runtime import Controller
from ccgmpc.runtime.ipm import DenseIPM
from ccgmpc.runtime.polish import Polisher


def _warm(solver: DenseIPM, b: np.ndarray) -> tuple[bool, np.ndarray, int]:
    """Continue ``solver``'s last iterate with the new b (the warm start of the docstring)."""
    solver._b[:] = b
    status, _, z, its = solver._run(solver._tol, resume=True)
    return status.usable, z, its


def _cold(solver: DenseIPM, b: np.ndarray) -> tuple[bool, np.ndarray, int]:
    status, _, z, its = solver.solve(b)
    return status.usable, z, its


def loops(states: list[tuple[str, int, np.ndarray]]) -> list[list[np.ndarray]]:
    """The states of :func:`bench_step.trajectory_states` split into their loops."""
    out: list[list[np.ndarray]] = []
    for kind, _, x in states:
        if kind.endswith("start") or not out:
            out.append([])
        out[-1].append(x)
    return out


def run_start(problem: ConicProblem, paths: list[list[np.ndarray]], warm: bool) -> dict[str, Any]:
    """Iterations, solve times and polished count of one start over every loop (two passes,
    the faster per state)."""
    solver, polisher = DenseIPM(problem), Polisher(problem, engine="c")
    best: dict[tuple[int, int], float] = {}
    its: dict[tuple[int, int], int] = {}
    certified: dict[tuple[int, int], bool] = {}
    for _ in range(2):
        for p, path in enumerate(paths):
            for t, x in enumerate(path):
                b = problem.b(x)
                solve = _warm if warm and t > 0 else _cold
                t0 = time.perf_counter()
                ok, z, n = solve(solver, b)
                seconds = time.perf_counter() - t0
                if not ok:
                    ok, z, n2 = _cold(solver, b)
                    seconds, n = time.perf_counter() - t0, n + n2
                key = (p, t)
                best[key] = min(best.get(key, np.inf), seconds)
                its[key] = n
                certified[key] = ok and polisher.polish(z, b, np.array(solver.dual)).certified
    iterations = np.array(list(its.values()))
    return {
        "iterations": {
            "p50": float(np.median(iterations)),
            "p90": float(np.percentile(iterations, 90)),
            "max": int(iterations.max()),
        },
        "solve_ms": stats(list(best.values())),
        "polish_certified": int(sum(certified.values())),
        "states": len(best),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="cache file written by `ccgmpc build`")
    parser.add_argument("--index", type=int, default=None, help="problem index (default J)")
    parser.add_argument("--samples", type=int, default=200, help="states over all loops")
    parser.add_argument("--ticks", type=int, default=10, help="ticks per loop")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    c = Controller.load(args.file)
    index = c.sequence_length if args.index is None else args.index
    try:
        states = trajectory_states(
            c, index, args.samples, args.ticks, np.random.default_rng(args.seed)
        )
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    paths = loops(states)
    report: dict[str, Any] = {"file": str(args.file), "index": index, "loops": len(paths)}
    gc.disable()
    try:
        for name, warm in (("cold", False), ("warm", True)):
            report[name] = run_start(c.problems[index], paths, warm)
    finally:
        gc.enable()
    report["load_average"] = os.getloadavg()[0]
    for name in ("cold", "warm"):
        r = report[name]
        s = r["solve_ms"]
        print(
            f"{name}: {r['states']} states, iterations p50 {r['iterations']['p50']:.0f} "
            f"p90 {r['iterations']['p90']:.0f} max {r['iterations']['max']}, solve p50 "
            f"{s['p50']:.3f} p99 {s['p99']:.3f} ms, polish certified {r['polish_certified']}"
        )
    print(f"load {report['load_average']:.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
