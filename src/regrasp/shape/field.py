"""A dense deformation field: a sum of Gaussian radial basis functions, evaluable anywhere.

CPD's displacement of the moving points is ``G W`` with ``G[m, i] = exp(-|y_m - y_i|^2 / (2 beta^2))``.
The same expression with the query point in place of ``y_m`` extends it to the whole space, which is what
lets a grasp pose that is not on the model be carried along with the mesh (paper V-A). The kernel centres
are the moving points themselves (exact CPD) or a landmark subset (Nystrom CPD); the field is the same
kind of object either way.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from regrasp.errors import ConfigError, ShapeError
from regrasp.typing import check_array, check_points

__all__ = ["DeformationField", "gaussian_kernel", "polar_rotation"]

#: Query points per block when evaluating a field, bounding memory to O(block * centres).
_BLOCK = 4096


def gaussian_kernel(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], beta: float) -> npt.NDArray[np.float64]:
    """Return exp(-|a_i - b_j|^2 / (2 beta^2)) for a (P, D) and b (Q, D): (P, Q) float64."""
    d2 = np.sum(a * a, axis=1)[:, None] + np.sum(b * b, axis=1)[None, :] - 2.0 * (a @ b.T)
    np.maximum(d2, 0.0, out=d2)
    return np.exp(d2 * (-0.5 / (beta * beta)))


def polar_rotation(matrices: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Return the rotation closest to each (..., 3, 3) matrix (orthogonal polar factor, det +1)."""
    u, _, vt = np.linalg.svd(matrices)
    det = np.linalg.det(u @ vt)
    u = u.copy()
    u[..., :, -1] *= np.where(det < 0.0, -1.0, 1.0)[..., None]
    return np.asarray(u @ vt, dtype=np.float64)


