"""Dense targets and the allocentric rotation map."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp.geometry.camera import CameraIntrinsics
from regrasp.perception.targets import (
    allocentric_rotation,
    dense_targets,
    egocentric_rotation,
    grid_to_image,
    ray_rotation,
)

K = CameraIntrinsics(width=64, height=48, fx=60.0, fy=60.0, cx=31.5, cy=23.5)


def test_ray_rotation_maps_the_optical_axis_onto_the_ray():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(20, 3)) + [0, 0, 3]
    R = ray_rotation(c)
    np.testing.assert_allclose(R[:, :, 2], c / np.linalg.norm(c, axis=1, keepdims=True), atol=1e-12)
    np.testing.assert_allclose(ray_rotation(np.array([0.0, 0.0, 2.0])), np.eye(3), atol=1e-12)


def test_allocentric_round_trip():
    rng = np.random.default_rng(1)
    R = Rotation.random(10, random_state=2).as_matrix()
    c = rng.normal(size=(10, 3)) + [0, 0, 2]
    np.testing.assert_allclose(egocentric_rotation(allocentric_rotation(R, c), c), R, atol=1e-12)


def test_dense_targets_point_at_the_projected_centre():
    inst = np.full(K.shape, -1)
    inst[10:30, 8:28] = 0
    T = np.eye(4)
    T[:3, 3] = [-0.3, 0.05, 1.2]
    T[:3, :3] = Rotation.from_euler("xyz", [0.2, -0.4, 1.0]).as_matrix()
    tg = dense_targets(inst, np.array([2]), T[None], K)
    assert tg.labels.shape == (12, 16) and set(np.unique(tg.labels)) == {0, 2}
    centre_px = K.project(T[None, :3, 3])[0]
    rows, cols = np.nonzero(tg.labels == 2)
    pix = grid_to_image(np.stack([cols, rows], axis=1), 4)
    d = tg.direction[:, rows, cols].T
    # Every foreground cell's direction, followed, passes through the centre.
    to_c = centre_px - pix
    cross = d[:, 0] * to_c[:, 1] - d[:, 1] * to_c[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-5 * np.abs(to_c).max())
    assert np.all(np.sum(d * to_c, axis=1) > 0)
    np.testing.assert_allclose(tg.depth[0, rows, cols], 1.2, rtol=1e-6)
    q = tg.quaternion[:, rows[0], cols[0]]
    R_back = egocentric_rotation(Rotation.from_quat(q).as_matrix(), T[:3, 3])
    np.testing.assert_allclose(R_back, T[:3, :3], atol=1e-6)
