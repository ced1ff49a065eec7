"""What a procedural generator returns, and the grasp-frame constructions shared by the generators."""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
import trimesh

from regrasp.objects.instance import HingedPart
from regrasp.objects.params import Params, ParamSpace
from regrasp.typing import Pose

__all__ = ["GeneratedShape", "Generator", "frame_from_axes", "handle_grasp_frame"]


class GeneratedShape(NamedTuple):
    """A generator's output: the object's solids and its functional-grasp ground truth (object frame)."""

    mesh: trimesh.Trimesh
    trigger: HingedPart | None
    T_obj_functional: Pose
    functional_point: np.ndarray


class Generator(Protocol):
    """A category's generator module: its parameter space and ``build(params)``."""

    PARAMS: ParamSpace

    def build(self, params: Params) -> GeneratedShape: ...


def frame_from_axes(y: np.ndarray, z: np.ndarray, origin: np.ndarray) -> Pose:
    """Return the 4x4 pose with axes ``y``, ``z`` (orthonormalised, z kept) and x = y x z at ``origin``."""
    z = np.asarray(z, dtype=np.float64) / np.linalg.norm(z)
    y = np.asarray(y, dtype=np.float64) - z * float(np.dot(y, z))
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, origin
    return T


def handle_grasp_frame(path: np.ndarray, *, toward_body: np.ndarray, bar_down: np.ndarray) -> Pose:
    """Return the power grasp around a handle bar whose centreline is ``path`` (M, 3), in the x-z plane.

    The origin is the centreline's middle point; +y runs along the bar there, signed to agree with
    ``bar_down`` (the index finger sits at the other end); +z is the bar's in-plane normal signed
    toward ``toward_body`` (the hand approaches the bar from outside, palm toward the object);
    +x = y x z, so that it points from the wrist toward the wrapped fingertips.
    """
    mid = len(path) // 2
    origin = path[mid]
    tangent = path[min(mid + 1, len(path) - 1)] - path[max(mid - 1, 0)]
    tangent /= np.linalg.norm(tangent)
    if float(tangent @ bar_down) < 0:
        tangent = -tangent
    normal = np.cross(tangent, [0.0, 1.0, 0.0])
    if float(normal @ toward_body) < 0:
        normal = -normal
    z = normal / np.linalg.norm(normal)
    y = tangent
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = np.cross(y, z), y, z, origin
    return T
