"""Drag in the model (v̇ = a − K_d v) and the budget of an external-acceleration estimate.

Every number is checked against an independent computation: the zero-order hold
against scipy's expm of a per-axis continuous system and a fine-step RK4, the
estimate's claims against vertex enumeration of the estimate box, invariance and
the robust step against brute force over the vertices of D on the linear model.
"""

from __future__ import annotations

import dataclasses
from itertools import product
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg

from ccgmpc.data.design import Estimate
from ccgmpc.data.validate import validate, zero_order_hold
from ccgmpc.design.designer import NoRobustDesign, make_design
from ccgmpc.design.drift import drift_claim
from ccgmpc.design.estimate import estimate_claims
from ccgmpc.design.model import Model, acceleration_set, build_model
from ccgmpc.design.spec import SpecError, parse_spec
from ccgmpc.sets import CCG

DRAG = (0.478, 0.470, 0.975)
PLANAR = """
name: planar-drag
system: {kind: triple_integrator, axes: 2}
vehicle: {mass: 1.375, max_thrust: 18.0, rate_thrust: 3.0, max_rate: 2*pi,
          position_max: [20, 20], velocity_max: [10, 10]}
model: {drag: [0.478, 0.470]}
controller: {Ts: 0.1, N: 2, n_horizons: 2, Q: [100, 100, 100, 100, 10, 10], R: [0.1, 0.1]}
disturbance:
  box: {position: 0.002, velocity: 0.02, acceleration: 0.2}
  estimate: {bound: 1.5, rate: 0.05}
"""
PHANTOM = """
system: {kind: triple_integrator, axes: 3}
vehicle: {mass: 1.375, max_thrust: 18.0, rate_thrust: 3.0, max_rate: 2*pi,
          position_max: [20, 20, 20], velocity_max: [10, 10, 6]}
controller: {Ts: 0.1, N: 4, n_horizons: 3, Q: [1000, 1000, 1000, 100, 100, 100, 10, 10, 10],
             R: [0.1, 0.1, 0.1]}
disturbance:
  Dmax: 0.2
"""
ROTOR_RADIUS = 18.0 / 1.375


def phantom(extra: str = "", estimate: str = "") -> Model:
    """The Phantom of configs/phantom4pro.yaml with ``extra`` sections and an estimate."""
    text = PHANTOM + (f"  estimate: {estimate}\n" if estimate else "") + extra
    return build_model(parse_spec(text, "phantom"))


def continuous_axis(k: float) -> np.ndarray:
    """[[A_c, B_c], [0, 0]] of one axis (p, v, a, u): ṗ = v, v̇ = a − k v, ȧ = u."""
    return np.array([[0, 1, 0, 0], [0, -k, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0]], dtype=float)


