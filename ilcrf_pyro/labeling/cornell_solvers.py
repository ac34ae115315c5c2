"""The Cornell home context row trained with BP + ICM or a relaxation, decoded with BP +
ICM or the rounded LP.

Koppula et al. (NIPS 2011) trained the context model with a relaxed inference (QPBO's
roof dual, without the one-class-per-segment constraint); Finley & Joachims (ICML 2008)
found relaxed training to generalise better on non-submodular models. This measures it
on the original home folds: in each fold the parsimonious context labeler is fitted
with each training solver asked for (:data:`TRAINING`: ``"approximate"``, BP + ICM;
``"qpbo"``, the roof dual; ``"lp"``, the local-polytope LP; see
:mod:`~ilcrf_pyro.labeling.relaxation`), and every fit decodes the validation and test
scenes with each decoder asked for (:data:`DECODERS`: BP + ICM; the LP rounded by argmax
and ICM; ``"mip"``, the exact MAP by an integer program, Koppula et al.'s decoding).
``loss="graph"`` trains on Koppula et al.'s per-scene loss instead of the per-segment
one (:func:`~ilcrf_pyro.labeling.crf.hamming_weights`). Every training solver runs with
each optimiser asked for (:data:`~ilcrf_pyro.labeling.crf.SOLVERS`: ``"bcfw"``,
block-coordinate Frank-Wolfe; ``"one_slack"``, svm-struct's one-slack cutting plane, the
published run's, stopped at ``epsilon``).

The (training, optimiser, decoding) triple is a setting, so it is **chosen on inner folds
of the training scenes** (:func:`~ilcrf_pyro.labeling.cornell_evaluation.inner_splits`): every
training solver is fitted on the inner fit scenes and scored, with each decoder, on the
held-out ones; the pair with the best pooled validation micro (ties: the first, BP +
ICM for both) is the fold's ``"chosen"`` row. The test folds only report.

C and edge_C are fixed (arguments, recorded), not chosen here: the comparison is of the
solvers at one setting, and every fit, inner and final, gets the same passes.

Each (fold, training solver, optimiser) is a task of
:func:`~ilcrf_pyro.distributed.run_tasks`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np
import torch

from ilcrf_pyro.checks import check_choice
from ilcrf_pyro.data.cornell import NUM_CLASSES, NUM_FOLDS, CornellDataset, CornellScene
from ilcrf_pyro.distributed import Task, run_tasks
from ilcrf_pyro.labeling.cornell_evaluation import (
    evaluated_predictions,
    fit_row,
    inner_splits,
)
from ilcrf_pyro.labeling.crf import LOSSES, SOLVERS
from ilcrf_pyro.labeling.metrics import (
    fold_statistics,
    labeling_metrics,
    paired_comparison,
    summary,
)

#: Training solvers (the ``CRFLabeler`` inference of the fit) and decoders (of
#: prediction), the reference first in each.
TRAINING = ("approximate", "qpbo", "lp")
DECODERS = ("approximate", "lp", "mip")
#: C (the nested-CV choice of node-only on 3 of the 4 home folds), edge_C (the middle of
#: the main run's grid), the passes of every fit (the main run's final context fit) and
#: the training solvers of a default run (an LP pass costs about twenty BP + ICM ones).
DEFAULTS = {"C": 30.0, "edge_C": 1.0, "epochs": 60, "inner_folds": 3,
            "training": ("approximate", "qpbo"), "decoders": ("approximate", "lp"),
            "loss": "micro", "solvers": ("bcfw",), "epsilon": 0.01}


def pair_name(training: str, decoding: str, solver: str = "bcfw") -> str:
    """``"train_<training>/decode_<decoding>"``, a row's key (``"train_<training>+<solver>/
    decode_<decoding>"`` for an optimiser other than BCFW)."""
    return f"train_{_fit_name(training, solver)}/decode_{decoding}"


