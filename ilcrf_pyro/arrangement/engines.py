"""Arrangement engines: how a fitted model turns a task into placement densities.

An engine is a small frozen object that owns its options and answers one protocol:
``engine.run(task, seed) -> EngineOutput`` (:class:`~ilcrf_pyro.arrangement.algorithm.
ArrangementTask` in, a density over each requested object's candidates out), plus what
fitting must provide for it (:attr:`Engine.uses_humans`, :attr:`Engine.needs_context`)
and a consistency check of the model around it (:meth:`Engine.check`). Adding an engine
is one class and one entry in :data:`ENGINES`; :func:`~ilcrf_pyro.arrangement.algorithm.
arrange` does not change.

========  =========================================  ====================================
name      what it is                                 options
========  =========================================  ====================================
gibbs     the ILCRF's chain (z, h and the blocked    ``num_crfs``, ``num_chains``,
          (z, y) update); the answer's density is    ``theta_draws``
          the average of p(y_i | rest) over the kept
          sweeps (Rao-Blackwellised) of its chains
mix       Human+obj: ``mix_weight`` times the Obj    ``mix_weight``, ``num_crfs``,
          density plus the rest times the chain's,   ``num_chains``, ``theta_draws``
          the chain run without psi_oo
svi       Pyro's SVI (``TraceEnum_ELBO``) on the     ``truncation``, ``learning_rate``
          smoothed relaxation
          (:mod:`ilcrf_pyro.inference.stock`)
nuts      Pyro's NUTS on the same                    ``truncation``
chance    a uniform random candidate
obj       each object from its lowest-variance
          reference (:mod:`~ilcrf_pyro.arrangement.
          baselines`), in order
========  =========================================  ====================================

The budget, ``num_sweeps`` and ``burn_in`` of the model's
:class:`~ilcrf_pyro.arrangement.algorithm.ArrangementSettings`, is read by each chain
engine in its own terms: Gibbs sweeps (burn-in discarded), SVI steps, NUTS iterations
(burn-in = warm-up).

The chain of an arrangement task (:func:`chain_nodes`): the objects to place are
*movable*; every small object already in the room whose category has a learned Theta
(all of them with a shared affordance or without humans) is a *fixed* node, with its own
z and h but a placement that is never resampled. Other objects are no nodes, but they
still block placements (they are obstacles of the candidates). The humans get the room's
candidate set C (``human_grid_step``, ``human_yaws`` or else ``num_yaws``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, NamedTuple

import numpy as np
import torch

from ilcrf_pyro.affordances import (
    AffordanceParams,
    AffordancePrior,
    log_psi_mass,
    posterior_draw,
)
from ilcrf_pyro.arrangement.algorithm import (
    SHARED_CLASS,
    ArrangementTask,
    EngineOutput,
)
from ilcrf_pyro.arrangement.baselines import obj_densities, uniform_density
from ilcrf_pyro.arrangement.context import ObjectContext
from ilcrf_pyro.arrangement.placements import (
    PlacementCandidates,
    placement_candidates,
    to_placements,
)
from ilcrf_pyro.checks import check_bool, check_fraction, check_int, check_positive
from ilcrf_pyro.humans import HumanCandidates, human_candidates
from ilcrf_pyro.inference import PHASES, Chain, GibbsProblem, init_state
from ilcrf_pyro.inference.stock import StockProblem, run_nuts, run_svi
from ilcrf_pyro.learning import object_tensors

if TYPE_CHECKING:
    from ilcrf_pyro.spec import ModelSpec

#: The updates of the arrangement testing phase (the notes' Table 1).
UPDATES = PHASES[("arrangement", "testing")]


class ChainNodes(NamedTuple):
    """A task's chain problem and its N nodes (fixed objects first, then the movable)."""

    problem: GibbsProblem
    position: torch.Tensor  # (N, 3); movable rows are set by init_state
    yaw: torch.Tensor  # (N,)
    omega: torch.Tensor  # (N,) long, the learned type of each node
    theta: AffordanceParams
    categories: list[str]  # (N,)


