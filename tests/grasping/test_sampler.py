"""Supportive grasp sampling (V-B) on shapes whose antipodal grasps are known."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from tests.grasping.conftest import box_on_table, yawed

from regrasp.errors import ConfigError, InputError, InvalidPoseError, MeshError, NonFiniteError, NoSupportGraspError
from regrasp.grasping import (
    REJECTIONS,
    MeshRayCaster,
    SupportSamplerConfig,
    render_top_view,
    sample_support_grasps,
)

MU = SupportSamplerConfig().friction_coef


def _cylinder_on_side(radius: float, length: float) -> trimesh.Trimesh:
    """A cylinder lying along the object's y axis, resting on z = 0."""
    cyl = trimesh.creation.cylinder(radius=radius, height=length, sections=96)
    cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
    cyl.apply_translation((0.0, 0.0, radius))
    return cyl


def _check_common(result, mesh, T_world_obj, gripper):
    """Frames, doubling and friction cones of every returned grasp."""
    grasps = result.grasps
    assert len(grasps) >= 2 and len(grasps) % 2 == 0
    down_obj = T_world_obj[:3, :3].T @ np.array([0.0, 0.0, -1.0])
    caster = MeshRayCaster(mesh)
    for g, t in zip(grasps[::2], grasps[1::2]):
        R = g.T_obj_grasp[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        np.testing.assert_allclose(R[:, 2], down_obj, atol=1e-9)  # approach: straight down
        np.testing.assert_allclose(R.T @ t.T_obj_grasp[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-9)
        assert gripper.min_width <= g.width <= gripper.max_width
        a, b = g.contacts_obj
        np.testing.assert_allclose(np.linalg.norm(b - a), g.width, atol=1e-9)
        np.testing.assert_allclose(0.5 * (a + b), g.T_obj_grasp[:3, 3], atol=1e-9)
        # Mesh normals at the contacts (rays along the contact line) lie within the friction cone.
        u = (b - a) / np.linalg.norm(b - a)
        hits = caster.cast(np.stack([a - 0.01 * u, b + 0.01 * u]), np.stack([u, -u]))
        assert hits.hit.all()
        cone = np.arctan(MU)
        assert np.arccos(np.clip(-hits.normal[0] @ u, -1, 1)) < cone
        assert np.arccos(np.clip(hits.normal[1] @ u, -1, 1)) < cone
        assert 0.0 < g.quality <= 1.0


@pytest.mark.parametrize("yaw", [0.0, 0.6])
def test_box_contacts_on_opposite_faces(gripper, yaw):
    box = box_on_table((0.06, 0.24, 0.05))
    T = yawed(yaw, (0.5, 0.1, 0.75))
    r = sample_support_grasps(box, T, rng=np.random.default_rng(0), table_z=0.75, gripper=gripper)
    _check_common(r, box, T, gripper)
    for g in r.grasps:
        a, b = g.contacts_obj
        np.testing.assert_allclose(np.sort([a[0], b[0]]), [-0.03, 0.03], atol=1e-6)  # the two x faces
        assert abs(g.width - 0.06) < 0.003
        assert 0.0 < g.T_obj_grasp[2, 3] < 0.05
        # The paired fingers (7.4 cm apart) and their pads must stay on the 24 cm face.
        assert abs(g.T_obj_grasp[1, 3]) < 0.12 - 0.037
    assert len(r.grasps) >= 2 * 10  # at least ten grasps (1 cm apart) along the face, doubled
    centres = np.array([g.T_obj_grasp[:2, 3] for g in r.grasps[::2]])
    d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    assert d[np.triu_indices(len(centres), 1)].min() >= 0.01


def test_cylinder_on_its_side_width_and_depth(gripper):
    cyl = _cylinder_on_side(0.03, 0.18)
    T = yawed(-0.8, (0.45, -0.05, 0.7))
    r = sample_support_grasps(cyl, T, rng=np.random.default_rng(1), table_z=0.7, gripper=gripper)
    _check_common(r, cyl, T, gripper)
    for g in r.grasps:
        assert abs(g.width - 0.06) < 0.003  # the true width: the diameter
        assert abs(g.T_obj_grasp[2, 3] - 0.03) < 0.006  # halfway down: the widest line
        assert abs(g.T_obj_grasp[0, 3]) < 0.002  # across the axis


def test_centred_grasps_rank_first(gripper):
    """The centre of mass of a long box is at its middle: the best grasps lie near it."""
    box = box_on_table((0.05, 0.24, 0.05))
    r = sample_support_grasps(box, np.eye(4), rng=np.random.default_rng(2), gripper=gripper)
    y = np.array([abs(g.T_obj_grasp[1, 3]) for g in r.grasps[::2]])
    q = np.array([g.quality for g in r.grasps[::2]])
    assert y[0] < 0.02
    assert np.corrcoef(y, q)[0, 1] < -0.5


def test_no_grasp_on_a_thin_rods_tip(gripper):
    """A 2 cm rod sticks 14 cm out of a box: grasps on the rod, never on its last centimetres."""
    body = box_on_table((0.09, 0.09, 0.06))
    rod = trimesh.creation.box((0.02, 0.14, 0.025))
    rod.apply_translation((0.0, 0.045 + 0.07 - 0.002, 0.0325))
    shape = trimesh.boolean.union([body, rod])
    tip = 0.045 + 0.14 - 0.002
    assert shape.is_watertight
    # The rod is thinner than min_part_width's default: the pad test alone is checked here.
    cfg = SupportSamplerConfig(max_grasps=40, quality_threshold=0.0, min_part_width=0.0)
    r = sample_support_grasps(shape, np.eye(4), rng=np.random.default_rng(3), gripper=gripper, config=cfg)
    ys = np.array([g.T_obj_grasp[1, 3] for g in r.grasps])
    on_rod = ys > 0.05
    assert on_rod.any()  # the rod itself is graspable
    # The paired fingers sit 3.7 cm either side of the centre: none may hang off the tip.
    assert np.all(ys[on_rod] < tip - 0.037)
    # Without the pad-contact test the sampler does take the tip.
    loose = SupportSamplerConfig(max_grasps=40, quality_threshold=0.0, min_pad_contact=0.0, min_pad_coverage=0.0,
                                 min_part_width=0.0)
    r2 = sample_support_grasps(shape, np.eye(4), rng=np.random.default_rng(3), gripper=gripper, config=loose)
    assert max(g.T_obj_grasp[1, 3] for g in r2.grasps) > tip - 0.037
    assert r.counts["pads"] > 0 and REJECTIONS.index("pads") in r.candidate_reason


def test_reproducible_from_the_seed(gripper):
    box = box_on_table((0.06, 0.2, 0.05))
    a = sample_support_grasps(box, np.eye(4), rng=np.random.default_rng(5), gripper=gripper)
    b = sample_support_grasps(box, np.eye(4), rng=np.random.default_rng(5), gripper=gripper)
    assert len(a.grasps) == len(b.grasps)
    for ga, gb in zip(a.grasps, b.grasps):
        np.testing.assert_array_equal(ga.T_obj_grasp, gb.T_obj_grasp)


def test_diagnostics_for_a_picture(gripper):
    box = box_on_table((0.06, 0.2, 0.05))
    r = sample_support_grasps(box, np.eye(4), rng=np.random.default_rng(0), gripper=gripper)
    H, W = r.view.depth.shape
    assert r.view.mask.any() and r.candidates_uv.shape[1:] == (2, 2)
    assert len(r.candidate_quality) == len(r.candidates_uv) == len(r.candidate_reason)
    assert np.all(r.selected_view == 0) and r.counts["views"] == 1  # the top view sufficed
    assert r.selected_uv.shape == (len(r.grasps) // 2, 2, 2)
    assert np.all((r.selected_uv >= 0) & (r.selected_uv < W))
    # Every selected grasp is among the top view's positive candidates, at its contacts' pixels.
    positive = r.candidates_uv[r.candidate_quality > 0]
    for uv in r.selected_uv:
        gap = np.min(np.linalg.norm(positive.mean(axis=1) - uv.mean(axis=0), axis=1))
        assert gap < 3.0  # pixels: the mesh contacts recentre the image's edge pixels slightly
    for key in ("render", "image", "pads", "quality", "select", "total"):
        assert r.timings[key] >= 0.0
    assert r.timings["total"] >= r.timings["render"] + r.timings["image"]


def test_top_view_depth_is_metric(gripper):
    box = box_on_table((0.06, 0.2, 0.05))
    T = yawed(0.3, (0.5, 0.0, 0.75))
    view = render_top_view(MeshRayCaster(box), T, table_z=0.75, image_size=120, camera_height=0.4, fov_margin=1.3)
    np.testing.assert_allclose(view.depth[view.mask].min(), 0.4, atol=1e-6)  # the top face
    assert view.table_depth == pytest.approx(0.45)
    np.testing.assert_allclose(view.depth[~view.mask], 0.45)
    area = view.mask.sum() * (0.4 / view.intrinsics.fx) ** 2
    assert area == pytest.approx(0.06 * 0.2, rel=0.08)
    np.testing.assert_allclose(view.T_world_cam[:3, 2], [0.0, 0.0, -1.0])


def test_bad_input(gripper):
    box = box_on_table((0.06, 0.2, 0.05))
    rng = np.random.default_rng(0)
    opened = box.copy()
    opened.update_faces(np.arange(len(opened.faces)) > 0)
    with pytest.raises(MeshError):
        sample_support_grasps(opened, np.eye(4), rng=rng, gripper=gripper)
    with pytest.raises(MeshError):
        sample_support_grasps(trimesh.Trimesh(), np.eye(4), rng=rng, gripper=gripper)
    with pytest.raises(NonFiniteError):
        sample_support_grasps(box, np.full((4, 4), np.nan), rng=rng, gripper=gripper)
    with pytest.raises(InvalidPoseError):
        sample_support_grasps(box, np.diag([1.0, 2.0, 1.0, 1.0]), rng=rng, gripper=gripper)
    with pytest.raises(InputError):
        sample_support_grasps(box, np.eye(4), rng=rng, gripper=gripper, table_z=0.1)  # the box below the table
    with pytest.raises(ConfigError):
        SupportSamplerConfig(friction_coef=-1.0)
    with pytest.raises(ConfigError):
        SupportSamplerConfig(min_grasps=50, max_grasps=30)


def test_too_large_object_names_the_reason(gripper):
    slab = box_on_table((0.3, 0.3, 0.06))
    with pytest.raises(NoSupportGraspError) as info:
        sample_support_grasps(slab, np.eye(4), rng=np.random.default_rng(0), gripper=gripper)
    assert "width 0" in str(info.value)
    assert info.value.result.grasps == []  # the diagnostics travel with the error


def test_side_views_when_the_top_view_fails(gripper):
    """A thin pole on a wide slab: from above only the pole's end shows (no room for the paired fingers)."""
    slab = box_on_table((0.2, 0.2, 0.02))
    pole = trimesh.creation.cylinder(radius=0.012, height=0.2, sections=48)
    pole.apply_translation((0.0, 0.0, 0.02 + 0.1 - 0.001))
    shape = trimesh.boolean.union([slab, pole])
    assert shape.is_watertight
    with pytest.raises(NoSupportGraspError):
        sample_support_grasps(shape, np.eye(4), rng=np.random.default_rng(0), gripper=gripper,
                              config=SupportSamplerConfig(extra_views=0, min_part_width=0.0))
    # The 2.4 cm pole is thinner than min_part_width's default: the views alone are checked here.
    cfg = SupportSamplerConfig(extra_views=2, side_elevation_deg=0.0, min_part_width=0.0)
    r = sample_support_grasps(shape, np.eye(4), rng=np.random.default_rng(0), gripper=gripper, config=cfg)
    assert r.counts["views"] == 3 and np.all(r.selected_view > 0)
    for g in r.grasps:
        c, z = g.T_obj_grasp[:3, 3], g.T_obj_grasp[:3, 2]
        assert np.hypot(c[0], c[1]) < 0.013 and 0.03 < c[2] < 0.22  # on the pole
        assert abs(g.width - 0.024) < 0.003
        np.testing.assert_allclose(z[2], 0.0, atol=1e-9)  # the side view's approach: horizontal
        assert abs(g.T_obj_grasp[2, 0]) < 0.2  # closing across the pole, nearly horizontal


def test_tilted_views_approach_from_the_reference(gripper):
    """A cylinder lying along y, the reference point on the -x side: the tilted views' grasps approach at the
    configured tilts from straight down, their cameras at the configured azimuths about the reference's."""
    mesh = _cylinder_on_side(0.03, 0.25)
    T = yawed(0.0, (0.4, 0.0, 0.0))
    cfg = SupportSamplerConfig(view_tilts_deg=(30.0, 50.0), view_azimuths_deg=(-20.0, 0.0, 20.0))
    reference = np.array([-0.1, 0.0, 0.5])  # azimuth 180 deg from the object's centre
    r = sample_support_grasps(mesh, T, rng=np.random.default_rng(0), gripper=gripper, config=cfg,
                              reference_world=reference)
    assert r.counts["views"] == 7
    tilted = [g for g, v in zip(r.grasps[::2], r.selected_view) if v > 0]
    assert tilted
    for g, v in zip(r.grasps[::2], r.selected_view):
        z = T[:3, :3] @ g.T_obj_grasp[:3, 2]
        tilt, azimuth = np.degrees(np.arccos(-z[2])), np.degrees(np.arctan2(-z[1], -z[0]))
        if v == 0:
            assert tilt < 1e-6
            continue
        k = int(v) - 1  # views: top, then tilts x azimuths
        assert tilt == pytest.approx(cfg.view_tilts_deg[k // 3], abs=1e-6)
        assert (azimuth - 180.0 - cfg.view_azimuths_deg[k % 3] + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-6)
        # Contacts on the cylinder's surface, the centre inside it (depth computed in the view's frame).
        c = g.T_obj_grasp[:3, 3]
        assert np.hypot(c[0], c[2] - 0.03) < 0.03
        for p in g.contacts_obj:
            assert np.hypot(p[0], p[2] - 0.03) == pytest.approx(0.03, abs=2e-3)
        assert abs(g.T_obj_grasp[1, 1]) > 0.9  # the paired fingers spread along the cylinder
    # No reference: the paper's top view alone; no view at all is an error.
    plain = sample_support_grasps(mesh, T, rng=np.random.default_rng(0), gripper=gripper, config=cfg)
    assert plain.counts["views"] == 1
    with pytest.raises(ConfigError):
        sample_support_grasps(mesh, T, rng=np.random.default_rng(0), gripper=gripper,
                              config=SupportSamplerConfig(top_view=False))
    with pytest.raises(ConfigError):
        SupportSamplerConfig(view_tilts_deg=(95.0,))


def _hexagonal_prism_on_a_face(radius: float, length: float) -> trimesh.Trimesh:
    """A hexagonal prism lying along the object's y axis on one of its faces: at mid-height a vertex edge on either
    side, above and below it faces whose normals lie 30 degrees from the horizontal."""
    prism = trimesh.creation.cylinder(radius=radius, height=length, sections=6)
    prism.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
    prism.apply_translation((0.0, 0.0, -prism.bounds[0, 2]))
    return prism


def test_only_robust_force_closure_is_selectable(gripper):
    """A grasp across a hexagon's side edges is in closure as sampled but loses it under pose noise (its faces lie 30
    deg from the closing line, the cone atan(0.6) = 31 deg): a stricter min_closure_rate drops more of the same
    candidates (the same draws: the rate is applied after scoring) and every grasp it keeps clears it."""
    prism = _hexagonal_prism_on_a_face(0.035, 0.2)
    rates: dict[float, list[float]] = {}
    dropped: dict[float, int] = {}
    for floor in (0.0, 0.8):
        cfg = SupportSamplerConfig(min_closure_rate=floor)
        r = sample_support_grasps(prism, np.eye(4), rng=np.random.default_rng(0), gripper=gripper, config=cfg)
        rates[floor] = [g.info["force_closure_rate"] for g in r.grasps]
        dropped[floor] = r.counts["no_closure"]
        assert all(rate >= floor for rate in rates[floor])
    assert min(rates[0.0]) < 0.8  # the loose floor keeps fragile grasps, the strict one drops them
    assert dropped[0.8] > dropped[0.0]


def test_min_closure_rate_is_a_fraction():
    with pytest.raises(ConfigError):
        SupportSamplerConfig(min_closure_rate=1.5)


def _box_with_rod() -> trimesh.Trimesh:
    """A 9 cm box with a rod 2 cm thick sticking 14 cm out of it along +y."""
    body = box_on_table((0.09, 0.09, 0.06))
    rod = trimesh.creation.box((0.02, 0.14, 0.025))
    rod.apply_translation((0.0, 0.045 + 0.07 - 0.002, 0.0325))
    return trimesh.boolean.union([body, rod])


def test_thin_parts_are_the_last_resort(gripper):
    """With min_part_width 3.5 cm no grasp takes the 2 cm rod while the box offers one (without the rule some do); a
    rod alone is still grasped (the last resort), across its 2 cm."""
    shape = _box_with_rod()
    base = dict(max_grasps=40, quality_threshold=0.0)
    loose = sample_support_grasps(shape, np.eye(4), rng=np.random.default_rng(3), gripper=gripper,
                                  config=SupportSamplerConfig(**base, min_part_width=0.0))
    assert any(g.T_obj_grasp[1, 3] > 0.05 for g in loose.grasps)
    r = sample_support_grasps(shape, np.eye(4), rng=np.random.default_rng(3), gripper=gripper,
                              config=SupportSamplerConfig(**base, min_part_width=0.035))
    assert r.grasps and all(g.width >= 0.035 for g in r.grasps)
    assert all(g.T_obj_grasp[1, 3] < 0.05 for g in r.grasps)
    rod = box_on_table((0.02, 0.2, 0.025))
    alone = sample_support_grasps(rod, np.eye(4), rng=np.random.default_rng(0), gripper=gripper,
                                  config=SupportSamplerConfig(min_part_width=0.035))
    assert alone.grasps and all(abs(g.width - 0.02) < 0.003 for g in alone.grasps)


def test_min_part_width_is_a_length():
    with pytest.raises(ConfigError):
        SupportSamplerConfig(min_part_width=-0.01)


class _RodOnlyArm:
    """Reaches only grasps whose centre lies beyond ``y_min`` (on the rod of :func:`_box_with_rod`); hands always
    clear of the table."""

    T_world_functional = None

    def __init__(self, y_min: float) -> None:
        self.y_min = y_min

    def hand_clear(self, T_world_grasp: np.ndarray) -> np.ndarray:
        return np.ones(len(T_world_grasp), dtype=bool)

    def hand_free(self, T_world_grasp: np.ndarray) -> np.ndarray:
        return self.hand_clear(T_world_grasp)

    def reachable(self, T_world_grasp: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
        return T_world_grasp[:, 1, 3] > self.y_min


def test_the_fallback_takes_a_thin_part_only_when_nothing_wider_is_reached(gripper):
    """The arm reaches the box: no grasp of the 2 cm rod is selected. It reaches only the rod: the first pass (thin
    parts left out) reaches nothing, the fallback takes the rod and its grasps come first."""
    shape = _box_with_rod()
    cfg = SupportSamplerConfig(extra_views=0, variant_tilts_deg=(), min_part_width=0.035)
    kw = dict(gripper=gripper, table_z=0.0, config=cfg)
    box = sample_support_grasps(shape, np.eye(4), rng=np.random.default_rng(3), reach=_RodOnlyArm(-1.0), **kw)
    assert "fallback" not in box.counts  # reached at once: no second pass
    assert all(g.width >= 0.035 for g in box.grasps)
    rod = sample_support_grasps(shape, np.eye(4), rng=np.random.default_rng(3), reach=_RodOnlyArm(0.05), **kw)
    assert rod.counts["fallback"] == 1
    reached = [g for g in rod.grasps if g.info["reachable"] > 0]
    assert reached and all(g.T_obj_grasp[1, 3] > 0.05 and g.width < 0.035 for g in reached)
    assert rod.grasps[0].info["reachable"] > 0
