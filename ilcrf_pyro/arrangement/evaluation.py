"""The paper's arrangement evaluation (Section 6.2): scenarios, metrics, cross-validation.

* Folds: rooms are split into ``num_folds`` folds by a seeded permutation; each fold's
  rooms are the test rooms of one split and are never seen by its training.
* Scenarios: ``"partially_filled"``: for each evaluated type present in a test room,
  every instance of it is removed and that many objects of the type are arranged back
  (the rest of the room stays); ``"empty"``: all small objects are removed and the
  room's objects of the evaluated types are arranged all together.
* Metrics (the notes): each predicted object's *location error* is the horizontal
  distance to the nearest ground-truth instance of its type, its *height error* the
  absolute height difference to that instance; averaged over the objects of a type,
  then over the types of a room (one arrangement task), then over the test rooms of a
  fold; the table reports the mean and the standard deviation over folds.
* Evaluated types: categories that every compared variant can place in the fold
  (a known support type and, for human variants, a learned Theta), restricted to
  ``types`` (e.g. the paper's 19 categories).
* Oracle humans (:class:`OracleHumans`): a variant given the rooms' true humans as its
  candidate set C (e.g. the synthetic rooms' occupants,
  :func:`~ilcrf_pyro.human_recovery.occupant_candidates`), at test only, in learning
  too (the ceiling of the human term), or in learning only (the humans inferred at test,
  as the variant would be used): the three split the gap between a variant and its
  ceiling into what learning Theta from inferred humans loses and what inferring the
  test rooms' humans loses.
* Nested selection (:class:`Tuned`): a variant whose settings are chosen per outer fold
  among a grid, by the mean location error on validation folds cut from that fold's
  training rooms (the test rooms are never seen); the output records the choice and
  every candidate's validation errors. :class:`HumanTermsChosen` chooses the same way,
  per learned class, whether the class's human-object factor is on or off.
* Paired comparisons (:func:`paired_comparison`): two variants are compared task by task
  (the same fold, seed, room, scenario and requested categories), with the Wilcoxon
  signed-rank test of the per-task errors and a paired bootstrap over the rooms (the
  tasks of a room resampled together), not by their means against a fold std.

Work is split into (fold, variant, seed) tasks, each a fit on the fold's training rooms
and the arrangements of its test rooms with chains seeded by the seed; they run through
:func:`ilcrf_pyro.distributed.run_tasks` (in-process, a Dask ``LocalCluster`` or an
existing scheduler), optionally written to and resumed from a results folder.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from scipy import stats

from ilcrf_pyro.arrangement.algorithm import ALL_CLASSES, ArrangementSettings
from ilcrf_pyro.arrangement.placements import SupportModel, placement_candidates
from ilcrf_pyro.checks import check_int
from ilcrf_pyro.distributed import Task, run_tasks
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.resampling import group_bootstrap
from ilcrf_pyro.scene import Scene
from ilcrf_pyro.spec import ModelSpec

if TYPE_CHECKING:
    from ilcrf_pyro.arrangement.fitted import FittedModel

SCENARIOS = ("partially_filled", "empty")


@dataclass(frozen=True, eq=False)
class OracleHumans:
    """``spec`` with the true humans of the rooms as its candidate set C.

    Attributes:
        spec: a variant with humans.
        humans: ``{room id: candidate set}`` for every room it is evaluated on (and,
            with ``in_learning``, trained on).
        in_learning: the affordances are learned from these humans (else from the
            training rooms' lattices, as ``spec`` learns them).
        at_test: the test rooms' humans are these (else inferred on their lattices, as
            ``spec`` arranges); at least one of the two.
        test_humans: the test rooms' sets where they differ from ``humans`` (e.g. the
            occupants in learning and :func:`~ilcrf_pyro.human_recovery.occupant_places`
            at test); only with ``at_test``.
        label: the row's name is ``<spec>_oracle_<label>`` (default: from the two flags,
            :attr:`name`).
    """

    spec: ModelSpec
    humans: Mapping[str, HumanCandidates]
    in_learning: bool
    at_test: bool = True
    test_humans: Mapping[str, HumanCandidates] | None = None
    label: str | None = None

    def __post_init__(self) -> None:
        if not self.spec.uses_humans:
            raise ValueError(f"OracleHumans: model {self.spec.name!r} has no humans to give")
        if not (self.in_learning or self.at_test):
            raise ValueError(f"OracleHumans {self.spec.name!r}: oracle humans neither in "
                             f"learning nor at test is the model itself")
        if self.test_humans is not None and not self.at_test:
            raise ValueError(f"OracleHumans {self.spec.name!r}: test_humans need at_test")
        if self.label is not None and not re.fullmatch(r"[a-z0-9_]+", str(self.label)):
            raise ValueError(f"OracleHumans {self.spec.name!r}: label must be lower-case "
                             f"letters, digits and '_', got {self.label!r}")

    @property
    def name(self) -> str:
        """``<spec>_oracle_<label>``; without a label ``<spec>_oracle_test`` (at test only),
        ``<spec>_oracle_learning`` (in learning and at test) or
        ``<spec>_oracle_learning_only``."""
        if self.label is not None:
            return f"{self.spec.name}_oracle_{self.label}"
        if not self.at_test:
            return f"{self.spec.name}_oracle_learning_only"
        return f"{self.spec.name}_oracle_{'learning' if self.in_learning else 'test'}"

    def room_humans(self, room: Scene) -> HumanCandidates:
        """The humans of ``room`` (``ValueError`` naming it if there are none)."""
        return self._humans_of(room, self.humans)

    def test_room_humans(self, room: Scene) -> HumanCandidates:
        """The humans of test room ``room``: ``test_humans``' where given, else
        :meth:`room_humans`."""
        return self._humans_of(room, self.humans if self.test_humans is None
                               else self.test_humans)

    def _humans_of(self, room: Scene, humans: Mapping[str, HumanCandidates]) -> HumanCandidates:
        if room.id not in humans:
            raise ValueError(f"OracleHumans {self.name!r}: no humans for scene {room.id!r}")
        return humans[room.id]


@dataclass(frozen=True, eq=False)
class Tuned:
    """``variant`` with its settings chosen on validation folds (nested cross-validation).

    Attributes:
        variant: a model or a model with oracle humans.
        grid: the candidate settings, each ``{key: value}`` of
            :meth:`~ilcrf_pyro.spec.ModelSpec.with_settings` (at least one).
        inner_folds: validation folds cut from each outer fold's training rooms.

    In each outer fold, every candidate is fitted on the other inner folds and scored on
    each validation fold (its room-averaged location error, the mean over the scenarios
    and the inner folds); the lowest wins (ties: the first in ``grid``), is refitted on
    all the training rooms and tested.
    """

    variant: ModelSpec | OracleHumans
    grid: tuple[dict, ...]
    inner_folds: int = 3

    def __post_init__(self) -> None:
        if isinstance(self.grid, Sequence) and not isinstance(self.grid, str):
            object.__setattr__(self, "grid", tuple(self.grid))
        if not self.grid or not all(isinstance(c, dict) for c in self.grid):
            raise ValueError(f"Tuned {self.name!r}: grid must be a non-empty sequence of "
                             f"setting dicts, got {self.grid!r}")
        for candidate in self.grid:
            self.candidate(candidate)  # a bad key or value fails here, not in a worker
        check_int("inner_folds", self.inner_folds, 2, f"Tuned {self.name!r}")

    @property
    def name(self) -> str:
        return self.variant.name

    def candidate(self, settings: dict) -> ModelSpec | OracleHumans:
        """The variant with ``settings``."""
        if isinstance(self.variant, OracleHumans):
            return dataclasses.replace(self.variant,
                                       spec=self.variant.spec.with_settings(**settings))
        return self.variant.with_settings(**settings)

    def select(self, train: Sequence[Scene], scenarios: Sequence[str],
               types: Iterable[str] | None, known: Sequence[str] | None,
               seed: int) -> tuple[dict, list[dict]]:
        """The winning settings on ``train``'s validation folds and every candidate's
        ``{"settings", "location_m", "height_m"}`` (means over scenarios and folds)."""
        parts = folds(train, self.inner_folds, seed)
        scores = []
        for settings in self.grid:
            variant = self.candidate(settings)
            values = []
            for part in parts:
                inner_train = [room for i, room in enumerate(train) if i not in set(part)]
                output = evaluate_fold(variant, inner_train, [train[i] for i in part],
                                       scenarios, types, known=known, seed=seed)
                values += [fold_means(output["rows"], scenario) for scenario in scenarios]
            location, height = _nanmean(np.array(values, dtype=float), axis=0)
            scores.append({"settings": dict(settings), "location_m": float(location),
                           "height_m": float(height)})
        finite = [k for k, score in enumerate(scores) if math.isfinite(score["location_m"])]
        best = min(finite, key=lambda k: scores[k]["location_m"]) if finite else 0
        return dict(self.grid[best]), scores


@dataclass(frozen=True, eq=False)
class HumanTermsChosen:
    """``variant`` with each learned class's human-object factor on (w = 1) or off (w = 0:
    its objects ignore the humans), chosen per class on validation folds cut from each
    outer fold's training rooms (nested cross-validation; the test rooms are never seen).

    Attributes:
        variant: a model with humans.
        inner_folds: validation folds cut from each outer fold's training rooms.

    In each outer fold the variant is fitted on the other inner folds and arranges each
    validation fold twice, with every human term on and with all of them off
    (``human_weights = {"*": 0}``, :class:`~ilcrf_pyro.arrangement.algorithm.
    ArrangementSettings`); a class's term is switched off where its objects' mean
    location error, pooled over the scenarios and the validation folds, is lower without
    it. The two arrangements of a validation fold share one fit. The choice is refitted
    on all the training rooms and tested; the output records, per class, both validation
    errors and the number of objects behind them.
    """

    variant: ModelSpec
    inner_folds: int = 3

    def __post_init__(self) -> None:
        if not isinstance(self.variant, ModelSpec) or not self.variant.uses_humans:
            raise ValueError(f"HumanTermsChosen: the variant must be a model with humans, got "
                             f"{getattr(self.variant, 'name', self.variant)!r}")
        check_int("inner_folds", self.inner_folds, 2, f"HumanTermsChosen {self.name!r}")

    @property
    def name(self) -> str:
        return self.variant.name

    def candidate(self, settings: dict) -> ModelSpec:
        """The variant with ``settings`` (the chosen ``human_weights``)."""
        return self.variant.with_settings(**settings)

    def select(self, train: Sequence[Scene], scenarios: Sequence[str],
               types: Iterable[str] | None, known: Sequence[str] | None,
               seed: int) -> tuple[dict, dict]:
        """``({"human_weights": {class: 0.0, ...}}, {class: {"on", "off", "objects"}})``:
        the classes switched off and every class's validation location errors."""
        totals: dict[str, np.ndarray] = {}
        for part in folds(train, self.inner_folds, seed):
            inner_train = [room for i, room in enumerate(train) if i not in set(part)]
            fitted = self.variant.fit(inner_train)
            evaluated = _evaluated(fitted, types, known)
            validation = [train[i] for i in part]
            for column, weights in enumerate(({}, {ALL_CLASSES: 0.0})):
                rows = arranged_rows(fitted, validation, scenarios, evaluated, seed=seed,
                                     human_weights=weights)
                for cat, (location, _, count) in category_errors(rows).items():
                    total = totals.setdefault(fitted.affordance_class(cat), np.zeros((2, 2)))
                    total[column] += (location, count)
        record = {name: {"on": float(t[0, 0] / t[0, 1]), "off": float(t[1, 0] / t[1, 1]),
                         "objects": int(t[0, 1])} for name, t in sorted(totals.items())}
        off = {name: 0.0 for name, r in record.items() if r["off"] < r["on"]}
        return {"human_weights": off}, record


