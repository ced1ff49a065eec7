"""The pipeline's perception stages on the first observation frames of trials: seconds per stage and accuracy.

Frames. For each category the first ``instances`` novel test instances (seeds 0..n-1), the k-th at the
protocol's yaw ``k mod 3``, with the trial seed ``regrasp eval --seed`` would give them: the simulated world
is built as a trial builds it, the object settles on the table, the robot at home renders its head camera
(:meth:`SimRobot.observe`, with sensor noise). Building the frames is not timed.

Timed per frame, ``repeats`` times (the median counts): the self-filter
(:meth:`RegraspPipeline.self_filter`) and :meth:`RegraspPipeline.perceive`, split into the Table II stages
it reports (semantic_segmentation: self-filter, network and voting; pose_estimation_icp: pose, ICP, the
ranking of the pose's turns; mesh_registration: shape-space registration of the best candidates) and the
detector's own steps. Stage figures are medians (and means) over frames of those per-frame medians.

Accuracy against the settled ground truth: the registered functional grasp (``T_world_obj @
T_obj_functional``) against the instance's true one, position (mm) and angle (deg), as a trial's
``perceived_functional_mm`` / ``_deg``; a *turn error* is a registered object orientation more than 45
degrees from the truth (ICP and registration chose a wrong turn of the object).

Paths. ``current`` is the pipeline as configured (torch threads ``threads``). ``previous`` (with
``--compare``) is the path before the speed-ups, in the same process on the same frames: the network
on NCHW tensors with ``previous_threads`` torch threads, ICP of every detected instance, every rigid
start of the shape registration run to the end (``RegistrationConfig(init_keep=0)``), the free-space test's
minimum filter over the whole depth image.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from regrasp.config import option

DESCRIPTION = ("perception stages (self-filter, network, voting, ICP, pose ranking, shape registration) on trials' "
               "first observation frames: median seconds per stage and the registered functional grasp's error, "
               "the current path against the previous one")

_STAGES = ("semantic_segmentation", "pose_estimation_icp", "mesh_registration")
_DETECTOR_STEPS = ("network", "voting", "pose", "icp")
#: Registered orientation farther than this from the truth: a wrong turn of the object (deg).
TURN_ERROR_DEG = 45.0


@dataclass(frozen=True)
class Config:
    """Options of the perception benchmark."""

    categories: str = option("spray_bottle,watering_can,mug", "Comma-separated categories.")
    instances: int = option(4, "Novel test instances per category (seeds 0..n-1).")
    repeats: int = option(3, "Timed runs per frame and path; the median counts.")
    seed: int = option(0, "Run seed the trial seeds derive from (as regrasp eval --seed).")
    threads: int = option(1, "torch threads of the current path's network.")
    compare: bool = option(True, "Also run the previous path on the same frames.")
    previous_threads: int = option(2, "torch threads of the previous path's network (its default was 2).")
    weights: str = option("", "Network weights of both paths (safetensors); empty: the shipped model.")
    full_resolution_masks: bool = option(False, "The current path's detector masks at the image resolution "
                                         "(DetectorConfig.full_resolution_masks; off, the default: the 1/4 grid's "
                                         "cells).")


@dataclass(frozen=True, eq=False)
class _Case:
    category: str
    name: str
    frame: Any  # RGBDFrame, unfiltered
    qpos: np.ndarray
    T_world_obj: np.ndarray  # settled ground truth
    T_obj_functional: np.ndarray  # the instance's true functional grasp
    seed: int


def _frames(config: Config, pipelines: dict[str, Any]) -> list[_Case]:
    from regrasp.episode.outcome import TrialSpec
    from regrasp.episode.simrobot import SimRobot
    from regrasp.episode.trial import _place_stably, load_instance
    from regrasp.eval.specs import PROTOCOL_YAWS_DEG, instance_name, trial_seed
    from regrasp.planning.scene import make_scene
    from regrasp.sim.world import SimWorld

    cases = []
    for category, pipe in pipelines.items():
        for i in range(config.instances):
            yaw = PROTOCOL_YAWS_DEG[i % len(PROTOCOL_YAWS_DEG)]
            bare = TrialSpec(category, i, yaw)
            spec = TrialSpec(category, i, yaw, trial_seed(config.seed, instance_name(bare), yaw, 0))
            inst = load_instance(spec)
            rng = np.random.default_rng(spec.seed)
            scene = make_scene(inst.mesh, inst.T_obj_functional, yaw, rng)
            world = SimWorld.build(pipe.robot, inst, scene.T_world_obj)
            try:
                T_rest = _place_stably(world, scene.T_world_obj)
                io = SimRobot(world, pipe.robot, closed_posture=pipe.world.hand_qpos, closed_fraction=0.6)
                frame = io.observe(rng)
                cases.append(_Case(category, f"{instance_name(spec)}@{yaw:+.0f}", frame, io.robot_qpos(), T_rest,
                                   np.asarray(inst.T_obj_functional), spec.seed))
            finally:
                world.close()
    return cases


def _previous(pipe: Any, threads: int) -> Any:
    """A copy of ``pipe`` whose detectors run the previous path (NCHW network, every instance refined)."""
    from regrasp.perception.classical import ClassicalDetector
    from regrasp.perception.detector import Detector, DetectorConfig

    old = copy.copy(pipe)
    net = Detector(pipe.config.weights or None, config=DetectorConfig(
        threads=threads, channels_last=False, refine_all=True))
    classical = ClassicalDetector()
    classical.config = dataclasses.replace(classical.config, refine_all=True)
    old._detectors = {"network": net, "classical": classical}
    return old


def _filtered_nearest_reading(depth: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The previous free-space lookup: a minimum filter over the whole depth image, read at the pixels."""
    from scipy.ndimage import minimum_filter

    return np.asarray(minimum_filter(np.where(depth > 0, depth, np.inf), size=3)[v, u])


