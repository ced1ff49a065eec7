"""Planning: the scene protocol, Algorithm 1 (replayed in MuJoCo), eq. (2) in the plan, early stop, errors."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp.errors import ConfigError, InvalidPoseError, NoFeasibleHandoverError, NoSupportGraspError
from regrasp.grasping.support import SupportSamplerConfig, sample_support_grasps
from regrasp.objects import get_category
from regrasp.planning.feasibility import PlanningWorld, object_spheres
from regrasp.planning.handover import HandoverConfig, plan_handover, sample_transforms
from regrasp.planning.scene import SCENE_YAWS_DEG, body_grasps, direct_functional_feasible, make_scene
from regrasp.planning.view_pose import VIEW_DISTANCE, view_candidates
from regrasp.robot.mjcf_builder import TABLE_HEIGHT
from regrasp.robot.model import RobotModel
from regrasp.sim.objects import convex_parts

FAST = HandoverConfig(samples_per_grasp=64, pool_size=6000)


@pytest.fixture(scope="module")
def world() -> PlanningWorld:
    return PlanningWorld.for_robot(RobotModel.default())


@pytest.fixture(scope="module")
def bottle():
    return get_category("spray_bottle").generate(1)


def _plan(world, inst, yaw=-45.0, seed=0, config=FAST):
    rng = np.random.default_rng(seed)
    scene = make_scene(inst.mesh, inst.T_obj_functional, yaw, rng)
    grasps = body_grasps(scene, max_width=0.11)
    return scene, grasps, plan_handover(world, scene.T_world_obj, grasps, inst.T_obj_functional,
                                        object_spheres(inst.mesh), rng=rng, config=config)


def test_scene_rests_on_table_with_approach_up(bottle):
    rng = np.random.default_rng(3)
    for yaw in SCENE_YAWS_DEG:
        s = make_scene(bottle.mesh, bottle.T_obj_functional, yaw, rng)
        verts = bottle.mesh.vertices @ s.T_world_obj[:3, :3].T + s.T_world_obj[:3, 3]
        assert verts[:, 2].min() == pytest.approx(0.75, abs=1e-9)
        axis = s.T_world_obj[:3, 2]
        assert axis[2] == pytest.approx(0.0, abs=1e-9)
        assert math.degrees(math.atan2(-axis[0], axis[1])) == pytest.approx(yaw, abs=1e-6)
        # the functional approach points up within the roll jitter
        assert s.T_world_functional[2, 2] >= math.cos(math.radians(10.0)) - 1e-9


def test_direct_functional_grasp_is_infeasible(world):
    rng = np.random.default_rng(0)
    verdicts = []
    for name in ("spray_bottle", "watering_can", "mug"):
        inst = get_category(name).generate(2)
        for yaw in SCENE_YAWS_DEG:
            check = direct_functional_feasible(make_scene(inst.mesh, inst.T_obj_functional, yaw, rng), world, rng=rng)
            assert check.feasible or check.reason
            verdicts.append(check.feasible)
    assert np.mean(verdicts) <= 0.1


@pytest.mark.parametrize(("category", "seed", "yaw"), [("spray_bottle", 1, -45.0), ("watering_can", 2, 0.0),
                                                    ("mug", 1, 45.0)])
def test_plan_replays_collision_free_in_mujoco(world, category, seed, yaw):
    inst = get_category(category).generate(seed)
    scene, grasps, plan = _plan(world, inst, yaw=yaw)
    _assert_plan_replays(world, inst, plan)


def _assert_plan_replays(world, inst, plan):
    """The plan replayed in MuJoCo: within the joint limits, no contact but the hands' with the object, FK agrees.

    The object collides as the simulation's does: its convex parts (regrasp.sim.objects), not the mesh's hull.
    """
    robot = world.robot
    spec = robot.spec()
    body = spec.worldbody.add_body(name="held_object", pos=plan.T_world_obj[:3, 3].tolist())
    w, x, y, z = _quat_wxyz(plan.T_world_obj[:3, :3])
    body.quat = [w, x, y, z]
    for k, part in enumerate(convex_parts(inst.mesh)):
        spec.add_mesh(name=f"held_{k}", uservert=part.vertices.astype(np.float32).ravel().tolist(),
                      userface=part.faces.astype(np.int32).ravel().tolist())
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"held_{k}", name=f"held_geom_{k}")
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[: robot.model.nq] = world.hand_qpos
    sup, fun = robot.arm_index(plan.support_side), robot.arm_index(plan.functional_side)
    for q_f in (plan.q_functional, plan.q_functional_pregrasp):
        for idx, q in ((sup, plan.q_support), (fun, q_f)):
            lo, hi = idx.limits[:, 0], idx.limits[:, 1]
            assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)
            data.qpos[idx.qpos_adr] = q
        mujoco.mj_forward(model, data)
        palms = [robot.description.arm(side).hand.palm_body for side in (plan.support_side, plan.functional_side)]
        hands = {b for b in range(model.nbody) if any(_below(model, b, p) for p in palms)}
        obj = model.body("held_object").id
        for c in data.contact[: data.ncon]:
            b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
            if obj in (b1, b2) and (b1 in hands or b2 in hands):
                continue  # the intended hand-object contact of the grasps
            assert c.dist > -1e-3, (mujoco.mj_id2name(model, 5, c.geom1), mujoco.mj_id2name(model, 5, c.geom2), c.dist)
    np.testing.assert_allclose(world.grasp_poses(plan.support_side, plan.q_support[None])[0], plan.T_world_support,
                               atol=2e-3)
    np.testing.assert_allclose(world.grasp_poses(plan.functional_side, plan.q_functional[None])[0],
                               plan.T_world_functional, atol=2e-3)
    # q* and f* keep the object's grasps: both equal the object pose times the grasp.
    np.testing.assert_allclose(plan.T_world_obj @ plan.grasp.T_obj_grasp, plan.T_world_support, atol=1e-9)
    np.testing.assert_allclose(plan.T_obj_functional, inst.T_obj_functional, atol=1e-9)


def test_plan_cost_is_eq2_by_hand(world, bottle):
    _, _, plan = _plan(world, bottle)
    eps = FAST.epsilon
    q = np.concatenate([plan.q_support, plan.q_functional])
    lim = np.concatenate([world.limits[plan.support_side], world.limits[plan.functional_side]])
    total = 0.0
    for theta, (lo, hi) in zip(q, lim):
        delta = min(abs(hi - theta), abs(theta - lo), eps)
        total += delta**2 / eps**2 - 2 * delta / eps + 1
    assert plan.cost == pytest.approx(total / 14, abs=1e-12)


def test_early_stop(world, bottle):
    kw = dict(samples_per_grasp=64, pool_size=6000, max_grasps=40, grasps_per_batch=2)
    _, _, never = _plan(world, bottle, config=HandoverConfig(c_stop=0.0, **kw))
    n = min(40, never.n_grasps_feasible)
    assert not never.early_stopped and never.n_candidates == n * max(64, -(-FAST.min_candidates // n))
    _, _, first = _plan(world, bottle, config=HandoverConfig(c_stop=1.0, **kw))
    # c_stop = 1 stops after the first batch with a feasible candidate (every cost is below 1).
    assert first.early_stopped and first.n_candidates < never.n_candidates
    assert first.cost >= never.cost - 1e-12


def test_sample_transforms_rotate_about_midpoint():
    rng = np.random.default_rng(0)
    m = np.array([0.3, 0.2, 0.8])
    A = sample_transforms(50, m, (0.3, -0.1, 1.0), (0.5, 0.1, 1.2), rng)
    moved = A[:, :3, :3] @ m + A[:, :3, 3]
    assert np.all((moved >= [0.3, -0.1, 1.0]) & (moved <= [0.5, 0.1, 1.2]))
    np.testing.assert_allclose(np.linalg.det(A[:, :3, :3]), 1.0)


def test_view_candidates_put_approach_on_optical_axis():
    T_cam = np.eye(4)
    T_cam[:3, 3] = [0.1, 0.0, 1.4]
    F, d = view_candidates(T_cam)
    assert d[0] == 0.0 and np.all(np.diff(d) >= 0)
    np.testing.assert_allclose(F[0, :3, 3], [0.1, 0.0, 1.4 + VIEW_DISTANCE])
    spins = F[d < 1.0]
    np.testing.assert_allclose(spins[:, :3, 2], np.tile([0.0, 0.0, 1.0], (len(spins), 1)), atol=1e-12)


def test_bad_input_gives_typed_errors(world, bottle):
    rng = np.random.default_rng(0)
    scene = make_scene(bottle.mesh, bottle.T_obj_functional, -45.0, rng)
    spheres = object_spheres(bottle.mesh)
    with pytest.raises(NoSupportGraspError):
        plan_handover(world, scene.T_world_obj, [], bottle.T_obj_functional, spheres, rng=rng)
    far = scene.T_world_obj.copy()
    far[:3, 3] += [3.0, 0.0, 0.0]  # out of reach of the supportive arm
    with pytest.raises(NoSupportGraspError, match="grasp IK"):
        plan_handover(world, far, body_grasps(scene, max_width=0.11), bottle.T_obj_functional, spheres, rng=rng)
    with pytest.raises(NoFeasibleHandoverError):
        plan_handover(world, scene.T_world_obj, body_grasps(scene, max_width=0.11), bottle.T_obj_functional,
                      spheres, rng=rng, config=HandoverConfig(samples_per_grasp=4, pool_size=6000, max_grasps=2,
                                                              workspace_low=(2.0, 2.0, 2.0),
                                                              workspace_high=(2.1, 2.1, 2.1)))
    with pytest.raises(InvalidPoseError):
        plan_handover(world, np.ones((4, 4)), [], bottle.T_obj_functional, spheres, rng=rng)
    with pytest.raises(ConfigError):
        HandoverConfig(c_stop=2.0)
    with pytest.raises(InvalidPoseError):
        make_scene(bottle.mesh, np.eye(4), 0.0, rng)  # approach along the standing axis


def _below(model, body: int, ancestor: str) -> bool:
    a = model.body(ancestor).id
    while body:
        if body == a:
            return True
        body = int(model.body_parentid[body])
    return False


def _quat_wxyz(R):
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return w, x, y, z


def test_view_pose_holds_object_on_optical_axis(world, bottle):
    from regrasp.planning.view_pose import plan_view_pose

    _, _, plan = _plan(world, bottle)
    view = plan_view_pose(world, plan.grasp, bottle.T_obj_functional, object_spheres(bottle.mesh),
                          rng=np.random.default_rng(1))
    z = view.T_world_camera[:3, 2]
    approach = view.T_world_functional[:3, 2]
    sign = -1.0 if view.approach_toward_camera else 1.0
    assert math.degrees(math.acos(np.clip(sign * approach @ z, -1, 1))) == pytest.approx(view.tilt_deg, abs=1e-6)
    # the supportive arm's joints put its grasp frame where the held object's grasp is
    T_grasp = world.grasp_poses(world.support_side, view.q_support[None])[0]
    np.testing.assert_allclose(T_grasp, view.T_world_obj @ plan.grasp.T_obj_grasp, atol=2e-3)
    np.testing.assert_allclose(view.T_world_obj @ bottle.T_obj_functional, view.T_world_functional, atol=1e-9)
    if view.tilt_deg == 0.0 and view.offset_m == 0.0:
        np.testing.assert_allclose(view.T_world_functional[:3, 3], view.T_world_camera[:3, 3] + VIEW_DISTANCE * z,
                                   atol=1e-9)


def test_plan_picture(world, bottle):
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from regrasp.planning.picture import render_plan

    scene, _, plan = _plan(world, bottle)
    img = render_plan(world, plan, bottle.mesh, scene.T_world_obj, width=160, height=120)
    assert img.shape == (120, 320, 3) and img.dtype == np.uint8
    # the object's colour shows up in both panels
    red = (img[..., 0] > 180) & (img[..., 1] < 120) & (img[..., 2] < 110)
    assert red[:, :160].any() and red[:, 160:].any()


def test_approach_variants_keep_contacts_and_tilt_the_approach(bottle):
    from regrasp.grasping.grasp import Grasp
    from regrasp.planning.handover import approach_variants

    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down (object frame) from above the bottle
    T[:3, 3] = [0.0, 0.0, 0.40]  # 11 cm above its top: every palm stays outside
    g = Grasp(T, 0.05, 0.7)
    out = approach_variants([g], bottle.mesh, tilts_deg=(30.0, -45.0))
    assert len(out) == 3 and out[0] is g
    for v, t in zip(out[1:], (30.0, -45.0)):
        np.testing.assert_allclose(v.T_obj_grasp[:3, 3], T[:3, 3])  # centre, and so the contacts on x, kept
        np.testing.assert_allclose(v.T_obj_grasp[:3, 0], T[:3, 0], atol=1e-12)  # closing axis kept
        assert math.degrees(math.acos(v.T_obj_grasp[:3, 2] @ T[:3, 2])) == pytest.approx(abs(t))
        assert v.quality == g.quality and v.width == g.width
    inside = g.T_obj_grasp.copy()
    inside[:3, 3] = [0.0, 0.0, 0.10]  # centre in the body: the palm, 4.5 cm behind, is inside too
    assert len(approach_variants([Grasp(inside, 0.05, 0.7)], bottle.mesh, tilts_deg=(10.0,))) == 1


def test_sampler_tilted_views_feed_the_planner(world, bottle):
    """The V-B sampler with views tilted toward the supportive shoulder: a lying bottle gets grasps approaching
    from the shoulder's side at the configured tilts and azimuths, and the planner finds a handover with them."""
    cfg = SupportSamplerConfig()
    rng = np.random.default_rng(0)
    scene = make_scene(bottle.mesh, bottle.T_obj_functional, -45.0, rng)
    shoulder = world.support_shoulder
    assert shoulder[1] > 0.1 and shoulder[2] > TABLE_HEIGHT  # the left arm's shoulder, above the table
    result = sample_support_grasps(bottle.mesh, scene.T_world_obj, rng=rng, table_z=TABLE_HEIGHT,
                                   reference_world=shoulder, config=cfg)
    assert result.counts["views"] >= 1 + len(cfg.view_tilts_deg) * len(cfg.view_azimuths_deg)
    verts = bottle.mesh.vertices @ scene.T_world_obj[:3, :3].T + scene.T_world_obj[:3, 3]
    toward = shoulder[:2] - 0.5 * (verts.min(axis=0) + verts.max(axis=0))[:2]
    azimuth0 = math.degrees(math.atan2(toward[1], toward[0]))
    tilted = [g for g, v in zip(result.grasps[::2], result.selected_view) if v > 0]
    assert len(tilted) >= 4
    for g in tilted:
        z = scene.T_world_obj[:3, :3] @ g.T_obj_grasp[:3, 2]
        tilt = math.degrees(math.acos(-z[2]))
        assert min(abs(tilt - t) for t in cfg.view_tilts_deg) < 1e-6
        # The approach runs from the camera, placed toward the shoulder, to the object: -z points at the camera.
        az = math.degrees(math.atan2(-z[1], -z[0]))
        assert min(abs((az - azimuth0 - o + 180.0) % 360.0 - 180.0) for o in cfg.view_azimuths_deg) < 1e-6
    # The supportive arm reaches tilted-view grasps at the table (with its +-1.7 / +-1.5 rad wrist it
    # reaches many straight-down ones too, so either kind may win the search).
    from regrasp.planning.handover import filter_initial_grasps

    init = filter_initial_grasps(world, scene.T_world_obj, result.grasps, rng=rng)
    assert np.any(result.selected_view[init.indices // 2] > 0)
    plan = plan_handover(world, scene.T_world_obj, result.grasps, bottle.T_obj_functional,
                         object_spheres(bottle.mesh), rng=rng, config=FAST)
    assert 0 <= plan.grasp_index < len(result.grasps)
    _assert_plan_replays(world, bottle, plan)


def test_approach_variants_inside_test_agrees_with_trimesh(bottle):
    """The one-ray inside test of approach_variants against trimesh's containment, on random points."""
    from regrasp.grasping.raycast import MeshRayCaster
    from regrasp.planning.handover import _inside

    rng = np.random.default_rng(3)
    lo, hi = bottle.mesh.bounds
    pts = rng.uniform(lo - 0.01, hi + 0.01, size=(400, 3))
    expected = bottle.mesh.contains(pts)
    assert 50 < expected.sum() < 350  # both kinds present
    np.testing.assert_array_equal(_inside(MeshRayCaster(bottle.mesh), pts), expected)
    np.testing.assert_array_equal(_inside(bottle.mesh, pts), expected)


def test_approach_variants_with_gripper_keep_only_firm_pads():
    """On a thin rod along y, a grasp across it (closing x, paired fingers along the rod) holds; tilted about
    x by 45 degrees, the row of paired fingers crosses the rod and they miss it, so the pad test drops the variant."""
    import trimesh

    from regrasp.grasping.grasp import Grasp
    from regrasp.grasping.gripper import SupportGripper
    from regrasp.planning.handover import approach_variants

    rod = trimesh.creation.cylinder(radius=0.01, height=0.4, sections=32)
    rod.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1.0, 0.0, 0.0]))  # axis along y
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach down, closing along x, fingers' row along y
    g = Grasp(T, 0.02, 0.8)
    grip = SupportGripper.default()
    assert len(approach_variants([g], rod, tilts_deg=(45.0,))) == 2  # the palm test alone keeps it
    out = approach_variants([g], rod, tilts_deg=(45.0, 10.0), gripper=grip)
    assert [v.info.get("approach_tilt_deg") for v in out[1:]] == [pytest.approx(10.0)]


