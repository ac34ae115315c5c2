"""Tests of the AI2-THOR loader: the shipped metadata (skipped without procthor) and small files."""

from __future__ import annotations

import json
import math
from collections import Counter

import numpy as np
import pytest

from ilcrf_pyro.data.thor import (
    ENV_VAR,
    FLIPPED_FRONT,
    FURNITURE_TYPES,
    MIN_EXTENT,
    ROBOTHOR_MARGIN,
    ROOM_TYPES,
    SEAT_RULES,
    SUPPORT_FACES,
    THOR_TO_CATEGORY,
    WALL_TYPES,
    category_of,
    load_thor,
    metadata_path,
    support_heights,
    thor_summary,
    thor_to_ours,
    thor_yaw,
)
from ilcrf_pyro.geometry import polygon_distance
from ilcrf_pyro.scene import Scene

PAPER_CATEGORIES = {"book", "clean_tool", "laptop", "monitor", "keyboard", "mouse", "pen",
                    "decoration", "dishware", "pan", "cushion", "tv", "desk_light",
                    "floor_light", "utensil", "food", "shoe", "remote", "phone"}
TABLE_TYPES = ("CounterTop", "DiningTable", "SideTable", "CoffeeTable", "Dresser", "TVStand")


# -- fixtures: the shipped file ----------------------------------------------------------
@pytest.fixture(scope="module")
def thor_file():
    try:
        path = metadata_path()
    except FileNotFoundError as err:
        pytest.skip(str(err))
    if not path.is_file():
        pytest.skip(f"no AI2-THOR metadata at {path}")
    return path


@pytest.fixture(scope="module")
def scenes(thor_file):
    return load_thor(path=thor_file)


@pytest.fixture(scope="module")
def raw(thor_file):
    with thor_file.open("rb") as handle:
        return json.load(handle)


@pytest.fixture(scope="module")
def raw_by_id(raw):
    """(scene id, objectId) -> metadata dict."""
    return {(f"{name}_{k:02d}", meta["objectId"]): meta
            for name, key in ROOM_TYPES.items()
            for k, metas in enumerate(raw[key], start=1) for meta in metas}


# -- counts --------------------------------------------------------------------------------
def test_scene_counts_and_ids(scenes):
    per_type = Counter(s.room_type for s in scenes)
    assert len(scenes) == 195
    assert per_type == {"kitchen": 30, "living_room": 30, "bedroom": 30, "bathroom": 30,
                        "robothor": 75}
    assert [s.id for s in scenes[:2]] == ["kitchen_01", "kitchen_02"]
    assert scenes[-1].id == "robothor_75"
    assert [s.room_type for s in scenes] == sorted(
        (s.room_type for s in scenes), key=list(ROOM_TYPES).index)


def test_raw_totals_are_accounted_for(scenes, raw, thor_file):
    raw_types = Counter(m["objectType"] for rooms in raw.values() for ms in rooms for m in ms)
    summary = thor_summary(thor_file)
    assert sum(raw_types.values()) == summary["raw_objects"] == 8715
    assert len(raw_types) == summary["raw_types"] == 118
    assert (summary["floors"], summary["furniture"], summary["objects"],
            summary["dropped"]) == (120, 4442, 4152, 1)
    assert summary["furniture"] == sum(len(s.furniture) for s in scenes)
    assert summary["objects"] == sum(len(s.objects) for s in scenes)
    kept = Counter(o.source_type for s in scenes for o in s.all_objects)
    assert kept + Counter(summary["dropped_types"]) + Counter(Floor=summary["floors"]) \
        == raw_types
    assert not set(summary["furniture_types"]) & set(summary["object_types"])
    assert summary["clamped_extents"] <= 10 and summary["aabb_yaw_dropped"] <= 10


def test_every_scene_validates(scenes):
    for scene in scenes:
        scene.validate()
    ids = [o.id for s in scenes for o in s.all_objects]
    assert all(min(o.size) >= MIN_EXTENT for s in scenes for o in s.all_objects)
    assert len(ids) == 8594


