"""Affordance topic proportions of Algorithm 1 (ilcrf_pyro.labeling.affordance_features)."""

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ilcrf_pyro.affordances import (
    KAPPA_MIN,
    AffordanceParams,
    affordance_log_density,
    relative_features,
)
from ilcrf_pyro.humans import HumanCandidates, human_candidates
from ilcrf_pyro.labeling.affordance_features import (
    affordance_feature_names,
    affordance_features,
    dataset_affordance_features,
    flat_orientation,
    omega_histogram,
)
from ilcrf_pyro.labeling.segments import room_segments
from ilcrf_pyro.learning import LearnedAffordances, fit_affordances
from ilcrf_pyro.scene import Scene, SceneObject

PRIOR_SETTINGS = {"prior": {"loc": [0.0] * 8, "scale": [10.0] * 8}}
ROOM = ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0))


def learned(mu_v, sigma_v=0.15, classes=None) -> LearnedAffordances:
    """Hand-made affordances that differ in height above the torso only."""
    mu_v = list(mu_v)
    theta = AffordanceParams.from_constrained(
        mu_d=math.log(0.8), sigma_d=0.5, mu_r=0.0, kappa_r=0.5, mu_o=0.0, kappa_o=2.0,
        mu_v=mu_v, sigma_v=sigma_v)
    names = classes or [f"type{m}" for m in range(len(mu_v))]
    return LearnedAffordances(names, theta, [1] * len(mu_v), dict(PRIOR_SETTINGS))


def boxes_room(heights) -> SimpleNamespace:
    """Segments floating at ``heights`` along a line in an empty 4 x 4 m room."""
    positions = np.column_stack([np.linspace(0.8, 3.2, len(heights)),
                                 np.full(len(heights), 2.0), heights])
    scene = Scene("boxes", "office", ROOM, (SceneObject("post", "segment", (3.6, 3.6, 0.5), 0.0,
                                                        (0.2, 0.2, 1.0)),))
    return SimpleNamespace(positions=positions, scene=scene)


def test_rows_are_histograms_over_the_learned_classes():
    affordances = learned([-0.9, -0.3, 0.4])
    room = boxes_room([0.2, 0.8, 1.5, 0.3, 1.6])
    features = affordance_features(room, affordances, num_sweeps=12, burn_in=2)
    assert features.shape == (5, 3) and features.dtype == np.float64
    np.testing.assert_allclose(features.sum(axis=1), 1.0)
    assert ((features * 10) % 1 < 1e-9).all()  # multiples of 1 / (12 - 2)
    assert affordance_feature_names(affordances) == ("affordance_type0", "affordance_type1",
                                                     "affordance_type2")


