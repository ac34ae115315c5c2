"""Furnishing rules: the furniture groups of each room type (see the package docstring).

``FURNISH[room_type](room, layout)`` furnishes a :class:`~.room.Room`; ``layout`` is the
persona's layout parameters (:attr:`~.personas.Persona.layout`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ilcrf_pyro.data.synthetic import furniture
from ilcrf_pyro.data.synthetic.draws import draw_count, uniform
from ilcrf_pyro.data.synthetic.frames import local_rect, yaw_towards
from ilcrf_pyro.data.synthetic.room import WALL_GAP, Room, Wall
from ilcrf_pyro.geometry import Polygon, Vec2, offset, rect
from ilcrf_pyro.scene import SceneObject, wrap_angle

ROOM_TYPES = ("living_room", "office", "kitchen", "bedroom")


def _place_shelves(room: Room, count: int, exclude: Sequence[Wall] = ()) -> None:
    """Shelves with 4-5 boards against free walls, a standing zone in front."""
    for _ in range(count):
        def propose() -> tuple[list[SceneObject], list[Polygon]]:
            rng = room.rng
            size = (uniform(rng, 0.3, 0.4), uniform(rng, 0.7, 1.2), uniform(rng, 1.5, 2.0))
            center, yaw = room.against_wall(room.random_wall(exclude), size)
            shelf = furniture.shelf(center, yaw, size, levels=int(rng.integers(4, 6)))
            return [shelf], [local_rect(shelf, 0.5 * size[0], 0.5 * size[0] + 0.5,
                                        -0.5 * size[1], 0.5 * size[1])]
        room.place_group(propose)


def _place_against_wall(room: Room, category: str, size_ranges: Sequence[tuple[float, float]],
                        front_zone: float) -> None:
    """A box with a top (cabinet, dresser) against a random wall, a free zone in front."""
    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        size = tuple(uniform(room.rng, *span) for span in size_ranges)
        center, yaw = room.against_wall(room.random_wall(), size)
        piece = furniture.table(category, center, yaw, size)
        zone = local_rect(piece, 0.5 * size[0], 0.5 * size[0] + front_zone,
                          -0.5 * size[1], 0.5 * size[1])
        return [piece], [zone]
    room.place_group(propose)


def _place_desk_station(room: Room) -> None:
    """A desk against a wall, a chair in front facing it, free space behind the chair."""
    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        rng = room.rng
        size = (uniform(rng, 0.6, 0.8), uniform(rng, 1.1, 1.6), uniform(rng, 0.72, 0.76))
        center, yaw = room.against_wall(room.random_wall(), size)
        desk = furniture.table("desk", center, yaw, size)
        chair_xy = offset(center, yaw, 0.5 * size[0] + uniform(rng, 0.34, 0.45),
                          uniform(rng, -0.15, 0.15))
        chair = furniture.chair(chair_xy, wrap_angle(yaw + math.pi + uniform(rng, -0.25, 0.25)),
                                rng)
        zone = local_rect(desk, 0.5 * size[0], 0.5 * size[0] + 1.1, -0.5 * size[1],
                          0.5 * size[1])
        return [desk, chair], [zone]
    placed = room.place_group(propose)
    if placed:
        room.stations.append((placed[0], placed[1]))


def _place_armchair_corner(room: Room) -> None:
    """A reading armchair facing into the room from near a wall, a side table beside it."""
    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        rng = room.rng
        size = (uniform(rng, 0.8, 0.9), uniform(rng, 0.8, 0.95), uniform(rng, 0.85, 0.95))
        center, yaw = room.against_wall(room.random_wall(), size, from_wall=0.1)
        yaw = wrap_angle(yaw + uniform(rng, -0.4, 0.4))
        armchair = furniture.seating("armchair", center, yaw, size, uniform(rng, 0.42, 0.48),
                                     back=0.2, arm=0.15, arm_height=uniform(rng, 0.58, 0.65))
        side = float(rng.choice((-1.0, 1.0)))
        table_size = (0.5, 0.5, uniform(rng, 0.5, 0.6))
        table = furniture.table("side_table",
                                offset(center, yaw, -0.1, side * (0.5 * size[1] + 0.32)),
                                yaw, table_size)
        zone = local_rect(armchair, 0.5 * size[0], 0.5 * size[0] + 0.5, -0.5 * size[1],
                          0.5 * size[1])
        return [armchair, table], [zone]
    room.place_group(propose)


def _furnish_living_room(room: Room, layout: dict[str, Any]) -> None:
    """TV stand on a short wall, sofa facing it at the persona's distance, coffee table."""
    rng = room.rng
    tv_wall = room.walls[int(rng.integers(2)) * 2 + (1 if room.width >= room.depth else 0)]
    length = room.depth if tv_wall.length == room.width else room.width
    stand_size = (uniform(rng, 0.4, 0.5), min(uniform(rng, 1.2, 1.8), tv_wall.length - 1.0),
                  uniform(rng, 0.45, 0.6))
    sofa_size = (uniform(rng, 0.85, 0.95), min(uniform(rng, 1.8, 2.3), tv_wall.length - 1.3),
                 uniform(rng, 0.8, 0.9))
    table_size = (uniform(rng, 0.5, 0.65), min(uniform(rng, 0.9, 1.3), sofa_size[1] - 0.3),
                  uniform(rng, 0.4, 0.46))
    gap = uniform(rng, 0.35, 0.5)
    nearest = 0.5 * sofa_size[0] + gap + table_size[0] + 0.3 + 0.5 * stand_size[0]
    farthest = length - 2 * WALL_GAP - 0.5 * stand_size[0] - 0.5 * sofa_size[0]
    distance = min(max(uniform(rng, *layout["tv_distance"]), nearest), farthest)

    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        slack = 0.5 * tv_wall.length - 0.5 * sofa_size[1] - 0.6
        along = 0.5 * tv_wall.length + uniform(rng, -1.0, 1.0) * max(0.0, min(0.4, slack))
        stand_xy, yaw = room.against_wall(tv_wall, stand_size, along)
        sofa_xy = offset(stand_xy, yaw, distance, 0.0)
        sofa_yaw = wrap_angle(yaw + math.pi)
        sofa = furniture.seating("sofa", sofa_xy, sofa_yaw, sofa_size, uniform(rng, 0.42, 0.48),
                                 back=0.22, arm=0.18, arm_height=uniform(rng, 0.58, 0.66))
        table_xy = offset(sofa_xy, sofa_yaw, 0.5 * sofa_size[0] + gap + 0.5 * table_size[0], 0)
        return [furniture.table("tv_stand", stand_xy, yaw, stand_size), sofa,
                furniture.table("coffee_table", table_xy, yaw, table_size)], []

    placed = room.place_group(propose)
    if placed is None:
        return
    sofa = placed[1]
    for side in rng.permutation([-1.0, 1.0])[:draw_count(rng, layout["side_tables"])]:
        size = (uniform(rng, 0.4, 0.5), uniform(rng, 0.4, 0.5), uniform(rng, 0.5, 0.6))
        xy = offset(sofa.position[:2], sofa.yaw, -0.5 * sofa.size[0] + 0.5 * size[0] + 0.05,
                    side * (0.5 * sofa.size[1] + 0.06 + 0.5 * size[1]))
        shape = "cylinder" if rng.random() < 0.5 else "box"
        room.add_group([furniture.table("side_table", xy, sofa.yaw, size, shape)])
    if rng.random() < layout["armchair"]:
        _place_living_armchair(room, placed[2])
    if rng.random() < layout["reading_corner"]:
        _place_armchair_corner(room)
    _place_shelves(room, draw_count(rng, layout["shelves"]), exclude=[tv_wall])


