"""Rigid ICP on rendered single views of generated instances against their full meshes.

Cases. Case ``i`` takes category ``categories[i % len(categories)]`` and a novel test instance of it
(seed ``instance_seed + i``), renders one depth image (MuJoCo, Kinect v2 colour intrinsics at full
resolution) from a camera 0.6-0.9 m away looking at the object's bounding-box centre (azimuth
uniform within ``azimuth_range_deg`` of the object's +x, the side of its functional part; elevation
10-60 degrees), back-projects the object's pixels with
:func:`regrasp.geometry.depth_to_points`, adds Gaussian depth noise along each ray, keeps a random
``points`` of them and turns ``outlier_fraction`` of those into flying pixels (moved 2-10 cm along
their ray). The target is ``target_points`` surface samples of the full mesh (body and trigger) in the
object frame, prepared once per instance (:class:`RegistrationTarget`, as the pipeline prepares its
canonical model once); the prepared target is not timed, everything per view is.

Two sets of initial guesses on the same views: the object pose is disturbed by a rotation about its
bounding-box centre (uniform random axis, angle uniform in [0, max_rot_deg] for the first set and in
[0, 180] for the second) and a translation of uniform length in [0, max_trans_mm]. The first set runs
:func:`register` (robust schedule), the second :func:`register_multi`; the baseline (plain
point-to-point ICP, k-d tree + SVD, fixed 3 cm pairing, all points) runs on both.

Errors are those of the object pose in the camera frame: rotation angle, and displacement of the
object-frame origin (the centre of the base). No symmetry is factored out: every category has an
asymmetric functional part (nozzle and trigger, spout and handle, mug handle) on its +x side. A mug
seen from behind shows a surface of revolution, whose rotation about its axis no registration can
recover; the default views therefore face the functional side (+-100 degrees of azimuth), as the
pipeline's observation pose does; ``--azimuth-range-deg 180`` measures all-around views.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from regrasp.bench.common import percentile
from regrasp.config import option
from regrasp.errors import RegistrationError
from regrasp.geometry import (
    RegistrationTarget,
    compose,
    depth_to_points,
    icp_point_to_point,
    invert,
    pose_error,
    pose_from_rotvec,
    register,
    register_multi,
)

DESCRIPTION = (
    "rigid ICP on rendered partial noisy views of generated instances vs their full meshes: robust "
    "point-to-plane (30 deg / 3 cm), multi-hypothesis (180 deg), plain point-to-point baseline"
)


@dataclass(frozen=True)
class Config:
    cases: int = option(60, "Views (cases); each set of initial guesses uses all of them.")
    categories: tuple[str, ...] = option(("spray_bottle", "watering_can", "mug"), "Object categories, cycled.")
    instance_seed: int = option(500, "Seed of the first test instance (case i uses instance_seed + i).")
    seed: int = option(0, "Seed of the views, noise and initial errors.")
    azimuth_range_deg: float = option(
        100.0, "Camera azimuth within +- this of the object's +x (its functional side); 180 = all around."
    )
    points: int = option(5000, "Source points kept per view (random subset of the object's pixels).")
    noise_mm: float = option(1.5, "Standard deviation of the Gaussian depth noise (mm).")
    outlier_fraction: float = option(0.01, "Fraction of source points turned into flying pixels.")
    max_rot_deg: float = option(30.0, "Largest initial rotation error of the first set (deg).")
    max_trans_mm: float = option(30.0, "Largest initial translation error of both sets (mm).")
    target_points: int = option(30000, "Surface samples of each full mesh (the target).")
    target_voxel_mm: float = option(3.0, "Voxel of the prepared target (mm).")
    cull: bool = option(True, "Match only target surfaces facing the camera (mesh normals, viewpoint given).")
    method: str = option("plane", "Residual of the robust registration.", choices=("plane", "gicp", "point"))
    num_threads: int = option(1, "Threads for small_gicp (OpenMP threads spin on an oversubscribed machine).")
    repeats: int = option(3, "Timed runs per case and method (median); one warm-up run first.")
    success_rot_deg: float = option(1.0, "A registration succeeds within this rotation error (deg) ...")
    success_trans_mm: float = option(2.0, "... and this translation error (mm).")


@dataclass(frozen=True)
class _Case:
    category: str
    instance: str
    azimuth_deg: float
    elevation_deg: float
    distance_m: float
    n_points: int
    source: np.ndarray
    target: RegistrationTarget
    T_obj_cam: np.ndarray
    T_init_small: np.ndarray
    T_init_large: np.ndarray
    init_small_deg: float
    init_large_deg: float


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def _disturbed(T_obj_cam: np.ndarray, centre: np.ndarray, angle_deg: float, trans_m: float,
               rng: np.random.Generator) -> np.ndarray:
    """Return T_obj_cam with the object estimate turned about ``centre`` by ``angle_deg`` and shifted."""
    R = pose_from_rotvec(np.radians(angle_deg) * _random_unit(rng))
    about = compose(pose_from_rotvec(np.zeros(3), centre), R, pose_from_rotvec(np.zeros(3), -centre))
    return compose(pose_from_rotvec(np.zeros(3), trans_m * _random_unit(rng)), about, T_obj_cam)


def _make_cases(config: Config, rng: np.random.Generator) -> list[_Case]:
    import trimesh

    from regrasp.geometry.camera import CameraIntrinsics
    from regrasp.objects.category import get_category
    from regrasp.sim.render import MeshRenderer, RenderMesh, look_at

    intrinsics = CameraIntrinsics.kinect_v2(scale=1.0)
    cases = []
    for i in range(config.cases):
        category = config.categories[i % len(config.categories)]
        inst = get_category(category).generate(config.instance_seed + i)
        meshes = inst.meshes()
        whole: trimesh.Trimesh = trimesh.util.concatenate(meshes)  # type: ignore[assignment]
        centre = whole.bounds.mean(axis=0)
        az = rng.uniform(-config.azimuth_range_deg, config.azimuth_range_deg)
        el = rng.uniform(10.0, 60.0)
        dist = rng.uniform(0.6, 0.9)
        a, e = np.radians(az), np.radians(el)
        eye = centre + dist * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        T_world_cam = look_at(eye, centre)
        with MeshRenderer(intrinsics, meshes=[RenderMesh(m, np.eye(4)) for m in meshes]) as renderer:
            view = renderer.render(T_world_cam, rgb=False)
        depth = view.depth.astype(np.float64)
        mask = (view.segmentation >= 0) & (depth > 0)
        pts = depth_to_points(depth, intrinsics, mask=mask)
        if len(pts) > config.points:
            pts = pts[rng.choice(len(pts), config.points, replace=False)]
        # Depth noise acts along the ray: scale each point by (z + n) / z.
        z = pts[:, 2]
        pts = pts * ((z + rng.normal(0.0, config.noise_mm / 1000.0, len(z))) / z)[:, None]
        n_out = int(round(config.outlier_fraction * len(pts)))
        if n_out:
            idx = rng.choice(len(pts), n_out, replace=False)
            shift = rng.uniform(0.02, 0.10, n_out) * rng.choice([-1.0, 1.0], n_out)
            pts[idx] *= (1.0 + shift / pts[idx, 2])[:, None]
        samples, faces = trimesh.sample.sample_surface(whole, config.target_points, seed=int(rng.integers(1 << 31)))
        target = RegistrationTarget(
            np.asarray(samples), normals=whole.face_normals[faces] if config.cull else None,
            voxel=config.target_voxel_mm / 1000.0,
        )
        T_obj_cam = T_world_cam  # the object sits at the world origin
        small = rng.uniform(0.0, config.max_rot_deg)
        large = rng.uniform(0.0, 180.0)
        t_small = rng.uniform(0.0, config.max_trans_mm / 1000.0)
        t_large = rng.uniform(0.0, config.max_trans_mm / 1000.0)
        cases.append(_Case(
            category=category, instance=inst.id, azimuth_deg=float(az), elevation_deg=float(el),
            distance_m=float(dist), n_points=len(pts), source=pts, target=target, T_obj_cam=T_obj_cam,
            T_init_small=_disturbed(T_obj_cam, centre, small, t_small, rng),
            T_init_large=_disturbed(T_obj_cam, centre, large, t_large, rng),
            init_small_deg=float(small), init_large_deg=float(large),
        ))
    return cases


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Return (rotation deg, origin displacement mm) of the object pose in the camera frame."""
    err = pose_error(invert(T_est), invert(T_true))
    return err.rot_deg, err.trans_m * 1000.0


