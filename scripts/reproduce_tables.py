"""Thesis Tables 5.1 and 5.2 beside ours, for configs/thesis_phantom.yaml.

    python scripts/reproduce_tables.py [--repeats 7] [--config configs/thesis_phantom.yaml]

Times are medians of in-process repeats (the thesis' are MATLAB/YALMIP on its
own machine).  Our extra rows: the certified terminal set Ω_40 and the
reduced sequence ccgmpc uses by default.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from ccgmpc.design.invariance import distance_to_finf
from ccgmpc.design.model import build_model
from ccgmpc.design.reachability import nominal_sequence
from ccgmpc.design.spec import load_spec
from ccgmpc.studies.common import THESIS_51, THESIS_52, THESIS_CFG, median_time
from ccgmpc.studies.tables import TERMINAL_LABELS, compute, rpi_verdict


def main(
    config: Annotated[Path, typer.Option(help="vehicle spec")] = THESIS_CFG,
    repeats: Annotated[int, typer.Option(min=1, help="repeats per timing (median reported)")] = 7,
    cpu: Annotated[
        bool, typer.Option("--cpu", help="Time with this process' CPU time instead of wall time.")
    ] = False,
) -> None:
    """Print Tables 5.1 and 5.2 with the thesis' numbers beside ours."""
    m = build_model(load_spec(config))
    clock = time.process_time if cpu else time.perf_counter
    res = compute(m, repeats, methods=("thesis", "inner", "finf", "certified"), clock=clock)
    t51 = Table(title="Table 5.1 — terminal (mRPI) sets")
    for col in (
        "set",
        "generators (thesis)",
        "generators (ours)",
        "time (thesis)",
        "time (ours, median)",
        "A_cl F ⊕ D ⊆ F ?",
    ):
        t51.add_column(col, justify="right")
    for name, (gens, t) in res.terminal.items():
        ref = THESIS_51.get(name)
        t51.add_row(
            TERMINAL_LABELS[name],  # type: ignore[index]
            f"{ref[0]:,}" if ref else "—",
            f"{gens:,}",
            f"{ref[1]:.3g} s" if ref else "—",
            f"{t:.3g} s",
            rpi_verdict(name, res.sets[name], m.A_cl, m.D),
        )
    t52 = Table(title="Table 5.2 — region of attraction X_12 (Algorithm 2)")
    for col in ("from", "generators (thesis)", "generators (ours)", "time (thesis)", "time (ours)"):
        t52.add_column(col, justify="right")
    for name, (gens, t) in res.roa.items():
        ref = THESIS_52[name]
        label = "F_s" if name == "thesis" else "F_∞"
        t52.add_row(label, f"{ref[0]:,}", f"{gens:,}", f"{ref[1]:.3g} s", f"{t:.3g} s")
    J = m.N * m.n_horizons
    reduced, dt = median_time(
        lambda: nominal_sequence(m.A, m.B, m.X, m.U, res.sets["thesis"], J, thesis=False)[-1],
        repeats,
        clock,
    )
    t52.add_row(
        "F_s, reduced (ours)",
        "—",
        f"{reduced.n_generators:,} (+{reduced.n_constraints} rows)",
        "—",
        f"{dt:.3g} s",
    )
    console = Console(width=140)
    console.print(t51)
    console.print(t52)
    gap = distance_to_finf(res.sets["certified"], res.sets["finf"])
    fs_gap = distance_to_finf(res.sets["thesis"], res.sets["finf"])
    console.print(
        f"max_l h_Ω/h_F∞ − 1 = {gap:.2e} (certified);  "
        f"max_l h_Fs/h_F∞ − 1 = {fs_gap:.2e} (F_s is inside F_∞)"
    )


if __name__ == "__main__":
    typer.run(main)
