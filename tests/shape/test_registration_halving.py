"""The shape registration's speed-ups: cached mean-shape normals, successive halving of the rigid starts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp.errors import ConfigError
from regrasp.shape.registration import RegistrationConfig, _model, _normals, _warped_normals, register
from regrasp.shape.synthetic import partial_view

CAMERA = np.array([0.0, 0.0, 1.3])


def _pose(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


T_WORLD_OBJ = _pose([np.pi / 2, 0.0, 0.0], [0.6, 0.1, 0.75]) @ _pose([0.0, 0.0, 0.5], [0.0, 0.0, 0.0])


def test_mean_shape_normals_are_the_warped_ones_at_code_zero(toy_space):
    model = _model(toy_space, RegistrationConfig())
    zero = np.zeros(toy_space.latent_size)
    np.testing.assert_allclose(_normals(model, zero), _warped_normals(model.normals, model.field_jac, zero),
                               atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(model.mean_normals, axis=1), 1.0, atol=1e-12)
    # Any other code takes the solve: the normals turn with the field.
    z = np.full(toy_space.latent_size, 1.5)
    moved = _normals(model, z)
    np.testing.assert_allclose(moved, _warped_normals(model.normals, model.field_jac, z), atol=1e-15)
    assert not np.allclose(moved, model.mean_normals)


def test_halving_the_starts_recovers_the_instance_like_running_them_all(toy_category, toy_space):
    instance = toy_category.training[3]
    observed = partial_view(instance.mesh, T_WORLD_OBJ, CAMERA, 800, np.random.default_rng(1), noise=0.0015)
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    T_init = T_WORLD_OBJ @ _pose(np.radians(25.0) * axis, 0.03 * np.array([0.6, 0.0, -0.8]))
    truth = T_WORLD_OBJ @ instance.T_obj_functional
    errors = {}
    for keep in (0, 5):
        fit = register(toy_space, observed, T_init, camera_position=CAMERA, config=RegistrationConfig(init_keep=keep))
        T = fit.transfer_functional().T_world_functional
        errors[keep] = np.linalg.norm(T[:3, 3] - truth[:3, 3])
        assert errors[keep] < 8e-3
    assert abs(errors[5] - errors[0]) < 3e-3


def test_negative_keep_is_refused():
    with pytest.raises(ConfigError):
        RegistrationConfig(init_keep=-1)


def test_focus_weights_give_the_grasp_region_its_share(toy_space):
    from regrasp.shape.registration import _FOCUS_MAX, _focus_weights, _State

    cfg = RegistrationConfig(focus_share=0.5, focus_radius=0.02)
    model = _model(toy_space, cfg)
    z = np.linspace(-0.5, 0.5, toy_space.latent_size)
    # The focus is the warped functional origin, in the world.
    T = _pose([0.2, -0.1, 0.3], [0.5, 0.1, 0.7])
    state = _State(T[:3, :3], T[:3, 3], 0.1, z)
    origin = toy_space.field(z).apply(toy_space.T_obj_functional[None, :3, 3])[0]
    focus = np.exp(0.1) * T[:3, :3] @ origin + T[:3, 3]
    rng = np.random.default_rng(0)
    obs = focus + rng.normal(0.0, 0.05, size=(400, 3))
    g = np.exp(-0.5 * np.sum((obs - focus) ** 2, axis=1) / cfg.focus_radius**2)
    w = _focus_weights(obs, model, state, cfg)
    assert w is not None
    near = g > 1e-3
    alpha = (w[near] - 1.0) / g[near]
    np.testing.assert_allclose(alpha, alpha[0], rtol=1e-6)  # one factor, applied by nearness
    assert alpha[0] < _FOCUS_MAX
    assert (1.0 + alpha[0]) * g.sum() / w.sum() == pytest.approx(0.5, rel=1e-6)
    # Points that already hold the share are left alone; far points get the capped weight only.
    assert _focus_weights(np.repeat(focus[None], 50, axis=0), model, state, cfg) is None
    far = _focus_weights(np.vstack([focus + 0.05, obs + 1.0]), model, state, cfg)
    assert far is None or far.max() <= 1.0 + _FOCUS_MAX + 1e-12
    with pytest.raises(ConfigError):
        RegistrationConfig(focus_share=1.0)
