"""Non-rigid Coherent Point Drift (Myronenko & Song, TPAMI 2010, Fig. 4) with a Nystrom low-rank kernel.

The moving points Y (M, 3) drift to the target X (N, 3) under the displacement G W, G the Gaussian kernel
of width ``beta`` on Y, regularised by ``lam / 2 tr(W^T G W)``. Each M-step solves
``(d(P1) G + lam sigma2 I) W = P X - d(P1) Y``.

Scaling to thousands of points:

* the E-step runs in float32 chunks (:mod:`regrasp.shape.em`): O(M * chunk) memory, no (M, N) matrix;
* G is replaced by its Nystrom approximation on L landmarks chosen by farthest-point sampling,
  ``G ~ U U^T`` with ``U = G(Y, L) V diag(s)^-1/2`` from the eigendecomposition ``G(L, L) = V diag(s) V^T``
  (eigenvalues below ``RANK_RTOL * s_max`` dropped). By the Woodbury identity the M-step reduces to a
  (k, k) solve: ``U^T W = (lam sigma2 I + U^T d(P1) U)^-1 U^T (P X - d(P1) Y)``, O(M k^2) per iteration.
  The resulting field is ``G(x, L) C`` with ``C = V diag(s)^-1/2 U^T W``; at x = Y it equals ``U U^T W``
  exactly, so the field evaluated at the registered points is the registered displacement.

Units: ``beta`` is in the units of the points (metres). ``lam`` is dimensionless, as in Myronenko's
normalised setting: the regulariser scales with sigma2, which carries units, so the M-step uses
``lam / r^2`` with r the RMS radius of the moving set. Registering metres or millimetres then behaves the
same; in raw metres, lambda = 2 would be hundreds of times too weak and the points would slide.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import scipy.linalg

from regrasp.config import option
from regrasp.errors import ConfigError, RegistrationError
from regrasp.shape.em import DEFAULT_CHUNK, SIGMA2_FLOOR, expectation, initial_sigma2
from regrasp.shape.field import DeformationField, gaussian_kernel
from regrasp.shape.rigid_cpd import cpd_affine, cpd_rigid
from regrasp.typing import check_points

__all__ = ["NonRigidCpdConfig", "NonRigidCpdResult", "cpd_nonrigid", "farthest_point_indices", "MIN_POINTS"]

_log = logging.getLogger(__name__)

#: Fewest points either set may have; fewer leave the mixture undetermined.
MIN_POINTS = 4
#: Relative eigenvalue cut-off of the landmark kernel (smaller ones only amplify rounding).
RANK_RTOL = 1e-9


@dataclass(frozen=True)
class NonRigidCpdConfig:
    """Parameters of non-rigid CPD (units of the point coordinates, metres in regrasp)."""

    w: float = option(0.0, "Outlier weight of the uniform mixture component, in [0, 1).")
    beta: float = option(0.05, "Width of the Gaussian motion-coherence kernel (m).")
    lam: float = option(
        2.0, "Regularisation weight lambda (larger: stiffer), for the data scaled to unit RMS radius."
    )
    tolerance: float = option(1e-5, "Stop when the objective changes by less than this fraction.")
    max_iterations: int = option(100, "Most EM iterations.")
    landmarks: int | None = option(
        300, "Nystrom landmarks for the low-rank kernel (None: the exact M x M kernel)."
    )
    prealign: str = option(
        "none", "Pre-alignment fitted first and kept as the field's affine part (scale: per-axis scaling).",
        choices=("none", "rigid", "scale", "affine"),
    )
    outlier_unit: float = option(
        1.0, "Length (m) per which the uniform outlier density is 1/N: w then means what it means for data "
        "of that size (1: raw coordinates, as pycpd; the object's size: Myronenko's normalised setting).",
    )
    chunk: int = option(DEFAULT_CHUNK, "Target points per E-step chunk (memory M x chunk float32).", cli=False)
    sigma2: float | None = option(None, "Initial variance (None: CPD's default from the data).", cli=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.w < 1.0:
            raise ConfigError("w", expected="0 <= w < 1", got=repr(self.w))
        for name in ("beta", "lam"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ConfigError(name, expected="a positive number", got=repr(value))
        if not self.tolerance >= 0.0:
            raise ConfigError("tolerance", expected=">= 0", got=repr(self.tolerance))
        if self.max_iterations < 1:
            raise ConfigError("max_iterations", expected=">= 1", got=repr(self.max_iterations))
        if self.landmarks is not None and self.landmarks < 1:
            raise ConfigError("landmarks", expected=">= 1 or None", got=repr(self.landmarks))
        if self.prealign not in ("none", "rigid", "scale", "affine"):
            raise ConfigError("prealign", expected="none, rigid, scale or affine", got=repr(self.prealign))
        if not (np.isfinite(self.outlier_unit) and self.outlier_unit > 0.0):
            raise ConfigError("outlier_unit", expected="a positive length", got=repr(self.outlier_unit))
        if self.chunk < 1:
            raise ConfigError("chunk", expected=">= 1", got=repr(self.chunk))
        if self.sigma2 is not None and not self.sigma2 > 0.0:
            raise ConfigError("sigma2", expected="a positive variance or None", got=repr(self.sigma2))


class NonRigidCpdResult(NamedTuple):
    """Outcome of non-rigid CPD."""

    field: DeformationField  # displacement in the moving points' frame, evaluable anywhere
    registered: npt.NDArray[np.float64]  # (M, 3) moving points after the drift: Y + field(Y)
    sigma2: float  # final mixture variance (m^2)
    iterations: int
    converged: bool  # the objective settled within tolerance before max_iterations


def farthest_point_indices(points: npt.NDArray[np.float64], count: int) -> npt.NDArray[np.intp]:
    """Return ``count`` indices of an even spread of ``points`` (N, D) by greedy farthest-point sampling.

    Deterministic: it starts from the point farthest from the centroid, so equal inputs give equal subsets
    (the shape space relies on every instance's field sharing the same landmarks).
    """
    n = points.shape[0]
    count = min(count, n)
    chosen = np.zeros(count, dtype=np.intp)
    chosen[0] = int(np.argmax(np.sum((points - points.mean(axis=0)) ** 2, axis=1)))
    d2 = np.sum((points - points[chosen[0]]) ** 2, axis=1)
    # Per-coordinate columns and in-place ufuncs: a row-wise sum over 3 columns is several times slower
    # (20000 -> 2000 points: 1.5 s -> 0.2 s), and the sums are added in the same order, so equal bits.
    cols = [np.ascontiguousarray(points[:, j]) for j in range(points.shape[1])]
    acc, tmp = np.empty(n), np.empty(n)
    for i in range(1, count):
        c = int(np.argmax(d2))
        chosen[i] = c
        np.subtract(cols[0], cols[0][c], out=acc)
        np.multiply(acc, acc, out=acc)
        for col in cols[1:]:
            np.subtract(col, col[c], out=tmp)
            np.multiply(tmp, tmp, out=tmp)
            np.add(acc, tmp, out=acc)
        np.minimum(d2, acc, out=d2)
    return chosen


class _LowRank(NamedTuple):
    U: npt.NDArray[np.float64]  # (M, k): G ~ U U^T
    to_coeffs: npt.NDArray[np.float64]  # (L, k): C = to_coeffs @ (U^T W)
    landmark_index: npt.NDArray[np.intp]  # (L,) landmark indices into the moving points


def _nystrom(moving: npt.NDArray[np.float64], landmarks: int, beta: float) -> _LowRank:
    idx = farthest_point_indices(moving, landmarks)
    centres = moving[idx]
    evals, evecs = np.linalg.eigh(gaussian_kernel(centres, centres, beta))
    keep = evals > RANK_RTOL * evals[-1]
    to_coeffs = evecs[:, keep] / np.sqrt(evals[keep])
    return _LowRank(gaussian_kernel(moving, centres, beta) @ to_coeffs, to_coeffs, idx)


def cpd_nonrigid(
    moving: npt.NDArray[np.float64],
    target: npt.NDArray[np.float64],
    *,
    config: NonRigidCpdConfig | None = None,
) -> NonRigidCpdResult:
    """Return the non-rigid CPD registration of ``moving`` (M, 3) onto ``target`` (N, 3).

    Raises:
        TooFewPointsError, ShapeError, NonFiniteError: bad point sets.
        RegistrationError: degenerate data (all points coincide, the mixture collapses).
    """
    cfg = config or NonRigidCpdConfig()
    Y = check_points("moving", moving, min_points=MIN_POINTS)
    X = check_points("target", target, min_points=MIN_POINTS)
    # Centre both sets on the target's mean: float32 distances keep their precision near the origin.
    origin = X.mean(axis=0)
    Yc, Xc = Y - origin, X - origin
    X32 = Xc.astype(np.float32)
    sigma2 = cfg.sigma2 if cfg.sigma2 is not None else initial_sigma2(Xc, Yc)
    m = Y.shape[0]
    # Pre-alignment: the non-rigid part then only explains what the affine map leaves (and starts from
    # the pre-alignment's variance rather than the much larger initial one).
    B, t = np.eye(3), np.zeros(3)
    if cfg.prealign in ("scale", "affine"):
        aff = cpd_affine(Y, X, w=cfg.w, tolerance=cfg.tolerance, max_iterations=cfg.max_iterations,
                         diagonal=cfg.prealign == "scale", chunk=cfg.chunk, outlier_unit=cfg.outlier_unit)
        B, t, sigma2 = aff.matrix_b, aff.translation, aff.sigma2 if cfg.sigma2 is None else sigma2
    if cfg.prealign == "rigid" or (cfg.prealign != "none" and np.linalg.det(B) <= 0.0):
        # A mirror-symmetric object can pull the affine fit into a reflection, which would turn every
        # carried pose inside out: fall back to the best proper similarity.
        rig = cpd_rigid(Y, X, w=cfg.w, tolerance=cfg.tolerance, max_iterations=cfg.max_iterations, chunk=cfg.chunk,
                        outlier_unit=cfg.outlier_unit)
        B, t, sigma2 = rig.scale * rig.rotation, rig.translation, rig.sigma2 if cfg.sigma2 is None else sigma2
    base = Yc @ B.T + (t + B @ origin - origin)  # the pre-aligned moving points, centred coordinates
    radius2 = float(np.mean(np.sum((Yc - Yc.mean(axis=0)) ** 2, axis=1)))
    if not radius2 > SIGMA2_FLOOR:
        raise RegistrationError("moving points", expected="a spatial extent", got="all points coincide")
    lam = cfg.lam / radius2
    low = _nystrom(Yc, cfg.landmarks, cfg.beta) if cfg.landmarks is not None and cfg.landmarks < m else None
    # Exact CPD works on the full kernel G; the low-rank form only ever needs its factor U.
    G = gaussian_kernel(Yc, Yc, cfg.beta) if low is None else np.zeros((0, 0))
    W = np.zeros_like(Yc) if low is None else np.zeros((low.U.shape[1], 3))  # W, or U^T W when low-rank
    moved = base.copy()
    previous = np.inf
    converged = False
    iterations = 0
    for it in range(1, cfg.max_iterations + 1):
        iterations = it
        post = expectation(X32, moved, sigma2, cfg.w, chunk=cfg.chunk, unit=cfg.outlier_unit)
        if not post.Np > 0.0:
            raise RegistrationError(
                "non-rigid CPD", expected="target points near the moving set", got="zero posterior mass",
                hint="pre-align with cpd_rigid or raise w",
            )
        s = lam * sigma2
        rhs = post.PX - post.P1[:, None] * base
        if low is None:
            W = np.linalg.solve(post.P1[:, None] * G + s * np.eye(m), rhs)
            motion = G @ W
            regulariser = float(np.sum(W * motion))
        else:
            root = low.U * np.sqrt(post.P1)[:, None]
            A = root.T @ root  # U^T d(P1) U as a symmetric rank-k product (half the flops of a general one)
            A[np.diag_indices_from(A)] += s
            W = scipy.linalg.cho_solve(scipy.linalg.cho_factor(A), low.U.T @ rhs)
            motion = low.U @ W
            regulariser = float(np.sum(W * W))
        moved = base + motion
        xPx = float(post.Pt1 @ np.sum(Xc * Xc, axis=1))
        yPy = float(post.P1 @ np.sum(moved * moved, axis=1))
        trPXY = float(np.sum(moved * post.PX))
        sigma2 = max((xPx - 2.0 * trPXY + yPy) / (post.Np * 3), SIGMA2_FLOOR)
        objective = post.nll + 0.5 * lam * regulariser
        change = abs(previous - objective) / max(abs(objective), 1e-300)
        previous = objective
        if change < cfg.tolerance or sigma2 <= SIGMA2_FLOOR:
            converged = True
            break
    linear, offset = B - np.eye(3), t
    if low is None:
        field = DeformationField(Y, W, cfg.beta, linear, offset)
    else:
        # Centres taken from the input itself, bit for bit, so equal inputs give fields on equal centres.
        field = DeformationField(Y[low.landmark_index], low.to_coeffs @ W, cfg.beta, linear, offset)
    _log.debug("non-rigid CPD: %d iterations, sigma2 %.3g, converged %s", iterations, sigma2, converged)
    return NonRigidCpdResult(field, moved + origin, float(sigma2), iterations, converged)
