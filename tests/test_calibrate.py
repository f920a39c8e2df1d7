"""``ccgmpc calibrate`` on the linear plant, where the mismatch is d uniform in the spec's D.

With D = {[0; 0; Dmax θ] : ‖θ‖∞ ≤ 1} and θ uniform, ‖d_a‖∞ / Dmax has the CDF
s³ on [0, 1] (three independent uniform |θ_i|), so the true q-quantile of the
acceleration-only bound is Dmax·q^{1/3}.  The sampling error is bounded by the
Dvoretzky–Kiefer–Wolfowitz inequality: with probability ≥ 1 − α the empirical
CDF of n i.i.d. samples is within ε = √(ln(2/α) / 2n) of the true one, so the
empirical q-quantile lies in [Dmax (q − ε)^{1/3}, Dmax min(1, q + ε)^{1/3}].
Here α = 1e-6.  The same bound on each marginal |d_i| / Dmax (CDF s) gives
h_i ≥ Dmax (q − ε) for every acceleration half-width of the recommended box.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.cli.calibrate import fly_calibration, recommend
from ccgmpc.data.reader import read_artifacts
from ccgmpc.runtime import Controller

ALPHA = 1e-6
DMAX = 0.2  # configs/phantom4pro.yaml


@pytest.fixture(scope="module")
def loaded(cache_file):
    return Controller.load(cache_file, time_budget=float("inf")), read_artifacts(
        cache_file
    ).spec_text


def test_calibrate_recovers_a_known_uniform_bound(loaded):
    controller, spec_text = loaded
    d = fly_calibration(controller, spec_text, "linear", runs=6, steps=100, seed=4)
    n, q = len(d), 0.999
    eps = math.sqrt(math.log(2 / ALPHA) / (2 * n))
    result = recommend(d, controller, spec_text, q)
    assert DMAX * (q - eps) ** (1 / 3) <= result["Dmax"] <= DMAX * min(1.0, q + eps) ** (1 / 3)
    acc = result["box"]["acceleration"]
    assert all(DMAX * (q - eps) <= h <= DMAX + 1e-12 for h in acc)
    assert result["box"]["position"] == [0.0, 0.0, 0.0]
    assert result["box"]["velocity"] == [0.0, 0.0, 0.0]
    assert result["spec_D"]["outside_D_fraction"] == 0.0
    assert result["Dmax_design_exists"] and result["box_design_exists"]


def test_design_check_reports_a_disturbance_too_large(loaded):
    controller, spec_text = loaded
    d = np.zeros((10, 9))
    d[:, 6:] = 1.0  # √3 · 1 m/s² per step exceeds Ts·r_U = 1.37: no robust design
    result = recommend(d, controller, spec_text, 0.999)
    assert result["Dmax"] == pytest.approx(1.0)
    assert not result["Dmax_design_exists"]
    assert "robust" in result["Dmax_design_reason"]


def test_cli_writes_json_and_refuses_bad_options(tmp_path, monkeypatch, configs, cache_file):
    (tmp_path / "cache").symlink_to(cache_file.parent)  # the session build: a cache hit
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    out = tmp_path / "cal.json"
    spec = str(configs / "phantom4pro.yaml")
    res = runner.invoke(app, ["calibrate", spec, "--sim", "linear", "--runs", "2",
                              "--steps", "30", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    assert data["samples"] == 60 and data["sim"] == "linear"
    assert data["Dmax"] <= DMAX + 1e-12
    for bad in (
        ["--quantile", "1.5"], ["--runs", "0"], ["--sim", "gazebo"],
        ["--residual", "--sim", "linear"], ["--residual", "--margin", "0.5"],
        ["--residual", "--workers", "0"],
    ):  # fmt: skip
        res = runner.invoke(app, ["calibrate", spec, *bad])
        assert res.exit_code == 2
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: --")


# --- the residual calibration (ccgmpc.sim.calibration) on synthetic flights ---

TS = 0.1


def _triple_A(ts: float = TS) -> np.ndarray:
    """The triple integrator of eq. 4.3 per axis, three axes, x = [p; v; a]."""
    one = np.array([[1.0, ts, ts**2 / 2], [0.0, 1.0, ts], [0.0, 0.0, 1.0]])
    return np.kron(one, np.eye(3))


GROUPS = {"position": (0, 1, 2), "velocity": (3, 4, 5), "acceleration": (6, 7, 8)}


def test_external_acceleration_is_the_closed_form_least_squares():
    from ccgmpc.sim.calibration import external_acceleration

    rng = np.random.default_rng(3)
    d = rng.normal(size=(20, 9))
    y = external_acceleration(d, _triple_A(), (6, 7, 8))
    # min_w Σ (dp − Ts²/2 w)² + (dv − Ts w)²  ⇒  w = (Ts²/2 dp + Ts dv) / (Ts⁴/4 + Ts²)
    expected = (TS**2 / 2 * d[:, 0:3] + TS * d[:, 3:6]) / (TS**4 / 4 + TS**2)
    np.testing.assert_allclose(y, expected, rtol=1e-12, atol=1e-12)
    w = np.array([0.3, -1.1, 0.7])  # a constant external acceleration moves x by E w
    E = np.vstack([TS**2 / 2 * np.eye(3), TS * np.eye(3), np.zeros((3, 3))])
    np.testing.assert_allclose(external_acceleration(E @ w, _triple_A(), (6, 7, 8))[0], w)


def _sample(rng, label, ticks):
    from ccgmpc.sim.calibration import FlightSample

    return FlightSample(
        label, rng.normal(scale=0.01, size=(ticks, 9)), rng.normal(scale=0.1, size=(ticks, 9)),
        np.cumsum(rng.normal(scale=0.05, size=(ticks, 3)), axis=0), 1,
    )  # fmt: skip


def _filtered_step(y, gain):
    """max |ŷ_{k+1} − ŷ_k| of the low-pass ŷ_{k+1} = ŷ_k + λ (y_k − ŷ_k), ŷ_0 = y_0, by a loop."""
    prev, worst = float(y[0]), 0.0
    for k in range(1, len(y)):
        now = prev + gain * (float(y[k - 1]) - prev)
        worst, prev = max(worst, abs(now - prev)), now
    return worst


def test_low_pass_of_a_step_is_the_geometric_closed_form():
    from ccgmpc.sim.calibration import low_pass

    lam, c = 0.3, np.array([2.0, -1.0, 0.5])
    y = np.vstack([np.zeros(3), np.repeat(c[None], 29, axis=0)])
    k = np.arange(30)[:, None]
    expected = np.where(k >= 1, c * (1 - (1 - lam) ** np.maximum(k - 1, 0)), 0.0)
    np.testing.assert_allclose(low_pass(y, lam), expected, rtol=1e-12, atol=1e-15)


def test_calibration_box_rate_and_bound_against_loops():
    from ccgmpc.sim.calibration import Calibration

    rng = np.random.default_rng(7)
    samples = [_sample(rng, "a", 30), _sample(rng, "b", 45)]
    samples[1].external[:] += 50.0  # the jump between flights is no per-tick change
    m = 1.3
    cal = Calibration.of(samples, GROUPS, m)
    worst = [max(abs(s.residual[k, i]) for s in samples for k in range(len(s.residual)))
             for i in range(9)]  # fmt: skip
    step = max(_filtered_step(s.external[:, i], 0.3) for s in samples for i in range(3))
    d_a = [max(abs(s.realised[k, i]) for s in samples for k in range(len(s.realised)))
           for i in range(6, 9)]  # fmt: skip
    assert cal.rate == pytest.approx(m * step, rel=1e-12)
    assert cal.bound == pytest.approx(m * max(abs(v) for s in samples for v in s.external.flat))
    assert cal.box["position"] == pytest.approx([m * w for w in worst[0:3]], rel=1e-12)
    assert cal.box["velocity"] == pytest.approx([m * w for w in worst[3:6]], rel=1e-12)
    expected_a = [max(m * worst[6 + i], m * d_a[i] + m * step) for i in range(3)]
    assert cal.box["acceleration"] == pytest.approx(expected_a, rel=1e-12)
    assert (cal.flights, cal.ticks, cal.fallback_ticks) == (2, 75, 2)
    fragment = cal.fragment()["disturbance"]
    assert fragment["estimate"] == {"bound": cal.bound, "rate": cal.rate}
    assert fragment["box"]["velocity"] == cal.box["velocity"]


def test_calibration_refuses_no_flights_and_a_margin_below_one():
    from ccgmpc.sim.calibration import Calibration

    with pytest.raises(ValueError, match="no calibration flights"):
        Calibration.of([], GROUPS)
    with pytest.raises(ValueError, match="margin"):
        Calibration.of([_sample(np.random.default_rng(0), "a", 3)], GROUPS, 0.9)


def test_hover_mission_starts_at_the_offset_inside_its_geofence():
    from ccgmpc.flight.mission import parse_mission
    from ccgmpc.sim.calibration import HOVER_ALTITUDE, hover_mission_text

    offset = np.array([1.5, -2.25, 0.75, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0])
    mission = parse_mission(hover_mission_text(offset, 40), "hover")
    np.testing.assert_allclose(mission.path_ned()[0], [1.5, -2.25, 0.75 - HOVER_ALTITUDE])
    np.testing.assert_allclose(mission.path_ned()[1], [0.0, 0.0, -HOVER_ALTITUDE])
    assert mission.max_ticks == 40


class _PlantOptions(Exception):
    """Raised by the stand-in plant factory with the options it was given."""


def test_residual_flights_go_to_the_vehicle_and_inner_loop_asked_for(cache_file, monkeypatch):
    """``calibrate --residual --vehicle crazyflie --no-inner``: every task carries the vehicle
    and the inner-loop choice, and fly_sample hands both to the plant (it flew rotorpy's
    Phantom with the inner loop on whatever was asked)."""
    import ccgmpc.flight.loop as loop
    from ccgmpc.sim.calibration import calibration_tasks, fly_sample

    tasks = calibration_tasks(
        str(cache_file), [], ["none"], [0], 1, (1.5, 0.05), (20, 20, 2, 2),
        vehicle="crazyflie", inner=False,
    )  # fmt: skip
    assert len(tasks) == 1 and tasks[0][-2:] == ("crazyflie", False)

    def fake_plant(name, context):
        raise _PlantOptions(name, dict(context.options))

    monkeypatch.setattr(loop, "make_plant", fake_plant)
    with pytest.raises(_PlantOptions) as seen:
        fly_sample(*tasks[0])
    assert seen.value.args == ("rotorpy", {"vehicle": "crazyflie", "wind": "none", "inner": "off"})
