"""Rotations: Haar-uniform sampling, Markley averaging, angles, hypothesis sets."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_helpers import quaternions
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from regrasp.errors import InputError, NonFiniteError, ShapeError, UnknownNameError
from regrasp.geometry import rotations as rot


def test_random_rotations_are_rotations_and_reproducible():
    R = rot.random_rotations(200, np.random.default_rng(3))
    assert R.shape == (200, 3, 3)
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(R, rot.random_rotations(200, np.random.default_rng(3)))


def test_random_rotations_are_uniform():
    R = rot.random_rotations(20000, np.random.default_rng(0))
    # Haar measure: the rotation angle has density (1 - cos t) / pi on [0, pi], so its CDF is
    # (t - sin t) / pi; and every column is uniform on the sphere (mean ~0, E[x^2] = 1/3).
    angles = np.radians(rot.rotation_angle_deg(np.eye(3), R))
    for t in (np.pi / 4, np.pi / 2, 3 * np.pi / 4):
        assert np.mean(angles <= t) == pytest.approx((t - np.sin(t)) / np.pi, abs=0.015)
    cols = R.reshape(-1, 3, 3).transpose(0, 2, 1).reshape(-1, 3)
    np.testing.assert_allclose(cols.mean(axis=0), 0.0, atol=0.02)
    np.testing.assert_allclose((cols**2).mean(axis=0), 1 / 3, atol=0.01)


def test_average_of_known_rotations():
    # Two rotations about z by +-30 degrees average to the identity; weighted 3:1 the angle is
    # between 0 and 30 degrees, closer to +30.
    qa = Rotation.from_euler("z", 30, degrees=True).as_quat()
    qb = Rotation.from_euler("z", -30, degrees=True).as_quat()
    avg = rot.average_quaternions(np.stack([qa, qb]))
    np.testing.assert_allclose(avg, [0, 0, 0, 1], atol=1e-12)
    weighted = Rotation.from_quat(rot.average_quaternions(np.stack([qa, qb]), [3.0, 1.0]))
    angle = weighted.as_euler("xyz", degrees=True)[2]
    assert 15.0 < angle < 30.0
    # A single quaternion averages to itself (canonical sign).
    q = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_quat()
    np.testing.assert_allclose(rot.average_quaternions(-q[None]), q if q[3] >= 0 else -q, atol=1e-12)


def test_average_of_noisy_cluster_recovers_centre():
    rng = np.random.default_rng(1)
    centre = Rotation.from_euler("xyz", [40, -10, 75], degrees=True)
    noise = Rotation.from_rotvec(rng.normal(0, np.radians(3), (500, 3)))
    q = (centre * noise).as_quat()
    avg = Rotation.from_quat(rot.average_quaternions(q))
    assert np.degrees((avg.inv() * centre).magnitude()) < 0.5


@settings(max_examples=50, deadline=None)
@given(
    st.lists(quaternions(), min_size=1, max_size=8),
    st.lists(st.booleans(), min_size=8, max_size=8),
    st.lists(st.floats(0.1, 10.0), min_size=8, max_size=8),
)
def test_average_is_invariant_to_quaternion_signs(qs, flips, w):
    q = np.stack(qs)
    weights = np.array(w[: len(qs)])
    signs = np.where(np.array(flips[: len(qs)]), -1.0, 1.0)
    a = rot.average_quaternions(q, weights)
    b = rot.average_quaternions(q * signs[:, None], weights)
    assert abs(float(a @ b)) == pytest.approx(1.0, abs=1e-6)
    assert a[3] >= 0.0 and np.linalg.norm(a) == pytest.approx(1.0)


def test_average_bad_inputs():
    with pytest.raises(ShapeError):
        rot.average_quaternions(np.zeros((0, 4)))
    with pytest.raises(InputError):
        rot.average_quaternions(np.zeros((2, 4)))
    with pytest.raises(InputError):
        rot.average_quaternions(np.eye(4)[:2], [-1.0, 2.0])
    with pytest.raises(ShapeError):
        rot.average_quaternions(np.eye(4)[:2], [1.0, 2.0, 3.0])
    with pytest.raises(NonFiniteError):
        rot.average_quaternions([[np.nan, 0, 0, 1]])


def test_rotation_angle_and_axis_rotations():
    Rz = rot.rotations_about_axis([0, 0, 2.0], 4)
    assert Rz.shape == (4, 3, 3)
    np.testing.assert_allclose(rot.rotation_angle_deg(np.eye(3), Rz), [0, 90, 180, 90], atol=1e-9)
    np.testing.assert_allclose(Rz[1] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    assert rot.rotation_angle_deg(Rz[1], Rz[3]) == pytest.approx(180.0)
    with pytest.raises(InputError):
        rot.rotations_about_axis([0, 0, 0], 3)
    with pytest.raises(ShapeError):
        rot.rotation_angle_deg("x", np.eye(3))


def test_group_hypotheses_are_closed_and_cover_so3():
    for kind, size, radius in (("cube", 24, 63.0), ("icosahedral", 60, 45.0)):
        H = rot.hypothesis_rotations(kind)
        assert H.shape == (size, 3, 3)
        np.testing.assert_allclose(H[0], np.eye(3))
        # closure: every product is again an element
        prods = np.einsum("aij,bjk->abik", H, H).reshape(-1, 3, 3)
        d = np.abs(prods[:, None] - H[None]).sum(axis=(2, 3)).min(axis=1)
        assert d.max() < 1e-9
        # covering radius: random rotations are within `radius` degrees of some element
        R = rot.random_rotations(3000, np.random.default_rng(5))
        nearest = np.array([rot.rotation_angle_deg(H, r).min() for r in R])
        assert nearest.max() < radius
    fine = rot.hypothesis_rotations("cube", offset_deg=30.0)
    assert fine.shape == (216, 3, 3)
    R = rot.random_rotations(2000, np.random.default_rng(6))
    assert max(rot.rotation_angle_deg(fine, r).min() for r in R) < 37.0
    with pytest.raises(UnknownNameError):
        rot.hypothesis_rotations("dodecahedral")
    with pytest.raises(InputError):
        rot.hypothesis_rotations("cube", offset_deg=-1.0)
