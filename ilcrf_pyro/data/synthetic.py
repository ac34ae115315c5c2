"""Procedural synthetic rooms: the project's embedded default data (no files needed).

``make_synthetic(n_scenes, seed, room_types)`` builds axis-aligned rectangular rooms
(3.5-7 m x 3-6 m; the floor ``extent`` runs from (0, 0) to (width, depth)) of four types.
It furnishes each room by room rules, then lets one *persona* put the small objects. A
persona is a rule set that stands for one kind of person arranging the room. Every rule
is written in terms of furniture and of the places where a person would be: sitting on
a chair, on a sofa or at the bed head, or standing at the stove or the sink.
:func:`make_synthetic_rooms` also returns those places as :class:`Occupant` records,
with each room's persona. They are ground truth for analysis and never model input.

**No ILCRF potential, affordance or learned quantity is used here.** The rules are
hand-written geometry (offsets from furniture and from occupants), so an ILCRF that
learns affordances from these rooms is never scored against its own model.

Furniture is made of boxes and cylinders. ``support_surfaces`` are top faces (a shelf
has one per board, a sofa its seat and both armrests, a sink the counter top on either
side of the basin and the basin bottom). ``seats`` leave out backrests and armrests and
sit 0.42-0.50 m high (bed: the two long edges).

- ``living_room``: a tv stand against a short wall; the sofa facing it at the persona's
  viewing distance; a coffee table in front of the sofa; side tables at the sofa ends;
  an armchair beside the coffee table, facing it; or (reader) a reading corner, which
  is an armchair near a wall with its own side table; shelves on the other walls.
- ``office``: desks against walls, each with a chair in front facing it and a free zone
  behind the chair; shelves; a cabinet; (writer) a reading corner.
- ``kitchen``: a counter run along a long wall (a fridge at one end, then counters, a
  stove and a sink, with a standing zone in front); a rectangular or round dining
  table with 1-4 chairs facing it; an open pantry shelf.
- ``bedroom``: a bed with its headboard against a wall and a free zone past its foot;
  nightstands beside the head; a dresser; a shelf. Optionally a desk with a chair, and
  a tv stand against the wall the bed faces.

Pieces never overlap. Footprints of different groups are at least 5 cm apart; pieces
of one group, such as a counter run, may touch. Every piece stays inside the room and
out of the free zones of other groups (in front of desks, counters, shelves and
cabinets, past the foot of the bed).

Personas: each room gets one, drawn uniformly from its room type (see :data:`PERSONAS`).

- living room:
  ``couch_potato``: tv 2.9-3.8 m from the sofa. Sits at the sofa end on their hand
  side: remote on that arm, snack and mug on the coffee table in front of them,
  cushions in the corners, floor lamp beside the sofa, phone on a side table.
  ``reader``: tv 2.1-2.6 m away. Reading corner with a floor lamp, a cushion, and a mug
  and books on its side table; full bookshelves; remote beside the tv.
  ``host``: tv 2.4-3.2 m away. A dish at the coffee table's edge in front of every sofa
  place and armchair, a snack and a vase in the middle, cushions spread along the sofa,
  decorations on the side tables and the tv stand.
  ``home_worker``: tv 2.2-3.0 m away. Laptop in front of the sofa sitter, mug on the
  hand side, phone on the other, remote on the arm.
- office:
  ``programmer``: one or two monitors at the back of the desk, keyboard at the near edge,
  mouse and mug on the hand side, phone on the other.
  ``laptop_nomad``: 2-3 hot desks, each with a laptop (sometimes a mouse), phone, and a
  mug in the far corner.
  ``writer``: books on the side away from the writing hand and a pen on the hand side,
  always a desk lamp (light from the side of the other hand), a reading corner.
- kitchen:
  ``cook``: pans on the stove; utensils, vegetables and a bowl on the counter next to
  it; dishes and soap by the sink.
  ``family``: a place setting in front of every dining chair (plate at the table edge,
  fork on the diner's left, knife on the right, a glass beyond the knife); bread and a
  fruit bowl in the middle.
  ``tidy``: dishware, a pot and food stored on the pantry shelf; a fruit bowl and a vase
  on the table; one mug and a phone in front of one chair; sponge and soap by the sink.
- bedroom:
  ``sleeper``: pillows, then lamp, book, phone and glass on the nightstand on the
  sleeper's side; shoes beside the bed; a picture frame and a vase on the dresser.
  ``student``: always a desk, with books, pen, mug, phone and usually a lamp; pillows;
  a lamp on the nightstand; shoes.
  ``tv_in_bed``: the bed spans the room's short side, with a tv on a stand past its
  foot, facing the bed head 2.5-5 m away; remote, snack, mug and phone on the
  nightstand.

Every occupant has a handedness: left with probability 0.12, otherwise right. The
hand-side objects (mouse, mug at hand, pen, the remote on the arm) follow it. This is
structure, not noise.

What is random: the room size; the choice of walls and the positions along them;
furniture sizes within realistic ranges; the persona; the occupants' sofa places and
handedness; rule parameters within the persona's ranges (counts, distances, optional
items); object sizes (x0.9-1.1); and a few centimetres of placement jitter. When a
rule's spot is off the surface or already taken, the rule retries at spots that drift
toward the middle of the surface. If none is free, the object is skipped. When a room
ends up with fewer than 8 objects, decorations go on random free spots. No room holds
more than 25 objects or 12 pieces of furniture.

Front-facing convention: every object's local +x axis is its *front*, and the front
points toward its user.

- Furniture: a seat's front is the way the sitter faces. A desk or table faces the
  side its user sits at, a piece against a wall faces into the room, and the bed's
  front points from head to foot.
- Small objects: yaw is the direction from the object to the occupant it was arranged
  for. The screens of monitors and laptops face the user, the near edge of a keyboard
  faces the typist, and phones, books, plates and utensils face the person. A tv faces
  the middle of the sofa seat, or the person at the bed head.
- Objects with no single user (on shelves, cushions, pillows, decorations, shared dishes
  in a table's middle) face the way their furniture faces.

Physical consistency:

- A resting object has ``bottom`` equal to its surface's height and ``support`` equal to
  the furniture id. Its whole footprint (a circle for cylinders) lies inside the
  surface polygon, and it fits under the next shelf board.
- Floor objects (floor lamps, shoes) have ``support=None`` and bottom 0, and are clear of
  furniture.
- Small objects on the same surface are at least 5 mm apart.

Categories are the paper's 19 arrangement categories (Section 6.2) in snake case
(:data:`OBJECT_CATEGORIES`). ``source_type`` gives the concrete kind, e.g. category
``dishware`` with ``source_type="mug"``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np

from ilcrf_pyro.geometry import (
    Polygon,
    Vec2,
    contains,
    disc,
    offset,
    rect,
    separated,
    to_local,
)
from ilcrf_pyro.scene import Scene, SceneObject, Surface, Vec3, wrap_angle

ROOM_TYPES = ("living_room", "office", "kitchen", "bedroom")

#: The paper's 19 arrangement categories (Section 6.2), in snake case.
OBJECT_CATEGORIES = (
    "book", "clean_tool", "laptop", "monitor", "keyboard", "mouse", "pen", "decoration",
    "dishware", "pan", "cushion", "tv", "desk_light", "floor_light", "utensil", "food",
    "shoe", "remote", "phone",
)

ROOM_WIDTH = (3.5, 7.0)
ROOM_DEPTH = (3.0, 6.0)
MIN_OBJECTS, MAX_OBJECTS = 8, 25
MAX_FURNITURE = 12
LEFT_HANDED_RATE = 0.12

WALL_GAP = 0.02       # furniture backs stand this far from the wall
FURNITURE_GAP = 0.05  # minimum distance between footprints of different groups
OBJECT_GAP = 0.005    # minimum distance between small objects
TOUCHING = -1e-6      # "separated" tolerance for pieces that touch by construction


# -- frames and footprints (pure Python: ilcrf_pyro.geometry's scalar forms) ----------------
def _local_rect(obj: SceneObject, x0: float, x1: float, y0: float, y1: float) -> Polygon:
    """The rectangle [x0, x1] x [y0, y1] of ``obj``'s frame, in world coordinates."""
    return rect(offset(obj.position[:2], obj.yaw, 0.5 * (x0 + x1), 0.5 * (y0 + y1)),
                (x1 - x0, y1 - y0), obj.yaw)


def _footprint(obj: SceneObject) -> Polygon:
    return rect(obj.position[:2], obj.size[:2], obj.yaw)


def _outline(center: Vec2, size: Sequence[float], yaw: float, shape: str) -> Polygon:
    """A small object's footprint: its rectangle, or an octagon around its cylinder."""
    if shape == "cylinder":
        return disc(center, 0.5 * min(size[0], size[1]) / math.cos(math.pi / 8), sides=8)
    return rect(center, size, yaw)


def _yaw_towards(source: Vec2, target: Vec2) -> float:
    return wrap_angle(math.atan2(target[1] - source[1], target[0] - source[0]))


@dataclass(frozen=True)
class _Wall:
    """A wall: start corner, unit direction along it (counter-clockwise), inward normal."""

    start: Vec2
    direction: Vec2
    inward: Vec2
    length: float

    def pose(self, along: float, offset: float) -> tuple[Vec2, float]:
        """Centre ``along`` the wall and ``offset`` into the room, and the yaw facing inward."""
        center = (self.start[0] + along * self.direction[0] + offset * self.inward[0],
                  self.start[1] + along * self.direction[1] + offset * self.inward[1])
        return center, math.atan2(self.inward[1], self.inward[0])


