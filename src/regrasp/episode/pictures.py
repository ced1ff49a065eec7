"""Pictures of a trial's stages (the paper's Figs. 6, 7, 9, 10), written into the trial's folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from regrasp.episode.agent import AgentRun

__all__ = ["write_pictures"]


def _save(folder: Path, name: str, rgb: np.ndarray, out: dict[str, str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.png"
    tmp = path.with_suffix(".tmp.png")
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(tmp)
    tmp.replace(path)
    out[name] = path.name


def write_pictures(folder: Path, world: Any, run: AgentRun, instance: Any, config: Any,
                   pipeline: Any) -> dict[str, str]:
    """Write the stage pictures that the run got to; return stage -> file name (relative to ``folder``)."""
    out: dict[str, str] = {}
    if "initial" in run.frames:
        _save(folder, "observation", run.frames["initial"].rgb, out)
    if "initial" in run.frames and run.perceived is not None:
        from regrasp.perception.overlay import draw_detections

        _save(folder, "segmentation", np.asarray(draw_detections(run.frames["initial"], [run.perceived.detection])),
              out)
    if "in_hand" in run.frames:
        _save(folder, "in_hand_view", run.frames["in_hand"].rgb, out)
    _save(folder, "final", world.render_view(), out)
    return out
