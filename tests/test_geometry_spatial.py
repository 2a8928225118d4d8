"""Tests of planner.geometry.spatial: the URDF collision check of spatial arms (Pinocchio + coal).

Oracles: distances computed by hand on small URDFs written here, the exact polyhedral closed
form of planner.geometry.polyhedra on the bodies' world vertices, and deliberately corrupted
coal answers that the certificate must reject. Needs the optional 3D stack (skipped without it).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
coal = pytest.importorskip("coal")

from planner.errors import InputError  # noqa: E402
from planner.geometry import (  # noqa: E402
    ArmCollision,
    certified_distance,
    convex_shape,
    polyhedron_distance,
    polyhedron_signed_distance,
    spatial,
)

# The SRDF's "default" pose of the Panda (srdf/panda.srdf, group_state "default").
READY = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])


def box(centre, half) -> np.ndarray:
    """The 8 corners of an axis-aligned box."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return np.asarray(centre, float) + corners * np.asarray(half, float)


@pytest.fixture(scope="module")
def panda() -> ArmCollision:
    return ArmCollision.panda()


def panda_samples(arm: ArmCollision, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(arm.lower_limits, arm.upper_limits, (count, len(arm.joint_names)))


BOXES = [box((0.5, 0.0, 0.3), (0.05, 0.05, 0.1)), box((0.3, 0.4, 0.5), (0.05, 0.05, 0.1)),
         box((0.0, -0.5, 0.4), (0.05, 0.05, 0.1))]


# --------------------------------------------------------------------------- the Panda


def test_panda_joint_order_is_the_urdf_chain_with_the_fingers_fixed(panda):
    assert panda.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert len(panda.lower_limits) == 7
    np.testing.assert_allclose(panda.upper_limits[[0, 3, 5]], [2.8973, -0.0698, 3.7525])
    kinds = {b.name: b.kind for b in panda.bodies}
    assert kinds["panda_link4_0"] == "convex mesh"  # within 1 mm of its hull
    assert kinds["panda_leftfinger_0"] == "box"
    assert max(b.hull_gap for b in panda.bodies) < 1e-3
    # Moving joint 1 moves link 4 but not the base (link 0): q's first column is joint 1.
    _, t0 = panda.placements(READY)
    q = READY.copy()
    q[0] += 0.5
    _, t1 = panda.placements(q)
    names = [b.name for b in panda.bodies]
    i0, i4 = names.index("panda_link0_0"), names.index("panda_link4_0")
    np.testing.assert_allclose(t1[i0], t0[i0])
    assert np.linalg.norm(t1[i4] - t0[i4]) > 0.01


def test_panda_ready_pose_is_self_collision_free_under_the_srdf(panda):
    c = panda.self_clearance(READY)
    assert c.distance[0] > 0.01 and c.certified[0]
    assert c.lower[0] <= c.distance[0] <= c.upper[0]
    disabled = {("panda_link3_0", "panda_link4_0"), ("panda_link6_0", "panda_link7_0")}
    names = {(panda.bodies[a].name, panda.bodies[b].name) for a, b in panda.self_pairs}
    assert not names & disabled  # adjacent links are SRDF-disabled pairs
    assert ("panda_link1_0", "panda_hand_0") in names
    # Folding the arm onto itself (elbow fully bent, wrist back) brings the hand to the base.
    folded = panda.self_clearance(np.array([0.0, 1.7, 0.0, -3.0, 0.0, 3.7, 0.0]))
    assert folded.distance[0] < c.distance[0]


def test_a_box_through_link4_is_found_at_distance_zero_naming_link4(panda):
    rot, trans = panda.placements(READY)
    i4 = [b.name for b in panda.bodies].index("panda_link4_0")
    centre = rot[i4] @ panda.bodies[i4].vertices.mean(axis=0) + trans[i4]
    c = panda.obstacle_clearance(READY, [box(centre, (0.02, 0.02, 0.02)), BOXES[2]],
                                 names=["probe", "far"])
    assert c.distance[0] <= 0.0 and c.collides[0]
    assert c.names(0) == ("panda_link4_0", "probe")
    assert c.upper[0] <= 1e-9 and c.certified[0]  # a common point was found
    # Moved 0.3 m sideways, the same box is clear of the arm again.
    apart = panda.obstacle_clearance(READY, [box(centre + (0.0, 0.3, 0.0), (0.02,) * 3)])
    assert apart.distance[0] > 0.05 and not apart.collides[0]


def test_batch_answers_every_sample_as_the_exact_closed_form_does(panda):
    q = panda_samples(panda, 3, seed=1)  # the exact closed form: ~2-20 ms a pair
    obs = panda.obstacle_clearance(q, BOXES)
    own = panda.self_clearance(q)
    for k in range(q.shape[0]):
        rot, trans = panda.placements(q[k])
        world = [b.vertices @ rot[i].T + trans[i] for i, b in enumerate(panda.bodies)]
        exact = [polyhedron_signed_distance(world[i], f)
                 for f in BOXES for i in range(len(world))]  # pair order: obstacle-major
        assert max(obs.distance[k], 0.0) == pytest.approx(max(min(exact), 0.0), abs=1e-9)
        if min(exact) > 0:
            assert obs.pair[k] == int(np.argmin(exact))
        exact_self = [polyhedron_signed_distance(world[a], world[b]) for a, b in panda.self_pairs]
        assert max(own.distance[k], 0.0) == pytest.approx(max(min(exact_self), 0.0), abs=1e-9)
        one = panda.obstacle_clearance(q[k], BOXES)  # a single sample gives the same answer
        assert one.distance[0] == pytest.approx(obs.distance[k], abs=1e-12)
    assert obs.certified.all() and own.certified.all()
    assert np.all(obs.lower <= np.maximum(obs.distance, 0) + 1e-12)
    assert np.all(np.maximum(obs.distance, 0) <= obs.upper + 1e-12)


def test_a_translating_obstacle_is_measured_where_it_is_at_each_sample(panda):
    q = np.tile(READY, (5, 1))
    start = box((0.6, -0.3, 0.4), (0.05, 0.05, 0.05))
    moves = np.linspace(0.0, 0.6, 5)[:, None] * np.array([0.0, 1.0, 0.0])
    moving = panda.obstacle_clearance(q, [start[None] + moves[:, None]])
    for k in range(5):
        static = panda.obstacle_clearance(READY, [start + moves[k]])
        assert moving.distance[k] == pytest.approx(static.distance[0], abs=1e-12)
    with pytest.raises(InputError, match=r"^obstacles\[0\]: the vertices must move by one"):
        turned = np.stack([start, start[:, [1, 0, 2]]])
        panda.obstacle_clearance(np.tile(READY, (2, 1)), [turned])


def smooth_move(count: int) -> np.ndarray:
    """A rollout-like path: READY to a pose that brings the hand past a box, quintic in time."""
    other = np.array([0.8, 0.3, -0.4, -1.8, 0.3, 2.2, 0.2])
    s = np.linspace(0.0, 1.0, count)[:, None]
    return READY + (10 * s**3 - 15 * s**4 + 6 * s**5) * (other - READY)


def test_a_stride_skips_only_samples_its_swept_bound_proves_free(panda):
    q = smooth_move(400)
    # A box the hand sweeps through mid-move, and one the arm passes at a few centimetres.
    rot, trans = panda.placements(q[200])
    hand = [b.name for b in panda.bodies].index("panda_hand_0")
    centre = rot[hand] @ panda.bodies[hand].vertices.mean(axis=0) + trans[hand]
    boxes = [box(centre, (0.03, 0.03, 0.03)), BOXES[0]]
    full = panda.obstacle_clearance(q, boxes)
    fast = panda.obstacle_clearance(q, boxes, stride=10)
    assert full.collides.any() and (~full.collides).any()
    np.testing.assert_array_equal(fast.collides, full.collides)  # no collision is skipped
    m = fast.measured
    assert m.sum() < 0.6 * q.shape[0]  # most samples were skipped ...
    np.testing.assert_allclose(fast.distance[m], full.distance[m], atol=1e-12)
    free = ~m  # ... each one proven free by a bound below its true clearance
    assert np.all(fast.lower[free] > 0.0)
    assert np.all(fast.lower[free] <= full.distance[free] + 1e-12)
    assert np.all(np.isnan(fast.distance[free])) and np.all(fast.pair[free] == -1)
    np.testing.assert_allclose(fast.clearance[m], np.maximum(full.distance[m], 0.0), atol=1e-12)
    own = panda.self_clearance(q, stride=10)
    whole = panda.self_clearance(q)
    assert np.all(own.lower[~own.measured] <= whole.distance[~own.measured] + 1e-12)
    with pytest.raises(InputError, match=r"^stride: expected an integer >= 1"):
        panda.self_clearance(q, stride=0)


# --------------------------------------------------------------------------- hand-computed


PROBE = """
<robot name="probe">
  <link name="base"/>
  <link name="arm">
    <collision><origin xyz="0.3 0 0"/><geometry><box size="0.2 0.1 0.1"/></geometry></collision>
    <collision><origin xyz="0 0 0.5"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision><origin xyz="0 -0.3 0"/><geometry><mesh filename="{mesh}"/></geometry>
    </collision>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>
"""


def write_stl(path, vertices, triangles) -> None:
    """An ASCII STL of the triangles (rows of vertex indices, counter-clockwise outside)."""
    lines = ["solid probe"]
    for tri in triangles:
        a, b, c = (np.asarray(vertices[i], float) for i in tri)
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n)
        lines += [f"facet normal {n[0]} {n[1]} {n[2]}", " outer loop"]
        lines += [f"  vertex {v[0]} {v[1]} {v[2]}" for v in (a, b, c)]
        lines += [" endloop", "endfacet"]
    path.write_text("\n".join([*lines, "endsolid probe", ""]))


