"""Table 2: scene labeling with and without context (Section 6.1, Algorithm 1).

    python experiments/labeling.py --dataset cornell --room home|office|both --out DIR [--quick]
    python experiments/labeling.py --dataset thor --out DIR [--quick] [--seed S]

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

``thor``: AI2-THOR rooms sampled into point clouds, human context from Algorithm 1
(:func:`ilcrf_pyro.labeling.thor_evaluation.thor_labeling_cv`): ``DIR/table2_thor.json``,
``DIR/table2_thor.md``, ``DIR/confusion_thor_ilcrf.png`` and
``DIR/confusion_thor_appearance_context.png``.

``--quick``: Cornell: two folds, few labeler passes; THOR: 12 rooms, 2 folds, short
chains (each well under a minute). ``--threads`` sets torch's intra-op threads (default
1: the labeler's tensors are small, and extra threads only contend with each other).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from ilcrf_pyro.data.cornell import ROOMS, load_cornell
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.labeling import cornell_evaluation, thor_evaluation
from ilcrf_pyro.labeling.metrics import MEASURES
from ilcrf_pyro.plots import save_confusion

QUICK_CORNELL_FOLDS = (0, 1)


def run_cornell(rooms: list[str], out: Path, quick: bool, seed: int, root: Path | None) -> dict:
    """Cross-validate each room, write the files, return the merged ``table2.json`` dict."""
    table_path = out / "table2.json"
    table = json.loads(table_path.read_text()) if table_path.is_file() else {}
    for room in rooms:
        dataset = load_cornell(room, root)
        result = cornell_evaluation.cornell_cv(
            dataset, seed=seed, progress=not quick,
            epochs=cornell_evaluation.QUICK_EPOCHS if quick else None,
            folds=QUICK_CORNELL_FOLDS if quick else None)
        result["quick"] = quick
        atomic_write_text(out / f"cornell_{room}.json", json.dumps(result, indent=1) + "\n")
        entry = {}
        for row, values in result["rows"].items():
            entry[row] = None if values is None else {m: round(values[m], 2) for m in MEASURES}
        for row, reason in result.get("rows_reason", {}).items():
            entry[f"{row}_reason"] = reason
        entry["seconds"] = round(sum(v["seconds"] for v in result["rows"].values() if v), 1)
        table[room] = entry
        best = "context" if result["rows"].get("context") else "node_only"
        save_confusion(result["rows"][best]["confusion"], result["class_names"],
                       out / f"confusion_{room}.png",
                       title=f"Cornell {room}: {best.replace('_', ' ')} "
                             f"({result['rows'][best]['micro']:.1f}% micro)")
    atomic_write_text(table_path, json.dumps(table, indent=2) + "\n")
    atomic_write_text(out / "table2.md", cornell_markdown(table))
    return table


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
            cells += [f"{values[m]:.2f}" for m in MEASURES] if values else ["n/a"] * 3
        lines.append(f"| ours: {row} | " + " | ".join(cells) + " |")
    for row, label in (("majority", "majority class"), ("node_only", "SVM node only"),
                       ("context", "SVM MRF parsimonious (Koppula et al.)"),
                       ("ilcrf", "ILCRF (paper)")):
        cells = []
        for room in rooms:
            cells += [f"{v:.2f}" for v in cornell_evaluation.published(room, row)]
        lines.append(f"| published: {label} | " + " | ".join(cells) + " |")
    for room in rooms:
        reason = table[room].get("context_reason")
        if reason:
            lines += ["", f"{room} context: n/a, {reason}."]
    return "\n".join(lines) + "\n"


def run_thor(out: Path, quick: bool, seed: int) -> dict:
    """THOR Table 2 rows (human context), written to ``out``."""
    settings = thor_evaluation.QUICK if quick else None
    folds = thor_evaluation.QUICK_FOLDS if quick else 4
    start = time.perf_counter()
    result = thor_evaluation.thor_labeling_cv(thor_evaluation.main_thor_rooms(),
                                              num_folds=folds, seed=seed, settings=settings,
                                              progress=not quick)
    result["quick"] = quick
    result["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_text(out / "table2_thor.json", json.dumps(result, indent=1) + "\n")
    atomic_write_text(out / "table2_thor.md", thor_evaluation.format_thor_table(result))
    for row in ("ilcrf", "appearance_context"):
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
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--quick", action="store_true", help="small settings for tests")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        if args.dataset == "cornell":
            rooms = list(ROOMS) if args.room == "both" else [args.room]
            print(cornell_markdown(run_cornell(rooms, args.out, args.quick, args.seed,
                                               args.cornell_root)))
        else:
            print(thor_evaluation.format_thor_table(run_thor(args.out, args.quick, args.seed)))
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
