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


def test_seats_face_their_front_and_beds_outwards(rooms):
    """A chair's or sofa's seat faces the piece's yaw, a bed's edge strips face away from
    the bed; the people the rooms were arranged for sit that way."""
    for room in rooms:
        furniture = {f.id: f for f in room.scene.furniture}
        for piece in furniture.values():
            for seat in piece.seats:
                assert seat.facing is not None, (room.scene.id, piece.id)
                if piece.category == "bed":
                    out = np.subtract(seat.centroid, piece.position[:2])
                    assert out @ [math.cos(seat.facing), math.sin(seat.facing)] > 0.0
                    assert abs(wrap_angle(seat.facing - piece.yaw)) == pytest.approx(math.pi / 2)
                else:
                    assert seat.facing == piece.yaw, (room.scene.id, piece.id)
        for person in room.occupants:
            piece = furniture.get(person.furniture)
            if person.posture == "sitting" and piece.category != "bed":
                assert abs(wrap_angle(person.yaw - piece.seats[0].facing)) < 1e-9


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


# -- users: the occupant each object was arranged for ----------------------------------------
def _with_users(room):
    """(object, its user's index or None, the support's category) per small object."""
    return [(obj, u, None if obj.support is None else room.scene.get(obj.support).category)
            for obj, u in zip(room.scene.objects, room.users, strict=True)]


def test_users_are_aligned_with_the_objects_and_index_the_occupants(rooms):
    for room in rooms:
        assert len(room.users) == len(room.scene.objects), room.scene.id
        for user in room.users:
            assert user is None or (type(user) is int and 0 <= user < len(room.occupants)), (
                room.scene.id, user)
    assert sum(u is not None for room in rooms for u in room.users) >= 500


def test_objects_face_their_users(rooms):
    """The facing convention: an object with a user points its +x at that person.

    Every rule aims the objects it puts for a person at that person's position after the
    last placement jitter, so the bearing is exact: measured max 4e-16 rad over 1,600
    living rooms and bedrooms (5 seeds x 400), hence 1e-9 here. The one exception is
    the remote lying along a sofa arm, which faces across the sofa toward a point level
    with itself at the sitter's lateral place: measured max 6.7 deg over 500 arm
    remotes, hence 10 deg.
    """
    checked = Counter()
    for room in rooms:
        for obj, u, support in _with_users(room):
            if u is None:
                continue
            arm_remote = obj.category == "remote" and support == "sofa"
            tolerance = math.radians(10.0) if arm_remote else 1e-9
            error = _angle_to(obj, room.occupants[u].position[:2])
            assert error <= tolerance, (room.scene.id, obj.id)
            checked["arm remote" if arm_remote else "aimed"] += 1
    assert checked["aimed"] >= 1000 and checked["arm remote"] >= 20


def test_shared_and_decorative_objects_have_no_user(rooms):
    for room in rooms:
        for obj, u, support in _with_users(room):
            shared = (obj.category in ("decoration", "cushion", "shoe")
                      or support in ("shelf", "cabinet", "dresser")
                      or (obj.category == "tv" and support == "tv_stand"
                          and room.scene.room_type == "living_room")
                      or obj.source_type in ("bread", "fruit_bowl", "vase"))
            if shared:
                assert u is None, (room.scene.id, obj.id)


def _rooms_of(rooms, persona: str) -> list:
    chosen = [room for room in rooms if room.persona == persona]
    assert len(chosen) >= 8, persona
    return chosen


def test_couch_potato_arranges_for_the_sofa_sitter(rooms):
    """Remote, snack and mug (and phone, floor lamp) share one user: the sofa sitter."""
    for room in _rooms_of(rooms, "couch_potato"):
        kinds = {"remote", "snack", "mug", "phone", "floor_lamp"}
        users = {u for obj, u, _ in _with_users(room) if obj.source_type in kinds}
        assert len(users) == 1 and None not in users, room.scene.id
        sitter = room.occupants[users.pop()]
        assert sitter.posture == "sitting"
        assert room.scene.get(sitter.furniture).category == "sofa"
        placed = {o.source_type for o in room.scene.objects}
        assert {"remote", "snack", "mug"} <= placed, room.scene.id


