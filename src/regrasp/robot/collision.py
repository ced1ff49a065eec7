"""Fast batched collision checks after the paper's V-C: a distance field for the static world, spheres
for everything that moves.

* The static part (table, torso, head, any point cloud of the environment) is a signed Euclidean
  distance field on a voxel grid, :class:`DistanceField` (metres, negative inside obstacles), looked up
  with trilinear interpolation. Point clouds and occupancy grids go through
  ``scipy.ndimage.distance_transform_edt``; primitive shapes (boxes, capsules, ... from the MJCF) are
  written into the grid as their exact signed distance (what an EDT of an infinitely fine
  rasterisation would give, without its half-voxel error), and a field made of primitives only also
  answers exactly (:meth:`DistanceField.exact_distance`), which the sphere-level stage uses.
* Arms, hands and a held object are unions of spheres carried by the links of the arms' kinematic
  chains (:func:`spheres_from_mujoco_geoms` covers MuJoCo collision geoms conservatively: the union of
  a geom's spheres contains the geom and sticks out of it by at most a tolerance). Hand geoms below
  the last link are carried rigidly in the hand configuration given at build time.
* :class:`CollisionModel` checks a batch of configurations of all arms at once: spheres against the
  field(s), and sphere pairs between links (arm-arm, and within one arm). Three levels of bounding
  spheres (link, geom cluster, sphere) are refined only where they come within a margin. Which pairs
  are checked follows MuJoCo's own contact filter (contype/conaffinity, welded and parent-child bodies,
  ``<exclude>``), so the verdict means what MuJoCo's contacts mean; within one arm, pairs that never
  touch over random configurations can be left out (:func:`never_colliding_pairs`).
* Exact stage (``narrowphase``): the spheres are conservative, so "free" is final; where they report
  contact, the gap may still be up to the cover tolerance, and the primitives' exact geometry decides
  (segment-vs-convex minimisation for spheres and capsules, separating axes for boxes, corners for
  half-spaces; other pairs keep the sphere verdict). Without it, the sphere model alone reports
  collisions for gaps below its tolerance.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

# MuJoCo picks its OpenGL backend at import: set the offscreen one first, or any later render in the
# process fails (this module is often the first to import mujoco).
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np
from scipy import ndimage

from regrasp.errors import ConfigError, RobotDescriptionError, ShapeError, UnknownNameError
from regrasp.geometry.norms import vector_norms
from regrasp.robot.kinematics import ArmKinematics, quat_wxyz_to_matrix
from regrasp.typing import FloatArray, check_array, check_points

__all__ = [
    "DistanceField",
    "GeomSpheres",
    "CollisionResult",
    "CollisionModel",
    "spheres_from_mujoco_geoms",
    "geom_signed_distance",
    "mujoco_may_collide",
    "never_colliding_pairs",
]

_BOX, _SPHERE, _CAPSULE, _CYLINDER, _PLANE, _ELLIPSOID = (
    int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_ELLIPSOID),
)
_FAR = 10.0  # distance stored where nothing is near (m); only its sign and size relative to spheres matter


# ---------------------------------------------------------------------------------------------- shapes


def _geom_local(model: mujoco.MjModel, g: int) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = quat_wxyz_to_matrix(model.geom_quat[g])
    T[:3, 3] = model.geom_pos[g]
    return T


def _shape_of(model: mujoco.MjModel, g: int) -> tuple[int, FloatArray, FloatArray]:
    """Return (type, size, T_body_geom) with meshes, ellipsoids and the like replaced by their box."""
    gtype = int(model.geom_type[g])
    T = _geom_local(model, g)
    if gtype in (_BOX, _SPHERE, _CAPSULE, _CYLINDER, _PLANE):
        return gtype, np.asarray(model.geom_size[g], dtype=np.float64), T
    # Anything else (ellipsoid, mesh, hfield, sdf): its bounding box in the geom frame, conservative.
    centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
    if gtype == _ELLIPSOID:
        centre, half = np.zeros(3), np.asarray(model.geom_size[g], dtype=np.float64)
    T_box = T.copy()
    T_box[:3, 3] = T[:3, :3] @ centre + T[:3, 3]
    return _BOX, np.asarray(half, dtype=np.float64), T_box


def geom_signed_distance(gtype: int, size: FloatArray, points: FloatArray) -> FloatArray:
    """Return (N,) exact signed distances of points (N, 3), given in the geom frame, to a primitive.

    Supports MuJoCo's box, sphere, capsule, cylinder and plane (a half-space below z = 0).
    """
    p = np.asarray(points, dtype=np.float64)
    if gtype == _SPHERE:
        return vector_norms(p) - size[0]
    if gtype == _CAPSULE:
        z = np.clip(p[:, 2], -size[1], size[1])
        return np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2 + (p[:, 2] - z) ** 2) - size[0]
    if gtype == _CYLINDER:
        q = np.stack([np.hypot(p[:, 0], p[:, 1]) - size[0], np.abs(p[:, 2]) - size[1]], axis=1)
    elif gtype == _BOX:
        q = np.abs(p) - size[:3]
    elif gtype == _PLANE:
        return p[:, 2].copy()
    else:
        raise ShapeError("geom type", expected="box, sphere, capsule, cylinder or plane", got=str(gtype))
    outside = vector_norms(np.maximum(q, 0.0))
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside


def _surface_cells(gtype: int, size: FloatArray, spacing: float) -> tuple[FloatArray, np.ndarray, float]:
    """Return surface samples (M, 3), cells (C, 4) of sample indices, and a margin, for a box or cylinder.

    A box face is a grid of square cells: a ball holding a cell's four corners holds the whole cell
    (a ball meets a plane in a convex disc), so covering every cell's corners by one sphere covers the
    surface with no margin. A cylinder's curved side and caps are only nearly flat between samples:
    the returned margin (the chord's sagitta plus the caps' grid gap) is kept in hand by the cover.
    """
    def axis(half: float) -> FloatArray:
        k = max(2, int(math.ceil(2 * half / spacing)) + 1)
        return np.linspace(-half, half, k)

    points: list[FloatArray] = []
    cells: list[np.ndarray] = []
    offset = 0

    def grid(P: FloatArray) -> None:  # P: (nu, nv, 3) a grid of surface points
        nonlocal offset
        nu, nv = P.shape[:2]
        ids = offset + np.arange(nu * nv).reshape(nu, nv)
        points.append(P.reshape(-1, 3))
        cells.append(np.stack([ids[:-1, :-1], ids[1:, :-1], ids[:-1, 1:], ids[1:, 1:]], axis=-1).reshape(-1, 4))
        offset += nu * nv

    if gtype == _BOX:
        a = [axis(h) for h in size[:3]]
        for d in range(3):
            u, v = [i for i in range(3) if i != d]
            U, V = np.meshgrid(a[u], a[v], indexing="ij")
            for sign in (-1.0, 1.0):
                face = np.zeros(U.shape + (3,))
                face[..., u], face[..., v], face[..., d] = U, V, sign * size[d]
                grid(face)
        return np.concatenate(points), np.concatenate(cells), 0.0
    r, h = float(size[0]), float(size[1])
    n_around = max(8, int(math.ceil(2 * math.pi * r / spacing)))
    ang = np.linspace(0.0, 2 * math.pi, n_around + 1)
    A, Z = np.meshgrid(ang, axis(h), indexing="ij")
    grid(np.stack([r * np.cos(A), r * np.sin(A), Z], axis=-1))
    radial = np.linspace(0.0, r, max(2, int(math.ceil(r / spacing)) + 1))
    Rr, Aa = np.meshgrid(radial, ang, indexing="ij")
    for sign in (-1.0, 1.0):
        grid(np.stack([Rr * np.cos(Aa), Rr * np.sin(Aa), np.full(Rr.shape, sign * h)], axis=-1))
    dtheta = 2 * math.pi / n_around
    margin = r * (1 - math.cos(dtheta / 2)) + 0.5 * spacing * math.sin(dtheta / 2)
    return np.concatenate(points), np.concatenate(cells), margin


def _cover_solid(gtype: int, size: FloatArray, tolerance: float) -> tuple[FloatArray, FloatArray]:
    """Return (centres (K, 3), radii (K,)) of spheres covering a box or cylinder, protruding <= tolerance.

    A sphere centred at depth D inside the solid with radius D + tolerance protrudes at most
    ``tolerance`` (it lies within the tolerance-offset of the ball of radius D, which is inside). The
    candidates are a lattice through the solid plus points half a tolerance below every surface sample
    (these alone already cover every surface cell); a greedy set cover picks few spheres that cover
    every surface cell (:func:`_surface_cells`), so the whole surface, hence the solid, is covered.
    """
    samples, cells, margin = _surface_cells(gtype, size, tolerance)
    half = np.array([size[0], size[0], size[1]]) if gtype == _CYLINDER else np.asarray(size[:3])
    lattice_axes = [np.linspace(-h, h, max(1, int(math.ceil(h / tolerance))) + 2)[1:-1] for h in half]
    lattice = np.stack(np.meshgrid(*lattice_axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # Inward directions of the samples from the SDF gradient (central differences).
    eps = 1e-6
    grad = np.stack([
        geom_signed_distance(gtype, size, samples + eps * e) - geom_signed_distance(gtype, size, samples - eps * e)
        for e in np.eye(3)
    ], axis=1)
    grad /= np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-12)
    shallow = samples - 0.5 * tolerance * grad
    candidates = np.concatenate([lattice, shallow])
    depth = -geom_signed_distance(gtype, size, candidates)
    keep = depth > 1e-9
    candidates, depth = candidates[keep], depth[keep]
    radii = depth + tolerance
    covers = np.empty((len(candidates), len(cells)), dtype=bool)
    for start in range(0, len(candidates), 256):  # chunks keep the (candidates, samples) block small
        part = slice(start, start + 256)
        d2 = ((candidates[part, None, :] - samples[None, :, :]) ** 2).sum(axis=2)
        holds = d2 <= (radii[part] - margin)[:, None] ** 2
        covers[part] = holds[:, cells[:, 0]] & holds[:, cells[:, 1]] & holds[:, cells[:, 2]] & holds[:, cells[:, 3]]
    uncovered = np.ones(len(cells), dtype=bool)
    chosen: list[int] = []
    counts = covers.sum(axis=1, dtype=np.int64)
    while uncovered.any():
        best = int(np.argmax(counts))
        if counts[best] == 0:
            raise RobotDescriptionError("sphere cover", expected="every surface cell covered",
                                        got=f"{int(uncovered.sum())} cells left (tolerance too small?)")
        chosen.append(best)
        newly = covers[best] & uncovered
        uncovered &= ~newly
        counts -= covers[:, newly].sum(axis=1)
    return candidates[chosen], radii[chosen]


def _cover_capsule(r: float, h: float, tolerance: float) -> tuple[FloatArray, FloatArray]:
    # Spheres on the axis, spacing s, radius sqrt(r^2 + (s/2)^2) <= r + tolerance.
    s_max = 2.0 * math.sqrt((r + tolerance) ** 2 - r * r)
    k = max(2, int(math.ceil(2 * h / s_max)) + 1) if h > 0 else 1
    z = np.linspace(-h, h, k)
    s = 2 * h / (k - 1) if k > 1 else 0.0
    return np.stack([np.zeros(k), np.zeros(k), z], axis=1), np.full(k, math.sqrt(r * r + (s / 2) ** 2))


@dataclass(frozen=True)
class GeomSpheres:
    """Spheres covering one MuJoCo geom, in the frame of the geom's body.

    centers: (K, 3) in the body frame; radii: (K,).
    """

    geom: str
    body: str
    centers: FloatArray
    radii: FloatArray


def spheres_from_mujoco_geoms(
    model: mujoco.MjModel, body_names: Iterable[str], *, tolerance: float = 0.004,
    capsule_tolerance: float = 0.001,
) -> list[GeomSpheres]:
    """Return sphere covers of every colliding geom (contype or conaffinity set) of the named bodies.

    Each cover contains its geom and protrudes at most ``tolerance`` beyond it: spheres are exact,
    capsules get spheres along their axis (within ``capsule_tolerance``: tight capsule covers are
    cheap, a few more spheres), boxes and cylinders a greedy cover (see :func:`_cover_solid`; their
    sphere count grows fast as the tolerance shrinks); meshes and ellipsoids are covered through their
    bounding box. Planes are not covered (they belong in a :class:`DistanceField`).

    Raises:
        UnknownNameError: a body the model does not have.
        ConfigError: a tolerance not > 0.
    """
    if not (tolerance > 0 and capsule_tolerance > 0):
        raise ConfigError("tolerance", expected="> 0", got=f"{tolerance}, capsule {capsule_tolerance}")
    out: list[GeomSpheres] = []
    cache: dict[tuple[int, tuple[float, ...]], tuple[FloatArray, FloatArray]] = {}
    for name in body_names:
        b = _body_id(model, name)
        for g in range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b]):
            if not (model.geom_contype[g] or model.geom_conaffinity[g]):
                continue
            gtype, size, T = _shape_of(model, g)
            if gtype == _PLANE:
                continue
            key = (gtype, tuple(np.round(size, 9)))
            if key not in cache:
                if gtype == _SPHERE:
                    cache[key] = (np.zeros((1, 3)), np.array([size[0]]))
                elif gtype == _CAPSULE:
                    cache[key] = _cover_capsule(float(size[0]), float(size[1]), capsule_tolerance)
                else:
                    cache[key] = _cover_solid(gtype, size, tolerance)
            c, r = cache[key]
            out.append(GeomSpheres(
                geom=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}", body=name,
                centers=c @ T[:3, :3].T + T[:3, 3], radii=r.copy(),
            ))
    return out


# ---------------------------------------------------------------------------------------------- field


@dataclass(frozen=True, eq=False)
class DistanceField:
    """A signed distance field on a regular voxel grid (m; negative inside obstacles).

    values: (nx, ny, nz) distances at the voxel centres ``origin + voxel_size * (i, j, k)``.
    shapes: the primitives written in with :meth:`with_shapes` (kept for :meth:`exact_distance`).
    rasterised: whether some content came from an occupancy grid or point cloud (EDT), which has no
        exact form.
    """

    origin: FloatArray
    voxel_size: float
    values: FloatArray
    shapes: tuple[tuple[int, FloatArray, FloatArray], ...] = ()
    rasterised: bool = False

    @staticmethod
    def _grid(bounds: object, voxel_size: float) -> tuple[FloatArray, tuple[int, int, int]]:
        b = check_array("bounds", bounds, (2, 3))
        if not voxel_size > 0 or np.any(b[1] <= b[0]):
            raise ConfigError("grid", expected="voxel_size > 0 and bounds[1] > bounds[0]",
                              got=f"voxel_size {voxel_size}, bounds {b.tolist()}")
        shape = tuple(int(math.ceil(float(v))) + 1 for v in (b[1] - b[0]) / voxel_size)
        return b[0].copy(), (shape[0], shape[1], shape[2])

    def centres(self) -> FloatArray:
        """Return (nx, ny, nz, 3) voxel centres."""
        axes = [self.origin[i] + self.voxel_size * np.arange(self.values.shape[i]) for i in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    @classmethod
    def empty(cls, bounds: object, *, voxel_size: float, far: float = _FAR) -> DistanceField:
        """Return a field over ``bounds`` (2, 3) = (min corner, max corner) with nothing in it.

        ``far`` is the value of empty voxels; shapes added with :meth:`with_shapes` and ``band <= far``
        keep every stored value a lower bound of the true distance.
        """
        origin, shape = cls._grid(bounds, voxel_size)
        return cls(origin, float(voxel_size), np.full(shape, far, dtype=np.float32))

    @classmethod
    def from_occupancy(cls, occupied: object, *, origin: object, voxel_size: float) -> DistanceField:
        """Return the signed EDT of a boolean occupancy grid (nx, ny, nz).

        Outside, the distance from a voxel centre to the nearest occupied centre, less half a voxel
        (the obstacle's surface lies between the two centres); inside, the negative of the same toward
        the nearest free voxel.
        """
        occ = np.asarray(occupied, dtype=bool)
        if occ.ndim != 3:
            raise ShapeError("occupied", expected="(nx, ny, nz) bool grid", got=f"shape {occ.shape}")
        o = check_array("origin", origin, (3,))
        half = 0.5 * voxel_size
        if not occ.any():
            return cls(o, float(voxel_size), np.full(occ.shape, _FAR), rasterised=True)
        outside = ndimage.distance_transform_edt(~occ, sampling=voxel_size)
        inside = ndimage.distance_transform_edt(occ, sampling=voxel_size) if not occ.all() else np.full(occ.shape, _FAR)
        values = np.where(occ, -(inside - half), outside - half)
        return cls(o, float(voxel_size), np.minimum(values, _FAR), rasterised=True)

    @classmethod
    def from_points(cls, points: object, *, bounds: object, voxel_size: float) -> DistanceField:
        """Return the signed EDT of a point cloud (N, 3): every voxel holding a point is occupied."""
        pts = check_points("points", points)
        origin, shape = cls._grid(bounds, voxel_size)
        idx = np.rint((pts - origin) / voxel_size).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
        occ = np.zeros(shape, dtype=bool)
        occ[tuple(idx[inside].T)] = True
        return cls.from_occupancy(occ, origin=origin, voxel_size=voxel_size)

    @classmethod
    def from_boxes(
        cls, boxes: Sequence[tuple[FloatArray, FloatArray]], *, bounds: object, voxel_size: float,
        exact: bool = True,
    ) -> DistanceField:
        """Return the field of boxes, each ``(T_world_box (4, 4), half_extents (3,))``.

        ``exact`` writes their exact signed distance; otherwise they are rasterised and go through the
        EDT (what a point cloud of them would give).
        """
        field_ = cls.empty(bounds, voxel_size=voxel_size)
        shapes = [(_BOX, np.asarray(h, dtype=np.float64), check_array("T_world_box", T, (4, 4))) for T, h in boxes]
        exact_field = field_.with_shapes(shapes)
        if exact:
            return exact_field
        return cls.from_occupancy(exact_field.values <= 0.0, origin=field_.origin, voxel_size=voxel_size)

    def with_shapes(self, shapes: Sequence[tuple[int, FloatArray, FloatArray]], *, band: float = 0.25) -> DistanceField:
        """Return this field with primitives ``(mujoco geom type, size, T_world_geom)`` added (exact SDF).

        Only voxels within ``band`` of a shape's bounding box are evaluated; farther voxels keep their
        value, so build on an :meth:`empty` field whose ``far`` is at most ``band``.
        """
        values = self.values.copy()
        shape = np.array(values.shape)
        axes_all = [self.origin[i] + self.voxel_size * np.arange(shape[i]) for i in range(3)]
        for gtype, size, T in shapes:
            if gtype == _PLANE:  # a half-space: separable, so no point grid is needed
                n, c = T[:3, 2], -float(T[:3, 2] @ T[:3, 3])
                d = (n[0] * axes_all[0][:, None, None] + n[1] * axes_all[1][None, :, None]
                     + n[2] * axes_all[2][None, None, :] + c)
                np.minimum(values, d.astype(values.dtype), out=values)
                continue
            extent = _local_extent(gtype, size)
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * extent
            world = corners @ T[:3, :3].T + T[:3, 3]
            lo = world.min(axis=0) - band
            hi = world.max(axis=0) + band
            if np.any(hi < self.origin) or np.any(lo > self.origin + self.voxel_size * (shape - 1)):
                continue
            lo_idx = np.clip(np.floor((lo - self.origin) / self.voxel_size).astype(np.int64), 0, shape - 1)
            hi_idx = np.clip(np.ceil((hi - self.origin) / self.voxel_size).astype(np.int64), 0, shape - 1)
            axes = [axes_all[i][lo_idx[i] : hi_idx[i] + 1] for i in range(3)]
            # Points in the geom frame, built from the three axes without a full meshgrid in the world.
            R, t = T[:3, :3], T[:3, 3]
            local = (axes[0][:, None, None, None] - t[0]) * R[0][None, None, None, :]
            local = local + (axes[1][None, :, None, None] - t[1]) * R[1][None, None, None, :]
            local = local + (axes[2][None, None, :, None] - t[2]) * R[2][None, None, None, :]
            d = geom_signed_distance(gtype, size, local.reshape(-1, 3)).reshape([len(a) for a in axes])
            block = (slice(lo_idx[0], hi_idx[0] + 1), slice(lo_idx[1], hi_idx[1] + 1), slice(lo_idx[2], hi_idx[2] + 1))
            values[block] = np.minimum(values[block], d)
        return replace(self, values=values, shapes=(*self.shapes, *shapes))

    def union(self, other: DistanceField) -> DistanceField:
        """Return the field of both fields' obstacles (same grid required)."""
        if other.values.shape != self.values.shape or not np.allclose(other.origin, self.origin) \
                or other.voxel_size != self.voxel_size:
            raise ShapeError("other field", expected="the same grid", got=f"shape {other.values.shape}")
        return replace(self, values=np.minimum(self.values, other.values), shapes=(*self.shapes, *other.shapes),
                       rasterised=self.rasterised or other.rasterised)

    def exact_distance(self, points: FloatArray) -> FloatArray:
        """Return (N,) distances at points (N, 3): exact for a field made of primitives only.

        The grid's trilinear interpolation underestimates the distance near the creases where shapes
        meet (the minimum of two distance functions is not smooth there) by up to a few millimetres at
        1 cm voxels; the exact value removes those false alarms where it matters, at contact. Fields
        with EDT content fall back to :meth:`distance`.
        """
        if self.rasterised or not self.shapes:
            return self._lookup(points)
        out = np.full(len(points), np.inf)
        for gtype, size, T in self.shapes:
            local = (points - T[:3, 3]) @ T[:3, :3]
            np.minimum(out, geom_signed_distance(gtype, size, local), out=out)
        return out

    def distance(self, points: object) -> FloatArray:
        """Return (...,) trilinearly interpolated signed distances at points (..., 3).

        Outside the grid the value is a lower bound: the distance at the nearest grid point less the
        distance to it (a distance field is 1-Lipschitz), so points off the grid are never cleared
        wrongly.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1:] != (3,):
            raise ShapeError("points", expected="shape (..., 3)", got=f"shape {p.shape}")
        return self._lookup(p.reshape(-1, 3)).reshape(p.shape[:-1])

    def _lookup(self, p: FloatArray) -> FloatArray:
        shape = np.array(self.values.shape)
        g = (p - self.origin) / self.voxel_size
        gc = np.clip(g, 0.0, shape - 1.0)
        off_grid = vector_norms(g - gc) * self.voxel_size
        i0 = np.minimum(np.floor(gc).astype(np.int64), np.maximum(shape - 2, 0))
        f = gc - i0
        i1 = np.minimum(i0 + 1, shape - 1)
        v = self.values
        x0, y0, z0 = i0.T
        x1, y1, z1 = i1.T
        fx, fy, fz = f.T
        c00 = v[x0, y0, z0] * (1 - fx) + v[x1, y0, z0] * fx
        c01 = v[x0, y0, z1] * (1 - fx) + v[x1, y0, z1] * fx
        c10 = v[x0, y1, z0] * (1 - fx) + v[x1, y1, z0] * fx
        c11 = v[x0, y1, z1] * (1 - fx) + v[x1, y1, z1] * fx
        c0 = c00 * (1 - fy) + c10 * fy
        c1 = c01 * (1 - fy) + c11 * fy
        return c0 * (1 - fz) + c1 * fz - off_grid


def _shape_radius(gtype: int, size: FloatArray) -> float:
    """Return the radius of a ball about a primitive's origin that holds it."""
    return float(np.linalg.norm(_local_extent(gtype, size)))


def _local_extent(gtype: int, size: FloatArray) -> FloatArray:
    if gtype == _SPHERE:
        return np.full(3, size[0])
    if gtype == _CAPSULE:
        return np.array([size[0], size[0], size[0] + size[1]])
    if gtype == _CYLINDER:
        return np.array([size[0], size[0], size[1]])
    return np.asarray(size[:3], dtype=np.float64)


# ---------------------------------------------------------------------------------------------- filter


def mujoco_may_collide(model: mujoco.MjModel, g1: int, g2: int) -> bool:
    """Return whether MuJoCo's contact filter lets geoms g1 and g2 collide at all.

    contype/conaffinity bitmasks, bodies welded together, parent and child bodies (unless one is welded
    to the world, which MuJoCo does not filter) and ``<exclude>`` pairs.
    """
    ct, ca = model.geom_contype, model.geom_conaffinity
    if not ((ct[g1] & ca[g2]) or (ct[g2] & ca[g1])):
        return False
    b1, b2 = int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])
    w1, w2 = int(model.body_weldid[b1]), int(model.body_weldid[b2])
    if w1 == w2:
        return False
    filter_parent = not (model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT))
    if filter_parent and w1 != 0 and w2 != 0:
        p1 = int(model.body_weldid[model.body_parentid[w1]])
        p2 = int(model.body_weldid[model.body_parentid[w2]])
        if w1 == p2 or w2 == p1:
            return False
    signature = (min(b1, b2) << 16) + max(b1, b2)
    return signature not in set(int(s) for s in model.exclude_signature)


