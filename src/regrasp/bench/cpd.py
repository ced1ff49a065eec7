"""Non-rigid CPD (regrasp.shape) against pycpd 2.0.0 on the same warped surface samples.

Both register a bottle-like surface sample (:func:`regrasp.shape.synthetic.deformation_problem`) to its copy
warped by a known smooth field plus 1 mm noise, with the same ``w``, ``beta``, ``lambda`` and the same
number of EM iterations (tolerance 0, so neither stops early). Accuracy is the RMSE of the registered
points against the known true positions. pycpd takes ``lambda`` in raw units, so it gets
``lam / r^2`` (r = RMS radius of the moving set), the value regrasp uses internally for a dimensionless
``lam``: the two solve the same problem. Peak memory (tracemalloc, numpy buffers included) is measured on
separate runs capped at ``memory_iterations`` iterations for both (the peak is reached in the first one).
pycpd is timed once per size (it takes minutes at 5000 points); regrasp is the median of ``repeats``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from regrasp.bench.common import median_time, peak_memory_mb
from regrasp.config import option
from regrasp.errors import OptionalDependencyError
from regrasp.shape.cpd import NonRigidCpdConfig, cpd_nonrigid
from regrasp.shape.synthetic import deformation_problem

DESCRIPTION = "non-rigid CPD vs pycpd 2.0.0: time, RMSE to ground truth, peak memory at 2000 and 5000 points"


@dataclass(frozen=True)
class Config:
    sizes: tuple[int, ...] = option((2000, 5000), "Point counts (moving = target count).")
    iterations: int = option(30, "EM iterations for both implementations (tolerance 0: all are run).")
    w: float = option(0.05, "Outlier weight.")
    beta: float = option(0.05, "Kernel width (m).")
    lam: float = option(50.0, "Regularisation weight (dimensionless, unit RMS radius).")
    landmarks: int = option(300, "Nystrom landmarks of regrasp's low-rank kernel.")
    repeats: int = option(3, "Timed repeats of regrasp per size (median).")
    memory_iterations: int = option(2, "Iterations of the runs that measure peak memory.")
    seed: int = option(0, "Seed of the synthetic problems.")


def _rmse_mm(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))) * 1000.0)


def run(config: Config) -> dict[str, Any]:
    try:
        from pycpd import DeformableRegistration
    except ImportError:
        raise OptionalDependencyError(
            "pycpd", expected="pycpd 2.0.0 installed", hint="pip install -e '.[bench]'"
        ) from None

    result: dict[str, Any] = {
        "parameters": {
            "iterations": config.iterations, "w": config.w, "beta_m": config.beta, "lam": config.lam,
            "landmarks": config.landmarks, "noise_mm": 1.0, "repeats_ours": config.repeats, "repeats_pycpd": 1,
            "memory_iterations": config.memory_iterations,
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", os.environ.get("OMP_NUM_THREADS", "default")),
        }
    }
    for n in config.sizes:
        problem = deformation_problem(n, np.random.default_rng(config.seed))
        moving, target = problem.moving, problem.target
        radius2 = float(np.mean(np.sum((moving - moving.mean(axis=0)) ** 2, axis=1)))

        def ours(iterations: int, moving: np.ndarray = moving, target: np.ndarray = target) -> np.ndarray:
            cfg = NonRigidCpdConfig(
                w=config.w, beta=config.beta, lam=config.lam, tolerance=0.0, max_iterations=iterations,
                landmarks=config.landmarks,
            )
            return cpd_nonrigid(moving, target, config=cfg).registered

        def peer(iterations: int, moving: np.ndarray = moving, target: np.ndarray = target,
                 alpha: float = config.lam / radius2) -> np.ndarray:
            reg = DeformableRegistration(
                X=target, Y=moving, alpha=alpha, beta=config.beta, w=config.w, max_iterations=iterations,
                tolerance=0.0,
            )
            registered, _ = reg.register()
            return np.asarray(registered)

        ours_s, ours_out = median_time(lambda: ours(config.iterations), repeats=config.repeats, warmup=1)
        t0 = time.perf_counter()
        peer_out = peer(config.iterations)
        peer_s = time.perf_counter() - t0
        ours_mb = peak_memory_mb(lambda: ours(config.memory_iterations))
        peer_mb = peak_memory_mb(lambda: peer(config.memory_iterations))
        result[f"points_{n}"] = {
            "ours_s": ours_s,
            "pycpd_s": peer_s,
            "ours_rmse_mm": _rmse_mm(ours_out, problem.truth),
            "pycpd_rmse_mm": _rmse_mm(peer_out, problem.truth),
            "ours_peak_mb": ours_mb,
            "pycpd_peak_mb": peer_mb,
            "initial_rmse_mm": _rmse_mm(moving, problem.truth),
            "speedup": peer_s / ours_s,
            "memory_ratio": ours_mb / peer_mb,
        }
    return result
