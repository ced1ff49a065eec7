"""The offscreen mesh renderer: exact pinhole projection, metric depth, segmentation; camera intrinsics."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from regrasp.errors import ConfigError, InputError, ShapeError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.sim.render import MeshRenderer, RenderFrame, RenderMesh, look_at

K = CameraIntrinsics(width=160, height=120, fx=140.0, fy=150.0, cx=70.0, cy=66.0)  # off-centre on purpose


def _translation(p):
    T = np.eye(4)
    T[:3, 3] = p
    return T


@pytest.fixture(scope="module")
def scene():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.01)
    plane = trimesh.creation.box(extents=(3.0, 3.0, 0.01))
    meshes = [RenderMesh(sphere, _translation([0.04, -0.03, 0.0])), RenderMesh(plane, _translation([0, 0, -0.305]))]
    renderer = MeshRenderer(
        K, meshes=meshes,
        frames=[RenderFrame(_translation([0.3, 0.3, 0.0]))],
    )
    yield renderer
    renderer.close()


def test_sphere_projects_where_the_pinhole_model_says(scene):
    T_world_cam = look_at([0.1, 0.05, 0.5], [0.0, 0.0, 0.0], up=(0, 1, 0))
    out = scene.render(T_world_cam)
    ys, xs = np.nonzero(out.segmentation == 0)
    p_cam = np.linalg.inv(T_world_cam) @ np.array([0.04, -0.03, 0.0, 1.0])
    expected = K.project(p_cam[None, :3])[0]
    assert abs(xs.mean() - expected[0]) < 0.5 and abs(ys.mean() - expected[1]) < 0.5


def test_depth_back_projects_onto_the_plane(scene):
    T_world_cam = look_at([0.1, 0.05, 0.5], [0.0, 0.0, 0.0], up=(0, 1, 0))
    out = scene.render(T_world_cam)
    v, u = np.nonzero(out.segmentation == 1)
    d = out.depth[v, u].astype(float)
    rays = np.linalg.inv(K.K) @ np.stack([u, v, np.ones_like(u)]).astype(float)
    p_world = (T_world_cam[:3, :3] @ (rays * d) + T_world_cam[:3, 3:4]).T
    np.testing.assert_allclose(p_world[:, 2], -0.3, atol=1e-4)  # top face of the plane box
    assert out.depth.dtype == np.float32 and out.rgb.shape == (120, 160, 3)


def test_background_has_no_depth_and_no_label():
    with MeshRenderer(K, meshes=[RenderMesh(trimesh.creation.box(extents=(0.05, 0.05, 0.05)))]) as r:
        out = r.render(look_at([0.0, 0.0, 1.0], [0, 0, 0], up=(0, 1, 0)))
        background = out.segmentation == -1
        assert background.mean() > 0.5
        assert np.all(out.depth[background] == 0.0)
        assert np.all(out.depth[~background] > 0.9)


def test_moving_a_mesh_moves_its_pixels(scene):
    T_world_cam = look_at([0.0, 0.0, 0.5], [0, 0, 0], up=(0, 1, 0))
    before = np.nonzero(scene.render(T_world_cam).segmentation == 0)[1].mean()
    scene.set_mesh_pose(0, _translation([0.08, -0.03, 0.0]))
    after = np.nonzero(scene.render(T_world_cam).segmentation == 0)[1].mean()
    scene.set_mesh_pose(0, _translation([0.04, -0.03, 0.0]))
    assert abs(after - before) == pytest.approx(0.04 / 0.5 * K.fx, abs=1.0)


def test_bad_input(scene):
    with pytest.raises(ShapeError):
        scene.render(np.eye(3))
    with pytest.raises(InputError):
        scene.set_mesh_pose(5, np.eye(4))
    with pytest.raises(InputError):
        look_at([0, 0, 1], [0, 0, 0], up=(0, 0, 1))


def test_intrinsics():
    k = CameraIntrinsics.kinect_v2(scale=0.25)
    assert (k.width, k.height) == (480, 270)
    assert k.fovy_deg == pytest.approx(54.0, abs=1.0)
    assert 2 * np.degrees(np.arctan2(k.width / 2, k.fx)) == pytest.approx(84.1, abs=1.0)
    # Scaling keeps the principal point at the same place in normalised image coordinates.
    assert (k.cx + 0.5) / k.width == pytest.approx(0.5)
    with pytest.raises(ConfigError):
        CameraIntrinsics(width=0, height=10, fx=1, fy=1, cx=0, cy=0)
    with pytest.raises(ConfigError):
        CameraIntrinsics(width=10, height=10, fx=float("nan"), fy=1, cx=0, cy=0)


def test_look_at_keeps_up_upwards_and_right_rightwards():
    T = look_at([-1.0, 0.0, 0.0], [0.0, 0.0, 0.0], up=(0, 0, 1))  # looking along +x
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # optical axis
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # image y (down) = world down
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)  # image x (right) = world -y
