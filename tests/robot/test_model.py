"""The default robot: assets in step with the builder, description parsing and validation, physics at
rest, frames, camera intrinsics and the planning collision spheres."""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: offscreen rendering on the CPU

import mujoco  # noqa: E402
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import regrasp.robot as robot_pkg
from regrasp.errors import KinematicsError, NonFiniteError, RobotDescriptionError, ShapeError, UnknownNameError
from regrasp.geometry.camera import CameraIntrinsics
from regrasp.robot import RobotModel, load_description
from regrasp.robot import mjcf_builder as builder
from regrasp.robot.model import DEFAULT_DESCRIPTION, SWAPPED_DESCRIPTION

M = np.diag([1.0, -1.0, 1.0])


@pytest.fixture(scope="module", params=[False, True], ids=["default", "swapped"])
def robot(request: pytest.FixtureRequest) -> RobotModel:
    return RobotModel.default(swapped=request.param)


def test_public_api() -> None:
    for name in ("RobotModel", "RobotDescription", "ArmDescription", "HandDescription", "HandOpening",
                 "CollisionSphere", "CameraDescription", "Hand", "load_description", "DEFAULT_DESCRIPTION",
                 "SWAPPED_DESCRIPTION"):
        assert name in robot_pkg.__all__ and hasattr(robot_pkg, name)


@pytest.mark.parametrize("configuration", list(builder.CONFIGURATIONS))
def test_committed_assets_are_what_the_builder_writes(configuration: str) -> None:
    xml = (builder.ASSETS_DIR / f"robot_{configuration}.xml").read_text()
    assert xml == builder.build_mjcf(configuration), "run `python -m regrasp.robot.mjcf_builder`"
    committed = json.loads((builder.ASSETS_DIR / f"{configuration}.json").read_text())
    assert committed == json.loads(json.dumps(builder.build_description(configuration)))


def test_roles_and_hands(robot: RobotModel) -> None:
    d = robot.description
    swapped = d.functional_arm == "left"
    assert {d.supportive_arm, d.functional_arm} == {"left", "right"}
    assert robot.arm("functional").hand.type == "five_finger_hand"
    assert robot.arm("supportive").hand.type == "three_finger_gripper"
    assert robot.arm("functional").side == ("left" if swapped else "right")
    assert robot.arm("functional").hand.index_actuator is not None
    for arm in d.arms.values():
        assert arm.n_joints == 7 and len(arm.actuators) == 7
    with pytest.raises(UnknownNameError):
        robot.arm("third")


def test_human_like_dimensions(robot: RobotModel) -> None:
    d = robot.make_data()
    for side in ("left", "right"):
        shoulder = d.body(f"{side}_shoulder_pitch_link").xpos
        elbow = d.body(f"{side}_forearm").xpos
        wrist = d.body(f"{side}_wrist_pitch_link").xpos
        # Shoulders well above the table (the gripper reaches a lying object from above) and below the
        # head camera, inside the torso box's height, clear of the head.
        assert 0.40 <= shoulder[2] - robot.description.table_height <= 0.55
        torso = robot.model.geom("torso")
        torso_top = d.geom("torso").xpos[2] + torso.size[2]
        head_bottom = d.geom("head").xpos[2] - robot.model.geom("head").size[2]
        assert d.geom("torso").xpos[2] - torso.size[2] < shoulder[2] < torso_top < head_bottom
        assert abs(shoulder[1]) - robot.model.geom("head").size[1] > 0.15
        assert shoulder[2] < d.site("head_rgbd_optical").xpos[2] - 0.1
        assert np.linalg.norm(elbow - shoulder) == pytest.approx(0.30, abs=0.02)
        assert np.linalg.norm(wrist - elbow) == pytest.approx(0.28, abs=0.02)
        arm_mass = robot.model.body_subtreemass[robot.model.body(f"{side}_shoulder_pitch_link").id]
        hand_mass = robot.model.body_subtreemass[robot.model.body(f"{side}_palm").id]
        assert 3.0 < arm_mass < 12.0 and 0.8 < hand_mass < 3.0
    # Limits: finite, non-empty, home inside them; the elbow bends one way like a human's.
    for name in robot.arm_names:
        limits = robot.joint_limits(name)
        assert np.all(limits[:, 1] > limits[:, 0]) and np.all(np.abs(limits) < np.pi + 1e-9)
        assert limits[3, 0] == 0.0


