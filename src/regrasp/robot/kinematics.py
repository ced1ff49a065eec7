"""Batched forward kinematics and geometric Jacobians of one serial arm, extracted from a MuJoCo model.

:class:`ArmKinematics` walks the MuJoCo body tree from a base body to the body of a tip site, and keeps,
per joint, the fixed transform from the previous joint frame (body ``pos``/``quat``, joint anchor) and the
joint's axis. Each joint frame is rotated so that its joint axis is its local z axis; a revolute joint
then only mixes the first two columns of the running rotation, which keeps the per-joint work small.
Everything is vectorised over the batch; the Python loop runs over the joints only.

Conventions: configurations ``q`` are MuJoCo ``qpos`` values of the arm joints (MuJoCo measures hinge
and slide positions from the joint's ``ref``, i.e. ``qpos0``; so do we). Poses are ``T_base_tip``
(4x4, p_base = T @ p_tip). Jacobians are geometric, in the base frame, for the tip origin: rows 0-2
linear velocity, rows 3-5 angular velocity (MuJoCo's ``jacp`` over ``jacr``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from regrasp.errors import KinematicsError, RobotDescriptionError, UnknownNameError
from regrasp.typing import FloatArray, check_array

__all__ = ["ArmKinematics", "ChainState", "SoaChain", "quat_wxyz_to_matrix"]

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)


def quat_wxyz_to_matrix(quat: FloatArray) -> FloatArray:
    """Return the (3, 3) rotation matrix of a scalar-first (MuJoCo) quaternion (normalised first)."""
    w, x, y, z = np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _transform(pos: FloatArray, rot: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = rot
    T[:3, 3] = pos
    return T


def _z_to_axis(axis: FloatArray) -> FloatArray:
    """Return a rotation whose third column is the unit vector ``axis`` (shortest arc from z)."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ a)
    if c > 1.0 - 1e-12:
        return np.eye(3)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])  # half turn about x
    v = np.cross(z, a)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


class ChainState(NamedTuple):
    """Frames of every joint and of the tip for a batch of configurations (all in the base frame).

    joint_rot: (B, n, 3, 3) rotations of the joint frames (their z axis is the joint axis).
    joint_pos: (B, n, 3) joint anchors.
    tip_rot: (B, 3, 3) and tip_pos: (B, 3): the tip site's pose.
    """

    joint_rot: FloatArray
    joint_pos: FloatArray
    tip_rot: FloatArray
    tip_pos: FloatArray


