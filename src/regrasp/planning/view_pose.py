"""Observation pose for the in-hand pose refinement (the paper's V-D).

The canonical pose f_o: the functional grasp frame at ``d = d_min + D`` (0.5 + 0.1 m) along the head
camera's optical axis, its approach vector (+z, pregrasp -> grasp) parallel to the axis and pointing away
from the camera, so the region the functional hand will take faces the sensor. The spin about the axis
is free (it keeps both conditions). Where the supportive arm cannot hold the object there (IK, collision of
arm or object), candidates around f_o are tried in one batch: spins about the optical axis first (distance
0 to f_o), then small tilts of the approach and offsets of the point; the feasible candidate closest to
f_o wins (tilt in degrees plus offset in centimetres, then the smallest spin).
"""

from __future__ import annotations

import math
import time

import numpy as np

from regrasp.errors import UnreachableError
from regrasp.geometry.transforms import check_pose
from regrasp.grasping.grasp import Grasp
from regrasp.planning.feasibility import ObjectSpheres, PlanningWorld
from regrasp.planning.plan import ViewPose
from regrasp.typing import FloatArray

__all__ = ["VIEW_DISTANCE", "plan_view_pose", "view_candidates"]

#: d = d_min + D: the Kinect v2's minimal range plus the paper's offset (m).
VIEW_DISTANCE = 0.5 + 0.1


def _axis_rotation(axis: FloatArray, angle: FloatArray) -> FloatArray:
    """Return (N, 3, 3) rotations by angles (N,) about one unit axis (3,)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def view_candidates(T_world_camera: object, *, distance: float = VIEW_DISTANCE, spins: int = 24,
                    tilts_deg: tuple[float, ...] = (10.0, 20.0), offsets: tuple[float, ...] = (0.05,),
                    ) -> tuple[FloatArray, FloatArray]:
    """Return (poses (N, 4, 4) of the functional grasp frame, distances (N,) to f_o), closest first.

    Distance: tilt (degrees) + offset (centimetres); spins about the optical axis cost 1e-3 per degree
    off the canonical spin (x of the grasp frame along the camera's x), which only breaks ties.
    """
    T_cam = check_pose("T_world_camera", T_world_camera)
    z = T_cam[:3, 2]
    centre = T_cam[:3, 3] + distance * z
    base = T_cam[:3, :3]  # grasp axes = camera axes: approach along the optical axis, away from the camera
    spin = np.radians(np.arange(spins) * 360.0 / spins)
    spin = np.where(spin > np.pi, spin - 2 * np.pi, spin)
    R_spin = _axis_rotation(z, spin) @ base
    poses, cost = [], []
    # Spins only.
    for R, s in zip(R_spin, spin):
        poses.append((R, centre))
        cost.append(1e-3 * abs(math.degrees(s)))
    # Tilts about axes perpendicular to the optical axis, and offsets of the centre along the camera axes.
    tilt_axes = [T_cam[:3, 0], T_cam[:3, 1], -T_cam[:3, 0], -T_cam[:3, 1]]
    for t in tilts_deg:
        for ax in tilt_axes:
            Rt = _axis_rotation(ax, np.array([math.radians(t)]))[0]
            for R, s in zip(R_spin, spin):
                poses.append((Rt @ R, centre))
                cost.append(t + 1e-3 * abs(math.degrees(s)))
    for o in offsets:
        for v in (T_cam[:3, 0], -T_cam[:3, 0], T_cam[:3, 1], -T_cam[:3, 1], z, -z):
            for R, s in zip(R_spin, spin):
                poses.append((R, centre + o * v))
                cost.append(100.0 * o + 1e-3 * abs(math.degrees(s)))
    T = np.tile(np.eye(4), (len(poses), 1, 1))
    for i, (R, p) in enumerate(poses):
        T[i, :3, :3], T[i, :3, 3] = R, p
    order = np.argsort(cost, kind="stable")
    return T[order], np.asarray(cost)[order]


def plan_view_pose(world: PlanningWorld, grasp: Grasp, T_obj_functional: object, spheres: ObjectSpheres, *,
                   rng: np.random.Generator, T_world_camera: object | None = None) -> ViewPose:
    """Return the feasible observation pose closest to f_o for the object held by ``grasp``.

    Args:
        world: the planning world (the camera pose comes from the robot's model when not given).
        grasp: the supportive grasp holding the object (object frame).
        T_obj_functional: (4, 4) the functional grasp (object frame).
        spheres: the object's sphere cover, checked against the world and the arms.
        rng: IK restarts.

    Raises:
        UnreachableError: no candidate is reachable and collision-free.
    """
    t0 = time.perf_counter()
    T_of = check_pose("T_obj_functional", T_obj_functional)
    if T_world_camera is None:
        T_world_camera = world.robot.T_world_camera(world.model_data())
    T_cam = check_pose("T_world_camera", T_world_camera)
    F, dist = view_candidates(T_cam)
    T_obj = F @ np.linalg.inv(T_of)
    Tq = T_obj @ grasp.T_obj_grasp
    sup, fun = world.support_side, world.functional_side
    # Spins first (they keep f_o's conditions exactly); the tilts and offsets only when no spin works.
    n_spin = int(np.count_nonzero(dist < 1.0))
    chosen, q_best, tried = -1, np.zeros(7), 0
    for lo, hi in ((0, n_spin), (n_spin, len(F))):
        if hi <= lo:
            continue
        tried = hi
        ik = world.solve(sup, Tq[lo:hi], rng=rng)
        ok = np.flatnonzero(ik.success)
        if len(ok):
            home = np.repeat(world.home[fun][None], len(ok), axis=0)
            clear = np.minimum(world.arm_clearance(ik.q[ok], home),
                               world.object_clearance(spheres, T_obj[lo:hi][ok], ik.q[ok], home))
            ok = ok[clear >= 0.0]
        if len(ok):
            chosen, q_best = lo + int(ok[0]), ik.q[int(ok[0])]  # candidates come closest first
            break
    if chosen < 0:
        raise UnreachableError("observation pose", expected="a reachable, collision-free pose near f_o",
                               got=f"none of {len(F)} candidates", hint="the object may be too large to hold there")
    i = chosen
    z = T_cam[:3, 2]
    tilt = math.degrees(math.acos(float(np.clip(F[i, :3, 2] @ z, -1.0, 1.0))))
    offset = float(np.linalg.norm(F[i, :3, 3] - (T_cam[:3, 3] + VIEW_DISTANCE * z)))
    x_proj = F[i, :3, 0] - (F[i, :3, 0] @ z) * z
    spin = math.degrees(math.atan2(float(np.cross(T_cam[:3, 0], x_proj) @ z), float(T_cam[:3, 0] @ x_proj)))
    return ViewPose(q_support=q_best, T_world_obj=T_obj[i], T_world_functional=F[i], T_world_camera=T_cam,
                    tilt_deg=tilt, offset_m=offset, spin_deg=spin, n_candidates=tried,
                    seconds=time.perf_counter() - t0)
