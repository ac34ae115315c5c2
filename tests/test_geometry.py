"""The shared plane geometry (ilcrf_pyro.geometry): answers known in advance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilcrf_pyro.geometry import (
    CORNERS,
    box_footprint,
    contains,
    disc,
    footprints,
    offset,
    polygon_area,
    polygon_distance,
    polygon_distances,
    polygon_edge_distance,
    rect,
    rectangles_overlap,
    separated,
    to_local,
)

UNIT_SQUARE = ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))


def _square(x: float, y: float, side: float = 1.0) -> tuple:
    """Axis-aligned square with lower-left corner (x, y), counter-clockwise."""
    return ((x, y), (x + side, y), (x + side, y + side), (x, y + side))


def _random_rectangles(rng: np.random.Generator, n: int):
    """``n`` random rectangles: centres (n, 2), sizes (n, 2), yaws (n,)."""
    return rng.uniform(-2.0, 2.0, (n, 2)), rng.uniform(0.1, 2.0, (n, 2)), rng.uniform(-4, 4, n)


# -- frames ------------------------------------------------------------------------------------
def test_offset_moves_forward_along_the_yaw_and_left_across_it():
    assert offset((1.0, 2.0), 0.0, 3.0, 4.0) == (4.0, 6.0)
    assert offset((1.0, 2.0), math.pi / 2, 1.0, 0.0) == pytest.approx((1.0, 3.0), abs=1e-15)
    assert offset((1.0, 2.0), math.pi / 2, 0.0, 1.0) == pytest.approx((0.0, 2.0), abs=1e-15)


def test_to_local_inverts_offset():
    rng = np.random.default_rng(0)
    for origin, yaw, local in zip(rng.uniform(-5, 5, (100, 2)), rng.uniform(-4, 4, 100),
                                  rng.uniform(-3, 3, (100, 2)), strict=True):
        point = offset(tuple(origin), float(yaw), *local)
        assert to_local(origin, float(yaw), point) == pytest.approx(tuple(local), abs=1e-12)
    # a point straight ahead is (distance, 0); one to the left is (0, distance)
    assert to_local((1.0, 1.0), math.pi / 2, (1.0, 3.0)) == pytest.approx((2.0, 0.0), abs=1e-15)
    assert to_local((1.0, 1.0), math.pi / 2, (0.0, 1.0)) == pytest.approx((0.0, 1.0), abs=1e-15)


# -- rectangle corners -------------------------------------------------------------------------
def test_unit_square_corners_in_the_documented_order():
    assert rect((0.0, 0.0), (1.0, 1.0), 0.0) == UNIT_SQUARE
    assert tuple((0.5 * fx, 0.5 * fy) for fx, fy in CORNERS) == UNIT_SQUARE
    np.testing.assert_array_equal(box_footprint((0.0, 0.0), (1.0, 1.0), 0.0), UNIT_SQUARE)
    np.testing.assert_array_equal(
        footprints(np.zeros((1, 2)), (1.0, 1.0), np.zeros(1))[0], UNIT_SQUARE)


def test_unit_square_rotated_90_degrees_shifts_its_corners_by_one():
    """A quarter turn takes each corner to the next one counter-clockwise."""
    expected = UNIT_SQUARE[1:] + UNIT_SQUARE[:1]
    turned = [rect((0.0, 0.0), (1.0, 1.0), math.pi / 2),
              box_footprint((0.0, 0.0), (1.0, 1.0), math.pi / 2),
              footprints(np.zeros((1, 2)), (1.0, 1.0), np.array([math.pi / 2]))[0]]
    for corners in turned:
        np.testing.assert_allclose(corners, expected, rtol=0, atol=1e-15)


def test_a_yawed_rectangle_is_its_sides_along_the_yaw():
    corners = np.array(rect((2.0, -1.0), (4.0, 2.0), 0.3))
    front, left = corners[1] - corners[0], corners[3] - corners[0]
    np.testing.assert_allclose(front, 4.0 * np.array([math.cos(0.3), math.sin(0.3)]), atol=1e-14)
    np.testing.assert_allclose(left, 2.0 * np.array([-math.sin(0.3), math.cos(0.3)]), atol=1e-14)
    np.testing.assert_allclose(corners.mean(0), (2.0, -1.0), atol=1e-15)
    assert polygon_area(corners) == pytest.approx(8.0, rel=1e-14)


def test_the_corner_forms_agree_and_are_bit_identical_without_rotation():
    rng = np.random.default_rng(1)
    xy, size, yaw = _random_rectangles(rng, 500)
    vectorised = footprints(xy, size[0], yaw)
    for k in range(len(yaw)):
        scalar = rect(tuple(xy[k]), tuple(size[0]), float(yaw[k]))
        np.testing.assert_allclose(scalar, vectorised[k], rtol=0, atol=1e-14)
        np.testing.assert_allclose(box_footprint(xy[k], size[0], yaw[k]), vectorised[k],
                                   rtol=0, atol=1e-14)
    no_turn = footprints(xy, size[0], np.zeros(len(xy)))
    for k in range(len(xy)):
        np.testing.assert_array_equal(rect(tuple(xy[k]), tuple(size[0]), 0.0), no_turn[k])
        np.testing.assert_array_equal(box_footprint(xy[k], size[0], 0.0), no_turn[k])


def test_each_corner_form_keeps_its_rounding():
    """The stored data depends on the last bit: rect adds the centre first, footprints
    rotates first (see the module docstring). Pinned against plain float arithmetic."""
    rng = np.random.default_rng(2)
    xy, size, yaw = _random_rectangles(rng, 300)
    vectorised = footprints(xy, size[0], yaw)
    hx, hy = 0.5 * size[0, 0], 0.5 * size[0, 1]
    for k in range(len(yaw)):
        (cx, cy), angle = xy[k].tolist(), float(yaw[k])
        c, s = math.cos(angle), math.sin(angle)
        assert rect((cx, cy), tuple(size[0]), angle) == tuple(
            (cx + c * (fx * hx) - s * (fy * hy), cy + s * (fx * hx) + c * (fy * hy))
            for fx, fy in CORNERS)
        c, s = float(np.cos(yaw[k])), float(np.sin(yaw[k]))
        assert vectorised[k].tolist() == [
            [c * (fx * hx) - s * (fy * hy) + cx, s * (fx * hx) + c * (fy * hy) + cy]
            for fx, fy in CORNERS]


def test_footprints_rows_do_not_depend_on_the_batch():
    rng = np.random.default_rng(3)
    xy, size, yaw = _random_rectangles(rng, 200)
    batch = footprints(xy, size[0], yaw)
    for k in range(len(yaw)):
        np.testing.assert_array_equal(batch[k], footprints(xy[k:k + 1], size[0], yaw[k:k + 1])[0])


def test_disc_is_inscribed_counter_clockwise_from_plus_x():
    square = disc((1.0, 2.0), 1.0, sides=4)
    np.testing.assert_allclose(square, [(2, 2), (1, 3), (0, 2), (1, 1)], atol=1e-15)
    assert polygon_area(np.array(square)) == pytest.approx(2.0, rel=1e-14)
    assert polygon_area(np.array(disc((0.0, 0.0), 1.0))) == pytest.approx(
        8 * math.sin(2 * math.pi / 16), rel=1e-14)


# -- convex polygons ---------------------------------------------------------------------------
def test_contains_includes_the_boundary_and_nothing_outside():
    square = _square(0.0, 0.0)
    assert contains(square, (0.5, 0.5))
    assert contains(square, (1.0, 0.5)) and contains(square, (0.0, 0.0))
    assert not contains(square, (1.0 + 1e-6, 0.5))
    assert not contains(square, (-0.1, 0.5))
    diamond = disc((0.0, 0.0), 1.0, sides=4)
    assert contains(diamond, (0.4, 0.4)) and not contains(diamond, (0.6, 0.6))


def test_separated_touching_overlapping_and_apart_squares():
    a = _square(0.0, 0.0)
    touching, overlapping, apart = _square(1.0, 0.0), _square(0.5, 0.5), _square(1.1, 0.0)
    assert separated(a, touching, 0.0)          # touching is not overlapping
    assert not separated(a, touching, 1e-9)     # ... but they are not any distance apart
    assert not separated(a, overlapping, 0.0)
    assert separated(a, overlapping, -0.6)      # overlap of 0.5 is within a 0.6 tolerance
    assert not separated(a, overlapping, -0.4)
    assert separated(a, apart, 0.1 - 1e-9) and not separated(a, apart, 0.1 + 1e-9)


def test_separated_finds_an_edge_normal_when_the_bounding_boxes_overlap():
    """A diamond beside a square's corner: the world axes overlap, a diagonal separates."""
    square = _square(0.0, 0.0)
    diamond = disc((1.6, 1.6), 1.0, sides=4)  # x and y in [0.6, 2.6]
    # its lower-left edge lies on x + y = 2.2, the square's corner (1, 1) on x + y = 2
    distance = 0.2 / math.sqrt(2)
    assert separated(square, diamond, 0.0)
    assert separated(square, diamond, distance - 1e-9)
    assert not separated(square, diamond, distance + 1e-9)


