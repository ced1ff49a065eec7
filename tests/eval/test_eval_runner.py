"""Evaluation runs on the local backend: worker counts agree, resume runs exactly the missing trials,
a trial that raises or kills its worker is recorded or retried, instance folders with broken files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from eval_helpers import SYNTHETIC, write_box_instance

from regrasp.errors import ConfigError
from regrasp.eval.runner import run_eval, trial_dir
from regrasp.eval.specs import plan_trials
from regrasp.eval.synthetic import CRASH_MARKER, synthetic_trial

#: 2 instances x 3 yaws x 2 repetitions.
PLAN = plan_trials("spray_bottle", 2, (-45, 0, 45), 2, 11)


def _lines(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines()]


def _without_run_settings(summary: dict) -> dict:
    s = json.loads(json.dumps(summary))
    for key in ("backend", "workers", "ray_address"):
        s["config"].pop(key)
    return s


@pytest.fixture(scope="module")
def inline_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inline")
    return run_eval(PLAN, folder, workers=1, trial_fn=SYNTHETIC)


def test_inline_run_writes_every_trial(inline_run):
    folder = inline_run.folder
    assert inline_run.ran == len(PLAN.specs) == 12 and inline_run.resumed == 0
    keys = [line["key"] for line in _lines(folder)]
    assert sorted(keys) == sorted(s.key for s in PLAN.specs)
    for spec in PLAN.specs:  # the outcome is the trial function's, pictures in the trial's folder
        expected = synthetic_trial(spec)
        got = next(o for o in inline_run.outcomes if o.spec == spec)
        assert (got.grasp_success, got.functional_success, got.timings) == (
            expected.grasp_success, expected.functional_success, expected.timings)
        assert (trial_dir(folder, spec.key) / got.pictures["final"]).is_file()
    assert json.loads((folder / "summary.json").read_text()) == inline_run.summary
    assert inline_run.summary["trials"] == 12


def test_two_workers_give_the_same_summary(inline_run, tmp_path: Path):
    pooled = run_eval(PLAN, tmp_path, workers=2, trial_fn=SYNTHETIC)
    assert _without_run_settings(pooled.summary) == _without_run_settings(inline_run.summary)
    assert [o.to_json() for o in pooled.outcomes] == [o.to_json() for o in inline_run.outcomes]


def test_resume_runs_exactly_the_missing_trials(inline_run, tmp_path: Path):
    lines = (inline_run.folder / "results.jsonl").read_text().splitlines()
    # A run that died while writing its fifth line: four whole lines, then half a line.
    (tmp_path / "results.jsonl").write_text("\n".join(lines[:4]) + "\n" + lines[4][:40])
    resumed = run_eval(PLAN, tmp_path, workers=1, trial_fn=SYNTHETIC)
    assert (resumed.resumed, resumed.ran) == (4, 8)
    done_before = {json.loads(line)["key"] for line in lines[:4]}
    ran_now = {p.name for p in (tmp_path / "trials").iterdir()}
    assert ran_now == {s.key for s in PLAN.specs} - done_before  # nothing ran twice, nothing is missing
    keys = [line["key"] for line in _lines(tmp_path)]
    assert len(keys) == len(set(keys)) == 12
    assert resumed.summary == {**inline_run.summary, "config": resumed.summary["config"]}
    again = run_eval(PLAN, tmp_path, workers=1, trial_fn=SYNTHETIC)  # a finished run: nothing to do
    assert (again.resumed, again.ran) == (12, 0)


def test_a_raising_trial_is_recorded_and_the_run_goes_on(tmp_path: Path):
    run = run_eval(PLAN, tmp_path, workers=1, trial_fn="regrasp.eval.synthetic:raising_trial")
    errors = [o for o in run.outcomes if o.failure_reason == "error"]
    assert sorted(o.spec.key for o in errors) == sorted(s.key for s in PLAN.specs if s.yaw_deg > 0)
    assert all("RuntimeError: synthetic bug at yaw +45" in o.detail for o in errors)
    assert all("Traceback" in (trial_dir(tmp_path, o.spec.key) / "traceback.txt").read_text() for o in errors)
    assert run.summary["failures"]["error"] == 4 and run.summary["trials"] == 12


def test_a_trial_that_kills_its_worker_is_rerun(tmp_path: Path, caplog):
    plan = plan_trials("spray_bottle", 1, (-45, 0, 45), 1, 11)
    with caplog.at_level("WARNING", logger="regrasp.eval.local"):
        run = run_eval(plan, tmp_path, workers=2, trial_fn="regrasp.eval.synthetic:crash_once_trial")
    assert "a worker process died" in caplog.text
    assert run.ran == 3 and all(o.failure_reason != "error" for o in run.outcomes)
    assert all((trial_dir(tmp_path, s.key) / CRASH_MARKER).exists() for s in plan.specs)  # each died once
    for spec, got in zip(plan.specs, run.outcomes):
        expected = synthetic_trial(spec)
        assert (got.spec, got.failure_reason, got.timings) == (spec, expected.failure_reason, expected.timings)


def test_a_trial_that_always_kills_its_worker_is_an_error(tmp_path: Path):
    plan = plan_trials("spray_bottle", 1, (0,), 1, 11)
    run = run_eval(plan, tmp_path, workers=2, max_retries=1, trial_fn="regrasp.eval.synthetic:crash_always_trial")
    assert [o.failure_reason for o in run.outcomes] == ["error"]
    assert "died in each of 2 attempts" in run.outcomes[0].detail


def test_folder_with_a_broken_instance(tmp_path: Path):
    objects = tmp_path / "objects"
    write_box_instance(objects, "box_a")
    write_box_instance(objects, "box_b")
    (objects / "box_c.json").write_text((objects / "box_a.json").read_text().replace("box_a.obj", "gone.obj"))
    plan = plan_trials("spray_bottle", objects, (0,), 1, 0)
    run = run_eval(plan, tmp_path / "run", trial_fn=SYNTHETIC)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["trials"] == 2
    assert [r["instance"] for r in summary["per_instance"]] == ["box_a", "box_b"]
    assert [i["instance"] for i in summary["invalid_instances"]] == ["box_c"]
    assert "gone.obj" in summary["invalid_instances"][0]["reason"]
    assert run.ran == 2


def test_bad_run_settings(tmp_path: Path):
    with pytest.raises(ConfigError, match="backend"):
        run_eval(PLAN, tmp_path, backend="slurm", trial_fn=SYNTHETIC)
    with pytest.raises(ConfigError, match="workers"):
        run_eval(PLAN, tmp_path, workers=0, trial_fn=SYNTHETIC)
    with pytest.raises(ConfigError, match="ray-address"):
        run_eval(PLAN, tmp_path, ray_address="head:6379", trial_fn=SYNTHETIC)
    with pytest.raises(ConfigError, match="importable"):
        run_eval(PLAN, tmp_path, trial_fn="no_such_module_xyz:run")
    with pytest.raises(ConfigError, match="callable"):
        run_eval(PLAN, tmp_path, trial_fn="regrasp.eval.synthetic:nothing_here")
    with pytest.raises(ConfigError, match="module:function"):
        run_eval(PLAN, tmp_path, trial_fn="regrasp.eval.synthetic")


def test_a_folder_keeps_its_trial_function(tmp_path: Path):
    plan = plan_trials("spray_bottle", 1, (0,), 1, 0)
    run_eval(plan, tmp_path, trial_fn=SYNTHETIC)
    with pytest.raises(ConfigError, match="trial function of its results"):
        run_eval(plan, tmp_path, trial_fn="regrasp.eval.synthetic:raising_trial")
