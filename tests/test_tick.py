"""The tick's rules on a real build: solver statuses, the time budget, one backend policy.

The statuses are judged against Clarabel asked independently; the budget with real
backends (a budget of 1 µs, one that expires while a real polisher works, Clarabel's own
clock); the backend policy through every entry point, the CLI included.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from typer.testing import CliRunner

import ccgmpc.runtime.backends as backends
import ccgmpc.runtime.generated as generated
import ccgmpc.runtime.ipm as ipm
from ccgmpc.cli import app
from ccgmpc.data.conic import clarabel_cones, clarabel_settings
from ccgmpc.data.reader import read_artifacts
from ccgmpc.runtime import Controller
from ccgmpc.runtime.ipm import DenseIPM, compiled_library
from ccgmpc.runtime.polish import Polisher
from ccgmpc.runtime.status import SolveStatus
from ccgmpc.sim.linear import start_state

_LIB, _WHY = compiled_library()
needs_ipm = pytest.mark.skipif(_LIB is None, reason=f"no dense solver: {_WHY}")


@pytest.fixture(scope="module")
def shipped(cache_file: Path) -> Controller:
    """The default backend without a budget (the load of the machine decides nothing)."""
    return Controller.load(cache_file, time_budget=np.inf)


def _outside(c: Controller) -> np.ndarray:
    """2 % beyond the support point of S_J in direction e_0 + e_1/2: inside the interval
    hull of S_J, outside S_J."""
    S = c.sequence[c.sequence_length]
    centre = S.center_point()
    direction = np.zeros(c.n_x)
    direction[:2] = 1.0, 0.5
    return centre + 1.02 * (S.support_point(direction) - centre)


def _clarabel_status(c: Controller, m: int, x: np.ndarray) -> str:
    p = c.problems[m]
    solver = clarabel.DefaultSolver(
        sp.triu(p.P, format="csc"), p.q, p.A, p.b(x), clarabel_cones(p.cones),
        clarabel_settings(None),
    )  # fmt: skip
    return str(solver.solve().status)


def test_every_backend_reports_a_status_and_only_certificates_are_verdicts() -> None:
    tables = {
        "clarabel": backends._CLARABEL_STATUS,
        "osqp": backends._OSQP_STATUS,
        "qoco": generated.QOCO_STATUS,
        "ipm": ipm._STATUS,
    }
    verdicts = {
        name: {key for key, (status, _) in table.items() if status.is_verdict}
        for name, table in tables.items()
    }
    assert verdicts == {
        "clarabel": {
            "PrimalInfeasible", "AlmostPrimalInfeasible", "DualInfeasible", "AlmostDualInfeasible"
        },
        "osqp": {"primal infeasible", "primal infeasible inaccurate", "dual infeasible"},
        "qoco": set(),  # QOCO has no infeasibility certificate
        "ipm": set(),  # nor has the dense solver: its Farkas stop is a hint
    }  # fmt: skip
    assert ipm._STATUS[-3][0] is SolveStatus.FARKAS_HINT
    assert not ipm._STATUS[-3][1].startswith("infeasible")
    usable = {s for table in tables.values() for s, _ in table.values() if s.usable}
    assert usable == {SolveStatus.SOLVED, SolveStatus.REDUCED_ACCURACY}


@needs_ipm
def test_a_farkas_stop_of_the_dense_solver_is_retried_not_taken_as_a_verdict(
    cache_file: Path, shipped: Controller
) -> None:
    """Regression: the dense solver's Farkas stop was worded "infeasible …" and the tick
    stopped retrying on that prefix, so only the Clarabel behind it hid the missing
    verdict.  With the bare dense solver as the backend the index is now retried by
    Clarabel, whose certificate (asked independently here too) ends the index."""
    J = shipped.sequence_length
    x = _outside(shipped)
    assert _clarabel_status(shipped, J, x) == "PrimalInfeasible"
    bare = Controller.load(cache_file, backend=DenseIPM, time_budget=np.inf)
    res = bare.step(x, 0)
    assert f"index {J} stopped at a Farkas direction" in res.status, res.status
    assert f"index {J} (retry 1) infeasible" in res.status, res.status
    assert f"index {J} (retry 2)" not in res.status  # a certified verdict ends the index


class _SlowPolisher:
    """A real polisher that first sleeps ``seconds``: the budget expires during the polish."""

    def __init__(self, inner: Polisher, seconds: float) -> None:
        self._inner = inner
        self._seconds = seconds
        self.engine = inner.engine

    def polish(self, z: np.ndarray, b: np.ndarray, y: np.ndarray | None = None) -> object:
        time.sleep(self._seconds)
        return self._inner.polish(z, b, y)


def test_a_budget_of_one_microsecond_applies_no_answer(cache_file: Path) -> None:
    c = Controller.load(cache_file, time_budget=1e-6)
    rng = np.random.default_rng(5)
    for _ in range(3):
        x = start_state(c, "boundary", rng)
        res = c.step(x, 0)
        assert res.mode == "fallback" and res.budget_exceeded and res.predicted_states is None
        assert "time budget of 0.001 ms spent" in res.status
        np.testing.assert_array_equal(res.u, c.fallback_input(x))


def test_an_answer_judged_after_the_budget_is_not_applied(
    cache_file: Path, shipped: Controller
) -> None:
    """Regression: an answer accepted after the budget was returned as ``mode="mpc"``.  The
    real backend solves in time; the real polisher, made slow, ends after the budget."""
    m = shipped.indices[-1]
    k = shipped.sequence_length - m
    x = start_state(shipped, "interior", np.random.default_rng(4), index=m)
    assert shipped.step(x, k).mode == "mpc"  # the state has an answer, given the time
    c = Controller.load(cache_file, time_budget=0.2)
    c._polishers = {i: _SlowPolisher(p, 0.3) for i, p in c._polishers.items()}  # type: ignore[misc]
    res = c.step(x, k)
    assert res.mode == "fallback" and res.budget_exceeded, res.status
    assert f"index {m} answer judged after the budget" in res.status, res.status
    np.testing.assert_array_equal(res.u, c.fallback_input(x))
    assert res.step_time >= 0.3


def test_clarabel_runs_on_the_remaining_budget(
    cache_file: Path, shipped: Controller, monkeypatch: pytest.MonkeyPatch
) -> None:
    m = shipped.indices[-1]
    problem = shipped.problems[m]
    x = start_state(shipped, "interior", np.random.default_rng(6), index=m)
    solver = backends.backend_factory("clarabel")(problem)
    solver.set_time_limit(0.0)  # type: ignore[attr-defined]
    assert solver.solve(problem.b(x))[0] is SolveStatus.TIME_LIMIT
    solver.set_time_limit(10.0)  # type: ignore[attr-defined]
    assert solver.solve(problem.b(x))[0].usable
    seen: list[float] = []
    real = backends._ClarabelBackend.set_time_limit

    def recording(self: object, seconds: float) -> None:
        seen.append(seconds)
        real(self, seconds)  # type: ignore[arg-type]

    monkeypatch.setattr(backends._ClarabelBackend, "set_time_limit", recording)
    c = Controller.load(cache_file, solver="clarabel", time_budget=0.5)
    assert c.step(x, shipped.sequence_length - m).mode == "mpc"
    assert seen and all(0.0 < s < 0.5 for s in seen), seen


@pytest.mark.parametrize("dense", [True, False], ids=["dense solver", "no dense solver"])
def test_load_and_from_artifacts_choose_the_same_backend(
    cache_file: Path, monkeypatch: pytest.MonkeyPatch, dense: bool
) -> None:
    """Regression: ``from_artifacts`` (and so ``ccgmpc fly``) defaulted to Clarabel while
    ``load`` (``ccgmpc run``) took the dense solver."""
    if dense and _LIB is None:
        pytest.skip(f"no dense solver: {_WHY}")
    if not dense:
        monkeypatch.setattr(ipm, "compiled_library", lambda: (None, "disabled in this test"))
    loaded = Controller.load(cache_file)
    artifacts = read_artifacts(cache_file)
    in_memory = Controller.from_artifacts(artifacts, cache_file=cache_file)
    assert (in_memory.solver, in_memory.backend_note) == (loaded.solver, loaded.backend_note)
    assert Controller.from_artifacts(artifacts).solver == ("ipm" if dense else "clarabel")
    assert loaded.solver == ("ipm" if dense else "clarabel")  # the build has no codegen


def test_info_run_and_fly_report_the_same_backend(cache_file: Path, tmp_path: Path) -> None:
    """``ccgmpc info``, ``ccgmpc run`` and ``ccgmpc fly --sim linear`` print the backend of
    ``Controller.load``, and ``fly --out`` records it in summary.json."""
    note = Controller.load(cache_file).backend_note
    mission = tmp_path / "m.yaml"
    mission.write_text(
        "geofence: {min: [-5, -5, -5], max: [25, 25, 6]}\nwaypoints: [{position: [0, 0, 0]}]\n"
    )
    runner = CliRunner()
    out = tmp_path / "out"
    results = [
        runner.invoke(app, ["info", str(cache_file)]),
        runner.invoke(app, ["run", str(cache_file), "--steps", "2", "--disturbance", "none"]),
        runner.invoke(
            app,
            ["fly", str(cache_file), "--mission", str(mission), "--sim", "linear",
             "--max-ticks", "2", "--out", str(out)],
        ),
    ]  # fmt: skip
    for result in results:
        assert result.exit_code == 0, result.output
        assert f"backend: {note}" in result.output.splitlines(), result.output
    assert json.loads((out / "summary.json").read_text())["backend"] == note
