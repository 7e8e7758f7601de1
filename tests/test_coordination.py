"""The coordination parameter gamma (Eq. 8)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach import ConfigurationError, InvalidInputError
from coreach.ds.coordination import Coordination, CoordinationConfig


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.0, 1.0),
    st.lists(st.tuples(st.floats(0.0, 10.0), st.floats(1e-5, 1.0)), min_size=1, max_size=30),
)
def test_gamma_stays_in_unit_interval_and_never_decreases(g0, steps) -> None:
    c = Coordination(CoordinationConfig(gamma0=g0, epsilon=0.05))
    prev = c.gamma
    for dist, dt in steps:
        c.evaluate(dist, -1.0)
        assert c.gamma_dot >= 0.0
        c.advance(dist, dt)
        assert prev <= c.gamma <= 1.0
        prev = c.gamma


def test_exact_solution_for_a_fixed_distance() -> None:
    c = Coordination(CoordinationConfig(gamma0=0.5, epsilon=0.1))
    for _ in range(100):
        c.advance(0.4, 0.001)
    assert abs((1.0 - c.gamma) - 0.5 * math.exp(-0.1 / 0.5)) < 1e-12


def test_rates_match_finite_differences() -> None:
    c = Coordination(CoordinationConfig(gamma0=0.3, epsilon=0.05))
    r, rdot, h = 0.8, -2.0, 1e-6
    c.evaluate(r, rdot)
    gd, gdd = c.gamma_dot, c.gamma_ddot
    assert abs(gd - 0.7 / 0.85) < 1e-12
    # gamma_ddot = d/dt gamma_dot along gamma(t), r(t).
    g1 = c.gamma + gd * h
    gd1 = (1 - g1) / (r + rdot * h + 0.05)
    assert abs((gd1 - gd) / h - gdd) < 1e-4


def test_rate_zero_freezes_gamma_and_bad_values_are_named() -> None:
    c = Coordination(CoordinationConfig(gamma0=1.0, rate=0.0))
    c.evaluate(1.0, 0.0)
    c.advance(1.0, 1.0)
    assert c.gamma == 1.0 and c.gamma_dot == 0.0
    with pytest.raises(ConfigurationError, match="gamma0"):
        CoordinationConfig(gamma0=1.5)
    with pytest.raises(ConfigurationError, match="epsilon"):
        CoordinationConfig(epsilon=0.0)
    with pytest.raises(InvalidInputError, match="rate"):
        CoordinationConfig(rate=float("nan"))
    assert np.isfinite(CoordinationConfig().epsilon)


def test_feedforward_speed_bound_is_validated_and_absent_means_all_of_it() -> None:
    assert CoordinationConfig().feedforward_speed_bound == math.inf
    assert CoordinationConfig(max_feedforward_speed=1.0).feedforward_speed_bound == 1.0
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises((ConfigurationError, InvalidInputError), match="max_feedforward_speed"):
            CoordinationConfig(max_feedforward_speed=bad)


def test_rate_equal_to_the_closing_speed_makes_one_minus_gamma_linear_in_distance() -> None:
    """Eq. 8 integrated along an approach at 4 m/s with rate = 4 m/s: 1 - gamma ~ (d + eps)."""
    c = Coordination(CoordinationConfig(gamma0=0.5, epsilon=0.02, rate=4.0))
    d0, dt = 2.0, 1e-4
    for k in range(int(0.5 / dt)):
        c.advance(d0 - 4.0 * (k + 0.5) * dt, dt)
    assert 1.0 - c.gamma == pytest.approx(0.5 * 0.02 / (d0 + 0.02), rel=0.02)
    assert c.gamma > 0.99
