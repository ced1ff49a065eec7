"""Rigid poses as 4x4 homogeneous matrices ``T_a_b`` (``p_a = T_a_b @ p_b``).

Every function accepts one pose ``(4, 4)`` and, where it is natural, a batch ``(K, 4, 4)``; it
returns the same layout. Quaternions are scalar-last ``(x, y, z, w)`` like scipy's. Rotations are
handled by :class:`scipy.spatial.transform.Rotation`, which normalises and keeps ``q`` and ``-q`` as
the same rotation.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp.errors import InvalidPoseError, NonFiniteError, ShapeError
from regrasp.typing import FloatArray, Pose, check_array

__all__ = [
    "POSE_TOL",
    "PoseError",
    "make_pose",
    "check_pose",
    "check_poses",
    "invert",
    "compose",
    "transform_points",
    "transform_vectors",
    "interpolate",
    "pose_from_pos_quat",
    "pose_to_pos_quat",
    "pose_from_rotvec",
    "pose_to_rotvec",
    "pose_error",
    "pose_errors",
    "translation",
    "rotation",
]

#: Default tolerance on ``R^T R - I`` and ``det R - 1`` when a matrix is checked for rigidity. Loose
#: enough for poses composed a few thousand times in float64, tight enough to catch a scaled matrix.
POSE_TOL = 1e-6


class PoseError(NamedTuple):
    """Difference between two poses: rotation angle in degrees and translation distance in metres."""

    rot_deg: float
    trans_m: float


def make_pose(R: object, t: object = (0.0, 0.0, 0.0)) -> Pose:
    """Return the (4, 4) pose with rotation ``R`` (3, 3) and translation ``t`` (3,).

    Raises:
        ShapeError, NonFiniteError: wrong shapes or NaN.
        InvalidPoseError: ``R`` is not a rotation matrix.
    """
    R_arr = check_array("R", R, (3, 3))
    t_arr = check_array("t", t, (3,))
    T = np.eye(4)
    T[:3, :3] = R_arr
    T[:3, 3] = t_arr
    return check_pose("make_pose(R, t)", T)


def _rigidity_problem(T: FloatArray, tol: float) -> str | None:
    """Return what is wrong with the (K, 4, 4) stack ``T`` as a rigid transform, or None."""
    R = T[:, :3, :3]
    last = T[:, 3, :]
    bad_last = np.max(np.abs(last - np.array([0.0, 0.0, 0.0, 1.0])), axis=1)
    if np.any(bad_last > tol):
        k = int(np.argmax(bad_last))
        return f"last row {np.array2string(last[k], precision=4)} (pose {k}), not [0 0 0 1]"
    ortho = np.max(np.abs(np.einsum("kji,kjl->kil", R, R) - np.eye(3)), axis=(1, 2))
    if np.any(ortho > tol):
        k = int(np.argmax(ortho))
        return f"rotation block not orthonormal: max |R^T R - I| = {ortho[k]:.3g} (pose {k})"
    det = np.linalg.det(R)
    if np.any(np.abs(det - 1.0) > tol):
        k = int(np.argmax(np.abs(det - 1.0)))
        return f"rotation block has det {det[k]:.6g} (pose {k}), a reflection"
    return None


def check_pose(name: str, T: object, *, tol: float = POSE_TOL) -> Pose:
    """Return ``T`` as a (4, 4) float64 rigid transform, or raise.

    Raises:
        ShapeError: not a (4, 4) array.
        NonFiniteError: NaN or infinite entries.
        InvalidPoseError: rotation block not orthonormal (beyond ``tol``), ``det != 1`` or last row
            not ``[0, 0, 0, 1]``.
    """
    arr = check_array(name, T, (4, 4))
    problem = _rigidity_problem(arr[None], tol)
    if problem is not None:
        raise InvalidPoseError(name, expected="a rigid 4x4 transform", got=problem.replace(" (pose 0)", ""))
    return arr


def check_poses(name: str, T: object, *, tol: float = POSE_TOL) -> Pose:
    """Return ``T`` as a (K, 4, 4) float64 stack of rigid transforms, or raise (see :func:`check_pose`)."""
    arr = check_array(name, T, ("K", 4, 4))
    problem = _rigidity_problem(arr, tol)
    if problem is not None:
        raise InvalidPoseError(name, expected="rigid 4x4 transforms", got=problem)
    return arr


def _to_float(name: str, value: object) -> FloatArray:
    """Return ``value`` as a float array of any shape, or raise ShapeError (never a bare ValueError)."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(name, expected="a float array", got=f"{type(value).__name__} ({exc})") from None


