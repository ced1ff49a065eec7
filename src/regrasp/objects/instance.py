"""One object instance: a watertight mesh in the object frame with its functional-grasp ground truth.

Object frame (every category): origin at the centre of the base the object stands on, +z up along
the standing axis, +x toward the functional front (spray nozzle, can spout, mug handle).
``T_obj_functional`` is the pose of the functional hand's grasp frame (+z approach into the object,
+x from the wrist toward the extended fingertips, +y = z x x, from the index toward the little
finger; origin on the index finger's wrap circle) in that object frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from regrasp.typing import Pose

__all__ = ["HingedPart", "ObjectInstance"]


@dataclass(frozen=True, eq=False)
class HingedPart:
    """A separately moving, watertight part (the spray bottle's trigger), in the object frame at rest.

    Attributes:
        mesh: the part's closed mesh, metres, object frame, at the rest angle 0.
        hinge_point: (3,) float64, a point on the hinge axis.
        hinge_axis: (3,) float64 unit vector; a positive angle (right-hand rule) pulls the part.
        range_rad: (lo, hi) joint range; lo = 0 is the rest pose, hi fully pulled.
    """

    mesh: trimesh.Trimesh
    hinge_point: np.ndarray
    hinge_axis: np.ndarray
    range_rad: tuple[float, float]

    def transform_at(self, angle: float) -> Pose:
        """Return the 4x4 motion (object frame) that takes the part from rest to ``angle`` rad."""
        from scipy.spatial.transform import Rotation

        R = Rotation.from_rotvec(float(angle) * self.hinge_axis).as_matrix()
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = self.hinge_point - R @ self.hinge_point
        return T

    def mesh_at(self, angle: float) -> trimesh.Trimesh:
        """Return a copy of the part's mesh rotated about the hinge by ``angle`` rad."""
        moved = self.mesh.copy()
        moved.apply_transform(self.transform_at(angle))
        return moved


@dataclass(frozen=True, eq=False)
class ObjectInstance:
    """A generated or loaded object of a category, with exact ground truth of its functional grasp.

    Attributes:
        id: unique name, also the file stem on disk (``spray_bottle_000042``).
        category: category name.
        mesh: watertight trimesh, metres, object frame (see module docstring).
        T_obj_functional: (4, 4) pose of the functional hand's grasp frame in the object frame.
        functional_point: (3,) the trigger contact point (spray bottle: on the trigger's front face)
            or the handle grasp centre (on the handle bar's centreline).
        trigger: the hinged trigger part, or None for categories without one.
        params: the generator parameters (empty for user meshes).
        seed: the seed the instance was generated from; None for the canonical and user meshes.
    """

    id: str
    category: str
    mesh: trimesh.Trimesh
    T_obj_functional: Pose
    functional_point: np.ndarray
    trigger: HingedPart | None = None
    params: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None

    def meshes(self) -> list[trimesh.Trimesh]:
        """Return the main mesh and, where there is one, the trigger at rest."""
        return [self.mesh] if self.trigger is None else [self.mesh, self.trigger.mesh]
