"""Class-aware sharing of humans (:mod:`ilcrf_pyro.sharing`): the factor and its terms
written out, the affinity's estimate by hand, the learning loop that estimates it (and
on planted rooms recovers who uses what), its place in the saved results, the test
chains and the errors. The kernels' conditionals under it are checked against the Pyro
model and exact enumeration in ``test_gibbs.py`` and ``test_human_priors.py``."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from test_gibbs import (
    DT,
    PRIOR,
    SHARING,
    make_candidates,
    make_objects,
    pair_sharing,
    sharp_theta,
)
from test_learning import ROOM_SIDE, SEVERAL_THETA, objects_around

from ilcrf_pyro.arrangement.algorithm import ArrangementTask
from ilcrf_pyro.arrangement.engines import chain_nodes
from ilcrf_pyro.arrangement.fitted import FittedModel
from ilcrf_pyro.arrangement.placements import placement_candidates
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.human_priors import FixedHumans, PerObjectHumans
from ilcrf_pyro.humans import STANDING, human_candidates
from ilcrf_pyro.inference import GibbsProblem, init_state
from ilcrf_pyro.learning import LearnedAffordances, LearningSettings, fit_affordances
from ilcrf_pyro.model import ilcrf_model
from ilcrf_pyro.scene import Scene
from ilcrf_pyro.sharing import (
    SHARING_PSEUDO_PAIRS,
    check_affinity,
    sharing_affinity,
    sharing_log_factor,
    slot_affinity,
)
from ilcrf_pyro.spec import load_model

A3 = torch.tensor([[0.9, -1.2, 0.3], [-1.2, -0.4, 0.7], [0.3, 0.7, 0.0]], dtype=DT)


@pytest.mark.parametrize("seed", range(4))
def test_factor_and_slot_terms_are_the_sums_written_out(seed):
    """The factor is the sum over pairs with one human (any slot labels); a slot's term is
    what the factor gains when object i joins that slot."""
    rng = np.random.default_rng(seed)
    z = torch.tensor(rng.integers(0, 4, 7))
    omega = torch.tensor(rng.integers(0, 3, 7))
    factor = float(sharing_log_factor(z, omega, A3))
    assert factor == pytest.approx(pair_sharing(z.tolist(), omega.tolist(), A3), abs=1e-12)
    relabelled = torch.tensor([3, 0, 2, 1])[z]
    assert float(sharing_log_factor(relabelled, omega, A3)) == pytest.approx(factor, abs=1e-12)
    for i in range(7):
        terms = slot_affinity(A3, z, omega, i, 5)
        for k in range(5):
            moved = z.clone()
            moved[i] = k
            alone = z.clone()
            alone[i] = 9  # object i on a human of its own
            gain = float(sharing_log_factor(moved, omega, A3) - sharing_log_factor(
                alone, omega, A3))
            assert float(terms[k]) == pytest.approx(gain, abs=1e-12)


def test_affinity_is_the_shrunk_log_lift_of_each_pair():
    """Two rooms written out by hand: counts of ordered pairs, the overall rate, the
    shrunk log lift; symmetric, linear in the strength, zero without any sharing."""
    z = [torch.tensor([0, 0, 1, 1]), torch.tensor([0, 1, 0])]
    classes = [torch.tensor([0, 1, 2, 2]), torch.tensor([0, 0, 1])]
    shared = np.zeros((3, 3))
    total = np.zeros((3, 3))
    for labels, cls in zip(z, classes, strict=True):
        for i, j in itertools.permutations(range(len(labels)), 2):
            total[cls[i], cls[j]] += 1
            shared[cls[i], cls[j]] += int(labels[i] == labels[j])
    rate = shared.sum() / total.sum()
    beta = SHARING_PSEUDO_PAIRS
    expected = np.log((shared + beta * rate) / (total + beta)) - math.log(rate)
    got = sharing_affinity(z, classes, 3, 1.0)
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-12)
    assert got.dtype == torch.float64 and torch.equal(got, got.T)
    assert float(got[0, 1]) > 0 > float(got[0, 2])  # (0, 1): 2 of 3 pairs, (0, 2): 0 of 2
    np.testing.assert_allclose(sharing_affinity(z, classes, 3, 2.5).numpy(), 2.5 * expected,
                               atol=1e-12)
    assert not sharing_affinity(z, classes, 3, 0.0).any()
    alone = [torch.arange(4), torch.arange(3)]
    assert not sharing_affinity(alone, classes, 3, 1.0).any()


def test_the_pyro_model_carries_the_factor():
    """``ilcrf_model(sharing=A)`` has a ``sharing`` site whose log factor is the pairs'
    sum; without a fixed omega it is refused."""
    import pyro
    from pyro import poutine

    candidates = make_candidates(5, seed=1)
    position, yaw = make_objects(4, seed=1)
    omega = torch.tensor([0, 1, 0, 1])
    z = torch.tensor([0, 0, 1, 0])
    data = {"z": z, "h": torch.tensor([1, 3, 0, 2])}
    trace = poutine.trace(poutine.condition(ilcrf_model, data=data)).get_trace(
        position, yaw, candidates, alpha_h=1.0, alpha_psi=1.0, prior=PRIOR, omega=omega,
        num_types=2, sharing=SHARING)
    site = trace.nodes["sharing"]
    assert float(site["fn"].log_prob(site["value"]).sum()) == pytest.approx(
        pair_sharing(z.tolist(), omega.tolist(), SHARING), abs=1e-12)
    with pyro.poutine.block(), pytest.raises(ValueError, match="sharing needs a fixed omega"):
        ilcrf_model(position, yaw, candidates, alpha_h=1.0, alpha_psi=1.0, prior=PRIOR,
                    num_types=4, sharing=torch.zeros(4, 4, dtype=DT))


def test_bad_affinities_and_settings_are_named():
    candidates = make_candidates(4, seed=2)
    position, yaw = make_objects(3, seed=2)
    for bad, message in [(torch.tensor([[0.0, 1.0], [2.0, 0.0]]), "must be symmetric"),
                         (torch.zeros(2, 3), r"shape \(2, 2\)"),
                         (torch.tensor([[math.nan]]), "must be finite"),
                         (np.zeros((2, 2)), "floating torch.Tensor"),
                         (torch.zeros(2, 2, dtype=torch.long), "floating torch.Tensor")]:
        with pytest.raises(ValueError, match=message):
            check_affinity(bad)
        with pytest.raises(ValueError, match=message):
            GibbsProblem(candidates, prior=PRIOR, sharing=bad)
    with pytest.raises(ValueError, match="sharing needs omega_mode='fixed'"):
        GibbsProblem(candidates, prior=PRIOR, omega_mode="types", sharing=SHARING)
    with pytest.raises(ValueError, match="humans='per_object' does not resample z"):
        GibbsProblem(candidates, prior=PRIOR, humans=PerObjectHumans(), sharing=SHARING)
    problem = GibbsProblem(candidates, prior=PRIOR, sharing=A3)
    with pytest.raises(ValueError, match=r"sharing is \(3, 3\), theta has 2 types"):
        init_state(problem, position, yaw, sharp_theta(2), torch.tensor([0, 1, 0]),
                   torch.Generator().manual_seed(0))
    for bad in (-1.0, math.inf, True, "1"):
        with pytest.raises(ValueError, match="sharing must be a finite number >= 0"):
            LearningSettings(sharing=bad)
    assert GibbsProblem(candidates, prior=PRIOR, humans=FixedHumans(2, 1.0),
                        sharing=SHARING).sharing.dtype == candidates.reference_points().dtype


def persona_rooms(num_rooms: int, seed: int = 0) -> list[Scene]:
    """7 x 7 m rooms, each with two standing humans 1-2 m apart: the first uses two
    laptops and two lamps, the second two tvs (objects drawn from psi_ho around them,
    :data:`~test_learning.SEVERAL_THETA`); an object's id says whose it is (``_a``/``_b``)."""
    rng = np.random.default_rng(seed)
    extent = ((0.0, 0.0), (ROOM_SIDE, 0.0), (ROOM_SIDE, ROOM_SIDE), (0.0, ROOM_SIDE))
    candidates = human_candidates(Scene("empty", "test", extent), 0.5, 8)
    reference = candidates.reference_points().numpy()
    upright = np.flatnonzero(candidates.pose.numpy() == STANDING[0])
    rooms = []
    for s in range(num_rooms):
        first = int(rng.choice(upright))
        second = first
        while not 1.0 < np.linalg.norm(reference[first, :2] - reference[second, :2]) < 2.0:
            second = int(rng.choice(upright))
        objects = (objects_around(first, candidates, {k: SEVERAL_THETA[k] for k in
                                                      ("laptop", "lamp")}, 2, rng, tag="_a")
                   + objects_around(second, candidates, {"tv": SEVERAL_THETA["tv"]}, 2, rng,
                                    tag="_b"))
        rooms.append(Scene(f"persona_{s:02d}", "test", extent, (), tuple(objects)))
    return rooms


