"""Convex polyhedra in 3D given by vertex sets: hulls, exact intersection and exact distance.

Obstacles and link shapes in 3D are convex hulls of finite point sets (paper eq. 13-15, p = 3).
This module answers, with scipy's Qhull and closed forms only (no LP, no QP, no GJK), the three
questions the independent checks ask of such sets:

* :func:`convex_hull`: the hull itself, of any affine dimension (a point, a segment, a flat
  polygon or a solid), as half-spaces, vertices, boundary triangles and edges;
* :func:`polyhedra_intersect`: do two hulls share a point (touching counts);
* :func:`polyhedron_distance` and :func:`polyhedron_signed_distance`: the Euclidean distance
  between two hulls, and the penetration depth (the shortest translation that separates them)
  when they overlap.

Method. conv(A) and conv(B) meet exactly when the origin lies in conv(A - B), the hull of the
s k vertex differences a_i - b_j (the Minkowski difference), and their distance is the
distance from the origin to that hull: min |a - b| over a in conv(A), b in conv(B) equals
min |x| over x in conv(A) - conv(B) = conv(A - B). Qhull gives the facets of conv(A - B); the
origin is inside when it is on the inner side of every facet plane, where its penetration
depth is the distance to the nearest facet plane; outside, the nearest point of the hull is
either the foot of the origin on a facet it sees (when that foot lies in the facet) or on an
edge of such a facet (a point-segment distance). Lower-dimensional differences (segments,
coplanar sets, single points, parallel flat sets) are handled in their affine hull, found by
an SVD: the distance then adds the origin's offset from that hull in quadrature.

Why not the separating-axis test of :mod:`planner.geometry.planar`: it enumerates cross
products of all vertex differences, O((s + k)^4) axes in 3D, which measured 170 ms for two
8-vertex polyhedra and 29 s for two 32-vertex ones; this module takes ~0.1 ms and ~1 ms
(``planner bench geometry3d``). Face normals and edge-edge cross products of the two hulls
(O(F + E1 E2) axes) would also be exact, but measured 2.5x slower at 8 vertices and 40x at 32
in numpy, and they need the degenerate cases handled separately; the Minkowski hull gives
intersection, distance and depth from one Qhull call.

Tolerances. Coordinates carry rounding of about 1e-16 of their magnitude, and Qhull's planes
about 1e-15 of it; a set whose extent along a direction is below ``FLAT_TOL`` (1e-11) of its
largest coordinate is treated as flat in that direction (its thickness then enters the
answers as an error of at most that size).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from planner.errors import InputError
from planner.geometry.points import as_points

__all__ = [
    "FLAT_TOL",
    "ConvexPolytope",
    "convex_hull",
    "polyhedra_intersect",
    "polyhedron_distance",
    "polyhedron_signed_distance",
]

FLAT_TOL = 1e-11
"""An extent below this fraction of the largest coordinate magnitude counts as zero (flat)."""

_Array = NDArray[np.float64]


@dataclass(frozen=True)
class ConvexPolytope:
    """conv(points) for a finite point set in R^3, of affine dimension 0, 1, 2 or 3.

    All arrays are in the input's frame and length unit.

    Attributes:
        vertices: (v, 3) the extreme points (a subset of the input points).
        indices: (v,) their rows in the input.
        dim: the affine dimension: 0 a point, 1 a segment, 2 a flat convex polygon, 3 a solid.
        equations: (f, 4) rows [n, d] with |n| = 1; the hull is exactly the set of x with
            n . x + d <= 0 for every row. A solid has its outward facet planes (Qhull's
            triangulated facets: coplanar triangles repeat a plane); a flat polygon its in-plane
            edge normals and its plane twice (n and -n); a segment and a point their bounding
            planes along the set and both ways along the directions normal to it.
        triangles: (t, 3) rows of ``vertices``: the boundary triangles, counter-clockwise seen
            from outside (dim 3); a fan triangulation of the polygon (dim 2); empty otherwise.
        edges: (e, 2) rows of ``vertices``: the hull's edges (dim 3: the diagonals that Qhull's
            triangulation adds inside flat faces are left out); the polygon's sides (dim 2); the
            segment (dim 1); empty for a point.
        size: the largest coordinate magnitude of the input (the scale of its rounding).
    """

    vertices: _Array
    indices: NDArray[np.int64]
    dim: int
    equations: _Array
    triangles: NDArray[np.int64]
    edges: NDArray[np.int64]
    size: float

    def contains(self, points: Any, *, tol: float = 1e-9) -> NDArray[np.bool_]:
        """(m,) True where a point lies in the hull, up to ``tol`` times max(1, size).

        Args:
            points: (m, 3) or (3,) points, same frame and unit as the hull.
            tol: relative slack; 0 asks for exact membership (up to the planes' rounding).
        """
        x = np.atleast_2d(as_points("points", np.atleast_2d(points), dim=3))
        slack = tol * max(1.0, self.size)
        return np.all(x @ self.equations[:, :3].T + self.equations[:, 3] <= slack, axis=1)

    def signed_distance(self, point: Any) -> float:
        """Distance from ``point`` (3,) to the hull; inside a solid, minus the distance to its
        boundary (0 inside a flat or lower-dimensional hull, which has no interior)."""
        x = as_points("point", np.reshape(np.asarray(point, dtype=float), (1, -1)), dim=3)[0]
        return _signed_distance(self, x)


def _frame(points: _Array, size: float) -> tuple[_Array, _Array, _Array]:
    """(centre, basis (3, dim), normals (3, 3 - dim)) of the affine hull of ``points``.

    A principal direction belongs to the hull when the points' extent along it exceeds
    ``FLAT_TOL * size``; the rest are normal to it (the set is flat along them).
    """
    centre = points.mean(axis=0)
    rel = points - centre
    _, _, vt = np.linalg.svd(rel, full_matrices=False)
    extent = np.ptp(rel @ vt.T, axis=0)
    dim = int(np.sum(extent > FLAT_TOL * size))
    return centre, vt[:dim].T, vt[dim:].T


def convex_hull(points: Any, *, name: str = "points") -> ConvexPolytope:
    """The convex hull of a 3D point set, whatever its affine dimension.

    Args:
        points: (m, 3) array-like, m >= 1, finite.
        name: the argument's name, used in error messages.

    Returns:
        The :class:`ConvexPolytope`: half-spaces, vertices, triangles and edges.

    Raises:
        InputError: not an (m, 3) array of finite numbers (the message starts with ``name``).
    """
    pts = as_points(name, points, dim=3)
    return _hull(pts, float(np.abs(pts).max()), edges=True)


def _hull(pts: _Array, size: float, *, edges: bool = False) -> ConvexPolytope:
    """The hull; a solid's edges only when asked (the distance does not need them)."""
    centre, basis, normals = _frame(pts, max(size, np.finfo(float).tiny))
    dim = basis.shape[1]
    if dim == 3:
        try:
            return _solid(pts, size, edges)
        except QhullError:  # thinner than Qhull's precision allows: treat it as flat
            dim = 2
            basis, normals = basis[:, :2], np.column_stack([basis[:, 2:], normals])
    if dim == 2:
        try:
            return _polygon(pts, size, centre, basis, normals)
        except QhullError:
            dim = 1
            basis, normals = basis[:, :1], np.column_stack([basis[:, 1:], normals])
    if dim == 1:
        return _segment(pts, size, centre, basis[:, 0], normals)
    return _point(pts, size)


def _solid(pts: _Array, size: float, with_edges: bool) -> ConvexPolytope:
    hull = ConvexHull(pts)
    idx = np.asarray(hull.vertices, dtype=np.int64)
    where = np.full(pts.shape[0], -1, dtype=np.int64)
    where[idx] = np.arange(idx.size)
    tri = where[hull.simplices]
    eq = np.asarray(hull.equations, dtype=float)
    verts = pts[idx]
    # Orient every triangle counter-clockwise seen from outside (Qhull does not).
    a, b, c = verts[tri[:, 0]], verts[tri[:, 1]], verts[tri[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), eq[:, :3]) < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    if not with_edges:
        return ConvexPolytope(verts, idx, 3, eq, tri, np.zeros((0, 2), dtype=np.int64), size)
    # Edges: each triangle side once; a side between two coplanar triangles is a diagonal.
    sides = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    owner = np.tile(np.arange(tri.shape[0]), 3)
    key = np.sort(sides, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, owner = key[order], owner[order]
    first = np.ones(key.shape[0], dtype=bool)
    first[1:] = np.any(key[1:] != key[:-1], axis=1)
    starts = np.flatnonzero(first)
    uniq = key[starts]
    # Each side of a closed triangulated surface is shared by exactly two triangles.
    n1, n2 = eq[owner[starts], :3], eq[owner[np.minimum(starts + 1, key.shape[0] - 1)], :3]
    keep = np.einsum("ij,ij->i", n1, n2) < 1.0 - 1e-12
    return ConvexPolytope(verts, idx, 3, eq, tri, uniq[keep], size)


def _polygon(pts: _Array, size: float, centre: _Array, basis: _Array,
             normals: _Array) -> ConvexPolytope:
    hull = ConvexHull((pts - centre) @ basis)  # 2D: vertices come counter-clockwise
    idx = np.asarray(hull.vertices, dtype=np.int64)
    eq2 = np.asarray(hull.equations, dtype=float)
    n3 = eq2[:, :2] @ basis.T  # in-plane edge normals in 3D (unit: basis is orthonormal)
    rows = [np.column_stack([n3, eq2[:, 2] - n3 @ centre])]
    rows += [_slab(pts, m) for m in normals.T]
    v = idx.size
    tri = np.column_stack([np.zeros(v - 2, dtype=np.int64), np.arange(1, v - 1),
                           np.arange(2, v)])
    edges = np.column_stack([np.arange(v), np.roll(np.arange(v), -1)])
    return ConvexPolytope(pts[idx], idx, 2, np.vstack(rows), tri, edges, size)


def _slab(pts: _Array, m: _Array) -> _Array:
    """The two planes n . x + d <= 0 that bound the points along the unit m, both ways (for a
    set flat along m they are one plane to rounding, and every input point satisfies them)."""
    t = pts @ m
    return np.array([[*m, -float(t.max())], [*(-m), float(t.min())]])


def _segment(pts: _Array, size: float, centre: _Array, line: _Array,
             normals: _Array) -> ConvexPolytope:
    t = (pts - centre) @ line
    lo, hi = int(np.argmin(t)), int(np.argmax(t))
    rows = np.vstack([_slab(pts, m) for m in (line, *normals.T)])
    idx = np.array([lo, hi], dtype=np.int64)
    return ConvexPolytope(pts[idx], idx, 1, rows,
                          np.zeros((0, 3), dtype=np.int64), np.array([[0, 1]]), size)


def _point(pts: _Array, size: float) -> ConvexPolytope:
    rows = np.vstack([_slab(pts, m) for m in np.eye(3)])
    return ConvexPolytope(pts[:1], np.array([0], dtype=np.int64), 0, rows,
                          np.zeros((0, 3), dtype=np.int64), np.zeros((0, 2), dtype=np.int64),
                          size)


# --------------------------------------------------------------------------- distance


def _point_segments(x: _Array, s0: _Array, s1: _Array) -> _Array:
    """Distances from the point x (q,) to the segments [s0, s1] (e, q), elementwise."""
    d = s1 - s0
    dd = np.einsum("ij,ij->i", d, d)
    t = np.where(dd > 0, np.einsum("ij,ij->i", x - s0, d) / np.where(dd > 0, dd, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(x - (s0 + t[:, None] * d), axis=1)


def _facets_distance(pts: _Array, tri: NDArray[np.int64], eq: _Array, x: _Array) -> float:
    """Signed distance from x (3,) to the solid whose boundary triangles are rows of ``pts``
    with outward planes ``eq`` (either orientation of the triangles)."""
    s = eq[:, :3] @ x + eq[:, 3]
    worst = float(s.max())
    if worst <= 0.0:
        return worst  # inside: the nearest facet plane holds the nearest boundary point
    seen = s > 0.0  # the nearest point lies on a facet that x sees
    tri, n, s = tri[seen], eq[seen, :3], s[seen]
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    foot = x - s[:, None] * n
    # The foot lies in its triangle when it is on the same side of all three sides.
    w = [np.einsum("ij,ij->i", np.cross(q - p, foot - p), n) for p, q in ((a, b), (b, c), (c, a))]
    inside = ((w[0] >= 0) & (w[1] >= 0) & (w[2] >= 0)) | ((w[0] <= 0) & (w[1] <= 0) & (w[2] <= 0))
    best = float(s[inside].min()) if inside.any() else np.inf
    sides = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    return min(best, float(_point_segments(x, pts[sides[:, 0]], pts[sides[:, 1]]).min()))


def _origin_distance(pts: _Array, size: float) -> float:
    """Signed distance from the origin to conv(pts): one Qhull call and no hull object when
    the set is solid (the common case, kept lean: it is the 3D intersection test's cost)."""
    _, basis, _ = _frame(pts, max(size, np.finfo(float).tiny))
    if basis.shape[1] == 3:
        try:
            hull = ConvexHull(pts)
        except QhullError:
            pass
        else:
            return _facets_distance(pts, hull.simplices, hull.equations, np.zeros(3))
    return _signed_distance(_hull(pts, size), np.zeros(3))


def _signed_distance(poly: ConvexPolytope, x: _Array) -> float:
    """Distance from x (3,) to the hull (minus the depth inside a solid)."""
    v = poly.vertices
    if poly.dim == 3:
        return _facets_distance(v, poly.triangles, poly.equations, x)
    if poly.dim == 2:
        e = poly.edges
        inplane = poly.equations[: e.shape[0]]
        s = inplane[:, :3] @ x + inplane[:, 3]
        normal = poly.equations[e.shape[0], :3]
        off = float(normal @ (x - v[0]))
        if float(s.max()) <= 0.0:
            return abs(off)
        foot = x - off * normal
        d2 = float(_point_segments(foot, v[e[:, 0]], v[e[:, 1]]).min())
        return float(np.hypot(d2, off))
    if poly.dim == 1:
        return float(_point_segments(x, v[:1], v[1:2])[0])
    return float(np.linalg.norm(x - v[0]))


def _difference(a: _Array, b: _Array) -> tuple[_Array, float]:
    """The vertex differences a_i - b_j, (s k, 3), and the inputs' size (duplicates are
    harmless: Qhull skips points inside or on the hull)."""
    size = float(max(np.abs(a).max(), np.abs(b).max()))
    return (a[:, None, :] - b[None, :, :]).reshape(-1, 3), size


def _pair(a: Any, b: Any) -> tuple[_Array, _Array]:
    return as_points("a", a, dim=3), as_points("b", b, dim=3)


def polyhedron_signed_distance(a: Any, b: Any) -> float:
    """Distance between conv(a) and conv(b) in 3D; when they overlap, minus the penetration
    depth (the length of the shortest translation of b that leaves the two merely touching).

    Exact up to rounding (closed form on Qhull's hull of the vertex differences; module notes).
    The depth is 0 when conv(a) - conv(b) has no interior (both sets flat in one plane or in
    parallel planes, segments, points): a nudge off that plane separates them.

    Args:
        a, b: (s, 3) and (k, 3) point sets in one frame and length unit.

    Returns:
        The signed distance in the input's unit.

    Raises:
        InputError: a bad point set (named ``a`` or ``b``).
    """
    a, b = _pair(a, b)
    diff, size = _difference(a, b)
    value = _origin_distance(diff, size)
    if np.any(np.all(diff == 0.0, axis=1)):  # a shared vertex: touching, exactly
        return min(0.0, value)
    return value


def polyhedron_distance(a: Any, b: Any) -> float:
    """Euclidean distance between conv(a) and conv(b) in 3D (0 when they meet).

    The 3D counterpart of :func:`planner.geometry.polygon_distance`: a closed form, exact up to
    rounding, sharing no code with the QP of :mod:`planner.distance` (the tests' oracle for it).

    Args:
        a, b: (s, 3) and (k, 3) point sets in one frame and length unit.

    Raises:
        InputError: a bad point set (named ``a`` or ``b``).

    Example:
        >>> cube = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
        >>> round(polyhedron_distance(cube, [(4.0, 5.0, 0.5)]), 12)
        5.0
    """
    return max(0.0, polyhedron_signed_distance(a, b))


def polyhedra_intersect(a: Any, b: Any, *, tol: float = 1e-9) -> bool:
    """True when conv(a) and conv(b) share a point in 3D (touching counts).

    Exact up to rounding, independent of every LP and QP of the package; the fast path of
    :func:`planner.geometry.convex_hulls_intersect` for p = 3.

    Args:
        a, b: (s, 3) and (k, 3) point sets in one frame and length unit.
        tol: hulls whose Euclidean distance is at most ``tol`` times the scene's size
            (max(1, largest coordinate magnitude)) count as touching.

    Raises:
        InputError: a bad point set (named ``a`` or ``b``) or a negative or non-finite tol.
    """
    a, b = _pair(a, b)
    if not (np.isfinite(tol) and tol >= 0.0):
        raise InputError(f"tol: expected a finite number >= 0, got {tol!r}")
    slack = tol * max(1.0, float(np.abs(a).max()), float(np.abs(b).max()))
    # Cheap exact exits first: any axis along which the sets are apart separates them.
    gap = np.maximum(b.min(axis=0) - a.max(axis=0), a.min(axis=0) - b.max(axis=0))
    if float(gap.max()) > slack:
        return False
    axis = b.mean(axis=0) - a.mean(axis=0)  # the centres' direction: most often separating
    length = float(np.linalg.norm(axis))
    if length > 0.0 and float((b @ axis).min() - (a @ axis).max()) > slack * length:
        return False
    diff, size = _difference(a, b)
    if np.any(np.all(diff == 0.0, axis=1)):
        return True  # a vertex of one is a vertex of the other
    return _origin_distance(diff, size) <= slack
