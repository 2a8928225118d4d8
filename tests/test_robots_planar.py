"""Tests of planner.robots.

Kinematics against the paper's eq. 31-35 typed out by hand, dynamics against textbook closed forms
and structural properties (symmetry, skew symmetry, energy conservation), the Cartesian model
against eq. 5-8, and input validation. Arms are built once per parameter set (CasADi construction
costs time); hypothesis draws the states.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from planner.errors import InputError
from planner.robots import PlanarArm, point_jacobian

SETTINGS = settings(max_examples=40, deadline=None)
G = 9.81


@cache
def unit_arm(n: int, link_width: float = 0.0) -> PlanarArm:
    """The paper's arm (section 4): unit lengths; unit masses, gravity on."""
    return PlanarArm([1.0] * n, [1.0] * n, gravity=G, link_width=link_width)


@cache
def varied_arm(n: int) -> PlanarArm:
    """An arm with unequal lengths, masses, centres of mass and inertias."""
    rng = np.random.default_rng(100 + n)
    lengths = rng.uniform(0.3, 1.5, n)
    masses = rng.uniform(0.5, 3.0, n)
    com = lengths * rng.uniform(0.2, 0.8, n)
    inertias = masses * lengths**2 * rng.uniform(0.02, 0.2, n)
    return PlanarArm(lengths, masses, inertias=inertias, com=com, gravity=G)


def angles(n: int) -> st.SearchStrategy[np.ndarray]:
    return arrays(np.float64, n, elements=st.floats(-np.pi, np.pi))


def rates(n: int) -> st.SearchStrategy[np.ndarray]:
    return arrays(np.float64, n, elements=st.floats(-3.0, 3.0))


