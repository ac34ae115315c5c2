"""Stock Pyro inference on the arrangement testing phase: SVI (``TraceEnum_ELBO``) and NUTS.

The custom kernels (:mod:`ilcrf_pyro.inference.gibbs`) sample the exact model of
:func:`~ilcrf_pyro.model.ilcrf_model` in the arrangement testing phase (z, h and y
sampled; omega the class; Theta the learned one). This module runs the same phase
with Pyro's own engines, so that users can compare them (``engine = "svi"`` or
``"nuts"`` in a ``models/`` file, ``experiments/engines.py``).

What the stock engines can and cannot express
---------------------------------------------
* **z** (which human uses object i) is discrete with finite support once the DP is
  truncated: both engines *enumerate it out* (``TraceEnum_ELBO`` for SVI, NUTS's
  built-in enumeration), exactly, in parallel over the objects' plate.
* **The DP** becomes truncated stick breaking with ``truncation`` = K slots:
  ``beta_k ~ Beta(1, alpha_h)``, ``pi_k = beta_k prod_{j<k} (1 - beta_j)``, the last
  stick taking the rest (:meth:`~ilcrf_pyro.human_priors.HumanPrior.truncated_slots`).
  FLCRF's fixed K slots are ``pi ~ Dirichlet(alpha_h / K)``, one human per object
  (ILCRF-NSH) has no z, and without humans there is neither.
* **h and y cannot be expressed as in the model.** Each is an index into a finite
  candidate set (C human configurations, P_i placements), but enumerating them is
  exponential: the objects sharing a human couple the K indices h (C^K joint states),
  and psi_oo couples every pair of placements (prod_i P_i). NUTS needs continuous
  sites, and SVI would need score-function gradients over thousands of categories.
  What is done instead: each becomes a continuous point (``human``: torso position
  and yaw, ``(K, 4)``; ``y``: box centre and yaw, ``(N_new, 4)``) whose prior is the
  *candidate set smoothed by a kernel*: ``B_h`` and the placement prior psi_o are
  replaced by mixtures, over the same candidates with the same weights, of an
  isotropic Gaussian of standard deviation ``bandwidth`` (metres) in position and a
  von Mises of concentration :data:`YAW_KAPPA` in yaw (:func:`smoothed_log_prior`).
  As ``bandwidth`` shrinks this tends to the model's discrete prior; the candidate
  sets, the learned Theta, psi_ho and psi_oo are the Gibbs chain's own.
* **The answer** is read as the Gibbs engine's is: every posterior draw of y (NUTS
  samples, or draws from the SVI guide) is snapped to its nearest valid candidate
  (:func:`snap`), giving a density over the candidates whose neighbourhood mode is the
  placement. It is always a valid placement.

Randomness and global state: the engines draw from Pyro's global RNG, seeded with
``pyro.set_rng_seed(seed)`` at the start (the initial humans and placements come from a
``torch.Generator`` with the same seed), so a result is a function of its arguments.
They leave the caller's state as they found it (:func:`_own_state`): the global RNG
states (torch, numpy, random) are restored afterwards, and SVI's parameters live in a
scope of the param store of their own, so a notebook's parameters survive a run.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pyro
import pyro.distributions as dist
import torch
from pyro import poutine
from pyro.distributions import constraints
from pyro.infer import MCMC, NUTS, SVI, Trace_ELBO, TraceEnum_ELBO
from pyro.infer.autoguide import AutoNormal
from pyro.infer.autoguide.initialization import init_to_value
from pyro.ops.indexing import Vindex
from torch import Tensor

from ilcrf_pyro.affordances import (
    DEFAULT_DENSITY,
    AffordanceParams,
    affordance_log_density,
    relative_features,
)
from ilcrf_pyro.human_priors import HumanPrior
from ilcrf_pyro.model import ObjectPotentials, object_log_potential

#: The stock engines.
STOCK_ENGINES = ("svi", "nuts")
#: Concentration of the von Mises yaw kernel of the smoothed priors (the candidates'
#: yaws are 2 pi / num_yaws apart; at kappa 4, 0.8 % of a kernel's mass lies beyond
#: +-90 degrees, so yaws 90 degrees apart stay distinct modes).
YAW_KAPPA = 4.0


@dataclass(frozen=True, eq=False)
class StockProblem:
    """The arrangement testing phase of one room, as the stock engines see it.

    Attributes:
        human_points: ``(C, 4)`` the human candidates: torso (reference joint)
            position and yaw.
        position: ``(N, 3)``, yaw: ``(N,)``: the nodes; rows of movable objects are
            placeholders (their placement is the site ``y``).
        omega: ``(N,)`` long, each node's affordance type (its class).
        theta: the learned Theta of the types.
        candidates: ``(N, P, 4)`` candidate placements (box centre and yaw), padded.
        log_prior: ``(N, P)`` psi_o of each candidate, ``-inf`` where not valid.
        movable: ``(N,)`` bool, the objects to place.
        humans: the human prior (:mod:`ilcrf_pyro.human_priors`).
        num_slots: K, the human slots (:meth:`~ilcrf_pyro.human_priors.HumanPrior.
            truncated_slots`: the truncation, FLCRF's K, N for one human per object).
        object_potentials: psi_oo over the nodes, ``(N, 3), (N,) ->`` a scalar or an
            ``(N, N)`` matrix (its strict upper triangle), the Pyro model's hook; or None.
        bandwidth: ``(human, placement)`` kernel standard deviations, metres.
        affordance_density: the form of psi_ho (:mod:`ilcrf_pyro.affordances`).
        human_log_base: ``(C,)`` log B_h of the human candidates
            (:meth:`~ilcrf_pyro.humans.HumanCandidates.log_base`); None: uniform.
    """

    human_points: Tensor
    position: Tensor
    yaw: Tensor
    omega: Tensor
    theta: AffordanceParams
    candidates: Tensor
    log_prior: Tensor
    movable: Tensor
    humans: HumanPrior
    num_slots: int
    object_potentials: ObjectPotentials | None
    bandwidth: tuple[float, float]
    affordance_density: str = DEFAULT_DENSITY
    human_log_base: Tensor | None = None

    @property
    def base_log_weights(self) -> Tensor:
        """``(C,)`` log B_h of the candidates (uniform where :attr:`human_log_base` is None)."""
        if self.human_log_base is None:
            count = len(self.human_points)
            return self.human_points.new_full((count,), -math.log(count))
        return self.human_log_base.to(self.human_points)

    @property
    def has_humans(self) -> bool:
        return self.humans.has_humans

    @property
    def enumerates_z(self) -> bool:
        """The model has the site z (to enumerate): humans shared by objects."""
        return self.humans.resamples_assignments


def smoothed_log_prior(points: Tensor, centres: Tensor, log_weights: Tensor,
                       bandwidth: float, kappa: float = YAW_KAPPA) -> Tensor:
    """Log density of points under a kernel mixture over candidates (module docstring).

    Args:
        points: ``(..., S, 4)`` positions and yaws.
        centres: ``(S, P, 4)`` or ``(P, 4)`` the candidates of each of the S rows.
        log_weights: ``(S, P)`` or ``(P,)`` normalised log weights (``-inf``: no candidate).
        bandwidth: the Gaussian's standard deviation (m); kappa: the von Mises'.

    Returns:
        ``(..., S)``: ``log sum_p w_p N(x; c_p, bandwidth^2 I_3) VonMises(yaw; c_p, kappa)``.
    """
    log_normaliser = (3.0 * math.log(bandwidth * math.sqrt(2.0 * math.pi))
                      + math.log(2.0 * math.pi * float(torch.special.i0(
                          torch.tensor(kappa, dtype=torch.float64)))))
    log_kernel = _unnormalised_log_kernel(points, centres, bandwidth, kappa) - log_normaliser
    return torch.logsumexp(log_kernel + log_weights, -1)


def _unnormalised_log_kernel(points: Tensor, centres: Tensor, bandwidth: float,
                             kappa: float) -> Tensor:
    """``(..., S, P)``: ``-|x - c_p|^2 / (2 bandwidth^2) + kappa cos(yaw - yaw_p)`` of points
    ``(..., S, 4)`` against centres ``(S, P, 4)`` or ``(P, 4)``."""
    delta = points[..., None, :3] - centres[..., :3]
    return (-0.5 * (delta * delta).sum(-1) / bandwidth ** 2
            + kappa * torch.cos(points[..., None, 3] - centres[..., 3]))


def stick_breaking(beta: Tensor) -> Tensor:
    """``(K,)`` weights from ``(K - 1,)`` sticks: ``pi_k = beta_k prod_{j<k}(1 - beta_j)``."""
    rest = torch.cumprod(1.0 - beta, -1)
    return torch.cat([beta, beta.new_ones(1)]) * torch.cat([beta.new_ones(1), rest])


def stock_model(problem: StockProblem) -> None:
    """The arrangement testing phase with smoothed h and y priors (module docstring).

    Sites: ``beta`` ``(K - 1,)`` (DP) or ``pi`` ``(K,)`` (fixed K); ``human`` ``(K, 4)``
    in plate ``humans`` with the factor ``B_h``; ``y`` ``(N_new, 4)`` in plate
    ``movable`` with the factor ``psi_o``; ``z`` ``(N,)`` in plate ``objects``
    (enumerated) with the factor ``psi_ho``; the factor ``psi_oo``.
    """
    index = problem.movable.nonzero().squeeze(1)
    with pyro.plate("movable", len(index)):
        place = pyro.sample("y", dist.ImproperUniform(constraints.real_vector, (len(index),),
                                                      (4,)))
        bandwidth = problem.bandwidth[1]
        pyro.factor("psi_o", smoothed_log_prior(place, problem.candidates[index],
                                                problem.log_prior[index], bandwidth))
    position = problem.position.index_put((index,), place[:, :3])
    yaw = problem.yaw.index_put((index,), place[:, 3])
    if problem.has_humans:
        _humans_and_z(problem, position, yaw)
    if problem.object_potentials is not None:
        pyro.factor("psi_oo", object_log_potential(problem.object_potentials, position, yaw))


def _humans_and_z(problem: StockProblem, position: Tensor, yaw: Tensor) -> None:
    """The human slots, their smoothed B_h, and psi_ho with z enumerated out."""
    slots, num_objects, humans = problem.num_slots, position.shape[0], problem.humans
    if humans.resamples_assignments:
        alpha = torch.tensor(humans.alpha, dtype=position.dtype, device=position.device)
        if humans.opens_slots:  # the DP, truncated
            beta = pyro.sample("beta", dist.Beta(torch.ones_like(alpha), alpha)
                               .expand([slots - 1]).to_event(1))
            weights = stick_breaking(beta)
        else:
            weights = pyro.sample("pi", dist.Dirichlet(alpha.expand(slots) / slots))
    with pyro.plate("humans", slots):
        human = pyro.sample("human", dist.ImproperUniform(constraints.real_vector, (slots,),
                                                          (4,)))
        pyro.factor("B_h", smoothed_log_prior(human[..., None, :], problem.human_points,
                                              problem.base_log_weights,
                                              problem.bandwidth[0])[..., 0])
    features = relative_features(position[:, None], yaw[:, None], human[None, :, :3],
                                 human[None, :, 3])
    table = affordance_log_density(features, problem.theta, types=problem.omega[:, None],
                                   density=problem.affordance_density)
    objects = torch.arange(num_objects, device=position.device)
    with pyro.plate("objects", num_objects):
        if not humans.resamples_assignments:
            pyro.factor("psi_ho", table[objects, objects])
            return
        z = pyro.sample("z", dist.Categorical(weights), infer={"enumerate": "parallel"})
        pyro.factor("psi_ho", Vindex(table)[objects, z])


def initial_values(problem: StockProblem, generator: torch.Generator) -> dict[str, Tensor]:
    """A starting point like the Gibbs chain's: humans at random candidates drawn from B_h,
    objects at random valid candidates (by psi_o), equal stick weights.

    ``generator`` is a CPU ``torch.Generator``; the values are on the problem's device.
    """
    dtype = problem.position.dtype
    index = problem.movable.nonzero().squeeze(1)
    device = problem.position.device
    weights = problem.log_prior[index].exp().cpu()  # the generator is a CPU one
    chosen = torch.multinomial(weights, 1, generator=generator).squeeze(1).to(device)
    values = {"y": problem.candidates[index, chosen]}
    if problem.has_humans:
        if problem.human_log_base is None:
            humans = torch.randint(len(problem.human_points), (problem.num_slots,),
                                   generator=generator)
        else:
            humans = torch.multinomial(problem.human_log_base.to("cpu", torch.float64).exp(),
                                       problem.num_slots, replacement=True, generator=generator)
        humans = humans.to(device)
        values["human"] = problem.human_points[humans]
        slots = problem.num_slots
        if problem.humans.opens_slots:  # equal weights: beta_k = 1 / (K - k)
            values["beta"] = 1.0 / torch.arange(slots, 1, -1, dtype=dtype, device=device)
        elif problem.humans.resamples_assignments:
            values["pi"] = torch.full((slots,), 1.0 / slots, dtype=dtype, device=device)
    return values


def snap(problem: StockProblem, draws: Tensor) -> Tensor:
    """``(S, N_new)`` nearest valid candidate of each draw ``(S, N_new, 4)`` of y.

    "Nearest" is the smoothed prior's kernel: the candidate with the highest
    Gaussian-times-von-Mises log kernel (the same one the prior is built from).
    """
    index = problem.movable.nonzero().squeeze(1)
    centres, valid = problem.candidates[index], torch.isfinite(problem.log_prior[index])
    score = _unnormalised_log_kernel(draws, centres, problem.bandwidth[1], YAW_KAPPA)
    return score.masked_fill(~valid, -math.inf).argmax(-1)


@contextmanager
def _own_state(seed: int) -> Iterator[None]:
    """Seed Pyro's global RNG and open an empty param-store scope; on exit restore the
    caller's RNG states and parameters (module docstring)."""
    rng = pyro.util.get_rng_state()
    try:
        with pyro.get_param_store().scope():
            pyro.set_rng_seed(seed)
            yield
    finally:
        pyro.util.set_rng_state(rng)


def run_svi(problem: StockProblem, *, num_steps: int, seed: int = 0,
            learning_rate: float = 0.02, num_draws: int = 64,
            on_step: Callable[[], object] | None = None) -> dict:
    """SVI with ``TraceEnum_ELBO`` (z enumerated) and an ``AutoNormal`` guide for the rest
    (``Trace_ELBO`` where the human prior has no z: per-object humans or none).

    Args:
        num_steps: Adam steps; learning_rate: Adam's initial step size, decayed
            geometrically to a tenth of it at the last step (``ClippedAdam``).
        num_draws: guide draws of y for the answer's density.
        on_step: called after each step (e.g. a progress bar's ``update``).

    Returns:
        ``{"draws": (num_draws, N_new, 4) guide draws of y, "candidates": (num_draws,
        N_new) long, their snapped candidates, "loss": [negative ELBO per step]}``.
    """
    with _own_state(seed):
        return _svi(problem, num_steps, seed, learning_rate, num_draws, on_step)


def _svi(problem: StockProblem, num_steps: int, seed: int, learning_rate: float,
         num_draws: int, on_step: Callable[[], object] | None) -> dict:
    generator = torch.Generator().manual_seed(seed)
    init = initial_values(problem, generator)
    guide = AutoNormal(poutine.block(stock_model, hide=["z"]),
                       init_loc_fn=init_to_value(values=init), init_scale=0.05)
    decay = 0.1 ** (1.0 / max(num_steps, 1))  # the step size falls 10x over the run
    svi = SVI(stock_model, guide, pyro.optim.ClippedAdam({"lr": learning_rate, "lrd": decay}),
              TraceEnum_ELBO(max_plate_nesting=1) if problem.enumerates_z else Trace_ELBO())
    losses = []
    for _ in range(num_steps):
        losses.append(float(svi.step(problem)))
        if on_step is not None:
            on_step()
    with torch.no_grad(), pyro.plate("draws", num_draws, dim=-2):
        draws = guide(problem)["y"].reshape(num_draws, -1, 4)
    return {"draws": draws, "candidates": snap(problem, draws), "loss": losses}


def run_nuts(problem: StockProblem, *, num_samples: int, warmup_steps: int, seed: int = 0,
             max_tree_depth: int = 6, on_step: Callable[[], object] | None = None) -> dict:
    """NUTS on the continuous sites, z enumerated out by Pyro; ``on_step`` is called after
    each warm-up and sampling iteration (e.g. a progress bar's ``update``).

    Returns:
        ``{"draws": (num_samples, N_new, 4) samples of y, "candidates": (num_samples,
        N_new) long, their snapped candidates, "diverging": int, "acceptance": float}``
        (the last two from the NUTS kernel's diagnostics).
    """
    with _own_state(seed):
        return _nuts(problem, num_samples, warmup_steps, seed, max_tree_depth, on_step)


def _nuts(problem: StockProblem, num_samples: int, warmup_steps: int, seed: int,
          max_tree_depth: int, on_step: Callable[[], object] | None) -> dict:
    generator = torch.Generator().manual_seed(seed)
    kernel = NUTS(stock_model, max_plate_nesting=1, max_tree_depth=max_tree_depth,
                  init_strategy=init_to_value(values=initial_values(problem, generator)))
    diagnostics = {"divergences": [], "acceptance rate": float("nan")}

    def keep_diagnostics(kernel, _samples, stage, _i) -> None:  # MCMC's own needs >= 4 samples
        if stage == "Sample":
            diagnostics.update(kernel.diagnostics())
        if on_step is not None:
            on_step()

    mcmc = MCMC(kernel, num_samples=num_samples, warmup_steps=warmup_steps,
                disable_progbar=True, hook_fn=keep_diagnostics)
    mcmc.run(problem)
    draws = mcmc.get_samples()["y"]
    return {"draws": draws, "candidates": snap(problem, draws),
            "diverging": len(diagnostics["divergences"]),
            "acceptance": float(diagnostics["acceptance rate"])}


__all__ = ["STOCK_ENGINES", "YAW_KAPPA", "StockProblem", "initial_values", "run_nuts",
           "run_svi", "smoothed_log_prior", "snap", "stick_breaking", "stock_model"]
