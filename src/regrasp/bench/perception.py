"""``regrasp bench perception``: segmentation and 6D pose on held-out synthetic scenes of novel instances.

Scenes are rendered like the training data (head camera, procedural backgrounds, distractors, Kinect v2
depth noise), but with novel instances from test seeds, lying on the table as in the pipeline. Every
visible instance (>= ``min_visible_px`` pixels) is a ground-truth object; detections of its category
are matched to it by mask IoU >= 0.5.

Definitions:

- ``miou``: semantic mean IoU over the categories (the network's class per pixel: argmax of the class
  scores upsampled bilinearly to the image, with the background's probability scaled by the weights'
  ``background_scale``, against the ground-truth class map; ``miou_grid``: the class per output cell
  repeated over its 4 x 4 pixels, as ``miou`` was measured before: a 25-pixel object loses ~0.1 IoU to
  the blocky cells even when every cell is right),
  accumulated over all scenes; for the classical baseline, which cannot tell categories apart, the
  IoU of its object masks against all objects; ``miou_detections``: the same of the detector's
  final segmentation (the union of its detections' masks, labelled with their category);
- ``detection_rate``: matched ground-truth objects / all ground-truth objects;
- ``pos_err_mm``: distance between the estimated and the true centre of the object's bounding box
  (the canonical model's box centre placed by the estimated pose) — the origin of a novel instance is
  not comparable across shapes of different size, its centre is;
- ``rot_err_deg``: geodesic angle between estimated and true object rotation;
- the pose keys are the pipeline's rigid pose: the detector's ICP pose, then the most consistent of
  it and its turns about the object's axes (free space of the depth image, the table;
  :func:`regrasp.perception.consistency.rank_consistent_poses`, on the points above the table as the
  pipeline does); ``*_icp_only``: the detector's ICP pose alone; ``*_floor``: ICP of the true mask's
  points against the canonical model started from the true pose, i.e. what a rigid canonical model
  can reach on a novel instance at best (shape mismatch, depth noise);
- ``per_category`` / ``per_n_objects``: detection rate and pose errors by category and by the number of
  category instances in the scene;
- ``inhand_*``: in-hand refinement of an object displaced in the hand by up to 3 cm / 25 degrees,
  seen at the observation pose ~0.6 m in front of the head camera with a box standing in for the
  hand, refined against the instance's true mesh (the registered mesh of the pipeline; this isolates
  the in-hand ICP);
- ``segment_pose_s``: network + voting + pose per frame; ``icp_s``: ICP per detection.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from regrasp.config import option

DESCRIPTION = "segmentation, 6D pose and in-hand refinement on held-out synthetic scenes (perception issue)"

CATEGORIES = ("spray_bottle", "watering_can", "mug")

#: Observed points lower than this above the table are dropped before the consistency ranking (the
#: pipeline's ``PipelineConfig.table_margin``).
_TABLE_MARGIN = 0.006


@dataclass(frozen=True)
class Config:
    """Benchmark size and inputs."""

    scenes: int = option(200, "Held-out scenes.")
    inhand: int = option(60, "In-hand refinement cases.")
    instances_per_category: int = option(20, "Novel instances per category (test seeds from --seed).")
    seed: int = option(10_000, "First test seed of the instances; scenes use (seed, i).")
    weights: str = option("", "Network weights (default: the shipped model).")
    min_visible_px: int = option(300, "Smaller ground-truth objects (occluded, cut off) are not counted.")
    baseline: bool = option(True, "Also run the classical baseline.")
    full_resolution_masks: bool = option(False, "The detector's masks at the image resolution "
                                         "(DetectorConfig.full_resolution_masks; off, the pipeline's setting: the "
                                         "cells of the 1/4 grid).")
    flip_average: bool = option(False, "The detector averages the class scores of the image and its mirror "
                                "(DetectorConfig.flip_average).")
    threads: int = option(1, "torch threads of the network (the pipeline's setting: on 2 loaded cores one thread is "
                          "faster than two).")


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 0.0


def _errors(rows: list[dict[str, Any]], suffix: str = "", key: str = "") -> dict[str, float]:
    from regrasp.bench.common import percentile

    pos = [r["pos_mm" + key] for r in rows if r.get("matched") and "pos_mm" + key in r]
    rot = [r["rot_deg" + key] for r in rows if r.get("matched") and "rot_deg" + key in r]
    return {
        f"pos_err_mm_median{suffix}": percentile(pos, 50) if pos else float("nan"),
        f"rot_err_deg_median{suffix}": percentile(rot, 50) if rot else float("nan"),
        f"pos_err_mm_p90{suffix}": percentile(pos, 90) if pos else float("nan"),
        f"rot_err_deg_p90{suffix}": percentile(rot, 90) if rot else float("nan"),
    }


def _group(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    return {"n_objects": n, "detection_rate": sum(bool(r["matched"]) for r in rows) / max(n, 1), **_errors(rows)}


def _summary(rows: list[dict[str, Any]], inter: np.ndarray, union: np.ndarray, inter_det: np.ndarray,
             union_det: np.ndarray, seg_s: list[float], icp_s: list[float]) -> dict[str, Any]:
    from regrasp.bench.common import percentile

    per_class = inter / np.maximum(union, 1)
    per_class_det = inter_det / np.maximum(union_det, 1)
    out: dict[str, Any] = {
        "miou": float(np.mean(per_class)),
        "iou_per_category": {c: float(v) for c, v in zip(CATEGORIES, per_class)},
        "miou_detections": float(np.mean(per_class_det)),
        "iou_detections_per_category": {c: float(v) for c, v in zip(CATEGORIES, per_class_det)},
        "detection_rate": sum(bool(r["matched"]) for r in rows) / max(len(rows), 1),
        "n_objects": len(rows),
        **_errors(rows),
        **_errors(rows, "_icp_only", "_icp"),
        **_errors([dict(r, matched=True) for r in rows], "_floor", "_floor"),
        "segment_pose_s_median": percentile(seg_s, 50),
        "icp_s_median": percentile(icp_s, 50),
        "consistency_s_median": percentile([r["consistency_s"] for r in rows if "consistency_s" in r], 50)
        if any("consistency_s" in r for r in rows) else float("nan"),
    }
    out["per_category"] = {c: _group([r for r in rows if r["category"] == c]) for c in CATEGORIES}
    counts = sorted({int(r["n_in_scene"]) for r in rows})
    out["per_n_objects"] = {str(n): _group([r for r in rows if r["n_in_scene"] == n]) for n in counts}
    return out


def _pose_errors(T_est: np.ndarray, T_true: np.ndarray, centre_true: np.ndarray, T_centre_obj: np.ndarray
                 ) -> tuple[float, float]:
    centre_est = (T_est @ np.linalg.inv(T_centre_obj))[:3, 3]
    R_rel = T_est[:3, :3].T @ T_true[:3, :3]
    angle = float(np.degrees(Rotation.from_matrix(R_rel).magnitude()))
    return float(np.linalg.norm(centre_est - centre_true) * 1e3), angle


def _evaluate(detector: Any, scenes: Iterable[Any], *, min_px: int, use_network: bool,
              table_z: float) -> dict[str, Any]:
    from regrasp.errors import RegistrationError, TooFewPointsError
    from regrasp.geometry.icp import register
    from regrasp.geometry.transforms import invert
    from regrasp.perception.consistency import rank_consistent_poses
    from regrasp.perception.frame import RGBDFrame

    rows: list[dict[str, Any]] = []
    inter, union = np.zeros(len(CATEGORIES)), np.zeros(len(CATEGORIES))
    inter_det, union_det = np.zeros(len(CATEGORIES)), np.zeros(len(CATEGORIES))
    inter_grid, union_grid = np.zeros(len(CATEGORIES)), np.zeros(len(CATEGORIES))
    seg_s: list[float] = []
    icp_s: list[float] = []
    for sc in scenes:
        frame = RGBDFrame(sc.rgb, sc.depth, sc.intrinsics, sc.T_world_cam)
        gt_class = np.zeros(sc.intrinsics.shape, dtype=np.int64)
        for index, c in enumerate(sc.class_ids):
            gt_class[sc.instance_map == index] = c
        predicted = np.zeros_like(gt_class)
        for ci, category in enumerate(CATEGORIES, start=1):
            t0 = time.perf_counter()
            dets = detector.detect(frame, category)
            seg_s.append(sum(d.timings["network"] + d.timings["voting"] + d.timings["pose"] for d in dets[:1])
                         if dets else time.perf_counter() - t0)
            icp_s.extend(d.timings["icp"] for d in dets)
            for d in dets:
                predicted[d.mask & (predicted == 0)] = ci
            model = detector.canonical(category)
            used: set[int] = set()
            for k in np.nonzero(sc.class_ids == ci)[0]:
                gt_mask = sc.instance_map == k
                if gt_mask.sum() < min_px:
                    continue
                T_true = sc.T_world_cam @ sc.T_cam_centre[k] @ sc.T_centre_obj[k]
                centre_true = (sc.T_world_cam @ sc.T_cam_centre[k])[:3, 3]
                row: dict[str, Any] = {"category": category, "matched": False,
                                       "n_in_scene": int(np.sum(sc.class_ids > 0))}
                rows.append(row)
                true_points = frame.points_world(gt_mask)
                try:
                    res = register(true_points, model.target, T_init=invert(T_true), max_correspondence_distance=0.02,
                                   final_distance=0.006, voxel=0.005, inlier_distance=0.006)
                    row["pos_mm_floor"], row["rot_deg_floor"] = _pose_errors(
                        invert(res.T_target_source), T_true, centre_true, model.T_centre_obj)
                except (RegistrationError, TooFewPointsError):
                    pass  # too little of it seen to register: no floor for this object
                ious = [(_iou(d.mask, gt_mask), j) for j, d in enumerate(dets) if j not in used]
                if not ious or max(ious)[0] < 0.5:
                    continue
                j = int(max(ious)[1])
                used.add(j)
                det = dets[j]
                row["matched"] = True
                row["pos_mm_icp"], row["rot_deg_icp"] = _pose_errors(det.T_world_obj, T_true, centre_true,
                                                                     model.T_centre_obj)
                # The pipeline's rigid pose: the ICP pose or one of its turns, by consistency with the view.
                pts = det.points_world[det.points_world[:, 2] > table_z + _TABLE_MARGIN]
                T_est = det.T_world_obj
                if len(pts) >= 30:
                    t1 = time.perf_counter()
                    T_est = rank_consistent_poses(frame, pts, model.target, det.T_world_obj, table_z=table_z)[0][0]
                    row["consistency_s"] = time.perf_counter() - t1
                row["pos_mm"], row["rot_deg"] = _pose_errors(T_est, T_true, centre_true, model.T_centre_obj)
        if use_network and hasattr(detector, "predict"):
            # Semantic IoU of the network itself (argmax, upsampled), independent of voting.
            dense = detector.predict(frame)
            full = detector.full_labels(dense["logits"], gt_class.shape)
            labels = detector.labels(dense["prob"])
            cells = np.repeat(np.repeat(labels, 4, axis=0), 4, axis=1)[: gt_class.shape[0], : gt_class.shape[1]]
            for ci in range(1, len(CATEGORIES) + 1):
                inter[ci - 1] += np.logical_and(full == ci, gt_class == ci).sum()
                union[ci - 1] += np.logical_or(full == ci, gt_class == ci).sum()
                inter_grid[ci - 1] += np.logical_and(cells == ci, gt_class == ci).sum()
                union_grid[ci - 1] += np.logical_or(cells == ci, gt_class == ci).sum()
        if use_network:
            for ci in range(1, len(CATEGORIES) + 1):
                inter_det[ci - 1] += np.logical_and(predicted == ci, gt_class == ci).sum()
                union_det[ci - 1] += np.logical_or(predicted == ci, gt_class == ci).sum()
        else:
            # A detector that cannot classify: its IoU is that of objects against everything else.
            both = np.logical_and(predicted > 0, gt_class > 0).sum()
            either = np.logical_or(predicted > 0, gt_class > 0).sum()
            inter += both
            union += either
            inter_det += both
            union_det += either
    out = _summary(rows, inter, union, inter_det, union_det, seg_s, icp_s)
    if use_network and hasattr(detector, "predict"):
        per_class = inter_grid / np.maximum(union_grid, 1)
        out["miou_grid"] = float(np.mean(per_class))
        out["iou_grid_per_category"] = {c: float(v) for c, v in zip(CATEGORIES, per_class)}
    return out


def _inhand_cases(config: Config, instances: list[Any]) -> dict[str, Any]:
    from regrasp.bench.common import percentile
    from regrasp.perception.frame import RGBDFrame
    from regrasp.perception.inhand import refine_in_hand
    from regrasp.perception.noise import apply_depth_noise
    from regrasp.perception.synth import DEFAULT_HEAD_CAMERA, centre_offset
    from regrasp.sim.render import MeshRenderer, RenderMesh

    cam = DEFAULT_HEAD_CAMERA
    T_world_cam = cam.T_world_cam()
    K = cam.intrinsics
    pos, rot, times = [], [], []
    rng = np.random.default_rng([config.seed, 999])
    for i in range(config.inhand):
        inst = instances[i % len(instances)]
        c = centre_offset(inst.mesh)
        # Expected pose: object centre 0.6 m along the optical axis, random orientation.
        T_exp = np.eye(4)
        T_exp[:3, :3] = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        centre_world = T_world_cam[:3, :3] @ np.array([0.0, 0.0, 0.6]) + T_world_cam[:3, 3]
        T_exp[:3, 3] = centre_world - T_exp[:3, :3] @ c
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R_d = Rotation.from_rotvec(np.radians(rng.uniform(0, 25)) * axis).as_matrix()
        d = rng.normal(size=3)
        d *= rng.uniform(0, 0.03) / np.linalg.norm(d)
        T_true = np.eye(4)
        T_true[:3, :3] = R_d @ T_exp[:3, :3]
        T_true[:3, 3] = centre_world + d - T_true[:3, :3] @ c
        # The hand: a box against the object's side, at the expected grasp (below its centre).
        hand = trimesh.creation.box(extents=(0.09, 0.11, 0.10))
        T_hand = np.eye(4)
        T_hand[:3, :3] = T_exp[:3, :3]
        T_hand[:3, 3] = centre_world - np.array([0.0, 0.0, 0.5 * float(inst.mesh.extents.min()) + 0.05])
        with MeshRenderer(K, meshes=[RenderMesh(inst.mesh, T_true), RenderMesh(hand, T_hand)]) as r:
            out = r.render(T_world_cam, rgb=True, segmentation=False)
        depth = apply_depth_noise(out.depth, K, rng)
        frame = RGBDFrame(out.rgb, depth, K, T_world_cam)
        pts, _ = trimesh.sample.sample_surface_even(inst.mesh, 4000, seed=i)
        t0 = time.perf_counter()
        try:
            res = refine_in_hand(frame, np.asarray(pts), T_exp, T_hand)
        except Exception:  # counted as a failure: the error is the displacement itself
            res = None
        times.append(time.perf_counter() - t0)
        T_est = T_exp if res is None else res.T_world_obj
        centre_err = (T_est[:3, :3] @ c + T_est[:3, 3]) - (T_true[:3, :3] @ c + T_true[:3, 3])
        pos.append(float(np.linalg.norm(centre_err)) * 1e3)
        rot.append(float(np.degrees(Rotation.from_matrix(T_est[:3, :3].T @ T_true[:3, :3]).magnitude())))
    return {
        "inhand_pos_err_mm_median": percentile(pos, 50),
        "inhand_rot_err_deg_median": percentile(rot, 50),
        "inhand_pos_err_mm_p90": percentile(pos, 90),
        "inhand_rot_err_deg_p90": percentile(rot, 90),
        "inhand_s_median": percentile(times, 50),
    }


def run(config: Config) -> dict[str, Any]:
    """Render the scenes, run the detector(s) and return the figures."""
    from regrasp.objects.category import get_category
    from regrasp.perception.classical import ClassicalDetector
    from regrasp.perception.detector import Detector, DetectorConfig
    from regrasp.perception.synth import DEFAULT_HEAD_CAMERA, SynthConfig, render_scene
    from regrasp.progress import track

    instances = [get_category(c).generate(config.seed + i) for c in CATEGORIES
                 for i in range(config.instances_per_category)]
    synth = SynthConfig(on_table_fraction=1.0, max_objects=3)
    scenes = [render_scene(np.random.default_rng([config.seed, i]), instances, ("background", *CATEGORIES),
                           config=synth) for i in track(range(config.scenes), "rendering scenes")]
    result: dict[str, Any] = {"n_scenes": len(scenes), "notes": __doc__.split("Definitions:")[1].strip()}
    detector = Detector(config.weights or None, config=DetectorConfig(
        threads=config.threads, full_resolution_masks=config.full_resolution_masks, flip_average=config.flip_average))
    table_z = DEFAULT_HEAD_CAMERA.table_height
    result.update(_evaluate(detector, track(scenes, "network detector"), min_px=config.min_visible_px,
                            use_network=True, table_z=table_z))
    result.update(_inhand_cases(config, instances))
    result["weights"] = {k: v for k, v in detector.metadata.items() if k != "config"}
    if config.baseline:
        classical = ClassicalDetector(canonical=detector._canonical)
        result["baseline_classical"] = _evaluate(classical, track(scenes, "classical baseline"),
                                                 min_px=config.min_visible_px, use_network=False, table_z=table_z)
    return result
