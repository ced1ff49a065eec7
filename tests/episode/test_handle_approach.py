"""The open functional hand reaches a handle grasp without touching the object first, and holds it."""

from __future__ import annotations

import numpy as np
import pytest

from regrasp.episode.agent import AgentConfig
from regrasp.episode.reference import reference_placement
from regrasp.geometry.transforms import invert
from regrasp.objects import get_category
from regrasp.planning.feasibility import PlanningWorld
from regrasp.robot import RobotModel
from regrasp.robot.hands import Hand
from regrasp.sim.world import SimWorld


@pytest.mark.parametrize(("category", "seed", "offset"), [("mug", 14, (0.0, 0.0, 0.01)),
                                                          ("watering_can", 0, (0.01, 0.0, 0.0))])
def test_an_open_hand_comes_to_a_handle_untouched_and_holds_it(category: str, seed: int,
                                                               offset: tuple[float, float, float]) -> None:
    assert AgentConfig().handle_hand == "open"
    robot = RobotModel.default()
    planning = PlanningWorld.for_robot(robot)
    inst = get_category(category).generate(seed)
    rng = np.random.default_rng(0)
    T_world_obj, _ = reference_placement(planning, inst, "right", rng=rng)
    T_goal = T_world_obj @ inst.T_obj_functional
    T_goal[:3, 3] += T_goal[:3, :3] @ np.asarray(offset)  # 1 cm off the annotated grasp, in its frame
    path: list[np.ndarray] = []
    for u in np.linspace(1.0, 0.0, 6):  # from the pregrasp 10 cm back along the approach
        T = T_goal.copy()
        T[:3, 3] -= u * 0.1 * T_goal[:3, 2]
        ik = planning.solve("right", T[None], rng=rng, seeds=path[-1][None] if path else None)
        assert ik.success[0]
        path.append(ik.q[0])
    world = SimWorld.build(robot, inst, T_world_obj)
    try:
        hand = Hand(world.robot, "right")
        world.fix_object(True)  # as the supportive hand holds it
        world.set_arm_q("right", path[0])
        world.robot.set_arm_ctrl(world.data, "right", path[0])
        hand.apply(world.data, "open")
        world.step(0.3)
        world.move({"right": np.stack([world.arm_q("right"), *path])})
        reached = invert(T_goal) @ world.robot.T_world_grasp(world.data, "right")
        assert np.linalg.norm(reached[:3, 3]) < 0.002 and not world.touching("right")
        hand.close(world.data)
        world.step(0.8)
        world.fix_object(False)
        world.step(2.0)
        assert world.touching("right") and not world.on_table()
        assert world.T_world_obj_true()[2, 3] > T_world_obj[2, 3] - 0.03  # held where it was, not dropped
    finally:
        world.close()
