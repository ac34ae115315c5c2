"""The arrangement evaluation (scenarios, metrics, folds) and its experiment scripts.

The scripts' ``--quick`` runs are checked for complete, finite output files, not for the
paper's targets (those are benchmarks: the full runs).
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from ilcrf_pyro.arrangement import SupportModel, fitted
from ilcrf_pyro.arrangement.evaluation import (
    SCENARIOS,
    HumanTermsChosen,
    OracleHumans,
    Tuned,
    category_errors,
    cross_validate,
    evaluate_fold,
    fold_means,
    folds,
    paired_comparison,
    placement_errors,
    score,
    tasks,
    with_learning_seed,
)
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.data.synthetic import make_synthetic_rooms
from ilcrf_pyro.human_recovery import occupant_candidates, occupant_places
from ilcrf_pyro.humans import human_candidates
from ilcrf_pyro.spec import PAPER_VARIANTS, ModelSpec, load_model

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
METRICS = ("location_m", "location_std", "height_m", "height_std")


def test_placement_errors_are_nearest_instance_distances():
    truth = np.array([[0.0, 0.0, 1.0], [3.0, 0.0, 0.5]])
    predicted = np.array([[0.0, 4.0, 0.0], [2.0, 0.0, 0.5]])
    location, height = placement_errors(predicted, truth)
    assert location == pytest.approx((4.0 + 1.0) / 2)  # nearest: instance 0, then 1
    assert height == pytest.approx((1.0 + 0.0) / 2)
    # per type, then the mean over types
    categories = ["a", "b"]
    loc, hei = score(categories, predicted, truth)
    assert loc == pytest.approx((4.0 + 1.0) / 2) and hei == pytest.approx(0.5)


def test_folds_partition_the_rooms():
    rooms = make_synthetic(7, seed=0)
    parts = folds(rooms, 3, seed=1)
    assert sorted(i for part in parts for i in part) == list(range(7))
    assert [len(p) for p in parts] in ([3, 2, 2], [2, 3, 2], [2, 2, 3])
    assert parts == folds(rooms, 3, seed=1) and parts != folds(rooms, 3, seed=2)
    with pytest.raises(ValueError, match="num_folds"):
        folds(rooms, 1)
    with pytest.raises(ValueError, match="num_folds"):
        folds(rooms, 8)
    with pytest.raises(ValueError, match=r"needs at least 2 rooms .*got 1"):
        folds(rooms[:1], 2)


def test_scenarios_remove_what_they_arrange():
    rooms = make_synthetic(6, seed=3)
    support = SupportModel().fit(rooms)
    room = rooms[0]
    types = {obj.category for obj in room.objects}
    partial = tasks(room, "partially_filled", types, support)
    assert partial
    for scene, categories, truth in partial:
        (cat,) = set(categories)
        assert all(obj.category != cat for obj in scene.objects)
        assert len(scene.objects) == len(room.objects) - len(categories) or any(
            o.support is None for o in scene.objects)
        assert truth.shape == (len(categories), 3)
    (empty,) = tasks(room, "empty", types, support)
    scene, categories, truth = empty
    assert scene.objects == () and len(categories) <= len(room.objects)
    assert truth.shape == (len(categories), 3)
    with pytest.raises(ValueError, match="unknown scenario"):
        tasks(room, "crowded", types, support)


def test_cross_validation_never_tests_on_training_rooms(monkeypatch):
    rooms = make_synthetic(6, seed=4)
    seen = []
    from ilcrf_pyro.arrangement import evaluation

    original = evaluation.evaluate_fold

    def spy(variant, train, test, *args, **kwargs):
        seen.append(({r.id for r in train}, {r.id for r in test}))
        return original(variant, train, test, *args, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate_fold", spy)
    variant = load_model("chance")
    result = cross_validate([variant], rooms, num_folds=3, progress=False)
    assert len(seen) == 3
    for train, test in seen:
        assert not train & test and len(train | test) == 6
    for scenario in SCENARIOS:
        row = result["table"][scenario]["chance"]
        assert all(math.isfinite(row[key]) for key in METRICS)
        assert len(row["per_fold"]) == 3
    with pytest.raises(ValueError, match="distinct"):
        cross_validate([variant, variant], rooms, num_folds=2, progress=False)


def run_script(name: str, *args: str, timeout: int = 120) -> tuple[subprocess.CompletedProcess,
                                                                    float]:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, str(EXPERIMENTS / name), *args], capture_output=True,
                          text=True, timeout=timeout)
    return done, time.perf_counter() - start


def test_table3_quick_on_thor_is_complete_and_finite(tmp_path):
    done, seconds = run_script("arrangement.py", "--dataset", "thor", "--out", str(tmp_path),
                               "--quick", "--workers", "1")
    assert done.returncode == 0, done.stderr
    assert seconds < 120
    summary = json.loads((tmp_path / "table3.json").read_text())
    for scenario in SCENARIOS:
        assert list(summary[scenario]) == list(PAPER_VARIANTS)
        for name, row in summary[scenario].items():
            for key in METRICS:
                assert math.isfinite(row[key]), (scenario, name, key)
            assert row["location_m"] > 0
    assert summary["settings"]["quick"] and summary["settings"]["folds"] == 2
    assert summary["selection"] == {} and "tune" not in summary["settings"]  # no --tune
    assert "Settings chosen on validation folds" not in (tmp_path / "table3.md").read_text()
    # every row's model settings, the psi_oo form and prior included
    assert list(summary["variants"]) == list(PAPER_VARIANTS)
    assert summary["variants"]["crf"]["humans"] == "none"
    assert {row["context_form"] for row in summary["variants"].values()} == {"nearest"}
    assert summary["variants"]["ilcrf"]["arrangement"]["num_sweeps"] == \
        summary["settings"]["num_sweeps"]
    assert set(summary["ratios"]) == set(SCENARIOS)
    for scenario in SCENARIOS:  # ILCRF against the eight others, task by task
        assert set(summary["paired"][scenario]) == set(PAPER_VARIANTS) - {"ilcrf"}
        for row in summary["paired"][scenario].values():
            assert row["n"] > 0 and 0.0 <= row["p_location"] <= 1.0
            assert 0 < row["num_rooms"] <= row["n"] and 0.0 < row["p_location_rooms"] <= 1.0
    predictions = json.loads((tmp_path / "predictions.json").read_text())
    for scenario in SCENARIOS:  # per category: the mean over its predicted objects
        assert list(summary["per_category"][scenario]) == list(PAPER_VARIANTS)
        rows = [r for r in predictions["ilcrf"] if r["scenario"] == scenario]
        errors = summary["per_category"][scenario]["ilcrf"]
        assert sum(e["objects"] for e in errors.values()) == sum(
            len(r["categories"]) for r in rows)
    # a partially filled task places one category: its error is that category's mean
    rows = [r for r in predictions["ilcrf"] if r["scenario"] == "partially_filled"]
    for cat, error in summary["per_category"]["partially_filled"]["ilcrf"].items():
        tasks = [r for r in rows if r["categories"][0] == cat]
        assert error["objects"] == sum(len(r["categories"]) for r in tasks)
        assert error["location_m"] == pytest.approx(  # the rows' positions are rounded
            sum(r["location_m"] * len(r["categories"]) for r in tasks) / error["objects"],
            abs=1e-3)
    markdown = (tmp_path / "table3.md").read_text()
    assert "| ilcrf |" in markdown and "1.33 / 0.09" in markdown  # ours, then the paper's
    assert "## Location error (m) per category, partially filled" in markdown
    assert "ILCRF against each variant, task by task" in markdown
    assert "| location diff | p | rooms p |" in markdown
    assert (tmp_path / "table3.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "per_category.png").read_bytes()[:4] == b"\x89PNG"
    assert set(predictions) == set(PAPER_VARIANTS)
    for row in predictions["ilcrf"]:
        assert len(row["predicted"]) == len(row["truth"]) == len(row["categories"])
        assert row["scenario"] in SCENARIOS and row["fold"] in (0, 1)
    test_rooms = {r for part in summary["folds"] for r in part}
    assert {row["room"] for row in predictions["ilcrf"]} <= test_rooms


def test_table3_seeds_are_replicates(tmp_path):
    """--seeds runs every (fold, model) once per seed and reports each seed's row;
    --seed-learning is recorded; a bad list is a one-line error."""
    done, _ = run_script("arrangement.py", "--dataset", "synthetic", "--out", str(tmp_path),
                         "--quick", "--models", "chance,crf", "--seeds", "0,4",
                         "--seed-learning", "--workers", "1")
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "table3.json").read_text())
    assert summary["settings"]["seeds"] == [0, 4] and summary["settings"]["seed_learning"]
    for scenario in SCENARIOS:
        row = summary[scenario]["crf"]
        assert len(row["per_seed"]) == 2
        assert row["location_m"] == pytest.approx(
            sum(loc for loc, _ in row["per_seed"]) / 2, abs=1e-4)
    predictions = json.loads((tmp_path / "predictions.json").read_text())
    assert {r["seed"] for r in predictions["crf"]} == {0, 4}
    markdown = (tmp_path / "table3.md").read_text()
    assert "## Per seed (chains and learning seeded" in markdown and "| crf | " in markdown
    done, _ = run_script("arrangement.py", "--dataset", "synthetic", "--out", str(tmp_path),
                         "--quick", "--seeds", "0,x")
    assert done.returncode == 2
    assert "--seeds must be comma-separated integers" in done.stderr
    assert "Traceback" not in done.stderr


def test_table3_bad_model_name_is_one_line(tmp_path):
    done, _ = run_script("arrangement.py", "--dataset", "synthetic", "--out", str(tmp_path),
                         "--quick", "--models", "chance,unicorn")
    assert done.returncode == 2
    assert "unknown model 'unicorn'" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize("command", ["flcrf", "alpha", "num_crfs"])
def test_analyses_quick_are_complete_and_finite(command, tmp_path):
    done, _ = run_script("arrangement_analyses.py", command, "--dataset", "synthetic", "--out",
                         str(tmp_path), "--quick", "--workers", "1")
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / f"{command}.json").read_text())
    assert summary["command"] == command and len(summary["values"]) == 2
    for rows in summary["table"].values():
        swept = [name for name in rows if "@" in name]
        assert len(swept) == 2
        for row in rows.values():
            assert all(math.isfinite(row[key]) for key in METRICS)
    for entry in summary["comparison"].values():
        assert math.isfinite(entry["min"]) and entry["min"] <= entry["max"]
    if command == "num_crfs":
        assert set(summary["table"]) == {"empty"}
    assert (tmp_path / f"{command}.png").read_bytes()[:4] == b"\x89PNG"


def test_types_all_needs_enough_instances(tmp_path):
    done, _ = run_script("arrangement.py", "--dataset", "thor", "--out", str(tmp_path),
                         "--quick", "--types", "all")
    assert done.returncode == 2
    assert "no object type has >= 20 instances in the 6 rooms" in done.stderr
    assert "Traceback" not in done.stderr


def test_paired_comparison_pairs_tasks_and_tests_them():
    def row(fold, room, scenario, categories, location, height, seed=0):
        return {"fold": fold, "seed": seed, "room": room, "scenario": scenario,
                "categories": categories, "location_m": location, "height_m": height}

    ours = [row(0, f"r{k}", "partially_filled", ["tv"], 1.0 + 0.1 * k, 0.2) for k in range(8)]
    worse = [row(0, f"r{k}", "partially_filled", ["tv"], 1.5 + 0.1 * k + 0.01 * k * k, 0.2)
             for k in range(8)]
    worse.append(row(1, "unpaired", "partially_filled", ["tv"], 9.0, 9.0))  # no partner
    result = paired_comparison({"ilcrf": ours, "crf": worse, "same": list(ours)}, "ilcrf",
                               scenarios=("partially_filled", "empty"))
    crf = result["partially_filled"]["crf"]
    diff = np.array([b["location_m"] - a["location_m"] for a, b in zip(ours, worse[:8],
                                                                           strict=True)])
    assert crf["n"] == 8
    assert crf["p_location"] == pytest.approx(stats.wilcoxon(diff).pvalue)
    assert crf["p_location"] < 0.01 and crf["mean_diff_location"] == pytest.approx(diff.mean())
    assert crf["reference_better_location"] == 1.0
    assert crf["p_height"] == 1.0 and crf["mean_diff_height"] == 0.0  # every pair ties
    assert result["partially_filled"]["same"]["p_location"] == 1.0
    assert result["empty"]["crf"] == {"n": 0, "num_rooms": 0, "p_location": None,
                                      "mean_diff_location": None, "p_location_rooms": None,
                                      "p_height": None, "mean_diff_height": None,
                                      "p_height_rooms": None,
                                      "reference_better_location": None}
    with pytest.raises(ValueError, match="no predictions of 'ilcrf'"):
        paired_comparison({"crf": worse}, "ilcrf")
    # a task run under several seeds is one pair of the errors averaged over the seeds
    ours2 = ours + [row(0, f"r{k}", "partially_filled", ["tv"], 1.2 + 0.1 * k, 0.4, seed=1)
                    for k in range(8)]
    worse2 = worse[:8] + [row(0, f"r{k}", "partially_filled", ["tv"], 1.1 + 0.3 * k, 0.4,
                              seed=1) for k in range(8)]
    twice = paired_comparison({"ilcrf": ours2, "crf": worse2}, "ilcrf")["partially_filled"]
    mean_diff = np.array([(b0["location_m"] + b1["location_m"] - a0["location_m"]
                           - a1["location_m"]) / 2 for a0, a1, b0, b1 in zip(
                              ours2[:8], ours2[8:], worse2[:8], worse2[8:], strict=True)])
    assert twice["crf"]["n"] == 8
    assert twice["crf"]["mean_diff_location"] == pytest.approx(mean_diff.mean())
    assert twice["crf"]["p_location"] == pytest.approx(stats.wilcoxon(mean_diff).pvalue)
    # only the seeds both variants have count
    once = paired_comparison({"ilcrf": ours2, "crf": worse[:8]}, "ilcrf")["partially_filled"]
    assert once["crf"]["mean_diff_location"] == pytest.approx(diff.mean())


def test_seeds_with_learning_are_replicates_of_the_whole_fit():
    """seed_learning: task seed s fits with [learning] seed = s and arranges with chain
    seed s (evaluate_fold with that seed alone); without it the learning seed stays the
    variant's. with_learning_seed reaches through every wrapper."""
    rooms = make_synthetic(4, seed=1)
    spec = load_model("ilcrf_h", num_sweeps=3, burn_in=1, grid_step=0.4, num_yaws=2,
                      human_grid_step=0.6, num_iterations=1)
    seeded = cross_validate([spec], rooms, num_folds=2, seeds=[3],
                            scenarios=("partially_filled",), progress=False,
                            seed_learning=True)
    plain = cross_validate([spec], rooms, num_folds=2, seeds=[3],
                           scenarios=("partially_filled",), progress=False)
    assert seeded["seed_learning"] and not plain["seed_learning"]
    part = folds(rooms, 2, 0)[0]
    test = [rooms[i] for i in part]
    train = [room for i, room in enumerate(rooms) if i not in set(part)]
    known = seeded["categories"][0]
    direct = evaluate_fold(spec.with_settings(learning={"seed": 3}), train, test,
                           ["partially_filled"], None, known=known, seed=3)["rows"]
    first = [{k: v for k, v in r.items() if k not in ("fold", "seed")}
             for r in seeded["predictions"]["ilcrf_h"] if r["fold"] == 0]
    assert first == direct
    assert [r["predicted"] for r in plain["predictions"]["ilcrf_h"]] != \
        [r["predicted"] for r in seeded["predictions"]["ilcrf_h"]]
    sets = {room.id: None for room in rooms}
    for wrapped in (OracleHumans(spec, sets, True), Tuned(spec, ({"alpha_h": 1.0},)),
                    HumanTermsChosen(spec), Tuned(OracleHumans(spec, sets, False),
                                                  ({"alpha_h": 1.0},))):
        inner = with_learning_seed(wrapped, 5)
        while not isinstance(inner, ModelSpec):
            inner = inner.spec if isinstance(inner, OracleHumans) else inner.variant
        assert inner.learning.seed == 5 and type(with_learning_seed(wrapped, 5)) is type(
            wrapped)


