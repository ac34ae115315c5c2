"""Where a product model loses to its parts: ILCRF against CRF and ILCRF-H, task by task.

Usage::

    python experiments/product_parts.py RUN [--model ilcrf] [--parts crf,ilcrf_h]
        [--margin 0.5] [--out FILE.json]

``RUN`` is an ``experiments/arrangement.py`` output folder that holds the model and both
of its parts (by default ILCRF = CRF's psi_oo times ILCRF-H's human term). Every task
they share (fold, room, scenario, requested categories; a task run under several seeds
is its errors averaged over the seeds all three have) is put in one of three groups by its location
error: the model *worse than both parts* by more than ``--margin`` metres, *better than
both* by more than the margin, or in between. Per scenario it reports the group sizes,
the model's summed excess over the first part (its location error minus that part's,
summed over the tasks) in all the tasks and in each group, and the rooms' types and the
requested categories (partially filled: one category per task) of the two outer
groups. A product whose excess over a part sits in a few tasks where it is far worse
than both of its factors is not blurred by one of them: it has settled somewhere
neither factor puts the object. Prints one line per scenario; ``--out`` writes the JSON
(atomically). A run without the model or a part, or with no task they share, is an
error naming it.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np
from compare_runs import read_run

from ilcrf_pyro.arrangement.evaluation import SCENARIOS, rows_by_task, seed_averaged
from ilcrf_pyro.io import atomic_write_text


def product_parts(run: Path, model: str = "ilcrf", parts: tuple[str, str] = ("crf", "ilcrf_h"),
                  margin: float = 0.5) -> dict:
    """``{"run", "model", "parts", "margin", "scenarios": {scenario: {"tasks", "worse",
    "better", "excess", "excess_worse", "excess_better", "worse_rooms", "better_rooms",
    "worse_categories", "better_categories"}}}`` (module docstring)."""
    if not margin >= 0:
        raise ValueError(f"--margin must be a number >= 0, got {margin!r}")
    _, predictions = read_run(run)
    missing = [name for name in (model, *parts) if name not in predictions]
    if missing:
        raise ValueError(f"{run}: no predictions of {', '.join(missing)} (it has "
                         f"{', '.join(predictions)})")
    names = (model, *parts)
    runs = [rows_by_task(predictions[name]) for name in names]
    errors = {key: seed_averaged(runs, key) for key in runs[0]}
    out: dict = {"run": str(run), "model": model, "parts": list(parts), "margin": margin,
                 "scenarios": {}}
    for scenario in SCENARIOS:
        keys = sorted(key for key, averaged in errors.items()
                      if key[0] == scenario and averaged)
        if not keys:
            continue
        own, first, second = (np.array([errors[key][i]["location_m"] for key in keys])
                              for i in range(len(names)))
        worse = own > np.maximum(first, second) + margin
        better = own < np.minimum(first, second) - margin
        excess = own - first
        out["scenarios"][scenario] = {
            "tasks": len(keys), "worse": int(worse.sum()), "better": int(better.sum()),
            "excess": float(excess.sum()), "excess_worse": float(excess[worse].sum()),
            "excess_better": float(excess[better].sum()),
            **{f"{group}_{what}": dict(Counter(
                label(key) for key, hit in zip(keys, mask, strict=True) if hit).most_common())
               for group, mask in (("worse", worse), ("better", better))
               for what, label in (("rooms", room_type), ("categories", categories))}}
    if not out["scenarios"]:
        raise ValueError(f"{run}: {model} and {', '.join(parts)} share no task")
    return out


def room_type(key: tuple) -> str:
    """The room type of a task's room id (``synthetic_office_021`` -> ``office``)."""
    return key[2].removeprefix("synthetic_").rsplit("_", 1)[0]


def categories(key: tuple) -> str:
    """A task's requested categories, as one label."""
    return ",".join(sorted(set(key[3])))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--model", default="ilcrf")
    parser.add_argument("--parts", default="crf,ilcrf_h",
                        help="the model's two parts, comma-separated (default: %(default)s)")
    parser.add_argument("--margin", type=float, default=0.5,
                        help="metres beyond both parts (default: %(default)s)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    parts = tuple(name for name in args.parts.split(",") if name)
    if len(parts) != 2:
        parser.error(f"--parts: give two variants, got {args.parts!r}")
    try:
        result = product_parts(args.run, args.model, parts, args.margin)
    except ValueError as error:
        parser.error(str(error))
    for scenario, row in result["scenarios"].items():
        print(f"{scenario:16s} tasks {row['tasks']:4d}  {args.model} worse than both by "
              f"> {args.margin} m: {row['worse']:3d} (summed excess over {parts[0]} "
              f"{row['excess_worse']:+.2f} m of {row['excess']:+.2f} m), better than both: "
              f"{row['better']:3d} ({row['excess_better']:+.2f} m); worse: "
              f"{row['worse_rooms']} {row['worse_categories'] if scenario != 'empty' else ''}")
    if args.out:
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
