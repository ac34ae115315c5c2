"""Learned affordances as heatmaps (the paper's Fig. 5, 9) and the object-object relations
they imply (Fig. 10).

The box
-------
A 5 m x 5 m x 3 m box (:data:`BOX_SIZE`): x and y in [-2.5, 2.5] m, heights z in
[0, 3] m above the floor. The human stands (or sits) at the centre facing +x (to the
right): a configuration h = (0, 0, z0, yaw 0, pose) with z0 = 0 for a standing pose
and :data:`~ilcrf_pyro.humans.NOMINAL_SEAT_HEIGHT` for a sitting one (the prototypes'
seat height); psi is measured from its reference joint (the torso,
:data:`~ilcrf_pyro.humans.REFERENCE_JOINT`), exactly as the samplers do. The box is cut
into cells of about ``resolution`` metres (an odd number across x and y, so that the
centre is a cell centre), and the density is evaluated at the cell centres with
:func:`~ilcrf_pyro.affordances.relative_features` and
:func:`~ilcrf_pyro.affordances.affordance_log_density`.

Orientation
-----------
A heatmap shows where an object is, whatever its yaw. The orientation term psi_ori
does not depend on the object's position (o = object yaw - human yaw), so for one
human it is a constant factor; integrating it over the object's yaw gives 1 (it is a
normalised von Mises). The grid therefore evaluates the objects at their preferred
yaw (human yaw + mu_o), which changes the heatmap by a constant only, removed by the
normalisation. In a relation P(x_i | x_j) the *given* object's yaw (0: facing +x) is
fixed and its orientation term does vary with the human's yaw, so it is kept.

Normalisation
-------------
Each heatmap is a probability mass function over its cells: exp(log psi - max) summed
over the marginalised axis (height for a top view, y for a side view), divided by the
total (float64). Cells have equal volume, so this is the density integrated per cell
(to the midpoint rule) for affordances of the ``"location"`` form, a density over the
object's relative location; for the ``"features"`` ablation (a density over (d, r, o, v))
the same masses are not a density over space: they overweight far cells by d.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch

from ilcrf_pyro.affordances import (
    AffordanceParams,
    affordance_log_density,
    relative_features,
)
from ilcrf_pyro.humans import (
    NOMINAL_SEAT_HEIGHT,
    POSE_NAMES,
    REFERENCE_JOINT,
    SITTING,
    place_skeleton,
)
from ilcrf_pyro.plots.common import (
    category_colour,
    check_resolution,
    normalise,
    plot_heatmap,
    plot_skeleton,
    save_figure,
)

#: (x, y, z) size of the box, metres: x, y centred on the human, z from the floor.
BOX_SIZE = (5.0, 5.0, 3.0)
#: The two pose options by name (any pose name or id is accepted too).
POSE_OPTIONS = {"standing": POSE_NAMES.index("stand_upright"),
                "sitting": POSE_NAMES.index("sit_upright")}
VIEWS = ("top", "side")
#: Colour of the human drawn over affordance heatmaps (visible on the colour map).
HUMAN_ON_HEATMAP = "#3fd3ff"

_DTYPE = torch.float64


# --------------------------------------------------------------------------- arguments
def pose_id(pose: str | int) -> int:
    """``"standing"``/``"sitting"``, a :data:`POSE_NAMES` name or a pose id -> the pose id."""
    if isinstance(pose, str):
        if pose in POSE_OPTIONS:
            return POSE_OPTIONS[pose]
        if pose in POSE_NAMES:
            return POSE_NAMES.index(pose)
    elif isinstance(pose, (int, np.integer)) and not isinstance(pose, bool) \
            and 0 <= pose < len(POSE_NAMES):
        return int(pose)
    raise ValueError(f"argument 'pose' must be one of {sorted(POSE_OPTIONS)}, a pose name "
                     f"{POSE_NAMES} or an id in [0, {len(POSE_NAMES)}), got {pose!r}")


def pose_label(pose: str | int) -> str:
    """A short name of a pose option for titles."""
    return pose if isinstance(pose, str) else POSE_NAMES[pose_id(pose)]


def class_index(affordances, class_name: str, name: str = "class_name") -> int:
    """Row of ``class_name`` in ``affordances.theta``; ``ValueError`` naming ``name``."""
    classes = list(affordances.classes)
    if class_name not in classes:
        raise ValueError(f"argument {name!r}: unknown class {class_name!r}; the affordances "
                         f"have {classes}")
    return classes.index(class_name)


def theta_at(affordances, iteration: int | None = None) -> AffordanceParams:
    """Theta after ``iteration`` learning iterations.

    ``None``: the final Theta; 0: the start of learning
    (:func:`~ilcrf_pyro.learning.initial_theta`); k >= 1: ``theta_trace[k - 1]``.
    """
    if iteration is None:
        return affordances.theta
    from ilcrf_pyro.learning import initial_theta  # plots must not import learning eagerly

    trace = list(getattr(affordances, "theta_trace", []))
    if isinstance(iteration, bool) or not isinstance(iteration, (int, np.integer)) \
            or not 0 <= iteration <= len(trace):
        raise ValueError(f"argument 'iteration' must be in [0, {len(trace)}] (the recorded "
                         f"theta_trace), got {iteration!r}")
    if iteration == 0:
        return initial_theta(affordances.prior, len(affordances.classes))
    return AffordanceParams(trace[iteration - 1])


def _check_view(view: str) -> str:
    if view not in VIEWS:
        raise ValueError(f"argument 'view' must be one of {VIEWS}, got {view!r}")
    return view


# --------------------------------------------------------------------------- grids
#: The most cells a heatmap's box may have (the relation heatmaps hold a few tensors of
#: about 4 times as many entries per yaw).
MAX_BOX_CELLS = 2_000_000


def box_grid(resolution: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Cell centres of the box: ``(xy (n,), z (nz,))`` float64, n odd (0 is a centre).

    xy cells have size 5 / n ~ ``resolution``, z cells 3 / nz ~ ``resolution``. A
    resolution whose box would exceed :data:`MAX_BOX_CELLS` cells is refused up front
    (``ValueError`` with the finest resolution allowed), before any memory is taken.
    """
    resolution = check_resolution(resolution)
    n = max(1, round(BOX_SIZE[0] / resolution))
    n += 1 - n % 2
    nz = max(1, round(BOX_SIZE[2] / resolution))
    if n * n * nz > MAX_BOX_CELLS:
        finest = (BOX_SIZE[0] * BOX_SIZE[1] * BOX_SIZE[2] / MAX_BOX_CELLS) ** (1 / 3)
        raise ValueError(f"resolution {resolution:g} m gives a {n} x {n} x {nz} grid "
                         f"({n * n * nz:.3g} cells), over the budget of {MAX_BOX_CELLS:,}; "
                         f"use a resolution of at least {math.ceil(finest * 1000) / 1000:g} m")
    xy = BOX_SIZE[0] / n * (torch.arange(n, dtype=_DTYPE) + 0.5) - BOX_SIZE[0] / 2
    z = BOX_SIZE[2] / nz * (torch.arange(nz, dtype=_DTYPE) + 0.5)
    return xy, z


