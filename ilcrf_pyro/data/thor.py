"""The 195 artist-designed AI2-THOR scenes as :class:`~ilcrf_pyro.scene.Scene` objects.

Source
    ``procthor==0.0.1.dev2`` ships ``procthor/databases/ai2thor-object-metadata.json``
    (42 MB): a dict ``{"kitchens", "living_rooms", "bedrooms", "bathrooms"}`` (30 scenes
    each) plus ``"robothor"`` (75), each scene a list of AI2-THOR object-metadata dicts;
    8,715 objects of 118 types in all. The file is located with
    :func:`importlib.util.find_spec` without importing ``procthor`` (its modules import
    ``ai2thor``, which downloads a game engine). ``path=`` or ``$ILCRF_THOR_METADATA``
    override it. Each file is parsed and converted once per process.
    Scene ids are ``<room_type>_<NN>``, NN the 1-based position in the file's list (not the
    AI2-THOR FloorPlan number); scenes come in :data:`ROOM_TYPES` order.

Coordinates
    AI2-THOR (Unity) is left-handed, y up: x right, y up, z forward. We map
    ``(x, y, z)_thor -> (x, z, y - floor)_ours``: swapping y and z makes the frame
    right-handed with z up, and leaves the floor plane as it was (thor x -> our x, thor z
    -> our y), so a turn that is clockwise seen from above stays clockwise.
    ``rotation.y`` = theta is degrees clockwise about the vertical; an asset's local +x
    becomes our direction ``(cos theta, -sin theta)`` and its local +z (Unity's "forward")
    ``(sin theta, cos theta)``. The data shows that local +z is the *front* (fridges,
    TVs, toilets, light switches and 90 %+ of sofas, desks and dressers have their -z side
    at the nearest wall), except for beds and mirrors (+z points at the wall:
    :data:`FLIPPED_FRONT`). So ``yaw = pi/2 - radians(theta)`` (+ pi for the flipped
    types), wrapped to [-pi, pi): the object's front, as :class:`SceneObject` expects
    (x forward). For every upright oriented box in the file the edge from corner 3 to
    corner 0 points exactly along this yaw (tested). ``size`` = (depth along the front,
    width, height).

Boxes
    ``position`` is the box centre, never the AI2-THOR pivot. Pickupable and moveable
    objects carry an ``objectOrientedBoundingBox``: its 8 corners are projected on the
    (front, left, up) axes, which gives the exact box for upright objects and the tightest
    box of that yaw around tilted ones (a book leaning, a pen lying at an angle). Static
    objects have only the axis-aligned box (AABB); the AABB of a ``(depth, width)``
    rectangle at yaw psi measures ``M @ (depth, width)``, ``M = [[|cos|, |sin|], [|sin|,
    |cos|]]``, so the extents are ``M^-1 @ aabb`` (near 45 degrees M is singular and the
    minimum-norm answer, depth = width, is taken). When no rectangle at that yaw
    reproduces the AABB within :data:`AABB_TOLERANCE` (2 of 3,878 static objects: a
    faucet and a shower head at 45 degrees), the object keeps the AABB itself with yaw 0
    (its front unknown). Extents below :data:`MIN_EXTENT` (2 paper-thin counter tops, 2
    depthless shelves, a flat plate) are raised to it. :func:`thor_summary` counts these
    cases.

Floor and extent
    Each iTHOR scene has one ``Floor`` object: its AABB footprint is the room extent and
    its top face is z = 0 (all z are shifted by it). RoboTHOR scenes have none; their floor
    is y = 0 already (the median furniture bottom is 0.000), and the extent is the bounding
    rectangle of all object footprints grown by :data:`ROBOTHOR_MARGIN`. Floors are not
    scene objects. An object whose centre lies more than ``EXTENT_TOLERANCE`` outside the
    room is dropped (one in the file: a bathtub faucet left at the origin, 1.3 m outside
    ``bathroom_10``); wall items stick out by up to 0.29 m (a kitchen mirror) and stay.
    Boxes are cut at z = 0: some RoboTHOR tables are sunk up to 0.37 m into the floor, with
    their tops (where their objects rest) in the right place.

Furniture and small objects
    :func:`is_furniture` is the one rule: the types in :data:`FURNITURE_TYPES` (things
    one sits on or puts things on or in, kitchen and bathroom fixtures, and the wall
    items of :data:`WALL_TYPES`) are furniture; the types in :data:`THOR_TO_CATEGORY`
    are small objects; any other type is furniture only when it is static (neither
    ``pickupable`` nor ``moveable``), so appliances, bins, boxes and toys stay objects.
    Wall items (paintings, windows, mirrors, switches, curtains, towel holders, ...) are
    furniture with no support surface and no seat: context for the room, never arranged,
    sat on or stood on. Wall-mounted TVs stay ``tv`` objects.

Surfaces and seats
    :data:`SUPPORT_FACES` says which face of a furniture box carries objects: ``"top"``
    (tables, desks, counters, dressers, TV stands, toilet tanks, burners); ``"interior"``,
    the box *bottom*, for types whose AABB spans a compartment above its board or floor
    (shelf boards, cabinets, drawers, sink and bathtub basins: 73-91 % of their contents
    rest within 3 cm of it); ``"seat"`` for sofas, chairs and beds, where cushions and
    laptops rest on the seat, not on the backrest top. :data:`SEAT_RULES` places a seat at
    ``bottom + min(fraction * height, max_height)`` (fitted: sofa, armchair and bed
    contents rest at about 0.50, 0.45 and 0.60 of the box height) with the back strip
    (``back_fraction`` of the depth, behind the front) removed from the footprint; a seat
    with a back and a known front faces it (``Surface.facing``; beds and stools face any
    way). The fridge, with no shelf geometry, gets no surface.

Support
    ``parentReceptacles`` lists what an object touches; ``support`` is the listed parent
    whose resting height (:func:`support_heights`) is closest to the object's bottom, or
    None when nothing is listed or the object stands on the floor (which competes only
    for objects within :data:`FLOOR_CONTACT` of it).
"""

