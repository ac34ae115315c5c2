"""Algorithm 2 (arrangement): place new objects in a room by sampling z, h and y.

Given a room and a list of object categories to place, :func:`arrange` builds one
Gibbs chain of the arrangement testing phase (the notes' Table 1: z, h and y are
sampled, omega is the class, Theta is the learned one and fixed):

1. Nodes. The objects to place (``categories``, repeats allowed) are *movable*; every
   small object already in the room whose category has a learned Theta (all of them
   with a shared affordance or without humans) is a *fixed* node: it has its own z and
   h but its placement is never resampled. Other objects are no nodes, but they still
   block placements (they are obstacles of
   :func:`~ilcrf_pyro.arrangement.placements.placement_candidates`).
2. Candidates. Each movable object gets its collision-free candidate placements on
   the support types its category uses (``grid_step``, ``num_yaws``); the humans get
   the room's candidate set C (``human_grid_step``, ``num_yaws``). Movable objects are
   not obstacles to each other (their candidate sets are built before any of them is
   placed); psi_oo, when the model has an :class:`ObjectContext`, scores their
   relative poses.
3. Chain. :func:`~ilcrf_pyro.inference.gibbs.init_state` puts every movable object at
   a uniform random candidate; ``num_sweeps`` sweeps of z, h and the blocked (z, y)
   update (:func:`~ilcrf_pyro.inference.gibbs.update_zy`) follow, of which the first
   ``burn_in`` are discarded. One ``torch.Generator`` seeded with ``seed`` drives
   everything, so a result is a function of its arguments.
4. Answer. Each kept sweep is one sampled CRF; its conditional p(y_i | rest) over the
   object's candidates is averaged over the kept sweeps (``num_crfs`` of them, evenly
   spaced, if given: Fig. 16), a Rao-Blackwellised estimate of the placement density
   with far less noise than counting sampled placements. The answer is its mode within
   a neighbourhood (:func:`neighbourhood_mode`): the candidate whose ``mode_radius``
   neighbourhood (default 0.25 m, about one object footprint) holds the most density,
   ties to the lowest index. It is always a valid placement.

The baselines of Section 6.2 are settings of the same model (:class:`ArrangementModel`):
the human prior (``humans``: DP, fixed K, one per object, none), one shared affordance,
psi_oo on or off, and three engines besides the chain: ``"chance"`` (a uniform random
candidate), ``"obj"`` (:func:`~ilcrf_pyro.arrangement.baselines.obj_densities`) and
``"mix"`` (Human+obj: ``mix_weight`` times the Obj density plus the rest times the
chain's, without psi_oo in the chain).

Stock Pyro inference on the same nodes, candidates and learned Theta:
``"svi"`` (``TraceEnum_ELBO``) and ``"nuts"`` (:mod:`ilcrf_pyro.inference.stock`, which
says what they cannot express and what is done instead). ``num_sweeps`` is then the
number of SVI steps, or of NUTS iterations of which ``burn_in`` are warm-up; the answer
is the neighbourhood mode of the density of their posterior draws snapped to the
candidates.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch
from scipy.spatial import cKDTree

from ilcrf_pyro.affordances import AffordanceParams, AffordancePrior
from ilcrf_pyro.arrangement.baselines import obj_densities, uniform_density
from ilcrf_pyro.arrangement.context import ObjectContext
from ilcrf_pyro.arrangement.placements import (
    PlacementCandidates,
    SupportModel,
    placement_candidates,
    to_placements,
)
from ilcrf_pyro.humans import human_candidates
from ilcrf_pyro.inference.gibbs import HUMAN_PRIORS, PHASES, GibbsProblem, init_state, sweep
from ilcrf_pyro.inference.stock import STOCK_ENGINES, StockProblem, run_nuts, run_svi
from ilcrf_pyro.learning import LearnedAffordances, fit_affordances, object_tensors
from ilcrf_pyro.scene import Scene, SceneObject

UPDATES = PHASES[("arrangement", "testing")]
#: How a model turns a room into placement densities (module docstring).
ENGINES = ("gibbs", "chance", "obj", "mix", *STOCK_ENGINES)
#: The engines whose model has humans (and so learned affordances).
_HUMAN_ENGINES = ("gibbs", "mix", *STOCK_ENGINES)
#: The one class name of a shared affordance (ILCRF-Aff).
SHARED_CLASS = "object"


@dataclass(eq=False)
class ArrangementModel:
    """What arrangement needs after training, and which variant of the model it is.

    Attributes:
        support: the fitted :class:`SupportModel` (support types and sizes).
        affordances: the learned Theta per class (:func:`fit_affordances`); None for the
            variants without humans.
        context: the psi_oo Gaussians, or None for no object-object edges.
        engine: one of :data:`ENGINES`.
        humans: the human prior, one of
            :data:`~ilcrf_pyro.inference.gibbs.HUMAN_PRIORS`; num_humans: its K for
            ``"fixed"``.
        shared_affordance: one affordance for all classes (learned as
            :data:`SHARED_CLASS`).
        alpha_h: DP concentration of the humans at arrangement time.
        mix_weight: weight of the Obj density in the ``"mix"`` engine.
        support_prior: the chain weighs placements by psi_o, the learned support-type
            frequencies (:meth:`SupportModel.log_prior`); False: uniform.
    """

    support: SupportModel
    affordances: LearnedAffordances | None = None
    context: ObjectContext | None = None
    engine: str = "gibbs"
    humans: str = "dp"
    num_humans: int | None = None
    shared_affordance: bool = False
    alpha_h: float = 1.0
    mix_weight: float = 0.5
    support_prior: bool = True

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        if self.humans not in HUMAN_PRIORS:
            raise ValueError(f"humans must be one of {HUMAN_PRIORS}, got {self.humans!r}")
        if self.uses_humans and self.affordances is None:
            raise ValueError(f"engine={self.engine!r} with humans={self.humans!r} needs "
                             "learned affordances")
        if self.engine in ("obj", "mix") and self.context is None:
            raise ValueError(f"engine={self.engine!r} needs an ObjectContext")
        if self.engine in ("gibbs", *STOCK_ENGINES) and self.humans == "none" \
                and self.context is None:
            raise ValueError("a chain with no humans and no object context scores nothing")
        if not 0.0 <= self.mix_weight <= 1.0:
            raise ValueError(f"mix_weight must lie in [0, 1], got {self.mix_weight!r}")

    @property
    def uses_humans(self) -> bool:
        return self.engine in _HUMAN_ENGINES and self.humans != "none"

    @classmethod
    def fit(cls, train_scenes: Sequence[Scene], *, engine: str = "gibbs", humans: str = "dp",
            num_humans: int | None = None, object_context: bool = True,
            shared_affordance: bool = False, alpha_h: float = 1.0, mix_weight: float = 0.5,
            support_prior: bool = True, **learning_kwargs) -> ArrangementModel:
        """Fit the support model, the object context (if used) and the affordances (if
        the variant has humans) on ``train_scenes``.

        ``learning_kwargs`` go to :func:`fit_affordances` (``progress`` defaults to False);
        the human prior and ``alpha_h`` are the model's.
        """
        train_scenes = list(train_scenes)
        if not train_scenes:
            raise ValueError("ArrangementModel.fit: no training scenes")
        learning_kwargs.setdefault("progress", False)
        uses_context = object_context or engine in ("obj", "mix")
        affordances = None
        if engine in _HUMAN_ENGINES and humans != "none":
            scenes = [_shared(scene) for scene in train_scenes] if shared_affordance \
                else train_scenes
            affordances = fit_affordances(scenes, human_prior=humans, num_humans=num_humans,
                                          alpha_h=alpha_h, **learning_kwargs)
        return cls(SupportModel().fit(train_scenes), affordances,
                   ObjectContext().fit(train_scenes) if uses_context else None,
                   engine=engine, humans=humans, num_humans=num_humans,
                   shared_affordance=shared_affordance, alpha_h=alpha_h, mix_weight=mix_weight,
                   support_prior=support_prior)

    def affordance_class(self, category: str) -> str:
        """The learned class whose Theta scores ``category``."""
        return SHARED_CLASS if self.shared_affordance else category

    @property
    def categories(self) -> list[str]:
        """Sorted categories that can be placed: a known support (and a learned Theta)."""
        known = set(self.support.categories_)
        if self.uses_humans and not self.shared_affordance:
            known &= set(self.affordances.classes)
        return sorted(known)


def fit_arrangement_model(train_scenes: Sequence[Scene], **settings) -> ArrangementModel:
    """:meth:`ArrangementModel.fit` as a function."""
    return ArrangementModel.fit(train_scenes, **settings)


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
            placements and how many kept sweeps chose them.
        sampled_humans: (chain engines) ``{"candidate": (H,), "count": (H,)}``: distinct
            candidate indices of the occupied humans over the kept sweeps, and in how
            many sweeps each was occupied.
        log_joint_trace: (chain engines) per sweep, burn-in included, the chain's log
            joint (without the psi_oo factors, see
            :func:`~ilcrf_pyro.inference.gibbs.log_joint`); (svi) the ELBO of each step.
    """

    placements: list[ArrangedObject]
    candidates: list[PlacementCandidates] = field(default_factory=list)
    density: list[np.ndarray] = field(default_factory=list)
    sample_density: list[dict[str, np.ndarray]] = field(default_factory=list)
    sampled_humans: dict[str, np.ndarray] = field(default_factory=dict)
    log_joint_trace: list[float] = field(default_factory=list)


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