# -- coordinates ------------------------------------------------------------------------
def test_handedness_and_yaw_convention():
    basis = thor_to_ours(np.eye(3))  # rows: thor x, y, z in our frame
    assert np.allclose(basis, [[1, 0, 0], [0, 0, 1], [0, 1, 0]])
    # A reflection (det -1) is what turns the left-handed frame into a right-handed one;
    # thor's up (y) becomes our z and the floor plane keeps its orientation.
    assert np.linalg.det(basis) == pytest.approx(-1.0)
    assert np.allclose(basis[1], [0, 0, 1])
    assert thor_yaw(0.0) == pytest.approx(math.pi / 2)  # Unity forward +z -> our +y
    assert thor_yaw(90.0) == pytest.approx(0.0)  # clockwise from above: +z turns to +x
    assert thor_yaw(180.0) == pytest.approx(-math.pi / 2)
    assert thor_yaw(0.0, flipped=True) == pytest.approx(-math.pi / 2)
    assert -math.pi <= thor_yaw(-90.0) < math.pi


def test_yaw_size_and_centre_match_oriented_corners(scenes, raw_by_id):
    checked = 0
    for scene in scenes:
        for obj in scene.all_objects:
            box = raw_by_id[scene.id, obj.id]["objectOrientedBoundingBox"]
            if not box:
                continue
            corners = thor_to_ours(box["cornerPoints"])
            if np.ptp(corners[:4, 2]) > 1e-3:
                continue  # tilted: no horizontal edges
            front = corners[0] - corners[3]
            expected = math.atan2(front[1], front[0])
            if obj.source_type in FLIPPED_FRONT:
                expected += math.pi
            error = abs(math.remainder(obj.yaw - expected, 2 * math.pi))
            assert error < math.radians(0.1), obj.id  # measured: at most 0.06 degrees
            # Stored corners and rotation agree to within 3 mm (rounding in the file).
            assert obj.size[0] == pytest.approx(max(np.linalg.norm(front), MIN_EXTENT),
                                                abs=5e-3)
            assert obj.size[1] == pytest.approx(
                max(np.linalg.norm(corners[1] - corners[0]), MIN_EXTENT), abs=5e-3)
            assert np.allclose(obj.position[:2], corners[:, :2].mean(axis=0), atol=5e-3)
            checked += 1
    assert checked > 3000


def _distance_to_wall(scene: Scene, point: np.ndarray, direction: np.ndarray) -> float:
    low, high = np.min(scene.extent, axis=0), np.max(scene.extent, axis=0)
    steps = [((high[k] if direction[k] > 0 else low[k]) - point[k]) / direction[k]
             for k in range(2) if abs(direction[k]) > 1e-9]
    return min(steps)


@pytest.mark.parametrize("thor_type", ["Fridge", "Television", "Toilet", "Microwave",
                                       "LightSwitch", "Sofa", "Bed"])
def test_yaw_is_the_front_away_from_the_wall(scenes, thor_type):
    backs_at_wall = []
    for scene in scenes:
        if scene.room_type == "robothor":
            continue
        for obj in scene.all_objects:
            if obj.source_type == thor_type:
                front = np.array([math.cos(obj.yaw), math.sin(obj.yaw)])
                centre = np.asarray(obj.position[:2])
                backs_at_wall.append(_distance_to_wall(scene, centre, -front)
                                     < _distance_to_wall(scene, centre, front))
    assert len(backs_at_wall) >= 30
    assert np.mean(backs_at_wall) >= 0.8


def test_z_is_up_with_the_floor_at_zero(scenes):
    by_type: dict[str, list] = {}
    for scene in scenes:
        for obj in scene.all_objects:
            by_type.setdefault(obj.source_type, []).append(obj)
    assert min(o.bottom for objs in by_type.values() for o in objs) >= 0.0
    for thor_type in ("Sofa", "Bed", "Fridge", "Toilet", "ArmChair", "Dresser"):
        assert np.median([o.bottom for o in by_type[thor_type]]) < 0.02, thor_type
    tops = np.array([o.top for t in TABLE_TYPES[:4] for o in by_type[t]])
    assert np.mean((tops >= 0.4) & (tops <= 1.0)) > 0.85
    assert 0.5 < np.median(tops) < 0.9
    tvs = by_type["Television"]
    assert min(o.top for o in tvs) > 0.5 and np.mean([o.bottom > 0.2 for o in tvs]) > 0.9
    assert np.median([o.bottom for o in by_type["Painting"]]) > 0.8


def test_extent_contains_nearly_everything(scenes):
    outside = {(s.id, o.id): polygon_distance(np.asarray(s.extent), np.asarray(o.position[:2]))
               for s in scenes for o in s.all_objects}
    stuck_out = {key: d for key, d in outside.items() if d > 0.0}
    assert max(stuck_out.values()) < 0.35  # measured 0.29 m: a mirror in kitchen_30
    assert len(stuck_out) < 30
    types = {o.source_type for s in scenes for o in s.all_objects if (s.id, o.id) in stuck_out}
    assert types <= WALL_TYPES


