"""Spatial arms' collision geometry from their URDF, measured with coal: the independent check.

The rollout of a spatial arm is checked for collisions against the arm's own collision geometry
as its URDF describes it, loaded by Pinocchio (``buildModelFromUrdf``, ``buildGeomFromUrdf``
with ``COLLISION``, ``buildReducedModel`` for fixed joints, SRDF pairs through
``removeCollisionPairs``) and measured by coal's GJK/EPA. It shares no code with the
controller's model (planner.robots) or with the convex vertex sets the controller avoids; a
separating-plane certificate computed here in NumPy bounds every answer of coal that is used
(library GJKs are known to return wrong distances on some inputs).

:class:`ArmCollision`
    ``ArmCollision.panda()`` or ``ArmCollision.from_urdf(urdf, srdf=...)``. The configuration
    q (N, n) is in radians, its columns in :attr:`ArmCollision.joint_names` order: Pinocchio's
    depth-first order of the kinematic tree, for a serial chain the URDF chain order from the
    base (the Panda: ``panda_joint1`` .. ``panda_joint7``; its finger joints fixed at 0).
    Every length is in the URDF's unit (metres, by the URDF specification) and every point in
    the URDF's root (world) frame.

:meth:`ArmCollision.obstacle_clearance`, :meth:`ArmCollision.self_clearance`
    Per sample, the least distance and the pair that attains it, between the bodies (Pinocchio's
    collision geometry objects) and convex polyhedral obstacles (vertex lists; static, or
    translating: their vertices at each sample), and between the body pairs that the SRDF does
    not disable (pairs on one joint cannot move relative to each other and are left out).

Bodies. A link's collision mesh whose convex hull stands off the mesh by at most ``convex_tol``
(1 mm; ``hull_gap`` per body, sampled on the hull's facets) is measured as that hull (kind
``"convex mesh"``, built by coal's own Qhull): a solid, so that a body inside an obstacle is
found, and conservative by at most ``hull_gap``. The Panda's nine meshes all are (their hulls
stand off them by at most 0.35 mm: the tessellation's sag). Other meshes are measured as their
triangle surfaces (kind ``"mesh"``: coal's BVH, ~10x slower), made solid by a containment test
(a point of the other shape inside the closed mesh, by ray parity). Boxes are their eight
corners; spheres, capsules and cylinders stay coal's primitives.

Certificate. For coal's witness points p (on the first shape) and o (on the second) and the
unit n = (o - p) / |o - p|, the first shape lies below the plane n . x = max_s n . v_s and the
second above n . x = min_k n . f_k, so, whatever coal did::

    lower = min_k n . f_k - max_s n . v_s  <=  D  <=  |o - p| + dist(p, first) + dist(o, second)
                                                     = upper

(dist(p, shape) is 0 when the witness lies in its shape, a closed form otherwise). Near
contact the rounding of a short o - p tilts n; the facet normals and edge cross products of the
hulls at the witnesses, each a valid direction, give the exact bound there. Per sample and
pair: a bounding-sphere bound first; the plane bound where that does not clear the sample's
least distance; an exact re-measure (planner.geometry.polyhedra) where even that does not, or
where coal's number lies below its own certified bound. So the reported minimum is certified
to ``tol`` (1e-9 of the pair's size, the radius of the sphere around both bounding spheres)
on every sample where the shapes are polytopes. A contact (coal's distance <= 0) is certified
by a witness (or their midpoint) lying in both shapes to that tolerance, else re-measured; a
negative distance is coal's EPA penetration depth (the contact is certified, the depth is not).
For ``"mesh"`` bodies the plane bound holds for the mesh's hull: it certifies a sample only
where the nearest points lie on the hull (elsewhere ``certified`` is False and the distance is
coal's); curved primitives have closed-form support functions but no exact re-measure.

Stride. ``stride=k`` measures every k-th sample and the last; from a measured sample j a point
of body b has moved by at most sum_i rho_bi |q_i - q_ji| at sample m, where rho_bi bounds its
distance from joint i's axis (the chain's link offsets from joint i to b plus b's bounding
radius, whatever the configuration), and an obstacle by its translation. Each pair's certified
lower bound at j, less both motions, bounds the pair at m; a skipped sample whose bound (the
least over its pairs, each from the better of its two measured neighbours) is not positive is
measured too, so a stride never
skips a collision.

Screen. coal measures a ``"mesh"`` pair on its BVH in 0.1-3 ms, a convex pair in ~1 us (and
reading its answer into Python costs ~2 us more). With ``screen=True`` (the default), per
sample, every pair gets a certified lower bound B, its bounding spheres'. The convex pairs are
taken first, in increasing B, each measured only while B is within twice the certificate's
tolerance of the least distance so far (on the Panda, ~3 of 51 body-box pairs a sample); then
each mesh pair whose B does not clear that distance gets the better of B and the plane bound
(above) along coal's GJK witnesses on the pair's convex hulls (~10 us; a mesh lies in its hull,
and the bound holds whatever GJK answered), and the mesh pairs are measured on their meshes, in
increasing B, under the same rule. After the certificate, each screened
pair's B must exceed by that tolerance the largest least distance the certificate held at its
sample (that rises where coal's minimum was wrong); a pair that fails is measured and the
sample certified again. A screened pair thus can neither attain the minimum nor touch, and it
takes no part in the certificate of the others: distances, pairs, contacts and upper bounds
are the all-mesh reference's (``screen=False``) bit for bit, wherever coal's mesh distances
are no lower than the certified bounds (where one is, coal is wrong, and only the screened
answer is right); a screened pair's per-pair distance is NaN and its bound is B. The swept
bound of a stride is built on the strided samples' per-pair bounds, so there only the spheres
screen (where they decide, the reference's bound is the sphere bound too): the skipped
samples' bounds are the reference's as well. Elsewhere a screened pair's B can only raise a
sample's least certified bound (``lower``), so ``certified`` can only gain samples. Measured in
the README ("3D geometry and the URDF collision check").

Measured: ``planner bench geometry3d`` and the README (9f15836, screened: the Panda against 3
boxes ~71 us a sample, its 44 self pairs ~72 us; unscreened, coal alone on the self pairs ~125
us; the shared 2-core EPYC).
"""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.errors import InputError
from planner.geometry.points import as_points
from planner.geometry.polyhedra import (
    ConvexPolytope,
    convex_hull,
    polyhedron_signed_distance,
)

__all__ = [
    "PIP_HINT",
    "ArmCollision",
    "CertifiedDistance",
    "Clearance",
    "CollisionBody",
    "ConvexShape",
    "certified_distance",
    "convex_shape",
    "panda_paths",
]

PIP_HINT = 'pip install "planner[spatial]"'
"""How to install the optional 3D stack (Pinocchio with coal, example-robot-data)."""

_Array = NDArray[np.float64]
_GJK_TOL = 1e-12  # coal's relative GJK tolerance (its default 1e-6 failed the certificate on
# 34 % of nearly parallel box faces, measured; 1e-12 on none of 810 adversarial pairs)
_CONVEX_TOL = 1e-3  # m: a mesh whose hull stands off it by at most this is checked as the hull
_SUPPORTED = ("convex mesh", "mesh", "box", "sphere", "capsule", "cylinder")


def _backend() -> tuple[Any, Any]:
    """(pinocchio, coal), or an ImportError that says how to install them."""
    try:
        import pinocchio
    except ImportError as exc:
        raise ImportError(
            f"planner.geometry.spatial needs Pinocchio and coal ({exc}); install the 3D stack "
            f"with: {PIP_HINT}") from None
    import coal  # Pinocchio's wheels depend on coal

    return pinocchio, coal


def panda_paths() -> tuple[Path, Path, Path]:
    """(URDF, SRDF, package directory) of the Franka Panda bundled by example-robot-data.

    Raises:
        ImportError: example-robot-data is not installed (the message gives the pip command).
    """
    import importlib.util

    for root in _share_dirs():
        robot = root / "example-robot-data" / "robots" / "panda_description"
        if (robot / "urdf" / "panda.urdf").is_file():
            return robot / "urdf" / "panda.urdf", robot / "srdf" / "panda.srdf", root
    found = importlib.util.find_spec("example_robot_data") is not None
    raise ImportError("the Panda's description files were not found"
                      + (" (example-robot-data is importable but has no panda_description)"
                         if found else "") + f"; install them with: {PIP_HINT}")


def _share_dirs() -> list[Path]:
    """Where cmeel wheels (example-robot-data) keep data: <site-packages>/cmeel.prefix/share."""
    import site
    import sys

    roots = [*site.getsitepackages(), site.getusersitepackages(), *sys.path]
    return [Path(r) / "cmeel.prefix" / "share" for r in dict.fromkeys(roots) if r]


# --------------------------------------------------------------------------- convex shapes


@dataclass(frozen=True, eq=False)
class ConvexShape:
    """A convex vertex set prepared once for coal and for the certificate, in its own frame.

    Attributes:
        hull: the set's :class:`~planner.geometry.polyhedra.ConvexPolytope` (scipy's Qhull).
        geometry: the coal ``Convex`` of the same hull.
    """

    hull: ConvexPolytope
    geometry: Any

    @property
    def vertices(self) -> _Array:
        """(v, 3) the hull's vertices, in the shape's frame."""
        return self.hull.vertices


def convex_shape(vertices: Any, *, name: str = "vertices") -> ConvexShape:
    """A :class:`ConvexShape` of conv(vertices): any affine dimension (a flat plate, a segment
    and a point are convex shapes too).

    Raises:
        InputError: not an (s, 3) array of finite numbers (the message starts with ``name``).
        ImportError: coal is not installed.
    """
    hull = convex_hull(vertices, name=name)
    _, coal = _backend()
    return ConvexShape(hull, _coal_convex(coal, hull))