def arrange(scene: Scene, categories: Sequence[str], model: ArrangementModel, *,
            num_sweeps: int = 60, burn_in: int = 20, seed: int = 0, grid_step: float = 0.1,
            num_yaws: int = 8, human_grid_step: float = 0.25, mode_radius: float = 0.25,
            num_crfs: int | None = None, truncation: int = 10,
            learning_rate: float = 0.02) -> ArrangementResult:
    """Place objects of ``categories`` in ``scene`` (Algorithm 2, module docstring).

    Args:
        scene: the room; its small objects stay where they are.
        categories: the N_new categories to place (repeats allowed).
        model: a fitted :class:`ArrangementModel` (any variant).
        num_sweeps: z, h, (z, y) sweeps in all; burn_in: the first ones, discarded.
        seed: seed of the generator (the chain, Chance's draws).
        grid_step, num_yaws: placement candidates per support surface.
        human_grid_step: lattice step of the human candidates C (same ``num_yaws``).
        mode_radius: neighbourhood radius of the answer's mode, metres.
        num_crfs: average the densities of this many kept sweeps (sampled CRFs), evenly
            spaced; default all of them.
        truncation: (svi, nuts) K, the human slots of the truncated stick breaking.
        learning_rate: (svi) Adam's step size.

    Raises:
        ValueError: an unknown category (listing the known ones), a scene with no
            usable support surface for a category, or bad sweep counts.
    """
    categories = list(categories)
    _check_settings(categories, model, num_sweeps, burn_in, num_crfs)
    if isinstance(truncation, bool) or not isinstance(truncation, int) or truncation < 1:
        raise ValueError(f"truncation must be an integer >= 1, got {truncation!r}")
    if not (isinstance(learning_rate, (int, float)) and 0 < learning_rate < float("inf")):
        raise ValueError(f"learning_rate must be a number > 0, got {learning_rate!r}")
    if not categories:
        return ArrangementResult([])
    candidates = [placement_candidates(scene, cat, model.support, grid_step=grid_step,
                                       num_yaws=num_yaws) for cat in categories]
    generator = torch.Generator().manual_seed(seed)

    def mode(cands: PlacementCandidates, density: np.ndarray) -> int:
        return neighbourhood_mode(cands.position[:, :2], mode_radius, density)[0]

    result = ArrangementResult([], candidates)
    if model.engine == "chance":
        result.density = [uniform_density(cands) for cands in candidates]
        chosen = [int(torch.randint(len(cands), (), generator=generator))
                  for cands in candidates]
    elif model.engine == "obj":
        result.density, chosen = obj_densities(scene, categories, candidates, model.context,
                                               mode)
    elif model.engine in STOCK_ENGINES:
        _run_stock(result, scene, categories, model, seed, num_sweeps, burn_in,
                   human_grid_step, num_yaws, grid_step, truncation, learning_rate)
        chosen = [mode(cands, density) for cands, density in zip(candidates, result.density,
                                                                 strict=True)]
    else:
        chain_model = model if model.engine == "gibbs" else dataclasses.replace(
            model, engine="gibbs", context=None)
        _run_chain(result, scene, categories, chain_model, generator, num_sweeps, burn_in,
                   human_grid_step, num_yaws, num_crfs)
        if model.engine == "mix":
            obj, _ = obj_densities(scene, categories, candidates, model.context, mode)
            w = model.mix_weight
            result.density = [w * a + (1.0 - w) * b for a, b in zip(obj, result.density,
                                                                    strict=True)]
        chosen = [mode(cands, density) for cands, density in zip(candidates, result.density,
                                                                 strict=True)]
    result.placements = [_answer(cat, cands, index, model.support)
                         for cat, cands, index in zip(categories, candidates, chosen,
                                                      strict=True)]
    return result


