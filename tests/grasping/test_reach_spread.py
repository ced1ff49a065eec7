"""The sampler's image overhang test, its reach test's spread over places, and the exclusion of failed grasps.

Shapes: cylinders lying on the table (object axis +z laid along world y), the test gripper of conftest (one
finger on -x, two 7.4 cm apart on +x, pads 3.4 cm wide).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from regrasp.grasping import MeshRayCaster, pad_contact
from regrasp.grasping.sampler import REJECTIONS, ImageSamplerParams, sample_image_candidates
from regrasp.grasping.support import SupportSamplerConfig, _regions, sample_support_grasps
from regrasp.grasping.topview import render_view


def _lying_cylinder(diameter: float, length: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A cylinder standing on z = 0 in its object frame (axis +z), and T_world_obj laying it along world y."""
    mesh = trimesh.creation.cylinder(radius=diameter / 2, height=length, sections=96)
    mesh.apply_translation((0.0, 0.0, length / 2))
    T = np.eye(4)
    T[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]  # object z -> world y
    T[:3, 3] = (0.0, -length / 2, diameter / 2)
    return mesh, T


def _frames(centre: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    T = np.zeros((len(centre), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, np.cross(z, x), z, centre
    T[:, 3, 3] = 1.0
    return T


@pytest.mark.parametrize("length", [0.03, 0.075])
def test_overhang_drops_only_grasps_the_pad_test_refuses(gripper, length):
    """On a short lying cylinder (3 cm: the paired fingers, 7.4 cm apart, pass both ends of grasps across it;
    7.5 cm: a mug's body) every candidate the image's overhang test drops fails the mesh's pad test."""
    mesh, T = _lying_cylinder(0.05, length)
    caster = MeshRayCaster(mesh)
    view = render_view(caster, T, table_z=0.0, direction=np.array([0.0, 0.0, -1.0]), image_size=160,
                       camera_height=0.5, fov_margin=1.25)
    params = ImageSamplerParams(max_candidates=100000)
    c = sample_image_candidates(view, gripper, params, np.random.default_rng(0), caster=caster)
    over = np.flatnonzero(c.reason == REJECTIONS.index("overhang"))
    assert len(over) > 10 and c.counts["overhang"] == len(over)
    R, p = view.T_obj_cam[:3, :3], view.T_obj_cam[:3, 3]
    Tg = _frames(c.centre_cam[over] @ R.T + p, c.axis_cam[over] @ R.T, np.broadcast_to(R[:, 2], (len(over), 3)))
    assert not pad_contact(caster, Tg, c.width[over], gripper, SupportSamplerConfig().quality_params()).ok.any()
    if length < 0.04:
        # Across the 3 cm cylinder (closing axis orthogonal to its axis, world x): every such candidate overhangs.
        across = np.flatnonzero((np.abs(c.axis_cam[:, 0]) > 0.95) & (c.reason == 0))
        assert len(across) == 0


def test_regions_counts_places_a_radius_apart():
    pts = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.031, 0, 0], [0.05, 0, 0], [0.0, 0.0, 0.1]])
    assert _regions(pts, 0.03) == 3  # 0 (with 0.01), 0.031 (with 0.05), and the one 10 cm up
    assert _regions(pts, 0.005) == 5
    assert _regions(np.zeros((0, 3)), 0.03) == 0


class _NearArm:
    """A stand-in for the supportive arm: the hand is always free, only grasps whose centre lies in the near
    third of the cylinder (world y > -0.07 of its 0.2 m) are reached."""

    def hand_clear(self, T_world_grasp: np.ndarray) -> np.ndarray:
        return np.ones(len(T_world_grasp), dtype=bool)

    def hand_free(self, T_world_grasp: np.ndarray) -> np.ndarray:
        return np.ones(len(T_world_grasp), dtype=bool)

    def reachable(self, T_world_grasp: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
        return T_world_grasp[:, 1, 3] > -0.07


def test_reach_test_goes_on_until_reached_grasps_lie_in_several_places(gripper):
    """With reach_regions 3 the test keeps going past reach_wanted until three places 3 cm apart are reached."""
    mesh, T = _lying_cylinder(0.08, 0.20)
    kw = dict(gripper=gripper, table_z=0.0, reach=_NearArm())
    cfg = SupportSamplerConfig(extra_views=0, reach_wanted=1, reach_batch=1, variant_tilts_deg=())
    one = sample_support_grasps(mesh, T, rng=np.random.default_rng(0),
                                config=dataclasses.replace(cfg, reach_regions=1), **kw)
    three = sample_support_grasps(mesh, T, rng=np.random.default_rng(0),
                                  config=dataclasses.replace(cfg, reach_regions=3), **kw)
    assert one.counts["reachable"] >= 1 and three.counts["reach_regions"] >= 3
    assert three.counts["reach_tested"] > one.counts["reach_tested"]
    reached = np.array([g.T_obj_grasp[:3, 3] for g in three.grasps if g.info["reachable"] > 0])
    assert _regions(reached, 0.03) >= 3
    # Reached means the arm's stand-in said so: the centre in the near third (world y > -0.07).
    assert np.all((T[:3, :3] @ reached.T)[1] + T[1, 3] > -0.07)


def test_excluded_grasps_are_neither_tested_nor_selected(gripper):
    """A retry after a failed grasp: no candidate within the radius of it is selected; the others still are."""
    mesh, T = _lying_cylinder(0.08, 0.20)
    kw = dict(gripper=gripper, table_z=0.0, reach=_NearArm(), config=SupportSamplerConfig(extra_views=0))
    first = sample_support_grasps(mesh, T, rng=np.random.default_rng(0), **kw)
    failed = first.grasps[0].T_obj_grasp
    again = sample_support_grasps(mesh, T, rng=np.random.default_rng(0), exclude_obj=failed[None],
                                  exclude_radius=0.025, **kw)
    assert again.counts["excluded"] > 0 and len(again.grasps) >= 10
    d = np.array([np.linalg.norm(g.T_obj_grasp[:3, 3] - failed[:3, 3]) for g in again.grasps])
    assert d.min() >= 0.025
    assert any(g.info["reachable"] > 0 for g in again.grasps)