def pair_accuracy(learned: LearnedAffordances) -> float:
    """Share of the pairs of objects of a room whose 'one human or two' the final chains
    get right against the planted users."""
    hits = total = 0
    for chain in learned.chains:
        user = [name.split("_")[1] for name in chain["object_ids"]]
        z = chain["z"].tolist()
        for i, j in itertools.combinations(range(len(z)), 2):
            hits += (z[i] == z[j]) == (user[i] == user[j])
            total += 1
    return hits / total


@pytest.fixture(scope="module")
def personas() -> list[Scene]:
    return persona_rooms(16)


def fit_personas(rooms, **kwargs) -> LearnedAffordances:
    return fit_affordances(rooms, grid_step=0.5, num_yaws=8, num_iterations=10,
                           progress=False, **kwargs)


@pytest.mark.parametrize("seed", [0, 1])
def test_learning_with_sharing_recovers_who_uses_what(personas, seed):
    """On planted rooms where one person uses the laptops and lamps and another, 1-2 m
    away, the tvs, the class-blind DP puts about a third of the pairs wrong (measured
    0.69 / 0.68 right at seeds 0 / 1); learning with sharing = 1 and 2 gets 0.84 / 0.87
    and 0.97 / 1.00 right, and its affinity says laptops go with lamps, not tvs."""
    plain = fit_personas(personas, seed=seed)
    assert plain.sharing is None and plain.settings["sharing"] == 0.0
    assert pair_accuracy(plain) < 0.75
    for strength, floor in ((1.0, 0.8), (2.0, 0.93)):
        shared = fit_personas(personas, seed=seed, sharing=strength)
        assert pair_accuracy(shared) > floor
        classes = shared.classes
        laptop = classes.index("laptop")
        affinity = shared.sharing
        assert float(affinity[laptop, classes.index("lamp")]) > 0 > float(
            affinity[laptop, classes.index("tv")])


