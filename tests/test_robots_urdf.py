"""Tests of planner.robots.urdf (SpatialArm) and planner.robots.catalog (named robots).

The model is written by planner (its own URDF reader and CasADi RNEA/CRBA); it is checked
against numeric Pinocchio loaded from the same URDF with the same fingers fixed
(``pin.buildReducedModel``), a model that shares no code with it, at random states inside the
joint limits, to 1e-8. What Pinocchio cannot check is checked by finite differences (dJe/dt qd,
Jc of points on every body) and by energy conservation (the RK4 plant). The collision sets are
checked to contain the URDF's collision meshes as Pinocchio places them, and as read from the
STL files by a reader of this file's own. Each arm is built once per module.
"""

from __future__ import annotations

import struct
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

pin = pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')
pytest.importorskip("coal")

from scipy.spatial import ConvexHull  # noqa: E402

from planner.errors import InputError  # noqa: E402
from planner.robots import (  # noqa: E402
    ROBOTS,
    SpatialArm,
    named_arm,
    orientation_error,
    point_jacobian,
)
from planner.robots.catalog import example_robot_data  # noqa: E402
from planner.robots.description import read_srdf  # noqa: E402

TOL = 1e-8
FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


@cache
def robots_dir() -> Path:
    return example_robot_data() / "example-robot-data" / "robots"


@cache
def panda() -> SpatialArm:
    return named_arm("panda")


@cache
def pinocchio_model(name: str) -> tuple[object, object, object]:
    """(model, collision model, data) of the named robot, as Pinocchio builds them, its fixed
    joints locked at the catalog's values, gravity 9.81 m/s^2 along -z."""
    robot = ROBOTS[name]
    urdf = str(robots_dir() / robot.urdf)
    full = pin.buildModelFromUrdf(urdf)
    geometry = (pin.buildGeomFromUrdf(full, urdf, pin.COLLISION,
                                      package_dirs=[str(example_robot_data())])
                if name == "panda" else pin.GeometryModel())  # meshes: only the Panda's
    if robot.fixed_joints:
        q_ref = pin.neutral(full)
        for joint, value in robot.fixed_joints.items():
            q_ref[full.joints[full.getJointId(joint)].idx_q] = value
        lock = [full.getJointId(j) for j in robot.fixed_joints]
        model, geometry = pin.buildReducedModel(full, geometry, lock, q_ref)
    else:
        model = full
    model.gravity.linear[:] = [0.0, 0.0, -9.81]
    return model, geometry, model.createData()


