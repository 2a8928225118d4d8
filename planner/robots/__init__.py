"""Arm models: what the controller and the plant know of a robot.

:class:`ArmFunctions` (in :mod:`planner.robots.base`) is the shared interface: CasADi Functions
of the kinematics (joint positions, the end-effector Jacobian Je, Jc of any link point, the
link vertex sets) and of the Lagrangian dynamics (H, l, g, an RK4 step). Each model offers the
same quantities as NumPy methods of the same names.

* :class:`PlanarArm` (:mod:`planner.robots.planar`): the paper's n-link planar chain (eq. 31).
"""

from planner.robots.base import ArmFunctions, ModelBuffer
from planner.robots.planar import PlanarArm, cached_arm

__all__ = ["ArmFunctions", "ModelBuffer", "PlanarArm", "cached_arm"]