from __future__ import annotations

import copy
import functools
import importlib.util
import json
import math
import os
import re
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ilcrf_pyro.geometry import box_footprint
from ilcrf_pyro.scene import EXTENT_TOLERANCE, Scene, SceneObject, Surface, wrap_angle

#: Environment variable naming a metadata file to read instead of procthor's.
ENV_VAR = "ILCRF_THOR_METADATA"

#: Room type (singular, as in ``Scene.room_type``) -> its key in the JSON file, in the
#: order the scenes are returned.
#: The "main" rooms of the experiments: living rooms, bedrooms and kitchens (not the
#: bathrooms, nor the RoboTHOR apartments).
THOR_MAIN = ("living_room", "bedroom", "kitchen")
ROOM_TYPES: dict[str, str] = {
    "kitchen": "kitchens",
    "living_room": "living_rooms",
    "bedroom": "bedrooms",
    "bathroom": "bathrooms",
    "robothor": "robothor",
}

#: Smallest box extent (m); thinner boxes are grown to it so that sizes stay positive.
MIN_EXTENT = 1e-3
#: Boxes reaching further below the floor than this (m) are counted by :func:`thor_summary`
#: (all boxes are cut at z = 0; millimetres of overlap are the norm).
FLOOR_CUT_REPORTED = 0.01
#: Objects with a bottom this close (m) to the floor may rest on it.
FLOOR_CONTACT = 0.03
#: Margin (m) around the object footprints that make up a RoboTHOR room's extent.
ROBOTHOR_MARGIN = 0.1
#: Largest AABB mismatch (m) for which a static object's yaw is kept.
AABB_TOLERANCE = 0.02
#: Bottom corners of an upright oriented box are level to within this (m).
_LEVEL_TOLERANCE = 1e-3
#: Below this ratio |c - s| / (c + s) (beyond ~31 degrees off the axes) the AABB inversion
#: would amplify mesh rounding, and depth = width is the steadier answer.
_AABB_MIN_RATIO = 0.25