def sums(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s_1, s_12, s_123, ... and c_1, c_12, ... as in the paper's eq. 31."""
    theta = np.cumsum(q)
    return np.sin(theta), np.cos(theta)


# --------------------------------------------------------------------- eq. 31-35 typed by hand
def printed_eq32_34(q: np.ndarray, link: int, a: float) -> np.ndarray:
    """Eq. 32-34 exactly as printed (unit link lengths); link is 0-based (paper's link + 1)."""
    (s1, s12, s123, _), (c1, c12, c123, _) = sums(q)
    if link == 0:  # eq. 32
        return np.array([[-a * s1, 0, 0, 0], [a * c1, 0, 0, 0]])
    if link == 1:  # eq. 33
        return np.array([[-s1 - a * s12, -a * s12, 0, 0], [c1 + a * c12, a * c12, 0, 0]])
    # eq. 34 is printed transposed
    jc_t = np.array(
        [
            [-s1 - s12 - a * s123, c1 + c12 + a * c123],
            [-s12 - a * s123, c12 + a * c123],
            [-a * s123, a * c123],
            [0, 0],
        ]
    )
    return jc_t.T


def scaled_eq32_35(q: np.ndarray, lengths: np.ndarray, link: int, a: float) -> np.ndarray:
    """Eq. 32-34 for link lengths l1..l4 (each joint-to-joint term gets its l), plus the last
    link, which the paper leaves out; a is the distance from the link's proximal joint (eq. 35)."""
    (s1, s12, s123, s1234), (c1, c12, c123, c1234) = sums(q)
    l1, l2, l3, _ = lengths
    if link == 0:
        return np.array([[-a * s1, 0, 0, 0], [a * c1, 0, 0, 0]])
    if link == 1:
        return np.array([[-l1 * s1 - a * s12, -a * s12, 0, 0], [l1 * c1 + a * c12, a * c12, 0, 0]])
    if link == 2:
        jc_t = np.array(
            [
                [-l1 * s1 - l2 * s12 - a * s123, l1 * c1 + l2 * c12 + a * c123],
                [-l2 * s12 - a * s123, l2 * c12 + a * c123],
                [-a * s123, a * c123],
                [0, 0],
            ]
        )
        return jc_t.T
    jc_t = np.array(
        [
            [
                -l1 * s1 - l2 * s12 - l3 * s123 - a * s1234,
                l1 * c1 + l2 * c12 + l3 * c123 + a * c1234,
            ],
            [-l2 * s12 - l3 * s123 - a * s1234, l2 * c12 + l3 * c123 + a * c1234],
            [-l3 * s123 - a * s1234, l3 * c123 + a * c1234],
            [-a * s1234, a * c1234],
        ]
    )
    return jc_t.T


@SETTINGS
@given(q=angles(4))
def test_end_effector_is_eq31(q: np.ndarray) -> None:
    (s1, s12, s123, s1234), (c1, c12, c123, c1234) = sums(q)
    printed = np.array([c1 + c12 + c123 + c1234, s1 + s12 + s123 + s1234])
    np.testing.assert_allclose(unit_arm(4).end_effector(q), printed, atol=1e-12)
    arm = varied_arm(4)
    l1, l2, l3, l4 = arm.lengths
    scaled = np.array(
        [
            l1 * c1 + l2 * c12 + l3 * c123 + l4 * c1234,
            l1 * s1 + l2 * s12 + l3 * s123 + l4 * s1234,
        ]
    )
    np.testing.assert_allclose(arm.end_effector(q), scaled, atol=1e-12)
    np.testing.assert_allclose(arm.joint_positions(q)[-1], scaled, atol=1e-12)


@SETTINGS
@given(q=angles(4), link=st.integers(0, 2), fraction=st.floats(0.0, 1.0))
def test_point_jacobians_equal_printed_eq32_34_for_unit_links(
    q: np.ndarray, link: int, fraction: float
) -> None:
    arm = unit_arm(4)
    np.testing.assert_allclose(
        arm.point_jacobian(q, link, fraction), printed_eq32_34(q, link, fraction), atol=1e-12
    )


@SETTINGS
@given(q=angles(4), link=st.integers(0, 3), fraction=st.floats(0.0, 1.0))
def test_point_jacobians_equal_eq32_35_scaled_by_link_lengths(
    q: np.ndarray, link: int, fraction: float
) -> None:
    arm = varied_arm(4)
    alpha = fraction * arm.lengths[link]
    expected = scaled_eq32_35(q, arm.lengths, link, alpha)
    np.testing.assert_allclose(arm.point_jacobian(q, link, alpha), expected, atol=1e-12)
    # The Function tuple is what the NumPy method calls; check it directly too.
    direct = arm.functions.point_jacobians[link](q, alpha).full()
    np.testing.assert_allclose(direct, expected, atol=1e-12)


@SETTINGS
@given(q=angles(4), link=st.integers(0, 3), fraction=st.floats(0.0, 1.0))
def test_link_point_jacobian_on_axis_equals_point_jacobian(
    q: np.ndarray, link: int, fraction: float
) -> None:
    arm = varied_arm(4)
    joints = arm.joint_positions(q)
    x = joints[link] + fraction * (joints[link + 1] - joints[link])
    alpha = np.linalg.norm(x - joints[link])  # eq. 35
    np.testing.assert_allclose(
        arm.link_point_jacobian(q, link, x), arm.point_jacobian(q, link, alpha), atol=1e-12
    )


@SETTINGS
@given(
    q=angles(4),
    link=st.integers(0, 3),
    x=arrays(np.float64, 2, elements=st.floats(-3.0, 3.0)),
)
def test_link_point_jacobian_is_ez_cross_lever_arm(q: np.ndarray, link: int, x: np.ndarray) -> None:
    arm = varied_arm(4)
    joints = arm.joint_positions(q)
    expected = np.zeros((2, 4))
    for j in range(link + 1):
        expected[:, j] = [-(x[1] - joints[j, 1]), x[0] - joints[j, 0]]
    np.testing.assert_allclose(arm.link_point_jacobian(q, link, x), expected, atol=1e-12)


def test_link_point_jacobian_predicts_motion_of_attached_point() -> None:
    arm = varied_arm(4)
    rng = np.random.default_rng(1)
    q, dq = rng.uniform(-np.pi, np.pi, 4), rng.normal(size=4)
    x = np.array([0.4, -0.7])
    h = 1e-6
    for link in range(4):

        def attached(qq: np.ndarray, link: int = link) -> np.ndarray:
            # x expressed in link-local coordinates at q, carried along to configuration qq.
            joints, joints_q = arm.joint_positions(qq), arm.joint_positions(q)
            angle = np.cumsum(qq)[link] - np.cumsum(q)[link]
            rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
            return joints[link] + rotation @ (x - joints_q[link])

        numeric = (attached(q + h * dq) - attached(q - h * dq)) / (2 * h)
        np.testing.assert_allclose(arm.link_point_jacobian(q, link, x) @ dq, numeric, atol=1e-8)


@pytest.mark.parametrize("n", range(2, 9))
def test_jacobian_matches_central_differences(n: int) -> None:
    arm = varied_arm(n)
    rng = np.random.default_rng(n)
    h = 1e-6
    for q in rng.uniform(-np.pi, np.pi, (5, n)):
        numeric = np.column_stack(
            [
                (arm.end_effector(q + h * e) - arm.end_effector(q - h * e)) / (2 * h)
                for e in np.eye(n)
            ]
        )
        np.testing.assert_allclose(arm.jacobian(q), numeric, atol=1e-8)


@SETTINGS
@given(q=angles(4), qd=rates(4))
def test_jacobian_dot_qd_is_time_derivative_of_jacobian_along_qd(
    q: np.ndarray, qd: np.ndarray
) -> None:
    arm = varied_arm(4)
    h = 1e-6
    numeric = (arm.jacobian(q + h * qd) - arm.jacobian(q - h * qd)) / (2 * h) @ qd
    np.testing.assert_allclose(arm.jacobian_dot_qd(q, qd), numeric, atol=1e-6)


# --------------------------------------------------------------------- dynamics
@pytest.mark.parametrize("n", [1, 2, 4, 7])
def test_mass_matrix_is_symmetric_positive_definite(n: int) -> None:
    arm = varied_arm(n)
    for q in np.random.default_rng(n).uniform(-np.pi, np.pi, (20, n)):
        h = arm.mass_matrix(q)
        np.testing.assert_allclose(h, h.T, rtol=0, atol=1e-12)
        assert np.linalg.eigvalsh(h).min() > 0


@cache
def christoffel(n: int) -> ca.Function:
    """(q, qd) -> (C, dH/dt), C from the Christoffel symbols of the arm's H, built independently."""
    arm = varied_arm(n)
    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    h = arm.functions.mass_matrix(q)
    dh_dq = ca.jacobian(ca.vec(h), q)
    dh = [ca.reshape(dh_dq[:, k], n, n) for k in range(n)]  # dh[k][i, j] = dH_ij / dq_k
    c = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(n):
            for k in range(n):
                c[i, j] += 0.5 * (dh[k][i, j] + dh[j][i, k] - dh[i][j, k]) * qd[k]
    h_dot = sum((dh[k] * qd[k] for k in range(n)), ca.SX.zeros(n, n))
    return ca.Function("christoffel", [q, qd], [c, h_dot])


@pytest.mark.parametrize("n", [2, 4])
@SETTINGS
@given(data=st.data())
def test_coriolis_is_christoffel_form_and_dh_minus_2c_is_skew(n: int, data: st.DataObject) -> None:
    arm = varied_arm(n)
    q, qd = data.draw(angles(n)), data.draw(rates(n))
    c, h_dot = (m.full() for m in christoffel(n)(q, qd))
    np.testing.assert_allclose(c @ qd, arm.coriolis(q, qd), atol=1e-10)
    skew = h_dot - 2 * c
    np.testing.assert_allclose(skew, -skew.T, atol=1e-10)


@cache
def pendulum() -> PlanarArm:
    return PlanarArm([0.8], [1.5], inertias=[0.07], com=[0.6], gravity=G)


@cache
def two_link() -> PlanarArm:
    return PlanarArm([0.7, 0.5], [2.0, 1.3], inertias=[0.11, 0.04], com=[0.3, 0.2], gravity=G)


def test_least_joint_inertia_is_the_two_link_closed_forms_least_effective_inertia() -> None:
    # 1 / (H^-1)_jj = det H / H_kk (k the other joint): the inertia a torque on joint j alone
    # accelerates with the other joint free; both depend on q2 only, minimised on a fine grid.
    arm = two_link()
    (l1, _), (m1, m2), (i1, i2), (c1, c2) = arm.lengths, arm.masses, arm.inertias, arm.com
    cos2 = np.cos(np.linspace(-np.pi, np.pi, 200001))
    h11 = i1 + i2 + m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cos2)
    h12 = i2 + m2 * (c2**2 + l1 * c2 * cos2)
    h22 = i2 + m2 * c2**2
    least = np.array([np.min(h11 - h12**2 / h22), np.min(h22 - h12**2 / h11)])
    got = arm.least_joint_inertia()
    assert got.shape == (2,) and np.all(got >= least * (1 - 1e-12))  # sampled: never below
    np.testing.assert_allclose(got, least, rtol=1e-3)
    assert got[1] < 0.5 * h22  # well below H_22, the inertia with joint 1 held


