"""Time ``Controller.step`` against the original problem form and cvxpy, in one process.

Usage::

    python scripts/bench_step.py cache/phantom4pro-<hash>.h5 [--samples 300] [--seed 0]
        [--backend clarabel|ipm|generated|qoco|osqp|auto] [--json docs/bench/bench_step.json]
        [--no-cvxpy] [--index J [--pull 1e-7 1e-9] [--trajectory TICKS] [--components]]

States: for every problem index, boundary points (support points pulled in by
1e-6, as in :func:`ccgmpc.sim.linear.start_state`) and interior samples of the
set on which that problem is feasible, each stepped at the tick whose first
choice is that problem; plus samples of the terminal set (the LQR path).
With ``--index m`` instead: the edge of S_m only, where the reference governor
keeps the state in cruise (m = J, stepped at k = 0): support points x* in
random directions scaled towards the set's central point c₀ to
c₀ + (1 − δ)(x* − c₀), split evenly over ``--pull`` (default δ = 1e-7 and 1e-9;
``--pull 1e-3`` measures how fast the tick recovers away from the very edge); the default
states are stepped too, in the same passes, as the baseline of the ratios
``step_over_baseline`` (edge p50/p99/max over baseline p50/p99/max), which the
machine's load cancels from; every other figure is over the edge states.
With ``--trajectory T`` as well: closed loops instead of single ticks, from
``samples / T`` of those edge states, each stepped T ticks at the same tick k (the
cruise tick of problem m: the governor keeps the first choice at m) on the linear plant
x⁺ = A x + B u + d with the ``worst`` disturbance (the vertex of D deepest in S_{m−1}),
until the controller leaves the MPC mode; every state the loop visits is then timed as
above (kinds "trajectory, start" and "trajectory, later ticks").
With ``--components`` as well: the tick split into its parts on each edge state whose step
is polished without a refine, each part timed alone in this process (min over
``COMPONENT_REPEATS`` calls): the solver call, the polish of its answer, the input
projector (u(0) read out and pulled into U), the successor certificate on the solution's
own generator vector, and the step itself; "the rest" is the step minus those four (the
Python around them: state check, pre-screen, b(x), the ladder, the StepResult and its
predicted trajectory).  The parts run one after another in the step but alone here, with
warm caches, so they sum to a little less than the step.
On every MPC state the script times, all in this process:

* ``step``: the controller as loaded (compact form, ``--backend``, the polish on
  as by default), and whether the polish certified u(0) by the KKT check;
* ``step without polish``: the same file loaded with ``polish=False`` (the
  interior-point answer at the solver's default tolerances);
* ``original form``: a Clarabel solver on the problem as compiled (before the
  compact form), timed around ``update(b)`` + ``solve()`` only;
* ``cvxpy DPP``: the problem rebuilt by :mod:`ccgmpc.offline.compile` and re-solved
  by cvxpy (Clarabel) after setting the parameter.

Accuracy: the reference u(0) is the original form solved by Clarabel at 1e-9
and polished by the numpy engine, kept only where the KKT check certifies it;
every method's max |Δu(0)| against it is reported (``step``'s only from passes that end
in the warm-up pass's mode and index: a tick the budget cuts short applies the fallback,
no answer of the problem).  The warm-up pass splits each step into its solver calls
(``StepResult.solve_time``, the refine included) and the rest (the polish, the successor
certificate and the Python around them).  Ratios are per-state medians
of other time / step time.  Each method runs over all states in its own pass
(so no method inherits another's warm caches), twice, and the faster pass counts
per state.  The garbage collector is off while timing.  The
report ends with the issue's targets (tick p50/p99 of the backend, u(0) within
1e-6, ≥ 5× over cvxpy, no fallback), each with its figure and whether it is met.
"""

from __future__ import annotations

import os

# One BLAS thread, set before numpy loads: on 2 cores the OpenBLAS pool keeps spinning
# after cvxpy's multi-threaded calls and takes a core from whatever runs next (measured
# here: generated step p50 0.65 ms with the pool, 0.42 ms without; cvxpy unchanged).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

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

from ccgmpc.data.conic import ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.plant.disturbance import DisturbanceLaw
from ccgmpc.runtime import Controller
from ccgmpc.runtime.backends import PRECISE_CLARABEL, guarded_solve
from ccgmpc.runtime.judge import polished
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


