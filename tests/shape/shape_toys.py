"""A small synthetic category with known deformations, so shape-space tests run in seconds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from regrasp.shape.field import DeformationField
from regrasp.shape.space import ShapeSpaceConfig
from regrasp.shape.synthetic import bottle_mesh


@dataclass(frozen=True, eq=False)
class ToyInstance:
    id: str
    mesh: trimesh.Trimesh
    T_obj_functional: np.ndarray
    functional_point: np.ndarray

    def meshes(self) -> list[trimesh.Trimesh]:
        return [self.mesh]


@dataclass(frozen=True, eq=False)
class ToyCategory:
    name: str
    canonical: ToyInstance
    training: list[ToyInstance]
    truths: list[DeformationField]


def _canonical_pose() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # x_g=-y, y_g=-z, z_g=+x
    T[:3, 3] = (0.0, 0.0, 0.15)
    return T


def make_category(n: int = 6, seed: int = 0) -> ToyCategory:
    """Canonical bottle plus n - 1 instances warped by a known per-axis scaling and smooth bumps."""
    rng = np.random.default_rng(seed)
    base = trimesh.boolean.union(bottle_mesh().split(only_watertight=True), engine="manifold")
    point = np.array([0.04, 0.0, 0.15])
    canonical = ToyInstance("toy_canonical", base, _canonical_pose(), point)
    training, truths = [canonical], [DeformationField.identity(np.zeros((1, 3)), 0.05)]
    lo, hi = base.bounds
    for i in range(1, n):
        scale = 1.0 + rng.uniform(-0.12, 0.12, 3)
        centres = rng.uniform(lo, hi, (3, 3))
        field = DeformationField(centres, rng.normal(0, 0.004, (3, 3)), 0.06, linear=np.diag(scale - 1.0))
        mesh = trimesh.Trimesh(field.apply(base.vertices), base.faces, process=False)
        training.append(ToyInstance(f"toy_{i}", mesh, field.warp_pose(canonical.T_obj_functional),
                                    field.apply(point[None])[0]))
        truths.append(field)
    return ToyCategory("toy", canonical, training, truths)


TOY_CONFIG = ShapeSpaceConfig(
    target_vertices=300, model_samples=400, samples=800, landmarks=120, beta=0.07, lam=10.0,
    explained_variance=1.0,
)