def test_oracle_humans_are_given_in_learning_and_at_test(monkeypatch):
    synthetic = make_synthetic_rooms(4, seed=4)
    rooms = [room.scene for room in synthetic]
    sets = {room.scene.id: occupant_candidates(room) for room in synthetic}
    spec = load_model("ilcrf_h", num_sweeps=3, burn_in=1, grid_step=0.4, num_yaws=2,
                      human_grid_step=0.6, num_iterations=1)
    learned_with, arranged_with = [], []
    original_fit, original_arrange = fitted.fit_affordances, fitted.arrange

    def fit_spy(scenes, **kwargs):
        learned_with.append(({scene.id for scene in scenes}, kwargs["human_sets"]))
        return original_fit(scenes, **kwargs)

    def arrange_spy(scene, categories, model, **kwargs):
        arranged_with.append((scene.id, kwargs["humans"]))
        return original_arrange(scene, categories, model, **kwargs)

    monkeypatch.setattr(fitted, "fit_affordances", fit_spy)
    monkeypatch.setattr(fitted, "arrange", arrange_spy)
    oracles = [OracleHumans(spec, sets, in_learning) for in_learning in (False, True)]
    oracles.append(OracleHumans(spec, sets, True, at_test=False))
    assert [o.name for o in oracles] == ["ilcrf_h_oracle_test", "ilcrf_h_oracle_learning",
                                         "ilcrf_h_oracle_learning_only"]
    result = cross_validate([spec, *oracles], rooms, num_folds=2,
                            scenarios=("partially_filled",), progress=False)
    # per fold: the plain model and the test-only oracle learn from the lattice, the
    # learning oracles from exactly their training rooms' occupants
    assert [given is None for _, given in learned_with] == [True, True, False, False] * 2
    for k, (train, given) in enumerate(learned_with):
        if k % 4 >= 2:
            assert set(given) == train and all(given[i] is sets[i] for i in train)
    # per fold and test task: the plain model and the learning-only oracle infer the
    # test humans; the other two are given the test room's occupants
    plain = [humans for _, humans in arranged_with if humans is None]
    given = [(scene_id, humans) for scene_id, humans in arranged_with if humans is not None]
    assert plain and len(given) == len(plain)
    assert all(humans is sets[scene_id] for scene_id, humans in given)
    for name in ("ilcrf_h", *[o.name for o in oracles]):
        assert math.isfinite(result["table"]["partially_filled"][name]["location_m"])
    with pytest.raises(ValueError, match="'obj' has no humans"):
        OracleHumans(load_model("obj"), sets, False)
    with pytest.raises(ValueError, match="neither in learning nor at test"):
        OracleHumans(spec, sets, False, at_test=False)
    with pytest.raises(ValueError, match="no humans for scene 'elsewhere'"):
        oracles[0].room_humans(dataclasses.replace(rooms[0], id="elsewhere"))


