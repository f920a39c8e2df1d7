"""Time ``Controller.step`` against the CVXPYgen + QOCOGEN anchor (original form), in one process.

Usage::

    python scripts/bench_anchor.py cache/phantom4pro-<hash>.h5 [--indices 1 12] [--states 40]
        [--repeat 3] [--seed 0] [--anchor-tol TOL] [--root DIR]
        [--json docs/bench/bench_anchor.json]

For each problem index m, ``--states`` start states (half boundary, half interior:
:func:`ccgmpc.sim.linear.start_state` with ``index=m``) are stepped at k = J − m, the tick
whose first choice is problem m; a state is kept only when both controllers answer
``"mpc"`` at index m.  On every kept state, in this process and interleaved
``--repeat`` times (the per-state median is kept), the script times:

* ``step, <backend>``: ``Controller.load(CACHE).step(x, k)`` (auto backend, polish on, no
  time budget), and the same with ``solver="clarabel"``;
* ``anchor``: the CVXPYgen + QOCOGEN solver of the original DPP problem
  (:mod:`anchor_cvxpygen`), timed around setting x̂ and its update flag plus ``solve``;
* ``anchor via cvxpy``: the same solver through cvxpy, ``problem.solve(method=...)``.

``--anchor-tol`` tightens the anchor's stopping tolerances, to compare at closer accuracy.
All times are wall time around the call (``time.perf_counter``), the garbage collector
off.  Ratios are per-state medians of anchor time / step time, so > 1 means the step is
faster; the issue's target is ≥ 1.5 against the auto backend.  Accuracy: max |Δu(0)| of
the anchor against the step's u where the step's polish certified u(0) by its KKT check.
Anchors are generated and compiled (``nice -n 19``) on first use and cached under
``--root``; each is first solved once in a subprocess, so a crash in generated code is a
one-line message, not a dead benchmark.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import sys
import time
from collections import Counter
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np
from anchor_cvxpygen import DEFAULT_ROOT, QOCO_STATUS, Anchor, ensure_built, probe
from bench_step import _median, stats
from rich.console import Console
from rich.table import Table

from ccgmpc.runtime import Controller
from ccgmpc.sim.linear import start_state

METHODS = ("step_auto", "step_clarabel", "anchor", "anchor_cvxpy")
LABELS = {
    "step_auto": "step, {backend}",
    "step_clarabel": "step, clarabel",
    "anchor": "anchor: CVXPYgen + QOCOGEN",
    "anchor_cvxpy": "anchor via cvxpy solve",
}
TARGET = 1.5


def _timed(fn: Callable[[np.ndarray], Any], x: np.ndarray) -> float:
    t0 = time.perf_counter()
    fn(x)
    return time.perf_counter() - t0


def load_anchors(
    cache: Path, indices: list[int], root: Path, tol: float | None, console: Console
) -> tuple[dict[int, Anchor], dict[int, str]]:
    """The anchors that build and survive a first solve in a subprocess; why the others not."""
    anchors: dict[int, Anchor] = {}
    failed: dict[int, str] = {}
    for idx in indices:
        console.print(f"anchor of index {idx}: generating/compiling if needed (nice -n 19) …")
        why = ensure_built(cache, idx, root) or probe(cache, idx, root)
        if why is None:
            anchors[idx] = Anchor(cache, idx, root, tol)
        else:
            failed[idx] = why
            console.print(f"[red]{why}[/red]")
    return anchors, failed


def bench_index(
    controllers: dict[str, Controller],
    anchor: Anchor,
    states: list[tuple[str, np.ndarray]],
    repeat: int,
) -> dict[str, Any]:
    """Timings, ratios and accuracy of every method on the states of one index."""
    auto = controllers["step_auto"]
    m = anchor.index
    k = auto.sequence_length - m
    calls: dict[str, Callable[[np.ndarray], Any]] = {
        "step_auto": lambda x: auto.step(x, k),
        "step_clarabel": lambda x: controllers["step_clarabel"].step(x, k),
        "anchor": anchor.solve,
        "anchor_cvxpy": anchor.solve_cvxpy,
    }
    for _, x in states[:3]:
        for fn in calls.values():
            fn(x)
    t: dict[str, list[float]] = {name: [] for name in METHODS}
    ratio: dict[str, list[float]] = {name: [] for name in METHODS if name != "anchor"}
    du: list[float] = []
    du_unpolished: list[float] = []
    status: Counter[str] = Counter()
    iters: list[int] = []
    step_iters: list[int] = []
    discarded: Counter[str] = Counter()
    polished = 0
    for kind, x in states:
        first = {name: calls[name](x) for name in ("step_auto", "step_clarabel")}
        off = [n for n, r in first.items() if r.mode != "mpc" or r.index != m]
        if off:
            discarded[f"{kind}: {', '.join(f'{n} {first[n].mode}' for n in off)}"] += 1
            continue
        runs: dict[str, list[float]] = {name: [] for name in METHODS}
        for _ in range(repeat):
            for name in METHODS:
                runs[name].append(_timed(calls[name], x))
        med = {name: float(np.median(v)) for name, v in runs.items()}
        for name in METHODS:
            t[name].append(med[name])
        ratio["step_auto"].append(med["anchor"] / med["step_auto"])
        ratio["step_clarabel"].append(med["anchor"] / med["step_clarabel"])
        ratio["anchor_cvxpy"].append(med["anchor_cvxpy"] / med["step_auto"])
        u, code, it = anchor.solve(x)
        status[QOCO_STATUS.get(code, str(code))] += 1
        iters.append(it)
        step = first["step_auto"]
        step_iters.append(step.iterations)
        polished += bool(step.polished)
        (du if step.polished else du_unpolished).append(float(np.abs(u - step.u).max()))
    return {
        "states": len(states),
        "kept": len(t["anchor"]),
        "discarded": dict(discarded),
        "ms": {name: stats(v) for name, v in t.items()},
        "anchor_over_step_auto_median": _median(ratio["step_auto"]),
        "anchor_over_step_clarabel_median": _median(ratio["step_clarabel"]),
        "anchor_cvxpy_over_step_auto_median": _median(ratio["anchor_cvxpy"]),
        "step_polished": polished,
        "max_du0_anchor_vs_polished_step": max(du) if du else None,
        "max_du0_anchor_vs_unpolished_step": max(du_unpolished) if du_unpolished else None,
        "anchor_status": dict(status),
        "anchor_iterations_median": _median([float(i) for i in iters]),
        "step_auto_iterations_median": _median([float(i) for i in step_iters]),
        "_t": t,
        "_ratio": ratio,
    }


def run(
    cache: Path, indices: list[int], n_states: int, repeat: int, seed: int, root: Path,
    tol: float | None, console: Console,
) -> dict[str, Any]:  # fmt: skip
    """Every figure of the benchmark as a JSON-ready dict."""
    auto = Controller.load(cache, time_budget=math.inf)
    if auto.mode != "robust":
        raise SystemExit(f"bench_anchor needs a robust-mode cache; {cache.name} is {auto.mode}")
    unknown = sorted(set(indices) - set(auto.indices))
    if unknown:
        raise SystemExit(f"no problem of index {unknown}; the cache has {list(auto.indices)}")
    controllers = {
        "step_auto": auto,
        "step_clarabel": Controller.load(cache, solver="clarabel", time_budget=math.inf),
    }
    anchors, failed = load_anchors(cache, indices, root, tol, console)
    rng = np.random.default_rng(seed)
    load_before = os.getloadavg()
    per_index: dict[str, dict[str, Any]] = {}
    gc.disable()
    try:
        for idx, anchor in anchors.items():
            states = [
                (kind, start_state(auto, kind, rng, index=idx))
                for kind in ("boundary", "interior")
                for _ in range(n_states // 2)
            ]
            per_index[str(idx)] = bench_index(controllers, anchor, states, repeat)
    finally:
        gc.enable()
    load_after = os.getloadavg()
    times = [r.pop("_t") for r in per_index.values()]
    ratios = [r.pop("_ratio") for r in per_index.values()]
    pooled_t = {n: [v for r in times for v in r[n]] for n in METHODS}
    pooled_r = {n: [v for r in ratios for v in r[n]] for n in ("step_auto", "step_clarabel")}
    speedup = _median(pooled_r["step_auto"])
    return {
        "file": str(cache),
        "controller": repr(auto),
        "backend": auto.backend_note,
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "versions": {p: version(p) for p in ("cvxpygen", "qocogen", "cvxpy", "clarabel")},
        "anchor_build": "cvxpygen generate_code(solver='QOCOGEN'), its CMake build (-O3)",
        "platform": platform.platform(),
        "loadavg_before": list(load_before),
        "loadavg_after": list(load_after),
        "anchor_tol": tol,
        "repeat": repeat,
        "seed": seed,
        "indices": per_index,
        "anchor_failed": {str(k): v for k, v in failed.items()},
        "all_ms": {n: stats(v) for n, v in pooled_t.items()},
        "anchor_over_step_auto_median": speedup,
        "anchor_over_step_clarabel_median": _median(pooled_r["step_clarabel"]),
        "target": TARGET,
        "target_met": None if speedup is None else speedup >= TARGET,
    }


def render(report: dict[str, Any], console: Console) -> None:
    """The report as one rich table plus the ratio, accuracy and load lines."""
    backend = f"auto ({report['backend'].split()[0]})"
    table = Table(title=f"step vs CVXPYgen + QOCOGEN (ms): {report['controller']}")
    for column in ("index", "method", "n", "p50", "p99", "max", "anchor/this"):
        table.add_column(column, justify="right")
    groups = [(i, r["ms"], r) for i, r in report["indices"].items()]
    groups.append(("all", report["all_ms"], report))
    for idx, ms, r in groups:
        ratios = {
            "step_auto": r["anchor_over_step_auto_median"],
            "step_clarabel": r["anchor_over_step_clarabel_median"],
        }
        for name in METHODS:
            s = ms[name]
            if not s:
                continue
            rv = ratios.get(name)
            table.add_row(
                idx, LABELS[name].format(backend=backend), str(s["n"]), f"{s['p50']:.3f}",
                f"{s['p99']:.3f}", f"{s['max']:.3f}", "" if rv is None else f"{rv:.2f}×",
            )  # fmt: skip
        table.add_section()
    console.print(table)
    for idx, r in report["indices"].items():
        du = r["max_du0_anchor_vs_polished_step"]
        dropped = f" (discarded: {r['discarded']})" if r["discarded"] else ""
        console.print(
            f"index {idx}: {r['kept']} of {r['states']} states kept{dropped}; "
            f"step polished {r['step_polished']}; max |Δu(0)| anchor vs polished step "
            f"{'n/a' if du is None else f'{du:.1e}'}; anchor status {r['anchor_status']}; "
            f"median iterations: anchor {r['anchor_iterations_median']}, "
            f"step {r['step_auto_iterations_median']}"
        )
    for idx, why in report["anchor_failed"].items():
        console.print(f"[red]index {idx}: {why}[/red]")
    s = report["anchor_over_step_auto_median"]
    if s is not None:
        verdict = "met" if report["target_met"] else "NOT met"
        console.print(
            f"step ({backend}) is {s:.2f}× faster than the anchor (per-state median); "
            f"target ≥ {TARGET}×: {verdict}"
        )
    la, lb = report["loadavg_before"], report["loadavg_after"]
    console.print(f"load average before {la[0]:.2f}, after {lb[0]:.2f} (1 min)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="cache file written by `ccgmpc build`")
    parser.add_argument("--indices", type=int, nargs="+", default=[1, 12])
    parser.add_argument("--states", type=int, default=40, help="states per index (default 40)")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per state (median)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--anchor-tol", type=float, default=None,
        help="QOCOGEN abstol = reltol for the anchor (default: CVXPYgen's, 1e-7)",
    )  # fmt: skip
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT, help="anchor build directory")
    parser.add_argument("--json", type=Path, default=None, help="also write the report here")
    args = parser.parse_args()
    console = Console()
    report = run(
        args.file.resolve(), args.indices, args.states, args.repeat, args.seed, args.root,
        args.anchor_tol, console,
    )  # fmt: skip
    render(report, console)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