def _walls(width: float, depth: float) -> tuple[_Wall, ...]:
    return (_Wall((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), width),
            _Wall((width, 0.0), (0.0, 1.0), (-1.0, 0.0), depth),
            _Wall((width, depth), (-1.0, 0.0), (0.0, -1.0), width),
            _Wall((0.0, depth), (0.0, -1.0), (1.0, 0.0), depth))


# -- furniture pieces ------------------------------------------------------------------------
def _table(category: str, center: Vec2, yaw: float, size: Vec3,
           shape: str = "box") -> SceneObject:
    """A table-like piece whose top face is its one support surface."""
    if shape == "cylinder":
        top = disc(center, 0.5 * min(size[0], size[1]))
    else:
        top = rect(center, size[:2], yaw)
    return SceneObject(id=category, category=category, position=(*center, 0.5 * size[2]),
                       yaw=yaw, size=size, shape=shape,
                       support_surfaces=(Surface(size[2], top),))


def _plain(category: str, center: Vec2, yaw: float, size: Vec3) -> SceneObject:
    """A piece without surfaces that the rules use (headboard)."""
    return SceneObject(id=category, category=category, position=(*center, 0.5 * size[2]),
                       yaw=yaw, size=size)


def _seating(category: str, center: Vec2, yaw: float, size: Vec3, seat_height: float,
             back: float, arm: float = 0.0, arm_height: float = 0.0) -> SceneObject:
    """Chair, armchair or sofa; the box top is the backrest.

    Seat = the footprint minus the backrest (depth ``back``) and the armrests (width
    ``arm``), at ``seat_height``; it is also a support surface (cushions, a remote), as
    are the armrest tops (left arm first: +y, the sitter's left).
    """
    piece = _plain(category, center, yaw, size)
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    seat = Surface(seat_height, _local_rect(piece, -hx + back, hx, -hy + arm, hy - arm))
    supports = [seat]
    if arm > 0.0:
        supports += [Surface(arm_height, _local_rect(piece, -hx, hx, hy - arm, hy)),
                     Surface(arm_height, _local_rect(piece, -hx, hx, -hy, -hy + arm))]
    return replace(piece, seats=(seat,), support_surfaces=tuple(supports))


def _shelf(center: Vec2, yaw: float, size: Vec3, levels: int) -> SceneObject:
    """Open shelf: ``levels`` evenly spaced boards inside the side panels, plus its top."""
    piece = _plain("shelf", center, yaw, size)
    inner = _local_rect(piece, -0.5 * size[0] + 0.02, 0.5 * size[0],
                        -0.5 * size[1] + 0.02, 0.5 * size[1] - 0.02)
    spacing = (size[2] - 0.06) / levels
    boards = [Surface(0.06 + k * spacing, inner) for k in range(levels)]
    return replace(piece, support_surfaces=(*boards, Surface(size[2], _footprint(piece))))


def _bed(center: Vec2, yaw: float, size: Vec3) -> SceneObject:
    """Bed (x from head to foot); the mattress top is its surface, its long edges are seats.

    The seats are 0.45 m strips along both long sides, leaving the pillow zone at the head.
    """
    piece = _table("bed", center, yaw, size)
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    width = min(0.45, hy)
    seats = (Surface(size[2], _local_rect(piece, -hx + 0.6, hx, hy - width, hy)),
             Surface(size[2], _local_rect(piece, -hx + 0.6, hx, -hy, -hy + width)))
    return replace(piece, seats=seats)


def _sink(center: Vec2, yaw: float, size: Vec3, basin: float) -> SceneObject:
    """Sink counter: the counter top left and right of the basin, and the basin bottom."""
    piece = _plain("sink", center, yaw, size)
    hx, hy, hb = 0.5 * size[0], 0.5 * size[1], 0.5 * basin
    return replace(piece, support_surfaces=(
        Surface(size[2], _local_rect(piece, -hx, hx, hb, hy)),
        Surface(size[2], _local_rect(piece, -hx, hx, -hy, -hb)),
        Surface(size[2] - 0.2, _local_rect(piece, -hx + 0.1, hx - 0.1, -hb + 0.03, hb - 0.03)),
    ))


def _chair(center: Vec2, yaw: float, rng: np.random.Generator) -> SceneObject:
    size = (_uniform(rng, 0.45, 0.52), _uniform(rng, 0.45, 0.52), _uniform(rng, 0.85, 1.0))
    return _seating("chair", center, yaw, size, _uniform(rng, 0.44, 0.5), back=0.07)


# -- small objects ---------------------------------------------------------------------------
@dataclass(frozen=True)
class _Item:
    """A kind of small object: its category, base size (front, side, height), shape."""

    category: str
    size: Vec3
    shape: str = "box"


_ITEMS: dict[str, _Item] = {
    "laptop": _Item("laptop", (0.25, 0.34, 0.23)),
    "monitor": _Item("monitor", (0.2, 0.55, 0.45)),
    "keyboard": _Item("keyboard", (0.15, 0.44, 0.03)),
    "mouse": _Item("mouse", (0.11, 0.065, 0.04)),
    "tv": _Item("tv", (0.22, 1.1, 0.65)),
    "remote": _Item("remote", (0.05, 0.18, 0.025)),
    "phone": _Item("phone", (0.15, 0.075, 0.01)),
    "book": _Item("book", (0.23, 0.16, 0.035)),
    "book_upright": _Item("book", (0.16, 0.035, 0.23)),
    "pen": _Item("pen", (0.14, 0.012, 0.012)),
    "cushion": _Item("cushion", (0.14, 0.42, 0.42)),
    "pillow": _Item("cushion", (0.38, 0.6, 0.13)),
    "desk_lamp": _Item("desk_light", (0.16, 0.16, 0.42), "cylinder"),
    "floor_lamp": _Item("floor_light", (0.35, 0.35, 1.6), "cylinder"),
    "mug": _Item("dishware", (0.09, 0.09, 0.1), "cylinder"),
    "glass": _Item("dishware", (0.07, 0.07, 0.13), "cylinder"),
    "plate": _Item("dishware", (0.26, 0.26, 0.025), "cylinder"),
    "bowl": _Item("dishware", (0.16, 0.16, 0.07), "cylinder"),
    "frying_pan": _Item("pan", (0.28, 0.28, 0.06), "cylinder"),
    "pot": _Item("pan", (0.24, 0.24, 0.16), "cylinder"),
    "fork": _Item("utensil", (0.19, 0.025, 0.015)),
    "knife": _Item("utensil", (0.21, 0.02, 0.015)),
    "utensil_holder": _Item("utensil", (0.11, 0.11, 0.2), "cylinder"),
    "fruit_bowl": _Item("food", (0.28, 0.28, 0.12), "cylinder"),
    "snack": _Item("food", (0.15, 0.2, 0.06)),
    "bread": _Item("food", (0.12, 0.25, 0.1)),
    "vegetables": _Item("food", (0.18, 0.22, 0.08)),
    "cereal_box": _Item("food", (0.07, 0.2, 0.3)),
    "vase": _Item("decoration", (0.12, 0.12, 0.3), "cylinder"),
    "plant": _Item("decoration", (0.22, 0.22, 0.35), "cylinder"),
    "picture_frame": _Item("decoration", (0.06, 0.2, 0.25)),
    "dish_soap": _Item("clean_tool", (0.07, 0.07, 0.2), "cylinder"),
    "sponge": _Item("clean_tool", (0.07, 0.1, 0.04)),
    "shoe": _Item("shoe", (0.28, 0.1, 0.1)),
}

_DECORATIONS = ("vase", "plant", "picture_frame")


@dataclass(frozen=True)
class Occupant:
    """A place where the arranging rules imagine a person (ground truth, not model input).

    ``position`` is the floor point of a standing person (z = 0) or the seat point of a
    sitting one (z = seat height); ``yaw`` the facing direction; ``furniture`` the seat
    sat on or the piece stood at; ``handedness`` ``"right"`` or ``"left"``.
    """

    position: Vec3
    yaw: float
    posture: str
    furniture: str
    handedness: str

    @property
    def xy(self) -> Vec2:
        return (self.position[0], self.position[1])

    @property
    def hand_side(self) -> float:
        """+1 if the dominant hand is on the person's left (+y of their frame), else -1."""
        return 1.0 if self.handedness == "left" else -1.0

    def point(self, forward: float, left: float) -> Vec2:
        """A floor point in the person's frame."""
        return offset(self.xy, self.yaw, forward, left)


@dataclass(frozen=True)
class SyntheticRoom:
    """One generated room: the scene, the persona that arranged it, its imagined people."""

    scene: Scene
    persona: str
    occupants: tuple[Occupant, ...]


def _uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(rng.uniform(low, high))


