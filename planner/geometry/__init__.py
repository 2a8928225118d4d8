"""Geometry that shares no code with the LPs: the independent witnesses for J and D.

* :mod:`planner.geometry.planar`: point-set validation, separating-axis intersection (p = 2, 3)
  and the closed-form planar polygon distance.
"""

from planner.geometry.planar import (
    as_points,
    check_convex_polygon,
    convex_hulls_intersect,
    planar_clearance,
    polygon_area,
    polygon_distance,
)

__all__ = [
    "as_points",
    "check_convex_polygon",
    "convex_hulls_intersect",
    "planar_clearance",
    "polygon_area",
    "polygon_distance",
]
