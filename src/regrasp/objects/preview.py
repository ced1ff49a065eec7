"""Preview pictures of an instance: two views with the functional grasp frame and point drawn.

Uses the MuJoCo offscreen renderer of :mod:`regrasp.sim.render` (``MUJOCO_GL=egl`` on machines
without a display); it is imported when a picture is made, so the rest of this package never needs it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from regrasp.objects.instance import ObjectInstance

__all__ = ["render_preview", "save_preview"]

_BODY_RGBA = (0.62, 0.70, 0.82, 0.55)
_TRIGGER_RGBA = (0.95, 0.55, 0.15, 1.0)
_POINT_RGBA = (0.9, 0.1, 0.6, 1.0)
#: Directions (object frame) from which the two views look at the object: front-right-above, and side.
_VIEW_DIRECTIONS = (np.array([1.0, -1.1, 0.7]), np.array([0.12, -1.0, 0.25]))


def render_preview(instance: ObjectInstance, *, size: int = 400) -> np.ndarray:
    """Return an RGB picture (size, 2*size, 3) uint8 of ``instance`` from two directions.

    The object is grey-blue, the trigger orange, the functional point a magenta dot, and the
    functional grasp frame is drawn as x red, y green, z blue.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    from regrasp.geometry.camera import CameraIntrinsics
    from regrasp.sim.render import MeshRenderer, RenderFrame, RenderMesh

    bounds = instance.mesh.bounds
    if instance.trigger is not None:
        tb = instance.trigger.mesh.bounds
        bounds = np.stack([np.minimum(bounds[0], tb[0]), np.maximum(bounds[1], tb[1])])
    centre = bounds.mean(axis=0)
    radius = 0.5 * float(np.linalg.norm(bounds[1] - bounds[0]))
    focal = 0.5 * size / np.tan(np.radians(20.0))
    intrinsics = CameraIntrinsics(width=size, height=size, fx=focal, fy=focal, cx=0.5 * (size - 1), cy=0.5 * (size - 1))
    distance = 1.08 * radius / np.sin(np.radians(20.0))

    marker = trimesh.creation.icosphere(subdivisions=2, radius=max(0.004, 0.025 * radius))
    marker.apply_translation(instance.functional_point)
    meshes = [RenderMesh(instance.mesh, np.eye(4), _BODY_RGBA)]
    if instance.trigger is not None:
        meshes.append(RenderMesh(instance.trigger.mesh, np.eye(4), _TRIGGER_RGBA))
    meshes.append(RenderMesh(marker, np.eye(4), _POINT_RGBA))
    frame = RenderFrame(instance.T_obj_functional, length=0.45 * radius, radius=0.012 * radius)
    views = []
    with MeshRenderer(intrinsics, meshes=meshes, frames=[frame]) as renderer:
        for direction in _VIEW_DIRECTIONS:
            eye = centre + distance * direction / np.linalg.norm(direction)
            views.append(renderer.render(_camera_pose(eye, centre), depth=False, segmentation=False).rgb)
    return np.concatenate(views, axis=1)


def _camera_pose(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Return T_obj_cam (OpenCV axes: x right, y down, z forward) at ``eye`` looking at ``target``, +z_obj up."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, eye
    return T


def save_preview(instance: ObjectInstance, path: str | Path, *, size: int = 400) -> Path:
    """Render :func:`render_preview` and write it as PNG to ``path`` (atomically); returns the path."""
    from PIL import Image

    from regrasp.objects.meshio import atomic_path

    path = Path(path)
    image = Image.fromarray(render_preview(instance, size=size))
    with atomic_path(path) as tmp:
        image.save(tmp, format="PNG")
    return path
