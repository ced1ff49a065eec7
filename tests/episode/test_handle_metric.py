"""The handle criterion: the open hand's placement against the annotation, the handle still in the closed hand."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp.episode.handle_metric import handle_errors, placement_errors, pose_angle_deg
from regrasp.errors import InputError
from regrasp.geometry.transforms import invert


def _pose(rotvec_deg: tuple[float, float, float], xyz: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    T[:3, 3] = xyz
    return T


# An annotated handle grasp somewhere on an object: origin on the bar, +y along it.
T_OBJ_FUNCTIONAL = _pose((20.0, -35.0, 70.0), (-0.09, 0.01, 0.12))


def test_a_perfect_placement_has_no_error_and_a_known_one_is_measured_in_the_hand_frame() -> None:
    centre, angle = placement_errors(invert(T_OBJ_FUNCTIONAL), T_OBJ_FUNCTIONAL)
    assert centre == pytest.approx(0.0, abs=1e-9) and angle == pytest.approx(0.0, abs=1e-4)  # arccos near 1
    # The hand 12 mm along its x and 9 mm along its z from the annotated grasp, turned 15 deg about its y.
    T_obj_grasp = T_OBJ_FUNCTIONAL @ _pose((0.0, 15.0, 0.0), (0.012, 0.0, 0.009))
    centre, angle = placement_errors(invert(T_obj_grasp), T_OBJ_FUNCTIONAL)
    assert centre == pytest.approx(15.0, abs=1e-6)
    assert angle == pytest.approx(15.0, abs=1e-6)


def test_the_handle_in_the_closed_hand_splits_into_along_and_across_the_bar() -> None:
    # Closing swept the bar 40 mm toward the wrist (-x) and 10 mm into the palm (-z), 6 mm along the bar, and
    # turned it 12 deg about the approach (tilting the bar) after rolling it 30 deg about itself.
    T_grasp_functional = _pose((0.0, 0.0, 12.0), (-0.040, 0.006, -0.010)) @ _pose((0.0, 30.0, 0.0), (0, 0, 0))
    T_grasp_obj = T_grasp_functional @ invert(T_OBJ_FUNCTIONAL)
    h = handle_errors(T_grasp_obj, T_OBJ_FUNCTIONAL)
    assert h.along_mm == pytest.approx(6.0, abs=1e-6)
    assert h.across_mm == pytest.approx(np.hypot(40.0, 10.0), abs=1e-6)
    assert h.axis_deg == pytest.approx(12.0, abs=1e-6)  # the roll about the bar itself does not count
    # A bar held the other way round (the hand turned 180 deg about its approach) is the same bar axis.
    flipped = _pose((0.0, 0.0, 180.0), (0, 0, 0)) @ T_grasp_obj
    assert handle_errors(flipped, T_OBJ_FUNCTIONAL).axis_deg == pytest.approx(12.0, abs=1e-6)


def test_angles_and_bad_poses() -> None:
    R = Rotation.from_rotvec(np.radians([0.0, 0.0, 33.0])).as_matrix()
    assert pose_angle_deg(np.eye(3), R) == pytest.approx(33.0, abs=1e-6)
    with pytest.raises(InputError, match="finite"):
        placement_errors(np.eye(3), T_OBJ_FUNCTIONAL)
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(InputError, match="finite"):
        handle_errors(bad, T_OBJ_FUNCTIONAL)
