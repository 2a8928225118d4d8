"""Tests of planner.robots.hulls: the containing polytopes and the primitives' point sets.

Containment is checked against the answer's own convex hull (qhull's facets of the returned
vertices), not against the planes the builder chose.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from planner.errors import InputError
from planner.robots.description import Box, Collision, Cylinder, Sphere, Transform, rpy_matrix
from planner.robots.hulls import containing_hull, geometry_points, sphere_directions


def beyond(points: np.ndarray, vertices: np.ndarray) -> float:
    """The largest distance (m) of ``points`` beyond a facet of ``vertices``' hull."""
    equations = ConvexHull(vertices).equations
    return float((points @ equations[:, :3].T + equations[:, 3]).max())


def cloud(seed: int, count: int) -> np.ndarray:
    """A capsule-like cloud: points of an elongated, rounded shape, 0.1-0.3 m across."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    scale = rng.uniform(0.05, 0.15, 3)
    return d * scale + np.outer(rng.uniform(-1, 1, count), rng.normal(scale=0.1, size=3))


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 10_000), st.integers(40, 160), st.sampled_from([8, 12, 16, 24]))
def test_the_polytope_contains_the_points_with_at_most_the_budget(seed, count, budget):
    points = cloud(seed, count)
    hull = containing_hull(points, budget)
    assert len(hull.vertices) <= budget
    assert beyond(points, hull.vertices) <= 1e-9
    # every plane touches the points (a support plane), and the vertices satisfy them all
    np.testing.assert_allclose((points @ hull.normals.T).max(axis=0), hull.offsets, atol=1e-12)
    assert (hull.vertices @ hull.normals.T - hull.offsets).max() <= 1e-9
    assert hull.volume >= hull.source_volume * (1 - 1e-9)
    assert hull.volume == pytest.approx(ConvexHull(hull.vertices).volume, rel=1e-9)
    # the protrusion is at least how far a vertex lies beyond a facet of the points' hull
    assert hull.protrusion >= beyond(hull.vertices, points) - 1e-9


def test_more_vertices_fit_tighter():
    points = cloud(1, 300)
    excess = [containing_hull(points, b).volume_excess for b in (8, 16, 32)]
    protrusion = [containing_hull(points, b).protrusion for b in (8, 16, 32)]
    assert excess[0] > excess[1] > excess[2] >= 0
    assert protrusion[0] > protrusion[2]


def test_a_hull_within_the_budget_is_returned_exactly():
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    inner = np.vstack([cube, [[0.5, 0.5, 0.5], [0.2, 0.3, 0.4]]])
    hull = containing_hull(inner, 8)
    assert {tuple(v) for v in hull.vertices} == {tuple(v) for v in cube}
    assert hull.volume_excess == 0 and hull.protrusion == 0


def test_the_same_points_give_the_same_polytope():
    points = cloud(2, 200)
    a = containing_hull(points, 16)
    b = containing_hull(points.copy(), 16)
    assert a is b  # kept
    from planner.robots import hulls
    np.testing.assert_array_equal(hulls._fit(points, 16).vertices, a.vertices)


def test_primitives_points_contain_the_shapes():
    rng = np.random.default_rng(3)
    placement = Transform(rpy_matrix([0.3, -0.2, 1.0]), np.array([0.1, -0.2, 0.3]))
    d = sphere_directions(2000)
    # a sphere's surface, a cylinder's rims and side, a box's corners
    sphere = geometry_points(Collision(placement, Sphere(0.07)))
    assert beyond(placement.apply(0.07 * d), sphere) <= 1e-12
    cylinder = geometry_points(Collision(placement, Cylinder(0.05, 0.2)))
    angle = rng.uniform(0, 2 * np.pi, 2000)
    side = np.column_stack([0.05 * np.cos(angle), 0.05 * np.sin(angle),
                            rng.uniform(-0.1, 0.1, 2000)])
    assert beyond(placement.apply(side), cylinder) <= 1e-12
    box = geometry_points(Collision(placement, Box((0.1, 0.2, 0.3))))
    corners = np.array([[x, y, z] for x in (-0.05, 0.05) for y in (-0.1, 0.1)
                        for z in (-0.15, 0.15)])
    assert len(box) == 8 and beyond(placement.apply(corners), box) <= 1e-12
    # and they are not much larger: the circumscribed polytopes reach a few % beyond
    assert ConvexHull(sphere).volume < 1.15 * 4 / 3 * np.pi * 0.07**3
    assert ConvexHull(cylinder).volume < 1.03 * np.pi * 0.05**2 * 0.2


def test_a_budget_below_a_box_or_flat_points_are_refused():
    with pytest.raises(InputError, match="max_vertices: must be at least 8"):
        containing_hull(cloud(4, 50), 6)
    flat = np.column_stack([np.random.default_rng(5).normal(size=(20, 2)), np.zeros(20)])
    with pytest.raises(InputError, match="span no volume"):
        containing_hull(flat, 16)
