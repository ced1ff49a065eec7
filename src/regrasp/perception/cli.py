"""``regrasp perception ...``: synthetic data, training."""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from regrasp.config import add_config_arguments, config_from_namespace

DEFAULT_CLASSES = ("spray_bottle", "watering_can", "mug")


def register(sub: Any) -> None:
    """Add the ``perception`` group."""
    from regrasp.perception.synth import SynthConfig
    from regrasp.perception.train import TrainConfig

    group = sub.add_parser("perception", help="synthetic RGB-D data and the segmentation/pose network (paper IV)")
    group.set_defaults(group_parser=group)
    psub = group.add_subparsers(dest="perception", metavar="COMMAND")

    p = psub.add_parser(
        "synth", help="render synthetic training scenes from the head camera",
        description="Render labelled RGB-D scenes (npz, one per scene) with instances of the categories' "
                    "training sets. Existing scene files in --out are kept, so an interrupted run resumes.",
    )
    p.add_argument("--count", type=int, required=True, help="number of scenes")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel rendering processes")
    p.add_argument("--seed", type=int, default=0, help="base seed; scene i uses the seed sequence (seed, i)")
    p.add_argument("--categories", default=",".join(DEFAULT_CLASSES), help="comma-separated category names")
    p.add_argument("--extra-instances", type=int, default=0,
                   help="per category, this many more instances drawn from training-range seeds (never a test "
                        "instance) beside the category's training set: more shapes for the network to generalise from")
    add_config_arguments(p, SynthConfig)
    p.set_defaults(func=_synth)

    t = psub.add_parser(
        "train", help="train the network on synthetic scenes (CPU)",
        description="Train the segmentation and pose network on scenes from `regrasp perception synth`; "
                    "writes safetensors weights and a JSON record of the run beside them.",
    )
    t.add_argument("--data", type=Path, required=True, help="folder of scene npz files")
    t.add_argument("--out", type=Path, required=True, help="weights file to write (.safetensors)")
    add_config_arguments(t, TrainConfig)
    t.set_defaults(func=_train)

    s = psub.add_parser(
        "show", help="picture of detections: masks, voted centres, object axes",
        description="Detect objects in a scene (a file from `perception synth`, or a new held-out scene of "
                    "novel instances rendered from --seed) and draw masks, centres and estimated axes.",
    )
    s.add_argument("--scene", type=Path, default=None, help="scene npz (default: render a held-out scene)")
    s.add_argument("--seed", type=int, default=10_000, help="seed of the rendered scene and its novel instances")
    s.add_argument("--weights", type=Path, default=None, help="network weights (default: the shipped model)")
    s.add_argument("--classical", action="store_true", help="use the classical baseline instead of the network")
    s.add_argument("--out", type=Path, required=True, help="PNG to write")
    s.set_defaults(func=_show)


def _synth_worker(job: tuple[int, int, str, tuple[str, ...], Any, int]) -> str:
    index, seed, out_dir, categories, config, extra = job
    import numpy as np

    from regrasp.perception.synth import render_scene, save_scene

    path = Path(out_dir) / f"scene_{index:06d}.npz"
    if path.exists():
        return str(path)
    instances = _instances(categories, extra)
    scene = render_scene(np.random.default_rng([seed, index]), instances, ("background", *categories), config=config)
    save_scene(scene, path)
    return str(path)


_INSTANCE_CACHE: dict[tuple[tuple[str, ...], int], list[Any]] = {}

#: Offset (from TRAINING_SEED_BASE) of the seeds of the extra training instances, past any training set's.
_EXTRA_SEED_OFFSET = 1_000_000


def _instances(categories: tuple[str, ...], extra: int = 0) -> list[Any]:
    key = (categories, extra)
    if key not in _INSTANCE_CACHE:
        import importlib

        import numpy as np

        from regrasp.objects.category import TRAINING_SEED_BASE, build_instance, get_category
        from regrasp.objects.params import sample_params

        out = []
        for c in categories:
            cat = get_category(c)
            out.extend(cat.training)
            if extra and cat.generator is not None:
                space = importlib.import_module(f"regrasp.objects.{c}").PARAMS
                for i in range(extra):
                    s = TRAINING_SEED_BASE + _EXTRA_SEED_OFFSET + i
                    params = sample_params(space, np.random.default_rng(s))
                    out.append(build_instance(c, params, id=f"{c}_extra_{i:04d}", seed=s))
        _INSTANCE_CACHE[key] = out
    return _INSTANCE_CACHE[key]


