"""The exported C library (``ccgmpc export --c``) against ``Controller.step`` on the same states.

The default build is exported and compiled once per module; the compiled ``example``
steps every state over stdin and the Python controller steps the same states.  Where
Python's answer is polished, both must pick the same mode and index and agree on u to
1e-8; every C answer in MPC mode must pass the Python
:class:`~ccgmpc.runtime.checks.SuccessorCertificate` on the exact successor of (x, u) from
the generator vector the C library certified it with (the Python arithmetic re-proves the
C library's claim), every C LQR state must lie in X_0 by the exact conic depth, and every
C input must be finite and certified in U by the Python projector.  Skipped, with the
reason, when no C compiler or no make is installed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.export import export_c
from ccgmpc.export.c_library import compiler
from ccgmpc.runtime import Controller
from ccgmpc.runtime.checks import InputProjector, SuccessorCertificate
from ccgmpc.sim.linear import start_state

pytestmark = pytest.mark.skipif(
    compiler() is None or shutil.which("make") is None,
    reason="no C compiler or make on the PATH: the exported library cannot be built",
)

PREFIX = "quad"
DU_TOL = 1e-8
SANITIZE = "-std=c99 -O0 -g -fno-omit-frame-pointer -fsanitize=address,undefined"
NON_FINITE = (np.nan, np.inf, -np.inf)


@pytest.fixture(scope="module")
def exported(cache_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export")
    report = export_c(cache_file, out, prefix=PREFIX)
    assert (out / "example").exists() and report.flash > 0 and report.ram > 0
    return out


@pytest.fixture(scope="module")
def controller(cache_file: Path) -> Controller:
    return Controller.load(cache_file, time_budget=np.inf)


@pytest.fixture(scope="module")
def pairs(controller: Controller) -> list[tuple[int, np.ndarray]]:
    """The states of :func:`states` for the default build, made once per module."""
    return states(controller, np.random.default_rng(7))


def states(c: Controller, rng: np.random.Generator) -> list[tuple[int, np.ndarray]]:
    """(k, x) pairs: per index m at the tick whose first choice is m, boundary and interior
    samples of S_m, support points pulled in by 1e-7 and pushed out by 1e-3 and 1e-1, and
    samples at random ticks; samples of X_0 and points near its boundary; huge and tiny
    states."""
    J = c.sequence_length
    out: list[tuple[int, np.ndarray]] = []
    for m in c.indices:
        S = c.sequence[m]
        centre = S.center_point()
        out += [(J - m, start_state(c, kind, rng, index=m)) for kind in ("boundary", "interior")
                for _ in range(55)]  # fmt: skip
        for scale in (1 - 1e-7, 1 + 1e-3, 1 + 1e-1):
            count = 40 if scale < 1 else 4
            for d in rng.normal(size=(count, S.dim)):
                out.append((J - m, centre + scale * (S.support_point(d) - centre)))
        out += [(int(rng.integers(0, J + 3)), start_state(c, "interior", rng, index=m))
                for _ in range(10)]  # fmt: skip
    F = c.terminal
    out += [(int(rng.integers(0, J + 1)), x) for x in F.sample(150, rng)]
    for d in rng.normal(size=(60, F.dim)):
        for scale in (1 - 1e-6, 1 + 1e-6):
            out.append((0, F.c + scale * (F.support_point(d) - F.c)))
    for big in (1e3, 1e150, 1e300, 1.7e308, 1e-300, 5e-324):
        out += [(3, big * rng.uniform(-1, 1, size=F.dim)), (0, np.full(F.dim, big))]
    return out


def run_example(
    directory: Path, pairs: list[tuple[int, np.ndarray]], *options: str
) -> list[list[str]]:
    """One line of example --verbose output per (k, x), split into words."""
    text = "".join(f"{k} " + " ".join(repr(float(v)) for v in x) + "\n" for k, x in pairs)
    run = subprocess.run(
        [str(directory / "example"), "--verbose", *options], input=text, capture_output=True,
        text=True, check=True, env={**os.environ, "ASAN_OPTIONS": "detect_leaks=0"},
    )  # fmt: skip
    assert not run.stderr, run.stderr
    lines = [line.split() for line in run.stdout.splitlines()]
    assert len(lines) == len(pairs)
    return lines


def assert_equivalent(directory: Path, c: Controller, pairs: list[tuple[int, np.ndarray]]) -> None:
    """The checks of the module docstring on every (k, x) of ``pairs``."""
    project = InputProjector(c.U)
    certificates = {
        m: SuccessorCertificate(c.design.tightened[m - 1], (c.A, c.B)) for m in c.indices
    }
    compared = lqr = 0
    for (k, x), line in zip(pairs, run_example(directory, pairs), strict=True):
        mode, index, u = line[0], int(line[1]), np.array([float(v) for v in line[2:5]])
        assert np.isfinite(u).all() and project.contains(u), (k, x, line)
        if mode == "mpc":
            cert = certificates[index]
            xi = np.array([float(v) for v in line[9 : 9 + cert.constants().n_xi]])
            miss = cert.successor_miss(x, u, xi)
            assert miss <= c.successor_tol, (k, x, line, miss)
        if mode == "lqr":
            lqr += 1
            assert c.terminal.membership_depth(x) <= 1.0 + c.handover.tol, (k, x)
        r = c.step(x, k)
        if r.mode == "mpc" and r.polished:
            compared += 1
            assert (mode, index) == ("mpc", r.index), (k, x, line, r.status)
            assert np.abs(u - r.u).max() <= DU_TOL, (k, x, line, r.u)
    assert compared >= 0.6 * len(pairs) and lqr >= 0.04 * len(pairs), (compared, lqr)


def test_the_c_tick_matches_the_python_tick(
    exported: Path, controller: Controller, pairs: list[tuple[int, np.ndarray]]
) -> None:
    assert len(pairs) >= 2000
    assert_equivalent(exported, controller, pairs)


@pytest.mark.slow
def test_the_hummingbird_export_matches_too(
    built: Callable[[str, str], Path], tmp_path: Path
) -> None:
    path = built("hummingbird", "robust")
    export_c(path, tmp_path, prefix="hummingbird")
    c = Controller.load(path, time_budget=np.inf)
    assert_equivalent(tmp_path, c, states(c, np.random.default_rng(11))[::2])


def test_non_finite_states_get_the_centre_of_u(exported: Path, controller: Controller) -> None:
    pairs = []
    for bad in NON_FINITE:
        for i in (0, 4, 8):
            x = np.zeros(controller.n_x)
            x[i] = bad
            pairs.append((0, x))
            with pytest.raises(ValueError, match="non-finite"):
                controller.step(x, 0)
    for line in run_example(exported, pairs):
        assert line[:2] == ["fallback", "0"] and line[5] == "4"  # CCGX_BAD_STATE
        assert [float(v) for v in line[2:5]] == list(controller.U.c)


def test_an_iteration_budget_of_one_leaves_only_lqr_and_fallback(
    exported: Path, pairs: list[tuple[int, np.ndarray]]
) -> None:
    """Every solve takes more than one iteration, so with a budget of one every answer is
    judged after the budget and not applied (status CCGX_BUDGET), as Python does with a
    time budget."""
    lines = run_example(exported, pairs[::40], "--budget", "1")
    assert {line[0] for line in lines} == {"lqr", "fallback"}
    budget = [line for line in lines if line[5] == "3"]
    assert len(budget) >= len(lines) // 2 and all(line[0] == "fallback" for line in budget)


def test_every_external_symbol_carries_the_prefix(exported: Path) -> None:
    objects = [str(exported / f"{PREFIX}{part}.o") for part in ("", "_ipm", "_polish")]
    nm = subprocess.run(["nm", "-g", "--defined-only", *objects], capture_output=True, text=True)
    symbols = [line.split()[-1] for line in nm.stdout.splitlines() if line.count(" ") >= 2]
    assert symbols and all(s.startswith(PREFIX + "_") for s in symbols), symbols


def test_the_sanitized_build_reports_nothing(
    exported: Path, controller: Controller, pairs: list[tuple[int, np.ndarray]], tmp_path: Path
) -> None:
    """A smaller run under -fsanitize=address,undefined (and -O0): no report, and the same
    modes and indices and, to the polish's accuracy, inputs as the optimised build."""
    cc = compiler()
    probe = subprocess.run(
        [cc, "-fsanitize=address,undefined", "-x", "c", "-", "-o", os.devnull],
        input="int main(void) { return 0; }", capture_output=True, text=True,
    )  # fmt: skip
    if probe.returncode:
        pytest.skip(f"{cc} cannot link the address and undefined-behaviour sanitizers")
    copy = tmp_path / "sanitized"
    shutil.copytree(exported, copy, ignore=shutil.ignore_patterns("*.o", "*.a", "example"))
    build = subprocess.run(["make", "-s", "-C", str(copy), f"CC={cc}", f"CFLAGS={SANITIZE}"],
                           capture_output=True, text=True)  # fmt: skip
    assert build.returncode == 0, build.stderr
    bad = [(0, np.full(controller.n_x, np.nan)), (2, np.full(controller.n_x, -np.inf))]
    few = [*pairs[3::50], *bad]
    for a, b in zip(run_example(copy, few), run_example(exported, few), strict=True):
        assert a[:2] == b[:2]
        assert np.abs(np.array(a[2:5], float) - np.array(b[2:5], float)).max() <= 1e-6


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--prefix", "9lives"], "--prefix must be a C identifier"),
        (["--prefix", "a-b"], "--prefix must be a C identifier"),
    ],
)
def test_bad_export_arguments_are_one_line(
    cache_file: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    result = CliRunner().invoke(app, ["export", str(cache_file), "--c", str(tmp_path), *args])
    assert result.exit_code == 2
    assert message in result.output and len(result.output.strip().splitlines()) == 1


@pytest.mark.slow
def test_a_thesis_build_is_refused_in_one_line(
    built: Callable[[str, str], Path], tmp_path: Path
) -> None:
    path = built("phantom4pro", "thesis")
    result = CliRunner().invoke(app, ["export", str(path), "--c", str(tmp_path)])
    assert result.exit_code == 2 and "only robust builds export to C" in result.output


def test_a_file_that_is_not_a_build_is_one_line(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.h5"
    bogus.write_text("not hdf5")
    result = CliRunner().invoke(app, ["export", str(bogus), "--c", str(tmp_path / "out")])
    assert result.exit_code == 2 and result.output.startswith("error: ")