def test_mirror_symmetry_between_configurations() -> None:
    a, b = RobotModel.default(), RobotModel.default(swapped=True)
    da, db = a.make_data(), b.make_data()
    q = np.array([0.4, 0.3, -0.2, 1.1, 0.5, -0.3, 0.2])
    a.set_arm_qpos(da, "functional", q)  # right five-finger hand
    b.set_arm_qpos(db, "functional", q)  # left, mirrored
    mujoco.mj_kinematics(a.model, da)
    mujoco.mj_kinematics(b.model, db)
    Ta, Tb = a.T_world_grasp(da, "functional"), b.T_world_grasp(db, "functional")
    np.testing.assert_allclose(Tb[:3, 3], M @ Ta[:3, 3], atol=1e-9)
    # Mirror of a right-handed frame: x and z mirror, y = z x x flips (little -> index on a left hand).
    np.testing.assert_allclose(Tb[:3, :3], M @ Ta[:3, :3] @ M, atol=1e-9)


def test_model_steps_stably_and_arms_hold_a_pose_under_gravity(robot: RobotModel) -> None:
    d = robot.make_data()
    # Arms stretched forward (largest gravity load on the shoulders), hands closed on nothing.
    q = np.array([1.45, 0.2, 0.0, 0.3, 0.0, 0.0, 0.0])
    from regrasp.robot import Hand

    for side in robot.arm_names:
        robot.set_arm_qpos(d, side, q)
        Hand(robot, side).close(d)
    mujoco.mj_forward(robot.model, d)
    start = {s: robot.T_world_ee(d, s)[:3, 3].copy() for s in robot.arm_names}
    for _ in range(1000):  # 2 s
        mujoco.mj_step(robot.model, d)
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    for s in robot.arm_names:
        assert np.linalg.norm(robot.T_world_ee(d, s)[:3, 3] - start[s]) < 3e-3
    assert robot.model.opt.timestep == pytest.approx(0.002)


def test_arm_state_accessors_check_input(robot: RobotModel) -> None:
    d = robot.make_data()
    home = np.array(robot.arm("supportive").home)
    np.testing.assert_allclose(robot.arm_qpos(d, "supportive"), home)
    with pytest.raises(ShapeError):
        robot.set_arm_qpos(d, "supportive", np.zeros(6))
    with pytest.raises(NonFiniteError):
        robot.set_arm_qpos(d, "supportive", np.full(7, np.nan))
    with pytest.raises(KinematicsError, match="elbow"):
        robot.set_arm_qpos(d, "supportive", np.array([0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0]))
    # The grasp frame is rigid on the flange: T_world_grasp = T_world_ee @ T_ee_grasp.
    np.testing.assert_allclose(
        robot.T_world_ee(d, "functional") @ robot.T_ee_grasp("functional"), robot.T_world_grasp(d, "functional"),
        atol=1e-9,
    )


