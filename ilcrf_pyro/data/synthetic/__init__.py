"""Procedural synthetic rooms: the project's embedded default data (no files needed).

``make_synthetic(n_scenes, seed, room_types)`` builds axis-aligned rectangular rooms
(3.5-7 m x 3-6 m; the floor ``extent`` runs from (0, 0) to (width, depth)) of four types.
It furnishes each room by room rules, then lets one *persona* put the small objects. A
persona is a rule set that stands for one kind of person arranging the room. Every rule
is written in terms of furniture and of the places where a person would be: sitting on
a chair, on a sofa or at the bed head, or standing at the stove or the sink.
:func:`make_synthetic_rooms` also returns those places as :class:`Occupant` records,
with each room's persona and, for each small object, the occupant it was arranged for
(:attr:`SyntheticRoom.users`, see "Users" below). They are ground truth for analysis and
never model input.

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
  for, its *user*. The screens of monitors and laptops face the user, the near edge of a
  keyboard faces the typist, and phones, books, plates and utensils face the person. A
  tv faces the middle of the sofa seat, or the person at the bed head.
- Objects with no single user (on shelves, cushions, pillows, decorations, shared dishes
  in a table's middle) face the way their furniture faces.

Users: ``SyntheticRoom.users[i]`` is the index in ``occupants`` of the user of
``scene.objects[i]``, or None for an object with no single user. A rule records a user
where it aims the object at that person; every such object's yaw is the exact bearing
from the object to the user's position, except the remote lying along a sofa arm, which
faces across the sofa toward the sitter's side (a few degrees off the bearing). By rule:

- The sofa sitter (``couch_potato``, ``home_worker``): the remote, snack, mug, laptop,
  phone and floor lamp put for them. The ``host``'s remote on the coffee table and the
  ``reader``'s remote beside the tv (2 m from its user) face the sofa sitter too.
- The reading corner's sitter (the armchair, else the sofa): its floor lamp, mug, books.
- Each desk's sitter: everything the persona puts on that desk for work (monitors,
  keyboard, mouse, laptop, books, pen, mug, desk lamp, phone).
- The cook at the stove: pans, utensil holder, vegetables and bowl; the person at the
  sink: the dishes in and beside it, the soap and the sponge.
- Each dining chair's diner: their place setting (plate, fork, knife, glass); the
  ``tidy`` persona's mug and phone in front of one chair.
- The person at the bed head: the nightstand kit and a bedroom's tv.
- None: a living room's tv (it faces the middle of the sofa, for whoever sits there;
  the rules aim it before anyone is imagined on the sofa); cushions and pillows;
  everything on shelves, cabinets and dressers; decorations; the shared things in the
  middle of the coffee and dining tables; the ``host``'s dishes, which face the guests'
  places (points in front of every sofa place and armchair, not occupants); and the
  shoes, which face the side of the bed, not the sleeper at its head.

An occupant may have no object (e.g. the reader's sofa sitter when the tv stand has no
room for the remote).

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

The code, by job: :mod:`~.furniture` (the pieces and their surfaces), :mod:`~.items` (the
small objects), :mod:`~.room` (a room under construction: walls, groups, occupants,
``put``), :mod:`~.layouts` (furnishing rules per room type), :mod:`~.rules` (arranging
rules), :mod:`~.personas` (the persona table), with :mod:`~.frames` and :mod:`~.draws`
beneath them; the plane geometry is :mod:`ilcrf_pyro.geometry`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ilcrf_pyro.data.synthetic.items import OBJECT_CATEGORIES
from ilcrf_pyro.data.synthetic.layouts import FURNISH, ROOM_TYPES
from ilcrf_pyro.data.synthetic.personas import PERSONAS, Persona
from ilcrf_pyro.data.synthetic.room import (
    MAX_FURNITURE,
    MAX_OBJECTS,
    MIN_OBJECTS,
    Occupant,
    Room,
    SyntheticRoom,
)
from ilcrf_pyro.data.synthetic.rules import top_up_decorations
from ilcrf_pyro.scene import Scene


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
    room = Room(room_type, persona.layout, rng)
    FURNISH[room_type](room, persona.layout)
    for rule in persona.rules:
        rule(room)
    top_up_decorations(room)
    scene = room.to_scene(f"synthetic_{room_type}_{index:03d}").validate()
    return SyntheticRoom(scene=scene, persona=persona.name, occupants=room.occupants,
                         users=room.users)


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
