"""Tests of the procedural synthetic rooms (ilcrf_pyro.data.synthetic)."""

from __future__ import annotations

import ast
import math
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from ilcrf_pyro import geometry
from ilcrf_pyro.data import synthetic
from ilcrf_pyro.data.synthetic import (
    MAX_FURNITURE,
    MAX_OBJECTS,
    MIN_OBJECTS,
    OBJECT_CATEGORIES,
    PERSONAS,
    ROOM_TYPES,
    make_synthetic,
    make_synthetic_rooms,
)
from ilcrf_pyro.geometry import polygon_distance
from ilcrf_pyro.scene import Scene, wrap_angle

SEEDS = (0, 1, 2, 3, 4)


@pytest.fixture(scope="module")
def rooms():
    """200 rooms: 40 per seed, all four room types."""
    return [room for seed in SEEDS for room in make_synthetic_rooms(40, seed=seed)]


@pytest.fixture(scope="module")
def scenes(rooms):
    return [room.scene for room in rooms]


# -- independent geometry for the checks -------------------------------------------------------
def _separated(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """Separating-axis test for convex polygons: True if some axis separates them by ``gap``."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pb.min(0) - pa.max(0) >= gap) | (pa.min(0) - pb.max(0) >= gap)):
            return True
    return False


def _outline(obj) -> np.ndarray:
    """Points of an object's outline: box corners or 16 points of its circle."""
    if obj.shape == "cylinder":
        radius = 0.5 * min(obj.size[:2])
        angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        return np.asarray(obj.position[:2]) + radius * np.stack([np.cos(angles),
                                                                  np.sin(angles)], 1)
    return obj.footprint()


def _ray_hits(origin, yaw, polygon, length=2.5) -> bool:
    steps = np.linspace(0.0, length, 126)[:, None]
    points = np.asarray(origin) + steps * np.array([math.cos(yaw), math.sin(yaw)])
    return bool(MplPath(np.asarray(polygon)).contains_points(points).any())


def _angle_to(obj, target) -> float:
    direction = math.atan2(target[1] - obj.position[1], target[0] - obj.position[0])
    return abs(wrap_angle(direction - obj.yaw))


def _seat_distance(scene: Scene, xy) -> float:
    return min(polygon_distance(np.asarray(s.polygon), np.asarray(xy))
               for f in scene.furniture for s in f.seats)


# -- determinism and arguments -----------------------------------------------------------------
def test_same_seed_gives_equal_scenes():
    assert make_synthetic(8, seed=3) == make_synthetic(8, seed=3)


def test_scene_i_does_not_depend_on_n_scenes():
    assert make_synthetic(5)[:3] == make_synthetic(3)
    assert make_synthetic(6, seed=2, room_types=["kitchen"])[:2] == make_synthetic(
        2, seed=2, room_types=["kitchen"])


def test_different_seeds_differ():
    first, second = make_synthetic(8, seed=0), make_synthetic(8, seed=1)
    assert all(a != b for a, b in zip(first, second, strict=True))
    assert len({s.to_json() for s in first}) == len(first)


def test_ids_and_room_types_cycle_in_order():
    scenes = make_synthetic(9, seed=5)
    assert [s.room_type for s in scenes] == [ROOM_TYPES[i % 4] for i in range(9)]
    assert [s.id for s in scenes][:2] == ["synthetic_living_room_000", "synthetic_office_001"]
    assert scenes[8].id == "synthetic_living_room_008"


def test_room_types_filter():
    assert {s.room_type for s in make_synthetic(5, room_types=["kitchen"])} == {"kitchen"}
    mixed = make_synthetic(4, room_types=("office", "bedroom"))
    assert [s.room_type for s in mixed] == ["office", "bedroom", "office", "bedroom"]
    assert make_synthetic(0) == []


@pytest.mark.parametrize("n_scenes", [-1, 2.5, "3", None, True])
def test_bad_n_scenes(n_scenes):
    with pytest.raises(ValueError, match="n_scenes"):
        make_synthetic(n_scenes)


@pytest.mark.parametrize("room_types", [["garage"], ["kitchen", "attic"], "kitchen", []])
def test_bad_room_types_list_the_valid_ones(room_types):
    with pytest.raises(ValueError, match="living_room"):
        make_synthetic(2, room_types=room_types)


@pytest.mark.parametrize("seed", [-1, 1.5, "0"])
def test_bad_seed(seed):
    with pytest.raises(ValueError, match="seed"):
        make_synthetic(2, seed=seed)


# -- validity ------------------------------------------------------------------------------------
def test_every_scene_validates_and_round_trips(scenes):
    assert {s.room_type for s in scenes} == set(ROOM_TYPES)
    for scene in scenes:
        assert scene.validate() is scene
        assert Scene.from_json(scene.to_json()) == scene


def test_counts_and_categories(scenes):
    for scene in scenes:
        assert MIN_OBJECTS <= len(scene.objects) <= MAX_OBJECTS, scene.id
        assert 4 <= len(scene.furniture) <= MAX_FURNITURE, scene.id
        assert set(scene.categories) <= set(OBJECT_CATEGORIES), scene.id
    assert {c for scene in scenes for c in scene.categories} == set(OBJECT_CATEGORIES)


def test_seats_are_at_sitting_height(scenes):
    for scene in scenes:
        for piece in scene.furniture:
            for seat in piece.seats:
                assert 0.42 <= seat.height <= 0.5, (scene.id, piece.id)
                assert seat.height < piece.top or piece.category == "bed"


# -- physical consistency ------------------------------------------------------------------------
def test_supported_objects_rest_on_a_surface_of_their_support(scenes):
    for scene in scenes:
        furniture = {f.id: f for f in scene.furniture}
        for obj in scene.objects:
            if obj.support is None:
                assert abs(obj.bottom) < 1e-3, (scene.id, obj.id)
                continue
            outline = _outline(obj)
            resting = [s for s in furniture[obj.support].support_surfaces
                       if abs(s.height - obj.bottom) < 1e-3
                       and all(polygon_distance(np.asarray(s.polygon), p) < 1e-6
                               for p in outline)]
            assert resting, (scene.id, obj.id, obj.support)


def test_floor_objects_are_floor_lamps_and_shoes_clear_of_furniture(scenes):
    for scene in scenes:
        for obj in scene.objects:
            if obj.support is None:
                assert obj.category in {"floor_light", "shoe"}
                assert all(_separated(_outline(obj), f.footprint(), 0.0)
                           for f in scene.furniture), (scene.id, obj.id)


def test_furniture_footprints_do_not_overlap(scenes):
    for scene in scenes:
        prints = [f.footprint() for f in scene.furniture]
        for i in range(len(prints)):
            for j in range(i):
                assert _separated(prints[i], prints[j], -1e-3), (
                    scene.id, scene.furniture[i].id, scene.furniture[j].id)


def test_everything_is_inside_the_room(scenes):
    for scene in scenes:
        x0, y0, x1, y1 = scene.bounds()
        for piece in scene.furniture:
            corners = piece.footprint()
            assert (corners >= [x0 - 1e-6, y0 - 1e-6]).all(), (scene.id, piece.id)
            assert (corners <= [x1 + 1e-6, y1 + 1e-6]).all(), (scene.id, piece.id)
        for obj in scene.objects:
            assert x0 <= obj.position[0] <= x1 and y0 <= obj.position[1] <= y1


def test_small_objects_do_not_overlap(scenes):
    for scene in scenes:
        groups: dict[tuple, list] = {}
        for obj in scene.objects:
            groups.setdefault((obj.support, round(obj.bottom, 3)), []).append(obj)
        for group in groups.values():
            prints = [_outline(o) for o in group]
            for i in range(len(prints)):
                for j in range(i):
                    assert _separated(prints[i], prints[j], 0.0), (
                        scene.id, group[i].id, group[j].id)


def test_occupants_sit_on_seats_or_stand_on_the_floor(rooms):
    for room in rooms:
        furniture = {f.id: f for f in room.scene.furniture}
        for person in room.occupants:
            assert person.handedness in ("left", "right")
            if person.posture == "standing":
                assert person.position[2] == 0.0
            else:
                seat = furniture[person.furniture]
                heights = [s.height for s in (*seat.seats, *seat.support_surfaces)]
                assert min(abs(h - person.position[2]) for h in heights) < 1e-9


# -- personas ------------------------------------------------------------------------------------
def test_personas_are_diverse(rooms):
    first_40 = rooms[:40]
    assert len({room.persona for room in first_40}) >= 3
    used = Counter((room.scene.room_type, room.persona) for room in rooms)
    assert {(t, p.name) for t, ps in PERSONAS.items() for p in ps} == set(used)


def _tv_to_sofa(scene: Scene) -> float | None:
    tvs = [o for o in scene.objects if o.category == "tv"]
    sofas = [f for f in scene.furniture if f.category == "sofa"]
    if not tvs or not sofas:
        return None
    return math.dist(tvs[0].position[:2], sofas[0].position[:2])


def test_couch_potato_watches_from_further_than_the_reader():
    living = make_synthetic_rooms(160, seed=11, room_types=["living_room"])
    distances: dict[str, list[float]] = {}
    for room in living:
        distance = _tv_to_sofa(room.scene)
        if distance is not None:
            distances.setdefault(room.persona, []).append(distance)
    far, near = np.array(distances["couch_potato"]), np.array(distances["reader"])
    assert len(far) >= 20 and len(near) >= 20
    assert far.mean() - near.mean() > 0.3
    assert np.median(far) > np.quantile(near, 0.9)
    assert all(2.0 <= d <= 4.0 for ds in distances.values() for d in ds)


def test_mouse_is_on_the_users_hand_side(rooms):
    checked = Counter()
    for room in rooms:
        sitters = [p for p in room.occupants if p.posture == "sitting"]
        for mouse in (o for o in room.scene.objects if o.category == "mouse"):
            user = min(sitters, key=lambda p: math.dist(p.position[:2], mouse.position[:2]))
            dx = mouse.position[0] - user.position[0]
            dy = mouse.position[1] - user.position[1]
            left = -math.sin(user.yaw) * dx + math.cos(user.yaw) * dy
            assert (left > 0) == (user.handedness == "left"), (room.scene.id, mouse.id)
            checked[user.handedness] += 1
    assert checked["right"] >= 10


# -- semantics -----------------------------------------------------------------------------------
def test_tv_faces_the_sofa_or_the_bed(scenes):
    checked = 0
    for scene in scenes:
        seats = [f for f in scene.furniture if f.category in ("sofa", "bed")]
        for tv in (o for o in scene.objects if o.category == "tv"):
            target = min(seats, key=lambda f: math.dist(f.position[:2], tv.position[:2]))
            assert _angle_to(tv, target.position[:2]) < math.radians(30), (scene.id, tv.id)
            checked += 1
    assert checked >= 30


def test_screens_face_a_seat(scenes):
    """The ray from a monitor's or laptop's screen meets a seat within 1.5 m."""
    checked = 0
    for scene in scenes:
        seats = [s.polygon for f in scene.furniture for s in f.seats]
        for screen in (o for o in scene.objects if o.category in ("monitor", "laptop")):
            assert any(_ray_hits(screen.position[:2], screen.yaw, seat, length=1.5)
                       for seat in seats), (scene.id, screen.id)
            checked += 1
    assert checked >= 40


def test_laptops_are_near_seats_unlike_random_surface_points(scenes):
    rng = np.random.default_rng(0)
    laptop_near, random_near = [], []
    for scene in scenes:
        for laptop in (o for o in scene.objects if o.category == "laptop"):
            laptop_near.append(_seat_distance(scene, laptop.position[:2]) <= 1.0)
        surfaces = [s for f in scene.furniture if not f.seats for s in f.support_surfaces]
        if not surfaces:
            continue
        areas = np.array([s.area for s in surfaces])
        for k in rng.choice(len(surfaces), size=5, p=areas / areas.sum()):
            polygon = np.asarray(surfaces[k].polygon)
            weights = rng.dirichlet(np.ones(len(polygon)))
            random_near.append(_seat_distance(scene, weights @ polygon) <= 1.0)
    assert len(laptop_near) >= 30
    assert np.mean(laptop_near) >= 0.95
    assert np.mean(laptop_near) > np.mean(random_near) + 0.3


def test_cushions_rest_on_seats_or_beds(scenes):
    for scene in scenes:
        for cushion in (o for o in scene.objects if o.category == "cushion"):
            assert scene.get(cushion.support).category in ("sofa", "armchair", "bed")


# -- speed and independence from the model -------------------------------------------------------
def test_one_hundred_scenes_are_fast():
    make_synthetic(1)  # imports done
    start = time.perf_counter()
    make_synthetic(100, seed=7)
    assert time.perf_counter() - start < 2.0


def _project_imports(path: Path) -> set[str]:
    """The ``ilcrf_pyro`` modules a file imports (a relative import counts as its package)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    imported = {a.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                for a in node.names}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imported.add(synthetic.__name__ if node.level else node.module)
    return {m for m in imported if m.split(".")[0] == "ilcrf_pyro"}


def test_generator_uses_no_model_code():
    """No ILCRF potential, affordance or learned quantity shapes the rooms: every module of
    the generator imports only the scene types, the plane geometry and its own modules,
    and the geometry imports nothing of the project."""
    modules = sorted(Path(synthetic.__file__).parent.rglob("*.py"))
    assert {m.stem for m in modules} >= {"__init__", "furniture", "layouts", "personas", "rules"}
    for path in modules:
        outside = {m for m in _project_imports(path)
                   if m != synthetic.__name__ and not m.startswith(synthetic.__name__ + ".")}
        assert outside <= {"ilcrf_pyro.scene", "ilcrf_pyro.geometry"}, (path.name, outside)
    assert _project_imports(Path(geometry.__file__)) == set()
