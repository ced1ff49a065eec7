"""The pipeline centres a handle grasp on the arch the in-hand view shows; a trigger grasp stays."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
import trimesh

from regrasp.episode.pipeline import Perceived, PipelineConfig, RegraspPipeline
from regrasp.geometry.transforms import invert
from regrasp.objects import get_category
from regrasp.perception.frame import RGBDFrame
from regrasp.robot.model import RobotModel
from regrasp.sim.render import MeshRenderer, RenderMesh, look_at


def _pipeline(*, trigger: bool, on: bool = True) -> RegraspPipeline:
    pipeline = RegraspPipeline.__new__(RegraspPipeline)  # the step alone: no network, no shape space
    pipeline.table_z, pipeline.config, pipeline._trigger = 0.75, PipelineConfig(handle_centring=on), trigger
    return pipeline


def _timer(stage: str) -> contextlib.AbstractContextManager[None]:
    return contextlib.nullcontext()


@pytest.mark.parametrize("seed", [2, 9])
def test_a_can_grasp_registered_off_the_handle_middle_is_moved_back_along_the_bar(seed: int) -> None:
    robot = RobotModel.default()
    K = robot.camera_intrinsics()
    inst = get_category("watering_can").generate(seed)
    # The can held up in front of the head camera, its handle loop seen from the side (the camera on the
    # grasp's -x side), as at a can's observation pose.
    eye = np.array([0.09, 0.0, 1.40])
    T_world_f = look_at(eye + np.array([0.0, 0.0, 0.0]), np.array([0.55, 0.0, 1.0]), up=(0, 0, 1))
    R = T_world_f[:3, :3]
    T_world_f[:3, :3] = np.stack([R[:, 2], R[:, 0], np.cross(R[:, 2], R[:, 0])], axis=1)  # grasp x = view axis
    T_world_f[:3, 3] = (0.55, 0.0, 1.0)
    T_world_obj = T_world_f @ invert(inst.T_obj_functional)
    res = MeshRenderer(K, meshes=[RenderMesh(inst.mesh, T_world_obj, (0.8, 0.3, 0.2, 1))]).render(
        look_at(eye, T_world_f[:3, 3], up=(0, 0, 1)))
    frame = RGBDFrame(res.rgb, res.depth, K, look_at(eye, T_world_f[:3, 3], up=(0, 0, 1)))
    points = np.asarray(trimesh.sample.sample_surface_even(inst.mesh, 4000, seed=0)[0])
    off = np.eye(4)
    off[1, 3] = 0.018  # the registered grasp 18 mm along the bar from the handle's middle
    perceived = Perceived(None, None, inst.mesh, T_world_obj, inst.T_obj_functional @ off, None,  # type: ignore[arg-type]
                          points, "network")
    out = _pipeline(trigger=False).centre_handle(frame, perceived, T_world_obj, timer=_timer)  # type: ignore[arg-type]
    assert out is not None
    centred, centring = out
    assert centring.applied and centring.source == "view+model", centring.reason
    error = (invert(inst.T_obj_functional) @ centred.T_obj_functional)[:3, 3]
    assert abs(error[1]) < 0.006  # back near the middle (18 mm off before)
    np.testing.assert_allclose(error[[0, 2]], 0.0, atol=1e-9)  # only along the bar
    assert centred.T_world_obj is T_world_obj and centred.model_points is points


def test_a_trigger_grasp_or_the_option_off_is_left_alone() -> None:
    assert _pipeline(trigger=True).centre_handle(None, None, np.eye(4), timer=_timer) is None  # type: ignore[arg-type]
    assert _pipeline(trigger=False, on=False).centre_handle(None, None, np.eye(4), timer=_timer) is None  # type: ignore[arg-type]
