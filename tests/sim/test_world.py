"""The simulated world: objects rest where placed, mass from volume, a sprung trigger, head-camera depth on the
object, checked motions, and the key property of the whole simulation: a closed gripper lifts the object."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from regrasp.errors import ConfigError, ExecutionError, InvalidPoseError, KinematicsError, UnknownNameError
from regrasp.objects import generate_instance
from regrasp.planning.feasibility import PlanningWorld
from regrasp.planning.scene import make_scene
from regrasp.robot import RobotModel
from regrasp.robot.mjcf_builder import TABLE_HEIGHT
from regrasp.sim.objects import convex_parts, mass_properties
from regrasp.sim.video import write_video
from regrasp.sim.world import SimConfig, SimWorld

#: An upright spray bottle left of the midline, clear of the arms at home.
UPRIGHT_XY = (0.46, 0.13)


def _pose(R: np.ndarray | None = None, t: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = t
    return T


def _angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R1.T @ R2) - 1.0) / 2.0, -1.0, 1.0))))


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.default()


@pytest.fixture(scope="module")
def bottle():
    return generate_instance("spray_bottle", 0)


def _upright(robot: RobotModel, bottle, **config) -> SimWorld:
    T = _pose(t=(*UPRIGHT_XY, TABLE_HEIGHT))
    return SimWorld.build(robot, bottle, T, config=SimConfig(**config))


@pytest.fixture(scope="module")
def upright(robot, bottle):
    world = _upright(robot, bottle)
    world.settle(1.0)
    yield world
    world.close()


def test_upright_object_rests_where_placed(upright: SimWorld) -> None:
    T = upright.T_world_obj_true()
    assert np.linalg.norm(T[:3, 3] - [*UPRIGHT_XY, TABLE_HEIGHT]) < 0.003
    assert _angle_deg(T[:3, :3], np.eye(3)) < 1.0
    assert upright.on_table()
    assert not upright.touching("left") and not upright.touching("right")
    assert abs(upright.trigger_angle()) < 0.01  # at its rest stop, held there by the spring's preload


def test_mass_and_inertia_are_the_mesh_volume_at_the_density(robot, bottle) -> None:
    density = 300.0
    world = SimWorld.build(robot, bottle, _pose(t=(0.5, 0.2, TABLE_HEIGHT)),
                           config=SimConfig(density=density, mass_min=0.0, mass_max=10.0))
    m, b = world.model, world._obj_body
    mesh = bottle.mesh
    assert m.body_mass[b] == pytest.approx(mesh.volume * density, rel=1e-9)
    np.testing.assert_allclose(m.body_ipos[b], mesh.center_mass, atol=1e-9)
    expected = np.linalg.eigvalsh(mesh.moment_inertia * density)
    np.testing.assert_allclose(np.sort(m.body_inertia[b]), expected, rtol=1e-6)
    # The principal axes too: the body's inertia tensor rotated back equals trimesh's.
    from scipy.spatial.transform import Rotation

    w, x, y, z = m.body_iquat[b]
    R = Rotation.from_quat([x, y, z, w]).as_matrix()
    np.testing.assert_allclose(R @ np.diag(m.body_inertia[b]) @ R.T, mesh.moment_inertia * density, atol=1e-9)
    # A dense object is clamped to the mass range, its inertia scaled with the mass.
    heavy = mass_properties(mesh, 1e4, mass_range=(0.1, 0.6))
    assert heavy.mass == 0.6
    np.testing.assert_allclose(heavy.inertia, mesh.moment_inertia * 0.6 / mesh.volume)
    assert world.names.trigger_body is not None and world.names.trigger_mass >= 0.01
    world.close()


def test_convex_parts_leave_the_trigger_gap_open(bottle) -> None:
    """The hull of the bottle fills the space the trigger (and the pulling finger) occupies; the parts do not."""
    parts = convex_parts(bottle.mesh)
    assert 2 <= len(parts) <= 24 and all(p.is_convex and p.volume > 0 for p in parts)
    probe = trimesh.sample.sample_surface(bottle.trigger.mesh, 400, seed=1)[0]
    in_hull = bottle.mesh.convex_hull.contains(probe).mean()
    in_parts = np.any([p.contains(probe) for p in parts], axis=0).mean()
    assert in_hull > 0.5 and in_parts < 0.15, (in_hull, in_parts)
    # The union of the parts covers the body: points 1.5 mm under the surface are inside a part.
    surface, faces = trimesh.sample.sample_surface(bottle.mesh, 3000, seed=2)
    under = surface - 0.0015 * bottle.mesh.face_normals[faces]
    assert np.any([p.contains(under) for p in parts], axis=0).mean() > 0.98


def test_trigger_turns_under_a_pull_and_springs_back(robot, bottle) -> None:
    import mujoco

    world = _upright(robot, bottle)
    world.settle(0.3)
    cfg = world.config
    m, d = world.model, world.data
    T = world.T_world_obj_true()
    tb = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, world.names.trigger_body)
    ob = world._obj_body
    part = bottle.trigger
    p_world = (T @ np.r_[bottle.functional_point, 1.0])[:3]
    # The pull is along -x of the object: its torque about the hinge per newton (not the full hinge-to-point
    # distance, which assumes the force perpendicular to it).
    lever = abs(float(np.cross(bottle.functional_point - part.hinge_point, [-1.0, 0.0, 0.0]) @ part.hinge_axis))
    lo, hi = world.trigger_range
    assert (lo, hi) == pytest.approx(part.range_rad)
    for force in (3.0, 5.0):
        # Equal and opposite forces on trigger and bottle at the trigger point (a finger pulling, the
        # grip held): only the hinge turns.
        f = -force * T[:3, 0]
        for _ in range(300):
            d.xfrc_applied[tb, :3], d.xfrc_applied[tb, 3:] = f, np.cross(p_world - d.xipos[tb], f)
            d.xfrc_applied[ob, :3], d.xfrc_applied[ob, 3:] = -f, np.cross(p_world - d.xipos[ob], -f)
            world.step(0.002)
        expected = force * lever / cfg.trigger_stiffness - cfg.trigger_preload  # spring torque balance
        assert world.trigger_angle() == pytest.approx(min(expected, hi), abs=0.05)
    assert world.trigger_fraction() > 0.5
    d.xfrc_applied[:] = 0.0
    world.step(0.3)
    assert abs(world.trigger_angle() - lo) < 0.01
    world.close()


def test_head_depth_lies_on_the_object(robot) -> None:
    inst = generate_instance("watering_can", 0)
    scene = make_scene(inst.mesh, inst.T_obj_functional, 0.0, np.random.default_rng(0))
    for noise, median_mm, p90_mm in ((False, 1.0, 2.5), (True, 4.0, 12.0)):
        world = SimWorld.build(robot, inst, scene.T_world_obj, config=SimConfig(noise=noise))
        world.settle(0.6)
        frame = world.render_head(np.random.default_rng(1))
        assert frame.rgb.shape == (*frame.intrinsics.shape, 3)
        np.testing.assert_allclose(frame.T_world_cam, world.robot.T_world_camera(world.data), atol=1e-9)
        # The robot's indices hold in the world's model (the object and the extra cameras come after them).
        np.testing.assert_allclose(robot.T_world_camera(world.data), frame.T_world_cam, atol=1e-9)
        np.testing.assert_array_equal(robot.arm_index("left").qpos_adr, world.robot.arm_index("left").qpos_adr)
        mask = world.object_mask_true()
        assert mask.sum() > 300
        points = frame.points_world(mask)
        mesh = inst.mesh.copy()
        mesh.apply_transform(world.T_world_obj_true())
        dist = np.abs(trimesh.proximity.closest_point(mesh, points[:: max(1, len(points) // 1500)])[1])
        assert np.median(dist) * 1e3 < median_mm and np.percentile(dist, 90) * 1e3 < p90_mm, (noise, np.median(dist))
        world.close()


def test_move_reaches_its_target_on_a_minimum_jerk_schedule(robot, bottle) -> None:
    world = _upright(robot, bottle)
    q0 = {s: world.arm_q(s) for s in ("left", "right")}
    q1 = q0["right"] + np.array([0.3, 0.1, -0.2, -0.3, 0.2, 0.1, 0.0])
    q_mid = 0.5 * (q0["right"] + q1)
    res = world.move({"right": np.stack([q0["right"], q_mid, q1])}, max_joint_speed=1.0, settle_s=0.3)
    assert res.reached(0.01) and res.max_error["right"] < 0.03
    assert res.duration == pytest.approx(1.875 * 0.3 + 0.3, abs=0.01)
    assert not res.collided
    # The arm not named held its position.
    assert np.abs(world.arm_q("left") - q0["left"]).max() < 0.005
    # Both arms together: one schedule, the longer path sets the duration.
    q2 = world.arm_q("left") + np.array([0.1, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    paths = {"left": np.stack([world.arm_q("left"), q2]), "right": np.stack([world.arm_q("right"), q0["right"]])}
    res = world.move(paths, max_joint_speed=0.8, settle_s=0.2)
    assert res.duration == pytest.approx(1.875 * 0.3 / 0.8 + 0.2, abs=0.01)
    assert res.reached(0.01) and set(res.final_error) == {"left", "right"}
    world.close()


def test_move_checks_every_waypoint_before_moving(robot, bottle) -> None:
    world = _upright(robot, bottle)
    q = world.arm_q("right")
    limits = robot.joint_limits("right")
    beyond = q.copy()
    beyond[3] = limits[3, 1] + 0.05
    nan = q.copy()
    nan[2] = np.nan
    t0 = world.time
    for bad in (np.stack([q, beyond, q]), np.stack([q, nan])):
        with pytest.raises(ExecutionError):
            world.move({"right": bad})
    with pytest.raises(ExecutionError):  # the path must start where the arm is
        world.move({"right": np.stack([q + 0.3, q])})
    with pytest.raises(ExecutionError):  # and the left arm's valid path is not executed either
        world.move({"left": np.stack([world.arm_q("left")] * 2), "right": np.stack([q, beyond])})
    with pytest.raises(UnknownNameError):
        world.move({"middle": np.stack([q])})
    assert world.time == t0 and np.array_equal(world.arm_q("right"), q)
    # A measured position a hair beyond a (soft) limit is a valid start; the motion goes on from the limit.
    q_edge = q.copy()
    q_edge[6] = limits[6, 0] - 0.004
    world.set_arm_q("right", np.clip(q_edge, limits[:, 0], limits[:, 1]))
    world.data.qpos[world.robot.arm_index("right").qpos_adr[6]] = q_edge[6]
    res = world.move({"right": np.stack([world.arm_q("right"), q])})
    assert res.reached(0.01)
    world.close()


def test_move_reports_contacts_with_the_table(robot, bottle) -> None:
    world = _upright(robot, bottle)
    pw = PlanningWorld.for_robot(world.robot)
    T = world.robot.T_world_grasp(world.data, "right")
    T[:3, 3] = [0.5, -0.25, TABLE_HEIGHT - 0.02]  # the hand's grasp centre below the table top
    ik = pw.solve("right", T[None], rng=np.random.default_rng(0), seeds=world.arm_q("right")[None])
    res = world.move({"right": np.stack([world.arm_q("right"), ik.q[0]])}, max_joint_speed=0.8)
    assert any(c.other_geom == "table_top" for c in res.contacts), res.contacts
    assert res.collided and not res.reached(0.01) and not res.stopped
    # With stop_on_contact the arm halts at the first touch, short of the full push into the table.
    back = pw.solve("right", world.robot.T_world_grasp(world.data, "right")[None] @ _pose(t=(0, 0, -0.08)),
                    rng=np.random.default_rng(0), seeds=world.arm_q("right")[None]).q[0]
    world.move({"right": np.stack([world.arm_q("right"), back])}, max_joint_speed=0.8)
    res2 = world.move({"right": np.stack([world.arm_q("right"), ik.q[0]])}, max_joint_speed=0.8, stop_on_contact=True)
    assert res2.stopped and res2.collided and res2.duration < res.duration
    world.close()


def test_scripted_grasp_lifts_the_object_with_the_hand(robot, bottle) -> None:
    """The key property of the simulation: a closed supportive gripper carries the object it grasped."""
    world = _upright(robot, bottle)
    pw = PlanningWorld.for_robot(world.robot)
    rng = np.random.default_rng(0)
    T_obj = world.T_world_obj_true()
    # Horizontal approach along world +x, closing across the body (world y), 9 cm above the base.
    T_grasp = _pose(np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]]), tuple(T_obj[:3, 3] + [0.0, 0.0, 0.09]))
    T_pre, T_lift = T_grasp.copy(), T_grasp.copy()
    T_pre[:3, 3] -= 0.10 * T_grasp[:3, 2]
    T_lift[2, 3] += 0.12
    q_pre = pw.solve("left", T_pre[None], rng=rng).q[0]
    q_grasp = pw.solve("left", T_grasp[None], rng=rng, seeds=q_pre[None]).q[0]
    q_lift = pw.solve("left", T_lift[None], rng=rng, seeds=q_grasp[None]).q[0]
    world.set_arm_q("left", q_pre)  # start at the pregrasp: home sweeps through the upright bottle
    world.settle(0.2)
    world.hand_width("left", 0.08)
    res = world.move({"left": np.stack([world.arm_q("left"), q_grasp])}, max_joint_speed=0.5)
    assert res.reached(0.01) and not res.collided
    assert np.linalg.norm(world.T_world_obj_true()[:3, 3] - T_obj[:3, 3]) < 0.005  # the approach did not push it
    assert world.hand_object_force("left") == 0.0 and world.hands_force() == 0.0  # open, beside it
    world.hand("left", "close", seconds=1.0)
    assert world.hand_contacts("left") >= 3
    # The gripper squeezes it (three fingers at up to 2 units of tendon force each, through the finger links'
    # levers): tens of newtons, none of it between the hands.
    assert world.hand_object_force("left") > 5.0 and world.hand_object_force("right") == 0.0
    assert world.hands_force() == 0.0
    T_hand_obj = np.linalg.inv(world.robot.T_world_grasp(world.data, "left")) @ world.T_world_obj_true()
    res = world.move({"left": np.stack([world.arm_q("left"), q_lift])}, max_joint_speed=0.5)
    world.step(1.0)
    T_after = np.linalg.inv(world.robot.T_world_grasp(world.data, "left")) @ world.T_world_obj_true()
    assert not world.on_table() and world.touching("left")
    assert world.T_world_obj_true()[2, 3] - T_obj[2, 3] > 0.10
    assert np.linalg.norm(T_after[:3, 3] - T_hand_obj[:3, 3]) < 0.005
    assert _angle_deg(T_after[:3, :3], T_hand_obj[:3, :3]) < 3.0
    world.close()


def test_hand_commands(upright: SimWorld) -> None:
    world = upright
    lo, hi = world.index_range("right")
    world.set_index("right", 0.8, seconds=0.4)
    assert world.model.joint("right_index_1").id >= 0
    flex = sum(float(world.data.joint(f"right_index_{k}").qpos[0]) for k in (1, 2, 3))
    assert flex > 0.5 * (lo + 0.8 * (hi - lo))
    world.set_index("right", 0.0, seconds=0.4)
    with pytest.raises(ConfigError):
        world.set_index("right", 1.5)
    with pytest.raises(KinematicsError):
        world.set_index("left", 0.5)
    with pytest.raises(UnknownNameError):
        world.hand("left", "wave")
    t0 = world.time
    world.hand("right", "open", seconds=0.6)
    assert 0.1 - 1e-9 <= world.time - t0 <= 0.6 + 1e-9  # stops once the fingers settle


def test_pictures_and_video(upright: SimWorld, tmp_path) -> None:
    img = upright.render_view(width=320, height=240)
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8 and img.std() > 10
    from regrasp.sim.render import look_at

    T_top = look_at([0.5, 0.0, 2.0], [0.5, 0.0, 0.75], up=(1, 0, 0))
    top = upright.render_view(T_world_cam=T_top, width=160, height=120)
    assert top.shape == (120, 160, 3)
    with pytest.raises(UnknownNameError):
        upright.render_view(camera="no_such_camera")
    upright.start_recording(fps=10.0, width=160, height=120)
    upright.step(0.5)
    frames = upright.stop_recording()
    assert len(frames) == 6  # t = 0, 0.1, ..., 0.5
    out = write_video(frames, tmp_path / "clip.mp4", fps=10.0)
    assert out.exists() and out.stat().st_size > 1000
    gif = write_video(frames, tmp_path / "clip.gif", fps=10.0)
    assert gif.suffix == ".gif" and gif.exists()


def test_bad_builds_fail_clearly(robot, bottle) -> None:
    skew = _pose(t=(0.5, 0.2, TABLE_HEIGHT))
    skew[0, 1] = 0.3
    with pytest.raises(InvalidPoseError):
        SimWorld.build(robot, bottle, skew)
    with pytest.raises(ConfigError):
        SimWorld.build(robot, bottle, _pose(t=(0.5, 0.2, TABLE_HEIGHT)), config=SimConfig(timestep=0.05))


def test_a_lying_bottle_rolls_to_rest_and_stays_there_when_placed_at_rest(robot, bottle) -> None:
    """Dropped from 2 cm above its protocol placement, the bottle falls, settles, and stays where it settled.

    (The earlier bottle rolled a quarter turn from the protocol's pose; the current one lies stably there, so
    the drop provides the motion resting_pose must report.)
    """
    from regrasp.sim.placement import resting_pose

    scene = make_scene(bottle.mesh, bottle.T_obj_functional, 0.0, np.random.default_rng(0))
    T_drop = scene.T_world_obj.copy()
    T_drop[2, 3] += 0.02
    rest = resting_pose(robot, bottle, T_drop)
    assert rest.stable and rest.seconds < 3.0
    assert rest.moved > 0.015  # it fell onto the table
    assert rest.moved == pytest.approx(float(np.linalg.norm(rest.T_world_obj[:3, 3] - T_drop[:3, 3])), abs=1e-9)
    world = SimWorld.build(robot, bottle, rest.T_world_obj)
    world.settle(1.0)
    T = world.T_world_obj_true()
    assert np.linalg.norm(T[:3, 3] - rest.T_world_obj[:3, 3]) < 0.003
    assert _angle_deg(T[:3, :3], rest.T_world_obj[:3, :3]) < 1.0
    world.close()


def test_a_fixed_object_stays_in_the_air_until_released(robot, bottle) -> None:
    world = SimWorld.build(robot, bottle, _pose(t=(0.5, 0.0, TABLE_HEIGHT + 0.1)))
    world.fix_object(True)
    world.step(0.3)
    assert np.linalg.norm(world.T_world_obj_true()[:3, 3] - [0.5, 0.0, TABLE_HEIGHT + 0.1]) < 1e-9
    world.fix_object(False)
    world.step(0.3)
    assert world.T_world_obj_true()[2, 3] < TABLE_HEIGHT + 0.01 and world.on_table()
    world.close()


@given(st.lists(st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7), min_size=2, max_size=6),
       st.floats(0.0, 1.0))
@settings(max_examples=60, deadline=None)
def test_path_interpolation_passes_through_every_waypoint(rows, s) -> None:
    from regrasp.sim.world import _interp

    q = np.array(rows)
    seg = np.abs(np.diff(q, axis=0)).max(axis=1)
    assume(seg.min() > 1e-3)
    knots = np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()
    for k in range(len(q)):
        np.testing.assert_allclose(_interp(knots, q, float(knots[k]))[0], q[k], atol=1e-9)
    p, dp = _interp(knots, q, s)
    k = min(int(np.searchsorted(knots, s, side="right")) - 1, len(q) - 2)
    # Between waypoints k and k+1, on their segment, moving along it at the segment's rate.
    w = (s - knots[k]) / (knots[k + 1] - knots[k])
    np.testing.assert_allclose(p, q[k] + w * (q[k + 1] - q[k]), atol=1e-9)
    np.testing.assert_allclose(dp, (q[k + 1] - q[k]) / (knots[k + 1] - knots[k]), rtol=1e-9)


def test_the_force_between_the_hands_is_measured_where_they_press_on_each_other(robot, bottle) -> None:
    """Ground truth for failure analysis: the two hands brought palm to palm in front of the torso press on each
    other, and neither on the object."""
    world = _upright(robot, bottle)
    pw = PlanningWorld.for_robot(world.robot)
    rng = np.random.default_rng(0)
    assert world.hands_force() == 0.0  # both arms at home
    # Grasp frames facing each other (approaches -y and +y) 3 cm apart: the hands overlap by centimetres.
    T_left = _pose(np.column_stack([[0, 0, 1], [-1, 0, 0], [0, -1, 0]]), (0.3, -0.07, 1.1))
    T_right = _pose(np.column_stack([[0, 0, 1], [1, 0, 0], [0, 1, 0]]), (0.3, -0.1, 1.1))
    for side, T in (("left", T_left), ("right", T_right)):
        ik = pw.solve(side, T[None], rng=rng)
        assert ik.success[0], side
        world.set_arm_q(side, ik.q[0])
        world.robot.set_arm_ctrl(world.data, side, ik.q[0])
    world.step(0.02)
    assert world.hands_force() > 1.0 and world.hand_object_force("right") == 0.0
    world.close()
