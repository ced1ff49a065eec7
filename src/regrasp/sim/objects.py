"""An object instance as a MuJoCo free body: convex parts for contacts, mass from volume, a hinged trigger.

MuJoCo collides a mesh geom as its convex hull. The hull of a watering can or a mug closes the handle
opening, and a spray bottle's hull fills the gap between grip and trigger where the index finger
goes, so every collision geom here is one part of an approximate convex decomposition (CoACD,
Wei et al. 2022) of the watertight mesh; the full mesh is added once more as a visual-only geom, so
pictures and rendered depth show the true surface.

Mass and inertia come from the closed mesh (trimesh's volume integrals) at a density, the mass
clamped to a plausible range (a lying spray bottle's solid volume at a plastic-and-liquid density
would be too heavy for a hand when the mesh is large); they are set explicitly on the body, never
inferred from the parts.

The spray bottle's trigger (``ObjectInstance.trigger``) is a child body on a hinge joint at the
part's axis with the instance's range, a return spring with a preload toward its rest stop, and its
own convex parts. MuJoCo does not collide a body with its parent, so trigger and bottle never touch.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import trimesh

from regrasp.errors import ConfigError, MeshError
from regrasp.objects.instance import ObjectInstance
from regrasp.typing import FloatArray

__all__ = [
    "DecompositionConfig",
    "MassProperties",
    "ObjectBodyConfig",
    "ObjectNames",
    "add_object",
    "convex_parts",
    "mass_properties",
]


@dataclass(frozen=True)
class DecompositionConfig:
    """CoACD parameters (see its documentation); the defaults keep a spray bottle under ~2 s on one core.

    Attributes:
        threshold: concavity bound of each part (relative to the mesh size); smaller = more parts.
        max_parts: upper bound on the number of parts (-1: no bound).
        resolution: sampling resolution of CoACD's concavity metric.
        mcts_iterations, mcts_depth: its cut search.
        max_hull_vertices: vertices kept per part's hull (MuJoCo's collision cost grows with them).
        seed: CoACD's random seed (the decomposition is reproducible).
        cache_dir: a folder to keep decompositions in (npz per mesh hash); "" keeps them in memory only.
    """

    threshold: float = 0.05
    max_parts: int = 24
    resolution: int = 1000
    mcts_iterations: int = 60
    mcts_depth: int = 3
    max_hull_vertices: int = 128
    seed: int = 0
    cache_dir: str = ""


_MEMORY_CACHE: dict[str, list[trimesh.Trimesh]] = {}


def _mesh_key(mesh: trimesh.Trimesh, cfg: DecompositionConfig) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(repr((cfg.threshold, cfg.max_parts, cfg.resolution, cfg.mcts_iterations, cfg.mcts_depth,
                   cfg.max_hull_vertices, cfg.seed)).encode())
    return h.hexdigest()[:20]


def _save_parts(path: Path, parts: list[trimesh.Trimesh]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    vertices = np.concatenate([p.vertices for p in parts])
    faces = np.concatenate([p.faces for p in parts])
    counts = np.array([[len(p.vertices), len(p.faces)] for p in parts], dtype=np.int64)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, vertices=vertices, faces=faces, counts=counts)
    tmp.replace(path)


def _load_parts(path: Path) -> list[trimesh.Trimesh] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            vertices, faces, counts = z["vertices"], z["faces"], z["counts"]
    except (OSError, KeyError, ValueError):
        return None
    parts, v0, f0 = [], 0, 0
    for nv, nf in counts:
        parts.append(trimesh.Trimesh(vertices[v0:v0 + nv], faces[f0:f0 + nf], process=False))
        v0, f0 = v0 + int(nv), f0 + int(nf)
    return parts


def _limit_hull(vertices: FloatArray, max_vertices: int) -> trimesh.Trimesh:
    """Convex hull of ``vertices``, thinned to about ``max_vertices`` by farthest-point selection."""
    hull = trimesh.convex.convex_hull(vertices)
    v = np.asarray(hull.vertices)
    if max_vertices > 0 and len(v) > max_vertices:
        chosen = [int(np.argmax(np.linalg.norm(v - v.mean(axis=0), axis=1)))]
        dist = np.linalg.norm(v - v[chosen[0]], axis=1)
        while len(chosen) < max_vertices:
            k = int(np.argmax(dist))
            chosen.append(k)
            dist = np.minimum(dist, np.linalg.norm(v - v[k], axis=1))
        hull = trimesh.convex.convex_hull(v[chosen])
    return hull


def convex_parts(mesh: trimesh.Trimesh, config: DecompositionConfig | None = None) -> list[trimesh.Trimesh]:
    """Return convex hulls whose union approximates the watertight ``mesh`` (object frame), via CoACD.

    Results are cached per mesh (in memory and, with ``config.cache_dir``, on disk).

    Raises:
        MeshError: the mesh is empty or not watertight, or the decomposition yields nothing usable.
    """
    cfg = config or DecompositionConfig()
    if len(mesh.faces) == 0 or not mesh.is_watertight:
        raise MeshError("object mesh", expected="a closed (watertight) mesh with faces",
                        got=f"{len(mesh.faces)} faces, watertight={mesh.is_watertight}")
    key = _mesh_key(mesh, cfg)
    if key in _MEMORY_CACHE:
        return [p.copy() for p in _MEMORY_CACHE[key]]
    disk = Path(cfg.cache_dir) / f"coacd_{key}.npz" if cfg.cache_dir else None
    parts = _load_parts(disk) if disk is not None and disk.exists() else None
    if parts is None:
        import coacd

        coacd.set_log_level("error")
        raw = coacd.run_coacd(
            coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)),
            threshold=cfg.threshold, max_convex_hull=cfg.max_parts, preprocess_mode="off",
            resolution=cfg.resolution, mcts_iterations=cfg.mcts_iterations, mcts_max_depth=cfg.mcts_depth,
            seed=cfg.seed,
        )
        parts = []
        for vertices, _faces in raw:
            v = np.asarray(vertices, dtype=np.float64)
            if len(v) < 4 or np.linalg.matrix_rank(v - v.mean(axis=0), tol=1e-6) < 3:
                continue  # a flat sliver: no volume to collide with
            parts.append(_limit_hull(v, cfg.max_hull_vertices))
        if not parts:
            raise MeshError("convex decomposition", expected="at least one part with volume", got="none")
        if disk is not None:
            _save_parts(disk, parts)
    _MEMORY_CACHE[key] = parts
    return [p.copy() for p in parts]


class MassProperties(NamedTuple):
    """Rigid-body mass properties in the object frame.

    Attributes:
        mass: kg.
        com: (3,) centre of mass.
        inertia: (3, 3) inertia tensor about the centre of mass, object-frame axes.
    """

    mass: float
    com: FloatArray
    inertia: FloatArray


def mass_properties(mesh: trimesh.Trimesh, density: float, *, mass_range: tuple[float, float] = (0.0, np.inf)
                    ) -> MassProperties:
    """Return the mass properties of the closed ``mesh`` filled at ``density`` (kg/m^3).

    The mass is clipped to ``mass_range``; the inertia scales with it (the same shape, a different
    effective density).

    Raises:
        ConfigError: a non-positive density or an empty mass range.
        MeshError: the mesh is not watertight or has no positive volume.
    """
    lo, hi = (float(v) for v in mass_range)
    if not (np.isfinite(density) and density > 0 and 0.0 <= lo <= hi):
        raise ConfigError("mass settings", expected="density > 0 and 0 <= mass_min <= mass_max",
                          got=f"density {density}, mass range {mass_range}")
    if not mesh.is_watertight or not mesh.volume > 0:
        raise MeshError("object mesh", expected="a watertight mesh of positive volume",
                        got=f"watertight={mesh.is_watertight}, volume {mesh.volume:.3g}")
    volume = float(mesh.volume)
    mass = float(np.clip(volume * density, lo, hi))
    # trimesh's moment_inertia is about the centre of mass for unit density.
    inertia = np.asarray(mesh.moment_inertia, dtype=np.float64) * (mass / volume)
    return MassProperties(mass, np.asarray(mesh.center_mass, dtype=np.float64), inertia)


@dataclass(frozen=True)
class ObjectBodyConfig:
    """Physical parameters of the object body (the world's :class:`SimConfig` fills them in).

    Attributes:
        density, mass_range: see :func:`mass_properties`.
        friction: sliding friction of every object contact (the object's geoms take priority over the
            fingers' and the table's, so this value is the one used).
        rolling_friction: m; MuJoCo's rolling friction coefficient of the object's contacts (0: none,
            and 4-dimensional contacts).
        trigger_stiffness: N m/rad of the trigger's return spring; trigger_damping: N m s/rad.
        trigger_preload: rad; the spring's rest angle lies this far beyond the rest stop, so the
            trigger rests on its stop with a torque ``stiffness * preload``.
        trigger_mass_min: kg; a lower bound on the trigger's mass (a few grams of plastic make a stiff
            system with the stiff contacts; the bound keeps it well conditioned).
        rgba, trigger_rgba: colours.
        decomposition: the convex decomposition's parameters.
    """

    density: float = 450.0
    mass_range: tuple[float, float] = (0.15, 0.7)
    friction: float = 0.8
    rolling_friction: float = 0.002
    trigger_stiffness: float = 0.15
    trigger_damping: float = 0.004
    trigger_preload: float = 0.1
    trigger_mass_min: float = 0.01
    rgba: tuple[float, float, float, float] = (0.25, 0.55, 0.85, 1.0)
    trigger_rgba: tuple[float, float, float, float] = (0.95, 0.95, 0.95, 1.0)
    decomposition: DecompositionConfig = DecompositionConfig()


class ObjectNames(NamedTuple):
    """Names of what :func:`add_object` put into the spec."""

    body: str
    joint: str
    geoms: tuple[str, ...]  # every geom of the object, trigger included (collision and visual)
    trigger_body: str | None
    trigger_joint: str | None
    mass: float
    trigger_mass: float


def _mat_to_quat_wxyz(R: FloatArray) -> list[float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return [float(w), float(x), float(y), float(z)]


def _set_inertial(body: Any, props: MassProperties) -> None:
    # Principal axes of the inertia tensor: MuJoCo takes a diagonal inertia in a rotated frame.
    evals, evecs = np.linalg.eigh(0.5 * (props.inertia + props.inertia.T))
    if np.linalg.det(evecs) < 0:
        evecs[:, 0] *= -1.0
    body.explicitinertial = True
    body.mass = props.mass
    body.ipos = props.com.tolist()
    body.iquat = _mat_to_quat_wxyz(evecs)
    body.inertia = np.maximum(evals, 1e-9).tolist()


def _add_mesh_geoms(spec: Any, body: Any, prefix: str, mesh: trimesh.Trimesh, parts: list[trimesh.Trimesh],
                    rgba: tuple[float, ...], friction: float, rolling: float) -> list[str]:
    import mujoco

    # Rolling friction needs MuJoCo's 6-dimensional contacts; without it a lying bottle or mug rolls on
    # and on (and off the table), which plastic on a table does not.
    condim = 6 if rolling > 0 else 4

    names = []
    visual = spec.add_mesh(name=f"{prefix}_visual")
    visual.uservert = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1).tolist()
    visual.userface = np.asarray(mesh.faces, dtype=np.int32).reshape(-1).tolist()
    visual.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # only to place the mesh; no mass from it
    g = body.add_geom(name=f"{prefix}_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{prefix}_visual",
                      rgba=list(rgba), contype=0, conaffinity=0, group=1, density=0.0)
    g.mass = 0.0
    names.append(g.name)
    default_geom = spec.default.geom
    for i, part in enumerate(parts):
        m = spec.add_mesh(name=f"{prefix}_part{i}")
        m.uservert = np.asarray(part.vertices, dtype=np.float64).reshape(-1).tolist()
        m.userface = np.asarray(part.faces, dtype=np.int32).reshape(-1).tolist()
        m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        g = body.add_geom(name=f"{prefix}_part{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{prefix}_part{i}",
                          rgba=[*rgba[:3], 0.35], group=3, condim=condim, priority=1,
                          friction=[friction, 0.01, rolling], density=0.0)
        g.mass = 0.0
        g.solref = list(default_geom.solref)
        g.solimp = list(default_geom.solimp)
        names.append(g.name)
    return names


def add_object(spec: Any, instance: ObjectInstance, T_world_obj: FloatArray, config: ObjectBodyConfig, *,
               name: str = "object") -> ObjectNames:
    """Add ``instance`` to the MuJoCo ``spec`` as a free body at ``T_world_obj``; return what was added.

    The body frame is the object frame. Collision geoms (group 3, hidden in pictures) are the convex
    parts; the full mesh is a visual geom (group 1). The trigger, if any, is body ``<name>_trigger``
    on hinge ``<name>_trigger_hinge``.
    """
    props = mass_properties(instance.mesh, config.density, mass_range=config.mass_range)
    body = spec.worldbody.add_body(name=name, pos=np.asarray(T_world_obj)[:3, 3].tolist(),
                                   quat=_mat_to_quat_wxyz(np.asarray(T_world_obj)[:3, :3]))
    joint = body.add_freejoint(name=f"{name}_free")
    _set_inertial(body, props)
    parts = convex_parts(instance.mesh, config.decomposition)
    geoms = _add_mesh_geoms(spec, body, name, instance.mesh, parts, config.rgba, config.friction,
                            config.rolling_friction)
    trigger_body = trigger_joint = None
    trigger_mass = 0.0
    if instance.trigger is not None:
        part = instance.trigger
        t_props = mass_properties(part.mesh, config.density, mass_range=(config.trigger_mass_min, config.mass_range[1]))
        trigger_mass = t_props.mass
        tb = body.add_body(name=f"{name}_trigger")
        _set_inertial(tb, t_props)
        lo, hi = part.range_rad
        import mujoco

        hinge = tb.add_joint(name=f"{name}_trigger_hinge", type=mujoco.mjtJoint.mjJNT_HINGE,
                             pos=part.hinge_point.tolist(), axis=part.hinge_axis.tolist())
        hinge.range = [lo, hi]
        hinge.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        # MuJoCo's joint stiffness and damping are (linear, nonlinear...) coefficient vectors.
        hinge.stiffness = [config.trigger_stiffness, 0.0, 0.0]
        hinge.springref = lo - config.trigger_preload
        hinge.damping = [config.trigger_damping, 0.0, 0.0]
        # A light part on a soft limit sinks through its stop under the preload: stiffen the limit
        # (time constant 4 ms, two timesteps) and give the hinge some reflected inertia.
        hinge.armature = 1e-4
        hinge.solref_limit = [0.004, 1.0]
        geoms += _add_mesh_geoms(spec, tb, f"{name}_trigger", part.mesh,
                                 convex_parts(part.mesh, config.decomposition), config.trigger_rgba, config.friction,
                                 config.rolling_friction)
        trigger_body, trigger_joint = tb.name, hinge.name
    return ObjectNames(body.name, joint.name, tuple(geoms), trigger_body, trigger_joint, props.mass, trigger_mass)

