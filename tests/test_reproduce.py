"""The thin entry point scripts/reproduce_thesis.py end to end, and the toy study at 400 samples."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from ccgmpc.studies.common import TOY_CFG, polygon_area

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_thesis.py"


def test_entry_point_writes_the_report(tmp_path: Path) -> None:
    """Study 1 through the script's own CLI: the Markdown report with the table numbers."""
    res = subprocess.run(
        [sys.executable, str(SCRIPT), "--only", "1", "--repeats", "1", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    text = (tmp_path / "thesis-reproduction.md").read_text()
    assert "| Table 5.1 F_s generators | 39 | 39 |" in text
    assert "| Table 5.2 X_12 generators (from F_∞) | 30 147 | 30,147 |" in text
    assert "--only 1 --repeats 1" in text and "DESIGN" not in text


def test_entry_point_rejects_bad_runs() -> None:
    res = subprocess.run(
        [sys.executable, str(SCRIPT), "--runs", "0"], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 2 and "--runs must be positive" in res.stderr
    assert "Traceback" not in res.stderr


def test_toy_conservatism_near_thesis_32_percent() -> None:
    """The thesis' 32 % (Fig. 5.7): the share of 400 points sampled uniformly in the CZ
    reading of the toy's X_J that fall outside the exact CCG X_J, and the exact area gap of
    the two outlines; with an ℓ∞ input set the two regions coincide (about 7 s, in CI)."""
    from ccgmpc.design.model import build_model
    from ccgmpc.design.spec import load_spec
    from ccgmpc.plotting import outline
    from ccgmpc.studies.conservatism import rejection_fraction, toy_sequences

    toy = build_model(load_spec(TOY_CFG))
    J = toy.N * toy.n_horizons
    ccg, cz = toy_sequences(toy, U_linf=False)
    acc, out, _ = rejection_fraction(cz[J], ccg[J], 400, np.random.default_rng(0))
    area = 1 - polygon_area(outline(ccg[J], (0, 1), 360)) / polygon_area(
        outline(cz[J], (0, 1), 360)
    )
    assert acc == 400
    assert 0.25 < out / acc < 0.40  # thesis ≈ 32 %; 400 samples give ±2.3 % standard error
    assert 0.30 < area < 0.34
    ccg_b, cz_b = toy_sequences(toy, U_linf=True)  # ℓ∞ input set: the regions coincide
    _, out_b, _ = rejection_fraction(cz_b[J], ccg_b[J], 100, np.random.default_rng(1))
    assert out_b == 0
