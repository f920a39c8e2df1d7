"""Reproduce the numerical results of the thesis' chapter 5 with ccgmpc, side by side.

    python scripts/reproduce_thesis.py [--runs 40] [--seed 0] [--out docs] [--workers 2]

Six studies, each printing our number next to the thesis' one:

1. Tables 5.1 and 5.2 (terminal sets, region of attraction; median times).
2. Conservatism of the CZ region of attraction against the CCG one (§5.3, Fig 5.7/5.8).
3. Algorithm 3, shrinking the region against solver error (§5.4).
4. The MPC regulator in closed loop (§5.5, Fig 5.11–5.13).
5. Obstacles, Algorithm 4 (§5.6, Fig 5.14–5.17).
6. Timing: build (pre-compile) and per-step / per-trajectory solve times.

It writes ``<out>/thesis-reproduction.md`` and ``<out>/figures/*.png``.  ``--runs`` is
the number of closed-loop runs per Monte Carlo cell (the thesis used 500); the
disturbance-free cells, which are cheap, use twice as many.  See
docs/thesis-reproduction.md for the wall time of the last full run.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ccgmpc.studies import algorithm3, conservatism, obstacles, regulator, tables, timing
from ccgmpc.studies.common import CONFIGS, DEFAULT_CFG, THESIS_CFG
from ccgmpc.studies.report import Report, log, md_table

BUILDS = (
    ("thesis_phantom/thesis", THESIS_CFG, "thesis"),
    ("phantom4pro/thesis", DEFAULT_CFG, "thesis"),
    ("phantom4pro/robust", DEFAULT_CFG, "robust"),
)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="reproduce_thesis.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--runs", type=int, default=40, help="closed-loop runs per Monte Carlo cell (thesis: 500)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--out",
        type=Path,
        default=CONFIGS.parent / "docs",
        help="output directory (markdown + figures/)",
    )
    ap.add_argument("--workers", type=int, default=2, help="Monte Carlo process workers")
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats for Tables 5.1/5.2")
    ap.add_argument(
        "--toy-samples", type=int, default=2000, help="accepted uniform samples, 2-D toy"
    )
    ap.add_argument(
        "--quad-samples", type=int, default=300, help="samples per method, quadrotor conservatism"
    )
    ap.add_argument("--only", type=str, default="123456", help="studies to run, e.g. 25")
    return ap


def _timed(rep: Report, study: str, fn: Any, *args: Any) -> Any:
    start = time.perf_counter()
    out = fn(*args)
    rep.wall[study] = rep.wall.get(study, 0.0) + time.perf_counter() - start
    return out


def run(args: argparse.Namespace, rep: Report, cache: Path) -> None:
    """The studies of ``args.only`` in order, each computed and then rendered into ``rep``."""
    from ccgmpc.design.model import build_model
    from ccgmpc.design.spec import load_spec
    from ccgmpc.offline.pipeline import build
    from ccgmpc.runtime import Controller

    only = args.only
    if "1" in only:
        log("\n[1] Tables 5.1 and 5.2")
        model = build_model(load_spec(THESIS_CFG))
        _timed(rep, "1", lambda: tables.render(rep, tables.compute(model, args.repeats)))
    if "2" in only:
        log("\n[2] Conservatism of CZ vs CCG (§5.3)")
        res2 = _timed(
            rep, "2", conservatism.compute, args.seed, args.toy_samples, args.quad_samples
        )
        _timed(rep, "2", conservatism.render, rep, res2)
    builds: dict[str, Any] = {}
    if any(s in only for s in "346"):
        log("\nbuilding cache files")
        for key, cfg, mode in BUILDS:
            builds[key] = build(cfg, mode, cache, force=True)
            log(f"  {key}: {builds[key].path.name} in {sum(builds[key].timings.values()):.2f} s")
    if "3" in only:
        log(f"\n[3] Algorithm 3 (§5.4): {2 * args.runs} boundary starts per variant")
        ctrl = Controller.load(builds["thesis_phantom/thesis"].path)
        model = build_model(load_spec(THESIS_CFG))
        res3 = _timed(rep, "3", algorithm3.compute, ctrl, model, 2 * args.runs, args.seed)
        _timed(rep, "3", algorithm3.render, rep, res3)
    campaigns: dict[str, Any] = {}
    if "4" in only or "6" in only:
        log(f"\n[4] MPC regulator (§5.5): {args.runs} runs per disturbed cell")
        paths = {k: b.path for k, b in builds.items()}
        res4 = _timed(rep, "4", regulator.compute, paths, args.runs, args.seed, args.workers)
        _timed(rep, "4", regulator.render, rep, res4)
        campaigns = res4.campaigns
    if "5" in only:
        log(f"\n[5] Obstacles, Algorithm 4 (§5.6): {args.runs} runs per start class and case")
        res5 = _timed(rep, "5", obstacles.compute, args.runs, args.seed)
        _timed(rep, "5", obstacles.render, rep, res5)
    if "6" in only:
        log("\n[6] Timing")
        stage_times = {k: b.timings for k, b in builds.items()}
        res6 = _timed(rep, "6", timing.compute, campaigns, stage_times)
        _timed(rep, "6", timing.render, rep, res6)


def main(argv: Sequence[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    ap = parser()
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be positive")
    t_all = time.perf_counter()
    rep = Report(args.out)
    cmd = "python scripts/reproduce_thesis.py " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    cache = Path(tempfile.mkdtemp(prefix="ccgmpc_repro_cache_"))
    try:
        run(args, rep, cache)
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    total = time.perf_counter() - t_all
    write_markdown(rep, cmd, total, args)
    log(f"\nwrote {args.out / 'thesis-reproduction.md'} in {total / 60:.1f} min")
    return 0


def write_markdown(rep: Report, cmd: str, total: float, args: argparse.Namespace) -> None:
    head = md_table(("quantity", "thesis", "ours", "note"), rep.headline)
    walls = ", ".join(f"§{k}: {v:.0f} s" for k, v in rep.wall.items())
    text = f"""# Thesis reproduction (chapter 5)

Generated by

```
{cmd.strip()}
```

on {dt.datetime.now().strftime("%Y-%m-%d %H:%M")}, machine: {os.cpu_count()} cores
({platform.machine()}, Python {platform.python_version()}), possibly shared with other jobs.
Wall time {total / 60:.1f} min ({walls}).  Defaults: {args.runs} runs per disturbed Monte Carlo
cell, {2 * args.runs} per undisturbed cell (the thesis used 500; pass `--runs 500` to match),
seed {args.seed}.  Thesis: *Stability Guarantees for Model Predictive Controllers*, chapter 5.
This file is generated; do not edit it.

## Headline numbers

{head}

""" + "\n".join(rep.sections)
    (rep.out / "thesis-reproduction.md").write_text(text)
