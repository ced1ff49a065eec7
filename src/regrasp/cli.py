"""The ``regrasp`` command line.

Each command group lives beside the code it drives, in a module that exposes
``register(subparsers) -> None``; this file only lists those modules. A registered sub-command sets
``func`` on its parser to a callable ``(argparse.Namespace) -> int``. Heavy imports (MuJoCo, torch)
happen inside those callables so that ``regrasp --help`` stays instant.

Errors derived from :class:`regrasp.errors.RegraspError` end the command with one readable line and
exit status 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from regrasp import __version__
from regrasp.errors import RegraspError

#: Modules providing ``register(subparsers)``, in the order their groups appear in ``--help``.
_GROUPS: tuple[str, ...] = (
    "regrasp.objects.cli",
    "regrasp.perception.cli",
    "regrasp.robot.cli",
    "regrasp.shape.cli",
    "regrasp.grasping.cli",
    "regrasp.bench.cli",
    "regrasp.planning.cli",
    "regrasp.eval.cli",
    "regrasp.episode.cli",
)


def build_parser() -> argparse.ArgumentParser:
    """Return the full argument parser with every command group registered."""
    parser = argparse.ArgumentParser(
        prog="regrasp",
        description=(
            "Autonomous bimanual functional regrasping of novel object instances "
            "(Pavlichenko et al., Humanoids 2019) in MuJoCo."
        ),
    )
    parser.add_argument("--version", action="version", version=f"regrasp {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _GROUPS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit status."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
        format="%(levelname)s %(name)s: %(message)s",
    )
    func = getattr(args, "func", None)
    if func is None:
        # A group without its sub-command prints that group's help.
        target = getattr(args, "group_parser", parser)
        target.print_help()
        return 1
    try:
        return int(func(args) or 0)
    except RegraspError as exc:
        print(f"regrasp: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("regrasp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
