"""The independent verdict on a spatial arm's rollout: collisions and joint limits.

A spatial rollout is judged against the arm's own URDF collision geometry, measured by coal
through :class:`planner.geometry.ArmCollision` (Pinocchio loads the URDF again; nothing is
shared with the convex sets or the clearance measure the controller used), and against the
URDF's joint position limits:

* ``clearance``: per sample, the least distance (m) between any collision body and any
  obstacle; ``self_clearance``: the least distance between the body pairs that can meet (the
  SRDF's disabled pairs left out). Certified distances (see :mod:`planner.geometry.spatial`).
* ``joint_margin``: per sample, min over joints of the distance (rad) to the nearer limit;
  negative once a joint has left its range.

Every ``stride``-th sample is measured, and every other one whose swept-distance bound
(from its measured neighbours, :meth:`ArmCollision.obstacle_clearance`) is not positive, so
no collision is skipped; then, where the least distance measured is below ``NEAR`` (5 cm),
every skipped sample whose bound lies below it is measured too, so that the run's minimum is
exact wherever it is near contact (farther, it is the least measured distance, and every
skipped sample is certified to be no closer than its bound). Where a sample stays skipped,
its value is that certified lower bound (``measured`` is False there).

Pairs are screened (``screen``, module notes of :mod:`planner.geometry.spatial`): a pair is
measured only where its certified bound (bounding spheres; for a non-convex mesh, the UR5's or
the Kinova's, also its hull's distance) does not prove it farther than the sample's least
distance. The verdict is the all-pair one bit for bit (tested); the check is 3-7x faster on
the mesh arms and ~2.4x on the Panda (README).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["SpatialVerdict", "collision_model", "joint_margins", "spatial_verdict"]

FloatArray = NDArray[np.float64]

CHECK_STRIDE = 10  # samples: the rollout's default (1 kHz: every 10 ms, and near contact all)
NEAR = 0.05  # m: below this, a run's minimum is made exact (the skipped samples measured too)


@dataclass(frozen=True)
class SpatialVerdict:
    """Per sample (N,): the certified clearances (m) and the joint-limit margin (rad).

    ``pair`` and ``self_pair``: (body, obstacle) and (body, body) names attaining the least
    distance at each sample ("" where not measured); ``measured``: False where a stride
    skipped the sample (a certified lower bound is given there). ``contacts``: every pair
    that touched (distance <= 0) as (link, other, obstacle index or -1 for a self pair,
    the samples in contact), link names the URDF's (a link's several collision objects
    merged), ordered by the first sample."""

    clearance: FloatArray
    pair: tuple[tuple[str, str], ...]
    self_clearance: FloatArray
    self_pair: tuple[tuple[str, str], ...]
    joint_margin: FloatArray
    measured: NDArray[np.bool_]
    contacts: tuple[tuple[str, str, int, NDArray[np.int64]], ...] = ()


@functools.lru_cache(maxsize=8)
def collision_model(robot):
    """The :class:`~planner.geometry.ArmCollision` of a :class:`~planner.problem.
    SpatialRobotSpec`, loaded once per process (Pinocchio: 0.1-0.5 s)."""
    from planner.geometry import ArmCollision
    from planner.robots.catalog import ROBOTS, example_robot_data

    if robot.model is not None:
        named = ROBOTS[robot.model]
        share = example_robot_data()
        folder = share / "example-robot-data" / "robots"
        return ArmCollision.from_urdf(
            folder / named.urdf, srdf=None if named.srdf is None else folder / named.srdf,
            package_dirs=[share], locked=named.fixed_joints)
    return ArmCollision.from_urdf(robot.urdf, srdf=robot.srdf, package_dirs=robot.package_dirs,
                                  locked=dict(robot.fixed_joints))


def joint_margins(q: FloatArray, lower: FloatArray, upper: FloatArray) -> FloatArray:
    """(N,) min over joints of min(q - lower, upper - q) (rad); negative outside a limit."""
    q = np.atleast_2d(q)
    if q.shape[0] == 0:
        return np.zeros(0)
    return np.minimum(q - lower, upper - q).min(axis=1)


def spatial_verdict(robot, arm, q: FloatArray, obstacles: list[FloatArray],
                    names: list[str], *, self_collision: bool = True,
                    stride: int = CHECK_STRIDE, screen: bool = True) -> SpatialVerdict:
    """The verdict on configurations ``q`` (N, n), rad, in ``arm.joint_names`` order, against
    ``obstacles``: each (N, k, 3), its vertices at every sample, in metres (world frame).
    ``screen``: non-convex mesh pairs measured only where their hull bound does not prove
    them farther than the sample's minimum (:meth:`~planner.geometry.ArmCollision.
    obstacle_clearance`); False measures every pair on its mesh (the reference)."""
    check = collision_model(robot)
    if tuple(check.joint_names) != tuple(arm.joint_names):
        raise RuntimeError(f"the collision model's joints {check.joint_names} differ from the "
                           f"arm's {arm.joint_names}")
    n = q.shape[0]
    margin = joint_margins(q, arm.limits.lower, arm.limits.upper)
    measured = np.ones(n, dtype=bool)
    if n == 0:
        return SpatialVerdict(np.zeros(0), (), np.zeros(0), (), margin, measured)
    link = {b.name: b.link for b in check.bodies}
    index = {name: j for j, name in enumerate(names)}
    contacts: list = []
    if obstacles:
        clr, pair, seen, touch = _refined(
            lambda qq, idx, s: check.obstacle_clearance(
                qq, [o[idx] for o in obstacles], names=names, stride=s, screen=screen), q,
            stride)
        measured &= seen
        contacts += _contacts(touch, link, lambda other: (other, index[other]))
    else:
        clr, pair = np.full(n, np.inf), (("", ""),) * n
    if self_collision:
        own, own_pair, seen, touch = _refined(
            lambda qq, idx, s: check.self_clearance(qq, stride=s, screen=screen), q, stride)
        measured &= seen
        contacts += _contacts(touch, link, lambda other: (link[other], -1))
    else:
        own, own_pair = np.full(n, np.inf), (("", ""),) * n
    contacts.sort(key=lambda c: (int(c[3][0]), c[0], c[1]))
    return SpatialVerdict(clr, pair, own, own_pair, margin, measured, tuple(contacts))


def _contacts(touch: dict, link: dict, other) -> list:
    """(link, other, obstacle index, samples) per touching pair, a link's objects merged."""
    merged: dict = {}
    for (body, name), samples in touch.items():
        key = (link[body], *other(name))
        merged[key] = np.union1d(merged.get(key, np.zeros(0, dtype=np.int64)), samples)
    return [(*key, samples.astype(np.int64)) for key, samples in merged.items()]


def _refined(measure, q: FloatArray, stride: int):
    """A strided check, then the skipped samples whose bound is below the run's least
    measured distance measured too: (values (N,), pair names, measured (N,), the samples at
    which each pair of names touched)."""
    n = q.shape[0]
    everything = np.arange(n)
    c = measure(q, everything, stride)
    values = np.where(c.measured, c.distance, c.lower)
    seen = c.measured.copy()
    pair = [c.pairs[int(k)] if k >= 0 else ("", "") for k in c.pair]
    touch = _touching(c.per_pair, c.pairs, everything)
    if not seen.all():
        floor = np.nanmin(c.distance[seen]) if seen.any() else np.inf
        again = np.flatnonzero(~seen & (c.lower < floor)) if floor < NEAR else \
            np.zeros(0, dtype=np.int64)
        if again.size:
            d = measure(q[again], again, 1)
            values[again] = d.distance
            seen[again] = True
            for i, k in zip(again, d.pair, strict=True):
                pair[i] = d.pairs[int(k)]
            for key, samples in _touching(d.per_pair, d.pairs, again).items():
                touch[key] = np.union1d(touch.get(key, np.zeros(0, dtype=np.int64)), samples)
    return values, tuple(pair), seen, touch


def _touching(per_pair: FloatArray, pairs, samples: NDArray[np.int64]) -> dict:
    """{pair names: the samples (of ``samples``) where its distance is <= 0}."""
    hit = np.nan_to_num(per_pair, nan=np.inf) <= 0.0
    return {pairs[k]: samples[np.flatnonzero(hit[:, k])] for k in np.flatnonzero(hit.any(0))}
