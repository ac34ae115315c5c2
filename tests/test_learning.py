"""Affordance learning (Section 4.4): parameter recovery (one human per room, and 2-3
standing and sitting humans per room), no drift of the distances under the density over
location (and the drift of the old density over the features), save/load, exact resume,
errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from matplotlib.path import Path as MplPath

from ilcrf_pyro.affordances import (
    FIELDS,
    KAPPA_MAX,
    LOG_BACKGROUND,
    AffordanceParams,
    AffordancePrior,
    affordance_log_density,
    relative_features,
)
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.geometry import box_footprint
from ilcrf_pyro.human_priors import DirichletProcess
from ilcrf_pyro.humans import SEAT_YAW_TOLERANCE, SITTING, STANDING, human_candidates
from ilcrf_pyro.inference import GibbsProblem, init_state, map_theta
from ilcrf_pyro.learning import (
    ANNEAL_FORMS,
    BACKGROUND_START,
    AffordanceLearner,
    LearnedAffordances,
    LearningSettings,
    background_step,
    fit_affordances,
    learned_sitting_share,
    parse_anneal,
)
from ilcrf_pyro.scene import Scene, SceneObject, Surface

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


def objects_around(human: int, candidates, truth: dict[str, dict], per_class: int,
                   rng: np.random.Generator, tag: str = "") -> list[SceneObject]:
    """``per_class`` objects per class of ``truth`` around candidate ``human``, drawn from
    the affordance psi_ho: (d, r, o, v) from the four terms and placed in space, which is
    a draw from the density over location (the Jacobian 1/d is the map's).

    (d, v) are drawn jointly with |v| < d (the horizontal distance must exist); for these
    Theta the truncation removes well under 1e-6 of the mass.
    """
    reference = candidates.reference_points().double().numpy()[human]
    yaw = float(candidates.yaw[human])
    objects = []
    for name, theta in truth.items():
        for j in range(per_class):
            d, v = math.inf, math.inf
            while abs(v) >= d:
                d = rng.lognormal(theta["mu_d"], theta["sigma_d"])
                v = rng.normal(theta["mu_v"], theta["sigma_v"])
            r = rng.vonmises(theta["mu_r"], theta["kappa_r"])
            o = rng.vonmises(theta["mu_o"], theta["kappa_o"])
            horizontal, bearing = math.sqrt(d * d - v * v), yaw + r
            position = (reference[0] + horizontal * math.cos(bearing),
                        reference[1] + horizontal * math.sin(bearing), reference[2] + v)
            objects.append(SceneObject(f"{name}{tag}_{j}", name, position, yaw + o,
                                       (0.1, 0.1, 0.1)))
    return objects


def known_human_scenes(num_scenes: int = 30, per_class: int = 5, seed: int = 0) -> list[Scene]:
    """Empty rooms, each with one upright human at a random candidate of C and, around it,
    ``per_class`` objects per class of :data:`TRUE_THETA` (:func:`objects_around`)."""
    rng = np.random.default_rng(seed)
    extent = ((0.0, 0.0), (ROOM_SIDE, 0.0), (ROOM_SIDE, ROOM_SIDE), (0.0, ROOM_SIDE))
    candidates = human_candidates(Scene("empty", "test", extent), GRID, 8)
    upright = np.flatnonzero(candidates.pose.numpy() == 0)
    scenes = []
    for s in range(num_scenes):
        objects = objects_around(int(rng.choice(upright)), candidates, TRUE_THETA, per_class,
                                 rng)
        scenes.append(Scene(f"known_{s:02d}", "test", extent, (), tuple(objects)))
    return scenes


#: Known Theta of the rooms with several humans: wider distances (sigma_d 0.25, as learned
#: on real rooms), so that a density that drifts does so within 30 iterations.
SEVERAL_THETA = {
    "laptop": {**TRUE_THETA["laptop"], "mu_d": math.log(0.55), "sigma_d": 0.25,
               "mu_v": -0.2},
    "lamp": {**TRUE_THETA["lamp"], "mu_d": math.log(1.6), "sigma_d": 0.25},
    "tv": {**TRUE_THETA["tv"], "mu_d": math.log(2.6), "sigma_d": 0.25},
}
SEVERAL_GRID = 0.3


def several_human_scenes(num_scenes: int = 16, per_class: int = 3,
                         seed: int = 0) -> list[tuple[Scene, list[int]]]:
    """7 x 7 m rooms with one chair and 2-3 planted humans: one sitting on the chair, the
    others standing upright, more than 2 m apart; around each, ``per_class`` objects per
    class of :data:`SEVERAL_THETA` (:func:`objects_around`). Returns each room with its
    planted humans (candidate indices of ``human_candidates(room, SEVERAL_GRID, 8)``)."""
    rng = np.random.default_rng(seed)
    extent = ((0.0, 0.0), (ROOM_SIDE, 0.0), (ROOM_SIDE, ROOM_SIDE), (0.0, ROOM_SIDE))
    scenes = []
    for s in range(num_scenes):
        x, y, yaw = rng.uniform(1.0, 6.0), rng.uniform(1.0, 6.0), rng.uniform(-3.0, 3.0)
        seat = Surface(0.45, tuple(map(tuple, box_footprint((x, y), (0.4, 0.4), yaw))))
        chair = SceneObject("chair", "chair", (x, y, 0.225), yaw, (0.5, 0.5, 0.45),
                            seats=(seat,))
        room = Scene(f"several_{s:02d}", "test", extent, (chair,))
        candidates = human_candidates(room, SEVERAL_GRID, 8)
        pose = candidates.pose.numpy()
        planted = [int(rng.choice(np.flatnonzero(pose == SITTING[0])))]
        reference = candidates.reference_points().numpy()
        upright = np.flatnonzero(pose == STANDING[0])
        wanted = int(rng.integers(2, 4))
        while len(planted) < wanted:
            k = int(rng.choice(upright))
            if all(np.linalg.norm(reference[k, :2] - reference[j, :2]) > 2.0 for j in planted):
                planted.append(k)
        objects = [obj for n, k in enumerate(planted)
                   for obj in objects_around(k, candidates, SEVERAL_THETA, per_class, rng,
                                             tag=f"_{n}")]
        scenes.append((Scene(room.id, "test", extent, (chair,), tuple(objects)), planted))
    return scenes


def oracle_theta(rooms: list[tuple[Scene, list[int]]], classes: list[str]) -> dict:
    """The MAP Theta from the planted humans themselves (each object relative to the human
    it was drawn around): what a learner that found the humans would give, sampling noise
    of the finite data included."""
    features, omega = [], []
    for room, planted in rooms:
        candidates = human_candidates(room, SEVERAL_GRID, 8, dtype=torch.float64)
        human = torch.tensor([planted[int(o.id.split("_")[1])] for o in room.objects])
        features.append(relative_features(
            torch.tensor([o.position for o in room.objects], dtype=torch.float64),
            torch.tensor([o.yaw for o in room.objects], dtype=torch.float64),
            candidates.reference_points()[human], candidates.yaw[human]))
        omega.append(torch.tensor([classes.index(o.category) for o in room.objects]))
    theta = map_theta(AffordancePrior(dtype=torch.float64), features, omega, len(classes))
    return LearnedAffordances(classes, theta, [0] * len(classes), {}).constrained()


@pytest.fixture(scope="module")
def several() -> dict[str, LearnedAffordances]:
    """30 iterations on the rooms with several humans, under each density (and the EM
    Theta step under the density over location, as "expected")."""
    rooms = [room for room, _ in several_human_scenes()]
    fits = {"location": {}, "features": {}, "expected": {"theta_step": "expected"}}
    return {name: fit_affordances(rooms, num_iterations=30, grid_step=SEVERAL_GRID,
                                  humans=DirichletProcess(0.1), progress=False,
                                  affordance_density=name if name != "expected" else None,
                                  **options)
            for name, options in fits.items()}


def test_no_drift_under_the_density_over_location(several):
    """The notes' "Affordance psi_ho": with the Jacobian 1/d the MAP steps keep the true
    distances, with 2-3 standing and sitting humans per room, while the density over the
    features pushes them out (by about sigma_d^2 a step). The truth is the MAP from the
    planted humans (the finite data's own sampling error, 0.01-0.04 in mu_d here, is not
    the learner's). Measured (location): the last ten iterations' mean within 0.033 of
    the truth, every iteration from the 11th within 0.048 (the sampled humans move, so a
    MAP step is noisy); features: +0.19 to +0.78 at the end."""
    truth = oracle_theta(several_human_scenes(), several["location"].classes)
    mu_d = {density: torch.stack(learned.theta_trace)[:, :, 0]
            - torch.tensor([truth[name]["mu_d"] for name in learned.classes])
            for density, learned in several.items()}  # (iterations, classes)
    location, features = mu_d["location"], mu_d["features"]
    assert location.shape == (30, 3)
    assert float(location[-10:].mean(0).abs().max()) < 0.05, location[-10:].mean(0)
    assert float(location[10:].abs().max()) < 0.075, location[10:].abs().max(0)
    assert float(features[-10:].mean(0).max()) > 0.15, features[-10:].mean(0)
    assert bool((features[-10:].mean(0) > location[-10:].mean(0)).all())


def test_expected_theta_step_keeps_the_truth_with_less_noise(several):
    """The EM Theta step (each object's features weighted by its human's posterior over
    the candidates) on the same rooms: no drift either, and steadier than the step from
    one sampled human. Measured: last ten iterations within 0.029 of the truth, every
    iteration from the 11th within 0.038 (sampled: 0.048)."""
    truth = oracle_theta(several_human_scenes(), several["expected"].classes)
    assert several["expected"].settings["theta_step"] == "expected"
    assert several["location"].settings["theta_step"] == "sampled"
    mu_d = torch.stack(several["expected"].theta_trace)[:, :, 0] - torch.tensor(
        [truth[name]["mu_d"] for name in several["expected"].classes])
    assert float(mu_d[-10:].mean(0).abs().max()) < 0.05, mu_d[-10:].mean(0)
    assert float(mu_d[10:].abs().max()) < 0.05, mu_d[10:].abs().max(0)


@pytest.mark.parametrize("name", ["location", "expected"])
def test_recovers_affordances_with_several_humans_per_room(several, name):
    """The case that failed with the density over the features: 2-3 unknown humans per
    room, one of them sitting. The spreads and concentrations are recovered too, by
    either Theta step."""
    learned = several[name]
    assert learned.classes == sorted(SEVERAL_THETA)
    rooms = several_human_scenes()
    assert sum(len(r.objects) for r, _ in rooms) == sum(learned.counts)
    planted = sum(len(humans) for _, humans in rooms)
    assert abs(learned.num_humans_trace[-1] - planted) <= 0.15 * planted
    truth = oracle_theta(rooms, learned.classes)
    for name, got in learned.constrained().items():
        true = truth[name]
        for field in ("sigma_d", "kappa_r", "kappa_o", "sigma_v"):
            assert got[field] == pytest.approx(true[field], rel=0.3), (name, field, got)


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
    The median distance exp(mu_d) is checked to 5%, and to 6.5% for the 0.5 m laptop: an
    upright human and a slightly leaning one (stand_reach, torso 4 cm forward, towards
    the laptop in front) explain the data almost equally well, which shortens the
    laptop's learned distance (measured: 5.5% shorter under the density over location;
    3.8% under the density over the features, whose outward push partly offset it).
    """
    errors = recovery_errors(recovered)
    assert recovered.classes == sorted(TRUE_THETA)
    assert recovered.counts == [150, 150, 150]
    for name, e in errors.items():
        assert e["median_d"] < (0.065 if name == "laptop" else 0.05), (name, e)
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
            and a.num_humans_trace == b.num_humans_trace and a.classes == b.classes
            and a.sitting_share_trace == b.sitting_share_trace)


@pytest.mark.parametrize("theta_step", ["sampled", "expected", "held_out"])
def test_resume_equals_uninterrupted(rooms, tmp_path, theta_step):
    whole = small_fit(rooms, num_iterations=6, seed=5, theta_step=theta_step)
    half = small_fit(rooms, num_iterations=3, seed=5, theta_step=theta_step)
    path = half.save(tmp_path / "half.pt")
    resumed = small_fit(rooms, num_iterations=3, resume=LearnedAffordances.load(path))
    assert same(whole, resumed)
    assert resumed.settings["seed"] == 5 and resumed.num_iterations == 6
    assert resumed.settings["theta_step"] == theta_step


def assert_resumed_exactly(rooms, tmp_path, whole: LearnedAffordances, other: dict,
                           **setting) -> LearnedAffordances:
    """``whole`` (``small_fit`` with seed 2 and ``setting``) equals its first half saved,
    loaded and resumed; a resume with the ``other`` setting is refused by name. Returns
    the loaded half."""
    first = whole.num_iterations // 2
    half = small_fit(rooms, num_iterations=first, seed=2, **setting)
    loaded = LearnedAffordances.load(half.save(tmp_path / "half.pt"))
    assert same(whole, small_fit(rooms, num_iterations=whole.num_iterations - first,
                                 resume=loaded))
    (key, value), = other.items()
    with pytest.raises(ValueError, match=rf"resume: {key}={value!r} differs"):
        small_fit(rooms, num_iterations=1, resume=loaded, **other)
    return loaded


def test_sitting_share_is_a_setting_of_the_run(rooms, tmp_path):
    """B_h with most of its mass on the seats seats the training humans; the share is
    recorded, saved, resumed exactly, and a resume with another share is refused."""
    plain = small_fit(rooms, num_iterations=3, seed=2)
    shared = small_fit(rooms, num_iterations=3, seed=2, sitting_share=0.9)
    assert plain.sitting_share is None and shared.sitting_share == 0.9

    def sitting(learned):
        return float(torch.cat([chain["sitting"] for chain in learned.chains]).double().mean())

    assert sitting(shared) > sitting(plain) + 0.1  # 0.67 against 0.50 here
    loaded = assert_resumed_exactly(rooms, tmp_path, shared, {"sitting_share": 0.5},
                                    sitting_share=0.9)
    assert loaded.sitting_share == 0.9
    with pytest.raises(ValueError, match="sitting_share must be None or a number in"):
        small_fit(rooms, num_iterations=1, sitting_share=1)


def test_the_learned_sitting_share_is_the_beta_mode_over_the_occupied_humans(rooms):
    """The M-step of B_h's sitting share: (sitting + 1) / (humans + 2) over the occupied
    humans of all states, each human once however many objects it uses; empty slots and
    B_h's current share do not count."""
    candidates = human_candidates(rooms[0], 0.5, 4, dtype=torch.float64, sitting_share=0.2)
    seated = torch.nonzero(candidates.is_sitting).flatten()
    standing = torch.nonzero(~candidates.is_sitting).flatten()
    assert seated.numel() and standing.numel()
    problem = GibbsProblem(candidates, prior=AffordancePrior(dtype=torch.float64))
    theta = AffordanceParams(AffordancePrior(dtype=torch.float64).mode().unconstrained
                             .expand(1, 8).clone())

    def state(z: list[int], h: list[int]):
        n = len(z)
        start = init_state(problem, torch.zeros(n, 3, dtype=torch.float64),
                           torch.zeros(n, dtype=torch.float64), theta,
                           torch.zeros(n, dtype=torch.long), torch.Generator().manual_seed(0),
                           z=torch.tensor(z))
        slots = start.h.clone()
        slots[:len(h)] = torch.tensor(h)
        return start.replace(h=slots)

    sit, stand = int(seated[0]), int(standing[0])
    # three objects with one seated human, one object with a standing one; slot 2 empty
    one = state([0, 0, 0, 1], [sit, stand, sit])
    assert learned_sitting_share([one]) == pytest.approx(2 / 4)
    two = state([1, 0], [sit, sit])  # two seated humans
    assert learned_sitting_share([one, two]) == pytest.approx(4 / 6)


def test_learning_the_sitting_share(rooms, tmp_path):
    """With learn_sitting_share, B_h's sitting share after each iteration is the Beta
    mode over that iteration's occupied humans (recomputed here from the saved chains),
    the next iteration's chains and the test chains (candidate_options) use it, and the
    run's share stays where it started (lattice_options). The synthetic rooms' people
    mostly sit (83 % of the occupants): from uniform, where the seats hold 5 % of B_h,
    the share climbs. Saved, resumed exactly, a resume that switches it refused;
    off, the run is the plain one bit for bit."""
    plain = small_fit(rooms, num_iterations=3, seed=2)
    assert same(plain, small_fit(rooms, num_iterations=3, seed=2, learn_sitting_share=False))
    assert plain.sitting_share_trace == [] and plain.sitting_share is None
    learned = small_fit(rooms, num_iterations=4, seed=2, learn_sitting_share=True)
    trace = learned.sitting_share_trace
    assert len(trace) == 4 and all(0.0 < share < 1.0 for share in trace)
    sitting = humans = 0
    for chain in learned.chains:
        for slot in torch.unique(chain["z"]):
            sitting += int(chain["sitting"][chain["z"] == slot][0])
            humans += 1
    assert trace[-1] == pytest.approx((sitting + 1) / (humans + 2))
    assert learned.sitting_share == trace[-1]
    assert learned.candidate_options == {"sitting_share": trace[-1], "seat_yaws": "any"}
    assert learned.lattice_options == {"sitting_share": None, "seat_yaws": "any"}
    uniform_seats = float(np.mean([
        float(human_candidates(scene, 0.5, 4).is_sitting.double().mean()) for scene in rooms]))
    # the first iteration's humans, sampled under the uniform B_h, already sit several
    # times more often than its seats' share (0.33 against 0.05 here), and then more
    assert trace[0] > 5 * uniform_seats and trace[-1] > trace[0], (trace, uniform_seats)
    started = small_fit(rooms, num_iterations=1, seed=2, learn_sitting_share=True,
                        sitting_share=0.9)
    assert started.lattice_options["sitting_share"] == 0.9
    loaded = assert_resumed_exactly(rooms, tmp_path, learned, {"learn_sitting_share": False},
                                    learn_sitting_share=True)
    assert loaded.sitting_share == loaded.sitting_share_trace[-1]
    for bad in ("yes", 1, None):
        with pytest.raises(ValueError, match="learn_sitting_share must be true or false"):
            LearningSettings(learn_sitting_share=bad)
    with pytest.raises(ValueError, match="learn_sitting_share must be true or false"):
        small_fit(rooms, num_iterations=1, learn_sitting_share="yes")


def test_kappa_max_bounds_the_learned_concentrations(rooms, tmp_path):
    """kappa_max caps every class's kappa_r and kappa_o after every iteration (where the
    free run learns some above it), is saved and resumed exactly, and a resume with
    another bound or a bound out of range is refused by name."""
    free = small_fit(rooms, num_iterations=3, seed=2)
    assert float(torch.cat([free.theta.kappa_r, free.theta.kappa_o]).max()) > 2.0
    capped = small_fit(rooms, num_iterations=3, seed=2, kappa_max=2.0)
    assert capped.settings["kappa_max"] == 2.0 and free.settings["kappa_max"] == KAPPA_MAX
    for theta in (capped.theta, *(AffordanceParams(u) for u in capped.theta_trace)):
        assert float(torch.cat([theta.kappa_r, theta.kappa_o]).max()) <= 2.0 * (1 + 1e-6)
    assert_resumed_exactly(rooms, tmp_path, capped, {"kappa_max": 5.0}, kappa_max=2.0)
    with pytest.raises(ValueError, match="kappa_max must be a number"):
        small_fit(rooms, num_iterations=1, kappa_max=0.0)
    with pytest.raises(ValueError, match="kappa_max must be a number"):
        LearningSettings(kappa_max=2e4)


def test_an_anneal_schedule_is_read_from_text():
    """W0<sep>K -> (W0, K), checked by LearningSettings; malformed text and bad values are
    refused with the form or the setting named."""
    assert parse_anneal("0.3,20") == (0.3, 20) and parse_anneal("0.5_2", "_") == (0.5, 2)
    for bad in ("0.3", "0.3,20,1", "a,2", "0.3,2.5", "0.3_20"):
        with pytest.raises(ValueError, match="use W0,K"):
            parse_anneal(bad)
    with pytest.raises(ValueError, match="anneal_start must be a number in"):
        parse_anneal("0,2")
    with pytest.raises(ValueError, match="anneal_iterations must be an integer >= 0"):
        parse_anneal("0.5_-1", "_")


def test_anneal_schedule_rises_geometrically_to_one():
    """w_t = start^(1 - t / K) for t < K, then 1; the bounds are checked by name."""
    settings = LearningSettings(anneal_start=0.25, anneal_iterations=4)
    expected = [0.25, 0.25 ** 0.75, 0.5, 0.25 ** 0.25, 1.0, 1.0]
    assert [settings.anneal_weight(t) for t in range(6)] == pytest.approx(expected)
    assert LearningSettings().anneal_weight(0) == 1.0
    for bad in (0.0, 1.5, math.nan, True, "0.5"):
        with pytest.raises(ValueError, match="anneal_start must be a number in"):
            LearningSettings(anneal_start=bad)
    with pytest.raises(ValueError, match="anneal_iterations must be an integer >= 0"):
        LearningSettings(anneal_iterations=-1)


@pytest.mark.parametrize("form", ANNEAL_FORMS)
def test_annealing_is_a_setting_of_the_run(rooms, tmp_path, form):
    """The annealed sweeps run under a tempered psi_ho: the flatter psi_ho holds the
    humans less tightly to their objects, so the first iterations' log joint (under psi_ho
    itself) falls as w_0 falls, and the annealing ends at the plain sweeps; w_0 = 1 is the
    plain run bit for bit. The setting is saved and resumed exactly mid-schedule, and a
    resume with another schedule or form is refused by name."""
    plain = small_fit(rooms, num_iterations=3, seed=2)
    assert same(plain, small_fit(rooms, num_iterations=3, seed=2, anneal_start=1.0,
                                 anneal_iterations=2, anneal_form=form))
    first = {w: small_fit(rooms, num_iterations=1, seed=2, anneal_start=w, anneal_iterations=2,
                          anneal_form=form).log_joint_trace[0] for w in (1e-3, 0.5)}
    assert first[1e-3] < first[0.5] - 10 < plain.log_joint_trace[0] - 20
    annealed = small_fit(rooms, num_iterations=4, seed=2, anneal_start=0.1,
                         anneal_iterations=3, anneal_form=form)
    assert (annealed.settings["anneal_start"], annealed.settings["anneal_iterations"],
            annealed.settings["anneal_form"]) == (0.1, 3, form)
    assert annealed.theta.weight is None
    other = ANNEAL_FORMS[1 - ANNEAL_FORMS.index(form)]
    loaded = assert_resumed_exactly(rooms, tmp_path, annealed, {"anneal_iterations": 5},
                                    anneal_start=0.1, anneal_iterations=3, anneal_form=form)
    with pytest.raises(ValueError, match=rf"resume: anneal_form='{other}' differs"):
        small_fit(rooms, num_iterations=1, resume=loaded, anneal_form=other)
    with pytest.raises(ValueError, match="anneal_start must be a number in"):
        small_fit(rooms, num_iterations=1, anneal_start=0.0)
    with pytest.raises(ValueError, match="anneal_form must be one of"):
        small_fit(rooms, num_iterations=1, anneal_form="both")


def test_annealing_the_spreads_keeps_the_humans_near_their_objects(rooms):
    """Tempering psi_ho over location tempers its Jacobian too, and B_h's floor, whose
    candidates grow with the distance, pulls the humans away: after one nearly flat
    iteration (w_0 = 1e-3) the objects' median distance to their sampled humans, exp(mu_d)
    of the first MAP, is more than twice the plain run's on every class on average.
    Tempering the spreads keeps the Jacobian whole, and the distances the plain run's."""
    def mean_mu_d(**kwargs) -> float:
        fit = small_fit(rooms, num_iterations=1, seed=2, **kwargs)
        return float(AffordanceParams(fit.theta_trace[0]).mu_d.mean())

    plain = mean_mu_d()
    spreads, psi = (mean_mu_d(anneal_start=1e-3, anneal_iterations=2, anneal_form=form)
                    for form in ("spreads", "psi"))
    assert psi > plain + math.log(2.0) and abs(spreads - plain) < 0.2, (plain, spreads, psi)


def _seat_turns(scene: Scene, candidates, index) -> list[float]:
    """How far (radians) each sitting candidate of ``index`` turns from the front of the
    seat it sits on (seats without a front left out)."""
    turns = []
    for k in index:
        if not bool(candidates.is_sitting[k]):
            continue
        xy = candidates.xy[k].tolist()
        for seat in (s for f in scene.furniture for s in f.seats if s.facing is not None):
            if MplPath(np.asarray(seat.polygon)).contains_point(xy):
                turn = float(candidates.yaw[k]) - seat.facing
                turns.append(abs((turn + math.pi) % (2 * math.pi) - math.pi))
    return turns


def test_seat_yaws_are_a_setting_of_the_run(rooms, tmp_path):
    """seat_yaws="facing" trains on lattices whose sitters face their seats' fronts; the
    setting is recorded, given to every later lattice of the run, saved, resumed exactly,
    and a resume with another value is refused."""
    plain = small_fit(rooms, num_iterations=2, seed=2, sitting_share=0.9)
    faced = small_fit(rooms, num_iterations=2, seed=2, sitting_share=0.9, seat_yaws="facing")
    assert plain.seat_yaws == "any" and faced.seat_yaws == "facing"
    assert faced.candidate_options == {"sitting_share": 0.9, "seat_yaws": "facing"}
    by_id = {scene.id: scene for scene in rooms}
    turns = {"any": [], "facing": []}
    for learned in (plain, faced):
        for chain in learned.chains:
            scene = by_id[chain["scene_id"]]
            candidates = human_candidates(scene, 0.5, 4, **learned.candidate_options)
            turns[learned.seat_yaws] += _seat_turns(scene, candidates,
                                                    chain["h"][chain["z"]].tolist())
    assert turns["facing"] and max(turns["facing"]) <= SEAT_YAW_TOLERANCE + 1e-6
    assert max(turns["any"]) > SEAT_YAW_TOLERANCE  # some sat facing a backrest before
    loaded = assert_resumed_exactly(rooms, tmp_path, faced, {"seat_yaws": "any"},
                                    sitting_share=0.9, seat_yaws="facing")
    assert loaded.seat_yaws == "facing"
    with pytest.raises(ValueError, match="seat_yaws must be one of"):
        small_fit(rooms, num_iterations=1, seat_yaws="sideways")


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
    with pytest.raises(ValueError, match="theta_step must be one of"):
        small_fit(rooms, num_iterations=1, theta_step="mean")
    learned = small_fit(rooms, num_iterations=1)
    with pytest.raises(ValueError, match="seed"):
        small_fit(rooms, num_iterations=1, seed=9, resume=learned)
    with pytest.raises(ValueError, match="theta_step"):
        small_fit(rooms, num_iterations=1, theta_step="expected", resume=learned)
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


def test_estimator_is_a_scikit_learn_estimator(rooms):
    import inspect

    from sklearn.base import clone

    wrapped = set(inspect.signature(fit_affordances).parameters) - {"scenes", "resume"}
    assert set(AffordanceLearner().get_params()) == wrapped  # every setting, nothing else
    learner = AffordanceLearner(num_iterations=2, grid_step=0.5, num_yaws=4, progress=False)
    copy = clone(learner)
    assert copy is not learner and copy.get_params() == learner.get_params()
    assert copy.set_params(seed=1) is copy and copy.seed == 1 and learner.seed is None
    assert same(copy.fit(rooms).affordances_,
                small_fit(rooms, num_iterations=2, seed=1))
    assert not hasattr(clone(copy), "affordances_")  # a clone is unfitted
    with pytest.raises(ValueError, match="Invalid parameter"):
        learner.set_params(num_iteration=3)


def test_the_background_step_is_em_on_the_mixture():
    """One background step at fixed humans: the shares are the mean responsibility of u
    per class, the MAP weights are 1 - r, and the step never lowers the log posterior
    sum_i log((1 - eps) psi_i + eps u) + log B_psi(Theta)."""
    generator = torch.Generator().manual_seed(11)
    prior = AffordancePrior(dtype=torch.float64)
    position = torch.rand(40, 3, generator=generator, dtype=torch.float64) * 3
    features = [relative_features(position, torch.rand(40, generator=generator,
                                                      dtype=torch.float64) * 6,
                                  torch.zeros(40, 3, dtype=torch.float64) + 1.0,
                                  torch.zeros(40, dtype=torch.float64))]
    omegas = [torch.arange(40) % 2]
    weights = [torch.ones(40, dtype=torch.float64)]
    theta = map_theta(prior, features, omegas, 2).with_background([0.5, 0.2])

    def log_posterior(params):
        mixed = affordance_log_density(features[0], params, omegas[0])
        return float(mixed.sum() + prior.log_prob(params).sum())

    before = log_posterior(theta)
    shares, kept = background_step(theta, features, omegas, weights, "location")
    plain = affordance_log_density(features[0], theta.with_background(None), omegas[0])
    share = theta.background[omegas[0]]
    responsibility = share * math.exp(LOG_BACKGROUND) / (
        share * math.exp(LOG_BACKGROUND) + (1 - share) * plain.exp())
    torch.testing.assert_close(kept[0], 1 - responsibility)
    torch.testing.assert_close(shares, torch.stack([responsibility[omegas[0] == m].mean()
                                                    for m in range(2)]))
    after = map_theta(prior, features, omegas, 2, kept).with_background(shares)
    assert log_posterior(after) >= before - 1e-9
    assert log_posterior(after) > before + 1.0  # these shares are far from the optimum


def test_background_shares_are_learned_saved_and_resumed(rooms, tmp_path):
    plain = small_fit(rooms, num_iterations=2, seed=4)
    learned = small_fit(rooms, num_iterations=3, seed=4, background=True)
    assert plain.theta.background is None and plain.settings["background"] is False
    assert learned.settings["background"] is True
    share = learned.theta.background
    assert share.shape == (len(learned.classes),)
    assert bool(((share >= 0) & (share <= 1)).all()) and not torch.allclose(
        share, torch.full_like(share, BACKGROUND_START))
    half = small_fit(rooms, num_iterations=2, seed=4, background=True)
    loaded = LearnedAffordances.load(half.save(tmp_path / "half.pt"))
    assert torch.equal(loaded.theta.background, half.theta.background)
    resumed = small_fit(rooms, num_iterations=1, resume=loaded)
    assert same(learned, resumed) and torch.equal(resumed.theta.background, share)
    with pytest.raises(ValueError, match="resume: background=False differs"):
        small_fit(rooms, num_iterations=1, resume=loaded, background=False)
    with pytest.raises(ValueError, match="background must be true or false"):
        small_fit(rooms, num_iterations=1, background="yes")
