"""Labeling measures over repeated cross-validation splits (how much a row owes its split)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ilcrf_pyro.labeling.metrics import MEASURES
from ilcrf_pyro.plots.common import save_figure

_MEASURE_LABELS = {"micro": "micro", "macro_precision": "macro P", "macro_recall": "macro R"}


def plot_split_spread(repeated: dict, row: str, ax=None, *,
                      fixed: Mapping[str, float] | None = None, fixed_label: str = "fixed split",
                      published: Sequence[float] | None = None):
    """One row of a :func:`~ilcrf_pyro.labeling.cornell_evaluation.repeated_cv` result:
    per measure, a dot per shuffled split (spread sideways by a fixed jitter), their
    mean as a bar, ``fixed`` (``{measure: value}``, e.g. the fixed split's row) as a
    diamond and ``published`` (micro, macro P, macro R) as a star. Returns the ``Axes``.
    """
    if row not in repeated.get("rows", {}):
        raise ValueError(f"plot_split_spread: row {row!r} is not in the result; it has "
                         f"{sorted(repeated.get('rows', {}))}")
    scores = [split["rows"][row] for split in repeated["splits"] if split["rows"].get(row)]
    if not scores:
        raise ValueError(f"plot_split_spread: row {row!r} has no complete split")
    if ax is None:
        _, ax = plt.subplots(figsize=(4.0, 3.2))
    jitter = np.linspace(-0.18, 0.18, len(scores)) if len(scores) > 1 else np.zeros(1)
    for x, measure in enumerate(MEASURES):
        values = np.array([s[measure] for s in scores])
        ax.scatter(x + jitter, values, s=12, color="tab:blue", alpha=0.7,
                   label="shuffled splits" if x == 0 else None)
        ax.hlines(repeated["rows"][row]["mean"][measure], x - 0.28, x + 0.28, color="tab:blue",
                  lw=2,
                  label="their mean" if x == 0 else None)
        if fixed is not None:
            ax.scatter([x], [fixed[measure]], marker="D", s=40, color="tab:orange",
                       zorder=3, label=fixed_label if x == 0 else None)
        if published is not None:
            ax.scatter([x], [published[x]], marker="*", s=110, color="black", zorder=3,
                       label="published" if x == 0 else None)
    ax.set_xticks(range(len(MEASURES)), [_MEASURE_LABELS[m] for m in MEASURES])
    ax.set_ylabel("percent")
    ax.set_title(f"{repeated['room']} {row.replace('_', ' ')}: {len(scores)} shuffled splits",
                 fontsize=9)
    ax.legend(fontsize=6, loc="best")
    return ax


def save_split_spread(repeated: dict, path: str | os.PathLike, *,
                      fixed: Mapping[str, Mapping[str, float]] | None = None,
                      fixed_label: str = "fixed split",
                      published: Mapping[str, Sequence[float]] | None = None) -> Path:
    """:func:`plot_split_spread` of every row that has a complete split, side by side,
    written to ``path`` (PNG); ``fixed`` and ``published`` are per row."""
    rows = [row for row, spread in repeated["rows"].items() if spread is not None]
    if not rows:
        raise ValueError("save_split_spread: no row has a complete split")
    fig, axes = plt.subplots(1, len(rows), figsize=(4.0 * len(rows), 3.2), squeeze=False)
    for ax, row in zip(axes[0], rows, strict=True):
        plot_split_spread(repeated, row, ax, fixed=(fixed or {}).get(row),
                          fixed_label=fixed_label, published=(published or {}).get(row))
    fig.tight_layout()
    return save_figure(fig, path)