@contextmanager
def _path(registration_config: Any, *, previous: bool) -> Iterator[None]:
    """Let the pipeline's shape registration (called without a config) use ``registration_config``; on the
    previous path, the free-space test filter the whole image again."""
    from unittest import mock

    import regrasp.perception.consistency as consistency
    import regrasp.shape.registration as registration

    fit = functools.partial(registration.register, config=registration_config)
    with mock.patch.object(registration, "register", fit):
        if previous:
            with mock.patch.object(consistency, "nearest_reading", _filtered_nearest_reading):
                yield
        else:
            yield


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    from scipy.spatial.transform import Rotation

    return float(np.degrees(Rotation.from_matrix(A.T @ B).magnitude()))


def _run_case(pipe: Any, case: _Case, repeats: int) -> dict[str, Any]:
    import time

    from regrasp.episode.pipeline import StageTimer

    runs: list[dict[str, float]] = []
    perceived = None
    for _ in range(max(1, repeats)):
        timer = StageTimer()
        t0 = time.perf_counter()
        filtered = pipe.self_filter(case.frame, case.qpos, timer=timer)
        t_filter = time.perf_counter() - t0
        perceived = pipe.perceive(filtered, rng=np.random.default_rng(case.seed), timer=timer)
        row = {s: timer.seconds.get(s, 0.0) for s in _STAGES}
        row["self_filter"] = t_filter
        row.update({f"detector_{k}": perceived.detection.timings.get(k, 0.0) for k in _DETECTOR_STEPS})
        row["total"] = sum(row[s] for s in _STAGES)
        runs.append(row)
    assert perceived is not None  # repeats >= 1
    T_est = perceived.T_world_obj @ perceived.T_obj_functional
    T_gt = case.T_world_obj @ case.T_obj_functional
    obj_deg = _angle_deg(perceived.T_world_obj[:3, :3], case.T_world_obj[:3, :3])
    return {
        "frame": case.name,
        "detector": perceived.detector,
        "seconds": {k: float(np.median([r[k] for r in runs])) for k in runs[0]},
        "functional_mm": 1000.0 * float(np.linalg.norm(T_est[:3, 3] - T_gt[:3, 3])),
        "functional_deg": _angle_deg(T_est[:3, :3], T_gt[:3, :3]),
        "object_deg": obj_deg,
        "turn_error": bool(obj_deg > TURN_ERROR_DEG),
    }


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    keys = rows[0]["seconds"].keys()
    mm = [r["functional_mm"] for r in rows]
    deg = [r["functional_deg"] for r in rows]
    good = [r for r in rows if not r["turn_error"]]
    return {
        "median_s": {k: float(np.median([r["seconds"][k] for r in rows])) for k in keys},
        "mean_s": {k: float(np.mean([r["seconds"][k] for r in rows])) for k in keys},
        "functional_mm_median": float(np.median(mm)),
        "functional_deg_median": float(np.median(deg)),
        "functional_mm_median_right_turn": float(np.median([r["functional_mm"] for r in good])) if good else None,
        "functional_deg_median_right_turn": float(np.median([r["functional_deg"] for r in good])) if good else None,
        "turn_errors": sum(r["turn_error"] for r in rows),
        "frames": len(rows),
    }


def run(config: Config) -> dict[str, Any]:
    """Build the frames, run the current (and previous) path on each; return per-frame rows and summaries."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from regrasp.episode.pipeline import PipelineConfig, RegraspPipeline
    from regrasp.robot.model import RobotModel
    from regrasp.shape.registration import RegistrationConfig

    robot = RobotModel.default()
    categories = [c.strip() for c in config.categories.split(",") if c.strip()]
    pipe_config = PipelineConfig(threads=config.threads, weights=config.weights)
    pipelines = {c: RegraspPipeline(robot, c, pipe_config) for c in categories}
    if config.full_resolution_masks:
        from regrasp.perception.detector import Detector, DetectorConfig

        for pipe in pipelines.values():
            pipe._detectors["network"] = Detector(config.weights or None, config=DetectorConfig(
                threads=config.threads, full_resolution_masks=True))
    for pipe in pipelines.values():
        pipe.warm_up()
    cases = _frames(config, pipelines)
    paths: dict[str, tuple[dict[str, Any], Any]] = {"current": (pipelines, RegistrationConfig())}
    if config.compare:
        previous = {c: _previous(p, config.previous_threads) for c, p in pipelines.items()}
        for pipe in previous.values():
            pipe.warm_up()  # torch's first call on the NCHW layout, not timed
        paths["previous"] = (previous, RegistrationConfig(init_keep=0))
    result: dict[str, Any] = {"config": dataclasses.asdict(config), "frames": [c.name for c in cases],
                              "load_average_start": list(os.getloadavg())}
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in paths}
    for case in cases:  # paths alternate per frame, so that the machine's load falls on both alike
        for name, (pipes, reg_config) in paths.items():
            with _path(reg_config, previous=name == "previous"):  # detectors set their torch threads per call
                rows[name].append(_run_case(pipes[case.category], case, config.repeats))
    result["load_average_end"] = list(os.getloadavg())
    for name in paths:
        result[name] = {"summary": _summary(rows[name]), "per_category": {
            c: _summary([r for r, case in zip(rows[name], cases) if case.category == c]) for c in categories},
            "rows": rows[name]}
    if config.compare:
        cur, old = result["current"]["summary"]["median_s"], result["previous"]["summary"]["median_s"]
        result["speedup_median"] = {k: old[k] / cur[k] for k in cur if cur[k] > 0}
    return result
