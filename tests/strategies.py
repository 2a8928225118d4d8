"""Hypothesis strategies for convex point sets in 2D and 3D, and the independent oracles.

Strategies build the cases the issue names on purpose: general sets, collinear sets, sets with
duplicated vertices, single points, flat (coplanar) sets in 3D; pairs that clearly intersect
(a shared point, a shared vertex, one set nested in the other's hull) and pairs that are clearly
separated (a plane with a stated margin between them). Margins are constructed, never sampled,
so that no example lands in the band where "touching" is a matter of rounding.

The oracles use numpy and scipy only (linprog on LPs that are not planner's, an exact
enumeration of supports for the Euclidean distance) and never call planner, so they can witness
its answers.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.typing import NDArray
from scipy.optimize import linprog

Array = NDArray[np.float64]

KINDS_2D = ("general", "general", "collinear", "duplicated", "point")
KINDS_3D = (*KINDS_2D, "flat")

unit_floats = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def grid(x: Array) -> Array:
    """Coordinates rounded to multiples of 2^-20 (~1e-6): hypothesis otherwise likes 1e-300,
    which turns a scene into one of extent 1e-300 around the origin, not a geometric case."""
    return np.round(np.asarray(x) * 2.0**20) / 2.0**20


def grid_arrays(shape, lo: float, hi: float) -> st.SearchStrategy[Array]:
    """Arrays of floats in [lo, hi] on the 2^-20 grid (offsets, shifts, velocities)."""
    return arrays(np.float64, shape, elements=st.floats(lo, hi)).map(grid)


@st.composite
def unit_vectors(draw: st.DrawFn, p: int) -> Array:
    """A unit vector in R^p (drawn away from 0 so that normalising is exact enough)."""
    v = draw(arrays(np.float64, p, elements=unit_floats).filter(lambda v: np.linalg.norm(v) > 0.1))
    return v / np.linalg.norm(v)


@st.composite
def point_sets(
    draw: st.DrawFn, p: int, min_size: int = 1, max_size: int = 6, kind: str | None = None
) -> Array:
    """An (s, p) vertex set with coordinates in [-1, 1], of a drawn or given kind."""
    kind = draw(st.sampled_from(KINDS_3D if p == 3 else KINDS_2D)) if kind is None else kind
    if kind == "point":
        return grid(draw(arrays(np.float64, (1, p), elements=unit_floats)))
    n = draw(st.integers(max(min_size, 2), max(max_size, 2)))
    base = grid(draw(arrays(np.float64, (n, p), elements=unit_floats)))
    if kind == "collinear":  # points on one segment, in any order (inner ones are redundant)
        t = draw(grid_arrays(n, 0.0, 1.0))
        return base[0] + t[:, None] * (base[1] - base[0])
    if kind == "duplicated":  # some vertices listed more than once, not necessarily adjacent
        idx = draw(st.lists(st.integers(0, n - 1), min_size=n, max_size=2 * n))
        return np.vstack([base, base[idx]])
    if kind == "flat":  # coplanar in 3D, in a drawn plane through a drawn point
        u = draw(unit_vectors(3))
        return base - np.outer(base @ u - float(base[0] @ u), u)
    return base


@st.composite
def similarity(draw: st.DrawFn, p: int, max_scale: float = 20.0, max_offset: float = 30.0):
    """(c, o): a scene transform x -> c x + o applied to both sets of a pair."""
    c = draw(st.floats(0.5, max_scale))
    o = draw(grid_arrays(p, -max_offset, max_offset))
    return c, o


@st.composite
def convex_weights(draw: st.DrawFn, n: int, rows: int = 1) -> Array:
    """(rows, n) nonnegative weights summing to one per row (some rows sparse, some dense)."""
    w = draw(arrays(np.float64, (rows, n), elements=st.floats(0.0, 1.0)))
    w[np.arange(rows), draw(arrays(np.int64, rows, elements=st.integers(0, n - 1)))] += 0.1
    return w / w.sum(axis=1, keepdims=True)


@dataclass(frozen=True)
class Pair:
    """Two vertex sets with how they were built: intersecting by construction or separated by at
    least ``margin`` along the unit ``axis`` (then their Euclidean distance is >= margin)."""

    a: Array
    b: Array
    how: str
    margin: float = 0.0
    axis: Array | None = None

    @property
    def size(self) -> float:
        """Scene size: the largest coordinate magnitude, at least 1."""
        return max(1.0, float(np.abs(np.vstack([self.a, self.b])).max()))


@st.composite
def intersecting_pairs(draw: st.DrawFn, p: int, how: str | None = None) -> Pair:
    """A pair whose hulls share a point by construction.

    shared point: b is moved so that a convex combination of b lands on one of a; touching: b is
    moved so that one of its vertices *is* a vertex of a (copied, so exactly equal); nested: b is
    made of convex combinations of a, so conv(b) lies inside conv(a).
    """
    how = draw(st.sampled_from(("shared point", "touching", "nested"))) if how is None else how
    a = draw(point_sets(p))
    b = draw(point_sets(p))
    if how == "shared point":
        x = draw(convex_weights(a.shape[0]))[0] @ a
        y = draw(convex_weights(b.shape[0]))[0] @ b
        b = b + (x - y)
    elif how == "touching":
        i = draw(st.integers(0, a.shape[0] - 1))
        j = draw(st.integers(0, b.shape[0] - 1))
        b = b + (a[i] - b[j])
        b[j] = a[i]
    else:
        b = draw(convex_weights(a.shape[0], rows=draw(st.integers(1, 6)))) @ a
    c, o = draw(similarity(p))
    a, b = c * a + o, c * b + o
    if how == "touching":
        b[j] = a[i]  # keep the shared vertex bit-exact after the transform
    order = draw(st.booleans())
    return Pair(b, a, how) if order else Pair(a, b, how)


@st.composite
def separated_pairs(draw: st.DrawFn, p: int, min_margin: float = 0.05) -> Pair:
    """A pair with min(b . u) - max(a . u) = margin >= min_margin * c along a unit u.

    b is moved along u to that gap and by a drawn offset orthogonal to u (which keeps the gap).
    The margin is at least 2.5% of the sets' unit extent, far from the 1e-9 touching band.
    """
    a = draw(point_sets(p))
    b = draw(point_sets(p))
    u = draw(unit_vectors(p))
    margin = draw(st.floats(min_margin, 2.0))
    lateral = draw(grid_arrays(p, -2.0, 2.0))
    lateral = lateral - (lateral @ u) * u
    b = b + (float((a @ u).max() - (b @ u).min()) + margin) * u + lateral
    c, o = draw(similarity(p))
    a, b = c * a + o, c * b + o
    gap = float((b @ u).min() - (a @ u).max())  # recomputed after rounding of the transform
    return Pair(a, b, "separated", gap, u)


def pairs(p: int) -> st.SearchStrategy[Pair]:
    """Any constructed pair, intersecting or separated."""
    return st.one_of(intersecting_pairs(p), separated_pairs(p))


@st.composite
def far_pairs(draw: st.DrawFn, p: int) -> Pair:
    """Small sets (size 0.01 .. 1) far from the origin (offset ~ 1000): a 1 mm part at 1 m.

    Nearby or overlapping on purpose (random gaps of the order of the sets' size): the paper
    form's LP is badly conditioned there (J jumps between ~0 and 2 over tiny changes).
    """
    a = draw(point_sets(p, kind="general"))
    b = draw(point_sets(p, kind="general"))
    gap = draw(grid_arrays(p, -3.0, 3.0))
    size = draw(st.sampled_from((0.01, 0.1, 1.0)))
    centre = draw(grid_arrays(p, -1000.0, 1000.0))
    return Pair(centre + size * a, centre + size * (b + gap), "far")


# --------------------------------------------------------------------------- oracles


def hull_residual(x: Array, vertices: Array) -> float:
    """min over convex weights lam of |vertices^T lam - x|_inf: 0 iff x lies in conv(vertices).

    An LP over (lam, t) solved by scipy's linprog (not planner's LP).
    """
    n, p = vertices.shape
    c = np.r_[np.zeros(n), 1.0]
    a_ub = np.block([[vertices.T, -np.ones((p, 1))], [-vertices.T, -np.ones((p, 1))]])
    b_ub = np.r_[x, -x]
    a_eq = np.r_[np.ones(n), 0.0][None]
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[1.0], bounds=(0, None),
                  method="highs")
    assert res.status == 0, res.message
    return float(res.fun)


def hull_linf_distance(a: Array, b: Array) -> float:
    """min |x - y|_inf over x in conv(a), y in conv(b): 0 iff the hulls meet. An LP (scipy)."""
    s, p = a.shape
    k = b.shape[0]
    c = np.r_[np.zeros(s + k), 1.0]
    diff = np.hstack([a.T, -b.T])
    a_ub = np.block([[diff, -np.ones((p, 1))], [-diff, -np.ones((p, 1))]])
    a_eq = np.zeros((2, s + k + 1))
    a_eq[0, :s] = 1.0
    a_eq[1, s : s + k] = 1.0
    res = linprog(c, A_ub=a_ub, b_ub=np.zeros(2 * p), A_eq=a_eq, b_eq=[1.0, 1.0],
                  bounds=(0, None), method="highs")
    assert res.status == 0, res.message
    return float(res.fun)


def euclidean_distance_bracket(a: Array, b: Array) -> tuple[float, float]:
    """(lower, upper) bounds on the Euclidean distance D between conv(a) and conv(b).

    Exact by enumeration, so it takes the same few milliseconds on every example (an
    iterative QP solver, SLSQP, took minutes on two touching 3D segments with scipy 1.17).
    The closest pair x = a^T lam, y = b^T mu can be taken at a vertex of the optimal face of
    the weights polytope: a basic solution, with at most p + 2 positive weights (p + 1 when
    D > 0: then they all sit on the two supporting planes) whose columns (a_i, 1, 0),
    (-b_j, 0, 1) are linearly independent. On such a support the closest points of the two
    affine hulls are unique, and they are the closest points of the hulls. So every pair of
    supports (sigma from a, tau from b, |sigma| + |tau| <= p + 2) gets a least-squares solve
    for the closest points of its affine hulls; the candidates whose weights are nonnegative
    are feasible pairs, and D is the least of their distances.

    upper: |x - y| at the best candidate's weights (clipped at 0 and renormalised, so it is a
    feasible pair whatever rounding did). lower: the gap min(b . u) - max(a . u) along
    u = (y - x) / |y - x| (any unit u bounds D from below). Both are rigorous; the bracket is
    tight to rounding (~1e-15 of the scene's size) because the enumeration is exact.
    """
    a, b = np.unique(np.asarray(a, float), axis=0), np.unique(np.asarray(b, float), axis=0)
    s, k, p = a.shape[0], b.shape[0], a.shape[1]
    if s > 8 or k > 8:
        raise ValueError(f"euclidean_distance_bracket enumerates supports: at most 8 distinct "
                         f"vertices a set (its cost grows as C(s, p)); got {s} and {k}")
    scale = max(1.0, float(np.abs(np.vstack([a, b])).max()))
    a0, b0 = a / scale, b / scale
    best = np.inf, 0.0
    for i in range(1, p + 2):
        for j in range(1, p + 3 - i):
            sig = np.array(list(combinations(range(s), i)), dtype=int).reshape(-1, i)
            tau = np.array(list(combinations(range(k), j)), dtype=int).reshape(-1, j)
            if not sig.size or not tau.size:
                continue
            si, ti = np.repeat(sig, len(tau), axis=0), np.tile(tau, (len(sig), 1))
            weights = _support_weights(a0[si], b0[ti])
            for w, ss, tt in zip(weights, si, ti, strict=True):
                if w.min() < -1e-9:
                    continue
                lam, mu = np.zeros(s), np.zeros(k)
                lam[ss], mu[tt] = np.clip(w[:i], 0.0, None), np.clip(w[i:], 0.0, None)
                best = _tighter(best, a, b, s, np.r_[lam, mu])
    return best[1], best[0]


def _support_weights(sa: Array, sb: Array) -> Array:
    """Weights (lam, mu) of the closest points of aff(sa) and aff(sb), for a stack of supports
    sa (N, i, p), sb (N, j, p): x = sa_0 + sum alpha_r (sa_r - sa_0), likewise y, and
    (alpha, beta) the least-squares solution of [da, -db] (alpha, beta) = sb_0 - sa_0. The
    directions are normalised first, so that a short edge is as well posed as a long one; an
    affinely dependent support gets the pseudo-inverse's point (a smaller support spans the
    same hulls).
    """
    i = sa.shape[1]
    g = np.concatenate([sa[:, 1:] - sa[:, :1], -(sb[:, 1:] - sb[:, :1])], axis=1)  # (N, m, p)
    norms = np.linalg.norm(g, axis=2, keepdims=True)
    norms[norms == 0.0] = 1.0
    r = (sb[:, 0] - sa[:, 0])[..., None]  # (N, p, 1)
    c = (np.linalg.pinv((g / norms).transpose(0, 2, 1), rcond=1e-13) @ r)[..., 0] / norms[..., 0]
    alpha, beta = c[:, : i - 1], c[:, i - 1 :]
    return np.concatenate([1.0 - alpha.sum(1, keepdims=True), alpha,
                           1.0 - beta.sum(1, keepdims=True), beta], axis=1)


def _tighter(best, a, b, s, v):
    """The tighter of ``best`` (upper, lower) and the bracket from the weights v."""
    if v[:s].sum() <= 0 or v[s:].sum() <= 0:
        return best
    x, y = v[:s] @ a / v[:s].sum(), v[s:] @ b / v[s:].sum()
    upper = float(np.linalg.norm(x - y))
    lower = 0.0
    if upper > 0.0:
        u = (y - x) / upper
        lower = max(0.0, float((b @ u).min() - (a @ u).max()))
    return min(best[0], upper), max(best[1], lower)


@st.composite
def rotations(draw: st.DrawFn) -> Array:
    """A 3x3 rotation matrix, from a drawn unit quaternion."""
    q = draw(arrays(np.float64, 4, elements=unit_floats).filter(lambda q: np.linalg.norm(q) > 0.1))
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
