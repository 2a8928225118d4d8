"""Kinematics and Lagrangian dynamics of an n-link planar arm with revolute joints.

Every quantity is derived from CasADi SX symbols (nothing is typed per n) and exposed twice:
as :class:`casadi.Function` objects in :attr:`PlanarArm.functions`, for composing into larger
Functions, and as NumPy convenience methods on :class:`PlanarArm`.

Conventions (the paper's section 4, eq. 31):

* SI units throughout: m, kg, s, rad, N m; kg m^2 for inertias.
* The base joint is at the world origin; the world y axis points up, gravity acts along -y.
* Joint angles are relative: ``q[i]`` is link ``i``'s angle to link ``i - 1``, ``q[0]`` is link
  0's angle to the world x axis, so link ``i``'s absolute angle is ``q[0] + ... + q[i]``.
* Links are numbered from 0 in this API: link ``i`` is the paper's link ``i + 1``, joint ``i``
  (at the link's proximal end) is the paper's joint ``i + 1``.

The joint-space model is eq. 4, ``H(q) qdd + l(q, qd) + g(q) = tau``; the Cartesian model is
eq. 5-8 for the end effector position ``X`` (eq. 31).
"""

from __future__ import annotations

import functools
import operator

import casadi as ca
import numpy as np

from planner.errors import InputError
from planner.robots.base import (
    ArmFunctions,
    ArmMethods,
    ArrayLike,
    FloatArray,
    JointLimits,
    ModelBuffer,
    _frozen,
    _function,
    _matrix,
    _non_negative_scalar,
    _parameter_vector,
    _require,
    _scalar,
    _vector,
    rk4_step,
    spd_solve,
)

__all__ = ["PlanarArm", "cached_arm"]


