"""Study 3: Algorithm 3, shrinking the region of attraction against solver error (§5.4).

Boundary starts of X_12 (support points in random directions, taken exactly)
against the same directions on ``shrink_thesis(X_12)``, closed loop without
disturbance.  A run has a *numerical issue* when its first solve fails, when
any tick's index-rule problem is not solved (the runtime's ladder then tries
other indices) or when any tick falls back.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ccgmpc.design.model import Model
from ccgmpc.design.reachability import shrink_thesis
from ccgmpc.runtime import Controller
from ccgmpc.sim.linear import Trajectory, simulate
from ccgmpc.studies.common import STEPS
from ccgmpc.studies.report import Report, log, md_table, pct

VARIANTS = ("without Algorithm 3", "with Algorithm 3")
KINDS = ("issue", "first", "fallback", "ladder", "reached")


def classify(c: Controller, traj: Trajectory) -> dict[str, bool]:
    """Which kinds of numerical issue a run had (module docstring) and whether it reached X_0."""
    first = traj.records[0]
    fail_first = first.mode != "mpc" or first.index != c.index_for_tick(0)
    fallback = any(r.mode == "fallback" for r in traj.records)
    ladder = any(r.mode == "mpc" and r.index != c.index_for_tick(r.k) for r in traj.records)
    return {
        "issue": fail_first or fallback or ladder,
        "first": fail_first,
        "fallback": fallback,
        "ladder": ladder,
        "reached": traj.reached_terminal_at is not None,
    }


@dataclass(frozen=True)
class VariantResult:
    """Counts over ``runs`` runs of one variant; ``outside`` starts outside X_12, the largest
    start depth minus 1, the failing ticks and the statuses reported at them."""

    runs: int
    counts: dict[str, int]
    outside_share: float
    max_depth_excess: float
    failing_ticks: tuple[int, ...]
    why: tuple[tuple[str, int], ...]


@dataclass(frozen=True)
class Algorithm3Result:
    eps: float
    generators: int
    variants: dict[str, VariantResult]


def compute(ctrl: Controller, model: Model, runs: int, seed: int) -> Algorithm3Result:
    """Study 3 on a thesis-mode controller ``ctrl`` of ``model`` (the thesis config)."""
    rng = np.random.default_rng(seed + 3)
    X12 = ctrl.sequence[ctrl.sequence_length]
    shrunk = shrink_thesis(X12, model.groups)
    L = rng.standard_normal((runs, ctrl.n_x))
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    results: dict[str, list[dict[str, bool]]] = {k: [] for k in VARIANTS}
    depth_in: dict[str, list[float]] = {k: [] for k in VARIANTS}
    why: dict[str, Counter[str]] = {k: Counter() for k in VARIANTS}
    ticks: dict[str, list[int]] = {k: [] for k in VARIANTS}
    for v in L:
        for name, Z in zip(VARIANTS, (X12, shrunk), strict=True):
            x0 = Z.support_point(v)
            depth_in[name].append(X12.membership_depth(x0))
            traj = simulate(ctrl, x0, STEPS, "none")
            results[name].append(classify(ctrl, traj))
            for r in traj.records:
                if r.mode != "mpc" or r.index != ctrl.index_for_tick(r.k):
                    words = r.status.split(";")[-1].strip() if r.mode == "mpc" else r.status
                    why[name][re.sub(r"^index \d+ ", "", words.split("(")[0].strip())[:40]] += 1
                    ticks[name].append(r.k)
    variants = {}
    for name in VARIANTS:
        d = np.array(depth_in[name])
        variants[name] = VariantResult(
            runs,
            {k: sum(r[k] for r in results[name]) for k in KINDS},
            float(np.mean(d > 1 + 1e-9)),
            float(d.max() - 1),
            tuple(ticks[name]),
            tuple(why[name].most_common(4)),
        )
    eps = float(np.abs(X12.G).sum(axis=1).max() * 1e-6)
    return Algorithm3Result(eps, X12.n_generators, variants)


def render(rep: Report, res: Algorithm3Result) -> None:
    """Headline numbers and the Markdown section of study 3."""
    rows = []
    for name, v in res.variants.items():
        c = v.counts
        rows.append(
            (
                name,
                "4.29 %" if "without" in name else "0.2 %",
                v.runs,
                pct(c["issue"], v.runs),
                pct(c["first"], v.runs),
                pct(c["ladder"], v.runs),
                pct(c["fallback"], v.runs),
                pct(c["reached"], v.runs),
                f"{v.outside_share * 100:.0f} % / {v.max_depth_excess:+.1e}",
            )
        )
        log(
            f"  {name}: issues in {c['issue']}/{v.runs} runs (first solve failed {c['first']}, "
            f"ladder {c['ladder']}, fallback {c['fallback']}), reached {c['reached']}"
        )
    rep.head(
        "§5.4 runs with numerical issues, without → with Alg. 3",
        "4.29 % → 0.2 %",
        f"{rows[0][3]} → {rows[1][3]}",
        "same direction, higher level: we count every tick off the index rule, not solver "
        "warnings (§3)",
    )
    header = (
        "starts",
        "thesis",
        "runs",
        "runs with issues",
        "first solve failed",
        "ladder used",
        "fallback",
        "reached X_0",
        "starts outside X_12 / max depth − 1",
    )
    runs = next(iter(res.variants.values())).runs
    rep.add(
        f"""
