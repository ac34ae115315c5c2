"""Arranging rules: where the personas put the small objects (see the package docstring).

A rule is ``rule(room)`` on a furnished :class:`~.room.Room`; the persona table binds its
parameters with :func:`functools.partial`. Rules are written in terms of furniture and
occupants only. An object a rule arranges for one person is put with ``user=`` that
occupant (it then faces them); shared and decorative objects are put without one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ilcrf_pyro.data.synthetic.draws import draw_count, uniform
from ilcrf_pyro.data.synthetic.frames import yaw_towards
from ilcrf_pyro.data.synthetic.items import DECORATIONS, ITEMS
from ilcrf_pyro.data.synthetic.room import MIN_OBJECTS, Room
from ilcrf_pyro.geometry import Vec2, offset, to_local
from ilcrf_pyro.scene import SceneObject


# -- spots relative to furniture ---------------------------------------------------------
def _near_edge(piece: SceneObject, toward: Vec2, inset: float) -> Vec2:
    """The point of ``piece``'s top nearest to ``toward``, ``inset`` metres inside the edge."""
    if piece.shape == "cylinder":
        radius = 0.5 * min(piece.size[0], piece.size[1]) - inset
        angle = yaw_towards(piece.position[:2], toward)
        return offset(piece.position[:2], angle, radius, 0.0)
    lx, ly = to_local(piece.position, piece.yaw, toward)
    hx, hy = 0.5 * piece.size[0] - inset, 0.5 * piece.size[1] - inset
    return offset(piece.position[:2], piece.yaw, min(max(lx, -hx), hx), min(max(ly, -hy), hy))


def _toward(source: Vec2, target: Vec2, distance: float) -> Vec2:
    """``source`` moved ``distance`` toward ``target``."""
    return offset(source, yaw_towards(source, target), distance, 0.0)


def _nearest(pieces: Sequence[SceneObject], xy: Vec2) -> SceneObject | None:
    return min(pieces, key=lambda p: math.dist(p.position[:2], xy), default=None)


# -- the rules ---------------------------------------------------------------------------
def tv_for_viewers(room: Room) -> None:
    """The TV stands on the tv stand, its screen toward the sofa centre or the bed head.

    A sofa's tv is for whoever sits there (no single user); a bedroom's is for the person
    at the bed head.
    """
    stand = room.first("tv_stand")
    sofa, bed = room.first("sofa"), room.first("bed")
    if stand is None or (sofa is None and bed is None):
        return
    viewer = room.bed_sitter(bed) if sofa is None else None
    middle = sofa.seats[0].centroid if sofa is not None else None
    width = min(uniform(room.rng, 0.8, 1.4), stand.size[1] - 0.25)
    size = (0.22, width, 0.58 * width)
    spot = offset(stand.position[:2], stand.yaw, 0.5 * size[0] - 0.5 * stand.size[0] + 0.04, 0)
    room.put("tv", stand, spot, user=viewer, face=middle, size=size, jitter=0.02)


def remote(room: Room, spot: str) -> None:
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
        room.put("remote", sofa, xy, user=sitter, face=toward, level=level, jitter=0.02)
    elif spot == "coffee_table" and (table := room.first("coffee_table")) is not None:
        xy = offset(_near_edge(table, sitter.xy, 0.12), sitter.yaw, 0.0, 0.25 * sitter.hand_side)
        room.put("remote", table, xy, user=sitter)
    elif spot == "tv_stand" and (stand := room.first("tv_stand")) is not None:
        xy = offset(stand.position[:2], stand.yaw, 0.05, 0.5 * stand.size[1] - 0.15)
        room.put("remote", stand, xy, user=sitter)


def sofa_cushions(room: Room, count: tuple[int, int], spread: bool) -> None:
    """Cushions leaning on the backrest: in the corners, or spread evenly along it."""
    sofa = room.first("sofa")
    if sofa is None:
        return
    n = draw_count(room.rng, count)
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


def seat_cushion(room: Room, seat_category: str) -> None:
    """One cushion against the backrest of an armchair."""
    chair = room.first(seat_category)
    if chair is not None:
        xy = offset(chair.position[:2], chair.yaw, -0.5 * chair.size[0] + 0.29, 0.0)
        room.put("cushion", chair, xy, yaw=chair.yaw, level=0, jitter=0.02)


