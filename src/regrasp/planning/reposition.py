"""Turning an object on the table where no supportive grasp can be handed over: a pick, a turn, a place.

A spray bottle lying with its body toward the functional hand offers the supportive arm only grasps near
its neck, where the functional hand must go: each overlaps the functional hand, and no handover exists
(4 of 90 evaluation trials ended so, "each hand overlapping it" or out of reach). The supportive hand can
still take the bottle by the neck, lift it, turn it about the vertical and set it down again, its body now
toward the supportive arm; the pipeline then plans from a new observation.

A move is a rigid motion M of the table plane (a turn about a vertical line, then a horizontal shift):
the object goes from T to M T, the hand holding it from G to M G, both at the height they have.
:func:`plan_reposition` picks the grasp and the move: among the supportive grasps the arm can take on the
table (the functional hand left out of account), turns ``yaws_deg`` about the object's centre or the
grasp's, each with no shift or one or two ``shift`` toward the supportive shoulder, it keeps the moves that
leave the object over the table and in view (``max_shift``) and turn the functional grasp at least
``min_gain`` farther from the supportive shoulder (the rest of the object then lies nearer it). Their hand
poses at the place and ``lift`` above it are solved in IK batches; the reachable ones are offered to
``accept`` (the pipeline plans the whole regrasp there, on the registered shape) until one is accepted,
first those that take the functional grasp farthest from the supportive shoulder and the object's centre
nearest it (the sum: released, the object turns and slides by a few centimetres, and a placement that only
just allows the regrasp may not after that).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from regrasp.config import option
from regrasp.errors import NoSupportGraspError
from regrasp.geometry.transforms import check_pose
from regrasp.grasping.grasp import Grasp
from regrasp.planning.feasibility import PlanningWorld
from regrasp.planning.handover import filter_initial_grasps
from regrasp.robot.ik import IkConfig
from regrasp.typing import FloatArray, Pose, check_array

__all__ = ["RepositionConfig", "RepositionPlan", "TableTop", "plan_reposition", "planar_move", "planar_move_between"]

#: IK budget of the turned hand pose above the table (as the handover's initial filter's).
PLACE_IK = IkConfig(table_seeds=6, random_seeds=10, iterations_per_seed=30)


@dataclass(frozen=True)
class RepositionConfig:
    """Options of :func:`plan_reposition`."""

    yaws_deg: tuple[float, ...] = option((180.0, 135.0, -135.0, 90.0, -90.0, 60.0, -60.0, 45.0, -45.0),
                                         "Turns (deg) about the vertical that are tried (a hand turned less is "
                                         "reached more often: spray 26 @ +45 only at -60).")
    shift: float = option(0.06, "Each turn is tried also with a shift of this much, and twice this much (m), toward "
                          "the supportive shoulder.")
    lift: float = option(0.12, "Height (m) above the table at which the hand turns the object (the agent's lift).")
    min_gain: float = option(0.05, "A move must take the functional grasp this much farther (m, horizontally) from "
                             "the supportive shoulder.")
    max_grasps: int = option(3, "Grasps (best first, the arm reaching them) whose moves are tried.")
    max_placements: int = option(4, "Placements offered to the planner at most (each a full plan, ~0.5 s).")
    table_margin: float = option(0.05, "The moved object's outline keeps this far (m) inside the table top's edges.")
    max_shift: float = option(0.25, "The moved object's centre goes at most this far (m): it stays where the head "
                              "camera looks.")


class TableTop(NamedTuple):
    """The table's top face as the robot's model has it: centre (3,) world, R (3, 3) its box's axes (columns),
    half (2,) its half extents along the first two."""

    centre: FloatArray
    R: FloatArray
    half: FloatArray

    @classmethod
    def from_robot(cls, robot: Any) -> TableTop:
        """The box geom named by the robot description's ``table_geom`` (a RobotModel), its pose after mj_forward."""
        import mujoco

        data = mujoco.MjData(robot.model)
        mujoco.mj_forward(robot.model, data)
        gid = mujoco.mj_name2id(robot.model, mujoco.mjtObj.mjOBJ_GEOM, robot.description.table_geom)
        return cls(data.geom_xpos[gid].copy(), data.geom_xmat[gid].reshape(3, 3).copy(),
                   robot.model.geom_size[gid][:2].copy())

    def holds(self, points_world: FloatArray, margin: float) -> bool:
        """Whether every point (N, 3) lies over the top, at least ``margin`` (m) inside its edges."""
        local = (np.asarray(points_world, dtype=np.float64) - self.centre) @ self.R
        return bool(np.all(np.abs(local[:, :2]) <= self.half - margin))


