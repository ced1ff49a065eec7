"""A Light-Weight-RefineNet-style encoder-decoder on RGB-D with PoseCNN-style dense heads (paper IV-B).

The paper used Light-Weight RefineNet (Nekrasov et al., BMVC 2018) on a ResNet-50 backbone and added
dense outputs for the direction to the projected object centre, the object's depth and its orientation
as a quaternion (after PoseCNN, Xiang et al.). Here the backbone is a small residual network sized for
CPU inference (the shipped model must stay under 20 MB), the decoder keeps the RefineNet structure:
per level a 1x1 adaptation, a sum with the upsampled coarser level and chained residual pooling (CRP).

Outputs (all at 1/4 of the input resolution):

- ``logits``: (B, C, h, w) class scores, class 0 = background;
- ``direction``: (B, 2, h, w) unit vector (du, dv) from each pixel to its object's projected centre;
- ``depth``: (B, 1, h, w) depth (metres, camera z) of the object's centre;
- ``quaternion``: (B, 4, h, w) unit quaternion (x, y, z, w) of the object's *allocentric* orientation
  (relative to the viewing ray through its centre; see :mod:`regrasp.perception.targets`).

Plain torch: torchvision does not import beside the CPU torch build these machines use.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import torch.nn.functional as F
from torch import Tensor, nn

from regrasp.errors import ArtifactError, ConfigError

__all__ = ["NetworkConfig", "NetOutput", "RegraspNet", "save_weights", "load_weights", "DEPTH_SCALE_M",
           "upsample_logits"]

#: Input depth is divided by this before entering the network (tabletop range ~0.5-2 m).
DEPTH_SCALE_M = 2.0
_FORMAT = "regrasp-perception-net/1"


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture of the perception network."""

    class_names: tuple[str, ...] = ("background", "spray_bottle", "watering_can", "mug")
    widths: tuple[int, ...] = (24, 32, 64, 96, 128)
    decoder_width: int = 48
    crp_stages: int = 2
    in_channels: int = 4
    extra: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.class_names) < 2 or self.class_names[0] != "background":
            raise ConfigError("NetworkConfig.class_names", expected="('background', <category>, ...)",
                              got=str(self.class_names))
        if len(self.widths) != 5 or min(self.widths) < 1:
            raise ConfigError("NetworkConfig.widths", expected="5 positive widths (stem, 4 stages)",
                              got=str(self.widths))

    @property
    def n_classes(self) -> int:
        """Number of classes including the background."""
        return len(self.class_names)


class NetOutput(NamedTuple):
    """Dense predictions at 1/4 resolution; see the module docstring for each field."""

    logits: Tensor
    direction: Tensor
    depth: Tensor
    quaternion: Tensor


def _conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout))


