"""A URDF reduced to a serial chain of revolute joints with rigid bodies hanging from them.

:func:`serial_chain` walks the URDF tree from its root. Joints the caller fixes (at a value
they give: the Panda's fingers at 0) and the URDF's fixed joints are folded into constant
transforms; a joint that mimics a fixed joint is fixed with it (value = multiplier x value +
offset). What remains must be revolute or continuous joints on one path from the root: each
moving joint is the only one hanging (through fixed joints) from the one before. Every URDF
link then belongs to exactly one moving joint's rigid group (or the base's, -1), at a constant
placement in that joint's frame, and each group's inertias are merged into one rigid body.

Frames (the URDF's): the world frame is the root link's frame; joint ``i``'s frame is its
child link's frame, whose origin lies on the joint axis; ``placements[i]`` places joint ``i``'s
frame at zero angle in joint ``i - 1``'s frame (the world for ``i = 0``); ``axes[i]`` is the
rotation axis in joint ``i``'s frame (right-handed: positive q turns counter-clockwise about
it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.errors import InputError
from planner.robots.description import Inertial, Joint, RobotDescription, Transform

__all__ = ["SerialChain", "serial_chain"]

FloatArray = npt.NDArray[np.float64]

# Constants within this of 0 or +-1 are snapped: URDF rotations by pi/2 come out of cos/sin
# with 6e-17 where 0 is meant, and an exact 0 or 1 lets CasADi drop the products (a change of
# at most 1e-12 in a rotation entry or a length in m).
_SNAP = 1e-12


@dataclass(frozen=True, eq=False)
class SerialChain:
    """The moving joints of a URDF (base to tip) and the rigid bodies they carry (SI units).

    Attributes:
        name: the robot's name (URDF ``<robot name>``).
        joints: the moving joints' names, base to tip (n of them).
        placements: n transforms; element ``i`` places joint ``i``'s frame (at q_i = 0) in
            joint ``i - 1``'s frame (the world frame for ``i = 0``).
        axes: (n, 3) unit rotation axes, each in its joint's frame.
        masses: (n,) the mass (kg) moved rigidly with each joint's frame (its rigid group).
        coms: (n, 3) each group's centre of mass (m) in its joint's frame.
        inertias: (n, 3, 3) each group's rotational inertia (kg m^2) about its centre of mass,
            in its joint's frame.
        links: every URDF link name -> (group, placement): the index of the last moving joint
            that moves it (-1: fixed to the base) and the link frame's constant placement in
            that joint's frame (in the world frame for -1).
        lower, upper: (n,) position limits (rad; -inf/inf for continuous joints).
        velocity, effort: (n,) velocity (rad/s) and effort (N m) limits (inf where none).
        fixed: every joint folded away -> the value (rad or m) it is fixed at (0 for the
            URDF's fixed joints).
    """

    name: str
    joints: tuple[str, ...]
    placements: tuple[Transform, ...]
    axes: FloatArray
    masses: FloatArray
    coms: FloatArray
    inertias: FloatArray
    links: dict[str, tuple[int, Transform]]
    lower: FloatArray
    upper: FloatArray
    velocity: FloatArray
    effort: FloatArray
    fixed: dict[str, float]

    @property
    def n(self) -> int:
        return len(self.joints)


def serial_chain(description: RobotDescription,
                 fixed_joints: Mapping[str, float] | None = None) -> SerialChain:
    """Reduce ``description`` to a serial chain, the joints in ``fixed_joints`` fixed at their
    values (rad for revolute, m for prismatic joints).

    Raises:
        InputError: ``fixed_joints`` names a joint the URDF does not have or gives a value that
            is not finite or lies outside the joint's limits; a joint that is not fixed is
            prismatic, floating or planar, or mimics a joint that moves; two moving joints
            hang from the same body (a branching chain); there is no moving joint. The message
            names the joint.
    """
    where = description.path
    values = _fixed_values(description, dict(fixed_joints or {}))
    moving: list[Joint] = []
    placements: list[Transform] = []
    links: dict[str, tuple[int, Transform]] = {}
    hanging: dict[int, str] = {}  # group -> the moving joint found hanging from it

    def visit(link: str, group: int, placement: Transform) -> None:
        links[link] = (group, placement)
        for joint in description.child_joints(link):
            if joint.name in values:
                motion = _motion(joint, values[joint.name])
                visit(joint.child, group, _snapped(placement @ joint.origin @ motion))
                continue
            if joint.type not in ("revolute", "continuous"):
                raise InputError(
                    f"{where}: joint {joint.name!r} is {joint.type}: only revolute and "
                    f"continuous joints can move; fix it (fixed_joints={{{joint.name!r}: "
                    f"value}})")
            if joint.mimic is not None:
                raise InputError(
                    f"{where}: joint {joint.name!r} mimics the moving joint "
                    f"{joint.mimic[0]!r}: coupled joints are not supported; fix one of them")
            if not (joint.velocity > 0 and joint.effort > 0):
                raise InputError(
                    f"{where}: joint {joint.name!r} has limit velocity {joint.velocity} and "
                    f"effort {joint.effort}: a moving joint needs both positive")
            if group in hanging:
                raise InputError(
                    f"{where}: joints {hanging[group]!r} and {joint.name!r} both hang from "
                    f"the body of {'the base' if group < 0 else repr(moving[group].name)}: "
                    "the chain branches; fix the joints of all but one branch (fixed_joints)")
            hanging[group] = joint.name
            moving.append(joint)
            placements.append(_snapped(placement @ joint.origin))
            visit(joint.child, len(moving) - 1, Transform.identity())

    visit(description.root, -1, Transform.identity())
    if not moving:
        raise InputError(f"{where}: no joint moves (every joint is fixed)")

    n = len(moving)
    masses, coms, inertias = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))
    for group in range(n):
        parts = [(links[name][1], link.inertial) for name, link in description.links.items()
                 if links[name][0] == group and link.inertial is not None]
        masses[group], coms[group], inertias[group] = _merged(parts)
    axes = np.array([_snap(j.axis) for j in moving])
    return _frozen_arrays(SerialChain(
        name=description.name,
        joints=tuple(j.name for j in moving),
        placements=tuple(placements),
        axes=axes,
        masses=masses,
        coms=coms,
        inertias=inertias,
        links=links,
        lower=np.array([j.lower for j in moving]),
        upper=np.array([j.upper for j in moving]),
        velocity=np.array([j.velocity for j in moving]),
        effort=np.array([j.effort for j in moving]),
        fixed=values,
    ))


def _frozen_arrays(chain: SerialChain) -> SerialChain:
    """The chain with its arrays (and its placements') read-only: arms are immutable."""
    arrays = [chain.axes, chain.masses, chain.coms, chain.inertias, chain.lower, chain.upper,
              chain.velocity, chain.effort]
    arrays += [a for t in chain.placements for a in (t.rotation, t.translation)]
    arrays += [a for _, t in chain.links.values() for a in (t.rotation, t.translation)]
    for array in arrays:
        array.flags.writeable = False
    return chain


def _fixed_values(description: RobotDescription, asked: dict[str, float]) -> dict[str, float]:
    """Every folded joint -> its value: the URDF's fixed joints (0), the caller's, and the
    joints that mimic a fixed one."""
    joints = description.joints
    values: dict[str, float] = {}
    for name, value in asked.items():
        if name not in joints:
            raise InputError(f"fixed_joints: {description.path} has no joint {name!r} "
                             f"(joints: {sorted(joints)})")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise InputError(f"fixed_joints: {name!r}: must be a number, got {value!r}"
                             ) from None
        j = joints[name]
        if not np.isfinite(number) or (j.type != "fixed" and not j.lower <= number <= j.upper):
            raise InputError(f"fixed_joints: {name!r}: {number} is not within the joint's "
                             f"limits [{j.lower}, {j.upper}]")
        values[name] = number
    for name, j in joints.items():
        if j.type == "fixed":
            values.setdefault(name, 0.0)
    changed = True
    while changed:  # mimic chains: a mimic of a mimic of a fixed joint
        changed = False
        for name, j in joints.items():
            if name not in values and j.mimic is not None and j.mimic[0] in values:
                values[name] = j.mimic[1] * values[j.mimic[0]] + j.mimic[2]
                changed = True
    return values


def _motion(joint: Joint, value: float) -> Transform:
    """The joint's own motion at ``value`` (rotation about or translation along its axis)."""
    if joint.type in ("revolute", "continuous"):
        return Transform(_axis_rotation(joint.axis, value), np.zeros(3))
    if joint.type == "prismatic":
        return Transform(np.eye(3), joint.axis * value)
    return Transform.identity()  # fixed (a floating or planar joint is fixed at its origin)


def _axis_rotation(axis: FloatArray, angle: float) -> FloatArray:
    """Rodrigues: the rotation by ``angle`` (rad) about the unit ``axis``."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                  [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _snap(values: FloatArray) -> FloatArray:
    out = np.array(values, dtype=float)
    for target in (0.0, 1.0, -1.0):
        out[np.abs(out - target) < _SNAP] = target
    return out


def _snapped(t: Transform) -> Transform:
    return Transform(_snap(t.rotation), _snap(t.translation))


def _merged(parts: list[tuple[Transform, Inertial]]) -> tuple[float, FloatArray, FloatArray]:
    """(mass, centre of mass, inertia about it) of rigid parts, each (placement, inertial)."""
    mass = sum(p.mass for _, p in parts)
    if mass <= 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    centres = [t.apply(p.com) for t, p in parts]
    com = sum((p.mass * c for (_, p), c in zip(parts, centres, strict=True)), np.zeros(3)) / mass
    inertia = np.zeros((3, 3))
    for (t, p), c in zip(parts, centres, strict=True):
        d = c - com
        inertia += t.rotation @ p.inertia @ t.rotation.T  # the parallel-axis theorem
        inertia += p.mass * (d @ d * np.eye(3) - np.outer(d, d))
    return float(mass), com, inertia
