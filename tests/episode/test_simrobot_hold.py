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


def test_the_trigger_grip_closed_on_nothing_reads_as_empty_though_short_of_the_full_grips_threshold() -> None:
    """functional_empty_trigger against the robot's own hand: the grip the agent commands at a spray bottle's
    handover (index finger held on the trigger) closes on nothing to 0.91, past the trigger threshold (the agent
    then backs off instead of releasing the bottle to fall) but short of functional_empty, which would let it
    fall. (Held bottles close it at most 0.77: the evaluation's figures in the option's doc.)"""
    from types import SimpleNamespace

    from regrasp.episode.agent import AgentConfig, RegraspAgent

    robot = RobotModel.default()
    world_ns = SimpleNamespace(robot=robot, support_side=robot.arm("supportive").side,
                               functional_side=robot.arm("functional").side)
    agent = RegraspAgent(SimpleNamespace(world=world_ns, category="spray_bottle"))  # type: ignore[arg-type]
    grip = agent.functional_grip()
    cfg = AgentConfig()
    inst = get_category("spray_bottle").generate(0)
    fun = world_ns.functional_side
    T = np.eye(4)
    T[:3, 3] = (0.6, 0.4, 0.8)  # out of the hands' way
    world = SimWorld.build(robot, inst, T)
    try:
        io = SimRobot(world, robot, closed_posture=robot.make_data().qpos.copy(), closed_fraction=1.0)
        io.hand(fun, grip)
        empty = io.hand_closure(fun)
        io.hand(fun, "open")
        io.hand(fun, "close")
        full = io.hand_closure(fun)
    finally:
        world.close()
    assert cfg.functional_empty_trigger < empty < cfg.functional_empty, (empty, cfg.functional_empty_trigger)
    assert full >= cfg.functional_empty, full  # the index finger held back is what keeps the grip short of it
