"""Configuration control with J-based obstacle avoidance (paper sections 2 and 3.3).

The joint torque is a sum of independent contributions, each from its own task (eq. 12)::

    T = Je^T F                      tracking task, adaptive Cartesian law (eq. 9)
      + sum_ij Jc_ij^T n_ij Fc_ij   one avoidance channel per link-obstacle pair with
                                    J_ij < J_min (eq. 26-30), pushing its critical point along
                                    n_ij, away from the obstacle
      + T_h                         the "homogeneous solution" (section 3.3, step 4): damping of
                                    the self-motion, so the redundant joints do not drift

No inverse kinematics and no dynamic model: the controller reads measured q, qd and the arm's
kinematics only (joint positions, Je, the link vertex sets; Jc is built from the joint
positions), never H, l or g. Its imports show it: nothing here touches the dynamics.

Design choices where the paper is silent (each is stated in the README):

* Adaptation (eq. 9, 30): proportional-plus-integral laws on the weighted error
  r = w_p e + w_v de (``shared/notes/adaptive-control.md``); only the integral rates are used
  (the proportional ones are 0), integrated with explicit Euler at the control rate.
* Avoidance error: e_c = (J_min - J) / J_min, normalised so the same gains serve every metric
  and unit, then expressed as a length l_c = reach / 10 so that the channel has the tracking
  law's structure and units (N/m, N s/m). de_c = -n . (Jc qd - v_obstacle) (eq. 29).
* No chatter at J = J_min: the channel's force is multiplied by a smoothstep weight that rises
  from 0 at J = J_min to 1 at J = (1 - band) J_min, and is clipped at 0 (an obstacle never pulls),
  so the torque is continuous when a pair crosses the threshold. While a channel is inactive its
  integrator leaks to zero with time constant ``leak`` (a stale push does not return later).
* Direction n: the direction in which translating the link raises J_ij fastest, from the LP's
  dual (:attr:`planner.describing.DescribingMatrix.gradient`); for the Euclidean metric, from
  the obstacle's closest point to the link's. (The paper's two critical points do not give it:
  for the Fig. 1 pair at d = 5 they differ by (5, 8), mostly along y, while J grows only along
  x.) Where it vanishes (J = 0, contact) the pair's last direction is kept; with none, from the
  obstacle's centroid.
* Self-motion damping: T_h = -B (I - Je^+ Je) qd with the damped pseudo-inverse
  Je^+ = Je^T (Je Je^T + lambda^2 I)^-1, so it resists motion that the end effector does not see
  and stays bounded at singular poses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from planner._casadi import Buffered
from planner.describing import DescribingWorkspace, describing_matrix
from planner.errors import InputError

__all__ = [
    "AdaptiveLaw",
    "AvoidanceChannels",
    "Clearance",
    "ConfigurationController",
    "Gains",
    "Kinematics",
    "LinePath",
    "SelfMotionDamping",
    "TrackingTask",
    "kinematics_function",
    "planar_point_jacobian",
]

FloatArray = NDArray[np.float64]
_GAIN_CAP = 2.0


# --------------------------------------------------------------------------- kinematics


def kinematics_function(arm) -> ca.Function:
    """``(q) -> (P, Je, V)``: joint positions (2, n+1), Je (2, n) and link vertices (2, n v).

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
    joints: FloatArray  # (n+1, 2) m: base, joints, tip
    jacobian: FloatArray  # (2, n) m/rad, Je (eq. 2)
    vertices: FloatArray  # (n, v, 2) m, the link vertex sets h_i(q)

    @property
    def end_effector(self) -> FloatArray:
        return self.joints[-1]

    @property
    def velocity(self) -> FloatArray:
        """End-effector velocity Je qd (m/s), eq. 2."""
        return self.jacobian @ self.qd


