"""The scene protocol of the regrasp experiments (the paper's VI): an object lying on its side on the table.

Placement: the object's standing axis (object +z) lies horizontal, pointing along world
``(-sin yaw, cos yaw, 0)`` (yaw 0: along world +y, across the robot's front; +-45 degrees turns it
toward or away from the torso); its centre a few centimetres from a nominal point in front of the robot;
its lowest mesh point on the table top.

The roll about the standing axis is what makes a regrasp necessary. It is chosen so that the functional
grasp's approach vector (palm -> object, ``T_obj_functional[:, 2]``, perpendicular to the standing axis
for the project's categories) points straight *up*, plus a few degrees of random roll: the functional
hand's palm would then have to lie between the object and the table (its pregrasp 0.1 m below the
grasp, i.e. inside the table), so the direct functional grasp fails on collision with the table for every
yaw. A spray bottle lies on the back of its grip with trigger and nozzle up; a watering can or a mug on
its handle. :func:`direct_functional_feasible` states the verdict with its reason.

:func:`body_grasps` gives simple supportive grasps for this placement (antipodal across the body,
approaching from above), for tests and as a stand-in where no sampler is available.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import trimesh

from regrasp.errors import ConfigError, InvalidPoseError
from regrasp.geometry.transforms import check_pose
from regrasp.grasping.grasp import Grasp
from regrasp.planning.feasibility import SEARCH_IK, PlanningWorld
from regrasp.robot.mjcf_builder import TABLE_FRONT_X, TABLE_HEIGHT
from regrasp.typing import FloatArray, Pose

__all__ = ["SCENE_YAWS_DEG", "DirectCheck", "Scene", "direct_functional_feasible", "body_grasps", "make_scene"]

#: The protocol's yaws (degrees).
SCENE_YAWS_DEG = (-45.0, 0.0, 45.0)
#: Nominal object centre on the table: 0.16 m behind the front edge, a little toward the supportive (left)
#: arm. Nearer the torso and the shoulder (0.12 m, y 0.10) a lying watering can's spout pointed at the
#: shoulder more often, and the supportive hand cannot take a spout along its axis.
NOMINAL_XY = (TABLE_FRONT_X + 0.16, 0.04)


@dataclass(frozen=True, eq=False)
class Scene:
    """An object lying on the table.

    Attributes:
        mesh: the object's mesh (object frame).
        T_obj_functional: (4, 4) the functional grasp in the object frame.
        T_world_obj: (4, 4) the object's pose on the table.
        yaw_deg, roll_deg: the placement's yaw and its roll about the standing axis away from "approach up".
        name: a label (instance id).
    """

    mesh: trimesh.Trimesh
    T_obj_functional: Pose
    T_world_obj: Pose
    yaw_deg: float
    roll_deg: float = 0.0
    name: str = ""

    @property
    def T_world_functional(self) -> Pose:
        """The functional grasp at the object's initial pose (4, 4)."""
        return self.T_world_obj @ self.T_obj_functional


def _lying_rotation(T_obj_functional: Pose, yaw: float, roll: float) -> FloatArray:
    """Return R_world_obj: object z along the yaw direction, the functional approach up, rolled by ``roll``."""
    e1 = np.array([0.0, 0.0, 1.0])
    a = T_obj_functional[:3, 2] - T_obj_functional[2, 2] * e1
    if np.linalg.norm(a) < 1e-6:
        raise InvalidPoseError("functional grasp", expected="an approach not along the object's standing axis",
                               got=f"approach {T_obj_functional[:3, 2]}")
    e2 = a / np.linalg.norm(a)
    e3 = np.cross(e1, e2)
    d = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    world = np.stack([d, up, np.cross(d, up)], axis=1)
    R = world @ np.stack([e1, e2, e3], axis=1).T
    # Roll about the (world) lying direction.
    c, s = math.cos(roll), math.sin(roll)
    K = np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    R_roll = np.eye(3) + s * K + (1.0 - c) * K @ K
    return R_roll @ R


