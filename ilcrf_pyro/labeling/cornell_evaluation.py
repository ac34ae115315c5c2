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
once; :func:`~ilcrf_pyro.labeling.metrics.labeling_metrics`), and given per fold too,
with their mean and standard error over the folds.

**Settings are chosen by nested cross-validation**: in each outer fold the training
scenes are split again into :data:`INNER_FOLDS` inner folds (by scene, round robin in
scene order); every value of a grid is fitted on the other inner folds (with
:data:`INNER_EPOCHS` passes) and scored on the held-out one, the value with the best
pooled validation micro accuracy is kept (ties: the first in the grid), and the row is
refitted on all the training scenes with it. The
test fold never chooses anything. The node rows choose ``C`` from :data:`C_GRID` (each
on its own features); the context row takes the ``C`` that node-only chooses on the
same fold (the same node features) and chooses ``edge_C`` from :data:`EDGE_C_GRID`. Each
fold's grid, validation scores and choice are in the result (``"selection"``).

**Paired comparisons** (:data:`COMPARISONS`, a row against the row below it): on the
same test segments, McNemar's exact test on per-segment correctness, and a paired
bootstrap over test scenes for the differences of micro, macro P and macro R
(:func:`~ilcrf_pyro.labeling.metrics.paired_comparison`).

Each (fold, row) is an independent task (:func:`evaluate_fold_row`, its inner fits
included), run in this process, on a Dask ``LocalCluster`` or on an existing cluster by
:func:`~ilcrf_pyro.distributed.run_tasks`, optionally written to and resumed from a
results folder; the numbers do not depend on where they ran.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np
import torch

from ilcrf_pyro.checks import check_int, check_positive
from ilcrf_pyro.data.cornell import NUM_CLASSES, NUM_FOLDS, CornellDataset, CornellScene
from ilcrf_pyro.distributed import Task, run_tasks
from ilcrf_pyro.labeling.binning import QuantileStumps
from ilcrf_pyro.labeling.crf import CRFLabeler
from ilcrf_pyro.labeling.graphs import SegmentGraph
from ilcrf_pyro.labeling.metrics import (
    MEASURES,
    PAPER_TABLE2,
    fold_statistics,
    labeling_metrics,
    paired_comparison,
    summary,
)

ROWS = ("majority", "node_only", "node_only_raw", "context")
#: The grids that nested cross-validation chooses from (module docstring): ``C`` of the
#: node rows, ``edge_C`` of the context row (the edge weights, K^2 per edge feature, 124k
#: on home, against the node weights' C).
C_GRID = (1.0, 3.0, 10.0, 30.0, 100.0)
EDGE_C_GRID = (0.3, 1.0, 3.0)
INNER_FOLDS = 3
#: The rows :func:`repeated_cv` re-runs by default: the node rows are cheap, a context
#: row costs ~50 node-only fits per split.
REPEATED_ROWS = ("majority", "node_only")
#: The labelers train in float64: in float32 the loss-augmented decoding's near-ties
#: flipped with the order of a reduction (thread count, CPU), moving a row by up to 4
#: points between machines; float64 makes that rarer (not impossible) and costs no
#: measurable time at these sizes.
DTYPE = "float64"
#: Quick runs: small grids, two inner folds.
QUICK_GRIDS = {"C": (1.0, 10.0), "edge_C": (1.0,), "inner_folds": 2}
#: (row, the row below it): the paired comparisons of a room's table.
COMPARISONS = (("context", "node_only"), ("node_only", "node_only_raw"),
               ("node_only", "majority"))
#: Labeler passes (block-coordinate Frank-Wolfe) per fit.
DEFAULT_EPOCHS = {"none": 100, "parsimonious": 60}
#: Passes of the inner (selection) fits: the context model's are a third of the final
#: fit's, which keeps the full Cornell run within its budget (a context fit is ~50 times
#: a node-only one).
INNER_EPOCHS = {"none": 100, "parsimonious": 20}
QUICK_EPOCHS = {"none": 10, "parsimonious": 3}
NO_CONTEXT_REASON = ("the office features carry no segment position and the data has no "
                     "office edge graph, so no object-object context can be built "
                     "(experiments/office_context.py measures what node features alone "
                     "give instead)")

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