class _Room:
    """A room under construction: furniture groups, then small objects, then the Scene."""

    def __init__(self, room_type: str, layout: dict[str, Any], rng: np.random.Generator):
        self.room_type = room_type
        self.layout = layout
        self.rng = rng
        self.width = _uniform(rng, *ROOM_WIDTH)
        self.depth = _uniform(rng, *ROOM_DEPTH)
        self.walls = _walls(self.width, self.depth)
        self.furniture: list[SceneObject] = []
        self.objects: list[SceneObject] = []
        self.stations: list[tuple[SceneObject, SceneObject]] = []  # (desk, its chair)
        self._occupants: dict[tuple[str, str], Occupant] = {}
        self._bodies: list[Polygon] = []
        self._free_zones: list[Polygon] = []
        self._spots: dict[tuple[str | None, int], list[Polygon]] = {}
        self._ids: Counter[str] = Counter()

    # -- furniture ---------------------------------------------------------------------
    def _inside(self, polygon: Polygon, margin: float = 0.0) -> bool:
        return all(margin - 1e-9 <= x <= self.width - margin + 1e-9
                   and margin - 1e-9 <= y <= self.depth - margin + 1e-9 for x, y in polygon)

    def fits(self, pieces: Sequence[SceneObject], free_zones: Sequence[Polygon] = ()) -> bool:
        """Whether a group fits: inside the room, clear of other groups and their free zones."""
        if len(self.furniture) + len(pieces) > MAX_FURNITURE:
            return False
        bodies = [_footprint(p) for p in pieces]
        if not all(self._inside(b) for b in [*bodies, *free_zones]):
            return False
        for i, body in enumerate(bodies):
            if not all(separated(body, other, TOUCHING) for other in bodies[:i]):
                return False
            if not all(separated(body, other, FURNITURE_GAP) for other in self._bodies):
                return False
            if not all(separated(body, zone, 0.0) for zone in self._free_zones):
                return False
        return all(separated(zone, other, 0.0) for zone in free_zones for other in self._bodies)

    def add_group(self, pieces: Sequence[SceneObject],
                  free_zones: Sequence[Polygon] = ()) -> list[SceneObject] | None:
        """Commit a group of pieces if it fits; return them with their final ids."""
        if not self.fits(pieces, free_zones):
            return None
        placed = []
        for piece in pieces:
            piece = replace(piece, id=self._next_id(piece.category))
            self.furniture.append(piece)
            self._bodies.append(_footprint(piece))
            placed.append(piece)
        self._free_zones.extend(free_zones)
        return placed

    def place_group(self, propose: Callable[[], tuple[list[SceneObject], list[Polygon]]],
                    tries: int = 25) -> list[SceneObject] | None:
        """Draw proposals until one fits (or give up after ``tries``)."""
        for _ in range(tries):
            placed = self.add_group(*propose())
            if placed is not None:
                return placed
        return None

    def against_wall(self, wall: _Wall, size: Sequence[float], along: float | None = None,
                     offset: float = 0.0) -> tuple[Vec2, float]:
        """Pose of a piece with its back to ``wall`` (random position along it if None)."""
        if along is None:
            low, high = 0.5 * size[1] + 0.05, wall.length - 0.5 * size[1] - 0.05
            along = _uniform(self.rng, low, max(low, high))
        return wall.pose(along, 0.5 * size[0] + WALL_GAP + offset)

    def random_wall(self, exclude: Sequence[_Wall] = ()) -> _Wall:
        choices = [w for w in self.walls if w not in exclude]
        return choices[int(self.rng.integers(len(choices)))]

    def pieces(self, category: str) -> list[SceneObject]:
        return [f for f in self.furniture if f.category == category]

    def first(self, category: str) -> SceneObject | None:
        found = self.pieces(category)
        return found[0] if found else None

    def _next_id(self, category: str) -> str:
        self._ids[category] += 1
        return f"{category}_{self._ids[category] - 1}"

    # -- people ------------------------------------------------------------------------
    def _occupant(self, key: tuple[str, str], make: Callable[[str], Occupant]) -> Occupant:
        if key not in self._occupants:
            hand = "left" if self.rng.random() < LEFT_HANDED_RATE else "right"
            self._occupants[key] = make(hand)
        return self._occupants[key]

    def sitter(self, seat: SceneObject) -> Occupant:
        """The person sitting on ``seat``.

        On a sofa they take one of its 2-3 places: the end on their hand side if the
        layout says ``sofa_place="hand_end"``, else a random one (drawn once per room).
        """
        def make(hand: str) -> Occupant:
            surface = seat.seats[0]
            lateral = 0.0
            if seat.category == "sofa":
                width = max(abs(to_local(seat.position, seat.yaw, p)[1])
                            for p in surface.polygon) * 2
                places = 3 if width > 1.5 else 2
                if self.layout.get("sofa_place") == "hand_end":
                    k = places - 1 if hand == "left" else 0
                else:
                    k = int(self.rng.integers(places))
                lateral = (k + 0.5) / places * width - 0.5 * width
            xy = offset(surface.centroid, seat.yaw, 0.0, lateral)
            return Occupant((*xy, surface.height), seat.yaw, "sitting", seat.id, hand)
        return self._occupant((seat.id, "sitting"), make)

    def bed_sitter(self, bed: SceneObject) -> Occupant:
        """The person sitting up against the pillows (one side of a double bed)."""
        def make(hand: str) -> Occupant:
            lateral = 0.0 if bed.size[1] < 1.2 else float(self.rng.choice((-0.25, 0.25)))
            xy = offset(bed.position[:2], bed.yaw, -0.5 * bed.size[0] + 0.55,
                        lateral * bed.size[1])
            return Occupant((*xy, bed.size[2]), bed.yaw, "sitting", bed.id, hand)
        return self._occupant((bed.id, "head"), make)

    def stander(self, piece: SceneObject) -> Occupant:
        """The person standing 0.35 m in front of the middle of ``piece``, facing it."""
        def make(hand: str) -> Occupant:
            xy = offset(piece.position[:2], piece.yaw, 0.5 * piece.size[0] + 0.35, 0.0)
            return Occupant((*xy, 0.0), wrap_angle(piece.yaw + math.pi), "standing",
                            piece.id, hand)
        return self._occupant((piece.id, "standing"), make)

    # -- small objects -----------------------------------------------------------------
    def put(self, item: str, support: SceneObject, xy: Vec2, *, face: Vec2 | None = None,
            yaw: float | None = None, level: int | None = None, size: Vec3 | None = None,
            tries: int = 6, jitter: float = 0.04) -> SceneObject | None:
        """Rest a small object on ``support`` at ``xy``, or at a spot nearby.

        The object faces the point ``face`` (its +x toward it) or takes ``yaw``; ``level``
        picks the support surface (default: the one containing ``xy``, else the first).
        When the spot is off the surface or taken, later tries drift toward the surface
        centre (10 % of the way per try) with ``jitter`` metres of noise.
        """
        if len(self.objects) >= MAX_OBJECTS:
            return None
        kind = _ITEMS[item]
        if size is None:
            scale = _uniform(self.rng, 0.9, 1.1)
            size = (kind.size[0] * scale, kind.size[1] * scale, kind.size[2] * scale)
        index = self._surface_at(support, xy) if level is None else level
        surface = support.support_surfaces[index]
        if size[2] > self._headroom(support, index):
            return None
        middle = surface.centroid
        for attempt in range(tries):
            spot = xy
            if attempt:
                pull = min(1.0, 0.1 * attempt)
                spot = (xy[0] + pull * (middle[0] - xy[0]) + _uniform(self.rng, -jitter, jitter),
                        xy[1] + pull * (middle[1] - xy[1]) + _uniform(self.rng, -jitter, jitter))
            angle = _yaw_towards(spot, face) if face is not None else float(yaw or 0.0)
            footprint = _outline(spot, size[:2], angle, kind.shape)
            if not all(contains(surface.polygon, corner) for corner in footprint):
                continue
            if self._claim((support.id, index), footprint):
                return self._add_object(kind, item, spot, surface.height, angle, size,
                                        support.id)
        return None

    def put_on_floor(self, item: str, xy: Vec2, *, face: Vec2,
                     tries: int = 6, jitter: float = 0.05) -> SceneObject | None:
        """Stand a small object on the floor, clear of furniture and the walls."""
        if len(self.objects) >= MAX_OBJECTS:
            return None
        kind = _ITEMS[item]
        scale = _uniform(self.rng, 0.9, 1.1)
        size = (kind.size[0] * scale, kind.size[1] * scale, kind.size[2] * scale)
        for attempt in range(tries):
            spot = xy if attempt == 0 else (xy[0] + _uniform(self.rng, -jitter, jitter),
                                            xy[1] + _uniform(self.rng, -jitter, jitter))
            angle = _yaw_towards(spot, face)
            footprint = _outline(spot, size[:2], angle, kind.shape)
            if (self._inside(footprint, WALL_GAP)
                    and all(separated(footprint, b, 0.02) for b in self._bodies)
                    and self._claim((None, 0), footprint)):
                return self._add_object(kind, item, spot, 0.0, angle, size, None)
        return None

    @staticmethod
    def _surface_at(support: SceneObject, xy: Vec2) -> int:
        for k, surface in enumerate(support.support_surfaces):
            if contains(surface.polygon, xy):
                return k
        return 0

    @staticmethod
    def _headroom(support: SceneObject, index: int) -> float:
        """Free height above a surface: up to the next board of the same piece (shelves)."""
        height = support.support_surfaces[index].height
        polygon = support.support_surfaces[index].polygon
        above = [s.height - height for s in support.support_surfaces
                 if s.height > height and not separated(s.polygon, polygon, TOUCHING)]
        return min(above, default=math.inf) - 0.02

    def _claim(self, key: tuple[str | None, int], footprint: Polygon) -> bool:
        taken = self._spots.setdefault(key, [])
        if all(separated(footprint, other, OBJECT_GAP) for other in taken):
            taken.append(footprint)
            return True
        return False

    def _add_object(self, kind: _Item, item: str, xy: Vec2, bottom: float, yaw: float,
                    size: Vec3, support: str | None) -> SceneObject:
        obj = SceneObject(id=self._next_id(kind.category), category=kind.category,
                          position=(xy[0], xy[1], bottom + 0.5 * size[2]), yaw=yaw, size=size,
                          support=support, shape=kind.shape, source_type=item)
        self.objects.append(obj)
        return obj

    def to_scene(self, scene_id: str) -> Scene:
        extent = ((0.0, 0.0), (self.width, 0.0), (self.width, self.depth), (0.0, self.depth))
        return Scene(id=scene_id, room_type=self.room_type, extent=extent,
                     furniture=tuple(self.furniture), objects=tuple(self.objects))

    @property
    def occupants(self) -> tuple[Occupant, ...]:
        return tuple(self._occupants.values())


