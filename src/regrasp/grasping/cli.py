"""``regrasp grasp show``: sample the supportive grasps of a generated instance lying on the table and draw Fig. 7."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, cast

__all__ = ["register", "lying_pose"]

_EPILOG = """\
The instance lies on its side on the table (its +z axis horizontal, turned by --yaw about the world's
vertical), centred at --at. Left: the mesh with the selected grasp frames (x red = closing, y green,
z blue = approach, straight down) and the virtual camera's frame; right: the rendered virtual depth
image with every candidate scored on the mesh (yellow: positive quality; other colours: rejected by
the table, palm, finger-sweep, pad-contact or force-closure checks) and the selected grasps in red.
"""


def register(sub: Any) -> None:
    """Add the ``grasp`` group and its sub-commands."""
    from regrasp.config import add_config_arguments
    from regrasp.grasping.support import SupportSamplerConfig

    group = sub.add_parser("grasp", help="supportive grasp sampling (paper V-B) and its picture",
                           description="Supportive grasp sampling on a virtual top-down depth image (paper V-B).")
    group.set_defaults(group_parser=group)
    gsub = group.add_subparsers(dest="grasp_command", metavar="COMMAND")
    show = gsub.add_parser("show", help="sample the supportive grasps of an instance and draw them (Fig. 7)",
                           epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    show.add_argument("--category", required=True, help="spray_bottle, watering_can or mug")
    show.add_argument("--seed", type=int, default=0, help="test instance seed (default: 0)")
    show.add_argument("--yaw", type=float, default=0.0, help="yaw of the lying object in degrees (default: 0)")
    show.add_argument("--at", type=float, nargs=3, default=(0.5, 0.1, 0.75), metavar=("X", "Y", "TABLE_Z"),
                      help="where the object lies: x, y and the table height (default: 0.5 0.1 0.75)")
    show.add_argument("--rng-seed", type=int, default=0, help="seed of the sampler's randomness (default: 0)")
    show.add_argument("--out", type=Path, required=True, metavar="FILE.png", help="where to write the picture")
    show.add_argument("--size", type=int, default=480, help="picture height in pixels (default: 480)")
    add_config_arguments(show, SupportSamplerConfig)
    show.set_defaults(func=_show)


def lying_pose(mesh: Any, yaw_deg: float, at: tuple[float, float, float]) -> Any:
    """Return T_world_obj of ``mesh`` lying on its side (object +z horizontal), yawed, resting at ``at``."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix() @ Rotation.from_euler(
        "x", 90.0, degrees=True).as_matrix()
    v = np.asarray(mesh.vertices) @ T[:3, :3].T
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    T[:3, 3] = [at[0] - centre[0], at[1] - centre[1], at[2] - v[:, 2].min()]
    return T


def _show(args: argparse.Namespace) -> int:
    import numpy as np
    import trimesh

    from regrasp.config import config_from_namespace
    from regrasp.errors import NoSupportGraspError
    from regrasp.grasping.figure import draw_support_grasps
    from regrasp.grasping.support import SupportSamplerConfig, sample_support_grasps
    from regrasp.objects import generate_instance

    cfg = config_from_namespace(SupportSamplerConfig, args)
    instance = generate_instance(args.category, args.seed)
    # The spray bottle's trigger is a separate closed part; the hand may touch it too.
    mesh = cast(trimesh.Trimesh, trimesh.util.concatenate(instance.meshes()))
    T = lying_pose(mesh, args.yaw, tuple(args.at))
    try:
        result = sample_support_grasps(mesh, T, rng=np.random.default_rng(args.rng_seed), table_z=args.at[2],
                                       config=cfg)
        status = 0
    except NoSupportGraspError as exc:
        print(f"regrasp: {exc}")
        result = exc.result  # type: ignore[attr-defined]
        status = 2
    image = draw_support_grasps(result, mesh, T, size=args.size)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    image.save(args.out)
    print(f"{instance.id}: {len(result.grasps)} grasps ({len(result.grasps) // 2} doubled), "
          f"sampling {result.timings['total'] * 1000:.0f} ms")
    print("  " + ", ".join(f"{k} {v}" for k, v in result.counts.items()))
    for rank, g in enumerate(result.grasps[::2][:10]):
        print(f"  #{rank}: quality {g.quality:.3f}, width {g.width * 1000:.1f} mm, "
              f"robust margin {g.info['robust_margin']:.2f}, torque factor {g.info['torque_factor']:.2f}")
    print(f"wrote {args.out}")
    return status
