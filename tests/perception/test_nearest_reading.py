"""The free-space test's neighbourhood minimum, gathered at the projected pixels only."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import minimum_filter

from regrasp.perception.consistency import nearest_reading


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 12), st.integers(1, 12), st.integers(0, 2**31 - 1), st.floats(0.0, 0.9))
def test_nearest_reading_is_the_filtered_image_at_the_pixels(h, w, seed, hole_fraction):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.3, 2.0, size=(h, w)).astype(np.float32)
    depth[rng.random((h, w)) < hole_fraction] = 0.0  # no reading
    v, u = rng.integers(0, h, size=50), rng.integers(0, w, size=50)
    expected = minimum_filter(np.where(depth > 0, depth, np.inf), size=3)[v, u]
    out = nearest_reading(depth, v, u)
    assert out.dtype == expected.dtype
    np.testing.assert_array_equal(out, expected)


def test_nearest_reading_takes_the_nearest_neighbour_and_skips_holes():
    depth = np.array([[0.0, 0.0, 0.0, 0.0],
                      [0.0, 1.0, 2.0, 0.0],
                      [0.0, 0.0, 0.0, 0.0]], dtype=np.float32)
    out = nearest_reading(depth, np.array([0, 1, 2, 1]), np.array([0, 2, 3, 3]))
    np.testing.assert_array_equal(out, [1.0, 1.0, 2.0, 2.0])
    assert np.isinf(nearest_reading(np.zeros((3, 3), np.float32), np.array([1]), np.array([1])))[0]
