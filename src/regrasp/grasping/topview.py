"""The virtual top-down depth camera of the supportive grasp sampler (paper V-B, Fig. 7).

A pinhole camera straight above the object's centre looks down the world's -z axis onto the table,
so that sampled grasps lie parallel to the table (Dex-Net's depth-image grasps are parallel to the
image plane). The image is ray cast against the mesh (:class:`MeshRayCaster`), which gives metric
depth, the object mask and exact surface normals in one pass; pixels off the object see the table
plane, as a real depth camera would. The field of view is fitted to the object's horizontal extent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from regrasp.errors import InputError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.geometry.transforms import invert
from regrasp.grasping.raycast import MeshRayCaster
from regrasp.typing import FloatArray

__all__ = ["TopView", "render_top_view"]


@dataclass(frozen=True, eq=False)
class TopView:
    """A top-down depth view of the object on the table.

    Attributes:
        depth: (H, W) float64 metres along the optical axis; the table's depth off the object.
        mask: (H, W) bool, pixels that see the object.
        normals_cam: (H, W, 3) float64 outward surface normals in the camera frame (zero off the object).
        intrinsics: the camera (square pixels, fx == fy).
        T_world_cam: (4, 4) camera pose (OpenCV axes: z = world -z, x = world +x).
        T_obj_cam: (4, 4) camera pose in the object frame.
        table_depth: depth of the table plane (metres along the optical axis).
    """

    depth: FloatArray
    mask: np.ndarray
    normals_cam: FloatArray
    intrinsics: CameraIntrinsics
    T_world_cam: FloatArray
    T_obj_cam: FloatArray
    table_depth: float

    def pixel_size(self, depth: float | FloatArray) -> float | FloatArray:
        """Return the metric size of one pixel at ``depth`` metres."""
        return np.asarray(depth) / self.intrinsics.fx

    def pixels_to_cam(self, uv: FloatArray, depth: FloatArray) -> FloatArray:
        """Return camera-frame points (..., 3) of pixel coordinates (..., 2) at depths (...)."""
        K = self.intrinsics
        z = np.asarray(depth, dtype=np.float64)
        return np.stack([(uv[..., 0] - K.cx) * z / K.fx, (uv[..., 1] - K.cy) * z / K.fy, z], axis=-1)

    def cam_to_pixels(self, p_cam: FloatArray) -> FloatArray:
        """Return pixel coordinates (..., 2) of camera-frame points (..., 3)."""
        K = self.intrinsics
        return np.stack([K.fx * p_cam[..., 0] / p_cam[..., 2] + K.cx, K.fy * p_cam[..., 1] / p_cam[..., 2] + K.cy],
                        axis=-1)

    def depth_at(self, uv: FloatArray) -> FloatArray:
        """Return the depth (...) at pixel coordinates (..., 2) (nearest pixel; the table outside the image)."""
        H, W = self.depth.shape
        u = np.rint(uv[..., 0]).astype(np.int64)
        v = np.rint(uv[..., 1]).astype(np.int64)
        inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        out = np.full(u.shape, self.table_depth)
        out[inside] = self.depth[v[inside], u[inside]]
        return out


def render_top_view(
    caster: MeshRayCaster,
    T_world_obj: FloatArray,
    *,
    table_z: float,
    image_size: int,
    camera_height: float,
    fov_margin: float,
) -> TopView:
    """Return the depth view of the caster's mesh at ``T_world_obj`` from straight above its centre.

    Args:
        caster: ray caster of the object mesh (object frame).
        T_world_obj: (4, 4) object pose (checked by the caller).
        table_z: world height of the table plane.
        image_size: the image is ``image_size`` x ``image_size`` pixels.
        camera_height: camera distance above the object's highest point.
        fov_margin: the image spans the object's horizontal extent times this factor.
    """
    verts_world = np.asarray(caster.mesh.vertices) @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    lo, hi = verts_world.min(axis=0), verts_world.max(axis=0)
    if lo[2] < table_z - 0.01:
        raise InputError("object pose", expected="the object on or above the table plane",
                         got=f"its lowest point {table_z - lo[2]:.3f} m below the table (z = {table_z:.3f})")
    centre = 0.5 * (lo + hi)
    eye = np.array([centre[0], centre[1], hi[2] + camera_height])
    # OpenCV axes: z down (world -z), x along world +x, y = z x x (world -y).
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    T_world_cam[:3, 3] = eye
    half_extent = 0.5 * float(np.max(hi[:2] - lo[:2])) * fov_margin
    # The object's top is the nearest part: fit the image to the extent there.
    f = 0.5 * image_size * camera_height / max(half_extent, 1e-3)
    c = (image_size - 1) / 2.0
    K = CameraIntrinsics(width=image_size, height=image_size, fx=f, fy=f, cx=c, cy=c)
    v, u = np.mgrid[0:image_size, 0:image_size]
    rays_cam = np.stack([(u - c) / f, (v - c) / f, np.ones(u.shape)], axis=-1).reshape(-1, 3)
    T_obj_cam = invert(T_world_obj) @ T_world_cam
    rays_obj = rays_cam @ T_obj_cam[:3, :3].T
    hits = caster.cast_from(T_obj_cam[:3, 3], rays_obj, cutoff=camera_height + (hi[2] - lo[2]) + 1.0)
    # Distance along a ray of direction (x/z, y/z, 1) normalised: depth = distance / |ray|.
    ray_norm = np.linalg.norm(rays_cam, axis=1)
    table_depth = float(eye[2] - table_z)
    depth = np.where(hits.hit, hits.distance / ray_norm, table_depth).reshape(image_size, image_size)
    depth = np.minimum(depth, table_depth)
    mask = hits.hit.reshape(image_size, image_size)
    normals_cam = (hits.normal @ T_obj_cam[:3, :3]).reshape(image_size, image_size, 3)
    return TopView(depth=depth, mask=mask, normals_cam=normals_cam, intrinsics=K, T_world_cam=T_world_cam,
                   T_obj_cam=T_obj_cam, table_depth=table_depth)
