"""Greedy selection of V-B: separation, minimum count, threshold stop, doubling."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from regrasp.errors import ConfigError
from regrasp.grasping import Grasp, double_by_turning, select_greedy


def _pairwise_min(c: np.ndarray) -> float:
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    return float(d[np.triu_indices(len(c), 1)].min()) if len(c) > 1 else np.inf


def test_separation_and_order():
    rng = np.random.default_rng(1)
    centres = rng.uniform(0, 0.05, size=(300, 2))
    q = rng.uniform(0.1, 1.0, size=300)
    sel = select_greedy(q, centres, min_separation=0.01, min_count=10, max_count=40, threshold=0.0)
    assert len(sel) >= 10
    assert _pairwise_min(centres[sel]) >= 0.01
    assert np.all(np.diff(q[sel]) <= 0)
    assert sel[0] == np.argmax(q)


def test_minimum_ten_even_below_threshold():
    centres = np.stack([np.arange(20) * 0.02, np.zeros(20)], axis=1)
    q = np.linspace(0.3, 0.1, 20)  # all below the threshold
    sel = select_greedy(q, centres, min_count=10, max_count=40, threshold=0.5)
    np.testing.assert_array_equal(sel, np.arange(10))


def test_stops_at_the_first_grasp_below_threshold_after_ten():
    centres = np.stack([np.arange(30) * 0.02, np.zeros(30)], axis=1)
    q = np.r_[np.linspace(0.9, 0.6, 14), np.linspace(0.4, 0.1, 16)]
    sel = select_greedy(q, centres, min_count=10, max_count=40, threshold=0.5)
    np.testing.assert_array_equal(sel, np.arange(14))


def test_max_count_and_zero_quality():
    centres = np.stack([np.arange(30) * 0.02, np.zeros(30)], axis=1)
    q = np.r_[np.ones(25), np.zeros(5)]
    assert len(select_greedy(q, centres, min_count=10, max_count=12, threshold=0.5)) == 12
    sel = select_greedy(np.r_[np.ones(3), np.zeros(27)], centres, min_count=10, max_count=40)
    np.testing.assert_array_equal(sel, [0, 1, 2])  # never a grasp without force closure


def test_too_close_candidates_are_skipped():
    centres = np.array([[0.0, 0.0], [0.005, 0.0], [0.011, 0.0], [0.0, 0.0099]])
    sel = select_greedy(np.array([1.0, 0.9, 0.8, 0.7]), centres, min_count=10, max_count=40)
    np.testing.assert_array_equal(sel, [0, 2])


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 60), st.integers(0, 2**31 - 1), st.floats(0.0, 0.03))
def test_greedy_properties(n, seed, sep):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 0.06, size=(n, 2))
    q = rng.uniform(0.0, 1.0, size=n)
    sel = select_greedy(q, centres, min_separation=sep, min_count=5, max_count=20, threshold=0.5)
    assert len(sel) <= 20 and np.all(q[sel] > 0)
    assert _pairwise_min(centres[sel]) >= sep
    # Greedy: every better-ranked candidate left out is too close to a selected one ranked above it.
    if len(sel):
        last = q[sel[-1]]
        for k in np.flatnonzero(q > last):
            if k not in sel:
                above = sel[q[sel] >= q[k]]
                assert np.min(np.linalg.norm(centres[above] - centres[k], axis=1)) < sep


def test_doubling_gives_180_degree_turns():
    T = np.eye(4)
    T[:3, :3] = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    T[:3, 3] = [0.01, 0.02, 0.03]
    grasps = [Grasp(T, width=0.05, quality=0.7, contacts_obj=np.zeros((2, 3)))]
    out = double_by_turning(grasps)
    assert len(out) == 2 and out[0] is grasps[0]
    R0, R1 = out[0].T_obj_grasp[:3, :3], out[1].T_obj_grasp[:3, :3]
    # A rotation of pi about the approach axis: R0^T R1 = diag(-1, -1, 1).
    np.testing.assert_allclose(R0.T @ R1, np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
    np.testing.assert_allclose(out[1].T_obj_grasp[:3, 3], T[:3, 3])
    assert out[1].width == out[0].width and out[1].quality == out[0].quality


def test_bad_selection_input():
    with pytest.raises(ConfigError):
        select_greedy(np.ones(3), np.zeros((2, 2)))
    with pytest.raises(ConfigError):
        select_greedy(np.ones(3), np.zeros((3, 2)), min_count=5, max_count=2)
    with pytest.raises(ConfigError):
        select_greedy(np.ones(3), np.zeros((3, 2)), min_separation=-1.0)


def test_separation_only_within_a_group():
    """Two groups (views) at the same places: each keeps its own separated set; one group keeps one set."""
    centres = np.array([[0.0, 0.0], [0.004, 0.0], [0.0, 0.0], [0.004, 0.0]])
    q = np.array([0.9, 0.8, 0.7, 0.6])
    one = select_greedy(q, centres, min_separation=0.01, min_count=4, max_count=4, threshold=0.0)
    assert one.tolist() == [0]
    two = select_greedy(q, centres, min_separation=0.01, min_count=4, max_count=4, threshold=0.0,
                        groups=np.array([0, 0, 1, 1]))
    assert two.tolist() == [0, 2]
    with pytest.raises(ConfigError):
        select_greedy(q, centres, groups=np.array([0, 1]))


def test_priority_class_first_then_fill_up_to_the_minimum():
    """Reachable grasps (priority 1) are taken first, the others only to make up min_count."""
    centres = np.stack([np.arange(30) * 0.02, np.zeros(30)], axis=1)  # all 2 cm apart: separation never binds
    q = np.linspace(1.0, 0.7, 30)
    priority = np.zeros(30, dtype=int)
    priority[[5, 17, 29]] = 1  # three reachable, not the best
    sel = select_greedy(q, centres, min_count=10, max_count=20, threshold=0.5, priority=priority)
    assert list(sel[:3]) == [5, 17, 29]  # the class first, by quality within it
    assert len(sel) == 10  # filled with the best others up to the minimum, then stopped
    assert list(sel[3:]) == [0, 1, 2, 3, 4, 6, 7]
    # Enough of the first class: the others never come in, even above the threshold.
    priority[:12] = 1
    sel = select_greedy(q, centres, min_count=10, max_count=20, threshold=0.5, priority=priority)
    assert set(sel) <= set(np.flatnonzero(priority))
    assert len(sel) == 14  # every one of the class (all above the threshold), none of the others
    with pytest.raises(ConfigError):
        select_greedy(q, centres, priority=np.zeros(3))
