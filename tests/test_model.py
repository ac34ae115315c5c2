"""The ILCRF Pyro model: CRP/EPPF, trace vs direct log joint, Neal Alg. 8 ratios, prior draws."""

from __future__ import annotations

import math

import pyro
import pyro.distributions as dist
import pytest
import torch
from pyro import poutine
from scipy import stats

from ilcrf_pyro.affordances import (
    ANGLE_COLUMNS,
    REAL_COLUMNS,
    AffordanceParams,
    AffordancePrior,
    affordance_log_density,
    relative_features,
)
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.model import (
    AffordanceBase,
    CRPPartition,
    ILCRFState,
    canonicalize,
    ilcrf_model,
    is_canonical,
    log_joint,
    log_joint_direct,
)

DTYPE = torch.float64
BELL = (1, 2, 5, 15, 52, 203)
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def set_partitions(num_items: int) -> torch.Tensor:
    """All canonical labellings (restricted growth strings) of ``num_items`` items."""
    strings = [[0]]
    for _ in range(num_items - 1):
        strings = [[*s, k] for s in strings for k in range(max(s) + 2)]
    return torch.tensor(strings, dtype=torch.long)


def scene(num_objects: int, num_candidates: int, seed: int, device="cpu"):
    """Random objects and an explicit candidate set, float64."""
    g = torch.Generator().manual_seed(seed)
    position = torch.rand(num_objects, 3, generator=g, dtype=DTYPE) * torch.tensor([4.0, 4.0, 1.5])
    yaw = (torch.rand(num_objects, generator=g, dtype=DTYPE) * 2 - 1) * math.pi
    candidates = HumanCandidates.from_tensors(
        torch.rand(num_candidates, 2, generator=g, dtype=DTYPE) * 4.0,
        torch.where(torch.rand(num_candidates, generator=g) < 0.3, 0.45, 0.0).to(DTYPE),
        (torch.rand(num_candidates, generator=g, dtype=DTYPE) * 2 - 1) * math.pi,
        torch.randint(0, 6, (num_candidates,), generator=g), dtype=DTYPE)
    return position.to(device), yaw.to(device), candidates.to(device)


def narrow_prior(device="cpu") -> AffordancePrior:
    """A prior whose draws give moderate log psi (wide ones give |log psi| ~ 1e6)."""
    return AffordancePrior(loc=torch.tensor([0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]),
                           scale=0.5, dtype=DTYPE, device=device)


def random_state(num_objects: int, num_candidates: int, seed: int, prior: AffordancePrior,
                 num_types: int | None = None) -> ILCRFState:
    pyro.set_rng_seed(seed)
    z = CRPPartition(torch.tensor(1.5, dtype=DTYPE), num_objects).sample()
    omega = CRPPartition(torch.tensor(0.8, dtype=DTYPE), num_objects).sample()
    h = torch.randint(0, num_candidates, (num_objects,))
    theta = prior.sample(num_objects if num_types is None else num_types)
    return ILCRFState(z.to(prior.loc.device), h.to(prior.loc.device),
                      omega.to(prior.loc.device), theta)


# --------------------------------------------------------------------------- CRP / EPPF


@pytest.mark.parametrize("alpha", [0.05, 0.7, 1.0, 3.0, 25.0])
@pytest.mark.parametrize("num_items", range(1, 7))
def test_eppf_sums_to_one_over_all_partitions(num_items, alpha):
    partitions = set_partitions(num_items)
    assert partitions.shape[0] == BELL[num_items - 1]
    log_p = CRPPartition(torch.tensor(alpha, dtype=DTYPE), num_items).log_prob(partitions)
    assert torch.isfinite(log_p).all()
    assert abs(float(log_p.logsumexp(0))) < 1e-12


def test_eppf_hand_value_and_non_canonical_labels():
    # (0, 0, 1), alpha = 2: alpha^2 Gamma(2) / Gamma(5) * Gamma(2) Gamma(1) = 4 / 24.
    crp = CRPPartition(torch.tensor(2.0, dtype=DTYPE), 3)
    assert float(crp.log_prob(torch.tensor([0, 0, 1]))) == pytest.approx(math.log(1 / 6), 1e-12)
    non_canonical = torch.tensor([1, 1, 0])
    with pytest.raises(ValueError):
        crp.log_prob(non_canonical)
    unchecked = CRPPartition(torch.tensor(2.0, dtype=DTYPE), 3, validate_args=False)
    assert unchecked.log_prob(non_canonical) == -math.inf
    assert unchecked.log_prob(torch.tensor([0, 1, 3])) == -math.inf


