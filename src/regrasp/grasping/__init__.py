"""Grasps on objects: the supportive hand's candidates (paper V-B) and the functional grasp's transfer.

Supportive grasp sampling: :func:`sample_support_grasps` (mesh + pose -> :class:`SupportGraspResult`
with the doubled, ranked grasp list Q); its picture: :func:`regrasp.grasping.figure.draw_support_grasps`.
"""

from regrasp.grasping.grasp import Grasp
from regrasp.grasping.gripper import SupportGripper
from regrasp.grasping.quality import PadContact, QualityResult, pad_contact, robust_quality
from regrasp.grasping.raycast import MeshRayCaster, RayHits
from regrasp.grasping.sampler import ImageCandidates, edge_pixels, sample_image_candidates
from regrasp.grasping.selection import double_by_turning, select_greedy
from regrasp.grasping.support import REJECTIONS, SupportGraspResult, SupportSamplerConfig, sample_support_grasps
from regrasp.grasping.topview import TopView, render_top_view

__all__ = [
    "Grasp",
    "SupportGripper",
    "PadContact",
    "QualityResult",
    "pad_contact",
    "robust_quality",
    "MeshRayCaster",
    "RayHits",
    "ImageCandidates",
    "edge_pixels",
    "sample_image_candidates",
    "double_by_turning",
    "select_greedy",
    "REJECTIONS",
    "SupportGraspResult",
    "SupportSamplerConfig",
    "sample_support_grasps",
    "TopView",
    "render_top_view",
]
