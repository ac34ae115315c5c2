"""experiments/product_parts.py: the tasks where a model is worse or better than both parts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "product_parts.py"


def _run(folder: Path, errors: dict[str, list[float]], seeds=(0,)) -> Path:
    """A fake run: per model, one partially filled task per error (two rooms, task k of
    category cat_k) and one empty task (error 1.0 everywhere), under each seed."""
    folder.mkdir()
    predictions = {}
    for model, values in errors.items():
        rows = []
        for seed in seeds:
            rows += [{"fold": 0, "seed": seed, "room": f"synthetic_{room}_00{k}",
                      "scenario": "partially_filled", "categories": [f"cat_{k}"] * 2,
                      "location_m": value + 0.1 * seed, "height_m": 0.1}
                     for k, value in enumerate(values)
                     for room in [("office", "kitchen")[k % 2]]]
            rows.append({"fold": 1, "seed": seed, "room": "synthetic_office_009",
                         "scenario": "empty", "categories": ["cat_0", "cat_1"],
                         "location_m": 1.0, "height_m": 0.1})
        predictions[model] = rows
    (folder / "table3.json").write_text(json.dumps({"settings": {"seed": 0}}))
    (folder / "predictions.json").write_text(json.dumps(predictions))
    return folder


def _parts(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)],
                          capture_output=True, text=True, timeout=120, check=False)


def test_groups_the_tasks_by_both_parts(tmp_path):
    # Task 0: ILCRF 2 m worse than both; task 1: 0.8 m better than both; task 2: between;
    # task 3: worse than both but by less than the margin.
    run = _run(tmp_path / "run", {"crf": [0.5, 1.5, 0.5, 0.5], "ilcrf_h": [0.4, 1.2, 1.5, 0.5],
                                  "ilcrf": [2.5, 0.4, 1.0, 0.9]}, seeds=(0, 1))
    done = _parts(run, "--out", tmp_path / "parts.json")
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "parts.json").read_text())
    assert result["model"] == "ilcrf" and result["parts"] == ["crf", "ilcrf_h"]
    partial = result["scenarios"]["partially_filled"]
    assert (partial["tasks"], partial["worse"], partial["better"]) == (4, 1, 1)
    # the seeds average within a task: the shift of seed 1 cancels in the differences
    assert partial["excess"] == pytest.approx(2.0 - 1.1 + 0.5 + 0.4)
    assert partial["excess_worse"] == pytest.approx(2.0)
    assert partial["excess_better"] == pytest.approx(-1.1)
    assert partial["worse_rooms"] == {"office": 1} and partial["better_rooms"] == {"kitchen": 1}
    assert partial["worse_categories"] == {"cat_0": 1}
    empty = result["scenarios"]["empty"]
    assert (empty["tasks"], empty["worse"], empty["better"], empty["excess"]) == (1, 0, 0, 0.0)
    assert "worse than both by > 0.5 m:   1 (summed excess over crf +2.00 m of +1.80 m)" in \
        done.stdout
    wide = _parts(run, "--margin", "0.35", "--out", tmp_path / "wide.json")
    assert wide.returncode == 0
    assert json.loads((tmp_path / "wide.json").read_text())["scenarios"][
        "partially_filled"]["worse"] == 2


def test_a_task_averages_the_seeds_all_three_variants_have(tmp_path):
    """A seed that one part lacks is left out of the task for all three (the seeds both
    sides have, as paired_comparison pairs them)."""
    run = _run(tmp_path / "run", {"crf": [0.5], "ilcrf_h": [0.5], "ilcrf": [2.0]},
               seeds=(0, 1))
    predictions = json.loads((run / "predictions.json").read_text())
    predictions["crf"] = [row for row in predictions["crf"] if row["seed"] == 0]
    predictions["ilcrf"] = [{**row, "location_m": 9.0} if row["seed"] == 1 else row
                            for row in predictions["ilcrf"]]
    (run / "predictions.json").write_text(json.dumps(predictions))
    done = _parts(run, "--out", tmp_path / "parts.json")
    assert done.returncode == 0, done.stderr
    partial = json.loads((tmp_path / "parts.json").read_text())["scenarios"]["partially_filled"]
    assert partial["excess"] == pytest.approx(1.5)  # seed 0 alone: 2.0 - 0.5


def test_refuses_runs_without_the_variants_and_bad_options(tmp_path):
    run = _run(tmp_path / "run", {"crf": [0.5], "ilcrf": [0.6]})
    done = _parts(run)
    assert done.returncode == 2 and "no predictions of ilcrf_h (it has crf, ilcrf)" in \
        done.stderr
    done = _parts(run, "--parts", "crf")
    assert done.returncode == 2 and "--parts: give two variants, got 'crf'" in done.stderr
    done = _parts(run, "--parts", "crf,crf", "--margin", "-1")
    assert done.returncode == 2 and "--margin must be a number >= 0" in done.stderr
    done = _parts(tmp_path / "missing")
    assert done.returncode == 2 and "not an arrangement.py output folder" in done.stderr
    assert not list(tmp_path.glob("*.json"))