def test_crp_sampler_matches_eppf():
    num_items, num_samples = 4, 20_000
    partitions = set_partitions(num_items)
    for alpha in (0.5, 2.0):
        crp = CRPPartition(torch.tensor(alpha, dtype=DTYPE), num_items)
        pyro.set_rng_seed(0)
        samples = crp.sample((num_samples,))
        assert samples.shape == (num_samples, num_items) and samples.dtype == torch.long
        assert is_canonical(samples).all()
        index = (samples[:, None, :] == partitions[None]).all(-1).long().argmax(-1)
        empirical = torch.bincount(index, minlength=len(partitions)).to(DTYPE) / num_samples
        total_variation = 0.5 * float((empirical - crp.log_prob(partitions).exp()).abs().sum())
        assert total_variation < 0.03, (alpha, total_variation)


def test_crp_batch_shapes_and_seed():
    crp = CRPPartition(torch.tensor([0.5, 1.0, 4.0], dtype=DTYPE), 5)
    assert crp.batch_shape == (3,) and crp.event_shape == (5,)
    pyro.set_rng_seed(7)
    first = crp.sample((2,))
    pyro.set_rng_seed(7)
    assert torch.equal(first, crp.sample((2,)))
    assert first.shape == (2, 3, 5) and crp.log_prob(first).shape == (2, 3)
    assert crp.expand((4, 3)).sample().shape == (4, 3, 5)


def test_canonicalize_permutes_slots_with_labels():
    labels = torch.tensor([3, 3, 0, 4, 0, 1])
    canonical, order = canonicalize(labels)
    assert canonical.tolist() == [0, 0, 1, 2, 1, 3]
    assert order.tolist() == [3, 0, 4, 1, 2, 5]
    assert torch.equal(order[canonical], labels)
    assert torch.equal(canonicalize(canonical)[0], canonical)
    wider, order = canonicalize(torch.tensor([5, 2]), num_slots=7)
    assert wider.tolist() == [0, 1] and sorted(order.tolist()) == list(range(7))


def test_affordance_base_is_normal_and_von_mises():
    prior = AffordancePrior(loc=torch.linspace(-1, 1, 8), scale=torch.linspace(0.5, 3, 8),
                            dtype=DTYPE)
    theta = prior.sample(6).unconstrained
    real, angle = list(REAL_COLUMNS), list(ANGLE_COLUMNS)
    # scipy for the von Mises: torch's VonMises normaliser is a polynomial fit (~1e-8 off).
    von_mises = stats.vonmises.logpdf(theta[:, angle].numpy(), prior.scale[angle].pow(-2).numpy(),
                                      loc=prior.loc[angle].numpy())
    expected = (dist.Normal(prior.loc[real], prior.scale[real]).log_prob(theta[:, real]).sum(-1)
                + torch.from_numpy(von_mises).sum(-1))
    torch.testing.assert_close(AffordanceBase(prior).log_prob(theta), expected, rtol=0,
                               atol=1e-10)
    pyro.set_rng_seed(5)
    draw = AffordanceBase(prior).expand((4,)).sample((2,))
    assert draw.shape == (2, 4, 8) and draw.dtype == DTYPE


# --------------------------------------------------------------------------- log joint


@pytest.mark.parametrize(("num_objects", "num_candidates", "alpha_h", "alpha_psi"), [
    (1, 1, 1.0, 1.0), (3, 5, 0.3, 2.0), (7, 40, 2.5, 0.5), (12, 17, 10.0, 1.0),
])
def test_trace_log_joint_equals_direct(num_objects, num_candidates, alpha_h, alpha_psi):
    prior = narrow_prior()
    position, yaw, candidates = scene(num_objects, num_candidates, seed=num_objects)
    kwargs = dict(alpha_h=alpha_h, alpha_psi=alpha_psi, prior=prior)
    for seed in range(5):
        state = random_state(num_objects, num_candidates, seed, prior)
        traced = log_joint(state, position, yaw, candidates, **kwargs)
        direct = log_joint_direct(state, position, yaw, candidates, **kwargs)
        assert traced.dtype == DTYPE and traced.shape == ()
        assert abs(float(traced - direct)) < 1e-6, (float(traced), float(direct))