# ---------------------------------------------------------------------------------------------- model


class _Hierarchy(NamedTuple):
    link_arm: np.ndarray  # (L,) arm of each link that carries clusters
    link_link: np.ndarray  # (L,) link index in that arm
    link_center: FloatArray  # (L, 3) in the link frame
    link_radius: FloatArray  # (L,)
    field_links: tuple[np.ndarray, ...]  # per field: the links checked against it
    field_link_clusters: tuple[np.ndarray, ...]  # per field: (links, M) their clusters, -1 padded
    link_pairs: np.ndarray  # (LP, 2) link pairs with cluster pairs
    link_pair_table: np.ndarray  # (LP, M) indices into pairs, -1 padded


class _Static(NamedTuple):
    types: np.ndarray  # (G,) mujoco geom type of each cluster's primitive (-1: none)
    sizes: FloatArray  # (G, 3)
    T_link_geom: FloatArray  # (G, 4, 4)
    field_slack: FloatArray  # (F,) how far a field's interpolated value may exceed its exact one (m)
    maps: tuple[FloatArray, FloatArray, FloatArray]  # links, clusters, spheres: see _position_map


#: Rounding allowance of a bounding sphere pair's clearance as a lower bound of its members' (m).
_PAIR_SLACK = 1e-9
#: Cluster-pair candidates refined sphere by sphere at a time (bounded (C, K, K) temporaries).
_FINE_CHUNK = 2048


