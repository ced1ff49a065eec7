"""Perception from RGB-D (paper IV): camera noise, synthetic data, segmentation and pose, ICP refinement.

The names that need torch (the network, its training and the network detector) are imported on first
use, so that ``import regrasp.perception`` stays light for code that only renders or adds noise.
"""

from __future__ import annotations

import importlib
from typing import Any

from regrasp.perception.frame import RGBDFrame
from regrasp.perception.inhand import InHandConfig, InHandResult, refine_in_hand
from regrasp.perception.noise import DepthNoiseConfig, apply_depth_noise, axial_sigma_m, incidence_angles
from regrasp.perception.synth import (
    DEFAULT_HEAD_CAMERA,
    HeadCamera,
    SynthConfig,
    SynthScene,
    load_scene,
    render_scene,
    save_scene,
)
from regrasp.perception.targets import allocentric_rotation, dense_targets, egocentric_rotation
from regrasp.perception.voting import VotedCentre, VotingConfig, hough_vote, intersect_rays

_LAZY = {
    "NetworkConfig": "regrasp.perception.network",
    "RegraspNet": "regrasp.perception.network",
    "load_weights": "regrasp.perception.network",
    "save_weights": "regrasp.perception.network",
    "TrainConfig": "regrasp.perception.train",
    "train": "regrasp.perception.train",
    "Detection": "regrasp.perception.detector",
    "Detector": "regrasp.perception.detector",
    "DetectorConfig": "regrasp.perception.detector",
    "CanonicalModel": "regrasp.perception.detector",
    "ClassicalDetector": "regrasp.perception.classical",
}

__all__ = [
    "RGBDFrame", "InHandConfig", "InHandResult", "refine_in_hand", "DepthNoiseConfig", "apply_depth_noise",
    "axial_sigma_m", "incidence_angles", "DEFAULT_HEAD_CAMERA", "HeadCamera", "SynthConfig", "SynthScene",
    "load_scene", "render_scene", "save_scene", "allocentric_rotation", "dense_targets", "egocentric_rotation",
    "VotedCentre", "VotingConfig", "hough_vote", "intersect_rays", *_LAZY,
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'regrasp.perception' has no attribute {name!r}")