# -- spots relative to furniture -------------------------------------------------------------
def _near_edge(piece: SceneObject, toward: Vec2, inset: float) -> Vec2:
    """The point of ``piece``'s top nearest to ``toward``, ``inset`` metres inside the edge."""
    if piece.shape == "cylinder":
        radius = 0.5 * min(piece.size[0], piece.size[1]) - inset
        angle = _yaw_towards(piece.position[:2], toward)
        return offset(piece.position[:2], angle, radius, 0.0)
    lx, ly = to_local(piece.position, piece.yaw, toward)
    hx, hy = 0.5 * piece.size[0] - inset, 0.5 * piece.size[1] - inset
    return offset(piece.position[:2], piece.yaw, min(max(lx, -hx), hx), min(max(ly, -hy), hy))


def _toward(source: Vec2, target: Vec2, distance: float) -> Vec2:
    """``source`` moved ``distance`` toward ``target``."""
    return offset(source, _yaw_towards(source, target), distance, 0.0)


def _nearest(pieces: Sequence[SceneObject], xy: Vec2) -> SceneObject | None:
    return min(pieces, key=lambda p: math.dist(p.position[:2], xy), default=None)


def _count(rng: np.random.Generator, span: tuple[int, int]) -> int:
    return int(rng.integers(span[0], span[1] + 1))


# -- furnishing rules ------------------------------------------------------------------------
def _place_shelves(room: _Room, count: int, exclude: Sequence[_Wall] = ()) -> None:
    """Shelves with 4-5 boards against free walls, a standing zone in front."""
    for _ in range(count):
        def propose() -> tuple[list[SceneObject], list[Polygon]]:
            rng = room.rng
            size = (_uniform(rng, 0.3, 0.4), _uniform(rng, 0.7, 1.2), _uniform(rng, 1.5, 2.0))
            center, yaw = room.against_wall(room.random_wall(exclude), size)
            shelf = _shelf(center, yaw, size, levels=int(rng.integers(4, 6)))
            return [shelf], [_local_rect(shelf, 0.5 * size[0], 0.5 * size[0] + 0.5,
                                         -0.5 * size[1], 0.5 * size[1])]
        room.place_group(propose)


def _place_against_wall(room: _Room, category: str, size_ranges: Sequence[tuple[float, float]],
                        front_zone: float) -> None:
    """A box with a top (cabinet, dresser) against a random wall, a free zone in front."""
    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        size = tuple(_uniform(room.rng, *span) for span in size_ranges)
        center, yaw = room.against_wall(room.random_wall(), size)
        piece = _table(category, center, yaw, size)
        zone = _local_rect(piece, 0.5 * size[0], 0.5 * size[0] + front_zone,
                           -0.5 * size[1], 0.5 * size[1])
        return [piece], [zone]
    room.place_group(propose)


def _place_desk_station(room: _Room) -> None:
    """A desk against a wall, a chair in front facing it, free space behind the chair."""
    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        rng = room.rng
        size = (_uniform(rng, 0.6, 0.8), _uniform(rng, 1.1, 1.6), _uniform(rng, 0.72, 0.76))
        center, yaw = room.against_wall(room.random_wall(), size)
        desk = _table("desk", center, yaw, size)
        chair_xy = offset(center, yaw, 0.5 * size[0] + _uniform(rng, 0.34, 0.45),
                          _uniform(rng, -0.15, 0.15))
        chair = _chair(chair_xy, wrap_angle(yaw + math.pi + _uniform(rng, -0.25, 0.25)), rng)
        zone = _local_rect(desk, 0.5 * size[0], 0.5 * size[0] + 1.1, -0.5 * size[1],
                           0.5 * size[1])
        return [desk, chair], [zone]
    placed = room.place_group(propose)
    if placed:
        room.stations.append((placed[0], placed[1]))


def _place_armchair_corner(room: _Room) -> None:
    """A reading armchair facing into the room from near a wall, a side table beside it."""
    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        rng = room.rng
        size = (_uniform(rng, 0.8, 0.9), _uniform(rng, 0.8, 0.95), _uniform(rng, 0.85, 0.95))
        center, yaw = room.against_wall(room.random_wall(), size, offset=0.1)
        yaw = wrap_angle(yaw + _uniform(rng, -0.4, 0.4))
        armchair = _seating("armchair", center, yaw, size, _uniform(rng, 0.42, 0.48), back=0.2,
                            arm=0.15, arm_height=_uniform(rng, 0.58, 0.65))
        side = float(rng.choice((-1.0, 1.0)))
        table_size = (0.5, 0.5, _uniform(rng, 0.5, 0.6))
        table = _table("side_table", offset(center, yaw, -0.1, side * (0.5 * size[1] + 0.32)),
                       yaw, table_size)
        zone = _local_rect(armchair, 0.5 * size[0], 0.5 * size[0] + 0.5, -0.5 * size[1],
                           0.5 * size[1])
        return [armchair, table], [zone]
    room.place_group(propose)


def _furnish_living_room(room: _Room, layout: dict[str, Any]) -> None:
    """TV stand on a short wall, sofa facing it at the persona's distance, coffee table."""
    rng = room.rng
    tv_wall = room.walls[int(rng.integers(2)) * 2 + (1 if room.width >= room.depth else 0)]
    length = room.depth if tv_wall.length == room.width else room.width
    stand_size = (_uniform(rng, 0.4, 0.5), min(_uniform(rng, 1.2, 1.8), tv_wall.length - 1.0),
                  _uniform(rng, 0.45, 0.6))
    sofa_size = (_uniform(rng, 0.85, 0.95), min(_uniform(rng, 1.8, 2.3), tv_wall.length - 1.3),
                 _uniform(rng, 0.8, 0.9))
    table_size = (_uniform(rng, 0.5, 0.65), min(_uniform(rng, 0.9, 1.3), sofa_size[1] - 0.3),
                  _uniform(rng, 0.4, 0.46))
    gap = _uniform(rng, 0.35, 0.5)
    nearest = 0.5 * sofa_size[0] + gap + table_size[0] + 0.3 + 0.5 * stand_size[0]
    farthest = length - 2 * WALL_GAP - 0.5 * stand_size[0] - 0.5 * sofa_size[0]
    distance = min(max(_uniform(rng, *layout["tv_distance"]), nearest), farthest)

    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        slack = 0.5 * tv_wall.length - 0.5 * sofa_size[1] - 0.6
        along = 0.5 * tv_wall.length + _uniform(rng, -1.0, 1.0) * max(0.0, min(0.4, slack))
        stand_xy, yaw = room.against_wall(tv_wall, stand_size, along)
        sofa_xy = offset(stand_xy, yaw, distance, 0.0)
        sofa_yaw = wrap_angle(yaw + math.pi)
        sofa = _seating("sofa", sofa_xy, sofa_yaw, sofa_size, _uniform(rng, 0.42, 0.48),
                        back=0.22, arm=0.18, arm_height=_uniform(rng, 0.58, 0.66))
        table_xy = offset(sofa_xy, sofa_yaw, 0.5 * sofa_size[0] + gap + 0.5 * table_size[0], 0)
        return [_table("tv_stand", stand_xy, yaw, stand_size), sofa,
                _table("coffee_table", table_xy, yaw, table_size)], []

    placed = room.place_group(propose)
    if placed is None:
        return
    sofa = placed[1]
    for side in rng.permutation([-1.0, 1.0])[:_count(rng, layout["side_tables"])]:
        size = (_uniform(rng, 0.4, 0.5), _uniform(rng, 0.4, 0.5), _uniform(rng, 0.5, 0.6))
        xy = offset(sofa.position[:2], sofa.yaw, -0.5 * sofa.size[0] + 0.5 * size[0] + 0.05,
                    side * (0.5 * sofa.size[1] + 0.06 + 0.5 * size[1]))
        shape = "cylinder" if rng.random() < 0.5 else "box"
        room.add_group([_table("side_table", xy, sofa.yaw, size, shape)])
    if rng.random() < layout["armchair"]:
        _place_living_armchair(room, placed[2])
    if rng.random() < layout["reading_corner"]:
        _place_armchair_corner(room)
    _place_shelves(room, _count(rng, layout["shelves"]), exclude=[tv_wall])


def _place_living_armchair(room: _Room, coffee_table: SceneObject) -> None:
    """An armchair beside the coffee table, facing it (turned a little toward the tv)."""
    rng = room.rng
    size = (_uniform(rng, 0.8, 0.9), _uniform(rng, 0.8, 0.95), _uniform(rng, 0.85, 0.95))
    for side in rng.permutation([-1.0, 1.0]):
        xy = offset(coffee_table.position[:2], coffee_table.yaw, 0.0,
                    side * (0.5 * coffee_table.size[1] + 0.45 + 0.5 * size[0]))
        yaw = wrap_angle(_yaw_towards(xy, coffee_table.position[:2])
                         - side * _uniform(rng, 0.0, 0.5))
        armchair = _seating("armchair", xy, yaw, size, _uniform(rng, 0.42, 0.48), back=0.2,
                            arm=0.15, arm_height=_uniform(rng, 0.58, 0.65))
        if room.add_group([armchair]):
            return


