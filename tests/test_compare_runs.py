"""experiments/compare_runs.py: two runs' rows paired task by task, and its errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "compare_runs.py"
SETTINGS = {"dataset": "synthetic", "rooms": "main", "types": "paper", "num_rooms": 4,
            "folds": 2, "seed": 0}


def _run(folder: Path, shift: float, seed: int = 0, models=("crf", "ilcrf")) -> Path:
    """A fake run: 6 partially filled and 2 empty tasks per model, errors + shift."""
    folder.mkdir()
    rows = []
    for k in range(8):
        rows.append({"fold": k % 2, "seed": seed, "room": f"room_{k % 4}",
                     "scenario": "partially_filled" if k < 6 else "empty",
                     "categories": [f"cat_{k}"], "location_m": 1.0 + 0.1 * k + shift,
                     "height_m": 0.2})
    (folder / "table3.json").write_text(json.dumps({"settings": {**SETTINGS, "seed": seed}}))
    (folder / "predictions.json").write_text(json.dumps({m: rows for m in models}))
    return folder


def _compare(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)],
                          capture_output=True, text=True, timeout=120, check=False)


def test_pairs_the_shared_tasks(tmp_path):
    a, b = _run(tmp_path / "a", 0.0), _run(tmp_path / "b", 0.25, models=("ilcrf",))
    done = _compare(a, b, "--out", tmp_path / "c.json")
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "c.json").read_text())
    assert list(result["models"]) == ["ilcrf"]  # the variant both runs have
    partial, empty = (result["models"]["ilcrf"][s] for s in ("partially_filled", "empty"))
    assert (partial["n"], empty["n"]) == (6, 2)
    assert partial["mean_diff_location"] == pytest.approx(0.25)
    assert partial["a_better_location"] == 1.0 and partial["mean_diff_height"] == 0.0
    assert partial["p_location"] < 0.05 and partial["p_height"] == 1.0
    assert "ilcrf        partially_filled tasks    6  B - A location +0.250 m" in done.stdout


def test_pairs_one_runs_variant_with_anothers(tmp_path):
    """``--models crf:ilcrf``: A's crf against B's ilcrf on their shared tasks."""
    a = _run(tmp_path / "a", 0.0, models=("crf",))
    b = _run(tmp_path / "b", -0.1, models=("ilcrf",))
    done = _compare(a, b, "--models", "crf:ilcrf", "--out", tmp_path / "c.json")
    assert done.returncode == 0, done.stderr
    row = json.loads((tmp_path / "c.json").read_text())["models"]["crf:ilcrf"]["empty"]
    assert row["n"] == 2 and row["mean_diff_location"] == pytest.approx(-0.1)
    assert "crf:ilcrf    partially_filled tasks    6  B - A location -0.100 m" in done.stdout
    done = _compare(a, b, "--models", "ilcrf:crf")
    assert done.returncode == 2 and "model 'ilcrf:crf' is not in both runs" in done.stderr


def test_refuses_runs_on_other_tasks_and_unknown_models(tmp_path):
    a, b = _run(tmp_path / "a", 0.0), _run(tmp_path / "b", 0.1, seed=3)
    done = _compare(a, b)
    assert done.returncode == 2 and "not on the same tasks: they differ in ['seed']" in \
        done.stderr
    c = _run(tmp_path / "c", 0.1)
    done = _compare(a, c, "--models", "flcrf")
    assert done.returncode == 2 and "model 'flcrf' is not in both runs" in done.stderr
    done = _compare(a, tmp_path / "missing")
    assert done.returncode == 2 and "not an arrangement.py output folder" in done.stderr
