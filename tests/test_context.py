"""psi_oo: E_Y from co-occurrence, fitted relative-pose Gaussians, and agreement of the
``update_y`` closure with the Pyro model's ``object_potentials`` hook."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from ilcrf_pyro.affordances import AffordanceParams, AffordancePrior
from ilcrf_pyro.arrangement import ObjectContext, SupportModel, placement_candidates, to_placements
from ilcrf_pyro.arrangement.context import FORMS, FURNITURE_PRIOR_STRENGTH, relative_pose
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.human_priors import DirichletProcess
from ilcrf_pyro.humans import HumanCandidates
from ilcrf_pyro.inference import GibbsProblem, init_state, update_y
from ilcrf_pyro.inference.updates import placement_log_weights
from ilcrf_pyro.model import ILCRFState, log_joint
from ilcrf_pyro.scene import Scene, SceneObject

DT = torch.float64


@pytest.fixture(scope="module")
def train_scenes() -> list[Scene]:
    return make_synthetic(30, seed=0)


@pytest.fixture(scope="module")
def context(train_scenes) -> ObjectContext:
    return ObjectContext().fit(train_scenes)


def planted_scene(seed: int, with_vase: bool = False) -> Scene:
    """A keyboard at a random pose with a mouse always 0.3 m to its right (-y in its frame)."""
    rng = np.random.default_rng(seed)
    xy, yaw = rng.uniform(1.0, 3.0, 2), float(rng.uniform(-math.pi, math.pi))
    mouse_xy = xy + 0.3 * np.array([math.sin(yaw), -math.cos(yaw)])
    objects = [SceneObject("keyboard", "keyboard", (*xy, 0.76), yaw, (0.15, 0.45, 0.02)),
               SceneObject("mouse", "mouse", (*mouse_xy, 0.77), yaw, (0.1, 0.06, 0.04))]
    if with_vase:
        vase_xy = rng.uniform(0.5, 3.5, 2)
        objects.append(SceneObject("vase", "vase", (*vase_xy, 0.9), 0.0, (0.1, 0.1, 0.3)))
    return Scene(f"planted_{seed}", "office", ((0, 0), (4, 0), (4, 4), (0, 4)),
                 objects=tuple(objects))


def test_planted_relation_is_recovered():
    scenes = [planted_scene(seed, with_vase=seed < 8) for seed in range(20)]
    context = ObjectContext(min_cooccurrence=2, ridge=1e-3, prior_strength=0).fit(scenes)
    assert context.has_edge("mouse", "keyboard") and context.has_edge("keyboard", "mouse")
    mean = context.mean_["keyboard", "mouse"]
    np.testing.assert_allclose(mean.numpy(), [0.0, -0.3, 0.01, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(context.covariance_["keyboard", "mouse"].numpy(),
                               1e-3 * np.eye(5), atol=1e-12)
    assert context.variance("keyboard", "mouse") < context.variance("keyboard", "vase")
    assert context.num_samples_["keyboard", "mouse"] == 20
    # the planted place scores best, in either argument order
    key = torch.tensor([2.0, 2.0, 0.76], dtype=DT)
    yaw = torch.tensor(0.5, dtype=DT)
    right = key + 0.3 * torch.tensor([math.sin(0.5), -math.cos(0.5), 0.0], dtype=DT)
    right[2] += 0.01
    left = key - 0.3 * torch.tensor([math.sin(0.5), -math.cos(0.5), 0.0], dtype=DT)
    best = context.log_potential("keyboard", key, yaw, "mouse", right, yaw)
    assert best > context.log_potential("keyboard", key, yaw, "mouse", left, yaw) + 10
    assert torch.allclose(best, context.log_potential("mouse", right, yaw, "keyboard", key, yaw))


def test_edges_need_cooccurrence_and_samples():
    scenes = [planted_scene(seed, with_vase=seed < 3) for seed in range(6)]
    assert ObjectContext(min_cooccurrence=3).fit(scenes).has_edge("keyboard", "vase")
    strict = ObjectContext(min_cooccurrence=4).fit(scenes)
    assert strict.cooccurrence_["keyboard", "vase"] == 3
    assert not strict.has_edge("vase", "keyboard") and strict.has_edge("keyboard", "mouse")
    assert not ObjectContext(min_samples=7).fit(scenes).pairs_
    with pytest.raises(ValueError, match="not an edge"):
        strict.log_potential("keyboard", torch.zeros(3), torch.zeros(()), "vase",
                             torch.ones(3), torch.zeros(()))


def test_covariances_are_positive_definite(context):
    assert len(context.pairs_) > 20
    assert all(a <= b for a, b in context.pairs_)
    for pair in context.pairs_:
        assert torch.linalg.eigvalsh(context.covariance_[pair]).min() > 0.5e-3
        assert context.num_samples_[pair] >= context.min_samples
        assert context.cooccurrence_[pair] >= context.min_cooccurrence
    assert context.has_edge("keyboard", "mouse") and context.has_edge("book", "book")


def test_log_potential_is_batched_and_symmetric(context):
    gen = torch.Generator().manual_seed(0)
    pos_a, pos_b = torch.rand(4, 1, 3, generator=gen), torch.rand(1, 5, 3, generator=gen)
    yaw_a, yaw_b = torch.rand(4, 1, generator=gen), torch.rand(1, 5, generator=gen)
    for a, b in [("keyboard", "mouse"), ("book", "book")]:
        value = context.log_potential(a, pos_a, yaw_a, b, pos_b, yaw_b)
        assert value.shape == (4, 5) and value.dtype == torch.float32
        swapped = context.log_potential(b, pos_b, yaw_b, a, pos_a, yaw_a)
        torch.testing.assert_close(value, swapped)


def test_relative_pose_frame():
    pose = relative_pose(torch.tensor([1.0, 1.0, 0.0]), torch.tensor(math.pi / 2),
                         torch.tensor([1.0, 2.0, 0.5]), torch.tensor(math.pi))
    torch.testing.assert_close(pose, torch.tensor([1.0, 0.0, 0.5, 0.0, 1.0]))


@pytest.mark.parametrize("form", FORMS)
def test_update_y_weights_equal_model_log_joint_differences(form, train_scenes):
    """Eq. 17: update_y's log weights over one object's candidates (psi_ho + the closure)
    differ by the same amounts as the Pyro model's log joint with the hook, in each form."""
    context = ObjectContext(form=form).fit(train_scenes)
    scene = next(s for s in make_synthetic(6, seed=1) if s.room_type == "office")
    objects = list(scene.objects)
    categories = [o.category for o in objects]
    i = next(k for k, c in enumerate(categories) if c == "mouse" or c == "book")
    assert any(context.has_edge(categories[i], c) for j, c in enumerate(categories) if j != i)
    support = SupportModel().fit(train_scenes)
    cands = placement_candidates(scene, categories[i], support, grid_step=0.3,
                                 exclude=[objects[i].id])
    kinds = sorted(set(categories))
    omega = torch.tensor([kinds.index(c) for c in categories])
    n = len(objects)
    theta = AffordanceParams.from_constrained(
        mu_d=torch.linspace(-0.2, 0.6, len(kinds)), sigma_d=0.4, mu_r=0.3, kappa_r=1.5,
        mu_o=-1.0, kappa_o=0.8, mu_v=0.0, sigma_v=0.6, dtype=DT)
    rng = np.random.default_rng(0)
    candidates = HumanCandidates.from_tensors(rng.uniform(0, 4, (9, 2)), np.zeros(9),
                                              rng.uniform(-3, 3, 9), rng.integers(0, 3, 9),
                                              dtype=DT)
    movable = torch.zeros(n, dtype=torch.bool)
    movable[i] = True
    closure = context.pair_log_potential_fn(categories)
    placements = to_placements([cands if k == i else None for k in range(n)], movable,
                               pair_log_potential=closure)
    prior = AffordancePrior(dtype=DT)
    problem = GibbsProblem(candidates, prior=prior, humans=DirichletProcess(0.8),
                           placements=placements)
    position = torch.tensor([o.position for o in objects], dtype=DT)
    yaw = torch.tensor([o.yaw for o in objects], dtype=DT)
    generator = torch.Generator().manual_seed(0)
    state = init_state(problem, position, yaw, theta, omega, generator,
                       y=torch.zeros(n, dtype=torch.long))
    num = min(len(cands), 25)
    weights = (placement_log_weights(state, torch.tensor([i]))[0, :num]
               + closure(i, placements.position[i, :num], placements.yaw[i, :num],
                         state.obj_position, state.obj_yaw))
    hook = context.object_potentials_fn(categories)
    model_state = ILCRFState(state.z, state.h, state.omega, theta).canonical(omega_fixed=True)
    joint = []
    for k in range(num):
        moved_position, moved_yaw = state.obj_position.clone(), state.obj_yaw.clone()
        moved_position[i], moved_yaw[i] = placements.position[i, k], placements.yaw[i, k]
        joint.append(log_joint(model_state, moved_position, moved_yaw, candidates,
                               alpha_h=0.8, alpha_psi=1.0, prior=prior, omega_fixed=True,
                               object_potentials=hook))
    joint = torch.stack(joint)
    assert float(weights.std()) > 0.1  # the comparison is not vacuous
    torch.testing.assert_close(weights - weights[0], joint - joint[0], rtol=0, atol=1e-8)
    moved, _ = update_y(state, generator)  # the closure runs inside the kernel
    assert bool(placements.valid[i, moved.y[i]])
    torch.testing.assert_close(moved.obj_position[i], placements.position[i, moved.y[i]])
    assert torch.equal(moved.obj_position[~movable], state.obj_position[~movable])


