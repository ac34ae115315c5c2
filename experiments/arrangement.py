"""Table 3: arrange objects in held-out rooms with the nine variants (Section 6.2).

    python experiments/arrangement.py --dataset thor|synthetic --out DIR
        [--models chance,obj,...] [--folds 5] [--rooms main|apartments] [--types paper|all]
        [--workers N | --serial | --scheduler tcp://HOST:PORT] [--resume] [--seed S] [--quick]
        [--no-oracle] [--set KEY=VALUE ...] [--tune KEY=V1,V2 ...] [--tune-models ilcrf_h,ilcrf]
        [--choose-human-terms ilcrf,...] [--seeds S1,S2,... [--seed-learning]]
        [--oracle-places SHARE]

Cross-validates every variant of ``models/`` (default: the paper's nine) by room
(:func:`ilcrf_pyro.arrangement.evaluation.cross_validate`) in the two scenarios,
partially filled and empty. The (fold, model, seed) tasks run on ``dask.distributed``:
a ``LocalCluster`` of ``--workers`` processes (default: one per core), the existing
cluster of ``--scheduler`` (default: ``$DASK_SCHEDULER_ADDRESS``), or in this process
with ``--serial`` (= ``--workers 1``); the same seed gives the same numbers on each.
Every finished task is written to ``DIR/tasks/`` at once; ``--resume`` reruns only the
tasks not there (without it the folder is cleared). A task that raises is printed (one
line: fold, model, seed, error) and listed under ``"failures"``; the others go on, the
table is written without its rows and the script exits with status 1. It writes,
atomically:

* ``DIR/table3.json``: ``{"partially_filled": {name: {"location_m", "location_std",
  "height_m", "height_std", "per_fold"}}, "empty": {...}, "settings": {...},
  "variants": {name: every setting of its model}, "folds": [...], "categories": {...},
  "ratios": {...}, "per_category": {scenario: {name: {category: {"location_m",
  "height_m", "objects"}}}}, "seconds": ...}`` (per category: the mean over its predicted
  objects, each against the nearest true instance of its type);
* ``DIR/table3.md``: the table in the paper's layout, our numbers first and the
  paper's (their synthetic rooms) in a second block, then the location error per
  category;
* ``DIR/table3.png``: location and height errors per variant and scenario;
* ``DIR/per_category.png``: the location error per category and variant, per scenario;
* ``DIR/predictions.json``: per variant, every task's room, fold, categories,
  predicted and true positions and errors;
* ``DIR/tasks/<fold, model, seed>.json``: each task's result (for ``--resume``).

Synthetic rooms know their people: unless ``--no-oracle``, ILCRF-H and ILCRF are also
run with the rooms' occupants as their humans
(:class:`~ilcrf_pyro.arrangement.evaluation.OracleHumans`), at test only
(``<name>_oracle_test``), in learning too (``<name>_oracle_learning``: the ceiling of the
human term) and in learning only (``<name>_oracle_learning_only``: Theta from the
occupants, the test rooms' humans inferred). They are listed apart and left out of the
ratios. ``--oracle-places SHARE`` adds three rows of each, with a B_h that knows where the
people stay but not who uses what: each room's lattice plus its occupants' candidates,
these holding SHARE of B_h (:func:`~ilcrf_pyro.human_recovery.occupant_places`), the
humans still sampled: at test with Theta learned on the lattices
(``<name>_oracle_places_test``), in learning and at test
(``<name>_oracle_places_learning``), and at test with Theta from the occupants
(``<name>_oracle_learning_places``, against ``<name>_oracle_learning_only``: how much of
what inferring the test humans costs is B_h's).

``--set KEY=VALUE`` (repeatable; any key of a model file, e.g. ``theta_step=expected``)
sets it in every variant, fixed in advance (an ablation, not a choice: ``--tune`` chooses).
``--tune KEY=V1,V2`` (repeatable; any key of a model file, e.g. ``theta_step=sampled,
expected``): the ``--tune-models`` (default ILCRF-H and ILCRF) choose among the product
of the values in each outer fold by nested cross-validation inside its training rooms
(:class:`~ilcrf_pyro.arrangement.evaluation.Tuned`, 3 inner folds); the test rooms only
report. The grid goes to ``"settings"``, every fold's choice and validation errors to
``"selection"`` in ``table3.json`` and a table in ``table3.md``. Without
``--tune-models``, the defaults among the models run. ``--choose-human-terms MODELS``
switches each learned class's human-object factor of those models on or off by the same
nested cross-validation (:class:`~ilcrf_pyro.arrangement.evaluation.HumanTermsChosen`:
per class, its objects' validation location error with every human term on against all
off); each fold's choice and per-class validation errors go to ``"selection"``.

THOR rooms: ``main`` = the living rooms, bedrooms and kitchens; ``apartments`` = the
RoboTHOR apartments. ``--types paper`` arranges the paper's 19 categories;
``all`` every small-object type with at least 20 instances in the rooms.
``--quick``: a few rooms, 2 folds, short chains (under 2 minutes).

``--seeds S1,S2,...``: replicates, one task per (fold, model, seed); a fold's errors are
the mean over the seeds (``per_seed`` in each row of ``table3.json``, a table in
``table3.md``), and the paired tests pair each task's errors averaged over the seeds.
The seeds seed the arrangement chains; with ``--seed-learning`` they seed the learning
chains too (``[learning] seed``), so that a replicate is a whole fit. The folds are cut
with ``--seed`` either way.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter
from itertools import product
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ilcrf_pyro.arrangement.evaluation import (
    SCENARIOS,
    HumanTermsChosen,
    OracleHumans,
    Tuned,
    category_errors,
    cross_validate,
    paired_comparison,
)
from ilcrf_pyro.data import load_thor
from ilcrf_pyro.data.synthetic import OBJECT_CATEGORIES, make_synthetic_rooms
from ilcrf_pyro.data.thor import THOR_MAIN
from ilcrf_pyro.distributed import (
    SCHEDULER_ENV,
    add_task_options,
    report_failures,
    results_folder,
)
from ilcrf_pyro.human_recovery import occupant_candidates, occupant_places
from ilcrf_pyro.humans import human_candidates
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.plots import save_figure
from ilcrf_pyro.spec import PAPER_VARIANTS, load_model

#: Table 3 of the paper (their synthetic rooms): (location m, height m) per scenario.
PAPER_TABLE3 = {
    "chance": ((2.35, 0.41), (2.31, 0.42)), "obj": ((1.71, 0.13), (2.33, 0.44)),
    "crf": ((1.69, 0.12), (2.17, 0.39)), "ilcrf_h": ((1.48, 0.11), (1.65, 0.12)),
    "human_obj": ((1.44, 0.09), (1.63, 0.11)), "ilcrf_aff": ((1.59, 0.14), (1.60, 0.15)),
    "ilcrf_nsh": ((1.64, 0.15), (1.77, 0.16)), "flcrf": ((1.55, 0.12), (1.63, 0.14)),
    "ilcrf": ((1.33, 0.09), (1.52, 0.10)),
}
MIN_INSTANCES = 20
#: The variants also run with oracle humans on the synthetic rooms.
ORACLE_MODELS = ("ilcrf_h", "ilcrf")
#: Where they are given the occupants, (in learning, at test): at test only, in both,
#: in learning only (:class:`~ilcrf_pyro.arrangement.evaluation.OracleHumans`).
ORACLE_MODES = ((False, True), (True, True), (True, False))
#: The variants that ``--tune`` chooses settings for unless ``--tune-models`` says.
TUNED_MODELS = ("ilcrf_h", "ilcrf")
#: Settings of the full and the quick runs (chains, grids).
#: An empty-room chain costs N^2 P per sweep (psi_oo between all N objects, P candidates
#: each), so the full run uses a 0.2 m placement grid with 4 yaws and 16 sweeps.
FULL = {"num_sweeps": 16, "burn_in": 4, "grid_step": 0.2, "num_yaws": 4,
        "human_grid_step": 0.3}
QUICK = {"num_sweeps": 6, "burn_in": 2, "grid_step": 0.3, "num_yaws": 4,
         "human_grid_step": 0.5, "num_iterations": 2}
QUICK_ROOMS_PER_TYPE = 2


def load_rooms(dataset: str, rooms: str, quick: bool, seed: int) -> tuple[list, dict]:
    """The scenes of the experiment (quick: a few of each type) and, for synthetic rooms,
    ``{scene id: its occupants as candidates}`` (else empty)."""
    if dataset == "synthetic":
        synthetic = make_synthetic_rooms(6 if quick else 40, seed=seed)
        return ([room.scene for room in synthetic],
                {room.scene.id: occupant_candidates(room) for room in synthetic})
    scenes = load_thor(THOR_MAIN if rooms == "main" else ("robothor",))
    if not quick:
        return scenes, {}
    seen: Counter = Counter()
    picked = []
    for scene in scenes:
        if seen[scene.room_type] < QUICK_ROOMS_PER_TYPE:
            picked.append(scene)
            seen[scene.room_type] += 1
    return picked, {}


def evaluated_types(scenes: list, types: str) -> list[str]:
    """The paper's categories, or every type with >= :data:`MIN_INSTANCES` instances."""
    if types == "paper":
        return list(OBJECT_CATEGORIES)
    counts = Counter(obj.category for scene in scenes for obj in scene.objects)
    found = sorted(cat for cat, n in counts.items() if n >= MIN_INSTANCES)
    if not found:
        raise ValueError(f"--types all: no object type has >= {MIN_INSTANCES} instances in the "
                         f"{len(scenes)} rooms (most: {counts.most_common(3)})")
    return found


