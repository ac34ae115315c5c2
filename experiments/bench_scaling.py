"""Scaling report of the Gibbs sweep and of the distributed arrangement experiment (issue 7).

Usage::

    python experiments/bench_scaling.py --out FILE.json [--quick] [--device cuda]
        [--threads T] [--no-distributed]
    python experiments/bench_scaling.py --markdown FILE.json   # the README's tables

Three measurements, all in one run, written atomically to one JSON file:

* **cost per sweep** against N objects at a fixed C (:data:`FULL_N_AXIS`) and against
  C candidates at a fixed N (:data:`FULL_C_AXIS`): one :func:`~ilcrf_pyro.inference.sweep`
  (z + h + omega and the log-joint diagnostic, the ``sweep`` users call) on
  :func:`bench_gibbs.make_problem`'s random scenes, median seconds
  (:func:`bench_gibbs.time_sweeps`), each configuration in a fresh subprocess; with
  the single updates' medians (``z_update_s``, ``h_update_s``, ``omega_update_s``) and
  the table storage the state chose
  (:data:`~ilcrf_pyro.inference.tables.TABLE_BUDGET_BYTES`). The
  least-squares log-log slope of the sweep time against N and against C, each with its
  target band :data:`SLOPE_TARGET` and a pass flag.
* **peak memory** of the (N = 500, C = 1e6) subprocess (``--quick``: its largest point),
  its peak RSS (``ru_maxrss``; with CUDA also ``torch.cuda.max_memory_allocated``)
  against :data:`MEMORY_TARGET_GB`, and its sweep time.
* **distributed speed-up** of the ``--quick`` arrangement experiment
  (``experiments/arrangement.py``: its QUICK settings, the quick AI2-THOR rooms, the
  paper's nine variants, 2 folds): wall time of :func:`cross_validate` with
  ``workers=1`` (in this process) and ``workers=2`` (a Dask ``LocalCluster`` started
  and closed by the call, ``cold``), and with a cluster of 2 workers started beforehand
  and its workers' imports of the package done beforehand (``warm``; that time is
  reported apart, ``cluster_start_s``), against :data:`SPEEDUP_TARGET`. Both sides are
  timed in steady state: the first pass (in-process, and on the warm cluster) pays each
  process's one-time costs and is reported apart (``workers_1_first_s``,
  ``workers_2_first_pass_s``); the second is the one compared. The
  predictions must be equal in the three runs (``same_results``). ``--quick``: one
  variant (obj) on the same rooms, 1 worker and the warm cluster only, a check of the
  plumbing, not of the target.

``--device cuda`` without a CUDA device prints a skip message and writes
``{"skipped": "no CUDA device", "machine": {...}}`` (exit status 0).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_gibbs  # noqa: E402  (the problems, timers and machine info are shared)

#: (fixed C, N values) and (fixed N, C values) of the full and quick grids.
FULL_N_AXIS = (100_000, (10, 30, 100, 300, 500))
FULL_C_AXIS = (30, (1_000, 10_000, 100_000, 1_000_000))
QUICK_N_AXIS = (10_000, (10, 100))
QUICK_C_AXIS = (10, (1_000, 10_000))
#: The configuration whose peak memory is reported (quick: a point of its grid).
FULL_MEMORY_POINT, QUICK_MEMORY_POINT = (500, 1_000_000), (100, 10_000)
SLOPE_TARGET = (0.9, 1.1)
MEMORY_TARGET_GB = 4.0
SPEEDUP_TARGET = 1.6
QUICK_VARIANTS = ("obj",)


# ------------------------------------------------------------------------------ one config
def measure_sweep(num_objects: int, num_candidates: int, *, device: str = "cpu",
                  seed: int = 0, budget_s: float = 1.0, updates: bool = True) -> dict:
    """Sweep time, single updates and peak memory of one configuration, in this process.

    ``updates=True``: three warm-up sweeps, at least five timed ones (about ``budget_s``)
    and the single updates' medians. ``updates=False`` (the memory point, whose sweeps
    take seconds): one warm-up sweep, at least three timed ones, no single updates.
    """
    from ilcrf_pyro import inference

    baseline = bench_gibbs.peak_memory(device)["peak_mem_mb"]
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    start = time.perf_counter()
    state, generator = bench_gibbs.make_state(num_objects, num_candidates, seed, device,
                                              warmup_sweeps=3 if updates else 1)
    setup_s = time.perf_counter() - start
    setup_peak = bench_gibbs.peak_memory(device)["peak_mem_mb"]  # problem + warm-up sweeps
    num_humans = state.num_humans  # before the timed sweeps, whose number the machine sets
    state, sweep_times, no_diag_times = bench_gibbs.time_sweeps(
        state, generator, device, budget_s=budget_s, min_repeats=5 if updates else 3)
    result = {"N": num_objects, "C": num_candidates,
              "sweep_s": statistics.median(sweep_times), "sweep_min_s": min(sweep_times),
              "sweep_no_diag_s": statistics.median(no_diag_times),
              "sweep_times_s": sweep_times, "sweep_no_diag_times_s": no_diag_times,
              "setup_s": setup_s, "setup_peak_mem_mb": setup_peak,
              "num_humans": num_humans, "storage": _storage(state),
              "baseline_mem_mb": baseline, **bench_gibbs.peak_memory(device)}
    if updates:
        for name in ("z", "h", "omega"):
            result[f"{name}_update_s"] = bench_gibbs.timed(
                lambda name=name: inference.UPDATES[name](state, generator), device,
                budget_s=budget_s / 3)
    result["torch_threads"] = torch.get_num_threads()
    return result


def _storage(state) -> str:
    """Which table the state keeps (:func:`ilcrf_pyro.inference.tables.build_tables`)."""
    if state.type_tables is not None:
        return "type_tables (S, N, C)"
    return "table (N, C)" if state.log_psi is not None else "none (rows recomputed)"


# ------------------------------------------------------------------------------ slopes
def axis_slope(rows: list[dict], variable: str) -> dict:
    """The log-log slope of the median sweep time ``sweep_s`` against ``variable`` ("N" or
    "C") over ``rows``, with the target band and its pass flag; also the slopes of the
    fastest repeat (``slope_min``, less sensitive to other load on the machine) and of
    the h-update alone (``slope_h_update``, the part of the sweep that reads the C
    candidates), and the fit ``t = a + b x^p`` (``fixed_s`` = a, ``exponent_above_fixed``
    = p; :func:`fixed_plus_power`)."""
    x = [r[variable] for r in rows]
    slope = bench_gibbs.log_log_slope(x, [r["sweep_s"] for r in rows])
    low, high = SLOPE_TARGET
    fixed_s, exponent = fixed_plus_power([float(v) for v in x], [r["sweep_s"] for r in rows])
    return {"slope": slope, "target": [low, high], "pass": bool(low <= slope <= high),
            "slope_min": bench_gibbs.log_log_slope(x, [r["sweep_min_s"] for r in rows]),
            "slope_h_update": bench_gibbs.log_log_slope(x, [r["h_update_s"] for r in rows]),
            "fixed_s": fixed_s, "exponent_above_fixed": exponent,
            "points": [[r[variable], r["sweep_s"]] for r in rows]}


def fixed_plus_power(x: list[float], t: list[float], steps: int = 400) -> tuple[float, float]:
    """``(a, p)`` of ``t = a + b x^p`` fitted in log space (points ``(n,)``, n >= 3).

    ``a`` is the part of the sweep that does not grow with x (Python and per-call
    overhead), ``p`` the exponent of the rest; a grid over a in [0, min t), for each a
    the log-log line of ``t - a``, keeping the a of least squared error of log t.
    """
    import numpy as np

    x, t = np.asarray(x), np.asarray(t)
    if x.shape[0] < 3:
        return 0.0, bench_gibbs.log_log_slope(list(x), list(t))
    best = (math.inf, 0.0, 0.0)
    for a in np.linspace(0.0, 0.99 * t.min(), steps):
        p, log_b = np.polyfit(np.log(x), np.log(t - a), 1)
        error = float(np.sum((np.log(t) - np.log(a + np.exp(log_b) * x**p)) ** 2))
        if error < best[0]:
            best = (error, float(a), float(p))
    return best[1], best[2]


# ------------------------------------------------------------------------------ distributed
def measure_distributed(quick: bool, seed: int = 0) -> dict:
    """Wall times of the quick arrangement experiment with 1 and 2 workers (docstring)."""
    import arrangement
    from distributed import Client, LocalCluster

    from ilcrf_pyro.arrangement.evaluation import cross_validate
    from ilcrf_pyro.spec import PAPER_VARIANTS, load_model

    names = list(QUICK_VARIANTS if quick else PAPER_VARIANTS)
    variants = [load_model(name, **arrangement.QUICK) for name in names]
    rooms, _ = arrangement.load_rooms("thor", "main", True, seed)
    types = arrangement.evaluated_types(rooms, "paper")

    def run(**where) -> tuple[float, dict]:
        start = time.perf_counter()
        result = cross_validate(variants, rooms, num_folds=2, types=types, seed=seed,
                                progress=False, **where)
        return time.perf_counter() - start, result["predictions"]

    out = {"variants": names, "num_rooms": len(rooms), "folds": 2, "tasks": 2 * len(names),
           "settings": dict(arrangement.QUICK), "target": SPEEDUP_TARGET,
           "cpu_affinity": len(os.sched_getaffinity(0)), "quick": quick}
    # steady state on both sides: the first pass pays each process's one-time costs (first
    # calls of torch ops, caches), so the second one is timed; both are reported
    out["workers_1_first_s"], first = run(workers=1)
    out["workers_1_s"], one = run(workers=1)
    same = _same(first, one)
    if not quick:  # the cluster's start and close inside the timed call
        out["workers_2_cold_s"], cold = run(workers=2)
        out["speedup_cold"] = out["workers_1_s"] / out["workers_2_cold_s"]
        out["pass_cold"] = bool(out["speedup_cold"] >= SPEEDUP_TARGET)
        same = _same(one, cold)
    start = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        with Client(cluster) as client:  # the workers import the package before the clock
            client.run(_import_package)
        out["cluster_start_s"] = time.perf_counter() - start
        out["workers_2_first_pass_s"], warm = run(scheduler=cluster.scheduler_address)
        same = same and _same(one, warm)
        out["workers_2_warm_s"], warm = run(scheduler=cluster.scheduler_address)
    out["speedup_warm"] = out["workers_1_s"] / out["workers_2_warm_s"]
    out["pass_warm"] = bool(out["speedup_warm"] >= SPEEDUP_TARGET)
    out["same_results"] = same and _same(one, warm)
    if not quick:
        out["control"] = parallel_control()
    return out


def parallel_control(loops: int = 30_000_000) -> dict:
    """What 2 processes give on this machine for pure-Python arithmetic (no memory traffic,
    no Dask): the ceiling against which the arrangement sweep's speed-up is read."""
    import multiprocessing

    start = time.perf_counter()
    _burn(loops), _burn(loops)
    serial = time.perf_counter() - start
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_burn, [1, 1])  # the processes' start, outside the clock
        start = time.perf_counter()
        pool.map(_burn, [loops, loops])
        parallel = time.perf_counter() - start
    return {"loops": loops, "serial_s": serial, "two_processes_s": parallel,
            "speedup": serial / parallel}


