"""Offline rollout: the configuration controller against the full Lagrangian plant.

:func:`rollout` is a pure function of a :class:`~planner.problem.Problem`: it builds the arm,
the controller (fresh adaptation states and solver workspaces) and the plant, and runs the
controller at ``control.rate_hz`` with the torque held between samples (zero-order hold), the
plant H(q) qdd + l + g = T (eq. 4) integrated by RK4 with ``simulation.substeps`` substeps per
sample. The result, a :class:`Trajectory`, holds one row per control sample.

The ``clearance`` column and the collision verdict come from :func:`planner.geometry.
planar_clearance`, a closed-form polygon distance that shares nothing with the J or D the
controller used.
"""

from __future__ import annotations

import csv
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from planner._casadi import Buffered
from planner._io import atomic_write
from planner.control import ConfigurationController, Gains, LinePath, TaskSpace
from planner.errors import InputError
from planner.geometry import planar_clearance
from planner.plant import plant_step
from planner.problem import Problem, build_arm
from planner.robots import PlanarArm
from planner.self_pairs import problem_self_pairs

__all__ = ["Contact", "Summary", "Trajectory", "build_arm", "build_controller", "read_csv_header",
           "rollout", "write_csv"]

FloatArray = NDArray[np.float64]


def plant_function(problem: Problem):
    """The problem's plant step (:func:`planner.plant.plant_step`), built once per arm (arms
    are built once per robot, :func:`planner.problem.build_arm`): scenes of one robot share
    it (a planar plant takes 30-80 ms to build, as much as the rest of a reused setup)."""
    comp = problem.spatial and problem.robot.gravity_compensation
    return _plant_of(build_arm(problem), bool(comp))


@functools.lru_cache(maxsize=16)
def _plant_of(arm, gravity_compensation: bool):
    return plant_step(arm, gravity_compensation=gravity_compensation)


def shape_key(problem: Problem) -> str:
    """The problem's shape: its description with every number that is an input of the
    control step's Functions (:mod:`planner.parameters`) left out, so that two problems of
    one shape share one set of Functions and one compiled library.

    Left out: the desired line's start, end, duration and, but for whether there is one,
    approach and blend; every gain (``[control]``; whether a posture hold and the
    self-motion brake's filter exist stays);
    ``j_min``, ``band``, ``margin`` and the joint-limit threshold; the obstacles' vertices
    and velocities (their counts stay) and ``q0`` (the start pose, the approach's origin and
    the posture reference are inputs; a held orientation is not);
    names, descriptions and durations, which no Function reads. Everything else (the arm,
    the unit, the metric and law, the plant and its substeps) is part of the shape, and so
    are a spatial arm's avoided self pairs: which pairs those are depends on ``j_min``
    (:mod:`planner.self_pairs`), so the key names the resulting pair list.
    """
    tr, av, ctl = problem.trajectory, problem.avoidance, problem.control
    blend = tr.resolved_blend(ctl.frequency)
    shape = replace(
        problem, name="", description="", source="",
        trajectory=replace(tr, start=len(tr.start), end=len(tr.end), duration=1.0,
                           approach=float(tr.approach > 0), blend=float(blend > 0)),
        avoidance=replace(av, j_min=1.0, band=1.0, margin=0.5),
        control=replace(ctl, **{f: 1.0 for f in ctl.__dataclass_fields__
                                if f not in ("posture", "clearance_smoothing")},
                        posture=float(ctl.posture > 0),
                        clearance_smoothing=float(ctl.clearance_smoothing > 0)),
        simulation=replace(problem.simulation, duration=1.0),
        joint_limits=replace(problem.joint_limits, threshold=1.0))
    robot = problem.robot
    if not problem.spatial or tr.orientation != "hold":
        robot = replace(robot, q0=(0.0,) * len(robot.q0), dq0=(0.0,) * len(robot.dq0))
    else:
        robot = replace(robot, dq0=(0.0,) * len(robot.dq0))
    obstacles = tuple(replace(o, name="", vertices=len(o.vertices), velocity=len(o.velocity))
                      for o in problem.obstacles)
    chosen = problem_self_pairs(problem, build_arm(problem)) if problem.spatial else None
    pairs = "" if chosen is None else f" self_pairs={chosen.kept!r}"
    return repr(replace(shape, robot=robot, obstacles=obstacles)) + pairs


# The Functions of each problem shape and engine built in this process (they hold no
# state and read every scene number as an input): a sweep's worker builds each once.
_SHAPES: dict[tuple[str, str], tuple] = {}
_SHAPES_KEPT = 16


def clear_functions() -> None:
    """Forget the Functions built in this process (as a new process starts)."""
    _SHAPES.clear()


