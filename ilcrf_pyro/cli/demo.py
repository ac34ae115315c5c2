"""``ilcrf demo``: the main job on the embedded default data."""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter
from pathlib import Path

from tqdm.auto import tqdm

from ilcrf_pyro.cli.commands import arrangement_png, export_glb, placements_json
from ilcrf_pyro.cli.common import (
    UserError,
    check_output_folder,
    staged_folder,
    user_errors,
    write_json,
    write_text,
)

#: The demo's small settings (chosen so that the whole demo runs in well under 3 minutes
#: on two CPU cores).
DEMO_LEARNING = {"num_iterations": 12, "sweeps_per_iteration": 2, "grid_step": 0.3,
                 "num_yaws": 8}
DEMO_ARRANGEMENT = {"num_sweeps": 40, "burn_in": 10, "grid_step": 0.1, "num_yaws": 8,
                    "human_grid_step": 0.3}
#: The sizes of the demo's steps (command-line options) and ``--quick``'s: a check that
#: every step runs (about a minute), not a result to read.
DEMO_SIZES = {"synthetic": 24, "label_rooms": 12, "diag_sweeps": 24, "epochs": 20,
              "iterations": None, "sweeps": None}
QUICK_SIZES = {"synthetic": 8, "label_rooms": 6, "diag_sweeps": 12, "epochs": 6,
               "iterations": 4, "sweeps": 15}



# ------------------------------------------------------------------------------ demo
def run_demo(args: argparse.Namespace) -> int:
    sizes = QUICK_SIZES if args.quick else DEMO_SIZES
    for key, value in sizes.items():  # an option given on the command line wins
        if getattr(args, key) is None:
            setattr(args, key, value)
    check_output_folder("--out", args.out)
    out = Path(args.out)
    with user_errors(), staged_folder(out) as staging:  # all the files or none
        status = _demo(args, staging)
    print(f"wrote {out / 'summary.json'}, {out / 'report.md'}, the figures and arranged.glb")
    return status


