"""Problem files: a scene, an arm, a desired line and the controller's settings, in TOML.

:func:`load` reads and validates a file (or a bundled name such as ``"paper-fig4"``) into a
frozen :class:`Problem`; :func:`from_dict` does the same for a dict built in code. Every error
is a :class:`~planner.errors.ProblemFileError` reading ``file: key: what is wrong``.

Units: every length in the file (link lengths, widths, trajectory points, obstacle vertices and
velocities, and ``j_min`` for the ``"l1"`` and ``"distance"`` metrics) is in ``length_unit``
("m" or "mm"); masses in kg, times in s, angles in rad, gravity in m/s^2. The dynamics run in SI;
the paper's describing function J is evaluated on coordinates in ``length_unit``, because its
value depends on the unit (see :mod:`planner.describing`).
"""

from __future__ import annotations

import difflib
import functools
import math
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from planner.errors import InputError, ProblemFileError
from planner.geometry import check_convex_polygon, convex_hull, convex_hulls_intersect
from planner.robots import ROBOTS, PlanarArm, SpatialArm, cached_arm, named_arm

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "AvoidanceSpec",
    "ControlSpec",
    "JointLimitSpec",
    "ObstacleSpec",
    "Problem",
    "RobotSpec",
    "SimulationSpec",
    "SpatialRobotSpec",
    "TrajectorySpec",
    "build_arm",
    "bundled_problems",
    "from_dict",
    "load",
    "problem_listing",
]

UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3}
METRICS = ("describing", "l1", "distance")
LAWS = ("nullspace", "paper")  # planner.control.LAWS
PROFILES = ("linear", "quintic")
ORIENTATIONS = ("free", "hold")
# A spatial arm's default tracking bandwidth (rad/s). The gains scale with a typical link's
# mass M / n, but a spatial arm's end effector feels more: the Panda's Cartesian inertia is
# 2.6-8.4 kg at its usual poses against M / n = 2.4 kg, so 40 rad/s (the planar default, whose
# Fig. 4 arm feels 0.3-1.3 kg against 1 kg) would be 21-38 rad/s there; 60 restores about
# the planar arms' 35-70 rad/s. Measured on the bundled Panda lines: RMS tracking error
# 1.16 mm at 40 rad/s, 0.35 mm at 60 (README, "Spatial arms").
SPATIAL_FREQUENCY = 60.0
# A spatial arm's self-motion brake is low-passed at one tracking time constant: its torque
# jumps with every basis change of a pair's LP (up to 5.4 N m on the Panda's wrist, whose
# effort is 12 N m); see planner.control.SelfMotionClearance.
SPATIAL_CLEARANCE_SMOOTHING = 1.0
# The default blend of a linear profile is this many tracking time constants (1 / frequency):
# a critically damped loop has settled to 9% after 4 of them.
BLEND_SETTLING = 4.0
# A start pose whose end effector is farther than this fraction of the mean link length from
# trajectory.start, with no approach, is an error: X_d would jump at t = 0.
START_GAP = 0.01


@dataclass(frozen=True)
class RobotSpec:
    """The arm, lengths in the problem's unit (see :class:`planner.robots.PlanarArm`)."""

    lengths: tuple[float, ...]
    masses: tuple[float, ...]
    q0: tuple[float, ...]
    dq0: tuple[float, ...]
    inertias: tuple[float, ...] | None = None  # kg m^2 (SI, whatever length_unit says)
    com: tuple[float, ...] | None = None  # in length_unit, from each link's proximal joint
    gravity: float = 0.0
    link_width: float = 0.0

    @property
    def n(self) -> int:
        return len(self.lengths)

    @property
    def dim(self) -> int:
        """The world's dimension: 2."""
        return 2


@dataclass(frozen=True)
class SpatialRobotSpec:
    """A spatial arm from a URDF (:class:`planner.robots.SpatialArm`), in SI units.

    Either ``model``, a named robot (:data:`planner.robots.ROBOTS`, e.g. ``"panda"``: its URDF,
    SRDF, fixed fingers and tip come with it), or ``urdf``, a file (with an optional ``srdf``
    whose disabled pairs are not self-collision pairs, ``fixed_joints`` name -> value held
    fixed, ``package_dirs`` where ``package://`` meshes resolve); paths are absolute (the
    loader resolves them against the problem file's folder). ``tip``: the end-effector frame
    (a URDF link; default the robot's). ``q0``, ``dq0``: rad, rad/s, in the URDF chain order.
    ``gravity``: m/s^2 along world -z. ``gravity_compensation``: the plant adds g(q) to the
    commanded torque, as a real Panda's torque interface does (off by default: the controller
    then holds the arm against gravity itself, without a model). ``hull_vertices``: the most
    vertices of each body's convex set (see :mod:`planner.robots.hulls`).
    """

    q0: tuple[float, ...]
    dq0: tuple[float, ...]
    model: str | None = None
    urdf: str | None = None
    srdf: str | None = None
    tip: str | None = None
    fixed_joints: tuple[tuple[str, float], ...] = ()
    package_dirs: tuple[str, ...] = ()
    gravity: float = 9.81
    gravity_compensation: bool = False
    hull_vertices: int = 24

    @property
    def n(self) -> int:
        return len(self.q0)

    @property
    def dim(self) -> int:
        """The world's dimension: 3."""
        return 3

    @property
    def label(self) -> str:
        """The named robot, or the URDF file's name."""
        return self.model if self.model is not None else Path(str(self.urdf)).name


