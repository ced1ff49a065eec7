"""The directions a lift or a retreat tries when the first one's straight segment collides."""

from __future__ import annotations

import numpy as np

from regrasp.episode.agent import RegraspAgent


def _grasp(approach: tuple[float, float, float]) -> np.ndarray:
    z = np.asarray(approach, dtype=float)
    z /= np.linalg.norm(z)
    ref = [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [0.0, 0.0, 1.0]  # any axis not along the approach
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = (0.4, 0.1, 0.8)
    return T


def test_a_lift_goes_straight_up_first_then_up_and_aside_keeping_the_orientation() -> None:
    T = _grasp((1.0, 0.0, -1.0))  # tilted: backing out along the approach is a direction of its own
    goals = RegraspAgent._away_goals(T, 0.12, up=True)
    moves = np.stack([g[:3, 3] - T[:3, 3] for g in goals])
    np.testing.assert_allclose(np.linalg.norm(moves, axis=1), 0.12, atol=1e-12)
    np.testing.assert_allclose(moves[0], [0.0, 0.0, 0.12], atol=1e-12)
    assert np.all(moves[:, 2] > 0.05)  # every lift rises
    back = -T[:3, 2] + np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(moves[1] / 0.12, back / np.linalg.norm(back), atol=1e-12)
    for g in goals:
        np.testing.assert_allclose(g[:3, :3], T[:3, :3], atol=1e-12)
    units = moves / 0.12
    cos = units @ units.T
    assert np.all(cos[~np.eye(len(units), dtype=bool)] < 0.99)  # no direction twice


def test_a_top_grasps_lift_does_not_repeat_straight_up() -> None:
    T = _grasp((0.0, 0.0, -1.0))  # straight down: back along the approach is straight up
    moves = np.stack([g[:3, 3] - T[:3, 3] for g in RegraspAgent._away_goals(T, 0.1, up=True)])
    assert len(moves) == 4
    assert np.sum(np.isclose(moves[:, 2], 0.1)) == 1


def test_a_retreat_backs_out_along_the_approach_first_then_away_from_the_other_hand() -> None:
    T = _grasp((0.0, -1.0, 0.0))  # approaching toward -y; the other hand holds the object in front (+x)
    other = T[:3, 3] + np.array([0.15, -0.05, 0.0])
    goals = RegraspAgent._away_goals(T, 0.1, up=False, other=other)
    moves = np.stack([g[:3, 3] - T[:3, 3] for g in goals])
    np.testing.assert_allclose(moves[0], 0.1 * -T[:3, 2], atol=1e-12)
    assert len(goals) == 4
    away = (T[:3, 3] - other) / np.linalg.norm(T[:3, 3] - other)
    assert np.all(moves @ away > 0.0)  # none moves toward the other hand
    assert moves[1, 2] > 0.0 and moves[3, 2] > 0.0
    # Without the other hand's position: back, and back tilted up.
    assert len(RegraspAgent._away_goals(T, 0.1, up=False)) == 2