#: Small-object types -> the paper's arrangement categories (Section 6.2: book, clean
#: tool, laptop, monitor, keyboard, mouse, pen, decoration, dishware, pan, cushion, TV,
#: desk light, floor light, utensil, food, shoe, remote control, phone). Types not listed
#: keep their own name in lower_snake_case (``AlarmClock`` -> ``alarm_clock``).
THOR_TO_CATEGORY: dict[str, str] = {
    "Laptop": "laptop",
    "Book": "book",
    "Television": "tv",
    "Desktop": "monitor",
    "RemoteControl": "remote",
    "CellPhone": "phone",
    "Pillow": "cushion",
    "DeskLamp": "desk_light",
    "FloorLamp": "floor_light",
    "Mug": "dishware",
    "Cup": "dishware",
    "Bowl": "dishware",
    "Plate": "dishware",
    "Pan": "pan",
    "Pot": "pan",
    "Fork": "utensil",
    "Knife": "utensil",
    "ButterKnife": "utensil",
    "Spoon": "utensil",
    "Spatula": "utensil",
    "Ladle": "utensil",
    "Apple": "food",
    "Bread": "food",
    "Potato": "food",
    "Tomato": "food",
    "Egg": "food",
    "Lettuce": "food",
    "Pen": "pen",
    "Pencil": "pen",
    "Boots": "shoe",
    "DishSponge": "clean_tool",
    "ScrubBrush": "clean_tool",
    "SprayBottle": "clean_tool",
    "Plunger": "clean_tool",
    "Cloth": "clean_tool",
    "VacuumCleaner": "clean_tool",
    "Vase": "decoration",
    "Statue": "decoration",
    "Candle": "decoration",
    "HousePlant": "decoration",
    "RoomDecor": "decoration",
    "TableTopDecor": "decoration",
}

#: Wall-mounted items: furniture without support surfaces or seats.
WALL_TYPES: frozenset[str] = frozenset({
    "Painting", "Window", "LightSwitch", "Mirror", "Curtains", "Blinds", "Poster",
    "ShowerCurtain", "ShowerDoor", "ShowerGlass", "ShowerHead", "TowelHolder",
    "HandTowelHolder", "ToiletPaperHanger",
})

#: Furniture types -> category. Seats, tables, storage, kitchen and bathroom fixtures
#: (faucets and stove knobs are parts of sinks and stoves) and the wall items.
FURNITURE_TYPES: dict[str, str] = {
    "Bed": "bed",
    "Sofa": "sofa",
    "ArmChair": "armchair",
    "Chair": "chair",
    "Stool": "stool",
    "Ottoman": "ottoman",
    "Desk": "desk",
    "DiningTable": "dining_table",
    "CoffeeTable": "coffee_table",
    "SideTable": "side_table",
    "TVStand": "tv_stand",
    "Dresser": "dresser",
    "Shelf": "shelf",
    "ShelvingUnit": "shelving_unit",
    "CounterTop": "counter_top",
    "Cabinet": "cabinet",
    "Drawer": "drawer",
    "Fridge": "fridge",
    "Sink": "sink",
    "SinkBasin": "sink_basin",
    "Faucet": "faucet",
    "Toilet": "toilet",
    "Bathtub": "bathtub",
    "BathtubBasin": "bathtub_basin",
    "StoveBurner": "stove_burner",
    "StoveKnob": "stove_knob",
    "Painting": "painting",
    "Window": "window",
    "LightSwitch": "light_switch",
    "Mirror": "mirror",
    "Curtains": "curtains",
    "Blinds": "blinds",
    "Poster": "poster",
    "ShowerCurtain": "shower_curtain",
    "ShowerDoor": "shower_door",
    "ShowerGlass": "shower_glass",
    "ShowerHead": "shower_head",
    "TowelHolder": "towel_holder",
    "HandTowelHolder": "hand_towel_holder",
    "ToiletPaperHanger": "toilet_paper_hanger",
}

#: Which face of a furniture box carries objects (see the module docstring).
SUPPORT_FACES: dict[str, str] = {
    "DiningTable": "top",
    "CoffeeTable": "top",
    "SideTable": "top",
    "Desk": "top",
    "CounterTop": "top",
    "Dresser": "top",
    "TVStand": "top",
    "ShelvingUnit": "top",
    "Sink": "top",
    "Bathtub": "top",
    "Toilet": "top",
    "StoveBurner": "top",
    "Shelf": "interior",
    "Cabinet": "interior",
    "Drawer": "interior",
    "SinkBasin": "interior",
    "BathtubBasin": "interior",
    "Sofa": "seat",
    "ArmChair": "seat",
    "Chair": "seat",
    "Bed": "seat",
    "Stool": "seat",
    "Ottoman": "seat",
}