def cube_mesh(half: float) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    v = box((0, 0, 0), (half,) * 3)  # index = 4 x + 2 y + z over {0, 1}
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return v, tris


def prism_mesh(polygon, height) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """A closed prism over a counter-clockwise polygon (fan-triangulated from vertex 0, which
    must see every other vertex), from z = 0 to z = height."""
    m = len(polygon)
    v = np.array([(*p, 0.0) for p in polygon] + [(*p, height) for p in polygon], float)
    tris = [(0, i + 1, i) for i in range(1, m - 1)]  # bottom, seen from below
    tris += [(m, m + i, m + i + 1) for i in range(1, m - 1)]  # top
    for i in range(m):
        j = (i + 1) % m
        tris += [(i, j, m + j), (i, m + j, m + i)]
    return v, tris


@pytest.fixture(scope="module")
def probe(tmp_path_factory) -> ArmCollision:
    root = tmp_path_factory.mktemp("probe")
    write_stl(root / "cube.stl", *cube_mesh(0.05))
    (root / "probe.urdf").write_text(PROBE.format(mesh="cube.stl"))
    return ArmCollision.from_urdf(root / "probe.urdf")


def test_probe_bodies_are_a_box_a_sphere_and_a_convex_mesh(probe):
    assert probe.joint_names == ("j1",)
    assert [b.kind for b in probe.bodies] == ["box", "sphere", "convex mesh"]
    assert probe.self_pairs == ()  # all on one joint: they cannot move relative to each other


