"""The external-acceleration estimate: exact bounds, the one-tick effect, convergence."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from ccgmpc.flight.estimator import AccelerationEstimator, EstimatorConfig, effect_matrix

TS = 0.1
ACC = (6, 7, 8)


def _continuous(drag: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """ẋ = A_c x + G w for x = [p; v; a]: ṗ = v, v̇ = a − K_d v + w, ȧ = u."""
    Z, I3 = np.zeros((3, 3)), np.eye(3)
    return np.block([[Z, I3, Z], [Z, -np.diag(drag), I3], [Z, Z, Z]])


def _discrete(drag: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(A, E_w): expm of A_c and ∫₀^Ts e^{A_c s} ds G by the block-matrix exponential."""
    Ac = _continuous(drag)
    G = np.vstack([np.zeros((3, 3)), np.eye(3), np.zeros((3, 3))])
    M = scipy.linalg.expm(np.block([[Ac, G], [np.zeros((3, 12))]]) * TS)
    return M[:9, :9], M[:9, 9:]


@pytest.mark.parametrize("drag", [(0.0, 0.0, 0.0), (0.45, 0.45, 0.2)], ids=["plain", "drag"])
def test_effect_matrix_is_the_one_tick_effect_of_a_constant_acceleration(drag):
    A, E_w = _discrete(drag)
    assert np.abs(effect_matrix(A, ACC) - E_w).max() < 1e-12


def _estimator(bound=1.5, rate=0.05, gain=0.3, drag=(0.0, 0.0, 0.0), initial=None):
    A, _ = _discrete(drag)
    return AccelerationEstimator(EstimatorConfig(bound, rate, gain), A, ACC, initial)


@pytest.mark.parametrize("drag", [(0.0, 0.0, 0.0), (0.45, 0.45, 0.2)], ids=["plain", "drag"])
def test_measurement_recovers_a_constant_acceleration(drag):
    _, E_w = _discrete(drag)
    w = np.array([1.2, -0.4, 0.3])
    assert np.abs(_estimator(drag=drag).measurement(E_w @ w) - w).max() < 1e-10


def _closed_form(c: float, a0: float, rate: float, gain: float, k: int) -> float:
    """â_k of one component from a0 on the constant measurement c: ±rate steps while
    gain·|c − â| > rate, then â − c shrinks by (1 − gain) per tick."""
    gap = abs(c - a0)
    n = max(0, math.ceil(gap / rate - 1 / gain))
    if k <= n:
        return a0 + math.copysign(rate * k, c - a0)
    a_n = a0 + math.copysign(rate * n, c - a0)
    return c + (1 - gain) ** (k - n) * (a_n - c)


@pytest.mark.parametrize(
    ("rate", "initial"), [(10.0, (0.0, 0.0, 0.0)), (0.05, (0.0, 0.0, 0.0)), (0.02, (1.4, -1, 0))]
)
def test_constant_acceleration_converges_as_the_first_order_filter(rate, initial):
    _, E_w = _discrete()
    c = np.array([1.3, -0.7, 0.05])
    est = _estimator(rate=rate, initial=np.array(initial, dtype=float))
    for k in range(1, 200):
        value = est.update(E_w @ c)
        expected = [_closed_form(ci, a0, rate, 0.3, k) for ci, a0 in zip(c, initial, strict=True)]
        assert np.abs(value - expected).max() < 1e-9, k
    assert np.abs(est.value - c).max() < 1e-12


def test_bounds_hold_exactly_on_adversarial_inputs():
    rng = np.random.default_rng(3)
    _, E_w = _discrete()
    for bound, rate in ((1.5, 0.05), (0.1, 0.1 / 3), (1e-3, 0.7), (0.3, 0.0), (2.0, 1e-17)):
        est = _estimator(bound, rate, gain=1.0, initial=np.array([5.0, -5.0, 0.0]))
        values = [est.value.copy()]
        for k in range(400):
            kind = k % 4
            if kind == 0:
                w = rng.choice([-1e6, 1e6], size=3)
            elif kind == 1:
                w = rng.normal(scale=10.0 * bound, size=3)
            elif kind == 2:
                w = np.full(3, bound) * (1 + 1e-16) * rng.choice([-1, 1])
            else:
                w = np.array([np.nan, 1e308, -1e308])
            values.append(est.update(E_w @ w))
        values_ = np.array(values)
        assert (np.abs(values_) <= bound).all()
        assert (np.abs(np.diff(values_, axis=0)) <= rate).all()


def test_non_finite_mismatch_leaves_the_estimate():
    est = _estimator(initial=np.array([0.2, 0.0, -0.1]))
    before = est.value.copy()
    assert np.array_equal(est.update(np.full(9, np.nan)), before)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"bound": -1.0}, "bound"), ({"rate": np.inf}, "rate"), ({"gain": 0.0}, "gain")],
)
def test_bad_config_is_one_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EstimatorConfig(**kwargs)


