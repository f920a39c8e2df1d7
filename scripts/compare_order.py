"""The order cap of the robust sets (``controller.max_generators``): region and tick, side by side.

    python scripts/compare_order.py [--spec configs/phantom4pro-flight.yaml] [--caps 40 50 60]
        [--directions 200] [--states 100] [--passes 3] [--json docs/bench/compare_order.json]

Builds the spec uncapped and with each cap (robust mode, in a temporary cache), then, for
the region of attraction S_J of each build:

* its generators, and the build time;
* the ratio (h_S(l) − lᵀc₀) / (h_S₀(l) − lᵀc₀) of its support function to the uncapped
  S₀'s about S₀'s central point c₀, over ``--directions`` random unit directions l (exact
  support values; min and median);
* ``Controller.step`` at the edge of S_J (support points in ``--states`` random directions,
  pulled towards the set's central point by 1e-9, stepped at k = 0, the cruise tick), every
  build stepped in turn within each pass so that the machine's load is shared: p50, p99,
  and the p50 ratio to the uncapped build.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]


def capped_spec(spec: Path, cap: int | None, folder: Path) -> Path:
    """A copy of ``spec`` with ``controller.max_generators`` = ``cap`` (None: removed)."""
    document = yaml.safe_load(spec.read_text(encoding="utf-8"))
    document["controller"].pop("max_generators", None)
    if cap is not None:
        document["controller"]["max_generators"] = cap
    name = f"{spec.stem}-{'uncapped' if cap is None else f'q{cap}'}"
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    return path


def edge_states(S: object, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Support points of S in ``count`` random directions, pulled in by 1e-9."""
    centre = S.center_point()  # type: ignore[attr-defined]
    out = []
    for d in rng.standard_normal((count, S.dim)):  # type: ignore[attr-defined]
        point = S.support_point(d / np.linalg.norm(d))  # type: ignore[attr-defined]
        out.append(centre + (1 - 1e-9) * (point - centre))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--spec", type=Path, default=ROOT / "configs" / "phantom4pro-flight.yaml")
    parser.add_argument("--caps", type=int, nargs="+", default=[40, 50, 60])
    parser.add_argument("--directions", type=int, default=200)
    parser.add_argument("--states", type=int, default=100)
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    from ccgmpc.offline.pipeline import build
    from ccgmpc.runtime import Controller

    rng = np.random.default_rng(args.seed)
    caps: list[int | None] = [None, *args.caps]
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        controllers, seconds = [], []
        for cap in caps:
            print(f"building {args.spec.name} with max_generators = {cap}", flush=True)
            start = time.perf_counter()
            result = build(capped_spec(args.spec, cap, folder), "robust", folder / "cache")
            seconds.append(time.perf_counter() - start)
            controllers.append(Controller.load(result.path, time_budget=float("inf")))
    J = max(controllers[0].indices)
    L = rng.standard_normal((args.directions, controllers[0].n_x))
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    S0 = controllers[0].sequence[J]
    c0 = S0.center_point()
    h0 = np.asarray(S0.support(L)) - L @ c0
    states = [edge_states(c.sequence[J], args.states, rng) for c in controllers]
    times: list[list[float]] = [[] for _ in controllers]
    for c, xs in zip(controllers, states, strict=True):
        for x in xs:
            c.step(x, k=0)
    for _ in range(args.passes):
        for i, (c, xs) in enumerate(zip(controllers, states, strict=True)):
            for x in xs:
                start = time.perf_counter()
                c.step(x, k=0)
                times[i].append(time.perf_counter() - start)
    base_p50 = float(np.median(times[0]))
    print(f"{'max_generators':>14} {'S_J gens':>8} {'build s':>7} {'support min':>11} "
          f"{'median':>6} {'tick p50 ms':>11} {'p99 ms':>7} {'p50 ratio':>9}")  # fmt: skip
    for cap, c, t, secs in zip(caps, controllers, times, seconds, strict=True):
        S = c.sequence[J]
        ratio = (np.asarray(S.support(L)) - L @ c0) / h0
        row = {
            "max_generators": cap,
            "generators": S.n_generators,
            "build_seconds": secs,
            "support_ratio_min": float(ratio.min()),
            "support_ratio_median": float(np.median(ratio)),
            "tick_p50_ms": 1e3 * float(np.median(t)),
            "tick_p99_ms": 1e3 * float(np.percentile(t, 99)),
            "p50_over_uncapped": float(np.median(t)) / base_p50,
        }
        rows.append(row)
        print(f"{cap!s:>14} {S.n_generators:>8} {secs:>7.1f} {row['support_ratio_min']:>11.3f} "
              f"{row['support_ratio_median']:>6.3f} {row['tick_p50_ms']:>11.2f} "
              f"{row['tick_p99_ms']:>7.2f} {row['p50_over_uncapped']:>9.3f}")  # fmt: skip
    if args.json:
        document = {"spec": str(args.spec), "J": J, "seed": args.seed, "rows": rows}
        args.json.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