def _burn(loops: int) -> int:
    total = 0
    for i in range(loops):
        total += i * i
    return total


def _import_package() -> None:
    """Run on each worker of the warm cluster: the imports a task would pay first."""
    import ilcrf_pyro.arrangement.evaluation
    import ilcrf_pyro.spec  # noqa: F401


def _same(a: dict, b: dict) -> bool:
    return json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True,
                                                                     default=str)


# ------------------------------------------------------------------------------ report
def format_report(report: dict) -> str:
    """A short plain-text table of the report."""
    lines = [f"{'N':>5} {'C':>9} {'sweep_s':>9} {'z_s':>9} {'h_s':>9} {'omega_s':>9} "
             f"{'peak_MB':>8}  storage"]
    for axis in ("vs_N", "vs_C"):
        for r in report["sweeps"][axis]:
            lines.append(f"{r['N']:>5} {r['C']:>9} {r['sweep_s']:>9.2e} {r['z_update_s']:>9.2e} "
                         f"{r['h_update_s']:>9.2e} {r['omega_update_s']:>9.2e} "
                         f"{r['peak_mem_mb']:>8.0f}  {r['storage']}")
    for axis, entry in report["slopes"].items():
        lines.append(f"slope {axis}: {entry['slope']:.3f} (target {entry['target']}) "
                     f"{'PASS' if entry['pass'] else 'FAIL'}")
    memory = report["memory"]
    lines.append(f"memory N={memory['N']} C={memory['C']}: peak RSS {memory['peak_rss_gb']:.2f} "
                 f"GB (target < {MEMORY_TARGET_GB}) {'PASS' if memory['pass'] else 'FAIL'}, "
                 f"sweep {memory['sweep_s']:.2f} s")
    dist = report.get("distributed")
    if dist:
        cold = (f"{dist['workers_2_cold_s']:.1f} s cold (x{dist['speedup_cold']:.2f}), "
                if "workers_2_cold_s" in dist else "")
        lines.append(f"distributed ({dist['tasks']} tasks): 1 worker {dist['workers_1_s']:.1f} s, "
                     f"2 workers {cold}{dist['workers_2_warm_s']:.1f} s warm (x"
                     f"{dist['speedup_warm']:.2f}; cluster start {dist['cluster_start_s']:.1f}"
                     f" s), target x{dist['target']}, same results: {dist['same_results']}")
    return "\n".join(lines)