@dataclass(frozen=True)
class TrajectorySpec:
    """X_d(t): ``approach`` s from the start pose's end effector to ``start`` (quintic, at rest
    at both ends), then from ``start`` to ``end`` in ``duration`` s with ``profile``.

    ``blend`` (s, "linear" only): the constant-velocity line starts and stops at rest over its
    first and last ``blend`` s, on the same line and with the same end times, so that the
    desired velocity has no step (see :class:`planner.control.LinePath`). None (the default)
    is :meth:`resolved_blend`: 4 / control.frequency, the tracking loop's settling time (0.1 s
    at the default 40 rad/s), at most duration / 4. 0 restores the bare step.

    Points have the robot's dimension (2 planar, 3 spatial). ``orientation``: "free" (the
    default: a position task, m = 2 or 3) or "hold" (spatial arms: the end-effector frame also
    keeps the orientation it has at q0, a 6-D task; see :class:`planner.control.TrackingTask`).
    """

    start: tuple[float, ...]
    end: tuple[float, ...]
    duration: float
    profile: str = "linear"
    approach: float = 0.0
    kind: str = "line"
    orientation: str = "free"  # "hold": keep the start pose's end-effector orientation (3D)
    blend: float | None = None

    def resolved_blend(self, frequency: float) -> float:
        """The blend (s) a controller with tracking bandwidth ``frequency`` (rad/s) uses."""
        if self.profile != "linear":
            return 0.0
        if self.blend is not None:
            return self.blend
        return min(BLEND_SETTLING / frequency, self.duration / 4)


@dataclass(frozen=True)
class ObstacleSpec:
    """A convex obstacle moving at ``velocity`` (length_unit/s): in the plane a convex polygon
    (vertices in order, either way round), in space a convex polyhedron (the vertices of the
    convex hull of the file's points, or of a box given by ``centre`` and ``size``)."""

    name: str
    vertices: tuple[tuple[float, ...], ...]
    velocity: tuple[float, ...] = (0.0, 0.0)

    @property
    def dim(self) -> int:
        return len(self.vertices[0])

    def vertices_at(self, t: float) -> np.ndarray:
        """Vertices (k, p) at time t (s), in the problem's length unit."""
        return np.asarray(self.vertices) + t * np.asarray(self.velocity)


@dataclass(frozen=True)
class AvoidanceSpec:
    """Obstacle avoidance (eq. 26-30): active for a link-obstacle pair while J_ij < j_min.

    ``metric``: "describing" (the paper's J, dimensionless, evaluated in length_unit),
    "l1" (the repaired LP, a length) or "distance" (Euclidean D of eq. 23, a length).
    ``band``: the channel's force fades in over the last ``band * j_min`` below j_min, so the
    torque is continuous when a pair crosses J = j_min (no chatter).
    ``law``: "nullspace" (default) sends the avoidance through the null space of Je, so the
    redundancy, not the end effector, gives way, and keeps the measure above its floor;
    "paper" is eq. 12 as printed, T = Je^T F + Jc^T Fc (see
    :class:`planner.control.AvoidancePolicy`).
    ``margin``: the stated floor, (1 - margin) j_min: how far below j_min the "nullspace" law
    lets the measure fall (the "paper" law has no floor).
    """

    enabled: bool = True
    metric: str = "describing"
    j_min: float = 0.05
    band: float = 0.25
    law: str = "nullspace"
    margin: float = 0.2
    self_collision: bool = False  # spatial arms (default on there): body pairs are channels too


@dataclass(frozen=True)
class JointLimitSpec:
    """The joint-limit channels of a spatial arm (one per joint, in the spirit of eq. 26-30):
    a joint nearer than ``threshold`` (rad) to one of its URDF limits is pushed away from it by
    a torque on that joint alone; the measure is the distance to the nearer limit and the
    channel keeps it above the same floor the avoidance channels keep, (1 - margin) threshold
    (:class:`planner.control.AvoidancePolicy`). Leaving a limit counts as a failure of the run,
    like a collision."""

    enabled: bool = True
    threshold: float = 0.2


@dataclass(frozen=True)
class ControlSpec:
    """Gains of the adaptive law (eq. 9, 30) and the self-motion damping, in SI.

    Defaults scale with the arm: stiffnesses with the total mass M (kg), so one set of numbers
    serves light and heavy arms; the avoidance force with M and the reach R (m). See
    :class:`planner.control.Gains` for the meaning of each.
    """

    rate_hz: float = 1000.0
    frequency: float = 40.0  # rad/s, tracking bandwidth: Kp(0) = M w^2, Kv(0) = 2 zeta M w
    # (a spatial arm's default is SPATIAL_FREQUENCY, 60 rad/s)
    damping_ratio: float = 1.0
    weight_ratio: float = 10.0  # w_p / w_v (1/s) in the adaptation signal r = w_p e + w_v de
    adaptation: float = 1.0  # scales all adaptation rates (0 freezes the gains: plain PD)
    null_damping: float = 20.0  # 1/s: self-motion damping B = null_damping * m * l^2
    avoidance_gain: float = 2.0  # Kp_c(0) = avoidance_gain * M * w^2 * R / 10 (N at J = 0)
    avoidance_damping: float = 1.0  # Kv_c(0) = avoidance_damping * 2 M w (N s/m)
    floor_damping: float = 2.0  # K_b = floor_damping * Kv(0): the clearance floor's damper
    clearance_damping: float = 0.03  # K_n = clearance_damping * Kv(0): the self-motion's brake
    posture: float = 20.0  # rad/s, spatial arms: the null-space posture hold (0: off)
    # The self-motion brake's low-pass, in tracking time constants 1 / frequency (0: none;
    # a spatial arm's default is 1, see planner.control.SelfMotionClearance)
    clearance_smoothing: float = 0.0


@dataclass(frozen=True)
class SimulationSpec:
    duration: float
    substeps: int = 2  # RK4 substeps per control period
    check_stride: int = 10  # spatial arms: the mesh check measures every k-th sample (and more)


