"""Affordance topic proportions of a test scene's segments (Algorithm 1, steps 1-3).

With the learned Theta fixed (one affordance type per class), Gibbs sampling draws the
humans z, h and the affordance types omega of the segments (Table 1, labeling /
testing: :data:`~ilcrf_pyro.inference.chain.PHASES` ``("labeling", "testing")``); the
histogram of each segment's omega over the sweeps kept after burn-in is its extra node
feature for the labeler.

Choices (where the paper is silent):

* Step 1: h is drawn from B_h (``init_state``), z_i uniform in 1..N (the paper's "random
  integers between 1 and N"), omega_i a uniform random type (with fixed learned types
  "the same as z_i" would index no type): :func:`labeling_setup`'s chain, which
  :class:`~ilcrf_pyro.diagnostics.LabelingChains` runs too.
* omega (Eq. 15) over the M fixed learned types has the Dirichlet-categorical weights
  (n_{-i,m} + a_m) psi_m with a_m = ``type_concentration`` (default 1 each: a uniform
  prior on the room's type proportions). The CRP's alpha_psi ~ 1 would say that a room
  holds few types, but a room holds tens of classes; a_m = 1 lets each segment's
  affordance likelihood speak, while the counts still share types within a room.
* Orientation: segments carry no yaw (points do not give an object's front), so with
  ``use_orientation=False`` every type's kappa_o is set to ``KAPPA_MIN`` in a copy of
  Theta: psi_ori is then flat (uniform in o) and the segments' yaw (0) plays no role.
* The floor segment is included like any other: the floor is a class of the label set
  (as in the paper's), its affordance is learned from its segment (the floor's centroid,
  at z = 0) like every class's, and every segment gets the same feature columns.
* The estimate (``estimator``, :data:`ESTIMATORS`): ``"samples"`` counts the sampled
  omega_i of the kept sweeps (Algorithm 1 as written); ``"conditional"`` averages, over
  the same sweeps, each omega_i's full conditional p(omega_i = m | rest)
  (:func:`~ilcrf_pyro.inference.omega_conditional`, the weights the omega-update draws
  from): the Rao-Blackwellised histogram, with the same expectation and a lower variance,
  and no zero where a type is possible but was not drawn.
* All sampling draws from one ``torch.Generator`` seeded with ``seed``: same seed, same
  histogram.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import torch
from tqdm.auto import tqdm

from ilcrf_pyro.affordances import (
    DEFAULT_DENSITY,
    KAPPA_MIN,
    LOG_KAPPA_O,
    AffordanceParams,
    AffordancePrior,
)
from ilcrf_pyro.checks import check_choice
from ilcrf_pyro.human_priors import DirichletProcess
from ilcrf_pyro.humans import HumanCandidates, human_candidates
from ilcrf_pyro.inference import PHASES, ChainSetup, GibbsProblem, omega_conditional
from ilcrf_pyro.learning import LearnedAffordances, fit_affordances
from ilcrf_pyro.scene import Scene

#: The updates of a test sweep (Table 1): z, h and omega; Theta stays fixed.
TEST_UPDATES = PHASES[("labeling", "testing")]
#: The chain's default settings (written once; :class:`~ilcrf_pyro.diagnostics.
#: LabelingChains` takes the same): human candidates on a 0.3 m grid with 8 yaws, the
#: humans' DP concentration alpha_h, m auxiliary humans, a_m of every type.
GRID_STEP, NUM_YAWS, ALPHA_H, NUM_AUX, TYPE_CONCENTRATION = 0.3, 8, 1.0, 3, 1.0
#: How the kept sweeps become a segment's proportions (module docstring): the histogram of
#: the sampled omega_i, or the mean of its full conditional (Rao-Blackwellised).
ESTIMATORS = ("samples", "conditional")


class SceneSegments(Protocol):
    """What Algorithm 1 reads of a room (:class:`~ilcrf_pyro.labeling.segments.RoomSegments`
    has it): ``positions`` ``(S, 3)``, the label-free ``scene`` of B_h; optionally
    ``yaws`` ``(S,)`` (absent or None: unknown)."""

    positions: np.ndarray
    scene: Scene


def affordance_feature_names(affordances: LearnedAffordances) -> tuple[str, ...]:
    """``"affordance_<class>"`` for each learned class, in Theta's row order."""
    return tuple(f"affordance_{name}" for name in affordances.classes)


def flat_orientation(theta: AffordanceParams) -> AffordanceParams:
    """A copy of ``theta`` with every kappa_o = ``KAPPA_MIN`` (psi_ori flat; the factor
    weights and background shares kept)."""
    values = theta.unconstrained.clone()
    values[:, LOG_KAPPA_O] = math.log(KAPPA_MIN)
    return AffordanceParams(values, theta.weight, theta.background)


