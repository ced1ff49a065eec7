"""Training losses of the perception network (segmentation + PoseCNN-style dense pose targets)."""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

from regrasp.perception.network import NetOutput, upsample_logits

__all__ = ["DenseTargets", "LossTerms", "perception_loss"]


class DenseTargets(NamedTuple):
    """Ground truth at the network's output resolution (1/4 of the input).

    Attributes:
        labels: (B, h, w) int64 class per pixel (0 = background).
        direction: (B, 2, h, w) unit vector from each pixel to its object's projected centre.
        depth: (B, 1, h, w) camera-frame depth of the pixel's object's centre, metres.
        quaternion: (B, 4, h, w) allocentric orientation (x, y, z, w) of the pixel's object.
        full_labels: (B, H, W) int64 class per pixel at the input resolution, or None. When given, the
            segmentation term compares the logits upsampled to the input (bilinear, as the detector takes
            its masks) with these: labels sampled on the 1/4 grid cap the mask IoU of a 25-pixel object
            near 0.9 even for a perfect network (blocky boundaries).
    """

    labels: Tensor
    direction: Tensor
    depth: Tensor
    quaternion: Tensor
    full_labels: Tensor | None = None


class LossTerms(NamedTuple):
    """The weighted total and its parts (each a scalar tensor)."""

    total: Tensor
    segmentation: Tensor
    direction: Tensor
    depth: Tensor
    quaternion: Tensor


def perception_loss(
    out: NetOutput,
    target: DenseTargets,
    *,
    w_direction: float = 1.0,
    w_depth: float = 1.0,
    w_quaternion: float = 0.5,
    foreground_weight: float = 4.0,
) -> LossTerms:
    """Return the training loss: class-weighted cross-entropy + foreground-only pose terms.

    Objects cover a few percent of a tabletop image; without ``foreground_weight`` on the object
    classes the cross-entropy is met by calling nearly everything background (seen in training: the
    network collapsed onto background and the largest category).

    The quaternion term is ``1 - <q, q*>^2``, invariant to the sign of either quaternion (q and -q are
    the same rotation). Depth uses an L1 loss in decimetres, so that a few centimetres of error weigh
    about as much as the other terms near convergence without swamping them at the start.
    """
    weights = torch.full((out.logits.shape[1],), foreground_weight, dtype=out.logits.dtype, device=out.logits.device)
    weights[0] = 1.0
    if target.full_labels is not None:
        logits = upsample_logits(out.logits, tuple(target.full_labels.shape[-2:]))
        seg = F.cross_entropy(logits, target.full_labels, weight=weights)
    else:
        seg = F.cross_entropy(out.logits, target.labels, weight=weights)
    fg = (target.labels > 0).unsqueeze(1).float()
    n_fg = fg.sum().clamp(min=1.0)
    direction = (F.smooth_l1_loss(out.direction, target.direction, reduction="none", beta=0.1) * fg).sum() / n_fg
    depth = (torch.abs(out.depth - target.depth) * fg).sum() / n_fg * 10.0
    dot = (out.quaternion * target.quaternion).sum(dim=1, keepdim=True)
    quaternion = ((1.0 - dot**2) * fg).sum() / n_fg
    total = seg + w_direction * direction + w_depth * depth + w_quaternion * quaternion
    return LossTerms(total, seg, direction, depth, quaternion)
