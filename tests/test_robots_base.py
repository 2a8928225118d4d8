"""Tests of planner.robots.base's helpers shared by planar and spatial arms: the orientation
error (for ``orientation = "hold"``) against axis-angle rotations built here."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from planner.robots import orientation_error

SETTINGS = settings(max_examples=30, deadline=None)


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    u = axis / np.linalg.norm(axis)
    k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def planar(angle: float) -> np.ndarray:
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


axes = arrays(np.float64, 3, elements=st.floats(-1, 1)).filter(lambda a: np.linalg.norm(a) > 0.1)


@SETTINGS
@given(axes, axes, st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_the_error_is_sine_times_the_world_axis_to_the_desired_frame(a, b, start, turn):
    rotation = axis_angle(a, start)
    desired = axis_angle(b, turn) @ rotation  # turned about the world axis b
    e, lmat = orientation_error(rotation, desired)
    np.testing.assert_allclose(np.array(e).ravel(), np.sin(turn) * b / np.linalg.norm(b),
                               atol=1e-12)
    e0, l0 = orientation_error(rotation, rotation)
    np.testing.assert_allclose(np.array(e0), 0, atol=1e-15)
    np.testing.assert_allclose(np.array(l0), np.eye(3), atol=1e-12)
    assert np.array(lmat).shape == (3, 3)


@SETTINGS
@given(axes, axes, st.floats(-1.5, 1.5), arrays(np.float64, 3, elements=st.floats(-2, 2)))
def test_the_rate_is_minus_l_times_the_angular_velocity(a, b, turn, w):
    """de/dt = -L w for a frame turning at w (world) towards a fixed desired frame."""
    rotation = axis_angle(a, 0.7)
    desired = axis_angle(b, turn) @ rotation
    h = 1e-6
    spin = np.linalg.norm(w)
    turning = [axis_angle(w, s * h * spin) @ rotation if spin > 0 else rotation for s in (1, -1)]
    rate = (np.array(orientation_error(turning[0], desired)[0])
            - np.array(orientation_error(turning[1], desired)[0])).ravel() / (2 * h)
    lmat = np.array(orientation_error(rotation, desired)[1])
    np.testing.assert_allclose(rate, -lmat @ w, atol=1e-7)


@SETTINGS
@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_in_the_plane_the_error_is_the_sine_of_the_angle_difference(theta, theta_d):
    e, c = orientation_error(planar(theta), planar(theta_d))
    assert float(e) == pytest.approx(np.sin(theta_d - theta), abs=1e-12)
    assert float(c) == pytest.approx(np.cos(theta_d - theta), abs=1e-12)
    # the planar error is the 3D error's z component for the same rotations about z
    e3, l3 = orientation_error(axis_angle(np.array([0, 0, 1.0]), theta),
                               axis_angle(np.array([0, 0, 1.0]), theta_d))
    assert float(e3[2]) == pytest.approx(float(e), abs=1e-12)
    assert float(l3[2, 2]) == pytest.approx(float(c), abs=1e-12)
