"""The fast paths of detection give the slow paths' results: ICP of the best instance only, NHWC network."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from regrasp.geometry.camera import CameraIntrinsics
from regrasp.objects.category import get_category
from regrasp.perception.classical import ClassicalDetector
from regrasp.perception.detector import CanonicalModel, Detector, DetectorConfig
from regrasp.perception.frame import RGBDFrame
from regrasp.perception.network import NetworkConfig, RegraspNet, save_weights
from regrasp.perception.synth import DEFAULT_HEAD_CAMERA, centre_offset
from regrasp.perception.targets import dense_targets
from regrasp.sim.render import MeshRenderer, RenderMesh

CLASSES = ("background", "spray_bottle", "watering_can", "mug")
K = CameraIntrinsics.kinect_v2(0.25)


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    net = RegraspNet(NetworkConfig(class_names=CLASSES, widths=(8, 8, 16, 16, 24), decoder_width=16))
    return save_weights(net.eval(), tmp_path_factory.mktemp("w") / "net.safetensors")


def _standing(mesh, x, y, yaw_deg):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    T[:3, 3] = [x, y, 0.75 + 1e-4]
    return T


@pytest.fixture(scope="module")
def two_mugs():
    """A big and a small mug standing apart on the table, rendered from the head camera; the dense truth."""
    big, small = get_category("mug").generate(1).mesh, get_category("mug").generate(2).mesh
    small = small.copy()
    small.apply_scale(0.85)
    poses = [_standing(big, 0.55, 0.12, 20), _standing(small, 0.5, -0.12, -40)]
    table = trimesh.creation.box(extents=(1.0, 1.4, 0.04))
    T_table = np.eye(4)
    T_table[:3, 3] = [0.7, 0, 0.73]
    T_world_cam = DEFAULT_HEAD_CAMERA.T_world_cam()
    with MeshRenderer(K, meshes=[RenderMesh(table, T_table), RenderMesh(big, poses[0]),
                                 RenderMesh(small, poses[1])]) as r:
        out = r.render(T_world_cam)
    inst = np.where(out.segmentation >= 1, out.segmentation - 1, -1)
    T_cam_centre = []
    for mesh, T in zip((big, small), poses):
        T_obj_centre = np.eye(4)
        T_obj_centre[:3, 3] = centre_offset(mesh)
        T_cam_centre.append(np.linalg.inv(T_world_cam) @ T @ T_obj_centre)
    truth = dense_targets(inst, np.array([3, 3]), np.stack(T_cam_centre), K)
    return RGBDFrame(out.rgb, out.depth, K, T_world_cam), truth, big


class _Oracle(Detector):
    """The network replaced by the exact dense targets; counts the ICP refinements."""

    def __init__(self, weights, truth, **kwargs):
        super().__init__(weights, **kwargs)
        self._truth, self.refined = truth, 0

    def predict(self, frame):
        tg = self._truth
        prob = np.stack([(tg.labels == c).astype(np.float32) for c in range(len(CLASSES))])
        return {"prob": prob, "direction": tg.direction, "depth": tg.depth[0], "quaternion": tg.quaternion}

    def _refine(self, points_world, model, T_world_obj):
        self.refined += 1
        return super()._refine(points_world, model, T_world_obj)


def test_detect_one_refines_only_the_best_and_matches_the_full_detection(weights, two_mugs):
    frame, truth, big = two_mugs
    own = {"mug": CanonicalModel.from_mesh("mug", big)}
    full = _Oracle(weights, truth, canonical=own)
    found = full.detect(frame, "mug")
    assert len(found) == 2 and full.refined == 2
    assert found[0].mask.sum() > found[1].mask.sum()  # the big mug first
    fast = _Oracle(weights, truth, canonical=own)
    best = fast.detect_one(frame, "mug")
    assert fast.refined == 1
    np.testing.assert_array_equal(best.mask, found[0].mask)
    np.testing.assert_allclose(best.T_world_obj, found[0].T_world_obj, atol=1e-12)
    assert best.icp_inlier_fraction == found[0].icp_inlier_fraction
    old = _Oracle(weights, truth, canonical=own, config=DetectorConfig(refine_all=True))
    same = old.detect_one(frame, "mug")
    assert old.refined == 2
    np.testing.assert_allclose(same.T_world_obj, best.T_world_obj, atol=1e-12)


def test_classical_limit_refines_the_largest_cluster_only(two_mugs):
    frame, _, big = two_mugs
    own = {"mug": CanonicalModel.from_mesh("mug", big)}
    det = ClassicalDetector(canonical=own)
    found = det.detect(frame, "mug", rng=np.random.default_rng(0))
    assert len(found) == 2 and found[0].score > found[1].score
    one = det.detect(frame, "mug", rng=np.random.default_rng(0), limit=1)
    assert len(one) == 1
    np.testing.assert_allclose(one[0].T_world_obj, found[0].T_world_obj, atol=1e-12)
    det.config = dataclasses.replace(det.config, refine_all=True)
    assert len(det.detect(frame, "mug", rng=np.random.default_rng(0), limit=1)) == 1


def test_channels_last_network_gives_the_nchw_outputs(weights, two_mugs):
    frame = two_mugs[0]
    nhwc = Detector(weights, config=DetectorConfig(channels_last=True, threads=1)).predict(frame)
    nchw = Detector(weights, config=DetectorConfig(channels_last=False, threads=1)).predict(frame)
    assert nhwc.keys() == nchw.keys()
    for key in nhwc:
        assert nhwc[key].shape == nchw[key].shape and nhwc[key].flags.c_contiguous
        np.testing.assert_allclose(nhwc[key], nchw[key], atol=1e-4)
    assert torch.get_num_threads() == 1
