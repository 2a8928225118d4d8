"""planner.rigid_lp: the warm LP re-solve on rigid vertex sets (the fused step's spatial J).

Checked against the plain path (planner.describing.solve_padded on the world vertices, whose
daqp answers and bases it starts from) and against scipy's HiGHS on the primal (the
"reference" back-end), on the Panda's body-obstacle and self pairs at random states; a basis
carried to a far configuration is refused where it is not optimal there.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')

from planner._casadi import Buffered
from planner.describing import DescribingWorkspace, describing_function, solve_padded
from planner.rigid_lp import RigidBatch, encode, rigid_vertex_function
from planner.robots import named_arm

Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
BOXES = np.array([[[x, y, z] for x in (0.45, 0.55) for y in (0.35, 0.45) for z in (0.1, 0.3)],
                  [[x, y, z] for x in (0.15, 0.25) for y in (-0.45, -0.35) for z in (0.45, 0.55)]])
VELOCITY = np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.0]])


@cache
def batches(form: str):
    arm = named_arm("panda")
    local, joints = arm.body_local_vertices, arm.body_joints
    moving = tuple(b for b, j in enumerate(joints) if j >= 0)
    obstacles = RigidBatch(tuple((joints[b], local[b]) for b in moving),
                           tuple(("obstacle", BOXES[j], VELOCITY[j]) for j in range(2)),
                           tuple((i, j) for i in range(len(moving)) for j in range(2)),
                           form, 1.0)
    own = RigidBatch(tuple((joints[b], local[b]) for b in range(len(joints))),
                     tuple(("body", joints[b], local[b]) for b in range(len(joints))),
                     arm.self_collision_pairs, form, 1.0, same=True)
    return arm, moving, obstacles, own


def _plain(arm, moving, kind, q, t, form, ws):
    v = np.stack(arm.link_vertices(q))
    if kind == "obstacles":
        f = BOXES + t * VELOCITY[:, None, :]
        return solve_padded(v[list(moving)], f, ((v.shape[1],) * len(moving), (8, 8)),
                            form=form, workspace=ws), v, f
    sizes = ((v.shape[1],) * len(v),) * 2
    return solve_padded(v, v, sizes, form=form, workspace=ws,
                        pairs=arm.self_collision_pairs), v, v


def _rigid(batch, arm, ws, q, t):
    fn = Buffered(rigid_vertex_function(batch, arm.joint_frames(), arm.n))
    code = np.zeros((len(batch.pairs), 5, batch.width))
    encode(batch, ws.basis, code)
    fn.args[0][:], fn.args[1][...] = q, t
    fn.args[2].reshape(-1)[:] = code.reshape(-1)
    return [np.array(a, copy=True) for a in fn()]


@pytest.mark.parametrize("form", ["l1", "paper"])
@pytest.mark.parametrize("kind", ["obstacles", "self"])
def test_the_rigid_re_solve_equals_the_plain_path_and_the_reference(form, kind):
    arm, moving, obstacles, own = batches(form)
    batch = obstacles if kind == "obstacles" else own
    rng = np.random.default_rng(7)
    for _ in range(6):
        q, t = Q0 + rng.normal(scale=0.25, size=7), rng.uniform(0.0, 2.0)
        ws = DescribingWorkspace(form)
        plain, h, f = _plain(arm, moving, kind, q, t, form, ws)  # cold: daqp makes the bases
        ok, values, link, _, grad, located = _rigid(batch, arm, ws, q, t)
        assert np.all(ok > 0.5)  # the bases of this very configuration are optimal here
        np.testing.assert_allclose(values, plain.values.ravel(), rtol=0, atol=1e-8)
        np.testing.assert_allclose(link.reshape(-1, 3), plain.link_points.reshape(-1, 3),
                                   rtol=0, atol=1e-7)
        np.testing.assert_allclose(grad.reshape(-1, 3), plain.gradient.reshape(-1, 3),
                                   rtol=0, atol=1e-6)
        assert np.array_equal(located > 0.5, plain.located.ravel())
        for pair in (0, len(batch.pairs) - 1):  # the reference LP, a second solver
            i, j = batch.pairs[pair]
            hi = h[moving[i]] if kind == "obstacles" else h[i]
            ref = describing_function(hi, f[j], form=form, backend="reference")
            assert abs(values[pair] - ref.value) <= 1e-7


def test_a_basis_carried_far_away_is_refused_where_it_is_not_optimal():
    arm, moving, obstacles, _ = batches("l1")
    ws = DescribingWorkspace("l1")
    _plain(arm, moving, "obstacles", Q0, 0.0, "l1", ws)
    far = Q0 + np.array([0.9, -0.5, 0.6, 0.7, -0.8, -0.9, 0.5])
    ok, values, *_ = _rigid(obstacles, arm, ws, far, 1.5)
    truth = _plain(arm, moving, "obstacles", far, 1.5, "l1", DescribingWorkspace("l1"))[0]
    kept = ok > 0.5
    assert not kept.all()  # the move changed some pairs' optimal bases
    np.testing.assert_allclose(values[kept], truth.values.ravel()[kept], rtol=0, atol=1e-8)


@pytest.mark.parametrize("form", ["l1", "paper"])
@pytest.mark.parametrize("kind", ["obstacles", "self"])
def test_pairs_re_solved_alone_give_the_batch_functions_answers_bitwise(form, kind):
    # The fused step re-solves only the pairs whose basis daqp renewed (PairResolver) and
    # keeps the batch Function's answers for the rest: both must be the same numbers, from
    # the MX batch (compiled engines) and from its SX expansion (the VM engine).
    import casadi as ca

    from planner.rigid_lp import PairResolver, _rigid_outputs

    arm, moving, obstacles, own = batches(form)
    batch = obstacles if kind == "obstacles" else own
    q, t = ca.MX.sym("q", arm.n), ca.MX.sym("t")
    code = ca.MX.sym("code", batch.width, 5 * len(batch.pairs))
    frames = arm.joint_frames()(q)
    outs = _rigid_outputs(batch, frames, t, code, conditioning=True)
    mx = ca.Function("batch", [q, t, code], [*outs, frames])
    resolver = PairResolver(batch)
    rng = np.random.default_rng(3)
    for fn in (Buffered(mx), Buffered(mx.expand())):
        for _ in range(3):
            qv, tv = Q0 + rng.normal(scale=0.25, size=7), rng.uniform(0.0, 2.0)
            ws = DescribingWorkspace(form)
            _plain(arm, moving, kind, qv, tv, form, ws)
            slots = np.zeros((len(batch.pairs), 5, batch.width))
            encode(batch, ws.basis, slots)
            fn.args[0][:], fn.args[1][...] = qv, tv
            fn.args[2].reshape(-1)[:] = slots.reshape(-1)
            res = fn()
            alone = [np.full_like(r, np.nan) for r in res[:6]]
            resolver(res[8], tv, slots, res[6], res[7], range(len(batch.pairs)), alone, 0)
            for a, b in zip(alone, res[:6], strict=True):
                assert np.array_equal(a, b)


@pytest.mark.parametrize("form", ["l1", "paper"])
def test_the_shared_conditioning_of_both_batches_is_each_batchs_own_bitwise(form):
    """The fused step conditions its batches in one Function (each body put in the world
    once); its centres and scales are those of each batch's own conditioning, to the bit."""
    from planner.rigid_lp import conditioning_function, conditionings_function

    arm, _, obstacles, own = batches(form)
    shared = conditionings_function((obstacles, own), arm.n)
    alone = [conditioning_function(b, arm.n) for b in (obstacles, own)]
    frames = arm.joint_frames()
    rng = np.random.default_rng(7)
    lower, upper = arm.limits.lower, arm.limits.upper
    for _ in range(20):
        q, t = rng.uniform(lower, upper), float(rng.uniform(0.0, 2.0))
        f = frames(q)
        together = [np.asarray(v) for v in shared(f, t)]
        apart = [np.asarray(v) for fn in alone for v in fn(f, t)]
        for a, b in zip(together, apart, strict=True):
            assert np.array_equal(a, b)
