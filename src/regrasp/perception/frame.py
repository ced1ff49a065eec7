"""One RGB-D camera frame: what the robot's head camera delivers, and all the pipeline may look at."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from regrasp.errors import PerceptionError, ShapeError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.geometry.pointcloud import depth_to_points
from regrasp.geometry.transforms import check_pose, transform_points
from regrasp.typing import check_array

__all__ = ["RGBDFrame"]


@dataclass(frozen=True, eq=False)
class RGBDFrame:
    """A colour image with registered depth, the camera's intrinsics and its pose.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 metres along the optical axis; 0 or NaN = no reading.
        intrinsics: the camera; its size must match the images.
        T_world_cam: (4, 4) camera pose (OpenCV axes), from the robot's forward kinematics.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray

    def __post_init__(self) -> None:
        h, w = self.intrinsics.shape
        rgb = check_array("rgb", self.rgb, (h, w, 3), dtype=np.uint8)
        depth = check_array("depth", self.depth, (None, None), dtype=np.float32, finite=False)
        if depth.shape != (h, w):
            raise ShapeError("depth", expected=f"shape {(h, w)} (the intrinsics' height, width)",
                             got=f"shape {depth.shape}")
        object.__setattr__(self, "rgb", rgb)
        object.__setattr__(self, "depth", np.where(np.isfinite(depth), depth, 0.0).astype(np.float32))
        object.__setattr__(self, "T_world_cam", check_pose("T_world_cam", self.T_world_cam))

    @property
    def valid_depth_fraction(self) -> float:
        """Fraction of pixels with a depth reading."""
        return float(np.mean(self.depth > 0))

    def require_depth(self, *, min_fraction: float = 0.01) -> None:
        """Raise PerceptionError unless at least ``min_fraction`` of the pixels have depth."""
        if self.valid_depth_fraction < min_fraction:
            raise PerceptionError("depth image", expected=f"readings on at least {min_fraction:.0%} of the pixels",
                                  got=f"{self.valid_depth_fraction:.2%}", hint="is the camera covered or too close?")

    def points_world(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Return the (N, 3) world-frame points of the pixels with depth (inside ``mask`` when given)."""
        p_cam = depth_to_points(self.depth, self.intrinsics, mask=mask)
        return transform_points(self.T_world_cam, p_cam) if len(p_cam) else p_cam
