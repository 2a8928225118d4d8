"""Convex point sets: validation, convexity and exact geometric tests independent of any LP.

Links and obstacles are convex hulls of finite point sets in R^p, p = 2 or 3 (paper eq. 13-15).
This module checks such sets and answers two questions *without* the describing function:
do two hulls intersect (separating-axis theorem in 2D; in 3D the exact Minkowski-difference test
of :mod:`planner.geometry.polyhedra`), and how far apart are two planar hulls (closed form over
edges). The tests and the rollout's collision check use it as the
independent witness for J and D.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.errors import InputError
from planner.geometry.points import as_points
from planner.geometry.polyhedra import polyhedra_intersect

__all__ = [
    "as_points",
    "check_convex_polygon",
    "convex_hulls_intersect",
    "planar_clearance",
    "polygon_area",
    "polygon_distance",
    "separating_axes_intersect",
]


def _candidate_axes(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit directions that contain a separating axis whenever the hulls are disjoint.

    For convex polytopes a separating direction can be taken normal to a facet of the
    Minkowski difference A - B; facets are spanned by edge directions of A and B, and every
    edge direction is a difference of two vertices. Degenerate (lower-dimensional) differences
    are covered by adding the vertex differences themselves. In 3D, when the edges of both sets
    are coplanar (a planar scene in 3D) A - B is flat and its separating axis can be an in-plane
    edge normal, edge x plane normal; when they are collinear, the part of a vertex difference
    orthogonal to the line. Neither is a difference or a cross product of two, so both are added
    for the edges' best-fit plane and line (extra axes are harmless: each is tested exactly).
    """
    p = a.shape[1]
    pts = np.vstack([a, b])
    diffs = (pts[:, None, :] - pts[None, :, :]).reshape(-1, p)
    if p == 2:
        axes = np.vstack([diffs, np.column_stack([-diffs[:, 1], diffs[:, 0]])])
    else:
        crosses = np.cross(diffs[:, None, :], diffs[None, :, :]).reshape(-1, 3)
        edges = np.vstack([(s[:, None, :] - s[None, :, :]).reshape(-1, 3) for s in (a, b)])
        _, _, vt = np.linalg.svd(edges)  # rows: the edges' main direction ... plane normal
        line, normal = vt[0], vt[2]
        axes = np.vstack([diffs, crosses, np.cross(diffs, normal),
                          diffs - np.outer(diffs @ line, line)])
    norms = np.linalg.norm(axes, axis=1)
    keep = norms > 1e-12 * max(1.0, float(np.abs(pts).max())) ** 2
    return axes[keep] / norms[keep, None]


def convex_hulls_intersect(a: Any, b: Any, *, tol: float = 1e-9) -> bool:
    """True when conv(a) and conv(b) share a point (touching counts).

    p = 2: separating axes over every vertex difference and its normal
    (:func:`separating_axes_intersect`). p = 3: the Minkowski-difference hull of
    :func:`planner.geometry.polyhedra.polyhedra_intersect` (exact, ~0.1 ms for two 8-vertex
    polyhedra where the separating axes of all vertex differences took 170 ms).

    Args:
        a, b: (s, p) and (k, p) point sets, p = 2 or 3.
        tol: a gap up to ``tol`` times the scene's size (max(1, largest coordinate
            magnitude)) counts as touching. In 3D the gap is the Euclidean distance; in 2D
            the largest separation along a candidate axis (a lower bound of it).
    """
    a = as_points("a", a)
    b = as_points("b", b, dim=a.shape[1])
    if a.shape[1] == 3:
        return polyhedra_intersect(a, b, tol=tol)
    return separating_axes_intersect(a, b, tol=tol)


