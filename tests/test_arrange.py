"""Algorithm 2 (arrangement): completeness, determinism, errors, the mode, scene output."""

from __future__ import annotations

import numpy as np
import pytest

from ilcrf_pyro.arrangement.algorithm import (
    ArrangementModel,
    arrange,
    neighbourhood_mode,
    placements_to_scene,
)
from ilcrf_pyro.arrangement.placements import placement_candidates
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.scene import Scene

SETTINGS = {"num_sweeps": 30, "burn_in": 10}


@pytest.fixture(scope="module")
def model() -> ArrangementModel:
    return ArrangementModel.fit(make_synthetic(20, seed=0), num_iterations=5, grid_step=0.3)


@pytest.fixture(scope="module")
def living_room() -> Scene:
    scene = make_synthetic(2, seed=50)[0]
    assert {"tv", "laptop"} <= set(scene.categories)
    return scene.without_objects({"tv"})


def test_result_complete_and_on_support(model, living_room):
    categories = ["tv", "laptop", "laptop"]
    result = arrange(living_room, categories, model, **SETTINGS)
    assert [p.category for p in result.placements] == categories
    for placed in result.placements:
        assert placed.position.shape == (3,) and np.isfinite(placed.position).all()
        assert np.isfinite(placed.yaw)
        cands = placement_candidates(living_room, placed.category, model.support)
        match = (np.abs(cands.position - placed.position).max(1) < 1e-9) & \
            (np.abs(cands.yaw - placed.yaw) < 1e-9)
        assert match.any()
        supports = {cands.support_ids[k] for k in cands.support_index[match]}
        assert placed.support in supports
    kept = SETTINGS["num_sweeps"] - SETTINGS["burn_in"]
    assert [int(d["count"].sum()) for d in result.sample_density] == [kept] * 3
    assert result.sample_density[0]["position"].shape[1] == 3
    assert result.sampled_humans["count"].sum() >= kept
    assert len(result.log_joint_trace) == SETTINGS["num_sweeps"]
    assert np.isfinite(result.log_joint_trace).all()


def test_deterministic_for_a_seed(model, living_room):
    first = arrange(living_room, ["tv", "laptop"], model, seed=3, **SETTINGS)
    second = arrange(living_room, ["tv", "laptop"], model, seed=3, **SETTINGS)
    for a, b in zip(first.placements, second.placements, strict=True):
        np.testing.assert_array_equal(a.position, b.position)
        assert (a.yaw, a.support) == (b.yaw, b.support)
    assert first.log_joint_trace == second.log_joint_trace


def test_without_context(model, living_room):
    plain = ArrangementModel(model.support, model.affordances, None)
    result = arrange(living_room, ["laptop", "laptop"], plain, **SETTINGS)
    assert len(result.placements) == 2


def test_errors(model, living_room):
    with pytest.raises(ValueError, match=r"unknown object categories.*'laptop'"):
        arrange(living_room, ["unicorn"], model)
    bare = Scene("bare", "office", ((0, 0), (3, 0), (3, 3), (0, 3)))
    with pytest.raises(ValueError, match="support surface"):
        arrange(bare, ["tv"], model)
    with pytest.raises(ValueError, match="burn_in"):
        arrange(living_room, ["tv"], model, num_sweeps=5, burn_in=5)


def test_empty_categories(model, living_room):
    result = arrange(living_room, [], model)
    assert result.placements == [] and result.log_joint_trace == []


def test_neighbourhood_mode_by_hand():
    points = np.array([[0.0, 0.0], [5.0, 5.0], [0.2, 0.0], [5.1, 5.0], [0.1, 0.1],
                       [5.0, 5.2]])
    best, counts = neighbourhood_mode(points, 0.25)
    np.testing.assert_array_equal(counts, [3, 3, 3, 3, 3, 3])
    assert best == 0
    best, counts = neighbourhood_mode(np.vstack([points, [[5.05, 5.1]]]), 0.25)
    np.testing.assert_array_equal(counts, [3, 4, 3, 4, 3, 4, 4])
    assert best == 1


def test_neighbourhood_mode_ties_go_to_the_weight_itself():
    # All the mass on point 2; points 0 and 1 lie within the radius (another shelf at the
    # same spot), so all three neighbourhoods hold it: the answer is point 2 itself.
    points = np.array([[0.0, 0.0], [0.1, 0.0], [0.05, 0.05], [3.0, 3.0]])
    best, score = neighbourhood_mode(points, 0.25, np.array([0.0, 0.0, 1.0, 0.0]))
    np.testing.assert_array_equal(score, [1.0, 1.0, 1.0, 0.0])
    assert best == 2
    best, _ = neighbourhood_mode(points, 0.25, np.array([0.0, 0.5, 0.5, 0.0]))
    assert best == 1  # equal own weights: the lowest index


def test_placements_to_scene(model, living_room):
    result = arrange(living_room, ["tv", "laptop", "laptop"], model, **SETTINGS)
    scene = placements_to_scene(living_room, result)
    added = scene.objects[len(living_room.objects):]
    assert [o.id for o in added] == ["arranged_tv_0", "arranged_laptop_0", "arranged_laptop_1"]
    assert added[0].support == result.placements[0].support
    np.testing.assert_allclose(added[1].position, result.placements[1].position)


def _location_error(scene: Scene, category: str, positions: np.ndarray) -> np.ndarray:
    """``(P,)`` horizontal distance of each of ``positions`` ``(P, 3)`` to the nearest
    ground-truth ``category`` instance of ``scene``."""
    truth = np.array([o.position[:2] for o in scene.objects if o.category == category])
    return np.linalg.norm(positions[:, None, :2] - truth[None], axis=-1).min(1)


def test_location_error_against_chance(model):
    """Measured, not asserted: mean location error of tv / laptop against Chance.

    Chance's error is its expectation: the mean over all candidate placements.
    """
    errors: dict[str, list[float]] = {"ilcrf": [], "chance": []}
    for full in make_synthetic(10, seed=50):
        for category in ("tv", "laptop"):
            if category not in full.categories:
                continue
            scene = full.without_objects({category})
            result = arrange(scene, [category], model, **SETTINGS)
            errors["ilcrf"].append(float(_location_error(
                full, category, result.placements[0].position[None])[0]))
            cands = placement_candidates(scene, category, model.support)
            errors["chance"].append(float(_location_error(full, category,
                                                          cands.position).mean()))
    print(f"\nlocation error over {len(errors['ilcrf'])} (room, category) cases: "
          f"ILCRF {np.mean(errors['ilcrf']):.2f} m, Chance {np.mean(errors['chance']):.2f} m")
    assert len(errors["ilcrf"]) >= 3
