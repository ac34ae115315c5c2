"""Learn object affordances (Section 4.4) on AI2-THOR or synthetic rooms and check them.

    python experiments/learn_affordances.py --dataset thor|synthetic --out DIR
        [--quick] [--seed S] [--iterations K] [--sweeps S]

Runs :func:`ilcrf_pyro.learning.fit_affordances` (omega = class, sweeps over z and h
per room, one pooled MAP Theta per iteration) on all rooms of the dataset (``--quick``:
a few rooms, a few iterations, under a minute) and writes, atomically:

* ``DIR/affordances.json``: per class the constrained Theta (mu_d, sigma_d, mu_r,
  kappa_r, mu_o, kappa_o, mu_v, sigma_v), the median distance exp(mu_d), the number of
  training objects, the share of its objects whose sampled human sits, and the mean
  height of its objects and of their humans' torsos; the plausibility checks; timings.
* ``DIR/affordances.pt``: the saved :class:`~ilcrf_pyro.learning.LearnedAffordances`.
* ``DIR/report.md``: a table of the classes and the plausibility checks of the issue:
  is a tv farther from its human than a laptop (median d)? Is a laptop in front of a
  sitting person (|mu_r| small, its humans mostly sitting)? Are cushions (THOR's
  pillows are ``cushion``) at seat or bed height (mu_v relative to the torso, plus the
  torso height of their humans, within :data:`SEAT_OR_BED_HEIGHT`; for reference, the
  mu_v of an object on the seat of an upright sitting prototype)? Every number in it is
  computed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import defaultdict
from pathlib import Path

from ilcrf_pyro.affordances import FIELDS
from ilcrf_pyro.data import load_thor, make_synthetic
from ilcrf_pyro.humans import PROTOTYPES, REFERENCE_JOINT, SITTING, human_candidates
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.learning import LearnedAffordances, fit_affordances
from ilcrf_pyro.scene import Scene

#: Rooms and iterations of the full and the quick runs.
SYNTHETIC_ROOMS, QUICK_SYNTHETIC_ROOMS = 24, 4
QUICK_THOR_ROOMS_PER_TYPE = 2
ITERATIONS, QUICK_ITERATIONS = 20, 3
#: Heights (m) of the seat and bed surfaces that a cushion at "seat or bed height" lies on.
SEAT_OR_BED_HEIGHT = (0.3, 0.9)
#: |mu_r| below this (degrees) counts as "in front".
FRONT_DEGREES = 45.0


def load_rooms(dataset: str, quick: bool, seed: int) -> list[Scene]:
    """The training rooms: all of the dataset, or a few of each room type (quick)."""
    if dataset == "synthetic":
        return make_synthetic(QUICK_SYNTHETIC_ROOMS if quick else SYNTHETIC_ROOMS, seed=seed)
    rooms = load_thor()
    if not quick:
        return rooms
    by_type: dict[str, list[Scene]] = defaultdict(list)
    for room in rooms:
        if len(by_type[room.room_type]) < QUICK_THOR_ROOMS_PER_TYPE:
            by_type[room.room_type].append(room)
    return [room for group in by_type.values() for room in group]


def object_humans(learned: LearnedAffordances, rooms: list[Scene]) -> dict[str, dict]:
    """Per class: sitting share of the objects' sampled humans, mean object and torso height."""
    by_id = {room.id: room for room in rooms}
    settings = learned.settings
    rows: dict[str, list[tuple[float, float, float]]] = defaultdict(list)
    for chain in learned.chains:
        room = by_id[chain["scene_id"]]
        candidates = human_candidates(room, settings["grid_step"], settings["num_yaws"])
        human = chain["h"][chain["z"]]
        torso_z = candidates.reference_points()[human, 2].tolist()
        for object_id, sitting, torso in zip(chain["object_ids"], chain["sitting"].tolist(),
                                             torso_z, strict=True):
            obj = room.get(object_id)
            rows[obj.category].append((float(sitting), obj.position[2], torso))
    return {name: {"sitting_fraction": _mean([r[0] for r in values]),
                   "mean_object_height": _mean([r[1] for r in values]),
                   "mean_torso_height": _mean([r[2] for r in values])}
            for name, values in rows.items()}


def class_table(learned: LearnedAffordances, rooms: list[Scene]) -> dict[str, dict]:
    """``{class: {Theta fields, median_distance, num_objects, sitting_fraction, ...}}``."""
    humans = object_humans(learned, rooms)
    table = {}
    for (name, theta), count in zip(learned.constrained().items(), learned.counts, strict=True):
        table[name] = {**theta, "median_distance": math.exp(theta["mu_d"]),
                       "num_objects": count, **humans[name]}
    return table


