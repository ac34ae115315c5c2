"""What a Gibbs chain works on: the problem (fixed while it runs), the state, the info records.

* :class:`GibbsProblem`: the scene's candidate set C of B_h, the human prior
  (:mod:`ilcrf_pyro.human_priors`), B_psi and alpha_psi, the omega mode, and for
  arrangement the candidate placements (:class:`Placements`).
* :class:`GibbsState`: the latent variables of one scene with fixed shapes (capacity =
  the number of objects N): ``z`` (N,) the human slot of each object, ``h`` (slots,)
  the candidate index of each human slot, ``omega`` (N,) the type slot of each object,
  ``theta`` the affordance parameters of the type slots; plus the sufficient statistics
  the updates need: ``human_counts`` (slots,), ``type_counts`` (S,) and the cached
  log-psi tables (:mod:`ilcrf_pyro.inference.tables`). Labels are slot numbers, not
  canonical; :meth:`GibbsState.to_model_state` relabels for the Pyro model.
* :class:`StepInfo` (what one update reports) and :class:`SweepInfo` (what a sweep
  reports): typed records, the per-step "info" of the kernels.

Omega modes: ``"dp"``, Algorithm 8 over types with auxiliary Theta from B_psi (Eq. 15);
``"types"``, fixed learned types with Dirichlet-categorical weights (labeling testing);
``"fixed"``, omega is the class and is not updated (training, arrangement).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass, field, replace

import torch
from torch import Tensor

from ilcrf_pyro.affordances import (
    DEFAULT_DENSITY,
    AffordanceParams,
    AffordancePrior,
    check_density,
    relative_features,
)
from ilcrf_pyro.checks import check_choice
from ilcrf_pyro.human_priors import DirichletProcess, HumanPrior
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.model import ILCRFState
from ilcrf_pyro.sharing import check_affinity

OMEGA_MODES = ("fixed", "types", "dp")

#: How the blocked (z, y) update offers a movable object a new human
#: (:func:`~ilcrf_pyro.inference.updates.update_zy`): ``"auxiliary"``, m draws from B_h
#: (Neal's Algorithm 8); ``"integrated"``, one option whose weight at each placement y is
#: summed over all of C, sum_h B_h(h) psi(y, h), its human then drawn exactly given y.
NEW_HUMANS = ("auxiliary", "integrated")

#: ``(i, positions (P, 3), yaws (P,), obj_position (N, 3), obj_yaw (N,)) -> (P,)``: the log
#: object-object potential of object i at each of its P candidate placements, the others
#: where they are (the psi_oo factors of Eq. 17 that involve i).
PairLogPotential = Callable[[int, Tensor, Tensor, Tensor, Tensor], Tensor]


@dataclass(frozen=True, eq=False)
class Placements:
    """Candidate placements y of the movable objects (arrangement, Eq. 17).

    Attributes:
        position: ``(N, P, 3)`` candidate box centres per object (padded).
        yaw: ``(N, P)`` candidate yaws.
        valid: ``(N, P)`` bool, which candidates exist; rows of fixed objects may be
            all False.
        movable: ``(N,)`` bool, the objects whose placement is sampled.
        pair_log_potential: optional psi_oo hook, see :data:`PairLogPotential`.
        log_prior: optional ``(N, P)`` psi_o, the log prior of each candidate placement
            (Eq. 17's object term); None: uniform.
    """

    position: Tensor
    yaw: Tensor
    valid: Tensor
    movable: Tensor
    pair_log_potential: PairLogPotential | None = None
    log_prior: Tensor | None = None

    def __post_init__(self) -> None:
        n, p = self.yaw.shape
        if self.log_prior is not None and self.log_prior.shape != (n, p):
            raise ValueError(f"placements: log_prior must be (N, P) = {(n, p)}, got "
                             f"{tuple(self.log_prior.shape)}")
        if self.position.shape != (n, p, 3) or self.valid.shape != (n, p):
            raise ValueError(f"placements: position must be (N, P, 3) and valid (N, P) for "
                             f"yaw {(n, p)}, got {tuple(self.position.shape)} and "
                             f"{tuple(self.valid.shape)}")
        if self.movable.shape != (n,):
            raise ValueError(f"placements: movable must have shape ({n},)")
        empty = self.movable & ~self.valid.any(1)
        if bool(empty.any()):
            raise ValueError(f"placements: movable object {int(empty.nonzero()[0])} has no "
                             "valid candidate placement")


@dataclass(frozen=True, eq=False)
class GibbsProblem:
    """What stays fixed while a chain runs: the scene, the candidates and the settings.

    Attributes:
        candidates: the candidate set C and B_h over it
            (:meth:`~ilcrf_pyro.humans.HumanCandidates.log_base`).
        prior: B_psi.
        humans: the human prior (:mod:`ilcrf_pyro.human_priors`; default the ILCRF's DP
            with alpha_h = 1).
        alpha_psi: DP concentration of the affordance types (> 0).
        num_aux: m, auxiliary humans / types per Algorithm 8 step (>= 1).
        omega_mode: ``"fixed"``, ``"types"`` or ``"dp"`` (module docstring).
        type_concentration: ``(S,)`` Dirichlet weights a_m for ``omega_mode="types"``;
            default ``alpha_psi / S`` each.
        placements: candidate placements for the y and (z, y) updates, or None.
        affordance_density: the form of psi_ho, ``"location"`` (the model) or
            ``"features"`` (an ablation; :mod:`ilcrf_pyro.affordances`).
        new_humans: how the blocked (z, y) update offers a new human (:data:`NEW_HUMANS`).
        log_normaliser: ``(N, C)`` log Z_i(c) subtracted from every log psi of object i at
            candidate c, or None (psi is a density over space, the model). The arrangement
            option ``psi_normaliser = "placements"`` sets it to the log of the sum of
            psi_{omega_i}(y | c) over the placements y that the room offers object i's
            category, so that psi is a distribution over those placements; Theta must
            then stay fixed (``omega_mode = "fixed"``, no Theta update).
        sharing: ``(S, S)`` symmetric affinity A over the types (the classes: it needs
            ``omega_mode = "fixed"``), the pairwise factor exp(sum over pairs of objects
            with one human of A[omega_i, omega_j]) on z (:mod:`ilcrf_pyro.sharing`), or
            None (the plain prior). Only a prior that resamples z can take it.
    """

    candidates: HumanCandidates
    _: KW_ONLY
    prior: AffordancePrior
    humans: HumanPrior = field(default_factory=DirichletProcess)
    alpha_psi: float = 1.0
    num_aux: int = 3
    omega_mode: str = "fixed"
    type_concentration: Tensor | None = None
    placements: Placements | None = None
    affordance_density: str = DEFAULT_DENSITY
    new_humans: str = NEW_HUMANS[0]
    log_normaliser: Tensor | None = None
    sharing: Tensor | None = None
    reference: Tensor = field(init=False, repr=False)
    human_yaw: Tensor = field(init=False, repr=False)
    log_base: Tensor | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        value = self.alpha_psi
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"alpha_psi must be a finite number > 0, got {value!r}")
        if not isinstance(self.humans, HumanPrior):
            raise ValueError(f"humans must be a HumanPrior (ilcrf_pyro.human_priors), got "
                             f"{self.humans!r}")
        if not isinstance(self.num_aux, int) or self.num_aux < 1:
            raise ValueError(f"num_aux must be an integer >= 1, got {self.num_aux!r}")
        check_choice("omega_mode", self.omega_mode, OMEGA_MODES)
        check_density(self.affordance_density)
        check_choice("new_humans", self.new_humans, NEW_HUMANS)
        object.__setattr__(self, "reference", self.candidates.reference_points())
        if self.log_normaliser is not None:
            if self.log_normaliser.ndim != 2 or self.log_normaliser.shape[1] != len(
                    self.candidates):
                raise ValueError(f"log_normaliser must be (N, C) with C = "
                                 f"{len(self.candidates)} candidates, got "
                                 f"{tuple(self.log_normaliser.shape)}")
            if self.omega_mode != "fixed":
                raise ValueError(f"log_normaliser needs omega_mode='fixed' (its rows are "
                                 f"per object under its type), got {self.omega_mode!r}")
        if self.sharing is not None:
            check_affinity(self.sharing)
            if self.omega_mode != "fixed":
                raise ValueError(f"sharing needs omega_mode='fixed' (its rows are the "
                                 f"objects' classes), got {self.omega_mode!r}")
            if not self.humans.resamples_assignments:
                raise ValueError(f"sharing: humans={self.humans.name!r} does not resample "
                                 f"z, so there is no seating for it to weigh")
            object.__setattr__(self, "sharing", self.sharing.to(self.reference))
        object.__setattr__(self, "human_yaw", self.candidates.yaw)
        # ``(C,)`` log B_h where it is not uniform; None: uniform (it cancels in every
        # conditional, and the log joint adds -log C per human slot)
        object.__setattr__(self, "log_base", None if self.candidates.is_uniform
                           else self.candidates.log_base())

    @property
    def num_candidates(self) -> int:
        return len(self.candidates)

    @property
    def device(self) -> torch.device:
        return self.reference.device


@dataclass(frozen=True, eq=False)
class GibbsState:
    """The latent state of one scene plus its sufficient statistics (module docstring).

    Build it with :func:`~ilcrf_pyro.inference.chain.init_state`; every update returns a
    new one.
    """

    problem: GibbsProblem
    obj_position: Tensor  # (N, 3)
    obj_yaw: Tensor  # (N,)
    z: Tensor  # (N,) long, human slot per object
    h: Tensor  # (slots,) long, candidate index per human slot
    omega: Tensor  # (N,) long, type slot per object
    theta: AffordanceParams  # (S, 8)
    human_counts: Tensor  # (slots,) long
    type_counts: Tensor  # (S,) long
    log_psi: Tensor | None  # (N, C); None when type_tables holds the rows
    y: Tensor | None = None  # (N,) long placement index per object, arrangement only
    type_tables: Tensor | None = None  # (S, N, C) log psi under every type ("types" mode)
    theta_log_prior: Tensor | None = None  # sum_m log B_psi(Theta_m), kept with theta
    # (N, P) log sum_h B_h(h) psi(y, h) of the movable objects (new_humans="integrated"),
    # filled by the first (z, y) update and cleared with every change of theta or omega
    new_human_table: Tensor | None = None

    @property
    def num_objects(self) -> int:
        return self.z.shape[0]

    @property
    def num_humans(self) -> int:
        return int((self.human_counts > 0).sum())

    @property
    def num_types(self) -> int:
        return int((self.type_counts > 0).sum())

    def replace(self, **changes) -> GibbsState:
        """A copy with some fields changed (the state is immutable)."""
        return replace(self, **changes)

    def to_model_state(self) -> ILCRFState:
        """The same state as the Pyro model's canonical :class:`~ilcrf_pyro.model.ILCRFState`."""
        if not isinstance(self.problem.humans, DirichletProcess):
            raise ValueError(f"to_model_state: the Pyro model has the DP human prior only, "
                             f"this chain has humans={self.problem.humans.name!r}")
        omega_fixed = self.problem.omega_mode != "dp"
        return ILCRFState(self.z, self.h, self.omega, self.theta).canonical(
            omega_fixed=omega_fixed)


@dataclass(frozen=True)
class StepInfo:
    """What one update reports (a field the update does not report is None).

    Attributes:
        num_humans: occupied humans after the update.
        num_types: occupied affordance types after the update.
        num_changed: (omega) objects whose type changed.
        placement_density: ((z, y)) ``(n_movable, P)`` p(y_i | rest) of each movable
            object at its step, summed over the human options.
    """

    num_humans: int | None = None
    num_types: int | None = None
    num_changed: int | None = None
    placement_density: Tensor | None = None


@dataclass(frozen=True)
class SweepInfo:
    """What a sweep reports: the state's humans and types, its log joint (the Pyro model's,
    without psi_oo: :func:`~ilcrf_pyro.inference.chain.log_joint`), and what its updates
    reported (:class:`StepInfo`)."""

    num_humans: int
    num_types: int
    log_joint: float
    num_changed: int | None = None
    placement_density: Tensor | None = None


def theta_log_prior(problem: GibbsProblem, theta: AffordanceParams) -> Tensor:
    """sum over type slots of log B_psi(Theta_m), a scalar in Theta's dtype."""
    return problem.prior.to(problem.device, theta.dtype).log_prob(theta).sum()


def human_features(state: GibbsState):
    """Relative features ``(N,)`` of each object with respect to its own human h_{z_i}."""
    candidate = state.h[state.z]
    problem = state.problem
    return relative_features(state.obj_position, state.obj_yaw, problem.reference[candidate],
                             problem.human_yaw[candidate])


__all__ = ["OMEGA_MODES", "GibbsProblem", "GibbsState", "PairLogPotential", "Placements",
           "StepInfo", "SweepInfo", "human_features", "theta_log_prior"]