def _cap(best: FloatArray, floor: float | None) -> FloatArray:
    """Return (B,) the bound at or above which a candidate cannot change a configuration's result.

    Never below 0: bounds are lower bounds of the refined values only where they show no contact. In
    penetration the exact stage measures depth its own way (two crossing capsules: the axes' distance
    less both radii), which may lie below a bounding sphere's or the cover spheres' negative gap.
    """
    if floor is None:
        return np.maximum(best, 0.0)
    return np.where(best < floor, -np.inf, max(floor, 0.0))


class CollisionResult(NamedTuple):
    """Per-configuration verdicts.

    colliding: (B,) bool, some sphere penetrates the static world or another link's sphere.
    clearance: (B,) the smallest signed gap found (m, negative = penetration depth); exact up to the
        sphere cover where it is below the model's ``margin``, a lower bound above it.
    """

    colliding: np.ndarray
    clearance: FloatArray


@dataclass(frozen=True, eq=False)
class CollisionModel:
    """Spheres on the links of several arms, a static distance field per group of static geoms, pairs.

    Build it with :meth:`from_mujoco`; query it with :meth:`check`. Spheres are grouped in clusters
    (one per geom, big ones split) with a bounding sphere each; a cluster pair or a cluster and a field
    is only checked sphere by sphere when the bounding spheres come within ``margin``.
    """

    arms: Mapping[str, ArmKinematics]
    sphere_arm: np.ndarray  # (S,) index into arm_names
    sphere_link: np.ndarray  # (S,) index into that arm's link_names
    sphere_center: FloatArray  # (S, 3) in the link frame
    sphere_radius: FloatArray  # (S,)
    sphere_cluster: np.ndarray  # (S,)
    cluster_arm: np.ndarray  # (G,)
    cluster_link: np.ndarray  # (G,)
    cluster_center: FloatArray  # (G, 3) link frame
    cluster_radius: FloatArray  # (G,)
    cluster_geom: tuple[str, ...]  # (G,) the geom each cluster covers ("" for attached spheres)
    cluster_members: np.ndarray  # (G, Kmax) sphere indices, -1 padded
    fields: tuple[DistanceField, ...]
    field_clusters: tuple[np.ndarray, ...]  # per field: cluster indices checked against it
    pairs: np.ndarray  # (P, 2) cluster pairs checked against each other
    margin: float = 0.02
    field_names: tuple[tuple[str, ...], ...] = field(default=())
    #: per cluster, the primitive it covers (mujoco geom type, size, T_link_geom), for the exact stage
    cluster_shapes: tuple[tuple[int, FloatArray, FloatArray], ...] = field(default=())
    #: resolve sphere-level collisions with the primitives' exact geometry (see :meth:`check`)
    narrowphase: bool = True

    @property
    def arm_names(self) -> tuple[str, ...]:
        """The arms, in the order of :meth:`check`'s configurations."""
        return tuple(self.arms)

    @classmethod
    def from_mujoco(
        cls,
        model: mujoco.MjModel,
        arms: Mapping[str, ArmKinematics],
        *,
        qpos: object | None = None,
        tolerance: float = 0.004,
        capsule_tolerance: float = 0.001,
        voxel_size: float = 0.01,
        bounds: object | None = None,
        disabled_pairs: Iterable[tuple[str, str]] = (),
        margin: float = 0.02,
        max_cluster: int = 24,
        narrowphase: bool = True,
    ) -> CollisionModel:
        """Return the sphere/field model of a MuJoCo robot and its static world.

        Args:
            model: the MuJoCo model (robot and static world).
            arms: name -> kinematics of each arm (all with the same base frame, e.g. the world).
            qpos: (nq,) configuration of everything that is not an arm joint (the hands' fingers);
                default the model's qpos0. Geoms below an arm's last chain body are carried rigidly.
            tolerance, capsule_tolerance: how far a sphere cover may stick out of its geom (m), see
                :func:`spheres_from_mujoco_geoms`.
            voxel_size, bounds: the static field's grid; bounds (2, 3) default to the arms' reach.
            disabled_pairs: pairs of moving geoms never to check (e.g. from :func:`never_colliding_pairs`);
                the static world is always checked.
            margin: below this bounding clearance a cluster is checked sphere by sphere.
            max_cluster: the most spheres per cluster.
            narrowphase: decide configurations the spheres find colliding with the geoms' exact shapes
                (see :meth:`check`); False gives the pure sphere model.

        Raises:
            RobotDescriptionError: the arms' base frames differ.
        """
        arm_names = tuple(arms)
        if not arm_names:
            raise ConfigError("arms", expected="at least one arm", got="none")
        T_base = next(iter(arms.values())).T_world_base
        for name, kin in arms.items():
            if not np.allclose(kin.T_world_base, T_base, atol=1e-9):
                raise RobotDescriptionError(f"arm '{name}' base", expected="the same base frame for every arm",
                                            got=f"base body '{kin.base_body}'")
        data = mujoco.MjData(model)
        if qpos is not None:
            data.qpos[:] = check_array("qpos", qpos, (model.nq,))
        mujoco.mj_kinematics(model, data)

        # Carrier of every body: the (arm, link) whose frame moves it, or None for the static world.
        link_of_body: dict[int, tuple[int, int]] = {}
        for a, name in enumerate(arm_names):
            kin = arms[name]
            for k, link in enumerate(kin.link_names):
                if k < len(kin._link_joint) and kin._link_joint[k] >= 0:
                    link_of_body[_body_id(model, link)] = (a, k)
        carrier: dict[int, tuple[int, int] | None] = {}
        for b in range(model.nbody):
            c, x = None, b
            while True:
                if x in link_of_body:
                    c = link_of_body[x]
                    break
                if x == 0:
                    break
                x = int(model.body_parentid[x])
            carrier[b] = c if int(model.body_weldid[b]) != 0 else None

        def T_world(b: int) -> FloatArray:
            T = np.eye(4)
            T[:3, :3] = data.xmat[b].reshape(3, 3)
            T[:3, 3] = data.xpos[b]
            return T

        moving_bodies = [b for b in range(model.nbody) if carrier[b] is not None]
        covers = spheres_from_mujoco_geoms(
            model, [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in moving_bodies],
            tolerance=tolerance, capsule_tolerance=capsule_tolerance,
        )
        name_to_geom = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}": g
                        for g in range(model.ngeom)}
        link_body = {v: k for k, v in link_of_body.items()}
        s_arm: list[int] = []
        s_link: list[int] = []
        s_center: list[FloatArray] = []
        s_radius: list[float] = []
        s_cluster: list[int] = []
        c_arm: list[int] = []
        c_link: list[int] = []
        c_geom: list[str] = []
        c_geom_id: list[int] = []
        c_shapes: list[tuple[int, FloatArray, FloatArray]] = []
        for cover in covers:
            g = name_to_geom[cover.geom]
            b = int(model.geom_bodyid[g])
            car = carrier[b]
            assert car is not None
            T_link_body = np.linalg.inv(T_world(link_body[car])) @ T_world(b)
            centers = cover.centers @ T_link_body[:3, :3].T + T_link_body[:3, 3]
            for chunk in _chunks(centers, max_cluster):
                cid = len(c_arm)
                c_arm.append(car[0])
                c_link.append(car[1])
                c_geom.append(cover.geom)
                c_geom_id.append(g)
                gtype, gsize, T_body_geom = _shape_of(model, g)
                c_shapes.append((gtype, gsize, T_link_body @ T_body_geom))
                for i in chunk:
                    s_arm.append(car[0])
                    s_link.append(car[1])
                    s_center.append(centers[i])
                    s_radius.append(cover.radii[i])
                    s_cluster.append(cid)

        disabled = {frozenset((name_to_geom[a], name_to_geom[b])) for a, b in disabled_pairs
                    if a in name_to_geom and b in name_to_geom}
        G = len(c_arm)
        pairs = []
        for i in range(G):
            for j in range(i + 1, G):
                gi, gj = c_geom_id[i], c_geom_id[j]
                if (c_arm[i], c_link[i]) == (c_arm[j], c_link[j]):
                    continue  # rigid to each other: their distance never changes
                if gi != gj and mujoco_may_collide(model, gi, gj) and frozenset((gi, gj)) not in disabled:
                    pairs.append((i, j))

        # Static geoms, grouped by the set of clusters that may touch them: one field per group.
        static_geoms = [g for g in range(model.ngeom)
                        if carrier[int(model.geom_bodyid[g])] is None
                        and (model.geom_contype[g] or model.geom_conaffinity[g])]
        groups: dict[tuple[int, ...], list[int]] = {}
        for g in static_geoms:
            allowed = tuple(i for i in range(G) if mujoco_may_collide(model, g, c_geom_id[i]))
            if allowed:
                groups.setdefault(allowed, []).append(g)
        if bounds is None:
            bounds = _reach_bounds(arms, margin=0.15)
        fields, field_clusters, field_names = [], [], []
        band = 0.25
        base = DistanceField.empty(bounds, voxel_size=voxel_size, far=band)
        T_base_world = np.linalg.inv(T_base)
        for allowed, geoms in groups.items():
            shapes = []
            for g in geoms:
                gtype, size, T_bg = _shape_of(model, g)
                shapes.append((gtype, size, T_base_world @ T_world(int(model.geom_bodyid[g])) @ T_bg))
            fields.append(base.with_shapes(shapes, band=band))
            field_clusters.append(np.array(allowed, dtype=np.int64))
            field_names.append(tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in geoms))

        return cls._assemble(
            arms, np.array(s_arm), np.array(s_link), np.array(s_center).reshape(-1, 3), np.array(s_radius),
            np.array(s_cluster), np.array(c_arm), np.array(c_link), tuple(c_geom), tuple(fields),
            tuple(field_clusters), np.array(pairs, dtype=np.int64).reshape(-1, 2), margin, tuple(field_names),
            tuple(c_shapes), narrowphase,
        )

    @classmethod
    def _assemble(
        cls, arms: Mapping[str, ArmKinematics], s_arm: np.ndarray, s_link: np.ndarray, s_center: FloatArray,
        s_radius: FloatArray, s_cluster: np.ndarray, c_arm: np.ndarray, c_link: np.ndarray,
        c_geom: tuple[str, ...], fields: tuple[DistanceField, ...], field_clusters: tuple[np.ndarray, ...],
        pairs: np.ndarray, margin: float, field_names: tuple[tuple[str, ...], ...],
        c_shapes: tuple[tuple[int, FloatArray, FloatArray], ...] = (), narrowphase: bool = True,
    ) -> CollisionModel:
        G = len(c_arm)
        centers = np.zeros((G, 3))
        radii = np.zeros(G)
        members = [np.flatnonzero(s_cluster == c) for c in range(G)]
        kmax = max((len(m) for m in members), default=1)
        table = np.full((G, kmax), -1, dtype=np.int64)
        for c, m in enumerate(members):
            pts, r = s_center[m], s_radius[m]
            mid = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            centers[c] = mid
            radii[c] = np.max(np.linalg.norm(pts - mid, axis=1) + r)
            table[c, : len(m)] = m
        return cls(
            arms=dict(arms), sphere_arm=s_arm.astype(np.int64), sphere_link=s_link.astype(np.int64),
            sphere_center=s_center, sphere_radius=s_radius, sphere_cluster=s_cluster.astype(np.int64),
            cluster_arm=c_arm.astype(np.int64), cluster_link=c_link.astype(np.int64), cluster_center=centers,
            cluster_radius=radii, cluster_geom=c_geom, cluster_members=table, fields=fields,
            field_clusters=field_clusters, pairs=pairs, margin=margin, field_names=field_names,
            cluster_shapes=c_shapes, narrowphase=narrowphase,
        )

    def with_attached_sphere(self, arm: str, center_tip: object, radius: float, *, name: str = "held_object",
                             ) -> CollisionModel:
        """Return a model with one more sphere (e.g. a held object's bounding sphere) on an arm's tip.

        center_tip: (3,) in the arm's tip-site frame. The sphere is checked against every field and
        against the other arms' clusters, not against its own arm (it is held by that hand).
        """
        if arm not in self.arms:
            raise UnknownNameError(f"arm '{arm}'", expected=f"one of {list(self.arms)}")
        if not radius > 0:
            raise ConfigError("radius", expected="> 0", got=repr(radius))
        kin = self.arms[arm]
        a = self.arm_names.index(arm)
        last = len(kin.link_names) - 1
        T_link_tip = np.linalg.inv(kin.link_frames(kin.qpos0[None])[0, last]) @ kin.forward(kin.qpos0[None])[0]
        c = T_link_tip[:3, :3] @ check_array("center_tip", center_tip, (3,)) + T_link_tip[:3, 3]
        cid = len(self.cluster_arm)
        s_arm = np.append(self.sphere_arm, a)
        s_cluster = np.append(self.sphere_cluster, cid)
        c_arm = np.append(self.cluster_arm, a)
        new_pairs = [(i, cid) for i in range(cid) if self.cluster_arm[i] != a]
        return self._assemble(
            self.arms, s_arm, np.append(self.sphere_link, last), np.vstack([self.sphere_center, c]),
            np.append(self.sphere_radius, radius), s_cluster, c_arm, np.append(self.cluster_link, last),
            (*self.cluster_geom, name), self.fields, tuple(np.append(fc, cid) for fc in self.field_clusters),
            np.vstack([self.pairs, np.array(new_pairs, dtype=np.int64).reshape(-1, 2)]), self.margin,
            self.field_names,
            (*self.cluster_shapes, (_SPHERE, np.array([radius, 0.0, 0.0]), _translation(c)))
            if len(self.cluster_shapes) == cid else (), self.narrowphase,
        )

    def with_points(self, points: object) -> CollisionModel:
        """Return a model whose static world also holds a point cloud (N, 3) in the base frame (EDT).

        The points are checked against every cluster that any field is checked against.
        """
        if not self.fields:
            raise ConfigError("fields", expected="a model with a static field grid", got="none")
        grid = self.fields[0]
        cloud = DistanceField.from_points(points, bounds=np.array([grid.origin, grid.origin + grid.voxel_size * (
            np.array(grid.values.shape) - 1)]), voxel_size=grid.voxel_size)
        every = np.unique(np.concatenate(self.field_clusters))
        return replace(self, fields=(*self.fields, cloud), field_clusters=(*self.field_clusters, every),
                       field_names=(*self.field_names, ("point_cloud",)))

    # -------------------------------------------------------------------------------------------- queries

    def sphere_positions(self, q: Mapping[str, object]) -> FloatArray:
        """Return (B, S, 3) sphere centres in the base frame for configurations ``{arm: (B, n)}``."""
        return self.centres(q)[1]

    def centres(self, q: Mapping[str, object]) -> tuple[FloatArray, FloatArray]:
        """Return (cluster centres (B, G, 3), sphere centres (B, S, 3)) in the base frame."""
        A = self._frame_rows(self._frames(q))
        st = self._static
        return (A @ st.maps[1]).transpose(0, 2, 1), (A @ st.maps[2]).transpose(0, 2, 1)

    def check_reference(self, q: Mapping[str, object]) -> CollisionResult:
        """Return what :meth:`check` returns, by the plain three-level refinement it is checked against.

        Every (configuration, link, cluster) below the margin is refined sphere by sphere, whatever the
        other candidates show; kept to compare the fast path with (tests, ``regrasp bench collision``).
        """
        frames = self._frames(q)
        B = next(iter(frames)).shape[0]
        h = self._hierarchy
        clearance = np.full(B, np.inf)
        cpos = self._positions(frames, self.cluster_arm, self.cluster_link, self.cluster_center)  # (B, G, 3)
        lpos = self._positions(frames, h.link_arm, h.link_link, h.link_center)  # (B, L, 3)
        # Three levels, each refined only below the margin: links, clusters (geoms), spheres.
        for fld, links, table in zip(self.fields, h.field_links, h.field_link_clusters):
            coarse = fld._lookup(lpos[:, links].reshape(-1, 3)).reshape(B, -1) - h.link_radius[links]
            clearance = self._refine(clearance, coarse, functools.partial(self._field_links, frames, cpos, fld, table))
        if len(h.link_pairs):
            li, lj = h.link_pairs[:, 0], h.link_pairs[:, 1]
            gap = np.linalg.norm(lpos[:, li] - lpos[:, lj], axis=2) - h.link_radius[li] - h.link_radius[lj]
            clearance = self._refine(clearance, gap, functools.partial(self._pair_links, frames, cpos))
        return CollisionResult(clearance < 0.0, clearance)

    def _refine(self, clearance: FloatArray, coarse: FloatArray,
                fine: Callable[[np.ndarray, np.ndarray], FloatArray]) -> FloatArray:
        """Fold (B, X) bounding clearances into ``clearance``, refining those below the margin sphere by sphere.

        A bounding sphere contains its cluster, so its clearance is a lower bound of the spheres'; below
        the margin it is replaced by the spheres' own value.
        """
        near = coarse < self.margin
        out = np.minimum(clearance, np.where(near, np.inf, coarse).min(axis=1, initial=np.inf))
        b_idx, x_idx = np.nonzero(near)
        if len(b_idx):
            np.minimum.at(out, b_idx, fine(b_idx, x_idx))
        return out

    def _frames(self, q: Mapping[str, object]) -> list[FloatArray]:
        frames = []
        B = None
        for name, kin in self.arms.items():
            if name not in q:
                raise UnknownNameError(f"configuration of arm '{name}'", expected=f"keys {list(self.arms)}",
                                       got=f"{sorted(q)}")
            qa = kin.check_configurations(q[name], name=f"q['{name}']")
            if B is not None and qa.shape[0] != B:
                raise ShapeError(f"q['{name}']", expected=f"{B} configurations like the other arms",
                                 got=f"{qa.shape[0]}")
            B = qa.shape[0]
            if B > 1 and np.array_equal(qa[1:], np.broadcast_to(qa[0], (B - 1, qa.shape[1]))):
                # An arm held still over the batch (the other arm moves): its frames once, shared by every
                # row (read-only view). The chain is computed row by row, so the values are the same bits.
                F1 = kin.link_frames(qa[:1])
                frames.append(np.broadcast_to(F1, (B, *F1.shape[1:])))
            else:
                frames.append(kin.link_frames(qa))
        return frames

    def _given_frames(self, frames: Mapping[str, FloatArray]) -> list[FloatArray]:
        out: list[FloatArray] = []
        for name, kin in self.arms.items():
            if name not in frames:
                raise UnknownNameError(f"frames of arm '{name}'", expected=f"keys {list(self.arms)}",
                                       got=f"{sorted(frames)}")
            F = frames[name]
            B = out[0].shape[0] if out else F.shape[0]
            if F.shape != (B, len(kin.link_names), 4, 4):
                raise ShapeError(f"frames['{name}']", expected=f"({B}, {len(kin.link_names)}, 4, 4)",
                                 got=str(F.shape))
            out.append(F)
        return out

    def _positions(self, frames: list[FloatArray], arm: np.ndarray, link: np.ndarray, local: FloatArray,
                   rows: np.ndarray | None = None) -> FloatArray:
        """Return local points (K, 3) of (arm, link) in the base frame: (B, K, 3), or (R, 3) for ``rows``."""
        if rows is None:
            B = frames[0].shape[0]
            out = np.empty((B, len(arm), 3))
            for a, F in enumerate(frames):
                sel = arm == a
                if np.any(sel):
                    T = F[:, link[sel]]  # (B, k, 4, 4)
                    out[:, sel] = np.einsum("bkij,kj->bki", T[:, :, :3, :3], local[sel]) + T[:, :, :3, 3]
            return out
        out = np.empty((len(rows), 3))
        for a, F in enumerate(frames):
            sel = arm == a
            if np.any(sel):
                T = F[rows[sel], link[sel]]  # (r, 4, 4)
                out[sel] = np.einsum("rij,rj->ri", T[:, :3, :3], local[sel]) + T[:, :3, 3]
        return out

    @functools.cached_property
    def _hierarchy(self) -> _Hierarchy:
        """Bounding spheres per link (over its clusters) and the tables from links to clusters."""
        keys = sorted({(int(a), int(k)) for a, k in zip(self.cluster_arm, self.cluster_link)})
        index = {key: i for i, key in enumerate(keys)}
        cluster_lid = np.array([index[(int(a), int(k))] for a, k in zip(self.cluster_arm, self.cluster_link)],
                               dtype=np.int64)
        L = len(keys)
        center = np.zeros((L, 3))
        radius = np.zeros(L)
        for i in range(L):
            m = cluster_lid == i
            pts, r = self.cluster_center[m], self.cluster_radius[m]
            mid = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            center[i] = mid
            radius[i] = np.max(np.linalg.norm(pts - mid, axis=1) + r)

        def padded(groups: list[list[int]]) -> np.ndarray:
            width = max((len(g) for g in groups), default=1)
            out = np.full((len(groups), max(width, 1)), -1, dtype=np.int64)
            for row, g in enumerate(groups):
                out[row, : len(g)] = g
            return out

        field_links, field_tables = [], []
        for clusters in self.field_clusters:
            lids = sorted({int(cluster_lid[c]) for c in clusters})
            field_links.append(np.array(lids, dtype=np.int64))
            field_tables.append(padded([[int(c) for c in clusters if cluster_lid[c] == lid] for lid in lids]))
        pair_lids = np.sort(cluster_lid[self.pairs], axis=1) if len(self.pairs) else np.zeros((0, 2), np.int64)
        link_pairs = sorted({(int(a), int(b)) for a, b in pair_lids})
        pair_table = padded([list(np.flatnonzero((pair_lids[:, 0] == a) & (pair_lids[:, 1] == b)))
                             for a, b in link_pairs])
        return _Hierarchy(
            link_arm=np.array([k[0] for k in keys], dtype=np.int64), link_link=np.array([k[1] for k in keys],
                                                                                        dtype=np.int64),
            link_center=center, link_radius=radius, field_links=tuple(field_links),
            field_link_clusters=tuple(field_tables), link_pairs=np.array(link_pairs, dtype=np.int64).reshape(-1, 2),
            link_pair_table=pair_table,
        )

    def _field_links(self, frames: list[FloatArray], cpos: FloatArray, fld: DistanceField, table: np.ndarray,
                     b_idx: np.ndarray, l_idx: np.ndarray) -> FloatArray:
        """Refine (config, link) field candidates over the link's clusters, then spheres."""
        clusters = table[l_idx]  # (C, M)
        valid = clusters >= 0
        coarse = np.full(clusters.shape, np.inf)
        rows = np.broadcast_to(b_idx[:, None], clusters.shape)[valid]
        cl = clusters[valid]
        coarse[valid] = fld._lookup(cpos[rows, cl]) - self.cluster_radius[cl]

        def fine(r: np.ndarray, m: np.ndarray) -> FloatArray:
            value = self._cluster_field(frames, fld, b_idx[r], clusters[r, m])
            return self._exact_field(frames, fld, b_idx[r], clusters[r, m], value)

        return self._refine(np.full(len(b_idx), np.inf), coarse, fine)

    def _pair_links(self, frames: list[FloatArray], cpos: FloatArray, b_idx: np.ndarray,
                    lp_idx: np.ndarray) -> FloatArray:
        """Refine (config, link pair) candidates over their cluster pairs, then sphere pairs."""
        pairs = self._hierarchy.link_pair_table[lp_idx]  # (C, M) indices into self.pairs
        valid = pairs >= 0
        coarse = np.full(pairs.shape, np.inf)
        rows = np.broadcast_to(b_idx[:, None], pairs.shape)[valid]
        ci, cj = self.pairs[pairs[valid], 0], self.pairs[pairs[valid], 1]
        coarse[valid] = (np.linalg.norm(cpos[rows, ci] - cpos[rows, cj], axis=1)
                         - self.cluster_radius[ci] - self.cluster_radius[cj])

        def fine(r: np.ndarray, m: np.ndarray) -> FloatArray:
            p = pairs[r, m]
            value = self._cluster_pairs(frames, b_idx[r], self.pairs[p, 0], self.pairs[p, 1])
            return self._exact_pairs(frames, b_idx[r], self.pairs[p, 0], self.pairs[p, 1], value)

        return self._refine(np.full(len(b_idx), np.inf), coarse, fine)

    # ------------------------------------------------------------------------------------ fast path
    #
    # check() returns the reference's clearances (the minimum over the same attained values) while
    # refining far fewer candidates: a non-negative bounding clearance is a lower bound of whatever lies
    # below it (for a field up to its interpolation error, _Static.field_slack), so a candidate whose
    # bound is not below a value already attained in its configuration, nor below 0, cannot lower the
    # minimum and is skipped (see _cap for why 0).
    # Each configuration's most promising candidate is refined first, which attains a small value early.
    # With a floor only the verdict against it counts, and a configuration found below it is done.

    def check(self, q: Mapping[str, object], *, floor: float | None = None,
              link_frames: Mapping[str, FloatArray] | None = None) -> CollisionResult:
        """Return collision flags and clearances for configurations ``{arm: (B, n)}`` of every arm.

        The clearances are those of :meth:`check_reference` (to rounding). With ``floor`` (m), only the
        verdict ``clearance >= floor`` is exact: a clearance at or above the floor is a lower bound of
        the reference's (still >= floor), one below it lies between the reference's and the floor.

        An arm whose configuration is the same in every row is computed once for the batch (its frames,
        its links' bounds against the static world): the results are those of checking row by row.

        link_frames: the caller's ``ArmKinematics.link_frames`` of ``q`` per arm, (B, L, 4, 4) (a read-only
            broadcast of one row for an arm held still), used instead of computing them again; ``q`` is
            then not looked at (the caller validated it).

        Raises:
            UnknownNameError: an arm missing from ``q``.
            ShapeError, NonFiniteError: malformed configurations (all arms must share B).
        """
        frames = self._frames(q) if link_frames is None else self._given_frames(link_frames)
        B = frames[0].shape[0]
        h, st = self._hierarchy, self._static
        best = np.full(B, np.inf)  # per configuration: the smallest value attained so far
        A = self._frame_rows(frames)
        lpos, cpos, spos = ((A @ M).transpose(0, 2, 1) for M in st.maps)  # (B, L | G | S, 3) base frame

        # Links: bounds at or above the margin are final values (as in the reference).
        link_levels = []
        still = [F.strides[0] == 0 for F in frames]  # arms held still over the batch (see _frames)
        for f, (fld, links) in enumerate(zip(self.fields, h.field_links)):
            coarse = self._link_bounds(fld, lpos, links, still)
            link_levels.append((f, coarse, 2.0 * st.field_slack[f]))
        if len(h.link_pairs):
            li, lj = h.link_pairs[:, 0], h.link_pairs[:, 1]
            gap = vector_norms(lpos[:, li] - lpos[:, lj]) - h.link_radius[li] - h.link_radius[lj]
            link_levels.append((-1, gap, _PAIR_SLACK))
        for _, coarse, _ in link_levels:
            best = np.minimum(best, np.where(coarse < self.margin, np.inf, coarse).min(axis=1, initial=np.inf))

        # Clusters of the links that may still matter; their bounds at or above the margin are final too.
        cands: list[tuple[int, np.ndarray, np.ndarray, FloatArray]] = []  # (field or -1, rows, items, bound)
        for f, coarse, slack in link_levels:
            cap = _cap(best, floor)
            b_idx, x_idx = np.nonzero((coarse < self.margin) & (coarse - slack < cap[:, None]))
            if not len(b_idx):
                continue
            if f >= 0:
                items = h.field_link_clusters[f][x_idx]  # (C, M) clusters, -1 padded
                valid = items >= 0
                rows = np.broadcast_to(b_idx[:, None], items.shape)[valid]
                it = items[valid]
                value = self.fields[f]._lookup(cpos[rows, it]) - self.cluster_radius[it]
                slack = st.field_slack[f]
            else:
                items = h.link_pair_table[x_idx]  # (C, M) indices into pairs, -1 padded
                valid = items >= 0
                rows = np.broadcast_to(b_idx[:, None], items.shape)[valid]
                it = items[valid]
                ci, cj = self.pairs[it, 0], self.pairs[it, 1]
                value = (vector_norms(cpos[rows, ci] - cpos[rows, cj])
                         - self.cluster_radius[ci] - self.cluster_radius[cj])
            near = value < self.margin
            np.minimum.at(best, rows[~near], value[~near])
            cands.append((f, rows[near], it[near], value[near] - slack))

        # Spheres (and the exact stage): first each configuration's lowest bound, then what may still matter.
        if cands:
            bound = np.concatenate([c[3] for c in cands])
            rows_all = np.concatenate([c[1] for c in cands])
            order = np.lexsort((bound, rows_all))
            first = np.zeros(len(bound), dtype=bool)
            if len(order):
                head = np.ones(len(order), dtype=bool)
                head[1:] = rows_all[order[1:]] != rows_all[order[:-1]]
                first[order[head]] = True
            cap = _cap(best, floor)
            first &= bound < cap[rows_all]
            done = first.copy()
            for select in (first, None):
                if select is None:
                    cap = _cap(best, floor)
                    select = ~done & (bound < cap[rows_all])
                start = 0
                for f, rows, it, _ in cands:
                    part = select[start: start + len(rows)]
                    start += len(rows)
                    if not np.any(part):
                        continue
                    r, k = rows[part], it[part]
                    fine = (self._fine_field(frames, spos, cpos, f, r, k, _cap(best, floor)[r]) if f >= 0
                            else self._fine_pairs(frames, spos, cpos, r, self.pairs[k, 0], self.pairs[k, 1],
                                                  _cap(best, floor)[r]))
                    np.minimum.at(best, r, fine)
        return CollisionResult(best < 0.0, best)

    def _link_bounds(self, fld: DistanceField, lpos: FloatArray, links: np.ndarray, still: list[bool]) -> FloatArray:
        """Return (B, len(links)) the links' bounding clearances to a field; those of arms held still once."""
        h = self._hierarchy
        B = lpos.shape[0]
        fixed = np.array([still[a] for a in h.link_arm[links]], dtype=bool)
        if B == 1 or not np.any(fixed):
            return fld._lookup(lpos[:, links].reshape(-1, 3)).reshape(B, -1) - h.link_radius[links]
        out = np.empty((B, len(links)))
        lf, lm = links[fixed], links[~fixed]
        # The lookup is per point: the first row's values are every row's where the arm is still.
        out[:, fixed] = fld._lookup(lpos[0, lf]) - h.link_radius[lf]
        if len(lm):
            out[:, ~fixed] = fld._lookup(lpos[:, lm].reshape(-1, 3)).reshape(B, -1) - h.link_radius[lm]
        return out

    @functools.cached_property
    def _static(self) -> _Static:
        """Per-cluster primitive arrays and the fields' interpolation slack, for the fast path."""
        G = len(self.cluster_arm)
        have = len(self.cluster_shapes) == G
        types = np.array([s[0] for s in self.cluster_shapes], dtype=np.int64) if have else np.full(G, -1)
        sizes = (np.array([s[1][:3] for s in self.cluster_shapes]).reshape(-1, 3) if have else np.zeros((G, 3)))
        T = np.array([s[2] for s in self.cluster_shapes]).reshape(-1, 4, 4) if have else np.zeros((G, 4, 4))
        # Trilinear interpolation of a 1-Lipschitz distance departs from it by at most the mean corner
        # distance, <= sqrt(3)/2 voxel (Jensen), plus float32 storage; rasterised fields (EDT) have no
        # such bound with the exact values, so nothing is skipped against them.
        slack = np.array([np.inf if fld.rasterised else 0.5 * math.sqrt(3.0) * fld.voxel_size + 1e-6
                          for fld in self.fields])
        h = self._hierarchy
        maps = (self._position_map(h.link_arm, h.link_link, h.link_center),
                self._position_map(self.cluster_arm, self.cluster_link, self.cluster_center),
                self._position_map(self.sphere_arm, self.sphere_link, self.sphere_center))
        return _Static(types, sizes, T, slack, maps)

    def _position_map(self, arm: np.ndarray, link: np.ndarray, local: FloatArray) -> FloatArray:
        """Return M (sum of links * 4, k) with ``_frame_rows(frames) @ M`` (B, 3, k) giving the points.

        Each point's homogeneous local coordinates sit in the four rows of its arm's link: one matrix
        product moves every point of a batch (instead of gathering a 4x4 frame per point).
        """
        offsets = np.cumsum([0] + [4 * len(k.link_names) for k in self.arms.values()])
        M = np.zeros((int(offsets[-1]), len(arm)))
        for col in range(len(arm)):
            row = int(offsets[arm[col]]) + 4 * int(link[col])
            M[row: row + 4, col] = (*local[col], 1.0)
        return M

    @staticmethod
    def _frame_rows(frames: list[FloatArray]) -> FloatArray:
        """Return (B, 3, sum of links * 4): the top three rows of every link frame of every arm, side by side."""
        B = frames[0].shape[0]
        return np.concatenate([F[:, :, :3, :].transpose(0, 2, 1, 3).reshape(B, 3, -1) for F in frames], axis=2)

    def _poses_fast(self, frames: list[FloatArray], b_idx: np.ndarray, clusters: np.ndarray) -> FloatArray:
        """Return (C, 4, 4) base-frame poses of the clusters' primitives."""
        out = np.empty((len(b_idx), 4, 4))
        T_link_geom = self._static.T_link_geom[clusters]
        for a, F in enumerate(frames):
            sel = self.cluster_arm[clusters] == a
            if np.any(sel):
                out[sel] = F[b_idx[sel], self.cluster_link[clusters[sel]]] @ T_link_geom[sel]
        return out

    def _gather(self, spos: FloatArray, b_idx: np.ndarray, clusters: np.ndarray,
                pad: float) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """Return member sphere centres (C, K, 3) (padding at ``pad``), radii (C, K) (padding 0), valid (C, K)."""
        table = self.cluster_members[clusters]
        valid = table >= 0
        safe = np.where(valid, table, 0)
        pos = spos[b_idx[:, None], safe]
        pos[~valid] = pad
        rad = np.where(valid, self.sphere_radius[safe], 0.0)
        return pos, rad, valid

    def _fine_field(self, frames: list[FloatArray], spos: FloatArray, cpos: FloatArray, f: int, b_idx: np.ndarray,
                    clusters: np.ndarray, cap: FloatArray) -> FloatArray:
        """Return (C,) what the reference refines (config, cluster) field candidates to, where below ``cap`` (C,).

        Where the reference's value is at or above the cap, the value returned is too: a shape whose
        spheres' gap to it is at or above the cap is left out of the exact stage (its exact gap is no
        smaller than its spheres'), and so is one the cluster's bounding sphere is not below the cap against:
        a shape's signed distance at a point is at least the point's distance to the centre of a ball
        holding the shape, less its radius (a half-space: the point's height above it).
        """
        fld = self.fields[f]
        pos, rad, valid = self._gather(spos, b_idx, clusters, 0.0)
        exact = self.narrowphase and bool(self.cluster_shapes) and bool(fld.shapes) and not fld.rasterised
        if fld.rasterised or not fld.shapes:
            gap = np.full(valid.shape, np.inf)
            gap[valid] = fld.exact_distance(pos[valid]) - rad[valid]
            return gap.min(axis=1)
        # Per shape, the spheres' smallest gap (their minimum over the shapes is the reference's value);
        # +inf where the cluster's bounding sphere is not below the cap against the shape's (see _shape_bounds).
        level = np.full((len(b_idx), len(fld.shapes)), np.inf)
        centre, reach = cpos[b_idx, clusters], self.cluster_radius[clusters]
        for k, (stype, ssize, sT) in enumerate(fld.shapes):
            if stype == _PLANE:
                bound = (centre - sT[:3, 3]) @ sT[:3, 2] - reach
            else:
                bound = vector_norms(centre - sT[:3, 3]) - reach - _shape_radius(stype, ssize)
            rows = np.flatnonzero(bound - _PAIR_SLACK < cap)
            if not len(rows):
                continue
            v = valid[rows]
            g = np.full(v.shape, np.inf)
            g[v] = geom_signed_distance(stype, ssize, (pos[rows][v] - sT[:3, 3]) @ sT[:3, :3]) - rad[rows][v]
            level[rows, k] = g.min(axis=1)
        value = level.min(axis=1)
        if not exact:
            return value
        todo = np.flatnonzero((value < 0.0) & (value < cap))
        if not len(todo):
            return value
        st = self._static
        b, c = b_idx[todo], clusters[todo]
        T_all, types_all, sizes_all = self._poses_fast(frames, b, c), st.types[c], st.sizes[c]
        best = np.full(len(todo), np.inf)
        for k, (stype, ssize, sT) in enumerate(fld.shapes):
            per = level[todo, k].copy()  # the spheres' gap: kept where no exact rule applies, or it cannot matter
            need = per < cap[todo]
            T, types, sizes = T_all[need], types_all[need], sizes_all[need]
            sub = np.full(int(need.sum()), np.nan)  # NaN: no exact rule for this combination
            line = (types == _SPHERE) | (types == _CAPSULE)
            box = types == _BOX
            if np.any(line) and stype in (_BOX, _SPHERE, _CAPSULE, _CYLINDER, _PLANE):
                n = int(line.sum())
                sub[line] = _segment_clearance_fast(T[line], sizes[line], types[line], stype, _rows(sT, n),
                                                    _rows(ssize[:3], n))
            if np.any(box):
                n = int(box.sum())
                if stype == _PLANE:
                    sub[box] = _box_plane_clearance(T[box], sizes[box], sT)
                elif stype == _BOX:
                    overlap = _boxes_overlap(T[box], sizes[box], _rows(sT, n), _rows(ssize[:3], n))
                    sub[box] = np.where(overlap, -np.inf, 0.0)
                elif stype in (_SPHERE, _CAPSULE):
                    sub[box] = _segment_clearance_fast(_rows(sT, n), _rows(ssize[:3], n), np.full(n, stype), _BOX,
                                                       T[box], sizes[box])
            ruled = np.isfinite(sub)  # -inf (boxes overlap) and NaN (no rule) keep the spheres' gap
            per[np.flatnonzero(need)[ruled]] = sub[ruled]
            best = np.minimum(best, per)
        value = value.copy()
        value[todo] = best
        return value

    def _fine_pairs(self, frames: list[FloatArray], spos: FloatArray, cpos: FloatArray, b_idx: np.ndarray,
                    ci: np.ndarray, cj: np.ndarray, cap: FloatArray) -> FloatArray:
        """Return (C,) what the reference refines (config, cluster pair) candidates to, where below ``cap`` (C,).

        Where the reference's value is at or above the cap, the value returned is too (not necessarily
        the same): only sphere pairs whose spheres both come below the cap against the other cluster's
        bounding sphere are measured (a lower bound of the pair's gap, as the sphere lies within it).
        """
        ti_, tj_ = self.cluster_members[ci], self.cluster_members[cj]  # (C, K) sphere indices, -1 padded
        vi, vj = ti_ >= 0, tj_ >= 0
        si_, sj_ = np.where(vi, ti_, 0), np.where(vj, tj_, 0)
        rows = b_idx[:, None]
        pi, pj = spos[rows, si_], spos[rows, sj_]  # (C, K, 3)
        ri, rj = self.sphere_radius[si_], self.sphere_radius[sj_]
        bi = vector_norms(pi - cpos[b_idx, cj][:, None]) - ri - self.cluster_radius[cj][:, None]
        bj = vector_norms(pj - cpos[b_idx, ci][:, None]) - rj - self.cluster_radius[ci][:, None]
        keep_i = vi & (bi - _PAIR_SLACK < cap[:, None])
        keep_j = vj & (bj - _PAIR_SLACK < cap[:, None])
        c, a, b = np.nonzero(keep_i[:, :, None] & keep_j[:, None, :])
        out = np.full(len(b_idx), np.inf)
        if len(c):
            d = vector_norms(pi[c, a] - pj[c, b]) - ri[c, a] - rj[c, b]
            starts = np.concatenate([[0], np.flatnonzero(np.diff(c)) + 1])
            out[c[starts]] = np.minimum.reduceat(d, starts)
        if not (self.narrowphase and self.cluster_shapes):
            return out
        todo = np.flatnonzero((out < 0.0) & (out < cap))
        if not len(todo):
            return out
        st = self._static
        b, i, j = b_idx[todo], ci[todo], cj[todo]
        Ti, Tj = self._poses_fast(frames, b, i), self._poses_fast(frames, b, j)
        ti, tj, si, sj = st.types[i], st.types[j], st.sizes[i], st.sizes[j]
        value = out[todo]
        res = value.copy()
        line_i = (ti == _SPHERE) | (ti == _CAPSULE)
        line_j = (tj == _SPHERE) | (tj == _CAPSULE)
        solid = np.isin(tj, (_BOX, _SPHERE, _CAPSULE, _CYLINDER))
        solid_i = np.isin(ti, (_BOX, _SPHERE, _CAPSULE, _CYLINDER))
        for other in (_BOX, _SPHERE, _CAPSULE, _CYLINDER):
            sel = line_i & (tj == other)
            if np.any(sel):
                res[sel] = _segment_clearance_fast(Ti[sel], si[sel], ti[sel], other, Tj[sel], sj[sel])
            sel = ~line_i & line_j & (ti == other) & solid_i
            if np.any(sel):
                res[sel] = _segment_clearance_fast(Tj[sel], sj[sel], tj[sel], other, Ti[sel], si[sel])
        boxes = (ti == _BOX) & (tj == _BOX) & solid
        if np.any(boxes):
            apart = ~_boxes_overlap(Ti[boxes], si[boxes], Tj[boxes], sj[boxes])
            res[boxes] = np.where(apart, 0.0, value[boxes])
        out[todo] = res
        return out

    # ---------------------------------------------------------------------------------- exact stage
    #
    # The spheres are conservative: a sphere-level clearance >= 0 is final. Below 0 the geoms may still
    # be apart by up to the cover tolerance; there the primitives' exact geometry decides: a sphere or
    # capsule (a segment with a radius) against any convex primitive by minimising the primitive's
    # signed distance along the segment (convex in the segment parameter), a box against a box by the
    # separating-axis test, a box against a half-space by its corners. Other combinations keep the
    # sphere-level value.

    def _geom_poses(self, frames: list[FloatArray], b_idx: np.ndarray, clusters: np.ndarray) -> FloatArray:
        """Return (C, 4, 4) base-frame poses of the clusters' primitives."""
        out = np.empty((len(b_idx), 4, 4))
        T_link_geom = np.array([self.cluster_shapes[c][2] for c in clusters]).reshape(-1, 4, 4)
        for a, F in enumerate(frames):
            sel = self.cluster_arm[clusters] == a
            if np.any(sel):
                out[sel] = F[b_idx[sel], self.cluster_link[clusters[sel]]] @ T_link_geom[sel]
        return out

    def _exact_field(self, frames: list[FloatArray], fld: DistanceField, b_idx: np.ndarray, clusters: np.ndarray,
                     value: FloatArray) -> FloatArray:
        if not (self.narrowphase and self.cluster_shapes and fld.shapes and not fld.rasterised):
            return value
        todo = np.flatnonzero(value < 0.0)
        if not len(todo):
            return value
        b, c = b_idx[todo], clusters[todo]
        T = self._geom_poses(frames, b, c)
        types = np.array([self.cluster_shapes[k][0] for k in c])
        sizes = np.array([self.cluster_shapes[k][1][:3] for k in c]).reshape(-1, 3)
        best = np.full(len(todo), np.inf)
        for stype, ssize, sT in fld.shapes:
            per = np.full(len(todo), np.nan)  # NaN: no exact rule for this combination
            line = (types == _SPHERE) | (types == _CAPSULE)
            n_line = int(line.sum())
            if n_line and stype in (_BOX, _SPHERE, _CAPSULE, _CYLINDER, _PLANE):
                per[line] = _segment_clearance(T[line], sizes[line], types[line], stype,
                                               _rows(sT, n_line), _rows(ssize[:3], n_line))
            box = types == _BOX
            n_box = int(box.sum())
            if n_box:
                if stype == _PLANE:
                    per[box] = _box_plane_clearance(T[box], sizes[box], sT)
                elif stype == _BOX:
                    overlap = _boxes_overlap(T[box], sizes[box], _rows(sT, n_box), _rows(ssize[:3], n_box))
                    per[box] = np.where(overlap, -np.inf, 0.0)
                elif stype in (_SPHERE, _CAPSULE):
                    per[box] = _segment_clearance(_rows(sT, n_box), _rows(ssize[:3], n_box),
                                                  np.full(n_box, stype), _BOX, T[box], sizes[box])
            # -inf (boxes overlap) and NaN (no rule) fall back to the spheres against this shape.
            fallback = ~np.isfinite(per)
            if np.any(fallback):
                per[fallback] = self._spheres_vs_shape(frames, b[fallback], c[fallback], stype, ssize, sT)
            best = np.minimum(best, per)
        out = value.copy()
        out[todo] = best
        return out

    def _spheres_vs_shape(self, frames: list[FloatArray], b_idx: np.ndarray, clusters: np.ndarray, stype: int,
                          ssize: FloatArray, sT: FloatArray) -> FloatArray:
        table = self.cluster_members[clusters]
        valid = table >= 0
        rows = np.broadcast_to(b_idx[:, None], table.shape)[valid]
        sph = table[valid]
        pos = self._positions(frames, self.sphere_arm[sph], self.sphere_link[sph], self.sphere_center[sph], rows)
        gap = np.full(table.shape, np.inf)
        gap[valid] = geom_signed_distance(stype, ssize, (pos - sT[:3, 3]) @ sT[:3, :3]) - self.sphere_radius[sph]
        return gap.min(axis=1)

    def _exact_pairs(self, frames: list[FloatArray], b_idx: np.ndarray, ci: np.ndarray, cj: np.ndarray,
                     value: FloatArray) -> FloatArray:
        if not (self.narrowphase and self.cluster_shapes):
            return value
        todo = np.flatnonzero(value < 0.0)
        if not len(todo):
            return value
        b, i, j = b_idx[todo], ci[todo], cj[todo]
        Ti, Tj = self._geom_poses(frames, b, i), self._geom_poses(frames, b, j)
        ti = np.array([self.cluster_shapes[k][0] for k in i])
        tj = np.array([self.cluster_shapes[k][0] for k in j])
        si = np.array([self.cluster_shapes[k][1][:3] for k in i]).reshape(-1, 3)
        sj = np.array([self.cluster_shapes[k][1][:3] for k in j]).reshape(-1, 3)
        out = value.copy()
        line_i = (ti == _SPHERE) | (ti == _CAPSULE)
        line_j = (tj == _SPHERE) | (tj == _CAPSULE)
        solid = np.isin(tj, (_BOX, _SPHERE, _CAPSULE, _CYLINDER))
        solid_i = np.isin(ti, (_BOX, _SPHERE, _CAPSULE, _CYLINDER))
        for other in (_BOX, _SPHERE, _CAPSULE, _CYLINDER):
            sel = line_i & (tj == other)
            if np.any(sel):
                out[todo[sel]] = _segment_clearance(Ti[sel], si[sel], ti[sel], other, Tj[sel], sj[sel])
            sel = ~line_i & line_j & (ti == other) & solid_i
            if np.any(sel):
                out[todo[sel]] = _segment_clearance(Tj[sel], sj[sel], tj[sel], other, Ti[sel], si[sel])
        boxes = (ti == _BOX) & (tj == _BOX) & solid
        if np.any(boxes):
            apart = ~_boxes_overlap(Ti[boxes], si[boxes], Tj[boxes], sj[boxes])
            out[todo[boxes]] = np.where(apart, 0.0, value[todo[boxes]])
        return out

    def _cluster_field(self, frames: list[FloatArray], fld: DistanceField, b_idx: np.ndarray,
                       clusters: np.ndarray) -> FloatArray:
        """Return per (config, cluster) candidate the smallest sphere clearance against the field."""
        table = self.cluster_members[clusters]
        valid = table >= 0
        rows = np.broadcast_to(b_idx[:, None], table.shape)[valid]
        s = table[valid]
        pos = self._positions(frames, self.sphere_arm[s], self.sphere_link[s], self.sphere_center[s], rows)
        gap = np.full(table.shape, np.inf)
        gap[valid] = fld.exact_distance(pos) - self.sphere_radius[s]
        return gap.min(axis=1)

    def _cluster_pairs(self, frames: list[FloatArray], b_idx: np.ndarray, ci: np.ndarray,
                       cj: np.ndarray) -> FloatArray:
        """Return per (config, cluster pair) candidate the smallest sphere-sphere clearance."""
        def world(clusters: np.ndarray, far: float) -> tuple[FloatArray, FloatArray]:
            table = self.cluster_members[clusters]
            valid = table >= 0
            rows = np.broadcast_to(b_idx[:, None], table.shape)[valid]
            s = table[valid]
            pos = np.full(table.shape + (3,), far)  # padding: far away, and far from the other side's
            pos[valid] = self._positions(frames, self.sphere_arm[s], self.sphere_link[s], self.sphere_center[s],
                                         rows)
            rad = np.zeros(table.shape)
            rad[valid] = self.sphere_radius[s]
            return pos, rad

        pi, ri = world(ci, 1e6)
        pj, rj = world(cj, -1e6)
        d = np.linalg.norm(pi[:, :, None] - pj[:, None], axis=3) - ri[:, :, None] - rj[:, None]
        return d.reshape(len(b_idx), -1).min(axis=1)


