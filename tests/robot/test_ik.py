"""Batched IK: round trips (IK of FK), joint limits, caller seeds, unreachable and invalid targets."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from regrasp.errors import ConfigError, NonFiniteError, ShapeError
from regrasp.robot.ik import IkConfig, IkResult, rotation_log, solve_ik
from regrasp.robot.kinematics import ArmKinematics

MODEL = mujoco.MjModel.from_xml_path(str(Path(__file__).with_name("test_dual_arm.xml")))
ARM = ArmKinematics.from_mujoco(MODEL, [f"r_j{i}" for i in range(1, 8)], "r_tip", base_body="torso")


def _errors(q: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T_q = ARM.forward(q)
    pos = np.linalg.norm(T_q[:, :3, 3] - T[:, :3, 3], axis=1)
    rot = Rotation.from_matrix(T_q[:, :3, :3] @ T[:, :3, :3].transpose(0, 2, 1)).magnitude()
    return pos, rot


def test_round_trip_on_random_reachable_targets():
    rng = np.random.default_rng(0)
    T = ARM.forward(ARM.random_configurations(300, rng))
    result = solve_ik(ARM, T, rng=rng)
    assert isinstance(result, IkResult) and result.q.shape == (300, 7)
    assert result.success.mean() >= 0.99
    assert np.all(ARM.within_limits(result.q))
    # The reported errors are the true errors of the returned configurations.
    pos, rot = _errors(result.q, T)
    np.testing.assert_allclose(result.pos_err, pos, atol=1e-9)
    np.testing.assert_allclose(result.rot_err, rot, atol=1e-7)
    ok = result.success
    assert np.all(pos[ok] <= 1e-3) and np.all(rot[ok] <= math.radians(1.0))


def test_without_the_seed_table_random_restarts_still_solve():
    rng = np.random.default_rng(1)
    T = ARM.forward(ARM.random_configurations(100, rng))
    result = solve_ik(ARM, T, rng=rng, config=IkConfig(table_size=0))
    assert result.success.mean() >= 0.97


def test_caller_seed_at_the_solution_is_kept():
    rng = np.random.default_rng(2)
    q = ARM.random_configurations(20, rng)
    result = solve_ik(ARM, ARM.forward(q), rng=rng, seeds=q, config=IkConfig(table_seeds=0, random_seeds=0))
    assert result.success.all()
    np.testing.assert_allclose(result.q, q, atol=1e-12)


def test_nearby_caller_seed_gives_the_nearby_solution():
    # A 7-DoF arm has a continuum of solutions; seeding with a nearby configuration picks the nearby one.
    rng = np.random.default_rng(3)
    q = 0.5 * (ARM.lower + ARM.upper) + 0.3 * (ARM.upper - ARM.lower) * rng.uniform(-1, 1, (20, 7))
    seeds = np.clip(q + rng.normal(0, 0.05, q.shape), ARM.lower, ARM.upper)
    result = solve_ik(ARM, ARM.forward(q), rng=rng, seeds=seeds)
    assert result.success.all()
    assert np.max(np.abs(result.q - q)) < 0.3


def test_unreachable_and_invalid_targets_are_flagged_not_raised():
    rng = np.random.default_rng(4)
    T = ARM.forward(ARM.random_configurations(6, rng))
    T[1, :3, 3] += [3.0, 0.0, 0.0]  # metres out of reach
    T[2, 0, 0] = np.nan
    T[3, :3, :3] *= 2.0  # not a rotation
    T[4, 3] = [0.0, 0.0, 1.0, 1.0]  # not a rigid transform's last row
    result = solve_ik(ARM, T, rng=rng, config=IkConfig(random_seeds=2))
    assert list(result.success) == [True, False, False, False, False, True]
    assert result.pos_err[1] > 1.0
    assert np.isinf(result.pos_err[2:5]).all() and np.isinf(result.rot_err[2:5]).all()
    assert np.all(np.isfinite(result.q)) and np.all(ARM.within_limits(result.q))


def test_targets_needing_joints_outside_the_limits_fail():
    # FK of configurations outside the limits: the pose needs an out-of-range joint (or a different
    # in-range solution); whatever comes back must be inside the limits and honestly flagged.
    rng = np.random.default_rng(5)
    q = ARM.random_configurations(50, rng)
    q[:, 3] = ARM.upper[3] + 0.6  # elbow hyper-extended past its stop
    result = solve_ik(ARM, ARM.forward(q), rng=rng, config=IkConfig(random_seeds=3))
    assert np.all(ARM.within_limits(result.q))
    pos, rot = _errors(result.q, ARM.forward(q))
    assert np.array_equal(result.success, (pos <= 1e-3) & (rot <= math.radians(1.0)))


def test_bad_shapes_raise_at_entry():
    rng = np.random.default_rng(6)
    with pytest.raises(ShapeError):
        solve_ik(ARM, np.eye(4), rng=rng)
    with pytest.raises(ShapeError):
        solve_ik(ARM, np.eye(4)[None], rng=rng, seeds=np.zeros((1, 6)))
    with pytest.raises(ShapeError):
        solve_ik(ARM, np.eye(4)[None], rng=rng, seeds=np.zeros((2, 7)))
    with pytest.raises(NonFiniteError):
        solve_ik(ARM, np.eye(4)[None], rng=rng, seeds=np.full((1, 7), np.nan))
    with pytest.raises(ConfigError):
        IkConfig(pos_tolerance=0.0)
    empty = solve_ik(ARM, np.zeros((0, 4, 4)), rng=rng)
    assert empty.q.shape == (0, 7) and empty.success.shape == (0,)


def test_results_are_reproducible_from_the_seed():
    T = ARM.forward(ARM.random_configurations(30, np.random.default_rng(7)))
    a = solve_ik(ARM, T, rng=np.random.default_rng(8))
    b = solve_ik(ARM, T, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a.q, b.q)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), st.floats(0.0, math.pi))
def test_rotation_log_inverts_the_exponential(direction, angle):
    axis = np.asarray(direction)
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    rotvec = axis / np.linalg.norm(axis) * angle
    R = Rotation.from_rotvec(rotvec).as_matrix()[None]
    got = rotation_log(R)[0]
    if angle > math.pi - 1e-6:  # at pi, v and -v are the same rotation
        assert np.allclose(got, rotvec, atol=1e-5) or np.allclose(got, -rotvec, atol=1e-5)
    else:
        np.testing.assert_allclose(got, rotvec, atol=1e-7)