def test_same_seed_same_histograms_other_seed_others():
    affordances = learned([-0.9, -0.3, 0.4])
    room = boxes_room(np.linspace(0.1, 1.8, 8))
    a, b = (affordance_features(room, affordances, seed=4) for _ in range(2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, affordance_features(room, affordances, seed=5))
    listed = dataset_affordance_features([room, room], affordances, seed=4)
    np.testing.assert_array_equal(listed[0], a)
    assert not np.array_equal(listed[1], a)  # room k runs with seed + k


def test_one_segment_one_human_matches_the_exact_conditional():
    """With N = 1 and C = 1, z and h are fixed and each sweep draws omega exactly from
    p(m) ∝ (0 + a_m) psi_m(x, h)."""
    affordances = learned([0.0, 0.3, 0.6], sigma_v=0.3)
    candidates = HumanCandidates.from_tensors([[1.0, 1.0]], [0.0], [0.5], [0])
    position = np.array([[1.6, 1.3, 1.2]])
    concentration = 2.0
    theta = flat_orientation(affordances.theta)
    histogram = omega_histogram(position, np.zeros(1), candidates, theta, affordances.prior,
                                num_sweeps=3000, burn_in=0, seed=1,
                                type_concentration=concentration)
    features = relative_features(torch.tensor(position, dtype=torch.float32), torch.zeros(1),
                                 candidates.reference_points(), candidates.yaw)
    log_w = affordance_log_density(features, theta)[0] + math.log(concentration)
    expected = torch.softmax(log_w.double(), 0).numpy()
    assert expected.min() > 0.05  # a spread conditional, so the check has power
    np.testing.assert_allclose(histogram[0], expected, atol=0.03)


def test_conditional_estimate_is_the_exact_conditional_after_one_sweep():
    """With N = 1 and C = 1 the Rao-Blackwellised estimate of one sweep is already
    p(m) ∝ (0 + a_m) psi_m(x, h), to rounding."""
    affordances = learned([0.0, 0.3, 0.6], sigma_v=0.3)
    candidates = HumanCandidates.from_tensors([[1.0, 1.0]], [0.0], [0.5], [0])
    position = np.array([[1.6, 1.3, 1.2]])
    theta = flat_orientation(affordances.theta)
    estimate = omega_histogram(position, np.zeros(1), candidates, theta, affordances.prior,
                               num_sweeps=1, burn_in=0, seed=1, type_concentration=2.0,
                               estimator="conditional")
    features = relative_features(torch.tensor(position, dtype=torch.float32), torch.zeros(1),
                                 candidates.reference_points(), candidates.yaw)
    log_w = affordance_log_density(features, theta)[0].double() + math.log(2.0)
    np.testing.assert_allclose(estimate[0], torch.softmax(log_w, 0).numpy(), rtol=1e-5)


def exact_omega_marginals(positions, candidates, theta, alpha_h, concentration):
    """p(omega_i = m | x) of two segments by enumeration: z (together or apart, the CRP
    prior), each human's candidate under a uniform B_h, and omega under the
    Dirichlet-categorical with a_m = ``concentration``."""
    x = torch.tensor(positions, dtype=torch.float32)
    ref, yaw = candidates.reference_points(), candidates.yaw
    features = relative_features(x[:, None, :], torch.zeros(2, 1), ref[None], yaw[None])
    psi = affordance_log_density(features, theta).double().exp()  # (2, C, M)
    num_c, num_m = psi.shape[1], psi.shape[2]
    a = torch.full((num_m,), concentration, dtype=torch.float64)
    joint = torch.zeros(num_m, num_m, dtype=torch.float64)
    for m in range(num_m):
        for k in range(num_m):
            types = a[m] / a.sum() * (a[k] + (m == k)) / (a.sum() + 1)
            together = (psi[0, :, m] * psi[1, :, k]).sum() / num_c / (1 + alpha_h)
            apart = psi[0, :, m].mean() * psi[1, :, k].mean() * alpha_h / (1 + alpha_h)
            joint[m, k] = types * (together + apart)
    joint /= joint.sum()
    return np.stack([joint.sum(1).numpy(), joint.sum(0).numpy()])


@pytest.mark.parametrize(("estimator", "tolerance"), [("samples", 0.04), ("conditional", 0.02)])
def test_both_estimates_converge_to_the_enumerated_posterior(estimator, tolerance):
    """Two segments, two candidate humans at different floor heights, two types: the
    chain's long-run estimate of each omega_i's marginal against exact enumeration of z,
    h and omega (errors at six seeds: <= 0.026 for the histogram, <= 0.011 for the
    conditionals; alpha_h = 0.1 instead of 1 would move the truth by 0.08)."""
    affordances = learned([-0.5, 0.2], sigma_v=0.35)
    candidates = HumanCandidates.from_tensors([[1.0, 1.0], [2.5, 2.0]], [0.0, 0.5],
                                              [0.5, 2.5], [0, 0])
    positions = np.array([[1.6, 1.3, 0.9], [2.0, 2.6, 1.3]])
    theta = flat_orientation(affordances.theta)
    exact = exact_omega_marginals(positions, candidates, theta, alpha_h=1.0,
                                  concentration=1.0)
    other_alpha = exact_omega_marginals(positions, candidates, theta, alpha_h=0.1,
                                        concentration=1.0)
    assert np.abs(other_alpha - exact).max() > 2 * tolerance  # z and h matter here
    estimate = omega_histogram(positions, np.zeros(2), candidates, theta, affordances.prior,
                               num_sweeps=2000, burn_in=50, seed=3, estimator=estimator)
    np.testing.assert_allclose(estimate, exact, atol=tolerance)


def test_conditional_estimate_varies_less_over_seeds_than_the_histogram():
    affordances = learned([-0.9, -0.3, 0.4], sigma_v=0.5)  # overlapping types
    room = boxes_room([0.2, 0.8, 1.5, 0.3, 1.6])
    spread = {}
    for estimator in ("samples", "conditional"):
        runs = np.stack([affordance_features(room, affordances, num_sweeps=12, burn_in=2,
                                             seed=seed, estimator=estimator)
                         for seed in range(8)])
        spread[estimator] = runs.std(0).mean()
        np.testing.assert_allclose(runs.sum(-1), 1.0)
    assert spread["samples"] > 0.02  # the histogram does vary with the seed here
    assert spread["conditional"] < 0.8 * spread["samples"]


def test_orientation_is_flattened_unless_asked_for():
    affordances = learned([0.0, 0.3])
    flat = flat_orientation(affordances.theta)
    np.testing.assert_allclose(flat.kappa_o.numpy(), KAPPA_MIN, rtol=1e-5)
    np.testing.assert_array_equal(flat.mu_v.numpy(), affordances.theta.mu_v.numpy())
    room = boxes_room([0.5, 1.0])
    with pytest.raises(ValueError, match=r"scene 'boxes'.*yaws"):
        affordance_features(room, affordances, use_orientation=True)
    room.yaws = np.array([0.0, 1.0])
    oriented = affordance_features(room, affordances, use_orientation=True, num_sweeps=5,
                                   burn_in=1)
    np.testing.assert_allclose(oriented.sum(1), 1.0)


def test_argmax_type_agrees_with_the_class_of_segments_at_learned_positions():
    """Segments placed where their hand-made affordances put them (heights relative to a
    standing torso) are mostly given their own type."""
    mu_v = np.array([-1.0, -0.35, 0.45])
    affordances = learned(mu_v, sigma_v=0.1)
    probe = boxes_room([1.0])
    torso = float(human_candidates(probe.scene, 0.3, 8).reference_points()[:, 2].max())
    truth = np.tile(np.arange(3), 4)
    room = boxes_room(torso + mu_v[truth])
    features = affordance_features(room, affordances, seed=2)
    assert (features.argmax(1) == truth).mean() > 2 / 3  # chance: 1 / 3


def test_learned_on_segment_scenes_beats_chance():
    """fit_affordances on the training variant of a room's segments, then Algorithm 1 on
    the label-free room: the argmax type agrees with the segments' classes above chance."""
    furniture = [SceneObject(f"low{k}", "low", (0.6 + 0.9 * k, 0.5, 0.2), 0.0, (0.4, 0.4, 0.4))
                 for k in range(4)]
    furniture += [SceneObject(f"high{k}", "high", (0.6 + 0.9 * k, 3.5, 1.7), 0.0,
                              (0.4, 0.3, 0.3)) for k in range(4)]
    furniture += [SceneObject(f"mid{k}", "mid", (0.6 + 0.9 * k, 2.0, 0.85), 0.0,
                              (0.3, 0.3, 0.1)) for k in range(4)]
    scene = Scene("three_heights", "office", ROOM, tuple(furniture))
    classes = ("floor", "high", "low", "mid")
    room = room_segments(scene, classes, seed=0)
    affordances = fit_affordances([room.training_scene()], classes=list(classes),
                                  num_iterations=10, grid_step=0.3, progress=False)
    features = affordance_features(room, affordances, num_sweeps=40, burn_in=10)
    labels = room.graph.labels
    predicted = np.array([classes.index(affordances.classes[m]) for m in features.argmax(1)])
    assert (predicted == labels).mean() > 1.5 / len(classes)


def test_a_forty_segment_room_takes_about_a_second():
    affordances = learned(np.linspace(-1.0, 0.6, 20))
    room = boxes_room(np.linspace(0.05, 2.0, 40))
    start = time.perf_counter()
    affordance_features(room, affordances, num_sweeps=30, burn_in=10)
    assert time.perf_counter() - start < 5.0  # ~0.1 s measured; generous for a busy machine


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"num_sweeps": 5, "burn_in": 5}, "burn_in"),
    ({"num_sweeps": 0}, "num_sweeps"),
    ({"type_concentration": 0.0}, "type_concentration"),
    ({"estimator": "mean"}, "estimator"),
])
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        affordance_features(boxes_room([0.5]), learned([0.0]), **kwargs)


def test_bad_positions_name_the_scene_and_the_segment():
    room = boxes_room([0.5, 1.0])
    room.positions = room.positions.copy()
    room.positions[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"scene 'boxes': segment 1 .*positions"):
        affordance_features(room, learned([0.0]))
    room.positions = np.zeros((2, 2))
    with pytest.raises(ValueError, match=r"scene 'boxes'.*positions"):
        affordance_features(room, learned([0.0]))