def _functions(problem: Problem, engine: str):
    """The CasADi Functions of a problem's loop, built once per shape and engine
    (:func:`shape_key`) in a process: (kinematics, law) for the controller and, unless the
    engine is "plain" or the problem cannot be fused, the fused step's; and where they came
    from: "built" (here, now; compiled engines: compiled now), "loaded" (a compiled library
    on disk, built by an earlier process) or "reused" (built earlier in this process)."""
    from planner.step import FusedStep, function_names, library_key, load_library

    shape = shape_key(problem)
    hit = _SHAPES.get((shape, engine))
    if hit is not None:
        return (*hit[:2], "reused")
    arm = build_arm(problem)
    ctl = build_controller(problem, arm, functions=None)
    law = (ctl.kinematics.function, ctl.law)
    fusable = ctl.clearance is not None and ctl.clearance.metric != "distance"
    wanted = engine in ("fused", "compiled", "horizon") or (engine == "auto" and fusable)
    fused, origin = None, "built"
    if wanted:
        compiled = engine in ("compiled", "horizon")
        block = HORIZON_BLOCK if engine == "horizon" else 0
        key = library_key(shape, f"block={block}") if compiled else None
        names = function_names(arm, block)
        fused = load_library(key, names) if key is not None and fusable else None
        if fused is not None:
            origin = "loaded"
        else:  # built (and, compiled, cached on disk for the next process)
            fused = FusedStep(arm, ctl, compiled=compiled, block=block, library_key=key,
                              plant_function=plant_function(problem)).functions
        fused = tuple(fused)
    if len(_SHAPES) >= _SHAPES_KEPT:
        _SHAPES.pop(next(iter(_SHAPES)))
    _SHAPES[(shape, engine)] = (law, fused)
    return law, fused, origin


def build_controller(problem: Problem, arm: PlanarArm, *, avoid: bool | None = None,
                     functions=None) -> ConfigurationController:
    """The configuration controller of a problem (gains resolved for its arm).

    A spatial arm's gains scale with the mass its joints move (``arm.masses``, the URDF's
    links) and its reach; every arm's joint-space dampers and springs are capped by its
    joints' least effective inertia (``arm.least_joint_inertia()``, read once from the model:
    see :meth:`Gains.for_arm`). A spatial arm also gets the posture hold (``control.posture``)
    at q0, its joint-limit channels (``joint_limits``, kept also with avoidance off: they are
    the arm's, not the scene's) and, with ``trajectory.orientation = "hold"``, the 6-D task
    that keeps q0's hand orientation, and its URDF's effort limits for the law's anti-windup
    (:func:`planner.control.control_law`) and, with the joint-limit channels, its velocity
    limits (:class:`planner.control.JointSpeedLimits`). Its self pairs are those its joints
    can hold at ``avoidance.j_min`` (:func:`planner.self_pairs.problem_self_pairs`: a pair
    whose J stays below j_min in every sampled pose, or is below it at q0, is left to the
    mesh check).
    """
    s = problem.scale
    tr = problem.trajectory
    q0 = np.asarray(problem.robot.q0, dtype=float)
    x0 = arm.end_effector(q0)
    path = LinePath(np.asarray(tr.start) * s, np.asarray(tr.end) * s, tr.duration, tr.profile,
                    tr.approach, x0, blend=tr.resolved_blend(problem.control.frequency))
    spatial = problem.spatial
    masses = arm.masses if spatial else problem.robot.masses
    gains = Gains.for_arm(float(np.sum(masses)), arm.reach,
                          problem.control if spatial else replace(problem.control, posture=0.0),
                          arm.n, joint_inertia=arm.least_joint_inertia())
    task = TaskSpace()
    if spatial and tr.orientation == "hold":
        task = TaskSpace(arm.end_effector_rotation(q0), arm.reach / arm.n)
    av = problem.avoidance
    chosen = problem_self_pairs(problem, arm)
    return ConfigurationController(
        arm, path, gains,
        obstacles=[(np.asarray(o.vertices), np.asarray(o.velocity)) for o in problem.obstacles],
        metric=av.metric, j_min=av.j_min, band=av.band, law=av.law, margin=av.margin,
        avoid=av.enabled if avoid is None else avoid, scale=s, functions=functions,
        task_space=task, posture=q0 if spatial else None,
        self_collision=spatial and av.self_collision,
        joint_limits=((arm.limits.lower, arm.limits.upper, problem.joint_limits.threshold)
                      if spatial and problem.joint_limits.enabled else None),
        self_pairs=None if chosen is None else chosen.kept,
        effort=arm.limits.effort if spatial else None,
        speed_limits=(arm.limits.velocity if spatial and problem.joint_limits.enabled
                      else None),
    )


@dataclass(frozen=True)
class Contact:
    """A link that touched an obstacle (geometric clearance <= 0) in a run.

    ``link`` is numbered from 1 at the base, as in the paper, the CSV's columns (q1 .. qn) and
    every message (the API's index is ``link - 1``); ``obstacle`` is the obstacle's name and
    ``obstacle_index`` its position in ``problem.obstacles`` (from 0). ``first`` and ``last``
    are the first and last samples in contact (s), ``duration`` the time in contact (s).
    """

    link: int
    obstacle: str
    obstacle_index: int
    first: float
    last: float
    duration: float


