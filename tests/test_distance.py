"""Tests of planner.distance: D_ij of eq. 23 and its closest points.

Independent witnesses: the closed form :func:`planner.geometry.polygon_distance` in 2D; in 2D and
3D, "slab" pairs whose distance is known by construction (one hull in x <= 0 and the other in
x >= g, touching the planes at points with the same (y, z): D = g exactly, before a random
rotation, scale and shift); scipy's SLSQP over the weights; and sampling bounds (any two hull
points bound D from above, any direction's separation from below). Tolerances are relative to
the scene size L (the largest half-width of the pair's bounding box), as the module promises.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import minimize

import planner.distance as distance
from planner.distance import (
    DistanceMatrix,
    DistanceResult,
    DistanceWorkspace,
    distance_matrix,
    euclidean_distance,
)
from planner.errors import InputError, SolverError
from planner.geometry import convex_hulls_intersect, polygon_distance

SETTINGS = settings(max_examples=100, deadline=None)
MANY = settings(max_examples=800, deadline=None)  # the exactness properties
TOL = 1e-9  # relative to the scene size L

# Coordinates on a 1e-3 grid in [-1, 1]: repeated, collinear and coplanar points come up often,
# and no scene is so small that the witnesses' absolute thresholds (geometry.py treats vertex
# differences below 1e-12 as zero) decide the answer; scale and rotation come on top.
coords = st.integers(-1000, 1000).map(lambda v: v / 1000.0)
shifts = st.integers(-3000, 3000).map(lambda v: v / 1000.0)  # a relative offset of two sets
moves = st.integers(-10**6, 10**6).map(lambda v: v / 1000.0)  # a common offset, up to 1e3


def scene_size(*sets: np.ndarray) -> float:
    pts = np.vstack(sets)
    return float(0.5 * (pts.max(axis=0) - pts.min(axis=0)).max()) or 1.0


def tolerance(h: np.ndarray, f: np.ndarray) -> float:
    """TOL of the scene size, plus the rounding of the coordinates themselves (a rotated or
    shifted construction is exact only to ~1e-16 of its largest coordinate)."""
    return TOL * scene_size(h, f) + 1e-14 * float(np.abs(np.vstack([h, f])).max())


def planar_witness(h: np.ndarray, f: np.ndarray) -> float:
    """polygon_distance on the pair moved to its centre and scaled to size 1, then scaled back.

    polygon_distance drops vertex differences below 1e-12 max(1, |x|)^2 (geometry.py), an
    absolute threshold: far from the origin or at large scale it misjudges small features.
    Translation and scaling are exact symmetries of D, so the witness is asked in the frame
    where its threshold is 1e-12 of the scene.
    """
    pts = np.vstack([h, f])
    centre = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
    size = scene_size(h, f)
    return polygon_distance((h - centre) / size, (f - centre) / size) * size


def rotation(seed: int, p: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(p, p)))
    return q * np.sign(np.diag(r))


def box(centre: Any, half: Any) -> np.ndarray:
    p = len(centre)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=p)))
    return np.asarray(centre, float) + signs * np.asarray(half, float)


@st.composite
def point_sets(draw: st.DrawFn, p: int, max_size: int = 6) -> np.ndarray:
    s = draw(st.integers(1, max_size))
    return draw(arrays(np.float64, (s, p), elements=coords))


@st.composite
def placements(draw: st.DrawFn, p: int) -> tuple[np.ndarray, float, np.ndarray]:
    """A rotation, a scale 10^[-3, 3] and a shift up to 10^3 scene sizes."""
    rot = rotation(draw(st.integers(0, 2**31)), p)
    scale = 10.0 ** draw(st.floats(-3, 3))
    shift = np.array(draw(st.lists(moves, min_size=p, max_size=p))) * scale
    return rot, scale, shift


@st.composite
def slab_pairs(draw: st.DrawFn, p: int, gap: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """(h, f, D): h in x <= 0, f in x >= g, touching the planes over a common (y, z).

    The link touches x = 0 with a vertex, an edge or (3D) a triangle containing the contact
    point, the obstacle touches x = g with a vertex or an edge through it, so D = g exactly.
    """
    h = draw(point_sets(p))
    f = draw(point_sets(p))
    h[:, 0] = -np.abs(h[:, 0])
    f[:, 0] = np.abs(f[:, 0])
    c = np.r_[0.0, draw(arrays(np.float64, p - 1, elements=coords))]
    spread = draw(st.floats(0.0, 1.0))
    directions = np.zeros((3, p))
    directions[:, 1:] = draw(arrays(np.float64, (3, p - 1), elements=coords))
    h_contact = [c] if draw(st.booleans()) else [c + spread * directions[0], c - spread *
                                                   directions[0]]
    if p == 3 and draw(st.booleans()):
        h_contact = [c + spread * directions[0], c + spread * directions[1],
                     c - spread * (directions[0] + directions[1])]
    f_contact = [c] if draw(st.booleans()) else [c + spread * directions[2], c - spread *
                                                   directions[2]]
    h = np.vstack([h, *h_contact])
    f = np.vstack([f, *f_contact])
    g = draw(st.sampled_from([0.0, 1e-11, 1e-9, 1e-8, 1e-7, 1e-5, 1e-3, 0.3, 2.0])) if gap else 0.0
    f[:, 0] += g
    order_h = draw(st.permutations(range(h.shape[0])))
    order_f = draw(st.permutations(range(f.shape[0])))
    rot, scale, shift = draw(placements(p))
    h = (h[order_h] @ rot.T) * scale + shift
    f = (f[order_f] @ rot.T) * scale + shift
    return h, f, g * scale


def assert_result_consistent(r: DistanceResult, h: np.ndarray, f: np.ndarray) -> None:
    """Weights are convex combinations, points are their images, and |lp - op| = D."""
    offset = float(np.abs(np.vstack([h, f])).max())
    assert r.beta.shape == (h.shape[0],) and r.mu.shape == (f.shape[0],)
    assert np.all(r.beta >= 0.0) and np.all(r.mu >= 0.0)
    assert abs(r.beta.sum() - 1.0) <= 1e-12 and abs(r.mu.sum() - 1.0) <= 1e-12
    np.testing.assert_allclose(r.link_point, r.beta @ h, rtol=0, atol=1e-12 * offset)
    np.testing.assert_allclose(r.obstacle_point, r.mu @ f, rtol=0, atol=1e-12 * offset)
    assert abs(np.linalg.norm(r.link_point - r.obstacle_point) - r.value) <= tolerance(h, f)


# ------------------------------------------------------------------ exactness against witnesses


@MANY
@given(h=point_sets(2), f=point_sets(2), shift=arrays(np.float64, 2, elements=shifts),
       place=placements(2))
def test_agrees_with_polygon_distance_on_random_planar_pairs(h, f, shift, place):
    rot, scale, offset = place
    h = (h @ rot.T) * scale + offset
    f = ((f + shift) @ rot.T) * scale + offset
    r = euclidean_distance(h, f)
    assert abs(r.value - planar_witness(h, f)) <= tolerance(h, f)
    assert_result_consistent(r, h, f)


@MANY
@given(pair=slab_pairs(2))
def test_agrees_with_polygon_distance_and_construction_on_touching_and_gapped_planar_pairs(pair):
    h, f, d = pair
    r = euclidean_distance(h, f)
    assert abs(r.value - d) <= tolerance(h, f)
    assert abs(r.value - planar_witness(h, f)) <= tolerance(h, f)
    assert_result_consistent(r, h, f)


@MANY
@given(pair=slab_pairs(3))
def test_equals_constructed_distance_on_touching_and_gapped_3d_pairs(pair):
    h, f, d = pair
    r = euclidean_distance(h, f)
    assert abs(r.value - d) <= tolerance(h, f)
    assert_result_consistent(r, h, f)


def slsqp_distance(h: np.ndarray, f: np.ndarray) -> float:
    """min |beta h - mu f| over the simplices, by scipy's SLSQP (an independent solver).

    Its weights, projected back onto the simplices, are feasible: the value is an upper bound.
    """
    s = h.shape[0]

    def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
        v = x[:s] @ h - x[s:] @ f
        return float(v @ v), np.r_[2 * h @ v, -2 * f @ v]

    x0 = np.r_[np.full(s, 1 / s), np.full(f.shape[0], 1 / f.shape[0])]
    res = minimize(objective, x0, jac=True, method="SLSQP", bounds=[(0, 1)] * x0.size,
                   constraints=[{"type": "eq", "fun": lambda x: [x[:s].sum() - 1,
                                                                 x[s:].sum() - 1]}],
                   options={"ftol": 1e-14, "maxiter": 1000})
    beta, mu = np.clip(res.x[:s], 0, None), np.clip(res.x[s:], 0, None)
    return float(np.linalg.norm(beta @ h / beta.sum() - mu @ f / mu.sum()))


def test_agrees_with_slsqp_and_sampling_bounds_in_3d():
    rng = np.random.default_rng(7)
    for trial in range(40):
        h = rng.normal(size=(rng.integers(1, 9), 3))
        f = rng.normal(size=(rng.integers(1, 9), 3)) + rng.normal(size=3) * 2.5
        size = scene_size(h, f)
        r = euclidean_distance(h, f)
        assert_result_consistent(r, h, f)
        # SLSQP's D is an upper bound (its weights are feasible) and close to the minimum.
        ref = slsqp_distance(h, f)
        assert r.value <= ref + TOL * size, trial
        assert abs(r.value - ref) <= 1e-6 * size, trial
        # Upper bound: distances between random points of the two hulls.
        a = rng.dirichlet(np.ones(h.shape[0]), 2000) @ h
        b = rng.dirichlet(np.ones(f.shape[0]), 2000) @ f
        assert r.value <= np.linalg.norm(a - b, axis=1).min() + TOL * size
        # Lower bound: the separation along any direction is at most D.
        n = rng.normal(size=(2000, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        sep = np.maximum((f @ n.T).min(axis=0) - (h @ n.T).max(axis=0),
                         (h @ n.T).min(axis=0) - (f @ n.T).max(axis=0))
        assert sep.max() <= r.value + TOL * size


def test_point_to_box_equals_closed_form_in_3d():
    rng = np.random.default_rng(3)
    b = box((0.5, -1.0, 2.0), (0.3, 0.7, 0.2))
    lo, hi = b.min(axis=0), b.max(axis=0)
    for x in rng.normal(size=(50, 3)) * 2:
        expected = np.linalg.norm(x - np.clip(x, lo, hi))
        r = euclidean_distance([x], b)
        assert abs(r.value - expected) <= TOL * scene_size(b, x[None])
        np.testing.assert_allclose(r.obstacle_point, np.clip(x, lo, hi), atol=1e-12 * 4)


@pytest.mark.parametrize("d", [0.0, 2.5, 5.0, 6.5, 8.0])
@pytest.mark.parametrize("unit", [1.0, 1e-3])
def test_paper_figure_1_pair_is_at_the_shift_in_any_unit(d, unit):
    """The Fig. 1 rectangle and triangle moved by -d along X: the triangle's vertex (30 - d, 40)
    faces the rectangle's edge x = 30, so D = d (J gives 0, 1/12, 1/6, 1.05, 2 in mm)."""
    rect = np.array([(30, 20), (30, 50), (60, 50), (60, 20)], float) * unit
    tri = np.array([(10 - d, 30), (20 - d, 70), (30 - d, 40)], float) * unit
    r = euclidean_distance(rect, tri)
    assert abs(r.value - d * unit) <= TOL * 30 * unit
    np.testing.assert_allclose(r.obstacle_point, np.array([30 - d, 40]) * unit, atol=1e-9 * unit)
    np.testing.assert_allclose(r.link_point, np.array([30, 40]) * unit, atol=1e-9 * unit)