def cornell_cv(dataset: CornellDataset, *, rows: Sequence[str] = ROWS,
               C_grid: Sequence[float] = C_GRID, edge_C_grid: Sequence[float] = EDGE_C_GRID,
               inner_folds: int = INNER_FOLDS, epochs: dict[str, int] | None = None,
               inner_epochs: dict[str, int] | None = None, seed: int = 0,
               folds: Sequence[int] | None = None, threads: int = 1,
               workers: int | None = 1, scheduler: str | None = None,
               results_dir: str | os.PathLike | None = None, resume: bool = False,
               progress: bool = True) -> dict:
    """Cross-validate the ``rows`` on one room; returns a JSON-ready dict.

    Every (fold, row) is one task, keyed ``{"room", "fold_scheme", "fold", "model": row,
    "seed"}``
    (:func:`evaluate_fold_row`: the row's settings chosen on ``inner_folds`` inner folds
    of the fold's training scenes from ``C_grid`` / ``edge_C_grid`` with ``inner_epochs``
    passes (default :data:`INNER_EPOCHS`, at most ``epochs``), its features and
    labeler fitted on all the training scenes, its predictions on the test scenes); they
    run through :func:`~ilcrf_pyro.distributed.run_tasks` with ``workers``,
    ``scheduler``, ``results_dir``, ``resume`` and ``progress`` (1 worker: in this
    process), each with ``threads`` torch threads. A task's randomness comes from
    ``seed`` only, so the dict is the same wherever they ran (``seconds`` aside). A grid
    of one value is used as it is, without inner folds.

    Keys: ``"rows"`` (row -> ``{"micro", "macro_precision", "macro_recall", "fold_mean",
    "fold_se", "confusion", "precision", "recall", "support", "per_fold", "selection",
    "seconds"}``, or ``None`` with a ``"rows_reason"`` entry: context on office),
    ``"paired"`` (``"<row>_vs_<row below>"`` -> :func:`~ilcrf_pyro.labeling.metrics.
    paired_comparison`, for the :data:`COMPARISONS` whose rows both ran on every fold),
    ``"class_names"``, ``"num_scenes"``, ``"num_evaluated"``, ``"fold_scenes"`` (the
    dataset's 4 scene lists), ``"settings"`` (with the ``"fold_scheme"``),
    ``"failures"`` (``[{"room", "fold_scheme", "fold", "model", "seed", "error"}]``). ``folds``
    restricts the run to some of the 4 splits (quick runs); measures then pool those
    folds' test scenes. A failed task's fold is left out of its row (``per_fold`` None
    there; the row is None if no fold is left); ``seconds`` is the sum of the row's
    tasks' run times. ``selection[f]`` is fold f's ``{"C": {"grid", "validation_micro",
    "chosen"}, "edge_C": ...}`` (the context row has both; majority none).
    """
    result, computed, options = _prepare(dataset, rows, C_grid=C_grid,
                                         edge_C_grid=edge_C_grid, inner_folds=inner_folds,
                                         epochs=epochs, inner_epochs=inner_epochs, seed=seed,
                                         folds=folds, threads=threads)
    folds = result["settings"]["folds"]
    jobs = _fold_tasks(dataset, computed, folds, options)
    report = run_tasks(jobs, evaluate_fold_row, scheduler=scheduler, workers=workers,
                       results_dir=results_dir, resume=resume, progress=progress,
                       description=f"{dataset.room} folds x rows")
    outputs = {(job.key["fold"], job.key["model"]): output
               for job, output in zip(jobs, report.results, strict=True)}
    _tabulate(result, computed, folds, outputs, seed)
    result["failures"] = [{**failure.key, "error": failure.error}
                          for failure in report.failures]
    return result


