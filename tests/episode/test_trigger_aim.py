"""The functional hand's aim at a trigger: the index finger hooks it over a band of placement errors."""

from __future__ import annotations

import numpy as np
import pytest

from regrasp.episode.pipeline import trigger_aim_pose
from regrasp.episode.reference import trigger_hook
from regrasp.errors import ConfigError
from regrasp.objects import get_category
from regrasp.planning.feasibility import PlanningWorld
from regrasp.robot import RobotModel
from regrasp.robot.hands import Hand

#: The aim that centres the hook band (measured with trigger_hook; see PipelineConfig.trigger_aim).
CENTRED_AIM = (0.005, 0.005, -0.003, -4.0, 0.0, 0.0)


def _shift(x: float = 0.0, y: float = 0.0, rz_deg: float = 0.0) -> np.ndarray:
    return trigger_aim_pose((x, y, 0.0, 0.0, 0.0, rz_deg))


def test_the_centred_aim_hooks_the_trigger_under_placement_errors_where_the_annotation_does_not() -> None:
    robot = RobotModel.default()
    world = PlanningWorld.for_robot(robot)
    inst = get_category("spray_bottle").generate(2)
    hand = robot.arm("right").hand
    lo, hi = Hand(robot, "right").index_range()
    close = dict(hand.close)
    close[hand.index_actuator] = lo + 0.55 * (hi - lo)  # the agent's index rest (AgentConfig.index_rest)
    aim = trigger_aim_pose(CENTRED_AIM)

    def pulled(T: np.ndarray) -> float:
        return trigger_hook(robot, world, inst, "right", close=close, T_functional_aim=T).pulled

    # The annotated grasp itself lies at the band's edge: 5 mm toward the little finger and the index misses.
    assert pulled(_shift(y=-0.005)) < 0.5
    # The aim centres the band: the same error, and others of 6 mm / 5 degrees either way, still pull it.
    hook = trigger_hook(robot, world, inst, "right", close=close, T_functional_aim=aim)
    assert hook.pulled >= 0.9 and np.linalg.norm(hook.tip_to_point) < 0.015
    for error in (_shift(y=-0.005), _shift(y=0.006), _shift(x=-0.006), _shift(x=0.006), _shift(rz_deg=-5.0),
                  _shift(rz_deg=5.0)):
        assert pulled(aim @ error) >= 0.5


def test_an_aim_is_six_finite_numbers() -> None:
    np.testing.assert_allclose(trigger_aim_pose((0.0,) * 6), np.eye(4))
    T = trigger_aim_pose((0.01, 0.0, 0.0, 0.0, 0.0, 90.0))
    np.testing.assert_allclose(T[:3, 3], [0.01, 0.0, 0.0])
    np.testing.assert_allclose(T[:3, 0], [0.0, 1.0, 0.0], atol=1e-12)
    with pytest.raises(ConfigError, match="six finite numbers"):
        trigger_aim_pose((0.0, 0.0, float("nan"), 0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="six finite numbers"):
        trigger_aim_pose((0.0, 0.0))
