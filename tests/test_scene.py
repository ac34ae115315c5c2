"""Scene model: exact JSON round trip and one clear error per kind of bad input."""

from __future__ import annotations

import copy
import json
import math
import os
import stat

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ilcrf_pyro import Scene, SceneError, SceneObject, Surface
from ilcrf_pyro.scene import MAX_MAGNITUDE


def _square(cx: float, cy: float, half: float) -> list[list[float]]:
    return [[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half],
            [cx - half, cy + half]]


def good_scene_dict() -> dict:
    return {
        "id": "office_01",
        "room_type": "office",
        "extent": _square(2.0, 2.0, 2.0),
        "furniture": [
            {"id": "desk_1", "category": "desk", "position": [1.0, 1.0, 0.375], "yaw": 0.0,
             "size": [1.2, 0.6, 0.75],
             "support_surfaces": [{"height": 0.75, "polygon": _square(1.0, 1.0, 0.3)}]},
            {"id": "chair_1", "category": "chair", "position": [1.0, 1.7, 0.45], "yaw": -1.57,
             "size": [0.5, 0.5, 0.9], "seats": [{"height": 0.45, "polygon": _square(1, 1.7, 0.2)}]},
        ],
        "objects": [
            {"id": "laptop_1", "category": "laptop", "position": [1.0, 1.1, 0.76], "yaw": 1.57,
             "size": [0.33, 0.23, 0.02], "support": "desk_1", "source_type": "Laptop"},
            {"id": "mug_1", "category": "dishware", "position": [1.4, 1.0, 0.8], "yaw": 0.0,
             "size": [0.08, 0.08, 0.1], "support": "desk_1", "shape": "cylinder"},
        ],
    }


def test_good_scene_loads_and_round_trips():
    scene = Scene.from_dict(good_scene_dict())
    assert isinstance(scene.objects[0], SceneObject)
    assert scene.get("desk_1").support_surfaces[0] == Surface(0.75, tuple(
        map(tuple, _square(1.0, 1.0, 0.3))))
    assert Scene.from_json(scene.to_json()) == scene
    assert scene.categories == ["dishware", "laptop"]
    assert scene.get("laptop_1").bottom == pytest.approx(0.75)


def test_seat_facing_round_trips_and_defaults_to_none():
    data = good_scene_dict()
    assert Scene.from_dict(copy.deepcopy(data)).furniture[1].seats[0].facing is None
    data["furniture"][1]["seats"][0]["facing"] = 1.25
    scene = Scene.from_dict(data)
    assert scene.furniture[1].seats[0].facing == 1.25
    assert Scene.from_json(scene.to_json()) == scene
    with pytest.raises(ValueError, match="facing"):
        Surface(0.45, ((0, 0), (1, 0), (1, 1)), facing="front")


def test_file_round_trip_is_atomic_and_exact(tmp_path):
    scene = Scene.from_dict(good_scene_dict())
    path = scene.save(tmp_path / "sub" / "room.json")
    assert Scene.from_json(path) == scene
    assert Scene.from_json(str(path)) == scene
    assert sorted(p.name for p in path.parent.iterdir()) == ["room.json"]  # no temp left


def test_written_files_get_the_mode_a_plain_open_would(tmp_path):
    umask = os.umask(0o022)
    try:
        path = Scene.from_dict(good_scene_dict()).save(tmp_path / "room.json")
    finally:
        os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # not mkstemp's private 0600


def test_without_objects_drops_category_and_dangling_supports():
    data = good_scene_dict()
    data["objects"].append({"id": "book_1", "category": "book", "position": [1.0, 1.1, 0.78],
                            "yaw": 0.0, "size": [0.2, 0.15, 0.03], "support": "laptop_1"})
    scene = Scene.from_dict(data)
    emptied = scene.without_objects({"laptop"})
    assert [o.id for o in emptied.objects] == ["mug_1", "book_1"]
    assert emptied.get("book_1").support is None
    assert emptied.validate() is emptied
    assert scene.without_objects().objects == ()