@dataclass(frozen=True)
class Summary:
    """The numbers ``planner run`` prints (lengths in the problem's unit)."""

    min_j: float
    min_clearance: float
    collided: bool
    first_contact: float | None  # s
    rms_error: float  # after the first 0.2 s
    max_error: float
    simulated: float  # s
    wall: float  # s, the whole rollout() call
    setup: float  # s of wall before the first sample (arm, controller, engine Functions)
    status: str
    engine: str  # the engine that ran ("auto" resolved)
    # Where the run's Functions came from (planner.rollout._functions): "built" in this run
    # (compiled engines: a library compiled), "loaded" (a compiled library from disk) or
    # "reused" (built by an earlier run of the same shape in this process).
    functions: str = ""
    contacts: tuple[Contact, ...] = ()  # every link-obstacle pair that touched, first first
    gave_way: float = 0.0  # s during which the avoidance moved the end effector (yielding > 0)
    gave_way_from: float | None = None  # s, the first such sample
    min_ratio: float = math.inf  # min J / J_min
    # J / J_min at t = 0: a scene may start inside the band (only an overlap is refused), and
    # the law then holds the smaller of this and the floor, not the floor.
    start_ratio: float = math.inf
    floor: float = 0.0  # the law's stated floor of min J (0: the paper's law states none)
    settle: float = 0.2  # s: tracking errors count from here
    # Spatial arms (the mesh check, planner.verdict): inf / 0 / None for a planar arm.
    min_self_clearance: float = math.inf  # length_unit, between the arm's own bodies
    min_joint_margin: float = math.inf  # rad to the nearest joint limit (< 0: left it)
    left_limits: bool = False
    saturated: int = 0  # samples with at least one torque clipped at its effort limit
    # The largest |dq_j| / the URDF's velocity limit of joint j over the run, and that joint
    # (0.0 and "" where no joint has a finite limit: planar arms). Reported, not a failure:
    # the plant does not clip speeds (the controller brakes above 0.9, JointSpeedLimits).
    max_speed_ratio: float = 0.0
    fastest_joint: str = ""
    # Self pairs the controller does not avoid (planner.self_pairs: J below j_min in every
    # sampled pose, so no motion holds them at j_min), one line each naming the bodies and
    # the largest J; the mesh check still checks them (min_self_clearance).
    self_pairs_left_out: tuple[str, ...] = ()

    @property
    def failed(self) -> bool:
        """A collision (with an obstacle or, spatial, itself) or a joint outside its limits:
        what ``--fail-on-collision`` exits 3 on."""
        return self.collided or self.left_limits


