"""Hypothesis strategies and synthetic shapes shared by the geometry tests."""

from __future__ import annotations

import numpy as np
import trimesh
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

finite = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False, allow_infinity=False)
quat_component = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False, allow_infinity=False)


@st.composite
def quaternions(draw: st.DrawFn) -> np.ndarray:
    """Unit quaternions (x, y, z, w), kept away from the zero vector before normalising."""
    q = np.array([draw(quat_component) for _ in range(4)])
    if np.linalg.norm(q) < 0.1:
        q = q + np.array([0.0, 0.0, 0.0, 1.0])
    return q / np.linalg.norm(q)


@st.composite
def poses(draw: st.DrawFn) -> np.ndarray:
    """Rigid (4, 4) poses with translations in [-5, 5] m."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(draw(quaternions())).as_matrix()
    T[:3, 3] = [draw(finite) for _ in range(3)]
    return T


def asymmetric_part() -> trimesh.Trimesh:
    """A 20 x 8 x 5 cm bar with a knob on one end and a tab on one side: no rotational symmetry."""
    bar = trimesh.creation.box((0.20, 0.08, 0.05))
    knob = trimesh.creation.box((0.04, 0.04, 0.04))
    knob.apply_translation((0.07, 0.0, 0.045))
    tab = trimesh.creation.box((0.03, 0.03, 0.02))
    tab.apply_translation((-0.03, 0.055, 0.0))
    return trimesh.util.concatenate([bar, knob, tab])


def partial_view(
    mesh: trimesh.Trimesh, viewpoint: np.ndarray, n: int, rng: np.random.Generator, *, noise: float = 0.0
) -> np.ndarray:
    """Surface samples whose normals face ``viewpoint`` (a one-sided view, self-occlusion ignored), plus noise."""
    pts, faces = trimesh.sample.sample_surface(mesh, 4 * n, seed=int(rng.integers(1 << 31)))
    normals = mesh.face_normals[faces]
    facing = np.einsum("ij,ij->i", normals, viewpoint[None, :] - pts) > 0.0
    pts = pts[facing][:n]
    return pts + rng.normal(0.0, noise, pts.shape) if noise > 0 else pts
