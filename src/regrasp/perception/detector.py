"""Segmentation and class-level 6D pose from one RGB-D frame, then ICP on the canonical mesh (IV-B, IV-C).

The network's dense outputs are turned into object instances by Hough voting on the centre
directions; each instance's orientation is the weighted average (Markley) of its pixels' allocentric
quaternions, mapped to the camera frame through the viewing ray of the voted centre; its centre depth
is the median of the pixels' depth predictions. The coarse pose is then refined by ICP of the
instance's measured points against the category's canonical mesh, multi-hypothesis over the object's
axis flips so that near-symmetric shapes do not end 90 or 180 degrees off (the paper's in-hand ICP
failure).

The detector sees only the frame (and the category it is asked for); nothing of the ground truth.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.ndimage import binary_dilation

from regrasp.config import option
from regrasp.errors import NoDetectionError, UnknownNameError
from regrasp.geometry.icp import RegistrationTarget, register_multi
from regrasp.geometry.rotations import average_quaternions, cube_rotations
from regrasp.geometry.transforms import invert
from regrasp.perception.frame import RGBDFrame
from regrasp.perception.targets import egocentric_rotation, grid_to_image
from regrasp.perception.voting import VotingConfig, hough_vote

__all__ = ["DetectorConfig", "Detection", "DetectorBase", "Detector", "DEFAULT_WEIGHTS", "CanonicalModel"]

#: The shipped network (trained by ``regrasp perception train``; the record sits beside it as JSON).
DEFAULT_WEIGHTS = Path(__file__).parent / "weights" / "regrasp_net.safetensors"


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of detection and rigid refinement."""

    min_pixels: int = option(12, "Fewest output-grid cells (1/4 resolution) an instance needs.")
    background_scale: float = option(0.0, "A cell's class is the argmax of the class probabilities with the "
                                     "background's scaled by this (< 1: more object pixels; the operating point of "
                                     "a network trained with a lower foreground weight moved back); 0: the weights' "
                                     "recorded 'background_scale' (1 when they record none).")
    icp: bool = option(True, "Refine each pose by ICP against the canonical mesh.")
    icp_voxel: float = option(0.005, "Voxel of the observed points for ICP, metres.")
    icp_max_distance: float = option(0.04, "First correspondence distance of the robust ICP, metres.")
    icp_final_distance: float = option(0.006, "Last correspondence distance of the robust ICP, metres.")
    multi_hypothesis: bool = option(True, "Try the 24 axis flips of the coarse pose and keep the best fit.")
    # The three below: 0.10 -> 0.058 s of ICP per detection (CPU time, 147 held-out detections) with the same
    # errors up to the turn ambiguity (median / p75 / p90 8.8 / 37 / 82 deg -> 8.5 / 36 / 79 deg).
    icp_medium_points: int = option(250, "Most observed points in the first fine ICP stages of the best hypotheses.")
    icp_fine_points: int = option(400, "Most observed points in the last ICP stages and the final fit score.")
    icp_iterations: int = option(15, "ICP iterations per fine stage.")
    # 5 -> 2 cut the ICP CPU time per detection 0.066 -> 0.046 s median on 72 held-out detections (seed-30000
    # scenes) with alike errors there (rotation median / p75 / p90 38.6 / 157.9 / 178.7 against 36.8 / 157.3 / 177.7
    # deg before the consistency ranking; 3: 0.052 s), but turned 1-2 of 4 pipeline mug frames (bench perceive)
    # to the wrong side of the handle: 5 stays.
    icp_top_k: int = option(5, "Best distinct coarse hypotheses refined by the fine ICP stages.")
    max_depth_m: float = option(2.5, "Points farther from the camera are ignored.")
    threads: int = option(2, "torch threads for the network.")
    channels_last: bool = option(True, "Run the network on channels-last (NHWC) tensors: oneDNN's convolutions are "
                                 "3-4x faster on this layout on CPU; same outputs up to float rounding (1e-5).")
    refine_all: bool = option(False, "Refine every instance by ICP, also those a limited detect (detect_one) does not "
                              "return (the earlier behaviour: the same result, slower).")
    # Off by default: on the pipeline's 4 mug frames (bench perceive) the full-resolution mask, thinner on the
    # handle, let ICP take the wrong side of the handle once more than the cells' mask.
    full_resolution_masks: bool = option(False, "Masks at the image resolution: the class scores upsampled "
                                         "bilinearly (the network's output grid is 1/4 of the image; its blocky "
                                         "cells cost a 25-pixel object ~0.1 IoU), cut to the cells the voting "
                                         "gave the instance and their neighbours.")
    flip_average: bool = option(False, "Average the class scores of the image and of its mirror image (a second "
                                "network pass in the same batch, ~1.5x the network's time): +0.015 mIoU on 80 "
                                "held-out scenes for the stage-4 network.")
    voting: VotingConfig = field(default_factory=VotingConfig, metadata={"cli": False, "help": "voting"})


