"""The describing-function LP (eq. 16-18) re-solved on its last basis for rigid vertex sets.

The fused step's J of a spatial arm. A collision body's vertex set is rigid: h_s(q) =
R(q) r_s + o(q), with r_s constants in the frame of the joint that moves it (and an obstacle's
f_k(t) = f_k + t v). :func:`planner.describing._vertex_sx` re-solves a pair's dual LP on its
basis from the world vertices, selecting the basis rows by a symbolic one-hot product over
all s + k rows; with the Panda's 24-vertex bodies that is ~4000 instructions a pair (50
pairs: 150k, which gcc compiles in minutes). Here the basis is given as the constants it
selects (its slots: a bound of z, or a link or obstacle vertex row with that vertex's
body-frame coordinates, see :func:`encode`), so that:

* the basis rows G z = t are formed from the selected vertices only (p + 2 of them);
* feasibility of every other row is a support function in the body's frame:
  max_s h_s . w = max_s r_s . (R^T w) + o . w, dot products with constants;
* the multipliers on the vertex rows are the weights beta, mu (eq. 17-18 hold by the
  stationarity G^T lam = c), and the critical points are their weighted vertices (eq. 35).

The answer is the LP's exact optimum wherever it is accepted (``ok``): the basis's vertex is
feasible to ``_VERTEX_TOL`` on every row and bound, its multipliers are non-negative, the two
linear systems are solved to that tolerance and everything is finite; the same KKT test as
the plain path's warm start (:func:`planner.describing._vertex_sx`), on rows conditioned by a
fixed centre and scale (the scene's at the start) instead of the batch's current ones. A pair
that is not accepted (its basis went stale) is left to the plain path, which renews the basis
with daqp (:class:`planner.step.FusedStep`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from planner._casadi import all_finite
from planner.describing import _INF, _POINT_TOL, _VERTEX_TOL, dual_bounds

__all__ = ["RigidBatch", "encode", "pair_function", "rigid_vertex_function"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class RigidBatch:
    """One LP batch of pairs (i, j) (link set i, obstacle set j), the sets rigid.

    Attributes:
        links: per link set i, (joint, local (s, p)): the vertices (m) in joint ``joint``'s
            frame (-1: the world), padded to s.
        others: per obstacle set j, ("obstacle", base (k, p) in the problem's unit at t = 0,
            velocity (p,) unit/s) or ("body", joint, local (k, p) m), padded to k.
        pairs: the (i, j) of each pair, in order.
        form: "paper" or "l1".
        scale: metres per problem unit.
        centre, sigma: the fixed conditioning (problem units): rows are formed on
            (x - centre) / sigma.
    """

    links: tuple
    others: tuple
    pairs: tuple[tuple[int, int], ...]
    form: str
    scale: float
    centre: FloatArray
    sigma: float

    @property
    def p(self) -> int:
        return int(self.centre.size)

    @property
    def s(self) -> int:
        return int(self.links[0][1].shape[0])

    @property
    def k(self) -> int:
        other = self.others[0]
        return int((other[1] if other[0] == "obstacle" else other[2]).shape[0])

    @property
    def width(self) -> int:
        """Numbers per basis slot in the code: gsel (p + 2), target, is_link, r_link (p),
        is_other, r_other (p)."""
        return 3 * self.p + 5

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) of the conditioned z, as the plain path's daqp data has them."""
        lower, upper = dual_bounds(self.form, self.p)
        if self.form == "paper":
            upper = upper.copy()
            upper[: self.p] *= self.sigma
        return lower, upper


