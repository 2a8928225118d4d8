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

__all__ = [
    "ArmFunctions",
    "ArmMethods",
    "JointLimits",
    "ModelBuffer",
    "orientation_error",
    "point_jacobian",
    "rk4_step",
    "spd_solve",
]

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]

# Common subexpression elimination: the Lagrangian derivatives repeat many products of sines and
# cosines; for n = 4 it cuts `model` from 919 to 719 instructions (2.0 -> 1.35 us per call).
_OPTS = {"cse": True}

# Poses sampled by ArmMethods.least_joint_inertia: 256 find the least over 2000 poses to within
# 6% on every joint of the Panda, UR5, xArm7 and Kinova but the Kinova's first (0.14 x there,
# where its damping stays 2x inside the bound even at the smaller value), in ~5 ms.
LEAST_INERTIA_STATES = 256


@dataclass(frozen=True)
class ArmFunctions:
    """The arm's CasADi Functions (SX). Vectors are columns: q, qd, tau are (n, 1).

    World frame, SI units, 0-based joints. ``d`` is the world's dimension: 2 for a planar arm
    (:class:`~planner.robots.PlanarArm`), 3 for a spatial one
    (:class:`~planner.robots.SpatialArm`); ``a`` is the dimension of rotations: 1 in the plane
    (an angle about e_z), 3 in space. The collision **bodies** are the vertex sets
    ``link_vertices`` holds: a planar arm's link ``i`` is body ``i``; a spatial arm's bodies
    are its URDF links with collision geometry (the arm's ``bodies`` names them and
    ``body_joints`` gives the last joint that moves each, -1 for the base).

    Attributes:
        joint_positions: ``(q) -> P`` (d, n+1): joint 0..n-1's position (a point on its axis)
            and the end effector's, as columns. Planar: the base (joint 0) is the origin.
        joint_axes: ``(q) -> A`` (a, n): each joint's unit rotation axis in the world. Planar:
            (1, n) of ones (every axis is e_z).
        end_effector: ``(q) -> X`` (d, 1), eq. 31.
        end_effector_rotation: ``(q) -> R`` (d, d): the end-effector frame's axes in the world
            (world-from-frame). Planar: the rotation by the last link's absolute angle.
        jacobian: ``(q) -> Je`` (d, n) = dX/dq, eq. 2.
        angular_jacobian: ``(q) -> Jw`` (a, n): the end-effector frame's angular velocity is
            ``Jw qd`` (world frame). Planar: (1, n) of ones.
        jacobian_dot_qd: ``(q, qd) -> (d, 1)`` = (dJe/dt) qd, the velocity term of eq. 3.
        angular_jacobian_dot_qd: ``(q, qd) -> (a, 1)`` = (dJw/dt) qd.
        link_point_jacobians: one Function per body, element ``i``: ``(q, x) -> Jc`` (d, n),
            the Jacobian of the world point ``x`` (d, 1) rigidly attached to body ``i``
            (eq. 32-35 for any point and any body): column ``j`` is ``a_j x (x - p_j)`` for the
            joints that move the body (see :func:`point_jacobian`), zero for the others.
        point_jacobians: one Function per body, element ``i``: ``(q, r) -> Jc`` (d, n), the
            Jacobian of the point with body-fixed coordinates ``r``. Planar: ``r = alpha``
            (1, 1), the distance (m) along link ``i`` from its proximal joint (eq. 32-35);
            spatial: ``r`` (3, 1) in the body's URDF link frame.
        link_vertices: ``(q) -> V`` (d, bodies*v), the vertex sets h_i(q), body by body:
            body ``i`` is columns ``i*v .. i*v + v - 1`` (v = vertices_per_link; a body with
            fewer vertices repeats one).
        mass_matrix: ``(q) -> H`` (n, n), eq. 4.
        coriolis: ``(q, qd) -> l`` (n, 1), the centrifugal and Coriolis torque l(q, qd) of eq. 4.
        gravity_torque: ``(q) -> g`` (n, 1), eq. 4.
        bias: ``(q, qd) -> l + g`` (n, 1).
        forward_dynamics: ``(q, qd, tau) -> qdd`` (n, 1) = H^-1 (tau - l - g).
        cartesian_inertia: ``(q) -> Hx`` (d, d), eq. 7.
        cartesian_bias: ``(q, qd) -> Vx`` (d, 1), eq. 8.
        energy: ``(q, qd) -> (kinetic, potential)`` in J; potential is zero at height 0 (y = 0
            planar, z = 0 spatial).
        model: ``(q, qd) -> (P, Je, V, H, bias)``, the above evaluated at once.
        step: ``(x, tau, dt) -> x_next`` (2n, 1): RK4 over ``dt`` (s) of the state
            ``x = [q; qd]`` with ``tau`` held constant, in ``rk4_substeps`` equal substeps.
    """

    joint_positions: ca.Function
    joint_axes: ca.Function
    end_effector: ca.Function
    end_effector_rotation: ca.Function
    jacobian: ca.Function
    angular_jacobian: ca.Function
    jacobian_dot_qd: ca.Function
    angular_jacobian_dot_qd: ca.Function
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


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Per-joint limits, arrays of shape (n,), read-only: position ``lower`` <= q <= ``upper``
    (rad; -inf/inf where the joint has none, e.g. continuous joints), |qd| <= ``velocity``
    (rad/s) and |tau| <= ``effort`` (N m) (inf where none)."""

    lower: FloatArray
    upper: FloatArray
    velocity: FloatArray
    effort: FloatArray

    @staticmethod
    def unlimited(n: int) -> JointLimits:
        inf = _frozen(np.full(n, np.inf))
        return JointLimits(_frozen(-np.full(n, np.inf)), inf, inf, inf)


def point_jacobian(joints, axes, joint: int, x):
    """Jc (d, n) of the world point ``x`` (d, 1) moved by joints 0..``joint``: column ``j`` is
    ``a_j x (x - p_j)`` for ``j <= joint`` and zero for the others (eq. 32-35, any arm).

    ``joints`` is (d, n+1) or (d, n) with p_j as columns (:attr:`ArmFunctions.joint_positions`),
    ``axes`` (a, n) with a_j as columns (:attr:`ArmFunctions.joint_axes`): in the plane
    (d = 2, a = 1) a_j is the e_z component and the cross product is
    ``a_j (-(x_y - p_y), x_x - p_x)``. ``joint = -1`` (a body fixed to the base) gives zeros.
    CasADi or NumPy inputs; a CasADi matrix comes back.
    """
    joints, axes, x = (v if isinstance(v, (ca.SX, ca.MX, ca.DM)) else ca.DM(np.asarray(v, float))
                       for v in (joints, axes, x))
    d = joints.shape[0]
    n = axes.shape[1]
    cols = []
    for j in range(n):
        if j > joint:
            cols.append(ca.DM.zeros(d, 1))
            continue
        r = x - joints[:, j]
        a = axes[:, j]
        if d == 2:
            cols.append(a[0] * ca.vertcat(-r[1], r[0]))
        else:
            cols.append(ca.vertcat(a[1] * r[2] - a[2] * r[1], a[2] * r[0] - a[0] * r[2],
                                   a[0] * r[1] - a[1] * r[0]))
    return ca.horzcat(*cols)


class ArmMethods:
    """The NumPy methods every arm shares, read from its :class:`ArmFunctions` (``_functions``)
    with ``n`` joints (``_n``): the dynamics of eq. 4, the Cartesian quantities of eq. 7-8 and
    the RK4 plant. d below is the workspace's dimension (2 planar, 3 spatial); lengths in m,
    angles in rad, torques in N m. Inputs are checked (shape, finiteness) and a bad one is an
    :class:`~planner.errors.InputError` naming the argument."""

    _functions: ArmFunctions
    _n: int

    def _q(self, q: ArrayLike) -> FloatArray:
        return _vector("q", q, self._n)

    def _qd(self, qd: ArrayLike) -> FloatArray:
        return _vector("qd", qd, self._n)

    def joint_positions(self, q: ArrayLike) -> FloatArray:
        """Base (planar) or joint origins on their axes (spatial), the joints and the end
        effector in the world frame (m), shape (n+1, d); the last row is the end effector."""
        return _matrix(self._functions.joint_positions(self._q(q))).T.copy()

    def joint_axes(self, q: ArrayLike) -> FloatArray:
        """The joints' unit rotation axes, world frame: shape (n, 3) spatial; a planar arm's
        are e_z, given as their e_z components, shape (n, 1) of ones."""
        return _matrix(self._functions.joint_axes(self._q(q))).T.copy()

    def end_effector(self, q: ArrayLike) -> FloatArray:
        """End effector position X (m), world frame, shape (d,) (eq. 31 for the planar arm)."""
        return _column(self._functions.end_effector(self._q(q)))

    def end_effector_rotation(self, q: ArrayLike) -> FloatArray:
        """The end-effector frame's rotation (world from frame), shape (d, d); planar: by the
        last link's absolute angle q_1 + ... + q_n."""
        return _matrix(self._functions.end_effector_rotation(self._q(q)))

    def jacobian(self, q: ArrayLike) -> FloatArray:
        """End effector Jacobian Je = dX/dq (m/rad), world-aligned, shape (d, n), eq. 2."""
        return _matrix(self._functions.jacobian(self._q(q)))

    def angular_jacobian(self, q: ArrayLike) -> FloatArray:
        """The end-effector frame's angular-velocity Jacobian Jw (rad/s per rad/s, world
        frame): shape (3, n) spatial, (1, n) of ones planar."""
        return _matrix(self._functions.angular_jacobian(self._q(q)))

    def jacobian_dot_qd(self, q: ArrayLike, qd: ArrayLike) -> FloatArray:
        """(dJe/dt) qd (m/s^2), shape (d,), the velocity term of eq. 3."""
        return _column(self._functions.jacobian_dot_qd(self._q(q), self._qd(qd)))

    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """Joint-space inertia matrix H(q) (kg m^2), shape (n, n), eq. 4."""
        return _matrix(self._functions.mass_matrix(self._q(q)))

    def least_joint_inertia(self, states: int = LEAST_INERTIA_STATES) -> FloatArray:
        """Per joint j, the least over ``states`` poses of 1 / (H^-1)_jj (kg m^2), shape (n,):
        the inertia that a torque on joint j alone accelerates, the other joints free (what a
        damper on joint j sampled at dt sees: it changes qd_j by dt (H^-1)_jj tau_j). Never
        larger than H_jj (the inertia with the other joints held), and much smaller where a
        joint's motion is coupled to its neighbours' (the Kinova Jaco's wrist: 0.2 x).

        The poses are a fixed pseudo-random sample (seed 0), uniform inside the position
        limits (in [-pi, pi] where a joint has none), so the result is a constant of the arm;
        computed once per arm. Model use at build time, to size gains
        (:meth:`planner.control.Gains.for_arm`): the control law never reads H.
        """
        if (isinstance(states, bool) or not isinstance(states, (int, np.integer))
                or states < 1):
            raise InputError(f"states: must be a positive integer, got {states!r}")
        cached = self.__dict__.get("_least_joint_inertia")
        if cached is not None and cached[0] == states:
            return cached[1]
        k, limits = int(states), self.limits
        lower = np.where(np.isfinite(limits.lower), limits.lower, -np.pi)
        upper = np.where(np.isfinite(limits.upper), limits.upper, np.pi)
        q = np.random.default_rng(0).uniform(lower, upper, (k, self._n))
        mass = np.asarray(self._functions.mass_matrix.map(k)(q.T))  # (n, n k): H side by side
        blocks = mass.reshape(self._n, k, self._n).transpose(1, 0, 2)
        effective = 1.0 / np.diagonal(np.linalg.inv(blocks), axis1=1, axis2=2)
        least = _frozen(np.min(effective, axis=0))
        self.__dict__["_least_joint_inertia"] = (k, least)
        return least

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> FloatArray:
        """Centrifugal and Coriolis torques l(q, qd) (N m), shape (n,), eq. 4."""
        return _column(self._functions.coriolis(self._q(q), self._qd(qd)))

    def gravity_torque(self, q: ArrayLike) -> FloatArray:
        """Gravity torques g(q) (N m), shape (n,), eq. 4."""
        return _column(self._functions.gravity_torque(self._q(q)))

    def bias(self, q: ArrayLike, qd: ArrayLike) -> FloatArray:
        """l(q, qd) + g(q) (N m), shape (n,), eq. 4."""
        return _column(self._functions.bias(self._q(q), self._qd(qd)))

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> FloatArray:
        """Joint accelerations qdd = H^-1 (tau - l - g) (rad/s^2), shape (n,), from eq. 4."""
        tau_ = _vector("tau", tau, self._n)
        return _column(self._functions.forward_dynamics(self._q(q), self._qd(qd), tau_))

    def cartesian_inertia(self, q: ArrayLike) -> FloatArray:
        """Hx = (Je H^-1 Je^T)^-1 (kg), shape (d, d), eq. 7.

        Defined only where Je has full row rank (away from singular configurations).
        """
        return _matrix(self._functions.cartesian_inertia(self._q(q)))

    def cartesian_bias(self, q: ArrayLike, qd: ArrayLike) -> FloatArray:
        """Vx (N), shape (d,), eq. 8; defined where :meth:`cartesian_inertia` is."""
        return _column(self._functions.cartesian_bias(self._q(q), self._qd(qd)))

    def energy(self, q: ArrayLike, qd: ArrayLike) -> tuple[float, float]:
        """(kinetic, potential) energy (J); the potential is m g h summed over the links, h
        the height against gravity (y planar, from the base; z spatial, from z = 0)."""
        kinetic, potential = self._functions.energy(self._q(q), self._qd(qd))
        return float(kinetic), float(potential)

    def step(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike, dt: float
             ) -> tuple[FloatArray, FloatArray]:
        """Integrate eq. 4 over ``dt`` s with RK4 (``rk4_substeps`` substeps), tau held constant.

        Returns (q_next [rad], qd_next [rad/s]), each shape (n,).
        """
        state = np.concatenate([self._q(q), self._qd(qd)])
        tau_ = _vector("tau", tau, self._n)
        dt_ = _scalar("dt", dt)
        if dt_ <= 0:
            raise InputError(f"dt: must be positive, got {dt_}")
        x_next = _column(self._functions.step(state, tau_, dt_))
        return x_next[: self._n].copy(), x_next[self._n :].copy()