def test_view_pose_keeps_the_object_beyond_the_cameras_minimal_range(world, bottle):
    from regrasp.planning.view_pose import MIN_RANGE, plan_view_pose

    _, _, plan = _plan(world, bottle)
    spheres = object_spheres(bottle.mesh)
    view = plan_view_pose(world, plan.grasp, bottle.T_obj_functional, spheres, rng=np.random.default_rng(1))
    T_cam, T = view.T_world_camera, view.T_world_obj
    centres = spheres.centers @ T[:3, :3].T + T[:3, 3]
    assert np.min((centres - T_cam[:3, 3]) @ T_cam[:3, 2]) >= MIN_RANGE


def test_handover_for_a_grasp_already_held_skips_the_initial_pose_filter(world, bottle):
    """Re-solved in hand (held_q), the grasp is taken as made: the plan starts from the arm's joints."""
    from regrasp.planning.view_pose import plan_view_pose

    _, _, plan = _plan(world, bottle)
    spheres = object_spheres(bottle.mesh)
    view = plan_view_pose(world, plan.grasp, bottle.T_obj_functional, spheres, rng=np.random.default_rng(1))
    again = plan_handover(world, view.T_world_obj, [plan.grasp], bottle.T_obj_functional, spheres,
                          rng=np.random.default_rng(2), config=FAST, held_q=view.q_support)
    assert again.grasp_index == 0 and again.n_grasps_feasible == 1
    np.testing.assert_allclose(again.q_support_initial_grasp, view.q_support)
    # The handover holds the object by that grasp and puts the functional grasp where the plan says.
    T_sup = world.grasp_poses(world.support_side, again.q_support[None])[0]
    np.testing.assert_allclose(T_sup, again.T_world_obj @ plan.grasp.T_obj_grasp, atol=3e-3)