def run(args: argparse.Namespace) -> dict:
    settings = {**(QUICK if args.quick else FULL), **fixed_settings(args.set)}
    names = args.models.split(",") if args.models else list(PAPER_VARIANTS)
    variants = [load_model(name, **settings) for name in names]
    rooms, occupants = load_rooms(args.dataset, args.rooms, args.quick, args.seed)
    if args.oracle_places is not None and (not occupants or args.no_oracle):
        raise ValueError("--oracle-places needs the synthetic rooms' occupants "
                         "(--dataset synthetic, without --no-oracle)")
    if occupants and not args.no_oracle:
        variants += [OracleHumans(v, occupants, in_learning, at_test)
                     for in_learning, at_test in ORACLE_MODES for v in variants
                     if v.name in ORACLE_MODELS] + (
            [] if args.oracle_places is None else
            places_variants(variants, rooms, occupants, args.oracle_places))
    grid = tune_grid(args.tune)
    run_names = [v.name for v in variants]
    tuned = (args.tune_models.split(",") if args.tune_models
             else [name for name in TUNED_MODELS if name in run_names])
    if grid:
        missing = sorted(set(tuned) - set(run_names))
        if missing or not tuned:
            raise ValueError(f"--tune-models: {', '.join(missing) or 'none of the defaults'} "
                             f"not among the models run ({', '.join(run_names)})")
        variants = [Tuned(v, grid) if v.name in tuned and not is_oracle(v.name) else v
                    for v in variants]
    chosen = args.choose_human_terms.split(",") if args.choose_human_terms else []
    if chosen:
        missing = sorted(set(chosen) - set(run_names))
        if missing:
            raise ValueError(f"--choose-human-terms: {', '.join(missing)} not among the models "
                             f"run ({', '.join(run_names)})")
        if grid and set(chosen) & set(tuned):
            raise ValueError(f"--choose-human-terms and --tune on the same models "
                             f"({', '.join(sorted(set(chosen) & set(tuned)))}): choose one")
        variants = [HumanTermsChosen(v) if v.name in chosen else v for v in variants]
    types = evaluated_types(rooms, args.types)
    folds = 2 if args.quick else args.folds
    seeds = replicate_seeds(args.seeds, args.seed)
    experiment = {"dataset": args.dataset, "rooms": args.rooms, "types": args.types,
                  "num_rooms": len(rooms), "folds": folds, "seed": args.seed,
                  "seeds": seeds, "seed_learning": args.seed_learning,
                  "quick": args.quick, **settings,
                  **({"tune": {"grid": grid, "models": tuned, "inner_folds": Tuned.inner_folds}}
                     if grid else {}),
                  **({"human_terms_chosen": {"models": chosen,
                                             "inner_folds": HumanTermsChosen.inner_folds}}
                     if chosen else {})}
    tasks = results_folder(args.out / "tasks",
                           {**experiment, "models": [v.name for v in variants]},
                           resume=args.resume)
    start = time.perf_counter()
    result = cross_validate(variants, rooms, num_folds=folds, types=types, seed=args.seed,
                            seeds=seeds, seed_learning=args.seed_learning,
                            workers=args.workers, scheduler=args.scheduler,
                            results_dir=tasks, resume=args.resume, progress=not args.quick)
    seconds = time.perf_counter() - start
    table = result["table"]
    paired = (paired_comparison(result["predictions"], "ilcrf")
              if "ilcrf" in result["predictions"] else {})
    summary = {**table, "ratios": ratios(table), "paired": paired,
               "per_category": per_category(result["predictions"]), "seconds": round(seconds, 1),
               "settings": {**experiment, "workers": args.workers,
                            "scheduler": args.scheduler or os.environ.get(SCHEDULER_ENV)},
               "variants": {v.name: variant_settings(v) for v in variants},
               "folds": result["folds"], "categories": result["categories"],
               "selection": result["selection"], "failures": result["failures"]}
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "table3.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "table3.md", markdown(summary))
    atomic_write_text(out / "predictions.json", json.dumps(result["predictions"]) + "\n")
    save_figure(figure(table), out / "table3.png")
    save_figure(category_figure(summary["per_category"]), out / "per_category.png")
    return summary