def snacks_in_front(room: Room, items: Sequence[str]) -> None:
    """Snack and drink on the coffee table within reach of the sofa sitter."""
    sofa, table = room.first("sofa"), room.first("coffee_table")
    if sofa is None or table is None:
        return
    sitter = room.sitter(sofa)
    edge = _near_edge(table, sitter.xy, 0.14)
    for k, item in enumerate(items):  # side by side at the near edge, toward the middle
        room.put(item, table, _toward(edge, table.position[:2], 0.22 * k), user=sitter)


def floor_lamp_beside(room: Room, seat_category: str) -> None:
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
            if room.put_on_floor("floor_lamp", xy, user=sitter, tries=3):
                return


def reading_corner(room: Room, books: tuple[int, int]) -> None:
    """A mug at the near edge of the side table nearest the armchair (or sofa), books behind."""
    seat = room.first("armchair") or room.first("sofa")
    tables = room.pieces("side_table")
    if seat is None or not tables:
        return
    sitter = room.sitter(seat)
    table = _nearest(tables, seat.position[:2])
    edge = _near_edge(table, sitter.xy, 0.08)
    room.put("mug", table, offset(edge, sitter.yaw, 0.0, 0.0), user=sitter)
    for k in range(draw_count(room.rng, books)):
        spot = _toward(table.position[:2], sitter.xy, 0.05 - 0.12 * k)
        room.put("book", table, spot, user=sitter, tries=8, jitter=0.03)


def shelf_display(room: Room, books: tuple[int, int], decorations: tuple[int, int],
                  stored: Sequence[str] = ()) -> None:
    """Rows of upright books, decorations and ``stored`` items on the shelves' boards."""
    rng = room.rng
    for shelf in room.pieces("shelf"):
        boards = list(range(len(shelf.support_surfaces) - 1))
        row_board = boards[int(rng.integers(len(boards)))]
        start = -0.5 * shelf.size[1] + 0.06 + uniform(rng, 0.0, 0.1)
        for k in range(draw_count(rng, books)):
            xy = offset(shelf.position[:2], shelf.yaw, 0.0, start + 0.045 * k)
            room.put("book_upright", shelf, xy, yaw=shelf.yaw, level=row_board, tries=1)
        extras = [*stored, *rng.choice(DECORATIONS, draw_count(rng, decorations))]
        for item in extras:
            level = boards[int(rng.integers(len(boards)))]
            xy = offset(shelf.position[:2], shelf.yaw, 0.0,
                        uniform(rng, -0.35, 0.35) * shelf.size[1])
            room.put(str(item), shelf, xy, yaw=shelf.yaw, level=level, tries=8, jitter=0.15)


def decorate(room: Room, categories: Sequence[str], count: tuple[int, int]) -> None:
    """Decorations on the tops of the given furniture, facing into the room."""
    pieces = [p for c in categories for p in room.pieces(c)]
    if not pieces:
        return
    for _ in range(draw_count(room.rng, count)):
        piece = pieces[int(room.rng.integers(len(pieces)))]
        _put_somewhere(room, str(room.rng.choice(DECORATIONS)), piece, 0)


def _put_somewhere(room: Room, item: str, piece: SceneObject, level: int) -> None:
    """On a random free spot of the surface, facing the way the furniture faces."""
    surface = piece.support_surfaces[level]
    local = [to_local(piece.position, piece.yaw, p) for p in surface.polygon]
    margin = 0.5 * max(ITEMS[item].size[:2])
    x0, x1 = min(p[0] for p in local) + margin, max(p[0] for p in local) - margin
    y0, y1 = min(p[1] for p in local) + margin, max(p[1] for p in local) - margin
    if x0 > x1 or y0 > y1:
        return
    for _ in range(10):
        xy = offset(piece.position[:2], piece.yaw, uniform(room.rng, x0, x1),
                    uniform(room.rng, y0, y1))
        if room.put(item, piece, xy, yaw=piece.yaw, level=level, tries=1):
            return


def coffee_table_party(room: Room) -> None:
    """A dish in front of every sofa place and the armchair; food and a vase in the centre.

    The dishes face the guests' places, which are not occupants, so they have no user.
    """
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


