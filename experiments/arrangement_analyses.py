"""The paper's arrangement analyses (Section 6.2, Fig. 14-16) as three sub-commands.

    python experiments/arrangement_analyses.py flcrf|alpha|num_crfs --dataset thor|synthetic
        --out DIR [--folds 5] [--workers N | --serial | --scheduler tcp://HOST:PORT]
        [--resume] [--seed S] [--quick]

* ``flcrf`` (Fig. 14): FLCRF with K = 1, 2, 3, 5, 10, 20 humans per scene vs ILCRF.
* ``alpha`` (Fig. 15): ILCRF with alpha_h = 0.1, 1, 10, 100, 1e3, 1e4; reports the
  relative spread of the location error, max / min - 1.
* ``num_crfs`` (Fig. 16, empty rooms): the answer from 1, 2, 5 or 10 sampled CRFs
  (kept sweeps) vs all of them.

Each writes ``DIR/<command>.json`` (per setting: location and height errors per
scenario, mean and std over folds, plus the comparisons) and ``DIR/<command>.png``.
The rooms, folds and chain settings are those of ``experiments/arrangement.py``;
``--quick`` runs two settings on a few rooms. So are the task options: the (fold,
setting, seed) tasks run on a Dask ``LocalCluster`` (``--workers``, default one per
core), an existing scheduler (``--scheduler``, default ``$DASK_SCHEDULER_ADDRESS``) or in
this process (``--serial``); each result is written to ``DIR/tasks/<command>/`` and
``--resume`` runs only the missing ones. Failed tasks are printed and listed under
``"failures"``, the JSON is written without them and the exit status is 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

sys.path.insert(0, str(Path(__file__).resolve().parent))
from arrangement import FULL, QUICK, evaluated_types, load_rooms

from ilcrf_pyro.arrangement.evaluation import SCENARIOS, cross_validate
from ilcrf_pyro.distributed import add_task_options, report_failures, results_folder
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.plots import save_figure
from ilcrf_pyro.spec import load_model

#: command -> (full values, quick values, x-axis label, log x axis).
SWEEPS = {
    "flcrf": ([1, 2, 3, 5, 10, 20], [1, 3], "K (humans per scene)", False),
    "alpha": ([0.1, 1.0, 10.0, 100.0, 1e3, 1e4], [0.1, 1e4], "alpha_h", True),
    "num_crfs": ([1, 2, 5, 10], [1, 2], "sampled CRFs", False),
}


def variants_for(command: str, values: list, settings: dict) -> list:
    """The variants of one sweep, each renamed ``<base>@<value>``; plus the reference."""
    if command == "flcrf":
        swept = [load_model("flcrf", num_humans=k, **settings) for k in values]
    elif command == "alpha":
        swept = [load_model("ilcrf", alpha_h=a, **settings) for a in values]
    else:
        swept = [load_model("ilcrf", num_crfs=n, **settings) for n in values]
    swept = [dataclasses.replace(v, name=f"{v.name}@{value}") for v, value in zip(swept, values,
                                                                                  strict=True)]
    reference = [] if command == "alpha" else [load_model("ilcrf", **settings)]
    return swept + reference


def run(command: str, args: argparse.Namespace) -> dict:
    full_values, quick_values, label, log_x = SWEEPS[command]
    values = quick_values if args.quick else full_values
    settings = dict(QUICK if args.quick else FULL)
    rooms, _ = load_rooms(args.dataset, "main", args.quick, args.seed)
    scenarios = ("empty",) if command == "num_crfs" else SCENARIOS
    num_folds = 2 if args.quick else args.folds
    experiment = {"dataset": args.dataset, "num_rooms": len(rooms), "quick": args.quick,
                  "seed": args.seed, **settings}
    tasks = results_folder(args.out / "tasks" / command,
                           {**experiment, "command": command, "values": values,
                            "folds": num_folds}, resume=args.resume)
    start = time.perf_counter()
    result = cross_validate(variants_for(command, values, settings), rooms,
                            num_folds=num_folds, scenarios=scenarios,
                            types=evaluated_types(rooms, "paper"), seed=args.seed,
                            workers=args.workers, scheduler=args.scheduler, results_dir=tasks,
                            resume=args.resume, progress=not args.quick)
    table = result["table"]
    summary = {"command": command, "values": values, "table": table,
               "comparison": compare(command, values, table),
               "seconds": round(time.perf_counter() - start, 1),
               "settings": experiment, "failures": result["failures"]}
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / f"{command}.json", json.dumps(summary, indent=2) + "\n")
    save_figure(figure(command, values, table, label, log_x), args.out / f"{command}.png")
    return summary


def compare(command: str, values: list, table: dict) -> dict:
    """Per scenario: the swept settings' lowest and highest location error and the
    comparison of the command (over the settings that have a number: a failed task's
    row is None)."""
    out = {}
    for scenario, rows in table.items():
        swept = [rows[name]["location_m"] for name in rows if "@" in name
                 and rows[name]["location_m"] is not None]
        entry = {"min": min(swept, default=None), "max": max(swept, default=None)}
        if command == "alpha":
            entry["relative_spread"] = max(swept) / min(swept) - 1.0 if swept else None
        else:
            ilcrf = rows["ilcrf"]["location_m"]
            entry["ilcrf"] = ilcrf
            entry["ilcrf_beats_every_setting"] = ilcrf is not None and bool(swept) and all(
                ilcrf < value for value in swept)
        out[scenario] = entry
    return out


def figure(command: str, values: list, table: dict, label: str, log_x: bool):
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for scenario, rows in table.items():
        swept = [rows[name] for name in rows if "@" in name]
        line = ax.errorbar(values, [_number(r["location_m"]) for r in swept],
                           yerr=[_number(r["location_std"]) for r in swept], marker="o",
                           capsize=2, label=f"{scenario.replace('_', ' ')}")
        if "ilcrf" in rows and rows["ilcrf"]["location_m"] is not None:
            ax.axhline(rows["ilcrf"]["location_m"], ls="--", color=line[0].get_color(),
                       label=f"ILCRF ({scenario.replace('_', ' ')})")
    if log_x:
        ax.set_xscale("log")
    ax.set_xlabel(label)
    ax.set_ylabel("location error (m)")
    ax.legend(fontsize=7)
    ax.set_title({"flcrf": "FLCRF vs ILCRF (Fig. 14)", "alpha": "ILCRF vs alpha_h (Fig. 15)",
                  "num_crfs": "number of sampled CRFs (Fig. 16)"}[command])
    return fig


def _number(value: float | None) -> float:
    """A table value for plotting: None (no fold had a result) as NaN."""
    return math.nan if value is None else value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=sorted(SWEEPS))
    parser.add_argument("--dataset", choices=("thor", "synthetic"), required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true")
    add_task_options(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = run(args.command, args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(json.dumps(summary["comparison"], indent=2))
    return report_failures(summary["failures"])


if __name__ == "__main__":
    sys.exit(main())
