"""Ray casting against one closed mesh: hits, distances, surface normals (Embree, or MuJoCo as reference).

The supportive-grasp sampler needs two kinds of ray queries on the (deformed) object mesh: a pinhole
depth image from a virtual camera (all rays from one point: :meth:`MeshRayCaster.cast_from`) and finger
rays from many origins (finger pads closing on the object, pose-noise samples, inside tests:
:meth:`MeshRayCaster.cast`), some 60 000 of them per sampler call.

Two backends, same answers:

* ``"embree"`` (default): Intel Embree through ``embreex`` (the binding trimesh uses), one call for a
  whole batch of rays with arbitrary origins: 3-10 M rays/s on one core through this wrapper (its
  numpy work per call included), some ten times the MuJoCo loop. Embree works in float32; it
  picks the hit triangle, and the distance is then recomputed in float64 on that triangle's plane (the
  normal is the triangle's float64 face normal), so a distance is exact for the triangle Embree chose,
  not only to float32's ~1e-8 m. Embree runs in its robust mode, made against rays slipping through the
  edge between two neighbouring triangles (not exactly watertight, as no float32 test is: none of
  some 3 000 rays aimed at the edges of the test meshes slipped through, with either backend).
* ``"mujoco"``: MuJoCo's BVH ray queries (``mj_ray`` per ray from Python, ``mj_multiRay`` for one
  origin), 0.3-0.7 M rays/s through the Python loop. Kept as the reference implementation
  (``regrasp bench raycast`` compares the two); MuJoCo stores mesh vertices in float32, so its distances
  and normals differ from the float64 ones by ~1e-7.

Both hit either side of a face (no back-face culling) and return the face's outward normal, so the
first face a ray from inside a closed mesh meets faces away from the origin (the inside test of
:func:`regrasp.planning.handover.approach_variants` relies on it). Where they may differ: a ray whose
origin lies on the surface (within float32 rounding, ~1e-7 m) may or may not report the face it starts
on at distance 0 (both backends do so for some such rays; Embree more often, and always on a flat face
whose plane float32 represents exactly), and a ray that grazes an edge or a silhouette may report the
neighbouring face or a miss. Neither happens for rays that start clear of the surface and cross a face.

The mesh's own frame is the frame of rays and hits.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

import numpy as np
import trimesh

from regrasp.errors import MeshError, ShapeError, UnknownNameError
from regrasp.typing import FloatArray, check_array

__all__ = ["RayHits", "MeshRayCaster", "check_closed_mesh", "BACKENDS", "embree_available"]

# MuJoCo picks its OpenGL backend when first imported; pictures of the grasps render offscreen later.
os.environ.setdefault("MUJOCO_GL", "egl")

#: Ray-casting engines of :class:`MeshRayCaster`: the batched default first, the reference second.
BACKENDS: tuple[str, ...] = ("embree", "mujoco")

# Below this |cos| between a ray and its hit face's normal, the plane distance is ill-conditioned (a ray
# grazing the face): keep Embree's own float32 distance there.
_GRAZING_COS = 1e-9


class RayHits(NamedTuple):
    """Results of N rays.

    Attributes:
        hit: (N,) bool, the ray met the mesh within its cutoff.
        distance: (N,) float64 distance along the (unit) ray direction to the first hit; inf where no hit.
        normal: (N, 3) float64 unit outward normal of the hit face; zero where no hit.
    """

    hit: np.ndarray
    distance: np.ndarray
    normal: np.ndarray


def check_closed_mesh(name: str, mesh: object) -> trimesh.Trimesh:
    """Return ``mesh`` if it is a non-empty, finite, watertight triangle mesh, else raise MeshError."""
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(name, expected="a trimesh.Trimesh", got=type(mesh).__name__)
    if len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise MeshError(name, expected="a mesh with faces",
                        got=f"{len(mesh.vertices)} vertices, {len(mesh.faces)} faces")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(name, expected="finite vertex coordinates", got="NaN or infinite vertices")
    if not mesh.is_watertight:
        raise MeshError(name, expected="a closed (watertight) surface",
                        got=f"{len(mesh.faces)} faces with open boundary edges",
                        hint="repair it with regrasp.objects.clean_mesh")
    return mesh


def embree_available() -> bool:
    """Return whether the ``embreex`` package (the default backend) can be imported."""
    try:
        import embreex.rtcore_scene  # noqa: F401
    except ImportError:
        return False
    return True


def _unit_directions(name: str, directions: FloatArray) -> FloatArray:
    """Return ``directions`` (N, 3) normalised; MeshError for zero-length ones."""
    norm = np.linalg.norm(directions, axis=1)
    if np.any(norm < 1e-12):
        raise MeshError(f"ray {name}", expected="non-zero directions", got="zero-length rays")
    return np.ascontiguousarray(directions / norm[:, None])


class _EmbreeScene:
    """One Embree scene of the mesh, shifted to its bounding-box centre (float32 keeps ~1e-8 m there)."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        self.centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
        # robust: no traversal shortcuts that trade accuracy for speed (rays slipping through shared edges).
        self.scene = rtcore_scene.EmbreeScene(robust=True)
        TriangleMesh(scene=self.scene, vertices=(vertices - self.centre).astype(np.float32),
                     indices=faces.astype(np.int32))
        tri = vertices[faces]
        self.plane_point = tri[:, 0]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normal, axis=1)
        self.face_normal = normal / np.where(length > 0.0, length, 1.0)[:, None]
        self.degenerate = length <= 0.0
        # Build the BVH now (Embree commits lazily on the first query), not inside the first batch.
        self.scene.run(np.zeros((1, 3), dtype=np.float32), np.ones((1, 3), dtype=np.float32))

    def first_hits(self, origins: FloatArray, unit_dirs: FloatArray, cutoff: float) -> RayHits:
        """First hits of rays (N, 3) each with unit directions, up to ``cutoff``."""
        n = len(origins)
        o32 = np.empty((n, 3), dtype=np.float32)
        np.subtract(origins, self.centre, out=o32, casting="same_kind")  # in float64, rounded once to float32
        d32 = np.ascontiguousarray(unit_dirs, dtype=np.float32)
        dists = None
        if np.isfinite(cutoff):
            # Embree's far limit in float32, a little loose: the exact cut happens below in float64.
            dists = np.full(n, cutoff * (1.0 + 1e-5) + 1e-7, dtype=np.float32)
        out: dict[str, Any] = self.scene.run(o32, d32, dists=dists, output=1)
        prim = np.asarray(out["primID"])
        idx = np.flatnonzero(prim >= 0)
        tri = prim[idx]
        normal = self.face_normal[tri]
        o, d = origins[idx], unit_dirs[idx]
        cos = np.einsum("ij,ij->i", d, normal)
        grazing = np.abs(cos) < _GRAZING_COS
        t = np.einsum("ij,ij->i", self.plane_point[tri] - o, normal) / np.where(grazing, 1.0, cos)
        if grazing.any():
            t = np.where(grazing, np.asarray(out["tfar"], dtype=np.float64)[idx], t)
        # A hit within float32 rounding behind the origin is the face the ray starts on: distance 0.
        t = np.maximum(t, 0.0)
        degenerate = self.degenerate[tri]
        if np.any(degenerate):  # a zero-area sliver Embree still hit: its orientation from Embree's normal
            ng = np.asarray(out["Ng"], dtype=np.float64)[idx[degenerate]]
            normal[degenerate] = ng / np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
        keep = t <= cutoff
        dist = np.full(n, np.inf)
        normals = np.zeros((n, 3))
        dist[idx[keep]] = t[keep]
        normals[idx[keep]] = normal[keep]
        return RayHits(hit=np.isfinite(dist), distance=dist, normal=normals)


