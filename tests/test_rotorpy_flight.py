"""The guarantee in flight on rotorpy: inner loop, estimate, setpoint shift and the per-flight
certificate report (skipped without the ``sim`` extra)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

rotorpy = pytest.importorskip("rotorpy", reason="rotorpy is the [sim] extra; .ci/run installs it")

from typer.testing import CliRunner  # noqa: E402

from ccgmpc.cli import app  # noqa: E402
from ccgmpc.data.reader import read_artifacts  # noqa: E402
from ccgmpc.flight.estimator import EstimatorConfig  # noqa: E402
from ccgmpc.flight.loop import fly, make_plant, preflight_estimate  # noqa: E402
from ccgmpc.flight.mission import MissionError, parse_mission  # noqa: E402
from ccgmpc.plant.interface import PlantContext  # noqa: E402
from ccgmpc.plant.vehicle import Vehicle  # noqa: E402
from ccgmpc.runtime import Controller  # noqa: E402

HOP = """\
frame: ned
geofence: {min: [-5, -5, -6], max: [5, 5, -0.5]}
start: [0, 0, -2]
waypoints:
  - {position: [1, 1, -2.5]}
max_ticks: 160
"""
BUDGET = EstimatorConfig(bound=1.5, rate=0.05)
ROUNDING = 1e-9


def _independent_outside(log, tel, controller) -> tuple[float, float, float]:
    """Shares of ticks with d_e ∉ D, |â| > W, |Δâ| > δ, from the error coordinates themselves:
    e_k = x_k − [r_k; 0; −â_k], e⁺ = x_{k+1} − [r_k; 0; −â_{k+1}], d_e = e⁺ − A e_k − B u_k,
    against D's half-widths read as support functions h_D(±e_i)."""
    x, u, r, est = tel.true_states, tel.inputs, log.references, log.estimates
    T = len(u)

    def bar(ref, a_hat):
        return np.concatenate([ref, np.zeros(3), -a_hat])

    d_e = np.array(
        [
            (x[k + 1] - bar(r[k], est[k + 1]))
            - controller.A @ (x[k] - bar(r[k], est[k]))
            - controller.B @ u[k]
            for k in range(T)
        ]
    )
    I9 = np.eye(9)
    hi, lo = controller.D.support(I9), -controller.D.support(-I9)
    outside = ((d_e > hi + ROUNDING) | (d_e < lo - ROUNDING)).any(axis=1)
    size = (np.abs(est[:T]) > BUDGET.bound).any(axis=1)
    step = (np.abs(est[1:] - est[:-1]) > BUDGET.rate).any(axis=1)
    return float(outside.mean()), float(size.mean()), float(step.mean())


@pytest.fixture(scope="module")
def flight_build(built):
    """configs/phantom4pro-flight.yaml: drag in the model, the estimate's budget certified."""
    path = built("phantom4pro-flight", "robust")
    artifacts = read_artifacts(path)
    controller = Controller.from_artifacts(artifacts, time_budget=float("inf"))
    return path, controller, Vehicle.from_artifacts(artifacts)


def test_constant_wind_flight_holds_the_goal_and_the_guarantee(flight_build):
    _, controller, vehicle = flight_build
    mission = parse_mission(HOP, "hop")
    options = {"wind": "const:3,0,0"}
    context = PlantContext(controller, vehicle, "none", np.random.default_rng(0), options)
    plant = make_plant("rotorpy", context)
    initial = preflight_estimate(controller, vehicle, mission, plant, BUDGET, 30)
    log = fly(controller, vehicle, mission, plant, plant_name="rotorpy", hold_ticks=30,
              estimator=BUDGET, initial_estimate=initial)  # fmt: skip
    report, flight = plant.flight_report(controller, log, (BUDGET.bound, BUDGET.rate))
    mm = report["mismatch"]
    assert report["goal_reached"] and report["time_to_goal"] is not None
    assert np.linalg.norm(flight.states[-1, :3] - flight.setpoints[-1]) <= 0.1
    assert report["violations_X"] == report["violations_U"] == log.violations["fallback"] == 0
    outside, size, step = _independent_outside(log, plant.telemetry(), controller)
    assert mm["outside_D_fraction"] == outside == 0.0
    assert mm["estimate"]["outside_bound_fraction"] == size == 0.0
    assert mm["estimate"]["outside_rate_fraction"] == step == 0.0
    assert mm["estimate"]["certified"] and mm["guarantee_held"]
    assert 1.0 < mm["estimate"]["max_abs"] <= 1.5  # the wind's drag on the rotors, estimated