@dataclass(frozen=True)
class Problem:
    """A validated problem; a rollout is a pure function of it (:func:`planner.rollout.rollout`)."""

    name: str
    robot: RobotSpec | SpatialRobotSpec
    trajectory: TrajectorySpec
    obstacles: tuple[ObstacleSpec, ...]
    avoidance: AvoidanceSpec
    control: ControlSpec
    simulation: SimulationSpec
    description: str = ""
    length_unit: str = "m"
    source: str = "<dict>"
    joint_limits: JointLimitSpec = JointLimitSpec(enabled=False)

    @property
    def scale(self) -> float:
        """Metres per length unit."""
        return UNITS[self.length_unit]

    @property
    def spatial(self) -> bool:
        """True for a spatial arm from a URDF (:class:`SpatialRobotSpec`)."""
        return isinstance(self.robot, SpatialRobotSpec)

    @property
    def dim(self) -> int:
        """The world's dimension p: 2 (planar) or 3 (spatial)."""
        return self.robot.dim

    def with_avoidance(self, enabled: bool) -> Problem:
        """The same problem with avoidance switched on or off."""
        return replace(self, avoidance=replace(self.avoidance, enabled=enabled))

    def replace(self, **changes: Any) -> Problem:
        """A copy with top-level fields replaced (e.g. ``control=...``)."""
        return replace(self, **changes)


# --------------------------------------------------------------------------- parsing

_ANGLE = re.compile(
    r"^\s*(?P<sign>[+-]?)\s*(?:(?P<coef>\d+(?:\.\d*)?|\.\d+)\s*\*?\s*)?pi"
    r"\s*(?:/\s*(?P<den>\d+(?:\.\d*)?|\.\d+))?\s*$"
)


def parse_angle(value: Any, where: str, file: str) -> float:
    """A number, or a string "pi", "-pi/4", "2*pi/3", "pi/3.7", "0.5pi" (radians)."""
    if isinstance(value, bool):
        raise ProblemFileError(file, where, f"expected an angle, got {value!r}")
    if isinstance(value, (int, float)):
        out = float(value)
    elif isinstance(value, str):
        m = _ANGLE.match(value)
        if m is None:
            raise ProblemFileError(file, where, f"cannot read angle {value!r} (use a number or "
                                   "a string like \"pi/4\", \"-pi/3.7\", \"2*pi/3\")")
        if m["den"] is not None and float(m["den"]) == 0:
            raise ProblemFileError(file, where, f"division by zero in {value!r}")
        out = math.pi * float(m["coef"] or 1.0) / float(m["den"] or 1.0)
        out = -out if m["sign"] == "-" else out
    else:
        raise ProblemFileError(file, where, f"expected an angle, got {type(value).__name__}")
    if not math.isfinite(out):
        raise ProblemFileError(file, where, "angle must be finite")
    return out


def missing_key(name: str, table: Mapping, seen: set) -> str:
    """What a reader says of a required ``name`` the table lacks: naming the table's keys no
    reader asked for, where one may be it misspelt (``qo`` for ``q0``)."""
    unread = sorted(str(k) for k in set(table) - seen - {name})
    if not unread:
        return "missing (required)"
    return (f"missing (required); the table has {', '.join(repr(k) for k in unread)}, "
            "which nothing reads: misspelt?")


def unknown_key(name: str, seen: set) -> str:
    """What a reader says of a key nothing reads, with the nearest one it knows."""
    near = difflib.get_close_matches(name, sorted(seen), n=1, cutoff=0.5)
    return f"unknown key (did you mean {near[0]!r}?)" if near else "unknown key (misspelt?)"


