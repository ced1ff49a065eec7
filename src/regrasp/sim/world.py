"""`SimWorld`: the MuJoCo world a trial runs in — the robot, its table, one object — and how to act and sense in it.

Three kinds of methods, kept apart on purpose:

* **sensing** (:meth:`SimWorld.arm_q`, :meth:`SimWorld.render_head`): what a real robot would deliver,
  joint encoders and the head camera's RGB-D frame with Kinect-like depth noise. The pipeline may use
  these and nothing else of the world.
* **acting** (:meth:`SimWorld.move`, :meth:`SimWorld.hand`, :meth:`SimWorld.hand_width`,
  :meth:`SimWorld.set_index`, :meth:`SimWorld.settle`, :meth:`SimWorld.step`): joint-space motions of both
  arms through position servos, hand commands through :class:`regrasp.robot.hands.Hand`. A motion's
  waypoints are checked (finite, within the joint limits, starting at the arm's measured position)
  before anything moves, so the robot never executes an unchecked motion.
* **ground truth** (:meth:`SimWorld.T_world_obj_true`, :meth:`SimWorld.trigger_angle`,
  :meth:`SimWorld.touching`, :meth:`SimWorld.on_table`, :meth:`SimWorld.object_mask_true`): for the success
  metrics and the tests only. **The pipeline must not call them**; a test of the episode guards this.

Pictures and video: :meth:`SimWorld.render_view` renders an external view (a default ``overview`` camera
in front of the robot, any model camera, or any pose), and :meth:`SimWorld.start_recording` /
:meth:`SimWorld.stop_recording` collect frames while the physics steps (``regrasp.sim.video.write_video``
writes them).

Physics: the robot's MJCF sets the contact model that lets grasps hold (elliptic cones, impratio 10,
noslip iterations; measured in tests/robot/test_hands.py); arm bodies are gravity compensated, so the
position servos only carry what the hands hold. Motions add a velocity feed-forward to the servo
targets (the servo's and the joint's damping would otherwise make the arm lag the trajectory by
(kv + damping) / kp * speed, about 3 degrees at 1 rad/s).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from regrasp.config import option
from regrasp.errors import ConfigError, ExecutionError, SimulationError, UnknownNameError
from regrasp.objects.instance import ObjectInstance
from regrasp.perception.frame import RGBDFrame
from regrasp.robot.hands import COMMANDS, Hand
from regrasp.robot.model import RobotModel
from regrasp.sim.objects import DecompositionConfig, ObjectBodyConfig, ObjectNames, add_object
from regrasp.typing import FloatArray, Pose, check_array

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402  (MUJOCO_GL must be set before the import)

__all__ = ["OVERVIEW_CAMERA", "Contact", "MoveResult", "SimConfig", "SimWorld"]

#: Name of the external camera that shows both arms, the table and the object.
OVERVIEW_CAMERA = "overview"
_VIEW_CAMERA = "view_free"
#: Where the overview camera stands and what it looks at (world frame).
_OVERVIEW_EYE = (1.55, -0.85, 1.55)
_OVERVIEW_TARGET = (0.38, 0.02, 0.88)


@dataclass(frozen=True)
class SimConfig:
    """Physical and sensing parameters of the simulated world."""

    density: float = option(450.0, "object density, kg/m^3, applied to the closed mesh volume")
    mass_min: float = option(0.15, "lower bound of the object's mass, kg")
    mass_max: float = option(0.7, "upper bound of the object's mass, kg (a large mesh at the density would be "
                             "heavier than a hand carries)")
    friction: float = option(0.8, "object sliding friction (used for all its contacts)")
    rolling_friction: float = option(0.002, "object rolling friction, m (0 = none; a lying cylinder then rolls "
                                     "on and off the table)")
    trigger_stiffness: float = option(0.15, "return spring of the spray bottle's trigger, N m/rad")
    trigger_damping: float = option(0.004, "damping of the trigger's hinge, N m s/rad")
    trigger_preload: float = option(0.1, "rad; the spring's rest angle lies this far behind the trigger's rest stop")
    noise: bool = option(True, "Kinect-like noise on the head camera's depth")
    timestep: float = option(0.002, "physics timestep, s (the robot's MJCF value)")
    decomposition_threshold: float = option(0.05, "CoACD concavity threshold of the object's convex parts")
    decomposition_cache: str = option("", "folder to keep convex decompositions in ('' = memory only)")
    object_rgba: tuple[float, float, float, float] = option((0.25, 0.55, 0.85, 1.0), "object colour", cli=False)
    first_waypoint_tolerance: float = option(
        0.05, "rad; a motion's first waypoint may differ this much from the arm's measured position", cli=False)
    settle_velocity: float = option(0.05, "rad/s; a hand has settled when its joints move slower", cli=False)

    def body_config(self) -> ObjectBodyConfig:
        """The object-body parameters these settings imply."""
        return ObjectBodyConfig(
            density=self.density, mass_range=(self.mass_min, self.mass_max), friction=self.friction,
            rolling_friction=self.rolling_friction,
            trigger_stiffness=self.trigger_stiffness, trigger_damping=self.trigger_damping,
            trigger_preload=self.trigger_preload, rgba=self.object_rgba,
            decomposition=DecompositionConfig(threshold=self.decomposition_threshold,
                                              cache_dir=self.decomposition_cache),
        )


class Contact(NamedTuple):
    """A contact of a robot geom with the static world or the other arm during a motion."""

    robot_geom: str
    other_geom: str
    hand: bool  # the robot geom belongs to the hand (fingers, palm), not to an arm link


@dataclass(frozen=True)
class MoveResult:
    """What happened during :meth:`SimWorld.move`.

    Attributes:
        final_error: side -> largest joint error (rad) between the measured and the final waypoint,
            after settling.
        max_error: side -> largest joint error (rad) between the measured and the commanded trajectory.
        contacts: robot geoms that touched the table, the torso or the other arm (each pair once).
        duration: simulated seconds of the motion, settling included.
        stopped: the motion was stopped early on a contact (``stop_on_contact``).
    """

    final_error: dict[str, float]
    max_error: dict[str, float]
    contacts: tuple[Contact, ...] = field(default=())
    duration: float = 0.0
    stopped: bool = False

    @property
    def collided(self) -> bool:
        """Whether any robot geom touched the static world or the other arm."""
        return bool(self.contacts)

    def reached(self, tolerance: float = 0.02) -> bool:
        """Whether every arm ended within ``tolerance`` rad of its target."""
        return all(e <= tolerance for e in self.final_error.values())


def _look_at_quat(eye: tuple[float, ...], target: tuple[float, ...]) -> list[float]:
    """MuJoCo (w, x, y, z) orientation of a camera at ``eye`` looking at ``target``, world z up."""
    from regrasp.sim.render import R_MJCAM_CVCAM, look_at

    T = look_at(np.asarray(eye, dtype=float), np.asarray(target, dtype=float))
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(T[:3, :3] @ R_MJCAM_CVCAM).reshape(9))
    return q.tolist()


# Geom classes for contact bookkeeping.
_OTHER, _STATIC, _OBJECT = 0, 1, 2


class SimWorld:
    """The robot at its table with one object; build with :meth:`SimWorld.build`.

    Attributes:
        robot: the robot bound to this world's compiled model (its indices are this model's).
        model, data: MuJoCo's model and state.
        instance: the object instance (ground truth: metrics and tests only).
        config: the settings it was built with.
        names: what the object added to the model (body, joint, geoms, trigger).
    """

    def __init__(self, robot: RobotModel, instance: ObjectInstance, names: ObjectNames, config: SimConfig) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.make_data()
        self.instance = instance
        self.names = names
        self.config = config
        m = self.model
        self._hands = {side: Hand(robot, side) for side in robot.arm_names}
        self._obj_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, names.body)
        obj_joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, names.joint)
        self._obj_qadr = int(m.jnt_qposadr[obj_joint])
        self._obj_dof = int(m.jnt_dofadr[obj_joint])
        self._held_qpos: np.ndarray | None = None
        self._trigger_jid = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, names.trigger_joint)
                             if names.trigger_joint else -1)
        self._table_geoms = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, robot.description.table_geom)])
        self._obj_geoms = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in names.geoms])
        # Geom classes: static world, object, each arm (by side), each hand.
        body_parent = m.body_parentid
        self._geom_class = np.full(m.ngeom, _OTHER, dtype=np.int64)
        static_names = set(robot.description.static_geoms) | {robot.description.table_geom}
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            if name in static_names or int(m.geom_bodyid[g]) == 0:
                self._geom_class[g] = _STATIC
        self._geom_class[self._obj_geoms] = _OBJECT
        self._arm_class: dict[str, int] = {}
        self._hand_geoms: dict[str, np.ndarray] = {}
        self._is_hand_geom = np.zeros(m.ngeom, dtype=bool)
        for k, side in enumerate(robot.arm_names):
            idx = robot.arm_index(side)
            root = int(m.jnt_bodyid[idx.joint_ids[0]])
            palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.arm(side).hand.palm_body)
            in_arm = np.array([_descends(body_parent, b, root) for b in range(m.nbody)])
            in_hand = np.array([_descends(body_parent, b, palm) for b in range(m.nbody)])
            cls = 10 + k
            self._arm_class[side] = cls
            arm_geoms = np.flatnonzero(in_arm[m.geom_bodyid])
            self._geom_class[arm_geoms] = cls
            hand_geoms = np.flatnonzero(in_hand[m.geom_bodyid] & ((m.geom_contype != 0) | (m.geom_conaffinity != 0)))
            self._hand_geoms[side] = hand_geoms
            self._is_hand_geom[hand_geoms] = True
        # Velocity feed-forward gain per arm joint: (servo kv + joint damping) / kp.
        self._ff: dict[str, FloatArray] = {}
        for side in robot.arm_names:
            idx = robot.arm_index(side)
            kp = m.actuator_gainprm[idx.actuator_ids, 0]
            kv = -m.actuator_biasprm[idx.actuator_ids, 2]
            self._ff[side] = (kv + m.dof_damping[idx.dof_adr]) / kp
        self._renderers: dict[tuple[int, int], Any] = {}
        self._recording: _Recording | None = None
        mujoco.mj_forward(m, self.data)

    # ------------------------------------------------------------------------------------ building

    @classmethod
    def build(cls, robot: RobotModel, instance: ObjectInstance, T_world_obj: object, *,
              config: SimConfig | None = None) -> SimWorld:
        """Return the world of ``robot`` with ``instance`` placed at ``T_world_obj`` (4, 4), arms at home.

        The object is a free body (convex parts for contacts, mass from volume and density, the
        trigger on a sprung hinge); the world also gets the ``overview`` camera and a movable one for
        :meth:`render_view`. Nothing is stepped: call :meth:`settle` to let the object come to rest.

        Raises:
            InvalidPoseError, ShapeError: ``T_world_obj`` is not a rigid pose.
            ConfigError: bad settings (timestep, density, mass range).
            MeshError: the object's mesh is not watertight.
            SimulationError: the model does not compile.
        """
        from regrasp.geometry.transforms import check_pose

        cfg = config or SimConfig()
        T = check_pose("T_world_obj", T_world_obj)
        if not (np.isfinite(cfg.timestep) and 0.0 < cfg.timestep <= 0.01):
            raise ConfigError("timestep", expected="a timestep in (0, 0.01] s", got=repr(cfg.timestep))
        if not (cfg.friction > 0 and cfg.trigger_stiffness >= 0 and cfg.trigger_damping >= 0):
            raise ConfigError("object physics", expected="friction > 0, trigger stiffness and damping >= 0",
                              got=f"{cfg.friction}, {cfg.trigger_stiffness}, {cfg.trigger_damping}")
        spec = robot.spec()
        spec.option.timestep = cfg.timestep
        names = add_object(spec, instance, T, cfg.body_config())
        # Cameras on bodies added after the robot's: the robot's own camera (and every other robot
        # index: bodies, joints, geoms, sites, actuators) keeps its id in the world's model.
        mount = spec.worldbody.add_body(name=f"{OVERVIEW_CAMERA}_mount")
        mount.add_camera(name=OVERVIEW_CAMERA, pos=list(_OVERVIEW_EYE),
                         quat=_look_at_quat(_OVERVIEW_EYE, _OVERVIEW_TARGET), fovy=45.0)
        view = spec.worldbody.add_body(name=_VIEW_CAMERA, mocap=True)
        view.add_camera(name=_VIEW_CAMERA, fovy=45.0)
        try:
            model = spec.compile()
        except Exception as exc:  # MuJoCo raises ValueError with its compiler's message
            raise SimulationError("simulation world", expected="a compilable model", got=str(exc)) from None
        return cls(RobotModel(robot.description, model=model), instance, names, cfg)

    def close(self) -> None:
        """Free the renderers' OpenGL contexts."""
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def time(self) -> float:
        """Simulated time, s."""
        return float(self.data.time)

    @property
    def object_mass(self) -> float:
        """Mass of the object's main body, kg (the trigger's is ``names.trigger_mass``)."""
        return float(self.model.body_mass[self._obj_body])

    # ------------------------------------------------------------------------------------ stepping

    def step(self, seconds: float) -> None:
        """Advance the physics by ``seconds`` with the current servo targets."""
        self._advance(self._steps(seconds))

    def settle(self, seconds: float = 0.5) -> None:
        """Step ``seconds`` with every arm holding its measured position (servo targets set to it)."""
        for side in self.robot.arm_names:
            self.robot.set_arm_ctrl(self.data, side, self._clip(side, self.arm_q(side)))
        self.step(seconds)

    def settle_object(self, *, max_seconds: float = 3.0, speed: float = 0.005) -> bool:
        """Step, arms holding, until the object is at rest (every point slower than ``speed`` m/s for 0.2 s).

        Returns whether it came to rest within ``max_seconds``. A lying object placed by a protocol
        may roll or topple first; the pose it ends in is the one the cameras see.
        """
        for side in self.robot.arm_names:
            self.robot.set_arm_ctrl(self.data, side, self._clip(side, self.arm_q(side)))
        chunk = max(1, self._steps(0.05))
        quiet_needed = self._steps(0.2)
        quiet = 0
        extent = float(np.linalg.norm(self.instance.mesh.extents))
        for _ in range(int(np.ceil(self._steps(max_seconds) / chunk))):
            self._advance(chunk)
            v = self.data.qvel[self._obj_dof:self._obj_dof + 6]
            fast = float(np.linalg.norm(v[:3])) + 0.5 * extent * float(np.linalg.norm(v[3:]))
            quiet = quiet + chunk if fast < speed else 0
            if quiet >= quiet_needed:
                return True
        return False

    def _steps(self, seconds: float) -> int:
        if not (np.isfinite(seconds) and seconds >= 0):
            raise ConfigError("duration", expected="a finite time >= 0 s", got=repr(seconds))
        return int(round(seconds / self.model.opt.timestep))

    def _advance(self, n: int) -> None:
        m, d = self.model, self.data
        a, v = self._obj_qadr, self._obj_dof
        for _ in range(n):
            mujoco.mj_step(m, d)
            if self._held_qpos is not None:
                d.qpos[a:a + 7] = self._held_qpos
                d.qvel[v:v + 6] = 0.0
            if self._recording is not None:
                self._recording.maybe_capture(self)
        if not np.all(np.isfinite(d.qpos)):
            raise SimulationError("physics", expected="a finite state", got="NaN or inf in qpos",
                                  hint="the simulation diverged; a smaller timestep may help")

    # ------------------------------------------------------------------------------------ sensing

    def arm_q(self, side: str) -> FloatArray:
        """Return the (7,) measured joint positions of arm ``side`` (a side or a role)."""
        return self.robot.arm_qpos(self.data, side)

    def head_intrinsics(self) -> Any:
        """The head camera's :class:`~regrasp.geometry.camera.CameraIntrinsics`."""
        return self.robot.camera_intrinsics()

    def render_head(self, rng: np.random.Generator) -> RGBDFrame:
        """Return the head camera's RGB-D frame of the whole scene (robot included); depth noisy per config."""
        K = self.robot.camera_intrinsics()
        renderer = self._renderer(K.width, K.height)
        cam = self.robot.camera_name
        renderer.update_scene(self.data, camera=cam)
        rgb = renderer.render().copy()
        depth = self._render_depth(renderer, cam)
        if self.config.noise:
            from regrasp.perception.noise import apply_depth_noise

            depth = apply_depth_noise(depth, K, rng)
        return RGBDFrame(rgb=rgb, depth=depth.astype(np.float32), intrinsics=K,
                         T_world_cam=self.robot.T_world_camera(self.data))

    def _render_depth(self, renderer: Any, camera: str | int) -> np.ndarray:
        renderer.enable_depth_rendering()
        renderer.update_scene(self.data, camera=camera)
        depth = renderer.render().astype(np.float32)
        renderer.disable_depth_rendering()
        far = self.model.vis.map.zfar * self.model.stat.extent
        depth[depth >= 0.999 * far] = 0.0
        return depth

    def _renderer(self, width: int, height: int) -> Any:
        key = (width, height)
        if key not in self._renderers:
            if width > self.model.vis.global_.offwidth or height > self.model.vis.global_.offheight:
                raise ConfigError("image size", expected=f"at most {self.model.vis.global_.offwidth} x "
                                  f"{self.model.vis.global_.offheight}", got=f"{width} x {height}")
            self._renderers[key] = mujoco.Renderer(self.model, height, width)
        return self._renderers[key]

    # ------------------------------------------------------------------------------------ acting

    def move(self, paths: Mapping[str, object], *, max_joint_speed: float = 1.0, settle_s: float = 0.3,
             stop_on_contact: bool = False) -> MoveResult:
        """Move the arms along joint-space waypoints in one synchronised motion; return how it went.

        Args:
            paths: side (or role) -> (K, 7) joint waypoints, the first row at the arm's measured position
                (within ``config.first_waypoint_tolerance``). Arms not named hold their position.
            max_joint_speed: rad/s, the fastest any joint moves. Each arm's path is linear between
                waypoints, segment durations proportional to their largest joint change; one smooth
                (minimum-jerk) time scaling carries all arms from start to end together.
            settle_s: seconds to hold the final waypoints after the motion.
            stop_on_contact: stop at the first contact of a robot geom with the table, the torso or the
                other arm: the arms then hold where they are (``stopped`` in the result).

        Raises:
            ExecutionError: a waypoint is not finite, lies outside the joint limits, or the path does not
                start at the arm's position; nothing has moved then. (The first waypoint is checked
                against the measured position only: MuJoCo's joint limits are soft, and a loaded arm may
                stand a little beyond one; the motion then starts from the limit.)
            ShapeError: a path is not (K, 7).
            UnknownNameError: an unknown side.
            ConfigError: a non-positive speed or negative settling time.
        """
        if not (np.isfinite(max_joint_speed) and max_joint_speed > 0):
            raise ConfigError("max_joint_speed", expected="a speed > 0 rad/s", got=repr(max_joint_speed))
        checked = {self.robot.arm(side).side: self._check_path(side, path) for side, path in paths.items()}
        # Path parameter per arm: cumulative segment "durations" (largest joint change), normalised.
        knots: dict[str, FloatArray] = {}
        longest = 0.0
        for side, q in checked.items():
            seg = np.abs(np.diff(q, axis=0)).max(axis=1) if len(q) > 1 else np.zeros(0)
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            longest = max(longest, float(cum[-1]))
            knots[side] = cum / cum[-1] if cum[-1] > 0 else np.linspace(0.0, 1.0, len(q))
        # Minimum-jerk scaling s(t) = 10u^3 - 15u^4 + 6u^5 peaks at 1.875 x the mean speed.
        duration = 1.875 * longest / max_joint_speed
        dt = self.model.opt.timestep
        n = int(np.ceil(duration / dt)) if duration > 0 else 0
        t0 = self.time
        max_err = {side: 0.0 for side in checked}
        contacts: dict[tuple[str, str], Contact] = {}
        stopped = False
        for i in range(1, n + 1):
            u = min(1.0, i / n)
            s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
            ds = 30.0 * u * u * (1.0 - u) ** 2 / duration  # ds/dt
            for side, q in checked.items():
                q_des, dq_ds = _interp(knots[side], q, s)
                ctrl = q_des + self._ff[side] * dq_ds * ds
                self.robot.set_arm_ctrl(self.data, side, self._clip(side, ctrl))
            self._advance(1)
            for side, q in checked.items():
                q_des, _ = _interp(knots[side], q, s)
                max_err[side] = max(max_err[side], float(np.abs(self.arm_q(side) - q_des).max()))
            self._collect_contacts(contacts)
            if stop_on_contact and contacts:
                stopped = True
                break
        for side, q in checked.items():
            self.robot.set_arm_ctrl(self.data, side, self._clip(side, self.arm_q(side) if stopped else q[-1]))
        n_settle = self._steps(settle_s)
        for _ in range(n_settle):
            self._advance(1)
            self._collect_contacts(contacts)
        final = {side: float(np.abs(self.arm_q(side) - q[-1]).max()) for side, q in checked.items()}
        for side in final:
            max_err[side] = max(max_err[side], final[side])
        return MoveResult(final, max_err, tuple(contacts.values()), self.time - t0, stopped)

    def _check_path(self, side: str, path: object) -> FloatArray:
        q = check_array(f"path of arm {side!r}", path, ("K", 7), finite=False)
        if len(q) == 0:
            raise ExecutionError(f"path of arm {side!r}", expected="at least one waypoint", got="none")
        if not np.all(np.isfinite(q)):
            bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
            raise ExecutionError(f"path of arm {side!r}", expected="finite waypoints",
                                 got=f"NaN or inf in waypoint(s) {bad.tolist()}")
        gap = float(np.abs(q[0] - self.arm_q(side)).max())
        if gap > self.config.first_waypoint_tolerance:
            raise ExecutionError(f"path of arm {side!r}",
                                 expected=f"a first waypoint within {self.config.first_waypoint_tolerance} rad "
                                 "of the arm's measured position",
                                 got=f"{gap:.3f} rad away", hint="start the path at world.arm_q(side)")
        # The first waypoint is where the arm is; MuJoCo's joint limits are soft, so a loaded arm may
        # stand a little beyond one. The motion starts from the limit; every later waypoint must be
        # within the limits exactly.
        limits = self.robot.joint_limits(side)
        q = q.copy()
        q[0] = np.clip(q[0], limits[:, 0], limits[:, 1])
        below, above = q < limits[:, 0] - 1e-9, q > limits[:, 1] + 1e-9
        if np.any(below | above):
            k, j = np.argwhere(below | above)[0]
            joint = self.robot.arm(side).joints[j]
            raise ExecutionError(f"path of arm {side!r}", expected="waypoints within the joint limits",
                                 got=f"waypoint {k}: {joint}={q[k, j]:.4f} not in "
                                 f"[{limits[j, 0]:.4f}, {limits[j, 1]:.4f}]",
                                 hint="the robot executes only checked motions")
        return q

    def _clip(self, side: str, q: FloatArray) -> FloatArray:
        limits = self.robot.arm_index(side).limits
        return np.clip(q, limits[:, 0], limits[:, 1])

    def _collect_contacts(self, out: dict[tuple[str, str], Contact]) -> None:
        d = self.data
        if d.ncon == 0:
            return
        g1 = d.contact.geom1[: d.ncon]
        g2 = d.contact.geom2[: d.ncon]
        c1, c2 = self._geom_class[g1], self._geom_class[g2]
        arm1, arm2 = c1 >= 10, c2 >= 10
        hit = (arm1 & ((c2 == _STATIC) | (arm2 & (c2 != c1)))) | (arm2 & (c1 == _STATIC))
        for a, b in zip(g1[hit], g2[hit]):
            robot_g, other = (a, b) if self._geom_class[a] >= 10 else (b, a)
            key = (_geom_name(self.model, robot_g), _geom_name(self.model, other))
            if key not in out:
                out[key] = Contact(key[0], key[1], bool(self._is_hand_geom[robot_g]))

    def hand(self, side: str, command: str, *, seconds: float = 0.6) -> None:
        """Command the hand of arm ``side``: "open", "close", "preshape" (or a grasp mode); step until it settles.

        Steps at least 0.1 s and at most ``seconds``, stopping once the hand's joints move slower than
        ``config.settle_velocity`` (fingers closed on an object, or at their targets).
        """
        hand = self._hand(side)
        if command not in COMMANDS and command not in hand.description.modes:
            raise UnknownNameError("hand command", expected=f"one of {list(COMMANDS) + list(hand.description.modes)}",
                                   got=repr(command))
        hand.apply(self.data, command)
        self._settle_hand(side, seconds)

    def hand_width(self, side: str, width: float, *, margin: float = 0.01, seconds: float = 0.6) -> float:
        """Preshape the hand of ``side`` opened to ``width + margin`` (m); step until it settles; return the target."""
        target = self._hand(side).preshape_for_width(self.data, width, margin=margin)
        self._settle_hand(side, seconds)
        return target

    def index_range(self, side: str) -> tuple[float, float]:
        """The (open, closed) target range of the index finger of ``side``'s hand."""
        return self._hand(side).index_range()

    def set_index(self, side: str, fraction: float, *, seconds: float = 0.5) -> None:
        """Drive the index finger of ``side``'s hand alone to ``fraction`` of its range (0 open .. 1 closed).

        Steps ``seconds`` (the finger pulls against what it meets, e.g. the trigger's spring).

        Raises:
            ConfigError: ``fraction`` outside [0, 1].
            KinematicsError: the hand has no separately actuated index finger.
        """
        if not (np.isfinite(fraction) and 0.0 <= fraction <= 1.0):
            raise ConfigError("index fraction", expected="a value in [0, 1]", got=repr(fraction))
        hand = self._hand(side)
        lo, hi = hand.index_range()
        hand.set_index(self.data, lo + fraction * (hi - lo))
        self.step(seconds)

    def _hand(self, side: str) -> Hand:
        return self._hands[self.robot.arm(side).side]

    def _settle_hand(self, side: str, seconds: float) -> None:
        m = self.model
        dofs = self._hand_dofs(side)
        n_max = self._steps(seconds)
        n_min = min(n_max, self._steps(0.1))
        chunk = max(1, self._steps(0.02))
        done = 0
        while done < n_max:
            k = min(chunk, n_max - done)
            self._advance(k)
            done += k
            if done >= n_min and float(np.abs(self.data.qvel[dofs]).max(initial=0.0)) < self.config.settle_velocity:
                break
        del m

    def _hand_dofs(self, side: str) -> np.ndarray:
        m = self.model
        palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.robot.arm(side).hand.palm_body)
        joints = [j for j in range(m.njnt) if _descends(m.body_parentid, int(m.jnt_bodyid[j]), palm)]
        return np.array([m.jnt_dofadr[j] for j in joints], dtype=np.int64)

    # ------------------------------------------------------------------ ground truth (metrics, tests)

    def T_world_obj_true(self) -> Pose:
        """Ground truth (metrics and tests only): the object's pose (4, 4)."""
        d, b = self.data, self._obj_body
        T = np.eye(4)
        T[:3, :3] = d.xmat[b].reshape(3, 3)
        T[:3, 3] = d.xpos[b]
        return T

    def set_arm_q(self, side: str, q: object) -> None:
        """Scene set-up and tests only: put arm ``side`` at ``q`` (7,) at rest, servo targets there.

        A teleport, not a motion (nothing is checked against collisions): trials start at home and move.

        Raises:
            KinematicsError: ``q`` outside the joint limits.
        """
        self.robot.set_arm_qpos(self.data, side, q)
        mujoco.mj_forward(self.model, self.data)

    def set_object_pose(self, T_world_obj: object) -> None:
        """Ground truth (tests and scene set-up only): put the object at ``T_world_obj`` (4, 4), at rest."""
        from regrasp.geometry.transforms import check_pose

        T = check_pose("T_world_obj", T_world_obj)
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(T[:3, :3]).reshape(9))
        a = self._obj_qadr
        self.data.qpos[a:a + 3] = T[:3, 3]
        self.data.qpos[a + 3:a + 7] = q
        self.data.qvel[self._obj_dof:self._obj_dof + 6] = 0.0
        if self._held_qpos is not None:
            self._held_qpos = self.data.qpos[a:a + 7].copy()
        mujoco.mj_forward(self.model, self.data)

    def fix_object(self, fixed: bool = True) -> None:
        """Tests and set-up only: hold the object's body still where it is now (``fixed``) or release it.

        A held object lets a test exercise one hand alone (e.g. the functional hand's index finger on
        the trigger) without a second hand holding it. The body's free joint is reset to the held pose
        after every step (the trigger's hinge stays free); a weld equality would be the textbook tool,
        but in MuJoCo 4.0.1 a weld to the world did not hold a free body still.
        """
        a = self._obj_qadr
        self._held_qpos = self.data.qpos[a:a + 7].copy() if fixed else None
        if fixed:
            self.data.qvel[self._obj_dof:self._obj_dof + 6] = 0.0

    @property
    def has_trigger(self) -> bool:
        """Whether the object has a hinged trigger."""
        return self._trigger_jid >= 0

    def trigger_angle(self) -> float:
        """Ground truth: the trigger's angle (rad, 0 at rest, positive pulled); 0 without a trigger."""
        if self._trigger_jid < 0:
            return 0.0
        return float(self.data.qpos[self.model.jnt_qposadr[self._trigger_jid]])

    @property
    def trigger_range(self) -> tuple[float, float]:
        """The trigger's (rest, fully pulled) angles; (0, 0) without a trigger."""
        if self._trigger_jid < 0:
            return (0.0, 0.0)
        lo, hi = self.model.jnt_range[self._trigger_jid]
        return (float(lo), float(hi))

    def trigger_fraction(self) -> float:
        """Ground truth: how far the trigger is pulled, 0 (rest) .. 1 (fully); 0 without a trigger."""
        lo, hi = self.trigger_range
        return 0.0 if hi <= lo else float(np.clip((self.trigger_angle() - lo) / (hi - lo), 0.0, 1.0))

    def _contact_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        return np.asarray(d.contact.geom1[: d.ncon]), np.asarray(d.contact.geom2[: d.ncon])

    def touching(self, side: str) -> bool:
        """Ground truth: whether any geom of ``side``'s hand touches the object (trigger included)."""
        return self.hand_contacts(side) > 0

    def hand_contacts(self, side: str) -> int:
        """Ground truth: the number of contacts between ``side``'s hand and the object."""
        g1, g2 = self._contact_pairs()
        hand = self._hand_geoms[self.robot.arm(side).side]
        obj = self._obj_geoms
        return int(np.sum((np.isin(g1, hand) & np.isin(g2, obj)) | (np.isin(g2, hand) & np.isin(g1, obj))))

    def hand_object_force(self, side: str) -> float:
        """Ground truth: the summed normal force (N) of the contacts between ``side``'s hand and the object."""
        return self._normal_force(self._hand_geoms[self.robot.arm(side).side], self._obj_geoms)

    def hands_force(self) -> float:
        """Ground truth: the summed normal force (N) of the contacts between the two arms' hands."""
        a, b = (self._hand_geoms[side] for side in self.robot.arm_names[:2])
        return self._normal_force(a, b)

    def _normal_force(self, geoms_a: np.ndarray, geoms_b: np.ndarray) -> float:
        """The summed normal force (N) of the contacts between a geom of ``geoms_a`` and one of ``geoms_b``."""
        g1, g2 = self._contact_pairs()
        pairs = np.flatnonzero((np.isin(g1, geoms_a) & np.isin(g2, geoms_b))
                               | (np.isin(g2, geoms_a) & np.isin(g1, geoms_b)))
        wrench = np.zeros(6)
        total = 0.0
        for i in pairs:
            mujoco.mj_contactForce(self.model, self.data, int(i), wrench)
            total += abs(float(wrench[0]))  # the contact frame's first axis is the normal
        return total

    def on_table(self) -> bool:
        """Ground truth: whether the object touches the table."""
        g1, g2 = self._contact_pairs()
        t, obj = self._table_geoms, self._obj_geoms
        return bool(np.any((np.isin(g1, t) & np.isin(g2, obj)) | (np.isin(g2, t) & np.isin(g1, obj))))

    def object_mask_true(self) -> np.ndarray:
        """Ground truth: (H, W) bool, the head camera's pixels that see the object (trigger included)."""
        K = self.robot.camera_intrinsics()
        renderer = self._renderer(K.width, K.height)
        renderer.enable_segmentation_rendering()
        renderer.update_scene(self.data, camera=self.robot.camera_name)
        seg = renderer.render()
        renderer.disable_segmentation_rendering()
        ids, types = seg[..., 0], seg[..., 1]
        return (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(ids, self._obj_geoms)

    # ------------------------------------------------------------------------------------ pictures

    def render_view(self, *, camera: str | None = None, T_world_cam: object | None = None, width: int = 640,
                    height: int = 480) -> np.ndarray:
        """Return an external picture (H, W, 3) uint8: the ``overview`` camera, a named camera, or one at a pose.

        Args:
            camera: a camera of the model (default: ``overview``, in front of the robot).
            T_world_cam: a camera pose (4, 4; OpenCV axes, 45 degree vertical field of view) instead.
        """
        from regrasp.sim.render import R_MJCAM_CVCAM

        if camera is not None and T_world_cam is not None:
            raise ConfigError("render_view", expected="a camera name or a pose, not both", got="both")
        renderer = self._renderer(int(width), int(height))
        name = camera or OVERVIEW_CAMERA
        if T_world_cam is not None:
            T = check_array("T_world_cam", T_world_cam, (4, 4))
            body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, _VIEW_CAMERA)
            mocap = int(self.model.body_mocapid[body])
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, np.ascontiguousarray(T[:3, :3] @ R_MJCAM_CVCAM).reshape(9))
            self.data.mocap_pos[mocap] = T[:3, 3]
            self.data.mocap_quat[mocap] = q
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_camlight(self.model, self.data)
            name = _VIEW_CAMERA
        elif mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
            raise UnknownNameError("camera", expected="a camera of the model", got=repr(name))
        renderer.update_scene(self.data, camera=name)
        return renderer.render().copy()

    def start_recording(self, fps: float = 15.0, *, camera: str | None = None, T_world_cam: object | None = None,
                        width: int = 480, height: int = 360) -> None:
        """Capture a :meth:`render_view` picture every ``1 / fps`` simulated seconds while the physics steps."""
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError("fps", expected="a rate > 0", got=repr(fps))
        self._recording = _Recording(1.0 / fps, self.time, dict(camera=camera, T_world_cam=T_world_cam,
                                                               width=width, height=height))
        self._recording.capture(self)

    def stop_recording(self) -> list[np.ndarray]:
        """Stop capturing; return the frames, (H, W, 3) uint8 each (empty if nothing was recorded)."""
        rec, self._recording = self._recording, None
        return [] if rec is None else rec.frames


