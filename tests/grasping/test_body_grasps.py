"""Supportive grasps on lying bodies: a wide cylinder, a short mug-like one, and what the gripper cannot open to.

The test gripper (conftest) is the default robot's as it was before its fingers opened to 15.5 cm: one
finger on -x, two 7.4 cm apart on +x, pads 3.4 cm wide, a grasp width of at most 10.5 cm.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from regrasp.errors import NoSupportGraspError
from regrasp.grasping import MeshRayCaster, pad_contact
from regrasp.grasping.quality import QualityParams, slide_to_pads
from regrasp.grasping.support import SupportSamplerConfig, sample_support_grasps


def _lying_cylinder(diameter: float, length: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A cylinder standing on z = 0 in its object frame (axis +z), and T_world_obj laying it along world y."""
    mesh = trimesh.creation.cylinder(radius=diameter / 2, height=length, sections=96)
    mesh.apply_translation((0.0, 0.0, length / 2))
    T = np.eye(4)
    T[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]  # object z -> world y
    T[:3, 3] = (0.0, -length / 2, diameter / 2)
    return mesh, T


def test_a_wide_lying_cylinder_gets_firm_body_grasps_across(gripper):
    """10 cm across (the gripper closes around at most 10.5 cm): grasps across the axis, pads on the body."""
    mesh, T = _lying_cylinder(0.10, 0.20)
    r = sample_support_grasps(mesh, T, rng=np.random.default_rng(0), gripper=gripper, table_z=0.0)
    assert len(r.grasps) >= 10
    for g in r.grasps:
        assert g.width == pytest.approx(0.10, abs=0.004)  # across the cylinder, not along it
        assert abs(g.T_obj_grasp[2, 0]) < 0.1  # closing axis orthogonal to the cylinder's axis (object z)
        # The two paired fingers (3.7 cm either side along the axis) stay on the 20 cm body.
        assert 0.037 <= g.T_obj_grasp[2, 3] <= 0.20 - 0.037
    assert max(g.quality for g in r.grasps) > 0.4
    # Every selected grasp passes the pad test, in both finger layouts.
    Ts = np.stack([g.T_obj_grasp for g in r.grasps])
    pads = pad_contact(MeshRayCaster(mesh), Ts, np.array([g.width for g in r.grasps]), gripper,
                       SupportSamplerConfig().quality_params())
    assert pads.ok.all() and np.median(pads.coverage) == 1.0


def test_a_cylinder_wider_than_the_opening_has_no_grasp(gripper):
    """12 cm across, 20 cm long: neither across nor along fits a 10.5 cm grasp (the test gripper's limit)."""
    mesh, T = _lying_cylinder(0.12, 0.20)
    with pytest.raises(NoSupportGraspError):
        sample_support_grasps(mesh, T, rng=np.random.default_rng(0), gripper=gripper, table_z=0.0)


def test_a_short_body_gets_grasps_the_old_pad_test_refused(gripper):
    """A mug-sized cylinder, 7.5 cm long and wide: the paired fingers, 7.4 cm apart, overhang its ends or rim.

    Grasps across it hold only near its middle, grasps along it (on the end faces) with the paired fingers
    on the faces' edges; 40 percent of each pad on the body and sliding along the pads find them.
    """
    mesh, T = _lying_cylinder(0.075, 0.075)
    cfg = SupportSamplerConfig(quality_threshold=0.0)
    r = sample_support_grasps(mesh, T, rng=np.random.default_rng(1), gripper=gripper, table_z=0.0, config=cfg)
    assert len(r.grasps) >= 8 and r.counts["slid"] > 0
    for g in r.grasps:
        assert g.width == pytest.approx(0.075, abs=0.004)
        if abs(g.T_obj_grasp[2, 0]) < 0.2:  # across the axis: centred on the body's length
            assert abs(g.T_obj_grasp[2, 3] - 0.0375) < 0.008
    # The old test (60 percent of each pad, 30 percent of its rays, no sliding) kept far fewer.
    strict = SupportSamplerConfig(quality_threshold=0.0, min_pad_coverage=0.6, min_pad_contact=0.3,
                                  pad_slide_steps=0)
    try:
        old = sample_support_grasps(mesh, T, rng=np.random.default_rng(1), gripper=gripper, table_z=0.0,
                                    config=strict).grasps
    except NoSupportGraspError:
        old = []
    assert len(old) < len(r.grasps) / 2


