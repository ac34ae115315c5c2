"""The ``ilcrf`` command line (one sub-command per job; ``ilcrf COMMAND --help``).

* ``ilcrf demo --out DIR``: the main job on the embedded default data (synthetic rooms
  and the AI2-THOR rooms of the procthor package): learn affordances, arrange a room
  with ILCRF and the Obj baseline (its objects taken out and put back), label a THOR
  room's point-cloud segments, run a short multi-chain diagnostic, and write the
  figures, a GLB export, ``summary.json`` and ``report.md`` to DIR.
* ``ilcrf fit``: fit a model variant (``models/*.toml``) on rooms; writes a model file.
* ``ilcrf arrange``: place objects in a scene with a fitted model file.
* ``ilcrf label``: train a CRF labeler on N rooms and label one held-out room's segments.
* ``ilcrf compare``: the model-swap table (cross-validated arrangement errors).
* ``ilcrf plot``: figures from a model file, a learned-affordances file or an
  experiment JSON.

Model files (``ilcrf fit --out model.pt``) hold the fitted pieces as plain tensors,
lists and dicts (``torch.save``; read back with ``weights_only=True``): the variant's
settings, the support model, the psi_oo Gaussians and the learned affordances.

User errors (a missing file, bad JSON, an unknown model or category, a bad argument)
print one line on stderr and exit with status 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from tqdm.auto import tqdm

#: Plot kinds of ``ilcrf plot``.
PLOT_KINDS = ("affordances", "relations", "traces", "progress", "analysis", "confusion")
#: The demo's small settings (chosen so that the whole demo runs in well under 3 minutes
#: on two CPU cores).
DEMO_LEARNING = {"num_iterations": 12, "sweeps_per_iteration": 2, "grid_step": 0.3,
                 "num_yaws": 8}
DEMO_ARRANGEMENT = {"num_sweeps": 40, "burn_in": 10, "grid_step": 0.1, "num_yaws": 8,
                    "human_grid_step": 0.3}


class UserError(ValueError):
    """An error caused by the command's input (reported as one line, exit status 2)."""


# ------------------------------------------------------------------------------ data
def load_scenes(spec: str, *, rooms: int | None = None, seed: int = 0) -> list:
    """Rooms named by ``spec``: ``thor`` (the AI2-THOR rooms; ``rooms``: a balanced
    subset), ``synthetic`` (``rooms`` procedural rooms, default 24), a folder of scene
    JSON files, or one JSON file holding a scene or a list of scenes."""
    from ilcrf_pyro.data import load_thor, make_synthetic
    from ilcrf_pyro.labeling.thor_evaluation import balanced_subset
    from ilcrf_pyro.scene import Scene

    if spec == "thor":
        return balanced_subset(load_thor(), rooms)
    if spec == "synthetic":
        return make_synthetic(rooms or 24, seed=seed)
    path = Path(spec)
    if path.is_dir():
        files = sorted(path.glob("*.json"))
        if not files:
            raise UserError(f"folder {spec!r} holds no .json scene files")
        scenes = [_read_scene(f) for f in files]
    elif path.is_file():
        data = _read_json(path)
        items = data if isinstance(data, list) else [data]
        scenes = []
        for k, item in enumerate(items):
            try:
                scenes.append(Scene.from_dict(item))
            except ValueError as error:
                raise UserError(f"{spec!r}, scene {k}: {error}") from error
    else:
        raise UserError(f"--data {spec!r}: not 'thor', 'synthetic', a folder or a JSON file")
    if not scenes:
        raise UserError(f"{spec!r} holds no scenes")
    return scenes[:rooms] if rooms else scenes


def _read_json(path: Path):
    if not path.is_file():
        raise UserError(f"no such file: {str(path)!r}")
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise UserError(f"{str(path)!r} is not valid JSON ({error})") from error


def _read_scene(path: Path):
    from ilcrf_pyro.scene import Scene

    data = _read_json(Path(path))
    try:
        return Scene.from_dict(data)
    except ValueError as error:
        raise UserError(f"{str(path)!r}: not a scene ({error})") from error


