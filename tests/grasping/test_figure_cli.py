"""The Fig. 7 picture, the ``regrasp grasp show`` command and the gripper read from the default robot."""

from __future__ import annotations

import numpy as np
import pytest
from tests.grasping.conftest import box_on_table

from regrasp.cli import main
from regrasp.grasping import SupportGripper, sample_support_grasps
from regrasp.grasping.figure import depth_panel, draw_support_grasps


def test_picture_has_both_panels(gripper):
    box = box_on_table((0.06, 0.2, 0.05))
    r = sample_support_grasps(box, np.eye(4), rng=np.random.default_rng(0), gripper=gripper)
    img = draw_support_grasps(r, box, np.eye(4), size=160)
    assert img.height == 160 and img.width > 160 * 1.8
    panel = np.asarray(depth_panel(r, scale=2, all_candidates=False))
    red = (panel[..., 0] > 200) & (panel[..., 1] < 60) & (panel[..., 2] < 60)
    assert red.sum() > 50  # the selected grasps are drawn
    # Each selected grasp's line runs between its contacts: their pixels are red.
    u, v = ((r.selected_uv[0] + 0.5) * 2).astype(int).T
    assert red[v[0], u[0]] or red[v[0], u[0] - 1]


def test_gripper_from_the_default_robot():
    from regrasp.robot import RobotModel

    robot = RobotModel.default()
    hand = robot.arm("supportive").hand
    g = SupportGripper.from_robot(robot)
    assert g.min_width == pytest.approx(min(hand.opening.widths))
    assert g.full_opening == pytest.approx(min(max(hand.opening.widths), hand.max_opening))
    assert g.min_width < g.max_width < g.full_opening
    assert len(g.fingers_minus_x) == 1 and len(g.fingers_plus_x) == 2  # one opposing finger, a pair
    assert g.fingers_plus_x[0] == pytest.approx(-g.fingers_plus_x[1])
    assert 0.0 < g.palm_offset < 0.2 and g.pad_width > 0.0
    assert SupportGripper.default() == g


def test_cli_show_writes_a_picture(tmp_path, capsys):
    out = tmp_path / "fig7.png"
    status = main(["grasp", "show", "--category", "spray_bottle", "--seed", "3", "--out", str(out), "--size", "200"])
    text = capsys.readouterr().out
    assert status == 0 and out.exists() and "grasps" in text


def test_public_api_of_grasping():
    import regrasp.grasping as grasping

    for name in ("Grasp", "SupportGripper", "SupportSamplerConfig", "SupportGraspResult", "sample_support_grasps",
                 "MeshRayCaster", "select_greedy", "double_by_turning", "pad_contact", "robust_quality",
                 "render_top_view", "REJECTIONS"):
        assert hasattr(grasping, name), name
    from regrasp.grasping.figure import draw_support_grasps as draw

    assert callable(draw)
