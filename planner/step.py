"""The whole control step as CasADi Functions, with the LP solver called only when needed.

One sample of the closed loop is, in the common case, one call::

    warm_loop(x, t, dt, s, basis, scene) -> every pair's LP re-solved exactly on its last basis
                                            (the p + 2 constraints active at its last optimum,
                                            :func:`planner.describing._vertex_sx`), its
                                            certificate, critical points and directions, the
                                            control law of eq. 12 and one RK4 step of the plant:
                                            x_next, s_next, tau, ..., "accepted"

A 1 kHz loop moves the arm by about a milliradian a sample, so a pair's optimal basis lasts
hundreds of samples (measured: 4 renewals in 7000 pair-samples on the Fig. 4 rollout, 19 in
30000 on five-link-two-obstacles). Where one went stale, the sample is::

    lp_data(x, t, scene)                 -> the conditioned dual LP rows of every pair
    daqp, on the stale pairs             -> their solution, multipliers and a new basis
    closed_loop(x, t, dt, s, z, lam, scene) -> the rest of warm_loop

so no LP solver runs inside CasADi: the conic interfaces that code-generate (qrqp, osqp,
daqp through casadi) were measured wrong or inexact on this LP (``docs/design-notes.md``);
the basis re-solve is a 4 x 4 (5 x 5 in 3D) linear solve, which CasADi writes out. With
``block`` > 0 a fourth Function, ``horizon``, is ``warm_sample`` accumulated over ``block``
samples (``mapaccum``): no Python runs between them, and a block ends early at the first
sample whose basis went stale (that sample is then redone as above). All can be
code-generated to C and loaded back (``compiled=True``); :func:`planner.rollout.rollout`
checks in its tests that every engine gives the plain path's trajectory to 1e-9.

A spatial arm (:func:`rigid_mode`) re-solves its pairs on rigid vertex sets
(:mod:`planner.rigid_lp`) and its sample is two Functions, ``rigid_lp`` (every pair on its
basis) and ``rigid_law`` (the law and the plant on those answers; it reads rigid_lp's output
buffers), both expanded to SX when not compiled: where daqp renewed some bases, those pairs
alone are re-solved (:class:`planner.rigid_lp.PairResolver`) and the law runs once. Its
pairs beyond the law's reach (12 J_min, the l1 metric) are not re-solved: they read as their
bound, not located, as the plain path reads them
(:class:`planner.control.ClearanceEvaluator`), and their bases stay as they were in both.

``scene`` is the scene's numbers (:mod:`planner.parameters`: the law's, then the obstacles'
vertices and velocities), so that one set of Functions, and one compiled library, serves
every scene of a problem shape (:func:`planner.rollout.shape_key`); :class:`FusedStep` writes
them into the Functions' buffers once.

The controller part is :func:`planner.control.control_law` itself and the plant part is the
arm's own ``step``; nothing is written twice. A pair whose certificate fails (score > 1, or
daqp reports failure) makes the rollout redo that sample through the plain path, whose
polish and exact fallback repair it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner._casadi import Buffered, all_finite
from planner._compile import cache_dir, compile_functions, library_key, load_library
from planner.control import ConfigurationController
from planner.describing import (
    _REG,
    DescribingWorkspace,
    _batch_functions,
    _pair_list,
    _vertex_function,
)
from planner.errors import InputError, PlannerError

__all__ = ["FusedController", "FusedStep", "cache_dir", "compile_functions", "library_key",
           "load_library"]


@dataclass
class _Group:
    """One batch of LP pairs of the fused step (:func:`planner.describing._batch_functions`):
    the body-obstacle pairs (``kind`` "obstacles": the paired bodies against every obstacle)
    or a spatial arm's self pairs (``kind`` "self": all bodies against all bodies, only
    ``pairs``). ``workspace`` is the controller's own (its bases and daqp states)."""

    kind: str
    n: int
    nk: int
    s: int
    k: int
    sizes: tuple
    pairs: tuple | None
    bodies: tuple[int, ...]
    workspace: DescribingWorkspace
    key: tuple
    count: int = 0  # the batch's pairs (set in __post_init__: read every sample)

    def __post_init__(self) -> None:
        self.count = _count(self.n, self.nk, self.pairs)

    @property
    def m(self) -> int:
        return self.s + self.k


@functools.lru_cache(maxsize=64)
def _count(n: int, nk: int, pairs) -> int:
    return len(_pair_list(n, nk, pairs))


def _groups(arm, controller: ConfigurationController, p: int) -> list[_Group]:
    """The LP batches of a controller's pairs, in the law's pair order."""
    clr = controller.clearance
    v = arm.vertices_per_link
    out = []
    if clr.base is not None:
        nk, kmax = clr.base.shape[0], clr.base.shape[1]
        n = len(clr.bodies)
        out.append(_Group("obstacles", n, nk, v, kmax, clr.sizes, None, clr.bodies,
                          clr.workspace, (n, nk, v, kmax, p, clr.form)))
    if clr.self_pairs:
        b = len(arm.bodies)
        out.append(_Group("self", b, b, v, v, clr.own_sizes, clr.self_pairs, tuple(range(b)),
                          clr.self_workspace,
                          (b, b, v, v, p, clr.form, _pair_list(b, b, clr.self_pairs))))
    return out


