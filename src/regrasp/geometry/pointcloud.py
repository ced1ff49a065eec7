"""Point clouds: depth back-projection, voxel downsampling, normals, box crops and outlier removal.

Points are (N, 3) float64 in the frame the caller names (``points_cam``, ``points_world``). Functions
that select points come in pairs: ``*_mask`` returns the (N,) bool selection (to carry colours or
indices along), the other returns the selected points.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import small_gicp
from scipy.spatial import cKDTree

from regrasp.errors import InputError, ShapeError, TooFewPointsError
from regrasp.geometry.transforms import check_pose
from regrasp.geometry.transforms import invert as invert_pose
from regrasp.typing import BoolArray, FloatArray, check_array, check_points

if TYPE_CHECKING:
    from regrasp.geometry.camera import CameraIntrinsics

__all__ = [
    "depth_to_points",
    "voxel_downsample",
    "estimate_normals",
    "box_mask",
    "crop_box",
    "statistical_outlier_mask",
    "remove_statistical_outliers",
]


def depth_to_points(depth: object, intrinsics: CameraIntrinsics, *, mask: object | None = None) -> FloatArray:
    """Return the camera-frame points (N, 3) of the valid pixels of a depth image, in row-major pixel order.

    Args:
        depth: (H, W) depth in metres along the optical axis (OpenCV frame: x right, y down, z
            forward); 0 or NaN means no reading. H, W must equal ``intrinsics.height, .width``.
        intrinsics: the pinhole camera (``width, height, fx, fy, cx, cy``; pixel centres at
            integer coordinates).
        mask: optional (H, W) bool selection (e.g. a segmentation); only pixels inside it count.

    Raises:
        ShapeError: depth or mask of another size than the intrinsics.
        InputError: negative or infinite depth values.
    """
    H, W = int(intrinsics.height), int(intrinsics.width)
    d = check_array("depth", depth, (None, None), finite=False)
    if d.shape != (H, W):
        raise ShapeError(
            "depth", expected=f"shape (H, W) = ({H}, {W}) as the intrinsics", got=f"shape {d.shape}",
            hint="resize the intrinsics with CameraIntrinsics.scaled() to the image",
        )
    if np.any(np.isinf(d)) or np.any(d < 0.0):
        raise InputError("depth", expected="metres >= 0 (0 or NaN = no reading)", got="negative or infinite values")
    valid = np.isfinite(d) & (d > 0.0)
    if mask is not None:
        m = check_array("mask", mask, (H, W), dtype=bool)
        valid &= m
    v, u = np.nonzero(valid)
    z = d[v, u]
    x = (u - intrinsics.cx) * z / intrinsics.fx
    y = (v - intrinsics.cy) * z / intrinsics.fy
    return np.stack([x, y, z], axis=1)


def voxel_downsample(points: object, voxel: float) -> FloatArray:
    """Return one point per occupied voxel of edge ``voxel`` (m): the centroid of its points, (M, 3).

    Voxels are aligned to the origin of the points' frame; the output order follows the sorted voxel
    keys, so it is deterministic.

    Raises:
        InputError: ``voxel`` not a positive finite number.
    """
    p = check_points("points", points, min_points=0)
    if not (np.isfinite(voxel) and voxel > 0.0):
        raise InputError("voxel", expected="a positive voxel size in metres", got=str(voxel))
    if p.shape[0] == 0:
        return p.copy()
    keys = np.floor(p / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if float(np.prod(span.astype(float))) >= 2.0**62:
        raise InputError("voxel", expected="a voxel size that fits the cloud's extent in 2^62 cells", got=str(voxel))
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    sums = np.zeros((counts.size, 3))
    np.add.at(sums, inverse, p)
    return sums / counts[:, None]


def estimate_normals(points: object, *, k: int = 20, viewpoint: object | None = None) -> FloatArray:
    """Return unit normals (N, 3): the least-variance direction of each point's ``k`` nearest neighbours.

    Args:
        points: (N, 3), N >= max(k, 5).
        k: neighbourhood size (>= 5).
        viewpoint: optional (3,) point in the same frame (e.g. the camera centre); normals are flipped
            to face it. Without it the sign of each normal is arbitrary.

    Raises:
        TooFewPointsError: fewer points than ``k``.
        InputError: ``k`` < 5.
    """
    if not isinstance(k, int | np.integer) or k < 5:
        raise InputError("k", expected="an integer >= 5", got=repr(k))
    p = check_points("points", points, min_points=int(k))
    cloud = small_gicp.PointCloud(p)
    tree = small_gicp.KdTree(cloud)
    small_gicp.estimate_normals(cloud, tree, num_neighbors=int(k))
    n = np.asarray(cloud.normals())[:, :3].copy()
    norms = np.linalg.norm(n, axis=1)
    if np.any(norms < 0.5):
        # small_gicp leaves a zero normal where a neighbourhood is degenerate (duplicate points).
        raise TooFewPointsError(
            "points", expected=f"{k} distinct neighbours around every point",
            got=f"{int(np.sum(norms < 0.5))} points with degenerate neighbourhoods",
        )
    n /= norms[:, None]
    if viewpoint is not None:
        vp = check_array("viewpoint", viewpoint, (3,))
        flip = np.einsum("ij,ij->i", n, vp[None, :] - p) < 0.0
        n[flip] *= -1.0
    return n


def box_mask(points: object, T_world_box: object, half_extents: object, *, invert: bool = False) -> BoolArray:
    """Return the (N,) mask of points inside an oriented box (or outside, with ``invert``).

    Args:
        points: (N, 3) in the frame the box pose is given in (called "world" here).
        T_world_box: (4, 4) pose of the box centre; the box's axes are the pose's axes.
        half_extents: (3,) half side lengths along the box's x, y, z (>= 0).
    """
    p = check_points("points", points, min_points=0)
    T = check_pose("T_world_box", T_world_box)
    h = check_array("half_extents", half_extents, (3,))
    if np.any(h < 0.0):
        raise InputError("half_extents", expected="non-negative half side lengths", got=str(h))
    T_box_world = invert_pose(T)
    local = p @ T_box_world[:3, :3].T + T_box_world[:3, 3]
    inside = np.all(np.abs(local) <= h[None, :], axis=1)
    return ~inside if invert else inside


def crop_box(points: object, T_world_box: object, half_extents: object, *, invert: bool = False) -> FloatArray:
    """Return the points (M, 3) inside the oriented box (outside with ``invert``); see :func:`box_mask`.

    ``invert=True`` is how in-hand refinement drops the gripper's points (paper IV-C: a cuboid
    around the end effector from forward kinematics).
    """
    p = check_points("points", points, min_points=0)
    return p[box_mask(p, T_world_box, half_extents, invert=invert)]


def statistical_outlier_mask(points: object, *, k: int = 16, std_ratio: float = 2.0) -> BoolArray:
    """Return the (N,) mask of inliers: points whose mean distance to their ``k`` neighbours is at most
    ``mean + std_ratio * std`` of that statistic over the cloud.

    Raises:
        TooFewPointsError: fewer than k + 1 points.
        InputError: ``k`` < 1 or ``std_ratio`` not positive.
    """
    if not isinstance(k, int | np.integer) or k < 1:
        raise InputError("k", expected="an integer >= 1", got=repr(k))
    if not (np.isfinite(std_ratio) and std_ratio > 0.0):
        raise InputError("std_ratio", expected="a positive number", got=str(std_ratio))
    p = check_points("points", points, min_points=int(k) + 1)
    dist, _ = cKDTree(p).query(p, k=int(k) + 1)
    mean_d = dist[:, 1:].mean(axis=1)  # column 0 is the point itself
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def remove_statistical_outliers(points: object, *, k: int = 16, std_ratio: float = 2.0) -> FloatArray:
    """Return the points (M, 3) kept by :func:`statistical_outlier_mask`."""
    p = check_points("points", points, min_points=int(k) + 1 if isinstance(k, int | np.integer) else 1)
    return p[statistical_outlier_mask(p, k=k, std_ratio=std_ratio)]
