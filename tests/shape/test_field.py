"""Deformation fields: evaluation anywhere, analytic Jacobian, and warping of poses."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from regrasp.errors import ConfigError, ShapeError
from regrasp.shape import DeformationField, polar_rotation


def _field(seed: int = 0) -> DeformationField:
    rng = np.random.default_rng(seed)
    return DeformationField(rng.uniform(-0.1, 0.1, (20, 3)), rng.normal(0, 0.01, (20, 3)), 0.05)


def test_displacement_is_the_kernel_sum():
    f = _field()
    x = np.array([[0.01, -0.02, 0.03]])
    g = np.exp(-np.sum((x - f.centres) ** 2, axis=1) / (2 * 0.05**2))
    np.testing.assert_allclose(f.displacement(x)[0], g @ f.coefficients, rtol=1e-12)
    np.testing.assert_allclose(f.kernel(x) @ f.coefficients, f.displacement(x), rtol=1e-12)


@settings(max_examples=20, deadline=None)
@given(st.tuples(*[st.floats(-0.15, 0.15)] * 3), st.integers(0, 5))
def test_jacobian_matches_central_differences(point, seed):
    f = _field(seed)
    x = np.array(point, dtype=float)
    h = 1e-6
    numeric = np.stack(
        [(f.displacement((x + h * e)[None])[0] - f.displacement((x - h * e)[None])[0]) / (2 * h) for e in np.eye(3)],
        axis=1,
    )
    np.testing.assert_allclose(f.jacobian(x[None])[0], numeric, atol=1e-7)


def test_identity_field_leaves_points_and_poses_unchanged():
    f = DeformationField.identity(np.random.default_rng(1).normal(size=(10, 3)), 0.05)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.3, -1.0, 2.0]).as_matrix()
    T[:3, 3] = [0.1, 0.2, -0.3]
    np.testing.assert_allclose(f.warp_pose(T), T, atol=1e-12)
    p = np.random.default_rng(2).normal(size=(7, 3))
    np.testing.assert_array_equal(f.apply(p), p)


def test_warp_pose_moves_origin_and_returns_a_rotation():
    f = _field(3)
    T = np.eye(4)
    T[:3, 3] = [0.02, 0.01, -0.01]
    out = f.warp_pose(T)
    np.testing.assert_allclose(out[:3, 3], f.apply(T[None, :3, 3])[0])
    R = out[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # A locally rotating field turns the frame: a field whose Jacobian is a small rotation generator.
    local = np.eye(3) + f.jacobian(T[None, :3, 3])[0]
    np.testing.assert_allclose(R, polar_rotation(local), atol=1e-12)


def test_polar_rotation_of_a_scaled_rotation_is_the_rotation():
    R = Rotation.from_rotvec([0.4, 0.2, -0.9]).as_matrix()
    np.testing.assert_allclose(polar_rotation(2.5 * R), R, atol=1e-12)
    S = np.diag([1.0, 1.0, -1.0])  # a reflection still maps to a proper rotation
    assert np.linalg.det(polar_rotation(S)) == pytest.approx(1.0)


def test_bad_field_input():
    with pytest.raises(ConfigError):
        DeformationField(np.zeros((2, 3)), np.zeros((2, 3)), -1.0)
    with pytest.raises(ShapeError):
        DeformationField(np.zeros((2, 3)), np.zeros((3, 3)), 0.1)
    with pytest.raises(ShapeError):
        _field().warp_pose(np.zeros((4, 4)))


def test_public_api_names_exist():
    import regrasp.shape as shape

    for name in shape.__all__:
        assert hasattr(shape, name), name
    for name in ("cpd_nonrigid", "cpd_rigid", "cpd_affine", "DeformationField", "ShapeSpace", "register", "ShapeFit"):
        assert name in shape.__all__


def test_affine_part_of_a_field_enters_displacement_and_jacobian():
    rng = np.random.default_rng(4)
    L = rng.normal(0, 0.1, (3, 3))
    f = DeformationField(rng.normal(size=(5, 3)) * 0.05, np.zeros((5, 3)), 0.05, L, np.array([0.01, 0.0, -0.02]))
    x = rng.normal(size=(4, 3))
    np.testing.assert_allclose(f.displacement(x), x @ L.T + [0.01, 0.0, -0.02], atol=1e-15)
    np.testing.assert_allclose(f.jacobian(x), np.broadcast_to(L, (4, 3, 3)), atol=1e-15)
    np.testing.assert_array_equal(f.from_parameters(f.parameters()).displacement(x), f.displacement(x))


def test_averaged_jacobian_pose_warp():
    # A linear field has the same Jacobian everywhere: averaging over a neighbourhood changes nothing.
    theta = 0.2
    L = np.array([[np.cos(theta) - 1, -np.sin(theta), 0.0], [np.sin(theta), np.cos(theta) - 1, 0.0], [0.0, 0.0, 0.0]])
    f = DeformationField(np.zeros((1, 3)), np.zeros((1, 3)), 0.05, L, np.zeros(3))
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 0.0]
    expected = Rotation.from_rotvec([0.0, 0.0, theta]).as_matrix()
    for radius in (0.0, 0.05):
        np.testing.assert_allclose(f.warp_pose(T, radius=radius)[:3, :3], expected, atol=1e-12)
    ident = DeformationField.identity(np.zeros((2, 3)), 0.05)
    np.testing.assert_allclose(ident.warp_pose(T, radius=0.05), T, atol=1e-15)
    with pytest.raises(ConfigError):
        f.warp_pose(T, radius=-1.0)


@settings(max_examples=20, deadline=None)
@given(rotvec=st.tuples(*[st.floats(-1.5, 1.5)] * 3), shift=st.tuples(*[st.floats(-0.2, 0.2)] * 3),
       seed=st.integers(0, 1000))
def test_local_rotation_of_a_rigid_field_is_its_rotation(rotvec, shift, seed):
    # D(x) = (R - I) x + t moves every point rigidly: the best rigid fit is (R, t) whatever the weights.
    R = Rotation.from_rotvec(rotvec).as_matrix()
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-0.1, 0.1, (5, 3))
    field = DeformationField(centres, np.zeros((5, 3)), 0.05, linear=R - np.eye(3), offset=np.array(shift))
    pts = rng.uniform(-0.1, 0.1, (40, 3))
    np.testing.assert_allclose(field.local_rotation(pts, rng.uniform(0.1, 1.0, 40)), R, atol=1e-9)


def test_local_rotation_ignores_stretch_and_follows_a_turned_patch():
    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.05, 0.05, (60, 3))
    centres = rng.uniform(-0.1, 0.1, (4, 3))
    # A per-axis stretch of a patch spread along the same axes (S C symmetric positive definite for the
    # diagonal stretch S and the patch's diagonal covariance C) turns nothing.
    steps = np.linspace(-0.05, 0.05, 4)
    lattice = np.stack(np.meshgrid(steps, 0.5 * steps, 2.0 * steps, indexing="ij"), axis=-1).reshape(-1, 3)
    stretch = DeformationField(centres, np.zeros((4, 3)), 0.05, linear=np.diag([0.3, -0.2, 0.1]))
    np.testing.assert_allclose(stretch.local_rotation(lattice, np.ones(len(lattice))), np.eye(3), atol=1e-9)
    # Weights select the patch: points near +x turned by 20 deg about z, the rest left alone; all the
    # weight on the turned patch gives its rotation.
    R = Rotation.from_rotvec([0.0, 0.0, np.radians(20.0)]).as_matrix()
    field = DeformationField(centres, np.zeros((4, 3)), 0.05, linear=R - np.eye(3))
    w = (pts[:, 0] > 0).astype(float)
    np.testing.assert_allclose(field.local_rotation(pts, w), R, atol=1e-9)
    with pytest.raises(ShapeError):
        field.local_rotation(pts, np.zeros(60))
    with pytest.raises(ShapeError):
        field.local_rotation(pts, -np.ones(60))
