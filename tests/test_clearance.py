"""Tests of planner.clearance: batched J and D of an arm at many configurations.

Witnesses: one describing_matrix / distance_matrix call per configuration (the batch must
equal them to 1e-9), and the closed-form planar polygon distance (no QP) for D.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner.clearance import ClearanceBatch, clearance
from planner.describing import describing_matrix
from planner.distance import distance_matrix
from planner.errors import InputError
from planner.geometry import polygon_distance
from planner.problem import load
from planner.robots import PlanarArm
from planner.rollout import build_arm

FIG4 = load("paper-fig4")


def links_mm(arm, q):
    return [v / FIG4.scale for v in arm.link_vertices(q)]


@pytest.mark.parametrize("form", ["paper", "l1"])
def test_a_batch_equals_one_call_per_configuration(form) -> None:
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (90, 4))
    c = clearance(FIG4, q, form=form)
    arm = build_arm(FIG4)
    obstacles = [o.vertices_at(0.0) for o in FIG4.obstacles]
    assert c.values.shape == c.distance.shape == (90, 4, 1) and c.unit == "mm"
    for k in range(0, 90, 7):
        one_j = describing_matrix(links_mm(arm, q[k]), obstacles, form=form)
        one_d = distance_matrix(links_mm(arm, q[k]), obstacles)
        np.testing.assert_allclose(c.values[k], one_j.values, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(c.link_points[k], one_j.link_points, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(c.distance[k], one_d.values, rtol=1e-9, atol=1e-9)
        assert tuple(c.argmin[k]) == one_j.argmin
        assert c.min_distance[k] == pytest.approx(one_d.value, abs=1e-9)


def test_distance_is_the_closed_form_planar_distance() -> None:
    arm = PlanarArm([0.3, 0.25, 0.2], [1.0, 1.0, 1.0])
    boxes = [np.array([[0.3, 0.2], [0.5, 0.2], [0.5, 0.35], [0.3, 0.35]]),
             np.array([[-0.4, -0.1], [-0.2, -0.3], [-0.1, -0.1]])]
    q = np.random.default_rng(1).uniform(-np.pi, np.pi, (40, 3))
    c = clearance(arm, q, obstacles=boxes)
    assert c.unit == "m"
    for k in range(40):
        for i, h in enumerate(arm.link_vertices(q[k])):
            for j, f in enumerate(boxes):
                assert c.distance[k, i, j] == pytest.approx(polygon_distance(h, f), abs=1e-9)
    least = c.distance.reshape(40, -1).min(axis=1)
    np.testing.assert_array_equal(c.min_distance, least)
    i, j = c.argmin_distance[5]
    assert c.distance[5, i, j] == least[5]


def test_one_configuration_and_moving_obstacles() -> None:
    moving = FIG4.replace(obstacles=(dataclasses.replace(FIG4.obstacles[0],
                                                         velocity=(-10.0, 5.0)),))
    q0 = np.asarray(FIG4.robot.q0)
    c = clearance(moving, q0, t=0.5)
    assert isinstance(c, ClearanceBatch) and c.values.shape == (1, 4, 1)
    arm = build_arm(FIG4)
    there = [moving.obstacles[0].vertices_at(0.5)]
    np.testing.assert_allclose(c.values[0], describing_matrix(links_mm(arm, q0), there).values,
                               rtol=1e-9, atol=1e-9)
    assert c.value[0] == c.values[0].min()


def test_without_distance_there_is_no_distance() -> None:
    c = clearance(FIG4, np.asarray(FIG4.robot.q0), distance=False)
    assert c.distance is None
    with pytest.raises(InputError, match=r"^distance: "):
        _ = c.min_distance


@pytest.mark.parametrize(("q", "message"), [
    (np.zeros((3, 2)), r"^q: expected a \(K, 4\) array"),
    (np.zeros((0, 4)), r"^q: expected a \(K, 4\) array"),
    ([[0.0, 0.0, np.nan, 0.0]], r"^q: non-finite joint angle in configuration 0"),
    ([["a", "b", "c", "d"]], r"^q: not an array of numbers"),
])
def test_bad_configurations_raise_input_error_naming_q(q, message) -> None:
    with pytest.raises(InputError, match=message):
        clearance(FIG4, q)


def test_bad_sources_obstacles_and_forms_are_input_errors() -> None:
    q = np.zeros((1, 4))
    with pytest.raises(InputError, match=r"^source: "):
        clearance("paper-fig4", q)
    with pytest.raises(InputError, match=r"^obstacles: need at least one"):
        clearance(FIG4.replace(obstacles=()), q)
    with pytest.raises(InputError, match=r"^obstacles\[0\]: "):
        clearance(FIG4, q, obstacles=[[(0.0, np.inf)]])
    with pytest.raises(InputError, match=r"^form: "):
        clearance(FIG4, q, form="L1")