def test_mesh_files_are_read_upright_or_refused_with_the_object_named(tmp_path):
    import dataclasses

    import trimesh

    from ilcrf_pyro.pointcloud import write_mesh

    lamp = trimesh.creation.box(extents=(0.2, 0.2, 1.0))
    lamp.apply_translation((0.0, 0.0, 0.5))  # a 1 m tall box standing on z = 0
    path = write_mesh(tmp_path / "lamp.glb", lamp)  # stored y-up, as glTF specifies
    obj = SceneObject("lamp_1", "floor_light", (1.0, 2.0, 0.5), 0.0, (0.2, 0.2, 1.0),
                      mesh=str(path))
    np.testing.assert_allclose(obj.to_trimesh().bounds, [[0.9, 1.9, 0.5], [1.1, 2.1, 1.5]],
                               atol=1e-9)  # read back z-up, then placed
    (tmp_path / "lamp.stl").write_bytes(b"solid x\nendsolid x\n")
    for mesh, fragment in ((tmp_path / "lamp.stl", r"unknown mesh suffix '\.stl'"),
                           (tmp_path / "gone.obj", "mesh file not found")):
        with pytest.raises(SceneError, match=rf"object 'lamp_1': field 'mesh' .*{fragment}"):
            dataclasses.replace(obj, mesh=str(mesh)).to_trimesh()


def test_to_trimesh_places_boxes_and_cylinders():
    scene = Scene.from_dict(good_scene_dict())
    desk = scene.get("desk_1").to_trimesh()
    np.testing.assert_allclose(desk.bounds, [[0.4, 0.7, 0.0], [1.6, 1.3, 0.75]], atol=1e-9)
    mug = scene.get("mug_1").to_trimesh()
    np.testing.assert_allclose(mug.bounds[:, 2], [0.75, 0.85], atol=1e-9)
    assert mug.volume == pytest.approx(math.pi * 0.04**2 * 0.1, rel=0.02)


# -- property test: any valid scene survives the JSON round trip exactly ------------------
finite = st.floats(min_value=-MAX_MAGNITUDE, max_value=MAX_MAGNITUDE, allow_nan=False,
                   allow_infinity=False)  # the grammar's range
positive = st.floats(min_value=1e-6, max_value=1e3, allow_nan=False, allow_infinity=False)
names = st.text(min_size=1, max_size=12).filter(lambda s: s.strip() != "")
vec2 = st.tuples(finite, finite)
surface = st.builds(Surface, height=finite,
                    polygon=st.lists(vec2, min_size=3, max_size=6).map(tuple))


@st.composite
def scenes(draw):
    n = draw(st.integers(0, 6))
    ids = draw(st.lists(names, min_size=n, max_size=n, unique=True))
    objects = []
    for k, object_id in enumerate(ids):
        support = draw(st.one_of(st.none(), st.sampled_from(ids[:k]))) if k else None
        objects.append(SceneObject(
            id=object_id, category=draw(names), position=draw(st.tuples(finite, finite, finite)),
            yaw=draw(finite), size=draw(st.tuples(positive, positive, positive)), support=support,
            support_surfaces=tuple(draw(st.lists(surface, max_size=2))),
            seats=tuple(draw(st.lists(surface, max_size=1))),
            shape=draw(st.sampled_from(["box", "cylinder"])),
            mesh=draw(st.one_of(st.none(), names)), source_type=draw(st.one_of(st.none(), names))))
    split = draw(st.integers(0, n))
    return Scene(id=draw(names), room_type=draw(names), extent=draw(
        st.lists(vec2, min_size=3, max_size=8).map(tuple)),
        furniture=tuple(objects[:split]), objects=tuple(objects[split:]))


@settings(max_examples=150, deadline=None)
@given(scenes())
def test_json_round_trip_is_exact(scene):
    text = scene.to_json()
    back = Scene.from_json(text, validate=False)
    assert back == scene
    assert back.to_json() == text


# -- every kind of bad input gets a ValueError naming scene, object and field -------------
def _set(path, value):
    def mutate(d):
        target = d
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return mutate


def _delete(path):
    def mutate(d):
        target = d
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]
    return mutate


def _append_object(obj):
    return lambda d: d["objects"].append(obj)


