"""A classical detector without a network, kept as the benchmark's baseline.

Table-plane removal (RANSAC on the scene points), Euclidean clustering of what stands above the
plane (connected components of an occupancy grid), then per cluster a coarse pose from principal
component analysis (the longest axis taken as the object's z axis, the second as its x axis) and the
same multi-hypothesis ICP on the canonical mesh as the network detector. It cannot tell categories
apart: every cluster is returned as a candidate of the asked category.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from regrasp.config import option
from regrasp.perception.detector import CanonicalModel, Detection, DetectorBase, DetectorConfig
from regrasp.perception.frame import RGBDFrame

__all__ = ["ClassicalConfig", "ClassicalDetector", "fit_plane_ransac"]


@dataclass(frozen=True)
class ClassicalConfig:
    """Parameters of the classical baseline."""

    plane_threshold_m: float = option(0.008, "Points within this of the table plane belong to it.")
    ransac_iterations: int = option(200, "RANSAC plane hypotheses.")
    cluster_voxel_m: float = option(0.01, "Occupancy voxel of the clustering, metres.")
    min_cluster_points: int = option(150, "Smallest cluster kept as an object candidate.")
    max_height_m: float = option(0.45, "Points higher than this above the table are ignored.")


def fit_plane_ransac(points: np.ndarray, *, threshold: float, iterations: int,
                     rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Return the plane (unit normal n pointing up (+z), offset d; n.p + d = 0) with most inliers."""
    n_pts = len(points)
    best_count, best = -1, (np.array([0.0, 0.0, 1.0]), 0.0)
    idx = rng.integers(0, n_pts, size=(iterations, 3))
    a, b, c = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    normals[ok] /= norms[ok, None]
    normals[normals[:, 2] < 0] *= -1.0
    sample = points[rng.integers(0, n_pts, size=min(n_pts, 4000))]
    for k in np.nonzero(ok)[0]:
        d = -normals[k] @ a[k]
        count = int(np.sum(np.abs(sample @ normals[k] + d) < threshold))
        if count > best_count:
            best_count, best = count, (normals[k], float(d))
    n, d = best
    # Least-squares refit on the inliers.
    inl = points[np.abs(points @ n + d) < threshold]
    if len(inl) >= 3:
        centre = inl.mean(axis=0)
        _, _, vt = np.linalg.svd(inl - centre, full_matrices=False)
        n = vt[2] if vt[2][2] >= 0 else -vt[2]
        d = -float(n @ centre)
    return n, d


class ClassicalDetector(DetectorBase):
    """Plane removal + clustering + PCA, then ICP; the same ``detect`` interface as :class:`Detector`."""

    def __init__(self, *, canonical: dict[str, CanonicalModel] | None = None,
                 config: ClassicalConfig | None = None, icp: bool = True) -> None:
        self.config = DetectorConfig(icp=icp)
        self.classical = config or ClassicalConfig()
        self._canonical = dict(canonical or {})
        self.class_names = ("background", "spray_bottle", "watering_can", "mug")

    def detect(self, frame: RGBDFrame, category: str, *, rng: np.random.Generator | None = None,
               limit: int | None = None) -> list[Detection]:
        """Return every object-sized cluster above the table as a candidate of ``category``, largest first
        (the ``limit`` largest when given; only those are refined by ICP)."""
        frame.require_depth()
        rng = rng or np.random.default_rng(0)
        cfg = self.classical
        t0 = time.perf_counter()
        K = frame.intrinsics
        valid = frame.depth > 0
        v, u = np.nonzero(valid)
        points = frame.points_world(valid)
        n, d = fit_plane_ransac(points, threshold=cfg.plane_threshold_m, iterations=cfg.ransac_iterations, rng=rng)
        height = points @ n + d
        above = (height > cfg.plane_threshold_m) & (height < cfg.max_height_m)
        pts, pu, pv = points[above], u[above], v[above]
        if len(pts) < cfg.min_cluster_points:
            return []
        cells = np.floor((pts - pts.min(axis=0)) / cfg.cluster_voxel_m).astype(np.int64)
        grid = np.zeros(cells.max(axis=0) + 1, dtype=bool)
        grid[tuple(cells.T)] = True
        labels, n_labels = ndimage.label(grid, structure=np.ones((3, 3, 3)))
        point_label = labels[tuple(cells.T)]
        t_seg = time.perf_counter() - t0
        model = self.canonical(category)
        sizes = np.bincount(point_label, minlength=n_labels + 1)
        # Largest first (ties in label order), as the score below is the cluster's share of the points.
        kept = [lab for lab in sorted(range(1, n_labels + 1), key=lambda lab: (-sizes[lab], lab))
                if sizes[lab] >= cfg.min_cluster_points]
        detections = []
        for lab in kept if self.config.refine_all else kept[:limit]:
            sel = point_label == lab
            t1 = time.perf_counter()
            cp = pts[sel]
            centre = cp.mean(axis=0)
            _, _, vt = np.linalg.svd(cp - centre, full_matrices=False)
            z_axis, x_axis = vt[0], vt[1]
            R = np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], axis=1)
            T_world_centre = np.eye(4)
            T_world_centre[:3, :3], T_world_centre[:3, 3] = R, centre
            T_coarse = T_world_centre @ model.T_centre_obj
            mask = np.zeros(K.shape, dtype=bool)
            mask[pv[sel], pu[sel]] = True
            t_pose = time.perf_counter() - t1
            T_world_obj, inliers, t_icp = T_coarse, float("nan"), 0.0
            if self.config.icp:
                t2 = time.perf_counter()
                T_world_obj, inliers = self._refine(cp, model, T_coarse)
                t_icp = time.perf_counter() - t2
            detections.append(Detection(
                category=category, mask=mask, points_world=cp, T_world_obj=T_world_obj, T_world_obj_coarse=T_coarse,
                center_px=K.project((np.linalg.inv(frame.T_world_cam) @ np.append(centre, 1.0))[None, :3])[0],
                score=float(sel.sum()) / len(pts), icp_inlier_fraction=inliers,
                timings={"network": 0.0, "voting": t_seg, "pose": t_pose, "icp": t_icp},
            ))
        return detections[:limit]
