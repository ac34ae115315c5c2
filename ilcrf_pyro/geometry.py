"""Plane geometry of rooms: frames, rotated rectangles, convex polygons, distances; and
the turn between the scenes' z-up frame and glTF's y-up one (:data:`Z_UP_TO_Y_UP`).

Everything is in the floor plane, metres, angles in radians from +x (the conventions of
:mod:`ilcrf_pyro.scene`). A yawed rectangle's corners always come in the order of
:data:`CORNERS`, counter-clockwise from the back right.

Two forms of the same geometry:

* **Scalar, pure Python** (:func:`offset`, :func:`to_local`, :func:`rect`, :func:`disc`,
  :func:`contains`, :func:`separated`): points are ``(x, y)`` tuples and polygons tuples of
  them. The synthetic generator tests thousands of tiny polygons one at a time, where
  numpy's per-call overhead would dominate.
* **numpy** (:func:`box_footprint`, :func:`footprints`, :func:`rectangles_overlap`, the
  ``polygon_*`` functions): arrays, vectorised over candidates where there are many.

The three corner functions agree to a few units in the last place, not bit for bit:
:func:`rect` adds the centre first, :func:`box_footprint` is a matrix product (BLAS may
fuse its multiply-adds) and :func:`footprints` rotates and then adds the centre. Each
keeps its own rounding on purpose, because stored data was made with it: the synthetic
rooms' surfaces (:func:`rect`), the AI2-THOR surfaces and ``SceneObject.footprint``
(:func:`box_footprint`), and the placement candidates (:func:`footprints`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: The scenes' z-up frame to glTF's y-up one (the glTF specification's up axis):
#: (x, y, z) -> (x, z, -y), a rotation of -90 degrees about x (homogeneous 4 x 4). GLB
#: files are written turned by it and read turned back.
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0],
                         [0.0, 0.0, 0.0, 1.0]])

Vec2 = tuple[float, float]
Polygon = tuple[Vec2, ...]

#: Corner signs (forward, left) of a unit rectangle, counter-clockwise: the corner order of
#: every rectangle here.
CORNERS = ((-1, -1), (1, -1), (1, 1), (-1, 1))

_CORNERS = np.array(CORNERS, dtype=float)  # (4, 2)
_CORNERS.setflags(write=False)


# -- scalar forms (pure Python) ----------------------------------------------------------
def offset(point: Sequence[float], yaw: float, forward: float, left: float) -> Vec2:
    """``point`` moved ``forward`` along ``yaw`` and ``left`` perpendicular to it."""
    c, s = math.cos(yaw), math.sin(yaw)
    return (point[0] + c * forward - s * left, point[1] + s * forward + c * left)


def to_local(origin: Sequence[float], yaw: float, point: Sequence[float]) -> Vec2:
    """``point`` in the frame at ``origin`` turned by ``yaw``: (forward, left), the inverse
    of :func:`offset`."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = point[0] - origin[0], point[1] - origin[1]
    return (c * dx + s * dy, -s * dx + c * dy)


def rect(center: Sequence[float], size_xy: Sequence[float], yaw: float) -> Polygon:
    """The four corners of a yawed rectangle (order :data:`CORNERS`)."""
    hx, hy = 0.5 * size_xy[0], 0.5 * size_xy[1]
    return tuple(offset(center, yaw, fx * hx, fy * hy) for fx, fy in CORNERS)


def disc(center: Sequence[float], radius: float, sides: int = 16) -> Polygon:
    """Regular polygon inscribed in a circle, counter-clockwise from +x."""
    return tuple((center[0] + radius * math.cos(2 * math.pi * k / sides),
                  center[1] + radius * math.sin(2 * math.pi * k / sides)) for k in range(sides))


def contains(polygon: Polygon, point: Sequence[float], eps: float = 1e-9) -> bool:
    """Point in a convex counter-clockwise polygon (boundary included)."""
    n = len(polygon)
    for i in range(n):
        (x0, y0), (x1, y1) = polygon[i], polygon[(i + 1) % n]
        if (x1 - x0) * (point[1] - y0) - (y1 - y0) * (point[0] - x0) < -eps:
            return False
    return True