def separating_axes_intersect(a: Any, b: Any, *, tol: float = 1e-9) -> bool:
    """True when conv(a) and conv(b) share a point, by brute-force separating axes.

    Every vertex difference, its normal (2D) and every cross product of two differences (3D)
    is a candidate axis: complete for convex sets of any dimension but O((s + k)^4) axes in 3D
    (170 ms for two 8-vertex polyhedra, 29 s for two 32-vertex ones). Kept as the reference
    that the 3D fast path is tested against.

    Args:
        a, b: (s, p) and (k, p) point sets, p = 2 or 3.
        tol: a gap up to ``tol`` times the scene's size counts as touching.
    """
    a = as_points("a", a)
    b = as_points("b", b, dim=a.shape[1])
    scale = max(1.0, float(np.abs(np.vstack([a, b])).max()))
    axes = _candidate_axes(a, b)
    if axes.shape[0] == 0:  # every point coincides
        return True
    pa, pb = a @ axes.T, b @ axes.T
    gap = np.maximum(pb.min(axis=0) - pa.max(axis=0), pa.min(axis=0) - pb.max(axis=0))
    return bool(gap.max() <= tol * scale)


def _point_segment_distance(
    x: NDArray[np.float64], s0: NDArray[np.float64], s1: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distances from points x (m, 2) to segments [s0, s1] (m, 2), elementwise."""
    d = s1 - s0
    dd = np.einsum("ij,ij->i", d, d)
    t = np.where(dd > 0, np.einsum("ij,ij->i", x - s0, d) / np.where(dd > 0, dd, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(x - (s0 + t[:, None] * d), axis=1)


def _edges(poly: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if poly.shape[0] == 1:
        return poly, poly
    hull = _hull_2d(poly)
    return hull, np.roll(hull, -1, axis=0)


def _hull_2d(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Convex hull vertices in counter-clockwise order (monotone chain); a segment for collinear."""
    pts = np.unique(points, axis=0)
    if pts.shape[0] <= 2:
        return pts

    def cross(o: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[NDArray[np.float64]] = []
    for pt in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], pt) <= 0:
            lower.pop()
        lower.append(pt)
    upper: list[NDArray[np.float64]] = []
    for pt in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], pt) <= 0:
            upper.pop()
        upper.append(pt)
    return np.array(lower[:-1] + upper[:-1])


def polygon_distance(a: Any, b: Any) -> float:
    """Euclidean distance between the convex hulls of two planar point sets (0 if they meet).

    Closed form: when the hulls are disjoint the distance is attained between a vertex of one
    and an edge of the other. Independent of the QP in :mod:`planner.distance`.
    """
    a = as_points("a", a, dim=2)
    b = as_points("b", b, dim=2)
    if convex_hulls_intersect(a, b, tol=0.0):
        return 0.0
    best = np.inf
    for pts, other in ((a, b), (b, a)):
        s0, s1 = _edges(other)
        x = np.repeat(pts, s0.shape[0], axis=0)
        best = min(best, float(_point_segment_distance(x, np.tile(s0, (pts.shape[0], 1)),
                                                        np.tile(s1, (pts.shape[0], 1))).min()))
    return best


