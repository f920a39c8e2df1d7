"""The realised mismatch d_k = x_{k+1} − A x_k − B u_k and its membership in D."""

from __future__ import annotations

import numpy as np
import pytest

from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG
from ccgmpc.sim import mismatch
from ccgmpc.sim.linear import simulate, start_state


@pytest.fixture(scope="module")
def controller(cache_file) -> Controller:
    return Controller.load(cache_file, time_budget=float("inf"))


@pytest.mark.parametrize("law", ["random", "vertex", "none"])
def test_linear_plant_mismatch_is_the_injected_disturbance(controller, law):
    x0 = start_state(controller, "interior", 3)
    traj = simulate(controller, x0, 40, law, 7)
    d = mismatch.realised(traj.states, traj.inputs, controller.A, controller.B)
    assert np.abs(d - traj.disturbances).max() <= 1e-12
    report = mismatch.measure(d, controller.D, controller.groups)
    assert report.outside_fraction == 0.0
    assert report.outside_acceleration == 0.0
    acc = controller.groups["acceleration"]
    assert report.max_norm["acceleration"] == pytest.approx(
        np.abs(traj.disturbances[:, list(acc)]).max(), abs=1e-12
    )
    assert report.max_norm["position"] <= 1e-12


def test_box_membership_is_exact_against_brute_force_count():
    rng = np.random.default_rng(0)
    h = np.array([0.0, 0.0, 0.0, 0.1, 0.1, 0.1, 0.3, 0.2, 0.1])
    D = CCG.box(h)
    d = rng.uniform(-0.35, 0.35, (500, 9))
    d[:250, :3] = 0.0
    expected = [bool((np.abs(r[3:]) > h[3:]).any() or (r[:3] != 0).any()) for r in d]
    assert D.as_box() is not None
    assert mismatch.outside(d, D).tolist() == expected
    # the conic test of a general CCG agrees away from the boundary
    conic = [not D.contains(r, 1e-9) for r in d[:40]]
    assert conic == expected[:40]


def test_quantile_box_holds_the_quantile_jointly():
    rng = np.random.default_rng(1)
    d = rng.standard_normal((4000, 9)) * np.array([1e-3] * 3 + [1e-2] * 3 + [0.3] * 3)
    for q in (0.5, 0.9, 0.999):
        h = mismatch.quantile_box(d, q)
        held = (np.abs(d) <= h + 1e-15).all(axis=1).mean()
        assert held >= q
        assert held <= q + 5 / len(d)


BOX = {"position": [0.002] * 3, "velocity": [0.02] * 3, "acceleration": [0.1] * 3}


def test_robust_design_handles_a_per_component_box(configs, tmp_path):
    """A D on position, velocity and acceleration: the build certifies it, and on the linear
    plant with d at vertices of that box the true mismatch lies in D and nothing is violated."""
    import yaml

    from ccgmpc.offline.pipeline import build

    data = yaml.safe_load((configs / "phantom4pro.yaml").read_text())
    data["disturbance"] = {"box": BOX}
    spec = tmp_path / "boxed.yaml"
    spec.write_text(yaml.safe_dump(data))
    controller = Controller.load(
        build(spec, "robust", tmp_path / "cache").path, time_budget=float("inf")
    )
    h = np.concatenate([BOX["position"], BOX["velocity"], BOX["acceleration"]])
    assert np.allclose(controller.D.as_box()[1], h)
    for seed in range(3):
        x0 = start_state(controller, "boundary", seed)
        traj = simulate(controller, x0, 30, "vertex", seed)
        assert traj.violations == 0 and traj.fallback_ticks == 0
        d = mismatch.realised(traj.states, traj.inputs, controller.A, controller.B)
        report = mismatch.measure(d, controller.D, controller.groups)
        assert report.outside_fraction == 0.0
        assert report.max_norm["velocity"] == pytest.approx(0.02, abs=1e-12)


