"""Learn object affordances (Section 4.4) on AI2-THOR or synthetic rooms and check them,
under the density over location and, beside it, the old density over the features and
the EM Theta step.

    python experiments/learn_affordances.py --dataset thor|synthetic --out DIR
        [--runs location,features,location-expected,location@0.8,location@0.8+facing,
                location~0.3_40,location@learned]
        [--quick] [--seed S] [--iterations K] [--sweeps S]

Runs :func:`ilcrf_pyro.learning.fit_affordances` (omega = class, sweeps over z and h
per room, one pooled MAP Theta per iteration) on all rooms of the dataset (``--quick``:
a few rooms, a few iterations, under a minute), once per run of ``--runs``: a psi_ho
form (``location``, the model; ``features``, the ablation that drifted) with the Theta
step of Eq. 16 from each object's sampled human, or ``DENSITY-expected`` with the EM
step (each object's features weighted by its human's posterior over the candidates,
``LearningSettings.theta_step``); a suffix ``@S`` gives B_h mass S on the sitting
configurations (``ModelSpec.sitting_share``; without it B_h is uniform over the
candidates, where a room's seats are a few percent; ``@learned``: the share learned by EM
from uniform, ``LearningSettings.learn_sitting_share``), and a last ``+facing`` seats people
facing a seat's front (``+front``: exactly along it; ``ModelSpec.seat_yaws``; without
it a seat takes every yaw); a suffix ``~W0_K`` anneals the learning sweeps from w_0 = W0 to
1 over K iterations, tempering Theta's spreads (``LearningSettings.anneal_start``,
``anneal_iterations``, ``anneal_form = "spreads"``; K beyond the iterations keeps them
tempered to the end). Default: the seven runs above. It writes, atomically:

* ``DIR/affordances.json``: per run (its ``density``, ``theta_step``, ``sitting_share``
  (the learned one where it is learned, with ``learn_sitting_share`` and the
  ``sitting_share_trace``), ``seat_yaws`` and ``anneal``, ``[W0, K]`` or null), per class the
  constrained Theta (mu_d, sigma_d, mu_r, kappa_r, mu_o, kappa_o, mu_v, sigma_v), the
  median distance exp(mu_d), the number of training objects, the share of its objects
  whose sampled human sits, and the mean height of its objects and of their humans'
  torsos; the checks; timings.
* ``DIR/affordances_<run>.pt``: the saved
  :class:`~ilcrf_pyro.learning.LearnedAffordances` of each run.
* ``DIR/report.md``: the class tables and the checks side by side. The checks (issue 14,
  "THOR affordances that a person would believe"), each a computed row:

  - ``laptop_close_and_sat_at``: a laptop's median distance below
    :data:`LAPTOP_MAX_DISTANCE` and at least :data:`LAPTOP_MIN_SITTING` of its humans
    sitting;
  - ``tv_farther_and_facing``: the tv's median distance at least :data:`TV_MARGIN` beyond
    the laptop's, and the tv facing its human: the front of an object points at its
    user (the data's convention: local +x is the front), so o = object yaw - human yaw
    is pi; |mu_o - pi| within :data:`FACING_DEGREES`;
  - ``cushions_sat_on``: at least :data:`CUSHION_MIN_SITTING` of the cushions' humans
    sitting (THOR's pillows are ``cushion``);
  - ``no_collapsed_spread``: no class with :data:`COLLAPSE_MIN_OBJECTS` objects or more
    whose sigma_d is at its floor (within a factor :data:`COLLAPSE_FACTOR` of the MAP's
    ``sigma_min``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import NamedTuple

from ilcrf_pyro.affordances import DENSITIES, FIELDS, SIGMA_MIN
from ilcrf_pyro.data import load_thor, make_synthetic
from ilcrf_pyro.humans import SEAT_YAWS, human_candidates
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.learning import THETA_STEPS, LearnedAffordances, fit_affordances, parse_anneal
from ilcrf_pyro.scene import Scene


class Run(NamedTuple):
    """One learning run of ``--runs``."""

    density: str
    theta_step: str = "sampled"
    sitting_share: float | None = None
    seat_yaws: str = SEAT_YAWS[0]
    anneal: tuple[float, int] | None = None  # (W0, K) of the spreads' annealing
    learn_sitting_share: bool = False  # B_h's sitting share learned (from uniform)


#: Rooms and iterations of the full and the quick runs.
SYNTHETIC_ROOMS, QUICK_SYNTHETIC_ROOMS = 24, 4
QUICK_THOR_ROOMS_PER_TYPE = 2
ITERATIONS, QUICK_ITERATIONS = 20, 3
#: The runs of the default ``--runs``.
RUNS = (Run("location"), Run("features"), Run("location", "expected"),
        Run("location", sitting_share=0.8), Run("location", sitting_share=0.8, seat_yaws="facing"),
        Run("location", anneal=(0.3, 40)), Run("location", learn_sitting_share=True))
#: The checks' thresholds (module docstring).
LAPTOP_MAX_DISTANCE, LAPTOP_MIN_SITTING = 1.0, 0.4
TV_MARGIN, FACING_DEGREES = 0.8, 45.0
CUSHION_MIN_SITTING = 0.5
COLLAPSE_MIN_OBJECTS, COLLAPSE_FACTOR = 5, 2.0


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
        candidates = human_candidates(room, settings["grid_step"], settings["num_yaws"],
                                      **learned.candidate_options)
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
    """The four checks of the module docstring; a check whose classes were not learned is
    left out."""
    checks: dict[str, dict] = {}
    tv, laptop, cushion = (table.get(name) for name in ("tv", "laptop", "cushion"))
    if laptop:
        checks["laptop_close_and_sat_at"] = {
            "laptop_median_distance": laptop["median_distance"],
            "laptop_sitting_fraction": laptop["sitting_fraction"],
            "passed": (laptop["median_distance"] < LAPTOP_MAX_DISTANCE
                       and laptop["sitting_fraction"] >= LAPTOP_MIN_SITTING)}
    if tv and laptop:
        facing = abs(math.degrees(math.remainder(tv["mu_o"] - math.pi, 2 * math.pi)))
        margin = tv["median_distance"] - laptop["median_distance"]
        checks["tv_farther_and_facing"] = {
            "tv_median_distance": tv["median_distance"], "tv_minus_laptop": margin,
            "tv_mu_o_off_facing_degrees": facing,
            "passed": margin >= TV_MARGIN and facing <= FACING_DEGREES}
    if cushion:
        checks["cushions_sat_on"] = {
            "cushion_sitting_fraction": cushion["sitting_fraction"],
            "passed": cushion["sitting_fraction"] >= CUSHION_MIN_SITTING}
    collapsed = [name for name, row in table.items()
                 if row["num_objects"] >= COLLAPSE_MIN_OBJECTS
                 and row["sigma_d"] <= COLLAPSE_FACTOR * SIGMA_MIN]
    checks["no_collapsed_spread"] = {
        "smallest_sigma_d": min(row["sigma_d"] for row in table.values()
                                if row["num_objects"] >= COLLAPSE_MIN_OBJECTS),
        "collapsed_classes": len(collapsed), "passed": not collapsed}
    return checks


def run_name(run: Run) -> str:
    """A run's name: the density, with ``-<step>`` unless the step is Eq. 16's sampled one,
    ``@<share>`` where B_h has a sitting share (``@learned`` where it is learned),
    ``+<seat yaws>`` unless seats take every yaw and ``~<W0>_<K>`` where the sweeps are
    annealed."""
    name = run.density if run.theta_step == "sampled" else f"{run.density}-{run.theta_step}"
    name = name if run.sitting_share is None else f"{name}@{run.sitting_share:g}"
    name = f"{name}@learned" if run.learn_sitting_share else name
    name = name if run.seat_yaws == SEAT_YAWS[0] else f"{name}+{run.seat_yaws}"
    return name if run.anneal is None else f"{name}~{run.anneal[0]:g}_{run.anneal[1]}"


def parse_runs(text: str) -> tuple[Run, ...]:
    """``--runs``: comma-separated ``DENSITY[-STEP][@SHARE|@learned][+facing|+front][~W0_K]``."""
    runs = []
    for name in (part.strip() for part in text.split(",")):
        if not name:
            continue
        rest, tilde, anneal_text = name.partition("~")
        body, plus, seat_yaws = rest.partition("+")
        head, at, share_text = body.partition("@")
        density, _, step = head.partition("-")
        learn_share = share_text == "learned"
        try:
            share = float(share_text) if at and not learn_share else None
            anneal = _parse_anneal(anneal_text) if tilde else None
            readable = True
        except ValueError:
            share, anneal, readable = None, None, False  # refused below
        if not readable or density not in DENSITIES or (step or "sampled") not in THETA_STEPS \
                or (share is not None and not 0.0 < share < 1.0) \
                or (plus and seat_yaws not in SEAT_YAWS[1:]):
            raise ValueError(f"--runs: {name!r} is not DENSITY[-STEP][@SHARE][+SEATS][~W0_K] "
                             f"with DENSITY in {DENSITIES}, STEP in {THETA_STEPS}, SHARE in "
                             f"(0, 1) or 'learned', SEATS in {SEAT_YAWS[1:]}, W0 in (0, 1] and "
                             "K >= 1")
        runs.append(Run(density, step or "sampled", share, seat_yaws if plus else SEAT_YAWS[0],
                        anneal, learn_share))
    if not runs:
        raise ValueError(f"--runs: no run in {text!r}")
    return tuple(dict.fromkeys(runs))


def _parse_anneal(text: str) -> tuple[float, int]:
    """``W0_K`` of a run name (:func:`~ilcrf_pyro.learning.parse_anneal`), K >= 1 (a run
    named ``~`` anneals); ValueError if not."""
    start, iterations = parse_anneal(text, "_")
    if iterations < 1:
        raise ValueError("K must be >= 1")
    return start, iterations


def report_markdown(summary: dict) -> str:
    """The report: per run its facts and the class table, then the checks side by side."""
    lines = [f"# Learned affordances: {summary['dataset']}", ""]
    for name, run in summary["runs"].items():
        base = ("uniform B_h" if run.get("sitting_share") is None
                else f"B_h {run['sitting_share']:.0%} sitting")
        if run.get("learn_sitting_share"):
            base = f"B_h's sitting share learned from uniform ({run['sitting_share']:.0%} last)"
        if run.get("seat_yaws", SEAT_YAWS[0]) != SEAT_YAWS[0]:
            base += ", sitters facing the seats' fronts"
        if run.get("anneal"):
            base += ", spreads annealed from {:g} over {} iterations".format(*run["anneal"])
        lines += [f"## {name}: psi_ho over the {run['density']}, {run['theta_step']} "
                  f"Theta step, {base}", "",
                  f"{run['num_rooms']} rooms, {run['num_objects']} objects, "
                  f"{run['num_iterations']} iterations x {run['sweeps_per_iteration']} "
                  f"sweeps, learning took {run['learning_seconds']:.1f} s; final log joint "
                  f"{run['final_log_joint']:.1f}, {run['final_num_humans']} humans.", "",
                  "| class | n | median d (m) | sigma_d | mu_r (deg) | kappa_r | mu_o (deg) | "
                  "kappa_o | mu_v (m) | sigma_v | sitting |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for name, row in run["classes"].items():
            lines.append(
                f"| {name} | {row['num_objects']} | {row['median_distance']:.2f} | "
                f"{row['sigma_d']:.2f} | {math.degrees(row['mu_r']):.0f} | "
                f"{row['kappa_r']:.2f} | {math.degrees(row['mu_o']):.0f} | "
                f"{row['kappa_o']:.2f} | {row['mu_v']:.2f} | {row['sigma_v']:.2f} | "
                f"{row['sitting_fraction']:.0%} |")
        lines.append("")
    runs = list(summary["runs"])
    lines += ["## Checks", "", "| check | " + " | ".join(runs) + " |",
              "|---|" + "---|" * len(runs)]
    names = dict.fromkeys(name for run in summary["runs"].values() for name in run["checks"])
    for name in names:
        cells = []
        for run in runs:
            check = summary["runs"][run]["checks"].get(name)
            cells.append("n/a" if check is None else
                         ("yes" if check["passed"] else "no") + " (" + ", ".join(
                             f"{key} {value:.3g}" for key, value in check.items()
                             if key != "passed") + ")")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def learn(rooms: list[Scene], run: Run, iterations: int, sweeps: int | None,
          seed: int) -> tuple[LearnedAffordances, dict]:
    """One run and its summary."""
    start = time.perf_counter()
    anneal = {} if run.anneal is None else {"anneal_start": run.anneal[0],
                                            "anneal_iterations": run.anneal[1],
                                            "anneal_form": "spreads"}
    learned = fit_affordances(rooms, num_iterations=iterations, sweeps_per_iteration=sweeps,
                              seed=seed, affordance_density=run.density,
                              theta_step=run.theta_step, sitting_share=run.sitting_share,
                              seat_yaws=run.seat_yaws,
                              learn_sitting_share=run.learn_sitting_share,
                              progress=sys.stderr.isatty(), **anneal)
    seconds = time.perf_counter() - start
    table = class_table(learned, rooms)
    return learned, {
        "density": run.density, "theta_step": run.theta_step,
        "sitting_share": learned.sitting_share, "seat_yaws": run.seat_yaws,
        "learn_sitting_share": run.learn_sitting_share,
        "sitting_share_trace": learned.sitting_share_trace,
        "anneal": None if run.anneal is None else list(run.anneal),
        "num_rooms": len(learned.chains), "num_objects": sum(learned.counts),
        "num_iterations": learned.num_iterations,
        "sweeps_per_iteration": learned.settings["sweeps_per_iteration"],
        "learning_seconds": seconds, "final_log_joint": learned.log_joint_trace[-1],
        "final_num_humans": learned.num_humans_trace[-1], "classes": table,
        "checks": plausibility(table), "log_joint_trace": learned.log_joint_trace,
        "num_humans_trace": learned.num_humans_trace,
    }


def run(dataset: str, out: Path, quick: bool, seed: int, iterations: int | None,
        sweeps: int | None, runs: tuple[Run, ...] = RUNS) -> dict:
    """Learn in each run, write the files, return the summary written to the JSON."""
    rooms = load_rooms(dataset, quick, seed)
    iterations = (QUICK_ITERATIONS if quick else ITERATIONS) if iterations is None else iterations
    learned, summaries = {}, {}
    for one in runs:
        name = run_name(one)
        learned[name], summaries[name] = learn(rooms, one, iterations, sweeps, seed)
    summary = {"dataset": dataset, "quick": quick, "seed": seed, "fields": list(FIELDS),
               "runs": summaries}
    out.mkdir(parents=True, exist_ok=True)
    for name, result in learned.items():
        result.save(out / f"affordances_{name}.pt")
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
    parser.add_argument("--runs", default=",".join(run_name(r) for r in RUNS),
                        help="DENSITY[-STEP][@SHARE][+facing][~W0_K] (Theta step, default "
                             "sampled; B_h's sitting share, default uniform, 'learned': "
                             "learned by EM; sitters facing "
                             "the seats' fronts, default any yaw; the spreads annealed from "
                             "W0 over K iterations, default none), comma-separated "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)
    try:
        runs = parse_runs(args.runs)
    except ValueError as error:
        parser.error(str(error))
    summary = run(args.dataset, _check_out(args.out), args.quick, args.seed, args.iterations,
                  args.sweeps, runs)
    print(report_markdown(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