class KinematicsEvaluator:
    """Evaluates :func:`kinematics_function` through ``Function.buffer`` (a few us a call)."""

    def __init__(self, arm) -> None:
        self.n, self.v = arm.n, arm.vertices_per_link
        self._f = Buffered(kinematics_function(arm))

    def __call__(self, q: FloatArray, qd: FloatArray) -> Kinematics:
        self._f.args[0][:] = q
        p, je, v = self._f()
        return Kinematics(q.copy(), qd.copy(), p.copy(), je.T.copy(),
                          v.reshape(self.n, self.v, 2).copy())


def planar_point_jacobian(joints: FloatArray, link: int, x: FloatArray) -> FloatArray:
    """Jc (2, n) of the world point x (m) attached to ``link`` (0-based), eq. 32-35.

    Column j <= link is e_z x (x - p_j), p_j the position of joint j; the rest are zero. This
    is :attr:`planner.robot.ArmFunctions.link_point_jacobians` in closed form (tested equal).
    """
    n = joints.shape[0] - 1
    jc = np.zeros((2, n))
    lever = x[None, :] - joints[: link + 1]
    jc[0, : link + 1] = -lever[:, 1]
    jc[1, : link + 1] = lever[:, 0]
    return jc


# --------------------------------------------------------------------------- desired path


@dataclass(frozen=True)
class LinePath:
    """X_d(t) (m): an optional approach from ``origin`` to ``start`` (quintic, rest to rest)
    over ``approach`` s, then ``start`` to ``end`` over ``duration`` s, then held at ``end``.

    ``profile`` "linear" moves at constant velocity (the paper's X_d(t) = [282, 50 t]);
    "quintic" starts and stops at rest.
    """

    start: FloatArray
    end: FloatArray
    duration: float
    profile: str = "linear"
    approach: float = 0.0
    origin: FloatArray | None = None

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(X_d, dX_d/dt, d2X_d/dt2) at time t (s)."""
        if self.approach > 0.0 and t < self.approach:
            origin = self.start if self.origin is None else self.origin
            s, ds, dds = _quintic(t / self.approach)
            span = self.start - origin
            return (origin + s * span, ds / self.approach * span,
                    dds / self.approach**2 * span)
        tau = (t - self.approach) / self.duration
        span = self.end - self.start
        if tau > 1.0:
            return self.end.copy(), np.zeros(2), np.zeros(2)
        if self.profile == "linear":
            return self.start + tau * span, span / self.duration, np.zeros(2)
        s, ds, dds = _quintic(tau)
        return self.start + s * span, ds / self.duration * span, dds / self.duration**2 * span


def _quintic(u: float) -> tuple[float, float, float]:
    u = min(max(u, 0.0), 1.0)
    return (10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4,
            60 * u - 180 * u**2 + 120 * u**3)


# --------------------------------------------------------------------------- gains and laws


@dataclass(frozen=True)
class Gains:
    """Resolved SI gains of one controller (see :meth:`for_arm`).

    Tracking (eq. 9), per Cartesian coordinate: Kp(0) [N/m], Kv(0) [N s/m], Kj(0) [kg];
    adaptation signal r = w_p e + de [m/s] with w_p [1/s]; integral rates d1 (df/dt = d1 r),
    a1, b1, g1 (dKp/dt = a1 r e, ...). Avoidance (eq. 30): kp_c [N/m on the length-scaled
    error], kv_c [N s/m], d1_c; ``length`` l_c [m]; ``leak`` [s]. Self-motion: ``null`` B
    [N m s]; ``regularisation`` lambda [m] of the damped pseudo-inverse.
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

    @classmethod
    def for_arm(cls, total_mass: float, reach: float, spec, n_links: int = 1) -> Gains:
        """Gains from a :class:`planner.problem.ControlSpec` and the arm's mass M and reach R.

        Kp = M w^2 and Kv = 2 zeta M w put the tracking loop near w rad/s for a Cartesian mass
        of order M; the integral of f (rate d1 = M w^3 / (8 w_p), an integral gain
        d1 w_p = M w^3 / 8, well inside the PID stability bound Kp Kv / M = 2 zeta M w^3)
        removes steady errors from unmodelled dynamics; the gain adaptations double Kp, Kv or
        Kj in about one second of a persistent error of 1% of the reach (e_ref), scaled by
        ``spec.adaptation``. Avoidance uses the tracking stiffness times ``avoidance_gain``
        on the error scaled to l_c = R / 10.
        """
        m, r, w, z = float(total_mass) / n_links, float(reach), spec.frequency, spec.damping_ratio
        kp, kv = m * w**2, 2 * z * m * w
        e_ref = 0.01 * r
        v_ref, a_ref = e_ref * w, e_ref * w**2
        rate = spec.adaptation
        wp = spec.weight_ratio
        r_ref = wp * e_ref + v_ref  # the size of r at a persistent error e_ref
        return cls(
            kp=kp, kv=kv, kj=0.0, kj_max=m, wp=wp,
            d1=rate * m * w**3 / (8 * wp),
            a1=rate * kp / (r_ref * e_ref), b1=rate * kv / (r_ref * v_ref),
            g1=rate * m / (r_ref * a_ref),
            kp_c=spec.avoidance_gain * kp, kv_c=spec.avoidance_damping * kv,
            d1_c=rate * spec.avoidance_gain * m * w**3 / (8 * wp), length=0.1 * r, leak=0.05,
            null=spec.null_damping * m * (r / n_links) ** 2, regularisation=1e-3 * r,
        )