def repeated_cv(dataset: CornellDataset, *, repeats: int, rows: Sequence[str] = REPEATED_ROWS,
                workers: int | None = 1, scheduler: str | None = None,
                results_dir: str | os.PathLike | None = None, resume: bool = False,
                progress: bool = True, **settings) -> dict:
    """:func:`cornell_cv` of the ``rows`` on ``repeats`` shuffled splits of ``dataset``
    (:meth:`~ilcrf_pyro.data.cornell.CornellDataset.shuffled` with seeds
    ``0 .. repeats - 1``): how much a row owes to its one split. Each split's settings
    are chosen by nested cross-validation inside its own training folds, as in
    :func:`cornell_cv`; ``settings`` are its keyword arguments ``C_grid``,
    ``edge_C_grid``, ``inner_folds``, ``epochs``, ``inner_epochs``, ``seed``, ``folds``
    and ``threads``. All (split, fold, row) tasks run in one
    :func:`~ilcrf_pyro.distributed.run_tasks` call.

    Keys: ``"room"``, ``"splits"`` (per split ``{"fold_scenes": its 4 scene lists, "rows": row
    -> {"micro", "macro_precision", "macro_recall", "fold_se", "chosen": per fold
    {"C": .., "edge_C": ..}, "seconds"}``, or None where a task of the row failed on
    that split), ``"rows"`` (row -> ``{"mean", "sd", "min", "max"}``, each measure ->
    value over the complete splits (sd: sample standard deviation, None for one split),
    and ``"num_splits"``; None for a row with no complete split), ``"settings"`` (those of
    :func:`cornell_cv` plus ``"repeats"`` and ``"split_seeds"``), ``"failures"``
    (task keys with ``"fold_scheme": "shuffled:<seed>"`` and the error) and ``"rows_reason"``
    where a row cannot run on the room.
    """
    repeats = check_int("repeats", repeats, 1, f"repeated_cv ({dataset.room})")
    splits = [dataset.shuffled(s) for s in range(repeats)]
    prepared = [_prepare(split, rows, **settings) for split in splits]
    jobs = [_fold_tasks(split, computed, result["settings"]["folds"], options)
            for split, (result, computed, options) in zip(splits, prepared, strict=True)]
    report = run_tasks([job for split_jobs in jobs for job in split_jobs], evaluate_fold_row,
                       scheduler=scheduler, workers=workers, results_dir=results_dir,
                       resume=resume, progress=progress,
                       description=f"{dataset.room} splits x folds x rows")
    outputs = iter(report.results)
    per_split = []
    for split_jobs, (result, computed, _) in zip(jobs, prepared, strict=True):
        split_outputs = {(job.key["fold"], job.key["model"]): next(outputs)
                         for job in split_jobs}
        _tabulate(result, computed, result["settings"]["folds"], split_outputs,
                  result["settings"]["seed"])
        for (_, row), output in split_outputs.items():
            if output is None:  # a split with a failed fold pools other scenes: left out
                result["rows"][row] = None
        per_split.append({"fold_scenes": [list(f) for f in result["fold_scenes"]],
                          "rows": {row: None if values is None else {
                              **{m: values[m] for m in MEASURES},
                              "fold_se": values["fold_se"],
                              "chosen": [None if fold is None else
                                         {name: pick["chosen"] for name, pick in fold.items()}
                                         for fold in values["selection"]],
                              "seconds": values["seconds"]}
                              for row, values in result["rows"].items()}})
    first = prepared[0][0]
    out = {"room": dataset.room, "splits": per_split, "rows": {},
           "settings": {**first["settings"], "repeats": repeats,
                        "split_seeds": list(range(repeats))},
           "failures": [{**failure.key, "error": failure.error}
                        for failure in report.failures]}
    if "rows_reason" in first:
        out["rows_reason"] = first["rows_reason"]
    for row in rows:
        complete = [split["rows"][row] for split in per_split
                    if split["rows"][row] is not None]
        values = {m: np.array([split[m] for split in complete]) for m in MEASURES}
        out["rows"][row] = None if not complete else {
            "mean": {m: float(v.mean()) for m, v in values.items()},
            "sd": {m: float(v.std(ddof=1)) if len(v) > 1 else None for m, v in values.items()},
            "min": {m: float(v.min()) for m, v in values.items()},
            "max": {m: float(v.max()) for m, v in values.items()},
            "num_splits": len(complete)}
    return out


