"""When the agent moves the object on the table (AgentConfig.repositions), and when it does not."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from regrasp.episode.agent import AgentConfig, AgentFailure, AgentRun, RegraspAgent
from regrasp.errors import NoSupportGraspError
from regrasp.grasping.support import SAMPLING


def _agent(config: AgentConfig, failures: list[NoSupportGraspError], moved: list[str],
           category: str = "spray_bottle") -> RegraspAgent:
    """An agent whose planning fails with ``failures`` in turn and whose moves of the object are recorded."""
    world = SimpleNamespace(support_side="left", functional_side="right")
    agent = RegraspAgent(SimpleNamespace(world=world, category=category), config)

    def perceive_and_plan(io, run, rng, exclude):
        run.perceived = "the object as perceived"
        exc = failures.pop(0)
        raise AgentFailure("no_support_grasp", str(exc), cause=exc)

    def reposition(io, run, perceived, cause, rng):
        moved.append(cause.detail)

    agent._perceive_and_plan = perceive_and_plan
    agent._reposition = reposition
    return agent


def _overlap() -> NoSupportGraspError:
    return NoSupportGraspError("supportive grasps", expected="a hand clear of the functional hand",
                               got="2 candidates apart from the functional grasp, each hand overlapping it")


def test_a_plan_without_a_grasp_clear_of_the_functional_hand_moves_the_object_once_then_fails() -> None:
    moved: list[str] = []
    agent = _agent(AgentConfig(repositions=1), [_overlap(), _overlap()], moved)
    with pytest.raises(AgentFailure, match="overlapping") as exc:
        agent.regrasp(SimpleNamespace(), rng=np.random.default_rng(0), run=AgentRun())
    assert exc.value.reason == "no_support_grasp" and len(moved) == 1 and "overlapping" in moved[0]


def test_no_move_where_the_sampler_found_no_grasp_at_all_the_option_is_off_or_for_a_mug() -> None:
    none = NoSupportGraspError(SAMPLING, expected="at least one grasp in force closure", got="none survived")
    moved: list[str] = []
    with pytest.raises(AgentFailure, match="none survived"):
        _agent(AgentConfig(repositions=1), [none], moved).regrasp(
            SimpleNamespace(), rng=np.random.default_rng(0), run=AgentRun())
    with pytest.raises(AgentFailure, match="overlapping"):
        _agent(AgentConfig(repositions=0), [_overlap()], moved).regrasp(
            SimpleNamespace(), rng=np.random.default_rng(0), run=AgentRun())
    # A mug's body grasps overlap the functional hand however it is turned.
    with pytest.raises(AgentFailure, match="overlapping"):
        _agent(AgentConfig(repositions=1), [_overlap()], moved, "mug").regrasp(
            SimpleNamespace(), rng=np.random.default_rng(0), run=AgentRun())
    assert moved == []
