"""User categories: a folder of meshes plus one annotation of the canonical model's functional grasp.

Layout::

    my_bottles/
      category.json      # the description below
      bottle_a.obj       # any of OBJ, STL, PLY, OFF, GLB, GLTF; metres, aligned to the object frame
      bottle_b.stl
      ...

``category.json``::

    {
      "format_version": 1,
      "name": "my_bottles",
      "canonical": {                      # the objects JSON format's grasp fields (see annotation.py)
        "mesh": "bottle_a.obj",
        "T_obj_functional": [[...], [...], [...], [0, 0, 0, 1]],
        "functional_point": [x, y, z],
        "trigger": null                   # or the hinged part, as in an instance file
      },
      "training": ["bottle_a.obj", "bottle_b.stl"]   # optional; default: every mesh file in the folder
    }

As in the paper, only the canonical model carries a grasp; the other training meshes are shapes.
Their ``T_obj_functional`` and ``functional_point`` are NaN (``has_functional_grasp`` is False), so
using them by mistake fails loudly at the next checked entry instead of giving a plausible wrong grasp.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from regrasp.errors import AnnotationError
from regrasp.objects.annotation import CATEGORY_FILE, check_grasp_near_object, check_size, parse_annotation
from regrasp.objects.category import Category
from regrasp.objects.instance import HingedPart, ObjectInstance
from regrasp.objects.meshio import MESH_SUFFIXES, load_mesh

__all__ = ["load_user_category", "has_functional_grasp"]


def has_functional_grasp(instance: ObjectInstance) -> bool:
    """Return whether ``instance`` carries a functional-grasp annotation (user training meshes do not)."""
    return bool(np.all(np.isfinite(instance.T_obj_functional)))


def load_user_category(folder: str | Path) -> Category:
    """Return the category described by ``folder/category.json`` with all its meshes loaded and cleaned.

    Raises:
        AnnotationError: missing or malformed ``category.json``, or a training entry that is not a mesh file.
        MeshError: a mesh is unreadable, not watertight after the small-hole repair, or implausibly sized.
    """
    folder = Path(folder)
    path = folder / CATEGORY_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AnnotationError(f"category file {path}", expected="a readable JSON file", got=str(exc)) from None
    if not isinstance(data, dict):
        raise AnnotationError(f"category file {path}", expected="a JSON object", got=type(data).__name__)
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise AnnotationError(f"category file {path}: field 'name'", expected="a non-empty string", got=repr(name))
    canonical_data = data.get("canonical")
    if not isinstance(canonical_data, dict):
        raise AnnotationError(f"category file {path}: field 'canonical'", expected="an object",
                              got=repr(canonical_data)[:60])
    ann = parse_annotation(
        {"format_version": data.get("format_version"), "category": name, **canonical_data},
        source=f"category file {path}: canonical",
    )
    listed = data.get("training")
    if listed is None:
        files = sorted(p.name for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)
    elif isinstance(listed, list) and all(isinstance(f, str) and f for f in listed):
        files = list(listed)
    else:
        raise AnnotationError(f"category file {path}: field 'training'", expected="a list of mesh file names",
                              got=repr(listed)[:60])
    if ann.mesh not in files:
        files.insert(0, ann.mesh)
    files.sort(key=lambda f: f != ann.mesh)  # the canonical first, the rest in the given order
    nan_pose, nan_point = np.full((4, 4), np.nan), np.full(3, np.nan)
    training: list[ObjectInstance] = []
    for file in files:
        if Path(file).is_absolute() or ".." in Path(file).parts or Path(file).suffix.lower() not in MESH_SUFFIXES:
            raise AnnotationError(f"category file {path}: training entry {file!r}",
                                  expected="a mesh file name inside the folder (" + ", ".join(MESH_SUFFIXES) + ")")
        mesh = load_mesh(folder / file)
        check_size(folder / file, float(np.max(mesh.extents)))
        stem = f"{name}_{Path(file).stem}"
        if file == ann.mesh:
            trigger = None
            if ann.trigger is not None:
                trigger = HingedPart(load_mesh(folder / ann.trigger.mesh), ann.trigger.hinge_point,
                                     ann.trigger.hinge_axis, ann.trigger.range_rad)
            check_grasp_near_object(f"category file {path}: canonical", mesh, ann.T_obj_functional,
                                    ann.functional_point)
            training.append(ObjectInstance(stem, name, mesh, ann.T_obj_functional, ann.functional_point, trigger))
        else:
            training.append(ObjectInstance(stem, name, mesh, nan_pose.copy(), nan_point.copy()))
    return Category(name=name, canonical=training[0], training=training, generator=None)
