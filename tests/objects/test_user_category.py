"""User categories: a folder of meshes plus the canonical model's grasp annotation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from regrasp.errors import AnnotationError, MeshError
from regrasp.objects import generate_instance, has_functional_grasp, load_user_category, save_mesh


@pytest.fixture()
def folder(tmp_path):
    mug = generate_instance("mug", 11)
    save_mesh(mug.mesh, tmp_path / "a_mug.obj")
    other = generate_instance("mug", 12).mesh
    # An STL with a small hole (one triangle missing): repaired on load.
    save_mesh(trimesh.Trimesh(other.vertices, other.faces[1:], process=False), tmp_path / "b_mug.stl")
    (tmp_path / "category.json").write_text(json.dumps({
        "format_version": 1,
        "name": "my_mugs",
        "canonical": {"mesh": "a_mug.obj", "T_obj_functional": mug.T_obj_functional.tolist(),
                      "functional_point": mug.functional_point.tolist()},
    }))
    return tmp_path, mug


def test_load_user_category(folder):
    path, mug = folder
    cat = load_user_category(path)
    assert cat.name == "my_mugs" and len(cat.training) == 2
    assert cat.training[0] is cat.canonical and has_functional_grasp(cat.canonical)
    np.testing.assert_array_equal(cat.canonical.T_obj_functional, mug.T_obj_functional)
    assert cat.canonical.mesh.volume == pytest.approx(mug.mesh.volume, rel=1e-6)
    other = cat.training[1]
    assert other.mesh.is_watertight and not has_functional_grasp(other)


def test_broken_user_category(folder):
    path, _ = folder
    desc = json.loads((path / "category.json").read_text())
    desc["canonical"]["functional_point"] = [1, 2]
    (path / "category.json").write_text(json.dumps(desc))
    with pytest.raises(AnnotationError):
        load_user_category(path)
    desc["canonical"]["functional_point"] = [0, 0, 0]
    desc["training"] = ["b_mug.stl", "../escape.obj"]
    (path / "category.json").write_text(json.dumps(desc))
    with pytest.raises(AnnotationError):
        load_user_category(path)
    desc["training"] = ["b_mug.stl"]
    (path / "category.json").write_text(json.dumps(desc))
    (path / "b_mug.stl").write_bytes(b"broken")
    with pytest.raises(MeshError):
        load_user_category(path)
    with pytest.raises(AnnotationError):
        load_user_category(path / "missing")