def places_variants(variants: list, rooms: list, occupants: dict,
                    share: float) -> list[OracleHumans]:
    """The ``--oracle-places`` rows of each variant of :data:`ORACLE_MODELS` (module
    docstring): the places on the lattice of its learning and of its test chains."""
    rows = []
    for v in variants:
        if v.name not in ORACLE_MODELS:
            continue
        test = room_places(rooms, occupants, share, v.arrangement.human_grid_step,
                           v.arrangement.human_num_yaws, v.seat_yaws)
        learning = room_places(rooms, occupants, share, v.learning.grid_step,
                               v.learning.num_yaws, v.seat_yaws)
        rows += [OracleHumans(v, test, False, label="places_test"),
                 OracleHumans(v, learning, True, test_humans=test, label="places_learning"),
                 OracleHumans(v, occupants, True, test_humans=test, label="learning_places")]
    return rows


def room_places(rooms: list, occupants: dict, share: float, grid_step: float,
                num_yaws: int, seat_yaws: str) -> dict:
    """``{room id: occupant_places}`` on each room's lattice of that step and yaws."""
    return {room.id: occupant_places(human_candidates(room, grid_step, num_yaws,
                                                      seat_yaws=seat_yaws),
                                     occupants[room.id], share) for room in rooms}


def replicate_seeds(text: str | None, seed: int) -> list[int]:
    """The seeds of ``--seeds`` (comma-separated integers), or ``[seed]``."""
    if text is None:
        return [seed]
    try:
        seeds = [int(value) for value in text.split(",")]
    except ValueError:
        raise ValueError(f"--seeds must be comma-separated integers, got {text!r}") from None
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds must be distinct, got {text!r}")
    return seeds