def test_still_air_flight_prints_that_the_guarantee_held(flight_build, tmp_path):
    path, _, _ = flight_build
    mission = tmp_path / "hop.yaml"
    mission.write_text(HOP)
    out = tmp_path / "out"
    args = ["fly", str(path), "--mission", str(mission), "--sim", "rotorpy", "--every", "0"]
    res = CliRunner().invoke(
        app, [*args, "--preflight", "10", "--hold", "30", "--time-budget", "inf", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    assert "guarantee HELD for this flight: every residual in D, |â| ≤ W and |Δâ| ≤ δ" in text
    assert "certified by the build" in text and "fallback ticks" not in text
    summary = json.loads((out / "summary.json").read_text())
    sim = summary["simulator"]
    assert sim["goal_reached"] and sim["time_to_goal"] is not None
    assert sim["mismatch"]["outside_D_fraction"] == 0.0 and sim["mismatch"]["guarantee_held"]
    assert summary["estimator"] == {"bound": 1.5, "rate": 0.05, "gain": BUDGET.gain}


def test_estimate_and_inner_options_refuse_bad_input(cache_file, tmp_path):
    mission = tmp_path / "hop.yaml"
    mission.write_text(HOP)
    base = ["fly", str(cache_file), "--mission", str(mission), "--every", "0"]
    for extra, message in (
        (["--estimate", "1.5"], "error: --estimate must be auto, none or W,DELTA"),
        (["--estimate", "1,-1"], "error: estimator rate must be a non-negative number"),
        (["--inner", "off"], "error: --inner: not used by --sim linear"),
        (["--sim", "rotorpy", "--inner", "maybe"], "error: --inner must be on or off"),
        (["--preflight", "-1"], "error: --preflight must be non-negative"),
    ):
        res = CliRunner().invoke(app, [*base, *extra])
        assert res.exit_code == 2, res.output
        assert res.output.strip().startswith(message), res.output


def _flight_guarantee_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "flight_guarantee.py"
    spec = importlib.util.spec_from_file_location("flight_guarantee", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_crazyflie_inner_loop_follows_a_jerk_pulse_without_tumbling():
    """rotorpy's Crazyflie with the inner loop of its own gains (the Phantom's tumble it, 16
    rad/s): a one-tick jerk pulse and its opposite, the model's a(t) followed to 0.01 m/s²."""
    import math

    from ccgmpc.flight.vehicle import command_from_jerk
    from ccgmpc.sim.rotorpy_plant import RotorpyPlant, inner_gains
    from ccgmpc.sim.vehicles import load_vehicle

    sim = load_vehicle("crazyflie")
    gains = inner_gains(sim)
    assert gains.motor_time_constant == sim.params["tau_m"] and gains.rate_derivative > 0
    assert gains.rate_damping_ratio(sim.params["k_w"]) == pytest.approx(0.35)
    model = Vehicle(mass=sim.mass, g=9.81, max_thrust=sim.max_thrust,
                    rate_thrust=0.22 * sim.mass * 9.81, max_rate=2 * math.pi)  # fmt: skip
    plant = RotorpyPlant(sim, model, 0.2, inner=gains)
    plant.reset(np.zeros(9))
    pulse = np.array([2.0, -1.0, 0.0])
    jerks = [pulse, -pulse, *[np.zeros(3)] * 4]
    for u in jerks:
        est = plant.estimate()
        plant.fly_ctbr(command_from_jerk(u, est.x, model, 0.2, attitude=est.attitude), u)
    tel = plant.telemetry()
    planned = np.cumsum([np.zeros(3), *(0.2 * u for u in jerks)], axis=0)
    assert np.abs(tel.true_states[:, 6:9] - planned).max() < 0.01
    assert tel.rates.max() < 1.0 and tel.rates[-1] < 1e-3


def test_hover_starts_of_the_guarantee_report_lie_above_the_ground(built):
    """The hover flights of the report and of ``calibrate --residual`` on the Crazyflie build:
    every start of S_J around the hover point is above the ground (500 samples of S_J), both
    draw the same starts about the same point, and the same offsets about a 2 m hover lie
    below the ground (the geofence refuses them)."""
    from ccgmpc.sim.calibration import (
        HOVER_CLEARANCE,
        calibration_tasks,
        hover_altitude,
        hover_mission_text,
    )

    script = _flight_guarantee_script()
    path = str(built("crazyflie-flight", "robust"))
    controller = Controller.load(path, time_budget=float("inf"))
    altitude = hover_altitude(controller)
    samples = controller.sequence[controller.sequence_length].sample(500, np.random.default_rng(1))
    assert (samples[:, 2] - altitude).max() <= -HOVER_CLEARANCE
    hovers = script.hover_jobs(path, [0, 1], 2, 300)
    tasks = calibration_tasks(path, [], ["none"], [0, 1], 2, (1.5, 0.05), (900, 300, 100, 50))
    assert [t[2] for t in tasks] == [text for _, text, _ in hovers]
    starts = np.array([parse_mission(text, name).start for name, text, _ in hovers])
    goals = np.array([parse_mission(text, name).path_ned()[-1] for name, text, _ in hovers])
    assert (starts[:, 2] < 0).all()
    np.testing.assert_allclose(goals, np.tile([0.0, 0.0, -altitude], (len(goals), 1)))
    low = [hover_mission_text(offset, 300, 2.0) for offset in starts - goals]
    assert any(yaml.safe_load(text)["start"][2] > 0 for text in low)  # NED: below the ground
    with pytest.raises(MissionError, match="outside the geofence"):
        for text in low:
            parse_mission(text, "low")


def test_crazyflie_hover_from_its_region_holds_the_guarantee_with_the_inner_loop(built):
    """A short hover flight of the report (the inner loop on, the build's estimate budget)
    from a start of S_J above the ground: flown, not refused, and covered on every tick."""
    script = _flight_guarantee_script()
    path = str(built("crazyflie-flight", "robust"))
    name, text, seed = script.hover_jobs(path, [0], 1, 300)[0]
    job = (path, name, text, "none", seed, "after", 15, 0, 3, "crazyflie", False)
    row = script.fly_one(job)
    assert row["ticks"] == 15 and row["fallback"] == 0
    assert row["violations_X"] == row["violations_U"] == 0
    assert row["outside_D_fraction"] == 0.0 and row["guarantee_held"]
    assert row["max_rate"] < 1.0
    split = row["acceleration_rows"]  # the lag plus the step is the residual's worst a row
    assert split["outside"] == [] and split["half_width"] > 0
    assert abs(split["lag"] + split["step"] - split["residual"]) < 1e-12
    assert abs(split["residual"]) <= row["max_abs_residual"]["acceleration"] + 1e-12
