"""Dense training targets from a labelled view, and the allocentric <-> egocentric rotation maps.

A pixel's orientation target is *allocentric*: the object's rotation relative to the viewing ray
through the object's centre, not relative to the camera axes. Two views of an object that differ only
by where it sits in the image look the same to a convolutional network but differ in egocentric
rotation; the allocentric one is what the pixels can predict. ``R_cam_obj = R_ray @ R_allo``, with
``R_ray`` the smallest rotation taking the optical axis onto the ray.

The network's outputs live on a grid of 1/``stride`` of the image; output cell (i, j) covers image
pixels [stride*i, stride*(i+1)) x [stride*j, stride*(j+1)) and stands for the image point
(stride*j + (stride-1)/2, stride*i + (stride-1)/2) (pixel centres at integers).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp.errors import ShapeError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.typing import check_array

__all__ = ["DenseTargetArrays", "ray_rotation", "allocentric_rotation", "egocentric_rotation", "dense_targets",
           "grid_to_image"]


class DenseTargetArrays(NamedTuple):
    """Numpy counterparts of :class:`regrasp.perception.losses.DenseTargets` for one image.

    labels (h, w) int64; direction (2, h, w) float32; depth (1, h, w) float32; quaternion (4, h, w) float32.
    """

    labels: np.ndarray
    direction: np.ndarray
    depth: np.ndarray
    quaternion: np.ndarray


def ray_rotation(center_cam: np.ndarray) -> np.ndarray:
    """Return (..., 3, 3) rotations taking the optical axis (0, 0, 1) onto the rays to ``center_cam`` (..., 3)."""
    c = np.asarray(center_cam, dtype=np.float64)
    d = c / np.linalg.norm(c, axis=-1, keepdims=True)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(np.broadcast_to(z, d.shape), d)
    s = np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.arctan2(s, d[..., 2:3])
    rotvec = np.where(s > 1e-12, axis / np.maximum(s, 1e-12) * angle, 0.0)
    return Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(c.shape[:-1] + (3, 3))


def allocentric_rotation(R_cam_obj: np.ndarray, center_cam: np.ndarray) -> np.ndarray:
    """Return the object's rotation relative to its viewing ray: ``R_ray^T @ R_cam_obj``."""
    return np.swapaxes(ray_rotation(center_cam), -1, -2) @ R_cam_obj


def egocentric_rotation(R_allo: np.ndarray, center_cam: np.ndarray) -> np.ndarray:
    """Return ``R_cam_obj`` from the allocentric rotation and the object's centre (camera frame)."""
    return ray_rotation(center_cam) @ R_allo


def grid_to_image(ij: np.ndarray, stride: int) -> np.ndarray:
    """Map output-grid coordinates (..., 2) as (u, v) in cells to image pixel coordinates."""
    return np.asarray(ij, dtype=np.float64) * stride + (stride - 1) / 2.0


def dense_targets(
    instance_map: np.ndarray,
    class_ids: np.ndarray,
    T_cam_centre: np.ndarray,
    intrinsics: CameraIntrinsics,
    *,
    stride: int = 4,
) -> DenseTargetArrays:
    """Return the dense targets of one image on the network's output grid.

    Args:
        instance_map: (H, W) int, the instance index per pixel, -1 for background.
        class_ids: (K,) int, the class of each instance (1.. for categories).
        T_cam_centre: (K, 4, 4) pose of each instance's centre frame in the camera frame (its origin is
            the point the direction field points at; its rotation is the object's rotation).
        intrinsics: the camera of the image.
        stride: output stride of the network (4).
    """
    instance_map = check_array("instance_map", instance_map, ("H", "W"), dtype=np.int64)
    class_ids = check_array("class_ids", class_ids, ("K",), dtype=np.int64)
    T = check_array("T_cam_centre", T_cam_centre, (len(class_ids), 4, 4))
    if instance_map.shape != intrinsics.shape:
        raise ShapeError("instance_map", expected=f"shape {intrinsics.shape}", got=f"shape {instance_map.shape}")
    h, w = instance_map.shape[0] // stride, instance_map.shape[1] // stride
    rows = (np.arange(h) * stride + stride // 2).clip(max=instance_map.shape[0] - 1)
    cols = (np.arange(w) * stride + stride // 2).clip(max=instance_map.shape[1] - 1)
    inst = instance_map[np.ix_(rows, cols)]
    labels = np.zeros((h, w), dtype=np.int64)
    direction = np.zeros((2, h, w), dtype=np.float32)
    depth = np.zeros((1, h, w), dtype=np.float32)
    quat = np.zeros((4, h, w), dtype=np.float32)
    quat[3] = 1.0
    vv, uu = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    pix = grid_to_image(np.stack([uu, vv], axis=-1), stride)
    for k in range(len(class_ids)):
        sel = inst == k
        if not sel.any():
            continue
        centre = T[k, :3, 3]
        centre_px = intrinsics.project(centre[None])[0]
        vec = centre_px[None] - pix[sel]
        vec /= np.maximum(np.linalg.norm(vec, axis=1, keepdims=True), 1e-9)
        labels[sel] = class_ids[k]
        direction[:, sel] = vec.T
        depth[0, sel] = centre[2]
        q = Rotation.from_matrix(allocentric_rotation(T[k, :3, :3], centre)).as_quat()
        quat[:, sel] = (q if q[3] >= 0 else -q)[:, None]
    return DenseTargetArrays(labels, direction, depth, quat)