def test_diamonds_touching_along_an_edge_are_separated_only_at_gap_zero():
    a = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))
    b = tuple((x + 1.0, y + 1.0) for x, y in a)  # shares the edge (1, 0)-(0, 1) with a
    assert separated(a, b, 0.0) and separated(b, a, 0.0)
    assert not separated(a, b, 1e-12)
    pair = np.array([a]), np.array([b])
    assert rectangles_overlap(*pair, 0.0).tolist() == [False]
    assert rectangles_overlap(*pair, -1e-12).tolist() == [True]


def test_rectangles_overlap_touching_overlapping_and_apart():
    a = np.array([_square(0.0, 0.0)] * 4, dtype=float)
    b = np.array([_square(1.0, 0.0), _square(0.5, 0.5), _square(1.1, 0.0),
                  _square(1.0 - 5e-4, 0.0)], dtype=float)
    np.testing.assert_array_equal(rectangles_overlap(a, b, 1e-3), [False, True, False, False])
    np.testing.assert_array_equal(rectangles_overlap(a, b, 1e-4), [False, True, False, True])
    turned = np.array([rect((0.5, 0.5), (1.0, 1.0), math.pi / 4)])  # a diamond over a[0]
    assert rectangles_overlap(a[:1], turned, 1e-3).tolist() == [True]