BASELINE = "baseline"
"""Kind prefix of the ``--index`` run's baseline: the default states, stepped in the same
process and passes, so that the ratio of the two cancels the machine's load."""
EDGE_PULLS = (1e-7, 1e-9)
"""δ of the ``--index`` states: c₀ + (1 − δ)(x* − c₀) (module docstring)."""


def edge_states(
    c: Controller,
    index: int,
    samples: int,
    rng: np.random.Generator,
    pulls: tuple[float, ...] = EDGE_PULLS,
) -> list[tuple[str, int, np.ndarray]]:
    """(kind, tick, state) triples on the edge of S_index, stepped at the tick whose first
    choice is problem ``index`` (k = 0 for index J), ``samples`` split over ``pulls``."""
    if c.mode != "robust" or index not in c.indices:
        raise ValueError(f"--index needs a robust build and one of its indices {list(c.indices)}")
    S = c.sequence[index]
    centre = S.center_point()
    k = c.sequence_length - index
    out: list[tuple[str, int, np.ndarray]] = []
    if not pulls or not all(0.0 < p < 1.0 for p in pulls):
        raise ValueError(f"--pull takes numbers in (0, 1), got {list(pulls)}")
    for pull in pulls:
        for d in rng.standard_normal((max(1, samples // len(pulls)), S.dim)):
            x = centre + (1 - pull) * (S.support_point(d / np.linalg.norm(d)) - centre)
            out.append((f"edge, pulled in by {pull:g}", k, x))
    return out


def trajectory_states(
    c: Controller, index: int, samples: int, ticks: int, rng: np.random.Generator
) -> list[tuple[str, int, np.ndarray]]:
    """(kind, tick, state) triples of closed loops from the edge of S_index (module
    docstring): ``samples // ticks`` starts, at most ``ticks`` MPC ticks each."""
    if ticks < 1:
        raise ValueError(f"--trajectory needs at least one tick, got {ticks}")
    law = DisturbanceLaw(c.D, "worst", rng)
    out: list[tuple[str, int, np.ndarray]] = []
    for _, k, x in edge_states(c, index, max(1, samples // ticks), rng):
        for t in range(ticks):
            r = c.step(x, k)
            if r.mode != "mpc" or r.index is None:
                break
            out.append(("trajectory, " + ("start" if t == 0 else "later ticks"), k, x))
            nominal = c.A @ x + c.B @ r.u
            x = nominal + law.draw(nominal, c.sequence[r.index - 1].membership_depth)
    return out


def original_problems(c: Controller) -> tuple[dict[int, ConicProblem], dict[int, Any]]:
    """The problems as compiled (before the compact form) and their cvxpy DPP problems."""
    from ccgmpc.offline import compile as cc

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
    "ipm": {"p50": 0.3, "p99": 1.0},
}
"""Tick targets (ms) on configs/phantom4pro.yaml: the portable backend (Clarabel) and the
fast ones (the generated solvers, and the dense solver that replaced them as the default)."""
DU0_TARGET = 1e-6
CVXPY_SPEEDUP_TARGET = 5.0


def run(
    path: Path,
    samples: int,
    seed: int,
    backend: str,
    cvxpy: bool,
    index: int | None = None,
    trajectory: int | None = None,
    pulls: tuple[float, ...] = EDGE_PULLS,
    components: bool = False,
) -> dict[str, Any]:
    """Every timing and accuracy figure of the benchmark, as a JSON-ready dict; with
    ``index`` on the edge of S_index only (:func:`edge_states`), with ``trajectory`` as
    well on closed loops from there (:func:`trajectory_states`), with ``components`` the
    split of those ticks (:func:`tick_components`)."""
    if trajectory is not None and index is None:
        raise ValueError("--trajectory needs --index")
    if components and index is None:
        raise ValueError("--components needs --index")
    c = Controller.load(path, solver=backend)  # type: ignore[arg-type]
    plain = Controller.load(path, solver=backend, polish=False)  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    states = sample_states(c, samples, rng)
    if index is not None:
        tested = (
            edge_states(c, index, samples, rng, pulls)
            if trajectory is None
            else trajectory_states(c, index, samples, trajectory, rng)
        )
        states = tested + [(f"{BASELINE}, {kind}", k, x) for kind, k, x in states]
    originals, dpp = original_problems(c)
    results = {i: c.step(x, k) for i, (_, k, x) in enumerate(states)}
    every_mpc = [i for i, r in results.items() if r.mode == "mpc" and r.index is not None]
    mpc = [i for i in every_mpc if not states[i][0].startswith(BASELINE)]
    fallbacks = sum(r.mode == "fallback" for r in results.values())

    methods = timed_methods(c, plain, originals, dpp if cvxpy else {}, states, results)
    times = {name: {} for name in methods}
    answers: dict[str, dict[int, Any]] = {name: {} for name in methods}
    gc.disable()
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    try:
        for _ in range(REPEATS):
            for name, method in methods.items():
                for i in range(len(states)) if name == "step" else mpc:
                    seconds, answer = method(i)
                    if seconds is not None:
                        times[name][i] = min(times[name].get(i, np.inf), seconds)
                        answers[name][i] = answer
    finally:
        gc.enable()

    parts = tick_components(c, states, results, mpc) if components else None
    reference = reference_inputs(originals, states, results, mpc)
    du = {name: [] for name in methods}
    for name in methods:
        for i in mpc:
            u, u_ref = answers[name].get(i), reference.get(i)
            if u is not None and u_ref is not None:
                du[name].append(float(np.abs(u - u_ref).max()))
    step_t = times["step"]
    by_mode: dict[str, list[float]] = {}
    for i, r in results.items():
        by_mode.setdefault(r.mode, []).append(step_t[i])
    by_kind: dict[str, list[float]] = {}
    for i in every_mpc:
        by_kind.setdefault(states[i][0], []).append(step_t[i])
    step_ms = stats([step_t[i] for i in mpc])
    baseline = stats([step_t[i] for i in sorted(set(every_mpc) - set(mpc))])

    def ratio(name: str) -> float | None:
        return _median([times[name][i] / step_t[i] for i in mpc if i in times[name]])

    report: dict[str, Any] = {
        "file": str(path),
        "controller": repr(c),
        "backend": c.solver,
        "backend_note": c.backend_note,
        "polish": c.polish_note,
        "load_average": os.getloadavg()[0],
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "states": (
            "sampled per index"
            if index is None
            else f"edge of S_{index}"
            + ("" if trajectory is None else f", closed loops of up to {trajectory} ticks")
        ),
        "samples": len(states),
        "mpc_states": len(mpc),
        "problem_used": {
            str(m): sum(results[i].index == m for i in mpc)
            for m in sorted({results[i].index for i in mpc})
        },
        "fallbacks": fallbacks,
        "timing": f"each method over all states in its own pass, {REPEATS} passes, min per state",
        "sizes": {
            str(i): {
                "original": [originals[i].n_variables, originals[i].n_rows],
                "compact": [p.n_variables, p.n_rows],
            }
            for i, p in c.problems.items()
        },
        "step_ms": step_ms,
        "baseline_step_ms": baseline,
        "step_over_baseline": (
            {q: step_ms[q] / baseline[q] for q in ("p50", "p99", "max")} if baseline else None
        ),
        "step_ms_by_mode": {m: stats(v) for m, v in sorted(by_mode.items())},
        "step_ms_by_start": {m: stats(v) for m, v in sorted(by_kind.items())},
        "step_solve_ms": stats([results[i].solve_time for i in mpc]),
        "step_outside_solver_ms": stats(
            [results[i].step_time - results[i].solve_time for i in mpc]
        ),
        "step_iterations_p50": float(np.median([results[i].iterations for i in mpc])),
        "step_unpolished_ms": stats(list(times["unpolished"].values())),
        "original_form_clarabel_ms": stats(list(times["original"].values())),
        "cvxpy_dpp_ms": stats(list(times.get("cvxpy", {}).values())),
        "speedup_vs_original_median": ratio("original"),
        "speedup_vs_cvxpy_median": ratio("cvxpy") if cvxpy else None,
        "unpolished_over_step_median": ratio("unpolished"),
        "polish_certified": sum(bool(results[i].polished) for i in mpc),
        "polish_certified_by_start": {
            kind: sum(bool(results[i].polished) for i in mpc if states[i][0] == kind)
            for kind in sorted({states[i][0] for i in mpc})
        },
        "reference_certified": len(reference),
        "max_du0_vs_reference": {k: max(v) if v else None for k, v in du.items()},
        "states_du0_over_1e-6": {k: int(sum(e > DU0_TARGET for e in v)) for k, v in du.items()},
        "cvxpy_failed_or_inaccurate": (
            sum(answers["cvxpy"].get(i) is None for i in mpc) if cvxpy else 0
        ),
    }
    report["targets"] = targets(report)
    if parts is not None:
        report["components_ms"] = parts
    return report


REPEATS = 2
"""Passes per method; the fastest pass counts for each state (noise only adds time)."""


def timed_methods(
    c: Controller,
    plain: Controller,
    originals: dict[int, ConicProblem],
    dpp: dict[int, Any],
    states: list[tuple[str, int, np.ndarray]],
    results: dict[int, Any],
) -> dict[str, Any]:
    """name → f(state number) = (seconds or None, u(0) or None), each timing one method."""
    bare = {i: _solver(p, clarabel_settings()) for i, p in originals.items()}

    def step(i: int) -> tuple[float, np.ndarray | None]:
        _, k, x = states[i]
        res = c.step(x, k)
        ok = res.mode == results[i].mode and res.index == results[i].index
        return res.step_time, (res.u if ok else None)

    def unpolished(i: int) -> tuple[float | None, np.ndarray | None]:
        _, k, x = states[i]
        res = plain.step(x, k)
        ok = res.mode == "mpc" and res.index == results[i].index
        return res.step_time, (res.u if ok else None)

    def original(i: int) -> tuple[float, np.ndarray | None]:
        idx, x = results[i].index, states[i][2]
        p = originals[idx]
        b = p.b(x)
        t0 = time.perf_counter()
        bare[idx].update(b=b)
        sol = bare[idx].solve()
        seconds = time.perf_counter() - t0
        ok = str(sol.status) == "Solved"
        return seconds, (p.first_input(np.asarray(sol.x)) if ok else None)

    def cvxpy_dpp(i: int) -> tuple[float | None, np.ndarray | None]:
        import cvxpy as cp

        mpc = dpp[results[i].index]
        mpc.x_param.value = states[i][2]
        t0 = time.perf_counter()
        try:
            mpc.problem.solve(solver=cp.CLARABEL)
        except cp.SolverError:
            return None, None
        seconds = time.perf_counter() - t0
        ok = mpc.problem.status == cp.OPTIMAL
        return seconds, (np.array(mpc.u_var.value[:, 0]) if ok else None)

    methods = {"step": step, "unpolished": unpolished, "original": original}
    if dpp:
        methods["cvxpy"] = cvxpy_dpp
    return methods


COMPONENT_REPEATS = 7
"""Calls per part and state in ``--components``; the fastest counts."""


def tick_components(
    c: Controller,
    states: list[tuple[str, int, np.ndarray]],
    results: dict[int, Any],
    mpc: list[int],
) -> dict[str, Any]:
    """The split of the tick on the MPC states polished without a refine (module docstring):
    per part the p50 over those states of its fastest of ``COMPONENT_REPEATS`` calls (ms),
    with the number of states and the load average."""
    ws = c._workspace()
    names = ("step", "solver call", "polish", "input projector", "successor certificate")
    parts: dict[str, list[float]] = {name: [] for name in (*names, "the rest")}

    def fastest(f: Any, *args: Any) -> float:
        best = np.inf
        for _ in range(COMPONENT_REPEATS):
            t0 = time.perf_counter()
            f(*args)
            best = min(best, time.perf_counter() - t0)
        return best

    def project(problem: ConicProblem, z: np.ndarray) -> np.ndarray:
        return c._project(problem.first_input(z))

    gc.disable()
    try:
        for i in mpc:
            _, k, x = states[i]
            idx = results[i].index
            polisher = c.polisher(idx)
            backend, problem = ws.backends[idx], c.problems[idx]
            b = np.array(ws.rhs(idx, x))
            status, _, z, _ = guarded_solve(backend, b)
            zp = polished(polisher, backend, b, z) if status.usable else None
            hint = c.generator_hint(idx)
            if zp is None or hint is None or not results[i].polished:
                continue
            cert = ws.successors[idx]
            u, xi = project(problem, zp), zp[hint]
            timed = {
                "step": fastest(c.step, x, k),
                "solver call": fastest(guarded_solve, backend, b),
                "polish": fastest(polished, polisher, backend, b, z),
                "input projector": fastest(project, problem, zp),
                "successor certificate": fastest(cert.successor_miss, x, u, xi),
            }
            for name in names:
                parts[name].append(timed[name])
            parts["the rest"].append(timed["step"] - sum(timed[n] for n in names[1:]))
    finally:
        gc.enable()
    return {
        "states": len(parts["step"]),
        "load_average": os.getloadavg()[0],
        "p50_ms": {name: 1e3 * float(np.median(v)) if v else None for name, v in parts.items()},
    }


def reference_inputs(
    originals: dict[int, ConicProblem],
    states: list[tuple[str, int, np.ndarray]],
    results: dict[int, Any],
    mpc: list[int],
) -> dict[int, np.ndarray]:
    """State number → KKT-certified u(0) of the original form: Clarabel at 1e-9 (then at
    1e-10 with static regularisation 1e-10) polished by the numpy engine; states where
    neither certifies are left out."""
    attempts = (REFERENCE_TOL, {**REFERENCE_TOL, **PRECISE_CLARABEL})
    solvers = [
        {i: _solver(p, clarabel_settings(a)) for i, p in originals.items()} for a in attempts
    ]
    polishers = {i: Polisher(p, engine="numpy") for i, p in originals.items()}
    out: dict[int, np.ndarray] = {}
    for i in mpc:
        idx, x = results[i].index, states[i][2]
        p = originals[idx]
        b = p.b(x)
        for solver in solvers:
            solver[idx].update(b=b)
            sol = solver[idx].solve()
            polished = polishers[idx].polish(np.asarray(sol.x), b, np.asarray(sol.z))
            if polished.certified:
                out[i] = p.first_input(polished.z)
                break
    return out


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
    rows += [("  of which solver calls (warm-up pass)", report["step_solve_ms"])]
    rows += [("  of which the rest: polish, certificate", report["step_outside_solver_ms"])]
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
    if report["step_over_baseline"]:
        over = ", ".join(f"{q} {v:.2f}×" for q, v in report["step_over_baseline"].items())
        console.print(f"step over the baseline states' step, same process: {over}")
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
    parts = report.get("components_ms")
    if parts:
        split = Table(
            title=f"the tick's parts, p50 over {parts['states']} states (ms, load "
            f"{parts['load_average']:.2f})"
        )
        split.add_column("part")
        split.add_column("p50", justify="right")
        for name, v in parts["p50_ms"].items():
            split.add_row(name, "n/a" if v is None else f"{v:.3f}")
        console.print(split)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="cache file written by `ccgmpc build`")
    parser.add_argument("--samples", type=int, default=300, help="number of states (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--backend",
        default="auto",
        choices=("clarabel", "ipm", "generated", "qoco", "osqp", "auto"),
        help="solver the controller loads (default auto, as shipped)",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the report here")
    parser.add_argument("--no-cvxpy", action="store_true", help="skip the cvxpy DPP comparison")
    parser.add_argument(
        "--index",
        type=int,
        default=None,
        help="states on the edge of S_INDEX only, at the tick that picks problem INDEX",
    )
    parser.add_argument(
        "--pull",
        type=float,
        nargs="+",
        default=list(EDGE_PULLS),
        metavar="DELTA",
        help="with --index: edge states c₀ + (1 − δ)(x* − c₀) for each δ (default 1e-7 1e-9)",
    )
    parser.add_argument(
        "--trajectory",
        type=int,
        default=None,
        metavar="TICKS",
        help="with --index: closed loops of up to TICKS ticks from the edge states",
    )
    parser.add_argument(
        "--components",
        action="store_true",
        help="with --index: time the tick's parts alone (solver, polish, projector, ...)",
    )
    args = parser.parse_args()
    try:
        report = run(
            args.file,
            args.samples,
            args.seed,
            args.backend,
            not args.no_cvxpy,
            args.index,
            args.trajectory,
            tuple(args.pull),
            args.components,
        )
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    render(report, Console())
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