@dataclass(frozen=True)
class RepositionPlan:
    """A grasp that lifts the object and the turn that sets it down where a regrasp can be planned.

    Attributes:
        grasp: the supportive grasp (object frame) that lifts the object.
        q_pregrasp, q_grasp: (7,) the supportive arm at the grasp's pregrasp and at the grasp (on the table).
        T_move: (4, 4) the move M (world): a turn about the vertical and a horizontal shift.
        yaw_deg: its turn.
        T_world_obj_place: (4, 4) the object set down after the move, M T_world_obj (as registered).
        q_above: (7,) the supportive arm holding the moved object ``lift`` above its place.
        gain: how much farther (m) the functional grasp lies from the supportive shoulder after the move.
        tried: placements offered to ``accept`` (the last one accepted).
    """

    grasp: Grasp
    q_pregrasp: FloatArray
    q_grasp: FloatArray
    T_move: Pose
    yaw_deg: float
    T_world_obj_place: Pose
    q_above: FloatArray
    gain: float
    tried: int


def planar_move(yaw_deg: float, pivot: object, shift: object = (0.0, 0.0)) -> FloatArray:
    """Return the (4, 4) move M: a turn by ``yaw_deg`` about the vertical through ``pivot`` (3,), then a
    horizontal ``shift`` (2,) (m)."""
    c = check_array("pivot", pivot, (3,))
    d = check_array("shift", shift, (2,))
    a = np.radians(float(yaw_deg))
    M = np.eye(4)
    M[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    M[:3, 3] = c - M[:3, :3] @ c
    M[:2, 3] += d
    return M


def planar_move_between(T_from: object, T_to: object, centre_obj: object) -> FloatArray:
    """Return the planar move M (4, 4) that takes the object's centre ``centre_obj`` (3,, object frame) from pose
    ``T_from`` (4, 4) to above or below its place at ``T_to``, turned by the vertical part of the rotation between
    them (the turn about z nearest to it): for an object held otherwise than planned, the move that sets it down
    where the plan has it, in the table plane."""
    A = check_pose("T_from", T_from)
    B = check_pose("T_to", T_to)
    c = check_array("centre_obj", centre_obj, (3,))
    R = B[:3, :3] @ A[:3, :3].T
    yaw = float(np.degrees(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])))
    c_from, c_to = A[:3, :3] @ c + A[:3, 3], B[:3, :3] @ c + B[:3, 3]
    return planar_move(yaw, c_from, (c_to - c_from)[:2])