@dataclass(frozen=True)
class Trajectory:
    """One row per control sample; lengths in ``length_unit``, angles rad, torques N m.

    ``J`` is the minimum over pairs of the controller's clearance measure (the paper's J for
    ``metric = "describing"``; the L1 or Euclidean distance in ``length_unit`` otherwise; NaN
    never: without obstacles it is +inf). ``clearance`` is the geometric minimum Euclidean
    distance between any link and obstacle, ``active`` the number of active avoidance channels.
    ``pair_clearance`` (samples, links, obstacles) is the same distance for every pair.
    ``status`` is "completed", "diverged" or "interrupted", with ``message`` saying where.
    ``yielding`` (0 to 1) says, per sample, how far the avoidance was allowed to move the end
    effector: 0 while the "nullspace" law leaves the task alone, rising to 1 where it gives the
    task up to keep the floor (under the "paper" law, 1 whenever a channel is active: eq. 12
    lets every avoidance force reach the end effector).
    ``wall_time`` is the whole :func:`rollout` call (s), ``setup_time`` the part of it before
    the first sample (building arm, controller and the engine's Functions: cached per problem
    and process, so mostly a first run's cost), ``engine`` the engine that ran.

    Spatial arms: ``x``, ``x_d`` have three columns; ``clearance`` is measured on the URDF's
    collision meshes (:mod:`planner.verdict`, coal, certified; never the controller's convex
    sets), ``self_clearance`` between the arm's own bodies, ``joint_margin`` the distance
    (rad) of the nearest joint to its nearest limit, ``saturated`` how many joints' torque
    the plant clipped at the URDF's effort limit (``tau`` is the command);
    ``clearance_pairs`` / ``self_pairs`` name the pair attaining each sample's minimum.
    The mesh check measures every ``simulation.check_stride``-th sample and every other one
    it cannot prove farther than the run's minimum (``measured``); elsewhere the two
    clearance columns hold its certified lower bound (below the true distance).
    """

    problem: Problem
    t: FloatArray
    q: FloatArray
    dq: FloatArray
    tau: FloatArray
    x: FloatArray
    x_d: FloatArray
    J: FloatArray
    clearance: FloatArray
    active: NDArray[np.int64]
    status: str = "completed"
    message: str = ""
    wall_time: float = 0.0
    setup_time: float = 0.0
    engine: str = "plain"
    functions: str = ""  # where the step's Functions came from: built, loaded or reused
    link_vertices: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    self_clearance: FloatArray = field(default_factory=lambda: np.zeros(0))
    joint_margin: FloatArray = field(default_factory=lambda: np.zeros(0))
    saturated: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    measured: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool),
                                        repr=False)
    clearance_pairs: tuple[tuple[str, str], ...] = field(default=(), repr=False)
    self_pairs: tuple[tuple[str, str], ...] = field(default=(), repr=False)
    pair_clearance: FloatArray = field(default_factory=lambda: np.zeros((0, 0, 0)), repr=False)
    spatial_contacts: tuple[Contact, ...] = field(default=(), repr=False)
    yielding: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def n(self) -> int:
        return self.q.shape[1]

    @property
    def spatial(self) -> bool:
        return self.problem.spatial

    @property
    def ok(self) -> bool:
        return self.status == "completed"

    @property
    def error(self) -> FloatArray:
        """End-effector tracking error |X_d - X| per sample, in length_unit."""
        return np.linalg.norm(self.x_d - self.x, axis=1)

    def largest_torque_step(self) -> tuple[float, int, float]:
        """(N m, joint index from 0, s): the largest change of one joint's commanded torque
        from one sample to the next, and when it arrived. A smooth law changes its torques
        little a sample at 1 kHz; a jump of a sizeable part of a joint's effort is chatter (a
        critical point or a direction switching) that a real arm's drives would pass on.
        (0, 0, 0) for fewer than two samples."""
        if self.tau.shape[0] < 2:
            return 0.0, 0, 0.0
        steps = np.abs(np.diff(self.tau, axis=0))
        k, j = np.unravel_index(int(np.argmax(steps)), steps.shape)
        return float(steps[k, j]), int(j), float(self.t[k + 1])

    @property
    def collided(self) -> bool:
        """True when some link touched an obstacle (geometric clearance <= 0), or, spatial,
        two of the arm's bodies touched."""
        own = self.self_clearance
        return bool(np.any(self.clearance <= 0.0) or (own.size and np.any(own <= 0.0)))

    @property
    def left_limits(self) -> bool:
        """True when a joint left its URDF position range (spatial arms)."""
        return bool(self.joint_margin.size and np.any(self.joint_margin < 0.0))

    def contacts(self) -> tuple[Contact, ...]:
        """Every link-obstacle pair that touched (geometric clearance <= 0), ordered by the
        time of its first contact; a spatial arm's also its self contacts (``obstacle`` the
        other body's link, ``obstacle_index`` -1), from the mesh check."""
        if self.spatial:
            return self.spatial_contacts
        if self.pair_clearance.size == 0 or self.t.size < 1:
            return ()
        dt = float(self.t[1] - self.t[0]) if self.t.size > 1 else 0.0
        touching = self.pair_clearance <= 0.0
        out = []
        for i, j in zip(*np.nonzero(touching.any(axis=0)), strict=True):
            hits = np.flatnonzero(touching[:, i, j])
            out.append(Contact(link=int(i) + 1, obstacle=self.problem.obstacles[j].name,
                               obstacle_index=int(j), first=float(self.t[hits[0]]),
                               last=float(self.t[hits[-1]]), duration=hits.size * dt))
        return tuple(sorted(out, key=lambda c: (c.first, c.link, c.obstacle_index)))

    def summary(self, settle: float | None = None) -> Summary:
        """The run's numbers; tracking errors count from ``settle`` s (default 0.2 s, a
        spatial arm's the end of the approach move if that is later)."""
        if settle is None:
            settle = 0.2
            if self.spatial:
                settle = max(settle, self.problem.trajectory.approach)
        err = self.error
        late = err[self.t >= settle] if np.any(self.t >= settle) else err
        own = self.self_clearance if self.self_clearance.size else np.full(self.t.shape,
                                                                          math.inf)
        touching = (self.clearance <= 0.0) | (own <= 0.0)
        hits = np.flatnonzero(touching)
        spatial = {}
        clearance = self.clearance
        arm = build_arm(self.problem) if self.spatial else None
        if self.spatial:
            # The least measured distances (exact where below planner.verdict.NEAR; the
            # skipped samples hold certified lower bounds, not distances).
            seen = self.measured if self.measured.size else np.ones(self.t.shape, dtype=bool)
            clearance, own = self.clearance[seen], own[seen]
            spatial = dict(
                min_self_clearance=float(np.min(own)) if own.size else math.inf,
                min_joint_margin=float(np.min(self.joint_margin)) if self.joint_margin.size
                else math.inf,
                left_limits=self.left_limits,
                saturated=int(np.count_nonzero(self.saturated)),
                **_speed_ratio(arm, self.dq))
        av = self.problem.avoidance
        chosen = problem_self_pairs(self.problem, arm) if self.spatial else None
        if chosen is not None:
            spatial["self_pairs_left_out"] = tuple(chosen.describe(arm.bodies))
        on = av.enabled and bool(self.problem.obstacles)
        gave = np.flatnonzero(self.yielding > 0.0) if self.yielding.size else np.zeros(0, int)
        dt = float(self.t[1] - self.t[0]) if self.t.size > 1 else 0.0
        return Summary(
            settle=settle, **spatial,
            min_j=float(np.min(self.J)) if self.J.size else math.inf,
            min_clearance=float(np.min(clearance)) if clearance.size else math.inf,
            collided=self.collided,
            first_contact=float(self.t[hits[0]]) if hits.size else None,
            rms_error=float(np.sqrt(np.mean(late**2))) if late.size else 0.0,
            max_error=float(np.max(late)) if late.size else 0.0,
            simulated=float(self.t[-1]) if self.t.size else 0.0,
            wall=self.wall_time, setup=self.setup_time, status=self.status, engine=self.engine,
            functions=self.functions,
            contacts=self.contacts(),
            gave_way=gave.size * dt, gave_way_from=float(self.t[gave[0]]) if gave.size else None,
            min_ratio=float(np.min(self.J)) / av.j_min if self.J.size else math.inf,
            start_ratio=float(self.J[0]) / av.j_min if self.J.size else math.inf,
            floor=(1.0 - av.margin) if on and av.law != "paper" else 0.0,
        )

    def columns(self) -> list[str]:
        n = self.n
        head = (["t"] + [f"q{i + 1}" for i in range(n)] + [f"dq{i + 1}" for i in range(n)]
                + [f"tau{i + 1}" for i in range(n)])
        if self.spatial:
            return head + ["x", "y", "z", "x_d", "y_d", "z_d", "J", "clearance",
                           "self_clearance", "joint_margin", "saturated", "yielding", "active"]
        return head + ["x", "y", "x_d", "y_d", "J", "clearance", "yielding", "active"]

    def rows(self) -> FloatArray:
        if self.spatial:
            return np.column_stack([self.t, self.q, self.dq, self.tau, self.x, self.x_d,
                                    self.J, self.clearance, self.self_clearance,
                                    self.joint_margin, self.saturated, self.yielding,
                                    self.active])
        return np.column_stack([self.t, self.q, self.dq, self.tau, self.x, self.x_d, self.J,
                                self.clearance, self.yielding, self.active])

    def to_csv(self, path: str | Path) -> Path:
        """Write the CSV atomically (a temporary file moved into place); returns the path."""
        return write_csv(self, path)