class ModelBuffer:
    """Evaluates :attr:`ArmFunctions.model` through :meth:`casadi.Function.buffer`.

    The input and output arrays are allocated once and handed to CasADi as raw memory, so a call
    costs a few microseconds instead of tens. Results are views into those arrays: the next call
    overwrites them; copy what must be kept.

    Two ways to call: ``buf(q, qd)`` checks and copies the state in; for the fastest path write
    into :attr:`q` and :attr:`qd` in place and call :meth:`evaluate` (no checks).

    Inputs :attr:`q`, :attr:`qd`; outputs :attr:`joint_positions`, :attr:`jacobian`,
    :attr:`link_vertices`, :attr:`mass_matrix`, :attr:`bias` (world frame, SI units, 0-based
    joints and bodies; the world's dimension d, 2 or 3, and the number of bodies are read from
    ``model``'s output shapes).
    """

    __slots__ = ("_bias", "_f", "_jacobian", "_mass", "_n", "_points", "_q", "_qd", "_vertices")

    def __init__(self, model: ca.Function, n: int, vertices_per_link: int) -> None:
        from planner._casadi import Buffered  # CasADi's column-major outputs, as transposes

        self._n = n
        self._f = Buffered(model)
        self._q, self._qd = self._f.args
        self._points, self._jacobian, vertices, self._mass, self._bias = self._f.results
        dim, columns = model.size_out(2)
        self._vertices = vertices.reshape(columns // vertices_per_link, vertices_per_link, dim)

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
        """Joints and end effector (m) as rows, shape (n+1, d)."""
        return self._points

    @property
    def jacobian(self) -> FloatArray:
        """End effector Jacobian Je (m/rad), shape (d, n), eq. 2."""
        return self._jacobian.T

    @property
    def link_vertices(self) -> FloatArray:
        """Vertex sets (m), shape (bodies, v, d): ``link_vertices[i]`` is body ``i``'s h_i(q)."""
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



def orientation_error(rotation, desired):
    """The orientation error of a frame and its rate matrix: ``(e, L)``.

    ``rotation`` and ``desired`` are world-from-frame rotations (d, d), d = 2 or 3 (as
    :attr:`ArmFunctions.end_effector_rotation` gives). ``e = 1/2 sum_k r_k x d_k`` over their
    columns (a, 1) (Siciliano et al., *Robotics*, 2009, eq. 3.85): ``sin(phi) u`` when
    ``desired`` is ``rotation`` turned by ``phi`` about the world axis ``u`` (in the plane:
    ``sin(theta_d - theta)``), zero when they agree. Its rate is
    ``de/dt = L^T w_d - L w`` for the frames' angular velocities w (= Jw qd) and w_d, with
    ``L = -1/2 sum_k [d_k]x [r_k]x`` (a, a), the identity where the error is zero; so holding
    an orientation (w_d = 0) is the task e -> 0 with de/dt = -L Jw qd. CasADi or NumPy inputs;
    CasADi matrices come back.
    """
    r, d = (v if isinstance(v, (ca.SX, ca.MX, ca.DM)) else ca.DM(np.asarray(v, float))
            for v in (rotation, desired))
    if r.shape[0] == 2:
        c = ca.dot(r[:, 0], d[:, 0]) / 2 + ca.dot(r[:, 1], d[:, 1]) / 2  # cos(theta_d - theta)
        e = (r[0, 0] * d[1, 0] - r[1, 0] * d[0, 0] + r[0, 1] * d[1, 1] - r[1, 1] * d[0, 1]) / 2
        return e, c
    e = sum((ca.cross(r[:, k], d[:, k]) for k in range(3)), ca.DM.zeros(3, 1)) / 2
    lmat = sum((_skew(d[:, k]) @ _skew(r[:, k]) for k in range(3)), ca.DM.zeros(3, 3)) / -2
    return e, lmat


def _skew(v):
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]),
                      ca.horzcat(-v[1], v[0], 0))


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
