"""The supportive arm's reachability test for the grasp sampler: agreement with IK and the collision model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp.errors import NoSupportGraspError
from regrasp.grasping.grasp import Grasp
from regrasp.grasping.support import sample_support_grasps
from regrasp.objects import get_category
from regrasp.planning.feasibility import PlanningWorld, object_spheres
from regrasp.planning.handover import (
    INITIAL_IK,
    HandoverConfig,
    _pose_features,
    matched_picks,
    plan_handover,
    pose_pool,
)
from regrasp.planning.scene import make_scene
from regrasp.planning.support_reach import SupportReach
from regrasp.robot.mjcf_builder import TABLE_HEIGHT
from regrasp.robot.model import RobotModel


@pytest.fixture(scope="module")
def world() -> PlanningWorld:
    return PlanningWorld.for_robot(RobotModel.default())


def _poses(n: int, centre: tuple[float, float, float], seed: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = centre
    return T


def test_hand_clear_agrees_with_the_collision_model(world):
    """Where the arm reaches a grasp and the full (exact) collision check finds it clear, the hand test clears
    it too; a hand inside the table is never clear; one high above the table always is."""
    reach = SupportReach(world)
    reach._tips = np.zeros((1, 3))  # the planning posture's spheres alone (the open fingertips: below)
    rng = np.random.default_rng(0)
    T = _poses(160, (0.42, 0.06, TABLE_HEIGHT + 0.06), seed=1)
    ik = world.solve(world.support_side, T, rng=rng, config=INITIAL_IK)
    home = np.repeat(world.home[world.functional_side][None], int(ik.success.sum()), axis=0)
    clear = world.arm_clearance(ik.q[ik.success], home) >= 0.0
    hand = reach.hand_clear(T)
    assert np.all(hand[ik.success][clear])  # no reachable, collision-free grasp is refused
    assert np.count_nonzero(~hand) >= 20  # random orientations 6 cm above the table: many hands in it
    sunk = T.copy()
    sunk[:, 2, 3] = TABLE_HEIGHT - 0.02  # the grasp centre inside the table top
    assert not np.any(reach.hand_clear(sunk))
    high = T.copy()
    high[:, :3, 3] = (0.45, 0.0, TABLE_HEIGHT + 0.45)
    assert np.all(reach.hand_clear(high))


def test_the_open_hands_fingertips_must_clear_the_table(world):
    """A top grasp (approach straight down) whose open fingertips, 5.2 cm past the grasp centre, would reach more
    than TIP_DEPTH into the table is not clear, though the planning posture's spheres are; higher up it is."""
    from regrasp.planning.support_reach import TIP_DEPTH, open_fingertips

    tips = open_fingertips(world, world.support_side)
    assert tips.shape == (3, 3) and np.all(tips[:, 2] > 0.04)  # past the grasp centre along the approach
    assert np.ptp(tips[:, 0]) > 0.15  # opened wide: the single finger opposite the two
    reach = SupportReach(world)
    spheres_only = SupportReach(world)
    spheres_only._tips = np.zeros((1, 3))
    T = np.tile(np.eye(4), (2, 1, 1))
    T[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (+z of the grasp) straight down
    depth = float(tips[:, 2].max())
    T[0, :3, 3] = (0.45, 0.05, TABLE_HEIGHT + depth - TIP_DEPTH - 0.003)  # fingertips 13 mm into the table
    T[1, :3, 3] = (0.45, 0.05, TABLE_HEIGHT + depth + 0.01)  # 1 cm above it
    assert spheres_only.hand_clear(T).tolist() == [True, True]
    assert reach.hand_clear(T).tolist() == [False, True]


def test_reachable_is_certain(world):
    """A grasp found reachable has an IK solution with both arms clear (the test's IK may miss, never lie)."""
    reach = SupportReach(world)
    rng = np.random.default_rng(2)
    T = _poses(96, (0.40, 0.10, TABLE_HEIGHT + 0.10), seed=3)
    ok = reach.reachable(T, rng=rng)
    assert 5 <= ok.sum() < len(T)
    ik = world.solve(world.support_side, T[ok], rng=rng, config=INITIAL_IK)
    assert np.all(ik.success)
    home = np.repeat(world.home[world.functional_side][None], int(ok.sum()), axis=0)
    assert np.all(world.arm_clearance(ik.q, home) >= 0.0)
    far = T.copy()
    far[:, 0, 3] += 1.5  # out of reach
    assert not np.any(reach.reachable(far, rng=rng))


def test_hands_apart_sees_the_functional_hand(world):
    F = np.eye(4)
    F[:3, 3] = (0.45, -0.05, 1.05)
    reach = SupportReach(world, T_world_functional=F)
    same = F[None].copy()
    away = F[None].copy()
    away[0, 1, 3] += 0.6
    assert not reach.hands_apart(same)[0]
    assert reach.hands_apart(away)[0]
    # Without a functional grasp nothing is in the way.
    assert SupportReach(world).hands_apart(same)[0]
    assert reach.reachable(same, rng=np.random.default_rng(0))[0] == np.False_


def test_hand_free_is_clear_and_apart(world):
    """The sampler's image-stage test: clear of the table and robot, and of the functional hand."""
    F = np.eye(4)
    F[:3, 3] = (0.45, -0.05, TABLE_HEIGHT + 0.10)
    reach = SupportReach(world, T_world_functional=F)
    T = _poses(64, (0.45, -0.05, TABLE_HEIGHT + 0.08), seed=5)
    T[::2, 1, 3] += 0.4  # half of them far from the functional hand
    free = reach.hand_free(T)
    assert np.array_equal(free, reach.hand_clear(T) & reach.hands_apart(T))
    assert free.any() and not free.all()
    assert not reach.hand_free(F[None])[0]


def test_sampler_takes_reachable_grasps_first(world):
    """With the arm's test, the sampler's set starts with grasps the arm reaches (one turn at least)."""
    inst = get_category("mug").generate(1)
    rng = np.random.default_rng(0)
    scene = make_scene(inst.mesh, inst.T_obj_functional, 0.0, rng)
    reach = SupportReach(world, T_world_functional=scene.T_world_functional)
    result = sample_support_grasps(inst.mesh, scene.T_world_obj, rng=rng, table_z=TABLE_HEIGHT,
                                   reference_world=world.support_shoulder, reach=reach)
    flags = np.array([max(result.grasps[i].info["reachable"], result.grasps[i + 1].info["reachable"])
                      for i in range(0, len(result.grasps), 2)])
    assert flags[0] == 1.0 and result.counts["reachable"] >= 1
    first_other = np.flatnonzero(flags < 1.0)
    if len(first_other):  # fill-ups only after every reachable one, and only up to the minimum
        assert np.all(flags[first_other[0]:] < 1.0)
        assert len(flags) <= max(10, first_other[0])
    T = scene.T_world_obj @ np.stack([g.T_obj_grasp for g in result.grasps])
    reached = np.array([g.info["reachable"] == 1.0 for g in result.grasps])
    ik = world.solve(world.support_side, T[reached], rng=rng, config=INITIAL_IK)
    assert np.all(ik.success)


def test_handover_drops_grasps_whose_hand_overlaps_the_functional_one(world):
    inst = get_category("spray_bottle").generate(1)
    rng = np.random.default_rng(0)
    scene = make_scene(inst.mesh, inst.T_obj_functional, -45.0, rng)
    on_it = Grasp(inst.T_obj_functional.copy(), 0.05, 0.9)  # the supportive hand where the functional one goes
    with pytest.raises(NoSupportGraspError, match="overlapping"):
        plan_handover(world, scene.T_world_obj, [on_it], inst.T_obj_functional, object_spheres(inst.mesh), rng=rng,
                      config=HandoverConfig(min_grasp_separation=0.0))


def test_matched_picks_pair_each_pose_with_its_nearest_partner(world):
    cfg = HandoverConfig(pool_size=6000)
    _, T_s = pose_pool(world, world.support_side, cfg)
    _, T_f = pose_pool(world, world.functional_side, cfg)
    X = np.linalg.inv(T_s[0]) @ T_f[3]  # a relative pose the pools realise exactly for (0, 3)
    pick, mate = matched_picks(T_s, X, T_f, 1, np.random.default_rng(0), shortlist=1)
    assert pick[0] == 0 and mate[0] == 3
    pick, mate = matched_picks(T_s, X, T_f, 8, np.random.default_rng(0))
    assert len(set(pick.tolist())) == 8  # no repeats while the shortlist is long enough
    # The picks are the well-matched ones (pose distance: position and weighted rotation matrix).
    f_from, f_to = _pose_features(T_s @ X), _pose_features(T_f)
    d_all = np.linalg.norm(f_from[:, None] - f_to[None], axis=2)
    assert np.allclose(d_all[pick, mate], d_all[pick].min(axis=1))  # each with its nearest partner
    assert d_all[pick, mate].max() <= np.sort(d_all.min(axis=1))[31] + 1e-12  # among the 4 x 8 best


def test_fallback_reach_has_the_larger_budget_and_reaches_at_least_as_much(world):
    """The sampler's fallback pass asks the same question with FALLBACK_REACH_IK: same hand test, the same
    functional grasp, and every grasp the small budget reaches it reaches too (up to the IK's own misses)."""
    from regrasp.planning.support_reach import FALLBACK_REACH_IK, REACH_IK

    F = _poses(1, (0.45, -0.1, 0.9), 3)[0]
    reach = SupportReach(world, T_world_functional=F)
    more = reach.fallback()
    assert reach.ik == REACH_IK and more.ik == FALLBACK_REACH_IK
    assert more.ik.random_seeds * more.ik.iterations_per_seed > reach.ik.random_seeds * reach.ik.iterations_per_seed
    np.testing.assert_array_equal(more.T_world_functional, F)
    assert more.tolerance == reach.tolerance
    T = _poses(40, (0.4, 0.15, TABLE_HEIGHT + 0.1), 4)
    np.testing.assert_array_equal(more.hand_free(T), reach.hand_free(T))
    rng = np.random.default_rng(0)
    small, big = reach.reachable(T, rng=rng), more.reachable(T, rng=rng)
    assert big.sum() >= small.sum() and not np.any(big & ~more.hand_free(T))


def _hand_clear_by_pose(reach: SupportReach, T: np.ndarray) -> np.ndarray:
    """The hand test one pose at a time, every cluster below the tolerance looked into (no early exits)."""
    from regrasp.planning.support_reach import TIP_DEPTH

    world, tol = reach.world, reach.tolerance
    out = np.ones(len(T), dtype=bool)
    for n, Tw in enumerate(T):
        Tb = world.T_base_world @ Tw
        R, t = Tb[:3, :3], Tb[:3, 3]
        for fld in world.collision.fields:
            tips = reach._tips @ R.T + t
            if fld.distance(tips).min() < -TIP_DEPTH:
                out[n] = False
            bound = fld.distance(reach._cluster_centres @ R.T + t) - reach._cluster_radii
            for g in np.flatnonzero(bound < -tol):
                m = reach._member_valid[g]
                d = fld.distance(reach._member_centres[g][m] @ R.T + t) - reach._member_radii[g][m]
                if d.min() < -tol:
                    out[n] = False
    return out


def test_hand_clear_is_the_per_pose_test(world):
    """Poses about a table object, many with the hand in the table: the batched test's verdicts are the per-pose
    ones (its order of tests and early exits change nothing)."""
    reach = SupportReach(world)
    T = _poses(150, (0.42, 0.06, TABLE_HEIGHT + 0.07), 11)
    got = reach.hand_clear(T)
    assert 0 < got.sum() < len(T)
    np.testing.assert_array_equal(got, _hand_clear_by_pose(reach, T))