def _prepare(dataset: CornellDataset, rows: Sequence[str], *,
             C_grid: Sequence[float] = C_GRID, edge_C_grid: Sequence[float] = EDGE_C_GRID,
             inner_folds: int = INNER_FOLDS, epochs: dict[str, int] | None = None,
             inner_epochs: dict[str, int] | None = None, seed: int = 0,
             folds: Sequence[int] | None = None, threads: int = 1
             ) -> tuple[dict, list[str], dict]:
    """The checked settings of one cross-validation of ``dataset``: the result's head
    (``"settings"``, an empty ``"rows"``, and ``None`` rows with their reason for rows
    the room cannot run), the rows to compute and the tasks' keyword arguments."""
    unknown = sorted(set(rows) - set(ROWS))
    if unknown:
        raise ValueError(f"cornell_cv: unknown rows {unknown}; choose from {ROWS}")
    grids = {"C_grid": _grid("C_grid", C_grid), "edge_C_grid": _grid("edge_C_grid", edge_C_grid),
             "inner_folds": check_int("inner_folds", inner_folds, 2)}
    epochs = {**DEFAULT_EPOCHS, **(epochs or {})}
    inner_epochs = {key: min(value, epochs[key]) for key, value in
                    {**INNER_EPOCHS, **(inner_epochs or {})}.items()}
    folds = list(range(NUM_FOLDS)) if folds is None else list(folds)
    result = {"room": dataset.room, "class_names": list(dataset.class_names),
              "num_scenes": len(dataset), "num_evaluated": dataset.num_evaluated,
              "fold_scenes": dataset.folds,
              "settings": {**grids, "selected_by": "micro on the inner validation folds",
                           "epochs": epochs, "inner_epochs": inner_epochs, "seed": seed,
                           "folds": folds, "fold_scheme": dataset.fold_scheme},
              "rows": {}}
    computed = []
    for row in rows:
        if row == "context" and dataset.scenes[0].edges is None:
            result["rows"][row] = None
            result["rows_reason"] = {row: NO_CONTEXT_REASON}
        else:
            computed.append(row)
    return result, computed, {**grids, "epochs": epochs, "inner_epochs": inner_epochs,
                              "seed": seed, "threads": threads}

def _fold_tasks(dataset: CornellDataset, rows: Sequence[str], folds: Sequence[int],
                options: dict) -> list[Task]:
    """One :func:`evaluate_fold_row` task per (row, fold) of ``dataset``'s split, keyed
    ``{"room", "fold_scheme", "fold", "model", "seed"}``."""
    jobs = []
    splits = {fold: dataset.split(fold) for fold in folds}  # one object per fold's scenes,
    # which the rows share (run_tasks sends it to a cluster once)
    # the context tasks first: each costs ~50 node-only ones, so the workers start them
    # at once and fill the rest in beside them (longest first)
    for row in sorted(rows, key=lambda r: r != "context"):
        for fold in folds:
            train, test = splits[fold]
            jobs.append(Task({"room": dataset.room, "fold_scheme": dataset.fold_scheme,
                              "fold": fold, "model": row, "seed": options["seed"]},
                             (row, dataset.room, train, test, dataset.same_object),
                             options))
    return jobs


