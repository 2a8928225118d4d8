"""The simulated plant: the arm's Lagrangian dynamics as a real arm's motors drive it.

One CasADi Function a sample, shared by every engine (the rollout's plain path and the fused
and compiled steps call the same one, so they integrate the same plant)::

    plant_step(x, tau, dt) -> x_next

``x = [q; qd]`` (rad, rad/s), ``tau`` the commanded joint torques (N m), held over ``dt`` (s);
the arm's RK4 step (:attr:`planner.robots.ArmFunctions.step`, eq. 4) integrates
H qdd + l + g = T with the applied torque

    T = clip(tau + g(q_k), -effort, effort)     (g(q_k) only with gravity compensation)

where ``effort`` is the URDF's per-joint limit (:attr:`planner.robots.JointLimits.effort`;
infinite for a planar arm: no clipping). Gravity compensation is what a real Panda's
torque interface does (its firmware adds g(q) to the command); it is an explicit problem
setting (``[robot] gravity_compensation``), off by default, evaluated at the sample and held
like the command. The controller never reads it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import NDArray

__all__ = ["applied_torque", "plant_step", "saturated_joints"]


def applied_torque(arm, q, tau, *, gravity_compensation: bool = False):
    """The torque the motors apply for the command ``tau`` at ``q`` (CasADi expressions):
    ``clip(tau + g(q), -effort, effort)``, g only with ``gravity_compensation``."""
    if gravity_compensation:
        tau = tau + arm.functions.gravity_torque(q)
    effort = np.asarray(arm.limits.effort, dtype=float)
    if not np.all(np.isfinite(effort)):
        limited = np.isfinite(effort)
        if not limited.any():
            return tau
        big = np.where(limited, effort, 0.0)
        low = ca.vertcat(*[-big[i] if limited[i] else -ca.inf for i in range(effort.size)])
        high = ca.vertcat(*[big[i] if limited[i] else ca.inf for i in range(effort.size)])
        return ca.fmin(ca.fmax(tau, low), high)
    return ca.fmin(ca.fmax(tau, ca.DM(-effort)), ca.DM(effort))


def plant_step(arm, *, gravity_compensation: bool = False) -> ca.Function:
    """``(x, tau, dt) -> x_next``: one sample of the plant (module notes), in SX so that it
    inlines into the fused step."""
    n = arm.n
    x, tau, dt = ca.SX.sym("x", 2 * n), ca.SX.sym("tau", n), ca.SX.sym("dt")
    applied = applied_torque(arm, x[:n], tau, gravity_compensation=gravity_compensation)
    return ca.Function("plant_step", [x, tau, dt], [arm.functions.step(x, applied, dt)],
                       ["x", "tau", "dt"], ["x_next"], {"cse": True})


def saturated_joints(arm, q: NDArray[np.float64], tau: NDArray[np.float64], *,
                     gravity_compensation: bool = False) -> NDArray[np.int64]:
    """Per sample, how many joints' applied torque was clipped at its effort limit.

    ``q`` (N, n) rad and ``tau`` (N, n) N m, the commands as recorded; the command plus g(q)
    with ``gravity_compensation`` (as :func:`applied_torque` forms it)."""
    effort = np.asarray(arm.limits.effort, dtype=float)
    tau = np.asarray(tau, dtype=float)
    if gravity_compensation and tau.size:
        tau = tau + np.array([arm.gravity_torque(qk) for qk in q])
    return np.count_nonzero(np.abs(tau) > effort, axis=1).astype(np.int64)
