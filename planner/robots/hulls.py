"""Convex vertex sets that contain a link's collision geometry, with few vertices.

The describing function J (eq. 16-18) is an LP over the vertices of a link's convex hull, so
its cost grows with the vertex count, and the true hull of a Panda collision mesh has 102-152
vertices. :func:`containing_hull` returns a polytope with at most ``max_vertices`` vertices that
**contains** the source points' convex hull, by construction:

* it is the intersection of half-spaces ``{x : d . x <= h(d)}`` whose offsets are the support
  values ``h(d) = max_p d . p`` of the source points along unit directions ``d``; each such
  half-space contains every source point, so their intersection contains the hull (it is
  simplified only outward);
* the planes are chosen among a fixed candidate set (the principal axes, the hull's own facet
  planes (its 256 largest facets) and 128 directions spread over the sphere), starting from the
  box along the principal axes: greedily, each step cuts off the polytope's vertex farthest
  from the hull with the candidate plane (of the 12 that cut it deepest) that leaves the
  smallest largest protrusion, then the smallest volume, while the vertex count stays within
  the budget; then planes are swapped (drop one, grow again) while that score falls. The
  largest protrusion (how far the polytope reaches beyond the mesh: what a clearance measured
  on it loses) comes first because a thin spike costs little volume but a lot of clearance.
  Deterministic: the same points give the same polytope.

:func:`geometry_points` gives each URDF collision element as points whose hull contains it:
mesh vertices as loaded by coal's mesh loader (the loader Pinocchio and coal use, so the hull
contains exactly what a coal distance check measures), the 8 corners of a box, and
circumscribed polytopes of cylinders and spheres (their faces tangent to the round surface).
"""

from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.errors import InputError
from planner.robots.description import Box, Collision, Cylinder, Mesh, Sphere

__all__ = ["ContainingHull", "containing_hull", "geometry_points", "sphere_directions"]

FloatArray = npt.NDArray[np.float64]

_DIRECTIONS = 128  # spread candidate directions, besides the hull's facet normals
_FACETS = 256  # the largest facets of the hull whose planes are candidates
_TRIES = 12  # candidates judged exactly per greedy step, deepest cut first
_PASSES = 6  # swap passes at most
_ROUND_SEGMENTS = 16  # sides of the polygon circumscribing a cylinder's circle
_SPHERE_PLANES = 32  # tangent planes of the polytope circumscribing a sphere


@dataclass(frozen=True, eq=False)
class ContainingHull:
    """A convex polytope (m) that contains a point set's convex hull.

    Attributes:
        vertices: (v, 3), v <= the budget asked for; the polytope is their convex hull.
        normals, offsets: (f, 3) and (f,): the polytope is ``{x : normals @ x <= offsets}``;
            every row is a support plane of the source points (it touches their hull).
        volume: the polytope's volume (m^3).
        source_volume: the volume (m^3) of the source points' convex hull.
        source_vertices: the number of vertices of that hull.
        protrusion: the largest distance (m) of a polytope point from the source hull (the
            Hausdorff distance from the polytope to the hull: at a vertex).
    """

    vertices: FloatArray
    normals: FloatArray
    offsets: FloatArray
    volume: float
    source_volume: float
    source_vertices: int
    protrusion: float

    @property
    def volume_excess(self) -> float:
        """volume / source_volume - 1: 0 for the exact hull."""
        return self.volume / self.source_volume - 1.0


def sphere_directions(count: int) -> FloatArray:
    """``count`` unit vectors spread evenly over the sphere (a Fibonacci lattice), (count, 3)."""
    i = np.arange(count) + 0.5
    polar = np.arccos(1.0 - 2.0 * i / count)
    azimuth = np.pi * (1.0 + 5.0**0.5) * i
    return np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar),
                            np.cos(polar)])