@pytest.mark.parametrize(
    ("obstacle", "body", "distance"),
    [
        # The box primitive spans x in [0.2, 0.4] at q = 0: a cube at x in [0.5, 0.6].
        (box((0.55, 0.0, 0.0), (0.05, 0.05, 0.05)), "arm_0", 0.1),
        # The sphere (radius 0.05 at z = 0.5) above a plate whose top is at z = 0.3.
        (box((0.0, 0.0, 0.25), (0.05, 0.05, 0.05)), "arm_1", 0.15),
        # The mesh cube (edge 0.1 at y = -0.3) beside a cube at y = -0.55: faces 0.15 apart.
        (box((0.0, -0.55, 0.0), (0.05, 0.05, 0.05)), "arm_2", 0.15),
        # A point off the mesh cube's corner (h, -0.3 + h, h) by 0.1 - h along each axis, h the
        # half edge as the STL stores it (float32: 0.05 + 7e-10).
        (box((0.1, -0.2, 0.1), (0.0, 0.0, 0.0)), "arm_2",
         np.sqrt(3.0) * (0.1 - float(np.float32(0.05)))),
    ],
)
def test_probe_distances_match_hand_computed_values(probe, obstacle, body, distance):
    c = probe.obstacle_clearance([[0.0]], [obstacle])
    assert c.distance[0] == pytest.approx(distance, abs=1e-9)
    assert c.names(0) == (body, "obstacles[0]")
    assert c.certified[0]
    assert c.lower[0] <= distance + 1e-9 <= c.upper[0] + 2e-9


