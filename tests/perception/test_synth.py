"""Synthetic scenes: ground truth agrees with the rendered pixels; files round trip."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from regrasp.errors import ArtifactError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.objects.instance import ObjectInstance
from regrasp.perception.synth import DEFAULT_HEAD_CAMERA, SynthConfig, load_scene, render_scene, save_scene

CLASSES = ("background", "spray_bottle", "mug")
CAMERA = DEFAULT_HEAD_CAMERA.__class__(**{**DEFAULT_HEAD_CAMERA.__dict__,
                                         "intrinsics": CameraIntrinsics.kinect_v2(0.125)})


def _instance(name, category, mesh):
    mesh = mesh.copy()
    mesh.apply_translation([0, 0, -mesh.bounds[0][2]])  # base at z = 0, as in the object frame
    return ObjectInstance(id=name, category=category, mesh=mesh, T_obj_functional=np.eye(4),
                          functional_point=np.zeros(3))


@pytest.fixture(scope="module")
def scene():
    instances = [
        _instance("b", "spray_bottle", trimesh.creation.box(extents=(0.06, 0.09, 0.22))),
        _instance("m", "mug", trimesh.creation.cylinder(radius=0.045, height=0.1, sections=32)),
    ]
    cfg = SynthConfig(min_objects=2, max_objects=2, max_distractors=2, noise=False, on_table_fraction=1.0)
    return render_scene(np.random.default_rng(4), instances, CLASSES, camera=CAMERA, config=cfg), instances


def test_ground_truth_matches_the_pixels(scene):
    sc, instances = scene
    K = sc.intrinsics
    assert sc.rgb.shape == (K.height, K.width, 3) and sc.depth.shape == K.shape
    by_id = {inst.id: inst for inst in instances}
    seen = 0
    for k in range(len(sc.class_ids)):
        v, u = np.nonzero(sc.instance_map == k)
        if len(v) < 20:
            continue  # hidden behind something
        seen += 1
        inst = by_id[sc.instance_ids[k]]
        assert sc.class_names[sc.class_ids[k]] == inst.category
        d = sc.depth[v, u].astype(float)
        p_cam = np.stack([(u - K.cx) / K.fx * d, (v - K.cy) / K.fy * d, d], axis=1)
        T_cam_obj = sc.T_cam_centre[k] @ sc.T_centre_obj[k]
        p_obj = (np.linalg.inv(T_cam_obj) @ np.c_[p_cam, np.ones(len(d))].T).T[:, :3]
        dist = np.abs(trimesh.proximity.signed_distance(inst.mesh, p_obj))
        assert np.median(dist) < 1e-3  # exact depth lies on the posed mesh's surface
    assert seen >= 1


def test_round_trip(scene, tmp_path):
    sc, _ = scene
    path = save_scene(sc, tmp_path / "s.npz")
    back = load_scene(path)
    for key in ("rgb", "depth", "instance_map", "class_ids", "T_cam_centre", "T_world_cam"):
        np.testing.assert_array_equal(getattr(back, key), getattr(sc, key))
    assert back.intrinsics == sc.intrinsics and back.class_names == sc.class_names
    (tmp_path / "bad.npz").write_bytes(b"nope")
    with pytest.raises(ArtifactError):
        load_scene(tmp_path / "bad.npz")
