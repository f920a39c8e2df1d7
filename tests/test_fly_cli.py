"""``ccgmpc fly``: a short mission end to end, bad mission files and options, exit codes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.flight import loop

FENCE = "geofence: {min: [-5, -5, -5], max: [25, 25, 6]}\n"
ONE = "waypoints: [{position: [0, 0, 0]}]"
SHORT = FENCE + "waypoints: [{position: [0, 0, 0]}, {position: [6, 0, 0]}]\n"
runner = CliRunner()


def _mission(tmp_path: Path, text: str, name: str = "m.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_short_mission_writes_table_summary_csv_json_and_plot(cache_file, tmp_path) -> None:
    mission = _mission(tmp_path, SHORT)
    out, png = tmp_path / "out", tmp_path / "flight.png"
    args = ["fly", str(cache_file), "--mission", str(mission), "--disturbance", "random"]
    result = runner.invoke(app, [*args, "--seed", "3", "--out", str(out), "--plot", str(png)])
    assert result.exit_code == 0, result.output
    assert "goal reached at tick" in result.output and "violations: X 0, U 0" in result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["goal_reached"] is True and summary["constraint_violations"] == 0
    assert summary["violations"] == {
        "state": 0,
        "input": 0,
        "geofence": 0,
        "rate": 0,
        "fallback": 0,
    }
    times = summary["solve_time"]
    assert 0 < times["p50"] <= times["p90"] <= times["p99"] <= times["max"]
    with (out / "ticks.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == summary["ticks"]
    s = np.array([float(r["s"]) for r in rows])
    assert np.all(np.diff(s) >= 0) and s[-1] == pytest.approx(6.0)
    assert png.stat().st_size > 10_000


BAD_MISSIONS = [
    (FENCE + "waypoints: []", "waypoints"),
    (FENCE + "waypoints: [{position: [0, 0, 0]}, {position: [30, 0, 0]}]", "waypoints[1].position"),
    (FENCE + "waypoints: [{position: [0, 0, .nan]}]", "waypoints[0].position[2]"),
    (FENCE + "waypoints: [{position: [0, .inf, 0]}]", "waypoints[0].position[1]"),
    (FENCE + "waypoints: [{position: [0, 0]}]", "waypoints[0].position"),
    (FENCE + "waypoints: [{position: [0, 0, 0], yw: 1}]", "waypoints[0].yw"),
    (FENCE + "waypoints: [{position: [0, 0, 0], yaw: north}]", "waypoints[0].yaw"),
    (FENCE + "waypoints: [{position: [x, 0, 0]}]", "waypoints[0].position[0]"),
    (FENCE + "waypoints: {position: [0, 0, 0]}", "waypoints"),
    (FENCE + "waypoints: [{}]", "waypoints[0].position"),
    ("waypoints: [{position: [0, 0, 0]}]", "geofence"),
    ("geofence: {min: [0, 0, 0], max: [0, 1, 1]}\n" + ONE, "geofence.max[0]"),
    ("geofence: {min: [0, 0], max: [1, 1, 1]}\n" + ONE, "geofence.min"),
    (FENCE + "start: [99, 0, 0]\nwaypoints: [{position: [0, 0, 0]}]", "start"),
    (FENCE + "frame: xyz\nwaypoints: [{position: [0, 0, 0]}]", "frame"),
    (FENCE + "max_speed: -1\nwaypoints: [{position: [0, 0, 0]}]", "max_speed"),
    (FENCE + "max_ticks: 0\nwaypoints: [{position: [0, 0, 0]}]", "max_ticks"),
    (FENCE + "speed: 3\nwaypoints: [{position: [0, 0, 0]}]", "speed"),
    ("- 1\n- 2\n", "m"),
    (FENCE + "waypoints: [{position: [0, 0, 0]}\n", "m.yaml"),
    (FENCE + "geofence: {min: [0, 0, 0], max: [1, 1, 1]}\nwaypoints: []", "m.yaml"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "field"), BAD_MISSIONS)
def test_bad_mission_exits_2_with_one_line_naming_the_field(
    cache_file, tmp_path, text: str, field: str
) -> None:
    mission = _mission(tmp_path, text)
    result = runner.invoke(app, ["fly", str(cache_file), "--mission", str(mission)])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    assert lines[0].removeprefix("error: ").split(": ")[0].endswith(field), lines[0]


def test_missing_mission_file(cache_file, tmp_path) -> None:
    missing = tmp_path / "nope.yaml"
    result = runner.invoke(app, ["fly", str(cache_file), "--mission", str(missing)])
    assert result.exit_code == 2 and "nope.yaml" in result.output and "cannot read" in result.output


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--disturbance", "storm"], "--disturbance"),
        (["--sim", "gazebo"], "--sim"),
        (["--wind", "3,0,0"], "--wind"),
        (["--max-ticks", "0"], "--max-ticks"),
        (["--every", "-1"], "--every"),
        (["--sim", "rotorpy", "--disturbance", "worst"], "--disturbance worst draws"),
        (["--time-budget", "0"], "--time-budget"),
        (["--estimate", "1.5,0.05,0.3,1"], "--estimate must be auto, none or W,DELTA[,GAIN]"),
        (["--estimate", "1.5,0.05,0"], "estimator gain must be in (0, 1]"),
    ],
)
def test_bad_options_exit_2(cache_file, tmp_path, extra: list[str], words: str) -> None:
    mission = _mission(tmp_path, SHORT)
    result = runner.invoke(app, ["fly", str(cache_file), "--mission", str(mission), *extra])
    assert result.exit_code == 2, result.output
    assert result.output.strip().splitlines()[-1].startswith(f"error: {words}")


class _KickedPlant(loop.LinearPlant):
    """The linear plant with a 6 m/s push at tick 2: far outside D, so the certificate breaks."""

    def advance(self, command: loop.Command) -> None:
        super().advance(command)
        if command.tick == 2:
            self._x = self._x + np.r_[np.zeros(3), 6.0, 0.0, 0.0, np.zeros(3)]


def test_a_registered_plant_flies_and_a_broken_certificate_exits_1(
    cache_file, tmp_path, monkeypatch
) -> None:
    monkeypatch.setitem(
        loop.PLANTS, "kicked", lambda ctx: _KickedPlant(ctx.controller, ctx.disturbance, ctx.rng)
    )
    mission = _mission(tmp_path, SHORT)
    args = ["fly", str(cache_file), "--mission", str(mission), "--sim", "kicked", "--every", "0"]
    args += ["--max-ticks", "30"]
    result = runner.invoke(app, args)
    assert result.exit_code == 1, result.output
    assert "goal NOT reached" in result.output


def test_the_estimate_flies_the_gain_the_build_stores() -> None:
    """``--estimate auto`` takes W, δ and the spec's gain λ from the file (the estimator's
    0.3 when the spec gives none); ``W,DELTA,GAIN`` sets all three."""
    from types import SimpleNamespace

    from ccgmpc.cli.fly import certified_estimate, estimator_config
    from ccgmpc.data.design import Estimate

    stored = certified_estimate(SimpleNamespace(estimate=Estimate(1.5, 0.2, 1.0)))
    assert stored == (1.5, 0.2, 1.0)
    auto = estimator_config("auto", stored)
    assert (auto.bound, auto.rate, auto.gain) == (1.5, 0.2, 1.0)
    default = certified_estimate(SimpleNamespace(estimate=Estimate(1.5, 0.05)))
    assert default == (1.5, 0.05, 0.3)
    given = estimator_config("1.2,0.1,0.6", stored)
    assert (given.bound, given.rate, given.gain) == (1.2, 0.1, 0.6)
    assert certified_estimate(SimpleNamespace(estimate=None)) is None