def laptop_on_coffee_table(room: Room) -> None:
    """Laptop in front of the sofa sitter, phone on the other side, mug at hand."""
    sofa, table = room.first("sofa"), room.first("coffee_table")
    if sofa is None or table is None:
        return
    sitter = room.sitter(sofa)
    spot = _near_edge(table, sitter.xy, 0.16)
    room.put("laptop", table, spot, user=sitter)
    room.put("mug", table, offset(spot, sitter.yaw, 0.0, sitter.hand_side * 0.3), user=sitter)
    room.put("phone", table, offset(spot, sitter.yaw, 0.0, -sitter.hand_side * 0.3),
             user=sitter)


def phone_on_side_table(room: Room) -> None:
    """The phone on the side table nearest the sofa sitter."""
    sofa, tables = room.first("sofa"), room.pieces("side_table")
    if sofa is None or not tables:
        return
    sitter = room.sitter(sofa)
    table = _nearest(tables, sitter.xy)
    room.put("phone", table, _toward(table.position[:2], sitter.xy, 0.08), user=sitter)


def workstations(room: Room, kit: str, mug: str | None, lamp: float, phone: bool) -> None:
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
                room.put("monitor", desk, offset(back, user.yaw, 0.0, lateral), user=user)
            room.put("keyboard", desk, edge, user=user, jitter=0.02)
            room.put("mouse", desk, offset(edge, user.yaw, 0.0, hand * 0.32), user=user)
        elif kit == "laptop":
            room.put("laptop", desk, offset(edge, user.yaw, 0.06, 0.0), user=user)
            if rng.random() < 0.5:
                room.put("mouse", desk, offset(edge, user.yaw, 0.0, hand * 0.3), user=user)
        else:
            for k in range(draw_count(rng, (1, 3))):
                xy = offset(edge, user.yaw, 0.1 + 0.04 * k, -hand * (0.2 + 0.19 * k))
                room.put("book", desk, xy, user=user)
            room.put("pen", desk, offset(edge, user.yaw, 0.02, hand * 0.38), user=user)
            if rng.random() < 0.5:
                room.put("laptop", desk, offset(edge, user.yaw, 0.1, hand * 0.15), user=user)
        if mug == "hand":
            room.put("mug", desk, offset(edge, user.yaw, 0.08, hand * 0.5), user=user)
        elif mug == "far":
            room.put("mug", desk, _near_edge(desk, user.point(1.0, -hand * 1.0), 0.1),
                     user=user)
        if rng.random() < lamp:  # light falls from the side of the other hand
            room.put("desk_lamp", desk, _near_edge(desk, user.point(1.0, -hand * 1.0), 0.12),
                     user=user, jitter=0.06)
        if phone:
            room.put("phone", desk, offset(edge, user.yaw, 0.05, -hand * 0.42), user=user)


def cabinet_top(room: Room, items: Sequence[str]) -> None:
    """``items`` on random free spots of each cabinet's top."""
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


def cooking(room: Room) -> None:
    """Pans on the stove; utensils, vegetables and a bowl on the counter beside it."""
    stove = room.first("stove")
    if stove is None:
        return
    cook = room.stander(stove)
    for lateral in room.rng.permutation([-0.14, 0.14])[:draw_count(room.rng, (1, 2))]:
        xy = offset(stove.position[:2], stove.yaw, 0.0, float(lateral))
        item = "frying_pan" if room.rng.random() < 0.6 else "pot"
        room.put(item, stove, xy, user=cook, jitter=0.02)
    counter = _nearest(room.pieces("counter"), stove.position[:2])
    if counter is None:
        return
    back, front = -0.5 * counter.size[0] + 0.1, 0.5 * counter.size[0] - 0.16
    room.put("utensil_holder", counter, _end_spot(counter, stove, back, 0.1), user=cook)
    room.put("vegetables", counter, _end_spot(counter, stove, front, 0.16), user=cook)
    room.put("bowl", counter, _end_spot(counter, stove, 0.0, 0.45), user=cook)