def polygon_area(vertices: NDArray[np.float64]) -> float:
    """Signed area of a planar polygon (shoelace; positive when counter-clockwise)."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def check_convex_polygon(name: str, vertices: Any) -> NDArray[np.float64]:
    """Validate a strictly convex, non-degenerate planar polygon given in order, either way round.

    Raises:
        InputError: fewer than 3 vertices, repeated vertices, zero area, or a reflex or
            straight angle (the vertices do not list a strictly convex polygon in order).
    """
    v = as_points(name, vertices, dim=2)
    if v.shape[0] < 3:
        raise InputError(f"{name}: a polygon needs at least 3 vertices, got {v.shape[0]}")
    scale = float(np.abs(v).max()) or 1.0
    edges = np.roll(v, -1, axis=0) - v
    if np.any(np.linalg.norm(edges, axis=1) <= 1e-12 * scale):
        raise InputError(f"{name}: repeated consecutive vertices (degenerate polygon)")
    nxt = np.roll(edges, -1, axis=0)
    turns = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    if np.all(np.abs(turns) <= 1e-12 * scale**2):
        raise InputError(f"{name}: zero area (degenerate polygon)")
    sign = np.sign(turns.sum())
    bad = np.flatnonzero(turns * sign <= 1e-12 * scale**2)
    if bad.size:
        raise InputError(
            f"{name}: not strictly convex (reflex or straight angle at vertex "
            f"{(int(bad[0]) + 1) % v.shape[0]}; list the vertices of a convex polygon in order)"
        )
    # A star-shaped pentagram turns the same way at every vertex but winds twice.
    winding = np.sum(np.arctan2(turns, np.einsum("ij,ij->i", edges, nxt)))
    if abs(abs(winding) - 2 * np.pi) > 1e-6:
        raise InputError(f"{name}: self-intersecting polygon (winds more than once)")
    return v


def planar_clearance(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Euclidean distance between convex polygons, batched: a (..., s, 2), b (..., k, 2) -> (...).

    Vertices of each polygon must be listed in order (either way round; 2 vertices make a
    segment). Zero where the polygons meet, decided by separating axes over the edge normals of
    both (complete for convex polygons); otherwise the least vertex-to-edge distance either way.
    Closed form, independent of any LP or QP: the rollout's collision check and the
    ``clearance`` column use it (the Fig. 4 rollout's 1701 samples x 4 links: ~4 ms).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    batch = np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    a = np.broadcast_to(a, (*batch, *a.shape[-2:])).reshape(-1, *a.shape[-2:])
    b = np.broadcast_to(b, (*batch, *b.shape[-2:])).reshape(-1, *b.shape[-2:])
    # The batch axis M last: each operation then runs over contiguous rows of M values
    # (numpy's broadcasting over a 2- or 4-long inner axis was 7x slower, measured).
    ax, ay = np.ascontiguousarray(a[..., 0].T), np.ascontiguousarray(a[..., 1].T)  # (s, M)
    bx, by = np.ascontiguousarray(b[..., 0].T), np.ascontiguousarray(b[..., 1].T)  # (k, M)
    # Edge normals of both polygons, (s + k, M).
    nx = np.concatenate([np.roll(ay, -1, axis=0) - ay, np.roll(by, -1, axis=0) - by])
    ny = -np.concatenate([np.roll(ax, -1, axis=0) - ax, np.roll(bx, -1, axis=0) - bx])
    pa = ax[:, None] * nx + ay[:, None] * ny  # (s, s + k, M)
    pb = bx[:, None] * nx + by[:, None] * ny  # (k, s + k, M)
    gap = np.maximum(pb.min(axis=0) - pa.max(axis=0), pa.min(axis=0) - pb.max(axis=0))
    lengths = np.sqrt(nx * nx + ny * ny)
    scale = 1.0 + np.abs(a).max(axis=(1, 2))
    separated = np.any(gap > 1e-12 * np.maximum(lengths, 1e-300) * scale, axis=0)
    dist2 = np.minimum(_vertex_edge2(ax, ay, bx, by), _vertex_edge2(bx, by, ax, ay))
    return np.where(separated, np.sqrt(dist2), 0.0).reshape(batch)


def _vertex_edge2(px, py, qx, qy):
    """Least squared distance from the points (px, py) (P, M) to the closed polygon edges
    q_e -> q_{e+1} (E, M): (M,)."""
    ex, ey = np.roll(qx, -1, axis=0) - qx, np.roll(qy, -1, axis=0) - qy  # (E, M)
    rx, ry = px[:, None] - qx, py[:, None] - qy  # (P, E, M)
    dd = ex * ex + ey * ey
    t = np.clip((rx * ex + ry * ey) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    dx, dy = rx - t * ex, ry - t * ey
    return (dx * dx + dy * dy).min(axis=(0, 1))
