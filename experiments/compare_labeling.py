"""Two AI2-THOR labeling runs compared segment by segment: the same rows under two settings.

Usage::

    python experiments/compare_labeling.py RUN_A RUN_B [--rows a,b] [--out FILE.json]

``RUN_A`` and ``RUN_B`` are ``experiments/labeling.py --dataset thor`` output folders on the
same rooms, classes, folds and seed, e.g. one with the defaults and one with ``--set
KEY=VALUE`` (an ablation). For every row (``--rows``: a subset) the test segments of both
runs (``segments`` in ``table2_thor.json``: the same rooms and labels, segment for
segment) are paired with :func:`~ilcrf_pyro.labeling.metrics.paired_comparison`: B minus
A in micro accuracy, macro precision and macro recall (points), McNemar's exact test on
per-segment correctness and a bootstrap over the test rooms. It prints one line per row
and writes the JSON (atomically) with ``--out``. Two runs on other rooms, classes, folds
or seeds, or a run without per-segment predictions, is an error naming it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.labeling.metrics import paired_comparison

#: What two runs must share to be paired segment by segment.
SAME_SEGMENTS = ("classes", "num_rooms", "num_folds", "seed", "folds")


def read_run(folder: Path) -> dict:
    """The ``table2_thor.json`` of a ``labeling.py --dataset thor`` output folder."""
    try:
        result = json.loads((folder / "table2_thor.json").read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"{folder}: not a labeling.py --dataset thor output folder "
                         f"({error})") from error
    if not result.get("segments"):
        raise ValueError(f"{folder}: table2_thor.json has no per-segment predictions "
                         f"('segments': written by labeling.py since this script exists, "
                         f"None where every fold failed)")
    return result


def compare(run_a: Path, run_b: Path, rows: list[str] | None = None) -> dict:
    """``{"a", "b", "num_segments", "rows": {row: {"a", "b", "difference", "mcnemar",
    "bootstrap"}}}``: each row's pooled measures in both runs and B minus A (module
    docstring)."""
    a, b = read_run(run_a), read_run(run_b)
    differ = [key for key in SAME_SEGMENTS if a.get(key) != b.get(key)]
    if a["segments"]["room"] != b["segments"]["room"] or \
            a["segments"]["truth"] != b["segments"]["truth"]:
        differ.append("segments")
    if differ:
        raise ValueError(f"{run_a} and {run_b} are not on the same segments: they differ in "
                         f"{differ}")
    shared = [row for row in a["segments"]["predicted"] if row in b["segments"]["predicted"]]
    rows = shared if rows is None else rows
    truth = np.asarray(a["segments"]["truth"])
    rooms = np.asarray(a["segments"]["room"])
    out: dict = {"a": str(run_a), "b": str(run_b), "num_segments": len(truth), "rows": {}}
    for row in rows:
        if row not in shared:
            raise ValueError(f"row {row!r} is not in both runs; both have {shared}")
        paired = paired_comparison(truth, np.asarray(b["segments"]["predicted"][row]),
                                   np.asarray(a["segments"]["predicted"][row]), rooms,
                                   len(a["classes"]), seed=a["seed"])
        out["rows"][row] = {"a": _measures(a["rows"][row]), "b": _measures(b["rows"][row]),
                            **{key: paired[key] for key in ("difference", "mcnemar",
                                                            "bootstrap")}}
    return out


def _measures(row: dict) -> dict:
    return {key: row[key] for key in ("micro", "macro_precision", "macro_recall")}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    parser.add_argument("--rows", help="comma-separated rows (default: all shared)")
    parser.add_argument("--out", type=Path, help="write the comparison as JSON")
    args = parser.parse_args(argv)
    try:
        result = compare(args.run_a, args.run_b, args.rows.split(",") if args.rows else None)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for row, entry in result["rows"].items():
        diff, boot, mc = entry["difference"], entry["bootstrap"], entry["mcnemar"]
        print(f"{row:24s} B - A micro {diff['micro']:+.2f} (p = {boot['micro']['p']:.2g}), "
              f"macro P {diff['macro_precision']:+.2f} "
              f"(p = {boot['macro_precision']['p']:.2g}), macro R "
              f"{diff['macro_recall']:+.2f} (p = {boot['macro_recall']['p']:.2g}); McNemar "
              f"{mc['a_only']} vs {mc['b_only']} (B only vs A only), p = {mc['p']:.2g}")
    if args.out:
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
