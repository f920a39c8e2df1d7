"""The thrust claim's lower bound against brute-force sampling and closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from ccgmpc.design.designer import SOLVER_MARGIN
from ccgmpc.design.reachability import robust_sequence
from ccgmpc.design.thrust import THRUST_CLAIM, min_norm_bounds, thrust_certificate
from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG

G_VEC = np.array([0.0, 0.0, 9.8])
A_Z = np.eye(9)[8:9]


def _cut(S: CCG, floor: float) -> CCG:
    """S ∩ {a_z ≤ g − floor}: the vertical thrust acceleration is at least ``floor``."""
    return S.intersect(CCG.box([20.0], [9.8 - floor - 20.0]), A_Z)


@pytest.fixture(scope="module")
def controller(cache_file) -> Controller:
    return Controller.load(cache_file)


def test_box_distance_matches_closed_form() -> None:
    box = CCG.box([1.0, 2.0, 0.5], [3.0, -1.0, 4.0])
    lower, primal = min_norm_bounds(box, range(3), G_VEC)
    nearest = np.clip(G_VEC, [2.0, -3.0, 3.5], [4.0, 1.0, 4.5])
    exact = float(np.linalg.norm(G_VEC - nearest))
    assert lower <= exact <= primal + 1e-7
    assert primal == pytest.approx(exact, abs=1e-6)


def test_bound_is_below_every_sample_of_a_constrained_set(controller) -> None:
    """S_J cut to a_z ≤ g − 4 has equality rows and a positive minimum; every sampled
    point lies above the certified bound, which is at least the closed-form 4."""
    cut = _cut(controller.sequence[-1], 4.0)
    lower, primal = min_norm_bounds(cut, range(6, 9), G_VEC)
    assert lower >= 4.0 - 1e-6
    points = cut.sample(400, np.random.default_rng(0))
    sampled = np.linalg.norm(points[:, 6:9] - G_VEC, axis=1).min()
    assert sampled >= lower
    assert lower <= primal <= sampled + 1e-9


def test_without_the_thrust_floor_the_sets_reach_free_fall_so_the_claim_is_a_note(
    controller, model_of
) -> None:
    model = model_of("phantom4pro")
    unfloored = robust_sequence(
        model.A, model.B, model.X, model.U, model.D, controller.sequence[0], 12, SOLVER_MARGIN
    ).sets
    claims, notes = thrust_certificate(model, unfloored)
    assert claims == [] and len(notes) == 1 and "NOT certified" in notes[0]
    # brute force backs it up: S_J holds states whose thrust is below T̃ = 3 N
    samples = unfloored[-1].sample(600, np.random.default_rng(1))
    thrust = model.vehicle.mass * np.linalg.norm(samples[:, 6:9] - G_VEC, axis=1)
    assert thrust.min() >= 0.0
    assert thrust.min() < model.vehicle.rate_thrust


def test_claim_passes_where_the_sets_keep_thrust_up(controller, model_of) -> None:
    """The same sets cut to a_z ≤ g − 3 certify the rate bound (T̃/m = 2.18 m/s²)."""
    model = model_of("phantom4pro")
    claims, notes = thrust_certificate(model, [_cut(S, 3.0) for S in controller.sequence])
    assert notes == () and claims[0].passed and claims[0].name == THRUST_CLAIM
    assert claims[0].margin >= 3.0 - model.r_U / model.vehicle.max_rate - 1e-6
