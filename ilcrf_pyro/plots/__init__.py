"""Figures (matplotlib): rooms from the top, affordances, learning, analyses, confusion.

Every ``save_*`` function writes its PNG atomically (:func:`save_figure`) and returns
the path; every ``plot_*`` function draws into a given (or new) ``Axes`` and returns
it, so that notebooks can compose figures. Heatmap functions return the grid as
``(density (H, W), extent)`` (a probability mass function over the cells, summing to
1) so that it can be checked or drawn elsewhere.

- :mod:`~ilcrf_pyro.plots.rooms`: scenes, sampled humans, arranged objects (Fig. 8, 12, 13).
- :mod:`~ilcrf_pyro.plots.affordances`: affordance heatmaps (Fig. 5, 9) and the
  object-object relations they imply (Fig. 10).
- :mod:`~ilcrf_pyro.plots.learning`: learning progress and traces (Fig. 7).
- :mod:`~ilcrf_pyro.plots.curves`: the FLCRF / alpha_h / number-of-CRFs analyses
  (Fig. 14-16).
- :mod:`~ilcrf_pyro.plots.confusion`: confusion matrices (Fig. 11).
- :mod:`~ilcrf_pyro.plots.splits`: labeling measures over repeated shuffled splits.
"""

from ilcrf_pyro.plots.common import (  # noqa: I001  (common sets the Agg backend first)
    BONES,
    category_colour,
    plot_heatmap,
    plot_skeleton,
    save_figure,
)
from ilcrf_pyro.plots.affordances import (
    BOX_SIZE,
    POSE_OPTIONS,
    affordance_heatmap,
    box_grid,
    plot_affordance,
    plot_relation,
    relation_heatmap,
    save_affordances,
    save_relations,
    theta_at,
)
from ilcrf_pyro.plots.confusion import plot_confusion, save_confusion
from ilcrf_pyro.plots.curves import ANALYSES, load_analysis, plot_analysis, save_analyses
from ilcrf_pyro.plots.learning import (
    learned_humans,
    plot_learned_humans,
    plot_learning_traces,
    save_learning_progress,
    save_learning_traces,
)
from ilcrf_pyro.plots.rooms import (
    human_heatmap,
    placement_heatmap,
    plot_arrangement,
    plot_sampled_humans,
    plot_scene_top,
    save_arrangement,
    save_rooms_top,
)
from ilcrf_pyro.plots.splits import plot_split_spread, save_split_spread

__all__ = [
    "ANALYSES",
    "BONES",
    "BOX_SIZE",
    "POSE_OPTIONS",
    "affordance_heatmap",
    "box_grid",
    "category_colour",
    "human_heatmap",
    "learned_humans",
    "load_analysis",
    "placement_heatmap",
    "plot_affordance",
    "plot_analysis",
    "plot_arrangement",
    "plot_confusion",
    "plot_heatmap",
    "plot_learned_humans",
    "plot_learning_traces",
    "plot_relation",
    "plot_sampled_humans",
    "plot_scene_top",
    "plot_skeleton",
    "plot_split_spread",
    "relation_heatmap",
    "save_affordances",
    "save_analyses",
    "save_arrangement",
    "save_confusion",
    "save_figure",
    "save_learning_progress",
    "save_learning_traces",
    "save_relations",
    "save_rooms_top",
    "save_split_spread",
    "theta_at",
]
