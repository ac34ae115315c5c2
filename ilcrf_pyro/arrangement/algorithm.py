"""Algorithm 2 (arrangement): place new objects in a room with a fitted model.

Given a room and a list of object categories to place, :func:`arrange` reads everything
it needs from the fitted model (:class:`~ilcrf_pyro.arrangement.fitted.FittedModel`): its
specification (:class:`~ilcrf_pyro.spec.ModelSpec`: the :class:`ArrangementSettings`,
the human prior, the engine and its options) and its fitted parts. It

1. builds each requested object's collision-free candidate placements on the support
   types its category uses (``grid_step``, ``num_yaws``); the requested objects are
   not obstacles to each other (their candidate sets are built before any of them is
   placed);
2. hands the task (:class:`ArrangementTask`) to the model's engine
   (:mod:`~ilcrf_pyro.arrangement.engines`), which returns a placement density over
   each object's candidates and, for the chains, the sampled placements and humans;
3. answers, per object, with the engine's choice or by the answer rule
   (``answer``) on the density: by default the density's mode within a neighbourhood
   (:func:`neighbourhood_mode`), the candidate whose ``mode_radius`` neighbourhood
   (default 0.25 m, about one object footprint) holds the most density, the notes'
   answer; or (``"expected_error"``, an option) the candidate with the least expected
   location + height error under the density (:func:`expected_error_answer`). Either is
   always a valid placement.

The ILCRF's engine (``"gibbs"``) is the chain of the arrangement testing phase (the
notes' Table 1: z, h and y sampled, omega the class, Theta learned and fixed); the
baselines of Section 6.2 are other human priors, other engines, or psi_oo switched off
(:mod:`ilcrf_pyro.spec`).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import torch
from scipy.spatial import cKDTree
from tqdm.auto import tqdm

from ilcrf_pyro.arrangement.placements import (
    PlacementCandidates,
    SupportModel,
    placement_candidates,
)
from ilcrf_pyro.checks import CPU, check_choice, check_int, check_nonnegative, check_positive
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.inference.problem import NEW_HUMANS
from ilcrf_pyro.scene import Scene, SceneObject

if TYPE_CHECKING:
    from ilcrf_pyro.arrangement.fitted import FittedModel

#: The one class name of a shared affordance (ILCRF-Aff).
SHARED_CLASS = "object"

#: What psi_ho is normalised over at test (:attr:`ArrangementSettings.psi_normaliser`).
PSI_NORMALISERS = ("space", "placements")

#: How a density becomes the answer (:attr:`ArrangementSettings.answer`).
ANSWER_RULES = ("mode", "expected_error")


@dataclass(frozen=True)
class ArrangementSettings:
    """The settings of :func:`arrange`, validated (a ``models/`` file's ``[arrangement]``).

    Attributes:
        num_sweeps: the engine's budget: Gibbs sweeps in all, SVI steps or NUTS
            iterations; burn_in: the first sweeps, discarded (NUTS: its warm-up).
        grid_step, num_yaws: placement candidates per support surface (metres, yaws).
        human_grid_step: lattice step of the human candidates C.
        human_yaws: yaws per place of the human candidates C; None: ``num_yaws`` (the
            placements' count; :attr:`human_num_yaws` is the one in use).
        mode_radius: neighbourhood radius of the answer's mode, metres.
        new_humans: how the chain engines' (z, y) update offers an object a new human:
            ``"auxiliary"`` (m draws from B_h, Algorithm 8) or ``"integrated"`` (summed
            over C; :func:`~ilcrf_pyro.inference.updates.update_zy`).
        human_weights: ``{class: w}`` (given as a table; kept as sorted ``(class, w)``
            pairs, so that the settings stay hashable), the weight of each learned
            class's human-object factor at test, psi^w
            (:meth:`~ilcrf_pyro.affordances.AffordanceParams.with_weights`; w = 0: the
            class's objects ignore the humans); the key ``"*"`` sets the weight of the
            classes not named; unnamed classes have w = 1. A name that is no learned
            class of the model is an error when it arranges.
        psi_normaliser: what psi_ho is a distribution over at test (:data:`PSI_NORMALISERS`):
            ``"space"``, 3D space (the model notes' density; the default), or
            ``"placements"``, the placements the room offers: each object's psi at a
            candidate human c divided by Z(c), the sum of psi over its category's candidate
            placements in the room (the chain engines only; an ablation).
        answer: the answer rule (:data:`ANSWER_RULES`) of the engines that return a
            density without a choice of their own (all but Chance): ``"mode"``, the
            density's neighbourhood mode (the notes; the default), or
            ``"expected_error"``, the candidate a that minimises the expected error
            sum_j p_j (|xy_a - xy_j| + |z_a - z_j|) under the density p
            (:func:`expected_error_answer`): the Bayes answer for the sum of Table 3's
            location and height errors where the type has one instance (an option).
        context_weight: lambda, the exponent of every psi_oo factor at test (psi_oo^lambda:
            the object-object factors of the chains and the stock engines, the furniture's
            phi^F and Obj's reference Gaussian), a tempered product of experts: 1, the
            notes' product (the default); 0, psi_oo switched off in the chain (the human
            term and psi_o alone: ILCRF-H's chain with ILCRF's fit); in between, psi_oo
            flattened against the human term.
    """

    num_sweeps: int = 40
    burn_in: int = 10
    grid_step: float = 0.1
    num_yaws: int = 8
    human_grid_step: float = 0.25
    human_yaws: int | None = None
    mode_radius: float = 0.25
    new_humans: str = NEW_HUMANS[0]
    human_weights: tuple[tuple[str, float], ...] = ()
    psi_normaliser: str = "space"
    answer: str = ANSWER_RULES[0]
    context_weight: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.num_sweeps, int) and isinstance(self.burn_in, int)
                and not isinstance(self.num_sweeps, bool) and not isinstance(self.burn_in, bool)
                and 0 <= self.burn_in < self.num_sweeps):
            raise ValueError(f"need integers 0 <= burn_in < num_sweeps, got "
                             f"burn_in={self.burn_in!r}, num_sweeps={self.num_sweeps!r}")
        check_int("num_yaws", self.num_yaws, 1)
        if self.human_yaws is not None:
            check_int("human_yaws", self.human_yaws, 1)
        for key in ("grid_step", "human_grid_step", "mode_radius"):
            check_positive(key, getattr(self, key))
        check_choice("new_humans", self.new_humans, NEW_HUMANS)
        check_choice("psi_normaliser", self.psi_normaliser, PSI_NORMALISERS)
        check_choice("answer", self.answer, ANSWER_RULES)
        object.__setattr__(self, "context_weight",
                           check_nonnegative("context_weight", self.context_weight))
        object.__setattr__(self, "human_weights", check_weights(self.human_weights))

    @property
    def human_num_yaws(self) -> int:
        """Yaws per place of the human candidates C (:attr:`human_yaws` or ``num_yaws``)."""
        return self.num_yaws if self.human_yaws is None else self.human_yaws

    def class_weights(self, classes: Sequence[str]) -> list[float] | None:
        """The weight of each of ``classes`` (:attr:`human_weights`), or None when all are 1.

        Raises:
            ValueError: a name in :attr:`human_weights` that is not in ``classes``.
        """
        table = dict(self.human_weights)
        unknown = sorted(set(table) - set(classes) - {ALL_CLASSES})
        if unknown:
            raise ValueError(f"human_weights: {unknown[0]!r} is not a learned class; the "
                             f"model's classes are {sorted(classes)}")
        default = table.get(ALL_CLASSES, 1.0)
        weights = [table.get(name, default) for name in classes]
        return None if all(w == 1.0 for w in weights) else weights


#: The key of :attr:`ArrangementSettings.human_weights` for every class not named.
ALL_CLASSES = "*"


def check_weights(weights) -> tuple[tuple[str, float], ...]:
    """Sorted ``(class, float(w))`` pairs from a mapping (or pairs) of names to finite
    numbers >= 0, else a ``ValueError`` naming the entry."""
    if not isinstance(weights, Mapping):
        try:
            weights = dict(weights)
        except (TypeError, ValueError):
            raise ValueError(f"human_weights must be a table of class names to weights, "
                             f"got {weights!r}") from None
    out = {}
    for name, weight in weights.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"human_weights: class names must be non-empty strings, got "
                             f"{name!r}")
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not (
                math.isfinite(weight) and weight >= 0):
            raise ValueError(f"human_weights[{name!r}] must be a finite number >= 0, got "
                             f"{weight!r}")
        out[name] = float(weight)
    return tuple(sorted(out.items()))


@dataclass(frozen=True, eq=False)
class ArrangementTask:
    """One call of :func:`arrange`, as an engine sees it.

    Attributes:
        scene: the room; its small objects stay where they are.
        categories: the N_new categories to place, in order.
        candidates: per requested object, its :class:`PlacementCandidates`.
        model: the fitted model (its specification, support model, psi_oo, affordances).
        humans: the candidate set C of the humans, or None: the room's lattice
            (``human_grid_step``, ``num_yaws``).
        progress: the engine shows a tqdm bar over its sweeps or steps.
        device: where the engine's chain runs (the baselines Chance and Obj run on the
            CPU whatever it says).
    """

    scene: Scene
    categories: list[str]
    candidates: list[PlacementCandidates]
    model: FittedModel
    humans: HumanCandidates | None = None
    progress: bool = False
    device: torch.device = CPU

    def bar(self, total: int, unit: str) -> tqdm:
        """The engine's progress bar over ``total`` iterations (disabled unless
        ``progress``)."""
        return tqdm(total=total, unit=unit, desc=f"arrange {self.scene.id}",
                    disable=not self.progress, leave=False)

    @property
    def settings(self) -> ArrangementSettings:
        return self.model.spec.arrangement

    def answer(self, candidates: PlacementCandidates, density: np.ndarray) -> int:
        """The answer rule (:attr:`ArrangementSettings.answer`) on ``density`` over
        ``candidates``: a candidate index."""
        if self.settings.answer == "expected_error":
            return expected_error_answer(candidates.position, density)[0]
        return neighbourhood_mode(candidates.position[:, :2], self.settings.mode_radius,
                                  density)[0]


@dataclass(eq=False)
class EngineOutput:
    """What an engine returns for a task (the fields of :class:`ArrangementResult` it fills).

    Attributes:
        density: per requested object, ``(P_i,)`` its placement density (sums to 1).
        chosen: per requested object, the engine's own answer (a candidate index), or
            None: the neighbourhood mode of ``density``.
        sample_density, sampled_humans, log_joint_trace, human_candidates: as in
            :class:`ArrangementResult` (chain engines).
    """

    density: list[np.ndarray]
    chosen: list[int] | None = None
    sample_density: list[dict[str, np.ndarray]] = field(default_factory=list)
    sampled_humans: dict[str, np.ndarray] = field(default_factory=dict)
    log_joint_trace: list[float] = field(default_factory=list)
    human_candidates: HumanCandidates | None = None


@dataclass(frozen=True, eq=False)
class ArrangedObject:
    """The answer for one placed object.

    Attributes:
        category: its category.
        position: ``(3,)`` box centre.
        yaw: radians in [-pi, pi).
        support: furniture id it rests on (None: the floor).
        size: ``(3,)`` box size used for its candidates (the category's median).
    """

    category: str
    position: np.ndarray
    yaw: float
    support: str | None
    size: np.ndarray


@dataclass(eq=False)
class ArrangementResult:
    """The output of :func:`arrange`.

    Attributes:
        placements: one :class:`ArrangedObject` per requested object, in order.
        candidates: per requested object, its :class:`PlacementCandidates`.
        density: per requested object, ``(P_i,)`` its placement density over its
            candidates (sums to 1): the averaged conditionals of the chain, the Obj
            Gaussian, their mix, or uniform (Chance).
        sample_density: (chain engines) per requested object, ``{"candidate": (U,),
            "position": (U, 3), "count": (U,)}``: the distinct sampled candidate
            placements and how many kept sweeps (or posterior draws) chose them.
        sampled_humans: (Gibbs chains with humans) ``{"candidate": (H,), "count": (H,)}``:
            distinct candidate indices of the occupied humans over the kept sweeps, and in
            how many sweeps each was occupied; indices into ``human_candidates``.
        log_joint_trace: (chain engines) per sweep, burn-in included, the chain's log
            joint (without the psi_oo factors, see
            :func:`~ilcrf_pyro.inference.chain.log_joint`), the engine's ``num_chains``
            chains one after the other; (svi) the ELBO of each step.
        human_candidates: (engines with humans) the candidate set C the humans were
            drawn from (``human_grid_step``, ``human_num_yaws`` of the model's settings).
    """

    placements: list[ArrangedObject]
    candidates: list[PlacementCandidates] = field(default_factory=list)
    density: list[np.ndarray] = field(default_factory=list)
    sample_density: list[dict[str, np.ndarray]] = field(default_factory=list)
    sampled_humans: dict[str, np.ndarray] = field(default_factory=dict)
    log_joint_trace: list[float] = field(default_factory=list)
    human_candidates: HumanCandidates | None = None


def neighbourhood_mode(points: np.ndarray, radius: float,
                       weights: np.ndarray | None = None) -> tuple[int, np.ndarray]:
    """Mode of a weighted point set within a neighbourhood.

    Args:
        points: ``(K, 2)`` horizontal positions (K >= 1).
        radius: neighbourhood radius, metres (a point counts itself).
        weights: ``(K,)`` weights (default 1 each: a sample count).

    Returns:
        the index whose ``radius`` neighbourhood holds the most weight and those
        neighbourhood weights ``(K,)``. Ties go to the point with the most weight of its
        own, then to the lowest index: when all the weight sits on one point (a few
        sampled draws), every point near it ties, and the answer is that point, not a
        neighbour on another shelf. A KD-tree finds the pairs, so memory grows with the
        pairs within ``radius``, not with K^2.
    """
    points = np.asarray(points, dtype=float)
    weights = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=float)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    score = weights.copy()
    np.add.at(score, pairs[:, 0], weights[pairs[:, 1]])
    np.add.at(score, pairs[:, 1], weights[pairs[:, 0]])
    best = np.flatnonzero(score == score.max())
    return int(best[np.argmax(weights[best])]), score


#: Candidate pairs per block of :func:`expected_error_answer` (bounds its memory: 32 MB).
EXPECTED_ERROR_BLOCK = 1 << 22


def expected_error_answer(positions: np.ndarray, density: np.ndarray) -> tuple[int, np.ndarray]:
    """The candidate with the least expected location + height error under ``density``.

    Args:
        positions: ``(K, 3)`` candidate positions (K >= 1).
        density: ``(K,)`` their probabilities (non-negative, not all zero).

    Returns:
        the index a minimising ``cost[a] = sum_j p_j (|xy_a - xy_j| + |z_a - z_j|)`` (p
        the density normalised; horizontal Euclidean distance plus height difference,
        Table 3's two errors) and ``cost`` ``(K,)``. Ties go to the candidate with the
        most density, then to the lowest index. The sum runs over the distinct positions
        (a spot's yaws pooled) that hold density, in blocks of
        :data:`EXPECTED_ERROR_BLOCK` pairs, so memory grows with the number of distinct
        positions times the density's support, a block at a time; distances are exact
        differences (no matrix-product shortcut), so a spot's candidates tie exactly.

    Raises:
        ValueError: ``positions`` not ``(K, 3)`` finite with K >= 1, or ``density`` not
            ``(K,)`` finite, non-negative and with some mass.
    """
    positions, density = np.asarray(positions, dtype=float), np.asarray(density, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3 or not len(positions) or \
            not np.isfinite(positions).all():
        raise ValueError(f"positions must be a finite (K, 3) array with K >= 1, got shape "
                         f"{positions.shape}")
    if density.shape != (len(positions),) or not np.isfinite(density).all() or \
            (density < 0).any() or not density.sum() > 0:
        raise ValueError(f"density must be ({len(positions)},) finite, non-negative and not "
                         f"all zero, got shape {density.shape}")
    spots, spot_of = np.unique(positions, axis=0, return_inverse=True)
    mass = np.bincount(spot_of.reshape(-1), weights=density, minlength=len(spots))
    points, held = torch.as_tensor(spots), torch.as_tensor(mass)
    support = torch.nonzero(held > 0).squeeze(1)
    xy, z, p = points[support, :2], points[support, 2], held[support] / held[support].sum()
    rows = max(1, EXPECTED_ERROR_BLOCK // max(1, len(support)))
    spot_cost = torch.cat([
        (torch.cdist(points[s:s + rows, :2], xy, compute_mode="donot_use_mm_for_euclid_dist")
         + (points[s:s + rows, 2, None] - z).abs()) @ p for s in range(0, len(points), rows)])
    cost = spot_cost.numpy()[spot_of.reshape(-1)]
    best = np.flatnonzero(cost == cost.min())
    return int(best[np.argmax(density[best])]), cost


def arrange(scene: Scene, categories: Sequence[str], model: FittedModel, *, seed: int = 0,
            humans: HumanCandidates | None = None, progress: bool = False,
            device: torch.device | str | None = None,
            **overrides) -> ArrangementResult:
    """Place objects of ``categories`` in ``scene`` (Algorithm 2, module docstring).

    Args:
        scene: the room; its small objects stay where they are.
        categories: the N_new categories to place (repeats allowed).
        model: a fitted model (any variant).
        seed: seed of the engine's randomness (the chain's ``torch.Generator``, Chance's
            draws, Pyro's RNG): a result is a function of its arguments.
        humans: the candidate set C of the humans instead of the room's lattice (e.g. the
            true occupants of a synthetic room: an oracle).
        progress: show a tqdm bar over the engine's sweeps (Gibbs, Human+obj) or steps
            (SVI, NUTS).
        device: where the chain runs (default ``model.device``: CPU unless the model
            was loaded or fitted for another). The result is on the CPU either way; the
            random streams of CPU and CUDA generators differ, so the same seed gives
            another (equally valid) chain on another device.
        overrides: settings of this call only: :class:`ArrangementSettings` fields or
            options of the model's engine (``num_crfs``, ``truncation``, ...).

    Raises:
        ValueError: an unknown category (listing the known ones), a scene with no usable
            support surface for a category, a bad or unknown setting, or a device this
            machine lacks.
    """
    if overrides:
        model = model.with_settings(**overrides)
    if device is not None:
        model = model.to(device)
    categories = list(categories)
    unknown = sorted(set(categories) - set(model.categories))
    if unknown:
        raise ValueError(f"unknown object categories {unknown}; the model can place "
                         f"{model.categories}")
    if not categories:
        return ArrangementResult([])
    settings = model.spec.arrangement
    candidates = [placement_candidates(scene, cat, model.support, grid_step=settings.grid_step,
                                       num_yaws=settings.num_yaws) for cat in categories]
    task = ArrangementTask(scene, categories, candidates, model, humans, progress,
                           model.device)
    out = model.spec.engine.run(task, seed)
    chosen = out.chosen if out.chosen is not None else [
        task.answer(cands, density) for cands, density in zip(candidates, out.density,
                                                              strict=True)]
    placements = [_answer(cat, cands, index, model.support)
                  for cat, cands, index in zip(categories, candidates, chosen, strict=True)]
    return ArrangementResult(placements, candidates, out.density, out.sample_density,
                             out.sampled_humans, out.log_joint_trace, out.human_candidates)


def placements_to_scene(scene: Scene, result: ArrangementResult) -> Scene:
    """``scene`` with the arranged objects added (ids ``arranged_<category>_<k>``), validated."""
    seen: Counter = Counter()
    added = []
    for placed in result.placements:
        added.append(SceneObject(f"arranged_{placed.category}_{seen[placed.category]}",
                                 placed.category, placed.position, placed.yaw, placed.size,
                                 support=placed.support))
        seen[placed.category] += 1
    return Scene(scene.id, scene.room_type, scene.extent, scene.furniture,
                 scene.objects + tuple(added)).validate()


def shared_scene(scene: Scene) -> Scene:
    """``scene`` with every small object of class :data:`SHARED_CLASS` (ILCRF-Aff)."""
    return dataclasses.replace(scene, objects=tuple(
        dataclasses.replace(obj, category=SHARED_CLASS) for obj in scene.objects))


def _answer(category: str, candidates: PlacementCandidates, chosen: int,
            support: SupportModel) -> ArrangedObject:
    """The :class:`ArrangedObject` at candidate ``chosen``."""
    return ArrangedObject(category, candidates.position[chosen].copy(),
                          float(candidates.yaw[chosen]),
                          candidates.support_ids[candidates.support_index[chosen]],
                          np.asarray(support.size(category), dtype=float))


__all__ = [
    "ANSWER_RULES",
    "EXPECTED_ERROR_BLOCK",
    "PSI_NORMALISERS",
    "SHARED_CLASS",
    "ArrangedObject",
    "ArrangementResult",
    "ArrangementSettings",
    "ArrangementTask",
    "EngineOutput",
    "arrange",
    "expected_error_answer",
    "neighbourhood_mode",
    "placements_to_scene",
    "shared_scene",
]
