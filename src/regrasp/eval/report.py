"""``report.html``: the run's Tables I and II beside the paper's, the plots, and a thumbnail per trial.

Everything is relative to the run folder (``plots/*.png``, ``thumbs/<key>.png``, ``pages/<key>.html``,
the trials' own pictures under ``trials/<key>/``), so the folder can be moved or served as it is.
Each thumbnail links to a page with the trial's outcome and all its pictures.
"""

from __future__ import annotations

import html
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from regrasp.episode.outcome import TABLE_II_STAGES, TrialOutcome
from regrasp.eval.files import write_atomic
from regrasp.eval.paper import (
    PAPER_CITATION,
    PAPER_STAGE_NAMES,
    PAPER_TABLE_I,
    PAPER_TABLE_I_OVERALL,
    PAPER_TABLE_II,
    PAPER_TABLE_II_COMPLETE,
)
from regrasp.eval.plots import PLOT_FILES, write_plots, yaw_rates
from regrasp.eval.runner import TRIALS_DIR, load_run
from regrasp.eval.specs import InvalidInstance, instance_name
from regrasp.eval.summary import summarize, write_summary

__all__ = ["REPORT_FILE", "write_report", "rebuild"]

REPORT_FILE = "report.html"
THUMB_SIZE = (160, 120)
_log = logging.getLogger(__name__)
_CSS = """
body { font-family: sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 1.5em 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
.side { display: flex; flex-wrap: wrap; align-items: flex-start; }
.plots img { max-width: 48%; margin: 0.3em; border: 1px solid #ddd; }
.thumbs { display: flex; flex-wrap: wrap; }
.thumb { width: 170px; margin: 0.3em; font-size: 0.75em; text-align: center; }
.thumb img { width: 160px; height: 120px; object-fit: contain; background: #f4f4f4; }
.ok { color: #2a7a2a; } .bad { color: #b02a2a; }
"""


def _e(value: Any) -> str:
    return html.escape(str(value))


def _pct(num: int, den: int) -> str:
    return f"{num} ({100.0 * num / den:.1f}%)" if den else "-"


def _sec(mean: float | None, std: float | None) -> str:
    return "-" if mean is None else f"{mean:.3f} ± {std or 0.0:.3f}"


def _page(title: str, body: str) -> str:
    return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{_e(title)}</title>"
            f"<style>{_CSS}</style></head><body>\n{body}\n</body></html>\n")


def _thumbnail(folder: Path, outcome: TrialOutcome) -> str | None:
    """Write thumbs/<key>.png from the trial's last picture; return its relative path (None without one)."""
    from PIL import Image

    key = outcome.spec.key
    for name in reversed(list(outcome.pictures)):  # the last stage's picture shows how the trial ended
        source = folder / TRIALS_DIR / key / outcome.pictures[name]
        if not source.is_file():
            continue
        try:
            with Image.open(source) as opened:
                img = opened.convert("RGB")
                img.thumbnail(THUMB_SIZE)
                target = folder / "thumbs" / f"{key}.png"
                target.parent.mkdir(parents=True, exist_ok=True)
                img.save(target, format="PNG")
        except OSError as exc:
            _log.warning("no thumbnail from %s: %s", source, exc)
            continue
        return f"thumbs/{key}.png"
    return None


