"""Time ``Controller.step`` against the bare solver and against cvxpy, in one process.

Usage::

    python scripts/bench_step.py cache/phantom4pro-<hash>.h5 [--samples 300] [--seed 0]
        [--json out.json] [--no-qoco]

States: for every problem index, boundary points (support points pulled in by
1e-6, as in :func:`ccgmpc.sim.linear.start_state`) and interior samples of the
set on which that problem is feasible — S_m in robust mode, X_{min(j+N, J)} in
thesis mode — each stepped at the tick whose first-choice index is that
problem; plus samples of the terminal set (the LQR path).  For every MPC state
the script also times

* the **bare solver**: a separate Clarabel ``DefaultSolver`` on the same conic
  data, timed around ``update(b=b(x))`` + ``solve()`` only;
* the **cvxpy DPP re-solve**: the same problem built by :mod:`ccgmpc.build.compile`
  (this script may import cvxpy; the runtime may not), timed around
  ``problem.solve(solver=CLARABEL)`` after setting the parameter;
* optionally **QOCO** through the runtime (``solver="qoco"``).

Overhead is step time / bare solver time − 1 (median of the per-state ratios);
the speed-up is cvxpy time / step time.  The garbage collector is off while timing.
"""

from __future__ import annotations

import argparse
import gc
import json
import time
import warnings
from pathlib import Path
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp
from rich.console import Console
from rich.table import Table

from ccgmpc.data.conic import clarabel_settings
from ccgmpc.runtime import Controller
from ccgmpc.sim.linear import start_state

PERCENTILES = (50, 90, 99)


