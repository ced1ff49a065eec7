"""The ground-truth functional grasp as a closed hand holds it: the reference of the handle metric.

An instance's annotated functional grasp (``T_obj_functional``) is where the *open* hand goes: for a
handle, the grasp origin on the bar's centreline. Closing the default five-finger hand does not leave
the bar there: the fingers sweep it some 35-45 mm toward the wrist and 2-11 mm into the palm (measured
on teleported, perfectly placed grasps of watering cans and mugs, gravity off), whatever the
pipeline did. Compared with the annotation itself, even a perfect grasp misses a 2 cm tolerance.

:func:`held_reference` closes the hand on the instance at its annotated grasp in a separate physics
world (gravity off, the object free, the arm holding the annotated pose) and returns where the object
then sits in the hand's grasp frame. It was the handle criterion's reference until it proved to match
no trial's physics (the supportive hand's grip holds the object while the functional hand closes); the
trial still reports the distance to it (``held_*``) for comparison, and judges a handle grasp by
:mod:`regrasp.episode.handle_metric`. The
spray bottle's trigger criterion needs no such reference: its trigger is made for the settled grasp
(``regrasp.objects.spray_bottle``), and the index fingertip is measured against the trigger itself.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from regrasp.errors import UnreachableError
from regrasp.geometry.transforms import invert
from regrasp.typing import Pose

__all__ = ["held_reference", "reference_placement", "TriggerHook", "trigger_hook"]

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


class TriggerHook(NamedTuple):
    """What a trigger grasp placed at a given aim does (:func:`trigger_hook`).

    Attributes:
        tip_to_point: (3,) the index fingertip minus the trigger point after closing, object frame (m).
        pulled: fraction of its range the trigger turned when the index finger then pulled (0..1).
    """

    tip_to_point: np.ndarray
    pulled: float


def trigger_hook(robot: Any, planning_world: Any, instance: Any, side: str, *, close: dict[str, float],
                 T_functional_aim: Pose, approach: float = 0.1, seconds: float = 0.8,
                 held: bool = False) -> TriggerHook:
    """Place the open hand at the instance's trigger grasp moved by ``T_functional_aim``, close it, pull.

    The hand comes in along its approach from ``approach`` (m) back with the object held still (as the
    supportive hand holds it), the object is let go (gravity off) and the hand closes with ``close`` (the
    index finger at its rest on the trigger), then the index finger pulls fully. This is what decides
    whether a placement error is tolerated: closing sweeps the grip toward the wrist, and the fingertip
    hooks the trigger only over a lopsided band of placements.

    Raises:
        UnreachableError: no placement lets the arm reach the grasp; InputError: the instance has no trigger.
    """
    from regrasp.errors import InputError
    from regrasp.robot.hands import Hand
    from regrasp.sim.world import SimWorld

    if instance.trigger is None:
        raise InputError(f"instance {instance.id}", expected="a category with a trigger", got="no trigger")
    rng = np.random.default_rng(0)
    T_world_obj, _ = reference_placement(planning_world, instance, side, rng=rng)
    T_aim = T_world_obj @ instance.T_obj_functional @ np.asarray(T_functional_aim, dtype=np.float64)
    targets = np.repeat(T_aim[None], 6, axis=0)
    for k, u in enumerate(np.linspace(1.0, 0.0, 6)):
        targets[k, :3, 3] -= u * approach * T_aim[:3, 2]
    path: list[np.ndarray] = []
    for T in targets:
        ik = planning_world.solve(side, T[None], rng=rng, seeds=path[-1][None] if path else None)
        if not ik.success[0]:
            raise UnreachableError(f"aimed trigger grasp of {instance.id}", expected="IK along the approach",
                                   got=f"{ik.pos_err[0] * 1000:.0f} mm off")
        path.append(ik.q[0])
    world = SimWorld.build(robot, instance, T_world_obj)
    try:
        import mujoco

        m, d = world.model, world.data
        m.opt.gravity[:] = 0.0
        hand = Hand(world.robot, side)
        world.fix_object(True)
        world.set_arm_q(side, path[0])
        world.robot.set_arm_ctrl(d, side, path[0])
        hand.apply(d, "preshape")
        mujoco.mj_forward(m, d)
        world.step(0.3)
        world.move({side: np.stack([world.arm_q(side), *path])})
        if not held:
            world.fix_object(False)
        hand.apply(d, close)
        world.step(seconds)
        if held:
            world.fix_object(False)
            world.step(0.3)
        names = list(hand.description.fingertip_sites)
        tip = hand.fingertip_positions(d)[next(i for i, n in enumerate(names) if "index" in n)]
        T = world.T_world_obj_true()
        offset = (tip - T[:3, 3]) @ T[:3, :3] - np.asarray(instance.functional_point, dtype=np.float64)
        world.set_index(side, 1.0)
        return TriggerHook(offset, float(world.trigger_fraction()))
    finally:
        world.close()