def never_colliding_pairs(
    model: mujoco.MjModel, arms: Mapping[str, ArmKinematics], rng: np.random.Generator, *,
    samples: int = 2000, qpos: object | None = None,
) -> set[tuple[str, str]]:
    """Return geom-name pairs MuJoCo lets collide but that never touch over random arm configurations.

    The "never in collision" pass of MoveIt's setup assistant, for pairs within one arm (its links
    and hand): pairs such as a shoulder ball and the upper arm that sit a few millimetres apart in
    every configuration would otherwise be reported by any conservative sphere cover. Pairs of
    different arms and pairs with the static world are never returned: those do collide, if rarely.
    """
    data = mujoco.MjData(model)
    base = np.asarray(model.qpos0 if qpos is None else check_array("qpos", qpos, (model.nq,)), dtype=np.float64)
    adr = {name: [int(model.joint(j).qposadr[0]) for j in kin.joint_names] for name, kin in arms.items()}
    touched: set[tuple[int, int]] = set()
    for _ in range(samples):
        data.qpos[:] = base
        for name, kin in arms.items():
            data.qpos[adr[name]] = kin.random_configurations(1, rng)[0]
        mujoco.mj_kinematics(model, data)  # the contact pass needs poses only
        mujoco.mj_collision(model, data)
        n = data.ncon
        if n:
            dist = data.contact.dist[:n]
            g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
            for a, b in zip(g1[dist < 0], g2[dist < 0]):
                touched.add((min(int(a), int(b)), max(int(a), int(b))))
    arm_of_body: dict[int, str] = {}
    for name, kin in arms.items():
        roots = [_body_id(model, link) for link, j in zip(kin.link_names, kin._link_joint) if j >= 0]
        for b in range(model.nbody):
            x = b
            while x not in roots and x != 0:
                x = int(model.body_parentid[x])
            if x != 0:
                arm_of_body[b] = name
    out = set()
    geoms = [g for g in range(model.ngeom) if (model.geom_contype[g] or model.geom_conaffinity[g])
             and int(model.geom_bodyid[g]) in arm_of_body]
    for x in range(len(geoms)):
        for y in range(x + 1, len(geoms)):
            a, b = geoms[x], geoms[y]
            same_arm = arm_of_body[int(model.geom_bodyid[a])] == arm_of_body[int(model.geom_bodyid[b])]
            if same_arm and mujoco_may_collide(model, a, b) and (a, b) not in touched:
                out.add((mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, a) or f"geom{a}",
                         mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, b) or f"geom{b}"))
    return out