# ------------------------------------------------------------------ contact and intersection


@SETTINGS
@given(h=point_sets(3), f=point_sets(3), t=st.floats(0.0, 1.0), place=placements(3))
def test_zero_when_the_hulls_share_a_point(h, f, t, place):
    f = np.vstack([f, (1 - t) * h[0] + t * h[-1]])  # a point of the link's hull
    rot, scale, shift = place
    h, f = (h @ rot.T) * scale + shift, (f @ rot.T) * scale + shift
    r = euclidean_distance(h, f)
    assert r.value <= tolerance(h, f)
    assert_result_consistent(r, h, f)


@pytest.mark.parametrize("p", [2, 3])
def test_zero_on_identical_nested_and_crossing_sets(p):
    cube = box(np.zeros(p), np.ones(p))
    through = np.zeros((2, p))
    through[:, 0] = (-2.0, 2.0)  # a segment right through the cube
    cases = [(cube, cube), (cube, 0.5 * cube), (cube, cube + 1.0), (through, cube),
             (cube[:1], cube)]
    for h, f in cases:
        assert convex_hulls_intersect(h, f)
        assert euclidean_distance(h, f).value <= TOL * scene_size(h, f)
        assert euclidean_distance(f, h).value <= TOL * scene_size(h, f)


# ------------------------------------------------------------------ invariances


