"""Observation pose for the in-hand pose refinement (the paper's V-D).

The canonical pose f_o: the functional grasp frame at ``d = d_min + D`` (0.5 + 0.1 m) along the head
camera's optical axis, its approach vector (+z, pregrasp -> grasp) parallel to the axis and pointing away
from the camera, so the region the functional hand will take faces the sensor. The spin about the axis
is free (it keeps both conditions). Where the supportive arm cannot hold the object there (IK, collision of
arm or object), candidates around f_o are tried in four tiers (tiers 1-2 in one IK batch, then 3-4), the first feasible
candidate of the first tier with one winning:

1. spins about the optical axis, approach away from the camera (the brief's f_o);
2. spins with the approach *toward* the camera: still parallel to the optical axis, as the paper words
   it, and the pose a supportive gripper that took the object from above can usually reach, since its
   approach is then roughly opposite the functional one (this protocol's scenes); the camera then sees
   the functional side (trigger, handle) rather than the palm side;
3. and 4. tilts of the approach (10 to 45 degrees) and offsets of the point (5, 10 cm), away, then toward.

Each at f_o's distance, then 10, 20 and 30 cm farther, every part of the object beyond the camera's
minimal range; then tilts of 60 to 90 degrees (the approach across the optical axis: a large can seen
from the side rather than with its body in front of the sensor); last, f_o without the range rule.

Within a tier, candidates are ordered by tilt (degrees) plus offset (centimetres), then the smallest spin.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from regrasp.errors import UnreachableError
from regrasp.geometry.transforms import check_pose
from regrasp.grasping.grasp import Grasp
from regrasp.planning.feasibility import ObjectSpheres, PlanningWorld
from regrasp.planning.plan import ViewPose
from regrasp.robot.ik import IkConfig
from regrasp.typing import FloatArray

__all__ = ["MIN_RANGE", "VIEW_DISTANCE", "VIEW_IK", "WristReach", "plan_view_pose", "view_candidates", "wrist_reach"]

#: d = d_min + D: the Kinect v2's minimal range plus the paper's offset (m).
VIEW_DISTANCE = 0.5 + 0.1
#: The camera's closest valid reading (m, along the optical axis): the object's parts (its sphere centres)
#: must lie beyond it by a margin, else their depth is dropped (a mug held at d = 0.6 m had depth on 46 of
#: its 1531 pixels).
MIN_RANGE = 0.5
RANGE_MARGIN = 0.03
#: IK budget per candidate: most candidates are out of reach, and the first feasible one in order wins, so
#: a failure should cost little (SEARCH_IK's restarts tripled the time of a watering can's view pose);
#: the nearest seed-table poses find the reachable ones.
VIEW_IK = IkConfig(table_seeds=2, random_seeds=0, iterations_per_seed=12)


def _axis_rotation(axis: FloatArray, angle: FloatArray) -> FloatArray:
    """Return (N, 3, 3) rotations by angles (N,) about one unit axis (3,)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


#: Tilts of the approach from the optical axis tried around f_o (degrees).
_TILTS = (10.0, 20.0, 30.0, 45.0)


