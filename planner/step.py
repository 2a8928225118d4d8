"""The whole control step as CasADi Functions, with the LP solver called only when needed.

One sample of the closed loop is, in the common case, one call::

    warm_loop(x, t, dt, s, basis)        -> every pair's LP re-solved exactly on its last basis
                                            (the p + 2 constraints active at its last optimum,
                                            :func:`planner.describing._vertex_sx`), its
                                            certificate, critical points and directions, the
                                            control law of eq. 12 and one RK4 step of the plant:
                                            x_next, s_next, tau, ..., "accepted"

A 1 kHz loop moves the arm by about a milliradian a sample, so a pair's optimal basis lasts
hundreds of samples (measured: 4 renewals in 7000 pair-samples on the Fig. 4 rollout, 19 in
30000 on five-link-two-obstacles). Where one went stale, the sample is::

    lp_data(x, t)                        -> the conditioned dual LP rows of every pair
    daqp, on the stale pairs             -> their solution, multipliers and a new basis
    closed_loop(x, t, dt, s, z, lam)     -> the rest of warm_loop

so no LP solver runs inside CasADi: the conic interfaces that code-generate (qrqp, osqp,
daqp through casadi) were measured wrong or inexact on this LP (``docs/design-notes.md``);
the basis re-solve is a 4 x 4 (5 x 5 in 3D) linear solve, which CasADi writes out. With
``block`` > 0 a fourth Function, ``horizon``, is ``warm_sample`` accumulated over ``block``
samples (``mapaccum``): no Python runs between them, and a block ends early at the first
sample whose basis went stale (that sample is then redone as above). All can be
code-generated to C and loaded back (``compiled=True``); :func:`planner.rollout.rollout`
checks in its tests that every engine gives the plain path's trajectory to 1e-9.

The controller part is :func:`planner.control.control_law` itself and the plant part is the
arm's own ``step``; nothing is written twice. A pair whose certificate fails (score > 1, or
daqp reports failure) makes the rollout redo that sample through the plain path, whose
polish and exact fallback repair it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from planner._casadi import Buffered, all_finite
from planner._compile import cache_dir, compile_functions, library_key, load_library
from planner.control import ConfigurationController
from planner.describing import _REG, DescribingWorkspace, _batch_functions, _vertex_function
from planner.errors import InputError, PlannerError

__all__ = ["FusedController", "FusedStep", "cache_dir", "compile_functions", "library_key",
           "load_library"]


class FusedStep:
    """``lp_data`` and ``closed_loop`` (see the module docstring) for one problem's loop.

    Args:
        arm: the plant's :class:`planner.robots.PlanarArm` (SI).
        controller: the :class:`ConfigurationController` whose law and states are used.
        compiled: code-generate both Functions to C, compile them with the system's C
            compiler and load the shared library (raises :class:`PlannerError` without one).
    """

    def __init__(self, arm, controller: ConfigurationController, *, compiled: bool = False,
                 block: int = 0, plant: bool = True, library_key: str | None = None,
                 functions: tuple[ca.Function, ...] | None = None) -> None:
        clr = controller.clearance
        if clr is None or clr.metric == "distance":
            raise PlannerError("the fused step needs obstacles and an LP metric (describing "
                               "or l1); the distance metric runs on the plain path")
        n, v = arm.n, arm.vertices_per_link
        nk, kmax = clr.base.shape[0], clr.base.shape[1]
        self.pairs, self.m, self.p, self.n = n * nk, v + kmax, 2, n
        if block and not plant:
            raise PlannerError("block: a horizon of samples needs the plant (plant=True)")
        self.plant, self._library_key = plant, library_key
        self.functions = functions or self._build(arm, controller, compiled, block)
        self.lp_data, self.closed_loop, self.warm_loop = self.functions[:3]
        self._data, self._loop = Buffered(self.lp_data), Buffered(self.closed_loop)
        self._warm = Buffered(self.warm_loop)
        self.block = self.functions[3].size_in(1)[1] if len(self.functions) > 3 else 0
        self._horizon = Buffered(self.functions[3]) if self.block else None
        # The controller's own workspace, under the key its plain path uses: a sample this
        # step cannot certify is redone by that path (the rollout calls controller.step), which
        # then starts from the same bases and daqp states as the plain engine would have, so
        # that the engines stay one trajectory (they parted by 0.3 rad when the redo ran on a
        # cold workspace of its own).
        self.workspace = clr.workspace if clr.workspace is not None else \
            DescribingWorkspace(clr.form)
        self._hess = _REG * np.eye(4)
        self._g = np.array([0.0, 0.0, -1.0, -1.0])
        self._z = self._loop.args[4].reshape(self.pairs, 4)
        self._lam = self._loop.args[5].reshape(self.pairs, 4 + self.m)
        self._key = (n, nk, v, kmax, 2, clr.form)  # planner.describing._Batch.key

    def _build(self, arm, controller, compiled: bool, block: int) -> tuple[ca.Function, ...]:
        clr = controller.clearance
        n, v = arm.n, arm.vertices_per_link
        nk, kmax = clr.base.shape[0], clr.base.shape[1]
        data, unpack, finish = _batch_functions(n, nk, v, kmax, 2, clr.form, clr.sizes)
        scale = controller.scale

        x, t, dt = ca.SX.sym("x", 2 * n), ca.SX.sym("t"), ca.SX.sym("dt")
        q, qd = x[:n], x[n:]
        ht = arm.functions.link_vertices(q) / scale  # (2, n v) in the problem's unit
        base = ca.DM(clr.base.reshape(-1, 2).T)
        vel = ca.DM(np.repeat(clr.velocity, kmax, axis=0).T)
        ft = base + t * vel
        a_t, bu, bl, lp_scale = data(ht, ft)
        lp_data = ca.Function("lp_data", [x, t], [a_t, bu, bl, lp_scale], ["x", "t"],
                              ["A", "bu", "bl", "scale"], {"cse": True})

        state = ca.SX.sym("state", controller.state.size)

        def sample_outputs(z, lam, sc, finish) -> list:
            """The sample from the LPs' (z, lam): certificate, law, plant step, records."""
            values, beta, mu, slack, znorm, w, viol = unpack(ht, ft, z, lam, sc)
            score, _, _, located, link, _, grad, _ = finish(ht, ft, values, beta, mu, slack,
                                                            znorm, w, viol)
            norm = ca.sqrt(ca.sum1(grad**2))
            directions = grad / ca.repmat(ca.fmax(norm, 1e-300), 2, 1) * ca.repmat(norm > 0, 2,
                                                                                   1)
            law = controller.law(q=q, qd=qd, t=t, dt=dt, state=state, values=values,
                                 points=(link * scale).T, directions=directions.T,
                                 located=located, slopes=norm.T / scale)
            # Without the plant (a controller for a real robot) x_next is x itself.
            x_next = arm.functions.step(x, law["tau"], dt) if self.plant else x
            return [x_next, law["state_next"], law["tau"], law["desired"], law["active"],
                    values, score, arm.functions.joint_positions(q)[:, -1],
                    arm.functions.link_vertices(q), law["yielding"]]

        z = ca.SX.sym("z", 4, self.pairs)
        lam = ca.SX.sym("lam", 4 + self.m, self.pairs)
        sc = ca.SX.sym("scale")
        closed_loop = ca.Function(
            "closed_loop", [x, t, dt, state, z, lam, sc], sample_outputs(z, lam, sc, finish),
            ["x", "t", "dt", "state", "z", "lam", "scale"],
            ["x_next", "state_next", "tau", "desired", "active", "values", "score", "ee",
             "vertices", "yielding"], {"cse": True})

        # The warm sample: every pair's LP re-solved on its last basis inside the Function;
        # its multipliers are exact, so the certificate needs no one-weight stand-ins.
        vertex = _vertex_function(n, nk, v, kmax, 2, clr.form, clr.sizes)
        basis = ca.SX.sym("basis", *vertex.size_in(2))
        ok, zb, lamb, scb = vertex(ht, ft, basis)
        _, _, finish_warm = _batch_functions(n, nk, v, kmax, 2, clr.form, clr.sizes,
                                             trivial=False)
        outs = sample_outputs(zb, lamb, scb, finish_warm)
        # Counted, not max-reduced: CasADi's mmax skips NaN (see planner._casadi.all_finite).
        accepted = ca.logic_and(ca.sum1(ok > 0.5) == self.pairs,
                                ca.sum1(outs[6] <= 1.0) == self.pairs)
        warm_loop = ca.Function(
            "warm_loop", [x, t, dt, state, basis], [*outs, accepted, ok, zb, lamb],
            ["x", "t", "dt", "state", "basis"],
            [*closed_loop.name_out(), "accepted", "ok", "z", "lam"], {"cse": True})
        functions = [lp_data, closed_loop, warm_loop]
        if block:
            # A block of samples with no Python in between: warm_loop accumulated over
            # ``block`` samples (x and the controller's states carried), "accepted" also
            # requiring a finite state and torque so that the first bad sample shows.
            finite = all_finite(outs[0], outs[2])
            sample = ca.Function(
                "warm_sample", [x, t, dt, state, basis],
                [*outs[:10], ca.logic_and(accepted, finite)],
                ["x", "t", "dt", "state", "basis"], [*closed_loop.name_out(), "accepted"],
                {"cse": True})
            acc = sample.mapaccum("horizon_samples", block, [0, 3], [0, 1])
            ins = [ca.MX.sym(nm, *sample.size_in(i)) for i, nm in enumerate(sample.name_in())]
            ins[1] = ca.MX.sym("t", 1, block)
            functions.append(ca.Function("horizon", ins, acc(*ins), sample.name_in(),
                                         sample.name_out()))
        if compiled:
            functions = compile_functions(functions, self._library_key)
        return tuple(functions)

    def __call__(self, x: np.ndarray, t: float, dt: float, state: np.ndarray):
        """One sample. Returns the output arrays of ``closed_loop`` (views; copy to keep).

        With every pair's last basis still optimal (the common case) this is one call of
        ``warm_loop``; otherwise the stale pairs are solved by daqp, which renews their bases,
        and the sample is evaluated by ``lp_data`` and ``closed_loop``.
        """
        ws = self.workspace
        if ws._key == self._key:
            args = self._warm.args
            args[0][:], args[1][...], args[2][...], args[3][:] = x, t, dt, state
            args[4].reshape(-1)[:] = ws.basis.reshape(-1)
            out = self._warm()
            if out[10][()] > 0.5:
                ws.stats["vertex"] += self.pairs
                return out[:10]
            ok, z, lam = out[11:]
            todo = np.flatnonzero(np.ravel(ok) < 0.5)
            self._z[:] = z.reshape(self.pairs, 4)
            self._lam[:] = lam.reshape(self.pairs, 4 + self.m)
            ws.stats["vertex"] += self.pairs - len(todo)
        else:
            ws.reset(self._key, self.pairs, 4, self.m)
            todo = range(self.pairs)
        return self.solve(x, t, dt, state, todo)

    def run_block(self, x: np.ndarray, k0: int, dt: float, state: np.ndarray
                  ) -> tuple[int, list[np.ndarray]]:
        """Samples k0, k0 + 1, ... as one ``horizon`` call, on the current bases.

        Returns (c, outputs): the first c samples were accepted (every basis optimal, every
        answer certified, state and torque finite) and ``outputs`` holds ``closed_loop``'s
        outputs of all ``block`` samples, one row per sample (rows from c on are invalid:
        the caller redoes sample k0 + c with :meth:`__call__`, which renews the bases).
        """
        ws = self.workspace
        if self._horizon is None or ws._key != self._key:
            return 0, []
        if np.count_nonzero(ws.basis) < ws.basis.shape[0] * ws.basis.shape[1]:
            return 0, []  # a pair without a basis would end the block at once: not worth it
        args = self._horizon.args
        args[0][:], args[2][...], args[3][:] = x, dt, state
        args[1].reshape(-1)[:] = np.arange(k0, k0 + self.block) * dt  # k dt, as the loop
        args[4].reshape(-1)[:] = ws.basis.reshape(-1)
        out = self._horizon()
        bad = np.flatnonzero(out[10] < 0.5)
        count = int(bad[0]) if bad.size else self.block
        ws.stats["vertex"] += count * self.pairs
        return count, out[:10]

    def solve(self, x: np.ndarray, t: float, dt: float, state: np.ndarray, todo) -> list:
        """The sample with the pairs ``todo`` solved by daqp (the rest keep ``_z``, ``_lam``)."""
        self._data.args[0][:] = x
        self._data.args[1][...] = t
        a, bu, bl, lp_scale = self._data()
        m = self.m
        for pair in todo:
            sol, _, flag, info = self.workspace.solve(pair, self._hess, self._g,
                                                      a[pair * m : (pair + 1) * m], bu, bl,
                                                      self._key)
            if flag < 1:  # NaN fails the certificate: the rollout redoes the sample exactly
                self._z[pair] = np.nan
                self._lam[pair] = np.nan
                continue
            self._z[pair] = sol
            self._lam[pair] = info["lam"]
        args = self._loop.args
        args[0][:], args[1][...], args[2][...], args[3][:] = x, t, dt, state
        args[6][...] = lp_scale
        return self._loop()


class FusedController:
    """The configuration controller alone as one Function a sample: what a real robot runs.

    ``step(t, q, qd, dt)`` -> joint torques (N m), like :meth:`ConfigurationController.step`
    (same torques, tested to 1e-9) but through :class:`FusedStep` without the plant:
    kinematics, every pair's LP on its last basis (daqp only where one went stale), the
    certificate and the law in one CasADi Function, optionally compiled to C. It keeps the
    controller's adaptation states (``state``) and the LP bases itself.

    Args:
        arm: the :class:`planner.robots.PlanarArm` whose kinematics the controller uses.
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
        x = np.concatenate([np.ravel(q), np.ravel(qd)]).astype(float)
        if x.shape != (2 * self.n,) or not np.all(np.isfinite(x)):
            raise InputError(f"q, qd: need {self.n} finite joint angles (rad) and rates "
                             f"(rad/s) each, got {np.shape(q)} and {np.shape(qd)}"
                             + ("" if x.shape != (2 * self.n,) else " with NaN or inf"))
        out = self._step(x, t, dt, self.state)
        if np.all(out[6] <= 1.0):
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
