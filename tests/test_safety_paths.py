"""Paths that refuse or warn, run on purpose: a compiled problem that disagrees with cvxpy,
a certificate with failed claims, and the figures the CLI writes on request."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.data.certificate import Certificate, Claim
from ccgmpc.offline import compile as cc
from ccgmpc.offline.pipeline import BuildError, build

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
TOY = CONFIGS / "thesis_toy2d.yaml"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def toy_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The thesis-mode build of the 2-D toy spec (fractions of a second)."""
    return build(TOY, "thesis", tmp_path_factory.mktemp("toy")).path


def _corrupt(field: str, change: float) -> Callable[..., object]:
    """compile_problem with ``change`` added to the first entries of the problem's ``field``."""
    original = cc.compile_problem

    def compile_problem(*args: object, **kwargs: object) -> object:
        conic = original(*args, **kwargs)
        value = getattr(conic, field)
        bumped = value.copy()
        bumped[: conic.n_u * 4] += change
        return dataclasses.replace(conic, **{field: bumped})

    return compile_problem


@pytest.mark.parametrize(
    ("field", "change", "why"),
    [("q", 50.0, r"\|du\(0\)\| = "), ("b0", -5.0, r"disagrees with cvxpy|no feasible state")],
)
def test_build_refuses_conic_data_that_disagrees_with_cvxpy(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, field: str, change: float, why: str
) -> None:
    monkeypatch.setattr(cc, "compile_problem", _corrupt(field, change))
    with pytest.raises(BuildError, match=why) as err:
        build(TOY, "thesis", tmp_path)
    assert "\n" not in str(err.value)
    assert not list(tmp_path.glob("*.h5")), "nothing is written after a failed verification"


def test_build_command_reports_the_parity_failure_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(cc, "compile_problem", _corrupt("q", 50.0))
    result = CliRunner().invoke(
        app, ["build", str(TOY), "--mode", "thesis", "--cache-dir", str(tmp_path)]
    )
    assert result.exit_code == 2
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "disagrees with cvxpy" in errors[0]
    assert "Traceback" not in result.output


def test_not_certified_rendering_names_every_failed_claim() -> None:
    claims = (
        Claim.from_margin("spec.drift", "D_a ⊆ Ts·U", "vertex enumeration", -0.26),
        Claim.from_margin("terminal.rpi", "A_cl F ⊕ D ⊆ F", "support functions", -1e-3),
        Claim.from_margin("terminal.in_X", "F ⊆ X", "support functions", 0.4),
        Claim.from_margin("terminal.K_in_U", "−K F ⊆ U", "norm bound", -0.8),
    )
    cert = Certificate("thesis", "none", claims, ("thesis mode: no disturbance",))
    assert not cert.valid and not cert.robust
    assert cert.summary() == (
        "NOT CERTIFIED (thesis mode): failed spec.drift, terminal.rpi, terminal.K_in_U"
    )
    lines = cert.lines()
    assert lines[0] == cert.summary()
    marks = [line.split("]")[0].strip() for line in lines[1:5]]
    assert marks == ["[FAIL", "[FAIL", "[PASS", "[FAIL"]
    assert "margin -2.600e-01" in lines[1] and lines[-1] == "  note: thesis mode: no disturbance"
    assert Certificate.from_json(cert.to_json()) == cert


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC)
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_sets_command_writes_the_plot(tmp_path: Path) -> None:
    out = tmp_path / "figs" / "sets.png"
    result = CliRunner().invoke(
        app, ["sets", str(CONFIGS / "phantom4pro.yaml"), "--plot", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in " ".join(result.output.split())
    width, height = _png_size(out)
    assert 800 <= width <= 3000 and 400 <= height <= 3000
    assert "ρ(A_cl)" in result.output


def test_run_command_writes_the_plot(tmp_path: Path, toy_cache: Path) -> None:
    out = tmp_path / "run.png"
    result = CliRunner().invoke(
        app, ["run", str(toy_cache), "--start", "interior", "--steps", "6", "--plot", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in " ".join(result.output.split())
    assert "constraint violations: 0" in result.output
    width, height = _png_size(out)
    assert 400 <= width <= 2000 and 300 <= height <= 1500
    assert np.prod([width, height]) > 2e5
