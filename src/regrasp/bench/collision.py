"""``regrasp bench collision``: the sphere/EDT collision model against MuJoCo's own contacts.

Configurations: both arms of the default robot uniformly random within their limits, plus as many
near-contact ones: further random configurations whose MuJoCo signed distance (the smallest contact
``dist``, with geom margins raised so that gaps show up as contacts) lies within ``near_band`` of
contact, on either side. The hands stay in the model's reference (open) configuration, as in the sphere
model. MuJoCo's verdict: ``mj_kinematics`` + ``mj_collision`` (the contact pass of ``mj_forward``) and
any contact with ``dist < 0``. Agreement is also given per
band of MuJoCo's signed distance, since a conservative cover alone must disagree within its tolerance;
``spheres_only`` gives the figures of the sphere model without its exact stage. The
sphere model's "never in contact" calibration of within-arm pairs runs on its own random
configurations (another seed).

``fast_vs_reference``: :meth:`CollisionModel.check` (the fast path) against
:meth:`CollisionModel.check_reference` (the plain refinement it replaced) in the same run: checks per
second of both on the sets above (one batch each) and, with the planning world's model
(:meth:`PlanningWorld.arm_clearance`, hands in their planning posture), on planner-like batches: joint-space
segments between IK solutions of reachable poses (both arms moving), sampled at the planner's resolution
and checked 8 states at a time (the first batch of a segment scan) and whole; with ``floor=0`` (the
planner's validity test) too; and the agreement: the largest clearance difference and the verdicts that differ.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from regrasp.bench.common import median_time
from regrasp.config import option
from regrasp.robot.collision import CollisionModel, never_colliding_pairs
from regrasp.robot.kinematics import ArmKinematics

DESCRIPTION = "sphere/EDT collision: checks/s and agreement with MuJoCo's contacts (random + near-contact)"


@dataclass(frozen=True)
class Config:
    """Options of the collision benchmark."""

    random: int = option(2000, "Uniformly random configurations (both arms).")
    near_contact: int = option(2000, "Near-contact configurations (MuJoCo distance within the band).")
    near_band: float = option(0.01, "Near contact: |MuJoCo signed distance| at most this (m).")
    calibration: int = option(2000, "Random configurations for the within-arm 'never in contact' pass.")
    tolerance: float = option(0.004, "Sphere cover tolerance (m): how far spheres may stick out of geoms.")
    capsule_tolerance: float = option(0.001, "The same for capsules (m).")
    voxel_size: float = option(0.01, "Voxel size of the static distance field (m).")
    repeats: int = option(5, "Timed repeats (median reported).")
    seed: int = option(2026, "Random seed.")
    segments: int = option(60, "Planner-like segments (both arms) for the fast-vs-reference comparison.")


class _MujocoOracle:
    """MuJoCo's signed distance of a configuration: the smallest contact ``dist`` (margins raised)."""

    def __init__(self, model: Any, arms: dict[str, ArmKinematics], *, reach: float,
                 ignore: set[tuple[str, str]] = frozenset()) -> None:  # type: ignore[assignment]
        import mujoco

        self.mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_path(model) if isinstance(model, str) else _copy(model)
        if reach > 0:
            self.model.geom_margin[:] = reach  # report gaps up to `reach` as contacts with dist > 0
        self.reach = reach
        self.data = mujoco.MjData(self.model)
        self.adr = {s: [int(self.model.joint(j).qposadr[0]) for j in k.joint_names] for s, k in arms.items()}
        # Pairs left out of the distance (not of the verdict): within-arm pairs never in contact, such as
        # a shoulder ball a few millimetres from the upper arm in every configuration.
        ids = {mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g): g for g in range(self.model.ngeom)}
        self.ignore = np.zeros((self.model.ngeom, self.model.ngeom), dtype=bool)
        for a, b in ignore:
            self.ignore[ids[a], ids[b]] = self.ignore[ids[b], ids[a]] = True

    def distance(self, q: dict[str, np.ndarray], k: int) -> float:
        d = self.data
        d.qpos[:] = self.model.qpos0
        for s, adr in self.adr.items():
            d.qpos[adr] = q[s][k]
        self.mujoco.mj_kinematics(self.model, d)  # contacts need poses only; no solver, no arena limits
        self.mujoco.mj_collision(self.model, d)
        n = d.ncon
        if not n:
            return self.reach
        dist = d.contact.dist[:n]
        counted = ~self.ignore[d.contact.geom1[:n], d.contact.geom2[:n]] | (dist < 0)
        return float(dist[counted].min()) if np.any(counted) else self.reach

    def distances(self, q: dict[str, np.ndarray]) -> np.ndarray:
        B = len(next(iter(q.values())))
        return np.array([self.distance(q, k) for k in range(B)])


