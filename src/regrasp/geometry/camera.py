"""Pinhole camera intrinsics (OpenCV convention: x right, y down, z forward)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from regrasp.errors import ConfigError
from regrasp.typing import FloatArray

__all__ = ["CameraIntrinsics", "KINECT_V2_COLOR"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Intrinsics of a pinhole camera without distortion.

    Attributes:
        width, height: image size in pixels.
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels (pixel centres at integer coordinates: the top-left pixel's
            centre is (0, 0)).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ConfigError("camera size", expected="positive width and height", got=f"{self.width}x{self.height}")
        if not (np.isfinite(self.fx) and np.isfinite(self.fy) and self.fx > 0 and self.fy > 0):
            raise ConfigError("camera focal length", expected="finite fx, fy > 0", got=f"fx={self.fx}, fy={self.fy}")
        if not (np.isfinite(self.cx) and np.isfinite(self.cy)):
            raise ConfigError("camera principal point", expected="finite cx, cy", got=f"cx={self.cx}, cy={self.cy}")

    @property
    def K(self) -> FloatArray:
        """The (3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape as (height, width), the order of numpy image arrays."""
        return (self.height, self.width)

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view in degrees."""
        return float(np.degrees(2.0 * np.arctan2(self.height / 2.0, self.fy)))

    def scaled(self, factor: float) -> CameraIntrinsics:
        """Return the intrinsics of the same camera with the image resized by ``factor``."""
        if not factor > 0:
            raise ConfigError("scale factor", expected="> 0", got=str(factor))
        return CameraIntrinsics(
            width=int(round(self.width * factor)),
            height=int(round(self.height * factor)),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
        )

    def project(self, points_cam: FloatArray) -> FloatArray:
        """Return pixel coordinates (N, 2) of camera-frame points (N, 3) (z > 0 assumed)."""
        p = np.asarray(points_cam, dtype=float)
        z = p[:, 2]
        return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)

    @classmethod
    def kinect_v2(cls, scale: float = 0.25) -> CameraIntrinsics:
        """Return Kinect v2 colour-camera intrinsics (1920x1080, ~84 x 54 deg) resized by ``scale``."""
        return KINECT_V2_COLOR.scaled(scale) if scale != 1.0 else KINECT_V2_COLOR


#: Kinect v2 colour camera (depth registered to it), typical factory calibration.
KINECT_V2_COLOR = CameraIntrinsics(width=1920, height=1080, fx=1060.0, fy=1060.0, cx=959.5, cy=539.5)
