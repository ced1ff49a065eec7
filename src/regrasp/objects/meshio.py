"""Reading, cleaning and writing object meshes.

:func:`load_mesh` reads OBJ, STL, PLY, OFF, GLB/GLTF through trimesh and hands back a cleaned,
closed surface: merged duplicate vertices, no degenerate or duplicate faces, consistent winding with
outward normals. A mesh that is not watertight gets one conservative repair -- small holes (up to
``max_hole_edges`` boundary edges each) are closed by fans -- and is refused with a
:class:`~regrasp.errors.MeshError` if it is still open: an open surface has no well-defined volume,
inside or mass, and a silently wrong one would poison every later stage.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import trimesh

from regrasp.errors import MeshError

__all__ = ["MESH_SUFFIXES", "load_mesh", "clean_mesh", "mesh_bytes", "save_mesh", "atomic_path"]

#: File types :func:`load_mesh` accepts (lower-case suffixes).
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
#: Holes with at most this many boundary edges are closed by :func:`clean_mesh`; larger ones are refused.
MAX_HOLE_EDGES = 16
#: Digits written per coordinate in OBJ files (1e-9 m: far below any tolerance of the pipeline).
_OBJ_DIGITS = 9


def load_mesh(path: str | Path, *, max_hole_edges: int = MAX_HOLE_EDGES) -> trimesh.Trimesh:
    """Return the cleaned, watertight mesh stored in ``path`` (a scene's geometries are concatenated).

    Raises:
        MeshError: missing or unreadable file, unknown type, no triangles, or a surface that stays open
            after the small-hole repair (see :func:`clean_mesh`).
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"mesh file {path}", expected="an existing file", got="no such file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"mesh file {path}", expected="one of " + ", ".join(MESH_SUFFIXES), got=repr(path.suffix))
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh's loaders raise anything from ValueError to struct.error
        raise MeshError(f"mesh file {path}", expected="a readable mesh", got=f"{type(exc).__name__}: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"mesh file {path}", expected="a triangle mesh", got="no triangles")
    return clean_mesh(loaded, what=f"mesh file {path}", max_hole_edges=max_hole_edges)


def clean_mesh(mesh: trimesh.Trimesh, *, what: str = "mesh", max_hole_edges: int = MAX_HOLE_EDGES) -> trimesh.Trimesh:
    """Return a cleaned copy of ``mesh``: merged, without degenerate faces, closed, outward normals.

    Raises:
        MeshError: non-finite vertices, no faces left, holes larger than ``max_hole_edges`` edges (or
            ones that do not form simple loops), inconsistent winding, or a non-positive volume.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if not np.all(np.isfinite(vertices)):
        raise MeshError(what, expected="finite vertex coordinates", got="NaN or infinite values")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError(what, expected="face indices within the vertex list", got="out-of-range indices")
    out = trimesh.Trimesh(vertices, faces, process=False)
    out.merge_vertices()
    out.update_faces(out.nondegenerate_faces())
    out.update_faces(out.unique_faces())
    out.remove_unreferenced_vertices()
    if len(out.faces) == 0:
        raise MeshError(what, expected="a triangle mesh", got="no non-degenerate faces")
    trimesh.repair.fix_winding(out)
    if not out.is_watertight:
        _fill_small_holes(out, what=what, max_hole_edges=max_hole_edges)
    if not out.is_watertight:
        raise MeshError(
            what, expected="a closed (watertight) surface",
            got="edges shared by more than two faces or by faces of opposite orientation",
            hint="repair the mesh in a modelling tool",
        )
    if not out.is_winding_consistent:
        raise MeshError(what, expected="consistently oriented faces", got="a non-orientable surface")
    trimesh.repair.fix_inversion(out, multibody=True)
    if not out.volume > 0:
        raise MeshError(what, expected="a positive enclosed volume", got=f"{out.volume:.3g} m^3")
    return out


def _fill_small_holes(mesh: trimesh.Trimesh, *, what: str, max_hole_edges: int) -> None:
    """Close every boundary loop of at most ``max_hole_edges`` edges by a fan, in place, or raise MeshError."""
    edges = mesh.edges  # directed, three per face, in face order
    key = mesh.edges_sorted
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.reshape(-1)] == 1]
    if len(boundary) == 0:
        return
    succ: dict[int, int] = {}
    for u, v in boundary:
        if int(u) in succ:
            raise MeshError(what, expected="a closed surface or one with simple small holes",
                            got="a boundary vertex on two holes (pinched boundary)")
        succ[int(u)] = int(v)
    loops: list[list[int]] = []
    seen: set[int] = set()
    for start in succ:
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        nxt = succ.get(start)
        while nxt is not None and nxt != start:
            if nxt in seen:
                nxt = None
                break
            loop.append(nxt)
            seen.add(nxt)
            nxt = succ.get(nxt)
        if nxt is None:
            raise MeshError(what, expected="a closed surface or one with simple small holes",
                            got="a boundary that does not form closed loops")
        loops.append(loop)
    largest = max(len(loop) for loop in loops)
    if largest > max_hole_edges:
        raise MeshError(
            what, expected=f"a closed (watertight) surface, or holes of at most {max_hole_edges} edges",
            got=f"{len(loops)} hole(s), the largest bounded by {largest} edges",
            hint="close the mesh in a modelling tool; an open surface has no volume",
        )
    new_faces = [[loop[0], loop[i + 1], loop[i]] for loop in loops for i in range(1, len(loop) - 1)]
    mesh.faces = np.concatenate([mesh.faces, np.asarray(new_faces, dtype=np.int64).reshape(-1, 3)], axis=0)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on failure it is removed.

    So a crash or an exception never leaves a half-written file under the final name.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def mesh_bytes(mesh: trimesh.Trimesh, file_type: str) -> bytes:
    """Return ``mesh`` encoded as ``file_type`` ("obj": vertices and faces only, no normals or materials)."""
    file_type = file_type.lower().lstrip(".")
    if file_type == "obj":
        text = trimesh.exchange.obj.export_obj(
            mesh, include_normals=False, include_color=False, include_texture=False, digits=_OBJ_DIGITS,
            header=None,
        )
        return text.encode("utf-8")
    data = mesh.export(file_type=file_type)
    return data.encode("utf-8") if isinstance(data, str) else bytes(data)


def save_mesh(mesh: trimesh.Trimesh, path: str | Path) -> Path:
    """Write ``mesh`` to ``path`` (type from the suffix, see :func:`mesh_bytes`) atomically; returns the path."""
    path = Path(path)
    data = mesh_bytes(mesh, path.suffix)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path
