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


class _UpOnly:
    """A planning world whose grasp frame is the identity moved along x and z by the first two joints, and whose
    IK reaches only poses no lower than the hand is (a hand down in a corner of its reach)."""

    support_side, functional_side = "left", "right"
    limits = {s: np.tile([-3.0, 3.0], (7, 1)) for s in ("left", "right")}
    home = {"left": np.zeros(7), "right": np.zeros(7)}

    def __init__(self) -> None:
        self.targets: list[np.ndarray] = []

    def grasp_poses(self, side: str, q: np.ndarray) -> np.ndarray:
        T = np.tile(np.eye(4), (len(q), 1, 1))
        T[:, 0, 3], T[:, 2, 3] = q[:, 0], q[:, 1]
        return T

    def solve(self, side, T, *, rng, seeds):
        self.targets.append(T[0].copy())
        q = np.array(seeds, dtype=np.float64)
        q[:, 0], q[:, 1] = T[:, 0, 3], T[:, 2, 3]
        ok = T[:, 2, 3] >= -1e-9
        return SimpleNamespace(success=ok, pos_err=np.where(ok, 0.0, 0.01), rot_err=np.zeros(len(T)), q=q)


class _Hand:
    def __init__(self) -> None:
        self.moved: list[dict[str, np.ndarray]] = []
        self.commands: list[str] = []

    def joint_positions(self, side: str) -> np.ndarray:
        return np.zeros(7)

    def move(self, paths: dict[str, np.ndarray], *, contact: bool = False) -> None:
        self.moved.append(paths)

    def hand(self, side: str, command) -> None:
        self.commands.append(str(command))


def test_a_released_hand_that_cannot_back_away_along_its_approach_retreats_another_way_before_it_stows(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The grasp frame's approach (z) points up here, so backing away along it, or that tilted up, goes down:
    unreachable. The hand then retreats straight up before it stows (it stowed where it was before, closing its
    fingers part way around a spray bottle it had just let go)."""
    import regrasp.episode.agent as agent_module

    monkeypatch.setattr(agent_module, "check_path", lambda world, path, **kwargs: SimpleNamespace(ok=True))
    world = _UpOnly()
    agent = RegraspAgent(SimpleNamespace(world=world, category="spray_bottle"), AgentConfig(retreat=0.1))
    events: list[str] = []
    monkeypatch.setattr(agent, "_stow", lambda io: events.append("stow"))
    monkeypatch.setattr(agent, "_goto", lambda io, run, goal, *, what, **k: events.append(what))
    io = _Hand()
    original = agent._execute

    def execute(io, path, what, *, contact=False):
        events.append(what)
        original(io, path, what, contact=contact)
    monkeypatch.setattr(agent, "_execute", execute)
    agent._undo_support(io, AgentRun(), np.random.default_rng(0))
    assert io.commands[0] == "open" and events == ["retreat after a failed grasp", "stow", "supportive arm home"]
    assert len(io.moved) == 1 and abs(io.moved[0]["left"][-1, 1] - 0.1) < 1e-9  # up by the retreat
    assert any(T[2, 3] < 0 for T in world.targets)  # the ways down were tried first
