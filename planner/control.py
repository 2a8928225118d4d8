"""Configuration control with J-based obstacle avoidance (paper sections 2 and 3.3).

The joint torque is a sum of independent contributions, each from its own task::

    T = Je^T F                      tracking task, adaptive Cartesian law (eq. 9)
      + T_h                         the "homogeneous solution" (section 3.3, step 4): damping of
                                    the self-motion, so the redundant joints do not drift
      + route(Jc_ij^T n_ij Fc_ij)   one avoidance channel per link-obstacle pair with
                                    J_ij < J_min (eq. 26-30), pushing its critical point along
                                    n_ij, away from the obstacle
      + route(...)                  "nullspace" law only: the self-motion clearance (a brake
                                    of every approach, through the null space) and the
                                    clearance floor (a velocity damper that keeps each pair's
                                    measure above (1 - margin) J_min)

``route`` is the law (:class:`AvoidancePolicy`): under "paper" it is the identity, so the sum
is eq. 12 as printed, T = Je^T F + Jc^T Fc; under "nullspace" (the default) each avoidance
torque goes through the null space of Je, (I - Je^T Je^+T), and only the floor is released
from it, pair by pair, where the redundancy cannot hold the measure: then the end effector
gives way (``yielding``), and the tracking task gives way with it.

Each task returns its torque and the update of its own adaptation states as CasADi
expressions; :func:`control_law` only sums them into one :class:`casadi.Function`, so the law
can be evaluated from Python, composed with the plant into one step, or code-generated to C.
Between samples only the clearance (the J LPs, certified, see :mod:`planner.describing`) is
computed outside CasADi.

No inverse kinematics and no dynamic model: the controller reads measured q, qd and the arm's
kinematics only (joint positions, Je, the link vertex sets), never H, l or g. The gains are
sized once, before the run, from the arm's masses, reach and its joints' least effective
inertia (:meth:`Gains.for_arm`), as constants of the law.

Design choices where the paper is silent (each is stated in the README):

* Adaptation (eq. 9, 30): proportional-plus-integral laws on the weighted error
  r = w_p e + de (``docs/design-notes.md``); the integral rates only (the
  proportional ones are 0), explicit Euler at the control rate, Kp and Kv kept in
  [K(0), 2 K(0)] and Kj in [0, m] (unbounded gain growth destabilised the 1 kHz loop).
* Avoidance error: e_c = (J_min - J) / J_min, normalised so one set of gains serves every
  metric and unit, times a length l_c = reach / 10 so that the channel has the tracking law's
  structure and units (N/m, N s/m); de_c = -n . (Jc qd - v_obstacle) (eq. 29).
* Direction n: where translating the link raises J_ij fastest, from the LP's dual
  (:attr:`planner.describing.DescribingMatrix.gradient`); for the Euclidean metric, from the
  obstacle's closest point to the link's. The paper's two critical points do not give it: for
  the Fig. 1 pair at d = 5 they differ by (5, 8), mostly along y, while J grows only along x.
  In contact (J = 0, a degenerate LP) the pair's last direction, critical point and slope are
  kept; with none, the direction is from the obstacle's centroid.
* No chatter at J = J_min: the channel's force is multiplied by a smoothstep weight rising
  from 0 at J = J_min to 1 at J = (1 - band) J_min and clipped at 0 (an obstacle never pulls),
  so the torque is continuous when a pair crosses the threshold; the channel is active only
  while J < J_min, as eq. 28-29 say. An inactive channel's integrators leak to their initial
  values with time constant ``leak``.
* Self-motion damping: T_h = -B N qd, N = I - Je^+ Je with the damped pseudo-inverse
  Je^+ = Je^T (Je Je^T + lambda^2 I)^-1: it resists only motion the end effector does not see
  and stays bounded at singular poses. On a light joint B is capped (-N D N qd,
  D = diag(min(B, b_j))) so that its sampled damper stays well inside the zero-order-hold
  bound (b dt / I < 2; capped at 0.5, see :data:`DAMPING_BOUND`).
* The "nullspace" law's projector is kinematic (the law reads no inertia), so a projected
  torque still accelerates the end effector a little; the tracking loop takes that up. Its
  floor, the release and the relief of the task are described in :class:`ClearanceFloor`,
  :meth:`AvoidancePolicy.pair_yield` and :meth:`AvoidancePolicy.relieve`; the README's "two
  avoidance laws" section and ``docs/design-notes.md`` give the measurements behind them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from itertools import pairwise
from typing import ClassVar

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from planner._casadi import Buffered
from planner.describing import DescribingWorkspace, solve_padded
from planner.errors import InputError, PlannerError
from planner.parameters import SceneParameters, column, is_symbolic, symbolic_copy

__all__ = [
    "LAWS",
    "AvoidanceChannels",
    "AvoidancePolicy",
    "Clearance",
    "ClearanceFloor",
    "ConfigurationController",
    "ControlOutput",
    "Gains",
    "JointLimitChannels",
    "JointSpeedLimits",
    "LawSymbols",
    "LinePath",
    "PairGeometry",
    "PairSpec",
    "PostureTask",
    "SelfMotionDamping",
    "TaskSpace",
    "TrackingTask",
    "adaptive_update",
    "control_law",
    "damped_pseudo_inverse_rows",
    "kinematics_function",
    "planar_point_jacobian",
    "smoothstep_weight",
]

FloatArray = NDArray[np.float64]
GAIN_CAP = 2.0  # Kp and Kv adapt within [K(0), GAIN_CAP K(0)]
# The most a joint-space damper b_j may take of a joint's least effective inertia I_j per
# sample: b_j dt / I_j <= DAMPING_BOUND. A damper sampled with a zero-order hold scales qd_j
# by (1 - b_j dt / I_j) a sample: stable below 2, alternating in sign (a control-rate
# oscillation) above 1; 0.5 halves the rate a sample and leaves a factor of 2 to 1 for the
# coupling between joints (Gains.for_arm). A joint-space spring k_j is capped where the
# capped damper still damps it critically, k_j <= b_max^2 / (4 I_j): its frequency
# w_j dt = sqrt(k_j dt^2 / I_j) <= DAMPING_BOUND / 2, 25 samples a period at the cap.
DAMPING_BOUND = 0.5


# --------------------------------------------------------------------------- kinematics


def kinematics_function(arm) -> ca.Function:
    """``(q) -> (P, Je, V)``: joint positions (p, n+1), Je (p, n) and the bodies' vertices
    (p, B v), p = 2 (planar) or 3 (spatial), B bodies of v vertices.

    Composed from the arm's kinematic Functions only; the controller never sees the dynamics.
    """
    q = ca.SX.sym("q", arm.n)
    f = arm.functions
    return ca.Function("kinematics", [q], [f.joint_positions(q), f.jacobian(q),
                                           f.link_vertices(q)], ["q"], ["P", "Je", "V"],
                       {"cse": True})


@dataclass(frozen=True)
class Kinematics:
    """What the controller measures and computes at one sample (world frame, SI)."""

    q: FloatArray  # (n,) rad
    qd: FloatArray  # (n,) rad/s
    joints: FloatArray  # (n+1, p) m: joints (on their axes), tip
    jacobian: FloatArray  # (p, n) m/rad, Je (eq. 2)
    vertices: FloatArray  # (B, v, p) m, the body vertex sets h_i(q)

    @property
    def end_effector(self) -> FloatArray:
        return self.joints[-1]


class KinematicsEvaluator:
    """Evaluates :func:`kinematics_function` through ``Function.buffer`` (about 1 us a call)."""

    def __init__(self, arm, function: ca.Function | None = None) -> None:
        self.v, self.dim = arm.vertices_per_link, arm.dim
        self.bodies = len(arm.bodies)
        self.function = function if function is not None else kinematics_function(arm)
        self._f = Buffered(self.function)

    def __call__(self, q: FloatArray, qd: FloatArray) -> Kinematics:
        self._f.args[0][:] = q
        p, je, v = self._f()
        return Kinematics(q.copy(), qd.copy(), p.copy(), je.T.copy(),
                          v.reshape(self.bodies, self.v, self.dim).copy())


def planar_point_jacobian(joints, link: int, x):
    """Jc (2, n) of the world point x (m) rigidly attached to ``link`` (0-based), eq. 32-35.

    Column j <= link is e_z x (x - p_j), p_j the position of joint j (``joints`` is (n+1, 2),
    rows; or a CasADi (n+1, 2) matrix); the other columns are zero. This is
    :attr:`planner.robots.ArmFunctions.link_point_jacobians` in closed form (tested equal).
    """
    n = joints.shape[0] - 1
    cols = []
    for j in range(n):
        if j <= link:
            cols.append(ca.vertcat(-(x[1] - joints[j, 1]), x[0] - joints[j, 0]))
        else:
            cols.append(ca.DM.zeros(2, 1))
    return ca.horzcat(*cols)


# --------------------------------------------------------------------------- desired path


@dataclass(frozen=True)
class LinePath:
    """X_d(t) (m, 2D or 3D): an optional approach from ``origin`` to ``start`` (quintic, rest
    to rest) over ``approach`` s, then ``start`` to ``end`` over ``duration`` s, then held at
    ``end``.

    ``profile`` "linear" moves at constant velocity v = (end - start) / duration (the paper's
    X_d(t) = [282, 50 t]); "quintic" starts and stops at rest. ``blend`` (s, linear only, at
    most duration / 2) makes the linear profile start and stop at rest without leaving the
    paper's line or timing: X_d = start + v t s(t / blend) over the first ``blend`` s and
    end - v r s(r / blend), r = duration - t, over the last, with s the quintic step. Position,
    velocity and acceleration are then continuous (the velocity peaks at 1.78 v, 2/3 into the
    blend, to keep the timing)
    and X_d(t) is exactly start + v t between them. With ``blend = 0`` the velocity steps from
    0 to v at the start and back at the end, which the arm feels as a torque spike.
    One implementation, as CasADi expressions (:meth:`expressions`); calling the path
    evaluates them.
    """

    start: FloatArray
    end: FloatArray
    duration: float
    profile: str = "linear"
    approach: float = 0.0
    origin: FloatArray | None = None
    blend: float = 0.0
    _function: ca.Function | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not is_symbolic(self.blend) and not 0.0 <= self.blend <= self.duration / 2:
            raise InputError(f"blend: must be in [0, duration / 2 = {self.duration / 2:g}] s, "
                             f"got {self.blend:g}")

    def expressions(self, t):
        """(X_d, dX_d/dt, d2X_d/dt2) as CasADi expressions of time t (s)."""
        start, end = column(self.start), column(self.end)
        span = end - start
        dim = start.shape[0]
        tau = (t - self.approach) / self.duration
        if self.profile == "linear":
            v = span / self.duration
            line = (start + tau * span, v, ca.DM.zeros(dim))
            if is_symbolic(self.blend) or self.blend > 0.0:
                b, since = self.blend, t - self.approach
                s, ds, dds = _quintic(since / b)
                head = (start + v * since * s, v * (s + since / b * ds),
                        v * (2 * ds + since / b * dds) / b)
                left = self.duration - since
                s, ds, dds = _quintic(left / b)
                tail = (end - v * left * s, v * (s + left / b * ds),
                        -v * (2 * ds + left / b * dds) / b)
                line = [ca.if_else(since < b, h, ca.if_else(left < b, e, m))
                        for h, e, m in zip(head, tail, line, strict=True)]
        else:
            s, ds, dds = _quintic(tau)
            line = (start + s * span, ds / self.duration * span,
                    dds / self.duration**2 * span)
        held = (end, ca.DM.zeros(dim), ca.DM.zeros(dim))
        out = [ca.if_else(tau > 1.0, h, x) for h, x in zip(held, line, strict=True)]
        if is_symbolic(self.approach) or self.approach > 0.0:
            origin = start if self.origin is None else column(self.origin)
            s, ds, dds = _quintic(t / self.approach)
            gap = start - origin
            first = (origin + s * gap, ds / self.approach * gap, dds / self.approach**2 * gap)
            out = [ca.if_else(t < self.approach, a, x) for a, x in zip(first, out, strict=True)]
        return tuple(out)

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(X_d, dX_d/dt, d2X_d/dt2) at time t (s), as NumPy arrays (m, m/s, m/s^2)."""
        if self._function is None:
            ts = ca.SX.sym("t")
            object.__setattr__(self, "_function", ca.Function("path", [ts],
                                                              list(self.expressions(ts))))
        return tuple(np.asarray(v).ravel() for v in self._function(t))


def _quintic(u):
    u = ca.fmin(ca.fmax(u, 0.0), 1.0)
    return (10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4,
            60 * u - 180 * u**2 + 120 * u**3)


# --------------------------------------------------------------------------- gains and laws


