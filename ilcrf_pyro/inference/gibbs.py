"""Gibbs kernels of the ILCRF (Section 4.3, Eq. 13-17) as small pure steps.

Every update has the form ``update(state, generator) -> (state, info)``: it
reads a :class:`GibbsState`, draws its randomness from the given
``torch.Generator`` only, and returns a new state (the input is never modified)
and a small ``info`` dict of what a user wants to see per step. A sweep
(:func:`sweep`) composes the updates named by a phase (:data:`PHASES`, the
notes' Table 1).

State and sufficient statistics
-------------------------------
The state holds the latent variables of one scene with fixed shapes (capacity =
the number of objects N): ``z`` (N,) the human slot of each object, ``h`` (N,)
the candidate index of each human slot, ``omega`` (N,) the type slot of each
object, ``theta`` the affordance parameters of the type slots; plus the
sufficient statistics the updates need: ``human_counts`` (N,), ``type_counts``
(S,) and the table log psi_{omega_i}(x_i, c) of every object against every
candidate human, ``log_psi`` (N, C), built once per (scene, Theta, omega) and
patched row by row when omega or a placement changes. With fixed learned types
(``omega_mode="types"``, Theta constant) the state keeps the tables under every
type instead, ``type_tables`` (S, N, C), and reads object i's row at
``(omega_i, i)``: a change of omega_i then costs nothing
(:func:`object_table` materialises the (N, C) view). Labels are slot numbers,
not canonical; :meth:`GibbsState.to_model_state` relabels for the Pyro model.

The updates
-----------
* :func:`update_z` (Eq. 13): Neal's (2000) Algorithm 8 with ``num_aux`` = m
  auxiliary humans drawn from B_h. Existing human k has weight n_{-i,k} psi,
  each auxiliary (alpha_h / m) psi; when object i was alone, its human is the
  first auxiliary. Sequential over objects by nature, so each step is a few
  scalar operations on short Python lists, from columns of the table gathered
  once per pass.
* :func:`update_h` (Eq. 14): an exact draw of every occupied human from
  B_h(h) prod_{i: z_i = k} psi(x_i, h) over all C candidates: the table's rows
  are summed per human (one ``index_add_`` over the table) and each row drawn
  exactly by rejection under a block-maximum envelope (:func:`sample_rows`).
  Unoccupied slots are redrawn from B_h (their exact conditional).
* :func:`update_omega` (Eq. 15): ``omega_mode="dp"``: Algorithm 8 over types
  with m auxiliary Theta drawn from B_psi; ``omega_mode="types"``: the learned
  types are fixed (testing, Table 1) and omega_i has the Dirichlet-categorical
  weights (n_{-i,m} + a_m) psi_m with a_m = ``type_concentration``;
  ``omega_mode="fixed"``: omega is the class (training) and is not updated.
* :func:`update_theta` (Eq. 16): MAP of every occupied type's Theta
  (:func:`~ilcrf_pyro.affordances.map_update_batched`) from the objects'
  features relative to their humans; the table is rebuilt.
* :func:`update_y` (Eq. 17): a categorical draw of each movable object's
  placement among its candidate placements, weighted by psi_{omega_i}(y,
  h_{z_i}) times psi_o (``Placements.log_prior``) times the object-object
  potential hook; the object's table row is
  recomputed at its new place.
* :func:`update_zy` (Eq. 13 + 17, blocked): the human and the placement of each
  movable object drawn together; the arrangement testing phase uses it in place of
  a y-update because it mixes (its docstring says why).

Memory
------
The tables are caches, bounded by :data:`TABLE_BUDGET_BYTES`: the type tables
``(S, N, C)`` when they fit, else the table ``(N, C)`` when twice its size fits, else
none (``log_psi`` and ``type_tables`` both None): the h-update then recomputes the rows
chunk by chunk over C, the z-update only the few columns it reads, so memory stays
O(budget) at any N and C (N = 500, C = 1e6: the table alone is 2 GB in float32) at the
cost of N C density evaluations per h-update. The h-update's per-human sums ``(K, C)``
are bounded by :data:`SUMS_BUDGET_BYTES` the same way. Below the budgets the updates
are the unchunked code; above them they draw from the same conditionals (exact up to
float rounding) with their own use of the generator.

Human priors (``human_prior``, the arrangement baselines of Section 6.2): ``"dp"``
(the ILCRF; the state has N human slots), ``"fixed"`` (FLCRF: K = ``num_humans``
slots, z from a symmetric Dirichlet(alpha_h / K)-categorical, every slot's human
drawn even when empty), ``"per_object"`` (ILCRF-NSH: z_i = i, never updated) and
``"none"`` (CRF: no humans; z and h are never updated and psi_ho is left out).

:func:`log_joint` is the log joint of the state in the Pyro model's terms
(:func:`ilcrf_pyro.model.log_joint_direct` of :meth:`GibbsState.to_model_state`),
computed from the statistics. No ``pyro.sample`` and no trace in any update.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from torch import Tensor

from ilcrf_pyro.affordances import (
    AffordanceParams,
    AffordancePrior,
    affordance_log_density,
    log_psi_table,
    map_update_batched,
    relative_features,
)
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.model import ILCRFState, log_dirichlet_categorical, log_eppf

OMEGA_MODES = ("fixed", "types", "dp")
#: Bytes the cached log-psi tables of a state may take (module docstring, "Memory"): the type
#: tables (S, N, C) when they fit, else the one table (N, C) when it fits twice (an update
#: writes a patched copy), else no table (rows are recomputed from the geometry when needed).
TABLE_BUDGET_BYTES = 1 << 30
#: Bytes of the (K, C) per-human row sums that the h-update may materialise at once; above
#: it, :func:`update_h` works in chunks of candidates (:func:`sample_summed_rows`).
SUMS_BUDGET_BYTES = 1 << 28
#: Columns per block of the samplers' envelopes and block masses (:func:`sample_rows`).
SAMPLE_BLOCK = 64
#: The human prior of the arrangement baselines (Section 6.2): the DP (ILCRF), a fixed number
#: K of humans per scene (FLCRF), one human per object (ILCRF-NSH), or no humans (CRF).
HUMAN_PRIORS = ("dp", "fixed", "per_object", "none")

#: Which variables each phase samples (the notes' Table 1); ``theta`` is a MAP step.
PHASES: dict[tuple[str, str], tuple[str, ...]] = {
    ("labeling", "training"): ("z", "h", "theta"),
    ("labeling", "testing"): ("z", "h", "omega"),
    ("arrangement", "training"): ("z", "h", "theta"),
    ("arrangement", "testing"): ("z", "h", "zy"),
}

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
        candidates: the candidate set C of B_h.
        alpha_h, alpha_psi: DP concentrations (> 0).
        prior: B_psi.
        num_aux: m, auxiliary humans / types per Algorithm 8 step (>= 1).
        omega_mode: ``"fixed"``, ``"types"`` or ``"dp"`` (module docstring).
        type_concentration: ``(S,)`` Dirichlet weights a_m for ``omega_mode="types"``;
            default ``alpha_psi / S`` each.
        placements: candidate placements for :func:`update_y` / :func:`update_zy`, or None.
        human_prior: one of :data:`HUMAN_PRIORS` (module docstring).
        num_humans: K, the human slots of ``human_prior="fixed"`` (None otherwise).
    """

    candidates: HumanCandidates
    alpha_h: float
    alpha_psi: float
    prior: AffordancePrior
    num_aux: int = 3
    omega_mode: str = "fixed"
    type_concentration: Tensor | None = None
    placements: Placements | None = None
    human_prior: str = "dp"
    num_humans: int | None = None
    reference: Tensor = field(init=False, repr=False)
    human_yaw: Tensor = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("alpha_h", "alpha_psi"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not isinstance(self.num_aux, int) or self.num_aux < 1:
            raise ValueError(f"num_aux must be an integer >= 1, got {self.num_aux!r}")
        if self.omega_mode not in OMEGA_MODES:
            raise ValueError(f"omega_mode must be one of {OMEGA_MODES}, got {self.omega_mode!r}")
        if self.human_prior not in HUMAN_PRIORS:
            raise ValueError(f"human_prior must be one of {HUMAN_PRIORS}, got "
                             f"{self.human_prior!r}")
        if self.human_prior == "fixed":
            if isinstance(self.num_humans, bool) or not isinstance(self.num_humans, int) \
                    or self.num_humans < 1:
                raise ValueError("human_prior='fixed' needs num_humans, an integer >= 1, got "
                                 f"{self.num_humans!r}")
        elif self.num_humans is not None:
            raise ValueError(f"num_humans is only for human_prior='fixed', got "
                             f"{self.num_humans!r} with human_prior={self.human_prior!r}")
        object.__setattr__(self, "reference", self.candidates.reference_points())
        object.__setattr__(self, "human_yaw", self.candidates.yaw)

    @property
    def num_candidates(self) -> int:
        return len(self.candidates)

    @property
    def device(self) -> torch.device:
        return self.reference.device


@dataclass(frozen=True, eq=False)
class GibbsState:
    """The latent state of one scene plus its sufficient statistics (module docstring).

    Build it with :func:`init_state`; every update returns a new one.
    """

    problem: GibbsProblem
    obj_position: Tensor  # (N, 3)
    obj_yaw: Tensor  # (N,)
    z: Tensor  # (N,) long, human slot per object
    h: Tensor  # (N,) long, candidate index per human slot
    omega: Tensor  # (N,) long, type slot per object
    theta: AffordanceParams  # (S, 8)
    human_counts: Tensor  # (N,) long
    type_counts: Tensor  # (S,) long
    log_psi: Tensor | None  # (N, C); None when type_tables holds the rows
    y: Tensor | None = None  # (N,) long placement index per object, arrangement only
    type_tables: Tensor | None = None  # (S, N, C) log psi under every type ("types" mode)
    theta_log_prior: Tensor | None = None  # sum_m log B_psi(Theta_m), kept with theta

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
        if self.problem.human_prior != "dp":
            raise ValueError(f"to_model_state: the Pyro model has the DP human prior only, "
                             f"this chain has human_prior={self.problem.human_prior!r}")
        omega_fixed = self.problem.omega_mode != "dp"
        return ILCRFState(self.z, self.h, self.omega, self.theta).canonical(
            omega_fixed=omega_fixed)


def init_state(problem: GibbsProblem, obj_position: Tensor, obj_yaw: Tensor, theta:
               AffordanceParams, omega: Tensor, generator: torch.Generator, *,
               z: Tensor | None = None, y: Tensor | None = None) -> GibbsState:
    """A starting state: each object with its own human at a random candidate (unless ``z``).

    Args:
        obj_position: ``(N, 3)``, obj_yaw: ``(N,)`` the objects (at ``y`` if placements).
        theta: ``(S, 8)`` Theta of the type slots (S >= N for ``omega_mode="dp"``).
        omega: ``(N,)`` type slot of each object.
        z: optional ``(N,)`` initial human slots.
        y: optional ``(N,)`` initial placement indices (arrangement): objects are
            moved to them; default: a uniform random valid candidate per movable object.
    """
    n = obj_position.shape[0]
    if n < 1:
        raise ValueError("init_state: the scene has no objects (N = 0)")
    if obj_position.shape != (n, 3) or obj_yaw.shape != (n,) or omega.shape != (n,):
        raise ValueError(f"init_state: obj_position must be (N, 3), obj_yaw and omega (N,), "
                         f"got {tuple(obj_position.shape)}, {tuple(obj_yaw.shape)}, "
                         f"{tuple(omega.shape)}")
    if not bool(torch.isfinite(obj_position).all() and torch.isfinite(obj_yaw).all()):
        raise ValueError("init_state: obj_position and obj_yaw must be finite")
    if problem.omega_mode == "dp" and theta.num_types < n:
        raise ValueError(f"init_state: omega_mode='dp' needs at least N = {n} type slots, "
                         f"got {theta.num_types}")
    if int(omega.min()) < 0 or int(omega.max()) >= theta.num_types:
        raise ValueError(f"init_state: omega must lie in [0, {theta.num_types})")
    device = problem.device
    slots = problem.num_humans if problem.human_prior == "fixed" else n
    if z is not None:
        z = z.to(device)
    elif problem.human_prior == "fixed":
        z = torch.randint(slots, (n,), generator=generator, device=device)
    else:
        z = torch.arange(n, device=device)
    if problem.human_prior == "per_object" and not torch.equal(z, torch.arange(n, device=device)):
        raise ValueError("init_state: human_prior='per_object' needs z = 0..N-1 (each object "
                         "its own human)")
    if int(z.min()) < 0 or int(z.max()) >= slots:
        raise ValueError(f"init_state: z must lie in [0, {slots})")
    h = torch.randint(problem.num_candidates, (slots,), generator=generator, device=device)
    placements = problem.placements
    if placements is not None:
        if y is None:
            y = _random_valid(placements.valid, generator)
        obj_position, obj_yaw = _placed(placements, y, obj_position, obj_yaw)
    table, type_tables = _tables(problem, obj_position, obj_yaw, theta, omega)
    return GibbsState(problem, obj_position, obj_yaw, z, h, omega, theta,
                      torch.bincount(z, minlength=slots), torch.bincount(omega,
                                                                    minlength=theta.num_types),
                      table, y, type_tables, _log_prior(problem, theta))


def _log_prior(problem: GibbsProblem, theta: AffordanceParams) -> Tensor:
    """sum over type slots of log B_psi(Theta_m), a scalar in Theta's dtype."""
    return problem.prior.to(problem.device, theta.dtype).log_prob(theta).sum()


def _tables(problem: GibbsProblem, obj_position: Tensor, obj_yaw: Tensor,
            theta: AffordanceParams, omega: Tensor) -> tuple[Tensor | None, Tensor | None]:
    """``(log_psi, type_tables)``: the cached tables of a state, within :data:`TABLE_BUDGET_BYTES`.

    With fixed learned types (``omega_mode="types"``, Theta constant) the tables under
    every type ``(S, N, C)`` when they fit, so that a change of omega_i is a row copy, not
    a row of density evaluations (S = 17, N = 30, C = 1e5: 204 MB in float32); else the
    table ``(N, C)`` of each object under its type when twice its size fits (an update
    writes a patched copy); else ``(None, None)``: no table (module docstring, "Memory").
    """
    entry = torch.finfo(torch.promote_types(obj_position.dtype, theta.dtype)).bits // 8
    table_bytes = obj_position.shape[0] * problem.num_candidates * entry
    if problem.omega_mode == "types" and table_bytes * theta.num_types <= TABLE_BUDGET_BYTES:
        type_tables = log_psi_table(obj_position, obj_yaw, problem.reference,
                                    problem.human_yaw, theta).permute(2, 0, 1).contiguous()
        return None, type_tables
    if 2 * table_bytes <= TABLE_BUDGET_BYTES:
        return log_psi_table(obj_position, obj_yaw, problem.reference, problem.human_yaw,
                             theta, types=omega), None
    return None, None


def _tableless(state: GibbsState) -> bool:
    """Whether the state keeps no table (beyond :data:`TABLE_BUDGET_BYTES`)."""
    return state.log_psi is None and state.type_tables is None


def _recomputed_rows(state: GibbsState, objects: Tensor, candidates: Tensor) -> Tensor:
    """``(n, Q)``: log psi of ``objects`` ``(n,)`` under their types at ``candidates`` ``(Q,)``,
    from the geometry (:func:`~ilcrf_pyro.affordances.log_psi_table`)."""
    problem = state.problem
    return log_psi_table(state.obj_position[objects], state.obj_yaw[objects],
                         problem.reference[candidates], problem.human_yaw[candidates],
                         state.theta, types=state.omega[objects])


def object_table(state: GibbsState) -> Tensor:
    """log psi_{omega_i}(x_i, c) of every object under its own type, ``(N, C)``.

    A view of the stored table, or (type tables, no table) a new ``(N, C)`` tensor.
    """
    if state.log_psi is not None:
        return state.log_psi
    if _tableless(state):
        problem = state.problem
        return log_psi_table(state.obj_position, state.obj_yaw, problem.reference,
                             problem.human_yaw, state.theta, types=state.omega)
    return _flat_type_tables(state).index_select(0, _type_rows(state))


def _flat_type_tables(state: GibbsState) -> Tensor:
    slots, n, width = state.type_tables.shape
    return state.type_tables.view(slots * n, width)


def _type_rows(state: GibbsState) -> Tensor:
    """Row of object i's table in the flattened ``(S N, C)`` type tables: omega_i N + i."""
    n = state.num_objects
    return state.omega * n + torch.arange(n, device=state.omega.device)


def _table_columns(state: GibbsState, candidates: Tensor) -> Tensor:
    """``(N, Q)``: every object's log psi at the given candidate indices ``(Q,)``."""
    if state.log_psi is not None:
        return state.log_psi.index_select(1, candidates)
    if _tableless(state):
        return _recomputed_rows(state, torch.arange(state.num_objects,
                                                    device=candidates.device), candidates)
    return _flat_type_tables(state).index_select(1, candidates)[_type_rows(state)]


def _human_row_sums(state: GibbsState, human: Tensor, num_humans: int, start: int = 0,
                    stop: int | None = None) -> Tensor:
    """``(K, W)``: sum of the table rows of each human's objects (``human`` ``(N,)`` in
    [0, K)) over the candidates ``start:stop`` (default all, W = C - start).

    One pass over the rows: ``index_add_`` over the table, or, from the type tables, a
    sparse (K, S N) selection matrix times the flattened tables, which reads only the N
    rows in use and allocates no (N, C) table; without a table, the ``(N, W)`` rows are
    recomputed first.
    """
    stop = state.problem.num_candidates if stop is None else stop
    table = state.log_psi
    if _tableless(state):
        table = _recomputed_rows(state, torch.arange(state.num_objects, device=human.device),
                                 torch.arange(start, stop, device=human.device))
        start, stop = 0, stop - start
    if table is not None:
        return torch.zeros(num_humans, stop - start, dtype=table.dtype,
                           device=table.device).index_add_(0, human, table[:, start:stop])
    flat, rows = _flat_type_tables(state), _type_rows(state)
    if (start, stop) != (0, flat.shape[1]):
        flat = flat[:, start:stop].contiguous()
    order = torch.argsort(human * flat.shape[0] + rows)  # CSR: by row, columns ascending
    crow = torch.zeros(num_humans + 1, dtype=torch.long, device=human.device)
    crow[1:] = torch.cumsum(torch.bincount(human, minlength=num_humans), 0)
    with warnings.catch_warnings():  # "sparse CSR support is in beta": it is exact here
        warnings.simplefilter("ignore", UserWarning)
        selection = torch.sparse_csr_tensor(crow, rows[order],
                                            torch.ones_like(human, dtype=flat.dtype),
                                            size=(num_humans, flat.shape[0]))
        return selection @ flat


def _human_sums_at(state: GibbsState, human: Tensor, columns: Tensor) -> Tensor:
    """``(K, T)``: the sums of :func:`_human_row_sums` at a few entries only, row k at the
    candidates ``columns[k]`` (``columns`` ``(K, T)``; ``human`` ``(N,)`` in [0, K))."""
    values = _object_entries(state, columns[human])
    return torch.zeros(columns.shape, dtype=values.dtype,
                       device=values.device).index_add_(0, human, values)


def _object_entries(state: GibbsState, candidates: Tensor) -> Tensor:
    """``(N, T)``: log psi of object i under its type at ``candidates[i]`` (``(N, T)``)."""
    if state.log_psi is not None:
        return state.log_psi.gather(1, candidates)
    if not _tableless(state):
        return _flat_type_tables(state)[_type_rows(state)[:, None], candidates]
    return torch.cat([_recomputed_rows(state, candidates.new_tensor([i]), candidates[i])
                      for i in range(candidates.shape[0])])


def _psi_at_humans(state: GibbsState) -> Tensor:
    """``(N,)``: log psi of each object at its own human h_{z_i}."""
    candidate = state.h[state.z]
    if state.log_psi is not None:
        return state.log_psi.gather(1, candidate[:, None]).squeeze(1)
    if _tableless(state):
        return affordance_log_density(human_features(state), state.theta, types=state.omega)
    return _flat_type_tables(state)[_type_rows(state), candidate]


# ------------------------------------------------------------------------------ z (Eq. 13)
def update_z(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, dict]:
    """Resample every z_i in turn (Neal's Algorithm 8, m auxiliary humans from B_h).

    With ``human_prior="fixed"`` the K slots are a symmetric Dirichlet(alpha_h / K)
    categorical: weights (n_{-i,k} + alpha_h / K) psi(x_i, h_k), empty slots included
    (their humans are draws from B_h). ``"per_object"`` and ``"none"``: z is fixed.
    """
    problem, n, m = state.problem, state.num_objects, state.problem.num_aux
    if problem.human_prior in ("per_object", "none"):
        return state, {"num_humans": state.num_humans}
    if problem.human_prior == "fixed":
        k = problem.num_humans
        uniforms = torch.rand(n, generator=generator, device=problem.device,
                              dtype=torch.float64)
        z, counts = _dirichlet_pass(
            state.z.cpu().numpy(), state.human_counts.cpu().numpy(),
            _table_columns(state, state.h).cpu().numpy().astype(np.float64),
            np.full(k, problem.alpha_h / k), uniforms.cpu().numpy())
        new = state.replace(z=_long(z, problem), human_counts=_long(counts, problem))
        return new, {"num_humans": new.num_humans}
    aux = torch.randint(problem.num_candidates, (n, m), generator=generator,
                        device=problem.device)
    uniforms = torch.rand(n, generator=generator, device=problem.device, dtype=torch.float64)
    # The pass reads columns of the table: the current humans (0..N-1), then the auxiliaries
    # (N + i m + j). Only the entries it can read are gathered, O(N (K + m)), not the whole
    # (N, N + N m) block: the occupied humans' columns (one index_select, much faster than
    # advanced indexing ``table[:, values]`` on the CPU), each object's own auxiliaries, and
    # an auxiliary's column for every object when an object takes it as a new human.
    values = torch.cat([state.h, aux.reshape(-1)])
    occupied = torch.nonzero(state.human_counts > 0).squeeze(1)
    columns = np.full((n, n + n * m), np.nan)
    columns[:, occupied.cpu().numpy()] = _table_columns(
        state, state.h[occupied]).cpu().numpy().astype(np.float64)
    columns[np.arange(n)[:, None], n + np.arange(n * m).reshape(n, m)] = _object_entries(
        state, aux).cpu().numpy().astype(np.float64)

    def column(q: int) -> np.ndarray:
        return _table_columns(state, values[q:q + 1])[:, 0].cpu().numpy().astype(np.float64)

    z, column_of_slot, counts = _crp_pass(
        labels=state.z.cpu().numpy(), counts=state.human_counts.cpu().numpy(),
        columns=columns, column_of_slot=np.arange(n),
        aux_columns=n + np.arange(n * m).reshape(n, m),
        log_aux_weight=math.log(problem.alpha_h / m), uniforms=uniforms.cpu().numpy(),
        fetch=column)
    h = values[torch.as_tensor(column_of_slot, device=problem.device)]
    new = state.replace(z=_long(z, problem), h=h, human_counts=_long(counts, problem))
    return new, {"num_humans": new.num_humans}


def _crp_pass(labels: np.ndarray, counts: np.ndarray, columns: np.ndarray,
              column_of_slot: np.ndarray, aux_columns: np.ndarray, log_aux_weight: float,
              uniforms: np.ndarray, fetch: Callable[[int], np.ndarray] | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Algorithm 8 pass over items (objects) for a CRP over slots.

    Args:
        labels: ``(N,)`` slot of each item (modified copy returned).
        counts: ``(S,)`` items per slot.
        columns: ``(N, Q)`` log psi of item i under the value held in column q.
        column_of_slot: ``(S,)`` the column holding each slot's current value.
        aux_columns: ``(N, m)`` the columns of item i's fresh auxiliary values.
        log_aux_weight: ``log(alpha / m)``.
        uniforms: ``(N,)`` one uniform per item for its categorical draw.
        fetch: optional ``q -> (N,)`` column q of ``columns``: then ``columns`` need only
            hold the columns of the occupied slots and each item's own auxiliaries, and
            an auxiliary's column is fetched (written into ``columns``) when an item takes
            it as a new slot's value.

    Returns:
        ``(labels, column_of_slot, counts)`` after the pass.

    The per-item step is plain Python on short lists (the options are the K occupied
    slots and m auxiliaries, a few dozen at most): numpy's per-call overhead would
    dominate. The occupied slots are kept as an ascending list, so the options come in
    the same order as ``np.flatnonzero(counts)``.
    """
    labels, counts = labels.tolist(), counts.tolist()
    column_of_slot, aux_columns = column_of_slot.tolist(), aux_columns.tolist()
    uniforms = uniforms.tolist()
    occupied = [slot for slot, count in enumerate(counts) if count]
    fetched = {column_of_slot[slot] for slot in occupied}
    for i, row in enumerate(columns):
        old = labels[i]
        counts[old] -= 1
        aux = aux_columns[i]
        if counts[old] == 0:  # Neal: a singleton's own value is the first auxiliary
            aux = [column_of_slot[old], *aux[1:]]
            occupied.remove(old)
        k = len(occupied)
        log_w = alg8_log_weights(occupied, counts, row, column_of_slot, aux, log_aux_weight)
        choice = _categorical(log_w, uniforms[i])
        if choice < k:
            new = occupied[choice]
        else:
            new = old if counts[old] == 0 else counts.index(0)
            column_of_slot[new] = aux[choice - k]
            if fetch is not None and aux[choice - k] not in fetched:
                fetched.add(aux[choice - k])
                columns[:, aux[choice - k]] = fetch(aux[choice - k])
            position = 0  # the new slot is unoccupied: insert it in order
            while position < k and occupied[position] < new:
                position += 1
            occupied.insert(position, new)
        labels[i] = new
        counts[new] += 1
    return (np.asarray(labels, dtype=np.int64), np.asarray(column_of_slot, dtype=np.int64),
            np.asarray(counts, dtype=np.int64))


def alg8_log_weights(occupied: list[int], counts: list[int], row: np.ndarray,
                     column_of_slot: list[int], aux: list[int],
                     log_aux_weight: float) -> list[float]:
    """Algorithm 8 log weights of one item (Eq. 13 / 15), the item already removed.

    Args:
        occupied: the occupied slots, ascending; counts: n_{-i,k} per slot;
        row: ``(Q,)`` log psi of the item under the value in each column;
        column_of_slot: the column of each slot's value; aux: the m auxiliary columns.

    Returns:
        ``K + m`` log weights: ``log n_{-i,k} + log psi`` for the occupied slots in order,
        then ``log(alpha / m) + log psi`` for each auxiliary.
    """
    options = row[[column_of_slot[slot] for slot in occupied] + aux].tolist()
    k = len(occupied)
    return ([math.log(counts[slot]) + value for slot, value in zip(occupied, options[:k],
                                                                    strict=True)]
            + [log_aux_weight + value for value in options[k:]])


def _categorical(log_w, uniform: float) -> int:
    """Index drawn from softmax(log_w) by inverse CDF with the given uniform.

    ``log_w`` is a sequence (list or 1-d array) of a few log weights; the cumulative sum
    is sequential in float64, as ``np.cumsum``.
    """
    if isinstance(log_w, np.ndarray):
        log_w = log_w.tolist()
    top = max(log_w)
    weights = [math.exp(value - top) for value in log_w]
    cumulative = 0.0
    cdf = []
    for weight in weights:
        cumulative += weight
        cdf.append(cumulative)
    target = uniform * cumulative
    for index, bound in enumerate(cdf):
        if bound > target:
            return index
    return len(log_w) - 1


# ------------------------------------------------------------------------------ h (Eq. 14)
def update_h(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, dict]:
    """Draw every occupied human exactly over all C candidates; unoccupied ones from B_h.

    ``human_prior="none"``: there are no humans; the state is returned unchanged.
    """
    problem = state.problem
    if problem.human_prior == "none":
        return state, {"num_humans": 0}
    occupied = torch.nonzero(state.human_counts > 0).squeeze(1)  # (K,)
    compact = torch.full_like(state.human_counts, -1)
    compact[occupied] = torch.arange(occupied.shape[0], device=problem.device)
    human, num_humans = compact[state.z], occupied.shape[0]
    entry = torch.finfo(state.theta.dtype).bits // 8
    chunk = _sums_chunk(max(num_humans, state.num_objects), problem.num_candidates, entry)
    if chunk is None:  # one pass over the table: (K, C) sums of the rows of each human
        summed = _human_row_sums(state, human, num_humans)
    h = torch.randint(problem.num_candidates, state.h.shape, generator=generator,
                      device=problem.device)
    if chunk is None:
        h[occupied] = sample_rows(summed, generator)
    else:
        h[occupied] = sample_summed_rows(state, human, num_humans, generator, chunk)
    return state.replace(h=h), {"num_humans": num_humans}


def _sums_chunk(rows: int, width: int, entry: int) -> int | None:
    """Candidates per chunk of the h-update's sums, ``rows`` per chunk column (a multiple
    of :data:`SAMPLE_BLOCK`), or None when all ``(rows, width)`` fit
    :data:`SUMS_BUDGET_BYTES`. A chunk's temporaries (the recomputed rows, the sums and
    their float64 copy) are budgeted at eight ``(rows, chunk)`` entries."""
    if rows * width * entry <= SUMS_BUDGET_BYTES:
        return None
    columns = SUMS_BUDGET_BYTES // (8 * rows * entry)
    return max(SAMPLE_BLOCK, columns // SAMPLE_BLOCK * SAMPLE_BLOCK)


def sample_summed_rows(state: GibbsState, human: Tensor, num_humans: int,
                       generator: torch.Generator, chunk: int | None = None) -> Tensor:
    """One draw per row of the per-human sums ``(K, C)`` of :func:`_human_row_sums`, exact,
    without materialising them: ``(K,)`` candidate indices.

    Two passes. The first walks the candidates in chunks of ``chunk`` columns (default
    :func:`_sums_chunk`'s, or all C), sums the rows of each chunk per human and keeps
    the log mass of every block of :data:`SAMPLE_BLOCK` columns, ``(K, C / block)``
    (float64; 62.5 MB at K = 500, C = 1e6). A block is drawn per row by inverse CDF
    over the block masses, then a column in it from the row's ``block`` sums recomputed
    at those entries (:func:`_human_sums_at`); P(block) P(column | block) is the softmax
    of the row. Rows without a finite entry get the last column, as :func:`sample_rows`.
    Memory: O(K chunk + K C / block); cost: one pass over the rows plus ``K block``
    entries.

    Args:
        human: ``(N,)`` the row in [0, K) of each object; num_humans: K.
    """
    width = state.problem.num_candidates
    device = human.device
    if chunk is None:
        entry = torch.finfo(state.theta.dtype).bits // 8
        chunk = _sums_chunk(max(num_humans, state.num_objects), width, entry) or width
    block = SAMPLE_BLOCK
    chunk = max(block, chunk // block * block)
    masses = []
    for start in range(0, width, chunk):
        part = _human_row_sums(state, human, num_humans, start, min(start + chunk, width))
        full = part.shape[1] // block * block
        pieces = [part[:, :full].reshape(num_humans, -1, block)]
        if full < part.shape[1]:
            pieces.append(part[:, None, full:])
        for piece in pieces:
            masses.append(torch.logsumexp(piece.to(torch.float64), -1))
    log_mass = torch.cat(masses, 1)  # (K, blocks)
    top = log_mass.amax(1, keepdim=True)
    usable = torch.isfinite(top).squeeze(1)
    cdf = torch.cumsum(torch.exp(log_mass - torch.where(torch.isfinite(top), top, 0.0)), 1)
    uniforms = torch.rand(2, num_humans, 1, generator=generator, device=device,
                          dtype=torch.float64)
    chosen = torch.searchsorted(cdf, uniforms[0] * cdf[:, -1:], right=True).clamp_(
        max=cdf.shape[1] - 1)  # (K, 1)
    columns = chosen * block + torch.arange(block, device=device)  # (K, block)
    inside = columns < width
    values = _human_sums_at(state, human, columns.clamp(max=width - 1)).to(torch.float64)
    values = values.masked_fill(~inside, -math.inf)
    weights = torch.exp(values - values.amax(1, keepdim=True))
    within = torch.cumsum(weights, 1)
    pick = torch.searchsorted(within, uniforms[1] * within[:, -1:], right=True).clamp_(
        max=block - 1)
    result = columns.gather(1, pick).squeeze(1)
    return torch.where(usable, result, torch.full_like(result, width - 1))


def sample_rows(logits: Tensor, generator: torch.Generator) -> Tensor:
    """One categorical draw per row of ``logits`` ``(K, C)``, exact. Returns ``(K,)``.

    Rejection sampling under a block-maximum envelope, so that no ``exp`` (nor any
    write) over the (K, C) entries is needed: the C columns are cut into blocks of
    64 columns and each row reads its block maxima M_b once. A proposal
    picks a block with probability proportional to ``exp(M_b)`` (a float64 inverse CDF
    over the blocks) and a uniform column c in it; it is accepted with probability
    ``exp(logit_c - M_b)`` <= 1. The accepted column is an exact draw from
    softmax(logits) (the envelope dominates every weight), and since the block sum of the
    weights is at least ``exp(M_b)``, a proposal is accepted with probability at least
    1 / block: proposals are drawn in batches of ``4 * block`` per row, so a row needs
    another batch with probability below e^-4. Rows without a finite maximum get the last
    column (as the inverse-CDF code does). ``logits`` is not modified.

    Small inputs (at most 2^16 entries), where a pass over the entries costs less than the
    rejection loop's fixed overhead, use a plain inverse CDF: ``exp`` of the shifted
    logits, a float64 cumulative sum and one uniform per row.
    """
    rows, width = logits.shape
    device = logits.device
    if rows * width <= 1 << 16:
        weights = torch.exp(logits - logits.amax(1, keepdim=True))
        cdf = torch.cumsum(weights, 1, dtype=torch.float64)
        target = torch.rand(rows, 1, generator=generator, device=device,
                            dtype=torch.float64) * cdf[:, -1:]
        return torch.searchsorted(cdf, target, right=True).squeeze(1).clamp_(max=width - 1)
    block = min(SAMPLE_BLOCK, width)
    full, tail = divmod(width, block)
    maxima = logits[:, :full * block].reshape(rows, full, block).amax(-1)
    if tail:
        maxima = torch.cat([maxima, logits[:, full * block:].amax(-1, keepdim=True)], 1)
    maxima = maxima.to(torch.float64)
    top = maxima.amax(1, keepdim=True)
    result = torch.full((rows,), width - 1, dtype=torch.long, device=device)
    usable = torch.isfinite(top).squeeze(1)
    cdf = torch.cumsum(torch.exp(maxima - top), 1)
    pending = torch.nonzero(usable).squeeze(1)
    trials = 4 * block
    while pending.numel():
        uniforms = torch.rand(3, pending.shape[0], trials, generator=generator, device=device,
                              dtype=torch.float64)
        row_cdf = cdf[pending]
        chosen = torch.searchsorted(row_cdf, uniforms[0] * row_cdf[:, -1:], right=True)
        chosen = chosen.clamp_(max=row_cdf.shape[1] - 1)
        column = chosen * block + (uniforms[1] * block).long().clamp_(max=block - 1)
        inside = column < width
        value = logits[pending[:, None], column.clamp(max=width - 1)].to(torch.float64)
        bound = maxima[pending].gather(1, chosen)
        accept = inside & (uniforms[2] < torch.exp(value - bound))
        done = accept.any(1)
        first = accept.to(torch.uint8).argmax(1)
        result[pending[done]] = column[done, first[done]]
        pending = pending[~done]
    return result


# -------------------------------------------------------------------------- omega (Eq. 15)
def update_omega(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, dict]:
    """Resample every omega_i in turn (module docstring for the three modes)."""
    problem = state.problem
    if problem.omega_mode == "fixed":
        return state, {"num_types": state.num_types}
    features = human_features(state)
    n, m = state.num_objects, problem.num_aux
    uniforms = torch.rand(n, generator=generator, device=problem.device, dtype=torch.float64)
    slot_log_psi = affordance_log_density(features, state.theta)  # (N, S)
    if problem.omega_mode == "types":
        omega, counts = _dirichlet_pass(
            state.omega.cpu().numpy(), state.type_counts.cpu().numpy(),
            slot_log_psi.cpu().numpy().astype(np.float64),
            _type_concentration(state).cpu().numpy(), uniforms.cpu().numpy())
        theta = state.theta
    else:
        aux = problem.prior.to(problem.device, state.theta.dtype).sample(n * m, generator)
        aux_log_psi = affordance_log_density(features, aux)  # (N, N m)
        slots = state.theta.num_types
        omega, column_of_slot, counts = _crp_pass(
            labels=state.omega.cpu().numpy(), counts=state.type_counts.cpu().numpy(),
            columns=torch.cat([slot_log_psi, aux_log_psi], 1).cpu().numpy().astype(np.float64),
            column_of_slot=np.arange(slots), aux_columns=slots + np.arange(n * m).reshape(n, m),
            log_aux_weight=math.log(problem.alpha_psi / m), uniforms=uniforms.cpu().numpy())
        values = torch.cat([state.theta.unconstrained, aux.unconstrained], 0)
        theta = AffordanceParams(values[torch.as_tensor(column_of_slot, device=problem.device)])
    omega = _long(omega, problem)
    changed = torch.nonzero(omega != state.omega).squeeze(1)
    table = state.log_psi
    if changed.numel() and table is not None:  # with type_tables the rows follow omega
        table = table.index_copy(0, changed, log_psi_table(
            state.obj_position[changed], state.obj_yaw[changed], problem.reference,
            problem.human_yaw, theta, types=omega[changed]))
    log_prior = state.theta_log_prior if theta is state.theta else _log_prior(problem, theta)
    new = state.replace(omega=omega, theta=theta, theta_log_prior=log_prior,
                        type_counts=_long(counts, problem),
                        log_psi=table)
    return new, {"num_types": new.num_types, "num_changed": int(changed.numel())}


def _dirichlet_pass(labels: np.ndarray, counts: np.ndarray, log_psi: np.ndarray,
                    concentration: np.ndarray, uniforms: np.ndarray) -> tuple[np.ndarray, ...]:
    """Sequential Dirichlet-categorical Gibbs over fixed types: weights (n_{-i,m} + a_m) psi_m.

    Like :func:`_crp_pass`, each step is scalar Python on short lists (M types).
    """
    labels, counts, uniforms = labels.tolist(), counts.tolist(), uniforms.tolist()
    concentration, rows = concentration.tolist(), log_psi.tolist()
    for i, row in enumerate(rows):
        counts[labels[i]] -= 1
        log_w = [math.log(n + a) + value for n, a, value in zip(counts, concentration, row,
                                                                 strict=True)]
        labels[i] = _categorical(log_w, uniforms[i])
        counts[labels[i]] += 1
    return np.asarray(labels, dtype=np.int64), np.asarray(counts, dtype=np.int64)


def _type_concentration(state: GibbsState) -> Tensor:
    """``(S,)`` float64 Dirichlet weights a_m of ``omega_mode="types"``, on the problem's
    device."""
    given = state.problem.type_concentration
    slots, device = state.theta.num_types, state.problem.device
    if given is None:
        return torch.full((slots,), state.problem.alpha_psi / slots, dtype=torch.float64,
                          device=device)
    if given.shape != (slots,) or not bool((given > 0).all()):
        raise ValueError(f"type_concentration must be ({slots},) positive weights")
    return given.to(device=device, dtype=torch.float64)


# -------------------------------------------------------------------------- theta (Eq. 16)
def update_theta(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, dict]:
    """MAP of every type's Theta from its objects' features relative to their humans.

    Types with no object get the prior's mode. ``generator`` is unused (a MAP step is
    deterministic) and kept for the common signature.
    """
    del generator
    theta = map_theta(state.problem.prior, [human_features(state)], [state.omega],
                      state.theta.num_types)
    return with_theta(state, theta), {"num_types": state.num_types}


def map_theta(prior: AffordancePrior, features: Sequence, omegas: Sequence[Tensor],
              num_types: int) -> AffordanceParams:
    """Pooled MAP Theta (Eq. 16) over several scenes' objects.

    Args:
        features: per scene, the :class:`~ilcrf_pyro.affordances.RelativeFeatures` ``(N_s,)``
            of each object relative to its human (:func:`human_features`).
        omegas: per scene, ``(N_s,)`` type of each object.
        num_types: the number of type slots S.
    """
    pooled = type(features[0])(*(torch.cat([getattr(f, name) for f in features])
                                 for name in features[0]._fields))
    assignment = torch.cat(list(omegas))
    return map_update_batched(pooled, assignment, num_types, prior.to(assignment.device,
                                                                    pooled.d.dtype))


def with_theta(state: GibbsState, theta: AffordanceParams) -> GibbsState:
    """The state with new Theta and the table rebuilt for it."""
    theta = theta.to(state.problem.device, state.theta.dtype)
    table, type_tables = _tables(state.problem, state.obj_position, state.obj_yaw, theta,
                                 state.omega)
    return state.replace(theta=theta, log_psi=table, type_tables=type_tables,
                         theta_log_prior=_log_prior(state.problem, theta))


def human_features(state: GibbsState):
    """Relative features ``(N,)`` of each object with respect to its own human h_{z_i}."""
    candidate = state.h[state.z]
    problem = state.problem
    return relative_features(state.obj_position, state.obj_yaw, problem.reference[candidate],
                             problem.human_yaw[candidate])


# ------------------------------------------------------------------------------ y (Eq. 17)
def update_y(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, dict]:
    """Resample the placement of every movable object (Eq. 17).

    Without object-object potentials the placements are independent given the
    humans, so all movable objects are drawn at once; with them, one at a time, each
    seeing the others where they are.
    """
    placements = state.problem.placements
    if placements is None:
        raise ValueError("update_y needs GibbsProblem.placements (arrangement)")
    position, yaw, y = state.obj_position.clone(), state.obj_yaw.clone(), state.y.clone()
    movable = torch.nonzero(placements.movable).squeeze(1)
    if placements.pair_log_potential is None:
        log_w = _placement_log_weights(state, movable)
        if placements.log_prior is not None:
            log_w = log_w + placements.log_prior[movable]
        y[movable] = sample_rows(log_w, generator)
        position[movable] = placements.position[movable, y[movable]]
        yaw[movable] = placements.yaw[movable, y[movable]]
    else:
        for k in range(movable.numel()):
            i = int(movable[k])
            log_w = _placement_log_weights(state, movable[k:k + 1])[0]
            log_w = log_w + _object_terms(placements, i, position, yaw)
            y[i] = sample_rows(log_w.masked_fill(~placements.valid[i], -math.inf)[None],
                               generator)[0]
            position[i], yaw[i] = placements.position[i, y[i]], placements.yaw[i, y[i]]
    table, type_tables = _moved_rows(state, movable, position, yaw)
    return state.replace(obj_position=position, obj_yaw=yaw, y=y, log_psi=table,
                         type_tables=type_tables), {}


def update_zy(state: GibbsState, generator: torch.Generator) -> tuple[GibbsState, dict]:
    """Draw (z_i, y_i) jointly for every movable object in turn: a blocked Eq. 13 + 17.

    Drawing y given its human and then the human given y mixes badly: an object far from
    every human takes a fresh auxiliary human next to it, and the pair random-walks.
    The blocked step draws the human option and the placement together from

        p(k, y) ∝ w_k psi_{omega_i}(y, h_k) prod_{j ~ i} psi_oo(y, y_j)

    over the options k of the human prior, object i removed: ``"dp"``, the occupied
    humans (w_k = n_{-i,k}) and m auxiliary humans from B_h (w = alpha_h / m; a singleton's
    own human is the first, as in Algorithm 8); ``"fixed"``, the K slots (w_k = n_{-i,k} +
    alpha_h / K); ``"per_object"``, the object's own human and m - 1 auxiliaries, equal
    weights (the auxiliary-variable form of a draw of h_i from B_h); ``"none"``, no human
    term (the CRF baseline). Each step is one ``(options, P)`` table.

    Returns ``info["placement_density"]``: ``(n_movable, P)`` the conditional p(y_i | rest)
    of each movable object at its step (summed over the options; zero at invalid
    candidates), the Rao-Blackwellised sample of the placement density that Algorithm 2
    averages.
    """
    problem = state.problem
    placements = problem.placements
    if placements is None:
        raise ValueError("update_zy needs GibbsProblem.placements (arrangement)")
    movable = torch.nonzero(placements.movable).squeeze(1)
    position, yaw, y = state.obj_position.clone(), state.obj_yaw.clone(), state.y.clone()
    z, h, counts = state.z.clone(), state.h.clone(), state.human_counts.clone()
    densities = []
    for k in range(movable.numel()):
        i = int(movable[k])
        log_w = _object_terms(placements, i, position, yaw)
        slot_of_option = None
        if problem.human_prior != "none":
            counts[z[i]] -= 1
            slot_of_option, human, log_prior = _human_options(problem, z, h, counts, i,
                                                              generator)
            features = relative_features(placements.position[i][None], placements.yaw[i][None],
                                         problem.reference[human][:, None],
                                         problem.human_yaw[human][:, None])
            log_w = (log_prior[:, None] + affordance_log_density(features, state.theta,
                                                                 types=state.omega[i])
                     + log_w[None])
        log_w = log_w.reshape(-1, placements.valid.shape[1]).masked_fill(
            ~placements.valid[i], -math.inf)
        choice = int(sample_rows(log_w.reshape(1, -1), generator)[0])
        option, y[i] = divmod(choice, log_w.shape[1])
        densities.append(torch.softmax(log_w.reshape(-1), 0).reshape(log_w.shape).sum(0))
        if slot_of_option is not None:
            slot = slot_of_option[option]
            if slot < 0:  # an auxiliary human: the first free slot (object i's if it was alone)
                slot = int(z[i]) if int(counts[z[i]]) == 0 else int(
                    torch.nonzero(counts == 0)[0])
            z[i], h[slot] = slot, human[option]
            counts[slot] += 1
        position[i], yaw[i] = placements.position[i, y[i]], placements.yaw[i, y[i]]
    table, type_tables = _moved_rows(state, movable, position, yaw)
    new = state.replace(obj_position=position, obj_yaw=yaw, y=y, z=z, h=h, human_counts=counts,
                        log_psi=table, type_tables=type_tables)
    return new, {"placement_density": torch.stack(densities) if densities else
                 position.new_zeros(0, placements.valid.shape[1]),
                 "num_humans": new.num_humans}


def _object_terms(placements: Placements, i: int, position: Tensor, yaw: Tensor) -> Tensor:
    """``(P,)`` log psi_o + log psi_oo of object i at each candidate, the others where they
    are."""
    out = (placements.yaw.new_zeros(placements.valid.shape[1]) if placements.log_prior is None
           else placements.log_prior[i])
    if placements.pair_log_potential is None:
        return out
    return out + placements.pair_log_potential(i, placements.position[i], placements.yaw[i],
                                               position, yaw)


def _human_options(problem: GibbsProblem, z: Tensor, h: Tensor, counts: Tensor, i: int,
                   generator: torch.Generator) -> tuple[list[int], Tensor, Tensor]:
    """Human options of object i (removed from ``counts``) for :func:`update_zy`.

    Returns the slot of each option (-1: an auxiliary human, which takes a free slot), the
    options' candidate indices ``(Q,)`` and their log prior weights ``(Q,)``.
    """
    m, dtype = problem.num_aux, problem.reference.dtype
    aux = torch.randint(problem.num_candidates, (m,), generator=generator,
                        device=problem.device)
    if problem.human_prior == "fixed":
        weight = counts.to(dtype) + problem.alpha_h / problem.num_humans
        return list(range(h.numel())), h, weight.log()
    if problem.human_prior == "per_object":
        aux[0] = h[z[i]]
        return [int(z[i])] * m, aux, torch.zeros(m, dtype=dtype, device=problem.device)
    occupied = torch.nonzero(counts > 0).squeeze(1)
    if int(counts[z[i]]) == 0:  # Neal: a singleton's own human is the first auxiliary
        aux[0] = h[z[i]]
    log_prior = torch.cat([counts[occupied].to(dtype).log(),
                           torch.full((m,), math.log(problem.alpha_h / m), dtype=dtype,
                                      device=problem.device)])
    return occupied.tolist() + [-1] * m, torch.cat([h[occupied], aux]), log_prior


def _moved_rows(state: GibbsState, movable: Tensor, position: Tensor, yaw: Tensor):
    """The tables with the rows of ``movable`` recomputed at their new placements."""
    problem = state.problem
    table, type_tables = state.log_psi, state.type_tables
    if _tableless(state):
        return None, None
    if type_tables is None:
        return table.index_copy(0, movable, log_psi_table(
            position[movable], yaw[movable], problem.reference, problem.human_yaw,
            state.theta, types=state.omega[movable])), None
    type_tables = type_tables.clone()
    type_tables[:, movable] = log_psi_table(position[movable], yaw[movable], problem.reference,
                                            problem.human_yaw, state.theta).permute(2, 0, 1)
    return table, type_tables


def _placement_log_weights(state: GibbsState, objects: Tensor) -> Tensor:
    """log psi_{omega_i}(y, h_{z_i}) of ``objects`` ``(n,)`` at each of their candidate
    placements, ``-inf`` where a candidate is not valid. Returns ``(n, P)``."""
    placements, problem = state.problem.placements, state.problem
    objects = objects.reshape(-1)
    candidate = state.h[state.z[objects]][:, None]
    features = relative_features(placements.position[objects], placements.yaw[objects],
                                 problem.reference[candidate], problem.human_yaw[candidate])
    log_w = affordance_log_density(features, state.theta, types=state.omega[objects][:, None])
    return log_w.masked_fill(~placements.valid[objects], -math.inf)


def _random_valid(valid: Tensor, generator: torch.Generator) -> Tensor:
    """A uniform random valid column per row of ``valid`` ``(N, P)`` (0 for empty rows)."""
    logits = torch.where(valid, 0.0, -math.inf)
    logits[~valid.any(1)] = 0.0
    return sample_rows(logits, generator)


def _placed(placements: Placements, y: Tensor, obj_position: Tensor, obj_yaw: Tensor):
    rows = torch.nonzero(placements.movable).squeeze(1)
    position, yaw = obj_position.clone(), obj_yaw.clone()
    position[rows] = placements.position[rows, y[rows]].to(position.dtype)
    yaw[rows] = placements.yaw[rows, y[rows]].to(yaw.dtype)
    return position, yaw


# ------------------------------------------------------------------------------ sweeps
UPDATES: dict[str, Callable[[GibbsState, torch.Generator], tuple[GibbsState, dict]]] = {
    "z": update_z, "h": update_h, "omega": update_omega, "theta": update_theta, "y": update_y,
    "zy": update_zy,
}


def resolve_updates(phase: tuple[str, str] | Sequence[str]) -> tuple[str, ...]:
    """Update names for a phase key of :data:`PHASES` or an explicit list of names."""
    names = PHASES.get(tuple(phase), tuple(phase)) if phase else ()
    unknown = [name for name in names if name not in UPDATES]
    if unknown or not names:
        raise ValueError(f"unknown phase or updates {phase!r}: use a key of PHASES "
                         f"{sorted(PHASES)} or names from {sorted(UPDATES)}")
    return names


def sweep(state: GibbsState, generator: torch.Generator,
          updates: Sequence[str] = ("z", "h", "omega")) -> tuple[GibbsState, dict]:
    """Apply the named updates in order; ``info`` merges theirs and adds the log joint."""
    info: dict = {}
    for name in updates:
        state, step = UPDATES[name](state, generator)
        info.update(step)
    info["num_humans"], info["num_types"] = state.num_humans, state.num_types
    info["log_joint"] = float(log_joint(state))
    return state, info


def log_joint(state: GibbsState) -> Tensor:
    """The Pyro model's log joint of the state, from the statistics.

    EPPF(z) - N log C + [omega prior] + sum log B_psi(Theta) + sum_i log psi[i, h_{z_i}];
    the omega prior is the EPPF (``"dp"``), the Dirichlet-categorical (``"types"``) or
    absent (``"fixed"``). The z prior follows ``human_prior`` (the Dirichlet-categorical
    and K log C for ``"fixed"``, none for ``"per_object"``; ``"none"`` has no humans and no
    psi). psi_oo factors (arrangement) are not included.
    """
    problem = state.problem
    dtype = state.theta.dtype
    total = _log_human_prior(state)
    if problem.omega_mode == "dp":
        total = total + log_eppf(state.type_counts, torch.as_tensor(
            problem.alpha_psi, dtype=dtype, device=problem.device))
    elif problem.omega_mode == "types":
        total = total + log_dirichlet_categorical(state.type_counts,
                                                  _type_concentration(state).to(dtype))
    total = total + state.theta_log_prior
    if problem.human_prior == "none":
        return total
    return total + _psi_at_humans(state).sum()


def _log_human_prior(state: GibbsState) -> Tensor:
    """log p(z) + sum over human slots of log B_h(h_k), by ``human_prior``."""
    problem, counts = state.problem, state.human_counts
    alpha = torch.as_tensor(problem.alpha_h, dtype=state.theta.dtype, device=problem.device)
    log_b_h = -math.log(problem.num_candidates)
    if problem.human_prior == "dp":
        return log_eppf(counts, alpha) + state.num_objects * log_b_h
    if problem.human_prior == "fixed":
        k = problem.num_humans
        return log_dirichlet_categorical(counts, alpha.expand(k) / k) + k * log_b_h
    if problem.human_prior == "per_object":
        return alpha.new_tensor(state.num_objects * log_b_h)
    return alpha.new_zeros(())


def _long(values: np.ndarray, problem: GibbsProblem) -> Tensor:
    return torch.as_tensor(values, dtype=torch.long, device=problem.device)