def _coal_convex(coal: Any, hull: ConvexPolytope) -> Any:
    points = coal.StdVec_Vec3s()
    for p in hull.vertices:
        points.append(np.array(p, dtype=float))
    tris = coal.StdVec_Triangle()
    for a, b, c in hull.triangles:
        tris.append(coal.Triangle(int(a), int(b), int(c)))
    return coal.Convex(points, tris)


@dataclass(frozen=True)
class CertifiedDistance:
    """The distance between two convex shapes, bracketed by the separating-plane certificate.

    Attributes:
        value: the distance, in the shapes' length unit; 0 when they meet.
        lower, upper: certified bounds: lower <= true distance <= upper, and
            upper - lower <= tol times the pair's size.
        point_a, point_b: (3,) closest points on a and on b, world frame.
        source: ``"coal"``, or ``"planner.distance"`` when coal's answer failed the
            certificate and the pair was solved again by planner.distance's certified QP.
    """

    value: float
    lower: float
    upper: float
    point_a: _Array
    point_b: _Array
    source: str


def _pose(name: str, pose: Any) -> tuple[_Array, _Array]:
    if pose is None:
        return np.eye(3), np.zeros(3)
    try:
        rot, trans = (np.asarray(x, dtype=float) for x in pose)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected (R (3, 3), t (3,)) or None") from None
    if rot.shape != (3, 3) or trans.shape != (3,) or not (np.isfinite(rot).all()
                                                         and np.isfinite(trans).all()):
        raise InputError(f"{name}: expected a finite rotation (3, 3) and translation (3,), "
                         f"got shapes {rot.shape} and {trans.shape}")
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9) or np.linalg.det(rot) < 0:
        raise InputError(f"{name}: the rotation is not orthonormal with det +1")
    return rot, trans


def certified_distance(
    a: ConvexShape, b: ConvexShape, *, pose_a: Any = None, pose_b: Any = None,
    tol: float = 1e-9,
) -> CertifiedDistance:
    """Distance between two convex shapes by coal's GJK, certified; planner.distance if not.

    Args:
        a, b: shapes from :func:`convex_shape` (build them once; poses change per call).
        pose_a, pose_b: (R, t) placing each shape's frame in the world (x_world = R x + t),
            or None for the identity.
        tol: certificate tolerance, relative to the pair's size (half the largest width of
            their joint bounding box).

    Returns:
        The :class:`CertifiedDistance`, world frame. coal's answer is kept when the plane
        bound brackets it to ``tol`` (or, for a contact, when a witness lies in both shapes);
        otherwise the pair is solved again by :func:`planner.distance.euclidean_distance`.
    """
    _, coal = _backend()
    ra, ta = _pose("pose_a", pose_a)
    rb, tb = _pose("pose_b", pose_b)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    req.gjk_tolerance = _GJK_TOL
    d = coal.distance(a.geometry, coal.Transform3s(ra, ta), b.geometry, coal.Transform3s(rb, tb),
                      req, res)
    pa, pb = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2())
    va, vb = a.vertices @ ra.T + ta, b.vertices @ rb.T + tb
    size = _pair_size(va, vb)
    lower, upper = _bracket(a.hull, (ra, ta), b.hull, (rb, tb), va, vb, d, pa, pb, tol * size)
    lower = max(lower, 0.0)
    if upper - lower <= tol * size:  # any value in the bracket is right to tol: keep coal's
        value = min(max(float(d), lower), upper)
        return CertifiedDistance(value, lower, upper, pa, pb, "coal")
    from planner.distance import euclidean_distance  # the certified QP (controller's D)

    r = euclidean_distance(va, vb)
    slack = 1e-9 * size
    return CertifiedDistance(r.value, max(r.value - slack, 0.0), r.value + slack, r.link_point,
                             r.obstacle_point, "planner.distance")


def _pair_size(va: _Array, vb: _Array) -> float:
    """Half the largest width of the pair's bounding box (planner.distance's L)."""
    hi = np.maximum(va.max(axis=0), vb.max(axis=0))
    lo = np.minimum(va.min(axis=0), vb.min(axis=0))
    return max(0.5 * float((hi - lo).max()), np.finfo(float).tiny)


def _bracket(ha: ConvexPolytope, pose_a: tuple[_Array, _Array], hb: ConvexPolytope,
             pose_b: tuple[_Array, _Array], va: _Array, vb: _Array, d: float, pa: _Array,
             pb: _Array, slack: float) -> tuple[float, float]:
    """(lower, upper) on the distance of two posed hulls from coal's answer (module notes).

    upper = |pb - pa| plus how far each witness lies outside its hull (0 on it), for any
    witnesses; lower = the plane gap along n = (pb - pa) / |pb - pa| (-inf without a direction).
    A claimed contact is certified (0, e) by a witness or their midpoint lying within
    e <= ``slack`` of both hulls in all (the true distance is then at most e).
    """
    (ra, ta), (rb, tb) = pose_a, pose_b
    if d <= 0.0:
        for x in (pa, pb, 0.5 * (pa + pb)):
            near = (_hull_outside(ha, (ra.T @ (x - ta))[None])[0]
                    + _hull_outside(hb, (rb.T @ (x - tb))[None])[0])
            if near <= slack:
                return 0.0, float(near)
    w = pb - pa
    length = float(np.linalg.norm(w))
    upper = (length + _hull_outside(ha, (ra.T @ (pa - ta))[None])[0]
             + _hull_outside(hb, (rb.T @ (pb - tb))[None])[0])
    lower = -np.inf
    if length > 0.0:
        n = w / length
        lower = float((vb @ n).min() - (va @ n).max())
    if upper - max(lower, 0.0) > slack:
        lower = max(lower, _refined_lower(ha, pose_a, hb, pose_b, va, vb, pa, pb))
    return lower, float(upper)


def _hull_outside(hull: ConvexPolytope, x: _Array) -> _Array:
    """How far each point x (m, 3) lies outside the hull: 0 inside, its largest plane
    violation when that is at rounding level (64 ulp of the hull's size), else the exact
    distance (closed form)."""
    viol = (x @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1)
    out = np.maximum(viol, 0.0)
    for m in np.flatnonzero(viol > 64 * np.finfo(float).eps * max(1.0, hull.size)):
        out[m] = max(hull.signed_distance(x[m]), 0.0)
    return out


def _refined_lower(ha: ConvexPolytope, pose_a: tuple[_Array, _Array], hb: ConvexPolytope,
                   pose_b: tuple[_Array, _Array], va: _Array, vb: _Array, pa: _Array,
                   pb: _Array) -> float:
    """A sharper plane bound for a pair whose witnesses are very close.

    Near contact pb - pa is short and the rounding of the witnesses tilts its direction (by
    ~1e-16 / |pb - pa|), which costs the plane bound that tilt times the hulls' extent. The
    true separating direction is a facet normal of either hull at its witness (vertex-face and
    face-face contacts) or the cross product of an edge of each at the witnesses (edge-edge):
    each is tried, and the best bound kept (every unit direction gives a valid one).
    """
    (ra, ta), (rb, tb) = pose_a, pose_b
    la, lb = ra.T @ (pa - ta), rb.T @ (pb - tb)
    cands = [pb - pa]
    edges = []
    for hull, rot, x, sign in ((ha, ra, la, 1.0), (hb, rb, lb, -1.0)):
        tol = 1e-9 * max(1.0, hull.size)
        plane = hull.equations[:, :3] @ x + hull.equations[:, 3]
        on = np.abs(plane) <= tol
        cands += list(sign * hull.equations[on, :3] @ rot.T)
        # A witness deep inside the hull (a non-convex mesh's, in a hollow of it) lies farther
        # than 2 tol from every facet plane, so from every edge: none is near, none is tried.
        if hull.edges.size and not plane.max() < -2.0 * tol:
            p0, p1 = hull.vertices[hull.edges[:, 0]], hull.vertices[hull.edges[:, 1]]
            e = p1 - p0
            t = np.clip(np.einsum("ij,ij->i", x - p0, e) / np.maximum(
                np.einsum("ij,ij->i", e, e), 1e-300), 0.0, 1.0)
            near = np.linalg.norm(x - (p0 + t[:, None] * e), axis=1) <= tol
            edges.append(e[near] @ rot.T)
        else:
            edges.append(np.zeros((0, 3)))
    if edges[0].size and edges[1].size:
        cross = _cross(edges[0][:, None], edges[1][None]).reshape(-1, 3)
        cands += list(cross) + list(-cross)
    n = np.array(cands, dtype=float)
    norm = np.linalg.norm(n, axis=1)
    n = n[norm > 0] / norm[norm > 0, None]
    if n.size == 0:
        return -np.inf
    return float(((vb @ n.T).min(axis=0) - (va @ n.T).max(axis=0)).max())


# --------------------------------------------------------------------------- the arm


@dataclass(frozen=True)
class CollisionBody:
    """One collision geometry object of the arm, as the check measures it.

    Attributes:
        name: Pinocchio's geometry object name (the URDF link name and an index, e.g.
            ``"panda_link4_0"``).
        link: the URDF link it belongs to.
        kind: ``"convex mesh"`` (measured as its hull), ``"mesh"`` (its triangles, made
            solid), ``"box"``, ``"sphere"``, ``"capsule"`` or ``"cylinder"``.
        hull_gap: for a mesh, how far its convex hull stands off it (m, URDF unit; the largest
            distance to the mesh of points sampled on the hull's facets): a ``"convex mesh"``
            body's distances are smaller than the mesh's by at most this. 0 for primitives.
        vertices: (v, 3) the points the certificate's plane bound runs over, in the body's
            frame (the mesh's vertices, a box's corners; empty for curved primitives).
    """

    name: str
    link: str
    kind: str
    hull_gap: float
    vertices: _Array = field(repr=False)


