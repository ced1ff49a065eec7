"""``regrasp objects ...``: generate object instances, render previews of annotated instances."""

from __future__ import annotations

import argparse
import io
from pathlib import Path
from typing import Any

__all__ = ["register"]

_EPILOG = """\
Object frame: origin at the centre of the base, +z up, +x toward the functional front (spray nozzle,
can spout, mug handle). Every instance is written as <id>.obj (watertight mesh, metres),
<id>_trigger.obj (spray bottles: the hinged trigger), <id>.json (annotation: category, mesh,
T_obj_functional as a 4x4 list, functional_point, trigger hinge, seed, params; the format is
documented in regrasp.objects.annotation) and <id>.png (preview: grasp frame x red, y green, z blue,
the functional point magenta). Any folder of such files is what --instances DIR takes elsewhere.
"""


def register(sub: Any) -> None:
    """Add the ``objects`` group and its sub-commands."""
    group = sub.add_parser(
        "objects", help="generate object instances (meshes, annotations, previews) and show them",
        description="Object categories with procedural generators: spray_bottle, watering_can, mug.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    group.set_defaults(group_parser=group)
    osub = group.add_subparsers(dest="objects_command", metavar="COMMAND")

    gen = osub.add_parser(
        "generate", help="write N novel instances of a category (or its training set) to a folder",
        description="Write novel instances seed S, S+1, ..., S+N-1 of CATEGORY (meshes, JSON, PNG) into DIR.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    gen.add_argument("category", metavar="CATEGORY", help="spray_bottle, watering_can or mug")
    gen.add_argument("--count", type=int, default=1, help="number of instances (default: 1)")
    gen.add_argument("--seed", type=int, default=0,
                     help="seed of the first instance; test seeds are < 2^31 (default: 0)")
    gen.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder (created if missing)")
    gen.add_argument("--training", action="store_true",
                     help="write the category's canonical instance and training set instead (ignores --count, --seed)")
    gen.add_argument("--no-preview", dest="preview", action="store_false", help="skip the PNG previews")
    gen.add_argument("--size", type=int, default=400, help="preview height in pixels (default: 400)")
    gen.set_defaults(func=_generate)

    show = osub.add_parser("show", help="render the preview of an annotated instance (<id>.json) to a PNG")
    show.add_argument("annotation", type=Path, metavar="FILE.json", help="instance annotation file")
    show.add_argument("--out", type=Path, required=True, metavar="FILE.png", help="where to write the picture")
    show.add_argument("--size", type=int, default=400, help="preview height in pixels (default: 400)")
    show.set_defaults(func=_show)

    lst = osub.add_parser("list", help="list the built-in categories and their parameters")
    lst.set_defaults(func=_list)


def _png(instance: Any, size: int) -> bytes:
    from PIL import Image

    from regrasp.objects.preview import render_preview

    buffer = io.BytesIO()
    Image.fromarray(render_preview(instance, size=size)).save(buffer, format="PNG")
    return buffer.getvalue()


def _generate(args: argparse.Namespace) -> int:
    from regrasp.errors import ConfigError
    from regrasp.objects.annotation import save_instance
    from regrasp.objects.category import _module, check_test_seed, generate_instance, get_category
    from regrasp.progress import track

    if args.count < 1:
        raise ConfigError("--count", expected="at least 1", got=str(args.count))
    if args.size < 16:
        raise ConfigError("--size", expected="at least 16 pixels", got=str(args.size))
    if args.training:
        jobs = [lambda inst=inst: inst for inst in get_category(args.category).training]
    else:
        _module(args.category)  # fail fast on a bad name or seed range, before anything is written
        check_test_seed(args.seed)
        check_test_seed(args.seed + args.count - 1)
        jobs = [lambda seed=seed: generate_instance(args.category, seed)
                for seed in range(args.seed, args.seed + args.count)]
    written = []
    for job in track(jobs, f"{args.category}"):
        instance = job()
        extra = {f"{instance.id}.png": _png(instance, args.size)} if args.preview else None
        written.append(save_instance(instance, args.out, extra_files=extra))
    print(f"wrote {len(written)} {args.category} instance(s) to {args.out}")
    return 0


def _show(args: argparse.Namespace) -> int:
    from regrasp.objects.annotation import load_instance
    from regrasp.objects.meshio import atomic_path

    instance = load_instance(args.annotation)
    data = _png(instance, args.size)
    with atomic_path(args.out) as tmp:
        tmp.write_bytes(data)
    print(f"wrote {args.out}")
    return 0


def _list(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from regrasp.objects.category import CATEGORY_NAMES, TRAINING_SIZES, _module
    from regrasp.objects.params import Choice

    table = Table(title="object categories")
    for column in ("category", "training set", "parameters"):
        table.add_column(column)
    for name in CATEGORY_NAMES:
        params = _module(name).PARAMS
        text = ", ".join(
            f"{k}={'|'.join(v.options)}" if isinstance(v, Choice) else f"{k}=[{v.lo:g}, {v.hi:g}]"
            for k, v in params.items()
        )
        table.add_row(name, str(TRAINING_SIZES[name]), text)
    Console().print(table)
    return 0
