"""Shared helpers of the eval tests: hand-made outcomes and tiny instance folders (no generator, no simulator)."""

from __future__ import annotations

import json
from pathlib import Path

import trimesh

from regrasp.episode.outcome import TrialOutcome, TrialSpec

SYNTHETIC = "regrasp.eval.synthetic:synthetic_trial"


def outcome(yaw: float, seed: int, *, grasp: bool, functional: bool, use: bool, reason: str,
            timings: dict[str, float], instance_seed: int = 0) -> TrialOutcome:
    spec = TrialSpec("spray_bottle", instance_seed=instance_seed, yaw_deg=yaw, seed=seed)
    return TrialOutcome(spec=spec, grasp_success=grasp, functional_success=functional, functional_use=use,
                        failure_reason=reason, timings=timings)


def box_annotation(name: str, category: str = "spray_bottle") -> dict:
    return {
        "format_version": 1, "category": category, "mesh": f"{name}.obj",
        "T_obj_functional": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1]],
        "functional_point": [0.0, 0.0, 0.1],
    }


def write_box_instance(folder: Path, name: str, category: str = "spray_bottle") -> Path:
    """Write a 6 x 6 x 20 cm box instance ``name`` (mesh + annotation) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    box = trimesh.creation.box(extents=(0.06, 0.06, 0.2))
    box.apply_translation((0.0, 0.0, 0.1))
    (folder / f"{name}.obj").write_text(trimesh.exchange.obj.export_obj(box))
    path = folder / f"{name}.json"
    path.write_text(json.dumps(box_annotation(name, category)))
    return path
