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

__all__ = ["TrainConfig", "TrainResult", "network_input", "batch_input", "scene_tensors", "train", "pad_to"]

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

    def __post_init__(self) -> None:
        if (self.steps < 1 or self.batch_size < 1 or not self.lr > 0 or self.threads < 1
                or not self.foreground_weight > 0):
            raise ConfigError("TrainConfig", expected="steps, batch_size, threads >= 1, lr > 0, foreground_weight > 0",
                              got=str(self))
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
    (labels, direction, depth, quaternion) targets on the 1/4 grid). :func:`batch_input` turns the
    first two into network input; keeping them compact lets thousands of scenes stay in memory."""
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
    return rgb, depth, (fit(tg.labels), fit(tg.direction), fit(tg.depth), quat)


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
        rgb = np.stack([data[i][0] for i in idx])
        depth = np.stack([data[i][1] for i in idx])
        targets = [np.stack([data[i][2][j] for i in idx]) for j in range(4)]
        H, W = rgb.shape[-2:]
        ch, cw = min(config.crop_h or H, H), min(config.crop_w or W, W)
        if (ch, cw) != (H, W):
            # One random window per batch, on the 4-pixel grid so that targets stay aligned.
            r0 = 4 * int(rng.integers(0, (H - ch) // 4 + 1))
            c0 = 4 * int(rng.integers(0, (W - cw) // 4 + 1))
            rgb, depth = rgb[..., r0 : r0 + ch, c0 : c0 + cw], depth[..., r0 : r0 + ch, c0 : c0 + cw]
            targets = [t[..., r0 // 4 : (r0 + ch) // 4, c0 // 4 : (c0 + cw) // 4] for t in targets]
        x = torch.from_numpy(batch_input(rgb, depth))
        parts = [torch.from_numpy(np.ascontiguousarray(t)) for t in targets]
        target = DenseTargets(parts[0], parts[1], parts[2], parts[3])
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
