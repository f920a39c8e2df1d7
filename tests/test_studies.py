"""Smoke runs of every thesis study with tiny sample sizes, checking the numbers they report.

Each study is computed (numbers only) and rendered (figures and Markdown) into a
temporary report, so the reproduction script's code paths all run in CI.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from test_configs import cvxpy_depth

from ccgmpc.design.model import Model
from ccgmpc.design.reachability import with_obstacle
from ccgmpc.offline import compile as cc
from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG
from ccgmpc.studies import algorithm3, conservatism, obstacles, regulator, tables, timing
from ccgmpc.studies.common import THESIS_CFG, TOY_CFG, ray_extent
from ccgmpc.studies.report import Report
from ccgmpc.studies.reproduce import parser

KEY = "thesis_phantom/thesis"


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Report:
    return Report(tmp_path_factory.mktemp("report"))


@pytest.fixture(scope="module")
def thesis_build(built: Callable[[str, str], Path]) -> Path:
    """The thesis-mode build of the thesis config (no generated solvers)."""
    return built(THESIS_CFG.stem, "thesis")


@pytest.fixture(scope="module")
def thesis_model(model_of: Callable[[str], Model]) -> Model:
    return model_of("thesis_phantom")


def test_tables_reproduce_the_generator_counts(thesis_model: Model, report: Report) -> None:
    res = tables.compute(thesis_model, repeats=1)
    assert {k: g for k, (g, _) in res.terminal.items()} == {
        "thesis": 39,
        "inner": 36,
        "finf": 30_003,
    }
    assert {k: g for k, (g, _) in res.roa.items()} == {"thesis": 183, "finf": 30_147}
    assert all(t > 0 for _, t in [*res.terminal.values(), *res.roa.values()])
    tables.render(report, res)
    assert ("Table 5.1 F_∞ generators", "30 003", "30,003", "") in report.headline
    assert "| F_s (eq. 4.17) | 39 | 39 |" in report.sections[-1]


def test_tables_verdicts_refute_fs_and_certify_omega(thesis_model: Model) -> None:
    m = thesis_model
    res = tables.compute(m, 1, methods=("thesis", "certified"), roa_from=())
    assert tables.rpi_verdict("thesis", res.sets["thesis"], m.A_cl, m.D).startswith(
        "no: sticks out"
    )
    assert tables.rpi_verdict("certified", res.sets["certified"], m.A_cl, m.D).startswith("yes")


def test_conservatism_on_small_samples(report: Report) -> None:
    res = conservatism.compute(seed=0, toy_samples=150, quad_samples=6)
    toy_l2, toy_linf = (res.toy[v] for v, _ in conservatism.TOY_VARIANTS)
    assert toy_l2.accepted == 150 and 0.20 < toy_l2.outside / toy_l2.accepted < 0.45
    assert 0.30 < toy_l2.area_gap < 0.34  # thesis ≈ 32 %, exact outlines: 32.7 %
    assert toy_linf.outside == 0 and abs(toy_linf.area_gap) < 1e-3  # the regions coincide
    q = res.quad
    assert q.ccg_generators == 183
    assert q.support_outside > 0.5  # CZ vertices are corners of boxes that replaced balls
    assert 1.0 < q.depth_max < np.sqrt(3) + 1e-3
    assert 0 <= q.hit_and_run_outside <= q.n_hit_and_run == 6
    assert -0.1 < q.radial_gap < 1.0
    conservatism.render(report, res)
    assert (report.out / "figures" / "fig5_7_toy_cz_vs_ccg.png").stat().st_size > 10_000


def test_algorithm3_on_two_directions(
    thesis_build: Path, thesis_model: Model, report: Report
) -> None:
    ctrl = Controller.load(thesis_build)
    res = algorithm3.compute(ctrl, thesis_model, runs=2, seed=0)
    X12 = ctrl.sequence[ctrl.sequence_length]
    assert res.generators == X12.n_generators == 183
    assert res.eps == pytest.approx(1e-6 * np.abs(X12.G).sum(axis=1).max())
    for v in res.variants.values():
        assert v.runs == 2 and all(0 <= n <= 2 for n in v.counts.values())
        assert v.counts["issue"] >= max(v.counts["first"], v.counts["ladder"], v.counts["fallback"])
    without, shrunk = (res.variants[k] for k in algorithm3.VARIANTS)
    assert shrunk.max_depth_excess <= without.max_depth_excess + 1e-9
    algorithm3.render(report, res)
    assert "## 3. Algorithm 3" in report.sections[-1]


@pytest.fixture(scope="module")
def regulator_result(thesis_build: Path) -> regulator.RegulatorResult:
    return regulator.compute(
        {KEY: thesis_build},
        runs=1,
        seed=0,
        workers=1,
        disturbances={KEY: ("none",)},
        figure_cases=((KEY, "none", "thesis config, d = 0"),),
        per_kind=1,
    )


def test_regulator_reaches_the_terminal_set_without_disturbance(
    regulator_result: regulator.RegulatorResult, report: Report
) -> None:
    cells = regulator_result.campaigns
    assert set(cells) == {f"{KEY}/{s}/none" for s in regulator.STARTS}
    for camp in cells.values():
        s = camp.summary
        assert s.runs == 2 and s.reached == 2 and s.runs_violating == 0  # thesis §5.5: 100 %
    assert len(regulator_result.trajectories[KEY]) == 3
    regulator.render(report, regulator_result)
    assert (report.out / "figures" / "fig5_12_regulator_ticks.png").exists()


def test_obstacle_sets_at_x8() -> None:
    """O_8 = X_8 ∩ 𝕆 with 𝕆 centred at x = 1.5 m (X_8 spans x ∈ ±1.94 m); sets above 8 kept."""
    case = obstacles.CASES[0]
    st = obstacles.setup_case(case, THESIS_CFG.read_text())
    assert st.reach == pytest.approx(1.94, abs=0.01)
    assert st.centre[0] == pytest.approx(1.5)
    m = st.model
    seq = with_obstacle(st.design.sequence, case.k, st.obstacle, m.A, m.B, m.U)
    lo, hi = seq[8].interval_hull()
    assert lo[0] == pytest.approx(0.5, abs=1e-6) and hi[0] == pytest.approx(st.reach, abs=1e-6)
    assert seq[9] is st.design.sequence[9]
    assert [Z.n_generators for Z in seq][:9] == [816, 774, 720, 654, 576, 486, 384, 270, 144]


def _cvxpy_u0(mpc: cc.MPCProblem, x: np.ndarray) -> np.ndarray | None:
    """u(0) of cvxpy's own solve of eq. 4.22 at x̂ = x, None when cvxpy finds it infeasible."""
    mpc.x_param.value = x
    mpc.problem.solve(solver=cp.CLARABEL)
    if mpc.problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return None
    assert mpc.problem.status == cp.OPTIMAL, mpc.problem.status
    return np.asarray(mpc.u.value)[:, 0]


