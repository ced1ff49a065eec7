"""The exception tree of regrasp.

Every error raised by the package on bad input derives from :class:`RegraspError`. Messages say what
was expected and what came, so that a user can fix the input without reading the source::

    raise ShapeError("points", expected="(N, 3) float array", got=f"shape {arr.shape}")

Errors that are also a standard error kind inherit from it too (``InputError`` is a ``ValueError``,
``UnknownNameError`` a ``KeyError``), so generic ``except ValueError`` code keeps working.
"""

from __future__ import annotations

__all__ = [
    "RegraspError",
    "InputError",
    "ShapeError",
    "NonFiniteError",
    "TooFewPointsError",
    "InvalidPoseError",
    "UnknownNameError",
    "MeshError",
    "AnnotationError",
    "ArtifactError",
    "ConfigError",
    "RobotDescriptionError",
    "KinematicsError",
    "RegistrationError",
    "PerceptionError",
    "NoDetectionError",
    "PlanningError",
    "NoSupportGraspError",
    "NoFeasibleHandoverError",
    "UnreachableError",
    "NoPathError",
    "SimulationError",
    "ExecutionError",
    "OptionalDependencyError",
]


class RegraspError(Exception):
    """Base of every error regrasp raises.

    Args:
        what: what the error is about (an argument name, a file, a stage).
        expected: what would have been accepted.
        got: what came instead.
        hint: how to fix it, when that is not obvious from the two above.
    """

    def __init__(
        self,
        what: str,
        *,
        expected: str | None = None,
        got: str | None = None,
        hint: str | None = None,
    ) -> None:
        self.what = what
        self.expected = expected
        self.got = got
        self.hint = hint
        parts = [what]
        if expected is not None:
            parts.append(f"expected {expected}")
        if got is not None:
            parts.append(f"got {got}")
        message = ": ".join(parts[:1]) + ("" if len(parts) == 1 else ": " + ", ".join(parts[1:]))
        if hint:
            message += f" ({hint})"
        super().__init__(message)

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0]) if self.args else ""


class InputError(RegraspError, ValueError):
    """An argument has the wrong value, type or shape."""


class ShapeError(InputError):
    """An array has the wrong shape or dtype."""


class NonFiniteError(InputError):
    """An array contains NaN or infinite values where finite ones are required."""


class TooFewPointsError(InputError):
    """A point cloud is empty or smaller than the algorithm needs."""


class InvalidPoseError(InputError):
    """A 4x4 matrix is not a rigid transform (rotation not orthonormal, det != 1, bad last row)."""


class UnknownNameError(RegraspError, KeyError):
    """A name (category, robot frame, stage, ...) is not one of the known ones; the message lists them."""


class MeshError(RegraspError):
    """A mesh file is unreadable, empty, or not a closed (watertight) surface where one is required."""


class AnnotationError(RegraspError):
    """An object annotation file is missing fields or has malformed values."""


class ArtifactError(RegraspError):
    """A saved artefact (npz, safetensors, JSON result) is missing, corrupted or of an unknown version."""


class ConfigError(InputError):
    """A configuration value is out of its allowed range."""


class RobotDescriptionError(RegraspError):
    """The robot description names frames, joints or bodies the MJCF does not have, or is malformed."""


class KinematicsError(RegraspError):
    """A kinematic query is malformed (configuration outside limits, wrong arm name, ...)."""


class RegistrationError(RegraspError):
    """Rigid or non-rigid registration cannot run on the given data."""


class PerceptionError(RegraspError):
    """The perception stage cannot run (bad image, intrinsics mismatch, missing weights)."""


class NoDetectionError(PerceptionError):
    """No object of the requested category was detected in the frame."""


class PlanningError(RegraspError):
    """A planning stage found no valid result."""


class NoSupportGraspError(PlanningError):
    """No supportive grasp candidate passed the sampler's and feasibility filters."""


class NoFeasibleHandoverError(PlanningError):
    """No handover configuration is kinematically feasible and collision free."""


class UnreachableError(PlanningError):
    """A target pose is outside what the arm can reach."""


class NoPathError(PlanningError):
    """No collision-free joint-space path between two configurations was found."""


class SimulationError(RegraspError):
    """The simulation could not be built or stepped (bad model, unstable physics)."""


class ExecutionError(SimulationError):
    """A motion could not be executed as planned (tracking error, unexpected contact)."""


class OptionalDependencyError(RegraspError, ImportError):
    """A feature needs an optional extra that is not installed; the message names the pip command."""