@SETTINGS
@given(q=angles(1), qd=rates(1), tau=st.floats(-20.0, 20.0))
def test_one_link_arm_is_the_pendulum(q: np.ndarray, qd: np.ndarray, tau: float) -> None:
    arm = pendulum()
    (m,), (inertia,), (c,) = arm.masses, arm.inertias, arm.com
    np.testing.assert_allclose(arm.mass_matrix(q), [[inertia + m * c**2]], rtol=1e-12)
    np.testing.assert_allclose(arm.coriolis(q, qd), [0.0], atol=1e-12)
    np.testing.assert_allclose(arm.gravity_torque(q), m * G * c * np.cos(q), atol=1e-12)
    # (I + m c^2) qdd + m g c cos q = tau
    qdd = (tau - m * G * c * np.cos(q[0])) / (inertia + m * c**2)
    np.testing.assert_allclose(arm.forward_dynamics(q, qd, [tau]), [qdd], rtol=1e-10, atol=1e-12)


@SETTINGS
@given(q=angles(2), qd=rates(2), tau=arrays(np.float64, 2, elements=st.floats(-20.0, 20.0)))
def test_two_link_arm_matches_textbook_closed_form(
    q: np.ndarray, qd: np.ndarray, tau: np.ndarray
) -> None:
    arm = two_link()
    (l1, _), (m1, m2), (i1, i2), (c1, c2) = arm.lengths, arm.masses, arm.inertias, arm.com
    cos2 = np.cos(q[1])
    h11 = i1 + i2 + m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cos2)
    h12 = i2 + m2 * (c2**2 + l1 * c2 * cos2)
    h22 = i2 + m2 * c2**2
    mass = np.array([[h11, h12], [h12, h22]])
    h = -m2 * l1 * c2 * np.sin(q[1])
    coriolis = np.array([h * qd[1] ** 2 + 2 * h * qd[0] * qd[1], -h * qd[0] ** 2])
    gravity = np.array(
        [
            (m1 * c1 + m2 * l1) * G * np.cos(q[0]) + m2 * c2 * G * np.cos(q.sum()),
            m2 * c2 * G * np.cos(q.sum()),
        ]
    )
    np.testing.assert_allclose(arm.mass_matrix(q), mass, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(arm.coriolis(q, qd), coriolis, atol=1e-12)
    np.testing.assert_allclose(arm.gravity_torque(q), gravity, atol=1e-12)
    np.testing.assert_allclose(arm.bias(q, qd), coriolis + gravity, atol=1e-12)
    qdd = np.linalg.solve(mass, tau - coriolis - gravity)
    np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), qdd, rtol=1e-9, atol=1e-9)


