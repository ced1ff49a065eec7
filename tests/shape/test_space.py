"""Shape space: PCA over CPD fields reproduces the training set, save/load round trip, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from shape_toys import TOY_CONFIG, make_category

from regrasp.errors import ArtifactError, ConfigError, InputError
from regrasp.shape.cpd import cpd_nonrigid
from regrasp.shape.field import DeformationField
from regrasp.shape.space import SHAPE_SPACE_VERSION, ShapeSpace, ShapeSpaceConfig, cache_dir
from regrasp.shape.synthetic import deformation_problem


def test_training_codes_reproduce_the_training_instances(toy_space, toy_category):
    # With all components kept, each training code gives back that instance's CPD fit.
    assert toy_space.latent_size == len(toy_category.training) - 1
    assert toy_space.explained.sum() == pytest.approx(1.0)
    point_errors = []
    for i, inst in enumerate(toy_category.training):
        fitted = toy_space.deformed_vertices(toy_space.training_codes[i])
        # On the instance's surface (CPD may slide along it by about a sample spacing, so no 1:1 check) ...
        assert inst.mesh.nearest.on_surface(fitted)[1].mean() < 2e-3, inst.id
        # ... and the canonical functional point lands near the instance's own, known one.
        warped = toy_space.field(toy_space.training_codes[i]).apply(toy_category.canonical.functional_point[None])[0]
        point_errors.append(np.linalg.norm(warped - inst.functional_point))
    assert np.median(point_errors) < 5e-3, point_errors
    # The latent codes are standardised: unit variance per component over the training set.
    np.testing.assert_allclose(toy_space.training_codes.var(axis=0, ddof=1), 1.0, rtol=1e-9)


def test_pca_of_fields_is_exact_in_displacement_space():
    rng = np.random.default_rng(5)
    moving = deformation_problem(150, rng).moving
    fields = [cpd_nonrigid(moving, deformation_problem(150, np.random.default_rng(s)).truth).field
              for s in range(4)]
    # Same moving set -> same landmarks; different targets -> different fields.
    space = ShapeSpace.from_fields("t", moving, np.zeros((0, 3), np.int64), fields, ids=["a", "b", "c", "d"],
                                   T_obj_functional=np.eye(4), functional_point=np.zeros(3),
                                   explained_variance=1.0)
    for i, f in enumerate(fields):
        np.testing.assert_allclose(space.deformed_vertices(space.training_codes[i]), f.apply(moving), atol=1e-9)
        # ... and between the vertices too: the fields themselves are reproduced, not only samples of them.
        probe = moving[:20] + 0.004
        np.testing.assert_allclose(space.field(space.training_codes[i]).apply(probe), f.apply(probe), atol=1e-9)


def test_linear_map_is_exact(toy_space):
    points = toy_space.vertices[::7] + 0.002
    offset, jac = toy_space.linear_map(points)
    z = np.linspace(-1.5, 1.0, toy_space.latent_size)
    np.testing.assert_allclose(offset + jac @ z, toy_space.field(z).apply(points), atol=1e-12)


def test_mesh_keeps_topology(toy_space):
    z = toy_space.training_codes[2]
    mesh = toy_space.mesh(z)
    # The output mesh is the finer preparation of the canonical surface, moved by the same field.
    vertices, faces = toy_space.surface()
    assert vertices is toy_space.surface_vertices and faces is toy_space.surface_faces
    assert vertices.shape[0] > toy_space.vertices.shape[0]
    np.testing.assert_array_equal(mesh.faces, faces)
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.vertices, toy_space.field(z).apply(vertices))
    # It is the same canonical surface as the PCA's mesh (both prepared from the canonical model).
    canonical_fine = trimesh.Trimesh(vertices, faces, process=False)
    assert np.max(canonical_fine.nearest.on_surface(toy_space.vertices)[1]) < 1e-3


def test_a_space_without_an_output_mesh_returns_the_pca_mesh(toy_space, tmp_path):
    plain = dataclasses.replace(toy_space, surface_vertices=None, surface_faces=None)
    z = toy_space.training_codes[1]
    np.testing.assert_array_equal(plain.mesh(z).faces, toy_space.faces)
    np.testing.assert_allclose(plain.mesh(z).vertices, toy_space.deformed_vertices(z), atol=1e-15)
    loaded = ShapeSpace.load(plain.save(tmp_path / "plain.npz"))  # as a file written before the output mesh
    assert loaded.surface_vertices is None and loaded.surface_faces is None
    with pytest.raises(InputError):
        dataclasses.replace(toy_space, surface_faces=None)


def test_save_load_round_trip(toy_space, tmp_path):
    path = toy_space.save(tmp_path / "toy.npz")
    loaded = ShapeSpace.load(path)
    z = toy_space.training_codes[1]
    np.testing.assert_array_equal(loaded.deformed_vertices(z), toy_space.deformed_vertices(z))
    np.testing.assert_array_equal(loaded.mesh(z).vertices, toy_space.mesh(z).vertices)
    np.testing.assert_array_equal(loaded.surface_faces, toy_space.surface_faces)
    assert loaded.training_ids == toy_space.training_ids and loaded.category == "toy"
    np.testing.assert_array_equal(loaded.T_obj_functional, toy_space.T_obj_functional)
    with np.load(path, allow_pickle=False) as data:  # no object arrays: loads without pickle
        assert int(data["version"]) == SHAPE_SPACE_VERSION


def test_corrupted_or_foreign_files_raise_artifact_error(toy_space, tmp_path):
    good = toy_space.save(tmp_path / "good.npz").read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good[: len(good) // 2])
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    for path in (truncated, garbage, tmp_path / "missing.npz"):
        with pytest.raises(ArtifactError):
            ShapeSpace.load(path)
    arrays = dict(np.load(tmp_path / "good.npz", allow_pickle=False))
    for change in ({"version": np.int64(99)}, {"basis": arrays["basis"][:, :-1]}, {"faces": arrays["faces"] + 10**6}):
        bad = tmp_path / "bad.npz"
        np.savez(bad, **{**arrays, **change})
        with pytest.raises(ArtifactError):
            ShapeSpace.load(bad)
    del arrays["mean"]
    np.savez(tmp_path / "incomplete.npz", **arrays)
    with pytest.raises(ArtifactError):
        ShapeSpace.load(tmp_path / "incomplete.npz")
    obj = tmp_path / "pickled.npz"
    np.savez(obj, version=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ArtifactError):
        ShapeSpace.load(obj)


def test_degenerate_training_sets_raise_input_error():
    category = make_category(3)
    one = type(category)("toy", category.canonical, category.training[:1], [])
    with pytest.raises(InputError):
        ShapeSpace.build(one, config=TOY_CONFIG)
    same = [DeformationField(np.eye(3), np.ones((3, 3)) * 0.01, 0.05)] * 3
    with pytest.raises(InputError):
        ShapeSpace.from_fields("t", np.eye(3), np.zeros((0, 3), np.int64), same, ids="abc",
                               T_obj_functional=np.eye(4), functional_point=np.zeros(3))
    other = [DeformationField(np.eye(3) * k, np.zeros((3, 3)), 0.05) for k in (1.0, 2.0)]
    with pytest.raises(InputError):
        ShapeSpace.from_fields("t", np.eye(3), np.zeros((0, 3), np.int64), other, ids="ab",
                               T_obj_functional=np.eye(4), functional_point=np.zeros(3))


def test_cache_dir_follows_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("REGRASP_CACHE", str(tmp_path))
    assert cache_dir() == tmp_path
    monkeypatch.delenv("REGRASP_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "regrasp"


def test_config_rejects_bad_values():
    from regrasp.errors import ConfigError

    with pytest.raises(ConfigError):
        ShapeSpaceConfig(explained_variance=0.0)
    with pytest.raises(ConfigError):
        ShapeSpaceConfig(samples=3)


def test_build_runs_cpd_on_one_blas_thread(monkeypatch):
    # Multi-threaded BLAS on CPD's thin products made a build 5x slower on a loaded two-core machine.
    from threadpoolctl import threadpool_info, threadpool_limits

    import regrasp.shape.space as space_module

    seen: list[int] = []

    def recording_cpd(moving, target, *, config):
        seen.extend(pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas")
        return cpd_nonrigid(moving, target, config=config)

    monkeypatch.setattr(space_module, "cpd_nonrigid", recording_cpd)
    small = make_category(n=3)
    with threadpool_limits(limits=2, user_api="blas"):
        ShapeSpace.build(small, config=TOY_CONFIG)
    assert seen and set(seen) == {1}


def test_training_set_extension_draws_the_categorys_next_training_instances():
    from regrasp.objects import get_category
    from regrasp.objects.category import TRAINING_SEED_BASE, TRAINING_SIZES, generate_instance
    from regrasp.shape.space import model_mesh, training_instances

    mug = get_category("mug")
    n = TRAINING_SIZES["mug"]
    assert training_instances(mug, n - 1) == list(mug.training)  # never shortened
    extended = training_instances(mug, n + 2)
    assert extended[:n] == list(mug.training)
    assert [inst.id for inst in extended[n:]] == [f"mug_train_{i:02d}" for i in (n, n + 1)]
    assert [inst.seed for inst in extended[n:]] == [TRAINING_SEED_BASE + n, TRAINING_SEED_BASE + n + 1]
    # New shapes, none of them a test instance (test seeds lie below TRAINING_SEED_BASE).
    assert not np.array_equal(model_mesh(extended[n]).vertices, model_mesh(extended[n + 1]).vertices)
    assert not np.array_equal(model_mesh(extended[n]).vertices, model_mesh(generate_instance("mug", 0)).vertices)
    # A category without a generator keeps its own training set.
    toy = make_category(n=3)
    assert training_instances(toy, 10) == toy.training
    with pytest.raises(ConfigError):
        ShapeSpaceConfig(training_size=1)


def test_negative_output_mesh_size_is_refused():
    with pytest.raises(ConfigError):
        ShapeSpaceConfig(mesh_vertices=-1)