def tempered(log_potential: Callable[..., torch.Tensor], weight: float
             ) -> Callable[..., torch.Tensor]:
    """``log_potential`` times ``weight`` (psi^weight; ``weight = 1``: ``log_potential``
    itself)."""
    if weight == 1.0:
        return log_potential

    def weighted(*args: torch.Tensor) -> torch.Tensor:
        return weight * log_potential(*args)

    return weighted


def chain_nodes(task: ArrangementTask, context: ObjectContext | None) -> ChainNodes:
    """The chain of ``task`` (module docstring), psi_oo from ``context`` (None: none)."""
    model, scene, categories = task.model, task.scene, task.categories
    settings, humans = task.settings, model.spec.humans
    if not humans.has_humans:  # no psi_ho: one placeholder type, every object a node
        prior = AffordancePrior()
        theta, classes = prior.mode(), [SHARED_CLASS]

        def label(category: str) -> str:
            return SHARED_CLASS
    else:
        prior, classes = model.affordances.prior, model.affordances.classes
        theta = model.affordances.theta.with_weights(settings.class_weights(classes))
        label = model.affordance_class
    learned = set(classes)
    fixed = [obj for obj in scene.objects if label(obj.category) in learned]
    node_categories = [obj.category for obj in fixed] + categories
    dtype, device = theta.dtype, task.device
    position, yaw, omega = object_tensors(
        [dataclasses.replace(obj, category=label(obj.category)) for obj in fixed], classes,
        dtype=dtype, device=device)
    # the movable objects' positions are set by init_state from their placements
    index = {name: m for m, name in enumerate(classes)}
    position = torch.cat([position, position.new_zeros(len(categories), 3)])
    yaw = torch.cat([yaw, yaw.new_zeros(len(categories))])
    omega = torch.cat([omega, torch.tensor([index[label(cat)] for cat in categories],
                                           dtype=torch.long, device=device)])
    weight = settings.context_weight
    pair = None if context is None else tempered(
        context.pair_log_potential_fn(node_categories), weight)
    log_priors = [model.support.log_prior(cat, cands) if model.spec.support_prior else None
                  for cat, cands in zip(categories, task.candidates, strict=True)]
    if context is not None and context.furniture:  # phi^F: a unary factor of each placement
        log_priors = [(0.0 if prior is None else prior) + weight * context.furniture_log_prior(
                          cat, scene, torch.as_tensor(cands.position),
                          torch.as_tensor(cands.yaw)).numpy()
                      for prior, cat, cands in zip(log_priors, categories, task.candidates,
                                                   strict=True)]
    placements = to_placements([None] * len(fixed) + task.candidates,
                               [False] * len(fixed) + [True] * len(categories),
                               pair_log_potential=pair, log_priors=[None] * len(fixed)
                               + log_priors, dtype=dtype, device=device)
    # a model without humans ignores B_h, its draws (and so its random stream) included
    options = model.affordances.candidate_options if humans.has_humans else {}
    humans_set = (human_candidates(scene, settings.human_grid_step, settings.human_num_yaws,
                                   **options, dtype=dtype, device=device)
                  if task.humans is None else task.humans.to(device, dtype))
    theta = theta.to(device)
    log_normaliser = None
    if settings.psi_normaliser == "placements" and humans.has_humans:
        log_normaliser = placement_normaliser(task, node_categories, omega, humans_set, theta)
    sharing = (model.affordances.sharing
               if humans.has_humans and humans.resamples_assignments else None)
    problem = GibbsProblem(humans_set, prior=prior.to(device, dtype), humans=humans,
                           alpha_psi=1.0, omega_mode="fixed", placements=placements,
                           affordance_density=model.spec.affordance_density,
                           new_humans=settings.new_humans, log_normaliser=log_normaliser,
                           sharing=sharing)
    return ChainNodes(problem, position, yaw, omega, theta, node_categories)