def test_view_pose_tilts_the_approach_across_the_axis_before_giving_up_the_range(world, bottle, monkeypatch):
    """Where no tilt up to 45 degrees can be held (here: IK refused for them), a steeper one in range is taken."""
    from regrasp.planning.view_pose import MIN_RANGE, plan_view_pose

    _, _, plan = _plan(world, bottle)
    spheres = object_spheres(bottle.mesh)
    T_cam = world.robot.T_world_camera(world.model_data())
    real = world.solve

    def steep_only(side, T_world_grasp, **kwargs):
        ik = real(side, T_world_grasp, **kwargs)
        T_fun = np.asarray(T_world_grasp) @ np.linalg.inv(plan.grasp.T_obj_grasp) @ bottle.T_obj_functional
        tilt = np.degrees(np.arccos(np.clip(np.abs(T_fun[:, :3, 2] @ T_cam[:3, 2]), -1.0, 1.0)))
        return ik._replace(success=ik.success & (tilt > 50.0))

    monkeypatch.setattr(world, "solve", steep_only)
    view = plan_view_pose(world, plan.grasp, bottle.T_obj_functional, spheres, rng=np.random.default_rng(1))
    assert 55.0 < view.tilt_deg <= 90.0 + 1e-6
    T = view.T_world_obj
    assert np.min((spheres.centers @ T[:3, :3].T + T[:3, 3] - T_cam[:3, 3]) @ T_cam[:3, 2]) >= MIN_RANGE


