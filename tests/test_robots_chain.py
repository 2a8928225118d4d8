"""Tests of planner.robots.description (the URDF/SRDF reader) and planner.robots.chain (the
reduction to a serial chain), on URDFs written here.

The paper's planar arm written as a URDF is the independent check: moving in the world's x-z
plane (axes along -y, so that positive angles turn x towards z), with gravity along -z, it must
give PlanarArm's kinematics and dynamics (eq. 4, 31) with (x, y) read as (x, z).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("coal", reason='the 3D stack: pip install "planner[spatial]"')

from planner.errors import InputError
from planner.robots import PlanarArm, SpatialArm
from planner.robots.description import read_srdf, read_urdf, rpy_matrix

LENGTHS, MASSES = [1.0, 0.8, 0.6], [2.0, 1.5, 1.0]


def rod(name: str, length: float, mass: float, extra: str = "") -> str:
    inertia = mass * length**2 / 12
    return f"""
  <link name="{name}">
    <inertial><origin xyz="{length / 2} 0 0"/><mass value="{mass}"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="{inertia}" iyz="0" izz="{inertia}"/></inertial>
    <collision><origin xyz="{length / 2} 0 0"/><geometry><box size="{length} 0.05 0.05"/>
    </geometry></collision>{extra}
  </link>"""


def joint(name: str, parent: str, child: str, x: float, kind: str = "revolute",
          axis: str = "0 -1 0", extra: str = "") -> str:
    limit = '<limit lower="-3" upper="3" velocity="2" effort="50"/>' if kind != "fixed" else ""
    return f"""
  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
    <origin xyz="{x} 0 0"/><axis xyz="{axis}"/>{limit}{extra}</joint>"""


def planar_urdf() -> str:
    body = '<link name="base"/>'
    parent, x = "base", 0.0
    for i, (length, mass) in enumerate(zip(LENGTHS, MASSES, strict=True)):
        body += rod(f"link{i}", length, mass)
        body += joint(f"j{i}", parent, f"link{i}", x)
        parent, x = f"link{i}", length
    body += '<link name="tip"/>' + joint("tip_joint", parent, "tip", x, kind="fixed")
    return f'<robot name="planar3">{body}</robot>'


def write(tmp_path: Path, text: str, name: str = "arm.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def planar_pair(tmp_path_factory) -> tuple[SpatialArm, PlanarArm]:
    path = write(tmp_path_factory.mktemp("urdf"), planar_urdf())
    spatial = SpatialArm(path, tip="tip", gravity=9.81, hull_vertices=8)
    planar = PlanarArm(LENGTHS, MASSES, gravity=9.81)
    return spatial, planar


def test_the_papers_arm_as_a_urdf_is_the_planar_arm(planar_pair):
    spatial, planar = planar_pair
    rng = np.random.default_rng(0)
    xz = [0, 2]
    for _ in range(10):
        q, qd = rng.uniform(-3, 3, 3), rng.normal(size=3)
        np.testing.assert_allclose(spatial.end_effector(q)[xz], planar.end_effector(q),
                                   atol=1e-12)
        assert abs(spatial.end_effector(q)[1]) < 1e-12
        np.testing.assert_allclose(spatial.joint_positions(q)[:, xz], planar.joint_positions(q),
                                   atol=1e-12)
        np.testing.assert_allclose(spatial.jacobian(q)[xz], planar.jacobian(q), atol=1e-12)
        np.testing.assert_allclose(spatial.angular_jacobian(q),
                                   np.outer([0, -1, 0], np.ones(3)), atol=1e-12)
        np.testing.assert_allclose(spatial.mass_matrix(q), planar.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(spatial.bias(q, qd), planar.bias(q, qd), atol=1e-12)
        np.testing.assert_allclose(spatial.gravity_torque(q), planar.gravity_torque(q),
                                   atol=1e-12)
        np.testing.assert_allclose(spatial.jacobian_dot_qd(q, qd)[xz],
                                   planar.jacobian_dot_qd(q, qd), atol=1e-12)
        assert spatial.energy(q, qd) == pytest.approx(planar.energy(q, qd), abs=1e-12)


def test_the_urdf_arm_has_the_urdfs_limits_and_one_body_per_collision_link(planar_pair):
    spatial, _ = planar_pair
    np.testing.assert_array_equal(spatial.limits.lower, [-3, -3, -3])
    np.testing.assert_array_equal(spatial.limits.effort, [50, 50, 50])
    assert spatial.bodies == ("link0", "link1", "link2")
    assert spatial.body_joints == (0, 1, 2)
    assert spatial.self_collision_pairs == ((0, 2),)  # neighbours touch at their joint
    assert spatial.vertices_per_link == 8  # boxes: their 8 corners
    assert spatial.reach == pytest.approx(sum(LENGTHS))


def test_rpy_is_yaw_pitch_roll_about_fixed_axes():
    r, p, y = 0.3, -0.7, 1.1

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    np.testing.assert_allclose(rpy_matrix([r, p, y]), rz(y) @ ry(p) @ rx(r), atol=1e-15)


def test_a_free_prismatic_joint_is_refused_naming_it(tmp_path):
    text = planar_urdf().replace('name="j1" type="revolute"', 'name="j1" type="prismatic"')
    with pytest.raises(InputError, match=r"joint 'j1' is prismatic.*fixed_joints"):
        SpatialArm(write(tmp_path, text), tip="tip")
    # fixed at a value, it is a rigid offset along its axis
    arm = SpatialArm(write(tmp_path, text), tip="tip", fixed_joints={"j1": 0.2},
                     hull_vertices=8)
    assert arm.n == 2
    # j1's axis is -y: the offset moves the distal links 0.2 m along -y
    np.testing.assert_allclose(arm.end_effector([0.0, 0.0]), [sum(LENGTHS), -0.2, 0.0],
                               atol=1e-12)


def test_a_branching_chain_is_refused_naming_both_joints(tmp_path):
    text = planar_urdf().replace(
        "</robot>", rod("side", 0.5, 1.0) + joint("j_side", "link0", "side", 0.5) + "</robot>")
    with pytest.raises(InputError, match=r"joints 'j1' and 'j_side' both hang from.*'j0'"):
        SpatialArm(write(tmp_path, text), tip="tip")
    arm = SpatialArm(write(tmp_path, text), tip="tip", fixed_joints={"j_side": 0.0},
                     hull_vertices=8)
    assert arm.joint_names == ("j0", "j1", "j2")
    assert arm.bodies == ("link0", "link1", "link2", "side")
    assert arm.body_joints == (0, 1, 2, 0)


def test_a_mimic_of_a_fixed_joint_is_fixed_and_of_a_moving_one_refused(tmp_path):
    mimic = '<mimic joint="j1" multiplier="2" offset="0.1"/>'
    text = planar_urdf().replace(
        "</robot>", rod("side", 0.5, 1.0)
        + joint("j_side", "link0", "side", 0.5, extra=mimic) + "</robot>")
    with pytest.raises(InputError, match="'j_side' mimics the moving joint 'j1'"):
        SpatialArm(write(tmp_path, text), tip="tip")
    arm = SpatialArm(write(tmp_path, text), tip="tip", fixed_joints={"j1": 0.4},
                     hull_vertices=8)
    assert arm.chain.fixed["j_side"] == pytest.approx(0.9)


def test_continuous_joints_move_without_position_limits(tmp_path):
    text = planar_urdf().replace('name="j0" type="revolute"', 'name="j0" type="continuous"')
    arm = SpatialArm(write(tmp_path, text), tip="tip", hull_vertices=8)
    assert arm.limits.lower[0] == -np.inf and arm.limits.upper[0] == np.inf
    assert arm.limits.effort[0] == 50


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: t.replace('<link name="base"/>', ""), "parent link 'base' is not defined"),
        (lambda t: t.replace('xyz="1.0 0 0"/><axis', 'xyz="1.0 0"/><axis'),
         "origin xyz: must be 3 numbers"),
        (lambda t: t.replace('type="fixed"', 'type="hinge"'), "unknown joint type 'hinge'"),
        (lambda t: t.replace('<mass value="2.0"/>', '<mass value="-2"/>'),
         "mass must be non-negative"),
        (lambda t: t.replace("</robot>", '<link name="loose"/></robot>'),
         "one tree with one root"),
        (lambda t: t.replace('lower="-3" upper="3"', 'lower="3" upper="-3"', 1),
         "lower 3.0 is above upper -3.0"),
        (lambda t: t.replace("<robot", "<robut").replace("</robot>", "</robut>"),
         "not <robot>"),
        (lambda t: t[:-20], "not a valid XML file"),
        (lambda t: t.replace('<box size="1.0 0.05 0.05"/>',
                             '<mesh filename="package://nowhere/m.stl"/>'),
         "mesh 'package://nowhere/m.stl' not found"),
    ],
)
def test_bad_urdfs_are_refused_naming_the_file_and_element(tmp_path, edit, match):
    path = write(tmp_path, edit(planar_urdf()))
    with pytest.raises(InputError, match=match) as info:
        SpatialArm(path, tip="tip")
    assert str(path) in str(info.value) or "urdf:" in str(info.value)


def test_package_paths_resolve_under_package_dirs_and_ancestors(tmp_path):
    mesh_dir = tmp_path / "my_robot" / "meshes"
    mesh_dir.mkdir(parents=True)
    # a tetrahedron as an ASCII STL
    corners = [(0, 0, 0), (0.1, 0, 0), (0, 0.1, 0), (0, 0, 0.1)]
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    stl = "solid t\n" + "".join(
        "facet normal 0 0 0\nouter loop\n" + "".join(
            "vertex {} {} {}\n".format(*corners[k]) for k in f) + "endloop\nendfacet\n"
        for f in faces) + "endsolid t\n"
    (mesh_dir / "tet.stl").write_text(stl)
    text = planar_urdf().replace('<box size="0.6 0.05 0.05"/>',
                                 '<mesh filename="package://my_robot/meshes/tet.stl"/>')
    urdf_dir = tmp_path / "my_robot" / "urdf"
    urdf_dir.mkdir()
    path = write(urdf_dir, text)
    found = read_urdf(path).links["link2"].collisions[0].geometry
    assert Path(found.path) == mesh_dir / "tet.stl"  # an ancestor named like the package
    found = read_urdf(write(tmp_path, text, "elsewhere.urdf"), [tmp_path]).links["link2"]
    assert Path(found.collisions[0].geometry.path) == mesh_dir / "tet.stl"
    arm = SpatialArm(path, tip="tip", hull_vertices=8)
    vertices = arm.link_vertices(np.zeros(3))[2]
    # the tetrahedron has 4 vertices (its own hull); the others are repeats of one
    assert len({tuple(v) for v in np.round(vertices, 12)}) == 4


def test_an_srdf_gives_its_disabled_pairs(tmp_path):
    path = write(tmp_path, """<robot name="x">
      <disable_collisions link1="a" link2="b" reason="Adjacent"/>
      <disable_collisions link1="c" link2="a" reason="Never"/></robot>""", "x.srdf")
    assert read_srdf(path) == {frozenset("ab"), frozenset("ac")}
    with pytest.raises(InputError, match="srdf: no such file"):
        read_srdf(tmp_path / "missing.srdf")


def test_disabled_pairs_leave_the_self_collision_pairs(tmp_path):
    text = planar_urdf().replace(
        "</robot>", rod("link3", 0.4, 0.5) + joint("j3", "link2", "link3", 0.6) + "</robot>")
    path = write(tmp_path, text)
    srdf = write(tmp_path, '<robot name="x"><disable_collisions link1="link3" link2="link0"/>'
                 "</robot>", "x.srdf")
    assert SpatialArm(path, hull_vertices=8).self_collision_pairs == ((0, 2), (0, 3), (1, 3))
    assert SpatialArm(path, srdf=srdf, hull_vertices=8).self_collision_pairs == ((0, 2), (1, 3))