def test_oracle_test_humans_and_labels(monkeypatch):
    """``test_humans``: learned with one mapping, arranged with the other; ``label``
    names the row."""
    synthetic = make_synthetic_rooms(4, seed=4)
    rooms = [room.scene for room in synthetic]
    occupants = {room.scene.id: occupant_candidates(room) for room in synthetic}
    spec = load_model("ilcrf_h", num_sweeps=3, burn_in=1, grid_step=0.4, num_yaws=2,
                      human_grid_step=0.6, num_iterations=1)
    places = {room.id: occupant_places(human_candidates(room, 0.6, 2), occupants[room.id],
                                       0.5) for room in rooms}
    learned_with, arranged_with = [], []
    original_fit, original_arrange = fitted.fit_affordances, fitted.arrange
    monkeypatch.setattr(fitted, "fit_affordances", lambda scenes, **kwargs: (
        learned_with.append(kwargs["human_sets"]), original_fit(scenes, **kwargs))[1])
    monkeypatch.setattr(fitted, "arrange", lambda scene, categories, model, **kwargs: (
        arranged_with.append((scene.id, kwargs["humans"])),
        original_arrange(scene, categories, model, **kwargs))[1])
    oracle = OracleHumans(spec, occupants, True, test_humans=places, label="learning_places")
    assert oracle.name == "ilcrf_h_oracle_learning_places"
    result = cross_validate([oracle], rooms, num_folds=2, scenarios=("empty",),
                            progress=False)
    assert len(learned_with) == 2 and all(
        all(given[i] is occupants[i] for i in given) for given in learned_with)
    assert arranged_with and all(humans is places[i] for i, humans in arranged_with)
    assert math.isfinite(result["table"]["empty"][oracle.name]["location_m"])
    with pytest.raises(ValueError, match="test_humans need at_test"):
        OracleHumans(spec, occupants, True, at_test=False, test_humans=places)
    with pytest.raises(ValueError, match="label must be"):
        OracleHumans(spec, occupants, True, label="Places Test")


