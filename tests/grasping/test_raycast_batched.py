"""The batched (Embree) ray caster against exact geometry and against the MuJoCo per-ray reference."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from tests.grasping.conftest import box_on_table, yawed

from regrasp.errors import MeshError, ShapeError, UnknownNameError
from regrasp.grasping import MeshRayCaster, pad_contact, robust_quality, sample_support_grasps
from regrasp.grasping.quality import QualityParams
from regrasp.grasping.raycast import BACKENDS

HALF = np.array([0.05, 0.03, 0.1])  # the test box's half extents


@pytest.fixture(scope="module")
def box() -> trimesh.Trimesh:
    return trimesh.creation.box(2 * HALF)


@pytest.fixture(scope="module")
def casters(box):
    """One caster per backend on the box."""
    return {b: MeshRayCaster(box, backend=b) for b in BACKENDS}


def _slab(o: np.ndarray, d: np.ndarray) -> tuple[float, np.ndarray] | None:
    """Exact first hit (t >= 0) of the ray o + t d (|d| = 1) with the box |x_i| <= HALF_i: (t, outward normal)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t1, t2 = (-HALF - o) / d, (HALF - o) / d
    lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
    t_in, t_out = np.max(lo), np.min(hi)
    if t_out < max(t_in, 0.0):
        return None
    if t_in >= 0.0:  # from outside: the entering face, whose normal faces the origin
        k = int(np.argmax(lo))
        n = np.zeros(3)
        n[k] = -np.sign(d[k])
        return float(t_in), n
    k = int(np.argmin(hi))  # from inside: the exit face, facing away from the origin
    n = np.zeros(3)
    n[k] = np.sign(d[k])
    return float(t_out), n


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


vec3 = st.tuples(*[st.floats(-0.3, 0.3, allow_nan=False)] * 3).map(np.array)


@settings(max_examples=150, deadline=None)
@given(o=vec3, d=vec3)
def test_box_hits_match_the_slab_solution(casters, o, d):
    assume(np.linalg.norm(d) > 1e-3)
    d = d / np.linalg.norm(d)
    # Away from the ambiguous cases: origin on the surface, a hit on an edge, a ray grazing a face.
    gap = np.abs(np.abs(o) - HALF)
    assume(not (np.all(np.abs(o) <= HALF + 1e-6) and gap.min() < 1e-6))
    expected = _slab(o, d)
    if expected is not None:
        p = o + expected[0] * d
        assume(np.sum(np.abs(np.abs(p) - HALF) < 1e-5) == 1)
        assume(abs(d @ expected[1]) > 1e-3)
    for backend, caster in casters.items():
        hits = caster.cast(o[None], d[None])
        if expected is None:
            assert not hits.hit[0], backend
            assert hits.distance[0] == np.inf and not hits.normal[0].any()
        else:
            assert hits.hit[0], backend
            tol = 1e-9 if backend == "embree" else 1e-6  # MuJoCo keeps vertices in float32
            np.testing.assert_allclose(hits.distance[0], expected[0], atol=tol)
            np.testing.assert_allclose(hits.normal[0], expected[1], atol=1e-6)


@pytest.mark.parametrize("shape", ["sphere", "box", "cylinder"])
def test_backends_agree_on_random_rays(shape):
    mesh = {"sphere": trimesh.creation.icosphere(4, radius=0.05),
            "box": trimesh.creation.box((0.1, 0.06, 0.2)),
            "cylinder": trimesh.creation.cylinder(radius=0.03, height=0.15, sections=64)}[shape]
    rng = np.random.default_rng(7)
    n = 3000
    o = rng.uniform(-0.15, 0.15, (n, 3))
    # Half the rays aimed at points inside the (convex, centred) object, so that many hit.
    inner = 0.7 * trimesh.sample.sample_surface(mesh, n, seed=7)[0]
    d = np.where(np.arange(n)[:, None] % 2 == 0, inner - o, rng.normal(size=(n, 3)))
    e = MeshRayCaster(mesh, backend="embree").cast(o, d)
    m = MeshRayCaster(mesh, backend="mujoco").cast(o, d)
    assert e.hit.mean() > 0.3
    assert np.mean(e.hit == m.hit) >= 0.999  # only rays grazing an edge may differ
    both = e.hit & m.hit
    assert np.abs(e.distance[both] - m.distance[both]).max() < 1e-6
    assert np.einsum("ij,ij->i", e.normal[both], m.normal[both]).min() > np.cos(np.radians(0.01))
    # Against the exact surface: the hit points lie on the mesh, and the normals are its face normals.
    p = MeshRayCaster.hit_points(o, d, e)[e.hit]
    _, dist, tri = trimesh.proximity.closest_point(mesh, p)
    assert dist.max() < 1e-9
    assert np.einsum("ij,ij->i", mesh.face_normals[tri], e.normal[e.hit]).min() > 1 - 1e-9
    if shape == "sphere":  # the icosphere's facets lie within its sagitta of the true sphere
        sagitta = 0.05 * (1 - np.cos(np.max(mesh.edges_unique_length) / 0.05))
        assert np.abs(np.linalg.norm(p, axis=1) - 0.05).max() < sagitta


