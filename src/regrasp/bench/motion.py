"""``regrasp bench motion``: joint-space motion planning between IK solutions of reachable poses.

Endpoints are IK solutions (the planning world's grasp-frame IK) of random poses (uniform orientation)
in two regions where the pipeline moves its hands: over the table in front of the robot and the
handover workspace; a solution is kept when it is collision-free with the other arm at home. Motions
come in five kinds: the supportive arm alone, the functional arm alone, both arms together (14 joints),
the supportive arm carrying an object (a 20 cm cylinder across its grasp frame, checked against the
world and the arms), and the supportive arm with that cylinder as an obstacle where the hand would pass
halfway along the straight segment (hand travel >= 20 cm), which forces a detour. Then the seven motions
of a regrasp (:data:`PIPELINE_STEPS`) on protocol scenes with their Algorithm-1 handover plans. Each
motion is planned once (straight segment, RRT-Connect where it collides);
the figures are the share solved, the share straight, planning times (median, p90) per planner and the
paths' smallest clearance.

With ``reference`` every motion is planned a second time, from the same planner seed, with the reference
collision checks (:attr:`MotionConfig.reference_checks`: full clearances of every state, the collision
model's plain refinement): the same verdicts must give the same paths, and the two times are the
before/after of the fast checks (``reference_*`` figures, ``agreement``).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp.bench.common import percentile
from regrasp.config import option
from regrasp.errors import NoPathError

DESCRIPTION = "joint-space motions between IK solutions of reachable poses: solved, straight vs RRT-Connect, times"

KINDS = ("support", "functional", "both", "support_holding", "object_in_the_way")


@dataclass(frozen=True)
class Config:
    """Options of the motion-planning benchmark."""

    motions: int = option(20, "Motions per kind (see the module docstring).")
    poses: int = option(800, "Random poses per arm whose IK solutions give the endpoints.")
    resolution: float = option(0.02, "Largest joint step (rad) between checked configurations.")
    clearance: float = option(0.0, "Clearance (m) a path must keep.")
    planner_time: float = option(1.0, "RRT-Connect's time limit (s).")
    seed: int = option(2026, "Random seed of the poses and the planner.")
    scenes: int = option(6, "Scenes (spray bottle, watering can, mug in turn) whose regrasp motions are planned.")
    reference: bool = option(True, "Also plan every motion with the reference collision checks and compare.")


def _endpoints(world: Any, side: str, count: int, rng: np.random.Generator) -> np.ndarray:
    """Return (M, 7) collision-free IK solutions of arm ``side`` for random poses (the other arm at home)."""
    from regrasp.planning.handover import HandoverConfig
    from regrasp.robot.mjcf_builder import TABLE_FRONT_X, TABLE_HEIGHT

    ws = HandoverConfig()
    table_low = np.array([TABLE_FRONT_X + 0.05, -0.35, TABLE_HEIGHT + 0.08])
    table_high = np.array([TABLE_FRONT_X + 0.40, 0.35, TABLE_HEIGHT + 0.35])
    half = count // 2
    p = np.concatenate([rng.uniform(table_low, table_high, size=(half, 3)),
                        rng.uniform(ws.workspace_low, ws.workspace_high, size=(count - half, 3))])
    T = np.repeat(np.eye(4)[None], count, axis=0)
    T[:, :3, :3] = Rotation.random(count, random_state=rng).as_matrix()
    T[:, :3, 3] = p
    ik = world.solve(side, T, rng=rng)
    q = ik.q[ik.success]
    other = world.functional_side if side == world.support_side else world.support_side
    home = np.repeat(world.home[other][None], len(q), axis=0)
    gap = world.arm_clearance(q, home) if side == world.support_side else world.arm_clearance(home, q)
    return q[gap >= 0.0]


#: The motions of one regrasp, in order, with what :func:`plan_motion` is told about the object.
PIPELINE_STEPS = (
    "home -> supportive pregrasp (object on the table, endpoint_contact)",
    "supportive pregrasp -> grasp (object on the table, ignore_hand_object)",
    "lift 10 cm (held, endpoint_contact)",
    "lifted -> handover, functional arm at home (held)",
    "functional home -> pregrasp (held, endpoint_contact)",
    "functional pregrasp -> grasp (held, ignore_hand_object)",
    "supportive retreat to home (held by the functional hand, endpoint_contact)",
)


def _pipeline_records(world: Any, config: Config, cfg: Any, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Return one record per motion of :data:`PIPELINE_STEPS` for each scene whose handover plan exists.

    Scenes follow the planning protocol (object lying on its side, :func:`make_scene`), supportive grasps
    are the planning stand-in (:func:`body_grasps`), the handover comes from Algorithm 1.
    """
    from regrasp.errors import PlanningError
    from regrasp.objects import get_category
    from regrasp.planning.feasibility import object_spheres
    from regrasp.planning.handover import HandoverConfig, plan_handover
    from regrasp.planning.motion import HeldObject
    from regrasp.planning.scene import SCENE_YAWS_DEG, body_grasps, make_scene

    sup, fun = world.support_side, world.functional_side
    categories = ("spray_bottle", "watering_can", "mug")
    records: list[dict[str, Any]] = []
    for i in range(config.scenes):
        inst = get_category(categories[i % 3]).generate(1 + i // 3)
        scene = make_scene(inst.mesh, inst.T_obj_functional, SCENE_YAWS_DEG[i % len(SCENE_YAWS_DEG)], rng)
        spheres = object_spheres(inst.mesh)
        try:
            plan = plan_handover(world, scene.T_world_obj, body_grasps(scene, max_width=0.11), inst.T_obj_functional,
                                 spheres, rng=rng, config=HandoverConfig(pool_size=10000))
        except PlanningError:
            continue
        T_lift = world.grasp_poses(sup, plan.q_support_initial_grasp[None])
        T_lift[0, 2, 3] += 0.10
        ik = world.solve(sup, T_lift, rng=rng, seeds=plan.q_support_initial_grasp[None])
        on_table = (spheres, scene.T_world_obj)
        held = HeldObject(spheres, np.linalg.inv(plan.grasp.T_obj_grasp))
        held_f = HeldObject(spheres, np.asarray(np.linalg.inv(plan.T_obj_functional), dtype=np.float64), side=fun)
        h_s, h_f = world.home[sup], world.home[fun]
        pre, grasp, lift = plan.q_support_initial_pregrasp, plan.q_support_initial_grasp, ik.q[0]
        hs, hf, hp = plan.q_support, plan.q_functional, plan.q_functional_pregrasp
        steps: list[tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray], dict[str, Any]]] = [
            ((h_s, h_f), (pre, h_f), {"obstacles_obj": on_table, "endpoint_contact": True}),
            ((pre, h_f), (grasp, h_f), {"obstacles_obj": on_table, "ignore_hand_object": True}),
            ((grasp, h_f), (lift, h_f), {"held": held, "endpoint_contact": True}),
            ((lift, h_f), (hs, h_f), {"held": held}),
            ((hs, h_f), (hs, hp), {"held": held, "endpoint_contact": True}),
            ((hs, hp), (hs, hf), {"held": held, "ignore_hand_object": True}),
            ((hs, hf), (h_s, hf), {"held": held_f, "endpoint_contact": True}),
        ]
        for name, (a, b, kw) in zip(PIPELINE_STEPS, steps):
            rec = _plan_record(world, {sup: a[0], fun: a[1]}, {sup: b[0], fun: b[1]}, kw, rng, cfg,
                               reference=config.reference)
            rec.update(kind=f"pipeline: {name}", scene=f"{inst.category}/{1 + i // 3}")
            records.append(rec)
    return records


