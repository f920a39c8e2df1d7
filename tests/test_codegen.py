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
import scipy.sparse as sp
from test_compile import small_spec_text
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.data.codegen_layout import codegen_dir, library_name, verify_generated
from ccgmpc.data.conic import clarabel_settings
from ccgmpc.data.reader import read_artifacts
from ccgmpc.offline.codegen import codegen_available, run_codegen
from ccgmpc.offline.pipeline import build
from ccgmpc.runtime.backends import _ClarabelBackend
from ccgmpc.runtime.controller import Controller
from ccgmpc.runtime.generated import GeneratedSolver, _GeneratedBackend
from ccgmpc.runtime.ladder import LadderBackend

UNAVAILABLE = codegen_available()


@pytest.fixture
def no_dense_solver(monkeypatch: pytest.MonkeyPatch) -> None:
    """``solver="auto"`` as on a machine without the compiled dense solver, which it would
    otherwise prefer: these tests are about choosing between generated and Clarabel."""
    import ccgmpc.runtime.ipm as ipm

    def missing() -> tuple[None, str]:
        return None, "disabled in this test"

    monkeypatch.setattr(ipm, "compiled_library", missing)


needs_codegen = pytest.mark.skipif(
    UNAVAILABLE is not None, reason=f"generated solvers cannot be built here: {UNAVAILABLE}"
)
TIGHT = {"abstol": 1e-10, "reltol": 1e-10}
"""Generated-solver tolerances for the residual checks."""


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


def _symmetric(P: sp.spmatrix) -> sp.csc_matrix:
    """P from its upper triangle (the stored form may hold only that)."""
    U = sp.triu(P, format="csc")
    return (U + U.T - sp.diags(U.diagonal())).tocsc()


def _cone_violation(problem, s: np.ndarray) -> float:
    """How far s is outside K, computed from the cone list."""
    worst, row = 0.0, 0
    for kind, dim in problem.cones:
        sk = s[row : row + dim]
        if kind == "zero":
            worst = max(worst, float(np.abs(sk).max()))
        elif kind == "nonneg":
            worst = max(worst, float(-sk.min()))
        else:
            worst = max(worst, float(np.linalg.norm(sk[1:]) - sk[0]))
        row += dim
    return worst


@needs_codegen
def test_generated_matches_portable_on_interior_and_boundary_states(generated: Path) -> None:
    """On every index, interior and boundary states: the same feasibility verdict as
    Clarabel (a different solver), a solution feasible to 1e-7 and an objective no worse
    than Clarabel's by 1e-7 (relative), all computed here from P, q, A, b and the cones.

    u(0) itself is determined only to about 1e-5 by either solver at these tolerances
    (the cost is flat in u); exact agreement of u(0) is the polish's job (next test)."""
    a = read_artifacts(generated)
    libraries, reason = verify_generated(generated, a.problems)
    assert libraries is not None, reason
    rng = np.random.default_rng(7)
    compared = generated_used = 0
    for p in a.problems:
        P = _symmetric(p.P)
        fast = LadderBackend(
            _GeneratedBackend(p, GeneratedSolver(libraries[p.index], TIGHT)),
            _ClarabelBackend(p, clarabel_settings(None)),
        )
        reference = _ClarabelBackend(p, clarabel_settings(None))
        for x in _states(a.design.sequence[p.index], rng):
            b = p.b(x)
            ok, words, z, _ = fast.solve(b)
            ok_ref, _, z_ref, _ = reference.solve(b)
            assert ok == ok_ref, (p.index, words)
            if not ok:
                continue
            compared += 1
            generated_used += fast.last_used == "generated"
            z, z_ref = np.asarray(z), np.asarray(z_ref)
            scale = max(1.0, float(np.abs(b).max()))
            assert _cone_violation(p, b - p.A @ z) <= 1e-7 * scale
            f, f_ref = (0.5 * v @ (P @ v) + p.q @ v for v in (z, z_ref))
            assert f <= f_ref + 1e-7 * max(1.0, abs(f_ref)), (p.index, f, f_ref)
    assert compared >= 60
    assert generated_used >= 0.75 * compared


