"""Pictures of what perception found: masks, voted centres and estimated object axes over the RGB image."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw

from regrasp.perception.detector import Detection
from regrasp.perception.frame import RGBDFrame

__all__ = ["draw_detections"]

_COLOURS = ((230, 60, 60), (60, 170, 240), (250, 200, 40), (120, 220, 90), (200, 90, 220))


def draw_detections(frame: RGBDFrame, detections: Sequence[Detection], *, axis_length: float = 0.08,
                    scale: int = 2) -> Image.Image:
    """Return the frame's RGB image (upscaled by ``scale``) with each detection's mask, centre and axes.

    Axes: x red, y green, z blue, drawn from the estimated object origin.
    """
    img = frame.rgb.astype(np.float64)
    for i, det in enumerate(detections):
        colour = np.array(_COLOURS[i % len(_COLOURS)], dtype=np.float64)
        img[det.mask] = 0.5 * img[det.mask] + 0.5 * colour
    pil = Image.fromarray(img.astype(np.uint8)).resize((frame.rgb.shape[1] * scale, frame.rgb.shape[0] * scale),
                                                      Image.Resampling.NEAREST)
    draw = ImageDraw.Draw(pil)
    K = frame.intrinsics
    T_cam_world = np.linalg.inv(frame.T_world_cam)
    for det in detections:
        u, v = det.center_px * scale
        draw.line([(u - 6, v), (u + 6, v)], fill=(255, 255, 255), width=2)
        draw.line([(u, v - 6), (u, v + 6)], fill=(255, 255, 255), width=2)
        ends = det.T_world_obj @ np.array([[0, axis_length, 0, 0], [0, 0, axis_length, 0], [0, 0, 0, axis_length],
                                           [1, 1, 1, 1]], dtype=float)
        cam = (T_cam_world @ ends)[:3].T
        if np.any(cam[:, 2] <= 0.05):
            continue
        px = K.project(cam) * scale
        for j, rgb in enumerate(((255, 40, 40), (40, 220, 40), (60, 90, 255))):
            draw.line([tuple(px[0]), tuple(px[j + 1])], fill=rgb, width=3)
        draw.text((u + 8, v - 14), f"{det.category} {det.score:.2f}", fill=(255, 255, 255))
    return pil
