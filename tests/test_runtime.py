"""The online controller on a small synthetic design (planar triple integrator).

The design here is not a certified one: its sets are scaled boxes of X, chosen
so that the compiled problems are quick and feasible near the origin.  That is
all the runtime's rules need (index choice, ladder, handover, fallback,
parity with cvxpy); closed-loop guarantees are tested on a real build in
tests/test_simulation.py.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest

from ccgmpc.data.artifacts import Artifacts, CacheError
from ccgmpc.data.certificate import Certificate
from ccgmpc.data.conic import ConicProblem
from ccgmpc.data.design import Design, Handover
from ccgmpc.design.model import Model, build_model
from ccgmpc.design.spec import load_spec
from ccgmpc.offline import compile as cc
from ccgmpc.offline.cache_writer import write_artifacts
from ccgmpc.offline.pipeline import build, spec_facts
from ccgmpc.runtime import Controller
from ccgmpc.runtime.checks import InputProjector, SolutionCheck
from ccgmpc.sets import CCG

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "thesis_planar.yaml"


def synthetic_design(model: Model, mode: str, lqr_allowed: bool = False) -> Design:
    """S_j = box(h·s_j), s_j = 0.1 + 0.9 j/J, with h the half-widths of X; Ŝ_j = 0.9 S_j.

    The LQR handover is off unless asked for, so MPC acts everywhere.
    """
    J = model.N * model.n_horizons
    lo, hi = model.X.interval_hull()
    h = (hi - lo) / 2
    scale = [0.1 + 0.9 * j / J for j in range(J + 1)]
    sequence = tuple(CCG.box(h * s) for s in scale)
    tightened = tuple(CCG.box(0.9 * h * s) for s in scale[:-1]) if mode == "robust" else ()
    F = sequence[0]
    lo_F, hi_F = F.interval_hull()
    handover = Handover(lqr_allowed, "K F exceeds U by 87 %", lo_F, hi_F, np.linalg.pinv(F.G))
    return Design(
        mode, "synthetic", sequence, tightened, handover, Certificate(mode, "none"), {}, 1e-6
    )  # type: ignore[arg-type]


def controller(model: Model, design: Design, problems: list, **kwargs: object) -> Controller:
    """The controller of a synthetic design; no time budget unless asked (load must not
    decide a test)."""
    kwargs.setdefault("time_budget", np.inf)
    return Controller(
        A=model.A, B=model.B, K=model.K, Q=model.Q, R=model.R, P=model.P, N=model.N,
        n_horizons=model.n_horizons, X=model.X, U=model.U, D=model.D, design=design,
        problems=problems,
        Ts=model.Ts, name=model.name, **kwargs,
    )  # fmt: skip


@pytest.fixture(scope="module")
def model() -> Model:
    return build_model(load_spec(CONFIG))


@pytest.fixture(scope="module")
def robust(model: Model) -> tuple[Design, list]:
    design = synthetic_design(model, "robust")
    return design, cc.problem_family(model, design)


@pytest.fixture(scope="module")
def ctrl(model: Model, robust: tuple[Design, list]) -> Controller:
    return controller(model, *robust)


def small_states(model: Model, n: int, seed: int) -> np.ndarray:
    """States in 0.05·X, inside every synthetic set (all problems are feasible there)."""
    lo, hi = model.X.interval_hull()
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.05, 0.05, (n, model.n_x)) * (hi - lo) / 2


TIGHT = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11, "max_iter": 500}


def test_parity_with_cvxpy_every_index(model: Model, robust: tuple[Design, list]) -> None:
    design, _ = robust
    c = controller(model, *robust)
    for member in cc.family(model, design):
        mpc = cc.mpc_problem(model, member.stage_sets)
        for x in small_states(model, 2, seed=member.index):
            res = c.step(x, c.sequence_length - member.index)
            assert res.mode == "mpc" and res.index == member.index, res.status
            mpc.x_param.value = x
            mpc.problem.solve(solver=cp.CLARABEL, **TIGHT)
            assert mpc.problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
            # the polished u(0) is a KKT point; cvxpy's interior-point answer is itself
            # only ~2e-4 accurate in u(0) at default tolerances, ~1e-5 at these
            assert res.polished
            np.testing.assert_allclose(res.u, mpc.u_var.value[:, 0], atol=5e-5, rtol=0)
            np.testing.assert_allclose(res.predicted_states, mpc.x_var.value.T, atol=1e-4)
            assert res.predicted_inputs.shape == (model.N, model.n_u)
            assert 0 < res.solve_time <= res.step_time and res.iterations > 0


def test_runtime_import_does_not_load_cvxpy() -> None:
    code = (
        "import sys, ccgmpc.runtime, ccgmpc.sim.linear, ccgmpc.data.reader; "
        "print('cvxpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_bad_inputs_are_refused(ctrl: Controller) -> None:
    x = np.full(ctrl.n_x, 0.1)
    assert ctrl.step(list(x), 0).mode == "mpc"  # lists are accepted
    complex_x = np.zeros(ctrl.n_x, dtype=complex)
    complex_x[0] = 0.1 + 50j  # regression: the imaginary part was silently dropped
    for bad, words in [
        (np.r_[x[:-1], np.nan], r"non-finite entries at indices \[5\]"),
        (np.r_[x[:-1], np.inf], "non-finite"),
        (x[:-1], "shape"),
        (x.reshape(2, -1), "shape"),
        ("abc", "floating-point array, got dtype <U3"),
        (complex_x, "floating-point array, got dtype complex128"),
        (np.zeros(ctrl.n_x, dtype=bool), "got dtype bool"),
        (np.zeros(ctrl.n_x, dtype=np.int64), "got dtype int64"),
        (np.array([0.1] * ctrl.n_x, dtype=object), "got dtype object"),
        ([0.1] * (ctrl.n_x - 1) + [1j], r"entry 5 is 1j"),
        ([True] + [0.0] * (ctrl.n_x - 1), "entry 0 is True"),
        ([[0.1] * ctrl.n_x], r"entry 0 is \[0\.1"),
        ([0] * (ctrl.n_x - 1) + [10**400], "too large for a float"),
        ([0.0] * (ctrl.n_x + 1), "shape"),
        (0.1, "got dtype float64|shape"),
    ]:
        with pytest.raises(ValueError, match=words) as err:
            ctrl.step(bad, 0)
        assert "\n" not in str(err.value)
        with pytest.raises(ValueError, match=words):
            ctrl.region_depth(bad, 1)
    # a list of Python ints (or numpy integer scalars) is a state, the same as its floats
    ints = [0, 1, 0, 0, -1, 0][: ctrl.n_x] + [0] * max(ctrl.n_x - 6, 0)
    floats = np.array(ints, dtype=float) * 0.01
    assert np.array_equal(
        ctrl.step([np.int64(v) for v in ints], 0).u, ctrl.step(np.array(ints, float), 0).u
    )
    assert np.array_equal(ctrl.step(list(floats), 0).u, ctrl.step(floats, 0).u)
    assert np.array_equal(ctrl.step(floats.astype(np.float32), 0).u, ctrl.step(
        floats.astype(np.float32).astype(float), 0).u)  # fmt: skip
    for k in (-1, 1.5, True, "0"):
        with pytest.raises(ValueError, match="tick"):
            ctrl.step(x, k)  # type: ignore[arg-type]
    assert ctrl.step(x, np.int64(3)).index == ctrl.sequence_length - 3


def test_infeasible_state_falls_back_inside_U(model: Model, robust: tuple[Design, list]) -> None:
    c = controller(model, *robust)
    far = np.full(model.n_x, 50.0)
    res = c.step(far, 0)
    assert res.mode == "fallback" and res.index is None
    assert "outside the interval hull of all 12 problem regions" in res.status
    assert res.solve_time == 0.0 and c.U.contains(res.u, 1e-9)
    np.testing.assert_allclose(np.linalg.norm(res.u), 10.0)  # −K x is far outside: radial pull
    assert res.predicted_states is None
    strict = controller(model, *robust, strict=True)
    with pytest.raises(RuntimeError, match="no MPC problem solved"):
        strict.step(far, 0)
    _, hi = model.X.interval_hull()
    edge = np.r_[0.98 * hi[: model.n_x // 2], np.zeros(model.n_x - model.n_x // 2)]
    res = c.step(edge, 0)  # inside the hull of S_J = X, but no input keeps it in X
    assert res.mode == "fallback" and "infeasible" in res.status and c.U.contains(res.u, 1e-9)


def test_lqr_handover_is_exact(model: Model) -> None:
    design = synthetic_design(model, "robust", lqr_allowed=True)
    c = controller(model, design, cc.problem_family(model, design))
    for x in small_states(model, 3, seed=0):  # inside X_0 = 0.1·X
        res = c.step(x, 0)
        assert res.mode == "lqr" and res.index is None and res.solve_time == 0.0
        u = -(model.K @ x)  # the synthetic K F is not inside U: the input is Π_U(−K x)
        rho = float(np.linalg.norm(u)) / 10.0
        np.testing.assert_allclose(res.u, u / max(rho, 1.0), rtol=1e-12)
    _, hi = model.X.interval_hull()
    outside = 0.15 * hi
    assert c.step(outside, 0).mode == "mpc"  # outside the hull of X_0
    no_map = replace(design, handover=replace(design.handover, inner_map=None))
    exact = controller(model, no_map, c.problems.values())
    x = small_states(model, 1, seed=5)[0]
    assert exact.step(x, 0).mode == "lqr"  # stage 3: the conic membership test
    bad = replace(design, handover=replace(design.handover, inner_map=np.eye(model.n_x) * 2))
    with pytest.raises(ValueError, match="inner map"):
        controller(model, bad, c.problems.values())


def test_disallowed_handover_keeps_mpc_and_says_why(ctrl: Controller, model: Model) -> None:
    res = ctrl.step(np.zeros(model.n_x), 100)  # inside X_0, but the LQR is not allowed
    assert res.mode == "mpc" and res.index == 1
    assert "LQR handover is off" in res.reason and "87 %" in res.reason


def test_ladder_climbs_to_a_feasible_index(ctrl: Controller, model: Model) -> None:
    _, hi = model.X.interval_hull()
    x = np.zeros(model.n_x)
    x[0] = 0.5 * hi[0]  # inside S_J, outside the smaller sets
    res = ctrl.step(x, ctrl.sequence_length - 1)  # first choice m = 1: x outside S_1's hull
    assert res.mode == "mpc" and res.index > 1
    assert "index 1" not in res.status and "infeasible" in res.status
    assert ctrl.X.contains(res.predicted_states[1], 1e-6)


def test_index_rules_both_modes(model: Model, ctrl: Controller) -> None:
    J, N = ctrl.sequence_length, ctrl.N
    assert ctrl.indices == tuple(range(1, J + 1))
    assert [ctrl.index_for_tick(k) for k in (0, 1, J - 1, J, J + 5)] == [J, J - 1, 1, 1, 1]
    design = synthetic_design(model, "thesis")
    thesis = controller(model, design, cc.problem_family(model, design))
    assert thesis.mode == "thesis" and thesis.indices == tuple(range(0, J - N + 1))
    assert [thesis.index_for_tick(k) for k in (0, 1, J - N, J + 3)] == [J - N, J - N - 1, 0, 0]
    res = thesis.step(small_states(model, 1, seed=3)[0], 2)
    assert res.mode == "mpc" and res.index == J - N - 2


def test_time_budget_stops_the_ladder(model: Model, robust: tuple[Design, list]) -> None:
    x = small_states(model, 1, seed=1)[0]
    tight = controller(model, *robust, time_budget=1e-9)
    res = tight.step(x, 0)
    assert res.mode == "fallback" and res.budget_exceeded and "time budget" in res.status
    assert res.iterations == 0 and tight._project.contains(res.u)
    loose = controller(model, *robust, time_budget=10.0)
    assert not loose.step(x, 0).budget_exceeded
    assert controller(model, *robust, time_budget=None).time_budget == pytest.approx(0.5 * model.Ts)
    with pytest.raises(ValueError, match="time_budget"):
        controller(model, *robust, time_budget=-1.0)


def test_problem_set_must_match_mode(model: Model, robust: tuple[Design, list]) -> None:
    design, problems = robust
    with pytest.raises(ValueError, match=r"needs problems for indices 1\.\.12"):
        controller(model, design, problems[:-1])


def test_input_projector_ball_and_general() -> None:
    ball = InputProjector(CCG.ball(2.0, 3))
    np.testing.assert_allclose(ball(np.array([3.0, 4.0, 0.0])), [1.2, 1.6, 0.0])
    assert np.array_equal(ball(np.array([0.1, 0.0, 0.0])), [0.1, 0.0, 0.0])
    box = CCG.box([1.0, 2.0]).intersect(CCG.ball(1.8, 2))  # not an ellipsoid: bisection
    u = InputProjector(box)(np.array([5.0, 5.0]))
    assert box.contains(u, 1e-9) and np.linalg.norm(u) > 1.0
    np.testing.assert_allclose(u[0], u[1], rtol=1e-6)  # radial from the centre 0


def test_load_round_trip_and_refusal(
    model: Model, robust: tuple[Design, list], tmp_path: Path
) -> None:
    design, problems = robust
    art = Artifacts(
        name=model.name, spec_text=CONFIG.read_text(), spec_hash="0" * 64, mode="robust",
        A=model.A, B=model.B, K=model.K, P=model.P, Q=model.Q, R=model.R, A_cl=model.A_cl,
        Ts=model.Ts, N=model.N, n_horizons=model.n_horizons, X=model.X, U=model.U, D=model.D,
        design=design,
        problems=tuple(problems), groups=model.groups, state_labels=model.state_labels,
        input_labels=model.input_labels, timings={},
        spec_facts=spec_facts(CONFIG.read_text(), model.name),
    )  # fmt: skip
    path = write_artifacts(tmp_path / "toy.h5", art)
    loaded = Controller.load(path)  # the default backend, as the in-memory controller
    x = small_states(model, 1, seed=2)[0]
    np.testing.assert_array_equal(loaded.step(x, 0).u, controller(model, *robust).step(x, 0).u)
    # the default backend (the dense solver, when built) applies the same polished KKT point
    np.testing.assert_allclose(Controller.load(path).step(x, 0).u, loaded.step(x, 0).u, atol=1e-9)
    assert loaded.mode == "robust" and not loaded.handover.lqr_allowed
    assert (
        len(loaded.sequence) == loaded.sequence_length + 1 and loaded.terminal is loaded.sequence[0]
    )
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(CacheError):
        Controller.load(tmp_path / "junk.h5")


def test_qoco_backend_agrees(model: Model, robust: tuple[Design, list], ctrl: Controller) -> None:
    pytest.importorskip("qoco")
    q = controller(model, *robust, solver="qoco")
    for x in small_states(model, 3, seed=4):
        a, b = ctrl.step(x, 0), q.step(x, 0)
        assert b.mode == "mpc" and b.index == a.index
        np.testing.assert_allclose(b.u, a.u, atol=1e-3)
    assert q.step(np.full(model.n_x, 50.0), 0).mode == "fallback"
    with pytest.raises(ValueError, match="solver"):
        controller(model, *robust, solver="mosek")


def _violation_by_cone(problem: ConicProblem, z: np.ndarray, b: np.ndarray) -> float:
    """The same quantity as SolutionCheck, one cone at a time."""
    s, worst, start = b - problem.A @ z, 0.0, 0
    for kind, dim in problem.cones:
        seg = s[start : start + dim]
        if kind == "zero":
            worst = max(worst, float(np.abs(seg).max()))
        elif kind == "nonneg":
            worst = max(worst, float((-seg).max()))
        else:
            worst = max(worst, float(np.linalg.norm(seg[1:]) - seg[0]))
        start += dim
    return worst


def test_solution_check_measures_constraint_violation(
    model: Model, robust: tuple[Design, list], ctrl: Controller
) -> None:
    _, problems = robust
    problem = problems[-1]
    check = SolutionCheck(problem)
    x = small_states(model, 1, 5)[0]
    b = problem.b(x)
    z = cc.solve_conic(problem, x)
    assert z is not None
    assert check.violation(z, b) == pytest.approx(_violation_by_cone(problem, z, b), abs=1e-15)
    assert check.violation(z, b) <= ctrl.solution_tol
    bad = z.copy()
    bad[problem.u_slice[0]] += 1e-3
    assert check.violation(bad, b) == pytest.approx(_violation_by_cone(problem, bad, b), abs=1e-15)
    assert check.violation(bad, b) > 1e-5 > ctrl.solution_tol


@pytest.fixture(scope="module")
def polyhedral_toy(configs: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The Fig. 5.7b toy (box U, box terminal set): every problem is a QP with linear rows."""
    text = (configs / "thesis_toy2d.yaml").read_text(encoding="utf-8")
    text = text.replace("U: {ball: {radius: 2}}", "U: {box: {half_widths: 2}}")
    text = text.replace(
        "terminal: {ball: {radius: 0.001}}", "terminal: {box: {half_widths: 0.001}}"
    )
    spec = tmp_path_factory.mktemp("spec") / "toy_box.yaml"
    spec.write_text(text, encoding="utf-8")
    return build(spec, "thesis", tmp_path_factory.mktemp("cache")).path


def test_osqp_backend_agrees_with_clarabel_on_a_polyhedral_problem(polyhedral_toy: Path) -> None:
    reference = Controller.load(polyhedral_toy)
    fast = Controller.load(polyhedral_toy, solver="osqp")
    assert all(kind != "soc" for p in reference.problems.values() for kind, _ in p.cones)
    for k, x in enumerate(reference.sequence[-1].sample(12, rng=3)):
        a, b = reference.step(x, k % 2), fast.step(x, k % 2)
        assert (a.mode, a.index) == (b.mode, b.index), (a.status, b.status)
        np.testing.assert_allclose(b.u, a.u, atol=1e-5)


def test_osqp_refuses_second_order_cones(cache_file: Path) -> None:
    with pytest.raises(ValueError, match="second-order cones"):
        Controller.load(cache_file, solver="osqp")