def test_hook_matrix(train_scenes):
    context = ObjectContext(form="pairwise").fit(train_scenes)
    categories = ["keyboard", "mouse", "vase", "mouse"]
    hook = context.object_potentials_fn(categories)
    gen = torch.Generator().manual_seed(1)
    position, yaw = torch.rand(4, 3, generator=gen, dtype=DT), torch.rand(4, generator=gen,
                                                                          dtype=DT)
    matrix = hook(position, yaw)
    assert matrix.shape == (4, 4)
    torch.testing.assert_close(matrix, matrix.T)
    assert (matrix.diagonal() == 0).all()
    weight = context.edge_weights(categories)
    expected = context.log_potential("keyboard", position[0], yaw[0], "mouse", position[3],
                                     yaw[3]) * weight[0, 3]
    torch.testing.assert_close(matrix[0, 3], expected)
    partners = (weight > 0).sum(1).to(DT)
    torch.testing.assert_close(weight[0, 3], 0.5 * (1 / partners[0] + 1 / partners[3]))
    torch.testing.assert_close(weight, weight.T)
    assert context.has_edge("mouse", "mouse") == bool(matrix[1, 3] != 0)
    assert context.has_edge("keyboard", "vase") == bool(matrix[0, 2] != 0)


# ------------------------------------------------------------------ the covariance prior
def test_covariances_shrink_towards_the_pooled_one(train_scenes):
    """Each edge's covariance is (S + n0 Sigma_pool) / (n + n0) + ridge I: n0 = 0 is the
    maximum-likelihood fit, and the fewer its samples, the closer an edge is to the pooled
    covariance."""
    ml = ObjectContext(prior_strength=0).fit(train_scenes)
    shrunk = ObjectContext(prior_strength=10).fit(train_scenes)
    assert ml.pairs_ == shrunk.pairs_ and shrunk.prior_strength == 10.0
    eye = 1e-3 * torch.eye(5, dtype=DT)
    # the pooled covariance from the ML fits: the samples' scatter about each edge's mean
    scatter = {p: (ml.covariance_[p] - eye) * ml.num_samples_[p] for p in ml.pairs_}
    total = sum(ml.num_samples_[p] for p in ml.pairs_)
    pooled = sum(scatter.values()) / total
    for pair in ml.pairs_:
        n = ml.num_samples_[pair]
        expected = (scatter[pair] + 10 * pooled) / (n + 10) + eye
        torch.testing.assert_close(shrunk.covariance_[pair], expected, rtol=1e-9, atol=1e-12)
        torch.testing.assert_close(shrunk.mean_[pair], ml.mean_[pair])
    # a three-sample edge is no longer a rigid few-centimetre Gaussian
    few = min(ml.pairs_, key=lambda p: ml.num_samples_[p])
    assert ml.num_samples_[few] < 10
    assert torch.linalg.eigvalsh(shrunk.covariance_[few][:3, :3]).min() > \
        0.5 * torch.linalg.eigvalsh(pooled[:3, :3]).min()
    restored = ObjectContext.from_dict(shrunk.to_dict())
    assert (restored.prior_strength, restored.form) == (10.0, "nearest")
    torch.testing.assert_close(restored.covariance_[few], shrunk.covariance_[few])