@SETTINGS
@given(q=angles(4), qd=rates(4))
def test_energy_is_quadratic_kinetic_and_height_weighted_potential(
    q: np.ndarray, qd: np.ndarray
) -> None:
    arm = varied_arm(4)
    kinetic, potential = arm.energy(q, qd)
    assert kinetic == pytest.approx(0.5 * qd @ arm.mass_matrix(q) @ qd, rel=1e-12, abs=1e-12)
    joints = arm.joint_positions(q)
    unit = (joints[1:] - joints[:-1]) / arm.lengths[:, None]
    heights = joints[:-1, 1] + arm.com * unit[:, 1]
    assert potential == pytest.approx(G * arm.masses @ heights, rel=1e-12, abs=1e-12)


def test_free_motion_conserves_energy_to_fourth_order_in_dt() -> None:
    # 4-link arm, gravity on, tau = 0, 2 s with RK4. Measured relative drift: 9.1e-8 at 1 ms,
    # 1.4e-6 at 2 ms. Falling freely the distal links whip up to ~36 rad/s; from other starting
    # states (e.g. qd = [0.3, 0.2, -0.1, 0.4]) the drift at 1 ms is 7.7e-6, so 1e-6 at 1 ms is
    # a property of this state, while the order of convergence is not.
    arm = unit_arm(4)
    x0 = np.array([np.pi / 3, -np.pi / 6, np.pi / 4, -np.pi / 8, 0.5, -0.5, 0.5, -0.5])
    e0 = sum(float(e) for e in arm.functions.energy(x0[:4], x0[4:]))

    def drift(dt: float) -> float:
        steps = round(2.0 / dt)
        states = arm.functions.step.mapaccum(steps)(x0, np.zeros(4), dt)
        kinetic, potential = arm.functions.energy.map(steps)(states[:4, :], states[4:, :])
        return float(np.abs((kinetic + potential).full() - e0).max() / abs(e0))

    fine, coarse = drift(1e-3), drift(2e-3)
    assert fine < 1e-6
    assert 10 < coarse / fine < 25  # RK4: halving dt divides the error by about 2^4


