"""planner.control: the law's parts, each on its own (eq. 9, 12, 26-30, section 3.3 step 4)."""

from __future__ import annotations

import ast
import dataclasses
import inspect

import casadi as ca
import numpy as np
import pytest

import planner.control as control
from planner.control import (
    AvoidancePolicy,
    ConfigurationController,
    Gains,
    JointSpeedLimits,
    LinePath,
    TaskTerm,
    adaptive_update,
    axis_bounds,
    control_law,
    planar_point_jacobian,
    smoothstep_weight,
)
from planner.describing import describing_function, describing_matrix
from planner.errors import InputError
from planner.problem import ControlSpec
from planner.robots import PlanarArm

ARM = PlanarArm([0.1] * 4, [1.0] * 4)
GAINS = Gains.for_arm(4.0, ARM.reach, ControlSpec(), 4)
RNG = np.random.default_rng(7)


class KinematicsOnly:
    """The arm as the controller may see it: kinematics, and nothing of the dynamics."""

    def __init__(self, arm):
        self.n, self.vertices_per_link, self.reach = arm.n, arm.vertices_per_link, arm.reach
        self.dim, self.bodies, self.body_joints = arm.dim, arm.bodies, arm.body_joints
        self.self_collision_pairs = arm.self_collision_pairs
        f = arm.functions
        self.functions = type("F", (), {name: getattr(f, name) for name in (
            "joint_positions", "joint_axes", "jacobian", "link_vertices", "angular_jacobian",
            "end_effector_rotation", "link_point_jacobians")})()


def test_controller_never_reads_the_dynamic_model():
    source = inspect.getsource(control)
    for name in ("mass_matrix", "coriolis", "gravity_torque", "bias", "forward_dynamics",
                 "cartesian_inertia", "model_buffer"):
        assert name not in source
    imported = {n.module for n in ast.walk(ast.parse(source)) if isinstance(n, ast.ImportFrom)}
    assert "planner.robots" not in imported
    path = LinePath(np.array([0.28, 0.0]), np.array([0.28, 0.08]), 1.0)
    box = np.array([[175, 105], [235, 105], [235, 135], [175, 135.0]])
    ctl = ConfigurationController(KinematicsOnly(ARM), path, GAINS,
                                  obstacles=[(box, np.zeros(2))], scale=1e-3)
    q = np.array([np.pi / 4, -np.pi / 2, np.pi / 2, -np.pi / 2])
    out = ctl.step(0.0, q, np.zeros(4), 1e-3)
    assert out.torque.shape == (4,) and np.all(np.isfinite(out.torque))


def test_point_jacobian_matches_the_robot_models_derived_one():
    for _ in range(20):
        q = RNG.uniform(-np.pi, np.pi, 4)
        joints = ARM.joint_positions(q)
        link = int(RNG.integers(0, 4))
        x = joints[link] + RNG.uniform(0, 1) * (joints[link + 1] - joints[link])
        assert np.allclose(np.array(planar_point_jacobian(joints, link, x)),
                           ARM.link_point_jacobian(q, link, x), atol=1e-12)


@pytest.mark.parametrize("profile, blend", [("linear", 0.0), ("linear", 0.1), ("quintic", 0.0)])
def test_line_path_velocity_and_acceleration_are_its_derivatives(profile, blend):
    path = LinePath(np.array([0.25, 0.015]), np.array([0.25, -0.065]), 1.6, profile, 1.0,
                    np.array([0.287, 0.094]), blend=blend)
    h = 1e-5
    for t in np.linspace(0.01, 2.55, 37):
        _, v0, a0 = path(t)
        xp, vp, _ = path(t + h)
        xm, vm, _ = path(t - h)
        assert np.allclose((xp - xm) / (2 * h), v0, atol=1e-6)
        assert np.allclose((vp - vm) / (2 * h), a0, atol=1e-3)
    assert np.allclose(path(0.0)[0], [0.287, 0.094]) and np.allclose(path(1.0)[0], [0.25, 0.015])
    assert np.allclose(path(5.0)[0], [0.25, -0.065]) and np.allclose(path(5.0)[1], 0.0)