def test_probe_batch_over_q_rotates_the_bodies(probe):
    target = box((0.55, 0.0, 0.0), (0.05, 0.05, 0.05))  # x in [0.5, 0.6], |y|, |z| <= 0.05
    c = probe.obstacle_clearance([[0.0], [np.pi / 2], [np.pi]], [target])
    # q = pi/2: the box primitive lies along +y (y in [0.2, 0.4]) and the mesh cube at
    # x = +0.3 (x in [0.25, 0.35]): the cube's face is 0.15 from the target's.
    # q = pi: the box lies along -x; the mesh cube at y = +0.3: sqrt(0.45^2 + 0.2^2) away.
    expected = [0.1, 0.15, np.hypot(0.45, 0.2)]
    np.testing.assert_allclose(c.distance, expected, atol=1e-9)
    assert [c.names(k)[0] for k in range(3)] == ["arm_0", "arm_2", "arm_2"]



@pytest.mark.parametrize("stride", [1, 10])
def test_an_arm_without_self_pairs_is_infinitely_far_from_itself_at_any_stride(probe, stride):
    q = np.linspace(-1.0, 1.0, 25)[:, None]
    c = probe.self_clearance(q, stride=stride)
    assert c.per_pair.shape == (25, 0)
    assert np.all(c.clearance == np.inf) and np.all(c.lower == np.inf)
    assert not c.collides.any()


CHAIN = """
<robot name="chain"><link name="l0"/>
  {links}
  {joints}
</robot>
"""


def test_without_an_srdf_only_links_on_adjacent_joints_are_left_unpaired(tmp_path):
    # Joints 0.1 apart along z; l1's and l2's boxes 0.05 above their joints, l3's on its own.
    links = "".join(
        f'<link name="l{i}"><collision><origin xyz="0 0 {z}"/><geometry>'
        f'<box size="0.05 0.05 0.05"/></geometry></collision></link>'
        for i, z in ((1, 0.05), (2, 0.05), (3, 0.0)))
    joints = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
        f'<origin xyz="0 0 {0.1 if i > 1 else 0.0}"/><axis xyz="1 0 0"/>'
        f'<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>' for i in (1, 2, 3))
    (tmp_path / "chain.urdf").write_text(CHAIN.format(links=links, joints=joints))
    arm = ArmCollision.from_urdf(tmp_path / "chain.urdf")
    assert arm.joint_names == ("j1", "j2", "j3")
    assert [(arm.bodies[a].link, arm.bodies[b].link) for a, b in arm.self_pairs] == [
        ("l1", "l3")]
    # Straight, l3's box (at z = 0.2) is 0.1 above l1's (at 0.05, both 0.05 wide); folding j2
    # by pi brings l3 back to z = 0, onto l1's box.
    c = arm.self_clearance([[0.0, 0.0, 0.0], [0.0, np.pi, 0.0]])
    assert c.distance[0] == pytest.approx(0.1, abs=1e-9) and c.distance[1] <= 0.0


