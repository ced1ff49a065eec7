"""Offscreen rendering of triangle meshes with MuJoCo: RGB, metric depth and per-mesh segmentation.

A small interface used wherever a picture or a synthetic view of meshes is needed without a robot or
physics: object previews, single-view partial clouds for benchmarks, virtual top-down views for grasp
sampling. Meshes and drawn frames sit on mocap bodies, so re-posing them needs no recompilation; the
camera is a model camera with exact pinhole intrinsics (MuJoCo's ``focal_pixel``/``principal_pixel``).

Rendering runs on the CPU through EGL/Mesa with ``MUJOCO_GL=egl``; shadows are off (they dominate
render time on llvmpipe).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from regrasp.errors import InputError, SimulationError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.typing import FloatArray, check_array

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402  (MUJOCO_GL must be set before the import)

__all__ = ["RenderMesh", "RenderFrame", "RenderResult", "MeshRenderer", "look_at", "R_MJCAM_CVCAM"]

#: Rotation taking OpenCV camera axes (x right, y down, z forward) to MuJoCo's (x right, y up, -z forward).
R_MJCAM_CVCAM = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class RenderMesh:
    """A mesh to render at ``T_world_mesh`` with colour ``rgba`` (components in [0, 1])."""

    mesh: trimesh.Trimesh
    T_world_mesh: FloatArray | None = None
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.75, 1.0)


@dataclass(frozen=True)
class RenderFrame:
    """A coordinate frame drawn as three capsules: x red, y green, z blue, each ``length`` long."""

    T_world_frame: FloatArray
    length: float = 0.05
    radius: float = 0.003


@dataclass(frozen=True)
class RenderResult:
    """One rendered view.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        depth: (H, W) float32 depth along the optical axis in metres; 0 where no mesh was hit.
        segmentation: (H, W) int32 index into the renderer's meshes; -1 for background and frames.
    """

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray


def look_at(eye: FloatArray, target: FloatArray, up: FloatArray = (0.0, 0.0, 1.0)) -> FloatArray:  # type: ignore[assignment]
    """Return ``T_world_cam`` (OpenCV axes) of a camera at ``eye`` looking at ``target``.

    ``up`` is the world direction that appears upwards in the image; it must not be parallel to the
    viewing direction.
    """
    eye = check_array("eye", eye, (3,))
    target = check_array("target", target, (3,))
    up = check_array("up", up, (3,))
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise InputError("look_at", expected="eye and target apart", got="coincident points")
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise InputError("look_at up vector", expected="not parallel to the viewing direction", got=str(up))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def _mat_to_quat_wxyz(R: FloatArray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


class MeshRenderer:
    """Renders a fixed set of meshes (poses changeable) from arbitrary camera poses.

    Args:
        intrinsics: the camera; the image has ``intrinsics.height x intrinsics.width`` pixels.
        meshes: meshes to render; their order defines the segmentation indices.
        frames: coordinate frames to draw (visible in RGB and depth, not in segmentation).
        background: RGB of the background, components in [0, 1].
        near, far: clipping distances in metres.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        *,
        meshes: Sequence[RenderMesh] = (),
        frames: Sequence[RenderFrame] = (),
        background: tuple[float, float, float] = (0.92, 0.93, 0.95),
        near: float = 0.02,
        far: float = 10.0,
    ) -> None:
        self.intrinsics = intrinsics
        self._meshes = list(meshes)
        self._frames = list(frames)
        spec = mujoco.MjSpec()
        spec.visual.quality.shadowsize = 0
        spec.visual.global_.offwidth = max(intrinsics.width, 64)
        spec.visual.global_.offheight = max(intrinsics.height, 64)
        # znear/zfar are in units of the model extent: pin the extent to 1 so they are metres.
        spec.stat.extent = 1.0
        spec.visual.map.znear = near
        spec.visual.map.zfar = far
        spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
        spec.visual.headlight.diffuse = [0.55, 0.55, 0.55]
        spec.visual.rgba.haze = [*background, 1.0]
        spec.add_texture(
            name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
            rgb1=list(background), rgb2=list(background), width=8, height=8,
        )
        for pos, direction in (((0.0, 0.0, 3.0), (0.0, 0.0, -1.0)), ((2.0, -2.0, 2.0), (-1.0, 1.0, -1.0))):
            light = spec.worldbody.add_light()
            light.pos = pos
            light.dir = direction
            light.diffuse = [0.4, 0.4, 0.4]
            light.castshadow = False

        self._mesh_geom_ids: list[int] = []
        for i, item in enumerate(self._meshes):
            vertices = np.asarray(item.mesh.vertices, dtype=np.float64)
            faces = np.asarray(item.mesh.faces, dtype=np.int32)
            if len(faces) == 0:
                raise InputError(f"render mesh {i}", expected="a mesh with faces", got="an empty mesh")
            m = spec.add_mesh()
            m.name = f"mesh{i}"
            m.uservert = vertices.reshape(-1).tolist()
            m.userface = faces.reshape(-1).tolist()
            m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            body = spec.worldbody.add_body(name=f"mesh{i}", mocap=True)
            g = body.add_geom(
                name=f"mesh{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"mesh{i}",
                rgba=list(item.rgba), contype=0, conaffinity=0, group=0,
            )
            g.mass = 1.0
        for j, frame in enumerate(self._frames):
            body = spec.worldbody.add_body(name=f"frame{j}", mocap=True)
            half = frame.length / 2.0
            for axis, rgba in enumerate(((0.9, 0.1, 0.1, 1.0), (0.1, 0.8, 0.1, 1.0), (0.1, 0.2, 0.95, 1.0))):
                fromto = np.zeros(6)
                fromto[3 + axis] = frame.length
                g = body.add_geom(
                    type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[frame.radius, half, 0], rgba=list(rgba),
                    contype=0, conaffinity=0, fromto=fromto.tolist(),
                )
                g.mass = 0.01
        cam_body = spec.worldbody.add_body(name="camera", mocap=True)
        cam = cam_body.add_camera(name="camera")
        cam.resolution = [intrinsics.width, intrinsics.height]
        # MuJoCo needs a sensor size for explicit intrinsics; its value only scales the units below.
        pixel = 1e-5
        cam.sensor_size = [intrinsics.width * pixel, intrinsics.height * pixel]
        cam.focal_pixel = [intrinsics.fx, intrinsics.fy]
        # principal_pixel is MuJoCo's offset of the image centre from the principal point (checked
        # against projections in tests/sim/test_render.py).
        cam.principal_pixel = [
            (intrinsics.width - 1) / 2.0 - intrinsics.cx,
            (intrinsics.height - 1) / 2.0 - intrinsics.cy,
        ]
        try:
            self.model = spec.compile()
        except Exception as exc:  # MuJoCo raises ValueError with its compiler message
            raise SimulationError("render scene", expected="a compilable scene", got=str(exc)) from None
        self.data = mujoco.MjData(self.model)
        self._geom_to_mesh = np.full(self.model.ngeom, -1, dtype=np.int32)
        for i in range(len(self._meshes)):
            self._geom_to_mesh[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"mesh{i}")] = i
        camera_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "camera")
        self._camera_mocap = int(self.model.body_mocapid[camera_body])
        for i, item in enumerate(self._meshes):
            self.set_mesh_pose(i, np.eye(4) if item.T_world_mesh is None else item.T_world_mesh)
        for j, frame in enumerate(self._frames):
            self._set_mocap(f"frame{j}", frame.T_world_frame)
        self._renderer = mujoco.Renderer(self.model, intrinsics.height, intrinsics.width)

    @property
    def n_meshes(self) -> int:
        """Number of meshes in the scene."""
        return len(self._meshes)

    def _set_mocap(self, body_name: str, T: FloatArray) -> None:
        T = check_array(f"pose of {body_name}", T, (4, 4))
        mocap = int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body_name)])
        self.data.mocap_pos[mocap] = T[:3, 3]
        self.data.mocap_quat[mocap] = _mat_to_quat_wxyz(T[:3, :3])

    def set_mesh_pose(self, index: int, T_world_mesh: FloatArray) -> None:
        """Place mesh ``index`` at ``T_world_mesh`` (4, 4)."""
        if not 0 <= index < len(self._meshes):
            raise InputError("mesh index", expected=f"0..{len(self._meshes) - 1}", got=str(index))
        self._set_mocap(f"mesh{index}", T_world_mesh)

    def set_frame_pose(self, index: int, T_world_frame: FloatArray) -> None:
        """Place drawn frame ``index`` at ``T_world_frame`` (4, 4)."""
        if not 0 <= index < len(self._frames):
            raise InputError("frame index", expected=f"0..{len(self._frames) - 1}", got=str(index))
        self._set_mocap(f"frame{index}", T_world_frame)

    def render(self, T_world_cam: FloatArray, *, rgb: bool = True, depth: bool = True,
               segmentation: bool = True) -> RenderResult:
        """Render the scene from a camera at ``T_world_cam`` (4, 4; OpenCV axes).

        Channels not requested come back as zero-size arrays.
        """
        T_world_cam = check_array("T_world_cam", T_world_cam, (4, 4))
        self.data.mocap_pos[self._camera_mocap] = T_world_cam[:3, 3]
        self.data.mocap_quat[self._camera_mocap] = _mat_to_quat_wxyz(T_world_cam[:3, :3] @ R_MJCAM_CVCAM)
        mujoco.mj_forward(self.model, self.data)
        r = self._renderer
        empty = np.zeros((0, 0))
        rgb_img = empty.astype(np.uint8)
        depth_img = empty.astype(np.float32)
        seg_img = empty.astype(np.int32)
        if rgb:
            r.update_scene(self.data, camera="camera")
            rgb_img = r.render().copy()
        if depth:
            r.enable_depth_rendering()
            r.update_scene(self.data, camera="camera")
            depth_img = r.render().astype(np.float32)
            r.disable_depth_rendering()
            depth_img[depth_img >= self.model.vis.map.zfar * 0.999] = 0.0
        if segmentation:
            r.enable_segmentation_rendering()
            r.update_scene(self.data, camera="camera")
            seg = r.render()
            r.disable_segmentation_rendering()
            ids, types = seg[..., 0], seg[..., 1]
            seg_img = np.full(ids.shape, -1, dtype=np.int32)
            is_geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
            seg_img[is_geom] = self._geom_to_mesh[ids[is_geom]]
        return RenderResult(rgb=rgb_img, depth=depth_img, segmentation=seg_img)

    def close(self) -> None:
        """Free the OpenGL context."""
        self._renderer.close()

    def __enter__(self) -> MeshRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
