"""experiments/learn_affordances.py --quick runs on both datasets and writes complete files."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from ilcrf_pyro.affordances import FIELDS
from ilcrf_pyro.learning import LearnedAffordances

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "learn_affordances.py"


@pytest.mark.parametrize("dataset", ["synthetic", "thor"])
def test_quick_run_writes_complete_finite_results(dataset, tmp_path):
    out = tmp_path / dataset
    done = subprocess.run([sys.executable, str(SCRIPT), "--dataset", dataset, "--out", str(out),
                           "--quick", "--seed", "1"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "affordances.json").read_text())
    assert summary["dataset"] == dataset and summary["quick"] and summary["seed"] == 1
    assert summary["classes"]
    for name, row in summary["classes"].items():
        for key in (*FIELDS, "median_distance", "num_objects", "sitting_fraction"):
            assert math.isfinite(row[key]), (name, key)
        assert row["median_distance"] == pytest.approx(math.exp(row["mu_d"]))
        assert row["num_objects"] >= 1
    assert all(math.isfinite(x) for x in summary["log_joint_trace"])
    assert set(summary["checks"]) <= {"tv_farther_than_laptop",
                                      "laptop_in_front_of_sitting_person",
                                      "cushion_at_seat_or_bed_height"}
    for check in summary["checks"].values():
        assert isinstance(check["passed"], bool)
        assert all(math.isfinite(v) for k, v in check.items() if k != "passed")
    learned = LearnedAffordances.load(out / "affordances.pt")
    assert learned.classes == list(summary["classes"])
    assert learned.log_joint_trace == summary["log_joint_trace"]
    report = (out / "report.md").read_text()
    assert "Plausibility checks" in report and all(name in report for name in learned.classes)
    assert sorted(p.name for p in out.iterdir()) == ["affordances.json", "affordances.pt",
                                                      "report.md"]


def test_refuses_shared_output(tmp_path):
    shared = SCRIPT.parents[1] / "shared" / "learned"
    done = subprocess.run([sys.executable, str(SCRIPT), "--dataset", "synthetic", "--out",
                           str(shared), "--quick"], capture_output=True, text=True, timeout=60)
    assert done.returncode != 0 and "shared" in done.stderr
    assert not shared.exists()
