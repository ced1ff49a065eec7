"""One trial end to end: the simulated world, the autonomous regrasp, the ground-truth outcome.

:func:`run_trial` builds the world of a :class:`TrialSpec` (the novel instance lying on the table at the
protocol's yaw, :func:`regrasp.planning.scene.make_scene`), lets a :class:`RegraspAgent` do the whole
regrasp through a :class:`SimRobot` (camera frames and joint states only), then measures from ground
truth what the issue asks:

* ``grasp_success``: after the supportive hand has let go and gone home, the object is held by the
  functional hand alone, off the table, for ``hold_seconds``, moving less than ``hold_tolerance``
  relative to the hand;
* ``functional_success``: grasp success, and the hand within tolerance of the instance's ground-truth
  functional grasp: for a trigger, the index fingertip within ``trigger_tolerance`` of the trigger point;
  and the hand's orientation within ``angle_tolerance_deg`` of the functional grasp's; for a handle, the
  open hand placed within ``handle_tolerance`` and ``angle_tolerance_deg`` of the annotated grasp as its
  fingers start closing, and the handle still in the closed hand after the hold test: within
  ``handle_tolerance`` of the grasp centre along the bar, ``handle_across`` across it
  (:mod:`regrasp.episode.handle_metric`: where closing takes a handle depends on what holds the object
  meanwhile, so no closed-hand pose is a reference);
* ``functional_use``: the trigger turned through at least ``use_trigger_fraction`` of its range while
  held, or the object tilted by at least ``use_tilt_deg`` without dropping.
"""

from __future__ import annotations

import logging
import math
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from regrasp.config import option
from regrasp.episode.agent import AgentConfig, AgentFailure, AgentRun, RegraspAgent
from regrasp.episode.handle_metric import handle_errors, placement_errors, pose_angle_deg
from regrasp.episode.outcome import TrialOutcome, TrialSpec
from regrasp.episode.pipeline import PipelineConfig, RegraspPipeline
from regrasp.errors import AnnotationError, MeshError, RegraspError, UnknownNameError
from regrasp.geometry.transforms import invert
from regrasp.sim.world import SimConfig, SimWorld
from regrasp.typing import Pose

