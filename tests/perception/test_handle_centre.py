"""Centring a handle grasp along its bar on what the in-hand view shows."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp.errors import ConfigError
from regrasp.perception.handle_centre import HandleCentreConfig, centre_handle_grasp

# The functional grasp in the object frame: bar along its +y, approach +z (toward the body).
T_OBJ_F = np.eye(4)
T_OBJ_F[:3, :3] = Rotation.from_euler("xyz", [90.0, 0.0, 30.0], degrees=True).as_matrix()
T_OBJ_F[:3, 3] = (-0.08, 0.0, 0.10)


def _arc(rng: np.random.Generator, *, centre: float, half: float, radius: float = 0.01, n: int = 4000,
         front_only: bool = False) -> np.ndarray:
    """Surface points of an arched bar in the grasp frame: apex at y = centre, bending toward +z at its ends,
    plus the body's wall 5 cm behind it; front_only: the half the camera (looking along +z) sees."""
    t = rng.uniform(-1.0, 1.0, n)
    y = centre + half * t
    z_axis = 0.05 * (1.0 - np.sqrt(np.clip(1.0 - t ** 2, 0.0, 1.0)))  # the centreline leaves toward the body
    phi = rng.uniform(np.pi / 2, 3 * np.pi / 2, n) if front_only else rng.uniform(0, 2 * np.pi, n)
    bar = np.stack([radius * np.sin(phi), y, z_axis + radius * np.cos(phi)], axis=1)
    wall = np.stack([rng.uniform(-0.05, 0.05, n // 2), rng.uniform(-0.1, 0.1, n // 2), np.full(n // 2, 0.06)], axis=1)
    return np.concatenate([bar, wall])


def _to_world(T_world_obj: np.ndarray, p_grasp: np.ndarray) -> np.ndarray:
    T = T_world_obj @ T_OBJ_F
    return p_grasp @ T[:3, :3].T + T[:3, 3]


def _model_obj(rng: np.random.Generator, half: float = 0.05, centre: float = 0.0) -> np.ndarray:
    p = _arc(rng, centre=centre, half=half)
    return p @ T_OBJ_F[:3, :3].T + T_OBJ_F[:3, 3]


T_WORLD_OBJ = np.eye(4)
T_WORLD_OBJ[:3, 3] = (0.5, 0.1, 1.1)


@pytest.mark.parametrize("offset", [-0.021, -0.008, 0.0, 0.013, 0.022])
def test_the_grasp_moves_along_the_bar_to_the_apexes_of_the_arches_in_view_and_on_the_mesh(offset: float) -> None:
    rng = np.random.default_rng(3)
    seen = _to_world(T_WORLD_OBJ, _arc(rng, centre=offset, half=0.05, front_only=True)
                     + rng.normal(0.0, 0.001, (6000, 3)))
    # The registered mesh's own handle 6 mm farther along than the view shows it: the mean of the two.
    out = centre_handle_grasp(seen, T_WORLD_OBJ, T_OBJ_F, _model_obj(rng, centre=offset + 0.006))
    assert out.applied and out.source == "view+model" and out.reason == ""
    assert out.shift == pytest.approx(offset + 0.003, abs=0.002)
    # Only along the grasp's own bar axis: the orientation and the other two coordinates stay.
    moved = np.linalg.inv(T_OBJ_F) @ out.T_obj_functional
    np.testing.assert_allclose(moved[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(moved[[0, 2], 3], 0.0, atol=1e-12)
    assert moved[1, 3] == pytest.approx(out.shift)


def test_a_bar_running_out_of_the_box_or_longer_than_the_model_is_still_centred_on_its_apex() -> None:
    rng = np.random.default_rng(4)
    seen = _to_world(T_WORLD_OBJ, _arc(rng, centre=0.01, half=0.12, front_only=True))
    out = centre_handle_grasp(seen, T_WORLD_OBJ, T_OBJ_F, _model_obj(rng, half=0.05, centre=0.01))
    assert out.applied and out.source == "view+model", out.reason
    assert out.shift == pytest.approx(0.01, abs=0.002)


def test_without_an_arch_in_view_the_registered_mesh_gives_it_and_without_either_nothing_moves() -> None:
    rng = np.random.default_rng(5)
    model = _model_obj(rng)  # its apex at the grasp
    wall_only = _to_world(T_WORLD_OBJ, np.stack([rng.uniform(-0.05, 0.05, 500), rng.uniform(-0.1, 0.1, 500),
                                                 np.full(500, 0.06)], axis=1))
    out = centre_handle_grasp(wall_only, T_WORLD_OBJ, T_OBJ_F, model)
    assert out.applied and out.source == "model" and "view: too little" in out.reason
    assert out.shift == pytest.approx(0.0, abs=0.002)
    rod = np.stack([rng.uniform(-0.008, 0.008, 3000), rng.uniform(-0.12, 0.12, 3000), np.full(3000, -0.01)], axis=1)
    out = centre_handle_grasp(_to_world(T_WORLD_OBJ, rod), T_WORLD_OBJ, T_OBJ_F, model)
    assert out.source == "model" and "view: no arch" in out.reason
    # A straight model and an empty view: the grasp stays as it was.
    rod_obj = rod @ T_OBJ_F[:3, :3].T + T_OBJ_F[:3, 3]
    out = centre_handle_grasp(np.zeros((0, 3)), T_WORLD_OBJ, T_OBJ_F, rod_obj)
    assert not out.applied and out.source == "" and "model: no arch" in out.reason and out.shift == 0.0
    np.testing.assert_array_equal(out.T_obj_functional, T_OBJ_F)


def test_an_apex_beyond_the_largest_shift_is_not_taken() -> None:
    rng = np.random.default_rng(6)
    seen = _to_world(T_WORLD_OBJ, _arc(rng, centre=0.05, half=0.05, front_only=True))
    out = centre_handle_grasp(seen, T_WORLD_OBJ, T_OBJ_F, _model_obj(rng))
    assert out.source == "model" and "more than 30 mm" in out.reason
    assert out.shift == pytest.approx(0.0, abs=0.002)


def test_bad_config() -> None:
    with pytest.raises(ConfigError):
        HandleCentreConfig(max_shift=0.2)
    with pytest.raises(ConfigError):
        HandleCentreConfig(bin=0.0)
    with pytest.raises(ConfigError):
        HandleCentreConfig(min_bins=2)
