"""Rooms seen from the top: furniture and objects, sampled humans, placement densities.

The paper's Fig. 8 (top sampled humans in a scene) and Fig. 12-13 (arranged objects:
sampled humans and the placement heatmaps of the objects placed).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon

from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.plots.common import (
    FURNITURE_EDGE,
    FURNITURE_FACE,
    SEAT_FACE,
    SITTING_COLOUR,
    STANDING_COLOUR,
    add_legend,
    category_colour,
    check_resolution,
    colour_cmap,
    histogram2d,
    new_axes,
    plot_heatmap,
    plot_skeleton,
    save_figure,
)
from ilcrf_pyro.scene import Scene

#: Margin (m) around a room's floor extent in top views.
PAD = 0.3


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
    ax.set_xlim(xmin - PAD, xmax + PAD)
    ax.set_ylim(ymin - PAD, ymax + PAD)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scene.id} ({scene.room_type})", fontsize=9)
    if legend and seen:
        ax.legend(list(seen.values()), list(seen), fontsize=5, loc="upper left",
                  bbox_to_anchor=(1.0, 1.0), frameon=False)
    return ax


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


# ------------------------------------------------------------------------- sampled humans
def _padded_bounds(scene: Scene) -> tuple[float, float, float, float]:
    xmin, ymin, xmax, ymax = scene.bounds()
    return xmin - PAD, ymin - PAD, xmax + PAD, ymax + PAD


def _human_counts(candidate, count, humans: HumanCandidates) -> tuple[np.ndarray, np.ndarray]:
    """Checked ``(candidate (K,) int, count (K,) float)`` of sampled humans."""
    candidate = np.asarray(candidate, dtype=np.int64).reshape(-1)
    count = np.ones(len(candidate)) if count is None else \
        np.asarray(count, dtype=np.float64).reshape(-1)
    if len(candidate) == 0:
        raise ValueError("argument 'candidate': no sampled humans to draw")
    if count.shape != candidate.shape or not np.all(np.isfinite(count)) or np.any(count < 0):
        raise ValueError(f"argument 'count' must hold {len(candidate)} finite non-negative "
                         f"counts, got shape {count.shape}")
    if candidate.min() < 0 or candidate.max() >= len(humans):
        raise ValueError(f"argument 'humans': candidate indices up to {int(candidate.max())} "
                         f"but the candidate set has {len(humans)}; pass the HumanCandidates "
                         "the humans were sampled from")
    return candidate, count


def human_heatmap(humans: HumanCandidates, candidate, count=None, *,
                  bounds: tuple[float, float, float, float], resolution: float = 0.25,
                  ) -> tuple[np.ndarray, tuple[float, ...]]:
    """Where the sampled humans stand or sit: their origins' xy weighted by counts.

    Args:
        humans: the candidate set C the humans were drawn from.
        candidate: ``(K,)`` candidate indices; count: ``(K,)`` counts (default 1 each).
        bounds: ``(xmin, ymin, xmax, ymax)`` (m); resolution: cell size (m).

    Returns:
        ``(density (H, W), extent)``, summing to 1.
    """
    candidate, count = _human_counts(candidate, count, humans)
    xy = humans.xy[candidate].double().cpu().numpy()
    return histogram2d(xy, count, bounds, check_resolution(resolution), "human_heatmap")


def plot_sampled_humans(humans: HumanCandidates, candidate, count=None, ax=None, *,
                        top_k: int = 5, resolution: float = 0.25,
                        bounds: tuple[float, float, float, float] | None = None,
                        legend: bool = True):
    """Sampled humans over a top view (Fig. 8): the ``top_k`` most sampled as skeletons
    projected to x-y with an arrow of their heading (red standing, blue sitting, opacity
    by count), the rest as a heatmap of their positions weighted by counts.

    Args:
        humans: the candidate set C; candidate ``(K,)`` indices into it; count ``(K,)``.
        bounds: heatmap extent ``(xmin, ymin, xmax, ymax)`` (default: the current limits).

    Returns the Axes (limits unchanged).
    """
    candidate, count = _human_counts(candidate, count, humans)
    ax = new_axes(ax, (6.0, 6.0))
    limits = ax.get_xlim(), ax.get_ylim()
    if bounds is None:
        bounds = (limits[0][0], limits[1][0], limits[0][1], limits[1][1])
    order = np.argsort(-count, kind="stable")
    top, rest = order[:max(0, top_k)], order[max(0, top_k):]
    if len(rest) and count[rest].sum() > 0:
        density, extent = human_heatmap(humans, candidate[rest], count[rest], bounds=bounds,
                                        resolution=resolution)
        plot_heatmap(np.ma.masked_equal(density, 0.0), extent, ax, cmap=colour_cmap("#7a3b8f"),
                     zorder=2.5)
    if len(top):
        joints = humans.joints(candidate[top]).double().cpu().numpy()
        sitting = humans.is_sitting[candidate[top]].cpu().numpy()
        yaw = humans.yaw[candidate[top]].double().cpu().numpy()
        peak = float(count[top].max()) or 1.0
        for k in range(len(top)):
            plot_skeleton(ax, joints[k], "top", heading=float(yaw[k]),
                          colour=SITTING_COLOUR if sitting[k] else STANDING_COLOUR,
                          alpha=0.35 + 0.65 * float(count[top[k]]) / peak, linewidth=1.2)
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    if legend:
        handles = [Line2D([], [], color=STANDING_COLOUR, label="standing human"),
                   Line2D([], [], color=SITTING_COLOUR, label="sitting human")]
        add_legend(ax, handles, loc="lower left", bbox_to_anchor=(1.0, 0.0))
    return ax


# ------------------------------------------------------------------------- arrangement
def _check_result(result, name: str = "result") -> None:
    if not getattr(result, "candidates", None) or not getattr(result, "density", None):
        raise ValueError(f"argument {name!r} has no placed objects (empty candidates or "
                         "density); nothing to draw")


def placement_heatmap(result, index: int, *, resolution: float = 0.1,
                      bounds: tuple[float, float, float, float] | None = None,
                      ) -> tuple[np.ndarray, tuple[float, ...]]:
    """The placement density of arranged object ``index`` on a top-view grid.

    Args:
        result: an :class:`~ilcrf_pyro.arrangement.ArrangementResult`; its
            ``candidates[index].position`` ``(P, 3)`` and ``density[index]`` ``(P,)`` are read.
        index: which requested object.
        resolution: cell size (m); bounds: ``(xmin, ymin, xmax, ymax)`` (default: the
            candidates' xy range, padded by one cell).

    Returns:
        ``(density (H, W), extent)``: the candidates' mass per cell, summing to 1 (the
        candidates' heights are marginalised).
    """
    _check_result(result)
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) \
            or not 0 <= index < len(result.candidates):
        raise ValueError(f"argument 'index' must be in [0, {len(result.candidates)}), "
                         f"got {index!r}")
    resolution = check_resolution(resolution)
    xy = np.asarray(result.candidates[index].position, dtype=float)[:, :2]
    weights = np.asarray(result.density[index], dtype=float)
    if len(xy) == 0 or weights.shape != (len(xy),):
        raise ValueError(f"argument 'result': object {index} has {len(xy)} candidates and a "
                         f"density of shape {weights.shape}")
    if bounds is None:
        lo, hi = xy.min(0) - resolution, xy.max(0) + resolution
        bounds = (lo[0], lo[1], hi[0], hi[1])
    return histogram2d(xy, weights, bounds, resolution, "placement_heatmap")


def plot_arrangement(scene: Scene, result, ax=None, *, humans: HumanCandidates | None = None,
                     top_k: int = 5, resolution: float = 0.1, human_resolution: float = 0.25,
                     title: str | None = None):
    """An arranged room from the top (Fig. 12-13).

    ``scene`` (furniture, the objects already there), then per placed object its
    placement heatmap in its category colour (opacity ~ density) and its answer as a
    star, then (given ``humans``, the candidate set the chain used:
    ``human_candidates(scene, human_grid_step, human_num_yaws)`` with :func:`arrange`'s
    arguments) the sampled humans (:func:`plot_sampled_humans`). Returns the Axes.
    """
    _check_result(result)
    ax = new_axes(ax, (6.5, 6.0))
    plot_scene_top(scene, ax, title=title or f"{scene.id}: arranged "
                   f"{', '.join(p.category for p in result.placements)}")
    bounds = _padded_bounds(scene)
    handles = []
    for i, placed in enumerate(result.placements):
        colour = category_colour(placed.category)
        density, extent = placement_heatmap(result, i, resolution=resolution, bounds=bounds)
        plot_heatmap(density / density.max(), extent, ax, cmap=colour_cmap(colour), zorder=3.5)
        ax.plot(*placed.position[:2], marker="*", markersize=11, color=colour,
                markeredgecolor="black", markeredgewidth=0.6, zorder=7)
        handles.append(Line2D([], [], marker="*", color=colour, markeredgecolor="black",
                              linestyle="none", label=f"placed {placed.category}"))
    if humans is not None and result.sampled_humans:
        plot_sampled_humans(humans, result.sampled_humans["candidate"],
                            result.sampled_humans["count"], ax, top_k=top_k,
                            resolution=human_resolution, bounds=bounds, legend=True)
    if handles:
        add_legend(ax, handles, loc="center left", bbox_to_anchor=(1.0, 0.35))
    ax.set_xlim(bounds[0], bounds[2])
    ax.set_ylim(bounds[1], bounds[3])
    return ax


def save_arrangement(scene: Scene, result, path: str | os.PathLike, *,
                     humans: HumanCandidates | None = None, top_k: int = 5,
                     resolution: float = 0.1, title: str | None = None) -> Path:
    """:func:`plot_arrangement` written to ``path`` (PNG)."""
    ax = plot_arrangement(scene, result, humans=humans, top_k=top_k, resolution=resolution,
                          title=title)
    return save_figure(ax.figure, path)