def assembled(per_axis: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) in the state order p(axes), v(axes), a(axes) from per-axis 4×4 exponentials."""
    axes = len(per_axis)
    A, B = np.zeros((3 * axes, 3 * axes)), np.zeros((3 * axes, axes))
    for i, E in enumerate(per_axis):
        for r, c in product(range(3), range(3)):
            A[r * axes + i, c * axes + i] = E[r, c]
        for r in range(3):
            B[r * axes + i, i] = E[r, 3]
    return A, B


def rk4_axis(k: float, Ts: float, steps: int = 2000) -> np.ndarray:
    """exp(M Ts) of one axis by integrating ż = M z, z(0) = e_j, with classical RK4."""
    M, h = continuous_axis(k), Ts / steps
    Z = np.eye(4)
    for _ in range(steps):
        k1 = M @ Z
        k2 = M @ (Z + h / 2 * k1)
        k3 = M @ (Z + h / 2 * k2)
        k4 = M @ (Z + h * k3)
        Z = Z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return Z


def radius_of(ball: CCG) -> float:
    """The radius of a ball (a projection of X keeps zero columns of G): h(e₁) − c₁."""
    return float(ball.support(np.eye(ball.dim)[0])) - float(ball.c[0])


# ---------------------------------------------------------------------------- the model
@pytest.mark.parametrize("drag", [DRAG, (0.0, 0.0, 0.0), (5.0, 1e-4, 30.0), (0.3, 0.9)])
@pytest.mark.parametrize("Ts", [0.02, 0.1, 0.37])
def test_zero_order_hold_against_expm_and_rk4(drag: tuple[float, ...], Ts: float) -> None:
    A, B = zero_order_hold(Ts, np.array(drag))
    A_exp, B_exp = assembled([scipy.linalg.expm(continuous_axis(k) * Ts) for k in drag])
    A_rk, B_rk = assembled([rk4_axis(k, Ts) for k in drag])
    np.testing.assert_allclose(A, A_exp, rtol=0, atol=1e-14)
    np.testing.assert_allclose(B, B_exp, rtol=0, atol=1e-14)
    np.testing.assert_allclose(A, A_rk, rtol=0, atol=1e-11)
    np.testing.assert_allclose(B, B_rk, rtol=0, atol=1e-11)


def test_drag_closed_form_of_the_velocity_rows() -> None:
    """v(Ts) = e^{−kTs} v₀ + (1 − e^{−kTs})/k a₀ + (Ts − (1 − e^{−kTs})/k)/k² u (per axis)."""
    Ts, k = 0.1, np.array(DRAG)
    A, B = zero_order_hold(Ts, k)
    decay = np.exp(-k * Ts)
    np.testing.assert_allclose(np.diag(A[3:6, 3:6]), decay, rtol=1e-14)
    np.testing.assert_allclose(np.diag(A[3:6, 6:9]), (1 - decay) / k, rtol=1e-13)
    np.testing.assert_allclose(np.diag(B[3:6]), (Ts - (1 - decay) / k) / k, rtol=1e-10)
    np.testing.assert_array_equal(A[6:], np.eye(9)[6:])
    np.testing.assert_array_equal(B[6:], Ts * np.eye(3))


def test_drag_spec_gives_the_model_and_an_lqr() -> None:
    m = phantom(f"model: {{drag: {list(DRAG)}}}\n")
    A_exp, B_exp = assembled([scipy.linalg.expm(continuous_axis(k) * 0.1) for k in DRAG])
    np.testing.assert_allclose(m.A, A_exp, rtol=0, atol=1e-14)
    np.testing.assert_allclose(m.B, B_exp, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(m.drag, DRAG)
    assert m.spectral_radius() < 1 and m.estimate is None
    assert phantom("model: {drag: 0.5}\n").drag.tolist() == [0.5, 0.5, 0.5]
    np.testing.assert_array_equal(phantom().drag, np.zeros(3))


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ("model: {drag: [-0.1, 0, 0]}\n", "model.drag[0]: -0.1 1/s is outside [0, 100] 1/s"),
        ("model: {drag: [0.1, 0.2]}\n", "model.drag: has 2 entries for 3 axes"),
        ("model: {drag: true}\n", "model.drag"),
        ("model: {dreg: 0.1}\n", "model.dreg"),
    ],
)
def test_bad_drag_is_one_line_naming_the_field(extra: str, field: str) -> None:
    with pytest.raises(SpecError) as err:
        phantom(extra)
    assert str(err.value).startswith(field) and "\n" not in str(err.value)


def test_drag_on_a_linear_system_is_refused() -> None:
    text = """
system: {kind: linear, A: [[1]], B: [[1]], X: {box: {half_widths: 1}}, U: {box: {half_widths: 1}}}
model: {drag: 0.1}
controller: {Ts: 0.1, N: 1, n_horizons: 1, Q: [1], R: [1]}
"""
    with pytest.raises(SpecError, match=r"^model: only used by system.kind triple_integrator"):
        parse_spec(text, "lin")


def test_drift_check_holds_unchanged_with_drag() -> None:
    """Drag leaves a⁺ = a + Ts u + d_a, so the margin is (Ts r_U − √3·0.2)/(Ts r_U) either way."""
    authority = 0.1 * 3 * 2 * np.pi / 1.375
    expected = (authority - np.sqrt(3) * 0.2) / authority
    for m in (phantom(), phantom(f"model: {{drag: {list(DRAG)}}}\n")):
        claim = drift_claim(m)
        assert claim is not None and claim.margin == pytest.approx(expected, rel=1e-12)


def test_drift_check_skips_a_model_with_coupled_acceleration_rows() -> None:
    m = phantom()
    A = m.A.copy()
    A[6, 0] = 0.01
    assert drift_claim(dataclasses.replace(m, A=A)) is None


# ---------------------------------------------------------------------------- the estimate
def worst_thrust(m: Model, W: float, samples: int = 400) -> float:
    """max ‖e_a − â − (0, 0, g)‖ over sampled e_a ∈ X_a (its interval-hull corners and
    surface points) and the vertices â of box(W): brute force, for the claim's other side."""
    X_a = m.X.project([6, 7, 8])
    centre, radius = X_a.c, radius_of(X_a)
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(samples, 3))
    dirs = np.vstack([dirs / np.linalg.norm(dirs, axis=1, keepdims=True), np.eye(3), -np.eye(3)])
    points = centre + radius * dirs
    corners = W * np.array(list(product((-1.0, 1.0), repeat=3)))
    g = np.array([0.0, 0.0, 9.8])
    return float(max(np.linalg.norm(points - w - g, axis=1).max() for w in corners))