CSV_READ = 'pandas.read_csv(path, comment="#")'
"""The one call that reads a trajectory CSV into a DataFrame (its ``#`` lines are metadata)."""


def csv_header(traj: Trajectory) -> list[str]:
    """The ``# key: value`` lines that open a trajectory CSV: what was run, and the units.

    The values are one line each; ``problem`` is the problem's name and ``source`` its file.
    ``units`` gives every column's unit (the lengths in the problem's ``length_unit``).
    """
    from planner import __version__

    p, unit, av = traj.problem, traj.problem.length_unit, traj.problem.avoidance
    measure = {"describing": "the paper's J, dimensionless", "l1": f"L1 distance, {unit}",
               "distance": f"Euclidean distance, {unit}"}[av.metric]
    j_min = f"{av.j_min:g}" + ("" if av.metric == "describing" else f" {unit}")
    units = ["t s"] + [f"{c}{i + 1} {u}" for c, u in (("q", "rad"), ("dq", "rad/s"),
                                                     ("tau", "N m")) for i in range(traj.n)]
    axes = ("x", "y", "z")[: p.dim]
    units += [f"{c} {unit}" for c in (*axes, *(f"{a}_d" for a in axes))]
    j_unit = "dimensionless" if av.metric == "describing" else unit
    units += [f"J {j_unit}", f"clearance {unit}"]
    if p.spatial:
        units += [f"self_clearance {unit}", "joint_margin rad", "saturated count"]
    units += ["yielding fraction", "active count"]
    lines = {
        "planner trajectory": f"planner {__version__}; read with {CSV_READ}",
        "problem": p.name,
        "description": p.description,
        "source": p.source,
        "length_unit": unit,
        "avoidance": (f"on, metric {av.metric} ({measure}), j_min {j_min}" if av.enabled
                      else "off"),
        **({"robot": (f"{p.robot.label}, {p.robot.n} joints, gravity {p.robot.gravity:g} "
                      "m/s^2 along -z" + (", compensated by the plant"
                                          if p.robot.gravity_compensation else "")),
            "clearance": ("measured on the URDF's collision meshes (coal, certified), "
                          "obstacles and the arm's own bodies, every "
                          f"{p.simulation.check_stride}th sample and wherever it could be "
                          "below the run's minimum; elsewhere a certified lower bound")}
           if p.spatial else {}),
        "engine": traj.engine,
        "status": traj.status + (f": {traj.message}" if traj.message else ""),
        "units": ", ".join(units),
    }
    return [f"# {k}: {' '.join(str(v).split())}" for k, v in lines.items()]


def read_csv_header(path: str | Path) -> dict[str, str]:
    """The ``# key: value`` lines of a trajectory CSV written by :func:`write_csv`."""
    out: dict[str, str] = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            key, _, value = line[1:].strip().partition(": ")
            out[key] = value
    return out


