"""What one regrasp trial is and what came of it: :class:`TrialSpec` in, :class:`TrialOutcome` out.

A trial is one seeded, independent episode (issue 7): a novel instance of a category (a test seed of
the procedural generator, or an annotated object file) lies on the table at a yaw of the planning
protocol; the robot observes it, plans and executes the functional regrasp, and uses the object. The
outcome carries the success metrics (computed from ground truth, which the pipeline never sees), the
failure reason from the fixed list :data:`FAILURE_REASONS`, the retries, and the compute time of each
pipeline stage under the names of the paper's Table II (:data:`TABLE_II_STAGES`).

Both types round-trip through JSON (``to_json`` / ``from_json``) so that evaluation runs can stream
them to ``results.jsonl`` and resume.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from regrasp.errors import ConfigError, InputError

__all__ = ["FAILURE_REASONS", "TABLE_II_STAGES", "TrialSpec", "TrialOutcome"]

#: Why a trial failed, first cause only ("none" for a full success). Fixed so that reports can count them.
FAILURE_REASONS = (
    "none",
    "invalid_input",  # unknown category, broken mesh or annotation, object placed out of the camera's view
    "perception",  # nothing detected, or the detection too far off to act on
    "registration",  # shape registration failed
    "no_support_grasp",  # no supportive grasp sampled or reachable
    "no_handover",  # no feasible handover configuration (before or after the in-hand correction)
    "no_view_pose",  # no feasible observation pose
    "motion",  # no collision-free path, or a motion not executed as planned
    "support_slip",  # the supportive grasp did not lift the object (after every retry)
    "inhand",  # the in-hand pose correction failed
    "functional_miss",  # the object is held by the functional hand, but not in the functional grasp
    "drop",  # the functional hand did not hold the object through the hold test
    "use_failed",  # held functionally, but the trigger was not pulled / the can not tilted far enough
    "error",  # an unexpected exception (a bug): the message is in ``detail``
)

#: Compute-time stages (seconds), named as the rows of the paper's Table II, plus motion planning.
TABLE_II_STAGES = (
    "semantic_segmentation",
    "pose_estimation_icp",
    "mesh_registration",
    "supportive_grasp_sampling",
    "handover_pose_computation",
    "observation_pose_computation",
    "in_hand_pose_correction",
    "motion_planning",
)


@dataclass(frozen=True)
class TrialSpec:
    """One trial to run.

    Attributes:
        category: the object category ("spray_bottle", "watering_can", "mug", or a user category).
        instance_seed: the generator's test seed of the novel instance; ignored when ``instance_path``
            is given.
        yaw_deg: the placement's yaw (the protocol uses -45, 0, 45).
        seed: seeds the placement jitter, the sensor noise and every stochastic stage of the pipeline.
        instance_path: an annotated object file (objects JSON format) to use instead of a generated instance.
    """

    category: str
    instance_seed: int = 0
    yaw_deg: float = 0.0
    seed: int = 0
    instance_path: str | None = None

    def __post_init__(self) -> None:
        if not self.category:
            raise ConfigError("trial category", expected="a category name", got=repr(self.category))
        if not math.isfinite(self.yaw_deg):
            raise ConfigError("trial yaw", expected="a finite angle in degrees", got=repr(self.yaw_deg))

    @property
    def key(self) -> str:
        """A stable, unique name of the trial (used to resume evaluation runs and to name its folder)."""
        inst = self.instance_path.rsplit("/", 1)[-1].removesuffix(".json") if self.instance_path else \
            f"{self.instance_seed:06d}"
        return f"{self.category}-{inst}-yaw{self.yaw_deg:+.0f}-s{self.seed}"

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TrialSpec:
        return cls(**{f.name: d[f.name] for f in fields(cls) if f.name in d})


@dataclass
class TrialOutcome:
    """What came of one trial.

    Attributes:
        spec: the trial.
        instance_id: the instance's id.
        grasp_success: the object ended held by the functional hand alone, off the table, for the hold
            test's duration, moving less than the hold tolerance relative to the hand.
        functional_success: grasp success and the hand pose relative to the object within the
            category's tolerance of the instance's ground-truth functional grasp.
        functional_use: the trigger turned through >= 50% of its range while held (spray bottle), or
            the object tilted >= 45 degrees without dropping (can, mug).
        failure_reason: the first cause of failure, one of :data:`FAILURE_REASONS`.
        detail: a readable line on the failure (empty on success).
        retries: how many recoveries were attempted; ``retry_log`` says which and why.
        timings: compute seconds per stage (keys of :data:`TABLE_II_STAGES`) and "pipeline" (their sum).
        metrics: ground-truth errors and measurements (functional position/angle error, trigger
            fraction, tilt, slip...), for reports.
        sim_seconds: simulated time of the episode; wall_seconds: wall-clock time of the whole trial.
        pictures: stage name -> picture path (relative to the trial's folder).
    """

    spec: TrialSpec
    instance_id: str = ""
    grasp_success: bool = False
    functional_success: bool = False
    functional_use: bool = False
    failure_reason: str = "error"
    detail: str = ""
    retries: int = 0
    retry_log: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    pictures: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.failure_reason not in FAILURE_REASONS:
            raise InputError("failure_reason", expected=f"one of {FAILURE_REASONS}", got=repr(self.failure_reason))

    @property
    def pipeline_seconds(self) -> float:
        """Compute time of the whole pipeline: the sum of the stage timings."""
        return float(sum(v for k, v in self.timings.items() if k in TABLE_II_STAGES))

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["spec"] = self.spec.to_json()
        d["pipeline_seconds"] = self.pipeline_seconds
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TrialOutcome:
        kw = {f.name: d[f.name] for f in fields(cls) if f.name in d and f.name != "spec"}
        return cls(spec=TrialSpec.from_json(d["spec"]), **kw)