@dataclass
class AdaptiveLaw:
    """One coordinate's adaptive law (eq. 9 / 30): F = f + Kp e + Kv de + Kj a_d.

    f, Kp, Kv, Kj follow integral adaptation laws driven by r = w_p e + de
    (``shared/notes/adaptive-control.md``): df = d1 r, dKp = a1 r e, dKv = b1 r de,
    dKj = g1 r a_d, each per second. Kj (an effective mass) is kept in [Kj(0), kj_max];
    Kp and Kv are projected onto [K(0), 4 K(0)]: the adaptation
    may stiffen the loop, never soften it, and never past what a 1 kHz sampled loop tolerates
    (unbounded gain adaptation diverged on the Fig. 4 scene).
    """

    kp0: float
    kv0: float
    kj0: float
    wp: float
    d1: float
    a1: float
    b1: float
    g1: float
    kj_max: float = 0.0
    f: float = 0.0
    kp: float = field(default=0.0)
    kv: float = field(default=0.0)
    kj: float = field(default=0.0)

    def __post_init__(self) -> None:
        self.kp, self.kv, self.kj = self.kp0, self.kv0, self.kj0

    def force(self, e: float, de: float, a_d: float, dt: float, weight: float = 1.0) -> float:
        """F for this sample, then advance the adaptation over dt (s) scaled by ``weight``."""
        out = self.f + self.kp * e + self.kv * de + self.kj * a_d
        r = self.wp * e + de
        k = weight * dt
        self.f += k * self.d1 * r
        self.kp = min(max(self.kp0, self.kp + k * self.a1 * r * e), _GAIN_CAP * self.kp0)
        self.kv = min(max(self.kv0, self.kv + k * self.b1 * r * de), _GAIN_CAP * self.kv0)
        self.kj = min(max(self.kj0, self.kj + k * self.g1 * r * a_d), self.kj_max)
        return out

    def decay(self, factor: float) -> None:
        """Leak the integrators toward their initial values (inactive avoidance channel)."""
        self.f *= factor
        self.kp = self.kp0 + (self.kp - self.kp0) * factor
        self.kv = self.kv0 + (self.kv - self.kv0) * factor


# --------------------------------------------------------------------------- tasks


@dataclass(frozen=True)
class Contribution:
    """One task's torque contribution (N m, shape (n,)) and what produced it."""

    name: str
    torque: FloatArray
    force: FloatArray | float


