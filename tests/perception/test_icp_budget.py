"""The detector's ICP budget (capped source points, fewer fine iterations) still corrects the flips and the
perturbation that the full-budget registration corrects."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from regrasp.errors import InputError
from regrasp.geometry import icp
from regrasp.geometry.rotations import cube_rotations
from regrasp.geometry.transforms import invert, pose_error


def _part() -> trimesh.Trimesh:
    body = trimesh.creation.box(extents=(0.06, 0.04, 0.16))
    nozzle = trimesh.creation.box(extents=(0.05, 0.02, 0.02))
    nozzle.apply_translation((0.05, 0.0, 0.07))
    foot = trimesh.creation.box(extents=(0.03, 0.07, 0.02))
    foot.apply_translation((-0.01, 0.03, -0.07))
    return trimesh.util.concatenate([body, nozzle, foot])


@pytest.fixture(scope="module")
def setup():
    part = _part()
    target = icp.RegistrationTarget(trimesh.sample.sample_surface_even(part, 6000, seed=1)[0], voxel=0.003)
    # A one-sided view from a camera at +x+y: the faces it sees, in a "world" frame 0.6 m away.
    pts, faces = trimesh.sample.sample_surface_even(part, 20000, seed=2)
    eye = np.array([0.5, 0.3, 0.2])
    seen = np.einsum("ij,ij->i", part.face_normals[faces], eye - pts) > 0
    T_world_obj = np.eye(4)
    T_world_obj[:3, :3] = Rotation.from_rotvec([0.3, -0.5, 1.2]).as_matrix()
    T_world_obj[:3, 3] = (0.6, 0.1, 0.8)
    rng = np.random.default_rng(3)
    view = pts[seen] @ T_world_obj[:3, :3].T + T_world_obj[:3, 3] + rng.normal(0, 0.0008, (int(seen.sum()), 3))
    return target, view, T_world_obj


@pytest.mark.parametrize("flip", [None, (0.0, 0.0, 180.0), (90.0, 0.0, 0.0)])
def test_capped_budget_recovers_the_pose(setup, flip):
    target, view, T_world_obj = setup
    T0 = T_world_obj.copy()
    T0[:3, 3] += (0.012, -0.008, 0.01)
    if flip is not None:
        T0[:3, :3] = T0[:3, :3] @ Rotation.from_euler("xyz", flip, degrees=True).as_matrix()
    kwargs = dict(T_init=invert(T0), hypotheses=cube_rotations(), max_correspondence_distance=0.04,
                  final_distance=0.006, inlier_distance=0.006)
    full = icp.register_multi(view, target, **kwargs)
    capped = icp.register_multi(view, target, medium_points=250, fine_points=400, max_iterations=15, **kwargs)
    for res in (full, capped):
        err = pose_error(invert(res.T_target_source), T_world_obj)
        assert err.rot_deg < 2.0 and err.trans_m < 0.002, err
        assert res.inlier_fraction > 0.9


def test_fine_points_caps_the_scored_cloud(setup):
    target, view, T_world_obj = setup
    res = icp.register_multi(view, target, T_init=invert(T_world_obj), fine_points=50, medium_points=30)
    # The score is a fraction of at most 50 points: a multiple of 1/50 (or of 1/n for fewer points).
    assert abs(res.inlier_fraction * 50 - round(res.inlier_fraction * 50)) < 1e-9
    with pytest.raises(InputError):
        icp.register_multi(view, target, top_k=0)
