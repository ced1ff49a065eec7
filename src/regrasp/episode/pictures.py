"""Pictures of a trial's stages (the paper's Figs. 6, 7, 9, 10), written into the trial's folder.

What the robot saw and computed (head-camera observation, segmentation and pose, the registered mesh
over the image, the supportive grasp candidates, the handover plan, the in-hand view with the
corrected model) and what happened (overview snapshots taken by the trial at the supportive grasp,
the observation pose, the functional grasp and the use).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from regrasp.episode.agent import AgentRun
from regrasp.geometry.transforms import invert
from regrasp.perception.frame import RGBDFrame

__all__ = ["write_pictures", "project_points", "STAGE_TITLES"]

#: Picture name -> caption, in the order a report shows them.
STAGE_TITLES = {
    "observation": "Head camera (RGB), robot self-filtered for perception",
    "segmentation": "Segmentation and 6D pose (Fig. 6)",
    "registration": "Registered (deformed) canonical model over the image, functional grasp",
    "reposition": "No supportive grasp to hand over: the object moved on the table (top view), then observed again",
    "support_grasps": "Supportive grasp candidates (Fig. 7)",
    "handover": "Handover plan: handover configuration / initial supportive grasp",
    "supportive_grasp": "Supportive grasp executed",
    "in_hand_view": "In-hand view at the observation pose, corrected model (Fig. 10c)",
    "functional_grasp": "Functional grasp (Fig. 9)",
    "functional_grasp_close": "Functional grasp, close-up of the functional hand",
    "use": "Functional use, close-up: trigger pulled / can tilted",
    "final": "End of the trial",
}


def _save(folder: Path, name: str, rgb: Any, out: dict[str, str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.png"
    tmp = folder / f".{name}.tmp.png"
    img = rgb if isinstance(rgb, Image.Image) else Image.fromarray(np.asarray(rgb, dtype=np.uint8))
    img.save(tmp)
    tmp.replace(path)
    out[name] = path.name


def project_points(frame: RGBDFrame, points_world: np.ndarray) -> np.ndarray:
    """Return (N, 2) pixel coordinates of world points in ``frame`` (NaN behind the camera)."""
    T = invert(frame.T_world_cam)
    p = points_world @ T[:3, :3].T + T[:3, 3]
    K = frame.intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([K.fx * p[:, 0] / p[:, 2] + K.cx, K.fy * p[:, 1] / p[:, 2] + K.cy], axis=1)
    uv[p[:, 2] <= 0] = np.nan
    return uv


def _overlay_model(frame: RGBDFrame, points_obj: np.ndarray, T_world_obj: np.ndarray, *,
                   T_world_grasp: np.ndarray | None = None, scale: int = 2) -> Image.Image:
    """The frame with model points (object frame) drawn at ``T_world_obj`` and an optional grasp frame."""
    img = Image.fromarray(frame.rgb).resize((frame.rgb.shape[1] * scale, frame.rgb.shape[0] * scale),
                                            Image.Resampling.BILINEAR)
    draw = ImageDraw.Draw(img)
    world = points_obj @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    for u, v in project_points(frame, world)[::3]:
        if np.isfinite(u) and np.isfinite(v):
            draw.point((u * scale, v * scale), fill=(255, 200, 0))
    if T_world_grasp is not None:
        o = T_world_grasp[:3, 3]
        axes = np.stack([o] + [o + 0.06 * T_world_grasp[:3, i] for i in range(3)])
        uv = project_points(frame, axes) * scale
        for i, colour in enumerate(((230, 40, 40), (40, 200, 40), (40, 80, 240))):
            if np.all(np.isfinite(uv[[0, i + 1]])):
                draw.line([tuple(uv[0]), tuple(uv[i + 1])], fill=colour, width=3)
    return img


def write_pictures(folder: Path, world: Any, run: AgentRun, snapshots: dict[str, np.ndarray],
                   pipeline: Any) -> dict[str, str]:
    """Write the stage pictures the run got to; return picture name -> file name (relative to ``folder``).

    Args:
        folder: the trial's folder.
        world: the simulated world (for the end-of-trial overview).
        run: what the agent saw and planned.
        snapshots: overview pictures the trial took during the episode, by name.
        pipeline: the pipeline (its planning world, for the handover picture).
    """
    out: dict[str, str] = {}
    if "initial" in run.frames:
        _save(folder, "observation", run.frames["initial"].rgb, out)
    p = run.perceived
    if "initial" in run.frames and p is not None:
        from regrasp.perception.overlay import draw_detections

        frame = run.frames["initial"]
        _save(folder, "segmentation", draw_detections(frame, [p.detection]), out)
        _save(folder, "registration", _overlay_model(frame, np.asarray(p.mesh.vertices), p.T_world_obj,
                                                     T_world_grasp=p.T_world_obj @ p.T_obj_functional), out)
    if run.moves:
        from regrasp.planning.reposition_picture import draw_reposition

        before, move = run.moves[-1]
        _save(folder, "reposition", draw_reposition(move, before.T_world_obj, before.T_obj_functional,
                                                    before.model_points, pipeline.table_top,
                                                    pipeline.world.support_shoulder), out)
    if run.initial is not None and p is not None:
        from regrasp.grasping.figure import draw_support_grasps
        from regrasp.planning.picture import render_plan

        _save(folder, "support_grasps", draw_support_grasps(run.initial.support, p.mesh, p.T_world_obj), out)
        _save(folder, "handover", render_plan(pipeline.world, run.initial.handover, p.mesh, p.T_world_obj,
                                              width=480, height=360), out)
    for name in ("supportive_grasp",):
        if name in snapshots:
            _save(folder, name, snapshots[name], out)
    if "in_hand" in run.frames and p is not None:
        frame = run.frames["in_hand"]
        if run.correction is not None:
            _save(folder, "in_hand_view", _overlay_model(frame, p.model_points, run.correction.measurement.T_world_obj),
                  out)
        else:
            _save(folder, "in_hand_view", frame.rgb, out)
    for name in ("functional_grasp", "functional_grasp_close", "use"):
        if name in snapshots:
            _save(folder, name, snapshots[name], out)
    _save(folder, "final", world.render_view(), out)
    return out
