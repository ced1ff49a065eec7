"""The planning benchmark's scene filter and settled-pose cache (regrasp.bench.plan)."""

from __future__ import annotations

import numpy as np
import pytest

from regrasp.bench import plan as bench_plan
from regrasp.errors import ConfigError


def test_scene_filter_parses_instance_at_yaw():
    assert bench_plan._scene_filter("") is None
    assert bench_plan._scene_filter("19@0, 29@-45,3@45.0") == {(19, 0), (29, -45), (3, 45)}
    for bad in ("19", "a@0", "19@x"):
        with pytest.raises(ConfigError):
            bench_plan._scene_filter(bad)


def test_rest_cache_is_read_instead_of_simulating(tmp_path, monkeypatch):
    """Scenes in the cache plan from its pose (no simulation); the others are simulated and written to it."""
    from regrasp.objects import get_category
    from regrasp.planning.scene import make_scene

    inst = get_category("spray_bottle").generate(0)
    yaw = 0.0
    scene = make_scene(inst.mesh, inst.T_obj_functional, yaw, np.random.default_rng([0, 0, 0]), name=inst.id)
    cache = tmp_path / "rest.npz"
    np.savez(cache, **{bench_plan._cache_key(inst.id, yaw, 0): scene.T_world_obj})
    simulated: list[str] = []

    def fake_rest(robot, instance, T):
        simulated.append(instance.id)
        return T

    monkeypatch.setattr(bench_plan, "_resting_pose", fake_rest)
    cfg = bench_plan.Config(category="spray_bottle", instances=1, rest=True, rest_cache=str(cache), scenes="0@0,0@45",
                            retry="none")
    out = bench_plan.run(cfg)
    assert [(r["yaw_deg"]) for r in out["scenes"]] == [0.0, 45.0]
    assert out["rest_cached"] == 1 and simulated == [inst.id]  # 0@0 read, 0@45 simulated
    with np.load(cache) as data:
        assert sorted(data.files) == sorted(bench_plan._cache_key(inst.id, y, 0) for y in (0.0, 45.0))


def test_handover_retry_runs_the_search_once_more_with_more_transforms(monkeypatch):
    """As the pipeline's: a search without a feasible candidate is repeated with retry_factor times the transforms."""
    from regrasp.errors import NoFeasibleHandoverError
    from regrasp.planning import handover
    from regrasp.planning.handover import HandoverConfig

    seen: list[tuple[int, int]] = []

    def fake(world, T, grasps, T_f, spheres, *, rng, config):
        seen.append((config.samples_per_grasp, config.min_candidates))
        if len(seen) == 1:
            raise NoFeasibleHandoverError("handover pose", expected="a candidate", got="none")
        return "plan"

    monkeypatch.setattr(handover, "plan_handover", fake)
    cfg = HandoverConfig(samples_per_grasp=10, min_candidates=30)
    rng = np.random.default_rng(0)
    assert bench_plan._handover(None, np.eye(4), [], np.eye(4), None, rng=rng, config=cfg, retry_factor=4) == "plan"
    assert seen == [(10, 30), (40, 120)]
    seen.clear()
    with pytest.raises(NoFeasibleHandoverError):
        bench_plan._handover(None, np.eye(4), [], np.eye(4), None, rng=rng, config=cfg, retry_factor=1)
    assert seen == [(10, 30)]


def test_resample_plans_a_failed_scene_again_from_a_fresh_stream(monkeypatch):
    """A scene whose first attempt fails is planned again (up to --resample times); the row says which attempt."""
    from types import SimpleNamespace

    from regrasp.errors import NoSupportGraspError
    from regrasp.grasping import support

    real = support.sample_support_grasps
    calls: list[np.random.Generator] = []

    def flaky(*args, rng, **kwargs):
        calls.append(rng)
        if len(calls) == 1:  # the first attempt finds nothing
            err = NoSupportGraspError("supportive grasp sampling", expected="a grasp", got="none")
            err.result = SimpleNamespace(counts={"selected": 0})  # type: ignore[attr-defined]
            raise err
        return real(*args, rng=rng, **kwargs)

    monkeypatch.setattr(support, "sample_support_grasps", flaky)
    base = dict(category="spray_bottle", instances=1, scenes="0@0", retry="none")
    out = bench_plan.run(bench_plan.Config(**base, resample=0))
    assert out["feasible_rate"] == 0.0 and out["scenes"][0]["failure"].startswith("NoSupportGraspError")
    calls.clear()
    out = bench_plan.run(bench_plan.Config(**base, resample=2))
    row = out["scenes"][0]
    assert row["feasible"] and row["resampled"] == 1 and "failure" not in row
    assert row["first_failure"].startswith("NoSupportGraspError") and row["failed_attempts_cpu_s"] >= 0.0
    assert out["feasible_rate"] == 1.0 and out["first_attempt_feasible_rate"] == 0.0
    assert out["n_resampled_feasible"] == 1
    assert len(calls) == 2 and calls[1] is not calls[0]  # the second attempt draws from a stream of its own


def test_retry_plan_resamples_too(monkeypatch):
    """The second plan (after a grasp that closed on nothing) gets the same fresh streams as the first."""
    from types import SimpleNamespace

    from regrasp.errors import NoSupportGraspError
    from regrasp.grasping import support
    from regrasp.grasping.grasp import Grasp

    streams: list[np.random.Generator] = []

    def flaky(*args, rng, **kwargs):
        streams.append(rng)
        if len(streams) == 1:
            raise NoSupportGraspError("supportive grasp sampling", expected="a grasp", got="none")
        far = np.eye(4)
        far[0, 3] = 0.1
        return SimpleNamespace(grasps=[Grasp(np.eye(4)), Grasp(far)])

    handed: list[list[Grasp]] = []
    monkeypatch.setattr(support, "sample_support_grasps", flaky)
    monkeypatch.setattr(bench_plan, "_handover", lambda *a, **k: handed.append(a[2]))
    scene = SimpleNamespace(T_world_obj=np.eye(4))
    inst = SimpleNamespace(T_obj_functional=np.eye(4))
    rng = np.random.default_rng(0)
    args = ("filter", None, None, scene, inst, None, np.eye(4), None, np.zeros(3), None, rng)
    out = bench_plan._retry(*args, resample_keys=((0, 1, 2, 4, 1),))
    assert out["retry_feasible"] and out["retry_resampled"] == 1
    assert streams[0] is rng and streams[1] is not rng
    assert [g.T_obj_grasp[0, 3] for g in handed[0]] == [0.1]  # the failed grasp's neighbourhood left out
    streams.clear()
    out = bench_plan._retry(*args)
    assert not out["retry_feasible"] and out["retry_failure"].startswith("NoSupportGraspError")
