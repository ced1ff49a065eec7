"""The Ray backend on a local Ray (one session for the module): the same summary as the process pool,
and a trial whose worker dies is retried by Ray, not lost."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from eval_helpers import SYNTHETIC

from regrasp.eval.runner import run_eval, trial_dir
from regrasp.eval.specs import plan_trials
from regrasp.eval.synthetic import CRASH_MARKER, synthetic_trial

ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")

PLAN = plan_trials("spray_bottle", 2, (-45, 0, 45), 2, 11)


@pytest.fixture(scope="module", autouse=True)
def ray_session():
    # Ray takes seconds to start: one local session for every test here, used as it is by the backend.
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    yield
    ray.shutdown()


def _without_run_settings(summary: dict) -> dict:
    s = json.loads(json.dumps(summary))
    for key in ("backend", "workers", "ray_address"):
        s["config"].pop(key)
    return s


def test_ray_and_the_process_pool_give_identical_summaries(tmp_path: Path):
    on_ray = run_eval(PLAN, tmp_path / "ray", backend="ray", workers=2, trial_fn=SYNTHETIC)
    pooled = run_eval(PLAN, tmp_path / "local", backend="local", workers=2, trial_fn=SYNTHETIC)
    assert on_ray.ran == pooled.ran == 12
    assert _without_run_settings(on_ray.summary) == _without_run_settings(pooled.summary)
    assert [o.to_json() for o in on_ray.outcomes] == [o.to_json() for o in pooled.outcomes]
    assert on_ray.summary["config"]["backend"] == "ray"
    assert ray.is_initialized()  # a session the backend did not start is left running


def test_a_dead_worker_is_retried(tmp_path: Path):
    plan = plan_trials("spray_bottle", 1, (-45, 45), 1, 3)
    run = run_eval(plan, tmp_path, backend="ray", workers=2, trial_fn="regrasp.eval.synthetic:crash_once_trial")
    assert all((trial_dir(tmp_path, s.key) / CRASH_MARKER).exists() for s in plan.specs)  # each worker died once
    for spec, got in zip(plan.specs, run.outcomes):
        expected = synthetic_trial(spec)
        assert (got.spec, got.failure_reason, got.timings) == (spec, expected.failure_reason, expected.timings)


def test_a_trial_that_always_kills_its_worker_is_recorded(tmp_path: Path):
    plan = plan_trials("spray_bottle", 1, (0,), 1, 3)
    run = run_eval(plan, tmp_path, backend="ray", max_retries=1, trial_fn="regrasp.eval.synthetic:crash_always_trial")
    assert [o.failure_reason for o in run.outcomes] == ["error"]
    assert run.outcomes[0].detail
