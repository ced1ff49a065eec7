"""Watertight building blocks of the procedural generators: lofted rings, swept tubes, unions.

Every generator describes its object as a few closed solids -- a stack of rings (a body lofted along
its axis, a revolved profile, a tube swept along a planar path) -- and unites them with manifold3d.
A ring stack is closed by two fans to cap points, so each block is watertight by construction; the
union keeps it so. Paths of handles, spouts and triggers lie in the object's x-z plane, which makes
their frames simple (binormal = +y) and free of the twist of general sweeps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt
import trimesh

from regrasp.errors import MeshError

__all__ = [
    "superellipse",
    "loft",
    "z_loft",
    "planar_frames",
    "sweep",
    "resample_path",
    "unite",
    "without_slivers",
]

F64 = npt.NDArray[np.float64]

#: Below this volume (m^3) a union is treated as broken (the smallest part of any generator is larger).
_MIN_VOLUME = 1e-9


def superellipse(count: int, exponent: float) -> F64:
    """Return ``count`` points (K, 2) on the unit superellipse |u|^n + |v|^n = 1, counter-clockwise.

    The first point is (1, 0) exactly, so that a generator can place a known vertex (e.g. the front
    centre of a trigger) on the +u side. ``exponent`` 2 is a circle; 4-6 is a rounded box.
    """
    theta = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    c, s = np.cos(theta), np.sin(theta)
    p = 2.0 / exponent
    return np.stack([np.sign(c) * np.abs(c) ** p, np.sign(s) * np.abs(s) ** p], axis=1)


def loft(rings: F64, *, start: F64, end: F64) -> trimesh.Trimesh:
    """Return the closed mesh through ``rings`` (M, K, 3), capped by fans to ``start`` and ``end`` (3,).

    Ring j's points must run in the same rotational sense for every ring. The caps' centre points may
    lie on the first/last ring's plane (a flat end) or anywhere the fan stays simple (the open top of
    a revolved mug profile ends in the inner floor's centre). The result has outward normals.
    """
    m, k, _ = rings.shape
    verts = np.concatenate([rings.reshape(-1, 3), start[None], end[None]], axis=0)
    idx = np.arange(m * k).reshape(m, k)
    nxt = np.roll(idx, -1, axis=1)
    a, b, c, d = idx[:-1], nxt[:-1], nxt[1:], idx[1:]
    side = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)], axis=0
    )
    s_idx, e_idx = m * k, m * k + 1
    cap0 = np.stack([np.full(k, s_idx), nxt[0], idx[0]], -1)
    cap1 = np.stack([np.full(k, e_idx), idx[-1], nxt[-1]], -1)
    faces = np.concatenate([side, cap0, cap1], axis=0)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def resample_path(points: F64, count: int) -> tuple[F64, F64]:
    """Return ``count`` points (count, 3) evenly spaced by arc length along a polyline, and their arc length."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    target = np.linspace(0.0, s[-1], count)
    out = np.stack([np.interp(target, s, points[:, i]) for i in range(3)], axis=1)
    return out, target


def planar_frames(path: F64) -> tuple[F64, F64, F64]:
    """Return tangents, normals and binormals (each (M, 3)) of a path in the x-z plane.

    The binormal is +y for every point; the normal is tangent x binormal, i.e. the tangent turned by
    -90 degrees about +y (a path going down, -z, has its normal toward +x).
    """
    t = np.gradient(path, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b = np.tile([0.0, 1.0, 0.0], (len(path), 1))
    n = np.cross(t, b)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return t, n, b


def sweep(
    path: F64,
    half_n: F64 | float,
    half_b: F64 | float,
    *,
    sections: int = 24,
    exponent: float = 2.0,
) -> trimesh.Trimesh:
    """Return the closed solid swept along a planar path (M, 3) in the x-z plane.

    The cross-section is a superellipse with half-axes ``half_n`` along the path normal and ``half_b``
    along +y (scalars or (M,) per point); its first vertex sits at ``path + half_n * normal``.
    """
    _, n, b = planar_frames(path)
    hn = np.broadcast_to(np.asarray(half_n, dtype=np.float64), (len(path),))
    hb = np.broadcast_to(np.asarray(half_b, dtype=np.float64), (len(path),))
    sec = superellipse(sections, exponent)
    rings = (
        path[:, None, :]
        + (hn[:, None, None] * sec[None, :, 0:1]) * n[:, None, :]
        + (hb[:, None, None] * sec[None, :, 1:2]) * b[:, None, :]
    )
    return loft(rings, start=path[0], end=path[-1])


def z_loft(
    z: Sequence[float] | F64,
    half_x: Callable[[F64], F64] | F64,
    half_y: Callable[[F64], F64] | F64,
    exponent: F64 | float,
    *,
    sections: int,
) -> trimesh.Trimesh:
    """Return a solid lofted along +z through superellipse rings (flat caps at the first and last z)."""
    zz = np.asarray(z, dtype=np.float64)
    ax = half_x(zz) if callable(half_x) else np.asarray(half_x, dtype=np.float64)
    ay = half_y(zz) if callable(half_y) else np.asarray(half_y, dtype=np.float64)
    ex = np.broadcast_to(np.asarray(exponent, dtype=np.float64), zz.shape)
    rings = np.stack(
        [
            np.column_stack([ax[i] * sec[:, 0], ay[i] * sec[:, 1], np.full(len(sec), zz[i])])
            for i, sec in enumerate(superellipse(sections, float(e)) for e in ex)
        ]
    )
    return loft(rings, start=np.array([0.0, 0.0, zz[0]]), end=np.array([0.0, 0.0, zz[-1]]))


def without_slivers(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Return ``mesh`` with vertices closer than 1 um merged and the resulting zero-area faces dropped.

    Boolean unions (and decimation) leave a few needle triangles where surfaces meet at grazing
    angles; their normals are undefined. The cleaned mesh is used only if it is still closed,
    otherwise the mesh as it came (a zero-area face that closes the surface is better than a hole).
    """
    cleaned = mesh.copy()
    cleaned.merge_vertices(digits_vertex=6)
    cleaned.update_faces(cleaned.area_faces > 1e-12)
    cleaned.remove_unreferenced_vertices()
    closed = cleaned.is_watertight and cleaned.is_winding_consistent
    return cleaned if closed and abs(cleaned.volume - mesh.volume) < 1e-3 * mesh.volume else mesh


def unite(parts: Sequence[trimesh.Trimesh], what: str) -> trimesh.Trimesh:
    """Return the watertight union of closed ``parts`` (manifold3d), or raise MeshError naming ``what``."""
    try:
        merged = parts[0] if len(parts) == 1 else trimesh.boolean.union(list(parts), engine="manifold")
    except Exception as exc:  # manifold3d reports malformed input with its own exception types
        raise MeshError(f"union of the parts of {what}", expected="closed input solids", got=repr(exc)) from None
    merged = without_slivers(merged)
    if not merged.is_watertight or merged.volume < _MIN_VOLUME:
        raise MeshError(
            f"union of the parts of {what}",
            expected="a watertight solid with positive volume",
            got=f"watertight={merged.is_watertight}, volume={merged.volume:.3g} m^3",
        )
    return merged
