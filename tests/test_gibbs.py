"""Verification of the Gibbs kernels against exact answers.

1. Every conditional equals the difference of the Pyro model's log joint (a
   ``poutine.trace`` of the conditioned model) between the states it compares.
2. Exact enumeration on tiny scenes: the chain's frequencies of the partition, of
   the humans and of omega match the exact posterior (total variation < 0.03).
3. A Geweke joint-distribution test of the z + h + y sweep.
4. Determinism, the Pyro MCMC driver, and clear errors for bad input.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import Counter

import numpy as np
import pytest
import torch
from pyro.infer import MCMC

from ilcrf_pyro import inference
from ilcrf_pyro.affordances import (
    LOG_BACKGROUND,
    AffordanceParams,
    AffordancePrior,
    affordance_log_density,
    log_psi_table,
)
from ilcrf_pyro.human_priors import DirichletProcess
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.inference import (
    GibbsProblem,
    Placements,
    expected_human_features,
    human_features,
    init_state,
    map_theta,
    omega_conditional,
    resolve_updates,
    sweep,
    update_h,
    update_omega,
    update_theta,
    update_y,
    update_z,
)
from ilcrf_pyro.inference.mcmc import ILCRFGibbs
from ilcrf_pyro.inference.sampling import alg8_log_weights
from ilcrf_pyro.inference.tables import object_table
from ilcrf_pyro.inference.updates import type_concentration
from ilcrf_pyro.model import (
    ILCRFState,
    canonicalize,
    log_dirichlet_categorical,
    log_eppf,
    log_joint,
)

DT = torch.float64
PRIOR = AffordancePrior(dtype=DT)


def make_candidates(num: int, seed: int) -> HumanCandidates:
    rng = np.random.default_rng(seed)
    return HumanCandidates.from_tensors(
        rng.uniform(0, 3, (num, 2)), np.zeros(num) + rng.choice([0.0, 0.45], num),
        rng.uniform(-math.pi, math.pi, num), rng.integers(0, 6, num), dtype=DT)


def make_objects(num: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(seed + 100)
    position = np.column_stack([rng.uniform(0, 3, (num, 2)), rng.uniform(0.4, 1.0, num)])
    return torch.tensor(position, dtype=DT), torch.tensor(rng.uniform(-3, 3, num), dtype=DT)


def sharp_theta(num_types: int) -> AffordanceParams:
    """Affordances that discriminate between candidates (so posteriors are not flat)."""
    return AffordanceParams.from_constrained(
        mu_d=torch.linspace(-0.2, 0.6, num_types), sigma_d=0.35,
        mu_r=torch.linspace(-1.0, 1.0, num_types), kappa_r=1.5,
        mu_o=torch.linspace(2.0, -2.0, num_types), kappa_o=0.8, mu_v=0.0, sigma_v=0.6, dtype=DT)


def model_kwargs(problem: GibbsProblem, omega_mode: str, num_types: int) -> dict:
    kwargs = dict(alpha_h=problem.humans.alpha, alpha_psi=problem.alpha_psi, prior=PRIOR,
                  affordance_density=problem.affordance_density)
    if omega_mode == "fixed":
        kwargs["omega_fixed"] = True
    if omega_mode == "types":
        kwargs["type_concentration"] = torch.full((num_types,), problem.alpha_psi / num_types,
                                                  dtype=DT)
    if problem.sharing is not None:
        kwargs["sharing"] = problem.sharing
    return kwargs


def trace_log_joint(state_like: ILCRFState, position, yaw, problem, omega_mode):
    kwargs = model_kwargs(problem, omega_mode, state_like.theta.num_types)
    return float(log_joint(state_like.canonical(omega_fixed=omega_mode != "dp"), position, yaw,
                           problem.candidates, **kwargs))


def with_base(candidates: HumanCandidates, base) -> HumanCandidates:
    """``candidates`` under B_h ``base``: None (uniform), a sitting share (a float) or
    weights (a tensor)."""
    if isinstance(base, torch.Tensor):
        return dataclasses.replace(candidates, weights=base.to(candidates.xy.dtype))
    return candidates.with_sitting_share(base)


def random_state(seed: int, omega_mode: str, num_objects: int = 5, num_candidates: int = 7,
                 sweeps: int = 3, density: str = "location", base=None,
                 sharing: torch.Tensor | None = None):
    generator = torch.Generator().manual_seed(seed)
    candidates = with_base(make_candidates(num_candidates, seed), base)
    position, yaw = make_objects(num_objects, seed)
    num_types = num_objects if omega_mode == "dp" else 3
    theta = PRIOR.sample(num_types, generator) if omega_mode == "dp" else sharp_theta(3)
    omega = torch.randint(num_types, (num_objects,), generator=generator)
    if omega_mode == "dp":
        omega = canonicalize(omega)[0]
    problem = GibbsProblem(candidates, prior=PRIOR, humans=DirichletProcess(0.8), alpha_psi=1.3,
                           num_aux=1, omega_mode=omega_mode, affordance_density=density,
                           sharing=sharing)
    state = init_state(problem, position, yaw, theta, omega, generator)
    updates = ("z", "h") + (("omega",) if omega_mode != "fixed" else ())
    for _ in range(sweeps):
        state, _ = sweep(state, generator, updates)
    return state, generator


# -- 1. conditionals are differences of the Pyro model's log joint ------------------------
@pytest.mark.parametrize("density", ["location", "features"])
@pytest.mark.parametrize("omega_mode", ["fixed", "types", "dp"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_log_joint_equals_pyro_trace(omega_mode, seed, density):
    state, _ = random_state(seed, omega_mode, density=density)
    assert state.problem.affordance_density == density
    model_state = ILCRFState(state.z, state.h, state.omega, state.theta)
    expected = trace_log_joint(model_state, state.obj_position, state.obj_yaw, state.problem,
                               omega_mode)
    assert float(inference.log_joint(state)) == pytest.approx(expected, abs=1e-8)


#: A B_h of one's own over make_candidates(7, ...): candidate c has weight c + 1.
WEIGHTS = torch.arange(1.0, 8.0, dtype=DT)


@pytest.mark.parametrize("base", [0.8, WEIGHTS], ids=["share", "weights"])
@pytest.mark.parametrize("omega_mode", ["fixed", "types", "dp"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_log_joint_with_sitting_share_equals_pyro_trace(omega_mode, seed, base):
    """B_h with a sitting share or with weights: the kernels' log joint is still the Pyro
    model's, and B_h enters it as log B_h of each occupied human."""
    state, _ = random_state(seed, omega_mode, base=base)
    assert not state.problem.candidates.is_uniform
    model_state = ILCRFState(state.z, state.h, state.omega, state.theta)
    expected = trace_log_joint(model_state, state.obj_position, state.obj_yaw, state.problem,
                               omega_mode)
    assert float(inference.log_joint(state)) == pytest.approx(expected, abs=1e-8)
    uniform, _ = random_state(seed, omega_mode)  # a different chain: compare the B_h terms
    moved = ILCRFState(uniform.z, uniform.h, uniform.omega, uniform.theta)
    shared = trace_log_joint(moved, uniform.obj_position, uniform.obj_yaw, state.problem,
                             omega_mode)
    flat = trace_log_joint(moved, uniform.obj_position, uniform.obj_yaw, uniform.problem,
                           omega_mode)
    log_base = state.problem.candidates.log_base()
    assert shared - flat == pytest.approx(float((log_base[uniform.h] + math.log(7)).sum()),
                                          abs=1e-8)


