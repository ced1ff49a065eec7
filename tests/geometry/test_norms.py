"""vector_norms against np.linalg.norm: the same lengths to the bit, on every shape the checks use."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from regrasp.geometry.norms import vector_dots, vector_norms

_FLOATS = st.floats(-1e3, 1e3, allow_nan=False, width=64)


@settings(max_examples=60, deadline=None)
@given(x=arrays(np.float64, st.tuples(st.integers(0, 30), st.integers(1, 3)), elements=_FLOATS))
def test_rows_equal_linalg_norm_bitwise(x):
    np.testing.assert_array_equal(vector_norms(x), np.linalg.norm(x, axis=-1))


@pytest.mark.parametrize("shape", [(7, 3), (40, 24, 3), (5, 24, 24, 3), (1000, 2), (3,)])
def test_batches_and_views_equal_linalg_norm_bitwise(shape):
    rng = np.random.default_rng(len(shape))
    x = rng.normal(size=shape) * rng.uniform(1e-4, 10.0, size=shape[:-1] + (1,))
    np.testing.assert_array_equal(vector_norms(x), np.linalg.norm(x, axis=-1))
    if x.ndim >= 2:  # strided views (a gathered difference, a transposed batch)
        y = np.swapaxes(x, 0, -2) if x.ndim > 2 else x[::2]
        np.testing.assert_array_equal(vector_norms(y), np.linalg.norm(y, axis=-1))
    assert vector_norms(np.array([3.0, 4.0])) == 5.0


def test_other_lengths_fall_back():
    x = np.random.default_rng(0).normal(size=(9, 5))
    np.testing.assert_array_equal(vector_norms(x), np.linalg.norm(x, axis=-1))


@settings(max_examples=60, deadline=None)
@given(a=arrays(np.float64, st.tuples(st.integers(0, 30), st.integers(1, 3)), elements=_FLOATS), data=st.data())
def test_row_dots_equal_numpy_sum_bitwise(a, data):
    b = data.draw(arrays(np.float64, a.shape, elements=_FLOATS))
    np.testing.assert_array_equal(vector_dots(a, b), np.sum(a * b, axis=-1))
    np.testing.assert_array_equal(vector_dots(a, b[:1]), np.sum(a * b[:1], axis=-1))  # broadcast row
