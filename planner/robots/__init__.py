"""Arm models: what the controller and the plant know of a robot.

:class:`ArmFunctions` (in :mod:`planner.robots.base`) is the shared interface: CasADi Functions
of the kinematics (joint positions and axes, the end-effector position, rotation and Jacobians,
Jc of any body point, the body vertex sets) and of the Lagrangian dynamics (H, l, g, an RK4
step). Each model offers the same quantities as NumPy methods of the same names.

* :class:`PlanarArm` (:mod:`planner.robots.planar`): the paper's n-link planar chain (eq. 31).
* :class:`SpatialArm` (:mod:`planner.robots.urdf`): a serial arm with revolute joints from a
  URDF, in 3D; :func:`named_arm` (:mod:`planner.robots.catalog`) loads the bundled ones
  (``"panda"``, ...) from example-robot-data.
"""

from planner.robots.base import (
    ArmFunctions,
    JointLimits,
    ModelBuffer,
    orientation_error,
    point_jacobian,
)
from planner.robots.catalog import ROBOTS, named_arm
from planner.robots.planar import PlanarArm, cached_arm
from planner.robots.urdf import SpatialArm

__all__ = [
    "ROBOTS",
    "ArmFunctions",
    "JointLimits",
    "ModelBuffer",
    "PlanarArm",
    "SpatialArm",
    "cached_arm",
    "named_arm",
    "orientation_error",
    "point_jacobian",
]