@pytest.mark.parametrize("bad", [-1.0, float("nan"), "10", True])
def test_bad_prior_strength_and_form_are_refused(bad):
    with pytest.raises(ValueError, match="context_prior must be a finite number >= 0"):
        ObjectContext(prior_strength=bad)
    with pytest.raises(ValueError, match=r"context_form must be one of \('nearest', "
                                         r"'pairwise', 'reference', 'precision'\), "
                                         r"got 'closest'"):
        ObjectContext(form="closest")


def test_a_context_saved_before_the_forms_reads_as_pairwise_maximum_likelihood(context):
    old = {k: v for k, v in context.to_dict().items() if k not in ("form", "prior_strength")}
    restored = ObjectContext.from_dict(old)
    assert (restored.form, restored.prior_strength) == ("pairwise", 0.0)


# ------------------------------------------------------------------ the "nearest" form
def _scene_tensors(n: int, seed: int):
    gen = torch.Generator().manual_seed(seed)
    return (3 * torch.rand(n, 3, generator=gen, dtype=DT),
            6 * torch.rand(n, generator=gen, dtype=DT))


@pytest.mark.parametrize("form", ["nearest", "reference", "precision"])
def test_hook_is_the_mixture_over_partner_instances(form, train_scenes):
    """sum_i phi_i by hand: per partner category the log of the mean psi_oo over its
    instances; "nearest" averages them over the object's partner categories, "reference"
    keeps the one category whose edge has the smallest location variance, "precision"
    weighs each by its edge's inverse variance."""
    context = ObjectContext(form=form).fit(train_scenes)
    categories = ["keyboard", "mouse", "mouse", "book", "book", "book", "vase"]
    position, yaw = _scene_tensors(len(categories), 3)
    expected, choices = torch.zeros((), dtype=DT), 0
    for i, cat in enumerate(categories):
        groups: dict[str, list] = {}
        for j, other in enumerate(categories):
            if j != i and context.has_edge(cat, other):
                groups.setdefault(other, []).append(context.log_potential(
                    cat, position[i], yaw[i], other, position[j], yaw[j]))
        terms = {other: torch.logsumexp(torch.stack(v), 0) - math.log(len(v))
                 for other, v in groups.items()}
        precision = {other: 1.0 / context.variance(cat, other) for other in terms}
        if terms and form == "nearest":
            expected += sum(terms.values()) / len(terms)
        elif terms and form == "precision":
            expected += sum(precision[o] * t for o, t in terms.items()) / sum(precision.values())
        elif terms:
            expected += terms[min(terms, key=lambda other: (-precision[other], other))]
        choices += len(terms) > 1
    assert choices >= 3  # most objects have several partner categories to weigh
    value = context.object_potentials_fn(categories)(position, yaw)
    assert value.shape == ()
    torch.testing.assert_close(value, expected, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("form", FORMS)
def test_closure_differences_equal_hook_differences(form, train_scenes):
    """Moving one object: the closure's values over its poses differ as the scene's log
    psi_oo does (partners of several categories, repeated instances, objects with no
    partner), for every object."""
    context = ObjectContext(form=form).fit(train_scenes)
    categories = ["book", "book", "book", "mouse", "keyboard", "mouse", "laptop", "pen",
                  "decoration", "book"]
    position, yaw = _scene_tensors(len(categories), 1)
    closure = context.pair_log_potential_fn(categories)
    hook = context.object_potentials_fn(categories)
    poses, poses_yaw = _scene_tensors(6, 2)
    spread = 0.0
    for i in range(len(categories)):
        weights = closure(i, poses, poses_yaw, position, yaw)
        totals = []
        for k in range(len(poses)):
            moved, moved_yaw = position.clone(), yaw.clone()
            moved[i], moved_yaw[i] = poses[k], poses_yaw[k]
            value = hook(moved, moved_yaw)
            totals.append(value.triu(1).sum() if value.dim() == 2 else value)
        totals = torch.stack(totals)
        torch.testing.assert_close(weights - weights[0], totals - totals[0], rtol=0, atol=1e-9)
        spread = max(spread, float(weights.std()))
    assert spread > 1.0  # the comparison is not vacuous


def test_reference_ignores_a_loose_partner_that_nearest_weighs():
    """A mouse always beside its keyboard and a vase anywhere: under "reference" the mouse
    keeps the keyboard alone, so where the vase stands does not change its scores over
    its poses; under "nearest" and "precision" the vase's term moves them."""
    scenes = [planted_scene(seed, with_vase=True) for seed in range(20)]
    positions = torch.tensor([[2.0, 2.0, 0.76], [0.0, 0.0, 0.77], [1.0, 3.0, 0.9]], dtype=DT)
    yaw = torch.zeros(3, dtype=DT)
    categories = ["keyboard", "mouse", "vase"]
    poses, poses_yaw = _scene_tensors(8, 5)
    moved = positions.clone()
    moved[2, :2] = torch.tensor([3.5, 0.5], dtype=DT)
    spread = {}
    for form in ("reference", "nearest", "precision"):
        context = ObjectContext(ridge=1e-2, form=form).fit(scenes)
        # the vase's own factor keeps the keyboard, not the mouse (a tie goes to the
        # first name: the vase is as loosely placed relative to either)
        assert context.variance("keyboard", "vase") <= context.variance("mouse", "vase")
        closure = context.pair_log_potential_fn(categories)
        here, there = (closure(1, poses, poses_yaw, where, yaw) for where in (positions, moved))
        spread[form] = float(((here - here[0]) - (there - there[0])).abs().max())
    assert spread["reference"] < 1e-9 < 1e-3 < min(spread["nearest"], spread["precision"])


def test_nearest_prefers_one_instance_pairwise_their_centroid():
    """Two keyboards 1.6 m apart, a mouse already 0.3 m to the right of the second (the
    planted relation), and a new mouse: "nearest" puts it beside the first keyboard,
    "pairwise" between the two (the centroid of its two Gaussians' product)."""
    scenes = [planted_scene(seed) for seed in range(20)]
    positions = torch.tensor([[0.5, 0.0, 0.76], [2.1, 0.0, 0.76], [2.1, -0.3, 0.77],
                              [0.0, 0.0, 0.77]], dtype=DT)
    yaw = torch.zeros(4, dtype=DT)
    categories = ["keyboard", "keyboard", "mouse", "mouse"]
    beside, between = [0.5, -0.3, 0.77], [1.3, -0.3, 0.77]
    poses = torch.tensor([beside, between], dtype=DT)
    for form, best in (("nearest", 0), ("pairwise", 1)):
        context = ObjectContext(ridge=1e-2, prior_strength=0, form=form).fit(scenes)
        values = context.pair_log_potential_fn(categories)(3, poses, torch.zeros(2, dtype=DT),
                                                          positions, yaw)
        assert int(values.argmax()) == best, (form, values)


# ------------------------------------------------------------------ furniture partners
def furnished_scene(seed: int, yaw: float | None = None) -> Scene:
    """A desk at a random pose with a laptop always 0.2 m in front of its centre and 0.1 m
    to its left (in the desk's frame), facing the desk's way; a sofa anywhere."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(1.0, 3.0, 2)
    yaw = float(rng.uniform(-math.pi, math.pi)) if yaw is None else yaw
    c, s = math.cos(yaw), math.sin(yaw)
    laptop_xy = xy + np.array([0.2 * c - 0.1 * s, 0.2 * s + 0.1 * c])
    furniture = (SceneObject("desk", "desk", (*xy, 0.38), yaw, (0.6, 1.2, 0.76)),
                 SceneObject("sofa", "sofa", (*rng.uniform(0.5, 3.5, 2), 0.4),
                             float(rng.uniform(-math.pi, math.pi)), (0.9, 2.0, 0.8)))
    objects = (SceneObject("laptop", "laptop", (*laptop_xy, 0.78), yaw, (0.3, 0.35, 0.03)),)
    return Scene(f"furnished_{seed}", "office", ((0, 0), (4, 0), (4, 4), (0, 4)),
                 furniture=furniture, objects=objects)


def test_furniture_partners_are_fitted_in_the_furnitures_frame():
    scenes = [furnished_scene(seed) for seed in range(20)]
    plain = ObjectContext(prior_strength=0).fit(scenes)
    context = ObjectContext(prior_strength=0, furniture=True, furniture_prior=0).fit(scenes)
    assert plain.furniture_edges_ == {} and context.pairs_ == plain.pairs_
    assert sorted(context.furniture_edges_) == [("laptop", "desk"), ("laptop", "sofa")]
    num_samples, mean, cov = context.furniture_edges_["laptop", "desk"]
    assert num_samples == 20
    np.testing.assert_allclose(mean.numpy(), [0.2, 0.1, 0.40, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(cov.numpy(), 1e-3 * np.eye(5), atol=1e-12)
    assert cov[:3, :3].trace() < context.furniture_edges_["laptop", "sofa"][2][:3, :3].trace()
    # the furniture edges shrink by their own pseudo-samples, not by the object edges'
    shrunk = ObjectContext(prior_strength=0, furniture=True, furniture_prior=20).fit(scenes)
    assert shrunk.furniture_edges_["laptop", "desk"][2][:3, :3].trace() > 100 * cov[:3, :3].trace()
    assert ObjectContext(prior_strength=20, furniture=True, furniture_prior=0).fit(
        scenes).furniture_edges_["laptop", "desk"][2].allclose(cov)
    # in a new room, the planted spot in the desk's frame scores best, whatever the yaw
    for yaw in (0.0, 2.0):
        room = furnished_scene(99, yaw=yaw)
        truth = room.objects[0]
        poses = torch.tensor([truth.position, (truth.position[0] + 0.3, *truth.position[1:]),
                              (truth.position[0], truth.position[1] - 0.3, truth.position[2])],
                             dtype=DT)
        values = context.furniture_log_prior("laptop", room, poses,
                                             torch.full((3,), yaw, dtype=DT))
        assert values.shape == (3,) and values.dtype == DT
        assert int(values.argmax()) == 0 and bool((values[0] - values[1:] > 10).all())
        # no furniture partners: zeros
        torch.testing.assert_close(plain.furniture_log_prior("laptop", room, poses,
                                                             torch.zeros(3, dtype=DT)),
                                   torch.zeros(3, dtype=DT))
        torch.testing.assert_close(context.furniture_log_prior("mug", room, poses,
                                                               torch.zeros(3, dtype=DT)),
                                   torch.zeros(3, dtype=DT))


@pytest.mark.parametrize("form", FORMS)
def test_furniture_factor_is_the_forms_mixture_over_instances(form):
    """phi^F by hand: per furniture category the log of the mean psi_of over its pieces,
    weighed over the categories as the form says."""
    scenes = [furnished_scene(seed) for seed in range(20)]
    context = ObjectContext(ridge=1e-2, form=form, furniture=True).fit(scenes)
    room = furnished_scene(7)
    second = dataclasses.replace(room.furniture[0], id="desk_2", position=(0.5, 3.0, 0.38))
    room = dataclasses.replace(room, furniture=(*room.furniture, second))
    poses, yaws = _scene_tensors(6, 3)
    terms, variance = {}, {}
    for f in ("desk", "sofa"):
        pieces = [p for p in room.furniture if p.category == f]
        dist = context.furniture_distributions_["laptop", f]
        log_psi = torch.stack([dist.log_prob(relative_pose(
            torch.tensor(p.position, dtype=DT), torch.tensor(p.yaw, dtype=DT), poses, yaws))
            for p in pieces])
        terms[f] = torch.logsumexp(log_psi, 0) - math.log(len(pieces))
        variance[f] = float(context.furniture_edges_["laptop", f][2][:3, :3].trace())
    if form == "reference":
        expected = terms[min(variance, key=variance.get)]
    elif form == "precision":
        total = sum(1 / v for v in variance.values())
        expected = sum(terms[f] / variance[f] / total for f in terms)
    else:
        expected = 0.5 * (terms["desk"] + terms["sofa"])
    torch.testing.assert_close(context.furniture_log_prior("laptop", room, poses, yaws),
                               expected)


def test_furniture_partners_are_saved_and_bad_input_is_refused():
    scenes = [furnished_scene(seed) for seed in range(6)]
    context = ObjectContext(furniture=True).fit(scenes)
    restored = ObjectContext.from_dict(context.to_dict())
    assert restored.furniture and sorted(restored.furniture_edges_) == sorted(
        context.furniture_edges_)
    room, poses, yaws = furnished_scene(9), *_scene_tensors(4, 0)
    torch.testing.assert_close(restored.furniture_log_prior("laptop", room, poses, yaws),
                               context.furniture_log_prior("laptop", room, poses, yaws))
    old = {k: v for k, v in context.to_dict().items()
           if k not in ("furniture", "furniture_prior", "furniture_edges")}
    assert not ObjectContext.from_dict(old).furniture
    assert ObjectContext.from_dict(old).furniture_edges_ == {}
    with pytest.raises(ValueError, match="context_furniture must be true or false"):
        ObjectContext(furniture="yes")
    with pytest.raises(ValueError, match="context_furniture_prior must be a finite number"):
        ObjectContext(furniture=True, furniture_prior=-1)
    assert ObjectContext.from_dict(old).furniture_prior == FURNITURE_PRIOR_STRENGTH == 3.0
    with pytest.raises(ValueError, match=r"scene 'furnished_9', category 'laptop': "
                                         r"furniture_log_prior needs positions \(P, 3\)"):
        context.furniture_log_prior("laptop", room, poses[:, :2], yaws)