L_SHAPE = [(0.0, 0.0), (0.2, 0.0), (0.2, 0.1), (0.1, 0.1), (0.1, 0.2), (0.0, 0.2)]


@pytest.fixture(scope="module")
def l_urdf(tmp_path_factory):
    root = tmp_path_factory.mktemp("lshape")
    write_stl(root / "l.stl", *prism_mesh(L_SHAPE, 0.05))
    (root / "l.urdf").write_text(textwrap.dedent("""
        <robot name="l"><link name="base"/>
          <link name="arm"><collision><geometry><mesh filename="l.stl"/></geometry>
          </collision></link>
          <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
            <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
        </robot>"""))
    return root / "l.urdf"


def test_a_non_convex_mesh_is_measured_as_its_solid(l_urdf):
    mesh = ArmCollision.from_urdf(l_urdf)
    hull = ArmCollision.from_urdf(l_urdf, shapes="hull")
    assert mesh.bodies[0].kind == "mesh" and hull.bodies[0].kind == "convex mesh"
    # The hull's diagonal face spans the notch; its midpoint (0.15, 0.15) is 0.05 from both
    # inner faces of the L: the farthest any point of the hull is from the mesh.
    assert mesh.bodies[0].hull_gap == pytest.approx(0.05, rel=1e-6)
    notch = box((0.15, 0.15, 0.025), (0.02, 0.02, 0.01))  # in the notch, 0.03 from the L
    inside = box((0.05, 0.05, 0.025), (0.01, 0.01, 0.01))  # inside the solid, off its faces
    c = mesh.obstacle_clearance([[0.0]], [notch])
    assert c.distance[0] == pytest.approx(0.13 - float(np.float32(0.1)), abs=1e-12)  # STL: f32
    assert hull.obstacle_clearance([[0.0]], [notch]).distance[0] <= 0.0  # the hull fills it
    assert mesh.obstacle_clearance([[0.0]], [inside]).distance[0] == 0.0
    assert mesh.obstacle_clearance([[0.0]], [inside]).exact[0, 0]


# --------------------------------------------------------------------------- certificate


def test_the_certificate_rejects_deliberately_wrong_coal_answers(panda):
    q = panda_samples(panda, 6, seed=4)
    geom = panda._geom
    pairs = list(panda.self_pairs)
    names = tuple((panda.bodies[a].name, panda.bodies[b].name) for a, b in pairs)
    rot, trans, dist, p1, p2 = panda._raw(panda._configurations(q), geom, len(pairs), [])
    truth = panda._certify(rot, trans, pairs, None, dist, p1, p2, names, 1e-9)[0]
    assert truth.certified.all() and not truth.exact.any()
    k = int(np.argmax(truth.distance > 0))
    i = int(truth.pair[k])
    n = (p2[k, i] - p1[k, i]) / np.linalg.norm(p2[k, i] - p1[k, i])
    for d, q2, what in [(dist[k, i] + 0.05, p2[k, i] + 0.05 * n, "too far, witness moved"),
                        (dist[k, i] + 0.05, p2[k, i], "too far"),
                        (0.5 * dist[k, i], p2[k, i], "too near"),
                        (-0.01, p2[k, i], "contact claimed")]:
            bad_d, bad_p2 = dist.copy(), p2.copy()
            bad_d[k, i], bad_p2[k, i] = d, q2
            got = panda._certify(rot, trans, pairs, None, bad_d, p1, bad_p2, names, 1e-9)[0]
            assert got.exact[k, i], what  # measured again exactly ...
            assert got.distance[k] == pytest.approx(truth.distance[k], abs=1e-9), what  # right
            assert got.certified[k], what