def _plan_record(world: Any, start: dict[str, np.ndarray], goal: dict[str, np.ndarray], kw: dict[str, Any],
                 rng: np.random.Generator, cfg: Any, *, reference: bool) -> dict[str, Any]:
    """Return one motion's record: planned with the fast checks and, with ``reference``, the reference ones.

    Both plans start from the same generator state, so equal verdicts give equal paths.
    """
    import copy
    import dataclasses

    from regrasp.planning.motion import plan_motion

    def plan(generator: np.random.Generator, c: Any) -> tuple[dict[str, Any], Any]:
        t = time.perf_counter()
        try:
            p = plan_motion(world, start, goal, rng=generator, config=c, **kw)
            return {"solved": True, "planner": p.planner, "seconds": p.seconds,
                    "waypoints": len(p.path[world.support_side]), "min_clearance": p.min_clearance}, p
        except NoPathError as exc:
            return {"solved": False, "planner": "none", "seconds": time.perf_counter() - t,
                    "reason": str(exc)[:200]}, None

    twin = copy.deepcopy(rng)
    rec, p = plan(rng, cfg)
    if reference:
        ref, p_ref = plan(twin, dataclasses.replace(cfg, reference_checks=True))
        same = (ref["solved"] == rec["solved"] and ref["planner"] == rec["planner"]
                and (p is None or all(np.array_equal(p.path[s], p_ref.path[s]) for s in p.path)))
        rec.update(reference_seconds=ref["seconds"], reference_solved=ref["solved"], same_as_reference=bool(same))
        if p is not None and p_ref is not None:
            rec["clearance_diff_m"] = abs(p.min_clearance - p_ref.min_clearance)
    return rec


