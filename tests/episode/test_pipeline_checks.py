"""Pipeline checks: whether the view shows the object in the hand; registration candidates per category."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from regrasp.episode.pipeline import RegraspPipeline
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.perception.frame import RGBDFrame


def _pipeline() -> SimpleNamespace:
    """The parts of a pipeline seen_in_hand uses: the supportive grasp frame 0.6 m in front of the camera."""
    def grasp_poses(side: str, q: np.ndarray) -> np.ndarray:
        T = np.tile(np.eye(4), (len(q), 1, 1))
        T[:, 2, 3] = 0.6
        return T
    return SimpleNamespace(world=SimpleNamespace(support_side="left", grasp_poses=grasp_poses))


def _frame(depth_m: float) -> RGBDFrame:
    K = CameraIntrinsics.kinect_v2(scale=0.25)
    depth = np.full((K.height, K.width), depth_m, dtype=np.float32)
    return RGBDFrame(np.zeros((K.height, K.width, 3), dtype=np.uint8), depth, K, np.eye(4))


def test_an_object_where_the_hand_should_hold_it_is_seen_and_an_empty_hand_is_seen_through() -> None:
    rng = np.random.default_rng(0)
    ball = rng.normal(size=(500, 3))
    ball *= 0.04 / np.linalg.norm(ball, axis=1, keepdims=True)  # a 4 cm ball around the grasp centre
    perceived = SimpleNamespace(model_points=ball)
    pipe = _pipeline()
    # The camera (world = camera frame, looking along +z) sees a surface at the ball's front: nothing of the
    # ball lies in free space in front of the readings.
    held = RegraspPipeline.seen_in_hand(pipe, _frame(0.56), perceived, np.zeros(7), np.eye(4))  # type: ignore[arg-type]
    # It sees the wall 2 m away through where the ball should be: all of it in free space.
    empty = RegraspPipeline.seen_in_hand(pipe, _frame(2.0), perceived, np.zeros(7), np.eye(4))  # type: ignore[arg-type]
    assert held == 0.0 and empty == 1.0
    # Half a ball's depth behind its front face (the surface at the centre): its front half is in free space.
    half = RegraspPipeline.seen_in_hand(pipe, _frame(0.6), perceived, np.zeros(7), np.eye(4))  # type: ignore[arg-type]
    assert 0.2 < half < 0.6


def test_registration_candidates_default_per_category_and_an_explicit_count_wins() -> None:
    from regrasp.episode.pipeline import REGISTRATION_CANDIDATES, PipelineConfig

    def count(category: str, n: int) -> int:
        pipe = SimpleNamespace(category=category, config=PipelineConfig(registration_candidates=n))
        return RegraspPipeline.registration_candidates.fget(pipe)  # type: ignore[attr-defined]
    assert count("spray_bottle", 0) == REGISTRATION_CANDIDATES["spray_bottle"] == 2
    assert count("watering_can", 0) == count("mug", 0) == 4
    assert count("spray_bottle", 3) == 3


def test_a_retry_leaves_the_failed_grasps_out_of_the_sampling_itself(monkeypatch) -> None:
    """The sampler is told the failed grasps (it then selects others), and nothing near one is planned."""
    import regrasp.grasping.support as support_module
    import regrasp.planning.view_pose as view_pose_module
    from regrasp.episode.pipeline import StageTimer
    from regrasp.grasping.grasp import Grasp

    seen: dict[str, object] = {}
    near, far = np.eye(4), np.eye(4)
    near[0, 3], far[0, 3] = 0.01, 0.1

    def sample(mesh, T_world_obj, **kwargs):
        seen.update(kwargs)
        return SimpleNamespace(grasps=[Grasp(near), Grasp(far)])
    monkeypatch.setattr(support_module, "sample_support_grasps", sample)
    monkeypatch.setattr(view_pose_module, "plan_view_pose", lambda *a, **k: "view")
    planned: list[list[Grasp]] = []
    world = SimpleNamespace(support_shoulder=None, grasp_poses=None)
    pipe = SimpleNamespace(world=world, table_z=0.8, gripper=None, config=SimpleNamespace(plan_resamples=0),
                           category="spray_bottle", _handover=lambda T, grasps, perceived, rng: planned.append(grasps)
                           or SimpleNamespace(grasp=grasps[0]))
    import regrasp.planning.support_reach as reach_module
    monkeypatch.setattr(reach_module, "SupportReach", lambda world, T_world_functional: "reach")
    perceived = SimpleNamespace(mesh=None, T_world_obj=np.eye(4), T_obj_functional=np.eye(4), spheres=None)
    failed = np.eye(4)
    RegraspPipeline.plan_initial(pipe, perceived, rng=np.random.default_rng(0), timer=StageTimer(),  # type: ignore[arg-type]
                                 exclude=(failed,), exclude_radius=0.025)
    assert np.allclose(seen["exclude_obj"], failed[None]) and seen["exclude_radius"] == 0.025
    # The category's sampler rules (SUPPORT_RULES) reach the sampler: a spray bottle's thin parts are a last resort.
    assert seen["config"].min_part_width == 0.035 and seen["config"].min_closure_rate == 0.5
    assert [g.T_obj_grasp[0, 3] for g in planned[0]] == [0.1]
    # A first plan excludes nothing.
    RegraspPipeline.plan_initial(pipe, perceived, rng=np.random.default_rng(0), timer=StageTimer())  # type: ignore[arg-type]
    assert seen["exclude_obj"] is None and len(planned[1]) == 2


def test_a_failed_plan_is_sampled_again_from_a_fresh_stream(monkeypatch) -> None:
    """plan_initial resamples after NoSupportGrasp / NoFeasibleHandover up to plan_resamples times, each attempt
    from a stream of its own (the first from the caller's), and raises the last failure when none plans."""
    import regrasp.grasping.support as support_module
    import regrasp.planning.support_reach as reach_module
    import regrasp.planning.view_pose as view_pose_module
    from regrasp.episode.pipeline import StageTimer
    from regrasp.errors import NoFeasibleHandoverError, NoSupportGraspError
    from regrasp.grasping.grasp import Grasp

    streams: list[np.random.Generator] = []
    outcomes: list[str] = []

    def sample(mesh, T_world_obj, *, rng, **kwargs):
        streams.append(rng)
        if outcomes.pop(0) == "no grasp":
            raise NoSupportGraspError("supportive grasp sampling", expected="a grasp", got="none")
        return SimpleNamespace(grasps=[Grasp(np.eye(4))])

    def handover(T, grasps, perceived, rng):
        if outcomes.pop(0) == "no handover":
            raise NoFeasibleHandoverError("handover pose", expected="a candidate", got="none")
        return SimpleNamespace(grasp=grasps[0])

    monkeypatch.setattr(support_module, "sample_support_grasps", sample)
    monkeypatch.setattr(view_pose_module, "plan_view_pose", lambda *a, **k: "view")
    monkeypatch.setattr(reach_module, "SupportReach", lambda world, T_world_functional: "reach")
    perceived = SimpleNamespace(mesh=None, T_world_obj=np.eye(4), T_obj_functional=np.eye(4), spheres=None)

    def plan(resamples: int, script: list[str]):
        outcomes[:] = script
        streams.clear()
        pipe = SimpleNamespace(world=SimpleNamespace(support_shoulder=None), table_z=0.8, gripper=None,
                               config=SimpleNamespace(plan_resamples=resamples), category="mug", _handover=handover)
        rng = np.random.default_rng(0)
        return rng, RegraspPipeline.plan_initial(pipe, perceived, rng=rng, timer=StageTimer())  # type: ignore[arg-type]

    rng, out = plan(2, ["no grasp", "grasp", "no handover", "grasp", "handover"])
    assert out.view == "view" and len(streams) == 3 and not outcomes
    assert streams[0] is rng and len({id(s) for s in streams}) == 3
    with pytest.raises(NoFeasibleHandoverError):
        plan(1, ["grasp", "no handover", "grasp", "no handover"])
    with pytest.raises(NoSupportGraspError):
        plan(0, ["no grasp"])
    assert len(streams) == 1
