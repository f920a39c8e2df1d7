"""The trajectory governor's invariant on the linear plant under vertex disturbances, with a
moving reference (configs/phantom4pro-cruise.yaml), against independent cvxpy programs:
e_k ∈ S_{m_k} at every tick, and the true state and input inside the vehicle's untightened
sets while the reference moves at its full speed."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest

from ccgmpc.data.reader import read_artifacts
from ccgmpc.flight.governor import TrajectoryGovernor
from ccgmpc.flight.loop import LinearPlant
from ccgmpc.flight.mission import load_mission, parse_mission
from ccgmpc.flight.tracking import fly_reference, mission_plan
from ccgmpc.plant.vehicle import Vehicle
from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG
from ccgmpc.sim.profile import jerk_limited_time

SQUARE = Path(__file__).resolve().parents[1] / "configs" / "missions" / "square.yaml"

MISSION = """
frame: ned
geofence: {min: [-10, -10, -10], max: [40, 20, 10]}
waypoints:
  - {position: [0, 0, 0]}
  - {position: [24, 0, 0]}
  - {position: [24, 3, -2], yaw: 1.0}
max_speed: 5.0
"""
VELOCITY_MAX = np.array([10.0, 10.0, 6.0])
THRUST_RADIUS = 18.0 / 1.375
INPUT_RADIUS = 3.0 * 2 * np.pi / 1.375


def depth(S: CCG, y: np.ndarray) -> float:
    """min t s.t. y = G ξ + c, A ξ = b, every block norm ≤ t (y ∈ S iff t ≤ 1), in cvxpy."""
    xi, t = cp.Variable(S.n_generators), cp.Variable()
    cons = [S.G @ xi + S.c == y]
    if S.n_constraints:
        cons.append(S.A @ xi == S.b)
    cons += [cp.norm(xi[sl], "inf" if k == "linf" else 2) <= t for k, sl in S.blocks()]
    cp.Problem(cp.Minimize(t), cons).solve(solver=cp.CLARABEL)
    return float(t.value)


def support(S: CCG, direction: np.ndarray) -> float:
    xi = cp.Variable(S.n_generators)
    cons = [cp.norm(xi[sl], "inf" if k == "linf" else 2) <= 1 for k, sl in S.blocks()]
    if S.n_constraints:
        cons.append(S.A @ xi == S.b)
    problem = cp.Problem(cp.Maximize(direction @ (S.G @ xi + S.c)), cons)
    problem.solve(solver=cp.CLARABEL)
    return float(problem.value)


@pytest.fixture(scope="module")
def flown(built):
    artifacts = read_artifacts(built("phantom4pro-cruise", "robust"))
    controller = Controller.from_artifacts(artifacts, time_budget=math.inf)  # no wall clock
    vehicle = Vehicle.from_artifacts(artifacts)
    mission = parse_mission(MISSION, "leg")
    plan = mission_plan(controller, mission, artifacts.reference)
    J = controller.sequence_length
    start = controller.sequence[J].center_point() + plan.states[0]
    plant = LinearPlant(controller, "vertex", np.random.default_rng(3))
    log = fly_reference(
        controller, vehicle, mission, plant, plan, disturbance="vertex", hold_ticks=3, x0=start
    )
    return controller, plan, plant, log


def test_error_stays_in_its_certified_set_while_the_reference_moves(flown) -> None:
    controller, plan, _, log = flown
    assert log.goal_reached and log.violations["fallback"] == 0
    assert log.ticks[0].certified_index == controller.sequence_length
    assert any(t.mode == "mpc" for t in log.ticks)
    for t in log.ticks:
        e = log.states[t.k] - plan.at(t.k)[0]
        region = controller.sequence[t.certified_index]
        assert depth(region, e) <= 1 + 1e-6, (t.k, t.certified_index)


def test_true_state_and_input_stay_in_the_vehicle_sets_at_full_speed(flown) -> None:
    _, plan, plant, log = flown
    x = log.states
    assert 4.9 < np.linalg.norm(plan.states[:, 3:6], axis=1).max() <= 5.0 + 1e-9
    assert np.all(np.abs(x[:, 3:6]) <= VELOCITY_MAX)
    thrust = np.linalg.norm(x[:, 6:9] - [0.0, 0.0, 9.8], axis=1)
    assert thrust.max() <= THRUST_RADIUS
    inputs = np.array([t.u_norm for t in log.ticks])
    assert inputs.max() <= INPUT_RADIUS * (1 + 1e-9)
    assert len(plant.disturbances) == len(log.ticks)


def test_tightened_velocity_and_thrust_by_support_functions(flown, built) -> None:
    """h_{X_v}(±e_i) + V_i ≤ v_max,i and the farthest point of X_a ⊕ Ā from (0, 0, g) within
    Tmax/m, the farthest distance of a ball read off its support function and that of the
    ellipsoid Ā in closed form; the cylinder the budget used to mean would not fit."""
    controller, *_ = flown
    limits = read_artifacts(built("phantom4pro-cruise", "robust")).reference
    box = np.array([limits.speed[0], limits.speed[0], limits.speed[1]])
    for i in range(3):
        for sign in (1.0, -1.0):
            direction = np.zeros(9)
            direction[3 + i] = sign
            assert support(controller.X, direction) + box[i] <= VELOCITY_MAX[i]
    a_h, a_v = limits.acceleration
    up, down = np.zeros(9), np.zeros(9)
    up[8], down[8] = -1.0, 1.0
    radius = (support(controller.X, down) + support(controller.X, up)) / 2
    centre_z = (support(controller.X, down) - support(controller.X, up)) / 2
    assert radius + ellipsoid_farthest(a_h, a_v, centre_z - 9.8) <= THRUST_RADIUS
    assert radius + np.hypot(a_h, 9.8 - centre_z + a_v) > THRUST_RADIUS


def ellipsoid_farthest(a_h: float, a_v: float, d: float) -> float:
    """max ‖(ā_xy, d + ā_z)‖ over the ellipsoid ‖(ā_xy/a_h, ā_z/a_v)‖ ≤ 1, in closed form: on
    its boundary ā = (a_h cos t, a_v sin t) the square is the quadratic
    (a_v² − a_h²) σ² + 2 d a_v σ + a_h² + d² in σ = sin t ∈ [−1, 1], whose maximum is at an
    end or, when it is concave, at σ* = d a_v / (a_h² − a_v²) if that lies inside."""
    f = lambda x: (a_v**2 - a_h**2) * x**2 + 2 * d * a_v * x + a_h**2 + d**2  # noqa: E731
    candidates = [-1.0, 1.0]
    if a_h > a_v and abs(d * a_v / (a_h**2 - a_v**2)) <= 1:
        candidates.append(d * a_v / (a_h**2 - a_v**2))
    return float(np.sqrt(max(f(x) for x in candidates)))


def test_governor_refuses_a_start_outside_every_set(flown) -> None:
    controller, plan, *_ = flown
    governor = TrajectoryGovernor(controller, plan)
    far = plan.states[0] + np.r_[30.0, np.zeros(8)]
    with pytest.raises(ValueError, match="outside every set"):
        governor.start(far)


def test_after_a_fallback_the_largest_certified_index_is_restored(flown) -> None:
    """Out of the model (m = −1) the governor takes the largest m with e ∈ S_m, here for
    e = 0 (the reference itself), against the cvxpy depths of 0 in every S_m."""
    controller, plan, *_ = flown
    governor = TrajectoryGovernor(controller, plan)
    governor.start(plan.states[0])
    governor.index = -1
    k = plan.ticks // 2
    decision = governor.decide(k, plan.at(k)[0])
    depths = [depth(S, np.zeros(9)) for S in controller.sequence]
    expected = max(m for m, t in enumerate(depths) if t <= 1 - 1e-5)
    assert decision.index == expected and expected < controller.sequence_length
    assert decision.tick == controller.sequence_length - max(expected, 1)
    assert np.array_equal(decision.feedforward, plan.jerks[k])


def test_cruise_budget_plans_the_square_within_its_target_and_the_jerk_4_budget_did_not(
    built,
) -> None:
    """The shipped budget (‖j̄‖ ≤ 4.7 m/s³) plans the square in at most 1.25× the ruckig time of
    the jerk-limited profile (sim/profile.py, independent of the planner); the budget before it
    (‖j̄‖ ≤ 4, a path acceleration of 0.1 m/s² vertically), through the same model, did not."""
    pytest.importorskip("ruckig")
    artifacts = read_artifacts(built("phantom4pro-cruise", "robust"))
    controller = Controller.from_artifacts(artifacts, time_budget=math.inf)
    mission = load_mission(SQUARE)
    path = mission.path_ned()
    target = 1.25 * jerk_limited_time(
        path[0], path[1:], Vehicle.from_artifacts(artifacts), VELOCITY_MAX, mission.max_speed
    )
    shipped = artifacts.reference
    assert mission_plan(controller, mission, shipped).ticks * controller.Ts <= target
    before = dataclasses.replace(
        shipped, jerk=4.0, acceleration=(shipped.acceleration[0], 0.1 + 0.975 * 1.0)
    )
    assert mission_plan(controller, mission, before).ticks * controller.Ts > target
