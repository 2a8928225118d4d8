"""Rigid-body kinematics and dynamics of a :class:`~planner.robots.chain.SerialChain` as CasADi
SX expressions: forward kinematics, recursive Newton-Euler (RNEA) for the bias and gravity
torques, and the composite-rigid-body algorithm (CRBA) for the mass matrix.

Written out in 3-vectors rather than 6 x 6 spatial matrices, in each joint's own frame
(Luh-Walker-Paul's RNEA, Walker-Orin's CRBA; Featherstone, *Rigid Body Dynamics Algorithms*,
2008, ch. 5-6), because the local rotation between consecutive Panda joints is a signed
permutation times an elementary rotation: most products are by a constant 0 or 1, which CasADi
drops when the expression is built. Joint ``i``'s frame rotates by ``E_i = R0_i Rz(q_i)``
(child to parent coordinates) with its origin at ``r_i`` in the parent frame (the placement
``R0_i, r_i``; ``Rz`` stands for the rotation about the joint's axis).

Units: SI; gravity ``g`` (m/s^2) acts along world -z.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.robots.chain import SerialChain

__all__ = ["ChainKinematics", "bias_torques", "forward_kinematics", "mass_matrix"]


@dataclass(frozen=True)
class ChainKinematics:
    """World poses of the joint frames at ``q`` (SX): ``rotations[i]`` (3, 3) maps joint
    ``i``'s frame into the world, ``origins[i]`` (3, 1) is its origin (on joint ``i``'s axis),
    ``axes[i]`` (3, 1) its axis in the world; ``local[i]`` is ``E_i`` (3, 3), joint ``i``'s
    rotation relative to joint ``i - 1``."""

    rotations: list[ca.SX]
    origins: list[ca.SX]
    axes: list[ca.SX]
    local: list[ca.SX]


def _constant(matrix: np.ndarray) -> ca.SX:
    # Sparse: structural zeros take no part in products at all.
    return ca.SX(ca.sparsify(ca.DM(matrix)))


def _axis_rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """The rotation by ``angle`` about the constant unit ``axis``: elementary when the axis is
    a coordinate axis (the usual case), Rodrigues' formula otherwise."""
    c, s = ca.cos(angle), ca.sin(angle)
    nonzero = np.flatnonzero(axis)
    if nonzero.size == 1:
        k = int(nonzero[0])
        s = s if axis[k] > 0 else -s
        i, j = (k + 1) % 3, (k + 2) % 3
        rotation = ca.SX.zeros(3, 3)
        rotation[k, k] = 1
        rotation[i, i], rotation[j, j] = c, c
        rotation[i, j], rotation[j, i] = -s, s
        return rotation
    cross = _constant(np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                                [-axis[1], axis[0], 0.0]]))
    return ca.SX.eye(3) + s * cross + (1 - c) * (cross @ cross)


def forward_kinematics(chain: SerialChain, q: ca.SX) -> ChainKinematics:
    """The joint frames' world poses as SX expressions of ``q`` (n, 1)."""
    rotations, origins, axes, local = [], [], [], []
    rotation, origin = ca.SX.eye(3), ca.SX.zeros(3, 1)
    for i, placement in enumerate(chain.placements):
        e = _constant(placement.rotation) @ _axis_rotation(chain.axes[i], q[i])
        origin = origin + rotation @ _constant(placement.translation.reshape(3, 1))
        rotation = rotation @ e
        local.append(e)
        rotations.append(rotation)
        origins.append(origin)
        axes.append(rotation @ _constant(chain.axes[i].reshape(3, 1)))
    return ChainKinematics(rotations, origins, axes, local)