def test_thrust_budget_both_sides() -> None:
    m = phantom(estimate="{bound: 1.5, rate: 0.05}")
    claims = {c.name: c for c in estimate_claims(m)}
    assert claims["estimate.thrust"].passed and claims["estimate.thrust"].margin < 1e-8
    assert worst_thrust(m, 1.5) <= ROTOR_RADIUS * (1 + 1e-12)
    untightened = dataclasses.replace(m, X=phantom().X)
    claim = {c.name: c for c in estimate_claims(untightened)}["estimate.thrust"]
    assert not claim.passed
    assert worst_thrust(untightened, 1.5) > ROTOR_RADIUS
    assert claim.margin == pytest.approx(
        1 - worst_thrust(untightened, 1.5) / ROTOR_RADIUS, abs=1e-3
    )


def test_tightened_ball_maximises_the_horizontal_room_at_hover() -> None:
    """Brute force over the centre (0, 0, s): the largest ball inside every B(g e₃ + w, ρ) has
    radius ρ − max_w ‖(0, 0, s) − g e₃ − w‖; the model's ball attains the best r² − s²."""
    W, g = 1.5, 9.8
    ball = acceleration_set(phantom(estimate="{bound: 1.5, rate: 0.05}").vehicle, 3, W)
    corners = W * np.array(list(product((-1.0, 1.0), repeat=3)))
    s = np.linspace(0, g, 20001)
    centres = np.stack([np.zeros_like(s), np.zeros_like(s), s], axis=1)
    far = np.max([np.linalg.norm(centres - np.array([0, 0, g]) - w, axis=1) for w in corners], 0)
    room = (ROTOR_RADIUS - far) ** 2 - s**2
    best = int(np.argmax(room))
    assert ball.c[:2].tolist() == [0, 0] and ball.c[2] == pytest.approx(s[best], abs=1e-3)
    own_far = max(np.linalg.norm(ball.c - np.array([0, 0, g]) - w) for w in corners)
    assert radius_of(ball) == pytest.approx(ROTOR_RADIUS - own_far, rel=1e-8)
    assert radius_of(ball) ** 2 - ball.c[2] ** 2 >= room.max() - 1e-6
    centred = ROTOR_RADIUS - np.sqrt(3) * W
    assert radius_of(ball) - ball.c[2] > centred - g + 0.5


def test_hover_claim_both_sides() -> None:
    ok = {c.name: c for c in estimate_claims(phantom(estimate="{bound: 1.5, rate: 0.05}"))}
    assert ok["estimate.hover"].passed and ok["estimate.hover"].margin > 0.1
    bad = {c.name: c for c in estimate_claims(phantom(estimate="{bound: 3, rate: 0.05}"))}
    assert not bad["estimate.hover"].passed
    corners = 3.0 * np.array(list(product((-1.0, 1.0), repeat=3)))
    hover_thrust = np.linalg.norm(corners + np.array([0.0, 0.0, 9.8]), axis=1)
    assert hover_thrust.max() > ROTOR_RADIUS


def test_rate_claim_both_sides() -> None:
    m = phantom(estimate="{bound: 1.5, rate: 0.05}")
    ok = {c.name: c for c in estimate_claims(m)}["estimate.rate"]
    assert ok.passed and ok.margin == pytest.approx((0.2 - 0.05) / 0.2)
    fast = phantom(estimate="{bound: 1.5, rate: 0.3}")
    bad = {c.name: c for c in estimate_claims(fast)}["estimate.rate"]
    assert not bad.passed and bad.margin == pytest.approx((0.2 - 0.3) / 0.3)
    step = np.r_[np.zeros(6), 0.3, 0.3, 0.3]
    assert not fast.D.contains(step) and m.D.contains(np.r_[np.zeros(6), 0.05, -0.05, 0.05])
    with pytest.raises(NoRobustDesign, match="raise D's acceleration half-widths") as err:
        make_design(fast)
    assert "\n" not in str(err.value)


