"""The guarantee in flight on rotorpy: inner loop, estimate, setpoint shift and the per-flight
certificate report (skipped without the ``sim`` extra)."""

from __future__ import annotations

import json

import numpy as np
import pytest

rotorpy = pytest.importorskip("rotorpy", reason="rotorpy is the [sim] extra; .ci/run installs it")

from typer.testing import CliRunner  # noqa: E402

from ccgmpc.cli import app  # noqa: E402
from ccgmpc.data.reader import read_artifacts  # noqa: E402
from ccgmpc.flight.estimator import EstimatorConfig  # noqa: E402
from ccgmpc.flight.loop import fly, make_plant, preflight_estimate  # noqa: E402
from ccgmpc.flight.mission import parse_mission  # noqa: E402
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
