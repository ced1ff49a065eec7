"""Regrasp planning: the scene protocol, the handover search (Algorithm 1, V-C) and the view pose (V-D)."""

from regrasp.planning.feasibility import ObjectSpheres, PlanningWorld, object_spheres
from regrasp.planning.handover import HandoverConfig, filter_initial_grasps, plan_handover
from regrasp.planning.plan import HandoverPlan, ViewPose
from regrasp.planning.scene import Scene, body_grasps, direct_functional_feasible, make_scene
from regrasp.planning.view_pose import plan_view_pose

__all__ = [
    "HandoverConfig",
    "HandoverPlan",
    "ObjectSpheres",
    "PlanningWorld",
    "Scene",
    "ViewPose",
    "body_grasps",
    "direct_functional_feasible",
    "filter_initial_grasps",
    "make_scene",
    "object_spheres",
    "plan_handover",
    "plan_view_pose",
]
