"""Furniture pieces: boxes with their support surfaces (top faces) and seats.

``center`` is the footprint centre (x, y), ``yaw`` the way the piece faces and ``size``
(front-to-back, side-to-side, height), metres. A piece's id is its category until
:meth:`~ilcrf_pyro.data.synthetic.room.Room.add_group` numbers it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ilcrf_pyro.data.synthetic.draws import uniform
from ilcrf_pyro.data.synthetic.frames import local_rect, piece_footprint
from ilcrf_pyro.geometry import Vec2, disc, rect
from ilcrf_pyro.scene import SceneObject, Surface, Vec3, wrap_angle


def table(category: str, center: Vec2, yaw: float, size: Vec3,
          shape: str = "box") -> SceneObject:
    """A table-like piece whose top face is its one support surface."""
    if shape == "cylinder":
        top = disc(center, 0.5 * min(size[0], size[1]))
    else:
        top = rect(center, size[:2], yaw)
    return SceneObject(id=category, category=category, position=(*center, 0.5 * size[2]),
                       yaw=yaw, size=size, shape=shape,
                       support_surfaces=(Surface(size[2], top),))


def plain(category: str, center: Vec2, yaw: float, size: Vec3) -> SceneObject:
    """A piece without surfaces that the rules use (headboard)."""
    return SceneObject(id=category, category=category, position=(*center, 0.5 * size[2]),
                       yaw=yaw, size=size)


def seating(category: str, center: Vec2, yaw: float, size: Vec3, seat_height: float,
            back: float, arm: float = 0.0, arm_height: float = 0.0) -> SceneObject:
    """Chair, armchair or sofa; the box top is the backrest.

    Seat = the footprint minus the backrest (depth ``back``) and the armrests (width
    ``arm``), at ``seat_height``, facing the piece's front (``yaw``); it is also a support
    surface (cushions, a remote), as are the armrest tops (left arm first: +y, the
    sitter's left).
    """
    piece = plain(category, center, yaw, size)
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    seat = Surface(seat_height, local_rect(piece, -hx + back, hx, -hy + arm, hy - arm),
                   facing=yaw)
    supports = [seat]
    if arm > 0.0:
        supports += [Surface(arm_height, local_rect(piece, -hx, hx, hy - arm, hy)),
                     Surface(arm_height, local_rect(piece, -hx, hx, -hy, -hy + arm))]
    return replace(piece, seats=(seat,), support_surfaces=tuple(supports))


def shelf(center: Vec2, yaw: float, size: Vec3, levels: int) -> SceneObject:
    """Open shelf: ``levels`` evenly spaced boards inside the side panels, plus its top."""
    piece = plain("shelf", center, yaw, size)
    inner = local_rect(piece, -0.5 * size[0] + 0.02, 0.5 * size[0],
                       -0.5 * size[1] + 0.02, 0.5 * size[1] - 0.02)
    spacing = (size[2] - 0.06) / levels
    boards = [Surface(0.06 + k * spacing, inner) for k in range(levels)]
    return replace(piece, support_surfaces=(*boards, Surface(size[2], piece_footprint(piece))))


def bed(center: Vec2, yaw: float, size: Vec3) -> SceneObject:
    """Bed (x from head to foot); the mattress top is its surface, its long edges are seats.

    The seats are 0.45 m strips along both long sides, leaving the pillow zone at the head;
    a person sitting on one faces outwards, across its edge.
    """
    piece = table("bed", center, yaw, size)
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    width = min(0.45, hy)
    seats = (Surface(size[2], local_rect(piece, -hx + 0.6, hx, hy - width, hy),
                     facing=wrap_angle(yaw + 0.5 * math.pi)),
             Surface(size[2], local_rect(piece, -hx + 0.6, hx, -hy, -hy + width),
                     facing=wrap_angle(yaw - 0.5 * math.pi)))
    return replace(piece, seats=seats)


def sink(center: Vec2, yaw: float, size: Vec3, basin: float) -> SceneObject:
    """Sink counter: the counter top left and right of the basin, and the basin bottom."""
    piece = plain("sink", center, yaw, size)
    hx, hy, hb = 0.5 * size[0], 0.5 * size[1], 0.5 * basin
    return replace(piece, support_surfaces=(
        Surface(size[2], local_rect(piece, -hx, hx, hb, hy)),
        Surface(size[2], local_rect(piece, -hx, hx, -hy, -hb)),
        Surface(size[2] - 0.2, local_rect(piece, -hx + 0.1, hx - 0.1, -hb + 0.03, hb - 0.03)),
    ))


def chair(center: Vec2, yaw: float, rng: np.random.Generator) -> SceneObject:
    """A desk or dining chair of random size and seat height."""
    size = (uniform(rng, 0.45, 0.52), uniform(rng, 0.45, 0.52), uniform(rng, 0.85, 1.0))
    return seating("chair", center, yaw, size, uniform(rng, 0.44, 0.5), back=0.07)