@SETTINGS
@given(h=point_sets(3), f=point_sets(3), shift=arrays(np.float64, 3, elements=shifts),
       seed=st.integers(0, 2**31), move=arrays(np.float64, 3, elements=moves))
def test_invariant_under_rotation_and_translation(h, f, shift, seed, move):
    f = f + shift
    base = euclidean_distance(h, f).value
    rot = rotation(seed, 3)
    hm, fm = h @ rot.T + move, f @ rot.T + move
    moved = euclidean_distance(hm, fm).value
    assert abs(moved - base) <= max(tolerance(h, f), tolerance(hm, fm))


@SETTINGS
@given(h=point_sets(2), f=point_sets(2), shift=arrays(np.float64, 2, elements=shifts),
       exponent=st.floats(-6, 6))
def test_proportional_to_the_scale(h, f, shift, exponent):
    f = f + shift
    c = 10.0**exponent
    base = euclidean_distance(h, f).value
    assert abs(euclidean_distance(c * h, c * f).value - c * base) <= c * tolerance(h, f)


def test_symmetric_in_link_and_obstacle():
    rng = np.random.default_rng(5)
    for _ in range(30):
        h, f = rng.normal(size=(4, 3)), rng.normal(size=(5, 3)) + 2.0
        a, b = euclidean_distance(h, f), euclidean_distance(f, h)
        assert abs(a.value - b.value) <= TOL * scene_size(h, f)
        np.testing.assert_allclose(a.link_point, b.obstacle_point, atol=1e-9)