@dataclass(frozen=True)
class Clearance:
    """Per sample, the least distance over pairs of shapes and the pair that attains it.

    Attributes:
        distance: (N,) the least distance (URDF unit, m): > 0 apart, 0 touching, < 0 coal's
            EPA penetration depth (the contact is certified, the depth is not).
        pair: (N,) the index into ``pairs`` of the pair that attains it.
        pairs: (P,) the pairs measured, as (body name, other name): the other is a body
            (self pairs) or an obstacle.
        per_pair: (N, P) every pair's distance, same convention; NaN where ``screened``.
        lower, upper: (N,) certified bounds on the least distance (module notes): where
            ``certified`` holds, upper - lower <= tol times the pair's size.
        certified: (N,) the certificate holds for the sample.
        exact: (N, P) True where the pair was measured again exactly (coal's answer failed or
            did not clear the sample's minimum).
        measured: (N,) False where a ``stride`` skipped the sample because the swept-distance
            bound from its measured neighbours proves it free (module notes): there
            ``distance``, ``per_pair`` and ``upper`` are NaN, ``pair`` is -1 and ``lower`` is
            that bound (> 0).
        screened: (N, P) True where a pair with a ``"mesh"`` body was not measured because a
            certified lower bound (its bounding spheres, or the plane bound of its convex
            hull's distance: the mesh lies in its hull) exceeds the sample's least distance
            by more than the certificate's tolerance (module notes): the pair cannot attain
            the minimum, and does not touch.
    """

    distance: _Array
    pair: NDArray[np.int64]
    pairs: tuple[tuple[str, str], ...]
    per_pair: _Array
    lower: _Array
    upper: _Array
    certified: NDArray[np.bool_]
    exact: NDArray[np.bool_]
    measured: NDArray[np.bool_]
    screened: NDArray[np.bool_]

    @property
    def collides(self) -> NDArray[np.bool_]:
        """(N,) the collision verdict: distance <= 0 (never at a skipped sample: proven free)."""
        return self.distance <= 0.0

    @property
    def clearance(self) -> _Array:
        """(N,) the least distance clipped at 0 where measured, the certified swept bound (a
        lower bound) where a stride skipped the sample."""
        return np.where(self.measured, np.maximum(self.distance, 0.0), self.lower)

    def names(self, k: int) -> tuple[str, str]:
        """The pair (body, other) that attains the least distance at sample k."""
        return self.pairs[int(self.pair[k])]


@dataclass
class _Body:
    info: CollisionBody
    geometry: Any  # the coal geometry measured
    hull: ConvexPolytope | None  # local hull (convex kinds: the shape; "mesh": its hull)
    tris: _Array | None  # (t, 3, 3) local triangles ("mesh" kind)
    support: Any  # (n_local (N, 3)) -> (N,) max over the body of n . x, local frame
    centre: _Array  # bounding sphere, local frame
    radius: float
    screen: Any = None  # "mesh" kind: the coal Convex of its hull (the cheap query that bounds
    # the mesh's distances from below: the mesh lies in its hull)
    hull_support: Any = None  # "mesh" kind: the support over the hull's vertices (the mesh's)
    tri_spheres: Any = None  # "mesh" kind: _triangle_spheres(tris), kept for _mesh_distance


@dataclass
class _Obstacle:
    name: str
    shape: ConvexShape
    offsets: _Array  # (N, 3) translation of the base vertices at each sample
    centre: _Array
    radius: float


