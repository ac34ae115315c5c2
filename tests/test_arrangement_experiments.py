"""The arrangement evaluation (scenarios, metrics, folds) and its experiment scripts.

The scripts' ``--quick`` runs are checked for complete, finite output files, not for the
paper's targets (those are benchmarks: the full runs).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ilcrf_pyro.arrangement import SupportModel
from ilcrf_pyro.arrangement.evaluation import (
    SCENARIOS,
    cross_validate,
    folds,
    placement_errors,
    score,
    tasks,
)
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.spec import PAPER_VARIANTS, load_model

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
    assert set(summary["ratios"]) == set(SCENARIOS)
    markdown = (tmp_path / "table3.md").read_text()
    assert "| ilcrf |" in markdown and "1.33 / 0.09" in markdown  # ours, then the paper's
    assert (tmp_path / "table3.png").read_bytes()[:4] == b"\x89PNG"
    predictions = json.loads((tmp_path / "predictions.json").read_text())
    assert set(predictions) == set(PAPER_VARIANTS)
    for row in predictions["ilcrf"]:
        assert len(row["predicted"]) == len(row["truth"]) == len(row["categories"])
        assert row["scenario"] in SCENARIOS and row["fold"] in (0, 1)
    test_rooms = {r for part in summary["folds"] for r in part}
    assert {row["room"] for row in predictions["ilcrf"]} <= test_rooms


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
