"""``regrasp bench sim``: the simulated world's cost and physics — decomposition, build, real-time factor, holds.

Per category (one novel instance each): the CoACD decomposition (time, parts), the world's build time
once the decomposition is cached, where the protocol's lying placement comes to rest (it may roll),
the real-time factor of the physics with the object at rest, and the head camera's and an overview
picture's render times. Then a scripted supportive grasp (an upright object, the gripper from the side
via the planning world's IK, close, lift 12 cm, hold 1 s) per timestep: how far the object slips and
turns in the hand, and the real-time factor of that motion-and-contact phase. Timings share the
machine with whatever else runs on it; read them as upper bounds.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from regrasp.config import option

DESCRIPTION = "simulated world: CoACD decomposition, build, resting pose, real-time factor, grasp slip per timestep"


@dataclass(frozen=True)
class Config:
    """Options of the simulation benchmark."""

    categories: str = option("spray_bottle,watering_can,mug", "Comma-separated categories.")
    grasp_categories: str = option("spray_bottle,mug", "Categories of the scripted grasp (upright, from the side).")
    timesteps: str = option("0.002,0.004", "Comma-separated physics timesteps of the scripted grasp.")
    seed: int = option(0, "Test seed of the instances.")
    settle_seconds: float = option(2.0, "Simulated seconds timed at rest.")


def _angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R1.T @ R2) - 1.0) / 2.0, -1.0, 1.0))))


def _world_stats(robot: Any, instance: Any, cfg: Config) -> dict[str, Any]:
    from regrasp.planning.scene import make_scene
    from regrasp.sim import objects
    from regrasp.sim.placement import resting_pose
    from regrasp.sim.world import SimWorld

    objects._MEMORY_CACHE.clear()
    t = time.perf_counter()
    parts = objects.convex_parts(instance.mesh)
    decomposition_s = time.perf_counter() - t
    scene = make_scene(instance.mesh, instance.T_obj_functional, 0.0, np.random.default_rng(cfg.seed))
    t = time.perf_counter()
    world = SimWorld.build(robot, instance, scene.T_world_obj)
    build_s = time.perf_counter() - t
    world.close()
    rest = resting_pose(robot, instance, scene.T_world_obj)
    with SimWorld.build(robot, instance, rest.T_world_obj) as world:
        t = time.perf_counter()
        world.settle(cfg.settle_seconds)
        settle_wall = time.perf_counter() - t
        world.render_head(np.random.default_rng(0))  # warm-up: the GL context
        t = time.perf_counter()
        for _ in range(3):
            world.render_head(np.random.default_rng(0))
        head_s = (time.perf_counter() - t) / 3
        world.render_view()
        t = time.perf_counter()
        for _ in range(3):
            world.render_view()
        view_s = (time.perf_counter() - t) / 3
        mass = world.object_mass
    return {
        "faces": int(len(instance.mesh.faces)),
        "volume_l": float(instance.mesh.volume * 1e3),
        "mass_kg": mass,
        "convex_parts": len(parts),
        "decomposition_s": decomposition_s,
        "build_s_cached": build_s,
        "protocol_rest": {"stable": rest.stable, "moved_mm": rest.moved * 1e3, "turned_deg": rest.turned_deg,
                          "seconds": rest.seconds},
        "real_time_factor_at_rest": cfg.settle_seconds / settle_wall,
        "render_head_s": head_s,
        "render_view_640x480_s": view_s,
    }


def _scripted_grasp(robot: Any, instance: Any, timestep: float) -> dict[str, Any]:
    """Upright object, gripper from the side across the body at half height, close, lift, hold."""
    from regrasp.planning.feasibility import PlanningWorld
    from regrasp.robot.mjcf_builder import TABLE_HEIGHT
    from regrasp.sim.world import SimConfig, SimWorld

    # Mugs with the handle away from the robot, so the gripper meets the body.
    yaw = np.pi if instance.category == "mug" else 0.0
    T_obj = np.eye(4)
    T_obj[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    T_obj[:3, 3] = (0.46, 0.13, TABLE_HEIGHT)
    world = SimWorld.build(robot, instance, T_obj, config=SimConfig(timestep=timestep))
    pw = PlanningWorld.for_robot(world.robot)
    rng = np.random.default_rng(0)
    height = float(instance.mesh.bounds[1, 2])
    T_grasp = np.eye(4)
    T_grasp[:3, :3] = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]])
    T_grasp[:3, 3] = T_obj[:3, 3] + [0.0, 0.0, min(0.09, 0.45 * height)]
    T_pre, T_lift = T_grasp.copy(), T_grasp.copy()
    T_pre[:3, 3] -= 0.10 * T_grasp[:3, 2]
    T_lift[2, 3] += 0.12
    q_pre = pw.solve("left", T_pre[None], rng=rng).q[0]
    q_grasp = pw.solve("left", T_grasp[None], rng=rng, seeds=q_pre[None]).q[0]
    q_lift = pw.solve("left", T_lift[None], rng=rng, seeds=q_grasp[None]).q[0]
    world.set_arm_q("left", q_pre)
    t_wall = time.perf_counter()
    t_sim = world.time
    world.settle(0.2)
    width = float(2.0 * np.abs(instance.mesh.vertices[:, 1]).max())
    world.hand_width("left", min(width, 0.14))
    world.move({"left": np.stack([world.arm_q("left"), q_grasp])}, max_joint_speed=0.5)
    world.hand("left", "close", seconds=1.0)
    T0 = np.linalg.inv(world.robot.T_world_grasp(world.data, "left")) @ world.T_world_obj_true()
    z0 = world.T_world_obj_true()[2, 3]
    world.move({"left": np.stack([world.arm_q("left"), q_lift])}, max_joint_speed=0.5)
    world.step(1.0)
    T1 = np.linalg.inv(world.robot.T_world_grasp(world.data, "left")) @ world.T_world_obj_true()
    wall = time.perf_counter() - t_wall
    out = {
        "timestep": timestep,
        "slip_mm": float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) * 1e3),
        "turn_deg": _angle_deg(T0[:3, :3], T1[:3, :3]),
        "lift_m": float(world.T_world_obj_true()[2, 3] - z0),
        "held": bool(world.touching("left") and not world.on_table()),
        "sim_s": world.time - t_sim,
        "wall_s": wall,
        "real_time_factor": (world.time - t_sim) / wall,
    }
    world.close()
    return out


def run(config: Config) -> dict[str, Any]:
    """Run the benchmark; return the results as a JSON-ready dict."""
    from regrasp.bench.common import machine_info
    from regrasp.objects import generate_instance
    from regrasp.robot.model import RobotModel

    robot = RobotModel.default()
    worlds = {}
    for category in [c for c in config.categories.split(",") if c]:
        worlds[category] = _world_stats(robot, generate_instance(category, config.seed), config)
    grasps: dict[str, list[dict[str, Any]]] = {}
    for category in [c for c in config.grasp_categories.split(",") if c]:
        instance = generate_instance(category, config.seed)
        grasps[category] = [_scripted_grasp(robot, instance, float(dt)) for dt in config.timesteps.split(",")]
    return {"config": asdict(config), "machine": machine_info(),
            "worlds": worlds, "scripted_grasp": grasps}
