"""Shared fixtures of the episode tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import trimesh

from regrasp.perception.frame import RGBDFrame


@pytest.fixture(scope="module")
def head_view() -> Callable[..., tuple[RGBDFrame, np.ndarray]]:
    """Render ``mesh`` at ``T_world_obj`` alone from about the head camera's place, looking at it; return the
    RGB-D frame and 3000 surface samples of the mesh (object frame)."""
    from regrasp.robot.model import RobotModel
    from regrasp.sim.render import MeshRenderer, RenderMesh, look_at

    K = RobotModel.default().camera_intrinsics()

    def render(mesh: trimesh.Trimesh, T_world_obj: np.ndarray, *,
               look_at_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
               colour: tuple[float, float, float, float] = (0.8, 0.3, 0.2, 1.0)) -> tuple[RGBDFrame, np.ndarray]:
        cam = look_at([0.09, 0.0, 1.40], T_world_obj[:3, 3] + np.asarray(look_at_offset), up=(0, 0, 1))
        res = MeshRenderer(K, meshes=[RenderMesh(mesh, T_world_obj, colour)]).render(cam)
        points = np.asarray(trimesh.sample.sample_surface_even(mesh, 3000, seed=0)[0])
        return RGBDFrame(res.rgb, res.depth, K, cam), points
    return render
