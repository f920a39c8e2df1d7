"""The default backend against Clarabel on every bundled config and mode, state by state.

Usage::

    python scripts/compare_backends.py [--samples 120] [--seed 1]

Builds every ``configs/*.yaml`` in both modes (into a temporary cache; a mode the build
refuses is reported in one line with the build's reason), loads each build twice — as shipped
(``solver="auto"``) and with ``solver="clarabel"`` — and steps the states of
:func:`bench_step.sample_states` with both.  Printed per build: the backend auto chose,
the modes of its steps, how many MPC steps were polished, steps where only the default
backend fell back, and the largest |Δu(0)| where both answers are polished KKT points of
the same problem (both exact, so they must agree to the polish's accuracy, ~1e-8).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
from bench_step import sample_states

from ccgmpc.design.spec import SpecError
from ccgmpc.offline.pipeline import build
from ccgmpc.runtime import Controller

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def compare(path: Path, samples: int, seed: int) -> str:
    """One line for one built cache file (module docstring)."""
    shipped, clarabel = Controller.load(path), Controller.load(path, solver="clarabel")
    states = sample_states(clarabel, samples, np.random.default_rng(seed))
    modes: Counter[str] = Counter()
    du, polished, mpc, extra_fallbacks = [], 0, 0, 0
    for _, k, x in states:
        a, b = shipped.step(x, k), clarabel.step(x, k)
        modes[a.mode] += 1
        extra_fallbacks += a.mode == "fallback" and b.mode != "fallback"
        mpc += a.mode == "mpc"
        polished += a.mode == "mpc" and a.polished
        if a.mode == b.mode == "mpc" and a.polished and b.polished and a.index == b.index:
            du.append(float(np.abs(a.u - b.u).max()))
    worst = f"{max(du):.1e}" if du else "n/a"
    return (
        f"{shipped.solver}: steps {dict(modes)}, polished {polished}/{mpc}, fallbacks only "
        f"with {shipped.solver} {extra_fallbacks}, max |Δu(0)| {worst} over {len(du)} states"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=120)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="ccgmpc-compare-") as tmp:
        for spec in sorted(CONFIGS.glob("*.yaml")):
            for mode in ("robust", "thesis"):
                try:
                    path = build(spec, mode, Path(tmp)).path  # type: ignore[arg-type]
                except (SpecError, ValueError) as err:
                    print(f"{spec.name} {mode}: not built ({' '.join(str(err).split())[:200]})")
                    continue
                print(f"{spec.name} {mode}: {compare(path, args.samples, args.seed)}", flush=True)


if __name__ == "__main__":
    main()
