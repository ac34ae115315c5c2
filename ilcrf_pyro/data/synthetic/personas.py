"""The persona table: per room type, the ways of arranging it (see the package docstring)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

from ilcrf_pyro.data.synthetic.room import Room
from ilcrf_pyro.data.synthetic.rules import (
    by_the_sink,
    cabinet_top,
    coffee_table_party,
    cooking,
    decorate,
    dresser_top,
    floor_lamp_beside,
    laptop_on_coffee_table,
    mug_at_one_chair,
    nightstand_kit,
    phone_on_side_table,
    pillows,
    reading_corner,
    remote,
    seat_cushion,
    shelf_display,
    shoes_by_bed,
    snacks_in_front,
    sofa_cushions,
    table_centre,
    table_settings,
    tv_for_viewers,
    workstations,
)


@dataclass(frozen=True)
class Persona:
    """A way of arranging one room type.

    ``layout`` holds the parameters that the room type's furnishing rule reads (e.g.
    ``tv_distance``: the range of the tv-to-sofa distance, metres); ``rules`` are the
    arranging rules, applied in order to the furnished room.
    """

    name: str
    layout: dict[str, Any]
    rules: tuple[Callable[[Room], None], ...]


PERSONAS: dict[str, tuple[Persona, ...]] = {
    "living_room": (
        Persona("couch_potato",
                {"tv_distance": (2.9, 3.8), "side_tables": (1, 2), "armchair": 0.3,
                 "reading_corner": 0.0, "shelves": (0, 1), "sofa_place": "hand_end"},
                (tv_for_viewers, partial(remote, spot="arm"),
                 partial(sofa_cushions, count=(2, 3), spread=False),
                 partial(snacks_in_front, items=("snack", "mug")),
                 partial(floor_lamp_beside, seat_category="sofa"), phone_on_side_table,
                 partial(shelf_display, books=(0, 3), decorations=(1, 2)))),
        Persona("reader",
                {"tv_distance": (2.1, 2.6), "side_tables": (0, 1), "armchair": 0.0,
                 "reading_corner": 1.0, "shelves": (1, 2)},
                (tv_for_viewers, partial(remote, spot="tv_stand"),
                 partial(seat_cushion, seat_category="armchair"),
                 partial(floor_lamp_beside, seat_category="armchair"),
                 partial(reading_corner, books=(1, 3)),
                 partial(sofa_cushions, count=(1, 2), spread=False),
                 partial(shelf_display, books=(4, 8), decorations=(0, 1)))),
        Persona("host",
                {"tv_distance": (2.4, 3.2), "side_tables": (2, 2), "armchair": 0.6,
                 "reading_corner": 0.0, "shelves": (0, 1)},
                (tv_for_viewers, partial(remote, spot="coffee_table"), coffee_table_party,
                 partial(sofa_cushions, count=(3, 4), spread=True),
                 partial(decorate, categories=("side_table", "tv_stand"), count=(1, 3)),
                 partial(shelf_display, books=(0, 2), decorations=(1, 2)))),
        Persona("home_worker",
                {"tv_distance": (2.2, 3.0), "side_tables": (1, 2), "armchair": 0.3,
                 "reading_corner": 0.0, "shelves": (1, 1)},
                (tv_for_viewers, laptop_on_coffee_table, partial(remote, spot="arm"),
                 partial(sofa_cushions, count=(1, 2), spread=False),
                 partial(decorate, categories=("side_table",), count=(1, 1)),
                 partial(shelf_display, books=(2, 5), decorations=(1, 2)))),
    ),
    "office": (
        Persona("programmer",
                {"desks": (1, 2), "shelves": (1, 1), "reading_corner": 0.0},
                (partial(workstations, kit="monitors", mug="hand", lamp=0.4, phone=True),
                 partial(shelf_display, books=(2, 6), decorations=(1, 2)),
                 partial(cabinet_top, items=("plant",)))),
        Persona("laptop_nomad",
                {"desks": (2, 3), "shelves": (0, 1), "reading_corner": 0.0},
                (partial(workstations, kit="laptop", mug="far", lamp=0.2, phone=True),
                 partial(shelf_display, books=(0, 4), decorations=(1, 2)),
                 partial(cabinet_top, items=("vase", "book")))),
        Persona("writer",
                {"desks": (1, 1), "shelves": (1, 2), "reading_corner": 1.0},
                (partial(workstations, kit="books", mug="hand", lamp=1.0, phone=False),
                 partial(floor_lamp_beside, seat_category="armchair"),
                 partial(reading_corner, books=(1, 2)),
                 partial(shelf_display, books=(4, 8), decorations=(0, 1)),
                 partial(cabinet_top, items=("picture_frame",)))),
    ),
    "kitchen": (
        Persona("cook",
                {"chairs": (2, 4), "shelves": (0, 1)},
                (cooking, partial(by_the_sink, dishes=(2, 4), tools=("dish_soap",)),
                 partial(table_centre, items=("fruit_bowl",)),
                 partial(shelf_display, books=(0, 1), decorations=(0, 1),
                         stored=("pot", "bowl")))),
        Persona("family",
                {"chairs": (3, 4), "shelves": (0, 1)},
                (partial(table_settings, share=1.0),
                 partial(table_centre, items=("bread", "fruit_bowl")),
                 partial(by_the_sink, dishes=(1, 2), tools=("dish_soap", "sponge")),
                 partial(shelf_display, books=(0, 0), decorations=(1, 2)))),
        Persona("tidy",
                {"chairs": (2, 4), "shelves": (1, 1)},
                (partial(shelf_display, books=(0, 2), decorations=(0, 1),
                         stored=("plate", "bowl", "glass", "cereal_box", "pot")),
                 partial(table_centre, items=("fruit_bowl", "vase")), mug_at_one_chair,
                 partial(by_the_sink, dishes=(0, 1), tools=("dish_soap", "sponge")))),
    ),
    "bedroom": (
        Persona("sleeper",
                {"nightstands": (1, 2), "desk": 0.3, "tv": 0.0, "shelves": (0, 1),
                 "bed_across": False},
                (pillows, partial(nightstand_kit, items=("desk_lamp", "book", "phone", "glass")),
                 shoes_by_bed, partial(dresser_top, items=("picture_frame", "vase")),
                 partial(shelf_display, books=(2, 5), decorations=(0, 1)))),
        Persona("student",
                {"nightstands": (1, 1), "desk": 1.0, "tv": 0.0, "shelves": (1, 1),
                 "bed_across": False},
                (partial(workstations, kit="books", mug="hand", lamp=0.8, phone=True),
                 pillows, partial(nightstand_kit, items=("desk_lamp",)), shoes_by_bed,
                 partial(shelf_display, books=(3, 7), decorations=(0, 1)))),
        Persona("tv_in_bed",
                {"nightstands": (1, 2), "desk": 0.2, "tv": 1.0, "shelves": (0, 1),
                 "bed_across": True},
                (tv_for_viewers, pillows,
                 partial(nightstand_kit, items=("remote", "snack", "mug", "phone")),
                 shoes_by_bed, partial(dresser_top, items=("plant",)),
                 partial(shelf_display, books=(1, 3), decorations=(0, 1)))),
    ),
}
