"""Mission files: the bundled missions, frame conversions and one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ccgmpc.flight.mission import MissionError, load_mission, parse_mission

MISSIONS = Path(__file__).resolve().parents[1] / "configs" / "missions"
FENCE = "geofence: {min: [-5, -5, 0], max: [25, 25, 6]}\n"


@pytest.mark.parametrize("name", ["square", "climb_traverse"])
def test_bundled_missions_load(name: str) -> None:
    mission = load_mission(MISSIONS / f"{name}.yaml")
    assert mission.name == name and mission.frame == "enu"
    lo, hi = mission.geofence_ned()
    assert np.all(mission.path_ned() >= lo) and np.all(mission.path_ned() <= hi)


def test_enu_positions_and_yaws_become_ned() -> None:
    mission = parse_mission(
        FENCE + "frame: enu\nstart: [1, 2, 3]\n"
        "waypoints: [{position: [4, 5, 2], yaw: 0}, {position: [0, 1, 1], yaw: 1.5707963}]"
    )
    assert np.allclose(mission.path_ned(), [[2, 1, -3], [5, 4, -2], [1, 0, -1]])
    # east (ψ_ENU = 0) is ψ_NED = π/2; north (ψ_ENU = π/2) is ψ_NED = 0
    assert np.allclose(mission.yaws_ned(), [np.pi / 2, 0.0], atol=1e-7)
    lo, hi = mission.geofence_ned()
    assert np.allclose(lo, [-5, -5, -6]) and np.allclose(hi, [25, 25, 0])


def test_ned_is_the_default_and_the_start_defaults_to_the_first_waypoint() -> None:
    mission = parse_mission(FENCE + "waypoints: [{position: [1, 2, 3]}, {position: [4, 5, 6]}]")
    assert mission.frame == "ned" and mission.max_ticks == 3000 and mission.max_speed is None
    assert mission.acceptance_radius == 0.3
    assert np.allclose(mission.path_ned(), [[1, 2, 3], [1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize(
    ("text", "field"),
    [
        (FENCE + "waypoints: []", "waypoints"),
        (FENCE + "waypoints: [{position: [30, 0, 2]}]", "waypoints[0].position"),
        (FENCE + "waypoints: [{position: [0, 0, .nan]}]", "waypoints[0].position[2]"),
        (FENCE + "start: [0, 0, 9]\nwaypoints: [{position: [0, 0, 2]}]", "start"),
        ("geofence: {min: [0, 0, 1], max: [1, 1, 1]}\nwaypoints: [{position: [0, 0, 1]}]",
         "geofence.max[2]"),
        (FENCE + "acceptance_radius: 0\nwaypoints: [{position: [0, 0, 2]}]", "acceptance_radius"),
        (FENCE + "acceptance_radius: -1\nwaypoints: [{position: [0, 0, 2]}]",
         "acceptance_radius"),
    ],
)  # fmt: skip
def test_errors_name_the_field(text: str, field: str) -> None:
    with pytest.raises(MissionError) as info:
        parse_mission(text)
    assert info.value.field == field
    assert "\n" not in str(info.value)