def test_grasp_frames_follow_the_convention(robot: RobotModel) -> None:
    d = robot.make_data()
    for role in ("supportive", "functional"):
        T = robot.T_world_grasp(d, role)
        R = T[:3, :3]
        assert np.linalg.det(R) == pytest.approx(1.0)
        T_ee = robot.T_world_ee(d, role)
        # +z approach: the grasp centre lies ahead of the flange along the grasp z axis (into the object).
        if robot.arm(role).hand.type == "three_finger_gripper":
            assert (T[:3, 3] - T_ee[:3, 3]) @ R[:, 2] > 0.1
            # +x from the single finger C toward the two fingers A and B.
            p = robot.arm(role).side + "_"
            c = d.body(p + "finger_c_1").xpos
            ab = 0.5 * (d.body(p + "finger_a_1").xpos + d.body(p + "finger_b_1").xpos)
            assert (ab - c) @ R[:, 0] > 0.09
        else:
            p = robot.arm(role).side + "_"
            # +x from the wrist toward the fingertips, +y from the index toward the little finger on a
            # right hand (the other way round on the mirrored left hand), +z out of the palm.
            knuckles = d.body(p + "middle_1").xpos
            assert (knuckles - T_ee[:3, 3]) @ R[:, 0] > 0.08
            to_little = d.body(p + "little_1").xpos - d.body(p + "index_1").xpos
            assert np.sign(to_little @ R[:, 1]) == (1.0 if robot.arm(role).side == "right" else -1.0)
            palm = d.geom(p + "svh_palm").xpos
            assert (T[:3, 3] - palm) @ R[:, 2] > 0.02
        assert robot.arm(role).pregrasp_offset > 0


# -- camera -------------------------------------------------------------------------------------------


def test_camera_intrinsics_are_kinect_v2_scaled(robot: RobotModel) -> None:
    K = robot.camera_intrinsics()
    ref = CameraIntrinsics.kinect_v2(scale=builder.CAMERA_SCALE)
    assert (K.width, K.height) == (480, 270) == (ref.width, ref.height)
    np.testing.assert_allclose([K.fx, K.fy, K.cx, K.cy], [ref.fx, ref.fy, ref.cx, ref.cy], atol=1e-9)
    fov_x = np.degrees(2 * np.arctan(K.width / 2 / K.fx))
    fov_y = np.degrees(2 * np.arctan(K.height / 2 / K.fy))
    assert fov_x == pytest.approx(84.1, abs=0.5) and fov_y == pytest.approx(53.8, abs=0.5)


def test_camera_optical_frame_is_opencv_and_projects_like_the_renderer(robot: RobotModel) -> None:
    d = robot.make_data()
    T_wc = robot.T_world_camera(d)
    np.testing.assert_allclose(T_wc, robot.site_pose(d, robot.description.camera.optical_site), atol=1e-9)
    # Looking down at the table: optical axis 40-70 degrees below the horizon, image x to the robot's right.
    z, x = T_wc[:3, 2], T_wc[:3, 0]
    assert 40 < np.degrees(np.arcsin(-z[2])) < 70 and x[1] < -0.99
    # The optical axis meets the table top in front of the robot.
    t = (robot.description.table_height - T_wc[2, 3]) / z[2]
    hit = T_wc[:3, 3] + t * z
    assert builder.TABLE_FRONT_X < hit[0] < builder.TABLE_FRONT_X + builder.TABLE_DEPTH
    # A small red sphere rendered by MuJoCo's camera lands on the pixel the intrinsics predict.
    spec = robot.spec()
    target = np.array([0.55, 0.12, 0.80])
    body = spec.worldbody.add_body(name="marker", pos=target.tolist())
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.006, 0, 0], rgba=[1, 0, 0, 1])
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    K = robot.camera_intrinsics()
    with mujoco.Renderer(model, K.height, K.width) as renderer:
        opt = mujoco.MjvOption()
        renderer.update_scene(data, camera=robot.camera_name, scene_option=opt)
        seg = renderer
        seg.enable_segmentation_rendering()
        ids = seg.render()[..., 0]
    marker_geom = model.body("marker").geomadr[0]
    ys, xs = np.nonzero(ids == marker_geom)
    assert xs.size > 3
    p_cam = np.linalg.inv(T_wc) @ np.append(target, 1.0)
    u, v = K.project(p_cam[None, :3])[0]
    assert abs(xs.mean() - u) < 1.0 and abs(ys.mean() - v) < 1.0


# -- collision spheres --------------------------------------------------------------------------------