@pytest.mark.parametrize("approach", [0.0, 0.5])
def test_blended_linear_path_has_a_continuous_velocity_and_is_the_papers_line_between(approach):
    # Fig. 4: X_d(t) = [282.8, 50 t] mm from an arm at rest. Unblended, the desired velocity
    # steps 0 -> 50 mm/s at the start (and at an approach's end) and back at the end.
    start, end, duration, blend = np.array([0.2828, 0.0]), np.array([0.2828, 0.085]), 1.7, 0.1
    path = LinePath(start, end, duration, "linear", approach, start - [0.01, 0.0], blend=blend)
    v = (end - start) / duration
    dt = 5e-4
    t = np.arange(0.0, approach + duration + 0.3, dt)
    x, vel, acc = (np.array(a) for a in zip(*(path(tk) for tk in t), strict=True))
    jumps = np.abs(np.diff(vel, axis=0)).max()
    assert jumps <= np.abs(acc).max() * dt * 1.01 + 1e-12  # no step anywhere
    assert np.abs(acc).max() < 10 * np.linalg.norm(v) / blend  # bounded: 4.4 v / blend here
    assert np.allclose(vel[0], 0.0) and np.allclose(vel[-1], 0.0)
    middle = (t >= approach + blend) & (t <= approach + duration - blend)
    np.testing.assert_allclose(x[middle], start + np.outer(t[middle] - approach, v), atol=1e-12)
    np.testing.assert_allclose(vel[middle], np.broadcast_to(v, vel[middle].shape), atol=1e-12)
    assert np.allclose(path(approach)[0], start) and np.allclose(path(approach + duration)[0], end)
    assert np.linalg.norm(vel, axis=1).max() <= 1.78 * np.linalg.norm(v)  # the catch-up
    bare = LinePath(start, end, duration, "linear", approach, start, blend=0.0)
    assert np.allclose(bare(approach + 1e-9)[1], v)  # the step the blend removes


def test_a_blend_longer_than_half_the_line_is_refused():
    with pytest.raises(InputError, match="blend: must be in"):
        LinePath(np.zeros(2), np.ones(2), 1.0, blend=0.6)


def test_adaptive_law_integrates_f_and_keeps_gains_within_their_bounds():
    state = [0.0, 100.0, 10.0, 0.0]
    params = dict(kp0=100.0, kv0=10.0, kj0=0.0, kj_max=2.0, wp=10.0, d1=50.0, a1=1e6, b1=1e6,
                  g1=1e6)
    for _ in range(1000):
        force, state = adaptive_update(state, 0.01, 0.001, 1.0, 1.0, 1e-3, **params)
    f, kp, kv, kj = (float(v) for v in state)
    assert f == pytest.approx(50.0 * (10 * 0.01 + 0.001) * 1.0, rel=1e-9)
    assert kp == pytest.approx(200.0) and kv == pytest.approx(20.0) and kj == pytest.approx(2.0)
    force, _ = adaptive_update(state, 0.01, 0.001, 1.0, 1.0, 1e-3, **params)
    assert float(force) == pytest.approx(f + 200 * 0.01 + 20 * 0.001 + 2.0)


def test_avoidance_weight_is_zero_above_j_min_one_deep_inside_and_continuous():
    j = np.linspace(0.0, 0.08, 801)
    w = np.array([float(smoothstep_weight(v, 0.05, 0.25)) for v in j])
    assert np.all(w[j >= 0.05] == 0.0) and np.all(w[j <= 0.0375] == 1.0)
    assert np.all(np.diff(w) <= 1e-15)  # falls as J rises
    assert np.max(np.abs(np.diff(w))) < 0.02  # no jump anywhere (step 1e-4 in J)


def scene_pair():
    q = np.array([np.pi / 4, -np.pi / 2, np.pi / 2, -np.pi / 2])
    box = np.array([[190.0, 80.0], [230.0, 80.0], [230.0, 110.0], [190.0, 110.0]])
    return q, box


@pytest.mark.parametrize("metric", ["describing", "l1"])
def test_avoidance_torque_raises_the_clearance_it_acts_on(metric):
    q, box = scene_pair()
    j_min = 0.6 if metric == "describing" else 30.0  # paper J: only link 1 is in range here
    path = LinePath(ARM.end_effector(q), ARM.end_effector(q), 1.0)
    ctl = ConfigurationController(ARM, path, GAINS, obstacles=[(box, np.zeros(2))],
                                  metric=metric, j_min=j_min, scale=1e-3)
    out = ctl.step(0.0, q, np.zeros(4), 1e-3)
    assert out.active >= 1 and np.count_nonzero(out.avoidance_forces) == out.active
    form = "paper" if metric == "describing" else "l1"

    def clearance(qq):
        links = [v * 1e3 for v in ARM.link_vertices(qq)]
        return describing_matrix(links, [box], form=form).values.min()

    tau = out.contributions["avoidance"]
    step = 1e-4 * tau / np.linalg.norm(tau)
    assert clearance(q + step) > clearance(q) > 0.0