class TrackingTask:
    """End-effector tracking of X_d(t) with the adaptive law of eq. 9; torque Je^T F (eq. 6)."""

    def __init__(self, path: LinePath, gains: Gains) -> None:
        self.path = path
        self.laws = [AdaptiveLaw(gains.kp, gains.kv, gains.kj, gains.wp, gains.d1, gains.a1,
                                 gains.b1, gains.g1, gains.kj_max) for _ in range(2)]

    def contribution(self, kin: Kinematics, t: float, dt: float) -> Contribution:
        x_d, v_d, a_d = self.path(t)
        e = x_d - kin.end_effector
        de = v_d - kin.velocity
        force = np.array([law.force(e[i], de[i], a_d[i], dt) for i, law in
                          enumerate(self.laws)])
        return Contribution("tracking", kin.jacobian.T @ force, force)


@dataclass(frozen=True)
class Clearance:
    """Clearance of every link-obstacle pair (n, K) with the two critical points (m)."""

    values: FloatArray  # in the metric's unit (J dimensionless, or a length in length_unit)
    link_points: FloatArray  # (n, K, 2) m
    obstacle_points: FloatArray  # (n, K, 2) m
    located: NDArray[np.bool_]
    directions: FloatArray  # (n, K, 2) unit vectors along which the link point raises J; 0: none


class AvoidanceChannels:
    """One avoidance channel per link-obstacle pair, active while J_ij < J_min (eq. 26-30)."""

    def __init__(self, n: int, k: int, j_min: float, band: float, gains: Gains) -> None:
        if j_min <= 0:
            raise InputError(f"j_min: must be positive, got {j_min}")
        self.j_min, self.band, self.gains = j_min, band, gains
        self.laws = [[AdaptiveLaw(gains.kp_c, gains.kv_c, 0.0, gains.wp, gains.d1_c, 0.0, 0.0,
                                  0.0) for _ in range(k)] for _ in range(n)]
        self.directions: dict[tuple[int, int], FloatArray] = {}

    def weight(self, value: float) -> float:
        """0 at J >= J_min, rising smoothly (C1) to 1 at J <= (1 - band) J_min."""
        u = (self.j_min - value) / (self.band * self.j_min)
        u = min(max(u, 0.0), 1.0)
        return u * u * (3.0 - 2.0 * u)

    def contributions(self, kin: Kinematics, clearance: Clearance,
                      obstacle_velocity: Sequence[FloatArray], centroids: FloatArray,
                      dt: float) -> list[Contribution]:
        out: list[Contribution] = []
        leak = np.exp(-dt / self.gains.leak)
        for i, row in enumerate(self.laws):
            for j, law in enumerate(row):
                value = float(clearance.values[i, j])
                w = self.weight(value)
                if w == 0.0 or not clearance.located[i, j]:
                    law.decay(leak)
                    continue
                x_c = clearance.link_points[i, j]
                n = self._direction(i, j, clearance.directions[i, j], x_c, centroids[j])
                jc = planar_point_jacobian(kin.joints, i, x_c)
                e = (self.j_min - value) / self.j_min * self.gains.length
                de = -float(n @ (jc @ kin.qd - obstacle_velocity[j]))  # eq. 29
                force = max(0.0, w * law.force(e, de, 0.0, dt, weight=w))
                out.append(Contribution(f"avoid link {i} obstacle {j}", jc.T @ (n * force),
                                        force))
        return out

    def _direction(self, i, j, direction, x_c, centroid) -> FloatArray:
        if np.any(direction != 0.0):
            self.directions[(i, j)] = direction
        elif (i, j) not in self.directions:
            d = x_c - centroid
            norm = float(np.linalg.norm(d))
            self.directions[(i, j)] = d / norm if norm > 0 else np.array([0.0, 1.0])
        return self.directions[(i, j)]


class SelfMotionDamping:
    """The homogeneous solution (section 3.3 step 4): T_h = -B (I - Je^+ Je) qd."""

    def __init__(self, gains: Gains) -> None:
        self.b, self.lam2 = gains.null, gains.regularisation**2

    def contribution(self, kin: Kinematics) -> Contribution:
        je = kin.jacobian
        pinv = je.T @ np.linalg.inv(je @ je.T + self.lam2 * np.eye(2))
        self_motion = kin.qd - pinv @ (je @ kin.qd)
        return Contribution("self-motion damping", -self.b * self_motion, 0.0)