def test_robothor_extent_is_the_object_bounds_plus_margin(scenes):
    scene = next(s for s in scenes if s.room_type == "robothor")
    corners = np.concatenate([o.footprint() for o in scene.all_objects])
    xmin, ymin, xmax, ymax = scene.bounds()
    assert (xmin, ymin) == pytest.approx(tuple(corners.min(axis=0) - ROBOTHOR_MARGIN))
    assert (xmax, ymax) == pytest.approx(tuple(corners.max(axis=0) + ROBOTHOR_MARGIN))


# -- furniture, surfaces, supports -----------------------------------------------------
def test_furniture_tables_are_consistent(raw):
    assert WALL_TYPES.issubset(FURNITURE_TYPES)
    assert set(SUPPORT_FACES) <= set(FURNITURE_TYPES) - WALL_TYPES
    assert set(SEAT_RULES) <= set(FURNITURE_TYPES) - WALL_TYPES
    assert {t for t, face in SUPPORT_FACES.items() if face == "seat"} <= set(SEAT_RULES)
    assert not set(FURNITURE_TYPES) & set(THOR_TO_CATEGORY)
    pickupable = {m["objectType"] for rooms in raw.values() for ms in rooms for m in ms
                  if m["pickupable"]}
    assert not pickupable & set(FURNITURE_TYPES)


def test_surfaces_and_seats(scenes):
    furniture = [f for s in scenes for f in s.furniture]
    for piece in furniture:
        kind = piece.source_type
        assert bool(piece.seats) == (kind in SEAT_RULES), piece.id
        assert bool(piece.support_surfaces) == (kind in SUPPORT_FACES), piece.id
        for surface in piece.support_surfaces + piece.seats:
            assert piece.bottom - 1e-9 <= surface.height <= piece.top + 1e-9
            assert surface.area <= piece.size[0] * piece.size[1] + 1e-9
    sofas = [f for f in furniture if f.source_type == "Sofa"]
    seat_heights = np.array([f.seats[0].height for f in sofas])
    assert np.all(seat_heights < [f.top for f in sofas])
    assert 0.35 < np.median(seat_heights) < 0.5
    assert all(f.seats[0].area < f.size[0] * f.size[1] for f in sofas)
    tables = [f for f in furniture if f.source_type in TABLE_TYPES]
    assert all(f.support_surfaces[0].height == pytest.approx(f.top) for f in tables)
    shelves = [f for f in furniture if f.source_type == "Shelf"]
    assert all(f.support_surfaces[0].height == pytest.approx(f.bottom) for f in shelves)


def test_seats_with_a_back_face_the_front(scenes):
    """Chairs, armchairs, sofas and toilets are sat on facing their front; beds, stools
    and ottomans any way (``Surface.facing`` None)."""
    faced = Counter()
    for piece in (f for s in scenes for f in s.furniture):
        for seat in piece.seats:
            if piece.source_type in ("Bed", "Stool", "Ottoman"):
                assert seat.facing is None, piece.id
            elif seat.facing is not None:
                assert seat.facing == piece.yaw, piece.id
                faced[piece.source_type] += 1
    assert set(faced) == {"ArmChair", "Chair", "Sofa", "Toilet"}


def test_objects_rest_on_their_supports(scenes):
    gaps, gaps_on_tables, inside = [], [], []
    for scene in scenes:
        for obj in scene.all_objects:
            if obj.support is None:
                continue
            below = scene.get(obj.support)
            gap = min(abs(h - obj.bottom) for h in support_heights(below))
            gaps.append(gap)
            if below.source_type in TABLE_TYPES:
                gaps_on_tables.append(gap)
            inside.append(polygon_distance(below.footprint(), np.asarray(obj.position[:2]))
                          < 0.05)
    gaps = np.array(gaps)
    assert len(gaps) > 3000
    assert np.mean(gaps < 0.03) > 0.8  # measured 0.84; the rest hang or sit inside
    assert np.mean(gaps < 0.05) > 0.85
    assert np.mean(np.array(gaps_on_tables) < 0.03) > 0.93
    assert np.mean(inside) > 0.97