def test_tuned_settings_are_chosen_inside_the_training_rooms(monkeypatch):
    rooms = make_synthetic(6, seed=4)
    from ilcrf_pyro.arrangement import evaluation

    calls = []
    original = evaluation.evaluate_fold

    def spy(variant, train, test, *args, **kwargs):
        output = original(variant, train, test, *args, **kwargs)
        if isinstance(variant, ModelSpec):
            calls.append(({r.id for r in train}, {r.id for r in test},
                          variant.arrangement.grid_step, output["rows"]))
        return output

    monkeypatch.setattr(evaluation, "evaluate_fold", spy)
    grid = [{"grid_step": 0.6}, {"grid_step": 0.3}]
    tuned = Tuned(load_model("chance"), grid, inner_folds=2)
    result = cross_validate([tuned], rooms, num_folds=3, scenarios=("partially_filled",),
                            progress=False)
    assert len(calls) == 3 * (2 * 2 + 1)  # per outer fold: 2 candidates x 2 inner, 1 final
    choices = result["selection"]["chance"]
    assert [c["fold"] for c in choices] == [0, 1, 2]
    for fold, choice in enumerate(choices):
        inner, (train, test, step, _) = calls[5 * fold:5 * fold + 4], calls[5 * fold + 4]
        assert not train & test
        for inner_train, inner_test, _, _ in inner:
            assert inner_train | inner_test == train and not inner_train & inner_test
        for k, candidate in enumerate(choice["validation"]):
            assert candidate["settings"] == grid[k]
            rows = [row for call in inner[2 * k:2 * k + 2] for row in call[3]]
            assert {call[2] for call in inner[2 * k:2 * k + 2]} == {grid[k]["grid_step"]}
            means = [fold_means(call[3], "partially_filled") for call in
                     inner[2 * k:2 * k + 2]]
            assert candidate["location_m"] == pytest.approx(np.mean([m[0] for m in means]))
            assert rows
        best = min(choice["validation"], key=lambda c: c["location_m"])
        assert choice["chosen"] == best["settings"] and step == best["settings"]["grid_step"]
    with pytest.raises(ValueError, match="unknown setting 'colour'"):
        Tuned(load_model("chance"), [{"colour": 1}])
    with pytest.raises(ValueError, match="inner_folds"):
        Tuned(load_model("chance"), grid, inner_folds=1)
    with pytest.raises(ValueError, match="non-empty"):
        Tuned(load_model("chance"), [])


