"""Label one room's point-cloud segments with a labeler trained on other rooms (Table 2's
``ilcrf`` row, one room at a time).

:func:`label_room` runs the whole pipeline: the rooms are sampled into point clouds and
segment graphs (:func:`~ilcrf_pyro.labeling.segments.room_segments`, one segment per
object, the floor included), quantile stumps are fitted on the training graphs, the
affordances are learned on the training rooms and Algorithm 1 appends each segment's
affordance topic proportions (:mod:`~ilcrf_pyro.labeling.affordance_features`), and a
:class:`~ilcrf_pyro.labeling.crf.CRFLabeler` trained on the training graphs labels the
test room. ``ilcrf label`` and the demo call it.

Small settings, chosen for a room in seconds on a laptop: 250 points per square metre,
a 0.6 m human grid with 4 yaws, one sweep per learning iteration, 6 Algorithm 1 sweeps
(2 burn-in), C = 10 and edge_C = 1.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
from tqdm.auto import tqdm

from ilcrf_pyro.labeling.affordance_features import (
    dataset_affordance_features,
    fit_room_affordances,
)
from ilcrf_pyro.labeling.binning import QuantileStumps
from ilcrf_pyro.labeling.crf import CRFLabeler
from ilcrf_pyro.labeling.graphs import UNLABELED
from ilcrf_pyro.labeling.metrics import labeling_metrics
from ilcrf_pyro.labeling.segments import room_segments, thor_label_classes
from ilcrf_pyro.scene import Scene


def label_room(train_scenes: Sequence[Scene], test_scene: Scene, *, use_affordances: bool = True,
               context: str = "none", seed: int = 0, epochs: int = 8,
               iterations: int = 3, min_count: int = 3, progress: bool = False) -> dict:
    """Train a :class:`CRFLabeler` on ``train_scenes``' point-cloud segments (binned
    appearance, plus Algorithm 1's affordance features if ``use_affordances``) and label
    ``test_scene``'s segments (module docstring).

    Args:
        train_scenes: the training rooms; test_scene: the room to label.
        use_affordances: add the affordance features (human context).
        context: the labeler's edges, ``"none"`` (node-only) or ``"full"``.
        seed: the seed of the point clouds, the chains and the labeler.
        epochs: BCFW passes of the labeler; iterations: affordance learning iterations.
        min_count: classes with fewer training segments are not in the label set.
        progress: progress bars.

    Returns:
        A JSON-ready dict: ``scene``, ``train_rooms``, ``classes``, ``use_affordances``,
        ``context``, ``accuracy`` (percent of the labeled segments), ``micro``,
        ``macro_precision``, ``macro_recall``, ``num_scored``, ``confusion`` (K x K),
        ``segments`` (per segment: ``segment``, ``object``, ``predicted``, ``truth``) and
        ``timings`` (seconds of the graphs, the features and the CRF).
    """
    timings: dict = {}
    tick = time.perf_counter()
    classes = thor_label_classes(list(train_scenes), min_count)
    rooms = [room_segments(scene, classes, seed=seed + k, points_per_m2=250.0)
             for k, scene in enumerate(tqdm([*train_scenes, test_scene], desc="segment graphs",
                                            disable=not progress))]
    train, test = rooms[:-1], rooms[-1]
    timings["graphs_s"] = time.perf_counter() - tick
    tick = time.perf_counter()
    stumps = QuantileStumps(5, nodes=True, edges=context != "none").fit(
        [r.graph for r in train])
    graphs = stumps.transform([r.graph for r in rooms])
    k = len(classes)
    if use_affordances:
        learned = fit_room_affordances(train, classes, num_iterations=iterations,
                                       sweeps_per_iteration=1, grid_step=0.6, num_yaws=4,
                                       seed=seed, progress=progress)
        extra = dataset_affordance_features(rooms, learned, seed=seed, classes=classes,
                                            progress=progress, num_sweeps=6, burn_in=2,
                                            grid_step=0.6, num_yaws=4)
        names = tuple(f"affordance_{name}" for name in classes)
        graphs = [g.with_node_features(a, names if g.feature_names is not None else None)
                  for g, a in zip(graphs, extra, strict=True)]
    timings["features_s"] = time.perf_counter() - tick
    tick = time.perf_counter()
    labeler = CRFLabeler(context, num_classes=k, C=10.0, edge_C=1.0, max_epochs=epochs,
                         seed=seed, progress=False).fit(graphs[:-1])
    predicted = np.asarray(labeler.predict([graphs[-1]])[0])
    timings["crf_s"] = time.perf_counter() - tick
    truth = test.graph.labels
    metrics = labeling_metrics(truth, predicted, k)
    names = [o.id for o in test_scene.all_objects] + ["floor"]
    segments = [{"segment": int(i), "object": names[i] if i < len(names) else str(i),
                 "predicted": classes[int(p)],
                 "truth": None if t == UNLABELED else classes[int(t)]}
                for i, (p, t) in enumerate(zip(predicted, truth, strict=True))]
    scored = truth != UNLABELED
    accuracy = float((predicted[scored] == truth[scored]).mean() * 100) if scored.any() \
        else math.nan
    return {"scene": test_scene.id, "train_rooms": [s.id for s in train_scenes],
            "classes": list(classes), "use_affordances": use_affordances, "context": context,
            "accuracy": accuracy, "micro": metrics["micro"],
            "macro_precision": metrics["macro_precision"],
            "macro_recall": metrics["macro_recall"], "num_scored": int(scored.sum()),
            "confusion": np.asarray(metrics["confusion"]).tolist(), "segments": segments,
            "timings": {key: round(v, 3) for key, v in timings.items()}}


__all__ = ["label_room"]