def encode(batch: RigidBatch, basis: FloatArray, out: FloatArray) -> None:
    """Write the slots of every pair's basis into ``out`` (P, p + 2, width).

    ``basis`` (P, p + 2, p + 2 + m) holds the signed one-hot rows of
    :func:`planner.describing.basis_from_solution` (the workspace's). A pair without a basis
    (all zeros) gets all-zero slots: a singular system, so it is not accepted.
    """
    p, s = batch.p, batch.s
    nz = p + 2
    lower, upper = batch.bounds()
    out[:] = 0.0
    col = np.argmax(np.abs(basis), axis=2)  # (P, nz)
    sign = np.take_along_axis(basis, col[..., None], axis=2)[..., 0]
    for q, (i, j) in enumerate(batch.pairs):
        link = batch.links[i][1]
        other = batch.others[j]
        local = other[1] if other[0] == "obstacle" else other[2]
        for b in range(nz):
            sg, c = sign[q, b], int(col[q, b])
            slot = out[q, b]
            if sg == 0.0:
                continue
            if c < nz:  # a bound of z_c: sign e_c . z = the bound
                slot[c] = sg
                slot[nz] = upper[c] if sg > 0 else -lower[c]
            elif c - nz < s:  # link vertex row: h_r . w + lam_a <= 0, active
                slot[p] = 1.0
                slot[nz + 1] = 1.0
                slot[nz + 2 : nz + 2 + p] = link[c - nz]
            else:  # obstacle (or other body) vertex row: -f_r . w + lam_b <= 0, active
                slot[p + 1] = 1.0
                slot[nz + 2 + p] = 1.0
                slot[nz + 3 + p : nz + 3 + 2 * p] = local[c - nz - s]


def pair_function(s: int, k: int, p: int, form: str, scale: float, centre: FloatArray,
                  sigma: float) -> ca.Function:
    """``(R_a, o_a, R_b, o_b, local_a, local_b, slots) -> (ok, value, link, other, gradient,
    located)`` of one pair (SX; see :func:`rigid_vertex_function`).

    The link set is ``local_a`` (s, p) m in the frame (R_a, o_a) (world from frame, m), the
    other ``local_b`` (k, p) m in (R_b, o_b) (an obstacle: its vertices at t = 0 in metres,
    R_b = I, o_b its translation since). One Function serves every pair of a batch, so that
    generated C code holds it once.
    """
    nz = p + 2
    width = 3 * p + 5
    ra, rb = ca.SX.sym("R_a", p, p), ca.SX.sym("R_b", p, p)
    oa, ob = ca.SX.sym("o_a", p), ca.SX.sym("o_b", p)
    la, lb = ca.SX.sym("local_a", s, p), ca.SX.sym("local_b", k, p)
    slots = ca.SX.sym("slots", width, nz)
    centre_dm = ca.DM(centre)
    lower, upper = dual_bounds(form, p)
    if form == "paper":
        upper = upper.copy()
        upper[:p] *= sigma
    cobj = ca.vertcat(ca.DM.zeros(p, 1), 1.0, 1.0)
    rows, targets, hw, fw = [], [], [], []
    for b in range(nz):
        sl = slots[:, b]
        h_world = (ra @ sl[nz + 2 : nz + 2 + p] + oa) / scale  # problem units
        f_world = (rb @ sl[nz + 3 + p : nz + 3 + 2 * p] + ob) / scale
        hc = (h_world - centre_dm) / sigma
        fc = (f_world - centre_dm) / sigma
        rows.append((sl[:nz] + ca.vertcat(sl[nz + 1] * hc - sl[nz + 2 + p] * fc, 0.0, 0.0)).T)
        targets.append(sl[nz])
        hw.append(h_world)
        fw.append(f_world)
    g = ca.vertcat(*rows)
    tgt = ca.vertcat(*targets)
    qm, rm = ca.qr(g)
    z = ca.solve(rm, qm.T @ tgt)
    lam = qm @ ca.solve(rm.T, cobj)
    w = z[:p]
    # Every row and bound: each set's support in its own frame, max_s r_s . (R^T w) + o . w.
    link_max = (ca.mmax(la @ (ra.T @ w)) + ca.dot(oa, w)) / (scale * sigma) \
        - ca.dot(centre_dm, w) / sigma
    other_min = (ca.mmin(lb @ (rb.T @ w)) + ca.dot(ob, w)) / (scale * sigma) \
        - ca.dot(centre_dm, w) / sigma
    viol = ca.fmax(link_max + z[p], -other_min + z[p + 1])
    for c in range(nz):
        if upper[c] < _INF / 2:
            viol = ca.fmax(viol, z[c] - upper[c])
        if lower[c] > -_INF / 2:
            viol = ca.fmax(viol, lower[c] - z[c])
    resid = ca.fmax(ca.mmax(ca.fabs(g @ z - tgt)), ca.mmax(ca.fabs(g.T @ lam - cobj)))
    ok = ca.logic_and(ca.logic_and(viol <= _VERTEX_TOL, ca.mmin(lam) >= -_VERTEX_TOL),
                      ca.logic_and(resid <= _VERTEX_TOL, all_finite(z, lam)))
    beta = ca.vertcat(*[slots[nz + 1, b] * lam[b] for b in range(nz)])
    mu = ca.vertcat(*[slots[nz + 2 + p, b] * lam[b] for b in range(nz)])
    sb, sm = ca.sum1(beta), ca.sum1(mu)
    found = ca.logic_and(sb > _POINT_TOL, sm > _POINT_TOL)
    link_point = ca.horzcat(*hw) @ beta / ca.fmax(sb, _POINT_TOL)
    other_point = ca.horzcat(*fw) @ mu / ca.fmax(sm, _POINT_TOL)
    value = (z[p] + z[p + 1]) * (sigma if form == "l1" else 1.0)
    gradient = -sb * (w if form == "l1" else w / sigma)
    return ca.Function(
        "rigid_pair", [ra, oa, rb, ob, la, lb, slots],
        [ok, value, ca.if_else(found, link_point, ca.DM.zeros(p, 1)),
         ca.if_else(found, other_point, ca.DM.zeros(p, 1)), gradient, found],
        ["R_a", "o_a", "R_b", "o_b", "local_a", "local_b", "slots"],
        ["ok", "value", "link", "other", "gradient", "located"], {"cse": True})


