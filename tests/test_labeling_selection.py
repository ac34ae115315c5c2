"""Table 2's honest evaluation: settings chosen on inner folds of the training scenes
only (nested cross-validation), the folds' standard errors and the paired tests."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import binomtest

from ilcrf_pyro.labeling import cornell_evaluation
from ilcrf_pyro.labeling.cornell_evaluation import evaluate_fold_row, inner_splits
from ilcrf_pyro.labeling.metrics import (
    MEASURES,
    fold_statistics,
    labeling_metrics,
    paired_comparison,
)


def _scenes(numbers, segments=3):
    return [SimpleNamespace(scene=n, evaluated=np.ones(segments, bool),
                            labels=np.zeros(segments, int)) for n in numbers]


def test_inner_splits_partition_the_training_scenes():
    train = _scenes([9, 2, 14, 5, 7, 11, 3])
    splits = inner_splits(train, 3)
    validation = [s.scene for _, val in splits for s in val]
    assert sorted(validation) == sorted(s.scene for s in train)  # each scene held out once
    for fit, val in splits:
        assert not {s.scene for s in fit} & {s.scene for s in val}
        assert len(fit) + len(val) == len(train)
    assert [s.scene for s in splits[0][1]] == [2, 7, 14]  # round robin in scene order
    with pytest.raises(ValueError, match="inner_folds = 3 needs at least"):
        inner_splits(train[:2], 3)


def test_the_test_fold_never_chooses_a_setting(monkeypatch):
    """Every fit of the selection sees training scenes only; the chosen values are those
    with the best validation micro, and only the last fit (with them) sees the test."""
    train, test = _scenes(range(1, 10)), _scenes([20, 21])
    test_ids = {s.scene for s in test}
    calls = []
    # a fake labeler whose validation accuracy peaks at C = 30 and edge_C = 0.3
    best = {"C": 30.0, "edge_C": 0.3}

    def fake_run_row(row, room, fit, scored, same_object, C, edge_C, epochs, seed):
        calls.append((row, {s.scene for s in fit}, {s.scene for s in scored}, C, edge_C))
        truth = np.concatenate([s.labels for s in scored])
        right = best["C"] == C and (edge_C is None or edge_C == best["edge_C"])
        return truth, truth if right else (truth + 1) * (np.arange(len(truth)) % 2)

    monkeypatch.setattr(cornell_evaluation, "run_row", fake_run_row)
    out = evaluate_fold_row("context", "home", train, test, None, C_grid=[1.0, 30.0, 100.0],
                            edge_C_grid=[0.3, 1.0], inner_folds=3, epochs={}, seed=0)
    *selection, final = calls
    assert len(selection) == 3 * 3 + 2 * 3  # C on node-only, then edge_C on context
    for _, fit, scored, _, _ in selection:
        assert not (fit | scored) & test_ids
    assert final[2] == test_ids and final[3:] == (30.0, 0.3)
    assert out["selection"]["C"]["chosen"] == 30.0
    assert out["selection"]["edge_C"]["chosen"] == 0.3
    scores = out["selection"]["C"]["validation_micro"]
    assert scores[1] == 100.0 and max(scores[0], scores[2]) < 100.0
    assert out["scene"] == [20, 20, 20, 21, 21, 21]


def test_ties_go_to_the_first_value_and_one_value_is_no_choice(monkeypatch):
    def same_everywhere(row, room, fit, scored, *args):
        truth = np.concatenate([s.labels for s in scored])
        return truth, truth

    monkeypatch.setattr(cornell_evaluation, "run_row", same_everywhere)
    out = evaluate_fold_row("node_only", "home", _scenes(range(6)), _scenes([9]), None,
                            C_grid=[3.0, 1.0], edge_C_grid=[1.0], inner_folds=2, epochs={},
                            seed=0)
    assert out["selection"]["C"] == {"grid": [3.0, 1.0], "validation_micro": [100.0, 100.0],
                                     "chosen": 3.0}
    out = evaluate_fold_row("node_only", "home", _scenes(range(6)), _scenes([9]), None,
                            C_grid=[10.0], edge_C_grid=[1.0], inner_folds=2, epochs={}, seed=0)
    assert out["selection"]["C"]["validation_micro"] is None
    assert evaluate_fold_row("majority", "home", _scenes(range(6)), _scenes([9]), None,
                             C_grid=[10.0], edge_C_grid=[1.0], inner_folds=2, epochs={},
                             seed=0)["selection"] == {}


def test_fold_statistics_by_hand():
    folds = [{"micro": 50.0, "macro_precision": 40.0, "macro_recall": 30.0},
             {"micro": 60.0, "macro_precision": 40.0, "macro_recall": 34.0}]
    stats = fold_statistics(folds)
    assert stats["fold_mean"] == {"micro": 55.0, "macro_precision": 40.0, "macro_recall": 32.0}
    assert stats["fold_se"]["micro"] == pytest.approx(np.std([50, 60], ddof=1) / np.sqrt(2))
    assert stats["fold_se"]["macro_precision"] == 0.0
    assert fold_statistics(folds[:1])["fold_se"]["micro"] is None


def test_paired_comparison_counts_mcnemar_by_hand_and_is_seeded():
    truth = np.array([0, 1, 2, 0, 1, 2, 0, 1])
    a = np.array([0, 1, 2, 0, 1, 2, 1, 0])  # 6 right
    b = np.array([0, 2, 0, 1, 1, 2, 0, 1])  # 5 right
    groups = np.array([1, 1, 2, 2, 3, 3, 4, 4])
    out = paired_comparison(truth, a, b, groups, 3, num_resamples=500, seed=3)
    # a only right at 1, 2, 3; b only right at 6, 7
    assert out["mcnemar"] == {"a_only": 3, "b_only": 2, "p": binomtest(3, 5).pvalue}
    for m in MEASURES:
        assert out["difference"][m] == pytest.approx(
            labeling_metrics(truth, a, 3)[m] - labeling_metrics(truth, b, 3)[m])
        low, high = out["bootstrap"][m]["ci95"]
        assert low <= high and 0 < out["bootstrap"][m]["p"] <= 1
    assert out["num_scenes"] == 4 and out["num_segments"] == 8
    assert paired_comparison(truth, a, b, groups, 3, num_resamples=500, seed=3) == out
    same = paired_comparison(truth, a, a, groups, 3, num_resamples=200)
    assert same["mcnemar"]["p"] == 1.0 and same["bootstrap"]["micro"]["p"] == 1.0


def test_a_clearly_better_labeler_is_significant_and_a_bad_shape_is_refused():
    rng = np.random.default_rng(0)
    truth = rng.integers(0, 4, 400)
    good = np.where(rng.random(400) < 0.9, truth, (truth + 1) % 4)
    poor = np.where(rng.random(400) < 0.5, truth, (truth + 1) % 4)
    out = paired_comparison(truth, good, poor, np.repeat(np.arange(20), 20), 4)
    assert out["mcnemar"]["p"] < 1e-6
    assert out["bootstrap"]["micro"]["p"] <= 2 / 2001 + 1e-12  # every resample agrees
    assert out["bootstrap"]["micro"]["ci95"][0] > 20
    with pytest.raises(ValueError, match="one shape"):
        paired_comparison(truth, good[:-1], poor, np.zeros(400), 4)
    json.dumps(out)  # JSON-ready
