"""Paper V-A mesh preparation: even density, few hundred to ~1000 vertices, same closed shape."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from regrasp.errors import ConfigError, MeshError
from regrasp.objects import CATEGORY_NAMES, get_category, prepare_mesh


# Training can 5 has a top arch whose union seam once made decimation drop faces (a regression case).
@pytest.mark.parametrize("name, index", [(name, 0) for name in CATEGORY_NAMES] + [("watering_can", 5)])
def test_prepared_mesh_keeps_shape_and_topology(name, index):
    mesh = get_category(name).training[index].mesh
    prepared = prepare_mesh(mesh, max_edge=0.01, target_vertices=800)
    assert prepared.is_watertight and prepared.euler_number == mesh.euler_number
    assert 300 <= len(prepared.vertices) <= 1200
    assert prepared.volume == pytest.approx(mesh.volume, rel=0.05)
    # Every prepared vertex lies on (near) the original surface.
    _, dist, _ = trimesh.proximity.closest_point(mesh, prepared.vertices)
    assert np.percentile(dist, 95) < 0.002


def test_large_faces_are_split_before_decimation():
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))  # 8 vertices, 20 cm edges
    prepared = prepare_mesh(box, max_edge=0.02, target_vertices=5000)
    assert prepared.edges_unique_length.max() <= 0.02 + 1e-9
    assert prepared.volume == pytest.approx(0.008)


def test_bad_arguments():
    box = trimesh.creation.box()
    with pytest.raises(ConfigError):
        prepare_mesh(box, max_edge=0.0, target_vertices=800)
    with pytest.raises(ConfigError):
        prepare_mesh(box, max_edge=0.01, target_vertices=10)
    with pytest.raises(MeshError):
        prepare_mesh(trimesh.Trimesh(box.vertices, box.faces[1:], process=False), max_edge=0.1, target_vertices=100)