def _trial_page(folder: Path, outcome: TrialOutcome) -> str:
    """Write pages/<key>.html (outcome fields, timings, every picture); return its relative path."""
    key = outcome.spec.key
    rows = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in (
        ("instance", instance_name(outcome.spec)), ("yaw", f"{outcome.spec.yaw_deg:+.0f}°"),
        ("seed", outcome.spec.seed), ("grasp success", outcome.grasp_success),
        ("functional success", outcome.functional_success), ("functional use", outcome.functional_use),
        ("failure reason", outcome.failure_reason), ("detail", outcome.detail), ("retries", outcome.retries),
        ("retry log", "; ".join(outcome.retry_log)), ("pipeline s", f"{outcome.pipeline_seconds:.3f}"),
        ("sim s", f"{outcome.sim_seconds:.2f}"), ("wall s", f"{outcome.wall_seconds:.2f}"),
    ))
    timings = "".join(f"<tr><td>{_e(k)}</td><td>{v:.3f}</td></tr>" for k, v in outcome.timings.items())
    metrics = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in outcome.metrics.items())
    pictures = "".join(
        f"<figure><a href='../{TRIALS_DIR}/{_e(key)}/{_e(p)}'><img src='../{TRIALS_DIR}/{_e(key)}/{_e(p)}' "
        f"style='max-width:640px' loading='lazy'></a><figcaption>{_e(name)}</figcaption></figure>"
        for name, p in outcome.pictures.items()
    )
    body = (f"<p><a href='../{REPORT_FILE}'>back to the report</a></p><h1>{_e(key)}</h1>"
            f"<div class='side'><table>{rows}</table><table><tr><th>stage</th><th>s</th></tr>{timings}</table>"
            f"<table><tr><th>metric</th><th>value</th></tr>{metrics}</table></div>{pictures or '<p>no pictures</p>'}")
    write_atomic(folder / "pages" / f"{key}.html", _page(key, body))
    return f"pages/{key}.html"


def _table_i(summary: dict[str, Any], category: str) -> str:
    rows = "".join(
        f"<tr><td>{_e(r['instance'])}</td><td>{r['functional_successes']}</td><td>{r['grasp_successes']}</td>"
        f"<td>{r['trials']}</td></tr>" for r in summary["per_instance"]
    )
    n = summary["trials"]
    func = sum(r["functional_successes"] for r in summary["per_instance"])
    grasp = sum(r["grasp_successes"] for r in summary["per_instance"])
    ours = (f"<table><caption>ours (simulation)</caption><tr><th>instance</th><th>func. grasp</th><th>grasp</th>"
            f"<th>trials</th></tr>{rows}<tr><th>overall</th><th>{_pct(func, n)}</th><th>{_pct(grasp, n)}</th>"
            f"<th>{n}</th></tr></table>")
    paper_rows = PAPER_TABLE_I.get(category)
    overall = PAPER_TABLE_I_OVERALL.get(category)
    if paper_rows is None or overall is None:
        return ours + "<p>The paper has no figures for this category.</p>"
    prow = "".join(f"<tr><td>{_e(name)}</td><td>{r.functional}</td><td>{r.grasp}</td><td>{r.trials}</td></tr>"
                   for name, r in paper_rows.items())
    paper = (f"<table><caption>paper (real robot)</caption><tr><th>object</th><th>func. grasp</th><th>grasp</th>"
             f"<th>trials</th></tr>{prow}<tr><th>overall</th><th>{_pct(overall.functional, overall.trials)}</th>"
             f"<th>{_pct(overall.grasp, overall.trials)}</th><th>{overall.trials}</th></tr></table>")
    return f"<div class='side'>{ours}{paper}</div>"


def _table_ii(summary: dict[str, Any], category: str, outcomes: Sequence[TrialOutcome]) -> str:
    rows = []
    for stage in TABLE_II_STAGES:
        ours = summary["stage_s"][stage]
        paper = PAPER_TABLE_II.get(stage, {}).get(category)
        reached = sum(stage in o.timings for o in outcomes)
        rows.append(f"<tr><td>{_e(PAPER_STAGE_NAMES.get(stage, stage))}</td><td>{_sec(ours['mean'], ours['std'])}</td>"
                    f"<td>{reached}</td><td>{_sec(*paper) if paper else '-'}</td></tr>")
    complete = PAPER_TABLE_II_COMPLETE.get(category)
    rows.append(f"<tr><th>Complete Pipeline</th><th>{_sec(summary['pipeline_s_mean'], summary['pipeline_s_std'])}"
                f"</th><th>{summary['trials']}</th><th>{_sec(*complete) if complete else '-'}</th></tr>")
    return ("<table><tr><th>component</th><th>ours [s]</th><th>trials</th><th>paper [s]</th></tr>" + "".join(rows)
            + "</table>"
            "<p>Ours: compute seconds per trial, mean ± sample std over the trials that reached the stage "
            "(complete pipeline: every trial).</p>")