def test_step_is_classic_rk4_of_forward_dynamics() -> None:
    arm = varied_arm(3)
    rng = np.random.default_rng(3)
    q, qd, tau = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    dt = 0.01

    def rate(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[3:], arm.forward_dynamics(x[:3], x[3:], tau)])

    x = np.concatenate([q, qd])
    k1 = rate(x)
    k2 = rate(x + dt / 2 * k1)
    k3 = rate(x + dt / 2 * k2)
    k4 = rate(x + dt * k3)
    expected = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(np.concatenate(arm.step(q, qd, tau, dt)), expected, atol=1e-12)


def test_rk4_substeps_equal_repeated_smaller_steps() -> None:
    base = varied_arm(3)
    arm = PlanarArm(
        base.lengths, base.masses, inertias=base.inertias, com=base.com, gravity=G, rk4_substeps=4
    )
    rng = np.random.default_rng(4)
    q, qd, tau = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    q_ref, qd_ref = q, qd
    for _ in range(4):
        q_ref, qd_ref = base.step(q_ref, qd_ref, tau, 0.005)
    q_sub, qd_sub = arm.step(q, qd, tau, 0.02)
    np.testing.assert_allclose(q_sub, q_ref, atol=1e-12)
    np.testing.assert_allclose(qd_sub, qd_ref, atol=1e-12)


def test_step_composes_into_symbolic_functions() -> None:
    arm = unit_arm(2)
    x, tau = ca.SX.sym("x", 4), ca.SX.sym("tau", 2)
    two_steps = arm.functions.step(arm.functions.step(x, tau, 0.01), tau, 0.01)
    assert isinstance(two_steps, ca.SX)
    f = ca.Function("two_steps", [x, tau], [two_steps])
    q, qd = np.array([0.3, -0.2]), np.array([0.5, 0.1])
    once = arm.step(*arm.step(q, qd, np.ones(2), 0.01), np.ones(2), 0.01)
    np.testing.assert_allclose(
        f(np.concatenate([q, qd]), np.ones(2)).full().ravel(), np.concatenate(once), atol=1e-12
    )


