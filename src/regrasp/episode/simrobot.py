"""The simulated robot behind :class:`regrasp.episode.interface.RobotInterface`.

:class:`SimRobot` passes the agent's commands to a :class:`regrasp.sim.world.SimWorld` and gives back
only what a real robot would measure: head camera frames, arm joint positions and finger joint
positions. The world's ground-truth queries stay on the trial's side: an optional ``monitor`` callback
runs after every action so that the trial can measure (trigger travel, tilt, slip) without the agent
seeing any of it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from regrasp.errors import ExecutionError
from regrasp.robot.model import RobotModel
from regrasp.sim.world import SimWorld
from regrasp.typing import FloatArray

__all__ = ["SimRobot"]


class SimRobot:
    """A :class:`RobotInterface` on a simulated world.

    Args:
        world: the simulated world.
        closed_posture: (nq,) qpos of the robot's model with the hands closed on nothing scaled by
            ``closed_fraction`` (the planning world's ``hand_qpos``, which the robot knows of itself).
        closed_fraction: the scale of ``closed_posture``'s finger angles.
        max_joint_speed: rad/s of every motion.
        max_tracking_error: rad; a motion that ends farther from its goal raises ExecutionError.
        monitor: called with a label ("move", "hand:<side>:<command>", "index", "wait") after every action:
            the trial's ground-truth measurements and pictures.
    """

    def __init__(self, world: SimWorld, robot: RobotModel, *, closed_posture: FloatArray, closed_fraction: float,
                 max_joint_speed: float = 1.0, max_tracking_error: float = 0.08,
                 monitor: Callable[[str], None] | None = None) -> None:
        import mujoco

        self._world = world
        self.robot = robot
        self._speed = max_joint_speed
        self._max_err = max_tracking_error
        self._monitor = monitor or (lambda label: None)
        m, wm = robot.model, world.model
        # The robot model's joints in the world's qpos (the world adds the object's joints).
        self._nq = int(m.nq)
        self._robot_adr: list[tuple[int, int, int]] = []
        world_adr = np.zeros(m.nq, dtype=np.int64)
        for j in range(m.njnt):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            wj = mujoco.mj_name2id(wm, mujoco.mjtObj.mjOBJ_JOINT, name)
            width = {0: 7, 1: 4}.get(int(m.jnt_type[j]), 1)
            a, w = int(m.jnt_qposadr[j]), int(wm.jnt_qposadr[wj])
            self._robot_adr.append((a, w, width))
            world_adr[a: a + width] = np.arange(w, w + width)
        # Finger flexion joints per hand: their closed-on-nothing angles from the robot's own model (the
        # functional hand's from a second of its servos closing on nothing: the planning posture has it
        # in its preshape).
        self._fingers: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        functional = robot.arm("functional").side
        closed_functional = _closed_on_nothing(robot, functional)
        for side in robot.arm_names:
            arm_adr = {int(a) for a in robot.arm_index(side).qpos_adr}
            adr = [int(m.jnt_qposadr[j]) for j in range(m.njnt)
                   if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or "").startswith(side + "_")
                   and int(m.jnt_type[j]) == 3 and int(m.jnt_qposadr[j]) not in arm_adr
                   and "scissor" not in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or "")]
            idx = np.array(adr, dtype=np.int64)
            q0 = np.asarray(m.qpos0[idx], dtype=np.float64)
            closed = (closed_functional[idx] if side == functional
                      else q0 + (np.asarray(closed_posture)[idx] - q0) / closed_fraction)
            self._fingers[side] = (world_adr[idx], q0, closed)

    # -------------------------------------------------------------------------------- sensing

    def observe(self, rng: np.random.Generator) -> Any:
        return self._world.render_head(rng)

    def joint_positions(self, side: str) -> FloatArray:
        return self._world.arm_q(side)

    def robot_qpos(self) -> FloatArray:
        q = np.zeros(self._nq)
        for a, w, n in self._robot_adr:
            q[a: a + n] = self._world.data.qpos[w: w + n]
        return q

    def hand_closure(self, side: str) -> float:
        a, q0, closed = self._fingers[self.robot.arm(side).side]
        span = float(np.sum(closed - q0))
        if not len(a) or abs(span) < 1e-9:
            return 0.0
        return float(np.sum(self._world.data.qpos[a] - q0) / span)

    # -------------------------------------------------------------------------------- acting

    def move(self, paths: Mapping[str, FloatArray], *, contact: bool = False) -> None:
        result = self._world.move(paths, max_joint_speed=self._speed * (0.5 if contact else 1.0))
        self._monitor("move")
        worst = max(result.final_error.values(), default=0.0)
        limit = self._max_err * (3.0 if contact else 1.0)
        if worst > limit:
            raise ExecutionError("motion", expected=f"every joint within {limit} rad of the goal",
                                 got=f"{worst:.3f} rad off", hint="blocked by a contact the plan did not expect")

    def hand(self, side: str, command: str | Mapping[str, float]) -> None:
        if isinstance(command, str):
            self._world.hand(side, command)
        else:  # explicit actuator targets (e.g. a grip that leaves the index finger on the trigger)
            from regrasp.robot.hands import Hand

            Hand(self.robot, side).apply(self._world.data, command)
            self._world.step(0.6)
        name = command if isinstance(command, str) else "targets"
        self._monitor(f"hand:{self.robot.arm(side).side}:{name}")

    def hold_hand(self, side: str) -> None:
        from regrasp.robot.hands import Hand

        hand = Hand(self.robot, side)
        data = self._world.data
        hand.apply(data, {name: float(data.actuator_length[i]) for name, i in hand.actuator_ids.items()})
        self._monitor(f"hand:{self.robot.arm(side).side}:hold")

    def hand_width(self, side: str, width: float) -> None:
        self._world.hand_width(side, width)
        self._monitor(f"hand:{self.robot.arm(side).side}:width")

    def set_index(self, side: str, fraction: float) -> None:
        self._world.set_index(side, fraction)
        self._monitor("index")

    def wait(self, seconds: float) -> None:
        self._world.step(seconds)
        self._monitor("wait")


def _closed_on_nothing(robot: RobotModel, side: str) -> FloatArray:
    """(nq,) qpos of the robot's model after ``side``'s hand closed on nothing for a second (arms at home)."""
    import mujoco

    from regrasp.robot.hands import Hand

    data = robot.make_data()
    Hand(robot, side).close(data)
    for _ in range(int(round(1.0 / robot.model.opt.timestep))):
        mujoco.mj_step(robot.model, data)
    return np.array(data.qpos, dtype=np.float64)

