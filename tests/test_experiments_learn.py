"""experiments/learn_affordances.py --quick runs on both datasets and writes complete files."""

from __future__ import annotations

import importlib.util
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
    assert list(summary["runs"]) == ["location", "features", "location-expected",
                                     "location@0.8", "location@0.8+facing", "location~0.3_40",
                                     "location@learned"]
    report = (out / "report.md").read_text()
    for label, run in summary["runs"].items():
        rest, _, anneal = label.partition("~")
        anneal = [float(anneal.split("_")[0]), int(anneal.split("_")[1])] if anneal else None
        body, _, seat_yaws = rest.partition("+")
        head, _, share = body.partition("@")
        density, step = head.partition("-")[0], head.partition("-")[2] or "sampled"
        learn_share = share == "learned"
        share = float(share) if share and not learn_share else None
        seat_yaws = seat_yaws or "any"
        assert run["learn_sitting_share"] == learn_share
        if learn_share:  # the share learning ended with
            share = run["sitting_share_trace"][-1]
            assert len(run["sitting_share_trace"]) == len(run["log_joint_trace"])
        assert (run["density"], run["theta_step"], run["sitting_share"],
                run["seat_yaws"], run["anneal"]) == (density, step, share, seat_yaws, anneal)
        assert run["classes"]
        for name, row in run["classes"].items():
            for key in (*FIELDS, "median_distance", "num_objects", "sitting_fraction"):
                assert math.isfinite(row[key]), (name, key)
            assert row["median_distance"] == pytest.approx(math.exp(row["mu_d"]))
            assert row["num_objects"] >= 1
        assert all(math.isfinite(x) for x in run["log_joint_trace"])
        assert set(run["checks"]) <= {"laptop_close_and_sat_at", "tv_farther_and_facing",
                                      "cushions_sat_on", "no_collapsed_spread"}
        assert "no_collapsed_spread" in run["checks"]
        for check in run["checks"].values():
            assert isinstance(check["passed"], bool)
            assert all(math.isfinite(v) for k, v in check.items() if k != "passed")
        learned = LearnedAffordances.load(out / f"affordances_{label}.pt")
        assert learned.density == density and learned.settings["theta_step"] == step
        assert learned.sitting_share == share and learned.seat_yaws == seat_yaws
        assert ([learned.settings["anneal_start"], learned.settings["anneal_iterations"]]
                == (anneal or [1.0, 0]))
        assert learned.settings["anneal_form"] == "spreads"
        assert learned.classes == list(run["classes"])
        assert learned.log_joint_trace == run["log_joint_trace"]
        base = "uniform B_h" if share is None else "B_h 80% sitting"
        if learn_share:
            base = f"B_h's sitting share learned from uniform ({share:.0%} last)"
        base += ", sitters facing the seats' fronts" if seat_yaws == "facing" else ""
        base += ", spreads annealed from 0.3 over 40 iterations" if anneal else ""
        assert f"## {label}: psi_ho over the {density}, {step} Theta step, {base}" in report
        assert all(c in report for c in learned.classes)
    assert "## Checks" in report
    assert ("| check | location | features | location-expected | location@0.8 | "
            "location@0.8+facing | location~0.3_40 | location@learned |") in report
    assert sorted(p.name for p in out.iterdir()) == [
        "affordances.json", "affordances_features.pt", "affordances_location-expected.pt",
        "affordances_location.pt", "affordances_location@0.8+facing.pt",
        "affordances_location@0.8.pt", "affordances_location@learned.pt",
        "affordances_location~0.3_40.pt", "report.md"]


def test_one_run_and_bad_names(tmp_path):
    done = subprocess.run([sys.executable, str(SCRIPT), "--dataset", "synthetic", "--out",
                           str(tmp_path), "--quick", "--runs", "features-expected"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "affordances.json").read_text())
    assert list(summary["runs"]) == ["features-expected"]
    spec = importlib.util.spec_from_file_location("learn_affordances_script", SCRIPT)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.parse_runs("location@0.8+facing,features-expected,location+front,"
                             "location-expected@0.5~0.2_7,location@learned+facing") == (
        ("location", "sampled", 0.8, "facing", None, False),
        ("features", "expected", None, "any", None, False),
        ("location", "sampled", None, "front", None, False),
        ("location", "expected", 0.5, "any", (0.2, 7), False),
        ("location", "sampled", None, "facing", None, True))
    assert script.run_name(script.parse_runs("location@learned~0.3_40")[0]) == \
        "location@learned~0.3_40"
    for bad_runs in ("volume", "location-mean", ",", "location@1", "location@half",
                     "location@learned@0.5",
                     "location+sideways", "location+any", "location+", "location~0.3",
                     "location~0_5", "location~0.3_0", "location~0.3_5_1", "location~a_b"):
        with pytest.raises(ValueError, match="--runs"):
            script.parse_runs(bad_runs)
    bad = subprocess.run([sys.executable, str(SCRIPT), "--dataset", "synthetic", "--out",
                          str(tmp_path / "x"), "--quick", "--runs", "location+sideways"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--runs" in bad.stderr, bad.stderr
    assert "Traceback" not in bad.stderr and not (tmp_path / "x").exists()


def test_refuses_shared_output(tmp_path):
    shared = SCRIPT.parents[1] / "shared" / "learned"
    done = subprocess.run([sys.executable, str(SCRIPT), "--dataset", "synthetic", "--out",
                           str(shared), "--quick"], capture_output=True, text=True, timeout=60)
    assert done.returncode != 0 and "shared" in done.stderr
    assert not shared.exists()