def pinocchio_q(model, q: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration of joint angles q: a continuous joint is (cos, sin)."""
    out = []
    for joint in list(model.joints)[1:]:
        angle = q[joint.idx_v]
        out += [np.cos(angle), np.sin(angle)] if joint.nq == 2 else [angle]
    return np.array(out)


def random_states(arm: SpatialArm, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """States inside the joint limits (continuous joints over one turn), rates ~ N(0, 1)."""
    rng = np.random.default_rng(seed)
    lower = np.where(np.isfinite(arm.limits.lower), arm.limits.lower, -np.pi)
    upper = np.where(np.isfinite(arm.limits.upper), arm.limits.upper, np.pi)
    return [(rng.uniform(lower, upper), rng.normal(size=arm.n)) for _ in range(count)]


def agree(name: str, arm: SpatialArm, states) -> None:
    model, _, data = pinocchio_model(name)
    frame = model.getFrameId(arm.tip)
    assert [model.names[i] for i in range(1, model.njoints)] == list(arm.joint_names)
    for q, qd in states:
        qp = pinocchio_q(model, q)
        pin.forwardKinematics(model, data, qp, qd)
        pin.updateFramePlacements(model, data)
        joints = np.array([data.oMi[i].translation for i in range(1, model.njoints)])
        np.testing.assert_allclose(arm.joint_positions(q)[:-1], joints, atol=TOL, rtol=0)
        np.testing.assert_allclose(arm.joint_positions(q)[-1], data.oMf[frame].translation,
                                   atol=TOL, rtol=0)
        np.testing.assert_allclose(arm.end_effector(q), data.oMf[frame].translation, atol=TOL,
                                   rtol=0)
        np.testing.assert_allclose(arm.end_effector_rotation(q), data.oMf[frame].rotation,
                                   atol=TOL, rtol=0)
        pin.computeJointJacobians(model, data, qp)
        axes = np.array([  # each joint's motion subspace (angular part) in the world
            pin.getJointJacobian(model, data, i, pin.LOCAL_WORLD_ALIGNED)[3:, i - 1]
            for i in range(1, model.njoints)])
        np.testing.assert_allclose(arm.joint_axes(q), axes, atol=TOL, rtol=0)
        jac = pin.computeFrameJacobian(model, data, qp, frame, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(arm.jacobian(q), jac[:3], atol=TOL, rtol=0)
        np.testing.assert_allclose(arm.angular_jacobian(q), jac[3:], atol=TOL, rtol=0)
        mass = pin.crba(model, data, qp)
        mass = np.triu(mass) + np.triu(mass, 1).T  # crba fills the upper triangle
        np.testing.assert_allclose(arm.mass_matrix(q), mass, atol=TOL, rtol=0)
        np.testing.assert_allclose(arm.bias(q, qd), pin.nonLinearEffects(model, data, qp, qd),
                                   atol=TOL, rtol=0)
        gravity = pin.computeGeneralizedGravity(model, data, qp)
        np.testing.assert_allclose(arm.gravity_torque(q), gravity, atol=TOL, rtol=0)
        np.testing.assert_allclose(arm.coriolis(q, qd),
                                   pin.nonLinearEffects(model, data, qp, qd) - gravity,
                                   atol=TOL, rtol=0)
        kinetic, potential = arm.energy(q, qd)
        assert kinetic == pytest.approx(pin.computeKineticEnergy(model, data, qp, qd),
                                        abs=TOL)
        assert potential == pytest.approx(pin.computePotentialEnergy(model, data, qp),
                                          abs=TOL)


# ------------------------------------------------------------------ against Pinocchio
def test_panda_kinematics_and_dynamics_match_pinocchio():
    agree("panda", panda(), random_states(panda(), 15, seed=1))


def test_panda_forward_dynamics_match_pinocchio_aba():
    arm = panda()
    model, _, data = pinocchio_model("panda")
    rng = np.random.default_rng(2)
    for q, qd in random_states(arm, 10, seed=3):
        tau = rng.normal(scale=5.0, size=arm.n)
        np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau),
                                   pin.aba(model, data, q, qd, tau), atol=1e-7, rtol=1e-9)


def test_the_rk4_step_is_rk4_of_pinocchios_forward_dynamics():
    arm = named_arm("panda", rk4_substeps=2)
    model, _, data = pinocchio_model("panda")
    q, qd = random_states(arm, 1, seed=17)[0]
    tau = np.random.default_rng(18).normal(scale=3.0, size=arm.n)
    dt, n = 2e-3, arm.n

    def rate(x):
        return np.concatenate([x[n:], pin.aba(model, data, x[:n], x[n:], tau)])

    x = np.concatenate([q, qd])
    for _ in range(2):
        h = dt / 2
        k1 = rate(x)
        k2 = rate(x + h / 2 * k1)
        k3 = rate(x + h / 2 * k2)
        k4 = rate(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    q_next, qd_next = arm.step(q, qd, tau, dt)
    np.testing.assert_allclose(np.concatenate([q_next, qd_next]), x, atol=1e-10)


def test_the_cartesian_model_is_eq7_and_eq8():
    arm = panda()
    for q, qd in random_states(arm, 3, seed=19):
        je, mass = arm.jacobian(q), arm.mass_matrix(q)
        hx = np.linalg.inv(je @ np.linalg.solve(mass, je.T))
        np.testing.assert_allclose(arm.cartesian_inertia(q), hx, rtol=1e-8, atol=1e-10)
        vx = hx @ (je @ np.linalg.solve(mass, arm.bias(q, qd)) - arm.jacobian_dot_qd(q, qd))
        np.testing.assert_allclose(arm.cartesian_bias(q, qd), vx, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("name", ["ur5", "xarm7", "kinova"])
def test_other_example_robot_data_arms_match_pinocchio(name):
    """Arms the code was not written for: a UR5 (6 revolute), an xArm7 (a world link and a
    ros2_control block in its URDF), a Kinova Jaco (continuous joints, DAE meshes)."""
    arm = named_arm(name)
    agree(name, arm, random_states(arm, 4, seed=4))


def test_the_panda_has_seven_joints_eleven_bodies_and_twenty_self_collision_pairs():
    arm = panda()
    assert arm.n == 7 and arm.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert arm.bodies == (*(f"panda_link{i}" for i in range(8)), "panda_hand",
                          "panda_leftfinger", "panda_rightfinger")
    assert arm.body_joints == (-1, 0, 1, 2, 3, 4, 5, 6, 6, 6, 6)
    assert arm.tip == "panda_hand" and arm.dim == 3
    assert len(arm.self_collision_pairs) == 20


def test_joint_limits_are_the_urdfs():
    arm = panda()
    model, _, _ = pinocchio_model("panda")
    np.testing.assert_array_equal(arm.limits.lower, model.lowerPositionLimit)
    np.testing.assert_array_equal(arm.limits.upper, model.upperPositionLimit)
    np.testing.assert_array_equal(arm.limits.velocity, model.velocityLimit)
    np.testing.assert_array_equal(arm.limits.effort, model.effortLimit)
    assert not arm.limits.lower.flags.writeable


def test_continuous_joints_have_no_position_limits():
    arm = named_arm("kinova")
    continuous = [0, 3, 5]  # j2s6s200_joint_1, _4, _6
    assert np.isinf(arm.limits.lower[continuous]).all()
    assert np.isinf(arm.limits.upper[continuous]).all()
    assert np.isfinite(arm.limits.lower[[1, 2, 4]]).all()


# ------------------------------------------------------------------ finite differences
def test_jacobian_dot_qd_is_the_rate_of_je_qd():
    arm = panda()
    h = 1e-6
    for q, qd in random_states(arm, 5, seed=5):
        rate = (arm.jacobian(q + h * qd) - arm.jacobian(q - h * qd)) @ qd / (2 * h)
        np.testing.assert_allclose(arm.jacobian_dot_qd(q, qd), rate, atol=1e-6)
        rate = (arm.angular_jacobian(q + h * qd) - arm.angular_jacobian(q - h * qd)) @ qd / (2 * h)
        np.testing.assert_allclose(arm.angular_jacobian_dot_qd(q, qd), rate, atol=1e-6)


def test_je_and_jw_are_the_derivatives_of_the_tip_pose():
    arm = panda()
    h = 1e-6
    q, _ = random_states(arm, 1, seed=6)[0]
    rotation = arm.end_effector_rotation(q)
    for j in range(arm.n):
        dq = np.zeros(arm.n)
        dq[j] = h
        dx = (arm.end_effector(q + dq) - arm.end_effector(q - dq)) / (2 * h)
        np.testing.assert_allclose(arm.jacobian(q)[:, j], dx, atol=1e-7)
        # dR/dq_j R^T = [w]x with w the column of Jw
        spin = (arm.end_effector_rotation(q + dq) - arm.end_effector_rotation(q - dq)) / (2 * h)
        spin = spin @ rotation.T
        np.testing.assert_allclose(arm.angular_jacobian(q)[:, j],
                                   [spin[2, 1], spin[0, 2], spin[1, 0]], atol=1e-7)


def test_jc_of_points_on_every_body_matches_finite_differences():
    """The rows the avoidance channels use: Jc of each body's hull vertices (world points
    attached to the body) against finite differences of the same vertices."""
    arm = panda()
    h = 1e-6
    v = arm.vertices_per_link
    for q, _ in random_states(arm, 3, seed=7):
        vertices = arm.link_vertices(q)
        numeric = np.zeros((len(arm.bodies), v, 3, arm.n))
        for j in range(arm.n):
            dq = np.zeros(arm.n)
            dq[j] = h
            plus, minus = arm.link_vertices(q + dq), arm.link_vertices(q - dq)
            for b in range(len(arm.bodies)):
                numeric[b, :, :, j] = (plus[b] - minus[b]) / (2 * h)
        for b in range(len(arm.bodies)):
            for k in (0, v // 2, v - 1):
                jc = arm.link_point_jacobian(q, b, vertices[b][k])
                np.testing.assert_allclose(jc, numeric[b, k], atol=1e-7)
                assert not jc[:, arm.body_joints[b] + 1:].any()  # later joints do not move it


def test_point_jacobians_take_body_coordinates():
    arm = panda()
    q, _ = random_states(arm, 1, seed=8)[0]
    r = np.array([0.01, -0.02, 0.05])
    for b, name in enumerate(arm.bodies):
        rotation, origin = arm.frame_pose(q, name)
        np.testing.assert_allclose(arm.point_jacobian(q, name, r),
                                   arm.link_point_jacobian(q, b, rotation @ r + origin),
                                   atol=1e-12)


def test_the_point_jacobian_helper_is_the_arms():
    arm = panda()
    q, _ = random_states(arm, 1, seed=9)[0]
    joints, axes = arm.joint_positions(q).T, arm.joint_axes(q).T
    x = np.array([0.3, -0.1, 0.5])
    for b, joint in enumerate(arm.body_joints):
        np.testing.assert_allclose(np.array(point_jacobian(joints, axes, joint, x)),
                                   arm.link_point_jacobian(q, b, x), atol=1e-12)


# ------------------------------------------------------------------ dynamics
def test_rk4_plant_conserves_energy_without_torque():
    arm = panda()
    q, qd = random_states(arm, 1, seed=10)[0]
    start = sum(arm.energy(q, qd))
    for _ in range(300):  # 0.3 s at 1 kHz, gravity on, no damping, no torque
        q, qd = arm.step(q, qd, np.zeros(arm.n), 1e-3)
    kinetic, potential = arm.energy(q, qd)
    assert kinetic > 0.1  # it moved
    assert abs(kinetic + potential - start) < 1e-8 * max(1.0, abs(start))  # measured 1e-12


def test_energy_is_half_qd_h_qd_plus_m_g_z():
    arm = panda()
    for q, qd in random_states(arm, 3, seed=11):
        kinetic, _ = arm.energy(q, qd)
        assert kinetic == pytest.approx(0.5 * qd @ arm.mass_matrix(q) @ qd, rel=1e-12)
        # dV/dq is the gravity torque
        h = 1e-6
        grad = [(arm.energy(q + h * e, qd)[1] - arm.energy(q - h * e, qd)[1]) / (2 * h)
                for e in np.eye(arm.n)]
        np.testing.assert_allclose(grad, arm.gravity_torque(q), atol=1e-6)


def test_gravity_is_settable_and_zero_switches_it_off():
    light = named_arm("panda", gravity=0.0)
    heavy = named_arm("panda", gravity=2 * 9.81)
    for q, qd in random_states(light, 3, seed=12):
        assert not light.gravity_torque(q).any()
        np.testing.assert_allclose(light.bias(q, qd), panda().coriolis(q, qd), atol=1e-10)
        np.testing.assert_allclose(heavy.gravity_torque(q), 2 * panda().gravity_torque(q),
                                   atol=1e-10)


def test_model_buffer_gives_the_numpy_methods_values():
    arm = panda()
    buffer = arm.model_buffer()
    q, qd = random_states(arm, 1, seed=13)[0]
    buffer(q, qd)
    np.testing.assert_allclose(buffer.joint_positions, arm.joint_positions(q), atol=1e-14)
    np.testing.assert_allclose(buffer.jacobian, arm.jacobian(q), atol=1e-14)
    assert buffer.link_vertices.shape == (len(arm.bodies), arm.vertices_per_link, 3)
    np.testing.assert_allclose(buffer.link_vertices, np.array(arm.link_vertices(q)),
                               atol=1e-14)
    np.testing.assert_allclose(buffer.mass_matrix, arm.mass_matrix(q), atol=1e-14)
    np.testing.assert_allclose(buffer.bias, arm.bias(q, qd), atol=1e-12)


def test_functions_have_the_documented_shapes():
    arm = panda()
    f = arm.functions
    n, b, v = arm.n, len(arm.bodies), arm.vertices_per_link
    assert f.joint_positions.size_out(0) == (3, n + 1)
    assert f.joint_axes.size_out(0) == (3, n)
    assert f.end_effector.size_out(0) == (3, 1)
    assert f.end_effector_rotation.size_out(0) == (3, 3)
    assert f.jacobian.size_out(0) == (3, n) and f.angular_jacobian.size_out(0) == (3, n)
    assert f.link_vertices.size_out(0) == (3, b * v)
    assert len(f.link_point_jacobians) == b and len(f.point_jacobians) == b
    assert f.link_point_jacobians[0].size_in(1) == (3, 1)
    assert f.mass_matrix.size_out(0) == (n, n) and f.bias.size_out(0) == (n, 1)
    assert f.step.size_in(0) == (2 * n, 1)
    # SX all the way: the Functions inline when composed into the control law
    q = ca.SX.sym("q", n)
    assert isinstance(f.jacobian(q), ca.SX)


# ------------------------------------------------------------------ collision geometry
def stl_vertices(path: str) -> np.ndarray:
    """The vertices of an STL file (binary or ASCII), read here without any library."""
    data = Path(path).read_bytes()
    count = struct.unpack("<I", data[80:84])[0]
    if len(data) == 84 + 50 * count:  # binary
        rows = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                                    ("a", "<u2")]), count=count, offset=84)
        return rows["v"].reshape(-1, 3).astype(float)
    words = data.decode().split()
    return np.array([[float(w) for w in words[i + 1:i + 4]]
                     for i, w in enumerate(words) if w == "vertex"])


def inside(points: np.ndarray, hull_vertices: np.ndarray, tol: float) -> float:
    """The largest distance (m) of ``points`` beyond a facet of ``hull_vertices``' hull."""
    equations = ConvexHull(hull_vertices).equations
    return float((points @ equations[:, :3].T + equations[:, 3]).max())


