"""The flight figure: the 3-D path, the waypoints and the region of attraction around r.

Drawn in the mission's frame (ENU: z is altitude).  The region of attraction
around the setpoint at tick k is r(k) + S_J projected on the horizontal
position coordinates, outlined by support points (:func:`ccgmpc.plotting.outline`)
at the altitude of r(k); the top view repeats it in the plane.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ccgmpc.flight.loop import FlightLog
from ccgmpc.flight.mission import Mission
from ccgmpc.plant.frames import ned_to_enu
from ccgmpc.runtime import Controller


def plot_flight(
    controller: Controller, mission: Mission, log: FlightLog, path: str | Path, regions: int = 5
) -> Path:
    """Write the figure to ``path``: 3-D view and top view, with ``regions`` outlines of
    r(k) + S_J at evenly spaced ticks."""
    from matplotlib.figure import Figure

    from ccgmpc.plotting import outline

    def frame(points: np.ndarray) -> np.ndarray:
        return ned_to_enu(points) if mission.frame == "enu" else np.asarray(points)

    J = controller.sequence_length
    flown = frame(log.states[:, :3])
    refs = frame(log.references)
    waypoints = frame(mission.path_ned())
    ring = outline(controller.sequence[J], (0, 1), 72)
    ring3 = np.column_stack([ring, np.zeros(len(ring))])
    shown = np.unique(np.linspace(0, len(log.ticks) - 1, regions).astype(int)) if log.ticks else []
    labels = ("east [m]", "north [m]", "up [m]") if mission.frame == "enu" else ("n", "e", "d")

    fig = Figure(figsize=(12, 5.4), layout="constrained")
    goal = "goal reached" if log.goal_reached else "goal NOT reached"
    fig.suptitle(
        f"{mission.name} on {log.plant} ({log.disturbance} disturbance): {goal}, "
        f"{log.constraint_violations} violations"
    )
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    for ax, dims in ((ax3, 3), (top, 2)):
        ax.plot(*refs[:, :dims].T, "--", color="0.5", lw=1, label="setpoint r")
        ax.plot(*flown[:, :dims].T, color="k", lw=1.4, label="flown")
        ax.plot(*waypoints[:, :dims].T, "o", color="C3", label="waypoints")
    for n, k in enumerate(shown):
        r_ned = np.asarray(log.ticks[k].reference)
        loop = frame(r_ned + ring3)
        closed = np.vstack([loop, loop[:1]])
        label = (
            f"r + S_{J} (x-y projection), ticks {', '.join(map(str, shown))}" if n == 0 else None
        )
        ax3.plot(*closed.T, color="C0", lw=1)
        top.fill(closed[:, 0], closed[:, 1], color="C0", alpha=0.15, lw=0)
        top.plot(closed[:, 0], closed[:, 1], color="C0", lw=1, label=label)
    low, high = float(flown[:, 2].min()), float(flown[:, 2].max())
    ax3.set_zlim(low - 1.0, high + 1.0)
    for axis, name in zip("xyz", labels, strict=True):
        getattr(ax3, f"set_{axis}label")(name)
    top.set_xlabel(labels[0])
    top.set_ylabel(labels[1])
    top.set_aspect("equal", adjustable="datalim")
    top.legend(fontsize="small", loc="best")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out