class _Reader:
    """Typed access to one table of the file that remembers which keys were read."""

    def __init__(self, table: Any, where: str, file: str) -> None:
        if not isinstance(table, Mapping):
            raise ProblemFileError(file, where or "(top level)",
                                   f"expected a table, got {type(table).__name__}")
        self.table, self.where, self.file, self.seen = table, where, file, set()

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def fail(self, name: str, what: str) -> ProblemFileError:
        return ProblemFileError(self.file, self.key(name), what)

    def get(self, name: str, default: Any = ..., *, required: bool = False) -> Any:
        self.seen.add(name)
        if name not in self.table:
            if required or default is ...:
                raise self.fail(name, missing_key(name, self.table, self.seen))
            return default
        return self.table[name]

    def number(self, name: str, default: Any = ..., *, low: float | None = None,
               strict: bool = False, required: bool = False) -> float:
        value = self.get(name, default, required=required)
        return self.check_number(name, value, low=low, strict=strict)

    def check_number(self, name: str, value: Any, *, low: float | None = None,
                     strict: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(name, f"expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(name, "must be finite")
        if low is not None and (value <= low if strict else value < low):
            raise self.fail(name, f"must be {'>' if strict else '>='} {low:g}, got {value:g}")
        return value

    def numbers(self, name: str, default: Any = ..., *, length: int | None = None,
                low: float | None = None, strict: bool = False) -> tuple[float, ...] | None:
        value = self.get(name, default)
        if value is None and name not in self.table:  # optional and absent
            return None
        if not isinstance(value, list):
            raise self.fail(name, f"expected a list of numbers, got {type(value).__name__}")
        if length is not None and len(value) != length:
            raise self.fail(name, f"expected {length} values, got {len(value)}")
        if not value:
            raise self.fail(name, "empty list")
        return tuple(self.check_number(f"{name}[{i}]", v, low=low, strict=strict)
                     for i, v in enumerate(value))

    def string(self, name: str, default: Any = ..., *, choices: tuple[str, ...] | None = None
               ) -> str:
        value = self.get(name, default)
        if not isinstance(value, str):
            raise self.fail(name, f"expected a string, got {type(value).__name__}")
        if choices is not None and value not in choices:
            raise self.fail(name, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def boolean(self, name: str, default: Any = ...) -> bool:
        value = self.get(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, f"expected true or false, got {value!r}")
        return value

    def done(self) -> None:
        unknown = sorted(set(self.table) - self.seen)
        if unknown:
            raise self.fail(unknown[0], unknown_key(unknown[0], self.seen))


def _point(reader: _Reader, name: str, value: Any = ..., dim: int = 2) -> tuple[float, ...]:
    pts = reader.numbers(name, value, length=dim)
    return tuple(pts)


def _robot(r: _Reader) -> RobotSpec | SpatialRobotSpec:
    """The planar chain of the paper (``lengths``, ``masses``) or a spatial arm from a URDF
    (``model`` or ``urdf``)."""
    if "model" in r.table or "urdf" in r.table:
        return _spatial_robot(r)
    return _planar_robot(r)


def _folder(file: str) -> Path:
    """Where paths in the problem file are relative to: its folder (a dict: the working
    directory)."""
    path = Path(file)
    return path.parent if path.is_file() else Path.cwd()


def _path(r: _Reader, name: str) -> str | None:
    value = r.get(name, None)
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise r.fail(name, f"expected a file path, got {value!r}")
    path = (_folder(r.file) / value).resolve()
    if not path.is_file():
        raise r.fail(name, f"no such file: {path}")
    return str(path)


def _spatial_robot(r: _Reader) -> SpatialRobotSpec:
    model = r.get("model", None)
    urdf = _path(r, "urdf")
    if model is not None and urdf is not None:
        raise r.fail("urdf", "give either model (a named robot) or urdf (a file), not both")
    if model is not None:
        if not isinstance(model, str) or model not in ROBOTS:
            raise r.fail("model", f"unknown robot {model!r} (known: {', '.join(sorted(ROBOTS))};"
                         " or give urdf = \"my_arm.urdf\")")
        for key in ("srdf", "fixed_joints", "package_dirs"):
            if key in r.table:
                raise r.fail(key, f"only with urdf = ...: the named robot {model!r} comes "
                             "with its own")
    srdf = _path(r, "srdf")
    tip = r.get("tip", None)
    if tip is not None and (not isinstance(tip, str) or not tip):
        raise r.fail("tip", f"expected a URDF link name, got {tip!r}")
    raw_fixed = r.get("fixed_joints", {})
    if not isinstance(raw_fixed, Mapping):
        raise r.fail("fixed_joints", "expected a table of joint name = value (rad or m)")
    fixed = tuple((str(k), r.check_number(f"fixed_joints.{k}", v))
                  for k, v in sorted(raw_fixed.items()))
    raw_dirs = r.get("package_dirs", [])
    if not isinstance(raw_dirs, list) or not all(isinstance(d, str) for d in raw_dirs):
        raise r.fail("package_dirs", "expected a list of folder paths")
    dirs = tuple(str((_folder(r.file) / d).resolve()) for d in raw_dirs)
    q0_raw = r.get("q0", required=True)
    if not isinstance(q0_raw, list) or not q0_raw:
        raise r.fail("q0", "expected a list of joint angles (rad), one per moving joint")
    q0 = tuple(parse_angle(v, r.key(f"q0[{i}]"), r.file) for i, v in enumerate(q0_raw))
    n = len(q0)
    dq0 = r.numbers("dq0", [0.0] * n, length=n)
    hull = r.get("hull_vertices", SpatialRobotSpec.hull_vertices)
    if isinstance(hull, bool) or not isinstance(hull, int) or hull < 8:
        raise r.fail("hull_vertices", f"expected a whole number >= 8, got {hull!r}")
    spec = SpatialRobotSpec(
        q0=q0, dq0=dq0, model=model, urdf=urdf, srdf=srdf, tip=tip, fixed_joints=fixed,
        package_dirs=dirs, gravity=r.number("gravity", SpatialRobotSpec.gravity, low=0.0),
        gravity_compensation=r.boolean("gravity_compensation", False), hull_vertices=hull)
    r.done()
    return spec


def _planar_robot(r: _Reader) -> RobotSpec:
    lengths = r.numbers("lengths", low=0.0, strict=True)
    n = len(lengths)
    masses = r.numbers("masses", length=n, low=0.0, strict=True)
    inertias = r.numbers("inertias", None, length=n, low=0.0)
    com = r.numbers("com", None, length=n, low=0.0)
    if com is not None:
        for i, (c, length) in enumerate(zip(com, lengths, strict=True)):
            if c > length:
                raise r.fail(f"com[{i}]", f"must lie on the link (<= {length:g}), got {c:g}")
    q0_raw = r.get("q0", required=True)
    if not isinstance(q0_raw, list) or len(q0_raw) != n:
        got = len(q0_raw) if isinstance(q0_raw, list) else type(q0_raw).__name__
        raise r.fail("q0", f"expected {n} angles (one per link), got {got}")
    q0 = tuple(parse_angle(v, r.key(f"q0[{i}]"), r.file) for i, v in enumerate(q0_raw))
    dq0 = r.numbers("dq0", [0.0] * n, length=n)
    spec = RobotSpec(lengths=lengths, masses=masses, q0=q0, dq0=dq0, inertias=inertias, com=com,
                     gravity=r.number("gravity", 0.0, low=0.0),
                     link_width=r.number("link_width", 0.0, low=0.0))
    r.done()
    return spec


def _trajectory(r: _Reader, dim: int = 2) -> TrajectorySpec:
    spec = TrajectorySpec(
        kind=r.string("kind", "line", choices=("line",)),
        start=_point(r, "start", dim=dim), end=_point(r, "end", dim=dim),
        duration=r.number("duration", low=0.0, strict=True, required=True),
        profile=r.string("profile", "linear", choices=PROFILES),
        approach=r.number("approach", 0.0, low=0.0),
        orientation=r.string("orientation", "free", choices=ORIENTATIONS),
    )
    if spec.orientation == "hold" and dim != 3:
        raise r.fail("orientation", "\"hold\" needs a spatial arm ([robot] model or urdf); "
                     "a planar arm's task is its end-effector position")
    if "blend" in r.table:
        blend = r.number("blend", low=0.0)
        if spec.profile != "linear":
            raise r.fail("blend", f"only a \"linear\" profile blends (\"{spec.profile}\" "
                         "starts and stops at rest already)")
        if blend > spec.duration / 2:
            raise r.fail("blend", f"must be <= duration / 2 = {spec.duration / 2:g} s, got "
                         f"{blend:g}")
        spec = replace(spec, blend=blend)
    r.done()
    return spec


def _obstacle(r: _Reader, j: int, dim: int = 2) -> ObstacleSpec:
    if dim == 3:
        return _polyhedron(r, j)
    raw = r.get("vertices", required=True)
    if not isinstance(raw, list) or not all(isinstance(v, list) for v in raw):
        raise r.fail("vertices", "expected a list of [x, y] points")
    for i, v in enumerate(raw):
        _point(r, f"vertices[{i}]", v)
    try:
        verts = check_convex_polygon("vertices", raw)
    except InputError as exc:
        raise r.fail("vertices", str(exc).removeprefix("vertices: ")) from None
    spec = ObstacleSpec(name=r.string("name", f"obstacle{j}"),
                        vertices=tuple((float(x), float(y)) for x, y in verts),
                        velocity=_point(r, "velocity", [0.0, 0.0]))
    r.done()
    return spec


def _polyhedron(r: _Reader, j: int) -> ObstacleSpec:
    """A 3D obstacle: ``vertices`` (any points: their convex hull) or a box, ``centre`` and
    ``size`` (its edge lengths along x, y, z)."""
    if "vertices" in r.table and ("centre" in r.table or "size" in r.table):
        raise r.fail("vertices", "give either vertices or a box (centre and size), not both")
    if "vertices" in r.table:
        raw = r.get("vertices")
        if not isinstance(raw, list) or not all(isinstance(v, list) for v in raw):
            raise r.fail("vertices", "expected a list of [x, y, z] points")
        pts = np.array([_point(r, f"vertices[{i}]", v, dim=3) for i, v in enumerate(raw)])
        try:
            hull = convex_hull(pts, name="vertices")
        except InputError as exc:
            raise r.fail("vertices", str(exc).removeprefix("vertices: ")) from None
        if hull.dim < 3:
            raise r.fail("vertices", f"the points span only {hull.dim} dimension(s): an "
                         "obstacle must be a solid (four points not in one plane at least)")
        verts = np.asarray(hull.vertices)
    elif "centre" in r.table or "size" in r.table:
        centre = np.array(_point(r, "centre", r.get("centre", required=True), dim=3))
        size = np.array(r.numbers("size", r.get("size", required=True), length=3, low=0.0,
                                  strict=True))
        corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5)
                            for z in (-0.5, 0.5)])
        verts = centre + corners * size
    else:
        raise r.fail("vertices", "missing (required): the obstacle's points, or a box's centre "
                     "and size")
    spec = ObstacleSpec(name=r.string("name", f"obstacle{j}"),
                        vertices=tuple(tuple(float(c) for c in v) for v in verts),
                        velocity=_point(r, "velocity", [0.0, 0.0, 0.0], dim=3))
    r.done()
    return spec


