"""``regrasp bench raycast``: the batched (Embree) ray caster against MuJoCo's per-ray reference.

On novel instances of the object categories (one per category, the planning protocol's scenes):

* **Rays/s** of :meth:`MeshRayCaster.cast` with each backend on two ray sets per mesh: the rays the
  supportive-grasp sampler really casts (recorded from one :func:`sample_support_grasps` call: pad
  contact tests, pose-noise quality, underside rays; cast in the sampler's own batches), and random
  rays (origins in the mesh's bounding box grown by half its size each way, isotropic directions, one
  batch). Also one 160 x 160 pinhole view through :meth:`MeshRayCaster.cast_from`.
* **Agreement** on both ray sets: the fraction of rays whose hit flag agrees, and where both hit the
  largest distance difference and normal angle.
* **Sampler time**: the median of ``repeats`` runs of :func:`sample_support_grasps` (same seed each run,
  with ``reference_world`` the supportive shoulder, as the pipeline calls it) on the same scenes with a
  caster of each backend (built beforehand, as the pipeline reuses one), with the sampler's own stage
  timings (medians) and grasp counts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from regrasp.config import option

DESCRIPTION = "ray casting: Embree (batched) vs MuJoCo mj_ray (per ray): rays/s, agreement, sampler time"


@dataclass(frozen=True)
class Config:
    """Options of the ray-casting benchmark."""

    categories: tuple[str, ...] = option(("spray_bottle", "watering_can", "mug"), "Categories (instance 0 of each).")
    yaws: tuple[float, ...] = option((-45.0, 0.0), "Scene yaws (deg) per instance for the sampler timing.")
    random_rays: int = option(50_000, "Random rays per mesh.")
    repeats: int = option(5, "Timed repetitions (medians are reported).")
    seed: int = option(0, "Seed of the scenes, the random rays and the sampler.")


def run(config: Config) -> dict[str, Any]:
    """Run the benchmark and return its JSON-able result."""
    from regrasp.bench.common import machine_info, median_time
    from regrasp.grasping.raycast import BACKENDS, MeshRayCaster
    from regrasp.grasping.support import sample_support_grasps
    from regrasp.grasping.topview import render_view, view_direction
    from regrasp.objects import get_category
    from regrasp.planning.feasibility import PlanningWorld
    from regrasp.planning.scene import make_scene
    from regrasp.robot.mjcf_builder import TABLE_HEIGHT
    from regrasp.robot.model import RobotModel

    shoulder = PlanningWorld.for_robot(RobotModel.default()).support_shoulder
    rng = np.random.default_rng(config.seed)
    meshes: dict[str, Any] = {}
    sampler_rows: list[dict[str, Any]] = []
    for name in config.categories:
        inst = get_category(name).generate(0)
        casters = {b: MeshRayCaster(inst.mesh, backend=b) for b in BACKENDS}
        scenes = [make_scene(inst.mesh, inst.T_obj_functional, yaw, rng, name=inst.id).T_world_obj
                  for yaw in config.yaws]

        # The sampler's own rays, recorded from one call on the first scene.
        recorder = _recording(casters[BACKENDS[0]])
        sample_support_grasps(recorder, scenes[0], rng=np.random.default_rng(config.seed), table_z=TABLE_HEIGHT,
                              reference_world=shoulder)
        batches = recorder.batches
        lo, hi = inst.mesh.bounds
        size = hi - lo
        origins = rng.uniform(lo - 0.5 * size, hi + 0.5 * size, size=(config.random_rays, 3))
        directions = rng.normal(size=(config.random_rays, 3))
        ray_sets = {"sampler": batches, "random": [(origins, directions, np.inf)]}

        row: dict[str, Any] = {"instance": inst.id, "faces": len(inst.mesh.faces)}
        for label, rays in ray_sets.items():
            n_rays = sum(len(o) for o, _, _ in rays)
            entry: dict[str, Any] = {"rays": n_rays, "batches": len(rays)}
            results = {}
            for b, caster in casters.items():
                def cast_all(c: MeshRayCaster = caster, rs: list[tuple[Any, Any, float]] = rays) -> list[Any]:
                    return [c.cast(o, d, cutoff=cut) for o, d, cut in rs]

                t, results[b] = median_time(cast_all, repeats=config.repeats)
                entry[f"{b}_rays_per_s"] = n_rays / t
            entry.update(_agreement(results[BACKENDS[0]], results[BACKENDS[1]]))
            entry["hit_fraction"] = float(np.mean(np.concatenate([h.hit for h in results[BACKENDS[0]]])))
            entry["speedup"] = entry[f"{BACKENDS[0]}_rays_per_s"] / entry[f"{BACKENDS[1]}_rays_per_s"]
            row[label] = entry

        # One pinhole view (the sampler's top view).
        view: dict[str, Any] = {"rays": 160 * 160}
        for b, caster in casters.items():
            def render(c: MeshRayCaster = caster, T: np.ndarray = scenes[0]) -> Any:
                return render_view(c, T, table_z=TABLE_HEIGHT, direction=view_direction(0.0, 90.0), image_size=160,
                                   camera_height=0.4, fov_margin=1.3)

            view[f"{b}_view_s"], _ = median_time(render, repeats=config.repeats)
        row["cast_from_view"] = view
        meshes[name] = row

        for k, T in enumerate(scenes):
            srow: dict[str, Any] = {"category": name, "yaw_deg": config.yaws[k]}
            for b, caster in casters.items():
                times, stage_times, counts = [], [], []
                for rep in range(config.repeats + 1):  # the first is a warm-up
                    t0 = time.perf_counter()
                    r = sample_support_grasps(caster, T, rng=np.random.default_rng(config.seed + k),
                                              table_z=TABLE_HEIGHT, reference_world=shoulder)
                    if rep:
                        times.append(time.perf_counter() - t0)
                        stage_times.append(r.timings)
                        counts.append(len(r.grasps))
                srow[f"{b}_s"] = float(np.median(times))
                srow[f"{b}_stages_s"] = {s: float(np.median([st[s] for st in stage_times])) for s in stage_times[0]}
                srow[f"{b}_n_grasps"] = counts[0]
                srow[f"{b}_best_quality"] = float(max((g.quality for g in r.grasps), default=0.0))
            srow["speedup"] = srow[f"{BACKENDS[1]}_s"] / srow[f"{BACKENDS[0]}_s"]
            sampler_rows.append(srow)

    def med(key: str) -> float:
        return float(np.median([r[key] for r in sampler_rows]))

    def agg(label: str, key: str, fn: Any) -> float:
        return float(fn([m[label][key] for m in meshes.values()]))

    summary = {
        "sampler_rays_per_s_median": {b: agg("sampler", f"{b}_rays_per_s", np.median) for b in BACKENDS},
        "random_rays_per_s_median": {b: agg("random", f"{b}_rays_per_s", np.median) for b in BACKENDS},
        "hit_agreement_min": min(agg("sampler", "hit_agreement", np.min), agg("random", "hit_agreement", np.min)),
        "max_distance_diff_m": max(agg("sampler", "max_distance_diff_m", np.max),
                                   agg("random", "max_distance_diff_m", np.max)),
        "max_normal_angle_deg": max(agg("sampler", "max_normal_angle_deg", np.max),
                                    agg("random", "max_normal_angle_deg", np.max)),
        "sampler_s_median": {b: med(f"{b}_s") for b in BACKENDS},
        "sampler_speedup_median": med("speedup"),
    }
    return {
        "backends": list(BACKENDS),
        "summary": summary,
        "meshes": meshes,
        "sampler": sampler_rows,
        "config": {k: getattr(config, k) for k in config.__dataclass_fields__},
        "machine": machine_info(),
        "note": "timings on a shared 2-core machine with other agents' load (inflated, noisy); the MuJoCo "
                "backend's rays/s include its Python loop (one mj_ray per ray), as the sampler pays it",
    }


def _agreement(a: list[Any], b: list[Any]) -> dict[str, float]:
    """Hit-flag agreement, and distance / normal differences where both hit, of two lists of RayHits."""
    hit_a = np.concatenate([h.hit for h in a])
    hit_b = np.concatenate([h.hit for h in b])
    both = hit_a & hit_b
    dist_a, dist_b = np.concatenate([h.distance for h in a]), np.concatenate([h.distance for h in b])
    n_a, n_b = np.concatenate([h.normal for h in a]), np.concatenate([h.normal for h in b])
    cos = np.clip(np.einsum("ij,ij->i", n_a[both], n_b[both]), -1.0, 1.0)
    return {
        "hit_agreement": float(np.mean(hit_a == hit_b)) if len(hit_a) else 1.0,
        "n_disagree": int(np.count_nonzero(hit_a != hit_b)),
        "max_distance_diff_m": float(np.max(np.abs(dist_a[both] - dist_b[both]))) if both.any() else 0.0,
        "max_normal_angle_deg": float(np.degrees(np.arccos(cos.min()))) if both.any() else 0.0,
    }


def _recording(caster: Any) -> Any:
    """Return a MeshRayCaster sharing ``caster``'s engine that keeps every ``cast`` batch in ``.batches``
    ((origins, directions, cutoff) each). Defined here so that the CLI's import of this module stays light."""
    from regrasp.grasping.raycast import MeshRayCaster

    class Recording(MeshRayCaster):
        def __init__(self) -> None:  # the wrapped caster's state: no second build
            self.__dict__.update(caster.__dict__)
            self.batches: list[tuple[np.ndarray, np.ndarray, float]] = []

        def cast(self, origins: object, directions: object, *, cutoff: float = np.inf) -> Any:
            self.batches.append((np.array(origins, dtype=np.float64), np.array(directions, dtype=np.float64),
                                 float(cutoff)))
            return super().cast(origins, directions, cutoff=cutoff)

    return Recording()