def plan_reposition(world: PlanningWorld, T_world_obj: object, T_obj_functional: object, grasps: list[Grasp],
                    points_obj: object, table: TableTop, *, accept: Callable[[Pose], bool], rng: np.random.Generator,
                    config: RepositionConfig | None = None) -> RepositionPlan:
    """Return the first accepted (grasp, move) placement, see the module docstring.

    Args:
        world: the planning world (the supportive arm's IK and collision checks).
        T_world_obj: (4, 4) the object on the table.
        T_obj_functional: (4, 4) the functional grasp (object frame).
        grasps: supportive grasp candidates (object frame), best first.
        points_obj: (N, 3) the object's surface or vertices (object frame): their mean is its centre, and all
            must stay over the table.
        table: the table top.
        accept: called with a turned object pose (4, 4); True where the regrasp can be planned there.
        rng: IK restarts.

    Raises:
        NoSupportGraspError: no grasp the arm can take, no move that turns the functional grasp away from the
            supportive shoulder, on the table and in view, with the hand reachable at its place and above, or none
            accepted (the counts say which).
    """
    cfg = config or RepositionConfig()
    T_obj = check_pose("T_world_obj", T_world_obj)
    T_obj_f = check_pose("T_obj_functional", T_obj_functional)
    pts = check_array("points_obj", points_obj, ("N", 3))
    c_obj = pts.mean(axis=0)
    init = filter_initial_grasps(world, T_obj, grasps[: max(1, cfg.max_grasps * 4)], rng=rng) if grasps else None
    if init is None or not len(init.indices):
        raise NoSupportGraspError("a grasp to turn the object with", expected="one the supportive arm can take",
                                  got=f"none of {len(grasps)} ({init.reasons if init is not None else 'no grasps'})")
    shoulder = world.support_shoulder
    centre0 = T_obj[:3, :3] @ c_obj + T_obj[:3, 3]
    p_f0 = (T_obj @ T_obj_f)[:3, 3]
    d_f0 = float(np.linalg.norm((p_f0 - shoulder)[:2]))
    d_c0 = float(np.linalg.norm((centre0 - shoulder)[:2]))
    toward = (shoulder - centre0)[:2] / max(float(np.linalg.norm((shoulder - centre0)[:2])), 1e-9)
    offers: list[tuple[float, float, int, float, FloatArray]] = []
    moves = {"not turned away": 0, "too far": 0, "off the table": 0}
    for k, gi in enumerate(init.indices[: cfg.max_grasps]):
        T_grasp = T_obj @ grasps[int(gi)].T_obj_grasp
        for yaw in cfg.yaws_deg:
            for pivot in (centre0, T_grasp[:3, 3]):
                for step in (0.0, cfg.shift, 2.0 * cfg.shift):
                    M = planar_move(yaw, pivot, step * toward)
                    T_place = M @ T_obj
                    gain = float(np.linalg.norm(((M @ T_obj @ T_obj_f)[:3, 3] - shoulder)[:2])) - d_f0
                    nearer = d_c0 - float(np.linalg.norm((M[:3, :3] @ centre0 + M[:3, 3] - shoulder)[:2]))
                    if gain < cfg.min_gain:
                        moves["not turned away"] += 1
                    elif float(np.linalg.norm((M[:3, :3] @ centre0 + M[:3, 3] - centre0)[:2])) > cfg.max_shift:
                        moves["too far"] += 1
                    elif not table.holds(pts @ T_place[:3, :3].T + T_place[:3, 3], cfg.table_margin):
                        moves["off the table"] += 1
                    else:
                        offers.append((gain + nearer, gain, k, float(yaw), M))
    if not offers:
        raise NoSupportGraspError("a move of the object", expected=f"one turning its functional grasp >= "
                                  f"{cfg.min_gain} m away from the supportive shoulder, on the table and in view",
                                  got=f"none of the moves about {min(len(init.indices), cfg.max_grasps)} grasps "
                                  f"({moves})")
    offers.sort(key=lambda o: -o[0])
    # The hand where it sets the object down (the grasp, moved) and above it: the descent between them must be
    # reachable in full (released higher, a bottle held by its neck fell and turned over).
    T_down = np.stack([o[4] @ T_obj @ grasps[int(init.indices[o[2]])].T_obj_grasp for o in offers])
    T_above = T_down.copy()
    T_above[:, 2, 3] += cfg.lift
    ik = world.solve(world.support_side, T_above, rng=rng, seeds=init.q_grasp[[o[2] for o in offers]],
                     config=PLACE_IK)
    reach = ik.success.copy()
    if np.any(reach):
        down = world.solve(world.support_side, T_down[reach], rng=rng, seeds=ik.q[reach], config=PLACE_IK)
        reach[reach] = down.success
    tried = 0
    for (_, gain, k, yaw, M), ok, q_above in zip(offers, reach, ik.q):
        if not ok:
            continue
        if tried >= cfg.max_placements:
            break
        tried += 1
        T_place = M @ T_obj
        if accept(T_place):
            gi = int(init.indices[k])
            return RepositionPlan(grasps[gi], init.q_pregrasp[k].copy(), init.q_grasp[k].copy(),
                                  np.asarray(M, dtype=np.float64), yaw, T_place, np.asarray(q_above, dtype=np.float64),
                                  gain, tried)
    raise NoSupportGraspError("a move of the object", expected="a placement where the regrasp can be planned",
                              got=f"{len(offers)} moves turning it away (others: {moves}), {int(reach.sum())} with the "
                              f"hand reachable above the place and at it, {tried} planned, none accepted")
