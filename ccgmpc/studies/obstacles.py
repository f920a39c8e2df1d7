"""Study 5: obstacles, Algorithm 4 (§5.6, Fig. 5.14–5.17).

The obstacle set 𝕆 is what the state *may* occupy at index k: O_k = X_k ∩ 𝕆,
then O_i = (A O_{i+1} ⊕ B U) ∩ X_i for i < k, the sets above k unchanged
(:func:`~ccgmpc.design.reachability.with_obstacle`).  Each obstacle sequence is
compiled into a problem family and flown from boundary and interior starts
with the thesis' semantics: a run ends infeasible at the first tick whose
index-rule problem is not solved.
"""

from __future__ import annotations

import dataclasses
import statistics
from dataclasses import dataclass, field

import numpy as np

from ccgmpc.data.design import Design
from ccgmpc.design.designer import make_design
from ccgmpc.design.model import Model, build_model
from ccgmpc.design.reachability import with_obstacle
from ccgmpc.design.spec import parse_spec
from ccgmpc.offline.compile import problem_family
from ccgmpc.offline.pipeline import assemble_artifacts
from ccgmpc.plotting import plot_projection
from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG
from ccgmpc.sim.linear import start_state
from ccgmpc.studies.common import DEPTH_TOL, STEPS, THESIS_CFG, interval_bands
from ccgmpc.studies.report import (
    START_COLORS,
    Report,
    colors,
    figure,
    log,
    md_table,
    pct,
    projection_panels,
)


@dataclass(frozen=True)
class Case:
    """One obstacle case: horizon N, obstacle index k and the figure names it fills."""

    label: str
    N: int
    k: int
    fig_sets: str
    fig_runs: str
    thesis_sets: str
    thesis_runs: str


CASES = (
    Case("X_8, N = 4", 4, 8, "fig5_14_obstacle_X8.png", "fig5_15_obstacle_X8_runs.png",
         "5.14", "5.15"),
    Case("X_4, N = 3", 3, 4, "fig5_16_obstacle_X4_N3.png", "fig5_17_obstacle_X4_N3_runs.png",
         "5.16", "5.17"),
)  # fmt: skip
START_KINDS = ("boundary", "interior")


@dataclass(frozen=True)
class StartStats:
    """Outcome of ``runs`` runs from one start kind."""

    runs: int
    feasible: int
    reached: int
    median_failing_tick: float | None
    rescued: int


@dataclass(frozen=True, eq=False)
class CaseResult:
    case: Case
    reach: float
    centre: np.ndarray
    stats: dict[str, StartStats]
    design: Design = field(repr=False)
    sequence: tuple[CCG, ...] = field(repr=False)
    sequence_length: int = 0
    shown_runs: tuple[tuple[str, np.ndarray, int | None], ...] = field(default=(), repr=False)


def obstacle_controller(
    model: Model, design: Design, k: int, obstacle: CCG, spec_text: str
) -> tuple[Controller, tuple[CCG, ...]]:
    """The controller of the obstacle sequence of ``design`` (no LQR handover) and the sequence."""
    seq = with_obstacle(design.sequence, k, obstacle, model.A, model.B, model.U)
    lo, hi = seq[0].interval_hull()
    handover = dataclasses.replace(
        design.handover,
        lqr_allowed=False,
        inner_map=None,
        box_lo=lo,
        box_hi=hi,
        reason="obstacle sequence: no handover",
    )
    d2 = dataclasses.replace(design, sequence=seq, handover=handover)
    problems = problem_family(model, d2)
    return Controller.from_artifacts(assemble_artifacts(model, spec_text, d2, problems, {})), seq


def obstacle_run(
    c: Controller, x0: np.ndarray, steps: int
) -> tuple[np.ndarray, int | None, bool, bool]:
    """Thesis semantics: the run ends infeasible at the first tick whose index-rule problem is
    not solved.  Returns (states, infeasible tick or None, whether the ladder would have
    rescued it, reached X_0)."""
    x = np.asarray(x0, float)
    states = [x]
    for k in range(steps):
        res = c.step(x, k)
        if res.mode != "mpc" or res.index != c.index_for_tick(k):
            return np.array(states), k, res.mode == "mpc", False
        x = c.A @ x + c.B @ res.u
        states.append(x)
    reached = any(c.terminal.membership_depth(s) <= 1 + DEPTH_TOL for s in states[-3:])
    return np.array(states), None, False, reached


