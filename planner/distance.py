"""Euclidean distance D_ij between a link and an obstacle, with the two closest points (eq. 23).

For a link H_i = conv(h) and an obstacle F_j = conv(f) (eq. 13-15), h (s, p) and f (k, p),
p = 2 or 3, the paper's Cartesian distance (eq. 23) is::

    D_ij = min |h - f|  over h in H_i, f in F_j
         = min |sum_s beta_s h_s - sum_k mu_k f_k|  s.t.  sum beta = sum mu = 1, beta, mu >= 0,

the QP ``min 1/2 |H^T beta - F^T mu|^2`` over the convex-combination weights of eq. 14-15. All
points are in one Cartesian frame (any); D has the unit of the input coordinates, the closest
points are in the input frame, D is 0 exactly when the hulls meet, and it is invariant under
translations and rotations and proportional to the length unit (unlike J, describing.py).

Formulation. The weights QP has a Hessian M^T M, M = [H^T, -F^T], of rank <= p, and its
objective is D^2 / 2: a solver that stops at an objective tolerance eps leaves up to
sqrt(2 eps) in D at contact. Solved through ``qpsolvers.solve_problem`` on the weights (centred
and scaled, tight tolerances), measured against :func:`planner.geometry.polygon_distance` on 450
random planar pairs (max |D - D_ref| / L, L = scene size, over 150 separated / 150 touching /
150 intersecting pairs; median time a pair)::

    daqp (eps_prox)    2.0e-10 / 2.6e-4 / 2.1e-4, 1 not found          60 us
    proxqp (1e-12)     2.9e-10 / 7.2e-9 / 5.7e-10                     150 us
    clarabel (1e-12)   1.0e-11 / 9.8e-7 / 8.7e-7, 9 not found         760 us
    highs (1e-12)      1.2e-7 / 8.2e-6 / 2.6e-5, 4 time-outs          870 us
    osqp               default tolerances 2.3e-2; at 1e-12, 181 of 450 not found

None is exact at contact, and proximal-point iterations on the weights converge slowly there
(the curvature along the touching faces is ~0). This module solves instead the Lagrange dual
of that QP, in the p + 2 variables z = (w, lam_a, lam_b)::

    min 1/2 |w|^2 - lam_a - lam_b  s.t.  -h_s . w + lam_a <= 0,  f_k . w + lam_b <= 0,

whose multipliers are beta and mu (the weights come with the solution) and whose optimum
w = sum beta h - sum mu f is the closest-point difference, with Hessian I in w, so that an
active-set solver lands on the exact faces. lam is free and enters linearly: it gets a proximal
term ``reg/2 |lam - c|^2`` and the QP is re-solved, warm (one active-set iteration), with c
moved to the last lam until sum beta = sum mu = 1 to 1e-12 (the KKT residual is exactly
reg |lam - c|): proximal-point iterations, converging by a factor ~reg a solve, one solve when
the hulls meet (lam = 0 = c), about four from cold otherwise, two or three warm. Coordinates
are centred on each pair's bounding box and divided by its half-width L, so rows are O(1).
reg = 1e-3 (conditioned units) is measured: on 8000 near-contact pairs (gaps 1e-11..1e-3 of L,
faces parallel, vertices on the contact planes) daqp needed the fallback below for 17 pairs at
reg = 1e-5, 3 at 1e-4, none at 1e-3 or 1e-2 (1e-2 costs ~20 % more time).

Solvers, all on that dual with the same loop, polish and certificate, measured on 800 random
pairs (2D and 3D; separated, touching, intersecting, degenerate: duplicated, collinear,
identical sets, single points; 200 pairs for highs and osqp); "failed" = SolverError (not found,
or the certificate below rejected the answer); error = max |D - polygon_distance| / L in 2D::

    daqp, direct        0 failed,              error 8e-14          default (fast path)
    qpsolvers "daqp"    0 failed,              error 2e-14          ~170 us a pair
    qpsolvers "proxqp"  2 of 800 not found,    error 5e-10          ~330 us
    qpsolvers "clarabel" 232 of 800 rejected (touching, intersecting: ~1e-6 off)  ~1100 us
    qpsolvers "highs"   11 of 200 failed                            ~1200 us
    qpsolvers "osqp"    61 of 200 not found                         ~2000 us

The default, ``"daqp"``, calls daqp directly through reusable ``daqp.Model`` workspaces, all
pairs of a :func:`distance_matrix` call from one vectorised data build: that is the fast path.
Without a workspace (cold calls: batches of configurations, a clearance map) the pairs that
are apart are first answered by an enumeration of small face pairs vectorised over all pairs
(:func:`_closest_candidates`, up to 64 face pairs a pair: segments and boxes), certified the
same way; daqp runs only on the pairs it leaves (those that meet, larger sets). Measured on
12000 segment-box pairs of random Fig. 4 configurations: 0.16 s instead of 0.47 s.
``"qpsolvers:<name>"`` solves the same dual through ``qpsolvers.solve_problem``, the uniform API,
with any installed solver. Larger default-path scans: 8000 random pairs (as above) and 64000
pairs in batched calls, none needed the fallback, max 2D error 1.2e-11 / 3e-13; 16000
near-contact pairs against their constructed distance, 2 fallbacks, every answer within
1e-9 L + 1e-14 |x|_max (the rounding of the input itself).

Certificate. With lp = sum beta h, op = sum mu f (weights clipped at 0 and normalised, so both
points lie in their hulls) and a unit n, every point of H_i lies on one side of the slab
between the planes n.x = max_s n.h_s and n.x = min_k n.f_k and every point of F_j on the other,
so ``lower = min_k n.f_k - max_s n.h_s <= D_ij <= |op - lp|``. An answer is accepted when
``|op - lp| - max(lower, 0) <= 1e-9 L``, which certifies D to 1e-9 of the pair's size whatever
produced it. n = (op - lp) / |op - lp| first; for a pair that fails, (1) the weights are
polished: moved, least-squares, to the exact closest points of the faces they support (near
contact daqp's multipliers are off by up to ~1e-7; D itself only to second order); (2) n is
cleaned of the rounding of a short op - lp by projecting it off the touching faces. A default
path pair that still fails is solved again: cold, with reg = 0.1; then exactly, by enumerating
vertex subsets (:func:`_solve_by_faces`, for pairs where daqp's active set goes wrong: nearly
coincident vertices, exit flags -2 and 4). If that fails too, or for an explicit
``"qpsolvers:<name>"``, :class:`~planner.errors.SolverError` names the solver, the status and
the pair.

Timing (2-core x86, Python 3.11, daqp 0.11, numpy 2.4): :func:`distance_matrix` on 4 segment
links x 3 boxes, a 4-link arm moving 3000 control steps (median of the per-call wall time,
first 100 calls dropped, divided by the 12 pairs): 3D boxes (8 vertices) 18 us a pair with a
:class:`DistanceWorkspace`, 22.5 us without; planar boxes (4 vertices) 17.5 / 21.5 us. About a
third of it is daqp (~2 us a warm solve); the rest is Python and numpy. The qpsolvers path
costs ~170 us a pair with daqp.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import daqp
import numpy as np
from numpy.typing import NDArray

from planner._pairs import PairwiseMinimum
from planner.errors import InputError, SolverError
from planner.geometry import as_points

__all__ = [
    "BACKENDS",
    "DEFAULT_SOLVER",
    "DistanceMatrix",
    "DistanceResult",
    "DistanceWorkspace",
    "distance_matrix",
    "dual_qp",
    "euclidean_distance",
]

DEFAULT_SOLVER = "daqp"
_INF = 1e30  # daqp's infinity
_REG = 1e-3  # proximal weight on lam (conditioned units); see the module notes for the choice
_SUM_TOL = 1e-12  # stop the proximal loop when |sum beta - 1|, |sum mu - 1| <= this
_MAX_PROX = 8  # proximal solves at most
_GAP_TOL = 1e-9  # certificate: upper - lower bound on D, relative to the pair's size L
_WEIGHT_TOL = 1e-12  # a hull whose multipliers sum below this has no closest point: failure
_DAQP = {"primal_tol": 1e-12}  # daqp's default 1e-6 leaves visibly infeasible faces
# daqp exit flags: 1 optimal; 4 "optimal" found on its noise floor, violating a constraint by
# more than primal_tol (measured: a touching pair answered 1.1e-5 of its size): a failure here.
_FALLBACK_REG = 1e-1
_FALLBACK_PROX = 40


@dataclass(frozen=True)
class DistanceResult:
    """D_ij of one link-obstacle pair and its closest points (eq. 23), in the input's frame.

    Attributes:
        value: D_ij, in the unit of the input coordinates; 0 (to 1e-9 of the scene size) when
            the hulls meet.
        beta: (s,) weights of the link vertices (eq. 14): beta >= 0, sum beta = 1.
        mu: (k,) weights of the obstacle vertices (eq. 15): mu >= 0, sum mu = 1.
        link_point: sum beta_s h_s, the point of the link closest to the obstacle (p,).
        obstacle_point: sum mu_k f_k, the point of the obstacle closest to the link (p,).
        solver: name of the back-end that produced the answer.
        status: ``"optimal"`` (certified), or ``"optimal (fallback)"`` when the default path
            had to solve the pair again.
    """

    value: float
    beta: NDArray[np.float64]
    mu: NDArray[np.float64]
    link_point: NDArray[np.float64]
    obstacle_point: NDArray[np.float64]
    solver: str
    status: str


@dataclass(frozen=True)
class DistanceMatrix(PairwiseMinimum):
    """D_ij for every link i and obstacle j (eq. 23), with closest points, in the input's frame.

    Attributes:
        values: (n, K) D_ij, in the input's length unit.
        link_points: (n, K, p) closest point on link i to obstacle j.
        obstacle_points: (n, K, p) closest point on obstacle j to link i.
        beta: (n, K, s_max) link weights; entries past link i's vertex count are 0.
        mu: (n, K, k_max) obstacle weights, likewise.
        fallback: (n, K) True where the default path re-solved the pair (see module notes).
        sizes: (vertex counts of the links, vertex counts of the obstacles).
        solver: the back-end's name.
    """

    values: NDArray[np.float64]
    link_points: NDArray[np.float64]
    obstacle_points: NDArray[np.float64]
    beta: NDArray[np.float64]
    mu: NDArray[np.float64]
    fallback: NDArray[np.bool_]
    sizes: tuple[tuple[int, ...], tuple[int, ...]]
    solver: str

    def pair(self, i: int, j: int) -> DistanceResult:
        """The :class:`DistanceResult` of link i against obstacle j."""
        s, k = self.sizes[0][i], self.sizes[1][j]
        fb = bool(self.fallback[i, j])
        return DistanceResult(
            value=float(self.values[i, j]), beta=self.beta[i, j, :s].copy(),
            mu=self.mu[i, j, :k].copy(), link_point=self.link_points[i, j].copy(),
            obstacle_point=self.obstacle_points[i, j].copy(), solver=self.solver,
            status="optimal (fallback)" if fb else "optimal",
        )


# --------------------------------------------------------------------------- QP data


def dual_qp(
    h: NDArray[np.float64], f: NDArray[np.float64], reg: float = _REG
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(P, q, G) of the dual QP ``min 1/2 z'Pz + q'z s.t. G z <= 0``, z = (w, lam_a, lam_b).

    Rows: -h_s . w + lam_a <= 0 (multiplier beta_s), then f_k . w + lam_b <= 0 (mu_k). P is
    diag(1, .., 1, reg, reg); q = (0, .., 0, -1, -1) with the proximal centre at lam = 0.
    """
    s, p = h.shape
    k = f.shape[0]
    g = np.zeros((s + k, p + 2))
    g[:s, :p] = -h
    g[:s, p] = 1.0
    g[s:, :p] = f
    g[s:, p + 1] = 1.0
    return np.diag(np.r_[np.ones(p), reg, reg]), np.r_[np.zeros(p), -1.0, -1.0], g


