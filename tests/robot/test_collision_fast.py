"""The fast collision path against the reference refinement: the same clearances, the same verdicts."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from regrasp.errors import ShapeError, UnknownNameError
from regrasp.robot.collision import CollisionModel, never_colliding_pairs
from regrasp.robot.kinematics import ArmKinematics

MODEL = mujoco.MjModel.from_xml_path(str(Path(__file__).with_name("test_dual_arm.xml")))
#: The exact stage minimises by ternary search (to ~1e-7 of a segment): both paths agree to its precision.
TOL = 1e-7


@pytest.fixture(scope="module")
def arms() -> dict[str, ArmKinematics]:
    return {s: ArmKinematics.from_mujoco(MODEL, [f"{s}_j{i}" for i in range(1, 8)], f"{s}_tip") for s in "lr"}


@pytest.fixture(scope="module")
def model(arms) -> CollisionModel:
    disabled = never_colliding_pairs(MODEL, arms, np.random.default_rng(5), samples=200)
    return CollisionModel.from_mujoco(MODEL, arms, tolerance=0.004, voxel_size=0.01, disabled_pairs=disabled)


def _configurations(arms, model: CollisionModel, seed: int) -> dict[str, np.ndarray]:
    """Random configurations, plus near-contact ones: bisected between a free and a colliding one to < 0.1 mm."""
    rng = np.random.default_rng(seed)
    q = {s: k.random_configurations(600, rng) for s, k in arms.items()}
    c = model.check_reference(q).clearance
    free, hit = np.flatnonzero(c > 0.0), np.flatnonzero(c < 0.0)
    assert len(free) > 20 and len(hit) > 20  # both kinds, or the comparison is empty
    n = min(len(free), len(hit), 150)
    lo = {s: q[s][free[:n]] for s in q}
    hi = {s: q[s][hit[:n]] for s in q}
    t_lo, t_hi = np.zeros(n), np.ones(n)
    for _ in range(30):  # along the joint-space segment free -> colliding, to the first contact found
        t = 0.5 * (t_lo + t_hi)
        mid = {s: lo[s] + t[:, None] * (hi[s] - lo[s]) for s in q}
        bad = model.check_reference(mid).clearance < 0.0
        t_hi, t_lo = np.where(bad, t, t_hi), np.where(bad, t_lo, t)
    near = [{s: lo[s] + t[:, None] * (hi[s] - lo[s]) for s in q} for t in (t_lo, t_hi)]
    return {s: np.concatenate([q[s], near[0][s], near[1][s]]) for s in q}


def test_fast_clearances_equal_the_reference_on_random_and_near_contact_configurations(arms, model):
    q = _configurations(arms, model, 1)
    ref = model.check_reference(q)
    fast = model.check(q)
    near = np.abs(ref.clearance) < 1e-4
    assert near.sum() >= 100  # the bisected ones sit at contact
    np.testing.assert_allclose(fast.clearance, ref.clearance, rtol=0, atol=TOL)
    decided = np.abs(ref.clearance) > TOL
    assert np.array_equal(fast.colliding[decided], ref.colliding[decided])
    # Batch sizes do not matter: one configuration at a time gives the same.
    one = np.array([model.check({s: q[s][i: i + 1] for s in q}).clearance[0] for i in range(0, len(ref.clearance), 37)])
    np.testing.assert_allclose(one, ref.clearance[::37], rtol=0, atol=TOL)


@pytest.mark.parametrize("floor", [0.0, 0.01, -0.003, 0.05])
def test_a_floor_keeps_every_verdict(arms, model, floor):
    q = _configurations(arms, model, 2)
    ref = model.check_reference(q).clearance
    fast = model.check(q, floor=floor).clearance
    decided = np.abs(ref - floor) > TOL
    assert np.array_equal((fast >= floor)[decided], (ref >= floor)[decided])
    # Below the floor the value lies between the reference's and the floor.
    below = decided & (ref < floor)
    assert np.all(fast[below] >= ref[below] - TOL) and np.all(fast[below] < floor)


def test_fast_path_without_the_exact_stage_with_an_attached_sphere_and_a_point_cloud(arms, model):
    rng = np.random.default_rng(3)
    cloud = rng.uniform([0.3, -0.4, 0.2], [0.7, 0.4, 0.6], (400, 3))
    variants = {
        "spheres only": replace(model, narrowphase=False),
        "attached sphere": model.with_attached_sphere("l", [0.0, 0.0, 0.08], 0.05),
        "point cloud": model.with_points(cloud),
    }
    for name, m in variants.items():
        q = _configurations(arms, m, 4)
        ref = m.check_reference(q).clearance
        np.testing.assert_allclose(m.check(q).clearance, ref, rtol=0, atol=TOL, err_msg=name)
        ver = m.check(q, floor=0.0).clearance
        decided = np.abs(ref) > TOL
        assert np.array_equal((ver >= 0)[decided], (ref >= 0)[decided]), name


def test_fast_check_refines_fewer_candidates_than_the_reference(arms, model, monkeypatch):
    q = _configurations(arms, model, 5)
    counts = {"ref": 0, "fast": 0}
    ref_pairs, fast_pairs = CollisionModel._cluster_pairs, CollisionModel._fine_pairs

    def count_ref(self, *a):
        out = ref_pairs(self, *a)
        counts["ref"] += len(out)
        return out

    def count_fast(self, *a):
        out = fast_pairs(self, *a)
        counts["fast"] += len(out)
        return out

    monkeypatch.setattr(CollisionModel, "_cluster_pairs", count_ref)
    monkeypatch.setattr(CollisionModel, "_fine_pairs", count_fast)
    model.check_reference(q)
    model.check(q)
    assert 0 < counts["fast"] < counts["ref"]


@pytest.mark.parametrize("still", ["l", "r"])
def test_an_arm_held_still_gives_the_row_by_row_results(arms, model, still):
    # The still arm's frames and link bounds are computed once for the batch; checked one row at a time
    # (B = 1, nothing shared) every clearance is the same to the bit, every floor verdict the same.
    q = _configurations(arms, model, 11)
    moving = "r" if still == "l" else "l"
    rng = np.random.default_rng(3)
    for pose in q[still][rng.choice(len(q[still]), 4, replace=False)]:
        batch = {moving: q[moving][:120], still: np.repeat(pose[None], 120, axis=0)}
        res = model.check(batch)
        assert model._frames(batch)[list(model.arm_names).index(still)].strides[0] == 0  # the shared path ran
        rows = np.array([model.check({s: v[i:i + 1] for s, v in batch.items()}).clearance[0] for i in range(120)])
        np.testing.assert_array_equal(res.clearance, rows)
        np.testing.assert_allclose(res.clearance, model.check_reference(batch).clearance, atol=TOL)
        for floor in (0.0, 0.01):
            fast = model.check(batch, floor=floor).clearance >= floor
            one = np.array([model.check({s: v[i:i + 1] for s, v in batch.items()}, floor=floor).clearance[0]
                            for i in range(120)]) >= floor
            np.testing.assert_array_equal(fast, one)
        # Frames given by the caller (as the motion planner passes them) give the same results.
        frames = {s: arms[s].link_frames(v) for s, v in batch.items()}
        np.testing.assert_array_equal(model.check(batch, link_frames=frames).clearance, res.clearance)


def test_given_frames_of_the_wrong_shape_raise(arms, model):
    q = {s: k.random_configurations(3, np.random.default_rng(0)) for s, k in arms.items()}
    frames = {s: arms[s].link_frames(v) for s, v in q.items()}
    frames["l"] = frames["l"][:2]
    with pytest.raises(ShapeError):
        model.check(q, link_frames=frames)
    with pytest.raises(UnknownNameError):
        model.check(q, link_frames={"l": frames["l"]})
