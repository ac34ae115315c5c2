"""Benchmark of the Gibbs kernels (:mod:`ilcrf_pyro.inference`) on synthetic scenes.

Usage::

    python experiments/bench_gibbs.py --out bench.json [--quick] [--device cuda]

For every configuration (N objects, C candidate humans) of the grid (full:
N in {10, 30, 100} x C in {1e3, 1e4, 1e5}; ``--quick``: N in {10, 30} x C in
{1e3, 1e4}, well under a minute) a *fresh subprocess* builds a random problem and
measures, all in the same run:

* ``sweeps_per_s``: z + h + omega sweeps per second, :func:`~ilcrf_pyro.inference.sweep`
  exactly as users call it (it includes the log-joint diagnostic); median over repeats
  after warm-up sweeps. ``sweeps_per_s_no_diag`` is the same three updates without the
  diagnostic, ``log_joint_s`` the diagnostic alone; ``z_update_s``, ``h_update_s``,
  ``omega_update_s`` the single updates (medians).
* ``floor_s``: the time to read the log-psi table's bytes once (``torch.sum`` over a
  tensor of the table's shape and dtype, median); ``floor_ratio = h_update_s / floor_s``.
* ``pyro_trace_speedup``: the z-conditional of one object (Eq. 13: its categorical
  weights over the existing humans and the m auxiliary new ones) computed as a user
  of stock Pyro would, one ``poutine.trace(poutine.condition(ilcrf_model, ...))``
  log joint per option (:func:`ilcrf_pyro.model.log_joint`), divided by the kernel's
  cost of the same conditional, one Algorithm 8 step: ``z_update_s / N``. Both are
  computed on the state after the warm-up sweeps (before the timed ones, so that the
  numbers do not depend on how many sweeps the machine fits in the budget) and with
  the same auxiliary humans, and ``pyro_kernel_max_abs_diff`` is the largest difference
  of the two normalised probability vectors (the kernel's weights:
  :func:`~ilcrf_pyro.inference.z_log_weights`, the function its pass calls).
  ``num_humans`` is that state's.
* ``peak_mem_mb``: the peak resident set size of the subprocess up to the end of the
  sweep timings (``resource.getrusage(RUSAGE_SELF).ru_maxrss``; the process holds
  nothing else, so this measures what the sweeps need plus the interpreter with
  torch and Pyro imported, whose own peak is ``baseline_mem_mb``); with CUDA also
  ``peak_gpu_mem_mb`` (``torch.cuda.max_memory_allocated``).

Problems: objects uniform in a 6 x 5 m room at table heights (0.45, 0.75 or 0.9 m,
+- 2 cm) with uniform yaws; C candidates with uniform positions, yaws and poses
(sitting ones on a 0.45 m seat) via :meth:`HumanCandidates.from_tensors`; a fixed,
plausible Theta of M = 5 types; ``omega_mode="types"``; float32.

The JSON (written atomically) is ``{"machine": {...}, "results": [...], "slopes": {...}}``;
``slopes`` are least-squares log-log slopes of the sweep time against N (per C) and
against C (per N), and a joint fit ``log t = a + b log N + c log C``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time

import numpy as np
import torch

FULL_GRID = [(n, c) for n in (10, 30, 100) for c in (1_000, 10_000, 100_000)]
QUICK_GRID = [(n, c) for n in (10, 30) for c in (1_000, 10_000)]
NUM_TYPES = 5
ROOM = (6.0, 5.0)
TABLE_HEIGHTS = (0.45, 0.75, 0.9)
SEAT_HEIGHT = 0.45
ALPHA_H, ALPHA_PSI, NUM_AUX = 1.0, 1.0, 3
RESULT_KEYS = ("N", "C", "sweeps_per_s", "h_update_s", "floor_s", "floor_ratio",
               "pyro_trace_speedup", "peak_mem_mb")


# ------------------------------------------------------------------------------ problems
def plausible_theta(dtype=torch.float32, device="cpu"):
    """A fixed Theta of :data:`NUM_TYPES` affordance types (reach, sit-at, watch, ...)."""
    from ilcrf_pyro.affordances import AffordanceParams

    return AffordanceParams.from_constrained(
        mu_d=[math.log(d) for d in (0.5, 0.7, 0.9, 1.2, 0.6)],
        sigma_d=[0.3, 0.35, 0.3, 0.4, 0.25],
        mu_r=[0.0, 0.3, -0.3, 0.0, 3.0], kappa_r=[2.0, 1.0, 1.0, 4.0, 0.5],
        mu_o=[math.pi, 0.0, math.pi / 2, math.pi, 0.0], kappa_o=[1.0, 0.5, 1.0, 2.0, 0.2],
        mu_v=[-0.3, -0.5, -0.2, 0.0, -0.6], sigma_v=[0.2, 0.3, 0.2, 0.3, 0.25],
        dtype=dtype, device=device)


def make_problem(num_objects: int, num_candidates: int, seed: int = 0, device: str = "cpu",
                 dtype: torch.dtype = torch.float32):
    """A random scene: ``(problem, obj_position, obj_yaw, theta, omega)`` (module docstring)."""
    from ilcrf_pyro.affordances import AffordancePrior
    from ilcrf_pyro.human_priors import DirichletProcess
    from ilcrf_pyro.humans import SITTING, HumanCandidates
    from ilcrf_pyro.inference import GibbsProblem

    rng = np.random.default_rng(seed)
    room = np.array(ROOM)
    xy = rng.uniform(0.0, 1.0, (num_objects, 2)) * room
    height = rng.choice(TABLE_HEIGHTS, num_objects) + rng.uniform(-0.02, 0.02, num_objects)
    obj_position = torch.as_tensor(np.column_stack([xy, height]), dtype=dtype, device=device)
    obj_yaw = torch.as_tensor(rng.uniform(-math.pi, math.pi, num_objects), dtype=dtype,
                              device=device)
    pose = rng.integers(0, 6, num_candidates)
    candidates = HumanCandidates.from_tensors(
        rng.uniform(0.0, 1.0, (num_candidates, 2)) * room,
        np.where(np.isin(pose, SITTING), SEAT_HEIGHT, 0.0),
        rng.uniform(-math.pi, math.pi, num_candidates), pose, device=device, dtype=dtype)
    problem = GibbsProblem(candidates, prior=AffordancePrior(dtype=dtype, device=device),
                           humans=DirichletProcess(ALPHA_H), alpha_psi=ALPHA_PSI,
                           num_aux=NUM_AUX, omega_mode="types")
    omega = torch.as_tensor(rng.integers(0, NUM_TYPES, num_objects), device=device)
    return problem, obj_position, obj_yaw, plausible_theta(dtype, device), omega


def make_state(num_objects: int, num_candidates: int, seed: int = 0, device: str = "cpu",
               warmup_sweeps: int = 3):
    """``(state, generator)``: :func:`make_problem`'s scene after a few warm-up sweeps."""
    from ilcrf_pyro.inference import init_state, sweep

    problem, position, yaw, theta, omega = make_problem(num_objects, num_candidates, seed,
                                                        device)
    generator = torch.Generator(device=device).manual_seed(seed)
    state = init_state(problem, position, yaw, theta, omega, generator)
    for _ in range(warmup_sweeps):
        state, _ = sweep(state, generator)
    return state, generator