def test_bad_initial_estimate_is_one_value_error():
    with pytest.raises(ValueError, match="initial estimate"):
        _estimator(initial=np.array([1.0, 2.0]))


def _interval_step_by_hand(step: float, d_a: float, centre: float, half: float) -> float:
    """The step of one component kept within [−δ, δ] and, where it can be, with the
    residual d_a + step within [centre − half, centre + half]: Python floats, min/max."""
    lo, hi = centre - half - d_a, centre + half - d_a
    inside = min(max(step, lo), hi)
    return inside


def test_the_step_keeps_the_acceleration_residual_in_the_box():
    """Against an independent per-component computation: with D's acceleration box
    (c_a, h_a), the step is the filter's step clipped onto the part of D that the tick's
    own lag d_a left (less a relative room of 1e-9), then to ±δ; |â| ≤ W, |Δâ| ≤ δ always,
    and d_a + Δâ ∈ D, as computed and with no tolerance, whenever |d_a − c_a| fits inside
    that room."""
    rng = np.random.default_rng(11)
    A, E_w = _discrete((0.45, 0.45, 0.2))
    centre, half = np.array([0.0, 0.01, -0.02]), np.array([0.25, 0.25, 0.2])
    for gain in (0.3, 1.0):
        cfg = EstimatorConfig(1.5, 0.2, gain)
        est = AccelerationEstimator(cfg, A, ACC, residual_box=(centre, half))
        free = AccelerationEstimator(cfg, A, ACC)
        clipped = 0
        for _ in range(600):
            a, last = est.value.copy(), est._last
            d = E_w @ rng.normal(scale=0.6, size=3)
            d[6:9] = rng.uniform(-0.35, 0.35, size=3)
            free.value, free._last = a.copy(), None if last is None else last.copy()
            unclipped = free.update(d) - a
            y = free.measurement(d)
            target = y if last is None or gain < 1 else 2 * y - last
            new = est.update(d)
            step = new - a
            for i in range(3):
                base = min(max(gain * (float(target[i]) - float(a[i])), -0.2), 0.2)
                inner = half[i] * (1 - 1e-9)
                want = min(max(_interval_step_by_hand(base, d[6 + i], centre[i], inner), -0.2), 0.2)
                want = min(max(float(a[i]) + want, -1.5), 1.5) - float(a[i])
                assert abs(step[i] - want) <= 1e-15, (gain, i)
                if abs(d[6 + i] - centre[i]) <= inner:
                    assert abs(d[6 + i] + step[i] - centre[i]) <= half[i]  # in D, no tolerance
                if abs(d[6 + i] + unclipped[i] - centre[i]) <= inner:
                    assert step[i] == unclipped[i]  # a step already inside is left alone
                else:
                    clipped += 1
            assert (np.abs(new) <= 1.5).all() and (np.abs(step) <= 0.2).all()
        assert clipped > 50, clipped


def test_gain_one_follows_a_ramp_without_the_one_tick_lag():
    """λ = 1 targets y_k + (y_k − y_{k−1}): on a ramp w_k = w_0 + k r slower than δ the
    estimate â_{k+1} equals w_{k+1} (the tick it is used on) from the second update on,
    while a low-pass of gain λ < 1 keeps z_k = y_k."""
    _, E_w = _discrete()
    r = np.array([0.03, -0.05, 0.01])
    est = _estimator(rate=0.2, gain=1.0)
    assert est.config.trend == 1.0 and _estimator(gain=0.3).config.trend == 0.0
    for k in range(25):  # |w| stays below W = 1.5
        value = est.update(E_w @ (0.1 + k * r))
        expected = 0.1 + k * r if k == 0 else 0.1 + (k + 1) * r
        assert np.abs(value - expected).max() < 1e-9, k
    est.reset()  # forgets y_{k−1}: the first update after it targets y_k alone
    assert np.abs(est.update(E_w @ np.full(3, 0.05)) - 0.05).max() < 1e-12


def test_trend_zero_is_the_filter_alone_and_a_bad_trend_is_refused():
    """``trend=0`` (the plain filter of ``EstimateTrack(plain=True)``) follows y_k itself on
    the ramp, one tick behind; a trend outside [0, 1] is one ValueError."""
    A, E_w = _discrete()
    r = np.array([0.03, -0.05, 0.01])
    est = AccelerationEstimator(EstimatorConfig(1.5, 0.2, 1.0), A, ACC, trend=0.0)
    for k in range(20):
        assert np.abs(est.update(E_w @ (0.1 + k * r)) - (0.1 + k * r)).max() < 1e-9, k
    with pytest.raises(ValueError, match="trend"):
        AccelerationEstimator(EstimatorConfig(), A, ACC, trend=1.5)
