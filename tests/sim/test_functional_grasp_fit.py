"""The annotated functional grasps fit the robot's five-finger hand in physics.

For each instance: the functional hand is teleported (gravity off) to ``T_world_obj @ T_obj_functional``
with its fingers open, then closed (for the spray bottle: the index finger at its rest target on the
trigger), gravity goes on and the object must stay in the hand for 2 s; the spray bottle's index finger
then pulls the trigger. Measured (one world per instance, shared by its tests):

1. no hand geom penetrates the object by more than 2 mm at the teleported, open pose;
2. closed, the object moves < 5 mm relative to the grasp frame over 2 s of gravity;
3. spray bottle: the trigger stays < 10% pulled while the index rests, and turns >= 50% of its range
   when the index closes fully;
4. spray bottle: after closing, the index fingertip lies within 1.5 cm of ``functional_point``.

Closing lets the free object settle in the hand: the fingers pull a spray bottle's grip ~35 mm along
the fingers toward the thumb (see regrasp.objects.spray_bottle); the trigger's position is made for
the pose it settles in.
"""

from __future__ import annotations

import functools
import os
from typing import NamedTuple

# Before MuJoCo's first import (regrasp.robot.collision imports it at module level): tests collected
# after this module render offscreen, which needs the backend chosen at import.
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from regrasp.episode.reference import reference_placement  # noqa: E402
from regrasp.geometry.transforms import invert  # noqa: E402
from regrasp.objects import get_category  # noqa: E402
from regrasp.planning.feasibility import PlanningWorld  # noqa: E402
from regrasp.robot import RobotModel  # noqa: E402
from regrasp.robot.hands import Hand  # noqa: E402
from regrasp.sim.world import SimWorld  # noqa: E402

#: Index finger target while it rests on the trigger, as a fraction of its range. At 0.2 the default
#: hand's index is nearly straight (0.86 rad of summed flexion): its fingertip stays 40-80 mm from
#: any trigger the wrapped grip can carry; at 0.55 it has curled round onto the trigger's face.
INDEX_REST = 0.55
SPRAY_SEEDS = (0, 1, 2)
HANDLE_CASES = [("watering_can", 0), ("watering_can", 1), ("mug", 0), ("mug", 1)]
SIDE = "right"


class Fit(NamedTuple):
    penetration_mm: float  # deepest hand-object penetration at the teleported open pose
    worst_pair: str  # the geoms of that penetration
    slip_mm: float  # motion of the grasp origin (object-fixed) relative to the grasp frame over 2 s
    rest_fraction: float  # largest trigger fraction while the index rests (after closing, after the hold)
    pulled_fraction: float  # trigger fraction with the index closed fully
    released_fraction: float  # trigger fraction with the index back at rest
    tip_mm: float  # index fingertip to functional_point after closing
    contacts: int  # hand-object contacts at the end of the hold


@functools.cache
def _robot() -> tuple[RobotModel, PlanningWorld]:
    robot = RobotModel.default()
    return robot, PlanningWorld.for_robot(robot)


def _placement(category: str, seed: int) -> tuple[object, np.ndarray, np.ndarray]:
    """The instance, an upright object pose in front of the right arm and the arm's IK solution at its grasp."""
    _, pw = _robot()
    inst = get_category(category).generate(seed)
    T, q = reference_placement(pw, inst, SIDE, rng=np.random.default_rng(0))
    return inst, T, q


def _subtree_geoms(model: mujoco.MjModel, root: int) -> set[int]:
    out = set()
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        while b not in (root, 0):
            b = int(model.body_parentid[b])
        if b == root and (model.geom_contype[g] or model.geom_conaffinity[g]):
            out.add(g)
    return out


