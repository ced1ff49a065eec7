"""``regrasp robot show`` and ``regrasp robot info``."""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

import regrasp.cli  # noqa: E402
from regrasp.robot import RobotModel  # noqa: E402
from regrasp.robot import cli as robot_cli  # noqa: E402


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    robot_cli.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_group_is_registered() -> None:
    assert "regrasp.robot.cli" in regrasp.cli._GROUPS


@pytest.mark.parametrize("swapped", [False, True])
def test_info_lists_joints_limits_and_frames(swapped: bool, capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["robot", "info"] + (["--swapped"] if swapped else [])) == 0
    out = capsys.readouterr().out
    for text in ("left_shoulder_pitch", "right_wrist_roll", "143.2", "head_rgbd", "480x270", "functional"):
        assert text in out
    assert ("functional arm: left" in out) == swapped


def test_show_writes_a_picture(tmp_path) -> None:
    out = tmp_path / "robot.png"
    assert _run(["robot", "show", "--out", str(out), "--width", "320", "--height", "240"]) == 0
    img = np.asarray(Image.open(out))
    assert img.shape == (240, 320, 3) and img.std() > 20


@pytest.mark.parametrize("swapped", [False, True])
def test_both_hands_are_clearly_visible_in_the_picture(swapped: bool) -> None:
    robot = RobotModel.default(swapped=swapped)
    seg = robot_cli.render_overview(robot, width=320, height=240, segmentation=True)
    m = robot.model
    for side in robot.arm_names:
        palm = m.body(robot.arm(side).hand.palm_body).id
        hand_geoms = [g for g in range(m.ngeom) if _below(m, int(m.geom_bodyid[g]), palm)]
        pixels = np.isin(seg, hand_geoms).sum()
        assert pixels > 0.004 * seg.size, f"{side} hand covers {pixels} pixels"
        # Every finger shows: its distal phalanx is visible.
        for site in robot.arm(side).hand.fingertip_sites:
            body = int(m.site_bodyid[m.site(site).id])
            assert np.isin(seg, [g for g in range(m.ngeom) if m.geom_bodyid[g] == body]).sum() > 5, site


def _below(m: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = int(m.body_parentid[body])
    return False
