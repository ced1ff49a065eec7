"""Mesh files: cleaned on load, small holes closed, open or unreadable meshes refused with MeshError."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from regrasp.errors import MeshError
from regrasp.objects import clean_mesh, load_mesh, save_mesh


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".glb"])
def test_round_trip_of_a_box(tmp_path, suffix):
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    path = save_mesh(box, tmp_path / f"box{suffix}")
    loaded = load_mesh(path)
    assert loaded.is_watertight
    assert loaded.volume == pytest.approx(0.006, rel=1e-6)
    assert len(loaded.vertices) == 8  # STL's per-face vertices merged


def test_inverted_mesh_gets_outward_normals():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    box.invert()
    assert box.volume < 0
    assert clean_mesh(box).volume == pytest.approx(1e-3)


def test_small_hole_is_closed_with_the_right_volume():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    opened = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)  # a triangular hole
    assert not opened.is_watertight
    fixed = clean_mesh(opened)
    assert fixed.is_watertight and fixed.volume == pytest.approx(1e-3)


def test_large_hole_is_refused():
    cyl = trimesh.creation.cylinder(radius=0.05, height=0.1, sections=40)
    top = cyl.face_normals[:, 2] > 0.99
    opened = trimesh.Trimesh(cyl.vertices, cyl.faces[~top], process=False)
    with pytest.raises(MeshError, match="watertight"):
        clean_mesh(opened)


def test_broken_files_raise_mesh_error(tmp_path):
    garbage = tmp_path / "junk.stl"
    garbage.write_bytes(b"\x00\x01 not a mesh" * 3)
    text = tmp_path / "junk.obj"
    text.write_text("this is no obj\nv 1 2\nf 1 2 9\n")
    for path in (garbage, text, tmp_path / "missing.obj", tmp_path / "mesh.xyz"):
        if path.suffix == ".xyz":
            path.write_text("1 2 3\n")
        with pytest.raises(MeshError):
            load_mesh(path)


def test_non_finite_vertices_are_refused():
    box = trimesh.creation.box()
    vertices = box.vertices.copy()
    vertices[0, 0] = np.nan
    with pytest.raises(MeshError, match="finite"):
        clean_mesh(trimesh.Trimesh(vertices, box.faces, process=False))
