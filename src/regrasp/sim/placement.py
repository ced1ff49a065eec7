"""Where an object comes to rest on the table: protocol placements are not always statically stable.

The scene protocol (:mod:`regrasp.planning.scene`) lays an object on its side with the functional
approach pointing up. For a round body that pose is often a balance point: in the simulation a lying
spray bottle may roll a quarter turn, a watering can topple off its handle, a mug roll off the table's
front edge. :func:`resting_pose` drops the object in the world (robot at home) and reports where it
settles, so that a trial can start from a pose that stays put (:meth:`SimWorld.build` at the resting
pose settles within millimetres) and a scene generator can reject placements that leave the table.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from regrasp.objects.instance import ObjectInstance
from regrasp.robot.model import RobotModel
from regrasp.sim.world import SimConfig, SimWorld
from regrasp.typing import Pose

__all__ = ["Rest", "resting_pose"]


class Rest(NamedTuple):
    """Where the object settled.

    Attributes:
        T_world_obj: (4, 4) its pose at rest (or when the time ran out).
        at_rest: it stopped moving within the time allowed.
        on_table: it ends touching the table (False: it fell off, or lies on the robot).
        moved: m, how far the object-frame origin moved.
        turned_deg: the rotation between placement and rest.
        seconds: simulated time it took.
    """

    T_world_obj: Pose
    at_rest: bool
    on_table: bool
    moved: float
    turned_deg: float
    seconds: float

    @property
    def stable(self) -> bool:
        """At rest on the table."""
        return self.at_rest and self.on_table


def resting_pose(robot: RobotModel, instance: ObjectInstance, T_world_obj: object, *,
                 config: SimConfig | None = None, max_seconds: float = 3.0) -> Rest:
    """Drop ``instance`` at ``T_world_obj`` (4, 4) in the world of ``robot`` (arms at home); return where it rests.

    Raises:
        see :meth:`SimWorld.build`.
    """
    with SimWorld.build(robot, instance, T_world_obj, config=config) as world:
        T0 = world.T_world_obj_true()
        at_rest = world.settle_object(max_seconds=max_seconds)
        T1 = world.T_world_obj_true()
        cos = (np.trace(T0[:3, :3].T @ T1[:3, :3]) - 1.0) / 2.0
        return Rest(T1, at_rest, world.on_table(), float(np.linalg.norm(T1[:3, 3] - T0[:3, 3])),
                    float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))), world.time)