def _as_stack(name: str, T: object) -> tuple[Pose, bool]:
    """Return (poses as (K, 4, 4), whether the input was a single pose), rigidity checked."""
    arr = _to_float(name, T)
    if arr.ndim == 2:
        return check_pose(name, arr)[None], True
    if arr.ndim == 3:
        return check_poses(name, arr), False
    raise ShapeError(name, expected="shape (4, 4) or (K, 4, 4)", got=f"shape {arr.shape}")


def _unstack(T: Pose, single: bool) -> Pose:
    return T[0] if single else T


def translation(T: object) -> FloatArray:
    """Return the translation (3,) of a pose, or (K, 3) of a batch."""
    stack, single = _as_stack("T", T)
    t = stack[:, :3, 3].copy()
    return t[0] if single else t


def rotation(T: object) -> FloatArray:
    """Return the rotation block (3, 3) of a pose, or (K, 3, 3) of a batch."""
    stack, single = _as_stack("T", T)
    R = stack[:, :3, :3].copy()
    return R[0] if single else R


def invert(T: object) -> Pose:
    """Return ``T_b_a`` for ``T_a_b``: (4, 4) -> (4, 4), (K, 4, 4) -> (K, 4, 4).

    Uses the rigid inverse ``[R^T, -R^T t]`` (exact and cheaper than a general matrix inverse).
    """
    stack, single = _as_stack("T", T)
    R_t = np.transpose(stack[:, :3, :3], (0, 2, 1))
    out = np.zeros_like(stack)
    out[:, :3, :3] = R_t
    out[:, :3, 3] = -np.einsum("kij,kj->ki", R_t, stack[:, :3, 3])
    out[:, 3, 3] = 1.0
    return _unstack(out, single)


def compose(*Ts: object) -> Pose:
    """Return the product ``Ts[0] @ Ts[1] @ ...`` (``compose(T_a_b, T_b_c) == T_a_c``).

    Single poses and batches mix by numpy broadcasting: a (4, 4) with a (K, 4, 4) gives (K, 4, 4);
    two batches must have the same K.

    Raises:
        ShapeError: no pose given, or batch sizes disagree.
        InvalidPoseError: one factor is not rigid.
    """
    if not Ts:
        raise ShapeError("compose()", expected="at least one pose", got="none")
    stacks = [_as_stack(f"compose argument {i}", T) for i, T in enumerate(Ts)]
    sizes = {s.shape[0] for s, single in stacks if not single}
    if len(sizes) > 1:
        raise ShapeError("compose()", expected="batches of one size K", got=f"sizes {sorted(sizes)}")
    out = stacks[0][0]
    for s, _ in stacks[1:]:
        out = out @ s
    # Rounding in long products drifts off SO(3); the last row is exact by construction.
    out[:, 3, :] = np.array([0.0, 0.0, 0.0, 1.0])
    return _unstack(out, all(single for _, single in stacks))


def transform_points(T: object, points: object) -> FloatArray:
    """Return ``points`` (N, 3) given in frame b expressed in frame a, for ``T = T_a_b`` (4, 4).

    Raises:
        ShapeError, NonFiniteError, InvalidPoseError: bad pose or points.
    """
    T_arr = check_pose("T", T)
    p = check_array("points", points, ("N", 3))
    return p @ T_arr[:3, :3].T + T_arr[:3, 3]


def transform_vectors(T: object, vectors: object) -> FloatArray:
    """Return direction vectors (N, 3) rotated by ``T``'s rotation (translation does not apply)."""
    T_arr = check_pose("T", T)
    v = check_array("vectors", vectors, ("N", 3))
    return v @ T_arr[:3, :3].T