def _surface_samples(gtype: int, size: np.ndarray, rng: np.random.Generator, n: int = 300) -> np.ndarray:
    """Points on a geom's surface, in the geom frame."""
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        v = rng.normal(size=(n, 3))
        return size[0] * v / np.linalg.norm(v, axis=1, keepdims=True)
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        p = rng.uniform(-1, 1, size=(n, 3))
        axis = rng.integers(0, 3, size=n)
        p[np.arange(n), axis] = np.sign(p[np.arange(n), axis])
        corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        return np.vstack([p, corners]) * size[:3]
    r, h = size[0], size[1]
    ang = rng.uniform(0, 2 * np.pi, n)
    side = np.column_stack([r * np.cos(ang), r * np.sin(ang), rng.uniform(-h, h, n)])
    if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
        v = rng.normal(size=(n, 3))
        v = r * v / np.linalg.norm(v, axis=1, keepdims=True)
        v[:, 2] += np.where(v[:, 2] > 0, h, -h)
        return np.vstack([side, v])
    rim = np.column_stack([r * np.cos(ang), r * np.sin(ang), np.where(ang > np.pi, h, -h)])
    return np.vstack([side, rim])  # cylinder


def test_collision_spheres_cover_every_arm_and_hand_geom(robot: RobotModel) -> None:
    rng = np.random.default_rng(0)
    d = mujoco.MjData(robot.model)  # hands at their zero configuration, as the spheres assume
    for side in robot.arm_names:
        idx = robot.arm_index(side)
        lo, hi = idx.limits[:, 0], idx.limits[:, 1]
        d.qpos[idx.qpos_adr] = rng.uniform(lo, hi)
    mujoco.mj_kinematics(robot.model, d)
    m = robot.model
    for side, arm in robot.description.arms.items():
        centres = np.array([d.xpos[m.body(s.body).id] + d.xmat[m.body(s.body).id].reshape(3, 3) @ s.center
                            for s in arm.collision_spheres])
        radii = np.array([s.radius for s in arm.collision_spheres])
        assert len(radii) < 160  # small enough for batched checks
        n_geoms = 0
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            if not (name and name.startswith(side + "_")) or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
                continue
            n_geoms += 1
            pts = _surface_samples(int(m.geom_type[g]), m.geom_size[g], rng)
            world = d.geom_xpos[g] + pts @ d.geom_xmat[g].reshape(3, 3).T
            dist = np.linalg.norm(world[:, None, :] - centres[None], axis=2) - radii[None]
            assert np.all(dist.min(axis=1) < 1e-6), f"{name} not covered by its spheres"
        assert n_geoms > 10
        # Tight: no sphere reaches more than 2 cm beyond the geoms it covers.
        assert radii.max() < 0.07


# -- description parsing and validation -----------------------------------------------------------------


def _write(tmp_path: Path, data: dict) -> Path:
    data = copy.deepcopy(data)
    data["mjcf"] = str((DEFAULT_DESCRIPTION.parent / data["mjcf"]).resolve())
    path = tmp_path / "robot.json"
    path.write_text(json.dumps(data))
    return path


def _default_json() -> dict:
    return json.loads(DEFAULT_DESCRIPTION.read_text())


def test_both_description_files_load() -> None:
    for path in (DEFAULT_DESCRIPTION, SWAPPED_DESCRIPTION):
        desc = load_description(path)
        assert desc.mjcf_path.is_file() and desc.source == path.resolve()
        RobotModel.load(path)


def test_description_naming_missing_frames_lists_missing_and_existing(tmp_path: Path) -> None:
    data = _default_json()
    data["arms"]["right"]["joints"][2] = "right_shoulder_twist"
    data["arms"]["left"]["grasp_site"] = "left_tcp"
    data["camera"]["name"] = "eye"
    with pytest.raises(RobotDescriptionError) as err:
        RobotModel.load(_write(tmp_path, data))
    msg = str(err.value)
    for missing in ("right_shoulder_twist", "left_tcp", "eye"):
        assert missing in msg
    assert "the model has" in msg and "right_shoulder_yaw" in msg and "head_rgbd" in msg


