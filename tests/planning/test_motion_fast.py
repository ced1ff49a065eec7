"""Verdict-only checks of the motion planner against its full-clearance reference: same verdicts, same paths."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from regrasp.planning.feasibility import ObjectSpheres, PlanningWorld
from regrasp.planning.motion import HeldObject, MotionConfig, _Checker, check_path, plan_motion
from regrasp.robot.model import RobotModel


@pytest.fixture(scope="module")
def world() -> PlanningWorld:
    return PlanningWorld.for_robot(RobotModel.default())


def _states(world: PlanningWorld, n: int, seed: int) -> np.ndarray:
    """(n, 7) supportive-arm states around home: many near contact with the table, torso and other arm."""
    rng = np.random.default_rng(seed)
    lim = world.limits[world.support_side]
    return np.clip(world.home[world.support_side] + rng.normal(0.0, 0.6, (n, 7)), lim[:, 0], lim[:, 1])


@pytest.mark.parametrize("clearance", [0.0, 0.01])
def test_arm_clearance_with_a_floor_keeps_the_verdict(world: PlanningWorld, clearance: float) -> None:
    q = _states(world, 300, 0)
    home = np.repeat(world.home[world.functional_side][None], len(q), axis=0)
    ref = world.arm_clearance(q, home, reference=True)
    np.testing.assert_allclose(world.arm_clearance(q, home), ref, rtol=0, atol=1e-7)
    fast = world.arm_clearance(q, home, floor=clearance)
    decided = np.abs(ref - clearance) > 1e-7
    assert np.array_equal((fast >= clearance)[decided], (ref >= clearance)[decided])
    assert 0.05 < np.mean(ref < clearance) < 0.95  # both verdicts occur


def test_valid_equals_the_full_evaluation_with_a_held_object_and_an_obstacle(world: PlanningWorld) -> None:
    sup, fun = world.support_side, world.functional_side
    held = HeldObject(ObjectSpheres(np.array([[0.0, 0.0, 0.10], [0.0, 0.05, 0.12]]), np.array([0.04, 0.03])),
                      np.eye(4))
    T_obj = np.eye(4)
    T_obj[:3, 3] = world.grasp_poses(sup, world.home[sup][None])[0, :3, 3] + [0.1, 0.0, -0.1]
    obstacle = (ObjectSpheres(np.zeros((1, 3)), np.array([0.08])), T_obj)
    x = _states(world, 300, 1)
    for kw in ({"held": held}, {"obstacles_obj": obstacle}, {"held": held, "obstacles_obj": obstacle}):
        fixed = {sup: world.home[sup], fun: world.home[fun]}
        checker = _Checker(world, fixed, (sup,), ignore_hand_object=False, threshold=0.005,
                           held=kw.get("held"), obstacles_obj=kw.get("obstacles_obj"))
        checker.floors["held object with the world"] = -0.01  # a relaxed part, as after endpoint_contact
        margin = checker.evaluate(x)[1]
        ok = checker.valid(x)
        decided = np.abs(margin) > 1e-7
        assert np.array_equal(ok[decided], (margin >= 0.0)[decided]), kw
        assert 0 < ok.sum() < len(ok)


def test_rrt_connect_with_the_fast_checks_plans_the_reference_path(world: PlanningWorld) -> None:
    sup = world.support_side
    rng = np.random.default_rng(11)
    q = world.kinematics[sup].random_configurations(80, rng)
    home = np.repeat(world.home[world.functional_side][None], len(q), axis=0)
    free = q[world.arm_clearance(q, home) >= 0.01]
    cfg = MotionConfig(planner_time=5.0)
    planned = 0
    for a, b in zip(free[0::2], free[1::2]):
        start = {sup: a, world.functional_side: world.home[world.functional_side]}
        goal = {sup: b, world.functional_side: world.home[world.functional_side]}
        fast = plan_motion(world, start, goal, rng=np.random.default_rng(3), config=cfg)
        if fast.planner != "rrt_connect":
            continue
        ref = plan_motion(world, start, goal, rng=np.random.default_rng(3), config=replace(cfg, reference_checks=True))
        assert ref.planner == "rrt_connect"
        np.testing.assert_array_equal(fast.path[sup], ref.path[sup])
        # Along the path only verdicts: the reported gap is a lower bound, exact with exact_clearance.
        assert fast.min_clearance <= ref.min_clearance + 1e-7
        exact = plan_motion(world, start, goal, rng=np.random.default_rng(3), config=replace(cfg, exact_clearance=True))
        np.testing.assert_array_equal(exact.path[sup], ref.path[sup])
        assert abs(exact.min_clearance - ref.min_clearance) < 1e-7
        planned += 1
        if planned == 2:
            break
    assert planned >= 1


def test_object_clearance_equals_every_sphere_pair_and_keeps_floor_verdicts(world: PlanningWorld) -> None:
    sup, fun = world.support_side, world.functional_side
    q = _states(world, 200, 2)
    home = np.repeat(world.home[fun][None], len(q), axis=0)
    spheres = ObjectSpheres(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.08], [0.03, 0.0, 0.04]]),
                            np.array([0.04, 0.035, 0.03]))
    # Objects near the functional hand and along the supportive arm: many near its links.
    rng = np.random.default_rng(4)
    T = world.grasp_poses(sup, q)
    T[:, :3, 3] += rng.normal(0.0, 0.12, (len(q), 3))
    ref = world.object_clearance(spheres, T, q, home, reference=True)
    np.testing.assert_allclose(world.object_clearance(spheres, T, q, home), ref, rtol=0, atol=1e-12)
    for floor in (0.0, 0.02):
        fast = world.object_clearance(spheres, T, q, home, floor=floor)
        assert np.array_equal(fast >= floor, ref >= floor)
        assert 0 < np.sum(ref < floor) < len(ref)


def test_deep_collisions_keep_the_reference_clearance(world: PlanningWorld) -> None:
    # Both arms thrown about home: hands and forearms cross deep in each other, where the exact stage's
    # depth (crossing capsules: their axes' distance less both radii) lies below the spheres' gaps, so no
    # bound may prune below 0.
    sup, fun = world.support_side, world.functional_side
    rng = np.random.default_rng(7)
    q = {s: np.clip(world.home[s] + rng.normal(0.0, 0.7, (800, 7)), *world.limits[s].T) for s in (sup, fun)}
    cm = world.collision
    ref = np.concatenate([cm.check_reference({s: v[i: i + 200] for s, v in q.items()}).clearance
                          for i in range(0, 800, 200)])
    fast = np.concatenate([cm.check({s: v[i: i + 200] for s, v in q.items()}).clearance for i in range(0, 800, 200)])
    assert np.mean(ref < -0.02) > 0.2
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-7)


def test_check_path_decides_as_the_exact_clearances_do(world: PlanningWorld) -> None:
    # Random 3-row paths of the supportive arm around home, with a held object: many collide somewhere
    # along a segment. The verdict, the first bad row and the blocking part are those of the exact
    # clearances; the reported gap of a valid path is a lower bound of the exact one.
    sup, fun = world.support_side, world.functional_side
    held = HeldObject(ObjectSpheres(np.array([[0.0, 0.0, 0.10]]), np.array([0.04])), np.eye(4))
    x = _states(world, 60, 5)
    cfg = MotionConfig()
    outcomes = set()
    for i in range(0, 60, 3):
        path = {sup: x[i: i + 3], fun: np.repeat(world.home[fun][None], 3, axis=0)}
        for kw in ({}, {"held": held, "endpoint_contact": True}, {"held": held, "arms_from_start": True}):
            fast = check_path(world, path, config=cfg, **kw)
            exact = check_path(world, path, config=replace(cfg, exact_clearance=True), **kw)
            assert (fast.ok, fast.first_bad_index, fast.blocking) == (exact.ok, exact.first_bad_index, exact.blocking)
            if fast.ok:
                assert fast.min_clearance <= exact.min_clearance + 1e-9
            else:
                assert fast.min_clearance < 0.0 or kw  # below the clearance (0) unless a floor was relaxed
            outcomes.add((fast.ok, fast.first_bad_index))
    assert {True, False} <= {ok for ok, _ in outcomes} and len(outcomes) >= 3


def test_partial_shortcuts_only_shorten_the_vertex_shortcut_path(world: PlanningWorld) -> None:
    # The default shortcuts vertices only; partial_shortcuts goes on from the same path (the same seed) and
    # accepts only shorter ones: both valid, the partial one no longer in joint space.
    sup, fun = world.support_side, world.functional_side
    rng = np.random.default_rng(11)
    q = world.kinematics[sup].random_configurations(80, rng)
    home = np.repeat(world.home[fun][None], len(q), axis=0)
    free = q[world.arm_clearance(q, home) >= 0.01]
    cfg = MotionConfig(planner_time=5.0)
    planned = 0
    for a, b in zip(free[0::2], free[1::2]):
        start, goal = {sup: a, fun: world.home[fun]}, {sup: b, fun: world.home[fun]}
        fast = plan_motion(world, start, goal, rng=np.random.default_rng(3), config=cfg)
        if fast.planner != "rrt_connect":
            continue
        more = plan_motion(world, start, goal, rng=np.random.default_rng(3),
                           config=replace(cfg, partial_shortcuts=True))
        for p in (fast, more):
            np.testing.assert_array_equal(p.path[sup][[0, -1]], np.stack([a, b]))
            assert check_path(world, p.path).ok

        def length(p):  # OMPL's path length: Euclidean in joint space
            return float(np.linalg.norm(np.diff(p.path[sup], axis=0), axis=1).sum())

        assert length(more) <= length(fast) + 1e-9
        planned += 1
        if planned == 2:
            break
    assert planned >= 1