def _run_chain(result: ArrangementResult, scene: Scene, categories: list[str],
               model: ArrangementModel, generator: torch.Generator, num_sweeps: int,
               burn_in: int, human_grid_step: float, num_yaws: int,
               num_crfs: int | None) -> None:
    """Run the Gibbs chain; fill the densities, sample counts, humans and trace."""
    candidates = result.candidates
    nodes = _problem(scene, categories, candidates, model, human_grid_step, num_yaws)
    problem = nodes.problem
    state = init_state(problem, nodes.position, nodes.yaw, nodes.theta, nodes.omega, generator)
    movable = torch.nonzero(problem.placements.movable).squeeze(1)
    kept = _kept_sweeps(num_sweeps, burn_in, num_crfs)
    density = torch.zeros(len(categories), problem.placements.valid.shape[1],
                          dtype=torch.float64)
    samples, humans = [], []
    for step in range(num_sweeps):
        state, info = sweep(state, generator, UPDATES)
        result.log_joint_trace.append(info["log_joint"])
        if step in kept:
            density += info["placement_density"].to(torch.float64)
            samples.append(state.y[movable].clone())
            humans.append(torch.unique(state.h[state.z]))
    samples = torch.stack(samples, 1).numpy()  # (N_new, K)
    result.density = [row[:len(cands)].numpy() / float(row.sum())
                      for row, cands in zip(density, candidates, strict=True)]
    result.sample_density = [_density(cands, row) for cands, row in zip(candidates, samples,
                                                                       strict=True)]
    result.sampled_humans = (_counts(torch.cat(humans).numpy(), "candidate")
                             if model.humans != "none" else {})


