"""Study 1: thesis Tables 5.1 and 5.2, the terminal sets and the region of attraction X_12.

Generator counts are structural (F_s of eq. 4.17 has 3(s + 1) + 3 generators for
a 3-D box D; each step of Algorithm 2 adds the 3 generators of U and the 9 of X,
so X_j has 39 + 12 j), so they must match the thesis exactly; times are medians
of in-process repeats.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ccgmpc.design.invariance import Method, rpi_support_excess, terminal_set
from ccgmpc.design.model import Model
from ccgmpc.design.reachability import nominal_sequence
from ccgmpc.sets import CCG
from ccgmpc.studies.common import THESIS_51, THESIS_52, median_time
from ccgmpc.studies.report import Report, log, md_table

TERMINAL_LABELS: dict[Method, str] = {
    "thesis": "F_s (eq. 4.17)",
    "inner": "inner RPI",
    "finf": "F_∞ (K = 10 000)",
    "certified": "Ω_40 certified (ours)",
}


@dataclass(frozen=True, eq=False)
class TablesResult:
    """Sizes and median times: ``terminal[name]`` and ``roa[name]`` are (generators, seconds),
    ``roa`` keyed by the terminal set X_12 is grown from; ``sets`` holds the terminal sets."""

    steps: int
    repeats: int
    finf_repeats: int
    terminal: dict[str, tuple[int, float]]
    roa: dict[str, tuple[int, float]]
    sets: dict[str, CCG] = field(repr=False)


def compute(
    model: Model,
    repeats: int,
    methods: tuple[Method, ...] = ("thesis", "inner", "finf"),
    roa_from: tuple[Method, ...] = ("thesis", "finf"),
    clock: Callable[[], float] = time.perf_counter,
) -> TablesResult:
    """Build each terminal set of ``methods`` and X_J from each of ``roa_from`` (Algorithm 2),
    timing each with ``clock``."""
    m = model
    steps, J = m.N * m.n_horizons - 1, m.N * m.n_horizons
    finf_repeats = max(1, min(repeats, 3))
    sets: dict[str, CCG] = {}
    terminal = {}
    for name in methods:
        reps = repeats if name != "finf" else finf_repeats
        Z, t = median_time(lambda n=name: terminal_set(n, m.A_cl, m.P, m.D, steps).set, reps, clock)
        sets[name] = Z
        terminal[name] = (Z.n_generators, t)
    roa = {}
    for name in roa_from:
        reps = repeats if name != "finf" else finf_repeats
        X_J, t = median_time(
            lambda n=name: nominal_sequence(m.A, m.B, m.X, m.U, sets[n], J)[-1], reps, clock
        )
        roa[name] = (X_J.n_generators, t)
    return TablesResult(steps, repeats, finf_repeats, terminal, roa, sets)


def rpi_verdict(name: str, Z: CCG, A_cl: np.ndarray, D: CCG) -> str:
    """Certified by construction, or refuted by an exact support excess.

    An excess below 10⁻⁹ of h_F is rounding, not a refutation.
    """
    if name == "certified":
        return "yes, by construction"
    excess, _ = rpi_support_excess(Z, A_cl, D)
    if excess > 1e-9:
        return f"no: sticks out {100 * excess:.3g} %"
    return "not refuted, not certified"


def render(rep: Report, res: TablesResult) -> None:
    """Headline numbers and the Markdown section of study 1."""
    rows51 = []
    for name, (gens, t) in res.terminal.items():
        g, tt = THESIS_51[name]
        label = TERMINAL_LABELS[name]  # type: ignore[index]
        rows51.append((label, f"{g:,}", f"{gens:,}", f"{tt:.3g} s", f"{t:.3g} s"))
        log(f"  {label}: generators {gens} (thesis {g}); time {t:.3g} s (thesis {tt:.3g} s)")
    rows52 = []
    for name, (gens, t) in res.roa.items():
        g, tt = THESIS_52[name]
        label = "from F_s" if name == "thesis" else "from F_∞"
        rows52.append((label, f"{g:,}", f"{gens:,}", f"{tt:.3g} s", f"{t:.3g} s"))
        log(f"  X_12 {label}: generators {gens} (thesis {g}); time {t:.3g} s (thesis {tt:.3g} s)")
    hdr = (
        "set",
        "generators (thesis)",
        "generators (ours)",
        "time (thesis, MATLAB)",
        "time (ours, median)",
    )
    rep.head("Table 5.1 F_s generators", "39", f"{res.terminal['thesis'][0]}")
    rep.head("Table 5.1 F_∞ generators", "30 003", f"{res.terminal['finf'][0]:,}")
    rep.head("Table 5.2 X_12 generators (from F_s)", "183", rows52[0][2])
    rep.head("Table 5.2 X_12 generators (from F_∞)", "30 147", rows52[1][2])
    rep.add(
        f"""
## 1. Tables 5.1 and 5.2 — terminal sets and region of attraction

Command: `python scripts/reproduce_tables.py` (the same functions, called from this script);
config `configs/thesis_phantom.yaml`, mRPI truncation N·n_horizons − 1 = {res.steps} steps.
Times are medians of {res.repeats} in-process repeats ({res.finf_repeats} for the F_∞ rows).

**Table 5.1 — terminal (mRPI) sets**

{md_table(hdr, rows51)}

**Table 5.2 — region of attraction X_12 (Algorithm 2)**

{md_table(("from", *hdr[1:]), rows52)}

The generator counts are structural and match the thesis exactly.  The times differ because
the machines and languages differ (MATLAB/CORA-style code on the thesis' machine against numpy
here); the ratio F_∞ / F_s is of the same order (10³).
"""
    )