def placement_normaliser(task: ArrangementTask, categories: list[str], omega: torch.Tensor,
                         humans: HumanCandidates, theta: AffordanceParams) -> torch.Tensor:
    """``(N, C)``: log Z_i(c), the log of psi_{omega_i}'s mass on the placements that the
    room offers node i's category (``categories`` ``(N,)``, the chain's nodes), at every
    candidate human c (``psi_normaliser = "placements"``;
    :func:`~ilcrf_pyro.affordances.log_psi_mass`).

    A requested category's places are its candidates of the task (for its fixed objects
    too); another fixed object's category's are its candidates in the room without that
    category's objects, or, where the room offers it no support surface, those objects'
    own places. Nodes of one category share a row.
    """
    settings, reference, yaw = task.settings, humans.reference_points(), humans.yaw
    dtype, density = reference.dtype, task.model.spec.affordance_density
    rows: dict[str, torch.Tensor] = {}
    for i, category in enumerate(categories):
        if category in rows:
            continue
        if category in task.categories:
            places = task.candidates[task.categories.index(category)]
            position, place_yaw = places.position, places.yaw
        else:
            own = [obj for obj in task.scene.objects if obj.category == category]
            try:
                places = placement_candidates(
                    task.scene, category, task.model.support, grid_step=settings.grid_step,
                    num_yaws=settings.num_yaws, exclude=[obj.id for obj in own])
                position, place_yaw = places.position, places.yaw
            except ValueError:  # no support surface for it in this room
                position = np.array([obj.position for obj in own], dtype=float)
                place_yaw = np.array([obj.yaw for obj in own], dtype=float)
        rows[category] = log_psi_mass(
            torch.as_tensor(position, dtype=dtype, device=reference.device),
            torch.as_tensor(place_yaw, dtype=dtype, device=reference.device), reference, yaw,
            theta, int(omega[i]), density=density)
    return torch.stack([rows[category] for category in categories]).to(dtype)


def kept_sweeps(num_sweeps: int, burn_in: int, num_crfs: int | None) -> range | list[int]:
    """The sweeps whose samples make the answer: all after burn-in, or ``num_crfs`` of them
    evenly spaced (Fig. 16); a ``range`` costs nothing however many sweeps there are."""
    if num_crfs is None or num_crfs >= num_sweeps - burn_in:
        return range(burn_in, num_sweeps)
    return sorted({round(v) for v in np.linspace(burn_in, num_sweeps - 1, num_crfs)})