def test_log_joint_fixed_omega_and_object_potentials():
    num_objects, num_candidates, num_types = 6, 9, 10
    prior = narrow_prior()
    position, yaw, candidates = scene(num_objects, num_candidates, seed=3)
    state = random_state(num_objects, num_candidates, 4, prior, num_types=num_types)
    classes = torch.tensor([9, 2, 9, 0, 5, 2])  # class indices: not a canonical labelling
    state = ILCRFState(state.z, state.h, classes, state.theta)

    def pair_potentials(obj_position, obj_yaw):
        return -torch.cdist(obj_position, obj_position) + obj_yaw[:, None] * obj_yaw[None, :]

    kwargs = dict(alpha_h=0.9, alpha_psi=1.3, prior=prior, omega_fixed=True)
    plain = log_joint(state, position, yaw, candidates, **kwargs)
    assert abs(float(plain - log_joint_direct(state, position, yaw, candidates,
                                              **kwargs))) < 1e-6
    hooked = log_joint(state, position, yaw, candidates, **kwargs,
                       object_potentials=pair_potentials)
    upper = pair_potentials(position, yaw).triu(1).sum()
    assert abs(float(hooked - plain - upper)) < 1e-9
    assert abs(float(hooked - log_joint_direct(state, position, yaw, candidates, **kwargs,
                                               object_potentials=pair_potentials))) < 1e-6
    scalar = log_joint(state, position, yaw, candidates, **kwargs,
                       object_potentials=lambda p, y: torch.tensor(-2.5, dtype=DTYPE))
    assert abs(float(scalar - plain + 2.5)) < 1e-9
    trace = poutine.trace(ilcrf_model).get_trace(
        position, yaw, candidates, alpha_h=0.9, alpha_psi=1.3, prior=prior, omega=classes,
        num_types=num_types)
    assert "omega" not in trace.nodes


def test_log_joint_is_invariant_to_relabelling():
    prior = narrow_prior()
    position, yaw, candidates = scene(5, 8, seed=11)
    theta = prior.sample(5)
    state = ILCRFState(torch.tensor([0, 1, 0, 2, 1]), torch.tensor([7, 3, 3, 0, 5]),
                       torch.tensor([0, 0, 1, 1, 2]), theta)
    # Old slot k becomes slot permutation[k]: a non-canonical labelling of the same state.
    permutation = torch.tensor([3, 0, 4, 1, 2])
    back = permutation.argsort()
    shuffled = ILCRFState(permutation[state.z], state.h[back], permutation[state.omega],
                          AffordanceParams(theta.unconstrained[back]))
    kwargs = dict(alpha_h=1.2, alpha_psi=0.7, prior=prior)
    with pytest.raises(ValueError, match=r"state\.z must be a canonical"):
        log_joint(shuffled, position, yaw, candidates, **kwargs)
    relabelled = shuffled.canonical()
    assert torch.equal(relabelled.z, state.z) and torch.equal(relabelled.omega, state.omega)
    assert torch.equal(relabelled.h[:3], state.h[:3])
    torch.testing.assert_close(log_joint(relabelled, position, yaw, candidates, **kwargs),
                               log_joint(state, position, yaw, candidates, **kwargs),
                               rtol=0, atol=1e-9)


