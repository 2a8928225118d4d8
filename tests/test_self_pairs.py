"""planner.self_pairs: the controller avoids only the self pairs its joints can hold at j_min.

A pair whose J stays below j_min in every sampled pose is left out of the law (its channel
could only make the law give way) and still checked by the mesh check; the pair set depends on
j_min, so planner.rollout.shape_key names it.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')

from planner.errors import InputError
from planner.geometry.polyhedra import polyhedron_distance
from planner.problem import from_dict
from planner.robots import named_arm
from planner.rollout import build_controller, shape_key
from planner.self_pairs import avoided_self_pairs

STATES = 24  # poses for the independent check (each pose: 16 exact hull distances)


def _ur5_problem(j_min: float, metric: str = "distance"):
    arm = named_arm("ur5")
    q0 = [0.0, -1.2, 1.6, -1.9, -1.57, 0.0]
    x = [float(c) for c in arm.end_effector(q0)]
    return from_dict({
        "name": "ur5-free", "length_unit": "m", "robot": {"model": "ur5", "q0": q0},
        "trajectory": {"start": x, "end": [x[0], x[1] + 0.1, x[2]], "duration": 1.0},
        "avoidance": {"j_min": j_min, "metric": metric}, "simulation": {"duration": 1.0}})


def _poses(arm, states):
    # The rule's sample (seed 0, uniform inside the limits), drawn here again.
    lo, hi = arm.limits.lower, arm.limits.upper
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    return np.random.default_rng(0).uniform(lo, hi, (states, arm.n))


def test_removed_pairs_stay_below_j_min_and_kept_pairs_reach_it_by_exact_hull_distance():
    arm = named_arm("ur5")
    j_min = 0.06  # above the wrist_1/ee_link pair's largest distance (51.5 mm over 256 poses)
    sel = avoided_self_pairs(arm, "distance", j_min, 1.0, states=STATES)
    assert set(sel.kept) | set(sel.removed) == set(arm.self_collision_pairs)
    assert not set(sel.kept) & set(sel.removed)
    exact = np.array([[polyhedron_distance(v[a], v[b]) for a, b in arm.self_collision_pairs]
                      for v in (arm.link_vertices(q) for q in _poses(arm, STATES))])
    largest = dict(zip(arm.self_collision_pairs, exact.max(axis=0), strict=True))
    for pair, value in zip(sel.removed, sel.largest, strict=True):
        assert largest[pair] < j_min and value == pytest.approx(largest[pair], abs=1e-6)
    for pair in sel.kept:
        assert largest[pair] >= j_min - 1e-6
    assert sel.removed  # the scene of the check: something to remove at this j_min


def test_the_removed_set_grows_with_j_min_and_is_empty_at_the_spatial_default():
    for name in ("ur5", "kinova"):
        arm = named_arm(name)
        sets = [set(avoided_self_pairs(arm, "distance", j, 1.0).removed)
                for j in (0.03, 0.06, 0.1)]
        assert sets[0] <= sets[1] <= sets[2], name
        assert sets[0] == set(), name  # 30 mm: every pair of these arms can be held there


def test_bad_arguments_name_themselves():
    arm = named_arm("ur5")
    for kwargs, name in (({"j_min": 0.0}, "j_min"), ({"scale": -1.0}, "scale"),
                         ({"states": 0}, "states"), ({"metric": "l2"}, "metric")):
        args = {"metric": "l1", "j_min": 0.03, "scale": 1.0} | kwargs
        with pytest.raises(InputError, match=name):
            avoided_self_pairs(arm, **args)


def test_the_controllers_self_pairs_are_the_arms_less_the_removed_ones_and_shape_key_names_them():
    low, high, same = _ur5_problem(0.03), _ur5_problem(0.06), _ur5_problem(0.031)
    arm = named_arm("ur5")
    ctl_low, ctl_high = build_controller(low, arm), build_controller(high, arm)
    assert ctl_low.self_pairs == arm.self_collision_pairs
    removed = avoided_self_pairs(arm, "distance", 0.06, 1.0).removed
    assert removed and set(ctl_high.self_pairs) == set(arm.self_collision_pairs) - set(removed)
    assert shape_key(low) != shape_key(high)  # a different law: fewer channels
    assert shape_key(low) == shape_key(same)  # the same pairs: one shape
    assert any("wrist_1_link / ee_link" in line
               for line in _summary_lines(high)), "the user is told which pair and why"


def _summary_lines(problem):
    from planner.self_pairs import problem_self_pairs

    arm = named_arm("ur5")
    return problem_self_pairs(problem, arm).describe(arm.bodies)


def test_the_l1_rule_with_its_euclidean_screen_decides_as_the_lp_alone():
    from planner.control import ClearanceEvaluator

    for name, j_min in (("ur5", 0.1), ("kinova", 0.1)):
        arm = named_arm(name)
        sel = avoided_self_pairs(arm, "l1", j_min, 1.0, states=STATES)
        lp = ClearanceEvaluator((), "l1", 1.0, len(arm.body_joints), arm.vertices_per_link,
                                bodies=(), self_pairs=arm.self_collision_pairs)
        j = np.array([lp(np.asarray(arm.link_vertices(q)), 0.0).own.values[:, 0]
                      for q in _poses(arm, STATES)]).max(axis=0)
        removed = tuple(p for p, v in zip(arm.self_collision_pairs, j, strict=True)
                        if v < j_min)
        assert sel.removed == removed, (name, j_min)
        assert np.allclose(sel.largest, [v for v in j if v < j_min], atol=1e-9)


def _ur10_problem(j_min: float = 0.03, duration: float = 1.0):
    # example-robot-data's UR10 as a user brings it: its URDF, no SRDF, the UR5's pose.
    from planner.robots.catalog import example_robot_data

    share = example_robot_data()
    urdf = share / "example-robot-data" / "robots" / "ur_description" / "urdf" / "ur10_robot.urdf"
    return from_dict({
        "name": "ur10-free", "length_unit": "m",
        "robot": {"urdf": str(urdf), "package_dirs": [str(share)], "tip": "tool0",
                  "q0": [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]},
        "trajectory": {"start": [0.85, 0.15, 0.44], "end": [0.85, 0.05, 0.44],
                       "duration": duration, "approach": 0.5},
        "avoidance": {"j_min": j_min}, "simulation": {"duration": duration}})


def test_self_pairs_inside_their_margin_at_q0_are_left_out_and_named():
    from planner.control import ClearanceEvaluator
    from planner.rollout import build_arm
    from planner.self_pairs import problem_self_pairs

    problem = _ur10_problem()
    arm = build_arm(problem)
    sel = problem_self_pairs(problem, arm)
    names = {frozenset((arm.bodies[a], arm.bodies[b])) for a, b in sel.started}
    assert frozenset(("wrist_1_link", "wrist_3_link")) in names
    assert not set(sel.started) & set(sel.kept) and not set(sel.started) & set(sel.removed)
    # every pair measured at q0 by one evaluator over all of them (no Euclidean screen)
    every = sel.kept + sel.started
    lp = ClearanceEvaluator((), "l1", 1.0, len(arm.body_joints), arm.vertices_per_link,
                            bodies=(), self_pairs=every)
    j = lp(np.asarray(arm.link_vertices(problem.robot.q0)), 0.0).own.values[:, 0]
    assert np.all(j[: len(sel.kept)] >= 0.03) and np.all(j[len(sel.kept):] < 0.03)
    assert np.allclose(sel.start_values, j[len(sel.kept):], atol=1e-12)
    lines = sel.describe(arm.bodies)
    assert any("wrist_1_link / wrist_3_link" in line and "at robot.q0" in line
               and "robot.srdf" in line for line in lines)
    assert build_controller(problem, arm).self_pairs == sel.kept


def test_a_pair_inside_its_margin_at_q0_does_not_throw_the_light_wrist_about():
    # With the pair in the law its channel pushed 10 N m through the null space onto
    # wrist_3_joint (least inertia 5e-4 kg m^2) from the first sample: 38x its velocity
    # limit, 1456 of 3500 samples saturated, giving way for the whole run.
    from planner.rollout import rollout

    traj = rollout(_ur10_problem(), engine="fused")
    s = traj.summary()
    assert traj.ok and not s.collided and not s.left_limits
    assert s.saturated == 0 and s.max_speed_ratio < 1.0, (s.saturated, s.max_speed_ratio)