# --------------------------------------------------------------------- Cartesian model
@pytest.mark.parametrize("n", [2, 3, 4])
@SETTINGS
@given(data=st.data())
def test_cartesian_model_returns_the_force_applied_through_transpose_jacobian(
    n: int, data: st.DataObject
) -> None:
    # With T = Je^T F (eq. 6), Hx Xdd + Vx = F (eq. 5) holds exactly, redundant or not.
    arm = varied_arm(n)
    q, qd = data.draw(angles(n)), data.draw(rates(n))
    force = data.draw(arrays(np.float64, 2, elements=st.floats(-50.0, 50.0)))
    je = arm.jacobian(q)
    if np.linalg.cond(je) > 1e4:
        return  # near a singularity Hx is ill-conditioned and the identity loses digits
    qdd = arm.forward_dynamics(q, qd, je.T @ force)
    xdd = je @ qdd + arm.jacobian_dot_qd(q, qd)  # eq. 3
    reconstructed = arm.cartesian_inertia(q) @ xdd + arm.cartesian_bias(q, qd)
    np.testing.assert_allclose(reconstructed, force, rtol=1e-6, atol=1e-6)


@SETTINGS
@given(q=angles(2), qd=rates(2), tau=arrays(np.float64, 2, elements=st.floats(-20.0, 20.0)))
def test_two_link_cartesian_model_holds_for_any_torque(
    q: np.ndarray, qd: np.ndarray, tau: np.ndarray
) -> None:
    arm = two_link()
    je = arm.jacobian(q)
    if np.linalg.cond(je) > 1e3:
        return
    force = np.linalg.solve(je.T, tau)  # non-redundant: eq. 6 inverts
    xdd = je @ arm.forward_dynamics(q, qd, tau) + arm.jacobian_dot_qd(q, qd)
    reconstructed = arm.cartesian_inertia(q) @ xdd + arm.cartesian_bias(q, qd)
    np.testing.assert_allclose(reconstructed, force, rtol=1e-6, atol=1e-6)


@SETTINGS
@given(q=angles(4), qd=rates(4))
def test_cartesian_inertia_and_bias_match_eq7_and_eq8(q: np.ndarray, qd: np.ndarray) -> None:
    arm = varied_arm(4)
    je, h_inv = arm.jacobian(q), np.linalg.inv(arm.mass_matrix(q))
    if np.linalg.cond(je) > 1e4:
        return
    hx = np.linalg.inv(je @ h_inv @ je.T)
    vx = hx @ je @ h_inv @ arm.bias(q, qd) - hx @ arm.jacobian_dot_qd(q, qd)
    np.testing.assert_allclose(arm.cartesian_inertia(q), hx, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(arm.cartesian_bias(q, qd), vx, rtol=1e-8, atol=1e-6)


# --------------------------------------------------------------------- link vertices
@SETTINGS
@given(q=angles(4))
def test_segment_vertices_are_the_joint_positions(q: np.ndarray) -> None:
    arm = unit_arm(4)
    assert arm.vertices_per_link == 2
    joints = arm.joint_positions(q)
    for i, vertices in enumerate(arm.link_vertices(q)):
        np.testing.assert_allclose(vertices, joints[i : i + 2], atol=1e-12)


@SETTINGS
@given(q=angles(4))
def test_rectangle_vertices_are_half_width_off_axis_convex_counter_clockwise(
    q: np.ndarray,
) -> None:
    width = 0.1
    arm = unit_arm(4, link_width=width)
    assert arm.vertices_per_link == 4
    joints = arm.joint_positions(q)
    for i, v in enumerate(arm.link_vertices(q)):
        assert v.shape == (4, 2)
        axis = (joints[i + 1] - joints[i]) / np.linalg.norm(joints[i + 1] - joints[i])
        offsets = v - joints[i]
        distance = np.abs(axis[0] * offsets[:, 1] - axis[1] * offsets[:, 0])
        np.testing.assert_allclose(distance, width / 2, atol=1e-12)
        # Projections on the axis: proximal, distal, distal, proximal.
        np.testing.assert_allclose(offsets @ axis, [0, 1, 1, 0], atol=1e-12)
        edges = np.roll(v, -1, axis=0) - v
        following = np.roll(edges, -1, axis=0)
        turns = edges[:, 0] * following[:, 1] - edges[:, 1] * following[:, 0]
        assert (turns > 0).all()  # every turn left: convex and counter-clockwise


# --------------------------------------------------------------------- shared with spatial arms
@SETTINGS
@given(q=angles(3), link=st.integers(0, 2),
       x=arrays(np.float64, 2, elements=st.floats(-3.0, 3.0)))
def test_the_point_jacobian_helper_is_link_point_jacobian(q: np.ndarray, link: int,
                                                         x: np.ndarray) -> None:
    arm = varied_arm(3)
    joints = arm.joint_positions(q).T
    axes = arm.joint_axes(q).T
    assert axes.shape == (1, 3) and (axes == 1).all()  # every axis is e_z
    np.testing.assert_allclose(np.array(point_jacobian(joints, axes, link, x)),
                               arm.link_point_jacobian(q, link, x), atol=1e-12)


@SETTINGS
@given(q=angles(3))
def test_the_tip_frame_turns_with_the_last_link(q: np.ndarray) -> None:
    arm = varied_arm(3)
    angle = q.sum()
    np.testing.assert_allclose(arm.end_effector_rotation(q),
                               [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]],
                               atol=1e-12)
    # the tip's angular rate is qd_1 + ... + qd_n: Jw is ones, and its rate is zero
    np.testing.assert_array_equal(arm.angular_jacobian(q), np.ones((1, 3)))
    assert float(arm.functions.angular_jacobian_dot_qd(q, np.ones(3))) == 0.0