def test_unoccupied_slots_are_constant_or_separate():
    prior = narrow_prior()
    position, yaw, candidates = scene(5, 9, seed=13)
    theta = prior.sample(5)
    z, omega = torch.tensor([0, 1, 0, 1, 2]), torch.tensor([0, 0, 1, 0, 1])
    kwargs = dict(alpha_h=1.1, alpha_psi=0.9, prior=prior)
    base = log_joint(ILCRFState(z, torch.tensor([1, 2, 3, 4, 5]), omega, theta), position, yaw,
                     candidates, **kwargs)
    # Humans 3 and 4 are unoccupied: B_h gives them log(1/C) whatever their value.
    other_h = ILCRFState(z, torch.tensor([1, 2, 3, 8, 0]), omega, theta)
    assert float(log_joint(other_h, position, yaw, candidates, **kwargs)) == pytest.approx(
        float(base), abs=1e-12)
    # Types 2-4 are unoccupied: they add their own log B_psi and nothing else.
    other = theta.unconstrained.clone()
    other[2:] = prior.sample(3).unconstrained
    other_theta = ILCRFState(z, torch.tensor([1, 2, 3, 4, 5]), omega, AffordanceParams(other))
    shift = prior.log_prob(AffordanceParams(other[2:])).sum() - prior.log_prob(theta[2:]).sum()
    assert float(log_joint(other_theta, position, yaw, candidates, **kwargs) - base) == \
        pytest.approx(float(shift), abs=1e-9)


def test_log_joint_gradient_in_theta_matches_direct():
    prior = narrow_prior()
    position, yaw, candidates = scene(6, 7, seed=17)
    state = random_state(6, 7, 3, prior)
    kwargs = dict(alpha_h=1.0, alpha_psi=1.0, prior=prior)
    grads = []
    for fn in (log_joint, log_joint_direct):
        theta = state.theta.unconstrained.clone().requires_grad_(True)
        moved = ILCRFState(state.z, state.h, state.omega, AffordanceParams(theta))
        fn(moved, position, yaw, candidates, **kwargs).backward()
        grads.append(theta.grad)
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-9, atol=1e-9)


def test_conditioning_on_a_non_canonical_partition_raises():
    prior = narrow_prior()
    position, yaw, candidates = scene(3, 4, seed=1)
    model = poutine.condition(ilcrf_model, data={"z": torch.tensor([1, 0, 0])})
    with pytest.raises(ValueError, match="support"):
        poutine.trace(model).get_trace(position, yaw, candidates, alpha_h=1.0, alpha_psi=1.0,
                                       prior=prior).log_prob_sum()


# --------------------------------------------------------------------------- Neal Alg. 8


def neal_destinations(labels: torch.Tensor, i: int) -> list[tuple[int, float | None]]:
    """Algorithm 8 moves of item i: ``(label, n_{-i,k})`` for each occupied table, and
    ``(label, None)`` for the new table (weight alpha): i's own slot if i sits alone
    (its old value is the auxiliary draw), else the first unoccupied slot."""
    counts = torch.bincount(labels, minlength=labels.shape[0])
    counts[labels[i]] -= 1
    moves = [(k, float(n)) for k, n in enumerate(counts.tolist()) if n > 0]
    new = int(labels[i]) if counts[labels[i]] == 0 else int((counts == 0).nonzero()[0, 0])
    return [*moves, (new, None)]


def log_psi(position, yaw, candidates, i: int, candidate: int, theta, type_: int) -> float:
    """log psi_{type}(x_i, h = candidate), straight from the affordance density."""
    reference = candidates.reference_points()[candidate]
    features = relative_features(position[i], yaw[i], reference, candidates.yaw[candidate])
    return float(affordance_log_density(features, theta[type_]).squeeze())


@pytest.mark.parametrize("seed", range(3))
def test_z_conditional_is_neal_algorithm_8(seed):
    num_objects, num_candidates, alpha_h = 6, 10, 1.7
    prior = narrow_prior()
    position, yaw, candidates = scene(num_objects, num_candidates, seed=20 + seed)
    state = random_state(num_objects, num_candidates, seed, prior)
    kwargs = dict(alpha_h=alpha_h, alpha_psi=0.6, prior=prior)
    for i in range(num_objects):
        joint, expected = [], []
        for label, count in neal_destinations(state.z, i):
            z = state.z.clone()
            z[i] = label
            moved = ILCRFState(z, state.h, state.omega, state.theta).canonical()
            joint.append(float(log_joint_direct(moved, position, yaw, candidates, **kwargs)))
            weight = alpha_h if count is None else count
            expected.append(math.log(weight) + log_psi(position, yaw, candidates, i,
                                                       int(state.h[label]), state.theta,
                                                       int(state.omega[i])))
        joint, expected = torch.tensor(joint, dtype=DTYPE), torch.tensor(expected, dtype=DTYPE)
        # Differences of the log joint are the Algorithm 8 log weights (the
        # common denominator N - 1 + alpha cancels), so the conditionals agree.
        torch.testing.assert_close(joint - joint[0], expected - expected[0], rtol=0, atol=1e-8)
        torch.testing.assert_close(joint.softmax(0), expected.softmax(0), rtol=0, atol=1e-10)
    traced = log_joint(state, position, yaw, candidates, **kwargs)
    assert abs(float(traced - log_joint_direct(state, position, yaw, candidates,
                                               **kwargs))) < 1e-6