def function_names(arm, block: int) -> tuple[str, ...]:
    """The names of a fused step's Functions (the compiled library holds them)."""
    if rigid_mode(arm):
        return ("rigid_lp", "rigid_law", "horizon")[: 3 if block else 2]
    return ("lp_data", "closed_loop", "warm_loop", "horizon")[: 4 if block else 3]


def _scene_vector(controller: ConfigurationController) -> np.ndarray:
    """The fused step's scene numbers (its Functions' last input): the law's
    (``controller.scene``), then the obstacles' vertices at t = 0 (padded, (K kmax, p) row
    by row) and velocities (K, p), in the problem's unit."""
    clr = controller.clearance
    if clr.base is None:
        return controller.scene
    return np.concatenate([controller.scene, clr.base.reshape(-1), clr.velocity.reshape(-1)])


def _scene_offset(controller: ConfigurationController, name: str) -> int:
    """Where the law's scene number ``name`` (a scalar) sits in the scene vector."""
    offset = 0
    for entry, shape in controller.scene_layout:
        if entry == name:
            return offset
        offset += int(np.prod(shape))
    raise PlannerError(f"the law has no scene number {name!r}")


def rigid_mode(arm) -> bool:
    """The fused step re-solves a spatial arm's LPs on rigid vertex sets (planner.rigid_lp)."""
    return arm.dim == 3 and hasattr(arm, "joint_frames")


_NONE = np.zeros(0, dtype=int)  # no pair changed


def _rigid_batch(arm, controller: ConfigurationController, group: _Group):
    """The :class:`planner.rigid_lp.RigidBatch` of a group: bodies in their joints' frames,
    obstacles at t = 0 (problem units)."""
    from planner.rigid_lp import RigidBatch

    clr, scale = controller.clearance, controller.scale
    local, joints = arm.body_local_vertices, arm.body_joints
    links = tuple((joints[b], local[b]) for b in group.bodies)
    if group.kind == "obstacles":
        others = tuple(("obstacle", clr.base[j], clr.velocity[j])
                       for j in range(clr.base.shape[0]))
    else:
        others = tuple(("body", joints[b], local[b]) for b in range(len(joints)))
    return RigidBatch(links, others, _pair_list(group.n, group.nk, group.pairs), clr.form,
                      scale, same=group.kind == "self")