@dataclass(frozen=True)
class SeatRule:
    """Where a seat lies in its furniture box.

    Seat height = box bottom + ``min(height_fraction * box height, max_height)``; the seat
    polygon is the footprint without the strip of ``back_fraction`` of the depth at the
    back (backrest, tank, headboard).
    """

    height_fraction: float
    back_fraction: float
    max_height: float = math.inf


#: Seat placement per type. Fitted to the objects resting on them: sofa, armchair and
#: bed contents rest at about 0.50, 0.45 and 0.60 of the box height (a bed's box includes
#: its headboard; canopies are cut off at 0.8 m); chairs agree with 0.5 (a 0.47 m seat on
#: the median 0.94 m chair). Toilets use common proportions (~0.42 m of a 1.04 m box);
#: stools and ottomans are sat on top. Back strips: a sofa's or armchair's backrest takes
#: about a quarter of its depth, a chair's less, a toilet's tank about 0.3.
SEAT_RULES: dict[str, SeatRule] = {
    "Sofa": SeatRule(height_fraction=0.5, back_fraction=0.25),
    "ArmChair": SeatRule(height_fraction=0.45, back_fraction=0.25),
    "Chair": SeatRule(height_fraction=0.5, back_fraction=0.15),
    "Bed": SeatRule(height_fraction=0.6, back_fraction=0.05, max_height=0.8),
    "Toilet": SeatRule(height_fraction=0.4, back_fraction=0.3),
    "Stool": SeatRule(height_fraction=1.0, back_fraction=0.0),
    "Ottoman": SeatRule(height_fraction=1.0, back_fraction=0.0),
}

#: Seat types with a back whose sitters need not face the front: a bed's seat is its
#: whole mattress less the headboard strip.
FACELESS_SEATS: frozenset[str] = frozenset({"Bed"})

#: Types whose assets face Unity's local -z (their +z side is at the wall).
FLIPPED_FRONT: frozenset[str] = frozenset({"Bed", "Mirror"})


# -- public API ------------------------------------------------------------------------
def load_thor(room_types: Iterable[str] | str | None = None,
              path: str | os.PathLike | None = None) -> list[Scene]:
    """The AI2-THOR scenes of ``room_types`` (all if None), each validated.

    Args:
        room_types: names among :data:`ROOM_TYPES` (the file's plural keys work too); a
            single string is one name.
        path: metadata JSON to read; default ``$ILCRF_THOR_METADATA``, else the file in
            the installed ``procthor`` package.

    Returns:
        A new list of scenes in :data:`ROOM_TYPES` order, then file order.

    Raises:
        ValueError: an unknown room type, or a malformed file (the message names it).
        FileNotFoundError: no metadata file.
    """
    wanted = _room_type_names(room_types)
    scenes, _ = _load(metadata_path(path))
    return [s for s in scenes if s.room_type in wanted]


def thor_summary(path: str | os.PathLike | None = None) -> dict[str, Any]:
    """Counts of the conversion of one metadata file (see :func:`load_thor` for ``path``).

    Keys: ``raw_objects`` and ``raw_types`` (in the file), ``floors``, ``furniture``,
    ``objects`` and ``dropped`` (centres more than ``EXTENT_TOLERANCE`` outside the room;
    the four add up to ``raw_objects``), ``scenes`` and ``scenes_per_room_type``,
    ``furniture_types``, ``object_types`` and ``dropped_types`` (source type -> count),
    ``clamped_extents`` (boxes with an extent raised to :data:`MIN_EXTENT`),
    ``aabb_yaw_dropped`` (static objects given yaw 0), ``tilted`` (oriented boxes that are
    not upright), ``cut_at_floor`` (boxes that reached more than
    :data:`FLOOR_CUT_REPORTED` below the floor), ``supported`` (objects with a support).
    """
    _, stats = _load(metadata_path(path))
    return copy.deepcopy(stats)  # the cached counts stay intact


def metadata_path(path: str | os.PathLike | None = None) -> Path:
    """The metadata file to read: ``path``, else ``$ILCRF_THOR_METADATA``, else procthor's."""
    if path is not None:
        return Path(path)
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR])
    spec = importlib.util.find_spec("procthor")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError(f"AI2-THOR metadata: package 'procthor' is not installed "
                                f"(pip install procthor==0.0.1.dev2) and ${ENV_VAR} is unset")
    return Path(next(iter(spec.submodule_search_locations)),
                "databases", "ai2thor-object-metadata.json")