# ------------------------------------------------------------------ all pairs


def arm_scene(q: np.ndarray, p: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """A 4-link planar arm (segments, lifted to z = 0.1 in 3D) and three boxes."""
    theta = np.cumsum(q)
    joints = np.vstack([[0.0, 0.0], np.cumsum(np.c_[np.cos(theta), np.sin(theta)], axis=0)])
    if p == 3:
        joints = np.c_[joints, np.full(len(joints), 0.1)]
    links = [joints[i : i + 2] for i in range(4)]
    centres = [(2.5, 1.0, 0.0), (-1.0, 2.5, 0.2), (0.5, -2.0, 0.0)]
    halves = [(0.3, 0.4, 0.5), (0.5, 0.3, 0.4), (0.4, 0.4, 0.4)]
    return links, [box(c[:p], hh[:p]) for c, hh in zip(centres, halves, strict=True)]


@pytest.mark.parametrize("solver", [None, "qpsolvers:daqp"])
def test_distance_matrix_equals_per_pair_results(solver):
    rng = np.random.default_rng(11)
    links = [rng.normal(size=(s, 3)) for s in (1, 2, 5, 8)]
    obstacles = [rng.normal(size=(k, 3)) + rng.normal(size=3) * 2 for k in (3, 8, 1)]
    m = distance_matrix(links, obstacles, solver=solver)
    assert isinstance(m, DistanceMatrix)
    assert m.values.shape == (4, 3) and m.link_points.shape == m.obstacle_points.shape == (4, 3, 3)
    for i, h in enumerate(links):
        for j, f in enumerate(obstacles):
            r = euclidean_distance(h, f, solver=solver)
            size = scene_size(h, f)
            assert abs(m.values[i, j] - r.value) <= TOL * size
            np.testing.assert_allclose(m.link_points[i, j], r.link_point, atol=1e-9 * size)
            np.testing.assert_allclose(m.obstacle_points[i, j], r.obstacle_point,
                                       atol=1e-9 * size)
            pair = m.pair(i, j)
            assert pair.beta.shape == (h.shape[0],) and pair.mu.shape == (f.shape[0],)
            assert_result_consistent(pair, h, f)
    assert m.value == m.values.min()
    assert m.values[m.argmin] == m.value


@pytest.mark.parametrize("p", [2, 3])
def test_distance_matrix_with_a_workspace_follows_a_moving_arm(p):
    ws = DistanceWorkspace()
    for k in range(60):
        q = np.array([0.3, 0.4, -0.2, 0.5]) + 0.8 * np.sin(0.05 * k * np.array([1, 1.3, 1.7, 2.1]))
        links, obstacles = arm_scene(q, p)
        warm = distance_matrix(links, obstacles, workspace=ws)
        cold = distance_matrix(links, obstacles)
        np.testing.assert_allclose(warm.values, cold.values, rtol=0, atol=TOL * 4)
        if p == 2:
            ref = [[polygon_distance(h, f) for f in obstacles] for h in links]
            np.testing.assert_allclose(warm.values, ref, rtol=0, atol=TOL * 4)


def test_workspace_starts_afresh_when_the_scene_changes_shape():
    ws = DistanceWorkspace()
    links, obstacles = arm_scene(np.array([0.3, 0.4, -0.2, 0.5]), 2)
    first = distance_matrix(links, obstacles, workspace=ws)
    fewer = distance_matrix(links[:2], obstacles[1:], workspace=ws)
    np.testing.assert_allclose(fewer.values, first.values[:2, 1:], atol=TOL * 4)
    again = distance_matrix(links, obstacles, workspace=ws)
    np.testing.assert_allclose(again.values, first.values, atol=TOL * 4)


def test_euclidean_distance_matches_the_qpsolvers_path():
    rng = np.random.default_rng(2)
    for _ in range(10):
        h, f = rng.normal(size=(3, 2)), rng.normal(size=(4, 2)) + rng.normal(size=2) * 2
        a, b = euclidean_distance(h, f), euclidean_distance(h, f, solver="qpsolvers:daqp")
        assert (a.solver, b.solver) == ("daqp", "qpsolvers:daqp")
        assert a.status == b.status == "optimal"
        assert abs(a.value - b.value) <= TOL * scene_size(h, f)


# ------------------------------------------------------------------ bad input


SEG = [[0.0, 0.0], [1.0, 0.0]]
SQUARE = [[2.0, 2.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0]]


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: euclidean_distance([], SQUARE), "h"),
        (lambda: euclidean_distance(SEG, np.empty((0, 2))), "f"),
        (lambda: euclidean_distance([[0.0, np.nan]], SQUARE), "h"),
        (lambda: euclidean_distance(SEG, [[np.inf, 0.0]]), "f"),
        (lambda: euclidean_distance(SEG, [[0.0, 0.0, 0.0]]), "f"),
        (lambda: euclidean_distance([[0.0, 0.0, 0.0, 0.0]], SQUARE), "h"),
        (lambda: euclidean_distance([0.0, 1.0], SQUARE), "h"),
        (lambda: euclidean_distance(SEG, [["a", "b"]]), "f"),
        (lambda: euclidean_distance(SEG, SQUARE, solver="gurobi"), "solver"),
        (lambda: euclidean_distance(SEG, SQUARE, solver="qpsolvers:nosuch"), "solver"),
        (lambda: distance_matrix([], [SQUARE]), "links"),
        (lambda: distance_matrix([SEG], []), "obstacles"),
        (lambda: distance_matrix([SEG, [[0.0, 0.0, 1.0]]], [SQUARE]), "links[1]"),
        (lambda: distance_matrix([SEG], [SQUARE, [[0.0, 0.0, 1.0]]]), "obstacles[1]"),
        (lambda: distance_matrix([np.array(SEG), np.array([[0.0, np.nan]])], [SQUARE]),
         "links[1]"),
        (lambda: distance_matrix([SEG], [np.array(SQUARE), np.array([[1.0, np.inf]])]),
         "obstacles[1]"),
        (lambda: distance_matrix([SEG], [np.empty((0, 2))]), "obstacles[0]"),
        (lambda: distance_matrix(3, [SQUARE]), "links"),
        (lambda: distance_matrix([SEG], None), "obstacles"),
        (lambda: euclidean_distance(SEG, SQUARE, solver=7), "solver"),
        (lambda: distance_matrix([SEG], [SQUARE], solver="qpsolvers:daqp",
                                 workspace=DistanceWorkspace()), "workspace"),
    ],
)
def test_bad_input_raises_input_error_naming_the_argument(call, name):
    with pytest.raises(InputError) as info:
        call()
    assert str(info.value).startswith(f"{name}:")


