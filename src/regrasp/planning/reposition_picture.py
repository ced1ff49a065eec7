"""A top view of a move of the object on the table (:mod:`regrasp.planning.reposition`).

The table top's outline, the object's surface points where it lay (grey) and where the move sets it down
(blue), the grasp that carries it (a green cross before, a dark green one after), the functional grasp before
and after (red dots, joined by a line), and the supportive shoulder (a black ring): at a glance, the body
now lies toward the supportive arm and the functional grasp away from it.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from regrasp.planning.reposition import RepositionPlan, TableTop
from regrasp.typing import FloatArray, Pose, check_array

__all__ = ["draw_reposition"]


def draw_reposition(plan: RepositionPlan, T_world_obj: Pose, T_obj_functional: Pose, points_obj: object,
                    table: TableTop, shoulder: object, *, size: int = 480, margin: float = 0.05) -> Image.Image:
    """Return a ``size`` x ``size`` RGB top view (world x up the picture, y to its left) of ``plan``.

    Args:
        plan: the move.
        T_world_obj: (4, 4) the object where it lay; T_obj_functional: (4, 4) its functional grasp.
        points_obj: (N, 3) object surface points (object frame).
        table: the table top; shoulder: (3,) the supportive shoulder (world).
        margin: metres shown around the object's two places and the shoulder.
    """
    pts = check_array("points_obj", points_obj, ("N", 3))
    before = pts @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    after = pts @ plan.T_world_obj_place[:3, :3].T + plan.T_world_obj_place[:3, 3]
    s = check_array("shoulder", shoulder, (3,))
    g0 = (T_world_obj @ plan.grasp.T_obj_grasp)[:3, 3]
    g1 = (plan.T_world_obj_place @ plan.grasp.T_obj_grasp)[:3, 3]
    f0 = (T_world_obj @ T_obj_functional)[:3, 3]
    f1 = (plan.T_world_obj_place @ T_obj_functional)[:3, 3]
    xy = np.concatenate([before[:, :2], after[:, :2], s[None, :2]])
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    scale = (size - 1) / float(np.max(hi - lo))

    def uv(p: FloatArray) -> tuple[float, float]:
        # x forward is up the picture, y (the robot's left) is to the left.
        return float((hi[1] - p[1]) * scale), float((hi[0] - p[0]) * scale)

    img = Image.new("RGB", (size, size), (250, 250, 247))
    draw = ImageDraw.Draw(img)
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=np.float64) * table.half
    outline = [uv(table.centre + table.R[:, :2] @ c) for c in corners]
    draw.polygon(outline, outline=(150, 120, 90))
    for points, colour in ((before, (170, 170, 170)), (after, (60, 110, 220))):
        for p in points[:: max(1, len(points) // 800)]:
            u, v = uv(p)
            draw.point((u, v), fill=colour)
    for p, colour in ((g0, (40, 170, 60)), (g1, (20, 100, 30))):
        u, v = uv(p)
        draw.line([(u - 7, v), (u + 7, v)], fill=colour, width=3)
        draw.line([(u, v - 7), (u, v + 7)], fill=colour, width=3)
    (u0, v0), (u1, v1) = uv(f0), uv(f1)
    draw.line([(u0, v0), (u1, v1)], fill=(210, 60, 50), width=2)
    for u, v in ((u0, v0), (u1, v1)):
        draw.ellipse([u - 5, v - 5, u + 5, v + 5], fill=(210, 60, 50))
    u, v = uv(s)
    draw.ellipse([u - 8, v - 8, u + 8, v + 8], outline=(0, 0, 0), width=2)
    draw.text((8, 8), f"turned {plan.yaw_deg:+.0f} deg; functional grasp {plan.gain * 100:.0f} cm farther from the "
                      "supportive shoulder (ring)", fill=(0, 0, 0))
    draw.text((8, size - 20), "grey: where it lay; blue: where it is set down; green: the grasp", fill=(0, 0, 0))
    return img
