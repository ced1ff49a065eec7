"""Sphere/EDT collision model: covers, distance fields, MuJoCo's filter and verdicts against MuJoCo."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from regrasp.errors import ShapeError, UnknownNameError
from regrasp.robot.collision import (
    CollisionModel,
    DistanceField,
    geom_signed_distance,
    mujoco_may_collide,
    never_colliding_pairs,
    spheres_from_mujoco_geoms,
)
from regrasp.robot.kinematics import ArmKinematics

MODEL = mujoco.MjModel.from_xml_path(str(Path(__file__).with_name("test_dual_arm.xml")))
BOX, SPHERE, CAPSULE, CYLINDER = (int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_SPHERE),
                                  int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER))


def _arms() -> dict[str, ArmKinematics]:
    return {s: ArmKinematics.from_mujoco(MODEL, [f"{s}_j{i}" for i in range(1, 8)], f"{s}_tip") for s in "lr"}


@pytest.fixture(scope="module")
def arms() -> dict[str, ArmKinematics]:
    return _arms()


@pytest.fixture(scope="module")
def model(arms) -> CollisionModel:
    return CollisionModel.from_mujoco(MODEL, arms, tolerance=0.004, voxel_size=0.01)


def _surface_points(gtype: int, size: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """Points on a primitive's surface (geom frame): project random points along the SDF gradient."""
    p = rng.uniform(-1, 1, (n, 3)) * (np.r_[size[0], size[0], size[0] + size[1]] if gtype == CAPSULE
                                      else np.r_[size[0], size[0], size[1]] if gtype == CYLINDER else size)
    for _ in range(30):
        d = geom_signed_distance(gtype, size, p)
        g = np.stack([(geom_signed_distance(gtype, size, p + 1e-6 * e) - d) / 1e-6 for e in np.eye(3)], axis=1)
        p = p - d[:, None] * g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
    return p


