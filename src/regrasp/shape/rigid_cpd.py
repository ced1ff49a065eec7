"""Rigid (with optional scale) and affine Coherent Point Drift (Myronenko & Song 2010, Figs. 2 and 3).

Used to pre-align a moving set before non-rigid CPD. Both share the chunked float32 E-step of
:mod:`regrasp.shape.em`, so neither ever holds an (M, N) matrix.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from regrasp.errors import ConfigError, RegistrationError
from regrasp.shape.em import DEFAULT_CHUNK, SIGMA2_FLOOR, Posterior, expectation, initial_sigma2
from regrasp.typing import check_points

__all__ = ["RigidCpdResult", "AffineCpdResult", "cpd_rigid", "cpd_affine"]

_MIN_POINTS = 4


class RigidCpdResult(NamedTuple):
    """Similarity transform target ~ scale * R @ moving + t."""

    rotation: npt.NDArray[np.float64]  # (3, 3) R_target_moving
    translation: npt.NDArray[np.float64]  # (3,)
    scale: float  # 1.0 when scale estimation is off
    registered: npt.NDArray[np.float64]  # (M, 3) transformed moving points
    sigma2: float
    iterations: int
    converged: bool

    @property
    def matrix(self) -> npt.NDArray[np.float64]:
        """(4, 4) homogeneous similarity (a rigid T_target_moving when scale is 1)."""
        out = np.eye(4)
        out[:3, :3] = self.scale * self.rotation
        out[:3, 3] = self.translation
        return out


class AffineCpdResult(NamedTuple):
    """Affine transform target ~ B @ moving + t."""

    matrix_b: npt.NDArray[np.float64]  # (3, 3)
    translation: npt.NDArray[np.float64]  # (3,)
    registered: npt.NDArray[np.float64]  # (M, 3)
    sigma2: float
    iterations: int
    converged: bool


class _Moments(NamedTuple):
    mu_x: npt.NDArray[np.float64]
    mu_y: npt.NDArray[np.float64]
    A: npt.NDArray[np.float64]  # (3, 3) Xhat^T P^T Yhat
    Yhat: npt.NDArray[np.float64]
    xPx: float  # tr(Xhat^T d(Pt1) Xhat)


def _moments(post: Posterior, X: npt.NDArray[np.float64], Y: npt.NDArray[np.float64]) -> _Moments:
    mu_x = (post.Pt1 @ X) / post.Np
    mu_y = (post.P1 @ Y) / post.Np
    Yhat = Y - mu_y
    # sum_mn P_mn (x_n - mu_x) yhat_m^T = (PX)^T Yhat, because P1^T Yhat = 0 by the choice of mu_y.
    A = post.PX.T @ Yhat
    xPx = float(post.Pt1 @ np.sum(X * X, axis=1)) - post.Np * float(mu_x @ mu_x)
    return _Moments(mu_x, mu_y, A, Yhat, xPx)


def _check(
    moving: object, target: object, w: float, max_iterations: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    Y = check_points("moving", moving, min_points=_MIN_POINTS)
    X = check_points("target", target, min_points=_MIN_POINTS)
    if not 0.0 <= w < 1.0:
        raise ConfigError("w", expected="0 <= w < 1", got=repr(w))
    if max_iterations < 1:
        raise ConfigError("max_iterations", expected=">= 1", got=repr(max_iterations))
    return Y, X


def _e_step(
    X32: npt.NDArray[np.float32], moved: npt.NDArray[np.float64], sigma2: float, w: float, chunk: int,
    unit: float = 1.0,
) -> Posterior:
    post = expectation(X32, moved, sigma2, w, chunk=chunk, unit=unit)
    if not post.Np > 0.0:
        raise RegistrationError(
            "CPD", expected="target points near the moving set", got="zero posterior mass", hint="raise w",
        )
    return post


def cpd_rigid(
    moving: npt.NDArray[np.float64],
    target: npt.NDArray[np.float64],
    *,
    w: float = 0.0,
    scale: bool = True,
    tolerance: float = 1e-6,
    max_iterations: int = 100,
    chunk: int = DEFAULT_CHUNK,
    outlier_unit: float = 1.0,
) -> RigidCpdResult:
    """Return the rigid (or similarity, ``scale=True``) CPD alignment of ``moving`` (M, 3) to ``target`` (N, 3).

    ``outlier_unit``: the length per which the outlier density is 1/N (:func:`regrasp.shape.em.expectation`).
    """
    Y, X = _check(moving, target, w, max_iterations)
    origin = X.mean(axis=0)
    Xc, Yc = X - origin, Y - origin
    X32 = Xc.astype(np.float32)
    sigma2 = initial_sigma2(Xc, Yc)
    R, t, s = np.eye(3), np.zeros(3), 1.0
    moved = Yc.copy()
    previous, converged, iterations = np.inf, False, 0
    for it in range(1, max_iterations + 1):
        iterations = it
        post = _e_step(X32, moved, sigma2, w, chunk, outlier_unit)
        mo = _moments(post, Xc, Yc)
        U, _, Vt = np.linalg.svd(mo.A)
        C = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
        R = U @ C @ Vt
        trAR = float(np.trace(mo.A.T @ R))
        yPy = float(post.P1 @ np.sum(mo.Yhat * mo.Yhat, axis=1))
        s = trAR / yPy if scale else 1.0
        t = mo.mu_x - s * R @ mo.mu_y
        objective = post.nll
        sigma2 = max((mo.xPx - 2.0 * s * trAR + s * s * yPy) / (post.Np * 3), SIGMA2_FLOOR)
        moved = s * Yc @ R.T + t
        change = abs(previous - objective) / max(abs(objective), 1e-300)
        previous = objective
        if change < tolerance or sigma2 <= SIGMA2_FLOOR:
            converged = True
            break
    # Undo the centring: x = s R (y - o) + t + o = s R y + (t + o - s R o).
    t_world = t + origin - s * R @ origin
    return RigidCpdResult(R, t_world, float(s), moved + origin, float(sigma2), iterations, converged)


def cpd_affine(
    moving: npt.NDArray[np.float64],
    target: npt.NDArray[np.float64],
    *,
    w: float = 0.0,
    tolerance: float = 1e-6,
    max_iterations: int = 100,
    diagonal: bool = False,
    chunk: int = DEFAULT_CHUNK,
    outlier_unit: float = 1.0,
) -> AffineCpdResult:
    """Return the affine CPD alignment of ``moving`` (M, 3) to ``target`` (N, 3).

    ``diagonal=True`` restricts B to an axis-aligned scaling (per-axis b_d = A_dd / (Yhat^T d(P1) Yhat)_dd):
    instances already expressed in a common object frame differ in proportions, not in orientation, and
    a full affine map would also fit spurious rotations and shears (or a reflection of a symmetric shape).
    """
    Y, X = _check(moving, target, w, max_iterations)
    origin = X.mean(axis=0)
    Xc, Yc = X - origin, Y - origin
    X32 = Xc.astype(np.float32)
    sigma2 = initial_sigma2(Xc, Yc)
    B, t = np.eye(3), np.zeros(3)
    moved = Yc.copy()
    previous, converged, iterations = np.inf, False, 0
    for it in range(1, max_iterations + 1):
        iterations = it
        post = _e_step(X32, moved, sigma2, w, chunk, outlier_unit)
        mo = _moments(post, Xc, Yc)
        yPy = mo.Yhat.T @ (post.P1[:, None] * mo.Yhat)
        if diagonal:
            diag = np.diag(yPy)
            if not np.all(diag > 0.0):
                raise RegistrationError(
                    "axis-scaling CPD", expected="moving points spread along every axis", got="a flat set"
                )
            B = np.diag(np.diag(mo.A) / diag)
        else:
            try:
                B = np.asarray(np.linalg.solve(yPy.T, mo.A.T).T, dtype=np.float64)  # A yPy^-1
            except np.linalg.LinAlgError:
                raise RegistrationError(
                    "affine CPD", expected="moving points spanning 3D", got="a singular second-moment matrix"
                ) from None
        t = mo.mu_x - B @ mo.mu_y
        objective = post.nll
        sigma2 = max((mo.xPx - float(np.trace(mo.A @ B.T))) / (post.Np * 3), SIGMA2_FLOOR)
        moved = Yc @ B.T + t
        change = abs(previous - objective) / max(abs(objective), 1e-300)
        previous = objective
        if change < tolerance or sigma2 <= SIGMA2_FLOOR:
            converged = True
            break
    t_world = t + origin - B @ origin
    return AffineCpdResult(B, t_world, moved + origin, float(sigma2), iterations, converged)