# ------------------------------------------------------------------------------ model files
def load_fitted(path: str | os.PathLike):
    """The :class:`~ilcrf_pyro.variants.FittedVariant` in a model file (``ilcrf fit``)."""
    from ilcrf_pyro.variants import FittedVariant

    return FittedVariant.load(path)


def load_affordances(path: str | os.PathLike):
    """Learned affordances from a model file (``ilcrf fit``) or a
    :meth:`~ilcrf_pyro.learning.LearnedAffordances.save` file."""
    from ilcrf_pyro.learning import LearnedAffordances
    from ilcrf_pyro.variants import MODEL_FORMAT, read_model_record

    record = read_model_record(path)
    if record.get("format") == MODEL_FORMAT:
        if record.get("affordances") is None:
            raise UserError(f"{str(path)!r}: model {record['variant'].get('name')!r} has no "
                            "learned affordances (it has no humans)")
        record = record["affordances"]
    return LearnedAffordances.from_dict(record, repr(str(path)))


# ------------------------------------------------------------------------------ fit
def _fit(args: argparse.Namespace) -> int:
    variant = _variant(args.model, args)
    scenes = load_scenes(args.data, rooms=args.rooms, seed=args.seed)
    print(f"fitting {variant.name} on {len(scenes)} rooms ({args.data})", file=sys.stderr)
    start = time.perf_counter()
    fitted = variant.fit(scenes, progress=not args.quiet)
    path = fitted.save(args.out, data=args.data)
    print(f"wrote {path} ({variant.name}, {len(fitted.categories)} placeable categories, "
          f"{time.perf_counter() - start:.1f} s)")
    return 0


def _variant(name: str, args: argparse.Namespace):
    from ilcrf_pyro.variants import load_model

    learning = {"seed": args.seed}
    if getattr(args, "iterations", None):
        learning["num_iterations"] = args.iterations
    if getattr(args, "learn_grid", None):
        learning["grid_step"] = args.learn_grid
    try:
        return load_model(name, learning=learning)
    except ValueError as error:
        raise UserError(str(error)) from error


# ------------------------------------------------------------------------------ arrange
def _arrange(args: argparse.Namespace) -> int:
    from ilcrf_pyro.arrangement import placements_to_scene

    fitted = load_fitted(args.model)
    scene = _read_scene(Path(args.scene))
    categories = [c.strip() for c in args.objects.split(",") if c.strip()]
    if not categories:
        raise UserError("--objects: give at least one category, e.g. laptop,mug")
    unknown = sorted(set(categories) - set(fitted.categories))
    if unknown:
        raise UserError(f"unknown object categories {unknown}; the model can place "
                        f"{fitted.categories}")
    settings = _arrange_settings(args)
    start = time.perf_counter()
    result = fitted.arrange(scene, categories, seed=args.seed, **settings)
    seconds = time.perf_counter() - start
    payload = {"model": fitted.name, "scene": scene.id, "seed": args.seed,
               "settings": settings, "seconds": round(seconds, 3),
               "placements": _placements_json(result)}
    _write_json(Path(args.out), payload)
    written = [args.out]
    if args.glb:
        written.append(str(_export_glb(Path(args.glb), scene, result, settings)))
    if args.png:
        written.append(str(_arrangement_png(Path(args.png), scene, result, settings,
                                            f"{fitted.name}: {scene.id}")))
    if args.scene_out:
        placements_to_scene(scene, result).save(args.scene_out)
        written.append(args.scene_out)
    for placed in payload["placements"]:
        x, y, z = placed["position"]
        print(f"{placed['category']:>16s} at ({x:6.2f}, {y:6.2f}, {z:5.2f}) on "
              f"{placed['support'] or 'floor'}  (density mass near it "
              f"{placed['density']['mass_within_0.25m']:.2f})")
    print(f"wrote {', '.join(written)}")
    return 0


def _arrange_settings(args: argparse.Namespace) -> dict:
    settings = {}
    for key, name in (("num_sweeps", "sweeps"), ("burn_in", "burn_in")):
        if getattr(args, name, None) is not None:
            settings[key] = getattr(args, name)
    if "num_sweeps" in settings and "burn_in" not in settings:
        settings["burn_in"] = settings["num_sweeps"] // 3
    return settings


