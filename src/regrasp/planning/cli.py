"""``regrasp plan show``: plan one protocol scene and picture the handover configuration."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add the ``plan`` group: ``show``."""
    group = sub.add_parser("plan", help="regrasp planning: handover pose search and pictures")
    group.set_defaults(group_parser=group)
    psub = group.add_subparsers(dest="plan_command", metavar="COMMAND")
    show = psub.add_parser("show", help="plan a protocol scene and render the handover and the initial grasp")
    show.add_argument("--category", default="spray_bottle", help="object category (default: spray_bottle)")
    show.add_argument("--seed", type=int, default=0, help="novel instance seed (default: 0)")
    show.add_argument("--yaw", type=float, default=0.0, help="the object's yaw on the table, degrees (default: 0)")
    show.add_argument("--scene-seed", type=int, default=0, help="seed of the placement and the search (default: 0)")
    show.add_argument("--grasps", choices=("sampler", "body"), default="sampler",
                      help="supportive grasps: the V-B sampler with views tilted toward the supportive shoulder, "
                           "or the planning stand-in (default: sampler)")
    show.add_argument("--out", required=True, metavar="FILE.png", help="where to write the picture")
    show.add_argument("--width", type=int, default=800, help="width of each panel in pixels (default: 800)")
    show.add_argument("--height", type=int, default=600, help="panel height in pixels (default: 600)")
    show.set_defaults(func=_show)


def _show(args: argparse.Namespace) -> int:
    import numpy as np
    from PIL import Image

    from regrasp.errors import PlanningError
    from regrasp.grasping.support import sample_support_grasps
    from regrasp.objects import get_category
    from regrasp.planning.feasibility import PlanningWorld, object_spheres
    from regrasp.planning.handover import plan_handover
    from regrasp.planning.picture import render_plan
    from regrasp.planning.scene import body_grasps, direct_functional_feasible, make_scene
    from regrasp.robot.mjcf_builder import TABLE_HEIGHT
    from regrasp.robot.model import RobotModel

    robot = RobotModel.default()
    world = PlanningWorld.for_robot(robot)
    inst = get_category(args.category).generate(args.seed)
    rng = np.random.default_rng(args.scene_seed)
    scene = make_scene(inst.mesh, inst.T_obj_functional, args.yaw, rng, name=inst.id)
    direct = direct_functional_feasible(scene, world, rng=rng)
    print(f"{inst.id} at yaw {args.yaw:g}: direct functional grasp "
          f"{'feasible' if direct.feasible else 'infeasible (' + direct.reason + ')'}")
    try:
        if args.grasps == "sampler":
            grasps = sample_support_grasps(inst.mesh, scene.T_world_obj, rng=rng, table_z=TABLE_HEIGHT,
                                           reference_world=world.support_shoulder).grasps
        else:
            grasps = body_grasps(scene, max_width=robot.arm("supportive").hand.max_opening)
        plan = plan_handover(world, scene.T_world_obj, grasps, inst.T_obj_functional, object_spheres(inst.mesh),
                             rng=rng)
    except PlanningError as exc:
        print(f"no plan: {exc}")
        return 1
    print(f"plan: grasp {plan.grasp_index} of {len(grasps)}, cost {plan.cost:.3f}, {plan.n_feasible} feasible of "
          f"{plan.n_candidates} candidates, {plan.timings['total']:.3f} s")
    img = render_plan(world, plan, inst.mesh, scene.T_world_obj, width=args.width, height=args.height)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(out)
    print(f"wrote {out} ({img.shape[1]}x{img.shape[0]})")
    return 0