def test_the_closest_parent_is_the_support(scenes, raw_by_id):
    """Listed on the floor and on a sofa/table: an object well above the floor gets the other."""
    checked = 0
    for scene in scenes:
        floors = {m for (sid, m) in raw_by_id if sid == scene.id and m.startswith("Floor|")}
        for obj in scene.objects:
            parents = raw_by_id[scene.id, obj.id]["parentReceptacles"] or []
            if len(parents) == 2 and floors & set(parents) and obj.bottom > 0.2:
                assert obj.support == next(p for p in parents if p not in floors)
                checked += 1
    assert checked >= 10


def test_categories(scenes):
    objects = [o for s in scenes for o in s.objects]
    mugs = [o for o in objects if o.source_type == "Mug"]
    assert mugs and {o.category for o in mugs} == {"dishware"}
    assert {o.category for o in objects if o.source_type == "Television"} == {"tv"}
    assert {o.category for o in objects if o.source_type == "Pillow"} == {"cushion"}
    assert set(THOR_TO_CATEGORY.values()) <= PAPER_CATEGORIES
    assert {o.category for o in objects} >= PAPER_CATEGORIES - {"keyboard", "mouse"}
    furniture = [f for s in scenes for f in s.furniture]
    assert {f.category for f in furniture} == set(FURNITURE_TYPES.values())
    assert category_of("AlarmClock") == "alarm_clock"
    assert category_of("TVStand") == "tv_stand" and category_of("CD") == "cd"
    assert category_of("ArmChair") == "armchair"
    wall = [f for f in furniture if f.source_type in WALL_TYPES]
    assert wall and not any(f.seats or f.support_surfaces for f in wall)


# -- API ---------------------------------------------------------------------------------
def test_room_type_filter(scenes, thor_file):
    kitchens = load_thor(["kitchen"], path=thor_file)
    assert len(kitchens) == 30 and {s.room_type for s in kitchens} == {"kitchen"}
    assert [s.id for s in load_thor("bathrooms", path=thor_file)][:1] == ["bathroom_01"]
    mixed = load_thor(("robothor", "bedroom", "bedrooms"), path=thor_file)
    assert [s.room_type for s in mixed] == ["bedroom"] * 30 + ["robothor"] * 75
    assert load_thor(path=thor_file) is not scenes and load_thor(path=thor_file)[0] is scenes[0]
    with pytest.raises(ValueError, match=r"room type 'office'; valid: \[.*'kitchen'"):
        load_thor(["office"], path=thor_file)


def test_json_round_trip(scenes):
    for room_type in ROOM_TYPES:
        scene = next(s for s in scenes if s.room_type == room_type)
        assert Scene.from_json(scene.to_json()) == scene


# -- small files: override path, environment variable, bad input -------------------------
def _meta(object_id: str, kind: str, centre, size, rotation_y: float = 0.0, *,
          oriented: bool = False, parents=None, pickupable: bool = False,
          moveable: bool = False) -> dict:
    """AI2-THOR-style metadata of a box with ``centre`` (x, y, z) in AI2-THOR axes and
    ``size`` = (width along its local x, height, depth along its local z)."""
    centre = np.asarray(centre, dtype=float)
    half_w, half_h, half_d = 0.5 * np.asarray(size, dtype=float)
    theta = math.radians(rotation_y)
    x_axis = np.array([math.cos(theta), 0.0, -math.sin(theta)])
    z_axis = np.array([math.sin(theta), 0.0, math.cos(theta)])
    # AI2-THOR order: corner 0 - corner 3 runs along +z, corner 1 - corner 0 along -x.
    plan = [(1, 1), (-1, 1), (-1, -1), (1, -1)]
    corners = [centre + sx * half_w * x_axis + sy * half_h * np.array([0, 1, 0])
               + sz * half_d * z_axis for sy in (-1, 1) for sx, sz in plan]
    corners = np.array(corners)
    low, high = corners.min(axis=0), corners.max(axis=0)
    return {
        "objectId": object_id, "objectType": kind,
        "position": dict(zip("xyz", centre.tolist(), strict=True)),
        "rotation": {"x": 0.0, "y": rotation_y, "z": 0.0},
        "axisAlignedBoundingBox": {
            "center": dict(zip("xyz", (0.5 * (low + high)).tolist(), strict=True)),
            "size": dict(zip("xyz", (high - low).tolist(), strict=True)),
            "cornerPoints": [[a, b, c] for a in (high[0], low[0]) for b in (high[1], low[1])
                             for c in (high[2], low[2])]},
        "objectOrientedBoundingBox": {"cornerPoints": corners.tolist()} if oriented else None,
        "parentReceptacles": parents, "pickupable": pickupable, "moveable": moveable,
        "receptacle": False,
    }


