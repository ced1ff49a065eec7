"""Physical consistency of a pose hypothesis with the depth image and the table.

ICP scores a pose by how well the observed points lie on the model; a single view of a nearly
symmetric object fits several poses about as well (a lying spray bottle turned 180 degrees about its
axis puts its grip where the grip was and its trigger into the table). Two facts a fit does not use
tell them apart:

* free space: wherever the camera measured depth ``d`` at a pixel, nothing lies between the camera
  and ``d``; model points that project there in front of the measurement (by more than a tolerance)
  contradict the image;
* support: the object rests on the table, so no model point lies below the table plane.

:func:`view_consistency` measures both; :func:`choose_consistent_pose` refines a few turned copies of a
pose by ICP and keeps the one with the best fit minus its violations.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from regrasp.geometry.icp import RegistrationTarget, register
from regrasp.geometry.transforms import check_pose, invert
from regrasp.perception.frame import RGBDFrame
from regrasp.typing import FloatArray, Pose, check_points

_log = logging.getLogger(__name__)

__all__ = ["Consistency", "view_consistency", "nearest_reading", "turned_copies", "cube_copies",
           "rank_consistent_poses", "choose_consistent_pose"]


#: Observed points in the ICP stages of :func:`rank_consistent_poses` before the last. The first two of its
#: three stages took 70% of the time on a spray bottle's ~2000 points (4 mm voxels) and only pull the
#: model in; the last stage, on every point, sets the pose and its score.
COARSE_POINTS: int | None = 500


@dataclass(frozen=True)
class Consistency:
    """How well a pose agrees with the image and the table.

    Attributes:
        free_space: fraction of the model points seen in the image that lie in front of the measured depth.
        below_table: fraction of the model points below the table plane.
        inlier_fraction: observed points on the model surface (the ICP fit), NaN when not measured.
    """

    free_space: float
    below_table: float
    inlier_fraction: float = float("nan")

    @property
    def score(self) -> float:
        """Fit minus violations (higher is better)."""
        fit = 0.0 if not np.isfinite(self.inlier_fraction) else self.inlier_fraction
        return fit - 2.0 * self.free_space - 10.0 * self.below_table


def view_consistency(frame: RGBDFrame, model_points_obj: object, T_world_obj: object, *, table_z: float | None,
                     tolerance: float = 0.015, table_tolerance: float = 0.005) -> Consistency:
    """Return the free-space and support violations of the model placed at ``T_world_obj``.

    Args:
        frame: the view the pose was estimated from.
        model_points_obj: (M, 3) surface samples of the model (object frame).
        T_world_obj: (4, 4) the hypothesis.
        table_z: height of the table plane (None: no support check).
        tolerance: depth slack (m) before a model point counts as in free space (sensor noise, model error).
        table_tolerance: how far (m) below the plane a point may lie before it counts.
    """
    pts = check_points("model_points_obj", model_points_obj)
    T = check_pose("T_world_obj", T_world_obj)
    world = pts @ T[:3, :3].T + T[:3, 3]
    below = float(np.mean(world[:, 2] < table_z - table_tolerance)) if table_z is not None else 0.0
    T_cam_world = invert(frame.T_world_cam)
    cam = world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    K = frame.intrinsics
    z = cam[:, 2]
    front = z > 1e-3
    u = np.round(K.fx * cam[front, 0] / z[front] + K.cx).astype(np.int64)
    v = np.round(K.fy * cam[front, 1] / z[front] + K.cy).astype(np.int64)
    inside = (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    if not np.any(inside):
        return Consistency(free_space=1.0, below_table=below)
    # The nearest reading around each pixel: a model point on the silhouette that rounds onto a pixel
    # seeing the table behind is not a contradiction.
    d = nearest_reading(frame.depth, v[inside], u[inside])
    zm = z[front][inside]
    measured = np.isfinite(d)
    if not np.any(measured):
        return Consistency(free_space=0.0, below_table=below)
    violation = zm[measured] < d[measured] - tolerance
    return Consistency(free_space=float(np.mean(violation)), below_table=below)


def nearest_reading(depth: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Return (N,) the smallest positive depth in the 3x3 pixels around each (v, u) (inf where there is none).

    The same values as ``minimum_filter(where(depth > 0, depth, inf), size=3)[v, u]`` (border pixels take
    their in-image neighbours, as the filter's reflection does), from nine gathers at the N pixels rather
    than a filter over the whole image (20 ms a call at 960 x 540, four calls per ranking).
    """
    h, w = depth.shape
    best = np.full(len(v), np.inf, dtype=depth.dtype)
    for dv in (-1, 0, 1):
        rows = np.clip(v + dv, 0, h - 1)
        for du in (-1, 0, 1):
            d = depth[rows, np.clip(u + du, 0, w - 1)]
            best = np.minimum(best, np.where(d > 0, d, np.inf))
    return best


