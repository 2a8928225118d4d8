"""Geometry that shares no code with the LPs: the independent witnesses for J and D.

* :mod:`planner.geometry.points`: point-set validation.
* :mod:`planner.geometry.planar`: intersection (p = 2, 3; separating axes in 2D, the 3D fast
  path below in 3D) and the closed-form planar polygon distance.
* :mod:`planner.geometry.polyhedra`: 3D convex hulls of any dimension, exact intersection,
  distance and penetration depth (scipy's Qhull and closed forms).
* :mod:`planner.geometry.spatial`: a spatial arm's collision geometry from its URDF (Pinocchio)
  and its certified distances to obstacles and between its links (coal); needs the optional
  3D stack (``pip install "planner[spatial]"``), imported only when first used.
"""

from planner.geometry.planar import (
    check_convex_polygon,
    convex_hulls_intersect,
    planar_clearance,
    polygon_area,
    polygon_distance,
    separating_axes_intersect,
)
from planner.geometry.points import as_points
from planner.geometry.polyhedra import (
    ConvexPolytope,
    convex_hull,
    polyhedra_intersect,
    polyhedron_distance,
    polyhedron_signed_distance,
)
from planner.geometry.spatial import (
    ArmCollision,
    CertifiedDistance,
    Clearance,
    CollisionBody,
    ConvexShape,
    certified_distance,
    convex_shape,
)

__all__ = [
    "ArmCollision",
    "CertifiedDistance",
    "Clearance",
    "CollisionBody",
    "ConvexPolytope",
    "ConvexShape",
    "as_points",
    "certified_distance",
    "check_convex_polygon",
    "convex_hull",
    "convex_hulls_intersect",
    "convex_shape",
    "planar_clearance",
    "polygon_area",
    "polygon_distance",
    "polyhedra_intersect",
    "polyhedron_distance",
    "polyhedron_signed_distance",
    "separating_axes_intersect",
]
