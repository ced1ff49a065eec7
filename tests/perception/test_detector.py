"""Detection and in-hand refinement on rendered views with known poses.

The network is replaced by an oracle that returns the exact dense targets, so these tests check
everything after the network — voting, quaternion averaging, the allocentric-to-camera map, the mask,
ICP refinement — against ground truth. (The trained network itself is measured in the benchmark.)
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from regrasp.errors import ConfigError, NoDetectionError, PerceptionError, TooFewPointsError, UnknownNameError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.geometry.transforms import pose_error
from regrasp.objects.category import get_category
from regrasp.perception.detector import CanonicalModel, Detector
from regrasp.perception.frame import RGBDFrame
from regrasp.perception.inhand import refine_in_hand
from regrasp.perception.network import NetworkConfig, RegraspNet, save_weights
from regrasp.perception.synth import DEFAULT_HEAD_CAMERA, centre_offset
from regrasp.perception.targets import dense_targets
from regrasp.sim.render import MeshRenderer, RenderMesh, look_at

CLASSES = ("background", "spray_bottle", "watering_can", "mug")
K = CameraIntrinsics.kinect_v2(0.25)


@pytest.fixture(scope="module")
def bottle():
    return get_category("spray_bottle").generate(7)


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    net = RegraspNet(NetworkConfig(class_names=CLASSES, widths=(8, 8, 16, 16, 24), decoder_width=16))
    return save_weights(net.eval(), tmp_path_factory.mktemp("w") / "net.safetensors")


def _render(meshes, T_world_cam):
    table = trimesh.creation.box(extents=(1.0, 1.4, 0.04))
    T_table = np.eye(4)
    T_table[:3, 3] = [0.7, 0, 0.73]
    with MeshRenderer(K, meshes=[RenderMesh(table, T_table), *meshes]) as r:
        out = r.render(T_world_cam)
    return out, RGBDFrame(out.rgb, out.depth, K, T_world_cam)


def _lying(x, y, yaw_deg, mesh):
    R = Rotation.from_euler("zy", [yaw_deg, 90], degrees=True).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [x, y, 0.75 - (mesh.vertices @ R.T)[:, 2].min() + 1e-4]
    return T


class _Oracle(Detector):
    """The detector with the network replaced by the exact dense targets of one rendered view."""

    def __init__(self, weights, truth, **kwargs):
        super().__init__(weights, **kwargs)
        self._truth = truth

    def predict(self, frame):
        tg = self._truth
        prob = np.stack([(tg.labels == c).astype(np.float32) for c in range(len(CLASSES))])
        return {"prob": prob, "direction": tg.direction, "depth": tg.depth[0], "quaternion": tg.quaternion}


def test_detection_recovers_the_pose(weights, bottle):
    T_world_cam = DEFAULT_HEAD_CAMERA.T_world_cam()
    T_world_obj = _lying(0.55, 0.05, 30, bottle.mesh)
    out, frame = _render([RenderMesh(m, T_world_obj) for m in bottle.meshes()], T_world_cam)
    inst = np.where(out.segmentation >= 1, 0, -1)  # both parts of the bottle are instance 0
    T_obj_centre = np.eye(4)
    T_obj_centre[:3, 3] = centre_offset(bottle.mesh)
    truth = dense_targets(inst, np.array([1]), (np.linalg.inv(T_world_cam) @ T_world_obj @ T_obj_centre)[None], K)
    own = {"spray_bottle": CanonicalModel.from_mesh("spray_bottle", bottle.mesh)}
    det = _Oracle(weights, truth, canonical=own).detect_one(frame, "spray_bottle")
    coarse = pose_error(det.T_world_obj_coarse, T_world_obj)
    fine = pose_error(det.T_world_obj, T_world_obj)
    assert coarse.rot_deg < 2.0 and coarse.trans_m < 0.01  # voting + averaging from exact dense outputs
    assert fine.rot_deg < 1.0 and fine.trans_m < 0.002  # ICP on exact depth
    iou = (det.mask & (out.segmentation >= 1)).sum() / (det.mask | (out.segmentation >= 1)).sum()
    assert iou > 0.8  # the mask is upsampled from the 1/4 grid


def test_no_object_and_bad_frames(weights):
    T_world_cam = DEFAULT_HEAD_CAMERA.T_world_cam()
    out, frame = _render([], T_world_cam)
    truth = dense_targets(np.full(K.shape, -1), np.zeros(0, int), np.zeros((0, 4, 4)), K)
    oracle = _Oracle(weights, truth)
    assert oracle.detect(frame, "mug") == []
    with pytest.raises(NoDetectionError):
        oracle.detect_one(frame, "mug")
    with pytest.raises(UnknownNameError):
        oracle.detect(frame, "teapot")
    with pytest.raises(PerceptionError):
        oracle.detect(RGBDFrame(out.rgb, np.zeros(K.shape, np.float32), K, T_world_cam), "mug")


def test_in_hand_refinement_measures_the_displacement(bottle):
    T_expected = np.eye(4)
    T_expected[:3, :3] = Rotation.from_euler("xyz", [90, 0, 60], degrees=True).as_matrix()
    T_expected[:3, 3] = [0.45, -0.05, 1.05]
    # Displaced in the hand by 20 degrees about its own centre and ~3 cm.
    axis = np.array([0.3, 0.9, 0.3]) / np.linalg.norm([0.3, 0.9, 0.3])
    T_true = T_expected.copy()
    T_true[:3, :3] = Rotation.from_rotvec(np.radians(20) * axis).as_matrix() @ T_expected[:3, :3]
    c = centre_offset(bottle.mesh)
    T_true[:3, 3] = T_expected[:3, :3] @ c + T_expected[:3, 3] - T_true[:3, :3] @ c + [0.02, -0.015, 0.01]
    hand = trimesh.creation.box(extents=(0.08, 0.1, 0.12))
    T_hand = T_true.copy()
    T_hand[:3, 3] = T_true[:3, :3] @ centre_offset(bottle.mesh) + T_true[:3, 3] + [0.0, 0.0, -0.09]
    cam = look_at([0.05, 0.0, 1.45], T_true[:3, 3], up=(0, 0, 1))
    _, frame = _render([RenderMesh(bottle.mesh, T_true), RenderMesh(hand, T_hand)], cam)
    pts, _ = trimesh.sample.sample_surface_even(bottle.mesh, 4000, seed=1)
    res = refine_in_hand(frame, pts, T_expected, T_hand)
    err = pose_error(res.T_world_obj, T_true)
    assert err.rot_deg < 1.0 and err.trans_m < 0.002
    np.testing.assert_allclose(res.T_view @ T_expected, res.T_world_obj, atol=1e-9)
    with pytest.raises(TooFewPointsError):
        far = T_expected.copy()
        far[:3, 3] += [0, 1.0, 0]
        refine_in_hand(frame, pts, far, T_hand)


def test_in_hand_refinement_leaves_out_the_table_when_its_height_is_known(bottle):
    # Held low: the crop ball around the object reaches down into the table's points.
    T_true = np.eye(4)
    T_true[:3, :3] = Rotation.from_euler("xyz", [90, 0, 60], degrees=True).as_matrix()
    T_true[:3, 3] = [0.45, -0.05, 0.0]
    T_true[2, 3] = 0.75 + 0.03 - (bottle.mesh.vertices @ T_true[:3, :3].T)[:, 2].min()
    T_expected = T_true.copy()
    T_expected[:3, 3] += [0.01, -0.01, 0.005]
    T_hand = np.eye(4)
    T_hand[:3, 3] = [0.45, 0.3, 1.3]  # out of view: nothing of it in the crop
    cam = look_at([0.05, 0.0, 1.45], T_true[:3, 3], up=(0, 0, 1))
    _, frame = _render([RenderMesh(bottle.mesh, T_true)], cam)
    pts, _ = trimesh.sample.sample_surface_even(bottle.mesh, 4000, seed=1)
    with_table = refine_in_hand(frame, pts, T_expected, T_hand)
    without = refine_in_hand(frame, pts, T_expected, T_hand, table_z=0.75)
    assert without.n_points < with_table.n_points  # the table's points are gone ...
    assert without.inlier_fraction > with_table.inlier_fraction  # ... and those left lie on the object
    err = pose_error(without.T_world_obj, T_true)
    assert err.rot_deg < 1.5 and err.trans_m < 0.003
    with pytest.raises(ConfigError):
        refine_in_hand(frame, pts, T_expected, T_hand, table_z=float("nan"))


def test_mask_is_the_segment_and_points_are_the_depth_readings(weights, bottle):
    T_world_cam = DEFAULT_HEAD_CAMERA.T_world_cam()
    T_world_obj = _lying(0.55, 0.05, 30, bottle.mesh)
    out, frame = _render([RenderMesh(m, T_world_obj) for m in bottle.meshes()], T_world_cam)
    seg = out.segmentation >= 1
    inst = np.where(seg, 0, -1)
    T_obj_centre = np.eye(4)
    T_obj_centre[:3, 3] = centre_offset(bottle.mesh)
    truth = dense_targets(inst, np.array([1]), (np.linalg.inv(T_world_cam) @ T_world_obj @ T_obj_centre)[None], K)
    # A time-of-flight camera loses depth at grazing incidence: drop every other row of the object's depth.
    depth = frame.depth.copy()
    dropped = seg & (np.arange(K.height)[:, None] % 2 == 0)
    depth[dropped] = 0.0
    holey = RGBDFrame(frame.rgb, depth, K, T_world_cam)
    own = {"spray_bottle": CanonicalModel.from_mesh("spray_bottle", bottle.mesh)}
    det = _Oracle(weights, truth, canonical=own).detect_one(holey, "spray_bottle")
    iou = (det.mask & seg).sum() / (det.mask | seg).sum()
    assert iou > 0.8  # as with full depth: the segment keeps the pixels without a reading
    assert np.count_nonzero(det.mask & dropped) > 0.8 * np.count_nonzero(dropped)
    assert len(det.points_world) == np.count_nonzero(det.mask & (depth > 0))
    assert pose_error(det.T_world_obj, T_world_obj).trans_m < 0.003


def test_background_scale_comes_from_the_config_or_the_weights(weights, tmp_path):
    from regrasp.perception.detector import DetectorConfig
    from regrasp.perception.network import load_weights

    prob = np.zeros((4, 1, 3), dtype=np.float32)
    prob[:, 0, 0] = (0.6, 0.4, 0.0, 0.0)  # background wins unless scaled below 2/3
    prob[:, 0, 1] = (0.8, 0.2, 0.0, 0.0)  # background wins at 0.5 too
    prob[:, 0, 2] = (0.1, 0.0, 0.0, 0.9)
    assert Detector(weights).labels(prob).tolist() == [[0, 0, 3]]  # no record: plain argmax
    assert Detector(weights, config=DetectorConfig(background_scale=0.5)).labels(prob).tolist() == [[1, 0, 3]]
    model, _ = load_weights(weights)
    recorded = save_weights(model, tmp_path / "scaled.safetensors", metadata={"background_scale": "0.5"})
    assert Detector(recorded).labels(prob).tolist() == [[1, 0, 3]]
