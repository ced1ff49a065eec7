"""Result types of the planning stages: the handover plan (Algorithm 1) and the observation pose (V-D)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from regrasp.grasping.grasp import Grasp
from regrasp.typing import FloatArray, Pose

__all__ = ["HandoverPlan", "ViewPose"]


@dataclass(frozen=True, eq=False)
class HandoverPlan:
    """The chosen handover configuration ``h* = (q*, f*)`` and the joint solutions that realise it.

    Attributes:
        grasp_index: index of the chosen supportive grasp in the list given to the search.
        grasp: that grasp (object frame).
        T_world_support: (4, 4) q*, the supportive grasp frame at the handover.
        T_world_functional: (4, 4) f*, the functional grasp frame at the handover.
        T_world_obj: (4, 4) the object's pose at the handover (q* times the grasp's inverse).
        q_support: (7,) supportive arm holding the object at the handover.
        q_functional: (7,) functional arm at its grasp; q_functional_pregrasp: (7,) at its pregrasp.
        q_support_initial_pregrasp, q_support_initial_grasp: (7,) supportive arm taking the object on the table.
        cost: eq. (2) over both arms' handover joints (14 joints), in [0, 1].
        support_side, functional_side: the arms' sides.
        n_grasps_feasible: supportive grasps left after the initial-pose filter.
        n_candidates: handover candidates drawn; n_feasible: those found feasible (checks run in order of
            cost and stop at the first survivor of a batch, so this counts the survivors of the chunks checked).
        early_stopped: the search stopped on ``cost < c_stop`` before trying every grasp.
        timings: seconds per stage ("initial_filter", "search", "total").
    """

    grasp_index: int
    grasp: Grasp
    T_world_support: Pose
    T_world_functional: Pose
    T_world_obj: Pose
    q_support: FloatArray
    q_functional: FloatArray
    q_functional_pregrasp: FloatArray
    q_support_initial_pregrasp: FloatArray
    q_support_initial_grasp: FloatArray
    cost: float
    support_side: str
    functional_side: str
    n_grasps_feasible: int
    n_candidates: int
    n_feasible: int
    early_stopped: bool
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def T_obj_functional(self) -> Pose:
        """The functional grasp in the object frame (the plan keeps f* and the object pose consistent)."""
        return np.linalg.inv(self.T_world_obj) @ self.T_world_functional


@dataclass(frozen=True, eq=False)
class ViewPose:
    """The observation pose f_o for the in-hand pose refinement (V-D).

    Attributes:
        q_support: (7,) supportive arm joints holding the object there.
        T_world_obj: (4, 4) the object's expected pose.
        T_world_functional: (4, 4) where the functional grasp frame then is (its approach along the optical axis).
        T_world_camera: (4, 4) the head camera's optical frame used.
        tilt_deg, offset_m, spin_deg: how far the pose is from the canonical f_o (approach tilt from the
            optical axis, displacement from the point d along it, and the free spin about the axis).
        approach_toward_camera: the approach points back at the camera (anti-parallel to the optical axis)
            rather than away from it, see :mod:`regrasp.planning.view_pose`.
        n_candidates: candidates evaluated.
        seconds: time taken.
    """

    q_support: FloatArray
    T_world_obj: Pose
    T_world_functional: Pose
    T_world_camera: Pose
    tilt_deg: float
    offset_m: float
    spin_deg: float
    approach_toward_camera: bool
    n_candidates: int
    seconds: float