def _place_living_armchair(room: Room, coffee_table: SceneObject) -> None:
    """An armchair beside the coffee table, facing it (turned a little toward the tv)."""
    rng = room.rng
    size = (uniform(rng, 0.8, 0.9), uniform(rng, 0.8, 0.95), uniform(rng, 0.85, 0.95))
    for side in rng.permutation([-1.0, 1.0]):
        xy = offset(coffee_table.position[:2], coffee_table.yaw, 0.0,
                    side * (0.5 * coffee_table.size[1] + 0.45 + 0.5 * size[0]))
        yaw = wrap_angle(yaw_towards(xy, coffee_table.position[:2])
                         - side * uniform(rng, 0.0, 0.5))
        armchair = furniture.seating("armchair", xy, yaw, size, uniform(rng, 0.42, 0.48),
                                     back=0.2, arm=0.15, arm_height=uniform(rng, 0.58, 0.65))
        if room.add_group([armchair]):
            return


def _furnish_office(room: Room, layout: dict[str, Any]) -> None:
    """Desk stations, shelves, a cabinet and (writer) a reading corner."""
    for _ in range(draw_count(room.rng, layout["desks"])):
        _place_desk_station(room)
    _place_shelves(room, draw_count(room.rng, layout["shelves"]))
    _place_against_wall(room, "cabinet", ((0.45, 0.6), (0.4, 0.8), (0.6, 0.75)), 0.5)
    if room.rng.random() < layout["reading_corner"]:
        _place_armchair_corner(room)


