"""Handover pose generation, the paper's Algorithm 1 (V-C), batched.

1. Supportive grasps nearer than ``min_grasp_separation`` to the functional grasp are dropped, and so are
   those whose hand overlaps the functional hand (:meth:`SupportReach.hands_apart`: the two grasp frames
   keep their relative pose at every handover, so such a grasp can never be handed over), then, grasps
   the sampler found reachable first (``info["reachable"]``) and best quality first, ``filter_chunk`` at a
   time (the reachable ones in chunks of their own) until ``feasible_grasps_wanted`` are left (or
   ``reachable_grasps_enough`` of the reachable ones), those whose grasp or pregrasp is out of reach or
   collides at the object's initial pose (:func:`filter_initial_grasps`: one IK call per chunk, one collision call).
2. The remaining grasps, best quality first, are taken a few at a time. For each grasp ``q_i`` and the
   functional grasp ``f`` (both at the initial pose), ``samples_per_grasp`` rigid transforms are drawn,
   each a rotation R about the midpoint m of the two grasp positions (global axes) and a translation of
   the midpoint to a point c of the handover workspace (global frame): ``(q_i, f) -> (A q_i, A f)`` with
   ``A = [R | c - R m]``. Uniform rotations put the supportive gripper out of reach for ~90 % of the draws,
   so a share ``guided_fraction`` of them is importance-sampled: R and c are those that put ``q_i`` (half
   of them) or ``f`` (the other half) onto a grasp pose of a pool of that arm's configurations (random
   within the limits, away from them by eq. (2), collision-free, the grasp frame inside the workspace);
   the rest are uniform (R on SO(3), c in the box). A guided candidate's pool configuration seeds its IK.
   The pool poses are not drawn uniformly: putting one grasp onto a pool pose puts the other grasp at a
   fixed transform from it, and the poses whose partner lies nearest a pose of the other arm's pool are
   drawn (:func:`matched_picks`), that pose's configuration seeding the other arm's IK (both IKs then
   start near comfortable solutions).
3. All candidates of the batch go through the checks together, each stage only on the survivors of the
   previous one: supportive IK, functional IK, collision (arms with each other and the world, the object's
   sphere cover with the world and the arms' far links), functional pregrasp IK (seeded with the grasp's
   solution) and its collisions. Eq. (2) over both arms' 14 joints needs the joints only, so candidates
   with both IK solutions are scored first and the collision and pregrasp checks run in order of cost,
   ``check_chunk`` at a time, until one passes: the result is the batch's cheapest feasible candidate, as
   with checking all, at a fraction of the collision checks (the hands are close at every handover, so
   these checks dominate).
4. After each batch, the search stops once the best cost is below ``c_stop`` (the paper's early stop).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from regrasp.config import option
from regrasp.errors import ConfigError, NoFeasibleHandoverError, NoSupportGraspError
from regrasp.geometry.transforms import check_pose
from regrasp.grasping.grasp import Grasp
from regrasp.grasping.gripper import SupportGripper
from regrasp.grasping.quality import QualityParams, pad_contact
from regrasp.grasping.raycast import MeshRayCaster
from regrasp.planning.feasibility import ObjectSpheres, PlanningWorld
from regrasp.planning.plan import HandoverPlan
from regrasp.planning.support_reach import SupportReach
from regrasp.robot.cost import joint_limit_cost
from regrasp.robot.ik import IkConfig
from regrasp.typing import FloatArray, check_array

__all__ = ["HandoverConfig", "INITIAL_IK", "InitialGrasps", "approach_variants", "filter_initial_grasps",
           "matched_picks", "plan_handover", "pose_pool", "prior_transforms", "sample_transforms"]


@dataclass(frozen=True)
class HandoverConfig:
    """Options of the handover search."""

    samples_per_grasp: int = option(64, "Rigid transforms T_j drawn per supportive grasp.")
    grasps_per_batch: int = option(1, "Supportive grasps whose candidates go through one batched check (with the pool "
                                   "matching the first grasp's batch alone reached c_stop in most scenes; 3 checked "
                                   "three times the candidates for it).")
    workspace_low: tuple[float, float, float] = option(
        (0.32, -0.12, 0.95), "Handover workspace, lower corner (m, world).", cli=False)
    workspace_high: tuple[float, float, float] = option(
        (0.50, 0.12, 1.20), "Handover workspace, upper corner (m, world).", cli=False)
    epsilon: float = option(0.35, "Eq. (2): joint-limit proximity (rad) from which a joint stops costing.")
    c_stop: float = option(0.1, "Algorithm 1's early stop: the best cost below this ends the search.")
    max_grasps: int = option(40, "Supportive grasps tried at most (best quality first).")
    guided_fraction: float = option(0.8, "Share of the transforms drawn from the arms' pose pools.")
    pool_size: int = option(50000, "Random configurations per arm the pose pools are drawn from.")
    pool_max_cost: float = option(0.25, "Eq. (2) cost (one arm) a pool configuration may have at most.")
    check_chunk: int = option(16, "Candidates collision-checked at a time, cheapest first.")
    filter_chunk: int = option(64, "Supportive grasps checked at the initial pose per batch (best quality first).")
    feasible_grasps_wanted: int = option(12, "The initial-pose check stops once this many grasps are feasible.")
    reachable_grasps_enough: int = option(
        3, "The initial-pose check stops after the grasps the sampler found reachable (info['reachable'] = 1) when "
        "this many of them are feasible (the others mostly fail the IK, at its full cost).")
    min_candidates: int = option(
        192, "Candidates per search at least: with few feasible grasps each gets more transforms.")
    min_grasp_separation: float = option(
        0.04, "A supportive grasp centre at least this far from the functional grasp centre (m): hands apart (the "
        "search checks the hands against each other anyway; 0.06 left a lying mug no grasp in 4 of 30 scenes).")

    def __post_init__(self) -> None:
        if self.samples_per_grasp < 1 or self.grasps_per_batch < 1 or self.max_grasps < 1:
            raise ConfigError("HandoverConfig", expected="samples_per_grasp, grasps_per_batch, max_grasps >= 1",
                              got=f"{self.samples_per_grasp}, {self.grasps_per_batch}, {self.max_grasps}")
        if not np.all(np.less_equal(self.workspace_low, self.workspace_high)):
            raise ConfigError("handover workspace", expected="low <= high",
                              got=f"{self.workspace_low}, {self.workspace_high}")
        if not (self.epsilon > 0 and 0 <= self.c_stop <= 1):
            raise ConfigError("HandoverConfig", expected="epsilon > 0, c_stop in [0, 1]",
                              got=f"{self.epsilon}, {self.c_stop}")


class InitialGrasps(NamedTuple):
    """Supportive grasps feasible at the initial pose: indices into the input list, and the joints (K, 7)."""

    indices: np.ndarray
    q_pregrasp: FloatArray
    q_grasp: FloatArray
    reasons: dict[str, int]


#: IK budget of the initial-pose filter: a few dozen grasps per scene, each worth solving (the search's
#: budget, SEARCH_IK, gave up on a third of the reachable grasps at the table and so on whole scenes).
INITIAL_IK = IkConfig(table_seeds=6, random_seeds=6, iterations_per_seed=25)


def _pregrasp(T: FloatArray, offset: float) -> FloatArray:
    out = T.copy()
    out[..., :3, 3] -= offset * T[..., :3, 2]
    return out


def filter_initial_grasps(world: PlanningWorld, T_world_obj: object, grasps: list[Grasp], *,
                          rng: np.random.Generator) -> InitialGrasps:
    """Return the supportive grasps whose grasp and pregrasp are reachable and collision-free on the table.

    The functional arm stays at home. Contact between the supportive hand and the object is the grasp's
    and is not checked; the hand against the table is.
    """
    T_obj = check_pose("T_world_obj", T_world_obj)
    side, other = world.support_side, world.functional_side
    n = len(grasps)
    if n == 0:
        return InitialGrasps(np.zeros(0, dtype=np.int64), np.zeros((0, 7)), np.zeros((0, 7)), {"no grasps": 1})
    Tg = T_obj @ np.stack([g.T_obj_grasp for g in grasps])
    Tp = _pregrasp(Tg, world.pregrasp_offset[side])
    ik_g = world.solve(side, Tg, rng=rng, config=INITIAL_IK)
    ok = ik_g.success.copy()
    q_pre = np.zeros((n, 7))
    if np.any(ok):
        ik_p = world.solve(side, Tp[ok], rng=rng, seeds=ik_g.q[ok], config=INITIAL_IK)
        q_pre[ok] = ik_p.q
        ok_pre = np.zeros(n, dtype=bool)
        ok_pre[ok] = ik_p.success
    else:
        ok_pre = ok.copy()
    reasons = {"grasp IK": int(np.count_nonzero(~ok)), "pregrasp IK": int(np.count_nonzero(ok & ~ok_pre))}
    both = ok & ok_pre
    idx = np.flatnonzero(both)
    if len(idx):
        home = np.repeat(world.home[other][None], 2 * len(idx), axis=0)
        clear = world.arm_clearance(np.concatenate([ik_g.q[idx], q_pre[idx]]), home)
        free = (clear[: len(idx)] >= 0.0) & (clear[len(idx):] >= 0.0)
        reasons["collision"] = int(np.count_nonzero(~free))
        idx = idx[free]
    return InitialGrasps(idx, q_pre[idx], ik_g.q[idx], reasons)


def approach_variants(grasps: list[Grasp], mesh: trimesh.Trimesh | MeshRayCaster, *, tilts_deg: tuple[float, ...],
                      palm_to_centre: float = 0.045, palm_half: float = 0.03,
                      gripper: SupportGripper | None = None, pad_params: QualityParams | None = None) -> list[Grasp]:
    """Return the grasps followed by copies tilted about their closing (x) axis by ``tilts_deg``.

    A rotation about the closing axis through the grasp centre keeps both contacts, the width and the
    contact normals (so an antipodal grasp stays antipodal and its quality holds), and only swings the
    approach, and with it the palm and the arm. A supportive gripper on a humanoid reaches a table
    object far better from above-beside than from straight above (a top view's grasps). Variants whose
    palm face (``palm_to_centre`` behind the centre, +-``palm_half`` across) would lie inside the mesh are
    dropped. Variants keep the original's quality and carry ``info["approach_tilt_deg"]``.

    ``mesh`` may be a :class:`MeshRayCaster` of the mesh (reuse the sampler's): the inside test casts one
    ray per palm point (a point is inside a closed mesh when the first surface its ray meets faces away
    from it), some hundred times faster than ``trimesh``'s containment test.

    With ``gripper``, a variant must also pass the sampler's finger-pad contact test
    (:func:`regrasp.grasping.quality.pad_contact` with ``pad_params``): the tilt swings the row of the
    paired fingers along with the approach, so on a thin part (a spout) they may no longer lie on it.
    """
    out = list(grasps)
    if not tilts_deg or not grasps:
        return out
    offsets = np.array([[0.0, 0.0], [palm_half, 0.0], [-palm_half, 0.0], [0.0, palm_half], [0.0, -palm_half]])
    variants, palms = [], []
    for g in grasps:
        for t in np.radians(tilts_deg):
            c, s_ = np.cos(t), np.sin(t)
            R = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, c, -s_, 0.0], [0.0, s_, c, 0.0], [0.0, 0.0, 0.0, 1.0]])
            T = g.T_obj_grasp @ R
            variants.append(Grasp(T, g.width, g.quality, g.contacts_obj.copy(),
                                  {**g.info, "approach_tilt_deg": float(np.degrees(t))}))
            palms.append(T[:3, 3] - palm_to_centre * T[:3, 2] + offsets[:, :1] * T[:3, 0] + offsets[:, 1:] * T[:3, 1])
    inside = _inside(mesh, np.concatenate(palms)).reshape(len(variants), -1)
    keep = np.flatnonzero(~inside.any(axis=1))
    if gripper is not None and len(keep):
        caster = mesh if isinstance(mesh, MeshRayCaster) else MeshRayCaster(mesh)
        T_keep = np.stack([variants[int(k)].T_obj_grasp for k in keep])
        widths = np.array([variants[int(k)].width for k in keep])
        keep = keep[pad_contact(caster, T_keep, widths, gripper, pad_params or QualityParams()).ok]
    out.extend(variants[int(k)] for k in keep)
    return out


def _inside(mesh: trimesh.Trimesh | MeshRayCaster, points: FloatArray) -> np.ndarray:
    """Return (N,) whether ``points`` (N, 3) lie inside the closed mesh (one ray each, see approach_variants)."""
    caster = mesh if isinstance(mesh, MeshRayCaster) else MeshRayCaster(mesh)
    # An oblique direction: a ray along a coordinate axis would graze the axis-aligned faces of boxes.
    direction = np.broadcast_to(np.array([0.2672612419124244, 0.5345224838248488, 0.8017837257372732]), points.shape)
    hits = caster.cast(points, direction)
    return np.asarray(hits.hit & (hits.normal @ direction[0] > 0.0), dtype=bool)


def sample_transforms(count: int, midpoint: object, low: object, high: object, rng: np.random.Generator) -> FloatArray:
    """Return (count, 4, 4) transforms A = [R | c - R m]: rotation R about ``midpoint`` m, m moved to c.

    R is uniform on SO(3) (global axes), c uniform in the box [low, high].
    """
    m = np.asarray(midpoint, dtype=np.float64)
    R = Rotation.random(count, random_state=rng).as_matrix()
    c = rng.uniform(np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64), size=(count, 3))
    A = np.zeros((count, 4, 4))
    A[:, :3, :3] = R
    A[:, :3, 3] = c - R @ m
    A[:, 3, 3] = 1.0
    return A


_POOLS: dict[tuple[object, ...], tuple[FloatArray, FloatArray]] = {}
_TREES: dict[int, tuple[FloatArray, cKDTree]] = {}
#: Metres of pose distance one unit of rotation-matrix (Frobenius) distance weighs in the pool matching
#: (30 degrees: 0.73 units, 7 cm).
_MATCH_ROTATION_WEIGHT = 0.1


def _pose_features(T: FloatArray) -> FloatArray:
    """(N, 12) features of poses (N, 4, 4): position, then the weighted rotation matrix."""
    return np.concatenate([T[:, :3, 3], _MATCH_ROTATION_WEIGHT * T[:, :3, :3].reshape(-1, 9)], axis=1)


def _pool_tree(T_pool: FloatArray) -> cKDTree:
    key = id(T_pool)
    hit = _TREES.get(key)
    if hit is None or hit[0] is not T_pool:
        hit = (T_pool, cKDTree(_pose_features(T_pool)))
        _TREES[key] = hit
    return hit[1]


def matched_picks(T_from: FloatArray, X: FloatArray, T_to: FloatArray, count: int,
                  rng: np.random.Generator, *, shortlist: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Return (picks into T_from (count,), their nearest poses in T_to (count,)) for the pool guidance.

    Putting one hand's grasp onto a pool pose ``T_from[i]`` puts the other hand's grasp at ``T_from[i] @ X``
    (X: the fixed transform between the two grasp frames). The poses of ``T_from`` whose image lies nearest a
    pose of the other arm's pool ``T_to`` (position and orientation) are the ones where the other arm has
    a comfortable configuration nearby too, a good IK seed: ``count`` picks are drawn from the
    ``shortlist * count`` best matches (all of them when the pool is smaller), without repeats while
    there are enough.
    """
    d, j = _pool_tree(T_to).query(_pose_features(T_from @ X), k=1)
    best = np.argsort(d, kind="stable")[: max(count, shortlist * count)]
    pick = rng.choice(best, size=count, replace=count > len(best))
    return pick, j[pick]


def pose_pool(world: PlanningWorld, side: str, cfg: HandoverConfig) -> tuple[FloatArray, FloatArray]:
    """Return (q (P, 7), T_world_grasp (P, 4, 4)) of comfortable, collision-free configurations of arm ``side``.

    Comfortable: eq. (2) cost of the arm at most ``pool_max_cost``; the grasp frame inside the handover
    workspace grown by 5 cm; the other arm at home. Cached per world, arm and options.
    """
    key = (id(world), side, cfg.pool_size, cfg.pool_max_cost, tuple(cfg.workspace_low), tuple(cfg.workspace_high),
           cfg.epsilon)
    if key in _POOLS:
        return _POOLS[key]
    kin = world.kinematics[side]
    q = kin.random_configurations(cfg.pool_size, np.random.default_rng(0x5EED))
    lim = world.limits[side]
    keep = joint_limit_cost(q, lim[:, 0], lim[:, 1], epsilon=cfg.epsilon) <= cfg.pool_max_cost
    q = q[keep]
    T = world.grasp_poses(side, q)
    lo, hi = np.asarray(cfg.workspace_low) - 0.05, np.asarray(cfg.workspace_high) + 0.05
    inside = np.all((T[:, :3, 3] >= lo) & (T[:, :3, 3] <= hi), axis=1)
    q, T = q[inside], T[inside]
    if len(q):
        other = world.functional_side if side == world.support_side else world.support_side
        home = np.repeat(world.home[other][None], len(q), axis=0)
        free = (world.arm_clearance(q, home) if side == world.support_side else world.arm_clearance(home, q)) >= 0.0
        q, T = q[free], T[free]
    _POOLS[key] = (q, T)
    return q, T


#: Largest turn (degrees) and shift (m) of the candidates drawn around a prior handover
#: (:func:`prior_transforms`): the in-hand correction moves the grasp by a few centimetres and degrees.
PRIOR_TURN_DEG = 20.0
PRIOR_SHIFT = 0.04


def prior_transforms(prior: HandoverPlan, T_obj_grasp: object, T_world_obj: object, T_obj_functional: object,
                     count: int, rng: np.random.Generator) -> FloatArray:
    """Return (count, 4, 4) transforms A of the held object (``T_world_obj`` -> ``A @ T_world_obj``) near ``prior``.

    A handover re-solved for the grasp as measured in hand differs from the one planned for the grasp as
    planned by the in-hand correction only: its neighbourhood is where the new one most likely lies, where
    uniform and pool draws (a handful of feasible transforms in hundreds) may find none. The first three
    put, for the grasp held, the supportive grasp frame at the prior's q*, the object at the prior's pose,
    the functional grasp at the prior's f*; the rest turn one of them about the midpoint of the two grasp
    positions (random axis, up to :data:`PRIOR_TURN_DEG`) and shift it (up to :data:`PRIOR_SHIFT` per axis).

    Args:
        prior: the handover planned before (its poses and joints).
        T_obj_grasp: (4, 4) the supportive grasp as held, object frame.
        T_world_obj: (4, 4) the object's pose now (in the hand).
        T_obj_functional: (4, 4) the functional grasp, object frame.
    """
    T_g = check_pose("T_obj_grasp", T_obj_grasp)
    T_obj0 = check_pose("T_world_obj", T_world_obj)
    T_of = check_pose("T_obj_functional", T_obj_functional)
    bases = np.stack([prior.T_world_support @ np.linalg.inv(T_g), prior.T_world_obj,
                      prior.T_world_functional @ np.linalg.inv(T_of)])  # object poses at the handover
    n_rand = max(0, count - len(bases))
    which = rng.integers(0, len(bases), size=n_rand)
    axis = rng.normal(size=(n_rand, 3))
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    angle = np.radians(PRIOR_TURN_DEG) * rng.uniform(0.0, 1.0, size=n_rand)
    R = Rotation.from_rotvec(axis * angle[:, None]).as_matrix()
    B = bases[which]
    m = 0.5 * ((B @ T_g)[:, :3, 3] + (B @ T_of)[:, :3, 3])  # the grasps' midpoint at each base pose
    D = np.tile(np.eye(4), (n_rand, 1, 1))
    D[:, :3, :3] = R
    D[:, :3, 3] = m - np.einsum("nij,nj->ni", R, m) + rng.uniform(-PRIOR_SHIFT, PRIOR_SHIFT, size=(n_rand, 3))
    poses = np.concatenate([bases, D @ B])[:count]
    return poses @ np.linalg.inv(T_obj0)


def plan_handover(world: PlanningWorld, T_world_obj: object, grasps: list[Grasp], T_obj_functional: object,
                  spheres: ObjectSpheres, *, rng: np.random.Generator,
                  config: HandoverConfig | None = None, held_q: object | None = None,
                  prior: HandoverPlan | None = None) -> HandoverPlan:
    """Return the handover plan of minimal eq. (2) cost found by Algorithm 1 (see the module docstring).

    Args:
        world: the robot's planning world.
        T_world_obj: (4, 4) the object's initial pose on the table.
        grasps: supportive grasp candidates (object frame), e.g. from the supportive sampler.
        T_obj_functional: (4, 4) the functional grasp (object frame).
        spheres: the object's sphere cover (object frame), see :func:`object_spheres`.
        rng: draws the transforms and IK restarts.
        held_q: (7,) the supportive arm's joints when the object is already held by ``grasps[0]`` at
            ``T_world_obj`` (the handover re-solved after the in-hand correction): that grasp is taken as it
            is, without the initial-pose filter (a pregrasp behind a grasp already made is of no use) and
            without the separation check.
        prior: with ``held_q``, a handover planned before for (nearly) this grasp: the candidates are drawn
            around it instead (:func:`prior_transforms`, ``min_candidates`` of them, both arms' IK seeded with
            its joints).

    Raises:
        NoSupportGraspError: no grasps given, or none feasible at the initial pose (the reason counts).
        NoFeasibleHandoverError: no candidate passed every check.
        InvalidPoseError: a pose that is not rigid.
    """
    cfg = config or HandoverConfig()
    t0 = time.perf_counter()
    T_obj0 = check_pose("T_world_obj", T_world_obj)
    T_of = check_pose("T_obj_functional", T_obj_functional)
    if not grasps:
        raise NoSupportGraspError("supportive grasps", expected="at least one candidate", got="none",
                                  hint="the grasp sampler found nothing on this mesh")
    if held_q is not None:
        q_held = check_array("held_q", held_q, (7,))
        init = InitialGrasps(np.zeros(1, dtype=np.int64), q_held[None].copy(), q_held[None].copy(), {})
        given = None
        if prior is not None:
            A = prior_transforms(prior, grasps[0].T_obj_grasp, T_obj0, T_of, cfg.min_candidates, rng)
            given = (A, np.repeat(prior.q_support[None], len(A), axis=0),
                     np.repeat(prior.q_functional[None], len(A), axis=0))
        return _search(world, T_obj0, grasps, T_of, spheres, init, t0, rng=rng, cfg=cfg, given=given)
    if prior is not None:
        raise ConfigError("plan_handover prior", expected="held_q with it (a re-solve for the grasp held)",
                          got="a prior without held_q")
    # The supportive hand must leave the functional grasp free: grasps near it would only collide later.
    p_f = T_of[:3, 3]
    apart = [i for i, g in enumerate(grasps) if np.linalg.norm(g.T_obj_grasp[:3, 3] - p_f) >= cfg.min_grasp_separation]
    if not apart:
        raise NoSupportGraspError("supportive grasps", expected=f">= {cfg.min_grasp_separation} m from the functional "
                                  "grasp", got=f"{len(grasps)} candidates, all nearer")
    # Grasps the sampler found reachable (``info["reachable"]``, see its ``reach``) first, then by quality.
    # The two hands keep their relative pose at every handover: a grasp whose hand overlaps the functional
    # hand there can never be handed over (most body grasps of a mug, next to its handle).
    reach = SupportReach(world, T_world_functional=T_obj0 @ T_of)
    clear = reach.hands_apart(T_obj0 @ np.stack([grasps[i].T_obj_grasp for i in apart]))
    overlap = int(np.count_nonzero(~clear))
    apart = [i for i, c in zip(apart, clear) if c]
    if not apart:
        raise NoSupportGraspError("supportive grasps", expected="a hand clear of the functional hand",
                                  got=f"{overlap} candidates apart from the functional grasp, each hand overlapping it")
    ranked = sorted(apart, key=lambda i: (-(grasps[i].info.get("reachable", -1.0) > 0), -grasps[i].quality))
    # Best first, a chunk at a time: the search needs a few feasible grasps, not every one of them.
    found: list[InitialGrasps] = []
    reasons: dict[str, int] = {}
    n_reach = sum(1 for i in ranked if grasps[i].info.get("reachable", -1.0) > 0)  # they lead the ranking
    bounds = sorted({0, len(ranked), *range(n_reach, len(ranked), cfg.filter_chunk)} | (
        set(range(0, n_reach, cfg.filter_chunk))))
    for c0, c1 in zip(bounds[:-1], bounds[1:]):
        chunk = np.asarray(ranked[c0:c1])
        part = filter_initial_grasps(world, T_obj0, [grasps[i] for i in chunk], rng=rng)
        for key, v in part.reasons.items():
            reasons[key] = reasons.get(key, 0) + v
        found.append(part._replace(indices=chunk[part.indices]))
        n_found = sum(len(f.indices) for f in found)
        if n_found >= cfg.feasible_grasps_wanted or (c1 == n_reach and n_found >= cfg.reachable_grasps_enough):
            break
    if overlap:
        reasons["hands overlap"] = overlap
    init = InitialGrasps(np.concatenate([f.indices for f in found]), np.concatenate([f.q_pregrasp for f in found]),
                         np.concatenate([f.q_grasp for f in found]), reasons)
    if not len(init.indices):
        raise NoSupportGraspError("supportive grasps at the initial pose", expected="one reachable and collision-free",
                                  got=f"{len(apart)} candidates apart from the functional grasp, rejected: {reasons}")
    return _search(world, T_obj0, grasps, T_of, spheres, init, t0, rng=rng, cfg=cfg)


def _search(world: PlanningWorld, T_obj0: FloatArray, grasps: list[Grasp], T_of: FloatArray, spheres: ObjectSpheres,
            init: InitialGrasps, t0: float, *, rng: np.random.Generator, cfg: HandoverConfig,
            given: tuple[FloatArray, FloatArray, FloatArray] | None = None) -> HandoverPlan:
    """Algorithm 1's search over the grasps that passed (or skipped) the initial-pose filter.

    ``given``: (A (M, 4, 4), supportive seeds (M, 7), functional seeds (M, 7)): the candidates of the first
    grasp instead of drawn ones (one batch, that grasp only).
    """
    t_init = time.perf_counter() - t0
    order = np.arange(min(len(init.indices), cfg.max_grasps) if given is None else 1)  # already best quality first
    sup, fun = world.support_side, world.functional_side
    lower = np.concatenate([world.limits[sup][:, 0], world.limits[fun][:, 0]])
    upper = np.concatenate([world.limits[sup][:, 1], world.limits[fun][:, 1]])
    off_f = world.pregrasp_offset[fun]
    F0 = T_obj0 @ T_of
    best: dict[str, object] | None = None
    n_cand = n_feas = 0
    rejected = {"support IK": 0, "functional IK": 0, "collision": 0, "functional pregrasp": 0}
    early = False
    # With few feasible grasps, each gets more transforms (the search's budget does not shrink with Q).
    M = max(cfg.samples_per_grasp, -(-cfg.min_candidates // max(1, len(order)))) if given is None else len(given[0])
    pools = {side: pose_pool(world, side, cfg) for side in (sup, fun)}
    n_sup = int(round(0.5 * cfg.guided_fraction * M)) if len(pools[sup][0]) else 0
    n_fun = int(round(0.5 * cfg.guided_fraction * M)) if len(pools[fun][0]) else 0
    n_uni = M - n_sup - n_fun
    for start in range(0, len(order), cfg.grasps_per_batch):
        rows = order[start: start + cfg.grasps_per_batch]
        k_idx = np.repeat(rows, M)  # position in init.* of each candidate
        parts, seeds_s, seeds_f = [], [], []
        if given is not None:
            parts, seeds_s, seeds_f = [given[0]], [given[1]], [given[2]]
        for k in rows if given is None else ():
            Q0 = T_obj0 @ grasps[init.indices[k]].T_obj_grasp
            X = np.linalg.inv(Q0) @ F0  # the functional grasp frame in the supportive one (fixed by the grasps)
            home_s = np.repeat(world.home[sup][None], M, axis=0)
            home_f = np.repeat(world.home[fun][None], M, axis=0)
            if n_sup and n_fun:
                # Pool poses of one arm whose partner pose lies near the other arm's pool: both IKs start
                # from comfortable configurations near their targets.
                pick_s, mate_f = matched_picks(pools[sup][1], X, pools[fun][1], n_sup, rng)
                pick_f, mate_s = matched_picks(pools[fun][1], np.linalg.inv(X), pools[sup][1], n_fun, rng)
                home_f[:n_sup] = pools[fun][0][mate_f]
                home_s[n_sup:n_sup + n_fun] = pools[sup][0][mate_s]
            else:
                pick_s = rng.integers(0, max(1, len(pools[sup][0])), size=n_sup)
                pick_f = rng.integers(0, max(1, len(pools[fun][0])), size=n_fun)
            parts.append(np.concatenate([
                pools[sup][1][pick_s] @ np.linalg.inv(Q0),  # puts q_i onto the supportive pool's grasp poses
                pools[fun][1][pick_f] @ np.linalg.inv(F0),  # puts f onto the functional pool's grasp poses
                sample_transforms(n_uni, 0.5 * (Q0[:3, 3] + F0[:3, 3]), cfg.workspace_low, cfg.workspace_high, rng),
            ]))
            home_s[:n_sup] = pools[sup][0][pick_s]
            home_f[n_sup:n_sup + n_fun] = pools[fun][0][pick_f]
            seeds_s.append(home_s)
            seeds_f.append(home_f)
        A = np.concatenate(parts)
        seed_f = np.concatenate(seeds_f)
        T_obj = A @ T_obj0
        Tq = T_obj @ np.stack([grasps[init.indices[k]].T_obj_grasp for k in k_idx])
        Tf = T_obj @ T_of
        n_cand += len(A)
        ik_s = world.solve(sup, Tq, rng=rng, seeds=np.concatenate(seeds_s))
        alive = np.flatnonzero(ik_s.success)
        rejected["support IK"] += len(A) - len(alive)
        if len(alive):
            ik_f = world.solve(fun, Tf[alive], rng=rng, seeds=seed_f[alive])
            rejected["functional IK"] += int(np.count_nonzero(~ik_f.success))
            alive, q_f = alive[ik_f.success], ik_f.q[ik_f.success]
        if len(alive):
            # The cost needs the joints only: score every kinematically feasible candidate, then run the
            # expensive checks (collisions, functional pregrasp) in order of cost, a chunk at a time, and
            # stop at the first chunk with a survivor; its cheapest survivor is the batch's best feasible
            # candidate, exactly as if every candidate had been checked.
            q_s = ik_s.q[alive]
            cost_all = joint_limit_cost(np.concatenate([q_s, q_f], axis=1), lower, upper, epsilon=cfg.epsilon)
            by_cost = np.argsort(cost_all, kind="stable")
            if best is not None:  # candidates no cheaper than the best so far cannot win
                by_cost = by_cost[cost_all[by_cost] < best["cost"]]  # type: ignore[operator]
            for c0 in range(0, len(by_cost), cfg.check_chunk):
                sel = by_cost[c0: c0 + cfg.check_chunk]
                cand, qs, qf = alive[sel], q_s[sel], q_f[sel]
                # Verdicts only (floor 0): the checks stop refining once a configuration is known free or not.
                clear = np.minimum(world.arm_clearance(qs, qf, floor=0.0),
                                   world.object_clearance(spheres, T_obj[cand], qs, qf, floor=0.0))
                free = clear >= 0.0
                rejected["collision"] += int(np.count_nonzero(~free))
                cand, qs, qf, sel = cand[free], qs[free], qf[free], sel[free]
                if not len(cand):
                    continue
                ik_p = world.solve(fun, _pregrasp(Tf[cand], off_f), rng=rng, seeds=qf)
                ok = ik_p.success.copy()
                if np.any(ok):
                    o = np.flatnonzero(ok)
                    clear = np.minimum(world.arm_clearance(qs[o], ik_p.q[o], floor=0.0),
                                       world.object_clearance(spheres, T_obj[cand[o]], qs[o], ik_p.q[o], floor=0.0))
                    ok[o] = clear >= 0.0
                rejected["functional pregrasp"] += int(np.count_nonzero(~ok))
                if not np.any(ok):
                    continue
                n_feas += int(np.count_nonzero(ok))
                j = int(np.flatnonzero(ok)[0])  # in order of cost: the first survivor is the cheapest
                c = cand[j]
                best = {"cost": float(cost_all[sel[j]]), "k": int(k_idx[c]), "T_obj": T_obj[c], "Tq": Tq[c],
                        "Tf": Tf[c], "q_s": qs[j], "q_f": qf[j], "q_p": ik_p.q[j]}
                break
        if best is not None and best["cost"] < cfg.c_stop:  # type: ignore[operator]
            early = start + cfg.grasps_per_batch < len(order)
            break
    if best is None:
        raise NoFeasibleHandoverError("handover pose", expected="a candidate feasible for both arms",
                                      got=f"{n_cand} candidates over {len(order)} grasps, rejected: {rejected}",
                                      hint="widen the workspace or draw more samples per grasp")
    k = int(best["k"])  # type: ignore[call-overload]
    total = time.perf_counter() - t0
    return HandoverPlan(
        grasp_index=int(init.indices[k]), grasp=grasps[int(init.indices[k])],
        T_world_support=np.asarray(best["Tq"]), T_world_functional=np.asarray(best["Tf"]),
        T_world_obj=np.asarray(best["T_obj"]), q_support=np.asarray(best["q_s"]),
        q_functional=np.asarray(best["q_f"]), q_functional_pregrasp=np.asarray(best["q_p"]),
        q_support_initial_pregrasp=init.q_pregrasp[k], q_support_initial_grasp=init.q_grasp[k],
        cost=float(best["cost"]), support_side=sup, functional_side=fun,  # type: ignore[arg-type]
        n_grasps_feasible=len(init.indices), n_candidates=n_cand, n_feasible=n_feas, early_stopped=early,
        timings={"initial_filter": t_init, "search": total - t_init, "total": total},
    )
