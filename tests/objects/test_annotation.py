"""The objects JSON format: exact round trips, typed errors for broken entries, a fuzzed parser."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from regrasp.errors import AnnotationError, MeshError
from regrasp.objects import annotation as annotation_module
from regrasp.objects import generate_instance, load_instance, load_instances, parse_annotation, save_instance
from regrasp.objects.annotation import instance_to_json


@pytest.fixture(scope="module")
def spray():
    return generate_instance("spray_bottle", 3)


@pytest.fixture(scope="module")
def mug():
    return generate_instance("mug", 3)


def test_round_trip_is_exact(tmp_path, spray, mug):
    for inst in (spray, mug):
        path = save_instance(inst, tmp_path)
        back = load_instance(path)
        assert back.id == inst.id and back.category == inst.category and back.seed == inst.seed
        np.testing.assert_array_equal(back.T_obj_functional, inst.T_obj_functional)
        np.testing.assert_array_equal(back.functional_point, inst.functional_point)
        assert back.params == inst.params
        np.testing.assert_allclose(back.mesh.vertices, inst.mesh.vertices, atol=1e-9)
        np.testing.assert_array_equal(back.mesh.faces, inst.mesh.faces)
        assert back.mesh.volume == pytest.approx(inst.mesh.volume, rel=1e-9)
        if inst.trigger is None:
            assert back.trigger is None
        else:
            assert back.trigger is not None
            np.testing.assert_array_equal(back.trigger.hinge_point, inst.trigger.hinge_point)
            np.testing.assert_array_equal(back.trigger.hinge_axis, inst.trigger.hinge_axis)
            assert back.trigger.range_rad == inst.trigger.range_rad
            np.testing.assert_allclose(back.trigger.mesh.vertices, inst.trigger.mesh.vertices, atol=1e-9)
    assert [i.id for i in load_instances(tmp_path)] == sorted([spray.id, mug.id])


def test_written_files_and_fields(tmp_path, spray):
    save_instance(spray, tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [f"{spray.id}.json", f"{spray.id}.obj", f"{spray.id}_trigger.obj"]
    data = json.loads((tmp_path / f"{spray.id}.json").read_text())
    for key in ("format_version", "category", "mesh", "T_obj_functional", "functional_point", "trigger", "seed",
                "params"):
        assert key in data
    assert np.array(data["T_obj_functional"]).shape == (4, 4)
    assert set(data["trigger"]) == {"mesh", "hinge_point", "hinge_axis", "range_rad"}


def test_failed_save_leaves_nothing(tmp_path, spray, monkeypatch):
    calls = []

    def failing(mesh, file_type):
        calls.append(file_type)
        if len(calls) == 2:  # the trigger: after the main mesh was encoded and written to a temporary
            raise OSError("disk full")
        return b"v 0 0 0\n"

    monkeypatch.setattr(annotation_module, "mesh_bytes", failing)
    with pytest.raises(OSError):
        save_instance(spray, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_broken_entries_are_reported_with_typed_errors(tmp_path, mug, spray):
    save_instance(mug, tmp_path)
    save_instance(spray, tmp_path)
    (tmp_path / f"{spray.id}_trigger.obj").write_text("garbage\n")
    with pytest.raises(MeshError, match="1 of 2"):
        load_instances(tmp_path)
    (tmp_path / f"{mug.id}.json").write_text("{not json")
    with pytest.raises(AnnotationError, match="2 of 2"):
        load_instances(tmp_path)
    with pytest.raises(AnnotationError):
        load_instances(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(AnnotationError, match="at least one"):
        load_instances(empty)


def test_millimetre_meshes_are_refused(tmp_path, mug):
    path = save_instance(mug, tmp_path)
    data = json.loads(path.read_text())
    big = mug.mesh.copy()
    big.apply_scale(1000.0)
    big.export(tmp_path / "big.obj")
    data["mesh"] = "big.obj"
    path.write_text(json.dumps(data))
    with pytest.raises(MeshError, match="metres"):
        load_instance(path)


def test_grasp_in_the_wrong_units_is_refused(tmp_path, mug):
    path = save_instance(mug, tmp_path)
    data = json.loads(path.read_text())
    data["functional_point"] = (np.asarray(data["functional_point"]) * 1000.0).tolist()  # millimetres
    path.write_text(json.dumps(data))
    with pytest.raises(AnnotationError, match="functional_point"):
        load_instance(path)


@pytest.fixture(scope="module")
def valid(spray):
    return instance_to_json(spray)


def test_valid_annotation_parses(valid):
    ann = parse_annotation(valid)
    assert ann.category == "spray_bottle" and ann.trigger is not None


@pytest.mark.parametrize(
    "field, value",
    [
        ("format_version", 2), ("format_version", True), ("category", ""), ("mesh", "/etc/passwd"),
        ("mesh", "../x.obj"), ("functional_point", [0, 0]), ("functional_point", [0, 0, "x"]),
        ("T_obj_functional", np.diag([2.0, 1, 1, 1]).tolist()), ("T_obj_functional", np.diag([-1.0, 1, 1, 1]).tolist()),
        ("T_obj_functional", [[1, 0, 0, 0]] * 4), ("seed", 1.5), ("units", "mm"), ("id", "a/b"),
        ("trigger", {"mesh": "t.obj", "hinge_point": [0, 0, 0], "hinge_axis": [0, 2, 0], "range_rad": [0, 1]}),
        ("trigger", {"mesh": "t.obj", "hinge_point": [0, 0, 0], "hinge_axis": [0, 1, 0], "range_rad": [1, 0]}),
        ("params", {"a": [1, 2]}),
    ],
)
def test_malformed_fields_raise_annotation_error(valid, field, value):
    data = copy.deepcopy(valid)
    data[field] = value
    with pytest.raises(AnnotationError, match=field if field != "trigger" else "trigger"):
        parse_annotation(data)


def test_non_finite_numbers_are_refused(valid):
    data = copy.deepcopy(valid)
    data["functional_point"] = [0.0, float("nan"), 0.0]
    with pytest.raises(AnnotationError):
        parse_annotation(data)


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=5),
    max_leaves=20,
)
FIELDS = ["format_version", "id", "category", "units", "mesh", "T_obj_functional", "functional_point", "trigger",
          "seed", "params"]


@settings(max_examples=150, deadline=None)
@given(field=st.sampled_from(FIELDS), value=JSON, drop=st.booleans())
def test_parser_only_ever_raises_annotation_error(valid, field, value, drop):
    data = copy.deepcopy(valid)
    if drop:
        data.pop(field)
    else:
        data[field] = value
    try:
        parse_annotation(data)
    except AnnotationError:
        pass


@settings(max_examples=200, deadline=None)
@given(data=JSON)
def test_parser_on_arbitrary_json(data):
    with pytest.raises(AnnotationError):
        parse_annotation(data)


@settings(max_examples=100, deadline=None)
@given(field=st.sampled_from(["mesh", "hinge_point", "hinge_axis", "range_rad"]), value=JSON, drop=st.booleans())
def test_trigger_fields_only_ever_raise_annotation_error(valid, field, value, drop):
    data = copy.deepcopy(valid)
    if drop:
        data["trigger"].pop(field)
    else:
        data["trigger"][field] = value
    try:
        parse_annotation(data)
    except AnnotationError:
        pass