def _furnish_office(room: _Room, layout: dict[str, Any]) -> None:
    for _ in range(_count(room.rng, layout["desks"])):
        _place_desk_station(room)
    _place_shelves(room, _count(room.rng, layout["shelves"]))
    _place_against_wall(room, "cabinet", ((0.45, 0.6), (0.4, 0.8), (0.6, 0.75)), 0.5)
    if room.rng.random() < layout["reading_corner"]:
        _place_armchair_corner(room)


def _furnish_kitchen(room: _Room, layout: dict[str, Any]) -> None:
    """Counter run (fridge, counters, stove, sink) on a long wall, dining table, shelf."""
    rng = room.rng
    run_wall = room.walls[int(rng.integers(2)) * 2 + (0 if room.width >= room.depth else 1)]
    room.add_group(*_counter_run(room, run_wall))
    _place_dining_table(room, _count(rng, layout["chairs"]))
    _place_shelves(room, _count(rng, layout["shelves"]), exclude=[run_wall])


def _counter_run(room: _Room, wall: _Wall) -> tuple[list[SceneObject], list[Polygon]]:
    """Modules side by side from one corner: fridge, counter, stove/sink, counter, ..."""
    rng = room.rng
    height = _uniform(rng, 0.88, 0.92)
    fridge = ("fridge", _uniform(rng, 0.65, 0.8))
    first, second = ("stove", 0.6), ("sink", _uniform(rng, 1.0, 1.2))
    if rng.random() < 0.5:
        first, second = second, first
    modules = [fridge, ("counter", _uniform(rng, 0.4, 0.8)), first,
               ("counter", _uniform(rng, 0.5, 1.0)), second]
    available = wall.length - 2 * WALL_GAP
    overflow = sum(w for _, w in modules) - available
    if overflow > 0:  # shrink the two counters, never below 0.3 m (rooms leave room for it)
        modules[1] = ("counter", max(0.3, modules[1][1] - overflow / 2))
        modules[3] = ("counter", max(0.3, modules[3][1] - overflow / 2))
    rest = available - sum(w for _, w in modules)
    if rest >= 0.4:
        modules.append(("counter", min(rest, _uniform(rng, 0.6, 1.6))))
    if rng.random() < 0.5:
        modules.reverse()
    pieces, along = [], WALL_GAP
    for kind, module_width in modules:
        depth = 0.7 if kind == "fridge" else 0.6
        size = (depth, module_width, _uniform(rng, 1.75, 1.9) if kind == "fridge" else height)
        center, yaw = room.against_wall(wall, size, along + 0.5 * module_width)
        if kind == "sink":
            pieces.append(_sink(center, yaw, size, basin=_uniform(rng, 0.45, 0.55)))
        else:
            pieces.append(_table(kind, center, yaw, size))
        along += module_width
    zone_center, yaw = wall.pose(WALL_GAP + 0.5 * (along - WALL_GAP), 0.7 + WALL_GAP + 0.45)
    return pieces, [rect(zone_center, (0.9, along - WALL_GAP), yaw)]


def _place_dining_table(room: _Room, chairs: int) -> None:
    """A rectangular or round table somewhere free, with the chairs that fit around it."""
    rng = room.rng
    for _ in range(60):
        if rng.random() < 0.35:
            diameter = _uniform(rng, 0.9, 1.1)
            size, shape = (diameter, diameter, _uniform(rng, 0.72, 0.76)), "cylinder"
        else:
            size = (_uniform(rng, 0.8, 0.9), _uniform(rng, 1.1, 1.6), _uniform(rng, 0.72, 0.76))
            shape = "box"
        xy = (_uniform(rng, 0.5, room.width - 0.5), _uniform(rng, 0.5, room.depth - 0.5))
        table = _table("dining_table", xy, 0.5 * math.pi * int(rng.integers(2)), size, shape)
        if not room.fits([table]):
            continue
        seated = []
        for slot_xy in _dining_slots(table, rng):
            chair = _chair(slot_xy, _yaw_towards(slot_xy, xy), rng)
            if len(seated) < chairs and room.fits([table, *seated, chair]):
                seated.append(chair)
        if seated:
            room.add_group([table, *seated])
            return


def _dining_slots(table: SceneObject, rng: np.random.Generator) -> list[Vec2]:
    """Chair centres around a table, 0.32 m outside its edge, in random order."""
    if table.shape == "cylinder":
        radius = 0.5 * table.size[0] + 0.32
        start = _uniform(rng, 0.0, 2 * math.pi)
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


def _furnish_bedroom(room: _Room, layout: dict[str, Any]) -> None:
    """Bed with headboard and nightstands, dresser, optional desk, tv stand, shelf."""
    rng = room.rng
    bed = _place_bed(room)
    if bed is not None:
        _place_nightstands(room, bed, _count(rng, layout["nightstands"]))
        if rng.random() < layout["tv"]:
            _place_tv_facing_bed(room, bed)
    _place_against_wall(room, "dresser", ((0.45, 0.55), (0.8, 1.4), (0.75, 0.9)), 0.6)
    if rng.random() < layout["desk"]:
        _place_desk_station(room)
    _place_shelves(room, _count(rng, layout["shelves"]))


def _place_bed(room: _Room) -> SceneObject | None:
    """Headboard against a wall, the bed in front of it, a free zone past its foot."""
    def propose() -> tuple[list[SceneObject], list[Polygon]]:
        rng = room.rng
        width = _uniform(rng, 0.9, 1.0) if rng.random() < 0.35 else _uniform(rng, 1.4, 1.8)
        longest = max(w.length for w in room.walls)
        short_walls = [w for w in room.walls if w.length < longest]
        # bed_across: head on a long wall, so the bed (and a tv past its foot) spans the room
        wall = room.random_wall(short_walls if room.layout["bed_across"] else ())
        head_size = (0.06, width + 0.04, _uniform(rng, 0.9, 1.1))
        head_xy, yaw = room.against_wall(wall, head_size)
        size = (_uniform(rng, 1.95, 2.1), width, _uniform(rng, 0.45, 0.5))
        bed = _bed(offset(head_xy, yaw, 0.03 + 0.5 * size[0], 0.0), yaw, size)
        foot = _local_rect(bed, 0.5 * size[0], 0.5 * size[0] + 0.6, -0.5 * width, 0.5 * width)
        return [_plain("headboard", head_xy, yaw, head_size), bed], [foot]
    placed = room.place_group(propose)
    return placed[1] if placed else None


def _place_nightstands(room: _Room, bed: SceneObject, count: int) -> None:
    """Up to ``count`` nightstands beside the bed head (a side against a wall is skipped)."""
    rng = room.rng
    placed = 0
    for side in rng.permutation([-1.0, 1.0]):
        size = (_uniform(rng, 0.38, 0.45), _uniform(rng, 0.4, 0.5), _uniform(rng, 0.5, 0.6))
        xy = offset(bed.position[:2], bed.yaw, -0.5 * bed.size[0] - 0.03 + 0.5 * size[0],
                    side * (0.5 * bed.size[1] + 0.08 + 0.5 * size[1]))
        if placed < count and room.add_group([_table("nightstand", xy, bed.yaw, size)]):
            placed += 1


def _place_tv_facing_bed(room: _Room, bed: SceneObject) -> None:
    """A tv stand against the wall the bed's foot points at, if there is space."""
    wall = next(w for w in room.walls
                if w.inward[0] * math.cos(bed.yaw) + w.inward[1] * math.sin(bed.yaw) < -0.9)
    rng = room.rng
    size = (_uniform(rng, 0.4, 0.5), _uniform(rng, 1.0, 1.5), _uniform(rng, 0.5, 0.7))
    foot = offset(bed.position[:2], bed.yaw, 0.5 * bed.size[0], 0.0)
    along = ((foot[0] - wall.start[0]) * wall.direction[0]
             + (foot[1] - wall.start[1]) * wall.direction[1])
    center, yaw = room.against_wall(wall, size, along)
    room.add_group([_table("tv_stand", center, yaw, size)])


# -- arranging rules (small objects) ---------------------------------------------------------
def _tv_for_viewers(room: _Room) -> None:
    """The TV stands on the tv stand, its screen toward the sofa centre or the bed head."""
    stand = room.first("tv_stand")
    sofa, bed = room.first("sofa"), room.first("bed")
    if stand is None or (sofa is None and bed is None):
        return
    viewer = sofa.seats[0].centroid if sofa is not None else room.bed_sitter(bed).xy
    width = min(_uniform(room.rng, 0.8, 1.4), stand.size[1] - 0.25)
    size = (0.22, width, 0.58 * width)
    spot = offset(stand.position[:2], stand.yaw, 0.5 * size[0] - 0.5 * stand.size[0] + 0.04, 0)
    room.put("tv", stand, spot, face=viewer, size=size, jitter=0.02)


def _remote(room: _Room, spot: str) -> None:
    """The remote: on the sofa arm on the sitter's hand side, in front of them, or by the tv."""
    sofa = room.first("sofa")
    if sofa is None:
        return
    sitter = room.sitter(sofa)
    if spot == "arm":  # lying along the arm, its front toward the sitter's side
        level = 1 if sitter.hand_side > 0 else 2
        xy = offset(sofa.support_surfaces[level].centroid, sofa.yaw, 0.15, 0.0)
        toward = offset(sofa.position[:2], sofa.yaw, to_local(sofa.position, sofa.yaw, xy)[0],
                        to_local(sofa.position, sofa.yaw, sitter.xy)[1])
        room.put("remote", sofa, xy, face=toward, level=level, jitter=0.02)
    elif spot == "coffee_table" and (table := room.first("coffee_table")) is not None:
        xy = offset(_near_edge(table, sitter.xy, 0.12), sitter.yaw, 0.0, 0.25 * sitter.hand_side)
        room.put("remote", table, xy, face=sitter.xy)
    elif spot == "tv_stand" and (stand := room.first("tv_stand")) is not None:
        xy = offset(stand.position[:2], stand.yaw, 0.05, 0.5 * stand.size[1] - 0.15)
        room.put("remote", stand, xy, face=sitter.xy)