def test_body_sets_contain_the_collision_meshes_as_pinocchio_places_them():
    arm = panda()
    model, geometry, data = pinocchio_model("panda")
    gdata = geometry.createData()
    for q, _ in random_states(arm, 3, seed=14):
        pin.updateGeometryPlacements(model, data, geometry, gdata, q)
        sets = dict(zip(arm.bodies, arm.link_vertices(q), strict=True))
        seen = set()
        for k, obj in enumerate(geometry.geometryObjects):
            body = model.frames[obj.parentFrame].name
            shape = obj.geometry
            if isinstance(shape, pin.coal.Box):
                half = np.asarray(shape.halfSide)
                local = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1)
                                  for z in (-1, 1)]) * half
            else:
                local = np.asarray(shape.vertices())
            placement = gdata.oMg[k]
            world = local @ placement.rotation.T + placement.translation
            assert inside(world, sets[body], 0) <= 1e-9, body
            seen.add(body)
        assert seen == set(arm.bodies)


def test_body_sets_contain_the_stl_files_read_independently():
    arm = panda()
    q, _ = random_states(arm, 1, seed=15)[0]
    meshes = robots_dir() / "panda_description" / "meshes" / "collision"
    for body, vertices in zip(arm.bodies, arm.link_vertices(q), strict=True):
        if "finger" in body:
            continue  # boxes, checked above
        rotation, origin = arm.frame_pose(q, body)  # the URDF gives these meshes no origin
        stl = stl_vertices(str(meshes / f"{body.removeprefix('panda_')}.stl"))
        assert inside(stl @ rotation.T + origin, vertices, 0) <= 1e-9, body


