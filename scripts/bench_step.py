"""Time ``Controller.step`` against the original problem form and cvxpy, in one process.

Usage::

    python scripts/bench_step.py cache/phantom4pro-<hash>.h5 [--samples 300] [--seed 0]
        [--backend clarabel|generated|qoco|osqp|auto] [--json docs/bench/bench_step.json]
        [--no-cvxpy]

States: for every problem index, boundary points (support points pulled in by
1e-6, as in :func:`ccgmpc.sim.linear.start_state`) and interior samples of the
set on which that problem is feasible, each stepped at the tick whose first
choice is that problem; plus samples of the terminal set (the LQR path).
On every MPC state the script times, all in this process:

* ``step``: the controller as loaded (compact form, ``--backend``, the polish on
  as by default), and whether the polish certified u(0) by the KKT check;
* ``step without polish``: the same file loaded with ``polish=False`` (the
  interior-point answer at the solver's default tolerances);
* ``original form``: a Clarabel solver on the problem as compiled (before the
  compact form), timed around ``update(b)`` + ``solve()`` only;
* ``cvxpy DPP``: the problem rebuilt by :mod:`ccgmpc.build.compile` and re-solved
  by cvxpy (Clarabel) after setting the parameter.

Accuracy: the reference u(0) is the original form solved by Clarabel at 1e-9
and polished by the numpy engine, kept only where the KKT check certifies it;
every method's max |Δu(0)| against it is reported.  Ratios are per-state medians
of other time / step time.  The garbage collector is off while timing.  The
report ends with the issue's targets (tick p50/p99 of the backend, u(0) within
1e-6, ≥ 5× over cvxpy, no fallback), each with its figure and whether it is met.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time
import warnings
from pathlib import Path
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp
from rich.console import Console
from rich.table import Table

from ccgmpc.data.conic import ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.runtime import Controller
from ccgmpc.runtime.polish import Polisher
from ccgmpc.sim.linear import start_state

PERCENTILES = (50, 90, 99)
REFERENCE_TOL = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}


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


def original_problems(c: Controller) -> tuple[dict[int, ConicProblem], dict[int, Any]]:
    """The problems as compiled (before the compact form) and their cvxpy DPP problems."""
    from ccgmpc.build import compile as cc

    dpp = {m.index: (cc.mpc_problem(c, m.stage_sets), m) for m in cc.family(c, c.design)}
    conic = {i: cc.compile_problem(mpc, i, m.role) for i, (mpc, m) in dpp.items()}
    return conic, {i: mpc for i, (mpc, _) in dpp.items()}


def _solver(p: ConicProblem, settings: Any) -> Any:
    return clarabel.DefaultSolver(
        sp.triu(p.P, format="csc"), p.q, p.A, p.b0, clarabel_cones(p.cones), settings
    )


def stats(values: list[float]) -> dict[str, float]:
    """p50/p90/p99/max of ``values`` (seconds) in milliseconds; empty for no values."""
    if not values:
        return {}
    v = np.asarray(values) * 1e3
    out = {f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES}
    out["max"] = float(v.max())
    out["n"] = int(v.size)
    return out


TARGETS: dict[str, dict[str, float]] = {
    "clarabel": {"p50": 0.6, "p99": 1.5},
    "generated": {"p50": 0.3, "p99": 1.0},
}
"""Tick targets (ms) of the portable and the generated backend on configs/phantom4pro.yaml."""
DU0_TARGET = 1e-6
CVXPY_SPEEDUP_TARGET = 5.0


def run(path: Path, samples: int, seed: int, backend: str, cvxpy: bool) -> dict[str, Any]:
    """Every timing and accuracy figure of the benchmark, as a JSON-ready dict."""
    import cvxpy as cp

    c = Controller.load(path, solver=backend)  # type: ignore[arg-type]
    plain = Controller.load(path, solver=backend, polish=False)  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    states = sample_states(c, samples, rng)
    originals, dpp = original_problems(c)
    bare = {i: _solver(p, clarabel_settings()) for i, p in originals.items()}
    reference = {i: _solver(p, clarabel_settings(REFERENCE_TOL)) for i, p in originals.items()}
    ref_polish = {i: Polisher(p, engine="numpy") for i, p in originals.items()}
    for _, k, x in states[:3]:
        c.step(x, k)
        plain.step(x, k)

    t: dict[str, list[float]] = {k: [] for k in ("step", "unpolished", "original", "cvxpy")}
    by_mode: dict[str, list[float]] = {}
    by_kind: dict[str, list[float]] = {}
    du: dict[str, list[float]] = {k: [] for k in ("step", "unpolished", "cvxpy", "original")}
    ratios: dict[str, list[float]] = {"original": [], "cvxpy": [], "unpolished": []}
    certified = mpc_states = reference_ok = cvxpy_inaccurate = fallbacks = 0
    gc.disable()
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    try:
        for kind, k, x in states:
            res = c.step(x, k)
            by_mode.setdefault(res.mode, []).append(res.step_time)
            fallbacks += res.mode == "fallback"
            if res.mode != "mpc" or res.index is None:
                continue
            mpc_states += 1
            idx = res.index
            t["step"].append(res.step_time)
            by_kind.setdefault(kind, []).append(res.step_time)
            certified += bool(res.polished)
            raw = plain.step(x, k)
            t["unpolished"].append(raw.step_time)
            ratios["unpolished"].append(raw.step_time / res.step_time)
            p = originals[idx]
            b = p.b(x)
            t0 = time.perf_counter()
            bare[idx].update(b=b)
            sol = bare[idx].solve()
            t_orig = time.perf_counter() - t0
            t["original"].append(t_orig)
            ratios["original"].append(t_orig / res.step_time)
            reference[idx].update(b=b)
            ref = reference[idx].solve()
            polished = ref_polish[idx].polish(np.asarray(ref.x), b, np.asarray(ref.z))
            u_ref = p.first_input(polished.z) if polished.certified else None
            reference_ok += u_ref is not None
            if u_ref is not None:
                du["step"].append(float(np.abs(res.u - u_ref).max()))
                if raw.mode == "mpc" and raw.index == idx:
                    du["unpolished"].append(float(np.abs(raw.u - u_ref).max()))
                if str(sol.status) == "Solved":
                    du["original"].append(
                        float(np.abs(p.first_input(np.asarray(sol.x)) - u_ref).max())
                    )
            if not cvxpy:
                continue
            mpc = dpp[idx]
            mpc.x_param.value = x
            t0 = time.perf_counter()
            try:
                mpc.problem.solve(solver=cp.CLARABEL)
            except cp.SolverError:
                cvxpy_inaccurate += 1
                continue
            t_cvx = time.perf_counter() - t0
            t["cvxpy"].append(t_cvx)
            ratios["cvxpy"].append(t_cvx / res.step_time)
            if mpc.problem.status != cp.OPTIMAL:
                cvxpy_inaccurate += 1
            elif u_ref is not None:
                du["cvxpy"].append(float(np.abs(mpc.u_var.value[:, 0] - u_ref).max()))
    finally:
        gc.enable()

    sizes = {
        str(i): {
            "original": [originals[i].n_variables, originals[i].n_rows],
            "compact": [p.n_variables, p.n_rows],
        }
        for i, p in c.problems.items()
    }
    report: dict[str, Any] = {
        "file": str(path),
        "controller": repr(c),
        "backend": c.solver,
        "backend_note": c.backend_note,
        "polish": c.polish_note,
        "load_average": os.getloadavg()[0],
        "samples": len(states),
        "mpc_states": mpc_states,
        "fallbacks": fallbacks,
        "sizes": sizes,
        "step_ms": stats(t["step"]),
        "step_ms_by_mode": {m: stats(v) for m, v in sorted(by_mode.items())},
        "step_ms_by_start": {m: stats(v) for m, v in sorted(by_kind.items())},
        "step_unpolished_ms": stats(t["unpolished"]),
        "original_form_clarabel_ms": stats(t["original"]),
        "cvxpy_dpp_ms": stats(t["cvxpy"]),
        "speedup_vs_original_median": _median(ratios["original"]),
        "speedup_vs_cvxpy_median": _median(ratios["cvxpy"]),
        "unpolished_over_step_median": _median(ratios["unpolished"]),
        "polish_certified": certified,
        "reference_certified": reference_ok,
        "max_du0_vs_reference": {k: max(v) if v else None for k, v in du.items()},
        "states_du0_over_1e-6": {k: int(sum(e > DU0_TARGET for e in v)) for k, v in du.items()},
        "cvxpy_failed_or_inaccurate": cvxpy_inaccurate,
    }
    report["targets"] = targets(report)
    return report


def targets(report: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Each target of the speed issue: the figure, the bound and whether it is met."""
    tick = TARGETS.get(report["backend"], TARGETS["clarabel"])
    step = report["step_ms"]
    du = report["max_du0_vs_reference"]["step"]
    cvx = report["speedup_vs_cvxpy_median"]
    rows = {
        "step p50 (ms)": (step.get("p50"), tick["p50"], "<="),
        "step p99 (ms)": (step.get("p99"), tick["p99"], "<="),
        "max |Δu(0)| vs reference": (du, DU0_TARGET, "<="),
        "states without a certified reference": (
            report["mpc_states"] - report["reference_certified"], 0, "<="),
        "speed-up over cvxpy DPP (median)": (cvx, CVXPY_SPEEDUP_TARGET, ">="),
        "fallbacks": (report["fallbacks"], 0, "<="),
    }  # fmt: skip
    out: dict[str, dict[str, Any]] = {}
    for name, (value, bound, sense) in rows.items():
        met = None if value is None else (value <= bound if sense == "<=" else value >= bound)
        out[name] = {"value": value, "target": f"{sense} {bound:g}", "met": met}
    return out


