"""A spatial arm loaded from a URDF: the same quantities as :class:`~planner.robots.PlanarArm`,
in 3D, from the URDF's joints, inertias and collision geometry.

How the CasADi model is made: the URDF is read by :mod:`planner.robots.description` (the
standard library's XML parser), reduced to a serial chain by :mod:`planner.robots.chain`, and
its kinematics and dynamics are written as SX expressions by :mod:`planner.robots.rigid_body`
(forward kinematics, RNEA for l + g and g, CRBA for H, a Cholesky solve for the forward
dynamics). Reasons, against building the expressions with adam-robotics[casadi]:

* size: on the Panda (fingers fixed), H takes 680 SX instructions here against adam 0.5's
  2649 (its floating-base CRBA, the fixed-base block cut out), l + g 944 against 1692, g 259
  against 573, Je and Jw 220 + 112 against 798: the kinematics the controller reads are
  written directly (Je's columns as ``a_j x (x - p_j)``), and the local rotations of
  URDF arms are mostly signed permutations whose products by 0 and 1 CasADi drops;
* independence: the model shares no code with Pinocchio, so numeric Pinocchio loaded from the
  same URDF checks it (tests/test_robots_urdf.py, to 1e-8);
* adam's prismatic joints come out wrong (a 12 x 1 motion subspace: the Panda's fingers crash
  its CRBA), and it reads the URDF through urdf_parser_py, which prints a warning per unknown
  attribute.

Conventions (SI units): the world frame is the URDF root link's frame, gravity acts along world
-z; joint ``i``'s frame is its child link's frame (its origin on the joint's axis); the
collision **bodies** are the URDF links with ``<collision>`` elements, in the URDF tree's
depth-first order, each moved by the last moving joint on its path to the root
(:attr:`SpatialArm.body_joints`, -1 for the base).
"""

from __future__ import annotations

import operator
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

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
    _column,
    _frozen,
    _function,
    _matrix,
    _non_negative_scalar,
    _vector,
    point_jacobian,
    rk4_step,
    spd_solve,
)
from planner.robots.chain import SerialChain, serial_chain
from planner.robots.description import Transform, read_srdf, read_urdf
from planner.robots.hulls import ContainingHull, containing_hull, geometry_points
from planner.robots.rigid_body import bias_torques, forward_kinematics, mass_matrix

__all__ = ["Body", "SpatialArm"]

DEFAULT_HULL_VERTICES = 24


@dataclass(frozen=True, eq=False)
class Body:
    """A collision body: a URDF link with collision geometry, and its convex vertex set.

    Attributes:
        name: the URDF link's name.
        joint: the last moving joint that moves it (0-based; -1: fixed to the base).
        placement: the link frame in joint ``joint``'s frame (in the world for -1).
        hull: the :class:`~planner.robots.hulls.ContainingHull` of its collision geometry, in
            the link frame (m).
    """

    name: str
    joint: int
    placement: Transform
    hull: ContainingHull

    def __repr__(self) -> str:
        return (f"Body({self.name!r}, joint={self.joint}, vertices={len(self.hull.vertices)}, "
                f"volume_excess={self.hull.volume_excess:.3f})")