def _summary(
    times: list[float], errs: list[tuple[float, float]], cpu_times: list[float], config: Config
) -> dict[str, Any]:
    rot = np.array([e[0] for e in errs])
    trans = np.array([e[1] for e in errs])
    ok = (rot <= config.success_rot_deg) & (trans <= config.success_trans_mm)
    return {
        "median_ms": float(np.median(times) * 1000.0),
        "p90_ms": percentile(np.array(times) * 1000.0, 90),
        "median_cpu_ms": float(np.median(cpu_times) * 1000.0),
        "rot_err_deg_median": float(np.median(rot)),
        "trans_err_mm_median": float(np.median(trans)),
        "rot_err_deg_p90": percentile(rot, 90),
        "trans_err_mm_p90": percentile(trans, 90),
        "success_rate": float(np.mean(ok)),
    }


def run(config: Config) -> dict[str, Any]:
    rng = np.random.default_rng(config.seed)
    t0 = time.perf_counter()
    cases = _make_cases(config, rng)
    t_cases = time.perf_counter() - t0
    threads = int(config.num_threads)
    vp = np.zeros(3) if config.cull else None  # the source is in the camera frame: camera at its origin

    def timed(fn: Any) -> tuple[float, float, Any]:
        """Return (median wall s, median CPU s of this process, result) after one warm-up call."""
        result = fn()
        wall, cpu = [], []
        for _ in range(max(1, config.repeats)):
            t0, c0 = time.perf_counter(), time.process_time()
            result = fn()
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        return float(np.median(wall)), float(np.median(cpu)), result

    runs: dict[str, tuple[list[float], list[tuple[float, float]], list[float]]] = {
        k: ([], [], []) for k in ("robust", "multi", "baseline_small", "baseline_large", "robust_large")
    }
    failures = []
    for c in cases:
        jobs = {
            "robust": lambda c=c: register(c.source, c.target, T_init=c.T_init_small, method=config.method,
                                           num_threads=threads, viewpoint=vp),
            "multi": lambda c=c: register_multi(c.source, c.target, T_init=c.T_init_large, method=config.method,
                                                num_threads=threads, viewpoint=vp),
            "baseline_small": lambda c=c: icp_point_to_point(c.source, c.target.points, T_init=c.T_init_small),
            "baseline_large": lambda c=c: icp_point_to_point(c.source, c.target.points, T_init=c.T_init_large),
            "robust_large": lambda c=c: register(c.source, c.target, T_init=c.T_init_large, method=config.method,
                                                 num_threads=threads, viewpoint=vp),
        }
        for key, fn in jobs.items():
            try:
                seconds, cpu_seconds, res = timed(fn)
                err = _errors(res.T_target_source, c.T_obj_cam)
                fraction = res.inlier_fraction
            except RegistrationError:
                # A registration that gives up (nothing fits) counts as a failure with its time.
                t0, c0 = time.perf_counter(), time.process_time()
                with contextlib.suppress(RegistrationError):
                    fn()
                seconds, cpu_seconds = time.perf_counter() - t0, time.process_time() - c0
                err, fraction = (180.0, float("inf")), 0.0
            runs[key][0].append(seconds)
            runs[key][1].append(err)
            runs[key][2].append(cpu_seconds)
            if key in ("robust", "multi") and not (err[0] <= config.success_rot_deg
                                                  and err[1] <= config.success_trans_mm):
                failures.append({
                    "set": "small" if key == "robust" else "180deg", "category": c.category,
                    "instance": c.instance, "azimuth_deg": round(c.azimuth_deg, 1),
                    "elevation_deg": round(c.elevation_deg, 1),
                    "init_rot_deg": round(c.init_small_deg if key == "robust" else c.init_large_deg, 1),
                    "rot_err_deg": round(err[0], 3), "trans_err_mm": round(err[1], 3),
                    "inlier_fraction": round(fraction, 3),
                })

    robust = _summary(*runs["robust"], config)
    multi = _summary(*runs["multi"], config)
    base_small = _summary(*runs["baseline_small"], config)
    base_large = _summary(*runs["baseline_large"], config)
    robust_large = _summary(*runs["robust_large"], config)
    per_category = {}
    for cat in config.categories:
        idx = [i for i, c in enumerate(cases) if c.category == cat]
        sub = {k: ([v[0][i] for i in idx], [v[1][i] for i in idx], [v[2][i] for i in idx]) for k, v in runs.items()}
        per_category[cat] = {
            "cases": len(idx),
            "success_rate": _summary(*sub["robust"], config)["success_rate"],
            "flip_success_rate": _summary(*sub["multi"], config)["success_rate"],
            "baseline_success_rate": _summary(*sub["baseline_small"], config)["success_rate"],
        }
    return {
        "median_ms": robust["median_ms"],
        "median_cpu_ms": robust["median_cpu_ms"],
        "rot_err_deg_median": robust["rot_err_deg_median"],
        "trans_err_mm_median": robust["trans_err_mm_median"],
        "success_rate": robust["success_rate"],
        "flip_success_rate": multi["success_rate"],
        "flip_median_ms": multi["median_ms"],
        "flip_median_cpu_ms": multi["median_cpu_ms"],
        "flip_rot_err_deg_median": multi["rot_err_deg_median"],
        "flip_trans_err_mm_median": multi["trans_err_mm_median"],
        "details": {"robust_small_set": robust, "multi_180deg_set": multi,
                    "robust_single_on_180deg_set": robust_large},
        "baseline": {
            "median_ms": base_small["median_ms"],
            "median_cpu_ms": base_small["median_cpu_ms"],
            "rot_err_deg_median": base_small["rot_err_deg_median"],
            "trans_err_mm_median": base_small["trans_err_mm_median"],
            "success_rate": base_small["success_rate"],
            "flip_success_rate": base_large["success_rate"],
            "flip_median_ms": base_large["median_ms"],
        },
        "per_category": per_category,
        "cases": len(cases),
        "source_points_median": float(np.median([c.n_points for c in cases])),
        "target_points_median": float(np.median([len(c.target) for c in cases])),
        "success": {"rot_deg": config.success_rot_deg, "trans_mm": config.success_trans_mm},
        "failures": failures,
        "case_generation_s": t_cases,
        "threads": threads,
        "load_average": list(os.getloadavg()),
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()},
        "notes": [
            "Errors: object pose in the camera frame; rotation angle without symmetry reduction, translation "
            "= displacement of the object-frame origin (base centre).",
            f"Views: azimuth within +-{config.azimuth_range_deg:g} deg of the object's +x (functional side; a mug "
            "seen from behind is rotationally ambiguous), elevation 10-60 deg, 0.6-0.9 m, Kinect v2 colour "
            "intrinsics 1920x1080, object pixels randomly subsampled to `points`; Gaussian depth noise along "
            "the ray; flying-pixel outliers.",
            "Back-face culling (cull=True): targets carry the mesh's face normals; registration matches the "
            "view only against target surfaces facing the camera under the current estimate.",
            "Timing: per view, source downsampling + normals + registration + scoring; the target (full-mesh "
            "samples) is prepared once per instance and not timed. Median of repeats after one warm-up; "
            "median_ms is wall time, median_cpu_ms this process's CPU time (single-threaded code, so close to "
            "the wall time on an idle machine).",
            "First set: register() (robust coarse-to-fine distance schedule); 180-degree set: register_multi() "
            "(60 icosahedral hypotheses about the target centroid, 5 refined). Baseline: point-to-point ICP, "
            "all points, fixed 3 cm pairing, 50 iterations, same views and initial guesses.",
            "The machine's two cores were shared with other jobs during the run (see load_average): timings "
            "are inflated accordingly.",
        ],
    }
