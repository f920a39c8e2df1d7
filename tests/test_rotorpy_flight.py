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
max_ticks: 90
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
def setup(cache_file):
    artifacts = read_artifacts(cache_file)
    controller = Controller.from_artifacts(artifacts, time_budget=float("inf"))
    return controller, Vehicle.from_artifacts(artifacts)


def test_still_air_holds_the_goal_and_reports_the_certificate_exactly(setup):
    controller, vehicle = setup
    mission = parse_mission(HOP, "hop")
    context = PlantContext(controller, vehicle, "none", np.random.default_rng(0), {})
    plant = make_plant("rotorpy", context)
    initial = preflight_estimate(controller, vehicle, mission, plant, BUDGET, 20)
    log = fly(controller, vehicle, mission, plant, plant_name="rotorpy", hold_ticks=30,
              estimator=BUDGET, initial_estimate=initial)  # fmt: skip
    report, _ = plant.flight_report(controller, log)
    mm = report["mismatch"]
    assert report["goal_reached"] and report["violations_X"] == report["violations_U"] == 0
    assert log.violations["fallback"] == 0
    outside, size, step = _independent_outside(log, plant.telemetry(), controller)
    assert mm["outside_D_fraction"] == outside
    assert mm["estimate"]["outside_bound_fraction"] == size == 0.0
    assert mm["estimate"]["outside_rate_fraction"] == step == 0.0
    # the default D has no position or velocity part, so a nonlinear plant leaves it every tick
    assert outside == 1.0 and not mm["guarantee_held"]
    assert not mm["estimate"]["certified"]  # phantom4pro.yaml declares no estimate
    assert mm["max_abs"]["acceleration"] < 0.2  # the inner loop removes most of the lag


def test_constant_wind_leaves_no_offset(cache_file, tmp_path):
    mission = tmp_path / "hop.yaml"
    mission.write_text(HOP)
    out = tmp_path / "out"
    args = ["fly", str(cache_file), "--mission", str(mission), "--sim", "rotorpy", "--every", "0"]
    res = CliRunner().invoke(
        app,
        [*args, "--wind", "const:3,0,0", "--estimate", "1.5,0.05", "--preflight", "30",
         "--hold", "40", "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    assert "guarantee NOT covered for this flight" in text
    assert "the build does not certify the estimate (W 1.5, δ 0.05)" in text
    summary = json.loads((out / "summary.json").read_text())
    sim = summary["simulator"]
    assert sim["goal_reached"] and sim["time_to_goal"] is not None
    est = sim["mismatch"]["estimate"]
    assert est["outside_bound_fraction"] == est["outside_rate_fraction"] == 0.0
    assert 1.0 < est["max_abs"] <= 1.5  # the wind's drag, about 0.45/s × 3 m/s, is estimated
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
