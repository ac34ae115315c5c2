"""Table 2 on THOR point-cloud rooms (ilcrf_pyro.labeling.thor_evaluation), QUICK settings."""

import json

import numpy as np
import pytest

from ilcrf_pyro.data.thor import balanced_subset, main_thor_rooms
from ilcrf_pyro.labeling import thor_evaluation
from ilcrf_pyro.labeling.graphs import UNLABELED
from ilcrf_pyro.labeling.thor_evaluation import (
    COMPARISONS,
    DEFAULTS,
    QUICK,
    QUICK_FOLDS,
    ROW_TITLES,
    ROWS,
    format_thor_table,
    thor_labeling_cv,
)

TINY = {**QUICK, "num_rooms": 6, "max_epochs": 2, "num_iterations": 1, "num_sweeps": 3}


@pytest.fixture(scope="module")
def rooms():
    return main_thor_rooms()


@pytest.fixture(scope="module")
def quick(rooms):
    return thor_labeling_cv(rooms, num_folds=QUICK_FOLDS, seed=0, settings=QUICK,
                            progress=False)


def test_main_rooms_are_thirty_of_each_type(rooms):
    assert len(rooms) == 90
    counts = {t: sum(r.room_type == t for r in rooms) for t in ("living_room", "bedroom",
                                                                 "kitchen")}
    assert counts == {"living_room": 30, "bedroom": 30, "kitchen": 30}
    subset = balanced_subset(rooms, 12)
    assert len(subset) == 12 and sum(r.room_type == "kitchen" for r in subset) == 4


def test_quick_has_every_row_with_metrics_in_range(quick):
    assert tuple(quick["rows"]) == ROWS
    assert quick["num_rooms"] == QUICK["num_rooms"]
    for row, entry in quick["rows"].items():
        for key in ("micro", "macro_precision", "macro_recall"):
            assert 0.0 <= entry[key] <= 100.0, (row, key)
        assert len(entry["per_fold"]) == QUICK_FOLDS
        assert sum(f["num_segments"] for f in entry["per_fold"]) == quick["num_segments"]
    assert quick["settings"] == {**DEFAULTS, **QUICK}
    json.dumps(quick)  # JSON-ready


def test_segments_are_the_scored_test_segments_of_every_row(quick):
    """``segments`` holds each scored segment once, in its test room, and the rows' pooled
    micro accuracy follows from its predictions."""
    segments = quick["segments"]
    n = quick["num_segments"]
    assert len(segments["room"]) == len(segments["truth"]) == n
    assert set(segments["room"]) == {room for fold in quick["folds"] for room in fold}
    assert UNLABELED not in segments["truth"]
    truth = np.asarray(segments["truth"])
    for row in ROWS:
        predicted = np.asarray(segments["predicted"][row])
        assert predicted.shape == (n,)
        assert 100.0 * (predicted == truth).mean() == pytest.approx(quick["rows"][row]["micro"])


def test_chance_and_max_class_are_at_their_levels(quick):
    k = len(quick["classes"])
    chance = quick["rows"]["chance"]["micro"]
    assert 100.0 / k / 5 < chance < 100.0 / k * 5
    # the majority class of the training folds predicts one class per fold
    present = sum(entry["support"] > 0 for entry in quick["per_class"].values())
    assert quick["rows"]["max_class"]["macro_recall"] <= 100.0 * QUICK_FOLDS / present + 1e-9
    # appearance is far above chance even in the quick setting
    assert quick["rows"]["appearance"]["micro"] > 2 * chance


def test_confusions_count_every_scored_segment(quick):
    k = len(quick["classes"])
    for row in ("appearance_context", "ilcrf"):
        confusion = np.array(quick["confusion"][row])
        assert confusion.shape == (k, k)
        assert confusion.sum() == quick["num_segments"]
        micro = 100.0 * np.trace(confusion) / confusion.sum()
        assert micro == pytest.approx(quick["rows"][row]["micro"])
    supports = sum(entry["support"] for entry in quick["per_class"].values())
    assert supports == quick["num_segments"]
    for entry in quick["helped_classes"]:
        assert entry["delta"] > 0
    for entry in quick["hurt_classes"]:
        assert entry["delta"] < 0
    for cell in quick["most_confused"]:
        assert cell["truth"] != cell["predicted"] and cell["count"] > 0


def test_table_names_every_row_and_says_the_paper_is_cornell(quick):
    table = format_thor_table(quick)
    for row in ROWS:
        assert ROW_TITLES[row] in table
    assert "Cornell" in table and "not THOR" in table


