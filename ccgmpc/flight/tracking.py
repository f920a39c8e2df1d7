"""Fly a mission along a planned reference: x̄_k an exact model trajectory, j̄_k its feed-forward.

One tick k, with the plant's estimate (x, ψ) and the estimate â_k of the external
acceleration (â = 0 without an estimator):

1. the :class:`~ccgmpc.flight.governor.TrajectoryGovernor` gives x̄_k, j̄_k, ψ̄_k of the
   :class:`~ccgmpc.flight.reference.ReferencePlan` and the certified index m;
2. the controller computes u_e for e = x − (x̄_k + o_k), o_k = [0; 0; −â_k] the
   estimate's shift, at tick J − max(m, 1);
3. the vehicle gets u = j̄_k + u_e: :func:`~ccgmpc.flight.vehicle.command_from_jerk`
   of the total u at the real state, yaw rate ψ̇ = clip(ψ̄_k − ψ, ±Ω);
4. the plant advances one Ts; the estimator takes the mismatch x_{k+1} − A x_k − B u_k.

As x̄_{k+1} = A x̄_k + B j̄_k, the error obeys e⁺ = A e + B u_e + d exactly (the
estimate's shift adds the terms of :mod:`ccgmpc.flight.loop`), so the certificate
of the build applies to e unchanged; the build's ``reference.*`` claims turn e ∈ X,
u_e ∈ U into x ∈ the vehicle's X and u ∈ its U (docs/flight.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from ccgmpc.flight.estimator import EstimatorConfig
from ccgmpc.flight.governor import TrajectoryGovernor
from ccgmpc.flight.loop import (
    EstimateTrack,
    FlightLog,
    FlightTick,
    TickChecks,
    fly,
    in_terminal,
    mission_path,
    preflight_estimate,
    yaw_rate_command,
)
from ccgmpc.flight.mission import Mission
from ccgmpc.flight.reference import ReferenceLimits, ReferencePlan, plan_reference
from ccgmpc.flight.vehicle import command_from_jerk
from ccgmpc.plant.interface import Command, Plant
from ccgmpc.plant.vehicle import Vehicle
from ccgmpc.runtime import Controller


def mission_plan(
    controller: Controller, mission: Mission, limits: ReferenceLimits
) -> ReferencePlan:
    """The reference through the mission's path (NED) with the controller's (A, B); the
    mission's ``max_speed`` caps ‖v̄‖ on top of ``limits``."""
    path = mission_path(mission)
    if mission.max_speed is not None:
        top = (
            mission.max_speed
            if limits.max_speed is None
            else min(limits.max_speed, mission.max_speed)
        )
        limits = ReferenceLimits(limits.speed, limits.acceleration, limits.jerk, top)
    return plan_reference(controller.A, controller.B, path.points, path.yaws, limits)