def by_the_sink(room: Room, dishes: tuple[int, int], tools: Sequence[str]) -> None:
    """Plates in the basin or at the end of the next counter; cups and bowls beside the
    basin; the cleaning things along the back of the left top."""
    sink = room.first("sink")
    if sink is None:
        return
    washer = room.stander(sink)
    counter = _nearest(room.pieces("counter"), sink.position[:2])
    for _ in range(draw_count(room.rng, dishes)):
        item = str(room.rng.choice(("plate", "bowl", "mug", "glass")))
        if item == "plate" and counter is not None and room.rng.random() < 0.5:
            room.put(item, counter, _end_spot(counter, sink, 0.0, 0.2), user=washer)
            continue
        level = 2 if item == "plate" else int(room.rng.integers(2))
        room.put(item, sink, sink.support_surfaces[level].centroid, user=washer,
                 level=level, jitter=0.05)
    for k, item in enumerate(tools):
        xy = offset(sink.position[:2], sink.yaw, -0.5 * sink.size[0] + 0.09,
                    0.5 * sink.size[1] - 0.07 - 0.11 * k)
        room.put(item, sink, xy, user=washer, level=0, jitter=0.02)


def table_settings(room: Room, share: float) -> None:
    """For each dining chair (a ``share`` of them): plate, fork left, knife right, glass."""
    table = room.first("dining_table")
    if table is None:
        return
    for chair in room.pieces("chair"):
        if room.rng.random() >= share:
            continue
        diner = room.sitter(chair)
        plate = _near_edge(table, diner.xy, 0.17)
        room.put("plate", table, plate, user=diner, jitter=0.02)
        room.put("fork", table, offset(plate, diner.yaw, 0.0, 0.19), user=diner)
        room.put("knife", table, offset(plate, diner.yaw, 0.0, -0.19), user=diner)
        room.put("glass", table, offset(plate, diner.yaw, 0.2, -0.2), user=diner)


def table_centre(room: Room, items: Sequence[str]) -> None:
    """Shared things in the middle of the dining table, spaced along its long side."""
    table = room.first("dining_table")
    if table is None:
        return
    for item, lateral in zip(items, (0.0, 0.3, -0.3), strict=False):
        xy = offset(table.position[:2], table.yaw, 0.0, lateral)
        room.put(item, table, xy, yaw=table.yaw, tries=6, jitter=0.05)


def mug_at_one_chair(room: Room) -> None:
    """Someone had coffee: a mug and the phone in front of one dining chair."""
    table, chairs = room.first("dining_table"), room.pieces("chair")
    if table is None or not chairs:
        return
    diner = room.sitter(chairs[int(room.rng.integers(len(chairs)))])
    spot = _near_edge(table, diner.xy, 0.12)
    room.put("mug", table, offset(spot, diner.yaw, 0.0, diner.hand_side * 0.12), user=diner)
    room.put("phone", table, offset(spot, diner.yaw, 0.0, -diner.hand_side * 0.15),
             user=diner)


def pillows(room: Room) -> None:
    """Pillows at the head of the bed: one per sleeping place."""
    bed = room.first("bed")
    if bed is None:
        return
    places = [0.0] if bed.size[1] < 1.2 else [-0.25 * bed.size[1], 0.25 * bed.size[1]]
    for lateral in places:
        xy = offset(bed.position[:2], bed.yaw, -0.5 * bed.size[0] + 0.25, lateral)
        room.put("pillow", bed, xy, yaw=bed.yaw, jitter=0.02)


def nightstand_kit(room: Room, items: Sequence[str]) -> None:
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
            if room.put(item, stand, spot, user=sleeper, tries=3, jitter=0.02):
                quarters.remove(spot)
                break


def shoes_by_bed(room: Room) -> None:
    """A pair of shoes on the floor where the sleeper gets out of bed.

    They face the bed's side, not the sleeper at its head, so they record no user.
    """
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


def dresser_top(room: Room, items: Sequence[str]) -> None:
    """``items`` on random free spots of each dresser's top."""
    for dresser in room.pieces("dresser"):
        for item in items:
            _put_somewhere(room, item, dresser, 0)


def top_up_decorations(room: Room) -> None:
    """Decorations on random free spots until the room holds ``MIN_OBJECTS`` objects."""
    surfaces = [(p, k) for p in room.furniture for k in range(len(p.support_surfaces))
                if not p.seats and p.category not in ("stove", "sink")]
    for _ in range(200):
        if len(room.objects) >= MIN_OBJECTS or not surfaces:
            return
        piece, level = surfaces[int(room.rng.integers(len(surfaces)))]
        _put_somewhere(room, str(room.rng.choice(DECORATIONS)), piece, level)
