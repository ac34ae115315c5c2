"""experiments/bench_gibbs.py: the quick run's JSON, and the Pyro-trace z-conditional check.

Speed targets are reported by the benchmark, never asserted here (the machine is shared).
Also checks that the kernels' samplers the benchmark times draw from the right
distribution on inputs large enough to take the fast paths.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats

from ilcrf_pyro.inference import chain, sampling, tables

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "bench_gibbs.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_gibbs", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_gibbs"] = module
    spec.loader.exec_module(module)
    return module


def test_quick_run_writes_complete_finite_json(tmp_path, bench):
    out = tmp_path / "bench.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--threads", "1", "--out",
                           str(out)], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(out.read_text())
    for key in ("cpu_count", "torch", "torch_threads", "pyro", "device"):
        assert key in report["machine"]
    results = report["results"]
    assert [(r["N"], r["C"]) for r in results] == bench.QUICK_GRID
    for row in results:
        for key in (*bench.RESULT_KEYS, "sweeps_per_s_no_diag", "z_update_s", "log_joint_s",
                    "pyro_kernel_max_abs_diff"):
            assert math.isfinite(row[key]), (key, row)
        for key in bench.RESULT_KEYS[2:]:
            assert row[key] > 0, (key, row)
        assert row["floor_ratio"] == pytest.approx(row["h_update_s"] / row["floor_s"])
        assert row["pyro_kernel_max_abs_diff"] < 1e-4
    for name in ("vs_N_at_C", "vs_C_at_N", "joint"):
        assert report["slopes"][name]
    assert "sweeps/s" in done.stdout


def test_cuda_option_skips_cleanly_without_gpu(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    out = tmp_path / "cuda.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--device", "cuda", "--out", str(out)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0
    assert "no CUDA device" in done.stdout
    assert not out.exists()


@pytest.mark.parametrize("warmup", [0, 4])
def test_pyro_trace_conditional_equals_the_kernels(bench, warmup):
    """Object 0's z weights from one Pyro trace per option equal update_z's own weights.

    warmup 0: every object is alone (its own human is the first auxiliary); after a
    few sweeps objects share humans.
    """
    for seed in range(3):
        state, generator = bench.make_state(8, 40, seed=seed, warmup_sweeps=warmup)
        kernel, aux = bench.kernel_z_conditional(state, generator)
        pyro_w = bench.pyro_z_conditional(state, 0, aux)
        alone = int(state.human_counts[state.z[0]]) == 1
        assert alone or warmup
        assert kernel.shape == (state.num_humans - alone + state.problem.num_aux,)
        np.testing.assert_allclose(np.exp(pyro_w), np.exp(kernel), atol=1e-5)


def test_pyro_trace_conditional_with_shared_humans(bench):
    """All objects at one human: the options are that human and the m auxiliaries."""
    problem, position, yaw, theta, omega = bench.make_problem(6, 30, seed=5)
    generator = torch.Generator().manual_seed(5)
    state = chain.init_state(problem, position, yaw, theta, omega, generator,
                             z=torch.zeros(6, dtype=torch.long))
    kernel, aux = bench.kernel_z_conditional(state, generator)
    assert kernel.shape == (1 + problem.num_aux,)
    np.testing.assert_allclose(np.exp(bench.pyro_z_conditional(state, 0, aux)),
                               np.exp(kernel), atol=1e-5)


@pytest.mark.parametrize(("rows", "width"), [(64, 2050), (2, 40_000), (8, 300)])
def test_sample_rows_draws_softmax(rows, width):
    """Chi-square of many draws against softmax(logits), in probability bins.

    (64, 2050) and (2, 40000) take the rejection path (ragged last block, peaked and
    flat parts, -inf entries never drawn), (8, 300) the plain inverse CDF.
    """
    generator = torch.Generator().manual_seed(0)
    base = torch.randn(width, generator=generator, dtype=torch.float64) * 3
    base[-1] = base.max() + 1.0  # heavy column in the ragged tail block
    base[:7] = -math.inf
    logits = base.to(torch.float32).expand(rows, width).contiguous()
    probability = torch.softmax(logits[0].double(), 0).numpy()
    draws = torch.cat([sampling.sample_rows(logits, generator)
                       for _ in range(max(1, 20_000 // rows))]).numpy()
    assert draws.min() >= 7 and draws.max() < width
    order = np.argsort(probability)
    bins = np.zeros(width, dtype=np.int64)
    # 20 bins of (about) equal probability, so that every expected count is large
    bins[order] = np.minimum((np.cumsum(probability[order]) * 20).astype(np.int64), 19)
    observed = np.bincount(bins[draws], minlength=20)
    expected = np.bincount(bins, weights=probability, minlength=20) * draws.shape[0]
    keep = expected > 0
    assert stats.chisquare(observed[keep], expected[keep] * observed.sum()
                           / expected[keep].sum()).pvalue > 1e-4
    assert torch.equal(logits, base.to(torch.float32).expand(rows, width))


def test_sample_rows_degenerate_rows_take_the_last_column():
    generator = torch.Generator().manual_seed(1)
    logits = torch.full((3, 70_000), -math.inf)
    logits[1, 123] = 0.0
    assert sampling.sample_rows(logits, generator).tolist() == [69_999, 123, 69_999]


@pytest.mark.parametrize("storage", ["table", "type_tables", "none"])
def test_sample_summed_rows_draws_softmax_of_the_sums(bench, monkeypatch, storage):
    """The chunked h-update sampler (no (K, C) sums in memory) draws each row from
    softmax(_human_row_sums), with every table storage; chunks of 128 columns and a
    ragged last block (C = 1000)."""
    if storage == "table":
        monkeypatch.setattr(tables, "TABLE_BUDGET_BYTES", 150_000)  # (N, C), not (S, N, C)
    elif storage == "none":
        monkeypatch.setattr(tables, "TABLE_BUDGET_BYTES", 0)
    state, generator = bench.make_state(12, 1000, seed=3, warmup_sweeps=2)
    expected_storage = {"table": (True, False), "type_tables": (False, True),
                        "none": (False, False)}[storage]
    assert (state.log_psi is not None, state.type_tables is not None) == expected_storage
    occupied = torch.nonzero(state.human_counts > 0).squeeze(1)
    compact = torch.full_like(state.human_counts, -1)
    compact[occupied] = torch.arange(occupied.shape[0])
    human, k = compact[state.z], occupied.shape[0]
    summed = tables.human_row_sums(state, human, k)
    np.testing.assert_allclose(tables.human_sums_at(state, human, torch.arange(1000).expand(
        k, 1000)).numpy(), summed.numpy(), rtol=1e-5, atol=1e-4)
    draws = torch.stack([tables.sample_summed_rows(state, human, k, generator, chunk=128)
                         for _ in range(2000 if storage != "none" else 1000)])  # (D, K)
    probability = torch.softmax(summed.double(), 1).numpy()
    for row in range(k):
        p = probability[row]
        order = np.argsort(p)
        bins = np.zeros(p.shape[0], dtype=np.int64)
        bins[order] = np.minimum((np.cumsum(p[order]) * 10).astype(np.int64), 9)
        observed = np.bincount(bins[draws[:, row].numpy()], minlength=10)
        expected = np.bincount(bins, weights=p, minlength=10) * draws.shape[0]
        keep = expected > 5
        assert stats.chisquare(observed[keep], expected[keep] * observed[keep].sum()
                               / expected[keep].sum()).pvalue > 1e-4, row


@pytest.mark.parametrize(("omega_mode", "normalised"),
                         [("types", False), ("fixed", False), ("fixed", True)])
def test_chain_without_tables_equals_the_chain_with_them(bench, monkeypatch, omega_mode,
                                                         normalised):
    """Beyond TABLE_BUDGET_BYTES the state keeps no table and recomputes rows: same seed,
    same chain (z, h, omega, log joint) as with the stored tables, with a normaliser of
    psi (``GibbsProblem.log_normaliser``) too."""
    from dataclasses import replace

    def run():
        problem, position, yaw, theta, omega = bench.make_problem(20, 5000, seed=1)
        log_z = (torch.rand(20, 5000, generator=torch.Generator().manual_seed(4),
                            dtype=position.dtype) * 3.0 if normalised else None)
        problem = replace(problem, omega_mode=omega_mode, log_normaliser=log_z)
        generator = torch.Generator().manual_seed(1)
        state = chain.init_state(problem, position, yaw, theta, omega, generator)
        out = []
        for _ in range(4):
            state, info = chain.sweep(state, generator)
            out.append((state.z, state.h, state.omega, info.log_joint))
        return state, out

    stored, expected = run()
    monkeypatch.setattr(tables, "TABLE_BUDGET_BYTES", 0)
    tableless, got = run()
    assert stored.log_psi is not None or stored.type_tables is not None
    assert tableless.log_psi is None and tableless.type_tables is None
    for (z, h, omega, log_joint), (z2, h2, omega2, log_joint2) in zip(expected, got,
                                                                      strict=True):
        assert torch.equal(z, z2) and torch.equal(h, h2) and torch.equal(omega, omega2)
        assert log_joint == pytest.approx(log_joint2, rel=1e-6)
    np.testing.assert_allclose(tables.object_table(tableless).numpy(),
                               tables.object_table(stored).numpy(), rtol=1e-5, atol=1e-5)