def test_the_estimate_is_read_off_the_final_chains_and_kept(personas, tmp_path):
    """The kept A is sharing_affinity of the final chains' z and classes; same seed, same
    A; it is saved, loaded and resumed with the run, and a resume with another strength is
    refused."""
    learned = fit_personas(personas, seed=3, sharing=1.5)
    index = {name: m for m, name in enumerate(learned.classes)}
    category = {obj.id: obj.category for room in personas for obj in room.objects}
    classes = [torch.tensor([index[category[i]] for i in chain["object_ids"]])
               for chain in learned.chains]
    expected = sharing_affinity([chain["z"] for chain in learned.chains], classes,
                                len(learned.classes), 1.5)
    torch.testing.assert_close(learned.sharing, expected, rtol=0, atol=1e-12)
    assert torch.equal(fit_personas(personas, seed=3, sharing=1.5).sharing, learned.sharing)
    half = fit_affordances(personas, grid_step=0.5, num_yaws=8, num_iterations=5, seed=3,
                           sharing=1.5, progress=False)
    loaded = LearnedAffordances.load(half.save(tmp_path / "half.pt"))
    assert loaded.settings["sharing"] == 1.5 and torch.equal(loaded.sharing, half.sharing)
    resumed = fit_affordances(personas, num_iterations=5, resume=loaded, progress=False)
    assert torch.equal(resumed.sharing, learned.sharing)
    assert all(torch.equal(a["z"], b["z"]) for a, b in zip(resumed.chains, learned.chains,
                                                             strict=True))
    with pytest.raises(ValueError, match=r"resume: sharing=1\.0 differs"):
        fit_affordances(personas, num_iterations=1, resume=loaded, sharing=1.0,
                        progress=False)


def test_the_arrangement_chain_and_the_model_file_carry_it(tmp_path):
    """``[learning] sharing`` reaches the fitted model, its saved file and the test chain's
    problem (ILCRF-NSH never resamples z, so its chain has none); the stock engines, which
    enumerate z one object at a time, refuse it by name."""
    rooms = make_synthetic(6, seed=0)
    living_room = make_synthetic(2, seed=50)[0].without_objects({"laptop"})
    learning = {"num_iterations": 2, "grid_step": 0.5, "num_yaws": 4, "sharing": 1.0}

    def task(model) -> ArrangementTask:
        places = placement_candidates(living_room, "laptop", model.support,
                                      grid_step=model.spec.arrangement.grid_step, num_yaws=2)
        return ArrangementTask(living_room, ["laptop"], [places], model)

    model = FittedModel.fit(load_model("ilcrf").with_settings(learning=learning), rooms)
    assert model.affordances.sharing is not None
    again = FittedModel.load(model.save(tmp_path / "model.pt"))
    assert torch.equal(again.affordances.sharing, model.affordances.sharing)
    problem = chain_nodes(task(again), again.context).problem
    torch.testing.assert_close(problem.sharing,
                               model.affordances.sharing.to(problem.sharing.dtype))
    nsh = FittedModel.fit(load_model("ilcrf_nsh").with_settings(learning=learning), rooms)
    assert chain_nodes(task(nsh), None).problem.sharing is None
    plain = FittedModel.fit(load_model("ilcrf").with_settings(
        learning={**learning, "sharing": 0.0}), rooms)
    assert plain.affordances.sharing is None
    assert chain_nodes(task(plain), plain.context).problem.sharing is None
    with pytest.raises(ValueError, match=r"sharing = 1\.0 couples the objects' z"):
        load_model("ilcrf").with_settings(engine="nuts", learning=learning)
