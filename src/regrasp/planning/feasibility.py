"""Kinematic and collision feasibility of both arms, and of a held object, for the planning stages.

:class:`PlanningWorld` binds a :class:`RobotModel` to what every planning stage asks of it:

* batched IK of either arm's *grasp frame* to world poses (the chains end at the grasp sites, so a
  grasp pose is an IK target as it is, and ``pregrasp = grasp moved back along its -z``);
* batched collision checks of both arms against each other and the static world (table, torso, head)
  with :class:`CollisionModel` (spheres + distance fields, the paper's V-C);
* a held object as spheres covering its surface, reaching at most a margin beyond it (:func:`object_spheres`),
  checked against the static world and against the links of both arms that are not meant to touch it:
  neither hand (they hold it) nor the supportive wrist, which sits next to the grasp.

Building the collision model (sphere covers, fields, the never-in-contact calibration) takes seconds, so
:meth:`PlanningWorld.for_robot` keeps one per robot description.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import trimesh

from regrasp.config import option
from regrasp.errors import MeshError
from regrasp.robot.collision import CollisionModel, never_colliding_pairs
from regrasp.robot.ik import IkConfig, IkResult, solve_ik
from regrasp.robot.kinematics import ArmKinematics
from regrasp.robot.model import RobotModel
from regrasp.typing import FloatArray, check_array

__all__ = ["ObjectSpheres", "PlanningWorld", "SEARCH_IK", "hand_posture", "object_spheres"]

#: IK budget of the searches: most candidate targets are out of reach, and a target the seed table and
#: a few restarts cannot solve is dropped (a search has many more candidates than it needs).
SEARCH_IK = IkConfig(table_seeds=3, random_seeds=1, iterations_per_seed=15)

#: Supportive-arm links (from the palm back) that may touch the held object: the palm (the hand holds
#: it) and the wrist links right behind it.
_SUPPORT_LINKS_NEAR_OBJECT = 3
#: Functional-arm links that may touch the held object: the palm with the fingers (it grasps it).
_FUNCTIONAL_LINKS_NEAR_OBJECT = 1


class ObjectSpheres(NamedTuple):
    """A sphere cover of an object, in its frame: centres (K, 3) and radii (K,) (m).

    ``anchors`` (A, 3), optional: points spread over the object (the centres of its convex hull's surface
    clusters) that the observation pose keeps beyond the camera's minimal range; None: the centres.
    """

    centers: FloatArray
    radii: FloatArray
    anchors: FloatArray | None = None


def object_spheres(mesh: trimesh.Trimesh, *, margin: float = 0.01, samples: int = 3000, candidates: int = 800,
                   max_spheres: int = 64, seed: int = 0) -> ObjectSpheres:
    """Return spheres that together cover the mesh's surface and reach at most ``margin`` beyond it.

    Each sphere is a ball inscribed in the mesh grown by ``margin``: a surface sample s with outward normal
    n gives the centre s - t n of the largest ball (bisected over a geometric ladder of t) that touches s,
    holds no other sample (the shrinking-ball construction of the medial axis) and fits before the inward
    ray from s leaves the solid, and a radius t + margin.
    Of ``candidates`` such balls (at evenly spread samples), a greedy set cover keeps the fewest that contain every
    one of ``samples`` surface samples (a sample none contains gets a ball of the margin's own). The union hugs the
    shape: a handle's opening and the space between a can's spout and body stay free, where a cover of the convex
    hull closed them and bulged several centimetres beyond flat faces (it put the supportive forearm into a held
    watering can in 8 of 90 handover searches that found nothing, see
    ``benchmarks/results/plan_cover_before_after.json``). ``margin`` (>= the samples' spacing) also absorbs the
    simulator's convex parts, which are slightly larger than the mesh. An arm meets the surface first, so the
    interior needs no cover. Where the cover takes more than ``max_spheres`` (a mug's thin wall, a warped mesh's
    folds: 200-230 balls), the balls grow by half again (up to 8 margins) until it does not: every check of the
    object costs in proportion to its spheres.

    Args:
        mesh: the object (object frame), outward normals.
        margin: how far the spheres reach beyond the surface at most (m), where ``max_spheres`` suffice.
        samples: surface samples the cover must contain.
        candidates: inscribed balls the cover is chosen from.
        max_spheres: the most spheres the cover may take before its balls grow.
        seed: the surface sampling's seed.

    Raises:
        MeshError: the mesh is empty, has no area or is not closed (the inward rays need a solid).
    """
    from scipy.spatial import cKDTree

    from regrasp.grasping.raycast import MeshRayCaster

    if len(mesh.vertices) < 4 or not float(mesh.area) > 0.0:
        raise MeshError("object mesh", expected="a surface with at least 4 vertices and some area",
                        got=f"{len(mesh.vertices)} vertices, area {float(mesh.area):.3g} m^2")
    points, faces = trimesh.sample.sample_surface_even(mesh, samples, seed=seed)
    points = np.asarray(points, dtype=np.float64)
    tree = cKDTree(points)
    pick = np.unique(np.linspace(0, len(points) - 1, min(candidates, len(points))).astype(np.int64))
    s, n = points[pick], np.asarray(mesh.face_normals, dtype=np.float64)[faces[pick]]
    # The ball's diameter along -n must fit inside: up to the first face the inward ray leaves the solid
    # through. Where the ray leaves through no face (the normal points outward of the solid there: a fold of
    # a warped mesh), the ball is only the margin's around s; such balls grew 40 cm into free space.
    exit_ = MeshRayCaster(mesh).cast(s - 1e-6 * n, -n)
    inward = exit_.hit & (np.einsum("ij,ij->i", exit_.normal, -n) > 0.0)
    t_max = np.where(inward, 0.5 * exit_.distance, 0.0)
    ladder = np.geomspace(1e-3, max(float(np.max(mesh.extents)), 2e-3), 32)
    depth = np.zeros(len(s))  # the largest empty ball's radius found (0: none; a ball of ``margin`` at s)
    lo, hi = np.zeros(len(s), dtype=np.int64), np.full(len(s), len(ladder) - 1)
    while np.any(lo <= hi):
        act = np.flatnonzero(lo <= hi)
        mid = (lo[act] + hi[act]) // 2
        t = ladder[mid]
        d, _ = tree.query(s[act] - n[act] * t[:, None], distance_upper_bound=float(ladder[-1]) * 2.0)
        # The nearest sample is s itself (the ball holds no other), and the ball fits before the exit.
        empty = (d >= t * (1.0 - 1e-3)) & (t <= t_max[act])
        depth[act[empty]] = t[empty]
        lo[act[empty]] = mid[empty] + 1
        hi[act[~empty]] = mid[~empty] - 1
    centers = s - n * depth[:, None]
    reach = margin
    while True:
        radii = depth + reach
        chosen, open_ = _greedy_cover(tree.query_ball_point(centers, radii), len(points))
        if len(chosen) + int(np.count_nonzero(open_)) <= max_spheres or reach >= 8.0 * margin:
            break
        reach *= 1.5  # fewer, larger balls: a thin wall or a fold takes many of the margin's size
    anchors = _hull_anchors(mesh, samples=samples, seed=seed)
    if np.any(open_):  # samples no candidate contains (not seen: each candidate's own sample is near them)
        extra = points[open_]
        return ObjectSpheres(np.vstack([centers[chosen], extra]),
                             np.concatenate([radii[chosen], np.full(len(extra), reach)]), anchors)
    return ObjectSpheres(centers[chosen], radii[chosen], anchors)


def _greedy_cover(members: list[list[int]], n_points: int) -> tuple[list[int], np.ndarray]:
    """Return (the candidates chosen, (n_points,) the points none of them contains) of a greedy set cover.

    ``members[i]``: the points candidate i contains; the candidate containing most uncovered points is taken
    until no candidate adds one.
    """
    cover = np.zeros((len(members), n_points), dtype=bool)  # candidate i contains point j
    for i, m in enumerate(members):
        cover[i, m] = True
    open_ = np.ones(n_points, dtype=bool)
    gain = cover.sum(axis=1)
    chosen: list[int] = []
    while len(gain):
        i = int(np.argmax(gain))
        if gain[i] <= 0:
            break
        chosen.append(i)
        new = np.flatnonzero(cover[i] & open_)
        open_[new] = False
        gain -= cover[:, new].sum(axis=1)
    return chosen, open_


def _hull_anchors(mesh: trimesh.Trimesh, *, count: int = 10, samples: int = 3000, seed: int = 0) -> FloatArray:
    """Return (count, 3) centres of k-means clusters of the mesh's convex hull surface (see ObjectSpheres.anchors).

    Raises:
        MeshError: the hull is flat.
    """
    from scipy.cluster.vq import kmeans2

    try:
        hull = mesh.convex_hull
    except Exception as exc:  # qhull on flat input
        raise MeshError("object mesh", expected="a solid with a 3D convex hull", got=str(exc)) from None
    points, _ = trimesh.sample.sample_surface_even(hull, samples, seed=seed)
    points = np.vstack([points, hull.vertices])
    centers, labels = kmeans2(points, min(count, len(points)), seed=seed, minit="++")
    return np.asarray(centers[np.isin(np.arange(len(centers)), labels)], dtype=np.float64)


@dataclass(frozen=True)
class WorldConfig:
    """Options of the collision model built for planning."""

    calibration: int = option(300, "Random configurations of the never-in-contact calibration of within-arm pairs.")
    voxel_size: float = option(0.01, "Voxel size of the static distance fields (m).")
    seed: int = option(0, "Seed of the calibration.")
    support_closure: float = option(
        0.6, "Supportive fingers' posture: this fraction of their closed-on-nothing angles.")


def hand_posture(robot: RobotModel, *, support_closure: float) -> FloatArray:
    """Return (nq,) qpos with both hands in their planning posture (arms at home).

    The sphere model carries the hands rigidly, so one posture stands for all grasps: the supportive
    gripper's fingers at ``support_closure`` of the angles they settle at when closed on nothing (wrapped
    round a body of a few centimetres), the functional hand in its preshape (thumb opposed). The postures
    come from a short simulation of the hands' servos; a replay of a plan in MuJoCo uses the same qpos.
    """
    import mujoco

    from regrasp.robot.hands import Hand

    model = robot.model
    sup, fun = robot.arm("supportive").side, robot.arm("functional").side
    data = robot.make_data()
    Hand(robot, sup).close(data)
    Hand(robot, fun).preshape(data)
    for _ in range(int(round(1.0 / model.opt.timestep))):
        mujoco.mj_step(model, data)
    qpos = np.array(model.qpos0, dtype=np.float64)
    arm_adr = {int(a) for side in (sup, fun) for a in robot.arm_index(side).qpos_adr}
    for j in range(model.njnt):
        adr = int(model.jnt_qposadr[j])
        if adr in arm_adr or int(model.jnt_type[j]) not in (2, 3):  # hinge/slide hand joints only
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or ""
        if name.startswith(sup):
            qpos[adr] = model.qpos0[adr] + support_closure * (data.qpos[adr] - model.qpos0[adr])
        elif name.startswith(fun):
            qpos[adr] = data.qpos[adr]
    for side in (sup, fun):
        qpos[robot.arm_index(side).qpos_adr] = robot.arm(side).home
    return qpos


class PlanningWorld:
    """Both arms of a robot with grasp-site IK chains and a collision model of the robot and its world.

    Args:
        robot: the robot (its description names the supportive and functional arms).
        config: collision-model options.
    """

    _CACHE: dict[tuple[str, WorldConfig], PlanningWorld] = {}

    def __init__(self, robot: RobotModel, config: WorldConfig | None = None) -> None:
        cfg = config or WorldConfig()
        self.robot = robot
        self.support_side = robot.arm("supportive").side
        self.functional_side = robot.arm("functional").side
        model = robot.model
        self.kinematics: dict[str, ArmKinematics] = {
            side: ArmKinematics.from_mujoco(model, arm.joints, arm.grasp_site, base_body=arm.base_body)
            for side, arm in robot.description.arms.items()
        }
        self.T_base_world = np.linalg.inv(next(iter(self.kinematics.values())).T_world_base)
        self.hand_qpos = hand_posture(robot, support_closure=cfg.support_closure)
        disabled = never_colliding_pairs(model, self.kinematics, np.random.default_rng(cfg.seed),
                                         samples=cfg.calibration, qpos=self.hand_qpos)
        self.collision = CollisionModel.from_mujoco(model, self.kinematics, qpos=self.hand_qpos,
                                                    disabled_pairs=disabled, voxel_size=cfg.voxel_size)
        self.home = {side: np.asarray(arm.home, dtype=np.float64) for side, arm in robot.description.arms.items()}
        self.limits = {side: robot.joint_limits(side) for side in self.kinematics}
        self.pregrasp_offset = {side: float(arm.pregrasp_offset) for side, arm in robot.description.arms.items()}
        # Spheres of the arm links a held object is checked against.
        cm = self.collision
        self._object_check_spheres = {}
        self._object_check_clusters = {}  # the same links' clusters (a link's spheres are whole clusters)
        for role, side, near in (("support", self.support_side, _SUPPORT_LINKS_NEAR_OBJECT),
                                 ("functional", self.functional_side, _FUNCTIONAL_LINKS_NEAR_OBJECT)):
            a = cm.arm_names.index(side)
            last = len(self.kinematics[side].link_names) - 1
            self._object_check_spheres[role] = np.flatnonzero((cm.sphere_arm == a) & (cm.sphere_link <= last - near))
            self._object_check_clusters[role] = np.flatnonzero((cm.cluster_arm == a) & (cm.cluster_link <= last - near))

    @classmethod
    def for_robot(cls, robot: RobotModel, config: WorldConfig | None = None) -> PlanningWorld:
        """Return the (cached) planning world of ``robot``'s description."""
        cfg = config or WorldConfig()
        key = (str(robot.description.mjcf_path), cfg)
        world = cls._CACHE.get(key)
        if world is None or world.robot.description.arms != robot.description.arms:
            world = cls(robot, cfg)
            cls._CACHE[key] = world
        return world

    @property
    def support_shoulder(self) -> FloatArray:
        """(3,) world position of the supportive arm's shoulder: the origin of its chain's first link.

        The supportive grasp sampler's tilted views look from there (``reference_world`` of
        :func:`regrasp.grasping.support.sample_support_grasps`): its hand reaches a table object from that side.
        """
        kin = self.kinematics[self.support_side]
        T_base_link = kin.link_frames(self.home[self.support_side][None])[0, 0]
        return (kin.T_world_base @ T_base_link)[:3, 3].copy()

    # ------------------------------------------------------------------------------------------ IK

    def solve(self, side: str, T_world_grasp: object, *, rng: np.random.Generator, seeds: object | None = None,
              config: IkConfig | None = None) -> IkResult:
        """Return IK of arm ``side``'s grasp frame to world poses T_world_grasp: (B, 4, 4)."""
        T = check_array("T_world_grasp", T_world_grasp, ("B", 4, 4), finite=False)
        return solve_ik(self.kinematics[side], self.T_base_world @ T, rng=rng, seeds=seeds,
                        config=config or SEARCH_IK)

    def grasp_poses(self, side: str, q: object) -> FloatArray:
        """Return (B, 4, 4) world poses of arm ``side``'s grasp frame for configurations (B, 7)."""
        return self.kinematics[side].forward_world(q)

    # --------------------------------------------------------------------------------- collisions

    def arm_clearance(self, q_support: object, q_functional: object, *, floor: float | None = None,
                      reference: bool = False) -> FloatArray:
        """Return (B,) the smallest gap (m, < 0 = penetration) of both arms to each other and the world.

        floor: only whether each gap is >= floor matters (a validity test): the values keep that verdict
            exactly, and are computed faster (see :meth:`CollisionModel.check`).
        reference: use the collision model's reference path (:meth:`CollisionModel.check_reference`), for
            comparisons; ``floor`` is then ignored.
        """
        q_s = check_array("q_support", q_support, ("B", 7))
        q_f = check_array("q_functional", q_functional, (q_s.shape[0], 7))
        q = {self.support_side: q_s, self.functional_side: q_f}
        if reference:
            return self.collision.check_reference(q).clearance
        return self.collision.check(q, floor=floor).clearance

    def object_clearance(self, spheres: ObjectSpheres, T_world_obj: object, q_support: object,
                         q_functional: object, *, floor: float | None = None, reference: bool = False) -> FloatArray:
        """Return (B,) the smallest gap of a held object to the static world and the arms' far links.

        Args:
            spheres: the object's sphere cover (object frame).
            T_world_obj: (B, 4, 4) the object's poses.
            q_support, q_functional: (B, 7) the arms' configurations.
            floor: only whether each gap is >= floor matters: the values keep that verdict exactly.
            reference: measure every object sphere against every arm sphere (what the default, which
                goes down to the spheres only for the arm's geom clusters that may matter, is checked
                against); ``floor`` is then ignored.
        """
        T = check_array("T_world_obj", T_world_obj, ("B", 4, 4))
        B = T.shape[0]
        q = {self.support_side: check_array("q_support", q_support, (B, 7)),
             self.functional_side: check_array("q_functional", q_functional, (B, 7))}
        c_world = np.einsum("bij,kj->bki", T[:, :3, :3], spheres.centers) + T[:, None, :3, 3]  # (B, K, 3)
        c_base = c_world @ self.T_base_world[:3, :3].T + self.T_base_world[:3, 3]
        gap = np.full(B, np.inf)
        for fld in self.collision.fields:
            d = fld.distance(c_base.reshape(-1, 3)).reshape(B, -1) - spheres.radii
            gap = np.minimum(gap, d.min(axis=1))
        cm = self.collision
        if not reference:
            return self._object_arm_gap(c_base, spheres.radii, q, gap, floor)
        pos = cm.sphere_positions(q)  # (B, S, 3) base frame
        for idx in self._object_check_spheres.values():
            if not len(idx):
                continue
            diff = c_base[:, :, None, :] - pos[:, None, idx, :]
            dist = np.sqrt(np.einsum("bkse,bkse->bks", diff, diff))
            d = dist - spheres.radii[None, :, None] - cm.sphere_radius[idx][None, None, :]
            gap = np.minimum(gap, d.reshape(B, -1).min(axis=1))
        return gap

    def _object_arm_gap(self, centers: FloatArray, radii: FloatArray, q: dict[str, FloatArray], gap: FloatArray,
                        floor: float | None) -> FloatArray:
        """Fold the object spheres' (B, K, 3) smallest gap to the arm spheres into ``gap`` (B,) (the world's).

        Each (object sphere, arm cluster) bound (the cluster's bounding sphere) is refined sphere by
        sphere only while below a value already attained for its configuration (or below ``floor``):
        first each configuration's lowest bound, then the rest that may still matter. The minimum is the
        same as over every sphere pair.
        """
        cm = self.collision
        clusters = np.concatenate(list(self._object_check_clusters.values()))
        if not len(clusters):
            return gap
        cpos, spos = cm.centres(q)
        bound = (np.linalg.norm(centers[:, :, None, :] - cpos[:, None, clusters, :], axis=3)
                 - radii[None, :, None] - cm.cluster_radius[clusters][None, None, :]).reshape(len(gap), -1)
        best = gap.copy()
        n_g = len(clusters)

        def cap() -> FloatArray:
            return best if floor is None else np.where(best < floor, -np.inf, floor)

        def refine(b: np.ndarray, flat: np.ndarray) -> None:
            k, g = flat // n_g, clusters[flat % n_g]
            members = cm.cluster_members[g]  # (n, M) -1 padded
            valid = members >= 0
            m = np.where(valid, members, 0)
            d = np.linalg.norm(centers[b, k][:, None, :] - spos[b[:, None], m], axis=2) - radii[k][:, None] \
                - cm.sphere_radius[m]
            np.minimum.at(best, b, np.where(valid, d, np.inf).min(axis=1))

        first = np.argmin(bound, axis=1)
        rows = np.flatnonzero(bound[np.arange(len(gap)), first] < cap())
        if len(rows):
            refine(rows, first[rows])
        rest = bound < cap()[:, None]
        rest[rows, first[rows]] = False
        b, flat = np.nonzero(rest)
        for r0 in range(0, len(b), 4096):  # (n, M) temporaries in bounded chunks
            refine(b[r0: r0 + 4096], flat[r0: r0 + 4096])
        return best

    def model_data(self) -> Any:
        """Return a fresh ``mujoco.MjData`` of the robot in the planning posture (kinematics computed)."""
        import mujoco

        data = mujoco.MjData(self.robot.model)
        data.qpos[:] = self.hand_qpos
        mujoco.mj_forward(self.robot.model, data)
        return data
