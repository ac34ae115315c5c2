"""Labeling measures of the paper's Table 2: micro P/R, macro precision, macro recall.

One label is predicted per segment, so micro precision = micro recall = accuracy over
the labeled segments. The macro measures follow the published majority-class rows
(26.23 / 26.23 / 5.88 on office): **macro precision** is the mean precision over the
classes that are predicted at least once (a class never predicted has no precision),
**macro recall** the mean recall over the classes present in the truth (K = 17 on
Cornell, hence 100 / 17 = 5.88 for a constant predictor). Unlabeled segments
(``UNLABELED``) are left out of every count. All values are percentages.
"""

from __future__ import annotations

import numpy as np

from ilcrf_pyro.labeling.graphs import UNLABELED
from ilcrf_pyro.resampling import NUM_RESAMPLES, percentile_summary

#: Table 2's three measures, the keys of :func:`labeling_metrics` every table reports.
MEASURES = ("micro", "macro_precision", "macro_recall")

#: The paper's Table 2 (object labeling on Cornell RGB-D), percent: row -> (office micro,
#: macro P, macro R, home micro, macro P, macro R). ``appearance_context`` is the
#: "Koppula et al." row (parsimonious object-object context). The paper prints 26.33 for
#: the office majority class; the data give 181 / 690 = 26.23 (the data README's number).
PAPER_TABLE2 = {
    "chance": (5.88, 5.88, 5.88, 5.88, 5.88, 5.88),
    "max_class": (26.33, 26.33, 5.88, 29.38, 29.38, 5.88),
    "affordances": (29.13, 16.28, 16.67, 33.62, 16.37, 15.30),
    "appearance": (77.97, 69.44, 66.23, 56.50, 37.18, 34.73),
    "affordances_appearance": (79.71, 73.45, 69.76, 59.00, 38.86, 37.54),
    "appearance_context": (84.06, 80.52, 72.64, 73.38, 56.81, 54.80),
    "ilcrf": (85.22, 83.20, 74.11, 72.50, 59.07, 56.02),
}


def labeling_metrics(truth, predicted, num_classes: int) -> dict:
    """Table 2's measures of ``predicted`` against ``truth`` (both ``(S,)`` class indices).

    Returns ``{"micro", "macro_precision", "macro_recall"}`` (percent), ``"confusion"``
    ``(K, K)`` counts (rows: truth, columns: prediction), per-class ``"precision"`` and
    ``"recall"`` (percent, None where undefined), ``"support"`` (true segments per
    class) and ``"num_segments"`` (labeled segments scored).
    """
    truth, predicted = np.asarray(truth), np.asarray(predicted)
    if truth.shape != predicted.shape or truth.ndim != 1:
        raise ValueError(f"labeling_metrics: truth and predicted must be (S,) arrays of one "
                         f"shape, got {truth.shape} and {predicted.shape}")
    keep = truth != UNLABELED
    truth, predicted = truth[keep], predicted[keep]
    if not len(truth):
        raise ValueError("labeling_metrics: no labeled segment to score")
    for name, values in (("truth", truth), ("predicted", predicted)):
        if values.min() < 0 or values.max() >= num_classes:
            raise ValueError(f"labeling_metrics: {name} holds classes outside "
                             f"0..{num_classes - 1}: {sorted(set(values.tolist()))[:5]}")
    confusion, precision, recall = _confusion_rates(truth, predicted, num_classes)
    return {
        **_percentages(confusion, precision, recall),
        "confusion": confusion.tolist(),
        "precision": [None if np.isnan(p) else 100.0 * float(p) for p in precision],
        "recall": [None if np.isnan(r) else 100.0 * float(r) for r in recall],
        "support": confusion.sum(1).tolist(),
        "num_segments": len(truth),
    }


def summary(metrics: dict) -> dict:
    """The :data:`MEASURES` of a :func:`labeling_metrics` result."""
    return {key: metrics[key] for key in MEASURES}


def most_confused(confusion, class_names, top: int = 5) -> list[dict]:
    """The ``top`` largest off-diagonal cells: ``{"truth", "predicted", "count"}``."""
    confusion = np.asarray(confusion)
    off = confusion.copy()
    np.fill_diagonal(off, 0)
    order = np.argsort(off, axis=None)[::-1][:top]
    rows, cols = np.unravel_index(order, off.shape)
    return [{"truth": class_names[r], "predicted": class_names[c], "count": int(off[r, c])}
            for r, c in zip(rows, cols, strict=True) if off[r, c] > 0]


