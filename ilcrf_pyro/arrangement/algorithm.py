"""Algorithm 2 (arrangement): place new objects in a room by sampling z, h and y.

Given a room and a list of object categories to place, :func:`arrange` builds one
Gibbs chain of the arrangement testing phase (the notes' Table 1: z, h and y are
sampled, omega is the class, Theta is the learned one and fixed):

1. Nodes. The objects to place (``categories``, repeats allowed) are *movable*; every
   small object already in the room whose category has a learned Theta is a *fixed*
   node: it has its own z and h but its placement is never resampled. Objects of
   unlearned categories are no nodes (no psi, no psi_oo), but they still block
   placements (they are obstacles of
   :func:`~ilcrf_pyro.arrangement.placements.placement_candidates`).
2. Candidates. Each movable object gets its collision-free candidate placements on
   the support types its category uses (``grid_step``, ``num_yaws``); the humans get
   the room's candidate set C (``human_grid_step``, ``num_yaws``). Movable objects are
   not obstacles to each other (their candidate sets are built before any of them is
   placed), so two requested objects may end up overlapping; psi_oo, when the model
   has an :class:`ObjectContext`, scores their relative poses.
3. Chain. :func:`~ilcrf_pyro.inference.gibbs.init_state` puts every movable object at
   a uniform random candidate and every node with its own human at a random
   candidate; ``num_sweeps`` sweeps of z, h, y follow, of which the first ``burn_in``
   are discarded. One ``torch.Generator`` seeded with ``seed`` drives everything, so
   a result is a function of its arguments.
4. Answer. For each movable object, the kept samples' placements are a sample of its
   placement density; the answer is its mode within a neighbourhood
   (:func:`neighbourhood_mode`): the sampled placement with the most kept samples
   within ``mode_radius`` metres horizontally (default 0.25 m, about one object
   footprint), ties to the earliest sample. The returned placement (position, yaw,
   support) is that sample's candidate, so it is always a valid placement.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from ilcrf_pyro.arrangement.context import ObjectContext
from ilcrf_pyro.arrangement.placements import (
    PlacementCandidates,
    SupportModel,
    placement_candidates,
    to_placements,
)
from ilcrf_pyro.humans import human_candidates
from ilcrf_pyro.inference.gibbs import PHASES, GibbsProblem, init_state, sweep
from ilcrf_pyro.learning import LearnedAffordances, fit_affordances
from ilcrf_pyro.scene import Scene, SceneObject

UPDATES = PHASES[("arrangement", "testing")]


@dataclass(eq=False)
class ArrangementModel:
    """What arrangement needs after training.

    Attributes:
        affordances: the learned Theta per class (:func:`fit_affordances`).
        support: the fitted :class:`SupportModel` (support types and sizes).
        context: the psi_oo Gaussians, or None for no object-object edges.
    """

    affordances: LearnedAffordances
    support: SupportModel
    context: ObjectContext | None = None

    @classmethod
    def fit(cls, train_scenes: Sequence[Scene], *, use_context: bool = True,
            **learning_kwargs) -> ArrangementModel:
        """Fit affordances, support model and (if ``use_context``) the object context.

        ``learning_kwargs`` go to :func:`fit_affordances` (``progress`` defaults to False).
        """
        train_scenes = list(train_scenes)
        learning_kwargs.setdefault("progress", False)
        return cls(fit_affordances(train_scenes, **learning_kwargs),
                   SupportModel().fit(train_scenes),
                   ObjectContext().fit(train_scenes) if use_context else None)

    @property
    def categories(self) -> list[str]:
        """Sorted categories that can be placed: learned Theta and a known support."""
        return sorted(set(self.affordances.classes) & set(self.support.categories_))


def fit_arrangement_model(train_scenes: Sequence[Scene], *, use_context: bool = True,
                          **learning_kwargs) -> ArrangementModel:
    """:meth:`ArrangementModel.fit` as a function."""
    return ArrangementModel.fit(train_scenes, use_context=use_context, **learning_kwargs)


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
        sample_density: per requested object, ``{"candidate": (U,), "position": (U, 3),
            "count": (U,)}``: the distinct sampled candidate placements (index into the
            object's candidates, position) and how many kept sweeps chose them.
        sampled_humans: ``{"candidate": (H,), "count": (H,)}``: distinct candidate
            indices of the occupied humans over the kept sweeps, and in how many sweeps
            each was occupied.
        log_joint_trace: per sweep (burn-in included), the chain's log joint (without
            the psi_oo factors, see :func:`~ilcrf_pyro.inference.gibbs.log_joint`).
    """

    placements: list[ArrangedObject]
    sample_density: list[dict[str, np.ndarray]] = field(default_factory=list)
    sampled_humans: dict[str, np.ndarray] = field(default_factory=dict)
    log_joint_trace: list[float] = field(default_factory=list)


def neighbourhood_mode(points: np.ndarray, radius: float) -> tuple[int, np.ndarray]:
    """Mode of a sample set within a neighbourhood.

    Args:
        points: ``(K, 2)`` sampled horizontal positions (K >= 1).
        radius: neighbourhood radius, metres (a sample counts itself).

    Returns:
        the index of the sample with the most samples within ``radius`` (ties: the
        lowest index) and those counts ``(K,)``.
    """
    points = np.asarray(points, dtype=float)
    gap = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    counts = (gap <= radius).sum(1)
    return int(np.argmax(counts)), counts


