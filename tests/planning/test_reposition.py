"""Moving an object on the table where no supportive grasp can be handed over (regrasp.planning.reposition)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from regrasp.episode.pipeline import Perceived, PipelineConfig, RegraspPipeline, StageTimer
from regrasp.errors import NoSupportGraspError
from regrasp.objects import generate_instance
from regrasp.planning.feasibility import object_spheres
from regrasp.planning.reposition import RepositionConfig, RepositionPlan, TableTop, planar_move, planar_move_between
from regrasp.planning.reposition_picture import draw_reposition
from regrasp.robot.mjcf_builder import TABLE_FRONT_X, TABLE_HEIGHT
from regrasp.robot.model import RobotModel


def test_a_planar_move_turns_about_its_pivot_keeps_heights_and_shifts() -> None:
    pivot = np.array([0.5, -0.1, 0.8])
    M = planar_move(90.0, pivot)
    np.testing.assert_allclose(M[:3, :3] @ pivot + M[:3, 3], pivot, atol=1e-12)
    p = np.array([0.6, -0.1, 0.9])
    np.testing.assert_allclose(M[:3, :3] @ p + M[:3, 3], [0.5, 0.0, 0.9], atol=1e-12)  # a quarter turn, same z
    np.testing.assert_allclose(planar_move(180.0, pivot) @ planar_move(180.0, pivot), np.eye(4), atol=1e-12)
    S = planar_move(0.0, pivot, (0.03, -0.02))
    np.testing.assert_allclose(S[:3, 3], [0.03, -0.02, 0.0], atol=1e-12)


def test_the_move_between_two_poses_takes_the_centre_there_turned_by_the_vertical_part_of_their_rotation() -> None:
    centre = np.array([0.05, 0.0, 0.02])
    A = np.eye(4)
    A[:3, :3] = Rotation.from_euler("xz", [90.0, 10.0], degrees=True).as_matrix()  # lying on its side
    A[:3, 3] = (0.5, -0.1, 0.8)
    B = np.eye(4)
    B[:3, :3] = Rotation.from_euler("z", 60.0, degrees=True).as_matrix() @ A[:3, :3]
    B[:3, 3] = (0.45, 0.05, 0.9)  # higher: the move stays in the table plane
    M = planar_move_between(A, B, centre)
    np.testing.assert_allclose(M[:3, :3], B[:3, :3] @ A[:3, :3].T, atol=1e-12)  # a turn about z alone
    c_moved = M[:3, :3] @ (A[:3, :3] @ centre + A[:3, 3]) + M[:3, 3]
    c_to = B[:3, :3] @ centre + B[:3, 3]
    np.testing.assert_allclose(c_moved[:2], c_to[:2], atol=1e-12)
    np.testing.assert_allclose(c_moved[2], (A[:3, :3] @ centre + A[:3, 3])[2], atol=1e-12)
    # A tilt between them is left out: only its turn about z is kept.
    C = B.copy()
    C[:3, :3] = Rotation.from_euler("x", 20.0, degrees=True).as_matrix() @ B[:3, :3]
    np.testing.assert_allclose(planar_move_between(A, C, centre)[2], [0.0, 0.0, 1.0, 0.0], atol=1e-12)


def test_the_table_top_is_read_from_the_robot_and_holds_points_inside_its_margin() -> None:
    table = TableTop.from_robot(RobotModel.default())
    assert abs(table.centre[2] + 0.02 - TABLE_HEIGHT) < 1e-9  # a 4 cm slab under the top face
    front = TABLE_FRONT_X
    assert table.holds(np.array([[front + 0.06, 0.0, TABLE_HEIGHT]]), 0.05)
    assert not table.holds(np.array([[front + 0.06, 0.0, TABLE_HEIGHT], [front + 0.04, 0.0, TABLE_HEIGHT]]), 0.05)
    assert not table.holds(np.array([[front - 0.10, 0.0, TABLE_HEIGHT]]), 0.0)  # in front of the table: the robot


@pytest.fixture(scope="module")
def pipeline() -> RegraspPipeline:
    return RegraspPipeline(RobotModel.default(), "spray_bottle", PipelineConfig())


def _lying_bottle(pipeline: RegraspPipeline) -> Perceived:
    """Novel spray bottle 26 where trial 26 @ +45 deg saw it settled, its body toward the functional hand: every
    grasp the supportive arm reaches lies near the neck, its hand overlapping the functional hand (ground-truth
    shape, so that the test does not depend on the registration)."""
    inst = generate_instance("spray_bottle", 26)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_matrix([[0.7398, -0.0417, -0.6715], [0.6708, -0.0317, 0.741],
                                      [-0.0522, -0.9986, 0.0045]]).as_matrix()
    T[:3, 3] = (0.5652, -0.0735, 0.7888)
    points = np.asarray(trimesh.sample.sample_surface_even(inst.mesh, 3000, seed=0)[0])
    return Perceived(None, None, inst.mesh, T, inst.T_obj_functional @ pipeline._aim,
                     object_spheres(inst.mesh), points, "network")


@pytest.fixture(scope="module")
def moved(pipeline: RegraspPipeline) -> tuple[Perceived, RepositionPlan, StageTimer]:
    bottle = _lying_bottle(pipeline)
    with pytest.raises(NoSupportGraspError, match="overlapping"):
        pipeline.plan_initial(bottle, rng=np.random.default_rng(0), timer=StageTimer())
    timer = StageTimer()
    return bottle, pipeline.plan_reposition(bottle, rng=np.random.default_rng(0), timer=timer), timer


def test_a_bottle_lying_toward_the_functional_hand_is_moved_where_the_regrasp_can_be_planned(
        pipeline: RegraspPipeline, moved: tuple[Perceived, RepositionPlan, StageTimer]) -> None:
    bottle, move, timer = moved
    M, T0 = move.T_move, bottle.T_world_obj
    cfg, world = RepositionConfig(), pipeline.world
    # A rigid motion of the table plane: a turn about the vertical, heights kept, the object over the table.
    np.testing.assert_allclose(M[2], [0.0, 0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(move.T_world_obj_place, M @ T0, atol=1e-12)
    moved = bottle.model_points @ move.T_world_obj_place[:3, :3].T + move.T_world_obj_place[:3, 3]
    assert TableTop.from_robot(pipeline.robot).holds(moved, cfg.table_margin)
    # Its functional grasp turned away from the supportive shoulder.
    shoulder = world.support_shoulder[:2]
    f0, f1 = (T0 @ bottle.T_obj_functional)[:2, 3], (M @ T0 @ bottle.T_obj_functional)[:2, 3]
    assert np.linalg.norm(f1 - shoulder) - np.linalg.norm(f0 - shoulder) >= cfg.min_gain
    # The arm's joints put the hand at the grasp on the table, and holding the moved object lift above its place.
    T_grasp = T0 @ move.grasp.T_obj_grasp
    fk = world.grasp_poses(world.support_side, np.stack([move.q_grasp, move.q_above]))
    np.testing.assert_allclose(fk[0][:3, 3], T_grasp[:3, 3], atol=2e-3)
    above = M @ T_grasp
    above[2, 3] += cfg.lift
    np.testing.assert_allclose(fk[1][:3, 3], above[:3, 3], atol=2e-3)
    # There, the regrasp plans: a supportive grasp clear of the functional hand and a handover.
    moved_bottle = Perceived(None, None, bottle.mesh, move.T_world_obj_place, bottle.T_obj_functional,
                             bottle.spheres, bottle.model_points, "network")
    plan = pipeline.plan_initial(moved_bottle, rng=np.random.default_rng(1), timer=StageTimer())
    assert plan.handover.grasp is not None
    assert set(timer.seconds) <= {"supportive_grasp_sampling", "handover_pose_computation",
                                  "observation_pose_computation"}


def test_no_move_is_offered_where_every_one_would_leave_the_table(pipeline: RegraspPipeline) -> None:
    bottle = _lying_bottle(pipeline)
    narrow = RepositionConfig(table_margin=0.6)  # no point of the table is 0.6 m inside its edges across its width
    pipeline.config = PipelineConfig(reposition=narrow)
    try:
        with pytest.raises(NoSupportGraspError, match="off the table"):
            pipeline.plan_reposition(bottle, rng=np.random.default_rng(0), timer=StageTimer())
    finally:
        pipeline.config = PipelineConfig()


def test_the_top_view_of_a_move_shows_the_object_where_it_lay_and_where_it_is_set_down(
        pipeline: RegraspPipeline, moved: tuple[Perceived, RepositionPlan, StageTimer]) -> None:
    bottle, move, _ = moved
    img = np.asarray(draw_reposition(move, bottle.T_world_obj, bottle.T_obj_functional, bottle.model_points,
                                     pipeline.table_top, pipeline.world.support_shoulder, size=300))
    assert img.shape == (300, 300, 3)
    colours = {tuple(int(c) for c in px) for px in img.reshape(-1, 3)}
    # Where it lay, where it is set down, the functional grasp, the grasp.
    assert {(170, 170, 170), (60, 110, 220), (210, 60, 50), (40, 170, 60)} <= colours
    # The set-down points lie where the move puts them: x up the picture, y to its left.
    blue = np.argwhere(np.all(img == (60, 110, 220), axis=2)).mean(axis=0)  # (row, column)
    grey = np.argwhere(np.all(img == (170, 170, 170), axis=2)).mean(axis=0)
    c0 = (bottle.T_world_obj[:3, :3] @ bottle.model_points.mean(axis=0) + bottle.T_world_obj[:3, 3])[:2]
    c1 = (move.T_world_obj_place[:3, :3] @ bottle.model_points.mean(axis=0) + move.T_world_obj_place[:3, 3])[:2]
    if abs(c1[0] - c0[0]) > 0.02:
        assert np.sign(blue[0] - grey[0]) == -np.sign(c1[0] - c0[0])
    if abs(c1[1] - c0[1]) > 0.02:
        assert np.sign(blue[1] - grey[1]) == -np.sign(c1[1] - c0[1])


def test_in_the_simulator_the_agent_sets_the_bottle_down_where_the_move_puts_it(pipeline: RegraspPipeline) -> None:
    """The move executed in MuJoCo: the supportive hand takes the bottle by its neck, measures it in hand, sets it
    down turned, lets go and goes home; the bottle then lies near the planned place, and the regrasp plans there."""
    from regrasp.episode.agent import AgentFailure, AgentRun, RegraspAgent
    from regrasp.episode.simrobot import SimRobot
    from regrasp.episode.trial import _place_stably
    from regrasp.planning.feasibility import WorldConfig
    from regrasp.sim.world import SimWorld

    bottle = _lying_bottle(pipeline)
    inst = generate_instance("spray_bottle", 26)
    world = SimWorld.build(pipeline.robot, inst, bottle.T_world_obj)
    try:
        T_rest = _place_stably(world, bottle.T_world_obj)
        seen = Perceived(None, None, bottle.mesh, T_rest, bottle.T_obj_functional,  # type: ignore[arg-type]
                         bottle.spheres, bottle.model_points, "network")
        io = SimRobot(world, pipeline.robot, closed_posture=pipeline.world.hand_qpos,
                      closed_fraction=WorldConfig().support_closure)
        agent, run = RegraspAgent(pipeline), AgentRun()
        agent._run = run
        cause = AgentFailure("no_support_grasp", "supportive grasps: each hand overlapping the functional hand")
        agent._reposition(io, run, seen, cause, np.random.default_rng(0))
        assert len(run.moves) == 1 and run.retries == 1
        move = run.moves[0][1]
        T_now = world.T_world_obj_true()
        c = bottle.model_points.mean(axis=0)
        placed = move.T_world_obj_place[:3, :3] @ c + move.T_world_obj_place[:3, 3]
        now = T_now[:3, :3] @ c + T_now[:3, 3]
        assert np.linalg.norm((now - placed)[:2]) < 0.05, (now, placed)  # where the move put it, on the table
        assert abs(now[2] - (T_rest[:3, :3] @ c + T_rest[:3, 3])[2]) < 0.02
        turn = np.degrees(np.arccos(np.clip((np.trace(move.T_world_obj_place[:3, :3].T @ T_now[:3, :3]) - 1) / 2,
                                            -1.0, 1.0)))
        assert turn < 30.0, turn
        np.testing.assert_allclose(io.joint_positions(pipeline.world.support_side),
                                   pipeline.world.home[pipeline.world.support_side], atol=0.05)  # let go, home
        moved = Perceived(None, None, bottle.mesh, T_now, bottle.T_obj_functional,  # type: ignore[arg-type]
                          bottle.spheres, bottle.model_points, "network")
        pipeline.plan_initial(moved, rng=np.random.default_rng(2), timer=StageTimer())
    finally:
        world.close()