def affordance_features(scene_segments: SceneSegments, affordances: LearnedAffordances, *,
                        num_sweeps: int = 30, burn_in: int = 10, seed: int = 0,
                        grid_step: float = GRID_STEP, num_yaws: int = NUM_YAWS,
                        alpha_h: float = ALPHA_H, num_aux: int = NUM_AUX,
                        use_orientation: bool = False,
                        type_concentration: float = TYPE_CONCENTRATION,
                        estimator: str = ESTIMATORS[0]) -> np.ndarray:
    """Each segment's histogram of its affordance type over the kept sweeps, ``(S, M)``
    float64.

    Args:
        scene_segments: positions ``(S, 3)``, the label-free ``scene`` (B_h's candidates
            ``human_candidates(scene, grid_step, num_yaws)``), optional ``yaws`` ``(S,)``.
        affordances: the learned Theta, M = ``len(affordances.classes)``.
        num_sweeps: sweeps in all; the last ``num_sweeps - burn_in`` are counted.
        use_orientation: score the objects' yaws (needs ``yaws``); False flattens psi_ori.
        Others: see :func:`omega_histogram`.

    Returns:
        Rows sum to 1; column m is ``affordance_feature_names(affordances)[m]``.

    Raises:
        ValueError: naming the scene and the field (bad positions / yaws, no candidate).
    """
    scene = scene_segments.scene
    where = f"scene {getattr(scene, 'id', '?')!r}"
    positions = _positions(scene_segments.positions, where)
    yaws = getattr(scene_segments, "yaws", None)
    if use_orientation and yaws is None:
        raise ValueError(f"{where}: field 'yaws' is needed with use_orientation=True (the "
                         "segments carry no orientation)")
    if yaws is None or not use_orientation:
        yaws = np.zeros(len(positions))
    yaws = np.asarray(yaws, dtype=np.float64)
    if yaws.shape != (len(positions),) or not np.isfinite(yaws).all():
        raise ValueError(f"{where}: field 'yaws' must be ({len(positions)},) finite, got "
                         f"shape {yaws.shape}")
    theta = affordances.theta if use_orientation else flat_orientation(affordances.theta)
    candidates = human_candidates(scene, grid_step, num_yaws, dtype=theta.dtype,
                                  **affordances.candidate_options)
    return omega_histogram(positions, yaws, candidates, theta, affordances.prior,
                           num_sweeps=num_sweeps, burn_in=burn_in, seed=seed, alpha_h=alpha_h,
                           num_aux=num_aux, type_concentration=type_concentration,
                           affordance_density=affordances.density, estimator=estimator)


