"""Training the perception network on synthetic scenes (paper VI: Adam, synthetic data).

Scenes come from ``regrasp perception synth`` (npz files); dense targets are derived on load. The run
is seeded (weights init, batch order) and the resulting safetensors file records the command, the seed,
the data size and the final losses in its metadata, with the same record beside it as JSON.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from regrasp.config import option
from regrasp.errors import ArtifactError, ConfigError
from regrasp.perception.losses import DenseTargets, perception_loss
from regrasp.perception.network import DEPTH_SCALE_M, NetworkConfig, RegraspNet, save_weights
from regrasp.perception.synth import SynthScene, load_scene
from regrasp.perception.targets import dense_targets

__all__ = ["TrainConfig", "TrainResult", "network_input", "batch_input", "scene_tensors", "train", "pad_to",
           "mirror_sample"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    """Training run of the perception network."""

    steps: int = option(6000, "Optimiser steps.")
    batch_size: int = option(8, "Scenes per step.")
    lr: float = option(2e-3, "Adam learning rate at the start (cosine decay to 5% of it).")
    weight_decay: float = option(1e-5, "Adam weight decay.")
    seed: int = option(0, "Seed of the weight initialisation and of the batch order.")
    threads: int = option(2, "torch CPU threads.")
    log_every: int = option(50, "Steps between loss reports.")
    crop_h: int = option(192, "Height of the random training crops, pixels (multiple of 32; 0 = whole image).")
    crop_w: int = option(320, "Width of the random training crops, pixels (multiple of 32; 0 = whole image).")
    init_weights: str = option("", "Start from these weights (a safetensors file) instead of a fresh network.")
    checkpoint_every: int = option(250, "Steps between checkpoints written to the output file (0 = only at the end).")
    foreground_weight: float = option(4.0, "Cross-entropy weight of the object classes against the background's 1 "
                                      "(higher: fewer missed object pixels, more background called an object).")
    object_crops: float = option(0.0, "Fraction of the training crops centred on an object (a class drawn among the "
                                 "scene's, then one of its pixels; the rest anywhere); each scene of a batch gets a "
                                 "window of its own. Objects cover ~4 % of a tabletop image: centred crops spend "
                                 "more of each step on them and on the distractors beside them.")
    flip: float = option(0.0, "Probability of mirroring a crop left-right (the categories are mirror-symmetric about "
                         "their xz plane, so a mirrored view is a view of the same category: direction u negated, "
                         "the allocentric rotation R -> Rx(pi) R Ry(pi)).")
    full_resolution: bool = option(False, "Segmentation loss on the logits upsampled to the input resolution "
                                   "against per-pixel labels (the detector's masks), instead of on the 1/4 grid.")
    channels_last: bool = option(True, "Train on channels-last (NHWC) tensors: oneDNN's CPU convolutions run about "
                                 "twice as fast per step on this layout (same maths).")
    background_scale: float = option(1.0, "Recorded in the weights for the detector (its class is the argmax with "
                                     "the background probability scaled by this); training does not use it.")

    def __post_init__(self) -> None:
        if (self.steps < 1 or self.batch_size < 1 or not self.lr > 0 or self.threads < 1
                or not self.foreground_weight > 0 or not 0.0 <= self.object_crops <= 1.0 or not 0.0 <= self.flip <= 1.0
                or not self.background_scale > 0):
            raise ConfigError("TrainConfig", expected="steps, batch_size, threads >= 1, lr > 0, foreground_weight > 0, "
                              "object_crops and flip in [0, 1], background_scale > 0", got=str(self))
        if self.crop_h % 32 or self.crop_w % 32 or self.crop_h < 0 or self.crop_w < 0:
            raise ConfigError("TrainConfig crop", expected="multiples of 32 (0 = no crop)",
                              got=f"{self.crop_h}x{self.crop_w}")


@dataclass(frozen=True)
class TrainResult:
    """What a training run produced."""

    weights: Path
    steps: int
    seconds: float
    final_losses: dict[str, float]
    n_scenes: int


def pad_to(x: np.ndarray, multiple: int = 32) -> np.ndarray:
    """Zero-pad the last two axes of ``x`` (..., H, W) at the bottom/right to multiples of ``multiple``."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    return np.pad(x, [(0, 0)] * (x.ndim - 2) + [(0, ph), (0, pw)])