# --------------------------------------------------------------------------- controller


@dataclass(frozen=True)
class ControlOutput:
    """Torque (N m) of one sample, its contributions and the clearance that decided them."""

    torque: FloatArray
    contributions: tuple[Contribution, ...]
    clearance: Clearance | None
    desired: FloatArray  # X_d (m)
    active: int  # number of active avoidance channels
    kinematics: Kinematics


class ConfigurationController:
    """The whole law of eq. 12: tracking + avoidance channels + self-motion damping.

    Args:
        arm: a :class:`planner.robot.PlanarArm`; only its kinematics are used.
        path: the desired end-effector path (m).
        gains: resolved gains.
        obstacles: callable ``t -> list of (k_j, 2) vertex arrays`` in the problem's unit.
        obstacle_velocity: per obstacle (m/s).
        metric, j_min, band: the clearance measure and threshold (see
            :class:`planner.problem.AvoidanceSpec`); ``avoid=False`` disables the channels.
        scale: metres per problem length unit (J is evaluated in the problem's unit).
    """

    def __init__(self, arm, path: LinePath, gains: Gains, *, obstacles=None,
                 obstacle_velocity: Sequence[FloatArray] = (), metric: str = "describing",
                 j_min: float = 0.05, band: float = 0.25, avoid: bool = True,
                 scale: float = 1.0) -> None:
        self.kinematics = KinematicsEvaluator(arm)
        self.tracking = TrackingTask(path, gains)
        self.damping = SelfMotionDamping(gains)
        self.obstacles = obstacles
        self.obstacle_velocity = [np.asarray(v, dtype=float) * scale for v in obstacle_velocity]
        self.metric, self.scale = metric, scale
        k = len(self.obstacle_velocity)
        self.avoidance = (AvoidanceChannels(arm.n, k, j_min, band, gains)
                          if avoid and k else None)
        self._workspace = (DescribingWorkspace("paper" if metric == "describing" else "l1")
                           if metric in ("describing", "l1") else None)

    def clearance(self, kin: Kinematics, t: float) -> Clearance:
        """Clearance of every pair in the configured metric, critical points in metres."""
        obstacles = self.obstacles(t)
        links = kin.vertices / self.scale
        if self.metric == "distance":
            from planner.distance import distance_matrix

            m = distance_matrix(list(links), obstacles)
            located = np.ones(m.values.shape, dtype=bool)
            gradient = m.link_points - m.obstacle_points
        else:
            m = describing_matrix(list(links), obstacles, form=self._workspace.form,
                                  workspace=self._workspace)
            located, gradient = m.located, m.gradient
        norm = np.linalg.norm(gradient, axis=-1, keepdims=True)
        directions = np.where(norm > 0, gradient / np.where(norm > 0, norm, 1.0), 0.0)
        return Clearance(m.values, m.link_points * self.scale, m.obstacle_points * self.scale,
                         located, directions)

    def step(self, t: float, q: FloatArray, qd: FloatArray, dt: float) -> ControlOutput:
        """Torque for the sample at time t (s) from measured q (rad), qd (rad/s)."""
        kin = self.kinematics(q, qd)
        parts = [self.tracking.contribution(kin, t, dt), self.damping.contribution(kin)]
        clearance = None
        if self.obstacles is not None and self.obstacle_velocity:
            clearance = self.clearance(kin, t)
            if self.avoidance is not None:
                centroids = np.array([np.mean(o, axis=0) for o in self.obstacles(t)]) * self.scale
                parts += self.avoidance.contributions(kin, clearance, self.obstacle_velocity,
                                                      centroids, dt)
        torque = np.sum([p.torque for p in parts], axis=0)
        return ControlOutput(torque, tuple(parts), clearance, self.tracking.path(t)[0],
                             len(parts) - 2, kin)
