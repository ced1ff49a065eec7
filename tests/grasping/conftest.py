"""Shared shapes and a gripper for the supportive grasp sampler's tests."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from regrasp.grasping import SupportGripper


@pytest.fixture(scope="session")
def gripper() -> SupportGripper:
    """A three-finger gripper like the default robot's (one finger on -x, two 7.4 cm apart on +x)."""
    return SupportGripper(
        min_width=0.014, max_width=0.105, full_opening=0.11, preshape_margin=0.02, pad_width=0.034, pad_height=0.03,
        finger_thickness=0.02, finger_reach=0.015, palm_offset=0.045, palm_size=(0.116, 0.132),
        fingers_minus_x=(0.0,), fingers_plus_x=(-0.037, 0.037),
    )


def box_on_table(extents: tuple[float, float, float]) -> trimesh.Trimesh:
    """A box with its base on z = 0, centred in x and y."""
    box = trimesh.creation.box(extents)
    box.apply_translation((0.0, 0.0, extents[2] / 2))
    return box


def yawed(yaw: float, t: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """T_world_obj: a rotation about the world's z axis and a translation."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = t
    return T
