"""Governor invariants on the linear plant, checked by independent cvxpy membership programs."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from ccgmpc.data.reader import read_artifacts
from ccgmpc.flight.governor import (
    LineProblem,
    ReferenceGovernor,
    ReferencePath,
    geofence_margin,
    position_envelope,
)
from ccgmpc.flight.loop import LinearPlant, fly
from ccgmpc.flight.mission import parse_mission
from ccgmpc.plant.vehicle import Vehicle
from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG

MISSION_30M = """
frame: ned
geofence: {min: [-10, -40, -10], max: [40, 10, 10]}
waypoints:
  - {position: [0, 0, 0]}
  - {position: [30, 0, 0], yaw: 1.0}
"""


def _inside(S: CCG, x: np.ndarray, tol: float = 1e-6, radius: float = 1.0) -> bool:
    """x ∈ S by a cvxpy feasibility program: G ξ + c = x, A ξ = b, block norms ≤ radius + tol."""
    xi = cp.Variable(S.n_generators)
    constraints = [S.G @ xi + S.c == x]
    if S.n_constraints:
        constraints.append(S.A @ xi == S.b)
    for kind, sl in S.blocks():
        norm = cp.norm(xi[sl], "inf" if kind == "linf" else 2)
        constraints.append(norm <= radius + tol)
    problem = cp.Problem(cp.Minimize(0), constraints)
    problem.solve(solver=cp.CLARABEL)
    return problem.status == cp.OPTIMAL


@pytest.fixture(scope="module")
def flown(cache_file):
    artifacts = read_artifacts(cache_file)
    controller = Controller.from_artifacts(artifacts)
    vehicle = Vehicle.from_artifacts(artifacts)
    mission = parse_mission(MISSION_30M, "thirty")
    plant = LinearPlant(controller, "vertex", np.random.default_rng(7))
    log = fly(controller, vehicle, mission, plant, disturbance="vertex", hold_ticks=3)
    return controller, mission, log


def test_mission_with_30m_legs_completes_under_vertex_disturbances(flown) -> None:
    controller, _, log = flown
    assert log.goal_reached
    assert log.constraint_violations == 0 and log.violations["fallback"] == 0
    assert {t.mode for t in log.ticks} <= {"mpc", "lqr"}
    final = np.array([30.0, 0.0, 0.0])
    e = log.states[-1] - np.r_[final, np.zeros(6)]
    assert _inside(controller.terminal, e)


def test_every_tick_solves_its_certified_problem(flown) -> None:
    controller, _, log = flown
    J = controller.sequence_length
    for tick in log.ticks:
        assert 0 <= tick.certified_index <= J
        if tick.mode == "mpc":
            assert tick.index == max(tick.certified_index, 1)
    for k in range(0, len(log.ticks), 7):
        tick = log.ticks[k]
        e = log.states[k] - np.r_[log.references[k], np.zeros(6)]
        assert _inside(controller.sequence[tick.certified_index], e), k


def test_setpoint_never_moves_backwards_and_stays_on_the_path(flown) -> None:
    controller, _, log = flown
    s = np.array([t.s for t in log.ticks])
    assert np.all(np.diff(s) >= 0)
    assert s[-1] == pytest.approx(30.0)
    refs = np.array([t.reference for t in log.ticks])
    assert np.allclose(refs[:, 0], s) and np.allclose(refs[:, 1:], 0.0)
    J = controller.sequence_length
    assert all(t.certified_index == J for t in log.ticks if t.advanced)


def test_line_problem_matches_bisection_with_independent_membership(cache_file) -> None:
    controller = Controller.load(cache_file)
    S = controller.sequence[-1]
    gen = np.random.default_rng(3)
    direction = np.array([0.6, 0.8, 0.0])
    w = np.r_[direction, np.zeros(6)]
    problem = LineProblem(S, w)
    for e in S.sample(2, gen):
        t_star = problem.furthest(e, 0.0, 10.0)
        assert t_star is not None
        lo, hi = 0.0, 10.0
        for _ in range(24):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if S.contains(e - mid * w, tol=0.0) else (lo, mid)
        assert t_star == pytest.approx(lo, abs=1e-4)
    outside = np.r_[50.0, np.zeros(8)]
    assert problem.furthest(outside, 0.0, 1.0) is None


def test_start_outside_the_region_and_a_speed_cap(cache_file) -> None:
    controller = Controller.load(cache_file)
    path = ReferencePath(np.array([[0.0, 0, 0], [10, 0, 0]]), np.zeros(2))
    governor = ReferenceGovernor(controller, path, max_speed=1.0)
    with pytest.raises(ValueError, match="outside the region of attraction"):
        governor.start(np.r_[5.0, np.zeros(8)])
    first = governor.start(np.zeros(9))
    assert first.advanced and first.s == pytest.approx(controller.Ts * 1.0)
    assert first.index == controller.sequence_length
    governor.index = -1  # as after a fallback step: no advance until x − x̄(r) ∈ S_J again
    lost = governor.decide(np.r_[5.0, np.zeros(8)])
    assert (lost.index, lost.tick, lost.advanced, lost.s) == (-1, 0, False, first.s)
    back = governor.decide(np.r_[first.s, np.zeros(8)])
    assert back.index == controller.sequence_length and back.advanced


def test_reference_path_geometry() -> None:
    pts = np.array([[0.0, 0, 0], [0, 0, 0], [3, 4, 0], [3, 4, 12]])
    path = ReferencePath(pts, np.array([0.0, 0.0, 0.5, 1.0]))
    assert path.length == pytest.approx(17.0)
    assert np.allclose(path.at(2.5), [1.5, 2.0, 0.0])
    assert np.allclose(path.at(11.0), [3, 4, 6])
    assert np.allclose(path.at(99.0), [3, 4, 12])
    assert path.yaw_at(1.0) == 0.5 and path.yaw_at(6.0) == 1.0


def test_position_envelope_holds_the_sampled_positions(cache_file) -> None:
    controller = Controller.load(cache_file)
    lo, hi = position_envelope(controller)
    points = controller.sequence[-1].sample(300, np.random.default_rng(4))[:, :3]
    assert np.all(points >= lo) and np.all(points <= hi)
    path = ReferencePath(np.array([[0.0, 0, 0], [10, 0, 0]]), np.zeros(2))
    margin = geofence_margin(controller, path, np.array([-5.0, -5, -5]), np.array([15.0, 5, 5]))
    expected = min((lo + 5.0).min(), 15.0 - 10.0 - hi[0], 5.0 - hi[1], 5.0 - hi[2])
    assert margin == pytest.approx(expected, abs=1e-12)


def test_hover_setpoint_is_a_one_waypoint_mission(cache_file) -> None:
    """Hover at r = (0.4, 0, −1) with yaw 1 rad from rest at (0, 0, −1): e = x − x̄(r) ends in F."""
    artifacts = read_artifacts(cache_file)
    controller = Controller.from_artifacts(artifacts)
    vehicle = Vehicle.from_artifacts(artifacts)
    mission = parse_mission(
        "geofence: {min: [-5, -5, -5], max: [5, 5, 0]}\nstart: [0, 0, -1]\n"
        "waypoints: [{position: [0.4, 0, -1], yaw: 1.0}]",
        "hover",
    )
    plant = LinearPlant(controller)
    log = fly(controller, vehicle, mission, plant, hold_ticks=20)
    assert log.goal_reached and log.constraint_violations == 0
    e = log.states[-1] - np.r_[0.4, 0.0, -1.0, np.zeros(6)]
    assert _inside(controller.terminal, e)
    assert abs(plant.estimate().yaw - 1.0) < 0.5 * 1.0


CORNER = """
frame: ned
geofence: {{min: [-10, -10, -10], max: [20, 20, 10]}}
waypoints:
  - {{position: [0, 0, 0]}}
  - {{position: [8, 0, 0]}}
  - {{position: [8, 8, 0]}}