@pytest.mark.parametrize("omega_mode", ["fixed", "dp"])
def test_kernel_log_joint_with_factor_weights_equals_pyro_trace(omega_mode):
    """Theta with factor weights (psi^w): the kernels' tables and the Pyro model weigh the
    human-object factors alike; the weights change the psi terms only."""
    state, _ = random_state(4, omega_mode)
    weights = torch.linspace(0.0, 1.5, state.theta.num_types, dtype=DT)
    weighted = inference.with_theta(state, state.theta.with_weights(weights))
    model_state = ILCRFState(weighted.z, weighted.h, weighted.omega, weighted.theta)
    expected = trace_log_joint(model_state, state.obj_position, state.obj_yaw, state.problem,
                               omega_mode)
    assert float(inference.log_joint(weighted)) == pytest.approx(expected, abs=1e-8)
    table = state.log_psi.gather(1, state.h[state.z][:, None])[:, 0]
    psi_change = float(((weights[state.omega] - 1.0) * table).sum())
    assert float(inference.log_joint(weighted) - inference.log_joint(state)) == \
        pytest.approx(psi_change, abs=1e-8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_log_joint_with_background_shares_equals_pyro_trace(seed):
    """Theta with background shares ((1 - eps) psi + eps u): the kernels' tables and the
    Pyro model mix alike, and the change is the psi terms' only."""
    state, _ = random_state(seed, "fixed")
    shares = torch.linspace(0.0, 0.9, state.theta.num_types, dtype=DT)
    mixed = inference.with_theta(state, state.theta.with_background(shares))
    model_state = ILCRFState(mixed.z, mixed.h, mixed.omega, mixed.theta)
    expected = trace_log_joint(model_state, state.obj_position, state.obj_yaw, state.problem,
                               "fixed")
    assert float(inference.log_joint(mixed)) == pytest.approx(expected, abs=1e-8)
    table = state.log_psi.gather(1, state.h[state.z][:, None])[:, 0]
    share = shares[state.omega]
    change = torch.log((1 - share) * table.exp() + share * math.exp(LOG_BACKGROUND)) - table
    assert float(inference.log_joint(mixed) - inference.log_joint(state)) == \
        pytest.approx(float(change.sum()), abs=1e-8)


def _moved(state, i: int, slot: int, h_value: int | None = None) -> ILCRFState:
    z = state.z.clone()
    z[i] = slot
    h = state.h.clone()
    if h_value is not None:
        h[slot] = h_value
    return ILCRFState(z, h, state.omega, state.theta)


@pytest.mark.parametrize("density", ["location", "features"])
@pytest.mark.parametrize("omega_mode", ["fixed", "dp"])
@pytest.mark.parametrize("seed", range(4))
def test_z_conditional_is_the_log_joint_difference(omega_mode, seed, density):
    """Eq. 13 with m = 1: the weights of moving object i equal log joint differences."""
    state, generator = random_state(seed, omega_mode, density=density)
    problem, n = state.problem, state.num_objects
    table = state.log_psi.numpy()
    aux_value = int(torch.randint(problem.num_candidates, (), generator=generator))
    for i in range(n):
        counts = state.human_counts.numpy().copy()
        old = int(state.z[i])
        counts[old] -= 1
        free = old if counts[old] == 0 else int(np.flatnonzero(counts == 0)[0])
        aux_column = free if counts[old] == 0 else n  # a singleton's own human is the auxiliary
        columns = np.concatenate([table[:, state.h.numpy()], table[:, [aux_value]]], 1)
        slots = np.flatnonzero(counts)
        log_w = np.array(alg8_log_weights(slots.tolist(), counts.tolist(), columns[i],
                                                list(range(n)), [aux_column],
                                                math.log(problem.humans.alpha)))
        new_h = int(state.h[free]) if counts[old] == 0 else aux_value
        targets = [_moved(state, i, int(k)) for k in slots] + [_moved(state, i, free, new_h)]
        joint = np.array([trace_log_joint(t, state.obj_position, state.obj_yaw, problem,
                                          omega_mode) for t in targets])
        np.testing.assert_allclose(log_w - log_w[0], joint - joint[0], atol=1e-8)


#: A sharing affinity over random_state's three fixed types.
SHARING_3 = torch.tensor([[0.9, -1.2, 0.3], [-1.2, -0.4, 0.7], [0.3, 0.7, 0.0]], dtype=DT)


@pytest.mark.parametrize("seed", range(4))
def test_sharing_log_joint_and_z_conditional_match_the_pyro_model(seed):
    """Class-aware sharing: the kernels' log joint equals the Pyro trace with the
    ``sharing`` factor, which is the plain one plus the pairs written out, and every
    object's z weights (``z_log_weights``, what ``update_z`` draws from) are log joint
    differences of the model with the factor."""
    state, generator = random_state(seed, "fixed", num_objects=6, sharing=SHARING_3)
    problem, n = state.problem, state.num_objects
    model_state = ILCRFState(state.z, state.h, state.omega, state.theta)
    expected = trace_log_joint(model_state, state.obj_position, state.obj_yaw, problem, "fixed")
    assert float(inference.log_joint(state)) == pytest.approx(expected, abs=1e-8)
    plain = dataclasses.replace(problem, sharing=None)
    pairs = pair_sharing(state.z.tolist(), state.omega.tolist(), SHARING_3)
    assert pairs != 0.0
    assert expected - trace_log_joint(model_state, state.obj_position, state.obj_yaw, plain,
                                      "fixed") == pytest.approx(pairs, abs=1e-8)
    assert state.num_humans < n  # some objects share a human, so the factor is in play
    for i in range(n):
        aux = torch.randint(problem.num_candidates, (1,), generator=generator)
        log_w = inference.z_log_weights(state, i, aux).numpy()
        counts = state.human_counts.clone()
        old = int(state.z[i])
        counts[old] -= 1
        slots = torch.nonzero(counts).squeeze(1).tolist()
        free = old if int(counts[old]) == 0 else int(torch.nonzero(counts == 0)[0])
        new_h = int(state.h[old]) if int(counts[old]) == 0 else int(aux[0])
        targets = [_moved(state, i, k) for k in slots] + [_moved(state, i, free, new_h)]
        joint = np.array([trace_log_joint(t, state.obj_position, state.obj_yaw, problem,
                                          "fixed") for t in targets])
        np.testing.assert_allclose(log_w - log_w[0], joint - joint[0], atol=1e-8)


@pytest.mark.parametrize("sitting_share", [None, 0.8, 0.1])
@pytest.mark.parametrize("seed", range(3))
def test_h_conditional_is_the_log_joint_difference(seed, sitting_share):
    """Eq. 14: the logits of human k over all C candidates, log B_h(c) + the summed psi
    rows, are log joint differences."""
    state, _ = random_state(seed, "fixed", base=sitting_share)
    base = state.problem.candidates.log_base()
    for k in torch.nonzero(state.human_counts).squeeze(1).tolist():
        logits = state.log_psi[state.z == k].sum(0) + base
        joint = []
        for c in range(state.problem.num_candidates):
            h = state.h.clone()
            h[k] = c
            joint.append(trace_log_joint(ILCRFState(state.z, h, state.omega, state.theta),
                                         state.obj_position, state.obj_yaw, state.problem,
                                         "fixed"))
        np.testing.assert_allclose((logits - logits[0]).numpy(), np.array(joint) - joint[0],
                                   atol=1e-8)


@pytest.mark.parametrize("seed", range(3))
def test_omega_conditional_with_fixed_types_is_the_log_joint_difference(seed):
    """Eq. 15 over learned types: log(n_{-i,m} + a_m) + log psi_m, against the trace."""
    state, _ = random_state(seed, "types")
    features = human_features(state)
    slot_log_psi = affordance_log_density(features, state.theta).numpy()
    concentration = type_concentration(state).numpy()
    for i in range(state.num_objects):
        counts = state.type_counts.numpy().copy()
        counts[int(state.omega[i])] -= 1
        log_w = np.log(counts + concentration) + slot_log_psi[i]
        joint = []
        for m in range(state.theta.num_types):
            omega = state.omega.clone()
            omega[i] = m
            joint.append(trace_log_joint(ILCRFState(state.z, state.h, omega, state.theta),
                                         state.obj_position, state.obj_yaw, state.problem,
                                         "types"))
        np.testing.assert_allclose(log_w - log_w[0], np.array(joint) - joint[0], atol=1e-8)


@pytest.mark.parametrize("seed", range(3))
def test_omega_dp_conditional_is_the_log_joint_difference(seed):
    """Eq. 15 with m = 1: moving omega_i to an existing type or to a new one whose Theta is
    an auxiliary draw from B_psi changes the log joint by the kernel's weights (the
    auxiliary's own log B_psi cancels against the fresh draw's, as in Algorithm 8)."""
    state, generator = random_state(seed, "dp")
    problem, n = state.problem, state.num_objects
    features = human_features(state)
    aux = PRIOR.sample(1, generator)
    columns = torch.cat([affordance_log_density(features, state.theta),
                         affordance_log_density(features, aux)], 1).numpy()
    slots = state.theta.num_types
    for i in range(n):
        counts = state.type_counts.numpy().copy()
        old = int(state.omega[i])
        counts[old] -= 1
        free = old if counts[old] == 0 else int(np.flatnonzero(counts == 0)[0])
        aux_column = free if counts[old] == 0 else slots
        occupied = np.flatnonzero(counts)
        log_w = np.array(alg8_log_weights(occupied.tolist(), counts.tolist(), columns[i],
                                                list(range(slots)), [aux_column],
                                                math.log(problem.alpha_psi)))
        targets = []
        for k in [*occupied.tolist(), free]:
            omega, values = state.omega.clone(), state.theta.unconstrained.clone()
            omega[i] = k
            if k == free and counts[old] != 0:
                values[free] = aux.unconstrained[0]
            targets.append(ILCRFState(state.z, state.h, omega, AffordanceParams(values)))
        joint = np.array([trace_log_joint(t, state.obj_position, state.obj_yaw, problem, "dp")
                          for t in targets])
        # the new type's Theta replaced an unoccupied slot's: count both slots' priors out
        prior_swap = (float(PRIOR.log_prob(aux)[0]) - float(PRIOR.log_prob(state.theta[free])[0])
                      if counts[old] != 0 else 0.0)
        joint[-1] -= prior_swap
        np.testing.assert_allclose(log_w - log_w[0], joint - joint[0], atol=1e-8)


def test_theta_map_is_a_stationary_point_of_the_log_joint():
    """Eq. 16: the MAP Theta of the occupied types zeroes the log joint's gradient."""
    state, generator = random_state(3, "fixed", num_objects=8, sweeps=2)
    state, _ = update_theta(state, generator)
    occupied = state.type_counts > 0
    values = state.theta.unconstrained.clone().requires_grad_(True)
    model_state = ILCRFState(state.z, state.h, state.omega, AffordanceParams(values))
    z, order = canonicalize(state.z)
    model_state = ILCRFState(z, state.h[order], state.omega, AffordanceParams(values))
    total = log_joint(model_state, state.obj_position, state.obj_yaw, state.problem.candidates,
                      **model_kwargs(state.problem, "fixed", 3))
    (grad,) = torch.autograd.grad(total, values)
    assert float(grad[occupied].abs().max()) < 1e-5
    assert float(inference.log_joint(state)) == pytest.approx(total.item(), abs=1e-8)


@pytest.mark.parametrize("seed", range(2))
def test_expected_theta_step_is_em_on_the_log_joint(seed):
    """The "expected" Theta step of learning is EM over the humans given z: the weights of
    :func:`expected_human_features` are each human's exact posterior over C (softmax of
    log joint differences), and the weighted MAP zeroes the gradient of the expected log
    joint Q(Theta) = E_h[log p(x, z, h, Theta)] under those posteriors (the E-step's, at
    the Theta before the step)."""
    state, _ = random_state(seed, "fixed", num_objects=8, sweeps=2)
    problem = state.problem
    features, weights, candidate = expected_human_features(state)  # T = 64 >= C = 7: exact
    theta = map_theta(problem.prior, [features], [state.omega], 3, [weights])
    values = theta.unconstrained.clone().requires_grad_(True)
    z, order = canonicalize(state.z)
    occupied = torch.nonzero(state.human_counts).squeeze(1).tolist()

    def joint(h: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        canonical = ILCRFState(z, h[order], state.omega, AffordanceParams(theta))
        return log_joint(canonical, state.obj_position, state.obj_yaw, problem.candidates,
                         **model_kwargs(problem, "fixed", 3))

    q = -(len(occupied) - 1) * joint(state.h, values)
    for k in occupied:
        moved, old = [], []
        for c in range(problem.num_candidates):
            h = state.h.clone()
            h[k] = c
            moved.append(joint(h, values))
            old.append(joint(h, state.theta.unconstrained).detach())
        moved = torch.stack(moved)
        posterior = torch.softmax(torch.stack(old), 0)  # under the Theta before the step
        first = int(torch.nonzero(state.z == k)[0])  # every object of k has k's weights
        got = torch.zeros(problem.num_candidates, dtype=DT).index_add_(
            0, candidate[first], weights[first])
        np.testing.assert_allclose(got.numpy(), posterior.numpy(), atol=1e-8)
        q = q + (posterior * moved).sum()
    (grad,) = torch.autograd.grad(q, values)
    types = torch.unique(state.omega)
    assert float(grad[types].abs().max()) < 1e-5, grad[types]


@pytest.mark.parametrize("sitting_share", [None, 0.8])
@pytest.mark.parametrize("seed", range(3))
def test_held_out_theta_step_weighs_each_object_by_its_human_without_it(seed, sitting_share):
    """The "held_out" Theta step: object i's weights are its human's exact posterior over C
    in the model with object i removed (softmax of the Pyro log joint of the other objects
    over k's candidates); an object alone with its human gets weight 0 everywhere, and the
    weighted MAP is the MAP of those rows."""
    state, _ = random_state(seed, "fixed", num_objects=8, sweeps=2, base=sitting_share)
    problem = state.problem
    assert (problem.log_base is None) == (sitting_share is None)
    features, weights, candidate = expected_human_features(state, held_out=True)
    counts = state.human_counts[state.z]
    for i in range(state.num_objects):
        if int(counts[i]) == 1:
            assert float(weights[i].abs().max()) == 0.0
            continue
        rest = torch.arange(state.num_objects) != i
        z, order = canonicalize(state.z[rest], len(state.h))  # occupied slots first
        k = int(state.z[i])
        scores = []
        for c in range(problem.num_candidates):
            h = state.h.clone()
            h[k] = c
            canonical = ILCRFState(z, h[order][:-1], state.omega[rest], state.theta)
            scores.append(log_joint(canonical, state.obj_position[rest], state.obj_yaw[rest],
                                    problem.candidates, **model_kwargs(problem, "fixed", 3)))
        posterior = torch.softmax(torch.stack(scores), 0)
        got = torch.zeros(problem.num_candidates, dtype=DT).index_add_(
            0, candidate[i], weights[i])
        np.testing.assert_allclose(got.numpy(), posterior.numpy(), atol=1e-8)
    theta = map_theta(problem.prior, [features], [state.omega], 3, [weights])
    shared = counts > 1
    kept = type(features)(*(field[shared] for field in features))
    reference = map_theta(problem.prior, [kept], [state.omega[shared]], 3, [weights[shared]])
    torch.testing.assert_close(theta.unconstrained, reference.unconstrained)


def test_y_conditional_with_object_potentials_matches_the_model():
    """Eq. 17: one movable object's placement frequencies equal the softmax of the Pyro
    model's log joint (psi_ho and the psi_oo hook) over its candidate placements."""
    state, generator = random_state(9, "fixed", num_objects=3, sweeps=1)
    problem = state.problem
    places, place_yaw = make_objects(6, seed=9)
    n, p = state.num_objects, places.shape[0]

    def pair_log_potential(i, positions, yaws, obj_position, obj_yaw):
        others = torch.cat([obj_position[:i], obj_position[i + 1:]])
        gap = torch.cdist(positions[:, :2], others[:, :2])
        return (-0.5 * ((gap - 0.6) / 0.3) ** 2).sum(1)

    def object_potentials(obj_position, obj_yaw):
        gap = torch.cdist(obj_position[:, :2], obj_position[:, :2])
        return -0.5 * ((gap - 0.6) / 0.3) ** 2  # strict upper triangle: each pair once

    movable = torch.tensor([False, True, False])
    placements = Placements(places.expand(n, p, 3).clone(), place_yaw.expand(n, p).clone(),
                            torch.ones(n, p, dtype=torch.bool), movable, pair_log_potential)
    problem = GibbsProblem(problem.candidates, prior=PRIOR, humans=problem.humans,
                           placements=placements)
    state = init_state(problem, state.obj_position, state.obj_yaw, state.theta, state.omega,
                       generator, z=state.z, y=torch.zeros(n, dtype=torch.long))
    joint = []
    for k in range(p):
        position, yaw = state.obj_position.clone(), state.obj_yaw.clone()
        position[1], yaw[1] = places[k], place_yaw[k]
        model_state = ILCRFState(state.z, state.h, state.omega, state.theta).canonical(
            omega_fixed=True)
        joint.append(float(log_joint(model_state, position, yaw, problem.candidates,
                                     object_potentials=object_potentials,
                                     **model_kwargs(problem, "fixed", 3))))
    exact = dict(enumerate(torch.softmax(torch.tensor(joint), 0).tolist()))
    samples = []
    for _ in range(6000):
        moved, _ = update_y(state, generator)
        samples.append(int(moved.y[1]))
        assert torch.equal(moved.obj_position[[0, 2]], state.obj_position[[0, 2]])
    assert total_variation(exact, samples) < 0.03
    np.testing.assert_allclose(moved.log_psi.numpy(), log_psi_table(
        moved.obj_position, moved.obj_yaw, problem.reference, problem.human_yaw, moved.theta,
        types=moved.omega).numpy())


# -- 2. exact enumeration ------------------------------------------------------------------
def set_partitions(n: int):
    """All canonical labellings of n items."""
    def extend(prefix, top):
        if len(prefix) == n:
            yield tuple(prefix)
            return
        for label in range(top + 2):
            yield from extend([*prefix, label], max(top, label))
    yield from extend([0], 0)


def pair_sharing(labels, classes, affinity) -> float:
    """The sharing factor written out: sum over pairs i < j with one human of A[c_i, c_j]."""
    if affinity is None:
        return 0.0
    n = len(labels)
    return sum(float(affinity[classes[i], classes[j]]) for i in range(n)
               for j in range(i + 1, n) if labels[i] == labels[j])


def exact_z_h_posterior(table: np.ndarray, alpha: float, log_base: np.ndarray | None = None,
                        sharing=None, classes=None):
    """p(partition, humans of its tables) ∝ EPPF * prod_k B_h(h_k) * prod psi, by
    enumeration (``log_base`` ``(C,)``; default uniform, C^-K); with ``sharing`` (A) the
    pairwise factor of the objects' ``classes`` too."""
    n, c = table.shape
    log_base = np.full(c, -math.log(c)) if log_base is None else log_base
    states, log_p = [], []
    for labels in set_partitions(n):
        counts = torch.bincount(torch.tensor(labels), minlength=n)
        prior = float(log_eppf(counts, torch.tensor(alpha, dtype=DT))) + pair_sharing(
            labels, classes, sharing)
        for humans in itertools.product(range(c), repeat=max(labels) + 1):
            states.append((labels, humans))
            log_p.append(prior + sum(log_base[list(humans)])
                         + sum(table[i, humans[labels[i]]] for i in range(n)))
    log_p = np.array(log_p)
    p = np.exp(log_p - log_p.max())
    return dict(zip(states, p / p.sum(), strict=True))


def total_variation(exact: dict, samples: list) -> float:
    counts = Counter(samples)
    keys = set(exact) | set(counts)
    return 0.5 * sum(abs(exact.get(k, 0.0) - counts.get(k, 0) / len(samples)) for k in keys)


def marginal(joint: dict, key) -> dict:
    out: dict = {}
    for state, p in joint.items():
        out[key(state)] = out.get(key(state), 0.0) + p
    return out


#: A sharing affinity for two classes strong enough to move the tiny posteriors.
SHARING = torch.tensor([[1.1, -1.6], [-1.6, 0.4]], dtype=DT)


@pytest.mark.parametrize(("num_aux", "base", "sharing"),
                         [(1, None, None), (3, None, None), (3, 0.85, None), (1, None, SHARING),
                          (3, 0.85, SHARING), (3, torch.tensor([1.0, 6.0, 0.5], dtype=DT), None)])
def test_z_and_h_chain_matches_exact_enumeration(num_aux, base, sharing):
    """With B_h uniform, with most of its mass on the one sitting candidate (the
    auxiliary humans and the unoccupied slots are then drawn from it too), and with weights
    of its own; with the class-aware sharing factor on z."""
    n, c = 3, 3
    candidates = with_base(make_candidates(c, seed=7), base)
    assert candidates.is_sitting.tolist() == [True, False, False]
    position, yaw = make_objects(n, seed=7)
    theta, omega = sharp_theta(2), torch.tensor([0, 1, 0])
    problem = GibbsProblem(candidates, prior=PRIOR, humans=DirichletProcess(1.2), num_aux=num_aux,
                           sharing=sharing)
    generator = torch.Generator().manual_seed(11)
    state = init_state(problem, position, yaw, theta, omega, generator)
    exact = exact_z_h_posterior(state.log_psi.numpy(), problem.humans.alpha,
                                candidates.log_base().numpy(), sharing, omega.tolist())
    if sharing is not None:  # the factor moves the partition's posterior by far more than 0.03
        plain = exact_z_h_posterior(state.log_psi.numpy(), problem.humans.alpha,
                                    candidates.log_base().numpy())
        partitions = [marginal(joint, lambda s: s[0]) for joint in (plain, exact)]
        assert 0.5 * sum(abs(partitions[0][k] - partitions[1][k]) for k in partitions[0]) > 0.1
    samples = []
    for step in range(24_000):
        state, _ = update_z(state, generator)
        state, _ = update_h(state, generator)
        if step >= 500:
            labels, order = canonicalize(state.z)
            k = int(labels.max()) + 1
            samples.append((tuple(labels.tolist()), tuple(state.h[order][:k].tolist())))
    assert total_variation(exact, samples) < 0.03  # the joint of (partition, humans): 57 states
    assert total_variation(marginal(exact, lambda s: s[0]), [s[0] for s in samples]) < 0.03
    for i in range(n):
        human_of_i = lambda s, i=i: s[1][s[0][i]]  # noqa: E731
        assert total_variation(marginal(exact, human_of_i), [human_of_i(s) for s in samples]) \
            < 0.03


def test_omega_chain_with_fixed_types_matches_exact_enumeration():
    n, c, m = 4, 5, 3
    candidates = make_candidates(c, seed=3)
    position, yaw = make_objects(n, seed=3)
    theta = sharp_theta(m)
    problem = GibbsProblem(candidates, prior=PRIOR, alpha_psi=1.5, omega_mode="types")
    generator = torch.Generator().manual_seed(5)
    state = init_state(problem, position, yaw, theta, torch.zeros(n, dtype=torch.long),
                       generator, z=torch.tensor([0, 0, 1, 2]))
    features = human_features(state)
    slot_log_psi = affordance_log_density(features, theta).numpy()
    concentration = torch.full((m,), problem.alpha_psi / m, dtype=DT)
    exact, log_p = [], []
    for labels in itertools.product(range(m), repeat=n):
        counts = torch.bincount(torch.tensor(labels), minlength=m)
        exact.append(labels)
        log_p.append(float(log_dirichlet_categorical(counts, concentration))
                     + sum(slot_log_psi[i, labels[i]] for i in range(n)))
    p = np.exp(np.array(log_p) - max(log_p))
    exact = dict(zip(exact, p / p.sum(), strict=True))
    samples = []
    for _ in range(20_000):
        state, _ = update_omega(state, generator)
        samples.append(tuple(state.omega.tolist()))
    assert total_variation(exact, samples) < 0.03  # 81 label vectors
    # omega is what changed: the table rows follow it
    np.testing.assert_allclose(object_table(state).numpy(), log_psi_table(
        state.obj_position, state.obj_yaw, problem.reference, problem.human_yaw, theta,
        types=state.omega).numpy())


def test_omega_conditional_is_the_enumerated_full_conditional():
    """p(omega_i | rest) from the joint over all label vectors with the others held at
    the state's, for every object; other omega modes are refused."""
    n, c, m = 4, 5, 3
    candidates = make_candidates(c, seed=3)
    position, yaw = make_objects(n, seed=3)
    theta = sharp_theta(m)
    problem = GibbsProblem(candidates, prior=PRIOR, alpha_psi=1.5, omega_mode="types")
    state = init_state(problem, position, yaw, theta, torch.tensor([0, 2, 2, 1]),
                       torch.Generator().manual_seed(5), z=torch.tensor([0, 0, 1, 2]))
    slot_log_psi = affordance_log_density(human_features(state), theta).double()
    concentration = torch.full((m,), problem.alpha_psi / m, dtype=DT)
    conditional = omega_conditional(state)
    assert conditional.shape == (n, m) and conditional.dtype == torch.float64
    for i in range(n):
        log_p = []
        for label in range(m):
            labels = state.omega.clone()
            labels[i] = label
            counts = torch.bincount(labels, minlength=m)
            log_p.append(float(log_dirichlet_categorical(counts, concentration))
                         + float(slot_log_psi[torch.arange(n), labels].sum()))
        np.testing.assert_allclose(conditional[i].numpy(),
                                   torch.softmax(torch.tensor(log_p, dtype=DT), 0).numpy(),
                                   rtol=1e-9)
    fixed = init_state(GibbsProblem(candidates, prior=PRIOR), position, yaw, theta,
                       torch.zeros(n, dtype=torch.long), torch.Generator().manual_seed(5))
    with pytest.raises(ValueError, match="omega_mode"):
        omega_conditional(fixed)


def crp_labels(n: int, alpha: float, rng: np.random.Generator) -> np.ndarray:
    """A canonical CRP(alpha) draw of n labels (sequential seating), for forward sampling."""
    labels, counts = np.zeros(n, dtype=int), []
    for i in range(n):
        weights = np.array([*counts, alpha], dtype=float)
        table = rng.choice(len(weights), p=weights / weights.sum())
        if table == len(counts):
            counts.append(0)
        counts[table] += 1
        labels[i] = table
    return labels


# -- 3. Geweke joint-distribution test --------------------------------------------------------
def test_geweke_forward_and_successive_conditional_agree():
    """z ~ CRP, h ~ B_h, placements y_i ~ psi(., h_{z_i}) normalised over P places.

    Forward draws vs the chain that alternates update_y and the (z, h) sweep on the
    table log psi(y_i, c) - log Z_c (Z_c the normaliser over places, which makes
    the joint a proper generative model). Statistics: the number of humans, the mean
    distance of an object to its human, and whether objects 0 and 1 share a human;
    they must agree within 4 standard errors (batch means for the chain).
    """
    n, c, p = 4, 6, 8
    candidates = make_candidates(c, seed=21)
    places, place_yaw = make_objects(p, seed=21)
    theta, omega = sharp_theta(1), torch.zeros(n, dtype=torch.long)
    placements = Placements(places.expand(n, p, 3).clone(), place_yaw.expand(n, p).clone(),
                            torch.ones(n, p, dtype=torch.bool), torch.ones(n, dtype=torch.bool))
    problem = GibbsProblem(candidates, prior=PRIOR, num_aux=2, placements=placements)
    place_log_psi = log_psi_table(places, place_yaw, problem.reference, problem.human_yaw,
                                  theta, types=torch.zeros(p, dtype=torch.long))  # (P, C)
    log_z = torch.logsumexp(place_log_psi, 0)  # (C,)
    reference = problem.reference.numpy()

    def statistics(labels, humans_of_objects, y):
        d = np.linalg.norm(places.numpy()[y] - reference[humans_of_objects], axis=1).mean()
        return [len(set(labels)), d, float(labels[0] == labels[1])]

    rng = np.random.default_rng(2)
    place_psi = np.exp(place_log_psi.numpy() - log_z.numpy())  # (P, C), columns sum to 1
    forward = []
    for _ in range(8000):
        labels = crp_labels(n, problem.humans.alpha, rng)
        humans = rng.integers(c, size=n)[labels]
        y = np.array([rng.choice(p, p=place_psi[:, human]) for human in humans])
        forward.append(statistics(labels, humans, y))

    generator = torch.Generator().manual_seed(2)
    state = init_state(problem, places[:n], place_yaw[:n], theta, omega, generator)
    chain = []
    for _ in range(8000):
        state, _ = update_y(state, generator)
        state = state.replace(log_psi=state.log_psi - log_z)
        state, _ = update_z(state, generator)
        state, _ = update_h(state, generator)
        chain.append(statistics(state.z.numpy(), state.h[state.z].numpy(), state.y.numpy()))
    forward, chain = np.array(forward), np.array(chain)
    batches = chain.reshape(40, -1, chain.shape[1]).mean(1)
    se = np.sqrt(forward.var(0) / len(forward) + batches.var(0, ddof=1) / len(batches))
    assert np.all(np.abs(forward.mean(0) - chain.mean(0)) < 4 * se), (forward.mean(0),
                                                                      chain.mean(0), se)


# -- 4. determinism, Pyro's MCMC driver, errors ---------------------------------------------
def test_same_seed_same_chain():
    first, _ = random_state(4, "dp", sweeps=5)
    second, _ = random_state(4, "dp", sweeps=5)
    for name in ("z", "h", "omega", "log_psi"):
        assert torch.equal(getattr(first, name), getattr(second, name))
    assert torch.equal(first.theta.unconstrained, second.theta.unconstrained)
    third, _ = random_state(5, "dp", sweeps=5)
    assert not torch.equal(first.log_psi, third.log_psi)


def test_updates_are_pure():
    state, generator = random_state(6, "dp")
    before = {name: getattr(state, name).clone() for name in ("z", "h", "omega", "log_psi")}
    sweep(state, generator, ("z", "h", "omega", "theta"))
    for name, value in before.items():
        assert torch.equal(getattr(state, name), value)


def test_pyro_mcmc_drives_the_kernel():
    state, _ = random_state(8, "types", sweeps=0)
    kernel = ILCRFGibbs(state.problem, state.obj_position, state.obj_yaw, state.theta,
                        state.omega, updates=("labeling", "testing"), seed=3)
    mcmc = MCMC(kernel, num_samples=15, warmup_steps=5, disable_progbar=True)
    mcmc.run()
    samples = mcmc.get_samples()
    assert samples["z"].shape == (15, state.num_objects)
    assert samples["theta"].shape == (15, 3, 8)
    assert torch.isfinite(samples["log_joint"]).all()
    assert (samples["num_humans"] >= 1).all()
    assert len(kernel.diagnostics()["log_joint"]) == 20
    again = MCMC(ILCRFGibbs(state.problem, state.obj_position, state.obj_yaw, state.theta,
                            state.omega, updates=("labeling", "testing"), seed=3),
                 num_samples=15, warmup_steps=5, disable_progbar=True)
    again.run()
    assert torch.equal(again.get_samples()["z"], samples["z"])


def test_arviz_reads_the_kernels_mcmc():
    import arviz as az

    state, _ = random_state(8, "types", sweeps=0)
    mcmc = MCMC(ILCRFGibbs(state.problem, state.obj_position, state.obj_yaw, state.theta,
                           state.omega, updates=("labeling", "testing"), seed=3),
                num_samples=12, warmup_steps=3, disable_progbar=True)
    mcmc.run()
    data = az.from_pyro(mcmc)
    posterior = data.posterior
    assert (posterior.sizes["chain"], posterior.sizes["draw"]) == (1, 12)
    assert np.array_equal(posterior["z"].values[0], mcmc.get_samples()["z"].numpy())
    assert np.array_equal(posterior["log_joint"].values[0],
                          mcmc.get_samples()["log_joint"].numpy())
    assert not data.sample_stats["diverging"].values.any()
    summary = az.summary(data, var_names=["log_joint", "num_humans"], kind="diagnostics")
    assert list(summary.index) == ["log_joint", "num_humans"]


def test_bad_input_gives_clear_errors():
    candidates = make_candidates(4, seed=0)
    generator = torch.Generator().manual_seed(0)
    with pytest.raises(ValueError, match="alpha_h"):
        GibbsProblem(candidates, prior=PRIOR, humans=DirichletProcess(0.0))
    with pytest.raises(ValueError, match="alpha_psi"):
        GibbsProblem(candidates, prior=PRIOR, alpha_psi=float("inf"))
    with pytest.raises(ValueError, match="humans must be a HumanPrior"):
        GibbsProblem(candidates, prior=PRIOR, humans="dp")
    with pytest.raises(ValueError, match="omega_mode"):
        GibbsProblem(candidates, prior=PRIOR, omega_mode="free")
    with pytest.raises(ValueError, match="num_aux"):
        GibbsProblem(candidates, prior=PRIOR, num_aux=0)
    problem = GibbsProblem(candidates, prior=PRIOR)
    empty = torch.zeros(0, 3, dtype=DT)
    with pytest.raises(ValueError, match="no objects"):
        init_state(problem, empty, torch.zeros(0, dtype=DT), sharp_theta(1),
                   torch.zeros(0, dtype=torch.long), generator)
    position, yaw = make_objects(2, seed=0)
    position[1, 0] = float("nan")
    with pytest.raises(ValueError, match="finite"):
        init_state(problem, position, yaw, sharp_theta(1), torch.zeros(2, dtype=torch.long),
                   generator)
    with pytest.raises(ValueError, match="kappa_r"):
        AffordanceParams.from_constrained(mu_d=0, sigma_d=1, mu_r=0, kappa_r=0.0, mu_o=0,
                                          kappa_o=1, mu_v=0, sigma_v=1)
    with pytest.raises(ValueError, match="sigma_v"):
        AffordanceParams.from_constrained(mu_d=0, sigma_d=1, mu_r=0, kappa_r=1, mu_o=0,
                                          kappa_o=1, mu_v=0, sigma_v=-1.0)
    with pytest.raises(ValueError, match="mu_d"):
        AffordanceParams.from_constrained(mu_d=float("nan"), sigma_d=1, mu_r=0, kappa_r=1,
                                          mu_o=0, kappa_o=1, mu_v=0, sigma_v=1)
    with pytest.raises(ValueError, match="unknown phase"):
        sweep(init_state(problem, *make_objects(2, 0), sharp_theta(1),
                         torch.zeros(2, dtype=torch.long), generator), generator,
              resolve_updates(("labeling", "guessing")))