def geometry_points(collision: Collision) -> FloatArray:
    """Points (m, k x 3, in the link frame) whose convex hull contains the element's shape."""
    shape = collision.geometry
    if isinstance(shape, Box):
        half = np.asarray(shape.size) / 2.0
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        local = corners * half
    elif isinstance(shape, Cylinder):
        k = _ROUND_SEGMENTS
        angle = 2 * np.pi * np.arange(k) / k
        radius = shape.radius / np.cos(np.pi / k)  # the polygon's sides touch the circle
        ring = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
        local = np.vstack([np.column_stack([ring, np.full(k, z)])
                           for z in (-shape.length / 2, shape.length / 2)])
    elif isinstance(shape, Sphere):
        from scipy.spatial import HalfspaceIntersection

        d = sphere_directions(_SPHERE_PLANES)
        cut = HalfspaceIntersection(np.column_stack([d, -np.full(len(d), shape.radius)]),
                                    np.zeros(3))
        local = cut.intersections
    elif isinstance(shape, Mesh):
        local = _mesh_vertices(shape)
    else:  # pragma: no cover - the reader makes only the four kinds
        raise TypeError(shape)
    return collision.origin.apply(local)


def _mesh_vertices(mesh: Mesh) -> FloatArray:
    try:
        import coal
    except ImportError:  # pragma: no cover - depends on the environment
        raise ImportError("reading collision meshes needs coal: pip install 'planner[spatial]'"
                          ) from None
    model = coal.MeshLoader().load(mesh.path, np.asarray(mesh.scale, dtype=float))
    points = np.array(model.vertices(), dtype=float).reshape(-1, 3)
    if points.shape[0] == 0:
        raise InputError(f"mesh {mesh.path!r}: has no vertices")
    return points


def containing_hull(points: npt.ArrayLike, max_vertices: int) -> ContainingHull:
    """A polytope with at most ``max_vertices`` (>= 8) vertices containing ``points`` (k x 3).

    When the points' own hull has few enough vertices it is returned as it is; otherwise see
    the module docstring. Answers are kept (the same points and budget come back with every
    arm built from the same URDF); their arrays are read-only.

    Raises:
        InputError: fewer than 8 vertices asked for, or the points span no volume (a flat
            or degenerate shape).
    """
    if isinstance(max_vertices, bool) or not isinstance(max_vertices, (int, np.integer)):
        raise InputError(f"max_vertices: must be an integer, got {max_vertices!r}")
    if max_vertices < 8:
        raise InputError(f"max_vertices: must be at least 8 (a box), got {max_vertices}")
    p = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
    key = (hashlib.sha256(p.tobytes()).hexdigest(), int(max_vertices))
    with _LOCK:
        found = _KEPT.get(key)
    if found is None:
        found = _fit(p, int(max_vertices))
        for array in (found.vertices, found.normals, found.offsets):
            array.flags.writeable = False
        with _LOCK:
            _KEPT[key] = found
            while len(_KEPT) > _KEEP:
                _KEPT.pop(next(iter(_KEPT)))
    return found


_KEEP = 256  # hulls kept (a few KB each)
_KEPT: dict[tuple[str, int], ContainingHull] = {}
_LOCK = threading.Lock()


