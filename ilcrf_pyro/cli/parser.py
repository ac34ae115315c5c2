"""The argument parser of ``ilcrf`` and its entry point."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence

from ilcrf_pyro.cli.commands import (
    run_arrange,
    run_compare,
    run_data,
    run_fit,
    run_label,
    run_plot,
)
from ilcrf_pyro.cli.common import PLOT_KINDS, UserError
from ilcrf_pyro.cli.demo import DEMO_SIZES, run_demo


# ------------------------------------------------------------------------------ parser
class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line on stderr (exit status 2),
    pointing at ``--help`` instead of printing the usage block."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ilcrf`` (one sub-command per job)."""
    hidden = argparse.SUPPRESS
    parser = _Parser(
        prog="ilcrf", description="ilcrf-pyro: 3D indoor scenes modelled through hidden human "
        "context (Infinite Latent CRFs).")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def common(sub, seed=True):
        sub.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                         help="show tracebacks of errors")
        sub.add_argument("--quiet", action="store_true", help="no progress bars")
        if seed:
            sub.add_argument("--seed", type=_seed, default=0,
                             help="random seed, 0 <= SEED < 2**63 (default: %(default)s)")

    demo = commands.add_parser(
        "demo", help="the main job on the embedded default data",
        description="Learn affordances on synthetic rooms, arrange a held-out room with ILCRF "
        "and the Obj baseline (its objects taken out and put back), label an AI2-THOR room's "
        "point-cloud segments, run a short 3-chain diagnostic, and write to --out: "
        "affordances.png, relations.png, learning_progress.png, learning_traces.png, "
        "arrangement_ilcrf.png, arrangement_obj.png, confusion.png, rooms_top.png, "
        "arranged.glb, arranged_scene.json, model.pt, summary.json and report.md.")
    demo.add_argument("--out", default="ilcrf-demo", help="output folder (default: %(default)s)")
    demo.add_argument("--synthetic", type=_positive_int,
                      help=f"number of synthetic rooms (default: {DEMO_SIZES['synthetic']})")
    demo.add_argument("--label-rooms", type=_positive_int,
                      help="THOR training rooms of the labeling step (default: "
                      f"{DEMO_SIZES['label_rooms']})")
    demo.add_argument("--workers", type=_positive_int, default=2,
                      help="processes of the diagnostic chains (default: %(default)s)")
    demo.add_argument("--iterations", type=_positive_int, help=hidden)
    demo.add_argument("--sweeps", type=_positive_int, help=hidden)
    demo.add_argument("--diag-sweeps", type=_positive_int, help=hidden)
    demo.add_argument("--epochs", type=_positive_int, help=hidden)
    demo.add_argument("--quick", action="store_true",
                      help="small sizes: a check that every step runs (about a minute)")
    common(demo)
    demo.set_defaults(run=run_demo)

    fit = commands.add_parser(
        "fit", help="fit a model variant on rooms; write a model file",
        description="Fit a model variant (a models/*.toml file or its name) on rooms: the "
        "support model, the psi_oo Gaussians and, for variants with humans, the "
        "affordances. The model file is read by 'ilcrf arrange' and 'ilcrf plot'.")
    fit.add_argument("--data", default="synthetic",
                     help="thor, synthetic, a folder of scene JSON files or a JSON file with "
                     "a list of scenes (default: %(default)s)")
    fit.add_argument("--model", default="ilcrf",
                     help="variant file or name, e.g. models/ilcrf.toml (default: %(default)s)")
    fit.add_argument("--out", default="model.pt", help="model file (default: %(default)s)")
    fit.add_argument("--rooms", type=_positive_int,
                     help="number of rooms (synthetic: generated; thor: a balanced subset; "
                     "files: the first N)")
    fit.add_argument("--iterations", type=_positive_int,
                     help="learning iterations (default: the variant's)")
    fit.add_argument("--learn-grid", type=float, help=hidden)
    _device_option(fit, "the learning chains")
    common(fit)
    fit.set_defaults(run=run_fit)

    arr = commands.add_parser(
        "arrange", help="place objects in a scene with a fitted model",
        description="Place the --objects in --scene with a model file from 'ilcrf fit' "
        "(Algorithm 2). Writes the placements and a summary of each placement density "
        "(mass near the answer, entropy, mean, top candidates) as JSON; optionally a GLB "
        "export with the most-sampled humans, a top-view PNG with the placement heatmaps, "
        "and the arranged scene as JSON.")
    arr.add_argument("--model", required=True, help="model file written by 'ilcrf fit'")
    arr.add_argument("--scene", required=True, help="scene JSON file")
    arr.add_argument("--objects", required=True,
                     help="comma-separated categories to place (repeats allowed), "
                     "e.g. laptop,mug")
    arr.add_argument("--out", default="result.json", help="result JSON (default: %(default)s)")
    arr.add_argument("--glb", help="also write a GLB export of the arranged room")
    arr.add_argument("--png", help="also write a top-view PNG with placement heatmaps")
    arr.add_argument("--scene-out", help="also write the arranged scene as JSON")
    arr.add_argument("--sweeps", type=_positive_int,
                     help="Gibbs sweeps (default: the variant's)")
    arr.add_argument("--burn-in", type=int, help=hidden)
    arr.add_argument("--answer",
                     help="how each density becomes the placement: 'mode' (its neighbourhood "
                     "mode) or 'expected_error' (the least expected location + height "
                     "error under it); default: the variant's")
    arr.add_argument("--context-weight", type=float,
                     help="lambda of psi_oo^lambda, the object-object factors' weight against "
                     "the human term (1: the model's product, 0: psi_oo off); default: the "
                     "variant's")
    _device_option(arr, "the arrangement chain")
    common(arr)
    arr.set_defaults(run=run_arrange)

    lab = commands.add_parser(
        "label", help="train a CRF labeler on N rooms and label a held-out room",
        description="Sample --train rooms of --data (a balanced subset, the labeled room left "
        "out) into point clouds, train a CRFLabeler on their segments (binned appearance "
        "features plus, unless --no-affordances, Algorithm 1's affordance features from "
        "affordances learned on those rooms), then label the segments of --scene (a scene "
        "id of --data, or a scene JSON file). Writes per-segment predicted and true "
        "classes, the accuracy and the confusion matrix as JSON.")
    lab.add_argument("--data", default="thor",
                     help="thor, synthetic, a folder or JSON file of scenes (default: "
                     "%(default)s)")
    lab.add_argument("--train", type=_positive_int, default=8,
                     help="training rooms (default: %(default)s)")
    lab.add_argument("--scene", required=True, help="scene id in --data, or a scene JSON file")
    lab.add_argument("--out", default="labels.json", help="result JSON (default: %(default)s)")
    lab.add_argument("--context", choices=("none", "full"), default="none",
                     help="CRF edges: none (node-only) or full (default: %(default)s)")
    lab.add_argument("--no-affordances", action="store_true",
                     help="appearance features only (no human context)")
    lab.add_argument("--epochs", type=_positive_int, default=10,
                     help="BCFW passes (default: %(default)s)")
    lab.add_argument("--iterations", type=_positive_int, default=3,
                     help="affordance learning iterations (default: %(default)s)")
    common(lab)
    lab.set_defaults(run=run_label)

    cmp_ = commands.add_parser(
        "compare", help="the model-swap table (cross-validated arrangement errors)",
        description="Cross-validate model variants on rooms (ilcrf_pyro.arrangement."
        "evaluation.cross_validate) and write compare.json and compare.md to --out. "
        "--quick: 6 rooms, 2 folds, the partially-filled scenario, short chains.")
    cmp_.add_argument("--models", nargs="+", default=["ilcrf", "obj"],
                      help="variant files or names (default: %(default)s)")
    cmp_.add_argument("--data", default="thor",
                      help="thor, synthetic, a folder or JSON file (default: %(default)s)")
    cmp_.add_argument("--out", default="compare", help="output folder (default: %(default)s)")
    cmp_.add_argument("--quick", action="store_true", help="small settings (a smoke run)")
    cmp_.add_argument("--folds", type=_positive_int, help="folds (default: 5; quick: 2)")
    cmp_.add_argument("--rooms", type=_positive_int, help="rooms used (default: all; quick: 6)")
    cmp_.add_argument("--workers", type=_positive_int, default=1,
                      help="processes (default: %(default)s)")
    cmp_.add_argument("--iterations", type=_positive_int, help=hidden)
    common(cmp_)
    cmp_.set_defaults(run=run_compare)

    data = commands.add_parser(
        "data", help="where each data set is and whether it is complete; add a Cornell copy",
        description="Without arguments: every data source (Cornell RGB-D features, AI2-THOR "
        "scenes, synthetic rooms), where it is read from and whether it is complete (the "
        "Cornell files against their published sha256 checksums). 'add cornell PATH' "
        "verifies a copy of the Cornell features and puts it into the per-user data folder "
        "(or $ILCRF_DATA_DIR), where load_cornell finds it.")
    data.add_argument("action", nargs="?", choices=("list", "add"), default="list",
                      help="list (default) or add")
    data.add_argument("source", nargs="?", choices=("cornell",),
                      help="add: the data set (cornell)")
    data.add_argument("path", nargs="?", help="add: the folder holding labels.txt, home/, "
                      "office/")
    data.add_argument("--json", action="store_true", help="list: print JSON")
    common(data, seed=False)
    data.set_defaults(run=run_data)

    plot = commands.add_parser(
        "plot", help="figures from a model / affordances file or an experiment JSON",
        description="affordances, relations, traces, progress: from a model file ('ilcrf "
        "fit') or a saved LearnedAffordances; analysis: from experiment JSON summaries "
        "(FLCRF-K, alpha_h, number of CRFs); confusion: from 'ilcrf label' output or a "
        "labeling experiment JSON.")
    plot.add_argument("kind", choices=PLOT_KINDS, help="figure kind")
    plot.add_argument("input", nargs="+", help="input file(s)")
    plot.add_argument("--out", required=True, help="PNG file")
    plot.add_argument("--classes", help="comma-separated classes (default: the first four)")
    plot.add_argument("--pairs", help="relations: pairs A:B,C:D (P(A | B))")
    plot.add_argument("--resolution", type=float, default=0.1,
                      help="heatmap cell size, m (default: %(default)s)")
    common(plot, seed=False)
    plot.set_defaults(run=run_plot)
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def _device_option(sub: argparse.ArgumentParser, what: str) -> None:
    sub.add_argument("--device", type=_device, default="cpu",
                     help=f"torch device of {what}: cpu, cuda, cuda:N or mps (default: "
                     "%(default)s)")