def is_furniture(meta: dict[str, Any]) -> bool:
    """The furniture/object rule for one AI2-THOR object-metadata dict (not a Floor)."""
    kind = meta["objectType"]
    if kind in FURNITURE_TYPES:
        return True
    if kind in THOR_TO_CATEGORY:
        return False
    return not (meta["pickupable"] or meta["moveable"])


def category_of(thor_type: str) -> str:
    """The project's category for an AI2-THOR type (mapped, else lower_snake_case)."""
    if thor_type in THOR_TO_CATEGORY:
        return THOR_TO_CATEGORY[thor_type]
    if thor_type in FURNITURE_TYPES:
        return FURNITURE_TYPES[thor_type]
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", "_", thor_type).lower()


def thor_yaw(rotation_y: float, flipped: bool = False) -> float:
    """Our yaw (rad) of the front of an object with AI2-THOR ``rotation.y`` (degrees).

    The front is Unity's local +z, or local -z when ``flipped``.
    """
    return wrap_angle(math.pi / 2 - math.radians(rotation_y) + (math.pi if flipped else 0.0))


def thor_to_ours(points: np.ndarray) -> np.ndarray:
    """AI2-THOR ``(x, y, z)`` points, shape ``(..., 3)``, as our ``(x, y, z) = (x, z, y)``."""
    return np.asarray(points, dtype=float)[..., [0, 2, 1]]


def support_heights(obj: SceneObject) -> list[float]:
    """Heights (z) at which things rest on ``obj``: its support surfaces, else its top."""
    return [s.height for s in obj.support_surfaces] or [obj.top]


# -- loading ---------------------------------------------------------------------------
def _room_type_names(room_types: Iterable[str] | str | None) -> set[str]:
    if room_types is None:
        return set(ROOM_TYPES)
    if isinstance(room_types, str):
        room_types = [room_types]
    plural = {key: name for name, key in ROOM_TYPES.items()}
    names = set()
    for name in room_types:
        if name not in ROOM_TYPES and name not in plural:
            raise ValueError(f"unknown AI2-THOR room type {name!r}; valid: "
                             f"{sorted(ROOM_TYPES)} (or the plurals {sorted(plural)})")
        names.add(plural.get(name, name))
    return names


def _load(path: Path) -> tuple[tuple[Scene, ...], dict[str, Any]]:
    return _load_resolved(str(path.expanduser().resolve()))


@functools.cache
def _load_resolved(path: str) -> tuple[tuple[Scene, ...], dict[str, Any]]:
    """All scenes of one file and the conversion counts; parsed once per process."""
    data = _read_json(Path(path))
    stats: Counter = Counter()
    types: dict[str, Counter] = {group: Counter()
                                 for group in ("floors", "furniture", "objects", "dropped")}
    scenes: list[Scene] = []
    per_room: dict[str, int] = {}
    for room_type, key in ROOM_TYPES.items():
        rooms = data.get(key, [])
        if not isinstance(rooms, list):
            raise ValueError(f"{path}: {key!r} must be a list of scenes, got "
                             f"{type(rooms).__name__}")
        for index, metas in enumerate(rooms, start=1):
            scene_id = f"{room_type}_{index:02d}"
            try:
                scene = _convert_scene(scene_id, room_type, metas, stats, types)
            except (KeyError, TypeError, IndexError, AttributeError) as err:
                raise ValueError(f"{path}: scene {scene_id}: malformed object metadata "
                                 f"({type(err).__name__}: {err})") from None
            scenes.append(scene.validate())
        per_room[room_type] = len(rooms)
    summary = {
        "raw_objects": sum(sum(c.values()) for c in types.values()),
        "raw_types": len(set().union(*types.values())),
        "floors": sum(types["floors"].values()),
        "furniture": sum(types["furniture"].values()),
        "objects": sum(types["objects"].values()),
        "dropped": sum(types["dropped"].values()),
        "scenes": len(scenes),
        "scenes_per_room_type": per_room,
        "furniture_types": dict(sorted(types["furniture"].items())),
        "object_types": dict(sorted(types["objects"].items())),
        "dropped_types": dict(sorted(types["dropped"].items())),
        **{name: stats[name] for name in ("clamped_extents", "aabb_yaw_dropped", "tilted",
                                          "cut_at_floor", "supported")},
    }
    return tuple(scenes), summary


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise FileNotFoundError(f"AI2-THOR metadata file not found: {path} (set ${ENV_VAR} "
                                "or install procthor==0.0.1.dev2)")
    try:
        with path.open("rb") as handle:
            data = json.load(handle)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: malformed JSON at line {err.lineno} column {err.colno}: "
                         f"{err.msg}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object of room lists, got "
                         f"{type(data).__name__}")
    unknown = sorted(set(data) - set(ROOM_TYPES.values()))
    if unknown or not data:
        raise ValueError(f"{path}: expected the keys {sorted(ROOM_TYPES.values())}, got "
                         f"{sorted(data)}")
    return data