def _furnish_kitchen(room: Room, layout: dict[str, Any]) -> None:
    """Counter run (fridge, counters, stove, sink) on a long wall, dining table, shelf."""
    rng = room.rng
    run_wall = room.walls[int(rng.integers(2)) * 2 + (0 if room.width >= room.depth else 1)]
    room.add_group(*_counter_run(room, run_wall))
    _place_dining_table(room, draw_count(rng, layout["chairs"]))
    _place_shelves(room, draw_count(rng, layout["shelves"]), exclude=[run_wall])


def _counter_run(room: Room, wall: Wall) -> tuple[list[SceneObject], list[Polygon]]:
    """Modules side by side from one corner: fridge, counter, stove/sink, counter, ..."""
    rng = room.rng
    height = uniform(rng, 0.88, 0.92)
    fridge = ("fridge", uniform(rng, 0.65, 0.8))
    first, second = ("stove", 0.6), ("sink", uniform(rng, 1.0, 1.2))
    if rng.random() < 0.5:
        first, second = second, first
    modules = [fridge, ("counter", uniform(rng, 0.4, 0.8)), first,
               ("counter", uniform(rng, 0.5, 1.0)), second]
    available = wall.length - 2 * WALL_GAP
    overflow = sum(w for _, w in modules) - available
    if overflow > 0:  # shrink the two counters, never below 0.3 m (rooms leave room for it)
        modules[1] = ("counter", max(0.3, modules[1][1] - overflow / 2))
        modules[3] = ("counter", max(0.3, modules[3][1] - overflow / 2))
    rest = available - sum(w for _, w in modules)
    if rest >= 0.4:
        modules.append(("counter", min(rest, uniform(rng, 0.6, 1.6))))
    if rng.random() < 0.5:
        modules.reverse()
    pieces, along = [], WALL_GAP
    for kind, module_width in modules:
        depth = 0.7 if kind == "fridge" else 0.6
        size = (depth, module_width, uniform(rng, 1.75, 1.9) if kind == "fridge" else height)
        center, yaw = room.against_wall(wall, size, along + 0.5 * module_width)
        if kind == "sink":
            pieces.append(furniture.sink(center, yaw, size, basin=uniform(rng, 0.45, 0.55)))
        else:
            pieces.append(furniture.table(kind, center, yaw, size))
        along += module_width
    zone_center, yaw = wall.pose(WALL_GAP + 0.5 * (along - WALL_GAP), 0.7 + WALL_GAP + 0.45)
    return pieces, [rect(zone_center, (0.9, along - WALL_GAP), yaw)]


def _place_dining_table(room: Room, chairs: int) -> None:
    """A rectangular or round table somewhere free, with the chairs that fit around it."""
    rng = room.rng
    for _ in range(60):
        if rng.random() < 0.35:
            diameter = uniform(rng, 0.9, 1.1)
            size, shape = (diameter, diameter, uniform(rng, 0.72, 0.76)), "cylinder"
        else:
            size = (uniform(rng, 0.8, 0.9), uniform(rng, 1.1, 1.6), uniform(rng, 0.72, 0.76))
            shape = "box"
        xy = (uniform(rng, 0.5, room.width - 0.5), uniform(rng, 0.5, room.depth - 0.5))
        table = furniture.table("dining_table", xy, 0.5 * math.pi * int(rng.integers(2)), size,
                                shape)
        if not room.fits([table]):
            continue
        seated = []
        for slot_xy in _dining_slots(table, rng):
            chair = furniture.chair(slot_xy, yaw_towards(slot_xy, xy), rng)
            if len(seated) < chairs and room.fits([table, *seated, chair]):
                seated.append(chair)
        if seated:
            room.add_group([table, *seated])
            return


