"""Bounded second tries: RRT-Connect with more time, the handover search with more transforms."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import regrasp.episode.agent as agent_module
import regrasp.planning.handover as handover_module
from regrasp.episode.agent import AgentConfig, AgentFailure, AgentRun, RegraspAgent
from regrasp.episode.pipeline import PipelineConfig, RegraspPipeline
from regrasp.errors import NoFeasibleHandoverError, NoPathError
from regrasp.planning.handover import HandoverConfig
from regrasp.planning.motion import MotionConfig, MotionPlan


class _Arms:
    """A robot interface with two arms at rest, recording the paths it is told to move along."""

    def __init__(self) -> None:
        self.moved: list[dict[str, np.ndarray]] = []

    def joint_positions(self, side: str) -> np.ndarray:
        return np.zeros(7)

    def move(self, paths: dict[str, np.ndarray], *, contact: bool = False) -> None:
        self.moved.append(paths)


def _agent(config: AgentConfig) -> RegraspAgent:
    limits = {s: np.tile([-3.0, 3.0], (7, 1)) for s in ("left", "right")}
    world = SimpleNamespace(support_side="left", functional_side="right", limits=limits)
    return RegraspAgent(SimpleNamespace(world=world), config)  # type: ignore[arg-type]


def _timeouts(times: int, calls: list[float], iterations: list[int] | None = None):
    iterations = [] if iterations is None else iterations

    def plan(world, start, goal, *, config: MotionConfig, **kwargs) -> MotionPlan:
        calls.append(config.planner_time)
        iterations.append(config.planner_iterations)
        if len(calls) <= times:
            raise NoPathError("joint-space path", expected="one found by RRT-Connect within 1.0 s", got="Timeout")
        path = {s: np.stack([start[s], goal[s]]) for s in start}
        return MotionPlan(path, "rrt_connect", 0.01, 0.01)
    return plan


def test_a_timed_out_rrt_connect_is_tried_once_more_with_more_time(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[float] = []
    iterations: list[int] = []
    monkeypatch.setattr(agent_module, "plan_motion", _timeouts(1, calls, iterations))
    agent, io, run = _agent(AgentConfig(planner_retry_factor=3.0, motion=MotionConfig(planner_iterations=50))), \
        _Arms(), AgentRun()
    agent._goto(io, run, {"left": np.ones(7)}, rng=np.random.default_rng(0), what="home")  # type: ignore[arg-type]
    assert calls == [1.0, 3.0] and iterations == [50, 150] and len(io.moved) == 1
    assert any("only with 3 times its budget" in message for _, message in run.events)
    # Twice out of time: the failure names the motion; no third try.
    calls.clear()
    monkeypatch.setattr(agent_module, "plan_motion", _timeouts(2, calls))
    with pytest.raises(AgentFailure, match="home.*RRT-Connect") as exc:
        agent._goto(io, run, {"left": np.ones(7)}, rng=np.random.default_rng(0), what="home")  # type: ignore[arg-type]
    assert exc.value.reason == "motion" and calls == [1.0, 3.0]


def test_an_invalid_goal_is_not_planned_again(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []

    def invalid(*args, **kwargs):
        calls.append(1)
        raise NoPathError("goal", expected="a configuration keeping the clearance", got="held object in the table")
    monkeypatch.setattr(agent_module, "plan_motion", invalid)
    with pytest.raises(AgentFailure, match="goal"):
        _agent(AgentConfig())._goto(_Arms(), AgentRun(), {"left": np.ones(7)}, rng=np.random.default_rng(0),  # type: ignore[arg-type]
                                    what="observation pose")
    assert calls == [1]


def test_a_failed_handover_search_is_run_once_more_with_more_transforms(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[HandoverConfig] = []

    def search(world, T_world_obj, grasps, T_obj_functional, spheres, *, rng, config, held_q=None):
        seen.append(config)
        if len(seen) == 1:
            raise NoFeasibleHandoverError("handover pose", expected="a feasible candidate", got="none of 192")
        return "plan"
    monkeypatch.setattr(handover_module, "plan_handover", search)
    pipeline = RegraspPipeline.__new__(RegraspPipeline)  # the search alone: no shape space, no network
    pipeline.world, pipeline.handover_config = None, HandoverConfig()
    pipeline.config = PipelineConfig(handover_retry_factor=4)
    perceived = SimpleNamespace(T_obj_functional=np.eye(4), spheres=None)
    assert pipeline._handover(np.eye(4), [], perceived, rng=np.random.default_rng(0)) == "plan"  # type: ignore[arg-type]
    assert [c.samples_per_grasp for c in seen] == [64, 256] and seen[1].min_candidates == 4 * seen[0].min_candidates
    seen.clear()
    pipeline.config = PipelineConfig(handover_retry_factor=1)
    with pytest.raises(NoFeasibleHandoverError):
        pipeline._handover(np.eye(4), [], perceived, rng=np.random.default_rng(0))  # type: ignore[arg-type]
    assert len(seen) == 1


class _NoIK:
    """A planning world whose IK never succeeds (the grasp frame is the identity for any joints)."""

    support_side, functional_side = "left", "right"
    limits = {s: np.tile([-3.0, 3.0], (7, 1)) for s in ("left", "right")}

    def __init__(self) -> None:
        self.solves = 0

    def grasp_poses(self, side: str, q: np.ndarray) -> np.ndarray:
        T = np.tile(np.eye(4), (len(q), 1, 1))
        T[:, 0, 3] = q[:, 0]  # the first joint moves the grasp along x: pregrasp and grasp differ
        return T

    def solve(self, side, T, *, rng, seeds):
        self.solves += 1
        return SimpleNamespace(success=np.array([False]), pos_err=np.array([0.009]), rot_err=np.array([0.0]),
                               q=seeds)


class _Recorder(_Arms):
    def __init__(self) -> None:
        super().__init__()
        self.commands: list[str] = []

    def hand_width(self, side: str, width: float) -> None:
        self.commands.append("hand_width")

    def hand(self, side: str, command) -> None:
        self.commands.append("hand")


def test_an_unapproachable_supportive_grasp_is_refused_before_the_arm_moves() -> None:
    world = _NoIK()
    agent = RegraspAgent(SimpleNamespace(world=world), AgentConfig())  # type: ignore[arg-type]
    pre, grasp = np.zeros(7), np.zeros(7)
    grasp[0] = 0.1
    initial = SimpleNamespace(handover=SimpleNamespace(q_support_initial_pregrasp=pre, q_support_initial_grasp=grasp,
                                                       grasp=SimpleNamespace(width=0.05, info={})))
    io = _Recorder()
    with pytest.raises(agent_module._Untaken, match="supportive approach: no IK solution \\(9 mm off\\)"):
        agent._take(io, AgentRun(), SimpleNamespace(), initial, np.random.default_rng(0))  # type: ignore[arg-type]
    assert world.solves == 2 and io.moved == [] and io.commands == []  # forward, then back from the grasp


def test_the_next_supportive_grasp_is_planned_after_an_unapproachable_one(monkeypatch: pytest.MonkeyPatch) -> None:
    agent = _agent(AgentConfig(support_retries=2))
    excluded: list[tuple] = []
    grasps = iter(range(10))

    def perceive_and_plan(io, run, rng, exclude):
        excluded.append(exclude)
        i = next(grasps)
        T = np.eye(4)
        T[0, 3] = i
        return SimpleNamespace(), SimpleNamespace(handover=SimpleNamespace(grasp_index=i,
                                                                           grasp=SimpleNamespace(T_obj_grasp=T)))

    def take(io, run, perceived, initial, rng):
        raise agent_module._Untaken("supportive approach: no IK solution (9 mm off)")
    monkeypatch.setattr(agent, "_perceive_and_plan", perceive_and_plan)
    monkeypatch.setattr(agent, "_take", take)
    run = AgentRun()
    with pytest.raises(AgentFailure, match="no IK solution") as exc:
        agent.regrasp(_Arms(), rng=np.random.default_rng(0), run=run)  # type: ignore[arg-type]
    # Three grasps planned (two retries), each excluding the ones before; then a motion failure.
    assert exc.value.reason == "motion" and run.retries == 2 and len(excluded) == 3
    assert [len(e) for e in excluded] == [0, 1, 2] and excluded[2][1][0, 3] == 1
    assert all("supportive grasp" in line and "next candidate" in line for line in run.retry_log)


class _FreeIK(_NoIK):
    """A planning world whose IK always succeeds where it is seeded."""

    home = {"left": np.zeros(7), "right": np.zeros(7)}

    def solve(self, side, T, *, rng, seeds):
        self.solves += 1
        q = np.array(seeds, dtype=np.float64)
        q[:, 0] = T[:, 0, 3]  # the inverse of grasp_poses
        return SimpleNamespace(success=np.array([True]), pos_err=np.array([0.0]), rot_err=np.array([0.0]), q=q)


def test_a_supportive_approach_through_the_table_is_refused_before_the_arm_moves(
        monkeypatch: pytest.MonkeyPatch) -> None:
    checked: list[dict[str, np.ndarray]] = []

    def collides(world, path, **kwargs):
        checked.append(path)
        return SimpleNamespace(ok=False, blocking="arms with each other and the world at -1 mm")
    monkeypatch.setattr(agent_module, "check_path", collides)
    agent = RegraspAgent(SimpleNamespace(world=_FreeIK()), AgentConfig())  # type: ignore[arg-type]
    pre, grasp = np.zeros(7), np.zeros(7)
    grasp[0] = 0.1
    initial = SimpleNamespace(handover=SimpleNamespace(q_support_initial_pregrasp=pre, q_support_initial_grasp=grasp,
                                                       grasp=SimpleNamespace(width=0.05, info={})))
    io = _Recorder()
    perceived = SimpleNamespace(spheres=None, T_world_obj=np.eye(4))
    with pytest.raises(agent_module._Untaken, match="planned straight segment collides: arms .* -1 mm"):
        agent._take(io, AgentRun(), perceived, initial, np.random.default_rng(0))  # type: ignore[arg-type]
    # The whole planned line was checked, from the pregrasp to the grasp, the functional arm at home.
    assert len(checked) == 1 and io.moved == [] and io.commands == []
    line = checked[0]["left"]
    assert np.allclose(line[0], pre) and np.allclose(line[-1], grasp) and len(line) >= 3
    assert np.allclose(checked[0]["right"], 0.0)


def _doubtful_agent(monkeypatch: pytest.MonkeyPatch, seen_through: float) -> tuple[RegraspAgent, list[str]]:
    """An agent whose supportive hand closed past empty_closure and whose view sees ``seen_through`` of the model."""
    import regrasp.planning.view_pose as view_pose_module

    calls: list[str] = []
    world = SimpleNamespace(support_side="left", functional_side="right", home={"left": np.zeros(7),
                                                                                "right": np.zeros(7)})
    pipeline = SimpleNamespace(world=world, self_filter=lambda frame, q, timer: frame,
                               seen_in_hand=lambda frame, perceived, q, T: seen_through, config=PipelineConfig())

    def measure(*args, **kwargs):
        calls.append("measure")
        raise RuntimeError("stop: measured in hand")
    pipeline.measure_in_hand = measure
    agent = RegraspAgent(pipeline, AgentConfig(support_retries=0))  # type: ignore[arg-type]
    grasp = SimpleNamespace(T_obj_grasp=np.eye(4))
    initial = SimpleNamespace(handover=SimpleNamespace(grasp_index=0, grasp=grasp))
    perceived = SimpleNamespace(spheres=None, T_obj_functional=np.eye(4))
    monkeypatch.setattr(agent, "_perceive_and_plan", lambda io, run, rng, exclude: (perceived, initial))
    monkeypatch.setattr(agent, "_take", lambda io, run, p, i, rng: (np.eye(4), np.zeros(7)))
    monkeypatch.setattr(agent, "_holding", lambda io: False)
    monkeypatch.setattr(agent, "_goto", lambda *a, what, **k: calls.append(what))
    monkeypatch.setattr(agent, "_undo_support", lambda io, run, rng: calls.append("undo"))
    monkeypatch.setattr(view_pose_module, "plan_view_pose",
                        lambda *a, **k: SimpleNamespace(q_support=np.zeros(7)))
    return agent, calls


class _Camera(_Arms):
    def observe(self, rng):
        return "frame"

    def robot_qpos(self):
        return np.zeros(14)

    def wait(self, seconds: float) -> None:
        pass

    def hand_closure(self, side: str) -> float:
        return 0.97


@pytest.mark.parametrize("seen_through", [0.1, 0.6])  # 0.6: a can turned in the gripper, still in view
def test_a_hand_closed_past_empty_that_shows_the_object_in_view_goes_on(monkeypatch: pytest.MonkeyPatch,
                                                                        seen_through: float) -> None:
    agent, calls = _doubtful_agent(monkeypatch, seen_through=seen_through)
    run = AgentRun()
    with pytest.raises(RuntimeError, match="measured in hand"):
        agent.regrasp(_Camera(), rng=np.random.default_rng(0), run=run)  # type: ignore[arg-type]
    assert calls == ["observation pose", "measure"] and run.retries == 0
    assert any("closure 0.97, but the object is in view" in message for _, message in run.events)


def test_a_hand_closed_past_empty_that_the_view_sees_through_is_empty(monkeypatch: pytest.MonkeyPatch) -> None:
    agent, calls = _doubtful_agent(monkeypatch, seen_through=0.95)
    run = AgentRun()
    with pytest.raises(AgentFailure, match="closed on nothing after 1 grasps") as exc:
        agent.regrasp(_Camera(), rng=np.random.default_rng(0), run=run)  # type: ignore[arg-type]
    assert exc.value.reason == "support_slip" and calls == ["observation pose", "back above the table before opening"]
    assert any("the hand holds nothing" in message for _, message in run.events)
    # Without the view check the closure alone decides: no observation pose.
    agent, calls = _doubtful_agent(monkeypatch, seen_through=0.0)
    agent.config = AgentConfig(support_retries=0, empty_view_check=False)
    with pytest.raises(AgentFailure, match="closed on nothing"):
        agent.regrasp(_Camera(), rng=np.random.default_rng(0), run=AgentRun())  # type: ignore[arg-type]
    assert calls == []


def test_a_hand_the_view_finds_empty_opens_back_above_the_table_not_at_the_observation_pose(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The view can miss a held can (swung out of sight on its spout): the hand goes back to where it lifted the
    object before it opens, and opens where it is only where that move cannot be planned."""
    agent, calls = _doubtful_agent(monkeypatch, seen_through=0.95)
    agent.config = AgentConfig(support_retries=1)
    with pytest.raises(AgentFailure, match="closed on nothing after 2 grasps"):
        agent.regrasp(_Camera(), rng=np.random.default_rng(0), run=AgentRun())  # type: ignore[arg-type]
    back = "back above the table before opening"
    assert calls == ["observation pose", back, "undo", "observation pose", back]

    agent, calls = _doubtful_agent(monkeypatch, seen_through=0.95)
    agent.config = AgentConfig(support_retries=1)

    def goto(*args: object, what: str, **kwargs: object) -> None:
        calls.append(what)
        if what == back:
            raise AgentFailure("motion", "no path")
    monkeypatch.setattr(agent, "_goto", goto)
    run = AgentRun()
    with pytest.raises(AgentFailure, match="closed on nothing after 2 grasps"):
        agent.regrasp(_Camera(), rng=np.random.default_rng(0), run=run)  # type: ignore[arg-type]
    assert calls == ["observation pose", back, "undo", "observation pose", back]
    assert any("opening at the observation pose (no path)" in message for _, message in run.events)

    agent, calls = _doubtful_agent(monkeypatch, seen_through=0.95)
    agent.config = AgentConfig(support_retries=0, empty_release_low=False)
    with pytest.raises(AgentFailure, match="closed on nothing"):
        agent.regrasp(_Camera(), rng=np.random.default_rng(0), run=AgentRun())  # type: ignore[arg-type]
    assert calls == ["observation pose"]


