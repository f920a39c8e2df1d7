"""Projections of CCG sets and trajectories (matplotlib, imported lazily).

A set is drawn by its exact projection Z_P = (G[P], c[P], A, b, C) onto two (or
three) coordinates and by tracing the outline of Z_P from support points
x*(l) ∈ argmax {lᵀx : x ∈ Z_P} in many directions l (docs/design.md, "CCG sets").  Since every
boundary point with a unique normal is such a support point, curved ℓ2 faces
come out round, and polytopic faces exact at their vertices.  The figures set
beside thesis Fig. 5.2–5.4 (admissible sets) and 5.11/5.13 (sequences and
trajectories) are built from :func:`plot_projection` and
:func:`plot_trajectories`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ccgmpc.sets import CCG, sphere_directions

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from ccgmpc.design.model import Model

SetEntry = tuple[CCG, str] | tuple[CCG, str, Any]


def outline(Z: CCG, dims: Sequence[int] = (0, 1), n_dirs: int = 200) -> np.ndarray:
    """(n_dirs, 2) support points of Z projected on ``dims``, counter-clockwise.

    Point k maximises lₖᵀx over the projection, lₖ = (cos θₖ, sin θₖ),
    θₖ = 2πk / n_dirs, so consecutive points follow the boundary.
    """
    if len(dims) != 2:
        raise ValueError(f"outline needs two dims, got {list(dims)}")
    Zp = Z.project(dims)
    return np.array([Zp.support_point(d) for d in sphere_directions(2, n_dirs)])


def surface(Z: CCG, dims: Sequence[int] = (0, 1, 2), n_dirs: int = 400) -> np.ndarray:
    """(n_dirs + 6, 3) support points of Z projected on three ``dims`` (±e_i and a lattice)."""
    if len(dims) != 3:
        raise ValueError(f"surface needs three dims, got {list(dims)}")
    Zp = Z.project(dims)
    return np.array([Zp.support_point(d) for d in sphere_directions(3, n_dirs)])


def plot_projection(
    ax: Axes,
    sets: Sequence[SetEntry],
    dims: Sequence[int] = (0, 1),
    n_dirs: int = 200,
    filled: bool = True,
    axis_labels: Sequence[str] | None = None,
    equal: bool = True,
) -> None:
    """Draw each (set, label[, color]) of ``sets`` projected on ``dims`` into ``ax``.

    The sets are drawn in order (put the largest first).  ``axis_labels``
    defaults to the coordinate indices; a legend is added when any label is set.
    """
    for entry in sets:
        Z, label = entry[0], entry[1]
        color = entry[2] if len(entry) > 2 else None
        pts = outline(Z, dims, n_dirs)
        closed = np.vstack([pts, pts[:1]])
        (line,) = ax.plot(closed[:, 0], closed[:, 1], color=color, lw=1.2, label=label or None)
        if filled:
            ax.fill(pts[:, 0], pts[:, 1], color=line.get_color(), alpha=0.25, lw=0)
    _finish(ax, dims, axis_labels, equal, legend=any(e[1] for e in sets))


def plot_projection_3d(
    ax: Any,
    sets: Sequence[SetEntry],
    dims: Sequence[int] = (0, 1, 2),
    n_dirs: int = 400,
    axis_labels: Sequence[str] | None = None,
) -> None:
    """Draw each set projected on three ``dims`` into a 3-D axes as the convex hull
    of its support points (``ax`` from ``fig.add_subplot(projection="3d")``)."""
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    from scipy.spatial import ConvexHull

    handles = []
    for k, entry in enumerate(sets):
        Z, label = entry[0], entry[1]
        color = entry[2] if len(entry) > 2 else f"C{k}"
        pts = surface(Z, dims, n_dirs)
        hull = ConvexHull(pts, qhull_options="QJ")
        ax.add_collection3d(
            Poly3DCollection(pts[hull.simplices], facecolor=color, edgecolor="none", alpha=0.3)
        )
        ax.auto_scale_xyz(*pts.T, had_data=k > 0)
        if label:
            handles.append(Patch(color=color, alpha=0.5, label=label))
    names = axis_labels or [f"x[{i}]" for i in dims]
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.set_zlabel(names[2])
    if handles:
        ax.legend(handles=handles, fontsize="small")


def plot_trajectories(
    ax: Axes,
    traj: np.ndarray | Sequence[np.ndarray],
    dims: Sequence[int] = (0, 1),
    label: str | None = None,
    color: Any = None,
    mark_ends: bool = True,
    axis_labels: Sequence[str] | None = None,
) -> None:
    """Draw one (T, n_x) state trajectory, or several, projected on ``dims``.

    Starts are marked with circles and ends with crosses; the label goes on the
    first trajectory only.
    """
    trajs = [traj] if isinstance(traj, np.ndarray) and traj.ndim == 2 else list(traj)
    i, j = dims
    for k, t in enumerate(trajs):
        t = np.asarray(t, dtype=float)
        (line,) = ax.plot(t[:, i], t[:, j], lw=1.0, color=color, label=label if k == 0 else None)
        if mark_ends:
            c = line.get_color()
            ax.plot(t[0, i], t[0, j], "o", ms=3, color=c)
            ax.plot(t[-1, i], t[-1, j], "x", ms=4, color=c)
    _finish(ax, dims, axis_labels, equal=False, legend=label is not None)


def figure_sets(model: Model, path: str | Path, n_dirs: int = 200) -> Path:
    """Write one PNG with X, U, D (and a given terminal set) projected on coordinate pairs.

    X is drawn on the first two and the first and third coordinates of every
    state group (e.g. (x, y), (x, z), ..., (ax, az)), U on (u₁, u₂) and
    (u₁, u₃), D on the first two coordinates where it has extent; compare thesis
    Fig. 5.2–5.4.  Returns the path written.
    """
    from matplotlib.figure import Figure

    panels = _panels(model)
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(4.2 * cols, 3.8 * rows), layout="constrained")
    fig.suptitle(f"{model.name}: admissible sets")
    for k, (title, Z, dims, names, color) in enumerate(panels):
        ax = fig.add_subplot(rows, cols, k + 1)
        plot_projection(ax, [(Z, "", color)], dims, n_dirs=n_dirs, axis_labels=names)
        ax.set_title(title, fontsize="medium")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def _panels(model: Model) -> list[tuple[str, CCG, tuple[int, int], tuple[str, str], str]]:
    """(title, set, dims, axis labels, colour) of every panel of :func:`figure_sets`."""
    panels = []
    sl = model.state_labels
    for group, idx in model.groups.items():
        for other in idx[1:3]:
            dims = (idx[0], other)
            panels.append((f"X, {group}", model.X, dims, (sl[dims[0]], sl[dims[1]]), "C0"))
    ul = model.input_labels
    for other in range(1, min(3, model.n_u)):
        panels.append(("U", model.U, (0, other), (ul[0], ul[other]), "C1"))
    lo, hi = model.D.interval_hull()
    active = np.flatnonzero(hi - lo > 0)
    if active.size >= 2:
        dims = (int(active[0]), int(active[1]))
        panels.append(("D", model.D, dims, (sl[dims[0]], sl[dims[1]]), "C3"))
    if model.terminal is not None and model.n_x >= 2:
        panels.append(("terminal set", model.terminal, (0, 1), (sl[0], sl[1]), "C2"))
    return panels


def _finish(
    ax: Axes, dims: Sequence[int], axis_labels: Sequence[str] | None, equal: bool, legend: bool
) -> None:
    names = axis_labels or [f"x[{i}]" for i in dims]
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    if equal:
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3, alpha=0.5)
    if legend:
        ax.legend(fontsize="small")
