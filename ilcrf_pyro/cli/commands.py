"""``ilcrf fit``, ``arrange``, ``label``, ``compare`` and ``plot``."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ilcrf_pyro.cli.common import (
    UserError,
    check_output_folder,
    check_outputs,
    load_affordances,
    load_fitted,
    load_scenes,
    read_json,
    read_scene,
    staged_files,
    staged_folder,
    user_errors,
    write_json,
    write_text,
)


# ------------------------------------------------------------------------------ fit
def run_fit(args: argparse.Namespace) -> int:
    check_outputs({"--out": args.out}, {"--data": args.data, "--model": args.model})
    variant = _variant(args.model, args)
    scenes = load_scenes(args.data, rooms=args.rooms, seed=args.seed)
    print(f"fitting {variant.name} on {len(scenes)} rooms ({args.data})", file=sys.stderr)
    start = time.perf_counter()
    with user_errors():
        fitted = variant.fit(scenes, progress=not args.quiet, device=args.device)
        path = fitted.save(args.out, data=args.data)
    print(f"wrote {path} ({variant.name}, {len(fitted.categories)} placeable categories, "
          f"{time.perf_counter() - start:.1f} s)")
    return 0


def _variant(name: str, args: argparse.Namespace):
    """The model file ``name`` with the command's learning options."""
    from ilcrf_pyro.spec import load_model

    learning = {"seed": args.seed}
    if getattr(args, "iterations", None):
        learning["num_iterations"] = args.iterations
    if getattr(args, "learn_grid", None):
        learning["grid_step"] = args.learn_grid
    with user_errors():
        return load_model(name, learning=learning)


# ------------------------------------------------------------------------------ arrange
def run_arrange(args: argparse.Namespace) -> int:
    from ilcrf_pyro.arrangement import placements_to_scene
    from ilcrf_pyro.export import SUFFIXES

    check_outputs({"--out": args.out, "--glb": args.glb, "--png": args.png,
                   "--scene-out": args.scene_out},
                  {"--model": args.model, "--scene": args.scene})
    for option, text, allowed in (("--glb", args.glb, SUFFIXES), ("--png", args.png, (".png",))):
        if text is not None and Path(text).suffix.lower() not in allowed:
            raise UserError(f"{option} {text}: the suffix must be one of {', '.join(allowed)}")
    fitted = load_fitted(args.model)
    scene = read_scene(Path(args.scene))
    categories = [c.strip() for c in args.objects.split(",") if c.strip()]
    if not categories:
        raise UserError("--objects: give at least one category, e.g. laptop,mug")
    unknown = sorted(set(categories) - set(fitted.categories))
    if unknown:
        raise UserError(f"unknown object categories {unknown}; the model can place "
                        f"{fitted.categories}")
    settings = _arrange_settings(args)
    start = time.perf_counter()
    with user_errors():
        result = fitted.arrange(scene, categories, seed=args.seed, progress=not args.quiet,
                                device=args.device, **settings)
    seconds = time.perf_counter() - start
    payload = {"model": fitted.name, "scene": scene.id, "seed": args.seed,
               "device": args.device, "settings": settings,
               "placements": placements_json(result)}
    targets = [Path(p) for p in (args.out, args.glb, args.png, args.scene_out) if p]
    with user_errors(), staged_files(targets) as staged:  # all the files or none
        write_json(staged[Path(args.out)], payload)
        if args.glb:
            export_glb(staged[Path(args.glb)], scene, result)
        if args.png:
            arrangement_png(staged[Path(args.png)], scene, result, f"{fitted.name}: {scene.id}")
        if args.scene_out:
            placements_to_scene(scene, result).save(staged[Path(args.scene_out)])
    written = [str(p) for p in targets]
    for placed in payload["placements"]:
        x, y, z = placed["position"]
        print(f"{placed['category']:>16s} at ({x:6.2f}, {y:6.2f}, {z:5.2f}) on "
              f"{placed['support'] or 'floor'}  (density mass near it "
              f"{placed['density']['mass_within_0.25m']:.2f})")
    print(f"wrote {', '.join(written)} (arranged in {seconds:.1f} s)")
    return 0


def _arrange_settings(args: argparse.Namespace) -> dict:
    settings = {}
    for key, name in (("num_sweeps", "sweeps"), ("burn_in", "burn_in"), ("answer", "answer"),
                      ("context_weight", "context_weight")):
        if getattr(args, name, None) is not None:
            settings[key] = getattr(args, name)
    if "num_sweeps" in settings and "burn_in" not in settings:
        settings["burn_in"] = settings["num_sweeps"] // 3
    return settings


