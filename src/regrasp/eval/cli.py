"""``regrasp eval ...``: many independent trials on a process pool or Ray, streamed, resumable, reported."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

__all__ = ["register", "parse_instances", "parse_yaws"]

_EPILOG = """\
Every trial is an independent, seeded episode: a novel instance lying on the table at a yaw; its seed
is derived from --seed, the instance, the yaw and the repetition, so a trial's outcome does not depend
on the backend, the worker count or the other trials. Results stream to DIR/results.jsonl (one line
per trial); rerunning the same command with the same --out runs only the trials not there yet (after
a crash or Ctrl-C). At the end: DIR/summary.json (Table I and II figures), DIR/report.html (with the
paper's figures, plots under DIR/plots/, a thumbnail per trial linking to its pictures in
DIR/trials/<key>/). `regrasp eval report DIR` rebuilds summary and report from results.jsonl.
The paper's protocol (VI): 3 instances, yaws -45,0,45, 3 trials each (--trials-per 3): 27 trials.
"""


def parse_instances(text: str) -> int | Path:
    """Return N for "N" (test seeds 0..N-1), else the folder path."""
    from regrasp.errors import ConfigError

    if text.strip().isdigit():
        return int(text)
    path = Path(text)
    if not path.is_dir():
        raise ConfigError(f"--instances {text!r}", expected="a number of test seeds or a folder of <id>.json files",
                          got="no such folder")
    return path


def parse_yaws(text: str) -> list[float]:
    """Return the angles of a comma-separated list of degrees ("-45,0,45")."""
    from regrasp.errors import ConfigError

    try:
        return [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ConfigError(f"--yaws {text!r}", expected="comma-separated angles in degrees, e.g. -45,0,45") from None


def register(sub: Any) -> None:
    """Add the ``eval`` command (run an evaluation) and its ``report`` sub-command."""
    from regrasp.eval.runner import BACKENDS, DEFAULT_MAX_RETRIES
    from regrasp.eval.trialfn import DEFAULT_TRIAL_FN

    p = sub.add_parser(
        "eval", help="run many trials (process pool or Ray), stream results, summarise and report them",
        description="Evaluate the functional regrasp over many novel instances and yaws (the paper's Tables I, II).",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    # "--yaws -45,0,45": let a comma list of negative numbers be a value, as argparse does for "-45" alone.
    if hasattr(p, "_negative_number_matcher"):
        p._negative_number_matcher = re.compile(r"^-\d*\.?\d+([,\s]+[-+]?\d*\.?\d+)*[,\s]*$")
    p.add_argument("--category", metavar="C", help="object category: spray_bottle, watering_can, mug (required)")
    p.add_argument("--instances", default="3", metavar="N|DIR",
                   help="N: the generator's test seeds 0..N-1; DIR: every annotated object file (<id>.json) in a "
                        "folder, broken ones reported as invalid (default: 3)")
    p.add_argument("--yaws", default="-45,0,45", metavar="DEG,...",
                   help="placement yaws in degrees, comma-separated (default: -45,0,45)")
    p.add_argument("--trials-per", type=int, default=1, metavar="K",
                   help="trials per instance and yaw, each with its own seed (default: 1)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="run seed the trial seeds derive from (default: 0)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="parallel trials: worker processes (local; 1 = in this process) or local Ray CPUs (default: 1)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local: a process pool on this machine; ray: Ray tasks (pip install 'regrasp[ray]') "
                        "(default: local)")
    p.add_argument("--ray-address", metavar="ADDR",
                   help="Ray cluster to run on (host:port of the head node, ray://host:port or auto); "
                        "default: start a local Ray with --workers CPUs")
    p.add_argument("--max-retries", type=int, default=DEFAULT_MAX_RETRIES, metavar="R",
                   help=f"reruns of a trial whose worker process died (default: {DEFAULT_MAX_RETRIES})")
    p.add_argument("--trial-fn", default=DEFAULT_TRIAL_FN, metavar="MODULE:FUNCTION",
                   help=f"the trial function (default: {DEFAULT_TRIAL_FN}; "
                        "regrasp.eval.synthetic:synthetic_trial tries the harness without the simulator)")
    p.add_argument("--out", type=Path, metavar="DIR", help="run folder (created; reused to resume) (required)")
    p.add_argument("--no-report", dest="report", action="store_false", help="skip report.html and the plots")
    p.set_defaults(func=_run, group_parser=p)

    esub = p.add_subparsers(dest="eval_command", metavar="COMMAND")
    rep = esub.add_parser("report", help="rebuild DIR/summary.json and DIR/report.html from DIR/results.jsonl",
                          description="Rebuild summary.json and report.html of a run folder from its results.jsonl.")
    rep.add_argument("folder", type=Path, metavar="DIR", help="run folder of `regrasp eval --out DIR`")
    rep.set_defaults(func=_report)


def _line(summary: dict[str, Any]) -> str:
    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f}%"

    mean = summary["pipeline_s_mean"]
    return (f"{summary['trials']} trials: grasp {pct(summary['grasp_success_rate'])}, functional "
            f"{pct(summary['functional_success_rate'])}, use {pct(summary['functional_use_rate'])}, "
            f"pipeline {'-' if mean is None else f'{mean:.2f} s'} per trial")


def _run(args: argparse.Namespace) -> int:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from regrasp.errors import ConfigError
    from regrasp.eval.report import write_report
    from regrasp.eval.runner import Tally, run_eval
    from regrasp.eval.specs import plan_trials

    if not args.category:
        raise ConfigError("--category", expected="a category name (spray_bottle, watering_can, mug)", got="none")
    if args.out is None:
        raise ConfigError("--out", expected="a run folder", got="none")
    plan = plan_trials(args.category, parse_instances(args.instances), parse_yaws(args.yaws), args.trials_per,
                       args.seed)
    for inv in plan.invalid:
        print(f"regrasp: invalid instance {inv.instance}: {inv.reason}")

    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("grasp {task.fields[grasp]} functional {task.fields[functional]}"),
               TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, transient=False) as bar:
        task = bar.add_task(f"eval {args.category}", total=len(plan.specs), grasp="-", functional="-")

        def on_progress(tally: Tally) -> None:
            if tally.done:
                bar.update(task, completed=tally.done, grasp=f"{100 * tally.grasp_rate:.0f}%",
                           functional=f"{100 * tally.functional_rate:.0f}%")

        try:
            run = run_eval(plan, args.out, backend=args.backend, workers=args.workers, ray_address=args.ray_address,
                           trial_fn=args.trial_fn, max_retries=args.max_retries, on_start=on_progress,
                           on_result=lambda _outcome, tally: on_progress(tally))
        except KeyboardInterrupt:
            bar.stop()
            print(f"regrasp: interrupted; finished trials are in {args.out / 'results.jsonl'}: "
                  "rerun the same command to run the rest")
            return 130
    if run.resumed:
        print(f"resumed: {run.resumed} trial(s) already in {args.out / 'results.jsonl'}, ran {run.ran}")
    print(_line(run.summary))
    print(f"wrote {args.out / 'summary.json'}")
    if args.report:
        print(f"wrote {write_report(args.out, run.summary, run.outcomes, plan.invalid)}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from regrasp.eval.report import rebuild

    summary, path = rebuild(args.folder)
    print(_line(summary))
    print(f"wrote {args.folder / 'summary.json'}")
    print(f"wrote {path}")
    return 0