def fold_statistics(per_fold: list[dict]) -> dict:
    """``{"fold_mean": {measure: ..}, "fold_se": {measure: ..}}`` over the folds' measures
    (standard error = sample std / sqrt(folds); None with one fold)."""
    values = {m: np.array([fold[m] for fold in per_fold], dtype=float) for m in MEASURES}
    return {"fold_mean": {m: float(v.mean()) for m, v in values.items()},
            "fold_se": {m: float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else None
                        for m, v in values.items()}}


def paired_comparison(truth, predicted_a, predicted_b, groups, num_classes: int, *,
                      num_resamples: int = NUM_RESAMPLES, seed: int = 0) -> dict:
    """Labeler A against labeler B on the same segments (``(S,)`` each; ``groups`` ``(S,)``
    the scene of each segment).

    Returns ``{"difference": {measure: A - B}`` (percentage points, pooled),
    ``"mcnemar": {"a_only", "b_only", "p"}`` (segments only A / only B gets right, and
    McNemar's exact two-sided p: the binomial test of ``a_only`` among the discordant
    segments), ``"bootstrap": {measure: {"p", "ci95"}}`` (the scenes resampled with
    replacement ``num_resamples`` times, seeded: the two-sided percentile p of the
    difference and its 95 % interval, :func:`~ilcrf_pyro.resampling.percentile_summary`),
    ``"num_segments"``, ``"num_scenes"``}``.
    """
    from scipy.stats import binomtest

    truth, a, b = (np.asarray(x) for x in (truth, predicted_a, predicted_b))
    groups = np.asarray(groups)
    if not (truth.shape == a.shape == b.shape == groups.shape) or truth.ndim != 1:
        raise ValueError(f"paired_comparison: truth, both predictions and groups must be (S,) "
                         f"arrays of one shape, got {truth.shape}, {a.shape}, {b.shape}, "
                         f"{groups.shape}")
    right_a, right_b = a == truth, b == truth
    a_only, b_only = int((right_a & ~right_b).sum()), int((~right_a & right_b).sum())
    discordant = a_only + b_only
    p_mcnemar = 1.0 if discordant == 0 else float(binomtest(a_only, discordant).pvalue)
    difference = {m: _measures(truth, a, num_classes)[m] - _measures(truth, b, num_classes)[m]
                  for m in MEASURES}
    scenes = np.unique(groups)
    members = [np.flatnonzero(groups == scene) for scene in scenes]
    rng = np.random.default_rng(seed)
    draws = {m: np.empty(num_resamples) for m in MEASURES}
    for r in range(num_resamples):
        index = np.concatenate([members[k] for k in rng.integers(len(scenes), size=len(scenes))])
        mine, theirs = (_measures(truth[index], x[index], num_classes) for x in (a, b))
        for m in MEASURES:
            draws[m][r] = mine[m] - theirs[m]
    bootstrap = {m: percentile_summary(values) for m, values in draws.items()}
    return {"difference": difference,
            "mcnemar": {"a_only": a_only, "b_only": b_only, "p": p_mcnemar},
            "bootstrap": bootstrap, "num_segments": len(truth),
            "num_scenes": len(scenes)}


def _measures(truth: np.ndarray, predicted: np.ndarray, num_classes: int) -> dict:
    """:data:`MEASURES` (percent) alone: the bootstrap's inner loop."""
    return _percentages(*_confusion_rates(truth, predicted, num_classes))


def _confusion_rates(truth: np.ndarray, predicted: np.ndarray, num_classes: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``(K, K)`` confusion counts (one ``bincount``) and the per-class precision and
    recall fractions (NaN where undefined)."""
    confusion = np.bincount(truth * num_classes + predicted,
                            minlength=num_classes * num_classes).reshape(num_classes, num_classes)
    correct = np.diag(confusion).astype(float)
    predicted_count, true_count = confusion.sum(0), confusion.sum(1)
    precision = np.where(predicted_count > 0, correct / np.maximum(predicted_count, 1), np.nan)
    recall = np.where(true_count > 0, correct / np.maximum(true_count, 1), np.nan)
    return confusion, precision, recall


def _percentages(confusion: np.ndarray, precision: np.ndarray, recall: np.ndarray) -> dict:
    return {"micro": 100.0 * float(np.trace(confusion) / confusion.sum()),
            "macro_precision": 100.0 * float(np.nanmean(precision)),
            "macro_recall": 100.0 * float(np.nanmean(recall))}
