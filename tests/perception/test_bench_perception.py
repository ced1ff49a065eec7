"""The perception benchmark's metrics, on poses with known errors."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp.bench import perception


def test_pose_errors_measure_the_box_centre_and_the_angle():
    T_centre_obj = np.eye(4)
    T_centre_obj[:3, 3] = (0.0, 0.0, -0.1)  # the object frame 10 cm below the centre of its box
    T_true = np.eye(4)
    T_true[:3, 3] = (0.5, 0.0, 0.8)
    centre_true = T_true[:3, 3] + np.array([0.0, 0.0, 0.1])
    # Turned 30 degrees about the vertical through the box centre, and moved 4 mm: the centre moves 4 mm only.
    R = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    T_est = np.eye(4)
    T_est[:3, :3] = R
    T_est[:3, 3] = centre_true + np.array([0.004, 0.0, 0.0]) - R @ np.array([0.0, 0.0, 0.1])
    pos_mm, rot_deg = perception._pose_errors(T_est, T_true, centre_true, T_centre_obj)
    assert abs(pos_mm - 4.0) < 1e-9 and abs(rot_deg - 30.0) < 1e-9


def test_summary_groups_by_category_and_object_count():
    rows = [
        {"category": "mug", "matched": True, "n_in_scene": 1, "pos_mm": 2.0, "rot_deg": 3.0, "pos_mm_icp": 4.0,
         "rot_deg_icp": 90.0, "pos_mm_floor": 1.0, "rot_deg_floor": 1.0},
        {"category": "mug", "matched": False, "n_in_scene": 2, "pos_mm_floor": 3.0, "rot_deg_floor": 2.0},
        {"category": "spray_bottle", "matched": True, "n_in_scene": 2, "pos_mm": 6.0, "rot_deg": 5.0,
         "pos_mm_icp": 6.0, "rot_deg_icp": 5.0},
    ]
    inter, union = np.array([1.0, 0.0, 3.0]), np.array([2.0, 0.0, 4.0])
    s = perception._summary(rows, inter, union, inter, union, [0.1], [0.02])
    assert s["detection_rate"] == 2 / 3 and s["n_objects"] == 3
    assert s["per_category"]["mug"]["detection_rate"] == 0.5 and s["per_category"]["mug"]["pos_err_mm_median"] == 2.0
    assert s["per_n_objects"]["2"]["n_objects"] == 2 and s["per_n_objects"]["2"]["rot_err_deg_median"] == 5.0
    assert s["rot_err_deg_median_icp_only"] == 47.5 and s["pos_err_mm_median_floor"] == 2.0  # floor over all
    assert abs(s["miou"] - np.mean([0.5, 0.0, 0.75])) < 1e-12
