"""Table 2 on the real Cornell RGB-D features: 4-fold cross-validation by scene.

Rows (the published ones that these features allow):

* ``"majority"``: every segment gets the most frequent class of the training folds.
* ``"node_only"``: :class:`~ilcrf_pyro.labeling.crf.CRFLabeler` without edges on binned
  appearance: home uses the svm-struct files' own binned features (520 stumps); office
  has none, so its 52 raw features are binned into 10 cumulative quantile stumps fitted
  on the training folds (:class:`~ilcrf_pyro.labeling.binning.QuantileStumps`).
* ``"node_only_raw"``: the same on the raw features, standardised on the training folds
  (the issue's "raw or binned"; linear in raw features is much weaker).
* ``"context"``: the parsimonious object-object CRF of Koppula et al. (2011) on the
  svm-struct edge graphs (segments closer than 0.15 m; the first ``num_assoc`` binned
  edge features associative, active only between parts of one object of
  ``objectmap.txt``). Home only: the office features carry no position and no edge file,
  so no object-object graph can be built from them; the office row is ``None`` with
  that reason.

Measures are pooled over the test segments of the four folds (each scene is tested
once; :func:`~ilcrf_pyro.labeling.metrics.labeling_metrics`), and given per fold too.
One setting of the labeler for every row and room: ``C`` = :data:`DEFAULT_C`, chosen on
home node-only among C = 1, 10, 30, 100, and for the context row ``edge_C`` =
:data:`DEFAULT_EDGE_C`, chosen on home context among 0.1, 0.3, 1, 3, 10 (micro 59.3,
61.6, 63.0, 62.8, 59.3), both looking at these same folds (28 scenes leave no separate
validation set), so those rows are optimistic by that choice.

Each (fold, row) is an independent task (:func:`evaluate_fold_row`), run in this process,
on a Dask ``LocalCluster`` or on an existing cluster by
:func:`~ilcrf_pyro.distributed.run_tasks`, optionally written to and resumed from a
results folder; the numbers do not depend on where they ran.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np
import torch

from ilcrf_pyro.data.cornell import NUM_CLASSES, NUM_FOLDS, CornellDataset, CornellScene
from ilcrf_pyro.distributed import Task, run_tasks
from ilcrf_pyro.labeling.binning import QuantileStumps
from ilcrf_pyro.labeling.crf import CRFLabeler
from ilcrf_pyro.labeling.graphs import SegmentGraph
from ilcrf_pyro.labeling.metrics import PAPER_TABLE2, labeling_metrics, summary

ROWS = ("majority", "node_only", "node_only_raw", "context")
DEFAULT_C = 10.0
#: ``edge_C`` of the context row: the edge weights (K^2 per edge feature, 124k on home)
#: are regularised 10 times more than the node weights.
DEFAULT_EDGE_C = 1.0
#: Labeler passes (block-coordinate Frank-Wolfe) per fit.
DEFAULT_EPOCHS = {"none": 100, "parsimonious": 60}
QUICK_EPOCHS = {"none": 10, "parsimonious": 3}
NO_CONTEXT_REASON = ("the office features carry no segment position and the data has no "
                     "office edge graph, so no object-object context can be built")

#: Our row -> the paper's Table 2 row it stands beside (:data:`PAPER_TABLE2`).
PAPER_ROWS = {"majority": "max_class", "node_only": "appearance",
              "context": "appearance_context", "ilcrf": "ilcrf"}



def published(room: str, row: str) -> tuple[float, float, float]:
    """The paper's (micro, macro P, macro R) of ``row`` (a key of :data:`PAPER_ROWS`)."""
    values = PAPER_TABLE2[PAPER_ROWS[row]]
    return values[:3] if room == "office" else values[3:]


