"""Tests of planner.geometry.polyhedra: 3D hulls, exact intersection, distance and depth.

Oracles that share no code with the module: the brute-force separating-axis test
(planner.geometry.separating_axes_intersect, every cross product of vertex differences), scipy's
linprog on the L-inf hull distance and the SLSQP/ProxQP bracket of tests/strategies.py, and
distances computed by hand. Random sets stay small (<= 6 points) so that the brute-force test,
O((s + k)^4) axes, stays fast.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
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
    convex_hull,
    convex_hulls_intersect,
    polyhedra_intersect,
    polyhedron_distance,
    polyhedron_signed_distance,
    separating_axes_intersect,
)

FAST = settings(max_examples=60, deadline=None)
CUBE = np.array([(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)


# --------------------------------------------------------------------------- intersection


@FAST
@given(data=st.data())
def test_intersection_agrees_with_brute_force_separating_axes_on_random_small_sets(data):
    a = data.draw(point_sets(3, max_size=5), label="a")
    b = data.draw(point_sets(3, max_size=5), label="b")
    c, o = data.draw(similarity(3), label="transform")
    shift = data.draw(grid_arrays(3, -2.0, 2.0), label="shift")
    a, b = c * a + o, c * (b + shift) + o
    size = max(1.0, float(np.abs(np.vstack([a, b])).max()))
    gap = hull_linf_distance(a, b)
    assume(gap <= 1e-12 * size or gap > 1e-6 * size)  # clear cases: not a matter of rounding
    expected = gap <= 1e-12 * size
    assert separating_axes_intersect(a, b) == expected  # the oracles agree with each other
    assert polyhedra_intersect(a, b) == expected
    assert polyhedra_intersect(b, a) == expected
    assert convex_hulls_intersect(a, b) == expected  # the public test routes p = 3 here


@FAST
@given(pair=intersecting_pairs(3))
def test_hulls_built_to_intersect_intersect_at_distance_zero(pair):
    assert polyhedra_intersect(pair.a, pair.b), pair.how
    assert polyhedra_intersect(pair.b, pair.a), pair.how
    assert polyhedron_distance(pair.a, pair.b) <= 1e-9 * pair.size
    assert polyhedron_signed_distance(pair.a, pair.b) <= 1e-9 * pair.size


@settings(max_examples=30, deadline=None)  # the SLSQP bracket costs ~0.1 s a pair
@given(pair=separated_pairs(3))
def test_hulls_separated_by_a_margin_are_apart_by_at_least_the_margin(pair):
    assert not polyhedra_intersect(pair.a, pair.b)
    assert not polyhedra_intersect(pair.b, pair.a)
    d = polyhedron_distance(pair.a, pair.b)
    assert d >= pair.margin * (1 - 1e-9)
    lower, upper = euclidean_distance_bracket(pair.a, pair.b)
    assert upper - lower <= 1e-7 * pair.size, "oracle did not converge"
    assert lower - 1e-9 * pair.size <= d <= upper + 1e-9 * pair.size, (lower, d, upper)
    assert polyhedron_distance(pair.b, pair.a) == pytest.approx(d, rel=1e-12, abs=1e-12)


def test_a_shared_vertex_touches_even_with_zero_tolerance():
    other = np.array([(1.0, 1.0, 1.0), (2.0, 1.5, 1.2), (1.5, 2.0, 1.1), (1.7, 1.6, 2.0)]) + 1e3
    cube = CUBE + 1e3
    assert polyhedra_intersect(cube, other, tol=0.0)
    assert polyhedron_distance(cube, other) == 0.0
    assert not polyhedra_intersect(cube, other + 1e-6, tol=0.0)


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        ([(-1, 0, 0), (1, 0, 0)], [(0, -1, 0), (0, 1, 0)], True),  # crossing segments
        ([(-1, 0, 0), (1, 0, 0)], [(0, -1, 1e-3), (0, 1, 1e-3)], False),  # skew, 1e-3 apart
        ([(0, 0, 0), (1, 0, 0)], [(2, 0, 0), (3, 0, 0)], False),  # collinear, apart
        ([(0, 0, 0), (2, 0, 0)], [(1, 0, 0), (3, 0, 0)], True),  # collinear, overlapping
        ([(0.5, 0.5, 0.5)], CUBE, True),  # a point inside
        ([(0.5, 0.5, 1.0)], CUBE, True),  # a point on a face
        ([(0.5, 0.5, 1.001)], CUBE, False),
        ([(0.5, 0.5, 0)], [(0.5, 0.5, 0)], True),  # coincident points
        ([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0.2, 0.2, 0)], True),  # in a flat triangle
        ([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0.6, 0.6, 0)], False),  # beside it, in-plane
        # Two flat squares in parallel planes, and the same two in one plane, overlapping.
        ([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)],
         [(0.5, 0.5, 0.1), (1.5, 0.5, 0.1), (1.5, 1.5, 0.1), (0.5, 1.5, 0.1)], False),
        ([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)],
         [(0.5, 0.5, 0), (1.5, 0.5, 0), (1.5, 1.5, 0), (0.5, 1.5, 0)], True),
        (CUBE, 0.5 * CUBE + 0.25, True),  # nested
        (CUBE, CUBE + (1.0, 1.0, 1.0), True),  # corner to corner
        (CUBE, CUBE + (1.0, 0.3, 0.2), True),  # face to face
    ],
)
def test_intersection_of_degenerate_and_touching_sets(a, b, expected):
    assert polyhedra_intersect(a, b) == expected
    assert polyhedra_intersect(b, a) == expected
    assert separating_axes_intersect(a, b) == expected


# --------------------------------------------------------------------------- distance


@pytest.mark.parametrize(
    ("a", "b", "distance"),
    [
        (CUBE, [(4.0, 5.0, 0.5)], 5.0),  # a point beside an edge: 3-4-5
        (CUBE, [(0.3, 0.6, 3.0)], 2.0),  # a point above a face: the foot is inside the face
        (CUBE, CUBE + (2.0, 2.0, 2.0), np.sqrt(3.0)),  # corner to corner
        (CUBE, CUBE + (1.5, 0.2, -0.3), 0.5),  # face to face
        # Edge to edge: the cube's top edge along x at (y, z) = (1, 1) and a segment along y
        # at x = 0.5, z = 3, crossing above it at height 2.
        (CUBE, [(0.5, -5.0, 3.0), (0.5, 5.0, 3.0)], 2.0),
        ([(-1, 0, 0), (1, 0, 0)], [(0, -1, 0.25), (0, 1, 0.25)], 0.25),  # skew segments
        ([(0, 0, 0)], [(3, 4, 12)], 13.0),  # two points
        ([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(1, 1, 0)], np.sqrt(0.5)),  # in-plane, flat
        ([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0.2, 0.2, -0.7)], 0.7),  # below a flat triangle
    ],
)
def test_distance_of_hand_computed_cases(a, b, distance):
    assert polyhedron_distance(a, b) == pytest.approx(distance, rel=1e-12)
    assert polyhedron_distance(b, a) == pytest.approx(distance, rel=1e-12)
    far = np.array([1e3, -2e3, 5e2])  # far from the origin: the same answer, to rounding
    d = polyhedron_distance(np.asarray(a, float) + far, np.asarray(b, float) + far)
    assert d == pytest.approx(distance, rel=1e-9)


@pytest.mark.parametrize(
    ("shift", "depth"),
    [((0.25, 0.5, 0.7), 0.3), ((0.9, 0.0, 0.0), 0.1), ((0.0, 0.0, 0.0), 1.0)],
)
def test_penetration_depth_of_overlapping_cubes_is_the_smallest_overlap(shift, depth):
    assert polyhedron_signed_distance(CUBE, CUBE + shift) == pytest.approx(-depth, rel=1e-12)
    assert polyhedron_distance(CUBE, CUBE + shift) == 0.0


def test_depth_of_flat_sets_is_zero_in_one_plane_and_the_way_out_of_a_solid():
    square = np.array([(0, 0, 0.5), (1, 0, 0.5), (1, 1, 0.5), (0, 1, 0.5)])
    # Two overlapping squares in one plane: A - B is flat, any sideways nudge off the plane
    # separates them.
    assert polyhedron_signed_distance(square, square + (0.5, 0.2, 0.0)) == 0.0
    # A square inside the cube must move 0.5 (up or down) to get out.
    assert polyhedron_signed_distance(CUBE, square) == pytest.approx(-0.5, rel=1e-12)


@FAST
@given(pair=separated_pairs(3), rot=rotations(), offset=grid_arrays(3, -50, 50))
def test_distance_is_unchanged_by_a_rigid_motion(pair, rot, offset):
    d = polyhedron_distance(pair.a, pair.b)
    moved = polyhedron_distance(pair.a @ rot.T + offset, pair.b @ rot.T + offset)
    assert moved == pytest.approx(d, rel=1e-9, abs=1e-9 * (pair.size + 50))


# --------------------------------------------------------------------------- hulls


def test_hull_of_a_cube_has_its_faces_edges_and_outward_triangles():
    hull = convex_hull(np.vstack([CUBE, [(0.5, 0.5, 0.5), (0.2, 0.9, 0.1)]]))
    assert hull.dim == 3
    assert sorted(hull.indices.tolist()) == list(range(8))
    assert hull.triangles.shape == (12, 3) and hull.edges.shape == (12, 2)  # no diagonals
    lengths = np.linalg.norm(hull.vertices[hull.edges[:, 0]] - hull.vertices[hull.edges[:, 1]],
                             axis=1)
    np.testing.assert_allclose(lengths, 1.0)
    a, b, c = (hull.vertices[hull.triangles[:, k]] for k in range(3))
    outward = np.einsum("ij,ij->i", np.cross(b - a, c - a), a - 0.5)
    assert np.all(outward > 0)
    assert hull.contains([(0.5, 0.5, 0.5), (1.0, 1.0, 1.0), (1.001, 0.5, 0.5)]).tolist() == [
        True, True, False]
    assert hull.signed_distance((0.5, 0.5, 0.5)) == pytest.approx(-0.5)
    assert hull.signed_distance((0.5, 0.5, 3.0)) == pytest.approx(2.0)


@FAST
@given(points=point_sets(3, max_size=12), c_o=similarity(3))
def test_hull_holds_every_input_point_and_its_vertices_are_input_points(points, c_o):
    c, o = c_o
    pts = c * points + o
    hull = convex_hull(pts)
    assert hull.contains(pts, tol=1e-12).all()
    np.testing.assert_array_equal(hull.vertices, pts[hull.indices])
    # Outside points are rejected: each vertex pushed out along a plane it lies on.
    for row in hull.equations[:4]:
        n = row[:3]
        on = pts[np.argmax(pts @ n)]
        assert not hull.contains(on + (1e-6 * hull.size + 1e-6) * n)[0]


@pytest.mark.parametrize(
    ("points", "dim", "vertices", "edges"),
    [
        ([(1, 2, 3)] * 3, 0, 1, 0),
        ([(0, 0, 0), (1, 1, 1), (3, 3, 3), (2, 2, 2)], 1, 2, 1),
        ([(0, 0, 0), (2, 0, 0), (2, 2, 0), (0, 2, 0), (1, 1, 0), (1, 0, 0)], 2, 4, 4),
        ([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)], 3, 4, 6),
    ],
)
def test_hull_of_degenerate_sets_has_their_dimension(points, dim, vertices, edges):
    hull = convex_hull(points)
    assert (hull.dim, hull.vertices.shape[0], hull.edges.shape[0]) == (dim, vertices, edges)
    assert hull.contains(points, tol=1e-12).all()
    assert not hull.contains(np.asarray(points[0], float) + (0.0, 0.0, 1e-3)
                             if dim < 3 else [(1.0, 1.0, 1.0)])[0]


@pytest.mark.parametrize(
    ("points", "message"),
    [
        ([(0.0, 1.0)], r"^obstacles\[1\]\.vertices: points have 2 coordinates, expected 3"),
        ([], r"^obstacles\[1\]\.vertices: empty point set"),
        ([(0.0, 1.0, np.nan)], r"^obstacles\[1\]\.vertices: non-finite coordinate"),
        ("abc", r"^obstacles\[1\]\.vertices: "),
    ],
)
def test_hull_rejects_bad_points_naming_the_argument(points, message):
    with pytest.raises(InputError, match=message):
        convex_hull(points, name="obstacles[1].vertices")


def test_bad_arguments_are_named():
    with pytest.raises(InputError, match=r"^b: points have 2 coordinates, expected 3"):
        polyhedra_intersect(CUBE, [(0, 0)])
    with pytest.raises(InputError, match=r"^tol: "):
        polyhedra_intersect(CUBE, CUBE, tol=-1.0)
    with pytest.raises(InputError, match=r"^a: "):
        polyhedron_distance([(0, 0, np.inf)], CUBE)
