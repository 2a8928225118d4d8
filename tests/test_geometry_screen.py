"""planner.geometry.spatial's screen of the mesh check's pairs (issue 11's mesh check).

A pair with a ``"mesh"`` body (a collision mesh farther than 1 mm from its hull, measured on its
triangles by coal's BVH: 0.1-3 ms a pair) is measured only where a certified lower bound (its
bounding spheres, or the plane bound of its hull's distance: the mesh lies in its hull) does
not prove it farther than the sample's least distance. The answer must be the all-mesh
reference's (``screen=False``), bit for bit: distances, pairs, contacts, and the verdict. Run on
example-robot-data's UR5, whose meshes stand off their hulls by up to 37 mm. Convex pairs (the
Panda's) are screened by their bounding spheres alone, under the same rule and the same check.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')

from planner.geometry.polyhedra import polyhedron_distance
from planner.problem import SpatialRobotSpec
from planner.robots import named_arm
from planner.verdict import NEAR, collision_model, spatial_verdict

UR5 = SpatialRobotSpec(q0=(0.0,) * 6, dq0=(0.0,) * 6, model="ur5")
PANDA = SpatialRobotSpec(q0=(0.0,) * 7, dq0=(0.0,) * 7, model="panda")
READY = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])  # rad (the SRDF's)
NEAR_BOX = np.array([0.27, -1.08, 1.35, -1.96, -1.52, 0.0])  # rad: the forearm 1-5 mm under BOX
BOX = np.array([[x, y, z] for x in (0.3, 0.4) for y in (0.15, 0.25) for z in (0.45, 0.55)])
FOLDED = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])  # rad: the elbow folds from here


def _bump(start: np.ndarray, amplitude, samples: int) -> np.ndarray:
    """(samples, 6) a smooth there-and-back joint path from ``start`` (rad)."""
    s = np.linspace(0.0, 1.0, samples)[:, None]
    return start + np.sin(np.pi * s) * np.asarray(amplitude)


def _cases(samples: int = 40):
    """(name, measure(**kw) -> Clearance): a box the forearm passes 0.5 mm under, the box
    falling 3 cm through it (contacts), the elbow folding the wrist to 2 cm of the upper arm,
    and on to self contact."""
    check = collision_model(UR5)
    q = _bump(NEAR_BOX, [0.05, 0.03, -0.04, 0.1, 0.2, 0.3], samples)
    fall = BOX[None] + np.linspace(0.0, -0.03, samples)[:, None, None] * np.array([0, 0, 1.0])
    fold = _bump(FOLDED, [0.3, 0.1, 1.3, 0.4, 0.5, 0.8], samples)
    hit = _bump(FOLDED, [0.0, 0.0, 1.4, 0.0, 0.0, 0.3], samples)
    return [("near box", lambda **kw: check.obstacle_clearance(q, [BOX], **kw)),
            ("falling box", lambda **kw: check.obstacle_clearance(q, [fall], **kw)),
            ("folded", lambda **kw: check.self_clearance(fold, **kw)),
            ("self contact", lambda **kw: check.self_clearance(hit, **kw))]


@pytest.mark.parametrize("stride", [1, 10])
def test_the_screened_mesh_check_is_the_all_mesh_answer_bit_for_bit(stride):
    for name, measure in _cases():
        ref, got = measure(screen=False, stride=stride), measure(stride=stride)
        assert got.screened.any(), name  # the screen took pairs out
        assert not ref.screened.any()
        for field in ("distance", "pair", "measured", "exact", "upper"):
            assert np.array_equal(getattr(got, field), getattr(ref, field), equal_nan=True), \
                (name, field)
        # every pair measured is the reference's; a screened one is NaN (not measured)
        np.testing.assert_array_equal(got.per_pair, np.where(got.screened, np.nan, ref.per_pair))
        # the same pairs touch (the contacts)
        touch = np.nan_to_num(got.per_pair, nan=np.inf) <= 0.0
        assert np.array_equal(touch, ref.per_pair <= 0.0), name
        # the skipped samples' swept bounds are the reference's; where measured, the least
        # certified bound is the reference's or (a screened pair's hull bound) higher
        skipped = ~ref.measured
        assert np.array_equal(got.lower[skipped], ref.lower[skipped]), name
        assert np.all(got.lower >= ref.lower) and np.all(got.certified >= ref.certified), name


def test_a_pair_is_screened_only_where_its_hull_and_its_mesh_lie_beyond_the_least_distance():
    """The skip is certified: where a box pair is screened, the exact distance from the box to
    the body's convex hull (planner.geometry.polyhedra, no coal), a lower bound on the mesh's,
    exceeds the sample's least distance; and so does coal's mesh distance (the reference's)."""
    check = collision_model(UR5)
    for name, measure in _cases(24):
        ref, got = measure(screen=False), measure()
        tol = 1e-9  # m: the certificate's tolerance (1e-9 of pairs sized ~1 m)
        rows, cols = np.nonzero(got.screened)
        assert rows.size, name
        assert np.all(ref.per_pair[rows, cols] > ref.distance[rows] + tol), name
        if name != "near box":
            continue
        q = _bump(NEAR_BOX, [0.05, 0.03, -0.04, 0.1, 0.2, 0.3], 24)
        for k, body in list(zip(rows, cols, strict=True))[::7]:
            rot, trans = check.placements(q[k])
            hull = check._bodies[body].hull.vertices @ rot[body].T + trans[body]
            assert polyhedron_distance(hull, BOX) > ref.distance[k] + tol, (k, body)
            assert polyhedron_distance(hull, BOX) <= ref.per_pair[k, body] + tol


def test_a_wrong_coal_minimum_is_caught_and_the_pairs_it_screened_are_measured_after_all(
        monkeypatch):
    """coal says the tool's box (ee_link, a convex body) lies 1 mm from the obstacle, far below
    its true 30 cm: the screen then takes out every mesh pair (their hulls are all farther
    than 1 mm), but the certificate measures the tool box again exactly, and the screen's
    check sends the mesh pairs back to coal: the least distances and pairs are the
    reference's (without that check they would be the tool's 30 cm)."""
    check = collision_model(UR5)
    q = _bump(NEAR_BOX, [0.05, 0.03, -0.04, 0.1, 0.2, 0.3], 12)
    box = BOX + np.array([0.0, 0.0, 0.05])  # m: the forearm 4-5 cm under it
    ref = check.obstacle_clearance(q, [box], screen=False)
    tool = [b.name for b in check.bodies].index("ee_link_0")
    assert ref.per_pair[:, tool].min() > 0.25 and ref.distance.max() < NEAR
    honest = check._pair_distance

    def lying(geom, gd, i):
        d, p1, p2 = honest(geom, gd, i)
        return (0.001 if i == tool else d), p1, p2

    monkeypatch.setattr(check, "_pair_distance", lying)
    got = check.obstacle_clearance(q, [box])
    assert got.exact[:, tool].all()  # measured again exactly: coal was wrong
    np.testing.assert_array_equal(got.distance, ref.distance)
    np.testing.assert_array_equal(got.pair, ref.pair)


def test_the_screened_verdict_is_the_all_mesh_verdict_near_an_obstacle_and_near_itself():
    """spatial_verdict at the rollout's stride (10): clearances, measured samples, pairs and
    contacts bit for bit, with the minimum near the box and the arm near itself below NEAR
    (so the skipped samples near the minimum are measured too)."""
    arm = named_arm("ur5")
    q = _bump(NEAR_BOX, [0.05, 0.03, -0.04, 0.1, 0.2, 0.3], 200)
    fall = BOX[None] + np.linspace(0.0, -0.03, 200)[:, None, None] * np.array([0, 0, 1.0])
    fold = _bump(FOLDED, [0.3, 0.1, 1.3, 0.4, 0.5, 0.8], 200)
    contacts = []
    for path, box in ((q, fall), (fold, np.repeat(BOX[None], 200, axis=0))):
        ref = spatial_verdict(UR5, arm, path, [box], ["box"], screen=False)
        got = spatial_verdict(UR5, arm, path, [box], ["box"])
        assert min(ref.clearance.min(), ref.self_clearance.min()) < NEAR
        for field in ("clearance", "self_clearance", "joint_margin", "measured"):
            assert np.array_equal(getattr(got, field), getattr(ref, field)), field
        assert got.pair == ref.pair and got.self_pair == ref.self_pair
        assert len(got.contacts) == len(ref.contacts)
        for a, b in zip(got.contacts, ref.contacts, strict=True):
            assert a[:3] == b[:3] and np.array_equal(a[3], b[3])
        contacts.append(len(got.contacts))
    assert contacts[0] > 0 and contacts[1] == 0  # the falling box touches the forearm
    assert ref.self_clearance.min() < NEAR  # the folded arm, near itself


def _panda_path(samples: int) -> np.ndarray:
    """(samples, 7) rad: READY to a pose that swings the hand past the boxes, quintic."""
    other = np.array([0.8, 0.3, -0.4, -1.8, 0.3, 2.2, 0.2])
    s = np.linspace(0.0, 1.0, samples)[:, None]
    return READY + (10 * s**3 - 15 * s**4 + 6 * s**5) * (other - READY)


@pytest.mark.parametrize("stride", [1, 10])
def test_convex_pairs_are_screened_by_their_spheres_and_the_answer_is_the_reference_bit_for_bit(
        stride):
    """The Panda's bodies are convex (no hull bound): its pairs are screened by their bounding
    spheres, most of them at most samples, and the answer is the all-pair reference's."""
    check = collision_model(PANDA)
    q = _panda_path(60)
    rot, trans = check.placements(q[30])
    hand = [b.name for b in check.bodies].index("panda_hand_0")
    centre = rot[hand] @ check.bodies[hand].vertices.mean(axis=0) + trans[hand]
    near = centre + np.array([0.0, 0.0, 0.12]) + BOX - BOX.mean(axis=0)  # a few cm off the hand
    far = BOX + np.array([0.0, -0.6, 0.0])
    for name, measure in (
            ("boxes", lambda **kw: check.obstacle_clearance(q, [near, far], **kw)),
            ("self", lambda **kw: check.self_clearance(q, **kw))):
        ref, got = measure(screen=False, stride=stride), measure(stride=stride)
        assert not ref.screened.any()
        assert got.screened[got.measured].mean() > 0.5, name  # most pairs taken out
        for field in ("distance", "pair", "measured", "exact", "upper"):
            assert np.array_equal(getattr(got, field), getattr(ref, field), equal_nan=True), \
                (name, field)
        np.testing.assert_array_equal(got.per_pair, np.where(got.screened, np.nan, ref.per_pair))
        skipped = ~ref.measured
        assert np.array_equal(got.lower[skipped], ref.lower[skipped]), name
        assert np.all(got.lower >= ref.lower), name
        rows, cols = np.nonzero(got.screened)  # a screened pair is farther than the minimum
        assert np.all(ref.per_pair[rows, cols] > ref.distance[rows]), name