BAD = {
    "nan position": (_set(["objects", 0, "position", 1], float("nan")),
                     ["office_01", "laptop_1", "position"]),
    "infinite yaw": (_set(["objects", 1, "yaw"], float("inf")), ["office_01", "mug_1", "yaw"]),
    "infinite size": (_set(["furniture", 0, "size", 2], float("inf")),
                      ["office_01", "desk_1", "size"]),
    "zero size": (_set(["objects", 0, "size", 2], 0.0), ["office_01", "laptop_1", "size"]),
    "negative size": (_set(["furniture", 1, "size", 0], -0.5), ["office_01", "chair_1", "size"]),
    "duplicate id": (_set(["objects", 1, "id"], "laptop_1"),
                     ["office_01", "duplicate", "laptop_1"]),
    "duplicate furniture/object id": (_set(["objects", 0, "id"], "desk_1"),
                                      ["office_01", "duplicate", "desk_1"]),
    "unknown support": (_set(["objects", 0, "support"], "shelf_9"),
                        ["office_01", "laptop_1", "support", "shelf_9"]),
    "self support": (_set(["objects", 0, "support"], "laptop_1"),
                     ["office_01", "laptop_1", "support"]),
    "outside extent": (_set(["objects", 1, "position"], [9.0, 2.0, 0.8]),
                       ["office_01", "mug_1", "position", "outside"]),
    "empty category": (_set(["objects", 0, "category"], ""), ["office_01", "laptop_1", "category"]),
    "blank category": (_set(["objects", 0, "category"], "  "),
                       ["office_01", "laptop_1", "category"]),
    "empty object id": (_set(["objects", 0, "id"], ""), ["office_01", "laptop", "id"]),
    "missing position": (_delete(["objects", 0, "position"]),
                         ["office_01", "laptop_1", "position", "missing"]),
    "missing room_type": (_delete(["room_type"]), ["office_01", "room_type", "missing"]),
    "missing surface height": (_delete(["furniture", 0, "support_surfaces", 0, "height"]),
                               ["office_01", "desk_1", "height", "missing"]),
    "string yaw": (_set(["objects", 0, "yaw"], "90deg"), ["office_01", "laptop_1", "yaw"]),
    "boolean coordinate": (_set(["objects", 0, "position", 0], True),
                           ["office_01", "laptop_1", "position"]),
    "position of 2 numbers": (_set(["objects", 0, "position"], [1.0, 1.0]),
                              ["office_01", "laptop_1", "position"]),
    "numeric category": (_set(["objects", 0, "category"], 7),
                         ["office_01", "laptop_1", "category"]),
    "objects not a list": (_set(["objects"], {"a": 1}), ["office_01", "objects"]),
    "object not a dict": (_set(["objects", 0], "laptop"), ["office_01", "objects[0]"]),
    "unknown field": (_set(["objects", 0, "positon"], [1, 1, 1]),
                      ["office_01", "laptop_1", "positon"]),
    "unknown shape": (_set(["objects", 1, "shape"], "sphere"), ["office_01", "mug_1", "shape"]),
    "degenerate extent": (_set(["extent"], [[0, 0], [1, 1]]), ["office_01", "extent"]),
    "zero-area extent": (_set(["extent"], [[0, 0], [1, 1], [2, 2]]), ["office_01", "extent"]),
    "degenerate seat": (_set(["furniture", 1, "seats", 0, "polygon"], [[0, 0], [1, 0]]),
                        ["office_01", "chair_1", "seats[0]"]),
    "nan surface height": (_set(["furniture", 0, "support_surfaces", 0, "height"], float("nan")),
                           ["office_01", "desk_1", "support_surfaces[0]"]),
    "string seat facing": (_set(["furniture", 1, "seats", 0, "facing"], "north"),
                           ["office_01", "chair_1", "seats[0]", "facing"]),
    "nan seat facing": (_set(["furniture", 1, "seats", 0, "facing"], float("nan")),
                        ["office_01", "chair_1", "seats[0]", "facing"]),
    "empty scene id": (_set(["id"], ""), ["scene", "id"]),
    "no known fields": (lambda d: d.clear() or d.update({"__list__": True}),
                        ["scene", "missing field"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_names_scene_object_and_field(case):
    mutate, expected = BAD[case]
    data = copy.deepcopy(good_scene_dict())
    mutate(data)
    text = json.dumps(data)  # NaN/inf become the non-standard tokens Python's json reads back
    with pytest.raises(ValueError) as info:
        Scene.from_json(text)
    for fragment in expected:
        assert fragment in str(info.value), (case, str(info.value))


@pytest.mark.parametrize("text, fragment", [
    ('{"id": "x", "room_type": ', "malformed JSON"),
    ("[1, 2, 3]", "expected a JSON object"),
    ('{"id": "x", "room_type": "office", "extent": [[0,0],[1,0],[1,1]],}', "line 1"),
])
def test_malformed_json_is_a_value_error(text, fragment):
    with pytest.raises(ValueError, match=fragment):
        Scene.from_json(text) if text.startswith("{") else Scene.from_dict(json.loads(text))


def _with(path: tuple, value) -> str:
    data = good_scene_dict()
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return json.dumps(data)


@pytest.mark.parametrize("text, fragment", [
    (_with(("furniture", 0, "position", 0), 1e308), r"'position' must be a finite number "
                                                    r"within \+-10000"),
    (_with(("objects", 0, "yaw"), 1e300), r"'yaw' must be a finite number"),
    (_with(("objects", 0, "size", 1), float("nan")), r"'size' must be a finite number"),
    (_with(("extent", 1, 0), float("inf")), r"'extent' must be a finite number"),
    (_with(("furniture", 0, "support_surfaces", 0, "height"), -2e4),
     r"'height' must be a finite number"),
    (_with(("objects", 0, "position", 2), int("9" * 400)), r"got 9999.*\(400 characters\)"),
    ('{"a": ' + "[" * 5000 + "]" * 5000 + "}", "nested too deeply"),
    ("not json at all\n" * 100, "neither JSON text"),
    ("x" * 5000, "neither JSON text"),
])
def test_scene_json_grammar_limits_are_one_error(text, fragment):
    """Numbers beyond the documented range, overflowing integers, deep nesting and text
    that is neither JSON nor a file: one SceneError (a ValueError) each, no traceback from
    deep inside (OverflowError, RecursionError, OSError 'File name too long')."""
    with pytest.raises(SceneError, match=fragment):
        Scene.from_json(text)


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                               max_size=4), max_leaves=20)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([("id",), ("room_type",), ("extent",), ("extent", 0), ("furniture",),
                        ("furniture", 0), ("furniture", 0, "position"),
                        ("furniture", 0, "size", 2), ("furniture", 0, "support_surfaces"),
                        ("furniture", 0, "seats"), ("objects", 0), ("objects", 0, "yaw"),
                        ("objects", 0, "support"), ("objects", 0, "shape"),
                        ("objects", 0, "mesh")]), JSON_VALUES)