def obstacle_box(design: Design, k: int) -> tuple[CCG, float, np.ndarray]:
    """𝕆: half-width 1 m in position, 200 elsewhere; its lower x-face at a quarter of X_k's
    x-reach (centre rounded to 0.05 m), so it bites into X_k from every side in x and y."""
    reach = float(design.sequence[k].interval_hull()[1][0])
    centre = np.zeros(design.sequence[k].dim)
    centre[0] = round((1.0 + 0.25 * reach) / 0.05) * 0.05
    half = np.full(centre.size, 200.0)
    half[:3] = 1.0
    return CCG.box(half, centre), reach, centre


@dataclass(frozen=True, eq=False)
class ObstacleSetup:
    """The thesis-mode design of one case, its obstacle box and the spec text it came from."""

    model: Model
    design: Design
    obstacle: CCG
    reach: float
    centre: np.ndarray
    spec_text: str


def setup_case(case: Case, base_text: str) -> ObstacleSetup:
    """The thesis config with ``controller.N`` set to the case's N, designed in thesis mode."""
    text = base_text.replace("  N: 4\n", f"  N: {case.N}\n")
    if f"N: {case.N}" not in text:
        raise ValueError(f"the thesis config has no line 'N: 4' to set N = {case.N}")
    model = build_model(parse_spec(text, f"thesis_phantom_N{case.N}"))
    design = make_design(model, "thesis")
    obstacle, reach, centre = obstacle_box(design, case.k)
    return ObstacleSetup(model, design, obstacle, reach, centre, text)


def compute_case(case: Case, base_text: str, runs: int, seed: int) -> CaseResult:
    """Compile the obstacle sequence of ``case`` (tens of seconds) and fly ``runs`` runs from
    each start kind."""
    st = setup_case(case, base_text)
    design, reach, centre = st.design, st.reach, st.centre
    c, seq = obstacle_controller(st.model, design, case.k, st.obstacle, st.spec_text)
    rng = np.random.default_rng(seed + 5 + case.N)
    shown: list[tuple[str, np.ndarray, int | None]] = []
    stats = {}
    for kind in START_KINDS:
        n_feas = n_ladder = n_reach = 0
        fail_ticks = []
        for _ in range(runs):
            x0 = start_state(c, kind, rng)  # type: ignore[arg-type]
            states, k_fail, rescued, reached = obstacle_run(c, x0, STEPS)
            if k_fail is None:
                n_feas += 1
                n_reach += reached
            else:
                fail_ticks.append(k_fail)
                n_ladder += rescued
            ok = k_fail is None
            if sum(1 for t in shown if t[0] == kind and (t[2] is None) == ok) < 3:
                shown.append((kind, states, k_fail))
        med = float(statistics.median(fail_ticks)) if fail_ticks else None
        stats[kind] = StartStats(runs, n_feas, n_reach, med, n_ladder)
    return CaseResult(case, reach, centre, stats, design, seq, c.sequence_length, tuple(shown))


def compute(runs: int, seed: int, cases: tuple[Case, ...] = CASES) -> dict[str, CaseResult]:
    """Study 5 on ``configs/thesis_phantom.yaml``, one result per case label."""
    base_text = THESIS_CFG.read_text()
    return {case.label: compute_case(case, base_text, runs, seed) for case in cases}


def render(rep: Report, results: dict[str, CaseResult]) -> None:
    """Fig. 5.14–5.17 mirrors, headline numbers and the Markdown section of study 5."""
    rows, md_figs = [], []
    for res in results.values():
        for kind, s in res.stats.items():
            med = "—" if s.median_failing_tick is None else f"{s.median_failing_tick:g}"
            thesis = (
                "0 % feasible (100 % infeasible in 500)"
                if kind == "boundary"
                else "depends on the start"
            )
            rows.append(
                (
                    res.case.label,
                    kind,
                    s.runs,
                    thesis,
                    pct(s.feasible, s.runs),
                    pct(s.reached, s.runs),
                    med,
                    s.rescued,
                )
            )
            log(
                f"  {res.case.label} {kind}: feasible {s.feasible}/{s.runs}, reached X_0 "
                f"{s.reached}, failing ticks median {med}, ladder would rescue {s.rescued}"
            )
        md_figs.append(rep.fig(_sets_figure(res), res.case.fig_sets))
        md_figs.append(rep.fig(_runs_figure(res), res.case.fig_runs))
    _headline(rep, results)
    rep.add(_section(results, rows, md_figs))


