"""Point clouds: depth back-projection, voxels, normals, box crops, outlier removal."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from regrasp.errors import InputError, InvalidPoseError, NonFiniteError, ShapeError, TooFewPointsError
from regrasp.geometry import pointcloud as pc
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.geometry.transforms import pose_from_rotvec

INTR = CameraIntrinsics(width=64, height=48, fx=60.0, fy=62.0, cx=31.5, cy=23.0)


def test_depth_of_a_tilted_plane_back_projects_onto_the_plane():
    # Plane n . p = d in the camera frame; ray through pixel (u, v) is ((u-cx)/fx, (v-cy)/fy, 1) z.
    n = np.array([0.2, -0.3, 1.0])
    n /= np.linalg.norm(n)
    d = 0.8
    v, u = np.mgrid[0 : INTR.height, 0 : INTR.width]
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u, dtype=float)], axis=-1)
    depth = (d / (rays @ n)).astype(np.float32)
    depth[0, 0] = 0.0  # no reading
    depth[5, 7] = np.nan  # no reading
    pts = pc.depth_to_points(depth, INTR)
    assert pts.shape == (INTR.width * INTR.height - 2, 3)
    np.testing.assert_allclose(pts @ n, d, atol=1e-6)
    # projecting back gives the pixel grid (row-major order, skipping the two holes)
    uv = INTR.project(pts)
    keep = np.ones((INTR.height, INTR.width), bool)
    keep[0, 0] = keep[5, 7] = False
    np.testing.assert_allclose(uv, np.stack([u[keep], v[keep]], axis=1), atol=1e-4)
    # a mask restricts the pixels
    mask = np.zeros_like(keep)
    mask[10:20, 10:30] = True
    assert pc.depth_to_points(depth, INTR, mask=mask).shape == (200, 3)


def test_depth_bad_inputs():
    with pytest.raises(ShapeError):
        pc.depth_to_points(np.ones((10, 10), np.float32), INTR)
    with pytest.raises(InputError):
        pc.depth_to_points(-np.ones(INTR.shape, np.float32), INTR)
    with pytest.raises(InputError):
        pc.depth_to_points(np.full(INTR.shape, np.inf, np.float32), INTR)
    with pytest.raises(ShapeError):
        pc.depth_to_points(np.ones(INTR.shape), INTR, mask=np.ones((3, 3), bool))
    assert pc.depth_to_points(np.zeros(INTR.shape), INTR).shape == (0, 3)


points_strategy = arrays(
    np.float64, st.tuples(st.integers(1, 200), st.just(3)), elements=st.floats(-1.0, 1.0, allow_nan=False)
)


@settings(max_examples=60, deadline=None)
@given(points_strategy, st.floats(0.01, 0.5))
def test_voxel_downsample_keeps_one_centroid_per_voxel(points, voxel):
    out = pc.voxel_downsample(points, voxel)
    groups: dict[tuple[int, ...], list[np.ndarray]] = {}
    for key, p in zip(map(tuple, np.floor(points / voxel).astype(int)), points):
        groups.setdefault(key, []).append(p)
    expected = np.array([np.mean(g, axis=0) for g in groups.values()])
    assert out.shape == expected.shape
    order_out = np.lexsort(out.T[::-1])
    order_exp = np.lexsort(expected.T[::-1])
    np.testing.assert_allclose(out[order_out], expected[order_exp], atol=1e-12)


def test_voxel_size_sets_density():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 1, (20000, 3))
    assert len(pc.voxel_downsample(pts, 0.25)) == 64
    assert len(pc.voxel_downsample(pts, 0.5)) == 8
    with pytest.raises(InputError):
        pc.voxel_downsample(pts, 0.0)
    with pytest.raises(NonFiniteError):
        pc.voxel_downsample([[np.nan, 0, 0]], 0.1)


def test_normals_of_a_plane_and_a_sphere():
    rng = np.random.default_rng(2)
    plane = np.c_[rng.uniform(-1, 1, (2000, 2)), np.zeros(2000)]
    n = pc.estimate_normals(plane, k=12, viewpoint=[0.0, 0.0, 5.0])
    np.testing.assert_allclose(n, np.broadcast_to([0.0, 0.0, 1.0], n.shape), atol=1e-9)
    n_down = pc.estimate_normals(plane, k=12, viewpoint=[0.0, 0.0, -5.0])
    np.testing.assert_allclose(n_down[:, 2], -1.0, atol=1e-9)
    sphere = rng.normal(size=(4000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    ns = pc.estimate_normals(sphere, k=15, viewpoint=[0.0, 0.0, 0.0])  # toward the centre
    cos = np.einsum("ij,ij->i", ns, -sphere)
    assert np.min(cos) > 0.99
    with pytest.raises(TooFewPointsError):
        pc.estimate_normals(plane[:4], k=5)
    with pytest.raises(InputError):
        pc.estimate_normals(plane, k=2)


def test_box_crop_selects_an_oriented_box():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, (5000, 3))
    T = pose_from_rotvec([0.0, 0.0, np.pi / 4], [0.2, 0.0, 0.0])
    h = np.array([0.3, 0.1, 0.2])
    inside = pc.box_mask(pts, T, h)
    local = (pts - T[:3, 3]) @ T[:3, :3]  # R^T (p - t), row form
    expected = np.all(np.abs(local) <= h, axis=1)
    np.testing.assert_array_equal(inside, expected)
    assert len(pc.crop_box(pts, T, h)) == expected.sum()
    assert len(pc.crop_box(pts, T, h, invert=True)) == len(pts) - expected.sum()
    with pytest.raises(InvalidPoseError):
        pc.crop_box(pts, np.diag([2.0, 1, 1, 1]), h)
    with pytest.raises(InputError):
        pc.crop_box(pts, T, [-1.0, 1.0, 1.0])


def test_statistical_outliers_are_removed():
    rng = np.random.default_rng(4)
    surface = np.c_[rng.uniform(0, 0.2, (3000, 2)), rng.normal(0, 0.0005, 3000)]
    outliers = rng.uniform(-1.0, 1.0, (30, 3)) + np.array([0.0, 0.0, 1.5])
    cloud = np.concatenate([surface, outliers])
    mask = pc.statistical_outlier_mask(cloud, k=10, std_ratio=2.0)
    assert not mask[3000:].any()
    assert mask[:3000].mean() > 0.97
    kept = pc.remove_statistical_outliers(cloud, k=10, std_ratio=2.0)
    assert len(kept) == mask.sum()
    with pytest.raises(TooFewPointsError):
        pc.remove_statistical_outliers(cloud[:5], k=10)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(8, 40), st.integers(8, 40), st.floats(20.0, 200.0), st.floats(20.0, 200.0),
    st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.1, 5.0),
)
def test_back_projected_pixels_lie_on_their_rays(w, h, fx, fy, ax, ay, z):
    intr = CameraIntrinsics(width=w, height=h, fx=fx, fy=fy, cx=ax * (w - 1), cy=ay * (h - 1))
    depth = np.full((h, w), z, np.float32)
    pts = pc.depth_to_points(depth, intr)
    assert pts.shape == (w * h, 3)
    np.testing.assert_allclose(pts[:, 2], np.float32(z), rtol=1e-6)
    v, u = np.divmod(np.arange(w * h), w)
    np.testing.assert_allclose(intr.project(pts), np.stack([u, v], axis=1), atol=1e-6 * max(w, h))