__all__ = ["EpisodeConfig", "run_trial", "load_instance"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EpisodeConfig:
    """Options of a trial: the pipeline, the agent, the world and the success criteria."""

    hold_seconds: float = option(2.0, "Hold test: seconds the functional hand alone holds the object.")
    hold_tolerance: float = option(0.01, "Hold test: largest motion of the object relative to the hand (m).")
    trigger_tolerance: float = option(0.015, "Functional grasp: index fingertip to the trigger point at most (m).")
    handle_tolerance: float = option(0.02, "Functional grasp of a handle: the open hand placed at most this far from "
                                     "the annotated grasp as it starts closing, and the closed hand's grasp centre at "
                                     "most this far from it along the bar (m).")
    handle_across: float = option(0.05, "Functional grasp of a handle: the annotated grasp point at most this far "
                                  "from the closed hand's grasp centre across the bar (m): still in the fingers.")
    angle_tolerance_deg: float = option(20.0, "Functional grasp: hand orientation error at most (deg).")
    use_trigger_fraction: float = option(0.5, "Use: fraction of the trigger's range it must turn through.")
    use_tilt_deg: float = option(45.0, "Use: tilt of a can or mug at least (deg).")
    pictures: bool = option(True, "Write a picture per stage into the trial's folder.")
    video: bool = option(False, "Record the episode from the overview camera (mp4, or gif without ffmpeg).")
    video_fps: float = option(12.0, "Video frame rate (frames per simulated second).")
    pipeline: PipelineConfig = field(default_factory=PipelineConfig, metadata={"cli": False, "help": "pipeline"})
    agent: AgentConfig = field(default_factory=AgentConfig, metadata={"cli": False, "help": "agent"})
    sim: SimConfig = field(default_factory=SimConfig, metadata={"cli": False, "help": "world"})


_PIPELINES: dict[tuple[str, PipelineConfig], RegraspPipeline] = {}

#: An object whose origin ends this far (m) below where it lay on the table has fallen off it (metric ``off_table``).
OFF_TABLE_DROP = 0.2


def _pipeline(category: str, config: PipelineConfig) -> RegraspPipeline:
    """The pipeline of a category, built once per process (network, shape space, planning world)."""
    from regrasp.robot.model import RobotModel

    key = (category, config)
    if key not in _PIPELINES:
        pipeline = RegraspPipeline(RobotModel.default(), category, config)
        pipeline.warm_up()
        _PIPELINES[key] = pipeline
    return _PIPELINES[key]


def load_instance(spec: TrialSpec) -> Any:
    """Return the spec's object instance (generated test instance, or loaded from its objects JSON file).

    Raises:
        UnknownNameError: unknown category. MeshError, AnnotationError: a broken file.
    """
    from regrasp.objects import get_category

    if spec.instance_path:
        from regrasp.objects.annotation import load_instance as load

        inst = load(spec.instance_path)
        if inst.category != spec.category:
            raise AnnotationError(spec.instance_path, expected=f"an instance of {spec.category!r}",
                                  got=repr(inst.category))
        return inst
    return get_category(spec.category).generate(spec.instance_seed)


def release_metrics(T_grasp_obj_before: Pose, T_world_grasp: Pose, T_world_obj: Pose) -> dict[str, float]:
    """Ground-truth measures of a handover's release, for failure analysis (the supportive hand just opened).

    ``release_turn_deg`` / ``release_shift_mm``: how far the object turned and moved in the functional hand's
    grasp frame as the supportive hand let go (``T_grasp_obj_before``: that pose before; ``T_world_grasp``,
    ``T_world_obj``: the hand's and the object's poses after); ``release_bar_slope``: ``|y_z|`` of the functional
    grasp frame, the sine of the handle bar's angle to the horizontal (along a steep bar only the grip's friction
    holds the object); ``release_approach_z``: the z component of the hand's approach (+1: from below). The
    monitor adds ``release_held``: 1 where the functional hand still touches the object after the release.
    """
    T_after = invert(T_world_grasp) @ T_world_obj
    return {"release_turn_deg": pose_angle_deg(T_grasp_obj_before[:3, :3], T_after[:3, :3]),
            "release_shift_mm": 1000.0 * float(np.linalg.norm(T_after[:3, 3] - T_grasp_obj_before[:3, 3])),
            "release_bar_slope": float(abs(T_world_grasp[2, 1]) / np.linalg.norm(T_world_grasp[:3, 1])),
            "release_approach_z": float(T_world_grasp[2, 2] / np.linalg.norm(T_world_grasp[:3, 2]))}


class _Monitor:
    """Ground-truth measurements and overview snapshots after every action (the agent never sees them)."""

    def __init__(self, world: SimWorld, sup_side: str, fun_side: str, *, pictures: bool) -> None:
        self.world = world
        self.sup = sup_side
        self.fun = fun_side
        self.pictures = pictures
        self.snapshots: dict[str, np.ndarray] = {}
        self.max_trigger = 0.0
        self.max_tilt = 0.0
        self.use_started: Pose | None = None
        self.dropped_in_use = False
        self.placement: Pose | None = None  # T_grasp_obj of the functional hand as its fingers start closing
        self.release: dict[str, float] = {}  # the handover's release, see release_metrics
        self.grip: dict[str, float] = {}  # the functional hand's last close, see __call__
        self._fun_closed = False  # the functional hand closed on its grip and not opened since
        self._before: Pose | None = None

    def snap(self, name: str, *, close_up: bool = False) -> None:
        """Take an overview picture (or a close-up of the functional hand) named ``name``."""
        if not self.pictures:
            return
        if not close_up:
            self.snapshots[name] = self.world.render_view()
            return
        from regrasp.sim.render import look_at

        centre = self.world.robot.T_world_grasp(self.world.data, self.fun)[:3, 3]
        eye = centre + np.array([0.35, -0.25, 0.12])  # in front of the robot, on the functional hand's side
        self.snapshots[name] = self.world.render_view(T_world_cam=look_at(eye, centre))

    def __call__(self, label: str = "") -> None:
        w = self.world
        # The supportive hand opening while the functional hand is closed on its grip: the handover's release
        # (an object that falls out as the fingers open counts too: it is measured where it then is).
        if label == f"hand:{self.sup}:open" and self._fun_closed and self._before is not None:
            self.release = release_metrics(self._before, w.robot.T_world_grasp(w.data, self.fun), w.T_world_obj_true())
            self.release["release_held"] = float(w.touching(self.fun))
        if label.startswith(f"hand:{self.fun}:"):
            self._fun_closed = label == f"hand:{self.fun}:targets"
        # The functional hand closes on explicit targets (the agent's grip) and only then: the object in its
        # grasp frame after the action before is where the open hand was placed.
        if label == f"hand:{self.fun}:targets":
            self.placement = self._before
            # How hard the closed fingers press on the object, and on the supportive hand: fingers that closed on
            # the supportive gripper (reaching round a handle next to it) hold the object by little or nothing.
            self.grip = {"grip_force_n": w.hand_object_force(self.fun), "grip_hands_force_n": w.hands_force()}
        else:
            self._before = invert(w.robot.T_world_grasp(w.data, self.fun)) @ w.T_world_obj_true()
        if label == f"hand:{self.sup}:close" and "supportive_grasp" not in self.snapshots:
            self.snap("supportive_grasp")
        if self.use_started is None:
            return
        held = w.touching(self.fun) and not w.on_table()
        if not held:
            self.dropped_in_use = True
            return
        if w.has_trigger:
            f = w.trigger_fraction()
            if f > self.max_trigger:
                self.max_trigger = f
                self.snap("use", close_up=True)
        tilt = pose_angle_deg(self.use_started[:3, :3], w.T_world_obj_true()[:3, :3])
        if not w.has_trigger and tilt > self.max_tilt:
            self.max_tilt = tilt
            self.snap("use", close_up=True)


def _place_stably(world: SimWorld, T_world_obj: Pose, *, tries: int = 6, tolerance: float = 0.02) -> Pose:
    """Let the object come to rest; where it rolled away from its place, put it back there as it lay and again.

    The protocol's pose (on its side, functional approach up) is not a resting pose of every object: a
    watering can rolls over its handle, a spray bottle onto its trigger side, some as far as the table's
    edge. Rolled and moved back to the protocol's position (same orientation, the resting one), the
    object rests where the protocol placed it; that resting pose is the trial's ground truth.
    """
    from scipy.spatial.transform import Rotation

    table_z = float(world.robot.description.table_height)
    verts = np.asarray(world.instance.mesh.vertices)
    centre = verts.mean(axis=0)
    world.settle_object()
    for k in range(tries):
        T = world.T_world_obj_true()
        if float(np.linalg.norm(T_world_obj[:2, 3] - T[:2, 3])) <= tolerance and world.on_table():
            break
        if float((verts @ T[:3, :3].T + T[:3, 3])[:, 2].min()) < table_z - 0.01:
            # It rolled off the table and tumbled: its pose there is no resting pose on the table. The
            # protocol's pose rolled about the object's own axis instead (a can then rests on its handle).
            R = Rotation.from_rotvec([0.0, 0.0, (k + 1) * math.pi / 3.0]).as_matrix()
            M = np.eye(4)
            M[:3, :3], M[:3, 3] = R, centre - R @ centre
            T = T_world_obj @ M
        T[:2, 3] = T_world_obj[:2, 3]
        # Lowest point a hair above the table, so that it settles rather than starts in contact.
        T[2, 3] += table_z + 0.002 - float((verts @ T[:3, :3].T + T[:3, 3])[:, 2].min())
        world.set_object_pose(T)
        world.settle_object()
    return world.T_world_obj_true()


def _hold_test(world: SimWorld, fun: str, sup: str, seconds: float) -> tuple[bool, float, str]:
    """Return (held, largest motion relative to the hand (m), why not)."""
    robot = world.robot
    T0 = invert(robot.T_world_grasp(world.data, fun)) @ world.T_world_obj_true()
    worst = 0.0
    steps = max(1, int(round(seconds / 0.1)))
    for _ in range(steps):
        world.step(0.1)
        T = invert(robot.T_world_grasp(world.data, fun)) @ world.T_world_obj_true()
        worst = max(worst, float(np.linalg.norm(T[:3, 3] - T0[:3, 3])))
        if world.on_table():
            return False, worst, "the object is on the table"
        if not world.touching(fun):
            return False, worst, "the functional hand lost the object"
    if world.touching(sup):
        return False, worst, "the supportive hand still touches the object"
    return True, worst, ""


def _functional_errors(world: SimWorld, instance: Any, fun: str, T_grasp_obj_held: Pose | None = None,
                       placement: Pose | None = None) -> dict[str, float]:
    """Position and orientation errors of the functional hand against the instance's ground truth.

    ``functional_*``: the closed hand now against the annotated grasp (where the open hand goes).
    ``placement_*`` (with ``placement``, the object in the hand's grasp frame as its fingers started
    closing) and ``handle_*`` (the handle in the closed hand): :mod:`regrasp.episode.handle_metric`.
    ``held_*`` (with ``T_grasp_obj_held``, see :mod:`regrasp.episode.reference`): the object in the hand's
    grasp frame against where a hand closed at the annotated grasp on a free object holds it (the annotated
    grasp origin's distance, and the angle); reported for comparison with earlier evaluations.
    """
    from regrasp.robot.hands import Hand

    T_obj = world.T_world_obj_true()
    T_true = T_obj @ instance.T_obj_functional
    T_hand = world.robot.T_world_grasp(world.data, fun)
    out = {"functional_angle_deg": pose_angle_deg(T_true[:3, :3], T_hand[:3, :3]),
           "functional_centre_mm": 1000.0 * float(np.linalg.norm(T_true[:3, 3] - T_hand[:3, 3]))}
    if placement is not None:
        out["placement_centre_mm"], out["placement_angle_deg"] = placement_errors(placement, instance.T_obj_functional)
    if instance.trigger is None:
        h = handle_errors(invert(T_hand) @ T_obj, instance.T_obj_functional)
        out["handle_along_mm"], out["handle_across_mm"], out["handle_axis_deg"] = h.along_mm, h.across_mm, h.axis_deg
    if T_grasp_obj_held is not None:
        T_now = invert(T_hand) @ T_obj
        origin = np.append(instance.T_obj_functional[:3, 3], 1.0)
        out["held_centre_mm"] = 1000.0 * float(np.linalg.norm((T_now @ origin - T_grasp_obj_held @ origin)[:3]))
        out["held_angle_deg"] = pose_angle_deg(T_now[:3, :3], T_grasp_obj_held[:3, :3])
    if instance.trigger is not None:
        hand = Hand(world.robot, fun)
        names = list(hand.description.fingertip_sites)
        tips = hand.fingertip_positions(world.data)
        index = next(i for i, n in enumerate(names) if "index" in n)
        point = T_obj[:3, :3] @ instance.functional_point + T_obj[:3, 3]
        out["index_to_trigger_mm"] = 1000.0 * float(np.linalg.norm(tips[index] - point))
        # Where the fingertip misses, in the annotated functional grasp's frame (x toward the fingertips,
        # y from the index toward the little finger, z the approach): the direction a miss has is the
        # diagnosis (too high or low on the trigger, too shallow or deep).
        offset = T_true[:3, :3].T @ (tips[index] - point)
        for axis, value in zip("xyz", offset, strict=True):
            out[f"index_offset_{axis}_mm"] = 1000.0 * float(value)
    return out


_HELD: dict[tuple[str, str, int], Pose] = {}


def _held_reference(pipeline: RegraspPipeline, instance: Any, fun: str) -> Pose:
    """The instance's annotated grasp as the closed functional hand holds it (computed once per process)."""
    from regrasp.episode.reference import held_reference

    key = (pipeline.category, instance.id, len(instance.mesh.vertices))
    if key not in _HELD:
        close = dict(pipeline.robot.arm(fun).hand.close)
        _HELD[key] = held_reference(pipeline.robot, pipeline.world, instance, fun, close=close)
    return _HELD[key]


def run_trial(spec: TrialSpec, out_dir: Path | str | None = None, config: EpisodeConfig | None = None) -> TrialOutcome:
    """Run one trial and return its outcome; with ``out_dir``, write its pictures (and video) there.

    Never raises for a failed trial: bad input (unknown category, broken mesh) and pipeline failures
    end the trial with their ``failure_reason``; an unexpected exception is reported as "error" with
    its traceback in ``detail``.
    """
    cfg = config or EpisodeConfig()
    t_wall = time.perf_counter()
    out = TrialOutcome(spec=spec)
    folder = Path(out_dir) if out_dir is not None else None
    try:
        instance = load_instance(spec)
    except (UnknownNameError, MeshError, AnnotationError, OSError, ValueError) as exc:
        out.failure_reason, out.detail = "invalid_input", f"{type(exc).__name__}: {exc}"
        out.wall_seconds = time.perf_counter() - t_wall
        return out
    out.instance_id = instance.id
    world: SimWorld | None = None
    pipeline: RegraspPipeline | None = None
    monitor: _Monitor | None = None
    run = AgentRun()
    try:
        from regrasp.planning.feasibility import WorldConfig
        from regrasp.planning.scene import make_scene

        rng = np.random.default_rng(spec.seed)
        scene = make_scene(instance.mesh, instance.T_obj_functional, spec.yaw_deg, rng, name=instance.id)
        pipeline = _pipeline(spec.category, cfg.pipeline)
        world = SimWorld.build(pipeline.robot, instance, scene.T_world_obj, config=cfg.sim)
        T_world_obj_rest = _place_stably(world, scene.T_world_obj)
        if cfg.video:
            world.start_recording(cfg.video_fps)
        from regrasp.episode.simrobot import SimRobot

        sup, fun = pipeline.world.support_side, pipeline.world.functional_side
        monitor = _Monitor(world, sup, fun, pictures=folder is not None and cfg.pictures)
        io = SimRobot(world, pipeline.robot, closed_posture=pipeline.world.hand_qpos,
                      closed_fraction=WorldConfig().support_closure, monitor=monitor)
        agent = RegraspAgent(pipeline, cfg.agent)
        try:
            agent.regrasp(io, rng=rng, run=run)
        except AgentFailure as exc:
            out.failure_reason, out.detail = exc.reason, exc.detail
        if run.perceptions:  # how far the first perception and registration were off (failure analysis)
            first = run.perceptions[0]  # a retry sees the object where the failed attempt left it
            T_est = first.T_world_obj @ pipeline.functional_transfer(first.fit).T_obj_functional  # without the aim
            T_gt = T_world_obj_rest @ instance.T_obj_functional
            out.metrics["perceived_functional_mm"] = 1000.0 * float(np.linalg.norm(T_est[:3, 3] - T_gt[:3, 3]))
            out.metrics["perceived_functional_deg"] = pose_angle_deg(T_est[:3, :3], T_gt[:3, :3])
        if run.functional_closure is not None:
            out.metrics["functional_closure"] = run.functional_closure
        out.metrics.update(monitor.release)
        out.metrics.update(monitor.grip)
        if out.detail == "":
            monitor.snap("functional_grasp")
            monitor.snap("functional_grasp_close", close_up=True)
            held, slip, why = _hold_test(world, fun, sup, cfg.hold_seconds)
            out.metrics["hold_slip_mm"] = 1000.0 * slip
            out.grasp_success = held
            T_held = None if instance.trigger is not None else _held_reference(pipeline, instance, fun)
            errs = _functional_errors(world, instance, fun, T_held, monitor.placement)
            out.metrics.update(errs)
            if not held:
                out.failure_reason, out.detail = "drop", why
            else:
                if instance.trigger is not None:
                    ok = (errs["index_to_trigger_mm"] <= 1000 * cfg.trigger_tolerance
                          and errs["functional_angle_deg"] <= cfg.angle_tolerance_deg)
                else:  # the placement against the annotation, and the handle still in the hand (handle_metric)
                    ok = ("placement_centre_mm" in errs
                          and errs["placement_centre_mm"] <= 1000 * cfg.handle_tolerance
                          and errs["placement_angle_deg"] <= cfg.angle_tolerance_deg
                          and errs["handle_along_mm"] <= 1000 * cfg.handle_tolerance
                          and errs["handle_across_mm"] <= 1000 * cfg.handle_across)
                out.functional_success = ok
                if not out.functional_success:
                    out.failure_reason = "functional_miss"
                    out.detail = ", ".join(f"{k} {v:.1f}" for k, v in errs.items())
                monitor.use_started = world.T_world_obj_true()
                use_error = ""
                try:
                    agent.use(io, run, rng=rng)
                except AgentFailure as exc:
                    use_error = exc.detail
                    if out.functional_success:
                        out.failure_reason, out.detail = exc.reason, exc.detail
                monitor()
                if instance.trigger is not None:
                    used = monitor.max_trigger >= cfg.use_trigger_fraction
                    out.metrics["trigger_fraction"] = monitor.max_trigger
                else:
                    used = monitor.max_tilt >= cfg.use_tilt_deg
                    out.metrics["tilt_deg"] = monitor.max_tilt
                out.functional_use = used and not monitor.dropped_in_use
                if out.functional_success and not out.functional_use:
                    out.failure_reason = "use_failed"
                    out.detail = (f"trigger {monitor.max_trigger:.2f} of its range" if instance.trigger is not None
                                  else f"tilt {monitor.max_tilt:.0f} deg") + (
                        ", dropped" if monitor.dropped_in_use else "") + (f" ({use_error})" if use_error else "")
                if out.functional_success and out.functional_use:
                    out.failure_reason = "none"
        # An object knocked or dropped off the table: the agent then sees nothing ("perception"), the cause is earlier.
        out.metrics["off_table"] = float(world.T_world_obj_true()[2, 3] < T_world_obj_rest[2, 3] - OFF_TABLE_DROP)
    except RegraspError as exc:
        out.failure_reason, out.detail = "invalid_input", f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # a bug: keep the trial's record, say what happened
        out.failure_reason = "error"
        out.detail = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=6)}"
        _log.exception("trial %s failed with an unexpected error", spec.key)
    out.retries, out.retry_log = run.retries, list(run.retry_log)
    out.timings = dict(run.timer.seconds)
    out.timings["pipeline"] = out.pipeline_seconds
    if world is not None:
        out.sim_seconds = world.time
        if folder is not None and cfg.pictures and pipeline is not None and monitor is not None:
            from regrasp.episode.pictures import write_pictures

            try:
                out.pictures = write_pictures(folder, world, run, monitor.snapshots, pipeline)
                if cfg.video:
                    from regrasp.sim.video import write_video

                    frames = world.stop_recording()
                    if frames:
                        out.pictures["video"] = write_video(frames, folder / "episode.mp4", fps=cfg.video_fps).name
            except Exception:  # pictures must never cost a trial its outcome
                _log.exception("pictures of trial %s failed", spec.key)
        world.close()
    out.wall_seconds = time.perf_counter() - t_wall
    return out
