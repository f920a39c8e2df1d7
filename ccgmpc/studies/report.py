"""Rendering helpers of the studies: the Markdown report, tables, number formats, panels."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ccgmpc.plotting import plot_projection

START_COLORS = {"terminal": "tab:blue", "interior": "goldenrod", "boundary": "tab:orange"}


def log(msg: str) -> None:
    print(msg, flush=True)


def pct(num: float, den: float) -> str:
    return "—" if den == 0 else f"{100.0 * num / den:.1f} %"


def ms(v: float | None) -> str:
    return "—" if v is None else f"{v * 1e3:.2f} ms"


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


class Report:
    """Markdown sections, figure paths and the headline numbers of one reproduction."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.fig_dir = out / "figures"
        self.fig_dir.mkdir(parents=True, exist_ok=True)
        self.sections: list[str] = []
        self.headline: list[tuple[str, str, str, str]] = []  # (quantity, thesis, ours, note)
        self.wall: dict[str, float] = {}

    def add(self, text: str) -> None:
        self.sections.append(text.strip() + "\n")

    def fig(self, fig: Any, name: str) -> str:
        """Save ``fig`` under figures/ and return its Markdown image link."""
        path = self.fig_dir / name
        fig.savefig(path, dpi=110)
        shown = path.relative_to(self.out.parent) if path.is_relative_to(self.out.parent) else path
        log(f"  wrote {shown}")
        return f"![{name}](figures/{name})"

    def head(self, quantity: str, thesis: str, ours: str, note: str = "") -> None:
        self.headline.append((quantity, thesis, ours, note))
        log(f"  >> {quantity}: ours {ours}  |  thesis {thesis}")


def figure(width: float, height: float) -> Any:
    """A constrained-layout matplotlib Figure (no pyplot state)."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def colors(name: str, start: float, stop: float, n: int) -> Any:
    import matplotlib
    import numpy as np

    return matplotlib.colormaps[name](np.linspace(start, stop, n))


def projection_panels(
    axes: Sequence[Any], pairs: Sequence[tuple[tuple[int, int], tuple[str, str]]], sets: list
) -> list[tuple[Any, tuple[int, int]]]:
    """Draw ``sets`` projected on each (dims, axis names) pair; return (axis, dims) pairs."""
    for ax, (dims, names) in zip(axes, pairs, strict=True):
        plot_projection(ax, sets, dims, n_dirs=120, axis_labels=names)
    return [(ax, dims) for ax, (dims, _) in zip(axes, pairs, strict=True)]


def outline_line(ax: Any, Z: Any, dims: Sequence[int], n_dirs: int, **style: Any) -> None:
    """Draw the closed outline of Z projected on ``dims`` as a line (no fill)."""
    import numpy as np

    from ccgmpc.plotting import outline

    P = outline(Z, dims, n_dirs)
    P = np.vstack([P, P[:1]])
    ax.plot(P[:, 0], P[:, 1], **style)