def test_category_errors_pool_the_objects_of_each_type():
    row = {"categories": ["a", "b", "a"], "predicted": [[0, 4, 0], [2, 0, 0.5], [0, 1, 1]],
           "truth": [[0, 0, 1], [3, 0, 0.5], [0, 2, 1]]}
    errors = category_errors([row, row])
    assert errors["a"] == pytest.approx([2 * (2.0 + 1.0), 2 * (1.0 + 0.0), 4])  # nearest a
    assert errors["b"] == pytest.approx([2.0, 0.0, 2])


QUICK_HUMANS = {"num_sweeps": 6, "burn_in": 2, "grid_step": 0.3, "num_yaws": 4,
                "human_grid_step": 0.5, "num_iterations": 2}


def test_human_terms_are_chosen_per_class_inside_the_training_rooms(monkeypatch):
    """HumanTermsChosen: per class, the validation error with every human term on against
    all off, pooled over the inner folds; the terms where off wins are off in the refit."""
    from ilcrf_pyro.arrangement import evaluation

    rooms = make_synthetic(6, seed=4)
    arranged, finals = [], []
    rows_of, evaluate = evaluation.arranged_rows, evaluation.evaluate_fold

    def spy_rows(fitted_model, test, *args, **kwargs):
        rows = rows_of(fitted_model, test, *args, **kwargs)
        arranged.append((kwargs.get("human_weights"), rows))
        return rows

    def spy_fold(variant, train, test, *args, **kwargs):
        if isinstance(variant, ModelSpec):
            finals.append(variant.arrangement.human_weights)
        return evaluate(variant, train, test, *args, **kwargs)

    monkeypatch.setattr(evaluation, "arranged_rows", spy_rows)
    monkeypatch.setattr(evaluation, "evaluate_fold", spy_fold)
    chosen = HumanTermsChosen(load_model("ilcrf_h", **QUICK_HUMANS), inner_folds=2)
    result = cross_validate([chosen], rooms, num_folds=2, scenarios=SCENARIOS, progress=False)
    choices = result["selection"]["ilcrf_h"]
    assert [c["fold"] for c in choices] == [0, 1] and len(finals) == 2
    for fold, choice in enumerate(choices):
        calls = arranged[5 * fold:5 * fold + 5]  # 2 inner folds x (on, off), then the test
        assert [weights for weights, _ in calls[:4]] == [{}, {"*": 0.0}] * 2
        for column, weights in enumerate(({}, {"*": 0.0})):
            pooled = {}
            for given, rows in calls[:4]:
                if given == weights:
                    for cat, (loc, _, n) in category_errors(rows).items():
                        total = pooled.setdefault(cat, [0.0, 0])
                        total[0] += loc
                        total[1] += n
            for cat, (loc, n) in pooled.items():
                record = choice["validation"][cat]
                assert record["on" if column == 0 else "off"] == pytest.approx(loc / n)
                assert record["objects"] == n
        off = {c: 0.0 for c, r in choice["validation"].items() if r["off"] < r["on"]}
        assert choice["chosen"] == {"human_weights": off}
        assert dict(finals[fold]) == off
    with pytest.raises(ValueError, match="a model with humans"):
        HumanTermsChosen(load_model("crf"))
    with pytest.raises(ValueError, match="inner_folds"):
        HumanTermsChosen(load_model("ilcrf"), inner_folds=1)


