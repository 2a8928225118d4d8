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
  stationarity G^T lam = c), and the critical points are their weighted vertices (eq. 35);
* with a reach (the l1 form; :attr:`planner.control.ClearanceEvaluator.reach`), a pair whose
  J is proven at least that (:func:`bounds_function`: the dual objective on the axis between
  the sets' mean vertices) is not re-solved at all, behind a ``Function.conditional``.

The answer is the LP's exact optimum wherever it is accepted (``ok``): the basis's vertex is
feasible to ``_VERTEX_TOL`` on every row and bound, its multipliers are non-negative, the two
linear systems are solved to that tolerance and everything is finite; the same KKT test as
the plain path's warm start (:func:`planner.describing._vertex_sx`), on rows conditioned as
the plain path conditions them (the centre and scale of all the batch's current points,
:func:`planner.describing._conditioning_sx`), so that both take the same decisions: at a
degenerate optimum (parallel faces: a whole face of optimal vertices, each with its own
critical points) a basis the one kept and the other renewed would part the engines. A pair
that is not accepted (its basis went stale) is renewed by daqp on the plain path's own data
(:class:`planner.step.FusedStep`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from planner._casadi import Buffered, all_finite
from planner.describing import (
    _EXTENT_FLOOR,
    _INF,
    _POINT_TOL,
    _VERTEX_TOL,
    dual_bounds,
    extents_sx,
)

__all__ = ["PairResolver", "RigidBatch", "encode", "pair_function", "rigid_vertex_function"]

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
        same: the other sets are the link sets (a self batch): the conditioning reads them
            once.
    """

    links: tuple
    others: tuple
    pairs: tuple[tuple[int, int], ...]
    form: str
    scale: float
    same: bool = False

    @property
    def p(self) -> int:
        return int(self.links[0][1].shape[1])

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
        is_other, r_other (p), then the target's multiple of the conditioning scale."""
        return 3 * self.p + 6

    def bounds(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(lower, upper, upper's multiple of the scale sigma) of the conditioned z, as the
        plain path's data has them (the paper form's w' <= sigma). Read-only arrays, made once
        (every renewed basis is encoded with them)."""
        return self._bounds

    @functools.cached_property
    def _bounds(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        lower, upper = dual_bounds(self.form, self.p)
        per_sigma = np.zeros(upper.size)
        if self.form == "paper":
            upper = upper.copy()
            per_sigma[: self.p], upper[: self.p] = 1.0, 0.0
        out = (np.array(lower, dtype=float), np.array(upper, dtype=float), per_sigma)
        for a in out:
            a.flags.writeable = False
        return out


def encode(batch: RigidBatch, basis: FloatArray, out: FloatArray,
           pairs: Sequence[int] | None = None) -> None:
    """Write the slots of every pair's basis into ``out`` (P, p + 2, width); with ``pairs``,
    of those pairs only (the others' slots are left as they are).

    ``basis`` (P, p + 2, p + 2 + m) holds the signed one-hot rows of
    :func:`planner.describing.basis_from_solution` (the workspace's). A pair without a basis
    (all zeros) gets all-zero slots: a singular system, so it is not accepted.
    """
    p, s = batch.p, batch.s
    nz = p + 2
    lower, upper, per_sigma = batch.bounds()
    todo = range(len(batch.pairs)) if pairs is None else [int(q) for q in pairs]
    out[todo] = 0.0
    for q in todo:
        i, j = batch.pairs[q]
        link = batch.links[i][1]
        other = batch.others[j]
        local = other[1] if other[0] == "obstacle" else other[2]
        cols = np.argmax(np.abs(basis[q]), axis=1)  # (nz,)
        signs = basis[q][np.arange(nz), cols]
        for b in range(nz):
            sg, c = float(signs[b]), int(cols[b])
            slot = out[q, b]
            if sg == 0.0:
                continue
            if c < nz:  # a bound of z_c: sign e_c . z = the bound
                slot[c] = sg
                slot[nz] = upper[c] if sg > 0 else -lower[c]
                slot[-1] = per_sigma[c] if sg > 0 else 0.0
            elif c - nz < s:  # link vertex row: h_r . w + lam_a <= 0, active
                slot[p] = 1.0
                slot[nz + 1] = 1.0
                slot[nz + 2 : nz + 2 + p] = link[c - nz]
            else:  # obstacle (or other body) vertex row: -f_r . w + lam_b <= 0, active
                slot[p + 1] = 1.0
                slot[nz + 2 + p] = 1.0
                slot[nz + 3 + p : nz + 3 + 2 * p] = local[c - nz - s]


@functools.lru_cache(maxsize=32)
def pair_function(s: int, k: int, p: int, form: str, scale: float) -> ca.Function:
    """``(R_a, o_a, R_b, o_b, local_a, local_b, slots, centre, sigma) -> (ok, value, link,
    other, gradient, located)`` of one pair (SX; see :func:`rigid_vertex_function`); centre
    and sigma are the batch's conditioning (:func:`conditioning_function`).

    The link set is ``local_a`` (s, p) m in the frame (R_a, o_a) (world from frame, m), the
    other ``local_b`` (k, p) m in (R_b, o_b) (an obstacle: its vertices at t = 0 in metres,
    R_b = I, o_b its translation since). One Function serves every pair of a batch, so that
    generated C code holds it once.
    """
    nz = p + 2
    width = 3 * p + 6
    ra, rb = ca.SX.sym("R_a", p, p), ca.SX.sym("R_b", p, p)
    oa, ob = ca.SX.sym("o_a", p), ca.SX.sym("o_b", p)
    la, lb = ca.SX.sym("local_a", s, p), ca.SX.sym("local_b", k, p)
    slots = ca.SX.sym("slots", width, nz)
    centre_dm, sigma = ca.SX.sym("centre", p), ca.SX.sym("sigma")
    lower, upper = dual_bounds(form, p)
    upper = [upper[c] for c in range(nz)]
    if form == "paper":
        upper[:p] = [sigma] * p
    cobj = ca.vertcat(ca.DM.zeros(p, 1), 1.0, 1.0)
    rows, targets, hw, fw = [], [], [], []
    for b in range(nz):
        sl = slots[:, b]
        h_world = (ra @ sl[nz + 2 : nz + 2 + p] + oa) / scale  # problem units
        f_world = (rb @ sl[nz + 3 + p : nz + 3 + 2 * p] + ob) / scale
        hc = (h_world - centre_dm) / sigma
        fc = (f_world - centre_dm) / sigma
        rows.append((sl[:nz] + ca.vertcat(sl[nz + 1] * hc - sl[nz + 2 + p] * fc, 0.0, 0.0)).T)
        targets.append(sl[nz] + sl[width - 1] * sigma)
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
        if not (isinstance(upper[c], float) and upper[c] >= _INF / 2):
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
        "rigid_pair", [ra, oa, rb, ob, la, lb, slots, centre_dm, sigma],
        [ok, value, ca.if_else(found, link_point, ca.DM.zeros(p, 1)),
         ca.if_else(found, other_point, ca.DM.zeros(p, 1)), gradient, found],
        ["R_a", "o_a", "R_b", "o_b", "local_a", "local_b", "slots", "centre", "sigma"],
        ["ok", "value", "link", "other", "gradient", "located"], {"cse": True})


def conditioning_function(batch: RigidBatch, n: int, obstacle_inputs: bool = False
                          ) -> ca.Function:
    """``(frames, t) -> (centre, sigma)``: the plain path's conditioning of the batch at the
    configuration whose joint frames are given (:func:`planner.describing._conditioning_sx`
    on all its padded sets, in problem units), SX. With ``obstacle_inputs`` the obstacles'
    vertices at t = 0 (p, K k) and velocities (p, K) are inputs too (an obstacle batch's
    scene numbers, :mod:`planner.parameters`), not the batch's constants."""
    return conditionings_function((batch,), n, obstacle_inputs)


def conditionings_function(batches: Sequence[RigidBatch], n: int,
                           obstacle_inputs: bool = False) -> ca.Function:
    """:func:`conditioning_function` of several batches of one arm as one SX Function,
    ``(frames, t[, obstacle vertices, velocities]) -> (centre_0, sigma_0, centre_1, ...)``:
    each body's vertices are put in the world once for all of them (generated C does not
    share work between Functions). The obstacle inputs serve every obstacle batch."""
    p = batches[0].p
    frames, t = ca.SX.sym("frames", 3, 4 * n), ca.SX.sym("t")
    obstacle_batches = [b for b in batches if not b.same and any(
        o[0] == "obstacle" for o in b.others)]
    kk = obstacle_batches[0].k if obstacle_batches else 0
    count = len(obstacle_batches[0].others) if obstacle_batches else 0
    base = ca.SX.sym("obstacle_vertices", p, count * kk) if obstacle_inputs else None
    vel = ca.SX.sym("obstacle_velocities", p, count) if obstacle_inputs else None
    placed: dict = {}

    def world(joint, local, scale):
        key = (joint, np.asarray(local).tobytes(), np.shape(local), scale)
        if key not in placed:
            if joint < 0:
                placed[key] = ca.DM(local.T) / scale
            else:
                rot, org = frames[:, 4 * joint : 4 * joint + 3], frames[:, 4 * joint + 3]
                placed[key] = (rot @ ca.DM(local.T) + ca.repmat(org, 1, local.shape[0])) / scale
        return placed[key]

    def obstacle(j, o, k):
        if base is None:
            return ca.DM(o[1].T) + t * ca.repmat(ca.DM(o[2]), 1, o[1].shape[0])
        return base[:, j * k : (j + 1) * k] + t * ca.repmat(vel[:, j], 1, k)

    outs, names = [], []
    for i, batch in enumerate(batches):
        links = ca.horzcat(*[world(j, local, batch.scale) for j, local in batch.links])
        if batch.same:
            others = links
        else:
            others = ca.horzcat(*[obstacle(j, o, batch.k) if o[0] == "obstacle"
                                  else world(o[1], o[2], batch.scale)
                                  for j, o in enumerate(batch.others)])
        pts = ca.horzcat(links, others)
        centre = ca.sum2(pts) / pts.shape[1] if batch.form == "l1" else ca.DM.zeros(p, 1)
        # a self batch's points are its links twice: the same extremes
        spread, size = extents_sx(links if batch.same else pts, centre)
        sigma = ca.fmax(spread, _EXTENT_FLOOR * size)
        outs += [centre, ca.if_else(sigma > 0, sigma, 1.0)]
        names += ["centre", "sigma"] if len(batches) == 1 else [f"centre{i}", f"sigma{i}"]
    ins, in_names = [frames, t], ["frames", "t"]
    if base is not None:
        ins, in_names = [*ins, base, vel], [*in_names, "obstacle_vertices",
                                            "obstacle_velocities"]
    name = "rigid_conditioning" if len(batches) == 1 else "rigid_conditionings"
    return ca.Function(name, ins, outs, in_names, names, {"cse": True})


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


@functools.lru_cache(maxsize=32)
def beyond_reach_function(s: int, k: int, p: int) -> ca.Function:
    """:func:`pair_function`'s stand-in for a pair beyond reach (same inputs): accepted
    (ok 1), not located, no points, no direction; the caller reads its value as the bound."""
    ins = [ca.SX.sym(nm, *shape) for nm, shape in (
        ("R_a", (p, p)), ("o_a", (p, 1)), ("R_b", (p, p)), ("o_b", (p, 1)),
        ("local_a", (s, p)), ("local_b", (k, p)), ("slots", (3 * p + 6, p + 2)),
        ("centre", (p, 1)), ("sigma", (1, 1)))]
    zero = ca.DM.zeros(p, 1)
    return ca.Function("rigid_pair_beyond_reach", ins,
                       [ca.DM(1.0), ca.DM(0.0), zero, zero, zero, ca.DM(0.0)],
                       [nm for nm in ("R_a", "o_a", "R_b", "o_b", "local_a", "local_b", "slots",
                                      "centre", "sigma")],
                       ["ok", "value", "link", "other", "gradient", "located"])


def _axis_bound(r_a, o_a, r_b, o_b, local_a, local_b):
    """:func:`planner.control.axis_bounds` of one pair of rigid sets (metres): the dual
    objective at w = u / |u|_inf, u between the sets' mean vertices in the world."""
    s, k = local_a.shape[0], local_b.shape[0]
    c_a = r_a @ (ca.sum1(local_a).T / s) + o_a
    c_b = r_b @ (ca.sum1(local_b).T / k) + o_b
    u = c_b - c_a
    w = u / ca.mmax(ca.fabs(u))
    hi = ca.mmax(local_a @ (r_a.T @ w)) + ca.dot(o_a, w)
    lo = ca.mmin(local_b @ (r_b.T @ w)) + ca.dot(o_b, w)
    return lo - hi


def _pair_sets(batch: RigidBatch, f, t, obstacles=None):
    """Per pair of ``batch``, (R_a, o_a, R_b, o_b, local_a, local_b) as :func:`pair_function`
    takes them, from the joint frames ``f`` (3, 4n) and time t (any CasADi type); an
    obstacle's vertices are at t = 0 in metres, moved by (t v) scale, from ``obstacles``
    ((p, K k), (p, K), problem units: the scene's inputs) where given, else the batch's."""
    p, kk = batch.p, batch.k
    eye = ca.DM.eye(p)

    def pose(joint):
        if joint < 0:
            return eye, ca.DM.zeros(p, 1)
        return f[:, 4 * joint : 4 * joint + 3], f[:, 4 * joint + 3]

    for i, j in batch.pairs:
        joint_a, local_a = batch.links[i]
        r_a, o_a = pose(joint_a)
        other = batch.others[j]
        if other[0] == "obstacle" and obstacles is not None:
            r_b, o_b = eye, t * obstacles[1][:, j] * batch.scale
            local_b = obstacles[0][:, j * kk : (j + 1) * kk].T * batch.scale
        elif other[0] == "obstacle":
            r_b, o_b = eye, t * ca.DM(other[2]) * batch.scale
            local_b = ca.DM(other[1] * batch.scale)
        else:
            r_b, o_b = pose(other[1])
            local_b = ca.DM(other[2])
        yield r_a, o_a, r_b, o_b, ca.DM(local_a), local_b


def _rigid_outputs(batch: RigidBatch, f, t, code, conditioning: bool = False,
                   obstacles=None, conditioned=None, reach=None) -> list:
    """The batch's outputs from the joint frames ``f`` (3, 4n), time t and the slots (any
    CasADi type: MX inside the fused step); with ``conditioning``, also its centre and
    sigma (what :class:`PairResolver` needs). ``obstacles``: (vertices (p, K k), velocities
    (p, K)) in the problem's unit as expressions (the scene's inputs) instead of the batch's
    numbers (an obstacle batch only). ``conditioned``: the batch's (centre, sigma), computed
    by the caller (:func:`conditionings_function`), instead of its own. ``reach`` (problem
    units, an expression): a pair whose J is known to be at least that
    (:func:`planner.control.axis_bounds`) is not re-solved (a conditional in the generated
    code) and reads as that bound, not located, as
    :class:`planner.control.ClearanceEvaluator` reads it."""
    p, nz = batch.p, batch.p + 2
    fn = pair_function(batch.s, batch.k, p, batch.form, batch.scale)
    if reach is not None:
        switch = ca.Function.conditional("rigid_pair_in_reach", [fn],
                                         beyond_reach_function(batch.s, batch.k, p))
    if conditioned is not None:
        centre, sigma = conditioned
    elif obstacles is None:
        centre, sigma = conditioning_function(batch, f.shape[1] // 4)(f, t)
    else:
        centre, sigma = conditioning_function(batch, f.shape[1] // 4, True)(f, t, *obstacles)
    if reach is not None:
        n = f.shape[1] // 4
        gaps = (bounds_function(batch, n)(f, t) if obstacles is None or batch.same
                else bounds_function(batch, n, True)(f, t, *obstacles))
        far = gaps >= reach

    res = [[] for _ in range(6)]
    for qi, sets in enumerate(_pair_sets(batch, f, t, obstacles)):
        args = (*sets, code[:, qi * nz : (qi + 1) * nz], centre, sigma)
        out = fn(*args) if reach is None else switch(far[qi], *args)
        for acc, o in zip(res, out, strict=True):
            acc.append(o)
    outs = [ca.vertcat(*res[0]), ca.vertcat(*res[1]), ca.horzcat(*res[2]),
            ca.horzcat(*res[3]), ca.horzcat(*res[4]), ca.vertcat(*res[5])]
    if reach is not None:
        outs[1] = ca.if_else(far, gaps, outs[1])
    return [*outs, centre, sigma] if conditioning else outs


def bounds_function(batch: RigidBatch, n: int, obstacle_inputs: bool = False) -> ca.Function:
    """``(frames, t[, obstacle vertices, velocities]) -> bounds`` (P,): every pair's
    :func:`planner.control.axis_bounds` in the problem's unit, one SX Function (the inputs
    as :func:`conditionings_function` takes them)."""
    p = batch.p
    frames, t = ca.SX.sym("frames", 3, 4 * n), ca.SX.sym("t")
    count, kk = len(batch.others), batch.k
    base = ca.SX.sym("obstacle_vertices", p, count * kk) if obstacle_inputs else None
    vel = ca.SX.sym("obstacle_velocities", p, count) if obstacle_inputs else None
    gaps = [_axis_bound(*sets) / batch.scale for sets in _pair_sets(
        batch, frames, t, None if base is None else (base, vel))]
    ins, names = [frames, t], ["frames", "t"]
    if base is not None:
        ins, names = [*ins, base, vel], [*names, "obstacle_vertices", "obstacle_velocities"]
    return ca.Function("rigid_bounds", ins, [ca.vertcat(*gaps)], names, ["bounds"],
                       {"cse": True})


class PairResolver:
    """Some pairs of a batch re-solved on their slots, one :func:`pair_function` call each,
    from NumPy: for a sample where daqp renewed a few bases, instead of the whole batch.

    The arguments are built as :func:`_rigid_outputs` builds them (the same joint frames,
    the same conditioning, the obstacle's translation as (t v) scale), so that each pair's
    answer is the one the batch Function gives (tested bitwise).
    """

    def __init__(self, batch: RigidBatch) -> None:
        p = batch.p
        self.batch = batch
        self._fn = Buffered(pair_function(batch.s, batch.k, p, batch.form, batch.scale))
        eye, zero = np.eye(p), np.zeros(p)
        self._pairs = []
        for i, j in batch.pairs:
            joint_a, local_a = batch.links[i]
            other = batch.others[j]
            if other[0] == "obstacle":
                self._pairs.append((joint_a, np.ascontiguousarray(local_a.T), None,
                                    np.ascontiguousarray((other[1] * batch.scale).T),
                                    np.asarray(other[2], dtype=float)))
            else:
                self._pairs.append((joint_a, np.ascontiguousarray(local_a.T), other[1],
                                    np.ascontiguousarray(np.asarray(other[2]).T), None))
        self._eye, self._zero = eye, zero

    def __call__(self, frames: FloatArray, t: float, slots: FloatArray, centre: FloatArray,
                 sigma: float, pairs: Sequence[int], outs: Sequence[FloatArray],
                 offset: int) -> None:
        """Write pairs ``pairs``' (ok, value, link, other, gradient, located) into rows
        ``offset + pair`` of ``outs`` (the batch Function's output buffers as
        :class:`planner._casadi.Buffered` holds them). ``frames`` (4n, p) is the transposed
        (3, 4n) joint frames, ``slots`` (P, p + 2, width) the batch's encoded bases."""
        args = self._fn.args
        args[7][:], args[8][...] = centre, sigma
        scale = self.batch.scale
        for q in pairs:
            joint_a, local_a, joint_b, local_b, velocity = self._pairs[q]
            self._pose(joint_a, frames, args[0], args[1])
            if velocity is not None:
                args[2][:], args[3][:] = self._eye, t * velocity * scale
            else:
                self._pose(joint_b, frames, args[2], args[3])
            args[4][:], args[5][:], args[6][:] = local_a, local_b, slots[q]
            res = self._fn()
            for out, r in zip(outs, res, strict=True):
                out[offset + q] = r.reshape(out.shape[1:])

    def _pose(self, joint: int, frames: FloatArray, rot: FloatArray, org: FloatArray) -> None:
        if joint < 0:
            rot[:], org[:] = self._eye, self._zero
        else:  # the (3, 3) buffer holds R transposed: rows of frames.T are columns of R
            rot[:], org[:] = frames[4 * joint : 4 * joint + 3], frames[4 * joint + 3]