def _dining_slots(table: SceneObject, rng: np.random.Generator) -> list[Vec2]:
    """Chair centres around a table, 0.32 m outside its edge, in random order."""
    if table.shape == "cylinder":
        radius = 0.5 * table.size[0] + 0.32
        start = uniform(rng, 0.0, 2 * math.pi)
        slots = [offset(table.position[:2], start + k * math.pi / 2, radius, 0.0)
                 for k in range(4)]
    else:
        hx, hy = 0.5 * table.size[0], 0.5 * table.size[1]
        per_side = 2 if table.size[1] >= 1.3 else 1
        lateral = [0.0] if per_side == 1 else [-0.5 * hy, 0.5 * hy]
        slots = [offset(table.position[:2], table.yaw, s * (hx + 0.32), y)
                 for s in (-1, 1) for y in lateral]
        slots += [offset(table.position[:2], table.yaw, 0.0, s * (hy + 0.32)) for s in (-1, 1)]
    return [slots[k] for k in rng.permutation(len(slots))]


def _furnish_bedroom(room: Room, layout: dict[str, Any]) -> None:
    """Bed with headboard and nightstands, dresser, optional desk, tv stand, shelf."""
    rng = room.rng
    bed = _place_bed(room)
    if bed is not None:
        _place_nightstands(room, bed, draw_count(rng, layout["nightstands"]))
        if rng.random() < layout["tv"]:
            _place_tv_facing_bed(room, bed)
    _place_against_wall(room, "dresser", ((0.45, 0.55), (0.8, 1.4), (0.75, 0.9)), 0.6)
    if rng.random() < layout["desk"]:
        _place_desk_station(room)
    _place_shelves(room, draw_count(rng, layout["shelves"]))


def _place_bed(room: Room) -> SceneObject | None:
    """Headboard against a wall, the bed in front of it, a free zone past its foot."""
    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        rng = room.rng
        width = uniform(rng, 0.9, 1.0) if rng.random() < 0.35 else uniform(rng, 1.4, 1.8)
        longest = max(w.length for w in room.walls)
        short_walls = [w for w in room.walls if w.length < longest]
        # bed_across: head on a long wall, so the bed (and a tv past its foot) spans the room
        wall = room.random_wall(short_walls if room.layout["bed_across"] else ())
        head_size = (0.06, width + 0.04, uniform(rng, 0.9, 1.1))
        head_xy, yaw = room.against_wall(wall, head_size)
        size = (uniform(rng, 1.95, 2.1), width, uniform(rng, 0.45, 0.5))
        bed = furniture.bed(offset(head_xy, yaw, 0.03 + 0.5 * size[0], 0.0), yaw, size)
        foot = local_rect(bed, 0.5 * size[0], 0.5 * size[0] + 0.6, -0.5 * width, 0.5 * width)
        return [furniture.plain("headboard", head_xy, yaw, head_size), bed], [foot]
    placed = room.place_group(propose)
    return placed[1] if placed else None


def _place_nightstands(room: Room, bed: SceneObject, count: int) -> None:
    """Up to ``count`` nightstands beside the bed head (a side against a wall is skipped)."""
    rng = room.rng
    placed = 0
    for side in rng.permutation([-1.0, 1.0]):
        size = (uniform(rng, 0.38, 0.45), uniform(rng, 0.4, 0.5), uniform(rng, 0.5, 0.6))
        xy = offset(bed.position[:2], bed.yaw, -0.5 * bed.size[0] - 0.03 + 0.5 * size[0],
                    side * (0.5 * bed.size[1] + 0.08 + 0.5 * size[1]))
        if placed < count and room.add_group([furniture.table("nightstand", xy, bed.yaw, size)]):
            placed += 1


def _place_tv_facing_bed(room: Room, bed: SceneObject) -> None:
    """A tv stand against the wall the bed's foot points at, if there is space."""
    wall = next(w for w in room.walls
                if w.inward[0] * math.cos(bed.yaw) + w.inward[1] * math.sin(bed.yaw) < -0.9)
    rng = room.rng
    size = (uniform(rng, 0.4, 0.5), uniform(rng, 1.0, 1.5), uniform(rng, 0.5, 0.7))
    foot = offset(bed.position[:2], bed.yaw, 0.5 * bed.size[0], 0.0)
    along = ((foot[0] - wall.start[0]) * wall.direction[0]
             + (foot[1] - wall.start[1]) * wall.direction[1])
    center, yaw = room.against_wall(wall, size, along)
    room.add_group([furniture.table("tv_stand", center, yaw, size)])


FURNISH: dict[str, Callable[[Room, dict[str, Any]], None]] = {
    "living_room": _furnish_living_room,
    "office": _furnish_office,
    "kitchen": _furnish_kitchen,
    "bedroom": _furnish_bedroom,
}
