"""Closed loop on a real robust build of configs/phantom4pro.yaml (built once per session).

The robust guarantee (docs/architecture.md): from any x ∈ S_m, every d ∈ D keeps
x⁺ ∈ S_{m−1}, so runs from the region of attraction reach the terminal set in
J = n_horizons·N ticks with no constraint violation and no infeasible tick.
"""

from __future__ import annotations

import re
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.offline import compile as cc
from ccgmpc.plant.disturbance import disturbance_vertices
from ccgmpc.runtime import Controller
from ccgmpc.sim.linear import next_set, simulate, start_state


@pytest.fixture(scope="session")
def ctrl(cache_file: Path) -> Controller:
    return Controller.load(cache_file, time_budget=3600.0)  # records independent of CPU load


@pytest.mark.parametrize("start", ["boundary", "interior"])
@pytest.mark.parametrize("disturbance", ["random", "vertex"])
@pytest.mark.parametrize("seed", [0, 1])
def test_closed_loop_reaches_terminal_set(
    ctrl: Controller, start: str, disturbance: str, seed: int
) -> None:
    x0 = start_state(ctrl, start, seed)  # type: ignore[arg-type]
    traj = simulate(ctrl, x0, ctrl.sequence_length + 5, disturbance, rng=seed)  # type: ignore[arg-type]
    assert traj.violations == 0 and traj.fallback_ticks == traj.first_choice_missed_ticks == 0
    assert traj.reached_terminal_at is not None and traj.reached_terminal_at <= ctrl.sequence_length
    # the first-choice problem is always feasible: no ladder step is ever needed
    assert all(r.index == ctrl.index_for_tick(r.k) for r in traj.records if r.mode == "mpc")
    assert traj.records[traj.reached_terminal_at].mode == "lqr"
    assert ctrl.terminal.contains(traj.states[-1], 1e-6)  # RPI: it stays there
    D = ctrl.D
    assert all(D.contains(d, 1e-9) for d in traj.disturbances)


def test_worst_case_disturbance_from_the_boundary(ctrl: Controller) -> None:
    x0 = start_state(ctrl, "boundary", 7)
    traj = simulate(ctrl, x0, ctrl.sequence_length + 2, "worst")
    assert traj.violations == 0 and traj.fallback_ticks == traj.first_choice_missed_ticks == 0
    assert traj.reached_terminal_at is not None
    # tick 0: the chosen vertex maximises the depth of x⁺ in S_{J−1}
    res = ctrl.step(x0, 0)
    target = next_set(ctrl, res, 0)
    assert target is ctrl.sequence[ctrl.sequence_length - 1]
    nominal = ctrl.A @ x0 + ctrl.B @ res.u
    depths = [target.membership_depth(nominal + v) for v in disturbance_vertices(ctrl.D)]
    np.testing.assert_allclose(target.membership_depth(traj.states[1]), max(depths), atol=1e-7)
    assert max(depths) <= 1.0 + 1e-6


def test_trajectory_shapes_and_no_disturbance(ctrl: Controller) -> None:
    traj = simulate(ctrl, start_state(ctrl, "interior", 3), 6)
    assert traj.states.shape == (7, ctrl.n_x) and traj.inputs.shape == (6, ctrl.n_u)
    assert not traj.disturbances.any() and len(traj.records) == 6
    np.testing.assert_allclose(traj.states[1], ctrl.A @ traj.states[0] + ctrl.B @ traj.inputs[0])
    assert traj.solve_times.size == 6 and traj.records[0].u_norm == pytest.approx(
        np.linalg.norm(traj.inputs[0])
    )
    with pytest.raises(ValueError, match="disturbance"):
        simulate(ctrl, traj.states[0], 3, "gale")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="x0"):
        simulate(ctrl, traj.states[0][:3], 3)


def test_start_states_lie_where_they_should(ctrl: Controller) -> None:
    region = ctrl.sequence[ctrl.sequence_length]
    boundary = start_state(ctrl, "boundary", 0)
    assert 1.0 - 1e-4 < region.membership_depth(boundary) <= 1.0 + 1e-9
    assert region.contains(start_state(ctrl, "interior", 0))
    assert ctrl.terminal.contains(start_state(ctrl, "terminal", 0))
    assert ctrl.step(start_state(ctrl, "terminal", 1), 0).mode == "lqr"
    with pytest.raises(ValueError, match="start kind"):
        start_state(ctrl, "edge")  # type: ignore[arg-type]