class ArmCollision:
    """The arm's collision geometry from its URDF (Pinocchio) and its distances (coal).

    Build with :meth:`from_urdf` or :meth:`panda`; then :meth:`obstacle_clearance` and
    :meth:`self_clearance` take a batch of configurations q (N, n), radians, columns in
    :attr:`joint_names` order. Not thread-safe (it keeps Pinocchio's data buffers).
    """

    def __init__(self, *, model: Any, geom: Any, joints: tuple[str, ...], shapes: str,
                 convex_tol: float, source: str) -> None:
        pin, coal = _backend()
        self._pin, self._coal = pin, coal
        self._model = model
        self._data = model.createData()
        self.joint_names: tuple[str, ...] = joints
        """Names of the joints that q drives, in q's column order."""
        self.source = source
        self._jq = [(model.idx_qs[model.getJointId(j)], model.nqs[model.getJointId(j)])
                    for j in joints]
        self.lower_limits = np.array([model.lowerPositionLimit[i] if nq == 1 else -np.inf
                                      for i, nq in self._jq])
        self.upper_limits = np.array([model.upperPositionLimit[i] if nq == 1 else np.inf
                                      for i, nq in self._jq])
        self._bodies = [_make_body(coal, model, g, shapes, convex_tol, source)
                        for g in geom.geometryObjects]
        for g, body in zip(geom.geometryObjects, self._bodies, strict=True):
            g.geometry = body.geometry  # what coal measures: the hull, the mesh, the corners
        self.bodies: tuple[CollisionBody, ...] = tuple(b.info for b in self._bodies)
        """The collision geometry objects, in Pinocchio's order."""
        self._geom = geom
        self._gdata = _geometry_data(pin, geom)
        self.self_pairs: tuple[tuple[int, int], ...] = tuple(
            (int(p.first), int(p.second)) for p in geom.collisionPairs)
        """Body index pairs measured by :meth:`self_clearance` (all but the SRDF's disabled
        pairs and pairs rigidly attached to one joint)."""

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_urdf(
        cls, urdf: str | os.PathLike[str], *, srdf: str | os.PathLike[str] | None = None,
        package_dirs: Sequence[str | os.PathLike[str]] = (), joints: Sequence[str] | None = None,
        locked: Mapping[str, float] | None = None, shapes: str = "auto",
        convex_tol: float = _CONVEX_TOL,
    ) -> ArmCollision:
        """Load the arm's collision geometry with Pinocchio.

        Args:
            urdf: the URDF file.
            srdf: an SRDF whose ``disable_collisions`` entries remove self pairs; without one
                every pair of bodies on different, non-adjacent joints is measured (links on
                adjacent joints meet at their joint by construction).
            package_dirs: where ``package://`` mesh paths resolve (the URDF's folder and its
                parents are searched too).
            joints: the joints q drives, in q's column order; default every revolute,
                continuous and prismatic joint not in ``locked``, in Pinocchio's order.
            locked: joints fixed at the given position (m or rad); default every joint not in
                ``joints`` at 0.
            shapes: ``"auto"`` (meshes within ``convex_tol`` of their hull as the hull, others
                as meshes), ``"hull"`` (every mesh as its hull: faster, conservative) or
                ``"mesh"`` (every mesh as triangles).
            convex_tol: m (URDF unit): see ``shapes``.

        Raises:
            InputError: a missing file, an unknown joint, an unsupported geometry, bad
                ``shapes`` (the message names the argument).
            ImportError: Pinocchio or coal is not installed (the message gives the pip command).
        """
        pin, _ = _backend()
        path = Path(urdf)
        if not path.is_file():
            raise InputError(f"urdf: no such file: {path}")
        if srdf is not None and not Path(srdf).is_file():
            raise InputError(f"srdf: no such file: {srdf}")
        if shapes not in ("auto", "hull", "mesh"):
            raise InputError(f"shapes: expected 'auto', 'hull' or 'mesh', got {shapes!r}")
        if not (np.isfinite(convex_tol) and convex_tol >= 0):
            raise InputError(f"convex_tol: expected a length >= 0, got {convex_tol!r}")
        dirs = [str(Path(d)) for d in package_dirs] + [str(p) for p in path.resolve().parents]
        try:
            full = pin.buildModelFromUrdf(str(path))
            geom = pin.buildGeomFromUrdf(full, str(path), pin.COLLISION, package_dirs=dirs)
        except (RuntimeError, ValueError) as exc:
            raise InputError(f"urdf: Pinocchio could not load {path}: {exc}") from None
        movable = [full.names[j] for j in range(1, full.njoints)
                   if full.joints[j].nq > 0]
        locked = dict(locked or {})
        for name in locked:
            if name not in movable:
                raise InputError(f"locked: no movable joint {name!r} in {path.name}")
        if joints is None:
            joints = [j for j in movable if j not in locked
                      and _is_revolute(full.joints[full.getJointId(j)])]
        joints = [str(j) for j in joints]
        for name in joints:
            if name not in movable:
                raise InputError(f"joints: no movable joint {name!r} in {path.name}; movable: "
                                 f"{', '.join(movable)}")
            if name in locked:
                raise InputError(f"joints: {name!r} is also in locked")
        to_lock = [j for j in movable if j not in joints]
        q_ref = pin.neutral(full)
        for name in to_lock:
            jid = full.getJointId(name)
            if full.joints[jid].nq != 1:
                raise InputError(f"locked: joint {name!r} has {full.joints[jid].nq} "
                                 "coordinates; only 1-coordinate joints can be locked")
            q_ref[full.idx_qs[jid]] = float(locked.get(name, 0.0))
        if to_lock:
            model, geom = pin.buildReducedModel(full, geom, [full.getJointId(j) for j in to_lock],
                                                q_ref)
        else:
            model = full
        # Pairs on one joint cannot move relative to each other: addAllCollisionPairs leaves
        # them out. Links on adjacent joints meet at their joint by construction (MoveIt's
        # rule, and planner.robots.SpatialArm's: the controller's pairs and these must agree),
        # whether or not an SRDF says so (the Kinova's lists no pair at all); the SRDF's
        # disable_collisions entries go too.
        geom.addAllCollisionPairs()
        objs = geom.geometryObjects
        kept = [(int(p.first), int(p.second)) for p in geom.collisionPairs
                if not (model.parents[objs[p.first].parentJoint] == objs[p.second].parentJoint
                        or model.parents[objs[p.second].parentJoint]
                        == objs[p.first].parentJoint)]
        geom.removeAllCollisionPairs()  # (removeCollisionPair one by one misses some)
        for a, b in kept:
            geom.addCollisionPair(pin.CollisionPair(a, b))
        if srdf is not None:
            pin.removeCollisionPairs(model, geom, str(srdf))
        return cls(model=model, geom=geom, joints=tuple(joints), shapes=shapes,
                   convex_tol=convex_tol, source=str(path))

    @classmethod
    def panda(cls, *, shapes: str = "auto", convex_tol: float = _CONVEX_TOL) -> ArmCollision:
        """The Franka Panda of example-robot-data: 7 joints, fingers fixed at 0, its SRDF."""
        urdf, srdf, share = panda_paths()
        return cls.from_urdf(urdf, srdf=srdf, package_dirs=[share],
                             locked={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
                             shapes=shapes, convex_tol=convex_tol)

    # ------------------------------------------------------------------ kinematics

    def _configurations(self, q: Any) -> _Array:
        """q (N, n) or (n,) in joint_names order -> Pinocchio's q (N, nq)."""
        try:
            arr = np.array(q, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"q: not an array of numbers ({exc})") from None
        if arr.ndim == 1:
            arr = arr[None]
        n = len(self.joint_names)
        if arr.ndim != 2 or arr.shape[1] != n or arr.shape[0] == 0:
            raise InputError(f"q: expected shape (N, {n}) (columns {', '.join(self.joint_names)})"
                             f", got {np.shape(q)}")
        if not np.isfinite(arr).all():
            bad = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise InputError(f"q: non-finite value (NaN or inf) in sample {bad}")
        out = np.tile(self._pin.neutral(self._model), (arr.shape[0], 1))
        for col, (i, nq) in enumerate(self._jq):
            if nq == 1:
                out[:, i] = arr[:, col]
            else:  # continuous joint: Pinocchio stores (cos, sin)
                out[:, i], out[:, i + 1] = np.cos(arr[:, col]), np.sin(arr[:, col])
        return out

    def placements(self, q: Any) -> tuple[_Array, _Array]:
        """World poses of every body at one configuration q (n,): R (B, 3, 3), t (B, 3), with
        x_world = R x_body + t."""
        qp = self._configurations(q)
        if qp.shape[0] != 1:
            raise InputError(f"q: expected one configuration ({len(self.joint_names)},)")
        rot, trans = self._poses(qp)
        return rot[0], trans[0]

    def _poses(self, qp: _Array) -> tuple[_Array, _Array]:
        pin, model, data, geom, gd = self._pin, self._model, self._data, self._geom, self._gdata
        nb = len(self._bodies)
        rot = np.empty((qp.shape[0], nb, 3, 3))
        trans = np.empty((qp.shape[0], nb, 3))
        for k, qk in enumerate(qp):
            pin.forwardKinematics(model, data, qk)
            pin.updateGeometryPlacements(model, data, geom, gd)
            rot[k], trans[k] = _read_poses(gd, nb)
        return rot, trans

    # ------------------------------------------------------------------ distances

    def obstacle_clearance(self, q: Any, obstacles: Sequence[Any], *,
                           names: Sequence[str] | None = None, tol: float = 1e-9,
                           stride: int = 1, screen: bool = True) -> Clearance:
        """Least distance per sample between the bodies and convex obstacles, certified.

        Args:
            q: (N, n) configurations, radians, columns in :attr:`joint_names` order.
            obstacles: K vertex sets: each (k, 3) (static) or (N, k, 3) (its vertices at each
                sample: translations of the first sample's, as a moving obstacle of a problem
                file has), world frame, URDF unit (m).
            names: the obstacles' names (default ``"obstacles[j]"``).
            tol: the certificate's tolerance, relative to a pair's size.
            stride: 1 (default) measures every sample; k > 1 measures every k-th and the
                last, then every skipped sample that the swept-distance bound from its
                measured neighbours does not prove free (so no collision is ever skipped).
            screen: True (default): a pair with a ``"mesh"`` body is measured on its mesh only
                where its certified hull bound does not prove it farther than the sample's
                least distance (module notes: the same distances, pairs and contacts; per
                pair NaN where screened); False: every pair on its mesh (the reference).

        Returns:
            The :class:`Clearance`; pairs are (body name, obstacle name).

        Raises:
            InputError: bad q, obstacles, names or tol (the message names the argument).
        """
        _check_tol(tol)
        _check_stride(stride)
        qp = self._configurations(q)
        obs = self._obstacles(obstacles, names, qp.shape[0])
        pin = self._pin
        geom = self._geom.copy()
        geom.removeAllCollisionPairs()
        nb = len(self._bodies)
        ids = []
        for o in obs:
            ids.append(geom.addGeometryObject(pin.GeometryObject(
                f"obstacle {o.name}", 0, pin.SE3.Identity(), o.shape.geometry)))
        pairs = [(b, j) for j in range(len(obs)) for b in range(nb)]
        for b, j in pairs:
            geom.addCollisionPair(pin.CollisionPair(b, ids[j]))
        moving = [(j, ids[j]) for j, o in enumerate(obs) if np.any(o.offsets != 0.0)]
        return self._strided(q, qp, geom, pairs, obs, moving, tol, stride, screen)

    def self_clearance(self, q: Any, *, tol: float = 1e-9, stride: int = 1,
                       screen: bool = True) -> Clearance:
        """Least distance per sample over the self pairs (:attr:`self_pairs`), certified.

        Args:
            q: (N, n) configurations, radians, columns in :attr:`joint_names` order.
            tol: the certificate's tolerance, relative to a pair's size.
            stride, screen: as in :meth:`obstacle_clearance`.
        """
        _check_tol(tol)
        _check_stride(stride)
        qp = self._configurations(q)
        return self._strided(q, qp, self._geom, list(self.self_pairs), None, [], tol, stride,
                             screen)

    # ------------------------------------------------------------------ stride

    def _strided(self, q: Any, qp: _Array, geom: Any, pairs: list[tuple[int, int]],
                 obs: list[_Obstacle] | None, moving: list[tuple[int, int]], tol: float,
                 stride: int, screen: bool) -> Clearance:
        """Every sample (stride 1), or every stride-th and the last, then each skipped
        sample the swept-distance bound does not prove free; the parts assembled."""
        n = qp.shape[0]
        # The screen by hulls changes the per-pair lower bounds of the screened pairs (they
        # become the hulls' bounds); the swept bound is built on the strided samples' ones, so
        # there only the bounding spheres screen (where they decide, the bound is theirs in
        # the reference too): the skipped samples' bounds stay the reference's, bit for bit.
        hulls, spheres = ("hulls", "spheres") if screen else ("", "")
        if stride == 1 or n <= 2:
            return self._measure(qp, geom, pairs, obs, moving, tol, np.arange(n), hulls)[0]
        angles = np.atleast_2d(np.asarray(q, dtype=float))
        picked = np.unique(np.r_[np.arange(0, n, stride), n - 1])
        first, low = self._measure(qp, geom, pairs, obs, moving, tol, picked, spheres)
        skipped = np.setdiff1d(np.arange(n), picked)
        bound = self._swept_bound(angles, pairs, obs, picked, low, skipped)
        again = skipped[bound <= 0.0]
        parts = [(picked, first)]
        if again.size:
            parts.append((again, self._measure(qp, geom, pairs, obs, moving, tol, again,
                                               hulls)[0]))
        free = skipped[bound > 0.0]
        npair = len(pairs)
        distance = np.full(n, np.nan)
        best = np.full(n, -1, dtype=np.int64)
        per_pair = np.full((n, npair), np.nan)
        lower = np.zeros(n)
        upper = np.full(n, np.nan)
        certified = np.zeros(n, dtype=bool)
        exact = np.zeros((n, npair), dtype=bool)
        screened = np.zeros((n, npair), dtype=bool)
        for idx, c in parts:
            distance[idx], best[idx], per_pair[idx] = c.distance, c.pair, c.per_pair
            lower[idx], upper[idx], certified[idx], exact[idx] = (c.lower, c.upper, c.certified,
                                                                  c.exact)
            screened[idx] = c.screened
        lower[free] = bound[bound > 0.0]
        measured = np.ones(n, dtype=bool)
        measured[free] = False
        return Clearance(distance, best, first.pairs, per_pair, lower, upper, certified, exact,
                         measured, screened)

    def _swept_bound(self, angles: _Array, pairs: list[tuple[int, int]],
                     obs: list[_Obstacle] | None, picked: NDArray[np.int64], low: _Array,
                     skipped: NDArray[np.int64]) -> _Array:
        """A certified lower bound on the least distance at each skipped sample.

        From a measured sample k, a point of body b has moved by at most sum_j rho_bj |q_j -
        q_kj| (rho_bj: the body's reach from joint j, module notes) and an obstacle by its
        translation; each pair's certified bound at k, less both motions, bounds the pair at
        the skipped sample. Each pair's bound is the better of its two measured neighbours'.
        """
        if not pairs:
            return np.full(skipped.size, np.inf)
        rho = self._reach()
        pos = np.searchsorted(picked, skipped)
        first = np.array([a for a, _ in pairs], dtype=np.int64)
        second = np.array([b for _, b in pairs], dtype=np.int64)
        best = np.full((skipped.size, len(pairs)), -np.inf)
        for nb in (picked[pos - 1], picked[np.minimum(pos, picked.size - 1)]):
            row = np.searchsorted(picked, nb)
            dq = np.abs(angles[skipped] - angles[nb])  # (S, n)
            moved = dq @ rho.T  # (S, B): how far each body may have moved
            if obs is None:
                other = moved[:, second]
            else:
                shift = np.stack([o.offsets for o in obs], axis=1)  # (N, K, 3)
                other = np.linalg.norm(shift[skipped] - shift[nb], axis=2)[:, second]
            # each pair from its better neighbour (tighter than the better neighbour's least)
            best = np.maximum(best, low[row] - moved[:, first] - other)
        return best.min(axis=1)

    def _reach(self) -> _Array:
        """(B, n) rho_bj: how far any point of body b may lie from joint j's axis (0 where
        joint j does not move b); for a prismatic joint 1 (its travel moves b by as much)."""
        model = self._model
        column = {model.getJointId(name): c for c, name in enumerate(self.joint_names)}
        rho = np.zeros((len(self._bodies), len(self.joint_names)))
        for b, g in enumerate(self._geom.geometryObjects):
            body = self._bodies[b]
            place = g.placement
            reach = float(np.linalg.norm(place.rotation @ body.centre + place.translation))
            reach += body.radius  # every point of b lies within this of its joint's origin
            j = g.parentJoint
            while j > 0:
                prismatic = not _is_revolute(model.joints[j])
                if j in column:
                    rho[b, column[j]] = 1.0 if prismatic else reach
                reach += float(np.linalg.norm(model.jointPlacements[j].translation))
                if prismatic and j in column:  # its travel lengthens every lever above it
                    c = column[j]
                    reach += max(abs(self.lower_limits[c]), abs(self.upper_limits[c]))
                j = model.parents[j]
        return rho

    def _obstacles(self, obstacles: Sequence[Any], names: Sequence[str] | None,
                   count: int) -> list[_Obstacle]:
        if isinstance(obstacles, (str, bytes)) or not hasattr(obstacles, "__len__"):
            raise InputError("obstacles: expected a sequence of vertex sets")
        if len(obstacles) == 0:
            raise InputError("obstacles: need at least one obstacle")
        if names is None:
            names = [f"obstacles[{j}]" for j in range(len(obstacles))]
        names = [str(n) for n in names]
        if len(names) != len(obstacles):
            raise InputError(f"names: {len(names)} names for {len(obstacles)} obstacles")
        out = []
        for j, raw in enumerate(obstacles):
            label = f"obstacles[{j}]"
            try:
                arr = np.array(raw, dtype=float)
            except (TypeError, ValueError) as exc:
                raise InputError(f"{label}: not an array of numbers ({exc})") from None
            if arr.ndim == 3:
                if arr.shape[0] != count:
                    raise InputError(f"{label}: {arr.shape[0]} samples of vertices for "
                                     f"{count} configurations")
                base = as_points(label, arr[0], dim=3)
                if not np.isfinite(arr).all():
                    raise InputError(f"{label}: non-finite coordinate (NaN or inf)")
                offsets = arr[:, 0] - base[0]
                drift = np.abs(arr - base[None] - offsets[:, None]).max()
                if drift > 1e-9 * max(1.0, float(np.abs(arr).max())):
                    raise InputError(f"{label}: the vertices must move by one translation per "
                                     "sample (a rigid, non-rotating motion)")
            else:
                base = as_points(label, arr, dim=3)
                offsets = np.zeros((count, 3))
            shape = convex_shape(base, name=label)
            centre = 0.5 * (shape.vertices.max(axis=0) + shape.vertices.min(axis=0))
            radius = float(np.linalg.norm(shape.vertices - centre, axis=1).max())
            out.append(_Obstacle(names[j], shape, offsets, centre, radius))
        return out

    def _measure(self, qp: _Array, geom: Any, pairs: list[tuple[int, int]],
                 obs: list[_Obstacle] | None, moving: list[tuple[int, int]], tol: float,
                 idx: NDArray[np.int64], screen: str = "") -> tuple[Clearance, _Array]:
        """coal on every pair at the samples idx (one Pinocchio call a sample), then the
        certificate; the Clearance of those samples and each pair's certified lower bound.
        ``screen``: "" every pair measured; "spheres" or "hulls": pairs with a ``"mesh"``
        body screened by their bounding spheres, or by those and their hulls
        (:meth:`_screened`)."""
        n = idx.size
        names = tuple((self.bodies[a].name, obs[b].name if obs is not None
                       else self.bodies[b].name) for a, b in pairs)
        if not pairs:
            empty = np.full(n, np.inf)
            return Clearance(empty, np.zeros(n, dtype=np.int64), names, np.zeros((n, 0)),
                             empty, empty, np.ones(n, dtype=bool), np.zeros((n, 0), dtype=bool),
                             np.ones(n, dtype=bool), np.zeros((n, 0), dtype=bool)), np.zeros((n, 0))
        if obs is not None:
            obs = [dataclasses.replace(o, offsets=o.offsets[idx]) for o in obs]
        offsets = [(gid, obs[j].offsets) for j, gid in moving] if obs is not None else []
        heavy = np.array([self._bodies[a].info.kind == "mesh" or (
            obs is None and self._bodies[b].info.kind == "mesh") for a, b in pairs])
        if screen:
            return self._screened(qp[idx], geom, pairs, obs, offsets, heavy, names, tol,
                                  screen == "hulls")
        raw = self._raw(qp[idx], geom, len(pairs), offsets)
        return self._certify(*raw[:2], pairs, obs, *raw[2:], names, tol)[:2]

    # ------------------------------------------------------------------ screening

    def _screened(self, qp: _Array, geom: Any, pairs: list[tuple[int, int]],
                  obs: list[_Obstacle] | None, moving: list[tuple[int, _Array]],
                  heavy: NDArray[np.bool_], names, tol: float, hulls: bool
                  ) -> tuple[Clearance, _Array]:
        """:meth:`_screened_raw`, the certificate on the pairs measured, then the check that
        makes the screen safe: every screened pair's bound must exceed, by the certificate's
        tolerance, the largest least distance the certificate held at its sample while it
        worked. A pair that fails is measured after all and the samples certified again (the
        certificate can raise a least distance where coal's minimum was wrong)."""
        gd = self._gdata if geom is self._geom else _geometry_data(self._pin, geom)
        rot, trans, dist, p1, p2, bound, screened = self._screened_raw(
            qp, geom, gd, pairs, obs, moving, heavy, tol, hulls)
        sphere, size = self._spheres(rot, trans, pairs, obs)
        bound = np.maximum(sphere, bound)  # the certificate's own sphere bounds (same bits)
        while True:
            c, low, top = self._certify(rot, trans, pairs, obs, dist, p1, p2, names, tol,
                                        screened, bound)
            late = screened & ~(bound > top[:, None] + tol * size)
            if not late.any():
                return c, low
            for k in np.flatnonzero(late.any(axis=1)):
                self._place(qp[k], geom, gd, moving, k)
                for i in np.flatnonzero(late[k]):
                    dist[k, i], p1[k, i], p2[k, i] = self._pair_distance(geom, gd, i)
                    screened[k, i] = False

    def _screened_raw(self, qp: _Array, geom: Any, gd: Any, pairs: list[tuple[int, int]],
                      obs: list[_Obstacle] | None, moving: list[tuple[int, _Array]],
                      heavy: NDArray[np.bool_], tol: float, hulls: bool
                      ) -> tuple[_Array, _Array, _Array, _Array, _Array, _Array,
                                 NDArray[np.bool_]]:
        """coal's answers as :meth:`_raw`, screened: per sample, the convex pairs in
        increasing bounding-sphere bound B, each measured unless B exceeds max(e, 0) by twice
        the tolerance (e: the least distance measured so far, lowered by each); then a bound
        B on each mesh pair (its bounding spheres; with ``hulls``, where those do not clear e,
        the better of them and the plane bound of its hull's distance, :meth:`_hull_bound`);
        then the mesh pairs in increasing B, each measured on its mesh (coal's BVH: 0.1-3 ms
        a pair) under the same rule. Returns poses, distances and witnesses (inf and NaN where
        screened), the hull bounds (N, P) (-inf where none was computed) and the screened
        pairs (N, P)."""
        n, nb, npair = qp.shape[0], len(self._bodies), len(pairs)
        dist = np.full((n, npair), np.inf)
        p1 = np.full((n, npair, 3), np.nan)
        p2 = np.full((n, npair, 3), np.nan)
        bound = np.full((n, npair), -np.inf)
        screened = np.zeros((n, npair), dtype=bool)
        rot = np.empty((n, nb, 3, 3))
        trans = np.empty((n, nb, 3))
        cheap, mesh = np.flatnonzero(~heavy), np.flatnonzero(heavy)
        first = np.array([a for a, _ in pairs], dtype=np.int64)
        second = np.array([b for _, b in pairs], dtype=np.int64)
        centres = np.array([b.centre for b in self._bodies])
        radii = np.array([b.radius for b in self._bodies])
        if obs is not None:
            o_centres = np.array([o.centre for o in obs])[second]  # (P, 3) at zero offset
            o_offsets = np.stack([o.offsets for o in obs], axis=1)[:, second]  # (N, P, 3)
            rb = np.array([o.radius for o in obs])[second]
        else:
            rb = radii[second]
        ra = radii[first]
        req = self._coal.DistanceRequest()
        req.gjk_tolerance = _GJK_TOL
        for k, qk in enumerate(qp):
            self._place(qk, geom, gd, moving, k)
            rot[k], trans[k] = _read_poses(gd, nb)
            # the bounding spheres of every pair (as _spheres): a lower bound, and its size
            world = np.einsum("bij,bj->bi", rot[k], centres) + trans[k]
            cb = world[second] if obs is None else o_centres + o_offsets[k]
            w = cb - world[first]
            gap = np.sqrt(np.einsum("ij,ij->i", w, w))
            low = gap - ra - rb
            slack = 2.0 * tol * np.maximum(0.5 * (gap + ra + rb), np.finfo(float).tiny)
            # Convex pairs in increasing sphere bound, each measured unless its bound clears
            # the least distance so far: the nearest pair is measured first, and most others
            # are then proven farther (reading one answer of coal into Python costs more than
            # coal's GJK itself). Python floats: this loop runs for every pair.
            e, lows, slacks, skip = np.inf, low.tolist(), slack.tolist(), []
            order = cheap[np.argsort(low[cheap], kind="stable")].tolist()
            widest = max(slacks) if slacks else 0.0
            for rank, i in enumerate(order):
                if lows[i] > e + widest:  # so are all that follow (their bounds are larger)
                    skip += order[rank:]
                    break
                if lows[i] > e + slacks[i]:
                    skip.append(i)
                    continue
                d, p1[k, i], p2[k, i] = self._pair_distance(geom, gd, i)
                dist[k, i] = d
                e = min(e, max(float(d), 0.0))
            screened[k, skip] = True
            if not mesh.size:
                continue
            for i in mesh[~(low[mesh] > e + slack[mesh])] if hulls else ():
                bound[k, i] = self._hull_bound(pairs[i], obs, rot[k], trans[k], k, req)
                low[i] = max(low[i], bound[k, i])
            for i in mesh[np.argsort(low[mesh], kind="stable")]:
                if low[i] > e + slack[i]:
                    screened[k, i] = True
                    continue
                dist[k, i], p1[k, i], p2[k, i] = self._pair_distance(geom, gd, i)
                e = min(e, max(float(dist[k, i]), 0.0))
        return rot, trans, dist, p1, p2, bound, screened

    def _hull_bound(self, pair: tuple[int, int], obs: list[_Obstacle] | None, rot: _Array,
                    trans: _Array, k: int, req: Any) -> float:
        """A certified lower bound on a mesh pair's distance at sample k from coal's GJK on
        the hulls (~10 us): the plane bound (module notes) along the hulls' witnesses, over
        the hulls' vertices (a mesh lies in its hull; the bound holds for any direction, so
        whatever GJK answered). -inf without a direction (the hulls overlap)."""
        coal = self._coal
        a, b = pair
        body = self._bodies[a]
        ra, ta = rot[a], trans[a]
        if obs is None:
            other = self._bodies[b]
            rb, tb = rot[b], trans[b]
            gb = other.geometry if other.screen is None else other.screen
        else:
            rb, tb = np.eye(3), obs[b].offsets[k]
            gb = obs[b].shape.geometry
        res = coal.DistanceResult()
        coal.distance(body.geometry if body.screen is None else body.screen,
                      coal.Transform3s(ra, ta), gb, coal.Transform3s(rb, tb), req, res)
        w = np.array(res.getNearestPoint2()) - np.array(res.getNearestPoint1())
        length = float(np.linalg.norm(w))
        if not (np.isfinite(length) and length > 0.0):
            return -np.inf
        n = w / length
        support = body.support if body.hull_support is None else body.hull_support
        top = float(support((ra.T @ n)[None])[0] + n @ ta)
        if obs is None:
            support = other.support if other.hull_support is None else other.hull_support
            bottom = float(n @ tb - support((rb.T @ -n)[None])[0])
        else:
            bottom = float((obs[b].shape.vertices @ n).min() + n @ tb)
        return bottom - top

    def _place(self, qk: _Array, geom: Any, gd: Any, moving: list[tuple[int, _Array]],
               k: int) -> None:
        """Pinocchio's body placements at configuration qk, the moving obstacles at row k."""
        pin = self._pin
        pin.forwardKinematics(self._model, self._data, qk)
        pin.updateGeometryPlacements(self._model, self._data, geom, gd)
        for idx, offsets in moving:
            gd.oMg[idx] = pin.SE3(np.eye(3), offsets[k])

    def _pair_distance(self, geom: Any, gd: Any, i: int) -> tuple[float, _Array, _Array]:
        """coal's distance and witnesses (world frame) of collision pair i, as placed."""
        r = self._pin.computeDistance(geom, gd, int(i))
        return r.min_distance, r.getNearestPoint1(), r.getNearestPoint2()  # new arrays

    def _raw(self, qp: _Array, geom: Any, npair: int, moving: list[tuple[int, _Array]]
             ) -> tuple[_Array, _Array, _Array, _Array, _Array]:
        """coal's answers: body poses R (N, B, 3, 3), t (N, B, 3), distances (N, P) and
        witness points on the first and second shape of each pair (N, P, 3), world frame."""
        pin = self._pin
        n, nb = qp.shape[0], len(self._bodies)
        gd = self._gdata if geom is self._geom else _geometry_data(pin, geom)
        model, data = self._model, self._data
        dist = np.empty((n, npair))
        p1 = np.empty((n, npair, 3))
        p2 = np.empty((n, npair, 3))
        rot = np.empty((n, nb, 3, 3))
        trans = np.empty((n, nb, 3))
        ident = np.eye(3)
        results = gd.distanceResults
        for k, qk in enumerate(qp):
            pin.forwardKinematics(model, data, qk)
            pin.updateGeometryPlacements(model, data, geom, gd)
            for idx, offsets in moving:
                gd.oMg[idx] = pin.SE3(ident, offsets[k])
            pin.computeDistances(geom, gd)
            dist[k] = [r.min_distance for r in results]
            p1[k] = [r.getNearestPoint1() for r in results]
            p2[k] = [r.getNearestPoint2() for r in results]
            rot[k], trans[k] = _read_poses(gd, nb)
        return rot, trans, dist, p1, p2

    # ------------------------------------------------------------------ certificate

    def _shapes(self, pair: tuple[int, int], obs: list[_Obstacle] | None, rot: _Array,
                trans: _Array, k: int) -> tuple[Any, _Array, _Array, Any, _Array, _Array]:
        """(shape a, R_a, t_a, shape b, R_b, t_b) of a pair at sample k."""
        a, b = pair
        if obs is None:
            return self._bodies[a], rot[k, a], trans[k, a], self._bodies[b], rot[k, b], trans[k, b]
        return self._bodies[a], rot[k, a], trans[k, a], obs[b], np.eye(3), obs[b].offsets[k]

    def _certify(self, rot, trans, pairs, obs, dist, p1, p2, names, tol, screened=None,
                 bound=None):
        """The certificate on coal's answers (module notes): (Clearance, each pair's certified
        lower bound (N, P), the largest least distance each sample held while certifying).
        Screening: ``screened`` (N, P) the pairs not measured, ``bound`` (N, P) certified
        lower bounds on the pairs' distances (-inf where none); None without a screen."""
        n, npair = dist.shape
        if screened is None:
            screened = np.zeros((n, npair), dtype=bool)
        per_pair = dist.copy()
        low = np.full((n, npair), -np.inf)  # certified lower bounds on each pair's clearance
        known = np.zeros((n, npair), dtype=bool)  # clearance known exactly (0 or re-measured)
        exact = np.zeros((n, npair), dtype=bool)
        sphere, sizes = self._spheres(rot, trans, pairs, obs)
        slack = tol * sizes
        # Bounding spheres or hulls apart: neither shape holds a point of the other (screening
        # only: without it the reference tests every pair, as it always did).
        apart = screened if bound is None else screened | (sphere > slack) | (bound > slack)
        touch = np.zeros((n, npair))  # for a certified contact: how near the common point is
        for i, pair in enumerate(pairs):
            for k in np.flatnonzero(dist[:, i] <= 0.0):  # contacts: a common point, or exact
                near = self._common_point(pair, obs, rot, trans, k, p1[k, i], p2[k, i],
                                          slack[k, i])
                if near is not None:
                    low[k, i], known[k, i], touch[k, i] = 0.0, True, near
                else:
                    self._remeasure(rot, trans, pair, obs, k, i, per_pair, low, known, exact)
            if self._bodies[pair[0]].info.kind == "mesh" or (
                    obs is None and self._bodies[pair[1]].info.kind == "mesh"):
                for k in np.flatnonzero((dist[:, i] > 0.0) & ~apart[:, i]):  # solid?
                    if self._contained(pair, obs, rot, trans, k):
                        per_pair[k, i], low[k, i], known[k, i], exact[k, i] = 0.0, 0.0, True, True
        # Separated pairs: bounding spheres first (cheap); the plane bound where a pair's
        # bound does not clear the sample's least distance; an exact re-measure where even
        # that does not (the pair could be the true minimum). Re-measures can raise the least
        # distance, so repeat until every pair clears it or is known.
        low = np.where(known, low, sphere)
        if bound is not None:
            low[screened] = bound[screened]  # with the sphere bound: its bits where that wins
            known |= screened  # a screened pair is proven farther than the minimum: left out
        planed = known.copy()
        refined = known.copy()
        stuck = np.zeros_like(known)  # no exact measure exists (curved or non-convex shapes)
        top = np.full(n, -np.inf)  # the largest least distance held (the screen's check)
        while True:
            clear = np.maximum(per_pair, 0.0)
            c_min = clear.min(axis=1)
            top = np.maximum(top, c_min)
            need = ~known & ~stuck & (low < c_min[:, None] - slack)
            # coal's number below its own certified bound: coal is wrong there; measure again.
            wrong = ~known & ~stuck & (low > clear + slack)
            for k, i in zip(*np.nonzero(wrong), strict=True):
                if not self._remeasure(rot, trans, pairs[i], obs, k, i, per_pair, low, known,
                                       exact):
                    stuck[k, i] = True
                    per_pair[k, i] = low[k, i]  # the certified bound is nearer the truth
            if wrong.any():
                continue
            todo = need & ~planed
            if todo.any():
                for i in np.flatnonzero(todo.any(axis=0)):
                    ks = todo[:, i]
                    bound = self._plane_bound(rot[ks], trans[ks], pairs[i], obs, ks,
                                              p1[ks, i], p2[ks, i], dist[ks, i])
                    low[ks, i] = np.maximum(low[ks, i], bound)
                planed |= todo
                continue
            if not need.any():
                break
            sharpen = need & ~refined
            if sharpen.any():
                for k, i in zip(*np.nonzero(sharpen), strict=True):
                    low[k, i] = max(low[k, i], self._sharper(pairs[i], obs, rot, trans, k,
                                                             p1[k, i], p2[k, i]))
                refined |= sharpen
                continue
            for k, i in zip(*np.nonzero(need), strict=True):
                if not self._remeasure(rot, trans, pairs[i], obs, k, i, per_pair, low, known,
                                       exact):
                    stuck[k, i] = True
        rows = np.arange(n)
        best = np.argmin(per_pair, axis=1)
        d_min = per_pair[rows, best]
        upper = np.maximum(d_min, 0.0) + touch[rows, best]
        for i in np.unique(best):
            ks = np.flatnonzero((best == i) & ~known[rows, best])
            if ks.size:
                upper[ks] = self._upper(pairs[i], obs, rot, trans, ks, p1[ks, i], p2[ks, i])
        lower = np.maximum(low.min(axis=1), 0.0)
        certified = upper - lower <= slack[rows, best]
        per_pair[screened] = np.nan  # not measured (its bound is in low)
        return Clearance(d_min, best.astype(np.int64), names, per_pair, lower, upper,
                         certified, exact, np.ones(n, dtype=bool), screened), \
            np.maximum(low, 0.0), top

    def _spheres(self, rot, trans, pairs, obs) -> tuple[_Array, _Array]:
        """(N, P) bounding-sphere lower bounds on each pair's distance, and each pair's size:
        the radius of the sphere around both bounding spheres (the certificate's L)."""
        centres = np.einsum("kbij,bj->kbi", rot, np.array([b.centre for b in self._bodies]))
        centres += trans
        radii = np.array([b.radius for b in self._bodies])
        bound = np.empty((rot.shape[0], len(pairs)))
        size = np.empty_like(bound)
        for i, (a, b) in enumerate(pairs):
            if obs is None:
                cb, rb = centres[:, b], radii[b]
            else:
                cb, rb = obs[b].centre + obs[b].offsets, obs[b].radius
            gap = np.linalg.norm(cb - centres[:, a], axis=1)
            bound[:, i] = gap - radii[a] - rb
            size[:, i] = 0.5 * (gap + radii[a] + rb)
        return bound, np.maximum(size, np.finfo(float).tiny)

    def _plane_bound(self, rot, trans, pair, obs, mask, pa, pb, d) -> _Array:
        """min over the other of n . x - max over body a of n . x, n from coal's witnesses
        (a valid lower bound for any unit n)."""
        a, b = pair
        w = pb - pa
        length = np.linalg.norm(w, axis=1)
        n = w / np.where(length > 0, length, 1.0)[:, None]
        top = self._bodies[a].support(np.einsum("kji,kj->ki", rot[:, a], n)) + np.einsum(
            "ki,ki->k", n, trans[:, a])
        if obs is None:
            bottom = -(self._bodies[b].support(np.einsum("kji,kj->ki", rot[:, b], -n))
                       - np.einsum("ki,ki->k", n, trans[:, b]))
        else:
            o = obs[b]
            bottom = (n @ o.shape.vertices.T).min(axis=1) + np.einsum("ki,ki->k", n,
                                                                       o.offsets[mask])
        out = bottom - top
        out[length == 0.0] = -np.inf  # no direction
        return out

    def _sharper(self, pair, obs, rot, trans, k, pa, pb) -> float:
        """:func:`_refined_lower` for one pair at one sample (-inf for curved primitives)."""
        sa, ra, ta, sb, rb, tb = self._shapes(pair, obs, rot, trans, k)
        ha = sa.hull
        hb = sb.shape.hull if isinstance(sb, _Obstacle) else sb.hull
        if ha is None or hb is None:
            return -np.inf
        va = sa.info.vertices @ ra.T + ta
        vb = (sb.shape.vertices if isinstance(sb, _Obstacle) else sb.info.vertices) @ rb.T + tb
        return _refined_lower(ha, (ra, ta), hb, (rb, tb), va, vb, pa, pb)

    def _remeasure(self, rot, trans, pair, obs, k, i, per_pair, low, known, exact) -> bool:
        """The pair's distance at sample k by the exact polyhedral closed form; False (and
        nothing changed) where a shape is not a polytope (a curved primitive, a non-convex
        mesh)."""
        a, b = pair
        for idx in (a,) if obs is not None else (a, b):
            if self._bodies[idx].info.kind not in ("convex mesh", "box"):
                return False
        va = self._world_vertices(a, rot[k], trans[k])
        vb = (self._world_vertices(b, rot[k], trans[k]) if obs is None
              else obs[b].shape.vertices + obs[b].offsets[k])
        value = polyhedron_signed_distance(va, vb)
        per_pair[k, i] = value
        low[k, i] = max(value, 0.0)
        known[k, i] = exact[k, i] = True
        return True

    def _world_vertices(self, b: int, rot: _Array, trans: _Array) -> _Array:
        return self._bodies[b].info.vertices @ rot[b].T + trans[b]

    def _common_point(self, pair, obs, rot, trans, k, pa, pb, slack) -> float | None:
        """e <= ``slack`` when one of coal's witnesses (or their midpoint) lies within e of
        both shapes in all (the pair's true distance is then at most e); else None."""
        sa, ra, ta, sb, rb, tb = self._shapes(pair, obs, rot, trans, k)
        for x in (pa, pb, 0.5 * (pa + pb)):
            near = self._off(sa, ra.T @ (x - ta)) + self._off(sb, rb.T @ (x - tb))
            if near <= slack:
                return near
        return None

    def _contained(self, pair, obs, rot, trans, k) -> bool:
        """Does one shape lie inside the other (a mesh's surface distance misses that)?"""
        sa, ra, ta, sb, rb, tb = self._shapes(pair, obs, rot, trans, k)
        xa, xb = ra @ _anchor(sa) + ta, rb @ _anchor(sb) + tb  # a point of each, world frame
        return self._inside(sb, rb.T @ (xa - tb)) or self._inside(sa, ra.T @ (xb - ta))

    @staticmethod
    def _inside(shape: Any, x: _Array) -> bool:
        if isinstance(shape, _Obstacle):
            return bool(shape.shape.hull.contains(x, tol=0.0)[0])
        if shape.info.kind == "mesh":
            return bool(shape.hull.contains(x, tol=0.0)[0]) and _inside_mesh(x, shape.tris)
        if shape.hull is not None:
            return bool(shape.hull.contains(x, tol=0.0)[0])
        return shape.support.outside(x) <= 0.0

    def _upper(self, pair, obs, rot, trans, ks, pa, pb) -> _Array:
        """Upper bounds on the pair's clearance at samples ks: |o - p| plus how far each
        witness lies outside its shape."""
        a, b = pair
        ra, ta = rot[ks, a], trans[ks, a]
        la = np.einsum("kji,kj->ki", ra, pa - ta)  # R^T (p - t): the body's frame
        if obs is None:
            rb, tb = rot[ks, b], trans[ks, b]
            lb, other = np.einsum("kji,kj->ki", rb, pb - tb), self._bodies[b]
        else:
            lb, other = pb - obs[b].offsets[ks], obs[b]
        return (np.linalg.norm(pb - pa, axis=1) + _outside(self._bodies[a], la)
                + _outside(other, lb))

    @staticmethod
    def _off(shape: Any, x: _Array) -> float:
        """How far the local point x lies outside a body or obstacle (0 inside it)."""
        return float(_outside(shape, x[None])[0])


def _outside(shape: Any, x: _Array) -> _Array:
    """How far each local point x (m, 3) lies outside a body or obstacle (0 inside it)."""
    if isinstance(shape, _Obstacle):
        return _hull_outside(shape.shape.hull, x)
    if shape.info.kind == "mesh":
        return _mesh_distance(x, shape.tris, shape.tri_spheres)
    if shape.hull is not None:
        return _hull_outside(shape.hull, x)
    return np.maximum([shape.support.outside(p) for p in x], 0.0)


# --------------------------------------------------------------------------- bodies


def _read_poses(gd: Any, nb: int) -> tuple[_Array, _Array]:
    """The first nb geometry objects' world rotations (nb, 3, 3) and translations (nb, 3) as
    placed: one 4 x 4 read a body (half the cost of reading rotation and translation apart)."""
    oMg = gd.oMg
    h = np.array([oMg[b].homogeneous for b in range(nb)])
    return h[:, :3, :3], h[:, :3, 3]


def _geometry_data(pin: Any, geom: Any) -> Any:
    """Pinocchio's GeometryData with coal's GJK tolerance tightened on every pair."""
    gd = pin.GeometryData(geom)
    for req in gd.distanceRequests:
        req.gjk_tolerance = _GJK_TOL
    return gd


def _check_stride(stride: int) -> None:
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise InputError(f"stride: expected an integer >= 1, got {stride!r}")


def _check_tol(tol: float) -> None:
    if not (isinstance(tol, (int, float)) and np.isfinite(tol) and tol > 0):
        raise InputError(f"tol: expected a number > 0, got {tol!r}")


def _is_revolute(joint: Any) -> bool:
    name = joint.shortname()
    return "Revolute" in name or (name.startswith("JointModelR") and "Prismatic" not in name)


def _make_body(coal: Any, model: Any, g: Any, shapes: str, convex_tol: float,
               source: str) -> _Body:
    link = model.frames[g.parentFrame].name if g.parentFrame < len(model.frames) else ""
    geo = g.geometry
    label = f"{source}: collision geometry {g.name!r}"
    if isinstance(geo, coal.BVHModelBase):
        verts = np.array(geo.vertices(), dtype=float)
        tris = np.array([[geo.tri_indices(i)[k] for k in range(3)]
                         for i in range(geo.num_tris)], dtype=np.int64)
        if verts.shape[0] < 4 or tris.shape[0] == 0:
            raise InputError(f"{label}: a mesh needs a closed triangle surface")
        hull = convex_hull(verts, name=label)
        gap = _hull_gap(coal, geo, hull, tris)
        convex = shapes == "hull" or (shapes == "auto" and gap <= convex_tol)
        if convex:
            geo.buildConvexHull(True, "Qt")  # coal's own Qhull: independent of scipy's
            geometry = geo.convex
            kind = "convex mesh"
        else:
            geometry, kind = geo, "mesh"
        info = CollisionBody(g.name, link, kind, gap, verts)
        body = _Body(info, geometry, hull, verts[tris] if kind == "mesh" else None,
                     _VertexSupport(verts), *_sphere(verts))
        if kind == "mesh":
            body.screen = _coal_convex(coal, hull)
            body.hull_support = _VertexSupport(hull.vertices)
            body.tri_spheres = _triangle_spheres(body.tris)
        return body
    if isinstance(geo, coal.Box):
        half = np.asarray(geo.halfSide, dtype=float)
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
        hull = convex_hull(corners, name=label)
        info = CollisionBody(g.name, link, "box", 0.0, corners)
        return _Body(info, _coal_convex(coal, hull), hull, None, _VertexSupport(corners),
                     *_sphere(corners))
    for kind, cls in (("sphere", coal.Sphere), ("capsule", coal.Capsule),
                      ("cylinder", coal.Cylinder)):
        if isinstance(geo, cls):
            support = _CurvedSupport(kind, float(geo.radius),
                                     float(getattr(geo, "halfLength", 0.0)))
            info = CollisionBody(g.name, link, kind, 0.0, np.zeros((0, 3)))
            reach = float(np.hypot(support.radius, support.half)) if kind == "cylinder" else (
                support.radius + support.half)
            return _Body(info, geo, None, None, support, np.zeros(3), reach)
    raise InputError(f"{label}: unsupported geometry {type(geo).__name__} (supported: "
                     f"{', '.join(_SUPPORTED)})")


def _anchor(shape: Any) -> _Array:
    """A point of the shape, in its frame (if two shapes' surfaces do not meet, one contains
    the other exactly when it contains any point of it)."""
    if isinstance(shape, _Obstacle):
        return shape.shape.vertices[0]
    return shape.info.vertices[0] if shape.info.vertices.size else shape.centre


def _inside_mesh(x: _Array, tris: _Array) -> bool:
    """Is x inside the closed triangle mesh (t, 3, 3)? Ray parity (Moller-Trumbore) along a
    fixed direction chosen off every axis, so that it meets no edge of a regular mesh."""
    ray = np.array([0.3221, 0.6123, 0.7221])
    ray /= np.linalg.norm(ray)
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    e1, e2 = b - a, c - a
    h = _cross(ray, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-300
    inv = 1.0 / np.where(ok, det, 1.0)
    s = x - a
    u = np.einsum("ij,ij->i", s, h) * inv
    qv = _cross(s, e1)
    v = (qv @ ray) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    hits = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return bool(np.count_nonzero(hits) % 2)


def _sphere(verts: _Array) -> tuple[_Array, float]:
    centre = 0.5 * (verts.max(axis=0) + verts.min(axis=0))
    return centre, float(np.linalg.norm(verts - centre, axis=1).max())


class _VertexSupport:
    """max over a vertex set of n . v, for rows of local directions n."""

    def __init__(self, verts: _Array) -> None:
        self.verts = verts

    def __call__(self, n: _Array) -> _Array:
        return (n @ self.verts.T).max(axis=1)


class _CurvedSupport:
    """Support function and outside-distance of coal's sphere, capsule and cylinder (axis z,
    centred at the origin; ``half`` is half the length along z)."""

    def __init__(self, kind: str, radius: float, half: float) -> None:
        self.kind, self.radius, self.half = kind, radius, half

    def __call__(self, n: _Array) -> _Array:
        norm = np.linalg.norm(n, axis=1)
        if self.kind == "sphere":
            return self.radius * norm
        if self.kind == "capsule":
            return self.half * np.abs(n[:, 2]) + self.radius * norm
        return self.half * np.abs(n[:, 2]) + self.radius * np.hypot(n[:, 0], n[:, 1])

    def outside(self, x: _Array) -> float:
        if self.kind == "sphere":
            return float(np.linalg.norm(x)) - self.radius
        if self.kind == "capsule":
            z = float(np.clip(x[2], -self.half, self.half))
            return float(np.linalg.norm(x - np.array([0.0, 0.0, z]))) - self.radius
        rho = float(np.hypot(x[0], x[1]))
        dr, dz = rho - self.radius, abs(float(x[2])) - self.half
        return float(np.hypot(max(dr, 0.0), max(dz, 0.0))) if (dr > 0 or dz > 0) else max(dr, dz)


def _triangle_spheres(tris: _Array) -> tuple[_Array, _Array]:
    """(centres (t, 3), radii (t,)): a sphere around each triangle (t, 3, 3)."""
    centres = tris.mean(axis=1)
    return centres, np.linalg.norm(tris - centres[:, None], axis=2).max(axis=1)


def _mesh_distance(x: _Array, tris: _Array,
                   spheres: tuple[_Array, _Array] | None = None) -> _Array:
    """Least distance from each point x (m, 3) to the triangles (t, 3, 3), pruned: a triangle
    whose bounding sphere lies farther than the nearest one's far side cannot be nearest.
    ``spheres``: :func:`_triangle_spheres` of ``tris``, if kept."""
    centres, radii = _triangle_spheres(tris) if spheres is None else spheres
    out = np.empty(x.shape[0])
    # Points in chunks of ~2^18 point-triangle gaps; each chunk measured against the union of
    # its points' kept triangles: a point's least distance over the union is its least over
    # its own (its nearest triangle is in both, the others are no nearer), and each
    # point-triangle distance is computed on its own (_point_triangles is elementwise), so
    # the chunking changes no bit of the answer.
    step = max(1, (1 << 18) // max(1, radii.size))
    for lo in range(0, x.shape[0], step):
        pts = x[lo:lo + step]
        gap = np.linalg.norm(centres[None] - pts[:, None], axis=2)
        keep = (gap - radii <= (gap + radii).min(axis=1, keepdims=True)).any(axis=0)
        out[lo:lo + step] = _point_triangles(pts, tris[keep])
    return out


def _cross(u: _Array, v: _Array) -> _Array:
    """np.cross of broadcastable (..., 3) arrays, the same products and differences in the
    same order (so the same bits), without np.cross's overhead (~50 us a call)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    out[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    out[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return out


def _point_triangles(x: _Array, tris: _Array) -> _Array:
    """Least distance from each point x (m, 3) (or one, (3,)) to the triangles (t, 3, 3)."""
    pts = np.atleast_2d(x)[:, None, :]  # (m, 1, 3)
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    normal = _cross(b - a, c - a)
    area = np.linalg.norm(normal, axis=1)
    unit = normal / np.where(area > 0, area, 1.0)[:, None]
    off = np.einsum("mtj,tj->mt", pts - a, unit)
    foot = pts - off[..., None] * unit
    inside = np.broadcast_to(area > 0, off.shape).copy()
    best = np.full(off.shape, np.inf)
    for p, q in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("mtj,tj->mt", _cross(q - p, foot - p), unit) >= 0.0
        e = q - p
        ee = np.einsum("ij,ij->i", e, e)
        t = np.clip(np.einsum("mtj,tj->mt", pts - p, e) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(pts - (p + t[..., None] * e), axis=2))
    best = np.where(inside, np.abs(off), best)
    out = best.min(axis=1)
    return out if np.ndim(x) == 2 else out[0]


def _hull_gap(coal: Any, mesh: Any, hull: ConvexPolytope, tris: NDArray[np.int64]) -> float:
    """How far the hull stands off the mesh: the largest distance from the mesh (coal's BVH
    query of a point) of points sampled on the hull's facets that are not mesh triangles (each
    one's centroid and edge midpoints; on a large hull, those of its 500 largest such facets).
    A sampled estimate: the hull's vertices are the mesh's, so the gap is largest inside the
    facets and along their edges. A point of the hull's boundary is never inside the mesh."""
    faces = {tuple(sorted(t)) for t in tris.tolist()}
    own = hull.indices[hull.triangles]
    extra = np.array([i for i, t in enumerate(own.tolist()) if tuple(sorted(t)) not in faces],
                     dtype=np.int64)
    if extra.size == 0:
        return 0.0
    corners = hull.vertices[hull.triangles[extra]]  # (e, 3, 3)
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                   corners[:, 2] - corners[:, 0]), axis=1)
    corners = corners[np.argsort(area)[::-1][:500]]
    weights = np.array([[1, 1, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]], float)
    weights /= weights.sum(axis=1, keepdims=True)
    samples = np.einsum("gc,ecj->egj", weights, corners).reshape(-1, 3)
    point, req, ident, rot = coal.Sphere(0.0), coal.DistanceRequest(), coal.Transform3s(), np.eye(3)
    gap = 0.0
    for x in samples:
        gap = max(gap, float(coal.distance(point, coal.Transform3s(rot, x), mesh, ident, req,
                                           coal.DistanceResult())))
    return gap
