"""The autonomous functional regrasp (paper Fig. 3 and VI), run against any :class:`RobotInterface`.

:meth:`RegraspAgent.regrasp` observes the object, perceives and registers it, plans (supportive grasp,
handover, observation pose), and executes: supportive pregrasp, grasp, close, lift; observation pose,
in-hand correction and the handover re-solved; both arms to the handover; functional pregrasp, grasp,
close; supportive hand open and back home. :meth:`RegraspAgent.use` then uses the object: the index
finger pulls the trigger, or the hand tilts the can to pour.

Every motion is collision-checked before it is executed (:mod:`regrasp.planning.motion`): free moves
by :func:`plan_motion` (straight, else RRT-Connect), the short straight approach, lift and retreat
segments by :func:`check_path` with the hand-object contact they are meant to make allowed.

Recovery beyond the paper, bounded and recorded in ``retry_log``: a supportive grasp that did not take
the object (the fingers closed on nothing) is undone and the object observed and planned again with
that grasp excluded; when no handover is feasible for the measured in-hand pose, the object is put back
on the table and everything is planned again from a new observation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from regrasp.config import option
from regrasp.episode.interface import RobotInterface
from regrasp.episode.pipeline import InHandCorrection, InitialPlan, Perceived, RegraspPipeline, StageTimer
from regrasp.errors import (
    ConfigError,
    ExecutionError,
    NoDetectionError,
    NoFeasibleHandoverError,
    NoPathError,
    NoSupportGraspError,
    PerceptionError,
    RegistrationError,
    RegraspError,
    TooFewPointsError,
    UnreachableError,
)
from regrasp.geometry.transforms import invert
from regrasp.grasping.grasp import Grasp
from regrasp.grasping.support import SAMPLING
from regrasp.perception.frame import RGBDFrame
from regrasp.planning.feasibility import WorldConfig
from regrasp.planning.motion import (
    HeldObject,
    MotionConfig,
    MotionPlan,
    PathCheck,
    check_path,
    plan_motion,
)
from regrasp.planning.reposition import RepositionPlan, planar_move_between
from regrasp.typing import FloatArray, Pose

__all__ = ["AgentConfig", "AgentFailure", "AgentRun", "RegraspAgent"]


@dataclass(frozen=True)
class AgentConfig:
    """Options of the executed sequence."""

    support_retries: int = option(2, "Supportive grasps tried again (next candidate) when one did not take the object.")
    replans: int = option(2, "Times the object is put down and everything replanned when no handover is feasible "
                          "after the in-hand correction. 2 against 1, every trial of the can and mug evaluations "
                          "that ran out of them replayed (the others run identically): cans 2 of 8 and mugs 2 of 14 "
                          "succeed, none lost.")
    repositions: int = option(
        1, "Times the object is moved on the table where no supportive grasp can be handed over (the reachable ones "
        "overlap the functional hand: a spray bottle's body lying toward it): the supportive hand takes it by a "
        "reachable grasp, turns it about the vertical and sets it down where the regrasp can be planned "
        "(regrasp.planning.reposition), and everything is observed and planned again (0: never; only for the "
        "categories in regrasp.episode.agent.REPOSITION_CATEGORIES).")
    lift_height: float = option(0.12, "Lift of the supportive hand after grasping (m, straight up).")
    retreat: float = option(0.10, "Retreat of a hand along its approach axis after releasing (m).")
    stow_clearance: float = option(0.005, "Where the supportive arm cannot back away in full after its release, the "
                                   "functional hand draws the object out until the supportive hand's part-closed "
                                   "planning posture keeps this gap (m) to it.")
    preshape_margin: float = option(0.035, "The supportive hand opens this much wider than a grasp that carries no "
                                    "preshape width of its own (m); the sampler's grasps carry the pipeline's.")
    support_open: bool = option(
        True, "The supportive hand opens fully before its approach, not to the grasp's preshape width: preshaped, the "
        "fingers reach 8 cm past the grasp plane 2-3 cm outside a narrow body, and their tips landed on it and held "
        "the hand 3-6 cm short of the grasp (9 of 90 spray-bottle grasps closed on nothing; opened fully, 7 of those "
        "9 trials held the bottle). Off: the grasp's preshape width.")
    support_stage: float = option(
        0.08, "The supportive hand travels part closed to a point this much further back on its approach line than "
        "the pregrasp, opens there and comes in straight (m; 0: it opens first and moves to the pregrasp directly, "
        "where the open fingers knocked lying spray bottles aside).")
    empty_closure: float = option(0.85, "A supportive hand closed less than this fraction of its closed-on-nothing "
                                  "posture holds the object.")
    empty_view_check: bool = option(
        True, "A supportive hand closed further than empty_closure may hold a thin part (a can's handle or spout: of "
        "15 such closures on cans, 10 had lifted it): it goes to the observation pose and the view decides "
        "(empty_view_free). Off: the closure alone decides.")
    empty_release_low: bool = option(
        True, "A supportive hand the view found empty goes back above the table, where it lifted the object, before "
        "it opens (a thin part held out of the camera's sight falls onto the table, not to the floor).")
    empty_view_free: float = option(
        0.75, "With empty_view_check: the hand holds nothing when the camera sees past more than this fraction of the "
        "registered model placed where the hand should hold it. A can turned in the gripper on the way (by 20-40 "
        "degrees, as measured in hand) shows 0.52-0.69 of it seen past; empty grippers showed 0.81-1.0 (30 traced "
        "can trials): at 0.5, 6 of those cans were let go as 'nothing held'.")
    index_rest: float = option(0.55, "Index finger target (fraction of its range) while gripping a trigger object: "
                               "curled onto the trigger without pulling it (at 0.2 the fingertip stays 8 cm off).")
    handle_hand: str = option(
        "open", "Functional hand's shape on the approach to a handle: open, fingers straight (with the object held "
        "still, 23 of 23 approaches to mug and watering-can handles, on target or 1 cm off, touched nothing before "
        "closing and held), or preshape (fingers half way: 18 of 23 touched first, which pushes a held mug round "
        "in the supportive gripper, and 2 of 9 can approaches did not hold). A trigger's approach is always preshaped "
        "(the trigger aim is measured with it).", choices=("open", "preshape"))
    hold_support_on_close: bool = option(
        True, "Trigger grasps: the supportive gripper's fingers hold where they are (stop squeezing) as the functional "
        "hand closes. Closing sweeps the grip toward the wrist, and a bottle the gripper squeezes cannot follow but "
        "turns about its axis instead (11 to 22 deg, measured from saved handover states). On 30 novel spray bottles "
        "at yaw 0: functional 23 -> 24, trials ending more than 15 deg off 7 -> 4 (those under 5 deg 11 -> 4: the "
        "free bottle settles where the hand puts it). Not for handles: cans slipped out of the held gripper (2 of 6).")
    functional_retries: int = option(
        1, "Times the functional hand, closed on nothing at the handover (its closure at least functional_empty), "
        "opens, backs off to its pregrasp and tries again after a new in-hand measurement, instead of releasing "
        "the object to fall (0: no retry). Closed on nothing at the last attempt, it backs off and the supportive "
        "hand puts the object back on the table (failure functional_miss): of 90 cans 7 and of 90 mugs 4 were "
        "released that way to fall.")
    functional_empty: float = option(
        0.975, "A functional hand closed at least this far (fraction of its closed-on-nothing posture) holds "
        "nothing: of 90 watering-can and 90 mug trials, every held object left it at most 0.97, and 17 of the 41 "
        "dropped ones at 0.98 or more.")
    functional_empty_trigger: float = option(
        0.78, "functional_empty for a trigger grip (the index finger held at index_rest, so the hand closes less "
        "far on nothing: 0.91): of 90 spray-bottle trials, every held bottle left the hand at most 0.77 closed, "
        "and the 3 dropped ones at 0.80-0.91 (the fingers beside the handle, or on its edge).")
    tilt_deg: float = option(70.0, "Pouring tilt of a can or mug in use (deg).")
    uncorrected_fallback: bool = option(True, "When the in-hand view shows too little of the object to measure it, go "
                                        "on with the grasp as planned instead of failing the trial ('inhand').")
    planner_retry_factor: float = option(3.0, "A joint-space path RRT-Connect did not find within its budget is "
                                         "planned once more with this many times the budget, iterations and time "
                                         "(1: no retry).")
    motion: MotionConfig = field(default_factory=MotionConfig, metadata={"cli": False, "help": "motion planning"})


#: Categories whose object is moved on the table where no supportive grasp can be handed over (AgentConfig.repositions).
#: A spray bottle's functional grasp lies at one end of it: turned, the body's grasps come into the supportive arm's
#: reach. A mug's handle lies beside its body, whose grasps overlap the functional hand however the mug is turned.
#: Replayed, of the evaluation trials that ended without such a grasp (no grasp sampled at all aside), 1 of 3 spray
#: bottles then succeeded; 0 of 6 watering cans (none of their grasps was reachable to move them by) and 0 of 24
#: mugs, whose mean pipeline time over 90 trials the moves raised by 0.7 s.
REPOSITION_CATEGORIES = frozenset({"spray_bottle"})

#: Lifts and retreats (moves away from a contact): waypoints may miss the straight line by this much (m);
#: a retreat at the edge of the arm's reach was refused for an IK solution 2 mm off.
AWAY_TOLERANCE = 0.004


class AgentFailure(RegraspError):
    """The regrasp could not be completed; ``reason`` is one of :data:`regrasp.episode.FAILURE_REASONS`."""

    def __init__(self, reason: str, detail: str, *, cause: RegraspError | None = None) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail
        self.cause = cause  # the pipeline's error behind it, where one was


class _Untaken(AgentFailure):
    """The planned supportive grasp cannot be approached; found before the arm moved (the next one is tried)."""

    def __init__(self, detail: str) -> None:
        super().__init__("motion", detail)


class _EmptyHand(Exception):
    """The functional hand closed on nothing at the handover and backed off; the object is still held."""


@dataclass
class AgentRun:
    """What the agent saw, planned and did (for pictures and reports).

    Attributes:
        timer: compute seconds per stage.
        retries, retry_log: recoveries attempted and why.
        frames: the frames it observed, by stage ("initial", "in_hand").
        perceived: the last perception and registration; perceptions: every one, in order (a retry observes anew).
        initial: the last initial plan; correction: the last in-hand correction.
        events: (stage, message) in order.
        moves: (the object as perceived, the move planned) each time it was moved on the table.
        T_grasp_obj_functional: (4, 4) where the agent believes the object is in the functional grasp frame.
        functional_closure: the functional hand's closure (0 open .. 1 closed on nothing) once it closed.
    """

    timer: StageTimer = field(default_factory=StageTimer)
    retries: int = 0
    retry_log: list[str] = field(default_factory=list)
    frames: dict[str, RGBDFrame] = field(default_factory=dict)
    perceived: Perceived | None = None
    perceptions: list[Perceived] = field(default_factory=list)
    initial: InitialPlan | None = None
    correction: InHandCorrection | None = None
    events: list[tuple[str, str]] = field(default_factory=list)
    moves: list[tuple[Perceived, RepositionPlan]] = field(default_factory=list)
    T_grasp_obj_functional: Pose | None = None
    functional_closure: float | None = None

    def log(self, stage: str, message: str) -> None:
        self.events.append((stage, message))


class RegraspAgent:
    """Runs the functional regrasp with a :class:`RegraspPipeline` on a :class:`RobotInterface`."""

    def __init__(self, pipeline: RegraspPipeline, config: AgentConfig | None = None) -> None:
        self.pipeline = pipeline
        self.config = config or AgentConfig()
        self.world = pipeline.world
        self.sup = self.world.support_side
        self.fun = self.world.functional_side
        self._run: AgentRun | None = None  # the run under way (its timers)

    # ------------------------------------------------------------------------------ motions

    def _q(self, io: RobotInterface) -> dict[str, FloatArray]:
        """The measured joints, clipped into the limits (an arm pushed by a contact reads a hair beyond one)."""
        return {s: np.clip(np.asarray(io.joint_positions(s), dtype=np.float64), self.world.limits[s][:, 0],
                           self.world.limits[s][:, 1]) for s in (self.sup, self.fun)}

    def _goto(self, io: RobotInterface, run: AgentRun, goal: dict[str, FloatArray], *, rng: np.random.Generator,
              held: HeldObject | None = None, obstacle: tuple[Any, Pose] | None = None,
              endpoint_contact: bool | Literal["start"] = False, what: str) -> None:
        plan = self._plan(io, run, goal, rng=rng, held=held, obstacle=obstacle, endpoint_contact=endpoint_contact,
                          what=what)
        self._execute(io, plan.path, what)

    def _plan(self, io: RobotInterface, run: AgentRun, goal: dict[str, FloatArray], *, rng: np.random.Generator,
              held: HeldObject | None = None, obstacle: tuple[Any, Pose] | None = None,
              endpoint_contact: bool | Literal["start"] = False, what: str) -> MotionPlan:
        """Plan (not execute) a collision-checked motion from the measured joints to ``goal``."""
        start = self._q(io)
        full = {s: np.asarray(goal.get(s, start[s]), dtype=np.float64) for s in start}
        with run.timer("motion_planning"):
            try:
                plan = plan_motion(self.world, start, full, held=held, obstacles_obj=obstacle, rng=rng,
                                   endpoint_contact=endpoint_contact, arms_from_start=True,
                                   config=self.config.motion)
            except NoPathError as exc:
                if "RRT-Connect" not in str(exc) or self.config.planner_retry_factor <= 1.0:
                    raise AgentFailure("motion", f"{what}: {exc}") from None  # start or goal invalid: no retry
                # RRT-Connect ran out of time (a narrow passage, or a loaded machine): once more, longer.
                factor = self.config.planner_retry_factor
                longer = dataclasses.replace(self.config.motion, planner_time=self.config.motion.planner_time * factor,
                                             planner_iterations=round(self.config.motion.planner_iterations * factor))
                try:
                    plan = plan_motion(self.world, start, full, held=held, obstacles_obj=obstacle, rng=rng,
                                       endpoint_contact=endpoint_contact, arms_from_start=True,
                                       config=longer)
                except NoPathError as exc2:
                    raise AgentFailure("motion", f"{what}: {exc2}") from None
                run.log("motion", f"{what}: RRT-Connect found a path only with {factor:g} times its budget")
        run.log("motion", f"{what}: {plan.planner}, {len(plan.path[self.sup])} waypoints, "
                          f"clearance {plan.min_clearance * 1000:.0f} mm")
        return plan

    def _straight(self, io: RobotInterface, run: AgentRun, goal: dict[str, FloatArray] | None, *,
                  held: HeldObject | None = None, obstacle: tuple[Any, Pose] | None = None,
                  touching: bool, endpoint_contact: bool = False, leaving: int = 0, what: str,
                  from_contact: bool = False,
                  alternatives: Sequence[Callable[[], dict[str, FloatArray]]] = ()) -> dict[str, FloatArray]:
        """A straight joint-space segment (approach, lift, retreat) checked with hand-object contact allowed.

        ``leaving``: the first waypoints of a retreat out of contact (hands touching at a handover) are not
        checked, only the path from the ``leaving``-th waypoint on: backing away cannot deepen a contact.
        ``from_contact``: the arms may start nearer than the clearance to each other or the world (fingers
        closed down to the table, two hands on the object) and may not come nearer than there.
        ``alternatives``: goals tried in order when ``goal``'s segment collides (a lift or a retreat in
        other directions), each made on demand (its Cartesian IK may fail: the next is tried); with ``goal``
        None, only they. Returns the executed path (side -> (K, 7)).
        """
        start = self._q(io)
        blocked: list[str] = []
        makers = ([lambda: goal] if goal is not None else []) + list(alternatives)
        for make in makers:
            try:
                target = make()
            except AgentFailure as exc:
                blocked.append(exc.detail)
                continue
            rows = {s: np.atleast_2d(np.asarray(target[s], dtype=np.float64)) for s in target}
            k = max(len(r) for r in rows.values())
            path = {s: np.concatenate([start[s][None], rows[s] if s in rows and len(rows[s]) == k
                                       else np.repeat((rows[s][-1] if s in rows else start[s])[None], k, axis=0)])
                    for s in start}
            # A hand pressing on the object pushes its arm a hair past a limit: the path starts at the limit.
            path = {s: np.clip(p, self.world.limits[s][:, 0], self.world.limits[s][:, 1]) for s, p in path.items()}
            checked = {s: p[min(leaving, len(p) - 1):] for s, p in path.items()}
            with run.timer("motion_planning"):
                verdict = check_path(self.world, checked, held=held, obstacles_obj=obstacle,
                                     ignore_hand_object=touching, endpoint_contact=endpoint_contact,
                                     arms_from_start=from_contact, config=self.config.motion)
            if verdict.ok:
                if blocked:
                    run.log("motion", f"{what}: direction {len(blocked) + 1} of {len(makers)} "
                                      f"(the first blocked: {blocked[0]})")
                self._execute(io, path, what, contact=touching)
                return path
            blocked.append(f"the straight segment collides: {verdict.blocking}")
        if not blocked:
            raise ConfigError("straight segment", expected="a goal or alternatives", got="neither")
        more = f" (and {len(blocked) - 1} other directions)" if len(blocked) > 1 else ""
        raise AgentFailure("motion", f"{what}: {blocked[0]}{more}")

    @staticmethod
    def _execute(io: RobotInterface, path: dict[str, FloatArray], what: str, *, contact: bool = False) -> None:
        try:
            io.move(path, contact=contact)
        except ExecutionError as exc:
            raise AgentFailure("motion", f"{what}: {exc}") from None

    def _planning_time(self) -> AbstractContextManager[None]:
        """The motion-planning timer of the run under way: IK for Cartesian lines (approach, lift, retreat) and
        goals is motion planning's compute too (about 0.14 s of a spray trial, 16 lines)."""
        return self._run.timer("motion_planning") if self._run is not None else nullcontext()

    def _ik_near(self, side: str, T_world_grasp: Pose, q_seed: FloatArray, rng: np.random.Generator,
                 what: str, *, tolerance: float = 0.0) -> FloatArray:
        """IK seeded with ``q_seed``; ``tolerance`` (m): a position error this large is accepted too (with
        the orientation within 2 degrees), for moves away from a contact, where millimetres do not matter."""
        with self._planning_time():
            ik = self.world.solve(side, T_world_grasp[None], rng=rng, seeds=q_seed[None])
        near = tolerance > 0.0 and ik.pos_err[0] <= tolerance and ik.rot_err[0] <= math.radians(2.0)
        if not (ik.success[0] or near):
            raise AgentFailure("motion", f"{what}: no IK solution ({ik.pos_err[0] * 1000:.0f} mm off)")
        return np.asarray(ik.q[0], dtype=np.float64)

    def _ik_far(self, side: str, T_world_grasp: Pose, q_seed: FloatArray, rng: np.random.Generator,
                what: str) -> FloatArray:
        """IK seeded with ``q_seed``, else from the solver's own seeds (for a goal the planner then reaches by a
        path: seeded IK is local, and a tilted can's hand pose may lie in another posture of the arm)."""
        try:
            return self._ik_near(side, T_world_grasp, q_seed, rng, what)
        except AgentFailure:
            with self._planning_time():
                ik = self.world.solve(side, T_world_grasp[None], rng=rng)
            if not ik.success[0]:
                raise AgentFailure("motion", f"{what}: no IK solution ({ik.pos_err[0] * 1000:.0f} mm off, "
                                             "seeded or not)") from None
            return np.asarray(ik.q[0], dtype=np.float64)

    def _cartesian(self, side: str, q_start: FloatArray, T_goal: Pose, rng: np.random.Generator, what: str, *,
                   step: float = 0.02, tolerance: float = 0.0) -> FloatArray:
        """Return (K, 7) joints moving the grasp frame on a straight line (and a slerp) to ``T_goal``.

        ``tolerance``: waypoints may miss the line by this much (m, see :meth:`_ik_near`): lifts and retreats.
        """
        from scipy.spatial.transform import Rotation, Slerp

        T0 = self._grasp_pose(side, q_start)
        n = max(2, int(math.ceil(float(np.linalg.norm(T_goal[:3, 3] - T0[:3, 3])) / step)))
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T_goal[:3, :3]])))
        rows, q = [], q_start
        for u in np.linspace(0.0, 1.0, n + 1)[1:]:
            T = np.eye(4)
            T[:3, :3] = slerp([u]).as_matrix()[0]
            T[:3, 3] = (1.0 - u) * T0[:3, 3] + u * T_goal[:3, 3]
            q = self._ik_near(side, T, q, rng, what, tolerance=tolerance)
            rows.append(q)
        return np.stack(rows)

    def _grasp_pose(self, side: str, q: FloatArray) -> Pose:
        return self.world.grasp_poses(side, q[None])[0]

    @staticmethod
    def _away_goals(T_world_grasp: Pose, distance: float, *, up: bool, other: FloatArray | None = None) -> list[Pose]:
        """Return grasp-frame goals ``distance`` away along the directions a lift or a retreat tries, in order.

        A lift (``up``): straight up, then up and back along the approach, up and toward the robot (-x),
        up and outward on either side. A retreat: back along the approach, then that direction tilted up,
        away from ``other`` (the other hand's grasp centre, world) and both. Every direction is unit length.
        """
        z = np.array([0.0, 0.0, 1.0])
        back = -np.asarray(T_world_grasp[:3, 2], dtype=np.float64)
        if up:
            dirs = [z, z + back, z + np.array([-1.0, 0.0, 0.0]), z + np.array([0.0, 1.0, 0.0]),
                    z + np.array([0.0, -1.0, 0.0])]
        else:
            dirs = [back, back + 0.7 * z]
            if other is not None:
                away = np.asarray(T_world_grasp[:3, 3] - other, dtype=np.float64)
                if np.linalg.norm(away) > 1e-6:
                    away /= np.linalg.norm(away)
                    dirs += [back + 0.7 * away, back + 0.5 * away + 0.5 * z]
        out: list[Pose] = []
        units: list[FloatArray] = []
        for d in dirs:
            n = float(np.linalg.norm(d))
            if n < 1e-6 or any(float(u @ d) > 0.99 * n for u in units):  # none or a repeat (a top grasp's back)
                continue
            units.append(d / n)
            T = np.array(T_world_grasp, dtype=np.float64)
            T[:3, 3] += distance * d / n
            out.append(T)
        return out

    # ------------------------------------------------------------------------------ the sequence

    def _perceive_and_plan(self, io: RobotInterface, run: AgentRun, rng: np.random.Generator,
                           exclude: tuple[Pose, ...]) -> tuple[Perceived, InitialPlan]:
        frame = self.pipeline.self_filter(io.observe(rng), io.robot_qpos(), timer=run.timer)
        run.frames["initial"] = frame
        try:
            perceived = self.pipeline.perceive(frame, rng=rng, timer=run.timer)
        except (NoDetectionError, PerceptionError) as exc:
            raise AgentFailure("perception", str(exc)) from None
        except (RegistrationError, TooFewPointsError) as exc:
            raise AgentFailure("registration", str(exc)) from None
        run.perceived = perceived
        run.perceptions.append(perceived)
        run.log("perception", f"{perceived.detector} detector, {len(perceived.detection.points_world)} points, "
                              f"registration rms {perceived.fit.rms_distance * 1000:.1f} mm")
        try:
            initial = self.pipeline.plan_initial(perceived, rng=rng, timer=run.timer, exclude=exclude)
        except NoSupportGraspError as exc:
            raise AgentFailure("no_support_grasp", str(exc), cause=exc) from None
        except NoFeasibleHandoverError as exc:
            raise AgentFailure("no_handover", str(exc)) from None
        except UnreachableError as exc:
            raise AgentFailure("no_view_pose", str(exc)) from None
        run.initial = initial
        run.log("planning", f"{len(initial.grasps)} supportive grasps, handover cost {initial.handover.cost:.3f}, "
                            f"view tilt {initial.view.tilt_deg:.0f} deg")
        return perceived, initial

    def _take(self, io: RobotInterface, run: AgentRun, perceived: Perceived, initial: InitialPlan,
              rng: np.random.Generator) -> tuple[Pose, FloatArray]:
        """Supportive pregrasp, grasp, close, lift; return (T_grasp_obj planned, q after the lift)."""
        plan = initial.handover
        return self._take_grasp(io, run, perceived, plan.q_support_initial_pregrasp, plan.q_support_initial_grasp,
                                plan.grasp, rng)

    def _take_grasp(self, io: RobotInterface, run: AgentRun, perceived: Perceived, q_pregrasp: FloatArray,
                    q_grasp: FloatArray, grasp: Grasp, rng: np.random.Generator) -> tuple[Pose, FloatArray]:
        """:meth:`_take` for ``grasp`` with the supportive arm at ``q_pregrasp``, ``q_grasp`` (7,) (planned)."""
        q_pre_plan = np.asarray(q_pregrasp, dtype=np.float64)
        q_grasp_plan = np.asarray(q_grasp, dtype=np.float64)
        T_grasp_goal = self._grasp_pose(self.sup, q_grasp_plan)
        # Before anything moves: a grasp whose straight approach has no IK path either way is skipped. The
        # chain seeded from the grasp back to the pregrasp (reversed) stands in where the forward one, seeded
        # from the pregrasp, drifts off (IK is local: "6 mm off" on a can whose approach the arm can take).
        backward: FloatArray | None = None
        try:
            planned = self._cartesian(self.sup, q_pre_plan, T_grasp_goal, rng, "supportive approach")
        except AgentFailure as exc:
            try:
                rows = self._cartesian(self.sup, q_grasp_plan, self._grasp_pose(self.sup, q_pre_plan), rng,
                                       "supportive approach")
            except AgentFailure:
                raise _Untaken(exc.detail) from None
            backward = planned = np.concatenate([rows[::-1][1:], q_grasp_plan[None]])
        obstacle = (perceived.spheres, perceived.T_world_obj)
        # The planner checked the grasp and the pregrasp, not the line between them: a hand that sweeps
        # through the table on the way down is found here, before the arm moves (5 of 90 spray bottles
        # failed "supportive approach ... arms with each other and the world at -0 mm" after moving).
        home_f = self.world.home[self.fun]
        with run.timer("motion_planning"):
            verdict = check_path(self.world, {self.sup: np.concatenate([q_pre_plan[None], planned]),
                                              self.fun: np.repeat(home_f[None], len(planned) + 1, axis=0)},
                                 obstacles_obj=obstacle, ignore_hand_object=True, endpoint_contact=True,
                                 config=self.config.motion)
        if not verdict.ok:
            raise _Untaken(f"supportive approach: the planned straight segment collides: {verdict.blocking}")
        width = float(grasp.width) if grasp.width > 0 else 0.08
        opening = float(grasp.info.get("preshape_width", width + self.config.preshape_margin))
        hand_max = float(self.world.robot.arm(self.sup).hand.max_opening)
        # preshape_for_width opens 1 cm wider than asked, up to the hand's max_opening.
        open_width = hand_max - 0.011 if self.config.support_open else min(opening, hand_max - 0.011)
        stage = self._staging(q_pre_plan, obstacle, rng, run)
        if stage is not None:
            # The open fingers reach 5-8 cm past the grasp plane, beyond the planning model's part-closed ones:
            # moved to the pregrasp open, they knocked a lying spray bottle 6-13 cm aside in 8 of 11 traced
            # grasps that then closed on nothing. The hand travels part closed (the model's posture) to a point
            # further back on the approach line, opens there, clear of the object, and comes in straight.
            self._stow(io)
            # endpoint_contact for the start, as the move to the pregrasp has it: the arm may set off nearer the
            # object than the clearance (mug 10 @ -45: "motion start ... -53 mm").
            self._goto(io, run, {self.sup: stage[0], self.fun: self.world.home[self.fun]}, rng=rng,
                       obstacle=obstacle, endpoint_contact=True, what="supportive staging point")
            io.hand_width(self.sup, open_width)
            try:
                self._straight(io, run, {self.sup: stage[1]}, obstacle=obstacle, touching=False,
                               endpoint_contact=True, what="supportive descent to the pregrasp")
            except AgentFailure as exc:
                narrower = min(opening, hand_max - 0.011)
                if "blocked" not in exc.detail or narrower >= open_width - 0.005:
                    raise
                # The fully open fingers met a part that sticks out (a can's spout or handle: "blocked by a
                # contact the plan did not expect", 2 of 90 cans): back up to the staging point along the
                # line and come down again opened to the grasp's own preshape width.
                run.retries += 1
                run.retry_log.append(f"supportive descent blocked with the hand fully open: again at "
                                     f"{narrower * 100:.0f} cm ({exc.detail})")
                self._straight(io, run, {self.sup: stage[0][None]}, obstacle=obstacle, touching=True,
                               endpoint_contact=True, from_contact=True,
                               what="supportive hand back to the staging point")
                io.hand_width(self.sup, narrower)
                self._straight(io, run, {self.sup: stage[1]}, obstacle=obstacle, touching=False,
                               endpoint_contact=True, what="supportive descent to the pregrasp (narrower)")
        else:
            # The hand opens before it moves: opened at the pregrasp, the fingers swept a bottle 8 cm aside.
            io.hand_width(self.sup, open_width)
            # The pregrasp lies next to the object, inside its conservative sphere cover: no nearer than there.
            self._goto(io, run, {self.sup: q_pre_plan, self.fun: self.world.home[self.fun]},
                       rng=rng, obstacle=obstacle, endpoint_contact=True, what="supportive pregrasp")
        q_pre = io.joint_positions(self.sup)
        try:
            approach = self._cartesian(self.sup, q_pre, T_grasp_goal, rng, "supportive approach")
        except AgentFailure:
            # Seeded from where the arm stopped (a hair off the planned pregrasp), the chain can drift off
            # ("no IK solution (12 mm off)", spray 3 @ -45): the rows checked before moving stand in.
            approach = backward if backward is not None else planned
        # The wrist may end as deep in the object's conservative sphere cover as the planned grasp has it
        # (a can's body beside the wrist: "object on the table with the arms at -2 mm"), and no deeper.
        # The IK chain from where the arm measurably stopped can end in another arm posture than the checked
        # plan: the planned rows (from a millimetre-near start) are the alternative.
        self._straight(io, run, {self.sup: approach}, obstacle=obstacle, touching=True, endpoint_contact=True,
                       what="supportive approach", alternatives=[lambda: {self.sup: planned}])
        io.hand(self.sup, "close")
        q_grasp = io.joint_positions(self.sup)
        T_world_grasp = self._grasp_pose(self.sup, q_grasp)
        T_grasp_obj = invert(T_world_grasp) @ perceived.T_world_obj
        # The object starts on the table, its conservative sphere cover in it: no deeper than there. A grasp
        # near the arm's reach may not allow the full lift: lower ones are tried before giving up.
        held = HeldObject(perceived.spheres, T_grasp_obj)
        last: AgentFailure | None = None
        for fraction in (1.0, 0.7, 0.45):
            goals = self._away_goals(T_world_grasp, fraction * self.config.lift_height, up=True)
            makes = [lambda T=T: {self.sup: self._cartesian(self.sup, q_grasp, T, rng, "lift",
                                                            tolerance=AWAY_TOLERANCE)} for T in goals]
            try:
                lift = self._straight(io, run, None, held=held, touching=True, endpoint_contact=True, what="lift",
                                      from_contact=True, alternatives=makes)
            except AgentFailure as exc:
                last = exc
                if np.abs(io.joint_positions(self.sup) - q_grasp).max() > 0.02:
                    raise  # it moved: a failure during the motion, not in its planning
                continue
            return T_grasp_obj, lift[self.sup][-1]
        assert last is not None
        raise last

    def _staging(self, q_pre: FloatArray, obstacle: tuple[Any, Pose], rng: np.random.Generator,
                 run: AgentRun) -> tuple[FloatArray, FloatArray] | None:
        """Return (q_stage (7,), descent (K, 7) to ``q_pre``): a point support_stage further back on the approach.

        None where the option is off, the arm cannot reach the line, or the descent, checked with the hand
        model against the object, collides (the agent then moves to the pregrasp directly).
        """
        if self.config.support_stage <= 0.0:
            return None
        T_stage = self._grasp_pose(self.sup, q_pre)
        T_stage[:3, 3] -= self.config.support_stage * T_stage[:3, 2]
        try:
            rows = self._cartesian(self.sup, q_pre, T_stage, rng, "supportive staging", tolerance=AWAY_TOLERANCE)
        except AgentFailure:
            return None
        line = np.concatenate([rows[::-1], q_pre[None]])  # stage -> pregrasp
        home_f = self.world.home[self.fun]
        with run.timer("motion_planning"):
            # The staging point itself clear of the object's sphere cover (endpoint_contact would let both ends
            # touch: 3 of 180 can and mug trials failed "motion goal ... -7 mm" at a staging point), then the line.
            verdict = check_path(self.world, {self.sup: line[:1], self.fun: home_f[None]}, obstacles_obj=obstacle,
                                 config=self.config.motion)
            if verdict.ok:
                verdict = check_path(self.world, {self.sup: line, self.fun: np.repeat(home_f[None], len(line), axis=0)},
                                     obstacles_obj=obstacle, endpoint_contact=True, config=self.config.motion)
        if not verdict.ok:
            return None
        return line[0], line[1:]

    def _stow(self, io: RobotInterface) -> None:
        """Put the supportive hand, empty, in the posture the planning model carries (its fingers part closed).

        Motions between waypoints are planned and checked with that posture: an open gripper's fingers reach
        8 cm past the model's and hit the table on the way home (0.6 rad off its goal, a spray bottle handed
        over). Not before a grasp: the hand opens before it moves to the pregrasp (see ``_take``).
        """
        hand = self.world.robot.arm(self.sup).hand
        f = WorldConfig().support_closure  # PlanningWorld.for_robot's model, the pipeline's
        io.hand(self.sup, {a: float(o) + f * (float(hand.close[a]) - float(o)) for a, o in hand.open.items()
                           if a in hand.close})

    def _holding(self, io: RobotInterface) -> bool:
        return io.hand_closure(self.sup) < self.config.empty_closure

    def _support_empty(self, io: RobotInterface, run: AgentRun, rng: np.random.Generator, plan: Any,
                       exclude: list[Pose]) -> None:
        """The supportive grasp took nothing: undo it for the next candidate, or fail when none is left."""
        if run.retries >= self.config.support_retries:
            raise AgentFailure("support_slip", f"the supportive hand closed on nothing after {run.retries + 1} grasps")
        run.retries += 1
        run.retry_log.append(f"supportive grasp {plan.grasp_index} closed on nothing: next candidate")
        exclude.append(plan.grasp.T_obj_grasp)
        self._undo_support(io, run, rng)

    def _undo_support(self, io: RobotInterface, run: AgentRun, rng: np.random.Generator) -> None:
        """Open the supportive hand and take the arm home (after a failed grasp)."""
        io.hand(self.sup, "open")
        q = io.joint_positions(self.sup)
        T_grasp = self._grasp_pose(self.sup, q)
        # Back along the approach, else that tilted up, else straight up: where none is reachable the hand is
        # already clear of the object (straight home below). The stow closes the fingers part way where the hand
        # is: stowed beside a spray bottle set down at the edge of the arm's reach (no retreat back along the
        # approach), they took hold of it again and carried it home.
        T_back = T_grasp.copy()
        T_back[:3, 3] -= self.config.retreat * T_grasp[:3, 2]
        goals = ([T_back] + self._away_goals(T_grasp, self.config.retreat, up=False)[1:]
                 + self._away_goals(T_grasp, self.config.retreat, up=True)[:1])
        makes = [lambda T=T: {self.sup: self._cartesian(self.sup, q, T, rng, "retreat", tolerance=AWAY_TOLERANCE)}
                 for T in goals]
        try:
            self._straight(io, run, None, touching=True, from_contact=True, what="retreat after a failed grasp",
                           alternatives=makes)
        except AgentFailure:
            pass
        self._stow(io)
        self._goto(io, run, {self.sup: self.world.home[self.sup]}, rng=rng, what="supportive arm home")

    def _back_above_the_table(self, io: RobotInterface, run: AgentRun, q_lift: FloatArray, perceived: Perceived,
                              T_grasp_obj: Pose, rng: np.random.Generator) -> None:
        """Before a hand the view found empty opens: back to where it lifted the object, above the table.

        The view can miss a held object: a can held by its spout swings out of the camera's sight (2 of 32
        empty verdicts on cans, 128 and 216 N in the gripper), and opened at the observation pose the hand
        dropped it to the floor. The move is planned as if the hand held the object where planned; where it
        cannot be, the hand opens where it is.
        """
        try:
            self._goto(io, run, {self.sup: q_lift, self.fun: self.world.home[self.fun]}, rng=rng,
                       held=HeldObject(perceived.spheres, T_grasp_obj), endpoint_contact=True,
                       what="back above the table before opening")
        except AgentFailure as exc:
            run.log("motion", f"opening at the observation pose ({exc.detail})")

    def _put_down(self, io: RobotInterface, run: AgentRun, q_lift: FloatArray, perceived: Perceived,
                  held: HeldObject, rng: np.random.Generator) -> None:
        """Carry the object back above where it was taken, lower it onto the table, release it, go home.

        ``held`` carries the measured in-hand pose: the descent ends with the object's lowest point
        a centimetre above the table, wherever the object now sits in the hand.
        """
        self._goto(io, run, {self.sup: q_lift, self.fun: self.world.home[self.fun]}, rng=rng, held=held,
                   endpoint_contact=True, what="back above the table")
        q = io.joint_positions(self.sup)
        T_grasp = self._grasp_pose(self.sup, q)
        T_obj = T_grasp @ held.T_grasp_obj
        low = float((np.asarray(perceived.mesh.vertices) @ T_obj[:3, :3].T + T_obj[:3, 3])[:, 2].min())
        drop = max(0.0, low - (self.pipeline.table_z + 0.01))
        down: FloatArray | None = None
        # Near the edge of the arm's reach the full descent may have no IK path (spray 20 @ -45: "no IK solution
        # (9 mm off)"): shorter ones then, the object released a few centimetres higher.
        for fraction in (1.0, 0.75, 0.5):
            T_down = T_grasp.copy()
            T_down[2, 3] -= fraction * drop
            try:
                down = self._cartesian(self.sup, q, T_down, rng, "lower onto the table")
                break
            except AgentFailure:
                if fraction == 0.5:
                    raise
        assert down is not None
        self._straight(io, run, {self.sup: down}, held=held, touching=True, endpoint_contact=True,
                       what="lower onto the table")
        self._undo_support(io, run, rng)

    def regrasp(self, io: RobotInterface, *, rng: np.random.Generator, run: AgentRun | None = None) -> AgentRun:
        """Observe, plan and execute up to the functional grasp with the supportive hand released.

        Raises:
            AgentFailure: with the first cause among :data:`regrasp.episode.FAILURE_REASONS`; ``run``
                (when given) holds what happened until then.
        """
        run = run if run is not None else AgentRun()
        self._run = run
        cfg = self.config
        exclude: list[Pose] = []  # failed supportive grasps, object frame
        replans = repositions = 0
        while True:
            try:
                perceived, initial = self._perceive_and_plan(io, run, rng, tuple(exclude))
            except AgentFailure as exc:
                # Where the sampler found no grasp at all (a flat bottle lying flat), there is none to turn it by.
                sampled = not (isinstance(exc.cause, NoSupportGraspError) and exc.cause.what == SAMPLING)
                if (exc.reason != "no_support_grasp" or not sampled or repositions >= cfg.repositions
                        or run.perceived is None or self.pipeline.category not in REPOSITION_CATEGORIES):
                    raise
                repositions += 1
                self._reposition(io, run, run.perceived, exc, rng)
                continue
            plan = initial.handover
            try:
                T_grasp_obj, q_lift = self._take(io, run, perceived, initial, rng)
            except _Untaken as exc:
                if run.retries >= cfg.support_retries:
                    raise AgentFailure("motion", exc.detail) from None
                run.retries += 1
                run.retry_log.append(f"supportive grasp {plan.grasp_index}: {exc.detail}: next candidate")
                exclude.append(plan.grasp.T_obj_grasp)
                continue
            # A hand closed this far holds nothing, or a thin part (a can's handle or spout in the gripper's
            # curled fingers): of 15 such closures on cans, 10 had lifted the can. The picture at the
            # observation pose decides where the closure cannot.
            doubtful = not self._holding(io)
            if doubtful and not cfg.empty_view_check:
                self._support_empty(io, run, rng, plan, exclude)
                continue
            replan = empty = False
            prior = plan  # the handover planned for this grasp: where the re-solved one most likely lies
            for attempt in range(1 + max(0, cfg.functional_retries)):
                held = HeldObject(perceived.spheres, T_grasp_obj)
                # The observation pose again for the grasp as taken (the arm's measured joints): the plan's
                # pose assumed the planned grasp, and the object held a few millimetres off can touch there.
                from regrasp.planning.view_pose import plan_view_pose

                with run.timer("observation_pose_computation"):
                    try:
                        view = plan_view_pose(self.world, Grasp(invert(T_grasp_obj)), perceived.T_obj_functional,
                                              perceived.spheres, rng=rng)
                    except UnreachableError as exc:
                        raise AgentFailure("no_view_pose", f"for the grasp as taken: {exc}") from None
                self._goto(io, run, {self.sup: view.q_support, self.fun: self.world.home[self.fun]}, rng=rng,
                           held=held, endpoint_contact=True, what="observation pose")
                io.wait(0.3)  # let the object stop swinging before the picture
                frame = self.pipeline.self_filter(io.observe(rng), io.robot_qpos(), timer=run.timer)
                run.frames["in_hand"] = frame
                if doubtful:
                    with run.timer("in_hand_pose_correction"):
                        seen_through = self.pipeline.seen_in_hand(frame, perceived, io.joint_positions(self.sup),
                                                                  T_grasp_obj)
                    closure = io.hand_closure(self.sup)
                    if seen_through > cfg.empty_view_free:
                        run.log("in_hand", f"closure {closure:.2f} and the view passes through {seen_through:.0%} "
                                           "of where the object should be: the hand holds nothing")
                        if cfg.empty_release_low:
                            self._back_above_the_table(io, run, q_lift, perceived, T_grasp_obj, rng)
                        self._support_empty(io, run, rng, plan, exclude)
                        empty = True
                        break
                    run.log("in_hand", f"closure {closure:.2f}, but the object is in view where it should be "
                                       f"({seen_through:.0%} seen through): held")
                    doubtful = False
                try:
                    meas, T_grasp_obj_meas = self.pipeline.measure_in_hand(
                        frame, perceived, io.joint_positions(self.sup), T_grasp_obj, timer=run.timer)
                except TooFewPointsError as exc:
                    if not cfg.uncorrected_fallback:
                        raise AgentFailure("inhand", str(exc)) from None
                    # Too little of the object in view (a large can mostly behind the gripper): go on with the
                    # grasp as planned; the handover is still re-solved from the arm's measured joints.
                    from regrasp.perception.inhand import InHandResult

                    T_world_obj_planned = self._grasp_pose(self.sup, io.joint_positions(self.sup)) @ T_grasp_obj
                    meas, T_grasp_obj_meas = InHandResult(T_world_obj_planned, np.eye(4), float("nan"), 0), T_grasp_obj
                    run.log("in_hand", f"no correction, the grasp as planned ({exc})")
                else:
                    if self.pipeline.config.inhand_registration:
                        again = self.pipeline.register_in_hand(frame, perceived, meas.T_world_obj, timer=run.timer)
                        if again is not None:  # the shape as the second view shows it, where it is in the hand now
                            perceived = again
                            run.perceived = perceived
                            T_world_grasp = self._grasp_pose(self.sup, io.joint_positions(self.sup))
                            T_grasp_obj_meas = invert(T_world_grasp) @ perceived.T_world_obj
                            meas = dataclasses.replace(meas, T_world_obj=perceived.T_world_obj,
                                                       T_view=perceived.T_world_obj @ invert(meas.T_world_obj)
                                                       @ meas.T_view)
                            run.log("in_hand", "registered again in hand, rms "
                                               f"{perceived.fit.rms_distance * 1000:.1f} mm")
                    centred = self.pipeline.centre_handle(frame, perceived, meas.T_world_obj, timer=run.timer)
                    if centred is not None:  # a handle: its grasp moved along the bar to the bar in view
                        perceived, centring = centred
                        run.perceived = perceived
                        run.log("in_hand", f"handle grasp moved {centring.shift * 1000:+.0f} mm along the bar "
                                f"({centring.source})" if centring.applied
                                else f"handle grasp as registered ({centring.reason})")
                try:
                    grasp, handover = self.pipeline.handover_for_grasp(perceived, meas.T_world_obj, T_grasp_obj_meas,
                                                                       rng=rng, timer=run.timer,
                                                                       q_support=io.joint_positions(self.sup),
                                                                       prior=prior)
                except (NoFeasibleHandoverError, NoSupportGraspError) as exc:
                    if replans >= cfg.replans:
                        raise AgentFailure("no_handover", f"after the in-hand correction: {exc}") from None
                    replans += 1
                    run.retries += 1
                    run.retry_log.append(f"no handover for the measured in-hand pose ({type(exc).__name__}: {exc}): "
                                         "object put down, replanning")
                    self._put_down(io, run, q_lift, perceived, HeldObject(perceived.spheres, T_grasp_obj_meas), rng)
                    replan = True
                    break
                corr = InHandCorrection(meas, T_grasp_obj_meas, grasp, handover)
                run.correction = corr
                prior = handover
                moved = corr.T_grasp_obj[:3, :3] @ perceived.mesh.centroid + corr.T_grasp_obj[:3, 3] - (
                    T_grasp_obj[:3, :3] @ perceived.mesh.centroid + T_grasp_obj[:3, 3])
                turn = math.degrees(math.acos(float(np.clip((np.trace(T_grasp_obj[:3, :3].T @ corr.T_grasp_obj[:3, :3])
                                                             - 1.0) / 2.0, -1.0, 1.0))))
                run.log("in_hand", f"correction {np.linalg.norm(moved) * 1000:.0f} mm / {turn:.0f} deg in the hand, "
                                   f"inliers {corr.measurement.inlier_fraction:.2f}")
                try:
                    self._handover(io, run, perceived, corr, rng, retry_empty=True)
                except _EmptyHand as exc:
                    if attempt >= cfg.functional_retries:  # the last attempt: put the object back, do not drop it
                        run.retry_log.append(f"{exc}: backed off, putting the object down")
                        held = HeldObject(perceived.spheres, corr.T_grasp_obj)
                        try:
                            self._put_down(io, run, q_lift, perceived, held, rng)
                        except AgentFailure as down:
                            raise AgentFailure("functional_miss", f"{exc} at every attempt; putting the object "
                                               f"down failed ({down.detail})") from None
                        raise AgentFailure("functional_miss", f"{exc} at every attempt: the object is back on "
                                           "the table") from None
                    run.retries += 1
                    run.retry_log.append(f"{exc}: backed off, measuring the object in the hand again")
                    T_grasp_obj = corr.T_grasp_obj  # the measured grasp, the prior of the next view
                    continue
                return run
            if replan or empty:
                continue
            raise AssertionError("unreachable: the last functional attempt does not retry")

    def _reposition(self, io: RobotInterface, run: AgentRun, perceived: Perceived, cause: AgentFailure,
                    rng: np.random.Generator) -> None:
        """Take the object by a reachable grasp, turn it about the vertical and set it down again (see
        :attr:`AgentConfig.repositions`); ``cause`` is the planning failure, raised again where no turn helps."""
        try:
            turn = self.pipeline.plan_reposition(perceived, rng=rng, timer=run.timer)
        except NoSupportGraspError as exc:
            raise AgentFailure("no_support_grasp", f"{cause.detail}; no turn of the object helps ({exc})") from None
        run.moves.append((perceived, turn))
        centre = perceived.T_world_obj[:3, :3] @ perceived.mesh.centroid + perceived.T_world_obj[:3, 3]
        moved = float(np.linalg.norm(turn.T_move[:3, :3] @ centre + turn.T_move[:3, 3] - centre))
        run.log("reposition", f"moving the object: turned {turn.yaw_deg:+.0f} deg, its centre {moved * 100:.0f} cm "
                              "away, its functional grasp "
                              f"{turn.gain * 100:.0f} cm farther from the supportive shoulder ({turn.tried} planned)")
        try:
            T_grasp_obj, _ = self._take_grasp(io, run, perceived, turn.q_pregrasp, turn.q_grasp, turn.grasp, rng)
        except _Untaken as exc:
            raise AgentFailure("no_support_grasp",
                               f"{cause.detail}; the grasp to turn the object: {exc.detail}") from None
        run.retries += 1
        # No closure test: the grasps left near a spray bottle's functional grasp are on its neck or head, 2-3 cm
        # thin, and close to 0.87-0.94 of the empty posture with the bottle held (the in-hand view decides that
        # in the regrasp proper). A hand that holds nothing sets nothing down; the next observation shows that.
        closure = io.hand_closure(self.sup)
        q_lift = io.joint_positions(self.sup)
        held = HeldObject(perceived.spheres, self._measure_before_setting_down(io, run, perceived, T_grasp_obj, rng))
        # The object is set down where the plan has it, its centre and heading, as it sits in the hand now (held by
        # its neck, a bottle hangs otherwise than planned: moved with the hand as planned, it landed 5 cm off);
        # where the arm cannot reach that, the hand moves as planned. Both are rigid motions of the table plane
        # applied to the hand as lifted: the height stays.
        T_lift = self._grasp_pose(self.sup, q_lift)
        M = planar_move_between(T_lift @ held.T_grasp_obj, turn.T_world_obj_place, perceived.mesh.centroid)
        try:
            q_above = self._ik_far(self.sup, M @ T_lift, turn.q_above, rng, "turned object above the table")
        except AgentFailure:
            q_above = self._ik_far(self.sup, turn.T_move @ T_lift, turn.q_above, rng, "turned object above the table")
        self._put_down(io, run, q_above, perceived, held, rng)
        run.retry_log.append(f"no supportive grasp to hand over ({cause.detail[:120]}): the object turned "
                             f"{turn.yaw_deg:+.0f} deg (hand closure {closure:.2f}) and set down again, observing "
                             "and planning again")

    def _measure_before_setting_down(self, io: RobotInterface, run: AgentRun, perceived: Perceived,
                                     T_grasp_obj: Pose, rng: np.random.Generator) -> Pose:
        """The object's pose in the supportive grasp, measured at the observation pose (the planned one where the
        view pose or the measurement fails): a bottle taken by its neck swings in the gripper, and set down as
        planned it was let go 5 cm above the table (it fell and slid 10 cm)."""
        from regrasp.planning.view_pose import plan_view_pose

        with run.timer("observation_pose_computation"):
            try:
                view = plan_view_pose(self.world, Grasp(invert(T_grasp_obj)), perceived.T_obj_functional,
                                      perceived.spheres, rng=rng)
            except UnreachableError:
                return T_grasp_obj
        self._goto(io, run, {self.sup: view.q_support, self.fun: self.world.home[self.fun]}, rng=rng,
                   held=HeldObject(perceived.spheres, T_grasp_obj), endpoint_contact=True, what="observation pose")
        io.wait(0.3)
        frame = self.pipeline.self_filter(io.observe(rng), io.robot_qpos(), timer=run.timer)
        try:
            _, T_grasp_obj_meas = self.pipeline.measure_in_hand(frame, perceived, io.joint_positions(self.sup),
                                                                T_grasp_obj, timer=run.timer)
        except TooFewPointsError:
            return T_grasp_obj
        return T_grasp_obj_meas

    def _handover(self, io: RobotInterface, run: AgentRun, perceived: Perceived, corr: InHandCorrection,
                  rng: np.random.Generator, *, retry_empty: bool = False) -> None:
        """Both arms to the handover, the functional grasp, the supportive hand's release and retreat.

        Raises:
            _EmptyHand: (``retry_empty`` only) the functional hand closed on nothing; it opened and backed off
                to its pregrasp, the supportive hand still holding the object.
        """
        h = corr.handover
        held = HeldObject(perceived.spheres, corr.T_grasp_obj)
        io.hand(self.fun, "preshape" if self._has_trigger() else self.config.handle_hand)
        self._goto(io, run, {self.sup: h.q_support, self.fun: h.q_functional_pregrasp}, rng=rng, held=held,
                   endpoint_contact=True, what="handover configuration")
        # The supportive arm holds the object a few millimetres lower than planned (it sags under the load,
        # 7-8 mm measured at spray-bottle handovers): the functional grasp follows the object where the
        # arm's own joint readings put it, not where the plan had it.
        T_obj_planned = self._grasp_pose(self.sup, h.q_support) @ corr.T_grasp_obj
        T_obj_now = self._grasp_pose(self.sup, io.joint_positions(self.sup)) @ corr.T_grasp_obj
        T_functional = T_obj_now @ invert(T_obj_planned) @ self._grasp_pose(self.fun, h.q_functional)
        approach = self._cartesian(self.fun, io.joint_positions(self.fun), T_functional, rng, "functional approach")
        # The object may start as near the world as the arm's sag left it (at -1 mm, refused before the arm moved,
        # a spray bottle and a can of the last evaluation): only the functional arm moves, so the object's gap
        # to the world stays what it is, and none of its parts may come nearer than at the ends.
        self._straight(io, run, {self.fun: approach}, held=held, touching=True, endpoint_contact=True,
                       what="functional approach")
        close = self.functional_grip()
        held_still = self._has_trigger() and self.config.hold_support_on_close
        if held_still:
            io.hold_hand(self.sup)
        io.hand(self.fun, close)
        run.functional_closure = io.hand_closure(self.fun)
        empty_at = self.config.functional_empty_trigger if self._has_trigger() else self.config.functional_empty
        if retry_empty and run.functional_closure >= empty_at:
            # Released now, the object would fall (the fingers closed beside a handle, or pushed it away):
            # the hand opens and backs out along its approach while the supportive hand still holds it
            # (squeezing again where it only held its fingers still).
            if held_still:
                io.hand(self.sup, "close")
            io.hand(self.fun, "preshape" if self._has_trigger() else self.config.handle_hand)
            self._straight(io, run, {self.fun: approach[::-1]}, held=held, touching=True, leaving=2,
                           from_contact=True, endpoint_contact=True, what="functional hand backing off")
            raise _EmptyHand(f"the functional hand closed on nothing (closure {run.functional_closure:.2f})")
        io.hand(self.sup, "open")
        q = io.joint_positions(self.sup)
        T_fun_obj = invert(self._grasp_pose(self.fun, io.joint_positions(self.fun))) @ (
            self._grasp_pose(self.sup, q) @ corr.T_grasp_obj)
        run.T_grasp_obj_functional = T_fun_obj
        held_f = HeldObject(perceived.spheres, T_fun_obj, side=self.fun)
        # Every direction at the full retreat first, then shorter ones (an arm near its reach: "no IK solution,
        # 7 mm off" in every direction); the motion home that follows is planned and checked as any other.
        q_f = io.joint_positions(self.fun)
        T_fun = self._grasp_pose(self.fun, q_f)
        T_sup = self._grasp_pose(self.sup, q)

        def cleared(path: dict[str, FloatArray]) -> dict[str, FloatArray]:
            ends = {self.sup: path.get(self.sup, q[None])[-1], self.fun: path.get(self.fun, q_f[None])[-1]}
            verdict = self._stow_check(ends, held_f)
            if not verdict.ok:
                raise AgentFailure("motion", f"ends with the stowed hand too near ({verdict.blocking})")
            return path

        def retreat(T: Pose) -> Callable[[], dict[str, FloatArray]]:
            return lambda: {self.sup: self._cartesian(self.sup, q, T, rng, "supportive retreat",
                                                      tolerance=AWAY_TOLERANCE)}

        def withdrawal(T: Pose, *, clear: bool) -> Callable[[], dict[str, FloatArray]]:
            def make() -> dict[str, FloatArray]:
                path = {self.fun: self._cartesian(self.fun, q_f, T, rng, "functional withdrawal",
                                                  tolerance=AWAY_TOLERANCE)}
                return cleared(path) if clear else path
            return make

        def away(fraction: float) -> list[Pose]:
            return self._away_goals(T_sup, fraction * self.config.retreat, up=False, other=T_fun[:3, 3])

        # The supportive arm backs away in full where it can. Where it cannot (a handover near the torso: its
        # elbow meets the torso or the other arm), a hand left 3-6 cm back curls its stowed fingers onto the
        # object, and the move home drags it along (spray bottles 27 @ 0, 19 @ +45, 24 @ -45: turned 12-36
        # degrees in the functional hand, or pulled out of it). The functional hand then draws the object out
        # of the open gripper, along the gripper's approach axis (out of its mouth), as far as it takes for the
        # stowed hand model to clear it (10-20 cm); else 10 cm; else the shorter retreats. (The model is
        # conservative: 10 cm straight back leaves it 3 cm "inside" a bottle the stowing fingers do not touch,
        # so it decides between the fallbacks only.)
        out = T_sup[:3, 2] / np.linalg.norm(T_sup[:3, 2])
        up = np.array([0.0, 0.0, 1.0])

        def withdrawn(distance: float) -> list[Pose]:
            goals = []
            for d in (out, out + 0.7 * up):
                T = T_fun.copy()
                T[:3, 3] += distance * self.config.retreat * d / np.linalg.norm(d)
                goals.append(T)
            return goals
        makes = ([retreat(T) for T in away(1.0)]
                 + [withdrawal(T, clear=True) for f in (1.0, 1.25, 1.5, 1.75, 2.0) for T in withdrawn(f)]
                 + [withdrawal(T, clear=False) for T in withdrawn(1.0)]
                 + [retreat(T) for fraction in (0.6, 0.35) for T in away(fraction)])
        self._straight(io, run, None, held=held_f, touching=True, endpoint_contact=True, leaving=2,
                       what="supportive retreat", from_contact=True, alternatives=makes)
        self._stow(io)
        self._park_support(io, run, held_f, rng)

    def functional_grip(self) -> dict[str, float]:
        """The functional hand's closing targets by actuator: closed, with a trigger object's index finger held at
        ``index_rest`` of its range (on the trigger, not yet pulling it)."""
        hand = self.world.robot.arm(self.fun).hand
        close = dict(hand.close)
        if self._has_trigger() and hand.index_actuator is not None:
            lo, hi = _index_range(self.world.robot, self.fun)
            close[hand.index_actuator] = lo + self.config.index_rest * (hi - lo)
        return close

    def _park_support(self, io: RobotInterface, run: AgentRun, held: HeldObject, rng: np.random.Generator) -> None:
        """The supportive arm home after the release; where the object in the functional hand takes that place
        (a large can handed over near the supportive side: the palm at home inside it), the first of a few
        poses beside home that keeps the clearance to it.

        Only the start's contact is meant (``endpoint_contact="start"``): with both ends relaxed, home 6 cm
        deep in a can let the whole path go as deep, and the hand waited there touching the can (a failed
        hold test).
        """
        home = self.world.home[self.sup]

        def beside(k: int) -> Callable[[], FloatArray]:
            def make() -> FloatArray:  # only where home was refused: the object's centre is needed then
                T_home = self._grasp_pose(self.sup, home)
                T_obj = self._grasp_pose(self.fun, io.joint_positions(self.fun)) @ held.T_grasp_obj
                away = T_home[:3, 3] - (T_obj[:3, :3] @ held.spheres.centers.mean(axis=0) + T_obj[:3, 3])
                away[2] = 0.0
                away = away / max(float(np.linalg.norm(away)), 1e-9)
                down, back = np.array([0.0, 0.0, -1.0]), np.array([-1.0, 0.0, 0.0])
                offset = (0.1 * away, 0.2 * away, 0.15 * away + 0.1 * down, 0.15 * down, 0.15 * back,
                          0.15 * back + 0.1 * away)[k]
                T = T_home.copy()
                T[:3, 3] += offset
                return self._ik_far(self.sup, T, home, rng, "supportive arm beside home")
            return make

        makes: list[Callable[[], FloatArray]] = [lambda: home] + [beside(k) for k in range(6)]
        blocked: list[str] = []
        for k, make in enumerate(makes):
            try:
                goal = make()
                self._goto(io, run, {self.sup: goal}, rng=rng, held=held, endpoint_contact="start",
                           what="supportive arm home" if k == 0 else f"supportive arm beside home ({k})")
                return
            except AgentFailure as exc:
                blocked.append(exc.detail)
        raise AgentFailure("motion", f"{blocked[0]} (and {len(blocked) - 1} poses beside home)")

    def _stow_check(self, q: dict[str, FloatArray], held: HeldObject) -> PathCheck:
        """Whether the stowed supportive hand (the planning model's) at ``q`` keeps ``stow_clearance`` to the
        object ``held`` by the functional hand."""
        margin = dataclasses.replace(self.config.motion, clearance=self.config.stow_clearance)
        # The arms' own clearance is not the question (two hands at a handover are near each other): only the
        # held object's, to the world and the arms (the supportive hand's stowed fingers among them).
        return check_path(self.world, {s: np.asarray(v, dtype=np.float64)[None] for s, v in q.items()}, held=held,
                          arms_from_start=True, config=margin)

    def _has_trigger(self) -> bool:
        from regrasp.objects import get_category

        return get_category(self.pipeline.category).name == "spray_bottle"

    def use(self, io: RobotInterface, run: AgentRun, *, rng: np.random.Generator) -> None:
        """Use the object in the functional hand: pull the trigger, or tilt to pour.

        Raises:
            AgentFailure: ("motion") the pouring motion is not feasible.
        """
        self._run = run
        if self._has_trigger():
            io.set_index(self.fun, 1.0)
            io.wait(0.3)
            io.set_index(self.fun, self.config.index_rest)
            return
        assert run.perceived is not None and run.T_grasp_obj_functional is not None
        q = io.joint_positions(self.fun)
        T_grasp = self._grasp_pose(self.fun, q)
        T_obj = T_grasp @ run.T_grasp_obj_functional
        spout = T_obj[:3, 0].copy()
        spout[2] = 0.0
        if np.linalg.norm(spout) < 1e-6:
            raise AgentFailure("use_failed", "the spout points straight up or down: no pouring direction")
        spout /= np.linalg.norm(spout)
        centre = T_obj[:3, :3] @ run.perceived.mesh.centroid + T_obj[:3, 3]
        held = HeldObject(run.perceived.spheres, run.T_grasp_obj_functional, side=self.fun)
        last: AgentFailure | None = None
        # Tilted where it was handed over, a long spout may dip into the table or the torso: the can is then
        # raised and moved out in front first (the same tilt about the moved centre). Where none of those is
        # reachable and clear (5 of 90 cans held functionally: the tilted can in the forearm, or no IK), the
        # spout is tipped a little to either side as well, and the can moved farther out and up.
        tips = [(0.0, (0.0, 0.0, 0.0)), (0.0, (0.0, 0.0, 0.12)), (0.0, (0.1, 0.0, 0.12)), (0.0, (0.1, 0.0, 0.0)),
                (0.0, (-0.08, -0.08, 0.0)), (0.0, (0.0, -0.1, 0.1))]
        tips += [(side_deg, shift) for side_deg in (-30.0, 30.0)
                 for shift in ((0.0, 0.0, 0.0), (0.0, 0.0, 0.12), (0.1, 0.0, 0.12))]
        tips += [(0.0, (0.15, 0.0, 0.18)), (0.0, (0.1, -0.1, 0.18))]
        # The full tilt at any of them before a smaller one anywhere: a can tipped only 0.7 x 70 = 49 deg (its first
        # place's) settled 6 deg back in the hand, short of a pour (the watering can's default demo trial, 43 deg).
        for deg in (self.config.tilt_deg, 0.8 * self.config.tilt_deg, 0.7 * self.config.tilt_deg):
            for side_deg, shift in tips:
                heading = _axis_angle(np.array([0.0, 0.0, 1.0]), math.radians(side_deg)) @ spout
                axis = np.cross(np.array([0.0, 0.0, 1.0]), heading)  # turning about it by +angle tips the spout down
                R = _axis_angle(axis, math.radians(deg))
                moved = centre + np.asarray(shift)
                M = np.eye(4)
                M[:3, :3], M[:3, 3] = R, moved - R @ centre
                what = (f"pour ({deg:.0f} deg" + (f", {side_deg:+.0f} deg aside" if side_deg else "")
                        + (f", moved {np.round(shift, 2).tolist()} m)" if any(shift) else ")"))
                try:
                    q_tilt = self._ik_far(self.fun, M @ T_grasp, q, rng, "pouring tilt")
                    # The can's conservative sphere cover may already overlap the holding arm's forearm where
                    # the hand holds it now (can 5 @ 0: "motion start ... -32 mm (held object with the arms)"):
                    # the tilted pose itself must be clear, the way there no nearer than the start.
                    with run.timer("motion_planning"):
                        goal = check_path(self.world, {self.sup: self._q(io)[self.sup][None],
                                                       self.fun: q_tilt[None]}, held=held, config=self.config.motion)
                    if not goal.ok:
                        raise AgentFailure("use_failed", f"{what}: the tilted can collides: {goal.blocking}")
                    self._goto(io, run, {self.fun: q_tilt}, rng=rng, held=held, endpoint_contact=True, what=what)
                except AgentFailure as exc:
                    last = exc
                    continue
                io.wait(0.5)
                return
        raise AgentFailure("use_failed", f"no feasible pouring motion: {last}")


def _axis_angle(axis: FloatArray, angle: float) -> FloatArray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(angle * np.asarray(axis) / np.linalg.norm(axis)).as_matrix()


def _index_range(robot: Any, side: str) -> tuple[float, float]:
    from regrasp.robot.hands import Hand

    return Hand(robot, side).index_range()

