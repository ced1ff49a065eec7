"""The perception benchmark's pieces that need no rendered trial: its metrics and the previous path's lookup."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp.bench import perceive
from regrasp.bench.cli import BENCHMARKS
from regrasp.perception.consistency import nearest_reading


def test_registered_and_configurable():
    assert BENCHMARKS["perceive"] == "regrasp.bench.perceive"
    cfg = perceive.Config()
    assert cfg.repeats >= 1 and cfg.compare and perceive.DESCRIPTION


def test_angle_is_the_geodesic_distance():
    A = Rotation.from_rotvec([0.1, -0.3, 0.2]).as_matrix()
    B = A @ Rotation.from_rotvec(np.radians(37.0) * np.array([0.0, 0.6, 0.8])).as_matrix()
    assert abs(perceive._angle_deg(A, B) - 37.0) < 1e-9
    assert perceive._angle_deg(A, A) < 1e-9


def test_previous_lookup_matches_the_gathered_one():
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.5, 1.5, size=(30, 40)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.4] = 0.0
    v, u = rng.integers(0, 30, 200), rng.integers(0, 40, 200)
    np.testing.assert_array_equal(perceive._filtered_nearest_reading(depth, v, u), nearest_reading(depth, v, u))


def test_summary_counts_turn_errors_and_takes_medians():
    rows = [{"seconds": {"total": t}, "functional_mm": mm, "functional_deg": deg, "turn_error": deg > 45}
            for t, mm, deg in ((1.0, 5.0, 3.0), (2.0, 9.0, 7.0), (4.0, 200.0, 170.0))]
    s = perceive._summary(rows)
    assert s["median_s"]["total"] == 2.0 and abs(s["mean_s"]["total"] - 7.0 / 3.0) < 1e-12
    assert s["turn_errors"] == 1 and s["frames"] == 3
    assert s["functional_mm_median"] == 9.0 and s["functional_mm_median_right_turn"] == 7.0
    assert s["functional_deg_median_right_turn"] == 5.0
