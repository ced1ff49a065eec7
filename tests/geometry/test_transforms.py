"""Poses: group axioms, conversions, interpolation, errors, and rejection of non-rigid matrices."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_helpers import poses, quaternions
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from regrasp import geometry
from regrasp.errors import InvalidPoseError, NonFiniteError, ShapeError
from regrasp.geometry import transforms as tf

I4 = np.eye(4)


@settings(max_examples=60, deadline=None)
@given(poses())
def test_inverse_is_a_two_sided_inverse(T):
    np.testing.assert_allclose(tf.compose(T, tf.invert(T)), I4, atol=1e-9)
    np.testing.assert_allclose(tf.compose(tf.invert(T), T), I4, atol=1e-9)
    np.testing.assert_allclose(tf.invert(T), np.linalg.inv(T), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(poses(), poses(), poses())
def test_composition_is_associative_with_identity(A, B, C):
    np.testing.assert_allclose(tf.compose(tf.compose(A, B), C), tf.compose(A, tf.compose(B, C)), atol=1e-9)
    np.testing.assert_allclose(tf.compose(A, I4), A, atol=1e-12)
    np.testing.assert_allclose(tf.compose(I4, A), A, atol=1e-12)
    # inverse of a product reverses the order
    np.testing.assert_allclose(tf.invert(tf.compose(A, B)), tf.compose(tf.invert(B), tf.invert(A)), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(poses(), st.integers(min_value=1, max_value=20))
def test_points_map_by_frame_names(T_a_b, n):
    p_b = np.random.default_rng(n).normal(size=(n, 3))
    p_a = tf.transform_points(T_a_b, p_b)
    homo = (T_a_b @ np.c_[p_b, np.ones(n)].T).T[:, :3]
    np.testing.assert_allclose(p_a, homo, atol=1e-9)
    np.testing.assert_allclose(tf.transform_points(tf.invert(T_a_b), p_a), p_b, atol=1e-9)
    # vectors ignore the translation and keep their length
    v = tf.transform_vectors(T_a_b, p_b)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), np.linalg.norm(p_b, axis=1), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(quaternions(), st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_pos_quat_round_trip_and_sign(q, t):
    T = tf.pose_from_pos_quat(t, q)
    np.testing.assert_allclose(T, tf.pose_from_pos_quat(t, -q), atol=1e-12)  # q and -q: one rotation
    p, q2 = tf.pose_to_pos_quat(T)
    assert q2[3] >= 0.0
    np.testing.assert_allclose(p, t, atol=1e-12)
    np.testing.assert_allclose(abs(float(np.dot(q, q2))), 1.0, atol=1e-9)


def test_batched_conversions_and_inverse():
    rng = np.random.default_rng(0)
    q = Rotation.random(5, random_state=rng).as_quat()
    t = rng.normal(size=(5, 3))
    T = tf.pose_from_pos_quat(t, q)
    assert T.shape == (5, 4, 4)
    inv = tf.invert(T)
    np.testing.assert_allclose(np.einsum("kij,kjl->kil", T, inv), np.broadcast_to(I4, (5, 4, 4)), atol=1e-9)
    p, q2 = tf.pose_to_pos_quat(T)
    assert p.shape == (5, 3) and q2.shape == (5, 4)
    # a single pose broadcasts against a batch
    assert tf.compose(T[0], T).shape == (5, 4, 4)
    rot, trans = tf.pose_errors(T, T[0])
    assert rot[0] == pytest.approx(0.0, abs=1e-6) and trans[0] == pytest.approx(0.0)
    with pytest.raises(ShapeError):
        tf.compose(T, T[:3])


def test_rotvec_pose_and_known_error():
    T = tf.pose_from_rotvec([0.0, 0.0, np.pi / 2], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(tf.transform_points(T, [[1.0, 0.0, 0.0]]), [[1.0, 1.0, 0.0]], atol=1e-12)
    rv, t = tf.pose_to_rotvec(T)
    np.testing.assert_allclose(rv, [0.0, 0.0, np.pi / 2], atol=1e-12)
    err = tf.pose_error(I4, T)
    assert err.rot_deg == pytest.approx(90.0) and err.trans_m == pytest.approx(1.0)
    # small angles stay accurate (atan2, not arccos)
    tiny = tf.pose_from_rotvec([1e-7, 0.0, 0.0])
    assert tf.pose_error(I4, tiny).rot_deg == pytest.approx(np.degrees(1e-7), rel=1e-5)


@settings(max_examples=40, deadline=None)
@given(poses(), poses())
def test_interpolation_endpoints_and_midpoint(A, B):
    np.testing.assert_allclose(tf.interpolate(A, B, 0.0), A, atol=1e-9)
    np.testing.assert_allclose(tf.interpolate(A, B, 1.0), B, atol=1e-7)
    mid = tf.interpolate(A, B, 0.5)
    total = tf.pose_error(A, B).rot_deg
    assert tf.pose_error(A, mid).rot_deg == pytest.approx(total / 2, abs=1e-6)
    assert tf.pose_error(mid, B).rot_deg == pytest.approx(total / 2, abs=1e-6)
    np.testing.assert_allclose(mid[:3, 3], (A[:3, 3] + B[:3, 3]) / 2, atol=1e-12)
    batch = tf.interpolate(A, B, np.linspace(0, 1, 7))
    assert batch.shape == (7, 4, 4)
    tf.check_poses("batch", batch)


def test_make_pose_and_accessors():
    R = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix()
    T = tf.make_pose(R, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(tf.rotation(T), R)
    np.testing.assert_allclose(tf.translation(T), [1.0, 2.0, 3.0])


@pytest.mark.parametrize(
    "matrix, error",
    [
        (np.diag([2.0, 1.0, 1.0, 1.0]), InvalidPoseError),  # scaled
        (np.diag([1.0, 1.0, -1.0, 1.0]), InvalidPoseError),  # reflection
        (np.r_[np.eye(4)[:3], [[0.0, 0.0, 1.0, 1.0]]], InvalidPoseError),  # bad last row
        (np.eye(4) + np.r_[np.c_[0.01 * np.ones((3, 3)), np.zeros(3)], np.zeros((1, 4))], InvalidPoseError),
        (np.full((4, 4), np.nan), NonFiniteError),
        (np.eye(3), ShapeError),
        ("pose", ShapeError),
    ],
)
def test_non_rigid_matrices_are_rejected(matrix, error):
    with pytest.raises(error):
        tf.check_pose("T", matrix)
    with pytest.raises((error, ShapeError)):
        tf.invert(matrix)


@settings(max_examples=40, deadline=None)
@given(poses(), st.floats(min_value=1e-4, max_value=0.5))
def test_any_scaling_of_a_pose_is_rejected(T, eps):
    scaled = T.copy()
    scaled[:3, :3] *= 1.0 + eps
    with pytest.raises(InvalidPoseError):
        tf.check_pose("T", scaled)


def test_bad_inputs_raise_typed_errors():
    with pytest.raises(NonFiniteError):
        tf.transform_points(I4, [[np.nan, 0.0, 0.0]])
    with pytest.raises(ShapeError):
        tf.transform_points(I4, np.zeros((4, 2)))
    with pytest.raises(InvalidPoseError):
        tf.pose_from_pos_quat([0, 0, 0], [0, 0, 0, 0])
    with pytest.raises(ShapeError):
        tf.interpolate(I4, I4, np.zeros((2, 2)))
    with pytest.raises(ShapeError):
        tf.compose()


def test_public_api_names():
    for name in [
        "make_pose", "check_pose", "invert", "compose", "transform_points", "transform_vectors", "interpolate",
        "pose_from_pos_quat", "pose_to_pos_quat", "pose_from_rotvec", "pose_error", "PoseError",
        "random_rotations", "average_quaternions", "rotation_angle_deg", "rotations_about_axis",
        "hypothesis_rotations", "depth_to_points", "voxel_downsample", "estimate_normals", "crop_box",
        "remove_statistical_outliers", "register", "register_multi", "RegistrationTarget", "IcpResult",
        "icp_point_to_point",
    ]:
        assert name in geometry.__all__ and hasattr(geometry, name), name