def test_self_motion_damping_produces_no_end_effector_force():
    ctl = ConfigurationController(ARM, LinePath(np.zeros(2), np.zeros(2), 1.0), GAINS)
    for _ in range(10):
        q, qd = RNG.uniform(-2, 2, 4), RNG.normal(size=4)
        out = ctl.step(0.0, q, qd, 1e-3)
        tau = out.contributions["self_motion_damping"]
        # tau lies in the null space of Je: it maps to no Cartesian force through Je tau = 0
        assert np.linalg.norm(ARM.jacobian(q) @ tau) < 1e-4 * np.linalg.norm(tau) + 1e-12
        assert tau @ qd <= 1e-12  # it only dissipates


def test_contributions_sum_to_the_torque():
    q, box = scene_pair()
    path = LinePath(ARM.end_effector(q), ARM.end_effector(q) + [0, 0.05], 1.0)
    ctl = ConfigurationController(ARM, path, GAINS, obstacles=[(box, np.zeros(2))],
                                  metric="l1", j_min=30.0, scale=1e-3)
    out = ctl.step(0.3, q, RNG.normal(size=4), 1e-3)
    assert set(out.contributions) == {"tracking", "self_motion_damping", "avoidance",
                                      "self_motion_clearance", "clearance_floor"}
    assert np.allclose(sum(out.contributions.values()), out.torque, atol=1e-12)
    paper = ConfigurationController(ARM, path, GAINS, obstacles=[(box, np.zeros(2))],
                                    metric="l1", j_min=30.0, scale=1e-3, law="paper")
    out = paper.step(0.3, q, RNG.normal(size=4), 1e-3)
    assert set(out.contributions) == {"tracking", "self_motion_damping", "avoidance"}
    assert np.allclose(sum(out.contributions.values()), out.torque, atol=1e-12)


def test_gains_scale_with_the_arms_mass_and_reach():
    light = Gains.for_arm(4.0, 0.4, ControlSpec(), 4)
    heavy = Gains.for_arm(40.0, 0.4, ControlSpec(), 4)
    long = Gains.for_arm(4.0, 4.0, ControlSpec(), 4)
    assert heavy.kp == pytest.approx(10 * light.kp) and heavy.null == pytest.approx(10 * light.null)
    assert long.kp == pytest.approx(light.kp) and long.length == pytest.approx(10 * light.length)


# A light last link (its effective inertia 1/100 of the others'): the caps bind there.
LIGHT = PlanarArm([0.1] * 4, [1.0, 1.0, 1.0, 0.01])
LIGHT_GAINS = Gains.for_arm(3.01, LIGHT.reach, ControlSpec(), 4,
                            joint_inertia=LIGHT.least_joint_inertia())


def test_gains_cap_each_joints_dampers_and_springs_at_the_sampled_bound():
    g, dt, inertia = LIGHT_GAINS, 1.0 / ControlSpec().rate_hz, LIGHT.least_joint_inertia()
    for value in (g.null, g.kv_l):
        damping = g.joint_damping(value)
        assert np.all(damping * dt / inertia <= control.DAMPING_BOUND * (1 + 1e-12))
        assert np.all(damping <= value) and damping[0] == value  # the heavy joints keep it
    for value in (g.kq, g.kq_l):
        stiffness = g.joint_stiffness(value)
        assert np.all(np.sqrt(stiffness * dt**2 / inertia)
                      <= control.DAMPING_BOUND / 2 * (1 + 1e-12))
    assert g.joint_damping(g.null)[-1] < g.null  # it binds on the light link
    assert GAINS.joint_damping(GAINS.null) == GAINS.null  # no inertia given: no cap
    with pytest.raises(InputError, match=r"^joint_inertia: "):
        Gains.for_arm(3.01, LIGHT.reach, ControlSpec(), 4, joint_inertia=[1.0, 1.0, 0.0, 1.0])
    with pytest.raises(InputError, match=r"^joint_inertia: "):
        Gains.for_arm(3.01, LIGHT.reach, ControlSpec(), 4, joint_inertia=[1.0])


def test_capped_self_motion_damping_is_minus_n_d_n_qd_off_singular_poses_and_dissipates():
    g = LIGHT_GAINS
    ctl = ConfigurationController(LIGHT, LinePath(np.zeros(2), np.zeros(2), 1.0), g)
    d = np.minimum(g.null, np.asarray(g.damping_cap))
    for _ in range(10):
        q, qd = RNG.uniform(-2, 2, 4), RNG.normal(size=4)
        tau = ctl.step(0.0, q, qd, 1e-3).contributions["self_motion_damping"]
        je = LIGHT.jacobian(q)
        projector = np.eye(4) - je.T @ np.linalg.solve(
            je @ je.T + g.regularisation**2 * np.eye(2), je)
        exact = -projector @ (d * (projector @ qd)) - g.null * (
            projector - projector @ projector) @ qd
        np.testing.assert_allclose(tau, exact, rtol=1e-9, atol=1e-14)
        if np.linalg.svd(je, compute_uv=False)[-1] > 0.1 * LIGHT.reach:  # away from singular
            np.testing.assert_allclose(tau, -projector @ (d * (projector @ qd)), rtol=0,
                                       atol=1e-4 * np.linalg.norm(tau))
        assert np.linalg.norm(je @ tau) < 1e-4 * np.linalg.norm(tau) + 1e-12
        assert tau @ qd <= 1e-15


