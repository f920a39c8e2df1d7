"""Worst-case tick times of ``Controller.step`` for states inside, on the boundary of and
outside the certified region S_J, and the fallback count in each case.

    python scripts/bench_tick_cases.py [SPEC.yaml] [--repeat 3] [--dmax 0.4]
        [--backend auto|ipm|clarabel|generated]

Builds the spec (robust mode, cached under ``cache/``), then steps at k = 0:

* ``inside``:   c₀ + ½(p(l) − c₀) for support points p(l) of S_J in random directions l;
* ``boundary``: c₀ + (1 − 10⁻⁷)(p(l) − c₀) for l = ±e_i and ±e_i ± e_j (one axis);
* ``outside``:  c₀ + 1.05 (p(l) − c₀) (just outside S_J) and c₀ + 10 (p(l) − c₀) (far).

Times are under whatever load the machine has, so each line also gives the ratio
to a baseline measured in the same process: one Clarabel solve of problem J at c₀.
Every MPC step's successors A x + B u + d (d over the vertices of D) are checked
against S_{m−1} with the runtime's membership test.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from itertools import combinations
from pathlib import Path

import numpy as np

from ccgmpc.offline.pipeline import build
from ccgmpc.runtime import Controller
from ccgmpc.sets.zonotope import zonotope_vertices

ROOT = Path(__file__).resolve().parents[1]


def directions(c: Controller, n_random: int, rng: np.random.Generator) -> dict[str, list]:
    E = np.eye(c.n_x)
    axis = [s * E[i] for i in range(c.n_x) for s in (1.0, -1.0)]
    if all(g in c.groups for g in ("position", "velocity", "acceleration")):
        chains = zip(*(c.groups[g] for g in ("position", "velocity", "acceleration")), strict=True)
        for chain in chains:
            for i, j in combinations(chain, 2):
                axis += [a * E[i] + b * E[j] for a in (1.0, -1.0) for b in (1.0, -1.0)]
    return {"axis": axis, "random": list(rng.standard_normal((n_random, c.n_x)))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="?", default=str(ROOT / "configs" / "phantom4pro.yaml"))
    ap.add_argument("--repeat", type=int, default=3, help="steps per state (max is kept)")
    ap.add_argument("--dmax", type=float, default=None, help="override disturbance.Dmax")
    ap.add_argument("--random", type=int, default=30, help="random directions")
    ap.add_argument(
        "--backend",
        default="auto",
        choices=("auto", "ipm", "clarabel", "generated"),
        help="solver the controller loads (default auto, as shipped)",
    )
    args = ap.parse_args(argv)
    spec = Path(args.spec)
    if args.dmax is not None:
        text = spec.read_text()
        lines = [
            f"  Dmax: {args.dmax}" if ln.strip().startswith("Dmax:") else ln
            for ln in text.splitlines()
        ]
        spec = Path(tempfile.mkdtemp()) / spec.name
        spec.write_text("\n".join(lines) + "\n")
    c = Controller.load(build(spec, "robust", ROOT / "cache").path, solver=args.backend)
    J = c.sequence_length
    S = c.sequence[J]
    centre = S.center_point()
    rng = np.random.default_rng(0)
    dirs = directions(c, args.random, rng)
    Dv = zonotope_vertices(c.D)

    from ccgmpc.runtime.backends import backend_factory

    reference = backend_factory("clarabel")(c.problems[J])
    b = c.problems[J].b(centre)
    base = []
    for _ in range(20):
        t = time.perf_counter()
        reference.solve(b)
        base.append(time.perf_counter() - t)
    baseline = float(np.median(base))
    print(f"{c.name}: baseline one Clarabel solve of problem {J} at c0 = {baseline * 1e3:.3f} ms")

    cases = {
        "inside": [(0.5, d) for d in dirs["random"]],
        "boundary": [(1 - 1e-7, d) for d in dirs["axis"]],
        "outside 5%": [(1.05, d) for d in dirs["random"]],
        "outside 10x": [(10.0, d) for d in dirs["random"]],
    }
    for name, items in cases.items():
        times, misses, fallbacks, bad_successors = [], [], 0, 0
        for factor, direction in items:
            x = centre + factor * (S.support_point(direction) - centre)
            worst = 0.0
            for _ in range(args.repeat):
                res = c.step(x, 0)
                worst = max(worst, res.step_time)
            times.append(worst)
            fallbacks += res.mode == "fallback"
            if res.mode == "mpc":
                misses.append(res.successor_miss)
                nominal = c.A @ x + c.B @ res.u
                bad_successors += not all(c.in_region(nominal + d, res.index - 1) for d in Dv)
        t = np.array(times)
        miss = f"max {max(misses):.1e} median {np.median(misses):.1e}" if misses else "-"
        print(
            f"  {name:12s} n={t.size:3d}  median {np.median(t) * 1e3:7.3f} ms  "
            f"max {t.max() * 1e3:7.3f} ms  (max/baseline {t.max() / baseline:6.1f})  "
            f"fallbacks {fallbacks}  successors outside S_(m-1) {bad_successors}  "
            f"certified successor miss {miss}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
