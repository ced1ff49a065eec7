"""Hough voting recovers known centres from synthetic direction fields."""

from __future__ import annotations

import numpy as np
import pytest

from regrasp.errors import ShapeError
from regrasp.perception.voting import VotingConfig, hough_vote, intersect_rays

H, W = 120, 160


def _field(centres, radii, *, noise_deg=0.0, seed=0):
    """Disks of pixels around each centre (offset so the centre is not the disk's middle), pointing to it."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W].astype(float)
    mask = np.zeros((H, W), bool)
    dirs = np.zeros((H, W, 2))
    owner = np.full((H, W), -1)
    for k, ((cu, cv), r) in enumerate(zip(centres, radii)):
        disk = (u - cu - 0.3 * r) ** 2 + (v - cv) ** 2 < r**2
        mask |= disk
        owner[disk] = k
        vec = np.stack([cu - u, cv - v], axis=-1)
        dirs[disk] = vec[disk]
    ang = np.radians(noise_deg) * rng.standard_normal((H, W))
    c, s = np.cos(ang), np.sin(ang)
    dirs = np.stack([c * dirs[..., 0] - s * dirs[..., 1], s * dirs[..., 0] + c * dirs[..., 1]], axis=-1)
    return mask, dirs, owner


def test_intersection_of_rays_is_exact():
    target = np.array([3.0, -2.0])
    origins = np.array([[0.0, 0.0], [10.0, 1.0], [-4.0, 7.0]])
    np.testing.assert_allclose(intersect_rays(origins, target - origins), target, atol=1e-9)


@pytest.mark.parametrize("noise_deg", [0.0, 3.0])
def test_two_objects_are_found_with_sub_pixel_centres(noise_deg):
    centres = [(45.3, 60.7), (112.2, 58.1)]
    mask, dirs, owner = _field(centres, [25, 22], noise_deg=noise_deg)
    found = hough_vote(mask, dirs, rng=np.random.default_rng(0))
    assert len(found) == 2
    got = sorted(tuple(f.center_px) for f in found)
    np.testing.assert_allclose(got, centres, atol=0.5 if noise_deg == 0 else 1.5)
    for f in found:  # each centre owns (almost) exactly its own disk
        k = int(np.argmin([np.hypot(*(f.center_px - c)) for c in centres]))
        m = f.mask((H, W))
        iou = (m & (owner == k)).sum() / (m | (owner == k)).sum()
        assert iou > 0.95


def test_nothing_to_vote_for():
    assert hough_vote(np.zeros((H, W), bool), np.zeros((H, W, 2)), rng=np.random.default_rng(0)) == []
    # Pixels with random directions do not agree on any centre.
    rng = np.random.default_rng(1)
    mask = np.zeros((H, W), bool)
    mask[40:80, 40:80] = True
    angles = rng.uniform(0, 2 * np.pi, (H, W))
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    assert hough_vote(mask, dirs, rng=rng, config=VotingConfig(min_votes=400)) == []  # a real object gets ~all 1600


def test_shapes_are_checked():
    with pytest.raises(ShapeError):
        hough_vote(np.zeros((H, W), bool), np.zeros((H, W, 3)), rng=np.random.default_rng(0))
    with pytest.raises(ShapeError):
        hough_vote(np.zeros((H, W), bool), np.zeros((H + 1, W, 2)), rng=np.random.default_rng(0))
