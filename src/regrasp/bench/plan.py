"""``regrasp bench plan``: the scene protocol, Algorithm 1 and the observation pose on novel instances.

Each novel instance of a category lies on the table at the protocol's three yaws (-45, 0, 45 degrees,
random shift and roll, see :mod:`regrasp.planning.scene`). Per scene: the direct functional grasp's
verdict, supportive grasps (``--grasps sampler``: the V-B sampler of :mod:`regrasp.grasping`, from a top
view and views tilted toward the supportive arm's shoulder, :attr:`PlanningWorld.support_shoulder`;
``--grasps body``: :func:`regrasp.planning.scene.body_grasps`, approaches tilted up to 60 degrees),
the handover search and the view pose.
Planning uses the ground-truth mesh and functional grasp (allowed by issue 5; the JSON says so in
``shape_source``). Timings exclude the one-off construction of the planning world and the supportive pose
pool (cached for every later plan),
and each instance's ray caster (shared by its three yaws).
With ``--rest`` the object is first settled in MuJoCo as the trials do (``_place_stably`` of
:mod:`regrasp.episode.trial`: a lying watering can rolls over its handle, 60-105 degrees away from the
protocol's pose), and everything is planned there; each scene row also keeps the supportive sampler's
counts per check (``support_counts``).
Each scene draws from streams of its own (placement, planning, retry), seeded by (seed, instance, yaw).
With ``--retry filter`` (the default) every scene with a plan is planned once more as a trial does after
its supportive grasp closed on nothing (40 of 90 watering can trials at 3792cb6): the grasps within 2.5 cm of
the planned one dropped from the sampler's result; ``--retry exclude`` hands them to the sampler instead
(``exclude_obj``). ``retry_feasible_rate``: the share of those second plans found.
``--rest-cache FILE`` keeps the settled poses in an npz (keyed by instance id, yaw and seed) so that a before/after
comparison plans from the very same poses without simulating them again (``rest_cached`` says how many were read);
``--scenes 19@0,29@-45`` plans only those scenes.
The handover search runs as the pipeline's does (``--handover-retry``: a search without a feasible candidate once
more with 4 times the transforms), and a scene without a plan is planned again from up to ``--resample`` fresh
streams (``first_attempt_feasible_rate``: without them; proposed for the pipeline's plan_initial as
``PipelineConfig.plan_resamples``).
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from regrasp.config import option
from regrasp.errors import NoSupportGraspError, PlanningError

_SOURCES = {"sampler": "regrasp.grasping.support.sample_support_grasps (V-B: top view and views tilted toward the "
                       "supportive shoulder)",
            "body": "regrasp.planning.scene.body_grasps (planning stand-in, approaches tilted up to 60 degrees)"}

DESCRIPTION = "regrasp planning: direct-grasp infeasibility, handover search (Algorithm 1), view pose, timings"


@dataclass(frozen=True)
class Config:
    """Options of the planning benchmark."""

    category: str = option("spray_bottle", "Object category.")
    instances: int = option(10, "Novel instances (seeds 0..N-1), each at the three yaws.")
    seed: int = option(0, "Seed of the placements and the searches.")
    grasps: str = option("sampler", "Supportive grasps: the V-B sampler (regrasp.grasping) or the planning stand-in.",
                         choices=("sampler", "body"))
    approach_tilts: str = option("", "Comma-separated tilts (deg) about each grasp's closing axis added as variants "
                                 "(e.g. -45,-30,30,45); empty: none.")
    reach: bool = option(True, "The supportive sampler asks the supportive arm which grasps it reaches "
                         "(regrasp.planning.support_reach.SupportReach) and selects those first.")
    rest: bool = option(False, "Plan at the pose the object settles into in MuJoCo from the protocol's pose (as the "
                        "trials do, regrasp.episode.trial), not at the protocol's pose itself.")
    fallback: bool = option(True, "The supportive sampler's fallback when the arm reached none of its grasps "
                            "(SupportSamplerConfig.fallback_below; off: 0, the sampler before it).")
    retry: str = option("filter", "After a full plan, plan once more as a trial does when its supportive grasp closed "
                        "on nothing, the grasps within 2.5 cm of the planned one excluded: 'filter' drops them from "
                        "the sampler's result (regrasp.episode.pipeline's plan_initial), 'exclude' passes them to the "
                        "sampler (exclude_obj), 'none': no retry.", choices=("none", "filter", "exclude"))
    rest_cache: str = option("", "With --rest: an npz of settled poses keyed by scene (instance id and yaw), read "
                             "where it holds the scene and written with the poses it lacked; empty: none. The poses "
                             "are _place_stably's; the cache is only valid for the trial code that wrote it.")
    handover_retry: int = option(4, "A handover search that finds no feasible candidate runs once more with this many "
                                 "times the transforms per grasp, as the pipeline's does (PipelineConfig."
                                 "handover_retry_factor); 1: no retry.")
    resample: int = option(2, "Scenes without a plan are planned again (sampler, handover, view pose) from up to this "
                           "many fresh streams of their own, one after the other until one plans "
                           "(on 90 settled mugs 0, 1, 2, 3 planned 54, 59, 61, 62); 0: none.")
    scenes: str = option("", "Only these scenes, comma-separated INSTANCE@YAW (e.g. 19@0,29@-45; instance seeds of "
                         "0..instances-1); empty: all.")


def _scene_filter(text: str) -> set[tuple[int, int]] | None:
    """The (instance seed, yaw in degrees) pairs of ``--scenes`` (None: every scene)."""
    from regrasp.errors import ConfigError

    if not text.strip():
        return None
    out: set[tuple[int, int]] = set()
    for part in text.split(","):
        seed, sep, yaw = part.strip().partition("@")
        try:
            out.add((int(seed), int(round(float(yaw)))))
        except ValueError:
            raise ConfigError("scenes", expected="INSTANCE@YAW, comma-separated (e.g. 19@0,29@-45)",
                              got=repr(part)) from None
        if not sep:
            raise ConfigError("scenes", expected="INSTANCE@YAW, comma-separated (e.g. 19@0,29@-45)", got=repr(part))
    return out


def _cache_key(instance_id: str, yaw: float, seed: int) -> str:
    return f"{instance_id}@{int(round(yaw))}@s{seed}"


def _resting_pose(robot: Any, instance: Any, T_world_obj: np.ndarray) -> np.ndarray:
    """Return the (4, 4) pose the trials start from: the object settled in MuJoCo, put back where it rolled off."""
    from regrasp.episode.trial import _place_stably  # the trials' own placement: the same pose, not a copy of it
    from regrasp.sim.world import SimConfig, SimWorld

    with SimWorld.build(robot, instance, T_world_obj, config=SimConfig(noise=False)) as world:
        return np.asarray(_place_stably(world, T_world_obj), dtype=np.float64)


#: The pipeline's exclusion radius of failed supportive grasps (regrasp.episode.pipeline.plan_initial).
RETRY_EXCLUDE_RADIUS = 0.025


def _retry(mode: str, world: Any, caster: Any, scene: Any, inst: Any, spheres: Any, T_obj_failed: np.ndarray,
           reach: Any, shoulder: np.ndarray, hcfg: Any, rng: np.random.Generator, scfg: Any = None,
           retry_factor: int = 1, resample_keys: tuple[tuple[int, ...], ...] = ()) -> dict[str, Any]:
    """Plan again without the grasps near ``T_obj_failed`` (a grasp that closed on nothing); the row's retry keys.

    ``resample_keys``: seeds of the streams of further attempts when one finds no plan (``--resample``).
    """
    from regrasp.grasping.support import sample_support_grasps
    from regrasp.robot.mjcf_builder import TABLE_HEIGHT

    c0 = time.process_time()
    streams = [rng] + [np.random.default_rng(list(key)) for key in resample_keys]
    for attempt, stream in enumerate(streams):
        try:
            extra: dict[str, Any] = ({"exclude_obj": T_obj_failed[None], "exclude_radius": RETRY_EXCLUDE_RADIUS}
                                     if mode == "exclude" else {})
            support = sample_support_grasps(caster, scene.T_world_obj, rng=stream, table_z=TABLE_HEIGHT,
                                            reference_world=shoulder, reach=reach, config=scfg, **extra)
            grasps = [g for g in support.grasps
                      if np.linalg.norm(g.T_obj_grasp[:3, 3] - T_obj_failed[:3, 3]) > RETRY_EXCLUDE_RADIUS]
            _handover(world, scene.T_world_obj, grasps, inst.T_obj_functional, spheres, rng=stream, config=hcfg,
                      retry_factor=retry_factor)
        except PlanningError as exc:
            if attempt + 1 < len(streams):
                continue
            return {"retry_feasible": False, "retry_failure": f"{type(exc).__name__}: {exc}",
                    "retry_cpu_s": time.process_time() - c0}
        return {"retry_feasible": True, "retry_cpu_s": time.process_time() - c0, "retry_resampled": attempt}
    raise AssertionError("unreachable")  # the loop returns


def _handover(world: Any, T_world_obj: np.ndarray, grasps: list[Any], T_obj_functional: np.ndarray, spheres: Any, *,
              rng: np.random.Generator, config: Any, retry_factor: int) -> Any:
    """Algorithm 1 as the pipeline runs it (regrasp.episode.pipeline's ``_handover``): when the search finds no
    feasible candidate, once more with ``retry_factor`` times the transforms per grasp."""
    from regrasp.errors import NoFeasibleHandoverError
    from regrasp.planning.handover import plan_handover

    try:
        return plan_handover(world, T_world_obj, grasps, T_obj_functional, spheres, rng=rng, config=config)
    except NoFeasibleHandoverError:
        if retry_factor <= 1:
            raise
        more = dataclasses.replace(config, samples_per_grasp=config.samples_per_grasp * retry_factor,
                                   min_candidates=config.min_candidates * retry_factor)
        return plan_handover(world, T_world_obj, grasps, T_obj_functional, spheres, rng=rng, config=more)


def run(config: Config) -> dict[str, Any]:
    """Run the benchmark and return its JSON-able result."""
    from regrasp.grasping.gripper import SupportGripper
    from regrasp.grasping.raycast import MeshRayCaster
    from regrasp.grasping.support import SupportSamplerConfig, sample_support_grasps
    from regrasp.objects import get_category
    from regrasp.planning.feasibility import PlanningWorld, object_spheres
    from regrasp.planning.handover import HandoverConfig, approach_variants, pose_pool
    from regrasp.planning.scene import SCENE_YAWS_DEG, body_grasps, direct_functional_feasible, make_scene
    from regrasp.planning.support_reach import SupportReach
    from regrasp.planning.view_pose import plan_view_pose
    from regrasp.robot.mjcf_builder import TABLE_HEIGHT
    from regrasp.robot.model import RobotModel

    robot = RobotModel.default()
    t_build = time.perf_counter()
    world = PlanningWorld.for_robot(robot)
    hcfg = HandoverConfig()
    for side in (world.support_side, world.functional_side):
        pose_pool(world, side, hcfg)
    build_s = time.perf_counter() - t_build
    hand = robot.description.arm("supportive").hand
    max_width = float(hand.opening.widths[0]) if hand.opening is not None else float(hand.max_opening)
    tilts = tuple(float(t) for t in config.approach_tilts.split(",") if t.strip())
    gripper = SupportGripper.default()
    category = get_category(config.category)
    shoulder = world.support_shoulder
    scfg = SupportSamplerConfig() if config.fallback else SupportSamplerConfig(fallback_below=0)
    # The category's rules as the pipeline samples with them (regrasp.episode.pipeline.SUPPORT_RULES).
    from regrasp.episode.pipeline import SUPPORT_RULES

    scfg = dataclasses.replace(scfg, **SUPPORT_RULES.get(config.category, {}))
    rows: list[dict[str, Any]] = []
    sim_s = 0.0
    only = _scene_filter(config.scenes)
    cache: dict[str, np.ndarray] = {}
    if config.rest_cache and os.path.exists(config.rest_cache):
        with np.load(config.rest_cache) as data:
            cache = {k: np.asarray(data[k], dtype=np.float64) for k in data.files}
    n_cached = 0
    for i in range(config.instances):
        if only is not None and not any(s == i for s, _ in only):
            continue
        inst = category.generate(i)
        spheres = object_spheres(inst.mesh)
        caster = MeshRayCaster(inst.mesh)  # one per instance: the three yaws share it
        for yaw in SCENE_YAWS_DEG:
            if only is not None and (i, int(round(yaw))) not in only:
                continue
            # Each scene's placement from its own stream: the same scenes whatever the sampler and the search
            # draw (before/after comparisons of the sampler see the same objects in the same places).
            placement_rng = np.random.default_rng([config.seed, i, int(round(yaw)) % 360])
            # The planning too (as each trial has its own): a change that alters one scene's draws (a sampler's
            # fallback taken) leaves every other scene's plan as it was.
            rng = np.random.default_rng([config.seed, i, int(round(yaw)) % 360, 2])
            scene = make_scene(inst.mesh, inst.T_obj_functional, yaw, placement_rng, name=inst.id)
            rest_deg = None
            if config.rest:
                key = _cache_key(inst.id, yaw, config.seed)
                if key in cache:
                    T_rest = cache[key]
                    n_cached += 1
                else:
                    t_sim = time.perf_counter()
                    T_rest = _resting_pose(robot, inst, scene.T_world_obj)
                    sim_s += time.perf_counter() - t_sim
                    cache[key] = T_rest
                R0 = scene.T_world_obj[:3, :3]
                rest_deg = float(np.degrees(np.arccos(np.clip((np.trace(R0.T @ T_rest[:3, :3]) - 1.0) / 2.0, -1, 1))))
                scene = dataclasses.replace(scene, T_world_obj=T_rest)
                lowest = float((inst.mesh.vertices @ T_rest[:3, :3].T + T_rest[:3, 3])[:, 2].min())
                if lowest < TABLE_HEIGHT - 0.005:  # it rolled off the table (or sank into it): no scene to plan
                    rows.append({"instance": inst.id, "yaw_deg": yaw, "direct_feasible": False,
                                 "direct_reason": "not on the table", "rest_rotation_deg": rest_deg, "feasible": False,
                                 "failure": f"OffTable: lowest point {TABLE_HEIGHT - lowest:.3f} m below the table"})
                    continue
            direct = direct_functional_feasible(scene, world, rng=rng)
            row: dict[str, Any] = {"instance": inst.id, "yaw_deg": yaw, "direct_feasible": direct.feasible,
                                   "direct_reason": direct.reason}
            if rest_deg is not None:
                row["rest_rotation_deg"] = rest_deg
            for attempt in range(1 + max(0, config.resample)):
                # A failed plan is tried again from a fresh stream of its own (the supportive sampler's draws
                # decide a few scenes): the first attempt draws exactly what it drew without resampling.
                arng = rng if attempt == 0 else np.random.default_rng([config.seed, i, int(round(yaw)) % 360, 3,
                                                                       attempt])
                if attempt:
                    row["resampled"] = attempt
                a0 = time.process_time()
                try:
                    t0, c0 = time.perf_counter(), time.process_time()
                    if config.grasps == "sampler":
                        try:
                            reach = (SupportReach(world, T_world_functional=scene.T_world_functional) if config.reach
                                     else None)
                            support = sample_support_grasps(caster, scene.T_world_obj, rng=arng, table_z=TABLE_HEIGHT,
                                                            reference_world=shoulder, reach=reach, config=scfg)
                        except NoSupportGraspError as exc:
                            row["support_counts"] = dict(exc.result.counts)  # type: ignore[attr-defined]
                            raise
                        grasps = support.grasps
                        row["support_counts"] = dict(support.counts)
                    else:
                        grasps = body_grasps(scene, max_width=max_width)
                    if tilts:
                        grasps = approach_variants(grasps, caster, tilts_deg=tilts, gripper=gripper)
                    row.update(support_sampling_s=time.perf_counter() - t0,
                               support_sampling_cpu_s=time.process_time() - c0, n_support_grasps=len(grasps))
                    c0 = time.process_time()
                    plan = _handover(world, scene.T_world_obj, grasps, inst.T_obj_functional, spheres, rng=arng,
                                     config=hcfg, retry_factor=config.handover_retry)
                    row.update(handover_s=plan.timings["total"], handover_cpu_s=time.process_time() - c0,
                               cost=plan.cost, early_stopped=plan.early_stopped, n_candidates=plan.n_candidates)
                    c0 = time.process_time()
                    view = plan_view_pose(world, plan.grasp, inst.T_obj_functional, spheres, rng=arng)
                    row.update(view_pose_s=view.seconds, view_pose_cpu_s=time.process_time() - c0,
                               view_tilt_deg=view.tilt_deg, feasible=True)
                    row.pop("failure", None)
                    break
                except PlanningError as exc:
                    row.update(feasible=False, failure=f"{type(exc).__name__}: {exc}")
                    row["failed_attempts_cpu_s"] = row.get("failed_attempts_cpu_s", 0.0) + time.process_time() - a0
                    if attempt == 0:
                        row["first_failure"] = row["failure"]
            if row["feasible"] and config.retry != "none" and config.grasps == "sampler":
                # Its own stream: the first plans draw what they drew without the retry.
                retry_rng = np.random.default_rng([config.seed, i, int(round(yaw)) % 360, 1])
                row.update(_retry(config.retry, world, caster, scene, inst, spheres, plan.grasp.T_obj_grasp, reach,
                                  shoulder, hcfg, retry_rng, scfg, config.handover_retry,
                                  tuple((config.seed, i, int(round(yaw)) % 360, 4, a)
                                        for a in range(1, 1 + max(0, config.resample)))))
            rows.append(row)

    if config.rest and config.rest_cache and n_cached < len(cache):
        np.savez(config.rest_cache, **cache)  # type: ignore[arg-type]  # numpy's stub types allow_pickle only

    def med(key: str) -> float | None:
        vals = [r[key] for r in rows if key in r]
        return float(np.median(vals)) if vals else None

    failures: dict[str, int] = {}
    for r in rows:
        if not r["feasible"]:
            kind = r["failure"].split(":")[0]
            failures[kind] = failures.get(kind, 0) + 1
    return {
        "category": config.category,
        "shape_source": "ground-truth mesh and functional grasp (no registration)",
        "support_grasps_source": _SOURCES[config.grasps] + (
            f" + variants tilted about the closing axis by {list(tilts)} deg" if tilts else ""),
        "n_scenes": len(rows),
        "direct_infeasible_rate": float(np.mean([not r["direct_feasible"] for r in rows])),
        "feasible_rate": float(np.mean([r["feasible"] for r in rows])),
        # Planned at the first attempt (without --resample's fresh streams), and how many took more.
        "first_attempt_feasible_rate": float(np.mean([r["feasible"] and not r.get("resampled") for r in rows])),
        "resample": config.resample,
        "n_resampled_feasible": sum(1 for r in rows if r["feasible"] and r.get("resampled")),
        "handover_retry": config.handover_retry,
        # Of the scenes with a plan: a second plan with the planned supportive grasp's neighbourhood excluded.
        "retry": config.retry,
        "support_fallback": config.fallback,
        "n_fallback_taken": sum(1 for r in rows if r.get("support_counts", {}).get("fallback") == 1),
        "retry_feasible_rate": (float(np.mean([r["retry_feasible"] for r in rows if "retry_feasible" in r]))
                                if any("retry_feasible" in r for r in rows) else None),
        "support_sampling_s_median": med("support_sampling_s"),
        "handover_s_median": med("handover_s"),
        "view_pose_s_median": med("view_pose_s"),
        # CPU seconds of this process: on a machine loaded by other work, nearer what an idle one takes.
        "support_sampling_cpu_s_median": med("support_sampling_cpu_s"),
        "handover_cpu_s_median": med("handover_cpu_s"),
        "view_pose_cpu_s_median": med("view_pose_cpu_s"),
        "cost_median": med("cost"),
        "n_support_grasps_median": med("n_support_grasps"),
        "failures": failures,
        "world_build_s": build_s,
        "pose": "resting pose in MuJoCo (regrasp.episode.trial._place_stably)" if config.rest else "protocol pose",
        "rest_sim_s": sim_s if config.rest else None,
        "rest_cached": n_cached if config.rest else None,
        "scenes_only": config.scenes or None,
        "handover_config": {k: getattr(hcfg, k) for k in hcfg.__dataclass_fields__},
        "scenes": rows,
        "note": "wall and CPU times of this run, on whatever else the machine ran meanwhile (compare runs made alike)",
        "load_average": list(os.getloadavg()),
    }