def view_candidates(T_world_camera: object, *, toward_camera: bool = False, distance: float = VIEW_DISTANCE,
                    spins: int = 24,
                    tilts_deg: tuple[float, ...] = _TILTS, offsets: tuple[float, ...] = (0.05, 0.1),
                    ) -> tuple[FloatArray, FloatArray]:
    """Return (poses (N, 4, 4) of the functional grasp frame, distances (N,) to f_o), closest first.

    Distance: tilt (degrees) + offset (centimetres); spins about the optical axis cost 1e-3 per degree
    off the canonical spin (x of the grasp frame along the camera's x), which only breaks ties.
    ``toward_camera`` turns the approach round (a half turn about the camera's x axis).
    """
    T_cam = check_pose("T_world_camera", T_world_camera)
    z = T_cam[:3, 2]
    centre = T_cam[:3, 3] + distance * z
    # grasp axes = camera axes: approach along the optical axis, away from the camera (or toward it)
    base = T_cam[:3, :3] @ (np.diag([1.0, -1.0, -1.0]) if toward_camera else np.eye(3))
    spin = np.radians(np.arange(spins) * 360.0 / spins)
    spin = np.where(spin > np.pi, spin - 2 * np.pi, spin)
    R_spin = _axis_rotation(z, spin) @ base  # (S, 3, 3)
    spin_cost = 1e-3 * np.abs(np.degrees(spin))
    # In this order: spins only; tilts about axes perpendicular to the optical axis (each tilt, each axis, each
    # spin); offsets of the centre along the camera axes (each offset, each direction, each spin).
    tilt_axes = [T_cam[:3, 0], T_cam[:3, 1], -T_cam[:3, 0], -T_cam[:3, 1]]
    R_tilt = np.array([_axis_rotation(ax, np.array([math.radians(t)]))[0] for t in tilts_deg for ax in tilt_axes])
    R_tilt = R_tilt.reshape(-1, 3, 3)
    directions = (T_cam[:3, 0], -T_cam[:3, 0], T_cam[:3, 1], -T_cam[:3, 1], z, -z)
    moves = np.array([o * v for o in offsets for v in directions]).reshape(-1, 3)
    n_s, n_t, n_o = len(spin), len(R_tilt), len(moves)
    R = np.concatenate([R_spin, (R_tilt[:, None] @ R_spin[None]).reshape(-1, 3, 3),
                        np.broadcast_to(R_spin, (n_o, n_s, 3, 3)).reshape(-1, 3, 3)])
    p = np.concatenate([np.broadcast_to(centre, (n_s + n_t * n_s, 3)), (centre + moves)[:, None].repeat(n_s, axis=1)
                        .reshape(-1, 3)])
    tilt_cost = np.repeat([t for t in tilts_deg for _ in tilt_axes], n_s)
    offset_cost = np.repeat([100.0 * o for o in offsets for _ in range(6)], n_s)
    cost = np.concatenate([spin_cost, tilt_cost + np.tile(spin_cost, n_t), offset_cost + np.tile(spin_cost, n_o)])
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, p
    order = np.argsort(cost, kind="stable")
    return T[order], np.asarray(cost)[order]


class WristReach(NamedTuple):
    """A ball that holds the last joint's anchor (the wrist) of every configuration of an arm.

    ``offset``: (3,) that anchor in the grasp frame (a revolute joint's anchor lies on its axis, so it stays put
    in the frames after it); ``centre``: (3,) the first joint's anchor in the world; ``radius``: the sum of the
    distances between successive anchors. A grasp pose T whose wrist ``T[:3, :3] @ offset + T[:3, 3]`` lies
    farther than ``radius`` from ``centre`` has no IK solution.
    """

    centre: FloatArray
    radius: float
    offset: FloatArray

    def holds(self, T_world_grasp: FloatArray, margin: float = 0.0) -> np.ndarray:
        """(N,) whether each of the grasp poses (N, 4, 4) has its wrist within ``radius + margin`` of ``centre``."""
        wrist = np.einsum("nij,j->ni", T_world_grasp[:, :3, :3], self.offset) + T_world_grasp[:, :3, 3]
        return np.asarray(np.linalg.norm(wrist - self.centre, axis=1) <= self.radius + margin)