def test_family_diners_each_get_one_place_setting(rooms):
    """One diner per dining chair; a diner's plate, fork, knife and glass are one setting."""
    for room in _rooms_of(rooms, "family"):
        chairs = {f.id for f in room.scene.furniture if f.category == "chair"}
        settings: dict[int, list] = {}
        for obj, u, support in _with_users(room):
            if u is not None and support == "dining_table":
                settings.setdefault(u, []).append(obj)
        diners = {room.occupants[u].furniture for u in settings}
        assert diners == chairs, room.scene.id
        for objects in settings.values():
            kinds = [o.source_type for o in objects]
            assert len(kinds) == len(set(kinds)), (room.scene.id, kinds)
            assert set(kinds) <= {"plate", "fork", "knife", "glass"}, (room.scene.id, kinds)
        plates = [o for o in room.scene.objects if o.source_type == "plate"
                  and room.scene.get(o.support).category == "dining_table"]
        assert len(plates) >= len(chairs) - 1, room.scene.id


def test_a_desk_holds_the_things_of_one_user(rooms):
    """Programmer and nomad: everything with a user on one desk shares the desk's sitter,
    keyboard and mouse included, and the desks of a room have different sitters."""
    checked = Counter()
    for persona in ("programmer", "laptop_nomad"):
        for room in _rooms_of(rooms, persona):
            desk_users: dict[str, set] = {}
            for obj, u, support in _with_users(room):
                if support != "desk":
                    continue
                if obj.category in ("monitor", "keyboard", "mouse", "laptop", "pen"):
                    assert u is not None, (room.scene.id, obj.id)
                if u is not None:
                    desk_users.setdefault(obj.support, set()).add(u)
                    checked[obj.category] += 1
            assert all(len(users) == 1 for users in desk_users.values()), room.scene.id
            sitters = [next(iter(users)) for users in desk_users.values()]
            assert len(set(sitters)) == len(sitters), room.scene.id
            assert all(room.occupants[u].posture == "sitting" for u in sitters)
    assert checked["keyboard"] >= 10 and checked["mouse"] >= 10 and checked["laptop"] >= 10


def test_kitchen_and_bedroom_users(rooms):
    """The cook's things are for the person at the stove, the sink's for the person at
    the sink, a nightstand's kit and a bedroom tv for the person at the bed head."""
    for room in rooms:
        for obj, u, support in _with_users(room):
            user = None if u is None else room.occupants[u]
            if support in ("stove", "sink") or obj.source_type == "vegetables":
                assert user is not None and user.posture == "standing", (room.scene.id, obj.id)
                assert room.scene.get(user.furniture).category in ("stove", "sink")
            if support == "nightstand" or (obj.category == "tv"
                                           and room.scene.room_type == "bedroom"):
                assert user is not None, (room.scene.id, obj.id)
                assert room.scene.get(user.furniture).category == "bed"


def test_share_of_objects_with_a_user(rooms):
    """Per category, the share of objects with a recorded user. Measured on these 200
    rooms: 1.0 for laptop, monitor, keyboard, mouse, pen, remote, phone, desk_light,
    floor_light, utensil and clean_tool (every rule that puts them puts them for one
    person); dishware 0.83 (385 / 466: the host's dishes and the stored ones have none);
    food 0.40; all objects 0.47 (1238 / 2628); decoration, cushion and shoe 0."""
    with_user, total = Counter(), Counter()
    for room in rooms:
        for obj, u, _ in _with_users(room):
            total[obj.category] += 1
            with_user[obj.category] += u is not None
    minimum = {"laptop": 0.95, "monitor": 0.95, "keyboard": 0.95, "mouse": 0.95,
               "pen": 0.95, "remote": 0.95, "phone": 0.95, "desk_light": 0.95,
               "floor_light": 0.95, "utensil": 0.95, "clean_tool": 0.95,
               "dishware": 0.75, "food": 0.3}
    for category, share in minimum.items():
        assert with_user[category] / total[category] >= share, category
    assert sum(with_user.values()) / sum(total.values()) >= 0.42
    assert with_user["decoration"] == with_user["cushion"] == with_user["shoe"] == 0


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
