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

from regrasp.errors import InputError
from regrasp.typing import Pose, check_array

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

    def __post_init__(self) -> None:
        object.__setattr__(self, "hinge_point", check_array("hinge_point", self.hinge_point, (3,)))
        axis = check_array("hinge_axis", self.hinge_axis, (3,))
        if abs(float(np.linalg.norm(axis)) - 1.0) > 1e-6:
            raise InputError("hinge_axis", expected="a unit vector", got=f"norm {np.linalg.norm(axis):.6g}")
        object.__setattr__(self, "hinge_axis", axis)
        lo, hi = (float(v) for v in self.range_rad)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise InputError("range_rad", expected="finite (lo, hi) with lo < hi", got=repr(self.range_rad))
        object.__setattr__(self, "range_rad", (lo, hi))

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

    def __post_init__(self) -> None:
        # NaN marks "not annotated" (user training meshes), so finiteness is not required here.
        T = check_array("T_obj_functional", self.T_obj_functional, (4, 4), finite=False)
        object.__setattr__(self, "T_obj_functional", T)
        point = check_array("functional_point", self.functional_point, (3,), finite=False)
        object.__setattr__(self, "functional_point", point)

    def meshes(self) -> list[trimesh.Trimesh]:
        """Return the main mesh and, where there is one, the trigger at rest."""
        return [self.mesh] if self.trigger is None else [self.mesh, self.trigger.mesh]
