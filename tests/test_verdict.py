"""planner.verdict: a spatial rollout judged on the URDF's meshes and joint limits."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')

from planner.problem import SpatialRobotSpec
from planner.robots import named_arm
from planner.verdict import NEAR, joint_margins, spatial_verdict

Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
PANDA = SpatialRobotSpec(q0=tuple(Q0), dq0=(0.0,) * 7, model="panda")


def _path(samples: int = 240) -> np.ndarray:
    s = np.linspace(0.0, 1.0, samples)[:, None]
    return Q0 + np.sin(np.pi * s) * np.array([0.8, 0.3, -0.5, 0.4, 0.6, -0.3, 0.9])


def test_joint_margins_are_the_distance_to_the_nearer_limit_and_negative_outside():
    lower, upper = np.array([-1.0, 0.0]), np.array([1.0, 2.0])
    q = np.array([[0.5, 1.9], [-1.2, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(joint_margins(q, lower, upper), [0.1, -0.2, 1.0])


def test_a_strided_verdict_has_the_exact_minimum_and_skips_no_collision():
    arm = named_arm("panda")
    q = _path()
    box = np.array([[x, y, z] for x in (0.3, 0.4) for y in (0.21, 0.31) for z in (0.4, 0.6)])
    obstacles = [np.repeat(box[None], len(q), axis=0)]
    every = spatial_verdict(PANDA, arm, q, obstacles, ["box"], stride=1)
    strided = spatial_verdict(PANDA, arm, q, obstacles, ["box"], stride=10)
    assert every.measured.all() and not strided.measured.all()
    seen = strided.measured
    assert every.clearance.min() < NEAR  # near contact: the minimum is made exact
    assert strided.clearance[seen].min() == pytest.approx(every.clearance.min(), abs=1e-9)
    # the self pairs stay beyond NEAR: their least measured distance is no lower than the truth
    assert every.self_clearance.min() > NEAR
    assert strided.self_clearance[seen].min() >= every.self_clearance.min() - 1e-9
    np.testing.assert_allclose(strided.clearance[seen], every.clearance[seen], atol=1e-9)
    assert np.all(strided.clearance[~seen] <= every.clearance[~seen] + 1e-9)  # lower bounds
    assert np.array_equal(strided.clearance <= 0, every.clearance <= 0)
    np.testing.assert_allclose(strided.joint_margin, every.joint_margin)


def test_a_box_through_a_link_is_a_collision_named_by_the_pair():
    arm = named_arm("panda")
    q = np.repeat(Q0[None], 3, axis=0)
    centre = arm.joint_positions(Q0)[4]  # joint 5 (the forearm), inside a link mesh
    box = centre + 0.02 * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1)
                                    for z in (-1, 1)])
    verdict = spatial_verdict(PANDA, arm, q, [np.repeat(box[None], 3, axis=0)], ["cube"])
    assert np.all(verdict.clearance <= 0.0)
    assert verdict.pair[0][1] == "cube" and verdict.pair[0][0].startswith("panda_link")
    assert np.all(verdict.self_clearance > 0.1)  # the start pose is far from itself