def _compare(cm: CollisionModel, batches: list[dict[str, np.ndarray]], repeats: int) -> dict[str, Any]:
    """Return checks/s of the fast path (exact, and with floor 0) and the reference over the batches, and agreement."""
    n = sum(len(next(iter(b.values()))) for b in batches)

    def run_all(fn: Any) -> list[np.ndarray]:
        return [fn(b).clearance for b in batches]

    t_ref, ref = median_time(lambda: run_all(cm.check_reference), repeats=repeats, warmup=1)
    t_fast, fast = median_time(lambda: run_all(cm.check), repeats=repeats, warmup=1)
    t_floor, floor = median_time(lambda: run_all(lambda b: cm.check(b, floor=0.0)), repeats=repeats, warmup=1)
    r, f, v = np.concatenate(ref), np.concatenate(fast), np.concatenate(floor)
    return {
        "configurations": int(n), "batches": len(batches),
        "reference_checks_per_s": n / t_ref, "fast_checks_per_s": n / t_fast, "floor0_checks_per_s": n / t_floor,
        "speedup": t_ref / t_fast, "speedup_floor0": t_ref / t_floor,
        "max_clearance_diff_m": float(np.max(np.abs(r - f))),
        "verdicts_differing": int(np.sum((r < 0) != (f < 0))),
        "floor0_verdicts_differing": int(np.sum((r < 0) != (v < 0))),
        "reference_colliding": float(np.mean(r < 0)),
    }


def _planner_batches(config: Config) -> dict[str, Any]:
    """Fast vs reference on the planning world's model, with joint-space segments as the planner checks them."""
    from regrasp.bench.motion import _endpoints
    from regrasp.planning.feasibility import PlanningWorld
    from regrasp.planning.motion import _spread_order
    from regrasp.robot.model import RobotModel

    world = PlanningWorld.for_robot(RobotModel.default())
    rng = np.random.default_rng(config.seed + 2)
    sup, fun = world.support_side, world.functional_side
    ends = {s: _endpoints(world, s, 300, rng) for s in (sup, fun)}
    scan: list[dict[str, np.ndarray]] = []
    whole: list[dict[str, np.ndarray]] = []
    for _ in range(config.segments):
        a = np.concatenate([ends[s][rng.integers(len(ends[s]))] for s in (sup, fun)])
        b = np.concatenate([ends[s][rng.integers(len(ends[s]))] for s in (sup, fun)])
        k = max(1, int(np.ceil(np.max(np.abs(b - a)) / 0.02)))  # the planner's default resolution
        x = a + (np.arange(1, k + 1) / k)[:, None] * (b - a)
        whole.append({sup: x[:, :7], fun: x[:, 7:]})
        first = x[_spread_order(k)[:8]]
        scan.append({sup: first[:, :7], fun: first[:, 7:]})
    cm = world.collision
    return {"planner_scan_batches_of_8": _compare(cm, scan, config.repeats),
            "planner_whole_segments": _compare(cm, whole, config.repeats)}


def _copy(model: Any) -> Any:
    import copy

    return copy.deepcopy(model)