@pytest.mark.slow
def test_obstacle_case_at_x8_flies(report: Report, monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled obstacle controller (about 30 s of CPU for 13 problems), every run
    replayed against cvxpy's own solve of the obstacle problem: each tick the run calls
    feasible is feasible for cvxpy with the same u(0) (to 10⁻⁴ r_U), the tick it ends at
    is infeasible for cvxpy, and "reached" is X_0 membership of the last states by cvxpy."""
    case = obstacles.CASES[0]
    made: list[tuple[Controller, Model]] = []
    original = obstacles.obstacle_controller

    def capture(model: Model, *args: object) -> tuple[Controller, tuple[CCG, ...]]:
        c, seq = original(model, *args)  # type: ignore[arg-type]
        made.append((c, model))
        return c, seq

    monkeypatch.setattr(obstacles, "obstacle_controller", capture)
    res = obstacles.compute(runs=1, seed=0, cases=(case,))[case.label]
    ((c, model),) = made
    problems = {m.index: cc.mpc_problem(model, m.stage_sets) for m in cc.family(model, c.design)}
    tol = 1e-4 * max(model.U.norm_bound(), 1.0)
    runs = {kind: (states, k_fail) for kind, states, k_fail in res.shown_runs}
    assert set(runs) == set(obstacles.START_KINDS)

    def problem_at(t: int) -> cc.MPCProblem:  # the thesis' index rule j = max((n_h − 1)N − t, 0)
        return problems[max((c.n_horizons - 1) * c.N - t, 0)]

    for kind, (states, k_fail) in runs.items():
        flown = len(states) - 1
        for t in range(flown):
            u0 = _cvxpy_u0(problem_at(t), states[t])
            assert u0 is not None, (kind, t)
            u_run = np.linalg.lstsq(c.B, states[t + 1] - c.A @ states[t], rcond=None)[0]
            assert np.abs(u_run - u0).max() <= tol, (kind, t, np.abs(u_run - u0).max())
        if k_fail is not None:
            assert k_fail == flown
            assert (
                _cvxpy_u0(problems[max((c.n_horizons - 1) * c.N - k_fail, 0)], states[-1]) is None
            )
        reached = k_fail is None and any(
            cvxpy_depth(c.terminal, y) <= 1 + 1e-6 for y in states[-3:]
        )
        s = res.stats[kind]
        assert (s.runs, s.feasible, s.reached) == (1, int(k_fail is None), int(reached))
    with pytest.raises(KeyError):  # the headline needs both cases
        obstacles.render(report, {case.label: res})


def test_timing_of_a_toy_cold_build(regulator_result: regulator.RegulatorResult) -> None:
    res = timing.compute(
        regulator_result.campaigns,
        {KEY: {"design": 0.1}},
        cold=((KEY, TOY_CFG, "thesis"),),
        solve_keys=(KEY,),
    )
    (b,) = res.builds
    assert b.wall > 0 and "--no-codegen" in b.command and b.stages == {"design": 0.1}
    (s,) = res.solves
    assert s.ticks > 0 and s.p50 is not None and 0 < s.p50 <= s.p99
    assert s.per_trajectory is not None and s.per_trajectory >= s.p50


def test_ray_extent_matches_a_box() -> None:
    lo, hi = ray_extent(CCG.box([2.0, 1.0]), np.zeros(2), np.array([1.0, 0.0]), 10.0)
    assert lo == pytest.approx(-2.0, abs=1e-6) and hi == pytest.approx(2.0, abs=1e-6)


def test_the_script_keeps_its_options() -> None:
    args = parser().parse_args(["--runs", "3", "--only", "25", "--out", "x"])
    assert (args.runs, args.only, args.out, args.workers, args.quad_samples) == (
        3,
        "25",
        Path("x"),
        2,
        300,
    )
