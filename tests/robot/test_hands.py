"""Hands in simulation: a closing hand lifts a free cylinder off the table and holds it; commands.

The grasp test is the measurement behind the model's contact settings (elliptic cones, impratio 10,
noslip iterations): with MuJoCo's defaults (pyramidal cones, impratio 1, no noslip) the same grasp
lets the object slide and turn in the hand markedly more.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import mujoco
import numpy as np
import pytest

from regrasp.errors import ConfigError, KinematicsError, UnknownNameError
from regrasp.robot import Hand, RobotModel

TABLE_Z = 0.75
#: Cylinder axis position on the table (x, |y|) and grasp height above the table.
CYLINDER_XY = (0.48, 0.20)
GRASP_HEIGHT = 0.11
CYLINDER_HEIGHT = 0.16
LIFT = 0.10
#: Posture the test's small IK prefers in its null space (elbow out, away from the torso).
POSTURE = np.array([0.5, 0.45, 0.0, 1.3, 0.0, 0.0, 0.0])


def _reach(robot: RobotModel, data: mujoco.MjData, arm: str, T_target: np.ndarray) -> np.ndarray:
    """Damped least-squares IK of the grasp site (test helper; the project's IK lives in robot.ik)."""
    m, idx = robot.model, robot.arm_index(arm)
    q = robot.arm_qpos(data, arm)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(400):
        data.qpos[idx.qpos_adr] = q
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)
        T = robot.site_pose(data, idx.grasp_site_id)
        rot_err = 0.5 * sum(np.cross(T[:3, i], T_target[:3, i]) for i in range(3))
        err = np.concatenate([T_target[:3, 3] - T[:3, 3], rot_err])
        mujoco.mj_jacSite(m, data, jp, jr, idx.grasp_site_id)
        J = np.vstack([jp, jr])[:, idx.dof_adr]
        J_pinv = J.T @ np.linalg.inv(J @ J.T + 1e-4 * np.eye(6))
        step = J_pinv @ err + 0.2 * (np.eye(7) - J_pinv @ J) @ (POSTURE - q)  # null space: preferred posture
        q = np.clip(q + step, idx.limits[:, 0], idx.limits[:, 1])
    assert np.linalg.norm(err[:3]) < 1e-3 and np.linalg.norm(err[3:]) < 1e-2, "test target out of reach"
    return q


class Hold(NamedTuple):
    slip_mm: float  # largest motion of the object point at the grasp origin, in the grasp frame
    turn_deg: float  # largest rotation of the object relative to the grasp frame
    lift_m: float  # how far the object rose
    contacts: int  # hand-object contacts when closed


def _grasp_target(robot: RobotModel, arm: str) -> np.ndarray:
    """Grasp pose around the upright cylinder: approach horizontal, cylinder axis along grasp y."""
    s = 1.0 if robot.arm(arm).side == "left" else -1.0
    if robot.arm(arm).hand.type == "three_finger_gripper":
        R = np.column_stack([[0, -s, 0], [0, 0, -s], [1, 0, 0]])  # fingers forward, closing sideways
    else:
        R = np.column_stack([[1, 0, 0], [0, 0, s], [0, -s, 0]])  # palm toward the midline, fingers forward
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [CYLINDER_XY[0], s * CYLINDER_XY[1], TABLE_Z + GRASP_HEIGHT]
    return T


