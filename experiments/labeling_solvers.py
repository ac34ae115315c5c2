"""The Cornell home context row trained with BP + ICM or a relaxation (QPBO's roof dual, the
local-polytope LP), decoded with BP + ICM, the rounded LP or the exact integer program.

    python experiments/labeling_solvers.py --out DIR [--training approximate,qpbo[,lp]]
        [--decoders approximate,lp[,mip]] [--loss micro|macro|graph]
        [--solvers bcfw[,one_slack]] [--epsilon 0.01]
        [--C 30] [--edge-C 1] [--epochs 60]
        [--workers N | --serial | --scheduler tcp://HOST:PORT] [--resume] [--quick]

(:mod:`ilcrf_pyro.labeling.cornell_solvers`.) Writes, atomically, ``DIR/solvers.json``
(the dict of :func:`~ilcrf_pyro.labeling.cornell_solvers.solver_comparison`, per-fold
validation scores and the chosen pair included) and ``DIR/solvers.md`` (the rows, the
choices, the paired tests against the first pair). Each finished (fold, training solver,
optimiser) task is written to ``DIR/tasks/`` (``--resume`` reruns only the missing ones).
``--quick``: one fold, two inner folds, 1 pass.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from ilcrf_pyro.data.cornell import load_cornell
from ilcrf_pyro.distributed import add_task_options, report_failures, results_folder
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.labeling.cornell_solvers import DECODERS, DEFAULTS, TRAINING, solver_comparison
from ilcrf_pyro.labeling.crf import LOSSES, SOLVERS
from ilcrf_pyro.labeling.metrics import MEASURES

QUICK = {"folds": [0], "inner_folds": 2, "epochs": 1}


def markdown(result: dict) -> str:
    """The rows (micro / macro P / macro R, +- the standard error over folds), the
    choices and the paired tests."""
    s = result["settings"]
    lines = ["# Cornell home context: training and decoding solvers", "",
             f"C = {s['C']}, edge_C = {s['edge_C']}, at most {s['epochs']} passes per fit, "
             f"{s['loss']} loss, optimisers {', '.join(s['solvers'])} (one-slack stop "
             f"epsilon = {s['epsilon']}), "
             f"folds {s['folds']}; the pair is chosen per fold on {s['inner_folds']} inner "
             "folds of the training scenes.", "",
             "| training / decoding | micro | macro P | macro R |", "|---|---|---|---|"]
    for name, row in result["rows"].items():
        cells = [f"{row[m]:.2f} +- {row['fold_se'][m]:.2f}" if row["fold_se"][m] is not None
                 else f"{row[m]:.2f}" for m in MEASURES]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("")
    for pick in result["selection"]:
        scores = ", ".join(f"{k} {v:.2f}" for k, v in pick["validation_micro"].items())
        lines.append(f"- fold {pick['fold']}: chose {pick['chosen']} (validation micro: "
                     f"{scores})")
    for name, test in result["paired"].items():
        diff, boot = test["difference"], test["bootstrap"]
        lines.append(f"- {name.replace('_vs_', ' vs ')}: "
                     + ", ".join(f"{m} {diff[m]:+.2f} (bootstrap p {boot[m]['p']:.3f})"
                                 for m in MEASURES)
                     + f"; McNemar p {test['mcnemar']['p']:.2g}")
    for fit, seconds in result["seconds"].items():
        lines.append(f"- training with {fit}: {seconds} s per fold task, "
                     f"{result['iterations'][fit]} passes in the final fits")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--cornell-root", type=Path, default=None,
                        help="Cornell data folder (default: $ILCRF_CORNELL_ROOT or ../shared)")
    parser.add_argument("--training", default=",".join(DEFAULTS["training"]),
                        help=f"training solvers, comma-separated, from {','.join(TRAINING)}")
    parser.add_argument("--decoders", default=",".join(DEFAULTS["decoders"]),
                        help=f"decoders, comma-separated, from {','.join(DECODERS)} (mip: the "
                             "exact MAP, seconds per scene)")
    parser.add_argument("--loss", default=DEFAULTS["loss"], choices=LOSSES,
                        help="Hamming loss of training: per segment (micro), per class "
                             "(macro) or per scene (graph, Koppula et al.'s)")
    parser.add_argument("--solvers", default=",".join(DEFAULTS["solvers"]),
                        help=f"optimisers of the structured hinge, comma-separated, from "
                             f"{','.join(SOLVERS)} (one_slack: svm-struct's cutting plane)")
    parser.add_argument("--epsilon", type=float, default=DEFAULTS["epsilon"],
                        help="one_slack's stop: duality gap below C * epsilon")
    parser.add_argument("--C", type=float, default=DEFAULTS["C"])
    parser.add_argument("--edge-C", type=float, default=DEFAULTS["edge_C"])
    parser.add_argument("--epochs", type=int, default=DEFAULTS["epochs"],
                        help="labeler passes of every fit (one_slack: at most)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1,
                        help="torch intra-op threads of each task")
    parser.add_argument("--quick", action="store_true", help="small settings for tests")
    add_task_options(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    args.out.mkdir(parents=True, exist_ok=True)
    settings = {"C": args.C, "edge_C": args.edge_C, "epochs": args.epochs,
                "inner_folds": DEFAULTS["inner_folds"], "folds": None,
                "training": [t for t in args.training.split(",") if t],
                "decoders": [d for d in args.decoders.split(",") if d], "loss": args.loss,
                "solvers": [o for o in args.solvers.split(",") if o], "epsilon": args.epsilon}
    if args.quick:
        settings.update(QUICK)
    try:
        dataset = load_cornell("home", args.cornell_root)
        tasks = results_folder(args.out / "tasks", {**settings, "seed": args.seed},
                               resume=args.resume)
        result = solver_comparison(dataset, **settings, seed=args.seed,
                                   threads=max(1, args.threads), workers=args.workers,
                                   scheduler=args.scheduler, results_dir=tasks,
                                   resume=args.resume, progress=not args.quick)
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    result["quick"] = args.quick
    atomic_write_text(args.out / "solvers.json", json.dumps(result, indent=1) + "\n")
    text = markdown(result)
    atomic_write_text(args.out / "solvers.md", text)
    print(text)
    return report_failures(result["failures"])


if __name__ == "__main__":
    sys.exit(main())
