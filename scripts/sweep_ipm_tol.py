"""Step time and exactness of the dense solver's stopping tolerance, on bench_step's states.

Usage::

    python scripts/sweep_ipm_tol.py cache/phantom4pro-<hash>.h5 [--tols 1e-7 1e-6 1e-5 1e-4]
        [--samples 300] [--seed 0]

For each tolerance a controller is loaded with the dense solver stopping there
(:func:`ccgmpc.runtime.ipm.dense_ipm_factory`, Clarabel behind it at the polish's
tolerances, the polish and its refine on as shipped) and steps every state of
:func:`bench_step.sample_states` twice; the faster pass counts per state.  Printed per
tolerance, over the MPC states: step p50/p90/p99, solver-call p50, how many were
polished, the median iteration count, and the load average.  All tolerances run in
this process, one after the other, so compare them with each other only.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import gc
from pathlib import Path

import numpy as np
from bench_step import sample_states

from ccgmpc.runtime import Controller
from ccgmpc.runtime.backends import POLISHED_CLARABEL, backend_factory
from ccgmpc.runtime.controller import StepResult
from ccgmpc.runtime.ipm import compiled_library, dense_ipm_factory


def sweep(path: Path, tols: list[float], samples: int, seed: int) -> None:
    """One line per tolerance (module docstring)."""
    states = sample_states(Controller.load(path), samples, np.random.default_rng(seed))
    for tol in tols:
        factory = dense_ipm_factory(backend_factory("clarabel", POLISHED_CLARABEL), tol=tol)
        c = Controller.load(path, backend=factory, time_budget=np.inf)
        best: dict[int, StepResult] = {}
        gc.disable()
        try:
            for _ in range(2):
                for i, (_, k, x) in enumerate(states):
                    r = c.step(x, k)
                    if r.mode == "mpc" and (i not in best or r.step_time < best[i].step_time):
                        best[i] = r
        finally:
            gc.enable()
        step = np.array([r.step_time for r in best.values()]) * 1e3
        solve = np.array([r.solve_time for r in best.values()]) * 1e3
        p50, p90, p99 = np.percentile(step, [50, 90, 99])
        print(
            f"tol {tol:g}: {step.size} MPC states, step p50 {p50:.3f} p90 {p90:.3f} "
            f"p99 {p99:.3f} ms, solve p50 {np.median(solve):.3f} ms, polished "
            f"{sum(r.polished for r in best.values())}, iterations "
            f"{np.median([r.iterations for r in best.values()]):.0f}, load {os.getloadavg()[0]:.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="cache file written by `ccgmpc build`")
    parser.add_argument("--tols", type=float, nargs="+", default=[1e-7, 1e-6, 1e-5, 1e-4])
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    lib, why = compiled_library()
    if lib is None:
        raise SystemExit(f"the dense solver is not available: {why}")
    sweep(args.file, args.tols, args.samples, args.seed)


if __name__ == "__main__":
    main()