@pytest.mark.parametrize("gtype,size", [
    (BOX, np.array([0.04, 0.015, 0.05])), (BOX, np.array([0.058, 0.066, 0.04])),
    (CAPSULE, np.array([0.04, 0.1, 0.0])), (CYLINDER, np.array([0.033, 0.008, 0.0])),
    (CYLINDER, np.array([0.02, 0.06, 0.0])),
])
def test_sphere_covers_contain_the_geom_and_protrude_at_most_the_tolerance(gtype, size):
    from regrasp.robot.collision import _cover_capsule, _cover_solid

    tol = 0.004
    centers, radii = _cover_capsule(size[0], size[1], tol) if gtype == CAPSULE else _cover_solid(gtype, size, tol)
    rng = np.random.default_rng(0)
    surface = _surface_points(gtype, size, rng, 4000)
    assert np.abs(geom_signed_distance(gtype, size, surface)).max() < 1e-6
    inside = np.linalg.norm(surface[:, None] - centers[None], axis=2) <= radii[None] + 1e-9
    assert inside.any(axis=1).all()
    dirs = rng.normal(size=(300, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    shell = (centers[:, None] + radii[:, None, None] * dirs[None]).reshape(-1, 3)
    assert geom_signed_distance(gtype, size, shell).max() <= tol + 1e-9


def test_spheres_from_mujoco_geoms_in_body_frame():
    covers = spheres_from_mujoco_geoms(MODEL, ["l_upper", "l_hand"], tolerance=0.004)
    assert {c.geom for c in covers} == {"l_upper", "l_palm"}
    upper = next(c for c in covers if c.geom == "l_upper")
    # fromto 0 0 -0.04 .. 0 0 -0.28: centres on the segment, radii just above 0.045.
    assert np.allclose(upper.centers[:, :2], 0.0) and upper.centers[:, 2].min() == pytest.approx(-0.28)
    assert np.all(upper.radii >= 0.045) and np.all(upper.radii <= 0.049)
    with pytest.raises(UnknownNameError):
        spheres_from_mujoco_geoms(MODEL, ["nope"])


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
def test_box_field_matches_the_exact_distance(x, y, z):
    T = np.eye(4)
    T[:3, :3] = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    T[:3, 3] = [0.02, -0.01, 0.0]
    half = np.array([0.1, 0.05, 0.08])
    fld = DistanceField.from_boxes([(T, half)], bounds=[[-0.4] * 3, [0.4] * 3], voxel_size=0.01)
    p = np.array([x, y, z])
    exact = geom_signed_distance(BOX, half, ((p - T[:3, 3]) @ T[:3, :3])[None])[0]
    # Trilinear interpolation of an exact SDF: exact on flat regions, off by a fraction of a voxel at edges.
    assert fld.distance(p) == pytest.approx(exact, abs=0.004)
    assert fld.distance(p) <= exact + 0.004


def test_edt_of_rasterised_boxes_and_points_agrees_with_exact_field():
    bounds = [[-0.3, -0.3, -0.3], [0.3, 0.3, 0.3]]
    T = np.eye(4)
    half = np.array([0.1, 0.08, 0.05])
    exact = DistanceField.from_boxes([(T, half)], bounds=bounds, voxel_size=0.01)
    edt = DistanceField.from_boxes([(T, half)], bounds=bounds, voxel_size=0.01, exact=False)
    rng = np.random.default_rng(1)
    p = rng.uniform(-0.28, 0.28, (500, 3))
    assert np.abs(edt.distance(p) - exact.distance(p)).max() < 0.015  # rasterising costs up to ~1.5 voxels
    inside = np.all(np.abs(p) < half - 0.015, axis=1)
    assert np.all(edt.distance(p[inside]) < 0)  # signed: negative inside
    cloud = rng.uniform(-1, 1, (3000, 3)) * [0.2, 0.2, 0.0]  # a flat patch at z = 0
    fld = DistanceField.from_points(cloud, bounds=bounds, voxel_size=0.01)
    assert fld.distance(np.array([0.0, 0.0, 0.1])) == pytest.approx(0.1, abs=0.011)


def test_field_off_the_grid_is_a_lower_bound():
    fld = DistanceField.from_boxes([(np.eye(4), np.full(3, 0.05))], bounds=[[-0.2] * 3, [0.2] * 3], voxel_size=0.01)
    far = np.array([[1.0, 0.0, 0.0], [0.0, -0.7, 0.3]])
    true = np.linalg.norm(np.maximum(np.abs(far) - 0.05, 0), axis=1)
    assert np.all(fld.distance(far) <= true + 1e-9)
    with pytest.raises(ShapeError):
        fld.distance(np.zeros((3, 2)))


def test_filter_follows_mujoco():
    g = {mujoco.mj_id2name(MODEL, mujoco.mjtObj.mjOBJ_GEOM, i): i for i in range(MODEL.ngeom)}
    assert not mujoco_may_collide(MODEL, g["torso"], g["l_shoulder"])  # <exclude>
    assert not mujoco_may_collide(MODEL, g["l_upper"], g["l_fore"])  # parent and child
    assert not mujoco_may_collide(MODEL, g["torso"], g["head"])  # same body
    assert mujoco_may_collide(MODEL, g["table"], g["l_palm"])
    assert mujoco_may_collide(MODEL, g["l_palm"], g["r_palm"])
    assert mujoco_may_collide(MODEL, g["l_upper"], g["l_palm"])


def test_verdicts_agree_with_mujoco_and_miss_nothing_deep(arms, model):
    rng = np.random.default_rng(2)
    N = 300
    q = {s: k.random_configurations(N, rng) for s, k in arms.items()}
    res = model.check(q)
    data = mujoco.MjData(MODEL)
    adr = {s: [MODEL.joint(j).qposadr[0] for j in k.joint_names] for s, k in arms.items()}
    depth = np.zeros(N)
    for b in range(N):
        data.qpos[:] = MODEL.qpos0
        for s in arms:
            data.qpos[adr[s]] = q[s][b]
        mujoco.mj_forward(MODEL, data)
        depth[b] = -data.contact.dist[: data.ncon].min() if data.ncon else -1.0
    mj = depth > 0
    assert 0.05 < mj.mean() < 0.95  # the sample has both verdicts
    assert np.mean(mj == res.colliding) >= 0.99
    assert not np.any(mj & ~res.colliding & (depth > 0.01))
    # Clearance agrees in sign with the verdict, and penetration depths are of the same size.
    assert np.array_equal(res.colliding, res.clearance < 0)
    both = mj & res.colliding
    assert np.median(np.abs(-res.clearance[both] - depth[both])) < 0.02


def test_known_configurations(arms, model):
    # Arms hanging down at their reference pose: free. Left arm swung through the torso: colliding.
    q0 = {s: k.qpos0[None].copy() for s, k in arms.items()}
    free = model.check(q0)
    assert not free.colliding[0] and free.clearance[0] > 0.0
    hit = {s: k.qpos0[None].copy() for s, k in arms.items()}
    hit["l"][0, 1] = -0.2  # roll toward the torso
    hit["l"][0, 0] = -1.5  # pitch forward, over the table
    hit["l"][0, 3] = -2.0  # elbow bent down into the table
    res = model.check({"l": np.vstack([q0["l"], hit["l"]]), "r": np.vstack([q0["r"], q0["r"]])})
    data = mujoco.MjData(MODEL)
    data.qpos[:] = MODEL.qpos0
    data.qpos[[MODEL.joint(j).qposadr[0] for j in arms["l"].joint_names]] = hit["l"][0]
    mujoco.mj_forward(MODEL, data)
    assert bool(np.any(data.contact.dist[: data.ncon] < 0)) == bool(res.colliding[1])


def test_attached_sphere_and_point_cloud(arms, model):
    q0 = {s: k.qpos0[None].copy() for s, k in arms.items()}
    tip = arms["l"].forward(q0["l"])[0]
    # A big held sphere at the left tip reaches the right arm's hand region only if large enough.
    held = model.with_attached_sphere("l", [0.0, 0.0, 0.0], 0.05)
    assert not held.check(q0).colliding[0]  # it overlaps its own hand, which holds it
    tip_r = arms["r"].forward(q0["r"])[0, :3, 3]
    gap = np.linalg.norm(tip[:3, 3] - tip_r)
    big = model.with_attached_sphere("l", [0.0, 0.0, 0.0], gap)  # reaches the other hand
    assert big.check(q0).colliding[0]
    # A point cloud right at the left tip: the hand collides with it.
    cloud = tip[:3, 3] + np.random.default_rng(3).normal(0, 0.01, (200, 3))
    assert model.with_points(cloud).check(q0).colliding[0]
    with pytest.raises(UnknownNameError):
        model.with_attached_sphere("x", [0, 0, 0], 0.05)


def test_bad_configurations_raise(arms, model):
    with pytest.raises(UnknownNameError):
        model.check({"l": arms["l"].qpos0[None]})
    with pytest.raises(ShapeError):
        model.check({"l": np.zeros((2, 7)), "r": np.zeros((3, 7))})


def test_never_colliding_pairs_are_within_one_arm(arms):
    pairs = never_colliding_pairs(MODEL, arms, np.random.default_rng(4), samples=100)
    for a, b in pairs:
        assert a[0] == b[0]  # test model geoms are named l_* / r_*: same side


def test_exact_distance_of_primitive_fields_and_fallback_for_edt():
    # Two boxes meeting at a crease: trilinear interpolation may underestimate there, exact does not.
    A, B = np.eye(4), np.eye(4)
    B[:3, 3] = [0.1, 0.0, 0.1]
    half = np.array([0.1, 0.1, 0.05])
    fld = DistanceField.from_boxes([(A, half), (B, half)], bounds=[[-0.4] * 3, [0.4] * 3], voxel_size=0.02)
    rng = np.random.default_rng(5)
    p = rng.uniform(-0.35, 0.35, (2000, 3))
    exact = np.minimum(geom_signed_distance(BOX, half, p), geom_signed_distance(BOX, half, p - B[:3, 3]))
    np.testing.assert_allclose(fld.exact_distance(p), exact, atol=1e-12)
    assert np.abs(fld.distance(p) - exact).max() > 1e-4  # the grid alone is not exact at 2 cm voxels
    edt = DistanceField.from_points(p[:10], bounds=[[-0.4] * 3, [0.4] * 3], voxel_size=0.02)
    np.testing.assert_array_equal(edt.exact_distance(p[:50]), edt.distance(p[:50]))


def test_exact_stage_primitives_against_brute_force():
    from regrasp.robot.collision import _boxes_overlap, _segment_clearance

    rng = np.random.default_rng(6)
    n = 200

    def poses(k: int) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        T = np.tile(np.eye(4), (k, 1, 1))
        T[:, :3, :3] = Rotation.random(k, random_state=7).as_matrix()
        T[:, :3, 3] = rng.uniform(-0.15, 0.15, (k, 3))
        return T

    Ta, Tb = poses(n), poses(n)
    Tb[:, :3, :3] = Tb[::-1, :3, :3]
    ha, hb = rng.uniform(0.02, 0.08, (n, 3)), rng.uniform(0.02, 0.08, (n, 3))
    # Boxes overlap iff some point of a dense sample of A lies inside B (up to the sample's resolution).
    g = np.linspace(-1, 1, 15)
    unit = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    got = _boxes_overlap(Ta, ha, Tb, hb)
    for k in range(n):
        pts = (unit * ha[k]) @ Ta[k, :3, :3].T + Ta[k, :3, 3]
        d = geom_signed_distance(BOX, hb[k], (pts - Tb[k, :3, 3]) @ Tb[k, :3, :3]).min()
        if abs(d) > 0.01:  # far from touching: the sample's verdict is reliable
            assert got[k] == (d < 0), k
    # Capsule against a box: the ternary search matches a dense scan along the segment.
    size = np.column_stack([rng.uniform(0.01, 0.04, n), rng.uniform(0.0, 0.1, n), np.zeros(n)])
    types = np.full(n, CAPSULE)
    clear = _segment_clearance(Ta, size, types, BOX, Tb, hb)
    t = np.linspace(-1, 1, 2001)
    for k in range(0, n, 10):
        pts = Ta[k, :3, 3] + (t * size[k, 1])[:, None] * Ta[k, :3, 2]
        brute = geom_signed_distance(BOX, hb[k], (pts - Tb[k, :3, 3]) @ Tb[k, :3, :3]).min() - size[k, 0]
        assert clear[k] == pytest.approx(brute, abs=1e-4)


def test_narrowphase_only_removes_false_alarms(arms, model):
    from dataclasses import replace

    rng = np.random.default_rng(8)
    q = {s: k.random_configurations(300, rng) for s, k in arms.items()}
    exact = model.check(q)
    spheres = replace(model, narrowphase=False).check(q)
    assert not np.any(exact.colliding & ~spheres.colliding)  # the exact stage never adds a collision
    assert np.all(exact.clearance >= spheres.clearance - 1e-9)