def _demo(args: argparse.Namespace, out: Path) -> int:
    import numpy as np

    from ilcrf_pyro import plots
    from ilcrf_pyro.arrangement import placements_to_scene
    from ilcrf_pyro.arrangement.evaluation import score
    from ilcrf_pyro.data import load_thor, make_synthetic
    from ilcrf_pyro.data.summary import category_counts, format_table, summarize_scenes
    from ilcrf_pyro.data.thor import balanced_subset
    from ilcrf_pyro.diagnostics import arrangement_diagnostics
    from ilcrf_pyro.labeling.pipeline import label_room
    from ilcrf_pyro.spec import load_model

    timings: dict[str, float] = {}
    show = not args.quiet
    steps = tqdm(total=8, desc="demo", unit="step", disable=not show)

    def done(name: str, start: float) -> None:
        timings[f"{name}_s"] = round(time.perf_counter() - start, 3)
        steps.set_postfix_str(name)
        steps.update()

    start = time.perf_counter()
    synthetic = make_synthetic(args.synthetic, seed=args.seed)
    thor = load_thor()
    done("data", start)

    # 1. learn affordances (the ILCRF) and fit the Obj baseline on all rooms but one
    start = time.perf_counter()
    held_out = _demo_room(synthetic)
    train = [s for s in synthetic if s.id != held_out.id]
    learning = {**DEMO_LEARNING, "seed": args.seed}
    if args.iterations:
        learning["num_iterations"] = args.iterations
    arrangement = dict(DEMO_ARRANGEMENT)
    if args.sweeps:
        arrangement.update(num_sweeps=args.sweeps, burn_in=args.sweeps // 3)
    ilcrf = load_model("ilcrf", learning=learning, arrangement=arrangement).fit(
        train, progress=show)
    baseline = load_model("obj", arrangement=arrangement).fit(train)
    affordances = ilcrf.affordances
    ilcrf.save(out / "model.pt", data=f"synthetic:{args.synthetic}")
    done("learn", start)

    # 2. arrange: take the held-out room's objects of a few categories out, put them back
    start = time.perf_counter()
    present = Counter(o.category for o in held_out.objects if o.category in ilcrf.categories
                      and o.category in baseline.categories)
    chosen = _placeable(held_out, sorted(present, key=lambda c: (-present[c], c)),
                        ilcrf.support, ilcrf.spec.arrangement)[:3]
    if not chosen:
        raise UserError(f"room {held_out.id!r} has no object the models can put back")
    scene = held_out.without_objects(set(chosen))
    categories = [o.category for o in held_out.objects if o.category in chosen]
    truth = np.array([o.position for o in held_out.objects if o.category in chosen])
    results, errors = {}, {}
    for fitted in tqdm((ilcrf, baseline), desc="arrange", disable=not show, leave=False):
        result = fitted.arrange(scene, categories, seed=args.seed)
        predicted = np.array([p.position for p in result.placements])
        location, height = score(categories, predicted, truth)
        results[fitted.name] = result
        errors[fitted.name] = {"location_m": round(location, 4), "height_m": round(height, 4)}
    done("arrange", start)

    # 3. label a held-out THOR room from a few training rooms
    start = time.perf_counter()
    labeling_rooms = balanced_subset([s for s in thor if s.room_type in
                                      ("living_room", "bedroom", "kitchen")],
                                     args.label_rooms + 1)
    labeled = label_room(labeling_rooms[:-1], labeling_rooms[-1], seed=args.seed,
                         epochs=args.epochs, progress=show)
    done("label", start)

    # 4. diagnostics: a short multi-chain run of the arrangement sampler
    start = time.perf_counter()
    diagnostics = arrangement_diagnostics(scene, categories, ilcrf, num_chains=3,
                                          num_sweeps=args.diag_sweeps,
                                          burn_in=args.diag_sweeps // 4, seed=args.seed,
                                          workers=args.workers, progress=show)
    done("diagnostics", start)

    # 5. figures and the 3D export
    start = time.perf_counter()
    figures = {}
    figure_bar = tqdm(total=8, desc="figures", disable=not show, leave=False)

    def figure(key: str, make) -> None:
        figures[key] = make().name
        figure_bar.update()

    shown_classes = [c for c in chosen if c in affordances.classes][:3] or \
        list(affordances.classes)[:3]
    figure("affordances", lambda: plots.save_affordances(
        affordances, out / "affordances.png", shown_classes, resolution=0.1))
    pair = (shown_classes[0], shown_classes[1] if len(shown_classes) > 1 else shown_classes[0])
    figure("relations", lambda: plots.save_relations(affordances, [pair], out / "relations.png",
                                                     resolution=0.15, num_yaws=4))
    figure("learning_progress", lambda: plots.save_learning_progress(
        affordances, shown_classes[0], out / "learning_progress.png", resolution=0.15))
    figure("learning_traces", lambda: plots.save_learning_traces(
        affordances, out / "learning_traces.png"))
    for name, result in results.items():
        figure(f"arrangement_{name}", lambda name=name, result=result: arrangement_png(
            out / f"arrangement_{name}.png", scene, result, f"{name}: {held_out.id}"))
    used = sorted({i for row in (labeled["segments"]) for i in
                   ([labeled["classes"].index(row["predicted"])] +
                    ([labeled["classes"].index(row["truth"])] if row["truth"] else []))})
    confusion = np.asarray(labeled["confusion"])[np.ix_(used, used)]
    figure("confusion", lambda: plots.save_confusion(
        confusion, [labeled["classes"][i] for i in used], out / "confusion.png",
        title=f"labeling {labeled['scene']}"))
    rooms_shown = _one_per_room_type(synthetic) + _one_per_room_type(thor)
    figure("rooms_top", lambda: plots.save_rooms_top(rooms_shown, out / "rooms_top.png", ncols=4))
    figure_bar.close()
    glb = export_glb(out / "arranged.glb", scene, results["ilcrf"])
    placements_to_scene(scene, results["ilcrf"]).save(out / "arranged_scene.json")
    done("figures", start)

    # 6. summary.json and report.md
    start = time.perf_counter()
    rows = summarize_scenes(synthetic, "synthetic") + summarize_scenes(thor, "ai2thor")
    diag = {name: {key: _finite(value) for key, value in stats.items()}
            for name, stats in diagnostics.summary.items()
            if not name.startswith("placement") and not name.startswith("num_types")}
    summary = {
        "seed": args.seed,
        "table": rows,
        "synthetic_categories": dict(category_counts(synthetic).most_common()),
        "thor_categories": dict(category_counts(thor).most_common()),
        "learning": {"classes": list(affordances.classes), "train_rooms": len(train),
                     "settings": learning,
                     "log_joint_trace": [round(float(v), 3)
                                         for v in affordances.log_joint_trace],
                     "num_humans_trace": [int(v) for v in affordances.num_humans_trace]},
        "arrangement": {"room": held_out.id, "categories": categories, "settings": arrangement,
                        "errors": errors,
                        "placements": {name: placements_json(r) for name, r in
                                       results.items()}},
        "labeling": {key: labeled[key] for key in ("scene", "train_rooms", "accuracy",
                                                   "micro", "macro_precision", "macro_recall",
                                                   "num_scored", "use_affordances",
                                                   "timings")},
        "diagnostics": {"num_chains": 3, "num_sweeps": args.diag_sweeps,
                        "burn_in": args.diag_sweeps // 4, "summary": diag},
        "figures": figures, "glb": glb.name, "model": "model.pt",
        "rooms_shown": [s.id for s in rooms_shown],
        "timings": timings,
    }
    write_text(out / "report.md", _report(summary))
    done("report", start)
    steps.close()
    timings["total_s"] = round(sum(v for k, v in timings.items() if k != "total_s"), 3)
    write_json(out / "summary.json", summary)
    print(format_table(rows))
    print(f"\narrangement of {len(categories)} objects in {held_out.id} "
          f"(location error, m): " + ", ".join(f"{n} {e['location_m']:.2f}"
                                               for n, e in errors.items()))
    print(f"labeling {labeled['scene']}: {labeled['accuracy']:.1f} % of "
          f"{labeled['num_scored']} segments")
    print(f"\n{len(figures)} figures and {glb.name} in {timings['total_s']:.0f} s")
    return 0


def _demo_room(scenes):
    """The room the demo arranges: the first one with the most small objects."""
    return max(scenes, key=lambda s: (len(set(o.category for o in s.objects)), -scenes.index(s)))


def _placeable(room, categories: list[str], support, settings) -> list[str]:
    """The ``categories`` with a placement in ``room`` once all of them are taken out (at
    the candidate ``settings``, an :class:`~ilcrf_pyro.arrangement.ArrangementSettings`)."""
    from ilcrf_pyro.arrangement import placement_candidates

    scene = room.without_objects(set(categories))
    keep = []
    for category in categories:
        try:
            placement_candidates(scene, category, support, grid_step=settings.grid_step,
                                 num_yaws=settings.num_yaws)
        except ValueError:
            continue
        keep.append(category)
    return keep


def _finite(value):
    value = float(value)
    return round(value, 4) if math.isfinite(value) else None


def _report(summary: dict) -> str:
    fig = summary["figures"]
    arr, lab = summary["arrangement"], summary["labeling"]
    lines = ["# ilcrf demo", "",
             f"Seed {summary['seed']}; {summary['learning']['train_rooms']} synthetic training "
             f"rooms; timings (s): " + ", ".join(f"{k[:-2]} {v:.1f}"
                                                 for k, v in summary["timings"].items()), "",
             "## Rooms", "", f"![rooms]({fig['rooms_top']})", "",
             "## Learned affordances", "",
             "Classes: " + ", ".join(summary["learning"]["classes"]), "",
             f"![affordances]({fig['affordances']})", "",
             f"![relation]({fig['relations']})", "",
             f"![learning progress]({fig['learning_progress']})", "",
             f"![learning traces]({fig['learning_traces']})", "",
             "## Arrangement", "",
             f"Room `{arr['room']}`: its {', '.join(sorted(set(arr['categories'])))} were "
             "taken out and put back.", "",
             "| model | location error (m) | height error (m) |", "|---|---|---|"]
    lines += [f"| {name} | {e['location_m']:.3f} | {e['height_m']:.3f} |"
              for name, e in arr["errors"].items()]
    lines += [""] + [f"![{key}]({name})" for key, name in fig.items()
                     if key.startswith("arrangement_")]
    lines += ["", f"3D export: [{summary['glb']}]({summary['glb']})", "",
              "## Labeling", "",
              f"THOR room `{lab['scene']}` labeled after training on "
              f"{len(lab['train_rooms'])} rooms: {lab['accuracy']:.1f} % of "
              f"{lab['num_scored']} segments correct.", "",
              f"![confusion]({fig['confusion']})", "",
              "## Diagnostics (3 chains)", "", "| quantity | R-hat | ESS bulk |", "|---|---|---|"]
    from ilcrf_pyro.diagnostics import RHAT_MIXED, unmixed

    table = summary["diagnostics"]["summary"]
    for name, stats in table.items():
        lines.append(f"| {name} | {_num(stats.get('rhat'))} | {_num(stats.get('ess_bulk'))} |")
    not_mixed = unmixed(table)
    if not_mixed:
        lines += ["", f"**Warning: the chains have not mixed** (R-hat above {RHAT_MIXED} for "
                  f"{', '.join(not_mixed)}): these short chains disagree, so read the "
                  f"arrangement above as one sample, not the posterior; run longer chains "
                  f"(`arrangement_diagnostics(..., num_sweeps=...)`) before trusting it."]
    return "\n".join(lines) + "\n"


def _num(value) -> str:
    return "n/a" if value is None else f"{value:.3g}"


def _one_per_room_type(scenes):
    chosen: dict[str, object] = {}
    for scene in scenes:
        chosen.setdefault(scene.room_type, scene)
    return list(chosen.values())


