"""An evaluation run: plan -> trials on a backend -> ``results.jsonl`` as they finish -> ``summary.json``.

The run folder holds ``plan.json`` (the settings, the trial keys and the invalid instances, so that
``regrasp eval report DIR`` can rebuild the summary), ``results.jsonl`` (:mod:`regrasp.eval.results`),
``summary.json`` (:mod:`regrasp.eval.summary`) and ``trials/<key>/`` (each trial's own files). A run
in a folder that already has results runs only the trials whose key is not there yet.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Generator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from regrasp.episode.outcome import TrialOutcome
from regrasp.errors import ArtifactError, ConfigError
from regrasp.eval.files import write_json_atomic
from regrasp.eval.job import Job
from regrasp.eval.results import ResultsLog
from regrasp.eval.specs import InvalidInstance, TrialPlan
from regrasp.eval.summary import summarize, write_summary
from regrasp.eval.trialfn import DEFAULT_TRIAL_FN, resolve_trial_fn

__all__ = ["BACKENDS", "PLAN_FILE", "TRIALS_DIR", "Tally", "EvalRun", "run_eval", "trial_dir", "load_run"]

BACKENDS = ("local", "ray")
PLAN_FILE = "plan.json"
TRIALS_DIR = "trials"
#: Retries of a trial whose worker process died (not of a trial that failed: that is a result).
DEFAULT_MAX_RETRIES = 2


@dataclass
class Tally:
    """Running counts for progress displays: trials done (resumed ones included) of ``total``."""

    done: int
    total: int
    grasp: int = 0
    functional: int = 0

    def add(self, outcome: TrialOutcome) -> None:
        self.done += 1
        self.grasp += int(outcome.grasp_success)
        self.functional += int(outcome.functional_success)

    @property
    def grasp_rate(self) -> float:
        return self.grasp / self.done if self.done else 0.0

    @property
    def functional_rate(self) -> float:
        return self.functional / self.done if self.done else 0.0


@dataclass(frozen=True)
class EvalRun:
    """What a run did: the summary, every outcome of the plan (spec order), how many ran now and were resumed."""

    summary: dict[str, Any]
    outcomes: list[TrialOutcome]
    ran: int
    resumed: int
    folder: Path


def trial_dir(folder: Path, key: str) -> Path:
    """Return the folder of trial ``key`` in run folder ``folder``."""
    return Path(folder) / TRIALS_DIR / key


def _backend(name: str, jobs: list[Job], *, fn_path: str, workers: int, max_retries: int,
             ray_address: str | None) -> Generator[TrialOutcome, None, None]:
    if name == "local":
        from regrasp.eval.local import run_local

        return run_local(jobs, fn_path=fn_path, workers=workers, max_retries=max_retries)
    from regrasp.eval.ray_backend import run_ray

    return run_ray(jobs, fn_path=fn_path, workers=workers, max_retries=max_retries, address=ray_address)


def _check_same_trial_fn(folder: Path, trial_fn: str) -> None:
    """Refuse to mix outcomes of two trial functions in one results file (a synthetic try, then the real run)."""
    path = folder / PLAN_FILE
    if not path.exists():
        return
    try:
        before = json.loads(path.read_text(encoding="utf-8"))["config"]["trial_fn"]
    except (OSError, ValueError, KeyError, TypeError):
        return  # an unreadable plan is rewritten; the results lines carry no trial function to compare
    if before != trial_fn:
        raise ConfigError(f"run folder {folder}", expected=f"the trial function of its results ({before})",
                          got=trial_fn, hint="use another --out for another trial function")


def run_eval(
    plan: TrialPlan,
    folder: Path,
    *,
    backend: str = "local",
    workers: int = 1,
    ray_address: str | None = None,
    trial_fn: str = DEFAULT_TRIAL_FN,
    max_retries: int = DEFAULT_MAX_RETRIES,
    on_start: Callable[[Tally], None] | None = None,
    on_result: Callable[[TrialOutcome, Tally], None] | None = None,
) -> EvalRun:
    """Run the plan's trials that ``folder`` has no results for yet; return the run with its summary.

    ``on_start`` is called once with the tally of the resumed trials, ``on_result`` in this process
    after each trial's line is on disk. The summary is written even when the run is
    interrupted (KeyboardInterrupt propagates), covering the trials finished so far.

    Raises:
        ConfigError: unknown backend, workers < 1, a ray address with the local backend, a trial
            function that does not import or differs from the one of the folder's results, an
            unreachable ray address.
        OptionalDependencyError: the ray backend without ray installed.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"backend {backend!r}", expected="one of " + ", ".join(BACKENDS))
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("workers", expected="an integer >= 1", got=repr(workers))
    if ray_address and backend != "ray":
        raise ConfigError("--ray-address", expected="--backend ray with it", got=f"--backend {backend}")
    if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
        raise ConfigError("max_retries", expected="an integer >= 0", got=repr(max_retries))
    resolve_trial_fn(trial_fn)  # fail here, once, rather than in every worker

    folder = Path(folder).resolve()
    _check_same_trial_fn(folder, trial_fn)
    config = {**plan.config, "trial_fn": trial_fn, "backend": backend, "workers": workers,
              "ray_address": ray_address}
    write_json_atomic(folder / PLAN_FILE, {
        "config": config, "keys": [s.key for s in plan.specs],
        "invalid_instances": [inv.to_json() for inv in plan.invalid],
    })
    log = ResultsLog(folder)
    finished = log.load()
    wanted = {s.key for s in plan.specs}
    resumed = {k: o for k, o in finished.items() if k in wanted}
    jobs = [Job(s, str(trial_dir(folder, s.key))) for s in plan.specs if s.key not in resumed]
    tally = Tally(done=0, total=len(plan.specs))
    for outcome in resumed.values():
        tally.add(outcome)
    if on_start is not None:
        on_start(tally)
    ran: dict[str, TrialOutcome] = {}
    try:
        stream = _backend(backend, jobs, fn_path=trial_fn, workers=workers, max_retries=max_retries,
                          ray_address=ray_address)
        # closing(): on Ctrl-C or an error here, the backend stops its workers before we return.
        with log, contextlib.closing(stream):
            for outcome in stream:
                log.append(outcome)
                ran[outcome.spec.key] = outcome
                tally.add(outcome)
                if on_result is not None:
                    on_result(outcome, tally)
    finally:
        everything = {**resumed, **ran}
        outcomes = [everything[s.key] for s in plan.specs if s.key in everything]
        summary = summarize(outcomes, invalid_instances=plan.invalid, config=config)
        write_summary(folder, summary)
    return EvalRun(summary, outcomes, ran=len(ran), resumed=len(resumed), folder=folder)


def load_run(folder: Path) -> tuple[dict[str, Any], list[TrialOutcome], list[InvalidInstance]]:
    """Return the config, the outcomes (plan order) and the invalid instances of run folder ``folder``.

    Without ``plan.json`` (a results file from elsewhere) every trial in ``results.jsonl`` counts.

    Raises:
        ArtifactError: no results file, or an unreadable plan file.
    """
    folder = Path(folder)
    log = ResultsLog(folder)
    if not log.path.exists():
        raise ArtifactError(f"run folder {folder}", expected=f"a {log.path.name} file", got="none",
                            hint="run `regrasp eval ... --out DIR` first")
    finished = log.load()
    plan_path = folder / PLAN_FILE
    if not plan_path.exists():
        return {}, [finished[k] for k in sorted(finished)], []
    try:
        plan = json.loads(plan_path.read_text(encoding="utf-8"))
        keys = list(plan["keys"])
        invalid = [InvalidInstance(**d) for d in plan.get("invalid_instances", [])]
        config = dict(plan.get("config", {}))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ArtifactError(f"plan file {plan_path}", expected="the plan.json `regrasp eval` writes",
                            got=str(exc)) from None
    return config, [finished[k] for k in keys if k in finished], invalid