def test_rays_at_shared_edges_do_not_slip_through():
    """A ray onto an edge between two faces that both face it meets the (convex) mesh right there."""
    mesh = trimesh.creation.icosphere(3, radius=0.05)
    rng = np.random.default_rng(3)
    a, b = mesh.face_adjacency.T
    edge = mesh.vertices[mesh.face_adjacency_edges]
    s = rng.uniform(0.05, 0.95, len(edge))[:, None]
    target = edge[:, 0] * (1 - s) + edge[:, 1] * s
    d = _unit(-(mesh.face_normals[a] + mesh.face_normals[b]) + 0.2 * rng.normal(size=target.shape))
    n = mesh.face_normals
    front = (np.einsum("ij,ij->i", n[a], d) < -0.2) & (np.einsum("ij,ij->i", n[b], d) < -0.2)
    o, d = target[front] - 0.2 * d[front], d[front]
    assert len(o) > 1000
    for backend in BACKENDS:
        hits = MeshRayCaster(mesh, backend=backend).cast(o, d)
        assert hits.hit.all(), backend
        np.testing.assert_allclose(hits.distance, 0.2, atol=1e-6)


def test_cutoff_turns_far_hits_into_misses(casters):
    o = np.array([[0.3, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    d = np.array([[-2.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # hits at 0.25, 0.25 and 0.1 (inside)
    for backend, caster in casters.items():
        for cutoff, expected in [(np.inf, [True, True, True]), (0.3, [True, True, True]), (0.2, [False, False, True]),
                                 (0.25 + 1e-9, [True, True, True]), (0.25 - 1e-9, [False, False, True]),
                                 (0.05, [False, False, False])]:
            hits = caster.cast(o, d, cutoff=cutoff)
            assert hits.hit.tolist() == expected, (backend, cutoff)
            assert np.all(np.isinf(hits.distance[~hits.hit])) and not hits.normal[~hits.hit].any()
            np.testing.assert_allclose(hits.distance[hits.hit], np.array([0.25, 0.25, 0.1])[hits.hit], atol=1e-6)
    fan = casters["embree"].cast_from(np.array([0.0, 0.0, 0.3]), np.array([[0.0, 0.0, -1.0], [0.1, 0.0, -1.0]]),
                                      cutoff=0.2005)
    assert fan.hit.tolist() == [True, False]  # 0.2, and 0.2 * |(0.1, 0, 1)| = 0.200998


def test_rays_from_inside_meet_faces_facing_away(box):
    rng = np.random.default_rng(2)
    o = rng.uniform(-0.9, 0.9, (500, 3)) * HALF
    d = _unit(rng.normal(size=(500, 3)))
    for backend in BACKENDS:
        hits = MeshRayCaster(box, backend=backend).cast(o, d)
        assert hits.hit.all()
        assert (np.einsum("ij,ij->i", hits.normal, d) > 0).all()  # the inner side of the exit face
        t_exit = np.min(np.where(d != 0, (np.sign(d) * HALF - o) / d, np.inf), axis=1)
        np.testing.assert_allclose(hits.distance, t_exit, atol=1e-6)


def test_inside_test_matches_containment_on_a_closed_mesh():
    from regrasp.planning.handover import _inside

    mesh = trimesh.creation.capsule(height=0.1, radius=0.03, count=[24, 24])
    pts = np.random.default_rng(4).uniform(mesh.bounds[0] - 0.01, mesh.bounds[1] + 0.01, (600, 3))
    expected = mesh.contains(pts)
    for backend in BACKENDS:
        np.testing.assert_array_equal(_inside(MeshRayCaster(mesh, backend=backend), pts), expected)


def test_origins_on_the_surface(box):
    """A ray from a surface point reports its own face at distance ~0 or the far side, never anything else."""
    rng = np.random.default_rng(5)
    pts, face = trimesh.sample.sample_surface(box, 400, seed=5)
    inward = -box.face_normals[face]
    for backend in BACKENDS:
        caster = MeshRayCaster(box, backend=backend)
        out = caster.cast(pts, -inward)
        assert (~out.hit | (out.distance < 1e-6)).all()  # a convex mesh: nothing beyond its own face
        v = _unit(inward + 0.3 * rng.normal(size=pts.shape))
        into = caster.cast(pts, v)
        assert into.hit.all()
        # The far side: where the ray from just inside the face leaves the box.
        far = np.array([_slab(p + 1e-9 * n, u)[0] for p, n, u in zip(pts, inward, v)])
        at_start = into.distance < 1e-6
        np.testing.assert_allclose(into.distance[~at_start], far[~at_start], atol=1e-6)


def test_cast_from_agrees_between_backends(box):
    rng = np.random.default_rng(6)
    d = rng.normal(size=(2000, 3)) * [0.15, 0.15, 1.0]
    d[:, 2] = -np.abs(d[:, 2])
    o = np.array([0.01, -0.02, 0.4])
    e = MeshRayCaster(box, backend="embree").cast_from(o, d)
    m = MeshRayCaster(box, backend="mujoco").cast_from(o, d)
    assert e.hit.sum() > 200 and np.mean(e.hit == m.hit) >= 0.999
    both = e.hit & m.hit
    np.testing.assert_allclose(e.distance[both], m.distance[both], atol=1e-6)
    np.testing.assert_allclose(e.normal[both], m.normal[both], atol=1e-6)
    # Straight down onto the top face: distance 0.4 - 0.1 along the unit direction.
    top = e.hit & (e.normal[:, 2] > 0.5)
    np.testing.assert_allclose(e.distance[top] * -_unit(d[top])[:, 2], 0.3, atol=1e-9)


def test_bad_rays_raise(casters):
    for caster in casters.values():
        with pytest.raises(MeshError):
            caster.cast(np.zeros((2, 3)), np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
        with pytest.raises(MeshError):
            caster.cast_from(np.zeros(3), np.zeros((1, 3)))
        with pytest.raises(ShapeError):
            caster.cast(np.zeros((2, 3)), np.ones((3, 3)))
        empty = caster.cast(np.zeros((0, 3)), np.zeros((0, 3)))
        assert empty.hit.shape == (0,) and empty.normal.shape == (0, 3)


def test_backend_names(box):
    assert MeshRayCaster(box).backend == "embree"  # the default where embreex is installed
    with pytest.raises(UnknownNameError):
        MeshRayCaster(box, backend="optix")


def test_mesh_stage_is_the_same_with_either_backend(gripper):
    """Pad contact and robust quality of fixed grasps (same noise) agree between the backends."""
    box = box_on_table((0.06, 0.24, 0.05))
    rng = np.random.default_rng(8)
    n = 40
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # approach down, close along x
    T[:, :3, 3] = np.stack([rng.uniform(-0.01, 0.01, n), rng.uniform(-0.13, 0.13, n), rng.uniform(0.005, 0.045, n)], 1)
    width = np.full(n, 0.06)
    out = {}
    for backend in BACKENDS:
        caster = MeshRayCaster(box, backend=backend)
        pads = pad_contact(caster, T, width, gripper, QualityParams())
        q = robust_quality(caster, T, width, gripper, QualityParams(), centre_of_mass=np.array([0.0, 0.0, 0.025]),
                           up_obj=np.array([0.0, 0.0, 1.0]), rng=np.random.default_rng(9))
        out[backend] = pads, q
    (pe, qe), (pm, qm) = out["embree"], out["mujoco"]
    assert 5 < pe.ok.sum() < n  # both kinds: on the face and past its ends
    np.testing.assert_array_equal(pe.ok, pm.ok)
    np.testing.assert_allclose(pe.contacts, pm.contacts, atol=1e-6)
    np.testing.assert_allclose(qe.quality, qm.quality, atol=1e-6)


def test_sampler_is_equivalent_with_either_backend(gripper):
    """The sampler's grasps with either backend: the same count and quality distribution.

    Not the same grasps: the image stage's thresholds (friction cone, merge cells) flip for depths
    that differ by MuJoCo's float32 rounding (1e-9 m), and the random stream shifts from there.
    """
    box = box_on_table((0.06, 0.24, 0.05))
    T = yawed(0.6, (0.5, 0.1, 0.75))
    stats = {}
    for backend in BACKENDS:
        caster = MeshRayCaster(box, backend=backend)
        runs = [sample_support_grasps(caster, T, rng=np.random.default_rng(s), table_z=0.75, gripper=gripper)
                for s in range(3)]
        q = np.concatenate([[g.quality for g in r.grasps] for r in runs])
        counts = [len(r.grasps) for r in runs]
        stats[backend] = np.mean(counts), np.median(q), np.max(q)
        for r in runs:  # the box's grasps: across its two long faces
            assert all(abs(g.width - 0.06) < 0.003 for g in r.grasps)
    (ce, me, xe), (cm, mm, xm) = stats["embree"], stats["mujoco"]
    assert abs(ce - cm) <= 0.15 * cm
    assert abs(me - mm) < 0.1 and abs(xe - xm) < 0.1
