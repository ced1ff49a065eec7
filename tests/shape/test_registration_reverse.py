"""The registration's reverse pairs: model points facing the camera matched to their closest observed point."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from regrasp.errors import ConfigError
from regrasp.shape import registration
from regrasp.shape.registration import CATEGORY_REGISTRATION, RegistrationConfig, register
from regrasp.shape.synthetic import partial_view

CAMERA = np.array([0.0, 0.0, 1.3])


def _pose(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


T_WORLD_OBJ = _pose([np.pi / 2, 0.0, 0.0], [0.6, 0.1, 0.75]) @ _pose([0.0, 0.0, 0.5], [0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def view(toy_category):
    instance = toy_category.training[3]
    observed = partial_view(instance.mesh, T_WORLD_OBJ, CAMERA, 800, np.random.default_rng(1), noise=0.0015)
    return instance, observed


def _capture_problems(monkeypatch) -> list:
    """Record every _Problem the fit builds (its pairs and weights)."""
    made = []
    original = registration._Problem

    class Recording(original):  # type: ignore[misc, valid-type]
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(registration, "_Problem", Recording)
    return made


def test_reverse_pairs_hold_their_share_of_the_data_weight(toy_space, view, monkeypatch):
    _, observed = view
    made = _capture_problems(monkeypatch)
    share = 0.3
    cfg = RegistrationConfig(init_angle_deg=0.0, reverse_share=share, focus_share=0.0, max_observed=500)
    register(toy_space, observed, T_WORLD_OBJ, config=cfg, camera_position=CAMERA)
    full = [p for p in made if p.free_shape]
    rigid = [p for p in made if not p.free_shape]
    assert full and rigid
    # The rigid starts match observed points only; the shape-free fit adds the reverse pairs after them.
    assert all(p.obs.shape[0] == cfg.init_points and p.weights is None for p in rigid)
    for p in full:
        n_rev = p.obs.shape[0] - 500
        assert 0 < n_rev <= cfg.reverse_points
        # Weights of mean 1 over all pairs; the reverse ones together carry ``share`` of them.
        assert p.weights.mean() == pytest.approx(1.0, rel=1e-12)
        assert p.weights[500:].sum() / p.weights.sum() == pytest.approx(share, rel=1e-12)
        # Each reverse pair's observed point is the observed point closest to its model point, within the trim.
        p_obj = p.p0[500:] + (p.E[500:] @ p.state.z)
        world = np.exp(p.state.logs) * p_obj @ p.state.R.T + p.state.t
        dist, nearest = cKDTree(p.obs[:500]).query(world)
        np.testing.assert_array_equal(p.obs[500:], p.obs[:500][nearest])
        assert np.all(dist <= cfg.reverse_trim)


def test_reverse_trim_leaves_out_far_pairs(toy_space, view, monkeypatch):
    _, observed = view
    made = _capture_problems(monkeypatch)
    cfg = RegistrationConfig(init_angle_deg=0.0, reverse_share=0.3, reverse_trim=1e-9, max_observed=500)
    register(toy_space, observed, T_WORLD_OBJ, config=cfg, camera_position=CAMERA)
    # No model point lies within 1 nm of an observed point: no reverse pairs, the forward fit alone.
    assert all(p.obs.shape[0] == 500 for p in made if p.free_shape)


def test_no_camera_no_reverse_pairs(toy_space, view, monkeypatch):
    _, observed = view
    made = _capture_problems(monkeypatch)
    register(toy_space, observed, T_WORLD_OBJ, config=RegistrationConfig(init_angle_deg=0.0, reverse_share=0.3,
                                                                       max_observed=500))
    assert all(p.obs.shape[0] == 500 for p in made if p.free_shape)


def test_registration_with_reverse_pairs_recovers_a_training_instance(toy_space, view):
    instance, observed = view
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    T_init = T_WORLD_OBJ @ _pose(np.radians(20.0) * axis, 0.03 * np.array([0.6, 0.0, -0.8]))
    fit = register(toy_space, observed, T_init, camera_position=CAMERA, config=RegistrationConfig(reverse_share=0.35))
    T_obj_fit = np.linalg.inv(T_WORLD_OBJ) @ fit.T_world_obj
    fitted_in_true_obj = fit.mesh.vertices @ T_obj_fit[:3, :3].T + T_obj_fit[:3, 3]
    assert np.median(instance.mesh.nearest.on_surface(fitted_in_true_obj)[1]) < 3e-3
    truth = T_WORLD_OBJ @ instance.T_obj_functional
    assert np.linalg.norm(fit.transfer_functional().T_world_functional[:3, 3] - truth[:3, 3]) < 8e-3
    # rms_distance stays the observed points' own distance to the model.
    assert fit.rms_distance < 4e-3


def test_the_category_default_applies_when_the_config_leaves_it_open(toy_space, view, monkeypatch):
    _, observed = view
    assert toy_space.category not in CATEGORY_REGISTRATION
    base = RegistrationConfig(init_angle_deg=0.0, max_observed=400)
    assert base.reverse_share is None

    def fit(space, cfg):
        return register(space, observed, T_WORLD_OBJ, config=cfg, camera_position=CAMERA)

    off, on = fit(toy_space, base), fit(toy_space, dataclasses.replace(base, reverse_share=0.35))
    assert off.cost == fit(toy_space, dataclasses.replace(base, reverse_share=0.0)).cost
    assert on.cost != off.cost
    monkeypatch.setitem(CATEGORY_REGISTRATION, toy_space.category, {"reverse_share": 0.35})
    defaulted = fit(toy_space, base)
    assert defaulted.cost == on.cost
    np.testing.assert_array_equal(defaulted.code, on.code)


def test_resolved_fills_only_the_fields_left_open():
    generic = RegistrationConfig().resolved("no_such_category")
    assert (generic.reverse_share, generic.tangent_weight) == (0.0, 0.1)
    can = RegistrationConfig().resolved("watering_can")
    assert (can.reverse_share, can.tangent_weight) == (CATEGORY_REGISTRATION["watering_can"]["reverse_share"],
                                                       CATEGORY_REGISTRATION["watering_can"]["tangent_weight"])
    explicit = RegistrationConfig(reverse_share=0.1, tangent_weight=0.2).resolved("watering_can")
    assert (explicit.reverse_share, explicit.tangent_weight) == (0.1, 0.2)
    assert dataclasses.replace(can, reverse_share=None, tangent_weight=None) == RegistrationConfig()


@pytest.mark.parametrize("kwargs", [dict(reverse_share=1.0), dict(tangent_weight=-0.1), dict(reverse_share=-0.1),
                                    dict(reverse_trim=-1.0), dict(reverse_points=0)])
def test_bad_reverse_options_are_refused(kwargs):
    with pytest.raises(ConfigError):
        RegistrationConfig(**kwargs)