@dataclass(frozen=True)
class DeformationField:
    """Displacement D(x) = L x + o + sum_i coefficients[i] * exp(-|x - centres[i]|^2 / (2 beta^2)).

    The affine part (``linear`` L, ``offset`` o; zero unless CPD was pre-aligned affinely) carries the
    gross size and proportion differences of a category, which the kernel part would only reach with a
    very wide kernel; CPD's regulariser penalises the kernel part only. D is linear in (L, o, W), so
    fields on the same centres and width can be averaged and spanned by PCA.

    Attributes:
        centres: (K, 3) float64 kernel centres, in the frame of the moving (canonical) points.
        coefficients: (K, 3) float64 weights (CPD's W on those centres).
        beta: kernel width in metres.
        linear: (3, 3) float64 L (the affine map minus the identity).
        offset: (3,) float64 o.
    """

    centres: npt.NDArray[np.float64]
    coefficients: npt.NDArray[np.float64]
    beta: float
    linear: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros((3, 3)))
    offset: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        centres = check_points("centres", self.centres)
        coeffs = check_array("coefficients", self.coefficients, (centres.shape[0], 3))
        if not (np.isfinite(self.beta) and self.beta > 0.0):
            raise ConfigError("beta", expected="a positive kernel width", got=repr(self.beta))
        object.__setattr__(self, "centres", centres)
        object.__setattr__(self, "coefficients", coeffs)
        object.__setattr__(self, "beta", float(self.beta))
        object.__setattr__(self, "linear", check_array("linear", self.linear, (3, 3)))
        object.__setattr__(self, "offset", check_array("offset", self.offset, (3,)))

    @classmethod
    def identity(cls, centres: npt.NDArray[np.float64], beta: float) -> DeformationField:
        """Return the zero field on ``centres`` (every point stays where it is)."""
        c = check_points("centres", centres)
        return cls(c, np.zeros_like(c), beta)

    def parameters(self) -> npt.NDArray[np.float64]:
        """Return (L, o, W) flattened: (12 + 3K,) float64; D is linear in it (see :meth:`from_parameters`)."""
        return np.concatenate([self.linear.ravel(), self.offset, self.coefficients.ravel()])

    def from_parameters(self, params: npt.NDArray[np.float64]) -> DeformationField:
        """Return the field on the same centres and width with flattened parameters (12 + 3K,)."""
        p = check_array("params", params, (12 + 3 * self.centres.shape[0],))
        return DeformationField(self.centres, p[12:].reshape(-1, 3), self.beta, p[:9].reshape(3, 3), p[9:12])

    def kernel(self, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Return G(points, centres): (N, K) float64 (the matrix that maps coefficients to displacements)."""
        return gaussian_kernel(check_points("points", points), self.centres, self.beta)

    def displacement(self, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Return D(points): (N, 3) float64 displacements of (N, 3) query points."""
        q = check_points("points", points)
        out = np.zeros_like(q)
        for s in range(0, q.shape[0], _BLOCK):
            out[s : s + _BLOCK] = gaussian_kernel(q[s : s + _BLOCK], self.centres, self.beta) @ self.coefficients
        return out + q @ self.linear.T + self.offset

    def apply(self, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Return points + D(points): (N, 3) float64, the warped points."""
        q = check_points("points", points)
        return q + self.displacement(q)

    def jacobian(self, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Return dD/dx at each query point: (N, 3, 3) float64 with J[n, a, b] = dD_a / dx_b.

        From d/dx exp(-|x - c|^2 / 2b^2) = -(x - c) / b^2 * exp(...):
        J_ab = L_ab - (K_a x_b - sum_i g_i C_ia c_ib) / b^2, with K the kernel part of D.
        """
        q = check_points("points", points)
        cross = (self.coefficients[:, :, None] * self.centres[:, None, :]).reshape(-1, 9)  # (K, 9)
        out = np.zeros((q.shape[0], 3, 3))
        for s in range(0, q.shape[0], _BLOCK):
            x = q[s : s + _BLOCK]
            g = gaussian_kernel(x, self.centres, self.beta)
            disp = g @ self.coefficients
            out[s : s + _BLOCK] = -(disp[:, :, None] * x[:, None, :] - (g @ cross).reshape(-1, 3, 3))
        return out / (self.beta * self.beta) + self.linear

    def local_rotation(
        self, points: npt.NDArray[np.float64], weights: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """Return the rotation (3, 3) of the weighted best rigid fit of ``points`` (N, 3) to their warped positions.

        The Kabsch / Umeyama solution: with centred points a, warped centred points b and weights w (N,),
        R = argmax tr(R^T sum_n w_n b_n a_n^T) over proper rotations (the rotation a patch of surface
        turns by under the field, however it stretches). A field that is a rigid motion gives its rotation.

        Raises:
            ShapeError: weights not (N,) non-negative with a positive sum.
        """
        p = check_points("points", points)
        w = check_array("weights", weights, (p.shape[0],))
        if np.any(w < 0.0) or not float(w.sum()) > 0.0:
            raise ShapeError("weights", expected="non-negative weights with a positive sum")
        q = self.apply(p)
        w = w / float(w.sum())
        a, b = p - w @ p, q - w @ q
        u, _, vt = np.linalg.svd((b * w[:, None]).T @ a)  # sum_n w_n b_n a_n^T = U S V^T
        d = np.sign(np.linalg.det(u @ vt)) or 1.0
        return np.asarray(u @ np.diag([1.0, 1.0, d]) @ vt, dtype=np.float64)

    def warp_pose(self, T_src_x: npt.NDArray[np.float64], *, radius: float = 0.0) -> npt.NDArray[np.float64]:
        """Return the pose (4, 4) carried by the field: origin warped, rotation through polar(I + dD/dx) R.

        ``radius`` > 0 averages the Jacobian over a 3 x 3 x 3 lattice spanning a cube of that half-width
        around the origin: the local rotation of the field at the scale of a hand rather than at one
        point, which is less sensitive to the field's interpolation inside the object.
        """
        T = check_array("T_src_x", T_src_x, (4, 4))
        if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0)):
            raise ShapeError("T_src_x", expected="a homogeneous transform (last row 0 0 0 1)", got=str(T[3]))
        if not (np.isfinite(radius) and radius >= 0.0):
            raise ConfigError("radius", expected="a length >= 0", got=repr(radius))
        origin = T[None, :3, 3]
        if radius > 0.0:
            steps = np.array([-radius, 0.0, radius])
            lattice = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), axis=-1).reshape(-1, 3)
            local = np.eye(3) + self.jacobian(origin + lattice).mean(axis=0)
        else:
            local = np.eye(3) + self.jacobian(origin)[0]
        out = np.eye(4)
        out[:3, :3] = polar_rotation(local @ T[:3, :3])
        out[:3, 3] = self.apply(origin)[0]
        return out