def _dataclass_table(r: _Reader, cls: type, **fixed: Any) -> Any:
    """Read every field of a dataclass of numbers from the table, defaults from the class."""
    values: dict[str, Any] = {}
    for f in fields(cls):
        if f.name in fixed:
            continue
        if f.type in ("bool",):
            values[f.name] = r.boolean(f.name, f.default)
        elif f.type in ("str",):
            values[f.name] = r.string(f.name, f.default)
        elif f.type in ("int",):
            v = r.get(f.name, f.default)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise r.fail(f.name, f"expected a whole number >= 1, got {v!r}")
            values[f.name] = v
        else:
            values[f.name] = r.number(f.name, f.default, low=0.0)
    r.done()
    return cls(**fixed, **values)


def _avoidance(r: _Reader, spatial: bool = False) -> AvoidanceSpec:
    # A spatial scene sits in metres far from the origin, where the paper's J is not a
    # distance (docs: J depends on the origin and the unit): its default is the L1 distance.
    spec = AvoidanceSpec(
        enabled=r.boolean("enabled", True),
        metric=r.string("metric", "l1" if spatial else "describing", choices=METRICS),
        j_min=r.number("j_min", AvoidanceSpec.j_min, low=0.0, strict=True),
        band=r.number("band", AvoidanceSpec.band, low=0.0, strict=True),
        law=r.string("law", AvoidanceSpec.law, choices=LAWS),
        margin=r.number("margin", AvoidanceSpec.margin, low=0.0, strict=True),
        self_collision=r.boolean("self_collision", spatial),
    )
    if spec.margin >= 1.0:
        raise r.fail("margin", f"must be in (0, 1), got {spec.margin:g}")
    if spec.self_collision and not spatial:
        raise r.fail("self_collision", "only spatial arms avoid their own links (a planar "
                     "arm's links move in one plane)")
    if spec.metric == "describing" and spec.j_min >= 2.0:
        raise r.fail("j_min", "the paper's J never exceeds 2: j_min must be < 2")
    if spec.band > 1.0:
        raise r.fail("band", f"must be in (0, 1], got {spec.band:g}")
    r.done()
    return spec


def _control(r: _Reader, spatial: bool = False) -> ControlSpec:
    spec = _dataclass_table(r, ControlSpec)
    if spatial and "frequency" not in r.table:
        spec = replace(spec, frequency=SPATIAL_FREQUENCY)
    if spatial and "clearance_smoothing" not in r.table:
        spec = replace(spec, clearance_smoothing=SPATIAL_CLEARANCE_SMOOTHING)
    if not spec.clearance_smoothing >= 0:
        raise r.fail("clearance_smoothing", f"must be >= 0 (tracking time constants), got "
                     f"{spec.clearance_smoothing:g}")
    for name in ("rate_hz", "frequency", "damping_ratio", "weight_ratio"):
        if getattr(spec, name) <= 0:
            raise r.fail(name, f"must be > 0, got {getattr(spec, name):g}")
    return spec