@dataclass(frozen=True)
class Engine:
    """Base of the engines (module docstring); its dataclass fields are its options.

    Class attributes:
        name: the engine's name in a ``models/`` file (``engine = ...``).
        uses_humans: fitting learns affordances for it (if the human prior has humans).
        needs_context: fitting learns psi_oo for it whatever ``object_context`` says.
    """

    name: ClassVar[str]
    uses_humans: ClassVar[bool] = False
    needs_context: ClassVar[bool] = False

    def options(self) -> dict:
        """``{option: value}``, the ``models/`` file keys of this engine."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def check(self, spec: ModelSpec) -> None:
        """Raise ``ValueError`` where the model around the engine cannot work with it."""

    def run(self, task: ArrangementTask, seed: int) -> EngineOutput:
        """Placement densities (and, for chains, samples) of ``task``; all randomness from
        ``seed``."""
        raise NotImplementedError


class _NoHumans:
    """Mixin check of the engines that have no humans."""

    def check(self, spec: ModelSpec) -> None:
        if spec.humans.has_humans:
            raise ValueError(f"engine {self.name!r} places objects without humans; set "
                             f"humans = 'none' (got {spec.humans.name!r})")


def _check_scores(engine: Engine, spec: ModelSpec) -> None:
    if not spec.humans.has_humans and not spec.object_context:
        raise ValueError(f"engine {engine.name!r}: a chain with no humans and no object "
                         "context scores nothing")


@dataclass(frozen=True)
class Chance(_NoHumans, Engine):
    """Chance: a uniform random candidate per object; its density is uniform."""

    name: ClassVar[str] = "chance"

    def run(self, task: ArrangementTask, seed: int) -> EngineOutput:
        generator = torch.Generator().manual_seed(seed)
        return EngineOutput([uniform_density(cands) for cands in task.candidates],
                            [int(torch.randint(len(cands), (), generator=generator))
                             for cands in task.candidates])


@dataclass(frozen=True)
class Obj(_NoHumans, Engine):
    """Obj: each object from its lowest-variance placed reference, in order
    (:func:`~ilcrf_pyro.arrangement.baselines.obj_densities`); deterministic."""

    name: ClassVar[str] = "obj"
    needs_context: ClassVar[bool] = True

    def run(self, task: ArrangementTask, seed: int) -> EngineOutput:
        density, chosen = obj_densities(task.scene, task.categories, task.candidates,
                                        task.model.context, task.answer,
                                        task.settings.context_weight)
        return EngineOutput(density, chosen)


@dataclass(frozen=True)
class Gibbs(Engine):
    """The ILCRF's custom kernels on the arrangement testing phase (module docstring).

    Args:
        num_crfs: average the densities of this many kept sweeps (sampled CRFs) of each
            chain, evenly spaced (Fig. 16); None: all of them.
        num_chains: independent chains, each from its own random start; the answer's
            density averages the kept sweeps of all of them (1: one chain).
        theta_draws: each chain runs under its own draw of Theta from its posterior given
            the training humans (:func:`~ilcrf_pyro.affordances.posterior_draw`, the
            first draw of the chain's generator) instead of the MAP, so the answer's
            density averages over Theta too; off: every chain under the MAP.

    A chain: :func:`~ilcrf_pyro.inference.chain.init_state` puts every movable object at
    a uniform random candidate; ``num_sweeps`` sweeps of z, h and the blocked (z, y)
    update follow, of which the first ``burn_in`` are discarded. One ``torch.Generator``
    drives everything in a chain: seeded with ``seed`` for the first chain, with
    :func:`chain_seed` for the others. Each kept sweep is one sampled CRF; its
    conditional p(y_i | rest) over the object's candidates is averaged over the kept
    sweeps, a Rao-Blackwellised estimate of the placement density with far less noise
    than counting sampled placements. A chain settles in one configuration of the
    humans; several chains average over the configurations they settle in.
    """

    num_crfs: int | None = None
    num_chains: int = 1
    theta_draws: bool = False
    name: ClassVar[str] = "gibbs"
    uses_humans: ClassVar[bool] = True
    #: whether the chain scores psi_oo (the model's context).
    chain_context: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if self.num_crfs is not None:
            check_int("num_crfs", self.num_crfs, 1)
        check_int("num_chains", self.num_chains, 1)
        check_bool("theta_draws", self.theta_draws)

    def check(self, spec: ModelSpec) -> None:
        _check_scores(self, spec)
        if self.theta_draws and not spec.humans.has_humans:
            raise ValueError(f"engine {self.name!r}: theta_draws draws the affordances' "
                             "Theta, and a model with humans = 'none' has none")

    def chain_nodes(self, task: ArrangementTask) -> ChainNodes:
        """The chain this engine runs on ``task`` (:func:`chain_nodes`)."""
        return chain_nodes(task, task.model.context if self.chain_context else None)

    def run(self, task: ArrangementTask, seed: int) -> EngineOutput:
        settings, candidates = task.settings, task.candidates
        nodes = self.chain_nodes(task)
        problem = nodes.problem
        movable = torch.nonzero(problem.placements.movable).squeeze(1)
        kept = kept_sweeps(settings.num_sweeps, settings.burn_in, self.num_crfs)
        density = torch.zeros(len(candidates), problem.placements.valid.shape[1],
                              dtype=torch.float64)
        samples, humans, trace = [], [], []
        bar = task.bar(self.num_chains * settings.num_sweeps, "sweep")
        for c in range(self.num_chains):
            generator = torch.Generator(device=problem.device).manual_seed(chain_seed(seed, c))
            theta = (posterior_draw(nodes.theta, task.model.affordances.counts, generator)
                     if self.theta_draws else nodes.theta)
            chain = Chain(init_state(problem, nodes.position, nodes.yaw, theta,
                                     nodes.omega, generator), generator, UPDATES)
            for step, info in enumerate(chain.run(settings.num_sweeps)):
                bar.update()
                trace.append(info.log_joint)
                if step in kept:
                    state = chain.state
                    density += info.placement_density.to("cpu", torch.float64)
                    samples.append(state.y[movable].cpu())
                    humans.append(torch.unique(state.h[state.z]).cpu())
        bar.close()
        samples = torch.stack(samples, 1).numpy()  # (N_new, K)
        has_humans = problem.humans.has_humans
        return EngineOutput(
            [row[:len(cands)].numpy() / float(row.sum())
             for row, cands in zip(density, candidates, strict=True)],
            sample_density=[sample_density(cands, row)
                            for cands, row in zip(candidates, samples, strict=True)],
            sampled_humans=_counts(torch.cat(humans).numpy(), "candidate") if has_humans
            else {},
            log_joint_trace=trace,
            human_candidates=problem.candidates.to("cpu") if has_humans else None)


def chain_seed(seed: int, chain: int) -> int:
    """The seed of chain ``chain`` (0, 1, ...) of a task seeded ``seed`` (any int):
    ``seed`` itself for the first, so that one chain is the chain it always was; for the
    others a 63-bit draw of NumPy's ``SeedSequence`` of ``(seed mod 2^64, chain)``, which
    does not run into the seeds ``seed + 1000 r + t`` of the other tasks of an
    experiment."""
    if chain == 0:
        return seed
    entropy = [seed % 2**64, chain]
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0] >> 1)


@dataclass(frozen=True)
class Mix(Gibbs):
    """Human+obj: ``mix_weight`` times the Obj density plus the rest times the chain's,
    the chain (:class:`Gibbs`) run without psi_oo.

    Args:
        mix_weight: the Obj share, in [0, 1].
    """

    mix_weight: float = 0.5
    name: ClassVar[str] = "mix"
    needs_context: ClassVar[bool] = True
    chain_context: ClassVar[bool] = False

    def __post_init__(self) -> None:
        super().__post_init__()
        check_fraction("mix_weight", self.mix_weight)

    def check(self, spec: ModelSpec) -> None:
        if not spec.humans.has_humans:
            raise ValueError("engine 'mix' mixes ILCRF-H with Obj: it needs humans (got "
                             "humans = 'none')")

    def run(self, task: ArrangementTask, seed: int) -> EngineOutput:
        out = super().run(task, seed)
        obj, _ = obj_densities(task.scene, task.categories, task.candidates,
                               task.model.context, task.answer, task.settings.context_weight)
        w = self.mix_weight
        out.density = [w * a + (1.0 - w) * b for a, b in zip(obj, out.density, strict=True)]
        return out


@dataclass(frozen=True)
class _Stock(Engine):
    """Base of Pyro's stock engines (:mod:`ilcrf_pyro.inference.stock`) on the same nodes,
    candidates and learned Theta; the answer's density is that of the posterior draws of
    y snapped to the candidates.

    Args:
        truncation: K, the human slots of the truncated stick breaking (DP).
    """

    truncation: int = 10
    uses_humans: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_int("truncation", self.truncation, 1)

    def check(self, spec: ModelSpec) -> None:
        _check_scores(self, spec)
        if spec.arrangement.psi_normaliser != "space":
            raise ValueError(f"engine {self.name!r}: psi_normaliser = "
                             f"{spec.arrangement.psi_normaliser!r} is an option of the chain "
                             "engines (gibbs, mix) only")
        if spec.learning.sharing:
            raise ValueError(f"engine {self.name!r}: [learning] sharing = "
                             f"{spec.learning.sharing!r} couples the objects' z, which this "
                             "engine enumerates one object at a time; it is an option of "
                             "the chain engines (gibbs, mix) only")

    def problem(self, task: ArrangementTask) -> StockProblem:
        """The task as the stock model sees it."""
        settings, context = task.settings, task.model.context
        nodes = chain_nodes(task, context)
        problem, placements = nodes.problem, nodes.problem.placements
        log_prior = (torch.zeros_like(placements.yaw) if placements.log_prior is None
                     else placements.log_prior).masked_fill(~placements.valid, -torch.inf)
        log_prior = torch.where(placements.movable[:, None], log_prior.log_softmax(-1),
                                log_prior)
        return StockProblem(
            torch.cat([problem.reference, problem.human_yaw[:, None]], 1), nodes.position,
            nodes.yaw, nodes.omega, nodes.theta,
            torch.cat([placements.position, placements.yaw[..., None]], -1), log_prior,
            placements.movable, problem.humans,
            problem.humans.truncated_slots(len(nodes.categories), self.truncation),
            None if context is None else tempered(context.object_potentials_fn(
                nodes.categories), settings.context_weight),
            (0.5 * settings.human_grid_step, 0.5 * settings.grid_step),
            problem.affordance_density, problem.log_base)

    def output(self, task: ArrangementTask, draws: torch.Tensor) -> EngineOutput:
        """The densities of the snapped draws ``(S, N_new)``."""
        rows = draws.T.cpu().numpy()  # (N_new, S)
        return EngineOutput(
            [np.bincount(row, minlength=len(cands)) / len(row)
             for row, cands in zip(rows, task.candidates, strict=True)],
            sample_density=[sample_density(cands, row)
                            for cands, row in zip(task.candidates, rows, strict=True)])


@dataclass(frozen=True)
class SVI(_Stock):
    """Pyro's SVI (``TraceEnum_ELBO``, z enumerated; ``num_sweeps`` steps).

    Args:
        learning_rate: Adam's initial step size (> 0).
    """

    learning_rate: float = 0.02
    name: ClassVar[str] = "svi"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("learning_rate", self.learning_rate)

    def run(self, task: ArrangementTask, seed: int) -> EngineOutput:
        with task.bar(task.settings.num_sweeps, "step") as bar:
            run = run_svi(self.problem(task), num_steps=task.settings.num_sweeps, seed=seed,
                          learning_rate=self.learning_rate, on_step=bar.update)
        out = self.output(task, run["candidates"])
        out.log_joint_trace = [-loss for loss in run["loss"]]
        return out


@dataclass(frozen=True)
class NUTS(_Stock):
    """Pyro's NUTS (z enumerated; ``num_sweeps`` iterations, ``burn_in`` of them warm-up)."""

    name: ClassVar[str] = "nuts"

    def run(self, task: ArrangementTask, seed: int) -> EngineOutput:
        settings = task.settings
        with task.bar(settings.num_sweeps, "iteration") as bar:
            run = run_nuts(self.problem(task),
                           num_samples=settings.num_sweeps - settings.burn_in,
                           warmup_steps=settings.burn_in, seed=seed, on_step=bar.update)
        return self.output(task, run["candidates"])


#: name -> engine type, the ``engine`` values of a ``models/`` file.
ENGINES: dict[str, type[Engine]] = {
    engine.name: engine for engine in (Gibbs, Chance, Obj, Mix, SVI, NUTS)}


def engine_options() -> dict[str, list[str]]:
    """``{option: [engines that have it]}`` over :data:`ENGINES`."""
    out: dict[str, list[str]] = {}
    for name, kind in ENGINES.items():
        for option in dataclasses.fields(kind):
            out.setdefault(option.name, []).append(name)
    return out


def sample_density(candidates: PlacementCandidates, samples: np.ndarray) -> dict[str, np.ndarray]:
    """Distinct sampled placements ``(U, 3)`` and their counts ``(U,)``."""
    counts = _counts(samples, "candidate")
    return {**counts, "position": candidates.position[counts["candidate"]]}


def _counts(values: np.ndarray, name: str) -> dict[str, np.ndarray]:
    unique, count = np.unique(values, return_counts=True)
    return {name: unique, "count": count}


__all__ = ["ENGINES", "NUTS", "SVI", "ChainNodes", "Chance", "Engine", "Gibbs", "Mix", "Obj",
           "chain_nodes", "chain_seed", "engine_options", "kept_sweeps"]
