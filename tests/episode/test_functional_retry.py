"""A functional hand closed on nothing at the handover backs off instead of letting the object fall."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from regrasp.episode.agent import AgentConfig, AgentRun, RegraspAgent, _EmptyHand
from regrasp.planning.motion import PathCheck


class _Hands:
    """A robot interface whose functional hand closes to ``closure``; records hand commands and moves."""

    def __init__(self, closure: float) -> None:
        self.closure, self.commands, self.moved = closure, [], []

    def joint_positions(self, side: str) -> np.ndarray:
        return np.zeros(7)

    def hand(self, side: str, command: object) -> None:
        self.commands.append((side, command if isinstance(command, str) else "close"))

    def hand_closure(self, side: str) -> float:
        return self.closure

    def hold_hand(self, side: str) -> None:
        self.commands.append((side, "hold"))


def _agent(monkeypatch: pytest.MonkeyPatch, io: _Hands) -> tuple[RegraspAgent, list[tuple[str, np.ndarray]]]:
    hand = SimpleNamespace(close={"right_fingers": 1.0}, open={"right_fingers": 0.0}, index_actuator=None)
    robot = SimpleNamespace(arm=lambda side: SimpleNamespace(hand=hand))
    world = SimpleNamespace(support_side="left", functional_side="right", robot=robot,
                            home={"left": np.zeros(7), "right": np.zeros(7)},
                            limits={s: np.array([[-3.0, 3.0]] * 7) for s in ("left", "right")})
    agent = RegraspAgent(SimpleNamespace(world=world, category="watering_can"), AgentConfig())  # type: ignore[arg-type]
    straight: list[tuple[str, np.ndarray]] = []
    approach = np.linspace(0.0, 1.0, 5)[:, None] * np.ones(7)  # pregrasp (zeros) -> grasp (ones)
    monkeypatch.setattr(agent, "_has_trigger", lambda: False)
    monkeypatch.setattr(agent, "_goto", lambda *a, **k: None)
    monkeypatch.setattr(agent, "_stow_check", lambda *a, **k: PathCheck(True, 0.05, -1))
    monkeypatch.setattr(agent, "_grasp_pose", lambda side, q: np.eye(4))
    monkeypatch.setattr(agent, "_cartesian", lambda side, q, T, rng, what, **k: approach)
    monkeypatch.setattr(agent, "_away_goals", lambda *a, **k: [np.eye(4)])

    def record(io_, run, goal, *, what: str, **kwargs):
        if goal is not None:
            straight.extend((what, goal[s]) for s in goal)
        return goal
    monkeypatch.setattr(agent, "_straight", record)
    return agent, straight


def _correction() -> tuple[object, object]:
    plan = SimpleNamespace(q_support=np.zeros(7), q_functional_pregrasp=np.zeros(7), q_functional=np.ones(7))
    perceived = SimpleNamespace(spheres=None)
    return perceived, SimpleNamespace(handover=plan, T_grasp_obj=np.eye(4))


def test_an_empty_functional_grasp_backs_off_along_its_approach_with_the_object_still_held(
        monkeypatch: pytest.MonkeyPatch) -> None:
    io = _Hands(closure=1.0)
    agent, straight = _agent(monkeypatch, io)
    perceived, corr = _correction()
    with pytest.raises(_EmptyHand, match="closed on nothing"):
        agent._handover(io, AgentRun(), perceived, corr, np.random.default_rng(0), retry_empty=True)  # type: ignore[arg-type]
    assert ("left", "open") not in io.commands  # the supportive hand never let go
    assert io.commands[-1] == ("right", "open")  # the functional hand opened again (the handle shape)
    what, path = straight[-1]
    assert what == "functional hand backing off"
    np.testing.assert_array_equal(path[0], np.ones(7))  # from the grasp ...
    np.testing.assert_array_equal(path[-1], np.zeros(7))  # ... back to the pregrasp


@pytest.mark.parametrize("closure, retry", [(0.9, True), (1.0, False)])
def test_a_closed_grasp_or_the_last_attempt_releases_the_supportive_hand(
        monkeypatch: pytest.MonkeyPatch, closure: float, retry: bool) -> None:
    io = _Hands(closure=closure)
    agent, straight = _agent(monkeypatch, io)
    perceived, corr = _correction()
    agent._handover(io, AgentRun(), perceived, corr, np.random.default_rng(0), retry_empty=retry)  # type: ignore[arg-type]
    assert ("left", "open") in io.commands
    assert all(what != "functional hand backing off" for what, _ in straight)


def test_the_released_supportive_hand_goes_home_in_the_planning_posture(monkeypatch: pytest.MonkeyPatch) -> None:
    from regrasp.planning.feasibility import WorldConfig

    io = _Hands(closure=0.9)
    targets: list[tuple[str, object]] = []
    io.hand = lambda side, command: targets.append((side, command))  # type: ignore[method-assign]
    agent, _ = _agent(monkeypatch, io)
    monkeypatch.setattr(agent, "_goto", lambda *a, what, **k: targets.append(("goto", what)))
    perceived, corr = _correction()
    agent._handover(io, AgentRun(), perceived, corr, np.random.default_rng(0))  # type: ignore[arg-type]
    # Released (fully open), then, clear of the object, part closed as the planning model has it, then home.
    i = targets.index(("left", "open"))
    side, stow = targets[-2]
    assert targets[-1] == ("goto", "supportive arm home") and side == "left" and len(targets) - 2 > i
    f = WorldConfig().support_closure
    assert stow == {"right_fingers": pytest.approx(f)}  # the fake hand opens at 0, closes at 1


def test_a_blocked_supportive_retreat_gives_way_to_the_functional_hand_drawing_the_object_out_until_the_hand_can_stow(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import regrasp.episode.agent as agent_module

    io = _Hands(closure=0.9)
    agent, _ = _agent(monkeypatch, io)
    tried: list[str] = []

    def cartesian(side, q, T, rng, what, **k):
        tried.append(what)
        if what == "supportive retreat":  # blocked (near the torso)
            raise agent_module.AgentFailure("motion", "supportive retreat: no IK solution (9 mm off)")
        return T[None, :3, 3]
    monkeypatch.setattr(agent, "_cartesian", cartesian)
    chosen: list[tuple[str, np.ndarray]] = []

    def straight(io_, run, goal, *, what: str, alternatives=(), **kwargs):
        if goal is not None:  # the functional approach
            return goal
        for make in alternatives:
            try:
                path = make()
            except agent_module.AgentFailure:
                continue
            chosen.extend(path.items())
            return path
        raise AssertionError("no alternative taken")
    monkeypatch.setattr(agent, "_straight", straight)
    # The stowed hand clears the object only where the functional hand is 12.5 cm or more from where it took it.
    monkeypatch.setattr(agent, "_stow_check", lambda q, held, **k: PathCheck(
        bool(np.linalg.norm(q["right"][:3]) >= 0.124), 0.0, -1 if np.linalg.norm(q["right"][:3]) >= 0.124 else 0,
        "held object"))
    perceived, corr = _correction()
    agent._handover(io, AgentRun(), perceived, corr, np.random.default_rng(0))  # type: ignore[arg-type]
    # The supportive retreat's one direction (the fake's away goal) is blocked; the withdrawals at 10 cm
    # (straight out, out and up) do not clear; the first at 12.5 cm does.
    assert tried[0] == "functional approach"
    assert tried[1:] == ["supportive retreat"] + ["functional withdrawal"] * 3
    (side, end), = chosen
    assert side == "right" and np.linalg.norm(end[-1][:3]) == pytest.approx(1.25 * agent.config.retreat)

    # Where none clears, the 10 cm withdrawal is taken.
    tried.clear()
    chosen.clear()
    monkeypatch.setattr(agent, "_stow_check", lambda q, held, **k: PathCheck(False, -0.03, 0, "held object"))
    agent._handover(io, AgentRun(), perceived, corr, np.random.default_rng(0))  # type: ignore[arg-type]
    assert tried.count("functional withdrawal") == 11  # 10 checked ones (5 distances, 2 directions), then 10 cm
    (side, end), = chosen
    assert side == "right" and np.linalg.norm(end[-1][:3]) == pytest.approx(agent.config.retreat)


@pytest.mark.parametrize("trigger", [True, False])
def test_the_supportive_fingers_stop_squeezing_as_the_hand_closes_on_a_trigger_grip(
        monkeypatch: pytest.MonkeyPatch, trigger: bool) -> None:
    io = _Hands(closure=0.9)
    agent, _ = _agent(monkeypatch, io)
    monkeypatch.setattr(agent, "_has_trigger", lambda: trigger)
    perceived, corr = _correction()
    agent._handover(io, AgentRun(), perceived, corr, np.random.default_rng(0))  # type: ignore[arg-type]
    close = io.commands.index(("right", "close"))
    if trigger:  # held just before the functional close, released after it
        assert io.commands[close - 1] == ("left", "hold") and ("left", "open") in io.commands[close:]
    else:  # a handle: the gripper keeps squeezing (held cans slipped out)
        assert ("left", "hold") not in io.commands


def test_a_trigger_grip_closed_on_nothing_squeezes_the_supportive_gripper_again_before_backing_off(
        monkeypatch: pytest.MonkeyPatch) -> None:
    io = _Hands(closure=1.0)
    agent, straight = _agent(monkeypatch, io)
    monkeypatch.setattr(agent, "_has_trigger", lambda: True)
    perceived, corr = _correction()
    with pytest.raises(_EmptyHand):
        agent._handover(io, AgentRun(), perceived, corr, np.random.default_rng(0), retry_empty=True)  # type: ignore[arg-type]
    i = io.commands.index(("left", "hold"))
    assert io.commands[i + 1:] == [("right", "close"), ("left", "close"), ("right", "preshape")]
    assert straight[-1][0] == "functional hand backing off" and ("left", "open") not in io.commands


def test_where_the_object_takes_home_the_released_supportive_arm_parks_beside_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Home refused (its palm inside the can the functional hand holds): the first pose beside home, away from the
    object, is taken; each goal only with the start's contact relaxed."""
    import regrasp.episode.agent as agent_module
    from regrasp.planning.feasibility import ObjectSpheres

    io = _Hands(closure=0.9)
    agent, _ = _agent(monkeypatch, io)
    goals: list[tuple[str, object]] = []

    def goto(io_, run, goal, *, what, endpoint_contact=False, **k):
        goals.append((what, endpoint_contact))
        if what == "supportive arm home":
            raise agent_module.AgentFailure("motion", "supportive arm home: motion goal: expected the object parts "
                                            ">= -0.015 m at the goal, got -0.0600 m (held object with the arms)")
    monkeypatch.setattr(agent, "_goto", goto)
    homes = {"left": np.array([0.3, 0.2, 1.0]), "right": np.array([0.3, -0.2, 1.0])}

    def pose(side, q):  # grasp frames: the supportive one at home, the functional one holding the object there
        T = np.eye(4)
        T[:3, 3] = homes[side]
        return T
    monkeypatch.setattr(agent, "_grasp_pose", pose)
    asked: list[np.ndarray] = []
    monkeypatch.setattr(agent, "_ik_far", lambda side, T, q, rng, what: asked.append(T[:3, 3]) or np.full(7, 0.5))
    perceived, corr = _correction()
    perceived.spheres = ObjectSpheres(np.zeros((1, 3)), np.array([0.05]))
    corr.T_grasp_obj = np.eye(4)
    corr.T_grasp_obj[:3, 3] = (0.0, -0.4, 0.0)  # handed over: the object at the functional grasp, -y of home
    agent._handover(io, AgentRun(), perceived, corr, np.random.default_rng(0))  # type: ignore[arg-type]
    assert goals[-2:] == [("supportive arm home", "start"), ("supportive arm beside home (1)", "start")]
    # 10 cm from home, away from the object (which lies toward -y of it), in the horizontal plane.
    np.testing.assert_allclose(asked[-1], homes["left"] + np.array([0.0, 0.1, 0.0]), atol=1e-9)
