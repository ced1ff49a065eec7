"""Ray casting against one closed mesh (MuJoCo's BVH ray queries): hits, distances, surface normals.

The supportive-grasp sampler needs two kinds of ray queries on the (deformed) object mesh: a pinhole
depth image from a virtual camera (all rays from one point: :meth:`MeshRayCaster.cast_from`, one
``mj_multiRay`` call) and finger rays from many origins (finger pads closing on the object:
:meth:`MeshRayCaster.cast`). MuJoCo intersects the mesh's triangles (not its convex hull) through its
bounding-volume hierarchy and returns the hit face's normal, so a 160 x 160 image costs ~30 ms and a
finger ray a few microseconds, with no OpenGL context and no compile of a render scene (~0.4 s).

The mesh sits at the identity of a one-geom model: rays and hits are in the mesh's own frame.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np
import trimesh

from regrasp.errors import MeshError
from regrasp.typing import FloatArray, check_array

__all__ = ["RayHits", "MeshRayCaster", "check_closed_mesh"]

# MuJoCo picks its OpenGL backend when first imported; pictures of the grasps render offscreen later.
os.environ.setdefault("MUJOCO_GL", "egl")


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


class MeshRayCaster:
    """Casts rays against ``mesh`` (given in its own frame; hits come back in that frame).

    Args:
        mesh: closed triangle mesh, metres.

    Raises:
        MeshError: the mesh is empty, has non-finite vertices or is not watertight.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        import mujoco

        self.mesh = check_closed_mesh("mesh", mesh)
        spec = mujoco.MjSpec()
        m = spec.add_mesh()
        m.name = "object"
        m.uservert = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1).tolist()
        m.userface = np.asarray(mesh.faces, dtype=np.int32).reshape(-1).tolist()
        # Shell inertia is defined for any closed surface, also thin-walled ones with tiny volume.
        m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="object", contype=0, conaffinity=0)
        try:
            self._model = spec.compile()
        except Exception as exc:  # MuJoCo raises ValueError with the compiler's message
            raise MeshError("mesh", expected="a mesh MuJoCo can compile", got=str(exc)) from None
        self._data = mujoco.MjData(self._model)
        mujoco.mj_forward(self._model, self._data)
        self._mujoco = mujoco
        self._gid = np.zeros(1, dtype=np.int32)
        self._normal = np.zeros(3)
        bounds = np.asarray(mesh.bounds, dtype=np.float64)
        self.bounds: FloatArray = bounds
        self.extent = float(np.linalg.norm(bounds[1] - bounds[0]))

    def cast(self, origins: object, directions: object, *, cutoff: float = np.inf) -> RayHits:
        """Return the first hits of rays ``origins + t * directions`` (t >= 0), (N, 3) each.

        Directions need not be unit; distances are along the normalised direction. Hits beyond
        ``cutoff`` metres count as misses. One MuJoCo call per ray (a few microseconds each).
        """
        o = check_array("origins", origins, ("N", 3))
        d = check_array("directions", directions, ("N", 3))
        n = len(o)
        norm = np.linalg.norm(d, axis=1)
        if np.any(norm < 1e-12):
            raise MeshError("ray directions", expected="non-zero directions", got="zero-length rays")
        d = d / norm[:, None]
        dist = np.full(n, np.inf)
        normals = np.zeros((n, 3))
        mj_ray, m, data, gid, nrm = self._mujoco.mj_ray, self._model, self._data, self._gid, self._normal
        for i in range(n):
            t = mj_ray(m, data, o[i], d[i], None, 1, -1, gid, nrm)
            if t >= 0.0:
                dist[i] = t
                normals[i] = nrm
        hit = np.isfinite(dist) & (dist <= cutoff)
        dist[~hit] = np.inf
        normals[~hit] = 0.0
        return RayHits(hit=hit, distance=dist, normal=normals)

    def cast_from(self, origin: object, directions: object, *, cutoff: float = 100.0) -> RayHits:
        """Return the first hits of rays from the single point ``origin`` (3,) along ``directions`` (N, 3).

        One ``mj_multiRay`` call: the way a pinhole camera's depth image is made.
        """
        o = check_array("origin", origin, (3,))
        d = check_array("directions", directions, ("N", 3))
        norm = np.linalg.norm(d, axis=1)
        if np.any(norm < 1e-12):
            raise MeshError("ray directions", expected="non-zero directions", got="zero-length rays")
        d = np.ascontiguousarray(d / norm[:, None])
        n = len(d)
        gid = np.zeros(n, dtype=np.int32)
        dist = np.zeros(n)
        normals = np.zeros(3 * n)
        self._mujoco.mj_multiRay(self._model, self._data, o, d.reshape(-1), None, 1, -1, gid, dist, normals,
                                 n, float(cutoff))
        hit = (gid >= 0) & (dist >= 0.0)
        dist = np.where(hit, dist, np.inf)
        normals_n3 = normals.reshape(n, 3)
        normals_n3[~hit] = 0.0
        return RayHits(hit=hit, distance=dist, normal=normals_n3)

    @staticmethod
    def hit_points(origins: FloatArray, directions: FloatArray, hits: RayHits) -> FloatArray:
        """Return the (N, 3) hit points (NaN where a ray missed)."""
        d = np.asarray(directions, dtype=np.float64)
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        p = np.asarray(origins, dtype=np.float64) + np.where(hits.hit, hits.distance, np.nan)[:, None] * d
        return p