def markdown(report: dict) -> str:
    """The README's performance tables (Markdown) from a report."""
    machine = report["machine"]
    out = [f"Measured on: {machine['cpu_model']}, {machine['cpu_count']} cores "
           f"({machine['cpu_affinity']} usable), torch {machine['torch']} "
           f"({machine['torch_threads']} intra-op thread), Python {machine['python']}, "
           f"device {machine['device']}, {machine['dtype']}.", ""]
    for axis, variable, fixed in (("vs_N", "N", "C"), ("vs_C", "C", "N")):
        slope = report["slopes"][axis]
        out += [f"Per-sweep time against {variable} ({fixed} = "
                f"{slope['fixed_' + fixed]:,}; median of the repeats, ms):", "",
                f"| {variable} | sweep | fastest repeat | z | h | omega | peak RSS MB | table |",
                "|---:|---:|---:|---:|---:|---:|---:|---|"]
        for r in report["sweeps"][axis]:
            out.append(f"| {r[variable]:,} | {1e3 * r['sweep_s']:.2f} | "
                       f"{1e3 * r['sweep_min_s']:.2f} | {1e3 * r['z_update_s']:.2f} | "
                       f"{1e3 * r['h_update_s']:.2f} | {1e3 * r['omega_update_s']:.2f} | "
                       f"{r['peak_mem_mb']:.0f} | {r['storage']} |")
        out.append("")
    out += ["| log-log slope of the sweep time | slope | target | pass | fastest repeats | "
            "h-update only | t = a + b x^p: a (ms) | p |", "|---|---:|---|---|---:|---:|---:|---:|"]
    for axis, entry in report["slopes"].items():
        out.append(f"| {axis.replace('_', ' ')} | {entry['slope']:.2f} | "
                   f"{entry['target'][0]}-{entry['target'][1]} | "
                   f"{'yes' if entry['pass'] else 'no'} | {entry['slope_min']:.2f} | "
                   f"{entry['slope_h_update']:.2f} | {1e3 * entry['fixed_s']:.2f} | "
                   f"{entry['exponent_above_fixed']:.2f} |")
    memory = report["memory"]
    out += ["", "| peak memory | N | C | peak RSS GB | target | pass | sweep s | table |",
            "|---|---:|---:|---:|---|---|---:|---|",
            f"| subprocess | {memory['N']} | {memory['C']:,} | {memory['peak_rss_gb']:.2f} | "
            f"< {memory['target_gb']} GB | {'yes' if memory['pass'] else 'no'} | "
            f"{memory['sweep_s']:.2f} | {memory['storage']} |"]
    dist = report.get("distributed")
    if dist:
        out += ["", f"Distributed `--quick` arrangement sweep ({len(dist['variants'])} variants "
                f"x {dist['folds']} folds = {dist['tasks']} tasks, {dist['num_rooms']} rooms):",
                "", "| run | wall s | speed-up | target | pass |", "|---|---:|---:|---|---|",
                f"| 1 worker (in process), first pass | {dist['workers_1_first_s']:.1f} | | | |",
                f"| 1 worker (in process) | {dist['workers_1_s']:.1f} | 1.00 | | |"]
        if "workers_2_cold_s" in dist:
            out.append(f"| 2 workers, cluster started by the call | "
                       f"{dist['workers_2_cold_s']:.1f} | {dist['speedup_cold']:.2f} | "
                       f">= {dist['target']} | {'yes' if dist['pass_cold'] else 'no'} |")
        out.append(f"| 2 workers, warm cluster, first pass | {dist['workers_2_first_pass_s']:.1f} "
                   "| | | |")
        out.append(f"| 2 workers, warm cluster (start {dist['cluster_start_s']:.1f} s apart) | "
                   f"{dist['workers_2_warm_s']:.1f} | {dist['speedup_warm']:.2f} | "
                   f">= {dist['target']} | {'yes' if dist['pass_warm'] else 'no'} |")
        if "control" in dist:
            control = dist["control"]
            out.append(f"| control: pure-Python arithmetic, 2 processes (no Dask) | "
                       f"{control['two_processes_s']:.1f} | {control['speedup']:.2f} | | |")
        out.append(f"\nSame predictions in every run: {dist['same_results']}.")
    return "\n".join(out)


