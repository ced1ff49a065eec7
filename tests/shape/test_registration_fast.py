"""The shape registration's inner speed-ups: nearest neighbours on small_gicp's tree, rigid problems precomputed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from regrasp.shape.registration import RegistrationConfig, _model, _nearest, _Problem, _State


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 400), st.integers(1, 300), st.integers(0, 2**31 - 1))
def test_nearest_is_the_exact_nearest_neighbour(n_points, n_queries, seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(0.0, 0.05, (n_points, 3))
    queries = rng.normal(0.0, 0.06, (n_queries, 3))
    idx = _nearest(points, queries)
    assert idx.shape == (n_queries,) and idx.dtype == np.int64
    d_ref, _ = cKDTree(points).query(queries)
    # The same distances (an index may differ only between points equally near).
    np.testing.assert_allclose(np.linalg.norm(points[idx] - queries, axis=1), d_ref, rtol=0, atol=1e-15)


def test_a_rigid_problem_has_the_cost_and_gradient_of_the_general_path(toy_space):
    # A rigid fit at code 0 builds without the code Jacobian and keeps s R p + t - pivot fixed; the
    # general arithmetic (with the Jacobian, recomputing it per call) gives the same values.
    model = _model(toy_space, RegistrationConfig())
    rng = np.random.default_rng(3)
    idx = rng.choice(model.offset.shape[0], 200)
    obs = model.offset[idx] + rng.normal(0.0, 0.004, (200, 3)) + [0.01, -0.02, 0.005]
    state = _State(Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix(), np.array([0.01, 0.0, -0.01]), 0.05,
                   np.zeros(toy_space.latent_size))
    n = model.mean_normals[idx] @ state.R.T
    cfg = RegistrationConfig().resolved(toy_space.category)
    fast = _Problem(obs, model.offset[idx], None, n, state, obs.mean(axis=0), cfg, free_shape=False)
    general = _Problem(obs, model.offset[idx], model.jac[idx], n, state, obs.mean(axis=0), cfg, free_shape=False)
    general._rigid_base = general._rigid_sp = None  # the per-call path of a free-shape problem
    for x in (np.zeros(6), rng.normal(0.0, 0.5, 6)):
        c_fast, g_fast = fast.cost_and_grad(x)
        c_gen, g_gen = general.cost_and_grad(x)
        assert c_fast == c_gen
        np.testing.assert_array_equal(g_fast, g_gen)


def test_residuals_are_remembered_for_the_last_point_only_and_owned(toy_space):
    model = _model(toy_space, RegistrationConfig())
    rng = np.random.default_rng(4)
    idx = rng.choice(model.offset.shape[0], 150)
    obs = model.offset[idx] + rng.normal(0.0, 0.004, (150, 3))
    state = _State(np.eye(3), np.zeros(3), 0.0, np.zeros(toy_space.latent_size))
    cfg = RegistrationConfig().resolved(toy_space.category)
    problem = _Problem(obs, model.offset[idx], model.jac[idx], model.mean_normals[idx], state, obs.mean(axis=0), cfg,
                       free_shape=True)
    x1, x2 = rng.normal(0.0, 0.3, (2, 7 + toy_space.latent_size))
    first = problem.residuals(x1)
    buffer = x1.copy()
    again = problem.residuals(buffer)
    assert again is first  # the same point: not computed again
    buffer[:] = x2  # an optimiser reusing its array does not change what was remembered
    np.testing.assert_array_equal(problem.residuals(x1)[-1], problem._residuals(x1.copy())[-1])
    other = problem.residuals(x2)
    np.testing.assert_array_equal(other[-1], problem._residuals(x2.copy())[-1])
    assert not np.array_equal(other[-1], first[-1])


def test_register_first_good_stops_at_the_first_acceptable_fit(monkeypatch, toy_space):
    import types

    import regrasp.shape.registration as registration
    from regrasp.errors import ConfigError

    costs = {0: 0.7, 1: 0.3, 2: 0.1}
    calls = []

    def fake(space, points, T0, *, config=None, camera_position=None):
        calls.append(int(T0[0, 3]))
        return types.SimpleNamespace(cost=costs[int(T0[0, 3])])

    monkeypatch.setattr(registration, "register", fake)
    starts = []
    for k in range(3):
        T = np.eye(4)
        T[0, 3] = k
        starts.append(T)
    points = np.zeros((30, 3))
    assert registration.register_first_good(toy_space, points, starts, accept_cost=0.5).cost == 0.3
    assert calls == [0, 1]  # the third is never registered
    calls.clear()
    assert registration.register_first_good(toy_space, points, starts, accept_cost=0.0).cost == 0.1
    assert calls == [0, 1, 2]  # none acceptable: all, the lowest cost wins
    calls.clear()
    assert registration.register_first_good(toy_space, points, starts, accept_cost=np.inf).cost == 0.7
    assert calls == [0]
    calls.clear()
    # A category without a setting registers every start.
    assert toy_space.category not in registration.ACCEPT_COST
    assert registration.register_first_good(toy_space, points, starts).cost == 0.1 and len(calls) == 3
    with pytest.raises(ConfigError):
        registration.register_first_good(toy_space, points, [])
    with pytest.raises(ConfigError):
        registration.register_first_good(toy_space, points, starts, accept_cost=float("nan"))
