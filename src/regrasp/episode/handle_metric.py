"""The functional criterion of a handle grasp (watering cans, mugs), measured like with like.

An instance's annotated functional grasp (``T_obj_functional``) is where the *open* hand goes: its origin
on the handle bar's centreline, +y along the bar, +z the approach (palm toward the object), +x from the
wrist toward the wrapped fingertips (:func:`regrasp.objects.generator.handle_grasp_frame`). Closing the
hand does not leave the bar there, and where it takes it depends on what holds the object meanwhile:

- a free object (gravity off) is swept 34-44 mm toward the wrist and up to 14 mm into the palm, its bar
  turned 6-16 deg in the hand (8 watering cans, perfectly placed);
- an object held still while the hand closes and released after stays within 5 mm across the bar and
  3 deg of the placement on 4 of the same cans, ends up to 24 mm along the bar and 17 deg turned on 3,
  and is flung out of the hand on one;
- in a trial the supportive hand holds it with the compliance of a grip: between the two, in no
  predictable place. (Judged against the free reference, 10 of the 23 held but missed cans of an
  evaluation missed on the angle alone.)

So the criterion judges what the pipeline decides where the annotation defines it, and only checks
that closing kept the handle in the hand:

1. **placement**: the open hand's grasp frame at the instant its fingers start closing, against the
   annotated grasp: its origin within the handle tolerance (2 cm), its orientation within the angle
   tolerance (20 deg). This is the issue's "hand pose relative to the object within tolerance of the
   ground-truth functional grasp", at the only moment the two are the same kind of thing.
2. **still on the handle** after the hold test: the annotated grasp point within the handle tolerance
   of the hand's grasp centre *along* the bar (closing sweeps across it, not along it: 0-5 mm in the
   free references), and within ``across`` (5 cm, the closed fingers' reach: the free references end
   35-46 mm off) across it.

The bar's tilt in the closed hand is reported (``handle_axis_deg``) but not judged: closing turns it
by up to 16 deg on a perfect placement, and the hold test already bounds what happens after.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from regrasp.errors import InputError
from regrasp.typing import Pose

__all__ = ["HandleErrors", "handle_errors", "placement_errors", "pose_angle_deg"]


class HandleErrors(NamedTuple):
    """Where the handle sits in the closed hand, in the hand's grasp frame (see the module docstring).

    Attributes:
        along_mm: the annotated grasp point's distance from the grasp centre along the hand's bar axis (y).
        across_mm: its distance from the grasp centre in the hand's x-z plane (across the bar).
        axis_deg: the angle between the handle bar's direction and the hand's bar axis (0..90).
    """

    along_mm: float
    across_mm: float
    axis_deg: float


def pose_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Return the angle (deg) of the rotation between two (3, 3) rotation matrices."""
    c = (float(np.trace(np.asarray(R_a).T @ np.asarray(R_b))) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _check_pose(name: str, T: Pose) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(name, expected="a finite (4, 4) pose", got=f"shape {T.shape}")
    return T


def placement_errors(T_grasp_obj: Pose, T_obj_functional: Pose) -> tuple[float, float]:
    """Return (centre mm, angle deg): the open hand's grasp frame against the annotated functional grasp.

    Args:
        T_grasp_obj: (4, 4) the object in the hand's grasp frame as the fingers start closing.
        T_obj_functional: (4, 4) the instance's annotated functional grasp in the object frame.
    """
    T_grasp_obj = _check_pose("T_grasp_obj", T_grasp_obj)
    T_obj_functional = _check_pose("T_obj_functional", T_obj_functional)
    T_grasp_functional = T_grasp_obj @ T_obj_functional  # identity for a perfect placement
    return 1000.0 * float(np.linalg.norm(T_grasp_functional[:3, 3])), pose_angle_deg(np.eye(3),
                                                                                       T_grasp_functional[:3, :3])


def handle_errors(T_grasp_obj: Pose, T_obj_functional: Pose) -> HandleErrors:
    """Return where the annotated handle grasp sits in the closed hand (:class:`HandleErrors`).

    Args:
        T_grasp_obj: (4, 4) the object in the hand's grasp frame (after closing).
        T_obj_functional: (4, 4) the instance's annotated functional grasp in the object frame.
    """
    T_grasp_obj = _check_pose("T_grasp_obj", T_grasp_obj)
    T_obj_functional = _check_pose("T_obj_functional", T_obj_functional)
    T = T_grasp_obj @ T_obj_functional
    p = T[:3, 3]
    bar = T[:3, 1]  # the handle bar's direction in the hand's grasp frame
    return HandleErrors(along_mm=1000.0 * abs(float(p[1])), across_mm=1000.0 * float(np.hypot(p[0], p[2])),
                        axis_deg=float(np.degrees(np.arccos(np.clip(abs(float(bar[1])), 0.0, 1.0)))))
