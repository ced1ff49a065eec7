"""Pictures of a plan: the robot at the handover holding the object with both hands, and the initial scene.

The object is added to the robot's MJCF (``RobotModel.spec()``) as a static mesh body; both arms' joints
are set from the plan, the hands in the planning posture (:func:`regrasp.planning.feasibility.hand_posture`),
and MuJoCo renders offscreen (shadows off). A second model places the object at its initial pose on the
table with the supportive arm at its initial grasp.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from regrasp.planning.feasibility import PlanningWorld
from regrasp.planning.plan import HandoverPlan
from regrasp.typing import Pose

__all__ = ["render_plan"]

_OBJECT_RGBA = (0.95, 0.35, 0.25, 1.0)


def _quat_wxyz(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return [float(w), float(x), float(y), float(z)]


def _model_with_object(world: PlanningWorld, mesh: trimesh.Trimesh, T_world_obj: Pose) -> Any:
    import mujoco

    spec = world.robot.spec()
    spec.add_mesh(name="plan_object", uservert=mesh.vertices.astype(np.float32).ravel().tolist(),
                  userface=mesh.faces.astype(np.int32).ravel().tolist())
    body = spec.worldbody.add_body(name="plan_object", pos=T_world_obj[:3, 3].tolist(),
                                   quat=_quat_wxyz(T_world_obj[:3, :3]))
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="plan_object", rgba=list(_OBJECT_RGBA),
                  contype=0, conaffinity=0)
    return spec.compile()


def _render(model: Any, qpos: np.ndarray, lookat: np.ndarray, *, width: int, height: int, azimuth: float,
            elevation: float, distance: float) -> np.ndarray:
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[: len(qpos)] = qpos
    mujoco.mj_forward(model, data)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.azimuth, cam.elevation, cam.distance = azimuth, elevation, distance
    w = min(width, int(model.vis.global_.offwidth))
    h = min(height, int(model.vis.global_.offheight))
    with mujoco.Renderer(model, h, w) as renderer:
        renderer.update_scene(data, cam)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        img = renderer.render()
    return np.asarray(img, dtype=np.uint8)


def render_plan(world: PlanningWorld, plan: HandoverPlan, mesh: trimesh.Trimesh, T_world_obj_initial: Pose, *,
                width: int = 800, height: int = 600, azimuth: float = 200.0, elevation: float = -20.0) -> np.ndarray:
    """Return (H, 2W, 3) uint8: left the handover configuration, right the initial scene with the supportive grasp.

    Args:
        world: the planning world the plan came from.
        plan: the handover plan.
        mesh: the object's mesh (object frame).
        T_world_obj_initial: (4, 4) the object's initial pose on the table.
        width, height: size of each panel (clipped to the model's offscreen buffer).
        azimuth, elevation: the free camera's direction (degrees, MuJoCo's convention).
    """
    robot = world.robot
    sup = robot.arm_index(plan.support_side)
    fun = robot.arm_index(plan.functional_side)
    q = world.hand_qpos.copy()
    q[sup.qpos_adr] = plan.q_support
    q[fun.qpos_adr] = plan.q_functional
    centre = 0.5 * (plan.T_world_support[:3, 3] + plan.T_world_functional[:3, 3])
    left = _render(_model_with_object(world, mesh, plan.T_world_obj), q, centre, width=width, height=height,
                   azimuth=azimuth, elevation=elevation, distance=0.9)
    q0 = world.hand_qpos.copy()
    q0[sup.qpos_adr] = plan.q_support_initial_grasp
    right = _render(_model_with_object(world, mesh, T_world_obj_initial), q0, T_world_obj_initial[:3, 3],
                    width=width, height=height, azimuth=azimuth, elevation=-50.0, distance=1.1)
    h = min(left.shape[0], right.shape[0])
    return np.concatenate([left[:h], right[:h]], axis=1)