@functools.cache
def lift_and_hold(swapped: bool, arm: str, *, defaults: bool = False, mass: float = 0.5) -> Hold:
    """Close the hand on a free cylinder standing on the table, lift it 10 cm in 1 s, hold 2 s."""
    base = RobotModel.default(swapped=swapped)
    hand_desc = base.arm(arm).hand
    radius = 0.03 if hand_desc.type == "three_finger_gripper" else 0.02
    T_grasp = _grasp_target(base, arm)
    spec = base.spec()
    if defaults:
        spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        spec.option.impratio = 1.0
        spec.option.noslip_iterations = 0
    axis = T_grasp[:3, 3].copy()
    axis[2] = TABLE_Z + CYLINDER_HEIGHT / 2 + 1e-3
    body = spec.worldbody.add_body(name="cylinder", pos=axis.tolist())
    body.add_freejoint()
    geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[radius, CYLINDER_HEIGHT / 2, 0])
    geom.mass = mass
    geom.condim = 4
    robot = RobotModel(base.description, model=spec.compile())
    m, d = robot.model, robot.make_data()
    q_grasp = _reach(robot, d, arm, T_grasp)
    T_lift = T_grasp.copy()
    T_lift[2, 3] += LIFT
    q_lift = _reach(robot, d, arm, T_lift)
    mujoco.mj_resetData(m, d)
    for a in robot.arm_names:
        robot.set_arm_qpos(d, a, robot.arm(a).home)
        Hand(robot, a).open(d)
    robot.set_arm_qpos(d, arm, q_grasp)
    mujoco.mj_forward(m, d)
    cyl = m.body("cylinder").id
    hand = Hand(robot, arm)

    def T_grasp_obj() -> np.ndarray:
        T_wg = hand.T_world_grasp(d)
        T_wo = np.eye(4)
        T_wo[:3, :3] = d.xmat[cyl].reshape(3, 3)
        T_wo[:3, 3] = d.xpos[cyl]
        return np.linalg.inv(T_wg) @ T_wo

    def step(seconds: float) -> None:
        for _ in range(int(round(seconds / m.opt.timestep))):
            mujoco.mj_step(m, d)

    step(0.3)
    hand.close(d)
    step(0.8)
    T0 = T_grasp_obj()
    z0 = float(d.xpos[cyl][2])
    contacts = sum(
        1 for c in d.contact[: d.ncon] if cyl in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2])
        and "table" not in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, c.geom1) or "")
        and "table" not in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, c.geom2) or "")
    )
    p_obj = np.linalg.inv(T0)[:3, 3]  # the grasp origin, in object coordinates
    slip = turn = 0.0
    n = int(round(1.0 / m.opt.timestep))
    for i in range(n + int(round(2.0 / m.opt.timestep))):
        u = min(1.0, (i + 1) / n)
        robot.set_arm_ctrl(d, arm, q_grasp + (q_lift - q_grasp) * (0.5 - 0.5 * np.cos(np.pi * u)))
        mujoco.mj_step(m, d)
        T = T_grasp_obj()
        slip = max(slip, float(np.linalg.norm(T[:3, :3] @ p_obj + T[:3, 3])))
        cos = (np.trace(T0[:3, :3].T @ T[:3, :3]) - 1.0) / 2.0
        turn = max(turn, float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))
    assert np.all(np.isfinite(d.qpos))
    return Hold(slip * 1e3, turn, float(d.xpos[cyl][2]) - z0, contacts)


CASES = [(False, "supportive"), (False, "functional"), (True, "supportive"), (True, "functional")]


@pytest.mark.slow
@pytest.mark.parametrize(("swapped", "arm"), CASES)
def test_hand_lifts_cylinder_and_holds_it_two_seconds(swapped: bool, arm: str) -> None:
    result = lift_and_hold(swapped, arm)
    assert result.contacts >= 3, result
    assert result.lift_m > 0.085, result  # it came up with the hand (10 cm minus the servo sag)
    assert result.slip_mm < 5.0, result
    assert result.turn_deg < 5.0, result


@pytest.mark.slow
@pytest.mark.parametrize("arm", ["supportive", "functional"])
def test_mujoco_default_contact_settings_let_the_object_slip_more(arm: str) -> None:
    ours = lift_and_hold(False, arm)
    defaults = lift_and_hold(False, arm, defaults=True)
    assert defaults.slip_mm > 2.0 * ours.slip_mm + 1.0, (defaults, ours)


def _free_hand(arm: str, *, swapped: bool = False) -> tuple[RobotModel, mujoco.MjData, Hand]:
    robot = RobotModel.default(swapped=swapped)
    return robot, robot.make_data(), Hand(robot, arm)


def _joint_values(robot: RobotModel, data: mujoco.MjData, names: list[str]) -> np.ndarray:
    return np.array([data.joint(n).qpos[0] for n in names])


@pytest.mark.parametrize("swapped", [False, True])
def test_set_index_moves_the_index_finger_alone(swapped: bool) -> None:
    robot, d, hand = _free_hand("functional", swapped=swapped)
    p = hand.side + "_"
    index = [p + f"index_{k}" for k in (1, 2, 3)]
    others = [p + f"{f}_{k}" for f in ("middle", "ring", "little") for k in (1, 2, 3)] + [p + "thumb_1", p + "thumb_2"]
    tip0 = hand.fingertip_positions(d)
    others0 = _joint_values(robot, d, others)
    lo, hi = hand.index_range()
    hand.set_index(d, 0.6 * hi)
    for _ in range(300):
        mujoco.mj_step(robot.model, d)
    assert _joint_values(robot, d, index).sum() > 0.4 * hi
    assert np.max(np.abs(_joint_values(robot, d, others) - others0)) < 0.02
    moved = np.linalg.norm(hand.fingertip_positions(d) - tip0, axis=1)
    tip_names = list(hand.description.fingertip_sites)
    assert moved[tip_names.index(p + "index_tip")] > 0.03
    assert np.delete(moved, tip_names.index(p + "index_tip")).max() < 0.003
    with pytest.raises(ConfigError):
        hand.set_index(d, hi + 1.0)


