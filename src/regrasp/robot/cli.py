"""``regrasp robot show`` renders the robot with both hands in view; ``regrasp robot info`` lists it."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from regrasp.errors import ConfigError

#: Arm joint angles of the picture's pose per hand type: forearms up, hands beside the head, the
#: five-finger hand's palm and the gripper's three fingers facing the viewer. Mirror-symmetric joint
#: conventions make the same angles right for either side. Other hand types use the arm's home pose.
SHOW_POSES: dict[str, tuple[float, ...]] = {
    "five_finger_hand": (0.9, 0.35, -0.25, 2.1, 0.57, 0.0, 0.0),
    "three_finger_gripper": (0.9, 0.35, -0.25, 2.1, -1.0, 0.0, 0.0),
}


def register(sub: Any) -> None:
    """Add the ``robot`` group: ``show`` and ``info``."""
    group = sub.add_parser("robot", help="the robot model: picture and joint/frame listing")
    group.set_defaults(group_parser=group)
    rsub = group.add_subparsers(dest="robot_command", metavar="COMMAND")

    show = rsub.add_parser("show", help="render the robot (offscreen) with both hands visible")
    show.add_argument("--out", required=True, metavar="FILE.png", help="where to write the picture")
    _robot_arguments(show)
    show.add_argument("--width", type=int, default=1280, help="image width in pixels (default: 1280)")
    show.add_argument("--height", type=int, default=960, help="image height in pixels (default: 960)")
    show.add_argument("--hands", choices=("open", "preshape", "close"), default="open",
                      help="hand command before the picture (default: open)")
    show.add_argument("--frames", action="store_true", help="draw the sites' frames (grasp, flange, camera)")
    show.add_argument("--home", action="store_true", help="arms at their home pose instead of the show pose")
    show.set_defaults(func=_show)

    info = rsub.add_parser("info", help="print joints, limits, hands and frames")
    _robot_arguments(info)
    info.set_defaults(func=_info)


def _robot_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--swapped", action="store_true", help="the configuration with the arm roles swapped")
    p.add_argument("--description", metavar="FILE.json", default=None,
                   help="a robot description file instead of the project's robot")


def _load(args: argparse.Namespace) -> Any:
    from regrasp.robot.model import RobotModel

    if args.description is not None:
        return RobotModel.load(args.description)
    return RobotModel.default(swapped=args.swapped)


def overview_scene(robot: Any, *, hands: str = "open", home: bool = False) -> tuple[Any, Any]:
    """Return ``(data, camera)``: the robot posed for its picture and a free camera framing it.

    The arms go to their show pose (or home), the hands get command ``hands`` and the physics runs
    0.6 s so that the fingers reach it; the camera looks from straight in front at the hands and head.
    """
    import mujoco

    from regrasp.robot.hands import Hand

    m = robot.model
    d = robot.make_data()
    for side in robot.arm_names:
        arm = robot.arm(side)
        pose = arm.home if home else SHOW_POSES.get(arm.hand.type, arm.home)
        limits = robot.joint_limits(side)
        robot.set_arm_qpos(d, side, np.clip(pose, limits[:, 0], limits[:, 1]))
        Hand(robot, side).apply(d, hands)
    for _ in range(int(round(0.6 / m.opt.timestep))):
        mujoco.mj_step(m, d)
    points = np.array([robot.T_world_grasp(d, s)[:3, 3] for s in robot.arm_names] + [robot.T_world_camera(d)[:3, 3]])
    centre = points.mean(axis=0)
    spread = float(np.max(np.linalg.norm(points - centre, axis=1)))
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = centre - [0.0, 0.0, 0.12]
    cam.distance = max(1.5, 4.5 * spread)
    cam.azimuth = 180.0  # straight in front of the robot (the two configurations are mirror images)
    cam.elevation = -20.0
    return d, cam


def render_overview(
    robot: Any, *, width: int = 1280, height: int = 960, hands: str = "open", frames: bool = False,
    home: bool = False, segmentation: bool = False,
) -> np.ndarray:
    """Return the robot's picture: (H, W, 3) uint8 RGB, or (H, W) int32 geom ids with ``segmentation``."""
    import mujoco

    if width < 16 or height < 16 or width > 4096 or height > 4096:
        raise ConfigError("picture size", expected="16 to 4096 pixels a side", got=f"{width}x{height}")
    m = robot.model
    d, cam = overview_scene(robot, hands=hands, home=home)
    opt = mujoco.MjvOption()
    if frames:
        opt.frame = mujoco.mjtFrame.mjFRAME_SITE
        opt.sitegroup[4] = 1
    # The offscreen buffer size is fixed by the model; render at most that, then fit the request.
    w = min(width, int(m.vis.global_.offwidth))
    h = min(height, int(m.vis.global_.offheight))
    with mujoco.Renderer(m, h, w) as renderer:
        if segmentation:
            renderer.enable_segmentation_rendering()
        renderer.update_scene(d, cam, scene_option=opt)
        img = renderer.render()
    if segmentation:
        # Channel 0 is the object id, channel 1 its type; keep geoms only.
        return np.where(img[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), img[..., 0], -1).astype(np.int32)
    if (w, h) != (width, height):
        from PIL import Image

        img = np.asarray(Image.fromarray(img).resize((width, height), Image.Resampling.LANCZOS))
    return np.asarray(img, dtype=np.uint8)