def test_no_estimate_no_tightening_and_no_claims() -> None:
    m = phantom()
    assert estimate_claims(m) == []
    assert m.X.equals(phantom().X)
    ball = m.X.project([6, 7, 8])
    assert radius_of(ball) == pytest.approx(ROTOR_RADIUS) and ball.c.tolist() == [0, 0, 9.8]


@pytest.mark.parametrize(
    ("estimate", "message"),
    [
        ("{bound: 8, rate: 0.05}", r"^disturbance.estimate.bound: √3·W = 13.86 m/s² is not below"),
        ("{bound: 0, rate: 0.05}", r"^disturbance.estimate.bound: 0 m/s² is outside \(0, 100\]"),
        ("{bound: 1, rate: -1}", r"^disturbance.estimate.rate: -1 m/s² is outside \[0, 100\]"),
        ("{bound: 1}", r"^disturbance.estimate.rate"),
        ("{bound: 1, rate: 0.05, gain: 0}", r"^disturbance.estimate.gain: 0 is outside \(0, 1\]"),
        ("{bound: 1, rate: 0.05, gain: 1.5}", r"^disturbance.estimate.gain: 1.5 is outside"),
    ],
)
def test_bad_estimate_is_one_line(estimate: str, message: str) -> None:
    with pytest.raises(SpecError, match=message):
        phantom(estimate=estimate)


def test_planar_and_box_tightening() -> None:
    """Planar: the disc of radius √(ρ² − g²) − √2·W; a box 𝔸: box(h − W), both exact inner."""
    planar = build_model(parse_spec(PLANAR, "p"))
    disc = planar.X.project([4, 5])
    expected = np.sqrt(ROTOR_RADIUS**2 - 9.8**2) - np.sqrt(2) * 1.5
    assert radius_of(disc) == pytest.approx(expected, rel=1e-8) and not disc.c.any()
    boxed = PLANAR.replace(
        "mass: 1.375, max_thrust: 18.0, rate_thrust: 3.0, max_rate: 2*pi,",
        "acceleration_box: [4, 5], input_radius: 13.7,",
    )
    box = build_model(parse_spec(boxed, "b")).X.project([4, 5])
    np.testing.assert_allclose(box.interval_hull()[1], [2.5, 3.5], rtol=1e-8)
    assert all(c.passed for c in estimate_claims(build_model(parse_spec(boxed, "b"))))


# ---------------------------------------------------------------------------- the design
@pytest.fixture(scope="module")
def planar_build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ccgmpc.offline.pipeline import build

    spec = tmp_path_factory.mktemp("spec") / "planar-drag.yaml"
    spec.write_text(PLANAR)
    return build(spec, "robust", tmp_path_factory.mktemp("cache")).path


def test_drag_build_passes_every_claim_and_stores_the_budget(planar_build: Path) -> None:
    from ccgmpc.data.reader import read_artifacts, summary

    a = read_artifacts(planar_build)
    assert a.design.certificate.valid
    names = {c.name for c in a.design.certificate.claims}
    assert {"estimate.thrust", "estimate.hover", "estimate.rate", "spec.drift"} <= names
    np.testing.assert_array_equal(a.drag, [0.478, 0.470])
    assert a.estimate == Estimate(1.5, 0.05)
    assert summary(a)["estimate"] == {"bound": 1.5, "rate": 0.05, "gain": None}
    A_exp, B_exp = assembled([scipy.linalg.expm(continuous_axis(k) * 0.1) for k in (0.478, 0.47)])
    np.testing.assert_allclose(a.A, A_exp, rtol=0, atol=1e-14)
    np.testing.assert_allclose(a.B, B_exp, rtol=0, atol=1e-14)


