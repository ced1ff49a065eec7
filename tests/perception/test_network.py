"""The perception network: shapes, a few training steps reduce the loss, weights round trip, bad files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from regrasp.errors import ArtifactError, ConfigError
from regrasp.perception.losses import DenseTargets, perception_loss
from regrasp.perception.network import NetworkConfig, RegraspNet, load_weights, save_weights

TINY = NetworkConfig(widths=(8, 8, 16, 16, 24), decoder_width=16)


def _toy_batch(b=4, h=64, w=96, seed=0):
    """Squares of class 1 or 2 on a flat background, with exact dense targets."""
    g = torch.Generator().manual_seed(seed)
    x = torch.zeros(b, 4, h, w)
    x[:, 3] = 0.6  # depth of the table, scaled
    labels = torch.zeros(b, h // 4, w // 4, dtype=torch.int64)
    direction = torch.zeros(b, 2, h // 4, w // 4)
    depth = torch.zeros(b, 1, h // 4, w // 4)
    quat = torch.zeros(b, 4, h // 4, w // 4)
    quat[:, 3] = 1.0
    for i in range(b):
        cls = int(torch.randint(1, 3, (1,), generator=g))
        r0, c0 = (int(v) for v in torch.randint(2, 8, (2,), generator=g))
        x[i, :3, 4 * r0 : 4 * r0 + 24, 4 * c0 : 4 * c0 + 24] = torch.tensor([1.0, 0.2, 0.2])[:, None, None] * cls
        x[i, 3, 4 * r0 : 4 * r0 + 24, 4 * c0 : 4 * c0 + 24] = 0.5
        labels[i, r0 : r0 + 6, c0 : c0 + 6] = cls
        vv, uu = torch.meshgrid(torch.arange(h // 4).float(), torch.arange(w // 4).float(), indexing="ij")
        vec = torch.stack([c0 + 2.5 - uu, r0 + 2.5 - vv])
        direction[i] = vec / vec.norm(dim=0).clamp(min=1e-6)
        depth[i] = 1.0
    return x, DenseTargets(labels, direction, depth, quat)


def test_output_shapes_and_units():
    net = RegraspNet(TINY).eval()
    out = net(torch.zeros(2, 4, 64, 96))
    assert out.logits.shape == (2, 4, 16, 24)
    assert out.direction.shape == (2, 2, 16, 24) and out.quaternion.shape == (2, 4, 16, 24)
    torch.testing.assert_close(out.direction.norm(dim=1), torch.ones(2, 16, 24))
    torch.testing.assert_close(out.quaternion.norm(dim=1), torch.ones(2, 16, 24))
    assert bool((out.depth > 0).all())
    with pytest.raises(ConfigError):
        net(torch.zeros(1, 4, 60, 96))  # not divisible by 32


def test_default_model_fits_the_size_budget():
    n = sum(p.numel() for p in RegraspNet().parameters())
    assert n * 4 < 20 * 2**20  # float32 weights under 20 MB


def test_a_few_training_steps_reduce_the_loss():
    torch.manual_seed(0)
    torch.set_num_threads(1)  # tiny tensors: more threads only add contention
    net = RegraspNet(TINY)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    x, target = _toy_batch()
    losses = []
    for _ in range(40):
        terms = perception_loss(net(x), target)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        losses.append(float(terms.total.detach()))
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_quaternion_loss_is_sign_invariant():
    x, target = _toy_batch(b=1)
    net = RegraspNet(TINY).eval()
    with torch.no_grad():
        out = net(x)
    flipped = out._replace(quaternion=-out.quaternion)
    assert float(perception_loss(out, target).quaternion) == pytest.approx(
        float(perception_loss(flipped, target).quaternion))


def test_weights_round_trip(tmp_path):
    net = RegraspNet(TINY).eval()
    path = save_weights(net, tmp_path / "net.safetensors", metadata={"seed": "3"})
    loaded, meta = load_weights(path)
    assert meta["seed"] == "3" and loaded.config == TINY
    x = torch.randn(1, 4, 64, 64)
    torch.testing.assert_close(loaded(x).logits, net(x).logits)


def test_bad_weight_files(tmp_path):
    with pytest.raises(ArtifactError):
        load_weights(tmp_path / "missing.safetensors")
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(ArtifactError):
        load_weights(broken)
    path = save_weights(RegraspNet(TINY), tmp_path / "net.safetensors")
    data = bytearray(path.read_bytes())
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(ArtifactError):
        load_weights(truncated)