@dataclass(frozen=True, eq=False)
class Detection:
    """One detected object.

    Attributes:
        category: its class name.
        mask: (H, W) bool image segment (also its pixels without a depth reading).
        points_world: (N, 3) its measured points (world frame).
        T_world_obj: (4, 4) the object pose after refinement (coarse pose when ICP is off).
        T_world_obj_coarse: (4, 4) the network + voting pose.
        center_px: (2,) voted centre (u, v) in pixels.
        score: mean class probability over the mask, in [0, 1].
        icp_inlier_fraction: fraction of the observed points on the canonical surface after ICP (NaN
            when ICP did not run).
        timings: seconds per step (network, voting, pose, icp).
    """

    category: str
    mask: np.ndarray
    points_world: np.ndarray
    T_world_obj: np.ndarray
    T_world_obj_coarse: np.ndarray
    center_px: np.ndarray
    score: float
    icp_inlier_fraction: float
    timings: dict[str, float]


@dataclass(frozen=True, eq=False)
class CanonicalModel:
    """What the detector knows of a category: its canonical mesh, prepared for ICP.

    Attributes:
        category: the class name.
        T_centre_obj: (4, 4) object frame in the centre frame the network votes for.
        target: surface samples of the canonical mesh (object frame), prepared for ICP.
    """

    category: str
    T_centre_obj: np.ndarray
    target: RegistrationTarget

    @classmethod
    def from_mesh(cls, category: str, mesh: trimesh.Trimesh, *, n_points: int = 4000, seed: int = 0) -> CanonicalModel:
        """Prepare the canonical model from its (object-frame) mesh."""
        from regrasp.perception.synth import centre_offset

        T = np.eye(4)
        T[:3, 3] = -centre_offset(mesh)
        pts, _ = trimesh.sample.sample_surface_even(mesh, n_points, seed=seed)
        return cls(category=category, T_centre_obj=T, target=RegistrationTarget(np.asarray(pts), voxel=0.003))


class DetectorBase:
    """What every detector shares: canonical models, ICP refinement, ``detect_one``.

    Subclasses implement :meth:`detect`.
    """

    config: DetectorConfig
    _canonical: dict[str, CanonicalModel]

    def detect(self, frame: RGBDFrame, category: str, *, rng: np.random.Generator | None = None,
               limit: int | None = None) -> list[Detection]:
        """Return the detected instances of ``category``, best first (the ``limit`` best when given).

        The ranking does not depend on the ICP refinement, so only the returned instances are refined.
        """
        raise NotImplementedError

    def canonical(self, category: str) -> CanonicalModel:
        """Return (building on first use) the canonical model of ``category``."""
        if category not in self._canonical:
            from regrasp.objects.category import get_category

            self._canonical[category] = CanonicalModel.from_mesh(category, get_category(category).canonical.mesh)
        return self._canonical[category]

    def detect_one(self, frame: RGBDFrame, category: str, **kwargs: Any) -> Detection:
        """Return the best detection of ``category``; NoDetectionError when there is none."""
        # Only the best is refined: ICP of the spurious small instances cost as much as the best's.
        found = self.detect(frame, category, limit=1, **kwargs)
        if not found:
            raise NoDetectionError(f"{category} in the camera frame", expected="at least one detection", got="none",
                                   hint="is the object in view and lit?")
        return found[0]

    def _refine(
        self, points_world: np.ndarray, model: CanonicalModel, T_world_obj: np.ndarray
    ) -> tuple[np.ndarray, float]:
        cfg = self.config
        kwargs = dict(T_init=invert(T_world_obj), max_correspondence_distance=cfg.icp_max_distance,
                      final_distance=cfg.icp_final_distance, voxel=cfg.icp_voxel, inlier_distance=0.006,
                      medium_points=cfg.icp_medium_points, fine_points=cfg.icp_fine_points,
                      max_iterations=cfg.icp_iterations, top_k=cfg.icp_top_k)
        hyp = cube_rotations() if cfg.multi_hypothesis else np.eye(3)[None]
        result = register_multi(points_world, model.target, hypotheses=hyp, **kwargs)  # type: ignore[arg-type]
        return invert(result.T_target_source), result.inlier_fraction


