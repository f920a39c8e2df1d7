"""Step many certified states, down to 1e-9 from their region's boundary, and count what flies.

Usage::

    python scripts/stress_ticks.py cache/phantom4pro-<hash>.h5 [--per-index 60] [--seed 11]
        [--backend auto|ipm|clarabel|generated]

For every problem index m of a robust build, states of S_m are stepped at k = J − m
(the tick whose first choice is m) with no time budget: ``--per-index`` boundary and
as many interior samples (:func:`ccgmpc.sim.linear.start_state`), and 20 support
points each pulled towards the centre by 1e-5, 1e-7 and 1e-9 (relative).  Every one of
them is certified (it lies in S_m), so none may fall back.  Printed per kind of
state: how many were stepped, how many fell back (each also on its own line, with
Clarabel's answer on the same state), how many MPC answers the polish certified,
and the p99 and max tick.  Sampling backs up the certificate here; it does not
replace it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from ccgmpc.runtime import Controller
from ccgmpc.sim.linear import start_state

PULLS = (1e-5, 1e-7, 1e-9)


def states_of(c: Controller, m: int, per_index: int, rng: np.random.Generator) -> list:
    """(kind, state) pairs of S_m (module docstring)."""
    out = [(f"sampled {kind}", start_state(c, kind, rng, index=m))
           for kind in ("boundary", "interior") for _ in range(per_index)]  # fmt: skip
    S = c.sequence[m]
    centre = S.center_point()
    for pull in PULLS:
        for d in rng.normal(size=(20, S.dim)):
            out.append(
                (f"pulled in by {pull:g}", centre + (1 - pull) * (S.support_point(d) - centre))
            )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="cache file of a robust build")
    parser.add_argument("--per-index", type=int, default=60)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument(
        "--backend", default="auto", choices=("auto", "ipm", "clarabel", "generated")
    )
    args = parser.parse_args()
    c = Controller.load(args.file, solver=args.backend, time_budget=np.inf)
    if c.mode != "robust":
        raise SystemExit(f"{args.file}: a robust build is needed (this one is {c.mode})")
    reference = Controller.load(args.file, solver="clarabel", time_budget=np.inf)
    rng = np.random.default_rng(args.seed)
    J = c.sequence_length
    tally: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    times: dict[str, list[float]] = defaultdict(list)
    for m in range(1, J + 1):
        for kind, x in states_of(c, m, args.per_index, rng):
            r = c.step(x, J - m)
            t = tally[kind]
            t["stepped"] += 1
            t["mpc"] += r.mode == "mpc"
            t["polished"] += r.mode == "mpc" and bool(r.polished)
            times[kind].append(r.step_time * 1e3)
            if r.mode == "fallback":
                t["fallback"] += 1
                print(f"FALLBACK index {m} ({kind}): {r.status[:160]} | Clarabel: "
                      f"{reference.step(x, J - m).mode}")  # fmt: skip
    print(f"{c!r}, backend {c.backend_note}")
    for kind, t in tally.items():
        v = np.asarray(times[kind])
        print(
            f"{kind:22s} stepped {t['stepped']:4d}  fallbacks {t['fallback']}  polished "
            f"{t['polished']}/{t['mpc']}  p99 {np.percentile(v, 99):.2f} ms  max {v.max():.2f} ms"
        )


if __name__ == "__main__":
    main()
