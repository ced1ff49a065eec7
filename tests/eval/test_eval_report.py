"""report.html: every picture and page it references exists, the paper's figures are beside ours."""

from __future__ import annotations

import re
from pathlib import Path

from eval_helpers import SYNTHETIC
from PIL import Image

from regrasp.eval.paper import PAPER_TABLE_II, PAPER_TABLE_II_COMPLETE
from regrasp.eval.plots import PLOT_FILES
from regrasp.eval.report import rebuild, write_report
from regrasp.eval.runner import run_eval
from regrasp.eval.specs import plan_trials


def _links(html: str) -> list[str]:
    return re.findall(r"(?:src|href)='([^']+)'", html)


def test_report_references_files_that_exist(tmp_path: Path):
    plan = plan_trials("watering_can", 2, (-45, 45), 1, 5)
    run = run_eval(plan, tmp_path, trial_fn=SYNTHETIC)
    path = write_report(tmp_path, run.summary, run.outcomes, plan.invalid)
    html = path.read_text()
    links = _links(html)
    assert all(not link.startswith(("/", "http")) for link in links)  # relative: the folder can move
    for link in links:
        assert (tmp_path / link).is_file(), link
    pngs = [link for link in links if link.endswith(".png")]
    assert {f"plots/{f}" for f in PLOT_FILES.values()} <= set(pngs)
    for png in pngs:
        with Image.open(tmp_path / png) as img:
            assert img.format == "PNG" and img.width > 10
    assert sum(link.startswith("thumbs/") for link in links) == len(plan.specs)  # a thumbnail per trial
    for spec in plan.specs:  # each links to a page that shows the trial's own pictures
        page = tmp_path / "pages" / f"{spec.key}.html"
        assert f"pages/{spec.key}.html" in links
        assert all((page.parent / link).is_file() for link in _links(page.read_text()))
        assert f"../trials/{spec.key}/final.png" in page.read_text()
    # The paper's cans row beside ours: mesh registration 15.83 ± 0.60, complete 29.00 ± 2.11.
    mean, std = PAPER_TABLE_II["mesh_registration"]["watering_can"]
    assert f"{mean:.3f} ± {std:.3f}" in html
    assert f"{PAPER_TABLE_II_COMPLETE['watering_can'][0]:.3f}" in html
    assert "17 (65.4%)" in html  # Table I overall of the cans (the paper prints 65%)


def test_rebuild_from_results(tmp_path: Path):
    plan = plan_trials("spray_bottle", 1, (0,), 2, 5)
    run = run_eval(plan, tmp_path, trial_fn=SYNTHETIC)
    (tmp_path / "summary.json").unlink()
    summary, path = rebuild(tmp_path)
    assert summary == run.summary
    assert (tmp_path / "summary.json").is_file() and path.is_file()
    assert "19 (70.4%)" in path.read_text() and "24 (88.9%)" in path.read_text()  # the paper: 70%, 88%