def test_omega_conditional_is_neal_algorithm_8():
    num_objects, num_candidates, alpha_psi = 7, 6, 0.45
    prior = narrow_prior()
    position, yaw, candidates = scene(num_objects, num_candidates, seed=31)
    state = random_state(num_objects, num_candidates, 9, prior)
    kwargs = dict(alpha_h=2.0, alpha_psi=alpha_psi, prior=prior)
    for i in range(num_objects):
        joint, expected = [], []
        for label, count in neal_destinations(state.omega, i):
            omega = state.omega.clone()
            omega[i] = label
            moved = ILCRFState(state.z, state.h, omega, state.theta).canonical()
            joint.append(float(log_joint(moved, position, yaw, candidates, **kwargs)))
            weight = alpha_psi if count is None else count
            expected.append(math.log(weight) + log_psi(position, yaw, candidates, i,
                                                       int(state.h[state.z[i]]), state.theta,
                                                       label))
        joint, expected = torch.tensor(joint, dtype=DTYPE), torch.tensor(expected, dtype=DTYPE)
        torch.testing.assert_close(joint - joint[0], expected - expected[0], rtol=0, atol=1e-8)


# --------------------------------------------------------------------------- prior draws


@pytest.mark.parametrize("device", DEVICES)
def test_prior_samples_are_valid_reproducible_states(device):
    num_objects, num_candidates = 8, 12
    prior = narrow_prior(device)
    position, yaw, candidates = scene(num_objects, num_candidates, seed=5, device=device)
    kwargs = dict(alpha_h=1.5, alpha_psi=1.0, prior=prior)

    def draw(seed):
        pyro.set_rng_seed(seed)
        return poutine.trace(ilcrf_model).get_trace(position, yaw, candidates, **kwargs)

    trace = draw(0)
    state = trace.nodes["_RETURN"]["value"]
    assert isinstance(state, ILCRFState)
    for name in ("z", "h", "omega"):
        assert torch.equal(trace.nodes[name]["value"], getattr(state, name))
        assert getattr(state, name).device.type == torch.device(device).type
    assert state.theta.unconstrained.shape == (num_objects, 8)
    assert state.theta.dtype == DTYPE and torch.isfinite(state.theta.unconstrained).all()
    state.check(num_objects, num_candidates)
    assert abs(float(trace.log_prob_sum() - log_joint_direct(state, position, yaw, candidates,
                                                             **kwargs))) < 1e-6
    again = draw(0).nodes["_RETURN"]["value"]
    for name in ("z", "h", "omega"):
        assert torch.equal(getattr(again, name), getattr(state, name))
    assert torch.equal(again.theta.unconstrained, state.theta.unconstrained)
    others = [draw(seed).nodes["_RETURN"]["value"] for seed in range(1, 4)]
    assert any(not torch.equal(o.h, state.h) for o in others)


def test_predictive_draws_prior_scenes_and_refuses_parallel():
    """Pyro's Predictive draws prior states one at a time; parallel=True (vectorised
    draws) is not supported and says so instead of failing deep inside."""
    from pyro.infer import Predictive

    position, yaw, candidates = scene(5, 6, seed=9)
    kwargs = dict(alpha_h=1.0, alpha_psi=1.0, prior=narrow_prior())
    pyro.set_rng_seed(2)
    draws = Predictive(ilcrf_model, num_samples=4)(position, yaw, candidates, **kwargs)
    assert draws["h"].shape == (4, 5) and draws["theta"].shape == (4, 5, 8)
    assert ((draws["h"] >= 0) & (draws["h"] < 6)).all()
    with pytest.raises(ValueError, match=r"not batched.*parallel=True.*not supported"):
        Predictive(ilcrf_model, num_samples=4, parallel=True)(position, yaw, candidates,
                                                             **kwargs)


