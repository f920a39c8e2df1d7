"""The generated backend (QOCOGEN C solvers through ctypes) against the portable one.

One small build (1 axis, 6 problems) is generated and compiled once per session.
Everything that needs a compiler and qocogen is skipped, with the reason, when
either is missing; the no-compiler path itself is tested with a bogus ``CC``.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from test_compile import small_spec_text
from typer.testing import CliRunner

from ccgmpc.build.codegen import codegen_available, run_codegen
from ccgmpc.build.pipeline import PARITY_TOL, build
from ccgmpc.cli import app
from ccgmpc.data.conic import clarabel_settings
from ccgmpc.runtime.backends import PRECISE_CLARABEL, _ClarabelBackend
from ccgmpc.runtime.cache import read_artifacts
from ccgmpc.runtime.controller import Controller
from ccgmpc.runtime.generated import (
    GeneratedSolver,
    LadderBackend,
    _GeneratedBackend,
    codegen_dir,
    library_name,
    verify_generated,
)

UNAVAILABLE = codegen_available()
needs_codegen = pytest.mark.skipif(
    UNAVAILABLE is not None, reason=f"generated solvers cannot be built here: {UNAVAILABLE}"
)
TIGHT = {"abstol": 1e-10, "reltol": 1e-10}
"""Generated-solver tolerances at which u(0) is comparable with Clarabel's precise settings."""


@pytest.fixture(scope="session")
def spec_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "ti1.yaml"
    path.write_text(small_spec_text(1))
    return path