@dataclass(frozen=True, eq=False)
class ArmKinematics:
    """Kinematic chain of one arm: joint limits, batched FK (tip and link frames) and Jacobians.

    Build it with :meth:`from_mujoco`. ``n`` is the number of joints (7 for the project's arms).
    Arrays are read-only views of the chain; the model is not kept.
    """

    joint_names: tuple[str, ...]
    revolute: np.ndarray  # (n,) bool: hinge (True) or slide (False)
    lower: np.ndarray  # (n,) joint limits (qpos units)
    upper: np.ndarray  # (n,)
    qpos0: np.ndarray  # (n,) MuJoCo reference positions (motion is measured from these)
    base_body: str
    tip_site: str
    link_names: tuple[str, ...]  # chain bodies below the base, base-most first, tip body last
    T_world_base: np.ndarray  # (4, 4) the base's pose at the model's qpos0
    _A_first: np.ndarray  # (4, 4) base -> joint frame 0
    _A_next: np.ndarray  # (n-1, 4, 4) joint frame i -> joint frame i+1 (both before their own motion)
    _A_tip: np.ndarray  # (4, 4) last joint frame -> tip site
    _link_joint: np.ndarray  # (L,) int: the joint frame each link body hangs from (-1 = base)
    _A_link: np.ndarray  # (L, 4, 4) that joint frame -> link body frame

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    @classmethod
    def from_mujoco(
        cls, model: mujoco.MjModel, joint_names: tuple[str, ...] | list[str], tip_site: str,
        *, base_body: str | None = None,
    ) -> ArmKinematics:
        """Return the chain from ``base_body`` (default: the world body) to site ``tip_site``.

        Args:
            model: the MuJoCo model.
            joint_names: the arm's joints in chain order (base to tip); hinge or slide joints only.
            tip_site: the end-effector site.
            base_body: the body whose frame is the base of the returned poses; it must be an ancestor of
                the tip's body. Every joint between it and the tip must be listed in ``joint_names``.

        Raises:
            UnknownNameError: a joint, site or body the model does not have.
            RobotDescriptionError: the joints do not form the chain from base to tip, in order, or a
                joint is not a hinge/slide, or has no finite limits.
        """
        names = tuple(joint_names)
        site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, tip_site)
        if site_id < 0:
            raise UnknownNameError(f"site '{tip_site}'", expected="a site of the model",
                                   got=_names(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite))
        base_id = 0
        if base_body is not None:
            base_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base_body)
            if base_id < 0:
                raise UnknownNameError(f"body '{base_body}'", expected="a body of the model",
                                       got=_names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody))
        joint_ids = []
        for name in names:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise UnknownNameError(f"joint '{name}'", expected="a joint of the model",
                                       got=_names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt))
            joint_ids.append(jid)

        # Bodies from the base (exclusive) down to the tip's body (inclusive).
        chain: list[int] = []
        b = int(model.site_bodyid[site_id])
        while b != base_id:
            if b == 0:
                raise RobotDescriptionError(
                    f"base body '{base_body}'", expected=f"an ancestor of site '{tip_site}'s body",
                    got="a body off the chain",
                )
            chain.append(b)
            b = int(model.body_parentid[b])
        chain.reverse()
        chain_joints = [j for body in chain for j in range(model.body_jntadr[body],
                                                           model.body_jntadr[body] + model.body_jntnum[body])]
        if chain_joints != joint_ids:
            got = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in chain_joints]
            raise RobotDescriptionError(
                f"arm joints {list(names)}", expected="exactly the joints between base and tip, in chain order",
                got=f"chain joints {got}",
            )
        for jid, name in zip(joint_ids, names):
            if int(model.jnt_type[jid]) not in (_HINGE, _SLIDE):
                raise RobotDescriptionError(f"joint '{name}'", expected="a hinge or slide joint",
                                            got=f"type {int(model.jnt_type[jid])}")
            if not model.jnt_limited[jid]:
                raise RobotDescriptionError(f"joint '{name}'", expected="a limited joint (range=...)",
                                            got="no range")

        A_joint: list[np.ndarray] = []
        link_joint: list[int] = []
        A_link: list[np.ndarray] = []
        T_cur: FloatArray = np.eye(4)  # current body frame relative to the last joint frame (or the base)
        for body in chain:
            T_cur = T_cur @ _transform(model.body_pos[body], quat_wxyz_to_matrix(model.body_quat[body]))
            for jid in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
                anchor_and_axis = _transform(model.jnt_pos[jid], _z_to_axis(model.jnt_axis[jid]))
                A_joint.append(T_cur @ anchor_and_axis)
                T_cur = np.linalg.inv(anchor_and_axis)
            link_joint.append(len(A_joint) - 1)
            A_link.append(T_cur.copy())
        A_tip = T_cur @ _transform(model.site_pos[site_id], quat_wxyz_to_matrix(model.site_quat[site_id]))

        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        T_world_base = _transform(data.xpos[base_id], data.xmat[base_id].reshape(3, 3))

        qadr = model.jnt_qposadr[joint_ids]
        ro = lambda a: _frozen(np.asarray(a, dtype=np.float64))  # noqa: E731
        return cls(
            joint_names=names,
            revolute=_frozen(model.jnt_type[joint_ids] == _HINGE),
            lower=ro(model.jnt_range[joint_ids, 0]),
            upper=ro(model.jnt_range[joint_ids, 1]),
            qpos0=ro(model.qpos0[qadr]),
            base_body=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, base_id) or "world",
            tip_site=tip_site,
            link_names=tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in chain),
            T_world_base=ro(T_world_base),
            _A_first=ro(A_joint[0]),
            _A_next=ro(np.array(A_joint[1:]).reshape(-1, 4, 4)),
            _A_tip=ro(A_tip),
            _link_joint=_frozen(np.array(link_joint, dtype=np.int64)),
            _A_link=ro(np.array(A_link)),
        )

    # ------------------------------------------------------------------ public batched queries

    def check_configurations(self, q: object, name: str = "q") -> FloatArray:
        """Return ``q`` as a (B, n) float64 array of finite values, or raise ShapeError/NonFiniteError."""
        return check_array(name, q, ("B", self.n))

    def within_limits(self, q: FloatArray, *, tolerance: float = 1e-9) -> np.ndarray:
        """Return (B,) bool: every joint of each configuration inside [lower, upper] (+- tolerance)."""
        q = self.check_configurations(q)
        return np.all((q >= self.lower - tolerance) & (q <= self.upper + tolerance), axis=1)

    def require_within_limits(self, q: FloatArray, *, tolerance: float = 1e-9) -> None:
        """Raise KinematicsError when a configuration of the (B, n) batch lies outside the joint limits."""
        ok = self.within_limits(q, tolerance=tolerance)
        if not np.all(ok):
            raise KinematicsError("configurations", expected="joints within their limits",
                                  got=f"{int(np.count_nonzero(~ok))} of {ok.size} outside")

    def random_configurations(self, count: int, rng: np.random.Generator) -> FloatArray:
        """Return (count, n) configurations drawn uniformly within the joint limits."""
        return rng.uniform(self.lower, self.upper, size=(count, self.n))

    def forward(self, q: object) -> FloatArray:
        """Return (B, 4, 4) ``T_base_tip`` for configurations q: (B, n)."""
        state = self.chain(self.check_configurations(q))
        return _homogeneous(state.tip_rot, state.tip_pos)

    def forward_world(self, q: object) -> FloatArray:
        """Return (B, 4, 4) ``T_world_tip`` (the base at its qpos0 pose) for configurations q: (B, n)."""
        return self.T_world_base @ self.forward(q)

    def jacobian(self, q: object) -> FloatArray:
        """Return (B, 6, n) geometric Jacobians (base frame, tip origin; linear rows over angular rows)."""
        return self.jacobian_from_state(self.chain(self.check_configurations(q)))

    def link_frames(self, q: object) -> FloatArray:
        """Return (B, L, 4, 4) ``T_base_link`` for every body in :attr:`link_names`, for q: (B, n)."""
        q = self.check_configurations(q)
        state = self.chain(q)
        B = q.shape[0]
        out = np.empty((B, len(self.link_names), 4, 4))
        for k, (j, A) in enumerate(zip(self._link_joint, self._A_link)):
            if j < 0:  # a body above the first joint: fixed in the base frame
                out[:, k] = A
                continue
            R = state.joint_rot[:, j]
            out[:, k, :3, :3] = R @ A[:3, :3]
            out[:, k, :3, 3] = state.joint_pos[:, j] + R @ A[:3, 3]
            out[:, k, 3] = (0.0, 0.0, 0.0, 1.0)
        return out

    # ------------------------------------------------------------------ unchecked kernels (hot paths)

    def chain(self, q: FloatArray) -> ChainState:
        """Return every joint frame and the tip pose for (B, n) q (unchecked: callers validate q)."""
        soa = self.chain_soa(np.ascontiguousarray((q - self.qpos0).T), joint_frames=True)
        assert soa.joint_cols is not None
        return ChainState(
            joint_rot=soa.joint_cols.transpose(3, 0, 2, 1),
            joint_pos=soa.joint_pos.transpose(2, 0, 1),
            tip_rot=soa.tip_cols.transpose(2, 1, 0),
            tip_pos=soa.tip_pos.T,
        )

    def chain_soa(self, theta: FloatArray, *, joint_frames: bool = False) -> SoaChain:
        """Return the chain for joint motions theta: (n, B) = (q - qpos0).T, batch on the last axis.

        This is the kernel behind every query: with the batch on the last axis each operation runs over
        contiguous (B,) rows, and a constant transform of all frames is one small matrix product.
        """
        n, B = theta.shape
        cos, sin = np.cos(theta), np.sin(theta)
        joint_axis = np.empty((n, 3, B))
        joint_pos = np.empty((n, 3, B))
        joint_cols = np.empty((n, 3, 3, B)) if joint_frames else None
        # cols[k] is column k of the running rotation, (3, B); pos is the running origin, (3, B).
        cols = np.repeat(self._A_first[:3, :3].T[:, :, None], B, axis=2)
        pos = np.repeat(self._A_first[:3, 3][:, None], B, axis=1)
        t0, t1 = np.empty((3, B)), np.empty((3, B))
        for i in range(n):
            if i > 0:
                A = self._A_next[i - 1]
                flat = cols.reshape(3, -1)
                pos = pos + (A[:3, 3] @ flat).reshape(3, B)
                cols = (A[:3, :3].T @ flat).reshape(3, 3, B)
            if self.revolute[i]:
                # Right-multiplying by Rz(theta) mixes columns 0 and 1 only (in place: cols is fresh).
                x, y = cols[0], cols[1]
                np.multiply(x, sin[i], out=t0)
                np.multiply(y, sin[i], out=t1)
                x *= cos[i]
                x += t1
                y *= cos[i]
                y -= t0
            else:
                pos = pos + cols[2] * theta[i]
            joint_axis[i] = cols[2]
            joint_pos[i] = pos
            if joint_cols is not None:
                joint_cols[i] = cols
        flat = cols.reshape(3, -1)
        tip_pos = pos + (self._A_tip[:3, 3] @ flat).reshape(3, B)
        tip_cols = (self._A_tip[:3, :3].T @ flat).reshape(3, 3, B)
        return SoaChain(joint_axis, joint_pos, tip_cols, tip_pos, joint_cols)

    def jacobian_soa(self, chain: SoaChain) -> FloatArray:
        """Return (6, n, B) geometric Jacobians (linear rows 0-2, angular rows 3-5) from :meth:`chain_soa`."""
        z = chain.joint_axis  # (n, 3, B)
        d = chain.tip_pos[None] - chain.joint_pos
        J = np.empty((6, z.shape[0], z.shape[2]))
        J[0] = z[:, 1] * d[:, 2] - z[:, 2] * d[:, 1]
        J[1] = z[:, 2] * d[:, 0] - z[:, 0] * d[:, 2]
        J[2] = z[:, 0] * d[:, 1] - z[:, 1] * d[:, 0]
        J[3:] = z.transpose(1, 0, 2)
        if not np.all(self.revolute):
            slide = ~self.revolute
            J[:3, slide] = z[slide].transpose(1, 0, 2)
            J[3:, slide] = 0.0
        return J

    def jacobian_from_state(self, state: ChainState) -> FloatArray:
        """Return (B, 6, n) geometric Jacobians from a :meth:`chain` result."""
        z = state.joint_rot[:, :, :, 2]  # (B, n, 3) joint axes
        lever = state.tip_pos[:, None, :] - state.joint_pos
        lin = np.where(self.revolute[None, :, None], np.cross(z, lever), z)
        ang = np.where(self.revolute[None, :, None], z, 0.0)
        return np.concatenate([lin, ang], axis=2).transpose(0, 2, 1)


class SoaChain(NamedTuple):
    """Chain frames with the batch on the last axis (see :meth:`ArmKinematics.chain_soa`).

    joint_axis: (n, 3, B) joint axes; joint_pos: (n, 3, B) joint anchors; tip_cols: (3, 3, B) with
    tip_cols[k] the k-th column of the tip rotation; tip_pos: (3, B); joint_cols: (n, 3, 3, B) the joint
    frames' columns, when asked for.
    """

    joint_axis: FloatArray
    joint_pos: FloatArray
    tip_cols: FloatArray
    tip_pos: FloatArray
    joint_cols: FloatArray | None


def _homogeneous(R: FloatArray, p: FloatArray) -> FloatArray:
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _names(model: mujoco.MjModel, kind: mujoco.mjtObj, count: int) -> str:
    names = [mujoco.mj_id2name(model, kind, i) for i in range(count)]
    return ", ".join(repr(n) for n in names if n) or "no named ones"
