"""``regrasp demo``: one full functional regrasp in the simulation, with pictures, timings and a report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["register", "DEFAULT_SEEDS"]

#: Default novel instance (test seed) per category: the demo's instance unless --seed is given.
DEFAULT_SEEDS = {"spray_bottle": 1, "watering_can": 0, "mug": 0}

_EPILOG = """\
The trial: a novel instance (a test seed of the category's generator, never seen in training) lies on
the table at --yaw. The robot sees it with its head camera (rendered RGB-D with Kinect-like noise),
segments it and estimates its pose, registers the category's shape space to it and carries the
functional grasp onto it, samples supportive grasps, searches the handover (Algorithm 1), takes the
object with the supportive hand, looks at it in hand to correct its pose, hands it over to the
functional hand and uses it (pulls the trigger / tilts the can). Every motion is collision-checked.
Writes into --out: outcome.json (success metrics, failure reason, retries), timings.json (compute
seconds per pipeline stage, the paper's Table II rows), a picture per stage, report.html, and with
--video episode.mp4. Exit status 0 when the regrasp was functional and the object used, 1 otherwise,
2 on bad input.
"""


def register(sub: Any) -> None:
    p = sub.add_parser("demo", help="one full functional regrasp in the simulation (pictures, timings, report)",
                       description=__doc__, epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--category", default="spray_bottle", help="object category (default: spray_bottle)")
    p.add_argument("--seed", type=int, default=None,
                   help="test seed of the novel instance (default: the category's demo instance)")
    p.add_argument("--instance", default=None, metavar="JSON",
                   help="an annotated object file (objects JSON format) instead of a generated instance")
    p.add_argument("--yaw", type=float, default=0.0, help="placement yaw in degrees (protocol: -45, 0, 45)")
    p.add_argument("--trial-seed", type=int, default=None,
                   help="seed of placement jitter, sensor noise and the pipeline's sampling (default: the seed "
                        "`regrasp eval --seed 0` gives this instance and yaw, so the demo is that trial)")
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder (default: ./demo_out)")
    p.add_argument("--video", action="store_true", help="also record the episode (episode.mp4)")
    p.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    from regrasp.episode.outcome import TrialSpec
    from regrasp.episode.report import write_trial_files
    from regrasp.episode.trial import EpisodeConfig, run_trial
    from regrasp.errors import ConfigError
    from regrasp.objects import get_category

    get_category(args.category)  # unknown category: one readable line, exit 2
    if args.instance is not None and not Path(args.instance).is_file():
        raise ConfigError(f"--instance {args.instance}", expected="an objects JSON file", got="no such file")
    from regrasp.eval.specs import instance_name, trial_seed

    seed = args.seed if args.seed is not None else DEFAULT_SEEDS.get(args.category, 0)
    spec = TrialSpec(args.category, instance_seed=seed, yaw_deg=args.yaw,
                     instance_path=str(args.instance) if args.instance else None)
    run_seed = args.trial_seed if args.trial_seed is not None else trial_seed(0, instance_name(spec), args.yaw, 0)
    spec = TrialSpec(spec.category, spec.instance_seed, spec.yaw_deg, run_seed, spec.instance_path)
    print(f"regrasp demo: {spec.key} -> {args.out}/", file=sys.stderr)
    outcome = run_trial(spec, args.out, EpisodeConfig(video=args.video))
    write_trial_files(args.out, outcome)
    t = outcome.timings
    print(f"grasp_success={outcome.grasp_success} functional_success={outcome.functional_success} "
          f"functional_use={outcome.functional_use} failure_reason={outcome.failure_reason} "
          f"retries={outcome.retries}")
    if outcome.detail:
        print(f"detail: {outcome.detail.splitlines()[0]}")
    print("compute (s): " + ", ".join(f"{k} {v:.2f}" for k, v in t.items()))
    print(f"report: {args.out / 'report.html'}")
    if outcome.failure_reason == "invalid_input":
        print(f"regrasp: error: {outcome.detail.splitlines()[0]}", file=sys.stderr)
        return 2
    return 0 if outcome.functional_success and outcome.functional_use else 1