def make_scene(mesh: trimesh.Trimesh, T_obj_functional: object, yaw_deg: float, rng: np.random.Generator, *,
               placement_jitter: float = 0.03, roll_jitter_deg: float = 10.0, name: str = "") -> Scene:
    """Return the protocol's scene: the object on its side at ``yaw_deg``, randomly shifted and rolled.

    Args:
        mesh: the object's mesh (object frame).
        T_obj_functional: (4, 4) its functional grasp.
        yaw_deg: the placement's yaw (the protocol uses -45, 0, 45).
        rng: draws the shift (uniform within +-placement_jitter in x and y) and the roll
            (uniform within +-roll_jitter_deg).

    Raises:
        InvalidPoseError: the functional grasp is not a rigid pose, or approaches along the standing axis.
        ConfigError: negative jitters or a non-finite yaw.
    """
    T_f = check_pose("T_obj_functional", T_obj_functional)
    if not (math.isfinite(yaw_deg) and placement_jitter >= 0 and roll_jitter_deg >= 0):
        raise ConfigError("scene placement", expected="a finite yaw and jitters >= 0",
                          got=f"yaw {yaw_deg}, jitters {placement_jitter}, {roll_jitter_deg}")
    roll_deg = float(rng.uniform(-roll_jitter_deg, roll_jitter_deg))
    R = _lying_rotation(T_f, math.radians(yaw_deg), math.radians(roll_deg))
    centre_obj = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    verts = mesh.vertices @ R.T
    shift = rng.uniform(-placement_jitter, placement_jitter, size=2)
    T = np.eye(4)
    T[:3, :3] = R
    xy = np.asarray(NOMINAL_XY) + shift - (R @ centre_obj)[:2]
    T[:3, 3] = [xy[0], xy[1], TABLE_HEIGHT - verts[:, 2].min()]
    return Scene(mesh, T_f, T, float(yaw_deg), roll_deg, name)


class DirectCheck(NamedTuple):
    """Verdict on the direct functional grasp: feasible, and why not (empty when feasible)."""

    feasible: bool
    reason: str


def direct_functional_feasible(scene: Scene, world: PlanningWorld, *, rng: np.random.Generator) -> DirectCheck:
    """Return whether the functional arm can take the functional grasp directly, at the initial pose.

    Both the grasp and its pregrasp (the grasp moved back by the arm's pregrasp offset) need an IK
    solution, and the functional arm there must be clear of the table, the torso and the supportive arm
    (at home). Contact between the hand and the object is the grasp's and is not checked.
    """
    side = world.functional_side
    T_grasp = scene.T_world_functional
    T_pre = T_grasp.copy()
    T_pre[:3, 3] -= world.pregrasp_offset[side] * T_grasp[:3, 2]
    ik = world.solve(side, np.stack([T_grasp, T_pre]), rng=rng, config=SEARCH_IK)
    if not ik.success[0]:
        return DirectCheck(False, f"functional grasp out of reach (IK error {ik.pos_err[0] * 1000:.0f} mm)")
    if not ik.success[1]:
        # The grasp's own solution seeds the pregrasp: a pregrasp is a short move away from the grasp.
        ik2 = world.solve(side, T_pre[None], rng=rng, seeds=ik.q[:1], config=SEARCH_IK)
        if not ik2.success[0]:
            return DirectCheck(False, f"functional pregrasp out of reach (IK error {ik2.pos_err[0] * 1000:.0f} mm)")
        ik = ik._replace(q=np.stack([ik.q[0], ik2.q[0]]))
    home = np.repeat(world.home[world.support_side][None], 2, axis=0)
    clearance = world.arm_clearance(home, ik.q)
    for i, what in enumerate(("grasp", "pregrasp")):
        if clearance[i] < 0.0:
            return DirectCheck(False, f"functional arm collides at the {what} "
                                      f"(penetration {-clearance[i] * 1000:.0f} mm, table or robot)")
    return DirectCheck(True, "")


