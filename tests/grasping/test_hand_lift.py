"""The image stage's hand lift and the sampler's fallback when the arm reached nothing.

A low box lying on the table (4.5 cm high) and a stand-in arm whose hand hits the table unless the grasp
centre is at least ``floor`` above it: at the fingers' own depth (halfway down, or higher where the tips
would reach the table) every grasp fails, lifted toward the camera some pass.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from tests.grasping.conftest import box_on_table

from regrasp.errors import ConfigError, NoSupportGraspError
from regrasp.grasping.sampler import REJECTIONS, ImageSamplerParams, sample_image_candidates
from regrasp.grasping.support import SupportSamplerConfig, sample_support_grasps
from regrasp.grasping.topview import render_view

HEIGHT = 0.045


class _LowTableArm:
    """The hand clears the table only with the grasp centre ``floor`` (m) or more above it (z = 0); it reaches
    every grasp whose hand is clear."""

    def __init__(self, floor: float) -> None:
        self.floor = floor
        self.T_world_functional = None

    def hand_clear(self, T_world_grasp: np.ndarray) -> np.ndarray:
        return T_world_grasp[:, 2, 3] >= self.floor

    def hand_free(self, T_world_grasp: np.ndarray) -> np.ndarray:
        return self.hand_clear(T_world_grasp)

    def reachable(self, T_world_grasp: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
        return self.hand_clear(T_world_grasp)


def _top_view(mesh):
    from regrasp.grasping import MeshRayCaster

    caster = MeshRayCaster(mesh)
    view = render_view(caster, np.eye(4), table_z=0.0, direction=np.array([0.0, 0.0, -1.0]), image_size=120,
                       camera_height=0.5, fov_margin=1.25)
    return caster, view


def test_lifted_candidates_pass_the_hand_test_and_keep_their_contacts_below_the_top(gripper):
    mesh = box_on_table((0.06, 0.2, HEIGHT))
    caster, view = _top_view(mesh)
    floor = 0.032  # above the depth the image stage chooses (halfway, 2.25 cm), under the top less 5 mm

    def clear(centre_cam: np.ndarray, axis_cam: np.ndarray) -> np.ndarray:
        # Camera looks straight down from view.T_world_cam: world height = camera height - depth.
        return view.T_world_cam[2, 3] - centre_cam[:, 2] >= floor

    base = ImageSamplerParams(max_candidates=100000, overhang_test=False)
    plain = sample_image_candidates(view, gripper, base, np.random.default_rng(0), caster=caster, hand_clear=clear)
    assert plain.counts["image_ok"] == 0 and plain.counts["hand"] > 10
    lifts = (0.005, 0.01, 0.015)
    lifted = sample_image_candidates(view, gripper, dataclasses.replace(base, hand_lifts=lifts),
                                     np.random.default_rng(0), caster=caster, hand_clear=clear)
    ok = lifted.reason == 0
    assert lifted.counts["lifted"] == int(ok.sum()) > 10
    height = view.T_world_cam[2, 3] - lifted.centre_cam[ok, 2]
    assert np.all(height >= floor - 1e-9)
    # Each lifted by the first lift that clears: from the plain depth (2.25 cm) that is 1 cm, to 3.25 cm.
    np.testing.assert_allclose(height, HEIGHT / 2 + 0.01, atol=1e-6)
    assert np.all(height <= HEIGHT - base.min_contact_depth + 1e-9)
    assert lifted.counts["hand"] == int((lifted.reason == REJECTIONS.index("hand")).sum())


def test_no_lift_above_the_contact_depth(gripper):
    """A hand that would need the centre higher than 5 mm under the top is not lifted there."""
    mesh = box_on_table((0.06, 0.2, HEIGHT))
    caster, view = _top_view(mesh)

    def clear(centre_cam: np.ndarray, axis_cam: np.ndarray) -> np.ndarray:
        return view.T_world_cam[2, 3] - centre_cam[:, 2] >= HEIGHT - 0.002

    params = ImageSamplerParams(max_candidates=100000, overhang_test=False, hand_lifts=(0.01, 0.02, 0.03))
    c = sample_image_candidates(view, gripper, params, np.random.default_rng(0), caster=caster, hand_clear=clear)
    assert c.counts["image_ok"] == 0 and c.counts.get("lifted", 0) == 0


def test_fallback_lifts_the_hands_only_when_nothing_was_reached(gripper):
    mesh = box_on_table((0.06, 0.2, HEIGHT))
    cfg = SupportSamplerConfig(extra_views=0, variant_tilts_deg=())
    kw = dict(gripper=gripper, table_z=0.0, config=cfg)
    # Reached at the sampler's own depth: the fallback does not run, the set is that without it.
    easy = sample_support_grasps(mesh, np.eye(4), rng=np.random.default_rng(3), reach=_LowTableArm(0.0), **kw)
    plain = sample_support_grasps(mesh, np.eye(4), rng=np.random.default_rng(3), reach=_LowTableArm(0.0),
                                  **{**kw, "config": dataclasses.replace(cfg, fallback_hand_lifts=())})
    assert "fallback" not in easy.counts
    assert [g.T_obj_grasp.tolist() for g in easy.grasps] == [g.T_obj_grasp.tolist() for g in plain.grasps]
    # Reached only lifted: the first pass reaches nothing, the fallback lifts and reaches.
    low = _LowTableArm(0.032)
    with pytest.raises(NoSupportGraspError):
        sample_support_grasps(mesh, np.eye(4), rng=np.random.default_rng(3), reach=low,
                              **{**kw, "config": dataclasses.replace(cfg, fallback_hand_lifts=())})
    got = sample_support_grasps(mesh, np.eye(4), rng=np.random.default_rng(3), reach=low, **kw)
    assert got.counts["fallback"] == 1 and got.counts["lifted"] > 0
    reached = [g for g in got.grasps if g.info["reachable"] > 0]
    assert reached and all(g.T_obj_grasp[2, 3] >= 0.032 - 1e-9 for g in reached)
    assert all(abs(g.T_obj_grasp[2, 3]) <= HEIGHT for g in got.grasps)


def test_lift_options_are_checked():
    with pytest.raises(ConfigError):
        SupportSamplerConfig(hand_lifts=(0.01, 0.005))
    with pytest.raises(ConfigError):
        SupportSamplerConfig(fallback_hand_lifts=(-0.01,))
    with pytest.raises(ConfigError):
        SupportSamplerConfig(functional_separation=0.0)


def test_fallback_leaves_the_callers_random_stream_alone(gripper):
    """The caller's next draws (the handover search's) are the same whether or not the fallback ran."""
    mesh = box_on_table((0.06, 0.2, HEIGHT))
    cfg = SupportSamplerConfig(extra_views=0, variant_tilts_deg=())
    after = []
    for config in (cfg, dataclasses.replace(cfg, fallback_hand_lifts=())):
        rng = np.random.default_rng(5)
        try:
            sample_support_grasps(mesh, np.eye(4), rng=rng, gripper=gripper, table_z=0.0, config=config,
                                  reach=_LowTableArm(0.032))
        except NoSupportGraspError:
            pass
        after.append(rng.random(4))
    np.testing.assert_array_equal(after[0], after[1])


class _SmallBudgetArm(_LowTableArm):
    """Reaches nothing itself; its fallback() (the larger IK budget) reaches every grasp whose hand is clear."""

    def __init__(self) -> None:
        super().__init__(0.0)
        self.asked = 0

    def reachable(self, T_world_grasp: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
        return np.zeros(len(T_world_grasp), dtype=bool)

    def fallback(self) -> _LowTableArm:
        self.asked += 1
        return _LowTableArm(0.0)


def test_fallback_asks_the_reach_for_its_larger_budget(gripper):
    mesh = box_on_table((0.06, 0.2, HEIGHT))
    arm = _SmallBudgetArm()
    got = sample_support_grasps(mesh, np.eye(4), rng=np.random.default_rng(1), gripper=gripper, table_z=0.0,
                                config=SupportSamplerConfig(extra_views=0, variant_tilts_deg=()), reach=arm)
    assert arm.asked == 1 and got.counts["fallback"] == 1
    assert any(g.info["reachable"] > 0 for g in got.grasps)