def _conditioning(
    hp: NDArray[np.float64], fp: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-pair centre (n, K, p) and size L (n, K): h' = (h - c) / L lies in [-1, 1]^p.

    c is the centre of the pair's joint bounding box and L its largest half-width (1 where every
    point coincides). D, the weights and the closest points do not depend on the choice.
    """
    hi = np.maximum(hp.max(axis=1)[:, None], fp.max(axis=1)[None])
    lo = np.minimum(hp.min(axis=1)[:, None], fp.min(axis=1)[None])
    size = 0.5 * (hi - lo).max(axis=2)
    return 0.5 * (hi + lo), np.where(size == 0.0, 1.0, size)


# --------------------------------------------------------------------------- back-ends


@dataclass
class DistanceWorkspace:
    """Reusable daqp workspaces for repeated :func:`distance_matrix` calls on one scene shape.

    Each pair keeps its ``daqp.Model`` and its last two lam, so the next call starts from the
    last active set and a proximal centre extrapolated from them (a control loop's next QP
    differs little from the last): about two warm solves a pair instead of four cold ones. A
    workspace carries state: give each loop or thread its own.
    """

    _models: dict[tuple[int, int], Any] = field(default_factory=dict, repr=False)
    _centres: dict[tuple[int, int], tuple[float, float, float, float]] = field(
        default_factory=dict, repr=False)
    _key: tuple[Any, ...] | None = field(default=None, repr=False)

    def _reset(self, key: tuple[Any, ...]) -> None:
        if self._key != key:
            self._models.clear()
            self._centres.clear()
            self._key = key


def _prox_loop(
    solve_once: Callable[[NDArray[np.float64]], tuple[bool, str, Any, Any]], p: int,
    centre: NDArray[np.float64], reg: float, max_solves: int,
) -> tuple[bool, str, Any, NDArray[np.float64]]:
    """Proximal-point iterations on lam; ``solve_once(q) -> (ok, status, x, lam_rows)``."""
    q = np.zeros(p + 2)
    c = centre.copy()
    for _ in range(max_solves):
        q[p:] = -1.0 - reg * c
        ok, status, x, rows = solve_once(q)
        if not ok:
            return False, status, None, c
        # KKT: sum beta = 1 - reg (lam_a - c_a); stop once that is 1 to _SUM_TOL.
        done = reg * float(np.abs(x[p:] - c).max()) <= _SUM_TOL
        c = x[p:].copy()
        if done:
            break
    return True, "optimal", rows, c


def _solve_daqp_pairs(
    hc: NDArray[np.float64], fc: NDArray[np.float64], sizes: tuple[tuple[int, ...], ...],
    workspace: DistanceWorkspace | None, todo: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.float64], dict[tuple[int, int], str]]:
    """Direct daqp on every pair (or the pairs ``todo``, (n, K)); multiplier rows
    (n, K, s_max + k_max) and failures.

    One ``daqp.Model`` per pair (kept in ``workspace``) or, without one, per vertex-count shape
    (set up once, then updated pair by pair). The proximal loop of :func:`_prox_loop` is inlined:
    this is the control loop's hot path.
    """
    n, nk, s_max, p = hc.shape
    k_max = fc.shape[2]
    g = np.zeros((n, nk, s_max + k_max, p + 2))
    g[:, :, :s_max, :p] = -hc
    g[:, :, :s_max, p] = 1.0
    g[:, :, s_max:, :p] = fc
    g[:, :, s_max:, p + 1] = 1.0
    hess = np.diag(np.concatenate([np.ones(p), [_REG, _REG]]))
    rows = np.zeros((n, nk, s_max + k_max))
    failed: dict[tuple[int, int], str] = {}
    models = workspace._models if workspace is not None else {}
    centres = workspace._centres if workspace is not None else {}
    q = np.zeros(p + 2)
    full = all(si == s_max for si in sizes[0]) and all(kj == k_max for kj in sizes[1])
    for i in range(n):
        si = sizes[0][i]
        for j in range(nk):
            if todo is not None and not todo[i, j]:
                continue
            kj = sizes[1][j]
            a = g[i, j] if full else np.concatenate([g[i, j, :si], g[i, j, s_max : s_max + kj]])
            # The proximal centre: lam of the last call, extrapolated through the one before
            # (a moving arm's lam drifts smoothly), or 0, where a pair in contact has it.
            ca, cb, ca0, cb0 = centres.get((i, j), (0.0, 0.0, 0.0, 0.0))
            ca, cb = 2.0 * ca - ca0, 2.0 * cb - cb0
            q[p] = -1.0 - _REG * ca
            q[p + 1] = -1.0 - _REG * cb
            key = (i, j) if workspace is not None else (si, kj)
            model = models.get(key)
            if model is None:
                model = daqp.Model()
                model.settings = {**model.settings, **_DAQP}
                model.setup(hess, q, a, np.zeros(si + kj), np.full(si + kj, -_INF))
                models[key] = model
            else:
                model.update(A=a, f=q)
            last_step = 0.0
            for solve in range(_MAX_PROX):
                if solve:
                    q[p] = -1.0 - _REG * ca
                    q[p + 1] = -1.0 - _REG * cb
                    model.update(f=q)
                x, _, flag, info = model.solve()
                if flag != 1:  # 4: "optimal" on daqp's noise floor, measured wrong
                    break
                la, lb = float(x[p]), float(x[p + 1])
                # KKT: sum beta = 1 - reg (lam_a - c_a), likewise mu: stop once both are 1.
                step = max(abs(la - ca), abs(lb - cb))
                if _REG * step <= _SUM_TOL:
                    ca, cb = la, lb
                    break
                # The steps shrink by a factor rho ~ reg a solve: jump to the limit (Aitken).
                rho = step / last_step if solve else 0.0
                jump = rho / (1.0 - rho) if rho < 0.5 else 0.0
                ca, cb, last_step = la + jump * (la - ca), lb + jump * (lb - cb), step
            if flag != 1:  # the certificate rejects the pair; start it afresh next time
                failed[(i, j)] = f"exitflag {flag}"
                models.pop(key, None)
                centres.pop((i, j), None)
                continue
            if workspace is not None:
                previous = centres.get((i, j))
                centres[(i, j)] = (ca, cb, *(previous[:2] if previous else (ca, cb)))
            lam = info["lam"]
            if full:
                rows[i, j] = lam
            else:
                rows[i, j, :si] = lam[:si]
                rows[i, j, s_max : s_max + kj] = lam[si:]
    return rows, failed


_CANDIDATE_COMBOS = 64  # vertex-subset pairs per pair at most for the enumerated candidates
_CANDIDATES = True  # False: every cold pair by daqp (as a workspace's are)


def _closest_candidates(hc: NDArray[np.float64], fc: NDArray[np.float64],
                        sizes: tuple[tuple[int, ...], ...]) -> NDArray[np.float64] | None:
    """Weights (n, K, s_max + k_max) of every pair's closest points if the hulls are apart,
    by enumeration, vectorised over the pairs; None where the sets are too large for it.

    When D > 0 the closest points lie on faces of the two hulls spanned by at most p + 1
    vertices in all (vertex-vertex, vertex-edge, edge-edge, vertex-triangle), and on such a
    pair of faces they solve a least-squares problem in at most p - 1 unknowns, written out
    here (Cramer's rule). The pair of faces with the smallest distance among those whose
    weights are non-negative gives the closest points; where the hulls meet it does not
    (D = 0 needs p + 2 vertices), and the separating-plane certificate, which judges every
    answer, refuses it: those pairs go to daqp. Measured on the clearance map (segment
    links, boxes): this answers the pairs apart, 80-90 %, with no Python per pair.
    """
    n, nk, s_max, p = hc.shape
    k_max = fc.shape[2]
    subsets = [(a, b) for a in range(1, min(s_max, p) + 1) for b in range(1, min(k_max, p) + 1)
               if a + b <= p + 1 and a + b - 2 <= 2]
    # Counted before any is built: a 256-vertex hull has 2.8 million vertex triples, and
    # listing them took 0.8 s a call (measured) only to be refused here.
    if sum(math.comb(s_max, a) * math.comb(k_max, b) for a, b in subsets) > _CANDIDATE_COMBOS:
        return None
    combos = [(np.array(list(itertools.combinations(range(s_max), a))),
               np.array(list(itertools.combinations(range(k_max), b)))) for a, b in subsets]
    best = np.full((n, nk), np.inf)
    rows = np.zeros((n, nk, s_max + k_max))
    for (a, b), (ia, ib) in zip(subsets, combos, strict=True):
        ha = hc[:, :, ia]  # (n, K, na, a, p)
        fb = fc[:, :, ib]  # (n, K, nb, b, p)
        r0 = ha[:, :, :, None, 0] - fb[:, :, None, :, 0]  # (n, K, na, nb, p)
        cols = [np.broadcast_to((ha[:, :, :, t] - ha[:, :, :, 0])[:, :, :, None], r0.shape)
                for t in range(1, a)]
        cols += [np.broadcast_to(-(fb[:, :, :, t] - fb[:, :, :, 0])[:, :, None], r0.shape)
                 for t in range(1, b)]
        q = len(cols)
        with np.errstate(divide="ignore", invalid="ignore"):
            if q == 0:
                x = np.zeros((*r0.shape[:-1], 0))
            elif q == 1:
                m = cols[0]
                x = (-(m * r0).sum(-1) / (m * m).sum(-1))[..., None]
            else:
                m1, m2 = cols
                g11, g12, g22 = (m1 * m1).sum(-1), (m1 * m2).sum(-1), (m2 * m2).sum(-1)
                b1, b2 = -(m1 * r0).sum(-1), -(m2 * r0).sum(-1)
                det = g11 * g22 - g12 * g12
                ok_det = det > 1e-14 * np.maximum(g11 * g22, 1e-300)
                det = np.where(ok_det, det, np.nan)
                x = np.stack([(b1 * g22 - b2 * g12) / det, (g11 * b2 - g12 * b1) / det], -1)
            diff = r0 + sum((x[..., t : t + 1] * cols[t] for t in range(q)), np.zeros_like(r0))
            wa = np.concatenate([1.0 - x[..., : a - 1].sum(-1, keepdims=True), x[..., : a - 1]],
                                -1)
            wb = np.concatenate([1.0 - x[..., a - 1 :].sum(-1, keepdims=True), x[..., a - 1 :]],
                                -1)
            ok = (wa >= -1e-12).all(-1) & (wb >= -1e-12).all(-1) & np.isfinite(x).all(-1)
            dist = np.where(ok, np.sqrt((diff * diff).sum(-1)), np.inf)  # (n, K, na, nb)
        flat = dist.reshape(n, nk, -1)
        pick = flat.argmin(axis=2)
        value = np.take_along_axis(flat, pick[..., None], 2)[..., 0]
        better = value < best
        if not better.any():
            continue
        u, v = np.divmod(pick, ib.shape[0])
        wa_p = np.take_along_axis(wa.reshape(n, nk, -1, a), (pick)[..., None, None], 2)[:, :, 0]
        wb_p = np.take_along_axis(wb.reshape(n, nk, -1, b), (pick)[..., None, None], 2)[:, :, 0]
        ii, jj = np.nonzero(better)
        rows[ii, jj] = 0.0
        for t in range(a):  # a subset's vertices are distinct: one assignment each
            rows[ii, jj, ia[u[ii, jj], t]] = np.maximum(wa_p[ii, jj, t], 0.0)
        for t in range(b):
            rows[ii, jj, s_max + ib[v[ii, jj], t]] = np.maximum(wb_p[ii, jj, t], 0.0)
        best = np.where(better, value, best)
    # Padded vertices repeat each set's last one: their weight goes back onto it.
    for i, si in enumerate(sizes[0]):
        if si < s_max:
            rows[i, :, si - 1] += rows[i, :, si:s_max].sum(-1)
            rows[i, :, si:s_max] = 0.0
    for j, kj in enumerate(sizes[1]):
        if kj < k_max:
            rows[:, j, s_max + kj - 1] += rows[:, j, s_max + kj :].sum(-1)
            rows[:, j, s_max + kj :] = 0.0
    return rows


def _solve_daqp_cold(h: NDArray[np.float64], f: NDArray[np.float64]) -> tuple[bool, str, Any]:
    """One pair, cold, with a larger proximal weight (better conditioned, more solves)."""
    p = h.shape[1]
    hess, _, g = dual_qp(h, f, _FALLBACK_REG)
    bu, bl = np.zeros(g.shape[0]), np.full(g.shape[0], -_INF)

    def once(q: NDArray[np.float64]) -> tuple[bool, str, Any, Any]:
        x, _, flag, info = daqp.solve(hess, q, g, bu, bl, **_DAQP)
        return flag == 1, f"exitflag {flag}", x, info["lam"]

    ok, status, rows, _ = _prox_loop(once, p, np.zeros(2), _FALLBACK_REG, _FALLBACK_PROX)
    return ok, status, rows


def _solve_by_faces(h: NDArray[np.float64], f: NDArray[np.float64]) -> tuple[bool, str, Any]:
    """Exact D by enumeration: the closest points of every pair of vertex subsets.

    An optimal pair of points has a representation on vertex subsets A of h and B of f with
    independent edge directions and |A| + |B| <= p + 2 (p + 1 when D > 0); on such subsets
    the closest points of the affine hulls are unique and solve a small least-squares problem.
    Every subset pair whose solution has non-negative weights gives two points of the hulls,
    so the smallest such distance is D. No tolerance decides which face is active, which makes
    this the last resort for the near-degenerate pairs where daqp's active set goes wrong
    (coincident or nearly coincident vertices, faces parallel to 1e-9). Cost grows like
    s^(p+1) k: pairs beyond _FACES_MAX subset pairs are refused.
    """
    s, p = h.shape
    k = f.shape[0]
    best, best_rows = np.inf, None
    for a in range(1, min(s, p + 1) + 1):
        for b in range(1, min(k, p + 2 - a) + 1):
            ia = np.array(list(itertools.combinations(range(s), a)))
            ib = np.array(list(itertools.combinations(range(k), b)))
            if ia.shape[0] * ib.shape[0] > _FACES_MAX:
                return False, f"too many faces to enumerate (more than {_FACES_MAX})", None
            ha, fb = h[ia], f[ib]  # (na, a, p), (nb, b, p)
            r0 = ha[:, None, 0, :] - fb[None, :, 0, :]  # (na, nb, p)
            m = np.concatenate([np.broadcast_to((ha[:, 1:] - ha[:, :1])[:, None],
                                                (ia.shape[0], ib.shape[0], a - 1, p)),
                                np.broadcast_to(-(fb[:, 1:] - fb[:, :1])[None],
                                                (ia.shape[0], ib.shape[0], b - 1, p))],
                               axis=2).swapaxes(2, 3)  # (na, nb, p, a + b - 2)
            if a + b > 2:
                x = -(np.linalg.pinv(m, rcond=1e-12) @ r0[..., None])[..., 0]
            else:
                x = np.zeros((ia.shape[0], ib.shape[0], 0))
            resid = r0 + (m @ x[..., None])[..., 0]
            wa = np.concatenate([1.0 - x[..., : a - 1].sum(axis=2, keepdims=True),
                                 x[..., : a - 1]], axis=2)
            wb = np.concatenate([1.0 - x[..., a - 1 :].sum(axis=2, keepdims=True),
                                 x[..., a - 1 :]], axis=2)
            ok = (wa >= -1e-12).all(axis=2) & (wb >= -1e-12).all(axis=2)
            dist = np.where(ok, np.sqrt((resid * resid).sum(axis=2)), np.inf)
            u, v = np.unravel_index(int(np.argmin(dist)), dist.shape)
            if dist[u, v] < best:
                best = float(dist[u, v])
                best_rows = np.zeros(s + k)
                np.add.at(best_rows, ia[u], np.maximum(wa[u, v], 0.0))
                np.add.at(best_rows, s + ib[v], np.maximum(wb[u, v], 0.0))
    if best_rows is None:  # pragma: no cover - single vertices always qualify
        return False, "no face pair found", None
    return True, "optimal", best_rows


_FACES_MAX = 200_000


def _fallback(h: NDArray[np.float64], f: NDArray[np.float64]) -> tuple[Any, str]:
    """Rows of a certified answer for one conditioned pair, or (None, why not)."""
    statuses = []
    for name, solve in (("daqp cold", _solve_daqp_cold), ("faces", _solve_by_faces)):
        ok, status, rows = solve(h, f)
        if ok:
            bad, *_ = _certify(h[None, None], f[None, None], rows[None, None], {})
            if not bad[0, 0]:
                return rows, "optimal"
            status = "fails the certificate"
        statuses.append(f"{name}: {status}")
    return None, "fallback failed (" + "; ".join(statuses) + ")"


_QPSOLVERS_OPTIONS: dict[str, dict[str, Any]] = {
    "daqp": {"primal_tol": 1e-12},
    "proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0},
    "clarabel": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12},
    "highs": {"primal_feasibility_tolerance": 1e-12, "dual_feasibility_tolerance": 1e-12,
              "time_limit": 1.0},
    "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 20000, "polish": True},
}


def _qpsolvers_backend(solver: str) -> Callable[..., tuple[bool, str, Any]]:
    def solve(h: NDArray[np.float64], f: NDArray[np.float64]) -> tuple[bool, str, Any]:
        import qpsolvers

        p = h.shape[1]
        hess, _, g = dual_qp(h, f)
        zeros = np.zeros(g.shape[0])

        def once(q: NDArray[np.float64]) -> tuple[bool, str, Any, Any]:
            problem = qpsolvers.Problem(P=hess, q=q.copy(), G=g, h=zeros)
            sol = qpsolvers.solve_problem(problem, solver=solver,
                                          **_QPSOLVERS_OPTIONS.get(solver, {}))
            if not sol.found or sol.x is None or sol.z is None:
                return False, "not found", None, None
            return True, "found", np.asarray(sol.x), np.asarray(sol.z)

        ok, status, rows, _ = _prox_loop(once, p, np.zeros(2), _REG, _MAX_PROX)
        return ok, status, rows

    return solve


BACKENDS: tuple[str, ...] = ("daqp", "qpsolvers:<solver>")
"""Back-end names: ``"daqp"`` (default; direct, batched, reusable workspaces) or
``"qpsolvers:<solver>"`` for any solver that ``qpsolvers.available_solvers`` lists. Every
answer passes the separating-plane certificate (module notes) or raises SolverError."""


def _check_solver(solver: str | None) -> str:
    name = DEFAULT_SOLVER if solver is None else solver
    if not isinstance(name, str):
        raise InputError(f"solver: expected a string, got {type(name).__name__}")
    if name == "daqp":
        return name
    if name.startswith("qpsolvers:"):
        import qpsolvers

        inner = name.split(":", 1)[1]
        if inner in qpsolvers.available_solvers:
            return name
        raise InputError(f"solver: qpsolvers has no solver {inner!r}; installed: "
                         f"{sorted(qpsolvers.available_solvers)}")
    raise InputError(f"solver: unknown solver {name!r}; use 'daqp' or 'qpsolvers:<name>'")


# --------------------------------------------------------------------------- public API


def _pad(sets: Sequence[NDArray[np.float64]], size: int) -> NDArray[np.float64]:
    """Stack point sets, repeating each set's last point up to ``size`` (hulls unchanged)."""
    out = np.empty((len(sets), size, sets[0].shape[1]))
    for i, v in enumerate(sets):
        m = v.shape[0]
        out[i, :m] = v
        out[i, m:] = v[m - 1]
    return out


def _point_sets(name: str, sets: Sequence[Any], dim: int | None) -> list[NDArray[np.float64]]:
    """Validate point sets; float (s, p) arrays skip the copy and are checked for NaN in bulk."""
    out = []
    for i, v in enumerate(sets):
        if (type(v) is np.ndarray and v.dtype == np.float64 and v.ndim == 2 and v.shape[0] > 0
                and v.shape[1] in (2, 3) and (dim is None or v.shape[1] == dim)):
            out.append(v)
        else:
            out.append(as_points(f"{name}[{i}]", v, dim=dim))
        dim = out[0].shape[1]
    return out


def distance_matrix(
    links: Sequence[Any], obstacles: Sequence[Any], *, solver: str | None = None,
    workspace: DistanceWorkspace | None = None,
) -> DistanceMatrix:
    """D_ij (eq. 23) of every link against every obstacle in one call, closest points included.

    All inputs are in one Cartesian frame and one length unit; the outputs are in the same. The
    conditioned QP data of all pairs are built in one vectorised step; with the default solver
    each pair is a few warm-started ``daqp.Model`` solves, and all answers are certified at once.

    Args:
        links: n point sets, each (s_i, p), p = 2 or 3; link i is their convex hull (eq. 14).
        obstacles: K point sets, each (k_j, p), same p (eq. 15).
        solver: ``"daqp"`` (default) or ``"qpsolvers:<name>"``.
        workspace: keep the daqp workspaces and proximal centres across calls (warm starts);
            default solver only.

    Raises:
        InputError: no links or obstacles, empty or non-finite point sets, mixed p, unknown
            solver (the message names the argument).
        SolverError: a pair's QP failed or its answer failed the certificate, after the
            fallback; names the solver, the status and (link i, obstacle j).
    """
    name = _check_solver(solver)
    for arg, sets in (("links", links), ("obstacles", obstacles)):
        if not hasattr(sets, "__len__") or isinstance(sets, str):
            raise InputError(f"{arg}: expected a sequence of point sets, got "
                             f"{type(sets).__name__}")
    if len(links) == 0:
        raise InputError("links: need at least one link vertex set")
    if len(obstacles) == 0:
        raise InputError("obstacles: need at least one obstacle vertex set")
    hs = _point_sets("links", links, None)
    p = hs[0].shape[1]
    fs = _point_sets("obstacles", obstacles, p)
    if workspace is not None and name != "daqp":
        raise InputError("workspace: a DistanceWorkspace serves the 'daqp' solver only")
    sizes = (tuple(h.shape[0] for h in hs), tuple(f.shape[0] for f in fs))
    s_max, k_max = max(sizes[0]), max(sizes[1])
    hp, fp = _pad(hs, s_max), _pad(fs, k_max)
    if not (np.isfinite(hp).all() and np.isfinite(fp).all()):  # as_points names the culprit
        for name_, sets in (("links", hs), ("obstacles", fs)):
            for i, v in enumerate(sets):
                as_points(f"{name_}[{i}]", v, dim=p)
    n, nk = hp.shape[0], fp.shape[0]
    centre, size = _conditioning(hp, fp)
    hc = (hp[:, None] - centre[:, :, None]) / size[:, :, None, None]  # (n, K, s_max, p)
    fc = (fp[None] - centre[:, :, None]) / size[:, :, None, None]  # (n, K, k_max, p)
    if name == "daqp":
        if workspace is not None:
            workspace._reset((sizes, p))
            rows, failed = _solve_daqp_pairs(hc, fc, sizes, workspace)
        else:
            # Cold: the separated pairs' closest points by enumeration, all pairs at once;
            # daqp only on the pairs whose candidate the certificate refuses (they meet, or
            # their sets are too large to enumerate).
            rows = _closest_candidates(hc, fc, sizes) if _CANDIDATES else None
            todo = _certify(hc, fc, rows, {}, refine=False)[0] if rows is not None else None
            if todo is None or todo.any():
                more, failed = _solve_daqp_pairs(hc, fc, sizes, None, todo)
                rows = more if rows is None else np.where(todo[..., None], more, rows)
            else:
                failed = {}
    else:
        rows, failed = _solve_loop(hc, fc, sizes, _qpsolvers_backend(name.split(":", 1)[1]))
    fallback = np.zeros((n, nk), dtype=bool)
    for (i, j), status in failed.items():
        if name != "daqp":
            raise SolverError(name, status, (i, j))
    bad, d, beta, mu = _certify(hc, fc, rows, failed)
    if name == "daqp" and bad.any():
        for i, j in zip(*np.nonzero(bad), strict=True):
            pair = (int(i), int(j))
            si, kj = sizes[0][i], sizes[1][j]
            first = failed.pop(pair, "certificate failed")
            r, status = _fallback(hc[i, j, :si], fc[i, j, :kj])
            if r is None:
                raise SolverError(name, f"{status} (first try: {first})", pair)
            rows[i, j] = 0.0
            rows[i, j, :si] = r[:si]
            rows[i, j, s_max : s_max + kj] = r[si:]
            fallback[i, j] = True
        bad, d, beta, mu = _certify(hc, fc, rows, failed)
    if bad.any():
        i, j = (int(v[0]) for v in np.nonzero(bad))
        raise SolverError(name, "answer fails the separating-plane certificate (gap above "
                          f"{_GAP_TOL:g} of the pair's size)", (i, j))
    link_points = beta @ hp  # (n, K, s) @ (n, s, p): sum beta h, in the input frame
    obstacle_points = (mu.transpose(1, 0, 2) @ fp).transpose(1, 0, 2)
    return DistanceMatrix(d * size, link_points, obstacle_points, beta, mu, fallback, sizes, name)


def _solve_loop(
    hc: NDArray[np.float64], fc: NDArray[np.float64], sizes: tuple[tuple[int, ...], ...],
    solve: Callable[..., tuple[bool, str, Any]],
) -> tuple[NDArray[np.float64], dict[tuple[int, int], str]]:
    n, nk, s_max, _ = hc.shape
    k_max = fc.shape[2]
    rows = np.zeros((n, nk, s_max + k_max))
    failed: dict[tuple[int, int], str] = {}
    for i in range(n):
        for j in range(nk):
            si, kj = sizes[0][i], sizes[1][j]
            ok, status, r = solve(hc[i, j, :si], fc[i, j, :kj])
            if not ok:
                failed[(i, j)] = status
                continue
            rows[i, j, :si] = r[:si]
            rows[i, j, s_max : s_max + kj] = r[si:]
    return rows, failed


def _weights(
    rows: NDArray[np.float64], s_max: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Clipped, normalised (beta, mu) from the multiplier rows, and the raw sums before that."""
    w = np.maximum(rows, 0.0)
    beta, mu = w[..., :s_max], w[..., s_max:]
    sb, sm = beta.sum(axis=2), mu.sum(axis=2)
    beta /= np.maximum(sb, 1e-300)[..., None]
    mu /= np.maximum(sm, 1e-300)[..., None]
    return beta, mu, np.minimum(sb, sm)


def _certify(
    hc: NDArray[np.float64], fc: NDArray[np.float64], rows: NDArray[np.float64],
    failed: dict[tuple[int, int], str], refine: bool = True,
) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(bad, d, beta, mu): separating-plane check of every pair, in conditioned coordinates.

    d = |op - lp| bounds D / L from above (both points lie in their hulls); the plane gap
    min_k n.f_k - max_s n.h_s along n = (op - lp) / d bounds it from below. The padded vertices
    repeat real ones, so they change neither hull nor the bounds. Pairs that fail get a second
    look through :func:`_refined_lower` (near contact the rounding of a short op - lp tilts n),
    unless ``refine`` is False (a first screening, where a refused pair is solved again).
    """
    beta, mu, least = _weights(rows, hc.shape[2])
    diff = (mu[..., None, :] @ fc - beta[..., None, :] @ hc)[..., 0, :]  # op - lp, (n, K, p)
    d = np.sqrt((diff * diff).sum(axis=2))
    nrm = (diff / np.where(d > 0, d, 1.0)[..., None])[..., None]
    lower = (fc @ nrm).min(axis=(2, 3)) - (hc @ nrm).max(axis=(2, 3))
    gap = d - np.maximum(lower, 0.0)
    bad = ~(gap <= _GAP_TOL) | (least < _WEIGHT_TOL)
    for i, j in failed:
        bad[i, j] = True
    for i, j in zip(*np.nonzero(bad & (least >= _WEIGHT_TOL) & refine), strict=True):
        if (int(i), int(j)) in failed:
            continue
        h, f = hc[i, j], fc[i, j]
        for b, m in ((beta[i, j], mu[i, j]), _polish(h, f, beta[i, j], mu[i, j])):
            diff_ij = m @ f - b @ h
            d_ij = float(np.sqrt(diff_ij @ diff_ij))
            if d_ij <= _GAP_TOL or d_ij - _refined_lower(h, f, b, m, diff_ij) <= _GAP_TOL:
                beta[i, j], mu[i, j], d[i, j], bad[i, j] = b, m, d_ij, False
                break
    return bad, d, beta, mu


def _polish(h: NDArray[np.float64], f: NDArray[np.float64], beta: NDArray[np.float64],
            mu: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The weights moved, as little as possible, to the exact closest points of their faces.

    On the supports (weights above _SUPPORT) the closest points of the two affine hulls solve
    a small least-squares problem, op - lp = r0 + M x with x the weights past each support's
    first vertex; x = x0 + M^+ (-r0 - M x0) is the least-squares solution nearest the solver's
    x0, computed by SVD to machine precision. Near contact daqp's multipliers are off by up
    to ~1e-7 (measured), which this removes. Weights pushed below 0 are clipped (the
    certificate then judges); the result is normalised like the solver's.
    """
    sh, sf = np.flatnonzero(beta > _SUPPORT), np.flatnonzero(mu > _SUPPORT)
    if sh.size == 0 or sf.size == 0 or sh.size + sf.size == 2:
        return beta, mu
    a, b = h[sh], f[sf]
    m = np.hstack([(a[1:] - a[0]).T, -(b[1:] - b[0]).T])
    x0 = np.r_[beta[sh[1:]], mu[sf[1:]]] / np.r_[np.full(sh.size - 1, beta[sh].sum()),
                                                  np.full(sf.size - 1, mu[sf].sum())]
    x = x0 + np.linalg.lstsq(m, -(a[0] - b[0]) - m @ x0, rcond=1e-13)[0]
    bw, mw = np.zeros_like(beta), np.zeros_like(mu)
    bw[sh] = np.maximum(np.r_[1.0 - x[: sh.size - 1].sum(), x[: sh.size - 1]], 0.0)
    mw[sf] = np.maximum(np.r_[1.0 - x[sh.size - 1 :].sum(), x[sh.size - 1 :]], 0.0)
    return bw / bw.sum(), mw / mw.sum()


_SUPPORT = 1e-9  # weight above which a vertex is part of the touching face
_ACTIVE = 1e-10  # a vertex this close to its supporting plane (conditioned units) is on it


def _refined_lower(h: NDArray[np.float64], f: NDArray[np.float64], beta: NDArray[np.float64],
                   mu: NDArray[np.float64], diff: NDArray[np.float64]) -> float:
    """A sharper lower bound on D / L for one pair, from a normal cleaned of rounding.

    Near contact op - lp is short, and the ~1e-13 by which the solver's weights slide the
    points along their faces tilts n = (op - lp) / d by ~1e-13 / d: vertices far along the
    faces then cost the plane bound up to that times their distance, although D itself is
    right to second order. The true normal is orthogonal to both touching faces (the vertices
    with weight, and any others on the supporting planes), so op - lp is projected onto the
    complement of the faces' directions, which removes the tilt; the faces are then grown by
    the vertices found on the planes of the cleaner n, and the projection repeated. Every unit
    n gives a valid bound (D >= min_k n.f_k - max_s n.h_s), so the best one seen is returned.
    """
    n = diff / np.linalg.norm(diff)
    best = float((f @ n).min() - (h @ n).max())
    on_h, on_f = beta[: h.shape[0]] > _SUPPORT, mu[: f.shape[0]] > _SUPPORT
    for _ in range(3):
        faces = np.vstack([h[on_h][1:] - h[on_h][0], f[on_f][1:] - f[on_f][0]])
        if faces.shape[0]:
            _, sv, vt = np.linalg.svd(faces)
            rank = int((sv > 1e-12 * float(sv[0])).sum()) if sv[0] > 0.0 else 0
            if rank >= n.size:
                break
            m = vt[rank:].T @ (vt[rank:] @ diff)
            norm = float(np.linalg.norm(m))
            if norm == 0.0:
                break
            n = m / norm
        ph, pf = h @ n, f @ n
        best = max(best, float(pf.min() - ph.max()))
        grown_h, grown_f = on_h | (ph >= ph.max() - _ACTIVE), on_f | (pf <= pf.min() + _ACTIVE)
        if (grown_h == on_h).all() and (grown_f == on_f).all():
            break
        on_h, on_f = grown_h, grown_f
    return best


def euclidean_distance(h: Any, f: Any, *, solver: str | None = None) -> DistanceResult:
    """D_ij between the link conv(h) and the obstacle conv(f) (eq. 23), with closest points.

    Args:
        h: (s, p) link vertices, p = 2 or 3, in any Cartesian frame and length unit.
        f: (k, p) obstacle vertices, same frame, unit and p.
        solver: ``"daqp"`` (default; exact, fastest) or ``"qpsolvers:<name>"``.

    Returns:
        The :class:`DistanceResult`: D in the unit of ``h`` and ``f`` (0 when the hulls meet),
        the weights of eq. 14-15 and the closest points in the input frame. The answer is
        certified: the true distance is within 1e-9 of the pair's size of ``value``.

    Raises:
        InputError: bad points or solver (the message names the argument).
        SolverError: the solver failed or its answer failed the certificate.

    Example:
        >>> rect = [(30, 20), (30, 50), (60, 50), (60, 20)]
        >>> tri = [(10, 30), (20, 70), (30, 40)]
        >>> round(euclidean_distance(rect, tri).value, 9)
        0.0
        >>> round(euclidean_distance(rect, [(x - 8, y) for x, y in tri]).value, 9)
        8.0
    """
    h = as_points("h", h)
    f = as_points("f", f, dim=h.shape[1])
    return distance_matrix([h], [f], solver=solver).pair(0, 0)
