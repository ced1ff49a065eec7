"""What the regrasp agent needs from a robot: :class:`RobotInterface`.

A real robot plugs in by implementing this protocol (its camera driver, joint state topic, trajectory
controller and hand drivers); the simulation implements it in :class:`regrasp.episode.simrobot.SimRobot`.
Nothing here gives ground truth: the agent sees camera frames, the robot's own joint states (arms and
fingers) and its own model, exactly what :mod:`regrasp.episode.agent` is allowed to use.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import numpy as np

from regrasp.perception.frame import RGBDFrame
from regrasp.robot.model import RobotModel
from regrasp.typing import FloatArray

__all__ = ["RobotInterface"]


class RobotInterface(Protocol):
    """Sensing and acting on a two-armed robot (sides as in its description)."""

    robot: RobotModel

    def observe(self, rng: np.random.Generator) -> RGBDFrame:
        """Return a frame of the head camera (camera pose from the robot's own kinematics)."""
        ...

    def joint_positions(self, side: str) -> FloatArray:
        """Return (7,) the measured joints of arm ``side``."""
        ...

    def robot_qpos(self) -> FloatArray:
        """Return (nq,) every joint of the robot's own model (arms and fingers), as its encoders read them."""
        ...

    def hand_closure(self, side: str) -> float:
        """Return how far the hand's fingers have closed, 0 open .. 1 closed on nothing (finger joint sensors)."""
        ...

    def move(self, paths: Mapping[str, FloatArray], *, contact: bool = False) -> None:
        """Execute joint paths side -> (K, 7) (synchronised); raise ExecutionError if it cannot follow them.

        ``contact``: the motion is meant to touch the object (a grasp approach, a lift): the controller
        tolerates the larger tracking error that pushing on it causes.
        """
        ...

    def hand(self, side: str, command: str | Mapping[str, float]) -> None:
        """Command a hand ("open", "preshape", "close", a mode, or actuator targets) and wait for it."""
        ...

    def hold_hand(self, side: str) -> None:
        """Hold the hand's fingers where they are now (targets = their measured positions): the grip keeps its
        shape but stops squeezing. Takes effect at once; the next command's wait lets it act."""
        ...

    def hand_width(self, side: str, width: float) -> None:
        """Open the hand's preshape to ``width`` (m) and wait."""
        ...

    def set_index(self, side: str, fraction: float) -> None:
        """Drive the index finger alone to ``fraction`` of its range and wait."""
        ...

    def wait(self, seconds: float) -> None:
        """Hold every command for ``seconds``."""
        ...