@dataclass(frozen=True)
class Gains:
    """Resolved SI gains of one controller (see :meth:`for_arm`).

    Tracking (eq. 9), per Cartesian coordinate: Kp(0) [N/m], Kv(0) [N s/m], Kj(0) [kg] with
    its bound kj_max; adaptation signal r = w_p e + de [m/s] with w_p [1/s]; integral rates d1
    (df/dt = d1 r), a1, b1, g1 (dKp/dt = a1 r e, ...). Avoidance (eq. 30): kp_c [N/m on the
    length-scaled error], kv_c [N s/m], d1_c; ``length`` l_c [m]; ``leak`` [s]. Self-motion:
    ``null`` B [N m s]; ``regularisation`` lambda [m] of the damped pseudo-inverse. Clearance
    floor (:class:`ClearanceFloor`): damping ``kb`` [N s/m], time constant ``floor_time`` tau
    [s] of the allowed approach, ``floor_speed`` [m/s] the largest speed excess it acts on,
    ``floor_integral`` [1/s] the rate of its integral. Self-motion clearance
    (:class:`SelfMotionClearance`): damping ``kn`` [N s/m], ``kn_time`` [s] its filter's
    time constant (0: none). Posture: ``kq`` [N m/rad],
    ``d1_q``, ``a1_q``; joint-limit channels: ``kq_l`` [N m/rad], ``kv_l`` [N m s/rad].
    ``damping_cap`` [N m s/rad] and ``stiffness_cap`` [N m/rad], one per joint (empty: none):
    the most damping and stiffness a joint-space term puts on that joint
    (:meth:`joint_damping`, :meth:`joint_stiffness`).
    """

    kp: float
    kv: float
    kj: float
    kj_max: float
    wp: float
    d1: float
    a1: float
    b1: float
    g1: float
    kp_c: float
    kv_c: float
    d1_c: float
    length: float
    leak: float
    null: float
    regularisation: float
    kb: float = 0.0
    floor_time: float = 0.05
    floor_speed: float = 1.0
    floor_integral: float = 0.0
    kn: float = 0.0
    kn_time: float = 0.0
    kq: float = 0.0
    d1_q: float = 0.0
    a1_q: float = 0.0
    kq_l: float = 0.0
    kv_l: float = 0.0
    damping_cap: tuple[float, ...] = ()
    stiffness_cap: tuple[float, ...] = ()

    @property
    def capped(self) -> bool:
        """True where the joint-space terms have per-joint caps (:meth:`for_arm` was given the
        joints' inertia)."""
        cap = self.damping_cap
        return bool(cap.shape[0] if is_symbolic(cap) else len(cap))

    def joint_damping(self, damping):
        """Per-joint dampings min(``damping``, ``damping_cap``) (N m s/rad): (n,) numbers, or
        an (n, 1) column on a symbolic copy; ``damping`` itself where there are no caps."""
        return self._capped(damping, self.damping_cap)

    def joint_stiffness(self, stiffness):
        """Per-joint stiffnesses min(``stiffness``, ``stiffness_cap``) (N m/rad), as
        :meth:`joint_damping`."""
        return self._capped(stiffness, self.stiffness_cap)

    def _capped(self, value, cap):
        if not self.capped:
            return value
        return ca.fmin(value, cap) if is_symbolic(cap) else np.minimum(
            value, np.asarray(cap, float))

    @classmethod
    def for_arm(cls, total_mass: float, reach: float, spec, n_links: int = 1,
                joint_inertia=None) -> Gains:
        """Gains from a :class:`planner.problem.ControlSpec` and the arm's mass and reach.

        The scales are a typical link's mass m = M / n (kg) and length l = R / n (m): the
        loop's stiffness acts on single links, and a 1 kHz sampled loop stays stable only
        while Kv dt is small against the lightest inertia it drives. Kp = m w^2 and
        Kv = 2 zeta m w put the tracking loop near w rad/s; the integral of f (rate
        d1 = m w^3 / (8 w_p), an integral gain d1 w_p = m w^3 / 8, inside the PID bound
        Kp Kv / m = 2 zeta m w^3) removes steady errors from the dynamics the law does not
        model; the gain adaptations double Kp, Kv or Kj in about one second of a persistent
        error of 1% of the reach (e_ref), scaled by ``spec.adaptation``. Avoidance: the
        tracking stiffness times ``avoidance_gain`` on the error scaled to l_c = R / 10.
        Self-motion damping: B = null_damping m l^2. Clearance floor: K_b = floor_damping
        Kv(0); tau = 2 / w, so the measure may close the rest of its margin no faster than
        e^(-w t / 2), slower than the tracking loop settles; excesses up to l_c w; its integral
        grows at 3 w K_b per m/s of excess (doubling the force in about 1 / (3 w)). Self-motion
        clearance: K_n = clearance_damping Kv(0), a gentle brake from far away, in the null
        space only, filtered with the time constant clearance_smoothing / w. Posture
        (:class:`PostureTask`, spatial arms): the tracking law's structure in joint space on
        a typical link's inertia m l^2 at ``spec.posture`` rad/s (w_q):
        Kq = m l^2 w_q^2, integral rate d1_q = m l^2 w_q^3 / (8 w_p); 0 switches it off.
        Joint-limit channels (:class:`JointLimitChannels`): K = avoidance_gain m l^2 w^2,
        D = avoidance_damping 2 m l^2 w (N m/rad, N m s/rad).

        Sized on a typical link, a joint-space damper is too strong for a light joint: the
        xArm7's last joint (effective inertia 1.3e-4 kg m^2, 1/150 of m l^2) takes
        B dt / I = 3.0 from the self-motion damping, past the bound 2 of a damper sampled with
        a zero-order hold, and spins at +-70 rad/s, alternating every sample. So, given
        ``joint_inertia`` (I_j, kg m^2, per joint: the least effective inertia,
        :meth:`planner.robots.base.ArmMethods.least_joint_inertia`; not H_jj, the inertia with
        the other joints held: with the Kinova's wrist straight a wrist joint alone moves 1/5
        of it, and caps on H_jj left two joints spinning at 150 rad/s), every joint-space
        term on joint j is capped: dampers (the self-motion damping B, the joint-limit
        channels' D) at ``damping_cap`` b_j = DAMPING_BOUND I_j / dt, springs (the posture's
        Kq, the joint-limit channels' K) at ``stiffness_cap`` b_j^2 / (4 I_j) (dt = 1 /
        ``spec.rate_hz``): then b dt / I <= 0.5 and w dt <= 0.25 on every joint, and a joint as
        heavy as the scale assumes keeps its gains (on the Panda and the UR5 only the last
        joint's joint-limit channel is capped: D to 0.43 and 0.55, the Panda's K to 0.89). The
        inertia is read once, from the model, to size gains as the masses are; the law never
        reads H.
        """
        if joint_inertia is not None:
            inertia = np.asarray(joint_inertia, dtype=float)
            if inertia.shape != (n_links,) or not np.all(np.isfinite(inertia) & (inertia > 0)):
                raise InputError(f"joint_inertia: must be {n_links} positive numbers (kg m^2), "
                                 f"got {joint_inertia!r}")
        m, r = float(total_mass) / n_links, float(reach)
        w, z = spec.frequency, spec.damping_ratio
        wq = float(getattr(spec, "posture", 0.0))
        kp, kv = m * w**2, 2 * z * m * w
        e_ref = 0.01 * r
        v_ref, a_ref = e_ref * w, e_ref * w**2
        rate, wp = spec.adaptation, spec.weight_ratio
        r_ref = wp * e_ref + v_ref  # the size of r at a persistent error e_ref
        return cls(
            kp=kp, kv=kv, kj=0.0, kj_max=m, wp=wp,
            d1=rate * m * w**3 / (8 * wp),
            a1=rate * kp / (r_ref * e_ref), b1=rate * kv / (r_ref * v_ref),
            g1=rate * m / (r_ref * a_ref),
            kp_c=spec.avoidance_gain * kp, kv_c=spec.avoidance_damping * kv,
            d1_c=rate * spec.avoidance_gain * m * w**3 / (8 * wp), length=0.1 * r, leak=0.05,
            null=spec.null_damping * m * (r / n_links) ** 2, regularisation=1e-3 * r,
            kb=spec.floor_damping * kv, floor_time=2.0 / w, floor_speed=0.1 * r * w,
            floor_integral=3.0 * w, kn=spec.clearance_damping * kv,
            kn_time=float(getattr(spec, "clearance_smoothing", 0.0)) / w,
            kq=m * (r / n_links) ** 2 * wq**2,
            d1_q=rate * m * (r / n_links) ** 2 * wq**3 / (8 * wp),
            kq_l=spec.avoidance_gain * m * (r / n_links) ** 2 * w**2,
            kv_l=spec.avoidance_damping * 2 * m * (r / n_links) ** 2 * w,
            damping_cap=() if joint_inertia is None else tuple(
                float(c) for c in DAMPING_BOUND * spec.rate_hz * inertia),
            stiffness_cap=() if joint_inertia is None else tuple(
                float(c) for c in (DAMPING_BOUND * spec.rate_hz) ** 2 * inertia / 4.0),
        )


def adaptive_update(state, e, de, a_d, weight, dt, *, kp0, kv0, kj0, kj_max, wp, d1, a1, b1,
                    g1):
    """One coordinate's adaptive law (eq. 9 / 30) and its integral adaptation over dt.

    ``state`` = (f, Kp, Kv, Kj). Returns (F, next state) with F = f + Kp e + Kv de + Kj a_d and
    df = d1 r, dKp = a1 r e, dKv = b1 r de, dKj = g1 r a_d per second, r = w_p e + de
    (``docs/design-notes.md``), the rates scaled by ``weight``; Kp, Kv are kept in
    [K(0), GAIN_CAP K(0)] and Kj in [Kj(0), kj_max]. Works on CasADi expressions and on floats.
    """
    f, kp, kv, kj = state
    force = f + kp * e + kv * de + kj * a_d
    r = wp * e + de
    k = weight * dt
    nxt = (f + k * d1 * r,
           ca.fmin(ca.fmax(kp0, kp + k * a1 * r * e), GAIN_CAP * kp0),
           ca.fmin(ca.fmax(kv0, kv + k * b1 * r * de), GAIN_CAP * kv0),
           ca.fmin(ca.fmax(kj0, kj + k * g1 * r * a_d), ca.fmax(kj_max, kj0)))
    return force, nxt