def scene_graph(scene: CornellScene, room: str, features: str) -> SegmentGraph:
    """One scene as a :class:`SegmentGraph`: ``features`` ``"raw"`` (52 columns) or
    ``"svmstruct"`` (home: the binned 520 columns, with the svm-struct edges).

    Unevaluated segments keep their rows with label ``UNLABELED``; they have no binned
    row in the svm-struct files, so there they get zeros (and are never scored).
    """
    name = f"{room}/scene_{scene.scene}"
    if features == "raw":
        return SegmentGraph(name, scene.node_features, np.zeros((0, 2), np.int64),
                            np.zeros((0, 0)), scene.labels, scene.segment_ids)
    if scene.binned_node_features is None:
        raise ValueError(f"{name}: no svm-struct (binned) features; only home has them")
    nodes = np.where(scene.evaluated[:, None], scene.binned_node_features, 0.0)
    return SegmentGraph(name, nodes, scene.edges, scene.edge_features, scene.labels,
                        scene.segment_ids)


def cornell_cv(dataset: CornellDataset, *, rows: Sequence[str] = ROWS, C: float = DEFAULT_C,
               edge_C: float = DEFAULT_EDGE_C, epochs: dict[str, int] | None = None,
               seed: int = 0, folds: Sequence[int] | None = None, threads: int = 1,
               workers: int | None = 1, scheduler: str | None = None,
               results_dir: str | os.PathLike | None = None, resume: bool = False,
               progress: bool = True) -> dict:
    """Cross-validate the ``rows`` on one room; returns a JSON-ready dict.

    Every (fold, row) is one task, keyed ``{"room", "fold", "model": row, "seed"}``
    (:func:`evaluate_fold_row`: the row's features and labeler fitted on the fold's
    training scenes, its predictions on the test scenes); they run through
    :func:`~ilcrf_pyro.distributed.run_tasks` with ``workers``, ``scheduler``,
    ``results_dir``, ``resume`` and ``progress`` (1 worker: in this process), each with
    ``threads`` torch threads. A task's randomness comes from ``seed`` only, so the dict
    is the same wherever they ran (``seconds`` aside).

    Keys: ``"rows"`` (row -> ``{"micro", "macro_precision", "macro_recall", "confusion",
    "precision", "recall", "support", "per_fold", "seconds"}``, or ``None`` with a
    ``"rows_reason"`` entry: context on office), ``"class_names"``, ``"num_scenes"``,
    ``"num_evaluated"``, ``"settings"``, ``"failures"`` (``[{"room", "fold", "model",
    "seed", "error"}]``). ``folds`` restricts the run to some of the 4 splits (quick
    runs); measures then pool those folds' test scenes. A failed task's fold is left out
    of its row (``per_fold`` None there; the row is None if no fold is left);
    ``seconds`` is the sum of the row's tasks' run times.
    """
    unknown = sorted(set(rows) - set(ROWS))
    if unknown:
        raise ValueError(f"cornell_cv: unknown rows {unknown}; choose from {ROWS}")
    epochs = {**DEFAULT_EPOCHS, **(epochs or {})}
    folds = list(range(NUM_FOLDS)) if folds is None else list(folds)
    result = {"room": dataset.room, "class_names": list(dataset.class_names),
              "num_scenes": len(dataset), "num_evaluated": dataset.num_evaluated,
              "settings": {"C": C, "edge_C": edge_C, "epochs": epochs, "seed": seed,
                           "folds": folds},
              "rows": {}}
    computed = []
    for row in rows:
        if row == "context" and dataset.scenes[0].edges is None:
            result["rows"][row] = None
            result["rows_reason"] = {row: NO_CONTEXT_REASON}
        else:
            computed.append(row)
    jobs = []
    for fold in folds:
        train, test = dataset.split(fold)
        jobs += [Task({"room": dataset.room, "fold": fold, "model": row, "seed": seed},
                      (row, dataset.room, train, test, dataset.same_object),
                      {"C": C, "edge_C": edge_C, "epochs": epochs, "seed": seed,
                       "threads": threads})
                 for row in computed]
    report = run_tasks(jobs, evaluate_fold_row, scheduler=scheduler, workers=workers,
                       results_dir=results_dir, resume=resume, progress=progress,
                       description=f"{dataset.room} folds x rows")
    outputs = {(job.key["fold"], job.key["model"]): output
               for job, output in zip(jobs, report.results, strict=True)}
    for row in computed:
        done = [outputs[fold, row] for fold in folds if outputs[fold, row] is not None]
        if not done:
            result["rows"][row] = None
            continue
        metrics = labeling_metrics(np.concatenate([o["truth"] for o in done]),
                                   np.concatenate([o["predicted"] for o in done]),
                                   NUM_CLASSES)
        per_fold = [None if outputs[fold, row] is None else
                    summary(labeling_metrics(outputs[fold, row]["truth"],
                                             outputs[fold, row]["predicted"], NUM_CLASSES))
                    for fold in folds]
        result["rows"][row] = {**summary(metrics), "confusion": metrics["confusion"],
                               "precision": metrics["precision"], "recall": metrics["recall"],
                               "support": metrics["support"], "per_fold": per_fold,
                               "seconds": sum(o["seconds"] for o in done)}
    result["failures"] = [{**failure.key, "error": failure.error}
                          for failure in report.failures]
    return result


