"""Hand commands from the robot description: open, preshape, close, grasp modes, the index finger alone.

A :class:`Hand` knows nothing about the hand's kinematics: its behaviour is the description's
actuator targets (``open``, ``preshape``, ``close``, ``modes``, ``index_actuator``), so a different hand
is a different description. Commands are ``{actuator name: target}`` mappings; ``apply`` writes one
into ``data.ctrl``; the physics does the rest (position servos with limited force squeeze what the
fingers meet)::

    hand = Hand(robot, "functional")
    hand.preshape(data)
    ...                      # move the arm to the grasp
    hand.close(data)
    hand.set_index(data, 0.9)   # pull a trigger with the index finger only
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from regrasp.errors import ConfigError, KinematicsError, UnknownNameError
from regrasp.typing import FloatArray, Pose

if TYPE_CHECKING:
    from regrasp.robot.model import RobotModel

__all__ = ["COMMANDS", "Hand"]

#: The commands every hand description provides.
COMMANDS = ("open", "preshape", "close")


class Hand:
    """The hand on arm ``arm`` (a side or a role) of ``robot``."""

    def __init__(self, robot: RobotModel, arm: str) -> None:
        import mujoco

        self.robot = robot
        self.arm = robot.arm(arm)
        self.description = self.arm.hand
        m = robot.model
        self._ids = {
            name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name) for name in self.description.actuators
        }
        self._tip_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in self.description.fingertip_sites]
        self._grasp_id = robot.arm_index(self.arm.side).grasp_site_id

    @property
    def actuator_ids(self) -> dict[str, int]:
        """The hand's actuators: name -> MuJoCo actuator id."""
        return dict(self._ids)

    @property
    def type(self) -> str:
        """The hand type named in the description."""
        return self.description.type

    @property
    def side(self) -> str:
        """The side of the arm carrying the hand."""
        return self.arm.side

    def command(self, name: str) -> dict[str, float]:
        """Return the actuator targets of command ``name`` ("open", "preshape", "close" or a mode)."""
        d = self.description
        table: dict[str, Mapping[str, float]] = {"open": d.open, "preshape": d.preshape, "close": d.close}
        if name in table:
            return dict(table[name])
        if name in d.modes:
            return dict(d.modes[name])
        raise UnknownNameError("hand command", expected=f"one of {list(table) + list(d.modes)}", got=repr(name))

    def ctrl_targets(self, name: str) -> tuple[np.ndarray, FloatArray]:
        """Return (actuator ids (K,) int, targets (K,) float64) of command ``name``."""
        cmd = self.command(name)
        return np.array([self._ids[a] for a in cmd], dtype=np.int64), np.array(list(cmd.values()), dtype=np.float64)

    def apply(self, data: Any, command: str | Mapping[str, float]) -> None:
        """Write a command (its name, or ``{actuator: target}``) into ``data.ctrl``."""
        cmd = self.command(command) if isinstance(command, str) else dict(command)
        for name, value in cmd.items():
            if name not in self._ids:
                raise UnknownNameError("hand actuator", expected=f"one of {list(self._ids)}", got=repr(name))
            if not np.isfinite(value):
                raise ConfigError(f"target of {name}", expected="a finite number", got=repr(value))
            data.ctrl[self._ids[name]] = value

    def open(self, data: Any) -> None:
        """Command the hand open."""
        self.apply(data, "open")

    def preshape(self, data: Any) -> None:
        """Command the hand's pre-grasp shape (fingers half way, thumb opposed)."""
        self.apply(data, "preshape")

    def preshape_for_width(self, data: Any, width: float, *, margin: float = 0.01) -> float:
        """Command the preshape with the hand opened to ``width + margin`` in the grasp plane.

        Uses the description's opening table; widths beyond it open the hand fully (the fingertips
        open wider than the grasp plane, up to ``max_opening``). Returns the finger target used.

        Raises:
            KinematicsError: the hand's description has no opening table.
            ConfigError: ``width`` not finite, not positive, or wider than ``max_opening``.
        """
        opening = self.description.opening
        if opening is None:
            raise KinematicsError(f"hand on arm {self.side!r}", expected="an opening table in its description",
                                  got="none")
        if not (np.isfinite(width) and 0.0 < width <= self.description.max_opening):
            raise ConfigError("grasp width", expected=f"a width in (0, {self.description.max_opening:.3f}] m",
                              got=repr(width))
        if not (np.isfinite(margin) and margin >= 0.0):
            raise ConfigError("width margin", expected="a finite margin >= 0", got=repr(margin))
        target = opening.target_for(width + margin)
        self.apply(data, {**self.command("preshape"), **{a: target for a in opening.actuators}})
        return target

    def close(self, data: Any) -> None:
        """Command the hand closed (the servos squeeze with their force limit on what they touch)."""
        self.apply(data, "close")

    def set_mode(self, data: Any, mode: str) -> None:
        """Command a grasp mode (for the gripper: "basic", "pinch", "wide")."""
        if mode not in self.description.modes:
            raise UnknownNameError("grasp mode", expected=f"one of {list(self.description.modes)}", got=repr(mode))
        self.apply(data, mode)

    @property
    def has_index(self) -> bool:
        """Whether the hand's index finger has an actuator of its own."""
        return self.description.index_actuator is not None

    def index_range(self) -> tuple[float, float]:
        """Return the (open, closed) target range of the index finger's actuator."""
        name = self._index_name()
        lo, hi = self.robot.model.actuator_ctrlrange[self._ids[name]]
        return float(lo), float(hi)

    def _index_name(self) -> str:
        name = self.description.index_actuator
        if name is None:
            raise KinematicsError(f"hand on arm {self.side!r}", expected="an index finger with its own actuator",
                                  got=f"a {self.type} without one")
        return name

    def set_index(self, data: Any, q: float) -> None:
        """Command the index finger alone to target ``q``, leaving every other actuator's target unchanged.

        ``q`` is in the index actuator's units (for the default hand: the summed flexion of the
        index finger's joints, in radians; in free space the proximal joint takes it first).

        Raises:
            KinematicsError: the hand has no separately actuated index finger.
            ConfigError: ``q`` outside the actuator's range.
        """
        name = self._index_name()
        lo, hi = self.index_range()
        if not (np.isfinite(q) and lo - 1e-9 <= q <= hi + 1e-9):
            raise ConfigError("index finger target", expected=f"a value in [{lo:.3f}, {hi:.3f}]", got=repr(q))
        data.ctrl[self._ids[name]] = float(q)

    def T_world_grasp(self, data: Any) -> Pose:
        """Return the grasp frame's pose in the world from ``data``'s kinematics."""
        return self.robot.site_pose(data, self._grasp_id)

    def fingertip_positions(self, data: Any) -> FloatArray:
        """Return the (K, 3) world positions of the fingertip sites (description order)."""
        return np.array(data.site_xpos[self._tip_ids], dtype=np.float64)
