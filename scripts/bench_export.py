"""Time the exported C tick (``ccgmpc export --c``) against ``Controller.step``, in one run.

Usage::

    python scripts/bench_export.py cache/phantom4pro-<hash>.h5 [--samples 300] [--seed 0]
        [--repeat 5] [--dir DIR] [--json PATH]

The build is exported to DIR (default: a temporary directory) and compiled with its
Makefile (``-O2``, and ``make bench``).  States, as in ``scripts/bench_step.py``: for every
problem index, boundary and interior samples of its region stepped at the tick whose first
choice is that problem, and samples of the terminal set (the LQR path).  The C tool
``bench`` steps each state ``--repeat`` times with no Python in the loop and keeps the
fastest (``clock_gettime``); the Python controller (default backend, polish on, no time
budget) steps each state twice, garbage collector off, and keeps the faster.  Printed: p50,
p99 and max of each, the median per-state ratio Python / C, the targets (C p50 ≤ 0.1 ms,
p99 ≤ 0.4 ms) and whether the two agree on mode and index.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import gc
import json
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ccgmpc.export import export_c
from ccgmpc.runtime import Controller
from ccgmpc.sim.linear import start_state

TARGETS_MS = {"p50": 0.1, "p99": 0.4}
MODES = ("lqr", "mpc", "fallback")


def sample_states(c: Controller, samples: int, rng: np.random.Generator) -> list[tuple[int, Any]]:
    """(tick, state) pairs spread evenly over the indices, boundary/interior, and X_0."""
    per = max(1, samples // (2 * len(c.indices) + 1))
    out = []
    for m in c.indices:
        for kind in ("boundary", "interior"):
            out += [(c.sequence_length - m, start_state(c, kind, rng, index=m)) for _ in range(per)]
    return out + [(0, x) for x in c.terminal.sample(per, rng)]


def stats(ms: np.ndarray) -> dict[str, float]:
    """p50, p99 and max in milliseconds."""
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max())}  # fmt: skip


def c_ticks(directory: Path, states: list[tuple[int, Any]], repeat: int) -> np.ndarray:
    """Per state: (fastest tick in ms, mode code, index) from the compiled ``bench``."""
    text = "".join(f"{k} " + " ".join(repr(float(v)) for v in x) + "\n" for k, x in states)
    run = subprocess.run([str(directory / "bench"), str(repeat)], input=text,
                         capture_output=True, text=True, check=True)  # fmt: skip
    rows = np.array([[float(v) for v in line.split()] for line in run.stdout.splitlines()])
    rows[:, 0] /= 1e6
    return rows


def python_ticks(c: Controller, states: list[tuple[int, Any]]) -> tuple[np.ndarray, list]:
    """Per state the faster of two timed ``step`` calls (ms), and the results."""
    best = np.full(len(states), np.inf)
    results: list = [None] * len(states)
    gc.disable()
    try:
        for _ in range(2):
            for i, (k, x) in enumerate(states):
                t0 = time.perf_counter()
                results[i] = c.step(x, k)
                best[i] = min(best[i], (time.perf_counter() - t0) * 1e3)
    finally:
        gc.enable()
    return best, results


def run(path: Path, samples: int, seed: int, repeat: int, directory: Path) -> dict[str, Any]:
    report = export_c(path, directory, prefix="bench_ccg")
    subprocess.run(["make", "-s", "-C", str(directory), "bench"], check=True)
    c = Controller.load(path, time_budget=np.inf)
    states = sample_states(c, samples, np.random.default_rng(seed))
    rows = c_ticks(directory, states, repeat)
    py_ms, results = python_ticks(c, states)
    same = sum(
        MODES[int(mode)] == r.mode and int(index) == (r.index or 0)
        for (_, mode, index), r in zip(rows, results, strict=True)
    )
    mpc = rows[:, 1] == 1
    return {
        "file": str(path), "states": len(states), "repeat": repeat,
        "flash_bytes": report.flash, "ram_bytes": report.ram,
        "c_ms": stats(rows[:, 0]), "c_mpc_ms": stats(rows[mpc, 0]) if mpc.any() else {},
        "python_ms": stats(py_ms),
        "ratio_python_over_c_median": float(np.median(py_ms / rows[:, 0])),
        "same_mode_and_index": f"{same}/{len(states)}",
        "targets_ms": TARGETS_MS,
        "targets_met": {k: stats(rows[:, 0])[k] <= v for k, v in TARGETS_MS.items()},
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="cache file of a robust build")
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--dir", type=Path, default=None, help="export directory (kept)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        figures = run(args.file, args.samples, args.seed, args.repeat, args.dir or Path(tmp))
    text = json.dumps(figures, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