class _MujocoScene:
    """A one-geom MuJoCo model of the mesh at the identity (the reference backend)."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        import mujoco

        spec = mujoco.MjSpec()
        m = spec.add_mesh()
        m.name = "object"
        m.uservert = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1).tolist()
        m.userface = np.asarray(mesh.faces, dtype=np.int32).reshape(-1).tolist()
        # Shell inertia is defined for any closed surface, also thin-walled ones with tiny volume.
        m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="object", contype=0, conaffinity=0)
        try:
            self.model = spec.compile()
        except Exception as exc:  # MuJoCo raises ValueError with the compiler's message
            raise MeshError("mesh", expected="a mesh MuJoCo can compile", got=str(exc)) from None
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.mujoco = mujoco

    def first_hits(self, origins: FloatArray, unit_dirs: FloatArray, cutoff: float) -> RayHits:
        """First hits of rays from many origins: one ``mj_ray`` per ray (a few microseconds each)."""
        n = len(origins)
        dist = np.full(n, np.inf)
        normals = np.zeros((n, 3))
        gid = np.zeros(1, dtype=np.int32)
        nrm = np.zeros(3)
        mj_ray, m, data = self.mujoco.mj_ray, self.model, self.data
        for i in range(n):
            t = mj_ray(m, data, origins[i], unit_dirs[i], None, 1, -1, gid, nrm)
            if t >= 0.0:
                dist[i] = t
                normals[i] = nrm
        hit = np.isfinite(dist) & (dist <= cutoff)
        dist[~hit] = np.inf
        normals[~hit] = 0.0
        return RayHits(hit=hit, distance=dist, normal=normals)

    def first_hits_from(self, origin: FloatArray, unit_dirs: FloatArray, cutoff: float) -> RayHits:
        """First hits of rays from one origin: one ``mj_multiRay`` call."""
        n = len(unit_dirs)
        gid = np.zeros(n, dtype=np.int32)
        dist = np.zeros(n)
        normals = np.zeros(3 * n)
        self.mujoco.mj_multiRay(self.model, self.data, origin, unit_dirs.reshape(-1), None, 1, -1, gid, dist,
                                normals, n, float(cutoff))
        hit = (gid >= 0) & (dist >= 0.0)
        dist = np.where(hit, dist, np.inf)
        normals_n3 = normals.reshape(n, 3)
        normals_n3[~hit] = 0.0
        return RayHits(hit=hit, distance=dist, normal=normals_n3)


class MeshRayCaster:
    """Casts rays against ``mesh`` (given in its own frame; hits come back in that frame).

    Args:
        mesh: closed triangle mesh, metres.
        backend: ``"embree"`` (batched, the default where ``embreex`` is installed), ``"mujoco"`` (one
            ``mj_ray`` per ray: the reference) or ``"auto"`` (Embree if importable, else MuJoCo).

    Raises:
        MeshError: the mesh is empty, has non-finite vertices or is not watertight (or, with the MuJoCo
            backend, MuJoCo cannot compile it).
        UnknownNameError: ``backend`` is none of the above, or ``"embree"`` without ``embreex``.
    """

    def __init__(self, mesh: trimesh.Trimesh, *, backend: str = "auto") -> None:
        self.mesh = check_closed_mesh("mesh", mesh)
        if backend == "auto":
            backend = "embree" if embree_available() else "mujoco"
        if backend not in BACKENDS:
            raise UnknownNameError("ray-casting backend", expected=f"one of {['auto', *BACKENDS]}", got=repr(backend))
        if backend == "embree" and not embree_available():
            raise UnknownNameError("ray-casting backend", expected="an installed backend", got="embree",
                                   hint="pip install embreex, or pass backend='mujoco'")
        self.backend = backend
        self._engine: _EmbreeScene | _MujocoScene = (
            _EmbreeScene(self.mesh) if backend == "embree" else _MujocoScene(self.mesh))
        bounds = np.asarray(mesh.bounds, dtype=np.float64)
        self.bounds: FloatArray = bounds
        self.extent = float(np.linalg.norm(bounds[1] - bounds[0]))

    def cast(self, origins: object, directions: object, *, cutoff: float = np.inf) -> RayHits:
        """Return the first hits of rays ``origins + t * directions`` (t >= 0), (N, 3) each.

        Directions need not be unit; distances are along the normalised direction. Hits beyond
        ``cutoff`` metres count as misses.

        Raises:
            ShapeError, NonFiniteError: bad arrays.
            MeshError: a zero-length direction.
        """
        o = check_array("origins", origins, ("N", 3))
        d = _unit_directions("directions", check_array("directions", directions, ("N", 3)))
        if len(o) != len(d):
            raise ShapeError("directions", expected=f"({len(o)}, 3) like origins", got=f"{d.shape}")
        return self._engine.first_hits(np.ascontiguousarray(o), d, float(cutoff))

    def cast_from(self, origin: object, directions: object, *, cutoff: float = 100.0) -> RayHits:
        """Return the first hits of rays from the single point ``origin`` (3,) along ``directions`` (N, 3).

        The way a pinhole camera's depth image is made (MuJoCo backend: one ``mj_multiRay`` call).
        """
        o = check_array("origin", origin, (3,))
        d = _unit_directions("directions", check_array("directions", directions, ("N", 3)))
        if isinstance(self._engine, _MujocoScene):
            return self._engine.first_hits_from(o, d, float(cutoff))
        return self._engine.first_hits(np.broadcast_to(o, d.shape), d, float(cutoff))

    @staticmethod
    def hit_points(origins: FloatArray, directions: FloatArray, hits: RayHits) -> FloatArray:
        """Return the (N, 3) hit points (NaN where a ray missed)."""
        d = np.asarray(directions, dtype=np.float64)
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        p = np.asarray(origins, dtype=np.float64) + np.where(hits.hit, hits.distance, np.nan)[:, None] * d
        return p