def test_the_planar_arms_bodies_pairs_and_limits() -> None:
    arm = varied_arm(4)
    assert arm.dim == 2 and arm.bodies == ("link0", "link1", "link2", "link3")
    assert arm.body_joints == (0, 1, 2, 3)
    assert arm.self_collision_pairs == ((0, 2), (0, 3), (1, 3))
    assert np.isinf(arm.limits.lower).all() and (arm.limits.lower < 0).all()
    assert np.isinf(arm.limits.upper).all() and np.isinf(arm.limits.effort).all()


# --------------------------------------------------------------------- fast evaluation
def test_model_buffer_matches_model_function() -> None:
    arm = unit_arm(4, link_width=0.1)
    buffer = arm.model_buffer()
    rng = np.random.default_rng(5)
    for _ in range(3):
        q, qd = rng.normal(size=4), rng.normal(size=4)
        assert buffer(q, qd) is buffer
        points, je, vertices, mass, bias = (m.full() for m in arm.functions.model(q, qd))
        np.testing.assert_array_equal(buffer.joint_positions, points.T)
        np.testing.assert_array_equal(buffer.jacobian, je)
        np.testing.assert_array_equal(buffer.link_vertices, vertices.T.reshape(4, 4, 2))
        np.testing.assert_array_equal(buffer.link_vertices, np.array(arm.link_vertices(q)))
        np.testing.assert_array_equal(buffer.mass_matrix, mass)
        np.testing.assert_array_equal(buffer.bias, bias.ravel())
    buffer.q[:] = 0.0
    buffer.qd[:] = 0.0
    buffer.evaluate()
    with pytest.raises(AttributeError):
        buffer.q = np.ones(4)  # rebinding would detach the array from the buffer
    np.testing.assert_allclose(buffer.joint_positions[-1], [4.0, 0.0], atol=1e-12)


def test_parameters_are_read_only_and_summarised() -> None:
    arm = varied_arm(3)
    assert arm.n == 3
    assert arm.reach == pytest.approx(arm.lengths.sum())
    assert arm.gravity == G and arm.link_width == 0.0
    for array in (arm.lengths, arm.masses, arm.inertias, arm.com):
        with pytest.raises(ValueError):
            array[0] = 1.0
    default = PlanarArm([2.0], [3.0])
    assert default.inertias[0] == pytest.approx(3.0 * 4.0 / 12)
    assert default.com[0] == 1.0
    assert default.gravity == 0.0
    np.testing.assert_allclose(default.gravity_torque([0.3]), [0.0])