def _headline(rep: Report, results: dict[str, CaseResult]) -> None:
    b8 = results["X_8, N = 4"].stats["boundary"]
    rep.head(
        "§5.6 obstacle at X_8 (N=4): feasible runs from the boundary",
        "0 % (100 % infeasible)",
        pct(b8.feasible, b8.runs),
        "matches"
        if b8.feasible == 0
        else "a few boundary directions keep a feasible route through O_8 (§5)",
    )
    b4 = results["X_4, N = 3"].stats["boundary"]
    tick = "—" if b4.median_failing_tick is None else f"{b4.median_failing_tick:g}"
    rep.head(
        "§5.6 obstacle at X_4 (N=3): feasible runs from the boundary",
        "(orange run fails after 3 states)",
        pct(b4.feasible, b4.runs),
        f"the thesis shows one boundary run; ours that fail do so at tick {tick} "
        "(after three states), as there",
    )


def _section(results: dict[str, CaseResult], rows: list, md_figs: list[str]) -> str:
    b8 = results["X_8, N = 4"].stats["boundary"]
    verdict = (
        "The thesis' boundary result (100 % infeasible) is reproduced: a boundary start of X_12 "
        "needs the full actuation to reach the boundary of X_8, and O_8 cuts most of that "
        "boundary away."
        if b8.feasible == 0
        else f"The thesis saw 100 % infeasible runs from the boundary; we see "
        f"{100 * (1 - b8.feasible / b8.runs):.0f} %. The likely reason is where 𝕆 sits: boundary "
        "points whose reachable part of X_8 overlaps 𝕆 stay feasible."
    )
    where = "; ".join(
        f"{r.case.label}: X_k reaches x = ±{r.reach:.2f} m, 𝕆 centred at x = {r.centre[0]:.2f} m"
        for r in results.values()
    )
    header = (
        "obstacle",
        "start",
        "runs",
        "thesis",
        "feasible runs",
        "feasible and reached X_0",
        "median failing tick",
        "failing ticks a ladder index would solve",
    )
    figs = "\n".join(md_figs)
    return f"""
## 5. Obstacles — Algorithm 4 (§5.6, Fig 5.14–5.17)

Thesis config, thesis mode.  In the thesis' Algorithm 4 the "obstacle" set 𝕆 is what the state
*may* occupy at index k: O_k = X_k ∩ 𝕆, then O_i = (A O_(i+1) ⊕ B U) ∩ X_i for i < k, sets above
k unchanged (`ccgmpc.design.reachability.with_obstacle`).  We use 𝕆 = a box of half-width 1 m in
position and 200 in every other component (so velocity and acceleration are left free), centred
at p = (c_x, 0, 0) with its lower x-face at a quarter of X_k's x-reach ({where}).  For X_8 this
is the centre (1.5, 0, 0): X_8 spans x, y ∈ ±1.94 m, so 𝕆 cuts it down to x ∈ [0.5, 1.94],
|y|, |z| ≤ 1 — it removes everything left of x = 0.5 and trims y and z.  For X_4 (x ∈ ±0.42 m
with N = 3) the same rule keeps x ≥ 0.1 only; a fixed centre (1.5, 0, 0) would miss X_4
entirely (empty intersection).  The N = 3 case rebuilds the model with `controller.N: 3`
(J = 9) through `ccgmpc.design.spec.parse_spec` and puts 𝕆 at X_4.  Each obstacle sequence is
compiled with `ccgmpc.offline.compile.problem_family` on `dataclasses.replace(design,
sequence=…)` and run through `Controller.from_artifacts`.  No disturbance.  A run is *feasible*
if the index-rule problem is solved at every tick (the thesis stops a run at the first
infeasible problem; our ladder, which would try other indices, is not counted as success — its
rescues are listed separately).

{md_table(header, rows)}

{verdict}  Interior starts fail or succeed depending on where they start, as the thesis
describes; most interior starts of X_12 cannot reach O_8 at all, since Algorithm 4 does not
shrink the sets X_9 … X_12 above the obstacle (thesis lines 3–4).

{figs}
"""


