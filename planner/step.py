"""The whole control step as two CasADi Functions around the LP solves.

One sample of the closed loop is::

    lp_data(x, t)                        -> the conditioned dual LP rows of every link-obstacle
                                            pair at the current pose (kinematics, vertices,
                                            moving obstacles, conditioning: all CasADi)
    daqp, once per pair                  -> the dual solution and its multipliers (warm started)
    closed_loop(x, t, dt, s, z, lam)     -> unpacking and certificate of the LPs, critical points
                                            and directions, the control law of eq. 12 and one
                                            RK4 step of the plant: x_next, s_next, tau, ...

so Python runs only the loop of daqp calls between two buffer calls. The LP stays outside
CasADi on purpose: the conic interfaces that code-generate (qrqp, osqp, daqp through casadi)
were measured wrong or inexact on this LP (``shared/notes/solvers.md``), and daqp's own API is
exact and takes ~2 us a pair. Both Functions can be code-generated to C and loaded back
(``compiled=True``); :func:`planner.rollout.rollout` checks in its tests that the plain, fused
and compiled engines give the same trajectory to 1e-9.

The controller part of ``closed_loop`` is :func:`planner.control.control_law` itself and the
plant part is the arm's own ``step``; nothing is written twice. A pair whose certificate fails
(score > 1, or daqp reports failure) makes the rollout redo that sample through the plain
path, whose polish and exact fallback repair it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from planner._casadi import Buffered
from planner.control import ConfigurationController
from planner.describing import _REG, DescribingWorkspace, _batch_functions
from planner.errors import PlannerError

__all__ = ["FusedStep", "compile_functions"]


class FusedStep:
    """``lp_data`` and ``closed_loop`` (see the module docstring) for one problem's loop.

    Args:
        arm: the plant's :class:`planner.robot.PlanarArm` (SI).
        controller: the :class:`ConfigurationController` whose law and states are used.
        compiled: code-generate both Functions to C, compile them with the system's C
            compiler and load the shared library (raises :class:`PlannerError` without one).
    """

    def __init__(self, arm, controller: ConfigurationController, *, compiled: bool = False,
                 functions: tuple[ca.Function, ca.Function] | None = None) -> None:
        clr = controller.clearance
        if clr is None or clr.metric == "distance":
            raise PlannerError("the fused step needs obstacles and an LP metric (describing "
                               "or l1); the distance metric runs on the plain path")
        n, v = arm.n, arm.vertices_per_link
        nk, kmax = clr.base.shape[0], clr.base.shape[1]
        self.pairs, self.m, self.p, self.n = n * nk, v + kmax, 2, n
        self.functions = functions or self._build(arm, controller, compiled)
        self.lp_data, self.closed_loop = self.functions
        self._data, self._loop = Buffered(self.lp_data), Buffered(self.closed_loop)
        self.workspace = DescribingWorkspace(clr.form)
        self._hess = _REG * np.eye(4)
        self._g = np.array([0.0, 0.0, -1.0, -1.0])
        self._z = self._loop.args[4].reshape(self.pairs, 4)
        self._lam = self._loop.args[5].reshape(self.pairs, 4 + self.m)
        self._key = ("fused", self.pairs, self.m)

    def _build(self, arm, controller, compiled: bool) -> tuple[ca.Function, ca.Function]:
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
        z = ca.SX.sym("z", 4, self.pairs)
        lam = ca.SX.sym("lam", 4 + self.m, self.pairs)
        sc = ca.SX.sym("scale")
        values, beta, mu, slack, znorm, w, viol = unpack(ht, ft, z, lam, sc)
        score, _, _, located, link, _, grad, _ = finish(ht, ft, values, beta, mu, slack, znorm,
                                                        w, viol)
        norm = ca.sqrt(ca.sum1(grad**2))
        directions = grad / ca.repmat(ca.fmax(norm, 1e-300), 2, 1) * ca.repmat(norm > 0, 2, 1)
        law = controller.law(q=q, qd=qd, t=t, dt=dt, state=state, values=values,
                             points=(link * scale).T, directions=directions.T, located=located)
        x_next = arm.functions.step(x, law["tau"], dt)
        closed_loop = ca.Function(
            "closed_loop", [x, t, dt, state, z, lam, sc],
            [x_next, law["state_next"], law["tau"], law["desired"], law["active"], values,
             score, arm.functions.joint_positions(q)[:, -1], arm.functions.link_vertices(q)],
            ["x", "t", "dt", "state", "z", "lam", "scale"],
            ["x_next", "state_next", "tau", "desired", "active", "values", "score", "ee",
             "vertices"], {"cse": True})
        if compiled:
            lp_data, closed_loop = compile_functions([lp_data, closed_loop])
        return lp_data, closed_loop

    def __call__(self, x: np.ndarray, t: float, dt: float, state: np.ndarray):
        """One sample. Returns the output arrays of ``closed_loop`` (views; copy to keep)."""
        self._data.args[0][:] = x
        self._data.args[1][...] = t
        a, bu, bl, lp_scale = self._data()
        m = self.m
        for pair in range(self.pairs):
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


def compile_functions(functions: list[ca.Function]) -> list[ca.Function]:
    """Code-generate ``functions`` into one C file, compile it and load it back.

    The library is cached under the system's temporary folder by a hash of the generated
    code, so a second rollout of the same problem does not compile again.
    """
    compiler = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if compiler is None:
        raise PlannerError("compiled=True needs a C compiler (cc or gcc, or $CC); "
                           "use the default engine instead")
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("planner_step.c", {"with_header": False})
        for f in functions:
            gen.add(f)
        source = Path(gen.generate(tmp + os.sep))
        digest = hashlib.sha256(source.read_bytes()).hexdigest()[:16]
        cache = Path(tempfile.gettempdir()) / "planner-compiled"
        cache.mkdir(exist_ok=True)
        lib = cache / f"step_{digest}.so"
        if not lib.exists():
            part = lib.with_suffix(f".{os.getpid()}.tmp")
            cmd = [compiler, "-O2", "-fPIC", "-shared", str(source), "-o", str(part), "-lm"]
            res = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if res.returncode != 0:
                raise PlannerError(f"compiling the step failed: {res.stderr.strip()[:400]}")
            os.replace(part, lib)
    return [ca.external(f.name(), str(lib)) for f in functions]
