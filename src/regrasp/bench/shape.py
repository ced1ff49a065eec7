"""Shape-space registration on rendered single views of held-out instances, against a rigid baseline.

Each held-out instance (a test seed of the category, or an annotated mesh of ``--instances DIR``) lies on
its side on the table in front of the head camera (about 0.8 m away); the depth image is rendered, given
Kinect-v2-like noise, and back-projected; only the instance's own pixels are kept (the segmentation that
perception would give). The coarse pose handed to the registration is the true one perturbed by a random
rotation up to ``max_angle_deg`` and a translation up to ``max_shift_m``. Reported per method: chamfer
distance of the fitted mesh to the true full mesh (symmetric, mean of both directions), the error of the
warped functional grasp against the instance's own, and the registration time. ``baseline_rigid`` fits
the undeformed canonical model rigidly (no latent code, no scale) from the same start.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import trimesh
from scipy.spatial.transform import Rotation

from regrasp.bench.common import percentile
from regrasp.config import option

DESCRIPTION = "shape-space registration of rendered partial views: chamfer, functional grasp error, time"


@dataclass(frozen=True)
class Config:
    category: str = option("spray_bottle", "Category whose shape space is evaluated.")
    instances: str | None = option(None, "Folder of annotated meshes to use instead of generated test seeds.")
    n_instances: int = option(10, "Held-out (test-seed) instances.")
    seed: int = option(100, "First test seed; instance i uses seed + i.")
    max_angle_deg: float = option(20.0, "Largest rotation error of the coarse pose.")
    max_shift_m: float = option(0.03, "Largest translation error of the coarse pose.")
    distance_m: float = option(0.8, "Camera to object distance.")
    threads: int = option(1, "BLAS threads during the benchmark (1: the pipeline's setting, a fair 1-core time).")


class View(NamedTuple):
    """A simulated single view: world points of the object, its true pose and the camera."""

    points_world: npt.NDArray[np.float64]
    T_world_obj: npt.NDArray[np.float64]
    T_world_cam: npt.NDArray[np.float64]


def render_view(mesh: trimesh.Trimesh, rng: np.random.Generator, *, distance_m: float = 0.8) -> View:
    """Return a noisy rendered depth view of ``mesh`` lying on its side on a table ``distance_m`` from the camera."""
    from regrasp.geometry.pointcloud import depth_to_points
    from regrasp.perception.noise import apply_depth_noise
    from regrasp.perception.synth import DEFAULT_HEAD_CAMERA
    from regrasp.sim.render import MeshRenderer, RenderMesh

    cam = DEFAULT_HEAD_CAMERA
    T_world_cam = cam.T_world_cam()
    # A table point at distance_m along the optical axis' ground projection, below the camera.
    eye = T_world_cam[:3, 3]
    drop = eye[2] - cam.table_height
    reach = math.sqrt(max(distance_m**2 - drop**2, 0.05**2))
    xy = eye[:2] + reach * np.array([1.0, 0.0]) + rng.uniform(-0.05, 0.05, 2)
    yaw, roll = rng.uniform(-math.pi / 4, math.pi / 4), rng.uniform(-math.pi, math.pi)
    R = (Rotation.from_euler("z", yaw).as_matrix() @ Rotation.from_euler("y", 90, degrees=True).as_matrix()
         @ Rotation.from_euler("z", roll).as_matrix())
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [xy[0], xy[1], cam.table_height - float((mesh.vertices @ R.T)[:, 2].min()) + 1e-4]
    # Aim the camera at the object, as the head would.
    from regrasp.sim.render import look_at

    centre = T[:3, :3] @ mesh.bounds.mean(axis=0) + T[:3, 3]
    T_world_cam = look_at(eye, centre)
    with MeshRenderer(cam.intrinsics, meshes=[RenderMesh(mesh, T)]) as renderer:
        result = renderer.render(T_world_cam, rgb=False)
    depth = apply_depth_noise(result.depth, cam.intrinsics, rng)
    pts_cam = depth_to_points(depth, cam.intrinsics, mask=result.segmentation == 0)
    return View(pts_cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3], T, np.asarray(T_world_cam, dtype=np.float64))


def perturb(
    T: npt.NDArray[np.float64], rng: np.random.Generator, max_angle_deg: float, max_shift_m: float
) -> npt.NDArray[np.float64]:
    """Return ``T`` moved by a random rotation (about the object's centre) and shift within the bounds."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    shift = rng.normal(size=3)
    shift *= rng.uniform(0, max_shift_m) / np.linalg.norm(shift)
    out = T.copy()
    out[:3, :3] = Rotation.from_rotvec(math.radians(rng.uniform(0, max_angle_deg)) * axis).as_matrix() @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + shift
    return out


def _chamfer_mm(a: trimesh.Trimesh, b: trimesh.Trimesh, rng: np.random.Generator) -> float:
    pa = trimesh.sample.sample_surface(a, 2000, seed=int(rng.integers(2**31)))[0]
    pb = trimesh.sample.sample_surface(b, 2000, seed=int(rng.integers(2**31)))[0]
    return 500.0 * float(b.nearest.on_surface(pa)[1].mean() + a.nearest.on_surface(pb)[1].mean())


def _angle_deg(R: npt.NDArray[np.float64]) -> float:
    return float(np.degrees(Rotation.from_matrix(R).magnitude()))


def _summary(rows: list[dict[str, float]]) -> dict[str, float]:
    col = {k: [r[k] for r in rows] for k in rows[0]}
    return {
        "chamfer_mm_median": float(np.median(col["chamfer_mm"])),
        "func_pos_err_mm_median": float(np.median(col["pos_mm"])),
        "func_pos_err_mm_p90": percentile(col["pos_mm"], 90),
        "func_rot_err_deg_median": float(np.median(col["rot_deg"])),
        "register_s_median": float(np.median(col["seconds"])),
        # CPU time of this process: on a shared machine the wall time also counts the other processes' turns.
        "register_cpu_s_median": float(np.median(col["cpu_seconds"])),
        # Share of fits whose last correspondence update moved the model less than RegistrationConfig.tolerance
        # or changed the cost less than cost_tolerance before outer_iterations ran out (ShapeFit.converged).
        # Most watering-can fits use all 15 updates: allowed 30 / 60, 0.75 / 1.0 of them converge (after 24
        # on average) at the same figures (chamfer 4.42 against 4.48 mm, functional 8.8 against 8.6 mm on
        # ae5a01b): they creep, they do not stop short of a better fit.
        "converged_fraction": float(np.mean(col["converged"])),
    }


def rigid_baseline(space: Any) -> Any:
    """Return ``space`` with every deformation removed: the undeformed canonical model, rigid only."""
    zero = np.zeros_like(space.mean)
    return dataclasses.replace(space, mean=zero, basis=np.zeros((1, zero.size)), explained=np.ones(1),
                               training_codes=np.zeros((space.training_codes.shape[0], 1)))


def run(config: Config) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    # The registration multiplies small matrices: BLAS threads only add synchronisation, and the pipeline
    # runs it on one thread (episode.pipeline), so the timing is measured the same way.
    with threadpool_limits(limits=config.threads, user_api="blas"):
        return _run(config)


def _run(config: Config) -> dict[str, Any]:
    from regrasp.objects import get_category
    from regrasp.shape.registration import RegistrationConfig, register
    from regrasp.shape.space import ShapeSpace, model_mesh

    t0 = time.perf_counter()
    space = ShapeSpace.for_category(config.category)
    build_s = time.perf_counter() - t0
    if config.instances:
        from regrasp.objects import load_instances

        instances = load_instances(config.instances)
    else:
        category = get_category(config.category)
        instances = [category.generate(config.seed + i) for i in range(config.n_instances)]
    baseline = rigid_baseline(space)
    methods = {
        "shape_space": (space, RegistrationConfig()),
        "baseline_rigid": (baseline, RegistrationConfig(estimate_scale=False)),
    }
    rows: dict[str, list[dict[str, float]]] = {name: [] for name in methods}
    per_instance = []
    for i, inst in enumerate(instances):
        rng = np.random.default_rng(config.seed + i)
        mesh = model_mesh(inst)
        view = render_view(mesh, rng, distance_m=config.distance_m)
        T_init = perturb(view.T_world_obj, rng, config.max_angle_deg, config.max_shift_m)
        truth = view.T_world_obj @ inst.T_obj_functional
        true_world = mesh.copy().apply_transform(view.T_world_obj)
        entry: dict[str, Any] = {"id": inst.id, "n_points": int(view.points_world.shape[0])}
        for name, (sp, cfg) in methods.items():
            t, cpu = time.perf_counter(), time.process_time()
            fit = register(sp, view.points_world, T_init, config=cfg, camera_position=view.T_world_cam[:3, 3])
            seconds, cpu_seconds = time.perf_counter() - t, time.process_time() - cpu
            transfer = fit.transfer_functional()
            fitted = fit.mesh.apply_transform(fit.T_world_obj)
            row = {
                "chamfer_mm": _chamfer_mm(fitted, true_world, rng),
                "pos_mm": 1000.0 * float(np.linalg.norm(transfer.T_world_functional[:3, 3] - truth[:3, 3])),
                "rot_deg": _angle_deg(transfer.T_world_functional[:3, :3].T @ truth[:3, :3]),
                "seconds": seconds,
                "cpu_seconds": cpu_seconds,
                "converged": float(fit.converged),
            }
            rows[name].append(row)
            entry[name] = row
        per_instance.append(entry)
    out: dict[str, Any] = {"category": config.category, "n_instances": len(instances),
                           "shape_space_build_s": build_s, "latent_size": space.latent_size,
                           "training_instances": len(space.training_ids),
                           "blas_threads": config.threads, "load_average": list(os.getloadavg())}
    out.update(_summary(rows["shape_space"]))
    out["baseline_rigid"] = _summary(rows["baseline_rigid"])
    out["parameters"] = dataclasses.asdict(config)
    out["per_instance"] = per_instance
    return out
