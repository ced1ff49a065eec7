"""results.jsonl: lines round-trip, a cut-off last line is dropped and rewritten, duplicates ignored."""

from __future__ import annotations

import json
import math
from pathlib import Path

from eval_helpers import outcome

from regrasp.eval.results import ResultsLog, outcome_line, parse_line


def _outcomes() -> list:
    return [outcome(y, s, grasp=s % 2 == 0, functional=False, use=False, reason="drop",
                    timings={"semantic_segmentation": 0.1 * s}) for s, y in enumerate((-45, 0, 45, 0))]


def test_lines_round_trip_and_are_strict_json():
    o = _outcomes()[2]
    o.metrics["angle_error_deg"] = math.nan  # not measured
    line = outcome_line(o)
    data = json.loads(line)
    assert data["key"] == o.spec.key and data["instance"] == "spray_bottle_000000"
    assert data["metrics"]["angle_error_deg"] is None
    assert data["pipeline_seconds"] == o.pipeline_seconds
    back = parse_line(line)
    assert back.spec == o.spec and back.timings == o.timings and back.failure_reason == "drop"


def test_append_then_load(tmp_path: Path):
    outcomes = _outcomes()
    with ResultsLog(tmp_path) as log:
        for o in outcomes:
            log.append(o)
    done = ResultsLog(tmp_path).load()
    assert list(done) == [o.spec.key for o in outcomes]
    assert all(done[o.spec.key].grasp_success == o.grasp_success for o in outcomes)


def test_cut_off_last_line_is_dropped_and_the_file_repaired(tmp_path: Path):
    outcomes = _outcomes()
    lines = [outcome_line(o) for o in outcomes]
    path = tmp_path / "results.jsonl"
    # Two whole lines, a duplicate, a line that is not an outcome, and half of the third trial's line.
    half = lines[2][: len(lines[2]) // 2]
    path.write_text(lines[0] + "\n" + lines[1] + "\n" + lines[0] + "\n" + '{"key": 1}\n' + half)
    log = ResultsLog(tmp_path)
    done = log.load()
    assert list(done) == [outcomes[0].spec.key, outcomes[1].spec.key]
    assert path.read_text() == lines[0] + "\n" + lines[1] + "\n"
    log.append(outcomes[2])
    log.close()
    assert list(ResultsLog(tmp_path).load()) == [o.spec.key for o in outcomes[:3]]


def test_missing_file_is_an_empty_run(tmp_path: Path):
    assert ResultsLog(tmp_path).load() == {}
