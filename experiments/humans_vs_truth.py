"""Are the hidden humans where the people are? Sampled humans against the occupants of
held-out synthetic rooms, under each psi_ho form.

    python experiments/humans_vs_truth.py --out DIR [--rooms 40] [--folds 4]
        [--densities location,features] [--sitting-share S] [--seat-yaws any|facing|front]
        [--learn-sitting-share] [--sharing S] [--anneal W0,K] [--anneal-form spreads|psi]
        [--seed S] [--quick]

The synthetic rooms are arranged by personas around imagined people
(:func:`~ilcrf_pyro.data.synthetic.make_synthetic_rooms`: the occupants, and the occupant
each small object was arranged for). The rooms are cut into folds; for each fold and each
density, affordances are learned on the other folds' rooms (the ILCRF's learning settings,
:class:`~ilcrf_pyro.learning.LearningSettings`), then each held-out room's humans are
sampled given its objects (:func:`~ilcrf_pyro.human_recovery.sample_humans`: Theta
fixed, omega the class) and scored against its occupants
(:func:`~ilcrf_pyro.human_recovery.humans_vs_occupants`): the share of objects whose
most-sampled human is within 0.5 m of their user with the user's posture
(``object_share``), the share of occupants with a human within 0.5 m (``occupant_share``,
the mean over kept sweeps), and the share of humans within 0.5 m of some occupant
(``human_precision``). The same training rooms also teach affordances from their
occupants (the humans given: ``occupant_candidates``), and the Theta learned from hidden
humans is compared with it (:func:`~ilcrf_pyro.human_recovery.theta_agreement`: the gaps
in median distance, bearing mu_r and orientation mu_o per class). ``--sitting-share S``
gives B_h mass S on the sitting configurations in learning and in the sampling
(``ModelSpec.sitting_share``; default: uniform over the candidates);
``--learn-sitting-share`` learns that share by EM from the training rooms' hidden humans,
starting from ``--sitting-share`` (``[learning] learn_sitting_share``), and samples the
held-out rooms under the learned share (each fold's in ``"learned_sitting_share"``);
``--seat-yaws facing`` sits people on a seat facing its front (``front``: exactly along it), in
learning and in the sampling (``ModelSpec.seat_yaws``; default ``any``). ``--sharing S``
learns with class-aware sharing of humans of strength S and samples the held-out rooms'
humans under the learned affinity (``[learning] sharing``, :mod:`ilcrf_pyro.sharing`;
default 0, the plain DP); the occupants' Theta is learned without it. ``--anneal W0,K``
anneals the learning sweeps, tempered by w_t from w_0 = W0 to 1 over K iterations
(``[learning] anneal_start``, ``anneal_iterations``; default none), ``--anneal-form``
saying what is tempered (``[learning] anneal_form``: ``spreads``, the default, or
``psi``).

Outputs (atomic): ``DIR/humans.json`` with ``{density: {"object_share", "occupant_share",
"human_precision", counts, "per_category": {category: {"object_share", "num_objects"}},
"theta_vs_occupants": {"distance_m", "bearing_deg", "orientation_deg",
"log10_kappa_r_ratio", "log10_kappa_o_ratio", "log10_sigma_d_ratio", "per_fold",
"per_class"}, "learned_sitting_share": [per fold] or null}}`` (the gaps' and the spread
ratios' means over the folds,
:func:`~ilcrf_pyro.human_recovery.theta_agreement`),
``"settings"`` and ``"seconds"``; ``DIR/humans.png``, one held-out room per density: its
furniture, its occupants (circles: standing, squares: sitting) and the sampled humans.
``--quick``: 8 rooms, 2 folds, 3 learning iterations on a coarse grid (the tests).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from ilcrf_pyro import plots
from ilcrf_pyro.affordances import DENSITIES
from ilcrf_pyro.arrangement.evaluation import folds
from ilcrf_pyro.checks import check_nonnegative, check_share
from ilcrf_pyro.data.synthetic import make_synthetic_rooms
from ilcrf_pyro.human_recovery import (
    GAPS,
    RADIUS,
    RATIOS,
    humans_vs_occupants,
    occupant_candidates,
    recovery_summary,
    sample_humans,
    theta_agreement,
)
from ilcrf_pyro.humans import SEAT_YAWS
from ilcrf_pyro.io import atomic_write_text
from ilcrf_pyro.learning import ANNEAL_FORMS, LearningSettings, fit_affordances
from ilcrf_pyro.learning import parse_anneal as parse_schedule

#: Rooms, folds, learning settings and chain lengths of the full and the quick runs.
FULL = {"rooms": 40, "folds": 4, "learning": LearningSettings(), "num_sweeps": 60,
        "burn_in": 20}
#: ``--anneal`` left out: no annealing (:class:`LearningSettings`' defaults).
NO_ANNEALING = (LearningSettings.anneal_start, LearningSettings.anneal_iterations)
QUICK = {"rooms": 8, "folds": 2,
         "learning": LearningSettings(num_iterations=3, grid_step=0.5, num_yaws=4),
         "num_sweeps": 12, "burn_in": 4}


def run(args: argparse.Namespace) -> dict:
    torch.set_num_threads(1)
    config = dict(QUICK if args.quick else FULL)
    num_rooms = args.rooms or config["rooms"]
    num_folds = args.folds or config["folds"]
    learning = dataclasses.replace(config["learning"], seed=args.seed, sharing=args.sharing,
                                   anneal_start=args.anneal[0],
                                   anneal_iterations=args.anneal[1],
                                   anneal_form=args.anneal_form,
                                   learn_sitting_share=args.learn_sitting_share)
    rooms = make_synthetic_rooms(num_rooms, seed=args.seed)
    parts = folds([room.scene for room in rooms], num_folds, args.seed)
    start = time.perf_counter()
    results, shown = {}, {}
    for density in args.densities:
        recoveries, per_category, agreements, shares = [], defaultdict(list), [], []
        for f, test_index in enumerate(parts):
            train_rooms = [room for i, room in enumerate(rooms) if i not in set(test_index)]
            train = [room.scene for room in train_rooms]
            learned = fit_affordances(train, **dataclasses.asdict(learning),
                                      affordance_density=density,
                                      sitting_share=args.sitting_share,
                                      seat_yaws=args.seat_yaws, progress=False)
            from_occupants = fit_affordances(
                train, **{**dataclasses.asdict(learning), "sharing": 0.0,
                          "anneal_start": 1.0, "anneal_iterations": 0,
                          "learn_sitting_share": False},
                affordance_density=density,
                human_sets={room.scene.id: occupant_candidates(room) for room in train_rooms},
                progress=False)
            agreements.append(theta_agreement(learned, from_occupants))
            shares.append(learned.sitting_share)
            for i in test_index:
                room = rooms[i]
                if not any(o.category in learned.classes for o in room.scene.objects):
                    continue
                samples = sample_humans(room.scene, learned, num_sweeps=config["num_sweeps"],
                                        burn_in=config["burn_in"], seed=args.seed + 1000 * f + i)
                recovery = humans_vs_occupants(room, samples)
                recoveries.append(recovery)
                for object_id, hit in recovery.object_hits.items():
                    per_category[room.scene.get(object_id).category].append(hit)
                if i == parts[0][0]:
                    shown[density] = (room, samples)
        results[density] = {**recovery_summary(recoveries), "per_category": {
            name: {"object_share": float(np.mean(hits)), "num_objects": len(hits)}
            for name, hits in sorted(per_category.items())},
            "theta_vs_occupants": pooled_agreement(agreements),
            "learned_sitting_share": shares if args.learn_sitting_share else None}
    summary = {**results, "seconds": round(time.perf_counter() - start, 1),
               "settings": {"rooms": num_rooms, "folds": num_folds, "seed": args.seed,
                            "quick": args.quick, "radius_m": RADIUS,
                            "num_sweeps": config["num_sweeps"], "burn_in": config["burn_in"],
                            "learning": dataclasses.asdict(learning),
                            "sitting_share": args.sitting_share,
                            "seat_yaws": args.seat_yaws,
                            "densities": list(args.densities)}}
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "humans.json", json.dumps(summary, indent=2) + "\n")
    plots.save_figure(figure(shown, results, settings_label(args)),
                      args.out / "humans.png")
    return summary


def pooled_agreement(agreements: list[dict]) -> dict:
    """The folds' :func:`~ilcrf_pyro.human_recovery.theta_agreement`: each gap's mean over
    the folds, per fold, and per class (its mean over the folds that learned it)."""
    keys = (*GAPS, *RATIOS)
    classes = sorted({name for agreement in agreements for name in agreement["per_class"]})
    found = {key: [a[key] for a in agreements if a[key] is not None] for key in keys}
    return {**{key: float(np.mean(values)) if values else None
               for key, values in found.items()},
            "per_fold": [{key: a[key] for key in (*keys, "num_classes")} for a in agreements],
            "per_class": {name: {key: float(np.mean([a["per_class"][name][key]
                                                     for a in agreements
                                                     if name in a["per_class"]]))
                                 for key in keys} for name in classes}}


def settings_label(args: argparse.Namespace) -> str:
    """What the run changes from the defaults, for the figure's titles ("" for none)."""
    base = "" if args.sitting_share is None else f", B_h {args.sitting_share:.0%} sitting"
    base += ", B_h's sitting share learned" if args.learn_sitting_share else ""
    base += "" if args.seat_yaws == SEAT_YAWS[0] else f", seats {args.seat_yaws}"
    base += f", sharing {args.sharing:g}" if args.sharing else ""
    start, iterations = args.anneal
    return base + (f", {args.anneal_form} annealed from {start:g} over {iterations}"
                   if iterations else "")


