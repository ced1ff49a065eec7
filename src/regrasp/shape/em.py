"""The E-step shared by every CPD variant: posteriors of a Gaussian mixture, in float32 chunks.

CPD (Myronenko & Song 2010) needs only three sums of the (M, N) posterior matrix ``P``: ``P1 = P 1``,
``Pt1 = P^T 1`` and ``PX = P X``. They are accumulated over chunks of target columns, so memory stays
O(M * chunk) float32 instead of the O(M * N) float64 of a dense implementation. Each chunk is one
augmented matrix product that yields the full exponent (no separate distance pass), an in-place exp, and a
second product that gives ``PX`` and ``P1`` at once without normalising ``P`` itself.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from regrasp.errors import RegistrationError

__all__ = ["Posterior", "expectation", "initial_sigma2", "DEFAULT_CHUNK", "SIGMA2_FLOOR"]

#: Target columns per chunk; (M, chunk) float32 buffers of a few MiB stay cache-friendly.
DEFAULT_CHUNK = 512
#: Smallest variance CPD is allowed to reach (m^2); below it the mixture is degenerate.
SIGMA2_FLOOR = 1e-12


class Posterior(NamedTuple):
    """Sums of the CPD posterior matrix P (M, N) and the negative log-likelihood at the current sigma2."""

    P1: npt.NDArray[np.float64]  # (M,) row sums
    Pt1: npt.NDArray[np.float64]  # (N,) column sums
    PX: npt.NDArray[np.float64]  # (M, D) P @ X
    Np: float  # total mass (sum of P)
    nll: float  # -sum_n log p(x_n) up to a constant (the data term of CPD's objective)


def initial_sigma2(target: npt.NDArray[np.float64], moving: npt.NDArray[np.float64]) -> float:
    """Return CPD's initial variance sum_mn |x_n - y_m|^2 / (D M N), in O(M + N) instead of O(M N)."""
    n, d = target.shape
    m = moving.shape[0]
    sx, sy = target.sum(axis=0), moving.sum(axis=0)
    total = m * float(np.sum(target * target)) + n * float(np.sum(moving * moving)) - 2.0 * float(sx @ sy)
    sigma2 = total / (d * m * n)
    if not sigma2 > SIGMA2_FLOOR:
        raise RegistrationError(
            "CPD initial variance", expected="point sets with spatial extent", got=f"sigma2 = {sigma2:.3g}",
            hint="all points coincide",
        )
    return sigma2


def expectation(
    target32: npt.NDArray[np.float32],
    moved: npt.NDArray[np.float64],
    sigma2: float,
    w: float,
    *,
    chunk: int = DEFAULT_CHUNK,
    unit: float = 1.0,
) -> Posterior:
    """Return the posterior sums for target (N, D) float32 points and moved model points (M, D).

    ``P[m, n] = k_mn / (sum_m' k_m'n + c)`` with ``k_mn = exp(-|x_n - t_m|^2 / (2 sigma2))`` and the
    uniform outlier term ``c = (2 pi sigma2 / unit^2)^(D/2) w / (1 - w) M / N``. The uniform density is
    1/N per ``unit``^D, so ``w`` means the same in any length unit only if ``unit`` scales with the data
    (Myronenko's normalised setting: unit = the data's RMS radius); unit 1 is the raw coordinates' unit,
    where in metres the term is hundreds of times weaker than in normalised data. Coordinates should be centred near
    the origin (the caller does it) so that the float32 expansion |x|^2 - 2 x.t + |t|^2 keeps its precision.
    """
    n, d = target32.shape
    m = moved.shape[0]
    c = (2.0 * math.pi * sigma2 / (unit * unit)) ** (d / 2.0) * w / (1.0 - w) * m / n
    inv = 1.0 / sigma2
    # exponent[m, n] = t_m.x_n / s2 - |t_m|^2 / (2 s2) - |x_n|^2 / (2 s2), as one product of augmented rows.
    left = np.empty((m, d + 2), dtype=np.float32)
    left[:, :d] = moved * inv
    left[:, d] = -0.5 * inv * np.sum(moved * moved, axis=1)
    left[:, d + 1] = 1.0
    x2 = np.sum(target32.astype(np.float64) ** 2, axis=1)
    right = np.empty((n, d + 2), dtype=np.float32)
    right[:, :d] = target32
    right[:, d] = 1.0
    right[:, d + 1] = -0.5 * inv * x2
    P1 = np.zeros(m, dtype=np.float64)
    PX = np.zeros((m, d), dtype=np.float64)
    Pt1 = np.zeros(n, dtype=np.float64)
    log_den = 0.0
    tiny = np.finfo(np.float32).tiny
    weighted = np.empty((min(chunk, n), d + 1), dtype=np.float32)
    buf = np.empty((m, min(chunk, n)), dtype=np.float32)
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        width = stop - start
        k = buf[:, :width]
        np.matmul(left, right[start:stop].T, out=k)
        np.minimum(k, 0.0, out=k)  # rounding can push the exponent of coincident points above 0
        np.exp(k, out=k)
        colsum = k.sum(axis=0, dtype=np.float64)
        den = np.maximum(colsum + c, tiny)
        inv_den = 1.0 / den
        wv = weighted[:width]
        wv[:, :d] = target32[start:stop] * inv_den[:, None]
        wv[:, d] = inv_den
        acc = k @ wv  # (M, D + 1): columns 0..D-1 add to PX, column D to P1
        PX += acc[:, :d]
        P1 += acc[:, d]
        Pt1[start:stop] = colsum * inv_den
        log_den += float(np.sum(np.log(den)))
    Np = float(P1.sum())
    nll = -log_den + 0.5 * n * d * math.log(sigma2)
    return Posterior(P1, Pt1, PX, Np, nll)