def _rows(a: FloatArray, n: int) -> FloatArray:
    return np.broadcast_to(a, (n, *np.shape(a)))


def _translation(p: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _segment_clearance(T_line: FloatArray, size_line: FloatArray, type_line: np.ndarray, other_type: int,
                       T_other: FloatArray, size_other: FloatArray) -> FloatArray:
    """Return (C,) exact clearances of spheres/capsules (poses T_line (C, 4, 4)) to convex primitives.

    The other primitives all have type ``other_type``, poses T_other (C, 4, 4), sizes (C, 3). Their
    signed distance is convex, so its minimum along the segment is found by ternary search;
    subtracting the radius gives the capsule's clearance.
    """
    radius = size_line[:, 0]
    half = np.where(type_line == _CAPSULE, size_line[:, 1], 0.0)
    centre, axis = T_line[:, :3, 3], T_line[:, :3, 2]
    R_o, t_o = T_other[:, :3, :3], T_other[:, :3, 3]

    def sdf(t: FloatArray) -> FloatArray:
        p = centre + t[:, None] * axis
        return _sdf_rows(other_type, size_other, np.einsum("cij,ci->cj", R_o, p - t_o))

    lo, hi = -half, half.copy()
    for _ in range(40):  # (2/3)^40 ~ 1e-7 of the segment
        m1 = lo + (hi - lo) / 3.0
        m2 = hi - (hi - lo) / 3.0
        left = sdf(m1) < sdf(m2)
        hi = np.where(left, m2, hi)
        lo = np.where(left, lo, m1)
    return sdf(0.5 * (lo + hi)) - radius


def _segment_clearance_fast(T_line: FloatArray, size_line: FloatArray, type_line: np.ndarray, other_type: int,
                            T_other: FloatArray, size_other: FloatArray) -> FloatArray:
    """Return what :func:`_segment_clearance` returns, with the segment in the other primitive's frame.

    The segment's points are then linear in the parameter (no rotation per step), and both probes of a
    ternary step go through one signed-distance call.
    """
    radius = size_line[:, 0]
    half = np.where(type_line == _CAPSULE, size_line[:, 1], 0.0)
    R_o, t_o = T_other[:, :3, :3], T_other[:, :3, 3]
    centre = np.einsum("cij,ci->cj", R_o, T_line[:, :3, 3] - t_o)
    axis = np.einsum("cij,ci->cj", R_o, T_line[:, :3, 2])
    centre2, axis2, size2 = np.concatenate([centre, centre]), np.concatenate([axis, axis]), \
        np.concatenate([size_other, size_other])
    n = len(centre)
    lo, hi = -half, half.copy()
    for _ in range(40):  # (2/3)^40 ~ 1e-7 of the segment
        third = (hi - lo) / 3.0
        t = np.concatenate([lo + third, hi - third])
        d = _sdf_rows(other_type, size2, centre2 + t[:, None] * axis2)
        left = d[:n] < d[n:]
        hi = np.where(left, t[n:], hi)
        lo = np.where(left, lo, t[:n])
    return _sdf_rows(other_type, size_other, centre + (0.5 * (lo + hi))[:, None] * axis) - radius


def _sdf_rows(gtype: int, sizes: FloatArray, local: FloatArray) -> FloatArray:
    """Signed distances of points (C, 3) (each in its own primitive's frame) to primitives of sizes (C, 3)."""
    p = local
    if gtype == _SPHERE:
        return vector_norms(p) - sizes[:, 0]
    if gtype == _CAPSULE:
        z = np.clip(p[:, 2], -sizes[:, 1], sizes[:, 1])
        return np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2 + (p[:, 2] - z) ** 2) - sizes[:, 0]
    if gtype == _PLANE:
        return p[:, 2].copy()
    if gtype == _CYLINDER:
        q = np.stack([np.hypot(p[:, 0], p[:, 1]) - sizes[:, 0], np.abs(p[:, 2]) - sizes[:, 1]], axis=1)
    else:
        q = np.abs(p) - sizes
    return vector_norms(np.maximum(q, 0.0)) + np.minimum(np.max(q, axis=1), 0.0)


