"""The sampler's faster paths give what the full computations give: the finger-by-finger pad test, depth lookups
that reuse the table's depth, the view cache of the fallback pass."""

from __future__ import annotations

import numpy as np
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.grasping.conftest import box_on_table

from regrasp.grasping import MeshRayCaster, pad_contact
from regrasp.grasping.quality import QualityParams, slide_to_pads
from regrasp.grasping.topview import render_view


def _grasps(n: int, seed: int, spread: float) -> np.ndarray:
    """Grasps (n, 4, 4) about the lying body of :func:`_mug_body`, top-down, closing roughly across it, at random
    places ``spread`` (m) about its middle along it."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.4, 0.4, n)
    x = np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1)
    z = np.broadcast_to([0.0, 0.0, -1.0], (n, 3))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, np.cross(z, x), z
    T[:, :3, 3] = np.stack([rng.uniform(-0.01, 0.01, n), rng.uniform(-spread, spread, n),
                            rng.uniform(0.03, 0.05, n)], axis=1)
    return T


def _mug_body() -> trimesh.Trimesh:
    body = trimesh.creation.cylinder(radius=0.04, height=0.08, sections=64)
    body.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0]))
    body.apply_translation((0.0, 0.0, 0.04))
    return body


def test_pad_test_finger_by_finger_gives_the_full_test_verdicts(gripper):
    """Some grasps hold, most do not (the paired fingers past the short body's ends, closures across an end):
    the same verdicts and contacts, the same fraction and coverage where a grasp holds, NaN where it fails."""
    caster = MeshRayCaster(_mug_body())
    T = _grasps(400, 3, 0.05)
    width = np.full(len(T), 0.08)
    params = QualityParams()
    full = pad_contact(caster, T, width, gripper, params)
    fast = pad_contact(caster, T, width, gripper, params, failed_detail=False)
    assert 0 < full.ok.sum() < len(T) // 2  # both kinds, as in a sampler call
    np.testing.assert_array_equal(fast.ok, full.ok)
    np.testing.assert_array_equal(fast.contacts, full.contacts)
    np.testing.assert_array_equal(fast.normals, full.normals)
    np.testing.assert_array_equal(fast.fraction[full.ok], full.fraction[full.ok])
    np.testing.assert_array_equal(fast.coverage[full.ok], full.coverage[full.ok])
    assert np.isnan(fast.fraction[~full.ok]).all() and np.isnan(fast.coverage[~full.ok]).all()


def test_slide_to_pads_takes_the_same_places_with_either_detail(gripper):
    caster = MeshRayCaster(_mug_body())
    T = _grasps(200, 5, 0.03)
    width = np.full(len(T), 0.08)
    shifts = np.array([0.006, -0.006, 0.012, -0.012])
    T_a, s_a, p_a = slide_to_pads(caster, T, width, gripper, QualityParams(), shifts)
    T_b, s_b, p_b = slide_to_pads(caster, T, width, gripper, QualityParams(), shifts, failed_detail=False)
    assert (s_a[p_a.ok] != 0).any()  # some grasps were slid onto the body
    np.testing.assert_array_equal(T_a, T_b)
    np.testing.assert_array_equal(s_a, s_b)
    np.testing.assert_array_equal(p_a.ok, p_b.ok)
    np.testing.assert_array_equal(p_a.fraction[p_a.ok], p_b.fraction[p_b.ok])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), tilt=st.floats(0.0, 80.0))
def test_depth_at_reusing_the_table_depth_is_the_plain_lookup(seed, tilt):
    """Points inside and outside the image: the image's depth inside, the table's (or FAR_DEPTH) outside."""
    caster = MeshRayCaster(box_on_table((0.08, 0.05, 0.04)))
    t = np.radians(tilt)
    view = render_view(caster, np.eye(4), table_z=0.0, direction=np.array([np.sin(t), 0.0, -np.cos(t)]),
                       image_size=32, camera_height=0.3, fov_margin=1.25)
    uv = np.random.default_rng(seed).uniform(-20.0, 52.0, (50, 7, 2))
    plain = view.depth_at(uv)
    np.testing.assert_array_equal(view.depth_at(uv, background=view.background_at(uv)), plain)
    inside = (np.rint(uv) >= 0).all(axis=-1) & (np.rint(uv) <= 31).all(axis=-1)
    u, v = np.rint(uv[inside]).astype(int).T
    np.testing.assert_array_equal(plain[inside], view.depth[v, u])
    np.testing.assert_allclose(plain[~inside], view.background_at(uv[~inside]), rtol=0, atol=1e-15)


def test_a_view_is_rendered_once_per_direction():
    """The fallback pass looks along the first pass's directions: it gets the first pass's images."""
    from regrasp.grasping.support import SupportSamplerConfig, _render

    caster = MeshRayCaster(box_on_table((0.08, 0.05, 0.04)))
    cfg = SupportSamplerConfig()
    rendered: dict = {}
    down, side = np.array([0.0, 0.0, -1.0]), np.array([0.5, 0.0, -0.5])
    a = _render(rendered, caster, np.eye(4), 0.0, down, 32, cfg)
    assert _render(rendered, caster, np.eye(4), 0.0, down.copy(), 32, cfg) is a
    b = _render(rendered, caster, np.eye(4), 0.0, side, 32, cfg)
    assert b is not a and len(rendered) == 2
    fresh = render_view(caster, np.eye(4), table_z=0.0, direction=side, image_size=32,
                        camera_height=cfg.camera_height, fov_margin=cfg.fov_margin)
    np.testing.assert_array_equal(b.depth, fresh.depth)
    np.testing.assert_array_equal(b.T_world_cam, fresh.T_world_cam)


def test_slide_to_pads_without_shifts_or_grasps(gripper):
    caster = MeshRayCaster(_mug_body())
    T = _grasps(20, 7, 0.03)
    for detail in (True, False):
        T_a, s_a, p_a = slide_to_pads(caster, T, np.full(20, 0.08), gripper, QualityParams(), np.zeros(0),
                                      failed_detail=detail)
        np.testing.assert_array_equal(T_a, T)
        assert not s_a.any()
        np.testing.assert_array_equal(p_a.ok, pad_contact(caster, T, np.full(20, 0.08), gripper, QualityParams()).ok)
        T_e, s_e, p_e = slide_to_pads(caster, T[:0], np.zeros(0), gripper, QualityParams(), np.array([0.006]),
                                      failed_detail=detail)
        assert T_e.shape == (0, 4, 4) and len(s_e) == 0 and len(p_e.ok) == 0
