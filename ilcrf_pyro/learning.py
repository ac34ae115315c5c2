"""Learning object affordances from training scenes (Section 4.4, Table 1 training phase).

During training the object labels are given and the affordance type of every small
object is its class, omega_i = y_i (``omega_mode="fixed"``, one Theta slot per class).
The humans are never observed: each training scene s carries its own chain over the
human assignments z (Eq. 13, Neal's Algorithm 8 over the DP(alpha_h, B_h)) and the
human configurations h (Eq. 14, exact draws over the scene's candidate set C of B_h,
:func:`~ilcrf_pyro.humans.human_candidates`). One *iteration* of
:func:`fit_affordances` is

1. ``sweeps_per_iteration`` Gibbs sweeps over z and h in every scene (each scene's
   :class:`~ilcrf_pyro.inference.chain.Chain` with the training phase's updates minus
   the per-scene Theta step), Theta held fixed;
2. ONE pooled MAP update of Theta (Eq. 16, Section 4.4) over the objects of all scenes,
   each relative to its currently sampled human
   (:func:`~ilcrf_pyro.inference.updates.map_theta`): affordances are shared by all
   scenes, so the MAP pools their sufficient statistics;
3. every scene's log-psi table is rebuilt for the new Theta
   (:func:`~ilcrf_pyro.inference.updates.with_theta`).

With ``background=True`` psi_ho of each class is the mixture (1 - eps) psi_ho + eps u of
:meth:`~ilcrf_pyro.affordances.AffordanceParams.with_background` (u: an object anywhere
in a room), and step 2 is one EM step over which component placed each object: the
responsibility of the background, r_i = eps u / ((1 - eps) psi_i + eps u), under the
Theta before the step; eps of a class becomes the weighted mean of its objects' r_i, and
each object enters the MAP of Theta with weight 1 - r_i (:func:`background_step`). The
shares start at :data:`BACKGROUND_START`.

With ``sharing`` > 0 (class-aware sharing of humans, :mod:`ilcrf_pyro.sharing`), each
iteration starts by estimating the affinity A from the chains' current assignments
(pooled over scenes, :func:`~ilcrf_pyro.sharing.sharing_affinity`) and its z-updates
carry the pairwise factor under that A; the result keeps the estimate from the final
chains (:attr:`LearnedAffordances.sharing`).

With ``learn_sitting_share`` B_h's mass s on the sitting configurations is learned too:
the humans of the DP are draws from B_h (each occupied human's configuration, one per
table), so given the chains s has the posterior Beta(2 + sitting, 2 + standing) under a
Beta(2, 2) prior, pooled over the lattices of all scenes; after every iteration s
becomes its mode, (sitting + 1) / (humans + 2) (:func:`learned_sitting_share`), and the
next iteration's chains sample under it (sets of ``human_sets`` keep their own B_h and
are not counted). The result keeps the last s for the test chains.

The settings of a run are a :class:`LearningSettings` (the ``[learning]`` table of a
``models/`` file) plus the human prior (:mod:`ilcrf_pyro.human_priors`), B_psi, the
classes and the dtype.

The traces record, after each iteration, the Pyro model's log joint
(:func:`~ilcrf_pyro.inference.chain.log_joint`) summed over scenes, the total
number of occupied humans, Theta (after the iteration's MAP update) and, per scene,
the candidate indices of its occupied humans (for figures of the learning progress,
the paper's Fig. 7).

Choices
-------
* Start: Theta starts at :func:`initial_theta`, the prior mode of B_psi with a flat
  orientation term (objects about 1 m from the torso, in front of it, at its height, in
  any orientation), and each object starts with its own human at a uniform random
  candidate (:func:`~ilcrf_pyro.inference.chain.init_state`); the first z-draws merge
  them. On data with known humans, Theta = the MAP for those random humans, and the
  plain prior mode (whose kappa_o = 1 favours humans facing the way their objects
  face), settled in worse modes more often; starting all objects of a room with one
  human ended at a lower log joint on AI2-THOR (-285,063 against -284,775).
* Identifiability: turning every human about its torso by the same angle changes r and o
  by the same amount and leaves d, v unchanged; the candidate sets of B_h are (nearly)
  invariant to such turns (all yaws at every place), so mu_r and mu_o are identified only up to a
  common rotation (the nearly flat B_psi hardly breaks the tie); their difference, the
  kappas, d and v are identified.
* Classes: ``classes=None`` learns every category with at least ``min_count`` objects
  (sorted by name); categories with fewer objects are skipped, and so are their objects
  (they take no part in the chains). An explicit ``classes`` list must name categories
  that occur; its classes with fewer than ``min_count`` objects are skipped too. Scenes
  with no object of a learned class get no chain.
* One ``torch.Generator`` (seeded with ``seed``) drives all chains, scene after scene,
  so a run is reproducible and, with its state saved, resumable exactly:
  ``fit(10)`` equals ``fit(5) -> save -> load -> resume 5 more``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch
from sklearn.base import BaseEstimator
from torch import Tensor
from tqdm.auto import tqdm

from ilcrf_pyro.affordances import (
    DEFAULT_DENSITY,
    FIELDS,
    KAPPA_MAX,
    KAPPA_MIN,
    LOG_BACKGROUND,
    LOG_KAPPA_O,
    AffordanceParams,
    AffordancePrior,
    affordance_log_density,
    check_density,
    check_kappa_max,
)
from ilcrf_pyro.checks import (
    check_bool,
    check_choice,
    check_device,
    check_in_interval,
    check_int,
    check_nonnegative,
    check_positive,
    check_share,
)
from ilcrf_pyro.human_priors import HUMAN_PRIORS, DirichletProcess, HumanPrior, human_prior
from ilcrf_pyro.humans import SEAT_YAWS, HumanCandidates, human_candidates
from ilcrf_pyro.inference import (
    PHASES,
    Chain,
    GibbsProblem,
    GibbsState,
    expected_human_features,
    human_features,
    init_state,
    log_joint,
    map_theta,
    with_theta,
)
from ilcrf_pyro.io import atomic_output
from ilcrf_pyro.scene import Scene, SceneObject
from ilcrf_pyro.sharing import sharing_affinity

#: The per-scene updates of the training phase; Theta is updated once, pooled, per iteration.
SCENE_UPDATES = tuple(name for name in PHASES[("arrangement", "training")] if name != "theta")


@dataclass(frozen=True)
class LearningSettings:
    """The settings of the training phase, validated (a ``models/`` file's ``[learning]``).

    Attributes:
        num_iterations: iterations to run (each: sweeps, then one pooled MAP); >= 0.
        sweeps_per_iteration: z/h sweeps per scene between MAP updates.
        grid_step, num_yaws: the candidate set C of each scene (metres, yaws per place).
        num_aux: m, auxiliary humans per Algorithm 8 step.
        seed: seed of the one generator that drives all chains.
        min_count: classes with fewer training objects are skipped.
        theta_step: the pooled Theta update of each iteration (:data:`THETA_STEPS`):
            ``"sampled"``, the MAP from each object's one sampled human (Eq. 16 as
            written); ``"expected"``, EM over the humans given z: the MAP from every
            object's features weighted by its human's posterior over the candidates
            (:func:`~ilcrf_pyro.inference.updates.expected_human_features`);
            ``"held_out"``, the same with each object's human placed by the human's
            other objects only (``held_out=True`` there).
        background: learn each class's background share eps (module docstring): psi_ho
            mixed with a density that no human shapes.
        kappa_max: the largest kappa_r and kappa_o that the pooled MAP may give (the MAP
            under that constraint, :func:`~ilcrf_pyro.affordances.map_update`; default
            :data:`~ilcrf_pyro.affordances.KAPPA_MAX`, no constraint in practice).
            Hidden humans can take the place and yaw that fit their objects' bearings,
            and learn bearings several times more concentrated than the people who used
            the objects (``experiments/humans_vs_truth.py``'s spread ratios).
        sharing: the strength of class-aware sharing of humans (:mod:`ilcrf_pyro.sharing`),
            >= 0; 0 (the default) is the plain DP. Above 0, after every iteration the
            affinity A is estimated from the chains' assignments and the next
            iteration's z-updates carry the pairwise factor; the last estimate is kept
            (:attr:`LearnedAffordances.sharing`) for the test chains.
        anneal_start, anneal_iterations, anneal_form: deterministic annealing of the z/h
            sweeps. The sweeps of iteration t (counted from the start of the run,
            resumed iterations included) sample the humans under a psi_ho tempered by
            w_t = anneal_start^(1 - t / anneal_iterations) for t < anneal_iterations and
            1 after; the pooled MAP and the traced log joint use psi_ho itself.
            anneal_start in (0, 1] (1, or ``anneal_iterations = 0``, the default: no
            annealing). A flatter psi_ho holds each hidden human less tightly at its
            objects' preferred offsets, so that the first MAP steps do not tighten Theta
            around humans placed for them. ``anneal_form`` (:data:`ANNEAL_FORMS`) says
            what is tempered: ``"spreads"``, the density over the features, with the
            Jacobian to the object's location whole
            (:meth:`~ilcrf_pyro.affordances.AffordanceParams.tempered`: Theta's spreads
            widened by 1/sqrt(w_t)); ``"psi"``, psi_ho^{w_t}, the density over location
            (:meth:`~ilcrf_pyro.affordances.AffordanceParams.with_weights`), which tempers
            the Jacobian's 1/d^2 too: B_h's floor candidates, which outnumber the near ones
            as the area element grows, then pull the humans away from their objects (the
            README's annealing paragraphs).
        learn_sitting_share: learn B_h's mass on the sitting configurations (module
            docstring): after every iteration the share s of each lattice becomes the MAP
            of s under a Beta(2, 2) prior given the occupied humans of all chains,
            (sitting + 1) / (humans + 2) (:func:`learned_sitting_share`), and the next
            iteration's chains sample under it; the last one is kept
            (:attr:`LearnedAffordances.sitting_share`) for the test chains. The run's
            ``sitting_share`` is where s starts (None: uniform over C for the first
            iteration). Uniform over C, the seats hold a few percent of B_h.
    """

    num_iterations: int = 10
    sweeps_per_iteration: int = 2
    grid_step: float = 0.25
    num_yaws: int = 8
    num_aux: int = 3
    seed: int = 0
    min_count: int = 1
    theta_step: str = "sampled"
    background: bool = False
    kappa_max: float = KAPPA_MAX
    sharing: float = 0.0
    anneal_start: float = 1.0
    anneal_iterations: int = 0
    anneal_form: str = "spreads"
    learn_sitting_share: bool = False

    def __post_init__(self) -> None:
        check_int("num_iterations", self.num_iterations, 0)
        for key in ("sweeps_per_iteration", "num_yaws", "num_aux", "min_count"):
            check_int(key, getattr(self, key), 1)
        check_positive("grid_step", self.grid_step)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        check_choice("theta_step", self.theta_step, THETA_STEPS)
        for key in ("background", "learn_sitting_share"):
            check_bool(key, getattr(self, key))
        object.__setattr__(self, "kappa_max", check_kappa_max(self.kappa_max))
        object.__setattr__(self, "sharing", check_nonnegative("sharing", self.sharing))
        object.__setattr__(self, "anneal_start",
                           check_in_interval("anneal_start", self.anneal_start, 0, 1))
        check_int("anneal_iterations", self.anneal_iterations, 0)
        check_choice("anneal_form", self.anneal_form, ANNEAL_FORMS)

    def anneal_weight(self, iteration: int) -> float:
        """w_t, the weight of psi_ho in the sweeps of (0-based) iteration ``iteration``."""
        return anneal_weight(self.anneal_start, self.anneal_iterations, iteration)


def anneal_weight(start: float, iterations: int, iteration: int) -> float:
    """The annealing schedule of :class:`LearningSettings`: ``start`` at iteration 0,
    rising geometrically to 1 at ``iterations`` and 1 from there on."""
    if iteration >= iterations:
        return 1.0
    return start ** (1.0 - iteration / iterations)


def parse_anneal(text: str, separator: str = ",") -> tuple[float, int]:
    """An annealing schedule written ``W0<separator>K`` (e.g. ``"0.3,20"``) as
    ``(anneal_start, anneal_iterations)``, checked by :class:`LearningSettings`.

    Raises:
        ValueError: not two parts, a part that is not a number (K: an integer), or a
            value that :class:`LearningSettings` refuses (named).
    """
    parts = text.split(separator)
    try:
        if len(parts) != 2:
            raise ValueError
        start, iterations = float(parts[0]), int(parts[1])
    except ValueError:
        raise ValueError(f"use W0{separator}K (a weight and a number of iterations), got "
                         f"{text!r}") from None
    settings = LearningSettings(anneal_start=start, anneal_iterations=iterations)
    return settings.anneal_start, settings.anneal_iterations


#: The forms of the pooled Theta update of :func:`fit_affordances`.
THETA_STEPS = ("sampled", "expected", "held_out")

#: What annealing tempers (:class:`LearningSettings`): the features' density, psi_ho itself.
ANNEAL_FORMS = ("spreads", "psi")

#: The background share eps of every class before the first EM step (``background=True``).
BACKGROUND_START = 0.5


#: The settings of :class:`LearningSettings` that fix a run (a resumed run keeps them).
RUN_SETTINGS = tuple(f.name for f in dataclasses.fields(LearningSettings)
                     if f.name != "num_iterations")

_FORMAT = "ilcrf_pyro.LearnedAffordances"
_VERSION = 1


@dataclass(eq=False)
class LearnedAffordances:
    """The result of :func:`fit_affordances`: Theta per class plus what resuming needs.

    Attributes:
        classes: the M learned class names; row m of ``theta`` is ``classes[m]``.
        theta: :class:`~ilcrf_pyro.affordances.AffordanceParams` ``(M, 8)``.
        counts: training objects per class, ``(M,)`` ints.
        settings: every argument that fixes the run (:data:`RUN_SETTINGS`, ``dtype``,
            the human prior as ``human_prior``, ``num_humans``, ``alpha_h``,
            ``affordance_density``, ``sitting_share``, ``seat_yaws``, ``classes``, ``prior`` as
            ``{"loc", "scale"}`` lists); plain Python values.
        log_joint_trace: per iteration, the log joint summed over scenes.
        num_humans_trace: per iteration, the occupied humans summed over scenes.
        theta_trace: per iteration, Theta after its MAP update: an ``(M, 8)`` CPU tensor
            of unconstrained coordinates (rows as ``theta``; the last equals ``theta``).
            Empty for files saved before it was recorded.
        humans_trace: per iteration, ``{scene_id: (K_s,) long}``: the distinct candidate
            indices (into the scene's :func:`~ilcrf_pyro.humans.human_candidates` with the
            run's ``grid_step`` and ``num_yaws``, or into its set of ``human_sets``) of the
            occupied humans of each chain after the iteration. Empty for files saved before
            it was recorded.
        sharing: ``(M, M)`` float64 affinity A of class-aware sharing (rows and columns
            as ``classes``) from the last iteration's chains, or None (``sharing`` 0, and
            files saved before it was a setting).
        sitting_share_trace: per iteration, B_h's learned mass on the sitting
            configurations after it (``learn_sitting_share``; empty otherwise, in files
            saved before it was a setting, and where every scene has a set of
            ``human_sets``).
        chains: per trained scene, ``{"scene_id", "object_ids", "z" (N,), "h" (N,),
            "sitting" (N,) bool}``: the final chain state (z, h as in
            :class:`~ilcrf_pyro.inference.problem.GibbsState`) and whether each object's
            human is a sitting configuration.
        generator_state: the ``torch.Generator`` state after the last iteration.
    """

    classes: list[str]
    theta: AffordanceParams
    counts: list[int]
    settings: dict
    log_joint_trace: list[float] = field(default_factory=list)
    num_humans_trace: list[int] = field(default_factory=list)
    chains: list[dict] = field(default_factory=list)
    generator_state: Tensor | None = None
    theta_trace: list[Tensor] = field(default_factory=list)
    humans_trace: list[dict[str, Tensor]] = field(default_factory=list)
    sharing: Tensor | None = None
    sitting_share_trace: list[float] = field(default_factory=list)

    def object_tensors(self, objects: Sequence[SceneObject],
                       device: torch.device | str | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """The Gibbs inputs of ``objects`` of learned classes, in Theta's dtype: see
        :func:`object_tensors`."""
        return object_tensors(objects, self.classes, dtype=self.theta.dtype, device=device)

    @property
    def prior(self) -> AffordancePrior:
        """B_psi of the run, in Theta's dtype (test-time samplers use the same prior)."""
        return _prior_from_settings(self.settings, self.theta.dtype)

    @property
    def density(self) -> str:
        """The form of psi_ho the affordances were learned with (:data:`~ilcrf_pyro.
        affordances.DENSITIES`); files written before it was a setting used
        ``"features"``."""
        return self.settings.get("affordance_density", LEGACY_DENSITY)

    @property
    def sitting_share(self) -> float | None:
        """B_h's mass on sitting humans in the last training chains, and so in the test
        chains: the last learned one (``learn_sitting_share``), else the run's setting
        (None: uniform over C, as in files written before it was a setting)."""
        if self.sitting_share_trace:
            return self.sitting_share_trace[-1]
        return self.settings.get("sitting_share")

    @property
    def lattice_options(self) -> dict:
        """The run's B_h and seat yaws as its settings asked for them, what a model's
        specification must match: with ``learn_sitting_share`` the share that learning
        started from, not the learned one of :attr:`candidate_options`."""
        return {"sitting_share": self.settings.get("sitting_share"),
                "seat_yaws": self.seat_yaws}

    @property
    def seat_yaws(self) -> str:
        """The yaws of the sitting configurations in the training chains
        (:data:`~ilcrf_pyro.humans.SEAT_YAWS`; ``"any"`` in files written before it was a
        setting)."""
        return self.settings.get("seat_yaws", SEAT_YAWS[0])

    @property
    def candidate_options(self) -> dict:
        """The run's B_h and seat yaws as :func:`~ilcrf_pyro.humans.human_candidates`
        keyword arguments, for a scene's lattice under the learned model."""
        return {"sitting_share": self.sitting_share, "seat_yaws": self.seat_yaws}

    @property
    def num_iterations(self) -> int:
        """Iterations run so far (over all resumed runs)."""
        return len(self.log_joint_trace)

    def constrained(self) -> dict[str, dict[str, float]]:
        """``{class: {field: value}}`` of the constrained Theta (:data:`FIELDS` order)."""
        values = self.theta.constrained.double().tolist()
        return {name: dict(zip(FIELDS, row, strict=True))
                for name, row in zip(self.classes, values, strict=True)}

    def to_dict(self) -> dict:
        """Plain tensors, lists and dicts (loadable with ``weights_only=True``)."""
        return {
            "format": _FORMAT, "version": _VERSION, "classes": list(self.classes),
            "theta": self.theta.to("cpu").state_dict(), "counts": list(self.counts),
            "settings": dict(self.settings), "log_joint_trace": list(self.log_joint_trace),
            "num_humans_trace": list(self.num_humans_trace),
            "chains": [{key: value.cpu() if isinstance(value, Tensor) else value
                        for key, value in chain.items()} for chain in self.chains],
            "generator_state": self.generator_state,
            "theta_trace": [theta.cpu() for theta in self.theta_trace],
            "humans_trace": [{scene: index.cpu() for scene, index in humans.items()}
                             for humans in self.humans_trace],
            "sharing": None if self.sharing is None else self.sharing.cpu(),
            "sitting_share_trace": list(self.sitting_share_trace),
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``path`` atomically with ``torch.save``; return the path."""
        with atomic_output(path) as tmp:
            torch.save(self.to_dict(), tmp)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> LearnedAffordances:
        """Read a file written by :meth:`save`.

        Raises:
            FileNotFoundError: no file at ``path``.
            ValueError: the file is not a saved :class:`LearnedAffordances` (the message
                names the path).
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no learned affordances file at {str(path)!r}")
        try:
            data = torch.load(path, weights_only=True)
        except Exception as error:
            raise ValueError(f"{str(path)!r} is not a readable learned affordances file: "
                             f"{error}") from error
        return cls.from_dict(data, source=repr(str(path)))

    @classmethod
    def from_dict(cls, data, source: str = "learned affordances") -> LearnedAffordances:
        """The result that :meth:`to_dict` described; ``ValueError`` naming ``source`` if
        ``data`` is not one."""
        if not isinstance(data, dict) or data.get("format") != _FORMAT:
            raise ValueError(f"{source} is not a saved LearnedAffordances "
                             f"(format {_FORMAT!r} expected)")
        try:
            return cls(classes=list(data["classes"]),
                       theta=AffordanceParams.from_state_dict(data["theta"]),
                       counts=list(data["counts"]), settings=dict(data["settings"]),
                       log_joint_trace=list(data["log_joint_trace"]),
                       num_humans_trace=list(data["num_humans_trace"]),
                       chains=list(data["chains"]), generator_state=data["generator_state"],
                       theta_trace=list(data.get("theta_trace", [])),
                       humans_trace=[dict(h) for h in data.get("humans_trace", [])],
                       sharing=data.get("sharing"),
                       sitting_share_trace=[float(share) for share in
                                            data.get("sitting_share_trace", [])])
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{source}: corrupt learned affordances "
                             f"({type(error).__name__}: {error})") from error


@dataclass(frozen=True, eq=False)
class _Chain:
    """One training scene's chain: the scene id, the ids of its learned objects, its state."""

    scene_id: str
    object_ids: list[str]
    state: GibbsState


def fit_affordances(scenes: Sequence[Scene], *, num_iterations: int | None = None,
                    sweeps_per_iteration: int | None = None, grid_step: float | None = None,
                    num_yaws: int | None = None, num_aux: int | None = None,
                    seed: int | None = None, min_count: int | None = None,
                    theta_step: str | None = None, background: bool | None = None,
                    kappa_max: float | None = None, sharing: float | None = None,
                    anneal_start: float | None = None, anneal_iterations: int | None = None,
                    anneal_form: str | None = None, learn_sitting_share: bool | None = None,
                    humans: HumanPrior | None = None,
                    prior: AffordancePrior | None = None,
                    affordance_density: str | None = None,
                    sitting_share: float | None = None,
                    seat_yaws: str | None = None,
                    classes: Sequence[str] | None = None,
                    human_sets: Mapping[str, HumanCandidates] | None = None,
                    progress: bool = True,
                    device: torch.device | str | None = None,
                    dtype: torch.dtype | None = None,
                    resume: LearnedAffordances | None = None) -> LearnedAffordances:
    """Learn Theta per class from training scenes (module docstring for the algorithm).

    Args:
        scenes: the training scenes; only their furniture (for C) and small objects
            (``category``, ``position``, ``yaw``) are read.
        num_iterations, sweeps_per_iteration, grid_step, num_yaws, num_aux, seed,
            min_count, theta_step, background, kappa_max, sharing, anneal_start,
            anneal_iterations, anneal_form, learn_sitting_share: the
            :class:`LearningSettings` (None: its default, or with ``resume`` the saved
            run's); ``num_iterations`` are the iterations to run now.
        humans: the human prior of each scene (:mod:`ilcrf_pyro.human_priors`; default
            the DP with alpha_h = 1; :class:`~ilcrf_pyro.human_priors.FixedHumans` is the
            FLCRF, :class:`~ilcrf_pyro.human_priors.PerObjectHumans` the ILCRF-NSH; a
            prior without humans learns nothing and is refused).
        prior: B_psi (default ``AffordancePrior()``).
        affordance_density: the form of psi_ho in the chains (default ``"location"``, a
            density over the object's relative location; ``"features"``: the ablation).
        sitting_share: B_h's mass on the sitting configurations of each scene's lattice
            (:class:`~ilcrf_pyro.humans.HumanCandidates`); None: uniform over C. With
            ``learn_sitting_share``, where the learned share starts. The sets of
            ``human_sets`` keep their own B_h.
        seat_yaws: the yaws of the lattice's sitting configurations
            (:data:`~ilcrf_pyro.humans.SEAT_YAWS`; default ``"any"``; ``"facing"``: a
            seat that knows its front is sat on facing it; ``"front"``: exactly along
            it).
        classes: class names to learn (default: every category with >= ``min_count``
            objects).
        human_sets: ``{scene id: candidate set}``, the humans of those scenes instead of
            their lattice (e.g. the true occupants of synthetic rooms: an oracle); not a
            setting of the run, so a resumed run must be given the same.
        progress: show a tqdm bar over iterations with the summed log joint.
        device: where the chains run (default CPU); dtype: float dtype (default float32).
        resume: a previous result for the same scenes: its chains, Theta, generator state
            and settings continue; the settings arguments must then be left None or equal
            to the saved ones.

    Returns:
        :class:`LearnedAffordances` (traces extend ``resume``'s).

    Raises:
        ValueError: no scenes, no object of a learned class, a class in ``classes``
            that no scene has (named), a bad argument, or a ``resume`` that does not
            match the scenes or the settings.
    """
    if num_iterations is None:
        num_iterations = LearningSettings.num_iterations
    check_int("num_iterations", num_iterations, 0)
    given = {"sweeps_per_iteration": sweeps_per_iteration, "grid_step": grid_step,
             "num_yaws": num_yaws, "num_aux": num_aux, "seed": seed, "min_count": min_count,
             "theta_step": theta_step, "background": background,
             "kappa_max": None if kappa_max is None else check_kappa_max(kappa_max),
             "sharing": None if sharing is None else check_nonnegative("sharing", sharing),
             "anneal_start": (None if anneal_start is None
                              else check_in_interval("anneal_start", anneal_start, 0, 1)),
             "anneal_iterations": (None if anneal_iterations is None
                                   else check_int("anneal_iterations", anneal_iterations, 0)),
             "anneal_form": (None if anneal_form is None
                             else check_choice("anneal_form", anneal_form, ANNEAL_FORMS)),
             "learn_sitting_share": learn_sitting_share,
             "dtype": None if dtype is None else _dtype_name(dtype),
             **({} if humans is None else _humans_settings(humans)),
             "affordance_density": (None if affordance_density is None
                                    else check_density(affordance_density)),
             "sitting_share": check_share("sitting_share", sitting_share),
             "seat_yaws": (None if seat_yaws is None
                           else check_choice("seat_yaws", seat_yaws, SEAT_YAWS)),
             "classes": None if classes is None else list(classes),
             "prior": None if prior is None else _prior_settings(prior)}
    scenes = list(scenes)
    if not scenes:
        raise ValueError("fit_affordances: no training scenes")
    settings = _resolve_settings(given, resume)
    device = check_device("cpu" if device is None else device, "fit_affordances")
    generator = torch.Generator(device=device)
    chains, learned, counts = _start(scenes, settings, device, generator, resume,
                                     human_sets or {})
    log_joints = [] if resume is None else list(resume.log_joint_trace)
    num_humans = [] if resume is None else list(resume.num_humans_trace)
    thetas = [] if resume is None else list(resume.theta_trace)
    humans = [] if resume is None else list(resume.humans_trace)
    shares = [] if resume is None else list(resume.sitting_share_trace)
    lattices = [chain.scene_id not in (human_sets or {}) for chain in chains]
    bar = tqdm(range(num_iterations), desc="learning affordances", disable=not progress)
    for _ in bar:
        weight = anneal_weight(settings["anneal_start"], settings["anneal_iterations"],
                               len(log_joints))
        chains = _with_sharing(chains, settings["sharing"])
        chains = _iterate(chains, settings["sweeps_per_iteration"], settings["theta_step"],
                          settings["background"], settings["kappa_max"],
                          (weight, settings["anneal_form"]), generator)
        if settings["learn_sitting_share"] and any(lattices):
            shares.append(learned_sitting_share(
                [chain.state for chain, lattice in zip(chains, lattices, strict=True)
                 if lattice]))
            chains = _with_sitting_share(chains, lattices, shares[-1])
        log_joints.append(sum(float(log_joint(chain.state)) for chain in chains))
        num_humans.append(sum(chain.state.num_humans for chain in chains))
        thetas.append(chains[0].state.theta.unconstrained.detach().to("cpu").clone())
        humans.append({chain.scene_id: torch.unique(chain.state.h[chain.state.z]).cpu()
                       for chain in chains})
        bar.set_postfix(log_joint=f"{log_joints[-1]:.1f}", humans=num_humans[-1])
    return LearnedAffordances(
        classes=learned, theta=chains[0].state.theta.to("cpu"), counts=counts,
        settings=settings, log_joint_trace=log_joints, num_humans_trace=num_humans,
        chains=[_chain_record(chain) for chain in chains],
        generator_state=generator.get_state(), theta_trace=thetas, humans_trace=humans,
        sharing=_sharing_estimate(chains, settings["sharing"]), sitting_share_trace=shares)


def _iterate(chains: list[_Chain], sweeps: int, theta_step: str, background: bool,
             kappa_max: float, tempering: tuple[float, str],
             generator: torch.Generator) -> list[_Chain]:
    """One iteration: ``sweeps`` z/h sweeps per scene under psi_ho tempered by
    ``tempering`` = (w, anneal form), then one pooled MAP Theta for all."""
    theta = chains[0].state.theta
    weight, form = tempering
    starts = [chain.state for chain in chains]
    if weight != 1.0:
        tempered = (theta.tempered(weight) if form == "spreads"
                    else theta.with_weights([weight] * theta.num_types))
        starts = [with_theta(state, tempered) for state in starts]
    swept = [Chain(state, generator, SCENE_UPDATES).advance(sweeps) for state in starts]
    theta = _pooled_map(swept, theta, theta_step, background, kappa_max)
    return [_Chain(chain.scene_id, chain.object_ids, with_theta(state, theta))
            for chain, state in zip(chains, swept, strict=True)]


def learned_sitting_share(states: Sequence[GibbsState]) -> float:
    """The M-step of B_h's sitting share (``learn_sitting_share``): the mode of its
    Beta(2 + sitting, 2 + standing) posterior, (sitting + 1) / (humans + 2), over the
    occupied humans of ``states`` (each human counted once, however many objects it
    uses)."""
    sitting = humans = 0
    for state in states:
        occupied = torch.unique(state.z)
        sitting += int(state.problem.candidates.is_sitting[state.h[occupied]].sum())
        humans += occupied.numel()
    return (sitting + 1) / (humans + 2)


def _with_sitting_share(chains: list[_Chain], lattices: list[bool],
                        share: float) -> list[_Chain]:
    """The chains with B_h's sitting share ``share`` on the lattices (where ``lattices``
    is true; the others keep their sets' own B_h)."""
    return [_Chain(chain.scene_id, chain.object_ids, chain.state.replace(
        problem=dataclasses.replace(chain.state.problem,
                                    candidates=chain.state.problem.candidates
                                    .with_sitting_share(share))))
        if lattice else chain for chain, lattice in zip(chains, lattices, strict=True)]


def _sharing_estimate(chains: list[_Chain], strength: float) -> Tensor | None:
    """A from the chains' assignments and classes
    (:func:`~ilcrf_pyro.sharing.sharing_affinity`), or None where ``strength`` is 0 (the
    plain DP)."""
    if strength == 0:
        return None
    return sharing_affinity([chain.state.z for chain in chains],
                            [chain.state.omega for chain in chains],
                            chains[0].state.theta.num_types, strength)


def _with_sharing(chains: list[_Chain], strength: float) -> list[_Chain]:
    """The chains with their z-updates under the A of their current assignments (as they
    are where ``strength`` is 0, or the human prior does not resample z)."""
    if not chains[0].state.problem.humans.resamples_assignments:
        return chains
    affinity = _sharing_estimate(chains, strength)
    if affinity is None:
        return chains
    return [_Chain(chain.scene_id, chain.object_ids, chain.state.replace(
        problem=dataclasses.replace(chain.state.problem, sharing=affinity)))
        for chain in chains]


def _pooled_map(states: Sequence[GibbsState], theta: AffordanceParams, theta_step: str,
                background: bool, kappa_max: float) -> AffordanceParams:
    """Eq. 16 over the objects of all scenes, each relative to its own sampled human
    (``"sampled"``) or to its human's likeliest candidates under the states' tables,
    weighted (``"expected"``, ``"held_out"``); with the background's EM step under
    ``theta``, the Theta before the step, where ``background``."""
    first = states[0]
    omegas = [s.omega for s in states]
    if theta_step == "sampled":
        features = [human_features(s) for s in states]
        weights = [torch.ones_like(f.d) for f in features]
    else:
        held_out = theta_step == "held_out"
        features, weights, _ = (list(x) for x in zip(
            *(expected_human_features(s, held_out=held_out) for s in states), strict=True))
    if background:
        shares, weights = background_step(theta, features, omegas, weights,
                                          first.problem.affordance_density)
    theta = map_theta(first.problem.prior, features, omegas, theta.num_types, weights,
                      kappa_max=kappa_max)
    return theta.with_background(shares) if background else theta


def background_step(theta: AffordanceParams, features: Sequence, omegas: Sequence[Tensor],
                    weights: Sequence[Tensor], density: str
                    ) -> tuple[Tensor, list[Tensor]]:
    """The EM step of the background shares (module docstring).

    Args:
        theta: Theta with its shares eps ``(M,)``, before the step.
        features: per scene, :class:`~ilcrf_pyro.affordances.RelativeFeatures` ``(N_s,)``
            or ``(N_s, T)`` of each object relative to its human (or T candidates).
        omegas: per scene, ``(N_s,)`` class of each object.
        weights: per scene, the weights of the rows of ``features``.
        density: the form of psi_ho.

    Returns:
        ``(shares, weights)``: the new eps ``(M,)`` (the weighted mean responsibility of
        the background over each class's objects; unchanged for a class without
        weight) and per scene the rows' weights times 1 - r.
    """
    shares = theta.background
    plain = theta.with_background(None).with_weights(None)
    total = torch.zeros(theta.num_types, dtype=torch.float64, device=theta.device)
    from_background = torch.zeros_like(total)
    kept = []
    for f, omega, w in zip(features, omegas, weights, strict=True):
        types = omega.reshape(-1, *[1] * (f.d.dim() - 1))
        log_psi = affordance_log_density(f, plain, types, density=density)
        share = shares[types]
        responsibility = torch.sigmoid(torch.log(share) + LOG_BACKGROUND
                                       - torch.log1p(-share) - log_psi)
        types = types.expand(f.d.shape).reshape(-1)
        total.index_add_(0, types, w.reshape(-1).double())
        from_background.index_add_(0, types, (w * responsibility).reshape(-1).double())
        kept.append(w * (1.0 - responsibility))
    has_weight = total > 0
    new = torch.where(has_weight, from_background / total.clamp_min(1e-300),
                      shares.double())
    return new.to(theta.dtype), kept


def _start(scenes: list[Scene], settings: dict, device: torch.device,
           generator: torch.Generator, resume: LearnedAffordances | None,
           human_sets: Mapping[str, HumanCandidates]):
    """The chains, the learned class names and their counts, fresh or resumed."""
    learned, counts = _select_classes(scenes, settings["classes"], settings["min_count"])
    dtype = getattr(torch, settings["dtype"])
    prior = _prior_from_settings(settings, dtype).to(device, dtype)
    humans = settings_humans(settings)
    index = {name: m for m, name in enumerate(learned)}
    if resume is None:
        generator.manual_seed(settings["seed"])
        theta = _initial_state_theta(prior, len(learned), settings["background"])
        theta, saved = theta.to(device, dtype), {}
    else:
        _check_resume(resume, learned)
        theta = resume.theta.to(device, dtype)
        saved = {chain["scene_id"]: chain for chain in resume.chains}
    chains = []
    for scene in scenes:
        objects = [obj for obj in scene.objects if obj.category in index]
        if not objects:
            continue
        if resume is not None and scene.id not in saved:
            raise ValueError(f"resume: scene {scene.id!r} has no saved chain")
        candidates = (human_sets[scene.id].to(device, dtype) if scene.id in human_sets else
                      human_candidates(scene, settings["grid_step"], settings["num_yaws"],
                                       device=device, dtype=dtype,
                                       sitting_share=(settings["sitting_share"]
                                                      if resume is None
                                                      else resume.sitting_share),
                                       seat_yaws=settings["seat_yaws"]))
        problem = GibbsProblem(
            candidates,
            prior=prior, humans=humans, alpha_psi=1.0, num_aux=settings["num_aux"],
            omega_mode="fixed", affordance_density=settings["affordance_density"])
        position, yaw, omega = object_tensors(objects, learned, dtype=dtype, device=device)
        ids = [obj.id for obj in objects]
        if resume is None:
            state = init_state(problem, position, yaw, theta, omega, generator)
        else:
            state = _resumed_state(problem, position, yaw, theta, omega, saved[scene.id],
                                   scene.id, ids)
        chains.append(_Chain(scene.id, ids, state))
    if resume is not None:
        if len(chains) != len(resume.chains):
            raise ValueError(f"resume: {len(resume.chains)} saved chains but {len(chains)} "
                             "training scenes with learned objects")
        generator.set_state(resume.generator_state)
    return chains, learned, counts


def _initial_state_theta(prior: AffordancePrior, num_types: int,
                         background: bool) -> AffordanceParams:
    """:func:`initial_theta`, with every background share at :data:`BACKGROUND_START`
    where the run learns them."""
    theta = initial_theta(prior, num_types)
    return theta.with_background([BACKGROUND_START] * num_types) if background else theta


def object_tensors(objects: Sequence[SceneObject], classes: Sequence[str], *,
                   dtype: torch.dtype, device: torch.device | str | None = None,
                   ) -> tuple[Tensor, Tensor, Tensor]:
    """``(position (N, 3), yaw (N,), omega (N,))`` of objects whose categories are in
    ``classes``: box centres, yaws and the class index of each (the fixed omega = class)."""
    index = {name: m for m, name in enumerate(classes)}
    position = torch.tensor([obj.position for obj in objects], dtype=dtype, device=device)
    yaw = torch.tensor([obj.yaw for obj in objects], dtype=dtype, device=device)
    omega = torch.tensor([index[obj.category] for obj in objects], dtype=torch.long,
                         device=device)
    return position.reshape(-1, 3), yaw, omega


def initial_theta(prior: AffordancePrior, num_types: int) -> AffordanceParams:
    """The starting Theta ``(M, 8)``: the prior mode with a flat orientation term.

    The mode of the default B_psi says: objects about 1 m from the torso (mu_d = 0),
    at its height, in front (mu_r = 0, kappa_r = 1). Its orientation term (mu_o = 0,
    kappa_o = 1) would say that objects face the way their human faces, which is wrong
    for the classes that face their user (a tv, a monitor): started there, the chains
    settle in humans that turn their backs on such objects. kappa_o = KAPPA_MIN leaves
    the orientation to be learned.
    """
    mode = prior.mode().unconstrained.expand(num_types, 8).clone()
    mode[:, LOG_KAPPA_O] = math.log(KAPPA_MIN)
    return AffordanceParams(mode)


def _resumed_state(problem: GibbsProblem, position: Tensor, yaw: Tensor,
                   theta: AffordanceParams, omega: Tensor, saved: dict, scene_id: str,
                   ids: list[str]) -> GibbsState:
    """A state with the saved z and h (its table built for ``theta``, as after a MAP step)."""
    if list(saved["object_ids"]) != ids:
        raise ValueError(f"resume: scene {scene_id!r} has other objects than the saved chain")
    if int(saved["h"].max()) >= problem.num_candidates:
        raise ValueError(f"resume: scene {scene_id!r} has other candidates than the saved chain "
                         "(grid_step / num_yaws / furniture changed?)")
    device = problem.device
    # init_state draws random humans; they are replaced at once, so a throwaway generator
    # keeps the chain's own generator untouched.
    state = init_state(problem, position, yaw, theta, omega, torch.Generator(device=device),
                       z=saved["z"].to(device))
    return state.replace(h=saved["h"].to(device))


def _select_classes(scenes: list[Scene], classes: list[str] | None,
                    min_count: int) -> tuple[list[str], list[int]]:
    """The learned class names (given order, else sorted) and their object counts."""
    found = Counter(obj.category for scene in scenes for obj in scene.objects)
    if not found:
        raise ValueError("fit_affordances: the training scenes have no small objects")
    if classes is not None:
        unknown = [name for name in classes if name not in found]
        if unknown:
            raise ValueError(f"fit_affordances: class {unknown[0]!r} has no object in the "
                             f"training scenes (categories: {sorted(found)})")
        if len(set(classes)) != len(classes):
            raise ValueError(f"fit_affordances: classes has duplicates: {classes}")
    names = [name for name in (sorted(found) if classes is None else classes)
             if found[name] >= min_count]
    if not names:
        raise ValueError(f"fit_affordances: no class has at least min_count = {min_count} "
                         "objects")
    return names, [found[name] for name in names]


def _resolve_settings(given: dict, resume: LearnedAffordances | None) -> dict:
    """Fill defaults (fresh run) or the saved settings (resume); check the values."""
    if resume is None:
        defaults = {**dataclasses.asdict(LearningSettings()), "dtype": "float32",
                    **_humans_settings(DirichletProcess()),
                    "affordance_density": DEFAULT_DENSITY, "sitting_share": None,
                    "seat_yaws": SEAT_YAWS[0]}
        settings = {key: defaults[key] for key in _SETTINGS_ORDER}
        settings |= {"classes": None, "prior": _prior_settings(AffordancePrior())}
        settings.update({key: value for key, value in given.items() if value is not None})
    else:
        # runs saved before the human prior, the density, the Theta step, B_h's sitting
        # share, the seats' yaws, the annealing's form and the learned share were
        # settings had the DP, the density over the features, the sampled step, a
        # uniform B_h, every yaw on every seat, psi_ho^w and a fixed B_h
        settings = {**_humans_settings(DirichletProcess()),
                    "affordance_density": LEGACY_DENSITY, "theta_step": "sampled",
                    "background": False, "sitting_share": None, "seat_yaws": SEAT_YAWS[0],
                    "kappa_max": KAPPA_MAX, "sharing": 0.0, "anneal_start": 1.0,
                    "anneal_iterations": 0, "anneal_form": "psi",
                    "learn_sitting_share": False, **resume.settings}
        for key, value in given.items():
            if value is not None and value != settings.get(key):
                raise ValueError(f"resume: {key}={value!r} differs from the saved run's "
                                 f"{settings.get(key)!r}; leave it unset to continue")
    LearningSettings(**{key: settings[key] for key in RUN_SETTINGS})
    humans = settings_humans(settings)
    if not humans.has_humans:
        raise ValueError(f"humans={humans.name!r} has no humans to learn affordances from")
    return settings


#: The order of the keys of :attr:`LearnedAffordances.settings` (then classes, prior).
_SETTINGS_ORDER = ("sweeps_per_iteration", "grid_step", "num_yaws", "alpha_h", "num_aux", "seed",
                   "min_count", "dtype", "human_prior", "num_humans", "affordance_density",
                   "theta_step", "background", "sitting_share", "seat_yaws", "kappa_max",
                   "sharing", "anneal_start", "anneal_iterations", "anneal_form",
                   "learn_sitting_share")
#: The form of psi_ho of runs saved before it was a setting.
LEGACY_DENSITY = "features"


def _humans_settings(humans: HumanPrior) -> dict:
    """The human prior as :attr:`LearnedAffordances.settings` keys (None: not a setting of
    this prior)."""
    kept = humans.settings()
    return {"alpha_h": kept.get("alpha_h"), "human_prior": humans.name,
            "num_humans": kept.get("num_humans")}


def settings_humans(settings: dict) -> HumanPrior:
    """The human prior of a run's :attr:`LearnedAffordances.settings` (files written before
    a prior could lack ``alpha_h`` stored it for every prior: it is ignored there)."""
    name = settings["human_prior"]
    if name not in HUMAN_PRIORS:
        raise ValueError(f"human_prior must be one of {tuple(HUMAN_PRIORS)}, got {name!r}")
    alpha = settings["alpha_h"] if HUMAN_PRIORS[name].has_concentration else None
    return human_prior(name, num_humans=settings["num_humans"], alpha_h=alpha)


def _check_resume(resume: LearnedAffordances, learned: list[str]) -> None:
    if list(resume.classes) != learned:
        raise ValueError(f"resume: the saved classes {resume.classes} differ from the "
                         f"scenes' {learned}")
    if resume.generator_state is None or not resume.chains:
        raise ValueError("resume: the saved result has no chain state")


def _chain_record(chain: _Chain) -> dict:
    """The saved part of a chain: ids, z, h and whether each object's human sits."""
    state = chain.state
    human = state.h[state.z]
    return {"scene_id": chain.scene_id, "object_ids": list(chain.object_ids),
            "z": state.z.cpu(), "h": state.h.cpu(),
            "sitting": state.problem.candidates.is_sitting[human].cpu()}


def _prior_from_settings(settings: dict, dtype: torch.dtype) -> AffordancePrior:
    return AffordancePrior(settings["prior"]["loc"], settings["prior"]["scale"], dtype=dtype)


def _prior_settings(prior: AffordancePrior) -> dict:
    return {"loc": prior.loc.double().tolist(), "scale": prior.scale.double().tolist()}


def _dtype_name(dtype: torch.dtype) -> str:
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
    return str(dtype).removeprefix("torch.")


class AffordanceLearner(BaseEstimator):
    """A scikit-learn estimator over :func:`fit_affordances`: ``get_params`` /
    ``set_params`` / ``sklearn.base.clone`` see the constructor arguments, which are
    :func:`fit_affordances`'s keyword arguments (all but ``scenes`` and ``resume``; None:
    its default). :meth:`fit` sets ``affordances_`` (:class:`LearnedAffordances`),
    ``classes_`` and ``log_joint_trace_``.
    """

    def __init__(self, *, num_iterations: int | None = None,
                 sweeps_per_iteration: int | None = None, grid_step: float | None = None,
                 num_yaws: int | None = None, num_aux: int | None = None,
                 seed: int | None = None, min_count: int | None = None,
                 theta_step: str | None = None, background: bool | None = None,
                 kappa_max: float | None = None, sharing: float | None = None,
                 anneal_start: float | None = None, anneal_iterations: int | None = None,
                 anneal_form: str | None = None, learn_sitting_share: bool | None = None,
                 humans: HumanPrior | None = None,
                 prior: AffordancePrior | None = None, affordance_density: str | None = None,
                 sitting_share: float | None = None, seat_yaws: str | None = None,
                 classes: Sequence[str] | None = None,
                 human_sets: Mapping[str, HumanCandidates] | None = None,
                 progress: bool = True, device: torch.device | str | None = None,
                 dtype: torch.dtype | None = None):
        self.num_iterations = num_iterations
        self.sweeps_per_iteration = sweeps_per_iteration
        self.grid_step = grid_step
        self.num_yaws = num_yaws
        self.num_aux = num_aux
        self.seed = seed
        self.min_count = min_count
        self.theta_step = theta_step
        self.background = background
        self.kappa_max = kappa_max
        self.sharing = sharing
        self.anneal_start = anneal_start
        self.anneal_iterations = anneal_iterations
        self.anneal_form = anneal_form
        self.learn_sitting_share = learn_sitting_share
        self.humans = humans
        self.prior = prior
        self.affordance_density = affordance_density
        self.sitting_share = sitting_share
        self.seat_yaws = seat_yaws
        self.classes = classes
        self.human_sets = human_sets
        self.progress = progress
        self.device = device
        self.dtype = dtype

    def fit(self, scenes: Sequence[Scene]) -> AffordanceLearner:
        """Learn the affordances of ``scenes``; returns ``self``."""
        self.affordances_ = fit_affordances(scenes, **self.get_params())
        self.classes_ = list(self.affordances_.classes)
        self.log_joint_trace_ = list(self.affordances_.log_joint_trace)
        return self
