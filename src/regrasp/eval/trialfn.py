"""The trial function an evaluation runs, named by import path, and the call every backend makes.

A trial function is ``fn(spec: TrialSpec, *, out_dir: Path | None) -> TrialOutcome`` (the real one is
:func:`regrasp.episode.run_trial`; :mod:`regrasp.eval.synthetic` has stand-ins for tests). It is named
``"module:function"`` and imported in each worker, so that nothing unpicklable crosses a process
boundary: the backends send the name, the spec as JSON and the trial's folder, and get JSON back.

This module is imported by every worker process before its first trial: it keeps its own imports
light (the trial's heavy modules are imported by the trial function itself).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import logging
import os
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from regrasp.episode.outcome import TrialOutcome, TrialSpec
from regrasp.errors import ConfigError

__all__ = ["DEFAULT_TRIAL_FN", "TrialFn", "resolve_trial_fn", "run_one", "error_outcome"]

#: The end-to-end episode of issue 7.
DEFAULT_TRIAL_FN = "regrasp.episode.trial:run_trial"
#: Written into the trial's folder when the trial function raises (the outcome's ``detail`` has one line).
TRACEBACK_FILE = "traceback.txt"

TrialFn = Callable[..., TrialOutcome]
_log = logging.getLogger(__name__)


@functools.cache
def resolve_trial_fn(path: str) -> TrialFn:
    """Return the callable named ``"package.module:function"``.

    Raises:
        ConfigError: a malformed name, a module that does not import, or a missing or non-callable attribute.
    """
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise ConfigError(f"trial function {path!r}", expected="'package.module:function'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"trial function {path!r}", expected="an importable module", got=str(exc)) from None
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ConfigError(f"trial function {path!r}", expected=f"a function {attr!r} in {module_name}",
                          got="nothing callable of that name")
    return fn


def error_outcome(spec: TrialSpec, detail: str) -> TrialOutcome:
    """Return the outcome of a trial that ended in an exception or a lost worker (failure reason "error")."""
    return TrialOutcome(spec=spec, failure_reason="error", detail=detail)


def run_one(fn_path: str, spec_json: dict[str, Any], out_dir: str | None) -> dict[str, Any]:
    """Run one trial and return its outcome as JSON; an exception becomes a failure_reason "error" outcome.

    The outcome's spec is set to the one given, so that its key is the one the harness resumes by.
    """
    # As `regrasp` itself does: a worker on a headless node renders offscreen (EGL), not to a display.
    os.environ.setdefault("MUJOCO_GL", "egl")
    spec = TrialSpec.from_json(spec_json)
    folder = Path(out_dir) if out_dir is not None else None
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    try:
        outcome = resolve_trial_fn(fn_path)(spec, out_dir=folder)
        if not isinstance(outcome, TrialOutcome):
            raise TypeError(f"{fn_path} returned {type(outcome).__name__}, not a TrialOutcome")
    except Exception as exc:  # a bug in the trial: recorded, and the rest of the run goes on
        _log.warning("trial %s raised %s: %s", spec.key, type(exc).__name__, exc)
        if folder is not None:
            (folder / TRACEBACK_FILE).write_text(traceback.format_exc(), encoding="utf-8")
        return error_outcome(spec, f"{type(exc).__name__}: {exc}").to_json()
    return dataclasses.replace(outcome, spec=spec).to_json()