def test_the_file_check_recomputes_the_drag_model(planar_build: Path) -> None:
    from ccgmpc.data.reader import read_artifacts

    a = read_artifacts(planar_build)
    facts = dict(a.spec_facts)
    without = {
        k: v for k, v in facts.items() if k not in ("drag", "estimate_bound", "estimate_rate")
    }
    old = dataclasses.replace(a, spec_facts=without)
    assert old.drag.tolist() == [0.0, 0.0] and old.estimate is None
    with pytest.raises(ValueError, match="model/A does not match"):
        validate(old)
    for bad, message in (
        ({**facts, "drag": [0.478, -0.47]}, "model.drag .* is not 2 rates ≥ 0"),
        ({**facts, "drag": [0.478]}, "model.drag .* is not 2 rates ≥ 0"),
        ({**facts, "estimate_rate": None}, "only one of estimate_bound"),
        ({**facts, "estimate_gain": 1.5}, r"and a gain in \(0, 1\]"),
    ):
        with pytest.raises(ValueError, match=message):
            validate(dataclasses.replace(a, spec_facts=bad))


def test_the_estimate_gain_is_stored_and_read_back(planar_build: Path) -> None:
    """A spec's ``estimate.gain`` reaches the file's facts and :attr:`Artifacts.estimate`;
    without one the facts hold none and the estimate's gain is None."""
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.offline.pipeline import spec_facts

    with_gain = PLANAR.replace("{bound: 1.5, rate: 0.05}", "{bound: 1.5, rate: 0.05, gain: 0.7}")
    facts = spec_facts(with_gain, "g")
    assert facts["estimate_gain"] == 0.7 and "estimate_gain" not in spec_facts(PLANAR, "p")
    a = read_artifacts(planar_build)
    stored = dataclasses.replace(a, spec_facts={**a.spec_facts, "estimate_gain": 0.7})
    assert stored.estimate == Estimate(1.5, 0.05, 0.7) and a.estimate.gain is None
    validate(stored)


def test_a_robust_design_with_an_empty_region_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """The build refuses a robust design whose region of attraction is empty (it used to be
    written and then refused on reading, as configs/phantom4pro-flight.yaml with N = 4,
    n_horizons = 3 was)."""
    from ccgmpc.data.certificate import Claim
    from ccgmpc.design import designer

    def empty(region: CCG, index: int) -> Claim:
        return Claim.from_margin("roa.nonempty", f"X_{index} is non-empty", "conic", -0.29)

    monkeypatch.setattr(designer, "_roa_claim", empty)
    with pytest.raises(NoRobustDesign, match=r"^no robust design: X_4 is non-empty fails"):
        make_design(build_model(parse_spec(PLANAR, "p")))


def vertices(D: CCG) -> np.ndarray:
    lo, hi = D.interval_hull()
    return np.array([np.where(s, hi, lo) for s in product((False, True), repeat=D.dim)])


def test_terminal_set_invariance_by_brute_force(planar_build: Path) -> None:
    """A_cl x + d ∈ F for sampled x ∈ F and every vertex d of D, on the drag model."""
    from ccgmpc.data.reader import read_artifacts

    a = read_artifacts(planar_build)
    F = a.design.terminal
    corners = vertices(a.D)
    for x in F.sample(6, rng=1):
        successors = a.A_cl @ x + corners
        assert all(F.contains(y, tol=1e-6) for y in successors)


def test_robust_step_by_brute_force(planar_build: Path) -> None:
    """x ∈ S_j: an input u ∈ U with A x + B u ∈ Ŝ_{j−1} (cvxpy) keeps A x + B u + d in S_{j−1}
    for every vertex d of D, on the drag model."""
    from ccgmpc.data.reader import read_artifacts

    a = read_artifacts(planar_build)
    corners = vertices(a.D)
    r_U = float(a.U.G[0, 0])
    for j in (1, a.N * a.n_horizons):
        target, outer = a.design.tightened[j - 1], a.design.sequence[j - 1]
        for x in a.design.sequence[j].sample(3, rng=j):
            u, xi = cp.Variable(a.B.shape[1]), cp.Variable(target.n_generators)
            constraints = [a.A @ x + a.B @ u == target.G @ xi + target.c, cp.norm(u) <= r_U]
            if target.n_constraints:
                constraints.append(target.A @ xi == target.b)
            start = 0
            for kind, size in target.cones:
                block = xi[start : start + size]
                constraints.append(cp.norm(block, "inf" if kind == "linf" else 2) <= 1)
                start += size
            cp.Problem(cp.Minimize(0), constraints).solve(solver=cp.CLARABEL)
            assert u.value is not None
            successors = a.A @ x + a.B @ u.value + corners
            assert all(outer.contains(y, tol=1e-6) for y in successors)