def _extent(view: str) -> tuple[float, float, float, float]:
    half = BOX_SIZE[0] / 2
    return (-half, half, -half, half) if view == "top" else (-half, half, 0.0, BOX_SIZE[2])


def human_origin_height(pose: int) -> float:
    """z of the local origin of a pose in the box: 0 standing, the nominal seat height sitting."""
    return NOMINAL_SEAT_HEIGHT if pose in SITTING else 0.0


def human_skeleton(pose: str | int, yaw=0.0) -> torch.Tensor:
    """Joints ``(..., 15, 3)`` of the box's human (at the centre) for yaws ``yaw`` ``(...)``."""
    pid = pose_id(pose)
    yaw = torch.as_tensor(yaw, dtype=_DTYPE)
    return place_skeleton(pid, torch.zeros_like(yaw), torch.zeros_like(yaw),
                          torch.full_like(yaw, human_origin_height(pid)), yaw)


def _marginal(mass: torch.Tensor, view: str) -> np.ndarray:
    """``(X, Y, Z)`` cell masses -> ``(Y, X)`` top or ``(Z, X)`` side image."""
    image = mass.sum(2) if view == "top" else mass.sum(1)
    return image.T.contiguous().numpy()


def affordance_heatmap(affordances, class_name: str, view: str = "top",
                       resolution: float = 0.05, pose: str | int = "standing", *,
                       iteration: int | None = None) -> tuple[np.ndarray, tuple[float, ...]]:
    """The affordance psi of ``class_name`` around a human at the box centre facing +x: a
    density over the object's location when the affordances are of that form (the
    default; ``affordances.density``), cell masses on the grid.

    Args:
        affordances: a :class:`~ilcrf_pyro.learning.LearnedAffordances`.
        class_name: a learned class.
        view: ``"top"`` (marginalised over height) or ``"side"`` (over y).
        resolution: cell size, metres (about; see :func:`box_grid`).
        pose: ``"standing"``, ``"sitting"``, a pose name or id.
        iteration: Theta after that many iterations (:func:`theta_at`); default final.

    Returns:
        ``(density, extent)``: ``(n, n)`` rows y, columns x (top) or ``(nz, n)`` rows z
        (side), float64 summing to 1; ``extent = (left, right, bottom, top)`` in metres.
    """
    index = class_index(affordances, class_name)
    _check_view(view)
    params = theta_at(affordances, iteration)[index].to(dtype=_DTYPE)
    xy, z = box_grid(resolution)
    grid = torch.stack(torch.meshgrid(xy, xy, z, indexing="ij"), dim=-1)  # (n, n, nz, 3)
    reference = human_skeleton(pose)[REFERENCE_JOINT]
    human_yaw = torch.zeros((), dtype=_DTYPE)
    features = relative_features(grid, params.mu_o[0], reference, human_yaw)
    log_psi = affordance_log_density(features, params, density=affordances.density)[..., 0]
    mass = torch.exp(log_psi - log_psi.max())
    return normalise(_marginal(mass, view), "affordance_heatmap"), _extent(view)


