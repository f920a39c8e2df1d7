"""Model: eq. 4.3 matrices, the dlqr gain and the closed forms of X, U, D (eq. 4.4–4.11)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ccgmpc.design.model import Model, build_model
from ccgmpc.design.spec import load_spec, parse_spec
from ccgmpc.sets import sphere_directions


@pytest.fixture(scope="module")
def phantom(model_of: Callable[[str], Model]) -> Model:
    return model_of("phantom4pro")


@pytest.fixture(scope="module")
def planar(model_of: Callable[[str], Model]) -> Model:
    return model_of("thesis_planar")


@pytest.mark.parametrize(
    ("name", "Ts", "axes"), [("phantom4pro", 0.1, 3), ("thesis_planar", 0.05, 2)]
)
def test_matrices_follow_eq_4_3(
    model_of: Callable[[str], Model], name: str, Ts: float, axes: int
) -> None:
    m = model_of(name)
    assert m.Ts == Ts
    assert m.A.shape == (3 * axes, 3 * axes) and m.B.shape == (3 * axes, axes)
    eye = np.eye(axes)
    coefficients = {(0, 1): Ts, (0, 2): Ts**2 / 2, (1, 2): Ts}
    for r in range(3 * axes):
        for c in range(3 * axes):
            (qr, ar), (qc, ac) = divmod(r, axes), divmod(c, axes)
            expected = (1.0 if qr == qc else coefficients.get((qr, qc), 0.0)) * (ar == ac)
            assert m.A[r, c] == pytest.approx(expected, rel=1e-15, abs=1e-18), (r, c)
    blocks = [Ts**3 / 6 * eye, Ts**2 / 2 * eye, Ts * eye]
    np.testing.assert_allclose(m.B, np.vstack(blocks), rtol=1e-15, atol=1e-18)
    if axes == 3:
        assert m.A[0, 6] == pytest.approx(0.005) and m.B[0, 0] == pytest.approx(1e-3 / 6)


@pytest.mark.parametrize("name", ["phantom4pro", "thesis_planar", "thesis_toy2d"])
def test_lqr(model_of: Callable[[str], Model], name: str) -> None:
    m = model_of(name)
    A, B, Q, R, P, K = m.A, m.B, m.Q, m.R, m.P, m.K
    residual = A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) + Q - P
    assert np.abs(residual).max() < 1e-8 * max(1.0, np.abs(P).max())
    np.testing.assert_allclose(K, np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A))
    np.testing.assert_array_equal(m.A_cl, A - B @ K)
    assert m.spectral_radius() < 1
    assert np.abs(np.linalg.eigvals(A + B @ K)).max() > 1, "u = +K x would be unstable"
    assert np.all(np.linalg.eigvalsh(P) > 0)


def test_phantom_sets_closed_forms(phantom: Model) -> None:
    m = phantom
    g, r_acc, r_U = 9.8, 18.0 / 1.375, 3.0 * 2 * np.pi / 1.375
    assert m.r_U == pytest.approx(r_U) and m.r_U == pytest.approx(13.7088, abs=1e-4)
    assert m.N * m.n_horizons - 1 == 11
    L3 = sphere_directions(3, 60)
    np.testing.assert_allclose(m.U.support(L3), r_U * np.linalg.norm(L3, axis=1))
    acc = m.X.project(m.groups["acceleration"])
    np.testing.assert_allclose(acc.support(L3), L3 @ [0, 0, g] + r_acc * np.linalg.norm(L3, axis=1))
    rng = np.random.default_rng(0)
    L9 = rng.standard_normal((50, 9))
    box = np.array([20, 20, 20, 10, 10, 6])
    expected = (
        np.abs(L9[:, :6]) @ box + L9[:, 6:] @ [0, 0, g] + r_acc * np.linalg.norm(L9[:, 6:], axis=1)
    )
    np.testing.assert_allclose(m.X.support(L9), expected)
    np.testing.assert_allclose(m.D.support(L9), 0.2 * np.abs(L9[:, 6:]).sum(axis=1))
    lo, hi = m.D.interval_hull()
    np.testing.assert_array_equal(hi[:6], 0)
    np.testing.assert_array_equal(lo[:6], 0)
    np.testing.assert_allclose(hi[6:], 0.2)
    assert not np.any(m.D.G[:6]), "D has generators only on the accelerations (eq. 4.11)"


def test_phantom_labels_and_groups(phantom: Model) -> None:
    assert phantom.groups == {
        "position": (0, 1, 2),
        "velocity": (3, 4, 5),
        "acceleration": (6, 7, 8),
    }
    assert phantom.state_labels == ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")
    assert phantom.input_labels == ("ux", "uy", "uz")
    assert (phantom.n_x, phantom.n_u) == (9, 3) and phantom.terminal is None


def test_thesis_dmax_violates_input_authority(model_of: Callable[[str], Model]) -> None:
    m = model_of("thesis_phantom")
    d_worst = m.D.support(np.r_[np.zeros(6), np.ones(3) / np.sqrt(3)])
    assert d_worst == pytest.approx(np.sqrt(3))
    assert d_worst > m.Ts * m.r_U
    assert m.D.interval_hull()[1][6:] == pytest.approx(np.ones(3))


def test_planar_sets(planar: Model) -> None:
    lo, hi = planar.X.interval_hull()
    np.testing.assert_allclose(hi, [10, 10, 7, 7, 13, 13])
    np.testing.assert_allclose(lo, -hi)
    assert planar.r_U == 10
    np.testing.assert_allclose(planar.D.interval_hull()[1], [0, 0, 0, 0, 1, 1])
    assert planar.state_labels == ("x", "y", "vx", "vy", "ax", "ay")


def test_toy_linear(model_of: Callable[[str], Model]) -> None:
    m = model_of("thesis_toy2d")
    np.testing.assert_array_equal(m.A, [[2, 1], [0, 2]])
    np.testing.assert_array_equal(m.B, np.eye(2))
    assert m.terminal is not None and m.terminal.support([1.0, 0.0]) == pytest.approx(1e-3)
    assert m.X.support([1.0, 1.0]) == pytest.approx(40)
    assert m.r_U == 2 and m.D.n_generators == 0 and m.D.dim == 2
    assert m.groups == {"state": (0, 1)} and (m.N, m.n_horizons) == (4, 1)


def test_planar_ball_is_the_slice_of_the_thrust_ball(tmp_path: Path, configs: Path) -> None:
    spec = (configs / "phantom4pro.yaml").read_text(encoding="utf-8")
    spec = spec.replace("axes: 3", "axes: 2").replace("[20, 20, 20]", "[20, 20]")
    spec = (
        spec.replace("[10, 10, 6]", "[10, 10]")
        .replace("[1000, 1000, 1000, 100, 100, 100, 10, 10, 10]", "[1000, 1000, 100, 100, 10, 10]")
        .replace("[0.1, 0.1, 0.1]", "[0.1, 0.1]")
    )
    path = tmp_path / "flat.yaml"
    path.write_text(spec, encoding="utf-8")
    m = build_model(load_spec(path))
    radius = np.sqrt((18 / 1.375) ** 2 - 9.8**2)
    assert m.X.project([4, 5]).support([0.6, 0.8]) == pytest.approx(radius)


def test_r_U_rejects_a_box_input(configs: Path) -> None:
    from ccgmpc.design.spec import parse_spec

    text = (configs / "thesis_toy2d.yaml").read_text(encoding="utf-8")
    m = build_model(parse_spec(text.replace("{ball: {radius: 2}}", "{box: {half_widths: 2}}"), "b"))
    with pytest.raises(ValueError, match="not an ℓ2 ball"):
        _ = m.r_U


def test_model_is_immutable(phantom: Model) -> None:
    with pytest.raises(ValueError):
        phantom.K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        phantom.N = 5  # type: ignore[misc]


BOX = "box: {position: 0.005, velocity: [0.01, 0.01, 0.02], acceleration: 0.1}"


def _phantom_variant(configs: Path, old: str, new: str) -> Model:
    text = (configs / "phantom4pro.yaml").read_text(encoding="utf-8")
    assert old in text
    return build_model(parse_spec(text.replace(old, new), "variant"))


def test_disturbance_box_on_the_whole_state(configs: Path) -> None:
    m = _phantom_variant(configs, "Dmax: 0.2", "box: {position: 0.01, velocity: [0, 0.02, 0.03]}")
    h = np.array([0.01, 0.01, 0.01, 0.0, 0.02, 0.03, 0.0, 0.0, 0.0])
    L = np.random.default_rng(1).standard_normal((40, 9))
    np.testing.assert_allclose(m.D.support(L), np.abs(L) @ h)
    assert m.D.n_generators == 5, "zero half-widths add no generator"
    lo, hi = m.D.interval_hull()
    np.testing.assert_allclose(hi, h)
    np.testing.assert_allclose(lo, -h)


def test_box_disturbance_admits_a_robust_design(configs: Path) -> None:
    from ccgmpc.design.designer import make_design

    m = _phantom_variant(configs, "Dmax: 0.2", BOX)
    design = make_design(m)
    claims = {c.name: c for c in design.certificate.claims}
    assert all(c.passed for c in claims.values()), claims
    worst = np.linalg.norm([0.1, 0.1, 0.1])  # the farthest vertex of the acceleration box
    authority = m.Ts * 3.0 * 2 * np.pi / 1.375
    assert claims["spec.drift"].margin == pytest.approx(1 - worst / authority)
    # the terminal set absorbs D: sampled x in F, d at vertices of D, A_cl x + d stays in F
    F = design.terminal
    rng = np.random.default_rng(2)
    xs = F.sample(20, rng)
    signs = rng.choice([-1.0, 1.0], size=(20, 9))
    h = np.array([0.005] * 3 + [0.01, 0.01, 0.02] + [0.1] * 3)
    for x, s in zip(xs, signs, strict=True):
        assert F.contains(m.A_cl @ x + s * h, tol=1e-6)


def test_box_disturbance_without_a_design_is_one_line(configs: Path) -> None:
    from ccgmpc.design.designer import NoRobustDesign, make_design

    m = _phantom_variant(configs, "Dmax: 0.2", "box: {acceleration: [1.0, 1.0, 1.0]}")
    with pytest.raises(NoRobustDesign) as info:
        make_design(m)
    assert "\n" not in str(info.value) and "drift" in str(info.value)


def test_terminal_terms_reach_the_design(configs: Path) -> None:
    from ccgmpc.design.designer import make_design
    from ccgmpc.design.invariance import certified_rpi

    m = _phantom_variant(configs, "R: [0.1, 0.1, 0.1]", "R: [0.1, 0.1, 0.1]\n  terminal_terms: 3")
    assert m.terminal_terms == 3
    design = make_design(m, mode="thesis", terminal_method="certified")
    expected = certified_rpi(m.A_cl, m.P, m.D, 3).set
    assert design.terminal.equals(expected)
    assert not design.terminal.equals(certified_rpi(m.A_cl, m.P, m.D, 4).set)


@pytest.mark.slow
def test_box_disturbance_build_flies_under_worst_case_disturbance(
    configs: Path, tmp_path: Path
) -> None:
    """End to end: build the box-D spec, then worst-vertex runs from the boundary of S_J."""
    from ccgmpc.offline.pipeline import build
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import simulate, start_state

    spec = tmp_path / "box.yaml"
    text = (configs / "phantom4pro.yaml").read_text(encoding="utf-8")
    spec.write_text(text.replace("Dmax: 0.2", BOX), encoding="utf-8")
    c = Controller.load(build(spec, "robust", tmp_path).path, time_budget=3600.0)
    for seed in range(4):
        traj = simulate(c, start_state(c, "boundary", seed), c.sequence_length + 3, "worst", seed)
        assert (traj.violations, traj.fallback_ticks, traj.first_choice_missed_ticks) == (0, 0, 0)
        assert traj.reached_terminal_at is not None
        assert traj.reached_terminal_at <= c.sequence_length
