"""The prior on a scene's humans: how many there are and which objects share one.

The ILCRF puts a Dirichlet process on the humans (Eq. 8-10, Definition 3): a scene has
as many humans as its objects need, and objects are seated at humans by the Chinese
restaurant process. The arrangement baselines of Section 6.2 change only this prior,
so each is a type here, and the kernels, the stock engines, learning and the model
specification ask the prior, never a name:

========================  ========  ======================================================
type                      name      z, the human of each object
========================  ========  ======================================================
:class:`DirichletProcess`  ``dp``    CRP(alpha); up to N humans (the ILCRF)
:class:`FixedHumans`       ``fixed`` K slots, weights ~ Dirichlet(alpha / K) (FLCRF)
:class:`PerObjectHumans`   ``per_object``  z_i = i, never resampled (ILCRF-NSH)
:class:`NoHumans`          ``none``  no humans and no psi_ho (CRF, and the non-chain
                                     baselines)
========================  ========  ======================================================

What a prior owns: its settings (``alpha``, ``num_humans``), the number of human slots
of a scene of N objects (:meth:`HumanPrior.num_slots`), the starting assignment, the
log prior of an assignment (:meth:`HumanPrior.log_prior`: log p(z); the humans' own
term, log B_h of every slot's candidate, belongs to the candidate set,
:meth:`~ilcrf_pyro.humans.HumanCandidates.log_base`), the slots of a truncated
stock-engine model (:meth:`HumanPrior.truncated_slots`), and two facts that decide how
the kernels update z (:mod:`ilcrf_pyro.inference.updates`): whether z is resampled at
all, and whether an object can open a new human (Neal's Algorithm 8, the DP) or moves
between a fixed set of slots (the collapsed Dirichlet-categorical, FLCRF).

Settings are written as in a ``models/`` file (``humans = "fixed"``, ``num_humans = 3``,
``alpha_h = 1.0``): :func:`human_prior` builds a prior from them and
:meth:`HumanPrior.settings` gives them back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from ilcrf_pyro.checks import check_int, check_positive
from ilcrf_pyro.model import log_dirichlet_categorical, log_eppf


@dataclass(frozen=True)
class HumanPrior:
    """Base of the human priors (module docstring); use a subclass.

    Class attributes:
        name: the prior's name in a ``models/`` file (``humans = ...``).
        has_humans: the model has humans (and psi_ho edges).
        resamples_assignments: the chain resamples z.
        opens_slots: an object may take a new human (the DP); otherwise it moves between
            the existing slots only.
        has_concentration: the prior has the setting ``alpha`` (``alpha_h`` in a file).
    """

    name: ClassVar[str]
    has_humans: ClassVar[bool] = True
    resamples_assignments: ClassVar[bool] = True
    opens_slots: ClassVar[bool] = False
    has_concentration: ClassVar[bool] = False

    def num_slots(self, num_objects: int) -> int:
        """Human slots of a scene of ``num_objects`` objects (the state's capacity)."""
        return num_objects

    def truncated_slots(self, num_objects: int, truncation: int) -> int:
        """Human slots of the stock engines' truncated model (:mod:`~ilcrf_pyro.inference.
        stock`) with ``truncation`` K; default: :meth:`num_slots`."""
        return self.num_slots(num_objects)

    def initial_assignment(self, num_objects: int, generator: torch.Generator,
                           device: torch.device) -> Tensor:
        """The starting z ``(N,)``: each object with its own human (draws nothing)."""
        return torch.arange(num_objects, device=device)

    def check_assignment(self, z: Tensor, num_objects: int) -> None:
        """Raise ``ValueError`` if ``z`` ``(N,)`` is not an assignment of this prior."""
        slots = self.num_slots(num_objects)
        if int(z.min()) < 0 or int(z.max()) >= slots:
            raise ValueError(f"init_state: z must lie in [0, {slots})")

    def log_prior(self, counts: Tensor, num_objects: int, dtype: torch.dtype) -> Tensor:
        """log p(z), a scalar in ``dtype`` on the device of ``counts`` (``(slots,)``,
        objects per slot). Every slot also holds a human drawn from B_h; that term is the
        chain's (:func:`~ilcrf_pyro.inference.chain.log_joint`)."""
        raise NotImplementedError

    def settings(self) -> dict:
        """The ``models/`` file keys of this prior: ``{"humans": name, ...}``."""
        return {"humans": self.name}


@dataclass(frozen=True)
class DirichletProcess(HumanPrior):
    """The ILCRF's DP(alpha, B_h) over humans: z ~ CRP(alpha), at most N humans.

    Args:
        alpha: the concentration alpha_h (> 0).
    """

    alpha: float = 1.0
    name: ClassVar[str] = "dp"
    opens_slots: ClassVar[bool] = True
    has_concentration: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_positive("alpha_h", self.alpha)

    def truncated_slots(self, num_objects: int, truncation: int) -> int:
        """Stick breaking truncated at ``truncation``, between 2 and N slots."""
        return max(2, min(truncation, num_objects))

    def new_slot_log_weight(self, num_aux: int) -> float:
        """log(alpha / m): the Algorithm 8 weight of each of m auxiliary humans."""
        return math.log(self.alpha / num_aux)

    def log_prior(self, counts: Tensor, num_objects: int, dtype: torch.dtype) -> Tensor:
        """The EPPF of z."""
        alpha = torch.as_tensor(self.alpha, dtype=dtype, device=counts.device)
        return log_eppf(counts, alpha)

    def settings(self) -> dict:
        return {"humans": self.name, "alpha_h": self.alpha}


@dataclass(frozen=True)
class FixedHumans(HumanPrior):
    """FLCRF: K humans per scene; z ~ Categorical(pi), pi ~ Dirichlet(alpha / K) integrated
    out; every slot's human is drawn, occupied or not.

    Args:
        num_humans: K (>= 1).
        alpha: the Dirichlet's total concentration (> 0).
    """

    num_humans: int
    alpha: float = 1.0
    name: ClassVar[str] = "fixed"
    has_concentration: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_int("num_humans", self.num_humans, 1)
        check_positive("alpha_h", self.alpha)

    @property
    def slot_concentration(self) -> float:
        """alpha / K, the Dirichlet weight of each slot."""
        return self.alpha / self.num_humans

    def num_slots(self, num_objects: int) -> int:
        return self.num_humans

    def initial_assignment(self, num_objects: int, generator: torch.Generator,
                           device: torch.device) -> Tensor:
        """Uniform random slots (one draw from ``generator``)."""
        return torch.randint(self.num_humans, (num_objects,), generator=generator,
                             device=device)

    def log_prior(self, counts: Tensor, num_objects: int, dtype: torch.dtype) -> Tensor:
        """The Dirichlet-categorical of z."""
        alpha = torch.as_tensor(self.alpha, dtype=dtype, device=counts.device)
        k = self.num_humans
        return log_dirichlet_categorical(counts, alpha.expand(k) / k)

    def settings(self) -> dict:
        return {"humans": self.name, "num_humans": self.num_humans, "alpha_h": self.alpha}


@dataclass(frozen=True)
class PerObjectHumans(HumanPrior):
    """ILCRF-NSH: every object has its own human, z_i = i."""

    name: ClassVar[str] = "per_object"
    resamples_assignments: ClassVar[bool] = False

    def check_assignment(self, z: Tensor, num_objects: int) -> None:
        if not torch.equal(z, torch.arange(num_objects, device=z.device)):
            raise ValueError("init_state: human_prior='per_object' needs z = 0..N-1 (each "
                             "object its own human)")

    def log_prior(self, counts: Tensor, num_objects: int, dtype: torch.dtype) -> Tensor:
        """0: z is fixed."""
        return torch.zeros((), dtype=dtype, device=counts.device)


@dataclass(frozen=True)
class NoHumans(HumanPrior):
    """No humans: the model has no psi_ho edges (CRF, Chance, Obj)."""

    name: ClassVar[str] = "none"
    has_humans: ClassVar[bool] = False
    resamples_assignments: ClassVar[bool] = False

    def truncated_slots(self, num_objects: int, truncation: int) -> int:
        return 0

    def log_prior(self, counts: Tensor, num_objects: int, dtype: torch.dtype) -> Tensor:
        return torch.zeros((), dtype=dtype, device=counts.device)


#: name -> prior type, the ``humans`` values of a ``models/`` file.
HUMAN_PRIORS: dict[str, type[HumanPrior]] = {
    prior.name: prior for prior in (DirichletProcess, FixedHumans, PerObjectHumans, NoHumans)}


def human_prior(humans: str = DirichletProcess.name, *, num_humans: int | None = None,
                alpha_h: float | None = None) -> HumanPrior:
    """The prior named ``humans`` with its settings (``None``: the prior's default).

    Raises:
        ValueError: an unknown name (listing the known ones), a setting the prior does not
            have (``num_humans`` is FLCRF's K; ``alpha_h`` belongs to ``dp`` and ``fixed``),
            or a bad value.
    """
    if humans not in HUMAN_PRIORS:
        raise ValueError(f"humans must be one of {tuple(HUMAN_PRIORS)}, got {humans!r}")
    kind = HUMAN_PRIORS[humans]
    if (kind is FixedHumans) != (num_humans is not None):
        raise ValueError(f"num_humans is required with humans = 'fixed' and only then (got "
                         f"humans={humans!r}, num_humans={num_humans!r})")
    settings = {} if num_humans is None else {"num_humans": num_humans}
    if alpha_h is not None:
        if not kind.has_concentration:
            raise ValueError(f"alpha_h is a setting of humans = 'dp' or 'fixed', not of "
                             f"humans = {humans!r}")
        settings["alpha"] = alpha_h
    return kind(**settings)


__all__ = ["HUMAN_PRIORS", "DirichletProcess", "FixedHumans", "HumanPrior", "NoHumans",
           "PerObjectHumans", "human_prior"]
