"""The ILCRF generative story (Definition 3, Eq. 7-12) written once, as a Pyro model.

:func:`ilcrf_model` is the one specification of the model; every Gibbs kernel's
conditional (Eq. 13-17) is a difference of its log joint, and stock Pyro
machinery (``poutine.trace``, ``poutine.condition``, prior sampling) runs it as is.
:func:`log_joint` evaluates it through Pyro; :func:`log_joint_direct` is the same
number from plain, vectorised torch, the form the kernels' tests compare against.

Generative story (one scene, N objects with box centres x_i and yaws)
---------------------------------------------------------------------
Sites in order, with the paper's counterpart:

* ``z`` ``(N,)``: :class:`CRPPartition` (alpha_h, N), the humans' DP(alpha_h, B_h)
  with the weights pi_h integrated out (Eq. 8-10, step 1 of Definition 3).
* ``h`` ``(N,)``, plate ``humans`` of N slots: Categorical over the C candidates with
  logits log B_h (Eq. 10; equal unless the set has a ``sitting_share``,
  :meth:`~ilcrf_pyro.humans.HumanCandidates.log_base`); ``h[k]`` is the candidate
  index of human k.
* ``omega`` ``(N,)``: :class:`CRPPartition` (alpha_psi, N), the affordance types'
  DP(alpha_psi, B_psi) (Eq. 8-11, step 2); or fixed by ``omega=`` (training).
* ``theta`` ``(M, 8)``, plate ``types`` of M slots (default M = N):
  :class:`AffordanceBase`, B_psi (Eq. 11), unconstrained Theta as in
  :mod:`ilcrf_pyro.affordances`.
* ``psi_ho``, plate ``objects``: factor ``log psi_{omega_i}(x_i, h_{z_i})``
  (Eq. 2-7), the human-object edges.
* ``psi_oo``: factor ``object_potentials(x, yaw)``, optional (Eq. 1, 7, 17).
* ``sharing``: factor sum over the pairs of objects with one human of
  A[omega_i, omega_j], optional, with a fixed omega (class-aware sharing of humans, an
  extension of the paper: :mod:`ilcrf_pyro.sharing`).

Chinese restaurant process instead of stick breaking
----------------------------------------------------
The paper writes the DPs as stick breaking (Eq. 8). Integrating the weights pi out
gives the Chinese restaurant process, whose law of the assignments z is the
exchangeable partition probability function (EPPF)::

    p(z) = alpha^K Gamma(alpha) / Gamma(alpha + N) prod_{k<K} Gamma(n_k)

(K occupied tables of sizes n_k). It is exact, with no truncation, so the log
joint of a full state is a number, not a bound; and it is what Neal's (2000)
Algorithm 8, and hence Eq. 13 and 15, are derived from: changing one z_i from
table a to table b changes the log joint by ``log n_{-i,b} - log n_{-i,a}`` plus
the psi terms, and moving it to a new table by ``log alpha - log n_{-i,a}``. All of
z is one site: the EPPF scores a *partition*, so the labels are canonical (tables
numbered 0, 1, ... in order of first occurrence, :func:`canonicalize`) and every
partition has exactly one labelling; the EPPF then sums to 1 over labellings. A
non-canonical labelling is outside :class:`CRPPartition`'s support (``ValueError``
under Pyro's validation, log probability ``-inf`` without it).

Capacity N, unused slots kept
-----------------------------
N objects occupy at most N tables, so the plates ``humans`` (h) and ``types``
(Theta) have fixed capacity N (``types``: ``num_types`` >= N slots), and the labels
of z and omega lie in ``[0, N)``. The unoccupied slots are *not* masked: they are
still drawn from B_h and B_psi. This is the augmentation of Neal's Algorithm 8:
an unoccupied slot holds an auxiliary human (type) drawn from the base
distribution, and seating object i at the first unoccupied slot is "a new table"
whose weight in the log joint is ``alpha * psi(x_i, auxiliary)``, exactly the
Algorithm 8 weight ``(alpha / m) * psi`` with m = 1 (a kernel with m auxiliaries
puts each in turn in that slot and subtracts ``log m``). Under B_h every slot, occupied
or not, contributes the same ``log(1/C)``, so the humans' prior is the constant
``-N log C``; the unoccupied Theta slots contribute their ``log B_psi``, which does
not involve z, omega or the occupied Theta, so no conditional changes. (Masking
them out would give the marginal p(z, h_{1:K}, Theta_{1:K}, y) instead, where a
new table's weight is ``alpha * B_h(h) * psi``: also correct, but it would not be
the Algorithm 8 weight the kernels use.) The log joint of a state is the sum over
all slots, so permuting slots together with the labels (:meth:`ILCRFState.canonical`)
leaves it unchanged.

Training fixes the types (Table 1: omega = class): ``omega=`` given makes omega a
constant of the model, any labels in ``[0, M)``, with no ``omega`` site and no
EPPF term. A given ``theta`` (testing: learned Theta) is observed at its site, so
the site structure, and the log joint, are the same in every phase.

Object-object potentials
------------------------
``object_potentials(obj_position, obj_yaw)`` is the hook for the part of Eq. 1 / 7
that does not involve the humans: the object-object potentials psi_oo over the
edges E_Y (and, if wanted, the unary psi_o of Eq. 17). It returns log potentials,
either a scalar (the sum over edges) or an ``(N, N)`` tensor whose strict upper
triangle holds ``log psi_oo`` of the pair (i, j), i < j (the rest is ignored, so a
symmetric matrix counts each edge once). The value enters as the factor site
``psi_oo``; it is constant in z, h, omega and Theta, so only the y-update (Eq. 17,
arrangement) sees it. Class labels and learned pair Gaussians are bound into the
callable by the caller (e.g. ``functools.partial``). Default: none.

All tensors are created on the device and in the floating dtype of
``obj_position``; samples use Pyro's (torch's global) RNG, so
``pyro.set_rng_seed`` reproduces them.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import pyro
import pyro.distributions as dist
import torch
from pyro import poutine
from pyro.distributions import constraints
from torch import Tensor

from ilcrf_pyro.affordances import (
    DEFAULT_DENSITY,
    AffordanceParams,
    AffordancePrior,
    affordance_log_density,
    log_psi_table,
    relative_features,
)
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.sharing import check_affinity, sharing_log_factor

#: Signature of the object-object potential hook: ``(obj_position (N, 3), obj_yaw (N,))``
#: -> a scalar or ``(N, N)`` log potential (module docstring).
ObjectPotentials = Callable[[Tensor, Tensor], Tensor]


# --------------------------------------------------------------------------- partitions


def canonicalize(labels: Tensor, num_slots: int | None = None) -> tuple[Tensor, Tensor]:
    """Relabel an assignment so that labels appear in first-occurrence order 0, 1, ...

    Args:
        labels: ``(N,)`` long, values in ``[0, num_slots)``.
        num_slots: number of slots S (default N).

    Returns:
        ``(canonical, order)``: ``canonical`` ``(N,)`` the relabelled assignment (the
        same partition), and ``order`` ``(S,)`` a permutation of the slots with
        ``canonical == inverse(order)[labels]``: new slot j is old slot ``order[j]``,
        so per-slot values follow with ``values[order]``. Occupied slots come first
        (by first occurrence), then the unoccupied ones in their old order.
    """
    num_items = labels.shape[0]
    num_slots = num_items if num_slots is None else num_slots
    positions = torch.arange(num_items, device=labels.device)
    first = torch.full((num_slots,), num_items, dtype=torch.long, device=labels.device)
    first.scatter_reduce_(0, labels, positions, reduce="amin")
    order = torch.argsort(first, stable=True)
    inverse = torch.empty_like(order)
    inverse[order] = torch.arange(num_slots, device=labels.device)
    return inverse[labels], order


def is_canonical(labels: Tensor) -> Tensor:
    """``(...)`` bool: each row of ``labels`` ``(..., N)`` is a canonical labelling.

    Canonical: non-negative, the first label 0, and each label at most one more
    than the largest before it (a restricted growth string).
    """
    previous_max = labels.cummax(-1).values[..., :-1]
    start = labels.new_full((*labels.shape[:-1], 1), -1)
    bound = torch.cat([start, previous_max], dim=-1) + 1
    return ((labels >= 0) & (labels <= bound)).all(-1)


def log_eppf(counts: Tensor, alpha: Tensor) -> Tensor:
    """Log EPPF of the CRP from table sizes: ``K log alpha + lgamma(alpha) - lgamma(alpha + N)
    + sum_k lgamma(n_k)``.

    Args:
        counts: ``(..., S)`` table sizes n_k (zeros for unoccupied slots), any dtype.
        alpha: concentration, broadcasting against ``counts.shape[:-1]``.

    Returns:
        ``(...)`` log probability of the partition with these table sizes.
    """
    counts = counts.to(alpha.dtype)
    occupied = counts > 0
    num_items = counts.sum(-1)
    tables = torch.where(occupied, counts.lgamma(), 0.0).sum(-1)
    return (occupied.sum(-1) * alpha.log() + alpha.lgamma() - (alpha + num_items).lgamma()
            + tables)


class _CanonicalPartition(constraints.Constraint):
    """Canonical labellings of a partition of ``num_items`` items (event dim 1)."""

    is_discrete = True
    event_dim = 1

    def __init__(self, num_items: int):
        self.num_items = num_items
        super().__init__()

    def check(self, value: Tensor) -> Tensor:
        return (value.shape[-1] == self.num_items) & is_canonical(value)


class CRPPartition(dist.TorchDistribution):
    """The Chinese restaurant process CRP(alpha) over partitions of N items.

    A draw is a canonical labelling ``(N,)`` long (:func:`canonicalize`; labels in
    ``[0, N)``); :meth:`log_prob` is the EPPF (:func:`log_eppf`) and sums to 1 over
    all canonical labellings. A non-canonical value is outside the support:
    ``ValueError`` with ``validate_args`` (Pyro's default), ``-inf`` without.
    :meth:`sample` seats the items one by one (item i at table k with probability
    ``n_k / (i + alpha)``, at a new table with ``alpha / (i + alpha)``), vectorised
    over the sample and batch shape, with torch's global RNG.

    Args:
        alpha: concentration > 0, a number or a tensor (its shape is the batch shape).
        num_items: N >= 1.
    """

    arg_constraints: ClassVar[dict] = {"alpha": constraints.positive}
    has_enumerate_support = False

    def __init__(self, alpha, num_items: int, validate_args: bool | None = None):
        if not isinstance(num_items, numbers.Integral) or num_items < 1:
            raise ValueError(f"CRPPartition: num_items must be an integer >= 1, got {num_items}")
        self.alpha = alpha if isinstance(alpha, Tensor) else torch.tensor(float(alpha))
        self.num_items = int(num_items)
        super().__init__(self.alpha.shape, torch.Size([self.num_items]),
                         validate_args=validate_args)

    @constraints.dependent_property(is_discrete=True, event_dim=1)
    def support(self) -> constraints.Constraint:
        return _CanonicalPartition(self.num_items)

    def expand(self, batch_shape, _instance=None) -> CRPPartition:
        return CRPPartition(self.alpha.expand(batch_shape), self.num_items,
                            validate_args=self._validate_args)

    def log_prob(self, value: Tensor) -> Tensor:
        if self._validate_args:
            self._validate_sample(value)
        counts = torch.nn.functional.one_hot(value.clamp(0, self.num_items - 1),
                                             self.num_items).sum(-2)
        log_p = log_eppf(counts, self.alpha)
        return torch.where(is_canonical(value), log_p, -math.inf)

    def sample(self, sample_shape=()) -> Tensor:
        shape = self._extended_shape(sample_shape)
        alpha = self.alpha.detach().expand(shape[:-1]).reshape(-1)
        num_rows = alpha.numel()
        rows = torch.arange(num_rows, device=alpha.device)
        labels = torch.zeros(num_rows, self.num_items, dtype=torch.long, device=alpha.device)
        counts = alpha.new_zeros(num_rows, self.num_items)
        num_tables = torch.zeros(num_rows, dtype=torch.long, device=alpha.device)
        # Item i sees at most i occupied tables, so column num_tables (< N) is free.
        for i in range(self.num_items):
            weights = counts.clone()
            weights[rows, num_tables] = alpha
            choice = torch.multinomial(weights, 1).squeeze(-1)
            labels[:, i] = choice
            counts[rows, choice] += 1.0
            num_tables += (choice == num_tables).long()
        return labels.reshape(shape)


def log_dirichlet_categorical(counts: Tensor, concentration: Tensor) -> Tensor:
    """Log probability of exchangeable labels over M fixed types with Dirichlet(a) weights
    integrated out: ``lgamma(A) - lgamma(A + N) + sum_m [lgamma(a_m + n_m) - lgamma(a_m)]``.

    Args:
        counts: ``(..., M)`` items per type, any dtype.
        concentration: ``(M,)`` the Dirichlet weights a_m > 0 (A = sum a_m).
    """
    counts = counts.to(concentration.dtype)
    total = concentration.sum(-1)
    return (total.lgamma() - (total + counts.sum(-1)).lgamma()
            + ((concentration + counts).lgamma() - concentration.lgamma()).sum(-1))


class DirichletCategorical(dist.TorchDistribution):
    """Labels ``(N,)`` of N items over M fixed types, with Dirichlet(a) type weights integrated
    out (a Polya urn): the prior of omega when the affordance types are the learned ones
    (testing, Table 1). It is the finite-M counterpart of :class:`CRPPartition` (a_m =
    alpha / M tends to the CRP as M grows); labels name the types, so no canonical form.

    Args:
        concentration: ``(M,)`` positive weights a_m.
        num_items: N >= 1.
    """

    arg_constraints: ClassVar[dict] = {"concentration": constraints.independent(
        constraints.positive, 1)}
    has_enumerate_support = False

    def __init__(self, concentration: Tensor, num_items: int,
                 validate_args: bool | None = None):
        if concentration.dim() != 1 or concentration.numel() < 1:
            raise ValueError("DirichletCategorical: concentration must have shape (M,), M >= 1")
        if not isinstance(num_items, numbers.Integral) or num_items < 1:
            raise ValueError(f"DirichletCategorical: num_items must be an integer >= 1, got "
                             f"{num_items}")
        self.concentration = concentration
        self.num_items = int(num_items)
        super().__init__(torch.Size(), torch.Size([self.num_items]), validate_args=validate_args)

    @constraints.dependent_property(is_discrete=True, event_dim=1)
    def support(self) -> constraints.Constraint:
        return constraints.independent(
            constraints.integer_interval(0, self.concentration.numel() - 1), 1)

    def log_prob(self, value: Tensor) -> Tensor:
        if self._validate_args:
            self._validate_sample(value)
        counts = torch.nn.functional.one_hot(value, self.concentration.numel()).sum(-2)
        return log_dirichlet_categorical(counts, self.concentration)

    def sample(self, sample_shape=()) -> Tensor:
        shape = self._extended_shape(sample_shape)
        rows = math.prod(shape[:-1])
        counts = self.concentration.new_zeros(rows, self.concentration.numel())
        labels = torch.zeros(rows, self.num_items, dtype=torch.long,
                             device=self.concentration.device)
        for i in range(self.num_items):
            choice = torch.multinomial(counts + self.concentration, 1).squeeze(-1)
            labels[:, i] = choice
            counts[torch.arange(rows), choice] += 1.0
        return labels.reshape(shape)


class AffordanceBase(dist.TorchDistribution):
    """B_psi of one affordance type as a Pyro distribution over ``(8,)`` unconstrained Theta.

    ``log_prob`` and ``sample`` are :class:`~ilcrf_pyro.affordances.AffordancePrior`'s
    own (Normal on the real columns, von Mises on the angle means), so the model's
    ``theta`` site scores exactly ``prior.log_prob``. Batch shape ``()``; plates expand it.
    """

    arg_constraints: ClassVar[dict] = {}
    support = constraints.independent(constraints.real, 1)

    def __init__(self, prior: AffordancePrior, validate_args: bool | None = None):
        self.prior = prior
        super().__init__(torch.Size(), torch.Size([8]), validate_args=validate_args)

    def log_prob(self, value: Tensor) -> Tensor:
        if self._validate_args:
            self._validate_sample(value)
        rows = AffordanceParams(value.reshape(-1, 8))
        return self.prior.log_prob(rows).reshape(value.shape[:-1])

    def sample(self, sample_shape=()) -> Tensor:
        shape = self._extended_shape(sample_shape)
        num = math.prod(shape[:-1])
        return self.prior.sample(num).unconstrained.reshape(shape)


# --------------------------------------------------------------------------- state


@dataclass(frozen=True, eq=False)
class ILCRFState:
    """A full latent state of one scene (N objects).

    Attributes:
        z: ``(N,)`` long, the human (table) of each object, in ``[0, N)``.
        h: ``(N,)`` long, the candidate index (into C) of each human slot.
        omega: ``(N,)`` long, the affordance type of each object, in ``[0, M)``.
        theta: Theta of the M type slots.

    Construction checks shapes, dtypes, devices and the label ranges (``ValueError``
    naming the field); the candidate range of ``h`` and canonical labels are checked
    where a model needs them (:meth:`check`), so that a kernel can build an
    intermediate state and then call :meth:`canonical`.
    """

    z: Tensor
    h: Tensor
    omega: Tensor
    theta: AffordanceParams

    def __post_init__(self) -> None:
        if not isinstance(self.theta, AffordanceParams):
            raise ValueError(f"state.theta must be AffordanceParams, got "
                             f"{type(self.theta).__name__}")
        num_items = None
        for name in ("z", "h", "omega"):
            value = getattr(self, name)
            if not isinstance(value, Tensor) or value.dtype != torch.long or value.dim() != 1:
                raise ValueError(f"state.{name} must be a 1-d torch.long tensor, got "
                                 f"{getattr(value, 'dtype', type(value).__name__)} of shape "
                                 f"{tuple(getattr(value, 'shape', ()))}")
            num_items = value.shape[0] if num_items is None else num_items
            if value.shape[0] != num_items or num_items < 1:
                raise ValueError(f"state.{name} must have shape ({num_items},) with N >= 1, "
                                 f"got {tuple(value.shape)}")
            if value.device != self.theta.device:
                raise ValueError(f"state.{name} is on {value.device}, state.theta on "
                                 f"{self.theta.device}")
        _check_range(self.z, num_items, "state.z")
        _check_range(self.h, None, "state.h")
        _check_range(self.omega, self.theta.num_types, "state.omega")

    @property
    def num_objects(self) -> int:
        return self.z.shape[0]

    def check(self, num_objects: int, num_candidates: int, *, omega_fixed: bool = False) -> None:
        """Raise ``ValueError`` unless the state has ``num_objects`` objects, z (and omega,
        unless fixed) are canonical and ``h`` indexes the ``num_candidates`` candidates."""
        if self.num_objects != num_objects:
            raise ValueError(f"state has {self.num_objects} objects, the scene {num_objects}")
        _check_range(self.h, num_candidates, "state.h")
        if not bool(is_canonical(self.z)):
            raise ValueError(f"state.z must be a canonical labelling (see canonicalize), "
                             f"got {self.z.tolist()}")
        if not omega_fixed:
            if self.theta.num_types < self.num_objects:
                raise ValueError(f"state.theta needs at least N = {self.num_objects} type "
                                 f"slots when omega is sampled, got {self.theta.num_types}")
            if not bool(is_canonical(self.omega)):
                raise ValueError(f"state.omega must be a canonical labelling (see "
                                 f"canonicalize), got {self.omega.tolist()}")

    def canonical(self, *, omega_fixed: bool = False) -> ILCRFState:
        """The same state with z (and omega, unless fixed) relabelled canonically; h and
        Theta are permuted with their labels, so the log joint is unchanged."""
        z, human_order = canonicalize(self.z)
        omega, theta = self.omega, self.theta
        if not omega_fixed:
            omega, type_order = canonicalize(self.omega, self.theta.num_types)
            theta = self.theta[type_order]
        return ILCRFState(z, self.h[human_order], omega, theta)


def _check_range(labels: Tensor, upper: int | None, name: str) -> None:
    """``ValueError`` naming ``name`` unless ``0 <= labels < upper`` (no upper bound if None)."""
    low, high = int(labels.min()), int(labels.max())
    if low < 0 or (upper is not None and high >= upper):
        interval = f"[0, {upper})" if upper is not None else "[0, inf)"
        raise ValueError(f"{name} must lie in {interval}, got values in [{low}, {high}]")


# --------------------------------------------------------------------------- model


def ilcrf_model(obj_position: Tensor, obj_yaw: Tensor, candidates: HumanCandidates, *,
                alpha_h, alpha_psi, prior: AffordancePrior,
                theta: AffordanceParams | None = None, omega: Tensor | None = None,
                num_types: int | None = None,
                object_potentials: ObjectPotentials | None = None,
                type_concentration: Tensor | None = None,
                affordance_density: str = DEFAULT_DENSITY,
                sharing: Tensor | None = None) -> ILCRFState:
    """The ILCRF of one scene (Definition 3; module docstring for the sites and choices).

    Args:
        obj_position: ``(N, 3)`` object box centres (world, m), finite, floating.
        obj_yaw: ``(N,)`` object yaws (rad), finite.
        candidates: the feasible human configurations C and B_h over them (uniform
            unless the set has a ``sitting_share``).
        alpha_h: concentration of the humans' DP, > 0.
        alpha_psi: concentration of the affordance types' DP, > 0.
        prior: B_psi.
        theta: Theta of the M type slots, observed at the ``theta`` site (learned
            affordances at test time), with its factor weights if it has them
            (:meth:`~ilcrf_pyro.affordances.AffordanceParams.with_weights`); default
            sampled from B_psi.
        omega: ``(N,)`` long, fixed types (training: the class index of each object),
            any labels in ``[0, M)``; default sampled from CRP(alpha_psi).
        num_types: M, the number of type slots: default ``theta.num_types`` if theta is
            given, else N; at least N when omega is sampled.
        object_potentials: the psi_oo hook (module docstring), or None.
        type_concentration: ``(M,)`` Dirichlet weights: omega ~ DirichletCategorical over
            M fixed types (the learned ones, testing) instead of CRP(alpha_psi); M is
            then its length.
        affordance_density: the form of psi_ho: ``"location"``, a density over the
            object's relative location (the model), or ``"features"`` (an ablation);
            :mod:`ilcrf_pyro.affordances`.
        sharing: ``(M, M)`` symmetric affinity A of class-aware sharing
            (:mod:`ilcrf_pyro.sharing`): the factor ``sharing``, sum over the pairs of
            objects with one human of A[omega_i, omega_j]; needs a fixed ``omega`` (the
            classes). Default None: no such factor.

    Returns:
        The :class:`ILCRFState` of the run (prior draw, or the conditioned values).
    """
    if type_concentration is not None:
        num_types = _check_type_concentration(type_concentration, num_types, theta)
    inputs = _check_inputs(obj_position, obj_yaw, candidates, alpha_h, alpha_psi, prior, theta,
                           omega, num_types, object_potentials,
                           finite_types=type_concentration is not None)
    num_objects = obj_position.shape[0]
    reference, human_yaw = _candidate_geometry(candidates, obj_position.dtype)
    if sharing is not None:
        if omega is None:
            raise ValueError("sharing needs a fixed omega (the classes of the objects)")
        check_affinity(sharing, inputs.num_types)

    z = pyro.sample("z", CRPPartition(inputs.alpha_h, num_objects))
    if z.dim() != 1:
        raise ValueError(f"ilcrf_model draws one scene at a time, its sites are not batched "
                         f"(got z of shape {tuple(z.shape)}, not ({num_objects},)): "
                         f"Predictive(..., parallel=True) and vectorised ELBO particles are "
                         f"not supported; use Predictive's default parallel=False")
    with pyro.plate("humans", num_objects):
        h = pyro.sample("h", dist.Categorical(logits=candidates.log_base().to(reference)))
    if omega is None:
        omega = pyro.sample("omega", CRPPartition(inputs.alpha_psi, num_objects)
                            if type_concentration is None else
                            DirichletCategorical(type_concentration, num_objects))
    with pyro.plate("types", inputs.num_types):
        base = AffordanceBase(prior.to(obj_position.device, obj_position.dtype))
        observed = None if theta is None else theta.unconstrained
        params = AffordanceParams(pyro.sample("theta", base, obs=observed),
                                  *((None, None) if theta is None
                                    else (theta.weight, theta.background)))

    if sharing is not None:
        pyro.factor("sharing", sharing_log_factor(z, omega, sharing.to(reference)))
    human = h[z]
    features = relative_features(obj_position, obj_yaw, reference[human], human_yaw[human])
    with pyro.plate("objects", num_objects):
        pyro.factor("psi_ho", affordance_log_density(features, params, types=omega,
                                                     density=affordance_density))
    if object_potentials is not None:
        pyro.factor("psi_oo", object_log_potential(object_potentials, obj_position, obj_yaw))
    return ILCRFState(z, h, omega, params)


def log_joint(state: ILCRFState, obj_position: Tensor, obj_yaw: Tensor,
              candidates: HumanCandidates, *, alpha_h, alpha_psi, prior: AffordancePrior,
              omega_fixed: bool = False,
              object_potentials: ObjectPotentials | None = None,
              type_concentration: Tensor | None = None,
              affordance_density: str = DEFAULT_DENSITY,
              sharing: Tensor | None = None) -> Tensor:
    """Log joint of a full state, by tracing :func:`ilcrf_model` conditioned on it.

    Args:
        state: canonical z (and omega unless ``omega_fixed`` or ``type_concentration``,
            where omega names fixed types); its Theta sets M.
        omega_fixed: omega is the fixed training assignment (no prior term for it).
        The rest: as in :func:`ilcrf_model`.

    Returns:
        Scalar: ``log p(z, h, omega, Theta, y)`` (with ``omega_fixed``: conditional on omega).
    """
    omega = state.omega if omega_fixed else None
    # The model checks these too, but the state's check needs a valid scene first.
    _check_inputs(obj_position, obj_yaw, candidates, alpha_h, alpha_psi, prior, state.theta,
                  omega, state.theta.num_types, object_potentials,
                  finite_types=type_concentration is not None)
    state.check(obj_position.shape[0], len(candidates),
                omega_fixed=omega_fixed or type_concentration is not None)
    data = {"z": state.z, "h": state.h}
    if not omega_fixed:
        data["omega"] = state.omega
    trace = poutine.trace(poutine.condition(ilcrf_model, data=data)).get_trace(
        obj_position, obj_yaw, candidates, alpha_h=alpha_h, alpha_psi=alpha_psi, prior=prior,
        theta=state.theta, omega=omega, num_types=state.theta.num_types,
        object_potentials=object_potentials, type_concentration=type_concentration,
        affordance_density=affordance_density, sharing=sharing)
    return trace.log_prob_sum()


def log_joint_direct(state: ILCRFState, obj_position: Tensor, obj_yaw: Tensor,
                     candidates: HumanCandidates, *, alpha_h, alpha_psi, prior: AffordancePrior,
                     omega_fixed: bool = False,
                     object_potentials: ObjectPotentials | None = None,
                     type_concentration: Tensor | None = None,
                     affordance_density: str = DEFAULT_DENSITY,
                     sharing: Tensor | None = None) -> Tensor:
    """:func:`log_joint` in plain torch: EPPF(z) + EPPF(omega) + sum_k log B_h(h_k) + sum log B_psi
    + sum_i log psi_{omega_i}(x_i, h_{z_i}) + psi_oo (+ the sharing factor).

    The psi terms come from :func:`~ilcrf_pyro.affordances.log_psi_table` (the
    kernels' table) of the objects against the N human slots, ``(N, N)``; arguments
    and result as :func:`log_joint`.
    """
    inputs = _check_inputs(obj_position, obj_yaw, candidates, alpha_h, alpha_psi, prior,
                           state.theta, state.omega if omega_fixed else None,
                           state.theta.num_types, object_potentials,
                           finite_types=type_concentration is not None)
    num_objects = obj_position.shape[0]
    state.check(num_objects, len(candidates),
                omega_fixed=omega_fixed or type_concentration is not None)
    reference, human_yaw = _candidate_geometry(candidates, obj_position.dtype)

    total = log_eppf(torch.bincount(state.z, minlength=num_objects), inputs.alpha_h)
    if sharing is not None:
        if not omega_fixed:
            raise ValueError("sharing needs a fixed omega (omega_fixed=True: the classes)")
        check_affinity(sharing, inputs.num_types)
        total = total + sharing_log_factor(state.z, state.omega, sharing.to(reference))
    total = total + candidates.log_base().to(reference)[state.h].sum()
    if type_concentration is not None and not omega_fixed:
        total = total + log_dirichlet_categorical(
            torch.bincount(state.omega, minlength=state.theta.num_types), type_concentration)
    elif not omega_fixed:
        total = total + log_eppf(torch.bincount(state.omega, minlength=num_objects),
                                 inputs.alpha_psi)
    total = total + prior.log_prob(state.theta).sum()
    slots = log_psi_table(obj_position, obj_yaw, reference[state.h], human_yaw[state.h],
                          state.theta, types=state.omega, density=affordance_density)
    total = total + slots.gather(1, state.z[:, None]).sum()
    if object_potentials is not None:
        total = total + object_log_potential(object_potentials, obj_position, obj_yaw)
    return total


# --------------------------------------------------------------------------- helpers


@dataclass(frozen=True, eq=False)
class _Inputs:
    alpha_h: Tensor
    alpha_psi: Tensor
    num_types: int


def _check_inputs(obj_position, obj_yaw, candidates, alpha_h, alpha_psi, prior, theta, omega,
                  num_types, object_potentials, finite_types: bool = False) -> _Inputs:
    """Validate the model's arguments; ``ValueError`` names the bad one.

    ``finite_types``: omega ranges over M fixed types (any M), not a CRP over N slots.
    """
    if not isinstance(obj_position, Tensor) or not obj_position.is_floating_point():
        raise ValueError("obj_position must be a floating torch.Tensor")
    if obj_position.dim() != 2 or obj_position.shape[1] != 3 or obj_position.shape[0] < 1:
        raise ValueError(f"obj_position must have shape (N, 3) with N >= 1, got "
                         f"{tuple(obj_position.shape)}")
    num_objects, device, dtype = obj_position.shape[0], obj_position.device, obj_position.dtype
    if not bool(torch.isfinite(obj_position).all()):
        bad = int((~torch.isfinite(obj_position)).any(-1).nonzero()[0, 0])
        raise ValueError(f"obj_position of object {bad} is not finite: "
                         f"{obj_position[bad].tolist()}")
    if not isinstance(obj_yaw, Tensor) or not obj_yaw.is_floating_point():
        raise ValueError("obj_yaw must be a floating torch.Tensor")
    if tuple(obj_yaw.shape) != (num_objects,) or obj_yaw.device != device:
        raise ValueError(f"obj_yaw must have shape ({num_objects},) on {device} to match "
                         f"obj_position, got {tuple(obj_yaw.shape)} on {obj_yaw.device}")
    if not bool(torch.isfinite(obj_yaw).all()):
        bad = int((~torch.isfinite(obj_yaw)).nonzero()[0, 0])
        raise ValueError(f"obj_yaw of object {bad} is not finite: {float(obj_yaw[bad])}")
    if not isinstance(candidates, HumanCandidates):
        raise ValueError(f"candidates must be HumanCandidates, got {type(candidates).__name__}")
    if candidates.device != device:
        raise ValueError(f"candidates are on {candidates.device}, obj_position on {device}")
    alphas = {name: _concentration(value, name, device, dtype)
              for name, value in (("alpha_h", alpha_h), ("alpha_psi", alpha_psi))}
    if not isinstance(prior, AffordancePrior):
        raise ValueError(f"prior must be AffordancePrior, got {type(prior).__name__}")
    if theta is not None:
        if not isinstance(theta, AffordanceParams):
            raise ValueError(f"theta must be AffordanceParams, got {type(theta).__name__}")
        if theta.device != device:
            raise ValueError(f"theta is on {theta.device}, obj_position on {device}")
        if not bool(torch.isfinite(theta.unconstrained).all()):
            raise ValueError("theta has non-finite values")
        if num_types is not None and num_types != theta.num_types:
            raise ValueError(f"num_types = {num_types} but theta has {theta.num_types} types")
        num_types = theta.num_types
    num_types = num_objects if num_types is None else num_types
    if not isinstance(num_types, numbers.Integral) or num_types < 1:
        raise ValueError(f"num_types must be an integer >= 1, got {num_types}")
    if omega is None and not finite_types:
        if num_types < num_objects:
            raise ValueError(f"num_types must be >= N = {num_objects} when omega is sampled, "
                             f"got {num_types}")
    elif omega is not None:
        if not isinstance(omega, Tensor) or omega.dtype != torch.long:
            raise ValueError("omega must be a torch.long tensor")
        if tuple(omega.shape) != (num_objects,) or omega.device != device:
            raise ValueError(f"omega must have shape ({num_objects},) on {device}, got "
                             f"{tuple(omega.shape)} on {omega.device}")
        _check_range(omega, num_types, "omega")
    if object_potentials is not None and not callable(object_potentials):
        raise ValueError("object_potentials must be callable or None")
    return _Inputs(alphas["alpha_h"], alphas["alpha_psi"], int(num_types))


def _check_type_concentration(type_concentration, num_types, theta) -> int:
    """M from ``type_concentration`` ``(M,)``, checked against ``num_types`` and ``theta``."""
    if (not isinstance(type_concentration, Tensor) or type_concentration.dim() != 1
            or not bool((type_concentration > 0).all() & torch.isfinite(type_concentration).all())):
        raise ValueError("type_concentration must be a 1-d tensor of positive, finite weights")
    size = type_concentration.shape[0]
    for name, value in (("num_types", num_types),
                        ("theta.num_types", None if theta is None else theta.num_types)):
        if value is not None and value != size:
            raise ValueError(f"{name} = {value} but type_concentration has {size} types")
    return size


def _concentration(value, name: str, device, dtype) -> Tensor:
    """A DP concentration as a scalar tensor, or ``ValueError`` naming it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real | Tensor):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    # A Python float goes straight to ``dtype``: through float32 it would lose digits.
    tensor = torch.as_tensor(value, dtype=dtype, device=device)
    if tensor.numel() != 1:
        raise ValueError(f"{name} must be a positive number, got shape {tuple(tensor.shape)}")
    tensor = tensor.reshape(())
    if not bool(torch.isfinite(tensor)) or float(tensor) <= 0.0:
        raise ValueError(f"{name} must be positive and finite, got {float(tensor)}")
    return tensor


def _candidate_geometry(candidates: HumanCandidates, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """``(C, 3)`` torso positions and ``(C,)`` yaws of the candidates, in ``dtype``."""
    return candidates.reference_points().to(dtype), candidates.yaw.to(dtype)


def object_log_potential(object_potentials: ObjectPotentials, obj_position: Tensor,
                         obj_yaw: Tensor) -> Tensor:
    """The hook's scalar log potential: its scalar result, or the strict upper triangle
    of an ``(N, N)`` one (``ValueError`` for any other shape)."""
    value = torch.as_tensor(object_potentials(obj_position, obj_yaw))
    num_objects = obj_position.shape[0]
    if value.dim() == 2 and tuple(value.shape) == (num_objects, num_objects):
        return value.triu(diagonal=1).sum()
    if value.numel() != 1 or value.dim() > 1:
        raise ValueError(f"object_potentials must return a scalar or an ({num_objects}, "
                         f"{num_objects}) tensor, got shape {tuple(value.shape)}")
    return value.reshape(())