@pytest.mark.parametrize("support_open", [True, False])
def test_the_supportive_hand_opens_fully_or_to_the_grasp_preshape_before_its_approach(
        monkeypatch: pytest.MonkeyPatch, support_open: bool) -> None:
    monkeypatch.setattr(agent_module, "check_path", lambda world, path, **kwargs: SimpleNamespace(ok=True))
    world = _FreeIK()
    world.robot = SimpleNamespace(arm=lambda side: SimpleNamespace(hand=SimpleNamespace(max_opening=0.15)))
    config = AgentConfig(support_open=support_open, support_stage=0.0)
    agent = RegraspAgent(SimpleNamespace(world=world), config)  # type: ignore[arg-type]

    def stop(*args, what, **kwargs):
        raise RuntimeError(f"stop at {what}")
    monkeypatch.setattr(agent, "_goto", stop)
    pre, grasp = np.zeros(7), np.zeros(7)
    grasp[0] = 0.1
    g = SimpleNamespace(width=0.065, info={"preshape_width": 0.085})
    initial = SimpleNamespace(handover=SimpleNamespace(q_support_initial_pregrasp=pre, q_support_initial_grasp=grasp,
                                                       grasp=g))
    widths: list[float] = []
    io = _Recorder()
    io.hand_width = lambda side, width: widths.append(width)  # type: ignore[method-assign]
    perceived = SimpleNamespace(spheres=None, T_world_obj=np.eye(4))
    with pytest.raises(RuntimeError, match="stop at supportive pregrasp"):
        agent._take(io, AgentRun(), perceived, initial, np.random.default_rng(0))  # type: ignore[arg-type]
    # Opened before the arm moves: fully (preshape_for_width adds 1 cm, up to max_opening), or to the grasp's width.
    assert io.moved == [] and widths == [pytest.approx(0.139 if support_open else 0.085)]


