"""SimRobot.hold_hand: the fingers keep where they are instead of going on to their targets."""

from __future__ import annotations

import numpy as np

from regrasp.episode.simrobot import SimRobot
from regrasp.objects import get_category
from regrasp.robot.hands import Hand
from regrasp.robot.model import RobotModel
from regrasp.sim.world import SimWorld


def test_a_held_hand_stops_closing_where_it_is() -> None:
    robot = RobotModel.default()
    inst = get_category("spray_bottle").generate(0)
    T = np.eye(4)
    T[:3, 3] = (0.6, 0.4, 0.8)  # out of the hands' way
    world = SimWorld.build(robot, inst, T)
    try:
        io = SimRobot(world, robot, closed_posture=robot.make_data().qpos.copy(), closed_fraction=1.0)
        hand = Hand(robot, "left")
        ids = np.array(list(hand.actuator_ids.values()))
        hand.apply(world.data, "close")
        world.step(0.05)  # part way: the fingers are moving
        io.hold_hand("left")
        target = world.data.ctrl[ids].copy()
        np.testing.assert_array_equal(target, world.data.actuator_length[ids])
        world.step(0.5)
        held = world.data.actuator_length[ids].copy()
        hand.apply(world.data, "close")
        world.step(0.5)
        closed = world.data.actuator_length[ids].copy()
        drift = np.abs(held - target).max()  # the momentum of the moving fingers, then they stop
        travel = np.abs(closed - held).max()  # commanded again, they go on closing
        assert drift < 0.2 * travel, (drift, travel)
    finally:
        world.close()
