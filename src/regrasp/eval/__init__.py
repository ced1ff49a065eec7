"""Evaluation at scale (issue 8): many independent trials on a process pool or Ray, streamed to
``results.jsonl``, resumable, summarised as the paper's Tables I and II, and reported in HTML.

The trial function is named by import path (default :data:`DEFAULT_TRIAL_FN`, the end-to-end episode)
and imported lazily in the workers; :mod:`regrasp.eval.synthetic` has deterministic stand-ins.
Reports (matplotlib) live in :mod:`regrasp.eval.report`, imported on use.
"""

from regrasp.eval.paper import PAPER_CITATION, PAPER_TABLE_I, PAPER_TABLE_I_OVERALL, PAPER_TABLE_II
from regrasp.eval.results import RESULTS_FILE, ResultsLog
from regrasp.eval.runner import BACKENDS, EvalRun, Tally, load_run, run_eval, trial_dir
from regrasp.eval.specs import InvalidInstance, TrialPlan, instance_name, make_specs, plan_trials, trial_seed
from regrasp.eval.summary import SUMMARY_FILE, SUMMARY_KEYS, summarize, write_summary
from regrasp.eval.trialfn import DEFAULT_TRIAL_FN, resolve_trial_fn, run_one

__all__ = [
    "BACKENDS", "DEFAULT_TRIAL_FN", "EvalRun", "InvalidInstance", "PAPER_CITATION", "PAPER_TABLE_I",
    "PAPER_TABLE_I_OVERALL", "PAPER_TABLE_II", "RESULTS_FILE", "ResultsLog", "SUMMARY_FILE", "SUMMARY_KEYS",
    "Tally", "TrialPlan", "instance_name", "load_run", "make_specs", "plan_trials", "resolve_trial_fn",
    "run_eval", "run_one", "summarize", "trial_dir", "trial_seed", "write_summary",
]