# --------------------------------------------------------------------- bad input
def _arm_call(method: str, *args: object) -> Callable[[], object]:
    return lambda: getattr(unit_arm(2), method)(*args)


GOOD_Q = [0.1, 0.2]
BAD_INPUTS: list[tuple[str, Callable[[], object]]] = [
    ("lengths", lambda: PlanarArm([], [])),
    ("lengths", lambda: PlanarArm([1.0, -1.0], [1.0, 1.0])),
    ("lengths", lambda: PlanarArm([1.0, 0.0], [1.0, 1.0])),
    ("lengths", lambda: PlanarArm([1.0, np.nan], [1.0, 1.0])),
    ("lengths", lambda: PlanarArm([np.inf], [1.0])),
    ("lengths", lambda: PlanarArm([[1.0]], [1.0])),
    ("lengths", lambda: PlanarArm("abc", [1.0])),
    ("masses", lambda: PlanarArm([1.0, 1.0], [1.0])),
    ("states", lambda: two_link().least_joint_inertia(0)),
    ("states", lambda: two_link().least_joint_inertia(2.5)),
    ("masses", lambda: PlanarArm([1.0], [0.0])),
    ("masses", lambda: PlanarArm([1.0], [np.nan])),
    ("inertias", lambda: PlanarArm([1.0], [1.0], inertias=[-0.1])),
    ("inertias", lambda: PlanarArm([1.0], [1.0], inertias=[0.1, 0.1])),
    ("inertias", lambda: PlanarArm([1.0], [1.0], inertias=[0.0], com=[0.0])),
    ("com", lambda: PlanarArm([1.0], [1.0], com=[1.5])),
    ("com", lambda: PlanarArm([1.0], [1.0], com=[-0.1])),
    ("com", lambda: PlanarArm([1.0, 1.0], [1.0, 1.0], com=[0.5])),
    ("gravity", lambda: PlanarArm([1.0], [1.0], gravity=-9.81)),
    ("gravity", lambda: PlanarArm([1.0], [1.0], gravity=np.nan)),
    ("link_width", lambda: PlanarArm([1.0], [1.0], link_width=-0.1)),
    ("rk4_substeps", lambda: PlanarArm([1.0], [1.0], rk4_substeps=0)),
    ("rk4_substeps", lambda: PlanarArm([1.0], [1.0], rk4_substeps=1.5)),
    ("q", _arm_call("jacobian", [0.1, np.nan])),
    ("q", _arm_call("jacobian", [0.1, 0.2, 0.3])),
    ("q", _arm_call("mass_matrix", 0.1)),
    ("q", _arm_call("end_effector", [[0.1, 0.2]])),
    ("qd", _arm_call("coriolis", GOOD_Q, [np.inf, 0.0])),
    ("qd", _arm_call("energy", GOOD_Q, [0.0])),
    ("tau", _arm_call("forward_dynamics", GOOD_Q, GOOD_Q, [np.nan, 0.0])),
    ("link", _arm_call("point_jacobian", GOOD_Q, 2, 0.5)),
    ("link", _arm_call("point_jacobian", GOOD_Q, -1, 0.5)),
    ("link", _arm_call("point_jacobian", GOOD_Q, 0.5, 0.5)),
    ("alpha", _arm_call("point_jacobian", GOOD_Q, 0, np.nan)),
    ("x", _arm_call("link_point_jacobian", GOOD_Q, 0, [0.1])),
    ("dt", _arm_call("step", GOOD_Q, GOOD_Q, GOOD_Q, 0.0)),
    ("q", lambda: unit_arm(2).model_buffer()([0.1], GOOD_Q)),
    ("qd", lambda: unit_arm(2).model_buffer()(GOOD_Q, [np.nan, 0.0])),
]


@pytest.mark.parametrize(("name", "call"), BAD_INPUTS)
def test_bad_input_raises_input_error_naming_the_argument(
    name: str, call: Callable[[], object]
) -> None:
    with pytest.raises(InputError) as error:
        call()
    assert str(error.value).startswith(f"{name}: ")
