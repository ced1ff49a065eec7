"""Rigid registration: recovery of known transforms, flips, the baseline, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from geometry_helpers import asymmetric_part, partial_view
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from regrasp.errors import (
    InputError,
    InvalidPoseError,
    NonFiniteError,
    RegistrationError,
    ShapeError,
    TooFewPointsError,
    UnknownNameError,
)
from regrasp.geometry import icp
from regrasp.geometry.transforms import compose, invert, pose_error, pose_from_rotvec, transform_points

# The part's pose in the "camera" (source) frame: 0.7 m in front, turned.
T_CAM_OBJ = pose_from_rotvec([0.4, -1.1, 0.3], [0.05, -0.02, 0.7])
T_OBJ_CAM = invert(T_CAM_OBJ)

# Module-level copies for the hypothesis test (function-scoped fixtures do not mix with @given).
_PART = asymmetric_part()
_TARGET = icp.RegistrationTarget(trimesh.sample.sample_surface(_PART, 12000, seed=7)[0], voxel=0.003)


@pytest.fixture(scope="module")
def target(part_samples):
    return icp.RegistrationTarget(part_samples, voxel=0.003)


def view(part, rng, *, noise=0.0, outliers=0):
    """A one-sided view of the part from the camera, in the camera frame (source frame)."""
    pts_obj = partial_view(part, T_OBJ_CAM[:3, 3], 3000, rng, noise=noise)
    pts_cam = transform_points(T_CAM_OBJ, pts_obj)
    if outliers:
        pts_cam = np.concatenate([pts_cam, pts_cam.mean(axis=0) + rng.uniform(-0.15, 0.15, (outliers, 3))])
    return pts_cam


def perturbed(T_obj_cam, angle_deg, trans_m, rng, *, axis=None):
    """Return T_obj_cam with the object turned by angle about its centre region and shifted."""
    ax = rng.normal(size=3) if axis is None else np.asarray(axis, float)
    ax /= np.linalg.norm(ax)
    shift = rng.normal(size=3)
    shift *= trans_m / np.linalg.norm(shift)
    return compose(pose_from_rotvec(np.radians(angle_deg) * ax, shift), T_obj_cam)


def object_error(T_est, T_true):
    """Error of the object pose in the camera frame (rotation deg, origin displacement m)."""
    return pose_error(invert(T_est), invert(T_true))


# GICP's plane-to-plane residual has a narrower basin than point-to-plane on this box-like part.
@pytest.mark.parametrize("method, angle", [("plane", 25.0), ("gicp", 5.0), ("point", 10.0)])
def test_recovers_a_known_transform_clean(part, target, method, angle):
    rng = np.random.default_rng(0)
    src = view(part, rng)
    for _ in range(3):
        T_init = perturbed(T_OBJ_CAM, angle, 0.02, rng)
        res = icp.register(src, target, T_init=T_init, method=method)
        err = object_error(res.T_target_source, T_OBJ_CAM)
        assert err.rot_deg < 0.3 and err.trans_m < 0.001, err
        assert res.inlier_fraction > 0.95 and res.rmse < 0.002 and res.iterations > 0


def test_recovers_a_known_transform_noisy_with_outliers(part, target):
    rng = np.random.default_rng(1)
    src = view(part, rng, noise=0.0015, outliers=60)
    T_init = perturbed(T_OBJ_CAM, 25.0, 0.025, rng)
    res = icp.register(src, target, T_init=T_init)
    err = object_error(res.T_target_source, T_OBJ_CAM)
    assert err.rot_deg < 1.0 and err.trans_m < 0.002, err
    assert 0.8 < res.inlier_fraction < 1.0  # the outliers do not fit


def test_point_to_point_baseline_recovers_a_small_error(part, target):
    rng = np.random.default_rng(2)
    src = view(part, rng)
    T_init = perturbed(T_OBJ_CAM, 8.0, 0.01, rng)
    res = icp.icp_point_to_point(src, target.points, T_init=T_init, max_iterations=80)
    err = object_error(res.T_target_source, T_OBJ_CAM)
    assert err.rot_deg < 1.0 and err.trans_m < 0.002, err


@pytest.mark.parametrize("angle, axis", [(180.0, (1.0, 0.0, 0.0)), (90.0, (0.0, 0.0, 1.0)), (180.0, (0.0, 0.0, 1.0))])
def test_multi_hypothesis_recovers_flips_where_plain_icp_fails(part, target, angle, axis):
    rng = np.random.default_rng(3)
    src = view(part, rng, noise=0.001)
    # turn the object about its own centre (in the object frame) by the flip angle
    c = part.bounds.mean(axis=0)
    R = Rotation.from_rotvec(np.radians(angle) * np.asarray(axis)).as_matrix()
    flip = np.eye(4)
    flip[:3, :3] = R
    flip[:3, 3] = c - R @ c
    T_init = compose(flip, T_OBJ_CAM)
    plain = icp.register(src, target, T_init=T_init)
    assert object_error(plain.T_target_source, T_OBJ_CAM).rot_deg > 10.0  # stuck in the flipped basin
    multi = icp.register_multi(src, target, T_init=T_init, hypotheses=None)
    err = object_error(multi.T_target_source, T_OBJ_CAM)
    assert err.rot_deg < 1.0 and err.trans_m < 0.002, err
    assert multi.inlier_fraction > plain.inlier_fraction
    # the cube group holds these exact flips too
    from regrasp.geometry.rotations import cube_rotations

    cube = icp.register_multi(src, target, T_init=T_init, hypotheses=cube_rotations())
    assert object_error(cube.T_target_source, T_OBJ_CAM).rot_deg < 1.0


def test_multi_keeps_a_good_initial_guess(part, target):
    rng = np.random.default_rng(4)
    src = view(part, rng, noise=0.001)
    res = icp.register_multi(src, target, T_init=T_OBJ_CAM)
    assert object_error(res.T_target_source, T_OBJ_CAM).rot_deg < 0.5


def test_fit_score_prefers_the_true_pose(part, target):
    rng = np.random.default_rng(5)
    src = view(part, rng)
    good = icp.fit_score(T_OBJ_CAM, src, target, inlier_distance=0.003)
    bad = icp.fit_score(perturbed(T_OBJ_CAM, 90.0, 0.0, rng), src, target, inlier_distance=0.003)
    assert good[0] > 0.97 and good[1] < 0.002
    assert bad[0] < good[0]


def test_prepared_target_equals_raw_points(part, part_samples, target):
    rng = np.random.default_rng(6)
    src = view(part, rng)
    T_init = perturbed(T_OBJ_CAM, 10.0, 0.01, rng)
    a = icp.register(src, target, T_init=T_init)
    b = icp.register(src, part_samples, T_init=T_init)
    np.testing.assert_allclose(a.T_target_source, b.T_target_source, atol=1e-9)


def test_bad_inputs_raise_typed_errors(part_samples, target):
    good = part_samples[:500]
    with pytest.raises(NonFiniteError):
        icp.register(np.r_[good, [[np.nan, 0, 0]]], target)
    with pytest.raises(TooFewPointsError):
        icp.register(good[:3], target)
    with pytest.raises(TooFewPointsError):
        icp.register(np.zeros((0, 3)), target)
    with pytest.raises(TooFewPointsError):  # many points, but all in one voxel
        icp.register(np.zeros((50, 3)), target)
    with pytest.raises(ShapeError):
        icp.register(good[:, :2], target)
    with pytest.raises(InvalidPoseError):
        icp.register(good, target, T_init=np.diag([1.0, 1.0, 1.0, 2.0]))
    with pytest.raises(InvalidPoseError):
        icp.register_multi(good, target, T_init=2 * np.eye(4))
    with pytest.raises(UnknownNameError):
        icp.register(good, target, method="ndt")
    with pytest.raises(UnknownNameError):
        icp.register_multi(good, target, pivot="elsewhere")
    with pytest.raises(InvalidPoseError):
        icp.register_multi(good, target, hypotheses=2 * np.eye(3)[None])
    with pytest.raises(TooFewPointsError):
        icp.RegistrationTarget(good[:5])
    with pytest.raises(NonFiniteError):
        icp.icp_point_to_point(good, np.full((10, 3), np.inf))
    with pytest.raises(RegistrationError):  # a metre away: nothing to pair
        icp.register(good, target, T_init=pose_from_rotvec([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
    with pytest.raises(ValueError):  # InputError is a ValueError
        icp.register(good, target, max_correspondence_distance=-1.0)


def test_back_face_culling_keeps_a_thin_wall_on_its_seen_side():
    # A 4 mm slab seen from above: started 4.5 mm low, plain ICP snaps the top-face view onto the
    # bottom face; matching only surfaces that face the camera keeps it on the top.
    slab = trimesh.creation.box((0.12, 0.10, 0.004))
    pts, faces = trimesh.sample.sample_surface(slab, 20000, seed=3)
    target = icp.RegistrationTarget(pts, normals=slab.face_normals[faces], voxel=0.002, view_directions=24)
    assert target.has_views
    rng = np.random.default_rng(8)
    src = np.c_[rng.uniform(-0.05, 0.05, (2000, 2)), np.full(2000, 0.002)]
    T_init = pose_from_rotvec([0.0, 0.0, 0.0], [0.0, 0.0, -0.0045])
    camera = np.array([0.0, 0.0, 0.6])  # in the source frame (here the same as the target frame)
    kwargs = dict(T_init=T_init, max_correspondence_distance=0.01, final_distance=0.003)
    plain = icp.register(src, target, **kwargs)
    culled = icp.register(src, target, viewpoint=camera, **kwargs)
    assert abs(plain.T_target_source[2, 3] + 0.004) < 0.0005  # on the bottom face
    assert abs(culled.T_target_source[2, 3]) < 0.0005  # on the top face
    # the culled view from above holds the top face and the rims, not the bottom
    top = target.surface_facing(camera)
    interior = (np.abs(top.points[:, 0]) < 0.055) & (np.abs(top.points[:, 1]) < 0.045)
    assert np.all(top.points[interior, 2] > 0.0019)
    seen = icp.fit_score(np.eye(4), src, target, inlier_distance=0.0025, viewpoint=camera)
    below = icp.fit_score(T_init, src, target, inlier_distance=0.0025, viewpoint=camera)
    assert seen[0] > 0.99 and below[0] < 0.1  # only points near the rims still fit


def test_culled_registration_recovers_the_part(part, part_samples):
    pts, faces = trimesh.sample.sample_surface(part, 12000, seed=9)
    target = icp.RegistrationTarget(pts, normals=part.face_normals[faces], voxel=0.003, view_directions=32)
    rng = np.random.default_rng(10)
    src = view(part, rng, noise=0.001)
    res = icp.register(src, target, T_init=perturbed(T_OBJ_CAM, 25.0, 0.02, rng), viewpoint=np.zeros(3))
    err = object_error(res.T_target_source, T_OBJ_CAM)
    assert err.rot_deg < 1.0 and err.trans_m < 0.002, err
    with pytest.raises(ShapeError):
        icp.RegistrationTarget(pts, normals=part.face_normals[faces][:10])


@settings(max_examples=8, deadline=None)
@given(st.floats(0.0, 20.0), st.floats(0.0, 0.02), st.integers(0, 2**16))
def test_any_moderate_error_is_recovered(angle, shift, seed):
    rng = np.random.default_rng(seed)
    part = _PART
    target = _TARGET
    src = view(part, rng, noise=0.0005)
    res = icp.register(src, target, T_init=perturbed(T_OBJ_CAM, angle, shift, rng))
    err = object_error(res.T_target_source, T_OBJ_CAM)
    assert err.rot_deg < 0.5 and err.trans_m < 0.001, err


def test_coarse_points_pull_in_on_a_subset_and_end_on_every_point(part, target):
    # The stages before the last on 150 of the view's points: the same pose to a fraction of a
    # millimetre, the score measured on all of them; a schedule of one stage is unchanged.
    rng = np.random.default_rng(11)
    src = view(part, rng, noise=0.001, outliers=30)
    for _ in range(3):
        T_init = perturbed(T_OBJ_CAM, 25.0, 0.02, rng)
        full = icp.register(src, target, T_init=T_init)
        sub = icp.register(src, target, T_init=T_init, coarse_points=150)
        assert object_error(sub.T_target_source, T_OBJ_CAM).rot_deg < 1.0
        assert object_error(sub.T_target_source, full.T_target_source).trans_m < 0.0005
        assert abs(sub.inlier_fraction - full.inlier_fraction) < 0.01
    T_init = perturbed(T_OBJ_CAM, 5.0, 0.005, rng)
    one = icp.register(src, target, T_init=T_init, robust=False)
    same = icp.register(src, target, T_init=T_init, robust=False, coarse_points=150)
    np.testing.assert_array_equal(one.T_target_source, same.T_target_source)
    with pytest.raises(InputError):
        icp.register(src, target, T_init=T_init, coarse_points=3)


@pytest.mark.parametrize("method", ["plane", "point"])
def test_source_covariances_are_left_out_only_where_the_factor_ignores_them(part, target, method):
    # Point-to-plane and point-to-point ICP read the target's normals and the source's points only: a
    # source prepared without covariances aligns to the same pose bit for bit. GICP still gets them.
    rng = np.random.default_rng(4)
    src = view(part, rng, noise=0.001)
    T_init = perturbed(T_OBJ_CAM, 15.0, 0.01, rng)
    kind = icp.METHODS[method]
    lean = icp._prepare_source(src, 0.005, 1, method=kind)
    full = icp._prepare_source(src, 0.005, 1, method=icp.METHODS["gicp"])
    assert np.any(np.asarray(full.cloud.covs())[:, :3, :3])  # GICP's copy has them
    args = dict(method=kind, distances=[0.03, 0.01, 0.005], max_iterations=30, num_threads=1)
    T_lean, it_lean, _ = icp._align(target, lean, T_init, **args)
    T_full, it_full, _ = icp._align(target, full, T_init, **args)
    np.testing.assert_array_equal(T_lean, T_full)
    assert it_lean == it_full
    err = object_error(T_lean, T_OBJ_CAM)
    assert err.rot_deg < 1.0 and err.trans_m < 0.002, err