def test_paired_tests_and_fold_table_agree_with_the_rows(quick):
    """Each paired comparison's differences are the pooled rows' differences, McNemar's
    discordant counts are the micro difference in segments, and the table prints every
    fold's ILCRF and appearance + context rows with the count of folds ILCRF leads."""
    n, rows = quick["num_segments"], quick["rows"]
    assert list(quick["paired"]) == [f"{a}_vs_{b}" for a, b in COMPARISONS]
    for (a, b), test in zip(COMPARISONS, quick["paired"].values(), strict=True):
        assert test["num_segments"] == n and test["num_scenes"] == QUICK["num_rooms"]
        for m in ("micro", "macro_precision", "macro_recall"):
            assert test["difference"][m] == pytest.approx(rows[a][m] - rows[b][m])
            low, high = test["bootstrap"][m]["ci95"]
            assert low <= high and 0.0 < test["bootstrap"][m]["p"] <= 1.0
        mcnemar = test["mcnemar"]
        assert mcnemar["a_only"] - mcnemar["b_only"] == round(test["difference"]["micro"]
                                                              * n / 100.0)
    for row in ROWS:
        folds = [f["micro"] for f in rows[row]["per_fold"]]
        assert rows[row]["fold_mean"]["micro"] == pytest.approx(np.mean(folds))
    table = format_thor_table(quick)
    ilcrf, context = rows["ilcrf"]["per_fold"], rows["appearance_context"]["per_fold"]
    for f, (ours, theirs) in enumerate(zip(ilcrf, context, strict=True)):
        assert (f"| {f} | {ours['num_segments']} | {theirs['micro']:.2f} / "
                f"{theirs['macro_precision']:.2f} / {theirs['macro_recall']:.2f} | "
                f"{ours['micro']:.2f} /") in table
    ahead = sum(o["micro"] > t["micro"] for o, t in zip(ilcrf, context, strict=True))
    assert f"ILCRF ahead on {ahead} of {QUICK_FOLDS} folds in micro" in table
    assert "McNemar" in table and "Recall hurt most" in table


def test_same_seed_same_result_other_seed_other(rooms):
    a = thor_labeling_cv(rooms, num_folds=2, seed=3, settings=TINY, progress=False)
    b = thor_labeling_cv(rooms, num_folds=2, seed=3, settings=TINY, progress=False)
    a.pop("timings"), b.pop("timings")
    assert a == b
    c = thor_labeling_cv(rooms, num_folds=2, seed=4, settings=TINY, progress=False)
    assert c["folds"] != a["folds"] or c["rows"]["chance"] != a["rows"]["chance"]


def test_unknown_setting_raises(rooms):
    with pytest.raises(ValueError, match="unknown settings"):
        thor_labeling_cv(rooms, settings={"max_epoch": 3}, progress=False)


def test_the_human_prior_of_learning_is_a_setting(rooms, monkeypatch):
    """sitting_share, its learning, seat_yaws and the annealing reach the affordance
    learning of every fold (Algorithm 1 reads B_h from the learned affordances: the
    learned share); bad values are refused before any fold."""
    seen = []
    learn = thor_evaluation.fit_room_affordances

    def spy(train, classes, **settings):
        learned = learn(train, classes, **settings)
        seen.append((settings["sitting_share"], settings["seat_yaws"],
                     learned.settings["sitting_share"], learned.seat_yaws,
                     learned.settings["anneal_start"], learned.settings["anneal_iterations"],
                     learned.settings["learn_sitting_share"]))
        assert learned.sitting_share == learned.sitting_share_trace[-1] != 0.8
        return learned

    monkeypatch.setattr(thor_evaluation, "fit_room_affordances", spy)
    result = thor_labeling_cv(rooms, num_folds=2, seed=3, progress=False,
                              settings={**TINY, "sitting_share": 0.8, "seat_yaws": "facing",
                                        "anneal_start": 0.3, "anneal_iterations": 20,
                                        "learn_sitting_share": True})
    assert not result["failures"]
    assert seen == [(0.8, "facing", 0.8, "facing", 0.3, 20, True)] * 2
    assert result["settings"]["sitting_share"] == 0.8
    assert result["settings"]["anneal_iterations"] == 20
    for bad, name in (({"sitting_share": 1.0}, "sitting_share"),
                      ({"seat_yaws": "sideways"}, "seat_yaws"),
                      ({"anneal_start": 0.0}, "anneal_start"),
                      ({"anneal_iterations": -2}, "anneal_iterations"),
                      ({"learn_sitting_share": "yes"}, "learn_sitting_share")):
        with pytest.raises(ValueError, match=name):
            thor_labeling_cv(rooms, settings={**TINY, **bad}, progress=False)


def test_the_affordance_estimator_is_a_setting(rooms, monkeypatch):
    """affordance_estimator reaches Algorithm 1 of every fold, its features are the
    conditionals' means (rows summing to 1, not multiples of 1 / kept sweeps), and a bad
    value is refused before any fold."""
    seen = []
    features = thor_evaluation.dataset_affordance_features

    def spy(rooms, learned, **settings):
        out = features(rooms, learned, **settings)
        seen.append((settings["estimator"], out))
        return out

    monkeypatch.setattr(thor_evaluation, "dataset_affordance_features", spy)
    result = thor_labeling_cv(rooms, num_folds=2, seed=3, progress=False,
                              settings={**TINY, "affordance_estimator": "conditional"})
    assert not result["failures"] and result["settings"]["affordance_estimator"] == "conditional"
    assert [estimator for estimator, _ in seen] == ["conditional"] * 2
    kept = TINY["num_sweeps"] - TINY["burn_in"]
    for _, per_room in seen:
        stacked = np.concatenate(per_room)
        np.testing.assert_allclose(stacked.sum(1), 1.0)
        assert ((stacked * kept) % 1 > 1e-6).any()  # not a histogram of samples
    with pytest.raises(ValueError, match="affordance_estimator"):
        thor_labeling_cv(rooms, settings={**TINY, "affordance_estimator": "mode"},
                         progress=False)