def test_any_json_value_anywhere_is_a_scene_or_one_scene_error(path, value):
    """Fuzz: a good scene with any JSON value put at one of its fields either loads (and
    validates) or raises SceneError; never another exception."""
    try:
        text = _with(path, value)
    except (TypeError, IndexError, KeyError):  # the path runs through a replaced value
        return
    try:
        scene = Scene.from_json(text)
    except SceneError:
        return
    assert scene.validate() is scene


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope\.json"):
        Scene.from_json(tmp_path / "nope.json")


def test_python_construction_coerces_and_rejects():
    obj = SceneObject("a", "book", np.array([1, 2, 3]), 0, [1, 1, 1])
    assert obj.position == (1.0, 2.0, 3.0) and isinstance(obj.yaw, float)
    with pytest.raises(SceneError, match="object 'b': field 'size'"):
        SceneObject("b", "book", (0, 0, 0), 0.0, (1.0, 1.0))
    with pytest.raises(SceneError, match="field 'position'"):
        SceneObject("c", "book", (0, None, 0), 0.0, (1.0, 1.0, 1.0))


def test_extent_tolerance_is_a_parameter():
    data = good_scene_dict()
    data["objects"][1]["position"] = [4.3, 2.0, 0.8]  # 0.3 m outside the 4 m room
    scene = Scene.from_dict(data)  # default tolerance 0.5 m
    with pytest.raises(SceneError, match=r"0\.30 m outside"):
        scene.validate(extent_tolerance=0.1)