def _run_stock(result: ArrangementResult, scene: Scene, categories: list[str],
               model: ArrangementModel, seed: int, num_sweeps: int, burn_in: int,
               human_grid_step: float, num_yaws: int, grid_step: float, truncation: int,
               learning_rate: float) -> None:
    """Run SVI or NUTS (:mod:`ilcrf_pyro.inference.stock`); fill the densities."""
    nodes = _problem(scene, categories, result.candidates, model, human_grid_step, num_yaws)
    problem, placements = nodes.problem, nodes.problem.placements
    log_prior = (torch.zeros_like(placements.yaw) if placements.log_prior is None
                 else placements.log_prior).masked_fill(~placements.valid, -torch.inf)
    log_prior = torch.where(placements.movable[:, None], log_prior.log_softmax(-1), log_prior)
    num_nodes = len(nodes.categories)
    slots = {"dp": max(2, min(truncation, num_nodes)), "fixed": model.num_humans,
             "per_object": num_nodes, "none": 0}[model.humans]
    stock = StockProblem(
        torch.cat([problem.reference, problem.human_yaw[:, None]], 1), nodes.position,
        nodes.yaw, nodes.omega, nodes.theta,
        torch.cat([placements.position, placements.yaw[..., None]], -1), log_prior,
        placements.movable, model.humans, slots, model.alpha_h,
        None if model.context is None else model.context.object_potentials_fn(
            nodes.categories), (0.5 * human_grid_step, 0.5 * grid_step))
    if model.engine == "svi":
        run = run_svi(stock, num_steps=num_sweeps, seed=seed, learning_rate=learning_rate)
        result.log_joint_trace = [-loss for loss in run["loss"]]
    else:
        run = run_nuts(stock, num_samples=num_sweeps - burn_in, warmup_steps=burn_in, seed=seed)
    draws = run["candidates"].T.numpy()  # (N_new, S)
    result.density = [np.bincount(row, minlength=len(cands)) / len(row)
                      for row, cands in zip(draws, result.candidates, strict=True)]
    result.sample_density = [_density(cands, row) for cands, row in zip(
        result.candidates, draws, strict=True)]


def _kept_sweeps(num_sweeps: int, burn_in: int, num_crfs: int | None) -> set[int]:
    if num_crfs is None or num_crfs >= num_sweeps - burn_in:
        return set(range(burn_in, num_sweeps))
    return {round(v) for v in np.linspace(burn_in, num_sweeps - 1, num_crfs)}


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


# ------------------------------------------------------------------------------ helpers
def _check_settings(categories: list[str], model: ArrangementModel, num_sweeps: int,
                    burn_in: int, num_crfs: int | None) -> None:
    unknown = sorted(set(categories) - set(model.categories))
    if unknown:
        raise ValueError(f"unknown object categories {unknown}; the model can place "
                         f"{model.categories}")
    if not (isinstance(num_sweeps, int) and isinstance(burn_in, int)
            and 0 <= burn_in < num_sweeps):
        raise ValueError(f"need integers 0 <= burn_in < num_sweeps, got burn_in={burn_in!r}, "
                         f"num_sweeps={num_sweeps!r}")
    if num_crfs is not None and (isinstance(num_crfs, bool) or not isinstance(num_crfs, int)
                                 or num_crfs < 1):
        raise ValueError(f"num_crfs must be None or an integer >= 1, got {num_crfs!r}")