class FusedStep:
    """``lp_data`` and ``closed_loop`` (see the module docstring) for one problem's loop.

    Args:
        arm: the plant's arm (:class:`planner.robots.PlanarArm` or
            :class:`~planner.robots.SpatialArm`, SI).
        controller: the :class:`ConfigurationController` whose law and states are used.
        compiled: code-generate both Functions to C, compile them with the system's C
            compiler and load the shared library (raises :class:`PlannerError` without one).
        plant_function: the plant's ``(x, tau, dt) -> x_next`` (default
            :func:`planner.plant.plant_step` of the arm: its torques saturated at the effort
            limits), as the plain path integrates it.

    The pairs come in groups (body-obstacle pairs, then a spatial arm's self pairs), each an
    LP batch with its own bases; ``workspace`` is the first group's. ``accepted`` says
    whether the last call's sample was answered by the warm Function with every pair
    certified (its scores are then all <= 1, and callers need not read them).
    """

    def __init__(self, arm, controller: ConfigurationController, *, compiled: bool = False,
                 block: int = 0, plant: bool = True, library_key: str | None = None,
                 functions: tuple[ca.Function, ...] | None = None,
                 plant_function: ca.Function | None = None) -> None:
        clr = controller.clearance
        self.accepted = False
        if clr is None or clr.metric == "distance":
            raise PlannerError("the fused step needs obstacles and an LP metric (describing "
                               "or l1); the distance metric runs on the plain path")
        self.p = arm.dim
        self.groups = _groups(arm, controller, self.p)
        self.n = arm.n
        self.pairs = sum(g.count for g in self.groups)
        self.m = self.groups[0].m
        if block and not plant:
            raise PlannerError("block: a horizon of samples needs the plant (plant=True)")
        self.plant, self._library_key = plant, library_key
        self._plant_function = plant_function
        # A spatial arm's bodies are rigid vertex sets: its warm sample is planner.rigid_lp's
        # (a stale pair goes to the plain path, which renews the basis).
        self.rigid = rigid_mode(arm)
        if self.rigid:
            self._init_rigid(arm, controller, compiled, block, functions)
            return
        self.functions = functions or self._build(arm, controller, compiled, block)
        self.lp_data, self.closed_loop, self.warm_loop = self.functions[:3]
        self._data, self._loop = Buffered(self.lp_data), Buffered(self.closed_loop)
        self._warm = Buffered(self.warm_loop)
        self.block = self.functions[3].size_in(1)[1] if len(self.functions) > 3 else 0
        self._horizon = Buffered(self.functions[3]) if self.block else None
        self.scene = _scene_vector(controller)
        self._set_scene([self._data, self._loop, self._warm, self._horizon])
        self.workspace = self.groups[0].workspace
        nz = self.p + 2
        self._hess = _REG * np.eye(nz)
        self._g = np.r_[np.zeros(self.p), -1.0, -1.0]
        # Per group: views of closed_loop's z and lam inputs (after x, t, dt, state).
        self._z = [self._loop.args[4 + 3 * i].reshape(g.count, nz)
                   for i, g in enumerate(self.groups)]
        self._lam = [self._loop.args[5 + 3 * i].reshape(g.count, nz + g.m)
                     for i, g in enumerate(self.groups)]
        self._outs = len(self.closed_loop.name_out())

    def _set_scene(self, buffers) -> None:
        """Write the scene's numbers into the last input of each Function (they stay there:
        one set of Functions serves any scene of this shape, see planner.parameters)."""
        for buf in buffers:
            if buf is None:
                continue
            arg = buf.args[-1]
            if arg.size != self.scene.size:
                raise PlannerError(f"functions: {buf.function.name()} reads {arg.size} scene "
                                   f"numbers, this problem has {self.scene.size} (built for "
                                   "another shape of problem)")
            arg.reshape(-1)[:] = self.scene

    def _build(self, arm, controller, compiled: bool, block: int) -> tuple[ca.Function, ...]:
        from planner.plant import plant_step

        clr = controller.clearance
        n, v, p = arm.n, arm.vertices_per_link, self.p
        scale = controller.scale
        x, t, dt = ca.SX.sym("x", 2 * n), ca.SX.sym("t"), ca.SX.sym("dt")
        q, qd = x[:n], x[n:]
        vt = arm.functions.link_vertices(q) / scale  # (p, B v) in the problem's unit

        def columns(bodies):
            return ca.horzcat(*[vt[:, b * v : (b + 1) * v] for b in bodies])

        # The scene's numbers are the Functions' last input (planner.parameters): the law's,
        # then the obstacles' vertices at t = 0 (p, K kmax) and velocities (p, K).
        law_scene = ca.SX.sym("law_scene", controller.scene.size)
        scene_parts = [law_scene]
        ft_obs = None
        if clr.base is not None:
            nk, kmax = clr.base.shape[0], clr.base.shape[1]
            base = ca.SX.sym("obstacle_vertices", p, nk * kmax)
            vel = ca.SX.sym("obstacle_velocities", p, nk)
            scene_parts += [ca.vec(base), ca.vec(vel)]
            ft_obs = base + t * ca.horzcat(*[ca.repmat(vel[:, j], 1, kmax) for j in range(nk)])
        scene = ca.vertcat(*scene_parts)
        data_in, fns = [], []
        for g in self.groups:
            ht = columns(g.bodies)
            ft = ft_obs if g.kind == "obstacles" else columns(range(len(arm.bodies)))
            data_in.append((ht, ft))
            fns.append(_batch_functions(g.n, g.nk, g.s, g.k, p, clr.form, g.sizes,
                                        pairs=g.pairs))
        lp_outs = []
        for (ht, ft), (data, _, _) in zip(data_in, fns, strict=True):
            lp_outs.extend(data(ht, ft))
        names = [f"{nm}{i}" for i in range(len(self.groups)) for nm in ("A", "bu", "bl", "scale")]
        lp_data = ca.Function("lp_data", [x, t, scene], lp_outs, ["x", "t", "scene"], names,
                              {"cse": True})

        state = ca.SX.sym("state", controller.state.size)
        step = self._plant_function or plant_step(arm)

        def sample_outputs(solutions, finishes) -> list:
            """The sample from each group's (z, lam, scale): certificate, law, plant step."""
            values, scores, located, links, others, grads = [], [], [], [], [], []
            for (ht, ft), (_, unpack, _), finish, (z, lam, sc) in zip(
                    data_in, fns, finishes, solutions, strict=True):
                val, beta, mu, slack, znorm, w, viol = unpack(ht, ft, z, lam, sc)
                score, _, _, loc, link, other, grad, _ = finish(ht, ft, val, beta, mu, slack,
                                                                znorm, w, viol)
                values.append(val)
                scores.append(score)
                located.append(loc)
                links.append(link)
                others.append(other)
                grads.append(grad)
            values, score = ca.vertcat(*values), ca.vertcat(*scores)
            located, link, grad = ca.vertcat(*located), ca.horzcat(*links), ca.horzcat(*grads)
            other = ca.horzcat(*others)
            norm = ca.sqrt(ca.sum1(grad**2))
            directions = grad / ca.repmat(ca.fmax(norm, 1e-300), p, 1) * ca.repmat(norm > 0, p,
                                                                                   1)
            law = controller.law(q=q, qd=qd, t=t, dt=dt, state=state, values=values,
                                 points=(link * scale).T, directions=directions.T,
                                 located=located, others=(other * scale).T,
                                 slopes=norm.T / scale, scene=law_scene)
            # Without the plant (a controller for a real robot) x_next is x itself.
            x_next = step(x, law["tau"], dt) if self.plant else x
            return [x_next, law["state_next"], law["tau"], law["desired"], law["active"],
                    values, score, arm.functions.joint_positions(q)[:, -1],
                    arm.functions.link_vertices(q), law["yielding"]]

        nz = p + 2
        cold_in, cold_names, solutions = [], [], []
        for i, g in enumerate(self.groups):
            z = ca.SX.sym(f"z{i}", nz, g.count)
            lam = ca.SX.sym(f"lam{i}", nz + g.m, g.count)
            sc = ca.SX.sym(f"scale{i}")
            cold_in += [z, lam, sc]
            cold_names += [f"z{i}", f"lam{i}", f"scale{i}"]
            solutions.append((z, lam, sc))
        out_names = ["x_next", "state_next", "tau", "desired", "active", "values", "score", "ee",
                     "vertices", "yielding"]
        closed_loop = ca.Function(
            "closed_loop", [x, t, dt, state, *cold_in, scene],
            sample_outputs(solutions, [finish for _, _, finish in fns]),
            ["x", "t", "dt", "state", *cold_names, "scene"], out_names, {"cse": True})

        # The warm sample: every pair's LP re-solved on its last basis inside the Function;
        # its multipliers are exact, so the certificate needs no one-weight stand-ins.
        bases, warm_solutions, warm_finishes, oks, extra, extra_names = [], [], [], [], [], []
        for i, ((ht, ft), g) in enumerate(zip(data_in, self.groups, strict=True)):
            vertex = _vertex_function(g.n, g.nk, g.s, g.k, p, clr.form, g.sizes, g.pairs)
            basis = ca.SX.sym(f"basis{i}", *vertex.size_in(2))
            ok, zb, lamb, scb = vertex(ht, ft, basis)
            bases.append(basis)
            warm_solutions.append((zb, lamb, scb))
            warm_finishes.append(_batch_functions(g.n, g.nk, g.s, g.k, p, clr.form, g.sizes,
                                                  trivial=False, pairs=g.pairs)[2])
            oks.append(ok)
            extra += [ok, zb, lamb]
            extra_names += [f"ok{i}", f"z{i}", f"lam{i}"]
        outs = sample_outputs(warm_solutions, warm_finishes)
        ok_all = ca.vertcat(*oks)
        # Counted, not max-reduced: CasADi's mmax skips NaN (see planner._casadi.all_finite).
        accepted = ca.logic_and(ca.sum1(ok_all > 0.5) == self.pairs,
                                ca.sum1(outs[6] <= 1.0) == self.pairs)
        basis_names = [f"basis{i}" for i in range(len(self.groups))]
        warm_loop = ca.Function(
            "warm_loop", [x, t, dt, state, *bases, scene], [*outs, accepted, *extra],
            ["x", "t", "dt", "state", *basis_names, "scene"],
            [*out_names, "accepted", *extra_names], {"cse": True})
        functions = [lp_data, closed_loop, warm_loop]
        if block:
            # A block of samples with no Python in between: warm_loop accumulated over
            # ``block`` samples (x and the controller's states carried), "accepted" also
            # requiring a finite state and torque so that the first bad sample shows.
            finite = all_finite(outs[0], outs[2])
            sample = ca.Function(
                "warm_sample", [x, t, dt, state, *bases, scene],
                [*outs[:10], ca.logic_and(accepted, finite)],
                ["x", "t", "dt", "state", *basis_names, "scene"], [*out_names, "accepted"],
                {"cse": True})
            acc = sample.mapaccum("horizon_samples", block, [0, 3], [0, 1])
            ins = [ca.MX.sym(nm, *sample.size_in(i)) for i, nm in enumerate(sample.name_in())]
            ins[1] = ca.MX.sym("t", 1, block)
            functions.append(ca.Function("horizon", ins, acc(*ins), sample.name_in(),
                                         sample.name_out()))
        if compiled:
            functions = compile_functions(functions, self._library_key)
        return tuple(functions)

    # ------------------------------------------------------------------ rigid sets (spatial)
    def _init_rigid(self, arm, controller, compiled, block, functions) -> None:
        from planner.rigid_lp import encode

        self.scene = _scene_vector(controller)
        self._encode = encode
        nz = self.p + 2
        self.batches = [_rigid_batch(arm, controller, g) for g in self.groups]
        self.functions = functions or self._build_rigid(arm, controller, compiled, block)
        self.rigid_lp, self.rigid_law = self.functions[:2]
        self.lp_data = self.closed_loop = self.warm_loop = None
        self._lp, self._law = Buffered(self.rigid_lp), Buffered(self.rigid_law)
        for k, res in enumerate(self._lp.results[:6]):  # rigid_law reads rigid_lp's outputs
            self._law.bind_arg(4 + k, res)
        for k in (0, 1):  # and its x and t
            self._law.bind_arg(k, self._lp.args[k])
        from planner.rigid_lp import PairResolver

        self._resolvers = [PairResolver(b) for b in self.batches]
        self._offsets = np.cumsum([0] + [g.count for g in self.groups])[:-1].tolist()
        self._changed: list[np.ndarray | None] = [None] * len(self.groups)
        self.block = self.functions[2].size_in(1)[1] if len(self.functions) > 2 else 0
        self._horizon = Buffered(self.functions[2]) if self.block else None
        self._set_scene([self._lp, self._law, self._horizon])
        self.workspace = self.groups[0].workspace
        self._outs = 10
        # Each group's slots live in rigid_lp's own input buffer (P, p + 2, width), so a
        # sample copies nothing; _sync_codes re-encodes the pairs whose basis changed.
        self._codes = [self._lp.args[2 + i].reshape(g.count, nz, b.width)
                       for i, (g, b) in enumerate(zip(self.groups, self.batches, strict=True))]
        clr = controller.clearance
        self._scale, self._form, self._v = controller.scale, clr.form, arm.vertices_per_link
        self._vertices = Buffered(arm.functions.link_vertices)  # (q) -> (p, B v), m
        self._obstacles_at = clr.obstacles_at
        self._encoded: list[tuple | None] = [None] * len(self.groups)
        self._encoded_bases: list[np.ndarray | None] = [None] * len(self.groups)

    def _build_rigid(self, arm, controller, compiled: bool, block: int
                     ) -> tuple[ca.Function, ...]:
        """``rigid_lp`` (x, t, codes) -> every pair's re-solve on its basis (ok, values,
        link, other, gradient, located) and ``rigid_law`` (x, t, dt, state, those) -> the
        sample's outputs and "accepted": two Functions, so that a sample whose bases went
        stale evaluates the law once, on the renewed answers. ``horizon`` is the two
        composed, accumulated over ``block`` samples. Not compiled, both are expanded to SX
        (fewer instructions: the law's unread outputs dropped, no MX calls)."""
        from planner.plant import plant_step
        from planner.rigid_lp import _rigid_outputs, conditionings_function

        n, p, scale = arm.n, self.p, controller.scale
        x, t, dt = ca.MX.sym("x", 2 * n), ca.MX.sym("t"), ca.MX.sym("dt")
        state = ca.MX.sym("state", controller.state.size)
        q, qd = x[:n], x[n:]
        frames = arm.joint_frames()(q)
        codes = [ca.MX.sym(f"code{i}", b.width, (p + 2) * g.count)
                 for i, (g, b) in enumerate(zip(self.groups, self.batches, strict=True))]
        # The scene's numbers (planner.parameters), the last input of every Function: the
        # law's, then the obstacles' vertices at t = 0 (p, K kmax) and velocities (p, K).
        clr, nl = controller.clearance, controller.scene.size
        scene = ca.MX.sym("scene", self.scene.size)
        obstacles = None
        if clr.base is not None:
            nk, kmax = clr.base.shape[0], clr.base.shape[1]
            obstacles = (ca.reshape(scene[nl : nl + p * nk * kmax], p, nk * kmax),
                         ca.reshape(scene[nl + p * nk * kmax :], p, nk))
        # The batches' conditionings in one Function: they put the same bodies in the world.
        cond = conditionings_function(self.batches, n, obstacles is not None)
        conditioned = cond(frames, t, *(obstacles or ()))
        # Pairs beyond every task's reach are not re-solved (ClearanceEvaluator's reach):
        # a multiple of J_min, which is a scene number (one library serves every J_min).
        reach = None
        if clr.reach is not None:
            reach = (clr.reach / controller.policy.j_min) \
                * scene[_scene_offset(controller, "j_min")]
        parts = [_rigid_outputs(b, frames, t, c, conditioning=True,
                                obstacles=obstacles if g.kind == "obstacles" else None,
                                conditioned=conditioned[2 * i : 2 * i + 2], reach=reach)
                 for i, (g, b, c) in enumerate(zip(self.groups, self.batches, codes,
                                                   strict=True))]
        lp_outs = [ca.vertcat(*[o[0] for o in parts]), ca.vertcat(*[o[1] for o in parts]),
                   *(ca.horzcat(*[o[k] for o in parts]) for k in (2, 3, 4)),
                   ca.vertcat(*[o[5] for o in parts])]
        lp_names = ["ok", "pair_values", "link", "other", "gradient", "located"]
        code_names = [f"code{i}" for i in range(len(codes))]
        # Also the frames and each batch's conditioning: a sample whose bases were renewed
        # re-solves those pairs alone from them (planner.rigid_lp.PairResolver).
        extra = [frames, *(v for o in parts for v in o[6:8])]
        extra_names = ["frames", *(f"{nm}{i}" for i in range(len(parts))
                                   for nm in ("centre", "sigma"))]
        rigid_lp = ca.Function("rigid_lp", [x, t, *codes, scene], [*lp_outs, *extra],
                               ["x", "t", *code_names, "scene"], [*lp_names, *extra_names])
        lp_in = [ca.MX.sym(nm, o.sparsity()) for nm, o in zip(lp_names, lp_outs, strict=True)]
        ok, values, link, other, grad, located = lp_in
        norm = ca.sqrt(ca.sum1(grad**2))
        directions = grad / ca.repmat(ca.fmax(norm, 1e-300), p, 1) * ca.repmat(norm > 0, p, 1)
        law = controller.law(q=q, qd=qd, t=t, dt=dt, state=state, values=values,
                             points=(link * scale).T, directions=directions.T,
                             located=located, others=(other * scale).T,
                             slopes=norm.T / scale, scene=scene[:nl])
        step = self._plant_function or plant_step(arm)
        x_next = step(x, law["tau"], dt) if self.plant else x
        score = ca.if_else(ok > 0.5, 0.0, 2.0)  # > 1: not certified, the plain path redoes it
        accepted = ca.logic_and(ca.sum1(ok > 0.5) == self.pairs,
                                all_finite(x_next, law["tau"]))
        outs = [x_next, law["state_next"], law["tau"], law["desired"], law["active"], values,
                score, arm.functions.end_effector(q), ca.DM.zeros(p, 0), law["yielding"]]
        out_names = ["x_next", "state_next", "tau", "desired", "active", "values", "score", "ee",
                     "vertices", "yielding"]
        rigid_law = ca.Function("rigid_law", [x, t, dt, state, *lp_in, scene],
                                [*outs, accepted],
                                ["x", "t", "dt", "state", *lp_names, "scene"],
                                [*out_names, "accepted"])
        names = ["x", "t", "dt", "state", *code_names, "scene"]
        warm = ca.Function("warm_loop", [x, t, dt, state, *codes, scene],
                           rigid_law(x, t, dt, state, *rigid_lp(x, t, *codes, scene)[:6],
                                     scene),
                           names, [*out_names, "accepted"])
        functions = [rigid_lp, rigid_law]
        if not compiled:
            # cse: the batches' conditionings transform the same bodies' vertices. Expanded,
            # a reach's conditionals evaluate both sides (SX has no branches): the same
            # instructions a sample as without the reach (2.34M against 2.32M, callgrind on
            # the bench's states), where MX kept them (2.17M) but ran 30-60% slower with the
            # caches emptied between samples, as a robot's other work empties them.
            functions = [f.expand(f.name(), {"cse": True}) for f in functions]
        if block:
            acc = warm.mapaccum("horizon_samples", block, [0, 3], [0, 1])
            ins = [ca.MX.sym(nm, *warm.size_in(i)) for i, nm in enumerate(warm.name_in())]
            ins[1] = ca.MX.sym("t", 1, block)
            functions.append(ca.Function("horizon", ins, acc(*ins), warm.name_in(),
                                         warm.name_out()))
        if compiled:
            functions = compile_functions(functions, self._library_key)
        return tuple(functions)

    def _sync_codes(self) -> bool:
        """Re-encode the slots of the pairs whose basis changed in their group's workspace
        (all of a group whose basis array was replaced); False where a group has no bases of
        this shape yet (then the plain path makes them)."""
        for i, g in enumerate(self.groups):
            ws = g.workspace
            if ws._key != g.key or ws.basis is None:
                return False
            version = (id(ws.basis), ws.version)
            if self._encoded[i] == version:
                self._changed[i] = _NONE
                continue
            last = self._encoded_bases[i]
            if self._encoded[i] is None or self._encoded[i][0] != version[0] \
                    or last is None or last.shape != ws.basis.shape:
                self._encode(self.batches[i], ws.basis, self._codes[i])
                self._encoded_bases[i] = ws.basis.copy()
                self._changed[i] = None  # all of them
            else:
                changed = np.flatnonzero(np.any(ws.basis != last, axis=(1, 2)))
                if changed.size:
                    self._encode(self.batches[i], ws.basis, self._codes[i], changed)
                    last[changed] = ws.basis[changed]
                self._changed[i] = changed
            self._encoded[i] = version
        return True

    def _rigid_call(self, x, t, dt, state):
        """The warm sample: every pair re-solved on its basis (``rigid_lp``); where some
        pairs' bases went stale, daqp renews them (on the plain path's own LP data, in the
        shared workspace) and the pairs are re-solved on the new bases; then the law
        (``rigid_law``). None where a group has no bases yet."""
        lp_args, args = self._lp.args, self._law.args
        lp_args[0][:], lp_args[1][...] = x, t
        if not self._sync_codes():
            return None
        lp = self._lp()
        ok = lp[0] > 0.5
        if not ok.all() and self._renew(x[: self.n], t, ok):
            if not self._sync_codes():
                return None
            if any(c is None for c in self._changed):
                self._lp()
            else:  # only the renewed pairs: the others' inputs, hence answers, are unchanged
                for i, resolver in enumerate(self._resolvers):
                    if self._changed[i].size:
                        resolver(lp[6], t, self._codes[i], lp[7 + 2 * i], lp[8 + 2 * i],
                                 self._changed[i], lp[:6], self._offsets[i])
        args[2][...], args[3][:] = dt, state  # x and t: rigid_lp's buffers
        out = self._law()
        if out[10][()] > 0.5:
            self.accepted = True
            for g in self.groups:
                g.workspace.stats["vertex"] += g.count
        return out[:10]

    def _renew(self, q: np.ndarray, t: float, ok: np.ndarray) -> bool:
        """daqp on the pairs that are not ``ok``: the plain path's LP data of their batch
        (:func:`planner.describing._batch`, from the world vertices), its bases renewed in the
        shared workspace. False where a solve failed (the plain path then redoes the sample)."""
        from planner.describing import _batch

        scale = self._scale
        self._vertices.args[0][:] = q
        verts = self._vertices()[0].reshape(-1, self._v, self.p) / scale  # (B, v, p)
        start = 0
        for g in self.groups:
            stale = np.flatnonzero(~ok[start : start + g.count])
            start += g.count
            if not stale.size:
                continue
            if g.kind == "obstacles":
                hp, fp = verts[list(g.bodies)], self._obstacles_at(t)
            else:
                hp = fp = verts
            batch = _batch(g.n, g.nk, g.s, g.k, self.p, self._form, g.sizes, g.pairs)
            batch.data.args[0][:] = hp.reshape(-1, self.p)
            batch.data.args[1][:] = fp.reshape(-1, self.p)
            a, bu, bl, _ = batch.data()
            m = g.m
            for pair in stale:
                _, _, flag, _ = g.workspace.solve(int(pair), batch.hess, batch.g,
                                                  a[pair * m : (pair + 1) * m], bu, bl,
                                                  batch.key)
                if flag < 1:
                    return False
        return True

    def _rigid_block(self, x, k0, dt, state):
        if self._horizon is None or not self._sync_codes():
            return 0, []
        args = self._horizon.args
        args[0][:], args[2][...], args[3][:] = x, dt, state
        args[1].reshape(-1)[:] = np.arange(k0, k0 + self.block) * dt  # k dt, as the loop
        for i, code in enumerate(self._codes):
            args[4 + i].reshape(-1)[:] = code.reshape(-1)  # rigid_lp's buffer of slots
        out = self._horizon()
        bad = np.flatnonzero(out[10] < 0.5)
        count = int(bad[0]) if bad.size else self.block
        for g in self.groups:
            g.workspace.stats["vertex"] += count * g.count
        return count, out[:10]

    def _fresh(self) -> bool:
        """Every group's workspace holds bases of this step's shape."""
        return all(g.workspace._key == g.key and g.workspace.basis is not None
                   for g in self.groups)

    def __call__(self, x: np.ndarray, t: float, dt: float, state: np.ndarray):
        """One sample. Returns the output arrays of ``closed_loop`` (views; copy to keep).

        With every pair's last basis still optimal (the common case) this is one call of
        ``warm_loop``; otherwise the stale pairs are solved by daqp, which renews their bases,
        and the sample is evaluated by ``lp_data`` and ``closed_loop``.
        """
        self.accepted = False
        if self.rigid:
            out = self._rigid_call(x, t, dt, state)
            if out is None:  # no bases yet: a failing score sends the sample to the plain path
                return [x, state, np.zeros(self.n), None, None, None,
                        np.full(self.pairs, 2.0), None, None, None]
            return out
        nz = self.p + 2
        if self._fresh():
            args = self._warm.args
            args[0][:], args[1][...], args[2][...], args[3][:] = x, t, dt, state
            for i, g in enumerate(self.groups):
                args[4 + i].reshape(-1)[:] = g.workspace.basis.reshape(-1)
            out = self._warm()
            k = self._outs
            if out[k][()] > 0.5:
                self.accepted = True
                for g in self.groups:
                    g.workspace.stats["vertex"] += g.count
                return out[:k]
            todo = []
            for i, g in enumerate(self.groups):
                ok, z, lam = out[k + 1 + 3 * i : k + 4 + 3 * i]
                stale = np.flatnonzero(np.ravel(ok) < 0.5)
                self._z[i][:] = z.reshape(g.count, nz)
                self._lam[i][:] = lam.reshape(g.count, nz + g.m)
                g.workspace.stats["vertex"] += g.count - len(stale)
                todo.append(stale)
        else:
            todo = []
            for g in self.groups:
                g.workspace.reset(g.key, g.count, nz, g.m)
                todo.append(range(g.count))
        return self.solve(x, t, dt, state, todo)

    def run_block(self, x: np.ndarray, k0: int, dt: float, state: np.ndarray
                  ) -> tuple[int, list[np.ndarray]]:
        """Samples k0, k0 + 1, ... as one ``horizon`` call, on the current bases.

        Returns (c, outputs): the first c samples were accepted (every basis optimal, every
        answer certified, state and torque finite) and ``outputs`` holds ``closed_loop``'s
        outputs of all ``block`` samples, one row per sample (rows from c on are invalid:
        the caller redoes sample k0 + c with :meth:`__call__`, which renews the bases).
        """
        if self.rigid:
            return self._rigid_block(x, k0, dt, state)
        if self._horizon is None or not self._fresh():
            return 0, []
        for g in self.groups:  # a pair without a basis would end the block at once
            if np.count_nonzero(g.workspace.basis) < (g.workspace.basis.shape[0]
                                                       * g.workspace.basis.shape[1]):
                return 0, []
        args = self._horizon.args
        args[0][:], args[2][...], args[3][:] = x, dt, state
        args[1].reshape(-1)[:] = np.arange(k0, k0 + self.block) * dt  # k dt, as the loop
        for i, g in enumerate(self.groups):
            args[4 + i].reshape(-1)[:] = g.workspace.basis.reshape(-1)
        out = self._horizon()
        k = self._outs
        bad = np.flatnonzero(out[k] < 0.5)
        count = int(bad[0]) if bad.size else self.block
        for g in self.groups:
            g.workspace.stats["vertex"] += count * g.count
        return count, out[:k]

    def solve(self, x: np.ndarray, t: float, dt: float, state: np.ndarray, todo) -> list:
        """The sample with each group's pairs ``todo[i]`` solved by daqp (the rest keep their
        ``_z``, ``_lam``)."""
        self._data.args[0][:] = x
        self._data.args[1][...] = t
        lp = self._data()
        args = self._loop.args
        for i, g in enumerate(self.groups):
            a, bu, bl, lp_scale = lp[4 * i : 4 * i + 4]
            m = g.m
            for pair in todo[i]:
                sol, _, flag, info = g.workspace.solve(pair, self._hess, self._g,
                                                       a[pair * m : (pair + 1) * m], bu, bl,
                                                       g.key)
                if flag < 1:  # NaN fails the certificate: the rollout redoes the sample exactly
                    self._z[i][pair] = np.nan
                    self._lam[i][pair] = np.nan
                    continue
                self._z[i][pair] = sol
                self._lam[i][pair] = info["lam"]
            args[6 + 3 * i][...] = lp_scale
        args[0][:], args[1][...], args[2][...], args[3][:] = x, t, dt, state
        return self._loop()


