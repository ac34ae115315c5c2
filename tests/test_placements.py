"""Candidate placements: learned support types, geometry, collisions, errors, padding."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from matplotlib.path import Path as MplPath

from ilcrf_pyro.arrangement import (
    FLOOR,
    PlacementCandidates,
    SupportModel,
    placement_candidates,
    to_placements,
)
from ilcrf_pyro.arrangement.placements import COLLISION_TOLERANCE
from ilcrf_pyro.data import make_synthetic
from ilcrf_pyro.geometry import box_footprint, polygon_distances
from ilcrf_pyro.scene import Scene, SceneObject, Surface

DESK_LIKE = {"desk", "coffee_table", "dining_table", "side_table", "nightstand"}


@pytest.fixture(scope="module")
def support_model() -> SupportModel:
    return SupportModel().fit(make_synthetic(30, seed=0))


@pytest.fixture(scope="module")
def test_scenes() -> list[Scene]:
    return make_synthetic(8, seed=1)


def desk(object_id: str = "desk", center=(2.0, 2.0), size=(1.2, 0.6, 0.75)) -> SceneObject:
    top = Surface(size[2], tuple(map(tuple, box_footprint(center, size[:2], 0.0))))
    return SceneObject(object_id, "desk", (*center, size[2] / 2), 0.0, size,
                       support_surfaces=(top,))


def room(furniture=(), objects=(), scene_id="hand") -> Scene:
    return Scene(scene_id, "office", ((0, 0), (4, 0), (4, 4), (0, 4)), tuple(furniture),
                 tuple(objects))


def book_on(piece: SceneObject, xy, object_id="book") -> SceneObject:
    size = (0.2, 0.3, 0.05)
    return SceneObject(object_id, "book", (*xy, piece.top + size[2] / 2), 0.3, size,
                       support=piece.id)


def test_support_types_learned(support_model):
    laptop = support_model.support_types("laptop")
    assert set(laptop) <= DESK_LIKE and max(laptop, key=laptop.get) == "desk"
    assert support_model.support_types("tv") == {"tv_stand": 1.0}
    assert support_model.support_types("floor_light") == {FLOOR: 1.0}
    assert set(support_model.support_types("cushion")) <= {"sofa", "bed", "armchair"}
    for category in support_model.categories_:
        assert sum(support_model.support_types(category).values()) == pytest.approx(1.0)
        assert support_model.size(category).shape == (3,)
    assert support_model.size("tv")[2] > support_model.size("mouse")[2]


def test_candidates_lie_on_their_surfaces(support_model, test_scenes):
    for scene in test_scenes[:4]:
        for category in ("book", "floor_light"):
            cands = placement_candidates(scene, category, support_model)
            size = support_model.size(category)
            assert cands.position.shape == (len(cands), 3) and cands.yaw.shape == (len(cands),)
            for k, support_id in enumerate(cands.support_ids):
                rows = cands.support_index == k
                if support_id is None:
                    surfaces = [Surface(0.0, scene.extent)]
                else:
                    surfaces = scene.get(support_id).support_surfaces
                on_some = np.zeros(int(rows.sum()), dtype=bool)
                for surface in surfaces:
                    at_height = np.isclose(cands.position[rows, 2],
                                           surface.height + size[2] / 2)
                    inside = polygon_distances(np.asarray(surface.polygon),
                                               cands.position[rows, :2]) <= 1e-9
                    on_some |= at_height & inside
                assert on_some.all()


def test_footprints_stay_inside_a_surface_that_fits(support_model):
    piece = desk()
    cands = placement_candidates(room([piece]), "laptop", support_model)
    corners = np.concatenate([box_footprint(p[:2], support_model.size("laptop")[:2], y)
                              for p, y in zip(cands.position, cands.yaw, strict=True)])
    assert len(cands) > 0
    polygon = np.asarray(piece.support_surfaces[0].polygon)
    assert (polygon_distances(polygon, corners) <= 1e-9).all()
    assert set(cands.support_category) == {"desk"}


def test_candidates_avoid_existing_objects(support_model, test_scenes):
    for scene in test_scenes[:4]:
        for category in ("book", "laptop", "floor_light"):
            try:
                cands = placement_candidates(scene, category, support_model)
            except ValueError:
                continue
            assert_no_overlap(cands, support_model.size(category), scene.objects)
            if category == "floor_light":
                assert_no_overlap(cands, support_model.size(category), scene.furniture)


def assert_no_overlap(cands: PlacementCandidates, size, obstacles) -> None:
    """Interior points of every candidate footprint lie outside every obstacle footprint
    whose height interval overlaps it (an independent, sampled check; the points stay
    2 mm inside the footprint, as overlaps below COLLISION_TOLERANCE are touching)."""
    half = np.maximum(0.5 * np.asarray(size[:2]) - 2 * COLLISION_TOLERANCE, 0.0)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 5), np.linspace(-1, 1, 5)),
                    -1).reshape(-1, 2) * half
    c, s = np.cos(cands.yaw)[:, None], np.sin(cands.yaw)[:, None]
    points = np.stack([c * grid[:, 0] - s * grid[:, 1], s * grid[:, 0] + c * grid[:, 1]], -1)
    points = points + cands.position[:, None, :2]  # (P, 25, 2)
    low, high = cands.position[:, 2] - size[2] / 2, cands.position[:, 2] + size[2] / 2
    for obj in obstacles:
        vertical = (low < obj.top - 1e-3) & (obj.bottom < high - 1e-3)
        inside = MplPath(obj.footprint()).contains_points(points.reshape(-1, 2))
        assert not (inside.reshape(len(cands), -1).any(1) & vertical).any(), obj.id


def test_exclude_frees_the_space_of_an_object(support_model):
    piece = desk()
    book = book_on(piece, (2.0, 2.0))
    with_book = placement_candidates(room([piece], [book]), "laptop", support_model)
    empty = placement_candidates(room([piece]), "laptop", support_model)
    excluded = placement_candidates(room([piece], [book]), "laptop", support_model,
                                    exclude=["book"])
    assert 0 < len(with_book) < len(empty) == len(excluded)
    np.testing.assert_array_equal(excluded.position, empty.position)


def test_floor_candidates_avoid_furniture(support_model):
    cands = placement_candidates(room([desk()]), "floor_light", support_model)
    assert_no_overlap(cands, support_model.size("floor_light"), [desk()])
    assert np.allclose(cands.position[:, 2], support_model.size("floor_light")[2] / 2)
    assert cands.support_ids == (None,) and set(cands.support_category) == {FLOOR}


def test_counts_scale_with_grid_step(support_model):
    scene = room([desk(size=(2.0, 1.0, 0.75))])
    for category in ("laptop", "floor_light"):
        coarse = len(placement_candidates(scene, category, support_model, grid_step=0.1))
        fine = len(placement_candidates(scene, category, support_model, grid_step=0.05))
        assert 3.0 < fine / coarse < 5.0
    yaws = len(placement_candidates(scene, "laptop", support_model, num_yaws=4))
    assert yaws < len(placement_candidates(scene, "laptop", support_model, num_yaws=8))


def test_small_surface_falls_back_to_centres(support_model):
    tiny = desk(size=(0.15, 0.15, 0.7))
    cands = placement_candidates(room([tiny]), "laptop", support_model)
    assert len(cands) > 0
    assert (polygon_distances(np.asarray(tiny.support_surfaces[0].polygon),
                              cands.position[:, :2]) <= 1e-9).all()


def test_errors(support_model):
    with pytest.raises(ValueError, match=r"unknown object category 'unicorn'.*laptop"):
        placement_candidates(room([desk()]), "unicorn", support_model)
    with pytest.raises(ValueError, match=r"scene 'bare'.*'tv'"):
        placement_candidates(room([desk()], scene_id="bare"), "tv", support_model)
    with pytest.raises(ValueError, match="grid_step"):
        placement_candidates(room([desk()]), "laptop", support_model, grid_step=0.0)
    with pytest.raises(ValueError, match="not fitted"):
        SupportModel().support_types("laptop")


def test_min_probability_drops_rare_support_types(support_model):
    rare = min(support_model.support_types("laptop").values())
    scene = make_synthetic(1, seed=3, room_types=("living_room",))[0]
    with pytest.raises(ValueError, match="support surface"):
        placement_candidates(scene, "laptop", support_model, min_probability=rare + 1e-6)


def test_deterministic(support_model, test_scenes):
    a = placement_candidates(test_scenes[1], "book", support_model)
    b = placement_candidates(test_scenes[1], "book", support_model)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.yaw, b.yaw)
    np.testing.assert_array_equal(a.support_index, b.support_index)
    assert (a.yaw >= -math.pi).all() and (a.yaw < math.pi).all()


def test_to_placements_pads(support_model):
    scene = room([desk()])
    laptop = placement_candidates(scene, "laptop", support_model)
    light = placement_candidates(scene, "floor_light", support_model)
    placements = to_placements([laptop, None, light], [True, False, True])
    p_max = max(len(laptop), len(light))
    assert placements.position.shape == (3, p_max, 3) and placements.yaw.shape == (3, p_max)
    assert placements.valid.sum(1).tolist() == [len(laptop), 0, len(light)]
    np.testing.assert_allclose(placements.position[2, :len(light)].numpy(), light.position)
    assert placements.movable.tolist() == [True, False, True]
    assert placements.position.dtype == torch.float64
    with pytest.raises(ValueError, match="no valid candidate"):
        to_placements([laptop, None], [True, True])


def test_thor_room():
    from ilcrf_pyro.data import load_thor

    scenes = load_thor()
    model = SupportModel().fit(scenes[::2])
    scene = next(s for s in scenes[1::2] if s.room_type == "bedroom")
    for obj in scene.objects[:6]:
        try:
            cands = placement_candidates(scene, obj.category, model, exclude=[obj.id],
                                         min_probability=0.05)
        except ValueError as err:
            assert scene.id in str(err) or "unknown object category" in str(err)
            continue
        assert len(cands) > 0
        assert set(cands.support_category) <= set(model.support_types(obj.category))
        assert_no_overlap(cands, model.size(obj.category),
                          [o for o in scene.objects if o.id != obj.id])


def test_support_log_prior_is_a_distribution_over_candidates():
    """psi_o: exp sums to 1; each support type gets its learned share (renormalised over
    the types the room has), spread evenly over its candidates."""
    rooms = make_synthetic(8, seed=5)
    support = SupportModel().fit(rooms)
    for room in rooms[:3]:
        for category in sorted({o.category for o in room.objects} & set(support.categories_)):
            scene = room.without_objects({category})
            try:
                cands = placement_candidates(scene, category, support, grid_step=0.2)
            except ValueError:
                continue
            log_prior = support.log_prior(category, cands)
            assert log_prior.shape == (len(cands),) and np.isfinite(log_prior).all()
            assert np.exp(log_prior).sum() == pytest.approx(1.0)
            kinds = cands.support_category
            types = support.support_types(category)
            present = sorted(set(kinds.tolist()))
            total = sum(types[k] for k in present)
            for kind in present:
                mask = kinds == kind
                assert np.exp(log_prior[mask]).sum() == pytest.approx(types[kind] / total)
                assert np.ptp(log_prior[mask]) == pytest.approx(0.0, abs=1e-12)