def _placements_json(result) -> list[dict]:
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


def _human_set(scene, settings: dict):
    from ilcrf_pyro.humans import human_candidates

    return human_candidates(scene, settings.get("human_grid_step", 0.25),
                            settings.get("num_yaws", 8))


def _export_glb(path: Path, scene, result, settings: dict) -> Path:
    from ilcrf_pyro.export import export_scene

    humans = None
    if result.sampled_humans:
        order = result.sampled_humans["count"].argsort()[::-1][:5]
        humans = _human_set(scene, settings).subset(
            result.sampled_humans["candidate"][order].copy())
    return export_scene(path, scene, humans=humans, placements=result)


def _arrangement_png(path: Path, scene, result, settings: dict, title: str) -> Path:
    from ilcrf_pyro.plots import save_arrangement

    humans = _human_set(scene, settings) if result.sampled_humans else None
    return save_arrangement(scene, result, path, humans=humans, title=title)


# ------------------------------------------------------------------------------ label
def label_room(train_scenes: Sequence, test_scene, *, use_affordances: bool = True,
               context: str = "none", seed: int = 0, epochs: int = 8,
               iterations: int = 3, min_count: int = 3, progress: bool = False) -> dict:
    """Train a :class:`CRFLabeler` on ``train_scenes``' point-cloud segments (binned
    appearance, plus Algorithm 1's affordance features if ``use_affordances``) and label
    ``test_scene``'s segments. Returns a JSON-ready dict with per-segment labels, the
    accuracy on the labeled segments and the confusion matrix."""
    import numpy as np

    from ilcrf_pyro.labeling import (
        UNLABELED,
        CRFLabeler,
        QuantileStumps,
        affordance_features,
        labeling_metrics,
    )
    from ilcrf_pyro.labeling.segments import room_segments, thor_label_classes
    from ilcrf_pyro.learning import fit_affordances

    timings: dict = {}
    tick = time.perf_counter()
    classes = thor_label_classes(list(train_scenes), min_count)
    rooms = [room_segments(scene, classes, seed=seed + k, points_per_m2=250.0)
             for k, scene in enumerate(tqdm([*train_scenes, test_scene], desc="segment graphs",
                                            disable=not progress))]
    train, test = rooms[:-1], rooms[-1]
    timings["graphs_s"] = time.perf_counter() - tick
    tick = time.perf_counter()
    stumps = QuantileStumps(5, nodes=True, edges=context != "none").fit(
        [r.graph for r in train])
    graphs = stumps.transform([r.graph for r in rooms])
    k = len(classes)
    if use_affordances:
        labels = np.concatenate([r.graph.labels for r in train])
        present = sorted({classes[c] for c in labels[labels != UNLABELED]})
        learned = fit_affordances([r.training_scene() for r in train], num_iterations=iterations,
                                  sweeps_per_iteration=1, grid_step=0.6, num_yaws=4,
                                  seed=seed, classes=present, progress=progress)
        column = {name: m for m, name in enumerate(classes)}
        cols = [column[name] for name in learned.classes]
        extra = []
        for j, room in enumerate(tqdm(rooms, desc="affordance features", disable=not progress)):
            omega = affordance_features(room, learned, num_sweeps=6, burn_in=2,
                                        seed=seed + j, grid_step=0.6, num_yaws=4)
            full = np.zeros((room.num_segments, k))
            full[:, cols] = omega
            extra.append(full)
        names = tuple(f"affordance_{name}" for name in classes)
        graphs = [g.with_node_features(a, names if g.feature_names is not None else None)
                  for g, a in zip(graphs, extra, strict=True)]
    timings["features_s"] = time.perf_counter() - tick
    tick = time.perf_counter()
    labeler = CRFLabeler(context, num_classes=k, C=10.0, edge_C=1.0, max_epochs=epochs,
                         seed=seed, progress=False).fit(graphs[:-1])
    predicted = np.asarray(labeler.predict([graphs[-1]])[0])
    timings["crf_s"] = time.perf_counter() - tick
    truth = test.graph.labels
    metrics = labeling_metrics(truth, predicted, k)
    names = [o.id for o in test_scene.all_objects] + ["floor"]
    segments = [{"segment": int(i), "object": names[i] if i < len(names) else str(i),
                 "predicted": classes[int(p)],
                 "truth": None if t == UNLABELED else classes[int(t)]}
                for i, (p, t) in enumerate(zip(predicted, truth, strict=True))]
    scored = truth != UNLABELED
    accuracy = float((predicted[scored] == truth[scored]).mean() * 100) if scored.any() \
        else math.nan
    return {"scene": test_scene.id, "train_rooms": [s.id for s in train_scenes],
            "classes": list(classes), "use_affordances": use_affordances, "context": context,
            "accuracy": accuracy, "micro": metrics["micro"],
            "macro_precision": metrics["macro_precision"],
            "macro_recall": metrics["macro_recall"], "num_scored": int(scored.sum()),
            "confusion": np.asarray(metrics["confusion"]).tolist(), "segments": segments,
            "timings": {key: round(v, 3) for key, v in timings.items()}}


