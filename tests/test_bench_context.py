"""experiments/bench_context.py: the quick run's JSON (speed is reported, not asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "bench_context.py"


def test_quick_run_times_both_forms_on_the_same_scenes(tmp_path):
    out = tmp_path / "context.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(out.read_text())
    assert report["quick"] and report["machine"]["device"] == "cpu"
    assert [row["N"] for row in report["results"]] == [10, 30]
    for row in report["results"]:
        for key in ("pairwise_s", "nearest_s", "nearest_over_pairwise", "partners_per_object"):
            assert math.isfinite(row[key]) and row[key] > 0, (key, row)
        assert math.isclose(row["nearest_over_pairwise"], row["nearest_s"] / row["pairwise_s"])
        assert {form: len(times) for form, times in row["repeats"].items()} == \
            {"nearest": 3, "pairwise": 3}
    assert "nearest / pairwise" in done.stdout