def _tabulate(result: dict, rows: Sequence[str], folds: Sequence[int], outputs: dict,
              seed: int) -> None:
    """Fill ``result["rows"]`` and ``result["paired"]`` from the tasks' ``outputs``
    (``(fold, row) -> evaluate_fold_row``'s dict, None for a failed task)."""
    for row in rows:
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
        result["rows"][row] = {**summary(metrics),
                               **fold_statistics([f for f in per_fold if f is not None]),
                               "confusion": metrics["confusion"],
                               "precision": metrics["precision"], "recall": metrics["recall"],
                               "support": metrics["support"], "per_fold": per_fold,
                               "selection": [None if outputs[fold, row] is None
                                             else outputs[fold, row]["selection"]
                                             for fold in folds],
                               "seconds": sum(o["seconds"] for o in done)}
    result["paired"] = {}
    for row, below in COMPARISONS:
        if all(outputs.get((fold, r)) is not None for fold in folds for r in (row, below)):
            pooled = {r: [outputs[fold, r] for fold in folds] for r in (row, below)}
            if any(a["truth"] != b["truth"] for a, b in zip(*pooled.values(), strict=True)):
                raise RuntimeError(f"cornell_cv: rows {row} and {below} scored other segments")
            result["paired"][f"{row}_vs_{below}"] = paired_comparison(
                np.concatenate([o["truth"] for o in pooled[row]]),
                np.concatenate([o["predicted"] for o in pooled[row]]),
                np.concatenate([o["predicted"] for o in pooled[below]]),
                np.concatenate([o["scene"] for o in pooled[row]]), NUM_CLASSES, seed=seed)


def evaluate_fold_row(row: str, room: str, train: list[CornellScene], test: list[CornellScene],
                      same_object: np.ndarray, *, C_grid: Sequence[float],
                      edge_C_grid: Sequence[float], inner_folds: int,
                      epochs: dict[str, int], inner_epochs: dict[str, int] | None = None,
                      seed: int, threads: int = 1) -> dict:
    """One task of :func:`cornell_cv`: ``row``'s settings chosen on inner folds of
    ``train`` (module docstring), the row fitted on ``train`` with them and scored on
    ``test``, with ``threads`` torch threads (set here; ``inner_epochs``: the passes of
    the selection's fits, default ``epochs``;
    :func:`~ilcrf_pyro.distributed.run_tasks` restores them after an in-process task).

    Returns JSON values: ``{"truth", "predicted", "scene"}`` (class indices and scene
    numbers of the evaluated test segments, scene after scene), ``"selection"`` and
    ``"seconds"``.
    """
    start = time.perf_counter()
    torch.set_num_threads(threads)
    inner_epochs = epochs if inner_epochs is None else inner_epochs
    selection = {}
    C = edge_C = None
    if row != "majority":
        node_row = "node_only" if row == "context" else row
        C, selection["C"] = _choose(
            C_grid, inner_folds,
            lambda c, fit, val: run_row(node_row, room, fit, val, same_object, c, None,
                                         inner_epochs, seed), train)
    if row == "context":
        edge_C, selection["edge_C"] = _choose(
            edge_C_grid, inner_folds,
            lambda e, fit, val: run_row(row, room, fit, val, same_object, C, e,
                                         inner_epochs, seed), train)
    truth, predicted = run_row(row, room, train, test, same_object, C, edge_C, epochs, seed)
    scene = np.concatenate([np.full(int(s.evaluated.sum()), s.scene) for s in test])
    return {"truth": truth.tolist(), "predicted": predicted.tolist(), "scene": scene.tolist(),
            "selection": selection, "seconds": time.perf_counter() - start}


def inner_splits(train: Sequence[CornellScene], num_folds: int
                 ) -> list[tuple[list[CornellScene], list[CornellScene]]]:
    """``num_folds`` (fit, validation) splits of training scenes: scenes in ascending scene
    number dealt round robin into the validation folds."""
    ordered = sorted(train, key=lambda s: s.scene)
    if len(ordered) < num_folds:
        raise ValueError(f"inner_folds = {num_folds} needs at least as many training "
                         f"scenes, got {len(ordered)}")
    return [([s for k, s in enumerate(ordered) if k % num_folds != j], ordered[j::num_folds])
            for j in range(num_folds)]


