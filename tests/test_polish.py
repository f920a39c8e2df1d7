"""The active-set polish and KKT check against closed forms and the controller's fallback."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

from ccgmpc.data.conic import ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.data.reader import read_artifacts
from ccgmpc.runtime import Controller
from ccgmpc.runtime.backends import POLISHED_CLARABEL, PRECISE_CLARABEL
from ccgmpc.runtime.ipm import DenseIPM
from ccgmpc.runtime.ipm import compiled_library as ipm_library
from ccgmpc.runtime.polish import Engine, KKTTolerances, Polisher, compiled_library
from ccgmpc.sim.linear import start_state

_LIB, _WHY = compiled_library()
ENGINES = [
    "numpy",
    pytest.param("c", marks=pytest.mark.skipif(_LIB is None, reason=f"no compiled polish: {_WHY}")),
]


def _ball_problem(c: np.ndarray) -> ConicProblem:
    """min ½‖z − c‖² s.t. z₀ ≤ 0.5 and ‖z‖₂ ≤ 1, in Clarabel form (x enters nowhere)."""
    n = c.size
    A = sp.csc_matrix(np.vstack([np.eye(n)[:1], np.zeros((1, n)), -np.eye(n)]))
    b0 = np.concatenate([[0.5, 1.0], np.zeros(n)])
    return ConicProblem(
        index=1, role="state_index", P=sp.csc_matrix(np.eye(n)), q=-c, A=A, b0=b0,
        Bx=np.zeros((n + 2, 1)), cones=(("nonneg", 1), ("soc", n + 1)),
        u_slice=(0, n), x_slice=(0, 0), n_u=n, n_x=1,
    )  # fmt: skip


def _clarabel(problem: ConicProblem, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    settings = clarabel_settings({"tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "tol_feas": 1e-6})
    solver = clarabel.DefaultSolver(
        problem.P, problem.q, problem.A, b, clarabel_cones(problem.cones), settings
    )
    sol = solver.solve()
    return np.asarray(sol.x), np.asarray(sol.z)


@pytest.mark.parametrize("engine", ENGINES)
def test_polish_reaches_the_closed_form_projection(engine: Engine) -> None:
    # the ball alone is active: z* = c/‖c‖ (the first coordinate stays below 0.5)
    c = np.array([0.3, 2.0, -1.0])
    p = _ball_problem(c)
    z, y = _clarabel(p, p.b0)
    result = Polisher(p, engine=engine).polish(z, p.b0, y)
    assert result.certified
    assert np.abs(result.z - c / np.linalg.norm(c)).max() <= 1e-12


@pytest.mark.parametrize("engine", ENGINES)
def test_polish_with_both_constraints_active(engine: Engine) -> None:
    # z₀ = 0.5 and ‖z‖ = 1: the rest is the projection of c₁: onto the sphere of radius √0.75
    c = np.array([3.0, 1.0, 1.0])
    p = _ball_problem(c)
    z, y = _clarabel(p, p.b0)
    result = Polisher(p, engine=engine).polish(z, p.b0, y)
    rest = c[1:] / np.linalg.norm(c[1:]) * np.sqrt(0.75)
    assert result.certified
    assert np.abs(result.z - np.r_[0.5, rest]).max() <= 1e-12
    assert result.kkt is not None and result.kkt.stationarity <= 1e-12


def test_kkt_check_rejects_a_perturbed_point() -> None:
    c = np.array([3.0, 1.0, 1.0])
    p = _ball_problem(c)
    z, y = _clarabel(p, p.b0)
    polisher = Polisher(p)
    good = polisher.polish(z, p.b0, y)
    bad = polisher.kkt(good.z + np.array([0.0, -1e-4, 0.0]), good.y, p.b0)
    assert not bad.certified and bad.stationarity > 1e-6


def test_failed_polish_falls_back_to_the_interior_point_answer(cache_file: Path) -> None:
    """When the polish of the loose first solve fails, the precise retry is solved and
    polished; when that fails too, its interior-point answer is applied (and if the retry
    gave nothing, the loose answer kept in reserve)."""
    c = Controller.load(cache_file, solver="clarabel", time_budget=np.inf)
    rng = np.random.default_rng(3)
    m = c.indices[-1]
    k = c.sequence_length - m
    unpolished = {
        name: Controller.load(
            cache_file, solver="clarabel", polish=False, settings=settings, time_budget=np.inf
        )
        for name, settings in (("loose", POLISHED_CLARABEL), ("precise", PRECISE_CLARABEL))
    }
    # an interior state whose precise solve is clean ("solved", not "to reduced accuracy",
    # which sends the retry on to the next Clarabel setting), drawn until one is
    x = next(
        x
        for x in (start_state(c, "interior", rng, index=m) for _ in range(20))
        if unpolished["precise"].step(x, k).status == "solved"
    )
    loose, precise = (unpolished[name].step(x, k) for name in ("loose", "precise"))
    polished = c.step(x, k)
    # tolerances nobody meets: every polish reports failure
    impossible = KKTTolerances(primal=-1.0, dual=-1.0, complementarity=-1.0, stationarity=-1.0)
    c._polishers = {i: Polisher(p, impossible) for i, p in c.problems.items()}
    failed = c.step(x, k)
    assert loose.mode == precise.mode == polished.mode == failed.mode == "mpc"
    assert not failed.polished and "index 12 polish not certified" in failed.status
    assert np.array_equal(failed.u, precise.u)
    # the retry has nothing to give: the loose answer in reserve is applied
    c._make_retries = tuple(lambda p: _Fails() for _ in c._make_retries)
    c._local = threading.local()
    reserve = c.step(x, k)
    assert reserve.mode == "mpc" and "unpolished" in reserve.status
    assert np.array_equal(reserve.u, loose.u)
    # a tight interior-point start polishes to the same KKT point as the loose one
    tight = Controller.load(cache_file, solver="clarabel", settings={"tol_gap_abs": 1e-9})
    again = tight.step(x, k)
    assert polished.polished and again.polished
    assert np.abs(polished.u - again.u).max() <= 1e-9 < np.abs(polished.u - loose.u).max()


class _Fails:
    def solve(self, b: np.ndarray) -> tuple[bool, str, None, int]:
        return False, "numerical error", None, 1


@pytest.mark.skipif(_LIB is None, reason=f"no compiled polish: {_WHY}")
def test_compiled_polish_is_certified_by_the_numpy_kkt_check(cache_file: Path) -> None:
    """On boundary and interior states of every problem, the C engine's (z, y) passes the
    residuals recomputed by the numpy check, and its u(0) equals the numpy engine's.

    Interior states are the regression case of the unregularised Newton matrix: the stage
    sets' generator variables carry no cost and are not pinned, so the matrix was singular
    and the polish failed with primal residuals up to 4e6 on about one state in six."""
    c = Controller.load(cache_file, solver="clarabel", polish=False, settings=POLISHED_CLARABEL)
    ws = c._workspace()
    rng = np.random.default_rng(0)
    certified = total = 0
    worst = 0.0
    for m in c.indices:
        compiled = Polisher(c.problems[m], engine="c")
        numpy_engine = Polisher(c.problems[m], engine="numpy")
        first = c.problems[m].first_input
        for kind in ("boundary", "interior", "interior"):
            x = start_state(c, kind, rng, index=m)
            b = c.problems[m].b(x)
            ok, _, z, _ = ws.backends[m].solve(b)
            assert ok
            y = np.asarray(ws.backends[m].dual)
            one = compiled.polish(np.asarray(z), b, y)
            two = numpy_engine.polish(np.asarray(z), b, y)
            total += 1
            if one.certified:
                certified += 1
                assert numpy_engine.kkt(one.z, one.y, b).certified
            if one.certified and two.certified:
                worst = max(worst, float(np.abs(first(one.z) - first(two.z)).max()))
    assert certified == total
    # two points that pass the KKT check at 1e-9 agree in u(0) up to the conditioning of
    # the active-set system; the product's promise is 1e-6
    assert worst <= 1e-7


def test_the_c_engine_is_refused_with_a_reason_when_missing(
    cache_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import ccgmpc.runtime.polish as polish

    monkeypatch.setattr(polish, "compiled_library", lambda: (None, "not built here"))
    problem = Controller.load(cache_file, polish=False).problems[1]
    with pytest.raises(ValueError, match="not built here"):
        Polisher(problem, engine="c")
    assert Polisher(problem).engine == "numpy"


@pytest.mark.skipif(_LIB is None, reason=f"no compiled polish: {_WHY}")
def test_rows_violated_below_the_activity_threshold_join_the_active_set(cache_file: Path) -> None:
    """Regression, twice on this state of index 10.  With the design of the time, the polish
    of the precise retry left a cone violated by 9e-6, below the old joining threshold
    (1e-5) but far above the KKT check's 1e-9, so the active set was never corrected.
    With the sequence cut by the thrust floor, the first round makes 12 cones active, 10
    of them with head multipliers of about −1e-12; dropping them all (any negative
    multiplier left) and adding them back one round at a time ran out of rounds in both
    engines (primal residual 4e-7 in C, 1.4e-5 in numpy).  Rows now leave only below the
    check's −1e-9.  (The loose first solve's polish still fails here; the precise retry
    is what certifies.)"""
    x = np.array([
        -0.7565012451496209, -2.369740351010603, 0.06277947264427586, 2.0642269464595353,
        5.346737636906581, -0.11192203323163197, -5.091529714226561, -7.174483520976426,
        0.10594038683711915,
    ])  # fmt: skip
    c = Controller.load(cache_file, solver="clarabel", time_budget=np.inf)
    problem = c.problems[10]
    b = problem.b(x)
    backend = c._workspace().backend(10, 1)  # the precise retry (1e-10)
    assert backend is not None
    ok, _, z, _ = backend.solve(b)
    assert ok
    result = Polisher(problem, engine="c").polish(np.asarray(z), b, np.asarray(backend.dual))
    assert result.certified
    assert Polisher(problem, engine="numpy").kkt(result.z, result.y, b).certified
    assert Polisher(problem, engine="numpy").polish(np.asarray(z), b, backend.dual).certified
    res = c.step(x, 2)
    assert res.mode == "mpc" and res.index == 10 and res.polished
    assert "index 10 polish not certified" in res.status


class _SlowFailure:
    def solve(self, b: np.ndarray) -> tuple[bool, str, None, int]:
        time.sleep(0.15)
        return False, "numerical error", None, 1


def test_the_reserve_answer_flies_when_the_budget_ends_the_retries(cache_file: Path) -> None:
    """A loose answer the successor certificate accepted but the polish did not certify
    is applied, not the fallback, when the time budget runs out during the retries."""
    c = Controller.load(cache_file, solver="clarabel", time_budget=0.1)
    rng = np.random.default_rng(3)
    m = c.indices[-1]
    x = start_state(c, "interior", rng, index=m)
    impossible = KKTTolerances(primal=-1.0, dual=-1.0, complementarity=-1.0, stationarity=-1.0)
    c._polishers = {i: Polisher(p, impossible) for i, p in c.problems.items()}
    c._make_retries = tuple(lambda p: _SlowFailure() for _ in c._make_retries)
    c._local = threading.local()
    res = c.step(x, c.sequence_length - m)
    assert res.mode == "mpc" and res.index == m and not res.polished
    assert res.budget_exceeded and "unpolished" in res.status
    assert res.successor_miss is not None and res.successor_miss <= c.successor_tol


def _independent_kkt(problem: ConicProblem, b: np.ndarray, z: np.ndarray, y: np.ndarray) -> float:
    """The largest KKT residual of (z, y), block by block from the cone list (not through
    ConeRows or the polisher): cone violations of s = b − Az and of y, |sᵀy| per block and
    ‖Pz + q + Aᵀy‖∞ with P symmetrised from its stored upper triangle."""
    U = sp.triu(problem.P).toarray()
    A = problem.A.toarray()
    s = b - A @ z
    worst = float(np.abs((U + np.triu(U, 1).T) @ z + problem.q + A.T @ y).max())
    row = 0
    for kind, d in problem.cones:
        sk, yk = s[row : row + d], y[row : row + d]
        row += d
        if kind == "zero":
            worst = max(worst, float(np.abs(sk).max()))
            continue
        if kind == "nonneg":
            worst = max(worst, float(-sk.min()), float(-yk.min()))
        else:
            worst = max(worst, float(np.linalg.norm(sk[1:]) - sk[0]))
            worst = max(worst, float(np.linalg.norm(yk[1:]) - yk[0]))
        worst = max(worst, abs(float(sk @ yk)) if kind == "soc" else float(np.abs(sk * yk).max()))
    return worst


@pytest.mark.parametrize("engine", ENGINES)
def test_states_a_hair_inside_their_region_are_certified(engine: Engine, cache_file: Path) -> None:
    """Regression (issue 19): at depth 1 − 1e-9 of S_m the duals reach ~1e3 and the polish
    certified 62 % (C) / 72 % (numpy) of the refined dense-solver answers: the δ = 1e-9 on
    the multiplier block of the Newton matrix swamped the Schur complement (~1e-14), so the
    cone equations stalled at 1e-11 and sᵀy = 2αφ failed.  Now every one of 18 states over
    S_1, S_6, S_12 is certified, and an independent KKT evaluation agrees to the check's
    1e-9 (scaled by the data)."""
    if ipm_library()[0] is None:
        pytest.skip("no compiled dense solver")
    a = read_artifacts(cache_file)
    rng = np.random.default_rng(5)
    certified = 0
    for p in (q for q in a.problems if q.index in (1, 6, 12)):
        S = a.design.sequence[p.index]
        centre = S.center_point()
        solver, polisher = DenseIPM(p), Polisher(p, engine=engine)
        for d in rng.normal(size=(6, S.dim)):
            b = p.b(centre + (1 - 1e-9) * (S.support_point(d) - centre))
            _, _, z, _ = solver.solve(b)
            while (step := solver.refine()) is not None:  # every stage, to REFINE_TOL
                z = step[0]
            result = polisher.polish(z, b, np.array(solver.dual))
            if result.certified:
                certified += 1
                scale = max(1.0, float(np.abs(b).max()), float(np.abs(p.q).max()))
                assert _independent_kkt(p, b, result.z, result.y) <= 1e-9 * scale
    assert certified == 18