def _label(args: argparse.Namespace) -> int:
    scenes = load_scenes(args.data, seed=args.seed)
    by_id = {s.id: s for s in scenes}
    if args.scene in by_id:
        test = by_id[args.scene]
    elif args.scene.endswith(".json") or Path(args.scene).exists():
        test = _read_scene(Path(args.scene))
    else:
        raise UserError(f"--scene {args.scene!r}: no such scene id in --data {args.data!r} "
                        f"(e.g. {scenes[0].id!r}) and no such JSON file")
    from ilcrf_pyro.labeling.thor_evaluation import balanced_subset

    pool = [s for s in scenes if s.id != test.id]
    if args.train > len(pool):
        raise UserError(f"--train {args.train}: only {len(pool)} other rooms in {args.data!r}")
    train = balanced_subset(pool, args.train)
    result = label_room(train, test, use_affordances=not args.no_affordances,
                        context=args.context, seed=args.seed, epochs=args.epochs,
                        iterations=args.iterations, progress=not args.quiet)
    _write_json(Path(args.out), result)
    print(f"{test.id}: {result['accuracy']:.1f} % of {result['num_scored']} labeled segments "
          f"correct (trained on {len(train)} rooms); wrote {args.out}")
    return 0


# ------------------------------------------------------------------------------ compare
def _compare(args: argparse.Namespace) -> int:
    from ilcrf_pyro.arrangement.evaluation import cross_validate

    variants = []
    for name in args.models:
        variant = _variant(name, args)
        learning = {"num_iterations": 2, "sweeps_per_iteration": 1, "grid_step": 0.5,
                    "num_yaws": 4} if args.quick else {}
        arrangement = {"num_sweeps": 12, "burn_in": 4, "grid_step": 0.2, "num_yaws": 4,
                       "human_grid_step": 0.5} if args.quick else {}
        variants.append(variant.with_settings(learning={**learning, **variant.learning,
                                                        **({"num_iterations": args.iterations}
                                                           if args.iterations else {})},
                                              arrangement={**variant.arrangement,
                                                           **arrangement}))
    rooms = args.rooms or (6 if args.quick else None)
    scenes = load_scenes(args.data, rooms=rooms, seed=args.seed)
    folds = args.folds or (2 if args.quick else 5)
    if len(scenes) < folds:
        raise UserError(f"{len(scenes)} rooms cannot make {folds} folds")
    scenarios = ("partially_filled",) if args.quick else ("partially_filled", "empty")
    start = time.perf_counter()
    result = cross_validate(variants, scenes, num_folds=folds, scenarios=scenarios,
                            seed=args.seed, workers=args.workers, progress=not args.quiet)
    result["seconds"] = round(time.perf_counter() - start, 2)
    result["data"], result["quick"] = args.data, bool(args.quick)
    out = Path(args.out)
    _write_json(out / "compare.json", result)
    table = _compare_markdown(result, [v.name for v in variants])
    from ilcrf_pyro.io import atomic_write_text

    atomic_write_text(out / "compare.md", table)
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