# ------------------------------------------------------------------ solver failures


class _FakeModel:
    """Stands in for daqp.Model; ``answer(a, q)`` gives (x, flag, lam)."""

    def __init__(self, answer):
        self.answer = answer
        self.settings: dict[str, Any] = {}

    def setup(self, hess, q, a, bu, bl):
        self.a, self.q = a, q.copy()

    def update(self, A=None, f=None):
        if A is not None:
            self.a = A
        if f is not None:
            self.q = f.copy()

    def solve(self):
        x, flag, lam = self.answer(self.a, self.q)
        return x, 0.0, flag, {"lam": lam, "iterations": 1}


def _fake_daqp(answer, cold=None):
    real = distance.daqp

    def solve(hess, q, a, bu, bl, **kwargs):
        if cold is None:
            return real.solve(hess, q, a, bu, bl, **kwargs)
        x, flag, lam = cold(a, q)
        return x, 0.0, flag, {"lam": lam}

    return SimpleNamespace(Model=lambda: _FakeModel(answer), solve=solve)


def _cycling(a, q):
    return np.zeros(a.shape[1]), -2, np.zeros(a.shape[0])


def _wrong_vertex(a, q):
    """Flag 1, but all weight on the first vertex of each set: not the closest pair."""
    lam = np.zeros(a.shape[0])
    lam[0] = 1.0
    lam[np.flatnonzero(a[:, -1] == 1.0)[0]] = 1.0
    x = np.zeros(a.shape[1])
    return x, 1, lam


