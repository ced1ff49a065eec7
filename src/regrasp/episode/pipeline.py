"""The regrasp pipeline's computations (paper Fig. 3), from sensor data to plans; no robot motion here.

:class:`RegraspPipeline` holds what is built once per robot and category (the perception network,
the category's shape space, the planning world and its pose pools) and offers one call per stage
of the paper, each timed under its Table II row (:data:`regrasp.episode.outcome.TABLE_II_STAGES`):

* :meth:`perceive` -- segmentation and class-level pose from an RGB-D frame (IV), ICP on the
  canonical model, then shape-space registration (V-A) carrying the functional grasp onto the instance;
* :meth:`plan_initial` -- supportive grasps (V-B) on the registered mesh, the handover search
  (Algorithm 1, V-C) and the observation pose (V-D);
* :meth:`correct_in_hand` -- the in-hand pose correction from a view at the observation pose and the
  handover re-solved for the measured grasp (V-D).

It sees only what a real robot has: camera frames (with the camera pose from its own kinematics), its
joint states, the category name and its own model of the static world (the table height is part of
the robot description). Ground truth never enters.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, TypeVar, cast

import numpy as np
import trimesh

from regrasp.config import option
from regrasp.errors import (
    ArtifactError,
    ConfigError,
    NoDetectionError,
    PerceptionError,
    RegistrationError,
    TooFewPointsError,
    UnknownNameError,
)
from regrasp.geometry.transforms import check_pose, invert
from regrasp.grasping.grasp import Grasp
from regrasp.grasping.gripper import SupportGripper
from regrasp.grasping.support import SupportGraspResult
from regrasp.perception.detector import Detection
from regrasp.perception.frame import RGBDFrame
from regrasp.perception.inhand import InHandResult
from regrasp.planning.feasibility import ObjectSpheres, PlanningWorld
from regrasp.planning.plan import HandoverPlan, ViewPose
from regrasp.planning.reposition import RepositionConfig, RepositionPlan, TableTop, plan_reposition
from regrasp.robot.model import RobotModel
from regrasp.shape.registration import FunctionalTransfer, ShapeFit
from regrasp.typing import FloatArray, Pose

__all__ = ["PipelineConfig", "Perceived", "InitialPlan", "InHandCorrection", "RegraspPipeline", "StageTimer",
           "trigger_aim_pose"]


@dataclass(frozen=True)
class PipelineConfig:
    """Options of the pipeline's computations."""

    detector: str = option("auto", "Object detector: the network, the classical baseline, or the network with the "
                           "classical one as fallback when it finds nothing.", choices=("auto", "network", "classical"))
    weights: str = option("", "Perception network weights (safetensors); empty: the shipped model.")
    min_icp_inliers: float = option(0.5, "A detection whose ICP inlier fraction is below this counts as failed and the "
                                    "fallback detector is tried (auto).")
    detector_choice: bool = option(
        True, "auto, where the network's detection fails min_icp_inliers: the network's detection is registered "
        "as well as the fallback's, and the registration the view contradicts least (free space) is kept; off: "
        "the fallback's alone. On the first views of the 90 trials per category (registered functional grasp "
        "within 25 mm / 20 deg of the truth): watering cans 73 -> 75, spray bottles 84 -> 85, mugs 45 -> 47, none "
        "lost; an extra registration where the network fails the test (43, 13 and 17 of the 90 views).")
    table_margin: float = option(0.006, "Observed points lower than this above the table plane are dropped (m).")
    support_separation: float = option(0.04, "Supportive grasp centres at least this far from the functional grasp "
                                       "(m; the handover search's min_grasp_separation: 0.06 left a lying mug no "
                                       "grasp in 4 of 30 scenes).")
    support_preshape_margin: float = option(
        0.035, "The supportive hand opens this much wider than a grasp's width before closing; the sampler checks "
        "the fingers' descent at that opening. Perception errors of 1-1.5 cm put a finger on top of the object "
        "with 0.02 (a third of the spray bottles' supportive grasps closed on nothing).")
    registration_candidates: int = option(
        0, "Pose hypotheses (the most consistent turns of the detected pose) registered; the lowest cost wins. 0: "
        "per category (REGISTRATION_CANDIDATES: the spray bottle 2, others 4). On 16 watering-can trials the best "
        "two left 8 with spout and handle swapped, all four half turns 1 (and 5 of all 90); on 30 spray-bottle views "
        "two gave the same fit as four 29 times and a better one once (four: a 178-degree flip of lower cost), in "
        "half the time.")
    plan_resamples: int = option(
        2, "plan_initial without a supportive grasp, a handover or a view pose samples and searches again from a fresh "
        "stream, up to this many times (bench plan --resample, ground-truth shapes, 90 scenes each: settled mugs 55 -> "
        "61, spray bottles 82 -> 83, watering cans 81 -> 82; at the protocol's pose 71 -> 80, 89 -> 90, 77 -> 82); "
        "0: none.")
    handover_retry_factor: int = option(
        4, "A handover search that finds no feasible candidate is run once more with this many times the transforms "
        "per grasp (1: no retry); it costs time only where the first search failed.")
    trigger_aim: tuple[float, float, float, float, float, float] = option(
        (0.0, 0.004, 0.0, 0.0, 0.0, 0.0),
        "Where the functional hand aims relative to a trigger grasp carried onto the instance, in its grasp frame: "
        "x, y, z (m), then turns about x, y, z (deg). Closing, the hand sweeps the grip about 3 cm toward the wrist, "
        "and the index finger then hooks the trigger over a lopsided band of hand placements (on a novel bottle, "
        "object free: y -2..+14 mm, x -9..+20 mm, about x -10..+8 deg; regrasp.episode.reference.trigger_hook). "
        "(0.005, 0.005, -0.003, -4, 0, 0) centres that band and, with the earlier supportive grasps, turned 6 of 9 "
        "unpulled triggers into pulled ones; with the reach-tested supportive grasps it made the handed-over bottle "
        "drop (29 trials: 16 functional successes against 24 with no aim). The default moves the hand 4 mm along y "
        "only (toward the little finger, down the grip): the annotation lies at the band's lower y edge, and of 90 "
        "novel bottles the 8 with the trigger unpulled had the index fingertip 5-8 mm above the trigger point "
        "(those pulled: 1-4 mm); with the 4 mm, 6 of 6 such trials and 4 of 4 pulled ones pulled.",
        cli=False)
    handle_aim: tuple[float, float, float, float, float, float] = option(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        "Where the functional hand aims relative to a handle grasp (a category without a trigger) carried onto the "
        "instance, in its grasp frame: x, y, z (m), then turns about x, y, z (deg); z is the approach, toward the "
        "bar. Closing on a bar deeper than the finger's wrap centre, the fingertips push it away (a can turned in "
        "the supportive gripper and fell); 8 mm deeper on 30 watering cans at yaw 0 gave 8 grasps / 3 functional "
        "against 8 / 4 without, so the default is the annotation.", cli=False)
    functional_rotation: str = option(
        "auto", "How the canonical functional grasp turns onto the instance (ShapeFit.transfer_functional): with the "
        "surface around it, with the field's averaged Jacobian, or auto: the Jacobian for a trigger grasp, the "
        "surface for a handle. On the same novel spray bottles the surface rule (better on bench shape: 1.5 against "
        "1.9 deg median) left 46 of 68 trials functional against 54 with the Jacobian, and 8 of 8 surface failures "
        "rerun with the Jacobian succeeded; on watering cans the surface rule held 14 of the 14 trials it held, the "
        "Jacobian 7 of them.", choices=("auto", "surface", "jacobian"))
    inhand_consistency: bool = option(
        True, "In-hand ICP from turned copies of the expected pose (12 about the standing axis, 6 about the others), "
        "the winner by fit less free-space violations; off: the best fit of the in-hand refinement's own "
        "hypotheses. On 12 can and mug trials it chose better twice (mugs 61 -> 4 mm, 175 -> 11 deg), worse once "
        "(a can 17 -> 206 mm) and the same 9 times.")
    inhand_turn_prior: float = option(
        0.07, "In-hand ICP ranking (inhand_consistency): a turned copy's score loses this much per half turn away "
        "from the expected pose (the first view's, carried by the grasp). Where the gripper hides a can's spout, "
        "fit and free space tie between the can and the can turned about its axis: of 27 in-hand measurements "
        "of 20 novel watering cans, the ranking without it left 20 within 30 deg of the truth, with 0.07 22 (two "
        "turned-round picks kept as expected, no first-view flip left undone), with 0.1 22 (one undone), 0.4 24 "
        "(one undone); on 9 mug measurements 0.07 chose as 0 did, 0.4 worse twice. It stays below the 0.076 by "
        "which a mug's handle, in clear view, tells the true pose from the half-turned one.")
    inhand_registration: bool = option(
        False, "After the in-hand ICP, register the shape space again to the in-hand view. Off: on 12 can and mug "
        "trials it helped where the in-hand ICP was poor (a mug handle 12 -> 1 mm, a can 39 -> 23 mm of functional "
        "grasp error) and hurt where it was good (a can 2 -> 11 mm and 14 -> 41 mm, a mug 4 -> 18 mm): 3 better, "
        "5 worse.")
    inhand_registration_max_shift: float = option(
        0.03, "The in-hand registration is kept only if it moves the functional grasp at most this far (m) from "
        "where the in-hand ICP put it.")
    handle_centring: bool = option(
        True, "After the in-hand ICP, move a handle grasp (a category without a trigger) along its bar to where the "
        "in-hand view shows the bar (regrasp.perception.handle_centre): the registration places the handle's "
        "middle poorly along the bar, and on the watering cans of an evaluation the open hand reached the "
        "handle 14-30 mm from it on most misses.")
    workers: int = option(
        1, "Threads that register the pose candidates and run the in-hand ICP turns side by side (1: one after "
        "the other; the results are the same). On the idle 2-core machine two threads gained nothing (the demo "
        "trial's registration 0.90 and 1.04 s against 0.79 and 0.77 s on one: the GIL), on a loaded one they "
        "only took a larger share of the cores (four registrations 1.1-2.6 s against 2.3-4.6 s).")
    threads: int = option(1, "torch threads of the network (on 2 loaded cores 1 thread took 0.23 s per frame, 2 "
                          "threads 1.13 s: the other core runs the simulation or a second trial; bench perceive).")
    reposition: RepositionConfig = field(default_factory=RepositionConfig,
                                         metadata={"cli": False, "help": "moving the object where no supportive "
                                                   "grasp can be handed over (regrasp.planning.reposition)"})


