"""The thrust floor: every set of the robust sequence keeps T ≥ T̃, checked independently.

‖a − g e₃‖ ≥ g − a_z, so a_z ≤ g − T̃/m on a set certifies the thrust floor there;
cvxpy maximises a_z over each S_j and brute-force samples back it up.
"""

from __future__ import annotations

from collections.abc import Callable

import cvxpy as cp
import numpy as np
import pytest
import yaml

from ccgmpc.design.designer import make_design
from ccgmpc.design.model import Model, build_model
from ccgmpc.design.spec import spec_from_dict
from ccgmpc.design.thrust import FLOOR_MARGIN, THRUST_CLAIM, thrust_floor
from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG

A_Z = 8


@pytest.fixture(scope="module")
def controller(cache_file) -> Controller:
    return Controller.load(cache_file)


@pytest.fixture(scope="module")
def model(model_of: Callable[[str], Model]) -> Model:
    return model_of("phantom4pro")


def _max_a_z(S: CCG) -> float:
    xi = cp.Variable(S.n_generators)
    cons = [cp.norm(xi[sl], "inf" if kind == "linf" else 2) <= 1 for kind, sl in S.blocks()]
    if S.n_constraints:
        cons.append(S.A @ xi == S.b)
    problem = cp.Problem(cp.Maximize(S.G[A_Z] @ xi + S.c[A_Z]), cons)
    problem.solve(solver=cp.CLARABEL)
    assert problem.status == "optimal"
    return float(problem.value)


def test_default_build_certifies_the_rate_bound(controller: Controller) -> None:
    claims = {c.name: c for c in controller.certificate.claims}
    assert claims[THRUST_CLAIM].passed and claims[THRUST_CLAIM].margin > 0
    assert not any(THRUST_CLAIM in note for note in controller.certificate.notes)


def test_cvxpy_keeps_a_z_below_the_floor_on_every_set(controller: Controller, model: Model) -> None:
    """max a_z over each S_j (cvxpy) ≤ g − T̃/m − δ, so T ≥ m (g − a_z) > T̃ on every S_j."""
    v = model.vehicle
    floor = v.g - v.rate_thrust / v.mass
    assert v.rate_thrust / v.mass == pytest.approx(model.r_U / v.max_rate, rel=1e-12)
    top = [_max_a_z(S) for S in controller.sequence]
    assert max(top) <= floor - FLOOR_MARGIN + 1e-7
    # the floor is active: without it the later sets reach past it (README: S_11 reached 0 N)
    assert max(top) >= floor - FLOOR_MARGIN - 1e-6


def test_sampled_thrust_never_drops_below_rate_thrust(controller: Controller, model: Model) -> None:
    v = model.vehicle
    g = np.array([0.0, 0.0, v.g])
    for j in (7, len(controller.sequence) - 1):
        samples = controller.sequence[j].sample(400, np.random.default_rng(j))
        thrust = v.mass * np.linalg.norm(samples[:, 6:9] - g, axis=1)
        assert thrust.min() >= v.rate_thrust


def test_no_floor_without_a_vertical_axis(model_of: Callable[[str], Model]) -> None:
    """A planar model keeps ‖a_T‖ ≥ g by itself; the three-axis model gets one half-space."""
    assert thrust_floor(model_of("thesis_planar")) == ()
    (H,) = thrust_floor(model_of("phantom4pro"))
    assert np.flatnonzero(H.normal).tolist() == [A_Z]


def test_with_an_estimate_the_floor_holds_on_the_true_states(configs) -> None:
    """The sets hold e; the true acceleration a = e_a − â, |â|∞ ≤ W, so cvxpy's max e_az over
    S_J plus W stays below g − T̃/m, and the claim (on the true states) passes."""
    data = yaml.safe_load((configs / "phantom4pro.yaml").read_text())
    data["name"] = "estimate"
    data["disturbance"]["estimate"] = {"bound": 1.0, "rate": 0.05}
    model = build_model(spec_from_dict(data))
    design = make_design(model, "robust")
    v = model.vehicle
    assert _max_a_z(design.sequence[-1]) + 1.0 <= v.g - v.rate_thrust / v.mass
    claims = {c.name: c for c in design.certificate.claims}
    assert claims[THRUST_CLAIM].passed
