"""Joint-limit proximity cost, eqs. (1)-(2), against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from regrasp.errors import ConfigError, ShapeError
from regrasp.robot.cost import joint_limit_cost, joint_limit_proximity

LOWER = np.array([-1.0, 0.0, -2.0])
UPPER = np.array([1.0, 2.0, 0.5])


def test_proximity_is_the_distance_to_the_nearest_limit():
    q = np.array([[0.0, 0.5, -1.9], [0.9, 2.0, 0.0], [1.5, -0.1, 0.5]])
    expected = np.array([[1.0, 0.5, 0.1], [0.1, 0.0, 0.5], [0.0, 0.0, 0.0]])  # last row: outside / at limits
    np.testing.assert_allclose(joint_limit_proximity(q, LOWER, UPPER), expected, atol=1e-12)


def test_cost_by_hand():
    eps = 0.5
    # deltas: 1.0 -> clipped to eps -> 0;  0.25 -> (1 - 0.5)^2 = 0.25;  0.1 -> (1 - 0.2)^2 = 0.64
    q = np.array([[0.0, 0.25, -1.9]])
    assert joint_limit_cost(q, LOWER, UPPER, epsilon=eps)[0] == pytest.approx((0.0 + 0.25 + 0.64) / 3)
    # Eq. (2) as printed, for the two unclipped joints: d^2/e^2 - 2 d/e + 1.
    for d, want in ((0.25, 0.25), (0.1, 0.64)):
        assert d**2 / eps**2 - 2 * d / eps + 1 == pytest.approx(want)
    at_limits = np.array([LOWER, UPPER])
    np.testing.assert_allclose(joint_limit_cost(at_limits, LOWER, UPPER, epsilon=eps), [1.0, 1.0])
    middle = np.array([[0.0, 1.0, -0.75]])
    assert joint_limit_cost(middle, LOWER, UPPER, epsilon=eps)[0] == 0.0


def test_clipping_keeps_the_cost_from_rising_past_epsilon():
    # As printed, a joint 2 eps from its limits would cost 1 again; clipped, it costs 0.
    eps = 0.2
    q = np.array([[0.0, 1.0, -0.75], [0.6, 1.6, 0.1]])  # deltas >= 0.4 = 2 eps
    np.testing.assert_allclose(joint_limit_cost(q, LOWER, UPPER, epsilon=eps), [0.0, 0.0])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3), st.floats(0.01, 3.0))
def test_cost_lies_in_unit_interval_and_falls_away_from_limits(q, eps):
    q = np.array([q])
    c = joint_limit_cost(q, LOWER, UPPER, epsilon=eps)[0]
    assert 0.0 <= c <= 1.0
    # Moving every joint toward the middle of its range never raises the cost.
    mid = (LOWER + UPPER) / 2
    inside = np.clip(q, LOWER, UPPER)
    closer = inside + 0.5 * (mid - inside)
    assert joint_limit_cost(closer, LOWER, UPPER, epsilon=eps)[0] <= joint_limit_cost(inside, LOWER, UPPER,
                                                                                        epsilon=eps)[0] + 1e-12


def test_bad_input_raises():
    with pytest.raises(ConfigError):
        joint_limit_cost(np.zeros((1, 3)), LOWER, UPPER, epsilon=0.0)
    with pytest.raises(ShapeError):
        joint_limit_cost(np.zeros((1, 2)), LOWER, UPPER, epsilon=0.1)
    with pytest.raises(ShapeError):
        joint_limit_cost(np.zeros((1, 3)), UPPER, LOWER, epsilon=0.1)