def figure(shown: dict, results: dict, base: str = ""):
    """One held-out room per density: furniture, occupants and the sampled humans
    (``base``: :func:`settings_label`)."""
    fig, axes = plt.subplots(1, len(shown), figsize=(6.5 * len(shown), 6.5), squeeze=False)
    for ax, (density, (room, samples)) in zip(axes[0], shown.items(), strict=True):
        humans = np.concatenate(samples.occupied)
        plots.plot_scene_top(room.scene, ax, legend=False, label_furniture=False,
                             title=f"{density}{base}: {room.scene.id} ({room.persona}); "
                                   f"object share {results[density]['object_share']:.2f}")
        plots.plot_sampled_humans(samples.candidates, humans, None, ax, top_k=4, legend=False)
        for occupant in room.occupants:
            ax.scatter(*occupant.position[:2], s=160, facecolors="none", edgecolors="black",
                       linewidths=2.0, zorder=9,
                       marker="s" if occupant.posture == "sitting" else "o")
    fig.tight_layout()
    return fig


def parse_anneal(text: str | None) -> tuple[float, int]:
    """``--anneal W0,K`` as ``(W0, K)`` (:func:`~ilcrf_pyro.learning.parse_anneal`);
    :data:`NO_ANNEALING` for None."""
    if text is None:
        return NO_ANNEALING
    try:
        return parse_schedule(text)
    except ValueError as error:
        raise ValueError(f"--anneal: {error}") from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--rooms", type=int, default=None, help="synthetic rooms (default 40)")
    parser.add_argument("--folds", type=int, default=None, help="folds (default 4)")
    parser.add_argument("--densities", default=",".join(DENSITIES),
                        help="psi_ho forms, comma-separated (default: %(default)s)")
    parser.add_argument("--sitting-share", type=float, default=None,
                        help="B_h's mass on sitting humans, in (0, 1) (default: uniform)")
    parser.add_argument("--learn-sitting-share", action="store_true",
                        help="learn B_h's sitting share by EM, from --sitting-share")
    parser.add_argument("--seat-yaws", choices=SEAT_YAWS, default=SEAT_YAWS[0],
                        help="the sitters' yaws: every yaw, or facing the seat's front "
                             "(default: %(default)s)")
    parser.add_argument("--sharing", type=float, default=0.0,
                        help="class-aware sharing strength in learning and sampling "
                             "(default 0: the plain DP)")
    parser.add_argument("--anneal", default=None, metavar="W0,K",
                        help="anneal the learning sweeps: tempered by w from w = W0 in (0, 1] "
                             "to 1 over K iterations (default: none)")
    parser.add_argument("--anneal-form", choices=ANNEAL_FORMS,
                        default=LearningSettings.anneal_form,
                        help="what the annealing tempers: Theta's spreads (the features' "
                             "density) or psi_ho over location (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="8 rooms, 2 folds, short runs")
    args = parser.parse_args(argv)
    try:
        check_share("--sitting-share", args.sitting_share)
        check_nonnegative("--sharing", args.sharing)
        args.anneal = parse_anneal(args.anneal)
    except ValueError as error:
        parser.error(str(error))
    args.densities = tuple(d.strip() for d in args.densities.split(",") if d.strip())
    if not args.densities or any(d not in DENSITIES for d in args.densities):
        parser.error(f"--densities: use names from {DENSITIES}")
    summary = run(args)
    for density in args.densities:
        row = summary[density]
        gaps = row["theta_vs_occupants"]
        theta = ("no class with enough objects to compare Theta" if gaps["distance_m"] is None
                 else f"Theta against the occupants' {gaps['distance_m']:.2f} m, mu_r "
                      f"{gaps['bearing_deg']:.0f} deg, mu_o {gaps['orientation_deg']:.0f} deg, "
                      f"kappa_r x{10 ** gaps['log10_kappa_r_ratio']:.1f}, kappa_o "
                      f"x{10 ** gaps['log10_kappa_o_ratio']:.1f}, sigma_d "
                      f"x{10 ** gaps['log10_sigma_d_ratio']:.2f} (geometric means)")
        print(f"{density:9s} object share {row['object_share']:.3f} ({row['num_objects']} "
              f"objects), occupant share {row['occupant_share']:.3f} ({row['num_occupants']} "
              f"occupants), human precision {row['human_precision']:.3f}; {theta}"
              + ("" if row["learned_sitting_share"] is None else
                 "; learned sitting share " + ", ".join(
                     f"{share:.3f}" for share in row["learned_sitting_share"])))
    print(f"wrote {args.out / 'humans.json'} and {args.out / 'humans.png'} "
          f"({summary['seconds']} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
