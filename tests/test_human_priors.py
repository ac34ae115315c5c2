"""The baselines' human priors and the blocked (z, y) update, against exact enumeration.

The Pyro model is written with the DP human prior (the ILCRF); the FLCRF, ILCRF-NSH and
CRF priors of Section 6.2 are checked here against their posteriors enumerated by brute
force on tiny scenes: the kernel's log joint, and the chain's frequencies (total
variation < 0.03).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from test_gibbs import (
    DT,
    PRIOR,
    exact_z_h_posterior,
    make_candidates,
    make_objects,
    marginal,
    sharp_theta,
    total_variation,
)

from ilcrf_pyro.affordances import log_psi_table
from ilcrf_pyro.inference import gibbs
from ilcrf_pyro.inference.gibbs import (
    GibbsProblem,
    Placements,
    init_state,
    sweep,
    update_h,
    update_z,
    update_zy,
)
from ilcrf_pyro.model import canonicalize, log_dirichlet_categorical

N, C, P = 3, 3, 4  # objects (the last one movable), human candidates, placements


def pair_log_potential(i, positions, yaws, obj_position, obj_yaw):
    others = torch.cat([obj_position[:i], obj_position[i + 1:]])
    gap = torch.cdist(positions[:, :2], others[:, :2])
    return (-0.5 * ((gap - 0.8) / 0.4) ** 2).sum(1)


def tiny(human_prior: str, num_humans: int | None = None, context: bool = True, num_aux=2):
    candidates = make_candidates(C, seed=3)
    position, yaw = make_objects(N, seed=3)
    places, place_yaw = make_objects(P, seed=4)
    movable = torch.tensor([False, False, True])
    valid = torch.ones(N, P, dtype=torch.bool)
    valid[2, 1] = False  # a padded candidate is never drawn
    log_prior = torch.zeros(N, P, dtype=DT)
    log_prior[2] = torch.tensor([0.7, 0.0, -0.4, 0.2], dtype=DT)  # psi_o
    placements = Placements(places.expand(N, P, 3).clone(), place_yaw.expand(N, P).clone(),
                            valid, movable, pair_log_potential if context else None,
                            log_prior)
    problem = GibbsProblem(candidates, alpha_h=1.3, alpha_psi=1.0, prior=PRIOR, num_aux=num_aux,
                           placements=placements, human_prior=human_prior,
                           num_humans=num_humans)
    return problem, position, yaw, sharp_theta(2), torch.tensor([0, 1, 0])


def tables_by_placement(problem, position, yaw, theta, omega):
    """Per valid placement y of the movable object: (log psi table (N, C), log psi_o +
    log psi_oo)."""
    out = {}
    for y in range(P):
        if not bool(problem.placements.valid[2, y]):
            continue
        moved = position.clone()
        moved[2] = problem.placements.position[2, y]
        table = log_psi_table(moved, yaw.clone().index_fill(0, torch.tensor([2]),
                                                            float(problem.placements.yaw[2, y])),
                              problem.reference, problem.human_yaw, theta, types=omega).numpy()
        pair = float(pair_log_potential(2, moved[2:3], yaw[2:3], moved, yaw)[0]) \
            if problem.placements.pair_log_potential is not None else 0.0
        out[y] = (table, pair + float(problem.placements.log_prior[2, y]))
    return out


def exact_joint(problem, position, yaw, theta, omega) -> dict:
    """p(state key, y) by enumeration; the key depends on the human prior."""
    joint, alpha = {}, problem.alpha_h
    for y, (table, pair) in tables_by_placement(problem, position, yaw, theta, omega).items():
        if problem.human_prior == "dp":
            part = exact_z_h_posterior(table, alpha)  # normalised per y: undo with its mass
            mass = _dp_mass(table, alpha)
            for key, p in part.items():
                joint[(key, y)] = p * mass * math.exp(pair)
        elif problem.human_prior == "fixed":
            k = problem.num_humans
            for z in itertools.product(range(k), repeat=N):
                counts = torch.bincount(torch.tensor(z), minlength=k)
                prior = float(log_dirichlet_categorical(counts, torch.full((k,), alpha / k,
                                                                           dtype=DT)))
                for h in itertools.product(range(C), repeat=k):
                    log_p = prior - k * math.log(C) + sum(table[i, h[z[i]]] for i in range(N))
                    joint[((z, h), y)] = math.exp(log_p + pair)
        elif problem.human_prior == "per_object":
            for h in itertools.product(range(C), repeat=N):
                log_p = -N * math.log(C) + sum(table[i, h[i]] for i in range(N))
                joint[(h, y)] = math.exp(log_p + pair)
        else:
            joint[((), y)] = math.exp(pair)
    total = sum(joint.values())
    return {key: p / total for key, p in joint.items()}


def _dp_mass(table: np.ndarray, alpha: float) -> float:
    """sum over (partition, humans) of EPPF C^-K prod psi (the normaliser per y)."""
    from test_gibbs import set_partitions

    from ilcrf_pyro.model import log_eppf
    total = 0.0
    for labels in set_partitions(N):
        k = max(labels) + 1
        counts = torch.bincount(torch.tensor(labels), minlength=N)
        prior = float(log_eppf(counts, torch.tensor(alpha, dtype=DT))) - k * math.log(C)
        for humans in itertools.product(range(C), repeat=k):
            total += math.exp(prior + sum(table[i, humans[labels[i]]] for i in range(N)))
    return total


def state_key(state) -> tuple:
    prior = state.problem.human_prior
    if prior == "dp":
        labels, order = canonicalize(state.z)
        k = int(labels.max()) + 1
        return ((tuple(labels.tolist()), tuple(state.h[order][:k].tolist())), int(state.y[2]))
    if prior == "fixed":
        return ((tuple(state.z.tolist()), tuple(state.h.tolist())), int(state.y[2]))
    if prior == "per_object":
        return (tuple(state.h.tolist()), int(state.y[2]))
    return ((), int(state.y[2]))


CASES = [("dp", None, 1), ("dp", None, 3), ("fixed", 2, 2), ("per_object", None, 2),
         ("none", None, 2)]


@pytest.mark.parametrize(("human_prior", "num_humans", "num_aux"), CASES)
def test_arrangement_chain_matches_exact_enumeration(human_prior, num_humans, num_aux):
    """z, h and the blocked (z, y) update leave the exact posterior invariant (and the
    Rao-Blackwellised placement density averages to its y marginal)."""
    problem, position, yaw, theta, omega = tiny(human_prior, num_humans, num_aux=num_aux)
    exact = exact_joint(problem, position, yaw, theta, omega)
    generator = torch.Generator().manual_seed(5)
    state = init_state(problem, position, yaw, theta, omega, generator)
    samples, density = [], torch.zeros(P, dtype=DT)
    steps = 4000 if human_prior == "none" else 12_000
    for step in range(steps):
        state, _ = update_z(state, generator)
        state, _ = update_h(state, generator)
        state, info = update_zy(state, generator)
        if step >= 300:
            samples.append(state_key(state))
            density += info["placement_density"][0]
    y_exact = marginal(exact, lambda key: key[1])
    assert total_variation(y_exact, [key[1] for key in samples]) < 0.03
    if human_prior != "none":
        assert total_variation(exact, samples) < 0.06  # up to 216 states: a looser bound
    density = (density / density.sum()).tolist()
    assert density[1] == 0.0
    assert 0.5 * sum(abs(density[y] - y_exact.get(y, 0.0)) for y in range(P)) < 0.02


@pytest.mark.parametrize(("human_prior", "num_humans"), [("fixed", 2), ("per_object", None)])
def test_kernel_log_joint_equals_enumerated_terms(human_prior, num_humans):
    problem, position, yaw, theta, omega = tiny(human_prior, num_humans, context=False)
    generator = torch.Generator().manual_seed(2)
    state = init_state(problem, position, yaw, theta, omega, generator)
    for _ in range(3):
        state, _ = sweep(state, generator, ("z", "h", "zy"))
    table = state.log_psi.numpy()
    psi = sum(table[i, int(state.h[state.z[i]])] for i in range(N))
    if human_prior == "fixed":
        counts = torch.bincount(state.z, minlength=2)
        expected = float(log_dirichlet_categorical(counts, torch.full((2,), 1.3 / 2, dtype=DT))) \
            - 2 * math.log(C)
    else:
        expected = -N * math.log(C)
    expected += psi + float(state.theta_log_prior)
    assert float(gibbs.log_joint(state)) == pytest.approx(expected, abs=1e-9)


def test_fixed_humans_keep_k_slots_and_per_object_keeps_z():
    problem, position, yaw, theta, omega = tiny("fixed", 4)
    generator = torch.Generator().manual_seed(0)
    state = init_state(problem, position, yaw, theta, omega, generator)
    assert state.h.shape == (4,) and state.human_counts.sum() == N
    for _ in range(5):
        state, _ = sweep(state, generator, ("z", "h", "zy"))
        assert int(state.z.max()) < 4 and state.human_counts.tolist() == torch.bincount(
            state.z, minlength=4).tolist()
    problem, *rest = tiny("per_object")
    state = init_state(problem, *rest, generator)
    for _ in range(5):
        state, _ = sweep(state, generator, ("z", "h", "zy"))
        assert state.z.tolist() == list(range(N))


def test_update_zy_is_pure_and_deterministic():
    problem, position, yaw, theta, omega = tiny("dp")
    state = init_state(problem, position, yaw, theta, omega, torch.Generator().manual_seed(1))
    before = state.y.clone(), state.z.clone(), state.log_psi.clone()
    a, _ = update_zy(state, torch.Generator().manual_seed(9))
    b, _ = update_zy(state, torch.Generator().manual_seed(9))
    assert torch.equal(a.y, b.y) and torch.equal(a.z, b.z) and torch.equal(a.h, b.h)
    assert torch.equal(state.y, before[0]) and torch.equal(state.z, before[1])
    assert torch.equal(state.log_psi, before[2])
    np.testing.assert_allclose(a.log_psi.numpy(), log_psi_table(
        a.obj_position, a.obj_yaw, problem.reference, problem.human_yaw, a.theta,
        types=a.omega).numpy())


def test_bad_human_prior_settings_are_named():
    candidates = make_candidates(C, seed=3)
    with pytest.raises(ValueError, match="human_prior must be one of"):
        GibbsProblem(candidates, alpha_h=1.0, alpha_psi=1.0, prior=PRIOR, human_prior="many")
    with pytest.raises(ValueError, match="needs num_humans"):
        GibbsProblem(candidates, alpha_h=1.0, alpha_psi=1.0, prior=PRIOR, human_prior="fixed")
    with pytest.raises(ValueError, match="num_humans is only for"):
        GibbsProblem(candidates, alpha_h=1.0, alpha_psi=1.0, prior=PRIOR, num_humans=3)
    problem, position, yaw, theta, omega = tiny("per_object")
    with pytest.raises(ValueError, match="per_object"):
        init_state(problem, position, yaw, theta, omega, torch.Generator(),
                   z=torch.zeros(N, dtype=torch.long))
    problem, position, yaw, theta, omega = tiny("fixed", 2)
    state = init_state(problem, position, yaw, theta, omega, torch.Generator())
    with pytest.raises(ValueError, match="DP human prior only"):
        state.to_model_state()
