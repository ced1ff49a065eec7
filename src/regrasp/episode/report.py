"""``report.html`` of one trial: the outcome, the timings beside the paper's Table II, a picture per stage."""

from __future__ import annotations

import html
import json
from pathlib import Path

from regrasp.episode.outcome import TABLE_II_STAGES, TrialOutcome
from regrasp.episode.pictures import STAGE_TITLES

__all__ = ["write_trial_report", "write_trial_files"]


def _paper_row(stage: str, category: str) -> str:
    from regrasp.eval.paper import PAPER_TABLE_II

    ref = PAPER_TABLE_II.get(stage, {}).get(category)
    return f"{ref[0]:.2f} &plusmn; {ref[1]:.2f}" if ref else "&ndash;"


def write_trial_files(folder: Path, outcome: TrialOutcome) -> list[Path]:
    """Write ``outcome.json``, ``timings.json`` and ``report.html`` into ``folder`` (atomically); return them."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, data in (("outcome.json", outcome.to_json()), ("timings.json", outcome.timings)):
        path = folder / name
        tmp = folder / f".{name}.tmp"
        tmp.write_text(json.dumps(data, indent=1, default=float) + "\n")
        tmp.replace(path)
        out.append(path)
    out.append(write_trial_report(folder, outcome))
    return out


def write_trial_report(folder: Path, outcome: TrialOutcome) -> Path:
    """Write ``folder/report.html`` (pictures linked relatively) and return its path."""
    from regrasp.eval.paper import PAPER_CITATION, PAPER_STAGE_NAMES

    o, spec = outcome, outcome.spec
    yes = {True: "&#10003; yes", False: "&#10007; no"}
    rows = "".join(
        f"<tr><td>{html.escape(PAPER_STAGE_NAMES.get(s, s.replace('_', ' ')))}</td>"
        f"<td>{o.timings.get(s, 0.0):.3f}</td><td>{_paper_row(s, spec.category)}</td></tr>"
        for s in TABLE_II_STAGES)
    from regrasp.eval.paper import PAPER_TABLE_II_COMPLETE

    complete = PAPER_TABLE_II_COMPLETE.get(spec.category)
    paper_total = f"{complete[0]:.2f} &plusmn; {complete[1]:.2f}" if complete else "&ndash;"
    rows += (f"<tr><th>Complete pipeline (compute)</th><th>{o.pipeline_seconds:.3f}</th>"
             f"<th>{paper_total}</th></tr>")
    metrics = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.3f}</td></tr>" for k, v in sorted(o.metrics.items()))
    pics = "".join(
        f'<figure><a href="{html.escape(o.pictures[k])}"><img src="{html.escape(o.pictures[k])}"></a>'
        f"<figcaption>{html.escape(title)}</figcaption></figure>"
        for k, title in STAGE_TITLES.items() if k in o.pictures)
    video = (f'<p><a href="{html.escape(o.pictures["video"])}">Video of the episode</a></p>'
             if "video" in o.pictures else "")
    retries = "".join(f"<li>{html.escape(r)}</li>" for r in o.retry_log) or "<li>none</li>"
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>regrasp trial {html.escape(spec.key)}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 1400px; }}
table {{ border-collapse: collapse; margin: 1em 0; }} td, th {{ border: 1px solid #bbb; padding: 4px 10px; }}
figure {{ display: inline-block; margin: 6px; vertical-align: top; }}
img {{ max-width: 440px; max-height: 330px; border: 1px solid #ccc; }}
.ok {{ color: #070; }} .bad {{ color: #a00; }}
</style></head><body>
<h1>Functional regrasp: {html.escape(o.instance_id or spec.category)}</h1>
<p>Category <b>{html.escape(spec.category)}</b>, yaw {spec.yaw_deg:+.0f}&deg;, seed {spec.seed}.
Simulated {o.sim_seconds:.1f} s, wall {o.wall_seconds:.1f} s.</p>
<table>
<tr><td>grasp success</td><td>{yes[o.grasp_success]}</td></tr>
<tr><td>functional success</td><td>{yes[o.functional_success]}</td></tr>
<tr><td>functional use</td><td>{yes[o.functional_use]}</td></tr>
<tr><td>failure reason</td><td class="{'ok' if o.failure_reason == 'none' else 'bad'}">
{html.escape(o.failure_reason)}</td></tr>
<tr><td>detail</td><td>{html.escape(o.detail.splitlines()[0] if o.detail else '')}</td></tr>
<tr><td>retries</td><td>{o.retries}<ul>{retries}</ul></td></tr>
</table>
<h2>Computation per stage (s), beside the paper's Table II</h2>
<table><tr><th>Component</th><th>this trial</th><th>paper (real robot)</th></tr>{rows}</table>
<p><small>Paper: {html.escape(PAPER_CITATION)}. Our times are compute only, on this machine's CPU.</small></p>
<h2>Measurements (ground truth, metrics only)</h2>
<table>{metrics}</table>
<h2>Stages</h2>
{video}{pics}
</body></html>
"""
    path = folder / "report.html"
    tmp = folder / ".report.html.tmp"
    tmp.write_text(page)
    tmp.replace(path)
    return path
