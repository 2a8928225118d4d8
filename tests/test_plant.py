"""planner.plant: the simulated motors (torque saturation, optional gravity compensation)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.plant import applied_torque, plant_step, saturated_joints
from planner.robots import cached_arm

pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')

from planner.robots import named_arm

Q = np.array([0.1, -0.3, 0.2, -2.2, 0.3, 2.0, 0.8])


def test_a_planar_arm_without_effort_limits_is_integrated_unchanged():
    arm = cached_arm((0.1, 0.1, 0.1), (1.0, 1.0, 1.0), rk4_substeps=2)
    x, tau = np.r_[0.3, -0.5, 0.7, 0.1, 0.2, -0.3], np.array([50.0, -80.0, 1e3])
    np.testing.assert_array_equal(np.asarray(plant_step(arm)(x, tau, 1e-3)),
                                  np.asarray(arm.functions.step(x, tau, 1e-3)))


def test_torques_beyond_the_urdf_effort_limits_are_clipped_before_the_dynamics():
    arm = named_arm("panda", rk4_substeps=2)
    effort = arm.limits.effort
    x = np.r_[Q, 0.1 * np.ones(7)]
    tau = np.array([200.0, -120.0, 5.0, 90.0, -30.0, 11.0, 13.0])
    clipped = np.clip(tau, -effort, effort)
    assert not np.array_equal(clipped, tau)
    got = np.asarray(plant_step(arm)(x, tau, 1e-3)).ravel()
    want = np.asarray(arm.functions.step(x, clipped, 1e-3)).ravel()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    assert saturated_joints(arm, Q[None], tau[None]).tolist() == [5]  # joints 1, 2, 4, 5, 7


def test_gravity_compensation_adds_g_of_q_to_the_command_then_clips():
    arm = named_arm("panda", rk4_substeps=2)
    g = arm.gravity_torque(Q)
    tau = np.array([1.0, 80.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    applied = np.asarray(applied_torque(arm, Q, tau, gravity_compensation=True)).ravel()
    np.testing.assert_allclose(applied, np.clip(tau + g, -arm.limits.effort, arm.limits.effort),
                               rtol=0, atol=1e-12)
    # Holding still: a compensated arm commanded zero torque does not move (to RK4's order).
    x = np.r_[Q, np.zeros(7)]
    held = np.asarray(plant_step(arm, gravity_compensation=True)(x, np.zeros(7), 1e-3)).ravel()
    np.testing.assert_allclose(held, x, rtol=0, atol=1e-12)
    fell = np.asarray(plant_step(arm)(x, np.zeros(7), 1e-3)).ravel()
    assert np.abs(fell[7:]).max() > 1e-3  # without it, gravity moves the arm
