"""The YAML mission file: a geofence, waypoints and the pace of the reference governor.

Example (``configs/missions/square.yaml``)::

    frame: enu                      # enu: x east, y north, z up (altitude); default ned
    geofence: {min: [-6, -6, 0], max: [26, 26, 8]}
    waypoints:
      - {position: [0, 0, 2]}
      - {position: [20, 0, 2], yaw: 0}
      - {position: [20, 20, 2], yaw: 1.5707963}
      - {position: [0, 20, 2], yaw: 3.1415927}
      - {position: [0, 0, 2], yaw: -1.5707963}
    max_ticks: 3000

The name defaults to the file stem; ``max_speed`` (m/s, optional) caps the
setpoint's speed; ``acceptance_radius`` (m, default 0.3; ``null``: none) holds the
setpoint at each corner until the vehicle is that close to it or settled in the
corner's terminal set (PX4's acceptance radius); ``max_acceleration`` (m/s²,
default 3 as PX4's MPC_ACC_HOR; ``null``: none) limits the setpoint's
acceleration along the path (docs/flight.md, "Waypoint missions and the
reference governor").  The vehicle
starts hovering at ``start`` (default: the first waypoint).  All positions are
absolute, in ``frame``; :meth:`Mission.path_ned` gives them in the model's NED
frame.  :func:`load_mission` and :func:`parse_mission` validate a file; every
problem is one :class:`MissionError` line ``field: problem; fix`` (the
translator of :mod:`ccgmpc.data.documents`).  The geofence is an axis-aligned
box that must contain the start and every waypoint; what it certifies about the
flown path is stated in docs/flight.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PositiveFloat, model_validator

from ccgmpc.data.documents import FieldError, load_yaml_document, validate_document
from ccgmpc.plant.frames import enu_to_ned

MAX_WAYPOINTS = 1000
ACCEPTANCE_RADIUS = 0.3
"""m: the default acceptance radius of a corner waypoint (module docstring)."""
MAX_ACCELERATION = 3.0
"""m/s²: the default limit on the setpoint's acceleration along the path."""


def _three(value: list[float]) -> list[float]:
    if len(value) != 3:
        raise MissionError("", f"has {len(value)} entries", "give 3 numbers [x, y, z] in m")
    return value


def _waypoint_count(value: list[Waypoint]) -> list[Waypoint]:
    if not value:
        raise MissionError("", "is empty", "give at least one waypoint {position: [x, y, z]}")
    if len(value) > MAX_WAYPOINTS:
        raise MissionError("", f"has {len(value)} waypoints", f"give at most {MAX_WAYPOINTS}")
    return value


Position = Annotated[list[float], AfterValidator(_three)]


class MissionError(FieldError):
    """An invalid mission file: ``str(err)`` is one line naming the field and the fix."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Geofence(_Section):
    """The box [min, max] (m, in the mission's frame) the start and waypoints must lie in."""

    min: Position
    max: Position

    @model_validator(mode="after")
    def _ordered(self) -> Geofence:
        for i, (lo, hi) in enumerate(zip(self.min, self.max, strict=True)):
            if lo >= hi:
                raise MissionError(
                    f"max[{i}]", f"{hi:g} is not above min[{i}] = {lo:g}", "make max > min"
                )
        return self

    def contains(self, p: list[float]) -> bool:
        """min ≤ p ≤ max componentwise."""
        return all(lo <= v <= hi for lo, v, hi in zip(self.min, p, self.max, strict=True))


class Waypoint(_Section):
    """A hover setpoint: position (m) and yaw ψ (rad, about the frame's vertical)."""

    position: Position
    yaw: float = 0.0


class Mission(_Section):
    """A validated mission; build it with :func:`load_mission` or :func:`parse_mission`."""

    name: str
    frame: Literal["enu", "ned"] = "ned"
    geofence: Geofence
    start: Position | None = None
    waypoints: Annotated[list[Waypoint], AfterValidator(_waypoint_count)]
    max_speed: PositiveFloat | None = None
    acceptance_radius: PositiveFloat | None = ACCEPTANCE_RADIUS
    max_acceleration: PositiveFloat | None = MAX_ACCELERATION
    max_ticks: int = Field(default=3000, ge=1, le=1_000_000)

    @model_validator(mode="after")
    def _inside_geofence(self) -> Mission:
        if self.start is not None and not self.geofence.contains(self.start):
            raise MissionError(
                "start", f"{_point(self.start)} is outside the geofence", _fence_fix(self.geofence)
            )
        for i, w in enumerate(self.waypoints):
            if not self.geofence.contains(w.position):
                raise MissionError(
                    f"waypoints[{i}].position",
                    f"{_point(w.position)} is outside the geofence",
                    _fence_fix(self.geofence),
                )
        return self

    def to_ned(self, points: np.ndarray) -> np.ndarray:
        """Positions (rows) of the mission's frame in NED."""
        return enu_to_ned(points) if self.frame == "enu" else np.asarray(points, dtype=float)

    def path_ned(self) -> np.ndarray:
        """The start followed by the waypoints, NED, shape (n + 1, 3)."""
        start = self.start if self.start is not None else self.waypoints[0].position
        return self.to_ned(np.array([start, *(w.position for w in self.waypoints)], dtype=float))

    def yaws_ned(self) -> np.ndarray:
        """The waypoint yaws in NED (ψ_NED = π/2 − ψ_ENU for an ENU mission), one per waypoint."""
        yaws = np.array([w.yaw for w in self.waypoints], dtype=float)
        return np.pi / 2 - yaws if self.frame == "enu" else yaws

    def geofence_ned(self) -> tuple[np.ndarray, np.ndarray]:
        """The geofence box in NED as (lo, hi)."""
        corners = self.to_ned(np.array([self.geofence.min, self.geofence.max], dtype=float))
        return corners.min(axis=0), corners.max(axis=0)


def load_mission(path: str | Path) -> Mission:
    """Read and validate the YAML mission at ``path``; the name defaults to the file stem."""
    p = Path(path)
    return _from_document(load_yaml_document(p, name=str(p), error_cls=MissionError), p.stem)


def parse_mission(text: str, name: str = "mission") -> Mission:
    """Validate the YAML document ``text``; ``name`` is used when the file sets none."""
    return _from_document(load_yaml_document(text, name=name, error_cls=MissionError), name)


def _from_document(data: object, name: str) -> Mission:
    return validate_document(
        Mission, data, MissionError, name=name, sections="write geofence: and waypoints: sections"
    )


def _point(p: list[float]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in p) + ")"


def _fence_fix(fence: Geofence) -> str:
    return f"move it inside [{_point(fence.min)}, {_point(fence.max)}] or enlarge the geofence"