def omega_histogram(positions: np.ndarray, yaws: np.ndarray, candidates: HumanCandidates,
                    theta: AffordanceParams, prior: AffordancePrior, *, num_sweeps: int = 30,
                    burn_in: int = 10, seed: int = 0, alpha_h: float = ALPHA_H,
                    num_aux: int = NUM_AUX,
                    type_concentration: float = TYPE_CONCENTRATION,
                    affordance_density: str = DEFAULT_DENSITY,
                    estimator: str = ESTIMATORS[0]) -> np.ndarray:
    """Algorithm 1 on given candidates: ``(S, M)``, each row the kept sweeps' mean of a
    segment's omega, as samples (fractions) or as conditionals.

    Args:
        positions: ``(S, 3)``; yaws: ``(S,)`` the segments.
        candidates: C, the support of B_h.
        theta: the M fixed affordance types; prior: B_psi (enters the log joint only).
        num_sweeps, burn_in: integers, ``0 <= burn_in < num_sweeps``.
        seed: of the ``torch.Generator`` that drives every draw.
        alpha_h: the humans' DP concentration; num_aux: m auxiliary humans (Eq. 13).
        type_concentration: a_m > 0 of every type (module docstring).
        affordance_density: the form of psi_ho Theta was learned with.
        estimator: ``"samples"`` (the sampled omega_i's histogram) or ``"conditional"``
            (the mean of its full conditional); module docstring.
    """
    check_choice("estimator", estimator, ESTIMATORS)
    for name, value, low in (("num_sweeps", num_sweeps, 1), ("burn_in", burn_in, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if burn_in >= num_sweeps:
        raise ValueError(f"burn_in ({burn_in}) must be below num_sweeps ({num_sweeps}): no "
                         "sweep would be counted")
    num_types, n = theta.num_types, len(positions)
    chain = labeling_setup(torch.as_tensor(positions, dtype=theta.dtype),
                           torch.as_tensor(yaws, dtype=theta.dtype), candidates, theta, prior,
                           alpha_h=alpha_h, num_aux=num_aux,
                           type_concentration=type_concentration,
                           affordance_density=affordance_density).start(seed)
    counts = torch.zeros(n, num_types, dtype=torch.float64)
    rows = torch.arange(n)
    for s, _info in enumerate(chain.run(num_sweeps)):
        if s < burn_in:
            continue
        if estimator == "conditional":
            counts += omega_conditional(chain.state).cpu()
        else:
            counts[rows, chain.state.omega] += 1.0
    return (counts / (num_sweeps - burn_in)).numpy()


def labeling_setup(positions: torch.Tensor, yaws: torch.Tensor, candidates: HumanCandidates,
                   theta: AffordanceParams, prior: AffordancePrior, *,
                   alpha_h: float = ALPHA_H, num_aux: int = NUM_AUX,
                   type_concentration: float = TYPE_CONCENTRATION,
                   affordance_density: str = DEFAULT_DENSITY) -> ChainSetup:
    """The labeling testing chain (Table 1: z, h, omega over the M learned types, Theta
    fixed) of ``positions`` ``(S, 3)`` / ``yaws`` ``(S,)``, started at random
    (module docstring, step 1); arguments as in :func:`omega_histogram`."""
    if not (isinstance(type_concentration, (int, float)) and type_concentration > 0
            and math.isfinite(type_concentration)):
        raise ValueError(f"type_concentration must be a finite number > 0, got "
                         f"{type_concentration!r}")
    num_types = theta.num_types
    problem = GibbsProblem(candidates, prior=prior, humans=DirichletProcess(alpha_h),
                           alpha_psi=type_concentration * num_types, num_aux=num_aux,
                           omega_mode="types",
                           type_concentration=torch.full((num_types,), float(type_concentration),
                                                         dtype=torch.float64),
                           affordance_density=affordance_density)
    return ChainSetup(problem, positions, yaws, theta,
                      torch.zeros(len(positions), dtype=torch.long), TEST_UPDATES,
                      random_start=True)


def dataset_affordance_features(rooms: Sequence[SceneSegments],
                                affordances: LearnedAffordances, *, seed: int = 0,
                                seeds: Sequence[int] | None = None,
                                classes: Sequence[str] | None = None,
                                progress: bool | None = None, **kwargs) -> list[np.ndarray]:
    """:func:`affordance_features` of every room; room k's chain is seeded ``seeds[k]``
    (default ``seed + k``).

    ``classes``: the columns follow this class list instead of ``affordances.classes``
    (a class with no learned affordance gets a zero column, so that folds which learned
    different classes give the same columns). ``progress``: a tqdm bar (default: with 10
    rooms or more); ``kwargs`` go to :func:`affordance_features`.
    """
    rooms = list(rooms)
    seeds = [seed + k for k in range(len(rooms))] if seeds is None else list(seeds)
    if len(seeds) != len(rooms):
        raise ValueError(f"seeds: {len(seeds)} seeds for {len(rooms)} rooms")
    if progress is None:
        progress = len(rooms) >= 10
    column = {name: m for m, name in enumerate(classes or affordances.classes)}
    unknown = sorted(set(affordances.classes) - set(column))
    if unknown:
        raise ValueError(f"classes: the learned classes {unknown} have no column")
    learned_columns = [column[name] for name in affordances.classes]
    bar = tqdm(rooms, desc="affordance features", disable=not progress, leave=False)
    features = []
    for room, room_seed in zip(bar, seeds, strict=True):
        omega = affordance_features(room, affordances, seed=room_seed, **kwargs)
        full = np.zeros((len(omega), len(column)))
        full[:, learned_columns] = omega
        features.append(full)
    return features


def fit_room_affordances(train: Sequence, classes: Sequence[str],
                         **settings) -> LearnedAffordances:
    """:func:`~ilcrf_pyro.learning.fit_affordances` on the training rooms' segments
    (``RoomSegments.training_scene``), for the ``classes`` (label indices of the rooms'
    graphs) that have a labeled segment there; ``settings`` go to ``fit_affordances``."""
    labels = np.concatenate([room.graph.labels for room in train])
    present = [classes[c] for c in np.unique(labels[labels >= 0])]
    return fit_affordances([room.training_scene() for room in train], classes=present,
                           **settings)


def _positions(value, where: str) -> np.ndarray:
    positions = np.array(value, dtype=np.float64)  # a writable copy: torch shares it
    if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
        raise ValueError(f"{where}: field 'positions' must be (S, 3) with S >= 1, got shape "
                         f"{positions.shape}")
    bad = np.flatnonzero(~np.isfinite(positions).all(axis=1))
    if bad.size:
        raise ValueError(f"{where}: segment {int(bad[0])} has non-finite field 'positions' "
                         f"{positions[bad[0]].tolist()}")
    return positions


__all__ = [
    "ESTIMATORS",
    "TEST_UPDATES",
    "SceneSegments",
    "affordance_feature_names",
    "affordance_features",
    "dataset_affordance_features",
    "fit_room_affordances",
    "flat_orientation",
    "labeling_setup",
    "omega_histogram",
]