def test_given_theta_is_observed():
    prior = narrow_prior()
    position, yaw, candidates = scene(4, 5, seed=8)
    theta = prior.sample(6)
    pyro.set_rng_seed(1)
    trace = poutine.trace(ilcrf_model).get_trace(position, yaw, candidates, alpha_h=1.0,
                                                 alpha_psi=1.0, prior=prior, theta=theta)
    assert trace.nodes["theta"]["is_observed"]
    assert torch.equal(trace.nodes["_RETURN"]["value"].theta.unconstrained, theta.unconstrained)


# --------------------------------------------------------------------------- bad inputs


def test_bad_inputs_name_the_argument():
    prior = narrow_prior()
    position, yaw, candidates = scene(4, 5, seed=2)
    kwargs = dict(alpha_h=1.0, alpha_psi=1.0, prior=prior)

    def run(**changes):
        args = dict(obj_position=position, obj_yaw=yaw, candidates=candidates) | kwargs
        args |= changes
        ilcrf_model(args.pop("obj_position"), args.pop("obj_yaw"), args.pop("candidates"),
                    **args)

    nan_position = position.clone()
    nan_position[2, 1] = math.nan
    cases = [
        (dict(obj_position=position[:, :2]), "obj_position"),
        (dict(obj_position=nan_position), "obj_position of object 2"),
        (dict(obj_yaw=yaw[:3]), "obj_yaw"),
        (dict(obj_yaw=torch.full_like(yaw, math.inf)), "obj_yaw"),
        (dict(candidates=candidates.xy), "candidates"),
        (dict(alpha_h=0.0), "alpha_h"),
        (dict(alpha_h=-1.0), "alpha_h"),
        (dict(alpha_psi=math.nan), "alpha_psi"),
        (dict(alpha_psi=torch.ones(2)), "alpha_psi"),
        (dict(prior=None), "prior"),
        (dict(theta=prior.sample(3).unconstrained), "theta"),
        (dict(num_types=2), "num_types"),
        (dict(omega=torch.tensor([0, 1, 9, 0]), num_types=5), "omega"),
        (dict(omega=torch.tensor([0, 1])), "omega"),
        (dict(object_potentials=3.0), "object_potentials"),
        (dict(object_potentials=lambda p, y: torch.zeros(3)), "object_potentials"),
    ]
    for changes, name in cases:
        with pytest.raises(ValueError, match=name):
            run(**changes)


def test_bad_states_name_the_field():
    prior = narrow_prior()
    position, yaw, candidates = scene(4, 5, seed=2)
    theta = prior.sample(4)
    long = torch.tensor([0, 0, 1, 0])
    kwargs = dict(alpha_h=1.0, alpha_psi=1.0, prior=prior)
    with pytest.raises(ValueError, match=r"state\.h"):
        ILCRFState(long, torch.tensor([0, 1, -1, 2]), long, theta)
    with pytest.raises(ValueError, match=r"state\.omega"):
        ILCRFState(long, long, torch.tensor([0, 1, 2, 4]), theta)
    with pytest.raises(ValueError, match=r"state\.z"):
        ILCRFState(long.float(), long, long, theta)
    with pytest.raises(ValueError, match=r"state\.h"):
        ILCRFState(long, torch.tensor([0, 0, 5, 1]), long, theta).check(4, len(candidates))
    with pytest.raises(ValueError, match=r"state\.omega"):
        log_joint(ILCRFState(long, long, torch.tensor([1, 0, 0, 0]), theta), position, yaw,
                  candidates, **kwargs)
    good = ILCRFState(long, long, long, theta)
    for fn in (log_joint, log_joint_direct):
        with pytest.raises(ValueError, match="alpha_psi"):
            fn(good, position, yaw, candidates, alpha_h=1.0, alpha_psi=-2.0, prior=prior)
        with pytest.raises(ValueError, match="obj_position"):
            fn(good, position.tolist(), yaw, candidates, **kwargs)
        with pytest.raises(ValueError, match="state has 3 objects, the scene 4"):
            fn(ILCRFState(long[:3], long[:3], long[:3], theta), position, yaw, candidates,
               **kwargs)
