"""Mesh preparation for registration (paper, Sec. V-A): even out the point density, then reduce it.

The non-rigid registration moves mesh vertices only, so their density decides how much detail a
registration can express: large faces are first split until no edge is longer than ``max_edge``
(linear subdivision, trimesh's ``subdivide_to_size``), and the resulting, too many vertices are then
reduced by quadric-error decimation (trimesh -> fast-simplification) to about ``target_vertices``.
Quadric decimation keeps the vertices where the surface bends, which is where the clustering filter
of the paper keeps them too.
"""

from __future__ import annotations

import numpy as np
import trimesh

from regrasp.errors import ConfigError, MeshError
from regrasp.objects.shapes import without_slivers

__all__ = ["prepare_mesh"]

#: Decimation passes at most (each pass of fast-simplification stops early on detailed meshes).
_PASSES = 6
#: fast-simplification aggressiveness: higher values reach the target faster but shrink thin parts.
_AGGRESSION = 2
#: Largest relative volume change a decimation pass may cause.
_VOLUME_TOL = 0.05


def prepare_mesh(mesh: trimesh.Trimesh, *, max_edge: float = 0.01, target_vertices: int = 800) -> trimesh.Trimesh:
    """Return a watertight copy of ``mesh`` with edges <= ``max_edge`` (m) before decimation and about
    ``target_vertices`` vertices after it (fewer only if the input had fewer).

    The topology is kept: the result is watertight, has the input's Euler number and its volume within
    5 %. Decimation runs in gentle passes; a pass that would break this is discarded, so detailed
    meshes may keep somewhat more than ``target_vertices``.

    Raises:
        ConfigError: ``max_edge`` <= 0 or ``target_vertices`` < 50.
        MeshError: the input is not watertight, or not even the first decimation pass kept it so.
    """
    if not (np.isfinite(max_edge) and max_edge > 0):
        raise ConfigError("max_edge", expected="a positive length in metres", got=repr(max_edge))
    if isinstance(target_vertices, bool) or int(target_vertices) != target_vertices or target_vertices < 50:
        raise ConfigError("target_vertices", expected="an integer >= 50", got=repr(target_vertices))
    if not mesh.is_watertight:
        raise MeshError("mesh to prepare", expected="a watertight mesh", got="an open surface")
    euler = mesh.euler_number
    vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=max_edge, max_iter=12)
    dense = trimesh.Trimesh(vertices, faces, process=True)
    if len(dense.vertices) <= target_vertices:
        return dense
    # A closed triangle mesh has about twice as many faces as vertices (F = 2V - chi). Gentle passes
    # (low aggression) keep the volume; a pass that breaks the surface is discarded.
    face_count = int(2 * target_vertices - euler)
    best: trimesh.Trimesh | None = None
    current = dense
    for _ in range(_PASSES):
        reduced = current.simplify_quadric_decimation(face_count=face_count, aggression=_AGGRESSION)
        reduced.merge_vertices()
        reduced = without_slivers(reduced)
        sane = (
            reduced.is_watertight and reduced.is_winding_consistent and reduced.euler_number == euler
            and abs(abs(reduced.volume) / dense.volume - 1.0) <= _VOLUME_TOL
        )
        if not sane:
            break
        if reduced.volume < 0:
            reduced.invert()
        progress = 1.0 - len(reduced.vertices) / len(current.vertices)
        best = current = reduced
        if len(reduced.vertices) <= 1.1 * target_vertices or progress < 0.03:
            break
    if best is None:
        raise MeshError(
            "decimated mesh", expected=f"a watertight mesh with Euler number {euler} and the input's volume",
            got="a broken surface", hint="raise target_vertices or lower max_edge",
        )
    return best
