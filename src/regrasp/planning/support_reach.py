"""Which supportive grasps the supportive arm can take on the table: a fast test for the grasp sampler.

The sampler of :mod:`regrasp.grasping.support` ranks grasps by their hold on the object; the handover
search (:func:`regrasp.planning.handover.filter_initial_grasps`) then drops those the supportive arm
cannot take at the object's initial pose. On a lying watering can or mug every selected grasp was
dropped there often enough (18 and 22 of 90 trials ended without a supportive grasp): near the table
the arm reaches only some approach directions, and the hand's own bulk (palm, fingers) hits the table
for low, tilted approaches the sampler's depth-image checks let through. :class:`SupportReach` tells
the sampler which grasps the arm can take, in two steps of rising cost:

* :meth:`SupportReach.hand_clear`: the supportive hand's collision spheres (the planning model's, in
  its planning posture) placed at the grasp frame, against the static world's distance fields (table,
  robot body): no IK, microseconds per grasp, run before the sampler's mesh stage;
* :meth:`SupportReach.hands_apart` (given the functional grasp): the two hands at their grasps do not
  overlap; they keep that relative pose at every handover, so for a mug, whose handle (the functional
  grasp) lies a few centimetres from its body, most body grasps could never be handed over
  (:meth:`SupportReach.hand_free`: both, the sampler's test before its mesh stage);
* :meth:`SupportReach.reachable`: those, and an IK solution of the supportive arm's grasp frame (a small
  seed budget: a success is a real solution, a failure may be a miss) whose arm is clear of the table
  and the robot (the functional arm at home), run on the scored candidates before the selection.

It implements the :class:`regrasp.grasping.support.GraspReach` protocol.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from regrasp.geometry.transforms import check_pose
from regrasp.planning.feasibility import PlanningWorld
from regrasp.robot.ik import IkConfig
from regrasp.typing import FloatArray, check_array

__all__ = ["FALLBACK_REACH_IK", "REACH_IK", "TIP_DEPTH", "HandSpheres", "SupportReach", "hand_spheres",
           "open_fingertips"]

_HANDS: dict[int, tuple[PlanningWorld, HandSpheres, HandSpheres]] = {}

#: IK budget of the reachability test: seeds from the arm's table of nearest tip poses only. The test ranks
#: grasps for the selection, which wants a dozen reachable ones out of hundreds, so a reachable grasp that
#: this budget misses costs little; the handover search's initial filter solves the chosen ones again with
#: its larger budget (:data:`regrasp.planning.handover.INITIAL_IK`).
REACH_IK = IkConfig(table_seeds=4, random_seeds=1, iterations_per_seed=20)

#: IK budget of :meth:`SupportReach.fallback`, the sampler's second pass when the first reached no grasp: on a
#: far spray bottle (14 @ +45 deg, settled) REACH_IK missed the one grasp the handover's filter then solved.
FALLBACK_REACH_IK = IkConfig(table_seeds=6, random_seeds=20, iterations_per_seed=40)


#: How far (m) the open supportive hand's fingertip sites may lie inside the static world (the table) at a grasp
#: in :meth:`SupportReach.hand_clear`: the hand then stops that much short, which the grasp survives (spray bottles
#: held at 5-22 mm short); deeper, the fingertips land on the table and the hand closes 5-9 cm short of the
#: grasp, on nothing (watering cans grasped low from above: the planning posture's fingers reach 3.8 cm past
#: the grasp centre, the open hand's 6-7 cm).
TIP_DEPTH = 0.01

_TIPS: dict[str, FloatArray] = {}


def open_fingertips(world: PlanningWorld, side: str) -> FloatArray:
    """Return (K, 3) the fingertip sites of arm ``side``'s hand, opened fully for its approach, in its grasp frame.

    The opening the agent gives the supportive hand before it comes in (``hand_max - 0.011``, see
    :class:`regrasp.episode.agent.AgentConfig.support_open`), from a short simulation of the hand's servos (arms
    at their initial pose); cached per robot description.
    """
    import mujoco

    from regrasp.geometry.transforms import invert
    from regrasp.robot.hands import Hand

    robot = world.robot
    key = f"{robot.description.mjcf_path}:{side}"
    if key not in _TIPS:
        model = robot.model
        data = robot.make_data()
        hand = Hand(robot, side)
        hand.preshape_for_width(data, float(robot.arm(side).hand.max_opening) - 0.011)
        for _ in range(int(round(1.0 / model.opt.timestep))):
            mujoco.mj_step(model, data)
        tips = hand.fingertip_positions(data)
        T = invert(hand.T_world_grasp(data))
        _TIPS[key] = tips @ T[:3, :3].T + T[:3, 3]
    return _TIPS[key].copy()


class HandSpheres(NamedTuple):
    """A hand's collision spheres in its grasp frame, in the collision model's clusters (G of them, M members).

    cluster_centres (G, 3), cluster_radii (G,), member_centres (G, M, 3), member_radii (G, M), member_valid
    (G, M) bool (clusters have up to M members), ball: radius about the grasp origin holding them all.
    """

    cluster_centres: FloatArray
    cluster_radii: FloatArray
    member_centres: FloatArray
    member_radii: FloatArray
    member_valid: np.ndarray
    ball: float


def hand_spheres(world: PlanningWorld, side: str) -> HandSpheres:
    """Return the spheres of arm ``side``'s last link (the hand, rigid in the planning posture) in its grasp frame."""
    kin = world.kinematics[side]
    cm = world.collision
    last = len(kin.link_names) - 1
    q0 = world.home[side][None]
    # The grasp frame and the last link move together.
    T_grasp_link = np.linalg.inv(kin.forward(q0)[0]) @ kin.link_frames(q0)[0, last]
    R, t = T_grasp_link[:3, :3], T_grasp_link[:3, 3]
    clusters = np.flatnonzero((cm.cluster_arm == cm.arm_names.index(side)) & (cm.cluster_link == last))
    centres = cm.cluster_center[clusters] @ R.T + t
    radii = cm.cluster_radius[clusters].copy()
    members = cm.cluster_members[clusters]
    valid = members >= 0
    m = np.where(valid, members, 0)
    return HandSpheres(centres, radii, cm.sphere_center[m] @ R.T + t, cm.sphere_radius[m], valid,
                       float(np.max(np.linalg.norm(centres, axis=1) + radii)))