def _median(v: list[float]) -> float | None:
    return float(np.median(v)) if v else None


def render(report: dict[str, Any], console: Console) -> None:
    """The report as a rich table plus one line per ratio."""
    table = Table(title=f"step timings (ms): {report['controller']}")
    for column in ("path", "n", *(f"p{p}" for p in PERCENTILES), "max"):
        table.add_column(column, justify="right")
    rows = [(f"step, {m}", s) for m, s in report["step_ms_by_mode"].items()]
    rows += [(f"step, mpc, {k} states", s) for k, s in report["step_ms_by_start"].items()]
    rows += [("step without polish (mpc states)", report["step_unpolished_ms"])]
    rows += [("original form, bare Clarabel", report["original_form_clarabel_ms"])]
    rows += [("cvxpy DPP re-solve", report["cvxpy_dpp_ms"])]
    for label, s in rows:
        if s:
            table.add_row(
                label, str(s["n"]), *(f"{s[f'p{p}']:.3f}" for p in PERCENTILES), f"{s['max']:.3f}"
            )
    console.print(table)

    def ratio(key: str) -> str:
        v = report[key]
        return "n/a" if v is None else f"{v:.2f}×"

    console.print(
        f"speed-up over the original form (median ratio): {ratio('speedup_vs_original_median')}"
    )
    console.print(f"speed-up over cvxpy DPP (median ratio): {ratio('speedup_vs_cvxpy_median')}")
    console.print(
        "step without polish / step (median ratio): " + ratio("unpolished_over_step_median")
    )
    console.print(
        f"polish certified u(0) on {report['polish_certified']} of {report['mpc_states']} "
        f"MPC states; reference certified on {report['reference_certified']}"
    )
    du = ", ".join(
        f"{k} {'n/a' if v is None else f'{v:.1e}'}"
        for k, v in report["max_du0_vs_reference"].items()
    )
    console.print(f"max |Δu(0)| vs the KKT-certified reference: {du}")
    console.print(f"cvxpy failed or inaccurate: {report['cvxpy_failed_or_inaccurate']}")
    goals = Table(title=f"targets ({report['backend']} backend, load {report['load_average']:.2f})")
    for column in ("target", "value", "bound", "met"):
        goals.add_column(column, justify="right")
    for name, row in report["targets"].items():
        value = row["value"]
        shown = (
            "n/a" if value is None else (f"{value:.3g}" if isinstance(value, float) else str(value))
        )
        met = {True: "yes", False: "NO", None: "n/a"}[row["met"]]
        goals.add_row(name, shown, row["target"], met)
    console.print(goals)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="cache file written by `ccgmpc build`")
    parser.add_argument("--samples", type=int, default=300, help="number of states (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--backend",
        default="clarabel",
        choices=("clarabel", "generated", "qoco", "osqp", "auto"),
        help="solver the controller loads (default clarabel, the portable backend)",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the report here")
    parser.add_argument("--no-cvxpy", action="store_true", help="skip the cvxpy DPP comparison")
    args = parser.parse_args()
    report = run(args.file, args.samples, args.seed, args.backend, cvxpy=not args.no_cvxpy)
    render(report, Console())
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