def relation_heatmap(affordances, class_name: str, given: str, view: str = "top",
                     resolution: float = 0.1, pose: str | int = "standing", *,
                     num_yaws: int = 8, given_height: float | None = None,
                     iteration: int | None = None) -> tuple[np.ndarray, tuple[float, ...]]:
    """Object-object relation from the affordances (Fig. 10): P(x_i | x_j) for
    i = ``class_name`` given j = ``given`` at the box centre, facing +x.

    P(x_i | x_j) ∝ Σ_h psi_i(x_i, h) psi_j(x_j, h) B_h(h), with B_h uniform over humans
    of pose ``pose`` at every xy cell centre of the box and ``num_yaws`` yaws 2 pi t / T.
    x_j = (0, 0, ``given_height``) (default: the human's torso height + mu_v of ``given``,
    its preferred height, clipped to [0, 3] m) with yaw 0; x_i runs over the box cells at
    its preferred yaw (module docstring). The humans and x_i share one lattice, so for
    each yaw the sum over positions is a 2D convolution of psi_i(offset) with
    psi_j(x_j, human at p), done with FFTs: ``O(T Z n^2 log n)`` for an ``n x n x Z`` box.

    Returns:
        ``(density, extent)`` as :func:`affordance_heatmap` (sums to 1).
    """
    i = class_index(affordances, class_name)
    j = class_index(affordances, given, "given")
    _check_view(view)
    if isinstance(num_yaws, bool) or not isinstance(num_yaws, int) or num_yaws < 1:
        raise ValueError(f"argument 'num_yaws' must be an integer >= 1, got {num_yaws!r}")
    theta = theta_at(affordances, iteration).to(dtype=_DTYPE)
    xy, z = box_grid(resolution)
    n, step = len(xy), float(xy[1] - xy[0]) if len(xy) > 1 else BOX_SIZE[0]
    yaws = 2.0 * math.pi * torch.arange(num_yaws, dtype=_DTYPE) / num_yaws
    torso = human_skeleton(pose, yaws)[:, REFERENCE_JOINT]  # (T, 3), human at the origin
    if given_height is None:
        given_height = min(max(float(torso[0, 2] + theta[j].mu_v[0]), 0.0), BOX_SIZE[2])
    # psi_i of an object at lattice offset (u, v) and height z from a human at the origin.
    offsets = step * (torch.arange(2 * n - 1, dtype=_DTYPE) - (n - 1))
    grid = torch.stack(torch.meshgrid(offsets, offsets, z, indexing="ij"), -1)
    t4 = (slice(None),) + (None,) * 3
    features = relative_features(grid[None], yaws[t4] + theta[i].mu_o[0],
                                 torso[:, None, None, None, :], yaws[t4])
    log_i = affordance_log_density(features, theta[i],
                                   density=affordances.density)[..., 0]  # (T, 2n-1, 2n-1, Z)
    # psi_j of the given object from a human whose origin is at lattice point (a, b).
    px, py = torch.meshgrid(xy, xy, indexing="ij")
    reference = torso[:, None, None, :] + torch.stack([px, py, torch.zeros_like(px)], -1)
    given_position = torch.tensor([0.0, 0.0, float(given_height)], dtype=_DTYPE)
    features_j = relative_features(given_position, torch.zeros((), dtype=_DTYPE), reference,
                                   yaws[:, None, None])
    log_j = affordance_log_density(features_j, theta[j],
                                   density=affordances.density)[..., 0]  # (T, n, n)
    psi_i = torch.exp(log_i - log_i.max())
    psi_j = torch.exp(log_j - log_j.max())
    if view == "top":
        psi_i = psi_i.sum(-1, keepdim=True)
    size = (3 * n - 2, 3 * n - 2)
    spectrum = (torch.fft.rfft2(psi_i.permute(0, 3, 1, 2), s=size)
                * torch.fft.rfft2(psi_j, s=size)[:, None])
    full = torch.fft.irfft2(spectrum, s=size).sum(0)  # (Z', 3n-2, 3n-2)
    mass = full[:, n - 1:2 * n - 1, n - 1:2 * n - 1].permute(1, 2, 0).clamp_min(0.0)
    image = mass[:, :, 0].T.contiguous().numpy() if view == "top" else _marginal(mass, "side")
    return normalise(image, "relation_heatmap"), _extent(view)