class SupportReach:
    """The supportive arm of a planning world, asked whether it can take grasps on the table.

    Args:
        world: the planning world (its collision model and the supportive arm's kinematics).
        T_world_functional: (4, 4) the functional grasp at the object's pose, or None. Given, a grasp is also
            reachable only where the two hands at their grasps (the functional one in its preshape) do not
            overlap (:meth:`hands_apart`): they keep that relative pose at every handover, so such a grasp
            can never be handed over (a mug's body next to its handle).
        ik: IK budget of :meth:`reachable`.
        tolerance: hand spheres may reach this far into the static world in :meth:`hand_clear` (m): the
            distance fields are interpolated on a voxel grid and the spheres over-cover the hand's geoms by a few
            millimetres, which the collision model's exact stage resolves later (twice that between the hands).
    """

    def __init__(self, world: PlanningWorld, *, T_world_functional: object | None = None, ik: IkConfig = REACH_IK,
                 tolerance: float = 0.005) -> None:
        self.world = world
        self.ik = ik
        self.tolerance = float(tolerance)
        self.T_world_functional = (None if T_world_functional is None
                                   else check_pose("T_world_functional", T_world_functional))
        key = id(world)
        if key not in _HANDS or _HANDS[key][0] is not world:
            _HANDS[key] = (world, hand_spheres(world, world.support_side), hand_spheres(world, world.functional_side))
        _, self.support_hand, self.functional_hand = _HANDS[key]
        h = self.support_hand
        self._cluster_centres, self._cluster_radii = h.cluster_centres, h.cluster_radii
        self._member_centres, self._member_radii, self._member_valid = h.member_centres, h.member_radii, h.member_valid
        # A bounding ball of the hand about the grasp origin: the fields are only queried cluster by cluster
        # for grasps whose ball comes near the static world.
        self._ball = h.ball
        self._tips = open_fingertips(world, world.support_side)

    def fallback(self) -> SupportReach:
        """The same test with the larger IK budget :data:`FALLBACK_REACH_IK` (the sampler's fallback pass)."""
        return SupportReach(self.world, T_world_functional=self.T_world_functional, ik=FALLBACK_REACH_IK,
                            tolerance=self.tolerance)

    def hands_apart(self, T_world_grasp: object) -> np.ndarray:
        """Return (N,) whether the supportive hand at T_world_grasp (N, 4, 4) keeps clear of the functional hand.

        The functional hand is at ``T_world_functional`` in its preshape (all True without one).
        """
        T = check_array("T_world_grasp", T_world_grasp, ("N", 4, 4))
        ok = np.ones(len(T), dtype=bool)
        if self.T_world_functional is None or not len(T):
            return ok
        F, s, f = self.T_world_functional, self.support_hand, self.functional_hand
        tol = 2.0 * self.tolerance
        near = np.flatnonzero(np.linalg.norm(T[:, :3, 3] - F[:3, 3], axis=1) < s.ball + f.ball + tol)
        if not len(near):
            return ok
        R, t = T[near, :3, :3], T[near, :3, 3]
        cf = f.cluster_centres @ F[:3, :3].T + F[:3, 3]  # (Gf, 3)
        mf = f.member_centres @ F[:3, :3].T + F[:3, 3]  # (Gf, Mf, 3)
        cs = np.einsum("nij,gj->ngi", R, s.cluster_centres) + t[:, None]  # (n, Gs, 3)
        bound = (np.linalg.norm(cs[:, :, None] - cf[None, None], axis=3) - s.cluster_radii[None, :, None]
                 - f.cluster_radii[None, None, :]).reshape(len(near), -1)
        n_f = len(f.cluster_radii)
        # Cluster pairs deepest first, grasp by grasp (as in hand_clear).
        rank = np.argsort(bound, axis=1)
        open_ = np.arange(len(near))
        for k in range(rank.shape[1]):
            flat = rank[open_, k]
            still = bound[open_, flat] < -tol
            open_, flat = open_[still], flat[still]
            if not len(open_):
                break
            gs, gf = flat // n_f, flat % n_f
            ps = np.einsum("kij,kmj->kmi", R[open_], s.member_centres[gs]) + t[open_, None]  # (k, Ms, 3)
            d = (np.linalg.norm(ps[:, :, None] - mf[gf][:, None], axis=3) - s.member_radii[gs][:, :, None]
                 - f.member_radii[gf][:, None, :])
            valid = s.member_valid[gs][:, :, None] & f.member_valid[gf][:, None, :]
            deep = np.where(valid, d, np.inf).reshape(len(open_), -1).min(axis=1) < -tol
            ok[near[open_[deep]]] = False
            open_ = open_[~deep]
        return ok

    def hand_free(self, T_world_grasp: object) -> np.ndarray:
        """Return (N,) whether the hand at T_world_grasp (N, 4, 4) is clear of the static world (:meth:`hand_clear`)
        and of the functional hand (:meth:`hands_apart`): the sampler's test before its mesh stage (no IK)."""
        T = check_array("T_world_grasp", T_world_grasp, ("N", 4, 4))
        ok = self.hand_clear(T)
        ok[ok] = self.hands_apart(T[ok])
        return ok

    def hand_clear(self, T_world_grasp: object) -> np.ndarray:
        """Return (N,) whether the supportive hand at grasp poses T_world_grasp (N, 4, 4) is clear of the static world.

        The hand is in the planning posture (:func:`regrasp.planning.feasibility.hand_posture`); its
        contact with the object is the grasp's and is not checked. The fingertips of the hand opened for its
        approach (:func:`open_fingertips`) may come no deeper than :data:`TIP_DEPTH` into the static world.
        """
        T = check_array("T_world_grasp", T_world_grasp, ("N", 4, 4))
        world = self.world
        Tb = world.T_base_world @ T
        ok = np.ones(len(T), dtype=bool)
        tol = self.tolerance
        # The verdict is the conjunction of per-pose tests (the fingertips, then each field's spheres), so their order
        # and the batch a pose is tested in change nothing: the cheap fingertip test goes first.
        # The open hand's fingertips, which reach further than the planning posture's, clear of the table.
        if len(T):
            tips = np.einsum("nij,kj->nki", Tb[:, :3, :3], self._tips) + Tb[:, None, :3, 3]
            gap = np.full(len(T), np.inf)
            for fld in world.collision.fields:
                gap = np.minimum(gap, fld.distance(tips.reshape(-1, 3)).reshape(len(T), -1).min(axis=1))
            ok[gap < -TIP_DEPTH] = False
        for fld in world.collision.fields:
            live = np.flatnonzero(ok)
            if not len(live):
                break
            near = live[fld.distance(Tb[live, :3, 3]) < self._ball]
            if not len(near):
                continue
            R, t = Tb[near, :3, :3], Tb[near, :3, 3]
            c = np.einsum("nij,gj->ngi", R, self._cluster_centres) + t[:, None]
            bound = fld.distance(c.reshape(-1, 3)).reshape(len(near), -1) - self._cluster_radii
            # A pose collides when the members of one of its clusters whose bound is below the tolerance reach
            # deeper: first its deepest cluster (usually the one that collides), then all the others at once.
            g = np.argmin(bound, axis=1)
            open_ = np.flatnonzero(bound[np.arange(len(near)), g] < -tol)
            g = g[open_]
            if len(open_):
                deep = self._members_deep(fld, R[open_], t[open_], g, tol)
                ok[near[open_[deep]]] = False
                open_ = open_[~deep]
            if len(open_):
                below = bound[open_] < -tol
                below[np.arange(len(open_)), np.argmin(bound[open_], axis=1)] = False
                rows, g = np.nonzero(below)
                if len(rows):
                    deep = self._members_deep(fld, R[open_[rows]], t[open_[rows]], g, tol)
                    ok[near[open_[rows[deep]]]] = False
        return ok

    def _members_deep(self, fld: object, R: FloatArray, t: FloatArray, g: np.ndarray, tol: float) -> np.ndarray:
        """(K,) whether a member sphere of cluster g (K,) of hands at R (K, 3, 3), t (K, 3) (base frame) lies deeper
        than ``tol`` in the field ``fld``."""
        p = np.einsum("kij,kmj->kmi", R, self._member_centres[g]) + t[:, None]
        d = fld.distance(p.reshape(-1, 3)).reshape(len(g), -1) - self._member_radii[g]  # type: ignore[attr-defined]
        return np.asarray(np.where(self._member_valid[g], d, np.inf).min(axis=1) < -tol)

    def reachable(self, T_world_grasp: object, *, rng: np.random.Generator) -> np.ndarray:
        """Return (N,) whether the supportive arm reaches grasp poses T_world_grasp (N, 4, 4) clear of the world.

        True: the hand is clear (:meth:`hand_clear`) and apart from the functional one (:meth:`hands_apart`),
        the IK found a solution within the joint limits and that arm is clear of the table, the robot's body
        and the functional arm at home. False may be a solution the small IK budget missed.
        """
        T = check_array("T_world_grasp", T_world_grasp, ("N", 4, 4))
        world = self.world
        ok = self.hand_free(T)
        idx = np.flatnonzero(ok)
        if len(idx):
            ik = world.solve(world.support_side, T[idx], rng=rng, config=self.ik)
            ok[idx] = ik.success
            solved = idx[ik.success]
            if len(solved):
                home = np.repeat(world.home[world.functional_side][None], len(solved), axis=0)
                ok[solved] = world.arm_clearance(ik.q[ik.success], home, floor=0.0) >= 0.0
        return ok