def _sofa_cushions(room: _Room, count: tuple[int, int], spread: bool) -> None:
    """Cushions leaning on the backrest: in the corners, or spread evenly along it."""
    sofa = room.first("sofa")
    if sofa is None:
        return
    n = _count(room.rng, count)
    seat = sofa.seats[0]
    half = max(abs(to_local(sofa.position, sofa.yaw, p)[1]) for p in seat.polygon) - 0.24
    back = -0.5 * sofa.size[0] + 0.22 + 0.09
    if spread:
        laterals = [(k + 0.5) / n * 2 * half - half for k in range(n)]
    else:
        laterals = [half, -half, 0.45 * half, -0.45 * half][:n]
    for lateral in laterals:
        xy = offset(sofa.position[:2], sofa.yaw, back, lateral)
        room.put("cushion", sofa, xy, yaw=sofa.yaw, level=0, jitter=0.02)


def _seat_cushion(room: _Room, seat_category: str) -> None:
    """One cushion against the backrest of an armchair."""
    chair = room.first(seat_category)
    if chair is not None:
        xy = offset(chair.position[:2], chair.yaw, -0.5 * chair.size[0] + 0.29, 0.0)
        room.put("cushion", chair, xy, yaw=chair.yaw, level=0, jitter=0.02)


def _snacks_in_front(room: _Room, items: Sequence[str]) -> None:
    """Snack and drink on the coffee table within reach of the sofa sitter."""
    sofa, table = room.first("sofa"), room.first("coffee_table")
    if sofa is None or table is None:
        return
    sitter = room.sitter(sofa)
    edge = _near_edge(table, sitter.xy, 0.14)
    for k, item in enumerate(items):  # side by side at the near edge, toward the middle
        room.put(item, table, _toward(edge, table.position[:2], 0.22 * k), face=sitter.xy)


def _floor_lamp_beside(room: _Room, seat_category: str) -> None:
    """A floor lamp beside the seat, a little behind it (or past a side table)."""
    seat = room.first(seat_category)
    if seat is None:
        return
    sitter = room.sitter(seat)
    sides = (-1.0, 1.0) if room.rng.random() < 0.5 else (1.0, -1.0)
    for forward, beyond in ((-0.25, 0.25), (0.1, 0.25), (-0.25, 0.8)):
        for side in sides:
            xy = offset(seat.position[:2], seat.yaw, forward * seat.size[0],
                        side * (0.5 * seat.size[1] + beyond))
            if room.put_on_floor("floor_lamp", xy, face=sitter.xy, tries=3):
                return


def _reading_corner(room: _Room, books: tuple[int, int]) -> None:
    """A mug at the near edge of the side table nearest the armchair (or sofa), books behind."""
    seat = room.first("armchair") or room.first("sofa")
    tables = room.pieces("side_table")
    if seat is None or not tables:
        return
    sitter = room.sitter(seat)
    table = _nearest(tables, seat.position[:2])
    edge = _near_edge(table, sitter.xy, 0.08)
    room.put("mug", table, offset(edge, sitter.yaw, 0.0, 0.0), face=sitter.xy)
    for k in range(_count(room.rng, books)):
        spot = _toward(table.position[:2], sitter.xy, 0.05 - 0.12 * k)
        room.put("book", table, spot, face=sitter.xy, tries=8, jitter=0.03)


def _shelf_display(room: _Room, books: tuple[int, int], decorations: tuple[int, int],
                   stored: Sequence[str] = ()) -> None:
    """Rows of upright books, decorations and ``stored`` items on the shelves' boards."""
    rng = room.rng
    for shelf in room.pieces("shelf"):
        boards = list(range(len(shelf.support_surfaces) - 1))
        row_board = boards[int(rng.integers(len(boards)))]
        start = -0.5 * shelf.size[1] + 0.06 + _uniform(rng, 0.0, 0.1)
        for k in range(_count(rng, books)):
            xy = offset(shelf.position[:2], shelf.yaw, 0.0, start + 0.045 * k)
            room.put("book_upright", shelf, xy, yaw=shelf.yaw, level=row_board, tries=1)
        extras = [*stored, *rng.choice(_DECORATIONS, _count(rng, decorations))]
        for item in extras:
            level = boards[int(rng.integers(len(boards)))]
            xy = offset(shelf.position[:2], shelf.yaw, 0.0,
                        _uniform(rng, -0.35, 0.35) * shelf.size[1])
            room.put(str(item), shelf, xy, yaw=shelf.yaw, level=level, tries=8, jitter=0.15)


def _decorate(room: _Room, categories: Sequence[str], count: tuple[int, int]) -> None:
    """Decorations on the tops of the given furniture, facing into the room."""
    pieces = [p for c in categories for p in room.pieces(c)]
    if not pieces:
        return
    for _ in range(_count(room.rng, count)):
        piece = pieces[int(room.rng.integers(len(pieces)))]
        _put_somewhere(room, str(room.rng.choice(_DECORATIONS)), piece, 0)


def _put_somewhere(room: _Room, item: str, piece: SceneObject, level: int) -> None:
    """On a random free spot of the surface, facing the way the furniture faces."""
    surface = piece.support_surfaces[level]
    local = [to_local(piece.position, piece.yaw, p) for p in surface.polygon]
    margin = 0.5 * max(_ITEMS[item].size[:2])
    x0, x1 = min(p[0] for p in local) + margin, max(p[0] for p in local) - margin
    y0, y1 = min(p[1] for p in local) + margin, max(p[1] for p in local) - margin
    if x0 > x1 or y0 > y1:
        return
    for _ in range(10):
        xy = offset(piece.position[:2], piece.yaw, _uniform(room.rng, x0, x1),
                    _uniform(room.rng, y0, y1))
        if room.put(item, piece, xy, yaw=piece.yaw, level=level, tries=1):
            return


def _coffee_table_party(room: _Room) -> None:
    """A dish in front of every sofa place and the armchair; food and a vase in the centre."""
    sofa, table = room.first("sofa"), room.first("coffee_table")
    if sofa is None or table is None:
        return
    guests = [offset(sofa.seats[0].centroid, sofa.yaw, 0.0, s * 0.3 * sofa.size[1])
              for s in (-1, 0, 1)]
    guests += [a.seats[0].centroid for a in room.pieces("armchair")]
    for guest in guests:
        item = "plate" if room.rng.random() < 0.5 else "bowl"
        room.put(item, table, _near_edge(table, guest, 0.15), face=guest)
    for item, lateral in (("snack", -0.12), ("vase", 0.18)):
        xy = offset(table.position[:2], table.yaw, 0.0, lateral)
        room.put(item, table, xy, yaw=table.yaw, tries=6, jitter=0.04)


def _laptop_on_coffee_table(room: _Room) -> None:
    """Laptop in front of the sofa sitter, phone on the other side, mug at hand."""
    sofa, table = room.first("sofa"), room.first("coffee_table")
    if sofa is None or table is None:
        return
    sitter = room.sitter(sofa)
    spot = _near_edge(table, sitter.xy, 0.16)
    room.put("laptop", table, spot, face=sitter.xy)
    room.put("mug", table, offset(spot, sitter.yaw, 0.0, sitter.hand_side * 0.3),
             face=sitter.xy)
    room.put("phone", table, offset(spot, sitter.yaw, 0.0, -sitter.hand_side * 0.3),
             face=sitter.xy)


def _phone_on_side_table(room: _Room) -> None:
    """The phone on the side table nearest the sofa sitter."""
    sofa, tables = room.first("sofa"), room.pieces("side_table")
    if sofa is None or not tables:
        return
    sitter = room.sitter(sofa)
    table = _nearest(tables, sitter.xy)
    room.put("phone", table, _toward(table.position[:2], sitter.xy, 0.08), face=sitter.xy)