class _Residual(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.a = _conv_bn(cin, cout, 3, stride)
        self.b = _conv_bn(cout, cout, 3, 1)
        self.skip = nn.Identity() if (cin == cout and stride == 1) else _conv_bn(cin, cout, 1, stride)

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(self.b(F.relu(self.a(x))) + self.skip(x))


class _CRP(nn.Module):
    """Chained residual pooling: repeated 5x5 max-pool + 1x1 conv, each stage added to the result."""

    def __init__(self, width: int, stages: int) -> None:
        super().__init__()
        self.convs = nn.ModuleList(nn.Conv2d(width, width, 1, bias=False) for _ in range(stages))

    def forward(self, x: Tensor) -> Tensor:
        out = x = F.relu(x)
        for conv in self.convs:
            x = conv(F.max_pool2d(x, 5, stride=1, padding=2))
            out = out + x
        return out


class RegraspNet(nn.Module):
    """The encoder-decoder; ``forward`` takes (B, 4, H, W) RGB-D (H, W divisible by 32)."""

    def __init__(self, config: NetworkConfig | None = None) -> None:
        super().__init__()
        self.config = config or NetworkConfig()
        w = self.config.widths
        d = self.config.decoder_width
        self.stem = nn.Sequential(_conv_bn(self.config.in_channels, w[0], 3, 2), nn.ReLU(inplace=True))  # 1/2
        self.stages = nn.ModuleList([
            nn.Sequential(_Residual(w[0], w[1], 2), _Residual(w[1], w[1], 1)),  # 1/4
            nn.Sequential(_Residual(w[1], w[2], 2), _Residual(w[2], w[2], 1)),  # 1/8
            nn.Sequential(_Residual(w[2], w[3], 2), _Residual(w[3], w[3], 1)),  # 1/16
            nn.Sequential(_Residual(w[3], w[4], 2), _Residual(w[4], w[4], 1)),  # 1/32
        ])
        self.adapt = nn.ModuleList(nn.Conv2d(c, d, 1, bias=False) for c in w[1:])
        self.crp = nn.ModuleList(_CRP(d, self.config.crp_stages) for _ in w[1:])
        self.fuse = nn.ModuleList(nn.Conv2d(d, d, 1, bias=False) for _ in w[1:])
        self.trunk = nn.Sequential(_conv_bn(d, d, 3), nn.ReLU(inplace=True))
        self.head_logits = nn.Conv2d(d, self.config.n_classes, 1)
        self.head_direction = nn.Conv2d(d, 2, 1)
        self.head_depth = nn.Conv2d(d, 1, 1)
        self.head_quaternion = nn.Conv2d(d, 4, 1)

    def forward(self, x: Tensor) -> NetOutput:
        if x.ndim != 4 or x.shape[1] != self.config.in_channels or x.shape[2] % 32 or x.shape[3] % 32:
            raise ConfigError("network input", expected=f"(B, {self.config.in_channels}, H, W) with H, W "
                              "divisible by 32", got=str(tuple(x.shape)))
        feats = []
        h = self.stem(x)
        for stage in self.stages:
            h = stage(h)
            feats.append(h)
        y: Tensor | None = None
        for level in range(len(feats) - 1, -1, -1):
            a = self.adapt[level](feats[level])
            if y is not None:
                a = a + F.interpolate(y, size=a.shape[-2:], mode="bilinear", align_corners=False)
            y = self.fuse[level](self.crp[level](a))
        assert y is not None  # four levels always run
        t = self.trunk(y)
        direction = F.normalize(self.head_direction(t), dim=1, eps=1e-6)
        quaternion = F.normalize(self.head_quaternion(t), dim=1, eps=1e-6)
        depth = F.softplus(self.head_depth(t)) * DEPTH_SCALE_M
        return NetOutput(self.head_logits(t), direction, depth, quaternion)


def upsample_logits(logits: Tensor, size: tuple[int, ...]) -> Tensor:
    """Return (B, C, H, W) class scores at the input resolution from the (B, C, h, w) ones on the 1/4 grid.

    Bilinear with ``align_corners=False``: output cell i stands for input pixel 4 i + 1.5, the grid
    convention of :mod:`regrasp.perception.targets`. ``size`` (H, W) may be smaller than 4 (h, w) (an
    unpadded image): the map is upsampled by exactly 4 and cut.
    """
    h, w = logits.shape[-2:]
    up = F.interpolate(logits, size=(4 * h, 4 * w), mode="bilinear", align_corners=False)
    return up[..., : size[0], : size[1]]


def save_weights(model: RegraspNet, path: str | Path, *, metadata: dict[str, str] | None = None) -> Path:
    """Write the model's weights and its config to a safetensors file (atomically)."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"format": _FORMAT, "config": json.dumps(asdict(model.config))}
    meta.update(metadata or {})
    tmp = path.with_suffix(path.suffix + ".tmp")
    state = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(tmp), metadata=meta)
    tmp.replace(path)
    return path


def load_weights(path: str | Path) -> tuple[RegraspNet, dict[str, str]]:
    """Return the model stored at ``path`` (in eval mode) and the file's metadata.

    Raises:
        ArtifactError: the file is missing, not a regrasp network, or its tensors do not fit the config.
    """
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"network weights {path}", expected="an existing safetensors file", got="no such file",
                            hint="train one with `regrasp perception train` or reinstall the package")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = dict(f.metadata() or {})
            state = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError) as exc:
        raise ArtifactError(f"network weights {path}", expected="a readable safetensors file", got=str(exc)) from None
    if meta.get("format") != _FORMAT:
        raise ArtifactError(f"network weights {path}", expected=f"format {_FORMAT!r}", got=repr(meta.get("format")))
    try:
        raw = json.loads(meta["config"])
        fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()}
        config = NetworkConfig(**fields)
        model = RegraspNet(config)
        model.load_state_dict(state, strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ArtifactError(f"network weights {path}", expected="tensors matching the stored config",
                            got=str(exc).splitlines()[0]) from None
    model.eval()
    return model, meta