def _device(text: str) -> str:
    """A torch device this machine has (:func:`~ilcrf_pyro.checks.check_device`)."""
    from ilcrf_pyro.checks import check_device  # imports torch: not for every --help

    try:
        return str(check_device(text))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _seed(text: str) -> int:
    """A seed every command takes the same way: an integer in [0, 2**63) (a torch
    generator's range)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text}") from None
    if not 0 <= value < 2 ** 63:
        raise argparse.ArgumentTypeError(f"must lie in [0, 2**63), got {text}")
    return value


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the writers' temporary files are removed
    on the way out (as for Ctrl-C)."""


def _terminate(signum, frame) -> None:
    raise _Terminated


def _forget_interrupt() -> None:
    """Let a caught Ctrl-C exit with its status. CPython (3.11 and 3.12) remembers a
    KeyboardInterrupt that ended a string ``exec`` or ``eval`` (a lazy import's dataclass
    or named tuple, say) even once it is caught, and under ``python -m`` then dies by SIGINT
    (status -2) in place of the 130 returned; every string eval clears that memory first."""
    eval("None", {})


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ilcrf``; returns the exit status: 0, 2 for a user error, 130 after
    Ctrl-C and 143 after SIGTERM (one line on stderr; the outputs are written atomically,
    so an interrupted command leaves no partial or temporary file)."""
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.run(args)
    except UserError as err:
        if args.debug:
            raise
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        print(f"ilcrf {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"ilcrf {args.command}: interrupted", file=sys.stderr)
        _forget_interrupt()
        return 130
    except _Terminated:
        print(f"ilcrf {args.command}: terminated", file=sys.stderr)
        return 143
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