def plausibility(table: dict[str, dict]) -> dict[str, dict]:
    """The issue's three checks, for the classes present (a missing class gives None)."""
    checks: dict[str, dict] = {}
    tv, laptop, cushion = (table.get(name) for name in ("tv", "laptop", "cushion"))
    if tv and laptop:
        checks["tv_farther_than_laptop"] = {
            "tv_median_distance": tv["median_distance"],
            "laptop_median_distance": laptop["median_distance"],
            "passed": tv["median_distance"] > laptop["median_distance"]}
    if laptop:
        degrees = abs(math.degrees(laptop["mu_r"]))
        checks["laptop_in_front_of_sitting_person"] = {
            "laptop_abs_mu_r_degrees": degrees, "laptop_kappa_r": laptop["kappa_r"],
            "laptop_sitting_fraction": laptop["sitting_fraction"],
            "passed": degrees < FRONT_DEGREES and laptop["sitting_fraction"] > 0.5}
    if cushion:
        # the height where the learned affordance puts a cushion for the humans it sampled
        implied = cushion["mean_torso_height"] + cushion["mu_v"]
        low, high = SEAT_OR_BED_HEIGHT
        checks["cushion_at_seat_or_bed_height"] = {
            "cushion_mu_v": cushion["mu_v"],
            "mu_v_on_seat_of_sitting_person": -float(PROTOTYPES[SITTING[0], REFERENCE_JOINT, 2]),
            "cushion_mean_torso_height":
            cushion["mean_torso_height"], "implied_height": implied,
            "cushion_mean_object_height": cushion["mean_object_height"],
            "cushion_sitting_fraction": cushion["sitting_fraction"],
            "passed": low <= implied <= high}
    return checks


def report_markdown(summary: dict) -> str:
    """The short report: run facts, the class table and the checks."""
    lines = [f"# Learned affordances: {summary['dataset']}", "",
             f"{summary['num_rooms']} rooms, {summary['num_objects']} objects, "
             f"{summary['num_iterations']} iterations x {summary['sweeps_per_iteration']} sweeps, "
             f"learning took {summary['learning_seconds']:.1f} s; final log joint "
             f"{summary['final_log_joint']:.1f}, {summary['final_num_humans']} humans.", "",
             "| class | n | median d (m) | sigma_d | mu_r (deg) | kappa_r | mu_o (deg) | "
             "kappa_o | mu_v (m) | sigma_v | sitting |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, row in summary["classes"].items():
        lines.append(
            f"| {name} | {row['num_objects']} | {row['median_distance']:.2f} | "
            f"{row['sigma_d']:.2f} | {math.degrees(row['mu_r']):.0f} | {row['kappa_r']:.2f} | "
            f"{math.degrees(row['mu_o']):.0f} | {row['kappa_o']:.2f} | {row['mu_v']:.2f} | "
            f"{row['sigma_v']:.2f} | {row['sitting_fraction']:.0%} |")
    lines += ["", "## Plausibility checks", ""]
    if not summary["checks"]:
        lines.append("None of tv, laptop, cushion was learned.")
    for name, check in summary["checks"].items():
        values = ", ".join(f"{key} = {value:.3f}" for key, value in check.items()
                           if key != "passed")
        lines.append(f"- **{name}**: {'yes' if check['passed'] else 'no'} ({values})")
    return "\n".join(lines) + "\n"


def run(dataset: str, out: Path, quick: bool, seed: int, iterations: int | None,
        sweeps: int | None) -> dict:
    """Learn, write the three files, return the summary written to the JSON."""
    rooms = load_rooms(dataset, quick, seed)
    iterations = (QUICK_ITERATIONS if quick else ITERATIONS) if iterations is None else iterations
    start = time.perf_counter()
    learned = fit_affordances(rooms, num_iterations=iterations, sweeps_per_iteration=sweeps,
                              seed=seed, progress=sys.stderr.isatty())
    seconds = time.perf_counter() - start
    table = class_table(learned, rooms)
    summary = {
        "dataset": dataset, "quick": quick, "seed": seed, "num_rooms": len(learned.chains),
        "num_objects": sum(learned.counts), "num_iterations": learned.num_iterations,
        "sweeps_per_iteration": learned.settings["sweeps_per_iteration"],
        "learning_seconds": seconds, "final_log_joint": learned.log_joint_trace[-1],
        "final_num_humans": learned.num_humans_trace[-1], "fields": list(FIELDS),
        "classes": table, "checks": plausibility(table),
        "log_joint_trace": learned.log_joint_trace,
        "num_humans_trace": learned.num_humans_trace,
    }
    out.mkdir(parents=True, exist_ok=True)
    learned.save(out / "affordances.pt")
    atomic_write_text(out / "affordances.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "report.md", report_markdown(summary))
    return summary


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def _check_out(out: Path) -> Path:
    """Refuse output folders inside the project's shared folder (in or beside the checkout)."""
    root = Path(__file__).resolve().parents[1]
    resolved = out.resolve()
    for shared in (root / "shared", root.parent / "shared"):
        shared = shared.resolve()
        if resolved == shared or shared in resolved.parents:
            raise SystemExit(f"error: --out {out} lies inside the shared folder {shared}; "
                             "choose another")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", choices=("thor", "synthetic"), required=True)
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--quick", action="store_true", help="few rooms, few iterations")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=None,
                        help=f"default {ITERATIONS} ({QUICK_ITERATIONS} with --quick)")
    parser.add_argument("--sweeps", type=int, default=None, help="z/h sweeps per iteration")
    args = parser.parse_args(argv)
    summary = run(args.dataset, _check_out(args.out), args.quick, args.seed, args.iterations,
                  args.sweeps)
    print(report_markdown(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
