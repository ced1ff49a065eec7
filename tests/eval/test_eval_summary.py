"""summary.json figures for known outcomes: rates, means, sample deviations, failures, Table I rows."""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

from eval_helpers import outcome

from regrasp.episode.outcome import TABLE_II_STAGES
from regrasp.eval.specs import InvalidInstance
from regrasp.eval.summary import SUMMARY_KEYS, mean_std, summarize, write_summary


def _known() -> list:
    seg, reg = "semantic_segmentation", "mesh_registration"
    return [
        outcome(-45, 1, grasp=True, functional=True, use=True, reason="none", timings={seg: 0.5, reg: 0.5}),
        outcome(0, 2, grasp=True, functional=False, use=False, reason="functional_miss", timings={seg: 1.0, reg: 1.0}),
        outcome(45, 3, grasp=False, functional=False, use=False, reason="perception", timings={seg: 3.0},
                instance_seed=1),
        outcome(0, 4, grasp=True, functional=True, use=False, reason="use_failed", timings={seg: 2.0, reg: 2.0},
                instance_seed=1),
    ]


def test_rates_means_and_deviations():
    s = summarize(_known(), invalid_instances=[InvalidInstance("bad", "/x/bad.json", "broken mesh")],
                  config={"category": "spray_bottle"})
    assert tuple(s) == SUMMARY_KEYS
    assert s["trials"] == 4
    assert s["grasp_success_rate"] == 0.75
    assert s["functional_success_rate"] == 0.5
    assert s["functional_use_rate"] == 0.25
    # pipeline seconds per trial: 1, 2, 3, 4 -> mean 2.5, sample std sqrt(5/3)
    assert math.isclose(s["pipeline_s_mean"], 2.5)
    assert math.isclose(s["pipeline_s_std"], math.sqrt(5.0 / 3.0))
    seg = s["stage_s"]["semantic_segmentation"]  # 0.5, 1, 3, 2
    assert math.isclose(seg["mean"], 1.625)
    assert math.isclose(seg["std"], math.sqrt(((1.125**2) + (0.625**2) + (1.375**2) + (0.375**2)) / 3))
    reg = s["stage_s"]["mesh_registration"]  # only the trials that reached it: 0.5, 1, 2
    assert math.isclose(reg["mean"], 3.5 / 3)
    assert math.isclose(reg["std"], math.sqrt(sum((v - 3.5 / 3) ** 2 for v in (0.5, 1.0, 2.0)) / 2))
    assert s["stage_s"]["motion_planning"] == {"mean": None, "std": None}
    assert set(s["stage_s"]) == set(TABLE_II_STAGES)
    assert s["failures"] == {"perception": 1, "functional_miss": 1, "use_failed": 1}  # FAILURE_REASONS order
    assert list(s["failures"]) == ["perception", "functional_miss", "use_failed"]
    assert s["per_instance"] == [
        {"instance": "spray_bottle_000000", "functional_successes": 1, "grasp_successes": 2, "trials": 2},
        {"instance": "spray_bottle_000001", "functional_successes": 1, "grasp_successes": 1, "trials": 2},
    ]
    assert s["invalid_instances"] == [{"instance": "bad", "path": "/x/bad.json", "reason": "broken mesh"}]
    assert s["config"] == {"category": "spray_bottle"}


def test_summary_does_not_depend_on_completion_order():
    outcomes = _known()
    reference = summarize(outcomes)
    for seed in range(5):
        random.Random(seed).shuffle(outcomes)
        assert summarize(outcomes) == reference


def test_one_trial_and_none():
    assert mean_std([]) == (None, None)
    assert mean_std([3.0]) == (3.0, 0.0)
    empty = summarize([])
    assert empty["trials"] == 0 and empty["grasp_success_rate"] is None and empty["pipeline_s_mean"] is None
    assert empty["failures"] == {} and empty["per_instance"] == []


def test_written_atomically_as_strict_json(tmp_path: Path):
    s = summarize(_known())
    path = write_summary(tmp_path, s)
    assert json.loads(path.read_text()) == s
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]  # no temporary left behind