def write_csv(traj: Trajectory, path: str | Path) -> Path:
    """Write ``traj`` to ``path``: the old file stays untouched until the new one is complete.

    The file opens with ``#`` comment lines (:func:`csv_header`: the problem, its source, the
    length unit, the avoidance settings, every column's unit), then one header row and one row
    per control sample. ``pandas.read_csv(path, comment="#")`` reads it in one call; the csv
    module after skipping the ``#`` lines; :func:`read_csv_header` returns the metadata.
    """
    rows = traj.rows()
    last = rows.shape[1] - 1  # "active" is an integer column
    header = csv_header(traj)

    def write(tmp: str) -> None:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            fh.write("\n".join(header) + "\n")
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(traj.columns())
            for row in rows:
                w.writerow([f"{v:.10g}" for v in row[:last]] + [str(int(row[last]))])

    return atomic_write(path, write, "csv")


class _Plant:
    """x_{k+1} = plant_step(x_k, tau_k, dt) (:mod:`planner.plant`: the arm's RK4 step on the
    applied torque), on preallocated buffers."""

    def __init__(self, arm: PlanarArm, dt: float, function=None) -> None:
        self._f = Buffered(function if function is not None else plant_step(arm))
        self._f.args[2][...] = dt
        self.n = arm.n

    def __call__(self, x: FloatArray, tau: FloatArray) -> FloatArray:
        self._f.args[0][:] = x
        self._f.args[1][:] = tau
        return self._f()[0].copy()


ENGINES = ("auto", "plain", "fused", "compiled", "horizon")
# Samples per horizon call. A stale basis wastes the rest of its block (the samples after it
# are recomputed), so a block is short against the bases' lifetime (hundreds of samples on
# the bundled scenes) yet long enough that the call's overhead is shared by many samples.
HORIZON_BLOCK = 64


def rollout(problem: Problem, *, avoidance: bool | None = None,
            progress: Callable[[int, int], None] | None = None,
            engine: str = "auto") -> Trajectory:
    """Roll the configuration controller out over ``problem.simulation.duration``.

    Args:
        problem: the validated problem.
        avoidance: override ``problem.avoidance.enabled`` (``False`` for ``--no-avoidance``).
        progress: called as ``progress(k, total)`` after each sample (for a progress bar).
        engine: "plain" evaluates kinematics, LP certificate, law and plant as separate
            Functions from Python; "fused" runs :class:`planner.step.FusedStep` (one Function
            a sample while every pair's LP basis holds, daqp where one went stale; same
            math); "compiled" is "fused" code-generated to C; "horizon" runs blocks of
            ``HORIZON_BLOCK`` samples as one compiled Function (``mapaccum``), resuming after
            each sample whose basis went stale; "auto" is "fused" where it applies (an LP
            metric and at least one obstacle), "plain" otherwise. "compiled" and "horizon"
            need a C compiler; the first run of a problem compiles it (seconds), later runs
            load it from a cache. All engines give the same trajectory (tested to 1e-9).

    Returns:
        The :class:`Trajectory`. A non-finite state or torque stops the run with status
        "diverged" (the rows computed so far are kept); Ctrl-C stops it with "interrupted".
    """
    if engine not in ENGINES:
        raise InputError(f"engine: must be one of {', '.join(ENGINES)}, got {engine!r}")
    start_wall = time.perf_counter()
    if avoidance is not None:  # the trajectory records the problem as it was run
        problem = problem.with_avoidance(avoidance)
    arm = build_arm(problem)
    law_functions, fused_functions, origin = _functions(problem, engine)
    controller = build_controller(problem, arm, functions=law_functions)
    s = problem.scale
    dt = 1.0 / problem.control.rate_hz
    total = round(problem.simulation.duration / dt)
    n = arm.n
    bodies, dim = len(arm.bodies), arm.dim
    plant = _Plant(arm, dt, plant_function(problem))
    fused = None
    if fused_functions is not None:
        from planner.step import FusedStep

        fused = FusedStep(arm, controller, functions=fused_functions)
    x = np.concatenate([problem.robot.q0, problem.robot.dq0]).astype(float)
    # A spatial rollout is judged on q (planner.verdict): its vertex sets are not recorded.
    keep = 0 if problem.spatial else arm.vertices_per_link
    rec = _Recorder(total + 1, n, keep, bodies, dim, s)
    status, message = "completed", ""
    ran = "plain" if fused is None else engine if engine != "auto" else "fused"
    rec.setup(ran, time.perf_counter() - start_wall, origin)
    k = 0
    # A block that ends early wastes the rest of it, so after one the next tries wait (1, 2,
    # 4, ... samples, doubling while blocks keep ending early): a scene whose bases change
    # every few samples then runs about as the compiled engine does.
    next_block, backoff = 0, 1
    finite = False  # x is known finite (the last sample was an accepted rigid one)
    try:
        while k <= total:
            if fused is not None and fused.block and k >= next_block:
                count, outs = fused.run_block(x, k, dt, controller.state)
                count = min(count, total + 1 - k)
                if count:
                    x, k = _record_block(rec, outs, x, count, k, dt, bodies, controller)
                    finite = False
                    if progress is not None:
                        progress(k, total + 1)
                    if k > total:
                        break
                if count < fused.block // 4:
                    next_block, backoff = k + backoff, min(2 * backoff, HORIZON_BLOCK * 4)
                else:
                    backoff = 1
            t = k * dt
            # An accepted rigid sample's state and torque are finite (its Function's test).
            if not finite and not np.all(np.isfinite(x)):
                status = "diverged"
                message = f"the state became non-finite at t = {t:.4f} s (sample {k})"
                break
            out = fused(x, t, dt, controller.state) if fused is not None else None
            finite = out is not None and fused.accepted and fused.rigid
            if out is not None and (fused.accepted or np.all(out[6] <= 1.0)):
                x_next, state_next, tau, desired, active, values, _, ee, verts, yld = out
                yld = float(yld[()]) if np.ndim(yld) == 0 else float(np.ravel(yld)[0])
                controller.state = state_next.copy()
                j_min, vertices = float(values.min()), verts.reshape(bodies, -1, dim)
            else:  # the plain path; also redoes a fused sample whose certificate failed
                step = controller.step(t, x[:n], x[n:], dt)
                tau, desired, active, ee = step.torque, step.desired, step.active, \
                    step.kinematics.end_effector
                yld = step.yielding
                vertices = step.kinematics.vertices[:, :keep]
                j_min = float(np.min(step.clearance.flat()[0])) if step.clearance is not None \
                    else math.inf
                x_next = plant(x, tau) if k < total else x
            if not finite and not np.all(np.isfinite(tau)):
                status = "diverged"
                message = f"the torque became non-finite at t = {t:.4f} s (sample {k})"
                break
            rec.add(t, x, tau, ee, desired, j_min, active, vertices, yld)
            if k < total:
                x = np.array(x_next, dtype=float)
            k += 1
            if progress is not None:
                progress(k, total + 1)
    except KeyboardInterrupt:
        status, message = "interrupted", f"interrupted at t = {rec.count * dt:.4f} s"
    try:
        return rec.trajectory(problem, status, message, start_wall)
    except KeyboardInterrupt:  # the rows have no clearance without the check: none kept
        raise KeyboardInterrupt(f"during the clearance check of {rec.count} simulated samples "
                                f"(t = 0 to {max(rec.count - 1, 0) * dt:.4f} s): nothing is "
                                "kept, since that check makes the clearance column") from None


