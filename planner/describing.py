"""The describing function J of a link and an obstacle (paper section 3.1-3.2, eq. 16-25).

For a link H_i = conv(h) and an obstacle F_j = conv(f), h (s, p) and f (k, p), p = 2 or 3,
the paper defines (eq. 16-18)::

    J = min  y_1 + ... + y_{p+2}
        s.t. sum_s beta_s h_s - sum_k mu_k f_k + Y = 0,       Y = (y_1 .. y_p)
             sum_s beta_s + y_{p+1} = 1,  sum_k mu_k + y_{p+2} = 1,
             beta, mu, y >= 0.

J is 0 exactly when the hulls meet and at most 2 (eq. 19-20). It is **not** a distance: the
sign constraint Y >= 0 ties it to the coordinate axes and the origin, so the same scene
translated or expressed in another length unit gives another J (the Fig. 1 pair at d = 8 gives
J = 2 in millimetres and 0.27 in metres), and J_min is only meaningful in a stated unit.

``form="l1"`` is the repair beyond the paper: Y free in sign and no slacks (sum beta = sum mu
= 1) make the same LP the L1 distance between the hulls, which is translation and mirror
invariant, proportional to the unit, and lies between D and sqrt(p) D.

Both forms are solved through their dual in p + 2 variables z = (w, lam_a, lam_b)::

    max lam_a + lam_b  s.t.  h_s . w + lam_a <= 0,  -f_k . w + lam_b <= 0,
                             paper: z <= 1;   l1: -1 <= w <= 1, lam free,

whose multipliers are beta and mu (so the critical points come with the solution) and whose
bound multipliers are Y. The back-ends are listed in :data:`BACKENDS`; the default, ``"daqp"``,
is the only fast one that is right on this LP (see ``docs/design-notes.md`` and the README).
"""

from __future__ import annotations

import functools
import os
import re
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import daqp
import numpy as np
from numpy.typing import NDArray

from planner._casadi import Buffered, all_finite, casadi_output_muted
from planner._compile import compile_functions, library_key, load_library
from planner._pairs import PairwiseMinimum
from planner.errors import InputError, SolverError
from planner.geometry import as_points

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "FORMS",
    "DescribingBatch",
    "DescribingMatrix",
    "DescribingResult",
    "DescribingWorkspace",
    "casadi_primal_data",
    "describing_function",
    "describing_matrix",
    "describing_stack",
    "dual_bounds",
    "dual_constraints",
    "primal_lp",
    "solve_padded",
]

Form = Literal["paper", "l1"]
FORMS: tuple[str, ...] = ("paper", "l1")
DEFAULT_BACKEND = "daqp"

_INF = 1e30  # daqp's infinity
# A tiny Hessian makes daqp solve the LP as a strictly convex QP (its proximal LP mode leaves
# ~1e-6 in beta). The multipliers then absorb _REG * z' (z' is O(L), not O(1), wherever a bound
# w' <= L is active), so they solve eq. 17-18 only approximately: _polish re-solves them exactly.
_REG = 1e-9
_GAP_TOL = 1e-7  # primal-dual gap accepted before an answer is called wrong
_POINT_TOL = 1e-12  # sum of weights below which a hull takes no part (no critical point)
_EXTENT_FLOOR = 1e-6  # conditioning scale >= this times the largest coordinate


@dataclass(frozen=True)
class DescribingResult:
    """J of one link-obstacle pair with its LP solution (paper eq. 14-18).

    Attributes:
        value: J (paper form: dimensionless, in [0, 2]; l1 form: a length in the input's unit).
        beta: (s,) weights of the link vertices h_s (eq. 14).
        mu: (k,) weights of the obstacle vertices f_k (eq. 15).
        slack: paper form: (y_1 .. y_{p+2}); l1 form: Y = sum mu f - sum beta h, signed (p,).
        link_point: sum beta_s h_s / sum beta_s, the critical point on the link (eq. 35), or
            None when sum beta = 0 (the link takes no part: J = 2 on that side).
        obstacle_point: sum mu_k f_k / sum mu_k, or None when sum mu = 0.
        form: ``"paper"`` or ``"l1"``.
        backend: name of the back-end that solved the LP.
        status: that back-end's success status.
    """

    value: float
    beta: NDArray[np.float64]
    mu: NDArray[np.float64]
    slack: NDArray[np.float64]
    link_point: NDArray[np.float64] | None
    obstacle_point: NDArray[np.float64] | None
    form: str
    backend: str
    status: str


# --------------------------------------------------------------------------- LP data


