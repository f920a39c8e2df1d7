"""Smoke test of scripts/reproduce_thesis.py: the toy conservatism study with real numbers."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_thesis.py"


def _script():
    spec = importlib.util.spec_from_file_location("reproduce_thesis", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_toy_conservatism_near_thesis_32_percent():
    rt = _script()
    from ccgmpc.design.model import build_model
    from ccgmpc.design.spec import load_spec

    toy = build_model(load_spec(rt.TOY_CFG))
    J = toy.N * toy.n_horizons
    ccg, cz = rt.toy_sequences(toy, U_linf=False)
    acc, out, _ = rt.rejection_fraction(cz[J], ccg[J], 400, np.random.default_rng(0))
    area = 1 - rt.polygon_area(rt.outline(ccg[J], (0, 1), 360)) / rt.polygon_area(
        rt.outline(cz[J], (0, 1), 360)
    )
    assert acc == 400
    assert 0.25 < out / acc < 0.40  # thesis ≈ 32 %; 400 samples give ±2.3 % standard error
    assert 0.30 < area < 0.34
    # with an ℓ∞ input set the two regions coincide (thesis Fig 5.7b)
    ccg_b, cz_b = rt.toy_sequences(toy, U_linf=True)
    _, out_b, _ = rt.rejection_fraction(cz_b[J], ccg_b[J], 100, np.random.default_rng(1))
    assert out_b == 0


@pytest.mark.slow
def test_ray_extent_matches_box():
    rt = _script()
    from ccgmpc.sets import CCG

    box = CCG.box([2.0, 1.0])
    lo, hi = rt.ray_extent(box, np.zeros(2), np.array([1.0, 0.0]), 10.0)
    assert lo == pytest.approx(-2.0, abs=1e-6) and hi == pytest.approx(2.0, abs=1e-6)
