"""Table 2: scene labeling with and without context (Section 6.1, Algorithm 1).

    python experiments/labeling.py --dataset cornell --room home|office|both --out DIR
        [--repeats R [--repeat-rows majority,node_only]]
        [--workers N | --serial | --scheduler tcp://HOST:PORT] [--resume] [--quick]
    python experiments/labeling.py --dataset thor --out DIR [--set KEY=VALUE ...]
        [--workers N | --serial | --scheduler tcp://HOST:PORT] [--resume] [--quick] [--seed S]

``cornell``: the real Cornell RGB-D segment features, 4-fold cross-validation by scene
(the original folds for home), 17 classes
(:func:`ilcrf_pyro.labeling.cornell_evaluation.cornell_cv`). Writes, atomically:

* ``DIR/table2.json``: ``{"home": {"node_only": {"micro", "macro_precision",
  "macro_recall"}, "context": {...}, "majority": {...}, "node_only_raw": {...}},
  "office": {..., "context": null, "context_reason": "..."}}`` (percent); rooms already
  in an existing ``table2.json`` are kept, so ``--room home`` then ``--room office`` fill
  one file;
* ``DIR/table2.md``: our rows beside the published ones;
* ``DIR/cornell_<room>.json``: per row the confusion matrix, per-class precision and
  recall, per-fold measures, seconds;
* ``DIR/confusion_<room>.png``: the confusion matrix of the best row (the paper's Fig. 11).

``--repeats R`` (default 0) also cross-validates ``--repeat-rows`` on R shuffled splits by
scene (seeds 0 .. R-1; :func:`ilcrf_pyro.labeling.cornell_evaluation.repeated_cv`, each
split's settings chosen on its own inner folds): the office has no original split, and
its contiguous folds keep runs of neighbouring scenes together. It writes
``DIR/cornell_<room>_repeated.json``, ``DIR/splits_<room>.png`` and a ``"repeated"`` entry
per room in ``table2.json`` (mean, sd, min and max over the splits; how many shuffled
splits score above the fixed split's row and at least the published row).

``thor``: AI2-THOR rooms sampled into point clouds, human context from Algorithm 1
(:func:`ilcrf_pyro.labeling.thor_evaluation.thor_labeling_cv`): ``DIR/table2_thor.json``,
``DIR/table2_thor.md``, ``DIR/confusion_thor_ilcrf.png`` and
``DIR/confusion_thor_appearance_context.png``. ``--set KEY=VALUE`` (repeatable) sets a
key of :data:`~ilcrf_pyro.labeling.thor_evaluation.DEFAULTS` for every fold, e.g.
``sitting_share=0.8`` (B_h's mass on sitting humans while the affordances are learned);
it is an ablation fixed in advance, recorded with the settings in ``table2_thor.json``.

Tasks, as in ``experiments/arrangement.py``: Cornell's (room, fold, row) and THOR's folds
(each computing all rows of its fold, which share its affordances and Algorithm 1
features) run on a Dask ``LocalCluster`` of ``--workers`` processes (default: one per
core), the existing cluster of ``--scheduler`` (default: ``$DASK_SCHEDULER_ADDRESS``), or
in this process with ``--serial`` (= ``--workers 1``); the same seed gives the same
numbers on each. Every finished task is written to ``DIR/tasks/cornell_<room>/`` or
``DIR/tasks/thor/`` at once; ``--resume`` reruns only the tasks not there (without it
the folder is cleared). A task that raises is printed (one line: its key and error) and
listed under ``"failures"`` (per room in ``table2.json``); the others go on, its fold is
left out of the pooled measures and the script exits with status 1.

``--quick``: Cornell: two folds, few labeler passes; THOR: 12 rooms, 2 folds, short
chains (each well under a minute). ``--threads`` sets torch's intra-op threads of each
task (default 1: the labeler's tensors are small, and extra threads only contend with
each other).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from ilcrf_pyro.data.cornell import ROOMS, load_cornell
from ilcrf_pyro.data.thor import main_thor_rooms
from ilcrf_pyro.distributed import add_task_options, report_failures, results_folder
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.labeling import cornell_evaluation, thor_evaluation
from ilcrf_pyro.labeling.metrics import MEASURES
from ilcrf_pyro.plots import save_confusion, save_split_spread

sys.path.insert(0, str(Path(__file__).resolve().parent))
from arrangement import fixed_settings

QUICK_CORNELL_FOLDS = (0, 1)
QUICK = cornell_evaluation.QUICK_GRIDS


def run_cornell(rooms: list[str], args: argparse.Namespace) -> dict:
    """Cross-validate each room, write the files, return the merged ``table2.json`` dict."""
    out = args.out
    table_path = out / "table2.json"
    table = json.loads(table_path.read_text()) if table_path.is_file() else {}
    for room in rooms:
        dataset = load_cornell(room, args.cornell_root)
        epochs = cornell_evaluation.QUICK_EPOCHS if args.quick else None
        folds = QUICK_CORNELL_FOLDS if args.quick else None
        grids = ({"C_grid": QUICK["C"], "edge_C_grid": QUICK["edge_C"],
                  "inner_folds": QUICK["inner_folds"]} if args.quick else {})
        tasks = results_folder(out / "tasks" / f"cornell_{room}",
                               {"room": room, "quick": args.quick, "seed": args.seed,
                                "epochs": epochs, "folds": folds, **grids},
                               resume=args.resume)
        result = cornell_evaluation.cornell_cv(
            dataset, seed=args.seed, progress=not args.quick, epochs=epochs, folds=folds,
            threads=args.threads, **grids, **_task_options(args, tasks))
        result["quick"] = args.quick
        atomic_write_text(out / f"cornell_{room}.json", json.dumps(result, indent=1) + "\n")
        entry = {}
        for row, values in result["rows"].items():
            entry[row] = None if values is None else {
                **{m: round(values[m], 2) for m in MEASURES},
                "fold_se": {m: None if se is None else round(se, 2)
                            for m, se in values["fold_se"].items()},
                "selection": values["selection"]}
        entry["paired"] = {name: {"difference": {m: round(v, 2) for m, v in
                                                 test["difference"].items()},
                                  "p_mcnemar": test["mcnemar"]["p"],
                                  "p_bootstrap": {m: b["p"]
                                                  for m, b in test["bootstrap"].items()}}
                           for name, test in result["paired"].items()}
        entry["settings"] = {key: result["settings"][key]
                             for key in ("C_grid", "edge_C_grid", "inner_folds", "selected_by",
                                         "fold_scheme")}
        for row, reason in result.get("rows_reason", {}).items():
            entry[f"{row}_reason"] = reason
        entry["seconds"] = round(sum(v["seconds"] for v in result["rows"].values() if v), 1)
        if result["failures"]:
            entry["failures"] = result["failures"]
        if args.repeats:
            entry["repeated"] = run_repeated(dataset, result, args, epochs=epochs,
                                             folds=folds, grids=grids)
        table[room] = entry
        best = next((row for row in ("context", "node_only") if result["rows"].get(row)), None)
        if best is not None:
            save_confusion(result["rows"][best]["confusion"], result["class_names"],
                           out / f"confusion_{room}.png",
                           title=f"Cornell {room}: {best.replace('_', ' ')} "
                                 f"({result['rows'][best]['micro']:.1f}% micro)")
    atomic_write_text(table_path, json.dumps(table, indent=2) + "\n")
    atomic_write_text(out / "table2.md", cornell_markdown(table))
    return table


def run_repeated(dataset, fixed: dict, args: argparse.Namespace, *, epochs, folds,
                 grids: dict) -> dict:
    """``--repeats``: the rows on shuffled splits of ``dataset`` (written to
    ``cornell_<room>_repeated.json`` and ``splits_<room>.png``); returns the compact
    ``"repeated"`` entry of ``table2.json``, set beside ``fixed``, the
    :func:`~ilcrf_pyro.labeling.cornell_evaluation.cornell_cv` result of the fixed split."""
    room, out = dataset.room, args.out
    tasks = results_folder(out / "tasks" / f"cornell_{room}_shuffled",
                           {"room": room, "quick": args.quick, "seed": args.seed,
                            "epochs": epochs, "folds": folds, "repeats": args.repeats,
                            "rows": args.repeat_rows, **grids},
                           resume=args.resume)
    result = cornell_evaluation.repeated_cv(
        dataset, repeats=args.repeats, rows=args.repeat_rows, seed=args.seed,
        progress=not args.quick, epochs=epochs, folds=folds, threads=args.threads, **grids,
        **_task_options(args, tasks))
    result["quick"] = args.quick
    atomic_write_text(out / f"cornell_{room}_repeated.json", json.dumps(result, indent=1) + "\n")
    published = {row: dict(zip(MEASURES, cornell_evaluation.published(room, row), strict=True))
                 for row in args.repeat_rows if row in cornell_evaluation.PAPER_ROWS}
    compact = {"repeats": args.repeats, "fold_scheme": "shuffled:<seed>", "rows": {}}
    for row, spread in result["rows"].items():
        if spread is None:
            compact["rows"][row] = None
            continue
        scores = [split["rows"][row] for split in result["splits"] if split["rows"][row]]
        fixed_row, paper = fixed["rows"].get(row), published.get(row)
        compact["rows"][row] = {
            **{stat: {m: None if spread[stat][m] is None else round(spread[stat][m], 2)
                      for m in MEASURES}
               for stat in ("mean", "sd", "min", "max")},
            "num_splits": spread["num_splits"],
            "above_fixed_split": None if fixed_row is None else
            {m: sum(s[m] > fixed_row[m] for s in scores) for m in MEASURES},
            "at_least_published": None if paper is None else
            {m: sum(s[m] >= paper[m] for s in scores) for m in MEASURES}}
    if result["failures"]:
        compact["failures"] = result["failures"]
    if any(spread is not None for spread in result["rows"].values()):
        save_split_spread(result, out / f"splits_{room}.png",
                          fixed={row: fixed["rows"][row] for row in args.repeat_rows
                                 if fixed["rows"].get(row)},
                          fixed_label=fixed["settings"]["fold_scheme"] + " folds",
                          published={row: [paper[m] for m in MEASURES]
                                     for row, paper in published.items()})
    return compact


def _task_options(args: argparse.Namespace, results_dir: Path) -> dict:
    """Where the tasks run and are written (the ``run_tasks`` arguments of the flags)."""
    return {"workers": args.workers, "scheduler": args.scheduler, "results_dir": results_dir,
            "resume": args.resume}


def cornell_markdown(table: dict) -> str:
    """Our rows and the published ones, micro / macro P / macro R per room (percent)."""
    rooms = [room for room in ("office", "home") if room in table]
    head = "| row | " + " | ".join(f"{r} micro | {r} macro P | {r} macro R" for r in rooms)
    lines = ["# Table 2 on the Cornell RGB-D features (4-fold CV by scene, 17 classes)", "",
             head + " |", "|---|" + "---|" * 3 * len(rooms)]
    for row in cornell_evaluation.ROWS:
        cells = []
        for room in rooms:
            values = table[room].get(row)
            cells += [_with_se(values[m], values["fold_se"][m]) for m in MEASURES] \
                if values else ["n/a"] * 3
        lines.append(f"| ours: {row} | " + " | ".join(cells) + " |")
    for row, label in (("majority", "majority class"), ("node_only", "SVM node only"),
                       ("context", "SVM MRF parsimonious (Koppula et al.)"),
                       ("ilcrf", "ILCRF (paper)")):
        cells = []
        for room in rooms:
            cells += [f"{v:.2f}" for v in cornell_evaluation.published(room, row)]
        lines.append(f"| published: {label} | " + " | ".join(cells) + " |")
    lines += ["", "Ours: pooled over the test folds, +- the standard error over the folds. "
              "Settings chosen per fold by nested cross-validation on the training scenes "
              "(micro on the inner validation folds):"]
    for room in rooms:
        for row in cornell_evaluation.ROWS:
            folds = (table[room].get(row) or {}).get("selection", [])
            for name in ("C", "edge_C"):
                picks = [fold[name] for fold in folds if fold and name in fold]
                if picks:
                    lines.append(f"- {room} {row}: {name} per fold "
                                 f"{[pick['chosen'] for pick in picks]} from {picks[0]['grid']}")
    for room in rooms:
        for name, test in table[room].get("paired", {}).items():
            diff, boot = test["difference"], test["p_bootstrap"]
            lines.append(f"- {room} {name.replace('_vs_', ' vs ')}: "
                         + ", ".join(f"{m} {diff[m]:+.2f} (bootstrap p {boot[m]:.3f})"
                                     for m in MEASURES)
                         + f"; McNemar p {test['p_mcnemar']:.2g}")
    for room in rooms:
        repeated = table[room].get("repeated")
        for row, spread in (repeated or {}).get("rows", {}).items():
            if spread is None:
                continue
            lines.append(f"- {room} {row} over {spread['num_splits']} shuffled splits by scene "
                         "(mean +- sd, min to max): "
                         + ", ".join(f"{m} {_with_se(spread['mean'][m], spread['sd'][m])} "
                                     f"({spread['min'][m]:.2f} to {spread['max'][m]:.2f})"
                                     for m in MEASURES)
                         + _split_counts(spread, table[room]["settings"]["fold_scheme"]))
    for room in rooms:
        reason = table[room].get("context_reason")
        if reason:
            lines += ["", f"{room} context: n/a, {reason}."]
        if table[room].get("failures"):
            lines += ["", f"{room}: incomplete, {len(table[room]['failures'])} task(s) failed "
                          "and are left out (see \"failures\")."]
    return "\n".join(lines) + "\n"


def _split_counts(spread: dict, fold_scheme: str) -> str:
    """How many shuffled splits beat the fixed split's row and reach the published one."""
    parts = []
    for key, label in (("above_fixed_split", f"above the {fold_scheme} folds' row"),
                       ("at_least_published", "at least the published row")):
        if spread.get(key) is not None:
            parts.append(f"{label}: " + " / ".join(str(spread[key][m]) for m in MEASURES))
    return ("; shuffled splits " + ", ".join(parts)) if parts else ""


