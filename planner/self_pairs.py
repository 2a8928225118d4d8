"""Which self pairs the controller avoids: those its joints can hold at J_min.

A spatial arm's self pairs (``arm.self_collision_pairs``) are every body pair that can meet:
what the mesh check (:mod:`planner.verdict`) looks at. The avoidance law (eqs. 26-30) gets one
channel per pair, which pushes the pair apart while its measure J is below J_min. A pair whose
J stays below J_min in every pose of the arm cannot be brought to J_min by any motion: its
channel is active for the whole run, wants what no joint motion gives, and its only effect is
to make the law give way whenever another channel acts (example-robot-data's UR5: wrist_2_link
and ee_link sit 19.8 mm apart in every pose, the spatial j_min is 30 mm).

The rule (:func:`avoided_self_pairs`): over a fixed sample of poses (seed 0, uniform inside the
joint limits, in [-pi, pi] where a joint has none, as
:meth:`planner.robots.base.ArmMethods.least_joint_inertia` samples them), measure each pair's
J on the controller's convex sets with the controller's metric (the number the law compares
with J_min, in the problem's unit), and leave out of the controller those whose largest J is
below J_min. Why the largest and not the spread: a pair whose J the joints cannot change but
which sits above J_min is never in its band, so its channel never acts and costs nothing; one
whose J moves but never reaches J_min is still held below J_min. J_min is the line, so the
pair set depends on it (and on the metric and the unit): it is evaluated where the controller
is built from the problem, and :func:`planner.rollout.shape_key` names the resulting set.

A sample's largest J is a lower bound of the true largest: a pair that reaches J_min only in
poses the sample missed would be left out. The left-out pairs are still checked for contact
by the mesh check, which keeps every pair.

A problem's controller (:func:`problem_self_pairs`) also leaves out the pairs below J_min at
its start pose ``robot.q0``: the pose holds them inside their margin, and their channels
would push them out from the first sample (see there for what that did to a UR10's wrist).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planner.errors import InputError
from planner.robots.base import LEAST_INERTIA_STATES

# The same number of poses as least_joint_inertia, for the same reason: a constant of the arm
# read once per process (l1 at 30 mm: 5-100 ms on the four named robots, the Euclidean screen
# deciding every pair within a few poses; a pair removed: 256 poses of LPs, 0.4-1 s).
SELF_PAIR_STATES = LEAST_INERTIA_STATES


@dataclass(frozen=True)
class SelfPairSelection:
    """The controller's self pairs and the ones left out.

    ``kept``: body index pairs (a, b) the avoidance acts on, in ``arm.self_collision_pairs``'
    order; ``removed``: the rest, each with ``largest[i]``, its largest J over the poses (in
    the metric's unit, the problem's length unit), below ``j_min``.
    """

    kept: tuple[tuple[int, int], ...]
    removed: tuple[tuple[int, int], ...]
    largest: tuple[float, ...]
    j_min: float
    metric: str
    started: tuple[tuple[int, int], ...] = ()
    start_values: tuple[float, ...] = ()

    def describe(self, bodies) -> list[str]:
        """One line per pair left out, naming its bodies (``bodies``: the arm's body names)
        and why."""
        lines = [f"left out of the avoidance: {bodies[a]} / {bodies[b]} ({self.metric} J at "
                 f"most {v:.4g} < j_min = {self.j_min:g} over {SELF_PAIR_STATES} sampled "
                 "poses: no motion holds it at j_min; the mesh check still checks it)"
                 for (a, b), v in zip(self.removed, self.largest, strict=True)]
        lines += [f"left out of the avoidance: {bodies[a]} / {bodies[b]} ({self.metric} J "
                  f"{v:.4g} < j_min = {self.j_min:g} at robot.q0: the start pose holds it "
                  "inside its margin; list it in robot.srdf to say so, or lower j_min; the "
                  "mesh check still checks it)"
                  for (a, b), v in zip(self.started, self.start_values, strict=True)]
        return lines


def avoided_self_pairs(arm, metric: str, j_min: float, scale: float,
                       states: int = SELF_PAIR_STATES) -> SelfPairSelection:
    """The self pairs the avoidance acts on: ``arm.self_collision_pairs`` less those whose J
    (``metric``, in the problem's unit, ``scale`` metres per unit) stays below ``j_min`` over
    ``states`` sampled poses (see the module's docstring), measured on the controller's convex
    sets (``arm.link_vertices``) with its measure (:class:`planner.control.ClearanceEvaluator`).

    The poses are measured until every pair has reached ``j_min`` in one of them (kept); a
    removed pair is measured on every pose, so its ``largest`` is its largest J over all.
    With ``metric = "l1"`` the poses are first screened by the Euclidean distance, a lower
    bound of the L1 one (a pair it lifts to ``j_min`` is kept without the LP). Cached on the
    arm per (metric, j_min, scale, states): a constant of the arm and the scene's threshold.
    """
    if (isinstance(states, bool) or not isinstance(states, (int, np.integer))
            or states < 1):
        raise InputError(f"states: must be a positive integer, got {states!r}")
    if not (isinstance(j_min, (int, float, np.floating)) and j_min > 0):
        raise InputError(f"j_min: must be a positive number, got {j_min!r}")
    if not (isinstance(scale, (int, float, np.floating)) and scale > 0):
        raise InputError(f"scale: must be a positive number, got {scale!r}")
    if metric not in ("describing", "l1", "distance"):
        raise InputError(f"metric: must be describing, l1 or distance, got {metric!r}")
    pairs = tuple(arm.self_collision_pairs)
    cache = arm.__dict__.setdefault("_avoided_self_pairs", {})
    key = (metric, float(j_min), float(scale), int(states), pairs)
    if key in cache:
        return cache[key]
    limits = arm.limits
    lower = np.where(np.isfinite(limits.lower), limits.lower, -np.pi)
    upper = np.where(np.isfinite(limits.upper), limits.upper, np.pi)
    poses = np.random.default_rng(0).uniform(lower, upper, (int(states), arm.n))
    largest, open_ = _largest(arm, pairs, poses, metric, j_min, scale)
    low = set(open_)
    out = SelfPairSelection(
        kept=tuple(p for i, p in enumerate(pairs) if i not in low),
        removed=tuple(pairs[i] for i in open_),
        largest=tuple(float(largest[i]) for i in open_),
        j_min=float(j_min), metric=metric)
    cache[key] = out
    return out


def _largest(arm, pairs, poses, metric: str, j_min: float, scale: float):
    """(largest J of each pair over ``poses``, indices of the pairs below ``j_min`` in all of
    them). A pair is measured until it reaches ``j_min`` in one pose (its value is then only
    known to be at least that; -inf where the Euclidean screen decided it), a pair below it
    in every pose on every pose."""
    from planner.control import ClearanceEvaluator

    largest = np.full(len(pairs), -np.inf)
    open_ = list(range(len(pairs)))  # pairs not yet seen at j_min
    if metric == "l1" and pairs:
        # The Euclidean distance bounds the L1 one from below (|d|_1 >= |d|_2): a pose where
        # it reaches j_min keeps the pair without building the batched LP's Functions (about
        # a second per arm); only pairs it does not decide go on to the LP.
        from planner.distance import distance_matrix

        for q in poses:
            if not open_:
                break
            v = np.asarray(arm.link_vertices(q)) / scale  # the problem's unit, as J
            euclid = {i: distance_matrix([v[pairs[i][0]]], [v[pairs[i][1]]]).values[0, 0]
                      for i in open_}
            open_ = [i for i in open_ if euclid[i] < j_min]
    undecided = [pairs[i] for i in open_]
    # One evaluator over the undecided pairs: its batched LP Functions are built once.
    evaluator = (ClearanceEvaluator((), metric, scale, len(arm.body_joints),
                                    arm.vertices_per_link, bodies=(), self_pairs=undecided)
                 if undecided else None)
    values = np.full(len(open_), -np.inf)
    alive = list(range(len(open_)))
    for q in poses if undecided else ():
        if not alive:
            break
        values = np.maximum(values, evaluator(np.asarray(arm.link_vertices(q)),
                                              0.0).own.values[:, 0])
        alive = [i for i in alive if values[i] < j_min]
    largest[open_] = values
    return largest, [open_[i] for i in alive]


def problem_self_pairs(problem, arm) -> SelfPairSelection | None:
    """The selection for a problem's controller (``arm``: the problem's, :func:`build_arm`):
    its metric, ``avoidance.j_min`` and unit (:func:`avoided_self_pairs`), less the pairs
    whose J is below j_min at ``robot.q0`` (``started``); None where the controller has no
    self pairs (a planar arm, or ``avoidance.self_collision`` off).

    Why the start pose: a pair inside its margin at rest is one the arm's own pose holds
    there (two wrist links two joints apart; MoveIt's setup assistant disables the pairs in
    contact at the default pose for the same reason). Its channel and floor would act from
    the first sample, pushing it out through the null space; on a light wrist that push is
    violent (example-robot-data's UR10 without an SRDF, at the UR5's q0: wrist_1_link /
    wrist_3_link at l1 J 24.1 mm < 30 mm, 10 N m on wrist_3_joint, I = 5e-4 kg m^2, from
    the first sample; it turned at 38x its velocity limit, 1456 samples saturated). Left
    out, the mesh check still checks it.
    """
    av = problem.avoidance
    if not (problem.spatial and av.self_collision):
        return None
    chosen = avoided_self_pairs(arm, av.metric, av.j_min, problem.scale)
    q0 = np.asarray(problem.robot.q0, dtype=float)
    cache = arm.__dict__.setdefault("_started_self_pairs", {})
    key = (chosen, q0.tobytes())
    if key not in cache:
        values, below = _largest(arm, chosen.kept, [q0], av.metric, av.j_min, problem.scale)
        low = set(below)
        cache[key] = replace(
            chosen, kept=tuple(p for i, p in enumerate(chosen.kept) if i not in low),
            started=tuple(chosen.kept[i] for i in below),
            start_values=tuple(float(values[i]) for i in below))
    return cache[key]