def bias_torques(chain: SerialChain, kin: ChainKinematics, qd: ca.SX, qdd: ca.SX | None,
                 gravity: float) -> ca.SX:
    """RNEA: the joint torques (n, 1) that give ``qdd`` at ``qd`` under gravity ``gravity``
    (m/s^2 along world -z): H qdd + l(q, qd) + g(q). ``qdd = None`` is zero, which gives
    the bias l + g; ``qd`` zero and ``qdd = None`` gives g(q)."""
    n = chain.n
    w = ca.SX.zeros(3, 1)  # angular velocity of the current frame, in it
    dw = ca.SX.zeros(3, 1)  # angular acceleration
    # The base accelerates upwards at g: the same as gravity pulling every body down.
    dv = ca.SX(ca.DM([0.0, 0.0, gravity]))  # linear acceleration of the frame's origin
    forces, moments = [], []
    for i in range(n):
        a = _constant(chain.axes[i].reshape(3, 1))
        et = kin.local[i].T  # parent to child coordinates
        r = _constant(chain.placements[i].translation.reshape(3, 1))
        dv = et @ (dv + ca.cross(dw, r) + ca.cross(w, ca.cross(w, r)))
        spin = a * qd[i]
        w = et @ w + spin
        dw = et @ dw + ca.cross(w, spin)
        if qdd is not None:
            dw = dw + a * qdd[i]
        c = _constant(chain.coms[i].reshape(3, 1))
        inertia = _constant(chain.inertias[i])
        acc = dv + ca.cross(dw, c) + ca.cross(w, ca.cross(w, c))
        force = chain.masses[i] * acc
        forces.append(force)
        moments.append(inertia @ dw + ca.cross(w, inertia @ w) + ca.cross(c, force))
    tau = [ca.SX(0)] * n
    f, m = ca.SX.zeros(3, 1), ca.SX.zeros(3, 1)
    for i in reversed(range(n)):
        if i < n - 1:  # the child's wrench, into this frame
            e = kin.local[i + 1]
            r = _constant(chain.placements[i + 1].translation.reshape(3, 1))
            f_child = e @ f
            m = e @ m + ca.cross(r, f_child)
            f = f_child
        f = f + forces[i]
        m = m + moments[i]
        tau[i] = ca.dot(_constant(chain.axes[i].reshape(3, 1)), m)
    return ca.vertcat(*tau)


def mass_matrix(chain: SerialChain, kin: ChainKinematics) -> ca.SX:
    """CRBA: the joint-space inertia matrix H(q) (n, n), symmetric positive definite."""
    n = chain.n
    eye = ca.SX.eye(3)
    # Composite body i..n-1 in frame i: mass, first moment about the origin, inertia about
    # the origin.
    mass = [float(m) for m in chain.masses]
    moment = [_constant((chain.masses[i] * chain.coms[i]).reshape(3, 1)) for i in range(n)]
    inertia = []
    for i in range(n):
        c = chain.coms[i]
        inertia.append(_constant(chain.inertias[i]
                                 + chain.masses[i] * (c @ c * np.eye(3) - np.outer(c, c))))
    for i in reversed(range(1, n)):
        e = kin.local[i]
        r_np = chain.placements[i].translation
        r = _constant(r_np.reshape(3, 1))
        h = e @ moment[i]
        rotated = e @ inertia[i] @ e.T
        shift = (2 * ca.dot(r, h)) * eye - r @ h.T - h @ r.T
        inertia[i - 1] = (inertia[i - 1] + rotated + shift
                          + mass[i] * _constant(r_np @ r_np * np.eye(3) - np.outer(r_np, r_np)))
        moment[i - 1] = moment[i - 1] + h + mass[i] * r
        mass[i - 1] += mass[i]
    h_mat = ca.SX.zeros(n, n)
    for i in range(n):
        a = _constant(chain.axes[i].reshape(3, 1))
        m = inertia[i] @ a  # the composite's momentum for a unit rate of joint i
        f = ca.cross(a, moment[i])
        h_mat[i, i] = ca.dot(a, m)
        for j in reversed(range(i)):
            e = kin.local[j + 1]
            r = _constant(chain.placements[j + 1].translation.reshape(3, 1))
            f = e @ f
            m = e @ m + ca.cross(r, f)
            h_mat[i, j] = h_mat[j, i] = ca.dot(_constant(chain.axes[j].reshape(3, 1)), m)
    return h_mat