def test_wrist_reach_bounds_every_configuration_and_ik_beyond_it_fails(world):
    from regrasp.planning.view_pose import wrist_reach
    from regrasp.robot.ik import IkConfig

    side = world.support_side
    reach = wrist_reach(world, side)
    kin = world.kinematics[side]
    q = kin.random_configurations(4000, np.random.default_rng(3))
    T = kin.forward_world(q)
    assert reach.holds(T).all()
    wrist = np.einsum("nij,j->ni", T[:, :3, :3], reach.offset) + T[:, :3, 3]
    dist = np.linalg.norm(wrist - reach.centre, axis=1)
    # The bound is that of a stretched arm: random configurations come close to it.
    assert dist.max() > reach.radius - 0.05
    # The offset is the wrist: the last joint's anchor, wherever the joints are.
    anchors = kin.chain(q[:50]).joint_pos[:, -1]
    T_base = kin.forward(q[:50])
    assert np.allclose(np.einsum("nij,j->ni", T_base[:, :3, :3], reach.offset) + T_base[:, :3, 3], anchors, atol=1e-9)
    # Grasp poses at random orientations with the wrist 2 cm beyond the ball: no solution, whatever the budget;
    # their grasp positions lie inside the ball a stretched arm's grasp site reaches, which does not tell.
    rng = np.random.default_rng(4)
    R = Rotation.random(16, random_state=5).as_matrix()
    u = rng.normal(size=(16, 3))
    wrist_out = reach.centre + (reach.radius + 0.02) * u / np.linalg.norm(u, axis=1, keepdims=True)
    T_out = np.tile(np.eye(4), (16, 1, 1))
    T_out[:, :3, :3] = R
    T_out[:, :3, 3] = wrist_out - np.einsum("nij,j->ni", R, reach.offset)
    assert not reach.holds(T_out).any()
    tip = np.linalg.norm(reach.offset)
    assert (np.linalg.norm(T_out[:, :3, 3] - reach.centre, axis=1) < reach.radius + tip).any()
    ik = world.solve(side, T_out, rng=rng, config=IkConfig(table_seeds=4, random_seeds=4, iterations_per_seed=30))
    assert not ik.success.any()


