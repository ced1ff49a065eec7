"""The ground-truth functional grasp as a closed hand holds it: the reference of the handle metric.

An instance's annotated functional grasp (``T_obj_functional``) is where the *open* hand goes: for a
handle, the grasp origin on the bar's centreline. Closing the default five-finger hand does not leave
the bar there: the fingers sweep it some 35-45 mm toward the wrist and 2-11 mm into the palm (measured
on teleported, perfectly placed grasps of watering cans and mugs, gravity off), whatever the
pipeline did. Compared with the annotation itself, even a perfect grasp misses a 2 cm tolerance.

:func:`held_reference` closes the hand on the instance at its annotated grasp in a separate physics
world (gravity off, the object free, the arm holding the annotated pose) and returns where the object
then sits in the hand's grasp frame; the trial compares its final grasp with that, like with like. The
spray bottle's trigger criterion needs no such reference: its trigger is made for the settled grasp
(``regrasp.objects.spray_bottle``), and the index fingertip is measured against the trigger itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from regrasp.errors import UnreachableError
from regrasp.geometry.transforms import invert
from regrasp.typing import Pose

__all__ = ["held_reference", "reference_placement"]

#: Where the object is put in front of the functional arm for the reference grasp (world, m); positions
#: and yaws are tried until IK reaches the grasp with the arm clear of the torso, the table and the other arm.
REFERENCE_XYZ = ((0.42, -0.10, 0.95), (0.45, -0.20, 0.95), (0.40, -0.05, 1.0))


def reference_placement(planning_world: Any, instance: Any, side: str, *,
                        rng: np.random.Generator) -> tuple[Pose, np.ndarray]:
    """Return (T_world_obj (4, 4) upright, q (7,)): a pose of ``instance`` whose functional grasp ``side`` reaches.

    Raises:
        UnreachableError: no tried placement lets the arm reach the grasp clear of everything.
    """
    from scipy.spatial.transform import Rotation

    other = planning_world.support_side if side == planning_world.functional_side else planning_world.functional_side
    q_other = np.asarray(planning_world.home[other], dtype=np.float64)[None]
    for xyz in REFERENCE_XYZ:
        for yaw in np.radians(np.arange(0.0, 360.0, 30.0)):
            T = np.eye(4)
            T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
            T[:3, 3] = xyz
            ik = planning_world.solve(side, (T @ instance.T_obj_functional)[None], rng=rng)
            q_pair = (q_other, ik.q[:1]) if side == planning_world.functional_side else (ik.q[:1], q_other)
            if ik.success[0] and planning_world.arm_clearance(*q_pair)[0] > 0.01:
                return T, np.asarray(ik.q[0], dtype=np.float64)
    raise UnreachableError(f"functional grasp of {instance.id}", expected="a placement in front of the arm that "
                           "reaches it", got=f"none of {len(REFERENCE_XYZ)} positions x 12 yaws")


def held_reference(robot: Any, planning_world: Any, instance: Any, side: str, *, close: dict[str, float],
                   seconds: float = 0.8) -> Pose:
    """Return T_grasp_obj (4, 4): the object in ``side``'s grasp frame after the hand closed at the annotated grasp.

    Args:
        robot: the :class:`regrasp.robot.RobotModel`.
        planning_world: its planning world (IK and clearance for the placement).
        instance: the object instance (mesh, ``T_obj_functional``).
        side: the functional arm's side.
        close: the actuator targets the agent closes the hand with (a trigger's index finger at rest).
        seconds: simulated time the closing is given.

    Raises:
        UnreachableError: no placement lets the arm reach the grasp.
    """
    from regrasp.robot.hands import Hand
    from regrasp.sim.world import SimWorld

    T_world_obj, q = reference_placement(planning_world, instance, side, rng=np.random.default_rng(0))
    world = SimWorld.build(robot, instance, T_world_obj)
    try:
        import mujoco

        m, d = world.model, world.data
        m.opt.gravity[:] = 0.0
        hand = Hand(world.robot, side)
        world.set_arm_q(side, q)
        world.robot.set_arm_ctrl(d, side, q)
        hand.apply(d, "open")
        mujoco.mj_forward(m, d)
        world.step(0.3)
        hand.apply(d, close)
        world.step(seconds)
        return invert(world.robot.T_world_grasp(d, side)) @ world.T_world_obj_true()
    finally:
        world.close()