def separated(a: Polygon, b: Polygon, gap: float) -> bool:
    """True if convex polygons ``a`` and ``b`` are at least ``gap`` apart on some axis.

    The axes are the world x and y axes (a cheap first test) and every edge normal of both
    polygons. A negative ``gap`` lets them overlap by up to ``-gap``: for two rectangles
    with sides longer than ``t``, ``not separated(a, b, -t)`` is :func:`rectangles_overlap`
    with tolerance ``t`` (up to rounding at the boundary).
    """
    if (min(p[0] for p in b) - max(p[0] for p in a) >= gap
            or min(p[0] for p in a) - max(p[0] for p in b) >= gap
            or min(p[1] for p in b) - max(p[1] for p in a) >= gap
            or min(p[1] for p in a) - max(p[1] for p in b) >= gap):
        return True
    for poly in (a, b):
        n = len(poly)
        for i in range(n):
            (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % n]
            length = math.hypot(x1 - x0, y1 - y0)
            ax, ay = (y1 - y0) / length, (x0 - x1) / length
            pa = [ax * x + ay * y for x, y in a]
            pb = [ax * x + ay * y for x, y in b]
            if min(pb) - max(pa) >= gap or min(pa) - max(pb) >= gap:
                return True
    return False


# -- numpy forms -------------------------------------------------------------------------
def box_footprint(center: Sequence[float] | np.ndarray, size_xy, yaw: float) -> np.ndarray:
    """Corners of one yawed rectangle (order :data:`CORNERS`). Shape ``(4, 2)``."""
    local = _CORNERS * (0.5 * np.asarray(size_xy, dtype=float))
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center, dtype=float)


def footprints(xy: np.ndarray, size_xy, yaw: np.ndarray) -> np.ndarray:
    """Corners of ``Q`` yawed rectangles of one size: centres ``xy (Q, 2)``, ``yaw (Q,)``.
    Shape ``(Q, 4, 2)`` (order :data:`CORNERS`)."""
    local = _CORNERS * (0.5 * np.asarray(size_xy, dtype=float))
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x, y = local[None, :, 0], local[None, :, 1]
    return np.stack([c * x - s * y, s * x + c * y], -1) + xy[:, None, :]


def rectangles_overlap(a: np.ndarray, b: np.ndarray, tolerance: float) -> np.ndarray:
    """Separating-axis test of rectangle pairs ``a, b (K, 4, 2)``: ``(K,)`` bool, True
    where they overlap by more than ``tolerance`` on every axis (touching is no overlap)."""
    # A rectangle's edges are the normals of its other edges, so two edges each suffice.
    edges = np.concatenate([a[:, 1:3] - a[:, 0:2], b[:, 1:3] - b[:, 0:2]], axis=1)  # (K, 4, 2)
    axes = edges / np.linalg.norm(edges, axis=-1, keepdims=True)
    proj_a = np.einsum("kvd,kad->kav", a, axes)  # (K, 4 axes, 4 vertices)
    proj_b = np.einsum("kvd,kad->kav", b, axes)
    overlap = (np.minimum(proj_a.max(-1), proj_b.max(-1))
               - np.maximum(proj_a.min(-1), proj_b.min(-1)))
    return (overlap > tolerance).all(-1)


def polygon_area(polygon: np.ndarray) -> float:
    """Unsigned area of a simple polygon given as ``(V, 2)`` vertices."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def polygon_edge_distance(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance ``(P,)`` from each of ``points`` ``(P, 2)`` to the nearest edge of a
    ``(V, 2)`` polygon (inside or out)."""
    a, ab = polygon, np.roll(polygon, -1, axis=0) - polygon  # (V, 2)
    ap = points[:, None, :] - a  # (P, V, 2)
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(ap - t[..., None] * ab, axis=-1).min(axis=1)


def polygon_distances(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance ``(P,)`` (m) from each of ``points`` ``(P, 2)`` to a ``(V, 2)`` polygon;
    0 inside it."""
    from matplotlib.path import Path as MplPath

    if len(points) == 0:
        return np.zeros(0)
    inside = MplPath(polygon).contains_points(points)
    return np.where(inside, 0.0, polygon_edge_distance(polygon, points))


def polygon_distance(polygon: np.ndarray, point: np.ndarray) -> float:
    """Distance (m) from one ``point`` (2,) to a ``(V, 2)`` polygon; 0 inside it."""
    return float(polygon_distances(polygon, np.asarray(point, dtype=float).reshape(1, 2))[0])


__all__ = [
    "CORNERS",
    "Polygon",
    "Vec2",
    "box_footprint",
    "contains",
    "disc",
    "footprints",
    "offset",
    "polygon_area",
    "polygon_distance",
    "polygon_distances",
    "polygon_edge_distance",
    "rect",
    "rectangles_overlap",
    "separated",
    "to_local",
]