@needs_codegen
def test_generated_duals_satisfy_the_kkt_conditions(generated: Path) -> None:
    """The dual the backend exposes (Clarabel row order, read by the polish) is QOCO's
    (y, z) mapped back: stationarity, dual cone membership and complementarity hold,
    computed here from P, q, A and the cones directly."""
    a = read_artifacts(generated)
    libraries, _ = verify_generated(generated, a.problems)
    assert libraries is not None
    rng = np.random.default_rng(11)
    for p in a.problems:
        backend = _GeneratedBackend(p, GeneratedSolver(libraries[p.index], TIGHT))
        for x in _states(a.design.sequence[p.index], rng)[::4]:
            b = p.b(x)
            ok, _, z, _ = backend.solve(b)
            if not ok:
                continue
            y, s = backend.dual, b - p.A @ z
            scale = max(1.0, float(np.abs(p.q).max()), float(np.abs(b).max()))
            assert np.abs(_symmetric(p.P) @ z + p.q + p.A.T @ y).max() <= 1e-7 * scale
            row = 0
            for kind, dim in p.cones:
                yk, sk = y[row : row + dim], s[row : row + dim]
                if kind == "nonneg":
                    assert yk.min() >= -1e-8 and sk.min() >= -1e-8
                elif kind == "soc":
                    assert yk[0] >= np.linalg.norm(yk[1:]) - 1e-8
                    assert sk[0] >= np.linalg.norm(sk[1:]) - 1e-8
                if kind != "zero":
                    assert abs(float(sk @ yk)) <= 1e-7 * scale
                row += dim


@needs_codegen
def test_polished_answers_of_both_backends_agree(generated: Path) -> None:
    """Where the active-set polish certifies both answers, the generated and the portable
    backend apply the same KKT point: u(0) equal to 1e-9."""
    fast = Controller.load(generated, solver="generated")
    portable = Controller.load(generated, solver="clarabel")
    rng = np.random.default_rng(5)
    J = fast.sequence_length
    both = []
    for k in range(J):
        for x in _states(fast.sequence[J - k], rng):
            one, two = fast.step(x, k), portable.step(x, k)
            if one.mode == "mpc" and one.polished and two.polished and one.index == two.index:
                both.append(float(np.abs(one.u - two.u).max()))
    assert len(both) >= 5
    assert max(both) <= 1e-9


@needs_codegen
def test_load_picks_the_generated_backend_and_steps_like_the_portable_one(
    generated: Path, no_dense_solver: None
) -> None:
    """Without the dense interior-point solver, ``solver="auto"`` takes the generated ones."""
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
def test_tampered_or_missing_library_falls_back_to_portable(
    copied: Path, no_dense_solver: None
) -> None:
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
def test_a_changed_manifest_is_refused(copied: Path, no_dense_solver: None) -> None:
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
    spec_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_dense_solver: None
) -> None:
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    assert codegen_available() is not None
    result = CliRunner().invoke(
        app, ["build", str(spec_file), "--cache-dir", str(tmp_path), "--codegen"]
    )
    assert result.exit_code == 0, result.output
    path = Path(result.output.strip().splitlines()[-1])
    assert "the controller uses its other backends" in result.output
    assert not codegen_dir(path).exists()
    ctrl = Controller.load(path)
    assert ctrl.solver == "clarabel" and "no generated solvers" in ctrl.backend_note
    info = CliRunner().invoke(app, ["info", str(path)])
    assert "backend: portable" in info.output


@needs_codegen
def test_a_failing_compiler_is_one_line_and_leaves_nothing_behind(
    generated: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / generated.name
    shutil.copy2(generated, target)
    stale = codegen_dir(target).with_name(f".{codegen_dir(target).name}.dead")
    stale.mkdir(parents=True)
    (stale / ".lock").touch()  # left by a build that was killed: nobody holds the lock
    monkeypatch.setenv("CC", "false")
    note = run_codegen(target, read_artifacts(target).problems[:1], required=True)
    assert note.startswith("generated solvers failed") and "\n" not in note
    assert not codegen_dir(target).exists()
    assert list(codegen_dir(target).parent.glob("*")) == []
