"""The virtual depth cameras of the supportive grasp sampler (paper V-B, Fig. 7).

The paper's camera sits straight above the object's centre and looks down the world's -z axis onto
the table, so that sampled grasps lie parallel to the table (Dex-Net's depth-image grasps are parallel
to the image plane): :func:`render_top_view`. "To increase the number of sampled grasp poses, multiple
image pairs can be created with different virtual camera poses": :func:`render_view` looks at the
object along any direction (a side view gives grasps approaching horizontally).

The image is ray cast against the mesh (:class:`MeshRayCaster`), which gives metric depth, the object
mask and exact surface normals in one pass. The table plane is part of the depth image (pixels off the
object see it, or nothing: ``FAR_DEPTH``), so the sampler's palm and finger checks against the depth
image keep the hand off the table as well as off the object. The field of view is fitted to the
object's projected extent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from regrasp.errors import InputError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.geometry.transforms import invert
from regrasp.grasping.raycast import MeshRayCaster
from regrasp.typing import FloatArray

__all__ = ["FAR_DEPTH", "TopView", "render_view", "render_top_view", "view_direction"]

#: Depth of pixels that see neither the object nor the table (metres).
FAR_DEPTH = 10.0


@dataclass(frozen=True, eq=False)
class TopView:
    """A depth view of the object on the table (top-down for the paper's camera).

    Attributes:
        depth: (H, W) float64 metres along the optical axis: the object, else the table plane, else FAR_DEPTH.
        mask: (H, W) bool, pixels that see the object.
        normals_cam: (H, W, 3) float64 outward surface normals in the camera frame (zero off the object).
        intrinsics: the camera (square pixels, fx == fy).
        T_world_cam: (4, 4) camera pose (OpenCV axes; top view: z = world -z, x = world +x).
        T_obj_cam: (4, 4) camera pose in the object frame.
        table_z: world height of the table plane.
        far_depth: depth of the object's farthest point (seen or not).
    """

    depth: FloatArray
    mask: np.ndarray
    normals_cam: FloatArray
    intrinsics: CameraIntrinsics
    T_world_cam: FloatArray
    T_obj_cam: FloatArray
    table_z: float
    far_depth: float

    @property
    def table_depth(self) -> float:
        """Depth of the table at the image centre (top view: everywhere)."""
        K = self.intrinsics
        return float(self.background_at(np.array([K.cx, K.cy])))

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

    def background_at(self, uv: FloatArray) -> FloatArray:
        """Return the depth (...) of the table plane (FAR_DEPTH where the ray misses it) at pixels (..., 2)."""
        K = self.intrinsics
        uv = np.asarray(uv, dtype=np.float64)
        rays = np.stack([(uv[..., 0] - K.cx) / K.fx, (uv[..., 1] - K.cy) / K.fy, np.ones(uv.shape[:-1])], axis=-1)
        w_z = rays @ self.T_world_cam[2, :3]
        eye_z = self.T_world_cam[2, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.table_z - eye_z) / w_z
        return np.where((w_z < -1e-12) & (t > 0), np.minimum(t, FAR_DEPTH), FAR_DEPTH)

    def depth_at(self, uv: FloatArray, *, background: FloatArray | None = None) -> FloatArray:
        """Return the depth (...) at pixel coordinates (..., 2) (nearest pixel; the table outside the image).

        ``background``: (...) :meth:`background_at` of ``uv``, when the caller has it already.
        """
        return self.depth_at_components(uv[..., 0], uv[..., 1], background=background)

    def depth_at_components(self, u: FloatArray, v: FloatArray, *, background: FloatArray | None = None) -> FloatArray:
        """:meth:`depth_at` of the pixel coordinates given as two arrays (...) of u and of v."""
        H, W = self.depth.shape
        ui = np.rint(u).astype(np.int64)
        vi = np.rint(v).astype(np.int64)
        inside = (ui.view(np.uint64) < W) & (vi.view(np.uint64) < H)  # negative indices wrap to huge ones
        out = np.asarray(self.depth, dtype=np.float64).ravel().take(np.where(inside, vi * W + ui, 0))
        outside = ~inside
        if outside.any():  # the table's depth only where the image ends (per point: the values of all points)
            out[outside] = (np.asarray(background, dtype=np.float64)[outside] if background is not None
                            else self.background_at(np.stack([np.asarray(u, dtype=np.float64)[outside],
                                                              np.asarray(v, dtype=np.float64)[outside]], axis=-1)))
        return out


def view_direction(azimuth_deg: float, elevation_deg: float) -> FloatArray:
    """Return the unit viewing direction (3,) of a camera at ``azimuth`` about world z, ``elevation`` above
    the horizon, looking at the object (elevation 90: straight down)."""
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    return -np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _R_world_cam(direction: FloatArray) -> FloatArray:
    d = direction / np.linalg.norm(direction)
    if d[2] < -0.999:  # the paper's camera: x along world +x, y along world -y
        return np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    x = np.cross(d, np.array([0.0, 0.0, 1.0]))
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(d, x), d], axis=1)  # y = z x x: downwards in the image is world down


def render_view(
    caster: MeshRayCaster,
    T_world_obj: FloatArray,
    *,
    table_z: float,
    direction: FloatArray,
    image_size: int,
    camera_height: float,
    fov_margin: float,
) -> TopView:
    """Return the depth view of the caster's mesh at ``T_world_obj`` looking along ``direction`` (world, (3,)).

    Args:
        caster: ray caster of the object mesh (object frame).
        T_world_obj: (4, 4) object pose (checked by the caller).
        table_z: world height of the table plane.
        direction: viewing direction; the camera sits ``camera_height`` before the object's nearest
            extent along it, aimed at the centre of the object's bounding box.
        image_size: the image is ``image_size`` x ``image_size`` pixels.
        fov_margin: the image spans the object's projected extent times this factor.
    """
    verts_world = np.asarray(caster.mesh.vertices) @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    lo, hi = verts_world.min(axis=0), verts_world.max(axis=0)
    if lo[2] < table_z - 0.01:
        raise InputError("object pose", expected="the object on or above the table plane",
                         got=f"its lowest point {table_z - lo[2]:.3f} m below the table (z = {table_z:.3f})")
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    centre = 0.5 * (lo + hi)
    along = (verts_world - centre) @ d
    eye = centre + (along.min() - camera_height) * d
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = _R_world_cam(d)
    T_world_cam[:3, 3] = eye
    p_cam = (verts_world - eye) @ T_world_cam[:3, :3]
    slope = float(np.max(np.abs(p_cam[:, :2]) / p_cam[:, 2:3]))
    f = 0.5 * image_size / max(slope * fov_margin, 1e-6)
    c = (image_size - 1) / 2.0
    K = CameraIntrinsics(width=image_size, height=image_size, fx=f, fy=f, cx=c, cy=c)
    v, u = np.mgrid[0:image_size, 0:image_size]
    rays_cam = np.stack([(u - c) / f, (v - c) / f, np.ones(u.shape)], axis=-1).reshape(-1, 3)
    T_obj_cam = invert(T_world_obj) @ T_world_cam
    hits = caster.cast_from(T_obj_cam[:3, 3], rays_cam @ T_obj_cam[:3, :3].T,
                            cutoff=camera_height + float(np.ptp(along)) + 1.0)
    # Distance along a ray of direction (x/z, y/z, 1) normalised: depth = distance / |ray|.
    mesh_depth = np.where(hits.hit, hits.distance / np.linalg.norm(rays_cam, axis=1), np.inf)
    view = TopView(depth=np.zeros((image_size, image_size)), mask=np.zeros((image_size, image_size), dtype=bool),
                   normals_cam=np.zeros((image_size, image_size, 3)), intrinsics=K, T_world_cam=T_world_cam,
                   T_obj_cam=T_obj_cam, table_z=float(table_z), far_depth=float(p_cam[:, 2].max()))
    uv = np.stack([u, v], axis=-1).reshape(-1, 2).astype(np.float64)
    background = view.background_at(uv)
    mask = mesh_depth <= background
    view.depth[...] = np.where(mask, mesh_depth, background).reshape(image_size, image_size)
    view.mask[...] = mask.reshape(image_size, image_size)
    view.normals_cam[...] = np.where(mask[:, None], hits.normal @ T_obj_cam[:3, :3], 0.0).reshape(
        image_size, image_size, 3)
    return view


def render_top_view(
    caster: MeshRayCaster,
    T_world_obj: FloatArray,
    *,
    table_z: float,
    image_size: int,
    camera_height: float,
    fov_margin: float,
) -> TopView:
    """Return the paper's view: straight down (world -z) onto the object's centre (see :func:`render_view`)."""
    return render_view(caster, T_world_obj, table_z=table_z, direction=np.array([0.0, 0.0, -1.0]),
                       image_size=image_size, camera_height=camera_height, fov_margin=fov_margin)
