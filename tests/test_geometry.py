"""Tests of planner.geometry: the LP-free witnesses that the describing-function tests rely on.

convex_hulls_intersect and polygon_distance are checked against oracles that share no code with
them (scipy linprog on the L-inf distance between hulls, an exact enumeration of supports on
the Euclidean one, bracketed by a separating-axis lower bound), on deliberately built touching,
nested, collinear, duplicated, flat and clearly separated sets (tests/strategies.py). Random
pairs that land within a factor 1e3 of the touching tolerance are skipped: there the answer is
a matter of rounding, not of the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from strategies import (
    euclidean_distance_bracket,
    grid_arrays,
    hull_linf_distance,
    intersecting_pairs,
    point_sets,
    rotations,
    separated_pairs,
    similarity,
)

from planner.errors import InputError
from planner.geometry import (
    as_points,
    check_convex_polygon,
    convex_hulls_intersect,
    planar_clearance,
    polygon_area,
    polygon_distance,
)

FAST = settings(max_examples=60)
SLOW = settings(max_examples=30)


# --------------------------------------------------------------------------- as_points


@pytest.mark.parametrize(
    ("points", "message"),
    [
        ([], r"^h: empty point set"),
        (np.zeros((0, 2)), r"^h: empty point set"),
        ([1.0, 2.0], r"^h: expected an \(s, p\) array"),
        (np.zeros((2, 2, 2)), r"^h: expected an \(s, p\) array"),
        (np.zeros((3, 1)), r"^h: points must have p = 2 or 3"),
        (np.zeros((3, 4)), r"^h: points must have p = 2 or 3"),
        ([[0.0, np.nan]], r"^h: non-finite coordinate \(NaN or inf\) in point 0"),
        ([[0.0, 0.0], [np.inf, 1.0]], r"^h: non-finite coordinate \(NaN or inf\) in point 1"),
        ([["a", "b"]], r"^h: not an array of numbers"),
        ([[0.0, 1.0], [2.0]], r"^h: not an array of numbers"),
        ({"x": 1}, r"^h: "),
    ],
)
def test_as_points_rejects_bad_sets_naming_the_argument(points, message) -> None:
    with pytest.raises(InputError, match=message):
        as_points("h", points)


def test_as_points_checks_the_required_dimension() -> None:
    with pytest.raises(InputError, match=r"^f: points have 3 coordinates, expected 2"):
        as_points("f", np.zeros((2, 3)), dim=2)
    out = as_points("f", [(1, 2), (3, 4)], dim=2)
    assert out.dtype == np.float64 and out.shape == (2, 2)


# --------------------------------------------------------------------------- intersection


@FAST
@given(pair=intersecting_pairs(2))
def test_hulls_built_to_intersect_do_intersect_2d(pair) -> None:
    assert convex_hulls_intersect(pair.a, pair.b), pair.how
    assert convex_hulls_intersect(pair.b, pair.a), pair.how


@FAST
@given(pair=intersecting_pairs(3))
def test_hulls_built_to_intersect_do_intersect_3d(pair) -> None:
    assert convex_hulls_intersect(pair.a, pair.b), pair.how
    assert convex_hulls_intersect(pair.b, pair.a), pair.how


@FAST
@given(pair=separated_pairs(2))
def test_hulls_separated_by_a_margin_do_not_intersect_2d(pair) -> None:
    assert not convex_hulls_intersect(pair.a, pair.b)
    assert not convex_hulls_intersect(pair.b, pair.a)


@FAST
@given(pair=separated_pairs(3))
def test_hulls_separated_by_a_margin_do_not_intersect_3d(pair) -> None:
    # Includes flat (coplanar) and collinear sets, whose separating axis is an in-plane normal.
    assert not convex_hulls_intersect(pair.a, pair.b)
    assert not convex_hulls_intersect(pair.b, pair.a)


@pytest.mark.parametrize("p", [2, 3])
@SLOW
@given(data=st.data())
def test_convex_hulls_intersect_matches_an_lp_oracle_on_random_pairs(p, data) -> None:
    a = data.draw(point_sets(p), label="a")
    b = data.draw(point_sets(p), label="b")
    c, o = data.draw(similarity(p), label="transform")
    shift = data.draw(grid_arrays(p, -2.0, 2.0), label="shift")
    a, b = c * a + o, c * (b + shift) + o
    size = max(1.0, float(np.abs(np.vstack([a, b])).max()))
    gap = hull_linf_distance(a, b)  # scipy LP: min |x - y|_inf over the two hulls
    # Clear cases only: overlapping (oracle 0 to rounding) or separated by > 1e-6 of the scene.
    assume(gap <= 1e-12 * size or gap > 1e-6 * size)
    assert convex_hulls_intersect(a, b) == (gap <= 1e-12 * size), gap


def test_intersection_of_a_planar_scene_embedded_in_3d_is_the_planar_answer() -> None:
    # A triangle and a point 0.1 outside its long edge, in the plane z = 0. In 2D the separating
    # axis is the edge normal; in 3D every vertex difference and every cross product of two of
    # them is either in-plane and non-separating or the plane normal (gap 0): regression for the
    # missing in-plane normals of flat scenes.
    tri = np.array([(0.0, 0.0), (10.0, 0.0), (5.0, 1.0)])
    point = np.array([(3.0, -0.1)])
    assert not convex_hulls_intersect(tri, point)
    lift = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])  # an isometric embedding, off the axes
    assert not convex_hulls_intersect(tri @ lift + 7.0, point @ lift + 7.0)


@FAST
@given(data=st.data())
def test_intersection_is_unchanged_by_embedding_a_planar_scene_in_3d(data) -> None:
    pair = data.draw(st.one_of(intersecting_pairs(2), separated_pairs(2)), label="pair")
    lift = data.draw(rotations(), label="frame")[:2]  # orthonormal rows: a plane inside R^3
    expected = pair.how != "separated"
    assert convex_hulls_intersect(pair.a @ lift, pair.b @ lift) == expected


@FAST
@given(data=st.data())
def test_point_just_outside_an_edge_of_a_flat_polygon_in_3d_is_separated(data) -> None:
    # The configuration where the separating axis is an in-plane edge normal and no vertex
    # difference separates: a point pushed out of an edge's midpoint by 1% to 10% of its length.
    poly = data.draw(convex_polygons(), label="polygon")
    i = data.draw(st.integers(0, poly.shape[0] - 1), label="edge")
    edge = np.roll(poly, -1, axis=0)[i] - poly[i]
    normal = np.array([edge[1], -edge[0]]) * np.sign(polygon_area(poly))  # outward
    point = (poly[i] + edge / 2 + data.draw(st.floats(0.01, 0.1)) * normal)[None]
    assert not convex_hulls_intersect(poly, point)
    q = data.draw(rotations(), label="frame")
    offset = data.draw(grid_arrays(3, -50, 50), label="offset")
    assert not convex_hulls_intersect(poly @ q[:2] + offset, point @ q[:2] + offset)
    touching = (poly[i] + edge / 2)[None] @ q[:2] + offset
    assert convex_hulls_intersect(poly @ q[:2] + offset, touching)


def test_intersection_special_cases() -> None:
    square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    assert convex_hulls_intersect(square, [(1, 1), (2, 2)])  # touching at a corner
    assert convex_hulls_intersect(square, [(0.5, 1), (0.5, 3)])  # touching an edge
    assert convex_hulls_intersect(square, [(0.2, 0.2), (0.3, 0.4), (0.4, 0.2)])  # nested
    assert convex_hulls_intersect([(0.5, 0.5)], square)  # a point inside
    assert convex_hulls_intersect([(0.5, 0.5)], [(0.5, 0.5)])  # coincident points
    assert not convex_hulls_intersect([(0, 0)], [(1e-3, 0)])
    assert not convex_hulls_intersect(square, [(1.5, 0), (1.5, 1), (1.5, 0.5), (1.5, 0)])
    assert convex_hulls_intersect([(-1, 0), (1, 0)], [(0, -1), (0, 1)])  # crossing segments
    assert not convex_hulls_intersect([(0, 0), (1, 1)], [(1, 0), (2, 1)])  # parallel segments
    assert not convex_hulls_intersect([(0, 0, 0), (1, 0, 0)], [(0, 1, 0.5), (1, 1, -0.5)])
    with pytest.raises(InputError, match=r"^b: points have 3 coordinates, expected 2"):
        convex_hulls_intersect(square, [(0, 0, 0)])


# --------------------------------------------------------------------------- distance


@FAST
@given(pair=separated_pairs(2))
def test_polygon_distance_matches_a_qp_oracle(pair) -> None:
    lower, upper = euclidean_distance_bracket(pair.a, pair.b)
    assert upper - lower <= 1e-7 * pair.size, "oracle did not converge"
    d = polygon_distance(pair.a, pair.b)
    assert lower - 1e-9 * pair.size <= d <= upper + 1e-9 * pair.size, (lower, d, upper)
    assert d >= pair.margin - 1e-9 * pair.size
    assert polygon_distance(pair.b, pair.a) == pytest.approx(d, rel=1e-12, abs=1e-12)


@FAST
@given(pair=intersecting_pairs(2))
def test_polygon_distance_is_zero_on_intersecting_hulls(pair) -> None:
    assert polygon_distance(pair.a, pair.b) <= 1e-9 * pair.size


def _circle_polygon(rng, count: int, centre, radius: float) -> np.ndarray:
    """A convex polygon in order: points on a circle at sorted angles (2 points: a chord)."""
    angles = np.sort(rng.uniform(0.0, 2.0 * np.pi, count))
    return np.asarray(centre) + radius * np.c_[np.cos(angles), np.sin(angles)]


@pytest.mark.parametrize("sizes", [(2, 4), (3, 5), (4, 4), (2, 2), (6, 3)])
def test_batched_planar_clearance_equals_the_closed_form_pair_by_pair(sizes) -> None:
    rng = np.random.default_rng(sum(sizes))
    count = 300  # centres spread so that about half the pairs overlap
    a = np.stack([_circle_polygon(rng, sizes[0], rng.uniform(-2, 2, 2), rng.uniform(0.5, 2))
                  for _ in range(count)])
    b = np.stack([_circle_polygon(rng, sizes[1], rng.uniform(-2, 2, 2), rng.uniform(0.5, 2))
                  for _ in range(count)])
    got = planar_clearance(a.reshape(30, 10, sizes[0], 2), b.reshape(30, 10, sizes[1], 2))
    assert got.shape == (30, 10)
    want = np.array([polygon_distance(x, y) for x, y in zip(a, b, strict=True)])
    np.testing.assert_allclose(got.ravel(), want, rtol=1e-9, atol=1e-12)
    assert min(np.sum(want == 0.0), np.sum(want > 0.0)) >= 10  # both kinds are in the sample
    # Broadcasting: one obstacle against a batch of links.
    one = planar_clearance(a, b[0])
    np.testing.assert_allclose(one, [polygon_distance(x, b[0]) for x in a], rtol=1e-9,
                               atol=1e-12)


def test_polygon_distance_special_cases() -> None:
    square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    assert polygon_distance(square, [(3, 0.5)]) == pytest.approx(2.0)
    assert polygon_distance(square, [(2, 2)]) == pytest.approx(np.sqrt(2))
    assert polygon_distance([(0, 0)], [(3, 4)]) == pytest.approx(5.0)
    assert polygon_distance(square, [(0.5, 3), (0.5, 3), (0.6, 2)]) == pytest.approx(1.0)
    assert polygon_distance(square, [(2, -5), (2, 5)]) == pytest.approx(1.0)  # long segment
    assert polygon_distance(square, [(0.5, 0.5)]) == 0.0
    with pytest.raises(InputError, match=r"^a: points have 3 coordinates, expected 2"):
        polygon_distance([(0, 0, 0)], [(1, 1, 1)])


# --------------------------------------------------------------------------- polygons


@st.composite
def convex_polygons(draw: st.DrawFn) -> np.ndarray:
    """A strictly convex polygon listed in order: points on an ellipse at sorted angles.

    Consecutive angles differ by at least 0.2 rad, so no interior angle is close to straight.
    """
    n = draw(st.integers(3, 12))
    gaps = np.array(draw(st.lists(st.floats(0.2, 1.0), min_size=n, max_size=n)))
    theta = np.cumsum(gaps / gaps.sum() * 2 * np.pi) + draw(st.floats(0, 2 * np.pi))
    assume(np.all(gaps / gaps.sum() * 2 * np.pi < np.pi - 0.2))
    circle = np.column_stack([np.cos(theta), np.sin(theta)])
    sx, sy, shear, angle = (draw(st.floats(0.3, 3)), draw(st.floats(0.3, 3)),
                            draw(st.floats(-1, 1)), draw(st.floats(0, 2 * np.pi)))
    turn = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    shape = turn @ np.array([[sx, shear], [0.0, sy]])  # det = sx sy > 0: orientation kept
    return circle @ shape.T + draw(arrays(np.float64, 2, elements=st.floats(-50, 50)))


@FAST
@given(poly=convex_polygons(), shift=st.integers(0, 11))
def test_check_convex_polygon_accepts_either_orientation(poly, shift) -> None:
    poly = np.roll(poly, shift, axis=0)
    np.testing.assert_array_equal(check_convex_polygon("obstacle", poly), poly)
    np.testing.assert_array_equal(check_convex_polygon("obstacle", poly[::-1]), poly[::-1])
    assert polygon_area(poly) == pytest.approx(-polygon_area(poly[::-1]))


def _pentagram() -> np.ndarray:
    angles = np.pi / 2 + 4 * np.pi / 5 * np.arange(5)  # every second vertex of a pentagon
    return np.column_stack([np.cos(angles), np.sin(angles)])


@pytest.mark.parametrize(
    ("vertices", "message"),
    [
        ([(0, 0), (1, 0)], r"at least 3 vertices, got 2"),
        ([(0, 0)], r"at least 3 vertices, got 1"),
        ([(0, 0), (1, 0), (1, 0), (0, 1)], r"repeated consecutive vertices"),
        ([(0, 0), (1, 0), (0, 1), (0, 0)], r"repeated consecutive vertices"),  # closed ring
        ([(0, 0), (1, 0), (2, 0)], r"zero area"),
        ([(0, 0), (1, 0), (2, 0), (2, 2)], r"not strictly convex .* vertex 1"),  # straight angle
        ([(0, 0), (2, 0), (1, 0.5), (2, 2), (0, 2)], r"not strictly convex"),  # reflex (dart)
        ([(0, 0), (1, 1), (1, 0), (0, 1)], r"not strictly convex"),  # symmetric bow tie
        ([(0, 0), (2, 2), (2, 0), (0, 1)], r"not strictly convex"),  # bow tie, area != 0
        (_pentagram(), r"self-intersecting"),
        ([(0, 0), (1, 0), (1, 1), (0, 1), (1, 0), (1, 1)], r"not strictly convex|self-inters"),
    ],
)
def test_check_convex_polygon_rejects_bad_polygons(vertices, message) -> None:
    with pytest.raises(InputError, match=r"^obstacles\[2\]: .*" + message):
        check_convex_polygon("obstacles[2]", vertices)


def test_check_convex_polygon_validates_points_first() -> None:
    with pytest.raises(InputError, match=r"^poly: points have 3 coordinates, expected 2"):
        check_convex_polygon("poly", [(0, 0, 0), (1, 0, 0), (0, 1, 0)])


def test_polygon_area_of_the_paper_rectangle() -> None:
    rect = np.array([(30, 20), (30, 50), (60, 50), (60, 20)], dtype=float)  # clockwise
    assert polygon_area(rect) == pytest.approx(-900.0)
    assert polygon_area(rect[::-1]) == pytest.approx(900.0)
