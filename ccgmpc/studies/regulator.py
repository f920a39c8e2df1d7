"""Study 4: the MPC regulator in closed loop (§5.5, Fig. 5.11–5.13).

Monte Carlo campaigns over cache files: the default config (Dmax 0.2) built in
thesis mode and in robust mode, and the thesis config (Dmax 1) in thesis mode;
boundary, interior and terminal starts; no, random and worst-case disturbance.
Undisturbed cells get twice the runs (they are cheap).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ccgmpc.plotting import plot_projection, plot_trajectories
from ccgmpc.runtime import Controller
from ccgmpc.sim.linear import Trajectory, simulate, start_state
from ccgmpc.studies.common import STEPS, interval_bands
from ccgmpc.studies.report import START_COLORS, Report, colors, figure, log, md_table, ms, pct

STARTS = ("boundary", "interior", "terminal")
BUILD_DISTURBANCES = {
    "phantom4pro/thesis": ("none", "random", "worst"),
    "phantom4pro/robust": ("none", "random", "worst"),
    "thesis_phantom/thesis": ("none", "random"),
}
"""Build key (config/mode) → the disturbance laws its cells run."""
FIGURE_CASES = (
    ("thesis_phantom/thesis", "none", "thesis config (Dmax 1), thesis mode, d = 0"),
    ("phantom4pro/thesis", "random", "Dmax 0.2, thesis-mode (nominal) build, random d"),
    ("phantom4pro/robust", "random", "Dmax 0.2, robust build, random d"),
)


@dataclass(frozen=True, eq=False)
class RegulatorResult:
    """``campaigns["<config>/<mode>/<start>/<disturbance>"]`` and, per figure case, sampled
    trajectories (start kind, trajectory) with the controller that flew them."""

    campaigns: dict[str, Any]
    figure_cases: tuple[tuple[str, str, str], ...]
    trajectories: dict[str, list[tuple[str, Trajectory]]] = field(repr=False)
    controllers: dict[str, Controller] = field(repr=False)


def run_cell(path: Path, runs: int, seed: int, start: str, dist: str, workers: int) -> Any:
    from ccgmpc.sim.montecarlo import run_campaign

    return run_campaign(
        path, runs=runs, seed=seed, start=start, disturbance=dist, steps=STEPS, workers=workers
    )  # type: ignore[arg-type]


def sample_trajectories(
    c: Controller, dist: str, per_kind: int, seed: int
) -> list[tuple[str, Trajectory]]:
    """``per_kind`` runs from each start kind, for the figures."""
    rng = np.random.default_rng(seed)
    out = []
    for kind in STARTS[::-1]:
        for _ in range(per_kind):
            x0 = start_state(c, kind, rng)  # type: ignore[arg-type]
            out.append((kind, simulate(c, x0, STEPS, dist, rng)))  # type: ignore[arg-type]
    return out


def compute(
    paths: Mapping[str, Path],
    runs: int,
    seed: int,
    workers: int,
    disturbances: Mapping[str, Sequence[str]] = BUILD_DISTURBANCES,
    figure_cases: Sequence[tuple[str, str, str]] = FIGURE_CASES,
    per_kind: int = 2,
) -> RegulatorResult:
    """Every cell of ``disturbances`` over ``STARTS``, then the figure trajectories."""
    campaigns = {}
    for key, dists in disturbances.items():
        for start in STARTS:
            for dist in dists:
                n = 2 * runs if dist == "none" else runs
                ts = time.perf_counter()
                camp = run_cell(paths[key], n, seed, start, dist, workers)
                campaigns[f"{key}/{start}/{dist}"] = camp
                s = camp.summary
                log(
                    f"  {key:24s} {start:9s} {dist:6s}: reached {s.reached}/{s.runs}, "
                    f"violating {s.runs_violating}, fallback runs {s.runs_fallback}, "
                    f"first choice missed in {s.runs_first_choice_missed} runs "
                    f"({time.perf_counter() - ts:.1f} s)"
                )
    controllers = {key: Controller.load(paths[key]) for key, _, _ in figure_cases}
    trajectories = {
        key: sample_trajectories(controllers[key], dist, per_kind, seed + 11)
        for key, dist, _ in figure_cases
    }
    return RegulatorResult(campaigns, tuple(figure_cases), trajectories, controllers)


def seq_label(c: Controller, j: int) -> str:
    return f"S_{j}" if c.mode == "robust" else f"X_{j}"


def render(rep: Report, res: RegulatorResult) -> None:
    """Headline numbers, Fig. 5.11/5.12 mirrors and the Markdown section of study 4."""
    rows = []
    for key, camp in res.campaigns.items():
        config, mode, start, dist = key.split("/")
        s = camp.summary
        rows.append(
            (
                config,
                mode,
                start,
                dist,
                s.runs,
                pct(s.reached, s.runs),
                f"{s.runs_violating} ({s.violations})",
                f"{s.runs_fallback} ({s.fallback_ticks})",
                f"{s.runs_first_choice_missed}",
                "—" if s.ticks_to_reach_median is None else f"{s.ticks_to_reach_median:g}",
                ms(s.solve_time_p50),
                ms(s.solve_time_p99),
            )
        )
    _headline(rep, res)
    f511 = rep.fig(_xy_figure(res), "fig5_11_regulator_xy.png")
    f512 = rep.fig(_ticks_figure(res), "fig5_12_regulator_ticks.png")
    hdr = (
        "config",
        "build",
        "start",
        "d",
        "runs",
        "reached X_0",
        "violating runs (ticks)",
        "fallback runs (ticks)",
        "runs off the index rule",
        "median ticks to X_0",
        "solve p50",
        "solve p99",
    )
    rep.add(
        f"""