def _tiny_file(tmp_path):
    kitchen = [
        _meta("Floor|0", "Floor", (0.0, -0.05, 0.0), (4.0, 0.1, 3.0)),
        _meta("Table|1", "DiningTable", (1.0, 0.375, 0.5), (1.2, 0.75, 0.8), 90.0),
        _meta("Mug|2", "Mug", (1.0, 0.8, 0.5), (0.08, 0.1, 0.08), 30.0, oriented=True,
              parents=["Floor|0", "Table|1"], pickupable=True),
        _meta("Painting|3", "Painting", (-1.99, 1.5, 0.0), (0.8, 0.6, 0.03), 90.0),
        _meta("Gadget|4", "Gadget", (-1.0, 0.2, -1.0), (0.2, 0.4, 0.2)),
        _meta("Robot|5", "RobotToy", (-0.5, 0.1, -1.0), (0.2, 0.2, 0.2), moveable=True),
    ]
    robothor = [
        _meta("Sofa|1", "Sofa", (0.0, 0.4, 0.0), (2.0, 0.8, 0.9), 180.0, oriented=True,
              moveable=True),
        _meta("Pillow|2", "Pillow", (0.0, 0.5, 0.1), (0.4, 0.2, 0.4), oriented=True,
              parents=["Sofa|1"], pickupable=True),
    ]
    path = tmp_path / "tiny-metadata.json"
    path.write_text(json.dumps({"kitchens": [kitchen], "robothor": [robothor]}))
    return path


def test_small_file_through_path_and_environment(tmp_path, monkeypatch):
    path = _tiny_file(tmp_path)
    kitchen, robothor = load_thor(path=path)
    monkeypatch.setenv(ENV_VAR, str(path))
    assert load_thor() == [kitchen, robothor]
    assert kitchen.id == "kitchen_01" and robothor.id == "robothor_01"
    assert kitchen.bounds() == pytest.approx((-2.0, -1.5, 2.0, 1.5))
    table, painting, gadget = kitchen.furniture
    mug, robot = kitchen.objects
    assert table.position == pytest.approx((1.0, 0.5, 0.375))  # (x, z, y), floor top at 0
    assert table.yaw == pytest.approx(0.0) and table.size == pytest.approx((0.8, 1.2, 0.75))
    assert table.support_surfaces[0].height == pytest.approx(0.75) and not table.seats
    assert mug.support == "Table|1" and mug.category == "dishware" and mug.source_type == "Mug"
    assert mug.yaw == pytest.approx(math.radians(60.0))
    assert mug.size == pytest.approx((0.08, 0.08, 0.1)) and mug.bottom == pytest.approx(0.75)
    assert painting.category == "painting" and not painting.support_surfaces
    assert gadget.category == "gadget" and robot.category == "robot_toy"  # by flags
    sofa, = robothor.furniture
    pillow, = robothor.objects
    assert sofa.yaw == pytest.approx(-math.pi / 2)  # rotation 180: front towards -y
    seat, = sofa.seats
    assert seat.height == pytest.approx(0.4) and seat.area == pytest.approx(0.75 * 0.9 * 2.0)
    assert max(y for _, y in seat.polygon) == pytest.approx(0.45 - 0.25 * 0.9)
    assert sofa.support_surfaces == sofa.seats and pillow.support == "Sofa|1"
    assert robothor.bounds() == pytest.approx((-1.1, -0.55, 1.1, 0.55))
    summary = thor_summary(path)
    assert (summary["floors"], summary["furniture"], summary["objects"]) == (1, 4, 3)


@pytest.mark.parametrize(("text", "message"), [
    ("{not json", "malformed JSON at line 1"),
    ("[]", "expected a JSON object"),
    ('{"offices": []}', "expected the keys"),
    ('{"kitchens": {}}', "must be a list of scenes"),
    ('{"kitchens": [[{"objectType": "Mug"}]]}', "scene kitchen_01: malformed object"),
])
def test_bad_files_name_the_file(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as caught:
        load_thor(path=path)
    assert "bad.json" in str(caught.value)


def test_missing_file(tmp_path, monkeypatch):
    missing = tmp_path / "nowhere.json"
    with pytest.raises(FileNotFoundError, match=r"nowhere\.json"):
        load_thor(path=missing)
    monkeypatch.setenv(ENV_VAR, str(missing))
    with pytest.raises(FileNotFoundError, match=r"nowhere\.json"):
        load_thor()