# ------------------------------------------------------------------------------ timing
def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def timed(fn, device: str, *, budget_s: float, min_repeats: int = 5,
          max_repeats: int = 500) -> float:
    """Median seconds of ``fn()`` over repeats (at least ``min_repeats``, about ``budget_s``)."""
    return statistics.median(repeat_times(fn, device, budget_s=budget_s,
                                          min_repeats=min_repeats, max_repeats=max_repeats))


def repeat_times(fn, device: str, *, budget_s: float, min_repeats: int = 5,
                 max_repeats: int = 500) -> list[float]:
    """Seconds of each call of ``fn()``: at least ``min_repeats`` calls, more while the
    total stays under about ``budget_s`` (at most ``max_repeats``)."""
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < max_repeats and (len(times) < min_repeats
                                        or time.perf_counter() - start < budget_s):
        _sync(device)
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return times


# ------------------------------------------------------------------------------ Pyro check
def pyro_z_conditional(state, i: int, aux: torch.Tensor) -> np.ndarray:
    """Normalised log weights of object i's z over the kernel's options, from Pyro traces.

    The options, in the kernel's order: every occupied human of the others (ascending
    slot), then the m auxiliary humans ``aux`` (the first replaced by i's own human if
    i is alone, as in Algorithm 8). Each option's weight is the log joint of the full
    state with z_i set to it (one trace of the conditioned model each), minus log m for
    an auxiliary (the model holds one auxiliary per empty slot; module docs of
    :mod:`ilcrf_pyro.model`).
    """
    from ilcrf_pyro.inference.updates import type_concentration
    from ilcrf_pyro.model import ILCRFState, log_joint

    problem = state.problem
    counts = state.human_counts.clone()
    old = int(state.z[i])
    counts[old] -= 1
    occupied = torch.nonzero(counts).squeeze(1).tolist()
    aux = aux.clone()
    alone = int(counts[old]) == 0
    if alone:
        aux[0] = state.h[old]
    new_slot = old if alone else int(torch.nonzero(counts == 0)[0])
    dtype = state.theta.dtype
    concentration = type_concentration(state).to(state.obj_position.device, dtype)
    log_m = math.log(problem.num_aux)

    def option(slot: int, candidate: int | None) -> float:
        z, h = state.z.clone(), state.h.clone()
        z[i] = slot
        if candidate is not None:
            h[slot] = candidate
        model_state = ILCRFState(z, h, state.omega, state.theta).canonical(omega_fixed=True)
        return float(log_joint(model_state, state.obj_position, state.obj_yaw,
                               problem.candidates, alpha_h=problem.humans.alpha,
                               alpha_psi=problem.alpha_psi, prior=problem.prior,
                               type_concentration=concentration))

    log_w = [option(k, None) for k in occupied]
    log_w += [option(new_slot, int(c)) - log_m for c in aux]
    log_w = np.asarray(log_w, dtype=np.float64)
    return log_w - np.logaddexp.reduce(log_w)