def test_scalar_and_vectorised_separating_axes_agree():
    """rectangles_overlap(a, b, t) == not separated(a, b, -t), pair by pair."""
    rng = np.random.default_rng(4)
    xy_a, size_a, yaw_a = _random_rectangles(rng, 3000)
    xy_b, size_b, yaw_b = _random_rectangles(rng, 3000)
    a = np.array([box_footprint(*r) for r in zip(xy_a, size_a, yaw_a, strict=True)])
    b = np.array([box_footprint(*r) for r in zip(xy_b, size_b, yaw_b, strict=True)])
    for tolerance in (0.0, 1e-3, 0.05):
        vectorised = rectangles_overlap(a, b, tolerance)
        scalar = [not separated(tuple(map(tuple, p)), tuple(map(tuple, q)), -tolerance)
                  for p, q in zip(a, b, strict=True)]
        np.testing.assert_array_equal(vectorised, scalar)
        assert 0.2 < vectorised.mean() < 0.8  # both outcomes are exercised


# -- distances to polygons ---------------------------------------------------------------------
def test_polygon_area_and_distances_of_a_unit_square():
    square = np.array(_square(0.0, 0.0))
    assert polygon_area(square) == 1.0
    assert polygon_area(square[::-1]) == 1.0
    points = np.array([[0.5, 0.5], [2.0, 0.5], [2.0, 2.0], [0.5, 0.9]])
    np.testing.assert_allclose(polygon_distances(square, points), [0.0, 1.0, math.sqrt(2), 0.0])
    np.testing.assert_allclose(polygon_edge_distance(square, points),
                               [0.5, 1.0, math.sqrt(2), 0.1])
    assert polygon_distance(square, np.array([0.5, -0.25])) == pytest.approx(0.25)
    assert polygon_distances(square, np.zeros((0, 2))).shape == (0,)
