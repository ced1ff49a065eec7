"""Time-of-flight depth noise of a Kinect v2-like sensor, applied to an exact rendered depth image.

The model follows Fankhauser et al., *Kinect v2 for mobile robot navigation: evaluation and modeling*
(ICAR 2015), the paper's ref. [15]:

- axial noise, standard deviation in millimetres growing with distance ``z`` (metres) and with the
  incidence angle ``theta`` between the viewing ray and the surface normal::

      sigma_z(z, theta) = 1.5 - 0.5 z + 0.3 z^2 + 0.1 z^1.5 theta^2 / (pi/2 - theta)^2

- lateral noise: the reading of a pixel is taken from a neighbour displaced by a Gaussian of
  ``lateral_px`` pixels (what blurs depth edges sideways);
- flying pixels: at depth discontinuities a ToF pixel integrates foreground and background, so a
  fraction of edge pixels reads a depth in between;
- dropouts: pixels without a reading (0), more likely at grazing incidence and at the image border.

All parts can be switched off (``DepthNoiseConfig.off()``) for tests that need exact depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from regrasp.config import option
from regrasp.errors import ConfigError, ShapeError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.typing import check_array

__all__ = ["DepthNoiseConfig", "apply_depth_noise", "axial_sigma_m", "incidence_angles"]


@dataclass(frozen=True)
class DepthNoiseConfig:
    """Parameters of the time-of-flight depth noise model."""

    axial_scale: float = option(1.0, "Multiplier on the Fankhauser axial noise model (0 disables it).")
    lateral_px: float = option(0.5, "Std. dev. of the lateral pixel displacement, pixels (0 disables it).")
    flying_fraction: float = option(0.3, "Fraction of depth-edge pixels that read a mixed (flying) depth.")
    edge_jump_m: float = option(0.03, "Depth jump between neighbours that counts as a depth edge, metres.")
    dropout_rate: float = option(0.005, "Probability that a pixel facing the camera has no reading.")
    grazing_dropout_deg: float = option(80.0, "Incidence angle above which readings drop out, degrees.")
    min_range_m: float = option(0.5, "Closest valid range; nearer readings are dropped (Kinect v2: 0.5 m).")
    max_range_m: float = option(4.5, "Farthest valid range; farther readings are dropped.")

    def __post_init__(self) -> None:
        for name in ("axial_scale", "lateral_px", "flying_fraction", "dropout_rate", "edge_jump_m"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"DepthNoiseConfig.{name}", expected=">= 0", got=str(getattr(self, name)))
        if not 0 <= self.flying_fraction <= 1 or not 0 <= self.dropout_rate <= 1:
            raise ConfigError("DepthNoiseConfig fractions", expected="in [0, 1]",
                              got=f"flying={self.flying_fraction}, dropout={self.dropout_rate}")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise ConfigError("DepthNoiseConfig range", expected="0 <= min_range_m < max_range_m",
                              got=f"{self.min_range_m}..{self.max_range_m}")

    @classmethod
    def off(cls) -> DepthNoiseConfig:
        """Return a configuration that leaves depth exact (only the range limits stay)."""
        return cls(axial_scale=0.0, lateral_px=0.0, flying_fraction=0.0, dropout_rate=0.0,
                   grazing_dropout_deg=90.0, min_range_m=0.0, max_range_m=1e9)


def axial_sigma_m(z: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Return the axial noise standard deviation in metres for depths ``z`` (m) and incidence ``theta`` (rad)."""
    z = np.asarray(z, dtype=np.float64)
    theta = np.clip(np.asarray(theta, dtype=np.float64), 0.0, np.radians(89.0))
    mm = 1.5 - 0.5 * z + 0.3 * z**2 + 0.1 * z**1.5 * theta**2 / (np.pi / 2 - theta) ** 2
    return np.maximum(mm, 0.5) * 1e-3