def _shared(scene: Scene) -> Scene:
    """``scene`` with every small object of class :data:`SHARED_CLASS` (ILCRF-Aff)."""
    return dataclasses.replace(scene, objects=tuple(
        dataclasses.replace(obj, category=SHARED_CLASS) for obj in scene.objects))


def _problem(scene: Scene, categories: list[str], candidates: list[PlacementCandidates],
             model: ArrangementModel, human_grid_step: float, num_yaws: int):
    """The chain's problem and its nodes: fixed objects first, then the movable."""
    if model.humans == "none":  # no psi_ho: one placeholder type, every object a node
        prior = AffordancePrior()
        theta, classes = prior.mode(), [SHARED_CLASS]

        def label(category: str) -> str:
            return SHARED_CLASS
    else:
        prior, theta = model.affordances.prior, model.affordances.theta
        classes, label = model.affordances.classes, model.affordance_class
    learned = set(classes)
    fixed = [obj for obj in scene.objects if label(obj.category) in learned]
    node_categories = [obj.category for obj in fixed] + categories
    dtype = theta.dtype
    position, yaw, omega = object_tensors(
        [dataclasses.replace(obj, category=label(obj.category)) for obj in fixed], classes,
        dtype=dtype)
    # the movable objects' positions are set by init_state from their placements
    index = {name: m for m, name in enumerate(classes)}
    position = torch.cat([position, position.new_zeros(len(categories), 3)])
    yaw = torch.cat([yaw, yaw.new_zeros(len(categories))])
    omega = torch.cat([omega, torch.tensor([index[label(cat)] for cat in categories],
                                           dtype=torch.long)])
    pair = (None if model.context is None
            else model.context.pair_log_potential_fn(node_categories))
    log_priors = [model.support.log_prior(cat, cands) if model.support_prior else None
                  for cat, cands in zip(categories, candidates, strict=True)]
    placements = to_placements([None] * len(fixed) + candidates,
                               [False] * len(fixed) + [True] * len(categories),
                               pair_log_potential=pair, log_priors=[None] * len(fixed)
                               + log_priors, dtype=dtype)
    problem = GibbsProblem(human_candidates(scene, human_grid_step, num_yaws, dtype=dtype),
                           alpha_h=model.alpha_h, alpha_psi=1.0, prior=prior,
                           omega_mode="fixed", placements=placements, human_prior=model.humans,
                           num_humans=model.num_humans)
    return _Nodes(problem, position, yaw, omega, theta, node_categories)


class _Nodes(NamedTuple):
    """A room's chain problem and its N nodes (fixed objects first, then the movable)."""

    problem: GibbsProblem
    position: torch.Tensor  # (N, 3); movable rows are set by init_state
    yaw: torch.Tensor  # (N,)
    omega: torch.Tensor  # (N,) long, the learned type of each node
    theta: AffordanceParams
    categories: list[str]  # (N,)


def _answer(category: str, candidates: PlacementCandidates, chosen: int,
            support: SupportModel) -> ArrangedObject:
    """The :class:`ArrangedObject` at candidate ``chosen``."""
    return ArrangedObject(category, candidates.position[chosen].copy(),
                          float(candidates.yaw[chosen]),
                          candidates.support_ids[candidates.support_index[chosen]],
                          np.asarray(support.size(category), dtype=float))


def _density(candidates: PlacementCandidates, samples: np.ndarray) -> dict[str, np.ndarray]:
    """Distinct sampled placements ``(U, 3)`` and their counts ``(U,)``."""
    counts = _counts(samples, "candidate")
    return {**counts, "position": candidates.position[counts["candidate"]]}


def _counts(values: np.ndarray, name: str) -> dict[str, np.ndarray]:
    unique, count = np.unique(values, return_counts=True)
    return {name: unique, "count": count}


__all__ = [
    "ENGINES",
    "SHARED_CLASS",
    "ArrangedObject",
    "ArrangementModel",
    "ArrangementResult",
    "arrange",
    "fit_arrangement_model",
    "neighbourhood_mode",
    "placements_to_scene",
]
