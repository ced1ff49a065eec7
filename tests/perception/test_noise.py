"""The time-of-flight depth noise model against its defining formulas."""

from __future__ import annotations

import numpy as np
import pytest

from regrasp.errors import ConfigError, ShapeError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.perception.noise import DepthNoiseConfig, apply_depth_noise, axial_sigma_m, incidence_angles

K = CameraIntrinsics(width=200, height=150, fx=180.0, fy=180.0, cx=99.5, cy=74.5)
AXIAL_ONLY = DepthNoiseConfig(lateral_px=0.0, flying_fraction=0.0, dropout_rate=0.0)


def _plane(z0: float, tilt_deg: float = 0.0) -> np.ndarray:
    """Depth of a plane through (0, 0, z0) tilted about the camera's y axis."""
    u = np.arange(K.width, dtype=float)[None, :].repeat(K.height, 0)
    x_over_z = (u - K.cx) / K.fx
    t = np.tan(np.radians(tilt_deg))
    return (z0 / (1.0 - t * x_over_z)).astype(np.float32)  # plane z = z0 + t * x


def test_off_leaves_depth_exact():
    depth = _plane(1.0)
    out = apply_depth_noise(depth, K, np.random.default_rng(0), DepthNoiseConfig.off())
    np.testing.assert_array_equal(out, depth)


@pytest.mark.parametrize("z0", [0.8, 1.5, 2.5])
def test_axial_std_matches_the_fankhauser_model(z0):
    depth = _plane(z0)
    out = apply_depth_noise(depth, K, np.random.default_rng(1), AXIAL_ONLY)
    measured = np.std(out[5:-5, 5:-5] - depth[5:-5, 5:-5])
    expected_mm = 1.5 - 0.5 * z0 + 0.3 * z0**2
    assert measured == pytest.approx(expected_mm * 1e-3, rel=0.05)


def test_axial_noise_grows_with_incidence():
    assert axial_sigma_m(1.0, np.radians(70)) > 1.5 * axial_sigma_m(1.0, 0.0)


def test_incidence_angle_of_a_tilted_plane():
    angles = incidence_angles(_plane(1.0, tilt_deg=40.0), K)
    # At the principal point the viewing ray is the optical axis, so the angle is the tilt itself.
    assert np.degrees(angles[75, 100]) == pytest.approx(40.0, abs=0.5)


def test_dropout_rate_and_range_limits():
    cfg = DepthNoiseConfig(axial_scale=0.0, lateral_px=0.0, flying_fraction=0.0, dropout_rate=0.1)
    out = apply_depth_noise(_plane(1.0), K, np.random.default_rng(2), cfg)
    assert np.mean(out == 0) == pytest.approx(0.1, abs=0.01)
    near = apply_depth_noise(_plane(0.3), K, np.random.default_rng(2), cfg)
    assert np.all(near == 0)  # closer than the Kinect's 0.5 m minimum range


def test_flying_pixels_lie_between_the_surfaces_at_edges_only():
    depth = np.full(K.shape, 2.0, dtype=np.float32)
    depth[:, :100] = 1.0
    cfg = DepthNoiseConfig(axial_scale=0.0, lateral_px=0.0, flying_fraction=1.0, dropout_rate=0.0)
    out = apply_depth_noise(depth, K, np.random.default_rng(3), cfg)
    changed = out != depth
    assert changed[:, 99].mean() > 0.9 and not changed[:, :99].any() and not changed[:, 100:].any()
    assert np.all((out[:, 99] >= 1.0) & (out[:, 99] <= 2.0))


def test_reproducible_and_checked():
    a = apply_depth_noise(_plane(1.0), K, np.random.default_rng(7))
    b = apply_depth_noise(_plane(1.0), K, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ShapeError):
        apply_depth_noise(np.ones((10, 10)), K, np.random.default_rng(0))
    with pytest.raises(ConfigError):
        DepthNoiseConfig(dropout_rate=2.0)
