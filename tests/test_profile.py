"""The path yardsticks of the side-by-side: distance to a polyline and the jerk-limited time,
each against an independent computation (dense sampling of the polyline, the closed form of
a cruising S-curve, a forward integration of a bang-bang jerk profile)."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from ccgmpc.plant.vehicle import Vehicle
from ccgmpc.sim.profile import (
    LegLimits,
    jerk_limited_time,
    leg_limits,
    path_distance,
    rest_to_rest_time,
)

pytest.importorskip("ruckig")
PHANTOM = Vehicle(mass=1.375, g=9.8, max_thrust=18.0, rate_thrust=3.0, max_rate=2 * math.pi)


def test_distance_to_a_polyline_matches_dense_sampling() -> None:
    rng = np.random.default_rng(3)
    polyline = np.array([[0.0, 0, 0], [20, 0, 0], [20, 20, -5], [0, 20, -5]])
    points = rng.uniform(-5, 25, size=(200, 3))
    t = np.linspace(0, 1, 20001)[:, None]
    dense = np.vstack([a + t * (b - a) for a, b in pairwise(polyline)])
    brute = np.array([np.min(np.linalg.norm(dense - p, axis=1)) for p in points])
    got = path_distance(points, polyline)
    assert np.all(got <= brute + 1e-12)
    assert np.max(brute - got) < 20 * np.sqrt(2) / 20000


def test_distance_is_zero_on_the_path_and_exact_off_a_corner() -> None:
    polyline = np.array([[0.0, 0, 0], [10, 0, 0], [10, 10, 0]])
    assert np.allclose(path_distance([[5.0, 0, 0], [10, 3, 0]], polyline), 0.0)
    assert path_distance([[13.0, -4, 0]], polyline)[0] == pytest.approx(5.0)


def test_cruising_leg_takes_the_closed_form_time() -> None:
    """V ≥ a²/j and a long leg: T = L/V + V/a + a/j (two S-curves and a cruise)."""
    limits = LegLimits(speed=5.0, acceleration=3.0, jerk=13.7)
    for length in (20.0, 60.0):
        expected = length / 5.0 + 5.0 / 3.0 + 3.0 / 13.7
        assert rest_to_rest_time(length, limits) == pytest.approx(expected, rel=1e-9)


def test_short_leg_matches_a_forward_integration() -> None:
    """A leg too short to reach a or V: the symmetric jerk pattern +j, −j, −j, +j of four
    equal phases τ covers L = 2 j τ³, so T = 4 (L / 2j)^{1/3}; integrated numerically."""
    limits = LegLimits(speed=5.0, acceleration=3.0, jerk=13.7)
    length = 0.05
    tau = (length / (2 * limits.jerk)) ** (1 / 3)
    assert limits.jerk * tau < limits.acceleration
    n = 40000
    dt = 4 * tau / n
    signs = np.repeat([1.0, -1.0, -1.0, 1.0], n // 4)
    a = np.cumsum(signs * limits.jerk * dt)
    v = np.cumsum(a * dt)
    p = np.sum(v * dt)
    assert p == pytest.approx(length, rel=1e-3)
    assert rest_to_rest_time(length, limits) == pytest.approx(4 * tau, rel=1e-6)


def test_leg_limits_come_from_the_thrust_ball_and_the_boxes() -> None:
    R, g = 18.0 / 1.375, 9.8
    level = leg_limits([1.0, 0, 0], PHANTOM, [10, 10, 6], 5.0)
    assert level.acceleration == pytest.approx(math.sqrt(R**2 - g**2))
    assert level.speed == 5.0 and level.jerk == pytest.approx(3.0 * 2 * math.pi / 1.375)
    climb = leg_limits([0, 0, -1.0], PHANTOM, [10, 10, 4], 5.0)
    assert climb.acceleration == pytest.approx(R - g) and climb.speed == 4.0
    w = np.array([1.0, 0, -1.0]) / math.sqrt(2)
    diagonal = leg_limits(w, PHANTOM, [10, 10, 6], 9.0)
    reach = [np.linalg.norm(s * diagonal.acceleration * w - [0, 0, g]) for s in (1.0, -1.0)]
    assert max(reach) == pytest.approx(R)
    assert np.linalg.norm(1.001 * diagonal.acceleration * w - [0, 0, g]) > R
    assert diagonal.speed == pytest.approx(6 * math.sqrt(2))


def test_route_time_is_the_sum_of_its_legs() -> None:
    start = np.zeros(3)
    route = np.array([[20.0, 0, 0], [20, 20, 0], [20, 20, 0]])
    leg = rest_to_rest_time(20.0, leg_limits([1.0, 0, 0], PHANTOM, [10, 10, 6], 5.0))
    assert jerk_limited_time(start, route, PHANTOM, [10, 10, 6], 5.0) == pytest.approx(2 * leg)


def test_no_acceleration_along_a_leg_is_refused() -> None:
    weak = Vehicle(mass=1.0, g=9.8, max_thrust=9.7, rate_thrust=1.0, max_rate=1.0)
    for direction in ([0, 0, -1.0], [1.0, 0, 0]):
        with pytest.raises(ValueError, match="no acceleration"):
            leg_limits(direction, weak, [10, 10, 6], 5.0)
