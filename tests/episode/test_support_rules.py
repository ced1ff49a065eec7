"""The pipeline's per-category supportive sampler rules: a watering can is held by its body, not by a thin part."""

from __future__ import annotations

import numpy as np

from regrasp.episode.pipeline import SUPPORT_RULES
from regrasp.grasping.support import SupportSamplerConfig, sample_support_grasps
from regrasp.objects import generate_instance
from regrasp.planning.scene import make_scene


def test_watering_can_grasps_leave_the_handle_and_spout_to_the_fallback() -> None:
    """On a lying novel can whose sampler, unruled, offers grasps across its 2-3 cm handle or spout (of 87 evaluation
    trials, first supportive grasps on such parts lifted the can in 10 of 22, on its body in 50 of 65), the can's
    rules keep every grasp at least min_part_width wide while the body offers grasps."""
    rules = SUPPORT_RULES["watering_can"]
    assert rules["min_part_width"] >= 0.035
    inst = generate_instance("watering_can", 3)
    scene = make_scene(inst.mesh, inst.T_obj_functional, 45.0, np.random.default_rng(0), name=inst.id)
    loose = sample_support_grasps(inst.mesh, scene.T_world_obj, rng=np.random.default_rng(1),
                                  config=SupportSamplerConfig())
    assert any(g.width < 0.035 for g in loose.grasps)
    ruled = sample_support_grasps(inst.mesh, scene.T_world_obj, rng=np.random.default_rng(1),
                                  config=SupportSamplerConfig(**rules))
    assert ruled.grasps and all(g.width >= rules["min_part_width"] for g in ruled.grasps)