def _workstations(room: _Room, kit: str, mug: str | None, lamp: float, phone: bool) -> None:
    """At each desk, in front of its chair: the persona's kit, mug, lamp and phone.

    ``kit``: ``"monitors"`` (1-2 monitors at the back, keyboard at the near edge, mouse on
    the hand side), ``"laptop"`` (laptop at the near edge, sometimes a mouse), ``"books"``
    (1-3 books, a pen on the hand side and a laptop half the time). ``mug``: ``"hand"``
    (beside the hand), ``"far"`` (back corner, away from the hand) or None.
    """
    rng = room.rng
    for desk, chair in room.stations:
        user = room.sitter(chair)
        hand = user.hand_side
        edge = _near_edge(desk, user.xy, 0.1)
        if kit == "monitors":
            back = _near_edge(desk, offset(edge, user.yaw, 1.0, 0.0), 0.18)
            laterals = [0.0] if rng.random() < 0.6 else [-0.32, 0.32]
            for lateral in laterals:
                room.put("monitor", desk, offset(back, user.yaw, 0.0, lateral), face=user.xy)
            room.put("keyboard", desk, edge, face=user.xy, jitter=0.02)
            room.put("mouse", desk, offset(edge, user.yaw, 0.0, hand * 0.32), face=user.xy)
        elif kit == "laptop":
            room.put("laptop", desk, offset(edge, user.yaw, 0.06, 0.0), face=user.xy)
            if rng.random() < 0.5:
                room.put("mouse", desk, offset(edge, user.yaw, 0.0, hand * 0.3), face=user.xy)
        else:
            for k in range(_count(rng, (1, 3))):
                xy = offset(edge, user.yaw, 0.1 + 0.04 * k, -hand * (0.2 + 0.19 * k))
                room.put("book", desk, xy, face=user.xy)
            room.put("pen", desk, offset(edge, user.yaw, 0.02, hand * 0.38), face=user.xy)
            if rng.random() < 0.5:
                room.put("laptop", desk, offset(edge, user.yaw, 0.1, hand * 0.15),
                         face=user.xy)
        if mug == "hand":
            room.put("mug", desk, offset(edge, user.yaw, 0.08, hand * 0.5), face=user.xy)
        elif mug == "far":
            room.put("mug", desk, _near_edge(desk, user.point(1.0, -hand * 1.0), 0.1),
                     face=user.xy)
        if rng.random() < lamp:  # light falls from the side of the other hand
            room.put("desk_lamp", desk, _near_edge(desk, user.point(1.0, -hand * 1.0), 0.12),
                     face=user.xy, jitter=0.06)
        if phone:
            room.put("phone", desk, offset(edge, user.yaw, 0.05, -hand * 0.42), face=user.xy)


def _cabinet_top(room: _Room, items: Sequence[str]) -> None:
    for cabinet in room.pieces("cabinet"):
        for item in items:
            _put_somewhere(room, item, cabinet, 0)


def _end_spot(counter: SceneObject, neighbour: SceneObject, forward: float,
              from_end: float) -> Vec2:
    """A spot on ``counter`` at ``forward`` (its frame), ``from_end`` m from the end that
    faces ``neighbour``."""
    side = 1.0 if to_local(counter.position, counter.yaw, neighbour.position[:2])[1] >= 0 else -1.0
    return offset(counter.position[:2], counter.yaw, forward,
                  side * (0.5 * counter.size[1] - from_end))


def _cooking(room: _Room) -> None:
    """Pans on the stove; utensils, vegetables and a bowl on the counter beside it."""
    stove = room.first("stove")
    if stove is None:
        return
    cook = room.stander(stove)
    for lateral in room.rng.permutation([-0.14, 0.14])[:_count(room.rng, (1, 2))]:
        xy = offset(stove.position[:2], stove.yaw, 0.0, float(lateral))
        item = "frying_pan" if room.rng.random() < 0.6 else "pot"
        room.put(item, stove, xy, face=cook.xy, jitter=0.02)
    counter = _nearest(room.pieces("counter"), stove.position[:2])
    if counter is None:
        return
    back, front = -0.5 * counter.size[0] + 0.1, 0.5 * counter.size[0] - 0.16
    room.put("utensil_holder", counter, _end_spot(counter, stove, back, 0.1), face=cook.xy)
    room.put("vegetables", counter, _end_spot(counter, stove, front, 0.16), face=cook.xy)
    room.put("bowl", counter, _end_spot(counter, stove, 0.0, 0.45), face=cook.xy)


def _by_the_sink(room: _Room, dishes: tuple[int, int], tools: Sequence[str]) -> None:
    """Plates in the basin or at the end of the next counter; cups and bowls beside the
    basin; the cleaning things along the back of the left top."""
    sink = room.first("sink")
    if sink is None:
        return
    washer = room.stander(sink)
    counter = _nearest(room.pieces("counter"), sink.position[:2])
    for _ in range(_count(room.rng, dishes)):
        item = str(room.rng.choice(("plate", "bowl", "mug", "glass")))
        if item == "plate" and counter is not None and room.rng.random() < 0.5:
            room.put(item, counter, _end_spot(counter, sink, 0.0, 0.2), face=washer.xy)
            continue
        level = 2 if item == "plate" else int(room.rng.integers(2))
        room.put(item, sink, sink.support_surfaces[level].centroid, face=washer.xy,
                 level=level, jitter=0.05)
    for k, item in enumerate(tools):
        xy = offset(sink.position[:2], sink.yaw, -0.5 * sink.size[0] + 0.09,
                    0.5 * sink.size[1] - 0.07 - 0.11 * k)
        room.put(item, sink, xy, face=washer.xy, level=0, jitter=0.02)


def _table_settings(room: _Room, share: float) -> None:
    """For each dining chair (a ``share`` of them): plate, fork left, knife right, glass."""
    table = room.first("dining_table")
    if table is None:
        return
    for chair in room.pieces("chair"):
        if room.rng.random() >= share:
            continue
        diner = room.sitter(chair)
        plate = _near_edge(table, diner.xy, 0.17)
        room.put("plate", table, plate, face=diner.xy, jitter=0.02)
        room.put("fork", table, offset(plate, diner.yaw, 0.0, 0.19), face=diner.xy)
        room.put("knife", table, offset(plate, diner.yaw, 0.0, -0.19), face=diner.xy)
        room.put("glass", table, offset(plate, diner.yaw, 0.2, -0.2), face=diner.xy)


def _table_centre(room: _Room, items: Sequence[str]) -> None:
    """Shared things in the middle of the dining table, spaced along its long side."""
    table = room.first("dining_table")
    if table is None:
        return
    for item, lateral in zip(items, (0.0, 0.3, -0.3), strict=False):
        xy = offset(table.position[:2], table.yaw, 0.0, lateral)
        room.put(item, table, xy, yaw=table.yaw, tries=6, jitter=0.05)


def _mug_at_one_chair(room: _Room) -> None:
    """Someone had coffee: a mug and the phone in front of one dining chair."""
    table, chairs = room.first("dining_table"), room.pieces("chair")
    if table is None or not chairs:
        return
    diner = room.sitter(chairs[int(room.rng.integers(len(chairs)))])
    spot = _near_edge(table, diner.xy, 0.12)
    room.put("mug", table, offset(spot, diner.yaw, 0.0, diner.hand_side * 0.12), face=diner.xy)
    room.put("phone", table, offset(spot, diner.yaw, 0.0, -diner.hand_side * 0.15),
             face=diner.xy)


def _pillows(room: _Room) -> None:
    """Pillows at the head of the bed: one per sleeping place."""
    bed = room.first("bed")
    if bed is None:
        return
    places = [0.0] if bed.size[1] < 1.2 else [-0.25 * bed.size[1], 0.25 * bed.size[1]]
    for lateral in places:
        xy = offset(bed.position[:2], bed.yaw, -0.5 * bed.size[0] + 0.25, lateral)
        room.put("pillow", bed, xy, yaw=bed.yaw, jitter=0.02)


def _nightstand_kit(room: _Room, items: Sequence[str]) -> None:
    """``items`` on the nightstand on the sleeper's side (the nearest one)."""
    bed, stands = room.first("bed"), room.pieces("nightstand")
    if bed is None or not stands:
        return
    sleeper = room.bed_sitter(bed)
    stand = _nearest(stands, sleeper.xy)
    quarters = sorted((offset(stand.position[:2], stand.yaw, fx * 0.25 * stand.size[0],
                              fy * 0.25 * stand.size[1]) for fx in (-1, 1) for fy in (-1, 1)),
                      key=lambda q: math.dist(q, sleeper.xy))
    for item in items:  # a lamp takes the far quarter, the rest the nearest free ones
        order = quarters[::-1] if item == "desk_lamp" else quarters
        for spot in order:
            if room.put(item, stand, spot, face=sleeper.xy, tries=3, jitter=0.02):
                quarters.remove(spot)
                break


def _shoes_by_bed(room: _Room) -> None:
    """A pair of shoes on the floor where the sleeper gets out of bed."""
    bed = room.first("bed")
    if bed is None:
        return
    sleeper = room.bed_sitter(bed)
    near_side = 1.0 if to_local(bed.position, bed.yaw, sleeper.xy)[1] >= 0 else -1.0
    for side in (near_side, -near_side):  # the other side if a wall or furniture is there
        edge = offset(bed.position[:2], bed.yaw, 0.1, side * (0.5 * bed.size[1] + 0.25))
        pair = [room.put_on_floor("shoe", offset(edge, bed.yaw, shift, 0.0),
                                  face=offset(edge, bed.yaw, 0.0, -side), tries=3)
                for shift in (-0.07, 0.07)]
        if any(pair):
            return


def _dresser_top(room: _Room, items: Sequence[str]) -> None:
    for dresser in room.pieces("dresser"):
        for item in items:
            _put_somewhere(room, item, dresser, 0)


def _top_up_decorations(room: _Room) -> None:
    """Decorations on random free spots until the room holds ``MIN_OBJECTS`` objects."""
    surfaces = [(p, k) for p in room.furniture for k in range(len(p.support_surfaces))
                if not p.seats and p.category not in ("stove", "sink")]
    for _ in range(200):
        if len(room.objects) >= MIN_OBJECTS or not surfaces:
            return
        piece, level = surfaces[int(room.rng.integers(len(surfaces)))]
        _put_somewhere(room, str(room.rng.choice(_DECORATIONS)), piece, level)


# -- personas --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Persona:
    """A way of arranging one room type.

    ``layout`` holds the parameters that the room type's furnishing rule reads (e.g.
    ``tv_distance``: the range of the tv-to-sofa distance, metres); ``rules`` are the
    arranging rules, applied in order to the furnished room.
    """

    name: str
    layout: dict[str, Any]
    rules: tuple[Callable[[_Room], None], ...]