def test_the_supportive_hand_travels_part_closed_to_a_staging_point_opens_there_and_comes_in_straight(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from regrasp.planning.feasibility import WorldConfig

    checked: list[dict[str, np.ndarray]] = []

    def check(world, path, **kwargs):
        checked.append(path)
        return SimpleNamespace(ok=True)
    monkeypatch.setattr(agent_module, "check_path", check)
    world = _FreeIK()
    hand = SimpleNamespace(max_opening=0.15, open={"f": 0.0}, close={"f": 2.0})
    world.robot = SimpleNamespace(arm=lambda side: SimpleNamespace(hand=hand))
    agent = RegraspAgent(SimpleNamespace(world=world), AgentConfig())  # type: ignore[arg-type]
    events: list[tuple[str, object]] = []
    monkeypatch.setattr(agent, "_goto", lambda io, run, goal, *, what, **k: events.append(("goto", what)))

    def straight(io, run, goal, *, what, **kwargs):
        events.append(("straight", what))
        events.append(("to", goal["left"][-1]))
        raise RuntimeError("stop")
    monkeypatch.setattr(agent, "_straight", straight)
    pre, grasp = np.zeros(7), np.zeros(7)
    pre[0], grasp[0] = 0.02, 0.1
    g = SimpleNamespace(width=0.065, info={"preshape_width": 0.085})
    initial = SimpleNamespace(handover=SimpleNamespace(q_support_initial_pregrasp=pre, q_support_initial_grasp=grasp,
                                                       grasp=g))
    io = _Recorder()
    io.hand = lambda side, command: events.append(("hand", command))  # type: ignore[method-assign]
    io.hand_width = lambda side, width: events.append(("width", width))  # type: ignore[method-assign]
    perceived = SimpleNamespace(spheres=None, T_world_obj=np.eye(4))
    with pytest.raises(RuntimeError, match="stop"):
        agent._take(io, AgentRun(), perceived, initial, np.random.default_rng(0))  # type: ignore[arg-type]
    f = WorldConfig().support_closure
    assert [e[0] for e in events] == ["hand", "goto", "width", "straight", "to"]
    assert events[0][1] == {"f": pytest.approx(2.0 * f)}  # part closed, as the planning model has the hand
    assert events[1][1] == "supportive staging point" and events[2][1] == pytest.approx(0.139)  # then fully open
    assert events[3][1] == "supportive descent to the pregrasp" and np.allclose(events[4][1], pre)
    # Checked before anything moved: the approach line, the staging point alone, then the staging line (ending at
    # the pregrasp).
    assert len(checked) == 3 and len(checked[1]["left"]) == 1
    assert np.allclose(checked[2]["left"][0], checked[1]["left"][0]) and np.allclose(checked[2]["left"][-1], pre)
    assert len(checked[2]["left"]) >= 3


def test_a_descent_blocked_with_the_hand_fully_open_backs_up_and_comes_down_at_the_grasp_preshape_width(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(agent_module, "check_path", lambda world, path, **kwargs: SimpleNamespace(ok=True))
    world = _FreeIK()
    hand = SimpleNamespace(max_opening=0.15, open={"f": 0.0}, close={"f": 2.0})
    world.robot = SimpleNamespace(arm=lambda side: SimpleNamespace(hand=hand))
    agent = RegraspAgent(SimpleNamespace(world=world), AgentConfig())  # type: ignore[arg-type]
    events: list[tuple[str, object]] = []
    monkeypatch.setattr(agent, "_goto", lambda io, run, goal, *, what, **k: events.append(("goto", what)))
    blocked = agent_module.AgentFailure("motion", "supportive descent to the pregrasp: motion: expected every joint "
                                        "within 0.08 rad of the goal, got 0.129 rad off (blocked by a contact the "
                                        "plan did not expect)")

    def straight(io, run, goal, *, what, **kwargs):
        events.append(("straight", what))
        if what == "supportive descent to the pregrasp":
            raise blocked
        if what.endswith("(narrower)"):
            raise RuntimeError("stop")
        return goal
    monkeypatch.setattr(agent, "_straight", straight)
    pre, grasp = np.zeros(7), np.zeros(7)
    pre[0], grasp[0] = 0.02, 0.1
    g = SimpleNamespace(width=0.065, info={"preshape_width": 0.085})
    initial = SimpleNamespace(handover=SimpleNamespace(q_support_initial_pregrasp=pre, q_support_initial_grasp=grasp,
                                                       grasp=g))
    io = _Recorder()
    io.hand = lambda side, command: events.append(("hand", "stow"))  # type: ignore[method-assign]
    io.hand_width = lambda side, width: events.append(("width", width))  # type: ignore[method-assign]
    perceived = SimpleNamespace(spheres=None, T_world_obj=np.eye(4))
    run = AgentRun()
    with pytest.raises(RuntimeError, match="stop"):
        agent._take(io, run, perceived, initial, np.random.default_rng(0))  # type: ignore[arg-type]
    assert events == [("hand", "stow"), ("goto", "supportive staging point"), ("width", pytest.approx(0.139)),
                      ("straight", "supportive descent to the pregrasp"),
                      ("straight", "supportive hand back to the staging point"), ("width", pytest.approx(0.085)),
                      ("straight", "supportive descent to the pregrasp (narrower)")]
    assert run.retries == 1 and "blocked" in run.retry_log[0]

    # Blocked for another reason (the plan's own check), or already at the preshape width: the failure stands.
    other = agent_module.AgentFailure("motion", "supportive descent to the pregrasp: the straight segment collides")
    monkeypatch.setattr(agent, "_straight", lambda io, run, goal, *, what, **k: (_ for _ in ()).throw(other))
    with pytest.raises(agent_module.AgentFailure, match="collides"):
        agent._take(io, AgentRun(), perceived, initial, np.random.default_rng(0))  # type: ignore[arg-type]


def test_a_staging_point_inside_the_object_cover_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    def check(world, path, endpoint_contact=False, **kwargs):  # only the staging point alone collides
        ok = endpoint_contact or len(path["left"]) != 1
        return SimpleNamespace(ok=ok, blocking="" if ok else "object on the table with the arms at -7 mm")
    monkeypatch.setattr(agent_module, "check_path", check)
    agent = RegraspAgent(SimpleNamespace(world=_FreeIK()), AgentConfig())  # type: ignore[arg-type]
    obstacle = (None, np.eye(4))
    assert agent._staging(np.zeros(7), obstacle, np.random.default_rng(0), AgentRun()) is None
    monkeypatch.setattr(agent_module, "check_path", lambda world, path, **kwargs: SimpleNamespace(ok=True))
    assert agent._staging(np.zeros(7), obstacle, np.random.default_rng(0), AgentRun()) is not None


def test_a_pouring_tilt_is_checked_alone_at_its_goal_and_reached_no_nearer_than_the_can_starts(
        monkeypatch: pytest.MonkeyPatch) -> None:
    agent = _agent(AgentConfig())
    agent.world.home = {"left": np.zeros(7), "right": np.zeros(7)}  # type: ignore[attr-defined]
    monkeypatch.setattr(agent, "_has_trigger", lambda: False)
    monkeypatch.setattr(agent, "_grasp_pose", lambda side, q: np.eye(4))
    monkeypatch.setattr(agent, "_ik_far", lambda side, T, q, rng, what: np.full(7, float(T[0, 3])))
    goals: list[tuple[float, bool]] = []
    monkeypatch.setattr(agent, "_goto", lambda io, run, goal, *, endpoint_contact=False, **k: goals.append(
        (float(goal["right"][0]), endpoint_contact)))
    # Only the goals with the can moved out in front (x shift 0.1 m: the IK fake's first joint) are clear.
    checked: list[dict[str, np.ndarray]] = []

    def check(world, path, **kwargs):
        checked.append(path)
        assert "endpoint_contact" not in kwargs and len(path["right"]) == 1  # the goal alone, unrelaxed
        ok = path["right"][0, 0] > 0.05
        return SimpleNamespace(ok=ok, blocking="" if ok else "held object with the world at -20 mm")
    monkeypatch.setattr(agent_module, "check_path", check)
    mesh = SimpleNamespace(centroid=np.zeros(3))
    run = AgentRun(perceived=SimpleNamespace(spheres=None, mesh=mesh), T_grasp_obj_functional=np.eye(4))
    io = SimpleNamespace(joint_positions=lambda side: np.zeros(7), wait=lambda s: None)
    agent.use(io, run, rng=np.random.default_rng(0))  # type: ignore[arg-type]
    assert len(goals) == 1 and goals[0][1] is True and goals[0][0] > 0.05  # moved there, relaxed to the start
    assert len(checked) > 1 and all(p["right"][0, 0] <= 0.05 for p in checked[:-1])  # the colliding ones skipped


@pytest.mark.parametrize("retries", [0, 1])
def test_a_functional_hand_empty_at_every_attempt_puts_the_object_down_instead_of_dropping_it(
        monkeypatch: pytest.MonkeyPatch, retries: int) -> None:
    import regrasp.planning.view_pose as view_pose_module

    calls: list[str] = []
    world = SimpleNamespace(support_side="left", functional_side="right", home={"left": np.zeros(7),
                                                                                "right": np.zeros(7)})
    pipeline = SimpleNamespace(world=world, self_filter=lambda frame, q, timer: frame, config=PipelineConfig())
    pipeline.measure_in_hand = lambda *a, **k: (SimpleNamespace(T_world_obj=np.eye(4), inlier_fraction=0.9),
                                                np.eye(4))
    pipeline.handover_for_grasp = lambda *a, **k: ("grasp", "handover")
    pipeline.centre_handle = lambda *a, **k: None  # a trigger grasp: nothing to centre
    agent = RegraspAgent(pipeline, AgentConfig(support_retries=0, functional_retries=retries))  # type: ignore[arg-type]
    initial = SimpleNamespace(handover=SimpleNamespace(grasp_index=0, grasp=SimpleNamespace(T_obj_grasp=np.eye(4))))
    perceived = SimpleNamespace(spheres=None, T_obj_functional=np.eye(4), mesh=SimpleNamespace(centroid=np.zeros(3)))
    monkeypatch.setattr(agent, "_perceive_and_plan", lambda io, run, rng, exclude: (perceived, initial))
    monkeypatch.setattr(agent, "_take", lambda io, run, p, i, rng: (np.eye(4), np.ones(7)))
    monkeypatch.setattr(agent, "_holding", lambda io: True)
    monkeypatch.setattr(agent, "_goto", lambda *a, what, **k: calls.append(what))
    monkeypatch.setattr(view_pose_module, "plan_view_pose", lambda *a, **k: SimpleNamespace(q_support=np.zeros(7)))

    def handover(io, run, perceived, corr, rng, *, retry_empty=False):
        assert retry_empty  # every attempt checks the closure before the supportive hand lets go
        calls.append("handover")
        raise agent_module._EmptyHand("the functional hand closed on nothing (closure 1.00)")
    monkeypatch.setattr(agent, "_handover", handover)
    monkeypatch.setattr(agent, "_put_down", lambda io, run, q_lift, p, held, rng: calls.append(f"put down {q_lift[0]}"))
    run = AgentRun()
    with pytest.raises(AgentFailure) as failure:
        agent.regrasp(_Camera(), rng=np.random.default_rng(0), run=run)  # type: ignore[arg-type]
    assert failure.value.reason == "functional_miss" and "back on the table" in failure.value.detail
    assert calls.count("handover") == 1 + retries and calls[-1] == "put down 1.0"  # from above where it was taken
    assert run.retries == retries


def test_pouring_takes_the_full_tilt_at_a_farther_place_before_a_smaller_tilt_at_a_nearer_one(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The can's default demo trial: 49 deg was feasible where it was handed over, 70 deg only moved out in front;
    tipped 49 deg it settled back to 43 deg in the hand, short of a pour."""
    agent = _agent(AgentConfig())
    agent.world.home = {"left": np.zeros(7), "right": np.zeros(7)}  # type: ignore[attr-defined]
    monkeypatch.setattr(agent, "_has_trigger", lambda: False)
    monkeypatch.setattr(agent, "_grasp_pose", lambda side, q: np.eye(4))

    def ik(side, T, q, rng, what):  # the fake's joints: the can's shift (x, z) and its tilt (deg)
        angle = math.degrees(math.acos(np.clip((np.trace(T[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
        return np.array([T[0, 3], T[2, 3], angle, 0.0, 0.0, 0.0, 0.0])
    monkeypatch.setattr(agent, "_ik_far", ik)
    goals: list[np.ndarray] = []
    monkeypatch.setattr(agent, "_goto", lambda io, run, goal, **k: goals.append(goal["right"]))

    def check(world, path, **kwargs):  # 49 deg clear anywhere; 70 deg only moved 15 cm out and 18 cm up
        x, z, tilt = path["right"][0, :3]
        return SimpleNamespace(ok=tilt < 50.0 or (x > 0.14 and z > 0.17), blocking="held object with the world")
    monkeypatch.setattr(agent_module, "check_path", check)
    mesh = SimpleNamespace(centroid=np.zeros(3))
    run = AgentRun(perceived=SimpleNamespace(spheres=None, mesh=mesh), T_grasp_obj_functional=np.eye(4))
    io = SimpleNamespace(joint_positions=lambda side: np.zeros(7), wait=lambda s: None)
    agent.use(io, run, rng=np.random.default_rng(0))  # type: ignore[arg-type]
    assert len(goals) == 1 and goals[0][2] == pytest.approx(AgentConfig().tilt_deg) and goals[0][0] > 0.14


def test_a_put_down_whose_full_descent_has_no_ik_lowers_the_object_part_way(monkeypatch: pytest.MonkeyPatch) -> None:
    """Near the edge of the arm's reach (spray 20 @ -45: "lower onto the table: no IK solution (9 mm off)")."""
    agent = _agent(AgentConfig())
    agent.pipeline.table_z = 0.75  # type: ignore[attr-defined]
    agent.world.home = {"left": np.zeros(7), "right": np.zeros(7)}  # type: ignore[attr-defined]
    T_lift = np.eye(4)
    T_lift[2, 3] = 1.0
    monkeypatch.setattr(agent, "_goto", lambda *a, **k: None)
    monkeypatch.setattr(agent, "_grasp_pose", lambda side, q: T_lift.copy())
    monkeypatch.setattr(agent, "_undo_support", lambda io, run, rng: None)
    tried: list[float] = []

    def cartesian(side, q, T, rng, what, **kwargs):
        tried.append(round(float(T_lift[2, 3] - T[2, 3]), 3))
        if len(tried) < 3:  # the full and the three-quarter descent reach too far
            raise AgentFailure("motion", f"{what}: no IK solution (9 mm off)")
        return np.zeros((2, 7))
    monkeypatch.setattr(agent, "_cartesian", cartesian)
    lowered: list[str] = []
    monkeypatch.setattr(agent, "_straight", lambda io, run, goal, *, what, **k: lowered.append(what))
    perceived = SimpleNamespace(mesh=SimpleNamespace(vertices=np.array([[0.0, 0.0, -0.05], [0.0, 0.0, 0.05]])))
    held = SimpleNamespace(T_grasp_obj=np.eye(4))
    agent._put_down(_Arms(), AgentRun(), np.zeros(7), perceived, held, np.random.default_rng(0))  # type: ignore[arg-type]
    # the object's lowest point at 0.95 m: 0.19 m down to 1 cm above the table, then 3/4 and 1/2 of that
    assert tried == [0.19, 0.142, 0.095] and lowered == ["lower onto the table"]
    monkeypatch.setattr(agent, "_cartesian", lambda *a, **k: (_ for _ in ()).throw(
        AgentFailure("motion", "lower onto the table: no IK solution (9 mm off)")))
    with pytest.raises(AgentFailure, match="no IK solution"):
        agent._put_down(_Arms(), AgentRun(), np.zeros(7), perceived, held, np.random.default_rng(0))  # type: ignore[arg-type]
