"""The ``ilcrf`` command line.

``ilcrf demo --out DIR`` is the main job on the embedded default data: it
builds the synthetic rooms, loads the AI2-THOR rooms shipped in the procthor
package, prints a summary table and writes ``summary.json`` and a top-view PNG
of a few rooms to DIR.

User errors (a missing file, bad JSON, a bad argument) print one line on stderr
and exit with status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from tqdm.auto import tqdm


def _demo(args: argparse.Namespace) -> int:
    from ilcrf_pyro.data import load_thor, make_synthetic
    from ilcrf_pyro.data.summary import category_counts, format_table, summarize_scenes
    from ilcrf_pyro.io import atomic_write_text
    from ilcrf_pyro.plots import save_rooms_top

    out = Path(args.out)
    timings: dict[str, float] = {}
    steps = tqdm(total=3, desc="demo", unit="step", disable=args.quiet)

    start = time.perf_counter()
    synthetic = make_synthetic(args.synthetic, seed=args.seed)
    timings["synthetic_s"] = time.perf_counter() - start
    steps.update()

    start = time.perf_counter()
    thor = load_thor()
    timings["thor_s"] = time.perf_counter() - start
    steps.update()

    rows = summarize_scenes(synthetic, "synthetic") + summarize_scenes(thor, "ai2thor")
    shown = _one_per_room_type(synthetic) + _one_per_room_type(thor)
    figure = save_rooms_top(shown, out / "rooms_top.png", ncols=4)
    steps.update()
    steps.close()

    summary = {
        "table": rows,
        "synthetic_categories": dict(category_counts(synthetic).most_common()),
        "thor_categories": dict(category_counts(thor).most_common()),
        "figure": figure.name,
        "rooms_shown": [s.id for s in shown],
        "seed": args.seed,
        "timings": {k: round(v, 3) for k, v in timings.items()},
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    print(format_table(rows))
    print(f"\nwrote {out / 'summary.json'} and {figure}")
    return 0


def _one_per_room_type(scenes):
    chosen: dict[str, object] = {}
    for scene in scenes:
        chosen.setdefault(scene.room_type, scene)
    return list(chosen.values())


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ilcrf`` (one sub-command per job)."""
    parser = argparse.ArgumentParser(
        prog="ilcrf", description="ilcrf-pyro: 3D indoor scenes modelled through hidden human "
        "context (Infinite Latent CRFs).")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = commands.add_parser("demo", help="the main job on the embedded default data",
                               description="Build the synthetic rooms, load the AI2-THOR rooms, "
                               "print a summary table, write summary.json and rooms_top.png.")
    demo.add_argument("--out", default="ilcrf-demo", help="output folder (default: %(default)s)")
    demo.add_argument("--synthetic", type=_positive_int, default=24,
                      help="number of synthetic rooms (default: %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.set_defaults(run=_demo)
    return parser


def _positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ilcrf``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError, KeyError, OSError) as err:
        if args.debug:
            raise
        print(f"ilcrf {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