#: Registration candidates per category where PipelineConfig.registration_candidates is 0 (others: 4).
REGISTRATION_CANDIDATES = {"spray_bottle": 2}

#: Supportive sampler rules per category (:class:`regrasp.grasping.support.SupportSamplerConfig` fields). Thin parts
#: and fragile closures are left to the sampler's fallback: of 24 supportive grasps traced in spray and can trials,
#: 7 of 7 on parts 2-3 cm wide and 4 of 4 in force closure under at most 2 of 8 pose perturbations closed on
#: nothing, and the push left the re-plan without a grasp. On spray bottles (bench plan --rest, 90 scenes) they
#: planned 0.911 against 0.900 and two failed trials (21 @ +45, 22 @ -45) became functional. On watering cans
#: (their handle and spout, 1.7-3.5 cm) the planning benchmark alone spoke against the rule (bench plan --rest: 0.856
#: against 0.889), the trials for it: of 87 first supportive grasps of a 90-trial evaluation, those on thin parts
#: lifted the can in 10 of 22 (and it then swung in the gripper, 6 functional), those on its body in 50 of 65 (33
#: functional). With the rule, in two evaluations of 90 trials each (--seed 0 and 1), the functional hand held the
#: can 89 against 81 times and poured 87 against 77, functionally 76 against 75 times (drops at the release now
#: take most of what the supportive grasp no longer loses).
SUPPORT_RULES: dict[str, dict[str, Any]] = {"spray_bottle": {"min_part_width": 0.035, "min_closure_rate": 0.5},
                                           "watering_can": {"min_part_width": 0.04}}