@pytest.fixture(scope="session")
def generated(spec_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small robust build with its generated solvers (compiled once per session)."""
    if UNAVAILABLE is not None:
        pytest.skip(f"generated solvers cannot be built here: {UNAVAILABLE}")
    report = build(spec_file, "robust", tmp_path_factory.mktemp("cache"), codegen=True)
    assert report.codegen.startswith("generated solvers:"), report.codegen
    return report.path


@pytest.fixture
def copied(generated: Path, tmp_path: Path) -> Iterator[Path]:
    """A private copy of the cache file and its generated solvers, free to damage."""
    target = tmp_path / generated.name
    shutil.copy2(generated, target)
    shutil.copytree(codegen_dir(generated).parent, codegen_dir(target).parent)
    yield target


def _states(region, rng: np.random.Generator) -> list[np.ndarray]:
    """Interior samples plus boundary points (support points pulled in by 1e-6)."""
    centre = region.center_point()
    inner = list(region.sample(6, rng=rng))
    rim = [
        centre + (1 - 1e-6) * (region.support_point(d) - centre)
        for d in rng.standard_normal((6, region.dim))
    ]
    return inner + rim


@needs_codegen
def test_generated_matches_portable_on_interior_and_boundary_states(generated: Path) -> None:
    """u(0) of the generated solver equals Clarabel's (a different solver, precise
    settings) to PARITY_TOL·max(1, r_U) on every index, interior and boundary."""
    a = read_artifacts(generated)
    libraries, reason = verify_generated(generated, a.problems)
    assert libraries is not None, reason
    tol = PARITY_TOL * max(1.0, a.U.norm_bound())
    rng = np.random.default_rng(7)
    compared = generated_used = 0
    for p in a.problems:
        fast = LadderBackend(
            _GeneratedBackend(p, GeneratedSolver(libraries[p.index], TIGHT)),
            _ClarabelBackend(p, clarabel_settings(PRECISE_CLARABEL)),
        )
        reference = _ClarabelBackend(p, clarabel_settings(PRECISE_CLARABEL))
        for x in _states(a.design.sequence[p.index], rng):
            b = p.b(x)
            ok, words, z, _ = fast.solve(b)
            ok_ref, _, z_ref, _ = reference.solve(b)
            assert ok == ok_ref, (p.index, words)
            if not ok:
                continue
            compared += 1
            generated_used += fast.last_used == "generated"
            du = np.abs(p.first_input(np.asarray(z)) - p.first_input(np.asarray(z_ref))).max()
            assert du <= tol, (p.index, x, du)
    assert compared >= 60
    assert generated_used >= 0.75 * compared


@needs_codegen
def test_load_picks_the_generated_backend_and_steps_like_the_portable_one(
    generated: Path,
) -> None:
    fast = Controller.load(generated)
    portable = Controller.load(generated, solver="clarabel")
    assert fast.solver == "generated" and "verified" in fast.backend_note
    assert portable.solver == "clarabel"
    r_u = max(1.0, fast.U.norm_bound())
    rng = np.random.default_rng(3)
    J = fast.sequence_length
    for k in range(J):
        for x in _states(fast.sequence[J - k], rng)[::3]:
            one, two = fast.step(x, k), portable.step(x, k)
            assert (one.mode, one.index) == (two.mode, two.index), (one.status, two.status)
            # default tolerances on both sides (1e-8): u(0) agrees to their accuracy
            assert np.abs(one.u - two.u).max() <= 1e-4 * r_u
    info = CliRunner().invoke(app, ["info", str(generated)])
    assert info.exit_code == 0 and "backend: generated" in info.output


@needs_codegen
def test_infeasible_index_is_decided_by_clarabel(generated: Path) -> None:
    """QOCO cannot certify infeasibility: the ladder backend hands the index to Clarabel."""
    a = read_artifacts(generated)
    libraries, _ = verify_generated(generated, a.problems)
    assert libraries is not None
    p1 = next(p for p in a.problems if p.index == 1)
    outer = a.design.sequence[-1]
    x = next(x for x in outer.sample(200, rng=0) if a.design.sequence[1].membership_depth(x) > 1.05)
    ladder = LadderBackend(
        _GeneratedBackend(p1, GeneratedSolver(libraries[1])),
        _ClarabelBackend(p1, clarabel_settings(None)),
    )
    ok, words, _, _ = ladder.solve(p1.b(x))
    direct = _ClarabelBackend(p1, clarabel_settings(None)).solve(p1.b(x))
    assert not ok and ladder.last_used == "clarabel"
    assert words.startswith(direct[1]) and "Clarabel" in words


@needs_codegen
def test_tampered_or_missing_library_falls_back_to_portable(copied: Path) -> None:
    lib = codegen_dir(copied) / library_name(1)
    data = bytearray(lib.read_bytes())
    data[len(data) // 2] ^= 0x01
    lib.write_bytes(bytes(data))
    ctrl = Controller.load(copied)
    assert ctrl.solver == "clarabel" and "SHA-256" in ctrl.backend_note
    with pytest.warns(RuntimeWarning, match="SHA-256"):
        Controller.load(copied, solver="generated")
    S3 = ctrl.sequence[3]
    x = S3.center_point() + (1 - 1e-6) * (S3.support_point(np.ones(S3.dim)) - S3.center_point())
    step = ctrl.step(x, ctrl.sequence_length - 3)
    assert step.mode == "mpc" and step.index == 3
    info = CliRunner().invoke(app, ["info", str(copied)])
    assert info.exit_code == 0 and "backend: portable" in info.output

    lib.unlink()
    assert "missing" in Controller.load(copied).backend_note


@needs_codegen
def test_a_changed_manifest_is_refused(copied: Path) -> None:
    manifest = codegen_dir(copied) / "manifest.json"
    manifest.write_text(manifest.read_text().replace('"flags"', '"flags" '))
    ctrl = Controller.load(copied)
    assert ctrl.solver == "clarabel" and "digest in the cache file" in ctrl.backend_note


@needs_codegen
def test_the_cache_file_stays_intact_after_codegen(generated: Path) -> None:
    """The manifest digest is added under /codegen and the cache file still reads
    (its own integrity checks, where present, pass)."""
    a = read_artifacts(generated)
    assert len(a.problems) == 6
    assert run_codegen(generated, a.problems).startswith("generated solvers up to date")


def test_without_a_compiler_the_build_succeeds_portable(
    spec_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    assert codegen_available() is not None
    result = CliRunner().invoke(
        app, ["build", str(spec_file), "--cache-dir", str(tmp_path), "--codegen"]
    )
    assert result.exit_code == 0, result.output
    path = Path(result.output.strip().splitlines()[-1])
    assert "portable backend (Clarabel) will be used" in result.output
    assert not codegen_dir(path).exists()
    ctrl = Controller.load(path)
    assert ctrl.solver == "clarabel" and "no generated solvers" in ctrl.backend_note
    info = CliRunner().invoke(app, ["info", str(path)])
    assert "backend: portable" in info.output


@needs_codegen
def test_a_failing_compiler_is_one_line_and_leaves_nothing(
    generated: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / generated.name
    shutil.copy2(generated, target)
    monkeypatch.setenv("CC", "false")
    note = run_codegen(target, read_artifacts(target).problems[:1], required=True)
    assert note.startswith("generated solvers failed") and "\n" not in note
    assert not codegen_dir(target).exists()
    assert list(codegen_dir(target).parent.glob("*")) == []
