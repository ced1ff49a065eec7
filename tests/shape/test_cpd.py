"""Coherent Point Drift: recovery of known rigid, affine and smooth non-rigid transforms; bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from regrasp.errors import ConfigError, NonFiniteError, RegistrationError, ShapeError, TooFewPointsError
from regrasp.shape import NonRigidCpdConfig, cpd_affine, cpd_nonrigid, cpd_rigid
from regrasp.shape.em import expectation, initial_sigma2
from regrasp.shape.synthetic import deformation_problem


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


@pytest.fixture(scope="module")
def problem():
    return deformation_problem(400, np.random.default_rng(3))


def test_chunked_float32_estep_matches_dense_posterior():
    rng = np.random.default_rng(0)
    X, Y = rng.normal(size=(37, 3)), rng.normal(size=(23, 3))
    sigma2, w = 0.7, 0.2
    d2 = np.sum((X[None] - Y[:, None]) ** 2, axis=2)
    k = np.exp(-d2 / (2 * sigma2))
    c = (2 * np.pi * sigma2) ** 1.5 * w / (1 - w) * 23 / 37
    P = k / (k.sum(axis=0) + c)
    post = expectation(X.astype(np.float32), Y, sigma2, w, chunk=5)
    np.testing.assert_allclose(post.P1, P.sum(axis=1), rtol=1e-4)
    np.testing.assert_allclose(post.Pt1, P.sum(axis=0), rtol=1e-4)
    np.testing.assert_allclose(post.PX, P @ X.astype(np.float32), rtol=1e-4, atol=1e-6)
    assert initial_sigma2(X, Y) == pytest.approx(d2.sum() / (3 * 23 * 37))


@settings(max_examples=8, deadline=None)
@given(
    rotvec=st.tuples(*[st.floats(-0.6, 0.6)] * 3),
    shift=st.tuples(*[st.floats(-0.05, 0.05)] * 3),
    scale=st.floats(0.8, 1.25),
)
def test_rigid_cpd_recovers_similarity(rotvec, shift, scale):
    rng = np.random.default_rng(1)
    Y = deformation_problem(200, rng).moving
    R = Rotation.from_rotvec(rotvec).as_matrix()
    X = (scale * Y @ R.T + shift)[rng.permutation(200)]
    fit = cpd_rigid(Y, X)
    np.testing.assert_allclose(fit.rotation, R, atol=1e-4)
    np.testing.assert_allclose(fit.translation, shift, atol=1e-5)
    assert fit.scale == pytest.approx(scale, rel=1e-5)
    np.testing.assert_allclose(fit.matrix[:3, :3] @ Y[0] + fit.matrix[:3, 3], scale * R @ Y[0] + shift, atol=1e-5)


def test_rigid_cpd_without_scale_keeps_unit_scale_and_tolerates_outliers():
    rng = np.random.default_rng(2)
    Y = deformation_problem(200, rng).moving
    R = Rotation.from_rotvec([0.2, -0.3, 0.1]).as_matrix()
    X = np.vstack([Y @ R.T + [0.01, 0.02, -0.03], rng.uniform(-0.2, 0.4, size=(40, 3))])
    fit = cpd_rigid(Y, X, w=0.2, scale=False)
    assert fit.scale == 1.0
    np.testing.assert_allclose(fit.rotation, R, atol=2e-3)


def test_affine_cpd_recovers_affine_map():
    Y = deformation_problem(200, np.random.default_rng(4)).moving
    B = np.array([[1.1, 0.1, 0.0], [-0.05, 0.9, 0.1], [0.0, 0.08, 1.2]])
    X = Y @ B.T + [0.02, -0.01, 0.03]
    fit = cpd_affine(Y, X)
    np.testing.assert_allclose(fit.matrix_b, B, atol=1e-4)
    np.testing.assert_allclose(fit.registered, X, atol=1e-5)


@pytest.mark.parametrize("landmarks", [None, 150])
def test_nonrigid_cpd_recovers_smooth_deformation(problem, landmarks):
    fit = cpd_nonrigid(
        problem.moving, problem.target, config=NonRigidCpdConfig(beta=0.05, lam=5.0, landmarks=landmarks)
    )
    before = _rmse(problem.moving, problem.truth)
    after = _rmse(fit.registered, problem.truth)
    assert before > 4e-3  # the warp is real: several millimetres
    assert after < 1.5e-3, after  # recovered to about the 1 mm noise level
    assert fit.converged and fit.iterations < 100
    # The field is defined everywhere: at the moving points it gives exactly the registered displacement.
    np.testing.assert_allclose(fit.field.apply(problem.moving), fit.registered, atol=1e-9)
    # ... and between them it agrees with the true field (it interpolates, not only fits the samples).
    probe = problem.moving[:50] + np.random.default_rng(0).normal(0, 0.003, (50, 3))
    assert _rmse(fit.field.apply(probe), problem.true_field.apply(probe)) < 2e-3


def test_low_rank_cpd_agrees_with_exact(problem):
    cfg = NonRigidCpdConfig(beta=0.05, lam=5.0, max_iterations=40, tolerance=0.0)
    exact = cpd_nonrigid(problem.moving, problem.target, config=cfg)
    low = cpd_nonrigid(problem.moving, problem.target, config=NonRigidCpdConfig(**{**cfg.__dict__, "landmarks": 200}))
    assert exact.iterations == low.iterations == 40
    assert _rmse(exact.registered, low.registered) < 2e-4
    assert low.field.centres.shape == (200, 3)


def test_nonrigid_cpd_is_unit_invariant(problem):
    cfg = NonRigidCpdConfig(beta=0.05, lam=5.0, landmarks=150, max_iterations=30, tolerance=0.0)
    metres = cpd_nonrigid(problem.moving, problem.target, config=cfg)
    mm = cpd_nonrigid(
        problem.moving * 1000, problem.target * 1000,
        config=NonRigidCpdConfig(beta=50.0, lam=5.0, landmarks=150, max_iterations=30, tolerance=0.0),
    )
    np.testing.assert_allclose(mm.registered / 1000, metres.registered, atol=1e-6)


def test_bad_input_raises_typed_errors(problem):
    Y = problem.moving
    with pytest.raises(TooFewPointsError):
        cpd_nonrigid(Y[:3], Y)
    with pytest.raises(TooFewPointsError):
        cpd_rigid(Y, Y[:2])
    bad = Y.copy()
    bad[5, 1] = np.nan
    with pytest.raises(NonFiniteError):
        cpd_nonrigid(Y, bad)
    with pytest.raises(ShapeError):
        cpd_affine(Y[:, :2], Y)
    same = np.zeros((10, 3))
    with pytest.raises(RegistrationError):
        cpd_nonrigid(same, same)
    with pytest.raises(ConfigError):
        NonRigidCpdConfig(w=1.0)
    with pytest.raises(ConfigError):
        NonRigidCpdConfig(beta=0.0)
    with pytest.raises(ConfigError):
        cpd_rigid(Y, Y, max_iterations=0)


def test_outlier_term_is_unit_invariant_with_its_unit(problem):
    # w > 0 only means the same in metres and millimetres when the outlier density's unit scales along.
    outliers = np.random.default_rng(4).uniform(-0.1, 0.3, size=(40, 3))
    target = np.vstack([problem.target, outliers])
    kw = dict(w=0.1, lam=5.0, landmarks=150, max_iterations=25, tolerance=0.0)
    metres = cpd_nonrigid(problem.moving, target, config=NonRigidCpdConfig(beta=0.05, outlier_unit=0.1, **kw))
    mm = cpd_nonrigid(problem.moving * 1000, target * 1000,
                      config=NonRigidCpdConfig(beta=50.0, outlier_unit=100.0, **kw))
    np.testing.assert_allclose(mm.registered / 1000, metres.registered, atol=1e-6)
    # In raw metres the same w is a far weaker outlier term: the result differs.
    raw = cpd_nonrigid(problem.moving, target, config=NonRigidCpdConfig(beta=0.05, **kw))
    assert _rmse(raw.registered, metres.registered) > 1e-5


def test_outlier_unit_enters_the_uniform_term():
    rng = np.random.default_rng(5)
    X, Y = rng.normal(size=(30, 3)), rng.normal(size=(20, 3))
    sigma2, w, unit = 0.5, 0.3, 2.0
    k = np.exp(-np.sum((X[None] - Y[:, None]) ** 2, axis=2) / (2 * sigma2))
    c = (2 * np.pi * sigma2 / unit**2) ** 1.5 * w / (1 - w) * 20 / 30
    post = expectation(X.astype(np.float32), Y, sigma2, w, unit=unit)
    np.testing.assert_allclose(post.P1, (k / (k.sum(axis=0) + c)).sum(axis=1), rtol=1e-4)
    with pytest.raises(ConfigError):
        NonRigidCpdConfig(outlier_unit=0.0)


def test_even_samples_keep_cpd_of_a_shape_onto_itself_near_identity():
    # CPD moves mixture centroids to the data density: independent random samples of one surface (gaps and
    # clumps wider than the final sigma) make it drift although the shapes are equal; even ones do not.
    from regrasp.shape.space import _surface_sample
    from regrasp.shape.synthetic import bottle_mesh

    mesh = bottle_mesh()
    cfg = NonRigidCpdConfig(beta=0.07, lam=10.0, landmarks=100, max_iterations=60)
    drift = {}
    for oversample in (1, 10):
        rng = np.random.default_rng(6)
        moving = _surface_sample(mesh, 300, rng, oversample=oversample)
        target = _surface_sample(mesh, 600, rng, oversample=oversample)
        drift[oversample] = float(np.median(np.linalg.norm(cpd_nonrigid(moving, target, config=cfg).field
                                                           .displacement(moving), axis=1)))
    assert drift[10] < 0.5 * drift[1], drift
    assert drift[10] < 4e-3, drift


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 60), count=st.integers(1, 70), dim=st.integers(1, 4))
def test_farthest_point_sampling_follows_its_definition(seed, n, count, dim):
    # Greedy farthest-point sampling: start at the point farthest from the centroid, then repeatedly take the
    # point whose distance to the chosen set is largest (the first such on ties, as argmax).
    from regrasp.shape.cpd import farthest_point_indices

    pts = np.random.default_rng(seed).normal(size=(n, dim))
    got = farthest_point_indices(pts, count)
    assert got.shape == (min(count, n),)
    expected = [int(np.argmax(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1)))]
    while len(expected) < min(count, n):
        d = np.min(np.sum((pts[:, None, :] - pts[None, expected, :]) ** 2, axis=2), axis=1)
        expected.append(int(np.argmax(d)))
    np.testing.assert_array_equal(got, expected)
    assert len(set(got.tolist())) == got.size or np.unique(pts, axis=0).shape[0] < got.size
