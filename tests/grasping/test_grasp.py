"""The grasp type: pregrasp offset, 180-degree turn, checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp.errors import InputError, InvalidPoseError
from regrasp.grasping import Grasp


def _grasp():
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    T[:3, 3] = [0.01, 0.02, 0.1]
    return Grasp(T, width=0.05, quality=0.8, contacts_obj=np.zeros((2, 3)))


def test_pregrasp_is_behind_along_the_approach():
    g = _grasp()
    pre = g.T_obj_pregrasp(0.1)
    np.testing.assert_allclose(pre[:3, 3] + 0.1 * g.T_obj_grasp[:3, 2], g.T_obj_grasp[:3, 3], atol=1e-12)
    np.testing.assert_allclose(pre[:3, :3], g.T_obj_grasp[:3, :3])


def test_turn_keeps_approach_and_centre_and_flips_closing():
    g = _grasp()
    t = g.turned()
    np.testing.assert_allclose(t.T_obj_grasp[:3, 2], g.T_obj_grasp[:3, 2], atol=1e-12)
    np.testing.assert_allclose(t.T_obj_grasp[:3, 0], -g.T_obj_grasp[:3, 0], atol=1e-12)
    np.testing.assert_allclose(t.T_obj_grasp[:3, 3], g.T_obj_grasp[:3, 3], atol=1e-12)
    np.testing.assert_allclose(t.turned().T_obj_grasp, g.T_obj_grasp, atol=1e-12)


def test_bad_grasps():
    with pytest.raises(InvalidPoseError):
        Grasp(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(InputError):
        Grasp(np.eye(4), width=-1.0)
