"""Write a list of frames as a video: mp4 through imageio-ffmpeg when it is installed, else an animated GIF."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from regrasp.errors import ConfigError, ShapeError

__all__ = ["write_video"]


def write_video(frames: Sequence[np.ndarray], path: str | Path, *, fps: float = 15.0) -> Path:
    """Write ``frames`` ((H, W, 3) uint8 each, all the same size) to ``path``; return the path written.

    A ``.mp4`` path is written with imageio-ffmpeg (H.264); without it, or for a ``.gif`` path, an
    animated GIF is written with Pillow beside it (the suffix becomes ``.gif``).

    Raises:
        ConfigError: no frames, or a non-positive rate.
        ShapeError: frames of different sizes or not (H, W, 3) uint8.
    """
    if not frames:
        raise ConfigError("video frames", expected="at least one frame", got="none")
    if not (np.isfinite(fps) and fps > 0):
        raise ConfigError("fps", expected="a rate > 0", got=repr(fps))
    shape = np.asarray(frames[0]).shape
    for i, f in enumerate(frames):
        a = np.asarray(f)
        if a.shape != shape or a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
            raise ShapeError(f"video frame {i}", expected=f"(H, W, 3) uint8 like frame 0 {shape}",
                             got=f"{a.shape} {a.dtype}")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() != ".gif":
        try:
            import imageio.v2 as imageio

            # H.264 wants even sizes; pad by one pixel where needed.
            h, w = shape[0] + shape[0] % 2, shape[1] + shape[1] % 2
            with imageio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=1) as writer:
                for f in frames:
                    a = np.asarray(f)
                    if a.shape[:2] != (h, w):
                        a = np.pad(a, ((0, h - a.shape[0]), (0, w - a.shape[1]), (0, 0)), mode="edge")
                    writer.append_data(a)  # type: ignore[attr-defined]
            return out
        except ImportError:
            out = out.with_suffix(".gif")
    from PIL import Image

    images = [Image.fromarray(np.asarray(f)) for f in frames]
    images[0].save(out, save_all=True, append_images=images[1:], duration=int(round(1000.0 / fps)), loop=0)
    return out