def turned_copies(T_world_obj: object, centre_obj: object) -> FloatArray:
    """Return (4, 4, 4): the pose, then turned by 180 degrees about the object's x, y, z axes through a centre.

    (Quarter turns about the standing axis were tried too: on 30 spray bottle trials they won where they
    were wrong as often as they fixed an error, so they are not among the hypotheses.)
    """
    T = check_pose("T_world_obj", T_world_obj)
    c = np.asarray(centre_obj, dtype=np.float64).reshape(3)
    out = [T]
    for axis in range(3):
        R = -np.eye(3)
        R[axis, axis] = 1.0  # 180 degrees about that axis
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, c - R @ c
        out.append(T @ M)
    return np.stack(out)


def cube_copies(T_world_obj: object, centre_obj: object) -> FloatArray:
    """Return (24, 4, 4): the pose turned by the cube's 24 rotations about the object's axes through a centre."""
    from regrasp.geometry.rotations import cube_rotations

    T = check_pose("T_world_obj", T_world_obj)
    c = np.asarray(centre_obj, dtype=np.float64).reshape(3)
    out = np.repeat(T[None], 24, axis=0)
    for k, R in enumerate(cube_rotations()):
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, c - R @ c
        out[k] = T @ M
    return out


def rank_consistent_poses(frame: RGBDFrame, points_world: object, target: RegistrationTarget, T_world_obj: object, *,
                          table_z: float | None, max_distance: float = 0.02, final_distance: float = 0.005,
                          voxel: float = 0.004, turns: str = "half",
                          coarse_points: int | None = COARSE_POINTS) -> list[tuple[Pose, Consistency, int]]:
    """Refine the pose and turned copies of it by ICP; return (pose, consistency, turn index), best first.

    ``turns``: "half" (the three 180-degree turns, :func:`turned_copies`) or "cube" (the 24 rotations of
    the cube, :func:`cube_copies`). Index 0 is the given pose; on equal scores it comes first.
    ``coarse_points``: observed points (of the ``voxel`` copy) in the ICP stages before the last
    (:func:`regrasp.geometry.icp.register`; None: all).
    """
    obs = check_points("points_world", points_world, min_points=10)
    out: list[tuple[Pose, Consistency, int]] = []
    copies = cube_copies(T_world_obj, target.centroid) if turns == "cube" else turned_copies(T_world_obj,
                                                                                            target.centroid)
    for k, T0 in enumerate(copies):
        res = register(obs, target, T_init=invert(T0), max_correspondence_distance=max_distance,
                       final_distance=final_distance, voxel=voxel, inlier_distance=0.006,
                       viewpoint=frame.T_world_cam[:3, 3], coarse_points=coarse_points)
        T = invert(res.T_target_source)
        c = view_consistency(frame, target.points, T, table_z=table_z)
        c = Consistency(c.free_space, c.below_table, res.inlier_fraction)
        _log.debug("pose hypothesis %d: %s, score %.3f", k, c, c.score)
        out.append((T, c, k))
    # A turned copy must beat the given pose clearly to overtake it.
    return sorted(out, key=lambda e: -(e[1].score + (0.01 if e[2] == 0 else 0.0)))


def choose_consistent_pose(frame: RGBDFrame, points_world: object, target: RegistrationTarget, T_world_obj: object, *,
                           table_z: float | None, max_distance: float = 0.02, final_distance: float = 0.005,
                           voxel: float = 0.004) -> tuple[Pose, Consistency, int]:
    """Return the most consistent of :func:`rank_consistent_poses` (pose, consistency, turn index)."""
    return rank_consistent_poses(frame, points_world, target, T_world_obj, table_z=table_z, max_distance=max_distance,
                                 final_distance=final_distance, voxel=voxel)[0]