def placements_json(result) -> list[dict]:
    import numpy as np

    out = []
    for placed, cands, density in zip(result.placements, result.candidates, result.density,
                                      strict=True):
        xy = cands.position[:, :2]
        near = np.linalg.norm(xy - placed.position[:2], axis=1) <= 0.25
        entropy = float(-(density[density > 0] * np.log(density[density > 0])).sum())
        top = np.argsort(-density)[:5]
        out.append({
            "category": placed.category,
            "position": [round(float(v), 4) for v in placed.position],
            "yaw": round(float(placed.yaw), 4), "support": placed.support,
            "size": [round(float(v), 4) for v in placed.size],
            "density": {"candidates": len(cands), "max": float(density.max()),
                        "mass_within_0.25m": float(density[near].sum()),
                        "entropy_nats": entropy,
                        "mean_position": [round(float(v), 4)
                                          for v in density @ cands.position],
                        "top": [{"position": [round(float(v), 4) for v in cands.position[k]],
                                 "p": float(density[k])} for k in top]}})
    return out


def export_glb(path: Path, scene, result) -> Path:
    """The GLB of ``scene`` with the placements and the five most-sampled humans (drawn
    from the candidate set the result's humans index, ``result.human_candidates``)."""
    from ilcrf_pyro.export import export_scene

    humans = None
    if result.sampled_humans:
        order = result.sampled_humans["count"].argsort()[::-1][:5]
        humans = result.human_candidates.subset(
            result.sampled_humans["candidate"][order].copy())
    return export_scene(path, scene, humans=humans, placements=result)


def arrangement_png(path: Path, scene, result, title: str) -> Path:
    """The top view of ``scene`` with the placement densities and the sampled humans."""
    from ilcrf_pyro.plots import save_arrangement

    humans = result.human_candidates if result.sampled_humans else None
    return save_arrangement(scene, result, path, humans=humans, title=title)


# ------------------------------------------------------------------------------ label
def run_label(args: argparse.Namespace) -> int:
    check_outputs({"--out": args.out}, {"--data": args.data, "--scene": args.scene})
    scenes = load_scenes(args.data, seed=args.seed)
    by_id = {s.id: s for s in scenes}
    if args.scene in by_id:
        test = by_id[args.scene]
    elif args.scene.endswith(".json") or Path(args.scene).exists():
        test = read_scene(Path(args.scene))
    else:
        raise UserError(f"--scene {args.scene!r}: no such scene id in --data {args.data!r} "
                        f"(e.g. {scenes[0].id!r}) and no such JSON file")
    from ilcrf_pyro.data.thor import balanced_subset
    from ilcrf_pyro.labeling.pipeline import label_room

    pool = [s for s in scenes if s.id != test.id]
    if args.train > len(pool):
        raise UserError(f"--train {args.train}: only {len(pool)} other rooms in {args.data!r}")
    train = balanced_subset(pool, args.train)
    with user_errors():
        result = label_room(train, test, use_affordances=not args.no_affordances,
                            context=args.context, seed=args.seed, epochs=args.epochs,
                            iterations=args.iterations, progress=not args.quiet)
    write_json(Path(args.out), result)
    print(f"{test.id}: {result['accuracy']:.1f} % of {result['num_scored']} labeled segments "
          f"correct (trained on {len(train)} rooms); wrote {args.out}")
    return 0


# ------------------------------------------------------------------------------ compare
#: ``compare --quick``: small learning and arrangement settings for every compared model
#: (a smoke run).
COMPARE_QUICK_LEARNING = {"num_iterations": 2, "sweeps_per_iteration": 1, "grid_step": 0.5,
                          "num_yaws": 4}
COMPARE_QUICK_ARRANGEMENT = {"num_sweeps": 12, "burn_in": 4, "grid_step": 0.2, "num_yaws": 4,
                             "human_grid_step": 0.5}


def run_compare(args: argparse.Namespace) -> int:
    from ilcrf_pyro.arrangement.evaluation import cross_validate

    check_output_folder("--out", args.out)
    learning = dict(COMPARE_QUICK_LEARNING) if args.quick else {}
    if args.iterations:
        learning["num_iterations"] = args.iterations
    arrangement = COMPARE_QUICK_ARRANGEMENT if args.quick else {}
    with user_errors():
        variants = [_variant(name, args).with_settings(learning=learning,
                                                       arrangement=arrangement)
                    for name in args.models]
    rooms = args.rooms or (6 if args.quick else None)
    scenes = load_scenes(args.data, rooms=rooms, seed=args.seed)
    folds = args.folds or (2 if args.quick else 5)
    if len(scenes) < folds:
        raise UserError(f"--data {args.data}: {len(scenes)} room(s) cannot make {folds} "
                        f"folds (cross-validation needs at least one room per fold; --folds)")
    scenarios = ("partially_filled",) if args.quick else ("partially_filled", "empty")
    start = time.perf_counter()
    with user_errors():
        result = cross_validate(variants, scenes, num_folds=folds, scenarios=scenarios,
                                seed=args.seed, workers=args.workers, progress=not args.quiet)
    result["seconds"] = round(time.perf_counter() - start, 2)
    result["data"], result["quick"] = args.data, bool(args.quick)
    out = Path(args.out)
    table = _compare_markdown(result, [v.name for v in variants])
    with user_errors(), staged_folder(out) as staging:  # both files or neither
        write_json(staging / "compare.json", result)
        write_text(staging / "compare.md", table)
    print(table)
    print(f"wrote {out / 'compare.json'} and {out / 'compare.md'}")
    return 0