def _box_plane_clearance(T_box: FloatArray, half: FloatArray, T_plane: FloatArray) -> FloatArray:
    """Return (C,) the lowest corner's height above a plane (its z = 0, normal +z) for boxes (C, 4, 4)."""
    n = T_plane[:3, 2]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    corners = T_box[:, None, :3, 3] + np.einsum("cij,ckj->cki", T_box[:, :3, :3], signs[None] * half[:, None, :])
    return ((corners - T_plane[:3, 3]) @ n).min(axis=1)


def _boxes_overlap(Ta: FloatArray, ha: FloatArray, Tb: FloatArray, hb: FloatArray) -> np.ndarray:
    """Return (C,) bool: boxes (poses (C, 4, 4), half extents (C, 3)) intersect (separating-axis test)."""
    A, B = Ta[:, :3, :3], Tb[:, :3, :3]
    d = Tb[:, :3, 3] - Ta[:, :3, 3]
    axes = [A[:, :, k] for k in range(3)] + [B[:, :, k] for k in range(3)]
    axes += [np.cross(A[:, :, i], B[:, :, j]) for i in range(3) for j in range(3)]
    overlap = np.ones(len(Ta), dtype=bool)
    for L in axes:
        norm = vector_norms(L)
        ok = norm > 1e-9  # parallel edges give no axis
        Ln = L / np.where(ok, norm, 1.0)[:, None]
        ra = np.sum(ha * np.abs(np.einsum("cij,ci->cj", A, Ln)), axis=1)
        rb = np.sum(hb * np.abs(np.einsum("cij,ci->cj", B, Ln)), axis=1)
        separated = np.abs(np.sum(d * Ln, axis=1)) > ra + rb
        overlap &= ~(ok & separated)
    return overlap