def evaluate_fold_row(row: str, room: str, train: list[CornellScene], test: list[CornellScene],
                      same_object: np.ndarray, *, C: float, edge_C: float,
                      epochs: dict[str, int], seed: int, threads: int = 1) -> dict:
    """One task of :func:`cornell_cv`: ``row`` fitted on ``train``, scored on ``test``,
    with ``threads`` torch threads (set here; :func:`~ilcrf_pyro.distributed.run_tasks`
    restores them after an in-process task).

    Returns JSON values: ``{"truth", "predicted"}`` (class indices of the evaluated test
    segments, scene after scene) and ``"seconds"``.
    """
    start = time.perf_counter()
    torch.set_num_threads(threads)
    truth, predicted = _run_row(row, room, train, test, same_object, C, edge_C, epochs, seed)
    return {"truth": truth.tolist(), "predicted": predicted.tolist(),
            "seconds": time.perf_counter() - start}


def _run_row(row: str, room: str, train: list[CornellScene], test: list[CornellScene],
             same_object: np.ndarray, C: float, edge_C: float, epochs: dict[str, int],
             seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(truth, prediction) over the evaluated test segments of one fold."""
    truth = np.concatenate([s.labels[s.evaluated] for s in test])
    if row == "majority":
        counts = np.bincount(np.concatenate([s.labels[s.evaluated] for s in train]),
                             minlength=NUM_CLASSES)
        return truth, np.full(len(truth), int(np.argmax(counts)))
    train_graphs, test_graphs = _features(row, room, train, test)
    context = "parsimonious" if row == "context" else "none"
    labeler = CRFLabeler(context, num_classes=NUM_CLASSES, C=C, edge_C=edge_C,
                         max_epochs=epochs[context],
                         seed=seed, same_object=same_object,
                         num_assoc=train[0].num_assoc or 0)
    predicted = labeler.fit(train_graphs).predict(test_graphs)
    return truth, np.concatenate([p[s.evaluated] for p, s in zip(predicted, test, strict=True)])


def _features(row: str, room: str, train: list[CornellScene],
              test: list[CornellScene]) -> tuple[list[SegmentGraph], list[SegmentGraph]]:
    if row in ("node_only", "context") and train[0].binned_node_features is not None:
        return ([scene_graph(s, room, "svmstruct") for s in train],
                [scene_graph(s, room, "svmstruct") for s in test])
    train_graphs = [scene_graph(s, room, "raw") for s in train]
    test_graphs = [scene_graph(s, room, "raw") for s in test]
    if row == "node_only_raw":
        return _standardised(train_graphs, test_graphs)
    stumps = QuantileStumps(10).fit(train_graphs)
    return stumps.transform(train_graphs), stumps.transform(test_graphs)


def _standardised(train: list[SegmentGraph],
                  test: list[SegmentGraph]) -> tuple[list[SegmentGraph], list[SegmentGraph]]:
    """Raw features minus the training mean, over the training std (constant columns: 1)."""
    values = np.concatenate([g.node_features for g in train])
    mean, std = values.mean(0), values.std(0)
    std = np.where(std > 0, std, 1.0)

    def scaled(graph: SegmentGraph) -> SegmentGraph:
        return SegmentGraph(graph.name, (graph.node_features - mean) / std, graph.edges,
                            graph.edge_features, graph.labels, graph.segment_ids)

    return [scaled(g) for g in train], [scaled(g) for g in test]