def solver_fold(training: str, train: list[CornellScene], test: list[CornellScene],
                same_object: np.ndarray, *, C: float, edge_C: float, epochs: int,
                inner_folds: int, seed: int, threads: int = 1,
                decoders: Sequence[str] = DEFAULTS["decoders"],
                loss: str = DEFAULTS["loss"], solver: str = "bcfw",
                epsilon: float = DEFAULTS["epsilon"]) -> dict:
    """One task: the context labeler trained with ``training`` (and ``loss``, the optimiser
    ``solver`` stopped at ``epsilon``) on each inner split of ``train`` and on all of it,
    each fit decoded with every decoder of ``decoders``.

    Returns JSON values: ``"validation"`` (decoder -> ``{"truth", "predicted"}`` pooled
    over the inner validation folds), ``"test"`` (decoder -> predicted classes of the
    evaluated test segments), ``"truth"``, ``"scene"``, ``"objective"`` (the final
    fit's last relaxed or approximate training objective), ``"iterations"`` (its passes)
    and ``"seconds"``.
    """
    start = time.perf_counter()
    torch.set_num_threads(threads)
    passes = {"none": epochs, "parsimonious": epochs}
    validation = {decode: {"truth": [], "predicted": []} for decode in decoders}
    for fit_scenes, held_out in inner_splits(train, inner_folds):
        labeler, graphs = fit_row("context", "home", fit_scenes, held_out, same_object, C,
                                  edge_C, passes, seed, inference=training, loss=loss,
                                  solver=solver, epsilon=epsilon)
        truth = np.concatenate([s.labels[s.evaluated] for s in held_out])
        for decode in decoders:
            labeler.set_params(inference=decode)
            validation[decode]["truth"] += truth.tolist()
            validation[decode]["predicted"] += evaluated_predictions(
                labeler, graphs, held_out).tolist()
    labeler, graphs = fit_row("context", "home", train, test, same_object, C, edge_C,
                              passes, seed, inference=training, loss=loss, solver=solver,
                              epsilon=epsilon)
    objective = labeler.objective_trace_[-1]
    predicted = {}
    for decode in decoders:
        labeler.set_params(inference=decode)
        predicted[decode] = evaluated_predictions(labeler, graphs, test).tolist()
    return {"validation": validation, "test": predicted,
            "truth": np.concatenate([s.labels[s.evaluated] for s in test]).tolist(),
            "scene": np.concatenate([np.full(s.num_evaluated, s.scene) for s in test]).tolist(),
            "objective": objective, "iterations": len(labeler.objective_trace_),
            "seconds": time.perf_counter() - start}


