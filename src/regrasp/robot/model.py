"""`RobotModel`: a robot description bound to its compiled MuJoCo model.

It resolves every name of the description to MuJoCo indices once, and offers the few queries the
rest of the project needs on a ``mujoco.MjData``: arm joint positions and servo targets, site poses
(end effector, grasp frame, camera optical frame), and the head camera's intrinsics::

    robot = RobotModel.default()            # or RobotModel.load("my_robot.json")
    data = robot.make_data()                # arms at their home pose, hands open
    T_world_grasp = robot.site_pose(data, robot.arm("functional").grasp_site)

Kinematics, IK and collision checking live in their own modules and take a ``RobotModel``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from regrasp.errors import KinematicsError, RobotDescriptionError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.robot.description import ArmDescription, RobotDescription, load_description
from regrasp.typing import FloatArray, IntArray, Pose, check_array

__all__ = ["DEFAULT_DESCRIPTION", "SWAPPED_DESCRIPTION", "ArmIndex", "RobotModel"]

_ASSETS = Path(__file__).resolve().parent / "assets"
#: The project's robot: gripper on the supportive left arm, five-finger hand on the functional right arm.
DEFAULT_DESCRIPTION = _ASSETS / "default.json"
#: The same robot with the roles swapped: mirrored five-finger hand on the functional left arm.
SWAPPED_DESCRIPTION = _ASSETS / "swapped.json"


@dataclass(frozen=True)
class ArmIndex:
    """MuJoCo indices of one arm.

    Attributes:
        joint_ids, qpos_adr, dof_adr, actuator_ids: (7,) int arrays in chain order.
        limits: (7, 2) float64 lower and upper joint limits.
        ee_site_id, grasp_site_id, base_body_id: ids of the arm's frames.
        hand_actuator_ids: ids of the hand's actuators, in the description's order.
    """

    description: ArmDescription
    joint_ids: IntArray
    qpos_adr: IntArray
    dof_adr: IntArray
    actuator_ids: IntArray
    limits: FloatArray
    ee_site_id: int
    grasp_site_id: int
    base_body_id: int
    hand_actuator_ids: IntArray


class RobotModel:
    """A :class:`RobotDescription` with its compiled MuJoCo model.

    Args:
        description: the robot description (names checked against the model here).
        model: the compiled ``mujoco.MjModel``; compiled from ``description.mjcf_path`` when omitted.

    Raises:
        RobotDescriptionError: the MJCF does not compile or lacks names the description uses.
    """

    def __init__(self, description: RobotDescription, model: Any | None = None) -> None:
        import mujoco

        if model is None:
            try:
                model = mujoco.MjModel.from_xml_path(str(description.mjcf_path))
            except Exception as exc:  # MuJoCo raises ValueError with the compiler's message
                raise RobotDescriptionError(f"MJCF {description.mjcf_path}", expected="a compilable model",
                                            got=str(exc)) from None
        description.validate(model)
        self.description = description
        self.model = model
        self._arms = {side: self._index(arm) for side, arm in description.arms.items()}
        self._camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, description.camera.name)
        self._optical_site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, description.camera.optical_site)

    # -- construction ---------------------------------------------------------------------------------

    @classmethod
    def load(cls, description_path: str | Path) -> RobotModel:
        """Return the robot described by the JSON file ``description_path`` (its MJCF beside it)."""
        return cls(load_description(description_path))

    @classmethod
    def default(cls, *, swapped: bool = False) -> RobotModel:
        """Return the project's robot; ``swapped`` gives the configuration with the arm roles swapped."""
        return cls.load(SWAPPED_DESCRIPTION if swapped else DEFAULT_DESCRIPTION)

    def spec(self) -> Any:
        """Return a fresh ``mujoco.MjSpec`` of the robot's MJCF, to add objects to and compile."""
        import mujoco

        return mujoco.MjSpec.from_file(str(self.description.mjcf_path))

    def _index(self, arm: ArmDescription) -> ArmIndex:
        import mujoco

        m = self.model
        jids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in arm.joints], dtype=np.int64)
        aids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in arm.actuators], dtype=np.int64)
        for name, a, j in zip(arm.actuators, aids, jids):
            if int(m.actuator_trnid[a, 0]) != int(j):
                raise RobotDescriptionError(f"arm {arm.side!r} actuator {name!r}",
                                            expected=f"driving joint {mujoco.mj_id2name(m, 3, j)!r}",
                                            got=f"joint {mujoco.mj_id2name(m, 3, int(m.actuator_trnid[a, 0]))!r}")
        limits = m.jnt_range[jids].astype(np.float64)
        home = np.asarray(arm.home)
        if np.any(home < limits[:, 0]) or np.any(home > limits[:, 1]):
            raise RobotDescriptionError(f"arm {arm.side!r} home", expected="inside the joint limits",
                                        got=f"{arm.home}")
        return ArmIndex(
            description=arm,
            joint_ids=jids,
            qpos_adr=m.jnt_qposadr[jids].astype(np.int64),
            dof_adr=m.jnt_dofadr[jids].astype(np.int64),
            actuator_ids=aids,
            limits=limits,
            ee_site_id=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, arm.ee_site),
            grasp_site_id=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, arm.grasp_site),
            base_body_id=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, arm.base_body),
            hand_actuator_ids=np.array(
                [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in arm.hand.actuators], dtype=np.int64
            ),
        )

    # -- arms -----------------------------------------------------------------------------------------

    @property
    def arm_names(self) -> tuple[str, ...]:
        """The arms' keys (sides), in the description's order."""
        return tuple(self._arms)

    def arm(self, name: str) -> ArmDescription:
        """Return the description of arm ``name`` (a side or "supportive" / "functional")."""
        return self.description.arm(name)

    def arm_index(self, name: str) -> ArmIndex:
        """Return the MuJoCo indices of arm ``name`` (a side or a role)."""
        return self._arms[self.description.arm(name).side]

    def joint_limits(self, name: str) -> FloatArray:
        """Return the (7, 2) lower/upper limits of arm ``name``."""
        return self.arm_index(name).limits.copy()

    def _check_q(self, name: str, q: object) -> tuple[ArmIndex, FloatArray]:
        idx = self.arm_index(name)
        q_arr = check_array("q", q, (len(idx.joint_ids),))
        return idx, q_arr

    def arm_qpos(self, data: Any, name: str) -> FloatArray:
        """Return the (7,) joint positions of arm ``name`` in ``data``."""
        return np.array(data.qpos[self.arm_index(name).qpos_adr], dtype=np.float64)

    def set_arm_qpos(self, data: Any, name: str, q: object, *, check_limits: bool = True) -> None:
        """Set arm ``name``'s joint positions (7,) in ``data`` (and its servo targets to the same).

        Raises:
            ShapeError, NonFiniteError: bad ``q``.
            KinematicsError: ``check_limits`` and ``q`` outside the joint limits.
        """
        idx, q_arr = self._check_q(name, q)
        if check_limits:
            self._check_limits(idx, q_arr)
        data.qpos[idx.qpos_adr] = q_arr
        data.qvel[idx.dof_adr] = 0.0
        data.ctrl[idx.actuator_ids] = q_arr

    def set_arm_ctrl(self, data: Any, name: str, q: object) -> None:
        """Set the position-servo targets (7,) of arm ``name`` (clipped to the joint limits by MuJoCo)."""
        idx, q_arr = self._check_q(name, q)
        data.ctrl[idx.actuator_ids] = q_arr

    @staticmethod
    def _check_limits(idx: ArmIndex, q: FloatArray) -> None:
        lo, hi = idx.limits[:, 0], idx.limits[:, 1]
        bad = np.nonzero((q < lo - 1e-9) | (q > hi + 1e-9))[0]
        if bad.size:
            names = [idx.description.joints[i] for i in bad]
            raise KinematicsError(
                f"arm {idx.description.side!r} configuration",
                expected="joint values within limits",
                got=", ".join(f"{n}={q[i]:.3f} not in [{lo[i]:.3f}, {hi[i]:.3f}]" for n, i in zip(names, bad)),
            )

    # -- states ---------------------------------------------------------------------------------------

    def make_data(self) -> Any:
        """Return a new ``mujoco.MjData`` with both arms at home, hands open, kinematics computed."""
        import mujoco

        from regrasp.robot.hands import Hand

        data = mujoco.MjData(self.model)
        for side in self._arms:
            self.set_arm_qpos(data, side, self.description.arms[side].home)
            Hand(self, side).open(data)
        mujoco.mj_forward(self.model, data)
        return data

    def site_pose(self, data: Any, site: str | int) -> Pose:
        """Return ``T_world_site`` (4, 4) of a site (name or id) from ``data``'s kinematics."""
        import mujoco

        sid = site if isinstance(site, int) else mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, site)
        if sid < 0:
            raise RobotDescriptionError(f"site {site!r}", expected="a site of the model", got="no such site")
        T = np.eye(4)
        T[:3, :3] = data.site_xmat[sid].reshape(3, 3)
        T[:3, 3] = data.site_xpos[sid]
        return T

    def T_world_ee(self, data: Any, name: str) -> Pose:
        """Return the end-effector (flange) pose of arm ``name``."""
        return self.site_pose(data, self.arm_index(name).ee_site_id)

    def T_world_grasp(self, data: Any, name: str) -> Pose:
        """Return the grasp-frame pose of arm ``name``."""
        return self.site_pose(data, self.arm_index(name).grasp_site_id)

    def T_ee_grasp(self, name: str) -> Pose:
        """Return the constant pose of arm ``name``'s grasp frame in its end-effector frame."""
        idx = self.arm_index(name)
        return _site_local(self.model, idx.ee_site_id, inverse=True) @ _site_local(self.model, idx.grasp_site_id)

    # -- camera ---------------------------------------------------------------------------------------

    @property
    def camera_name(self) -> str:
        """Name of the head camera in the MJCF."""
        return self.description.camera.name

    def camera_intrinsics(self) -> CameraIntrinsics:
        """Return the head camera's pinhole intrinsics as the MJCF defines them."""
        m, c = self.model, self._camera_id
        width, height = (int(v) for v in m.cam_resolution[c])
        sensor = m.cam_sensorsize[c]
        if not np.all(sensor > 0):
            # fovy-only camera: square pixels, principal point at the centre.
            f = 0.5 * height / np.tan(np.radians(m.cam_fovy[c]) / 2.0)
            return CameraIntrinsics(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)
        fx_len, fy_len, px, py = m.cam_intrinsic[c]
        fx = fx_len * width / sensor[0]
        fy = fy_len * height / sensor[1]
        # MuJoCo's principal offsets are lengths on the sensor; the sign matches render.py's setter
        # (principal_pixel = image centre - principal point).
        cx = (width - 1) / 2.0 - px * width / sensor[0]
        cy = (height - 1) / 2.0 - py * height / sensor[1]
        return CameraIntrinsics(width, height, float(fx), float(fy), float(cx), float(cy))

    def T_world_camera(self, data: Any) -> Pose:
        """Return the head camera's optical frame (OpenCV: x right, y down, z forward) in the world.

        Computed from the MuJoCo camera and the description's ``R_mjcam_opencv``; the description's
        optical site gives the same pose (checked in the tests).
        """
        T = np.eye(4)
        T[:3, :3] = data.cam_xmat[self._camera_id].reshape(3, 3) @ self.description.camera.R_mjcam_opencv
        T[:3, 3] = data.cam_xpos[self._camera_id]
        return T


def _site_local(model: Any, site: int, *, inverse: bool = False) -> Pose:
    """Pose of a site in its body frame (or the inverse)."""
    from scipy.spatial.transform import Rotation

    w, x, y, z = model.site_quat[site]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    T[:3, 3] = model.site_pos[site]
    if inverse:
        Ti = np.eye(4)
        Ti[:3, :3] = T[:3, :3].T
        Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
        return Ti
    return T

