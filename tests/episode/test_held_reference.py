"""The reference of the handle metric: where a hand closed at the annotated grasp holds the object."""

from __future__ import annotations

import numpy as np

from regrasp.episode.reference import held_reference
from regrasp.objects import get_category
from regrasp.planning.feasibility import PlanningWorld
from regrasp.robot import RobotModel


def test_closing_at_the_annotated_handle_grasp_sweeps_the_handle_and_holds_it_the_same_way_each_time() -> None:
    robot = RobotModel.default()
    world = PlanningWorld.for_robot(robot)
    inst = get_category("watering_can").generate(0)
    close = dict(robot.arm("right").hand.close)
    T = held_reference(robot, world, inst, "right", close=close)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    origin = np.append(inst.T_obj_functional[:3, 3], 1.0)
    moved = (T @ origin)[:3]  # the annotated grasp origin in the closed hand's grasp frame (0 for the open hand)
    # The fingers sweep the bar toward the wrist (-x) and into the palm (-z): no closed hand is at the annotation,
    # so a 2 cm tolerance against the annotation itself would fail a perfect grasp.
    assert 0.02 < np.linalg.norm(moved) < 0.07
    assert moved[0] < -0.02
    # Still in the hand: the bar stays within the hand's reach, and the result is reproducible.
    again = held_reference(robot, world, inst, "right", close=close)
    np.testing.assert_allclose(again, T, atol=1e-6)


def test_a_perfectly_placed_hand_closing_on_a_free_can_keeps_its_handle_within_the_criterion() -> None:
    # The criterion's bounds on the closed hand (regrasp.episode.handle_metric) hold for a hand placed exactly
    # at the annotated grasp and closed on a free object, the case with the largest sweep.
    from regrasp.episode.handle_metric import handle_errors
    from regrasp.episode.trial import EpisodeConfig

    robot = RobotModel.default()
    world = PlanningWorld.for_robot(robot)
    cfg = EpisodeConfig()
    close = dict(robot.arm("right").hand.close)
    for seed in (1, 7):
        inst = get_category("watering_can").generate(seed)
        h = handle_errors(held_reference(robot, world, inst, "right", close=close), inst.T_obj_functional)
        assert h.along_mm <= 1000 * cfg.handle_tolerance
        assert 20.0 < h.across_mm <= 1000 * cfg.handle_across
