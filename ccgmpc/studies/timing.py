"""Study 6: build (pre-compile) time and per-step / per-trajectory solve times."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ccgmpc.studies.common import DEFAULT_CFG, STEPS, THESIS_CFG
from ccgmpc.studies.report import Report, log, md_table, ms

COLD_BUILDS = (
    ("thesis_phantom/thesis", THESIS_CFG, "thesis"),
    ("phantom4pro/robust", DEFAULT_CFG, "robust"),
)
SOLVE_KEYS = ("thesis_phantom/thesis", "phantom4pro/thesis", "phantom4pro/robust")


@dataclass(frozen=True)
class ColdBuild:
    key: str
    command: str
    wall: float
    stages: dict[str, float]


@dataclass(frozen=True)
class SolveTimes:
    """Pooled solve times of one build's campaigns; per-trajectory sums over undisturbed
    boundary/interior runs (None when there are none)."""

    key: str
    ticks: int
    p50: float | None
    p99: float | None
    per_trajectory: float | None
    to_terminal: float | None


@dataclass(frozen=True)
class TimingResult:
    builds: tuple[ColdBuild, ...]
    solves: tuple[SolveTimes, ...]


def cold_build_time(cfg: Path, mode: str) -> tuple[float, str]:
    """Wall time of ``ccgmpc build CFG --mode MODE --force --no-codegen`` in a fresh cache
    directory (the generated C solvers are an option the thesis had no counterpart of)."""
    tmp = tempfile.mkdtemp(prefix="ccgmpc_repro_build_")
    try:
        exe = shutil.which("ccgmpc") or str(Path(sys.executable).with_name("ccgmpc"))
        cmd = [
            exe,
            "build",
            str(cfg),
            "--mode",
            mode,
            "--cache-dir",
            tmp,
            "--force",
            "--no-codegen",
        ]
        t = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t
        if res.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {res.stderr[-500:]}")
        shown = [Path(c).name if c == exe else c for c in cmd]
        shown[2] = f"configs/{cfg.name}"
        return wall, " ".join(shown).replace(tmp, "<tmp>")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def solve_times(key: str, campaigns: Mapping[str, Any]) -> SolveTimes:
    mine = {name: c for name, c in campaigns.items() if name.startswith(key + "/")}
    recs = [r for c in mine.values() for r in c.records]
    calm = [r for name, c in mine.items() if name.endswith("/none") for r in c.records]
    times = np.array([t for r in recs for t in r.solve_times])
    per_traj = [sum(r.solve_times) for r in calm if r.start != "terminal" and r.solve_times]
    to_reach = [
        sum(r.solve_times[: r.reached_at]) for r in calm if r.reached_at and r.start != "terminal"
    ]
    return SolveTimes(
        key,
        int(times.size),
        float(np.median(times)) if times.size else None,
        float(np.percentile(times, 99)) if times.size else None,
        float(np.median(per_traj)) if per_traj else None,
        float(np.median(to_reach)) if to_reach else None,
    )


def compute(
    campaigns: Mapping[str, Any],
    build_timings: Mapping[str, dict[str, float]],
    cold: Sequence[tuple[str, Path, str]] = COLD_BUILDS,
    solve_keys: Sequence[str] = SOLVE_KEYS,
) -> TimingResult:
    """Cold builds of ``cold`` and the solve times pooled over ``campaigns`` per build key."""
    builds = []
    for key, cfg, mode in cold:
        wall, cmd = cold_build_time(cfg, mode)
        builds.append(ColdBuild(key, cmd, wall, dict(build_timings.get(key, {}))))
    return TimingResult(tuple(builds), tuple(solve_times(k, campaigns) for k in solve_keys))


def render(rep: Report, res: TimingResult) -> None:
    """Headline numbers and the Markdown section of study 6."""
    rows = []
    for b in res.builds:
        stages = ", ".join(f"{k} {v:.2f} s" for k, v in b.stages.items())
        rows.append(
            (b.key, f"`{b.command}`", f"{b.wall:.2f} s", stages, "1.39 s (YALMIP optimizer)")
        )
        log(f"  cold build {b.key}: {b.wall:.2f} s wall ({stages})")
        if b.key == "thesis_phantom/thesis":
            rep.head(
                "Pre-compile (cold build, thesis config)",
                "1.39 s",
                f"{b.wall:.2f} s wall (incl. Python start-up)",
                "includes ~1 s of imports and a cvxpy parity check the thesis did not do",
            )
    trows = []
    for s in res.solves:
        per = "—" if s.per_trajectory is None else f"{s.per_trajectory:.3f} s"
        to_x0 = "—" if s.to_terminal is None else f"{s.to_terminal:.3f} s"
        trows.append((s.key, s.ticks, ms(s.p50), ms(s.p99), per, to_x0))
        if s.key == "thesis_phantom/thesis":
            rep.head(
                "Per-step solve, thesis config (median / p99)", "—", f"{ms(s.p50)} / {ms(s.p99)}"
            )
            rep.head(
                f"One MPC trajectory (sum of {STEPS} step solves, median)",
                "1.41 s",
                per,
                "Clarabel called directly on precompiled conic data, no YALMIP/MOSEK call overhead",
            )
    rep.add(
        f"""
## 6. Timing

**Build (pre-compile).**  Cold build, fresh cache directory, `--force`, no generated C
solvers (`--no-codegen`), wall time of the
subprocess (includes Python start-up and imports, ~1 s).  Stage times are from the in-process
build used by §4.

{md_table(("build", "command", "wall time", "stages (in-process)", "thesis"), rows)}

**Per-step solve time** pooled over the §4 campaigns (solver wall time of each MPC tick,
ladder included; LQR ticks excluded).  *Per trajectory* is the sum of the step solve times of
one run of {STEPS} ticks (median over the undisturbed boundary/interior runs), and *to X_0* the
sum up to the tick that reached X_0.  The thesis' 1.41 s per trajectory is YALMIP+MOSEK
through `optimizer`, whose per-call overhead dominates; ours calls Clarabel directly on
precompiled conic data.

{md_table(("build", "timed ticks", "solve p50", "solve p99", "per trajectory", "to X_0"), trows)}

Timings were taken on a 2-core machine while other jobs ran, with the Monte Carlo using
process workers, so the p99 in particular is inflated by contention.
"""
    )