def sample_states(
    c: Controller, samples: int, rng: np.random.Generator
) -> list[tuple[str, int, np.ndarray]]:
    """(kind, tick, state) triples spread evenly over indices, boundary/interior, terminal."""
    per = max(1, samples // (2 * len(c.indices) + 1))
    out: list[tuple[str, int, np.ndarray]] = []
    for idx in c.indices:
        k = (c.sequence_length - idx) if c.mode == "robust" else (c.sequence_length - c.N - idx)
        region = idx if c.mode == "robust" else min(idx + c.N, c.sequence_length)
        for kind in ("boundary", "interior"):
            out += [(kind, k, start_state(c, kind, rng, index=region)) for _ in range(per)]
    out += [("terminal", 0, x) for x in c.terminal.sample(per, rng)]
    return out


def bare_solvers(c: Controller) -> dict[int, Any]:
    """One Clarabel solver per problem, as the runtime creates them, driven directly."""
    settings = clarabel_settings()
    return {
        i: clarabel.DefaultSolver(
            sp.triu(p.P, format="csc"), p.q, p.A, p.b0, [_cone(k, d) for k, d in p.cones], settings
        )
        for i, p in c.problems.items()
    }


def _cone(kind: str, dim: int) -> Any:
    return {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT}.get(
        kind, clarabel.SecondOrderConeT
    )(dim)


def cvxpy_problems(c: Controller) -> dict[int, Any]:
    """The DPP problem of every index, from the controller's own model and design."""
    from ccgmpc.build import compile as cc

    return {m.index: cc.mpc_problem(c, m.stage_sets) for m in cc.family(c, c.design)}


def stats(values: list[float]) -> dict[str, float]:
    """p50/p90/p99/max of ``values`` in milliseconds (empty dict for no values)."""
    if not values:
        return {}
    v = np.asarray(values) * 1e3
    out = {f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES}
    out["max"] = float(v.max())
    out["n"] = int(v.size)
    return out


def run(path: Path, samples: int, seed: int, qoco: bool) -> dict[str, Any]:
    """Every timing of the benchmark, as a JSON-ready dict."""
    import cvxpy as cp

    c = Controller.load(path)
    q = Controller.load(path, solver="qoco") if qoco else None
    rng = np.random.default_rng(seed)
    states = sample_states(c, samples, rng)
    bare = bare_solvers(c)
    dpp = cvxpy_problems(c)
    for _, k, x in states[:3]:  # warm-up
        c.step(x, k)

    step_by_mode: dict[str, list[float]] = {}
    bare_t: list[float] = []
    cvx_t: list[float] = []
    qoco_t: dict[str, list[float]] = {}
    clarabel_t: dict[str, list[float]] = {}
    ratios: list[float] = []
    speedups: list[float] = []
    du_cvx: dict[str, list[float]] = {}
    du_qoco: list[float] = []
    cvx_failures = qoco_other = 0
    gc.disable()
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    try:
        for kind, k, x in states:
            res = c.step(x, k)
            step_by_mode.setdefault(res.mode, []).append(res.step_time)
            if res.mode != "mpc":
                continue
            clarabel_t.setdefault(kind, []).append(res.step_time)
            problem, solver = c.problems[res.index], bare[res.index]
            b = problem.b(x)
            t0 = time.perf_counter()
            solver.update(b=b)
            sol = solver.solve()
            t_bare = time.perf_counter() - t0
            bare_t.append(t_bare)
            ratios.append(res.step_time / t_bare)
            mpc = dpp[res.index]
            mpc.x_param.value = x
            t0 = time.perf_counter()
            try:
                mpc.problem.solve(solver=cp.CLARABEL)
            except cp.SolverError:
                cvx_failures += 1
                continue
            finally:
                t_cvx = time.perf_counter() - t0
            cvx_t.append(t_cvx)
            speedups.append(t_cvx / res.step_time)
            if str(sol.status) == "Solved" and mpc.problem.status == cp.OPTIMAL:
                du = float(np.abs(res.u - mpc.u_var.value[:, 0]).max())
                du_cvx.setdefault(kind, []).append(du)
            if q is not None:
                rq = q.step(x, k)
                qoco_t.setdefault(kind, []).append(rq.step_time)
                if rq.mode == "mpc" and rq.index == res.index:
                    du_qoco.append(float(np.abs(rq.u - res.u).max()))
                else:
                    qoco_other += 1
    finally:
        gc.enable()

    mpc_step = stats(step_by_mode.get("mpc", []))
    report: dict[str, Any] = {
        "file": str(path),
        "controller": repr(c),
        "samples": len(states),
        "step_ms": {mode: stats(v) for mode, v in sorted(step_by_mode.items())},
        "bare_clarabel_ms": stats(bare_t),
        "cvxpy_dpp_ms": stats(cvx_t),
        "overhead_median": float(np.median(ratios) - 1) if ratios else None,
        "speedup_vs_cvxpy_median": float(np.median(speedups)) if speedups else None,
        "max_du0_vs_cvxpy": {kind: max(v) for kind, v in du_cvx.items()},
        "cvxpy_failures": cvx_failures,
    }
    if q is not None:
        report["qoco_step_ms"] = stats([t for v in qoco_t.values() for t in v])
        report["p50_ms_by_start"] = {
            kind: {"clarabel": stats(clarabel_t[kind])["p50"], "qoco": stats(v)["p50"]}
            for kind, v in qoco_t.items()
        }
        report["max_du0_qoco_vs_clarabel"] = max(du_qoco, default=None)
        report["qoco_other_index_or_failed"] = qoco_other
        if qoco_t and mpc_step:
            faster = "qoco" if report["qoco_step_ms"]["p50"] < mpc_step["p50"] else "clarabel"
            report["faster_solver_p50"] = faster
    return report


def render(report: dict[str, Any], console: Console) -> None:
    """The report as rich tables."""
    table = Table(title=f"step timings (ms): {report['controller']}")
    for column in ("path", "n", *(f"p{p}" for p in PERCENTILES), "max"):
        table.add_column(column, justify="right")
    rows = [(f"step, {mode}", s) for mode, s in report["step_ms"].items()]
    rows += [("bare Clarabel (mpc states)", report["bare_clarabel_ms"])]
    rows += [("cvxpy DPP re-solve", report["cvxpy_dpp_ms"])]
    if "qoco_step_ms" in report:
        rows += [("step, QOCO (mpc states)", report["qoco_step_ms"])]
    for label, s in rows:
        if s:
            table.add_row(
                label, str(s["n"]), *(f"{s[f'p{p}']:.3f}" for p in PERCENTILES), f"{s['max']:.3f}"
            )
    console.print(table)
    if report["overhead_median"] is not None:
        console.print(
            f"step overhead over the bare solver (median): {report['overhead_median']:+.1%}"
        )
        console.print(f"speed-up over cvxpy DPP (median): {report['speedup_vs_cvxpy_median']:.1f}×")
        du = ", ".join(f"{k} {v:.1e}" for k, v in report["max_du0_vs_cvxpy"].items())
        console.print(f"max |Δu(0)| vs cvxpy: {du}")
        console.print(f"states cvxpy's Clarabel failed on: {report['cvxpy_failures']}")
    for kind, p50 in report.get("p50_ms_by_start", {}).items():
        console.print(
            f"p50 step on {kind} states: Clarabel {p50['clarabel']:.3f} ms, "
            f"QOCO {p50['qoco']:.3f} ms"
        )
    if "faster_solver_p50" in report:
        console.print(
            f"QOCO vs Clarabel: faster at p50 is {report['faster_solver_p50']}; "
            f"max |Δu(0)| {report['max_du0_qoco_vs_clarabel']:.2e} where both solved the same "
            f"index; other index or failed: {report['qoco_other_index_or_failed']}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="cache file written by `ccgmpc build`")
    parser.add_argument("--samples", type=int, default=300, help="number of states (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write the report here")
    parser.add_argument("--no-qoco", action="store_true", help="skip the QOCO comparison")
    args = parser.parse_args()
    report = run(args.file, args.samples, args.seed, qoco=not args.no_qoco)
    render(report, Console())
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