def run(config: Config) -> dict[str, Any]:
    """Run the benchmark and return its JSON-able result."""
    import trimesh

    from regrasp.planning.feasibility import PlanningWorld, object_spheres
    from regrasp.planning.motion import HeldObject, MotionConfig, check_path, plan_motion
    from regrasp.robot.model import RobotModel

    rng = np.random.default_rng(config.seed)
    t0 = time.perf_counter()
    world = PlanningWorld.for_robot(RobotModel.default())
    t_world = time.perf_counter() - t0
    sup, fun = world.support_side, world.functional_side
    ends = {side: _endpoints(world, side, config.poses, rng) for side in (sup, fun)}
    cylinder = trimesh.creation.cylinder(radius=0.035, height=0.20)
    T_grasp_obj = np.eye(4)
    T_grasp_obj[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # its axis along grasp y
    held = HeldObject(object_spheres(cylinder), T_grasp_obj)
    cfg = MotionConfig(resolution=config.resolution, clearance=config.clearance, planner_time=config.planner_time)

    def endpoint(kind: str) -> dict[str, np.ndarray]:
        q = {s: world.home[s].copy() for s in (sup, fun)}
        for s in ((sup, fun) if kind == "both" else (fun,) if kind == "functional" else (sup,)):
            q[s] = ends[s][rng.integers(len(ends[s]))]
        return q

    def valid(q: dict[str, np.ndarray], kind: str) -> bool:
        one = {s: q[s][None] for s in q}
        return check_path(world, one, held=held if kind == "support_holding" else None, config=cfg).ok

    # Warm-up: imports and first-call caches stay out of the timings.
    warm = endpoint("support")
    if valid(warm, "support"):
        try:
            plan_motion(world, warm, {s: world.home[s] for s in (sup, fun)}, rng=rng, config=cfg)
        except NoPathError:
            pass
    records: list[dict[str, Any]] = []
    for kind in KINDS:
        made = tries = 0
        while made < config.motions and tries < 50 * config.motions:
            tries += 1
            a, b = endpoint(kind), endpoint(kind)
            if not (valid(a, kind) and valid(b, kind)):
                continue
            obstacle = None
            if kind == "object_in_the_way":
                T_a, T_b, T_mid = world.grasp_poses(sup, np.stack([a[sup], b[sup], 0.5 * (a[sup] + b[sup])]))
                T_world_obj = np.eye(4)
                T_world_obj[:3, 3] = T_mid[:3, 3]
                obstacle = (held.spheres, T_world_obj)
                if np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) < 0.2 or not all(
                        check_path(world, {s: q[s][None] for s in q}, obstacles_obj=obstacle, config=cfg).ok
                        for q in (a, b)):
                    continue
            made += 1
            rec = _plan_record(world, a, b, {"held": held if kind == "support_holding" else None,
                                             "obstacles_obj": obstacle}, rng, cfg, reference=config.reference)
            rec["kind"] = kind
            records.append(rec)

    records.extend(_pipeline_records(world, config, cfg, rng))

    def summary(rs: list[dict[str, Any]]) -> dict[str, Any]:
        solved = [r for r in rs if r["solved"]]
        straight = [r["seconds"] for r in solved if r["planner"] == "straight"]
        rrt = [r["seconds"] for r in solved if r["planner"] == "rrt_connect"]
        return {
            "motions": len(rs),
            "solved": len(solved) / len(rs) if rs else float("nan"),
            "straight_share": len(straight) / len(solved) if solved else float("nan"),
            "rrt_share": len(rrt) / len(solved) if solved else float("nan"),
            "straight_median_s": percentile(straight, 50), "straight_p90_s": percentile(straight, 90),
            "rrt_median_s": percentile(rrt, 50), "rrt_p90_s": percentile(rrt, 90),
            "all_median_s": percentile([r["seconds"] for r in solved], 50),
            "all_p90_s": percentile([r["seconds"] for r in solved], 90),
            "rrt_median_waypoints": percentile([r["waypoints"] for r in solved if r["planner"] == "rrt_connect"], 50),
            "median_min_clearance_m": percentile([r["min_clearance"] for r in solved], 50),
            "failures": [r["reason"] for r in rs if not r["solved"]],
            **(reference_summary(rs) if config.reference else {}),
        }

    def reference_summary(rs: list[dict[str, Any]]) -> dict[str, Any]:
        solved = [r for r in rs if r["solved"]]
        rrt = [r for r in solved if r["planner"] == "rrt_connect"]
        return {
            "reference_all_median_s": percentile([r["reference_seconds"] for r in solved], 50),
            "reference_all_p90_s": percentile([r["reference_seconds"] for r in solved], 90),
            "reference_rrt_median_s": percentile([r["reference_seconds"] for r in rrt], 50),
            "reference_rrt_p90_s": percentile([r["reference_seconds"] for r in rrt], 90),
            "reference_total_s": float(sum(r["reference_seconds"] for r in rs)),
            "total_s": float(sum(r["seconds"] for r in rs)),
            "same_as_reference": float(np.mean([r["same_as_reference"] for r in rs])) if rs else float("nan"),
            "max_clearance_diff_m": float(max((r.get("clearance_diff_m", 0.0) for r in rs), default=0.0)),
        }

    return {
        **{k: v for k, v in summary(records).items() if k != "failures"},
        "per_kind": {kind: summary([r for r in records if r["kind"] == kind]) for kind in KINDS},
        "pipeline_steps": {step: summary([r for r in records if r["kind"] == f"pipeline: {step}"])
                           for step in PIPELINE_STEPS},
        "pipeline_scenes_planned": sum(1 for r in records if r["kind"] == f"pipeline: {PIPELINE_STEPS[0]}"),
        "endpoints_per_arm": {s: len(ends[s]) for s in (sup, fun)},
        "world_build_s": t_world,
        "motion_config": asdict(cfg),
        "planner": "straight joint-space segment, else OMPL RRT-Connect (ompl Python bindings) + shortcuts",
        "note": "one planning call per motion, times on a shared 2-core machine (other agents running)",
    }