def _with_se(value: float, se: float | None) -> str:
    return f"{value:.2f}" if se is None else f"{value:.2f} +- {se:.2f}"


def run_thor(args: argparse.Namespace) -> dict:
    """THOR Table 2 rows (human context), written to ``args.out``."""
    fixed = fixed_settings(args.set)
    settings = {**(thor_evaluation.QUICK if args.quick else {}), **fixed}
    folds = thor_evaluation.QUICK_FOLDS if args.quick else 4
    tasks = results_folder(args.out / "tasks" / "thor",
                           {"quick": args.quick, "seed": args.seed, "folds": folds,
                            "set": fixed}, resume=args.resume)
    start = time.perf_counter()
    result = thor_evaluation.thor_labeling_cv(main_thor_rooms(),
                                              num_folds=folds, seed=args.seed,
                                              settings=settings, threads=args.threads,
                                              progress=not args.quick,
                                              **_task_options(args, tasks))
    result["quick"] = args.quick
    result["seconds"] = round(time.perf_counter() - start, 1)
    out = args.out
    atomic_write_text(out / "table2_thor.json", json.dumps(result, indent=1) + "\n")
    atomic_write_text(out / "table2_thor.md", thor_evaluation.format_thor_table(result))
    for row in ("ilcrf", "appearance_context"):
        if result["rows"][row] is not None:
            save_confusion(result["confusion"][row], result["classes"],
                           out / f"confusion_thor_{row}.png",
                           title=f"AI2-THOR {row.replace('_', ' + ')} "
                                 f"({result['rows'][row]['micro']:.1f}% micro)")
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", choices=("cornell", "thor"), required=True)
    parser.add_argument("--room", choices=(*ROOMS, "both"), default="both",
                        help="Cornell room(s)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--cornell-root", type=Path, default=None,
                        help="Cornell data folder (default: $ILCRF_CORNELL_ROOT or ../shared)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1,
                        help="torch intra-op threads of each task")
    parser.add_argument("--quick", action="store_true", help="small settings for tests")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="thor: set a key of thor_evaluation.DEFAULTS (repeatable; the "
                             "value read as JSON, else a string), e.g. sitting_share=0.8")
    parser.add_argument("--repeats", type=int, default=0,
                        help="Cornell: also cross-validate --repeat-rows on this many "
                             "shuffled splits by scene (default 0: the fixed split only)")
    parser.add_argument("--repeat-rows", type=_rows, default=list(cornell_evaluation.REPEATED_ROWS),
                        help="comma-separated Cornell rows for --repeats (default "
                             f"{','.join(cornell_evaluation.REPEATED_ROWS)}; from "
                             f"{','.join(cornell_evaluation.ROWS)})")
    add_task_options(parser)
    return parser