def write_report(folder: Path, summary: dict[str, Any], outcomes: Sequence[TrialOutcome],
                 invalid: Sequence[InvalidInstance] = ()) -> Path:
    """Write report.html, its plots, thumbnails and trial pages into run folder ``folder``; return its path."""
    folder = Path(folder)
    config = summary.get("config", {})
    category = str(config.get("category") or (outcomes[0].spec.category if outcomes else ""))
    write_plots(folder / "plots", summary, outcomes, category)
    rate = {k: summary[k] for k in ("grasp_success_rate", "functional_success_rate", "functional_use_rate")}
    headline = ", ".join(f"{k.replace('_', ' ')} {'-' if v is None else f'{100 * v:.1f}%'}" for k, v in rate.items())
    yaw_rows = "".join(f"<tr><td>{y:+.0f}°</td><td>{n}</td><td>{100 * g:.0f}%</td><td>{100 * f:.0f}%</td>"
                       f"<td>{100 * u:.0f}%</td></tr>" for y, n, g, f, u in yaw_rates(outcomes))
    failures = "".join(f"<tr><td>{_e(r)}</td><td>{c}</td></tr>" for r, c in summary["failures"].items())
    invalid_rows = "".join(f"<tr><td>{_e(i.instance)}</td><td style='text-align:left'>{_e(i.reason)}</td></tr>"
                           for i in invalid)
    thumbs = []
    for o in sorted(outcomes, key=lambda o: o.spec.key):
        page = _trial_page(folder, o)
        thumb = _thumbnail(folder, o)
        css = "ok" if o.functional_success else "bad"
        img = f"<img src='{_e(thumb)}' alt='{_e(o.spec.key)}'>" if thumb else "<div>(no picture)</div>"
        thumbs.append(f"<div class='thumb'><a href='{_e(page)}'>{img}</a><br>{_e(o.spec.key)}<br>"
                      f"<span class='{css}'>{_e(o.failure_reason)}</span></div>")
    plots = "".join(f"<img src='plots/{_e(f)}' alt='{_e(n)}'>" for n, f in PLOT_FILES.items())
    config_rows = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in config.items())
    compute = _sec(summary["pipeline_s_mean"], summary["pipeline_s_std"])
    body = f"""<h1>regrasp evaluation: {_e(category)}</h1>
<p>{summary['trials']} trials: {headline}. Compute per trial {compute} s.
Raw data: <a href='summary.json'>summary.json</a>, <a href='results.jsonl'>results.jsonl</a>.</p>
<h2>Table I: regrasping success</h2>{_table_i(summary, category)}
<h2>Table II: runtime per pipeline component</h2>{_table_ii(summary, category, outcomes)}
<p>Paper figures: {_e(PAPER_CITATION)}.</p>
<h2>Plots</h2><div class='plots'>{plots}</div>
<div class='side'><table><caption>by yaw</caption><tr><th>yaw</th><th>trials</th><th>grasp</th><th>functional</th>
<th>use</th></tr>{yaw_rows}</table><table><caption>failure reasons</caption><tr><th>reason</th><th>trials</th></tr>
{failures}</table><table><caption>run</caption>{config_rows}</table></div>
{'<h2>Invalid instances</h2><table><tr><th>instance</th><th>reason</th></tr>' + invalid_rows + '</table>'
 if invalid_rows else ''}
<h2>Trials</h2><div class='thumbs'>{''.join(thumbs)}</div>"""
    return write_atomic(folder / REPORT_FILE, _page(f"regrasp eval {category}", body))


def rebuild(folder: Path) -> tuple[dict[str, Any], Path]:
    """Recompute summary.json from results.jsonl (and plan.json) and rewrite the report; return both."""
    config, outcomes, invalid = load_run(folder)
    summary = summarize(outcomes, invalid_instances=invalid, config=config)
    write_summary(folder, summary)
    return summary, write_report(folder, summary, outcomes, invalid)
