"""Lengths and dot products of many short vectors, without a reduction over a 3-long axis.

``np.linalg.norm(x, axis=-1)`` squares ``x`` and sums the last axis with a generic reduction, which for
an axis of 2 or 3 entries runs a loop per vector: on (N, 3) arrays it took 5-13 times as long as adding
the squared columns (collision checks measure millions of sphere distances per trial). The columns are
added in the order the reduction adds them, so the lengths are the same to the bit (tests compare);
likewise ``np.sum(a * b, axis=-1)``.
"""

from __future__ import annotations

import numpy as np

from regrasp.typing import FloatArray

__all__ = ["vector_dots", "vector_norms"]


def vector_norms(x: FloatArray) -> FloatArray:
    """Return ``np.linalg.norm(x, axis=-1)`` (the same values) for a float array x: (..., k).

    k of 1 to 3 goes through the squared columns; other k through ``np.linalg.norm`` itself.
    """
    k = x.shape[-1]
    if not 1 <= k <= 3 or x.dtype != np.float64:
        return np.linalg.norm(x, axis=-1)
    s = x * x
    acc = s[..., 0]
    for i in range(1, k):
        acc = acc + s[..., i]
    return np.sqrt(acc)


def vector_dots(a: FloatArray, b: FloatArray) -> FloatArray:
    """Return ``np.sum(a * b, axis=-1)`` (the same values) for float arrays broadcasting to (..., k).

    k of 1 to 3 goes through the columns' products; other k through ``np.sum`` itself.
    """
    p = a * b
    k = p.shape[-1]
    if not 1 <= k <= 3 or p.dtype != np.float64:
        return np.sum(p, axis=-1)
    acc = p[..., 0]
    for i in range(1, k):
        acc = acc + p[..., i]
    return acc if k > 1 else acc.copy()