# -- one scene -------------------------------------------------------------------------
def _convert_scene(scene_id: str, room_type: str, metas: list[dict[str, Any]],
                   stats: Counter, types: dict[str, Counter]) -> Scene:
    floors = [m for m in metas if m["objectType"] == "Floor"]
    things = [m for m in metas if m["objectType"] != "Floor"]
    floor_z = max((_aabb_top(m) for m in floors), default=0.0)
    roles = [is_furniture(m) for m in things]
    converted = [_scene_object(m, role, floor_z, stats)
                 for m, role in zip(things, roles, strict=True)]
    extent = _room_extent(floors, converted)
    far = _distance_outside(extent, np.array([o.position[:2] for o in converted])) \
        > EXTENT_TOLERANCE
    kept = [(m, role, obj) for m, role, obj, drop in
            zip(things, roles, converted, far, strict=True) if not drop]
    types["dropped"].update(obj.source_type for obj, drop in
                            zip(converted, far, strict=True) if drop)
    by_id = {obj.id: obj for _, _, obj in kept}
    floor_ids = {m["objectId"] for m in floors}
    furniture, objects = [], []
    for meta, role, obj in kept:
        support = _choose_support(obj, meta, by_id, floor_ids)
        # replace() re-coerces every field; only the supported third of the objects need it.
        placed = obj if support is None else replace(obj, support=support)
        (furniture if role else objects).append(placed)
    types["floors"].update(m["objectType"] for m in floors)
    types["furniture"].update(obj.source_type for obj in furniture)
    types["objects"].update(obj.source_type for obj in objects)
    stats["supported"] += sum(obj.support is not None for obj in objects)
    return Scene(id=scene_id, room_type=room_type, extent=extent,
                 furniture=tuple(furniture), objects=tuple(objects))


def _room_extent(floors: list[dict[str, Any]],
                 converted: list[SceneObject]) -> tuple[tuple[float, float], ...]:
    """The floor objects' AABB footprint, else (RoboTHOR) the objects' bounds plus a margin."""
    if floors:
        return _rectangle(np.concatenate([_aabb_corners_xy(m) for m in floors]), margin=0.0)
    return _rectangle(np.concatenate([obj.footprint() for obj in converted]),
                      margin=ROBOTHOR_MARGIN)


def _scene_object(meta: dict[str, Any], furniture: bool, floor_z: float,
                  stats: Counter) -> SceneObject:
    kind = meta["objectType"]
    yaw = thor_yaw(meta["rotation"]["y"], flipped=kind in FLIPPED_FRONT)
    oriented = meta.get("objectOrientedBoundingBox")
    if oriented:
        corners = thor_to_ours(oriented["cornerPoints"])
        stats["tilted"] += bool(np.ptp(corners[:4, 2]) > _LEVEL_TOLERANCE)
        centre, size = _box_from_corners(corners, yaw)
        front_known = True
    else:
        centre, size, front_known = _box_from_aabb(meta["axisAlignedBoundingBox"], yaw)
        if not front_known:
            yaw = 0.0
            stats["aabb_yaw_dropped"] += 1
    centre[2] -= floor_z
    centre, size = _settle(centre, size, stats)
    supports, seats = ((), ())
    if furniture:
        supports, seats = _surfaces(kind, centre, size, yaw, front_known)
    return SceneObject(id=meta["objectId"], category=category_of(kind), position=centre,
                       yaw=yaw, size=size, support_surfaces=supports, seats=seats,
                       source_type=kind)


