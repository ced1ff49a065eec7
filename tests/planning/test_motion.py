"""Joint-space motions: straight where free, RRT-Connect around obstacles, re-checked finely and independently."""

from __future__ import annotations

import numpy as np
import pytest

from regrasp.errors import ConfigError, NoPathError
from regrasp.planning.feasibility import ObjectSpheres, PlanningWorld
from regrasp.planning.motion import HeldObject, MotionConfig, check_path, interpolate_path, plan_motion
from regrasp.robot.mjcf_builder import TABLE_FRONT_X, TABLE_HEIGHT
from regrasp.robot.model import RobotModel

FINE = 0.004  # rad: five times finer than the planner's default resolution


@pytest.fixture(scope="module")
def world() -> PlanningWorld:
    return PlanningWorld.for_robot(RobotModel.default())


def _dense(path: dict[str, np.ndarray], step: float) -> dict[str, np.ndarray]:
    """The path's linear interpolation with every joint moving at most ``step`` per sample (test's own)."""
    sides = list(path)
    X = np.concatenate([path[s] for s in sides], axis=1)
    out = [X[:1]]
    for a, b in zip(X[:-1], X[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    D = np.concatenate(out)
    return {s: D[:, 7 * i: 7 * i + 7] for i, s in enumerate(sides)}


def _arm_gaps(world: PlanningWorld, path: dict[str, np.ndarray]) -> np.ndarray:
    d = _dense(path, FINE)
    return world.arm_clearance(d[world.support_side], d[world.functional_side])


def _sphere_gaps(world: PlanningWorld, path: dict[str, np.ndarray], center_world: np.ndarray, radius: float):
    """Smallest gap of every arm sphere (hands included) to a ball, along the finely interpolated path."""
    d = _dense(path, FINE)
    cm = world.collision
    pos = cm.sphere_positions(d)  # (B, S, 3) base frame
    c = world.T_base_world[:3, :3] @ center_world + world.T_base_world[:3, 3]
    return (np.linalg.norm(pos - c, axis=2) - cm.sphere_radius - radius).min(axis=1)


def _free_configurations(world: PlanningWorld, count: int, seed: int, *, min_gap: float = 0.01) -> np.ndarray:
    """Random supportive-arm configurations, the functional arm at home, at least ``min_gap`` from everything."""
    rng = np.random.default_rng(seed)
    q = world.kinematics[world.support_side].random_configurations(count, rng)
    gap = world.arm_clearance(q, np.repeat(world.home[world.functional_side][None], count, axis=0))
    return q[gap >= min_gap]


def _both(world: PlanningWorld, q_support: np.ndarray, q_functional: np.ndarray | None = None) -> dict:
    f = world.home[world.functional_side] if q_functional is None else q_functional
    return {world.support_side: np.asarray(q_support, dtype=float), world.functional_side: np.asarray(f, dtype=float)}


def _tilted_pose(p: tuple[float, float, float], approach: tuple[float, float, float]) -> np.ndarray:
    z = np.asarray(approach, dtype=float)
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = p
    return T


def test_straight_motion_of_both_arms_is_straight_and_keeps_the_clearance(world: PlanningWorld) -> None:
    sup, fun = world.support_side, world.functional_side
    lim_s, lim_f = world.limits[sup], world.limits[fun]
    step = np.array([0.15, 0.1, 0.1, -0.2, 0.1, 0.1, 0.1])
    start = _both(world, world.home[sup], world.home[fun])
    goal = _both(world, np.clip(world.home[sup] + step, lim_s[:, 0], lim_s[:, 1]),
                 np.clip(world.home[fun] + step, lim_f[:, 0], lim_f[:, 1]))
    cfg = MotionConfig(clearance=0.005)
    plan = plan_motion(world, start, goal, rng=np.random.default_rng(0), config=cfg)
    assert plan.planner == "straight"
    for s in (sup, fun):
        assert plan.path[s].shape == (2, 7)
        np.testing.assert_array_equal(plan.path[s][0], start[s])
        np.testing.assert_array_equal(plan.path[s][-1], goal[s])
    fine = _arm_gaps(world, plan.path)
    assert fine.min() >= cfg.clearance
    # The reported minimum comes from the coarser samples: never below the fine one's minimum.
    assert plan.min_clearance >= fine.min() - 1e-9
    assert plan.seconds < 1.0


def test_an_object_in_the_way_makes_rrt_connect_go_round_it(world: PlanningWorld) -> None:
    sup = world.support_side
    free = _free_configurations(world, 200, seed=3, min_gap=0.02)
    T = world.grasp_poses(sup, free)
    # Two free configurations whose hands are 25-45 cm apart and whose straight segment is free.
    for i in range(len(free)):
        for j in range(i + 1, len(free)):
            dist = np.linalg.norm(T[i, :3, 3] - T[j, :3, 3])
            if 0.25 < dist < 0.45 and check_path(world, _both2(world, free[i], free[j])).ok:
                a, b = free[i], free[j]
                break
        else:
            continue
        break
    # A ball where the grasp frame passes halfway along the straight segment.
    mid = world.grasp_poses(sup, (0.5 * (a + b))[None])[0, :3, 3]
    ball = ObjectSpheres(mid[None], np.array([0.05]))
    T_world_obj = np.eye(4)
    assert not check_path(world, _both2(world, a, b), obstacles_obj=(ball, T_world_obj)).ok
    plan = plan_motion(world, _both(world, a), _both(world, b), obstacles_obj=(ball, T_world_obj),
                       rng=np.random.default_rng(1), config=MotionConfig(planner_time=5.0))
    assert plan.planner == "rrt_connect"
    assert len(plan.path[sup]) >= 3
    np.testing.assert_array_equal(plan.path[sup][0], a)
    np.testing.assert_array_equal(plan.path[sup][-1], b)
    np.testing.assert_array_equal(plan.path[world.functional_side],
                                  np.repeat(world.home[world.functional_side][None], len(plan.path[sup]), axis=0))
    assert _sphere_gaps(world, plan.path, mid, 0.05).min() >= 0.0
    assert _arm_gaps(world, plan.path).min() >= 0.0
    assert plan.min_clearance >= 0.0


def _both2(world: PlanningWorld, a: np.ndarray, b: np.ndarray) -> dict:
    return {world.support_side: np.stack([a, b]),
            world.functional_side: np.repeat(world.home[world.functional_side][None], 2, axis=0)}


def test_a_segment_through_the_static_world_is_replanned_collision_free(world: PlanningWorld) -> None:
    sup = world.support_side
    free = _free_configurations(world, 60, seed=11)
    pairs = [(free[i], free[i + 1]) for i in range(0, len(free) - 1, 2)]
    blocked = [(a, b) for a, b in pairs if _arm_gaps(world, _both2(world, a, b)).min() < -0.01]
    assert blocked, "the seed should give a pair whose straight segment hits the table or the torso"
    a, b = blocked[0]
    plan = plan_motion(world, _both(world, a), _both(world, b), rng=np.random.default_rng(2),
                       config=MotionConfig(planner_time=5.0))
    assert plan.planner == "rrt_connect"
    np.testing.assert_array_equal(plan.path[sup][0], a)
    np.testing.assert_array_equal(plan.path[sup][-1], b)
    assert _arm_gaps(world, plan.path).min() >= 0.0
    # Same seed, same path: the planner's sampling follows rng.
    again = plan_motion(world, _both(world, a), _both(world, b), rng=np.random.default_rng(2),
                        config=MotionConfig(planner_time=5.0))
    np.testing.assert_allclose(again.path[sup], plan.path[sup])


def test_invalid_start_or_goal_is_named(world: PlanningWorld) -> None:
    sup = world.support_side
    rng = np.random.default_rng(5)
    q = world.kinematics[sup].random_configurations(200, rng)
    gap = world.arm_clearance(q, np.repeat(world.home[world.functional_side][None], 200, axis=0))
    bad, good = q[np.argmin(gap)], q[np.argmax(gap)]
    assert gap.min() < 0
    with pytest.raises(NoPathError, match="start") as err:
        plan_motion(world, _both(world, bad), _both(world, good), rng=rng)
    assert f"{gap.min():.4f}" in str(err.value)  # the clearance it found
    with pytest.raises(NoPathError, match="goal"):
        plan_motion(world, _both(world, good), _both(world, bad), rng=rng)
    out = good.copy()
    out[0] = world.limits[sup][0, 1] + 0.1
    with pytest.raises(NoPathError, match="goal.*joint limits"):
        plan_motion(world, _both(world, good), _both(world, out), rng=rng)
    # A clearance the start cannot keep.
    with pytest.raises(NoPathError, match="start"):
        plan_motion(world, _both(world, good), _both(world, good), rng=rng,
                    config=MotionConfig(clearance=float(gap.max()) + 0.01))
    with pytest.raises(ConfigError):
        MotionConfig(resolution=0.0)


def test_a_held_object_swept_through_the_table_is_rejected(world: PlanningWorld) -> None:
    sup, fun = world.support_side, world.functional_side
    approach = (1.0, -0.5, -1.0)  # forward, down and across: within the supportive arm's reach over the table
    T_high = _tilted_pose((TABLE_FRONT_X + 0.15, 0.2, TABLE_HEIGHT + 0.30), approach)
    T_low = _tilted_pose((TABLE_FRONT_X + 0.15, 0.2, TABLE_HEIGHT + 0.10), approach)
    rng = np.random.default_rng(0)
    ik_high = world.solve(sup, T_high[None], rng=rng)
    ik_low = world.solve(sup, T_low[None], rng=rng, seeds=ik_high.q)
    assert ik_high.success[0] and ik_low.success[0]
    q_high, q_low = ik_high.q[0], ik_low.q[0]
    # A ball 12 cm along the approach, in front of the fingers: at the low pose it reaches into the table.
    held = HeldObject(ObjectSpheres(np.array([[0.0, 0.0, 0.12]]), np.array([0.05])), np.eye(4))
    centre_low = (T_low @ np.array([0.0, 0.0, 0.12, 1.0]))[2]
    assert centre_low - 0.05 < TABLE_HEIGHT < (T_high @ np.array([0.0, 0.0, 0.12, 1.0]))[2] - 0.05
    down_and_up = {sup: np.stack([q_high, q_low, q_high]), fun: np.repeat(world.home[fun][None], 3, axis=0)}
    without = check_path(world, down_and_up)
    assert without.ok and without.first_bad_index == -1 and without.blocking == ""
    verdict = check_path(world, down_and_up, held=held)
    assert not verdict.ok
    assert verdict.first_bad_index == 1
    assert verdict.min_clearance < 0.0
    assert verdict.blocking.startswith("held object with the world at ")  # the part, and its gap in mm
    # The same arm motion plans without the object and is refused with it (the goal puts it in the table).
    assert plan_motion(world, _both(world, q_high), _both(world, q_low), rng=rng).planner == "straight"
    with pytest.raises(NoPathError, match="goal.*held object with the world"):
        plan_motion(world, _both(world, q_high), _both(world, q_low), held=held, rng=rng)
    # The object is carried: the same check through PlanningWorld.object_clearance at the low pose agrees.
    T_obj = world.grasp_poses(sup, q_low[None]) @ held.T_grasp_obj
    assert world.object_clearance(held.spheres, T_obj, q_low[None], world.home[fun][None])[0] < 0.0


def test_endpoint_contact_lifts_an_object_off_the_table_but_no_deeper(world: PlanningWorld) -> None:
    sup, fun = world.support_side, world.functional_side
    approach = (1.0, -0.5, -1.0)
    T = np.stack([_tilted_pose((TABLE_FRONT_X + 0.15, 0.2, TABLE_HEIGHT + h), approach) for h in (0.30, 0.10, 0.07)])
    rng = np.random.default_rng(0)
    first = world.solve(sup, T[:1], rng=rng)
    ik = world.solve(sup, T, rng=rng, seeds=np.repeat(first.q, 3, axis=0))
    assert ik.success.all()
    q_high, q_low, q_lower = ik.q
    held = HeldObject(ObjectSpheres(np.array([[0.0, 0.0, 0.12]]), np.array([0.05])), np.eye(4))
    T_obj = world.grasp_poses(sup, ik.q)
    gaps = world.object_clearance(held.spheres, T_obj, ik.q, np.repeat(world.home[fun][None], 3, axis=0))
    assert gaps[0] > 0.0 > gaps[1] > gaps[2] + 0.01  # in the table at the low pose, deeper at the lower one
    with pytest.raises(NoPathError, match="start.*held object with the world.*endpoint_contact"):
        plan_motion(world, _both(world, q_low), _both(world, q_high), held=held, rng=rng)
    lift = plan_motion(world, _both(world, q_low), _both(world, q_high), held=held, endpoint_contact=True, rng=rng)
    cfg = MotionConfig()
    assert gaps[1] - cfg.contact_slack <= lift.min_clearance <= gaps[1] + 1e-9
    # Re-checked finely: the object never goes deeper than at the start, less the slack (a joint-space
    # segment between the two IK solutions dips a little: then the planner finds one that does not).
    d = _dense(lift.path, FINE)
    fine = world.object_clearance(held.spheres, world.grasp_poses(sup, d[sup]), d[sup], d[fun])
    assert fine.min() >= gaps[1] - cfg.contact_slack - 1e-3
    assert _arm_gaps(world, lift.path).min() >= 0.0
    # Through the lower pose the object goes deeper than at either end: refused even with endpoint_contact.
    rows = {sup: np.stack([q_low, q_lower, q_high]), fun: np.repeat(world.home[fun][None], 3, axis=0)}
    verdict = check_path(world, rows, held=held, endpoint_contact=True)
    assert not verdict.ok and verdict.first_bad_index == 1
    assert check_path(world, lift.path, held=held, endpoint_contact=True).ok
    without = check_path(world, lift.path, held=held)
    assert not without.ok and without.first_bad_index == 0  # the start itself is in the table


def test_the_other_hand_is_checked_against_a_held_object_unless_ignored(world: PlanningWorld) -> None:
    sup, fun = world.support_side, world.functional_side
    q = {sup: world.home[sup], fun: world.home[fun]}
    T_sup, T_fun = world.grasp_poses(sup, q[sup][None])[0], world.grasp_poses(fun, q[fun][None])[0]
    # An object carried by the supportive hand but sitting in the functional hand's grasp.
    held = HeldObject(ObjectSpheres(np.zeros((1, 3)), np.array([0.03])), np.linalg.inv(T_sup) @ T_fun)
    one = {s: q[s][None] for s in q}
    verdict = check_path(world, one, held=held)
    assert not verdict.ok and verdict.first_bad_index == 0
    assert check_path(world, one, held=held, ignore_hand_object=True).ok
    # PlanningWorld.object_clearance leaves the functional hand out too (it is the one to grasp the object).
    assert world.object_clearance(held.spheres, (T_sup @ held.T_grasp_obj)[None], one[sup], one[fun])[0] > 0.0
    # Held by the functional hand instead: its own hand is left out, the supportive one is far.
    in_fun = HeldObject(held.spheres, np.eye(4), side=fun)
    assert check_path(world, one, held=in_fun).ok


def test_no_motion_is_a_trivial_straight_plan(world: PlanningWorld) -> None:
    start = _both(world, world.home[world.support_side])
    plan = plan_motion(world, start, start, rng=np.random.default_rng(0))
    assert plan.planner == "straight" and plan.path[world.support_side].shape == (2, 7)
    assert plan.min_clearance >= 0.0


def test_interpolate_path_keeps_waypoints_and_the_step() -> None:
    rng = np.random.default_rng(4)
    path = {"left": rng.uniform(-1, 1, (4, 7)), "right": rng.uniform(-1, 1, (4, 7))}
    dense = interpolate_path(path, 0.05)
    X = np.concatenate([dense["left"], dense["right"]], axis=1)
    assert np.abs(np.diff(X, axis=0)).max() <= 0.05 + 1e-12
    for s in path:  # every waypoint is a row, in order, first and last included
        idx = [int(np.flatnonzero(np.all(np.isclose(dense[s], row), axis=1))[0]) for row in path[s]]
        assert idx[0] == 0 and idx[-1] == len(dense[s]) - 1 and idx == sorted(idx)


def test_a_segment_out_of_an_arm_contact_is_allowed_from_the_start_but_no_deeper(world: PlanningWorld) -> None:
    sup, fun = world.support_side, world.functional_side
    hs = (0.10, 0.03, 0.02)  # a top grasp's height above the table: free, fingers just in it, deeper
    T = np.stack([_tilted_pose((TABLE_FRONT_X + 0.15, 0.2, TABLE_HEIGHT + h), (0.0, 0.0, -1.0)) for h in hs])
    rng = np.random.default_rng(0)
    first = world.solve(sup, T[:1], rng=rng)
    ik = world.solve(sup, T, rng=rng, seeds=np.repeat(first.q, 3, axis=0))
    assert ik.success.all()
    q_high, q_low, q_lower = ik.q
    gaps = world.arm_clearance(ik.q, np.repeat(world.home[fun][None], 3, axis=0))
    assert gaps[0] > 0.0 > gaps[1] > gaps[2] + 0.002  # the fingers in the table at the low pose, deeper below
    up = {sup: np.stack([q_low, q_high]), fun: np.repeat(world.home[fun][None], 2, axis=0)}
    refused = check_path(world, up)
    assert not refused.ok and refused.first_bad_index == 0 and refused.blocking.startswith("arms with each other")
    assert check_path(world, up, arms_from_start=True).ok
    down = {sup: np.stack([q_low, q_lower]), fun: np.repeat(world.home[fun][None], 2, axis=0)}
    deeper = check_path(world, down, arms_from_start=True)
    assert not deeper.ok and deeper.first_bad_index == 1
    # A start that keeps the clearance is not relaxed: the same path from above is checked as usual.
    assert check_path(world, {sup: np.stack([q_high, q_low]), fun: up[fun]}, arms_from_start=True).ok is False


def test_a_motion_may_start_where_the_arm_rests_in_a_contact_but_go_no_deeper(world: PlanningWorld) -> None:
    sup, fun = world.support_side, world.functional_side
    hs = (0.10, 0.03, 0.02)  # as above: free, fingers just in the table, deeper
    T = np.stack([_tilted_pose((TABLE_FRONT_X + 0.15, 0.2, TABLE_HEIGHT + h), (0.0, 0.0, -1.0)) for h in hs])
    rng = np.random.default_rng(0)
    first = world.solve(sup, T[:1], rng=rng)
    q_high, q_low, q_lower = world.solve(sup, T, rng=rng, seeds=np.repeat(first.q, 3, axis=0)).q
    home = world.home[fun]
    with pytest.raises(NoPathError, match="motion start"):
        plan_motion(world, {sup: q_low, fun: home}, {sup: q_high, fun: home}, rng=rng)
    plan = plan_motion(world, {sup: q_low, fun: home}, {sup: q_high, fun: home}, arms_from_start=True, rng=rng)
    assert check_path(world, plan.path, arms_from_start=True).ok
    with pytest.raises(NoPathError, match="motion goal"):
        plan_motion(world, {sup: q_low, fun: home}, {sup: q_lower, fun: home}, arms_from_start=True, rng=rng)


def test_rrt_connect_counts_iterations_so_a_slower_machine_finds_the_same_path(
        world: PlanningWorld, monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    import regrasp.planning.motion as motion

    free = _free_configurations(world, 60, seed=11)
    pairs = [(free[i], free[i + 1]) for i in range(0, len(free) - 1, 2)]
    a, b = next((a, b) for a, b in pairs if _arm_gaps(world, _both2(world, a, b)).min() < -0.01)
    cfg = MotionConfig(planner_time=5.0, planner_iterations=60)
    fast = plan_motion(world, _both(world, a), _both(world, b), rng=np.random.default_rng(2), config=cfg)
    real = motion._Checker.segment_valid

    def slow(self, *args, **kwargs):  # a machine several times slower (or busy with other work)
        time.sleep(0.02)
        return real(self, *args, **kwargs)
    monkeypatch.setattr(motion._Checker, "segment_valid", slow)
    loaded = plan_motion(world, _both(world, a), _both(world, b), rng=np.random.default_rng(2), config=cfg)
    np.testing.assert_array_equal(loaded.path[world.support_side], fast.path[world.support_side])
    # One iteration cannot join the two trees around the obstacle: the failure names the budget.
    monkeypatch.setattr(motion._Checker, "segment_valid", real)
    with pytest.raises(NoPathError, match="RRT-Connect within 1 iterations"):
        plan_motion(world, _both(world, a), _both(world, b), rng=np.random.default_rng(2),
                    config=MotionConfig(planner_time=5.0, planner_iterations=1))


def test_the_allowance_out_of_a_start_contact_shrinks_away_from_the_start(world: PlanningWorld) -> None:
    # A hand with its fingers in the table may lift out of it, but not slide along the table in it: the
    # allowance is gone ARMS_START_RADIUS from the start (a hand went home through a bottle that way).
    from regrasp.planning.motion import ARMS_START_RADIUS

    sup, fun = world.support_side, world.functional_side
    ys = np.linspace(0.2, 0.05, 6)  # along the table, the fingers 1 cm in it the whole way
    T = np.stack([_tilted_pose((TABLE_FRONT_X + 0.15, y, TABLE_HEIGHT + 0.03), (0.0, 0.0, -1.0)) for y in ys])
    rng = np.random.default_rng(0)
    q = [world.solve(sup, T[:1], rng=rng).q[0]]
    for k in range(1, len(ys)):
        q.append(world.solve(sup, T[k: k + 1], rng=rng, seeds=q[-1][None]).q[0])
    q = np.stack(q)
    home = np.repeat(world.home[fun][None], len(q), axis=0)
    gaps = world.arm_clearance(q, home)
    assert np.all(gaps < 0.0)  # in the table at every pose
    assert np.max(np.abs(q[-1] - q[0])) > ARMS_START_RADIUS  # and the slide goes past the allowance
    slide = check_path(world, {sup: q, fun: home}, arms_from_start=True)
    assert not slide.ok and slide.blocking.startswith("arms with each other")
    # The first short step of the same slide, well within the radius, is still allowed.
    near = int(np.flatnonzero(np.max(np.abs(q - q[0]), axis=1) < 0.25 * ARMS_START_RADIUS)[-1])
    if near > 0 and gaps[near] >= gaps[0] - 0.001:
        assert check_path(world, {sup: q[: near + 1], fun: home[: near + 1]}, arms_from_start=True).ok


def test_endpoint_contact_at_the_start_only_refuses_a_goal_deep_in_the_object(world: PlanningWorld) -> None:
    """A hand leaving an object it released (endpoint_contact="start"): the path may start in contact, but the
    goal must lie outside the object's cover (to RELEASED_DEPTH); with both ends relaxed a goal as deep passed."""
    from regrasp.planning.motion import RELEASED_DEPTH

    sup, fun = world.support_side, world.functional_side
    q_a = world.home[sup].copy()
    q_b = q_a.copy()
    q_b[3] += 0.08  # the elbow: the hand moves a few centimetres
    p_a, p_b = (world.grasp_poses(sup, q[None])[0][:3, 3] for q in (q_a, q_b))
    assert 0.01 < np.linalg.norm(p_b - p_a) < 0.08
    # A ball in the functional hand (at home) round both grasp points of the supportive hand.
    T_fun = world.grasp_poses(fun, world.home[fun][None])[0]
    T_ball = np.eye(4)
    T_ball[:3, 3] = 0.5 * (p_a + p_b)
    held = HeldObject(ObjectSpheres(np.zeros((1, 3)), np.array([0.07])), np.linalg.inv(T_fun) @ T_ball, side=fun)
    rng = np.random.default_rng(0)
    plan_motion(world, _both(world, q_a), _both(world, q_b), held=held, endpoint_contact=True, rng=rng)
    with pytest.raises(NoPathError, match="goal.*held object with the arms"):
        plan_motion(world, _both(world, q_a), _both(world, q_b), held=held, endpoint_contact="start", rng=rng)
    rows = {sup: np.stack([q_a, q_b]), fun: np.repeat(world.home[fun][None], 2, axis=0)}
    assert check_path(world, rows, held=held, endpoint_contact=True).ok
    verdict = check_path(world, rows, held=held, endpoint_contact="start")
    assert not verdict.ok and verdict.first_bad_index == 1 and "at the goal" in verdict.blocking
    # A small ball at the start's grasp point and a goal well away from it: accepted, the goal clear of it.
    T_ball[:3, 3] = p_b
    start_only = HeldObject(ObjectSpheres(np.zeros((1, 3)), np.array([0.02])), np.linalg.inv(T_fun) @ T_ball, side=fun)
    q_c = q_b.copy()
    q_c[3] -= 0.5
    goal_row = {sup: q_c[None], fun: world.home[fun][None]}
    assert check_path(world, goal_row, held=start_only).min_clearance > -RELEASED_DEPTH
    assert not check_path(world, {sup: q_b[None], fun: world.home[fun][None]}, held=start_only).ok  # in contact
    plan = plan_motion(world, _both(world, q_b), _both(world, q_c), held=start_only, endpoint_contact="start", rng=rng)
    assert check_path(world, plan.path, held=start_only, endpoint_contact="start").ok