def _choose(grid: Sequence[float], num_folds: int, run, train: list[CornellScene]
            ) -> tuple[float, dict]:
    """The value of ``grid`` with the best pooled validation micro over the inner folds
    of ``train``; ``run(value, fit scenes, validation scenes) -> (truth, predicted)``."""
    grid = list(grid)
    if len(grid) == 1:
        return grid[0], {"grid": grid, "validation_micro": None, "chosen": grid[0]}
    splits = inner_splits(train, num_folds)
    scores = []
    for value in grid:
        pairs = [run(value, fit, val) for fit, val in splits]
        truth = np.concatenate([t for t, _ in pairs])
        predicted = np.concatenate([p for _, p in pairs])
        scores.append(100.0 * float((truth == predicted).mean()))
    chosen = grid[int(np.argmax(scores))]  # the first of ties
    return chosen, {"grid": grid, "validation_micro": scores, "chosen": chosen}


def _grid(name: str, values: Sequence[float]) -> list[float]:
    values = [check_positive(name, value) for value in values]
    if not values:
        raise ValueError(f"{name} must hold at least one value")
    return values


def run_row(row: str, room: str, train: list[CornellScene], test: list[CornellScene],
            same_object: np.ndarray, C: float | None, edge_C: float | None,
            epochs: dict[str, int], seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One row with fixed settings: fitted on ``train``, ``(truth, predicted)`` ``(S,)``
    over the evaluated segments of ``test``, scene after scene (``C`` and ``edge_C``
    unused by the majority row, ``edge_C`` by the node rows; ``epochs`` per context
    ``"none"`` / ``"parsimonious"``). The selection's inner fits and the final fit of
    :func:`evaluate_fold_row` are calls of it.

    Raises:
        ValueError: ``row`` is not one of :data:`ROWS` (``"context"`` on a room without
            edges included).
    """
    if row not in ROWS:
        raise ValueError(f"run_row: unknown row {row!r}; choose from {ROWS}")
    if row == "context" and train[0].edges is None:
        raise ValueError(f"run_row: no context row on {room}: {NO_CONTEXT_REASON}")
    truth = np.concatenate([s.labels[s.evaluated] for s in test])
    if row == "majority":
        counts = np.bincount(np.concatenate([s.labels[s.evaluated] for s in train]),
                             minlength=NUM_CLASSES)
        return truth, np.full(len(truth), int(np.argmax(counts)))
    labeler, test_graphs = fit_row(row, room, train, test, same_object, C, edge_C, epochs,
                                   seed)
    return truth, evaluated_predictions(labeler, test_graphs, test)


def fit_row(row: str, room: str, train: list[CornellScene], test: list[CornellScene],
            same_object: np.ndarray, C: float, edge_C: float | None, epochs: dict[str, int],
            seed: int, inference: str = "approximate", loss: str = "micro",
            solver: str = "bcfw", epsilon: float = 0.01
            ) -> tuple[CRFLabeler, list[SegmentGraph]]:
    """A labeler row (not majority) fitted on ``train`` with ``inference`` in its
    loss-augmented decoding, the Hamming ``loss`` and the training ``solver`` (its stop
    ``epsilon``; :class:`~ilcrf_pyro.labeling.crf.CRFLabeler`), and the ``test`` scenes as
    graphs of the row's features."""
    train_graphs, test_graphs = _features(row, room, train, test)
    context = "parsimonious" if row == "context" else "none"
    labeler = CRFLabeler(context, num_classes=NUM_CLASSES, C=C, edge_C=edge_C,
                         max_epochs=epochs[context], seed=seed, dtype=DTYPE,
                         same_object=same_object, num_assoc=train[0].num_assoc or 0,
                         inference=inference, loss=loss, solver=solver, epsilon=epsilon)
    return labeler.fit(train_graphs), test_graphs


def evaluated_predictions(labeler: CRFLabeler, graphs: list[SegmentGraph],
                          scenes: list[CornellScene]) -> np.ndarray:
    """``(S,)`` the labeler's classes of the evaluated segments of ``scenes`` (their
    ``graphs``), scene after scene."""
    predicted = labeler.predict(graphs)
    return np.concatenate([p[s.evaluated] for p, s in zip(predicted, scenes, strict=True)])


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
