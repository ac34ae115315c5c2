"""Benchmark of psi_oo's two forms in the placement update (Eq. 17's object terms).

Usage::

    python experiments/bench_context.py --out bench_context.json [--quick]

psi_oo is fitted (:class:`~ilcrf_pyro.arrangement.context.ObjectContext`, the default
covariance prior) on 30 synthetic rooms. For every N of the grid (full: 10, 30, 100
objects; ``--quick``: 10, 30) a random scene of N objects draws its categories from the
context's, its positions uniform in a 6 x 5 m room at table heights and its yaws
uniform; P = 2000 random poses stand for an object's candidate placements. One
*y-pass* is what :func:`~ilcrf_pyro.inference.update_y` spends on psi_oo in one sweep
of an empty-room arrangement: the closure
(:meth:`~ilcrf_pyro.arrangement.context.ObjectContext.pair_log_potential_fn`) called for
every object over the P poses, the others where they are. The two forms' passes are
timed alternately in the same run (median over repeats after one warm-up pass), so the
ratio ``nearest_over_pairwise`` is measured under the same load. One torch thread,
float32, CPU.

The JSON (written atomically) is ``{"machine": {...}, "results": [{"N", "P",
"pairwise_s", "nearest_s", "nearest_over_pairwise", "partners_per_object"}], ...}``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from ilcrf_pyro.arrangement.context import ObjectContext
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.io import atomic_write_text

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_gibbs  # the room, table heights and machine info are shared

FULL_SIZES, QUICK_SIZES = (10, 30, 100), (10, 30)
NUM_POSES = 2000
FULL_REPEATS, QUICK_REPEATS = 7, 3


def random_scene(context: ObjectContext, num_objects: int, seed: int):
    """``(categories, positions (N, 3), yaws (N,), poses (P, 3), pose yaws (P,))``."""
    rng = np.random.default_rng(seed)
    names = sorted({name for pair in context.pairs_ for name in pair})
    categories = [names[k] for k in rng.integers(len(names), size=num_objects)]

    def poses(n: int) -> tuple[torch.Tensor, torch.Tensor]:
        xy = rng.uniform(0.0, 1.0, (n, 2)) * np.array(bench_gibbs.ROOM)
        height = rng.choice(bench_gibbs.TABLE_HEIGHTS, n)
        return (torch.as_tensor(np.column_stack([xy, height]), dtype=torch.float32),
                torch.as_tensor(rng.uniform(-math.pi, math.pi, n), dtype=torch.float32))

    return (categories, *poses(num_objects), *poses(NUM_POSES))


def y_pass(closure, positions, yaws, poses, pose_yaws) -> float:
    """Seconds for one closure call per object (one y-pass's psi_oo)."""
    start = time.perf_counter()
    for i in range(positions.shape[0]):
        closure(i, poses, pose_yaws, positions, yaws)
    return time.perf_counter() - start


def measure(contexts: dict[str, ObjectContext], num_objects: int, repeats: int) -> dict:
    """One grid point: both forms' median y-pass times, alternated repeat by repeat."""
    categories, positions, yaws, poses, pose_yaws = random_scene(contexts["nearest"],
                                                                 num_objects, num_objects)
    closures = {form: ctx.pair_log_potential_fn(categories) for form, ctx in contexts.items()}
    times: dict[str, list[float]] = {form: [] for form in closures}
    for closure in closures.values():  # warm-up
        y_pass(closure, positions, yaws, poses, pose_yaws)
    for _ in range(repeats):
        for form, closure in closures.items():
            times[form].append(y_pass(closure, positions, yaws, poses, pose_yaws))
    medians = {form: statistics.median(values) for form, values in times.items()}
    partners = contexts["nearest"].edge_weights(categories).gt(0).sum(1).double().mean()
    return {"N": num_objects, "P": NUM_POSES, "pairwise_s": medians["pairwise"],
            "nearest_s": medians["nearest"],
            "nearest_over_pairwise": medians["nearest"] / medians["pairwise"],
            "partners_per_object": float(partners), "repeats": times}


def run(quick: bool) -> dict:
    torch.set_num_threads(1)
    rooms = make_synthetic(30, seed=0)
    # the "reference" and "precision" forms run the "nearest" closure with other weights
    contexts = {form: ObjectContext(form=form).fit(rooms) for form in ("nearest", "pairwise")}
    sizes, repeats = (QUICK_SIZES, QUICK_REPEATS) if quick else (FULL_SIZES, FULL_REPEATS)
    return {"machine": bench_gibbs.machine_info("cpu"), "quick": quick,
            "results": [measure(contexts, n, repeats) for n in sizes]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output JSON file")
    parser.add_argument("--quick", action="store_true", help="N = 10, 30 and 3 repeats")
    args = parser.parse_args(argv)
    report = run(args.quick)
    atomic_write_text(args.out, json.dumps(report, indent=2) + "\n")
    for row in report["results"]:
        print(f"N = {row['N']:4d} ({row['partners_per_object']:.1f} partners each): "
              f"pairwise {1e3 * row['pairwise_s']:.1f} ms, nearest {1e3 * row['nearest_s']:.1f}"
              f" ms per y-pass; nearest / pairwise = {row['nearest_over_pairwise']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