def test_body_sets_are_small_and_tight():
    """At most hull_vertices vertices; the volume excess over the mesh's own hull and the
    protrusion beyond it are what the README reports."""
    arm = panda()
    for body in arm.collision_bodies:
        assert len(body.hull.vertices) <= 24
        assert 0 <= body.hull.volume_excess < 0.2, body
        assert body.hull.protrusion < 0.03, body


def test_self_collision_pairs_leave_out_the_srdfs_and_neighbours():
    arm = panda()
    disabled = read_srdf(robots_dir() / ROBOTS["panda"].srdf)
    names, joints = arm.bodies, arm.body_joints
    pairs = set(arm.self_collision_pairs)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            expected = (frozenset((names[i], names[j])) not in disabled
                        and abs(joints[i] - joints[j]) > 1)
            assert ((i, j) in pairs) == expected, (names[i], names[j])
    # every pair the SRDF calls adjacent, the neighbour rule leaves out as well
    srdf_text = (robots_dir() / ROBOTS["panda"].srdf).read_text()
    for line in srdf_text.splitlines():
        if 'reason="Adjacent"' in line:
            a, b = line.split('link1="')[1].split('"')[0], line.split('link2="')[1].split('"')[0]
            assert abs(joints[names.index(a)] - joints[names.index(b)]) <= 1


