"""The public names of regrasp.eval (a name that disappears breaks its users, so it breaks this test)."""

from __future__ import annotations

import importlib

import pytest

PUBLIC = {
    "regrasp.eval": ["plan_trials", "make_specs", "trial_seed", "instance_name", "TrialPlan", "InvalidInstance",
                     "run_eval", "EvalRun", "Tally", "load_run", "trial_dir", "BACKENDS", "ResultsLog",
                     "summarize", "write_summary", "SUMMARY_KEYS", "DEFAULT_TRIAL_FN", "resolve_trial_fn", "run_one",
                     "PAPER_TABLE_I", "PAPER_TABLE_II", "PAPER_CITATION"],
    "regrasp.eval.report": ["write_report", "rebuild"],
    "regrasp.eval.ray_backend": ["run_ray", "check_ray_address"],
    "regrasp.eval.local": ["run_local"],
    "regrasp.eval.synthetic": ["synthetic_trial", "crash_once_trial", "crash_always_trial", "raising_trial"],
    "regrasp.eval.cli": ["register"],
}


@pytest.mark.parametrize("module", sorted(PUBLIC))
def test_public_names_exist(module):
    mod = importlib.import_module(module)
    assert [name for name in PUBLIC[module] if not hasattr(mod, name)] == []


def test_importing_the_package_stays_light():
    # Worker processes import regrasp.eval before their first trial: no numpy, torch or matplotlib there.
    import subprocess
    import sys

    code = ("import sys, regrasp.eval, regrasp.eval.local, regrasp.eval.ray_backend; "
            "print(sorted(m for m in ('numpy', 'torch', 'matplotlib', 'trimesh', 'ray') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
