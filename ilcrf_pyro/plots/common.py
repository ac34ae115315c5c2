"""Shared pieces of the figures: the backend, atomic saving, colours, heatmaps, skeletons.

Heatmaps are ``(H, W)`` float64 arrays with rows along the vertical image axis (y in
a top view, z in a side view) and columns along x, drawn with ``origin="lower"``
over an ``extent = (left, right, bottom, top)`` in metres, as ``imshow`` takes it.
"""

from __future__ import annotations

import os
import zlib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no screen on servers and CI; notebooks pick their own backend

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LinearSegmentedColormap

from ilcrf_pyro.humans import BONES as HUMAN_BONES
from ilcrf_pyro.humans import JOINT_NAMES
from ilcrf_pyro.io import atomic_output

FURNITURE_FACE = "#d9d4c7"
FURNITURE_EDGE = "#6b6454"
SEAT_FACE = "#b7c9e2"
#: Colours of sampled humans by posture (every figure).
STANDING_COLOUR = "#c0392b"
SITTING_COLOUR = "#1f5fa8"
#: Colour map of every density heatmap.
HEATMAP_CMAP = "magma"

#: Lines drawn for a skeleton: its bones (:data:`~ilcrf_pyro.humans.BONES`) and the pelvis.
BONES = (*map(tuple, HUMAN_BONES.tolist()),
         (JOINT_NAMES.index("left_hip"), JOINT_NAMES.index("right_hip")))


def category_colour(category: str) -> tuple[float, float, float, float]:
    """A stable colour per category (same name, same colour in every figure)."""
    cmap = plt.get_cmap("tab20")
    return cmap(zlib.crc32(category.encode()) % cmap.N)


def save_figure(fig, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Save ``fig`` as PNG atomically and close it."""
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    plt.close(fig)
    return Path(path)


def new_axes(ax, figsize=(4.0, 4.0)):
    """``ax``, or the axes of a new figure of ``figsize`` inches."""
    if ax is None:
        _, ax = plt.subplots(figsize=figsize)
    return ax


def normalise(mass: np.ndarray, name: str) -> np.ndarray:
    """``mass`` (non-negative) divided by its sum, float64; ``ValueError`` if it sums to 0."""
    mass = np.clip(np.asarray(mass, dtype=np.float64), 0.0, None)
    total = float(mass.sum())
    if not np.isfinite(total) or total <= 0.0:
        raise ValueError(f"{name}: the density has no mass on the grid")
    return mass / total


def histogram2d(xy: np.ndarray, weights: np.ndarray, bounds: tuple[float, float, float, float],
                resolution: float, name: str) -> tuple[np.ndarray, tuple[float, ...]]:
    """A normalised 2D histogram of weighted points.

    Args:
        xy: ``(K, 2)`` points (m); weights: ``(K,)`` non-negative weights.
        bounds: ``(xmin, ymin, xmax, ymax)`` of the grid (m); resolution: cell size (m).

    Returns:
        ``(density (H, W), extent)``: the weights per cell divided by their total (sums
        to 1; points outside ``bounds`` are dropped), rows along y, and
        ``extent = (xmin, xmax, ymin, ymax)`` of the cells.
    """
    xmin, ymin, xmax, ymax = bounds
    nx = max(1, int(np.ceil((xmax - xmin) / resolution - 1e-9)))
    ny = max(1, int(np.ceil((ymax - ymin) / resolution - 1e-9)))
    x_edges = xmin + resolution * np.arange(nx + 1)
    y_edges = ymin + resolution * np.arange(ny + 1)
    mass, _, _ = np.histogram2d(xy[:, 1], xy[:, 0], bins=(y_edges, x_edges), weights=weights)
    return normalise(mass, name), (x_edges[0], x_edges[-1], y_edges[0], y_edges[-1])


def check_resolution(resolution: float, name: str = "resolution") -> float:
    """``resolution`` as a positive finite float, or ``ValueError`` naming the argument."""
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float)) \
            or not np.isfinite(resolution) or resolution <= 0:
        raise ValueError(f"argument {name!r} must be a finite number > 0 (metres), "
                         f"got {resolution!r}")
    return float(resolution)


def plot_heatmap(density: np.ndarray, extent, ax=None, *, cmap=HEATMAP_CMAP, alpha: float = 1.0,
                 title: str | None = None, xlabel: str = "x (m)", ylabel: str = "y (m)",
                 colorbar: bool = False, zorder: float = 0.5):
    """``density`` ``(H, W)`` over ``extent`` (m) with ``origin="lower"``; returns the Axes."""
    ax = new_axes(ax)
    image = ax.imshow(density, extent=extent, origin="lower", cmap=cmap, alpha=alpha,
                      interpolation="nearest", aspect="equal", zorder=zorder)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=8)
    if colorbar:
        ax.figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="probability per cell")
    return ax


def colour_cmap(colour) -> LinearSegmentedColormap:
    """Transparent-to-``colour`` colour map (for overlaying densities of several objects)."""
    rgba = matplotlib.colors.to_rgba(colour)
    return LinearSegmentedColormap.from_list(
        "fade", [(rgba[0], rgba[1], rgba[2], 0.0), (rgba[0], rgba[1], rgba[2], 0.85)])


def plot_skeleton(ax, joints, view: str = "top", *, colour=STANDING_COLOUR, linewidth=1.0,
                  heading: float | None = None, alpha: float = 1.0, zorder: float = 6):
    """Draw one skeleton ``joints`` ``(15, 3)`` (m) projected to x-y (``"top"``) or x-z
    (``"side"``), with an arrow of the facing direction ``heading`` (rad) from the torso
    in the top view. Returns the Axes."""
    joints = np.asarray(joints, dtype=float)
    axes = (0, 1) if view == "top" else (0, 2)
    segments = joints[np.asarray(BONES)][..., axes]  # (B, 2, 2)
    for segment in segments:
        ax.plot(segment[:, 0], segment[:, 1], color=colour, linewidth=linewidth, alpha=alpha,
                solid_capstyle="round", zorder=zorder)
    head = joints[JOINT_NAMES.index("head")][list(axes)]
    ax.plot(*head, "o", color=colour, markersize=2.5 * linewidth, alpha=alpha, zorder=zorder)
    if heading is not None and view == "top":
        torso = joints[JOINT_NAMES.index("torso")][:2]
        ax.annotate("", xy=(torso[0] + 0.35 * np.cos(heading), torso[1] + 0.35 * np.sin(heading)),
                    xytext=tuple(torso), zorder=zorder,
                    arrowprops={"arrowstyle": "->", "color": colour, "lw": linewidth,
                                "alpha": alpha})
    return ax


def add_legend(ax, handles, **kwargs):
    """Add a legend of ``handles`` to ``ax``, keeping the legend already there."""
    old = ax.get_legend()
    if old is not None:
        ax.add_artist(old)
    return ax.legend(handles=handles, fontsize=5, frameon=False, **kwargs)