def test_table3_choose_human_terms_records_the_choices(tmp_path):
    done, _ = run_script("arrangement.py", "--dataset", "synthetic", "--out", str(tmp_path),
                         "--quick", "--workers", "1", "--models", "crf,ilcrf_h", "--no-oracle",
                         "--choose-human-terms", "ilcrf_h", timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "table3.json").read_text())
    assert summary["settings"]["human_terms_chosen"] == {"models": ["ilcrf_h"],
                                                         "inner_folds": 3}
    assert set(summary["selection"]) == {"ilcrf_h"}
    for choice in summary["selection"]["ilcrf_h"]:
        off = {c: 0.0 for c, r in choice["validation"].items() if r["off"] < r["on"]}
        assert choice["chosen"] == {"human_weights": off}
    assert "on " in (tmp_path / "table3.md").read_text()
    for args, message in ((["--choose-human-terms", "ilcrf"], "not among the models run"),
                          (["--choose-human-terms", "ilcrf_h", "--tune", "alpha_h=1,2",
                            "--tune-models", "ilcrf_h"], "choose one")):
        done, _ = run_script("arrangement.py", "--dataset", "synthetic", "--out",
                             str(tmp_path / "bad"), "--quick", "--models", "ilcrf_h", *args)
        assert done.returncode == 2 and message in done.stderr