def test_slide_to_pads_moves_an_off_centre_grasp_onto_the_body(gripper):
    """On a 7.4 cm long box a grasp 1.8 cm off the middle hangs a paired finger off the end; sliding fixes it."""
    box = trimesh.creation.box((0.05, 0.074, 0.05))
    box.apply_translation((0.0, 0.0, 0.025))
    caster = MeshRayCaster(box)
    T = np.eye(4)
    T[:3, 2] = (0.0, 0.0, -1.0)
    T[:3, 1] = np.cross(T[:3, 2], T[:3, 0])  # pads' y = -y_box
    T[:3, 3] = (0.0, 0.018, 0.025)  # 1.8 cm off: the finger at -3.7 cm in grasp y sits at +5.5 cm, off the end
    params = QualityParams()
    width = np.array([0.05])
    assert not pad_contact(caster, T[None], width, gripper, params).ok[0]
    T2, shift, pads = slide_to_pads(caster, T[None], width, gripper, params, np.array([0.006, -0.006, 0.012, -0.012]))
    assert pads.ok[0]
    # +y_grasp = -y_box: 1.2 cm back toward the middle is the first place where that finger has two of its
    # five pad columns (40 percent) on the box; 6 mm leaves it one.
    assert shift[0] == pytest.approx(0.012)
    np.testing.assert_allclose(T2[0, :3, 3], [0.0, 0.006, 0.025], atol=1e-12)
    np.testing.assert_allclose(pads.contacts[0][:, 0], [-0.025, 0.025], atol=1e-9)
    # A grasp that holds where it is stays there.
    T_mid = T.copy()
    T_mid[:3, 3] = (0.0, 0.0, 0.025)
    _, shift_mid, pads_mid = slide_to_pads(caster, T_mid[None], width, gripper, params, np.array([0.006, -0.006]))
    assert pads_mid.ok[0] and shift_mid[0] == 0.0


def test_a_thin_rods_tip_is_not_slid_into_a_grasp(gripper):
    """A 2 cm rod: a grasp on its tip (a paired finger 2 cm past the end) stays rejected after sliding a little."""
    rod = trimesh.creation.box((0.02, 0.20, 0.02))
    rod.apply_translation((0.0, 0.0, 0.01))
    caster = MeshRayCaster(rod)
    T = np.eye(4)
    T[:3, 2] = (0.0, 0.0, -1.0)
    T[:3, 1] = np.cross(T[:3, 2], T[:3, 0])
    T[:3, 3] = (0.0, -0.1, 0.01)  # the rod's end under the grasp centre
    params = QualityParams()
    _, _, pads = slide_to_pads(caster, T[None], np.array([0.02]), gripper, params, np.array([0.006, -0.006]))
    assert not pads.ok[0]
    # In the rod's middle, the same grasp holds.
    T[:3, 3] = (0.0, 0.0, 0.01)
    assert pad_contact(caster, T[None], np.array([0.02]), gripper, params).ok[0]


class _TiltedArm:
    """A stand-in for the supportive arm's test: the hand is always clear, only approaches tilted 20+ degrees
    from straight down are reached (a far, low object)."""

    def __init__(self) -> None:
        self.asked = 0

    def hand_clear(self, T_world_grasp: np.ndarray) -> np.ndarray:
        return np.ones(len(T_world_grasp), dtype=bool)

    def hand_free(self, T_world_grasp: np.ndarray) -> np.ndarray:
        return np.ones(len(T_world_grasp), dtype=bool)

    def reachable(self, T_world_grasp: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
        self.asked += len(T_world_grasp)
        return -T_world_grasp[:, 2, 2] < np.cos(np.radians(20.0))


def test_reach_test_selects_reachable_grasps_and_tilts_the_others(gripper):
    """With only the top view, nothing the sampler finds is reached; its best grasps tilted about their closing
    axes are (same contacts, width and quality), and the selection takes those first."""
    mesh, T = _lying_cylinder(0.08, 0.20)
    cfg = SupportSamplerConfig(extra_views=0)
    arm = _TiltedArm()
    r = sample_support_grasps(mesh, T, rng=np.random.default_rng(0), gripper=gripper, table_z=0.0, config=cfg,
                              reach=arm)
    assert arm.asked > 0 and r.counts["variants"] > 0 and r.counts["reachable"] >= 1
    first = r.grasps[0]
    assert first.info["reachable"] == 1.0 and abs(first.info["approach_tilt_deg"]) in (25.0, 45.0)
    z = T[:3, :3] @ first.T_obj_grasp[:3, 2]
    assert np.degrees(np.arccos(-z[2])) == pytest.approx(abs(first.info["approach_tilt_deg"]), abs=1e-6)
    # The contacts stay on the closing line through the centre (a turn about that line moves neither).
    c = first.contacts_obj
    x = first.T_obj_grasp[:3, 0]
    assert np.linalg.norm(np.cross(c[1] - c[0], x)) < 1e-6
    assert np.linalg.norm(np.cross(first.T_obj_grasp[:3, 3] - c[0], x)) < 1e-6
    # Every reached grasp comes before every other one, and all are doubled.
    flags = [max(r.grasps[i].info["reachable"], r.grasps[i + 1].info["reachable"]) for i in range(0, len(r.grasps), 2)]
    assert flags == sorted(flags, reverse=True)
    assert len(r.selected_view) == len(r.grasps) // 2 and np.all(r.selected_view == 0)  # from the one view
