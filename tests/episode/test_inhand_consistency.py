"""The pipeline's in-hand measurement: turned copies of the expected pose ranked by fit and free space."""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp.episode.pipeline import PipelineConfig, RegraspPipeline
from regrasp.objects import get_category
from regrasp.perception.frame import RGBDFrame
from regrasp.robot.model import RobotModel
from regrasp.sim.render import MeshRenderer, RenderMesh, look_at


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).magnitude()))


@pytest.fixture(scope="module")
def mug_view(head_view: Callable[..., tuple[RGBDFrame, np.ndarray]]) -> tuple[RGBDFrame, np.ndarray, np.ndarray]:
    """A mug held up in front of the head camera, its handle to the side; (frame, T_world_obj, model points)."""
    inst = get_category("mug").generate(3)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()  # handle (+x_obj) toward +y_world
    T[:3, 3] = (0.55, 0.0, 1.0)
    frame, points = head_view(inst.mesh, T, look_at_offset=(0.0, 0.0, 0.05))
    return frame, T, points


def _pipeline() -> RegraspPipeline:
    pipeline = RegraspPipeline.__new__(RegraspPipeline)  # the measurement alone: no network, no shape space
    pipeline.table_z, pipeline.config = 0.75, PipelineConfig()
    return pipeline


@pytest.mark.parametrize("turn_deg", [180.0, 150.0, 20.0, 0.0])
def test_the_in_hand_measurement_finds_the_mug_from_an_expected_pose_turned_about_its_axis(
        mug_view: tuple[RGBDFrame, np.ndarray, np.ndarray], turn_deg: float) -> None:
    frame, T_true, points = mug_view
    c = points.mean(axis=0)
    M = np.eye(4)
    M[:3, :3] = Rotation.from_euler("z", turn_deg, degrees=True).as_matrix()
    M[:3, 3] = c - M[:3, :3] @ c
    T_exp = T_true @ M  # the handle expected where the body is: only the handle tells the turns apart
    res = _pipeline()._consistent_in_hand(frame, SimpleNamespace(model_points=points), T_exp, np.eye(4))  # type: ignore[arg-type]
    assert _angle_deg(res.T_world_obj, T_true) < 5.0
    assert np.linalg.norm(res.T_world_obj[:3, 3] - T_true[:3, 3]) < 0.005
    np.testing.assert_allclose(res.T_view @ T_exp, res.T_world_obj, atol=1e-9)


def test_registering_again_in_hand_places_a_novel_mug_handle_better_than_the_rigid_canonical() -> None:
    from regrasp.shape.registration import ShapeFit
    from regrasp.shape.space import ShapeSpace

    robot = RobotModel.default()
    K = robot.camera_intrinsics()
    inst = get_category("mug").generate(5)
    T_true = np.eye(4)
    T_true[:3, :3] = Rotation.from_euler("zx", [60, 20], degrees=True).as_matrix()
    T_true[:3, 3] = (0.55, 0.05, 1.0)
    cam = look_at([0.09, 0.0, 1.40], T_true[:3, 3], up=(0, 0, 1))
    res = MeshRenderer(K, meshes=[RenderMesh(inst.mesh, T_true, (0.8, 0.3, 0.2, 1))]).render(cam)
    frame = RGBDFrame(res.rgb, res.depth, K, cam)
    pipeline = _pipeline()
    pipeline.space, pipeline._aim, pipeline._trigger = ShapeSpace.for_category("mug"), np.eye(4), False
    space = pipeline.space
    T0 = T_true.copy()
    T0[:3, 3] += (0.004, -0.003, 0.002)  # where a rigid in-hand fit of the first view's shape might leave it
    mean = ShapeFit(space, np.zeros(space.latent_size), 1.0, T0, 0.0, True, 0, 0.0)
    before = pipeline._perceived(None, mean, "network")  # type: ignore[arg-type]
    after = pipeline.register_in_hand(frame, before, T0, timer=lambda stage: __import__("contextlib").nullcontext())  # type: ignore[arg-type]
    assert after is not None
    truth = T_true @ inst.T_obj_functional

    def error_mm(p: object) -> float:
        F = p.T_world_obj @ p.T_obj_functional  # type: ignore[attr-defined]
        return 1000.0 * float(np.linalg.norm(F[:3, 3] - truth[:3, 3]))

    assert error_mm(after) < min(10.0, error_mm(before))
    assert after.fit.rms_distance < 0.003 and after.mesh.is_watertight