def network_input(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Return the (4, H', W') float32 network input (padded to multiples of 32) from RGB (H, W, 3) and depth."""
    compact_rgb = pad_to(rgb.transpose(2, 0, 1))
    compact_depth = pad_to(np.nan_to_num(depth, nan=0.0)[None].astype(np.float32))
    return batch_input(compact_rgb[None], compact_depth[None])[0]


def scene_tensors(scene: SynthScene) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """Return compact padded arrays of one scene: (rgb (3, H', W') uint8, depth (1, H', W') float16,
    (labels, direction, depth, quaternion) targets on the 1/4 grid, then the (H', W') uint8 class per
    pixel). :func:`batch_input` turns the first two into network input; keeping them compact lets
    thousands of scenes stay in memory."""
    rgb = pad_to(scene.rgb.transpose(2, 0, 1))
    depth = pad_to(np.nan_to_num(scene.depth, nan=0.0)[None]).astype(np.float16)
    tg = dense_targets(scene.instance_map, scene.class_ids, scene.T_cam_centre, scene.intrinsics)
    h, w = rgb.shape[1] // 4, rgb.shape[2] // 4

    def fit(a: np.ndarray) -> np.ndarray:
        out = np.zeros(a.shape[:-2] + (h, w), dtype=a.dtype)
        out[..., : a.shape[-2], : a.shape[-1]] = a
        return out

    quat = fit(tg.quaternion)
    quat[3][fit(tg.labels) == 0] = 1.0
    classes = np.zeros(scene.instance_map.shape, dtype=np.uint8)
    for k, c in enumerate(scene.class_ids):
        classes[scene.instance_map == k] = c
    return rgb, depth, (fit(tg.labels), fit(tg.direction), fit(tg.depth), quat, pad_to(classes))


#: The mirror's action on an allocentric quaternion (x, y, z, w): Rx(pi) R Ry(pi) = (-y, -x, w, z) (the image
#: mirror is -Rx(pi) in the camera frame, the object's xz-plane symmetry -Ry(pi) in its own frame).
_MIRROR_QUAT = np.array([[0, -1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], dtype=np.float32)


def mirror_sample(rgb: np.ndarray, depth: np.ndarray, targets: Sequence[np.ndarray]
                  ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Mirror one training sample left-right: image, depth and the dense targets (as :func:`scene_tensors`)."""
    labels, direction, centre_depth, quat, *rest = targets
    direction = direction[..., ::-1].copy()
    direction[0] *= -1.0
    quat = np.einsum("ij,jhw->ihw", _MIRROR_QUAT, quat[..., ::-1])
    flipped = [labels[..., ::-1], direction, centre_depth[..., ::-1], quat] + [t[..., ::-1] for t in rest]
    return rgb[..., ::-1], depth[..., ::-1], [np.ascontiguousarray(t) for t in flipped]


def _window(labels: np.ndarray, shape: tuple[int, int], crop: tuple[int, int], centred: bool,
            rng: np.random.Generator) -> tuple[int, int]:
    """Top-left (row, col) of a crop on the 4-pixel grid: around a random object cell when ``centred``
    (a class drawn among those present, then one of its cells, so that small classes get their share)."""
    H, W = shape
    ch, cw = crop
    r_max, c_max = (H - ch) // 4, (W - cw) // 4
    present = np.unique(labels[labels > 0])
    if centred and len(present):
        cls = present[int(rng.integers(len(present)))]
        rows, cols = np.nonzero(labels == cls)
        k = int(rng.integers(len(rows)))
        # The object anywhere in the middle half of the window, not always at its centre.
        r = int(rows[k]) - ch // 8 + int(rng.integers(-ch // 16, ch // 16 + 1))
        c = int(cols[k]) - cw // 8 + int(rng.integers(-cw // 16, cw // 16 + 1))
        return 4 * int(np.clip(r, 0, r_max)), 4 * int(np.clip(c, 0, c_max))
    return 4 * int(rng.integers(0, r_max + 1)), 4 * int(rng.integers(0, c_max + 1))


def batch_input(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Network input (B, 4, H, W) float32 from compact (B, 3, H, W) uint8 RGB and (B, 1, H, W) depth."""
    return np.concatenate([rgb.astype(np.float32) / 255.0 - 0.5, depth.astype(np.float32) / DEPTH_SCALE_M], axis=1)


def _save(model: RegraspNet, out: Path, config: TrainConfig, command: str, n_scenes: int, seconds: float,
          running: dict[str, float], step: int) -> Path:
    """Write weights plus the run's record (metadata and a JSON sibling); a checkpoint has step < steps."""
    record = {
        "command": command,
        "seed": str(config.seed),
        "n_scenes": str(n_scenes),
        "steps_done": str(step),
        "train_config": json.dumps(asdict(config)),
        "train_seconds": f"{seconds:.0f}",
        "final_losses": json.dumps({k: round(v, 5) for k, v in running.items()}),
        "background_scale": repr(config.background_scale),
    }
    model.eval()
    path = save_weights(model, out, metadata=record)
    path.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    return path


def train(
    scene_paths: Sequence[Path],
    out: Path,
    *,
    config: TrainConfig | None = None,
    network: NetworkConfig | None = None,
    command: str = "",
    progress: Callable[[int, int, dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train a network on the given scene files and write it to ``out`` (safetensors).

    Args:
        scene_paths: npz files written by :func:`regrasp.perception.synth.save_scene`.
        out: the weights file to write (its ``.json`` sibling gets the training record).
        config: the training run; network: the architecture (class names must cover the scenes').
        command: the command line that started the run, for the record.
        progress: called as ``progress(step, steps, losses)`` every ``log_every`` steps.
    """
    config = config or TrainConfig()
    if not scene_paths:
        raise ArtifactError("training data", expected="at least one scene file", got="none",
                            hint="generate scenes with `regrasp perception synth --count N --out DIR`")
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    first = load_scene(scene_paths[0])
    network = network or NetworkConfig(class_names=first.class_names)
    if tuple(first.class_names) != tuple(network.class_names):
        raise ConfigError("training classes", expected=str(network.class_names), got=str(first.class_names))
    # Scenes are small (~0.2 MB each): load them all once instead of re-reading files every step.
    data = [scene_tensors(load_scene(p)) for p in scene_paths]
    if config.init_weights:
        from regrasp.perception.network import load_weights

        model, _ = load_weights(config.init_weights)
        if model.config.class_names != network.class_names:
            raise ConfigError("init_weights classes", expected=str(network.class_names),
                              got=str(model.config.class_names))
    else:
        model = RegraspNet(network)
    # torch 2.13's oneDNN backward aborts (heap corruption) on channels-last layers 8 channels wide (tiny test
    # networks); such networks train on NCHW.
    channels_last = config.channels_last and min(model.config.widths) >= 16
    if channels_last:
        model = model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=config.lr, total_steps=config.steps, pct_start=0.05,
                                                final_div_factor=20.0)
    t0 = time.perf_counter()
    running: dict[str, float] = {}
    order = rng.permutation(len(data))
    cursor = 0
    for step in range(1, config.steps + 1):
        if cursor + config.batch_size > len(order):
            order, cursor = rng.permutation(len(data)), 0
        idx = order[cursor : cursor + config.batch_size]
        cursor += config.batch_size
        H, W = data[int(idx[0])][0].shape[-2:]
        ch, cw = min(config.crop_h or H, H), min(config.crop_w or W, W)
        samples = []
        for i in idx:
            rgb_i, depth_i, targets_i = data[int(i)]
            if (ch, cw) != (H, W):
                # A window per scene, on the 4-pixel grid so that the 1/4 targets stay aligned.
                r0, c0 = _window(targets_i[0], (H, W), (ch, cw), bool(rng.uniform() < config.object_crops), rng)
                rgb_i, depth_i = rgb_i[..., r0 : r0 + ch, c0 : c0 + cw], depth_i[..., r0 : r0 + ch, c0 : c0 + cw]
                grid = [t[..., r0 // 4 : (r0 + ch) // 4, c0 // 4 : (c0 + cw) // 4] for t in targets_i[:4]]
                targets_i = (*grid, targets_i[4][r0 : r0 + ch, c0 : c0 + cw])
            if config.flip and rng.uniform() < config.flip:
                rgb_i, depth_i, targets_i = mirror_sample(rgb_i, depth_i, targets_i)  # type: ignore[assignment]
            samples.append((rgb_i, depth_i, targets_i))
        rgb = np.stack([s[0] for s in samples])
        depth = np.stack([s[1] for s in samples])
        targets = [np.stack([s[2][j] for s in samples]) for j in range(5)]
        x = torch.from_numpy(batch_input(rgb, depth))
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        parts = [torch.from_numpy(np.ascontiguousarray(t)) for t in targets]
        full = parts[4].long() if config.full_resolution else None
        target = DenseTargets(parts[0], parts[1], parts[2], parts[3], full)
        terms = perception_loss(model(x), target, foreground_weight=config.foreground_weight)
        opt.zero_grad(set_to_none=True)
        terms.total.backward()
        opt.step()
        sched.step()
        for name, value in terms._asdict().items():
            running[name] = 0.9 * running.get(name, float(value.detach())) + 0.1 * float(value.detach())
        if progress is not None and (step % config.log_every == 0 or step == config.steps):
            progress(step, config.steps, dict(running))
        if config.checkpoint_every and step % config.checkpoint_every == 0 and step < config.steps:
            _save(model, out, config, command, len(data), time.perf_counter() - t0, running, step)
            model.train()
    seconds = time.perf_counter() - t0
    path = _save(model, out, config, command, len(data), seconds, running, config.steps)
    log.info("trained %d steps in %.0f s -> %s", config.steps, seconds, path)
    return TrainResult(weights=path, steps=config.steps, seconds=seconds, final_losses=dict(running),
                       n_scenes=len(data))