def test_prior_transforms_start_at_the_prior_and_stay_near_it(world, bottle):
    """The first three put the grasp held at q*, the object at the prior's pose, f at f*; the rest stay near."""
    from scipy.spatial.transform import Rotation

    from regrasp.planning.handover import PRIOR_SHIFT, PRIOR_TURN_DEG, prior_transforms

    scene, _, plan = _plan(world, bottle)
    # The grasp as held: 1 cm and 5 degrees off the planned one.
    off = np.eye(4)
    off[:3, :3] = Rotation.from_euler("z", 5.0, degrees=True).as_matrix()
    off[:3, 3] = (0.01, 0.0, 0.0)
    T_obj_grasp = plan.grasp.T_obj_grasp @ off
    A = prior_transforms(plan, T_obj_grasp, scene.T_world_obj, bottle.T_obj_functional, 64, np.random.default_rng(0))
    assert A.shape == (64, 4, 4)
    poses = A @ scene.T_world_obj
    np.testing.assert_allclose(poses[0] @ T_obj_grasp, plan.T_world_support, atol=1e-9)
    np.testing.assert_allclose(poses[1], plan.T_world_obj, atol=1e-9)
    np.testing.assert_allclose(poses[2] @ bottle.T_obj_functional, plan.T_world_functional, atol=1e-9)
    # Every other candidate: one of those turned by at most PRIOR_TURN_DEG about the grasps' midpoint and
    # shifted by at most PRIOR_SHIFT per axis.
    for T in poses[3:]:
        near = []
        for B in poses[:3]:
            D = T @ np.linalg.inv(B)
            angle = math.degrees(math.acos(np.clip((np.trace(D[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
            m = 0.5 * ((B @ T_obj_grasp)[:3, 3] + (B @ bottle.T_obj_functional)[:3, 3])
            shift = D[:3, :3] @ m + D[:3, 3] - m
            near.append(angle <= PRIOR_TURN_DEG + 1e-6 and np.all(np.abs(shift) <= PRIOR_SHIFT + 1e-9))
        assert any(near)


def test_handover_re_solved_around_a_prior(world, bottle):
    """With a prior, the search for the grasp held draws only near it, seeds both IKs with its joints, and its
    plan replays collision-free with the grasp as held."""
    from regrasp.grasping.grasp import Grasp
    from regrasp.planning.view_pose import plan_view_pose

    _, _, plan = _plan(world, bottle)
    spheres = object_spheres(bottle.mesh)
    off = np.eye(4)
    off[:3, 3] = (0.0, 0.008, 0.0)
    held = Grasp(plan.grasp.T_obj_grasp @ off)
    view = plan_view_pose(world, held, bottle.T_obj_functional, spheres, rng=np.random.default_rng(1))
    again = plan_handover(world, view.T_world_obj, [held], bottle.T_obj_functional, spheres,
                          rng=np.random.default_rng(2), config=FAST, held_q=view.q_support, prior=plan)
    assert again.n_candidates == FAST.min_candidates
    # Near the prior: the object within the draws' reach of one of the three base poses.
    assert np.linalg.norm(again.T_world_obj[:3, 3] - plan.T_world_obj[:3, 3]) < 0.15
    _assert_plan_replays(world, bottle, again)
    with pytest.raises(ConfigError):
        plan_handover(world, view.T_world_obj, [held], bottle.T_obj_functional, spheres,
                      rng=np.random.default_rng(2), config=FAST, prior=plan)
