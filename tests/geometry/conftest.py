"""Fixtures of the geometry tests (strategies and shapes live in geometry_helpers)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from geometry_helpers import asymmetric_part


@pytest.fixture(scope="session")
def part() -> trimesh.Trimesh:
    return asymmetric_part()


@pytest.fixture(scope="session")
def part_samples(part: trimesh.Trimesh) -> np.ndarray:
    pts, _ = trimesh.sample.sample_surface(part, 12000, seed=7)
    return np.asarray(pts)
