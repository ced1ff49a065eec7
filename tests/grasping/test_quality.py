"""Quality on the mesh: the antipodal margin's maths, robustness to noise, the torque factor, pad contact."""

from __future__ import annotations

import numpy as np
import pytest
from tests.grasping.conftest import box_on_table

from regrasp.grasping import MeshRayCaster, pad_contact, robust_quality
from regrasp.grasping.quality import QualityParams


def _grasp(centre, angle=0.0):
    """Top-down grasp (approach -z) closing along x turned by ``angle`` about z."""
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:3, 0] = [c, s, 0.0]
    T[:3, 2] = [0.0, 0.0, -1.0]
    T[:3, 1] = np.cross(T[:3, 2], T[:3, 0])
    T[:3, 3] = centre
    return T


@pytest.fixture(scope="module")
def long_box():
    box = box_on_table((0.05, 0.24, 0.05))
    return box, MeshRayCaster(box)


@pytest.mark.parametrize("angle_deg", [0.0, 10.0, 20.0, 28.0])
def test_nominal_margin_is_one_minus_alpha_over_the_cone(long_box, gripper, angle_deg):
    """On a box a closing line turned by alpha meets both faces at alpha from their normals."""
    _, caster = long_box
    mu = 0.6
    params = QualityParams(friction_coef=mu, n_samples=1)
    T = _grasp([0.0, 0.0, 0.025], np.radians(angle_deg))[None]
    q = robust_quality(caster, T, np.array([0.05]), gripper, params, centre_of_mass=np.array([0.0, 0.0, 0.025]),
                       up_obj=np.array([0.0, 0.0, 1.0]), rng=np.random.default_rng(0))
    expected = 1.0 - np.radians(angle_deg) / np.arctan(mu)
    np.testing.assert_allclose(q.robust_margin, expected, atol=1e-9)
    np.testing.assert_allclose(q.torque_factor, 1.0)
    assert q.force_closure_rate[0] == 1.0


def test_outside_the_cone_is_not_force_closure(long_box, gripper):
    _, caster = long_box
    params = QualityParams(friction_coef=0.3, n_samples=1)
    T = _grasp([0.0, 0.0, 0.025], np.radians(25.0))[None]  # atan(0.3) = 16.7 deg
    q = robust_quality(caster, T, np.array([0.05]), gripper, params, centre_of_mass=np.zeros(3),
                       up_obj=np.array([0.0, 0.0, 1.0]), rng=np.random.default_rng(0))
    assert q.quality[0] == 0.0 and q.force_closure_rate[0] == 0.0


def test_centred_grasp_beats_edge_grasps(long_box, gripper):
    box, caster = long_box
    centred = _grasp([0.0, 0.0, 0.025])
    near_end = _grasp([0.0, 0.105, 0.025])  # 1.5 cm from the end face: noise tips it over the edge
    near_top = _grasp([0.0, 0.0, 0.047])  # 3 mm under the top edge: noise lifts it off
    T = np.stack([centred, near_end, near_top])
    q = robust_quality(caster, T, np.full(3, 0.05), gripper, QualityParams(n_samples=32),
                       centre_of_mass=np.asarray(box.center_mass), up_obj=np.array([0.0, 0.0, 1.0]),
                       rng=np.random.default_rng(4))
    assert q.quality[0] > q.quality[1] and q.quality[0] > q.quality[2]
    assert q.robust_margin[0] > q.robust_margin[2]  # the top edge loses force closure under noise
    assert q.torque_factor[0] == pytest.approx(1.0) and q.torque_factor[1] < 0.2  # 10.5 cm off the centre of mass
    np.testing.assert_allclose(q.torque_factor[1], 1.0 / (1.0 + (0.105 / 0.04) ** 2), rtol=1e-9)


def test_pad_contact_needs_every_finger(long_box, gripper):
    _, caster = long_box
    middle = _grasp([0.0, 0.0, 0.025])
    hanging = _grasp([0.0, 0.11, 0.025])  # one paired finger past the end face
    pads = pad_contact(caster, np.stack([middle, hanging]), np.full(2, 0.05), gripper, QualityParams())
    assert pads.ok.tolist() == [True, False]
    np.testing.assert_allclose(np.sort(pads.contacts[0][:, 0]), [-0.025, 0.025], atol=1e-9)
    np.testing.assert_allclose(np.abs(pads.normals[0][:, 0]), 1.0, atol=1e-9)
    assert pads.coverage[0] == 1.0 and pads.coverage[1] < 0.6


def test_raycaster_hits_are_exact(long_box):
    _, caster = long_box
    o = np.array([[0.2, 0.0, 0.01], [0.0, 0.0, 0.3], [0.3, 0.3, 0.3]])
    d = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, -2.0], [0.0, 0.0, -1.0]])
    hits = caster.cast(o, d)
    assert hits.hit.tolist() == [True, True, False]
    np.testing.assert_allclose(hits.distance[:2], [0.175, 0.25], atol=1e-9)
    np.testing.assert_allclose(hits.normal[:2], [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], atol=1e-9)
    p = caster.hit_points(o, d, hits)
    np.testing.assert_allclose(p[:2], [[0.025, 0.0, 0.01], [0.0, 0.0, 0.05]], atol=1e-9)
    assert np.isnan(p[2]).all()
    fan = caster.cast_from(np.array([0.0, 0.0, 0.3]), np.array([[0.0, 0.0, -1.0], [0.01, 0.0, -1.0], [1.0, 0.0, 0.0]]))
    assert fan.hit.tolist() == [True, True, False]
    np.testing.assert_allclose(fan.distance[1], 0.25 * np.hypot(0.01, 1.0), atol=1e-9)
