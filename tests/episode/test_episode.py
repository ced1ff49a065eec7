"""The end-to-end trial (issue 7): a short episode, no ground truth in the pipeline, outcomes and CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from regrasp.episode import FAILURE_REASONS, TABLE_II_STAGES, TrialOutcome, TrialSpec
from regrasp.episode.agent import AgentConfig, AgentFailure, AgentRun, RegraspAgent
from regrasp.episode.simrobot import SimRobot
from regrasp.episode.trial import EpisodeConfig, _pipeline, load_instance, run_trial
from regrasp.planning.scene import make_scene
from regrasp.sim.world import SimWorld

_GROUND_TRUTH = ("T_world_obj_true", "trigger_angle", "trigger_fraction", "touching", "hand_contacts", "on_table",
                 "hand_object_force", "hands_force", "object_mask_true", "set_object_pose", "fix_object", "set_arm_q")


def test_the_agent_never_reads_ground_truth(monkeypatch: pytest.MonkeyPatch) -> None:
    """The pipeline and the agent run on camera frames and joint states only: every ground-truth query raises."""
    spec = TrialSpec("spray_bottle", 1, -45.0, 1)
    inst = load_instance(spec)
    rng = np.random.default_rng(spec.seed)
    scene = make_scene(inst.mesh, inst.T_obj_functional, spec.yaw_deg, rng)
    pipeline = _pipeline(spec.category, EpisodeConfig().pipeline)
    world = SimWorld.build(pipeline.robot, inst, scene.T_world_obj)
    world.settle_object()

    def leak(*args: object, **kwargs: object) -> None:
        raise AssertionError("the agent read the simulation's ground truth")

    for name in _GROUND_TRUTH:
        monkeypatch.setattr(world, name, leak)
    io = SimRobot(world, pipeline.robot, closed_posture=pipeline.world.hand_qpos, closed_fraction=0.6)
    run = AgentRun()
    try:
        RegraspAgent(pipeline, AgentConfig(support_retries=0, replans=0)).regrasp(io, rng=rng, run=run)
    except AgentFailure as exc:  # a failed regrasp is fine here; a peek at the truth is not
        assert exc.reason in FAILURE_REASONS
    assert "initial" in run.frames and run.perceived is not None  # it got past perception at least
    assert run.timer.seconds["semantic_segmentation"] > 0
    world.close()


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> tuple[TrialOutcome, Path]:
    folder = tmp_path_factory.mktemp("trial")
    return run_trial(TrialSpec("spray_bottle", 1, -45.0, 1), folder), folder


def test_a_short_episode_records_its_outcome(trial: tuple[TrialOutcome, Path]) -> None:
    out, folder = trial
    assert out.failure_reason in FAILURE_REASONS and out.failure_reason != "error", out.detail
    assert out.instance_id == "spray_bottle_000001"
    assert set(out.timings) <= set(TABLE_II_STAGES) | {"pipeline"}
    assert out.timings["pipeline"] == pytest.approx(out.pipeline_seconds)
    assert out.sim_seconds > 1.0 and out.wall_seconds > 0
    # Success implies its conditions; the metrics say how far perception was off.
    assert not out.functional_success or out.grasp_success
    assert "perceived_functional_mm" in out.metrics
    if "functional_closure" in out.metrics:  # the functional hand closed: where it was placed is measured
        assert 0.0 <= out.metrics["placement_centre_mm"] < 100.0
        assert 0.0 <= out.metrics["placement_angle_deg"] <= 180.0
        assert out.metrics["grip_force_n"] >= 0.0 and out.metrics["grip_hands_force_n"] >= 0.0
    if "release_turn_deg" in out.metrics:  # the supportive hand let go of an object in the functional hand
        assert 0.0 <= out.metrics["release_turn_deg"] <= 180.0 and out.metrics["release_shift_mm"] >= 0.0
        assert 0.0 <= out.metrics["release_bar_slope"] <= 1.0 and -1.0 <= out.metrics["release_approach_z"] <= 1.0
        assert out.metrics["release_held"] in (0.0, 1.0)
    if out.grasp_success:  # held after the hold test: the functional hand took the object at a release
        assert out.metrics["release_held"] == 1.0
        assert out.metrics["grip_force_n"] > 1.0  # its closed fingers pressed on it
        assert out.metrics["off_table"] == 0.0  # held up in the hand, not on the floor
    assert out.metrics["off_table"] in (0.0, 1.0)
    for name in ("observation", "segmentation", "registration", "final"):
        assert (folder / out.pictures[name]).is_file()
    again = TrialOutcome.from_json(json.loads(json.dumps(out.to_json())))
    assert again == out


def test_release_metrics_measure_the_objects_turn_in_the_hand_and_the_bars_slope() -> None:
    from scipy.spatial.transform import Rotation

    from regrasp.episode.trial import release_metrics

    T_grasp = np.eye(4)
    T_grasp[:3, :3] = Rotation.from_euler("x", 30, degrees=True).as_matrix()  # y tipped 30 deg up: slope 0.5
    T_grasp[:3, 3] = (0.4, -0.1, 1.0)
    before = np.eye(4)
    before[:3, 3] = (0.0, 0.0, 0.05)
    turn = np.eye(4)
    turn[:3, :3] = Rotation.from_euler("y", 20, degrees=True).as_matrix()
    turn[:3, 3] = (0.0, 0.003, 0.0)
    after = before @ turn  # in the grasp frame: turned 20 deg about the bar, moved 3 mm
    m = release_metrics(before, T_grasp, T_grasp @ after)
    assert m["release_turn_deg"] == pytest.approx(20.0, abs=1e-9)
    assert m["release_shift_mm"] == pytest.approx(3.0, abs=1e-9)
    assert m["release_bar_slope"] == pytest.approx(0.5, abs=1e-12)
    assert m["release_approach_z"] == pytest.approx(np.cos(np.radians(30.0)), abs=1e-12)


def test_the_trial_files_and_report(trial: tuple[TrialOutcome, Path]) -> None:
    from regrasp.episode.report import write_trial_files

    out, folder = trial
    paths = write_trial_files(folder, out)
    assert [p.name for p in paths] == ["outcome.json", "timings.json", "report.html"]
    page = (folder / "report.html").read_text()
    for name in out.pictures.values():
        assert f'src="{name}"' in page or name.endswith(".mp4")
    assert "Mesh Registration" in page and "8.59" in page  # the paper's Table II beside ours
    assert json.loads((folder / "timings.json").read_text()) == out.timings


def test_bad_input_ends_the_trial_with_a_reason(tmp_path: Path) -> None:
    out = run_trial(TrialSpec("teapot", 0, 0.0, 0))
    assert out.failure_reason == "invalid_input" and "teapot" in out.detail
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    out = run_trial(TrialSpec("spray_bottle", 0, 0.0, 0, instance_path=str(broken)))
    assert out.failure_reason == "invalid_input"


def test_demo_cli_rejects_an_unknown_category(capsys: pytest.CaptureFixture[str]) -> None:
    from regrasp.cli import main

    assert main(["demo", "--category", "teapot", "--out", "/nonexistent/never"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "teapot" in err[0]
