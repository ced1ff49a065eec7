"""Full-resolution segmentation (upsampled scores, per-pixel loss) and the training crops and mirror."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from regrasp.errors import ConfigError
from regrasp.perception.losses import DenseTargets, perception_loss
from regrasp.perception.network import NetOutput, NetworkConfig, RegraspNet, save_weights, upsample_logits
from regrasp.perception.train import TrainConfig, _window, mirror_sample

CLASSES = ("background", "spray_bottle", "watering_can", "mug")


def test_upsampled_scores_follow_the_grid_convention():
    # A ramp along u on the 1/4 grid: cell j stands for pixel 4 j + 1.5, so the upsampled ramp is
    # (u - 1.5) / 4 between the first and last cell centres.
    h, w = 3, 5
    logits = torch.arange(w, dtype=torch.float32).repeat(1, 1, h, 1)
    up = upsample_logits(logits, (4 * h - 2, 4 * w - 1))
    assert up.shape == (1, 1, 4 * h - 2, 4 * w - 1)
    u = np.arange(2, 4 * (w - 1) + 1)
    assert np.allclose(up[0, 0, 0, u].numpy(), (u - 1.5) / 4.0)


def test_full_resolution_loss_sees_the_boundary_inside_a_cell():
    # One row of 4 cells (centres at pixels 1.5, 5.5, 9.5, 13.5), the object's boundary at pixel 6.5: the grid
    # labels (pixels 2, 6, 10, 14) cannot place it, the per-pixel labels can, and scores that put the boundary
    # near it score better than those that put it on cell 1's centre.
    full = torch.zeros((1, 4, 16), dtype=torch.int64)
    full[..., :7] = 1
    grid = full[..., 2::4][:, ::4]
    logit_obj = torch.tensor([4.0, 0.0, -4.0, -4.0])  # the object's score crosses the background's at pixel 5.5
    logit_sharp = torch.tensor([4.0, 1.0, -4.0, -4.0])  # at pixel 6.3
    zeros = torch.zeros((1, 2, 1, 4)), torch.zeros((1, 1, 1, 4)), torch.zeros((1, 4, 1, 4))

    def seg(obj, labels_full):
        logits = torch.stack([torch.zeros(4), obj, torch.full((4,), -9.0), torch.full((4,), -9.0)])[None, :, None]
        out = NetOutput(logits, *zeros)
        return float(perception_loss(out, DenseTargets(grid, *zeros, labels_full), foreground_weight=1.0)
                     .segmentation)

    # On the grid both put cell 1 on the object: they differ only by confidence there.
    assert seg(logit_sharp, None) < seg(logit_obj, None)
    assert seg(logit_sharp, full[:, :1]) < seg(logit_obj, full[:, :1])


def _bilinear_x4(a: np.ndarray) -> np.ndarray:
    """Reference: (C, h, w) -> (C, 4h, 4w), pixel x reads the grid at (x + 0.5) / 4 - 0.5 (edges clamped)."""
    def axis_weights(n: int) -> np.ndarray:
        s = np.clip((np.arange(4 * n) + 0.5) / 4 - 0.5, 0, n - 1)
        i0 = np.floor(s).astype(int)
        i1 = np.minimum(i0 + 1, n - 1)
        W = np.zeros((4 * n, n))
        W[np.arange(4 * n), i0] += 1 - (s - i0)
        W[np.arange(4 * n), i1] += s - i0
        return W

    return np.einsum("yi,cij,xj->cyx", axis_weights(a.shape[1]), a, axis_weights(a.shape[2]))


def test_detector_full_labels_are_the_argmax_of_the_upsampled_scores(tmp_path):
    from regrasp.perception.detector import Detector, DetectorConfig

    torch.manual_seed(0)
    net = RegraspNet(NetworkConfig(class_names=CLASSES, widths=(8, 8, 16, 16, 24), decoder_width=16))
    weights = save_weights(net.eval(), tmp_path / "net.safetensors")
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(4, 6, 9)).astype(np.float32)
    for scale in (1.0, 0.5):
        det = Detector(weights, config=DetectorConfig(background_scale=scale))
        full = det.full_labels(logits, (22, 35))
        assert full.shape == (22, 35)
        ref = _bilinear_x4(logits.astype(np.float64))
        ref[0] += np.log(scale)  # probabilities scaled = logits shifted
        expected = np.argmax(ref, axis=0)[:22, :35]
        assert np.mean(full == expected) > 0.995  # float32 ties aside
        # The same operating point as the grid labels: the background's probability scaled.
        prob = np.exp(logits) / np.exp(logits).sum(axis=0)
        assert np.array_equal(det.labels(prob), np.argmax(logits + np.log([scale, 1, 1, 1])[:, None, None], axis=0))


def test_mirror_sample_maps_directions_and_rotations():
    rng = np.random.default_rng(1)
    h, w = 4, 6
    rgb = rng.integers(0, 255, (3, 4 * h, 4 * w), dtype=np.uint8)
    depth = rng.uniform(0.5, 1.5, (1, 4 * h, 4 * w)).astype(np.float16)
    labels = rng.integers(0, 4, (h, w))
    direction = rng.normal(size=(2, h, w)).astype(np.float32)
    centre_depth = rng.uniform(0.5, 1.5, (1, h, w)).astype(np.float32)
    R = Rotation.random(h * w, random_state=2)
    quat = R.as_quat().T.reshape(4, h, w).astype(np.float32)
    full = rng.integers(0, 4, (4 * h, 4 * w)).astype(np.uint8)
    m_rgb, m_depth, (m_lab, m_dir, m_cd, m_q, m_full) = mirror_sample(rgb, depth, (labels, direction, centre_depth,
                                                                                    quat, full))
    assert np.array_equal(m_rgb, rgb[..., ::-1]) and np.array_equal(m_full, full[:, ::-1])
    assert np.array_equal(m_lab, labels[:, ::-1]) and np.array_equal(m_cd, centre_depth[..., ::-1])
    assert np.allclose(m_dir[0], -direction[0, :, ::-1]) and np.allclose(m_dir[1], direction[1, :, ::-1])
    # The mirrored view of an object symmetric about its xz plane: R -> M R S, M = diag(-1, 1, 1), S = diag(1, -1, 1).
    M, S = np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, -1.0, 1.0])
    expected = M @ R.as_matrix().reshape(h, w, 3, 3)[:, ::-1] @ S
    got = Rotation.from_quat(m_q.reshape(4, -1).T).as_matrix().reshape(h, w, 3, 3)
    assert np.allclose(got, expected, atol=1e-5)
    twice = mirror_sample(m_rgb, m_depth, (m_lab, m_dir, m_cd, m_q, m_full))
    assert np.array_equal(twice[0], rgb) and np.allclose(twice[2][3], quat)


def test_object_centred_windows_hold_the_object():
    rng = np.random.default_rng(3)
    labels = np.zeros((72, 120), dtype=np.int64)
    labels[60:64, 100:104] = 3  # a small object near the bottom right corner
    labels[10:30, 10:40] = 1
    mug_seen = 0
    for _ in range(200):
        r0, c0 = _window(labels, (288, 480), (128, 192), True, rng)
        assert r0 % 4 == 0 and c0 % 4 == 0 and 0 <= r0 <= 160 and 0 <= c0 <= 288
        window = labels[r0 // 4 : (r0 + 128) // 4, c0 // 4 : (c0 + 192) // 4]
        assert window.any()
        mug_seen += bool((window == 3).any())
    assert mug_seen > 60  # a class drawn among those present: the small one gets about half the windows
    with pytest.raises(ConfigError):
        TrainConfig(object_crops=1.5)
    with pytest.raises(ConfigError):
        TrainConfig(flip=-0.1)