def test_table3_tune_chooses_on_validation_folds(tmp_path):
    """``--tune``: ILCRF's Theta step is chosen per outer fold inside its training rooms;
    the choices and every candidate's validation error are in the JSON and the markdown."""
    done, _ = run_script("arrangement.py", "--dataset", "synthetic", "--out", str(tmp_path),
                         "--quick", "--workers", "1", "--models", "chance,ilcrf", "--no-oracle",
                         "--tune", "theta_step=sampled,expected", "--tune-models", "ilcrf",
                         timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "table3.json").read_text())
    grid = [{"theta_step": "sampled"}, {"theta_step": "expected"}]
    assert summary["settings"]["tune"] == {"grid": grid, "models": ["ilcrf"], "inner_folds": 3}
    assert set(summary["selection"]) == {"ilcrf"}
    choices = summary["selection"]["ilcrf"]
    assert [c["fold"] for c in choices] == [0, 1]
    for choice in choices:
        assert [c["settings"] for c in choice["validation"]] == grid
        best = min(choice["validation"], key=lambda c: c["location_m"])
        assert choice["chosen"] == best["settings"]
    assert all(math.isfinite(summary[s]["ilcrf"]["location_m"]) for s in SCENARIOS)
    markdown = (tmp_path / "table3.md").read_text()
    assert "Settings chosen on validation folds" in markdown
    assert '{"theta_step": "expected"}:' in markdown