# --------------------------------------------------------------------------- the two laws


def law_inputs(ctl, q, qd, t=0.0):
    """The law's inputs at (q, qd), as ConfigurationController.step builds them."""
    kin = ctl.kinematics(q, qd)
    c = ctl.clearance(kin.vertices, t)
    return dict(q=q, qd=qd, t=t, dt=1e-3, state=ctl.state, values=c.values.ravel(),
                points=c.link_points.reshape(-1, 2), directions=c.directions.reshape(-1, 2),
                located=c.located.ravel().astype(float), slopes=c.slopes.ravel(),
                scene=ctl.scene)  # the scene's numbers: a missing input would be zeros


def near_scene(law: str, gap: float):
    """Fig. 4's pose with a box ``gap`` mm (l1) beside link 1's middle, on its outer side."""
    q = np.array([np.pi / 4, -np.pi / 2, np.pi / 2, -np.pi / 2])
    mid = ARM.joint_positions(q)[0:2].mean(axis=0) * 1e3
    corner = mid + np.array([-gap / 2, gap / 2])  # link 1 runs at 45 degrees: l1 = sqrt(2) D
    box = corner + np.array([[0.0, 0.0], [0.0, 30.0], [-30.0, 30.0], [-30.0, 0.0]])
    path = LinePath(ARM.end_effector(q), ARM.end_effector(q), 1.0)
    ctl = ConfigurationController(ARM, path, GAINS, obstacles=[(box, np.zeros(2))],
                                  metric="l1", j_min=20.0, scale=1e-3, law=law)
    return ctl, q


TOWARDS = np.array([0.5, -0.3, 0.2, -0.4])  # link 1 turning towards the box


@pytest.mark.parametrize("part", ["avoidance", "self_motion_clearance"])
def test_nullspace_avoidance_leaves_the_end_effector_alone_until_the_floor(part):
    # 19 mm l1 from the box with J_min = 20 mm: inside the threshold, above the point where
    # the floor may start to yield (18.5 mm, halfway to the wall at 17 mm): the channel and the
    # self-motion brake act in the null space only (they never yield).
    ctl, q = near_scene("nullspace", 19.0)
    out = ctl.step(0.0, q, 0.1 * TOWARDS, 1e-3)  # slowly: the floor watches, does not push
    assert 18.5 < out.clearance.values.min() < 20.0 and out.yielding == 0.0
    tau = out.contributions[part]
    assert np.linalg.norm(tau) > 1e-6
    assert np.linalg.norm(ARM.jacobian(q) @ tau) < 1e-4 * np.linalg.norm(tau)


