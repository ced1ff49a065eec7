"""Batched FK and Jacobians of ArmKinematics against MuJoCo's own kinematics and finite differences."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from regrasp.errors import KinematicsError, RobotDescriptionError, ShapeError, UnknownNameError
from regrasp.robot.kinematics import ArmKinematics

MODEL_PATH = Path(__file__).with_name("test_dual_arm.xml")
MODEL = mujoco.MjModel.from_xml_path(str(MODEL_PATH))


def _arm(side: str, base_body: str | None = None) -> ArmKinematics:
    return ArmKinematics.from_mujoco(MODEL, [f"{side}_j{i}" for i in range(1, 8)], f"{side}_tip",
                                     base_body=base_body)


def _mujoco_site(q: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World pose of the tip site and MuJoCo's (6, 7) site Jacobian for one arm configuration."""
    data = mujoco.MjData(MODEL)
    arm = _arm(side)
    adr = [MODEL.joint(name).qposadr[0] for name in arm.joint_names]
    data.qpos[adr] = q
    mujoco.mj_kinematics(MODEL, data)
    mujoco.mj_comPos(MODEL, data)
    site = MODEL.site(arm.tip_site).id
    T = np.eye(4)
    T[:3, :3] = data.site_xmat[site].reshape(3, 3)
    T[:3, 3] = data.site_xpos[site]
    jacp, jacr = np.zeros((3, MODEL.nv)), np.zeros((3, MODEL.nv))
    mujoco.mj_jacSite(MODEL, data, jacp, jacr, site)
    dadr = [MODEL.joint(name).dofadr[0] for name in arm.joint_names]
    return T, np.vstack([jacp, jacr])[:, dadr], data.xpos.copy()


@pytest.mark.parametrize("side", ["l", "r"])
def test_fk_matches_mujoco_on_random_configurations(side):
    arm = _arm(side)
    q = arm.random_configurations(25, np.random.default_rng(3))
    T = arm.forward_world(q)
    assert T.shape == (25, 4, 4)
    for b in range(len(q)):
        T_ref, _, _ = _mujoco_site(q[b], side)
        np.testing.assert_allclose(T[b], T_ref, atol=1e-9)


def test_base_body_frame_and_link_frames_match_mujoco():
    arm = _arm("l", base_body="torso")
    assert arm.link_names[0] == "l_shoulder" and arm.link_names[-1] == "l_hand"
    q = arm.random_configurations(10, np.random.default_rng(4))
    frames = arm.link_frames(q)
    T_tip = arm.forward(q)
    for b in range(len(q)):
        T_ref, _, xpos = _mujoco_site(q[b], "l")
        np.testing.assert_allclose(arm.T_world_base @ T_tip[b], T_ref, atol=1e-9)
        for k, name in enumerate(arm.link_names):
            np.testing.assert_allclose(arm.T_world_base[:3, :3] @ frames[b, k, :3, 3] + arm.T_world_base[:3, 3],
                                       xpos[MODEL.body(name).id], atol=1e-9)


def test_joint_ref_is_the_zero_of_the_motion():
    arm = _arm("l")
    assert arm.qpos0[2] == pytest.approx(0.3)  # l_j3 has ref=0.3 in the test model
    # At q = qpos0 the tip sits where the model's default pose puts it.
    data = mujoco.MjData(MODEL)
    mujoco.mj_kinematics(MODEL, data)
    site = MODEL.site("l_tip").id
    np.testing.assert_allclose(arm.forward_world(arm.qpos0[None])[0, :3, 3], data.site_xpos[site], atol=1e-12)


@pytest.mark.parametrize("side", ["l", "r"])
def test_jacobian_matches_mujoco_and_finite_differences(side):
    arm = _arm(side)
    q = arm.random_configurations(8, np.random.default_rng(5))
    J = arm.jacobian(q)
    assert J.shape == (8, 6, 7)
    R_wb = arm.T_world_base[:3, :3]
    eps = 1e-6
    for b in range(len(q)):
        _, J_ref, _ = _mujoco_site(q[b], side)
        np.testing.assert_allclose(np.vstack([R_wb @ J[b, :3], R_wb @ J[b, 3:]]), J_ref, atol=1e-9)
        # Central differences: linear part from positions, angular part from R(q+) R(q-)^T.
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = eps
            Tp, Tm = arm.forward(np.stack([q[b] + dq, q[b] - dq]))
            np.testing.assert_allclose((Tp[:3, 3] - Tm[:3, 3]) / (2 * eps), J[b, :3, i], atol=1e-7)
            dR = Tp[:3, :3] @ Tm[:3, :3].T
            omega = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / 2 / (2 * eps)
            np.testing.assert_allclose(omega, J[b, 3:, i], atol=1e-7)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7))
