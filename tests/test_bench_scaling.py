"""experiments/bench_scaling.py: the quick run's JSON and the CUDA skip.

Speed targets are reported by the benchmark, never asserted here (the machine is shared).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "bench_scaling.py"


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def test_quick_run_writes_complete_finite_json(tmp_path):
    out = tmp_path / "scaling.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--threads", "1", "--out",
                           str(out)], capture_output=True, text=True, timeout=150, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(out.read_text())
    for key in ("cpu_model", "cpu_count", "torch", "torch_threads", "device"):
        assert key in report["machine"]
    assert report["machine"]["device"] == "cpu"
    for axis, variable in (("vs_N", "N"), ("vs_C", "C")):
        rows = report["sweeps"][axis]
        assert len(rows) >= 2
        assert len({row[variable] for row in rows}) == len(rows)
        for row in rows:
            for key in ("sweep_s", "sweep_no_diag_s", "z_update_s", "h_update_s",
                        "omega_update_s", "peak_mem_mb", "baseline_mem_mb"):
                assert _positive(row[key]), (key, row)
        slope = report["slopes"][axis]
        assert math.isfinite(slope["slope"]) and slope["target"] == [0.9, 1.1]
        assert slope["pass"] == (0.9 <= slope["slope"] <= 1.1)
    memory = report["memory"]
    assert _positive(memory["peak_rss_gb"]) and _positive(memory["sweep_s"])
    assert memory["pass"] == (memory["peak_rss_gb"] < memory["target_gb"])
    dist = report["distributed"]
    for key in ("workers_1_s", "workers_2_warm_s", "cluster_start_s", "speedup_warm"):
        assert _positive(dist[key]), (key, dist)
    assert dist["same_results"] is True
    assert "slope vs_N" in done.stdout and "peak RSS" in done.stdout


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is present")
def test_cuda_option_skips_cleanly_without_gpu(tmp_path):
    out = tmp_path / "cuda.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--device", "cuda", "--out", str(out)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "no CUDA device" in done.stdout
    report = json.loads(out.read_text())
    assert report["skipped"] == "no CUDA device"
    assert "torch" in report["machine"]