def kernel_z_conditional(state, generator: torch.Generator):
    """``(normalised log weights of object 0, aux (m,))`` of the kernel's first step.

    The auxiliary humans are those :func:`~ilcrf_pyro.inference.update_z` would draw first
    (``randint(C, (N, m))``, re-drawn from a copy of the generator); the weights are the
    kernel's own, :func:`~ilcrf_pyro.inference.z_log_weights`.
    """
    from ilcrf_pyro.inference import z_log_weights

    problem = state.problem
    copy = torch.Generator(device=problem.device)
    copy.set_state(generator.get_state())
    aux = torch.randint(problem.num_candidates, (state.num_objects, problem.num_aux),
                        generator=copy, device=problem.device)[0]
    log_w = z_log_weights(state, 0, aux).numpy()
    return log_w - np.logaddexp.reduce(log_w), aux.cpu()


def compare_conditionals(state, generator) -> tuple[float, float]:
    """``(max |p_pyro - p_kernel|, seconds of the Pyro conditional)`` for object 0."""
    kernel, aux = kernel_z_conditional(state, generator)
    t0 = time.perf_counter()
    pyro_w = pyro_z_conditional(state, 0, aux)
    seconds = time.perf_counter() - t0
    if pyro_w.shape != kernel.shape:
        raise AssertionError(f"Pyro options {pyro_w.shape} != kernel options {kernel.shape}")
    return float(np.abs(np.exp(pyro_w) - np.exp(kernel)).max()), seconds


# ------------------------------------------------------------------------------ one config
def time_sweeps(state, generator: torch.Generator, device: str, *, budget_s: float,
                min_repeats: int = 5):
    """``(state, sweep_times, no_diag_times)``: seconds of each repeat
    (:func:`repeat_times`) of one :func:`~ilcrf_pyro.inference.sweep` (z + h + omega and
    the log-joint diagnostic, as users call it) and of the three updates alone; ``state`` is the
    chain's last state."""
    from ilcrf_pyro import inference

    def run_sweep():
        nonlocal state
        state, _ = inference.sweep(state, generator)

    def run_updates():
        nonlocal state
        for name in ("z", "h", "omega"):
            state, _ = inference.UPDATES[name](state, generator)

    sweep_times = repeat_times(run_sweep, device, budget_s=budget_s, min_repeats=min_repeats)
    no_diag_times = repeat_times(run_updates, device, budget_s=budget_s,
                                 min_repeats=min_repeats)
    return state, sweep_times, no_diag_times