def variant_settings(variant) -> dict:
    """Every setting of a row's model (:meth:`ModelSpec.to_dict`): for a tuned row the
    settings before the choice (``selection`` holds what each fold chose), for an oracle
    row also where the occupants stood in for the humans."""
    base = variant.variant if isinstance(variant, (Tuned, HumanTermsChosen)) else variant
    spec = base.spec if isinstance(base, OracleHumans) else base
    out = spec.to_dict()
    if isinstance(base, OracleHumans):
        out["oracle_humans"] = {"in_learning": base.in_learning, "at_test": base.at_test}
    return out


def fixed_settings(options: list[str] | None) -> dict:
    """The settings of ``--set KEY=VALUE ...`` (each value read as JSON, else a string)."""
    return {key: _value(text) for key, text in _key_options("--set", "KEY=VALUE", options)}


def tune_grid(options: list[str] | None) -> list[dict]:
    """The candidate settings of ``--tune KEY=V1,V2 ...``: the product of the values (each
    read as JSON, else as a string); empty without ``--tune``."""
    pairs = _key_options("--tune", "KEY=V1,V2", options)
    if not pairs:
        return []
    keys = [key for key, _ in pairs]
    values = [[_value(text) for text in listed.split(",")] for _, listed in pairs]
    return [dict(zip(keys, combination, strict=True)) for combination in product(*values)]


