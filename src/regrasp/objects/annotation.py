"""The objects JSON format: one annotation file per instance, beside its mesh files.

Written by ``regrasp objects generate`` and read by every command that takes ``--instances DIR``,
for generated and for user-made meshes alike. ``<id>.json``::

    {
      "format_version": 1,
      "id": "spray_bottle_000042",          # optional; defaults to the file stem
      "category": "spray_bottle",
      "units": "m",                          # optional; only "m" is accepted
      "mesh": "spray_bottle_000042.obj",     # relative to the JSON file's folder
      "T_obj_functional": [[...4 numbers...], x4],  # rigid 4x4, grasp frame in the object frame
      "functional_point": [x, y, z],         # trigger contact point / handle grasp centre
      "trigger": {                           # optional or null: a hinged part
        "mesh": "spray_bottle_000042_trigger.obj",
        "hinge_point": [x, y, z],
        "hinge_axis": [x, y, z],             # unit vector; positive angles pull the trigger
        "range_rad": [lo, hi]
      },
      "seed": 42,                            # optional: int or null
      "params": {"scale": 1.1, ...}          # optional: generator parameters (numbers, strings)
    }

The object frame: origin at the centre of the base, +z up, +x toward the functional front (see
:mod:`regrasp.objects.instance`). Mesh paths must be relative and stay inside the folder.
:func:`parse_annotation` validates every field and raises :class:`~regrasp.errors.AnnotationError`
-- and nothing else -- on malformed content.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from regrasp.errors import AnnotationError, MeshError, RegraspError
from regrasp.objects.instance import HingedPart, ObjectInstance
from regrasp.objects.meshio import atomic_path, load_mesh, mesh_bytes

__all__ = [
    "FORMAT_VERSION",
    "CATEGORY_FILE",
    "Annotation",
    "TriggerAnnotation",
    "parse_annotation",
    "annotation_to_json",
    "instance_to_json",
    "save_instance",
    "load_instance",
    "load_instances",
    "check_size",
    "check_grasp_near_object",
]

FORMAT_VERSION = 1
#: File name of a user category's description; never read as an instance.
CATEGORY_FILE = "category.json"
#: Tolerance on the rotation part of T_obj_functional (orthonormality, det = 1) and on unit axes.
ROTATION_TOL = 1e-6
#: Plausible object sizes (largest bounding-box extent, m); outside them the units are likely wrong.
SIZE_RANGE_M = (0.01, 3.0)
_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class TriggerAnnotation:
    """The ``trigger`` entry: mesh file and hinge (object frame)."""

    mesh: str
    hinge_point: np.ndarray
    hinge_axis: np.ndarray
    range_rad: tuple[float, float]


@dataclass(frozen=True)
class Annotation:
    """A parsed, validated annotation file (meshes not loaded yet; paths as written, relative)."""

    category: str
    mesh: str
    T_obj_functional: np.ndarray
    functional_point: np.ndarray
    id: str | None = None
    trigger: TriggerAnnotation | None = None
    seed: int | None = None
    params: dict[str, Any] = field(default_factory=dict)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _vector(data: Mapping[str, Any], key: str, n: int, source: str) -> np.ndarray:
    value = data.get(key)
    if not isinstance(value, list) or len(value) != n or not all(_is_number(v) for v in value):
        raise AnnotationError(f"{source}: field {key!r}", expected=f"a list of {n} finite numbers", got=_brief(value))
    return np.array(value, dtype=np.float64)


def _string(data: Mapping[str, Any], key: str, source: str) -> str:
    value = data.get(key)
    if not isinstance(value, str) or not value.strip():
        raise AnnotationError(f"{source}: field {key!r}", expected="a non-empty string", got=_brief(value))
    return value


def _relative_path(data: Mapping[str, Any], key: str, source: str) -> str:
    value = _string(data, key, source)
    pure = PurePosixPath(value.replace("\\", "/"))
    if pure.is_absolute() or ".." in pure.parts or re.match(r"^[A-Za-z]:", value):
        raise AnnotationError(f"{source}: field {key!r}", expected="a relative path inside the folder",
                              got=repr(value))
    return value


def _brief(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _pose(data: Mapping[str, Any], source: str) -> np.ndarray:
    value = data.get("T_obj_functional")
    if (
        not isinstance(value, list) or len(value) != 4
        or not all(isinstance(r, list) and len(r) == 4 and all(_is_number(v) for v in r) for r in value)
    ):
        raise AnnotationError(f"{source}: field 'T_obj_functional'", expected="a 4x4 list of finite numbers",
                              got=_brief(value))
    T = np.array(value, dtype=np.float64)
    R = T[:3, :3]
    if (
        not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=ROTATION_TOL)
        or not np.allclose(R.T @ R, np.eye(3), atol=ROTATION_TOL)
        or not np.linalg.det(R) > 0
    ):
        raise AnnotationError(f"{source}: field 'T_obj_functional'",
                              expected="a rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)",
                              got=_brief(value))
    return T


def _trigger(value: Any, source: str) -> TriggerAnnotation | None:
    if value is None:
        return None
    where = f"{source}: trigger"
    if not isinstance(value, dict):
        raise AnnotationError(where, expected="an object or null", got=_brief(value))
    axis = _vector(value, "hinge_axis", 3, where)
    norm = float(np.linalg.norm(axis))
    if abs(norm - 1.0) > 1e-3:
        raise AnnotationError(f"{where}: field 'hinge_axis'", expected="a unit vector", got=f"norm {norm:.6g}")
    rng = _vector(value, "range_rad", 2, where)
    if not rng[0] < rng[1]:
        raise AnnotationError(f"{where}: field 'range_rad'", expected="[lo, hi] with lo < hi",
                              got=_brief(value["range_rad"]))
    return TriggerAnnotation(
        mesh=_relative_path(value, "mesh", where), hinge_point=_vector(value, "hinge_point", 3, where),
        hinge_axis=axis / norm, range_rad=(float(rng[0]), float(rng[1])),
    )


def parse_annotation(data: Any, *, source: str = "annotation") -> Annotation:
    """Return the validated :class:`Annotation` of decoded JSON ``data``.

    Raises:
        AnnotationError: anything malformed (wrong types, missing fields, non-rigid pose, unknown
            format version, unsafe mesh paths); the message names ``source`` and the field.
    """
    if not isinstance(data, dict):
        raise AnnotationError(source, expected="a JSON object", got=type(data).__name__)
    version = data.get("format_version")
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise AnnotationError(f"{source}: field 'format_version'", expected=str(FORMAT_VERSION), got=_brief(version))
    units = data.get("units", "m")
    if units != "m":
        raise AnnotationError(f"{source}: field 'units'", expected="'m' (metres)", got=_brief(units))
    ident = data.get("id")
    if ident is not None and (not isinstance(ident, str) or not _ID_PATTERN.match(ident)):
        raise AnnotationError(f"{source}: field 'id'", expected="letters, digits, '_', '.', '-'", got=_brief(ident))
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise AnnotationError(f"{source}: field 'seed'", expected="an integer or null", got=_brief(seed))
    params = data.get("params", {})
    if not isinstance(params, dict) or not all(
        isinstance(k, str) and (isinstance(v, str | bool) or v is None or _is_number(v)) for k, v in params.items()
    ):
        raise AnnotationError(f"{source}: field 'params'",
                              expected="an object of numbers, strings, booleans or nulls", got=_brief(params))
    return Annotation(
        category=_string(data, "category", source),
        mesh=_relative_path(data, "mesh", source),
        T_obj_functional=_pose(data, source),
        functional_point=_vector(data, "functional_point", 3, source),
        id=ident,
        trigger=_trigger(data.get("trigger"), source),
        seed=seed,
        params=dict(params),
    )


def annotation_to_json(annotation: Annotation) -> dict[str, Any]:
    """Return the JSON-ready dict of ``annotation`` (the inverse of :func:`parse_annotation`)."""
    out: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "id": annotation.id,
        "category": annotation.category,
        "units": "m",
        "mesh": annotation.mesh,
        "T_obj_functional": annotation.T_obj_functional.tolist(),
        "functional_point": annotation.functional_point.tolist(),
        "trigger": None,
        "seed": annotation.seed,
        "params": annotation.params,
    }
    if annotation.id is None:
        del out["id"]
    if annotation.trigger is not None:
        t = annotation.trigger
        out["trigger"] = {
            "mesh": t.mesh, "hinge_point": t.hinge_point.tolist(), "hinge_axis": t.hinge_axis.tolist(),
            "range_rad": list(t.range_rad),
        }
    return out


def dumps(data: dict[str, Any]) -> str:
    """Return ``data`` as indented JSON with every innermost list of numbers on one line."""
    text = json.dumps(data, indent=2)
    def one_line(match: re.Match[str]) -> str:
        return "[" + ", ".join(item.strip() for item in match.group(1).split(",")) + "]"

    return re.sub(r"\[\s+([^\[\]{}\"]*?)\s+\]", one_line, text)


def _file_names(instance: ObjectInstance) -> tuple[str, str | None]:
    if not _ID_PATTERN.match(instance.id):
        raise AnnotationError(f"instance id {instance.id!r}", expected="letters, digits, '_', '.', '-'")
    return f"{instance.id}.obj", (f"{instance.id}_trigger.obj" if instance.trigger is not None else None)


def instance_to_json(instance: ObjectInstance) -> dict[str, Any]:
    """Return the annotation dict of ``instance`` as :func:`save_instance` writes it."""
    mesh_name, trigger_name = _file_names(instance)
    trigger = None
    if instance.trigger is not None and trigger_name is not None:
        t = instance.trigger
        trigger = TriggerAnnotation(trigger_name, np.asarray(t.hinge_point, dtype=np.float64),
                                    np.asarray(t.hinge_axis, dtype=np.float64), t.range_rad)
    return annotation_to_json(Annotation(
        category=instance.category, mesh=mesh_name, T_obj_functional=np.asarray(instance.T_obj_functional),
        functional_point=np.asarray(instance.functional_point), id=instance.id, trigger=trigger,
        seed=instance.seed,
        params={k: (float(v) if isinstance(v, np.floating) else v) for k, v in instance.params.items()},
    ))


def save_instance(
    instance: ObjectInstance, directory: str | Path, *, extra_files: Mapping[str, bytes] | None = None
) -> Path:
    """Write ``<id>.obj``, ``<id>_trigger.obj`` (if any), ``<id>.json`` and ``extra_files`` into ``directory``.

    All files are written to temporaries first and renamed only when every one is complete, the JSON
    last, so a failure leaves no partial instance behind. Returns the JSON file's path.
    """
    directory = Path(directory)
    mesh_name, trigger_name = _file_names(instance)
    text = dumps(instance_to_json(instance))
    with contextlib.ExitStack() as stack:
        json_tmp = stack.enter_context(atomic_path(directory / f"{instance.id}.json"))
        stack.enter_context(atomic_path(directory / mesh_name)).write_bytes(mesh_bytes(instance.mesh, "obj"))
        if instance.trigger is not None and trigger_name is not None:
            trigger_tmp = stack.enter_context(atomic_path(directory / trigger_name))
            trigger_tmp.write_bytes(mesh_bytes(instance.trigger.mesh, "obj"))
        for name, data in (extra_files or {}).items():
            stack.enter_context(atomic_path(directory / name)).write_bytes(data)
        json_tmp.write_text(text)
    return directory / f"{instance.id}.json"


def check_size(mesh_path: Path, extent: float) -> None:
    lo, hi = SIZE_RANGE_M
    if not lo <= extent <= hi:
        raise MeshError(f"mesh file {mesh_path}", expected=f"an object between {lo} and {hi} m in size",
                        got=f"{extent:.4g} m", hint="meshes must be in metres (millimetre files are 1000x too large)")


def check_grasp_near_object(source: str, mesh: Any, T_obj_functional: np.ndarray, point: np.ndarray) -> None:
    """Raise AnnotationError if the grasp origin or functional point lies far outside the object's box.

    "Far" is 20 % of the object's size plus 2 cm: a grasp annotated in the wrong units or frame.
    """
    lo, hi = np.asarray(mesh.bounds[0]), np.asarray(mesh.bounds[1])
    margin = 0.2 * float(np.max(hi - lo)) + 0.02
    for name, p in (("functional_point", point), ("T_obj_functional origin", T_obj_functional[:3, 3])):
        if np.any(p < lo - margin) or np.any(p > hi + margin):
            raise AnnotationError(f"{source}: {name}", expected="a point on or near the object (object frame, metres)",
                                  got=f"{np.round(p, 4).tolist()} for an object spanning {np.round(lo, 3).tolist()}"
                                  f" to {np.round(hi, 3).tolist()}")


def load_instance(path: str | Path) -> ObjectInstance:
    """Return the instance described by annotation file ``path`` with its meshes loaded and checked.

    Raises:
        AnnotationError: unreadable file, invalid JSON, malformed fields, or a grasp far from the object.
        MeshError: a mesh file is missing, unreadable, not watertight or implausibly sized.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AnnotationError(f"annotation file {path}", expected="a readable UTF-8 file", got=str(exc)) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise AnnotationError(f"annotation file {path}", expected="valid JSON", got=str(exc)) from None
    ann = parse_annotation(data, source=f"annotation file {path}")
    mesh_path = path.parent / ann.mesh
    mesh = load_mesh(mesh_path)
    check_size(mesh_path, float(np.max(mesh.extents)))
    trigger = None
    if ann.trigger is not None:
        trigger = HingedPart(mesh=load_mesh(path.parent / ann.trigger.mesh), hinge_point=ann.trigger.hinge_point,
                             hinge_axis=ann.trigger.hinge_axis, range_rad=ann.trigger.range_rad)
    check_grasp_near_object(f"annotation file {path}", mesh, ann.T_obj_functional, ann.functional_point)
    return ObjectInstance(
        id=ann.id or path.stem, category=ann.category, mesh=mesh, T_obj_functional=ann.T_obj_functional,
        functional_point=ann.functional_point, trigger=trigger, params=ann.params, seed=ann.seed,
    )