class PlanarArm(ArmMethods):
    """An n-link planar arm with revolute joints, its base at the world origin.

    Links are numbered from 0 (link ``i`` is the paper's link ``i + 1``). Joint angles are
    relative (see the module docstring); the end effector is the tip of link n-1 (eq. 31).

    Args:
        lengths: link lengths l_i (m), n >= 1 values, each > 0.
        masses: link masses m_i (kg), n values, each > 0.
        inertias: each link's moment of inertia about its centre of mass (kg m^2), >= 0;
            default m_i l_i^2 / 12, a uniform slender rod.
        com: each link's centre of mass as the distance (m) from its proximal joint along the
            link axis, in [0, l_i]; default l_i / 2.
        gravity: gravitational acceleration (m/s^2) along world -y, >= 0; 0 is a horizontal arm.
        link_width: 0 models each link as a segment (2 vertices: proximal, distal joint); > 0 as
            a rectangle of that width (m) centred on the link axis (4 vertices, counter-clockwise:
            proximal right, distal right, distal left, proximal left, "right" seen looking along
            the link from its proximal joint).
        rk4_substeps: number of RK4 substeps of ``dt / rk4_substeps`` that :meth:`step` takes.

    Raises:
        InputError: for any bad argument; the message starts with the argument's name.
    """

    def __init__(
        self,
        lengths: ArrayLike,
        masses: ArrayLike,
        *,
        inertias: ArrayLike | None = None,
        com: ArrayLike | None = None,
        gravity: float = 0.0,
        link_width: float = 0.0,
        rk4_substeps: int = 1,
    ) -> None:
        lengths_ = _parameter_vector("lengths", lengths, None)
        n = lengths_.size
        if n == 0:
            raise InputError("lengths: need at least one link, got none")
        _require("lengths", lengths_, lengths_ > 0, "must be positive")
        masses_ = _parameter_vector("masses", masses, n)
        _require("masses", masses_, masses_ > 0, "must be positive")
        if inertias is None:
            inertias_ = masses_ * lengths_**2 / 12.0
        else:
            inertias_ = _parameter_vector("inertias", inertias, n)
            _require("inertias", inertias_, inertias_ >= 0, "must be non-negative")
        if com is None:
            com_ = lengths_ / 2.0
        else:
            com_ = _parameter_vector("com", com, n)
            _require("com", com_, (com_ >= 0) & (com_ <= lengths_), "must lie in [0, length]")
        # Only the last link can leave a joint without inertia (nothing lies beyond it), which
        # would make H singular for every q.
        if inertias_[-1] + masses_[-1] * com_[-1] ** 2 <= 0:
            raise InputError(
                f"inertias: link {n} (the last) has no inertia about its joint (inertia 0 and "
                "com 0), so the mass matrix is singular"
            )
        self._n = n
        self._lengths = _frozen(lengths_)
        self._masses = _frozen(masses_)
        self._inertias = _frozen(inertias_)
        self._com = _frozen(com_)
        self._gravity = _non_negative_scalar("gravity", gravity)
        self._link_width = _non_negative_scalar("link_width", link_width)
        if isinstance(rk4_substeps, bool) or not isinstance(rk4_substeps, (int, np.integer)):
            raise InputError(f"rk4_substeps: must be an integer, got {rk4_substeps!r}")
        if rk4_substeps < 1:
            raise InputError(f"rk4_substeps: must be at least 1, got {rk4_substeps}")
        self._rk4_substeps = int(rk4_substeps)
        self._functions = self._build()

    # ----------------------------------------------------------------- properties
    @property
    def n(self) -> int:
        """Number of links (and joints)."""
        return self._n

    @property
    def lengths(self) -> FloatArray:
        """Link lengths l_i (m), read-only, shape (n,)."""
        return self._lengths

    @property
    def masses(self) -> FloatArray:
        """Link masses m_i (kg), read-only, shape (n,)."""
        return self._masses

    @property
    def inertias(self) -> FloatArray:
        """Moments of inertia about each link's centre of mass (kg m^2), read-only, shape (n,)."""
        return self._inertias

    @property
    def com(self) -> FloatArray:
        """Centre of mass distance from each link's proximal joint (m), read-only, shape (n,)."""
        return self._com

    @property
    def gravity(self) -> float:
        """Gravitational acceleration (m/s^2) along world -y."""
        return self._gravity

    @property
    def link_width(self) -> float:
        """Link width (m); 0 means segment links."""
        return self._link_width

    @property
    def vertices_per_link(self) -> int:
        """Vertices in each link's set h_i: 2 (segment) or 4 (rectangle)."""
        return 2 if self._link_width == 0 else 4

    @property
    def reach(self) -> float:
        """Sum of the link lengths (m): the radius of the workspace."""
        return float(self._lengths.sum())

    @property
    def rk4_substeps(self) -> int:
        """RK4 substeps per :meth:`step`."""
        return self._rk4_substeps

    @property
    def dim(self) -> int:
        """The world's dimension: 2."""
        return 2

    @property
    def bodies(self) -> tuple[str, ...]:
        """The collision bodies' names, in the order of :meth:`link_vertices`: link i is
        ``"link{i}"`` (0-based)."""
        return tuple(f"link{i}" for i in range(self._n))

    @property
    def body_joints(self) -> tuple[int, ...]:
        """For each body, the last joint that moves it: link i is moved by joints 0..i."""
        return tuple(range(self._n))

    @property
    def self_collision_pairs(self) -> tuple[tuple[int, int], ...]:
        """Body pairs (i, j), i < j, that can meet: the links that share no joint (j >= i + 2);
        neighbours always touch at their common joint."""
        return tuple((i, j) for i in range(self._n) for j in range(i + 2, self._n))

    @property
    def limits(self) -> JointLimits:
        """The joint limits: none (the paper's arm turns freely, with unbounded torque)."""
        return JointLimits.unlimited(self._n)

    @property
    def functions(self) -> ArmFunctions:
        """The CasADi Functions of this arm (see :class:`ArmFunctions`)."""
        return self._functions

    def __repr__(self) -> str:
        return (
            f"PlanarArm(lengths={self._lengths.tolist()}, masses={self._masses.tolist()}, "
            f"inertias={self._inertias.tolist()}, com={self._com.tolist()}, "
            f"gravity={self._gravity}, link_width={self._link_width}, "
            f"rk4_substeps={self._rk4_substeps})"
        )

    def model_buffer(self) -> ModelBuffer:
        """A new low-overhead evaluator of :attr:`ArmFunctions.model` (see :class:`ModelBuffer`)."""
        return ModelBuffer(self._functions.model, self._n, self.vertices_per_link)

    # ----------------------------------------------------------------- construction
    def _build(self) -> ArmFunctions:
        n = self._n
        q = ca.SX.sym("q", n)
        qd = ca.SX.sym("qd", n)
        tau = ca.SX.sym("tau", n)

        theta = ca.cumsum(q)  # absolute link angles q_1 + ... + q_i (eq. 31)
        axes = [ca.vertcat(ca.cos(theta[i]), ca.sin(theta[i])) for i in range(n)]
        joints = [ca.SX.zeros(2, 1)]
        for i in range(n):
            joints.append(joints[i] + self._lengths[i] * axes[i])
        points = ca.horzcat(*joints)
        tip = joints[n]
        je = ca.jacobian(tip, q)
        je_dot_qd = ca.jtimes(je @ qd, q, qd)  # (dJe/dt) qd = d(Je qd)/dq qd, qd held fixed

        # Eq. 32-35: the point alpha along link i's axis, differentiated.
        alpha = ca.SX.sym("alpha")
        point_jacobians = tuple(
            _function(
                f"point_jacobian_{i}",
                [q, alpha],
                [ca.jacobian(joints[i] + alpha * axes[i], q)],
                ["q", "alpha"],
                ["Jc"],
            )
            for i in range(n)
        )
        # Any point rigidly attached to link i: differentiate its world position with its
        # link-local coordinates r held fixed, then express r through the world point x.
        x = ca.SX.sym("x", 2)
        local = ca.SX.sym("r", 2)
        link_point_jacobians = []
        for i in range(n):
            c, s = axes[i][0], axes[i][1]
            rotation = ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))
            jc = ca.jacobian(joints[i] + rotation @ local, q)
            jc = ca.substitute(jc, local, rotation.T @ (x - joints[i]))
            link_point_jacobians.append(
                _function(f"link_point_jacobian_{i}", [q, x], [jc], ["q", "x"], ["Jc"])
            )

        vertices = []
        half = self._link_width / 2.0
        for i in range(n):
            if self.vertices_per_link == 2:
                vertices += [joints[i], joints[i + 1]]
            else:
                normal = ca.vertcat(-axes[i][1], axes[i][0])  # axis turned +90 deg: the left
                vertices += [
                    joints[i] - half * normal,
                    joints[i + 1] - half * normal,
                    joints[i + 1] + half * normal,
                    joints[i] + half * normal,
                ]
        link_vertices = ca.horzcat(*vertices)

        # Lagrangian: T = sum 1/2 m |v_com|^2 + 1/2 I w^2, V = sum m g y_com.
        omega = ca.jtimes(theta, q, qd)  # absolute angular velocities
        kinetic = ca.SX(0)
        potential = ca.SX(0)
        for i in range(n):
            centre = joints[i] + self._com[i] * axes[i]
            velocity = ca.jtimes(centre, q, qd)
            kinetic += 0.5 * self._masses[i] * ca.dot(velocity, velocity)
            kinetic += 0.5 * self._inertias[i] * omega[i] ** 2
            potential += self._masses[i] * self._gravity * centre[1]
        # T is quadratic in qd, so its Hessian in qd depends on q only.
        mass = ca.hessian(kinetic, qd)[0]
        # d/dt dT/dqd - dT/dq = H qdd + [d(H qd)/dq] qd - dT/dq; the last two terms are l.
        coriolis = ca.jtimes(mass @ qd, q, qd) - ca.gradient(kinetic, q)
        gravity = ca.gradient(potential, q)
        bias = coriolis + gravity
        qdd = spd_solve(mass, tau - bias)

        # Eq. 7-8 with solves instead of H^-1: Hx = (Je H^-1 Je^T)^-1.
        lam_inv = je @ ca.solve(mass, je.T)
        hx = ca.solve(lam_inv, ca.SX.eye(2))
        vx = hx @ (je @ ca.solve(mass, bias) - je_dot_qd)

        # The frame at the tip turns with the last link: rotation and angular rate in the plane.
        c_tip, s_tip = axes[n - 1][0], axes[n - 1][1]
        tip_rotation = ca.vertcat(ca.horzcat(c_tip, -s_tip), ca.horzcat(s_tip, c_tip))
        ones = ca.DM.ones(1, n)

        forward = _function("forward_dynamics", [q, qd, tau], [qdd], ["q", "qd", "tau"], ["qdd"])
        step = rk4_step(forward, n, self._rk4_substeps)

        return ArmFunctions(
            joint_positions=_function("joint_positions", [q], [points], ["q"], ["P"]),
            joint_axes=_function("joint_axes", [q], [ones], ["q"], ["A"]),
            end_effector=_function("end_effector", [q], [tip], ["q"], ["X"]),
            end_effector_rotation=_function("end_effector_rotation", [q], [tip_rotation],
                                            ["q"], ["R"]),
            jacobian=_function("jacobian", [q], [je], ["q"], ["Je"]),
            angular_jacobian=_function("angular_jacobian", [q], [ones], ["q"], ["Jw"]),
            jacobian_dot_qd=_function(
                "jacobian_dot_qd", [q, qd], [je_dot_qd], ["q", "qd"], ["Je_dot_qd"]
            ),
            angular_jacobian_dot_qd=_function(
                "angular_jacobian_dot_qd", [q, qd], [ca.DM.zeros(1, 1)], ["q", "qd"],
                ["Jw_dot_qd"]
            ),
            link_point_jacobians=tuple(link_point_jacobians),
            point_jacobians=point_jacobians,
            link_vertices=_function("link_vertices", [q], [link_vertices], ["q"], ["V"]),
            mass_matrix=_function("mass_matrix", [q], [mass], ["q"], ["H"]),
            coriolis=_function("coriolis", [q, qd], [coriolis], ["q", "qd"], ["l"]),
            gravity_torque=_function("gravity_torque", [q], [gravity], ["q"], ["g"]),
            bias=_function("bias", [q, qd], [bias], ["q", "qd"], ["bias"]),
            forward_dynamics=forward,
            cartesian_inertia=_function("cartesian_inertia", [q], [hx], ["q"], ["Hx"]),
            cartesian_bias=_function("cartesian_bias", [q, qd], [vx], ["q", "qd"], ["Vx"]),
            energy=_function(
                "energy", [q, qd], [kinetic, potential], ["q", "qd"], ["kinetic", "potential"]
            ),
            model=_function(
                "model",
                [q, qd],
                [points, je, link_vertices, mass, bias],
                ["q", "qd"],
                ["P", "Je", "V", "H", "bias"],
            ),
            step=step,
        )

    # ----------------------------------------------------------------- NumPy methods
    def _link(self, link: int) -> int:
        if isinstance(link, bool):
            raise InputError(f"link: must be an integer, got {link!r}")
        try:
            index = operator.index(link)
        except TypeError:
            raise InputError(f"link: must be an integer, got {link!r}") from None
        if not 0 <= index < self._n:
            raise InputError(f"link: must be in 0..{self._n - 1} (0-based), got {index}")
        return index

    def point_jacobian(self, q: ArrayLike, link: int, alpha: float) -> FloatArray:
        """Jacobian (2, n) of the point ``alpha`` m along 0-based ``link`` from its proximal joint.

        Eq. 32-35 (the paper's link ``link + 1``); columns beyond ``link`` are zero.
        """
        q_ = self._q(q)
        index = self._link(link)
        return _matrix(self._functions.point_jacobians[index](q_, _scalar("alpha", alpha)))

    def link_point_jacobian(self, q: ArrayLike, link: int, x: ArrayLike) -> FloatArray:
        """Jacobian (2, n) of the world point ``x`` (m, shape (2,)) rigidly attached to ``link``.

        Column j <= link is ez x (x - p_j) with p_j joint j's position; the rest are zero
        (eq. 32-35 for any point, 0-based ``link``).
        """
        q_ = self._q(q)
        index = self._link(link)
        x_ = _vector("x", x, 2)
        return _matrix(self._functions.link_point_jacobians[index](q_, x_))

    def link_vertices(self, q: ArrayLike) -> list[FloatArray]:
        """The vertex sets h_i(q) (m): a list of n arrays of shape (v, 2), link 0 first."""
        flat = _matrix(self._functions.link_vertices(self._q(q))).T
        return [block.copy() for block in flat.reshape(self._n, self.vertices_per_link, 2)]


@functools.lru_cache(maxsize=32)
def cached_arm(lengths: tuple[float, ...], masses: tuple[float, ...], *,
               inertias: tuple[float, ...] | None = None, com: tuple[float, ...] | None = None,
               gravity: float = 0.0, link_width: float = 0.0, rk4_substeps: int = 1
               ) -> PlanarArm:
    """A :class:`PlanarArm` built once per distinct set of arguments (arms are immutable;
    building the CasADi model takes tens of milliseconds). Arguments as for PlanarArm, as
    tuples."""
    return PlanarArm(lengths, masses, inertias=inertias, com=com, gravity=gravity,
                     link_width=link_width, rk4_substeps=rk4_substeps)
