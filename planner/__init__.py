"""planner: collision-free motion of redundant arms with the describing function J.

Implements "On controlling robots with redundancy in an environment with obstacles":
the describing function J (eq. 16-18), configuration control (eq. 9, 12, 26-30) and an
offline rollout of an n-link planar arm with full Lagrangian dynamics.
"""

__version__ = "0.1.0"
