"""The report's PNG plots (matplotlib, Agg): Tables I and II beside the paper's, success by yaw,
failure reasons and the runtime breakdown per stage."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from regrasp.episode.outcome import TABLE_II_STAGES, TrialOutcome
from regrasp.eval.paper import PAPER_STAGE_NAMES, PAPER_TABLE_I_OVERALL, PAPER_TABLE_II

__all__ = ["PLOT_FILES", "write_plots", "yaw_rates"]

#: Plot name -> file name under the report's plots/ folder.
PLOT_FILES = {
    "table_i": "table_i.png",
    "table_ii": "table_ii.png",
    "success_by_yaw": "success_by_yaw.png",
    "failures": "failures.png",
    "runtime_breakdown": "runtime_breakdown.png",
}
_OURS, _PAPER = "#1f77b4", "#bbbbbb"


def _label(stage: str) -> str:
    return PAPER_STAGE_NAMES.get(stage, stage.replace("_", " "))


def yaw_rates(outcomes: Sequence[TrialOutcome]) -> list[tuple[float, int, float, float, float]]:
    """Return (yaw deg, trials, grasp rate, functional rate, use rate) per yaw, by yaw."""
    rows = []
    for yaw in sorted({o.spec.yaw_deg for o in outcomes}):
        at = [o for o in outcomes if o.spec.yaw_deg == yaw]
        n = len(at)
        rows.append((yaw, n, sum(o.grasp_success for o in at) / n, sum(o.functional_success for o in at) / n,
                     sum(o.functional_use for o in at) / n))
    return rows


def write_plots(folder: Path, summary: dict[str, Any], outcomes: Sequence[TrialOutcome],
                category: str | None) -> dict[str, Path]:
    """Write every plot of :data:`PLOT_FILES` into ``folder``; return name -> path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    paths = {name: folder / file for name, file in PLOT_FILES.items()}
    paper_i = PAPER_TABLE_I_OVERALL.get(category or "")
    paper_ii = {s: PAPER_TABLE_II[s][category] for s in PAPER_TABLE_II if category in PAPER_TABLE_II[s]}

    # Table I: our rates beside the paper's.
    fig, ax = plt.subplots(figsize=(5, 3.2))
    names = ["grasp", "functional grasp"]
    ours = [summary["grasp_success_rate"] or 0.0, summary["functional_success_rate"] or 0.0]
    xs = range(len(names))
    ax.bar([x - 0.2 for x in xs], ours, 0.4, color=_OURS, label=f"ours (n={summary['trials']})")
    if paper_i is not None:
        ax.bar([x + 0.2 for x in xs], [paper_i.grasp / paper_i.trials, paper_i.functional / paper_i.trials], 0.4,
               color=_PAPER, label=f"paper (n={paper_i.trials}, real robot)")
    ax.set_xticks(list(xs), names)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title("Table I: regrasping success")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(paths["table_i"], dpi=100)
    plt.close(fig)

    # Table II: mean compute seconds per stage, ours beside the paper's (log scale: they differ by 10-100x).
    stages = list(TABLE_II_STAGES)
    fig, ax = plt.subplots(figsize=(7, 4))
    ys = range(len(stages))
    ours_s = [summary["stage_s"][s]["mean"] or 0.0 for s in stages]
    ours_e = [summary["stage_s"][s]["std"] or 0.0 for s in stages]
    ax.barh([y - 0.2 for y in ys], ours_s, 0.4, xerr=ours_e, color=_OURS, label="ours")
    if paper_ii:
        ax.barh([y + 0.2 for y in ys], [paper_ii.get(s, (0.0, 0.0))[0] for s in stages], 0.4,
                xerr=[paper_ii.get(s, (0.0, 0.0))[1] for s in stages], color=_PAPER, label="paper")
    ax.set_yticks(list(ys), [_label(s) for s in stages])
    ax.invert_yaxis()
    if any(v > 0 for v in ours_s):
        ax.set_xscale("log")
    ax.set_xlabel("compute seconds per trial (mean ± std)")
    ax.set_title("Table II: runtime per pipeline component")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(paths["table_ii"], dpi=100)
    plt.close(fig)

    # Success by yaw.
    rows = yaw_rates(outcomes)
    fig, ax = plt.subplots(figsize=(5, 3.2))
    width = 0.27
    for i, (label, col, color) in enumerate((("grasp", 2, "#1f77b4"), ("functional", 3, "#2ca02c"),
                                             ("use", 4, "#ff7f0e"))):
        ax.bar([j + (i - 1) * width for j in range(len(rows))], [r[col] for r in rows], width, label=label,
               color=color)
    ax.set_xticks(range(len(rows)), [f"{r[0]:+.0f}° (n={r[1]})" for r in rows])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_xlabel("placement yaw")
    ax.set_title("Success by yaw")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(paths["success_by_yaw"], dpi=100)
    plt.close(fig)

    # Failure reasons.
    failures = summary["failures"]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    if failures:
        ax.barh(list(failures), list(failures.values()), color="#d62728")
        ax.invert_yaxis()
    else:
        ax.text(0.5, 0.5, "no failures", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("trials")
    ax.set_title("Failure reasons (first cause)")
    fig.tight_layout()
    fig.savefig(paths["failures"], dpi=100)
    plt.close(fig)

    # Runtime breakdown: seconds per stage stacked, per trial (left), and the means beside the paper's (right).
    cmap = plt.get_cmap("tab10")
    columns = {"ours (mean)": {s: summary["stage_s"][s]["mean"] or 0.0 for s in stages}}
    if paper_ii:
        columns["paper (mean)"] = {s: paper_ii[s][0] for s in paper_ii}
    ordered = sorted(outcomes, key=lambda o: o.spec.key)
    fig, (ax_trials, ax_means) = plt.subplots(1, 2, figsize=(12, 4), width_ratios=[3, 1.2])
    bottoms = [0.0] * len(ordered)
    mean_bottoms = [0.0] * len(columns)
    for i, s in enumerate(stages):
        values = [float(o.timings.get(s, 0.0)) for o in ordered]
        ax_trials.bar(range(len(ordered)), values, 0.8, bottom=bottoms, color=cmap(i), label=_label(s))
        bottoms = [b + v for b, v in zip(bottoms, values)]
        means = [c.get(s, 0.0) for c in columns.values()]
        ax_means.bar(range(len(columns)), means, 0.6, bottom=mean_bottoms, color=cmap(i))
        mean_bottoms = [b + v for b, v in zip(mean_bottoms, means)]
    ax_trials.set_xlabel("trial (by key)")
    ax_trials.set_ylabel("compute seconds")
    ax_trials.set_title("per trial")
    handles, labels = ax_trials.get_legend_handles_labels()
    ax_means.legend(handles, labels, fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    ax_means.set_xticks(range(len(columns)), list(columns), fontsize=8)
    ax_means.set_title("per stage, mean")
    fig.suptitle("Runtime breakdown")
    fig.tight_layout()
    fig.savefig(paths["runtime_breakdown"], dpi=100)
    plt.close(fig)
    return paths