@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
def test_parity_with_cvxpy_on_the_real_build(ctrl: Controller) -> None:
    """The runtime's plan is feasible and optimal against a separate, tightly solved cvxpy problem.

    The cost J(w) = Σ x_i'Q x_i + u_i'R u_i + x_N'P x_N is flat in the inputs w
    (Ts³/6 ≈ 1.7e-4 on the jerk), so u(0) is compared through the cost: J is
    2λ_min(R)-strongly convex in w, hence ‖w − w*‖ ≤ √(2 (J(w) − J(w*)) / (2λ_min(R)))
    for the optimum w* on the (convex) feasible set.
    """
    rng = np.random.default_rng(0)
    tight = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11, "max_iter": 500}
    strong = 2 * float(np.linalg.eigvalsh(ctrl.R).min())

    def plan(x: np.ndarray, inputs: np.ndarray) -> tuple[float, list[np.ndarray]]:
        states, cost = [x], 0.0
        for u in inputs:
            cost += x @ ctrl.Q @ x + u @ ctrl.R @ u
            x = ctrl.A @ x + ctrl.B @ u
            states.append(x)
        return cost + x @ ctrl.P @ x, states

    for member in cc.family(ctrl, ctrl.design):
        mpc = cc.mpc_problem(ctrl, member.stage_sets)
        x = member.region.sample(1, rng)[0]
        res = ctrl.step(x, ctrl.sequence_length - member.index)
        if res.mode == "lqr":
            continue
        assert res.index == member.index, res.status
        assert res.predicted_inputs is not None
        J_rt, states = plan(x, res.predicted_inputs)
        assert all(ctrl.U.contains(u, 1e-6) for u in res.predicted_inputs)
        assert all(ctrl.X.contains(s, 1e-6) for s in states[1:])
        assert all(S.contains(states[i], 1e-6) for i, S in member.stage_sets)
        mpc.x_param.value = x
        mpc.problem.solve(solver=cp.CLARABEL, **tight)
        J_opt, _ = plan(x, mpc.u_var.value.T)
        slack = 1e-9 * max(1.0, J_opt)
        assert J_rt <= J_opt + 1e-7 * max(1.0, J_opt), (member.index, J_rt, J_opt)
        bound = 2 * np.sqrt(2 * (max(J_rt - J_opt, 0.0) + slack) / strong)
        assert np.linalg.norm(res.u - mpc.u_var.value[:, 0]) <= bound


def test_cli_run(cache_file: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = runner.invoke(app, ["run", str(cache_file), "--disturbance", "random", "--seed", "2"])
    assert out.exit_code == 0, out.output
    assert re.search(r"reached the terminal set at tick \d+", out.output)
    assert (
        "constraint violations: 0" in out.output
        and "fallback ticks (no problem solved): 0" in out.output
        and "first choice missed (ladder or fallback): 0" in out.output
    )
    far = ",".join(["30"] + ["0"] * 8)
    out = runner.invoke(app, ["run", str(cache_file), "--x0", far, "--steps", "2"])
    assert out.exit_code == 1 and "fallback" in out.output
    out = runner.invoke(app, ["run", str(cache_file), "--x0", far, "--steps", "2", "--strict"])
    assert out.exit_code == 1
    assert runner.invoke(app, ["run", str(cache_file), "--x0", "1,2"]).exit_code == 2
    assert runner.invoke(app, ["run", str(cache_file), "--start", "edge"]).exit_code == 2
    assert runner.invoke(app, ["run", str(tmp_path / "missing.h5")]).exit_code == 2
    (tmp_path / "junk.h5").write_bytes(b"junk")
    assert runner.invoke(app, ["run", str(tmp_path / "junk.h5")]).exit_code == 2


def test_cli_run_time_budget(cache_file: Path) -> None:
    """--time-budget reaches the controller: a budget nobody meets gives fallback ticks that
    say so, inf removes it, and a value that is not a positive number is refused."""
    runner = CliRunner()
    tight = runner.invoke(app, ["run", str(cache_file), "--steps", "2", "--time-budget", "1e-6"])
    assert "fallback ticks (no problem solved): 2" in tight.output
    free = runner.invoke(app, ["run", str(cache_file), "--steps", "2", "--time-budget", "inf"])
    assert free.exit_code == 0 and "fallback ticks (no problem solved): 0" in free.output
    for bad in ("0", "-5", "abc", "nan"):
        out = runner.invoke(app, ["run", str(cache_file), "--time-budget", bad])
        assert out.exit_code == 2
        assert out.output.strip().splitlines()[-1].startswith("error: --time-budget")


def test_cli_run_from_a_spec_uses_the_cache(
    cache_file: Path, configs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`ccgmpc run SPEC` builds into ./cache once, then finds the same file again."""
    monkeypatch.chdir(tmp_path)
    spec = configs / "phantom4pro.yaml"
    runner = CliRunner()
    first = runner.invoke(app, ["run", str(spec), "--steps", "3"])
    assert first.exit_code == 0, first.output
    assert f"built: cache/{cache_file.name}" in first.output
    second = runner.invoke(app, ["run", str(spec), "--steps", "3"])
    assert f"cache hit: cache/{cache_file.name}" in second.output
    assert runner.invoke(app, ["run", str(configs / "thesis_phantom.yaml")]).exit_code == 2
