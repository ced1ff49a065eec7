"""The held object's sphere cover (regrasp.planning.feasibility.object_spheres): it contains the surface, hugs it
within the margin and leaves openings such as a handle's free."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from regrasp.errors import MeshError
from regrasp.objects import get_category
from regrasp.planning.feasibility import ObjectSpheres, object_spheres


def _gap(points: np.ndarray, spheres: ObjectSpheres) -> np.ndarray:
    """(N,) distance of points (N, 3) to the union of the spheres (<= 0: inside one)."""
    return (np.linalg.norm(points[:, None] - spheres.centers[None], axis=2) - spheres.radii[None]).min(axis=1)


def _outer_surface(spheres: ObjectSpheres, per_sphere: int = 100) -> np.ndarray:
    """Points on the spheres that lie inside no other sphere: the cover's outer surface."""
    d = np.random.default_rng(0).normal(size=(per_sphere, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = (spheres.centers[:, None] + spheres.radii[:, None, None] * d[None]).reshape(-1, 3)
    return pts[_gap(pts, ObjectSpheres(spheres.centers, spheres.radii - 1e-9)) >= 0.0]


@pytest.mark.parametrize("category", ["spray_bottle", "watering_can", "mug"])
def test_the_cover_contains_the_surface_and_reaches_at_most_about_the_margin_beyond_it(category):
    mesh = get_category(category).generate(3).mesh
    spheres = object_spheres(mesh, margin=0.01, max_spheres=10_000)  # no cap: the margin's balls throughout
    fresh, _ = trimesh.sample.sample_surface(mesh, 4000, seed=11)  # not the cover's own samples
    gap = _gap(fresh, spheres)
    assert np.mean(gap <= 0.0) >= 0.98, np.mean(gap <= 0.0)
    assert gap.max() <= 0.004, gap.max()  # between the cover's samples: a few millimetres at most
    outer = _outer_surface(spheres)
    _, dist, _ = trimesh.proximity.closest_point(mesh, outer[:: max(1, len(outer) // 2000)])
    assert np.percentile(dist, 95) <= 0.012, np.percentile(dist, 95)  # the margin, and little more
    assert dist.max() <= 0.025, dist.max()  # a ball the samples let slip out between them, at worst


def test_a_ring_keeps_its_opening_free_where_a_hull_cover_would_close_it():
    ring = trimesh.creation.torus(major_radius=0.05, minor_radius=0.01)
    spheres = object_spheres(ring, margin=0.01)
    assert _gap(np.zeros((1, 3)), spheres)[0] >= 0.025  # the centre lies 4 cm from the ring: the margin off it
    on_ring, _ = trimesh.sample.sample_surface(ring, 2000, seed=3)
    assert np.all(_gap(on_ring, spheres) <= 0.003)
    assert np.all(spheres.radii <= 0.01 + 0.01 + 1e-9)  # inscribed balls of a 1 cm tube, grown by the margin


def test_a_mesh_without_area_is_a_mesh_error():
    flat = trimesh.Trimesh(vertices=np.zeros((4, 3)), faces=[[0, 1, 2], [0, 2, 3]], process=False)
    with pytest.raises(MeshError, match="area"):
        object_spheres(flat)


def test_faces_whose_normals_point_into_the_solid_get_no_ball_outside_it():
    """A warped mesh may fold, its normals there pointing inward: the inward ray then leaves through no face, and
    the ball stays the margin's around the surface instead of growing into free space (40 cm on a registered can)."""
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    top = np.flatnonzero(box.face_normals[:, 2] > 0.5)
    faces = box.faces.copy()
    faces[top] = faces[top][:, ::-1]  # the top's two triangles now face into the box
    folded = trimesh.Trimesh(box.vertices, faces, process=False)
    assert folded.is_watertight and np.all(folded.face_normals[top, 2] < -0.5)
    spheres = object_spheres(folded, margin=0.01)
    reach = np.abs(spheres.centers).max(axis=1) + spheres.radii  # how far each ball reaches from the centre, per axis
    assert np.all(reach <= 0.05 + 0.01 + 0.002), reach.max()  # within the margin of the box (and the samples' slack)
    fresh, _ = trimesh.sample.sample_surface(box, 2000, seed=4)
    assert np.mean(_gap(fresh, spheres) <= 0.0) >= 0.98


def test_a_thin_walled_mug_is_covered_by_at_most_max_spheres_larger_balls():
    """A mug's 3-4 mm wall takes some 200 balls of the margin's size: with ``max_spheres``, fewer, larger ones."""
    mesh = get_category("mug").generate(13).mesh
    fine = object_spheres(mesh, margin=0.01, max_spheres=10_000)
    capped = object_spheres(mesh, margin=0.01, max_spheres=40)
    assert len(fine.radii) > 100 and len(capped.radii) <= 40
    fresh, _ = trimesh.sample.sample_surface(mesh, 4000, seed=12)
    assert np.mean(_gap(fresh, capped) <= 0.0) >= 0.98
    assert capped.radii.min() > 0.01  # the balls grew past the margin ...
    outer = _outer_surface(capped)
    _, dist, _ = trimesh.proximity.closest_point(mesh, outer[:: max(1, len(outer) // 1500)])
    assert dist.max() <= 8 * 0.01 + 0.005  # ... and reach no farther than 8 margins