def _scalar_or_batch(name: str, s: object) -> tuple[FloatArray, bool]:
    arr = _to_float(name, s)
    if arr.ndim > 1:
        raise ShapeError(name, expected="a scalar or shape (K,)", got=f"shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(name, expected="finite values", got=str(arr))
    return np.atleast_1d(arr), arr.ndim == 0


def interpolate(T0: object, T1: object, s: object) -> Pose:
    """Return the pose a fraction ``s`` of the way from ``T0`` to ``T1`` (slerp rotation, lerp translation).

    Args:
        T0, T1: (4, 4) poses in the same frame.
        s: a scalar -> (4, 4), or (K,) -> (K, 4, 4). Values outside [0, 1] extrapolate along the same
            geodesic.
    """
    A = check_pose("T0", T0)
    B = check_pose("T1", T1)
    s_arr, scalar = _scalar_or_batch("s", s)
    rots = Rotation.from_matrix(np.stack([A[:3, :3], B[:3, :3]]))
    # Slerp only interpolates inside its key times; the geodesic formula extends to any s.
    rel = (rots[0].inv() * rots[1]).as_rotvec()
    R = (rots[0] * Rotation.from_rotvec(s_arr[:, None] * rel[None, :])).as_matrix()
    t = (1.0 - s_arr)[:, None] * A[:3, 3] + s_arr[:, None] * B[:3, 3]
    out = np.zeros((len(s_arr), 4, 4))
    out[:, :3, :3] = R
    out[:, :3, 3] = t
    out[:, 3, 3] = 1.0
    return out[0] if scalar else out


def pose_from_pos_quat(pos: object, quat_xyzw: object) -> Pose:
    """Return the (4, 4) pose of position (3,) and unit quaternion (4,) scalar-last; batches (K, 3), (K, 4) too.

    The quaternion is normalised; a zero quaternion raises.

    Raises:
        ShapeError, NonFiniteError: wrong shapes or NaN.
        InvalidPoseError: a quaternion of (near) zero norm.
    """
    q = _to_float("quat_xyzw", quat_xyzw)
    single = q.ndim == 1
    q = check_array("quat_xyzw", q if not single else q[None], ("K", 4))
    p = _to_float("pos", pos)
    p = check_array("pos", p if not single else p[None], ("K", 3))
    if p.shape[0] != q.shape[0]:
        raise ShapeError("pos", expected=f"{q.shape[0]} positions (one per quaternion)", got=f"{p.shape[0]}")
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-12):
        raise InvalidPoseError("quat_xyzw", expected="a non-zero quaternion", got=str(q[np.argmin(norms)]))
    out = np.zeros((q.shape[0], 4, 4))
    out[:, :3, :3] = Rotation.from_quat(q / norms[:, None]).as_matrix()
    out[:, :3, 3] = p
    out[:, 3, 3] = 1.0
    return out[0] if single else out


def pose_to_pos_quat(T: object) -> tuple[FloatArray, FloatArray]:
    """Return (position (3,), quaternion (4,) scalar-last with w >= 0) of a pose; batches give (K, 3), (K, 4)."""
    stack, single = _as_stack("T", T)
    q = Rotation.from_matrix(stack[:, :3, :3]).as_quat()
    q = np.where(q[:, 3:4] < 0.0, -q, q)  # one canonical sign per rotation
    p = stack[:, :3, 3].copy()
    return (p[0], q[0]) if single else (p, q)


def pose_from_rotvec(rotvec: object, t: object = (0.0, 0.0, 0.0)) -> Pose:
    """Return the (4, 4) pose of a rotation vector (3,) (axis * angle in rad) and translation (3,)."""
    rv = check_array("rotvec", rotvec, (3,))
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    T[:3, 3] = check_array("t", t, (3,))
    return T


def pose_to_rotvec(T: object) -> tuple[FloatArray, FloatArray]:
    """Return (rotation vector (3,), translation (3,)) of a (4, 4) pose."""
    arr = check_pose("T", T)
    return Rotation.from_matrix(arr[:3, :3]).as_rotvec(), arr[:3, 3].copy()


def _rot_angle_deg(Ra: FloatArray, Rb: FloatArray) -> FloatArray:
    """Return the angles (K,) in degrees of ``Ra^T Rb`` for (K, 3, 3) stacks."""
    rel = np.einsum("kji,kjl->kil", Ra, Rb)
    cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    # atan2 of (sin, cos) keeps precision at small angles, where arccos(cos) loses half the digits.
    skew = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0], rel[:, 1, 0] - rel[:, 0, 1]], axis=1)
    sin = np.linalg.norm(skew, axis=1) / 2.0
    return np.degrees(np.arctan2(sin, cos))


def pose_error(T_a: object, T_b: object) -> PoseError:
    """Return the rotation angle (deg) and translation distance (m) between two (4, 4) poses of one frame."""
    A = check_pose("T_a", T_a)
    B = check_pose("T_b", T_b)
    rot = float(_rot_angle_deg(A[None, :3, :3], B[None, :3, :3])[0])
    return PoseError(rot_deg=rot, trans_m=float(np.linalg.norm(A[:3, 3] - B[:3, 3])))


def pose_errors(T_a: object, T_b: object) -> tuple[FloatArray, FloatArray]:
    """Return (rotation angles (K,) in degrees, translation distances (K,) in m) between pose batches.

    Either argument may be a single (4, 4) pose, compared with every pose of the other.
    """
    A, _ = _as_stack("T_a", T_a)
    B, _ = _as_stack("T_b", T_b)
    if A.shape[0] != B.shape[0] and 1 not in (A.shape[0], B.shape[0]):
        raise ShapeError("pose_errors()", expected="batches of one size K", got=f"{A.shape[0]} and {B.shape[0]}")
    A, B = np.broadcast_arrays(A, B)
    rot = _rot_angle_deg(A[:, :3, :3], B[:, :3, :3])
    return rot, np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