def _sets_figure(res: CaseResult) -> object:
    from matplotlib.patches import Rectangle

    k, centre = res.case.k, res.centre
    fig = figure(17, 4.6)
    axes = fig.subplots(1, 4)
    pairs = [
        ((0, 1), ("x [m]", "y [m]")),
        ((0, 2), ("x [m]", "z [m]")),
        ((3, 4), ("vx", "vy")),
        ((6, 7), ("ax", "ay")),
    ]
    filled = [
        (res.design.sequence[k], f"X_{k} (before)", "tab:blue"),
        (res.sequence[k], f"O_{k} = X_{k} ∩ 𝕆 (after)", "tab:red"),
    ]
    for ax, dims in projection_panels(axes, pairs, filled):
        if dims in ((0, 1), (0, 2)):
            corner = (centre[dims[0]] - 1, centre[dims[1]] - 1)
            ax.add_patch(
                Rectangle(corner, 2, 2, fill=False, ls=":", color="k", label="𝕆 (position box)")
            )
            ax.legend(fontsize="x-small")
    fig.suptitle(
        f"Fig {res.case.thesis_sets} mirror: X_{k} before and after the obstacle set 𝕆 "
        f"(N = {res.case.N}, thesis config)"
    )
    return fig


def _runs_figure(res: CaseResult) -> object:
    k, seq, J = res.case.k, res.sequence, res.sequence_length
    fig = figure(17, 5)
    axes = fig.subplots(1, 3)
    shown = sorted({J, k, k // 2, 0}, reverse=True)
    cols = colors("viridis", 0.15, 0.85, len(shown))
    plot_projection(
        axes[0],
        [
            (seq[j], f"O_{j}" if j <= k else f"X_{j}", col)
            for j, col in zip(shown, cols, strict=True)
        ],
        (0, 1),
        n_dirs=90,
        axis_labels=("x [m]", "y [m]"),
    )
    for kind, states, k_fail in res.shown_runs:
        col = START_COLORS[kind]
        axes[0].plot(states[:, 0], states[:, 1], color=col, lw=1)
        axes[0].plot(states[0, 0], states[0, 1], "o", ms=3, color=col)
        if k_fail is not None:
            axes[0].plot(states[-1, 0], states[-1, 1], "s", ms=6, mfc="none", color=col)
    axes[0].set_title(
        "x–y: sequence with the obstacle and runs (□ = run ended infeasible)", fontsize="small"
    )
    lo_b, hi_b = interval_bands(seq, (0, 1))
    ks = np.arange(STEPS + 1)
    idx = [max(J - t, 0) for t in ks]  # thesis mode: at tick t the state is meant to be in O_(J−t)
    for a, d in enumerate((0, 1)):
        ax = axes[a + 1]
        ax.fill_between(
            ks,
            lo_b[idx, a],
            hi_b[idx, a],
            step="mid",
            color="tab:gray",
            alpha=0.3,
            label="interval hull of O_(J−k)",
        )
        for kind, states, k_fail in res.shown_runs:
            col = START_COLORS[kind]
            ax.plot(np.arange(len(states)), states[:, d], color=col, lw=1)
            if k_fail is not None:
                ax.plot(len(states) - 1, states[-1, d], "s", ms=6, mfc="none", color=col)
        ax.axvline(J - k, color="k", ls=":", lw=1, label=f"tick {J - k}: state in O_{k}")
        ax.set_xlabel("tick k")
        ax.set_ylabel(["x [m]", "y [m]"][a])
        ax.grid(True, lw=0.3)
        ax.legend(fontsize="x-small")
    for kind in START_KINDS:
        axes[0].plot([], [], color=START_COLORS[kind], label=f"{kind} start")
    axes[0].legend(fontsize="x-small")
    fig.suptitle(
        f"Fig {res.case.thesis_runs} mirror: obstacle at X_{k}, N = {res.case.N}: sequence O_i "
        "and MPC runs over ticks"
    )
    return fig
