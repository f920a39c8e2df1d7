"""How the solve cost grows with the horizon, the number of horizons and the terminal set.

Usage::

    python scripts/bench_scaling.py [configs/phantom4pro.yaml] [--states 20] [--seed 0]
        [--json docs/bench/bench_scaling.json]

Three sweeps around the spec (robust mode): N = 2…10 (n_horizons = 3),
n_horizons = 1…4 (N = 4), and terminal sets Ω_k with k = 2, 10, 40 terms
(15, 39 and 129 generators on the Phantom spec; N = 4, n_horizons = 3).  For
each configuration the largest problem (index J = n_horizons·N, the first choice
at tick 0) is compiled, put in compact form, and solved by Clarabel on
``--states`` states of S_J (half interior samples, half boundary points pulled
in by 1e-6), once in each form, all in this process: p50/p99 of the solve
(``update(b)`` + ``solve()``), iterations and size (variables × rows).  The
generated (QOCOGEN) backend is not part of this sweep: it needs a C build per
configuration.
"""

from __future__ import annotations

import argparse
import gc
import json
import time
from pathlib import Path
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp
from rich.console import Console
from rich.table import Table

from ccgmpc.build import compile as cc
from ccgmpc.build.compact import compact
from ccgmpc.data.conic import ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.design.designer import make_design
from ccgmpc.design.model import build_model
from ccgmpc.design.spec import load_spec

SWEEPS: list[tuple[str, int, int, int | None]] = (
    [("N", n, 3, None) for n in range(2, 11)]
    + [("n_horizons", 4, h, None) for h in range(1, 5)]
    + [("terms", 4, 3, k) for k in (2, 10, 40)]
)


def _states(S: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    centre = S.center_point()
    boundary = [S.support_point(d) for d in rng.normal(size=(n - n // 2, S.dim))]
    return np.vstack([S.sample(n // 2, rng), *(p + 1e-6 * (centre - p) for p in boundary)])


def _time(problem: ConicProblem, states: np.ndarray) -> dict[str, float]:
    solver = clarabel.DefaultSolver(
        sp.triu(problem.P, format="csc"), problem.q, problem.A, problem.b0,
        clarabel_cones(problem.cones), clarabel_settings(),
    )  # fmt: skip
    times, iters = [], []
    gc.disable()
    try:
        for x in states:
            b = problem.b(x)
            t0 = time.perf_counter()
            solver.update(b=b)
            sol = solver.solve()
            times.append(time.perf_counter() - t0)
            iters.append(sol.iterations)
    finally:
        gc.enable()
    ms = np.asarray(times) * 1e3
    return {
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "iterations_median": float(np.median(iters)),
        "variables": problem.n_variables,
        "rows": problem.n_rows,
    }


def run(spec_path: Path, n_states: int, seed: int) -> list[dict[str, Any]]:
    """One record per configuration of :data:`SWEEPS`."""
    spec = load_spec(spec_path)
    rng = np.random.default_rng(seed)
    out = []
    for sweep, N, h, k in SWEEPS:
        controller = spec.controller.model_copy(update={"N": N, "n_horizons": h})
        model = build_model(spec.model_copy(update={"controller": controller}))
        design = make_design(model, mode="robust", terms=k)
        member = cc.family(model, design)[-1]
        original = cc.compile_problem(
            cc.mpc_problem(model, member.stage_sets), member.index, member.role
        )
        small = compact(original, model.A, model.B, model.U, member.stage_sets).problem
        states = _states(member.region, n_states, rng)
        out.append(
            {
                "sweep": sweep,
                "N": N,
                "n_horizons": h,
                "terminal_generators": design.terminal.n_generators,
                "index": member.index,
                "original": _time(original, states),
                "compact": _time(small, states),
            }
        )
    return out


def render(records: list[dict[str, Any]], console: Console) -> None:
    table = Table(title="Clarabel solve of the largest problem, original vs compact form")
    for col in ("sweep", "N", "n_h", "gens", "size orig", "size compact",
                "p50 orig", "p50 compact", "p99 compact", "its compact", "ratio p50"):  # fmt: skip
        table.add_column(col, justify="right")
    for r in records:
        o, c = r["original"], r["compact"]
        table.add_row(
            r["sweep"], str(r["N"]), str(r["n_horizons"]), str(r["terminal_generators"]),
            f"{o['variables']}×{o['rows']}", f"{c['variables']}×{c['rows']}",
            f"{o['p50_ms']:.3f}", f"{c['p50_ms']:.3f}", f"{c['p99_ms']:.3f}",
            f"{c['iterations_median']:.0f}", f"{o['p50_ms'] / c['p50_ms']:.2f}×",
        )  # fmt: skip
    console.print(table)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("spec", type=Path, nargs="?", default=Path("configs/phantom4pro.yaml"))
    parser.add_argument("--states", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    records = run(args.spec, args.states, args.seed)
    render(records, Console())
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(records, indent=2))


if __name__ == "__main__":
    main()
