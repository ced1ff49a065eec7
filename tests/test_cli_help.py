"""Every command's ``--help`` prints and exits 0 (a stray "%" in a config field's doc once broke two)."""

from __future__ import annotations

import argparse

import pytest

from regrasp.cli import build_parser


def _command_paths(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    paths = [prefix]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                paths += _command_paths(sub, prefix + (name,))
    return paths


_PATHS = _command_paths(build_parser())


def test_the_walk_finds_the_nested_commands():
    assert ("shape", "build") in _PATHS and ("bench", "plan") in _PATHS and ("demo",) in _PATHS


@pytest.mark.parametrize("path", _PATHS, ids=lambda p: " ".join(p) or "regrasp")
def test_help_prints(path, capsys):
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args([*path, "--help"])
    assert info.value.code == 0
    assert "usage: regrasp" in capsys.readouterr().out