class FusedController:
    """The configuration controller alone as one Function a sample: what a real robot runs.

    ``step(t, q, qd, dt)`` -> joint torques (N m), like :meth:`ConfigurationController.step`
    (same torques, tested to 1e-9) but through :class:`FusedStep` without the plant:
    kinematics, every pair's LP on its last basis (daqp only where one went stale), the
    certificate and the law in one CasADi Function, optionally compiled to C. It keeps the
    controller's adaptation states (``state``) and the LP bases itself.

    Args:
        arm: the :class:`planner.robots.PlanarArm` or :class:`~planner.robots.SpatialArm`
            whose kinematics the controller uses.
        controller: the :class:`ConfigurationController` whose law and initial states are used
            (its own ``step`` stays usable; the two keep separate states).
        compiled: code-generate the Function to C (needs a C compiler).
    """

    def __init__(self, arm, controller: ConfigurationController, *,
                 compiled: bool = False) -> None:
        self._step = FusedStep(arm, controller, compiled=compiled, plant=False)
        self._controller = controller
        self.state = controller.state.copy()
        self.n = arm.n

    def step(self, t: float, q: np.ndarray, qd: np.ndarray, dt: float) -> np.ndarray:
        """Torque (N m) for the sample at t (s) from measured q (rad), qd (rad/s); advances
        the adaptation states by dt (s). A sample whose LP answers fail their certificate
        (rare: see the module docstring) is computed by the controller's plain path."""
        x = np.concatenate((q, qd), axis=None, dtype=float)
        if x.shape != (2 * self.n,) or not np.isfinite(x).all():
            raise InputError(f"q, qd: need {self.n} finite joint angles (rad) and rates "
                             f"(rad/s) each, got {np.shape(q)} and {np.shape(qd)}"
                             + ("" if x.shape != (2 * self.n,) else " with NaN or inf"))
        out = self._step(x, t, dt, self.state)
        if self._step.accepted or np.all(out[6] <= 1.0):
            self.state = out[1].copy()
            return out[2].copy()
        ctl = self._controller
        saved, ctl.state = ctl.state, self.state.copy()
        try:
            tau = ctl.step(t, np.asarray(q, dtype=float), np.asarray(qd, dtype=float), dt).torque
            self.state = ctl.state.copy()
        finally:
            ctl.state = saved
        return tau