# ------------------------------------------------------------------ the catalog and errors
def test_named_arms_are_built_once():
    assert named_arm("panda") is named_arm("panda")
    assert named_arm("panda", tip="panda_link8").tip == "panda_link8"


def test_an_unknown_named_robot_lists_the_known_ones():
    with pytest.raises(InputError, match=r"model: unknown robot 'iiwa'.*panda"):
        named_arm("iiwa")


def test_the_panda_with_free_fingers_is_refused_naming_the_joint():
    urdf = robots_dir() / ROBOTS["panda"].urdf
    with pytest.raises(InputError, match="joint 'panda_finger_joint1' is prismatic"):
        SpatialArm(urdf, package_dirs=[example_robot_data()])


def test_an_unknown_tip_is_refused():
    robot = ROBOTS["panda"]
    with pytest.raises(InputError, match=r"tip: .*no link 'hand'"):
        SpatialArm(robots_dir() / robot.urdf, tip="hand", fixed_joints=robot.fixed_joints,
                   package_dirs=[example_robot_data()])


def test_bad_arguments_are_refused_before_any_work():
    urdf = robots_dir() / ROBOTS["panda"].urdf
    for kwargs, match in [({"gravity": -1.0}, "gravity"), ({"hull_vertices": 6}, "hull_vertices"),
                          ({"rk4_substeps": 0}, "rk4_substeps"),
                          ({"fixed_joints": {"nope": 0.0}}, "fixed_joints: .*no joint 'nope'"),
                          ({"fixed_joints": {"panda_finger_joint1": 0.5}}, "within the joint")]:
        with pytest.raises(InputError, match=match):
            SpatialArm(urdf, **kwargs)
    with pytest.raises(InputError, match="urdf: no such file"):
        SpatialArm("missing.urdf")
    arm = panda()
    with pytest.raises(InputError, match="q: must have shape"):
        arm.jacobian(np.zeros(6))
    with pytest.raises(InputError, match="body: no collision body"):
        arm.point_jacobian(np.zeros(7), "panda_link8", np.zeros(3))


def test_holding_the_hands_orientation_has_rate_minus_l_jw_qd():
    """The model half of orientation = "hold": the error to a fixed hand orientation changes
    at -L Jw qd along the arm's motion."""
    arm = panda()
    h = 1e-6
    for q, qd in random_states(arm, 3, seed=16):
        desired = arm.end_effector_rotation(q + 0.1)
        e_plus = np.array(orientation_error(arm.end_effector_rotation(q + h * qd), desired)[0])
        e_minus = np.array(orientation_error(arm.end_effector_rotation(q - h * qd), desired)[0])
        lmat = np.array(orientation_error(arm.end_effector_rotation(q), desired)[1])
        np.testing.assert_allclose((e_plus - e_minus).ravel() / (2 * h),
                                   -lmat @ arm.angular_jacobian(q) @ qd, atol=1e-7)
