"""Curves of the arrangement analyses (the paper's Fig. 14-16) from their JSON summaries.

``experiments/arrangement_analyses.py <command>`` writes ``<command>.json``::

    {"command": "flcrf" | "alpha" | "num_crfs", "values": [v_1, ..., v_S],
     "table": {scenario: {"<base>@<v>": {"location_m", "location_std", "height_m",
                                         "height_std", "per_fold"}, ...,
                          "ilcrf": {...}}},          # the reference (not for "alpha")
     "comparison": {...}, "seconds": ..., "settings": {...}}

One line per scenario (errors of the swept settings, mean +- std over folds, against
the swept value), the ILCRF reference as a dashed line of the same colour.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt

from ilcrf_pyro.plots.common import category_colour, new_axes, save_figure

#: command -> (x-axis label, log x axis, title).
ANALYSES = {
    "flcrf": ("K (humans per scene)", False, "FLCRF-K vs ILCRF (Fig. 14)"),
    "alpha": ("alpha_h", True, "ILCRF vs alpha_h (Fig. 15)"),
    "num_crfs": ("number of sampled CRFs", False, "number of sampled CRFs (Fig. 16)"),
}
METRICS = {"location": ("location_m", "location_std", "location error (m)"),
           "height": ("height_m", "height_std", "height error (m)")}


def load_analysis(summary: dict | str | os.PathLike) -> dict:
    """A summary dict, or read one from a JSON path; checks its layout.

    Raises ``ValueError`` naming ``summary`` (missing keys, an unknown command, a table
    whose swept rows do not match ``values``) or ``FileNotFoundError``.
    """
    if not isinstance(summary, dict):
        path = Path(summary)
        if not path.is_file():
            raise FileNotFoundError(f"no analysis summary at {str(path)!r}")
        try:
            summary = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise ValueError(f"argument 'summary': {str(path)!r} is not JSON ({error})") from error
    missing = [key for key in ("command", "values", "table") if key not in summary]
    if missing:
        raise ValueError(f"argument 'summary' lacks keys {missing}")
    if summary["command"] not in ANALYSES:
        raise ValueError(f"argument 'summary': unknown command {summary['command']!r}; "
                         f"known: {sorted(ANALYSES)}")
    if not summary["table"]:
        raise ValueError("argument 'summary' has an empty table")
    for scenario, rows in summary["table"].items():
        swept = [name for name in rows if "@" in name]
        if len(swept) != len(summary["values"]):
            raise ValueError(f"argument 'summary': scenario {scenario!r} has {len(swept)} swept "
                             f"rows for {len(summary['values'])} values")
    return summary


def plot_analysis(summary: dict | str | os.PathLike, ax=None, *, metric: str = "location",
                  title: str | None = None):
    """One analysis (:data:`ANALYSES`) as error-vs-setting curves; returns the Axes. The
    default title names the analysis and, where the summary records it, its dataset."""
    summary = load_analysis(summary)
    if metric not in METRICS:
        raise ValueError(f"argument 'metric' must be one of {sorted(METRICS)}, got {metric!r}")
    mean_key, std_key, ylabel = METRICS[metric]
    xlabel, log_x, default_title = ANALYSES[summary["command"]]
    ax = new_axes(ax, (5.0, 3.4))
    values = summary["values"]
    for scenario, rows in summary["table"].items():
        colour = category_colour(scenario)
        swept = [rows[name] for name in rows if "@" in name]
        label = scenario.replace("_", " ")
        ax.errorbar(values, [row[mean_key] for row in swept],
                    yerr=[row[std_key] for row in swept], marker="o", markersize=4, capsize=2,
                    color=colour, label=label)
        if "ilcrf" in rows:
            ax.axhline(rows["ilcrf"][mean_key], linestyle="--", color=colour,
                       label=f"ILCRF ({label})")
    if log_x:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    dataset = summary.get("settings", {}).get("dataset")
    ax.set_title(title or (default_title if dataset is None else f"{default_title}, {dataset}"),
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    return ax


def save_analyses(summaries: Sequence[dict | str | os.PathLike] | dict | str | os.PathLike,
                  path: str | os.PathLike, *,
                  metrics: Sequence[str] = ("location", "height")) -> Path:
    """Fig. 14-16 side by side: one column per summary, one row per metric."""
    if isinstance(summaries, (dict, str, os.PathLike)):
        summaries = [summaries]
    summaries = [load_analysis(summary) for summary in summaries]
    metrics = list(metrics)
    if not summaries:
        raise ValueError("argument 'summaries' is empty; nothing to draw")
    if not metrics:
        raise ValueError("argument 'metrics' is empty; nothing to draw")
    fig, axes = plt.subplots(len(metrics), len(summaries),
                             figsize=(4.6 * len(summaries), 3.2 * len(metrics)), squeeze=False)
    for column, summary in enumerate(summaries):
        for row, metric in enumerate(metrics):
            plot_analysis(summary, axes[row][column], metric=metric)
    fig.tight_layout()
    return save_figure(fig, path)
