"""The ``regrasp shape`` command group is registered with its sub-commands and options."""

from __future__ import annotations

from pathlib import Path

from regrasp.cli import build_parser


def test_shape_commands_parse():
    parser = build_parser()
    args = parser.parse_args(["shape", "build", "spray_bottle", "--out", "x.npz", "--beta", "0.05"])
    assert args.category == "spray_bottle" and args.out == Path("x.npz") and args.beta == 0.05
    assert callable(args.func)
    args = parser.parse_args(["shape", "show", "watering_can", "--seed", "7", "--out", "f.png"])
    assert args.seed == 7 and callable(args.func)
    args = parser.parse_args(["bench", "shape", "--json", "r.json", "--category", "mug"])
    assert args.category == "mug"
    args = parser.parse_args(["bench", "cpd", "--json", "r.json", "--sizes", "100,200"])
    assert args.sizes == (100, 200)