def _synth(args: argparse.Namespace) -> int:
    from regrasp.objects.category import get_category
    from regrasp.perception.synth import SynthConfig
    from regrasp.progress import track

    categories = tuple(c.strip() for c in args.categories.split(",") if c.strip())
    for c in categories:
        get_category(c)  # unknown names fail here, before any worker starts
    config = config_from_namespace(SynthConfig, args)
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(i, args.seed, str(args.out), categories, config, args.extra_instances) for i in range(args.count)]
    if args.workers <= 1:
        for job in track(jobs, "rendering scenes"):
            _synth_worker(job)
    else:
        with mp.get_context("spawn").Pool(args.workers) as pool:
            for _ in track(pool.imap_unordered(_synth_worker, jobs, chunksize=4), "rendering scenes", total=len(jobs)):
                pass
    print(f"{args.count} scenes in {args.out}")
    return 0


def _train(args: argparse.Namespace) -> int:
    from rich.progress import Progress

    from regrasp.errors import ArtifactError
    from regrasp.perception.train import TrainConfig, train

    paths = sorted(args.data.glob("scene_*.npz"))
    if not paths:
        raise ArtifactError(f"training data {args.data}", expected="scene_*.npz files", got="none",
                            hint="generate them with `regrasp perception synth --count N --out DIR`")
    config = config_from_namespace(TrainConfig, args)
    command = "regrasp " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    interactive = sys.stderr.isatty()
    with Progress(disable=not interactive) as bar:
        task = bar.add_task("training", total=config.steps)
        t0 = time.perf_counter()

        def report(step: int, steps: int, losses: dict[str, float]) -> None:
            text = " ".join(f"{k}={v:.3f}" for k, v in losses.items())
            bar.update(task, completed=step, description=f"training {text}")
            if not interactive:  # a log file: one plain line per report
                print(f"step {step}/{steps} {time.perf_counter() - t0:.0f} s {text}", file=sys.stderr, flush=True)

        result = train(paths, args.out, config=config, command=command, progress=report)
    print(f"wrote {result.weights} ({result.n_scenes} scenes, {result.steps} steps, {result.seconds:.0f} s)")
    print("final losses: " + ", ".join(f"{k} {v:.4f}" for k, v in result.final_losses.items()))
    return 0


def _show(args: argparse.Namespace) -> int:
    import numpy as np

    from regrasp.objects.category import get_category
    from regrasp.perception.classical import ClassicalDetector
    from regrasp.perception.detector import Detector
    from regrasp.perception.frame import RGBDFrame
    from regrasp.perception.overlay import draw_detections
    from regrasp.perception.synth import SynthConfig, load_scene, render_scene

    if args.scene is not None:
        scene = load_scene(args.scene)
    else:
        instances = [get_category(c).generate(args.seed + i) for c in DEFAULT_CLASSES for i in range(3)]
        scene = render_scene(np.random.default_rng(args.seed), instances, ("background", *DEFAULT_CLASSES),
                             config=SynthConfig(on_table_fraction=1.0, max_objects=3))
    frame = RGBDFrame(scene.rgb, scene.depth, scene.intrinsics, scene.T_world_cam)
    detector = ClassicalDetector() if args.classical else Detector(args.weights)
    found = []
    for c in sorted({scene.class_names[i] for i in scene.class_ids}):
        found.extend(detector.detect(frame, c))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    draw_detections(frame, found).save(args.out)
    for det in found:
        print(f"{det.category}: score {det.score:.2f}, {det.mask.sum()} px, ICP inliers {det.icp_inlier_fraction:.2f}")
    print(f"wrote {args.out}")
    return 0
