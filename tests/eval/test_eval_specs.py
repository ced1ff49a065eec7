"""The trial plan: counts, keys, derived seeds, instance folders with broken files, bad settings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from eval_helpers import box_annotation, write_box_instance
from hypothesis import given
from hypothesis import strategies as st

from regrasp.errors import AnnotationError, ConfigError, UnknownNameError
from regrasp.eval.cli import parse_instances, parse_yaws
from regrasp.eval.specs import instance_name, make_specs, plan_trials, trial_seed


def test_plan_covers_instances_yaws_and_repetitions():
    specs = make_specs("spray_bottle", 3, (-45, 0, 45), 2, 7)
    assert len(specs) == 3 * 3 * 2
    assert len({s.key for s in specs}) == len(specs)
    assert sorted({s.instance_seed for s in specs}) == [0, 1, 2]
    assert sorted({s.yaw_deg for s in specs}) == [-45.0, 0.0, 45.0]
    assert all(0 <= s.seed < 2**31 for s in specs)
    assert {instance_name(s) for s in specs} == {"spray_bottle_000000", "spray_bottle_000001", "spray_bottle_000002"}
    # The two repetitions of one instance and yaw differ in seed only.
    pair = [s for s in specs if s.instance_seed == 1 and s.yaw_deg == 0.0]
    assert len(pair) == 2 and pair[0].seed != pair[1].seed


def test_seeds_do_not_depend_on_the_rest_of_the_plan():
    small = make_specs("mug", 2, (0,), 1, 3)
    large = make_specs("mug", 5, (-45, 0, 45), 3, 3)
    assert set(small) <= set(large)  # growing a run keeps every trial (and its results line) as it was
    assert make_specs("mug", 2, (0,), 1, 3) == small
    assert make_specs("mug", 2, (0,), 1, 4) != small  # the run seed matters
    assert trial_seed(3, "a", 0.0, 0) == trial_seed(3, "a", 0.0, 0)
    assert len({trial_seed(0, "a", 0.0, k) for k in range(200)}) == 200


def test_bad_settings_are_config_errors():
    with pytest.raises(ConfigError, match="yaws"):
        plan_trials("spray_bottle", 1, (0.0, 0.2))  # both name the trials "yaw+0"
    with pytest.raises(ConfigError, match="yaws"):
        plan_trials("spray_bottle", 1, ())
    with pytest.raises(ConfigError, match="instances"):
        plan_trials("spray_bottle", 0)
    with pytest.raises(ConfigError, match="trials per"):
        plan_trials("spray_bottle", 1, trials_per=0)
    with pytest.raises(ConfigError, match="seed"):
        plan_trials("spray_bottle", 1, seed=-1)
    with pytest.raises(UnknownNameError, match="teapot"):
        plan_trials("teapot", 2)


def test_folder_reports_broken_instances_and_keeps_the_rest(tmp_path: Path):
    write_box_instance(tmp_path, "good_a")
    write_box_instance(tmp_path, "good_b")
    (tmp_path / "no_mesh.json").write_text(json.dumps(box_annotation("no_mesh")))  # its mesh file is missing
    (tmp_path / "not_json.json").write_text("{ this is not json")
    write_box_instance(tmp_path, "a_mug", category="mug")
    (tmp_path / "category.json").write_text("{}")  # a user category's description: not an instance
    plan = plan_trials("spray_bottle", tmp_path, (0.0, 45.0), 1, 0)
    assert sorted({instance_name(s) for s in plan.specs}) == ["good_a", "good_b"]
    assert len(plan.specs) == 4
    assert all(Path(s.instance_path).is_absolute() for s in plan.specs)
    reasons = {inv.instance: inv.reason for inv in plan.invalid}
    assert sorted(reasons) == ["a_mug", "no_mesh", "not_json"]
    assert "no_mesh.obj" in reasons["no_mesh"]
    assert "JSON" in reasons["not_json"]
    assert "'mug'" in reasons["a_mug"]
    assert plan.config["instances"] == str(tmp_path)


def test_folder_without_valid_instances(tmp_path: Path):
    with pytest.raises(ConfigError, match="no such folder"):
        plan_trials("spray_bottle", tmp_path / "missing")
    with pytest.raises(ConfigError, match="annotation file"):
        plan_trials("spray_bottle", tmp_path)
    (tmp_path / "x.json").write_text("[]")
    with pytest.raises(AnnotationError, match="1 broken"):
        plan_trials("spray_bottle", tmp_path)


@given(st.lists(st.floats(min_value=-180, max_value=180, allow_nan=False), min_size=1, max_size=6))
def test_parse_yaws_round_trip(yaws):
    assert parse_yaws(",".join(repr(y) for y in yaws)) == yaws


@given(st.text(alphabet="0123456789,.-x ", max_size=12))
def test_parse_yaws_gives_floats_or_a_config_error(text):
    try:
        values = parse_yaws(text)
    except ConfigError:
        return
    assert all(isinstance(v, float) for v in values)


def test_parse_instances(tmp_path: Path):
    assert parse_instances("30") == 30
    assert parse_instances(str(tmp_path)) == tmp_path
    with pytest.raises(ConfigError, match="no such folder"):
        parse_instances(str(tmp_path / "nope"))