@pytest.mark.parametrize("tune, message", [
    (["--tune", "theta_step"], "--tune: expected KEY=V1,V2, got 'theta_step'"),
    (["--tune", "colour=1,2"], "unknown setting 'colour'"),
    (["--tune", "theta_step=sampled", "--tune-models", "crf"], "--tune-models: crf not among"),
    (["--set", "theta_step"], "--set: expected KEY=VALUE"),
    (["--set", "theta_step=mean"], "theta_step must be one of"),
])
def test_table3_bad_tune_is_one_line(tmp_path, tune, message):
    done, _ = run_script("arrangement.py", "--dataset", "synthetic", "--out", str(tmp_path),
                         "--quick", "--models", "chance,ilcrf", *tune)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and "Traceback" not in done.stderr


def test_table3_set_fixes_a_setting_in_every_variant(tmp_path):
    done, _ = run_script("arrangement.py", "--dataset", "synthetic", "--out", str(tmp_path),
                         "--quick", "--workers", "1", "--models", "ilcrf_h",
                         "--set", "theta_step=expected", "--set", "num_sweeps=4",
                         "--oracle-places", "0.5")
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "table3.json").read_text())
    assert summary["settings"]["theta_step"] == "expected"
    assert summary["settings"]["num_sweeps"] == 4
    oracles = {"ilcrf_h_oracle_test", "ilcrf_h_oracle_learning", "ilcrf_h_oracle_learning_only",
               "ilcrf_h_oracle_places_test", "ilcrf_h_oracle_places_learning",
               "ilcrf_h_oracle_learning_places"}
    assert set(summary["partially_filled"]) == {"ilcrf_h", *oracles}
    assert all(math.isfinite(summary[scenario][name]["location_m"])
               for scenario in ("partially_filled", "empty") for name in oracles)
    refused, _ = run_script("arrangement.py", "--dataset", "synthetic", "--out",
                            str(tmp_path / "refused"), "--quick", "--models", "ilcrf_h",
                            "--no-oracle", "--oracle-places", "0.5")
    assert refused.returncode == 2 and "--oracle-places needs" in refused.stderr
    assert "Traceback" not in refused.stderr