def _fit(p: FloatArray, max_vertices: int) -> ContainingHull:
    from scipy.spatial import ConvexHull, QhullError  # imported here: slow, and only 3D needs it

    try:
        hull = ConvexHull(p)
    except QhullError:
        raise InputError("points: span no volume (flat or degenerate geometry)") from None
    source = p[hull.vertices]
    if len(source) <= max_vertices:
        return ContainingHull(source.copy(), hull.equations[:, :3].copy(),
                              -hull.equations[:, 3].copy(), float(hull.volume),
                              float(hull.volume), len(source), 0.0)

    centre = source.mean(axis=0)  # strictly inside a full-dimensional hull
    _, axes = np.linalg.eigh(np.cov((source - centre).T))
    # The hull's facet planes (a fine mesh has thousands: the largest, where the surface is
    # flat, are the ones worth a plane), then directions spread over the sphere.
    corners = p[hull.simplices]
    areas = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                    corners[:, 2] - corners[:, 0]), axis=1)
    largest = np.argsort(-areas, kind="stable")[:_FACETS]
    candidates = np.vstack([axes.T, -axes.T, hull.equations[largest, :3],
                            sphere_directions(_DIRECTIONS)])
    candidates /= np.linalg.norm(candidates, axis=1, keepdims=True)
    _, first = np.unique(np.round(candidates, 9), axis=0, return_index=True)
    candidates = candidates[np.union1d(np.arange(6), first)]  # the box planes stay first
    support = (candidates @ source.T).max(axis=1)
    facets, facet_offsets = hull.equations[:, :3], -hull.equations[:, 3]
    budget = int(max_vertices)

    known: dict[frozenset[int], tuple[float, float, FloatArray] | None] = {}

    def evaluate(rows: list[int], bounded: bool = False
                 ) -> tuple[float, float, FloatArray] | None:
        """(protrusion, volume, vertices) of a plane set; None if unbounded or over budget
        (``bounded``: the caller knows it is bounded). The protrusion here is the largest
        distance of a vertex beyond a facet plane of the source hull (a lower bound of its
        distance to the hull, exact where the nearest hull point is on a facet): cheap, and it
        ranks spikes right."""
        key = frozenset(rows)
        if key not in known:
            found = _polytope(candidates[rows], support[rows], centre, bounded)
            if found is None or len(found[0]) > budget:
                known[key] = None
            else:
                out = (found[0] @ facets.T - facet_offsets).max(axis=1)
                known[key] = (float(out.max()), found[1], found[0])
        return known[key]

    def step(rows: list[int], current: tuple[float, float, FloatArray]
             ) -> tuple[list[int], tuple[float, float, FloatArray]] | None:
        """The best plane to add: among those cutting the worst vertex off (only they can
        lower the largest protrusion), the deepest few, judged exactly."""
        vertices = current[2]
        worst = vertices[np.argmax((vertices @ facets.T - facet_offsets).max(axis=1))]
        depth = candidates @ worst - support
        depth[rows] = -np.inf
        best = None
        for k in np.argsort(-depth, kind="stable")[:_TRIES]:
            if depth[k] <= 0:
                break
            found = evaluate([*rows, int(k)], bounded=True)  # a cut keeps it bounded
            if found is not None and (best is None or found[:2] < best[1][:2]):
                best = ([*rows, int(k)], found)
        return best

    def grow(rows: list[int], current: tuple[float, float, FloatArray]
             ) -> tuple[list[int], tuple[float, float, FloatArray]]:
        while (found := step(rows, current)) is not None and found[1][:2] < current[:2]:
            rows, current = found
        return rows, current

    start = evaluate(list(range(6)), bounded=True)
    assert start is not None  # the box along the principal axes
    chosen, current = grow(list(range(6)), start)
    for _ in range(_PASSES):  # swap: drop a plane, grow again; keep what lowers the score
        improved = False
        for i in range(len(chosen)):
            rest = chosen[:i] + chosen[i + 1:]
            reduced = evaluate(rest)
            if reduced is None:
                continue
            rows, found = grow(rest, reduced)
            if found[:2] < current[:2]:
                chosen, current, improved = rows, found, True
                break
        if not improved:
            break

    vertices = current[2]
    return ContainingHull(vertices, candidates[chosen].copy(), support[chosen].copy(),
                          current[1], float(hull.volume), len(source),
                          _protrusion(vertices, hull.equations))


def _polytope(normals: FloatArray, offsets: FloatArray, interior: FloatArray, bounded: bool
              ) -> tuple[FloatArray, float] | None:
    """(vertices, volume) of ``{x : normals x <= offsets}`` (``interior`` strictly inside), or
    None when the set is unbounded (the normals do not surround the origin)."""
    from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

    if not bounded:
        try:
            around = ConvexHull(normals)
        except QhullError:
            return None  # coplanar normals: unbounded
        if not (around.equations[:, 3] < -1e-9).all():
            return None
    points = HalfspaceIntersection(np.column_stack([normals, -offsets]), interior).intersections
    polytope = ConvexHull(points)
    return points[polytope.vertices], float(polytope.volume)


def _protrusion(vertices: FloatArray, equations: FloatArray) -> float:
    """max over ``vertices`` of the Euclidean distance to ``{x : A x + b <= 0}`` (a hull)."""
    import daqp

    a, b = np.ascontiguousarray(equations[:, :3]), -equations[:, 3]
    worst = 0.0
    for v in vertices:
        if (a @ v - b).max() <= 0:
            continue
        # min 1/2 |x - v|^2 s.t. A x <= b
        x, _, flag, _ = daqp.solve(np.eye(3), -v, a, b, np.full(len(b), -1e30),
                                   np.zeros(len(b), dtype=np.int32))
        if flag < 1:  # pragma: no cover - a 3-variable projection on a bounded hull
            raise RuntimeError(f"daqp could not project a hull vertex (flag {flag})")
        worst = max(worst, float(np.linalg.norm(np.asarray(x) - v)))
    return worst