def fly_reference(
    controller: Controller,
    vehicle: Vehicle,
    mission: Mission,
    plant: Plant,
    plan: ReferencePlan,
    *,
    plant_name: str = "linear",
    disturbance: str = "none",
    max_ticks: int | None = None,
    hold_ticks: int = 0,
    x0: npt.ArrayLike | None = None,
    estimator: EstimatorConfig | None = None,
    initial_estimate: npt.ArrayLike | None = None,
) -> FlightLog:
    """Fly ``plan`` on ``plant`` (the tick of the module docstring); the log's ``s`` is the
    arclength the reference has covered.  Stops ``hold_ticks`` after the goal (x̄ at rest
    at the final waypoint and e ∈ F) or after ``max_ticks`` (default the mission's, and
    at least the plan's length).  The plant starts at ``x0`` (default x̄_0 shifted by the
    initial estimate).  ValueError if x0 − x̄_0 lies in no S_m."""
    c = controller
    governor = TrajectoryGovernor(c, plan)
    track = EstimateTrack(c, estimator, initial_estimate)
    checks = TickChecks(c, vehicle, mission)
    arclength = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(plan.states[:, :3], axis=0), axis=1))]
    start = plan.states[0] + track.offset if x0 is None else np.asarray(x0, dtype=float)
    plant.reset(start, float(plan.yaws[0]))
    est = plant.estimate()
    decision = governor.start(est.x - track.offset)
    limit = max(mission.max_ticks, plan.ticks + 1) if max_ticks is None else max_ticks
    ticks: list[FlightTick] = []
    states, refs = [est.x.copy()], []
    goal_at: int | None = None
    k = 0
    while k < limit:
        if k > 0:
            decision = governor.decide(k, est.x - track.offset)
        e = est.x - decision.state - track.offset
        result = c.step(e, k=decision.tick)
        u = decision.feedforward + result.u
        yaw_rate = yaw_rate_command(decision.yaw - est.yaw, vehicle.max_rate)
        ctbr = command_from_jerk(
            u, est.x, vehicle, c.Ts, yaw_rate, yaw=est.yaw, attitude=est.attitude
        )
        next_region = governor.next_region(result)
        certified = decision.index
        governor.record(result)
        s = float(arclength[min(k, plan.ticks)])
        ticks.append(
            checks.record(
                k, result, certified, s, k < plan.ticks, decision.state[:3], est.x, e, u, ctbr,
                yaw_rate, track.history[-1],
            )
        )  # fmt: skip
        refs.append(decision.state[:3])
        if goal_at is None and governor.finished(k) and in_terminal(c, e, result.mode):
            goal_at = k
        successor, _, _ = plan.at(k + 1)
        plant.advance(Command(u, ctbr, successor + track.offset, next_region, k))
        previous, est = est, plant.estimate()
        track.update(previous.x, est.x, u)
        states.append(est.x.copy())
        k += 1
        if goal_at is not None and k > goal_at + hold_ticks:
            break
    refs.append(refs[-1] if refs else plan.states[0, :3])
    reference_states = np.array([plan.at(j)[0] for j in range(len(states))])
    feedforward = np.array([plan.at(j)[1] for j in range(len(ticks))]).reshape(-1, 3)
    return FlightLog(
        mission.name, plant_name, disturbance, tuple(ticks), np.array(states), np.array(refs),
        goal_at, float(arclength[-1]), c.Ts, vehicle.max_rate, np.array(track.history),
        estimator, reference_states, feedforward,
    )  # fmt: skip


def preflight_reference_estimate(
    controller: Controller,
    vehicle: Vehicle,
    mission: Mission,
    plant: Plant,
    estimator: EstimatorConfig,
    ticks: int,
) -> np.ndarray:
    """â after hovering ``ticks`` ticks at the mission's start on the reference that rests
    there (a plan of no leg), with the estimate running from â = 0: the ``initial_estimate``
    of :func:`fly_reference` (:func:`~ccgmpc.flight.loop.preflight_estimate` for a moving
    reference, whose build need not hold hover in S_J)."""
    if ticks < 1:
        raise ValueError(f"the pre-flight hover needs at least one tick, got {ticks}")
    path = mission_path(mission)
    rest = ReferencePlan.rest(controller.A, controller.B, path.points[0], float(path.yaws[0]))
    log = fly_reference(
        controller, vehicle, mission, plant, rest, max_ticks=ticks, hold_ticks=ticks,
        estimator=estimator,
    )  # fmt: skip
    return log.estimates[-1].copy()


def fly_planned(
    controller: Controller,
    vehicle: Vehicle,
    mission: Mission,
    plant: Plant,
    plan: ReferencePlan | None,
    **options: Any,
) -> FlightLog:
    """Fly ``mission`` as ``ccgmpc fly`` does: along ``plan`` (:func:`fly_reference`) when the
    build has a velocity reference, else through the reference governor
    (:func:`~ccgmpc.flight.loop.fly`); ``options`` go to either."""
    if plan is None:
        return fly(controller, vehicle, mission, plant, **options)
    return fly_reference(controller, vehicle, mission, plant, plan, **options)


def preflight_planned(
    controller: Controller,
    vehicle: Vehicle,
    mission: Mission,
    plant: Plant,
    plan: ReferencePlan | None,
    estimator: EstimatorConfig,
    ticks: int,
) -> np.ndarray:
    """The pre-flight hover that initialises â for :func:`fly_planned` with the same ``plan``."""
    hover = preflight_estimate if plan is None else preflight_reference_estimate
    return hover(controller, vehicle, mission, plant, estimator, ticks)
