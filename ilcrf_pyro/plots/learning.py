"""Learning progress (the paper's Fig. 7) and the humans sampled while learning (Fig. 8).

Reads a :class:`~ilcrf_pyro.learning.LearnedAffordances`: ``log_joint_trace`` and
``num_humans_trace`` (one entry per iteration), ``theta_trace`` (Theta after each
iteration) and ``humans_trace`` (per iteration and scene, the candidate indices of the
occupied humans). Iteration 0 is the start of learning (Theta =
:func:`~ilcrf_pyro.learning.initial_theta`, no humans recorded); iteration k >= 1 is the
state after k iterations.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ilcrf_pyro.humans import HumanCandidates, human_candidates
from ilcrf_pyro.plots.affordances import class_index, plot_affordance
from ilcrf_pyro.plots.common import save_figure
from ilcrf_pyro.plots.rooms import plot_sampled_humans, plot_scene_top
from ilcrf_pyro.scene import Scene


def _check_traces(affordances) -> int:
    count = len(affordances.log_joint_trace)
    if count == 0:
        raise ValueError("argument 'affordances' has no iterations recorded (empty traces)")
    return count


def plot_learning_traces(affordances, axes=None):
    """Log joint (summed over scenes) and number of occupied humans per iteration.

    ``axes``: two Axes, or None for a new figure. Returns the two Axes.
    """
    count = _check_traces(affordances)
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(8.0, 3.0))
    iterations = np.arange(1, count + 1)
    joint, humans = axes
    joint.plot(iterations, affordances.log_joint_trace, marker="o", markersize=3,
               color="#1f5fa8")
    joint.set_xlabel("iteration")
    joint.set_ylabel("log joint (all scenes)")
    joint.set_title("log joint", fontsize=9)
    humans.plot(iterations, affordances.num_humans_trace, marker="o", markersize=3,
                color="#c0392b")
    humans.set_xlabel("iteration")
    humans.set_ylabel("occupied humans (all scenes)")
    humans.set_title("number of humans", fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
    return axes


def save_learning_traces(affordances, path: str | os.PathLike) -> Path:
    """:func:`plot_learning_traces` written to ``path`` (PNG)."""
    axes = plot_learning_traces(affordances)
    axes[0].figure.tight_layout()
    return save_figure(axes[0].figure, path)


def learned_humans(affordances, scene_id: str,
                   iterations: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Humans sampled in one training scene: ``(candidate (K,), count (K,))``, the distinct
    occupied candidates over ``iterations`` (default all recorded, 1-based) and in how many
    of them each was occupied."""
    trace = list(getattr(affordances, "humans_trace", []))
    if not trace:
        raise ValueError("argument 'affordances' has no humans_trace (saved by an older "
                         "version, or no iterations)")
    if scene_id not in trace[-1]:
        raise ValueError(f"argument 'scene_id': no chain for scene {scene_id!r}; trained "
                         f"scenes: {sorted(trace[-1])}")
    iterations = range(1, len(trace) + 1) if iterations is None else list(iterations)
    bad = [k for k in iterations if not 1 <= k <= len(trace)]
    if bad or not iterations:
        raise ValueError(f"argument 'iterations' must hold iterations in [1, {len(trace)}], "
                         f"got {list(iterations)}")
    occupied = np.concatenate([np.asarray(trace[k - 1][scene_id]).reshape(-1)
                               for k in iterations])
    candidate, count = np.unique(occupied, return_counts=True)
    return candidate, count


def _scene_humans(affordances, scene: Scene, humans: HumanCandidates | None) -> HumanCandidates:
    """The candidate set of ``scene`` the learning chains used (rebuilt from the settings)."""
    if humans is not None:
        return humans
    return human_candidates(scene, affordances.settings["grid_step"],
                            affordances.settings["num_yaws"], **affordances.candidate_options)


def plot_learned_humans(scene: Scene, affordances, ax=None, *,
                        humans: HumanCandidates | None = None,
                        iterations: Sequence[int] | None = None, top_k: int = 5,
                        title: str | None = None, legend: bool = True):
    """Fig. 8: a training scene with the humans its chain sampled over ``iterations``
    (:func:`learned_humans`; most sampled as skeletons, the rest as a heatmap).
    ``humans`` defaults to the scene's candidate set with the run's grid_step and num_yaws.
    Returns the Axes."""
    candidate, count = learned_humans(affordances, scene.id, iterations)
    ax = plot_scene_top(scene, ax, title=title or f"{scene.id}: sampled humans",
                        legend=legend, label_furniture=legend)
    xmin, ymin, xmax, ymax = scene.bounds()
    plot_sampled_humans(_scene_humans(affordances, scene, humans), candidate, count, ax,
                        top_k=top_k, bounds=(xmin - 0.3, ymin - 0.3, xmax + 0.3, ymax + 0.3),
                        legend=legend)
    return ax


def save_learning_progress(affordances, class_name: str, path: str | os.PathLike, *,
                           iterations: Sequence[int] | None = None, scene: Scene | None = None,
                           humans: HumanCandidates | None = None, view: str = "top",
                           pose: str | int = "standing", resolution: float = 0.1,
                           top_k: int = 3) -> Path:
    """Fig. 7: the affordance of ``class_name`` at a few iterations (top row; default up
    to four, evenly spaced from 0 to the last) and, given a training ``scene``, the humans
    sampled in it at the same iterations (bottom row; iteration 0 shows the empty scene).
    """
    count = _check_traces(affordances)
    class_index(affordances, class_name)
    if iterations is None:
        iterations = sorted({round(float(v)) for v in np.linspace(0, count, min(4, count + 1))})
    iterations = list(iterations)
    if not iterations:
        raise ValueError("argument 'iterations' is empty; nothing to draw")
    rows = 1 if scene is None else 2
    fig, axes = plt.subplots(rows, len(iterations), figsize=(3.0 * len(iterations), 3.0 * rows),
                             squeeze=False)
    for ax, k in zip(axes[0], iterations, strict=True):
        plot_affordance(affordances, class_name, view, ax, resolution=resolution, pose=pose,
                        iteration=k, title=f"{class_name}, iteration {k}")
    if scene is not None:
        candidates = _scene_humans(affordances, scene, humans)
        for ax, k in zip(axes[1], iterations, strict=True):
            if k == 0:
                plot_scene_top(scene, ax, legend=False, label_furniture=False,
                               title="iteration 0 (no humans yet)")
            else:
                plot_learned_humans(scene, affordances, ax, humans=candidates, iterations=[k],
                                    top_k=top_k, title=f"humans, iteration {k}", legend=False)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)