def solver_comparison(dataset: CornellDataset, *, C: float = DEFAULTS["C"],
                      edge_C: float = DEFAULTS["edge_C"], epochs: int = DEFAULTS["epochs"],
                      inner_folds: int = DEFAULTS["inner_folds"],
                      training: Sequence[str] = DEFAULTS["training"],
                      decoders: Sequence[str] = DEFAULTS["decoders"],
                      loss: str = DEFAULTS["loss"],
                      solvers: Sequence[str] = DEFAULTS["solvers"],
                      epsilon: float = DEFAULTS["epsilon"], seed: int = 0,
                      folds: Sequence[int] | None = None, threads: int = 1,
                      workers: int | None = 1, scheduler: str | None = None,
                      results_dir: str | os.PathLike | None = None, resume: bool = False,
                      progress: bool = True) -> dict:
    """Every (training solver of ``training``, optimiser of ``solvers``, decoder of
    ``decoders``) triple, all trained with ``loss``, and the chosen one on the home
    ``folds`` (default all 4); a JSON-ready dict.

    Keys: ``"rows"`` (:func:`pair_name` and ``"chosen"`` -> ``{"micro",
    "macro_precision", "macro_recall", "fold_mean", "fold_se", "per_fold"}``),
    ``"selection"`` (per fold ``{"validation_micro": {row: ..}, "chosen": row}``),
    ``"paired"`` (every other row against the first triple, BP + ICM and BCFW by default:
    :func:`~ilcrf_pyro.labeling.metrics.paired_comparison`), ``"objective"``,
    ``"iterations"`` and ``"seconds"`` (training solver, or ``<training>+<optimiser>``
    for an optimiser other than BCFW -> per fold), ``"settings"``, ``"failures"``.

    Raises:
        ValueError: the dataset has no svm-struct edges (office), ``training`` names a
            solver not in :data:`TRAINING`, ``decoders`` one not in :data:`DECODERS`,
            ``solvers`` one not in :data:`~ilcrf_pyro.labeling.crf.SOLVERS`, or ``loss``
            is not one of :data:`~ilcrf_pyro.labeling.crf.LOSSES`.
    """
    training, decoders, solvers = list(training), list(decoders), list(solvers)
    for what, given, allowed in (("training solvers", training, TRAINING),
                                 ("decoders", decoders, DECODERS),
                                 ("optimisers", solvers, SOLVERS)):
        unknown = sorted(set(given) - set(allowed)) or ([] if given else ["(none)"])
        if unknown:
            raise ValueError(f"solver_comparison: unknown {what} {unknown}; choose from "
                             f"{allowed}")
    check_choice("loss", loss, LOSSES)
    fits = [(train, solver) for solver in solvers for train in training]
    rows = [(train, solver, decode) for train, solver in fits for decode in decoders]
    if dataset.scenes[0].edges is None:
        raise ValueError(f"solver_comparison: room {dataset.room!r} has no edge graph; the "
                         "context row needs the home svm-struct files")
    folds = list(range(NUM_FOLDS)) if folds is None else list(folds)
    settings = {"C": C, "edge_C": edge_C, "epochs": epochs, "inner_folds": inner_folds,
                "training": training, "decoders": decoders, "loss": loss,
                "solvers": solvers, "epsilon": epsilon, "seed": seed, "folds": folds,
                "selected_by": "micro on the inner validation folds"}
    jobs = [Task({"fold": fold, "training": train, "solver": solver, "seed": seed},
                 (train, *dataset.split(fold), dataset.same_object),
                 {"C": C, "edge_C": edge_C, "epochs": epochs, "inner_folds": inner_folds,
                  "seed": seed, "threads": threads, "decoders": decoders, "loss": loss,
                  "solver": solver, "epsilon": epsilon})
            for train, solver in sorted(fits, key=lambda fit: fit[0] != "lp") for fold in folds]
    # (the slow LP tasks first)
    report = run_tasks(jobs, solver_fold, scheduler=scheduler, workers=workers,
                       results_dir=results_dir, resume=resume, progress=progress,
                       description="home folds x training solvers")
    out = {(job.key["fold"], job.key["training"], job.key["solver"]): result
           for job, result in zip(jobs, report.results, strict=True)}

    def per_fold(name: str) -> dict[str, list]:
        return {_fit_name(*fit): [None if out[(f, *fit)] is None else out[(f, *fit)][name]
                                  for f in folds] for fit in fits}

    complete = [f for f in folds if all(out[(f, *fit)] is not None for fit in fits)]
    seconds = {fit: [None if s is None else round(s, 1) for s in times]
               for fit, times in per_fold("seconds").items()}
    result = {"room": dataset.room, "settings": settings, "rows": {}, "selection": [],
              "paired": {}, "failures": [{**f.key, "error": f.error} for f in report.failures],
              "objective": per_fold("objective"), "iterations": per_fold("iterations"),
              "seconds": seconds}
    if not complete:
        return result
    predictions = {pair_name(train, decode, solver): [out[f, train, solver]["test"][decode]
                                                      for f in complete]
                   for train, solver, decode in rows}
    chosen = []
    for f in complete:
        scores = {pair_name(train, decode, solver):
                  _micro(out[f, train, solver]["validation"][decode])
                  for train, solver, decode in rows}
        best = max(scores, key=lambda name: (scores[name], -list(scores).index(name)))
        result["selection"].append({"fold": f, "validation_micro": scores, "chosen": best})
        chosen.append(predictions[best][len(chosen)])
    predictions["chosen"] = chosen
    truth = [out[(f, *fits[0])]["truth"] for f in complete]
    scene = np.concatenate([out[(f, *fits[0])]["scene"] for f in complete])
    for name, predicted in predictions.items():
        pooled = labeling_metrics(np.concatenate(truth), np.concatenate(predicted), NUM_CLASSES)
        fold_measures = [summary(labeling_metrics(t, p, NUM_CLASSES))
                         for t, p in zip(truth, predicted, strict=True)]
        result["rows"][name] = {**summary(pooled), **fold_statistics(fold_measures),
                                "per_fold": fold_measures}
    train, solver, decode = rows[0]
    reference = pair_name(train, decode, solver)
    for name in predictions:
        if name != reference:
            result["paired"][f"{name}_vs_{reference}"] = paired_comparison(
                np.concatenate(truth), np.concatenate(predictions[name]),
                np.concatenate(predictions[reference]), scene, NUM_CLASSES, seed=seed)
    return result


def _fit_name(training: str, solver: str) -> str:
    """The key of a (training solver, optimiser) fit in the per-fold records."""
    return training if solver == "bcfw" else f"{training}+{solver}"


def _micro(pooled: dict) -> float:
    return 100.0 * float(np.mean(np.asarray(pooled["truth"]) == np.asarray(pooled["predicted"])))