# The tables and keys of a problem file's top level.
TOP_KEYS = ("name", "description", "length_unit", "robot", "trajectory", "obstacles",
            "avoidance", "joint_limits", "control", "simulation")


def from_dict(data: Mapping[str, Any], *, source: str = "<dict>") -> Problem:
    """Validate a problem given as a dict with the file's layout (see the README's schema)."""
    top = _Reader(data, "", source)
    if isinstance(data, Mapping) and "base" in data and "robot" not in data:
        raise top.fail("base", "this is a sweep file (it names a base problem), not a "
                       "problem: run it with planner sweep")
    unknown = sorted(set(data) - set(TOP_KEYS)) if isinstance(data, Mapping) else []
    if unknown:  # first: a misspelt [avoidance] would otherwise read as a missing j_min
        raise top.fail(unknown[0], unknown_key(unknown[0], set(TOP_KEYS)))
    name = top.get("name", required=True)
    if not isinstance(name, str) or not name.strip():
        raise top.fail("name", "expected a non-empty string")
    description = top.string("description", "")
    unit = top.string("length_unit", "m", choices=tuple(UNITS))
    robot = _robot(_Reader(top.get("robot", required=True), "robot", source))
    dim, spatial = robot.dim, isinstance(robot, SpatialRobotSpec)
    trajectory = _trajectory(_Reader(top.get("trajectory", required=True), "trajectory", source),
                             dim)
    raw_obstacles = top.get("obstacles", [])
    if not isinstance(raw_obstacles, list):
        raise top.fail("obstacles", "expected an array of tables ([[obstacles]])")
    obstacles = tuple(_obstacle(_Reader(o, f"obstacles[{j}]", source), j, dim)
                      for j, o in enumerate(raw_obstacles))
    raw_avoidance = top.get("avoidance", {})
    avoidance = _avoidance(_Reader(raw_avoidance, "avoidance", source), spatial)
    if avoidance.enabled and not obstacles and not avoidance.self_collision:
        avoidance = replace(avoidance, enabled=False)
    if avoidance.enabled and "j_min" not in raw_avoidance:
        raise ProblemFileError(source, "avoidance.j_min", _j_min_missing(
            avoidance.metric, unit, None if spatial else robot.lengths, bool(obstacles)))
    limits_r = _Reader(top.get("joint_limits", {}), "joint_limits", source)
    if limits_r.table and not spatial:
        raise top.fail("joint_limits", "only spatial arms have joint limits (a planar arm's "
                       "joints turn freely)")
    joint_limits = JointLimitSpec(
        enabled=limits_r.boolean("enabled", spatial),
        threshold=limits_r.number("threshold", JointLimitSpec.threshold, low=0.0, strict=True))
    limits_r.done()
    control = _control(_Reader(top.get("control", {}), "control", source), spatial)
    sim_r = _Reader(top.get("simulation", {}), "simulation", source)
    total = trajectory.approach + trajectory.duration
    sim = _dataclass_table(sim_r, SimulationSpec,
                           duration=sim_r.number("duration", total, low=0.0, strict=True))
    top.done()
    problem = Problem(name=name, description=description, length_unit=unit, robot=robot,
                      trajectory=trajectory, obstacles=obstacles, avoidance=avoidance,
                      control=control, simulation=sim, source=source, joint_limits=joint_limits)
    _check_scene(problem)
    return problem


def _j_min_missing(metric: str, unit: str, lengths: tuple[float, ...] | None,
                   obstacles: bool = True) -> str:
    """Why a scene with obstacles (or a spatial arm's self-collision avoidance, ``obstacles``
    False) must state its threshold, and a value that would make sense:
    5% of the mean link length (the paper's J_min = 0.05 keeps about 5 mm with 100 mm links);
    for a spatial arm (``lengths`` None) 3 cm, the bundled Panda scenes' value."""
    if lengths is None:
        hint = 0.03 / UNITS[unit]
        suggestion = (f"j_min = {hint:g} ({unit}: what the bundled Panda scenes keep; the "
                      "bodies' convex sets stand off their meshes by up to ~2 cm more)")
    else:
        mean = sum(lengths) / len(lengths)
        hint = float(f"{0.05 * mean:.1g}")
        suggestion = f"j_min = {hint:g} ({unit}: 5% of the mean link length, {mean:g} {unit})"
    if metric == "describing":
        return ("missing; a scene with obstacles must state its threshold. With metric = "
                "\"describing\" (the default) j_min is the paper's dimensionless J, whose "
                "meaning depends on the unit and on where the scene sits (the paper's scenes "
                "use 0.05, in mm); a distance means the same everywhere: metric = "
                f"\"distance\", {suggestion}")
    if not obstacles:  # only a spatial arm avoids with no obstacles: its own bodies
        return (f"missing; self-collision avoidance is on (avoidance.self_collision, the default "
                f"for spatial arms), so j_min, the clearance its bodies keep from each other, "
                f"must be stated: with metric = \"{metric}\" a length in {unit}, for example "
                f"{suggestion}; or set avoidance.self_collision = false")
    return (f"missing; with metric = \"{metric}\" j_min is the clearance to keep, a length in "
            f"{unit}: for example {suggestion}")


