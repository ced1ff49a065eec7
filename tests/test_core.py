"""The error tree, the array checks, the dataclass-config CLI plumbing and the CLI entry point."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from regrasp import errors
from regrasp.cli import build_parser, main
from regrasp.config import add_config_arguments, config_from_namespace, option
from regrasp.typing import check_array, check_points


def test_every_error_derives_from_the_base():
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert issubclass(cls, errors.RegraspError), name


def test_message_says_expected_and_got():
    exc = errors.ShapeError("points", expected="shape (N, 3)", got="shape (5, 2)")
    assert str(exc) == "points: expected shape (N, 3), got shape (5, 2)"
    assert isinstance(exc, ValueError)
    unknown = errors.UnknownNameError("category 'x'", expected="one of a, b")
    assert str(unknown) == "category 'x': expected one of a, b"  # not KeyError's quoted repr


def test_check_array_accepts_and_converts():
    arr = check_array("p", [[1, 2, 3]], ("N", 3))
    assert arr.dtype == np.float64 and arr.shape == (1, 3)


@pytest.mark.parametrize(
    "value, shape, error",
    [
        (np.zeros((4, 2)), ("N", 3), errors.ShapeError),
        (np.zeros(3), ("N", 3), errors.ShapeError),
        ("not numbers", (3,), errors.ShapeError),
        (np.array([[np.nan, 0, 0]]), ("N", 3), errors.NonFiniteError),
        (np.array([[np.inf, 0, 0]]), ("N", 3), errors.NonFiniteError),
        (np.zeros((3, 4)), ("K", "K"), errors.ShapeError),
    ],
)
def test_check_array_rejects(value, shape, error):
    with pytest.raises(error):
        check_array("x", value, shape)


@given(st.integers(0, 4))
def test_check_points_minimum(n):
    pts = np.zeros((n, 3))
    if n < 3:
        with pytest.raises(errors.TooFewPointsError):
            check_points("cloud", pts, min_points=3)
    else:
        assert check_points("cloud", pts, min_points=3).shape == (n, 3)


@dataclass(frozen=True)
class _Demo:
    count: int = option(4, "How many.")
    scale: float = option(1.5, "A scale.")
    name: str = option("a", "A name.", choices=("a", "b"))
    fast: bool = option(False, "Go fast.")
    yaws: tuple[float, ...] = option((-45.0, 0.0, 45.0), "Yaw angles.")


def test_config_round_trip_through_argparse():
    parser = argparse.ArgumentParser()
    add_config_arguments(parser, _Demo)
    assert config_from_namespace(_Demo, parser.parse_args([])) == _Demo()
    cfg = config_from_namespace(_Demo, parser.parse_args(["--count", "7", "--fast", "--yaws", "10,20"]))
    assert cfg == _Demo(count=7, fast=True, yaws=(10.0, 20.0))
    assert "How many." in parser.format_help()
    with pytest.raises(SystemExit):
        parser.parse_args(["--name", "zzz"])


def test_cli_help_and_version(capsys):
    parser = build_parser()
    assert "regrasp" in parser.format_help()
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert main([]) == 1  # no command: prints help, non-zero