def nearly_parallel_boxes(rng) -> tuple[np.ndarray, np.ndarray]:
    """Two boxes whose facing faces are parallel to within 1e-9..1e-3 rad, 0..1e-3 apart."""
    angle = 10 ** rng.uniform(-9, -3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    turn = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    a = box((0, 0, 0), rng.uniform(0.2, 1.0, 3))
    b = box((0, 0, 0), rng.uniform(0.2, 1.0, 3)) @ turn.T
    gap = rng.choice([0.0, 1e-9, 1e-6, 1e-3])
    lateral = np.r_[rng.uniform(-0.3, 0.3, 2), 0.0]
    return a, b + ((a[:, 2].max() - b[:, 2].min() + gap) * np.array([0, 0, 1.0]) + lateral)


def test_coal_default_tolerance_fails_on_parallel_faces_and_the_certificate_sees_it(
        monkeypatch):
    # coal's default GJK tolerance (1e-6, relative) answers nearly parallel box faces wrong by
    # up to ~1e-6 of their size; the certificate must reject every such answer and the
    # fallback (planner.distance's certified QP) must give the right one.
    monkeypatch.setattr(spatial, "_GJK_TOL", 1e-6)
    rng = np.random.default_rng(7)
    wrong = rejected = 0
    for _ in range(60):
        a, b = nearly_parallel_boxes(rng)
        sa, sb = convex_shape(a), convex_shape(b)
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        raw = coal.distance(sa.geometry, coal.Transform3s(), sb.geometry, coal.Transform3s(),
                            req, res)
        exact = polyhedron_distance(a, b)
        size = 0.5 * np.ptp(np.vstack([a, b]), axis=0).max()
        r = certified_distance(sa, sb)
        assert r.lower - 1e-12 <= exact <= r.upper + 1e-12
        assert r.value == pytest.approx(exact, abs=2e-9 * size)
        if abs(max(raw, 0.0) - exact) > 1e-9 * size:
            wrong += 1
            assert r.source == "planner.distance"  # the wrong answer was not accepted
        rejected += r.source == "planner.distance"
    assert wrong >= 5, "the scene no longer provokes coal: the test lost its point"
    assert rejected >= wrong


def test_certified_distance_with_poses_matches_the_closed_form():
    rng = np.random.default_rng(2)
    for _ in range(20):
        a, b = rng.uniform(-1, 1, (12, 3)), rng.uniform(-1, 1, (9, 3))
        sa, sb = convex_shape(a), convex_shape(b)
        angle = rng.uniform(0, 2 * np.pi)
        rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                        [0, 0, 1.0]])
        t = rng.uniform(-3, 3, 3)
        r = certified_distance(sa, sb, pose_b=(rot, t))
        exact = polyhedron_distance(a, b @ rot.T + t)
        assert r.value == pytest.approx(exact, abs=1e-9)
        assert r.lower <= exact + 1e-12 and exact <= r.upper + 1e-12
        if exact > 0:
            assert np.linalg.norm(r.point_b - r.point_a) == pytest.approx(exact, abs=1e-9)
    flat = convex_shape([(0, 0, 0), (1, 0, 0), (0, 1, 0)])  # degenerate shapes work too
    point = convex_shape([(0.2, 0.2, 0.7)])
    assert certified_distance(flat, point).value == pytest.approx(0.7, abs=1e-12)


# --------------------------------------------------------------------------- errors