def peak_memory(device: str) -> dict:
    """``{"peak_mem_mb": peak RSS of this process}`` (MiB, ``ru_maxrss``), with CUDA also
    ``"peak_gpu_mem_mb"`` (``torch.cuda.max_memory_allocated``)."""
    out = {"peak_mem_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    if device.startswith("cuda"):
        out["peak_gpu_mem_mb"] = torch.cuda.max_memory_allocated() / 2**20
    return out


def measure(num_objects: int, num_candidates: int, *, device: str = "cpu", seed: int = 0,
            budget_s: float = 1.0) -> dict:
    """All numbers of one configuration (module docstring), in this process."""
    from ilcrf_pyro import inference
    from ilcrf_pyro.inference.tables import object_table

    baseline_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    state, generator = make_state(num_objects, num_candidates, seed, device)
    result = {"N": num_objects, "C": num_candidates, "num_humans": state.num_humans}
    # The Pyro check runs on the state before the timed sweeps, with its own generator:
    # how many sweeps the timing runs depends on the machine, and a seed must give the
    # same numbers everywhere (timings aside).
    differences, pyro_times = [], []
    check_generator = torch.Generator(device=device).manual_seed(seed + 1)
    for _ in range(3):
        difference, seconds = compare_conditionals(state, check_generator)
        differences.append(difference)
        pyro_times.append(seconds)
    fixed, sweep_times, no_diag_times = time_sweeps(state, generator, device,
                                                    budget_s=budget_s)
    peak = peak_memory(device)
    result["z_update_s"] = timed(lambda: inference.update_z(fixed, generator), device,
                                 budget_s=budget_s / 2)
    result["h_update_s"] = timed(lambda: inference.update_h(fixed, generator), device,
                                 budget_s=budget_s / 2)
    result["omega_update_s"] = timed(lambda: inference.update_omega(fixed, generator), device,
                                     budget_s=budget_s / 4)
    result["log_joint_s"] = timed(lambda: inference.log_joint(fixed), device, budget_s=budget_s / 4)
    table = object_table(fixed)  # the (N, C) rows the h-update reads
    same_bytes = torch.rand(table.shape, dtype=table.dtype, device=device)
    result["floor_s"] = timed(lambda: torch.sum(same_bytes), device, budget_s=budget_s / 4,
                              min_repeats=20)
    result["floor_ratio"] = result["h_update_s"] / result["floor_s"]
    result["sweeps_per_s"] = 1.0 / statistics.median(sweep_times)
    result["sweeps_per_s_no_diag"] = 1.0 / statistics.median(no_diag_times)
    result["pyro_conditional_s"] = statistics.median(pyro_times)
    result["kernel_conditional_s"] = result["z_update_s"] / num_objects
    result["pyro_trace_speedup"] = result["pyro_conditional_s"] / result["kernel_conditional_s"]
    result["pyro_kernel_max_abs_diff"] = max(differences)
    result["torch_threads"] = torch.get_num_threads()
    result["table_mb"] = table.numel() * table.element_size() / 2**20
    result["baseline_mem_mb"] = baseline_kb / 1024
    result.update(peak)
    return result


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else :func:`platform.processor`."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as lines:
            for line in lines:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(device: str) -> dict:
    """The machine, the libraries and the settings a benchmark ran with (JSON values)."""
    import pyro

    info = {"cpu_model": cpu_model(), "cpu_count": os.cpu_count(),
            "cpu_affinity": len(os.sched_getaffinity(0)),
            "torch_threads": torch.get_num_threads(),
            "torch_interop_threads": torch.get_num_interop_threads(),
            "torch": torch.__version__, "pyro": pyro.__version__, "numpy": np.__version__,
            "python": platform.python_version(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(), "device": device,
            "dtype": "float32", "memory_method": "ru_maxrss of a fresh subprocess per config"}
    if device.startswith("cuda"):
        info["gpu"] = torch.cuda.get_device_name()
    return info


# ------------------------------------------------------------------------------ slopes
def log_log_slope(x: list[float], y: list[float]) -> float:
    """Least-squares slope of log y against log x (points ``(n,)`` each, n >= 2)."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def fitted_slopes(results: list[dict]) -> dict:
    """Log-log slopes of the sweep time (1 / sweeps_per_s) against N and against C."""
    cost = {(r["N"], r["C"]): 1.0 / r["sweeps_per_s"] for r in results}
    ns, cs = sorted({n for n, _ in cost}), sorted({c for _, c in cost})
    slopes: dict = {"vs_N_at_C": {}, "vs_C_at_N": {}}
    for c in cs:
        points = [(n, cost[n, c]) for n in ns if (n, c) in cost]
        if len(points) > 1:
            slopes["vs_N_at_C"][str(c)] = log_log_slope(*zip(*points, strict=True))
    for n in ns:
        points = [(c, cost[n, c]) for c in cs if (n, c) in cost]
        if len(points) > 1:
            slopes["vs_C_at_N"][str(n)] = log_log_slope(*zip(*points, strict=True))
    if len(ns) > 1 and len(cs) > 1:
        keys = sorted(cost)
        design = np.column_stack([np.ones(len(keys)), np.log([k[0] for k in keys]),
                                  np.log([k[1] for k in keys])])
        coef = np.linalg.lstsq(design, np.log([cost[k] for k in keys]), rcond=None)[0]
        slopes["joint"] = {"N": float(coef[1]), "C": float(coef[2])}
    return slopes


def format_table(results: list[dict]) -> str:
    header = (f"{'N':>4} {'C':>7} {'sweeps/s':>9} {'no-diag':>9} {'z_s':>9} {'h_s':>9} "
              f"{'floor_s':>9} {'floor_x':>7} {'pyro_x':>8} {'p_diff':>8} {'peak_MB':>8}")
    lines = [header]
    for r in results:
        lines.append(f"{r['N']:>4} {r['C']:>7} {r['sweeps_per_s']:>9.1f} "
                     f"{r['sweeps_per_s_no_diag']:>9.1f} {r['z_update_s']:>9.2e} "
                     f"{r['h_update_s']:>9.2e} {r['floor_s']:>9.2e} {r['floor_ratio']:>7.2f} "
                     f"{r['pyro_trace_speedup']:>8.0f} {r['pyro_kernel_max_abs_diff']:>8.1e} "
                     f"{r['peak_mem_mb']:>8.0f}")
    return "\n".join(lines)


# ------------------------------------------------------------------------------ main
def run_worker(script: str, num_objects: int, num_candidates: int, device: str,
               budget_s: float, threads: int | None, extra: tuple[str, ...] = ()) -> dict:
    """The JSON line that ``script --worker N C [extra...]`` prints, run in a fresh
    subprocess (so that its peak memory is the configuration's own)."""
    command = [sys.executable, os.path.abspath(script), "--worker", str(num_objects),
               str(num_candidates), "--device", device, "--budget", str(budget_s), *extra]
    if threads is not None:
        command += ["--threads", str(threads)]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"worker N={num_objects} C={num_candidates} failed:\n"
                           f"{done.stderr[-4000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def add_bench_options(parser: argparse.ArgumentParser, *, quick_help: str,
                      quick_budget: float) -> None:
    """The options both benchmarks take: --out, --quick, --device, --budget, --threads and
    the hidden --worker N C of the per-configuration subprocess."""
    parser.add_argument("--out", help="JSON file to write")
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    parser.add_argument("--budget", type=float, default=None,
                        help=f"seconds of repeats per timed quantity (default 1.0, quick "
                             f"{quick_budget})")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch intra-op threads (default: torch's default)")
    parser.add_argument("--worker", nargs=2, type=int, metavar=("N", "C"),
                        help=argparse.SUPPRESS)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_bench_options(parser, quick_help="reduced grid (< 60 s)", quick_budget=0.3)
    args = parser.parse_args(argv)
    budget = args.budget if args.budget is not None else (0.3 if args.quick else 1.0)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("bench_gibbs: --device cuda requested but no CUDA device is available; skipped.")
        return 0
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    if args.worker:
        print(json.dumps(measure(*args.worker, device=args.device, budget_s=budget)))
        return 0
    if not args.out:
        parser.error("--out is required")
    from ilcrf_pyro.io import atomic_write_text

    results = []
    for num_objects, num_candidates in (QUICK_GRID if args.quick else FULL_GRID):
        results.append(run_worker(__file__, num_objects, num_candidates, args.device, budget,
                                  args.threads))
        print(f"  done N={num_objects} C={num_candidates}", flush=True)
    report = {"machine": machine_info(args.device), "results": results,
              "slopes": fitted_slopes(results)}
    atomic_write_text(args.out, json.dumps(report, indent=2) + "\n")
    print(format_table(results))
    print("log-log slopes of sweep time:", json.dumps(report["slopes"]))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