@functools.cache
def _fit(category: str, seed: int) -> Fit:
    robot, _ = _robot()
    inst, T_world_obj, q = _placement(category, seed)
    world = SimWorld.build(robot, inst, T_world_obj)
    m, d = world.model, world.data
    gravity = m.opt.gravity.copy()
    m.opt.gravity[:] = 0.0
    hand = Hand(world.robot, SIDE)
    desc = world.robot.arm(SIDE).hand
    world.set_arm_q(SIDE, q)
    world.robot.set_arm_ctrl(d, SIDE, q)
    hand.apply(d, "open")
    mujoco.mj_forward(m, d)
    # 1. Penetration at the teleported pose, fingers open.
    hand_geoms = _subtree_geoms(m, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, desc.palm_body))
    obj_geoms = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in world.names.geoms}
    depth, pair = 0.0, ""
    for c in d.contact[: d.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        if ((g1 in hand_geoms and g2 in obj_geoms) or (g2 in hand_geoms and g1 in obj_geoms)) and -c.dist > depth:
            depth, pair = -float(c.dist), f"{m.geom(g1).name}/{m.geom(g2).name}"
    world.step(0.3)
    # Close: every finger to its "close" target, a trigger's index finger to its rest target.
    close = dict(desc.close)
    has_trigger = inst.trigger is not None
    if has_trigger:
        lo, hi = hand.index_range()
        close[desc.index_actuator] = lo + INDEX_REST * (hi - lo)
    hand.apply(d, close)
    world.step(0.8)
    rest = world.trigger_fraction()
    tips = hand.fingertip_positions(d)
    index_tip = tips[next(i for i, n in enumerate(desc.fingertip_sites) if "index" in n)]
    fp_world = (world.T_world_obj_true() @ np.append(inst.functional_point, 1.0))[:3]
    tip_mm = 1000.0 * float(np.linalg.norm(index_tip - fp_world))
    # 2. Hold under gravity: the object-fixed grasp origin, seen from the grasp frame.
    origin = inst.T_obj_functional[:3, 3]

    def origin_in_grasp() -> np.ndarray:
        T = invert(world.robot.T_world_grasp(d, SIDE)) @ world.T_world_obj_true()
        return T[:3, :3] @ origin + T[:3, 3]

    before = origin_in_grasp()
    m.opt.gravity[:] = gravity
    world.step(2.0)
    slip_mm = 1000.0 * float(np.linalg.norm(origin_in_grasp() - before))
    contacts = world.hand_contacts(SIDE)
    rest = max(rest, world.trigger_fraction())
    pulled = released = float("nan")
    if has_trigger:
        world.set_index(SIDE, 1.0)
        pulled = world.trigger_fraction()
        world.set_index(SIDE, INDEX_REST)
        released = world.trigger_fraction()
    world.close()
    return Fit(1000.0 * depth, pair, slip_mm, rest, pulled, released, tip_mm, contacts)


ALL_CASES = [("spray_bottle", s) for s in SPRAY_SEEDS] + HANDLE_CASES


@pytest.mark.parametrize(("category", "seed"), ALL_CASES)
def test_open_hand_at_the_grasp_does_not_penetrate(category: str, seed: int) -> None:
    fit = _fit(category, seed)
    assert fit.penetration_mm <= 2.0, f"{fit.worst_pair} penetrates {fit.penetration_mm:.1f} mm"


@pytest.mark.parametrize(("category", "seed"), ALL_CASES)
def test_closed_hand_holds_against_gravity(category: str, seed: int) -> None:
    fit = _fit(category, seed)
    assert fit.contacts > 0
    assert fit.slip_mm < 5.0


@pytest.mark.parametrize("seed", SPRAY_SEEDS)
def test_index_pulls_the_trigger_and_rests_on_it(seed: int) -> None:
    fit = _fit("spray_bottle", seed)
    assert fit.rest_fraction < 0.1
    assert fit.pulled_fraction >= 0.5
    assert fit.released_fraction < 0.1


@pytest.mark.parametrize("seed", SPRAY_SEEDS)
def test_index_fingertip_is_at_the_trigger_point(seed: int) -> None:
    assert _fit("spray_bottle", seed).tip_mm < 15.0
