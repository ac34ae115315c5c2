"""Affordance learning (Section 4.4): parameter recovery, save/load, exact resume, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ilcrf_pyro.affordances import FIELDS
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.human_priors import DirichletProcess
from ilcrf_pyro.humans import human_candidates
from ilcrf_pyro.learning import AffordanceLearner, LearnedAffordances, fit_affordances
from ilcrf_pyro.scene import Scene, SceneObject

#: Known Theta per class (constrained), the data-generating affordances of the recovery test.
TRUE_THETA = {
    "laptop": dict(mu_d=math.log(0.5), sigma_d=0.15, mu_r=0.0, kappa_r=8.0, mu_o=3.1,
                   kappa_o=10.0, mu_v=-0.25, sigma_v=0.08),
    "lamp": dict(mu_d=math.log(1.8), sigma_d=0.2, mu_r=1.5, kappa_r=4.0, mu_o=0.0,
                 kappa_o=4.0, mu_v=0.3, sigma_v=0.15),
    "tv": dict(mu_d=math.log(3.0), sigma_d=0.1, mu_r=0.0, kappa_r=16.0, mu_o=3.1,
               kappa_o=20.0, mu_v=0.1, sigma_v=0.1),
}
ROOM_SIDE = 7.0
GRID = 0.5


def known_human_scenes(num_scenes: int = 30, per_class: int = 5, seed: int = 0) -> list[Scene]:
    """Empty rooms, each with one upright human at a random candidate of C and, around it,
    ``per_class`` objects per class of :data:`TRUE_THETA`, drawn from the affordance.

    (d, v) are drawn jointly with |v| < d (the horizontal distance must exist); for these
    Theta the truncation removes well under 1e-6 of the mass.
    """
    rng = np.random.default_rng(seed)
    extent = ((0.0, 0.0), (ROOM_SIDE, 0.0), (ROOM_SIDE, ROOM_SIDE), (0.0, ROOM_SIDE))
    candidates = human_candidates(Scene("empty", "test", extent), GRID, 8)
    reference = candidates.reference_points().double().numpy()
    yaws = candidates.yaw.double().numpy()
    upright = np.flatnonzero(candidates.pose.numpy() == 0)
    scenes = []
    for s in range(num_scenes):
        k = int(rng.choice(upright))
        objects = []
        for name, theta in TRUE_THETA.items():
            for j in range(per_class):
                d, v = math.inf, math.inf
                while abs(v) >= d:
                    d = rng.lognormal(theta["mu_d"], theta["sigma_d"])
                    v = rng.normal(theta["mu_v"], theta["sigma_v"])
                r = rng.vonmises(theta["mu_r"], theta["kappa_r"])
                o = rng.vonmises(theta["mu_o"], theta["kappa_o"])
                horizontal, bearing = math.sqrt(d * d - v * v), yaws[k] + r
                position = (reference[k, 0] + horizontal * math.cos(bearing),
                            reference[k, 1] + horizontal * math.sin(bearing), reference[k, 2] + v)
                objects.append(SceneObject(f"{name}_{j}", name, position, float(yaws[k] + o),
                                           (0.1, 0.1, 0.1)))
        scenes.append(Scene(f"known_{s:02d}", "test", extent, (), tuple(objects)))
    return scenes


@pytest.fixture(scope="module")
def recovered() -> LearnedAffordances:
    return fit_affordances(known_human_scenes(), num_iterations=12, grid_step=GRID,
                           humans=DirichletProcess(0.1), progress=False)


def recovery_errors(learned: LearnedAffordances) -> dict[str, dict[str, float]]:
    errors = {}
    for name, got in learned.constrained().items():
        true = TRUE_THETA[name]
        errors[name] = {
            "mu_d": abs(got["mu_d"] - true["mu_d"]) / abs(true["mu_d"]),
            "median_d": abs(math.exp(got["mu_d"] - true["mu_d"]) - 1.0),
            **{f: abs(got[f] / true[f] - 1.0) for f in ("kappa_r", "kappa_o", "sigma_d",
                                                         "sigma_v")},
        }
    return errors


def test_recovers_known_affordances(recovered):
    """Humans unknown (sampled over C ~ 3.5k candidates per room): Theta is recovered.

    mu_r and mu_o are not checked: rotating every human about its torso by the same
    angle leaves d, v and r - o unchanged, so only their difference is identified.
    The median distance exp(mu_d) is checked to 5%: an upright human and a slightly
    leaning one (stand_reach, torso 4 cm forward) explain the data almost equally well,
    which biases log d of the 0.5 m class by a few hundredths.
    """
    errors = recovery_errors(recovered)
    print({name: {k: round(v, 3) for k, v in e.items()} for name, e in errors.items()})
    assert recovered.classes == sorted(TRUE_THETA)
    assert recovered.counts == [150, 150, 150]
    for name, e in errors.items():
        assert e["median_d"] < 0.05, (name, e)
        assert max(e["kappa_r"], e["kappa_o"]) < 0.25, (name, e)
        assert max(e["sigma_d"], e["sigma_v"]) < 0.10, (name, e)
        if name != "laptop":
            assert e["mu_d"] < 0.05, (name, e)
    mu_v = dict(zip(recovered.classes, recovered.theta.mu_v.tolist(), strict=True))
    for name, theta in TRUE_THETA.items():
        assert mu_v[name] == pytest.approx(theta["mu_v"], abs=0.03)


def test_traces_finite_and_improving(recovered):
    trace = recovered.log_joint_trace
    assert len(trace) == len(recovered.num_humans_trace) == recovered.num_iterations == 12
    assert all(math.isfinite(x) for x in trace)
    assert trace[-1] > trace[0]
    assert all(n >= 1 for n in recovered.num_humans_trace)
    assert torch.isfinite(recovered.theta.unconstrained).all()


@pytest.fixture(scope="module")
def rooms() -> list[Scene]:
    return make_synthetic(4, seed=3)


def small_fit(rooms, **kwargs) -> LearnedAffordances:
    return fit_affordances(rooms, grid_step=0.5, num_yaws=4, progress=False, **kwargs)


def same(a: LearnedAffordances, b: LearnedAffordances) -> bool:
    chains_equal = all(torch.equal(x["z"], y["z"]) and torch.equal(x["h"], y["h"])
                       for x, y in zip(a.chains, b.chains, strict=True))
    return (torch.equal(a.theta.unconstrained, b.theta.unconstrained) and chains_equal
            and a.log_joint_trace == b.log_joint_trace
            and a.num_humans_trace == b.num_humans_trace and a.classes == b.classes)


def test_resume_equals_uninterrupted(rooms, tmp_path):
    whole = small_fit(rooms, num_iterations=6, seed=5)
    half = small_fit(rooms, num_iterations=3, seed=5)
    path = half.save(tmp_path / "half.pt")
    resumed = small_fit(rooms, num_iterations=3, resume=LearnedAffordances.load(path))
    assert same(whole, resumed)
    assert resumed.settings["seed"] == 5 and resumed.num_iterations == 6


def test_save_load_round_trip(rooms, tmp_path):
    learned = small_fit(rooms, num_iterations=2, min_count=3)
    loaded = LearnedAffordances.load(learned.save(tmp_path / "sub" / "aff.pt"))
    assert same(learned, loaded)
    assert loaded.counts == learned.counts and loaded.settings == learned.settings
    assert all(torch.equal(a["sitting"], b["sitting"])
               for a, b in zip(learned.chains, loaded.chains, strict=True))
    assert set(loaded.constrained()[loaded.classes[0]]) == set(FIELDS)
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["aff.pt"]  # no temp left


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no learned affordances"):
        LearnedAffordances.load(tmp_path / "missing.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match=r"garbage\.pt"):
        LearnedAffordances.load(garbage)
    other = tmp_path / "other.pt"
    torch.save({"format": "something else"}, other)
    with pytest.raises(ValueError, match="not a saved LearnedAffordances"):
        LearnedAffordances.load(other)
    truncated = tmp_path / "truncated.pt"
    torch.save({"format": "ilcrf_pyro.LearnedAffordances", "classes": ["a"]}, truncated)
    with pytest.raises(ValueError, match="corrupt"):
        LearnedAffordances.load(truncated)


def test_deterministic_and_seed_dependent(rooms):
    a, b = small_fit(rooms, num_iterations=2, seed=1), small_fit(rooms, num_iterations=2, seed=1)
    assert same(a, b)
    c = small_fit(rooms, num_iterations=2, seed=2)
    assert not same(a, c)


def test_classes_and_min_count(rooms):
    counts = {}
    for scene in rooms:
        for obj in scene.objects:
            counts[obj.category] = counts.get(obj.category, 0) + 1
    learned = small_fit(rooms, num_iterations=1, min_count=3)
    assert learned.classes == sorted(c for c, n in counts.items() if n >= 3)
    assert learned.counts == [counts[c] for c in learned.classes]
    chosen = sorted(counts)[:2][::-1]
    picked = small_fit(rooms, num_iterations=1, classes=chosen)
    assert picked.classes == chosen and picked.theta.num_types == 2
    chain_objects = sum(len(chain["object_ids"]) for chain in picked.chains)
    assert chain_objects == sum(counts[c] for c in chosen)


def test_bad_inputs(rooms):
    with pytest.raises(ValueError, match="no training scenes"):
        small_fit([], num_iterations=1)
    with pytest.raises(ValueError, match="no small objects"):
        small_fit([scene.without_objects() for scene in rooms], num_iterations=1)
    with pytest.raises(ValueError, match="'unicorn'"):
        small_fit(rooms, num_iterations=1, classes=["book", "unicorn"])
    with pytest.raises(ValueError, match="min_count"):
        small_fit(rooms, num_iterations=1, min_count=10_000)
    with pytest.raises(ValueError, match="num_iterations"):
        small_fit(rooms, num_iterations=-1)
    with pytest.raises(ValueError, match="grid_step"):
        fit_affordances(rooms, grid_step=0.0, progress=False)
    learned = small_fit(rooms, num_iterations=1)
    with pytest.raises(ValueError, match="seed"):
        small_fit(rooms, num_iterations=1, seed=9, resume=learned)
    with pytest.raises(ValueError, match="resume"):
        small_fit(rooms[:2], num_iterations=1, resume=learned)


def test_estimator_wraps_fit(rooms):
    learner = AffordanceLearner(num_iterations=2, grid_step=0.5, num_yaws=4, progress=False,
                                seed=1)
    assert learner.fit(rooms) is learner
    direct = small_fit(rooms, num_iterations=2, seed=1)
    assert same(learner.affordances_, direct)
    assert learner.classes_ == direct.classes
    assert learner.log_joint_trace_ == direct.log_joint_trace
