"""Confusion matrices (the paper's Fig. 11)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ilcrf_pyro.plots.common import save_figure


def plot_confusion(confusion, class_names: Sequence[str], ax=None, *, title: str | None = None):
    """A confusion matrix (the paper's Fig. 11): rows truth, columns prediction.

    Cells show the row-normalised fraction (each true class sums to 1; empty rows stay
    0) as colour and, where large enough, as a number. Returns the ``Axes``.
    """
    counts = np.asarray(confusion, dtype=float)
    if counts.ndim != 2 or counts.shape[0] != counts.shape[1] \
            or counts.shape[0] != len(class_names):
        raise ValueError(f"plot_confusion: confusion must be (K, K) with K = "
                         f"{len(class_names)} class names, got shape {counts.shape}")
    totals = counts.sum(1, keepdims=True)
    fractions = np.divide(counts, totals, out=np.zeros_like(counts), where=totals > 0)
    k = len(class_names)
    if ax is None:
        side = max(4.0, 0.32 * k + 1.5)
        _, ax = plt.subplots(figsize=(side + 1.0, side))
    image = ax.imshow(fractions, cmap="Blues", vmin=0.0, vmax=1.0)
    if k <= 25:
        for i, j in zip(*np.nonzero(fractions >= 0.05), strict=True):
            ax.text(j, i, f"{fractions[i, j]:.2f}", ha="center", va="center", fontsize=5,
                    color="white" if fractions[i, j] > 0.6 else "black")
    ticks = np.arange(k)
    size = 7 if k <= 25 else 4
    ax.set_xticks(ticks, class_names, rotation=90, fontsize=size)
    ax.set_yticks(ticks, class_names, fontsize=size)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    if title:
        ax.set_title(title, fontsize=9)
    ax.figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="fraction of true class")
    return ax


def save_confusion(confusion, class_names: Sequence[str], path: str | os.PathLike, *,
                   title: str | None = None) -> Path:
    """:func:`plot_confusion` written to ``path`` (PNG)."""
    ax = plot_confusion(confusion, class_names, title=title)
    ax.figure.tight_layout()
    return save_figure(ax.figure, path)
