"""``regrasp bench NAME --json FILE``: one sub-command per benchmark module in :mod:`regrasp.bench`."""

from __future__ import annotations

import argparse
import importlib
import json
from typing import Any

from regrasp.config import add_config_arguments, config_from_namespace

#: Benchmark name -> module (each has Config, DESCRIPTION and run(config) -> dict).
BENCHMARKS: dict[str, str] = {
    "cpd": "regrasp.bench.cpd",
    "shape": "regrasp.bench.shape",
    "icp": "regrasp.bench.icp",
    "ik": "regrasp.bench.ik",
    "collision": "regrasp.bench.collision",
    "perception": "regrasp.bench.perception",
    "plan": "regrasp.bench.plan",
    "support": "regrasp.bench.support",
    "motion": "regrasp.bench.motion",
    "sim": "regrasp.bench.sim",
    "raycast": "regrasp.bench.raycast",
    "perceive": "regrasp.bench.perceive",
}


def register(sub: Any) -> None:
    """Add the ``bench`` group and one sub-command per benchmark."""
    group = sub.add_parser("bench", help="measure speed and accuracy of a stage against ground truth and peers")
    group.set_defaults(group_parser=group)
    bsub = group.add_subparsers(dest="bench", metavar="NAME")
    for name, module_name in BENCHMARKS.items():
        module = importlib.import_module(module_name)
        p = bsub.add_parser(name, help=module.DESCRIPTION, description=module.DESCRIPTION)
        p.add_argument("--json", dest="json_path", required=True, metavar="FILE", help="where to write the results")
        add_config_arguments(p, module.Config)
        p.set_defaults(func=_runner(module))


def _runner(module: Any) -> Any:
    def run(args: argparse.Namespace) -> int:
        from regrasp.bench.common import machine_info, write_json

        config = config_from_namespace(module.Config, args)
        result = module.run(config)
        result.setdefault("machine", machine_info())
        path = write_json(args.json_path, result)
        printable = {k: v for k, v in result.items() if k != "machine"}
        print(json.dumps(printable, indent=2))
        print(f"wrote {path}")
        return 0

    return run