def incidence_angles(depth: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Return (H, W) angles (rad) between each pixel's viewing ray and the surface normal from depth.

    Normals come from one-sided differences of the back-projected points; pixels without a valid
    neighbourhood get 0.
    """
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    z = depth.astype(np.float64)
    pts = np.stack([(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z], axis=-1)
    du = np.zeros_like(pts)
    dv = np.zeros_like(pts)
    # One-sided differences, taking per pixel the side with the smaller depth step, so that a depth
    # edge (two surfaces) is not mistaken for one steep surface.
    fwd, bwd = pts[:, 2:] - pts[:, 1:-1], pts[:, 1:-1] - pts[:, :-2]
    du[:, 1:-1] = np.where((np.abs(fwd[..., 2]) < np.abs(bwd[..., 2]))[..., None], fwd, bwd)
    fwd, bwd = pts[2:] - pts[1:-1], pts[1:-1] - pts[:-2]
    dv[1:-1] = np.where((np.abs(fwd[..., 2]) < np.abs(bwd[..., 2]))[..., None], fwd, bwd)
    normal = np.cross(du, dv)
    norm = np.linalg.norm(normal, axis=-1)
    ray_norm = np.linalg.norm(pts, axis=-1)
    valid = (norm > 1e-12) & (ray_norm > 1e-9) & (z > 0)
    dot = np.abs(np.sum(normal * pts, axis=-1))
    cos = np.divide(dot, norm * ray_norm, out=np.ones_like(z), where=valid)
    return np.arccos(np.clip(cos, 0.0, 1.0))


def apply_depth_noise(
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    rng: np.random.Generator,
    config: DepthNoiseConfig | None = None,
) -> np.ndarray:
    """Return a noisy copy of an exact depth image.

    Args:
        depth: (H, W) float depth along the optical axis in metres; 0 or NaN = no reading.
        intrinsics: the camera, whose size must match ``depth``.
        rng: the random generator (the noise is reproducible from its seed).
        config: noise parameters; the defaults model a Kinect v2 at tabletop range.

    Returns:
        (H, W) float32 depth in metres, 0 where there is no reading.
    """
    config = config or DepthNoiseConfig()
    depth = check_array("depth", depth, (None, None), finite=False)
    if depth.shape != intrinsics.shape:
        raise ShapeError("depth", expected=f"shape {intrinsics.shape} (the intrinsics' height, width)",
                         got=f"shape {depth.shape}")
    z = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0)
    valid = z > 0
    h, w = z.shape
    out = z.copy()

    if config.lateral_px > 0:
        dv = np.rint(rng.normal(0.0, config.lateral_px, size=(h, w))).astype(np.int64)
        du = np.rint(rng.normal(0.0, config.lateral_px, size=(h, w))).astype(np.int64)
        rows = np.clip(np.arange(h)[:, None] + dv, 0, h - 1)
        cols = np.clip(np.arange(w)[None, :] + du, 0, w - 1)
        out = z[rows, cols]
        valid = out > 0

    theta = incidence_angles(out, intrinsics)
    if config.axial_scale > 0:
        sigma = axial_sigma_m(out, theta) * config.axial_scale
        out = np.where(valid, out + rng.normal(size=(h, w)) * sigma, 0.0)

    if config.flying_fraction > 0:
        # A pixel beside a depth jump integrates both surfaces: read a depth between its own and the
        # farthest neighbour's.
        padded = np.pad(out, 1, mode="edge")
        neighbours = np.stack([padded[1:-1, :-2], padded[1:-1, 2:], padded[:-2, 1:-1], padded[2:, 1:-1]])
        far = np.where(neighbours > 0, neighbours, out[None]).max(axis=0)
        edge = valid & (far - out > config.edge_jump_m)
        fly = edge & (rng.random((h, w)) < config.flying_fraction)
        mix = rng.random((h, w))
        out = np.where(fly, out + mix * (far - out), out)

    drop = np.zeros((h, w), dtype=bool)
    if config.dropout_rate > 0:
        drop |= rng.random((h, w)) < config.dropout_rate
    drop |= theta > np.radians(config.grazing_dropout_deg)
    drop |= (out < config.min_range_m) | (out > config.max_range_m)
    out = np.where(valid & ~drop, out, 0.0)
    return out.astype(np.float32)