def _record_block(rec, outs, x, count, k, dt, bodies, controller):
    """Record ``count`` accepted samples of a horizon call; returns (state, next sample)."""
    x_next, state_next, tau, desired, active, values, _, ee, verts, yld = outs
    states = np.vstack([x[None], x_next[: count - 1]])
    dim = rec.dim
    rec.add_block(np.arange(k, k + count) * dt, states, tau[:count], ee[:count],
                  desired[:count], values[:count].min(axis=1), active[:count],
                  verts.reshape(x_next.shape[0], bodies, rec.vertices.shape[2], dim)[:count],
                  np.reshape(yld, (-1,))[:count])
    controller.state = state_next[count - 1].copy()
    return x_next[count - 1].copy(), k + count


class _Recorder:
    """Preallocated rows of a rollout. Lengths are recorded in metres as the controller gives
    them and put in the problem's unit (``scale`` metres each) once, by :meth:`trajectory`."""

    def __init__(self, rows: int, n: int, v: int, bodies: int | None = None, dim: int = 2,
                 scale: float = 1.0) -> None:
        self.count, self.n, self.dim, self.scale = 0, n, dim, scale
        self.engine, self.setup_time, self.functions = "plain", 0.0, ""
        self.t = np.zeros(rows)
        self.x = np.zeros((rows, 2 * n))
        self.tau = np.zeros((rows, n))
        self.ee = np.zeros((rows, dim))
        self.xd = np.zeros((rows, dim))
        self.j = np.zeros(rows)
        self.active = np.zeros(rows, dtype=np.int64)
        self.vertices = np.zeros((rows, n if bodies is None else bodies, v, dim))
        self.yielding = np.zeros(rows)

    def add(self, t, x, tau, ee, xd, j, active, vertices, yielding) -> None:
        k = self.count
        self.t[k], self.x[k], self.tau[k], self.ee[k], self.xd[k] = t, x, tau, ee, xd
        self.yielding[k] = yielding
        self.j[k], self.active[k], self.vertices[k] = j, round(float(np.ravel(active)[0])), \
            vertices
        self.count += 1

    def setup(self, engine: str, seconds: float, functions: str = "") -> None:
        self.engine, self.setup_time, self.functions = engine, seconds, functions

    def add_block(self, t, x, tau, ee, xd, j, active, vertices, yielding) -> None:
        k, c = self.count, t.shape[0]
        sl = slice(k, k + c)
        self.t[sl], self.x[sl], self.tau[sl], self.ee[sl], self.xd[sl] = t, x, tau, ee, xd
        self.yielding[sl] = yielding
        self.j[sl], self.vertices[sl] = j, vertices
        self.active[sl] = np.rint(np.reshape(active, (c, -1))[:, 0]).astype(np.int64)
        self.count += c

    def trajectory(self, problem: Problem, status: str, message: str, start_wall: float
                   ) -> Trajectory:
        """The rows so far; ``wall_time`` counts from ``start_wall`` to the end of this,
        the geometric clearance check included (it is part of every rollout)."""
        k, n, s = self.count, self.n, self.scale
        t = self.t[:k].copy()
        verts = self.vertices[:k] / s
        q, tau = self.x[:k, :n].copy(), self.tau[:k].copy()
        extra: dict = {}
        if problem.spatial:
            extra = _spatial_record(problem, t, q, tau)
            clearance = extra.pop("clearance")
        else:
            pairs = pair_clearance(problem, t, verts)
            clearance = pairs.min(axis=(1, 2)) if pairs.size else np.full(t.shape, math.inf)
            extra["pair_clearance"] = pairs
        return Trajectory(
            problem=problem, t=t, q=q, dq=self.x[:k, n:].copy(),
            tau=tau, x=self.ee[:k] / s, x_d=self.xd[:k] / s,
            J=self.j[:k].copy(), clearance=clearance, active=self.active[:k].copy(),
            status=status, message=message, wall_time=time.perf_counter() - start_wall,
            setup_time=self.setup_time, engine=self.engine, functions=self.functions,
            link_vertices=verts,
            yielding=self.yielding[:k].copy(), **extra,
        )