def trigger_aim_pose(aim: tuple[float, ...]) -> Pose:
    """Return the (4, 4) offset T_functional_aim of :attr:`PipelineConfig.trigger_aim` (x, y, z m; x, y, z deg)."""
    from scipy.spatial.transform import Rotation

    values = np.asarray(aim, dtype=np.float64)
    if values.shape != (6,) or not np.all(np.isfinite(values)):
        raise ConfigError("trigger_aim", expected="six finite numbers: x, y, z (m), turns about x, y, z (deg)",
                          got=repr(aim))
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", values[3:], degrees=True).as_matrix()
    T[:3, 3] = values[:3]
    return T


_F = TypeVar("_F", bound=Callable[..., Any])
_T = TypeVar("_T")


def _one_blas_thread(func: _F) -> _F:
    """Run ``func`` with BLAS single-threaded.

    The pipeline's solves are small (L-BFGS on a few dozen parameters, 3x3 and 600x40 products): a
    multi-threaded BLAS spends more time waking its threads than computing, and far more on a loaded
    machine (shape registration: 1.5-4.5 s with two BLAS threads, 0.5-1.1 s with one, same results).
    """
    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return func(*args, **kwargs)

    return cast(_F, wrapper)


class StageTimer:
    """Accumulates compute seconds per named stage (several calls of one stage add up)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def add(self, stage: str, seconds: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + float(seconds)

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(stage, time.perf_counter() - t0)


@dataclass(frozen=True, eq=False)
class Perceived:
    """The object as the pipeline believes it is after perception and registration.

    Attributes:
        detection: the detection (mask, points, rigid pose).
        fit: the shape-space fit.
        mesh: the registered (deformed) mesh in the fitted object frame.
        T_world_obj: (4, 4) the fitted object pose on the table.
        T_obj_functional: (4, 4) the functional grasp carried onto the instance (fitted object frame), with
            the aim of a trigger grasp (:attr:`PipelineConfig.trigger_aim`) applied: where the hand goes.
        spheres: the registered mesh's sphere cover for collision checks.
        model_points: (M, 3) surface samples of the registered mesh (object frame) for the in-hand ICP.
        detector: which detector found it ("network" or "classical").
    """

    detection: Detection
    fit: ShapeFit
    mesh: trimesh.Trimesh
    T_world_obj: Pose
    T_obj_functional: Pose
    spheres: ObjectSpheres
    model_points: FloatArray
    detector: str


@dataclass(frozen=True, eq=False)
class InitialPlan:
    """Supportive grasps, the handover plan and the observation pose for the object on the table."""

    support: SupportGraspResult
    grasps: list[Grasp]
    handover: HandoverPlan
    view: ViewPose


@dataclass(frozen=True, eq=False)
class InHandCorrection:
    """The measured in-hand pose and the handover re-solved for it.

    Attributes:
        measurement: the in-hand ICP result.
        T_grasp_obj: (4, 4) the object's measured pose in the supportive grasp frame.
        grasp: the supportive grasp as measured (object frame).
        handover: the re-solved handover plan (its initial pose is the observation pose).
    """

    measurement: InHandResult
    T_grasp_obj: Pose
    grasp: Grasp
    handover: HandoverPlan


def _on_table(fit: ShapeFit, table_z: float, *, reach: float = 0.02) -> ShapeFit:
    """Return the fit moved vertically so that its mesh rests on the table (unless it floats ``reach`` above it).

    Registration leaves the object a few millimetres into or above the table (noise, the partial view);
    it lies on the table, and the grasp sampler's table plane and the collision checks need it there.
    """
    import dataclasses

    low = float((fit.mesh.vertices @ fit.T_world_obj[2, :3] + fit.T_world_obj[2, 3]).min())
    if low - table_z > reach:  # floating well above the table: leave it (the caller's checks will judge)
        return fit
    T = fit.T_world_obj.copy()
    T[2, 3] += table_z - low + 1e-4
    return dataclasses.replace(fit, T_world_obj=T)


@dataclass
class RegraspPipeline:
    """The pipeline's models for one robot and category (see the module docstring).

    Args:
        robot: the robot model.
        category: the object category (its shape space and canonical model are built on first use).
        config: options.
    """

    robot: RobotModel
    category: str
    config: PipelineConfig = field(default_factory=PipelineConfig)

    def __post_init__(self) -> None:
        from regrasp.objects import get_category
        from regrasp.planning.handover import HandoverConfig, pose_pool
        from regrasp.shape.space import ShapeSpace

        category = get_category(self.category)  # UnknownNameError with the known names
        if self.config.workers < 1:
            raise ConfigError("workers", expected="at least 1 thread", got=str(self.config.workers))
        if self.config.registration_candidates < 0:
            raise ConfigError("registration_candidates", expected="0 (per category) or at least 1 hypothesis",
                              got=str(self.config.registration_candidates))
        self._trigger = category.canonical.trigger is not None
        self._aim = trigger_aim_pose(self.config.trigger_aim if category.canonical.trigger is not None
                                     else self.config.handle_aim)
        self.world = PlanningWorld.for_robot(self.robot)
        self.handover_config = HandoverConfig(min_grasp_separation=self.config.support_separation)
        for side in (self.world.support_side, self.world.functional_side):
            pose_pool(self.world, side, self.handover_config)
        self.space = ShapeSpace.for_category(self.category)
        self.table_z = float(self.robot.description.table_height)
        self.gripper = SupportGripper.from_robot(self.robot, preshape_margin=self.config.support_preshape_margin)
        self._detectors: dict[str, Any] = {}
        self._table: TableTop | None = None
        self._self_filter: Any = None

    def warm_up(self) -> None:
        """Load the network, build the self-filter's renderer and run both once, outside any stage's timing.

        A robot does this at start-up; without it the first trial's segmentation time includes loading
        the weights and torch's first-call set-up (seconds).
        """
        from regrasp.perception.self_filter import SelfFilter

        if self._self_filter is None:
            self._self_filter = SelfFilter(self.robot)
        qpos = np.array(self.world.hand_qpos)
        mask = self._self_filter.mask(qpos)
        if self.config.detector in ("auto", "network"):
            try:
                net = self._detector("network")
            except (ArtifactError, OSError):  # no weights: the classical detector serves alone (auto)
                if self.config.detector == "network":
                    raise
                return
            K = self.robot.camera_intrinsics()
            blank = RGBDFrame(np.zeros((K.height, K.width, 3), dtype=np.uint8),
                              np.where(mask, 0.0, 1.0).astype(np.float32), K, np.eye(4))
            net.predict(blank)

    # ------------------------------------------------------------------------------- perception

    def _detector(self, kind: str) -> Any:
        if kind not in self._detectors:
            if kind == "network":
                from regrasp.perception.detector import Detector, DetectorConfig

                self._detectors[kind] = Detector(self.config.weights or None,
                                                 config=DetectorConfig(threads=self.config.threads))
            else:
                from regrasp.perception.classical import ClassicalDetector

                self._detectors[kind] = ClassicalDetector()
        return self._detectors[kind]

    def _detect(self, frame: RGBDFrame, rng: np.random.Generator,
                timer: StageTimer) -> tuple[list[tuple[Detection, str]], Exception | None]:
        """Return the detections to register, each with its detector's name: the first that passes the ICP
        inlier test, else the last detector's; with ``detector_choice``, the ones that failed the test before it
        as well (after it: a tie keeps it). Second: the error to raise where none of them registers (the
        detection's own where only failed detections are left, the fallback having found nothing), else None."""
        kinds = {"auto": ("network", "classical"), "network": ("network",), "classical": ("classical",)}
        last: Exception | None = None
        failed: list[tuple[Detection, str]] = []
        for kind in kinds[self.config.detector]:
            try:
                det = self._detector(kind).detect_one(frame, self.category, rng=rng)
            except UnknownNameError:
                if kind == "network" and self.config.detector == "auto":
                    continue  # a user category the network was not trained on: the classical detector serves
                raise
            except NoDetectionError as exc:
                last = exc
                continue
            # Both detectors time network/voting (the classical one: plane fit and clustering) and pose/icp.
            t = det.timings
            timer.add("semantic_segmentation", t.get("network", 0.0) + t.get("voting", 0.0))
            timer.add("pose_estimation_icp", t.get("pose", 0.0) + t.get("icp", 0.0))
            ok = np.isfinite(det.icp_inlier_fraction) and det.icp_inlier_fraction >= self.config.min_icp_inliers
            if ok or kind == kinds[self.config.detector][-1]:
                return [(det, kind)] + (failed if self.config.detector_choice else []), None
            failed.append((det, kind))
            last = PerceptionError(f"{kind} detection", expected=f"ICP inliers >= {self.config.min_icp_inliers}",
                                   got=f"{det.icp_inlier_fraction:.2f}")
        if failed and self.config.detector_choice and last is not None:
            return failed, last  # the fallback found nothing: the failed detection is still the best guess
        raise last if last is not None else NoDetectionError(self.category, expected="a detection", got="none")

    def self_filter(self, frame: RGBDFrame, robot_qpos: FloatArray, *, timer: StageTimer) -> RGBDFrame:
        """Return ``frame`` without depth where it shows the robot itself (at joint state ``robot_qpos``)."""
        from regrasp.perception.self_filter import SelfFilter

        with timer("semantic_segmentation"):
            if self._self_filter is None:
                self._self_filter = SelfFilter(self.robot)
            return self._self_filter.apply(frame, robot_qpos)

    @_one_blas_thread
    def perceive(self, frame: RGBDFrame, *, rng: np.random.Generator, timer: StageTimer) -> Perceived:
        """Detect the object in ``frame``, estimate its pose and register the shape space to it.

        ``frame`` should be self-filtered (:meth:`self_filter`): the robot's own pixels without depth.

        Raises:
            NoDetectionError, PerceptionError: nothing (credible) detected.
            RegistrationError, TooFewPointsError: the registration failed.
        """
        candidates, unregistered = self._detect(frame, rng, timer)
        if len(candidates) == 1 and unregistered is None:
            return self._register_detection(frame, *candidates[0], timer=timer)
        # The network's detection failed the inlier test and the fallback's may be no better (a small can lying
        # beyond the network's training range: the fallback's registration flips it or floats beside it): both
        # are registered and the one the view contradicts least is kept (its mesh in free space; a registration
        # that fails leaves the other).
        from regrasp.perception.consistency import view_consistency

        best: tuple[float, Perceived] | None = None
        error: Exception | None = None
        for det, kind in candidates:
            try:
                perceived = self._register_detection(frame, det, kind, timer=timer)
            except (RegistrationError, TooFewPointsError) as exc:
                error = exc
                continue
            with timer("mesh_registration"):
                free = view_consistency(frame, perceived.model_points, perceived.T_world_obj, table_z=None).free_space
            if best is None or free < best[0]:
                best = (free, perceived)
        if best is None:
            # Only failed detections, none of which registers (a detection of 0 points above the table): the
            # detection failed, as without the choice.
            assert error is not None
            raise unregistered if unregistered is not None else error
        return best[1]

    def _register_detection(self, frame: RGBDFrame, det: Detection, kind: str, *, timer: StageTimer) -> Perceived:
        """Rank the turns of ``det``'s pose and register the shape space from the best (see :meth:`perceive`)."""
        from regrasp.perception.consistency import rank_consistent_poses
        from regrasp.shape.registration import register, register_first_good

        points = det.points_world[det.points_world[:, 2] > self.table_z + self.config.table_margin]
        with timer("pose_estimation_icp"):
            # ICP alone cannot tell a lying object from itself turned about its axes; the depth image's
            # free space and the table rank the turns (regrasp.perception.consistency) ...
            target = self._detector(kind).canonical(self.category).target
            ranked = rank_consistent_poses(frame, points, target, det.T_world_obj, table_z=self.table_z)
        with timer("mesh_registration"):
            # ... and the shape-space fit decides between the best two: on rendered views of novel spray
            # bottles the right turn had the clearly lower registration cost every time (0.24-0.41 against
            # 0.54-0.99), where the rigid canonical model's scores were a toss-up.
            camera = frame.T_world_cam[:3, 3]
            starts = [T0 for T0, _, _ in ranked[: self.registration_candidates]]
            if self.config.workers > 1:
                fits = self._map(lambda T0: register(self.space, points, T0, camera_position=camera), starts)
                fit = min(fits, key=lambda f: f.cost)
            else:
                # Best-ranked first, stopping at a fit as good as a right one gets (the category's ACCEPT_COST):
                # 24 of 30 spray frames need no second registration, and each choice matches registering all
                # (helper-52, benchmarks/results/speed_h52.json); cans and mugs register every candidate.
                fit = register_first_good(self.space, points, starts, camera_position=camera)
            return self._perceived(det, _on_table(fit, self.table_z), kind)

    @property
    def registration_candidates(self) -> int:
        """How many pose hypotheses :meth:`perceive` registers (the config's, or the category's where it is 0)."""
        n = self.config.registration_candidates
        return n if n > 0 else REGISTRATION_CANDIDATES.get(self.category, 4)

    def _map(self, func: Callable[[Any], _T], items: list[Any]) -> list[_T]:
        """``[func(x) for x in items]``, on :attr:`PipelineConfig.workers` threads (BLAS single-threaded in each)."""
        if self.config.workers <= 1 or len(items) <= 1:
            return [func(x) for x in items]
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=min(self.config.workers, len(items))) as pool:
            return list(pool.map(func, items))

    def functional_transfer(self, fit: ShapeFit) -> FunctionalTransfer:
        """The canonical functional grasp carried onto the fitted instance (before the aim), by the configured rule."""
        rule = self.config.functional_rotation
        if rule == "auto":
            rule = "jacobian" if self._trigger else "surface"
        return fit.transfer_functional(rotation=rule)

    def _perceived(self, det: Detection, fit: ShapeFit, kind: str) -> Perceived:
        """The registered object of ``fit``: its mesh, aimed functional grasp, sphere cover and ICP samples."""
        from regrasp.planning.feasibility import object_spheres

        mesh = fit.mesh
        if not mesh.is_watertight:
            raise RegistrationError("registered mesh", expected="a closed surface", got="holes after warping")
        T_obj_functional = self.functional_transfer(fit).T_obj_functional @ self._aim
        spheres = object_spheres(mesh)
        model_points = np.asarray(trimesh.sample.sample_surface_even(mesh, 3000, seed=0)[0])
        return Perceived(det, fit, mesh, fit.T_world_obj, T_obj_functional, spheres, model_points, kind)

    @_one_blas_thread
    def register_in_hand(self, frame: RGBDFrame, perceived: Perceived, T_world_obj: Pose, *,
                         timer: StageTimer) -> Perceived | None:
        """Register the shape space again to the in-hand view, from the in-hand ICP's pose ``T_world_obj``.

        The in-hand ICP moves the first view's registered mesh rigidly; the second view shows the object
        from another side, and a fit to it places what the first view saw least of (a handle turned away
        from the head camera) better: on a mug, 1.5 mm against the rigid fit's 13 mm of functional grasp
        error. Returns the object as registered in hand (its ``T_world_obj`` where it is in the hand now),
        or None where the view gives too little or the fit moves the functional grasp implausibly far
        (``inhand_registration_max_shift``) from where the ICP has it.
        """
        from regrasp.shape.registration import register

        T = check_pose("T_world_obj", T_world_obj)
        with timer("in_hand_pose_correction"):
            points = frame.points_world()
            centre = T[:3, :3] @ perceived.model_points.mean(axis=0) + T[:3, 3]
            radius = float(np.max(np.linalg.norm(perceived.model_points - perceived.model_points.mean(axis=0),
                                                 axis=1)))
            keep = (np.linalg.norm(points - centre, axis=1) < radius + 0.02) & (points[:, 2] > self.table_z + 0.01)
            points = points[keep]
            if len(points) < 100:
                return None
            try:
                fit = register(self.space, points, T, camera_position=frame.T_world_cam[:3, 3])
            except (RegistrationError, TooFewPointsError):
                return None
            regrasped = self._perceived(perceived.detection, fit, perceived.detector)
            before = T @ perceived.T_obj_functional
            after = regrasped.T_world_obj @ regrasped.T_obj_functional
            if float(np.linalg.norm(after[:3, 3] - before[:3, 3])) > self.config.inhand_registration_max_shift:
                return None
            return regrasped

    # --------------------------------------------------------------------------------- planning

    @_one_blas_thread
    def plan_initial(self, perceived: Perceived, *, rng: np.random.Generator, timer: StageTimer,
                     exclude: tuple[Pose, ...] = (), exclude_radius: float = 0.025,
                     resamples: int | None = None) -> InitialPlan:
        """Sample supportive grasps on the registered mesh, search the handover, plan the observation pose.

        ``exclude``: (4, 4) object-frame poses of supportive grasps that already failed; candidates whose
        centre lies within ``exclude_radius`` of one are dropped. ``resamples``: instead of
        :attr:`PipelineConfig.plan_resamples`.

        Raises:
            NoSupportGraspError, NoFeasibleHandoverError, UnreachableError: a stage found nothing.
        """
        from regrasp.errors import NoFeasibleHandoverError, NoSupportGraspError, UnreachableError
        from regrasp.grasping.support import SupportSamplerConfig, sample_support_grasps
        from regrasp.planning.support_reach import SupportReach
        from regrasp.planning.view_pose import plan_view_pose

        resamples = self.config.plan_resamples if resamples is None else resamples
        for attempt in range(1 + resamples):
            # A plan that fails is sampled and searched again from a fresh stream (the sampler's and the search's
            # draws decide a few scenes, see plan_resamples). The first attempt draws from ``rng`` as before, so
            # every trial that plans at once is unchanged.
            stream = rng if attempt == 0 else np.random.default_rng(rng.integers(2**63))
            try:
                with timer("supportive_grasp_sampling"):
                    # The supportive arm is asked which candidates it can take (hand clear of the table and of the
                    # functional hand at its grasp, IK): reachable grasps are selected first.
                    reach = SupportReach(self.world,
                                         T_world_functional=perceived.T_world_obj @ perceived.T_obj_functional)
                    # Grasps near failed ones are left out before the selection, not after it: filtered afterwards,
                    # a retry kept what the first selection chose elsewhere, often nothing (3 of 90 spray trials
                    # ended "expected at least one candidate, got none" after one grasp had closed on nothing).
                    support = sample_support_grasps(perceived.mesh, perceived.T_world_obj, rng=stream,
                                                    table_z=self.table_z, gripper=self.gripper,
                                                    reference_world=self.world.support_shoulder, reach=reach,
                                                    exclude_obj=np.stack(exclude) if exclude else None,
                                                    exclude_radius=exclude_radius,
                                                    config=SupportSamplerConfig(**SUPPORT_RULES.get(self.category, {})))
                grasps = [g for g in support.grasps
                          if all(np.linalg.norm(g.T_obj_grasp[:3, 3] - T[:3, 3]) > exclude_radius for T in exclude)]
                with timer("handover_pose_computation"):
                    handover = self._handover(perceived.T_world_obj, grasps, perceived, rng=stream)
                with timer("observation_pose_computation"):
                    view = plan_view_pose(self.world, handover.grasp, perceived.T_obj_functional, perceived.spheres,
                                          rng=stream)
            except (NoSupportGraspError, NoFeasibleHandoverError, UnreachableError):
                if attempt == resamples:
                    raise
                continue
            return InitialPlan(support, grasps, handover, view)
        raise AssertionError("unreachable")  # the loop returns or raises

    @property
    def table_top(self) -> TableTop:
        """The table top as the robot's model has it (read once)."""
        if self._table is None:
            self._table = TableTop.from_robot(self.robot)
        return self._table

    @_one_blas_thread
    def plan_reposition(self, perceived: Perceived, *, rng: np.random.Generator, timer: StageTimer) -> RepositionPlan:
        """Where :meth:`plan_initial` found no supportive grasp: a grasp and a turn that set the object down where
        it finds one (:func:`regrasp.planning.reposition.plan_reposition`; each placement is planned in full on
        the registered shape, turned).

        Raises:
            NoSupportGraspError: no grasp the arm can take, or no turn after which the regrasp can be planned.
        """
        from regrasp.errors import NoFeasibleHandoverError, NoSupportGraspError, UnreachableError
        from regrasp.grasping.support import SupportSamplerConfig, sample_support_grasps
        from regrasp.planning.support_reach import SupportReach

        with timer("supportive_grasp_sampling"):
            # Any grasp the supportive arm can take (the functional hand does not come near the object before the
            # turn): where the plan found none clear of the functional hand, these lie near the functional grasp.
            support = sample_support_grasps(perceived.mesh, perceived.T_world_obj, rng=rng, table_z=self.table_z,
                                            gripper=self.gripper, reference_world=self.world.support_shoulder,
                                            reach=SupportReach(self.world),
                                            config=SupportSamplerConfig(**SUPPORT_RULES.get(self.category, {})))
        ranked = sorted(support.grasps, key=lambda g: (-(g.info.get("reachable", -1.0) > 0), -g.quality))

        planned = [0.0]  # seconds in the plans of the placements, which their own stages count

        def accept(T_world_obj_place: Pose) -> bool:
            turned = dataclasses.replace(perceived, T_world_obj=T_world_obj_place)
            t0 = time.perf_counter()
            try:
                # One attempt: a placement that plans only at a second draw is one the object, turned and slid a
                # little as it is let go, may no longer allow.
                self.plan_initial(turned, rng=np.random.default_rng(rng.integers(2**63)), timer=timer, resamples=0)
            except (NoSupportGraspError, NoFeasibleHandoverError, UnreachableError):
                return False
            finally:
                planned[0] += time.perf_counter() - t0
            return True

        t0 = time.perf_counter()
        try:
            return plan_reposition(self.world, perceived.T_world_obj, perceived.T_obj_functional, ranked,
                                   perceived.model_points, self.table_top, accept=accept, rng=rng,
                                   config=self.config.reposition)
        finally:
            timer.add("supportive_grasp_sampling", time.perf_counter() - t0 - planned[0])

    def correct_in_hand(self, frame: RGBDFrame, perceived: Perceived, q_support: FloatArray,
                        T_grasp_obj_expected: Pose, *, rng: np.random.Generator,
                        timer: StageTimer) -> InHandCorrection:
        """Measure the object in the supportive hand from ``frame`` and re-solve the handover for it.

        Args:
            frame: the head camera's view with the object at the observation pose.
            perceived: the registered object.
            q_support: (7,) the supportive arm's measured joints.
            T_grasp_obj_expected: (4, 4) where the plan has the object in the supportive grasp frame.

        Raises:
            TooFewPointsError: the object is not in view in the hand.
            NoFeasibleHandoverError, NoSupportGraspError: no handover for the measured grasp.
        """
        meas, T_grasp_obj = self.measure_in_hand(frame, perceived, q_support, T_grasp_obj_expected, timer=timer)
        grasp, handover = self.handover_for_grasp(perceived, meas.T_world_obj, T_grasp_obj, rng=rng, timer=timer,
                                                  q_support=np.asarray(q_support, dtype=np.float64))
        return InHandCorrection(meas, T_grasp_obj, grasp, handover)

    @_one_blas_thread
    def seen_in_hand(self, frame: RGBDFrame, perceived: Perceived, q_support: FloatArray,
                     T_grasp_obj_expected: Pose) -> float:
        """Return the fraction of the registered model, placed where the supportive hand should hold it, that
        the (self-filtered) ``frame`` contradicts: the camera sees past it (free space,
        :func:`regrasp.perception.consistency.view_consistency`).

        Near 0 for an object in the hand (its surface where the depth is), near 1 for an empty hand (the
        view goes through to the room behind; 0.92-1.0 on four empty grippers at a can's observation pose).
        """
        from regrasp.perception.consistency import view_consistency

        side = self.world.support_side
        T_world_grasp = self.world.grasp_poses(side, np.asarray(q_support, dtype=np.float64)[None])[0]
        T_exp = T_world_grasp @ check_pose("T_grasp_obj_expected", T_grasp_obj_expected)
        return view_consistency(frame, perceived.model_points, T_exp, table_z=None).free_space

    def measure_in_hand(self, frame: RGBDFrame, perceived: Perceived, q_support: FloatArray,
                        T_grasp_obj_expected: Pose, *, timer: StageTimer) -> tuple[InHandResult, Pose]:
        """Return the in-hand ICP result and the measured (4, 4) pose of the object in the supportive grasp frame.

        Raises:
            TooFewPointsError: the object is not in view in the hand.
        """
        from regrasp.perception.inhand import InHandConfig, refine_in_hand

        side = self.world.support_side
        T_world_grasp = self.world.grasp_poses(side, np.asarray(q_support, dtype=np.float64)[None])[0]
        T_exp = T_world_grasp @ check_pose("T_grasp_obj_expected", T_grasp_obj_expected)
        # The hand's cuboid is centred a little behind the grasp centre, on the palm side.
        T_hand = T_world_grasp.copy()
        T_hand[:3, 3] -= 0.04 * T_world_grasp[:3, 2]
        with timer("in_hand_pose_correction"):
            # The self-filter already removed the hand's own pixels: the cuboid crop around it would only
            # remove object points too (all of a small mug's).
            if not self.config.inhand_consistency:
                meas = refine_in_hand(frame, perceived.model_points, T_exp, T_hand, table_z=self.table_z,
                                      config=InHandConfig(hand_half_extents=(1e-3, 1e-3, 1e-3)))
            else:
                meas = self._consistent_in_hand(frame, perceived, T_exp, T_hand)
        return meas, invert(T_world_grasp) @ meas.T_world_obj

    def _consistent_in_hand(self, frame: RGBDFrame, perceived: Perceived, T_exp: Pose, T_hand: Pose) -> InHandResult:
        """The in-hand ICP from turned copies of the expected pose, ranked by fit and free space.

        The best fit alone picks a wrong turn where the view shows little of what breaks the symmetry: of
        a mug in the gripper, one turn puts the handle where the handle is, the turn by 180 degrees puts
        it where the camera sees through to the wall behind, at nearly the same fit. The free-space
        violation (:func:`regrasp.perception.consistency.view_consistency`) tells them apart, as it does
        for the first view on the table.
        """
        from regrasp.geometry.icp import RegistrationTarget
        from regrasp.geometry.rotations import rotations_about_axis
        from regrasp.perception.consistency import view_consistency
        from regrasp.perception.inhand import InHandConfig, refine_in_hand

        target = RegistrationTarget(perceived.model_points, voxel=0.003)
        c = target.centroid
        turns = np.concatenate([rotations_about_axis(np.array([0.0, 0.0, 1.0]), 12),
                                rotations_about_axis(np.array([1.0, 0.0, 0.0]), 4)[1:],
                                rotations_about_axis(np.array([0.0, 1.0, 0.0]), 4)[1:]])
        fine = InHandConfig(hand_half_extents=(1e-3, 1e-3, 1e-3), flips=False, axis_turns=0)
        # Every turn on a coarse copy (twice the voxel, stopping at twice the distance), the best three refined.
        # 10 ICP iterations per stage rank the turns as 30 do (6 replayed trials: the same in-hand poses).
        coarse = dataclasses.replace(fine, voxel=2.0 * fine.voxel, final_distance=2.0 * fine.final_distance,
                                     max_iterations=10)

        def scored(T0: Pose, config: Any) -> tuple[float, InHandResult] | None:
            try:
                res = refine_in_hand(frame, target, T0, T_hand, table_z=self.table_z, config=config)
            except RegistrationError:  # this turn leaves no observed point near the model: not a candidate
                return None
            free = view_consistency(frame, perceived.model_points, res.T_world_obj, table_z=None).free_space
            cos = (float(np.trace(res.T_world_obj[:3, :3] @ T_exp[:3, :3].T)) - 1.0) / 2.0
            turn = math.acos(min(1.0, max(-1.0, cos))) / math.pi  # 0: as expected .. 1: turned half round
            return res.inlier_fraction - 2.0 * free - self.config.inhand_turn_prior * turn, res

        starts = []
        for R in turns:
            M = np.eye(4)
            M[:3, :3], M[:3, 3] = R, c - R @ c
            starts.append(T_exp @ M)
        ranked = [out for out in self._map(lambda T0: scored(T0, coarse), starts) if out is not None]
        ranked.sort(key=lambda e: -e[0])
        best: tuple[float, InHandResult] | None = None
        for out in self._map(lambda T0: scored(T0, fine), [res.T_world_obj for _, res in ranked[:3]]):
            if out is not None and (best is None or out[0] > best[0] + 1e-9):
                best = out
        if best is None:
            raise TooFewPointsError("object points in hand", expected="some within reach of the model at one of "
                                    f"{len(turns)} turns of the expected pose", got="none",
                                    hint="is the object in view at the observation pose?")
        res = best[1]
        return InHandResult(T_world_obj=res.T_world_obj, T_view=res.T_world_obj @ invert(T_exp),
                            inlier_fraction=res.inlier_fraction, n_points=res.n_points)

    def centre_handle(self, frame: RGBDFrame, perceived: Perceived, T_world_obj: Pose, *,
                      timer: StageTimer) -> tuple[Perceived, Any] | None:
        """Return the object with its handle grasp centred on the bar the in-hand view shows, and the
        :class:`regrasp.perception.handle_centre.HandleCentring`; None for a trigger grasp or with
        ``handle_centring`` off. ``T_world_obj``: the object's measured pose in hand (the in-hand ICP's).
        """
        if self._trigger or not self.config.handle_centring:
            return None
        from regrasp.perception.handle_centre import HandleCentreConfig, centre_handle_grasp

        T = check_pose("T_world_obj", T_world_obj)
        with timer("in_hand_pose_correction"):
            # Only the points near the bar's expected middle: the box's longest diagonal around it.
            cfg = HandleCentreConfig()
            T_world_f = T @ perceived.T_obj_functional
            reach = float(np.linalg.norm([cfg.across, cfg.half_length, max(cfg.front, cfg.behind)]))
            points = frame.points_world()
            points = points[np.linalg.norm(points - T_world_f[:3, 3], axis=1) < reach]
            out = centre_handle_grasp(points, T, perceived.T_obj_functional, perceived.model_points, config=cfg)
        if not out.applied:
            return perceived, out
        return dataclasses.replace(perceived, T_obj_functional=out.T_obj_functional), out

    @_one_blas_thread
    def handover_for_grasp(self, perceived: Perceived, T_world_obj: Pose, T_grasp_obj: Pose, *,
                           rng: np.random.Generator, timer: StageTimer,
                           q_support: FloatArray | None = None,
                           prior: HandoverPlan | None = None) -> tuple[Grasp, HandoverPlan]:
        """Return the supportive grasp as held (object frame) and the handover re-solved for it (Algorithm 1).

        ``q_support``: the supportive arm's joints holding the object now; the grasp is then taken as made
        (no initial-pose filter: its pregrasp is of no use any more). ``prior`` (with ``q_support``): the
        handover planned before for the grasp as planned; where the search finds none for the grasp as held,
        candidates around the prior are tried last (:func:`regrasp.planning.handover.prior_transforms`).

        Raises:
            NoFeasibleHandoverError, NoSupportGraspError: no handover for this grasp.
        """

        g = Grasp(invert(T_grasp_obj), width=0.0, quality=1.0)
        with timer("handover_pose_computation"):
            handover = self._handover(T_world_obj, [g], perceived, rng=rng, held_q=q_support,
                                      prior=prior if q_support is not None else None)
        return g, handover

    def _handover(self, T_world_obj: Pose, grasps: list[Grasp], perceived: Perceived, *, rng: np.random.Generator,
                  held_q: FloatArray | None = None, prior: HandoverPlan | None = None) -> HandoverPlan:
        """Algorithm 1; when it finds no feasible candidate, once more with ``handover_retry_factor`` times the
        transforms per grasp (spray trials failed 2-5 of 30 on 192 candidates over a few grasps); then, with a
        ``prior`` (a re-solve for the grasp held), as many candidates drawn around the prior's handover (a can
        held as measured found none in 768 draws in 6 of 15 trials)."""
        import dataclasses

        from regrasp.errors import NoFeasibleHandoverError
        from regrasp.planning.handover import plan_handover

        cfg = self.handover_config
        try:
            return plan_handover(self.world, T_world_obj, grasps, perceived.T_obj_functional, perceived.spheres,
                                 rng=rng, config=cfg, held_q=held_q)
        except NoFeasibleHandoverError:
            k = self.config.handover_retry_factor
            if k <= 1:
                raise
            more = dataclasses.replace(cfg, samples_per_grasp=cfg.samples_per_grasp * k,
                                       min_candidates=cfg.min_candidates * k)
            try:
                return plan_handover(self.world, T_world_obj, grasps, perceived.T_obj_functional, perceived.spheres,
                                     rng=rng, config=more, held_q=held_q)
            except NoFeasibleHandoverError:
                if prior is None or held_q is None:
                    raise
                return plan_handover(self.world, T_world_obj, grasps, perceived.T_obj_functional, perceived.spheres,
                                     rng=rng, config=more, held_q=held_q, prior=prior)
