"""The paper's evaluation figures (Tables I and II), the reference every report compares against.

Source: D. Pavlichenko, D. Rodriguez, C. Lenz, M. Schwarz and S. Behnke, "Autonomous Bimanual Functional
Regrasping of Novel Object Class Instances", IEEE-RAS Humanoids 2019, section VI: a real robot, three
novel instances per category, yaws -45/0/45 degrees (27 spray bottle and 26 watering can trials).
Only spray bottles and watering cans were evaluated there; other categories have no reference.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["PAPER_CITATION", "PaperRow", "PAPER_TABLE_I", "PAPER_TABLE_I_OVERALL", "PAPER_TABLE_II",
           "PAPER_TABLE_II_COMPLETE", "PAPER_STAGE_NAMES"]

PAPER_CITATION = (
    "Pavlichenko, Rodriguez, Lenz, Schwarz, Behnke: Autonomous Bimanual Functional Regrasping of "
    "Novel Object Class Instances, Humanoids 2019, Tables I and II"
)


class PaperRow(NamedTuple):
    """One row of Table I: functional grasp successes, grasp successes, trials."""

    functional: int
    grasp: int
    trials: int


#: Table I per object (the paper names its instances by colour).
PAPER_TABLE_I: dict[str, dict[str, PaperRow]] = {
    "spray_bottle": {"White": PaperRow(8, 9, 9), "Blue": PaperRow(6, 7, 9), "Pink": PaperRow(5, 8, 9)},
    "watering_can": {"Dark green": PaperRow(4, 4, 6), "Light green": PaperRow(6, 6, 10), "Yellow": PaperRow(7, 7, 10)},
}
#: Table I "Overall" rows: spray 19/27 functional (70%), 24/27 grasp (88%); cans 17/26 (65%) both.
PAPER_TABLE_I_OVERALL: dict[str, PaperRow] = {
    "spray_bottle": PaperRow(19, 24, 27),
    "watering_can": PaperRow(17, 17, 26),
}

#: Table II, runtime per pipeline component: stage -> category -> (mean s, std s). Stage names are
#: those of :data:`regrasp.episode.outcome.TABLE_II_STAGES`; the paper did not time motion planning.
PAPER_TABLE_II: dict[str, dict[str, tuple[float, float]]] = {
    "semantic_segmentation": {"spray_bottle": (0.74, 0.02), "watering_can": (0.74, 0.02)},
    "pose_estimation_icp": {"spray_bottle": (2.20, 0.04), "watering_can": (2.20, 0.04)},
    "mesh_registration": {"spray_bottle": (8.59, 0.88), "watering_can": (15.83, 0.60)},
    "supportive_grasp_sampling": {"spray_bottle": (2.47, 0.13), "watering_can": (3.24, 0.06)},
    "handover_pose_computation": {"spray_bottle": (0.81, 0.43), "watering_can": (1.75, 0.50)},
    "observation_pose_computation": {"spray_bottle": (0.07, 0.01), "watering_can": (0.07, 0.01)},
    "in_hand_pose_correction": {"spray_bottle": (2.09, 0.19), "watering_can": (5.17, 0.88)},
}
#: The component names of Table II's rows, per stage of TABLE_II_STAGES (motion planning is ours only).
PAPER_STAGE_NAMES: dict[str, str] = {
    "semantic_segmentation": "Semantic Segmentation",
    "pose_estimation_icp": "Pose Estimation + ICP",
    "mesh_registration": "Mesh Registration",
    "supportive_grasp_sampling": "Supportive Grasp Sampling",
    "handover_pose_computation": "Handover Pose Computation",
    "observation_pose_computation": "Observation Pose Computation",
    "in_hand_pose_correction": "In-Hand Pose Correction (ICP)",
    "motion_planning": "Motion Planning (not timed in the paper)",
}
#: Table II "Complete Pipeline" row.
PAPER_TABLE_II_COMPLETE: dict[str, tuple[float, float]] = {
    "spray_bottle": (16.97, 1.70),
    "watering_can": (29.00, 2.11),
}
