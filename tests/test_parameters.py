"""The scene's numbers as Function inputs (planner.parameters, planner.rollout.shape_key):
one set of Functions, and one compiled library, serves every scene of a shape."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scenes import edited, fig4

import planner.rollout as ro
from planner.parameters import SceneParameters, column, symbolic_copy
from planner.problem import from_dict, load
from planner.rollout import rollout, shape_key


def test_parameters_keep_shapes_and_column_major_order():
    params = SceneParameters()
    a = params.add("a", 2.0)
    b = params.add("b", [1.0, 2.0, 3.0])
    c = params.add("c", [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    assert a.shape == (1, 1) and b.shape == (3, 1) and c.shape == (3, 2)
    f = ca.Function("f", [params.symbol], [a, b, c])
    out = f(params.values)
    assert float(out[0]) == 2.0
    np.testing.assert_array_equal(np.array(out[1]).ravel(), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(np.array(out[2]), [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    assert params.layout == (("a", ()), ("b", (3,)), ("c", (3, 2)))
    assert params.size == 10


def test_a_symbolic_copy_skips_validation_and_keeps_the_original():
    from planner.control import AvoidancePolicy

    policy = AvoidancePolicy("nullspace", 0.05, 0.2, 1e-3)
    sym = symbolic_copy(policy, j_min=ca.SX.sym("j"))
    assert policy.j_min == 0.05 and isinstance(sym.j_min, ca.SX)
    assert isinstance(column((1.0, 2.0)), ca.DM) and column(sym.j_min) is sym.j_min


SAME_SHAPE = [  # each changes numbers only: the Functions read them as inputs
    ("obstacles.0.vertices", [[185.0, 110.0], [250.0, 112.0], [246.0, 140.0], [180.0, 138.0]]),
    ("obstacles.0.velocity", [0.0, -20.0]),
    ("avoidance.j_min", 0.07),
    ("avoidance.band", 0.4),
    ("avoidance.margin", 0.3),
    ("trajectory.end", [270.0, 90.0]),
    ("trajectory.duration", 1.3),
    ("control.frequency", 30.0),
    ("control.adaptation", 0.5),
    ("name", "other"),
]
OTHER_SHAPE = [  # each changes what the Functions are made of
    ("obstacles.0.vertices", [[185.0, 110.0], [250.0, 112.0], [246.0, 140.0]]),
    ("avoidance.metric", "l1"),
    ("avoidance.law", "paper"),
    ("robot.lengths", [100.0, 100.0, 100.0, 100.5]),
    ("robot.masses", [1.0, 1.0, 1.0, 2.0]),
    ("trajectory.approach", 0.3),
    ("trajectory.profile", "quintic"),
    ("length_unit", "m"),
]


@pytest.mark.parametrize(("key", "value"), SAME_SHAPE, ids=[k for k, _ in SAME_SHAPE])
def test_numbers_leave_the_shape_alone(key, value):
    assert shape_key(from_dict(edited(fig4(), key, value))) == shape_key(from_dict(fig4()))


@pytest.mark.parametrize(("key", "value"), OTHER_SHAPE, ids=[k for k, _ in OTHER_SHAPE])
def test_structure_changes_the_shape(key, value):
    data = edited(fig4(), key, value)
    if key == "length_unit":  # the same scene in metres
        data = edited(data, "robot.lengths", [0.1] * 4)
        data = edited(edited(data, "trajectory.start", [0.2828, 0.0]), "trajectory.end",
                      [0.2828, 0.085])
        data = edited(data, "obstacles.0.vertices",
                      [[0.175, 0.105], [0.235, 0.105], [0.235, 0.135], [0.175, 0.135]])
    assert shape_key(from_dict(data)) != shape_key(from_dict(fig4()))


def _changed_scene():
    """Fig. 4 with every kind of scene number changed at once (one shape)."""
    data = fig4()
    for key, value in SAME_SHAPE:
        data = edited(data, key, value)
    return from_dict(data)


@pytest.mark.parametrize("engine", ["plain", "fused"])
def test_functions_built_for_one_scene_run_another_as_its_own(engine):
    # The numbers reach the Functions: the reused run is the other scene's, not the first's,
    # and equals what Functions built for it alone give.
    first, other = from_dict(fig4()), _changed_scene()
    ro.clear_functions()
    own = rollout(other, engine=engine)
    assert own.functions == "built"
    ro.clear_functions()
    a = rollout(first, engine=engine)
    b = rollout(other, engine=engine)
    ro.clear_functions()
    assert a.functions == "built" and b.functions == "reused"
    assert np.max(np.abs(b.q - own.q)) <= 1e-9
    assert np.max(np.abs(b.x_d - own.x_d)) <= 1e-9
    assert np.max(np.abs(b.q[: a.q.shape[0]] - a.q[: b.q.shape[0]])) > 1e-2


def test_a_reused_fused_step_gives_the_plain_path_of_its_scene():
    # The fused step's own inputs (obstacle vertices and velocities) against the plain path,
    # which computes J from the problem's obstacles directly.
    first, other = from_dict(fig4()), _changed_scene()
    ro.clear_functions()
    rollout(first, engine="fused")
    fused = rollout(other, engine="fused")
    plain = rollout(other, engine="plain")
    ro.clear_functions()
    assert fused.functions == "reused"
    assert np.max(np.abs(fused.q - plain.q)) <= 1e-9
    assert np.max(np.abs(fused.J - plain.J)) <= 1e-9
    assert fused.summary().min_j == pytest.approx(plain.summary().min_j, abs=1e-12)


def test_functions_of_another_shape_are_refused_by_name():
    from planner.errors import PlannerError
    from planner.rollout import build_arm, build_controller

    p = load("paper-fig4")
    q = from_dict(edited(fig4(), "obstacles", fig4()["obstacles"] * 2))
    arm = build_arm(p)
    law = build_controller(q, arm).law  # two obstacles: more scene numbers
    kin = build_controller(p, arm).kinematics.function
    with pytest.raises(PlannerError, match="functions: the law reads"):
        build_controller(p, arm, functions=(kin, law))


def test_a_spatial_scene_reuses_the_rigid_step_of_its_shape():
    # The Panda's rigid LPs read the obstacles' vertices and velocities as inputs too.
    pytest.importorskip("pinocchio")
    import dataclasses

    p = load("panda-shelf")
    p = p.replace(simulation=dataclasses.replace(p.simulation, duration=0.3))
    box = p.obstacles[0]
    moved = tuple(tuple(np.add(v, [0.0, 0.03, -0.02])) for v in box.vertices)
    q = p.replace(obstacles=(dataclasses.replace(box, vertices=moved,
                                                 velocity=(0.0, 0.05, 0.0)),
                             *p.obstacles[1:]),
                  avoidance=dataclasses.replace(p.avoidance, j_min=0.04))
    assert shape_key(p) == shape_key(q)
    ro.clear_functions()
    a = rollout(p, engine="fused")
    b = rollout(q, engine="fused")
    plain = rollout(q, engine="plain")
    ro.clear_functions()
    assert (a.functions, b.functions) == ("built", "reused")
    assert np.max(np.abs(b.q - plain.q)) <= 1e-9
    assert np.max(np.abs(b.J - plain.J)) <= 1e-9
    assert np.max(np.abs(a.q - b.q)) > 1e-3