def _key_options(flag: str, form: str, options: list[str] | None) -> list[tuple[str, str]]:
    """``(key, text)`` of each ``KEY=TEXT`` of a repeatable option, each key once."""
    pairs: dict[str, str] = {}
    for option in options or []:
        key, sep, text = option.partition("=")
        if not sep or not key or not text:
            raise ValueError(f"{flag}: expected {form}, got {option!r}")
        if key in pairs:
            raise ValueError(f"{flag}: {key!r} given twice")
        pairs[key] = text
    return list(pairs.items())


def _value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return text


def is_oracle(name: str) -> bool:
    """Whether a table row is a variant with oracle humans."""
    return "_oracle_" in name


def ratios(table: dict) -> dict:
    """ILCRF / Chance and ILCRF vs the best non-human baseline, per scenario (if present);
    the lowest errors among the variants without oracle humans."""
    out = {}
    for scenario, rows in table.items():
        rows = {n: r for n, r in rows.items() if r["location_m"] is not None
                and not is_oracle(n)}
        if "ilcrf" not in rows:
            continue
        ilcrf = rows["ilcrf"]["location_m"]
        entry = {}
        if "chance" in rows:
            entry["ilcrf_over_chance"] = ilcrf / rows["chance"]["location_m"]
        others = [rows[n]["location_m"] for n in ("obj", "crf") if n in rows]
        if others:
            entry["gain_over_best_non_human"] = 1.0 - ilcrf / min(others)
        best = min(rows, key=lambda n: rows[n]["location_m"])
        entry["lowest_location"] = best
        entry["lowest_height"] = min(rows, key=lambda n: rows[n]["height_m"])
        out[scenario] = entry
    return out


def per_category(predictions: dict) -> dict:
    """``{scenario: {model: {category: {"location_m", "height_m", "objects"}}}}``: each
    model's errors per category, the mean over its predicted objects
    (:func:`~ilcrf_pyro.arrangement.evaluation.category_errors`)."""
    out: dict = {}
    for scenario in SCENARIOS:
        for name, rows in predictions.items():
            errors = category_errors([row for row in rows if row["scenario"] == scenario])
            out.setdefault(scenario, {})[name] = {
                cat: {"location_m": location / count, "height_m": height / count,
                      "objects": count}
                for cat, (location, height, count) in sorted(errors.items())}
    return out


