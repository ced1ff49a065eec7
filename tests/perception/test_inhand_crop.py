"""The in-hand refinement's neighbourhood crop, taken from a cached larger ball of the same frame."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from regrasp.geometry.camera import CameraIntrinsics
from regrasp.perception import inhand
from regrasp.perception.frame import RGBDFrame


def _frame(seed: int) -> RGBDFrame:
    rng = np.random.default_rng(seed)
    K = CameraIntrinsics(width=40, height=30, fx=35.0, fy=35.0, cx=19.5, cy=14.5)
    depth = rng.uniform(0.5, 1.5, size=(30, 40)).astype(np.float32)
    depth[rng.random((30, 40)) < 0.2] = 0.0
    T = np.eye(4)
    T[:3, 3] = rng.normal(0.0, 0.3, 3)
    return RGBDFrame(np.zeros((30, 40, 3), np.uint8), depth, K, T)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.lists(st.tuples(st.floats(-0.08, 0.08), st.floats(0.05, 0.4)), min_size=1,
                                           max_size=6))
def test_points_near_are_the_frame_points_in_the_ball_in_pixel_order(seed, balls):
    frame = _frame(seed)
    points = frame.points_world()
    middle = np.median(points, axis=0)
    for shift, radius in balls:  # balls inside the first one's cache and outside it, in any order
        centre = middle + shift
        expected = points[np.linalg.norm(points - centre, axis=1) < radius]
        np.testing.assert_array_equal(inhand._points_near(frame, centre, radius), expected)


def test_a_ball_inside_the_cached_one_does_not_back_project_the_image_again(monkeypatch):
    frame = _frame(1)
    centre = np.median(frame.points_world(), axis=0)
    calls = []
    real = RGBDFrame.points_world
    monkeypatch.setattr(RGBDFrame, "points_world", lambda self, mask=None: calls.append(1) or real(self, mask))
    inhand._points_near(frame, centre, 0.2)
    inhand._points_near(frame, centre + 0.01, 0.2)  # within the slack of the cached ball
    assert len(calls) == 1
    inhand._points_near(frame, centre + 1.0, 0.2)  # elsewhere: the image again
    assert len(calls) == 2