def _rows(text: str) -> list[str]:
    rows = [row.strip() for row in text.split(",") if row.strip()]
    unknown = [row for row in rows if row not in cornell_evaluation.ROWS]
    if not rows or unknown:
        raise argparse.ArgumentTypeError(f"unknown rows {unknown or text!r}; choose from "
                                         f"{','.join(cornell_evaluation.ROWS)}")
    return rows


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.threads = max(1, args.threads)
    if args.set and args.dataset != "thor":
        print("error: --set applies to --dataset thor only", file=sys.stderr)
        return 2
    if args.repeats < 0 or (args.repeats and args.dataset != "cornell"):
        print(f"error: --repeats must be >= 0 and applies to --dataset cornell only, got "
              f"{args.repeats} with --dataset {args.dataset}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        if args.dataset == "cornell":
            rooms = list(ROOMS) if args.room == "both" else [args.room]
            table = run_cornell(rooms, args)
            print(cornell_markdown(table))
            failures = [f for room in rooms
                        for f in (table[room].get("failures", [])
                                  + (table[room].get("repeated") or {}).get("failures", []))]
        else:
            result = run_thor(args)
            print(thor_evaluation.format_thor_table(result))
            failures = result["failures"]
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return report_failures(failures)


if __name__ == "__main__":
    sys.exit(main())
