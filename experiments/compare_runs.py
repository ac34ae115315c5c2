"""Two Table 3 runs compared task by task: the same variant under two settings.

Usage::

    python experiments/compare_runs.py RUN_A RUN_B [--models a,b,x:y] [--out FILE.json]

``RUN_A`` and ``RUN_B`` are ``experiments/arrangement.py`` output folders on the same rooms
(same dataset, folds and seed), e.g. one with the defaults and one with ``--set KEY=VALUE``
(an ablation). For every variant both runs have (``--models``: a subset), the tasks they
share (fold, room, scenario, requested categories; a task run under several seeds,
``arrangement.py --seeds``, is one pair of its errors averaged over the seeds both runs
have) are paired with
:func:`~ilcrf_pyro.arrangement.evaluation.paired_comparison`: the mean of B minus A per
task (positive: A has the lower error), the two-sided Wilcoxon signed-rank p-value over
the tasks and the p of a paired bootstrap over the rooms (``rooms``: a room's tasks
resampled together, the test whose unit is the room), per scenario, for the location and
the height errors. A ``--models`` entry ``x:y`` pairs
variant x of RUN_A with variant y of RUN_B (e.g. ``crf:ilcrf``: the baseline of one run
against the model of another, both on the same tasks), reported as ``x:y``. It prints
one line per pair and scenario and writes the JSON (atomically) with ``--out``. A pair
of runs on other rooms, folds or seeds, or a variant with no shared task, is an error
naming it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ilcrf_pyro.arrangement.evaluation import SCENARIOS, paired_comparison
from ilcrf_pyro.io import atomic_write_text

#: The settings two runs must share to be compared task by task.
SAME_TASKS = ("dataset", "rooms", "types", "num_rooms", "folds", "seed")


def read_run(folder: Path) -> tuple[dict, dict]:
    """``(settings, predictions)`` of an ``arrangement.py`` output folder."""
    try:
        summary = json.loads((folder / "table3.json").read_text())
        predictions = json.loads((folder / "predictions.json").read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"{folder}: not an arrangement.py output folder ({error})") from error
    return summary["settings"], predictions


def compare(run_a: Path, run_b: Path, models: list[str] | None = None) -> dict:
    """``{"a", "b", "models": {name: {scenario: {"n", "num_rooms", "mean_diff_location",
    "p_location", "p_location_rooms", "mean_diff_height", "p_height", "p_height_rooms",
    "a_better_location"}}}}`` (module docstring)."""
    (settings_a, pred_a), (settings_b, pred_b) = read_run(run_a), read_run(run_b)
    differ = [key for key in SAME_TASKS if settings_a.get(key) != settings_b.get(key)]
    if differ:
        raise ValueError(f"{run_a} and {run_b} are not on the same tasks: they differ in "
                         f"{differ}")
    shared = [name for name in pred_a if name in pred_b]
    models = shared if models is None else models
    out: dict = {"a": str(run_a), "b": str(run_b), "models": {}}
    for name in models:
        name_a, _, name_b = name.partition(":")
        name_b = name_b or name_a
        if name_a not in pred_a or name_b not in pred_b:
            raise ValueError(f"model {name!r} is not in both runs; both have {shared} "
                             f"(A has {list(pred_a)}, B has {list(pred_b)})")
        paired = paired_comparison({"a": pred_a[name_a], "b": pred_b[name_b]}, "a")
        if all(paired[s]["b"]["n"] == 0 for s in SCENARIOS):
            raise ValueError(f"model {name!r}: the two runs share no task")
        out["models"][name] = {
            scenario: {key.replace("reference", "a"): value
                       for key, value in paired[scenario]["b"].items()}
            for scenario in SCENARIOS}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    parser.add_argument("--models", help="comma-separated variants, or A_VARIANT:B_VARIANT "
                                         "pairs (default: every variant both runs have)")
    parser.add_argument("--out", type=Path, help="write the comparison as JSON")
    args = parser.parse_args(argv)
    try:
        result = compare(args.run_a, args.run_b,
                         args.models.split(",") if args.models else None)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for name, scenarios in result["models"].items():
        for scenario, row in scenarios.items():
            print(f"{name:12s} {scenario:16s} tasks {row['n']:4d}  B - A location "
                  f"{row['mean_diff_location']:+.3f} m (p = {row['p_location']:.2g}, rooms "
                  f"{row['p_location_rooms']:.2g}), height {row['mean_diff_height']:+.3f} m "
                  f"(p = {row['p_height']:.2g}, rooms {row['p_height_rooms']:.2g})")
    if args.out:
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
