"""Shape-space registration: analytic gradients, recovery of a known instance from a partial view, errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp.errors import InvalidPoseError, NonFiniteError, RegistrationError, TooFewPointsError
from regrasp.shape.registration import RegistrationConfig, _Problem, _State, register
from regrasp.shape.synthetic import partial_view

CAMERA = np.array([0.0, 0.0, 1.3])


def _pose(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


# The object lies on its side about 0.8 m in front of the camera, as in the paper's scenes.
T_WORLD_OBJ = _pose([np.pi / 2, 0.0, 0.0], [0.6, 0.1, 0.75]) @ _pose([0.0, 0.0, 0.5], [0.0, 0.0, 0.0])


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(R).magnitude()))


@pytest.mark.parametrize("free_shape", [True, False])
def test_cost_gradient_matches_central_differences(free_shape):
    rng = np.random.default_rng(0)
    n, k = 40, 3
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    state = _State(Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix(), rng.normal(size=3) * 0.1, 0.05,
                   rng.normal(size=k))
    problem = _Problem(rng.normal(size=(n, 3)) * 0.05, rng.normal(size=(n, 3)) * 0.05,
                       rng.normal(size=(n, 3, k)) * 0.01, normals, state, rng.normal(size=3) * 0.05,
                       RegistrationConfig(huber=0.03), free_shape=free_shape)
    x = rng.normal(size=problem.x0().shape) * 0.5
    _, grad = problem.cost_and_grad(x)
    h = 1e-6
    numeric = np.array([
        (problem.cost_and_grad(x + h * e)[0] - problem.cost_and_grad(x - h * e)[0]) / (2 * h) for e in np.eye(x.size)
    ])
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-7)


def test_point_weights_enter_cost_and_gradient():
    rng = np.random.default_rng(2)
    n, k = 30, 2
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    state = _State(Rotation.from_rotvec([0.1, 0.4, -0.2]).as_matrix(), rng.normal(size=3) * 0.1, -0.03,
                   rng.normal(size=k))
    args = (rng.normal(size=(n, 3)) * 0.05, rng.normal(size=(n, 3)) * 0.05, rng.normal(size=(n, 3, k)) * 0.01,
            normals, state, rng.normal(size=3) * 0.05, RegistrationConfig(huber=0.03))
    weights = rng.uniform(0.5, 5.0, n)
    weighted = _Problem(*args, free_shape=True, weights=weights)
    x = rng.normal(size=weighted.x0().shape) * 0.5
    _, grad = weighted.cost_and_grad(x)
    h = 1e-6
    numeric = np.array([(weighted.cost_and_grad(x + h * e)[0] - weighted.cost_and_grad(x - h * e)[0]) / (2 * h)
                        for e in np.eye(x.size)])
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-7)
    # Equal weights of any size are no weights (they are normalised to mean 1).
    plain = _Problem(*args, free_shape=True)
    equal = _Problem(*args, free_shape=True, weights=np.full(n, 7.0))
    assert equal.cost_and_grad(x)[0] == pytest.approx(plain.cost_and_grad(x)[0], rel=1e-12)
    assert weighted.cost_and_grad(x)[0] != pytest.approx(plain.cost_and_grad(x)[0], rel=1e-3)


@pytest.fixture(scope="module")
def view(toy_category):
    instance = toy_category.training[3]
    observed = partial_view(instance.mesh, T_WORLD_OBJ, CAMERA, 800, np.random.default_rng(1), noise=0.0015)
    return instance, observed


@pytest.mark.parametrize("angle_deg, shift", [(20.0, 0.03), (30.0, 0.05)])
def test_registration_of_a_training_instance_recovers_it(toy_space, view, angle_deg, shift):
    instance, observed = view
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    T_init = T_WORLD_OBJ @ _pose(np.radians(angle_deg) * axis, shift * np.array([0.6, 0.0, -0.8]))
    fit = register(toy_space, observed, T_init, camera_position=CAMERA)
    # The deformed model lies on the instance's true (full) surface, also on the side the camera missed.
    T_obj_fit = np.linalg.inv(T_WORLD_OBJ) @ fit.T_world_obj
    fitted_in_true_obj = fit.mesh.vertices @ T_obj_fit[:3, :3].T + T_obj_fit[:3, 3]
    assert np.median(instance.mesh.nearest.on_surface(fitted_in_true_obj)[1]) < 3e-3
    # The functional grasp carried onto the view matches the instance's own.
    transfer = fit.transfer_functional()
    truth = T_WORLD_OBJ @ instance.T_obj_functional
    assert np.linalg.norm(transfer.T_world_functional[:3, 3] - truth[:3, 3]) < 8e-3
    assert _angle_deg(transfer.T_world_functional[:3, :3].T @ truth[:3, :3]) < 6.0
    true_point = T_WORLD_OBJ[:3, :3] @ instance.functional_point + T_WORLD_OBJ[:3, 3]
    assert np.linalg.norm(transfer.functional_point_world - true_point) < 8e-3
    assert fit.rms_distance < 4e-3 and np.isfinite(fit.cost)
    assert isinstance(fit.converged, bool) and 1 <= fit.iterations <= RegistrationConfig().outer_iterations


def test_warping_the_canonical_points_reproduces_the_fitted_mesh(toy_space, view):
    _, observed = view
    fit = register(toy_space, observed, T_WORLD_OBJ, config=RegistrationConfig(init_angle_deg=0.0))
    vertices, faces = toy_space.surface()
    np.testing.assert_allclose(fit.warp_points(vertices), fit.mesh.vertices, atol=1e-12)
    np.testing.assert_allclose(fit.mesh.vertices, fit.scale * toy_space.mesh(fit.code).vertices, atol=1e-12)
    np.testing.assert_array_equal(fit.mesh.faces, faces)
    np.testing.assert_allclose(fit.warp_points(toy_space.vertices), fit.scale * toy_space.deformed_vertices(fit.code),
                               atol=1e-12)
    # A pose carried by the fit: position as the points, rotation a proper rotation.
    T = fit.warp_pose(toy_space.T_obj_functional)
    np.testing.assert_allclose(T[:3, 3], fit.warp_points(toy_space.T_obj_functional[None, :3, 3])[0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_bad_input_raises_typed_errors(toy_space, view):
    _, observed = view
    with pytest.raises(TooFewPointsError):
        register(toy_space, observed[:5], T_WORLD_OBJ)
    bad = observed.copy()
    bad[0, 0] = np.nan
    with pytest.raises(NonFiniteError):
        register(toy_space, bad, T_WORLD_OBJ)
    with pytest.raises(RegistrationError):
        register(toy_space, observed + [1.0, 0.0, 0.0], T_WORLD_OBJ)
    skewed = T_WORLD_OBJ.copy()
    skewed[:3, :3] *= 1.5
    with pytest.raises(InvalidPoseError):
        register(toy_space, observed, skewed)


def test_functional_transfer_rotation_follows_a_rigidly_turned_space(toy_space):
    # A space whose every code means the same rigid motion (R, t) of the canonical model: the carried
    # grasp is that motion of the canonical grasp, by either rotation rule, and the point moves with it.
    import dataclasses

    from regrasp.errors import ConfigError
    from regrasp.shape.field import DeformationField
    from regrasp.shape.registration import ShapeFit

    R = Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix()
    t = np.array([0.01, -0.02, 0.005])
    rigid = DeformationField(toy_space.centres, np.zeros_like(toy_space.centres), toy_space.beta,
                             linear=R - np.eye(3), offset=t)
    space = dataclasses.replace(toy_space, mean=rigid.parameters(), basis=np.zeros((1, rigid.parameters().size)),
                                explained=np.ones(1), training_codes=np.zeros((toy_space.training_codes.shape[0], 1)))
    fit = ShapeFit(space, np.zeros(1), 1.0, T_WORLD_OBJ, 0.0, True, 1, 0.0)
    expected = np.eye(4)
    expected[:3, :3], expected[:3, 3] = R, t
    expected = expected @ space.T_obj_functional
    for rotation in ("surface", "jacobian"):
        transfer = fit.transfer_functional(rotation=rotation)
        np.testing.assert_allclose(transfer.T_obj_functional, expected, atol=1e-9)
        np.testing.assert_allclose(transfer.T_world_functional, T_WORLD_OBJ @ expected, atol=1e-9)
        np.testing.assert_allclose(transfer.functional_point_obj, R @ space.functional_point + t, atol=1e-12)
    with pytest.raises(ConfigError):
        fit.transfer_functional(rotation="twist")
    with pytest.raises(ConfigError):
        fit.transfer_functional(radius=0.0)