## 4. MPC regulator (§5.5)

`ccgmpc.sim.montecarlo.run_campaign` over cache files built by `ccgmpc.offline.pipeline.build`:
the default config `configs/phantom4pro.yaml` (Dmax 0.2) with the thesis-mode (nominal,
Algorithm 2 from F_s) build and with the robust build (certified RPI terminal set, robust
backward sets), and the thesis config `configs/thesis_phantom.yaml` (Dmax 1, thesis mode).
Starts: `boundary` (support point of X_J in a random direction, pulled 1e-6 towards the
centre), `interior` (`CCG.sample`), `terminal` (a point of X_0).  Disturbance: `none`,
`random` (uniform in D), `worst` (the vertex of D deepest outside the set the guarantee
names).  {STEPS} ticks per run.  *Violating*: a tick with x ∉ X or u ∉ U.  *Off the index
rule*: a tick whose first-choice problem was not solved (the ladder recovered it or the
fallback acted).

{md_table(hdr, rows)}

The thesis' claim — 100 % of starts inside the region of attraction reach the terminal set —
is reproduced in its own setting (thesis config, no disturbance).  With a disturbance the
thesis-mode sets lose that guarantee (docs/design.md, "Thesis deviations"), which is what the
`random`/`worst` rows of the thesis-mode builds measure; the robust build keeps it.  In thesis
mode there is no LQR handover (F_s is not RPI and K·F_s ⊄ U), so MPC stays in control on X_0.

{f511}