acceptance_radius: {radius}
"""


@pytest.fixture(scope="module")
def corner_flights(cache_file):
    """The same 90° corner flown with the default hold (0.3 m) and without, vertex d."""
    artifacts = read_artifacts(cache_file)
    controller = Controller.from_artifacts(artifacts)
    vehicle = Vehicle.from_artifacts(artifacts)
    logs = {}
    for radius in ("0.3", "null"):
        mission = parse_mission(CORNER.format(radius=radius), f"corner {radius}")
        plant = LinearPlant(controller, "vertex", np.random.default_rng(3))
        logs[radius] = fly(controller, vehicle, mission, plant, disturbance="vertex", hold_ticks=2)
    return controller, logs


def _past_the_corner_early(controller, log) -> list[bool]:
    """Per tick with the setpoint past the corner w = (8, 0, 0): was the vehicle still
    farther than 0.3 m from w and outside w's terminal set (cvxpy)?  Only the first tick of
    each pass is decisive, so every tick is tested until the first one past the corner."""
    w = np.array([8.0, 0.0, 0.0])
    out = []
    for k, tick in enumerate(log.ticks):
        if tick.s <= 8.0 + 1e-9:
            continue
        e = log.states[k] - np.r_[w, np.zeros(6)]
        out.append(np.linalg.norm(e[:3]) > 0.3 and not _inside(controller.terminal, e))
        break
    return out


def test_the_setpoint_waits_at_a_corner_until_the_vehicle_reaches_it(corner_flights) -> None:
    """Both sides of the hold: with acceptance_radius 0.3 the first tick whose setpoint is
    past the corner starts from a vehicle within 0.3 m of it or in its terminal set, and the
    mission completes (no stall); with null the setpoint turns the corner while the vehicle
    is still away from it, and the mission is faster."""
    controller, logs = corner_flights
    held, free = logs["0.3"], logs["null"]
    assert held.goal_reached and free.goal_reached
    assert held.constraint_violations == 0 and held.violations["fallback"] == 0
    assert _past_the_corner_early(controller, held) == [False]
    assert _past_the_corner_early(controller, free) == [True]
    assert len(free.ticks) < len(held.ticks)


def test_the_setpoint_accelerates_at_most_max_acceleration(cache_file) -> None:
    """Both sides of max_acceleration: with 3 m/s² every advance exceeds the last by at most
    3·Ts² (the first from rest included); with null the first advance alone is larger."""
    artifacts = read_artifacts(cache_file)
    controller = Controller.from_artifacts(artifacts)
    vehicle = Vehicle.from_artifacts(artifacts)
    steps = {}
    for limit in ("3", "null"):
        text = CORNER.format(radius="0.3") + f"max_acceleration: {limit}\nmax_ticks: 60\n"
        mission = parse_mission(text, f"ramp {limit}")
        plant = LinearPlant(controller, "none", np.random.default_rng(0))
        log = fly(controller, vehicle, mission, plant, hold_ticks=0)
        s = np.array([0.0, *(t.s for t in log.ticks)])
        steps[limit] = np.diff(s)
    bound = 3.0 * controller.Ts**2
    assert np.all(np.diff(np.r_[0.0, steps["3"]]) <= bound + 1e-12)
    assert steps["3"].max() > 10 * bound  # the limit shapes the start, it does not stall
    assert steps["null"][0] > 2 * bound