# ------------------------------------------------------------------------------ plot
def _plot(args: argparse.Namespace) -> int:
    from ilcrf_pyro import plots

    out = Path(args.out)
    if args.kind == "analysis":
        path = plots.save_analyses([str(p) for p in args.input], out)
    elif args.kind == "confusion":
        data = _read_json(Path(args.input[0]))
        if not isinstance(data, dict) or "confusion" not in data or "classes" not in data:
            raise UserError(f"{args.input[0]!r} holds no 'confusion' and 'classes' (write "
                            "one with 'ilcrf label')")
        confusion = data["confusion"]
        if isinstance(confusion, dict):
            confusion = confusion.get("ilcrf") or next(iter(confusion.values()))
        path = plots.save_confusion(confusion, data["classes"], out)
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
    print(f"wrote {path}")
    return 0


def _classes(text: str | None, affordances) -> list[str]:
    if not text:
        return list(affordances.classes)[:4]
    names = [c.strip() for c in text.split(",") if c.strip()]
    unknown = [c for c in names if c not in affordances.classes]
    if unknown:
        raise UserError(f"unknown classes {unknown}; learned: {list(affordances.classes)}")
    return names


# ------------------------------------------------------------------------------ demo
def _demo(args: argparse.Namespace) -> int:
    import numpy as np

    from ilcrf_pyro import plots
    from ilcrf_pyro.arrangement import placements_to_scene
    from ilcrf_pyro.arrangement.evaluation import score
    from ilcrf_pyro.data import load_thor, make_synthetic
    from ilcrf_pyro.data.summary import category_counts, format_table, summarize_scenes
    from ilcrf_pyro.diagnostics import arrangement_diagnostics
    from ilcrf_pyro.io import atomic_write_text
    from ilcrf_pyro.variants import load_model

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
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
    affordances = ilcrf.model.affordances
    ilcrf.save(out / "model.pt", data=f"synthetic:{args.synthetic}")
    done("learn", start)

    # 2. arrange: take the held-out room's objects of a few categories out, put them back
    start = time.perf_counter()
    present = Counter(o.category for o in held_out.objects if o.category in ilcrf.categories
                      and o.category in baseline.categories)
    chosen = _placeable(held_out, sorted(present, key=lambda c: (-present[c], c)),
                        ilcrf.model.support, arrangement)[:3]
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
    from ilcrf_pyro.labeling.thor_evaluation import balanced_subset

    labeling_rooms = balanced_subset([s for s in thor if s.room_type in
                                      ("living_room", "bedroom", "kitchen")],
                                     args.label_rooms + 1)
    labeled = label_room(labeling_rooms[:-1], labeling_rooms[-1], seed=args.seed,
                         epochs=args.epochs, progress=show)
    done("label", start)

    # 4. diagnostics: a short multi-chain run of the arrangement sampler
    start = time.perf_counter()
    diag_settings = {k: arrangement[k] for k in ("grid_step", "num_yaws", "human_grid_step")}
    diagnostics = arrangement_diagnostics(scene, categories, ilcrf.model, num_chains=3,
                                          num_sweeps=args.diag_sweeps,
                                          burn_in=args.diag_sweeps // 4, seed=args.seed,
                                          workers=args.workers, **diag_settings)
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
        figure(f"arrangement_{name}", lambda name=name, result=result: _arrangement_png(
            out / f"arrangement_{name}.png", scene, result, arrangement,
            f"{name}: {held_out.id}"))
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
    glb = _export_glb(out / "arranged.glb", scene, results["ilcrf"], arrangement)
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
                        "placements": {name: _placements_json(r) for name, r in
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
    atomic_write_text(out / "report.md", _report(summary))
    done("report", start)
    steps.close()
    timings["total_s"] = round(sum(v for k, v in timings.items() if k != "total_s"), 3)
    _write_json(out / "summary.json", summary)
    print(format_table(rows))
    print(f"\narrangement of {len(categories)} objects in {held_out.id} "
          f"(location error, m): " + ", ".join(f"{n} {e['location_m']:.2f}"
                                               for n, e in errors.items()))
    print(f"labeling {labeled['scene']}: {labeled['accuracy']:.1f} % of "
          f"{labeled['num_scored']} segments")
    print(f"\nwrote {out / 'summary.json'}, {out / 'report.md'}, {len(figures)} figures and "
          f"{glb.name} in {timings['total_s']:.0f} s")
    return 0


def _demo_room(scenes):
    """The room the demo arranges: the first one with the most small objects."""
    return max(scenes, key=lambda s: (len(set(o.category for o in s.objects)), -scenes.index(s)))


def _placeable(room, categories: list[str], support, settings: dict) -> list[str]:
    """The ``categories`` with a placement in ``room`` once all of them are taken out."""
    from ilcrf_pyro.arrangement import placement_candidates

    scene = room.without_objects(set(categories))
    keep = []
    for category in categories:
        try:
            placement_candidates(scene, category, support, grid_step=settings["grid_step"],
                                 num_yaws=settings["num_yaws"])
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
    for name, stats in summary["diagnostics"]["summary"].items():
        lines.append(f"| {name} | {_num(stats.get('rhat'))} | {_num(stats.get('ess_bulk'))} |")
    return "\n".join(lines) + "\n"


def _num(value) -> str:
    return "n/a" if value is None else f"{value:.3g}"


def _one_per_room_type(scenes):
    chosen: dict[str, object] = {}
    for scene in scenes:
        chosen.setdefault(scene.room_type, scene)
    return list(chosen.values())


def _write_json(path: Path, payload) -> None:
    from ilcrf_pyro.io import atomic_write_text

    atomic_write_text(path, json.dumps(payload, indent=1, default=_json_default))


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON: {type(value).__name__}")


# ------------------------------------------------------------------------------ parser
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ilcrf`` (one sub-command per job)."""
    hidden = argparse.SUPPRESS
    parser = argparse.ArgumentParser(
        prog="ilcrf", description="ilcrf-pyro: 3D indoor scenes modelled through hidden human "
        "context (Infinite Latent CRFs).")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def common(sub, seed=True):
        sub.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                         help="show tracebacks of errors")
        sub.add_argument("--quiet", action="store_true", help="no progress bars")
        if seed:
            sub.add_argument("--seed", type=int, default=0,
                             help="random seed (default: %(default)s)")

    demo = commands.add_parser(
        "demo", help="the main job on the embedded default data",
        description="Learn affordances on synthetic rooms, arrange a held-out room with ILCRF "
        "and the Obj baseline (its objects taken out and put back), label an AI2-THOR room's "
        "point-cloud segments, run a short 3-chain diagnostic, and write to --out: "
        "affordances.png, relations.png, learning_progress.png, learning_traces.png, "
        "arrangement_ilcrf.png, arrangement_obj.png, confusion.png, rooms_top.png, "
        "arranged.glb, arranged_scene.json, model.pt, summary.json and report.md.")
    demo.add_argument("--out", default="ilcrf-demo", help="output folder (default: %(default)s)")
    demo.add_argument("--synthetic", type=_positive_int, default=24,
                      help="number of synthetic rooms (default: %(default)s)")
    demo.add_argument("--label-rooms", type=_positive_int, default=12,
                      help="THOR training rooms of the labeling step (default: %(default)s)")
    demo.add_argument("--workers", type=_positive_int, default=2,
                      help="processes of the diagnostic chains (default: %(default)s)")
    demo.add_argument("--iterations", type=_positive_int, help=hidden)
    demo.add_argument("--sweeps", type=_positive_int, help=hidden)
    demo.add_argument("--diag-sweeps", type=_positive_int, default=24, help=hidden)
    demo.add_argument("--epochs", type=_positive_int, default=20, help=hidden)
    common(demo)
    demo.set_defaults(run=_demo)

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
    common(fit)
    fit.set_defaults(run=_fit)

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
    common(arr)
    arr.set_defaults(run=_arrange)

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
    lab.set_defaults(run=_label)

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
    cmp_.set_defaults(run=_compare)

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
    plot.set_defaults(run=_plot)
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}") from None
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
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        print(f"ilcrf {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
