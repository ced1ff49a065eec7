"""Training on a few synthetic scenes: the loss falls and the run is recorded beside the weights."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from regrasp.errors import ArtifactError, ConfigError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.objects.instance import ObjectInstance
from regrasp.perception.network import NetworkConfig, load_weights
from regrasp.perception.synth import DEFAULT_HEAD_CAMERA, SynthConfig, render_scene, save_scene
from regrasp.perception.train import TrainConfig, train

CLASSES = ("background", "spray_bottle", "mug")
TINY = NetworkConfig(class_names=CLASSES, widths=(8, 8, 16, 16, 24), decoder_width=16)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    out = tmp_path_factory.mktemp("scenes")
    cam = DEFAULT_HEAD_CAMERA.__class__(**{**DEFAULT_HEAD_CAMERA.__dict__,
                                          "intrinsics": CameraIntrinsics.kinect_v2(0.125)})
    meshes = {"spray_bottle": trimesh.creation.box(extents=(0.06, 0.09, 0.22)),
              "mug": trimesh.creation.cylinder(radius=0.05, height=0.1, sections=24)}
    instances = []
    for name, mesh in meshes.items():
        mesh.apply_translation([0, 0, -mesh.bounds[0][2]])
        instances.append(ObjectInstance(id=name, category=name, mesh=mesh, T_obj_functional=np.eye(4),
                                        functional_point=np.zeros(3)))
    paths = []
    for i in range(3):
        sc = render_scene(np.random.default_rng(i), instances, CLASSES, camera=cam,
                          config=SynthConfig(min_objects=2, max_objects=3))
        paths.append(save_scene(sc, out / f"scene_{i:06d}.npz"))
    return paths


def test_loss_falls_and_the_run_is_recorded(scenes, tmp_path):
    losses = []
    cfg = TrainConfig(steps=40, batch_size=3, lr=5e-3, log_every=1, crop_h=96, crop_w=160, threads=1)
    result = train(scenes, tmp_path / "net.safetensors", config=cfg, network=TINY, command="test",
                   progress=lambda step, steps, terms: losses.append(terms["total"]))
    assert len(losses) == 40
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])
    record = json.loads((tmp_path / "net.json").read_text())
    assert record["seed"] == "0" and record["n_scenes"] == "3" and record["command"] == "test"
    model, meta = load_weights(result.weights)
    assert model.config.class_names == CLASSES and meta["n_scenes"] == "3"


def test_bad_training_input(scenes, tmp_path):
    with pytest.raises(ArtifactError):
        train([], tmp_path / "x.safetensors")
    with pytest.raises(ConfigError):
        TrainConfig(crop_h=100)
    with pytest.raises(ConfigError):
        train(scenes, tmp_path / "x.safetensors", config=TrainConfig(steps=1),
              network=NetworkConfig(class_names=("background", "mug")))


def test_training_continues_from_given_weights(scenes, tmp_path):
    first = train(scenes, tmp_path / "a.safetensors", network=TINY,
                  config=TrainConfig(steps=2, batch_size=2, crop_h=96, crop_w=160, threads=1))
    cont = train(scenes, tmp_path / "b.safetensors", network=TINY,
                 config=TrainConfig(steps=2, batch_size=2, crop_h=96, crop_w=160, threads=1,
                                    init_weights=str(first.weights)))
    a, _ = load_weights(first.weights)
    b, meta = load_weights(cont.weights)
    assert a.config == b.config and meta["steps_done"] == "2"
    assert any(not np.allclose(x.detach().numpy(), y.detach().numpy()) for x, y in zip(a.parameters(), b.parameters()))


def test_foreground_weight_is_checked_and_used(scenes):
    import torch

    from regrasp.perception.losses import DenseTargets, perception_loss
    from regrasp.perception.network import NetOutput

    with pytest.raises(ConfigError):
        TrainConfig(foreground_weight=0.0)
    # Half the pixels object, half background, the network sure of the background everywhere: a larger
    # object weight makes the misses on the objects count more in the weighted mean.
    labels = torch.zeros((1, 2, 2), dtype=torch.int64)
    labels[0, 0] = 1
    logits = torch.zeros((1, 3, 2, 2))
    logits[:, 0] = 3.0
    out = NetOutput(logits, torch.zeros((1, 2, 2, 2)), torch.zeros((1, 1, 2, 2)), torch.zeros((1, 4, 2, 2)))
    target = DenseTargets(labels, torch.zeros((1, 2, 2, 2)), torch.zeros((1, 1, 2, 2)), torch.zeros((1, 4, 2, 2)))
    low = perception_loss(out, target, foreground_weight=1.0).segmentation
    high = perception_loss(out, target, foreground_weight=4.0).segmentation
    miss, hit = -torch.log_softmax(logits[0, :, 0, 0], 0)[1], -torch.log_softmax(logits[0, :, 0, 0], 0)[0]
    assert torch.isclose(low, (miss + hit) / 2) and torch.isclose(high, (4 * miss + hit) / 5)


def test_extra_training_instances_lie_in_the_training_seed_range():
    from regrasp.objects.category import TRAINING_SEED_BASE, get_category
    from regrasp.perception.cli import _instances

    base = _instances(("mug",))
    more = _instances(("mug",), 2)
    assert len(base) == len(get_category("mug").training) and len(more) == len(base) + 2
    extra = more[len(base):]
    assert all(inst.seed >= TRAINING_SEED_BASE for inst in extra)
    assert {inst.seed for inst in extra}.isdisjoint({inst.seed for inst in base})
    assert not np.allclose(extra[0].mesh.extents, extra[1].mesh.extents)
