"""A Gibbs chain: its start, its sweep, its log joint, and the one driver every loop uses.

* :data:`PHASES`: which variables each phase samples (the notes' Table 1);
  :func:`resolve_updates` turns a phase key or a list of update names into the names.
* :func:`init_state`: a starting state (each object with its own human at a random
  candidate, placements at random valid candidates) with its tables.
* :func:`sweep`: the named updates in order (:data:`~ilcrf_pyro.inference.updates.UPDATES`),
  reported as a :class:`~ilcrf_pyro.inference.problem.SweepInfo` with the log joint.
* :func:`log_joint`: the log joint of a state in the Pyro model's terms
  (:func:`ilcrf_pyro.model.log_joint_direct` of :meth:`GibbsState.to_model_state`),
  from the statistics.
* :class:`Chain`: a running chain (state, generator, updates). Arrangement
  (Algorithm 2), learning (Section 4.4), Algorithm 1, the diagnostics and the Pyro
  kernel :class:`~ilcrf_pyro.inference.mcmc.ILCRFGibbs` all advance their chains through
  it; :meth:`Chain.run` yields each sweep's info, optionally behind a progress bar.
* :class:`ChainSetup`: everything a chain needs but its seed; :meth:`ChainSetup.start`
  seeds a generator and returns the :class:`Chain` (Algorithm 1 and the diagnostics start
  theirs this way, so a chain is a function of its setup and its seed).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor
from tqdm.auto import tqdm

from ilcrf_pyro.affordances import AffordanceParams
from ilcrf_pyro.inference.problem import (
    GibbsProblem,
    GibbsState,
    Placements,
    SweepInfo,
    theta_log_prior,
)
from ilcrf_pyro.inference.sampling import random_valid
from ilcrf_pyro.inference.tables import build_tables, psi_at_humans
from ilcrf_pyro.inference.updates import UPDATES, type_concentration
from ilcrf_pyro.model import log_dirichlet_categorical, log_eppf
from ilcrf_pyro.sharing import sharing_log_factor

#: Which variables each phase samples (the notes' Table 1); ``theta`` is a MAP step.
PHASES: dict[tuple[str, str], tuple[str, ...]] = {
    ("labeling", "training"): ("z", "h", "theta"),
    ("labeling", "testing"): ("z", "h", "omega"),
    ("arrangement", "training"): ("z", "h", "theta"),
    ("arrangement", "testing"): ("z", "h", "zy"),
}


def resolve_updates(phase: tuple[str, str] | Sequence[str]) -> tuple[str, ...]:
    """Update names for a phase key of :data:`PHASES` or an explicit list of names."""
    names = PHASES.get(tuple(phase), tuple(phase)) if phase else ()
    unknown = [name for name in names if name not in UPDATES]
    if unknown or not names:
        raise ValueError(f"unknown phase or updates {phase!r}: use a key of PHASES "
                         f"{sorted(PHASES)} or names from {sorted(UPDATES)}")
    return names


def init_state(problem: GibbsProblem, obj_position: Tensor, obj_yaw: Tensor, theta:
               AffordanceParams, omega: Tensor, generator: torch.Generator, *,
               z: Tensor | None = None, y: Tensor | None = None) -> GibbsState:
    """A starting state: the human prior's starting z (unless ``z``), every human slot at a
    random candidate, movable objects at random valid placements (unless ``y``).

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
    if problem.sharing is not None and problem.sharing.shape[0] != theta.num_types:
        raise ValueError(f"init_state: sharing is {tuple(problem.sharing.shape)}, theta has "
                         f"{theta.num_types} types (one row and column per type)")
    device, humans = problem.device, problem.humans
    slots = humans.num_slots(n)
    z = humans.initial_assignment(n, generator, device) if z is None else z.to(device)
    humans.check_assignment(z, n)
    h = problem.candidates.draw((slots,), generator)
    placements = problem.placements
    if placements is not None:
        if y is None:
            y = random_valid(placements.valid, generator)
        obj_position, obj_yaw = _placed(placements, y, obj_position, obj_yaw)
    table, type_tables = build_tables(problem, obj_position, obj_yaw, theta, omega)
    return GibbsState(problem, obj_position, obj_yaw, z, h, omega, theta,
                      torch.bincount(z, minlength=slots), torch.bincount(omega,
                                                                    minlength=theta.num_types),
                      table, y, type_tables, theta_log_prior(problem, theta))


def _placed(placements: Placements, y: Tensor, obj_position: Tensor, obj_yaw: Tensor):
    rows = torch.nonzero(placements.movable).squeeze(1)
    position, yaw = obj_position.clone(), obj_yaw.clone()
    position[rows] = placements.position[rows, y[rows]].to(position.dtype)
    yaw[rows] = placements.yaw[rows, y[rows]].to(yaw.dtype)
    return position, yaw


def sweep(state: GibbsState, generator: torch.Generator,
          updates: Sequence[str] = ("z", "h", "omega")) -> tuple[GibbsState, SweepInfo]:
    """Apply the named updates in order; the info merges what they reported and adds the
    state's humans, types and log joint."""
    num_changed = placement_density = None
    for name in updates:
        state, step = UPDATES[name](state, generator)
        if step.num_changed is not None:
            num_changed = step.num_changed
        if step.placement_density is not None:
            placement_density = step.placement_density
    return state, SweepInfo(state.num_humans, state.num_types, float(log_joint(state)),
                            num_changed, placement_density)


