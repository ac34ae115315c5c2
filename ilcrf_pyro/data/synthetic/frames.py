"""Furniture frames and footprints, in :mod:`ilcrf_pyro.geometry`'s pure-Python forms.

A piece's frame has x along its front and y to its left (the package's front-facing
convention); polygons are tuples of (x, y) tuples, counter-clockwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ilcrf_pyro.geometry import Polygon, Vec2, disc, offset, rect
from ilcrf_pyro.scene import SceneObject, wrap_angle


def local_rect(obj: SceneObject, x0: float, x1: float, y0: float, y1: float) -> Polygon:
    """The rectangle [x0, x1] x [y0, y1] of ``obj``'s frame, in world coordinates."""
    return rect(offset(obj.position[:2], obj.yaw, 0.5 * (x0 + x1), 0.5 * (y0 + y1)),
                (x1 - x0, y1 - y0), obj.yaw)


def piece_footprint(obj: SceneObject) -> Polygon:
    """``obj``'s four footprint corners: ``SceneObject.footprint()`` in pure Python."""
    return rect(obj.position[:2], obj.size[:2], obj.yaw)


def outline(center: Vec2, size: Sequence[float], yaw: float, shape: str) -> Polygon:
    """A small object's footprint: its rectangle, or an octagon around its cylinder."""
    if shape == "cylinder":
        return disc(center, 0.5 * min(size[0], size[1]) / math.cos(math.pi / 8), sides=8)
    return rect(center, size, yaw)


def yaw_towards(source: Vec2, target: Vec2) -> float:
    """The yaw of the direction from ``source`` to ``target``, in [-pi, pi)."""
    return wrap_angle(math.atan2(target[1] - source[1], target[0] - source[0]))
