"""The robot: description (MJCF + JSON), MuJoCo model binding, hands; kinematics and collision beside them.

Planning code reads only :class:`RobotDescription` / :class:`RobotModel`, so a different robot is a
different description file. The project's robot (``RobotModel.default()``) is written by
:mod:`regrasp.robot.mjcf_builder`.
"""

from regrasp.robot.description import (
    ArmDescription,
    CameraDescription,
    CollisionSphere,
    HandDescription,
    HandOpening,
    RobotDescription,
    load_description,
)
from regrasp.robot.hands import Hand
from regrasp.robot.model import DEFAULT_DESCRIPTION, SWAPPED_DESCRIPTION, ArmIndex, RobotModel

__all__ = [
    "ArmDescription",
    "ArmIndex",
    "CameraDescription",
    "CollisionSphere",
    "DEFAULT_DESCRIPTION",
    "HandDescription",
    "HandOpening",
    "Hand",
    "RobotDescription",
    "RobotModel",
    "SWAPPED_DESCRIPTION",
    "load_description",
]