def log_joint(state: GibbsState) -> Tensor:
    """The Pyro model's log joint of the state, from the statistics.

    The human prior's log p(z) (:meth:`~ilcrf_pyro.human_priors.HumanPrior.log_prior`;
    the EPPF for the DP) + sum over the human slots of log B_h(h_k) (-log C each for a
    uniform B_h) + [omega prior] + sum log
    B_psi(Theta) + sum_i log psi[i, h_{z_i}]; the omega prior is the EPPF (``"dp"``),
    the Dirichlet-categorical (``"types"``) or absent (``"fixed"``); with
    ``problem.sharing``, the pairwise factor on z
    (:func:`~ilcrf_pyro.sharing.sharing_log_factor`). Without humans there is no psi
    term. psi_oo factors (arrangement) are not included.
    """
    problem = state.problem
    dtype = state.theta.dtype
    humans = problem.humans
    total = humans.log_prior(state.human_counts, state.num_objects, dtype)
    if problem.sharing is not None:
        total = total + sharing_log_factor(state.z, state.omega, problem.sharing).to(dtype)
    if humans.has_humans:
        total = total + (state.h.numel() * -math.log(problem.num_candidates)
                         if problem.log_base is None
                         else problem.log_base[state.h].to(dtype).sum())
    if problem.omega_mode == "dp":
        total = total + log_eppf(state.type_counts, torch.as_tensor(
            problem.alpha_psi, dtype=dtype, device=problem.device))
    elif problem.omega_mode == "types":
        total = total + log_dirichlet_categorical(state.type_counts,
                                                  type_concentration(state).to(dtype))
    total = total + state.theta_log_prior
    if not humans.has_humans:
        return total
    return total + psi_at_humans(state).sum()


class Chain:
    """A running Gibbs chain: its current state, the generator that drives it and the
    updates of a sweep.

    Args:
        state: the start (:func:`init_state`).
        generator: the chain's ``torch.Generator`` (several chains may share one; they then
            draw from it in the order they are advanced).
        updates: a phase key of :data:`PHASES` or update names.

    ``chain.state`` is always the latest state; ``chain.run(n)`` yields the
    :class:`~ilcrf_pyro.inference.problem.SweepInfo` of each of n sweeps.
    """

    def __init__(self, state: GibbsState, generator: torch.Generator,
                 updates: tuple[str, str] | Sequence[str] = ("z", "h", "omega")):
        self.state = state
        self.generator = generator
        self.updates = resolve_updates(updates)

    def step(self) -> SweepInfo:
        """One sweep; returns its info."""
        self.state, info = sweep(self.state, self.generator, self.updates)
        return info

    def run(self, num_sweeps: int, *, progress: bool = False,
            description: str = "sweeps") -> Iterator[SweepInfo]:
        """Yield the info of each of ``num_sweeps`` sweeps (``chain.state`` is the state
        after it); ``progress``: a tqdm bar with the log joint and the number of humans."""
        bar = tqdm(total=num_sweeps, desc=description, disable=not progress, leave=False)
        try:
            for _ in range(num_sweeps):
                info = self.step()
                if progress:
                    bar.set_postfix(log_joint=f"{info.log_joint:.1f}", humans=info.num_humans,
                                    refresh=False)
                    bar.update()
                yield info
        finally:
            bar.close()

    def advance(self, num_sweeps: int) -> GibbsState:
        """Run ``num_sweeps`` sweeps; return the state after them."""
        for _ in range(num_sweeps):
            self.step()
        return self.state


@dataclass(frozen=True, eq=False)
class ChainSetup:
    """Everything one chain needs but its seed.

    Attributes:
        problem: the scene's :class:`~ilcrf_pyro.inference.problem.GibbsProblem`.
        obj_position: ``(N, 3)``; obj_yaw: ``(N,)``; theta: ``(S, 8)``; omega: ``(N,)``:
            the arguments of :func:`init_state`.
        updates: the sweep's update names (or a phase key of :data:`PHASES`).
        random_start: draw z uniform in 0..N-1 and omega uniform over the S types before
            :func:`init_state` (labeling testing, Algorithm 1 step 1); else
            :func:`init_state`'s start (the prior's z; placements uniform).
    """

    problem: GibbsProblem
    obj_position: Tensor
    obj_yaw: Tensor
    theta: AffordanceParams
    omega: Tensor
    updates: Sequence[str] | tuple[str, str] = ("z", "h", "omega")
    random_start: bool = False

    def start(self, seed: int) -> Chain:
        """The chain from a fresh start, every draw from a generator seeded with ``seed``."""
        device = self.problem.device
        generator = torch.Generator(device=device).manual_seed(seed)
        n = self.obj_position.shape[0]
        omega, z = self.omega, None
        if self.random_start:
            z = torch.randint(n, (n,), generator=generator, device=device)
            omega = torch.randint(self.theta.num_types, (n,), generator=generator, device=device)
        state = init_state(self.problem, self.obj_position, self.obj_yaw, self.theta, omega,
                           generator, z=z)
        return Chain(state, generator, self.updates)


__all__ = ["PHASES", "Chain", "ChainSetup", "init_state", "log_joint", "resolve_updates",
           "sweep"]
