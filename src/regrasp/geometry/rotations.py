"""Rotations: uniform sampling on SO(3), quaternion averaging, angles, and hypothesis sets for ICP.

Rotation matrices are (3, 3) float64, batches (K, 3, 3); quaternions are scalar-last (x, y, z, w) and
``q`` and ``-q`` denote the same rotation everywhere here.
"""

from __future__ import annotations

import itertools
from functools import cache

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp.errors import InputError, ShapeError, UnknownNameError
from regrasp.typing import FloatArray, check_array

__all__ = [
    "random_rotations",
    "average_quaternions",
    "rotation_angle_deg",
    "rotations_about_axis",
    "cube_rotations",
    "icosahedral_rotations",
    "hypothesis_rotations",
    "HYPOTHESIS_KINDS",
]

#: The named hypothesis sets of :func:`hypothesis_rotations` and their sizes without offsets.
HYPOTHESIS_KINDS: dict[str, int] = {"identity": 1, "cube": 24, "icosahedral": 60}


def random_rotations(n: int, rng: np.random.Generator) -> FloatArray:
    """Return ``n`` rotation matrices (n, 3, 3) drawn uniformly (Haar measure) from SO(3).

    A normalised 4-D standard Gaussian is uniform on the unit 3-sphere, and the double cover
    S^3 -> SO(3) carries that uniform measure to the Haar measure.
    """
    if not isinstance(n, int | np.integer) or n < 0:
        raise InputError("n", expected="a non-negative integer", got=repr(n))
    q = rng.standard_normal((int(n), 4))
    norms = np.linalg.norm(q, axis=1, keepdims=True)
    # A draw of norm ~0 has probability ~0; redraw by a fixed fallback instead of dividing by zero.
    q = np.where(norms > 1e-12, q / np.maximum(norms, 1e-12), np.array([0.0, 0.0, 0.0, 1.0]))
    return Rotation.from_quat(q).as_matrix().reshape(int(n), 3, 3)


def average_quaternions(quats_xyzw: object, weights: object | None = None) -> FloatArray:
    """Return the weighted average rotation (4,) (x, y, z, w with w >= 0) of quaternions (N, 4).

    Markley et al., "Averaging Quaternions" (2007): the average maximises ``sum_i w_i (q_i . q)^2``
    over unit ``q``, i.e. it is the eigenvector of ``M = sum_i w_i q_i q_i^T`` with the largest
    eigenvalue. The objective is even in every ``q_i``, so ``q_i`` and ``-q_i`` count the same.
    Inputs are normalised first.

    Args:
        quats_xyzw: (N, 4) quaternions, N >= 1, non-zero.
        weights: (N,) non-negative weights with a positive sum; None = equal weights.

    Raises:
        ShapeError, NonFiniteError: wrong shapes or NaN.
        InputError: a zero quaternion, negative weights or all-zero weights.
    """
    q = check_array("quats_xyzw", quats_xyzw, ("N", 4))
    if q.shape[0] == 0:
        raise ShapeError("quats_xyzw", expected="at least one quaternion", got="an empty array")
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-12):
        raise InputError("quats_xyzw", expected="non-zero quaternions", got=f"{int(np.sum(norms < 1e-12))} zero rows")
    q = q / norms[:, None]
    if weights is None:
        w = np.full(q.shape[0], 1.0 / q.shape[0])
    else:
        w = check_array("weights", weights, (q.shape[0],))
        if np.any(w < 0.0) or not np.sum(w) > 0.0:
            raise InputError("weights", expected="non-negative weights with a positive sum", got=str(w))
    M = np.einsum("n,ni,nj->ij", w, q, q)
    _, vecs = np.linalg.eigh(M)  # ascending eigenvalues
    avg = vecs[:, -1]
    return avg if avg[3] >= 0.0 else -avg


def rotation_angle_deg(R_a: object, R_b: object) -> float | FloatArray:
    """Return the angle in degrees of the rotation taking ``R_a`` to ``R_b``.

    (3, 3) and (3, 3) give a float; (K, 3, 3) with (3, 3) or (K, 3, 3) give (K,). Uses atan2 of the
    sine and cosine of the relative rotation, accurate at small angles too.
    """
    A = check_array("R_a", R_a, (None,) * _ndim(R_a))
    B = check_array("R_b", R_b, (None,) * _ndim(R_b))
    single = A.ndim == 2 and B.ndim == 2
    A = check_array("R_a", A if A.ndim == 3 else A[None], ("K", 3, 3))
    B = check_array("R_b", B if B.ndim == 3 else B[None], ("L", 3, 3))
    if A.shape[0] != B.shape[0] and 1 not in (A.shape[0], B.shape[0]):
        raise ShapeError("rotation_angle_deg()", expected="equal batch sizes", got=f"{A.shape[0]} and {B.shape[0]}")
    rel = np.einsum("kji,kjl->kil", A, B)
    cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    skew = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0], rel[:, 1, 0] - rel[:, 0, 1]], axis=1)
    angle = np.degrees(np.arctan2(np.linalg.norm(skew, axis=1) / 2.0, cos))
    return float(angle[0]) if single else angle