def folds(rooms: Sequence[Scene], num_folds: int, seed: int = 0) -> list[list[int]]:
    """Room indices of each test fold: a seeded permutation cut into ``num_folds`` parts."""
    if len(rooms) < 2:
        raise ValueError(f"cross-validation needs at least 2 rooms (one per fold at least), "
                         f"got {len(rooms)}")
    if isinstance(num_folds, bool) or not isinstance(num_folds, int) or \
            not 2 <= num_folds <= len(rooms):
        raise ValueError(f"num_folds must be an integer in [2, {len(rooms)}] (the number of "
                         f"rooms), got {num_folds!r}")
    order = np.random.default_rng(seed).permutation(len(rooms))
    return [sorted(part.tolist()) for part in np.array_split(order, num_folds)]


def placement_errors(predicted: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Mean location and height error of ``predicted`` ``(n, 3)`` against ``truth`` ``(m, 3)``."""
    predicted, truth = np.asarray(predicted, float), np.asarray(truth, float)
    gap = np.linalg.norm(predicted[:, None, :2] - truth[None, :, :2], axis=-1)
    nearest = gap.argmin(1)
    location = gap[np.arange(len(predicted)), nearest]
    height = np.abs(predicted[:, 2] - truth[nearest, 2])
    return float(location.mean()), float(height.mean())


def tasks(room: Scene, scenario: str, types: Iterable[str], support: SupportModel, *,
          grid_step: float = ArrangementSettings.grid_step,
          num_yaws: int = ArrangementSettings.num_yaws,
          ) -> list[tuple[Scene, list[str], np.ndarray]]:
    """The arrangement tasks of one room: ``(input scene, categories, truth (n, 3))``.

    ``partially_filled``: one task per evaluated type present (truth: its instances);
    ``empty``: one task with every evaluated object (truth: all of them, matched per type
    by :func:`score`). A type is left out of a room when the room has no surface of the
    support types ``support`` learned for it (a book in a room without shelf, desk or
    table, or none with a free placement at ``grid_step``, ``num_yaws``, the candidate
    settings of the models that arrange it): no variant could place it.
    """
    grid = {"grid_step": grid_step, "num_yaws": num_yaws}
    types = set(types)
    present = sorted({obj.category for obj in room.objects} & types)
    if scenario == "partially_filled":
        out = []
        for cat in present:
            scene = room.without_objects({cat})
            if _placeable(scene, cat, support, grid):
                truth = np.array([o.position for o in room.objects if o.category == cat])
                out.append((scene, [cat] * len(truth), truth))
        return out
    if scenario == "empty":
        scene = room.without_objects(None)
        usable = {cat for cat in present if _placeable(scene, cat, support, grid)}
        objects = [o for o in room.objects if o.category in usable]
        if not objects:
            return []
        return [(scene, [o.category for o in objects], np.array([o.position for o in objects]))]
    raise ValueError(f"unknown scenario {scenario!r}; use one of {SCENARIOS}")


def _placeable(scene: Scene, category: str, support: SupportModel, grid: dict) -> bool:
    try:
        placement_candidates(scene, category, support, **grid)
    except ValueError:
        return False
    return True


def score(categories: list[str], predicted: np.ndarray, truth: np.ndarray,
          ) -> tuple[float, float]:
    """One task's errors: per type, predicted vs the true instances of that type; mean over
    types."""
    categories = np.asarray(categories)
    rows = [placement_errors(predicted[categories == cat], truth[categories == cat])
            for cat in sorted(set(categories.tolist()))]
    return float(np.mean([r[0] for r in rows])), float(np.mean([r[1] for r in rows]))


def evaluate_fold(variant: ModelSpec | OracleHumans | Tuned | HumanTermsChosen,
                  train: Sequence[Scene],
                  test: Sequence[Scene], scenarios: Sequence[str], types: Iterable[str] | None,
                  *, known: Sequence[str] | None = None, seed: int = 0,
                  learning_seed: int | None = None) -> dict:
    """Fit ``variant`` on ``train``; arrange every task of ``test``.

    Args:
        variant: a model, a model with oracle humans (:class:`OracleHumans`) or one whose
            settings are chosen on validation folds of ``train`` (:class:`Tuned`,
            :class:`HumanTermsChosen`).
        known: the types to evaluate (default: those the fitted variant can place,
            within ``types``).
        seed: the arrangement chains' seed; learning_seed: the seed of the learning
            chains (:func:`with_learning_seed`), or None: the variant's own.

    Returns ``{"categories": [...], "rows": [{"room", "scenario", "categories",
    "predicted", "truth", "location_m", "height_m"}, ...]}``, for a :class:`Tuned` or
    :class:`HumanTermsChosen` variant also ``"selection": {"chosen": settings,
    "validation": ...}`` (their ``select``).
    """
    torch.set_num_threads(1)
    if learning_seed is not None:
        variant = with_learning_seed(variant, learning_seed)
    if isinstance(variant, (Tuned, HumanTermsChosen)):
        chosen, validation = variant.select(train, scenarios, types, known, seed)
        output = evaluate_fold(variant.candidate(chosen), train, test, scenarios, types,
                               known=known, seed=seed)
        return {**output, "selection": {"chosen": chosen, "validation": validation}}
    oracle = variant if isinstance(variant, OracleHumans) else None
    spec = variant if oracle is None else oracle.spec
    fitted = spec.fit(train, human_sets=None if oracle is None or not oracle.in_learning else {
        room.id: oracle.room_humans(room) for room in train})
    evaluated = _evaluated(fitted, types, known)
    return {"categories": sorted(evaluated),
            "rows": arranged_rows(fitted, test, scenarios, evaluated, seed=seed, oracle=oracle)}


def with_learning_seed(variant: ModelSpec | OracleHumans | Tuned | HumanTermsChosen,
                       seed: int) -> ModelSpec | OracleHumans | Tuned | HumanTermsChosen:
    """``variant`` with ``[learning] seed = seed`` (inside its wrappers too)."""
    if isinstance(variant, ModelSpec):
        return variant.with_settings(learning={"seed": seed})
    if isinstance(variant, OracleHumans):
        return dataclasses.replace(variant, spec=with_learning_seed(variant.spec, seed))
    return dataclasses.replace(variant, variant=with_learning_seed(variant.variant, seed))


def _evaluated(fitted: FittedModel, types: Iterable[str] | None,
               known: Sequence[str] | None) -> set[str]:
    evaluated = set(fitted.categories) if known is None else set(known) & set(
        fitted.categories)
    return evaluated if types is None else evaluated & set(types)


def arranged_rows(fitted: FittedModel, test: Sequence[Scene], scenarios: Sequence[str],
                  evaluated: Iterable[str], *, seed: int = 0,
                  oracle: OracleHumans | None = None, **overrides) -> list[dict]:
    """Every task of ``test`` (:func:`tasks`) arranged by ``fitted`` (``overrides``: settings
    of these arrangements only, as :func:`~ilcrf_pyro.arrangement.algorithm.arrange`
    takes them): ``[{"room", "scenario", "categories", "predicted", "truth",
    "location_m", "height_m"}]``. Task t of room r is seeded ``seed + 1000 r + t``."""
    if overrides:  # validated once, not per task
        fitted = fitted.with_settings(**overrides)
    settings = fitted.spec.arrangement
    grid = {"grid_step": settings.grid_step, "num_yaws": settings.num_yaws}
    rows = []
    for room_index, room in enumerate(test):
        for scenario in scenarios:
            for task_index, (scene, categories, truth) in enumerate(
                    tasks(room, scenario, evaluated, fitted.support, **grid)):
                result = fitted.arrange(
                    scene, categories, seed=seed + 1000 * room_index + task_index,
                    humans=None if oracle is None or not oracle.at_test
                    else oracle.test_room_humans(room))
                predicted = np.array([p.position for p in result.placements])
                location, height = score(categories, predicted, truth)
                rows.append({"room": room.id, "scenario": scenario, "categories": categories,
                             "predicted": predicted.round(4).tolist(),
                             "truth": truth.round(4).tolist(), "location_m": location,
                             "height_m": height})
    return rows


def category_errors(rows: Sequence[dict]) -> dict[str, list[float]]:
    """``{category: [sum of location errors, sum of height errors, objects]}`` over the
    predicted objects of ``rows`` (each against the nearest true instance of its type, as
    :func:`score` scores them)."""
    out: dict[str, list[float]] = {}
    for row in rows:
        categories = np.asarray(row["categories"])
        predicted, truth = np.asarray(row["predicted"]), np.asarray(row["truth"])
        for cat in sorted(set(categories.tolist())):
            mask = categories == cat
            location, height = placement_errors(predicted[mask], truth[mask])
            total = out.setdefault(cat, [0.0, 0.0, 0])
            count = int(mask.sum())
            total[0] += location * count
            total[1] += height * count
            total[2] += count
    return out


def fold_means(rows: list[dict], scenario: str) -> tuple[float, float]:
    """Room-averaged errors of one fold's rows for ``scenario`` (tasks averaged per room)."""
    per_room: dict[str, list[tuple[float, float]]] = {}
    for row in rows:
        if row["scenario"] == scenario:
            per_room.setdefault(row["room"], []).append((row["location_m"], row["height_m"]))
    if not per_room:
        return math.nan, math.nan
    rooms = [np.mean(v, axis=0) for v in per_room.values()]
    return float(np.mean([r[0] for r in rooms])), float(np.mean([r[1] for r in rooms]))


def cross_validate(variants: Sequence[ModelSpec | OracleHumans | Tuned | HumanTermsChosen],
                   rooms: Sequence[Scene], *,
                   num_folds: int = 5, scenarios: Sequence[str] = SCENARIOS,
                   types: Iterable[str] | None = None, seed: int = 0,
                   seeds: Sequence[int] | None = None, workers: int | None = 1,
                   scheduler: str | None = None,
                   results_dir: str | os.PathLike | None = None, resume: bool = False,
                   progress: bool = True,
                   common: Callable[[int], Sequence[str]] | None = None,
                   seed_learning: bool = False) -> dict:
    """Cross-validate every variant (module docstring).

    Args:
        variants: the variants to compare (distinct names): models,
            :class:`OracleHumans` or :class:`Tuned`.
        rooms: all rooms; folds are cut from them with ``seed``.
        types: the types that may be evaluated (default: any placeable).
        seeds: the arrangement chains' seeds, one task per seed (default: ``[seed]``); a
            fold's errors are averaged over them.
        seed_learning: each task's seed also seeds its learning (``[learning] seed``), so
            that the seeds are replicates of the whole fit, not of the test chains only.
        common: ``fold -> types`` to evaluate in that fold (default: the types that a
            support model fitted on the fold's training rooms knows, within ``types``);
            the same set for every variant, so that their numbers are comparable.
        workers, scheduler, results_dir, resume, progress: where and how the (fold,
            variant, seed) tasks run (:func:`~ilcrf_pyro.distributed.run_tasks`; 1 worker:
            in this process).

    Returns ``{"table": {scenario: {name: {"location_m", "location_std", "height_m",
    "height_std", "per_fold": [[loc, height], ...]}}}, "folds": [[room ids]],
    "categories": {fold: [...]}, "predictions": {name: [rows with "fold", "seed"]},
    "seeds": [...], "selection": {name: [{"fold", "seed", "chosen", "validation"}]} (the
    :class:`Tuned` and :class:`HumanTermsChosen` variants' choices), "failures":
    [{"fold", "model", "seed", "error"}, ...]}``; with more than one seed a row also has
    ``"per_seed"`` (``[loc, height]`` per seed, means over folds). A failed task's rows
    are missing; a statistic is None (JSON null) where no fold had a task of its scenario.
    """
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        raise ValueError(f"variant names must be distinct, got {names}")
    for scenario in scenarios:
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; use one of {SCENARIOS}")
    seeds = [seed] if seeds is None else [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct and at least one, got {seeds}")
    types = None if types is None else sorted(set(types))
    parts = folds(rooms, num_folds, seed)
    jobs = []
    for f, test_index in enumerate(parts):
        test = [rooms[i] for i in test_index]
        train = [room for i, room in enumerate(rooms) if i not in set(test_index)]
        known = _common_types(train, types) if common is None else list(common(f))
        jobs += [Task({"fold": f, "model": v.name, "seed": s},
                      (v, train, test, list(scenarios), types),
                      {"known": known, "seed": s, "learning_seed": s if seed_learning else None})
                 for v in variants for s in seeds]
    report = run_tasks(jobs, evaluate_fold, scheduler=scheduler, workers=workers,
                       results_dir=results_dir, resume=resume, progress=progress,
                       description="folds x models x seeds")
    predictions: dict = {name: [] for name in names}
    categories: dict = {}
    selection: dict = {}
    for job, output in zip(jobs, report.results, strict=True):
        if output is not None:
            f, name, s = job.key["fold"], job.key["model"], job.key["seed"]
            categories[f] = output["categories"]
            predictions[name] += [{**row, "fold": f, "seed": s} for row in output["rows"]]
            if "selection" in output:
                selection.setdefault(name, []).append(
                    {"fold": f, "seed": s, **output["selection"]})
    table: dict = {scenario: {} for scenario in scenarios}
    for scenario in scenarios:
        for name in names:
            means = np.array([[fold_means([r for r in predictions[name]
                                           if r["fold"] == f and r["seed"] == s], scenario)
                               for s in seeds] for f in range(num_folds)], dtype=float)
            values = _nanmean(means, axis=1)  # (folds, 2): over seeds
            table[scenario][name] = {
                "location_m": _stat(values[:, 0], np.mean),
                "location_std": _stat(values[:, 0], np.std),
                "height_m": _stat(values[:, 1], np.mean),
                "height_std": _stat(values[:, 1], np.std),
                "per_fold": _rounded(values)}
            if len(seeds) > 1:
                table[scenario][name]["per_seed"] = _rounded(_nanmean(means, axis=0))
    failures = [{**failure.key, "error": failure.error} for failure in report.failures]
    return {"table": table, "folds": [[rooms[i].id for i in part] for part in parts],
            "categories": categories, "predictions": predictions, "seeds": seeds,
            "seed_learning": seed_learning, "selection": selection, "failures": failures}


def rows_by_task(rows: Iterable[dict]) -> dict[tuple, dict[int, dict]]:
    """One variant's rows (:func:`cross_validate`'s) by task and seed: ``{(scenario, fold,
    room, categories): {seed: row}}``; a task is the same (fold, room, scenario, requested
    categories) under every seed and variant, what the paired comparisons pair."""
    out: dict = {}
    for row in rows:
        task = (row["scenario"], row["fold"], row["room"], tuple(row["categories"]))
        out.setdefault(task, {})[row["seed"]] = row
    return out


def seed_averaged(runs: Sequence[dict[tuple, dict[int, dict]]], task: tuple) -> list[dict]:
    """Each of ``runs`` (:func:`rows_by_task`'s) at ``task``: ``[{"location_m", "height_m"}]``,
    its errors averaged over the seeds that every run has there; ``[]`` where they share
    none (the pairing of :func:`paired_comparison`)."""
    seeds = sorted(set.intersection(*(set(run.get(task, ())) for run in runs)))
    if not seeds:
        return []
    return [{f"{m}_m": float(np.mean([run[task][s][f"{m}_m"] for s in seeds]))
             for m in ("location", "height")} for run in runs]


def paired_comparison(predictions: dict[str, list[dict]], reference: str,
                      scenarios: Sequence[str] = SCENARIOS) -> dict:
    """``reference`` against every other variant, task by task (module docstring).

    Args:
        predictions: ``{variant: rows}`` as :func:`cross_validate` returns them (each row
            with ``fold``, ``seed``, ``room``, ``scenario``, ``categories``,
            ``location_m``, ``height_m``).
        reference: the variant the others are compared with.

    Returns:
        ``{scenario: {variant: {"n", "num_rooms", "p_location", "p_height",
        "p_location_rooms", "p_height_rooms", "mean_diff_location", "mean_diff_height",
        "reference_better_location"}}}``: the tasks both variants have and their rooms,
        the two-sided Wilcoxon signed-rank p-values (ties at zero dropped; 1.0 when every
        pair ties), the p-values of a paired bootstrap over the rooms (each room's tasks
        resampled together, :func:`~ilcrf_pyro.resampling.group_bootstrap`: the tasks of
        one room are not independent, so this is the test whose unit is the room), the
        mean of other minus reference (positive: the reference has the lower error) and
        the share of tasks where the reference's location error is strictly lower. A task
        run under several seeds is one pair: each variant's errors averaged over the
        seeds both variants have.
    """
    if reference not in predictions:
        raise ValueError(f"paired_comparison: no predictions of {reference!r}; have "
                         f"{sorted(predictions)}")
    ours = rows_by_task(predictions[reference])
    others = {name: rows_by_task(rows) for name, rows in predictions.items()
              if name != reference}
    out: dict = {}
    for scenario in scenarios:
        out[scenario] = {}
        for name, tasks in others.items():
            pairs, rooms = [], []
            for task in tasks:
                pair = seed_averaged((ours, tasks), task) if task[0] == scenario else []
                if pair:
                    pairs.append(tuple(pair))
                    rooms.append(task[2])
            entry: dict = {"n": len(pairs), "num_rooms": len(set(rooms))}
            for metric in ("location", "height"):
                diff = np.array([b[f"{metric}_m"] - a[f"{metric}_m"] for a, b in pairs])
                entry[f"p_{metric}"] = _wilcoxon(diff)
                entry[f"mean_diff_{metric}"] = float(diff.mean()) if len(diff) else None
                by_room = group_bootstrap(diff, rooms)
                entry[f"p_{metric}_rooms"] = None if by_room is None else by_room["p"]
            entry["reference_better_location"] = (
                float(np.mean([a["location_m"] < b["location_m"] for a, b in pairs]))
                if pairs else None)
            out[scenario][name] = entry
    return out


def _wilcoxon(diff: np.ndarray) -> float | None:
    """Two-sided Wilcoxon signed-rank p-value of paired differences (None: no pairs)."""
    if len(diff) == 0:
        return None
    if not np.any(diff != 0):
        return 1.0
    return float(stats.wilcoxon(diff, zero_method="wilcox").pvalue)


def _nanmean(values: np.ndarray, axis: int) -> np.ndarray:
    """Mean over ``axis`` of the finite entries (NaN where there are none)."""
    finite = np.isfinite(values)
    count = finite.sum(axis)
    total = np.where(finite, values, 0.0).sum(axis)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _rounded(values: np.ndarray) -> list[list[float | None]]:
    return [[None if math.isnan(v) else round(float(v), 5) for v in row] for row in values]


def _stat(column: np.ndarray, statistic) -> float | None:
    """``statistic`` over the folds that had tasks (None if none had: a JSON null)."""
    finite = column[np.isfinite(column)]
    return float(statistic(finite)) if len(finite) else None


def _common_types(train: Sequence[Scene], types: Iterable[str] | None) -> list[str]:
    """Types with a support known from ``train`` and at least one training instance."""
    known = set(SupportModel().fit(train).categories_)
    return sorted(known if types is None else known & set(types))


__all__ = ["SCENARIOS", "OracleHumans", "Tuned", "cross_validate", "evaluate_fold",
           "fold_means", "folds", "paired_comparison", "placement_errors", "rows_by_task", "score",
           "seed_averaged", "tasks"]
