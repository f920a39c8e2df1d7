"""Region of attraction and set sizes of the candidate designs, side by side.

    python scripts/compare_designs.py [--config configs/phantom4pro.yaml]

Rows: the thesis' nominal sets (Algorithm 2 from F_s, no guarantee under
disturbance), and the robust backward sets from certified terminal sets of
several sizes (k = number of disturbance terms in Ω_k; "auto" is the default
of ``ccgmpc build``).  Extents are exact support values of X_J along the axes.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from ccgmpc.data.design import Design
from ccgmpc.design.designer import make_design
from ccgmpc.design.model import build_model
from ccgmpc.design.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]


def row(label: str, design: Design, seconds: float, labels: tuple[str, ...]) -> list[str]:
    """Table cells: guarantee, terminal size, X_J size, X_J half-extents."""
    X_J = design.sequence[-1]
    hi = np.asarray(X_J.support(np.eye(X_J.dim)[: len(labels)]))
    extents = ", ".join(f"{name} {h:.2f}" for name, h in zip(labels, hi, strict=True))
    return [
        label,
        "d ∈ D" if design.certificate.robust else "d = 0 only",
        f"{design.terminal.n_generators}",
        f"{X_J.n_generators} / {X_J.n_constraints}",
        extents,
        f"{seconds:.2f} s",
    ]


def main(
    config: Annotated[Path, typer.Option(help="vehicle spec")] = ROOT
    / "configs"
    / "phantom4pro.yaml",
) -> None:
    """Print the comparison table for ``config``."""
    model = build_model(load_spec(config))
    labels = model.state_labels[: 2 * len(model.groups.get("position", ()))] or model.state_labels
    table = Table(
        title=f"designs for {model.name}: region of attraction X_{model.N * model.n_horizons}"
    )
    for col in (
        "design",
        "guarantee",
        "terminal gens",
        "X_J gens / rows",
        "half-extent of X_J",
        "time",
    ):
        table.add_column(col)
    candidates = [("thesis (F_s, Alg. 2)", "thesis", None)]
    candidates += [(f"robust, Ω_{k}", "robust", k) for k in (2, 10, 40)]
    candidates.insert(1, ("robust, Ω_auto (default)", "robust", None))
    for label, mode, k in candidates:
        start = time.perf_counter()
        design = make_design(model, mode, terms=k)  # type: ignore[arg-type]
        table.add_row(*row(label, design, time.perf_counter() - start, tuple(labels)))
    Console(width=200).print(table)


if __name__ == "__main__":
    typer.run(main)