def _ndim(value: object) -> int:
    """Return 3 for a batch-like value, 2 otherwise (the later shape check reports what came)."""
    return 3 if getattr(value, "ndim", None) == 3 or (isinstance(value, list | tuple) and np.ndim(value) == 3) else 2


def rotations_about_axis(axis: object, n: int, *, start_rad: float = 0.0) -> FloatArray:
    """Return ``n`` rotations (n, 3, 3) about ``axis`` (3,) by evenly spaced angles ``start + 2 pi k / n``."""
    a = check_array("axis", axis, (3,))
    norm = float(np.linalg.norm(a))
    if norm < 1e-12:
        raise InputError("axis", expected="a non-zero vector", got=str(a))
    if not isinstance(n, int | np.integer) or n < 1:
        raise InputError("n", expected="a positive integer", got=repr(n))
    angles = start_rad + 2.0 * np.pi * np.arange(int(n)) / int(n)
    return Rotation.from_rotvec(angles[:, None] * (a / norm)[None, :]).as_matrix().reshape(int(n), 3, 3)


@cache
def _cube_rotations() -> FloatArray:
    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            M[np.arange(3), perm] = signs
            if np.linalg.det(M) > 0.0:
                mats.append(M)
    out = np.array(mats)
    # Identity first, so that hypothesis 0 is "trust the initial guess".
    first = int(np.argmin(np.abs(out - np.eye(3)).sum(axis=(1, 2))))
    out[[0, first]] = out[[first, 0]]
    out.setflags(write=False)
    return out


def cube_rotations() -> FloatArray:
    """Return the 24 rotations (24, 3, 3) of the cube (signed permutation matrices, det +1), identity first.

    Every rotation of SO(3) lies within about 62.5 degrees of one of them.
    """
    return _cube_rotations().copy()


@cache
def _icosahedral_rotations() -> FloatArray:
    out = Rotation.create_group("I").as_matrix()
    first = int(np.argmin(np.abs(out - np.eye(3)).sum(axis=(1, 2))))
    out[[0, first]] = out[[first, 0]]
    out.setflags(write=False)
    return out


def icosahedral_rotations() -> FloatArray:
    """Return the 60 rotations (60, 3, 3) of the icosahedron, identity first.

    The densest of the finite rotation groups: every rotation lies within about 44.5 degrees of one.
    """
    return _icosahedral_rotations().copy()


def hypothesis_rotations(kind: str = "icosahedral", *, offset_deg: float = 0.0) -> FloatArray:
    """Return initial rotations (K, 3, 3) for multi-hypothesis registration, identity first.

    Args:
        kind: ``"identity"`` (1), ``"cube"`` (24: catches the 90/180-degree flips of box-like
            shapes) or ``"icosahedral"`` (60: the densest finite group, covering radius ~44.5 deg).
        offset_deg: when > 0, every group element is also composed with rotations by this angle
            about the 8 cube diagonals (9x the hypotheses). The cube group with 30 degrees of
            offset covers SO(3) to ~36 degrees.

    Raises:
        UnknownNameError: ``kind`` is not one of :data:`HYPOTHESIS_KINDS`.
        InputError: negative or non-finite ``offset_deg``.
    """
    base: FloatArray
    if kind == "identity":
        base = np.eye(3)[None]
    elif kind == "cube":
        base = cube_rotations()
    elif kind == "icosahedral":
        base = icosahedral_rotations()
    else:
        raise UnknownNameError(f"hypothesis kind {kind!r}", expected="one of " + ", ".join(HYPOTHESIS_KINDS))
    if not np.isfinite(offset_deg) or offset_deg < 0.0:
        raise InputError("offset_deg", expected="a finite angle >= 0", got=str(offset_deg))
    if offset_deg == 0.0:
        return base.copy()
    diagonals = np.array(list(itertools.product((1.0, -1.0), repeat=3))) / np.sqrt(3.0)
    offsets = np.concatenate([np.eye(3)[None], Rotation.from_rotvec(np.radians(offset_deg) * diagonals).as_matrix()])
    return np.einsum("aij,bjk->abik", base, offsets).reshape(-1, 3, 3)