def _chunks(points: FloatArray, size: int) -> list[np.ndarray]:
    """Split point indices into spatially coherent chunks of at most ``size`` (recursive median cuts)."""
    idx = np.arange(len(points))
    out: list[np.ndarray] = []
    stack = [idx]
    while stack:
        part = stack.pop()
        if len(part) <= size:
            out.append(part)
            continue
        pts = points[part]
        axis = int(np.argmax(pts.max(axis=0) - pts.min(axis=0)))
        order = part[np.argsort(pts[:, axis], kind="stable")]
        half = len(order) // 2
        stack += [order[:half], order[half:]]
    return out


def _reach_bounds(arms: Mapping[str, ArmKinematics], *, margin: float) -> FloatArray:
    pts = []
    for kin in arms.values():
        q = kin.random_configurations(512, np.random.default_rng(0))
        frames = kin.link_frames(q)
        pts.append(frames[:, :, :3, 3].reshape(-1, 3))
        pts.append(kin.forward(q)[:, :3, 3])
    allp = np.concatenate(pts)
    return np.array([allp.min(axis=0) - margin, allp.max(axis=0) + margin])


def _body_id(model: mujoco.MjModel, name: str) -> int:
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if b < 0:
        raise UnknownNameError(f"body '{name}'", expected="a body of the model")
    return int(b)