def test_the_self_motion_brake_with_smoothing_is_a_first_order_low_pass_of_the_unsmoothed():
    # kn_time T: y_k = y_(k-1) + dt / (dt + T) (u_k - y_(k-1)), from y = 0, u the unfiltered
    # brake at the same states; T = 0 is the unfiltered brake itself (no states).
    ctl, q = near_scene("nullspace", 19.0)
    raw = [ctl.step(0.0, q, 0.1 * TOWARDS, 1e-3).contributions["self_motion_clearance"],
           ctl.step(1e-3, q, 0.2 * TOWARDS, 1e-3).contributions["self_motion_clearance"]]
    assert np.linalg.norm(raw[0]) > 1e-6 and not np.allclose(raw[0], raw[1])
    base = ctl.state.size
    smooth = dataclasses.replace(GAINS, kn_time=0.01)
    mid = ARM.joint_positions(q)[0:2].mean(axis=0) * 1e3 + np.array([-9.5, 9.5])
    box = mid + np.array([[0.0, 0.0], [0.0, 30.0], [-30.0, 30.0], [-30.0, 0.0]])
    path = LinePath(ARM.end_effector(q), ARM.end_effector(q), 1.0)
    ctl = ConfigurationController(ARM, path, smooth, obstacles=[(box, np.zeros(2))],
                                  metric="l1", j_min=20.0, scale=1e-3, law="nullspace")
    assert ctl.state.size == base + ARM.n
    a = 1e-3 / (1e-3 + 0.01)
    y1 = ctl.step(0.0, q, 0.1 * TOWARDS, 1e-3).contributions["self_motion_clearance"]
    y2 = ctl.step(1e-3, q, 0.2 * TOWARDS, 1e-3).contributions["self_motion_clearance"]
    np.testing.assert_allclose(y1, a * raw[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(y2, y1 + a * (raw[1] - y1), rtol=1e-9, atol=1e-12)


def test_the_floors_share_at_the_end_effector_is_its_yield_weight():
    # Approaching 10% faster than allowed: the floor pushes, and the rate part of its yield
    # weight releases a few percent of the projection; Je tau_b = sigma F_b Je Jc^T n.
    ctl, q = near_scene("nullspace", 19.0)
    out = ctl.step(0.0, q, np.zeros(4), 1e-3)
    c = out.clearance
    jc = ARM.link_point_jacobian(q, 0, c.link_points[0, 0])
    row = jc.T @ c.directions[0, 0]
    allowed = float(ctl.policy.allowed_speed(c.values[0, 0], c.slopes[0, 0]))
    qd = -1.1 * allowed * row / (row @ row)  # the critical point approaches at 1.1 r
    ctl, q = near_scene("nullspace", 19.0)
    out = ctl.step(0.0, q, qd, 1e-3)
    tau = out.contributions["clearance_floor"]
    je = ARM.jacobian(q)
    null_row = row - np.linalg.pinv(je) @ (je @ row)
    force = tau @ null_row / (row @ null_row)
    sigma = (je @ tau) @ (je @ row) / (force * (je @ row) @ (je @ row))
    assert force > 0 and 0.0 < out.yielding < 0.1
    assert sigma == pytest.approx(out.yielding, rel=1e-3)


def test_the_papers_law_lets_the_avoidance_force_reach_the_end_effector():
    ctl, q = near_scene("paper", 18.0)
    out = ctl.step(0.0, q, TOWARDS, 1e-3)
    tau = out.contributions["avoidance"]
    assert out.active == 1 and out.yielding == 1.0  # eq. 12: all of it reaches the tip
    assert np.linalg.norm(ARM.jacobian(q) @ tau) > 0.1 * np.linalg.norm(tau)
    assert "clearance_floor" not in out.contributions


def test_below_the_wall_the_floor_pushes_the_end_effector_too():
    # 14.5 mm from the box: below the wall (1 - 3/4 margin) J_min = 17 mm, so the floor is
    # released from the projection (sigma = 1): its torque is Jc^T n F_b as printed.
    ctl, q = near_scene("nullspace", 14.5)
    out = ctl.step(0.0, q, np.zeros(4), 1e-3)
    assert out.clearance.values.min() < ctl.policy.wall and out.yielding == 1.0
    tau = out.contributions["clearance_floor"]
    assert np.linalg.norm(ARM.jacobian(q) @ tau) > 0.1 * np.linalg.norm(tau)
    c = out.clearance
    jc = ARM.link_point_jacobian(q, 0, c.link_points[0, 0])
    row = jc.T @ c.directions[0, 0]
    assert np.allclose(tau, row * (row @ tau) / (row @ row), atol=1e-9)  # along Jc^T n only


def test_yield_weight_starts_halfway_down_the_margin_and_is_whole_at_the_wall():
    pol = AvoidancePolicy("nullspace", 0.05, 0.2, 1e-3)
    assert pol.floor == pytest.approx(0.04) and pol.wall == pytest.approx(0.0425)
    j = np.linspace(0.03, 0.06, 301)
    s = np.array([float(pol.yield_weight(v)) for v in j])
    assert np.all(s[j >= 0.05 - 0.5 * 0.0075 + 1e-12] == 0.0) and np.all(s[j <= 0.0425] == 1.0)
    assert np.all(np.diff(s) <= 1e-15) and np.max(np.abs(np.diff(s))) < 0.05


def test_allowed_approach_speed_falls_to_zero_at_the_wall_and_asks_for_a_retreat_below():
    pol = AvoidancePolicy("nullspace", 30.0, 0.2, 1e-3, floor_time=0.05)
    slope = 1000.0  # a distance in mm: 1000 units per metre
    above = float(pol.allowed_speed(pol.wall + 3.0, slope))
    assert above == pytest.approx(3e-3 / 0.05)  # m/s: the rest of the margin per tau
    assert float(pol.allowed_speed(pol.wall, slope)) == 0.0
    assert float(pol.allowed_speed(pol.wall - 1.0, slope)) == pytest.approx(-1e-3 / 0.005)
    # approaching faster than allowed by the speed allowed at J_min: the projection is
    # released whatever the depth, and the release is held, decaying, once the speed is back
    at_j_min = float(pol.allowed_speed(pol.j_min, slope))
    sigma, held = pol.pair_yield(pol.j_min, slope, -2.0 * at_j_min, 0.0, 1e-3)
    assert float(sigma) == 1.0 and float(held) == 1.0
    sigma, held = pol.pair_yield(pol.j_min, slope, 0.0, held, 1e-3)
    assert float(sigma) == pytest.approx(np.exp(-1e-3 / pol.HOLD))
    for _ in range(300):  # 0.3 s = 6 HOLD: below 1%, and then exactly 0
        sigma, held = pol.pair_yield(pol.j_min, slope, 0.0, held, 1e-3)
    assert float(sigma) == 0.0



def test_the_depth_yield_weight_reads_the_measure_lead_ahead():
    # A damper on the relief (AvoidancePolicy.pair_yield): a point retreating at s m/s is
    # weighted as the measure lead |dv/dx| s higher, one approaching (slower than the floor
    # allows, so the speed part stays 0) as that much lower.
    pol = AvoidancePolicy("nullspace", 30.0, 0.2, 1e-3, floor_time=0.05)
    assert pol.lead == pytest.approx(0.005)
    slope, v = 1000.0, pol.wall + 1.0  # mm per m; inside the weight's ramp
    for speed in (0.015, -0.015):
        assert -speed < float(pol.allowed_speed(v, slope))
        sigma, held = pol.pair_yield(v, slope, speed, 0.0, 1e-3)
        ahead = float(pol.yield_weight(v + pol.lead * slope * speed))
        assert float(held) == 0.0 and float(sigma) == pytest.approx(ahead, abs=1e-15)
        assert 0.0 < ahead < 1.0 and ahead != pytest.approx(float(pol.yield_weight(v)))

def test_the_law_and_its_margin_are_checked():
    with pytest.raises(InputError, match="law"):
        AvoidancePolicy("transpose", 0.05, 0.2, 1e-3)
    with pytest.raises(InputError, match="margin"):
        AvoidancePolicy("nullspace", 0.05, 1.0, 1e-3)


def test_relief_takes_out_only_the_tasks_push_towards_the_obstacle():
    ctl, q = near_scene("nullspace", 14.5)  # below the wall: sigma = 1
    out = ctl.step(0.0, q, np.zeros(4), 1e-3)
    c = out.clearance
    row = ARM.link_point_jacobian(q, 0, c.link_points[0, 0]).T @ c.directions[0, 0]
    sym = law_inputs(ctl, q, np.zeros(4))
    import casadi as ca

    from planner.control import LawSymbols, PairSpec

    args = {k: ca.DM(np.atleast_1d(v)) for k, v in sym.items()}
    s = LawSymbols(args["q"], args["qd"], args["t"], args["dt"],
                   ca.DM(ARM.joint_positions(q)), ca.DM(ARM.jacobian(q)), args["values"],
                   ca.DM(sym["points"]), ca.DM(sym["directions"]), args["located"],
                   args["slopes"])
    inward, outward = -row, row + np.array([0.0, -0.2, 0.1, 0.05])  # a_p . outward > 0
    pairs = [PairSpec(i, i, 0, (0.0, 0.0), (0.0, 0.0)) for i in range(4)]
    held = [0.0] * 4
    relieved = np.array(ctl.policy.relieve(s, ca.DM(inward), pairs, held)[0]).ravel()
    # no push inwards left, up to the damping lambda^2 / |a|^2 (1e-4 here) of the division
    assert abs(row @ relieved) < 1e-3 * np.linalg.norm(row) ** 2
    kept = np.array(ctl.policy.relieve(s, ca.DM(outward), pairs, held)[0]).ravel()
    assert np.allclose(kept, outward)  # pushing away: untouched


def test_a_pair_in_contact_keeps_its_last_direction_and_critical_point():
    # At J = 0 the LP's optimum is a face: its critical point and direction depend on how the
    # solver got there, so two engines may return different ones. The law must not use them.
    ctl, q = near_scene("nullspace", 18.0)
    qd = TOWARDS
    ctl.step(0.0, q, qd, 1e-3)  # clear of contact: the pair's memory is set
    args = law_inputs(ctl, q, qd, 1e-3)
    args["values"] = np.zeros_like(args["values"])
    outs = []
    for trial in range(2):
        a = dict(args)
        a["points"] = args["points"] + RNG.normal(scale=1e-3, size=args["points"].shape)
        a["directions"] = RNG.normal(size=args["directions"].shape) * (trial + 1)
        a["slopes"] = args["slopes"] * (1.0 + trial)
        outs.append(ctl.law(**a))
    for name in ("tau", "state_next"):
        np.testing.assert_allclose(np.array(outs[0][name]), np.array(outs[1][name]),
                                   rtol=0, atol=1e-12)
    # ... and they are the law's torques at this state, not a trivial zero
    step = ctl.step(1e-3, q, qd, 1e-3)
    assert np.linalg.norm(np.array(outs[0]["tau"])) > 1e-3 * np.linalg.norm(step.torque) > 0


# --------------------------------------------------------------------------- anti-windup


def test_integrators_hold_while_the_command_exceeds_an_effort_and_the_torque_is_unchanged():
    q = np.array([np.pi / 4, -np.pi / 2, np.pi / 2, -np.pi / 2])
    path = LinePath(ARM.end_effector(q), ARM.end_effector(q) + [0, 0.05], 1.0)
    free = ConfigurationController(ARM, path, GAINS)  # a planar arm: no effort limits
    held = ConfigurationController(ARM, path, GAINS, effort=np.full(4, 1e-3))
    start = free.state.copy()
    qd = RNG.normal(size=4)
    a, b = free.step(0.3, q, qd, 1e-3), held.step(0.3, q, qd, 1e-3)
    assert np.max(np.abs(a.torque)) > 1e-3  # the command exceeds the limits
    np.testing.assert_array_equal(a.torque, b.torque)
    tracking = slice(0, 8)  # (f, Kp, Kv, Kj) of x and y
    assert np.any(free.state[tracking] != start[tracking])  # integrating an error
    np.testing.assert_array_equal(held.state[tracking], start[tracking])
    roomy = ConfigurationController(ARM, path, GAINS, effort=np.full(4, 1e9))
    roomy.step(0.3, q, qd, 1e-3)
    np.testing.assert_array_equal(roomy.state, free.state)  # below the limits: as without


@pytest.mark.parametrize("effort", [np.ones(3), np.array([1.0, 1.0, np.nan, 1.0]),
                                    np.array([1.0, 0.0, 1.0, 1.0])])
def test_effort_limits_of_the_wrong_shape_or_not_positive_are_refused_naming_effort(effort):
    path = LinePath(np.array([0.28, 0.0]), np.array([0.28, 0.08]), 1.0)
    with pytest.raises(InputError, match="effort"):
        ConfigurationController(ARM, path, GAINS, effort=effort)


# --------------------------------------------------------------------------- joint speeds


class _Push:
    """A task with a constant torque, for the limit's composition."""

    name = "push"

    def __init__(self, torque) -> None:
        self.torque = np.asarray(torque, float)

    def initial_state(self):
        return np.zeros(0)

    def term(self, s, state):
        return TaskTerm(ca.DM(self.torque), ca.SX(0, 1))


class _SafePush(_Push):
    name = "safe push"
    safety = True


def _limited_torque(speeds, pushes, safe, limits, damping):
    law = control_law(ARM, [_Push(pushes), _SafePush(safe), JointSpeedLimits(limits, damping)],
                      0)
    q = np.array([np.pi / 4, -np.pi / 2, np.pi / 2, -np.pi / 2])
    out = law(q=q, qd=speeds, t=0.3, dt=1e-3, state=np.zeros(0))
    return np.asarray(out["tau"]).ravel(), np.asarray(out["torque_joint_speed_limits"]).ravel()


def test_below_eight_tenths_of_its_speed_limit_a_joint_is_neither_clipped_nor_braked():
    limits = np.array([np.inf, 2.0, np.inf, 1.0])
    pushes, safe = np.array([1.0, 2.0, -3.0, -4.0]), np.array([0.5, 0.5, 0.5, 0.5])
    tau, limit = _limited_torque(np.array([5.0, 1.59, 0.0, -0.79]), pushes, safe, limits, 7.0)
    np.testing.assert_array_equal(limit, np.zeros(4))
    np.testing.assert_array_equal(tau, pushes + safe)


def test_a_push_along_a_fast_joints_motion_is_clipped_by_at_most_its_damper_but_a_brake_is_not():
    # Joint 2 at 0.85 of its limit pushed along its motion: 2 b (|qd| - 0.8 vmax) = 1.4 of
    # its 2 N m taken away; joint 4 at 0.85 too, pushed against its motion (a brake): kept.
    limits = np.array([np.inf, 2.0, np.inf, 1.0])
    pushes, safe = np.array([1.0, 2.0, -3.0, 4.0]), np.zeros(4)
    tau, limit = _limited_torque(np.array([5.0, 1.7, 0.0, -0.85]), pushes, safe, limits, 7.0)
    np.testing.assert_allclose(limit, [0.0, -2.0 * 7.0 * (1.7 - 1.6), 0.0, 0.0], rtol=1e-12,
                               atol=1e-12)
    np.testing.assert_allclose(tau, pushes + limit, rtol=1e-12)


def test_above_nine_tenths_a_joint_is_braked_and_clipped_whole_but_a_safety_push_stays():
    # The safety task (the clearance floor, the joint-limit channels) pushes joint 2 along
    # its motion too: its push reaches the joint whole; the other task's is taken away.
    limits = np.array([np.inf, 2.0, np.inf, 1.0])
    pushes, safe = np.array([1.0, 2.0, -3.0, -4.0]), np.array([0.0, 1.5, 0.0, -0.25])
    damping = np.array([1.0, 7.0, 1.0, 3.0])
    tau, limit = _limited_torque(np.array([5.0, 2.2, 0.0, -1.5]), pushes, safe, limits,
                                 damping)
    brake = [0.0, -7.0 * (2.2 - 1.8), 0.0, 3.0 * (1.5 - 0.9)]
    np.testing.assert_allclose(limit, np.add(brake, [0.0, -2.0, 0.0, 4.0]), rtol=1e-12)
    np.testing.assert_allclose(tau, [1.0, 1.5 + brake[1], -3.0, -0.25 + brake[3]], rtol=1e-12)


def test_the_floor_and_the_joint_limit_channels_are_the_tasks_the_speed_limit_leaves_alone():
    safety = {cls.__name__ for cls in vars(control).values()
              if isinstance(cls, type) and getattr(cls, "safety", False)}
    assert safety == {"ClearanceFloor", "JointLimitChannels"}


def test_a_controller_with_speed_limits_brakes_a_fast_joint_and_not_a_slow_one():
    q = np.array([np.pi / 4, -np.pi / 2, np.pi / 2, -np.pi / 2])
    path = LinePath(ARM.end_effector(q), ARM.end_effector(q) + [0, 0.05], 1.0)
    limits = np.array([np.inf, 2.0, np.inf, 1.0])
    gains = Gains.for_arm(4.0, ARM.reach, ControlSpec(), 4,
                          joint_inertia=ARM.least_joint_inertia())
    slow = np.array([5.0, 1.59, 0.0, -0.79])  # joint 1 has no limit
    out = ConfigurationController(ARM, path, gains, speed_limits=limits).step(0.3, q, slow, 1e-3)
    np.testing.assert_array_equal(out.contributions["joint_speed_limits"], np.zeros(4))
    fast = np.array([5.0, 2.2, 0.0, -1.5])
    out = ConfigurationController(ARM, path, gains, speed_limits=limits).step(0.3, q, fast, 1e-3)
    others = sum(v for k, v in out.contributions.items() if k != "joint_speed_limits")
    cap = np.asarray(gains.damping_cap)
    brake = np.array([0.0, -cap[1] * (2.2 - 1.8), 0.0, cap[3] * (1.5 - 0.9)])
    sign = np.sign(fast)
    room = 2.0 * cap * np.maximum(np.abs(fast) - 0.8 * limits, 0.0)
    clipped = np.where(np.isfinite(limits),
                       sign * np.minimum(np.maximum(sign * others, 0.0), room), 0.0)
    np.testing.assert_allclose(out.contributions["joint_speed_limits"], brake - clipped,
                               rtol=1e-12, atol=1e-12)


def test_speed_limits_that_are_not_positive_or_of_the_wrong_shape_are_refused_by_name():
    path = LinePath(np.array([0.28, 0.0]), np.array([0.28, 0.08]), 1.0)
    for bad in (np.ones(3), np.array([1.0, -1.0, 1.0, 1.0]), np.array([1.0, np.nan, 1, 1])):
        with pytest.raises(InputError, match="speed_limits"):
            ConfigurationController(ARM, path, GAINS, speed_limits=bad)


def test_the_axis_bound_never_exceeds_the_l1_describing_function():
    # Against another LP solver (HiGHS through qpsolvers), on random hulls at every distance
    # from overlapping to far apart: the bound is the dual's objective at a feasible w.
    rng = np.random.default_rng(7)
    links = rng.normal(size=(60, 12, 3)) * rng.uniform(0.05, 0.3, size=(60, 1, 3))
    others = rng.normal(size=(60, 8, 3)) * 0.1 + rng.normal(size=(60, 1, 3)) * rng.uniform(
        0.0, 1.5, size=(60, 1, 1))
    bounds = axis_bounds(links, others)
    exact = np.array([describing_function(h, f, form="l1", backend="qpsolvers:highs").value
                      for h, f in zip(links, others, strict=True)])
    assert np.all(bounds <= exact + 1e-9)
    assert np.mean(bounds > 0.5 * exact) > 0.5  # and it is not a trivial bound


def test_the_axis_bound_is_the_l1_describing_function_where_the_axis_is_the_best_one():
    box = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    for gap in (0.25, 3.0):
        other = box + [1.0 + gap, 0.0, 0.0]
        bound = axis_bounds(box[None], other[None])[0]
        assert bound == pytest.approx(gap, abs=1e-12)
        assert describing_function(box, other, form="l1").value == pytest.approx(gap, abs=1e-9)
    # Coinciding means give no axis: no bound.
    assert axis_bounds(box[None], box[None])[0] == -np.inf