def _settle(centre: np.ndarray, size: np.ndarray, stats: Counter) -> tuple[np.ndarray, np.ndarray]:
    """Cut a box (centre (3,), size (3,)) at the floor z = 0 and raise thin extents.

    The part below the floor is invisible; extents under :data:`MIN_EXTENT` grow to it
    (vertically: upwards from the bottom). Both are counted in ``stats``.
    """
    bottom, top = centre[2] - 0.5 * size[2], centre[2] + 0.5 * size[2]
    stats["cut_at_floor"] += bool(bottom < -FLOOR_CUT_REPORTED)
    bottom = max(bottom, 0.0)
    size = np.array([size[0], size[1], top - bottom])
    stats["clamped_extents"] += bool((size < MIN_EXTENT).any())
    size = np.maximum(size, MIN_EXTENT)
    return np.array([centre[0], centre[1], bottom + 0.5 * size[2]]), size


def _box_from_corners(corners: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre (3,) and size (3,) of the yaw-aligned box around ``corners`` (8, 3)."""
    axes = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])
    local = np.column_stack([corners[:, :2] @ axes.T, corners[:, 2]])
    low, high = local.min(axis=0), local.max(axis=0)
    middle = 0.5 * (low + high)
    return np.array([*(middle[:2] @ axes), middle[2]]), high - low


def _box_from_aabb(aabb: dict[str, Any], yaw: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """Centre (3,), size (3,) and whether ``yaw`` fits an axis-aligned box.

    A ``(depth, width)`` rectangle at ``yaw`` has the AABB ``(W, H) = M @ (depth, width)``
    with ``M = [[c, s], [s, c]]``, ``c = |cos yaw|``, ``s = |sin yaw|``. In the
    eigenbasis of M: ``W + H = (c + s) (depth + width)`` always fixes the sum, and
    ``W - H = (c - s) (depth - width)`` fixes the difference unless ``|c - s|`` is small
    (near 45 degrees), where the difference is taken as 0 (the minimum-norm answer).
    Zero extents fit (flat boxes, raised to :data:`MIN_EXTENT` later).
    """
    centre = thor_to_ours([aabb["center"][a] for a in "xyz"])
    extent = thor_to_ours([aabb["size"][a] for a in "xyz"])
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    total = (extent[0] + extent[1]) / (c + s)
    resolved = abs(c - s) >= _AABB_MIN_RATIO * (c + s)
    difference = (extent[0] - extent[1]) / (c - s) if resolved else 0.0
    depth, width = 0.5 * (total + difference), 0.5 * (total - difference)
    mismatch = max(abs(c * depth + s * width - extent[0]), abs(s * depth + c * width - extent[1]))
    if min(depth, width) > -AABB_TOLERANCE and mismatch <= AABB_TOLERANCE:
        return centre, np.array([depth, width, extent[2]]), True
    return centre, extent, False


def _surfaces(kind: str, centre: np.ndarray, size: np.ndarray, yaw: float,
              front_known: bool) -> tuple[tuple[Surface, ...], tuple[Surface, ...]]:
    """(support surfaces, seats) of a furniture box of AI2-THOR type ``kind``."""
    seat = _seat(kind, centre, size, yaw, front_known) if kind in SEAT_RULES else None
    face = SUPPORT_FACES.get(kind)
    footprint = _polygon(box_footprint(centre[:2], size[:2], yaw))
    bottom, top = centre[2] - 0.5 * size[2], centre[2] + 0.5 * size[2]
    support = {"top": Surface(top, footprint), "interior": Surface(bottom, footprint),
               "seat": seat, None: None}[face]
    return ((support,) if support else ()), ((seat,) if seat else ())


def _seat(kind: str, centre: np.ndarray, size: np.ndarray, yaw: float,
          front_known: bool) -> Surface:
    """The seat face of type ``kind``: at its :data:`SEAT_RULES` height, the footprint
    less the back strip; it faces the front where the seat has a back and the box's front
    is known (a bed's sitters face any way: :data:`FACELESS_SEATS`)."""
    rule = SEAT_RULES[kind]
    height = centre[2] - 0.5 * size[2] + min(rule.height_fraction * size[2], rule.max_height)
    back = rule.back_fraction * size[0] if front_known else 0.0
    front = np.array([math.cos(yaw), math.sin(yaw)])
    seat_centre = centre[:2] + 0.5 * back * front
    facing = yaw if back > 0.0 and kind not in FACELESS_SEATS else None
    return Surface(height, _polygon(box_footprint(seat_centre, (size[0] - back, size[1]), yaw)),
                   facing=facing)


def _choose_support(obj: SceneObject, meta: dict[str, Any], by_id: dict[str, SceneObject],
                    floor_ids: set[str]) -> str | None:
    """The listed parent whose resting height is closest to the object's bottom, or None.

    Closest above or below: objects sink a little into cushions and mattresses. The
    floor competes only for objects that touch it (bottom within :data:`FLOOR_CONTACT`):
    AI2-THOR lists it under eggs in fridges and vases on low shelves too.
    """
    parents = meta.get("parentReceptacles") or ()
    gaps = [(abs(h - obj.bottom), pid) for pid in parents if pid in by_id
            for h in support_heights(by_id[pid])]
    if obj.bottom <= FLOOR_CONTACT and floor_ids.intersection(parents):
        gaps.append((obj.bottom, None))
    return min(gaps, key=lambda gap: gap[0])[1] if gaps else None


# -- small geometry helpers ------------------------------------------------------------
def _aabb_top(meta: dict[str, Any]) -> float:
    box = meta["axisAlignedBoundingBox"]
    return float(box["center"]["y"] + 0.5 * box["size"]["y"])


def _aabb_corners_xy(meta: dict[str, Any]) -> np.ndarray:
    """The AABB's corners in our floor plane, shape ``(8, 2)``."""
    return thor_to_ours(meta["axisAlignedBoundingBox"]["cornerPoints"])[:, :2]


def _rectangle(points: np.ndarray, margin: float) -> tuple[tuple[float, float], ...]:
    """Counter-clockwise bounding rectangle of ``points`` (N, 2), grown by ``margin``."""
    (x0, y0), (x1, y1) = points.min(axis=0) - margin, points.max(axis=0) + margin
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def _distance_outside(rectangle: tuple[tuple[float, float], ...], points: np.ndarray) -> np.ndarray:
    """Distance (m) of each of ``points`` (N, 2) outside an axis-aligned ``rectangle``."""
    low, high = np.min(rectangle, axis=0), np.max(rectangle, axis=0)
    return np.linalg.norm(np.maximum(np.maximum(low - points, points - high), 0.0), axis=1)


def _polygon(points: np.ndarray) -> tuple[tuple[float, float], ...]:
    return tuple((float(x), float(y)) for x, y in points)


# ------------------------------------------------------------------------------ subsets
def main_thor_rooms(path: str | os.PathLike | None = None) -> list[Scene]:
    """The 90 "main" THOR rooms (:data:`THOR_MAIN`): 30 living rooms, 30 bedrooms, 30
    kitchens."""
    return list(load_thor(THOR_MAIN, path))


def balanced_subset(scenes: Sequence[Scene], num_rooms: int | None) -> list[Scene]:
    """``num_rooms`` of ``scenes``, round-robin over room types in the given order; all of
    them when ``num_rooms`` is None or at least their number. The given order is kept."""
    scenes = list(scenes)
    if num_rooms is None or num_rooms >= len(scenes):
        return scenes
    by_type: dict[str, list[Scene]] = {}
    for scene in scenes:
        by_type.setdefault(scene.room_type, []).append(scene)
    picked: list[Scene] = []
    queues = [list(v) for v in by_type.values()]
    while len(picked) < num_rooms:
        for queue in queues:
            if queue and len(picked) < num_rooms:
                picked.append(queue.pop(0))
    chosen = {id(s) for s in picked}
    return [s for s in scenes if id(s) in chosen]


__all__ = [
    "AABB_TOLERANCE",
    "ENV_VAR",
    "FLIPPED_FRONT",
    "FLOOR_CONTACT",
    "FLOOR_CUT_REPORTED",
    "FURNITURE_TYPES",
    "MIN_EXTENT",
    "ROBOTHOR_MARGIN",
    "ROOM_TYPES",
    "SEAT_RULES",
    "SUPPORT_FACES",
    "THOR_MAIN",
    "THOR_TO_CATEGORY",
    "WALL_TYPES",
    "SeatRule",
    "balanced_subset",
    "category_of",
    "is_furniture",
    "load_thor",
    "main_thor_rooms",
    "metadata_path",
    "support_heights",
    "thor_summary",
    "thor_to_ours",
    "thor_yaw",
]
