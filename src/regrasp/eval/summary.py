"""``summary.json``: the run's Table I and Table II figures from its trial outcomes.

Keys: ``trials``, ``grasp_success_rate``, ``functional_success_rate``, ``functional_use_rate`` (fractions
of all trials), ``pipeline_s_mean`` / ``pipeline_s_std`` (compute seconds per trial, every trial),
``stage_s`` (per Table II stage: ``mean`` / ``std`` over the trials that reached the stage; null where
none did), ``failures`` (failure reason -> count, successes not counted), ``per_instance`` (Table I
rows), ``invalid_instances`` and ``config``. Standard deviations are sample ones (n - 1), 0 for one
trial, as the paper's "mean ± std" over repeated trials.

The figures do not depend on the order trials finished in: outcomes are sorted by key first, and
means and deviations are computed exactly (``math.fsum``, ``statistics``), so that two backends
that produce the same outcomes produce the same file.
"""

from __future__ import annotations

import math
import statistics
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from regrasp.episode.outcome import FAILURE_REASONS, TABLE_II_STAGES, TrialOutcome
from regrasp.eval.files import write_json_atomic
from regrasp.eval.specs import InvalidInstance, instance_name

__all__ = ["SUMMARY_FILE", "SUMMARY_KEYS", "summarize", "write_summary", "mean_std"]

SUMMARY_FILE = "summary.json"
SUMMARY_KEYS = ("trials", "grasp_success_rate", "functional_success_rate", "functional_use_rate",
                "pipeline_s_mean", "pipeline_s_std", "stage_s", "failures", "per_instance",
                "invalid_instances", "config")


def mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    """Return the mean and sample standard deviation of ``values`` ((None, None) when empty, std 0 for one)."""
    if not values:
        return None, None
    mean = math.fsum(values) / len(values)
    return mean, (statistics.stdev(values) if len(values) > 1 else 0.0)


def _finite(values: list[float]) -> list[float]:
    return [v for v in values if math.isfinite(v)]


def _rate(flags: list[bool]) -> float | None:
    return sum(flags) / len(flags) if flags else None


def summarize(
    outcomes: Iterable[TrialOutcome],
    *,
    invalid_instances: Iterable[InvalidInstance] = (),
    config: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Return the summary dict (keys :data:`SUMMARY_KEYS`) of ``outcomes``."""
    trials = sorted(outcomes, key=lambda o: o.spec.key)
    pipeline_mean, pipeline_std = mean_std(_finite([o.pipeline_seconds for o in trials]))
    stage_s: dict[str, dict[str, float | None]] = {}
    for stage in TABLE_II_STAGES:
        mean, std = mean_std(_finite([float(o.timings[stage]) for o in trials if stage in o.timings]))
        stage_s[stage] = {"mean": mean, "std": std}
    reasons = Counter(o.failure_reason for o in trials if o.failure_reason != "none")
    rows: dict[str, dict[str, Any]] = {}
    for o in trials:
        name = instance_name(o.spec)
        row = rows.setdefault(name, {"instance": name, "functional_successes": 0, "grasp_successes": 0, "trials": 0})
        row["functional_successes"] += int(o.functional_success)
        row["grasp_successes"] += int(o.grasp_success)
        row["trials"] += 1
    return {
        "trials": len(trials),
        "grasp_success_rate": _rate([o.grasp_success for o in trials]),
        "functional_success_rate": _rate([o.functional_success for o in trials]),
        "functional_use_rate": _rate([o.functional_use for o in trials]),
        "pipeline_s_mean": pipeline_mean,
        "pipeline_s_std": pipeline_std,
        "stage_s": stage_s,
        "failures": {r: reasons[r] for r in FAILURE_REASONS if reasons[r]},
        "per_instance": [rows[name] for name in sorted(rows)],
        "invalid_instances": [inv.to_json() for inv in invalid_instances],
        "config": dict(config or {}),
    }


def write_summary(folder: Path, summary: dict[str, Any]) -> Path:
    """Write ``summary`` to ``folder/summary.json`` atomically; return the path."""
    return write_json_atomic(Path(folder) / SUMMARY_FILE, summary)
