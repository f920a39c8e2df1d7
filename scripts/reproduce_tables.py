"""Thesis Tables 5.1 and 5.2 beside ours, for configs/thesis_phantom.yaml.

    python scripts/reproduce_tables.py [--repeats 7] [--config configs/thesis_phantom.yaml]

Times are medians of in-process repeats (the thesis' are MATLAB/YALMIP on its
own machine).  Our extra rows: the certified terminal set Ω_40 and the
reduced sequence ccgmpc uses by default.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from ccgmpc.design.invariance import distance_to_finf, rpi_support_excess, terminal_set
from ccgmpc.design.model import build_model
from ccgmpc.design.reachability import nominal_sequence
from ccgmpc.design.spec import load_spec
from ccgmpc.sets import CCG

ROOT = Path(__file__).resolve().parents[1]
THESIS_51 = {"thesis": (39, 3.04e-3), "inner": (36, 2.26e-3), "finf": (30_003, 3.98)}
THESIS_52 = {"thesis": (183, 1.12e-2), "finf": (30_147, 4.27)}


def median_time(fn: Callable[[], CCG], repeats: int) -> tuple[CCG, float]:
    """The result of ``fn`` and the median wall time over ``repeats`` calls."""
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    assert out is not None
    return out, statistics.median(times)


def rpi_verdict(name: str, Z: CCG, A_cl: np.ndarray, D: CCG) -> str:
    """Certified by construction, or refuted by an exact support excess (DESIGN §4a).

    An excess below 10⁻⁹ of h_F is rounding, not a refutation.
    """
    if name == "certified":
        return "yes, by construction"
    excess, _ = rpi_support_excess(Z, A_cl, D)
    if excess > 1e-9:
        return f"no: sticks out {100 * excess:.3g} %"
    return "not refuted, not certified"


def main(
    config: Annotated[Path, typer.Option(help="vehicle spec")] = ROOT
    / "configs"
    / "thesis_phantom.yaml",
    repeats: Annotated[int, typer.Option(min=1, help="repeats per timing (median reported)")] = 7,
) -> None:
    """Print Tables 5.1 and 5.2 with the thesis' numbers beside ours."""
    m = build_model(load_spec(config))
    steps, J = m.N * m.n_horizons - 1, m.N * m.n_horizons
    sets: dict[str, CCG] = {}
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
    for name, label in (
        ("thesis", "F_s"),
        ("inner", "inner RPI"),
        ("finf", "F_∞ (K = 10 000)"),
        ("certified", "Ω_40 certified (ours)"),
    ):
        Z, dt = median_time(lambda n=name: terminal_set(n, m.A_cl, m.P, m.D, steps).set, repeats)
        sets[name] = Z
        ref = THESIS_51.get(name)
        t51.add_row(
            label,
            f"{ref[0]:,}" if ref else "—",
            f"{Z.n_generators:,}",
            f"{ref[1]:.3g} s" if ref else "—",
            f"{dt:.3g} s",
            rpi_verdict(name, Z, m.A_cl, m.D),
        )
    t52 = Table(title="Table 5.2 — region of attraction X_12 (Algorithm 2)")
    for col in (
        "from",
        "generators (thesis)",
        "generators (ours)",
        "time (thesis)",
        "time (ours, median)",
    ):
        t52.add_column(col, justify="right")
    for name, label in (("thesis", "F_s"), ("finf", "F_∞")):
        X12, dt = median_time(
            lambda n=name: nominal_sequence(m.A, m.B, m.X, m.U, sets[n], J)[-1],
            max(1, repeats if name == "thesis" else 3),
        )
        ref = THESIS_52[name]
        t52.add_row(label, f"{ref[0]:,}", f"{X12.n_generators:,}", f"{ref[1]:.3g} s", f"{dt:.3g} s")
    reduced, dt = median_time(
        lambda: nominal_sequence(m.A, m.B, m.X, m.U, sets["thesis"], J, thesis=False)[-1], repeats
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
    gap = distance_to_finf(sets["certified"], sets["finf"])
    fs_gap = distance_to_finf(sets["thesis"], sets["finf"])
    console.print(
        f"max_l h_Ω/h_F∞ − 1 = {gap:.2e} (certified);  "
        f"max_l h_Fs/h_F∞ − 1 = {fs_gap:.2e} (F_s is inside F_∞)"
    )


if __name__ == "__main__":
    typer.run(main)
