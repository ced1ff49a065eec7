"""Registration problems with known answers: a bottle-like surface sample, a smooth warp, noise.

Used by the CPD benchmark and the tests, so both measure against the same kind of ground truth.
"""

from __future__ import annotations

from typing import NamedTuple, cast

import numpy as np
import numpy.typing as npt
import trimesh

from regrasp.shape.field import DeformationField

__all__ = ["DeformationProblem", "bottle_mesh", "deformation_problem"]


class DeformationProblem(NamedTuple):
    """moving (M, 3) points, target (M, 3) = truth + noise, truth (M, 3) = true_field(moving)."""

    moving: npt.NDArray[np.float64]
    target: npt.NDArray[np.float64]
    truth: npt.NDArray[np.float64]
    true_field: DeformationField


def bottle_mesh() -> trimesh.Trimesh:
    """Return an asymmetric bottle-like surface (body, head, nozzle, trigger), about 0.1 x 0.07 x 0.21 m.

    The parts overlap (a concatenation, not a union): only the sampled surface matters here, and the
    asymmetry keeps CPD's correspondences from sliding around a symmetry axis.
    """
    nozzle = trimesh.transformations.rotation_matrix(np.pi / 2, (0.0, 1.0, 0.0))
    nozzle[:3, 3] = (0.05, 0.0, 0.195)
    parts = [
        trimesh.creation.cylinder(radius=0.035, height=0.16).apply_translation((0.0, 0.0, 0.08)),
        trimesh.creation.box((0.05, 0.04, 0.05)).apply_translation((0.01, 0.0, 0.185)),
        trimesh.creation.cylinder(radius=0.008, height=0.04, transform=nozzle),
        trimesh.creation.box((0.01, 0.012, 0.03)).apply_translation((0.04, 0.0, 0.15)),
    ]
    return cast(trimesh.Trimesh, trimesh.util.concatenate(parts))


def deformation_problem(
    n_points: int,
    rng: np.random.Generator,
    *,
    amplitude: float = 0.006,
    width: float = 0.06,
    noise: float = 0.001,
    n_bumps: int = 6,
) -> DeformationProblem:
    """Return a surface sample of :func:`bottle_mesh` warped by a random smooth field, with Gaussian noise.

    The true field is a sum of ``n_bumps`` Gaussians of ``width`` (m) with displacement weights of standard
    deviation ``amplitude`` (m); ``noise`` (m) is the per-axis standard deviation added to the target.
    """
    mesh = bottle_mesh()
    moving = np.asarray(trimesh.sample.sample_surface(mesh, n_points, seed=int(rng.integers(2**31)))[0])
    lo, hi = mesh.bounds
    centres = rng.uniform(lo, hi, size=(n_bumps, 3))
    field = DeformationField(centres, rng.normal(0.0, amplitude, size=(n_bumps, 3)), width)
    truth = field.apply(moving)
    target = truth + rng.normal(0.0, noise, size=truth.shape)
    return DeformationProblem(moving, target, truth, field)


def partial_view(
    mesh: trimesh.Trimesh,
    T_world_obj: npt.NDArray[np.float64],
    camera_world: npt.NDArray[np.float64],
    n_points: int,
    rng: np.random.Generator,
    *,
    noise: float = 0.002,
) -> npt.NDArray[np.float64]:
    """Return about ``n_points`` world points of the side of ``mesh`` facing ``camera_world``, with noise.

    A light stand-in for a rendered depth view (no occlusion by other parts, only back-face culling):
    area-uniform samples whose face normal points toward the camera, plus isotropic Gaussian noise (m).
    """
    points, faces = trimesh.sample.sample_surface(mesh, 3 * n_points, seed=int(rng.integers(2**31)))
    world = np.asarray(points) @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    normals = np.asarray(mesh.face_normals[faces]) @ T_world_obj[:3, :3].T
    visible = np.sum(normals * (camera_world - world), axis=1) > 0.0
    chosen = world[visible][:n_points]
    return chosen + rng.normal(0.0, noise, size=chosen.shape)