_FURNISH: dict[str, Callable[[_Room, dict[str, Any]], None]] = {
    "living_room": _furnish_living_room,
    "office": _furnish_office,
    "kitchen": _furnish_kitchen,
    "bedroom": _furnish_bedroom,
}

PERSONAS: dict[str, tuple[Persona, ...]] = {
    "living_room": (
        Persona("couch_potato",
                {"tv_distance": (2.9, 3.8), "side_tables": (1, 2), "armchair": 0.3,
                 "reading_corner": 0.0, "shelves": (0, 1), "sofa_place": "hand_end"},
                (_tv_for_viewers, partial(_remote, spot="arm"),
                 partial(_sofa_cushions, count=(2, 3), spread=False),
                 partial(_snacks_in_front, items=("snack", "mug")),
                 partial(_floor_lamp_beside, seat_category="sofa"), _phone_on_side_table,
                 partial(_shelf_display, books=(0, 3), decorations=(1, 2)))),
        Persona("reader",
                {"tv_distance": (2.1, 2.6), "side_tables": (0, 1), "armchair": 0.0,
                 "reading_corner": 1.0, "shelves": (1, 2)},
                (_tv_for_viewers, partial(_remote, spot="tv_stand"),
                 partial(_seat_cushion, seat_category="armchair"),
                 partial(_floor_lamp_beside, seat_category="armchair"),
                 partial(_reading_corner, books=(1, 3)),
                 partial(_sofa_cushions, count=(1, 2), spread=False),
                 partial(_shelf_display, books=(4, 8), decorations=(0, 1)))),
        Persona("host",
                {"tv_distance": (2.4, 3.2), "side_tables": (2, 2), "armchair": 0.6,
                 "reading_corner": 0.0, "shelves": (0, 1)},
                (_tv_for_viewers, partial(_remote, spot="coffee_table"), _coffee_table_party,
                 partial(_sofa_cushions, count=(3, 4), spread=True),
                 partial(_decorate, categories=("side_table", "tv_stand"), count=(1, 3)),
                 partial(_shelf_display, books=(0, 2), decorations=(1, 2)))),
        Persona("home_worker",
                {"tv_distance": (2.2, 3.0), "side_tables": (1, 2), "armchair": 0.3,
                 "reading_corner": 0.0, "shelves": (1, 1)},
                (_tv_for_viewers, _laptop_on_coffee_table, partial(_remote, spot="arm"),
                 partial(_sofa_cushions, count=(1, 2), spread=False),
                 partial(_decorate, categories=("side_table",), count=(1, 1)),
                 partial(_shelf_display, books=(2, 5), decorations=(1, 2)))),
    ),
    "office": (
        Persona("programmer",
                {"desks": (1, 2), "shelves": (1, 1), "reading_corner": 0.0},
                (partial(_workstations, kit="monitors", mug="hand", lamp=0.4, phone=True),
                 partial(_shelf_display, books=(2, 6), decorations=(1, 2)),
                 partial(_cabinet_top, items=("plant",)))),
        Persona("laptop_nomad",
                {"desks": (2, 3), "shelves": (0, 1), "reading_corner": 0.0},
                (partial(_workstations, kit="laptop", mug="far", lamp=0.2, phone=True),
                 partial(_shelf_display, books=(0, 4), decorations=(1, 2)),
                 partial(_cabinet_top, items=("vase", "book")))),
        Persona("writer",
                {"desks": (1, 1), "shelves": (1, 2), "reading_corner": 1.0},
                (partial(_workstations, kit="books", mug="hand", lamp=1.0, phone=False),
                 partial(_floor_lamp_beside, seat_category="armchair"),
                 partial(_reading_corner, books=(1, 2)),
                 partial(_shelf_display, books=(4, 8), decorations=(0, 1)),
                 partial(_cabinet_top, items=("picture_frame",)))),
    ),
    "kitchen": (
        Persona("cook",
                {"chairs": (2, 4), "shelves": (0, 1)},
                (_cooking, partial(_by_the_sink, dishes=(2, 4), tools=("dish_soap",)),
                 partial(_table_centre, items=("fruit_bowl",)),
                 partial(_shelf_display, books=(0, 1), decorations=(0, 1),
                         stored=("pot", "bowl")))),
        Persona("family",
                {"chairs": (3, 4), "shelves": (0, 1)},
                (partial(_table_settings, share=1.0),
                 partial(_table_centre, items=("bread", "fruit_bowl")),
                 partial(_by_the_sink, dishes=(1, 2), tools=("dish_soap", "sponge")),
                 partial(_shelf_display, books=(0, 0), decorations=(1, 2)))),
        Persona("tidy",
                {"chairs": (2, 4), "shelves": (1, 1)},
                (partial(_shelf_display, books=(0, 2), decorations=(0, 1),
                         stored=("plate", "bowl", "glass", "cereal_box", "pot")),
                 partial(_table_centre, items=("fruit_bowl", "vase")), _mug_at_one_chair,
                 partial(_by_the_sink, dishes=(0, 1), tools=("dish_soap", "sponge")))),
    ),
    "bedroom": (
        Persona("sleeper",
                {"nightstands": (1, 2), "desk": 0.3, "tv": 0.0, "shelves": (0, 1),
                 "bed_across": False},
                (_pillows, partial(_nightstand_kit, items=("desk_lamp", "book", "phone", "glass")),
                 _shoes_by_bed, partial(_dresser_top, items=("picture_frame", "vase")),
                 partial(_shelf_display, books=(2, 5), decorations=(0, 1)))),
        Persona("student",
                {"nightstands": (1, 1), "desk": 1.0, "tv": 0.0, "shelves": (1, 1),
                 "bed_across": False},
                (partial(_workstations, kit="books", mug="hand", lamp=0.8, phone=True),
                 _pillows, partial(_nightstand_kit, items=("desk_lamp",)), _shoes_by_bed,
                 partial(_shelf_display, books=(3, 7), decorations=(0, 1)))),
        Persona("tv_in_bed",
                {"nightstands": (1, 2), "desk": 0.2, "tv": 1.0, "shelves": (0, 1),
                 "bed_across": True},
                (_tv_for_viewers, _pillows,
                 partial(_nightstand_kit, items=("remote", "snack", "mug", "phone")),
                 _shoes_by_bed, partial(_dresser_top, items=("plant",)),
                 partial(_shelf_display, books=(1, 3), decorations=(0, 1)))),
    ),
}


# -- entry points ----------------------------------------------------------------------------
def _check_non_negative_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative int, got {value!r}")
    return int(value)


def make_synthetic_room(room_type: str, seed: int = 0, index: int = 0) -> SyntheticRoom:
    """Room number ``index`` of the sequence for ``seed``: furnished, then arranged.

    The generator is ``numpy.random.default_rng([seed, index])``, so a room depends only on
    (seed, index, room_type). The scene is validated before it is returned.
    """
    if room_type not in PERSONAS:
        raise ValueError(f"unknown room type {room_type!r}; valid: {list(ROOM_TYPES)}")
    seed = _check_non_negative_int(seed, "seed")
    index = _check_non_negative_int(index, "index")
    rng = np.random.default_rng([seed, index])
    personas = PERSONAS[room_type]
    persona = personas[int(rng.integers(len(personas)))]
    room = _Room(room_type, persona.layout, rng)
    _FURNISH[room_type](room, persona.layout)
    for rule in persona.rules:
        rule(room)
    _top_up_decorations(room)
    scene = room.to_scene(f"synthetic_{room_type}_{index:03d}").validate()
    return SyntheticRoom(scene=scene, persona=persona.name, occupants=room.occupants)


def make_synthetic_rooms(n_scenes: int, seed: int = 0,
                         room_types: Sequence[str] | None = None) -> list[SyntheticRoom]:
    """``n_scenes`` rooms with their personas and occupants (see :func:`make_synthetic`)."""
    n_scenes = _check_non_negative_int(n_scenes, "n_scenes")
    seed = _check_non_negative_int(seed, "seed")
    if isinstance(room_types, str) or (room_types is not None and not room_types):
        raise ValueError(f"room_types must be a non-empty sequence of {list(ROOM_TYPES)}, "
                         f"got {room_types!r}")
    types = ROOM_TYPES if room_types is None else tuple(room_types)
    unknown = [t for t in types if t not in ROOM_TYPES]
    if unknown:
        raise ValueError(f"unknown room type {unknown[0]!r}; valid: {list(ROOM_TYPES)}")
    return [make_synthetic_room(types[i % len(types)], seed, i) for i in range(n_scenes)]


def make_synthetic(n_scenes: int, seed: int = 0,
                   room_types: Sequence[str] | None = None) -> list[Scene]:
    """``n_scenes`` procedural rooms, cycling through ``room_types`` (default: all four).

    Scene ``i`` has id ``synthetic_<room_type>_<i:03d>`` and depends only on ``seed``, ``i``
    and its room type, so ``make_synthetic(5)[:3] == make_synthetic(3)``. Every scene
    passes :meth:`Scene.validate`.

    Raises:
        ValueError: ``n_scenes`` or ``seed`` is not a non-negative int, or ``room_types``
            is empty, a bare string, or names an unknown type (the message lists the
            valid ones).
    """
    return [room.scene for room in make_synthetic_rooms(n_scenes, seed, room_types)]


__all__ = [
    "MAX_FURNITURE",
    "MAX_OBJECTS",
    "MIN_OBJECTS",
    "OBJECT_CATEGORIES",
    "PERSONAS",
    "ROOM_TYPES",
    "Occupant",
    "Persona",
    "SyntheticRoom",
    "make_synthetic",
    "make_synthetic_room",
    "make_synthetic_rooms",
]
