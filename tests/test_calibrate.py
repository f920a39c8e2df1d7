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
    for bad in (["--quantile", "1.5"], ["--runs", "0"], ["--sim", "gazebo"]):
        res = runner.invoke(app, ["calibrate", spec, *bad])
        assert res.exit_code == 2
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: --")
