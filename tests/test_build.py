"""The build pipeline and the ``build`` / ``info`` commands, with a hand-made design."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from test_compile import hand_design, small_spec_text
from typer.testing import CliRunner

import ccgmpc.design.designer
from ccgmpc.cli import app
from ccgmpc.data.artifacts import SCHEMA_VERSION
from ccgmpc.data.design import Design
from ccgmpc.data.reader import read_artifacts
from ccgmpc.design.model import Model
from ccgmpc.design.spec import SpecError
from ccgmpc.offline.pipeline import BuildError, build

STAGES = ["spec", "model", "design", "compile", "verify", "compact", "write"]


@pytest.fixture
def designs(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Replace make_design by the hand-made nominal design; record the modes asked for."""
    calls: list[str] = []

    def fake(model: Model, mode: str = "robust", **options: object) -> Design:
        calls.append(mode)
        return hand_design(model, mode)

    monkeypatch.setattr(ccgmpc.design.designer, "make_design", fake, raising=False)
    return calls


@pytest.fixture
def spec(tmp_path: Path) -> Path:
    path = tmp_path / "ti1.yaml"
    path.write_text(small_spec_text(axes=1))
    return path


def test_build_then_hit_then_force(spec: Path, tmp_path: Path, designs: list[str]) -> None:
    events: list[tuple[str, float | None]] = []
    cache = tmp_path / "cache"
    first = build(spec, "thesis", cache, progress=lambda s, t: events.append((s, t)))
    assert not first.cache_hit and first.rebuilt_because is None
    assert first.path.parent == cache and first.path.is_file()
    assert list(first.timings) == STAGES
    assert [s for s, t in events if t is None] == STAGES
    assert all(t >= 0 for s, t in events if t is not None)
    # thesis family j = 0..(n_horizons−1)·N, each verified at its central point and two samples
    assert [i for i, _, _ in first.parity] == list(range(4))
    assert all(du <= 1e-6 * 10.0 and n == 3 for _, du, n in first.parity)
    assert read_artifacts(first.path).mode == "thesis"

    second = build(spec, "thesis", cache)
    assert second.cache_hit and second.path == first.path
    assert list(second.timings) == ["spec"] and designs == ["thesis"]

    forced = build(spec, "thesis", cache, force=True)
    assert not forced.cache_hit and forced.rebuilt_because == "--force"
    assert designs == ["thesis", "thesis"]


def test_spec_change_gives_new_file(spec: Path, tmp_path: Path, designs: list[str]) -> None:
    first = build(spec, "robust", tmp_path)
    spec.write_text(small_spec_text(axes=1, Q=500.0))
    second = build(spec, "robust", tmp_path)
    assert not second.cache_hit and second.path != first.path
    assert second.artifacts.Q[0, 0] == 500.0 and read_artifacts(first.path).Q[0, 0] == 1000.0
    assert [p.index for p in second.artifacts.problems] == list(range(1, 7))


def test_unreadable_cache_is_rebuilt(spec: Path, tmp_path: Path, designs: list[str]) -> None:
    first = build(spec, "thesis", tmp_path)
    with h5py.File(first.path, "r+") as f:
        f["meta"].attrs["schema_version"] = 0
    again = build(spec, "thesis", tmp_path)
    assert not again.cache_hit and "schema 0" in (again.rebuilt_because or "")
    assert read_artifacts(again.path).schema_version == SCHEMA_VERSION


def test_bad_spec_fails_before_any_computation(tmp_path: Path, designs: list[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(small_spec_text(axes=1).replace("N: 3", "N: -3"))
    with pytest.raises(SpecError, match=r"controller\.N"):
        build(bad, "thesis", tmp_path)
    with pytest.raises(BuildError, match="no such spec file"):
        build(tmp_path / "missing.yaml", "thesis", tmp_path)
    with pytest.raises(BuildError, match="unknown mode"):
        build(bad, "fancy", tmp_path)  # type: ignore[arg-type]
    assert designs == [] and list(tmp_path.glob("*.h5")) == []


def test_cli_build_and_info(spec: Path, tmp_path: Path, designs: list[str]) -> None:
    runner = CliRunner()
    cache = tmp_path / "c"
    args = ["build", str(spec), "--mode", "thesis", "--cache-dir", str(cache), "--no-codegen"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    out = result.output.strip().splitlines()
    path = Path(out[-1])
    assert path.is_file() and path.parent == cache
    assert "certified WITHOUT disturbance only" in result.output
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and "cache hit" in again.output
    assert again.output.strip().splitlines()[-1] == str(path)

    info = runner.invoke(app, ["info", str(path)])
    assert info.exit_code == 0 and "sequence[6]" in info.output
    as_json = runner.invoke(app, ["info", str(path), "--json"])
    data = json.loads(as_json.output)
    assert data["mode"] == "thesis" and len(data["problems"]) == 4
    assert data["path"] == str(path)
    from ccgmpc.runtime.polish import compiled_library

    engine = "compiled (C)" if compiled_library()[0] is not None else "numpy"
    assert data["polish"].startswith(f"on by default, {engine}")
    assert f"polish: on by default, {engine}" in info.output


def test_cli_refuses_bad_input(tmp_path: Path, designs: list[str]) -> None:
    runner = CliRunner()
    bad = tmp_path / "bad.yaml"
    bad.write_text("system: [")
    for args in (
        ["build", str(bad), "--cache-dir", str(tmp_path)],
        ["build", str(tmp_path / "missing.yaml")],
        ["info", str(tmp_path / "missing.h5")],
        ["info", str(bad)],
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.output)


def test_info_reports_the_handover_tolerance_the_runtime_certifies(cache_file: Path) -> None:
    """``ccgmpc info`` prints τ_c when the runtime will hand over, and says the MPC keeps
    every tick when no τ_c can be certified; both sides against the runtime's own decision
    at the terminal set's centre, whose MPC tick then says why."""
    from dataclasses import replace

    from ccgmpc.cli.design import build_facts
    from ccgmpc.cli.render import handover_line
    from ccgmpc.runtime import Controller
    from ccgmpc.runtime.checks import MembershipSolver
    from ccgmpc.runtime.handover_decision import HandoverDecision

    runner = CliRunner()
    data = json.loads(runner.invoke(app, ["info", str(cache_file), "--json"]).output)
    tau = data["handover"]["tolerance"]
    limit = Controller.load(cache_file).handover_constants().limit
    assert tau is not None and 0 < tau < 1e-3
    assert abs((1.0 + tau) - limit) <= 2 * np.finfo(float).eps
    assert f"τ_c = {tau:.3g}" in handover_line(data["handover"])

    a = read_artifacts(cache_file)
    F, closed_loop = a.design.terminal, (a.A, a.B, a.K)
    exact = MembershipSolver(F)
    assert HandoverDecision(F, a.design.handover, closed_loop).contains(F.c, exact)
    none = replace(a.design.handover, tol=-1.0)
    facts = build_facts(replace(a, design=replace(a.design, handover=none)))
    assert facts["handover"]["tolerance"] is None
    assert "the MPC keeps every tick" in handover_line(facts["handover"])
    assert not HandoverDecision(F, none, closed_loop).contains(F.c, exact)
    inside = Controller.load(cache_file).step(F.c)
    assert inside.mode == "lqr"
    kept = Controller.from_artifacts(replace(a, design=replace(a.design, handover=none)))
    res = kept.step(F.c)
    assert res.mode == "mpc" and "no LQR handover tolerance τ_c" in res.reason
