"""Table 2 on AI2-THOR point-cloud rooms: object labeling with and without human context.

:func:`thor_labeling_cv` runs the rows of the paper's Table 2 (object labeling) with
``num_folds``-fold cross-validation *by room* on THOR rooms sampled into point clouds
(:mod:`ilcrf_pyro.labeling.segments`); every room is a test room exactly once, and the
metrics are pooled over all test segments of all folds (``per_fold`` keeps each fold's).

Rows (names fixed, :data:`ROWS`):

* ``chance``: a uniform random class per segment (seeded);
* ``max_class``: the training folds' most frequent class;
* ``affordances``: node-only CRF (``context="none"``) on the affordance features alone;
* ``appearance``: node-only CRF on the binned appearance features;
* ``affordances_appearance``: node-only CRF on binned appearance + affordance features;
* ``appearance_context``: ``context="full"`` CRF on binned appearance with binned edge
  features (Koppula et al.'s object-object context; "full" rather than "parsimonious":
  THOR segments are whole objects, so there is no part-of-one-object map);
* ``ilcrf``: ``context="full"`` on binned appearance + affordance features + edges.

Per fold (nothing from the test rooms' labels enters training):

1. the graphs are built once for all rooms (:func:`thor_label_dataset`), not per fold;
2. :class:`QuantileStumps` (node and edge features) is fitted on the training graphs;
3. affordances are learned by :func:`~ilcrf_pyro.learning.fit_affordances` on
   ``room.training_scene()`` of the training rooms, for the classes that have a labeled
   segment in them, with the settings' B_h (``sitting_share``, ``seat_yaws``; with
   ``learn_sitting_share`` the sitting share learned from there), which Algorithm 1 then
   reads from the affordances, and their annealing of the learning
   sweeps (``anneal_start``, ``anneal_iterations``: the spreads tempered,
   :class:`~ilcrf_pyro.learning.LearningSettings`; default none);
4. Algorithm 1 (:func:`affordance_features`) runs with that fold's affordances on the
   training rooms *and* the test rooms, label-free both times, so the labeler is trained
   on features produced exactly as at test time; ``affordance_estimator`` says whether a
   segment's proportions count its sampled types or average their full conditionals
   (:data:`~ilcrf_pyro.labeling.affordance_features.ESTIMATORS`);
5. the affordance columns follow the global class list; a class not learned in the fold
   gets a zero column, so every fold has the same columns.

Affordance features are appended as the **raw topic fractions** (each row sums to 1),
not binned: they are already bounded histograms whose scale is meaningful (the paper
appends the topic proportions as they are), binning ``M`` more columns into 9 stumps each
would add ``9 M`` node features (≈ 600 here) for few training segments per class, and the
many all-zero columns (classes a room's humans never explain) would get degenerate
quantiles.

Classes: by default :func:`thor_label_classes` of the rooms used (``min_count`` from the
settings): the label vocabulary is fixed before the folds are cut, as Cornell's 17
classes are; K = ``len(classes)`` for every labeler so all folds share it.

Labeler settings are taken from the Cornell rows (``C`` = 10, ``edge_C`` = 1), not tuned
on THOR; 30 BCFW passes per fit.

Paired tests (:data:`COMPARISONS`, when every fold ran): each pair of rows on the same
test segments, McNemar's exact test on per-segment correctness and a bootstrap over the
test rooms (:func:`~ilcrf_pyro.labeling.metrics.paired_comparison`); the table also
gives each fold's rows side by side for ILCRF against appearance + context.

Seeds: everything derives from ``seed`` (room clouds, fold split, learning chains,
Algorithm 1 chains, CRF restarts, chance); the same seed and settings give the same dict
(``timings`` aside), wherever the folds ran.

Tasks: the graphs are built in the calling process; each fold (steps 2-5 and every row's
labeler) is then one task (:func:`evaluate_fold`, whose rows share the fold's affordance
learning and Algorithm 1 features), run in this process, on a Dask ``LocalCluster`` or
an existing cluster by :func:`~ilcrf_pyro.distributed.run_tasks`, optionally written to
and resumed from a results folder.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from ilcrf_pyro.arrangement.evaluation import folds as room_folds
from ilcrf_pyro.checks import check_choice, check_share
from ilcrf_pyro.data.thor import balanced_subset
from ilcrf_pyro.distributed import Task, run_tasks
from ilcrf_pyro.humans import SEAT_YAWS
from ilcrf_pyro.labeling.affordance_features import (
    ESTIMATORS,
    dataset_affordance_features,
    fit_room_affordances,
)
from ilcrf_pyro.labeling.binning import QuantileStumps
from ilcrf_pyro.labeling.crf import CRFLabeler
from ilcrf_pyro.labeling.graphs import UNLABELED, SegmentGraph
from ilcrf_pyro.labeling.metrics import (
    MEASURES,
    PAPER_TABLE2,
    fold_statistics,
    labeling_metrics,
    most_confused,
    paired_comparison,
    summary,
)
from ilcrf_pyro.labeling.segments import RoomSegments, thor_label_classes, thor_label_dataset
from ilcrf_pyro.learning import LearningSettings
from ilcrf_pyro.scene import Scene

#: Table 2's rows, in the order they are printed.
ROWS = ("chance", "max_class", "affordances", "appearance", "affordances_appearance",
        "appearance_context", "ilcrf")
#: Row -> (node features, context) of the CRF rows.
CRF_ROWS = {
    "affordances": ("affordances", "none"),
    "appearance": ("appearance", "none"),
    "affordances_appearance": ("both", "none"),
    "appearance_context": ("appearance", "full"),
    "ilcrf": ("both", "full"),
}
#: (row, the row it is tested against): the paired comparisons of the table, human context
#: first (ILCRF against the same labeler without it, and against the one without edges).
COMPARISONS = (("ilcrf", "appearance_context"), ("ilcrf", "affordances_appearance"),
               ("appearance_context", "appearance"), ("affordances_appearance", "appearance"))
#: The room types of the "main" THOR rooms (30 each), as in the arrangement experiment.

#: Full settings. ``num_rooms`` None = every given room; an integer = a balanced subset
#: (round-robin over room types, in the given order).
DEFAULTS: dict = {
    "num_rooms": None,
    "min_count": 20,          # classes: >= this many segments over the rooms used
    "num_bins": 10,           # quantile stumps per raw column (9 stumps)
    # learning affordances (fit_affordances)
    "num_iterations": 10,
    "sweeps_per_iteration": 2,
    "learn_grid_step": 0.3,
    "num_yaws": 8,
    "sitting_share": None,    # B_h's mass on sitting humans (None: uniform over C)
    "learn_sitting_share": False,  # learn that share by EM (from sitting_share)
    "seat_yaws": SEAT_YAWS[0],  # "any"; "facing" / "front": sitters face a seat's front
    "anneal_start": 1.0,      # the learning sweeps' spreads tempered from w = anneal_start
    "anneal_iterations": 0,   # ... to 1 over this many iterations (0: no annealing)
    # Algorithm 1 (affordance_features)
    "num_sweeps": 30,
    "burn_in": 10,
    "feature_grid_step": 0.3,
    "affordance_estimator": ESTIMATORS[0],  # "samples"; "conditional": Rao-Blackwellised
    # the CRF labelers
    "C": 10.0,
    "edge_C": 1.0,            # edge weights regularised 10x more (as on Cornell)
    "max_epochs": 30,         # BCFW passes
    "tolerance": 1e-3,
}
#: A small configuration (12 rooms, 2 folds, short chains) that runs in well under 60 s.
QUICK: dict = {
    "num_rooms": 12,
    "min_count": 4,
    "num_bins": 5,
    "num_iterations": 2,
    "sweeps_per_iteration": 1,
    "learn_grid_step": 0.6,
    "num_yaws": 4,
    "sitting_share": None,
    "learn_sitting_share": False,
    "seat_yaws": SEAT_YAWS[0],
    "anneal_start": 1.0,
    "anneal_iterations": 0,
    "num_sweeps": 4,
    "burn_in": 1,
    "feature_grid_step": 0.6,
    "affordance_estimator": ESTIMATORS[0],
    "C": 10.0,
    "edge_C": 1.0,
    "max_epochs": 4,
    "tolerance": 1e-3,
}
QUICK_FOLDS = 2

ROW_TITLES = {
    "chance": "chance",
    "max_class": "max class",
    "affordances": "Affordances (human context)",
    "appearance": "Appearance",
    "affordances_appearance": "Afford. + Appear.",
    "appearance_context": "Appearance + obj-obj context (Koppula et al.)",
    "ilcrf": "Our ILCRF",
}


def thor_labeling_cv(scenes: Sequence[Scene], *, num_folds: int = 4, seed: int = 0,
                     classes: Sequence[str] | None = None, settings: dict | None = None,
                     threads: int = 1, workers: int | None = 1, scheduler: str | None = None,
                     results_dir: str | os.PathLike | None = None, resume: bool = False,
                     progress: bool = True) -> dict:
    """Table 2's rows by ``num_folds``-fold cross-validation by room (module docstring).

    Args:
        scenes: THOR rooms (e.g. :func:`~ilcrf_pyro.data.thor.main_thor_rooms`).
        num_folds: folds (>= 2, at most the number of rooms).
        seed: the one seed of everything random.
        classes: label vocabulary (default: :func:`thor_label_classes` of the rooms used,
            with ``settings["min_count"]``).
        settings: overrides of :data:`DEFAULTS` (e.g. :data:`QUICK`); unknown keys raise.
        threads: torch threads of each fold's task.
        workers, scheduler, results_dir, resume: where and how the folds run: each fold
            (binning, affordance learning, Algorithm 1 and every row's labeler, which
            share that work) is one task keyed ``{"fold", "seed"}``
            (:func:`evaluate_fold`), run by :func:`~ilcrf_pyro.distributed.run_tasks`
            (1 worker: in this process).
        progress: tqdm bars over the graphs and the folds (in this process also within
            a fold).

    Returns:
        A JSON-ready dict: ``rows`` (row -> micro / macro_precision / macro_recall pooled
        over all test segments, ``fold_mean`` / ``fold_se`` over the folds, and
        ``per_fold``), ``paired`` (``"<row>_vs_<other>"`` ->
        :func:`~ilcrf_pyro.labeling.metrics.paired_comparison` for the
        :data:`COMPARISONS`; empty if a fold failed), ``classes``, ``num_rooms``,
        ``num_segments`` (labeled segments scored), ``settings``, ``folds`` (room ids),
        ``segments`` (every scored test segment of the folds that did not fail, fold
        after fold: its ``room``, its ``truth`` and each row's ``predicted`` class; what
        ``experiments/compare_labeling.py`` pairs two runs on),
        ``confusion`` (for ``appearance_context`` and ``ilcrf``), ``per_class``,
        ``helped_classes`` / ``hurt_classes`` (largest recall changes of ILCRF against
        appearance + context), ``most_confused`` (ILCRF), ``timings`` (seconds; the
        folds' summed over them) and ``failures`` (``[{"fold", "seed", "error"}]``). A
        failed fold is left out of the pooled measures (``per_fold`` None there); if
        every fold failed, the rows, ``confusion`` and the per-class entries are None.
    """
    unknown = sorted(set(settings or {}) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"thor_labeling_cv: unknown settings {unknown}; known: "
                         f"{sorted(DEFAULTS)}")
    knobs = {**DEFAULTS, **(settings or {})}
    check_share("sitting_share", knobs["sitting_share"], "thor_labeling_cv")
    check_choice("seat_yaws", knobs["seat_yaws"], SEAT_YAWS, "thor_labeling_cv")
    LearningSettings(anneal_start=knobs["anneal_start"],
                     anneal_iterations=knobs["anneal_iterations"],
                     learn_sitting_share=knobs["learn_sitting_share"])
    check_choice("affordance_estimator", knobs["affordance_estimator"], ESTIMATORS,
                 "thor_labeling_cv")
    start = time.perf_counter()
    timings: dict = {}
    scenes = balanced_subset(scenes, knobs["num_rooms"])
    if not scenes:
        raise ValueError("thor_labeling_cv: no scenes")
    classes = (thor_label_classes(scenes, knobs["min_count"]) if classes is None
               else tuple(classes))
    k = len(classes)

    tick = time.perf_counter()
    rooms = thor_label_dataset(scenes, classes, seed=seed, progress=progress)
    timings["graphs_s"] = time.perf_counter() - tick
    parts = room_folds(scenes, num_folds, seed)

    jobs = []
    for f, test_index in enumerate(parts):
        test_set = set(test_index)
        train = [rooms[i] for i in range(len(rooms)) if i not in test_set]
        test = [rooms[i] for i in test_index]
        jobs.append(Task({"fold": f, "seed": seed}, (train, test, classes, knobs),
                         {"fold_seed": derived_seed(seed, f), "threads": threads,
                          "progress": progress and workers == 1 and scheduler is None}))
    report = run_tasks(jobs, evaluate_fold, scheduler=scheduler, workers=workers,
                       results_dir=results_dir, resume=resume, progress=progress,
                       description="folds")

    truth_all: dict[str, list[np.ndarray]] = {row: [] for row in ROWS}
    pred_all: dict[str, list[np.ndarray]] = {row: [] for row in ROWS}
    per_fold: dict[str, list[dict | None]] = {row: [] for row in ROWS}
    room_of: list[np.ndarray] = []  # the test room of each scored segment, per fold
    for job, output in zip(jobs, report.results, strict=True):
        if output is None:
            for row in ROWS:
                per_fold[row].append(None)
            continue
        for key, value in output["timings"].items():
            timings[key] = timings.get(key, 0.0) + value
        truth = np.concatenate([r.graph.labels for r in job.args[1]])
        keep = truth != UNLABELED
        room_of.append(np.concatenate([np.full(len(r.graph.labels), r.graph.name)
                                       for r in job.args[1]])[keep])
        for row in ROWS:
            predicted = np.concatenate([np.asarray(p, np.int64)
                                        for p in output["predictions"][row]])
            truth_all[row].append(truth[keep])
            pred_all[row].append(predicted[keep])
            per_fold[row].append(_summary(labeling_metrics(truth[keep], predicted[keep], k)))

    pooled = {row: labeling_metrics(np.concatenate(truth_all[row]),
                                    np.concatenate(pred_all[row]), k)
              for row in ROWS if truth_all[row]}
    result = {
        "rows": {row: {**_summary(pooled[row]),
                       **fold_statistics([f for f in per_fold[row] if f is not None]),
                       "per_fold": per_fold[row]} if pooled
                 else None for row in ROWS},
        "classes": list(classes),
        "num_rooms": len(scenes),
        "num_folds": num_folds,
        "seed": seed,
        "num_segments": pooled["ilcrf"]["num_segments"] if pooled else 0,
        "settings": knobs,
        "folds": [[scenes[i].id for i in part] for part in parts],
        "segments": ({"room": np.concatenate(room_of).tolist(),
                      "truth": np.concatenate(truth_all["ilcrf"]).tolist(),
                      "predicted": {row: np.concatenate(pred_all[row]).tolist()
                                    for row in ROWS}} if pooled else None),
        "confusion": {row: pooled[row]["confusion"] if pooled else None
                      for row in ("appearance_context", "ilcrf")},
        "per_class": _per_class(pooled, classes) if pooled else None,
        "most_confused": (most_confused(pooled["ilcrf"]["confusion"], list(classes), top=10)
                          if pooled else None),
    }
    result["paired"] = ({} if report.failures else
                        {f"{row}_vs_{other}": paired_comparison(
                            np.concatenate(truth_all[row]), np.concatenate(pred_all[row]),
                            np.concatenate(pred_all[other]), np.concatenate(room_of), k,
                            seed=seed) for row, other in COMPARISONS})
    helped, hurt = _changes(result["per_class"]) if pooled else (None, None)
    result["helped_classes"], result["hurt_classes"] = helped, hurt
    timings["total_s"] = time.perf_counter() - start
    result["timings"] = {key: round(value, 3) for key, value in timings.items()}
    result["failures"] = [{**failure.key, "error": failure.error}
                          for failure in report.failures]
    return result


def evaluate_fold(train: list[RoomSegments], test: list[RoomSegments],
                  classes: tuple[str, ...], knobs: dict, *, fold_seed: int,
                  threads: int = 1, progress: bool = False) -> dict:
    """One fold's task of :func:`thor_labeling_cv`: every row fitted on ``train`` and run
    on ``test`` (steps 2-5 of the module docstring, shared by the rows), with ``threads``
    torch threads (set here; :func:`~ilcrf_pyro.distributed.run_tasks` restores them
    after an in-process task).

    Returns JSON values: ``{"predictions": {row: [per test room: class per segment]},
    "timings": {step: seconds}}``.
    """
    torch.set_num_threads(threads)
    timings: dict = {}
    predictions = _run_fold(train, test, classes, knobs, fold_seed, progress, timings)
    return {"predictions": {row: [np.asarray(p).tolist() for p in predictions[row]]
                            for row in ROWS},
            "timings": timings}


def _run_fold(train: list[RoomSegments], test: list[RoomSegments], classes: tuple[str, ...],
              knobs: dict, fold_seed: int, progress: bool, timings: dict) -> dict:
    """Every row's predictions on the fold's test rooms (lists of ``(N,)`` arrays)."""
    k = len(classes)
    train_labels = np.concatenate([r.graph.labels for r in train])
    train_labels = train_labels[train_labels != UNLABELED]
    predictions: dict[str, list[np.ndarray]] = {}

    rng = np.random.default_rng(fold_seed)
    predictions["chance"] = [rng.integers(0, k, r.num_segments) for r in test]
    counts = np.bincount(train_labels, minlength=k)
    majority = int(np.argmax(counts))
    predictions["max_class"] = [np.full(r.num_segments, majority) for r in test]

    # binned appearance and edges: thresholds from the training graphs only
    tick = time.perf_counter()
    stumps = QuantileStumps(knobs["num_bins"], nodes=True, edges=True).fit(
        [r.graph for r in train])
    binned_train = stumps.transform([r.graph for r in train])
    binned_test = stumps.transform([r.graph for r in test])
    _add(timings, "binning_s", tick)

    # affordances learned on the training rooms, for the classes present there
    tick = time.perf_counter()
    learned = fit_room_affordances(train, classes, num_iterations=knobs["num_iterations"],
                                   sweeps_per_iteration=knobs["sweeps_per_iteration"],
                                   grid_step=knobs["learn_grid_step"],
                                   num_yaws=knobs["num_yaws"], seed=fold_seed % (2 ** 31),
                                   sitting_share=knobs["sitting_share"],
                                   learn_sitting_share=knobs["learn_sitting_share"],
                                   seat_yaws=knobs["seat_yaws"],
                                   anneal_start=knobs["anneal_start"],
                                   anneal_iterations=knobs["anneal_iterations"],
                                   progress=progress)
    _add(timings, "learning_s", tick)

    # Algorithm 1 on training and test rooms alike, label-free
    tick = time.perf_counter()
    features = dataset_affordance_features(
        train + test, learned, classes=classes, progress=progress,
        seeds=[derived_seed(fold_seed, j) % (2 ** 31) for j in range(len(train + test))],
        num_sweeps=knobs["num_sweeps"], burn_in=knobs["burn_in"],
        grid_step=knobs["feature_grid_step"], num_yaws=knobs["num_yaws"],
        estimator=knobs["affordance_estimator"])
    afford_train, afford_test = features[:len(train)], features[len(train):]
    _add(timings, "affordance_features_s", tick)

    names = tuple(f"affordance_{name}" for name in classes)

    def node_graphs(kind: str, binned: list[SegmentGraph], afford: list[np.ndarray]):
        if kind == "appearance":
            return binned
        if kind == "both":
            return [g.with_node_features(a, names if g.feature_names is not None else None)
                    for g, a in zip(binned, afford, strict=True)]
        return [SegmentGraph(g.name, a, g.edges, g.edge_features, g.labels, g.segment_ids)
                for g, a in zip(binned, afford, strict=True)]

    for row, (kind, context) in CRF_ROWS.items():
        tick = time.perf_counter()
        labeler = CRFLabeler(context, num_classes=k, C=knobs["C"], edge_C=knobs["edge_C"],
                             max_epochs=knobs["max_epochs"], tolerance=knobs["tolerance"],
                             seed=fold_seed % (2 ** 31), progress=False)
        labeler.fit(node_graphs(kind, binned_train, afford_train))
        predictions[row] = [np.asarray(p) for p in
                            labeler.predict(node_graphs(kind, binned_test, afford_test))]
        _add(timings, f"crf_{row}_s", tick)
        if progress:
            tqdm.write(f"  {row}: {time.perf_counter() - tick:.0f} s")
    return predictions


def derived_seed(seed: int, index: int) -> int:
    """The seed of item ``index`` (a fold, a room) of a run seeded with ``seed``: an
    independent stream per item (``numpy.random.SeedSequence``)."""
    return int(np.random.SeedSequence([seed, 7919, index]).generate_state(1)[0])


def _add(timings: dict, key: str, tick: float) -> None:
    timings[key] = timings.get(key, 0.0) + time.perf_counter() - tick


def _summary(metrics: dict) -> dict:
    return {**summary(metrics), "num_segments": metrics["num_segments"]}


def _per_class(pooled: dict, classes: tuple[str, ...]) -> dict:
    out = {}
    for c, name in enumerate(classes):
        entry = {"support": int(pooled["ilcrf"]["support"][c])}
        for row in ("appearance", "affordances_appearance", "appearance_context", "ilcrf"):
            entry[f"recall_{row}"] = pooled[row]["recall"][c]
            entry[f"precision_{row}"] = pooled[row]["precision"][c]
        out[name] = entry
    return out


def _changes(per_class: dict, top: int = 8) -> tuple[list[dict], list[dict]]:
    """Classes whose recall ILCRF changes most against appearance + context."""
    deltas = []
    for name, entry in per_class.items():
        if entry["support"] and entry["recall_ilcrf"] is not None:
            delta = entry["recall_ilcrf"] - entry["recall_appearance_context"]
            deltas.append({"class": name, "support": entry["support"],
                           "recall_appearance_context": entry["recall_appearance_context"],
                           "recall_ilcrf": entry["recall_ilcrf"], "delta": delta})
    deltas.sort(key=lambda d: (-d["delta"], d["class"]))
    helped = [d for d in deltas if d["delta"] > 0][:top]
    hurt = [d for d in reversed(deltas) if d["delta"] < 0][:top]
    return helped, hurt


def format_thor_table(result: dict) -> str:
    """Markdown: the THOR rows beside the paper's Table 2 (Cornell RGB-D, not THOR)."""
    k = len(result["classes"])
    num_folds = result.get("num_folds") or len(result["rows"]["ilcrf"]["per_fold"])
    lines = [
        f"Object labeling on AI2-THOR point-cloud rooms: {result['num_rooms']} rooms, "
        f"{result['num_segments']} labeled segments, K = {k} classes, {num_folds}-fold "
        "cross-validation by room (metrics pooled over all test segments).",
        "",
        "The paper's columns are its Table 2 on the **Cornell RGB-D** office / home scenes "
        "(17 classes), **not THOR**: for reference only.",
        "",
        "| algorithm | THOR micro P/R | THOR macro P | THOR macro R | "
        "paper office micro | office macro P | office macro R | "
        "paper home micro | home macro P | home macro R |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in ROWS:
        ours = result["rows"][row]
        paper = PAPER_TABLE2[row]
        cells = ([f"{ours[m]:.2f}" for m in ("micro", "macro_precision", "macro_recall")]
                 if ours else ["n/a"] * 3) + [f"{v:.2f}" for v in paper]
        lines.append(f"| {ROW_TITLES[row]} | " + " | ".join(cells) + " |")
    rows = result["rows"]
    ilcrf, context = rows["ilcrf"], rows["appearance_context"]
    gains = "n/a" if not (ilcrf and context) else ", ".join(
        f"{label} {ilcrf[key] - context[key]:+.2f}" for label, key in
        (("micro", "micro"), ("macro P", "macro_precision"), ("macro R", "macro_recall")))
    lines += ["", f"Chance level on THOR is 100 / K = {100 / k:.2f}. ILCRF vs appearance + "
              f"context: {gains}."]
    if ilcrf and context:
        lines += ["", *_fold_table(ilcrf["per_fold"], context["per_fold"])]
    if result.get("paired"):
        lines += ["", "Paired over the same test segments (row minus the other, points; "
                  "McNemar's exact test on per-segment correctness, a bootstrap over the "
                  "test rooms for each measure):", ""]
        lines += [_paired_line(name, test) for name, test in result["paired"].items()]
    for title, key in (("Recall helped most", "helped_classes"),
                       ("Recall hurt most", "hurt_classes")):
        if result.get(key):
            lines += ["", f"{title} by ILCRF against appearance + context (recall %, "
                      "segments): " + ", ".join(
                          f"{c['class']} {c['recall_appearance_context']:.1f} -> "
                          f"{c['recall_ilcrf']:.1f} ({c['support']})" for c in result[key])
                      + "."]
    if result.get("failures"):
        lines.append(f"Incomplete: {len(result['failures'])} fold(s) failed and are left "
                     "out (see \"failures\").")
    if result.get("timings", {}).get("total_s") is not None:
        lines.append(f"Run time: {result['timings']['total_s']:.0f} s.")
    return "\n".join(lines)


def _fold_table(ilcrf: list[dict | None], context: list[dict | None]) -> list[str]:
    """Markdown lines: each fold's ILCRF and appearance + context rows and the gap."""
    lines = ["| fold | segments | appearance + context (micro / macro P / macro R) | "
             "ILCRF | ILCRF minus |", "|---|---|---|---|---|"]
    ahead, ran = dict.fromkeys(MEASURES, 0), 0
    for f, (ours, theirs) in enumerate(zip(ilcrf, context, strict=True)):
        if ours is None or theirs is None:
            lines.append(f"| {f} | failed | | | |")
            continue
        ran += 1
        for m in MEASURES:
            ahead[m] += ours[m] > theirs[m]
        lines.append(f"| {f} | {ours['num_segments']} | "
                     + " | ".join(" / ".join(f"{x[m]:.2f}" for m in MEASURES)
                                  for x in (theirs, ours))
                     + " | " + " / ".join(f"{ours[m] - theirs[m]:+.2f}" for m in MEASURES)
                     + " |")
    return [*lines, "", "ILCRF ahead on " + ", ".join(
        f"{ahead[m]} of {ran} folds in {m.replace('_', ' ')}" for m in MEASURES) + "."]


def _paired_line(name: str, test: dict) -> str:
    """One markdown bullet of a :func:`paired_comparison` result."""
    row, _, other = name.partition("_vs_")
    mcnemar = test["mcnemar"]
    cells = ", ".join(f"{m.replace('_', ' ')} {test['difference'][m]:+.2f} "
                      f"(p = {test['bootstrap'][m]['p']:.2g})" for m in MEASURES)
    return (f"- {ROW_TITLES[row]} vs {ROW_TITLES[other]}: {cells}; McNemar "
            f"{mcnemar['a_only']} vs {mcnemar['b_only']} segments right only by one, "
            f"p = {mcnemar['p']:.2g}")


__all__ = ["COMPARISONS", "CRF_ROWS", "DEFAULTS", "QUICK", "QUICK_FOLDS", "ROWS", "derived_seed",
           "evaluate_fold", "format_thor_table", "thor_labeling_cv"]