def _compare_markdown(result: dict, names: list[str]) -> str:
    lines = [f"# Model swap: arrangement errors ({result['data']}, "
             f"{len(result['folds'])} folds)", ""]
    for scenario, rows in result["table"].items():
        lines += [f"## {scenario.replace('_', ' ')}", "",
                  "| model | location (m) | height (m) |", "|---|---|---|"]
        for name in names:
            row = rows[name]
            lines.append(f"| {name} | {_pm(row['location_m'], row['location_std'])} | "
                         f"{_pm(row['height_m'], row['height_std'])} |")
        lines.append("")
    return "\n".join(lines)


def _pm(mean, std) -> str:
    return "n/a" if mean is None else f"{mean:.3f} ± {std:.3f}"


# ------------------------------------------------------------------------------ data
def run_data(args: argparse.Namespace) -> int:
    from ilcrf_pyro.data.sources import add_cornell, data_sources

    if args.action == "add":
        if args.source is None or args.path is None:
            raise UserError("data add: give the data set and its folder, e.g. 'ilcrf data "
                            "add cornell ~/downloads/cornell_rgbd'")
        with user_errors():
            target = add_cornell(args.path)
        print(f"verified {args.path} and copied it to {target}; load_cornell reads it from "
              f"there")
        return 0
    if args.source is not None or args.path is not None:
        raise UserError("data list takes no further arguments")
    rows = data_sources()
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for row in rows:
        where = f" at {row['path']} ({row['source']})" if row["path"] else ""
        print(f"{row['name']}{where}: {row['status']}")
    return 0


# ------------------------------------------------------------------------------ plot
def run_plot(args: argparse.Namespace) -> int:
    check_outputs({"--out": args.out}, {f"input {k + 1}": p for k, p in enumerate(args.input)})
    if args.kind in ("affordances", "relations"):  # the grid's size, before any work
        from ilcrf_pyro.plots.affordances import box_grid

        try:
            box_grid(args.resolution)
        except ValueError as error:
            raise UserError(f"--resolution: {error}") from None
    with user_errors():
        path = _plot(args, Path(args.out))
    print(f"wrote {path}")
    return 0


def _plot(args: argparse.Namespace, out: Path) -> Path:
    from ilcrf_pyro import plots

    if args.kind == "analysis":
        path = plots.save_analyses([str(p) for p in args.input], out)
    elif args.kind == "confusion":
        confusion, classes = _confusion(Path(args.input[0]))
        path = plots.save_confusion(confusion, classes, out)
    else:
        affordances = load_affordances(args.input[0])
        classes = _classes(args.classes, affordances)
        if args.kind == "affordances":
            path = plots.save_affordances(affordances, out, classes,
                                          resolution=args.resolution)
        elif args.kind == "relations":
            pairs = ([tuple(p.split(":")) for p in args.pairs.split(",")] if args.pairs
                     else [(classes[0], classes[min(1, len(classes) - 1)])])
            for pair in pairs:
                if len(pair) != 2:
                    raise UserError(f"--pairs: write pairs as A:B,C:D, got {':'.join(pair)!r}")
                _classes(",".join(pair), affordances)
            path = plots.save_relations(affordances, pairs, out,
                                        resolution=max(args.resolution, 0.1))
        elif args.kind == "traces":
            path = plots.save_learning_traces(affordances, out)
        else:
            path = plots.save_learning_progress(affordances, classes[0], out)
    return path


def _confusion(path: Path) -> tuple[list, list[str]]:
    """(confusion, class names) from ``ilcrf label`` output, ``table2_thor.json`` (its
    ILCRF row) or ``cornell_<room>.json`` (its best row: context, else node-only)."""
    data = read_json(path)
    if isinstance(data, dict) and "confusion" in data and "classes" in data:
        confusion = data["confusion"]
        if isinstance(confusion, dict):
            confusion = confusion.get("ilcrf") or next(iter(confusion.values()))
        return confusion, data["classes"]
    if isinstance(data, dict) and "class_names" in data and isinstance(data.get("rows"), dict):
        row = data["rows"].get("context") or data["rows"].get("node_only")
        if row and "confusion" in row:
            return row["confusion"], data["class_names"]
    raise UserError(f"{str(path)!r} holds no confusion matrix (write one with 'ilcrf label' "
                    "or experiments/labeling.py)")


def _classes(text: str | None, affordances) -> list[str]:
    if not text:
        return list(affordances.classes)[:4]
    names = [c.strip() for c in text.split(",") if c.strip()]
    unknown = [c for c in names if c not in affordances.classes]
    if unknown:
        raise UserError(f"unknown classes {unknown}; learned: {list(affordances.classes)}")
    return names