def run_report(quick: bool, device: str, budget_s: float, threads: int | None,
               distributed: bool) -> dict:
    """Every measurement of the module docstring; the JSON report."""
    done: dict[tuple[int, int], dict] = {}

    def worker(n: int, c: int) -> dict:  # a configuration on both axes is measured once
        if (n, c) not in done:
            done[n, c] = bench_gibbs.run_worker(__file__, n, c, device, budget_s, threads)
            print(f"  done N={n} C={c}: {done[n, c]['sweep_s']:.3g} s per sweep", flush=True)
        return done[n, c]

    (fixed_c, ns), (fixed_n, cs) = (QUICK_N_AXIS, QUICK_C_AXIS) if quick else \
        (FULL_N_AXIS, FULL_C_AXIS)
    vs_n = [worker(n, fixed_c) for n in ns]
    vs_c = [worker(fixed_n, c) for c in cs]
    point = QUICK_MEMORY_POINT if quick else FULL_MEMORY_POINT
    memory = dict(done[point]) if point in done else bench_gibbs.run_worker(
        __file__, *point, device, budget_s, threads, ("--memory-point",))
    memory["peak_rss_gb"] = memory["peak_mem_mb"] * 2**20 / 1e9
    memory["target_gb"] = MEMORY_TARGET_GB
    peak = max(memory["peak_rss_gb"], memory.get("peak_gpu_mem_mb", 0.0) * 2**20 / 1e9)
    memory["pass"] = bool(peak < MEMORY_TARGET_GB)
    report = {"machine": bench_gibbs.machine_info(device), "quick": quick,
              "budget_s": budget_s, "sweeps": {"vs_N": vs_n, "vs_C": vs_c},
              "slopes": {"vs_N": {"fixed_C": fixed_c, **axis_slope(vs_n, "N")},
                         "vs_C": {"fixed_N": fixed_n, **axis_slope(vs_c, "C")}},
              "memory": memory}
    if distributed:
        print("  distributed arrangement sweep ...", flush=True)
        report["distributed"] = measure_distributed(quick)
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bench_gibbs.add_bench_options(parser, quick_help="small grid (well under a minute)",
                                  quick_budget=0.1)
    parser.add_argument("--no-distributed", action="store_true",
                        help="skip the distributed arrangement measurement")
    parser.add_argument("--memory-point", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--markdown", metavar="JSON",
                        help="print the README tables of an earlier report and exit")
    args = parser.parse_args(argv)
    budget = args.budget if args.budget is not None else (0.1 if args.quick else 1.0)
    if args.markdown:
        print(markdown(json.loads(Path(args.markdown).read_text(encoding="utf-8"))))
        return 0
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    if args.worker:
        print(json.dumps(measure_sweep(*args.worker, device=args.device, budget_s=budget,
                                       updates=not args.memory_point)))
        return 0
    if not args.out:
        parser.error("--out is required")
    from ilcrf_pyro.io import atomic_write_text

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("bench_scaling: --device cuda requested but no CUDA device is available; "
              "skipped (no CUDA device).")
        report = {"skipped": "no CUDA device", "machine": bench_gibbs.machine_info("cpu"),
                  "requested_device": args.device}
        atomic_write_text(args.out, json.dumps(report, indent=2) + "\n")
        return 0
    report = run_report(args.quick, args.device, budget, args.threads,
                        distributed=not args.no_distributed)
    if not all(math.isfinite(r["sweep_s"]) for axis in report["sweeps"].values()
               for r in axis):
        raise RuntimeError("a sweep time is not finite")
    atomic_write_text(args.out, json.dumps(report, indent=2) + "\n")
    print(format_report(report))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