def _external_effect(Ts: float) -> np.ndarray:
    """∫₀^Ts e^{A_c s} ds G for ṗ = v, v̇ = a + w, ȧ = u (w the external acceleration),
    by the block-matrix exponential."""
    import scipy.linalg

    Z, I3 = np.zeros((3, 3)), np.eye(3)
    Ac = np.block([[Z, I3, Z], [Z, Z, I3], [Z, Z, Z]])
    G = np.vstack([Z, I3, Z])
    M = scipy.linalg.expm(np.block([[Ac, G], [np.zeros((3, 12))]]) * Ts)
    return M[:9, 9:]


def _flight_with_wind(controller, estimates, w, rng):
    """x⁺ = A x + B u + E_w w + d with d drawn in D and u the controller's input for
    e = x − [0; 0; −â_k]; returns (states, inputs, drawn d)."""
    E_w = _external_effect(controller.Ts)
    x = np.zeros(9)
    x[6:9] = -w
    states, inputs, drawn = [x], [], []
    hw = controller.D.support(np.eye(9))
    for a_hat in estimates[:-1]:
        u = controller.step(x - np.r_[np.zeros(6), -a_hat]).u
        d = rng.uniform(-hw, hw)
        x = controller.A @ x + controller.B @ u + E_w @ w + d
        states.append(x)
        inputs.append(u)
        drawn.append(d)
    return np.array(states), np.array(inputs), np.array(drawn)


def test_residual_is_the_error_disturbance_of_the_shifted_setpoint(controller):
    rng = np.random.default_rng(4)
    w = np.array([0.9, -0.3, 0.2])
    T = 30
    steps = np.clip(rng.normal(scale=0.04, size=(T, 3)), -0.05, 0.05)
    estimates = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    x, u, _ = _flight_with_wind(controller, estimates, w, rng)
    d = mismatch.realised(x, u, controller.A, controller.B)
    res = mismatch.residual(d, estimates, controller.A, controller.groups["acceleration"])

    def bar(a_hat):
        return np.r_[np.zeros(6), -a_hat]

    by_error = [
        (x[k + 1] - bar(estimates[k + 1])) - controller.A @ (x[k] - bar(estimates[k]))
        - controller.B @ u[k]
        for k in range(T)
    ]  # fmt: skip
    assert np.abs(res - np.array(by_error)).max() < 1e-12


def test_certificate_holds_with_the_exact_estimate_and_a_certified_budget(controller):
    rng = np.random.default_rng(5)
    w = np.array([0.9, -0.3, 0.2])
    estimates = np.tile(w, (41, 1))
    x, u, drawn = _flight_with_wind(controller, estimates, w, rng)
    d = mismatch.realised(x, u, controller.A, controller.B)
    args = (d, estimates, controller.A, controller.D, controller.groups)
    acc = controller.groups["acceleration"]
    assert np.abs(mismatch.residual(d, estimates, controller.A, acc) - drawn).max() < 1e-12
    held = mismatch.certificate(*args, budget=(1.0, 0.05), certified=(1.5, 0.05))
    assert held["outside_D_fraction"] == 0.0 and held["guarantee_held"]
    assert held["residual_max_abs"]["velocity"] < 1e-12
    assert held["max_abs"]["velocity"] == pytest.approx(controller.Ts * 0.9, rel=1e-9)
    assert not mismatch.certificate(*args, budget=(1.0, 0.05), certified=None)["guarantee_held"]
    assert not mismatch.certificate(*args, budget=(2.0, 0.05), certified=(1.5, 0.05))[
        "guarantee_held"
    ]
    none = mismatch.certificate(d, None, controller.A, controller.D, controller.groups)
    assert none["outside_D_fraction"] == 1.0 and not none["guarantee_held"]  # w ∉ D on p, v
    jumpy = estimates.copy()
    jumpy[20:] += 0.3
    report = mismatch.certificate(
        d, jumpy, controller.A, controller.D, controller.groups, (1.5, 0.05), (1.5, 0.05)
    )
    assert report["estimate"]["outside_rate_fraction"] == pytest.approx(1 / 40)
    assert report["estimate"]["max_step"] == pytest.approx(0.3)
    assert not report["guarantee_held"]