{f512}
"""
    )


def _headline(rep: Report, res: RegulatorResult) -> None:
    def cells(key: str, dists: Sequence[str]) -> list[Any]:
        return [
            res.campaigns[f"{key}/{s}/{d}"].summary
            for s in STARTS
            for d in dists
            if f"{key}/{s}/{d}" in res.campaigns
        ]

    th = cells("thesis_phantom/thesis", ("none",))
    rb = cells("phantom4pro/robust", ("none", "random", "worst"))
    nom = cells("phantom4pro/thesis", ("random", "worst"))
    rep.head(
        "§5.5 reached X_0, thesis config, no disturbance",
        "100 %",
        pct(sum(x.reached for x in th), sum(x.runs for x in th)),
    )
    rep.head(
        "§5.5 reached X_0, Dmax 0.2, robust build, all disturbances",
        "— (not in thesis)",
        pct(sum(x.reached for x in rb), sum(x.runs for x in rb))
        + f", {sum(x.runs_violating for x in rb)} violating runs",
    )
    rep.head(
        "§5.5 reached X_0, Dmax 0.2, thesis-mode build, random/worst d",
        "— (thesis applies no d)",
        pct(sum(x.reached for x in nom), sum(x.runs for x in nom)),
    )


def _xy_figure(res: RegulatorResult) -> object:
    fig = figure(16, 5.4)
    axes = fig.subplots(1, len(res.figure_cases), squeeze=False)[0]
    for ax, (key, _dist, title) in zip(axes, res.figure_cases, strict=True):
        _xy_panel(ax, res.controllers[key], res.trajectories[key], title)
    fig.suptitle(
        "Fig 5.11 / 5.13 mirror: sequence sets X_(iN) (S_(iN) robust) projected on x–y, with MPC "
        "trajectories (terminal: blue, interior: yellow, boundary: orange)"
    )
    return fig


def _xy_panel(ax: Any, c: Controller, trajs: list[tuple[str, Trajectory]], title: str) -> None:
    shown = list(range(c.sequence_length, -1, -c.N))
    cols = colors("viridis", 0.15, 0.85, len(shown))
    plot_projection(
        ax,
        [(c.sequence[j], seq_label(c, j), col) for j, col in zip(shown, cols, strict=True)],
        (0, 1),
        n_dirs=120,
        axis_labels=("x [m]", "y [m]"),
    )
    seen = set()
    for kind, tr in trajs:
        plot_trajectories(
            ax,
            tr.states,
            (0, 1),
            label=None if kind in seen else f"{kind} start",
            color=START_COLORS[kind],
            axis_labels=("x [m]", "y [m]"),
        )
        seen.add(kind)
    ax.legend(fontsize="x-small", loc="upper right")
    ax.set_title(title, fontsize="medium")


def _ticks_figure(res: RegulatorResult) -> object:
    fig = figure(15, 10)
    axes = fig.subplots(len(res.figure_cases), 3, sharex=True, squeeze=False)
    for row, (key, _dist, title) in zip(axes, res.figure_cases, strict=True):
        _ticks_row(row, res.controllers[key], res.trajectories[key], title)
    fig.suptitle(
        "Fig 5.12 mirror: position components over ticks; grey band = interval hull of the set "
        "X_(J−k) the state is meant to be in at tick k"
    )
    return fig


def _ticks_row(
    axes: Sequence[Any],
    c: Controller,
    trajs: list[tuple[str, Trajectory]],
    title: str,
    dims: Sequence[int] = (0, 1, 2),
) -> None:
    J = c.sequence_length
    lo_u, hi_u = interval_bands([c.sequence[j] for j in range(J + 1)], dims)
    idx = [max(J - k, 0) for k in range(STEPS + 1)]
    lo, hi = lo_u[idx], hi_u[idx]
    ks = np.arange(STEPS + 1)
    for a, (ax, d) in enumerate(zip(axes, dims, strict=True)):
        ax.fill_between(
            ks,
            lo[:, a],
            hi[:, a],
            step="mid",
            color="tab:gray",
            alpha=0.25,
            label=f"interval hull of {seq_label(c, 0)[0]}_(J−k)",
        )
        seen = set()
        for kind, tr in trajs:
            ax.plot(
                ks,
                tr.states[:, d],
                color=START_COLORS[kind],
                lw=1,
                label=None if kind in seen else f"{kind} start",
            )
            seen.add(kind)
        ax.set_xlabel("tick k")
        ax.set_ylabel(c.state_labels[d])
        ax.grid(True, lw=0.3)
        if a == 0:
            ax.set_title(title, fontsize="medium", loc="left")
            ax.legend(fontsize="x-small")