def _show(args: argparse.Namespace) -> int:
    from PIL import Image

    robot = _load(args)
    img = render_overview(robot, width=args.width, height=args.height, hands=args.hands, frames=args.frames,
                          home=args.home)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(out)
    print(f"wrote {out} ({img.shape[1]}x{img.shape[0]}, {robot.description.name})")
    return 0


def _fmt_pose(T: np.ndarray) -> str:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(T[:3, :3]).as_quat()  # scalar-last, the project's public convention
    p = ", ".join(f"{v:+.3f}" for v in T[:3, 3])
    return f"p=({p}) q_xyzw=({', '.join(f'{v:+.3f}' for v in q)})"


def _info(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from regrasp.robot.hands import Hand

    robot = _load(args)
    desc = robot.description
    console = Console()
    console.print(f"[bold]{desc.name}[/bold]  MJCF {desc.mjcf_path}")
    console.print(f"supportive arm: {desc.supportive_arm}   functional arm: {desc.functional_arm}   "
                  f"timestep {robot.model.opt.timestep * 1e3:.1f} ms, cone "
                  f"{'elliptic' if robot.model.opt.cone == 1 else 'pyramidal'}, impratio {robot.model.opt.impratio:g}, "
                  f"noslip iterations {robot.model.opt.noslip_iterations}")
    d = robot.make_data()
    for side in robot.arm_names:
        arm = robot.arm(side)
        table = Table(title=f"{side} arm ({arm.role}, {arm.hand.type})")
        for col in ("#", "joint", "lower [deg]", "upper [deg]", "home [deg]", "actuator"):
            table.add_column(col, justify="right" if "deg" in col or col == "#" else "left")
        limits = robot.joint_limits(side)
        for i, (joint, act) in enumerate(zip(arm.joints, arm.actuators)):
            table.add_row(str(i + 1), joint, f"{np.degrees(limits[i, 0]):.1f}", f"{np.degrees(limits[i, 1]):.1f}",
                          f"{np.degrees(arm.home[i]):.1f}", act)
        console.print(table)
        hand = Hand(robot, side)
        hands = Table(title=f"{side} hand actuators")
        for col in ("actuator", "range", "open", "preshape", "close"):
            hands.add_column(col)
        for name in arm.hand.actuators:
            lo, hi = robot.model.actuator(name).ctrlrange
            marks = " (index)" if name == arm.hand.index_actuator else ""
            hands.add_row(name + marks, f"[{lo:.2f}, {hi:.2f}]",
                          *(f"{hand.command(c).get(name, float('nan')):.2f}" for c in ("open", "preshape", "close")))
        console.print(hands)
        T_ee = robot.T_world_ee(d, side)
        console.print(f"  base body {arm.base_body}; flange {arm.ee_site} at home {_fmt_pose(T_ee)}")
        console.print(f"  grasp {arm.grasp_site}: T_ee_grasp {_fmt_pose(robot.T_ee_grasp(side))}; "
                      f"pregrasp offset {arm.pregrasp_offset:.3f} m; max opening {arm.hand.max_opening:.3f} m")
        console.print(f"  fingertips {', '.join(arm.hand.fingertip_sites)}; "
                      f"{len(arm.collision_spheres)} collision spheres")
    K = robot.camera_intrinsics()
    console.print(f"camera {desc.camera.name}: {K.width}x{K.height} fx={K.fx:.2f} fy={K.fy:.2f} cx={K.cx:.2f} "
                  f"cy={K.cy:.2f} (fov {np.degrees(2 * np.arctan(K.width / 2 / K.fx)):.1f} x {K.fovy_deg:.1f} deg); "
                  f"optical frame (OpenCV) {_fmt_pose(robot.T_world_camera(d))}")
    console.print(f"table {desc.table_geom} top at z={desc.table_height:.3f} m; "
                  f"{len(desc.static_collision_spheres)} static spheres; excluded pairs {len(desc.collision_exclude)}")
    return 0
