"""Free-space and support consistency of pose hypotheses (regrasp.perception.consistency)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from regrasp.geometry.icp import RegistrationTarget
from regrasp.objects import get_category
from regrasp.perception.consistency import choose_consistent_pose, turned_copies, view_consistency
from regrasp.perception.frame import RGBDFrame
from regrasp.planning.scene import make_scene
from regrasp.robot.mjcf_builder import TABLE_DEPTH, TABLE_FRONT_X, TABLE_HEIGHT, TABLE_WIDTH
from regrasp.robot.model import RobotModel
from regrasp.sim.render import MeshRenderer, RenderMesh


@pytest.fixture(scope="module")
def view() -> tuple[RGBDFrame, trimesh.Trimesh, np.ndarray]:
    robot = RobotModel.default()
    K = robot.camera_intrinsics()
    T_cam = robot.T_world_camera(robot.make_data())
    inst = get_category("spray_bottle").generate(3)
    scene = make_scene(inst.mesh, inst.T_obj_functional, 0.0, np.random.default_rng(0))
    table = trimesh.creation.box((TABLE_DEPTH, TABLE_WIDTH, 0.04))
    table.apply_translation((TABLE_FRONT_X + TABLE_DEPTH / 2, 0, TABLE_HEIGHT - 0.02))
    r = MeshRenderer(K, meshes=[RenderMesh(table, np.eye(4), (0.6, 0.45, 0.3, 1)),
                                RenderMesh(inst.mesh, scene.T_world_obj, (0.2, 0.5, 0.9, 1))])
    res = r.render(T_cam)
    return RGBDFrame(res.rgb, res.depth, K, T_cam), inst.mesh, scene.T_world_obj


def _samples(mesh: trimesh.Trimesh) -> np.ndarray:
    return np.asarray(trimesh.sample.sample_surface_even(mesh, 2000, seed=0)[0])


View = tuple[RGBDFrame, trimesh.Trimesh, np.ndarray]


def test_true_pose_is_consistent_and_violations_are_measured(view: View) -> None:
    frame, mesh, T = view
    pts = _samples(mesh)
    c = view_consistency(frame, pts, T, table_z=TABLE_HEIGHT)
    assert c.free_space < 0.02 and c.below_table == 0.0
    # 4 cm toward the camera: the model floats in space the camera saw through.
    toward = T.copy()
    toward[:3, 3] += 0.04 * (frame.T_world_cam[:3, 3] - T[:3, 3]) / np.linalg.norm(frame.T_world_cam[:3, 3] - T[:3, 3])
    assert view_consistency(frame, pts, toward, table_z=TABLE_HEIGHT).free_space > 0.3
    # 3 cm down: part of the model is inside the table.
    down = T.copy()
    down[2, 3] -= 0.03
    assert view_consistency(frame, pts, down, table_z=TABLE_HEIGHT).below_table > 0.1


def test_turned_copies_are_half_turns_about_the_centre() -> None:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    c = np.array([0.01, 0.02, 0.1])
    out = turned_copies(T, c)
    assert np.allclose(out[0], T)
    assert out.shape == (4, 4, 4)
    for k in range(1, 4):
        rel = np.linalg.inv(T) @ out[k]
        assert np.isclose(np.degrees(Rotation.from_matrix(rel[:3, :3]).magnitude()), 180.0)
        assert np.allclose(rel[:3, :3] @ c + rel[:3, 3], c)  # the centre stays
        assert np.isclose(rel[k - 1, k - 1], 1.0)  # about the object's own x, y, z axis in turn


def test_a_pose_turned_about_the_axis_is_turned_back(view: View) -> None:
    frame, mesh, T = view
    target = RegistrationTarget(_samples(mesh), voxel=0.003)
    flipped = turned_copies(T, target.centroid)[3]  # trigger and nozzle into the table
    mask = np.zeros(frame.depth.shape, dtype=bool)
    mask[frame.depth > 0] = True
    pts = frame.points_world(mask)
    pts = pts[pts[:, 2] > TABLE_HEIGHT + 0.006]
    T_best, score, k = choose_consistent_pose(frame, pts, target, flipped, table_z=TABLE_HEIGHT)
    err = np.degrees(Rotation.from_matrix(T[:3, :3].T @ T_best[:3, :3]).magnitude())
    assert k == 3 and err < 5.0
    assert np.linalg.norm(T_best[:3, 3] - T[:3, 3]) < 0.005
    assert score.below_table == 0.0
