"""Dataclass configs whose field docs become the command line's ``--help``.

Every stage has a config dataclass; each field carries its help text in ``metadata={"help": ...}``
(use :func:`option`). :func:`add_config_arguments` turns such a dataclass into argparse options
(``field_name`` -> ``--field-name``) and :func:`config_from_namespace` reads them back, so the CLI and
the library share one definition of every default.

Example::

    @dataclass(frozen=True)
    class IcpConfig:
        max_iterations: int = option(30, "ICP iterations per hypothesis.")

    add_config_arguments(parser, IcpConfig)
    cfg = config_from_namespace(IcpConfig, parser.parse_args())
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from typing import Any, TypeVar, cast

from regrasp.errors import ConfigError

__all__ = ["option", "add_config_arguments", "config_from_namespace"]

C = TypeVar("C")


def option(default: Any, help: str, *, choices: tuple[Any, ...] | None = None, cli: bool = True) -> Any:
    """Return a dataclass field with ``default`` and a help text (shown by ``--help``).

    Mutable defaults (lists, dicts, tuples of them) should be passed as tuples.
    ``cli=False`` keeps a field out of the command line (library-only knobs).
    """
    return dataclasses.field(default=default, metadata={"help": help, "choices": choices, "cli": cli})


def _base_type(tp: Any) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _base_type(args[0]) if len(args) == 1 else str
    return tp


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, *, prefix: str = "") -> None:
    """Add one ``--option`` per field of dataclass ``cls`` to ``parser`` (help from the field metadata)."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.metadata.get("cli", True):
            continue
        flag = "--" + (prefix + f.name).replace("_", "-")
        # argparse %-formats help strings: a literal "%" in a field's doc ("5% of it") must be escaped.
        help_text = f.metadata.get("help", "").replace("%", "%%")
        tp = _base_type(hints[f.name])
        default = f.default if f.default is not dataclasses.MISSING else None
        dest = prefix + f.name
        if tp is bool:
            parser.add_argument(
                flag, dest=dest, action=argparse.BooleanOptionalAction, default=default,
                help=f"{help_text} (default: {default})",
            )
            continue
        origin = typing.get_origin(tp)
        if origin is tuple:
            item = typing.get_args(tp)[0] if typing.get_args(tp) else str
            parser.add_argument(
                flag, dest=dest, type=_comma_list(item), default=default, metavar="A,B,...",
                help=f"{help_text} (comma-separated; default: {','.join(map(str, default or ()))})",
            )
            continue
        parser.add_argument(
            flag, dest=dest, type=tp if tp in (int, float, str) else str, default=default,
            choices=f.metadata.get("choices"), help=f"{help_text} (default: {default})",
        )


def _comma_list(item: type) -> Any:
    def parse(text: str) -> tuple[Any, ...]:
        try:
            return tuple(item(t) for t in text.split(",") if t.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a comma-separated list of {item.__name__}, got {text!r}"
            ) from None

    return parse


def config_from_namespace(cls: type[C], ns: argparse.Namespace, *, prefix: str = "", **overrides: Any) -> C:
    """Build dataclass ``cls`` from parsed arguments (fields absent from ``ns`` keep their defaults)."""
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cast(Any, cls)):
        key = prefix + f.name
        if hasattr(ns, key):
            values[f.name] = getattr(ns, key)
    values.update(overrides)
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(cls.__name__, expected="valid field values", got=str(exc)) from None