def test_gripper_has_no_separate_index_finger() -> None:
    _, d, hand = _free_hand("supportive")
    assert not hand.has_index
    with pytest.raises(KinematicsError):
        hand.set_index(d, 0.5)


@pytest.mark.parametrize("arm", ["supportive", "functional"])
def test_close_brings_the_fingertips_to_the_grasp_centre(arm: str) -> None:
    robot, d, hand = _free_hand(arm)
    centre = hand.T_world_grasp(d)[:3, 3]
    spread_open = np.linalg.norm(hand.fingertip_positions(d) - centre, axis=1)
    hand.close(d)
    for _ in range(500):
        mujoco.mj_step(robot.model, d)
    spread_closed = np.linalg.norm(hand.fingertip_positions(d) - centre, axis=1)
    assert np.all(spread_closed < spread_open - 0.005)
    assert spread_closed.mean() < spread_open.mean() - 0.02
    n_tips = 3 if hand.type == "three_finger_gripper" else 5
    assert hand.fingertip_positions(d).shape == (n_tips, 3)


def test_gripper_pinch_and_wide_modes_turn_the_scissor_joint() -> None:
    robot, d, hand = _free_hand("supportive")
    p = hand.side + "_"
    for mode, sign in (("pinch", 1.0), ("wide", -1.0)):
        hand.set_mode(d, mode)
        for _ in range(300):
            mujoco.mj_step(robot.model, d)
        qa, qb = d.joint(p + "finger_a_scissor").qpos[0], d.joint(p + "finger_b_scissor").qpos[0]
        assert sign * qa > 0.15 and abs(qa + qb) < 0.01  # B mirrors A
    with pytest.raises(UnknownNameError):
        hand.set_mode(d, "sideways")


def test_commands_come_from_the_description() -> None:
    robot, d, hand = _free_hand("functional")
    ids, targets = hand.ctrl_targets("close")
    hand.close(d)
    np.testing.assert_allclose(d.ctrl[ids], targets)
    assert set(hand.command("preshape")) <= set(hand.description.actuators)
    with pytest.raises(UnknownNameError):
        hand.apply(d, {"no_such_actuator": 0.0})
    with pytest.raises(UnknownNameError):
        hand.command("wave")


def test_open_gripper_reaches_its_stated_opening() -> None:
    robot, d, hand = _free_hand("supportive")
    for _ in range(400):
        mujoco.mj_step(robot.model, d)
    T_gw = np.linalg.inv(hand.T_world_grasp(d))
    tips = hand.fingertip_positions(d) @ T_gw[:3, :3].T + T_gw[:3, 3]
    # Fingertip pads: C on -x, A and B on +x of the grasp frame; the opening between them.
    assert tips[0, 0] < 0 < tips[1, 0] and tips[2, 0] > 0
    assert tips[1:, 0].min() - tips[0, 0] >= hand.description.max_opening


def test_the_grasp_plane_opening_reaches_the_stated_max_opening() -> None:
    # Fingertips open wider than the grasp plane: the plane's opening is what a grasp can close round (a
    # gripper described as 0.15 m but opening 0.11 m there lost every watering can wider than that).
    robot = RobotModel.default()
    desc = robot.arm("supportive").hand
    assert desc.opening is not None
    assert max(desc.opening.widths) >= desc.max_opening


@pytest.mark.parametrize("width", [0.03, 0.06, 0.09, 0.14])
def test_gripper_preshapes_to_a_requested_width(width: float) -> None:
    robot, d, hand = _free_hand("supportive")
    hand.preshape_for_width(d, width, margin=0.0)
    for _ in range(500):
        mujoco.mj_step(robot.model, d)
    # Measure the opening in the grasp plane from the proximal phalanges' inner pad faces.
    T = hand.T_world_grasp(d)
    o, R = T[:3, 3], T[:3, :3]
    p = hand.side + "_"
    x_at_plane = {}
    for f, inward in (("a", -1.0), ("b", -1.0), ("c", 1.0)):
        g = d.geom(p + f"finger_{f}_1")
        Rg = g.xmat.reshape(3, 3)
        p0 = g.xpos + inward * robot.model.geom(p + f"finger_{f}_1").size[0] * Rg[:, 0]
        s = (o - p0) @ R[:, 2] / (Rg[:, 2] @ R[:, 2])
        x_at_plane[f] = (p0 + s * Rg[:, 2] - o) @ R[:, 0]
    opening = min(x_at_plane["a"], x_at_plane["b"]) - x_at_plane["c"]
    assert opening == pytest.approx(width, abs=0.004)
    with pytest.raises(ConfigError):
        hand.preshape_for_width(d, 0.5)
    with pytest.raises(KinematicsError):
        Hand(robot, "functional").preshape_for_width(d, 0.05)
