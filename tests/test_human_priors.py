"""The human priors and the blocked (z, y) update, against exact enumeration.

The Pyro model is written with the DP human prior (the ILCRF); the FLCRF, ILCRF-NSH and
CRF priors of Section 6.2 are checked here against their posteriors enumerated by brute
force on tiny scenes: the kernel's log joint, and the chain's frequencies (total
variation < 0.03). The prior types' own numbers (log priors, slots, settings) are checked
against their formulas written out.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
import torch
from test_gibbs import (
    DT,
    PRIOR,
    SHARING,
    exact_z_h_posterior,
    make_candidates,
    make_objects,
    marginal,
    pair_sharing,
    sharp_theta,
    total_variation,
)

from ilcrf_pyro.affordances import log_psi_table
from ilcrf_pyro.human_priors import (
    HUMAN_PRIORS,
    DirichletProcess,
    FixedHumans,
    NoHumans,
    PerObjectHumans,
    human_prior,
)
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.inference import (
    GibbsProblem,
    Placements,
    init_state,
    log_joint,
    new_human_log_marginal,
    sweep,
    update_h,
    update_z,
    update_zy,
    with_theta,
)
from ilcrf_pyro.model import canonicalize, log_dirichlet_categorical, log_eppf

N, C, P = 3, 3, 4  # objects (the last one movable), human candidates, placements


def pair_log_potential(i, positions, yaws, obj_position, obj_yaw):
    others = torch.cat([obj_position[:i], obj_position[i + 1:]])
    gap = torch.cdist(positions[:, :2], others[:, :2])
    return (-0.5 * ((gap - 0.8) / 0.4) ** 2).sum(1)


def tiny(name: str, num_humans: int | None = None, context: bool = True, num_aux=2,
         new_humans: str = "auxiliary", normalised: bool = False, shared: bool = False):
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
    alpha = 1.3 if HUMAN_PRIORS[name].has_concentration else None
    # an arbitrary log Z_i(c) (psi_normaliser = "placements" computes it from the room)
    log_normaliser = (torch.randn(N, C, generator=torch.Generator().manual_seed(8),
                                  dtype=DT) if normalised else None)
    problem = GibbsProblem(candidates, prior=PRIOR,
                           humans=human_prior(name, num_humans=num_humans, alpha_h=alpha),
                           num_aux=num_aux, placements=placements, new_humans=new_humans,
                           log_normaliser=log_normaliser, sharing=SHARING if shared else None)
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
                              problem.reference, problem.human_yaw, theta, types=omega)
        if problem.log_normaliser is not None:
            table = table - problem.log_normaliser
        table = table.numpy()
        pair = float(pair_log_potential(2, moved[2:3], yaw[2:3], moved, yaw)[0]) \
            if problem.placements.pair_log_potential is not None else 0.0
        out[y] = (table, pair + float(problem.placements.log_prior[2, y]))
    return out


def exact_joint(problem, position, yaw, theta, omega) -> dict:
    """p(state key, y) by enumeration; the key depends on the human prior (with the
    sharing factor of ``problem.sharing`` on z)."""
    joint, name = {}, problem.humans.name
    alpha = problem.humans.alpha if problem.humans.has_concentration else None
    classes = omega.tolist()
    for y, (table, pair) in tables_by_placement(problem, position, yaw, theta, omega).items():
        if name == "dp":  # normalised per y: undo with its mass
            part = exact_z_h_posterior(table, alpha, sharing=problem.sharing, classes=classes)
            mass = _dp_mass(table, alpha, problem.sharing, classes)
            for key, p in part.items():
                joint[(key, y)] = p * mass * math.exp(pair)
        elif name == "fixed":
            k = problem.humans.num_humans
            for z in itertools.product(range(k), repeat=N):
                counts = torch.bincount(torch.tensor(z), minlength=k)
                prior = float(log_dirichlet_categorical(counts, torch.full((k,), alpha / k,
                                                                           dtype=DT))) \
                    + pair_sharing(z, classes, problem.sharing)
                for h in itertools.product(range(C), repeat=k):
                    log_p = prior - k * math.log(C) + sum(table[i, h[z[i]]] for i in range(N))
                    joint[((z, h), y)] = math.exp(log_p + pair)
        elif name == "per_object":
            for h in itertools.product(range(C), repeat=N):
                log_p = -N * math.log(C) + sum(table[i, h[i]] for i in range(N))
                joint[(h, y)] = math.exp(log_p + pair)
        else:
            joint[((), y)] = math.exp(pair)
    total = sum(joint.values())
    return {key: p / total for key, p in joint.items()}


def _dp_mass(table: np.ndarray, alpha: float, sharing=None, classes=None) -> float:
    """sum over (partition, humans) of EPPF C^-K prod psi (the normaliser per y), times
    the sharing factor where given."""
    from test_gibbs import set_partitions

    total = 0.0
    for labels in set_partitions(N):
        k = max(labels) + 1
        counts = torch.bincount(torch.tensor(labels), minlength=N)
        prior = float(log_eppf(counts, torch.tensor(alpha, dtype=DT))) - k * math.log(C) \
            + pair_sharing(labels, classes, sharing)
        for humans in itertools.product(range(C), repeat=k):
            total += math.exp(prior + sum(table[i, humans[labels[i]]] for i in range(N)))
    return total


def state_key(state) -> tuple:
    prior = state.problem.humans.name
    if prior == "dp":
        labels, order = canonicalize(state.z)
        k = int(labels.max()) + 1
        return ((tuple(labels.tolist()), tuple(state.h[order][:k].tolist())), int(state.y[2]))
    if prior == "fixed":
        return ((tuple(state.z.tolist()), tuple(state.h.tolist())), int(state.y[2]))
    if prior == "per_object":
        return (tuple(state.h.tolist()), int(state.y[2]))
    return ((), int(state.y[2]))


CASES = [("dp", None, 1, "auxiliary", False, False), ("dp", None, 3, "auxiliary", False, False),
         ("fixed", 2, 2, "auxiliary", False, False),
         ("per_object", None, 2, "auxiliary", False, False),
         ("none", None, 2, "auxiliary", False, False), ("dp", None, 2, "integrated", False, False),
         ("per_object", None, 2, "integrated", False, False),
         ("fixed", 2, 2, "integrated", False, False), ("dp", None, 2, "auxiliary", True, False),
         ("dp", None, 2, "integrated", True, False), ("dp", None, 2, "auxiliary", False, True),
         ("dp", None, 2, "integrated", False, True), ("fixed", 2, 2, "auxiliary", False, True)]


@pytest.mark.parametrize(("name", "num_humans", "num_aux", "new_humans", "normalised",
                          "shared"), CASES)
def test_arrangement_chain_matches_exact_enumeration(name, num_humans, num_aux, new_humans,
                                                     normalised, shared):
    """z, h and the blocked (z, y) update leave the exact posterior invariant (and the
    Rao-Blackwellised placement density averages to its y marginal), with the new human
    of the (z, y) update from m auxiliaries or integrated over C, with psi divided by a
    normaliser Z_i(c) (``GibbsProblem.log_normaliser``) in every update, and with the
    class-aware sharing factor on z (``GibbsProblem.sharing``)."""
    problem, position, yaw, theta, omega = tiny(name, num_humans, num_aux=num_aux,
                                                new_humans=new_humans, normalised=normalised,
                                                shared=shared)
    exact = exact_joint(problem, position, yaw, theta, omega)
    generator = torch.Generator().manual_seed(5)
    state = init_state(problem, position, yaw, theta, omega, generator)
    samples, density = [], torch.zeros(P, dtype=DT)
    # 6,000 steps: the largest total variation of the 13 cases is 0.037 (of 0.06) and of the
    # y marginal 0.008 (of 0.03)
    steps = 4000 if name == "none" else 6000
    for step in range(steps):
        state, _ = update_z(state, generator)
        state, _ = update_h(state, generator)
        state, info = update_zy(state, generator)
        if step >= 300:
            samples.append(state_key(state))
            density += info.placement_density[0]
    y_exact = marginal(exact, lambda key: key[1])
    assert total_variation(y_exact, [key[1] for key in samples]) < 0.03
    if name != "none":
        assert total_variation(exact, samples) < 0.06  # up to 216 states: a looser bound
    density = (density / density.sum()).tolist()
    assert density[1] == 0.0
    assert 0.5 * sum(abs(density[y] - y_exact.get(y, 0.0)) for y in range(P)) < 0.02


@pytest.mark.parametrize(("name", "num_humans"), [("fixed", 2), ("per_object", None)])
def test_kernel_log_joint_equals_enumerated_terms(name, num_humans):
    problem, position, yaw, theta, omega = tiny(name, num_humans, context=False)
    generator = torch.Generator().manual_seed(2)
    state = init_state(problem, position, yaw, theta, omega, generator)
    for _ in range(3):
        state, _ = sweep(state, generator, ("z", "h", "zy"))
    table = state.log_psi.numpy()
    psi = sum(table[i, int(state.h[state.z[i]])] for i in range(N))
    if name == "fixed":
        counts = torch.bincount(state.z, minlength=2)
        expected = float(log_dirichlet_categorical(counts, torch.full((2,), 1.3 / 2, dtype=DT))) \
            - 2 * math.log(C)
    else:
        expected = -N * math.log(C)
    expected += psi + float(state.theta_log_prior)
    assert float(log_joint(state)) == pytest.approx(expected, abs=1e-9)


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


def test_integrated_new_human_marginal_sums_b_h_psi_over_c():
    """new_human_log_marginal against its formula, written out over C (B_h not uniform:
    a sitting share); objects with the same type and placements share a row."""
    problem, position, yaw, theta, omega = tiny("dp", new_humans="integrated")
    candidates = make_candidates(C, seed=3)
    seated = HumanCandidates.from_tensors(candidates.xy, candidates.z, candidates.yaw,
                                          torch.tensor([0, 3, 4]), dtype=DT,
                                          sitting_share=0.7)
    assert not seated.is_uniform
    valid = problem.placements.valid.clone()
    valid[0, 1] = False  # object 0's candidates as object 2's; object 1 has another type
    places = dataclasses.replace(problem.placements, valid=valid)
    problem = dataclasses.replace(problem, candidates=seated, placements=places)
    state = init_state(problem, position, yaw, theta, omega, torch.Generator().manual_seed(0))
    table = new_human_log_marginal(state, torch.tensor([0, 1, 2])).numpy()
    for i in range(N):
        psi = log_psi_table(places.position[i], places.yaw[i], problem.reference,
                            problem.human_yaw, theta, types=omega[i].expand(P)).numpy()
        expected = np.log(np.exp(psi + seated.log_base().numpy()[None]).sum(1))
        expected[~valid[i].numpy()] = -np.inf
        np.testing.assert_allclose(table[i], expected, rtol=1e-12)
    np.testing.assert_array_equal(table[0], table[2])
    assert not np.allclose(table[1][valid[1].numpy()], table[0][valid[1].numpy()])
    only = new_human_log_marginal(state, torch.tensor([2])).numpy()
    assert np.isneginf(only[:2]).all() and np.array_equal(only[2], table[2])


def test_integrated_table_is_kept_and_cleared_with_theta():
    problem, position, yaw, theta, omega = tiny("dp", new_humans="integrated")
    generator = torch.Generator().manual_seed(1)
    state = init_state(problem, position, yaw, theta, omega, generator)
    assert state.new_human_table is None
    state, _ = update_zy(state, generator)
    table = state.new_human_table
    np.testing.assert_array_equal(table.numpy(), new_human_log_marginal(
        state, torch.tensor([2])).numpy())
    again, _ = update_zy(state, generator)
    assert again.new_human_table is table  # computed once per chain
    assert with_theta(again, sharp_theta(2)).new_human_table is None
    auxiliary = init_state(tiny("dp")[0], position, yaw, theta, omega, generator)
    assert update_zy(auxiliary, generator)[0].new_human_table is None
    with pytest.raises(ValueError, match="new_humans must be one of"):
        tiny("dp", new_humans="exact")


@pytest.mark.parametrize("new_humans", ["auxiliary", "integrated"])
def test_a_zero_factor_weight_leaves_the_placement_to_the_object_terms(new_humans):
    """w = 0 for the movable object's type: its (z, y) conditional over y is psi_o psi_oo
    alone, whatever the humans."""
    problem, position, yaw, theta, omega = tiny("dp", new_humans=new_humans)
    theta = theta.with_weights([0.0, 1.0])  # the movable object (2) has type 0
    generator = torch.Generator().manual_seed(4)
    state = init_state(problem, position, yaw, theta, omega, generator)
    places = problem.placements
    for _ in range(3):
        state, info = update_zy(state, generator)
        moved = state.obj_position.clone()
        expected = places.log_prior[2] + pair_log_potential(2, places.position[2],
                                                            places.yaw[2], moved, state.obj_yaw)
        expected = torch.softmax(expected.masked_fill(~places.valid[2], -math.inf), 0)
        torch.testing.assert_close(info.placement_density[0], expected)
        state, _ = update_h(*update_z(state, generator)[:1], generator)


def test_bad_human_prior_settings_are_named():
    with pytest.raises(ValueError, match="humans must be one of"):
        human_prior("many")
    with pytest.raises(ValueError, match="num_humans is required with humans = 'fixed'"):
        human_prior("fixed")
    with pytest.raises(ValueError, match="num_humans is required with humans = 'fixed' and only"):
        human_prior("dp", num_humans=3)
    with pytest.raises(ValueError, match="num_humans must be an integer >= 1, got 0"):
        human_prior("fixed", num_humans=0)
    with pytest.raises(ValueError, match="alpha_h is a setting of humans = 'dp' or 'fixed'"):
        human_prior("per_object", alpha_h=2.0)
    for bad in (0.0, -1.0, float("nan"), float("inf"), True, "1"):
        with pytest.raises(ValueError, match="alpha_h must be a finite number > 0"):
            DirichletProcess(bad)
    with pytest.raises(ValueError, match="humans must be a HumanPrior"):
        GibbsProblem(make_candidates(C, seed=3), prior=PRIOR, humans="fixed")
    problem, position, yaw, theta, omega = tiny("per_object")
    with pytest.raises(ValueError, match="per_object"):
        init_state(problem, position, yaw, theta, omega, torch.Generator(),
                   z=torch.zeros(N, dtype=torch.long))
    problem, position, yaw, theta, omega = tiny("fixed", 2)
    state = init_state(problem, position, yaw, theta, omega, torch.Generator())
    with pytest.raises(ValueError, match="DP human prior only"):
        state.to_model_state()


# -- the prior types' own numbers ---------------------------------------------------------
PRIORS = [DirichletProcess(0.7), FixedHumans(3, alpha=2.5), PerObjectHumans(), NoHumans()]


@pytest.mark.parametrize("prior", PRIORS, ids=lambda p: p.name)
def test_log_prior_is_the_formula_written_out(prior):
    """log p(z) for every prior (the humans' B_h term is the chain's: the kernels' log
    joint against the Pyro model in test_gibbs checks it)."""
    num_objects = 5
    z = torch.tensor([0, 2, 0, 1, 2]) if prior.resamples_assignments else torch.arange(5)
    counts = torch.bincount(z, minlength=prior.num_slots(num_objects))
    value = float(prior.log_prior(counts, num_objects, DT))
    if isinstance(prior, DirichletProcess):  # K = 3 tables of sizes 2, 1, 2
        expected = (3 * math.log(0.7) + math.lgamma(0.7) - math.lgamma(5.7)
                    + math.lgamma(2) + math.lgamma(1) + math.lgamma(2))
        assert value == pytest.approx(float(log_eppf(counts, torch.tensor(0.7, dtype=DT))),
                                      abs=1e-12)
    elif isinstance(prior, FixedHumans):  # Dirichlet(a, a, a), a = 2.5 / 3, counts 2, 1, 2
        a = 2.5 / 3
        expected = (math.lgamma(2.5) - math.lgamma(2.5 + 5)
                    + sum(math.lgamma(n + a) - math.lgamma(a) for n in (2, 1, 2)))
    elif isinstance(prior, PerObjectHumans):
        expected = 0.0
    else:
        expected = 0.0
    assert value == pytest.approx(expected, abs=1e-10)


def test_slots_starts_and_settings():
    generator = torch.Generator().manual_seed(0)
    device = torch.device("cpu")
    dp, fixed, per_object, _ = PRIORS
    assert [p.num_slots(6) for p in PRIORS] == [6, 3, 6, 6]
    assert [p.truncated_slots(6, 10) for p in PRIORS] == [6, 3, 6, 0]
    assert [dp.truncated_slots(n, 4) for n in (1, 3, 9)] == [2, 3, 4]
    assert dp.initial_assignment(4, generator, device).tolist() == [0, 1, 2, 3]
    state = generator.get_state()
    z = fixed.initial_assignment(50, generator, device)
    assert not torch.equal(state, generator.get_state())  # it draws
    assert set(z.tolist()) == {0, 1, 2}
    with pytest.raises(ValueError, match=r"z must lie in \[0, 3\)"):
        fixed.check_assignment(torch.tensor([0, 3]), 2)
    assert dp.new_slot_log_weight(3) == pytest.approx(math.log(0.7 / 3))
    assert fixed.slot_concentration == pytest.approx(2.5 / 3)
    assert (dp.opens_slots, fixed.opens_slots) == (True, False)
    assert [p.resamples_assignments for p in PRIORS] == [True, True, False, False]
    assert [p.has_humans for p in PRIORS] == [True, True, True, False]
    for prior in PRIORS:
        settings = prior.settings()
        assert human_prior(**settings) == prior
        assert HUMAN_PRIORS[settings["humans"]] is type(prior)
    assert fixed.settings() == {"humans": "fixed", "num_humans": 3, "alpha_h": 2.5}
    assert per_object.settings() == {"humans": "per_object"}
