"""What every arm model offers the controller and the plant, and the helpers they share.

An arm model (:class:`planner.robots.PlanarArm`, and the spatial arms built from URDF files)
exposes its quantities twice: as CasADi Functions in an :class:`ArmFunctions` (for composing
into the control law and the fused step) and as NumPy methods of the same names. The
controller reads only the kinematic Functions; the plant reads the dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import numpy.typing as npt

from planner.errors import InputError

__all__ = ["ArmFunctions", "ModelBuffer", "rk4_step", "spd_solve"]

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]

# Common subexpression elimination: the Lagrangian derivatives repeat many products of sines and
# cosines; for n = 4 it cuts `model` from 919 to 719 instructions (2.0 -> 1.35 us per call).
_OPTS = {"cse": True}


@dataclass(frozen=True)
class ArmFunctions:
    """The arm's CasADi Functions (SX). Vectors are columns: q, qd, tau are (n, 1).

    World frame, SI units, 0-based links (link ``i`` is the paper's link ``i + 1``).

    Attributes:
        joint_positions: ``(q) -> P`` (2, n+1): base, joints 1..n-1 and the tip, as columns.
        end_effector: ``(q) -> X`` (2, 1), eq. 31.
        jacobian: ``(q) -> Je`` (2, n) = dX/dq, eq. 2.
        jacobian_dot_qd: ``(q, qd) -> (2, 1)`` = (dJe/dt) qd, the velocity term of eq. 3.
        link_point_jacobians: n Functions, element ``i``: ``(q, x) -> Jc`` (2, n), the Jacobian
            of the world point ``x`` (2, 1) rigidly attached to link ``i`` (eq. 32-35 for any
            point and any link, including the last).
        point_jacobians: n Functions, element ``i``: ``(q, alpha) -> Jc`` (2, n), the Jacobian of
            the point at distance ``alpha`` (m) along link ``i`` from its proximal joint
            (eq. 32-35).
        link_vertices: ``(q) -> V`` (2, n*v), the vertex sets h_i(q), link by link: link ``i`` is
            columns ``i*v .. i*v + v - 1`` (v = vertices_per_link).
        mass_matrix: ``(q) -> H`` (n, n), eq. 4.
        coriolis: ``(q, qd) -> l`` (n, 1), the centrifugal and Coriolis torque l(q, qd) of eq. 4.
        gravity_torque: ``(q) -> g`` (n, 1), eq. 4.
        bias: ``(q, qd) -> l + g`` (n, 1).
        forward_dynamics: ``(q, qd, tau) -> qdd`` (n, 1) = H^-1 (tau - l - g).
        cartesian_inertia: ``(q) -> Hx`` (2, 2), eq. 7.
        cartesian_bias: ``(q, qd) -> Vx`` (2, 1), eq. 8.
        energy: ``(q, qd) -> (kinetic, potential)`` in J; potential is zero at y = 0.
        model: ``(q, qd) -> (P, Je, V, H, bias)``, the above evaluated at once.
        step: ``(x, tau, dt) -> x_next`` (2n, 1): RK4 over ``dt`` (s) of the state
            ``x = [q; qd]`` with ``tau`` held constant, in ``rk4_substeps`` equal substeps.
    """

    joint_positions: ca.Function
    end_effector: ca.Function
    jacobian: ca.Function
    jacobian_dot_qd: ca.Function
    link_point_jacobians: tuple[ca.Function, ...]
    point_jacobians: tuple[ca.Function, ...]
    link_vertices: ca.Function
    mass_matrix: ca.Function
    coriolis: ca.Function
    gravity_torque: ca.Function
    bias: ca.Function
    forward_dynamics: ca.Function
    cartesian_inertia: ca.Function
    cartesian_bias: ca.Function
    energy: ca.Function
    model: ca.Function
    step: ca.Function



class ModelBuffer:
    """Evaluates :attr:`ArmFunctions.model` through :meth:`casadi.Function.buffer`.

    The input and output arrays are allocated once and handed to CasADi as raw memory, so a call
    costs a few microseconds instead of tens. Results are views into those arrays: the next call
    overwrites them; copy what must be kept.

    Two ways to call: ``buf(q, qd)`` checks and copies the state in; for the fastest path write
    into :attr:`q` and :attr:`qd` in place and call :meth:`evaluate` (no checks).

    Inputs :attr:`q`, :attr:`qd`; outputs :attr:`joint_positions`, :attr:`jacobian`,
    :attr:`link_vertices`, :attr:`mass_matrix`, :attr:`bias` (world frame, SI units, 0-based
    links).
    """

    __slots__ = ("_bias", "_f", "_jacobian", "_mass", "_n", "_points", "_q", "_qd", "_vertices")

    def __init__(self, model: ca.Function, n: int, vertices_per_link: int) -> None:
        from planner._casadi import Buffered  # CasADi's column-major outputs, as transposes

        self._n = n
        self._f = Buffered(model)
        self._q, self._qd = self._f.args
        self._points, self._jacobian, vertices, self._mass, self._bias = self._f.results
        self._vertices = vertices.reshape(n, vertices_per_link, 2)

    # Read-only properties: rebinding an array would silently detach it from the buffer.
    @property
    def q(self) -> FloatArray:
        """Joint angles (rad) read by :meth:`evaluate`, shape (n,); write into it in place."""
        return self._q

    @property
    def qd(self) -> FloatArray:
        """Joint rates (rad/s) read by :meth:`evaluate`, shape (n,); write into it in place."""
        return self._qd

    @property
    def joint_positions(self) -> FloatArray:
        """Base, joints and tip (m) as rows, shape (n+1, 2)."""
        return self._points

    @property
    def jacobian(self) -> FloatArray:
        """End effector Jacobian Je (m/rad), shape (2, n), eq. 2."""
        return self._jacobian.T

    @property
    def link_vertices(self) -> FloatArray:
        """Vertex sets (m), shape (n, v, 2): ``link_vertices[i]`` is link ``i``'s h_i(q)."""
        return self._vertices

    @property
    def mass_matrix(self) -> FloatArray:
        """H(q) (kg m^2), shape (n, n), eq. 4."""
        return self._mass.T

    @property
    def bias(self) -> FloatArray:
        """l(q, qd) + g(q) (N m), shape (n,), eq. 4."""
        return self._bias

    def __call__(self, q: ArrayLike, qd: ArrayLike) -> ModelBuffer:
        """Evaluate at (q [rad], qd [rad/s]), both shape (n,) and finite; returns ``self``."""
        self._q[:] = _vector("q", q, self._n)
        self._qd[:] = _vector("qd", qd, self._n)
        self._f()
        return self

    def evaluate(self) -> ModelBuffer:
        """Evaluate at the state already in :attr:`q` and :attr:`qd`; returns ``self``."""
        self._f()
        return self



def rk4_step(forward: ca.Function, n: int, substeps: int) -> ca.Function:
    """``(x, tau, dt) -> x_next``: classic RK4 of xd = [qd; qdd(q, qd, tau)] over ``dt`` (s) in
    ``substeps`` equal substeps, tau held; built in SX so that it inlines when composed."""
    state = ca.SX.sym("x", 2 * n)
    tau = ca.SX.sym("tau", n)
    dt = ca.SX.sym("dt")

    def rate(x: ca.SX) -> ca.SX:
        return ca.vertcat(x[n:], forward(x[:n], x[n:], tau))

    h = dt / substeps
    x = state
    for _ in range(substeps):
        k1 = rate(x)
        k2 = rate(x + h / 2 * k1)
        k3 = rate(x + h / 2 * k2)
        k4 = rate(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("step", [state, tau, dt], [x], ["x", "tau", "dt"], ["x_next"], _OPTS)


def _function(
    name: str,
    inputs: list[ca.SX],
    outputs: list[ca.SX],
    names_in: list[str],
    names_out: list[str],
) -> ca.Function:
    # Dense outputs: NumPy callers and Function.buffer expect every entry stored.
    return ca.Function(name, inputs, [ca.densify(o) for o in outputs], names_in, names_out, _OPTS)


# --------------------------------------------------------------------- validation helpers
def _parameter_vector(name: str, value: ArrayLike, n: int | None) -> FloatArray:
    """A 1-D finite float array, of length n when given."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be a sequence of numbers, got {value!r}") from None
    if array.ndim != 1:
        raise InputError(f"{name}: must be a 1-D sequence, got shape {array.shape}")
    if n is not None and array.size != n:
        raise InputError(f"{name}: must have one value per link ({n}), got {array.size}")
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise InputError(f"{name}: must be finite, got {array[bad[0]]} at index {bad[0]}")
    return array


def _require(name: str, array: FloatArray, ok: npt.NDArray[np.bool_], what: str) -> None:
    bad = np.flatnonzero(~ok)
    if bad.size:
        raise InputError(f"{name}: {what}, got {array[bad[0]]} at index {bad[0]}")


def _frozen(array: FloatArray) -> FloatArray:
    array = array.copy()
    array.flags.writeable = False
    return array


def _scalar(name: str, value: float) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be a number, got {value!r}") from None
    if not np.isfinite(number):
        raise InputError(f"{name}: must be finite, got {number}")
    return number


def _non_negative_scalar(name: str, value: float) -> float:
    number = _scalar(name, value)
    if number < 0:
        raise InputError(f"{name}: must be non-negative, got {number}")
    return number


def _vector(name: str, value: ArrayLike, n: int) -> FloatArray:
    """A finite float array of shape (n,)."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be an array of numbers, got {value!r}") from None
    if array.shape != (n,):
        raise InputError(f"{name}: must have shape ({n},), got {array.shape}")
    if not np.isfinite(array).all():
        bad = int(np.flatnonzero(~np.isfinite(array))[0])
        raise InputError(f"{name}: must be finite, got {array[bad]} at index {bad}")
    return array


def _matrix(value: ca.DM) -> FloatArray:
    return np.asarray(value.full(), dtype=float)


def _column(value: ca.DM) -> FloatArray:
    return np.asarray(value.full(), dtype=float).ravel()



def spd_solve(a: ca.SX, b: ca.SX) -> ca.SX:
    """x = a^-1 b for a symmetric positive definite ``a`` (the mass matrix H), by Cholesky.

    Written out, because ``ca.solve`` on SX factors with a general QR: 206 instructions for
    n = 4 against 80 here, and the forward dynamics run 8 times a sample (RK4, 2 substeps).
    Cholesky without pivoting is backward stable on SPD matrices.
    """
    n = a.shape[0]
    low = [[ca.SX(0)] * n for _ in range(n)]
    for j in range(n):
        low[j][j] = ca.sqrt(a[j, j] - sum((low[j][k] ** 2 for k in range(j)), ca.SX(0)))
        for i in range(j + 1, n):
            low[i][j] = (a[i, j] - sum((low[i][k] * low[j][k] for k in range(j)), ca.SX(0))
                         ) / low[j][j]
    y: list[ca.SX] = []
    for i in range(n):
        y.append((b[i] - sum((low[i][k] * y[k] for k in range(i)), ca.SX(0))) / low[i][i])
    x: list[ca.SX] = [ca.SX(0)] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum((low[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))) / low[i][i]
    return ca.vertcat(*x)