def _speed_ratio(arm, dq: FloatArray) -> dict:
    """``max_speed_ratio`` and ``fastest_joint`` of :class:`Summary`: max over samples and
    joints of |dq_j| / velocity_j, over the joints with a finite positive limit."""
    limit = np.asarray(arm.limits.velocity, dtype=float)
    has = np.isfinite(limit) & (limit > 0)
    if not has.any() or dq.size == 0:
        return {}
    ratio = np.where(has, np.abs(dq) / np.where(has, limit, 1.0), 0.0).max(axis=0)
    j = int(np.argmax(ratio))
    names = getattr(arm, "joint_names", None)
    return dict(max_speed_ratio=float(ratio[j]),
                fastest_joint=names[j] if names else f"joint {j + 1}")


def _spatial_record(problem: Problem, t: FloatArray, q: FloatArray, tau: FloatArray) -> dict:
    """The verdict columns of a spatial rollout (:mod:`planner.verdict`): mesh clearances in
    the problem's unit, joint-limit margins, saturation counts."""
    from planner.plant import saturated_joints
    from planner.verdict import spatial_verdict

    arm = build_arm(problem)
    s = problem.scale
    obstacles = [(np.asarray(o.vertices)[None] + t[:, None, None] * np.asarray(o.velocity)) * s
                 for o in problem.obstacles]
    verdict = spatial_verdict(problem.robot, arm, q, obstacles,
                              [o.name for o in problem.obstacles],
                              self_collision=True, stride=problem.simulation.check_stride)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    contacts = tuple(Contact(link=arm.bodies.index(body) + 1, obstacle=other,
                             obstacle_index=index, first=float(t[hits[0]]),
                             last=float(t[hits[-1]]), duration=hits.size * dt)
                     for body, other, index, hits in verdict.contacts)
    return dict(clearance=verdict.clearance / s, self_clearance=verdict.self_clearance / s,
                spatial_contacts=contacts,
                joint_margin=verdict.joint_margin,
                saturated=saturated_joints(arm, q, tau,
                                           gravity_compensation=problem.robot.
                                           gravity_compensation),
                clearance_pairs=verdict.pair, self_pairs=verdict.self_pair,
                measured=verdict.measured)


def geometric_clearance(problem: Problem, t: FloatArray, link_vertices: FloatArray
                        ) -> FloatArray:
    """Minimum Euclidean distance (length_unit) between any link and obstacle at each time.

    ``link_vertices`` is (N, n, v, 2) in length_unit. +inf without obstacles.
    """
    pairs = pair_clearance(problem, t, link_vertices)
    return pairs.min(axis=(1, 2)) if pairs.size else np.full(t.shape, math.inf)


def pair_clearance(problem: Problem, t: FloatArray, link_vertices: FloatArray) -> FloatArray:
    """Euclidean distance (length_unit) of every link to every obstacle, (N, n, K): closed
    form (:func:`planner.geometry.planar_clearance`), nothing shared with the controller."""
    n = link_vertices.shape[1] if link_vertices.ndim == 4 else 0
    out = np.full((t.size, n, len(problem.obstacles)), math.inf)
    if t.size == 0 or n == 0:
        return out
    for j, obs in enumerate(problem.obstacles):
        verts = np.asarray(obs.vertices)[None] + t[:, None, None] * np.asarray(obs.velocity)
        out[:, :, j] = planar_clearance(link_vertices, verts[:, None])
    return out