def category_markdown(rows: dict) -> list[str]:
    """The location error per category (rows) and model (columns), per scenario."""
    lines = []
    for scenario, models in rows.items():
        names = list(models)
        categories = sorted({cat for errors in models.values() for cat in errors})
        if not categories:
            continue
        lines += [f"## Location error (m) per category, {scenario.replace('_', ' ')}", "",
                  "Mean over the category's predicted objects (objects in brackets).", "",
                  "| category | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        for cat in categories:
            cells = [f"{models[n][cat]['location_m']:.2f}" if cat in models[n] else "n/a"
                     for n in names]
            count = next(models[n][cat]["objects"] for n in names if cat in models[n])
            lines.append(f"| {cat} ({count}) | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def markdown(summary: dict) -> str:
    s = summary["settings"]
    lines = [f"# Table 3: arrangement ({s['dataset']}, {s['rooms']} rooms, {s['num_rooms']} "
             f"rooms, {s['folds']}-fold CV, types: {s['types']})", "",
             "Location error (m) / height error (m), mean +- std over folds.", "",
             "| model | partially filled | empty |", "|---|---|---|"]
    names = sorted(summary["partially_filled"], key=is_oracle)  # oracle rows last
    for k, name in enumerate(names):
        if is_oracle(name) and (k == 0 or not is_oracle(names[k - 1])):
            lines.append("| *with the rooms' occupants as the humans (oracle):* | | |")
        cells = []
        for scenario in SCENARIOS:
            r = {k: ("n/a" if v is None else f"{v:.2f}")
                 for k, v in summary[scenario][name].items()
                 if k not in ("per_fold", "per_seed")}
            cells.append(f"{r['location_m']} +- {r['location_std']} / "
                         f"{r['height_m']} +- {r['height_std']}")
        lines.append(f"| {name} | {cells[0]} | {cells[1]} |")
    lines += seed_markdown(summary)
    lines += ["", "Ratios (ours): " + json.dumps(
        {k: {a: (round(b, 3) if isinstance(b, float) else b) for a, b in v.items()}
         for k, v in summary["ratios"].items()}), "",
        *paired_markdown(summary.get("paired", {})),
        *selection_markdown(summary.get("selection", {})),
        "## The paper's Table 3 (their synthetic rooms, for side-by-side reading)", "",
        "| model | partially filled | empty |", "|---|---|---|"]
    for name, (partial, empty) in PAPER_TABLE3.items():
        lines.append(f"| {name} | {partial[0]:.2f} / {partial[1]:.2f} | "
                     f"{empty[0]:.2f} / {empty[1]:.2f} |")
    lines += ["", *category_markdown(summary.get("per_category", {})),
              f"Run time: {summary['seconds']} s."]
    return "\n".join(lines) + "\n"


def seed_markdown(summary: dict) -> list[str]:
    """With several seeds, each variant's location error per seed (a replicate)."""
    seeds, learned = summary["settings"]["seeds"], summary["settings"]["seed_learning"]
    if len(seeds) < 2:
        return []
    lines = ["", f"## Per seed ({'chains and learning' if learned else 'chains'} seeded; "
             "location m, partially filled / empty, mean over folds)", "",
             "| model | " + " | ".join(str(s) for s in seeds) + " |",
             "|---|" + "---|" * len(seeds)]
    for name in summary["partially_filled"]:
        cells = []
        for k in range(len(seeds)):  # per_seed rows are [location, height]
            values = [summary[scenario][name]["per_seed"][k][0] for scenario in SCENARIOS]
            cells.append(" / ".join("n/a" if v is None else f"{v:.2f}" for v in values))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def paired_markdown(paired: dict) -> list[str]:
    """The paired comparisons of ILCRF against each variant, as markdown lines."""
    if not paired:
        return []
    lines = ["## ILCRF against each variant, task by task", "",
             "Other minus ILCRF (m; positive: ILCRF lower), two-sided Wilcoxon signed-rank "
             "p over the tasks and the p of a paired bootstrap over the rooms (a room's "
             "tasks resampled together), share of tasks where ILCRF's location error is "
             "lower.", "",
             "| variant | scenario | tasks | rooms | location diff | p | rooms p | height diff "
             "| p | rooms p | ILCRF lower |", "|---|---|---|---|---|---|---|---|---|---|---|"]

    def cell(value, spec: str = ".3f") -> str:
        return "n/a" if value is None else format(value, spec)

    for scenario, rows in paired.items():
        for name, row in rows.items():
            lines.append(f"| {name} | {scenario.replace('_', ' ')} | {row['n']} | "
                         f"{row['num_rooms']} | {cell(row['mean_diff_location'])} | "
                         f"{cell(row['p_location'], '.2g')} | "
                         f"{cell(row['p_location_rooms'], '.2g')} | "
                         f"{cell(row['mean_diff_height'])} | {cell(row['p_height'], '.2g')} | "
                         f"{cell(row['p_height_rooms'], '.2g')} | "
                         f"{cell(row['reference_better_location'])} |")
    return [*lines, ""]


def selection_markdown(selection: dict) -> list[str]:
    """The settings each tuned variant chose per outer fold, with the validation errors."""
    if not selection:
        return []
    lines = ["## Settings chosen on validation folds (inside each fold's training rooms)", "",
             "| variant | fold | chosen | validation location (m) per candidate |",
             "|---|---|---|---|"]
    for name, choices in selection.items():
        for choice in choices:
            validation = choice["validation"]
            scores = "; ".join(  # Tuned: per candidate; HumanTermsChosen: per class on / off
                f"{json.dumps(c['settings'])}: {c['location_m']:.3f}" for c in validation
            ) if isinstance(validation, list) else "; ".join(
                f"{cls} on {r['on']:.3f} / off {r['off']:.3f} ({r['objects']} objects)"
                for cls, r in validation.items())
            lines.append(f"| {name} | {choice['fold']} | {json.dumps(choice['chosen'])} | "
                         f"{scores} |")
    return [*lines, ""]


def figure(table: dict):
    names = list(table["partially_filled"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    x = np.arange(len(names))
    for ax, metric, label in ((axes[0], "location", "location error (m)"),
                              (axes[1], "height", "height error (m)")):
        for k, scenario in enumerate(SCENARIOS):
            rows = table[scenario]
            value = [np.nan if rows[n][f"{metric}_m"] is None else rows[n][f"{metric}_m"]
                     for n in names]
            spread = [np.nan if rows[n][f"{metric}_std"] is None else rows[n][f"{metric}_std"]
                      for n in names]
            ax.bar(x + (k - 0.5) * 0.38, value, 0.38, yerr=spread, capsize=2,
                   label=scenario.replace("_", " "))
        ax.set_xticks(x, names, rotation=45, ha="right")
        ax.set_ylabel(label)
    axes[0].legend()
    fig.suptitle("Arrangement errors per variant (mean and std over folds)")
    return fig


def category_figure(rows: dict):
    """Heatmaps of the location error per category (rows) and model (columns), one per
    scenario, each cell annotated (m); a category a model did not place is blank."""
    fig, axes = plt.subplots(1, len(rows), figsize=(6.5 * len(rows), 7.5), squeeze=False)
    top = max([e["location_m"] for models in rows.values() for errors in models.values()
               for e in errors.values()], default=1.0)
    for ax, (scenario, models) in zip(axes[0], rows.items(), strict=True):
        names = list(models)
        categories = sorted({cat for errors in models.values() for cat in errors})
        grid = np.array([[models[n][cat]["location_m"] if cat in models[n] else np.nan
                          for n in names] for cat in categories]).reshape(len(categories),
                                                                          len(names))
        image = ax.imshow(grid, cmap="viridis_r", vmin=0.0, vmax=top, aspect="auto")
        for (r, c), value in np.ndenumerate(grid):
            if np.isfinite(value):
                ax.text(c, r, f"{value:.2f}", ha="center", va="center", fontsize=6,
                        color="white" if value > 0.5 * top else "black")
        ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
        ax.set_yticks(range(len(categories)), categories, fontsize=8)
        ax.set_title(scenario.replace("_", " "))
        fig.colorbar(image, ax=ax, shrink=0.6, label="location error (m)")
    fig.suptitle("Location error per category (mean over the category's objects)")
    fig.tight_layout()
    return fig


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", choices=("thor", "synthetic"), required=True)
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--models", default=None, help="comma-separated variant names")
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--rooms", choices=("main", "apartments"), default="main")
    parser.add_argument("--types", choices=("paper", "all"), default="paper")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the folds and (without --seeds) of the chains")
    parser.add_argument("--seeds", default=None, metavar="S1,S2,...",
                        help="replicates: one task per seed of the chains (default: --seed); "
                             "a fold's errors are averaged over them, and the paired tests "
                             "pair each task's mean over the seeds")
    parser.add_argument("--seed-learning", action="store_true",
                        help="each seed of --seeds also seeds the learning ([learning] seed)")
    parser.add_argument("--quick", action="store_true", help="few rooms, short chains")
    parser.add_argument("--no-oracle", action="store_true",
                        help="synthetic: skip the rows with the occupants as the humans")
    parser.add_argument("--oracle-places", type=float, default=None, metavar="SHARE",
                        help="synthetic: also run ILCRF-H and ILCRF with B_h putting SHARE "
                             "(in (0, 1)) on the occupants' places, the humans sampled")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="set KEY in every variant (repeatable)")
    parser.add_argument("--tune", action="append", metavar="KEY=V1,V2",
                        help="choose KEY among the values on validation folds (repeatable)")
    parser.add_argument("--tune-models", default=None,
                        help="comma-separated variants that --tune applies to "
                             f"(default: {','.join(TUNED_MODELS)})")
    parser.add_argument("--choose-human-terms", default=None, metavar="MODELS",
                        help="comma-separated variants (with humans) whose classes' human "
                             "terms are switched on or off per class on validation folds")
    add_task_options(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = run(args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(markdown(summary))
    return report_failures(summary["failures"])


if __name__ == "__main__":
    sys.exit(main())
