"""Is the custom Gibbs sampler worth it? Arrangement error vs wall time per inference engine.

    python experiments/engines.py --out DIR [--folds 2] [--tasks-per-fold 4] [--seed S]
        [--quick]

The same model, the same THOR rooms and folds as ``experiments/arrangement.py``, the
same learned affordances and the same evaluation, under three engines, each a
``models/`` file that differs only in ``engine``:

* ``gibbs`` (``models/ilcrf.toml``): the custom kernels (z, h and the blocked (z, y)
  update), the answer from the Rao-Blackwellised placement density;
* ``svi`` (``models/ilcrf_svi.toml``): Pyro's SVI with ``TraceEnum_ELBO`` (z enumerated
  out), truncated stick breaking and an ``AutoNormal`` guide;
* ``nuts`` (``models/ilcrf_nuts.toml``): Pyro's NUTS with z enumerated out.

The stock engines cannot sample the candidate indices h and y: they run on the
smoothed relaxation described in :mod:`ilcrf_pyro.inference.stock`.

Per fold, the ILCRF affordances are learned once on the training rooms and shared by
all engines. The evaluated tasks are the partially-filled tasks of the fold's test
rooms (the first ``--tasks-per-fold`` of them, in room order), the same for every
engine. For each engine and each budget (Gibbs sweeps, SVI steps, NUTS iterations; a
fresh run per budget, so a budget's time is what reaching that answer costs) the
script records the summed wall time of the ``arrange`` calls (candidate set-up
included; one thread, one task at a time) and the mean location and height errors
over the tasks.

Outputs (atomic): ``DIR/engines.json`` with the curves, the per-task errors and the
comparison (``summary``: the best location error any stock engine reached, the time
it took, the time Gibbs took to reach it, their ratio against the 10x target, and
whether Gibbs ends at an equal or lower error), and ``DIR/engines.png``, error
against seconds (log scale). ``--quick`` runs two tasks at tiny budgets (the tests).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from arrangement import FULL, QUICK, evaluated_types, load_rooms

from ilcrf_pyro.arrangement.evaluation import folds, score, tasks
from ilcrf_pyro.arrangement.fitted import FittedModel
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.plots import save_figure
from ilcrf_pyro.spec import load_model

#: engine -> its model file.
ENGINE_MODELS = {"gibbs": "ilcrf", "svi": "ilcrf_svi", "nuts": "ilcrf_nuts"}
STOCK = ("svi", "nuts")
#: engine -> budgets: Gibbs sweeps, SVI steps, NUTS iterations.
FULL_BUDGETS = {"gibbs": [1, 2, 4, 8, 16, 32, 64], "svi": [25, 50, 100, 200, 400],
                "nuts": [8, 16, 32, 64]}
QUICK_BUDGETS = {"gibbs": [2, 8], "svi": [5, 20], "nuts": [4, 8]}
#: The share of a budget that is burn-in (Gibbs) or warm-up (NUTS); SVI has none.
BURN_IN = {"gibbs": 0.25, "svi": 0.0, "nuts": 0.5}
SPEEDUP_TARGET = 10.0


def budget_settings(engine: str, budget: int) -> dict:
    """``num_sweeps`` / ``burn_in`` of one budget of ``engine``."""
    return {"num_sweeps": budget, "burn_in": min(budget - 1, int(BURN_IN[engine] * budget))}


def fold_tasks(rooms: list, test_index: list[int], fitted: FittedModel, types: list[str],
               grid: dict, limit: int) -> list[tuple]:
    """The first ``limit`` partially-filled tasks ``(room id, scene, categories, truth)``."""
    out = []
    evaluated = set(fitted.categories) & set(types)
    for i in test_index:
        for scene, categories, truth in tasks(rooms[i], "partially_filled", evaluated,
                                              fitted.support, **grid):
            out.append((rooms[i].id, scene, categories, truth))
    return out[:limit]


def run_engine(engine: str, fitted: FittedModel, settings: dict, work: list[tuple],
               budgets: list[int], seed: int) -> list[dict]:
    """Per budget: summed seconds and mean errors of ``engine`` over the tasks ``work``."""
    swapped = fitted.with_spec(load_model(ENGINE_MODELS[engine], **settings))
    points = []
    for budget in budgets:
        seconds, errors = 0.0, []
        for k, (_room, scene, categories, truth) in enumerate(work):
            start = time.perf_counter()
            result = swapped.arrange(scene, categories, seed=seed + k,
                                     **budget_settings(engine, budget))
            seconds += time.perf_counter() - start
            predicted = np.array([p.position for p in result.placements])
            errors.append(score(categories, predicted, truth))
        errors = np.array(errors)
        points.append({"budget": budget, "seconds": seconds,
                       "location_m": float(errors[:, 0].mean()),
                       "height_m": float(errors[:, 1].mean()),
                       "per_task": errors.round(5).tolist()})
    return points


def summarise(curves: dict[str, list[dict]]) -> dict:
    """The comparison of the module docstring, from the pooled curves."""
    best_engine, best = min(((e, p) for e in STOCK if e in curves for p in curves[e]),
                            key=lambda item: (item[1]["location_m"], item[1]["seconds"]))
    target = best["location_m"]
    reached = [p for p in curves["gibbs"] if p["location_m"] <= target + 1e-9]
    gibbs_seconds = reached[0]["seconds"] if reached else None
    final = curves["gibbs"][-1]["location_m"]
    ratio = None if gibbs_seconds is None else best["seconds"] / gibbs_seconds
    return {"best_stock_engine": best_engine, "best_stock_budget": best["budget"],
            "best_stock_location_m": target, "best_stock_seconds": best["seconds"],
            "gibbs_seconds_to_reach": gibbs_seconds, "speedup": ratio,
            "speedup_target": SPEEDUP_TARGET,
            "gibbs_final_location_m": final,
            "gibbs_ends_lower_or_equal": final <= target + 1e-9,
            "target_met": ratio is not None and ratio >= SPEEDUP_TARGET
            and final <= target + 1e-9}


def pooled(per_fold: list[dict[str, list[dict]]]) -> dict[str, list[dict]]:
    """Curves over all folds: seconds summed, errors averaged over all tasks."""
    out = {}
    for engine in per_fold[0]:
        out[engine] = []
        for k, point in enumerate(per_fold[0][engine]):
            parts = [fold[engine][k] for fold in per_fold]
            errors = np.array([row for part in parts for row in part["per_task"]])
            out[engine].append({"budget": point["budget"],
                                "seconds": sum(part["seconds"] for part in parts),
                                "location_m": float(errors[:, 0].mean()),
                                "height_m": float(errors[:, 1].mean())})
    return out


def run(args: argparse.Namespace) -> dict:
    torch.set_num_threads(1)
    settings = dict(QUICK if args.quick else FULL)
    budgets = QUICK_BUDGETS if args.quick else FULL_BUDGETS
    limit = 2 if args.quick else args.tasks_per_fold
    num_folds = 2 if args.quick else args.folds
    rooms, _ = load_rooms("thor", "main", True, args.seed)
    types = evaluated_types(rooms, "paper")
    grid = {key: settings[key] for key in ("grid_step", "num_yaws")}
    parts = folds(rooms, num_folds, args.seed)
    fold_runs = parts[:1] if args.quick else parts
    start = time.perf_counter()
    per_fold, task_ids = [], []
    for test_index in fold_runs:
        train = [room for i, room in enumerate(rooms) if i not in set(test_index)]
        fitted = load_model("ilcrf", **settings).fit(train)
        work = fold_tasks(rooms, test_index, fitted, types, grid, limit)
        task_ids.append([[room, categories] for room, _, categories, _ in work])
        per_fold.append({engine: run_engine(engine, fitted, settings, work, budgets[engine],
                                            args.seed) for engine in ENGINE_MODELS})
    curves = pooled(per_fold)
    summary = {"curves": curves, "summary": summarise(curves), "per_fold": per_fold,
               "tasks": task_ids, "seconds": round(time.perf_counter() - start, 1),
               "settings": {"rooms": [room.id for room in rooms], "folds": num_folds,
                            "folds_run": len(fold_runs), "tasks_per_fold": limit,
                            "budgets": budgets, "burn_in_share": BURN_IN, "seed": args.seed,
                            "quick": args.quick, "threads": 1, **settings}}
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "engines.json", json.dumps(summary, indent=2) + "\n")
    save_figure(figure(curves, summary["summary"]), args.out / "engines.png")
    return summary


def figure(curves: dict[str, list[dict]], summary: dict):
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for engine, points in curves.items():
        ax.plot([p["seconds"] for p in points], [p["location_m"] for p in points], "o-",
                label=f"{engine} ({ENGINE_MODELS[engine]})")
        for p in points:
            ax.annotate(str(p["budget"]), (p["seconds"], p["location_m"]), fontsize=7,
                        textcoords="offset points", xytext=(3, 3))
    ax.axhline(summary["best_stock_location_m"], color="grey", lw=0.8, ls="--",
               label="best stock error")
    ax.set_xscale("log")
    ax.set_xlabel("wall time, summed over tasks (s)")
    ax.set_ylabel("mean location error (m)")
    speedup = summary["speedup"]
    ax.set_title("Arrangement error vs time per engine"
                 + ("" if speedup is None else f" (Gibbs {speedup:.0f}x sooner)"))
    ax.legend(fontsize=8)
    return fig


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--folds", type=int, default=2)
    parser.add_argument("--tasks-per-fold", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="two tasks, tiny budgets")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = run(args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(json.dumps(summary["summary"], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
