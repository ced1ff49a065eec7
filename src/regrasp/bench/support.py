"""Supportive grasp sampling (paper V-B) on the planning protocol's scenes: time per object and what survives.

Each novel instance of each category lies on its side at the protocol's three yaws, in two ways:
``protocol`` (:func:`regrasp.planning.scene.make_scene`: functional approach up, a few centimetres of
shift, +-10 deg roll; a watering can then points its spout up) and ``side`` (the object's +z and +x
horizontal: :func:`regrasp.grasping.cli.lying_pose`, the spout and the handle flat on the table's
plane). The sampler runs on the ground-truth mesh (the shape-space fit's deformed mesh would be used
in the pipeline; sampling costs the same). Time is the wall time of one :func:`sample_support_grasps` call
(ray-caster build, top view, image stage, mesh stage, selection) with the default robot's gripper read
once beforehand. The paper's Table II: 2.47 s (spray bottle), 3.24 s (watering can).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from regrasp.bench.common import machine_info, percentile
from regrasp.config import option

DESCRIPTION = "supportive grasp sampling (V-B) on the protocol's lying scenes: time, grasp counts, qualities"


@dataclass(frozen=True)
class Config:
    categories: tuple[str, ...] = option(("spray_bottle", "watering_can", "mug"), "Categories to run.")
    instances: int = option(5, "Novel instances per category (test seeds 0..N-1).")
    seed: int = option(0, "Seed of the scene placement and the sampler.")
    poses: tuple[str, ...] = option(("protocol", "side"), "Placements: protocol (planning scenes), side.")


def run(config: Config) -> dict[str, Any]:
    """Run the benchmark and return its JSON-able result."""
    from regrasp.errors import ConfigError, NoSupportGraspError
    from regrasp.grasping.cli import lying_pose
    from regrasp.grasping.gripper import SupportGripper
    from regrasp.grasping.support import sample_support_grasps
    from regrasp.objects import generate_instance
    from regrasp.planning.scene import SCENE_YAWS_DEG, make_scene
    from regrasp.robot.mjcf_builder import TABLE_HEIGHT

    gripper = SupportGripper.default()
    rng = np.random.default_rng(config.seed)
    out: dict[str, Any] = {"machine": machine_info(), "gripper": {k: getattr(gripper, k) for k in (
        "min_width", "max_width", "pad_width", "palm_offset", "fingers_plus_x")}, "categories": {}}
    bad = [p for p in config.poses if p not in ("protocol", "side")]
    if bad:
        raise ConfigError("poses", expected="protocol and/or side", got=repr(bad))
    for name, pose in ((c, p) for c in config.categories for p in config.poses):
        times, counts, best, failures = [], [], [], []
        for i in range(config.instances):
            inst = generate_instance(name, i)
            for yaw in SCENE_YAWS_DEG:
                if pose == "protocol":
                    T = make_scene(inst.mesh, inst.T_obj_functional, yaw, rng, name=inst.id).T_world_obj
                else:
                    at = (0.5 + rng.uniform(-0.03, 0.03), 0.1 + rng.uniform(-0.03, 0.03), TABLE_HEIGHT)
                    T = lying_pose(inst.mesh, yaw, at)
                t0 = time.perf_counter()
                try:
                    r = sample_support_grasps(inst.mesh, T, rng=rng, table_z=TABLE_HEIGHT, gripper=gripper)
                    grasps = r.grasps
                except NoSupportGraspError as exc:
                    grasps = []
                    failures.append(f"{inst.id} yaw {yaw}: {exc.got}")
                times.append(time.perf_counter() - t0)
                counts.append(len(grasps) // 2)
                best.append(max((g.quality for g in grasps), default=0.0))
        counts_a = np.asarray(counts)
        out["categories"][f"{name}/{pose}"] = {
            "n_scenes": len(times),
            "support_sampling_s_median": float(np.median(times)),
            "support_sampling_s_p90": percentile(times, 90),
            "n_selected_median": float(np.median(counts_a)),
            "n_support_grasps_median": float(np.median(2 * counts_a)),
            "rate_at_least_one": float(np.mean(counts_a >= 1)),
            "rate_at_least_ten": float(np.mean(counts_a >= 10)),
            "best_quality_median": float(np.median(best)),
            "failures": failures,
        }
    all_times = [c["support_sampling_s_median"] for c in out["categories"].values()]
    out["support_sampling_s_median_of_categories"] = float(np.median(all_times)) if all_times else 0.0
    out["paper_support_sampling_s"] = {"spray_bottle": 2.47, "watering_can": 3.24}
    return out
