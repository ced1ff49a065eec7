"""A grasp of one hand on an object, in the object's frame.

Grasp frame convention (DESIGN.md): origin at the grasp centre, +z the approach direction (pregrasp ->
grasp, out of the palm into the object), +x the closing direction; a pregrasp is the grasp moved back
along its -z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from regrasp.errors import InputError
from regrasp.geometry.transforms import check_pose
from regrasp.typing import check_array

__all__ = ["Grasp"]


@dataclass(frozen=True, eq=False)
class Grasp:
    """A grasp in the object frame.

    Attributes:
        T_obj_grasp: (4, 4) pose of the hand's grasp frame in the object frame.
        width: opening between the opposing contacts, metres (0 when not meaningful).
        quality: score in [0, 1], higher is better (what it measures is the sampler's to say).
        contacts_obj: (K, 3) contact points in the object frame (two for an antipodal grasp).
        info: free-form diagnostics of the sampler (JSON-able values).
    """

    T_obj_grasp: np.ndarray
    width: float = 0.0
    quality: float = 0.0
    contacts_obj: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    info: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_obj_grasp", check_pose("T_obj_grasp", self.T_obj_grasp))
        object.__setattr__(self, "contacts_obj", check_array("contacts_obj", self.contacts_obj, (None, 3)))
        if not (np.isfinite(self.width) and self.width >= 0):
            raise InputError("grasp width", expected="a finite width >= 0 (metres)", got=repr(self.width))

    def T_world_grasp(self, T_world_obj: np.ndarray) -> np.ndarray:
        """Return the grasp pose (4, 4) in the world for the object at ``T_world_obj``."""
        return check_pose("T_world_obj", T_world_obj) @ self.T_obj_grasp

    def T_obj_pregrasp(self, offset: float) -> np.ndarray:
        """Return the pregrasp: the grasp moved back by ``offset`` metres along its -z (approach) axis."""
        T = self.T_obj_grasp.copy()
        T[:3, 3] -= offset * T[:3, 2]
        return T

    def turned(self) -> Grasp:
        """Return the same grasp turned by 180 degrees about its approach axis (the paper's doubling)."""
        flip = np.diag([-1.0, -1.0, 1.0, 1.0])
        return Grasp(self.T_obj_grasp @ flip, self.width, self.quality, self.contacts_obj.copy(),
                     {**self.info, "turned": 1.0})