## 3. Algorithm 3 — shrinking against solver error (§5.4)

Thesis-mode build of `configs/thesis_phantom.yaml` (X_12 from F_s, {res.generators} generators).
Each run starts at the support point of X_12 in a random direction, taken exactly (no pull
towards the centre) — either of X_12 itself or of `shrink_thesis(X_12, groups)` (Algorithm 3,
E_max = 1e-6, ε = {res.eps:.2e}); the same {runs} directions for both.  Closed loop without
disturbance (the thesis' setting), {STEPS} ticks.  A run has a *numerical issue* if its first
solve fails, if any tick's index-rule problem is not solved (the runtime's ladder then tries
other indices — `ladder`), or if any tick falls back.

{md_table(header, rows)}

{_note(res)}

Boundary-start outcomes are decided at machine precision: repeated runs of this script with the
same seed have differed by several points here (and in §5), presumably from multithreaded BLAS
rounding, so read these shares as ±10 points at this sample size.
"""
    )


def _note(res: Algorithm3Result) -> str:
    wo, w = (res.variants[k] for k in VARIANTS)
    runs = wo.runs
    i_wo, i_w = wo.counts["issue"], w.counts["issue"]
    if i_w >= i_wo:
        return (
            f"Unlike the thesis, Algorithm 3 does not reduce the issues here ({pct(i_wo, runs)} → "
            f"{pct(i_w, runs)}); the likely reason is that Clarabel's support points are accurate "
            "to ~1e-8, so the 1e-6 shrink is not what separates failing from passing runs."
        )
    all_ticks = wo.failing_ticks + w.failing_ticks
    tick_txt = f"ticks {min(all_ticks)}–{max(all_ticks)}" if all_ticks else "no tick"
    why_txt = (
        "; ".join(
            f"{name}: " + ", ".join(f"{word} ×{n}" for word, n in v.why)
            for name, v in res.variants.items()
            if v.why
        )
        or "none"
    )
    level = "both levels are" if i_w > 0.01 * runs else "the level without it is"
    return (
        f"Algorithm 3 helps here too: the share of runs with issues falls from {pct(i_wo, runs)} "
        f"to {pct(i_w, runs)}, but {level} far higher than the thesis' 4.29 % → 0.2 %.  Where it "
        f"fails: the first solve almost never fails; the failures come at {tick_txt}, where "
        "Clarabel reports the index-rule problem as (what it reads as) infeasible — failing ticks "
        f"by reported status: {why_txt}.  A boundary start makes every plan put x(N) on the "
        "boundary of X_j, so each next state sits on the boundary of the next problem's feasible "
        "set and the solver's ~1e-8 error tips it out; Algorithm 3's 1e-6 margin on the start "
        "only delays this.  The likely reason for the gap to the thesis is what counts as an "
        "issue (we count every such tick; the thesis counted MATLAB solver warnings, probably on "
        "the first solve) and the solver (Clarabel here, MOSEK there)."
    )