class SpatialArm(ArmMethods):
    """A fixed-base serial arm with revolute joints, from a URDF.

    Args:
        urdf: the URDF file.
        tip: the end-effector frame: a URDF link's name (any link, fixed frames such as
            ``panda_hand`` included). Default: the child link of the last moving joint.
        srdf: an SRDF file whose ``<disable_collisions>`` pairs are left out of
            :attr:`self_collision_pairs`; default none.
        fixed_joints: joints to fix, name -> value (rad or m): their transforms become
            constants (the Panda's fingers). Joints that mimic a fixed joint are fixed too.
        gravity: gravitational acceleration (m/s^2) along world -z, >= 0; 0 switches it off.
        hull_vertices: the most vertices a body's convex set may have (>= 8): each set contains
            its link's collision geometry (see :mod:`planner.robots.hulls`); more vertices fit
            tighter and make J's LP larger.
        rk4_substeps: number of RK4 substeps of ``dt / rk4_substeps`` that :meth:`step` takes.
        package_dirs: folders where ``package://name/...`` mesh paths are looked up as
            ``<dir>/name/...`` (also ``ROS_PACKAGE_PATH`` and the URDF's ancestor folders).

    Raises:
        InputError: a bad argument or file (the message names it); a joint that is not fixed
            is prismatic or the chain branches (the message names the joint); the mass matrix
            is singular (a joint moves no inertia).
    """

    def __init__(
        self,
        urdf: str | os.PathLike[str],
        *,
        tip: str | None = None,
        srdf: str | os.PathLike[str] | None = None,
        fixed_joints: Mapping[str, float] | None = None,
        gravity: float = 9.81,
        hull_vertices: int = DEFAULT_HULL_VERTICES,
        rk4_substeps: int = 1,
        package_dirs: Sequence[str | os.PathLike[str]] = (),
    ) -> None:
        self._gravity = _non_negative_scalar("gravity", gravity)
        if isinstance(hull_vertices, bool) or not isinstance(hull_vertices, (int, np.integer)):
            raise InputError(f"hull_vertices: must be an integer, got {hull_vertices!r}")
        if hull_vertices < 8:
            raise InputError(f"hull_vertices: must be at least 8 (a box), got {hull_vertices}")
        if isinstance(rk4_substeps, bool) or not isinstance(rk4_substeps, (int, np.integer)):
            raise InputError(f"rk4_substeps: must be an integer, got {rk4_substeps!r}")
        if rk4_substeps < 1:
            raise InputError(f"rk4_substeps: must be at least 1, got {rk4_substeps}")
        self._rk4_substeps = int(rk4_substeps)
        self._urdf = str(urdf)
        description = read_urdf(urdf, package_dirs)
        disabled = read_srdf(srdf) if srdf is not None else frozenset()
        chain = serial_chain(description, fixed_joints)
        if tip is None:
            tip = description.joints[chain.joints[-1]].child
        if not isinstance(tip, str) or tip not in chain.links:
            raise InputError(f"tip: {self._urdf} has no link {tip!r} (links: "
                             f"{sorted(chain.links)})")
        self._tip = tip
        self._chain = chain
        self._n = chain.n
        self._limits = JointLimits(*(_frozen(a) for a in (chain.lower, chain.upper,
                                                          chain.velocity, chain.effort)))

        bodies = []
        for name, (joint, placement) in chain.links.items():
            collisions = description.links[name].collisions
            if not collisions:
                continue
            points = np.vstack([geometry_points(c) for c in collisions])
            try:
                hull = containing_hull(points, int(hull_vertices))
            except InputError as exc:
                raise InputError(f"{self._urdf}: link {name!r}: collision geometry {exc}"
                                 ) from None
            bodies.append(Body(name, joint, placement, hull))
        if not bodies:
            raise InputError(f"{self._urdf}: no link has collision geometry")
        self._bodies = tuple(bodies)
        self._v = max(len(b.hull.vertices) for b in bodies)
        names = [b.name for b in bodies]
        self._pairs = tuple(
            (i, j) for i in range(len(bodies)) for j in range(i + 1, len(bodies))
            if abs(bodies[i].joint - bodies[j].joint) > 1
            and frozenset((names[i], names[j])) not in disabled
        )
        self._functions = self._build()
        self._frames: ca.Function | None = None
        self._check_mass_matrix()

    # ----------------------------------------------------------------- properties
    @property
    def n(self) -> int:
        """Number of moving joints."""
        return self._n

    @property
    def dim(self) -> int:
        """The world's dimension: 3."""
        return 3

    @property
    def urdf(self) -> str:
        """The URDF file the arm was loaded from."""
        return self._urdf

    @property
    def name(self) -> str:
        """The robot's name in its URDF."""
        return self._chain.name

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The moving joints' URDF names, base to tip (q's order)."""
        return self._chain.joints

    @property
    def tip(self) -> str:
        """The end-effector frame (a URDF link's name)."""
        return self._tip

    @property
    def chain(self) -> SerialChain:
        """The serial chain the model is built from (placements, axes, merged inertias)."""
        return self._chain

    @property
    def masses(self) -> FloatArray:
        """The mass (kg) each joint moves rigidly (its URDF links merged), shape (n,)."""
        return self._chain.masses

    @property
    def gravity(self) -> float:
        """Gravitational acceleration (m/s^2) along world -z."""
        return self._gravity

    @property
    def limits(self) -> JointLimits:
        """The URDF's joint limits (position, velocity, effort), arrays of shape (n,)."""
        return self._limits

    @property
    def bodies(self) -> tuple[str, ...]:
        """The collision bodies' URDF link names, in the order of :meth:`link_vertices`."""
        return tuple(b.name for b in self._bodies)

    @property
    def body_joints(self) -> tuple[int, ...]:
        """For each body, the last joint that moves it (-1: fixed to the base); the body moves
        with joints 0..that one."""
        return tuple(b.joint for b in self._bodies)

    @property
    def collision_bodies(self) -> tuple[Body, ...]:
        """The bodies with their hulls and placements (see :class:`Body`)."""
        return self._bodies

    @property
    def self_collision_pairs(self) -> tuple[tuple[int, int], ...]:
        """Body index pairs (i, j), i < j, that can meet: all pairs but those moved rigidly
        together or by consecutive joints (neighbours touch at their joint: |joint_i -
        joint_j| <= 1) and those the SRDF disables."""
        return self._pairs

    @property
    def vertices_per_link(self) -> int:
        """Vertices in each body's set (the most any body has; the others repeat one)."""
        return self._v

    @property
    def reach(self) -> float:
        """An upper bound (m) of the distance from joint 0 to the end effector: the sum of the
        distances between consecutive joint origins and from the last to the tip."""
        joint, placement = self._chain.links[self._tip]
        links = [np.linalg.norm(p.translation) for p in self._chain.placements[1:joint + 1]]
        return float(sum(links) + np.linalg.norm(placement.translation))

    @property
    def rk4_substeps(self) -> int:
        """RK4 substeps per :meth:`step`."""
        return self._rk4_substeps

    @property
    def functions(self) -> ArmFunctions:
        """The CasADi Functions of this arm (see :class:`~planner.robots.ArmFunctions`)."""
        return self._functions

    def __repr__(self) -> str:
        return (f"SpatialArm({self._urdf!r}, tip={self._tip!r}, n={self._n}, "
                f"bodies={len(self._bodies)}, gravity={self._gravity}, "
                f"vertices_per_link={self._v})")

    @property
    def body_local_vertices(self) -> FloatArray:
        """(B, v, 3): each body's vertex set (m) in the frame of its moving joint
        (:attr:`body_joints`; the world for -1), padded as :meth:`link_vertices` pads it:
        ``link_vertices(q)[b] = R_j(q) body_local_vertices[b] + o_j(q)`` with (R_j, o_j) the
        joint frame of :meth:`joint_frames`."""
        out = []
        for body in self._bodies:
            local = body.placement.apply(body.hull.vertices)
            out.append(np.vstack([local, np.repeat(local[-1:], self._v - len(local), axis=0)]))
        return np.stack(out)

    def joint_frames(self) -> ca.Function:
        """``(q) -> F`` (3, 4n): joint j's frame (its child link's) as the block
        [R_j | o_j] in columns 4j .. 4j + 3 (world from joint frame, m). Built on first use."""
        if self._frames is None:
            q = ca.SX.sym("q", self._n)
            kin = forward_kinematics(self._chain, q)
            blocks = [ca.horzcat(kin.rotations[j], kin.origins[j]) for j in range(self._n)]
            self._frames = _function("joint_frames", [q], [ca.horzcat(*blocks)], ["q"], ["F"])
        return self._frames

    def model_buffer(self) -> ModelBuffer:
        """A new low-overhead evaluator of :attr:`ArmFunctions.model` (see :class:`ModelBuffer`)."""
        return ModelBuffer(self._functions.model, self._n, self._v)

    # ----------------------------------------------------------------- construction
    def _build(self) -> ArmFunctions:
        chain, n = self._chain, self._n
        q, qd, tau = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("tau", n)
        kin = forward_kinematics(chain, q)

        def pose(joint: int, placement: Transform) -> tuple[ca.SX, ca.SX]:
            """World rotation and origin of a frame at ``placement`` in joint ``joint``'s."""
            r_const = ca.SX(ca.sparsify(ca.DM(placement.rotation)))
            t_const = ca.SX(ca.sparsify(ca.DM(placement.translation.reshape(3, 1))))
            if joint < 0:
                return r_const, t_const
            rotation = kin.rotations[joint]
            return rotation @ r_const, kin.origins[joint] + rotation @ t_const

        origins = ca.horzcat(*kin.origins)
        axes = ca.horzcat(*kin.axes)
        tip_joint, tip_placement = chain.links[self._tip]
        tip_rotation, tip = pose(tip_joint, tip_placement)
        points = ca.horzcat(origins, tip)
        je = point_jacobian(origins, axes, tip_joint, tip)
        jw = ca.horzcat(*[kin.axes[j] if j <= tip_joint else ca.DM.zeros(3, 1)
                          for j in range(n)])
        je_dot_qd = ca.jtimes(je @ qd, q, qd)  # (dJe/dt) qd = d(Je qd)/dq qd
        jw_dot_qd = ca.jtimes(jw @ qd, q, qd)

        x = ca.SX.sym("x", 3)
        r = ca.SX.sym("r", 3)
        link_point_jacobians, point_jacobians, vertices = [], [], []
        for i, body in enumerate(self._bodies):
            rotation, origin = pose(body.joint, body.placement)
            link_point_jacobians.append(_function(
                f"link_point_jacobian_{i}", [q, x],
                [point_jacobian(origins, axes, body.joint, x)], ["q", "x"], ["Jc"]))
            point_jacobians.append(_function(
                f"point_jacobian_{i}", [q, r],
                [point_jacobian(origins, axes, body.joint, origin + rotation @ r)],
                ["q", "r"], ["Jc"]))
            # The hull in the moving joint's frame (constants), then to the world.
            local = body.placement.apply(body.hull.vertices)
            local = np.vstack([local, np.repeat(local[-1:], self._v - len(local), axis=0)])
            const = ca.DM(local.T)
            if body.joint < 0:
                vertices.append(ca.SX(const))
            else:
                vertices.append(kin.rotations[body.joint] @ const
                                + ca.repmat(kin.origins[body.joint], 1, self._v))
        link_vertices = ca.horzcat(*vertices)

        mass = mass_matrix(chain, kin)
        bias = bias_torques(chain, kin, qd, None, self._gravity)
        gravity = bias_torques(chain, kin, ca.SX.zeros(n, 1), None, self._gravity)
        coriolis = bias_torques(chain, kin, qd, None, 0.0)
        qdd = spd_solve(mass, tau - bias)

        kinetic = 0.5 * ca.dot(qd, mass @ qd)
        potential = ca.SX(0)
        for i in range(n):
            com = kin.origins[i] + kin.rotations[i] @ ca.DM(chain.coms[i].reshape(3, 1))
            potential += chain.masses[i] * self._gravity * com[2]

        # Eq. 7-8 with Cholesky solves instead of H^-1: Hx = (Je H^-1 Je^T)^-1.
        h_inv_jt = ca.horzcat(*[spd_solve(mass, je[k, :].T) for k in range(3)])
        hx = ca.solve(je @ h_inv_jt, ca.SX.eye(3))
        vx = hx @ (je @ spd_solve(mass, bias) - je_dot_qd)

        forward = _function("forward_dynamics", [q, qd, tau], [qdd], ["q", "qd", "tau"], ["qdd"])
        return ArmFunctions(
            joint_positions=_function("joint_positions", [q], [points], ["q"], ["P"]),
            joint_axes=_function("joint_axes", [q], [axes], ["q"], ["A"]),
            end_effector=_function("end_effector", [q], [tip], ["q"], ["X"]),
            end_effector_rotation=_function("end_effector_rotation", [q], [tip_rotation],
                                            ["q"], ["R"]),
            jacobian=_function("jacobian", [q], [je], ["q"], ["Je"]),
            angular_jacobian=_function("angular_jacobian", [q], [jw], ["q"], ["Jw"]),
            jacobian_dot_qd=_function("jacobian_dot_qd", [q, qd], [je_dot_qd], ["q", "qd"],
                                      ["Je_dot_qd"]),
            angular_jacobian_dot_qd=_function("angular_jacobian_dot_qd", [q, qd], [jw_dot_qd],
                                              ["q", "qd"], ["Jw_dot_qd"]),
            link_point_jacobians=tuple(link_point_jacobians),
            point_jacobians=tuple(point_jacobians),
            link_vertices=_function("link_vertices", [q], [link_vertices], ["q"], ["V"]),
            mass_matrix=_function("mass_matrix", [q], [mass], ["q"], ["H"]),
            coriolis=_function("coriolis", [q, qd], [coriolis], ["q", "qd"], ["l"]),
            gravity_torque=_function("gravity_torque", [q], [gravity], ["q"], ["g"]),
            bias=_function("bias", [q, qd], [bias], ["q", "qd"], ["bias"]),
            forward_dynamics=forward,
            cartesian_inertia=_function("cartesian_inertia", [q], [hx], ["q"], ["Hx"]),
            cartesian_bias=_function("cartesian_bias", [q, qd], [vx], ["q", "qd"], ["Vx"]),
            energy=_function("energy", [q, qd], [kinetic, potential], ["q", "qd"],
                             ["kinetic", "potential"]),
            model=_function("model", [q, qd], [points, je, link_vertices, mass, bias],
                            ["q", "qd"], ["P", "Je", "V", "H", "bias"]),
            step=rk4_step(forward, n, self._rk4_substeps),
        )

    def _check_mass_matrix(self) -> None:
        lower, upper = self._limits.lower, self._limits.upper
        bounded = np.isfinite(lower) & np.isfinite(upper)
        q = np.zeros(self._n)
        q[bounded] = (lower[bounded] + upper[bounded]) / 2  # mid-range, 0 where unbounded
        eig = np.linalg.eigvalsh(self.mass_matrix(q))
        if not eig.min() > 1e-12 * max(1.0, eig.max()):
            raise InputError(f"{self._urdf}: the mass matrix is singular (a joint moves no "
                             "inertia: check the <inertial> elements beyond it)")

    # ----------------------------------------------------------------- NumPy methods
    def _body(self, body: int | str) -> int:
        if isinstance(body, str):
            names = self.bodies
            if body not in names:
                raise InputError(f"body: no collision body {body!r} (bodies: {list(names)})")
            return names.index(body)
        if isinstance(body, bool):
            raise InputError(f"body: must be an index or a name, got {body!r}")
        try:
            index = operator.index(body)
        except TypeError:
            raise InputError(f"body: must be an index or a name, got {body!r}") from None
        if not 0 <= index < len(self._bodies):
            raise InputError(f"body: must be in 0..{len(self._bodies) - 1}, got {index}")
        return index

    def angular_jacobian_dot_qd(self, q: ArrayLike, qd: ArrayLike) -> FloatArray:
        """(dJw/dt) qd (rad/s^2), shape (3,)."""
        return _column(self._functions.angular_jacobian_dot_qd(self._q(q), self._qd(qd)))

    def point_jacobian(self, q: ArrayLike, body: int | str, r: ArrayLike) -> FloatArray:
        """Jacobian (3, n) of the point with coordinates ``r`` (m, shape (3,)) in ``body``'s
        URDF link frame (an index into :attr:`bodies` or a name)."""
        q_ = self._q(q)
        index = self._body(body)
        return _matrix(self._functions.point_jacobians[index](q_, _vector("r", r, 3)))

    def link_point_jacobian(self, q: ArrayLike, body: int | str, x: ArrayLike) -> FloatArray:
        """Jacobian (3, n) of the world point ``x`` (m, shape (3,)) rigidly attached to
        ``body``: column j is a_j x (x - p_j) for the joints that move it, zero otherwise."""
        q_ = self._q(q)
        index = self._body(body)
        return _matrix(self._functions.link_point_jacobians[index](q_, _vector("x", x, 3)))

    def link_vertices(self, q: ArrayLike) -> list[FloatArray]:
        """The bodies' vertex sets h_i(q) (m, world frame): a list of arrays of shape (v, 3),
        in the order of :attr:`bodies` (padded to v = vertices_per_link by repeating one)."""
        flat = _matrix(self._functions.link_vertices(self._q(q))).T
        return [block.copy() for block in flat.reshape(len(self._bodies), self._v, 3)]

    def frame_pose(self, q: ArrayLike, link: str) -> tuple[FloatArray, FloatArray]:
        """(rotation (3, 3), origin (3,)) of the URDF link frame ``link`` in the world (m)."""
        q_ = self._q(q)
        if link not in self._chain.links:
            raise InputError(f"link: {self._urdf} has no link {link!r}")
        joint, placement = self._chain.links[link]
        if joint < 0:
            return placement.rotation.copy(), placement.translation.copy()
        rotation, origin = self._joint_pose(q_, joint)
        return rotation @ placement.rotation, rotation @ placement.translation + origin

    def _joint_pose(self, q: FloatArray, joint: int) -> tuple[FloatArray, FloatArray]:
        rotation, origin = np.eye(3), np.zeros(3)
        for i in range(joint + 1):
            p = self._chain.placements[i]
            origin = origin + rotation @ p.translation
            axis = self._chain.axes[i]
            k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                          [-axis[1], axis[0], 0.0]])
            turn = np.eye(3) + np.sin(q[i]) * k + (1.0 - np.cos(q[i])) * (k @ k)
            rotation = rotation @ p.rotation @ turn
        return rotation, origin
