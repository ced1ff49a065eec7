"""The picture of supportive grasp sampling (the paper's Fig. 7).

Left: the mesh at its pose from an oblique viewpoint with the selected grasp frames (x red = closing,
y green, z blue = approach) and the virtual top camera's frame (the long axes, drawn just above the
object rather than at its true height so that it stays in view). Right: the rendered virtual top depth
image with each selected grasp drawn as a line between its two mesh contacts projected into it (red,
the best one thickest) and, optionally, every top-view candidate scored on the mesh (thin: yellow for
positive quality, else coloured by the check that rejected it; grasps from side views show only as red
lines).

The 3D view uses :class:`regrasp.sim.render.MeshRenderer`, imported when the picture is drawn: a
picture is a consumer of the stage, not part of it.
"""

from __future__ import annotations

import numpy as np
import trimesh
from PIL import Image, ImageDraw

from regrasp.geometry.camera import CameraIntrinsics
from regrasp.geometry.transforms import check_pose
from regrasp.grasping.support import SupportGraspResult

#: Thin-line colours of rejected candidates by reason (table, palm, fingers, pads, no closure).
_REJECT_COLOURS = ((0, 0, 0), (60, 160, 60), (70, 110, 220), (170, 90, 200), (230, 130, 40), (140, 140, 140))

__all__ = ["depth_panel", "mesh_panel", "draw_support_grasps"]


def _depth_to_grey(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    d = np.asarray(depth, dtype=np.float64)
    lo = float(d[mask].min()) if mask.any() else float(d.min())
    hi = float(d.max())
    scaled = np.clip((d - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    grey = (40 + 200 * scaled).astype(np.uint8)  # near = dark, table = light
    return np.repeat(grey[..., None], 3, axis=2)


def depth_panel(result: SupportGraspResult, *, scale: int = 3, all_candidates: bool = True) -> Image.Image:
    """Return the depth image (upscaled by ``scale``) with the sampled grasps drawn between their contacts."""
    img = Image.fromarray(_depth_to_grey(result.view.depth, result.view.mask))
    img = img.resize((img.width * scale, img.height * scale), Image.Resampling.NEAREST)
    draw = ImageDraw.Draw(img)

    def line(uv: np.ndarray, colour: tuple[int, int, int], width: int) -> None:
        p = (uv + 0.5) * scale
        draw.line([tuple(p[0]), tuple(p[1])], fill=colour, width=width)

    if all_candidates:
        for uv, q, why in zip(result.candidates_uv, result.candidate_quality, result.candidate_reason):
            line(uv, (235, 200, 40) if q > 0 else _REJECT_COLOURS[int(why) % len(_REJECT_COLOURS)], 1)
    for rank, uv in enumerate(result.selected_uv):
        line(uv, (220, 30, 30), 3 if rank == 0 else 2)
        for p in (uv + 0.5) * scale:
            draw.ellipse([p[0] - 3, p[1] - 3, p[0] + 3, p[1] + 3], outline=(220, 30, 30), width=2)
    return img


def mesh_panel(
    result: SupportGraspResult,
    mesh: trimesh.Trimesh,
    T_world_obj: object,
    *,
    size: int = 480,
) -> Image.Image:
    """Return an oblique view of ``mesh`` at ``T_world_obj`` with the selected grasp frames and the camera frame."""
    from regrasp.sim.render import MeshRenderer, RenderFrame, RenderMesh, look_at

    T_world_obj = check_pose("T_world_obj", T_world_obj)
    verts = np.asarray(mesh.vertices) @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    frames = [RenderFrame(T_world_obj @ g.T_obj_grasp, length=0.03, radius=0.0025) for g in result.grasps[::2]]
    T_cam_draw = result.view.T_world_cam.copy()
    T_cam_draw[2, 3] = hi[2] + 0.6 * radius
    frames.append(RenderFrame(T_cam_draw, length=0.08, radius=0.004))
    distance = 3.2 * radius + 0.1
    eye = centre + distance * np.array([-0.55, -0.55, 0.63]) / np.linalg.norm([-0.55, -0.55, 0.63])
    f = 0.5 * size / np.tan(np.radians(22.0))
    K = CameraIntrinsics(width=size, height=size, fx=f, fy=f, cx=(size - 1) / 2, cy=(size - 1) / 2)
    with MeshRenderer(K, meshes=[RenderMesh(mesh, T_world_obj, (0.75, 0.75, 0.8, 0.55))], frames=frames) as r:
        rgb = r.render(look_at(eye, centre), depth=False, segmentation=False).rgb
    return Image.fromarray(rgb)


def draw_support_grasps(
    result: SupportGraspResult,
    mesh: trimesh.Trimesh,
    T_world_obj: object,
    *,
    size: int = 480,
    all_candidates: bool = True,
) -> Image.Image:
    """Return the Fig. 7 picture: grasps on the mesh (left) and on the rendered depth image (right).

    Args:
        result: what :func:`regrasp.grasping.sample_support_grasps` returned for ``mesh``.
        mesh: the object mesh (object frame) the grasps were sampled on.
        T_world_obj: (4, 4) the object pose they were sampled at.
        size: height of each panel in pixels.
        all_candidates: also draw every candidate scored on the mesh in the depth panel.
    """
    left = mesh_panel(result, mesh, T_world_obj, size=size)
    scale = max(1, int(round(size / result.view.depth.shape[0])))
    right = depth_panel(result, scale=scale, all_candidates=all_candidates)
    right = right.resize((int(round(right.width * size / right.height)), size), Image.Resampling.NEAREST)
    out = Image.new("RGB", (left.width + right.width, size), (255, 255, 255))
    out.paste(left, (0, 0))
    out.paste(right, (left.width, 0))
    return out