def rigid_vertex_function(batch: RigidBatch, frames: ca.Function, n: int) -> ca.Function:
    """``(q, t, code) -> (ok, values, link, other, gradient, located)`` for every pair of
    ``batch`` (MX: one call of :func:`pair_function` a pair).

    ``frames`` is the arm's ``(q) -> [R_0 | o_0 | ... ]`` (3, 4n) Function
    (:meth:`planner.robots.SpatialArm.joint_frames`), ``code`` the (width, (p + 2) P) slots of
    :func:`encode` (a C-ordered (P, p + 2, width) array fills it). Outputs per pair: ok (1 =
    the exact optimum), the value (J, in the metric's unit), the critical points on the link
    and on the other set (problem units, zero where not located; located where both weight
    sums exceed the plain path's tolerance), and dJ / d(translation of the link) (per unit).
    """
    nz = batch.p + 2
    q, t = ca.MX.sym("q", n), ca.MX.sym("t")
    pairs = len(batch.pairs)
    code = ca.MX.sym("code", batch.width, nz * pairs)
    outs = _rigid_outputs(batch, frames(q), t, code)
    return ca.Function("rigid_vertex", [q, t, code], outs, ["q", "t", "code"],
                       ["ok", "values", "link", "other", "gradient", "located"])


def _rigid_outputs(batch: RigidBatch, f, t, code) -> list:
    """The batch's outputs from the joint frames ``f`` (3, 4n), time t and the slots (any
    CasADi type: MX inside the fused step)."""
    p, nz = batch.p, batch.p + 2
    fn = pair_function(batch.s, batch.k, p, batch.form, batch.scale, batch.centre,
                       batch.sigma)
    eye = ca.DM.eye(p)

    def pose(joint):
        if joint < 0:
            return eye, ca.DM.zeros(p, 1)
        return f[:, 4 * joint : 4 * joint + 3], f[:, 4 * joint + 3]

    res = [[] for _ in range(6)]
    for qi, (i, j) in enumerate(batch.pairs):
        joint_a, local_a = batch.links[i]
        r_a, o_a = pose(joint_a)
        other = batch.others[j]
        if other[0] == "obstacle":
            r_b, o_b = eye, t * ca.DM(other[2]) * batch.scale
            local_b = other[1] * batch.scale
        else:
            r_b, o_b = pose(other[1])
            local_b = other[2]
        out = fn(r_a, o_a, r_b, o_b, ca.DM(local_a), ca.DM(local_b),
                 code[:, qi * nz : (qi + 1) * nz])
        for acc, o in zip(res, out, strict=True):
            acc.append(o)
    return [ca.vertcat(*res[0]), ca.vertcat(*res[1]), ca.horzcat(*res[2]),
            ca.horzcat(*res[3]), ca.horzcat(*res[4]), ca.vertcat(*res[5])]