def wrist_reach(world: PlanningWorld, side: str) -> WristReach:
    """Return the :class:`WristReach` of arm ``side``: the grasp pose's orientation decides where the wrist is.

    Each joint anchor keeps its distance from the one before it (hinge joints), and the first stays put, so the
    last lies within the sum of those distances from the first. Tighter than a ball around the grasp position
    by the hand's length in every direction but the arm's: of 8769 view-pose candidates of 12 watering-can
    scenes that passed that ball, 1535 pass this test, and all 889 with an IK solution among them.
    """
    kin = world.kinematics[side]
    if not np.all(kin.revolute):
        return WristReach(np.zeros(3), np.inf, np.zeros(3))  # a slide joint's travel is not in the bound
    q0 = world.home[side][None]
    anchors = kin.chain(q0).joint_pos[0]  # (n, 3), base frame
    T_tip = kin.forward(q0)[0]
    offset = T_tip[:3, :3].T @ (anchors[-1] - T_tip[:3, 3])
    radius = float(np.linalg.norm(np.diff(anchors, axis=0), axis=1).sum())
    centre = kin.T_world_base[:3, :3] @ anchors[0] + kin.T_world_base[:3, 3]
    return WristReach(centre, radius, np.asarray(offset, dtype=np.float64))


#: Margin (m) over :class:`WristReach`'s radius before a candidate is skipped unsolved (the IK's position
#: tolerance is far smaller).
_REACH_MARGIN = 0.01