def smoothstep_weight(value, j_min: float, band: float):
    """0 at J >= J_min, rising smoothly (C1) to 1 at J <= (1 - band) J_min."""
    u = ca.fmin(ca.fmax((j_min - value) / (band * j_min), 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


# --------------------------------------------------------------------------- tasks


@dataclass(frozen=True)
class TaskSpace:
    """The coordinates the tracking task controls, and their Jacobian (m, n).

    Without ``orientation``: the end-effector position X (m = p, Je, eq. 2). With
    ``orientation`` R_d (3 x 3, world from frame, held): also the end-effector frame's
    orientation error e_o = 1/2 sum r_k x d_k (:func:`planner.robots.orientation_error`),
    as the length ``length`` l_o times e_o (m), so that one set of Cartesian gains serves all
    six coordinates: its rows of the task Jacobian are l_o L Jw (de_o/dt = -L Jw qd while R_d
    is held), and a force F_o on them is the moment l_o L^T F_o (a stiffness Kp on l_o e_o is
    Kp l_o^2 N m/rad). l_o is the arm's typical link length (reach / n): then the rotational
    stiffness is the tracking stiffness of a typical link's mass at that radius.
    """

    orientation: FloatArray | None = None
    length: float = 1.0

    def dimension(self, dim: int) -> int:
        """m: the position's dimension, plus 3 with an orientation held."""
        return dim + (0 if self.orientation is None else 3)

    def terms(self, arm, q):
        """(J_task (m, n), extra error (m - p, 1)): the task Jacobian and the coordinates'
        errors beyond the position (l_o e_o; none without an orientation)."""
        f = arm.functions
        je = f.jacobian(q)
        if self.orientation is None:
            return je, ca.SX(0, 1)
        from planner.robots.base import orientation_error  # a kinematic helper, no model

        e, lmat = orientation_error(f.end_effector_rotation(q), ca.DM(self.orientation))
        return ca.vertcat(je, self.length * lmat @ f.angular_jacobian(q)), self.length * e


@dataclass(frozen=True)
class LawSymbols:
    """The symbols every task may read (world frame, SI; pairs in the law's order, see
    :class:`PairSpec`).

    ``jacobian`` is the task Jacobian (m, n) of :class:`TaskSpace`: Je for a position task,
    with the orientation rows l_o L Jw appended when one is held; its null space is the
    self-motion. ``task_error`` holds the task coordinates' errors beyond the position
    (l_o e_o, or none). ``axes`` (a, n) are the joint axes (a = 1 planar: e_z; 3 spatial);
    ``others`` the other side's critical points of every pair (an obstacle's, or a self
    pair's second body's); ``frames`` (3, 4n) a spatial arm's joint frames [R_j | o_j];
    ``pairs`` each pair's critical point, direction, row and speed (:class:`PairGeometry`).
    """

    q: ca.SX  # (n, 1) rad
    qd: ca.SX  # (n, 1) rad/s
    t: ca.SX  # s
    dt: ca.SX  # s
    joints: ca.SX  # (n+1, p) m
    jacobian: ca.SX  # (m, n) m/rad: the task Jacobian
    values: ca.SX  # (P, 1) clearance of every pair in the metric's unit
    points: ca.SX  # (P, p) link critical points, m
    directions: ca.SX  # (P, p) unit "away" directions, 0 where unknown
    located: ca.SX  # (P, 1) 1 where the pair's critical points exist
    slopes: ca.SX  # (P, 1) |d value / d x|: the measure's rate per m the link point moves
    axes: ca.SX | None = None  # (a, n) joint axes in the world
    task_error: ca.SX | None = None  # (m - p, 1) m
    others: ca.SX | None = None  # (P, p) m: the other side's critical points
    frames: ca.SX | None = None  # (3, 4n) spatial arms: [R_j | o_j] world from joint j
    pairs: tuple[_Pair, ...] = ()  # every pair's geometry, once PairGeometry prepared it

    @property
    def end_effector(self) -> ca.SX:
        return self.joints[-1, :].T


@dataclass(frozen=True)
class TaskTerm:
    """A task's contribution: its torque (n, 1), its next states, named extra outputs."""

    torque: ca.SX
    next_state: ca.SX
    outputs: dict[str, ca.SX] = field(default_factory=dict)
    held_state: ca.SX | None = None  # the next states with the integrators held (anti-windup)


class TrackingTask:
    """End-effector tracking of X_d(t) with the adaptive law of eq. 9; torque J^T F (eq. 6).

    The task's m coordinates (:class:`TaskSpace`): the end-effector position (x, y or x, y,
    z), then, with an orientation held, l_o e_o; errors e = (X_d - X, l_o e_o), rates
    de = (dX_d/dt, 0) - J qd, feed-forward (d2X_d/dt2, 0). States: (f, Kp, Kv, Kj) per
    coordinate, in that order.

    With a ``policy`` of the "nullspace" law and the law's ``pairs`` (:class:`PairSpec`),
    the task gives way where a pair holds its floor (its yield weight sigma > 0, computed from
    the measured clearance as :class:`ClearanceFloor` does): the integral adaptation is held
    (it would wind up against the floor), and the part of the torque that pushes that pair's
    critical point towards the obstacle is taken out (:meth:`AvoidancePolicy.relieve`); the
    task goes on along the obstacle.
    """

    name = "tracking"

    def __init__(self, path: LinePath, gains: Gains, policy: AvoidancePolicy | None = None,
                 *, dimension: int = 2, pairs: Sequence[PairSpec] = (),
                 limits: JointLimitChannels | None = None) -> None:
        self.path, self.gains, self.policy, self.dimension = path, gains, policy, dimension
        self.pairs, self.limits = list(pairs), limits

    def initial_state(self) -> FloatArray:
        g = self.gains
        return np.r_[[0.0, g.kp, g.kv, g.kj] * self.dimension, np.zeros(self._held())]

    def _held(self) -> int:
        """How many held yield weights the task keeps (one per pair, nullspace law)."""
        return len(self.pairs) if self.policy is not None and self.policy.law != "paper" else 0

    def term(self, s: LawSymbols, state: ca.SX) -> TaskTerm:
        g = self.gains
        x_d, v_d, a_d = self.path.expressions(s.t)
        extra = s.task_error if s.task_error is not None else ca.SX(0, 1)
        zeros = ca.DM.zeros(extra.shape[0], 1)
        e = ca.vertcat(x_d - s.end_effector, extra)
        de = ca.vertcat(v_d, zeros) - s.jacobian @ s.qd
        a_d = ca.vertcat(a_d, zeros)
        yielding = self.policy is not None and self.policy.law != "paper" and bool(self.pairs)
        hold = 1.0
        if yielding:
            count = len(self.pairs)
            hold = 1.0 - ca.mmax(self.policy.yield_weight(s.values[:count]) * s.located[:count])
        weights = self.limits.weights(s) if self.limits is not None else []
        if weights:  # a joint at its limit: the integrators hold (they would wind up)
            hold = hold * (1.0 - ca.mmax(ca.vertcat(*[w for _, _, w in weights])))
        forces, nxt = [], []
        for c in range(self.dimension):
            force, new = adaptive_update(
                [state[4 * c + k] for k in range(4)], e[c], de[c], a_d[c], hold, s.dt,
                kp0=g.kp, kv0=g.kv, kj0=g.kj, kj_max=g.kj_max, wp=g.wp, d1=g.d1, a1=g.a1,
                b1=g.b1, g1=g.g1)
            forces.append(force)
            nxt.extend(new)
        force = ca.vertcat(*forces)
        torque = s.jacobian.T @ force
        if yielding:
            base = 4 * self.dimension
            torque, held = self.policy.relieve(
                s, torque, self.pairs, [state[base + p] for p in range(len(self.pairs))])
            nxt.extend(held)
        for j, side, w in weights:  # the task gives way where it pushes a joint into a limit
            inwards = ca.fmin(side * torque[j], 0.0)
            torque[j] = torque[j] - w * side * inwards
        held_state = ca.vertcat(state[: 4 * self.dimension], *nxt[4 * self.dimension :])
        return TaskTerm(torque, ca.vertcat(*nxt), {"desired": x_d, "tracking_force": force},
                        held_state)


class SelfMotionDamping:
    """The homogeneous solution (section 3.3 step 4): T_h = -B N qd, N = I - Je^+ Je, with B
    capped per joint: T_h = -B N qd + N^T (B I - D) N qd, D = diag(min(B, b_j)).

    The damping B of a typical link is too much for a light joint's sampled loop (it
    oscillated at the control rate, or diverged): D caps it at the gains' ``damping_cap`` b_j
    (:meth:`Gains.for_arm`). N is symmetric (Je^+ = Je^T (Je Je^T + lambda^2 I)^-1) with
    eigenvalues mu in (0, 1] (1 on the self-motion, lambda^2 / (sigma^2 + lambda^2) along the
    task's directions), so T_h = -N D N qd - B (N - N^2) qd: both parts only dissipate
    (qd^T T_h <= 0), and the second is nil but near a singular pose (mu (1 - mu) <= 1/4).
    Written so, the torque is the uncapped -B N qd to the last bit where no cap binds.
    """

    name = "self-motion damping"

    def __init__(self, gains: Gains) -> None:
        self.gains = gains

    def initial_state(self) -> FloatArray:
        return np.zeros(0)

    def term(self, s: LawSymbols, state: ca.SX) -> TaskTerm:
        g = self.gains
        k = damped_pseudo_inverse_rows(s.jacobian, g.regularisation)
        pinv_rate = k.T @ (s.jacobian @ s.qd)  # Je^+ Je qd, the part the end effector sees
        torque = -g.null * (s.qd - pinv_rate)  # -B N qd
        if g.capped:  # + N (B - D) N qd: exactly 0 where every b_j >= B
            excess = (g.null - column(g.joint_damping(g.null))) * (s.qd - pinv_rate)
            torque = torque + (excess - k.T @ (s.jacobian @ excess))
        return TaskTerm(torque, ca.SX(0, 1))


class PostureTask:
    """Holds the self-motion at a reference pose: T_h = N^T F_q (the homogeneous solution).

    Gravity (and any other torque the end-effector task does not see) pushes a redundant arm
    along its self-motion; the tracking law's f absorbs only what reaches the end effector.
    This task adds, per joint, the adaptive law of eq. 9 in joint space on e_q = q_ref - q,
    de_q = -qd, F_q = f_q + Kq e_q (f_q integrating r = w_p e_q + de_q, no damping term: that
    is :class:`SelfMotionDamping`'s), and projects it into the task's null space with the
    kinematic projector N^T = I - J^T (J J^T + lambda^2 I)^-1 J: it holds the self-motion
    against gravity without reading g(q). States: (f, Kq, 0, 0) per joint. Kq(0) is capped
    per joint (:meth:`Gains.for_arm`; of the named robots it binds only on the Kinova's last
    joint, by 2%; the integral adds its rate d1 as stiffness, 1/4 of Kq at the defaults).

    The self-motion is also what the avoidance uses, so the posture gives way to it: with a
    ``policy`` and the law's ``pairs`` pairs, a = max over pairs of a weight rising from 0 at
    the policy's influence (2 J_min) to 1 at J_min; the spring is (1 - a) Kq e_q and the
    integral's rate (1 - a) d1: near an obstacle f_q stays what it had learnt (it holds the
    gravity), and neither winds up against the avoidance nor pulls the arm back into it.
    """

    name = "posture"

    def __init__(self, reference: FloatArray, gains: Gains,
                 policy: AvoidancePolicy | None = None, pairs: int = 0) -> None:
        self.reference = reference if is_symbolic(reference) else np.asarray(reference, float)
        self.gains = gains
        self.policy, self.pairs = policy, pairs

    def _stiffness(self, j: int):
        """Joint j's Kq(0): the gains' Kq capped per joint (:meth:`Gains.joint_stiffness`)."""
        return _entry(self.gains.joint_stiffness(self.gains.kq), j)

    def initial_state(self) -> FloatArray:
        return np.concatenate([[0.0, self._stiffness(j), 0.0, 0.0]
                               for j in range(self.reference.shape[0])])

    def activity(self, s: LawSymbols):
        """a in [0, 1]: how near the closest pair is (0 beyond 2 J_min, 1 at J_min)."""
        if self.policy is None or not self.pairs:
            return 0.0
        pol = self.policy
        weights = [smoothstep_weight(s.values[p], pol.influence, 0.5) * s.located[p]
                   for p in range(self.pairs)]
        return ca.mmax(ca.vertcat(*weights))

    def term(self, s: LawSymbols, state: ca.SX) -> TaskTerm:
        g = self.gains
        e, de = column(self.reference) - s.q, -s.qd
        free = 1.0 - self.activity(s)
        forces, nxt = [], []
        for j in range(self.reference.shape[0]):
            st = [state[4 * j + k] for k in range(4)]
            _, new = adaptive_update(
                st, e[j], de[j], 0.0, free, s.dt,
                kp0=self._stiffness(j), kv0=0.0, kj0=0.0, kj_max=0.0, wp=g.wp, d1=g.d1_q,
                a1=g.a1_q, b1=0.0, g1=0.0)
            forces.append(st[0] + free * st[1] * e[j])
            nxt.extend(new)
        je = s.jacobian
        force = ca.vertcat(*forces)
        lam2 = self.gains.regularisation**2
        ranged = je.T @ ca.solve(je @ je.T + lam2 * ca.DM.eye(je.shape[0]), je @ force)
        return TaskTerm(force - ranged, ca.vertcat(*nxt), held_state=state)


@dataclass(frozen=True)
class PairSpec:
    """One clearance pair of the law: collision body ``body`` (moved by joints 0..``joint``)
    against obstacle ``obstacle`` (``centroid`` at t = 0, m, and ``velocity``, m/s) or, a
    spatial arm's self pair, against body ``other`` (moved by joints 0..``other_joint``).

    The pair's critical points are x_a on ``body`` and x_b on the other side; along the unit
    "away" direction n its row is a^T = Jc_a(x_a)^T n for an obstacle and
    (Jc_a(x_a) - Jc_b(x_b))^T n for a self pair (the other body's point moves too: the same
    LP, the second body standing for the obstacle, and a torque a^T F pushes both apart); its
    speed away along n is n . (Jc_a qd - v_obstacle), resp. a qd.
    """

    body: int
    joint: int
    obstacle: int = -1
    centroid: tuple[float, ...] = ()
    velocity: tuple[float, ...] = ()
    other: int = -1
    other_joint: int = -1

    @property
    def own(self) -> bool:
        return self.other >= 0


def point_jacobian_of(s: LawSymbols, joint: int, x):
    """Jc (p, n) of the world point x moved by joints 0..joint (eq. 32-35, any arm)."""
    if s.joints.shape[1] == 2:
        return planar_point_jacobian(s.joints, joint, x)
    from planner.robots.base import point_jacobian  # a kinematic formula, no model

    return point_jacobian(s.joints.T, s.axes, joint, x)


def pair_row(s: LawSymbols, spec: PairSpec, x_a, x_b, n_dir):
    """(a^T (n, 1), speed away along n (m/s)) of a pair with critical points x_a, x_b (see
    :class:`PairSpec`)."""
    jc = point_jacobian_of(s, spec.joint, x_a)
    if spec.own:
        jc = jc - point_jacobian_of(s, spec.other_joint, x_b)
        row = jc.T @ n_dir
        return row, ca.dot(row, s.qd)
    return jc.T @ n_dir, ca.dot(n_dir, jc @ s.qd - column(spec.velocity))


def law_pairs(arm, paired: Sequence[int], obstacles: Sequence[tuple[FloatArray, FloatArray]],
              self_pairs: Sequence[tuple[int, int]], scale: float) -> list[PairSpec]:
    """The :class:`PairSpec` of every pair in the law's order: each body of ``paired``
    against each obstacle (vertices (k, p) and velocity in the problem's unit), then the self
    pairs."""
    joints = arm.body_joints
    out = []
    for b in paired:
        for j, (v, u) in enumerate(obstacles):
            centroid = np.mean(np.asarray(v, float), axis=0) * scale
            out.append(PairSpec(b, joints[b], j, tuple(centroid),
                                tuple(np.asarray(u, float) * scale)))
    out += [PairSpec(a, joints[a], other=b, other_joint=joints[b]) for a, b in self_pairs]
    return out


LAWS = ("nullspace", "paper")


def damped_pseudo_inverse_rows(jacobian, regularisation: float):
    """K = (Je Je^T + lambda^2 I)^-1 Je (m, n), so that Je^+ = K^T is the damped pseudo-inverse
    and I - Je^T K the (kinematic) null-space projector of torques.

    ``jacobian`` (m, n) in m/rad, lambda in m; any task dimension m; bounded at singular poses.
    """
    m = jacobian.shape[0]
    return ca.solve(jacobian @ jacobian.T + regularisation**2 * ca.DM.eye(m), jacobian)


def _unit_step(u):
    """The C1 smoothstep of u clipped to [0, 1]."""
    u = ca.fmin(ca.fmax(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


@dataclass(frozen=True)
class AvoidancePolicy:
    """How the avoidance reaches the joints, and the floor it keeps (section 3.3, eq. 12, 26).

    Args:
        law: "paper" is eq. 12 as printed, T = Je^T F + Jc^T Fc: every avoidance force is
            summed as it is, so it also pushes the end effector. "nullspace" (the default)
            puts the end-effector task first where the redundancy allows it and the floor
            first where it does not: the avoidance torques go through the null space of Je,
            (I - Je^T Je^+T) Jc^T Fc with the damped pseudo-inverse Je^+ (a kinematic
            projector: the law reads no inertia, so it is not dynamically consistent and a
            little leaks; the tracking loop takes that up), and the clearance floor
            (:class:`ClearanceFloor`) is released from the projection pair by pair, where
            the measure falls past the middle of its margin or approaches faster than
            allowed (:meth:`pair_yield`): then the end effector gives way.
        j_min: the threshold J_min of eq. 26, in the metric's unit.
        margin: the stated floor: the measure may fall to (1 - margin) J_min and no lower.
            The law holds it at the ``wall``, (1 - 3/4 margin) J_min; the last quarter is the
            allowance for a damper's overshoot.
        regularisation: lambda (m) of the damped pseudo-inverse.
        floor_time: tau (s): below ``influence`` the measure may fall no faster than
            (v - wall) / tau, and is pushed back ten times faster below the wall.
    """

    law: str
    j_min: float
    margin: float
    regularisation: float
    floor_time: float = 0.05
    HOLD: ClassVar[float] = 0.05  # s, see pair_yield

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise InputError(f"law: must be one of {', '.join(LAWS)}, got {self.law!r}")
        if is_symbolic(self.j_min):  # a parameter (planner.parameters): checked as a number
            return
        if not self.j_min > 0:
            raise InputError(f"j_min: must be positive, got {self.j_min}")
        if not 0 < self.margin < 1:
            raise InputError(f"margin: must be in (0, 1), got {self.margin}")

    @property
    def floor(self) -> float:
        """(1 - margin) J_min: the lowest value the measure may take (the stated floor)."""
        return (1.0 - self.margin) * self.j_min

    @property
    def wall(self) -> float:
        """(1 - 3/4 margin) J_min: where the clearance floor holds the measure."""
        return (1.0 - 0.75 * self.margin) * self.j_min

    @property
    def influence(self) -> float:
        """2 J_min: where the clearance floor starts to watch a pair's approach."""
        return 2.0 * self.j_min

    @property
    def self_motion_influence(self) -> float:
        """12 J_min: where the self-motion starts to brake a pair's approach."""
        return self.REACH * self.j_min

    REACH: ClassVar[float] = 12.0

    @property
    def reach(self) -> float:
        """12 J_min, the self-motion's influence: the farthest any task reads a pair (the
        channels act below J_min, the floor and the posture's release below 2 J_min). A pair
        whose measure is beyond it adds nothing to the torque, so a spatial arm's pairs known
        to be that far are not solved (:class:`ClearanceEvaluator`'s ``reach``)."""
        return self.self_motion_influence

    @property
    def contact(self) -> float:
        """Below this value a pair is in contact: its LP's dual is degenerate (a face of
        optimal w, J = 0), so the direction it returns is not used; the pair's last is."""
        return 1e-9 * self.j_min

    @property
    def lead(self) -> float:
        """tau / 10 (s): how far ahead the depth part of a pair's yield weight reads the
        measure (:meth:`pair_yield`); the floor's time constant below the wall."""
        return 0.1 * self.floor_time

    def yield_weight(self, value):
        """sigma from the depth: 0 down to the middle of the margin, 1 at the wall (C1)."""
        return _unit_step(((self.j_min - value) / (self.j_min - self.wall) - 0.5) / 0.5)

    def allowed_speed(self, value, slope):
        """r (m/s): how fast a pair's critical point may approach (negative: must retreat).

        dv/dt >= -(v - wall) / tau above the wall and -(v - wall) / (tau / 10) below it, with
        dv/dt = |dv/dx| s (``slope`` per m, s the point's speed away from the obstacle)."""
        tau = self.floor_time
        rate = ca.if_else(value >= self.wall, tau, 0.1 * tau)
        return (value - self.wall) / (ca.fmax(slope, 1e-12) * rate)

    def pair_yield(self, value, slope, speed, held, dt):
        """(sigma_p, held'): the depth's yield weight, or more where the point approaches
        faster than allowed (``speed`` away from the obstacle, m/s), by as much as the speed
        allowed at J_min: then the floor is released from the projection, for the null space
        is not stopping the point. That second part is held (``held``, a state of the task
        that uses it): it rises at once and decays with time constant ``HOLD`` s, because a
        weight that followed the speed from sample to sample switched the projection on and
        off at 1 kHz, a limit cycle that grew to 10^4 N m on a light last link (measured).

        The depth part reads the measure ``lead`` s ahead, v + lead |dv/dx| s: the relief
        (:meth:`relieve`) takes sigma_p of the tracking's push out, so a weight of the depth
        alone makes it a spring in v as stiff as the push is large (~110 N m per mm of J on a
        UR5 pushing 250 N m; it rang at 36 Hz, std 37 N m, measured), and reading ahead adds
        the damper, lead times that stiffness (std 6.5 N m).
        """
        allowed = self.allowed_speed(value, slope)
        reference = (self.j_min - self.wall) / (ca.fmax(slope, 1e-12) * self.floor_time)
        rate = _unit_step((-speed - allowed) / reference)
        decayed = held * ca.exp(-dt / self.HOLD)
        held = ca.fmax(rate, ca.if_else(decayed > 0.01, decayed, 0.0))  # ends, not fades
        depth = self.yield_weight(value + self.lead * ca.fmax(slope, 0.0) * speed)
        return ca.fmax(depth, held), held

    def relieve(self, s: LawSymbols, torque, pairs: Sequence[PairSpec], held):
        """(``torque`` less, for each pair p giving way, sigma_p times its push inwards;
        the pairs' next held yield weights, see :meth:`pair_yield`).

        With a_p = n_p^T Jc_p the pair's row, the torque's generalised force on the pair's
        coordinate is F_p = a_p T / (a_p a_p^T); where it is negative (towards the obstacle)
        sigma_p a_p^T F_p is removed, pair after pair. Kinematic, like :meth:`route`.
        """
        lam2 = self.regularisation**2
        held_next = []
        for p, spec in enumerate(pairs):
            value, d = s.values[p], s.directions[p, :].T
            valid = ca.logic_and(ca.logic_and(ca.norm_2(d) > 0, value > self.contact),
                                 s.located[p] > 0)
            if s.pairs:  # where valid, the shared geometry's row is the LP point's
                row, speed = s.pairs[p].row, s.pairs[p].speed
            else:
                other = s.others[p, :].T if s.others is not None else None
                row, speed = pair_row(s, spec, s.points[p, :].T, other, d)  # a_p^T (n, 1)
            sigma, kept = self.pair_yield(value, s.slopes[p], speed, held[p], s.dt)
            sigma = ca.if_else(valid, sigma, 0.0)
            held_next.append(ca.if_else(valid, kept, held[p]))
            push = ca.dot(row, torque) / (ca.dot(row, row) + lam2)
            torque = torque - sigma * ca.fmin(push, 0.0) * row
        return torque, held_next

    def route(self, s: LawSymbols, torques: Sequence, sigmas: Sequence):
        """The joint torque of per-pair avoidance torques t_p = Jc_p^T n_p F_p (n, 1 each).

        paper: sum t_p (eq. 12). nullspace: sum t_p - Je^T K sum (1 - sigma_p) t_p, i.e. each
        t_p projected into the null space of Je as far as its pair's sigma_p allows.
        """
        n = s.q.shape[0]
        total = sum(torques, ca.SX.zeros(n, 1))
        if self.law == "paper" or not torques:
            return total
        kept = sum(((1.0 - sg) * t for sg, t in zip(sigmas, torques, strict=True)),
                   ca.SX.zeros(n, 1))
        k = damped_pseudo_inverse_rows(s.jacobian, self.regularisation)
        return total - s.jacobian.T @ (k @ kept)


@dataclass(frozen=True)
class _Pair:
    """One pair's geometry at a sample, as the avoidance tasks read it (world frame, SI)."""

    value: ca.SX  # the measure
    direction: ca.SX  # (p, 1) unit n, away from the obstacle
    row: ca.SX  # (n, 1) a^T = Jc^T n: the critical point's Jacobian along n
    speed: ca.SX  # n . (Jc qd - v_obstacle), m/s away from the obstacle (eq. 29: -de_c)
    slope: ca.SX  # |dv/dx| along n, the measure's units per m
    kept: list  # what to remember for the next sample (``_PairTask.memory`` numbers)


def _memory_size(dim: int) -> int:
    """Numbers a pair remembers (``_pair``): its last direction (p), critical point(s) and
    slope. Planar: the point's fraction along its link and offset across it (2); spatial: the
    point in its body's joint frame (3) and, for a self pair, the other body's (3)."""
    return dim + 3 if dim == 2 else 2 * dim + 4


def _frame(s: LawSymbols, joint: int):
    """(R, o) of a spatial arm's joint frame (world from frame); the world for -1."""
    if joint < 0:
        return ca.DM.eye(3), ca.DM.zeros(3, 1)
    return s.frames[:, 4 * joint : 4 * joint + 3], s.frames[:, 4 * joint + 3]


def _pair(s: LawSymbols, policy: AvoidancePolicy, p: int, spec: PairSpec, memory) -> _Pair:
    """Pair p's critical point, direction n, Jacobian row and speed.

    Clear of contact they are the LP's. In contact (J = 0) the LP's optimum is a whole face
    (every point of the overlap is a critical point, every w of a cone a direction), so which
    one a solver returns depends on rounding and on its warm start, and two engines would
    part there: the pair then keeps its last direction, slope and critical point(s), held in
    the body's frame (``memory``, :func:`_memory_size`: direction; in the plane the point's
    fraction along the link axis and its offset across it, in space its coordinates in the
    body's joint frame and, for a self pair, the other body's point's in its own; then the
    slope). With no memory, the direction points from the obstacle's centroid (a self pair:
    from the other body's critical point).
    """
    dim = s.points.shape[1]
    mem_dir, mem_slope = memory[:dim], memory[_memory_size(dim) - 1]
    lp_point = s.points[p, :].T
    lp_other = s.others[p, :].T if s.others is not None else lp_point
    clear = ca.logic_and(s.values[p] > policy.contact, s.located[p] > 0)
    has_mem = ca.norm_2(mem_dir) > 0
    use_lp = ca.logic_or(clear, ca.logic_not(has_mem))
    d = s.directions[p, :].T
    has_d = ca.logic_and(ca.norm_2(d) > 0, clear)
    if dim == 2:
        link = spec.joint
        alpha, offset = memory[dim], memory[dim + 1]
        start, end = s.joints[link, :].T, s.joints[link + 1, :].T
        axis = end - start
        length2 = ca.fmax(ca.dot(axis, axis), 1e-30)
        across = ca.vertcat(-axis[1], axis[0]) / ca.sqrt(length2)
        x_c = ca.if_else(use_lp, lp_point, start + alpha * axis + offset * across)
        x_b = lp_other
        rel = lp_point - start
        kept_point = [ca.if_else(has_d, ca.dot(rel, axis) / length2, alpha),
                      ca.if_else(has_d, ca.dot(rel, across), offset)]
    else:
        rot, org = _frame(s, spec.joint)
        mem_a = memory[dim : 2 * dim]
        x_c = ca.if_else(use_lp, lp_point, rot @ mem_a + org)
        kept_point = list(ca.vertsplit(ca.if_else(has_d, rot.T @ (lp_point - org), mem_a)))
        mem_b = memory[2 * dim : 3 * dim]
        if spec.own:
            rot_b, org_b = _frame(s, spec.other_joint)
            x_b = ca.if_else(use_lp, lp_other, rot_b @ mem_b + org_b)
            kept_point += list(ca.vertsplit(ca.if_else(has_d, rot_b.T @ (lp_other - org_b),
                                                       mem_b)))
        else:
            x_b = lp_other
            kept_point += [mem_b[k] for k in range(dim)]
    if spec.own:
        away = x_c - x_b
    else:
        away = x_c - (column(spec.centroid) + s.t * column(spec.velocity))
    away = away / ca.fmax(ca.norm_2(away), 1e-12)
    n_dir = ca.if_else(has_d, d, ca.if_else(has_mem, mem_dir, away))
    kept_dir = ca.if_else(has_d, d, mem_dir)
    slope = ca.if_else(has_d, s.slopes[p], mem_slope)
    kept = [kept_dir[k] for k in range(dim)] + kept_point + [slope]
    row, speed = pair_row(s, spec, x_c, x_b, n_dir)
    return _Pair(s.values[p], n_dir, row, speed, slope, kept)


class _PairTask:
    """Shared set-up of the tasks that act per pair (:class:`PairSpec`, the law's order)."""

    def __init__(self, pairs: Sequence[PairSpec], policy: AvoidancePolicy, gains: Gains,
                 dim: int = 2) -> None:
        self.specs, self.policy, self.gains, self.dim = list(pairs), policy, gains, dim
        self.n = None
        self.j_min = policy.j_min
        self.memory = _memory_size(dim)  # per pair: direction, critical point(s), slope

    @property
    def pairs(self) -> int:
        return len(self.specs)

    def _pairs(self, s: LawSymbols):
        """(pair index, its PairSpec, its geometry :class:`_Pair`) of every pair."""
        if len(s.pairs) != len(self.specs):
            raise PlannerError(f"{self.name}: the law needs a PairGeometry of its "
                               f"{len(self.specs)} pairs before the tasks that act per pair")
        yield from zip(range(len(self.specs)), self.specs, s.pairs, strict=True)


class PairGeometry(_PairTask):
    """Every pair's geometry at the sample (:func:`_pair`: critical point, direction n, row
    a^T = Jc^T n, speed away), computed once for all the tasks that act per pair, and the
    memory each pair keeps for contact (its last direction, critical point(s) and slope).

    No torque: :func:`control_law` calls :meth:`prepare` before any task's term, so the
    avoidance channels, the self-motion clearance, the clearance floor and the tracking
    task's relief read one geometry (each used to compute its own from its own copy of the
    same memory: a third of the Panda law's instructions). States per pair: the memory.
    """

    name = "pair geometry"

    def initial_state(self) -> FloatArray:
        return np.zeros(self.memory * self.pairs)

    def prepare(self, s: LawSymbols, state: ca.SX) -> LawSymbols:
        """``s`` with every pair's geometry (``pairs``), from this task's states."""
        dim = self.memory
        pairs = tuple(_pair(s, self.policy, p, spec, state[dim * p : dim * (p + 1)])
                      for p, spec in enumerate(self.specs))
        return replace(s, pairs=pairs)

    def term(self, s: LawSymbols, state: ca.SX) -> TaskTerm:
        kept = [k for _, _, pair in self._pairs(s) for k in pair.kept]
        return TaskTerm(ca.SX.zeros(s.q.shape[0], 1), ca.vertcat(*kept))


class AvoidanceChannels(_PairTask):
    """One avoidance channel per link-obstacle pair, active while J_ij < J_min (eq. 26-30).

    Each channel's force F_c = d + Kp e_c + Kv de_c (eq. 30) pushes its critical point along
    n, away from the obstacle, towards J_min; ``policy`` says how its torque Jc^T n F_c
    reaches the joints: summed as it is (eq. 12) or, under the "nullspace" law, through the
    null space of Je only (the channel asks for J_min, softly; what the end effector gives
    way to is the floor). States per pair: (f, Kp, Kv) of its adaptive law. The pairs'
    geometry is :class:`PairGeometry`'s.
    """

    name = "avoidance"

    def __init__(self, pairs: Sequence[PairSpec], policy: AvoidancePolicy, band: float,
                 gains: Gains, dim: int = 2) -> None:
        if not is_symbolic(band) and not 0 < band <= 1:
            raise InputError(f"band: must be in (0, 1], got {band}")
        super().__init__(pairs, policy, gains, dim)
        self.band = band

    def initial_state(self) -> FloatArray:
        g = self.gains
        return np.tile([0.0, g.kp_c, g.kv_c], self.pairs)

    def term(self, s: LawSymbols, state: ca.SX) -> TaskTerm:
        g, pol, width = self.gains, self.policy, 3
        leak = ca.exp(-s.dt / g.leak)
        nxt, forces, active, torques, held = [], [], [], [], []
        for p, _, pair in self._pairs(s):
            st = [state[width * p + k] for k in range(width)]
            w = smoothstep_weight(pair.value, self.j_min, self.band)
            on = ca.logic_and(w > 0, s.located[p] > 0)
            e = (self.j_min - pair.value) / self.j_min * g.length
            law, adapted = adaptive_update(  # eq. 29-30, de_c = -n . (Jc qd - v_obstacle)
                st[:3] + [0.0], e, -pair.speed, 0.0, w, s.dt, kp0=g.kp_c, kv0=g.kv_c, kj0=0.0,
                kj_max=0.0, wp=g.wp, d1=g.d1_c, a1=0.0, b1=0.0, g1=0.0)
            force = ca.if_else(on, ca.fmax(0.0, w * law), 0.0)
            torques.append(pair.row * force)
            decayed = (st[0] * leak, g.kp_c + (st[1] - g.kp_c) * leak,
                       g.kv_c + (st[2] - g.kv_c) * leak)
            nxt += [ca.if_else(on, a, b) for a, b in zip(adapted[:3], decayed, strict=True)]
            held += [ca.if_else(on, a, b) for a, b in zip(st[:3], decayed, strict=True)]
            forces.append(force)
            active.append(ca.if_else(on, 1.0, 0.0))
        on_any = ca.mmax(ca.vertcat(*active)) if active else ca.DM(0.0)
        outputs = {"avoidance_forces": ca.vertcat(*forces), "active": ca.sum1(ca.vertcat(*active))}
        if pol.law == "paper":  # eq. 12: an active channel's whole force reaches the end effector
            outputs["yielding"] = on_any
        return TaskTerm(pol.route(s, torques, [0.0] * len(torques)), ca.vertcat(*nxt), outputs,
                        ca.vertcat(*held))


class SelfMotionClearance(_PairTask):
    """The homogeneous solution used for clearance (section 3.3, step 4): a velocity damper
    on each pair's approach, acting through the null space of Je only ("nullspace" law).

    Within ``policy.self_motion_influence`` (12 J_min; the weight rises smoothly from 0 there
    to 1 at J_min) the self-motion brakes every approach: where a pair's critical point
    approaches at speed E = -s > 0 (m/s), the torque is K_n E N a^T / (rho + eps^2), with
    N = I - Je^T K the null-space projector, a = n^T Jc the pair's row and rho = a N a^T /
    a a^T (0..1) how much of it the null space reaches. A gentle brake (K_n = 3% of the
    tracking damping) that starts far away, so that the redundancy has time to turn the links
    aside. Dividing by
    rho makes the push along a (kinematically) K_n E wherever the null space reaches the point
    at all, rather than weak where it reaches it through a long lever; eps = 0.1 bounds that
    gain at 100. No end-effector force (up to the projector's leak); it cannot make the end
    effector give way, so it never holds a floor: :class:`ClearanceFloor` does. The pairs'
    geometry is :class:`PairGeometry`'s.

    With ``joints`` = n (a spatial arm's default, ``[control] clearance_smoothing``) the
    torque goes through a first-order low-pass of time constant ``gains.kn_time`` (the
    smoothing times the tracking time constant 1 / w), its n states the filtered torque:
    every basis change of a pair's LP moves its critical point to other vertices, so a, N a^T
    and rho jump, and with them this brake's torque (on the Panda under the shelf, 324 jumps
    over 0.1 N m on panda_joint5, up to 5.4 N m of its 12 N m effort: the wrist's chatter).
    Filtered at 1 / w (16.7 ms at 60 rad/s; nothing this gentle brake does is faster than
    the tracking loop) the largest is 0.27 N m and the sample-to-sample alternation of the
    wrist torques 20-55x smaller. A planar arm's brake is not filtered by default (its jumps
    are under 0.12 N m on Fig. 3 and 4, and the paper's figures stay as they are). Without
    ``joints``, no states.
    """

    name = "self-motion clearance"
    EPS = 0.1

    def __init__(self, pairs: Sequence[PairSpec], policy: AvoidancePolicy, gains: Gains,
                 dim: int = 2, joints: int = 0) -> None:
        super().__init__(pairs, policy, gains, dim)
        self.joints = joints

    def initial_state(self) -> FloatArray:
        return np.zeros(self.joints)

    def term(self, s: LawSymbols, state: ca.SX) -> TaskTerm:
        g, pol = self.gains, self.policy
        k = damped_pseudo_inverse_rows(s.jacobian, pol.regularisation)
        torque = ca.SX.zeros(s.q.shape[0], 1)
        for p, _, pair in self._pairs(s):
            excess = ca.fmin(ca.fmax(-pair.speed, 0.0), g.floor_speed)
            # From 0 at 12 J_min to 1 at J_min: weak far away, where a tie moves the critical
            # point along a link (the l1 LP has them on links at 45 degrees) and would chatter.
            w = smoothstep_weight(pair.value, pol.self_motion_influence, 11.0 / 12.0)
            on = ca.logic_and(w > 0, s.located[p] > 0)
            reach = pair.row - s.jacobian.T @ (k @ pair.row)  # N a^T
            rho = ca.dot(pair.row, reach) / ca.fmax(ca.dot(pair.row, pair.row), 1e-30)
            push = g.kn * excess / (rho + self.EPS**2)
            torque += ca.if_else(on, w * push, 0.0) * reach
        if not self.joints:
            return TaskTerm(torque, ca.SX(0, 1))
        filtered = state + s.dt / (s.dt + g.kn_time) * (torque - state)
        return TaskTerm(filtered, filtered)


class ClearanceFloor(_PairTask):
    """The stated floor of every pair's measure: a velocity damper (a limit, not in the paper).

    Faverjon-Tournassoud's and NEO's velocity damper in the measure's own rate: below
    ``policy.influence`` (2 J_min) the measure v of a pair may fall no faster than

        dv/dt >= -(v - wall) / tau,        wall = (1 - 3/4 margin) J_min,

    so that, held exactly, v approaches the wall exponentially and never crosses it; below
    the wall it must rise, ten times faster. With dv/dt = |dv/dx| s, s the critical point's
    speed away from the obstacle (the same n and Jc as the channel), the allowed speed is
    r = (v - wall) / (|dv/dx| tau) (:meth:`AvoidancePolicy.allowed_speed`) and the force along
    n is F_b = K_b E + f_b for an excess E = clip(-r - s, 0, s_max), with f_b its integral
    (rate 3 w K_b E; it leaks back once E = 0), which brakes an inertia the law does not know.
    Torque, not velocity, control: the measure overshoots the wall by the damper's settling;
    the last quarter of the margin is kept for that, and the tests measure how much is used.

    Its torque goes through the null space while the pair's yield weight sigma_p is 0 and
    reaches the end effector as sigma_p rises to 1 (:meth:`AvoidancePolicy.pair_yield`):
    where the redundancy cannot hold the floor, the end effector gives way. ``yielding``
    reports the largest sigma_p of a pair the floor pushes. States per pair: f_b and the
    held part of sigma_p (the pairs' geometry is :class:`PairGeometry`'s).
    """

    name = "clearance floor"
    safety: ClassVar[bool] = True  # JointSpeedLimits does not clip it

    def initial_state(self) -> FloatArray:
        return np.zeros(2 * self.pairs)

    def term(self, s: LawSymbols, state: ca.SX) -> TaskTerm:
        g, pol, width = self.gains, self.policy, 2
        leak = ca.exp(-s.dt / g.leak)
        nxt, torques, sigmas, forces, yields, kept = [], [], [], [], [], []
        for p, _, pair in self._pairs(s):
            integral = state[width * p]
            allowed = pol.allowed_speed(pair.value, pair.slope)
            excess = ca.fmin(ca.fmax(-allowed - pair.speed, 0.0), g.floor_speed)
            w = smoothstep_weight(pair.value, pol.influence, 0.25)
            on = ca.logic_and(w > 0, s.located[p] > 0)
            grown = integral + s.dt * g.floor_integral * g.kb * excess
            force = ca.if_else(on, w * (g.kb * excess + integral), 0.0)
            sigma, held = pol.pair_yield(pair.value, pair.slope, pair.speed,
                                         state[width * p + 1], s.dt)
            torques.append(pair.row * force)
            sigmas.append(sigma)
            yields.append(ca.if_else(force > 0, sigma, 0.0))
            forces.append(force)
            nxt += [ca.if_else(ca.logic_and(on, excess > 0), grown, integral * leak), held]
            kept += [ca.if_else(ca.logic_and(on, excess > 0), integral, integral * leak), held]
        return TaskTerm(pol.route(s, torques, sigmas), ca.vertcat(*nxt),
                        {"floor_forces": ca.vertcat(*forces),
                         "yielding": ca.mmax(ca.vertcat(*yields)) if yields else ca.DM(0.0)},
                        ca.vertcat(*kept))


class JointLimitChannels:
    """One channel per joint with position limits, in the spirit of eq. 26-30 (a limit, not in
    the paper; Seraji's configuration control treats joint limits as extra task coordinates).

    Joint j's measure is its distance to the nearer URDF limit, v_j = min(q_j - lower_j,
    upper_j - q_j) (rad). Below ``threshold`` theta the channel pushes the joint away from
    that limit with a torque on joint j alone (Jc = e_j^T): eq. 30's structure on
    e = theta - v_j and de = -s_j qd_j (s_j = +1 away from the lower limit, -1 from the upper),
    F_j = w (K e + D de), never pulling (F_j >= 0), faded in by the smoothstep weight w over
    the last ``band`` of theta as the obstacle channels are. Gains in joint space on a typical
    link's inertia m l^2 at the tracking bandwidth w_t: K = avoidance_gain m l^2 w_t^2,
    D = avoidance_damping 2 m l^2 w_t (the posture task's scale; a Cartesian damper on a lever
    was measured unstable on the Panda's 0.007 kg m^2 last joint). ``stiffness`` and
    ``damping`` are one K and D or one per joint: capped per joint as every joint-space term
    is (:meth:`Gains.for_arm`; uncapped, D dt / I is 18 and K dt^2 / I 1.1 on the xArm7's
    last joint: near its limit it oscillated at 13 rad/s RMS). Not projected: a joint at its limit
    must stop whatever the end effector wants. No states.
    """

    name = "joint limits"
    safety: ClassVar[bool] = True  # JointSpeedLimits does not clip it

    def __init__(self, lower: FloatArray, upper: FloatArray, threshold: float, band: float,
                 stiffness: float, damping: float) -> None:
        if not is_symbolic(threshold) and not threshold > 0:
            raise InputError(f"threshold: must be positive, got {threshold}")
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        self.joints = [j for j in range(lower.size)
                       if np.isfinite(lower[j]) and np.isfinite(upper[j])]
        self.lower, self.upper, self.threshold, self.band = lower, upper, threshold, band
        self.stiffness, self.damping = stiffness, damping

    def initial_state(self) -> FloatArray:
        return np.zeros(0)

    def weights(self, s: LawSymbols) -> list:
        """(joint, side, weight) of every limited joint: side +1 away from the lower limit,
        -1 from the upper; the weight from 0 at the threshold to 1 at (1 - band) of it. The
        tracking task reads them to give way (:class:`TrackingTask`)."""
        out = []
        for j in self.joints:
            low, high = s.q[j] - self.lower[j], self.upper[j] - s.q[j]
            side = ca.if_else(low <= high, 1.0, -1.0)
            out.append((j, side, smoothstep_weight(ca.fmin(low, high), self.threshold,
                                                    self.band)))
        return out

    def term(self, s: LawSymbols, state: ca.SX) -> TaskTerm:
        n = s.q.shape[0]
        torque, active = ca.SX.zeros(n, 1), []
        for j in self.joints:
            low, high = s.q[j] - self.lower[j], self.upper[j] - s.q[j]
            side = ca.if_else(low <= high, 1.0, -1.0)
            value = ca.fmin(low, high)
            w = smoothstep_weight(value, self.threshold, self.band)
            force = ca.fmax(0.0, w * (_entry(self.stiffness, j) * (self.threshold - value)
                                      - _entry(self.damping, j) * side * s.qd[j]))
            torque[j] = side * force
            active.append(ca.if_else(w > 0, 1.0, 0.0))
        return TaskTerm(torque, ca.SX(0, 1),
                        {"joint_channels": ca.sum1(ca.vertcat(*active)) if active
                         else ca.DM(0.0)})


class JointSpeedLimits:
    """A velocity limit per joint (a limit, not in the paper), in two parts, on joint j alone:

    * a clip: of the torque the other tasks put on joint j along its motion (sign(qd_j) T_j
      > 0), min(that, 2 b_j (|qd_j| - 0.8 vmax_j)) is taken away above ``CLIP_FROM`` (0.8)
      of joint j's limit vmax_j (the URDF's); a torque that brakes the joint is never
      touched. The clearance floor's and the joint-limit channels' torques are not clipped
      (the tasks marked ``safety``): touching an obstacle or leaving a position limit is a
      failure, a speed excursion is not (the summary reports it), so where they and the
      limit disagree they win;
    * a brake: above ``FRACTION`` (0.9) of vmax_j, the torque -b_j (|qd_j| - 0.9 vmax_j)
      sign(qd_j).

    Nothing below 0.8 vmax_j. :func:`control_law` calls :meth:`limit` with the other tasks'
    summed torque; the core still only sums (this term's torque is the brake less the clip).

    b_j is the most a sampled damper may put on joint j, ``damping`` (:attr:`Gains.damping_cap`:
    DAMPING_BOUND I_j / dt, I_j the joint's least inertia), so an excess decays with a time
    constant of 1 / DAMPING_BOUND = 2 samples. The clip takes more away the faster the joint
    turns, so it is a damper too, and its slope is bounded the same way: 2 b_j = I_j / dt, the
    gain at which a sampled damper stops the joint in one sample. Measured: a clip that took
    the whole push away over the last tenth below 0.9 vmax was the strongest (12 of 24 random
    Panda scenes over a limit instead of 19) but chattered at the control rate on the Kinova's
    light wrist (87% of joint 5's torque power above 250 Hz); with the slope 3 b_j, 24-33% of
    the samples changed the torque's slope; with 2 b_j neither, and 14 of 24 random scenes
    pass a limit (with the self-motion brake's filter), by less: 1.02-1.60x, but 3.0x and
    4.0x on the two that saturate longest and 12x on seed 0, which is lost in saturation (the
    brake alone: 19 of 24, 1.007-8.9x; seeds 1-23 are collision-free and inside their limits
    either way). What is left
    (replayed per task): the floor's pushes, which the clip leaves alone (seed 17: 18 N m on
    panda_joint3 along its motion at 1.3x), pushes that grow faster than the clip's slope and
    the joints' coupling (seed 19: the clip takes 19 of the posture's 22 N m on panda_joint5,
    which still turns at 1.24x: the law reads no inertia), and saturation. Not projected,
    like the joint-limit channels. No states.

    The law's other terms know positions, not speeds: giving way and self-motion can swing a
    joint faster than its actuator allows (the bundled panda-crossing reached 2.29 rad/s on
    panda_joint1, whose limit is 2.175, before the brake; a random scene 9 rad/s on
    panda_joint2, which then ran 0.20 rad past its position limit). The posture's spring, once
    the avoidance lets go, meets the whole error the avoidance made (7.6 N m on panda_joint7,
    I = 0.0067 kg m^2: more than the brake's few N m near the limit): that is what the clip
    takes away.
    """

    name = "joint speed limits"
    FRACTION: ClassVar[float] = 0.9
    CLIP_FROM: ClassVar[float] = 0.8
    CLIP_GAIN: ClassVar[float] = 2.0

    def __init__(self, velocity: FloatArray, damping) -> None:
        velocity = self.checked(velocity)
        self.joints = [j for j in range(velocity.size) if np.isfinite(velocity[j])]
        self.threshold = self.FRACTION * velocity
        self.clip_from = self.CLIP_FROM * velocity
        self.damping = damping

    @staticmethod
    def checked(velocity) -> FloatArray:
        """``velocity`` as positive joint speeds (rad/s, inf where none), or InputError
        naming ``speed_limits``."""
        velocity = np.asarray(velocity, float)
        if velocity.ndim != 1 or np.isnan(velocity).any() or not np.all(velocity > 0):
            raise InputError(f"speed_limits: must be positive joint speeds (rad/s, inf where "
                             f"none), got {velocity!r}")
        return velocity

    def initial_state(self) -> FloatArray:
        return np.zeros(0)

    def limit(self, s: LawSymbols, state: ca.SX, others) -> TaskTerm:
        """The brake, less the clipped part of ``others`` (n, 1): the torque of the tasks the
        limit may clip, summed. (A limit has this instead of a task's ``term``.)"""
        torque = ca.SX.zeros(s.q.shape[0], 1)
        for j in self.joints:
            speed, sign, b = ca.fabs(s.qd[j]), ca.sign(s.qd[j]), _entry(self.damping, j)
            excess = ca.fmax(speed - float(self.threshold[j]), 0.0)
            ahead = ca.fmax(sign * others[j], 0.0)
            clip = ca.fmin(ahead, self.CLIP_GAIN * b * ca.fmax(speed - float(self.clip_from[j]),
                                                               0.0))
            torque[j] = -sign * (b * excess + clip)
        return TaskTerm(torque, ca.SX(0, 1))


def _entry(value, j: int):
    """Joint j's entry of a per-joint gain, or the gain itself if it is one for all joints."""
    many = value.numel() > 1 if is_symbolic(value) else np.ndim(value) > 0
    return value[j] if many else value


# --------------------------------------------------------------------------- the law


LAW_INPUTS = ["q", "qd", "t", "dt", "state", "values", "points", "directions", "located",
              "slopes", "others", "scene"]


def control_law(arm, tasks: Sequence, pairs: int, task_space: TaskSpace | None = None,
                scene: ca.SX | None = None, effort: FloatArray | None = None) -> ca.Function:
    """The whole law of eq. 12 as one Function: every task's torque, summed.

    Inputs: q (n), qd (n), t, dt, state (all tasks' states, concatenated), and the clearance of
    ``pairs`` pairs (:class:`PairSpec`): values (pairs), points (pairs x p), directions (pairs
    x p), located (pairs), slopes (pairs), others (pairs x p: the other side's critical
    points); p = 2 or 3, the arm's dimension. Outputs: tau (n), state_next, desired (p),
    active (1), avoidance_forces (pairs), yielding (1: how far the avoidance may move the end
    effector now, 0 to 1, see :class:`AvoidancePolicy`), joint_channels (1: active joint-limit
    channels), and one torque output per task that acts (``torque_<name>``; not for one that
    only prepares shared symbols, :class:`PairGeometry`). ``task_space`` gives the
    tracked coordinates (default: the end-effector position). ``scene``: the symbols of the
    scene's numbers the tasks were built on (:class:`planner.parameters.SceneParameters`),
    the last input; tasks built on numbers need none (an empty input).

    ``effort`` (n,) N m, inf where none: the torques the plant clips at. While the command
    exceeds one, every task's integrators hold (anti-windup: each task's ``held_state``),
    since what they would integrate is the saturation, not an error of the arm's; the torque
    itself is not changed. Of the first 12 random Panda scenes of ``tests/scenes.py`` the
    two that saturated for long went from a 84 mm and a 16 mm collision (the floor's integral
    at 5994 N m on a 87 N m joint) to 5.5 mm and none; the runs that never saturate are the
    same to the last bit.
    """
    n = arm.n
    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    t, dt = ca.SX.sym("t"), ca.SX.sym("dt")
    sizes = [task.initial_state().size for task in tasks]
    state = ca.SX.sym("state", sum(sizes))
    f = arm.functions
    joints = f.joint_positions(q).T
    jacobian, task_error = (task_space or TaskSpace()).terms(arm, q)
    dim = joints.shape[1]
    pts, dirs = ca.SX.sym("points", pairs, dim), ca.SX.sym("directions", pairs, dim)
    values, located = ca.SX.sym("values", pairs), ca.SX.sym("located", pairs)
    slopes = ca.SX.sym("slopes", pairs)
    others = ca.SX.sym("others", pairs, dim)
    frames = arm.joint_frames()(q) if hasattr(arm, "joint_frames") else None
    axes = f.joint_axes(q) if hasattr(f, "joint_axes") else None
    sym = LawSymbols(q, qd, t, dt, joints, jacobian, values, pts, dirs, located, slopes, axes,
                     task_error, others, frames)
    offsets = np.cumsum([0, *sizes]).tolist()
    slices = [state[a:b] for a, b in pairwise(offsets)]
    for task, part in zip(tasks, slices, strict=True):  # shared symbols first (PairGeometry)
        if hasattr(task, "prepare"):
            sym = task.prepare(sym, part)
    # A limit (JointSpeedLimits) reads the torque of the tasks it may clip: all but those
    # marked ``safety``; then the core only sums, the limit's term included.
    terms = [None if hasattr(task, "limit") else task.term(sym, part)
             for task, part in zip(tasks, slices, strict=True)]
    clippable = sum((term.torque for task, term in zip(tasks, terms, strict=True)
                     if term is not None and not getattr(task, "safety", False)),
                    ca.SX.zeros(n))
    terms = [task.limit(sym, part, clippable) if term is None else term
             for task, part, term in zip(tasks, slices, terms, strict=True)]
    extra = {"desired": ca.DM.zeros(dim), "active": ca.DM(0.0),
             "avoidance_forces": ca.DM.zeros(pairs), "yielding": ca.DM(0.0),
             "joint_channels": ca.DM(0.0)}
    for term in terms:
        extra.update({k: v for k, v in term.outputs.items() if k in extra})
    tau = sum((term.torque for term in terms), ca.SX.zeros(n))
    next_states = [term.next_state for term in terms]
    limited = [] if effort is None else [j for j in range(n) if np.isfinite(effort[j])]
    if limited:
        over = ca.vertcat(*[ca.fabs(tau[j]) - float(effort[j]) for j in limited])
        saturated = ca.mmax(over) > 0
        next_states = [ca.if_else(saturated, term.held_state, term.next_state)
                       if term.held_state is not None else term.next_state for term in terms]
    acting = [(t, term) for t, term in zip(tasks, terms, strict=True)
              if not hasattr(t, "prepare")]  # a task that only prepares symbols has no torque
    names_out = ["tau", "state_next", *extra, *(f"torque_{_slug(t.name)}" for t, _ in acting)]
    outs = [tau, ca.vertcat(*next_states), *extra.values(),
            *(term.torque for _, term in acting)]
    scene = ca.SX(0, 1) if scene is None else scene
    return ca.Function("control_law", [q, qd, t, dt, state, values, pts, dirs, located, slopes,
                                        others, scene], outs, LAW_INPUTS, names_out,
                       {"cse": True})


def _slug(name: str) -> str:
    return name.replace(" ", "_").replace("-", "_")


# --------------------------------------------------------------------------- controller


@dataclass(frozen=True)
class Clearance:
    """Clearance of every body-obstacle pair (B, K) with critical points and directions.

    Bodies are the arm's collision bodies with obstacle pairs (a planar arm: its links; a
    spatial arm: those its joints move, :attr:`ClearanceEvaluator.bodies`). ``own``: the
    spatial arm's self pairs the same way, shape (S, 1), the pair's second body standing for
    the obstacle (``obstacle_points`` on it); None without self pairs.
    """

    values: FloatArray  # in the metric's unit (J dimensionless, or a length in length_unit)
    link_points: FloatArray  # (B, K, p) m
    obstacle_points: FloatArray  # (B, K, p) m
    located: NDArray[np.bool_]
    directions: FloatArray  # (B, K, p) unit vectors along which the link point raises J; 0: none
    slopes: FloatArray  # (B, K) |dJ/dx| along them, measure units per metre
    own: Clearance | None = None

    def flat(self) -> tuple[FloatArray, ...]:
        """(values (P,), link points (P, p), other points (P, p), located (P,), directions
        (P, p), slopes (P,)): the obstacle pairs body-major, then the self pairs, as the law
        takes them."""
        parts = [self] + ([self.own] if self.own is not None else [])
        dim = self.link_points.shape[-1]
        return tuple(np.concatenate([np.reshape(getattr(c, name), (-1, dim) if d else (-1,))
                                     for c in parts])
                     for name, d in (("values", 0), ("link_points", 1), ("obstacle_points", 1),
                                     ("located", 0), ("directions", 1), ("slopes", 0)))


@dataclass(frozen=True)
class ControlOutput:
    """Torque (N m) of one sample, each task's share, and the clearance that decided them."""

    torque: FloatArray
    contributions: dict[str, FloatArray]
    clearance: Clearance | None
    desired: FloatArray  # X_d (m)
    active: int  # number of active avoidance channels
    avoidance_forces: FloatArray  # (n, K) N
    kinematics: Kinematics
    yielding: float = 0.0  # 0..1: how far the avoidance may move the end effector now


class ClearanceEvaluator:
    """Clearance of every body-obstacle pair from body vertices (m) at time t, per metric,
    and of a spatial arm's self pairs.

    ``obstacles``: per obstacle (vertices (k, p), velocity (p,)) in the problem's length unit;
    J is evaluated in that unit (``scale`` metres per unit), as the paper's J depends on it.
    ``bodies``: the indices of the bodies paired with every obstacle (default all ``links``);
    ``self_pairs``: body index pairs (a, b) measured against each other, b as the "obstacle"
    (the same LP: J between two vertex sets).

    ``reach`` (the metric's unit; the l1 metric only): a pair whose J is known to be at least
    ``reach`` is not solved. Known from :func:`axis_bounds`: the LP's dual objective on the
    axis between the two sets' mean vertices, a lower bound of J (~300 flops against the
    re-solve's ~1500). Such a pair reads as that bound, not located, with no direction:
    every task of the law ignores it (:attr:`AvoidancePolicy.reach`), and its LP's basis is
    left as it was (:func:`planner.describing.solve_padded`'s ``skip``), as the fused step
    leaves it (:mod:`planner.rigid_lp`), so that the engines keep the same bases. J is
    therefore exact wherever it is below ``reach``, and a lower bound beyond.
    """

    def __init__(self, obstacles: Sequence[tuple[FloatArray, FloatArray]], metric: str,
                 scale: float, links: int, vertices_per_link: int, *,
                 bodies: Sequence[int] | None = None,
                 self_pairs: Sequence[tuple[int, int]] = (),
                 reach: float | None = None) -> None:
        if metric not in ("describing", "l1", "distance"):
            raise InputError(f"metric: must be describing, l1 or distance, got {metric!r}")
        if reach is not None and metric != "l1":
            raise InputError(f"reach: only the l1 metric's J has the bound it needs, got "
                             f"metric {metric!r}")
        self.metric, self.scale = metric, scale
        self.reach = None if reach is None else float(reach)
        self.bodies = tuple(range(links)) if bodies is None else tuple(bodies)
        self.self_pairs = tuple((int(a), int(b)) for a, b in self_pairs)
        self.v = vertices_per_link
        verts = [np.asarray(v, dtype=float) for v, _ in obstacles]
        self.form = "paper" if metric == "describing" else "l1"
        # A spatial arm's answers are exact LP vertices also where daqp renewed a basis, as
        # the fused step's (planner.rigid_lp) are: the engines then agree to rounding.
        exact = len(verts[0][0]) == 3 if verts else bool(self.self_pairs)
        self.workspace = (DescribingWorkspace(self.form, exact=exact)
                          if metric != "distance" and verts else None)
        self.self_workspace = (DescribingWorkspace(self.form, exact=exact)
                               if metric != "distance" and self.self_pairs else None)
        self.own_sizes = ((vertices_per_link,) * links, (vertices_per_link,) * links)
        if not verts:
            self.base, self.velocity, self.sizes = None, None, ((), ())
            return
        k_max = max(v.shape[0] for v in verts)
        self.base = np.stack([np.vstack([v, np.repeat(v[-1:], k_max - v.shape[0], axis=0)])
                              for v in verts])
        self.velocity = np.array([np.asarray(u, dtype=float) for _, u in obstacles])
        self.sizes = ((vertices_per_link,) * len(self.bodies), tuple(v.shape[0] for v in verts))

    @property
    def pairs(self) -> int:
        """Body-obstacle pairs then self pairs: the law's pair count."""
        k = 0 if self.base is None else self.base.shape[0]
        return len(self.bodies) * k + len(self.self_pairs)

    def obstacles_at(self, t: float) -> FloatArray:
        """Padded obstacle vertices (K, k_max, p) at time t, in the problem's unit."""
        return self.base + t * self.velocity[:, None, :]

    def __call__(self, vertices: FloatArray, t: float) -> Clearance:
        own = self._own(vertices) if self.self_pairs else None
        if self.base is None:
            b, dim = len(self.bodies), vertices.shape[-1]
            return Clearance(np.zeros((b, 0)), np.zeros((b, 0, dim)), np.zeros((b, 0, dim)),
                             np.zeros((b, 0), dtype=bool), np.zeros((b, 0, dim)),
                             np.zeros((b, 0)), own)
        links = vertices[list(self.bodies)] / self.scale
        obstacles = self.obstacles_at(t)
        far = None
        if self.reach is not None:
            b, k = links.shape[0], obstacles.shape[0]
            bound = axis_bounds(np.repeat(links, k, axis=0),
                                np.tile(obstacles, (b, 1, 1))).reshape(b, k)
            far = bound >= self.reach
        if self.metric == "distance":
            from planner.distance import distance_matrix

            m = distance_matrix(list(links), [o[:k] for o, k in zip(obstacles, self.sizes[1],
                                                                     strict=True)])
            located = np.ones(m.values.shape, dtype=bool)
            gradient = m.link_points - m.obstacle_points
        else:
            m = solve_padded(links, obstacles, self.sizes, form=self.form,
                             workspace=self.workspace,
                             skip=None if far is None else far.reshape(-1))
            located, gradient = m.located, m.gradient
        parts = (m.values, m.link_points, m.obstacle_points, located, gradient)
        if far is not None and far.any():
            parts = _beyond_reach(far, bound, *parts)
        return self._clearance(*parts, own)

    def _clearance(self, values, link, other, located, gradient, own=None) -> Clearance:
        norm = np.linalg.norm(gradient, axis=-1, keepdims=True)
        directions = np.where(norm > 0, gradient / np.where(norm > 0, norm, 1.0), 0.0)
        # Per metre of the link point's motion: the LP's sensitivity is per problem unit; D
        # grows at 1 unit per unit along the closest points' direction.
        slopes = (np.ones(values.shape) if self.metric == "distance" else norm[..., 0]
                  ) / self.scale
        return Clearance(values, link * self.scale, other * self.scale, located, directions,
                         slopes, own)

    def _own(self, vertices: FloatArray) -> Clearance:
        """The self pairs: J (or D) between body a and body b, b standing for the obstacle."""
        bodies = vertices / self.scale
        if self.metric == "distance":
            from planner.distance import distance_matrix

            parts = [distance_matrix([bodies[a]], [bodies[b]]) for a, b in self.self_pairs]
            values = np.array([m.values[0, 0] for m in parts])[:, None]
            link = np.stack([m.link_points[0] for m in parts])
            other = np.stack([m.obstacle_points[0] for m in parts])
            located = np.ones(values.shape, dtype=bool)
            gradient = link - other
        else:
            far = None
            if self.reach is not None:
                a, b = np.array(self.self_pairs).T
                bound = axis_bounds(bodies[a], bodies[b])[:, None]
                far = bound >= self.reach
            m = solve_padded(bodies, bodies, self.own_sizes, form=self.form,
                             workspace=self.self_workspace, pairs=self.self_pairs,
                             skip=None if far is None else far.reshape(-1))
            values, link, other, located, gradient = (m.values, m.link_points,
                                                      m.obstacle_points, m.located, m.gradient)
            if far is not None and far.any():
                values, link, other, located, gradient = _beyond_reach(
                    far, bound, values, link, other, located, gradient)
        return self._clearance(values, link, other, located, gradient)


def axis_bounds(links: FloatArray, others: FloatArray) -> FloatArray:
    """(P,) lower bounds of the l1 J of pairs of vertex sets ``links`` (P, s, p) and
    ``others`` (P, k, p), one unit: the LP's dual objective at the feasible w = u / |u|_inf,
    u from the link set's mean vertex to the other's, min_k f_k . w - max_s h_s . w
    (weak duality: the dual maximises it over |w|_inf <= 1). -inf where the means coincide.
    The mean is an affine function of the vertices, so every engine finds the same axis."""
    u = others.mean(axis=1) - links.mean(axis=1)
    size = np.abs(u).max(axis=-1, keepdims=True)
    w = np.divide(u, size, out=np.zeros_like(u), where=size > 0)
    hi = np.einsum("psx,px->ps", links, w).max(axis=-1)
    lo = np.einsum("pkx,px->pk", others, w).min(axis=-1)
    return np.where(size[:, 0] > 0, lo - hi, -np.inf)


def _beyond_reach(far, bound, values, link, other, located, gradient):
    """The pairs ``far`` read as their bound, not located, with no direction."""
    values = np.where(far, bound, values)
    located = located & ~far
    link, other, gradient = (np.where(far[..., None], 0.0, a) for a in (link, other, gradient))
    return values, link, other, located, gradient


class ConfigurationController:
    """The configuration controller with its states: the tracking task (eq. 9), self-motion
    damping, the avoidance channels (eq. 26-30) and, under the "nullspace" law, the
    self-motion clearance and the clearance floor; a spatial arm's posture hold and
    joint-limit channels; the law sums their torques (eq. 12).

    Args:
        arm: a :class:`planner.robots.PlanarArm` or :class:`~planner.robots.SpatialArm`;
            only its kinematic Functions are used.
        path: the desired end-effector path (m).
        gains: resolved gains.
        obstacles: per obstacle (vertices (k, p), velocity (p,)) in the problem's unit.
        metric, j_min, band, law, margin: the clearance measure, its threshold, and how the
            avoidance acts (see :class:`planner.problem.AvoidanceSpec` and
            :class:`AvoidancePolicy`); ``avoid=False`` disables the channels (the clearance
            is still computed, for the record).
        scale: metres per problem length unit.
        functions: optional replacements for the (kinematics, law) Functions, e.g. compiled
            ones (:mod:`planner.compiled`); they must have the same signatures.
        task_space: the tracked coordinates (default the end-effector position).
        posture: the reference pose q_ref (rad) of :class:`PostureTask` (default none).
        self_collision: also pair the arm's bodies with each other
            (``arm.self_collision_pairs``, or ``self_pairs``).
        self_pairs: the self pairs to avoid where ``self_collision`` (default every one of
            ``arm.self_collision_pairs``); :func:`planner.rollout.build_controller` passes
            those its joints can hold at j_min (:mod:`planner.self_pairs`).
        joint_limits: (lower, upper, threshold rad) for :class:`JointLimitChannels`, or None.
        effort: the joints' torque limits (N m, inf where none) for the law's anti-windup
            (:func:`control_law`), or None (no limits);
            :func:`planner.rollout.build_controller` passes a spatial arm's URDF efforts.
            A limit is a number of the actuator, like a joint's range, not a dynamic model.
        speed_limits: the joints' velocity limits (rad/s, inf where none) for
            :class:`JointSpeedLimits`, or None (no brake); ``build_controller`` passes a
            spatial arm's URDF limits with its joint-limit channels.

    Pairs: every body a joint moves (``arm.body_joints`` >= 0: a body fixed to the base has
    Jc = 0 and no channel could move it) against every obstacle, body-major, then the self
    pairs (:class:`PairSpec`).
    """

    def __init__(self, arm, path: LinePath, gains: Gains, *,
                 obstacles: Sequence[tuple[FloatArray, FloatArray]] = (),
                 metric: str = "describing", j_min: float = 0.05, band: float = 0.25,
                 law: str = "nullspace", margin: float = 0.2, avoid: bool = True,
                 scale: float = 1.0,
                 functions: tuple[ca.Function, ca.Function] | None = None,
                 task_space: TaskSpace | None = None, posture: FloatArray | None = None,
                 self_collision: bool = False,
                 joint_limits: tuple[FloatArray, FloatArray, float] | None = None,
                 self_pairs: Sequence[tuple[int, int]] | None = None,
                 effort: FloatArray | None = None,
                 speed_limits: FloatArray | None = None) -> None:
        self.n, self.k = arm.n, len(obstacles)
        self.speed_limits = None
        if speed_limits is not None:
            speeds = np.asarray(speed_limits, float)
            if speeds.shape != (arm.n,):
                raise InputError(f"speed_limits: must be {arm.n} joint speeds (rad/s, inf "
                                 f"where none), got {speed_limits!r}")
            JointSpeedLimits.checked(speeds)
            self.speed_limits = speeds if np.isfinite(speeds).any() else None
        self.effort = np.full(arm.n, np.inf) if effort is None else np.asarray(effort, float)
        if self.effort.shape != (arm.n,) or np.isnan(self.effort).any() \
                or not np.all(self.effort > 0):
            raise InputError(f"effort: must be {arm.n} positive torque limits (N m, inf where "
                             f"none), got {effort!r}")
        self.body_joints = tuple(getattr(arm, "body_joints", range(arm.n)))
        self.paired = tuple(b for b, j in enumerate(self.body_joints) if j >= 0)
        self.bodies = len(self.paired)
        chosen = arm.self_collision_pairs if self_pairs is None else self_pairs
        self.self_pairs = tuple((int(a), int(b)) for a, b in chosen) if self_collision else ()
        self.dim = getattr(arm, "dim", 2)
        self.scale = scale
        self.task_space = task_space or TaskSpace()
        self.policy = AvoidancePolicy(law, j_min, margin, gains.regularisation,
                                      gains.floor_time)
        # A spatial arm's pairs beyond every task's reach are not solved (the planar arm's
        # few pairs are all solved, as the paper's figures were).
        reach = self.policy.reach if metric == "l1" and self.dim == 3 else None
        self.clearance = (ClearanceEvaluator(
            obstacles, metric, scale, len(self.body_joints), arm.vertices_per_link,
            bodies=self.paired, self_pairs=self.self_pairs, reach=reach)
            if obstacles or self.self_pairs else None)
        centroids = [np.mean(np.asarray(v, float), axis=0) * scale for v, _ in obstacles]
        speeds = [np.asarray(u, float) * scale for _, u in obstacles]
        self.specs = law_pairs(arm, self.paired, obstacles, self.self_pairs, scale) \
            if hasattr(arm, "body_joints") else [
                PairSpec(i, i, j, tuple(centroids[j]), tuple(speeds[j]))
                for i in range(arm.n) for j in range(len(obstacles))]
        avoiding = bool(avoid and self.specs)
        limits = None
        if joint_limits is not None:
            lower, upper, threshold = joint_limits
            limits = JointLimitChannels(lower, upper, threshold, band,
                                        gains.joint_stiffness(gains.kq_l),
                                        gains.joint_damping(gains.kv_l))
        posture = None if posture is None or not gains.kq > 0 else np.asarray(posture, float)
        self.smoothed = gains.kn_time > 0  # the self-motion clearance's filter (n states)
        self.tasks = self._task_list(path, gains, self.policy, self.specs, band, limits, posture,
                                     avoiding)
        self.pairs = max(self.clearance.pairs if self.clearance is not None else 0, 1)
        # The law is built on symbols of the scene's numbers (planner.parameters), so that one
        # law, and one fused step, serves every scene of this shape; self.scene holds them.
        params = SceneParameters()
        sym_gains = symbolic_copy(gains, **{f: params.add(f"gain_{f}", getattr(gains, f))
                                            for f in gains.__dataclass_fields__})
        sym_path = symbolic_copy(
            path, start=params.add("path_start", path.start),
            end=params.add("path_end", path.end),
            duration=params.add("path_duration", path.duration),
            approach=params.add("path_approach", path.approach) if path.approach > 0 else 0.0,
            origin=(params.add("path_origin", path.origin)
                    if path.approach > 0 and path.origin is not None else None),
            blend=params.add("path_blend", path.blend) if path.blend > 0 else 0.0)
        sym_policy = symbolic_copy(self.policy, j_min=params.add("j_min", j_min),
                                   margin=params.add("margin", margin),
                                   regularisation=sym_gains.regularisation,
                                   floor_time=sym_gains.floor_time)
        sym_band = params.add("band", band)
        sym_obstacles = [(params.add(f"centroid{j}", c), params.add(f"velocity{j}", u))
                         for j, (c, u) in enumerate(zip(centroids, speeds, strict=True))]
        sym_specs = [spec if spec.own else symbolic_copy(
            spec, centroid=sym_obstacles[spec.obstacle][0],
            velocity=sym_obstacles[spec.obstacle][1]) for spec in self.specs]
        sym_limits = None if limits is None else symbolic_copy(
            limits, threshold=params.add("limit_threshold", limits.threshold), band=sym_band,
            stiffness=sym_gains.joint_stiffness(sym_gains.kq_l),
            damping=sym_gains.joint_damping(sym_gains.kv_l))
        sym_posture = None if posture is None else params.add("posture", posture)
        self.scene = params.values
        self.scene_layout = params.layout
        if functions is None:  # the tasks on the symbols: only to build the law
            law_tasks = self._task_list(sym_path, sym_gains, sym_policy, sym_specs, sym_band,
                                        sym_limits, sym_posture, avoiding)
            functions = (kinematics_function(arm),
                         control_law(arm, law_tasks, self.pairs, self.task_space,
                                     params.symbol, self.effort))
        kin_f, law_f = functions
        if law_f.numel_in(law_f.index_in("scene")) != self.scene.size:
            raise PlannerError(f"functions: the law reads "
                               f"{law_f.numel_in(law_f.index_in('scene'))} scene "
                               f"numbers, this controller has {self.scene.size} (built for "
                               "another shape of problem)")
        self.kinematics = KinematicsEvaluator(arm, kin_f)
        self.law = law_f
        self._law = Buffered(law_f)
        self._law.args[11][:] = self.scene  # written once: the law's buffer keeps it
        self.state = np.concatenate([t.initial_state() for t in self.tasks])
        self._outputs = law_f.name_out()

    def _task_list(self, path, gains, policy, specs, band, limits, posture, avoiding
                   ) -> list:
        """The tasks in the law's order, on numbers or on their symbols (the same list)."""
        dimension = self.task_space.dimension(self.dim)
        tasks = [TrackingTask(path, gains, policy if avoiding else None, dimension=dimension,
                              pairs=specs if avoiding else (), limits=limits),
                 SelfMotionDamping(gains)]
        if posture is not None:
            tasks.append(PostureTask(posture, gains, policy if avoiding else None,
                                     len(specs) if avoiding else 0))
        if avoiding:
            tasks.append(PairGeometry(specs, policy, gains, self.dim))
            tasks.append(AvoidanceChannels(specs, policy, band, gains, self.dim))
            if policy.law != "paper":
                tasks += [SelfMotionClearance(specs, policy, gains, self.dim,
                                              self.n if self.smoothed else 0),
                          ClearanceFloor(specs, policy, gains, self.dim)]
        if limits is not None:
            tasks.append(limits)
        if self.speed_limits is not None:
            # the most a sampled damper may put on each joint; without the joints' inertia,
            # the joint-limit channels' damping
            tasks.append(JointSpeedLimits(self.speed_limits, gains.damping_cap
                                          if gains.capped else gains.kv_l))
        return tasks

    def step(self, t: float, q: FloatArray, qd: FloatArray, dt: float) -> ControlOutput:
        """Torque for the sample at time t (s) from measured q (rad), qd (rad/s); advances
        the adaptation states by dt (s)."""
        kin = self.kinematics(q, qd)
        clearance = self.clearance(kin.vertices, t) if self.clearance is not None else None
        args = self._law.args
        args[0][:], args[1][:], args[2][...], args[3][...] = q, qd, t, dt
        args[4][:] = self.state
        if clearance is not None:
            values, points, others, located, directions, slopes = clearance.flat()
            args[5][:] = values
            args[6][:] = points.T  # column-major (pairs x p)
            args[7][:] = directions.T
            args[8][:] = located
            args[9][:] = slopes
            args[10][:] = others.T
        res = dict(zip(self._outputs, self._law(), strict=True))
        self.state = res["state_next"].copy()
        parts = {name.removeprefix("torque_"): res[name].copy() for name in self._outputs
                 if name.startswith("torque_")}
        forces = res["avoidance_forces"].copy()[: self.bodies * self.k].reshape(self.bodies,
                                                                                self.k)
        return ControlOutput(res["tau"].copy(), parts, clearance, res["desired"].copy(),
                             round(float(res["active"][0])), forces, kin,
                             float(res["yielding"][0]))