def _check_scene(problem: Problem) -> None:
    """Reject scenes no controller can start: an arm inside an obstacle, a line out of reach
    (and, for a spatial arm, a start pose outside its joint limits)."""
    src, rb = problem.source, problem.robot
    try:
        arm = build_arm(problem)
    except InputError as exc:  # e.g. "inertias: link 4 has no inertia about its joint ..."
        key, _, what = str(exc).partition(": ")
        if isinstance(rb, SpatialRobotSpec) and rb.urdf is not None and (
                key.endswith((".urdf", ".srdf")) or "/" in key):
            # the description file's own message, which opens with its path: that file
            key, what = ("srdf" if key.endswith(".srdf") else "urdf"), str(exc)
        raise ProblemFileError(src, f"robot.{key}", what) from None
    except ImportError as exc:  # a named robot without example-robot-data
        raise ProblemFileError(src, "robot.model", str(exc)) from None
    if isinstance(rb, SpatialRobotSpec):
        _check_spatial_scene(problem, arm)
        return
    links = [v / problem.scale for v in arm.link_vertices(np.asarray(rb.q0))]
    for j, obs in enumerate(problem.obstacles):
        for i, link in enumerate(links):
            if convex_hulls_intersect(link, obs.vertices_at(0.0), tol=0.0):
                raise ProblemFileError(src, f"obstacles[{j}].vertices",
                                       f"overlaps link {i + 1} of the arm (numbered from 1 "
                                       "at the base) at t = 0 (robot.q0)")
    _check_start_gap(problem, arm, sum(rb.lengths) / rb.n)
    reach = sum(rb.lengths)
    for key in ("start", "end"):
        point = np.asarray(getattr(problem.trajectory, key))
        if np.linalg.norm(point) > reach * (1 - 1e-9):
            raise ProblemFileError(src, f"trajectory.{key}",
                                   f"outside the workspace: |X| = {np.linalg.norm(point):g} > "
                                   f"reach {reach:g} {problem.length_unit}")


def _check_start_gap(problem: Problem, arm: PlanarArm | SpatialArm, mean: float) -> None:
    """With no approach, the line must start where q0 puts the end effector (``mean``: the
    mean link length in the problem's unit)."""
    tr, rb = problem.trajectory, problem.robot
    x0 = arm.end_effector(np.asarray(rb.q0)) / problem.scale
    gap = float(np.linalg.norm(x0 - np.asarray(tr.start)))
    if tr.approach == 0.0 and gap > START_GAP * mean:
        where = ", ".join(f"{c:.6g}" for c in x0)
        raise ProblemFileError(problem.source, "trajectory.start", (
            f"{gap:.3g} {problem.length_unit} from where robot.q0 puts the end effector "
            f"({where}): X_d(0) would jump there at t = 0 (a torque spike). "
            "Set trajectory.approach (s) to move there first, or start the line at the end "
            f"effector (allowed gap {START_GAP:.0%} of the mean link, "
            f"{START_GAP * mean:.3g} {problem.length_unit})"))


def _check_spatial_scene(problem: Problem, arm: SpatialArm) -> None:
    """A spatial arm's start: q0 has one angle per joint, inside the URDF's limits; no
    obstacle overlaps a body's convex set (the controller's, which contains the collision
    mesh) at t = 0; the line's ends lie within the chain's reach of its first joint."""
    from planner.geometry import polyhedra_intersect

    src, rb, unit = problem.source, problem.robot, problem.length_unit
    if rb.n != arm.n:
        tip_joint = arm.chain.links[arm.tip][0]
        after = arm.joint_names[tip_joint + 1 :]  # a gripper's joint, say: moves no tip
        hint = "" if not after else (
            f"; {', '.join(after)} {'does' if len(after) == 1 else 'do'} not move the tip "
            f"{arm.tip!r}: to leave {'it' if len(after) == 1 else 'them'} out, set "
            f"robot.fixed_joints = {{ {', '.join(f'{a} = 0.0' for a in after)} }}")
        raise ProblemFileError(src, "robot.q0", f"expected {arm.n} angles (joints "
                               f"{', '.join(arm.joint_names)}), got {rb.n}{hint}")
    q0 = np.asarray(rb.q0)
    low, high = arm.limits.lower, arm.limits.upper
    for i, name in enumerate(arm.joint_names):
        if not low[i] <= q0[i] <= high[i]:
            raise ProblemFileError(src, f"robot.q0[{i}]", f"{q0[i]:g} rad is outside joint "
                                   f"{name}'s limits [{low[i]:g}, {high[i]:g}] rad")
    bodies = arm.link_vertices(q0)
    for j, obs in enumerate(problem.obstacles):
        verts = obs.vertices_at(0.0) * problem.scale
        for b, body in enumerate(bodies):
            if polyhedra_intersect(body, verts):
                raise ProblemFileError(src, f"obstacles[{j}]", f"overlaps body "
                                       f"{arm.bodies[b]} of the arm at t = 0 (robot.q0; the "
                                       "body's convex set, which contains its collision mesh)")
    if problem.avoidance.self_collision:
        for a, b in arm.self_collision_pairs:
            if polyhedra_intersect(bodies[a], bodies[b]):
                raise ProblemFileError(src, "robot.q0", f"bodies {arm.bodies[a]} and "
                                       f"{arm.bodies[b]} overlap at q0 (their convex sets, "
                                       "which contain the meshes and can meet where the "
                                       "meshes do not), and avoidance.self_collision is on: "
                                       "an SRDF (robot.srdf) that disables the pairs that "
                                       "never collide leaves them out, or start elsewhere")
    if not arm.reach > 0:
        raise ProblemFileError(src, "robot.tip", f"no joint moves {arm.tip!r}: the end "
                               "effector must be a link that a moving joint carries (the "
                               "URDF's last link of the chain, or one between)")
    _check_start_gap(problem, arm, arm.reach / arm.n / problem.scale)
    shoulder = arm.joint_positions(q0)[0]
    for key in ("start", "end"):
        point = np.asarray(getattr(problem.trajectory, key)) * problem.scale
        gap = float(np.linalg.norm(point - shoulder))
        if gap > arm.reach * (1 - 1e-9):
            raise ProblemFileError(src, f"trajectory.{key}", (
                f"out of reach: {gap / problem.scale:g} {unit} from the first joint "
                f"({', '.join(f'{c / problem.scale:g}' for c in shoulder)}) but the chain "
                f"reaches {arm.reach / problem.scale:g} {unit}"))


