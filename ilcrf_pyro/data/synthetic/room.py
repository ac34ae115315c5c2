"""A room under construction, and the records a finished room comes with.

:class:`Room` holds the walls, the furniture groups placed so far with their free zones,
the occupants the rules have imagined and the small objects with their users; the layout
and arranging rules work on it, and :meth:`Room.to_scene` freezes it into a
:class:`~ilcrf_pyro.Scene`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ilcrf_pyro.data.synthetic.draws import uniform
from ilcrf_pyro.data.synthetic.frames import outline, piece_footprint, yaw_towards
from ilcrf_pyro.data.synthetic.items import ITEMS, Item
from ilcrf_pyro.geometry import Polygon, Vec2, contains, offset, separated, to_local
from ilcrf_pyro.scene import Scene, SceneObject, Vec3, wrap_angle

ROOM_WIDTH = (3.5, 7.0)
ROOM_DEPTH = (3.0, 6.0)
MIN_OBJECTS, MAX_OBJECTS = 8, 25
MAX_FURNITURE = 12
LEFT_HANDED_RATE = 0.12

WALL_GAP = 0.02       # furniture backs stand this far from the wall
FURNITURE_GAP = 0.05  # minimum distance between footprints of different groups
OBJECT_GAP = 0.005    # minimum distance between small objects
TOUCHING = -1e-6      # "separated" tolerance for pieces that touch by construction


@dataclass(frozen=True)
class Wall:
    """A wall: start corner, unit direction along it (counter-clockwise), inward normal."""

    start: Vec2
    direction: Vec2
    inward: Vec2
    length: float

    def pose(self, along: float, from_wall: float) -> tuple[Vec2, float]:
        """Centre ``along`` the wall and ``from_wall`` into the room, and the yaw facing
        inward."""
        center = (self.start[0] + along * self.direction[0] + from_wall * self.inward[0],
                  self.start[1] + along * self.direction[1] + from_wall * self.inward[1])
        return center, math.atan2(self.inward[1], self.inward[0])


def _walls(width: float, depth: float) -> tuple[Wall, ...]:
    """The four walls of a width x depth room, counter-clockwise from the one on y = 0."""
    return (Wall((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), width),
            Wall((width, 0.0), (0.0, 1.0), (-1.0, 0.0), depth),
            Wall((width, depth), (-1.0, 0.0), (0.0, -1.0), width),
            Wall((0.0, depth), (0.0, -1.0), (1.0, 0.0), depth))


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
    """One generated room: the scene, the persona that arranged it, its imagined people.

    ``users`` is aligned with ``scene.objects``: for each small object, the index into
    ``occupants`` of the person it was arranged for (it faces them), or None for an
    object with no single user (see the package docstring for each rule's choice).
    Occupants and users are ground truth for analysis, never model input.
    """

    scene: Scene
    persona: str
    occupants: tuple[Occupant, ...]
    users: tuple[int | None, ...]


class Room:
    """A room under construction: furniture groups, then small objects, then the Scene."""

    def __init__(self, room_type: str, layout: dict[str, Any], rng: np.random.Generator):
        self.room_type = room_type
        self.layout = layout
        self.rng = rng
        self.width = uniform(rng, *ROOM_WIDTH)
        self.depth = uniform(rng, *ROOM_DEPTH)
        self.walls = _walls(self.width, self.depth)
        self.furniture: list[SceneObject] = []
        self.objects: list[SceneObject] = []
        self._users: list[int | None] = []  # per object, its occupant's index or None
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
        bodies = [piece_footprint(p) for p in pieces]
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
            self._bodies.append(piece_footprint(piece))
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

    def against_wall(self, wall: Wall, size: Sequence[float], along: float | None = None,
                     from_wall: float = 0.0) -> tuple[Vec2, float]:
        """Pose of a piece with its back to ``wall`` (random position along it if None),
        ``from_wall`` metres further into the room than the usual gap."""
        if along is None:
            low, high = 0.5 * size[1] + 0.05, wall.length - 0.5 * size[1] - 0.05
            along = uniform(self.rng, low, max(low, high))
        return wall.pose(along, 0.5 * size[0] + WALL_GAP + from_wall)

    def random_wall(self, exclude: Sequence[Wall] = ()) -> Wall:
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
    def put(self, item: str, support: SceneObject, xy: Vec2, *, user: Occupant | None = None,
            face: Vec2 | None = None, yaw: float | None = None, level: int | None = None,
            size: Vec3 | None = None, tries: int = 6,
            jitter: float = 0.04) -> SceneObject | None:
        """Rest a small object on ``support`` at ``xy``, or at a spot nearby.

        An object put for ``user`` (one of this room's occupants, recorded as its user)
        faces them: its +x points at their position. Otherwise, or where ``face`` is
        given, it faces the point ``face``, else takes ``yaw``. ``level`` picks the support
        surface (default: the one containing ``xy``, else the first). When the spot is off
        the surface or taken, later tries drift toward the surface centre (10 % of the way
        per try) with ``jitter`` metres of noise.
        """
        if len(self.objects) >= MAX_OBJECTS:
            return None
        if face is None and user is not None:
            face = user.xy
        kind = ITEMS[item]
        if size is None:
            scale = uniform(self.rng, 0.9, 1.1)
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
                spot = (xy[0] + pull * (middle[0] - xy[0]) + uniform(self.rng, -jitter, jitter),
                        xy[1] + pull * (middle[1] - xy[1]) + uniform(self.rng, -jitter, jitter))
            angle = yaw_towards(spot, face) if face is not None else float(yaw or 0.0)
            footprint = outline(spot, size[:2], angle, kind.shape)
            if not all(contains(surface.polygon, corner) for corner in footprint):
                continue
            if self._claim((support.id, index), footprint):
                return self._add_object(kind, item, spot, surface.height, angle, size,
                                        support.id, user)
        return None

    def put_on_floor(self, item: str, xy: Vec2, *, user: Occupant | None = None,
                     face: Vec2 | None = None, tries: int = 6,
                     jitter: float = 0.05) -> SceneObject | None:
        """Stand a small object on the floor, clear of furniture and the walls, facing
        ``face`` or else its ``user`` (as in :meth:`put`; one of the two is needed)."""
        if len(self.objects) >= MAX_OBJECTS:
            return None
        if face is None:
            if user is None:
                raise ValueError("put_on_floor needs a user or a point to face")
            face = user.xy
        kind = ITEMS[item]
        scale = uniform(self.rng, 0.9, 1.1)
        size = (kind.size[0] * scale, kind.size[1] * scale, kind.size[2] * scale)
        for attempt in range(tries):
            spot = xy if attempt == 0 else (xy[0] + uniform(self.rng, -jitter, jitter),
                                            xy[1] + uniform(self.rng, -jitter, jitter))
            angle = yaw_towards(spot, face)
            footprint = outline(spot, size[:2], angle, kind.shape)
            if (self._inside(footprint, WALL_GAP)
                    and all(separated(footprint, b, 0.02) for b in self._bodies)
                    and self._claim((None, 0), footprint)):
                return self._add_object(kind, item, spot, 0.0, angle, size, None, user)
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

    def _add_object(self, kind: Item, item: str, xy: Vec2, bottom: float, yaw: float,
                    size: Vec3, support: str | None, user: Occupant | None) -> SceneObject:
        obj = SceneObject(id=self._next_id(kind.category), category=kind.category,
                          position=(xy[0], xy[1], bottom + 0.5 * size[2]), yaw=yaw, size=size,
                          support=support, shape=kind.shape, source_type=item)
        self.objects.append(obj)
        self._users.append(None if user is None else self._occupant_index(user))
        return obj

    def _occupant_index(self, person: Occupant) -> int:
        """``person``'s index in :attr:`occupants` (by identity: one of this room's)."""
        for k, occupant in enumerate(self._occupants.values()):
            if occupant is person:
                return k
        raise ValueError(f"{person!r} is not an occupant of this room")

    def to_scene(self, scene_id: str) -> Scene:
        extent = ((0.0, 0.0), (self.width, 0.0), (self.width, self.depth), (0.0, self.depth))
        return Scene(id=scene_id, room_type=self.room_type, extent=extent,
                     furniture=tuple(self.furniture), objects=tuple(self.objects))

    @property
    def occupants(self) -> tuple[Occupant, ...]:
        return tuple(self._occupants.values())

    @property
    def users(self) -> tuple[int | None, ...]:
        """Per small object (in order), the index of its occupant in :attr:`occupants`."""
        return tuple(self._users)