def test_turns_whose_icp_finds_no_point_near_the_model_are_skipped(
        mug_view: tuple[RGBDFrame, np.ndarray, np.ndarray], monkeypatch: pytest.MonkeyPatch) -> None:
    import regrasp.perception.inhand as inhand
    from regrasp.errors import RegistrationError, TooFewPointsError

    frame, T_true, points = mug_view
    real, calls = inhand.refine_in_hand, []

    def every_other_fails(*args, **kwargs):
        calls.append(1)
        if len(calls) % 2 == 0:  # as a turn of a partly seen object that leaves no observed point near it
            raise RegistrationError("register", expected="source points near the target", got="none")
        return real(*args, **kwargs)
    monkeypatch.setattr(inhand, "refine_in_hand", every_other_fails)
    out = _pipeline()._consistent_in_hand(frame, SimpleNamespace(model_points=points), T_true, np.eye(4))  # type: ignore[arg-type]
    assert len(calls) == 18 + 3 and _angle_deg(out.T_world_obj, T_true) < 5.0  # every turn, then the best three

    def always_fails(*args, **kwargs):
        raise RegistrationError("register", expected="source points near the target", got="none")
    monkeypatch.setattr(inhand, "refine_in_hand", always_fails)
    with pytest.raises(TooFewPointsError, match="object points in hand"):
        _pipeline()._consistent_in_hand(frame, SimpleNamespace(model_points=points), T_true, np.eye(4))  # type: ignore[arg-type]


def test_the_in_hand_turns_on_two_threads_give_what_one_thread_gives(
        mug_view: tuple[RGBDFrame, np.ndarray, np.ndarray]) -> None:
    import dataclasses

    frame, T_true, points = mug_view
    c = points.mean(axis=0)
    M = np.eye(4)
    M[:3, :3] = Rotation.from_euler("z", 150.0, degrees=True).as_matrix()
    M[:3, 3] = c - M[:3, :3] @ c
    out = []
    for workers in (1, 2):
        pipeline = _pipeline()
        pipeline.config = dataclasses.replace(pipeline.config, workers=workers)
        out.append(pipeline._consistent_in_hand(frame, SimpleNamespace(model_points=points), T_true @ M, np.eye(4)))  # type: ignore[arg-type]
    np.testing.assert_array_equal(out[0].T_world_obj, out[1].T_world_obj)
    assert out[0].inlier_fraction == out[1].inlier_fraction and _angle_deg(out[1].T_world_obj, T_true) < 5.0


def test_a_pipeline_with_no_worker_thread_is_refused() -> None:
    from regrasp.errors import ConfigError

    with pytest.raises(ConfigError, match="workers"):
        RegraspPipeline(RobotModel.default(), "spray_bottle", PipelineConfig(workers=0))


@pytest.mark.parametrize("prior, expect_turned", [(0.0, True), (0.07, False)])
def test_a_turned_copy_must_beat_the_expected_pose_by_the_turn_prior(monkeypatch: pytest.MonkeyPatch, prior: float,
                                                                     expect_turned: bool) -> None:
    """Fit and free space nearly tie (a can whose spout the gripper hides): the prior keeps the expected pose."""
    import dataclasses

    import regrasp.perception.consistency as consistency
    import regrasp.perception.inhand as inhand

    T_exp = np.eye(4)
    T_exp[:3, 3] = (0.5, 0.0, 1.0)

    def half_turn(T: np.ndarray) -> bool:
        return _angle_deg(T, T_exp) > 150.0

    def refine(frame: object, target: object, T0: np.ndarray, T_hand: object, **kwargs: object) -> inhand.InHandResult:
        # The ICP leaves each start where it is; the half-turned copies fit 0.03 better (out of 1).
        return inhand.InHandResult(np.asarray(T0), np.eye(4), 0.80 if half_turn(T0) else 0.77, 500)

    def consistent(frame: object, points: object, T: np.ndarray, **kwargs: object) -> consistency.Consistency:
        return consistency.Consistency(free_space=0.0, below_table=0.0)

    monkeypatch.setattr(inhand, "refine_in_hand", refine)
    monkeypatch.setattr(consistency, "view_consistency", consistent)
    pipeline = _pipeline()
    pipeline.config = dataclasses.replace(pipeline.config, inhand_turn_prior=prior)
    points = np.random.default_rng(0).normal(size=(200, 3)) * 0.03
    res = pipeline._consistent_in_hand(None, SimpleNamespace(model_points=points), T_exp, np.eye(4))  # type: ignore[arg-type]
    assert half_turn(res.T_world_obj) == expect_turned
