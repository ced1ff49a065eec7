"""Array aliases and the one shape/finiteness check used at every public entry.

Shapes in docstrings follow the numpydoc habit: ``points : (N, 3) float64``. The checks below turn a
wrong input into a :class:`regrasp.errors.ShapeError` or :class:`NonFiniteError` that names the
argument, what was expected and what came, instead of a numpy traceback deep inside a function.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from regrasp.errors import NonFiniteError, ShapeError, TooFewPointsError

__all__ = [
    "FloatArray",
    "IntArray",
    "BoolArray",
    "Pose",
    "check_array",
    "check_points",
]

FloatArray = npt.NDArray[np.floating[Any]]
IntArray = npt.NDArray[np.integer[Any]]
BoolArray = npt.NDArray[np.bool_]
Pose = npt.NDArray[np.float64]  # (4, 4) homogeneous rigid transform, see geometry.transforms

#: A dimension in a shape spec: an int (exact size), None (any size) or a name ("N") shown in messages.
Dim = int | str | None


def _shape_text(spec: Sequence[Dim]) -> str:
    return "(" + ", ".join("?" if d is None else str(d) for d in spec) + ("," if len(spec) == 1 else "") + ")"


def check_array(
    name: str,
    value: object,
    shape: Sequence[Dim],
    *,
    dtype: type | np.dtype[Any] = np.float64,
    finite: bool = True,
) -> npt.NDArray[Any]:
    """Return ``value`` as an array of ``dtype`` after checking its shape (and finiteness).

    Args:
        name: the argument's name, used in the error message.
        value: anything ``np.asarray`` accepts.
        shape: the expected shape; an int fixes a size, ``None`` or a string (a named size such as
            ``"N"``) accepts any size. Named sizes that appear twice must agree.
        dtype: the dtype to convert to (float64 by default); conversion failures raise ShapeError.
        finite: reject NaN and infinities (only for float dtypes).

    Raises:
        ShapeError: wrong number of dimensions, wrong size, or not convertible to ``dtype``.
        NonFiniteError: ``finite`` and the array holds NaN or inf.
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ShapeError(
            name, expected=f"array of shape {_shape_text(shape)} convertible to {np.dtype(dtype).name}",
            got=f"{type(value).__name__} ({exc})",
        ) from None
    if arr.ndim != len(shape):
        raise ShapeError(name, expected=f"shape {_shape_text(shape)}", got=f"shape {arr.shape}")
    named: dict[str, int] = {}
    for axis, (want, have) in enumerate(zip(shape, arr.shape)):
        if isinstance(want, int) and want != have:
            raise ShapeError(name, expected=f"shape {_shape_text(shape)}", got=f"shape {arr.shape}")
        if isinstance(want, str):
            if want in named and named[want] != have:
                raise ShapeError(
                    name, expected=f"shape {_shape_text(shape)} with equal '{want}' sizes",
                    got=f"shape {arr.shape} (axis {axis})",
                )
            named[want] = have
    if finite and np.issubdtype(arr.dtype, np.floating) and not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise NonFiniteError(name, expected="finite values", got=f"{bad} NaN or infinite entries")
    return arr


def check_points(name: str, value: object, *, min_points: int = 1, dim: int = 3) -> npt.NDArray[np.float64]:
    """Return ``value`` as an ``(N, dim)`` float64 array of finite points with ``N >= min_points``.

    Raises:
        ShapeError, NonFiniteError: see :func:`check_array`.
        TooFewPointsError: fewer than ``min_points`` points.
    """
    arr = check_array(name, value, ("N", dim))
    if arr.shape[0] < min_points:
        raise TooFewPointsError(name, expected=f"at least {min_points} points", got=f"{arr.shape[0]}")
    return arr