def build_arm(problem: Problem) -> PlanarArm | SpatialArm:
    """The plant's arm in SI units: a :class:`~planner.robots.PlanarArm` (lengths scaled by
    ``problem.scale``) or a :class:`~planner.robots.SpatialArm` from the problem's URDF.

    Arms are immutable, so one is built per distinct robot and reused (building the CasADi
    model takes tens of milliseconds for a planar arm, 1-2 s for the Panda's hulls).
    """
    if isinstance(problem.robot, SpatialRobotSpec):
        return spatial_arm(problem.robot, problem.simulation.substeps)
    args, kwargs = _arm_arguments(problem)
    return cached_arm(*args, **kwargs)


def spatial_arm(spec: SpatialRobotSpec, substeps: int = 1) -> SpatialArm:
    """The :class:`~planner.robots.SpatialArm` of a spec, built once per process."""
    if spec.model is not None:
        return named_arm(spec.model, tip=spec.tip, gravity=spec.gravity,
                         hull_vertices=spec.hull_vertices, rk4_substeps=substeps)
    return _urdf_arm(spec.urdf, spec.tip, spec.srdf, spec.fixed_joints, spec.package_dirs,
                     spec.gravity, spec.hull_vertices, substeps)


@functools.lru_cache(maxsize=16)
def _urdf_arm(urdf, tip, srdf, fixed, dirs, gravity, hull_vertices, substeps) -> SpatialArm:
    return SpatialArm(urdf, tip=tip, srdf=srdf, fixed_joints=dict(fixed), gravity=gravity,
                      hull_vertices=hull_vertices, rk4_substeps=substeps, package_dirs=dirs)


def _arm_arguments(problem: Problem) -> tuple[tuple, dict]:
    """PlanarArm arguments of a problem, in SI (shared with the problem loader's checks)."""
    rb, s = problem.robot, problem.scale
    return (tuple(v * s for v in rb.lengths), tuple(rb.masses)), dict(
        inertias=rb.inertias, com=None if rb.com is None else tuple(v * s for v in rb.com),
        gravity=rb.gravity, link_width=rb.link_width * s,
        rk4_substeps=problem.simulation.substeps)


# --------------------------------------------------------------------------- files


def bundled_dir() -> Path:
    """The folder of the bundled problems: ``planner/problems`` in an installed wheel,
    ``problems/`` at the top of the checkout this package runs from (an editable install or a
    plain checkout), else ``./problems`` in the working directory."""
    here = Path(__file__).resolve().parent
    for folder in (here / "problems", here.parent / "problems"):
        if folder.is_dir():
            return folder
    return Path.cwd() / "problems"


def bundled_problems(spatial: bool | None = None) -> dict[str, Path]:
    """Bundled problem names (file stem with '_' as '-') and their paths; ``spatial`` True or
    False keeps only the spatial (a ``[robot]`` with ``model`` or ``urdf``) or the planar ones
    (read from the files' ``[robot]`` tables, without loading them)."""
    folder = bundled_dir()
    if not folder.is_dir():
        return {}
    found = {p.stem.replace("_", "-"): p for p in sorted(folder.glob("*.toml"))}
    if spatial is None:
        return found
    return {name: path for name, path in found.items() if _spatial_file(path) == spatial}


def problem_listing(paths: Mapping[str, Path]) -> dict[str, tuple[str, str | None]]:
    """Each problem's description and what it needs that is not installed (``None``: it runs
    here), read from the files without loading them: listing must not need the 3D stack,
    nor build a spatial arm (seconds) to print one line."""
    spatial_missing = None
    if any(_spatial_file(path) for path in paths.values()):
        from importlib import metadata, util

        try:  # a data wheel (cmeel): a distribution, not an importable module
            metadata.distribution("example-robot-data")
            robots = True
        except metadata.PackageNotFoundError:
            robots = False
        if not robots or util.find_spec("pinocchio") is None or util.find_spec("coal") is None:
            spatial_missing = 'pip install "planner[spatial]"'
    listing = {}
    for name, path in paths.items():
        try:
            description = tomllib.loads(path.read_text(encoding="utf-8")).get("description", "")
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ProblemFileError(str(path), "(syntax)", f"cannot be read: {exc}") from None
        listing[name] = (str(description), spatial_missing if _spatial_file(path) else None)
    return listing


def _spatial_file(path: Path) -> bool:
    try:
        robot = tomllib.loads(path.read_text(encoding="utf-8")).get("robot", {})
    except (OSError, tomllib.TOMLDecodeError):
        return False
    return isinstance(robot, Mapping) and ("model" in robot or "urdf" in robot)


def resolve(path_or_name: str | Path) -> Path:
    """A path to a problem file, or the path of a bundled problem by name."""
    path = Path(path_or_name)
    if path.suffix == ".toml" or path.exists():
        if path.is_dir():
            raise InputError(f"problem: {str(path)!r} is a folder, not a problem file")
        if not path.is_file():
            raise InputError(f"problem: no such file {str(path)!r}")
        return path
    bundled = bundled_problems()
    if str(path_or_name) in bundled:
        return bundled[str(path_or_name)]
    names = ", ".join(bundled) or "none found"
    raise InputError(f"problem: {str(path_or_name)!r} is neither a file nor a bundled problem "
                     f"(bundled: {names})")


def load(path_or_name: str | Path) -> Problem:
    """Load and validate a problem file, or a bundled problem by name (``planner problems``).

    Raises:
        InputError: no such file or name.
        ProblemFileError: the file is not valid TOML or breaks the schema (``file: key: what``).
    """
    path = resolve(path_or_name)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"problem: cannot read {str(path)!r}: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemFileError(str(path), "(syntax)", f"not valid TOML: {exc}") from None
    return from_dict(data, source=str(path))
