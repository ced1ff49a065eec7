"""Kinematics, IK and collision on the project's robot, both role configurations (the same code paths
the planning stages use; the small test model covers the corner cases)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from regrasp.robot.collision import CollisionModel, never_colliding_pairs
from regrasp.robot.ik import solve_ik
from regrasp.robot.kinematics import ArmKinematics
from regrasp.robot.model import RobotModel


@pytest.fixture(scope="module", params=[False, True], ids=["default", "swapped"])
def robot(request) -> RobotModel:
    return RobotModel.default(swapped=request.param)


def _arms(robot: RobotModel) -> dict[str, ArmKinematics]:
    return {side: ArmKinematics.from_mujoco(robot.model, arm.joints, arm.ee_site, base_body=arm.base_body)
            for side, arm in robot.description.arms.items()}


def test_fk_and_ik_on_both_arms(robot):
    data = robot.make_data()
    for side, kin in _arms(robot).items():
        rng = np.random.default_rng(0)
        q = kin.random_configurations(200, rng)
        np.testing.assert_allclose(kin.lower, robot.joint_limits(side)[:, 0])
        robot.set_arm_qpos(data, side, q[0])
        mujoco.mj_kinematics(robot.model, data)
        np.testing.assert_allclose(kin.forward_world(q[:1])[0], robot.T_world_ee(data, side), atol=1e-9)
        result = solve_ik(kin, kin.forward(q), rng=rng)
        assert result.success.mean() >= 0.99
        assert np.all(kin.within_limits(result.q))


def test_collision_model_agrees_with_mujoco(robot):
    arms = _arms(robot)
    model = robot.model
    disabled = never_colliding_pairs(model, arms, np.random.default_rng(1), samples=300)
    cm = CollisionModel.from_mujoco(model, arms, disabled_pairs=disabled)
    rng = np.random.default_rng(2)
    q = {s: k.random_configurations(200, rng) for s, k in arms.items()}
    res = cm.check(q)
    data = mujoco.MjData(model)
    adr = {s: [model.joint(j).qposadr[0] for j in k.joint_names] for s, k in arms.items()}
    depth = np.zeros(200)
    for b in range(200):
        data.qpos[:] = model.qpos0
        for s in arms:
            data.qpos[adr[s]] = q[s][b]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        depth[b] = -data.contact.dist[: data.ncon].min() if data.ncon else -1.0
    mj = depth > 0
    assert np.mean(mj == res.colliding) >= 0.99
    assert not np.any(mj & ~res.colliding & (depth > 0.01))