def run(config: Config) -> dict[str, Any]:
    """Run the benchmark and return its JSON-able result."""
    from regrasp.robot.model import RobotModel

    robot = RobotModel.default()
    model = robot.model
    arms = {s: ArmKinematics.from_mujoco(model, a.joints, a.ee_site, base_body=a.base_body)
            for s, a in robot.description.arms.items()}
    t0 = time.perf_counter()
    disabled = never_colliding_pairs(model, arms, np.random.default_rng(config.seed + 1), samples=config.calibration)
    cm = CollisionModel.from_mujoco(model, arms, tolerance=config.tolerance, voxel_size=config.voxel_size,
                                    capsule_tolerance=config.capsule_tolerance, disabled_pairs=disabled)
    build_s = time.perf_counter() - t0
    oracle = _MujocoOracle(model, arms, reach=max(0.05, 2 * config.near_band), ignore=disabled)

    rng = np.random.default_rng(config.seed)
    q_rand = {s: k.random_configurations(config.random, rng) for s, k in arms.items()}
    d_rand = oracle.distances(q_rand)
    # Near contact: keep drawing random configurations, keep those within the band of contact.
    near_q: dict[str, list[np.ndarray]] = {s: [] for s in arms}
    near_d: list[float] = []
    drawn = 0
    while len(near_d) < config.near_contact and drawn < 200 * config.near_contact:
        probe = {s: k.random_configurations(256, rng) for s, k in arms.items()}
        dist = oracle.distances(probe)
        drawn += 256
        keep = np.flatnonzero(np.abs(dist) <= config.near_band)[: config.near_contact - len(near_d)]
        for s in arms:
            near_q[s].extend(probe[s][keep])
        near_d.extend(dist[keep])
    q_near = {s: np.array(v).reshape(-1, arms[s].n) for s, v in near_q.items()}
    d_near = np.array(near_d)

    elapsed, res_rand = median_time(lambda: cm.check(q_rand), repeats=config.repeats, warmup=1)
    res_near = cm.check(q_near)
    spheres_only = replace(cm, narrowphase=False)  # the pure sphere model, for comparison
    elapsed_spheres, res_rand_s = median_time(lambda: spheres_only.check(q_rand), repeats=config.repeats, warmup=1)
    res_near_s = spheres_only.check(q_near)
    plain = _MujocoOracle(model, arms, reach=0.0)  # the model's own margins (0): the usual contact pass
    t1 = time.perf_counter()
    plain.distances(q_rand)
    mujoco_rate = config.random / (time.perf_counter() - t1)

    def stats(dist: np.ndarray, colliding: np.ndarray) -> dict[str, Any]:
        depth = -dist
        mj = dist < 0
        return {
            "configurations": int(len(depth)),
            "agreement": float(np.mean(mj == colliding)),
            "mujoco_colliding": float(np.mean(mj)),
            "spheres_colliding": float(np.mean(colliding)),
            "missed": int(np.sum(mj & ~colliding)),
            "missed_deep": int(np.sum(mj & ~colliding & (depth > 0.01))),
            "false_alarms": int(np.sum(~mj & colliding)),
            "max_missed_depth_m": float(np.max(depth[mj & ~colliding], initial=0.0)),
        }

    s_rand = stats(d_rand, res_rand.colliding)
    s_near = stats(d_near, res_near.colliding)
    d_all = np.concatenate([d_rand, d_near])
    c_all = np.concatenate([res_rand.colliding, res_near.colliding])
    s_all = stats(d_all, c_all)
    edges = [-np.inf, -0.01, -0.004, -0.002, 0.0, 0.002, 0.004, 0.01, np.inf]
    bands = {}
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (d_all >= lo) & (d_all < hi)
        if np.any(sel):
            bands[f"[{lo * 1000:g}, {hi * 1000:g}) mm"] = {
                "configurations": int(sel.sum()), "agreement": float(np.mean((d_all[sel] < 0) == c_all[sel])),
            }
    s_spheres = stats(d_all, np.concatenate([res_rand_s.colliding, res_near_s.colliding]))
    fast_vs_reference = {
        "random": _compare(cm, [q_rand], config.repeats),
        "near_contact": _compare(cm, [q_near], config.repeats),
        **_planner_batches(config),
    }
    return {
        "robot": f"default robot ({robot.description.mjcf_path.name}), hands in their reference pose",
        "fast_vs_reference": fast_vs_reference,
        "checks_per_s": config.random / elapsed,
        "agreement_with_mujoco": s_all["agreement"],
        "missed_deep": s_all["missed_deep"],
        "missed": s_all["missed"],
        "false_alarms": s_all["false_alarms"],
        "random": s_rand,
        "near_contact": s_near,
        "near_contact_drawn": drawn,
        "agreement_by_mujoco_distance": bands,
        "spheres_only": {
            "checks_per_s": config.random / elapsed_spheres,
            "agreement_with_mujoco": s_spheres["agreement"],
            "agreement_random": stats(d_rand, res_rand_s.colliding)["agreement"],
            "agreement_near_contact": stats(d_near, res_near_s.colliding)["agreement"],
            "missed_deep": s_spheres["missed_deep"],
            "false_alarms": s_spheres["false_alarms"],
        },
        "mujoco_contact_pass_checks_per_s": mujoco_rate,
        "spheres": int(len(cm.sphere_radius)),
        "clusters": int(len(cm.cluster_radius)),
        "cluster_pairs": int(len(cm.pairs)),
        "fields": [list(names) for names in cm.field_names],
        "disabled_within_arm_pairs": len(disabled),
        "build_s": build_s,
        "tolerance_m": config.tolerance,
        "capsule_tolerance_m": config.capsule_tolerance,
        "voxel_size_m": config.voxel_size,
        "note": ("checks_per_s: one batched call over the random configurations (spheres + EDT, exact "
                 "primitives where the spheres report contact); MuJoCo's rate: its C contact pass, one "
                 "configuration at a time; shared 2-core machine"),
    }