def plan_view_pose(world: PlanningWorld, grasp: Grasp, T_obj_functional: object, spheres: ObjectSpheres, *,
                   rng: np.random.Generator, T_world_camera: object | None = None, chunk: int = 768,
                   ik_config: IkConfig = VIEW_IK, spins: int = 12) -> ViewPose:
    """Return the feasible observation pose closest to f_o for the object held by ``grasp``.

    Args:
        world: the planning world (the camera pose comes from the robot's model when not given).
        grasp: the supportive grasp holding the object (object frame).
        T_obj_functional: (4, 4) the functional grasp (object frame).
        spheres: the object's sphere cover, checked against the world and the arms.
        rng: IK restarts.
        chunk: candidates solved per IK batch, in order, until one is feasible (the result does not depend
            on it, the time does: 96 -> 768 took the median over 90 scenes from 0.155 to 0.103 s for cans and
            from 0.082 to 0.049 s for mugs, the same pose in every scene; small batches cost their call overhead).
        ik_config: the IK budget per candidate.
        spins: spins about the optical axis per tilt and offset (every 30 degrees: the free spin is only
            a tie-breaker of f_o, and 24 doubled the candidates for the same tilts).

    Raises:
        UnreachableError: no candidate is reachable and collision-free.
    """
    t0 = time.perf_counter()
    T_of = check_pose("T_obj_functional", T_obj_functional)
    if T_world_camera is None:
        T_world_camera = world.robot.T_world_camera(world.model_data())
    T_cam = check_pose("T_world_camera", T_world_camera)
    sup, fun = world.support_side, world.functional_side
    # Nearer parts of the object than the sensor's minimal range have no depth: candidates that put any
    # part there are skipped, and when none is left at f_o's distance the search moves f_o farther away.
    chosen_F = np.eye(4)
    chosen_obj = np.eye(4)
    q_best = np.zeros(7)
    toward_chosen, tried, found = False, 0, False
    distance = VIEW_DISTANCE
    # Tiers of distance with the range rule; then steeper tilts of the approach (up to across the optical
    # axis) with it; last, f_o itself without it. A large can often has no pose near f_o whose every part
    # is in range: held at f_o unranged, 80-90% of its sphere centres lay nearer than the range and 199 of
    # its 17053 pixels had depth, too few for the in-hand refinement; seen from the side it is in view.
    steep = (60.0, 75.0, 90.0)
    # Candidates whose supportive grasp puts the wrist beyond the arm's reach fail the IK: they are not solved
    # (nor do they draw IK restarts from ``rng``).
    reach = wrist_reach(world, sup)
    for extra, ranged, tilts in ((0.0, True, _TILTS), (0.1, True, _TILTS), (0.2, True, _TILTS), (0.3, True, _TILTS),
                                 (0.0, True, steep), (0.1, True, steep), (0.0, False, _TILTS)):
        distance = VIEW_DISTANCE + extra
        tiers: list[tuple[bool, FloatArray, np.ndarray]] = []
        for toward in (False, True):
            F, dist = view_candidates(T_cam, toward_camera=toward, distance=distance, spins=spins, tilts_deg=tilts)
            tiers.append((toward, F, dist < 1.0))
        # One IK batch per pair of tiers (spins away + spins toward, then tilts/offsets away + toward): small
        # batches cost about their per-call overhead, so the pair costs what one tier would.
        for spins_only in (True, False):
            batch: list[tuple[bool, FloatArray]] = []
            for toward, F, is_spin in tiers:
                sel = np.flatnonzero(is_spin if spins_only else ~is_spin)
                batch.extend((toward, F[i]) for i in sel)
            if not batch:
                continue
            Fs = np.stack([f for _, f in batch])
            T_obj = Fs @ np.linalg.inv(T_of)
            tried += len(batch)
            anchors = spheres.centers if spheres.anchors is None else spheres.anchors
            centres = np.einsum("bij,kj->bki", T_obj[:, :3, :3], anchors) + T_obj[:, None, :3, 3]
            # Every anchor (the hull's surface clusters' centres) beyond the range (the object's near side may lie
            # closer: a large can's near side may go blind, as long as most of it and its handle stay in view).
            depth = (centres - T_cam[:3, 3]) @ T_cam[:3, 2]
            seen = depth.min(axis=1) >= MIN_RANGE + RANGE_MARGIN if ranged else np.ones(len(depth), dtype=bool)
            seen &= reach.holds(T_obj @ grasp.T_obj_grasp, _REACH_MARGIN)
            if not np.any(seen):
                continue
            Fs, T_obj, batch = Fs[seen], T_obj[seen], [b for b, k in zip(batch, seen) if k]
            # In batch order (away before toward, each closest first), a chunk at a time: the first feasible
            # candidate of the first chunk holding one is the one checking all of them would pick.
            for c0 in range(0, len(batch), chunk):
                ik = world.solve(sup, T_obj[c0: c0 + chunk] @ grasp.T_obj_grasp, rng=rng, config=ik_config)
                ok = np.flatnonzero(ik.success)
                if len(ok):
                    home = np.repeat(world.home[fun][None], len(ok), axis=0)
                    clear = np.minimum(world.arm_clearance(ik.q[ok], home, floor=0.0),  # verdicts only
                                       world.object_clearance(spheres, T_obj[c0 + ok], ik.q[ok], home, floor=0.0))
                    ok = ok[clear >= 0.0]
                if len(ok):
                    j = c0 + int(ok[0])
                    chosen_F, chosen_obj, q_best, toward_chosen, found = (Fs[j], T_obj[j], ik.q[int(ok[0])],
                                                                          batch[j][0], True)
                    break
            if found:
                break
        if found:
            break
    if not found:
        raise UnreachableError("observation pose", expected="a reachable, collision-free pose near f_o",
                               got=f"none of {tried} candidates", hint="the object may be too large to hold there")
    z = T_cam[:3, 2]
    axis = -z if toward_chosen else z
    tilt = math.degrees(math.acos(float(np.clip(chosen_F[:3, 2] @ axis, -1.0, 1.0))))
    offset = float(np.linalg.norm(chosen_F[:3, 3] - (T_cam[:3, 3] + distance * z)))
    x_proj = chosen_F[:3, 0] - (chosen_F[:3, 0] @ z) * z
    spin = math.degrees(math.atan2(float(np.cross(T_cam[:3, 0], x_proj) @ z), float(T_cam[:3, 0] @ x_proj)))
    return ViewPose(q_support=q_best, T_world_obj=chosen_obj, T_world_functional=chosen_F, T_world_camera=T_cam,
                    tilt_deg=tilt, offset_m=offset, spin_deg=spin, approach_toward_camera=toward_chosen,
                    n_candidates=tried,
                    seconds=time.perf_counter() - t0)