class Detector(DetectorBase):
    """Runs the network, voting, pose estimation and ICP on RGB-D frames.

    Args:
        weights: a safetensors file from ``regrasp perception train`` (default: the shipped model).
        canonical: per category the canonical model; built from :func:`regrasp.objects.get_category`
            for the built-in categories when omitted.
        config: parameters.
    """

    def __init__(
        self,
        weights: str | Path | None = None,
        *,
        canonical: dict[str, CanonicalModel] | None = None,
        config: DetectorConfig | None = None,
    ) -> None:
        import torch

        from regrasp.perception.network import load_weights

        self.config = config or DetectorConfig()
        self.model, self.metadata = load_weights(weights or DEFAULT_WEIGHTS)
        if self.config.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.class_names = self.model.config.class_names
        self.background_scale = self.config.background_scale or float(self.metadata.get("background_scale", 1.0))
        self._canonical = dict(canonical or {})
        self._torch = torch
        torch.set_num_threads(self.config.threads)

    def predict(self, frame: RGBDFrame) -> dict[str, np.ndarray]:
        """Return the network's dense outputs for the frame as numpy arrays on the 1/4 grid.

        Keys: ``prob`` (C, h, w) class probabilities, ``logits`` (C, h, w) class scores, ``direction``
        (2, h, w), ``depth`` (h, w), ``quaternion`` (4, h, w); cells beyond the image (padding) are cut off.
        """
        from regrasp.perception.train import network_input

        torch = self._torch
        if torch.get_num_threads() != self.config.threads:  # another detector (or user code) changed it
            torch.set_num_threads(self.config.threads)
        x = torch.from_numpy(network_input(frame.rgb, frame.depth))[None]
        if self.config.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        h, w = (frame.intrinsics.height + 3) // 4, (frame.intrinsics.width + 3) // 4
        with torch.inference_mode():
            if self.config.flip_average:
                out = self.model(torch.cat([x, torch.flip(x, dims=(3,))]))
                # The mirrored view's class scores mirrored back (the padded width is a multiple of 32, so the
                # output grid mirrors exactly), averaged with the view's own; the pose outputs are the view's.
                logits = 0.5 * (out.logits[:1] + torch.flip(out.logits[1:], dims=(3,)))
            else:
                out = self.model(x)
                logits = out.logits
            # Channels-last outputs are strided views; the voting indexes them per class and cell.
            return {
                "prob": np.ascontiguousarray(torch.softmax(logits, dim=1)[0, :, :h, :w].numpy()),
                "logits": np.ascontiguousarray(logits[0, :, :h, :w].numpy()),
                "direction": np.ascontiguousarray(out.direction[0, :, :h, :w].numpy()),
                "depth": np.ascontiguousarray(out.depth[0, 0, :h, :w].numpy()),
                "quaternion": np.ascontiguousarray(out.quaternion[0, :, :h, :w].numpy()),
            }

    def labels(self, prob: np.ndarray) -> np.ndarray:
        """Return the (h, w) class index per output cell from the (C, h, w) probabilities of :meth:`predict`."""
        if self.background_scale == 1.0:
            return np.argmax(prob, axis=0)
        scaled = prob.copy()
        scaled[0] *= self.background_scale
        return np.argmax(scaled, axis=0)

    def full_labels(self, logits: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """Return the (H, W) class index per image pixel from the (C, h, w) ``logits`` of :meth:`predict`.

        The scores are upsampled bilinearly (:func:`regrasp.perception.network.upsample_logits`), the
        background's shifted by log(``background_scale``) (the same operating point as :meth:`labels`).
        """
        from regrasp.perception.network import upsample_logits

        torch = self._torch
        scores = torch.tensor(logits, dtype=torch.float32)[None]  # a copy: the caller's array stays as it is
        if self.background_scale != 1.0:
            scores[0, 0] += float(np.log(self.background_scale))
        h, w = min(shape[0], 4 * logits.shape[1]), min(shape[1], 4 * logits.shape[2])
        out = np.zeros(shape, dtype=np.int64)
        out[:h, :w] = torch.argmax(upsample_logits(scores, (h, w))[0], dim=0).numpy()
        return out

    def detect(self, frame: RGBDFrame, category: str, *, rng: np.random.Generator | None = None,
               limit: int | None = None) -> list[Detection]:
        """Return the detected instances of ``category``, best first (the ``limit`` best when given).

        Raises:
            UnknownNameError: the network does not know ``category``.
            PerceptionError: the frame has (almost) no depth.
        """
        if category not in self.class_names[1:]:
            raise UnknownNameError(f"category {category!r}", expected="one of " + ", ".join(self.class_names[1:]))
        frame.require_depth()
        rng = rng or np.random.default_rng(0)
        t0 = time.perf_counter()
        dense = self.predict(frame)
        t_net = time.perf_counter() - t0
        cls = self.class_names.index(category)
        labels = self.labels(dense["prob"])
        class_cells = labels == cls
        class_pixels = None
        if self.config.full_resolution_masks:
            # A predict() of a subclass (a test's oracle) may give probabilities only.
            logits = dense["logits"] if "logits" in dense else np.log(np.maximum(dense["prob"], 1e-6))
            class_pixels = self.full_labels(logits, frame.intrinsics.shape) == cls
        direction = np.moveaxis(dense["direction"], 0, -1)
        t1 = time.perf_counter()
        voted = hough_vote(class_cells, direction, rng=rng, config=self.config.voting)
        t_vote = time.perf_counter() - t1
        K = frame.intrinsics
        # Ranked by score x mask size before any pose work: only the ``limit`` best get a pose and ICP.
        ranked: list[tuple[float, int, Any, np.ndarray]] = []
        for inst in voted:
            if len(inst.pixels) < self.config.min_pixels:
                continue
            r, c = inst.pixels[:, 0], inst.pixels[:, 1]
            # The mask is the image segment; its points are the pixels with a (near enough) depth reading. A
            # ToF camera drops much of a curved object's depth at grazing incidence: a mask cut to the
            # readings is not the object's segment (IoU 0.4 against the true mask for a lying bottle).
            cells = inst.mask(labels.shape)
            if class_pixels is None:
                mask = self._full_mask(cells, K.shape)
            else:
                # Bilinear scores reach a cell beyond the instance's own at its boundary.
                mask = self._full_mask(binary_dilation(cells, np.ones((3, 3), bool)), K.shape) & class_pixels
            n_points = int(np.count_nonzero(mask & (frame.depth > 0) & (frame.depth < self.config.max_depth_m)))
            ranked.append((-float(np.mean(dense["prob"][cls, r, c])) * n_points, len(ranked), inst, mask))
        ranked.sort(key=lambda e: (e[0], e[1]))
        detections = []
        for _, _, inst, mask in ranked if self.config.refine_all else ranked[:limit]:
            t2 = time.perf_counter()
            r, c = inst.pixels[:, 0], inst.pixels[:, 1]
            weights = dense["prob"][cls, r, c]
            center_px = grid_to_image(inst.center_px, 4)
            z = float(np.median(dense["depth"][r, c]))
            center_cam = np.array([(center_px[0] - K.cx) / K.fx * z, (center_px[1] - K.cy) / K.fy * z, z])
            q = average_quaternions(dense["quaternion"][:, r, c].T, weights)
            from scipy.spatial.transform import Rotation

            R_cam = egocentric_rotation(Rotation.from_quat(q).as_matrix(), center_cam)
            T_cam_centre = np.eye(4)
            T_cam_centre[:3, :3], T_cam_centre[:3, 3] = R_cam, center_cam
            model = self.canonical(category)
            T_world_obj_coarse = frame.T_world_cam @ T_cam_centre @ model.T_centre_obj
            points = frame.points_world(mask & (frame.depth < self.config.max_depth_m))
            t_pose = time.perf_counter() - t2
            T_world_obj, inliers, t_icp = T_world_obj_coarse, float("nan"), 0.0
            if self.config.icp and len(points) >= 30:
                t3 = time.perf_counter()
                T_world_obj, inliers = self._refine(points, model, T_world_obj_coarse)
                t_icp = time.perf_counter() - t3
            detections.append(Detection(
                category=category, mask=mask, points_world=points, T_world_obj=T_world_obj,
                T_world_obj_coarse=T_world_obj_coarse, center_px=center_px, score=float(np.mean(weights)),
                icp_inlier_fraction=inliers,
                timings={"network": t_net, "voting": t_vote, "pose": t_pose, "icp": t_icp},
            ))
        return detections[:limit]

    @staticmethod
    def _full_mask(cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        full = np.repeat(np.repeat(cells, 4, axis=0), 4, axis=1)
        out = np.zeros(shape, dtype=bool)
        h, w = min(shape[0], full.shape[0]), min(shape[1], full.shape[1])
        out[:h, :w] = full[:h, :w]
        return out