def body_grasps(scene: Scene, *, max_width: float, stations: int = 8,
                tilts_deg: tuple[float, ...] = (-60.0, -30.0, 0.0, 30.0, 60.0),
                along_deg: tuple[float, ...] = (-40.0, 0.0, 40.0), palm_to_centre: float = 0.04,
                min_width: float = 0.01) -> list[Grasp]:
    """Return antipodal grasps across the lying object's body, approaching from above (object frame).

    At stations along the standing axis (10 % to 90 % of its extent) the approach directions are tilted
    from straight down across the axis by ``tilts_deg`` and along it by ``along_deg`` (a humanoid's
    gripper reaches a table object far better from above-beside than from straight above); the closing
    line, perpendicular to the approach and the axis, crosses the axis there; its outermost mesh hits are
    the contacts. The grasp centre is moved back along the
    approach until the palm (``palm_to_centre`` behind the centre) clears the body's top. Grasps wider than
    ``max_width`` or thinner than ``min_width`` are left out; each comes with its 180-degree turn.
    Quality: the contact normals' alignment with the closing line (1 = antipodal).
    """
    mesh, T = scene.mesh, scene.T_world_obj
    R = T[:3, :3]
    d = R[:, 2]  # standing axis in the world (horizontal)
    down = np.array([0.0, 0.0, -1.0])
    side = np.cross(d, down)
    side /= np.linalg.norm(side)
    world_mesh = mesh.copy()
    world_mesh.apply_transform(T)
    span = float(np.max(world_mesh.extents)) + 0.1
    lo_z, hi_z = mesh.vertices[:, 2].min(), mesh.vertices[:, 2].max()
    grasps: list[Grasp] = []
    for s in np.linspace(0.1, 0.9, stations):
        # The cross-section's centre at this station: the middle of its vertical and horizontal extents.
        p = T[:3, 3] + (lo_z + s * (hi_z - lo_z)) * d
        ends = []
        for u in (down, side):
            starts = np.array([p - span * u, p + span * u])
            locs, rays, _ = world_mesh.ray.intersects_location(starts, np.array([u, -u]))
            if not (np.any(rays == 0) and np.any(rays == 1)):
                break
            a = locs[rays == 0][np.argmin((locs[rays == 0] - starts[0]) @ u)]
            b = locs[rays == 1][np.argmin((starts[1] - locs[rays == 1]) @ u)]
            ends.append((a, b))
        if len(ends) < 2:
            continue
        axis_pt = 0.5 * (ends[0][0] + ends[0][1])
        axis_pt = axis_pt + ((0.5 * (ends[1][0] + ends[1][1]) - axis_pt) @ side) * side
        for tilt, along in ((t, b) for t in np.radians(tilts_deg) for b in np.radians(along_deg)):
            approach = math.cos(tilt) * down + math.sin(tilt) * side + math.tan(along) * d
            approach /= np.linalg.norm(approach)
            close = np.cross(approach, d)
            close /= np.linalg.norm(close)
            top = world_mesh.ray.intersects_location([axis_pt - span * approach], [approach])[0]
            if not len(top):
                continue
            reach_top = float(np.max((axis_pt - top) @ approach))  # axis to the outermost top surface
            centre = axis_pt - max(0.0, reach_top - palm_to_centre) * approach
            starts = np.array([centre - span * close, centre + span * close])
            locs, rays, tris = world_mesh.ray.intersects_location(starts, np.array([close, -close]))
            if not (np.any(rays == 0) and np.any(rays == 1)):
                continue
            i0 = np.argmin((locs[rays == 0] - starts[0]) @ close)
            i1 = np.argmin((starts[1] - locs[rays == 1]) @ close)
            a, b = locs[rays == 0][i0], locs[rays == 1][i1]
            width = float(np.linalg.norm(b - a))
            if not (min_width <= width <= max_width):
                continue
            n_a = world_mesh.face_normals[tris[rays == 0][i0]]
            n_b = world_mesh.face_normals[tris[rays == 1][i1]]
            quality = float(max(0.0, -n_a @ close) * max(0.0, n_b @ close))
            T_world_grasp = np.eye(4)
            T_world_grasp[:3, :3] = np.stack([close, np.cross(approach, close), approach], axis=1)
            T_world_grasp[:3, 3] = 0.5 * (a + b)
            contacts = (np.stack([a, b]) - T[:3, 3]) @ R
            g = Grasp(np.linalg.inv(T) @ T_world_grasp, width, quality, contacts,
                      {"station": float(s), "tilt_deg": float(math.degrees(tilt)),
                       "along_deg": float(math.degrees(along))})
            grasps.extend([g, g.turned()])
    grasps.sort(key=lambda g: -g.quality)
    return grasps