def arrange(scene: Scene, categories: Sequence[str], model: ArrangementModel, *,
            num_sweeps: int = 60, burn_in: int = 20, seed: int = 0, grid_step: float = 0.1,
            num_yaws: int = 8, human_grid_step: float = 0.25, mode_radius: float = 0.25,
            alpha_h: float = 1.0) -> ArrangementResult:
    """Place objects of ``categories`` in ``scene`` (Algorithm 2, module docstring).

    Args:
        scene: the room; its small objects stay where they are.
        categories: the N_new categories to place (repeats allowed).
        model: a fitted :class:`ArrangementModel`.
        num_sweeps: z, h, y sweeps in all; burn_in: the first ones, discarded.
        seed: seed of the chain's generator.
        grid_step, num_yaws: placement candidates per support surface.
        human_grid_step: lattice step of the human candidates C (same ``num_yaws``).
        mode_radius: neighbourhood radius of the answer's mode, metres.
        alpha_h: DP concentration of the humans.

    Raises:
        ValueError: an unknown category (listing the known ones), a scene with no
            usable support surface for a category, or bad sweep counts.
    """
    categories = list(categories)
    _check_settings(categories, model, num_sweeps, burn_in)
    if not categories:
        return ArrangementResult([])
    candidates = [placement_candidates(scene, cat, model.support, grid_step=grid_step,
                                       num_yaws=num_yaws) for cat in categories]
    problem, position, yaw, omega = _problem(scene, categories, candidates, model,
                                             human_grid_step, num_yaws, alpha_h)
    generator = torch.Generator().manual_seed(seed)
    state = init_state(problem, position, yaw, model.affordances.theta, omega, generator)
    movable = torch.nonzero(problem.placements.movable).squeeze(1)
    samples, humans, trace = [], [], []
    for step in range(num_sweeps):
        state, info = sweep(state, generator, UPDATES)
        trace.append(info["log_joint"])
        if step >= burn_in:
            samples.append(state.y[movable].clone())
            humans.append(torch.unique(state.h[state.z]))
    samples = torch.stack(samples, 1).numpy()  # (N_new, K)
    return ArrangementResult(
        placements=[_answer(cat, cands, row, mode_radius, model.support)
                    for cat, cands, row in zip(categories, candidates, samples, strict=True)],
        sample_density=[_density(cands, row) for cands, row in zip(candidates, samples,
                                                                      strict=True)],
        sampled_humans=_counts(torch.cat(humans).numpy(), "candidate"),
        log_joint_trace=trace)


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
                    burn_in: int) -> None:
    unknown = sorted(set(categories) - set(model.categories))
    if unknown:
        raise ValueError(f"unknown object categories {unknown}; the model can place "
                         f"{model.categories}")
    if not (isinstance(num_sweeps, int) and isinstance(burn_in, int)
            and 0 <= burn_in < num_sweeps):
        raise ValueError(f"need integers 0 <= burn_in < num_sweeps, got burn_in={burn_in!r}, "
                         f"num_sweeps={num_sweeps!r}")


def _problem(scene: Scene, categories: list[str], candidates: list[PlacementCandidates],
             model: ArrangementModel, human_grid_step: float, num_yaws: int, alpha_h: float):
    """The chain's problem and its nodes: fixed learned objects first, then the movable.

    Returns ``(GibbsProblem, position (N, 3), yaw (N,), omega (N,))``.
    """
    affordances = model.affordances
    dtype = affordances.theta.dtype
    index = {name: m for m, name in enumerate(affordances.classes)}
    fixed = [obj for obj in scene.objects if obj.category in index]
    node_categories = [obj.category for obj in fixed] + categories
    position, yaw, omega = affordances.object_tensors(fixed)
    # the movable objects' positions are set by init_state from their placements
    position = torch.cat([position, position.new_zeros(len(categories), 3)])
    yaw = torch.cat([yaw, yaw.new_zeros(len(categories))])
    omega = torch.cat([omega, torch.tensor([index[cat] for cat in categories],
                                           dtype=torch.long)])
    pair = (None if model.context is None
            else model.context.pair_log_potential_fn(node_categories))
    placements = to_placements([None] * len(fixed) + candidates,
                               [False] * len(fixed) + [True] * len(categories),
                               pair_log_potential=pair, dtype=dtype)
    problem = GibbsProblem(human_candidates(scene, human_grid_step, num_yaws, dtype=dtype),
                           alpha_h=alpha_h, alpha_psi=1.0, prior=affordances.prior,
                           omega_mode="fixed", placements=placements)
    return problem, position, yaw, omega


def _answer(category: str, candidates: PlacementCandidates, samples: np.ndarray,
            radius: float, support: SupportModel) -> ArrangedObject:
    """The neighbourhood mode of one object's sampled candidate indices ``(K,)``."""
    best, _ = neighbourhood_mode(candidates.position[samples, :2], radius)
    chosen = int(samples[best])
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
    "ArrangedObject",
    "ArrangementModel",
    "ArrangementResult",
    "arrange",
    "fit_arrangement_model",
    "neighbourhood_mode",
    "placements_to_scene",
]
