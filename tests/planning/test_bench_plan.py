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