def _noise_floor(a, q):
    """Flag 4: daqp's "optimal" on its noise floor, here with the wrong-vertex weights."""
    x, _, lam = _wrong_vertex(a, q)
    return x, 4, lam


@SETTINGS
@given(pair=slab_pairs(3), h2=point_sets(2), f2=point_sets(2))
def test_fallback_path_alone_is_exact(pair, h2, f2):
    """With daqp failing every solve, the face enumeration answers, exactly, on its own."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(distance, "daqp", _fake_daqp(_cycling, cold=_cycling))
        mp.setattr(distance, "_CANDIDATES", False)  # every pair through daqp
        h, f, d = pair
        m = distance_matrix([h], [f])
        assert m.fallback.all() and abs(m.values[0, 0] - d) <= tolerance(h, f)
        f2 = f2 + 0.5
        r = euclidean_distance(h2, f2)
        assert abs(r.value - planar_witness(h2, f2)) <= tolerance(h2, f2)
        assert_result_consistent(r, h2, f2)


@pytest.mark.parametrize("answer", [_cycling, _wrong_vertex, _noise_floor])
def test_failing_daqp_falls_back_to_an_exact_cold_solve(monkeypatch, answer):
    h, f = np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[3.0, -1.0], [2.0, 0.5], [4.0, 2.0]])
    monkeypatch.setattr(distance, "daqp", _fake_daqp(answer))
    monkeypatch.setattr(distance, "_CANDIDATES", False)  # every pair through daqp
    m = distance_matrix([h, h + [0.0, 5.0]], [f])
    assert m.fallback.all()
    assert m.pair(0, 0).status == "optimal (fallback)"
    assert abs(m.values[0, 0] - polygon_distance(h, f)) <= TOL * 4


@pytest.mark.parametrize("answer", [_cycling, _noise_floor, _wrong_vertex])
def test_face_enumeration_rescues_a_pair_both_daqp_solves_get_wrong(monkeypatch, answer):
    h, f = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), box((2.5, 0.5, 0.2), (0.5, 0.5, 0.5))
    monkeypatch.setattr(distance, "daqp", _fake_daqp(answer, cold=answer))
    monkeypatch.setattr(distance, "_CANDIDATES", False)  # every pair through daqp
    m = distance_matrix([h], [f])
    assert m.fallback[0, 0] and m.pair(0, 0).status == "optimal (fallback)"
    assert abs(m.values[0, 0] - 1.0) <= TOL * 2  # from (1, 0, 0) to the face x = 2
    np.testing.assert_allclose(m.link_points[0, 0], [1.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(("answer", "status"),
                         [(_cycling, "exitflag -2"), (_noise_floor, "exitflag 4"),
                          (_wrong_vertex, "certificate")])
def test_failing_solver_and_fallback_raise_solver_error_naming_solver_status_and_pair(
        monkeypatch, answer, status):
    h, f = np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[3.0, -1.0], [2.0, 0.5], [4.0, 2.0]])
    monkeypatch.setattr(distance, "daqp", _fake_daqp(answer, cold=answer))
    monkeypatch.setattr(distance, "_CANDIDATES", False)  # every pair through daqp
    monkeypatch.setattr(distance, "_solve_by_faces", lambda h, f: (False, "refused", None))
    with pytest.raises(SolverError) as info:
        distance_matrix([h], [f, h + [0.0, 9.0]])
    err = info.value
    assert err.backend == "daqp" and status in err.status and err.pair == (0, 0)
    assert "fallback failed" in err.status and "faces: refused" in err.status
    assert "link 1, obstacle 1" in str(err)


def test_qpsolvers_not_found_raises_solver_error(monkeypatch):
    import qpsolvers

    monkeypatch.setattr(qpsolvers, "solve_problem",
                        lambda problem, solver, **kw: SimpleNamespace(found=False, x=None, z=None))
    with pytest.raises(SolverError) as info:
        distance_matrix([SEG], [SQUARE, SQUARE], solver="qpsolvers:daqp")
    err = info.value
    assert (err.backend, err.status, err.pair) == ("qpsolvers:daqp", "not found", (0, 0))


def _blurred_solve_problem(monkeypatch, blur):
    """qpsolvers.solve_problem with its row multipliers (the weights) changed by ``blur``."""
    import qpsolvers

    real = qpsolvers.solve_problem

    def blurred(problem, solver, **kw):
        sol = real(problem, solver=solver, **kw)
        return SimpleNamespace(found=True, x=sol.x, z=blur(np.asarray(sol.z).copy()))

    monkeypatch.setattr(qpsolvers, "solve_problem", blurred)


TOUCHING = np.array([[2.0, 0.0], [2.0, 2.0]])  # a segment ending on the square's corner (2, 2)
SLANTED = np.array([[0.5, 1.0], [1.5, 1.5]])  # its end (1.5, 1.5) is closest, to (2, 2)


def test_slightly_inexact_weights_are_polished_to_the_exact_closest_points(monkeypatch):
    """Weights 1e-6 off (what interior-point solvers return at contact) on the right faces are
    moved to the exact closest points of those faces before the certificate."""

    def blur(z):
        z[:2] += (1e-6, -1e-6)
        return z

    _blurred_solve_problem(monkeypatch, blur)
    for link, expected in ((TOUCHING, 0.0), (SLANTED, np.sqrt(0.5))):
        r = euclidean_distance(link, SQUARE, solver="qpsolvers:daqp")
        assert abs(r.value - expected) <= TOL * 2


def test_weights_on_a_wrong_vertex_fail_the_certificate(monkeypatch):
    def blur(z):
        z[:] = 0.0
        z[0] = z[4] = 1.0  # the link's far end (0.5, 1) and the square's far corner (3, 3)
        return z

    _blurred_solve_problem(monkeypatch, blur)
    with pytest.raises(SolverError) as info:
        distance_matrix([SLANTED], [SQUARE], solver="qpsolvers:daqp")
    assert "certificate" in info.value.status and info.value.pair == (0, 0)


@pytest.mark.parametrize("p", [2, 3])
def test_enumerated_candidates_of_a_cold_call_equal_the_daqp_path(monkeypatch, p):
    # Cold calls answer the separated pairs by enumeration (no daqp); the certificate sends
    # the others to daqp. Witness: every pair through daqp, and (2D) the closed form.
    rng = np.random.default_rng(20 + p)
    links = [rng.normal(size=(2, p)) * 3.0 for _ in range(40)]
    obstacles = [rng.normal(size=(p + 1, p)) * 2.0 + rng.uniform(-3, 3, p) for _ in range(3)]
    got = distance_matrix(links, obstacles)
    assert distance._closest_candidates is not None
    monkeypatch.setattr(distance, "_CANDIDATES", False)
    ref = distance_matrix(links, obstacles)
    np.testing.assert_allclose(got.values, ref.values, rtol=0, atol=1e-9)
    apart = ref.values > 1e-6  # closest points are unique there (random sets: no parallels)
    np.testing.assert_allclose(got.link_points[apart], ref.link_points[apart], rtol=0,
                               atol=1e-7)
    meet = ~apart  # any common point: the two points coincide
    np.testing.assert_allclose(got.link_points[meet], got.obstacle_points[meet], atol=1e-9)
    assert (got.values <= 1e-12).any() and (got.values > 0.1).any()  # both kinds were drawn
    if p == 2:
        for i, h in enumerate(links):
            for j, f in enumerate(obstacles):
                assert abs(got.values[i, j] - polygon_distance(h, f)) <= 1e-9