def dual_constraints(h: NDArray[np.float64], f: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows of the dual's inequalities A z <= 0, shape (s + k, p + 2); same for both forms."""
    s, p = h.shape
    k = f.shape[0]
    a = np.zeros((s + k, p + 2))
    a[:s, :p] = h
    a[:s, p] = 1.0
    a[s:, :p] = -f
    a[s:, p + 1] = 1.0
    return a


def dual_bounds(form: str, p: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lower and upper bounds of z = (w, lam_a, lam_b); they alone tell the two forms apart."""
    if form == "paper":
        return np.full(p + 2, -_INF), np.ones(p + 2)
    lower = np.r_[-np.ones(p), -_INF, -_INF]
    upper = np.r_[np.ones(p), _INF, _INF]
    return lower, upper


def primal_lp(
    h: NDArray[np.float64], f: NDArray[np.float64], form: str
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The primal (c, A_eq, b_eq) over x >= 0, as eq. 16-18 print it (paper) or repaired (l1).

    x = (beta, mu, y_1..y_{p+2}) for the paper form and (beta, mu, Y+, Y-) for the l1 form.
    """
    s, p = h.shape
    k = f.shape[0]
    extra = p + 2 if form == "paper" else 2 * p
    a = np.zeros((p + 2, s + k + extra))
    a[:p, :s] = h.T
    a[:p, s : s + k] = -f.T
    a[:p, s + k : s + k + p] = np.eye(p)
    a[p, :s] = 1.0
    a[p + 1, s : s + k] = 1.0
    if form == "paper":
        a[p, s + k + p] = 1.0
        a[p + 1, s + k + p + 1] = 1.0
    else:
        a[:p, s + k + p :] = -np.eye(p)
    c = np.r_[np.zeros(s + k), np.ones(extra)]
    b = np.r_[np.zeros(p), 1.0, 1.0]
    return c, a, b


@functools.lru_cache(maxsize=64)
def casadi_primal_data(s: int, k: int, p: int, form: str) -> ca.Function:
    """CasADi Function ``(h, f) -> A_eq`` of the primal LP, for composing into larger Functions.

    h is (s, p) and f is (k, p); A_eq is the (p+2) x (s+k+extra) matrix of :func:`primal_lp`.
    """
    h = ca.SX.sym("h", s, p)
    f = ca.SX.sym("f", k, p)
    extra = p + 2 if form == "paper" else 2 * p
    top = ca.horzcat(h.T, -f.T, ca.SX.eye(p), ca.SX(p, extra - p))
    if form == "l1":
        top = ca.horzcat(h.T, -f.T, ca.SX.eye(p), -ca.SX.eye(p))
    row_a = ca.horzcat(ca.SX.ones(1, s), ca.SX(1, k + extra))
    row_b = ca.horzcat(ca.SX(1, s), ca.SX.ones(1, k), ca.SX(1, extra))
    if form == "paper":
        row_a[0, s + k + p] = 1
        row_b[0, s + k + p + 1] = 1
    return ca.Function("describing_lp_data", [h, f], [ca.vertcat(top, row_a, row_b)],
                       ["h", "f"], ["A_eq"])


# --------------------------------------------------------------------------- back-ends


def _conditioning(points: NDArray[np.float64], form: str) -> tuple[NDArray[np.float64], float]:
    """Centre c and scale L that make the dual well conditioned: h' = (h - c) / L.

    Paper form: c = 0 (its J depends on the origin) and w' = L w, so z' = (w', lam) is O(1)
    at the optimum (lam <= 1 and lam ~ -h.w). l1 form: c = the centroid (J is translation
    invariant) and lam' = lam / L, so again z' = (w, lam') is O(1) and J = L (lam'_a + lam'_b).
    Rows and variables of order one keep daqp's absolute tolerances and the tiny Hessian
    harmless; without this daqp accepts wrong vertices once coordinates are large (measured:
    J = 0.598 for a true 0.564 with coordinates near 1000). The LP and its weights are unchanged.
    """
    p = points.shape[-1]
    flat = points.reshape(-1, p)
    centre = flat.mean(axis=0) if form == "l1" else np.zeros(p)
    # An extent below 1e-6 of the coordinates is rounding (all points coincide): without the
    # floor the certificate divided rounding residuals by ~1e-15 and every back-end "failed".
    scale = max(float(np.abs(flat - centre).max()), _EXTENT_FLOOR * float(np.abs(flat).max()))
    return centre, scale if scale > 0.0 else 1.0


def _scaled_bounds(form: str, p: int, scale: float) -> tuple[NDArray[np.float64], ...]:
    """Bounds of the conditioned z'; the paper form's w <= 1 becomes w' <= L."""
    lower, upper = dual_bounds(form, p)
    if form == "paper":
        upper[:p] *= scale
    return lower, upper


def _value_scale(form: str, scale: float) -> float:
    """J = (lam'_a + lam'_b) times this."""
    return scale if form == "l1" else 1.0


def _qpsolvers_backend(solver: str) -> Callable[..., tuple]:
    def solve(h, f, form, pair=None):
        import qpsolvers

        s, p = h.shape
        centre, scale = _conditioning(np.vstack([h, f]), form)
        lower, upper = _scaled_bounds(form, p, scale)
        problem = qpsolvers.Problem(
            P=_REG * np.eye(p + 2), q=np.r_[np.zeros(p), -1.0, -1.0],
            G=dual_constraints((h - centre) / scale, (f - centre) / scale),
            h=np.zeros(s + f.shape[0]),
            lb=np.where(lower <= -_INF, -np.inf, lower), ub=np.where(upper >= _INF, np.inf, upper),
        )
        sol = qpsolvers.solve_problem(problem, solver=solver, **_QPSOLVERS_OPTIONS.get(solver, {}))
        if not sol.found or sol.x is None or sol.z is None or sol.z_box is None:
            raise SolverError(f"qpsolvers:{solver}", "not found", pair)
        z = np.asarray(sol.x)
        box = np.asarray(sol.z_box).copy()
        box[:p] *= scale
        value, beta, mu, slack = _primal_from_dual(z, np.asarray(sol.z), box, s, form)
        w = z[:p] / scale if form == "paper" else z[:p]
        # Dual feasibility, as the daqp path checks it (the certificate needs it: without it a
        # z infeasible by 1e-7 gave J = 2.7e-7 for touching hulls, unnoticed).
        viol = max(float((problem.G @ z).max()), float(np.max(z - upper)),
                   float(np.max(lower - z)))
        return (value * _value_scale(form, scale), beta, mu, slack, float(np.abs(z).max()), w,
                viol)

    return solve


# HiGHS's default tolerances (1e-7, absolute) return vertices up to 1e-7 infeasible, with
# negative entries: two points 1e-7 apart got J_l1 = -2e-7 (clipped to 0), which the certificate
# then rejected, for the reference and for the exact fallback alike. At 1e-10 HiGHS gives up
# ("Unknown") on a few badly scaled paper-form LPs far from the origin: those are solved again
# at its defaults, and the certificate judges either answer.
_HIGHS_TOLERANCES = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}

_QPSOLVERS_OPTIONS: dict[str, dict[str, Any]] = {
    "daqp": {"primal_tol": 1e-10},
    "highs": {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
}


def _primal_from_dual(z, lam_rows, lam_box, s, form):
    """(value, beta, mu, slack) from a dual solution and its multipliers (bounds unscaled)."""
    p = z.size - 2
    slack = np.maximum(lam_box, 0.0) if form == "paper" else lam_box[:p]
    return (float(z[p] + z[p + 1]), np.maximum(lam_rows[:s], 0.0), np.maximum(lam_rows[s:], 0.0),
            slack)


@functools.lru_cache(maxsize=64)
def _casadi_solver(plugin: str, s: int, k: int, p: int, form: str,
                   tight: bool = True) -> ca.Function:
    extra = p + 2 if form == "paper" else 2 * p
    nx = s + k + extra
    opts: dict[str, Any] = {"error_on_fail": False}
    if plugin == "highs":
        opts["highs"] = {"output_flag": False, **(_HIGHS_TOLERANCES if tight else {})}
    if plugin == "clp" and tight:
        # CLP's default tolerances (1e-7, absolute) are the certificate's own: its vertices then
        # fail it on ~1 in 1000 ordinary pairs (residual 4.8e-7 on a separated planar pair).
        opts["clp"] = {"PrimalTolerance": 1e-10, "DualTolerance": 1e-10}
    sparsity = {"h": ca.Sparsity(nx, nx), "a": casadi_primal_data(s, k, p, form).sparsity_out(0)}
    return ca.conic("describing_lp", plugin, sparsity, opts)


def _casadi_backend(plugin: str) -> Callable[..., tuple]:
    def solve(h, f, form, pair=None):
        s, p = h.shape
        k = f.shape[0]
        c, _, b = primal_lp(h, f, form)
        for tight in (True, False):  # tight tolerances first (see _HIGHS_TOLERANCES)
            solver = _casadi_solver(plugin, s, k, p, form, tight)
            with casadi_output_muted():  # CLP prints every solve's iterations
                res = solver(g=c, a=casadi_primal_data(s, k, p, form)(h, f), lba=b, uba=b,
                             lbx=0.0, ubx=np.inf)
            stats = solver.stats()
            if stats.get("success", False):
                break
        if not stats.get("success", False):
            raise SolverError(f"casadi:{plugin}", str(stats.get("return_status", "failed")), pair)
        # casadi's multipliers enter the Lagrangian as + lam_a^T (A x - b): the dual is -lam_a.
        dual = -np.asarray(res["lam_a"]).ravel()
        return _primal_solution(np.asarray(res["x"]).ravel(), s, k, p, form, dual[:p])

    return solve


def _primal_solution(x, s, k, p, form, w):
    """(value, beta, mu, slack) from a primal solution x of :func:`primal_lp`."""
    x = np.maximum(x, 0.0)
    extra = x[s + k :]
    slack = extra if form == "paper" else extra[:p] - extra[p:]
    return float(extra.sum()), x[:s], x[s : s + k], slack, 0.0, np.asarray(w, dtype=float)


def _solve_reference(h, f, form, pair=None):
    from scipy.optimize import linprog

    s, p = h.shape
    c, a, b = primal_lp(h, f, form)
    for options in (_HIGHS_TOLERANCES, {}):  # tight first (see _HIGHS_TOLERANCES)
        res = linprog(c, A_eq=a, b_eq=b, bounds=(0, None), method="highs", options=options)
        if res.status == 0:
            break
    if res.status != 0:
        raise SolverError("reference", res.message, pair)
    return _primal_solution(res.x, s, f.shape[0], p, form, res.eqlin.marginals[:p])


BACKENDS: dict[str, Callable[..., tuple] | None] = {
    "daqp": None,  # batched: _Batch.solve_daqp
    "qpsolvers:daqp": _qpsolvers_backend("daqp"),
    "qpsolvers:highs": _qpsolvers_backend("highs"),
    "casadi:highs": _casadi_backend("highs"),
    "casadi:clp": _casadi_backend("clp"),
    "reference": _solve_reference,
}
"""LP back-ends by name; every answer is checked by :func:`_certify` before it is returned.

``"daqp"`` (default) solves the conditioned dual with daqp's own workspace API, all pairs from
one vectorised data build; ``"qpsolvers:<solver>"`` solves the same dual through qpsolvers;
``"casadi:<plugin>"`` solves the primal built by :func:`casadi_primal_data` with
``casadi.conic``; ``"reference"`` is scipy's HiGHS on the primal. Left out on purpose, measured
wrong on this LP: casadi's "daqp" and "qrqp" interfaces, OSQP and ProxQP at their default
tolerances (``docs/design-notes.md``), and Clarabel through qpsolvers, which reported "not
found" on about 10% of random paper-form pairs (the dual's w is unbounded below).
"""


def _check_form(form: str) -> None:
    if form not in FORMS:
        raise InputError(f"form: must be one of {FORMS}, got {form!r}")


def _check_backend(backend: str | None) -> str:
    name = DEFAULT_BACKEND if backend is None else backend
    if name not in BACKENDS:
        raise InputError(f"backend: unknown back-end {name!r}; choose from {sorted(BACKENDS)}")
    return name


def describing_function(
    h: Any, f: Any, *, form: Form = "paper", backend: str | None = None
) -> DescribingResult:
    """J of the link conv(h) against the obstacle conv(f) (eq. 16-18), with critical points.

    Args:
        h: (s, p) link vertices, p = 2 or 3.
        f: (k, p) obstacle vertices, same p.
        form: ``"paper"`` for eq. 16-18 as printed (Y >= 0, slacks y_{p+1}, y_{p+2});
            ``"l1"`` for the repaired LP, the L1 distance between the hulls.
        backend: a key of :data:`BACKENDS`; None for :data:`DEFAULT_BACKEND`.

    Returns:
        The :class:`DescribingResult`. The paper form's value depends on the origin, the axes
        and the length unit: the Fig. 1 pair with the triangle moved by -8 along X gives 2 in
        millimetres and 0.27 in metres, and 0.0615 with the whole scene shifted by (100, 100);
        so J_min is meaningful only with its unit and origin. The l1 form's value is a length
        in the unit of ``h`` and ``f``.

    Raises:
        InputError: bad points, form or back-end (the message names the argument).
        SolverError: the back-end reported no optimal solution, or one that fails the
            optimality certificate (primal and dual feasibility, zero gap).

    Example:
        >>> rect = [(30, 20), (30, 50), (60, 50), (60, 20)]
        >>> tri = [(10 - 2.5, 30), (20 - 2.5, 70), (30 - 2.5, 40)]
        >>> round(describing_function(rect, tri).value, 6)
        0.083333
    """
    h = as_points("h", h)
    f = as_points("f", f, dim=h.shape[1])  # a mixed dimension is f's fault, named as such
    m = describing_matrix([h], [f], form=form, backend=backend)
    return m.pair(0, 0)


# --------------------------------------------------------------------------- all pairs


@dataclass(frozen=True)
class DescribingMatrix(PairwiseMinimum):
    """J_ij for every link i and obstacle j (eq. 24), with every pair's LP solution.

    Attributes:
        values: (n, K) matrix of J_ij.
        beta: (n, K, s_max) link weights; entries past link i's own vertex count are 0.
        mu: (n, K, k_max) obstacle weights, likewise.
        slack: (n, K, p + 2) paper form y, or (n, K, p) signed Y for the l1 form.
        link_points: (n, K, p) critical point on link i for obstacle j (eq. 35, normalised by
            sum beta); zeros where ``located`` is False.
        obstacle_points: (n, K, p) the matching point on obstacle j.
        located: (n, K) True where both points exist (sum beta > 0 and sum mu > 0).
        gradient: (n, K, p) dJ_ij / d(translation of link i) = -(sum beta) w, from the LP's
            dual w (sensitivity of the optimal value to the data h_s: -beta_s w). Its direction
            is where moving the link raises J fastest: the avoidance channel's "away".
        sizes: (vertex counts of the links, vertex counts of the obstacles).
        form, backend: as in :class:`DescribingResult`.
    """

    values: NDArray[np.float64]
    beta: NDArray[np.float64]
    mu: NDArray[np.float64]
    slack: NDArray[np.float64]
    link_points: NDArray[np.float64]
    obstacle_points: NDArray[np.float64]
    located: NDArray[np.bool_]
    gradient: NDArray[np.float64]
    sizes: tuple[tuple[int, ...], tuple[int, ...]]
    form: str
    backend: str

    def pair(self, i: int, j: int) -> DescribingResult:
        """The :class:`DescribingResult` of link i against obstacle j."""
        s, k = self.sizes[0][i], self.sizes[1][j]
        ok = bool(self.located[i, j])
        return DescribingResult(
            value=float(self.values[i, j]), beta=self.beta[i, j, :s].copy(),
            mu=self.mu[i, j, :k].copy(), slack=self.slack[i, j].copy(),
            link_point=self.link_points[i, j].copy() if ok else None,
            obstacle_point=self.obstacle_points[i, j].copy() if ok else None,
            form=self.form, backend=self.backend, status="optimal",
        )

    def critical_points(self) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
        """(link point, obstacle point) of the minimising pair; None where not located."""
        r = self.pair(*self.argmin)
        return r.link_point, r.obstacle_point


def _pad(sets: Sequence[NDArray[np.float64]], size: int) -> NDArray[np.float64]:
    """Stack point sets, repeating each set's last point up to ``size`` (J is unchanged)."""
    return np.stack([np.vstack([v, np.repeat(v[-1:], size - v.shape[0], axis=0)]) for v in sets])


@dataclass
class DescribingWorkspace:
    """Reusable state for repeated all-pairs evaluations of one shape and form (warm starts).

    Each pair keeps its daqp solver and the basis (the p + 2 active constraints) of its last
    optimal vertex. The next call first re-solves every pair's LP exactly on its last basis,
    all pairs in one CasADi Function (:func:`_vertex_sx`): where that vertex is still feasible
    with non-negative multipliers it is the optimum, and no LP solver runs. A 1 kHz loop's
    bases rarely change (measured on the Fig. 4 rollout: 4 changes in 7000 pair-samples), so
    daqp runs only on the pairs whose basis did. A workspace carries state; give each rollout
    its own so that rollouts stay pure functions of their problem.
    """

    form: str = "paper"
    compiled: bool = False
    """Run the warm Function as generated C code (needs a C compiler; compiled once per
    problem shape and cached on disk, see :func:`describing_matrix`)."""
    _models: dict[int, Any] = field(default_factory=dict, repr=False)
    _key: tuple[Any, ...] | None = field(default=None, repr=False)
    basis: NDArray[np.float64] | None = field(default=None, repr=False)
    """(pairs, p + 2, p + 2 + m) signed one-hot basis rows (see :func:`basis_from_solution`);
    an all-zero pair has no basis and goes to daqp."""
    stats: dict[str, int] = field(default_factory=lambda: {"vertex": 0, "daqp": 0}, repr=False)
    """Pair solves settled by the basis re-solve ("vertex") and by daqp, since creation."""

    def reset(self, key: tuple[Any, ...], pairs: int, n: int, rows: int) -> None:
        """Forget everything if the problem shape changed (``key``)."""
        if self._key != key:
            self._models.clear()
            self._key = key
            self.basis = np.zeros((pairs, n, n + rows))

    def solve(self, pair, hess, g, a, bu, bl, key):
        """daqp on one pair's dual, warm started from its last solve; updates the basis."""
        if self._key != key:  # a caller that did not reset(): no bases kept
            self._models.clear()
            self._key, self.basis = key, None
        model = self._models.get(pair)
        if model is None:
            model = daqp.Model()
            model.settings = {**model.settings, **_DAQP}
            model.setup(hess, g, a, bu, bl)
            self._models[pair] = model
        else:
            model.update(A=a, bupper=bu, blower=bl)
        out = model.solve()
        self.stats["daqp"] += 1
        if self.basis is not None and pair < self.basis.shape[0]:
            ok = out[2] >= 1
            basis_from_solution(out[0] if ok else None, out[3]["lam"] if ok else None, a, bu,
                                bl, self.basis[pair])
        return out


def basis_from_solution(z: NDArray[np.float64] | None, lam: NDArray[np.float64] | None,
                        rows: NDArray[np.float64], upper: NDArray[np.float64],
                        lower: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """Write the basis of daqp's answer (z, lam) on the dual ``rows`` (m, n) into ``out``.

    Row b of ``out`` (n, n + m), n = p + 2, selects one constraint of the basis: +1 for an
    active upper side (z_i <= u_i, or a row A_r z <= 0), -1 for an active lower side
    (z_i >= l_i); ``upper``/``lower`` are the bounds of (z, A z) as daqp takes them. The
    constraints with nonzero multipliers come first. Where they are fewer than n (a degenerate
    optimum: the paper form's J = 2 and intersecting l1 pairs leave a whole face of optimal z,
    and the regularised answer lies inside it), the basis is completed by purification: z
    moves inside the face, along a null direction of the working rows (which leaves the
    objective unchanged: c is a combination of those rows), to the next constraint, which
    joins, until n are active. The result is an optimal vertex of the same LP, which later
    calls re-solve exactly. A failed solve, or one that cannot be completed, leaves ``out``
    zero: no basis, so that pair's next solve goes to daqp.
    """
    out[:] = 0.0
    if z is None or lam is None or not (np.all(np.isfinite(z)) and np.all(np.isfinite(lam))):
        return
    n = out.shape[0]
    stacked = np.vstack([np.eye(n), rows])
    active = [int(i) for i in np.flatnonzero(lam)]
    signs = [float(np.sign(lam[i])) for i in active]
    z = np.array(z, dtype=float)
    while len(active) < n:
        if active:
            g = stacked[active] * np.asarray(signs)[:, None]
            _, sv, vt = np.linalg.svd(g)
            if sv.size and sv[-1] <= 1e-12 * max(1.0, sv[0]):
                return  # dependent working rows: leave it to daqp
            d = vt[len(active)]
        else:
            d = np.eye(n)[0]
        step = _purify_step(stacked, upper, lower, z, d, active)
        if step is None:
            step = _purify_step(stacked, upper, lower, z, -d, active)
            d = -d
        if step is None:
            return
        t, i, sign = step
        z = z + t * d
        active.append(i)
        signs.append(sign)
    out[np.arange(n), active] = signs


def _purify_step(stacked, upper, lower, z, d, active):
    """(t, constraint, side) of the first constraint met moving from z along d (t >= 0)."""
    kz, kd = stacked @ z, stacked @ d
    scale = 1e-12 * max(1.0, float(np.abs(kd).max()))
    t_up = np.where((kd > scale) & (upper < _INF / 2), (upper - kz) / np.where(kd > scale, kd,
                                                                                 1.0), np.inf)
    t_lo = np.where((kd < -scale) & (lower > -_INF / 2), (kz - lower) / np.where(
        kd < -scale, -kd, 1.0), np.inf)
    t_up[active], t_lo[active] = np.inf, np.inf
    iu, il = int(np.argmin(t_up)), int(np.argmin(t_lo))
    if not (np.isfinite(t_up[iu]) or np.isfinite(t_lo[il])):
        return None
    if t_up[iu] <= t_lo[il]:
        return max(float(t_up[iu]), 0.0), iu, 1.0
    return max(float(t_lo[il]), 0.0), il, -1.0


def _vertex_sx(rows: ca.SX, upper: ca.SX, lower: ca.SX, basis: ca.SX):
    """The dual's vertex on a basis, exactly, and whether it is optimal (an LP warm start).

    ``rows`` (n, m) holds the pair's dual rows A as columns (n = p + 2), ``upper``/``lower``
    (n + m) the bounds of (z, A z) as daqp takes them, ``basis`` (n + m, n) the signed one-hot
    columns of :func:`basis_from_solution` (transposed). With G z = t the basis rows at
    their active sides, the vertex is z = G^-1 t and its multipliers solve G^T lam = c, c the
    objective (max lam_a + lam_b). It is the LP's optimum iff it is feasible and lam >= 0
    (KKT); then beta, mu and the slacks are exact, without the regularisation daqp's answer
    carries (see _REG). A singular or stale basis gives ``ok`` = 0 (NaN compares false).

    Returns (z (n,), lam (n + m,) signed as daqp's, ok).
    """
    n = rows.shape[0]
    stacked = ca.vertcat(ca.DM.eye(n), rows.T)  # (n + m, n): z itself, then the rows A z
    g = basis.T @ stacked
    # Only the bounds of z itself are nonzero targets (the rows are A z <= 0).
    finite_lower = ca.if_else(lower[:n] > -_INF / 2, lower[:n], 0.0)
    t = ca.fmax(basis[:n, :], 0.0).T @ upper[:n] - ca.fmax(-basis[:n, :], 0.0).T @ finite_lower
    # One QR for both systems: G z = t (R z = Q^T t) and G^T lam = c (R^T u = c, lam = Q u).
    qm, r = ca.qr(g)
    z = ca.solve(r, qm.T @ t)
    lam_basis = qm @ ca.solve(r.T, ca.vertcat(ca.DM.zeros(n - 2, 1), 1.0, 1.0))
    values = stacked @ z
    viol = ca.fmax(ca.mmax(values - upper), ca.mmax(lower - values))
    # mmax/mmin skip NaN (C's fmax): finiteness is tested on its own.
    ok = ca.logic_and(ca.logic_and(viol <= _VERTEX_TOL, ca.mmin(lam_basis) >= -_VERTEX_TOL),
                      all_finite(z, lam_basis))
    return z, basis @ lam_basis, ok


def describing_matrix(
    links: Sequence[Any], obstacles: Sequence[Any], *, form: Form = "paper",
    backend: str | None = None, workspace: DescribingWorkspace | None = None,
    compiled: bool = False,
) -> DescribingMatrix:
    """J_ij of every link against every obstacle in one call (eq. 24), critical points included.

    Vertex sets may differ in size; they are padded by repeating a vertex, which leaves every
    J_ij unchanged. With the default back-end and small sets ((s + k)(p + 2) <= 48 entries in
    a pair's dual rows: segments and boxes) a cold call takes two CasADi Function calls: the
    geometric candidates of every pair (:func:`_pair_candidate`: a dual point and a primal
    vertex built from the geometry, the answer wherever they meet), then, for the pairs they
    leave open, one native daqp solve each inside one Function (CasADi's daqp plugin) with an
    exact re-solve on its basis and the certificate (:func:`_pair_post`). Otherwise, and for
    any pair not settled there, the conditioned dual data of all pairs are built in one
    vectorised step, each pair is one ``daqp.solve`` from Python, and all answers are
    certified at once. Nothing is kept between cold calls but the built Functions.

    Args:
        links: n point sets, each (s_i, p).
        obstacles: K point sets, each (k_j, p), same p.
        form, backend: as in :func:`describing_function`.
        workspace: reuse solver workspaces across calls (warm starts); daqp back-end only.
        compiled: run the cold Function as C code generated, compiled and loaded once per
            problem shape (needs a C compiler; the first call of a shape compiles for
            seconds, later calls and later processes load the cached library, see
            :mod:`planner._compile`); then sets of any size take the native path. The answers
            are the CasADi VM's (tested to 1e-12) and pass the same certificate. A workspace
            has its own ``compiled`` flag.

    A (C, n, s, p) array of ``links`` (n links of s vertices at C poses) returns the
    :class:`DescribingBatch` of :func:`describing_stack` instead.

    Raises:
        InputError: no links or obstacles, bad points, mixed p, bad form or back-end.
        SolverError: a pair's LP failed or failed the certificate; names (link i, obstacle j).
    """
    _check_form(form)
    name = _check_backend(backend)
    if len(links) == 0:
        raise InputError("links: need at least one link vertex set")
    if len(obstacles) == 0:
        raise InputError("obstacles: need at least one obstacle vertex set")
    if workspace is not None and (name != "daqp" or workspace.form != form):
        raise InputError("workspace: a workspace serves the 'daqp' back-end and its own form")
    if isinstance(links, np.ndarray) and links.ndim == 4:
        if workspace is not None:
            raise InputError("workspace: a stack of poses is solved cold; pass no workspace")
        return describing_stack(links, obstacles, form=form, backend=name, compiled=compiled)
    hp, p = _stacked(links, None)
    fp, _ = _stacked(obstacles, p)
    if hp is not None and fp is not None:  # the common case: one array each, checked at once
        sizes = ((hp.shape[1],) * hp.shape[0], (fp.shape[1],) * fp.shape[0])
        if workspace is not None:
            # The warm path tests finiteness itself (a non-finite point fails its flag).
            batch = _batch(hp.shape[0], fp.shape[0], hp.shape[1], fp.shape[1], p, form, sizes,
                           workspace.compiled)
            fast = batch.warm(hp, fp, workspace) if name == "daqp" else None
            if fast is not None:
                return fast
        elif name == "daqp" and _native_applies(hp.shape[1], fp.shape[1], p, compiled):
            # The cold path tests finiteness itself, like the warm one.
            batch = _batch(hp.shape[0], fp.shape[0], hp.shape[1], fp.shape[1], p, form, sizes,
                           compiled)
            fast = batch.cold(hp, fp)
            if fast is not None:
                return fast
        if np.isfinite(hp).all() and np.isfinite(fp).all():
            # (without a workspace the cold native path, where it applies, was tried above)
            return _solve_general(hp, fp, sizes, form, name, workspace,
                                  cold_tried=workspace is None)
    first = as_points("links[0]", links[0])
    p = first.shape[1]
    hs = [first] + [as_points(f"links[{i}]", h, dim=p) for i, h in enumerate(links[1:], 1)]
    fs = [as_points(f"obstacles[{j}]", f, dim=p) for j, f in enumerate(obstacles)]
    sizes = (tuple(h.shape[0] for h in hs), tuple(f.shape[0] for f in fs))
    hp, fp = _pad(hs, max(sizes[0])), _pad(fs, max(sizes[1]))
    return solve_padded(hp, fp, sizes, form=form, backend=name, workspace=workspace)


@dataclass(frozen=True)
class DescribingBatch:
    """J_ij of every link against every obstacle at C poses (eq. 24 at each), one cold call.

    Every array is :class:`DescribingMatrix`'s with a leading pose axis: ``values`` (C, n, K),
    ``beta`` (C, n, K, s), ``mu`` (C, n, K, k_max), ``slack`` (C, n, K, p + 2 or p),
    ``link_points`` / ``obstacle_points`` / ``gradient`` (C, n, K, p), ``located`` (C, n, K).
    Pose c's answers equal those of ``describing_matrix(links[c], obstacles)`` (the same
    solves, certified the same way; tested to 1e-9).
    """

    values: NDArray[np.float64]
    beta: NDArray[np.float64]
    mu: NDArray[np.float64]
    slack: NDArray[np.float64]
    link_points: NDArray[np.float64]
    obstacle_points: NDArray[np.float64]
    located: NDArray[np.bool_]
    gradient: NDArray[np.float64]
    sizes: tuple[tuple[int, ...], tuple[int, ...]]
    form: str
    backend: str

    @property
    def value(self) -> NDArray[np.float64]:
        """(C,) the minimum over all pairs at each pose (eq. 24)."""
        return self.values.reshape(self.values.shape[0], -1).min(axis=1)

    @property
    def argmin(self) -> NDArray[np.int64]:
        """(C, 2) the minimising (link, obstacle) pair at each pose; the first on ties."""
        flat = self.values.reshape(self.values.shape[0], -1).argmin(axis=1)
        return np.stack(np.unravel_index(flat, self.values.shape[1:]), axis=1)

    def pose(self, c: int) -> DescribingMatrix:
        """Pose c's answers as the :class:`DescribingMatrix` of a single call."""
        return DescribingMatrix(
            self.values[c], self.beta[c], self.mu[c], self.slack[c], self.link_points[c],
            self.obstacle_points[c], self.located[c], self.gradient[c], self.sizes, self.form,
            self.backend)


_CHUNK = 64  # poses per call of the mapped cold Function (one Function per pair shape)


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


# Threads a stack's Functions run on (CasADi's "thread" map: each thread its own memory and
# its own share of the pairs; the answers do not depend on it, tested). Two at most: the
# machines this is measured on have two cores.
_THREADS = max(1, min(2, _usable_cores()))


def _threaded(build: Callable[[int], ca.Function], total: int, shared: Sequence[int] = (),
              compiled: tuple[Any, ...] | None = None) -> Buffered:
    """``build(part)`` for ``total / _THREADS`` items, mapped over the threads (inputs and
    outputs side by side, as one Function of ``total`` items would have them); the inputs
    ``shared`` are the same for every thread. ``compiled``: the part is generated C code,
    cached under this key (the problem's shape; the threads then run the compiled part)."""
    # Generated code calls its inner Functions on one memory, so two threads in one compiled
    # daqp conic would share its workspace (measured: wrong answers): compiled runs one thread.
    threads = _THREADS if total % _THREADS == 0 and compiled is None else 1
    count = total // threads
    part = _compiled("describing_stack", (*compiled, count), lambda: build(count)) \
        if compiled is not None else build(count)
    if threads == 1:
        return Buffered(part)
    return Buffered(part.map(f"{part.name()}_threads", "thread", threads, list(shared), []))


def _stack_chunk(poses: int) -> int:
    """Poses per call of a stack's Function: one of a few fixed sizes, so that a compiled
    stack builds at most three libraries per shape whatever the number of poses."""
    return 64 if poses >= 64 else 8 if poses >= 8 else 1


@functools.lru_cache(maxsize=16)
def _cold_map(n, nk, s, k, p, form, sizes, chunk: int, moving: bool,
              compiled: bool = False) -> Buffered:
    """Every pair of ``chunk`` poses cold at once (:func:`_cold_function`, ``stage="full"``:
    the geometric candidate, daqp only where it is not certified), pose-major, each pose's
    pairs in :func:`describing_matrix`'s order; the obstacles are shared unless ``moving``.
    Callers hold ``_MAP_LOCK`` while they use it."""

    def build(count: int) -> ca.Function:
        if moving:
            pairs = tuple((c * n + i, c * nk + j) for c in range(count) for i in range(n)
                          for j in range(nk))
            all_sizes = (sizes[0] * count, sizes[1] * count)
        else:
            pairs = tuple((c * n + i, j) for c in range(count) for i in range(n)
                          for j in range(nk))
            all_sizes = (sizes[0] * count, sizes[1])
        return _cold_function(count * n, nk * (count if moving else 1), s, k, p, form,
                              all_sizes, pairs, "full")

    return _threaded(build, chunk, () if moving else (1,),
                     compiled=(n, nk, s, k, p, form, sizes, moving) if compiled else None)


_MAP_LOCK = threading.Lock()


def describing_stack(
    links: Any, obstacles: Any, *, form: Form = "paper", backend: str | None = None,
    compiled: bool = False,
) -> DescribingBatch:
    """J_ij (eq. 24) of n links at C poses against K obstacles, in one call.

    The batch behind clearance maps and sampling-based planners: every pose is solved cold
    (nothing is carried from pose to pose or from call to call), ``_CHUNK`` poses at a time
    in one CasADi Function call (:func:`_cold_function` mapped over the poses: one native
    daqp solve, an exact re-solve on its basis and the certificate per pair), so the time
    per pair falls as C grows. A pose whose answers are not all exact and certified is
    solved again on its own by :func:`describing_matrix`'s general path.

    Args:
        links: (C, n, s, p) link vertices, p = 2 or 3 (every link with s vertices; repeat a
            vertex to pad).
        obstacles: K point sets (k_j, p), the same at every pose, or a (C, K, k, p) array of
            obstacles that move with the pose.
        form, backend: as in :func:`describing_function`; other back-ends than ``"daqp"``
            solve pose by pose.
        compiled: run the stack's Function as generated C (see :func:`describing_matrix`;
            compiled once per shape and chunk size, at most three sizes).

    Raises:
        InputError: bad shapes or non-finite points (naming the argument), bad form or
            back-end.
        SolverError: as :func:`describing_matrix`.
    """
    _check_form(form)
    name = _check_backend(backend)
    try:
        hp = np.asarray(links, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("links: not an array of numbers") from None
    if hp.ndim != 4 or hp.shape[0] == 0 or hp.shape[1] == 0 or hp.shape[2] == 0 \
            or hp.shape[3] not in (2, 3):
        raise InputError(f"links: expected a (poses, links, vertices, p) array with p = 2 or 3, "
                         f"got shape {hp.shape}")
    if not np.isfinite(hp).all():
        c = int(np.flatnonzero(~np.isfinite(hp).reshape(hp.shape[0], -1).all(axis=1))[0])
        raise InputError(f"links: non-finite coordinate at pose {c}")
    poses, n, s, p = hp.shape
    moving = isinstance(obstacles, np.ndarray) and obstacles.ndim == 4
    if moving:
        fp = np.asarray(obstacles, dtype=np.float64)
        if fp.shape[0] != poses or fp.shape[1] == 0 or fp.shape[2] == 0 or fp.shape[3] != p:
            raise InputError(f"obstacles: expected a ({poses}, K, k, {p}) array, got shape "
                             f"{fp.shape}")
        if not np.isfinite(fp).all():
            raise InputError("obstacles: non-finite coordinate")
        ksizes = (fp.shape[2],) * fp.shape[1]
    else:
        if len(obstacles) == 0:
            raise InputError("obstacles: need at least one obstacle vertex set")
        fs = [as_points(f"obstacles[{j}]", f, dim=p) for j, f in enumerate(obstacles)]
        ksizes = tuple(f.shape[0] for f in fs)
        fp = _pad(fs, max(ksizes))
    sizes = ((s,) * n, ksizes)
    nk, k = len(ksizes), max(ksizes)
    one = (lambda c: fp[c]) if moving else (lambda c: fp)
    if name != "daqp" or not _native_applies(s, k, p, compiled):
        return _stack_results([solve_padded(hp[c], one(c), sizes, form=form, backend=name)
                               for c in range(poses)], sizes, form, name)
    pairs = n * nk
    dims = _packed_dims(s, k, p, form)
    packed = np.empty((poses, pairs, sum(dims)))
    good = np.zeros((poses, pairs), dtype=bool)
    chunk = _stack_chunk(poses)
    with _MAP_LOCK:
        # every pair cold: its geometric candidate, daqp where that is not certified
        buf = _cold_map(n, nk, s, k, p, form, sizes, chunk, moving, compiled)
        if not moving:
            buf.args[1][:] = fp.reshape(-1, p)
        for start in range(0, poses, chunk):
            stop = min(start + chunk, poses)
            buf.args[0][:] = _padded_block(hp, start, stop, chunk).reshape(-1, p)
            if moving:
                buf.args[1][:] = _padded_block(fp, start, stop, chunk).reshape(-1, p)
            out = buf()
            if buf.failed:  # a native solve failed inside generated code: these poses alone
                continue
            good[start:stop] = np.ravel(out[0]).reshape(chunk, pairs)[: stop - start] > 0.5
            packed[start:stop] = out[1].reshape(chunk, pairs, -1)[: stop - start]
    accepted = good.all(axis=1)
    parts, start = [], 0
    for dim in dims:
        parts.append(packed[:, :, start : start + dim].reshape(poses, n, nk, dim))
        start += dim
    values, beta, mu, located, link, obstacle, gradient, slack = parts
    batch = DescribingBatch(values[..., 0], beta, mu, slack, link, obstacle,
                            located[..., 0] > 0.5, gradient, sizes, form, name)
    for c in np.flatnonzero(~accepted):  # solved again on their own, as a single call would
        m = solve_padded(hp[c], one(c), sizes, form=form, backend=name)
        for field_name in ("values", "beta", "mu", "slack", "link_points", "obstacle_points",
                           "located", "gradient"):
            getattr(batch, field_name)[c] = getattr(m, field_name)
    return batch


def _padded_block(a: NDArray[np.float64], start: int, stop: int, size: int
                  ) -> NDArray[np.float64]:
    """a[start:stop], its last row repeated up to ``size`` rows."""
    block = a[start:stop]
    if stop - start < size:
        block = np.concatenate([block, np.repeat(block[-1:], size - (stop - start), axis=0)])
    return block


def _stack_results(ms: list[DescribingMatrix], sizes, form: str, backend: str
                   ) -> DescribingBatch:
    return DescribingBatch(*(np.stack([getattr(m, f) for m in ms]) for f in (
        "values", "beta", "mu", "slack", "link_points", "obstacle_points", "located",
        "gradient")), sizes, form, backend)


def _stacked(sets, dim):
    """All sets as one (count, size, p) array when they share a shape (finiteness not yet
    checked); (None, dim) otherwise, and the per-set path names what is wrong."""
    try:
        arr = np.asarray(sets, dtype=np.float64)
    except (TypeError, ValueError):
        return None, dim
    if (arr.ndim != 3 or arr.shape[1] == 0 or arr.shape[2] not in (2, 3)
            or (dim is not None and arr.shape[2] != dim)):
        return None, dim
    return arr, arr.shape[2]


def solve_padded(
    hp: NDArray[np.float64], fp: NDArray[np.float64],
    sizes: tuple[tuple[int, ...], tuple[int, ...]], *, form: str = "paper",
    backend: str = DEFAULT_BACKEND, workspace: DescribingWorkspace | None = None,
) -> DescribingMatrix:
    """The all-pairs solve behind :func:`describing_matrix`, for data already checked.

    The control loop's entry point: ``hp`` (n, s_max, p) and ``fp`` (K, k_max, p) are finite,
    padded by repeating each set's last vertex (``sizes`` gives the true counts), and ``form``
    and ``backend`` are valid; nothing is validated again. The LP data, the unpacking of the
    dual and the optimality certificate are CasADi Functions (:class:`_Batch`), so the Python
    work per call is the loop of daqp solves.
    """
    if backend == "daqp" and workspace is not None:
        batch = _batch(hp.shape[0], fp.shape[0], hp.shape[1], fp.shape[1], hp.shape[2], form,
                       sizes, workspace.compiled)
        fast = batch.warm(hp, fp, workspace)
        if fast is not None:
            return fast
    return _solve_general(hp, fp, sizes, form, backend, workspace)


def _solve_general(hp, fp, sizes, form, backend, workspace,
                   cold_tried: bool = False) -> DescribingMatrix:
    """:func:`solve_padded` past the warm fast path: each pair's LP by its back-end
    (``cold_tried``: the cold native path was tried already, where it applies)."""
    n, s, p = hp.shape
    nk, k, _ = fp.shape
    batch = _batch(n, nk, s, k, p, form, sizes)
    native = (not cold_tried and backend == "daqp" and workspace is None
              and _native_applies(s, k, p, False))
    if native:
        fast = batch.cold(hp, fp)
        if fast is not None:
            return fast
    batch.set_points(hp, fp)
    if backend == "daqp":  # Python's daqp.solve pair by pair (warm started with a workspace)
        batch.solve_daqp(workspace)
    else:
        batch.solve_each(backend, hp, fp)
    score = batch.certify()
    bad = ~(np.isfinite(score) & (score <= 1.0)) | ~np.isfinite(batch.values)
    if bad.any():
        # The dual back-ends' weights carry their regularisation (see _REG): re-solve eq. 17-18
        # exactly on their support. Right answers then pass; wrong ones still fail.
        for pair in np.flatnonzero(bad):
            i, j = divmod(int(pair), nk)
            batch.polish(int(pair), hp[i], fp[j])
        score = batch.certify()
        bad = ~(np.isfinite(score) & (score <= 1.0)) | ~np.isfinite(batch.values)
    if bad.any() and backend in _DUAL_BACKENDS:
        # Where the regularised dual's optimum is not the LP's (|z'| large: a pair separated
        # by a plane through the origin by a thin margin, J near its jump to 2), solve the
        # pair again, exactly, on the primal.
        for pair in np.flatnonzero(bad):
            i, j = divmod(int(pair), nk)
            batch.store(pair, BACKENDS[_FALLBACK](hp[i, : sizes[0][i]], fp[j, : sizes[1][j]],
                                                  form, (i, j)), sizes[0][i], sizes[1][j])
            batch.exact[pair] = True  # the simplex's vertex
        score = batch.certify()
        bad = ~(np.isfinite(score) & (score <= 1.0)) | ~np.isfinite(batch.values)
    if backend == "daqp" and not bad.any():
        _make_exact(batch, hp, fp, sizes, form)
    if bad.any():
        pair = int(np.flatnonzero(bad)[0])
        status = batch.failed.get(pair, "answer fails the optimality check (primal residual or "
                                  "duality gap above 1e-7)")
        raise SolverError(backend, status, divmod(pair, nk))
    return batch.result(backend)


def _trivial_best(hp, fp, sizes) -> NDArray[np.float64]:
    """(n, K) the best paper-form primal vertex with at most one weight (see
    :func:`_trivial_vertex`): 2, or 1 - sum h_s for a link vertex h_s <= 0, or 1 + sum f_k
    for an obstacle vertex f_k >= 0 (the padding repeats real vertices)."""
    link = np.where((hp <= 0.0).all(axis=2), 1.0 - hp.sum(axis=2), np.inf).min(axis=1)
    obstacle = np.where((fp >= 0.0).all(axis=2), 1.0 + fp.sum(axis=2), np.inf).min(axis=1)
    return np.minimum(2.0, np.minimum(link[:, None], obstacle[None, :]))


def _make_exact(batch: _Batch, hp, fp, sizes, form: str) -> None:
    """Every certified daqp answer of ``batch`` made an exact LP vertex, or re-solved exactly.

    The certificate accepts an answer within 1e-7 of the optimum; daqp's regularised answer
    of a degenerate or nearly degenerate pair can sit that far off (measured: J = 2^-24 for a
    point on a vertex of a set whose other vertex lies 2^-24 away, J 8e-9 above the optimum
    for a triangle with a vertex 7e-8 of the scene's size outside its opposite edge), and
    which of the package's paths answered would then show in the last digits. So a pair is
    kept only where its answer is exact: re-solved on daqp's active set
    (:func:`_exact_resolve`, in :meth:`_Batch.solve_daqp`), or (paper form) the certified
    one-weight vertex, whose value is then that vertex's objective exactly. Any other pair is
    solved again by the exact primal simplex (:data:`_FALLBACK`, tolerances 1e-10), and its
    answer taken where it passes the certificate."""
    values = batch.inputs[0][:, 0]
    exact = batch.exact.copy()
    if form == "paper":
        best = _trivial_best(hp, fp, sizes).reshape(-1)
        hit = ~exact & (values >= best - _GAP_TOL)
        values[hit] = best[hit]
        exact |= hit
    todo = np.flatnonzero(~exact)
    if todo.size == 0:
        return
    saved = [inp[todo].copy() for inp in batch.inputs]
    for pair in todo:
        i, j = divmod(int(pair), batch.nk)
        batch.store(pair, BACKENDS[_FALLBACK](hp[i, : sizes[0][i]], fp[j, : sizes[1][j]], form,
                                              (i, j)), sizes[0][i], sizes[1][j])
    score = batch.certify()
    bad = todo[~(np.isfinite(score[todo]) & (score[todo] <= 1.0))]
    if bad.size:  # the simplex's answer failed: the certified daqp answer stands
        rows = np.searchsorted(todo, bad)
        for inp, old in zip(batch.inputs, saved, strict=True):
            inp[bad] = old[rows]
        batch.certify()


class _Batch:
    """CasADi Functions and buffers for all n x K pairs of one shape (see solve_padded).

    ``data``: vertices -> the conditioned dual rows A of every pair and the bounds;
    ``unpack``: daqp's (z, multipliers) -> J, beta, mu, slack, |z'|, w, dual infeasibility;
    ``finish``: -> the certificate score (<= 1 certifies), the padding folded back, critical
    points and the gradient. Arrays are laid out pair-major (pair = i * K + j).
    """

    def __init__(self, n, nk, s, k, p, form, sizes, compiled: bool = False) -> None:
        self.n, self.nk, self.s, self.k, self.p, self.form = n, nk, s, k, p, form
        self.compiled = compiled
        self.pairs, self.m = n * nk, s + k
        self.ns = p + 2 if form == "paper" else p
        data, unpack, finish = _batch_functions(n, nk, s, k, p, form, sizes)
        self.data, self.unpack, self.finish = Buffered(data), Buffered(unpack), Buffered(finish)
        self._sizes_key = (n, nk, s, k, p, form, sizes)
        self._vertex: Buffered | None = None  # built on the first warm call
        self._warm: Buffered | None = None
        self._full: Buffered | None = None  # built on the first cold call
        self._uniform = set(sizes[0]) == {s} and set(sizes[1]) == {k}
        dims = _packed_dims(s, k, p, form)
        self._fields = np.cumsum((0, *dims)).tolist()
        self.hess = _REG * np.eye(p + 2)
        self.g = np.r_[np.zeros(p), -1.0, -1.0]
        self.key = (n, nk, s, k, p, form)
        self.sizes = sizes
        # Pair-major views of the buffers (a (dim, pairs) CasADi matrix is a C-ordered
        # (pairs, dim) array; with one pair the buffer is flat, hence the reshapes).
        self.z = self.unpack.args[2].reshape(self.pairs, p + 2)
        self.lam = self.unpack.args[3].reshape(self.pairs, p + 2 + self.m)
        fa = self.finish.args
        dims = (1, s, k, self.ns, 1, p, 1)  # values, beta, mu, slack, znorm, w, viol
        self.inputs = [fa[2 + i].reshape(self.pairs, d) for i, d in enumerate(dims)]

    @property
    def vertex(self) -> Buffered:
        if self._vertex is None:
            self._vertex = Buffered(_vertex_function(*self._sizes_key))
            self._vertex.args[0][:] = self.data.args[0]
            self._vertex.args[1][:] = self.data.args[1]
        return self._vertex

    def set_points(self, hp, fp) -> None:
        bufs = (self.data, self.unpack, self.finish)
        for buf in bufs if self._vertex is None else (*bufs, self._vertex):
            buf.args[0][:] = hp.reshape(-1, self.p)
            buf.args[1][:] = fp.reshape(-1, self.p)
        self.inputs[6][:] = 0.0  # dual infeasibility: only the daqp path sets it
        self.failed: dict[int, str] = {}  # pair -> the dual back-end's failure status
        self.exact = np.zeros(self.pairs, dtype=bool)  # an exact vertex, verified optimal

    def solve_daqp(self, workspace) -> None:
        todo: Any = range(self.pairs)
        m, nz = self.m, self.p + 2
        if workspace is not None:
            workspace.reset(self.key, self.pairs, nz, m)
            vertex = self.vertex
            vertex.args[2].reshape(-1)[:] = workspace.basis.reshape(-1)
            ok, z, lam, scale = vertex()
            self.z[:] = z.reshape(self.pairs, nz)
            self.lam[:] = lam.reshape(self.pairs, nz + m)
            self.unpack.args[4][...] = scale
            todo = np.flatnonzero(np.ravel(ok) < 0.5)
            workspace.stats["vertex"] += self.pairs - len(todo)
        if len(todo):
            a, bu, bl, scale = self.data()
            self.unpack.args[4][...] = scale
        for pair in todo:
            rows = a[pair * m : (pair + 1) * m]
            if workspace is None:
                x, _, flag, info = daqp.solve(self.hess, self.g, rows, bu, bl, **_DAQP)
            else:
                x, _, flag, info = workspace.solve(pair, self.hess, self.g, rows, bu, bl,
                                                   self.key)
            if flag < 1:  # left to the exact fallback (solve_padded); NaN fails the certificate
                self.failed[pair] = f"exitflag {flag}"
                x, info = np.full(self.p + 2, np.nan), {"lam": np.full(self.lam.shape[1], np.nan)}
            self.z[pair] = x
            self.lam[pair] = info["lam"]
        self.exact[:] = True
        unpacked = self.unpack()
        idx = np.asarray(todo, dtype=int)
        suspect = idx[~(np.ravel(unpacked[6])[idx] <= _EXACT_VIOL)]
        if suspect.size:
            # daqp's z outside the dual's feasible set by more than rounding: its tolerances
            # act on its own scaled problem, and at a degenerate optimum it can stop on a
            # wrong face (measured: 6e-8 outside at a contact, J = 2^-24 for 0). Re-solved
            # exactly on daqp's active set; where that vertex is not optimal the pair is
            # left to the exact primal (:func:`_make_exact`).
            ok, z, lam = _exact_resolve(a.reshape(self.pairs, m, nz)[suspect], bu, bl,
                                        self.lam[suspect])
            self.z[suspect[ok]], self.lam[suspect[ok]] = z[ok], lam[ok]
            self.exact[suspect[~ok]] = False
            unpacked = self.unpack()
        for target, v in zip(self.inputs, unpacked, strict=True):
            target.reshape(-1)[:] = v.reshape(-1)

    def solve_each(self, backend, hp, fp) -> None:
        solve = BACKENDS[backend]
        for pair in range(self.pairs):
            i, j = divmod(pair, self.nk)
            try:
                self.store(pair, solve(hp[i], fp[j], self.form, (i, j)), self.s, self.k)
            except SolverError as exc:
                if backend not in _DUAL_BACKENDS:
                    raise
                self.failed[pair] = exc.status  # left to the exact fallback, as for daqp
                self.store(pair, (np.nan, 0.0, 0.0, np.nan, 0.0, np.nan), self.s, self.k)

    def store(self, pair, sol, si, kj) -> None:
        """Put one pair's (value, beta, mu, slack, |z|, w) into the certificate's inputs."""
        values, beta, mu, slack, znorm, w, viol = self.inputs
        values[pair], beta[pair], mu[pair] = sol[0], 0.0, 0.0
        beta[pair, :si], mu[pair, :kj] = sol[1], sol[2]
        slack[pair], znorm[pair], w[pair] = sol[3], sol[4], sol[5]
        viol[pair] = sol[6] if len(sol) > 6 else 0.0  # dual back-ends report it

    def polish(self, pair, h, f) -> None:
        """Replace one pair's (beta, mu, slack) by :func:`_polish` of them (h, f padded)."""
        _, beta, mu, slack, *_ = self.inputs
        beta[pair], mu[pair], slack[pair] = _polish(h, f, self.form, beta[pair], mu[pair],
                                                    slack[pair])

    @property
    def values(self):
        return self.inputs[0][:, 0]

    def certify(self):
        self._out = self.finish()
        return self._out[0]

    def cold(self, hp, fp) -> DescribingMatrix | None:
        """Every pair cold in one Function call (:func:`_cold_function`, ``stage="full"``),
        or None where any answer is not exact and certified (the caller then takes the
        general path).

        Each pair: its geometric candidate (:func:`_pair_candidate`, no LP) and, only where
        that is not certified, one native daqp solve, an exact re-solve on its basis and the
        certificate (:func:`_pair_daqp`). Non-finite points fail, so the caller may try this
        before validating them."""
        if self._full is None:
            self._full = Buffered(self._cold_functions())
        args = self._full.args
        args[0][:] = hp.reshape(-1, self.p)
        args[1][:] = fp.reshape(-1, self.p)
        good, packed = self._full()
        if self._full.failed or np.count_nonzero(good) < self.pairs:
            return None
        return self._result_from_pairs(packed.reshape(self.pairs, -1).copy(), "daqp")

    def _cold_functions(self) -> ca.Function:
        key = (*self._sizes_key, None, "full")
        if self.compiled:
            return _compiled("describing_cold", key, lambda: _cold_function(*key))
        return _cold_function(*key)

    def _result_from_pairs(self, packed, backend: str) -> DescribingMatrix:
        """The DescribingMatrix of (pairs, fields) packed answers (see :func:`_packed_dims`),
        its arrays views of ``packed`` (which the caller hands over)."""
        a = packed.reshape(self.n, self.nk, -1)
        o = self._fields
        return DescribingMatrix(
            a[..., 0], a[..., o[1] : o[2]], a[..., o[2] : o[3]], a[..., o[7] : o[8]],
            a[..., o[4] : o[5]], a[..., o[5] : o[6]], a[..., o[3]] > 0.5, a[..., o[6] : o[7]],
            self.sizes, self.form, backend)

    def warm(self, hp, fp, workspace: DescribingWorkspace) -> DescribingMatrix | None:
        """All pairs from their last bases in one call, or None where any basis is stale
        or an answer fails its certificate (the caller then takes the general path)."""
        if workspace._key != self.key or workspace.basis is None:
            return None
        if self._warm is None:
            key = self._sizes_key
            self._warm = Buffered(_compiled("describing_warm", key, lambda: _warm_function(*key))
                                  if self.compiled else _warm_function(*key))
        args = self._warm.args
        args[0][:] = hp.reshape(-1, self.p)
        args[1][:] = fp.reshape(-1, self.p)
        args[2].reshape(-1)[:] = workspace.basis.reshape(-1)
        accepted, packed = self._warm()
        if self._warm.failed or not accepted[()] > 0.5:
            return None
        workspace.stats["vertex"] += self.pairs
        return self._packed_result(packed, "daqp")

    def _packed_result(self, packed, backend: str) -> DescribingMatrix:
        """The DescribingMatrix of the warm Function's packed output (copied)."""
        flat = packed.copy()
        # values, then finish's outputs but the score, each (dim, pairs) column-major, i.e.
        # (pairs, dim) C-ordered; the folded beta and mu have the padded sizes.
        parts, start = [], 0
        for dim in (1, self.s, self.k, 1, self.p, self.p, self.p, self.ns):
            parts.append(flat[start : start + dim * self.pairs])
            start += dim * self.pairs
        return self._result(parts[0], parts[1:], backend, copy=False)

    def result(self, backend: str) -> DescribingMatrix:
        values = self.inputs[0]
        if self.form == "paper":
            # J lies in [0, 2] (eq. 19-20); a certified value clipped into it is no further
            # from J. daqp's regularised answer of a degenerate pair (J = 2, contact) can
            # stand ~1e-12 outside.
            values = np.clip(values, 0.0, 2.0)
        unit = float(np.ravel(self.unpack.args[4])[0]) if self.form == "l1" else 1.0
        values = np.where(np.abs(values) <= _CONTACT * unit, 0.0, values)  # _contact_snapped
        return self._result(values, self._out[1:], backend)

    def _result(self, values, out, backend: str, copy: bool = True) -> DescribingMatrix:
        """The DescribingMatrix of (values, finish's outputs); ``copy=False`` when they are
        already private (views of one fresh copy) rather than the Functions' buffers."""
        beta, mu, located, link, obstacle, gradient, slack = out
        n, nk = self.n, self.nk

        def own(a, *shape):
            a = a.reshape(n, nk, *shape)
            return a.copy() if copy else a

        return DescribingMatrix(
            own(values), own(beta, self.s), own(mu, self.k), own(slack, self.ns),
            own(link, self.p), own(obstacle, self.p), located.reshape(n, nk) > 0.5,
            own(gradient, self.p), self.sizes, self.form, backend)


_THREAD = threading.local()


def _batch(n, nk, s, k, p, form, sizes, compiled: bool = False) -> _Batch:
    """The :class:`_Batch` of a shape, one per thread: its buffers are written and read
    around each Function call, so two threads sharing one would mix their scenes (measured:
    wrong J and failed certificates with 4 threads). The Functions themselves are shared."""
    cache = getattr(_THREAD, "batches", None)
    if cache is None:
        cache = _THREAD.batches = {}
    key = (n, nk, s, k, p, form, sizes, compiled)
    batch = cache.get(key)
    if batch is None:
        if len(cache) >= 32:  # a bound, as the lru_cache it replaces had
            cache.clear()
        batch = cache[key] = _Batch(*key)
    return batch


_COMPILED: dict[tuple[str, Any], ca.Function] = {}
_COMPILE_LOCK = threading.Lock()


def _native_build_flags() -> tuple[list[str], list[str]]:
    """Include folders and libraries for generated code that calls CasADi's daqp: the headers
    and the static daqp library that ship in the casadi wheel (so the library needs nothing
    at run time)."""
    root = Path(ca.__file__).resolve().parent
    static = root / "libdaqpstat.a"
    link = [str(static)] if static.exists() else [f"-L{root}", f"-Wl,-rpath,{root}", "-ldaqp"]
    return [str(root / "include")], link


_FAILED_SOLVE = re.compile(r"\n\s*if \(!d_qp\.success\) \{\s*return -1;\s*\}")


def _solver_failure_kept(source: str) -> str:
    """Generated C in which a failed daqp solve does not abort the whole Function.

    CasADi's generated conic returns an error when the solver reports no optimum (whatever
    ``error_on_fail``), which would fail every pair of the call for one bad pair (measured:
    daqp's iteration limit on one pair in ~10^5, ending a 64-pose chunk). Without the check
    the generated code does as the VM does with ``error_on_fail=False``: the pair's iterate
    goes to its certificate, which refuses it, and that pair alone is solved again."""
    return _FAILED_SOLVE.sub("", source)


def _compiled(name: str, key: tuple[Any, ...], build: Callable[[], ca.Function]) -> ca.Function:
    """The Function ``build()`` code-generated to C, compiled and loaded (opt-in: a first
    compile costs seconds). Cached in this process and on disk (:mod:`planner._compile`)
    under a key of ``name``, ``key`` (the shape), the daqp settings and the package's
    sources, so a later process loads it without building the CasADi expressions."""
    with _COMPILE_LOCK:
        fn = _COMPILED.get((name, key))
        if fn is not None:
            return fn
        lib = library_key("describing", name, repr(key), repr(sorted(_NATIVE_DAQP.items())))
        loaded = load_library(lib, (name,))
        if loaded is None:
            inner = build()
            ins = inner.mx_in()
            outer = ca.Function(name, ins, inner.call(ins), inner.name_in(), inner.name_out())
            include, link = _native_build_flags()
            # -O1: the hulls' long straight-line Functions compile ~2x faster than at -O2
            # (as the control step's, planner.step), and these small ones run as fast.
            loaded = compile_functions([outer], lib, include_dirs=include, link=link,
                                       patch=_solver_failure_kept, optimize="-O1")
        fn = _COMPILED[(name, key)] = loaded[0]
        return fn


def _fold(weights: ca.SX, size: int, padded: int) -> ca.SX:
    """Weights of a set padded from ``size`` to ``padded`` points, the padding's weight moved
    onto the repeated last point (CasADi slices of 1 x 1 matrices misbehave: no empty slices)."""
    parts = [weights[i] for i in range(size - 1)]
    parts.append(ca.sum1(weights[size - 1 : padded]) if padded > 1 else weights[0])
    parts += [ca.SX(0.0)] * (padded - size)
    return ca.vertcat(*parts)


def _trivial_vertex(h, f, si: int, kj: int):
    """(objective, beta, mu, y) of the best primal vertex of eq. 16-18 (paper form) with at most
    one nonzero weight; h (p, s) and f (p, k) hold points as columns, of which the first si
    and kj are the sets' own (the rest repeat them). O(s + k) expressions: the choice is a
    one-hot chain (the first candidate reaching the minimum), not a chain of vector selects."""
    p, s, k = h.shape[0], h.shape[1], f.shape[1]
    cand = []  # (objective, y) of beta = e_a, then mu = e_c
    for a in range(si):
        cand.append((ca.if_else(ca.mmax(h[:, a]) <= 0.0, 1.0 - ca.sum1(h[:, a]), ca.inf),
                     ca.vertcat(-h[:, a], 0.0, 1.0)))
    for c in range(kj):
        cand.append((ca.if_else(ca.mmin(f[:, c]) >= 0.0, 1.0 + ca.sum1(f[:, c]), ca.inf),
                     ca.vertcat(f[:, c], 1.0, 0.0)))
    best = ca.fmin(2.0, ca.mmin(ca.vertcat(*(o for o, _ in cand))))
    taken = ca.SX(0.0)
    picks = []
    for obj, _ in cand:
        pick = ca.if_else(ca.logic_and(obj <= best, taken == 0.0), 1.0, 0.0)
        taken = taken + pick
        picks.append(pick)
    y = (1.0 - taken) * ca.vertcat(ca.DM.zeros(p), 1.0, 1.0)
    for pick, (_, yc) in zip(picks, cand, strict=True):
        y = y + pick * yc
    beta = ca.vertcat(*picks[:si], ca.DM.zeros(s - si))
    mu = ca.vertcat(*picks[si:], ca.DM.zeros(k - kj))
    return best, beta, mu, y


def _conditioning_sx(h: ca.SX, f: ca.SX, form: str):
    """:func:`_conditioning` on (p, *) matrices of points as columns: (centre, scale)."""
    pts = ca.horzcat(h, f)
    p = pts.shape[0]
    if form == "l1":
        centre = ca.sum2(pts) / pts.shape[1]
    else:
        centre = ca.DM.zeros(p, 1)
    scale = ca.fmax(ca.mmax(ca.fabs(pts - ca.repmat(centre, 1, pts.shape[1]))),
                    _EXTENT_FLOOR * ca.mmax(ca.fabs(pts)))  # see _conditioning
    return centre, ca.if_else(scale > 0, scale, 1.0)


@functools.lru_cache(maxsize=32)
def _batch_functions(n, nk, s, k, p, form, sizes, trivial: bool = True):
    """(data, unpack, finish) Functions of :class:`_Batch`. ``trivial=False`` leaves the
    one-weight primal vertices out of the certificate: the warm path's multipliers are exact
    and need no stand-in (a sixth of the instructions of the paper form's warm Function)."""
    m, pairs = s + k, n * nk
    ns = p + 2 if form == "paper" else p
    # Points enter as (p, count) matrices so that a C-ordered (count, p) array fills them.
    ht, ft = ca.SX.sym("h", p, n * s), ca.SX.sym("f", p, nk * k)
    centre, scale = _conditioning_sx(ht, ft, form)
    hc = (ht - ca.repmat(centre, 1, n * s)) / scale
    fc = (ft - ca.repmat(centre, 1, nk * k)) / scale
    blocks = []
    for i in range(n):
        link = ca.vertcat(hc[:, i * s : (i + 1) * s], ca.DM.ones(1, s), ca.DM.zeros(1, s))
        for j in range(nk):
            obs = ca.vertcat(-fc[:, j * k : (j + 1) * k], ca.DM.zeros(1, k), ca.DM.ones(1, k))
            blocks.append(ca.horzcat(link, obs))
    a_t = ca.horzcat(*blocks)  # (p + 2, pairs * m): row r of pair P is column P * m + r
    lower, upper = dual_bounds(form, p)
    upper_s = ca.DM(upper)
    if form == "paper":
        upper_s = ca.vertcat(scale * ca.DM.ones(p, 1), ca.DM.ones(2, 1))
    bu = ca.vertcat(upper_s, ca.DM.zeros(m, 1))
    bl = ca.vertcat(ca.DM(lower), -_INF * ca.DM.ones(m, 1))
    data = ca.Function("describing_lp_data", [ht, ft], [a_t, bu, bl, scale],
                       ["h", "f"], ["A", "bu", "bl", "scale"], {"cse": True})

    zt, lamt = ca.SX.sym("z", p + 2, pairs), ca.SX.sym("lam", p + 2 + m, pairs)
    sc = ca.SX.sym("scale")
    value_scale = sc if form == "l1" else 1.0
    values = (zt[p, :] + zt[p + 1, :]).T * value_scale
    beta = ca.fmax(lamt[p + 2 : p + 2 + s, :], 0.0)
    mu = ca.fmax(lamt[p + 2 + s :, :], 0.0)
    box = ca.vertcat(lamt[:p, :] * sc, lamt[p : p + 2, :])
    slack = ca.fmax(box, 0.0) if form == "paper" else box[:p, :]

    w = zt[:p, :] / sc if form == "paper" else zt[:p, :]
    znorm = ca.vertcat(*[ca.mmax(ca.fabs(zt[:, q])) for q in range(pairs)])
    cen, scl = _conditioning_sx(ht, ft, form)
    hc2 = (ht - ca.repmat(cen, 1, n * s)) / scl
    fc2 = (ft - ca.repmat(cen, 1, nk * k)) / scl
    lo, up = dual_bounds(form, p)
    viol = []
    for i in range(n):
        for j in range(nk):
            q = i * nk + j
            zq = zt[:, q]
            rows = ca.vertcat(hc2[:, i * s : (i + 1) * s].T @ zq[:p] + zq[p],
                              -fc2[:, j * k : (j + 1) * k].T @ zq[:p] + zq[p + 1])
            upq = ca.vertcat(scl * ca.DM.ones(p, 1), ca.DM.ones(2, 1)) if form == "paper" \
                else ca.DM(up)
            viol.append(ca.fmax(ca.mmax(rows), ca.mmax(ca.vertcat(zq - upq, ca.DM(lo) - zq))))
    unpack = ca.Function(
        "describing_unpack", [ht, ft, zt, lamt, sc],
        [values, beta, mu, slack, znorm, w, ca.vertcat(*viol)],
        ["h", "f", "z", "lam", "scale"], ["values", "beta", "mu", "slack", "znorm", "w", "viol"],
        {"cse": True})

    v_in = ca.SX.sym("values", pairs)
    b_in, m_in = ca.SX.sym("beta", s, pairs), ca.SX.sym("mu", k, pairs)
    sl_in, zn_in = ca.SX.sym("slack", ns, pairs), ca.SX.sym("znorm", pairs)
    w_in, viol_in = ca.SX.sym("w", p, pairs), ca.SX.sym("viol", pairs)
    _, scale_f = _conditioning_sx(ht, ft, form)
    vscale = scale_f if form == "l1" else 1.0
    outs = {name: [] for name in ("score", "beta", "mu", "located", "link", "obstacle", "grad",
                                  "slack")}
    for i in range(n):
        for j in range(nk):
            q = i * nk + j
            h, f = ht[:, i * s : (i + 1) * s], ft[:, j * k : (j + 1) * k]
            bq, mq, sq = b_in[:, q], m_in[:, q], sl_in[:, q]
            resid = ca.mmax(ca.fabs(h @ bq - f @ mq + sq[:p])) / scale_f
            sb, sm = ca.sum1(bq), ca.sum1(mq)
            if form == "paper":
                err = ca.fmax(resid, ca.fmax(ca.fabs(sb + sq[p] - 1), ca.fabs(sm + sq[p + 1] - 1)))
                err = ca.fmax(err, ca.fmax(-ca.mmin(sq), 0.0))
                objective = ca.sum1(sq)
            else:
                err = ca.fmax(resid, ca.fmax(ca.fabs(sb - 1), ca.fabs(sm - 1)))
                objective = ca.sum1(ca.fabs(sq))
            gap = ca.fabs(objective - v_in[q]) / ca.fmax(vscale, ca.fabs(v_in[q]))
            # Fixed tolerances. They used to grow with the regularisation, 10 _REG |z'| (and
            # |z'|^2 for the gap): with |z'| ~ 400 that let J = 0.0002 through for a true 2 (a
            # point and a tiny set 1300 units from the origin, where the regularised optimum is
            # not the LP's). _polish takes the regularisation out of right answers instead.
            score = ca.fmax(ca.fmax(err / _FEAS_TOL, gap / _GAP_TOL), viol_in[q] / _FEAS_TOL)
            si, kj = sizes[0][i], sizes[1][j]
            bf, mf, slack_out = _fold(bq, si, s), _fold(mq, kj, k), sq
            if form == "paper" and trivial:
                # A dual-feasible z bounds J from below by its objective, and any primal
                # feasible point from above. The primal vertices with at most one weight in
                # all are cheap to list (s + k + 1 of them; pairs of weights would be s k):
                # beta = mu = 0 (objective 2); beta = e_s if h_s <= 0 (1 - sum h_s: the base
                # link's vertex at the origin gives 1); mu = e_k if f_k >= 0. Where the dual
                # value reaches the best of them, that point is certified optimal and is the
                # answer: no multipliers needed (they carry the regularisation, see _REG).
                best = _trivial_vertex(h, f, si, kj)
                hit = ca.logic_and(v_in[q] >= best[0] - _GAP_TOL, viol_in[q] <= _FEAS_TOL)
                score = ca.if_else(hit, viol_in[q] / _FEAS_TOL, score)
                bf, mf = ca.if_else(hit, best[1], bf), ca.if_else(hit, best[2], mf)
                slack_out = ca.if_else(hit, best[3], sq)
                bq, mq, sb, sm = bf, mf, ca.sum1(bf), ca.sum1(mf)
            outs["score"].append(score)
            outs["slack"].append(slack_out)
            located = ca.logic_and(sb > _POINT_TOL, sm > _POINT_TOL)
            outs["beta"].append(bf)
            outs["mu"].append(mf)
            outs["located"].append(located)
            outs["link"].append(ca.if_else(located, (h @ bq) / ca.fmax(sb, _POINT_TOL),
                                           ca.DM.zeros(p, 1)))
            outs["obstacle"].append(ca.if_else(located, (f @ mq) / ca.fmax(sm, _POINT_TOL),
                                               ca.DM.zeros(p, 1)))
            outs["grad"].append(-sb * w_in[:, q])
    finish = ca.Function(
        "describing_certify", [ht, ft, v_in, b_in, m_in, sl_in, zn_in, w_in, viol_in],
        [ca.vertcat(*outs["score"]), ca.horzcat(*outs["beta"]), ca.horzcat(*outs["mu"]),
         ca.vertcat(*outs["located"]), ca.horzcat(*outs["link"]), ca.horzcat(*outs["obstacle"]),
         ca.horzcat(*outs["grad"]), ca.horzcat(*outs["slack"])],
        ["h", "f", "values", "beta", "mu", "slack", "znorm", "w", "viol"],
        ["score", "beta_folded", "mu_folded", "located", "link_points", "obstacle_points",
         "gradient", "slack_out"],
        {"cse": True})
    return data, unpack, finish


@functools.lru_cache(maxsize=32)
def _vertex_function(n, nk, s, k, p, form, sizes) -> ca.Function:
    """``(h, f, basis) -> (ok, z, lam, scale)``: :func:`_vertex_sx` for every pair at once.

    ``basis`` is (p + 2 + m, (p + 2) pairs): pair q's basis in columns q (p + 2) onwards, so
    that a C-ordered (pairs, p + 2, p + 2 + m) array fills it.
    """
    data, _, _ = _batch_functions(n, nk, s, k, p, form, sizes)
    nz, m, pairs = p + 2, s + k, n * nk
    ht, ft = ca.SX.sym("h", p, n * s), ca.SX.sym("f", p, nk * k)
    basis = ca.SX.sym("basis", nz + m, nz * pairs)
    a_t, bu, bl, scale = data(ht, ft)
    oks, zs, lams = [], [], []
    for q in range(pairs):
        z, lam, ok = _vertex_sx(a_t[:, q * m : (q + 1) * m], bu, bl,
                                basis[:, q * nz : (q + 1) * nz])
        oks.append(ok)
        zs.append(z)
        lams.append(lam)
    return ca.Function("describing_vertex", [ht, ft, basis],
                       [ca.vertcat(*oks), ca.horzcat(*zs), ca.horzcat(*lams), scale],
                       ["h", "f", "basis"], ["ok", "z", "lam", "scale"], {"cse": True})


@functools.lru_cache(maxsize=32)
def _warm_function(n, nk, s, k, p, form, sizes) -> ca.Function:
    """``(h, f, basis) -> (ok, values, score, <finish outputs but score>)``: the basis
    re-solve, unpacking and certificate of every pair in one Function (the warm fast path)."""
    _, unpack, finish = _batch_functions(n, nk, s, k, p, form, sizes, trivial=False)
    vertex = _vertex_function(n, nk, s, k, p, form, sizes)
    ht, ft = ca.SX.sym("h", p, n * s), ca.SX.sym("f", p, nk * k)
    basis = ca.SX.sym("basis", *vertex.size_in(2))
    ok, z, lam, scale = vertex(ht, ft, basis)
    unpacked = unpack(ht, ft, z, lam, scale)
    certified = finish(ht, ft, *unpacked)
    # One flag for the whole call: finite data, every basis optimal, every answer certified.
    # Counted, not max-reduced: CasADi's mmax skips NaN. Non-finite points fail here, so the
    # caller may try this before validating them.
    pairs = n * nk
    accepted = ca.logic_and(
        ca.logic_and(ca.sum1(ok > 0.5) == pairs, ca.sum1(certified[0] <= 1.0) == pairs),
        all_finite(ht, ft, unpacked[0]))
    # The result's arrays packed into one output, so that one copy serves them all.
    packed = ca.vertcat(*(ca.vec(e) for e in (unpacked[0], *certified[1:])))
    return ca.Function("describing_warm", [ht, ft, basis], [accepted, packed],
                       ["h", "f", "basis"], ["accepted", "packed"], {"cse": True})


# CasADi's daqp plugin (the daqp built into the casadi wheel) solves every pair's dual inside
# one Function: one native solve a pair and no Python between them (a Python call of
# daqp.solve costs ~4.5 us, the plugin's whole solve ~2 us). Its daqp is older than the daqp
# package's: with H = _REG I it stopped ~1e-7 outside the bounds (z = 1.00000012 for a bound
# of 1, whatever primal_tol) until its proximal mode was on; with eps_prox = 1e-6 it returns
# the package's vertex (equal to 1e-15 on the Fig. 1 pairs). Its answers are certified like
# every other one; a pair that fails goes down the Python path (polish, exact fallback).
_NATIVE_DAQP = {"primal_tol": 1e-10, "eps_prox": 1e-5}
_NATIVE = True  # False: the cold path calls daqp.solve from Python, pair by pair (as before)
# The native path's per-pair Functions grow with the dual's row block, (s + k) (p + 2) entries;
# measured against daqp.solve from Python (same run, 4 links x 3 obstacles): 0.65x the time at
# 24 entries (segments vs boxes), 0.86x at 48, 1.1x at 80 (3D boxes) and 1.6x for 256-vertex
# hulls (whose certificate the scene-level Function does in fewer instructions).
_NATIVE_MAX_ENTRIES = 48


def _native_applies(s: int, k: int, p: int, compiled: bool) -> bool:
    """Whether the cold native path is tried on pairs of s and k vertices in p dimensions:
    small sets in CasADi's VM, any size compiled (C runs the larger Functions fast)."""
    return _NATIVE and (compiled or (s + k) * (p + 2) <= _NATIVE_MAX_ENTRIES)


@functools.lru_cache(maxsize=16)
def _native_solver(m: int, nz: int) -> ca.Function:
    """CasADi's daqp conic for one pair's dual: nz = p + 2 variables, m rows."""
    return ca.conic("describing_daqp", "daqp", {"h": ca.Sparsity.dense(nz, nz),
                                                 "a": ca.Sparsity.dense(m, nz)},
                    {"error_on_fail": False, "daqp": dict(_NATIVE_DAQP)})


def _basis_from_active_sx(lam: ca.SX, nz: int) -> ca.SX:
    """The signed one-hot basis (nz + m, nz) of an active-set solver's multipliers: column b
    selects the (b + 1)-th constraint with a nonzero multiplier, signed like it (the layout
    of :func:`_vertex_sx`). With fewer than nz nonzero multipliers (a degenerate optimum)
    columns stay zero and the re-solve on it fails, as it must."""
    rows = lam.shape[0]
    active = [lam[i] != 0 for i in range(rows)]
    count, cols = ca.SX(0.0), [[] for _ in range(nz)]
    for i in range(rows):
        signed = active[i] * ca.sign(lam[i])
        for b in range(nz):
            cols[b].append(signed * (count == b))
        count = count + active[i]
    return ca.horzcat(*[ca.vertcat(*c) for c in cols])


@functools.lru_cache(maxsize=16)
def _pair_data(s: int, k: int, p: int, form: str) -> ca.Function:
    """``(h (p, s), f (p, k)) -> (A (m, p + 2), upper (p + 2))``: one pair's conditioned dual
    rows and the upper bounds of z, conditioned on the pair alone."""
    h, f = ca.SX.sym("h", p, s), ca.SX.sym("f", p, k)
    centre, scale = _conditioning_sx(h, f, form)
    hc, fc = (h - ca.repmat(centre, 1, s)) / scale, (f - ca.repmat(centre, 1, k)) / scale
    rows = ca.vertcat(ca.horzcat(hc.T, ca.DM.ones(s, 1), ca.DM.zeros(s, 1)),
                      ca.horzcat(-fc.T, ca.DM.zeros(k, 1), ca.DM.ones(k, 1)))
    upper = dual_bounds(form, p)[1]
    ub = ca.vertcat(scale * ca.DM.ones(p, 1), ca.DM.ones(2, 1)) if form == "paper" else \
        ca.DM(np.where(upper >= _INF, np.inf, upper))
    return ca.Function("describing_pair_data", [h, f], [rows, ub], ["h", "f"], ["A", "upper"],
                       {"cse": True})


def _packed_dims(s: int, k: int, p: int, form: str) -> tuple[int, ...]:
    """Sizes of a pair's packed answer: value, beta, mu, located, link point, obstacle point,
    gradient, slack (the fields of :class:`DescribingMatrix`, beta and mu padded)."""
    return (1, s, k, 1, p, p, p, p + 2 if form == "paper" else p)


@functools.lru_cache(maxsize=32)
def _pair_post(s: int, k: int, p: int, form: str, si: int, kj: int,
               trivial: bool = True) -> ca.Function:
    """``(h, f, z, lam) -> (good, exact, packed, z, lam, basis)``: one pair after daqp.

    The pair is re-solved exactly on daqp's own active set (:func:`_vertex_sx`), as the warm
    path does on a kept basis; where that vertex is optimal it replaces daqp's answer, whose
    multipliers carry the regularisation (see _REG). Degenerate optima (the paper form's
    J = 2, a link through the origin) have too few active constraints for a basis: with
    ``trivial``, daqp's answer is certified there through the one-weight primal vertices,
    and the value is that vertex's objective (exactly 2, or 1 - sum h_s); at contact (J = 0)
    daqp's value is 0 to rounding. ``exact`` is 1 in these cases; any
    other answer (a degenerate optimum that daqp's regularised answer only approximates, to
    ~1e-9) is left to ``daqp.solve`` from Python. ``good``: exact, certified and finite.
    ``packed`` holds the answer's fields (:func:`_packed_dims`); si, kj are the true vertex
    counts of the link and the obstacle (the rest repeat their last vertex).
    """
    sizes = ((si,), (kj,))
    _, unpack, finish = _batch_functions(1, 1, s, k, p, form, sizes, trivial)
    vertex = _vertex_function(1, 1, s, k, p, form, sizes)
    nz, m = p + 2, s + k
    h, f = ca.SX.sym("h", p, s), ca.SX.sym("f", p, k)
    z_d, lam_d = ca.SX.sym("z", nz), ca.SX.sym("lam", nz + m)
    basis = _basis_from_active_sx(lam_d, nz)
    ok, z_v, lam_v, scale = vertex(h, f, basis)
    z = ca.if_else(ok > 0.5, z_v, z_d)
    lam = ca.if_else(ok > 0.5, lam_v, lam_d)
    unpacked = unpack(h, f, z, lam, scale)
    certified = finish(h, f, *unpacked)
    value, exact = unpacked[0], ok > 0.5
    if form == "paper" and trivial:
        best = _trivial_vertex(h, f, si, kj)[0]
        hit = ca.logic_and(ok < 0.5, ca.logic_and(value >= best - _GAP_TOL,
                                                  unpacked[6] <= _FEAS_TOL))
        value = ca.if_else(hit, best, value)
        exact = ca.logic_or(exact, hit)
    # Contact (J = 0) is degenerate too, but there daqp's z is 0 to rounding and its
    # multipliers solve eq. 17-18 on its active set: its value is exact to 1e-12.
    unit = scale if form == "l1" else 1.0
    exact = ca.logic_or(exact, ca.fabs(value) <= 1e-12 * unit)
    good = ca.logic_and(ca.logic_and(exact, certified[0] <= 1.0), all_finite(h, f, value))
    packed = ca.vertcat(value, *certified[1:])
    return ca.Function("describing_pair_post", [h, f, z_d, lam_d],
                       [good, exact, packed, z, lam, basis],
                       ["h", "f", "z_daqp", "lam_daqp"],
                       ["good", "exact", "packed", "z", "lam", "basis"], {"cse": True})


def _first_max(values: list) -> list:
    """One-hot (as a list of 0/1 expressions) of the first entry reaching the maximum."""
    best = ca.mmax(ca.vertcat(*values))
    taken, picks = ca.SX(0.0), []
    for v in values:
        pick = ca.logic_and(v >= best, taken == 0.0)
        taken = taken + pick
        picks.append(pick)
    return picks


@functools.lru_cache(maxsize=32)
def _pair_candidate(s: int, k: int, p: int, form: str, si: int, kj: int) -> ca.Function:
    """``(h, f) -> (good, packed)``: one pair's answer from geometry alone, where it is
    certified optimal, without an LP solve.

    A dual point z = (w, lam) made feasible by construction (lam from the sets' support
    values along w) bounds J from below by lam_a + lam_b; a primal vertex of eq. 17-18 bounds
    it from above by its objective. Where the two meet (to the certificate's 1e-7), that
    vertex is the answer, exactly, with the same certificate as any other (primal and dual
    feasibility, zero gap). The candidates are cheap and often right:

    * paper form: the primal vertices with at most one weight (beta = mu = 0: J = 2; a link
      vertex h_s <= 0 or an obstacle vertex f_k >= 0: the base link through the origin gives
      1), against w = t (f_c - h_c), f_c and h_c the unit directions of the two centroids
      (they bisect the two sets from the origin), t at the kinks of lam_a + lam_b, capped by
      w <= 1. On the J bench's Fig. 4 poses this settles the pairs with J = 2 or 1.
    * l1 form: the 2^p corners of the box |w| <= 1, the best one w*, and the vertex pair
      (h_s, f_k) supporting it: Y = f_k - h_s. Right where the L1-closest points are two
      vertices (the difference has no zero coordinate).

    ``good`` = 0 elsewhere (the pair then goes to daqp); ``packed`` as :func:`_pair_post`.
    """
    h, f = ca.SX.sym("h", p, s), ca.SX.sym("f", p, k)
    hr, fr = h[:, :si], f[:, :kj]
    if form == "paper":
        best, beta, mu, y = _trivial_vertex(h, f, si, kj)
        ch, cf = ca.sum2(hr) / si, ca.sum2(fr) / kj
        direction = cf / ca.norm_2(cf) - ch / ca.norm_2(ch)
        a = ca.mmax(direction.T @ hr)
        b = ca.mmin(direction.T @ fr)
        cap = ca.mmin(ca.if_else(direction > 0, 1.0 / direction, ca.inf))
        t_a = ca.fmin(ca.if_else(a < 0, -1.0 / a, ca.inf), cap)
        t_b = ca.fmin(ca.if_else(b > 0, 1.0 / b, ca.inf), cap)

        def dual_value(t):
            ok = ca.logic_and(t < ca.inf, t >= 0)
            return ca.if_else(ok, ca.fmin(1.0, -t * a) + ca.fmin(1.0, t * b), 0.0)

        g_a, g_b = dual_value(t_a), dual_value(t_b)
        t = ca.if_else(g_a >= g_b, t_a, t_b)
        g = ca.fmax(g_a, g_b)
        w = ca.if_else(t < ca.inf, t, 0.0) * direction
        # (certified, value, beta, mu, y, w) of each candidate; the first certified one wins
        cands = [(ca.logic_and(g >= best - _GAP_TOL, all_finite(h, f, w, g)), best, beta, mu,
                  y, w)]
        if p == 2 and si <= 4:
            cands += _ray_candidates(h, f, s, k, si, kj)
        chosen = _first_true([c[0] for c in cands])
        good = sum(chosen, ca.SX(0.0)) > 0.5
        # selected with if_else, not products: 0 * NaN (a candidate that does not exist,
        # e.g. a ray parallel to a zero-length edge) is NaN
        value, beta, mu, slack, w = (
            sum((ca.if_else(pc, c[r], 0.0) for pc, c in zip(chosen, cands, strict=True)),
                ca.SX(0.0))
            for r in range(1, 6))
        sb, sm = ca.sum1(beta), ca.sum1(mu)
        located = ca.logic_and(sb > _POINT_TOL, sm > _POINT_TOL)
        link_point = ca.if_else(located, (h @ beta) / ca.fmax(sb, _POINT_TOL), ca.DM.zeros(p, 1))
        obstacle_point = ca.if_else(located, (f @ mu) / ca.fmax(sm, _POINT_TOL),
                                    ca.DM.zeros(p, 1))
    else:
        corners = [ca.DM([1.0 if (c >> i) & 1 else -1.0 for i in range(p)])
                   for c in range(2**p)]
        gs, tops, bottoms = [], [], []
        for w_c in corners:
            hw, fw = hr.T @ w_c, fr.T @ w_c
            gs.append(ca.mmin(fw) - ca.mmax(hw))
            tops.append(_first_max([hw[i] for i in range(si)]))
            bottoms.append(_first_max([-fw[i] for i in range(kj)]))
        pick = _first_max(gs)
        w = sum((pc * w_c for pc, w_c in zip(pick, corners, strict=True)), ca.DM.zeros(p, 1))
        g = sum((pc * g_c for pc, g_c in zip(pick, gs, strict=True)), ca.SX(0.0))
        beta = ca.vertcat(*[sum(pc * tp[i] for pc, tp in zip(pick, tops, strict=True))
                            for i in range(si)], ca.DM.zeros(s - si, 1))
        mu = ca.vertcat(*[sum(pc * bt[i] for pc, bt in zip(pick, bottoms, strict=True))
                          for i in range(kj)], ca.DM.zeros(k - kj, 1))
        link_point, obstacle_point = h @ beta, f @ mu
        slack = obstacle_point - link_point  # Y: eq. 17 holds exactly
        value = ca.sum1(ca.fabs(slack))
        _, scale = _conditioning_sx(h, f, form)
        good = ca.logic_and(value - g <= _GAP_TOL * ca.fmax(scale, value),
                            all_finite(h, f, value))
        located = ca.SX(1.0)
    gradient = -ca.sum1(beta) * w
    packed = ca.vertcat(value, _fold(beta, si, s), _fold(mu, kj, k), located, link_point,
                        obstacle_point, gradient, slack)
    return ca.Function("describing_pair_candidate", [h, f], [good, packed], ["h", "f"],
                       ["good", "packed"], {"cse": True})


def _first_true(flags: list) -> list:
    """One-hot (0/1 expressions) of the first true flag; all 0 when none is."""
    taken, picks = ca.SX(0.0), []
    for flag in flags:
        pick = ca.logic_and(flag, taken == 0.0)
        taken = taken + pick
        picks.append(pick)
    return picks


def _ray_candidates(h, f, s: int, k: int, si: int, kj: int) -> list:
    """Paper form, planar: the primal vertex where a ray from the origin through an obstacle
    vertex f_c meets a link edge (h_a, h_b) at P = lam f_c, with Y = 0 (eq. 17 without slack
    in the coordinates): the nearer of the two points is scaled onto the other, J = 1 -
    min(lam, 1 / lam). Of all edges and obstacle vertices the one with the smallest such J is
    taken, with its dual w normal to the edge (scaled so that the nearer point's support
    constraint is tight), which bounds J from below. Returns [(certified, value, beta, mu,
    y, w)]. On the J bench's poses this settles the pairs whose optimum uses a link edge and
    one obstacle vertex (a fifth of them, beyond the one-weight vertices)."""
    rays = []  # (valid, score, t, lam, ia, ib, c)
    for ia in range(si):
        for ib in range(ia + 1, si):
            a, d = h[:, ia], h[:, ib] - h[:, ia]
            for c in range(kj):
                fc = f[:, c]
                det = d[1] * fc[0] - d[0] * fc[1]  # a + t d = lam fc, Cramer's rule
                t = (a[0] * fc[1] - a[1] * fc[0]) / det
                lam = (d[1] * a[0] - d[0] * a[1]) / det
                valid = ca.logic_and(ca.logic_and(t >= 0.0, t <= 1.0), lam > 0.0)
                rays.append((valid, ca.if_else(valid, ca.fmin(lam, 1.0 / lam), -1.0), t, lam,
                             ia, ib, c))
    if not rays:
        return []
    pick = _first_max([r[1] for r in rays])
    t = sum((ca.if_else(pc, r[2], 0.0) for pc, r in zip(pick, rays, strict=True)), ca.SX(0.0))
    lam = sum((ca.if_else(pc, r[3], 0.0) for pc, r in zip(pick, rays, strict=True)),
              ca.SX(0.0))
    valid = sum((pc * r[0] for pc, r in zip(pick, rays, strict=True)), ca.SX(0.0)) > 0.5
    sel_a, sel_b, sel_c = ca.SX.zeros(s, 1), ca.SX.zeros(s, 1), ca.SX.zeros(k, 1)
    for pc, r in zip(pick, rays, strict=True):
        sel_a[r[4]] += pc
        sel_b[r[5]] += pc
        sel_c[r[6]] += pc
    a, b, fc = h @ sel_a, h @ sel_b, f @ sel_c
    d = b - a
    normal = ca.vertcat(-d[1], d[0])
    near = lam <= 1.0  # the link point is the nearer: mu_c = lam, y4 = 1 - lam
    w = ca.if_else(near, 1.0 / (fc.T @ normal), -1.0 / (a.T @ normal)) * normal
    value = 1.0 - ca.fmin(lam, 1.0 / lam)
    cb, cm = ca.if_else(near, 1.0, 1.0 / lam), ca.if_else(near, lam, 1.0)
    beta = cb * ((1.0 - t) * sel_a + t * sel_b)
    mu = cm * sel_c
    y = ca.vertcat(0.0, 0.0, 1.0 - cb, 1.0 - cm)
    resid = ca.mmax(ca.fabs(cb * (a + t * d) - cm * fc))  # eq. 17 with Y = 0
    size = ca.fmax(ca.mmax(ca.fabs(h)), ca.mmax(ca.fabs(f)))
    g = ca.fmin(1.0, -ca.mmax(w.T @ h[:, :si])) + ca.fmin(1.0, ca.mmin(w.T @ f[:, :kj]))
    # NaN (a ray parallel to the edge) fails every comparison
    ok = ca.logic_and(valid, ca.logic_and(ca.mmax(w) <= 1.0 + _FEAS_TOL,
                                          resid <= _FEAS_TOL * size))
    ok = ca.logic_and(ok, g >= value - _GAP_TOL)
    return [(ok, value, beta, mu, y, w)]


def _select(count: int, size: int, picks: Sequence[int]) -> ca.DM:
    """The constant 0/1 matrix whose product with a (rows, count size) matrix of ``count``
    blocks of ``size`` columns gives the blocks ``picks``, in that order."""
    rows = [b * size + a for b in picks for a in range(size)]
    cols = list(range(len(picks) * size))
    return ca.DM(ca.Sparsity.triplet(count * size, len(cols), rows, cols), 1.0)


@functools.lru_cache(maxsize=32)
def _cold_function(links: int, obstacles: int, s: int, k: int, p: int, form: str,
                   sizes: tuple[tuple[int, ...], tuple[int, ...]],
                   pairs: tuple[tuple[int, int], ...] | None = None,
                   stage: str = "daqp") -> ca.Function:
    """``(h, f) -> (good, exact, packed, z, lam, basis)`` of many pairs, cold, in one call.

    ``h`` (p, links s) and ``f`` (p, obstacles k) hold the padded vertex sets side by side;
    ``pairs`` lists the (link, obstacle) pairs to solve (default: all, link-major), and
    ``sizes`` the true vertex counts. Each pair: its conditioned dual (SX), one native daqp
    solve (CasADi's daqp plugin, mapped over the pairs: no Python between them), then
    :func:`_pair_post` (exact re-solve on daqp's basis, unpacking, certificate). Outputs
    have one column per pair (``basis``: p + 2 columns per pair). ``stage="candidate"``:
    :func:`_pair_candidate` instead, ``(h, f) -> (good, packed)``, no LP solved.
    """
    if pairs is None:
        pairs = tuple((i, j) for i in range(links) for j in range(obstacles))
    nz, m, count = p + 2, s + k, len(pairs)
    ht, ft = ca.MX.sym("h", p, links * s), ca.MX.sym("f", p, obstacles * k)
    groups: dict[tuple[int, int], list[int]] = {}
    for q, (i, j) in enumerate(pairs):
        groups.setdefault((sizes[0][i], sizes[1][j]), []).append(q)
    lower = np.where(dual_bounds(form, p)[0] <= -_INF, -np.inf, dual_bounds(form, p)[0])
    outs: list[list[ca.MX]] = []
    for (si, kj), members in groups.items():
        c = len(members)
        h = ht @ _select(links, s, [pairs[q][0] for q in members])
        f = ft @ _select(obstacles, k, [pairs[q][1] for q in members])
        if stage == "candidate":
            outs.append(_pair_candidate(s, k, p, form, si, kj).map(c, "serial")(h, f))
            continue
        if stage == "full":
            outs.append(_pair_cold(s, k, p, form, si, kj).map(c, "serial")(h, f))
            continue
        a, ub = _pair_data(s, k, p, form).map(c, "serial")(h, f)
        sol = _native_solver(m, nz).map(c, "serial")(
            h=ca.DM(np.tile(_REG * np.eye(nz), (1, c))),
            g=ca.DM(np.tile(np.r_[np.zeros(p), -1.0, -1.0][:, None], (1, c))),
            a=a, lba=-np.inf, uba=0.0, lbx=ca.DM(np.tile(lower[:, None], (1, c))), ubx=ub)
        # The one-weight vertices are the candidates' (measured: with them in the post too,
        # not one more pair of the J bench's or of 6000 random Fig. 4 pairs was settled).
        post = _pair_post(s, k, p, form, si, kj, False).map(c, "serial")
        outs.append(post(h, f, sol["x"], ca.vertcat(sol["lam_x"], sol["lam_a"])))
    if len(groups) == 1:
        result = outs[0]
    else:  # back into the order of ``pairs``
        result = []
        for r in range(len(outs[0])):
            width = nz if (r == 5 and stage == "daqp") else 1
            total = 0
            for (_, members), out in zip(groups.items(), outs, strict=True):
                back = _select(count, width, members).T
                total = total + out[r] @ back
            result.append(total)
    names = ["good", "packed"] if stage in ("candidate", "full") else \
        ["good", "exact", "packed", "z", "lam", "basis"]
    return ca.Function(f"describing_{stage}", [ht, ft], result, ["h", "f"], names)


_CONTACT = 1e-12  # |J| below this (times the scene's size for the l1 form) is rounding: 0


def _contact_snapped(value, unit):
    """J = 0 exactly where an exact answer is 0 to rounding (eq. 19: the hulls meet). An
    exact vertex's value lam_a + lam_b is computed in floating point, ~1e-17 off at contact;
    the certificate itself resolves 1e-7, so this changes no answer beyond rounding."""
    return ca.if_else(ca.fabs(value) <= _CONTACT * unit, 0.0, value)


@functools.lru_cache(maxsize=32)
def _pair_daqp(s: int, k: int, p: int, form: str, si: int, kj: int) -> ca.Function:
    """``(h, f) -> (good, packed)``: one pair by daqp (CasADi's daqp plugin) on its
    conditioned dual, then :func:`_pair_post` (exact re-solve on daqp's basis, certificate)."""
    nz, m = p + 2, s + k
    h, f = ca.MX.sym("h", p, s), ca.MX.sym("f", p, k)
    a, ub = _pair_data(s, k, p, form)(h, f)
    lower = np.where(dual_bounds(form, p)[0] <= -_INF, -np.inf, dual_bounds(form, p)[0])
    sol = _native_solver(m, nz)(h=ca.DM(_REG * np.eye(nz)), g=ca.DM(np.r_[np.zeros(p), -1.0, -1.0]),
                                a=a, lba=-np.inf, uba=0.0, lbx=ca.DM(lower), ubx=ub)
    # With the one-weight vertices in the post too (the candidate's dual direction may miss
    # them, where daqp's z certifies them: J = 2 at 1 in ~2000 random Fig. 4 pairs).
    out = _pair_post(s, k, p, form, si, kj)(h, f, sol["x"], ca.vertcat(sol["lam_x"], sol["lam_a"]))
    return ca.Function("describing_pair_daqp", [h, f], [out[0], out[2]], ["h", "f"],
                       ["good", "packed"])


@functools.lru_cache(maxsize=32)
def _pair_cold(s: int, k: int, p: int, form: str, si: int, kj: int) -> ca.Function:
    """``(h, f) -> (good, packed)``: one pair cold, the whole native path in one Function.

    The geometric candidate first (:func:`_pair_candidate`); only where it is not certified
    does daqp run (:func:`_pair_daqp`, behind a CasADi conditional: skipped, not evaluated
    and discarded, where the candidate settled the pair). ``good``: the answer is an exact
    vertex and certified; ``packed`` as :func:`_pair_post`."""
    h, f = ca.MX.sym("h", p, s), ca.MX.sym("f", p, k)
    good_c, packed_c = _pair_candidate(s, k, p, form, si, kj)(h, f)
    is_open = good_c < 0.5
    solve = ca.Function.conditional("describing_pair_open", _pair_daqp(s, k, p, form, si, kj))
    good_d, packed_d = solve(is_open, h, f)
    good = ca.if_else(is_open, good_d, good_c)
    packed = ca.if_else(is_open, packed_d, packed_c)
    unit = _conditioning_sx(h, f, form)[1] if form == "l1" else 1.0
    packed = ca.vertcat(_contact_snapped(packed[0], unit), packed[1:])
    return ca.Function("describing_pair_cold", [h, f], [good, packed], ["h", "f"],
                       ["good", "packed"])


def _exact_resolve(rows: NDArray[np.float64], upper: NDArray[np.float64],
                   lower: NDArray[np.float64], lam: NDArray[np.float64]
                   ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_vertex_sx` in NumPy for P pairs at once, on the active sets of ``lam``.

    ``rows`` (P, m, n) are the pairs' conditioned dual rows, ``upper``/``lower`` (n + m)
    the bounds of (z, A z) as daqp takes them, ``lam`` (P, n + m) daqp's multipliers. Where
    exactly n of them are nonzero, the vertex on those constraints is solved exactly (z from
    G z = t, the multipliers from G^T u = c) and accepted when it is feasible and its
    multipliers are non-negative to ``_VERTEX_TOL`` (KKT: then it is the LP's optimum).
    Returns (ok (P,), z (P, n), lam (P, n + m)) with z and lam valid where ok.
    """
    count, m, n = rows.shape
    ok = np.zeros(count, dtype=bool)
    z_out, lam_out = np.zeros((count, n)), np.zeros((count, n + m))
    for q in range(count):
        active = np.flatnonzero(lam[q])
        if active.size != n or not np.isfinite(lam[q]).all():
            continue  # degenerate (too few active constraints): no basis to re-solve on
        stacked = np.vstack([np.eye(n), rows[q]])
        signs = np.sign(lam[q, active])
        g = stacked[active] * signs[:, None]
        target = np.where(signs > 0, upper[active], -np.where(lower[active] > -_INF / 2,
                                                              lower[active], 0.0))
        target[active >= n] = 0.0  # the rows A z <= 0
        c = np.r_[np.zeros(n - 2), 1.0, 1.0]
        try:
            z = np.linalg.solve(g, target)
            u = np.linalg.solve(g.T, c)
        except np.linalg.LinAlgError:
            continue
        values = stacked @ z
        viol = max(float((values - upper).max()), float((lower - values).max()))
        if viol <= _VERTEX_TOL and u.min() >= -_VERTEX_TOL and np.isfinite(z).all():
            ok[q], z_out[q] = True, z
            lam_out[q, active] = signs * u
    return ok, z_out, lam_out


def _polish_sx(h, f, form: str, beta, mu, slack):
    """(beta, mu, slack) re-solved exactly from eq. 17-18 on the support of the given ones.

    An optimal vertex is fixed by its support. The dual back-ends' multipliers have the right
    support but carry their regularisation (measured: y_2 off by 2e-5 on the Fig. 1 pair at
    d = 6.5), so solving the equalities on that support gives the vertex back; on a wrong
    support the result is infeasible or not optimal, and the certificate still rejects it.
    ``h`` (p, s) and ``f`` (p, k) hold points as columns; works on CasADi expressions.
    The masked normal equations (D A^T A D + I - D) x = D A^T b, rows equilibrated, are the
    least-squares solve on the support written without data-dependent shapes.
    """
    p, s, k = h.shape[0], h.shape[1], f.shape[1]
    extra = p + 2 if form == "paper" else 2 * p
    top = [h, -f, ca.DM.eye(p)] + ([ca.DM.zeros(p, 2)] if form == "paper" else [-ca.DM.eye(p)])
    row_a = [ca.DM.ones(1, s), ca.DM.zeros(1, k + extra)]
    row_b = [ca.DM.zeros(1, s), ca.DM.ones(1, k), ca.DM.zeros(1, extra)]
    a = ca.vertcat(ca.horzcat(*top), ca.horzcat(*row_a), ca.horzcat(*row_b))
    if form == "paper":
        a[p, s + k + p] = 1
        a[p + 1, s + k + p + 1] = 1
    b = ca.vertcat(ca.DM.zeros(p, 1), 1.0, 1.0)
    rows = ca.fmax(ca.mmax(ca.fabs(a[:p, :])), 1.0)  # coordinate rows against the sum rows
    a = ca.vertcat(a[:p, :] / rows, a[p:, :])
    b = ca.vertcat(b[:p] / rows, b[p:])
    y = slack if form == "paper" else ca.vertcat(ca.fmax(slack, 0.0), ca.fmax(-slack, 0.0))
    x0 = ca.vertcat(beta, mu, y)
    d = x0 > 0.0
    nx = x0.shape[0]
    dmat = ca.diag(d)
    normal = dmat @ (a.T @ a) @ dmat + ca.diag(1.0 - d) + 1e-14 * ca.DM.eye(nx)
    x = ca.fmax(ca.solve(normal, dmat @ (a.T @ b)), 0.0) * d
    yy = x[s + k :]
    return x[:s], x[s : s + k], yy if form == "paper" else yy[:p] - yy[p:]


@functools.lru_cache(maxsize=64)
def _polish_function(s: int, k: int, p: int, form: str) -> ca.Function:
    ns = p + 2 if form == "paper" else p
    h, f = ca.SX.sym("h", p, s), ca.SX.sym("f", p, k)
    beta, mu, slack = ca.SX.sym("beta", s), ca.SX.sym("mu", k), ca.SX.sym("slack", ns)
    return ca.Function("describing_polish", [h, f, beta, mu, slack],
                       list(_polish_sx(h, f, form, beta, mu, slack)))


def _polish(h, f, form, beta, mu, slack):
    """:func:`_polish_sx` on NumPy arrays (h (s, p), f (k, p) as rows), by least squares.

    Not through the masked normal equations: they square the condition number, and on small
    sets far from the origin (size 0.005 at 341) returned mu = 4905. The l1 form is solved
    centred (it is translation invariant once sum beta = sum mu = 1), so that the coordinates'
    magnitude does not drown the differences that fix the vertex.
    """
    s, k, p = h.shape[0], f.shape[0], h.shape[1]
    if form == "l1":
        centre = np.vstack([h, f]).mean(axis=0)
        h, f = h - centre, f - centre
    _, a, b = primal_lp(h, f, form)
    rows = np.abs(a).max(axis=1)
    rows[rows == 0.0] = 1.0
    x = np.r_[beta, mu, slack] if form == "paper" else np.r_[
        beta, mu, np.maximum(slack, 0.0), np.maximum(-slack, 0.0)]
    cols = np.flatnonzero(x > 0.0)  # NaN (a failed solve) is not in the support
    x = np.zeros_like(x)
    if cols.size:
        sol = np.linalg.lstsq(a[:, cols] / rows[:, None], b / rows, rcond=None)[0]
        x[cols] = np.maximum(sol, 0.0)
    y = x[s + k :]
    return x[:s], x[s : s + k], y if form == "paper" else y[:p] - y[p:]


_FALLBACK = "casadi:highs"
_DUAL_BACKENDS = ("daqp", "qpsolvers:daqp", "qpsolvers:highs")
_FEAS_TOL = 1e-7  # on O(1)-scaled rows and on the equality constraints of eq. 17-18
_DAQP = {"primal_tol": 1e-10}  # its default 1e-6 leaves the vertex visibly infeasible
# A basis re-solve is accepted on conditioned (O(1)) data within this; the certificate's
# 1e-7 then judges it like any other answer.
_VERTEX_TOL = 1e-9
# daqp's z is taken as it is where it lies inside the dual's feasible set to this (conditioned
# units; measured: at most 1e-13 on 8000 ordinary pairs, 2D and 3D); beyond it the answer is
# re-solved exactly or by the exact primal (see _Batch.solve_daqp and _make_exact).
_EXACT_VIOL = 1e-12