def test_fk_gives_rigid_transforms_and_batching_changes_nothing(fractions):
    arm = _arm("r")
    q = arm.lower + (np.asarray(fractions) + 1.0) / 2.0 * (arm.upper - arm.lower)
    batch = np.stack([q, arm.qpos0, q])
    T = arm.forward(batch)
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(T[:, 3], [[0, 0, 0, 1]] * 3)
    np.testing.assert_allclose(T[0], T[2], atol=0)
    np.testing.assert_allclose(arm.forward(q[None])[0], T[0], atol=1e-15)


def test_slide_joints_are_supported():
    xml = """<mujoco><worldbody><body name="a" pos="0.1 0 0">
      <joint name="s" type="slide" axis="0 0 1" range="-0.2 0.3"/><geom size="0.01"/>
      <body name="b" pos="0 0.2 0" euler="0.3 0 0"><joint name="h" axis="1 0 0" range="-1 1"/><geom size="0.01"/>
      <site name="tip" pos="0 0.1 0.05"/></body></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    arm = ArmKinematics.from_mujoco(model, ["s", "h"], "tip")
    assert list(arm.revolute) == [False, True]
    q = np.array([[0.25, -0.7], [-0.1, 0.4]])
    data = mujoco.MjData(model)
    J = arm.jacobian(q)
    for b in range(2):
        data.qpos[:] = q[b]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        np.testing.assert_allclose(arm.forward(q)[b, :3, 3], data.site_xpos[0], atol=1e-12)
        jacp, jacr = np.zeros((3, 2)), np.zeros((3, 2))
        mujoco.mj_jacSite(model, data, jacp, jacr, 0)
        np.testing.assert_allclose(J[b], np.vstack([jacp, jacr]), atol=1e-12)


def test_bad_names_and_chains_raise_typed_errors():
    joints = [f"l_j{i}" for i in range(1, 8)]
    with pytest.raises(UnknownNameError, match="l_tipx"):
        ArmKinematics.from_mujoco(MODEL, joints, "l_tipx")
    with pytest.raises(UnknownNameError):
        ArmKinematics.from_mujoco(MODEL, [*joints[:-1], "nope"], "l_tip")
    with pytest.raises(RobotDescriptionError, match="chain order"):
        ArmKinematics.from_mujoco(MODEL, list(reversed(joints)), "l_tip")
    with pytest.raises(RobotDescriptionError):  # the right arm's tip is not below the left arm's joints
        ArmKinematics.from_mujoco(MODEL, joints, "r_tip")
    with pytest.raises(RobotDescriptionError, match="ancestor"):
        ArmKinematics.from_mujoco(MODEL, joints, "l_tip", base_body="r_hand")


def test_bad_configurations_raise_typed_errors():
    arm = _arm("l")
    with pytest.raises(ShapeError):
        arm.forward(np.zeros(7))
    with pytest.raises(ShapeError):
        arm.jacobian(np.zeros((3, 6)))
    with pytest.raises(ValueError):
        arm.forward(np.full((1, 7), np.nan))
    assert list(arm.within_limits(np.stack([arm.lower, arm.upper + 0.1]))) == [True, False]
    with pytest.raises(KinematicsError):
        arm.require_within_limits(np.stack([arm.upper + 0.1]))


def test_public_api_of_kinematics_ik_collision_cost():
    import regrasp.robot.collision as collision
    import regrasp.robot.cost as cost
    import regrasp.robot.ik as ik
    import regrasp.robot.kinematics as kinematics

    expected = {
        kinematics: {"ArmKinematics", "ChainState", "SoaChain", "quat_wxyz_to_matrix"},
        ik: {"IkConfig", "IkResult", "solve_ik", "rotation_log", "pose_errors"},
        collision: {"DistanceField", "GeomSpheres", "CollisionResult", "CollisionModel", "spheres_from_mujoco_geoms",
                    "geom_signed_distance", "mujoco_may_collide", "never_colliding_pairs"},
        cost: {"joint_limit_proximity", "joint_limit_cost"},
    }
    for module, names in expected.items():
        assert names <= set(module.__all__), module.__name__
        for name in names:
            assert hasattr(module, name), f"{module.__name__}.{name}"