def test_bad_arguments_are_named(panda, tmp_path):
    with pytest.raises(InputError, match=r"^q: expected shape \(N, 7\)"):
        panda.self_clearance(np.zeros((3, 6)))
    with pytest.raises(InputError, match=r"^q: non-finite value .* sample 1"):
        panda.self_clearance(np.vstack([READY, READY * np.nan]))
    with pytest.raises(InputError, match=r"^obstacles\[1\]: points have 2 coordinates"):
        panda.obstacle_clearance(READY, [BOXES[0], [(0, 0), (1, 1)]])
    with pytest.raises(InputError, match=r"^obstacles\[0\]: 3 samples of vertices for 1"):
        panda.obstacle_clearance(READY, [np.stack([BOXES[0]] * 3)])
    with pytest.raises(InputError, match=r"^obstacles: need at least one"):
        panda.obstacle_clearance(READY, [])
    with pytest.raises(InputError, match=r"^names: 1 names for 2 obstacles"):
        panda.obstacle_clearance(READY, BOXES[:2], names=["a"])
    with pytest.raises(InputError, match=r"^tol: "):
        panda.self_clearance(READY, tol=0.0)
    with pytest.raises(InputError, match=r"^urdf: no such file"):
        ArmCollision.from_urdf(tmp_path / "missing.urdf")
    urdf, _, share = spatial.panda_paths()
    with pytest.raises(InputError, match=r"^joints: no movable joint 'elbow'"):
        ArmCollision.from_urdf(urdf, package_dirs=[share], joints=["elbow"])
    with pytest.raises(InputError, match=r"^srdf: no such file"):
        ArmCollision.from_urdf(urdf, srdf=tmp_path / "x.srdf")
    with pytest.raises(InputError, match=r"^shapes: "):
        ArmCollision.from_urdf(urdf, shapes="spheres")
    with pytest.raises(InputError, match=r"^pose_b: "):
        certified_distance(convex_shape(BOXES[0]), convex_shape(BOXES[1]), pose_b=(np.eye(2),
                                                                                   np.zeros(3)))


def test_the_planar_core_imports_and_runs_without_the_3d_stack():
    code = textwrap.dedent("""
        import sys
        sys.modules["pinocchio"] = None
        sys.modules["coal"] = None
        import planner.rollout, planner.problem, planner.describing, planner.distance
        from planner.geometry import ArmCollision, convex_hulls_intersect
        assert convex_hulls_intersect([(0, 0, 0), (1, 1, 1)], [(0.5, 0.5, 0.5)])
        try:
            ArmCollision.panda()
        except ImportError as exc:
            print(exc)
        """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert 'pip install "planner[spatial]"' in out.stdout


def test_with_an_srdf_the_mesh_check_pairs_are_the_controllers_pairs_on_every_named_robot():
    # The Kinova's SRDF disables no pair: its links on adjacent joints (which meet at the
    # joint) must still be left out, as planner.robots.SpatialArm leaves them out, or every
    # Kinova run "self-collides" at t = 0 (found on a scene nobody had tuned for).
    from planner.problem import SpatialRobotSpec
    from planner.robots import ROBOTS, named_arm
    from planner.self_pairs import avoided_self_pairs
    from planner.verdict import collision_model

    for name in ROBOTS:
        arm = named_arm(name)
        spec = SpatialRobotSpec(q0=(0.0,) * arm.n, dq0=(0.0,) * arm.n, model=name)
        check = collision_model(spec)
        verdict = {frozenset((check.bodies[a].link, check.bodies[b].link))
                   for a, b in check.self_pairs}
        controller = {frozenset((arm.bodies[a], arm.bodies[b]))
                      for a, b in arm.self_collision_pairs}
        assert verdict == controller, name
        # The law avoids a subset (planner.self_pairs: not the pairs no motion holds at
        # j_min); the difference is exactly the pairs the rule removed (at the spatial
        # default, l1 and 30 mm: none on these four; tests/test_self_pairs.py removes some).
        chosen = avoided_self_pairs(arm, "l1", 0.03, 1.0)
        kept = {frozenset((arm.bodies[a], arm.bodies[b])) for a, b in chosen.kept}
        removed = {frozenset((arm.bodies[a], arm.bodies[b])) for a, b in chosen.removed}
        assert kept <= verdict and verdict - kept == removed, name