class _Recording:
    def __init__(self, period: float, t0: float, view: dict[str, Any]) -> None:
        self.period = period
        self.next_time = t0
        self.view = view
        self.frames: list[np.ndarray] = []

    def capture(self, world: SimWorld) -> None:
        self.frames.append(world.render_view(**self.view))
        self.next_time += self.period

    def maybe_capture(self, world: SimWorld) -> None:
        if world.time + 1e-9 >= self.next_time:
            self.capture(world)


def _descends(parent: np.ndarray, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or below it in the kinematic tree."""
    b = int(body)
    while True:
        if b == root:
            return True
        if b == 0:
            return False
        b = int(parent[b])


def _interp(knots: FloatArray, q: FloatArray, s: float) -> tuple[FloatArray, FloatArray]:
    """Piecewise-linear path at parameter ``s`` in [0, 1]: the position (7,) and its derivative d q / d s."""
    if len(q) == 1:
        return q[0].copy(), np.zeros(q.shape[1])
    k = int(np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(q) - 2))
    span = knots[k + 1] - knots[k]
    if span <= 0:
        return q[k + 1].copy(), np.zeros(q.shape[1])
    w = (s - knots[k]) / span
    return q[k] + w * (q[k + 1] - q[k]), (q[k + 1] - q[k]) / span


def _geom_name(model: Any, g: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"geom{int(g)}"
