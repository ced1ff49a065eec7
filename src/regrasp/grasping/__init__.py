"""Grasps on objects: the supportive hand's candidates (paper V-B) and the functional grasp's transfer."""

from regrasp.grasping.grasp import Grasp

__all__ = ["Grasp"]