def load_instances(directory: str | Path) -> list[ObjectInstance]:
    """Return every instance annotated in ``directory`` (``*.json`` except ``category.json``), by file name.

    Raises:
        AnnotationError: no annotation files, or (like MeshError) the first broken entry; the message
            counts and names all broken ones, so one run finds every problem.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise AnnotationError(f"instances folder {directory}", expected="an existing folder", got="no such folder")
    files = sorted(p for p in directory.glob("*.json") if p.name != CATEGORY_FILE)
    if not files:
        raise AnnotationError(f"instances folder {directory}", expected="at least one <id>.json annotation file",
                              got="none", hint="make some with `regrasp objects generate`")
    instances: list[ObjectInstance] = []
    broken: list[tuple[Path, RegraspError]] = []
    for file in files:
        try:
            instances.append(load_instance(file))
        except (AnnotationError, MeshError) as exc:
            broken.append((file, exc))
    if broken:
        first = broken[0][1]
        names = ", ".join(p.name for p, _ in broken)
        raise type(first)(
            f"{len(broken)} of {len(files)} instance files in {directory} are broken ({names}); first: {first.what}",
            expected=first.expected, got=first.got, hint=first.hint,
        )
    ids = [inst.id for inst in instances]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise AnnotationError(f"instances folder {directory}", expected="unique instance ids", got=f"duplicates {dup}")
    return instances