# --------------------------------------------------------------------------- figures
def _labels(view: str) -> tuple[str, str]:
    return ("x (m, human faces +x)", "y (m)") if view == "top" else ("x (m)", "z (m)")


def plot_affordance(affordances, class_name: str, view: str = "top", ax=None, *,
                    resolution: float = 0.05, pose: str | int = "standing",
                    iteration: int | None = None, skeleton: bool = True,
                    title: str | None = None):
    """:func:`affordance_heatmap` drawn with the human's skeleton (Fig. 5, 9); returns the Axes."""
    density, extent = affordance_heatmap(affordances, class_name, view, resolution, pose,
                                         iteration=iteration)
    xlabel, ylabel = _labels(view)
    ax = plot_heatmap(density, extent, ax, xlabel=xlabel, ylabel=ylabel,
                      title=title or f"{class_name} ({pose_label(pose)}, {view})")
    if skeleton:
        plot_skeleton(ax, human_skeleton(pose).numpy(), view, colour=HUMAN_ON_HEATMAP,
                      heading=0.0, linewidth=0.8)
    ax.set_xlim(extent[:2])
    ax.set_ylim(extent[2:])
    return ax


def save_affordances(affordances, path: str | os.PathLike, classes: Sequence[str] | None = None,
                     *, poses: Sequence[str | int] = ("standing", "sitting"),
                     resolution: float = 0.05, iteration: int | None = None) -> Path:
    """Fig. 9: one row per class (default all learned ones), a top and a side view per pose."""
    classes = list(affordances.classes if classes is None else classes)
    if not classes:
        raise ValueError("argument 'classes' is empty; nothing to draw")
    for name in classes:
        class_index(affordances, name, "classes")
    poses = list(poses)
    if not poses:
        raise ValueError("argument 'poses' is empty; nothing to draw")
    ncols = 2 * len(poses)
    fig, axes = plt.subplots(len(classes), ncols, figsize=(2.3 * ncols, 2.1 * len(classes)),
                             squeeze=False,
                             gridspec_kw={"width_ratios": [5.0, 5.0] * len(poses)})
    for row, name in zip(axes, classes, strict=True):
        for k, pose in enumerate(poses):
            for v, view in enumerate(VIEWS):
                plot_affordance(affordances, name, view, row[2 * k + v], resolution=resolution,
                                pose=pose, iteration=iteration)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def plot_relation(affordances, class_name: str, given: str, view: str = "top", ax=None, *,
                  resolution: float = 0.1, pose: str | int = "standing", num_yaws: int = 8,
                  given_height: float | None = None, title: str | None = None):
    """:func:`relation_heatmap` with the given object marked at the centre facing +x;
    returns the Axes."""
    density, extent = relation_heatmap(affordances, class_name, given, view, resolution, pose,
                                       num_yaws=num_yaws, given_height=given_height)
    xlabel, ylabel = _labels(view)
    ax = plot_heatmap(density, extent, ax, xlabel=xlabel.replace("human", given),
                      ylabel=ylabel, title=title or f"{class_name}-{given} ({view})")
    theta = affordances.theta
    if view == "top":
        marker_y = 0.0
    else:
        torso = human_skeleton(pose)[REFERENCE_JOINT]
        marker_y = given_height if given_height is not None else min(max(
            float(torso[2] + theta[class_index(affordances, given, 'given')].mu_v[0]), 0.0),
            BOX_SIZE[2])
    ax.plot([0.0], [marker_y], marker=">", markersize=7, color=category_colour(given),
            markeredgecolor="white", markeredgewidth=0.8, linestyle="none", zorder=6)
    ax.set_xlim(extent[:2])
    ax.set_ylim(extent[2:])
    return ax


def save_relations(affordances, pairs: Sequence[tuple[str, str]], path: str | os.PathLike, *,
                   views: Sequence[str] = VIEWS, resolution: float = 0.1,
                   pose: str | int = "standing", num_yaws: int = 8) -> Path:
    """Fig. 10: one row per ``(class_name, given)`` pair, one panel per view."""
    pairs = [tuple(pair) for pair in pairs]
    if not pairs:
        raise ValueError("argument 'pairs' is empty; nothing to draw")
    views = [_check_view(view) for view in views]
    fig, axes = plt.subplots(len(pairs), len(views), figsize=(2.6 * len(views), 2.3 * len(pairs)),
                             squeeze=False)
    for row, (name, given) in zip(axes, pairs, strict=True):
        for ax, view in zip(row, views, strict=True):
            plot_relation(affordances, name, given, view, ax, resolution=resolution, pose=pose,
                          num_yaws=num_yaws)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)

