"""The controller on rotorpy's nonlinear multirotor (skipped without the ``sim`` extra)."""

from __future__ import annotations

import numpy as np
import pytest

from ccgmpc.sim.wind import WindError, parse_wind

rotorpy = pytest.importorskip("rotorpy", reason="rotorpy is the [sim] extra; .ci/run installs it")

from ccgmpc.data.reader import read_artifacts  # noqa: E402
from ccgmpc.flight.vehicle import Vehicle  # noqa: E402
from ccgmpc.runtime import Controller  # noqa: E402
from ccgmpc.sim.anchor import anchor_summary, fly_anchor  # noqa: E402
from ccgmpc.sim.rotorpy_plant import RotorpyPlant, hold, summarize  # noqa: E402
from ccgmpc.sim.vehicles import derived_spec_text, load_vehicle  # noqa: E402

HOVER = np.array([0.0, 0.0, -2.0])
VMAX = [10, 10, 6]


@pytest.fixture(scope="module")
def setup(cache_file):
    controller = Controller.load(cache_file, time_budget=float("inf"))
    vehicle = Vehicle.from_artifacts(read_artifacts(cache_file))
    return controller, vehicle, load_vehicle("phantom")


def _start(p):
    return np.concatenate([p, np.zeros(6)])


def test_phantom_parameters_match_the_spec(setup):
    _, vehicle, sim = setup
    assert sim.mass == vehicle.mass
    assert sim.max_thrust == pytest.approx(vehicle.max_thrust, rel=1e-12)


def test_reset_reproduces_the_start_state(setup):
    controller, vehicle, sim = setup
    x0 = np.array([1.0, -2.0, -3.0, 0.5, 0.2, -0.1, 1.5, -0.7, -2.0])
    plant = RotorpyPlant(sim, vehicle, controller.Ts)
    plant.reset(x0)
    assert np.abs(plant.estimate().x - x0).max() < 1e-9


@pytest.mark.parametrize("goal", [HOVER, np.array([1.0, 1.0, -2.5])], ids=["hover", "waypoint"])
def test_flight_without_wind_reaches_the_goal_with_no_violation(setup, goal):
    controller, vehicle, sim = setup
    plant = RotorpyPlant(sim, vehicle, controller.Ts, parse_wind("none"), seed=0)
    flight = hold(controller, plant, _start(HOVER), goal, 50)
    s = summarize(flight, controller, vehicle, VMAX)
    assert s["goal_reached"], s
    assert s["violations_X"] == 0 and s["violations_U"] == 0
    lim = s["limits"]
    assert lim["thrust_exceeded"] == lim["rate_exceeded"] == lim["velocity_exceeded"] == 0
    assert np.isfinite(flight.inputs).all()
    assert np.linalg.norm(flight.inputs, axis=1).max() <= vehicle.jerk_radius * (1 + 1e-12)
    assert s["mismatch"]["ticks"] == 50


def test_anchor_reaches_the_waypoint(setup):
    controller, vehicle, sim = setup
    goal = np.array([1.0, 1.0, -2.5])
    flight = fly_anchor(sim, vehicle, HOVER, [goal], controller.Ts, 50, seed=0)
    s = anchor_summary(flight, vehicle, VMAX, goal)
    assert s["goal_reached"], s
    assert s["rms_tracking_error"] < 0.2


def test_bundled_vehicle_specs_are_derived_from_their_parameters(configs):
    for name in ("hummingbird", "crazyflie"):
        assert (configs / f"{name}.yaml").read_text() == derived_spec_text(load_vehicle(name))


def test_wind_strings():
    assert str(parse_wind("const:1,2,0")) == "const:1,2,0"
    assert parse_wind("sine:2,0.5").frequency == 0.5
    for bad in ("const:1,2", "sine:-1,1", "gale", "const:a,b,c"):
        with pytest.raises(WindError, match=r"^wind: "):
            parse_wind(bad)
    try:
        import torch  # noqa: F401
    except ImportError:
        with pytest.raises(WindError, match="pip install"):
            parse_wind("dryden-light").rotorpy(0.005)


MISSION = """\
frame: ned
geofence: {min: [-5, -5, -6], max: [5, 5, -0.5]}
start: [0, 0, -2]
waypoints:
  - {position: [1, 1, -2.5]}
max_ticks: 90
"""


def test_fly_on_rotorpy_writes_the_mismatch(cache_file, tmp_path):
    import json

    from typer.testing import CliRunner

    from ccgmpc.cli import app

    mission = tmp_path / "hop.yaml"
    mission.write_text(MISSION)
    out = tmp_path / "out"
    args = ["fly", str(cache_file), "--mission", str(mission), "--sim", "rotorpy", "--every", "0"]
    res = CliRunner().invoke(app, [*args, "--out", str(out), "--hold", "30"])
    assert res.exit_code == 0, res.output
    assert "mismatch max |d|" in res.output
    summary = json.loads((out / "summary.json").read_text())
    sim = summary["simulator"]
    assert summary["goal_reached"] and summary["constraint_violations"] == 0
    assert sim["violations_X"] == 0 and sim["violations_U"] == 0 and sim["goal_reached"]
    assert set(sim["mismatch"]["max_abs"]) == {"position", "velocity", "acceleration"}
    bad = CliRunner().invoke(app, [*args, "--wind", "gale"])
    assert bad.exit_code == 2 and bad.output.strip().startswith("error: wind: unknown")


def test_fly_without_rotorpy_says_how_to_install(cache_file, tmp_path, monkeypatch):
    import sys

    from typer.testing import CliRunner

    from ccgmpc.cli import app

    monkeypatch.setitem(sys.modules, "rotorpy.vehicles.multirotor", None)
    mission = tmp_path / "hop.yaml"
    mission.write_text(MISSION)
    res = CliRunner().invoke(
        app, ["fly", str(cache_file), "--mission", str(mission), "--sim", "rotorpy"]
    )
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "pip install 'ccgmpc[sim]'" in lines[0]


def test_the_wind_and_its_clock_carry_on_across_a_reset(setup):
    """A second flight on the same plant (the mission after a pre-flight hover) meets the gust
    at the world's time, not restarted at phase zero: after 5 + 5 ticks the last sub-step's
    wind is the closed-form sine at t = 10·Ts − dt (ENU east A sin(2πf(t + 1/(4f))), north
    A sin(2πf t)), which differs from the value at 5·Ts − dt a restarted clock would give."""
    controller, vehicle, sim = setup
    plant = RotorpyPlant(sim, vehicle, controller.Ts, parse_wind("sine:2,0.5"), seed=0)
    hold(controller, plant, _start(HOVER), HOVER, 5)
    hold(controller, plant, _start(HOVER), HOVER, 5)

    def sine(t: float) -> np.ndarray:
        a, f = 2.0, 0.5
        return np.array(
            [a * np.sin(2 * np.pi * f * (t + 0.25 / f)), a * np.sin(2 * np.pi * f * t), 0.0]
        )

    last = 10 * controller.Ts - plant.dt
    assert plant.t == pytest.approx(10 * controller.Ts, abs=1e-9)
    assert np.allclose(plant._state["wind"], sine(last), atol=1e-9)
    assert np.abs(sine(last) - sine(5 * controller.Ts - plant.dt)).max() > 0.5
