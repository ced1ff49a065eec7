"""``regrasp shape ...``: build a category's shape space; picture a registration (the paper's Fig. 6)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from regrasp.config import add_config_arguments, config_from_namespace


def register(sub: Any) -> None:
    """Add the ``shape`` group."""
    from regrasp.shape.space import ShapeSpaceConfig

    group = sub.add_parser("shape", help="shape space: CPD deformation fields, latent registration (paper V-A)")
    group.set_defaults(group_parser=group)
    ssub = group.add_subparsers(dest="shape", metavar="COMMAND")

    b = ssub.add_parser(
        "build", help="build a category's shape space (CPD to every training instance, PCA)",
        description="Prepare the canonical mesh, register it to every training instance with CPD and span the "
                    "shape space by PCA. Without --out the space goes to the user cache (where registration "
                    "looks for it; $REGRASP_CACHE overrides ~/.cache/regrasp).",
    )
    b.add_argument("category", help="category name (spray_bottle, watering_can, mug)")
    b.add_argument("--out", type=Path, default=None, help="npz file to write (default: the cache)")
    add_config_arguments(b, ShapeSpaceConfig)
    b.set_defaults(func=_build)

    s = ssub.add_parser(
        "show", help="picture of a registration: canonical model and view before, deformed model after",
        description="Render a held-out instance lying on the table, seen once by the head camera (noisy depth), "
                    "register the shape space to it from a perturbed pose and draw the input (canonical mesh "
                    "blue, observed points red) beside the result (deformed mesh, warped functional grasp frame).",
    )
    s.add_argument("category", help="category name")
    s.add_argument("--seed", type=int, default=100, help="test seed of the held-out instance")
    s.add_argument("--space", type=Path, default=None, help="shape space npz (default: built-in, cached)")
    s.add_argument("--angle", type=float, default=20.0, help="largest rotation error of the coarse pose (deg)")
    s.add_argument("--shift", type=float, default=0.03, help="largest translation error of the coarse pose (m)")
    s.add_argument("--out", type=Path, required=True, help="PNG to write")
    s.set_defaults(func=_show)


def _build(args: argparse.Namespace) -> int:
    from regrasp.objects import get_category
    from regrasp.progress import track
    from regrasp.shape.space import ShapeSpace, ShapeSpaceConfig, training_instances

    config = config_from_namespace(ShapeSpaceConfig, args)
    t0 = time.perf_counter()
    if args.out is None:
        space = ShapeSpace.for_category(args.category, config=config, rebuild=True)
    else:
        category = get_category(args.category)
        count = len(training_instances(category, config.training_size))
        bar = iter(track(range(count), f"CPD to {count} instances"))
        next(bar, None)

        def step(done: int, total: int) -> None:
            next(bar, None)

        space = ShapeSpace.build(category, config=config, progress=step)
        for _ in bar:
            pass
        space.save(args.out)
    seconds = time.perf_counter() - t0
    explained = ", ".join(f"{100 * e:.2f}" for e in space.explained)
    print(f"{args.category}: {len(space.training_ids)} instances, {space.vertices.shape[0]} canonical vertices, "
          f"latent size {space.latent_size} (explained %: {explained}), built in {seconds:.1f} s")
    if args.out is not None:
        print(f"wrote {args.out}")
    return 0


def _points_mesh(points: Any, radius: float) -> Any:
    import numpy as np
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=0, radius=radius)
    n = points.shape[0]
    vertices = (ball.vertices[None] + points[:, None]).reshape(-1, 3)
    faces = (ball.faces[None] + len(ball.vertices) * np.arange(n)[:, None, None]).reshape(-1, 3)
    return trimesh.Trimesh(vertices, faces, process=False)


def _show(args: argparse.Namespace) -> int:
    import numpy as np
    from PIL import Image

    from regrasp.bench.shape import perturb, render_view
    from regrasp.geometry.camera import CameraIntrinsics
    from regrasp.objects import get_category
    from regrasp.shape.registration import register as fit_shape
    from regrasp.shape.space import ShapeSpace, model_mesh
    from regrasp.sim.render import MeshRenderer, RenderFrame, RenderMesh, look_at

    space = ShapeSpace.load(args.space) if args.space else ShapeSpace.for_category(args.category)
    instance = get_category(args.category).generate(args.seed)
    rng = np.random.default_rng(args.seed)
    view = render_view(model_mesh(instance), rng)
    T_init = perturb(view.T_world_obj, rng, args.angle, args.shift)
    fit = fit_shape(space, view.points_world, T_init, camera_position=view.T_world_cam[:3, 3])
    transfer = fit.transfer_functional()
    shown = view.points_world[rng.choice(view.points_world.shape[0], min(700, view.points_world.shape[0]),
                                         replace=False)]
    dots = RenderMesh(_points_mesh(shown, 0.0025), np.eye(4), (0.85, 0.15, 0.1, 1.0))
    blue = (0.25, 0.45, 0.85, 0.55)
    centre = view.points_world.mean(axis=0)
    eye = centre + 0.32 * (view.T_world_cam[:3, 3] - centre) / np.linalg.norm(view.T_world_cam[:3, 3] - centre)
    T_cam = look_at(eye, centre)
    intr = CameraIntrinsics.kinect_v2(0.4)
    panels = []
    before = [RenderMesh(space.canonical_mesh(), T_init, blue), dots]
    after = [RenderMesh(fit.mesh, fit.T_world_obj, blue), dots]
    for meshes, frames in ((before, [RenderFrame(T_init @ space.T_obj_functional, 0.07, 0.003)]),
                           (after, [RenderFrame(transfer.T_world_functional, 0.07, 0.003)])):
        with MeshRenderer(intr, meshes=meshes, frames=frames) as renderer:
            panels.append(renderer.render(T_cam, depth=False, segmentation=False).rgb)
    image = np.concatenate([panels[0], np.full((panels[0].shape[0], 8, 3), 255, np.uint8), panels[1]], axis=1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(args.out)
    truth = view.T_world_obj @ instance.T_obj_functional
    pos_mm = 1000 * float(np.linalg.norm(transfer.T_world_functional[:3, 3] - truth[:3, 3]))
    print(f"{instance.id}: {view.points_world.shape[0]} observed points, cost {fit.cost:.3f}, "
          f"converged {fit.converged}, scale {fit.scale:.3f}, functional grasp error {pos_mm:.1f} mm")
    print(f"wrote {args.out}")
    return 0
