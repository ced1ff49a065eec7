"""Robot self-filtering: the pixels of a head-camera frame that show the robot itself.

The head camera sees the robot's own arms and hands (at home, and holding the object at the
observation pose). Like a real robot's self filter (rendering its URDF at the measured joint states),
:class:`SelfFilter` renders the robot's own model from the camera at the measured configuration and
returns the pixels it covers, dilated a little for calibration and finger-posture slack; perception
then ignores them (a blue gripper is otherwise a fine spray bottle to a network).
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
from scipy.ndimage import binary_dilation

from regrasp.errors import ShapeError
from regrasp.perception.frame import RGBDFrame
from regrasp.robot.model import RobotModel
from regrasp.typing import FloatArray

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

__all__ = ["SelfFilter"]


class SelfFilter:
    """Masks the robot's own body in frames of its head camera.

    Args:
        robot: the robot (its compiled model; nothing but the robot and its static world in it).
        dilation_px: pixels the rendered robot mask grows by.
    """

    def __init__(self, robot: RobotModel, *, dilation_px: int = 3) -> None:
        self.robot = robot
        m = robot.model
        self._data = mujoco.MjData(m)
        K = robot.camera_intrinsics()
        self._renderer = mujoco.Renderer(m, height=K.height, width=K.width)
        self._renderer.enable_segmentation_rendering()
        # Robot geoms: those on a body other than the world's (the table and floor belong to the world).
        self._robot_geom = np.asarray(m.geom_bodyid) != 0
        self._dilation = int(dilation_px)

    def mask(self, qpos: FloatArray) -> np.ndarray:
        """Return (H, W) bool: pixels of the robot with its joints at ``qpos`` ((nq,) of the robot's model)."""
        m = self.robot.model
        q = np.asarray(qpos, dtype=np.float64)
        if q.shape != (m.nq,):
            raise ShapeError("robot qpos", expected=f"shape ({m.nq},)", got=f"shape {q.shape}")
        self._data.qpos[:] = q
        mujoco.mj_forward(m, self._data)
        self._renderer.update_scene(self._data, camera=self.robot.camera_name)
        seg = self._renderer.render()
        ids, types = seg[..., 0], seg[..., 1]
        geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
        out = np.zeros(ids.shape, dtype=bool)
        out[geom] = self._robot_geom[ids[geom]]
        if self._dilation > 0:
            out = binary_dilation(out, iterations=self._dilation)
        return out

    def apply(self, frame: RGBDFrame, qpos: FloatArray) -> RGBDFrame:
        """Return ``frame`` with the robot's pixels' depth removed (0 = no reading)."""
        robot = self.mask(qpos)
        depth = frame.depth.copy()
        depth[robot] = 0.0
        return replace(frame, depth=depth)

    def close(self) -> None:
        self._renderer.close()