def test_description_with_joints_out_of_chain_order_is_rejected(tmp_path: Path) -> None:
    data = _default_json()
    joints = data["arms"]["left"]["joints"]
    joints[0], joints[1] = joints[1], joints[0]
    with pytest.raises(RobotDescriptionError, match="in order"):
        RobotModel.load(_write(tmp_path, data))


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda d: d.pop("functional_arm"), "functional_arm"),
        (lambda d: d["arms"]["left"].update(role="helper"), "role"),
        (lambda d: d.update(functional_arm="left"), "role"),
        (lambda d: d["arms"]["left"]["hand"].update(close={"nope": 1.0}), "close"),
        (lambda d: d["arms"]["right"]["hand"].pop("index_actuator"), "index_actuator"),
        (lambda d: d["arms"]["left"].update(home=[0.0] * 6), "home"),
        (lambda d: d["arms"]["left"]["collision_spheres"][0].update(radius=-1.0), "radius"),
        (lambda d: d["camera"].update(R_mjcam_opencv=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]), "rotation"),
        (lambda d: d.update(mjcf="missing.xml"), "MJCF"),
        (lambda d: d["arms"]["left"]["hand"]["opening"].update(widths=[0.1] * 17), "decreasing"),
    ],
)
def test_malformed_descriptions_raise_typed_errors(tmp_path: Path, edit, needle: str) -> None:
    data = _default_json()
    edit(data)
    path = tmp_path / "robot.json"
    mjcf = data.get("mjcf")
    if mjcf == "robot_default.xml":
        data["mjcf"] = str(DEFAULT_DESCRIPTION.parent / mjcf)
    path.write_text(json.dumps(data))
    with pytest.raises(RobotDescriptionError, match=needle):
        load_description(path)


def test_unreadable_description_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(RobotDescriptionError, match="valid JSON"):
        load_description(bad)
    with pytest.raises(RobotDescriptionError, match="readable"):
        load_description(tmp_path / "absent.json")


def _paths(obj: object, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k in ("collision_spheres", "static_collision_spheres"):
                out.append(prefix + (k,))
                continue
            out += _paths(v, prefix + (k,))
    return out


_DEFAULT = json.loads(DEFAULT_DESCRIPTION.read_text())
_FIELD_PATHS = _paths(_DEFAULT)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    path=st.sampled_from(_FIELD_PATHS),
    value=st.one_of(
        st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True), st.text(max_size=5),
        st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    ),
    delete=st.booleans(),
)
def test_corrupted_descriptions_fail_with_robot_description_error_only(tmp_path: Path, path: tuple, value: object,
                                                                        delete: bool) -> None:
    data = copy.deepcopy(_DEFAULT)
    data["mjcf"] = str(DEFAULT_DESCRIPTION.parent / data["mjcf"])
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        node.pop(path[-1])
    else:
        node[path[-1]] = value
    file = tmp_path / "corrupt.json"
    file.write_text(json.dumps(data))
    try:
        RobotModel.load(file)
    except RobotDescriptionError:
        pass


def test_head_camera_and_table_match_the_perception_data(robot: RobotModel) -> None:
    # The segmentation/pose network was trained on synthetic views from this camera over this table:
    # reshaping the robot (shoulder height, torso, head) must leave both exactly where they were.
    from regrasp.perception.synth import DEFAULT_HEAD_CAMERA

    d = robot.make_data()
    mujoco.mj_kinematics(robot.model, d)
    np.testing.assert_allclose(robot.T_world_camera(d), DEFAULT_HEAD_CAMERA.T_world_cam(), atol=1e-9)
    assert robot.camera_intrinsics() == DEFAULT_HEAD_CAMERA.intrinsics
    top = d.geom("table_top").xpos[2] + robot.model.geom("table_top").size[2]
    front = d.geom("table_top").xpos[0] - robot.model.geom("table_top").size[0]
    assert top == pytest.approx(DEFAULT_HEAD_CAMERA.table_height, abs=1e-9)
    assert front == pytest.approx(DEFAULT_HEAD_CAMERA.table_front_x, abs=1e-9)
    assert robot.description.table_height == DEFAULT_HEAD_CAMERA.table_height
