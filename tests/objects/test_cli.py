"""``regrasp objects generate / show``: files for every instance, previews, typed errors."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from regrasp.cli import main
from regrasp.objects import load_instances


def test_generate_writes_meshes_annotations_and_previews(tmp_path, capsys):
    out = tmp_path / "sprays"
    assert main(["objects", "generate", "spray_bottle", "--count", "2", "--seed", "40", "--out", str(out),
                 "--size", "120"]) == 0
    ids = ["spray_bottle_000040", "spray_bottle_000041"]
    for stem in ids:
        for suffix in (".obj", "_trigger.obj", ".json", ".png"):
            assert (out / f"{stem}{suffix}").is_file()
        image = np.asarray(Image.open(out / f"{stem}.png"))
        assert image.shape == (120, 240, 3)
        assert image.std() > 5  # something was drawn
    assert [inst.id for inst in load_instances(out)] == ids
    png = tmp_path / "shown.png"
    assert main(["objects", "show", str(out / f"{ids[0]}.json"), "--out", str(png), "--size", "64"]) == 0
    assert np.asarray(Image.open(png)).shape == (64, 128, 3)


def test_bad_requests_fail_with_status_2(tmp_path, capsys):
    assert main(["objects", "generate", "teapot", "--out", str(tmp_path)]) == 2
    assert "spray_bottle" in capsys.readouterr().err
    assert main(["objects", "generate", "mug", "--count", "0", "--out", str(tmp_path)]) == 2
    assert main(["objects", "generate", "mug", "--seed", "-3", "--out", str(tmp_path)]) == 2
    assert list(tmp_path.iterdir()) == []


def test_help(capsys):
    with pytest.raises(SystemExit) as info:
        main(["objects", "generate", "--help"])
    assert info.value.code == 0
    assert "T_obj_functional" in capsys.readouterr().out
