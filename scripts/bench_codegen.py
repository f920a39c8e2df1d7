"""Time the generated backend against the portable one, in one process, on the same states.

Usage::

    python scripts/bench_codegen.py cache/phantom4pro-<hash>.h5 [--samples 300] [--seed 0]
        [--json out.json]

The cache file must have been built with ``ccgmpc build --codegen``.  Four
controllers are loaded from it: the generated backend (``solver="generated"``, when
the generated solvers verify), the portable one
(``solver="clarabel"``), the QOCO library on the same data (``solver="qoco"``: the
same algorithm, not specialised) and a reference (Clarabel with the precise settings of
the runtime's retry).  The states are those of ``bench_step.py`` (boundary and
interior points of every index, plus terminal samples), stepped in turn by each
controller, so load changes hit all alike.  Reported: p50/p90/p99 of the step
and solve times, the ratio portable / generated of the medians, how often the
generated solver handed an index to Clarabel, max |Δu(0)| of each backend
against the reference, and the compile time of every index from the manifest.
The garbage collector is off while timing.
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_step import sample_states, stats

from ccgmpc.data.codegen_layout import MANIFEST, codegen_dir
from ccgmpc.runtime import Controller
from ccgmpc.runtime.backends import PRECISE_CLARABEL


def run(path: Path, samples: int, seed: int) -> dict[str, Any]:
    """Every figure of the benchmark, as a JSON-ready dict."""
    fast = Controller.load(path, solver="generated")
    if fast.solver != "generated":
        raise SystemExit(f"{path}: the generated backend is not active ({fast.backend_note})")
    portable = Controller.load(path, solver="clarabel")
    library = Controller.load(path, solver="qoco")
    reference = Controller.load(path, solver="clarabel", settings=PRECISE_CLARABEL)
    states = sample_states(fast, samples, np.random.default_rng(seed))
    for _, k, x in states[:3]:
        fast.step(x, k), portable.step(x, k), library.step(x, k)

    controllers = {"generated": fast, "portable": portable, "qoco library": library}
    times = {name: {"step": [], "solve": []} for name in controllers}
    du: dict[str, list[float]] = {name: [] for name in controllers}
    handed_to_clarabel = mpc_steps = 0
    gc.disable()
    try:
        for _, k, x in states:
            ref = reference.step(x, k)
            for name, ctrl in controllers.items():
                r = ctrl.step(x, k)
                if r.mode != "mpc":
                    continue
                times[name]["step"].append(r.step_time)
                times[name]["solve"].append(r.solve_time)
                if ref.mode == "mpc" and ref.index == r.index:
                    du[name].append(float(np.abs(r.u - ref.u).max()))
                if name == "generated":
                    mpc_steps += 1
                    handed_to_clarabel += "(Clarabel;" in r.status
    finally:
        gc.enable()

    manifest = json.loads((codegen_dir(path) / MANIFEST).read_text())
    out: dict[str, Any] = {
        "file": str(path),
        "states": len(states),
        "mpc_steps": mpc_steps,
        "handed_to_clarabel": handed_to_clarabel,
        "backend_note": fast.backend_note,
        "generator": manifest["generator"],
        "compiler": manifest["compiler_version"],
        "flags": manifest["flags"],
        "compile_seconds": {e["index"]: e["compile_seconds"] for e in manifest["libraries"]},
        "generate_seconds": {e["index"]: e["generate_seconds"] for e in manifest["libraries"]},
    }
    for name in controllers:
        out[name] = {
            "step_ms": stats(times[name]["step"]),
            "solve_ms": stats(times[name]["solve"]),
            "max_du0_vs_reference": max(du[name], default=float("nan")),
            "compared": len(du[name]),
        }
    for kind in ("step_ms", "solve_ms"):
        out[f"{kind}_ratio_p50"] = out["portable"][kind]["p50"] / out["generated"][kind]["p50"]
        out[f"{kind}_ratio_p99"] = out["portable"][kind]["p99"] / out["generated"][kind]["p99"]
    return out


def show(report: dict[str, Any], console: Console) -> None:
    table = Table(title=f"{report['states']} states, {report['mpc_steps']} MPC steps")
    for col in ("backend", "step p50", "step p99", "solve p50", "solve p99", "max |Δu0|"):
        table.add_column(col, justify="right")
    for name in ("generated", "portable", "qoco library"):
        r = report[name]
        table.add_row(
            name,
            f"{r['step_ms']['p50']:.3f} ms",
            f"{r['step_ms']['p99']:.3f} ms",
            f"{r['solve_ms']['p50']:.3f} ms",
            f"{r['solve_ms']['p99']:.3f} ms",
            f"{r['max_du0_vs_reference']:.1e}",
        )
    table.add_row(
        "portable / generated",
        f"{report['step_ms_ratio_p50']:.2f}×",
        f"{report['step_ms_ratio_p99']:.2f}×",
        f"{report['solve_ms_ratio_p50']:.2f}×",
        f"{report['solve_ms_ratio_p99']:.2f}×",
        "",
    )
    console.print(table)
    console.print(
        f"generated solver handed {report['handed_to_clarabel']} of {report['mpc_steps']} "
        "steps to Clarabel (not solved by it: infeasible index or inaccurate)"
    )
    comp = report["compile_seconds"]
    console.print(
        f"{report['generator']}, {report['compiler']} {' '.join(report['flags'])}: compile s per "
        "index " + ", ".join(f"{i}: {s:.1f}" for i, s in comp.items())
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="cache file built with `ccgmpc build --codegen`")
    parser.add_argument("--samples", type=int, default=300, help="number of states (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write the report here")
    args = parser.parse_args()
    report = run(args.file, args.samples, args.seed)
    show(report, Console())
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
