"""Figures (matplotlib): rooms seen from the top, confusion matrices.

Every ``save_*`` function writes its PNG atomically and returns the path; every
``plot_*`` function draws into a given (or new) ``Axes`` and returns it, so that
notebooks can compose figures.
"""

from __future__ import annotations

import math
import os
import zlib
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no screen on servers and CI; notebooks pick their own backend

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon

from ilcrf_pyro.io import atomic_output
from ilcrf_pyro.scene import Scene

FURNITURE_FACE = "#d9d4c7"
FURNITURE_EDGE = "#6b6454"
SEAT_FACE = "#b7c9e2"


def category_colour(category: str) -> tuple[float, float, float, float]:
    """A stable colour per category (same name, same colour in every figure)."""
    cmap = plt.get_cmap("tab20")
    return cmap(zlib.crc32(category.encode()) % cmap.N)


def plot_scene_top(scene: Scene, ax=None, *, label_furniture: bool = True,
                   legend: bool = True, title: str | None = None):
    """Draw ``scene`` from above: floor extent, furniture, seats, objects with facing.

    Furniture is drawn as its oriented footprint (seats shaded blue), small
    objects as footprints coloured by category with a short line from the centre
    along the object's local +x axis (its front). Returns the ``Axes``.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 6))
    ax.add_patch(Polygon(scene.extent, closed=True, facecolor="#f7f7f4", edgecolor="black",
                         linewidth=1.5, zorder=0))
    for piece in scene.furniture:
        ax.add_patch(Polygon(piece.footprint(), closed=True, facecolor=FURNITURE_FACE,
                             edgecolor=FURNITURE_EDGE, linewidth=0.8, zorder=1))
        for seat in piece.seats:
            ax.add_patch(Polygon(seat.polygon, closed=True, facecolor=SEAT_FACE,
                                 edgecolor="none", alpha=0.8, zorder=2))
        if label_furniture:
            ax.text(*piece.position[:2], piece.category, fontsize=5, ha="center",
                    va="center", color=FURNITURE_EDGE, zorder=5)
    seen: dict[str, object] = {}
    for obj in sorted(scene.objects, key=lambda o: o.top):
        colour = category_colour(obj.category)
        patch = Polygon(obj.footprint(), closed=True, facecolor=colour, edgecolor="black",
                        linewidth=0.4, zorder=3)
        ax.add_patch(patch)
        reach = 0.6 * max(obj.size[0], obj.size[1], 0.1)
        x, y = obj.position[:2]
        ax.plot([x, x + reach * math.cos(obj.yaw)], [y, y + reach * math.sin(obj.yaw)],
                color="black", linewidth=0.6, zorder=4)
        seen.setdefault(obj.category, patch)
    xmin, ymin, xmax, ymax = scene.bounds()
    pad = 0.3
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scene.id} ({scene.room_type})", fontsize=9)
    if legend and seen:
        ax.legend(list(seen.values()), list(seen), fontsize=5, loc="upper left",
                  bbox_to_anchor=(1.0, 1.0), frameon=False)
    return ax


def save_figure(fig, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Save ``fig`` as PNG atomically and close it."""
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    plt.close(fig)
    return Path(path)


def save_rooms_top(scenes: Sequence[Scene], path: str | os.PathLike, ncols: int = 3) -> Path:
    """A grid of top views, one panel per scene, written to ``path`` (PNG)."""
    if not scenes:
        raise ValueError("save_rooms_top: 'scenes' is empty; nothing to draw")
    ncols = min(ncols, len(scenes))
    nrows = math.ceil(len(scenes) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 4.6 * nrows), squeeze=False)
    for ax, scene in zip(axes.flat, scenes, strict=False):
        plot_scene_top(scene, ax)
    for ax in axes.flat[len(scenes):]:
        ax.axis("off")
    fig.tight_layout()
    return save_figure(fig, path)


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
