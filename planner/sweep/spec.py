"""Sweep files: a base problem, the factors to vary as grids and as seeded random draws, in TOML.

:func:`load_sweep` reads and validates a sweep file (or a bundled sweep by name, see
:func:`bundled_sweeps`) into a frozen :class:`SweepSpec`; :func:`sweep_from_dict` does the same
for a dict built in code. Every error is a :class:`~planner.errors.ProblemFileError` reading
``file: key: what is wrong``, raised before any scene is run.

Layout (every length in the base problem's ``length_unit``, angles in rad, gains as in the
problem file's ``[control]``)::

    name = "fig4-metrics"
    base = "paper-fig4"      # a bundled problem, or a problem file relative to this file
    seed = 2026              # the random draws; the same file and seed give the same scenes
    scenes = 1000            # random scenes; every scene runs at every grid point
    engine = "auto"          # planner.rollout.ENGINES
    chunk = 0                # scene-runs per Dask task; 0 = automatic
    max_redraws = 1000       # invalid draws in a row before the sweep gives up

    [set]                    # fixed changes to the base problem, by dotted key
    "trajectory.approach" = 0.3   # (and "obstacles" = [...] replaces the obstacle list)

    [grid]                   # every combination runs on every scene
    metric = ["describing", "l1", "distance"]
    [grid.j_min]             # j_min per metric, in its own unit (J is dimensionless;
    describing = [0.05]      #   l1 and distance are lengths)
    l1 = [5.0]
    distance = [5.0]

    [random.obstacles]       # replace the base's obstacles (keep_base = true adds to them)
    count = [1, 2]           # whole numbers, both ends included
    centre = [[150.0, 90.0], [260.0, 150.0]]   # a box [[x_min, y_min], [x_max, y_max]]
    size = [[20.0, 10.0], [80.0, 50.0]]        # [[w_min, h_min], [w_max, h_max]]
    angle = [0.0, "pi/2"]    # optional rotation about the centre (rad)
    velocity = [[-10.0, 0.0], [10.0, 0.0]]     # optional, length_unit/s

    [random.line]            # the desired line's ends, each uniform in a box
    start = [[270.0, -10.0], [290.0, 10.0]]
    end = [[260.0, 60.0], [300.0, 100.0]]
    clearance = 0.0          # the line keeps at least this far from every obstacle's sweep

    [random.robot]
    links = [3, 5]           # needs lengths, masses and q0 below
    lengths = [80.0, 120.0]  # each link uniform in the range
    masses = [0.5, 2.0]      # kg
    q0 = ["-pi/2", "pi/2"]   # each joint

    [random.control]         # any [control] key, uniform in the range
    frequency = [20.0, 60.0]

Grid factors are ``metric``, ``j_min``, ``band``, ``avoidance`` (on/off), the ``[control]`` keys
(``frequency``, ``avoidance_gain``, ...), ``substeps``, or any dotted key of the problem file
(``"simulation.duration"``). A random range ``[low, high]`` is drawn uniformly (``low == high``
fixes it). A draw that gives an invalid scene (an obstacle over the arm at t = 0, a line out of
reach, a line through an obstacle) is drawn again; the count is recorded with every row.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from planner.errors import InputError, ProblemFileError
from planner.problem import (
    METRICS,
    ControlSpec,
    from_dict,
    missing_key,
    parse_angle,
    unknown_key,
)
from planner.problem import resolve as resolve_problem

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "GRID_FACTORS",
    "LineDraw",
    "ObstacleDraw",
    "RandomDraws",
    "RobotDraw",
    "SweepSpec",
    "bundled_sweeps",
    "canonical_json",
    "load_sweep",
    "sweep_from_dict",
]

ENGINES = ("auto", "plain", "fused", "compiled", "horizon")  # planner.rollout.ENGINES (tested)

_CONTROL_KEYS = tuple(f.name for f in fields(ControlSpec))
GRID_FACTORS: dict[str, tuple[str, ...]] = {
    "metric": ("avoidance", "metric"),
    "j_min": ("avoidance", "j_min"),
    "band": ("avoidance", "band"),
    "avoidance": ("avoidance", "enabled"),
    "substeps": ("simulation", "substeps"),
    **{k: ("control", k) for k in _CONTROL_KEYS},
}
"""Short grid factor names and the problem-file key each sets."""

_TABLES = ("robot", "trajectory", "obstacles", "avoidance", "control", "simulation")


def canonical_json(value: Any) -> str:
    """JSON with sorted keys, no spaces and round-trip float reprs: the same text for the same
    value on any machine and in any process (unlike ``hash()``); NaN and inf are refused."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def digest(value: Any) -> str:
    """SHA-256 (hex) of :func:`canonical_json`."""
    return hashlib.sha256(canonical_json(value).encode()).hexdigest()


# --------------------------------------------------------------------------- the spec


Box = tuple[tuple[float, float], tuple[float, float]]  # ((x_min, y_min), (x_max, y_max))


@dataclass(frozen=True)
class ObstacleDraw:
    """Random boxes: count in [count[0], count[1]], centre and size uniform in their boxes,
    optional rotation and velocity. ``keep_base`` keeps the base problem's obstacles too."""

    count: tuple[int, int]
    centre: Box
    size: Box
    angle: tuple[float, float] | None = None
    velocity: Box | None = None
    keep_base: bool = False


@dataclass(frozen=True)
class LineDraw:
    """The desired line's start and end, each uniform in a box (None keeps the base's); the
    line keeps ``clearance`` from every obstacle's swept area or the scene is drawn again."""

    start: Box | None = None
    end: Box | None = None
    clearance: float = 0.0


@dataclass(frozen=True)
class RobotDraw:
    """The arm: number of links, each link's length and mass, each joint's q0 (uniform)."""

    links: tuple[int, int] | None = None
    lengths: tuple[float, float] | None = None
    masses: tuple[float, float] | None = None
    q0: tuple[float, float] | None = None


@dataclass(frozen=True)
class RandomDraws:
    robot: RobotDraw | None = None
    control: tuple[tuple[str, tuple[float, float]], ...] = ()
    line: LineDraw | None = None
    obstacles: ObstacleDraw | None = None

    @property
    def any(self) -> bool:
        return bool(self.robot or self.control or self.line or self.obstacles)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep. ``base_json`` is the base problem's dict (its file's layout) with the
    ``[set]`` changes applied, as canonical JSON; ``grid`` is every grid point as
    ``((factor, value), ...)`` in file order; ``digest`` identifies what the rows depend on
    (base, grid, draws, seed, engine: not the number of scenes, so a sweep can be extended and
    keeps its finished rows)."""

    name: str
    source: str
    base_name: str
    base_json: str
    seed: int
    scenes: int
    grid: tuple[tuple[tuple[str, Any], ...], ...]
    factors: tuple[str, ...]
    draws: RandomDraws
    engine: str = "auto"
    chunk: int = 0
    max_redraws: int = 1000
    description: str = ""
    digest: str = ""

    @property
    def total(self) -> int:
        """Scene-runs: scenes x grid points."""
        return self.scenes * len(self.grid)

    def base(self) -> dict[str, Any]:
        """A fresh copy of the base problem's dict."""
        return json.loads(self.base_json)

    def locate(self, run: int) -> tuple[int, int]:
        """(scene index, grid point index) of scene-run ``run``: the grid points of a scene are
        consecutive, so the first N runs are whole scenes at every grid point."""
        return divmod(run, len(self.grid))


# --------------------------------------------------------------------------- reading


class _Table:
    """Typed access to one table of the sweep file, remembering the keys read."""

    def __init__(self, value: Any, where: str, file: str) -> None:
        if not isinstance(value, Mapping):
            raise ProblemFileError(file, where or "(top level)",
                                   f"expected a table, got {type(value).__name__}")
        self.value, self.where, self.file, self.seen = value, where, file, set()

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def fail(self, name: str, what: str) -> ProblemFileError:
        return ProblemFileError(self.file, self.key(name), what)

    def get(self, name: str, default: Any = ...) -> Any:
        self.seen.add(name)
        if name not in self.value:
            if default is ...:
                raise self.fail(name, missing_key(name, self.value, self.seen))
            return default
        return self.value[name]

    def has(self, name: str) -> bool:
        return name in self.value

    def done(self) -> None:
        unknown = sorted(set(self.value) - self.seen)
        if unknown:
            raise self.fail(unknown[0], unknown_key(unknown[0], self.seen))

    def whole(self, name: str, default: Any = ..., *, low: int = 0) -> int:
        v = self.get(name, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise self.fail(name, f"expected a whole number >= {low}, got {v!r}")
        return v

    def text(self, name: str, default: Any = ...) -> str:
        v = self.get(name, default)
        if not isinstance(v, str):
            raise self.fail(name, f"expected a string, got {type(v).__name__}")
        return v

    def number(self, key: str, v: Any, *, low: float | None = None) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(key, f"expected a finite number, got {v!r}")
        if low is not None and v < low:
            raise self.fail(key, f"must be >= {low:g}, got {v:g}")
        return float(v)

    def range(self, name: str, *, low: float | None = None, angle: bool = False
              ) -> tuple[float, float]:
        v = self.get(name)
        if not isinstance(v, list) or len(v) != 2:
            raise self.fail(name, f"expected a range [low, high], got {v!r}")
        if angle:
            lo, hi = (parse_angle(x, self.key(f"{name}[{i}]"), self.file)
                      for i, x in enumerate(v))
        else:
            lo, hi = (self.number(f"{name}[{i}]", x, low=low) for i, x in enumerate(v))
        if lo > hi:
            raise self.fail(name, f"low {lo:g} > high {hi:g}")
        return lo, hi

    def int_range(self, name: str, *, low: int) -> tuple[int, int]:
        v = self.get(name)
        if (not isinstance(v, list) or len(v) != 2
                or any(isinstance(x, bool) or not isinstance(x, int) for x in v)):
            raise self.fail(name, f"expected a range of whole numbers [low, high], got {v!r}")
        if v[0] < low:
            raise self.fail(name, f"must be >= {low}, got {v[0]}")
        if v[0] > v[1]:
            raise self.fail(name, f"low {v[0]} > high {v[1]}")
        return int(v[0]), int(v[1])

    def box(self, name: str, *, low: float | None = None) -> Box:
        v = self.get(name)
        if (not isinstance(v, list) or len(v) != 2
                or not all(isinstance(p, list) and len(p) == 2 for p in v)):
            raise self.fail(name, f"expected a box [[x_min, y_min], [x_max, y_max]], got {v!r}")
        lo = tuple(self.number(f"{name}[0][{i}]", x, low=low) for i, x in enumerate(v[0]))
        hi = tuple(self.number(f"{name}[1][{i}]", x, low=low) for i, x in enumerate(v[1]))
        for i in range(2):
            if lo[i] > hi[i]:
                raise self.fail(name, f"low {lo[i]:g} > high {hi[i]:g} in coordinate {i}")
        return (lo[0], lo[1]), (hi[0], hi[1])


def _set_key(problem: dict[str, Any], path: tuple[str, ...], value: Any) -> None:
    node = problem
    for part in path[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise KeyError(part)
    node[path[-1]] = value


def _path(factor: str) -> tuple[str, ...] | None:
    if factor in GRID_FACTORS:
        return GRID_FACTORS[factor]
    parts = tuple(factor.split("."))
    if len(parts) >= 2 and parts[0] in _TABLES and parts[0] != "obstacles" and all(parts):
        return parts
    return None


def _grid(t: _Table, metric_base: str) -> tuple[tuple[str, ...], list[tuple[tuple[str, Any], ...]]]:
    """Grid factors in file order and every point; ``j_min`` may be a table keyed by metric."""
    factors: list[str] = []
    levels: dict[str, list[Any]] = {}
    per_metric: dict[str, list[float]] | None = None
    for name in t.value:
        t.seen.add(name)
        value = t.value[name]
        if _path(name) is None:
            raise t.fail(name, f"unknown grid factor (use one of {', '.join(GRID_FACTORS)}, or "
                         "a dotted problem key such as \"simulation.duration\")")
        if name == "j_min" and isinstance(value, Mapping):
            per_metric = {}
            sub = _Table(value, t.key(name), t.file)
            for metric in value:
                if metric not in METRICS:
                    raise sub.fail(metric, f"not a metric (one of {', '.join(METRICS)})")
                per_metric[metric] = list(_levels(sub, metric, sub.get(metric)))
            sub.done()
            factors.append(name)
            continue
        levels[name] = list(_levels(t, name, value))
        factors.append(name)
    mixed = set(levels.get("metric", ()))
    if per_metric is None and "j_min" in levels and "describing" in mixed and len(mixed) > 1:
        # J is dimensionless and the distances are lengths: one list cannot mean both
        raise t.fail("j_min", "a flat list crosses every level with every metric, but the "
                     "paper's J is dimensionless and l1 / distance are lengths: give the levels "
                     "per metric, as a table: [grid.j_min] describing = [0.05], l1 = [5.0], ...")
    points: list[tuple[tuple[str, Any], ...]] = []
    plain = [f for f in factors if not (f == "j_min" and per_metric is not None)]
    for combo in itertools.product(*(levels[f] for f in plain)):
        point = dict(zip(plain, combo, strict=True))
        if per_metric is None:
            points.append(tuple((f, point[f]) for f in factors))
            continue
        metric = point.get("metric", metric_base)
        if metric not in per_metric:
            raise t.fail("j_min", f"no levels for metric {metric!r} (give j_min.{metric})")
        for j in per_metric[metric]:
            point["j_min"] = j
            points.append(tuple((f, point[f]) for f in factors))
    if per_metric is not None:
        used = {dict(p).get("metric", metric_base) for p in points}
        extra = sorted(set(per_metric) - used)
        if extra:
            raise t.fail(f"j_min.{extra[0]}", "this metric is not swept (no grid point uses it)")
    return tuple(factors), points or [()]


def _levels(t: _Table, name: str, value: Any) -> list[Any]:
    if not isinstance(value, list) or not value:
        raise t.fail(name, f"expected a non-empty list of levels, got {value!r}")
    kinds = {type(v) for v in value}
    if kinds <= {int, float} and bool not in kinds:
        out: list[Any] = [float(v) if float in kinds else v for v in value]
        if any(not math.isfinite(v) for v in out):
            raise t.fail(name, "levels must be finite")
    elif len(kinds) != 1 or next(iter(kinds)) not in (str, bool, int, float):
        raise t.fail(name, "levels must be numbers, strings or booleans, all of one kind")
    else:
        out = list(value)
    if len(set(out)) != len(out):
        raise t.fail(name, f"repeated level in {value!r}")
    return out


def _draws(t: _Table, base: dict[str, Any]) -> RandomDraws:
    robot = control = line = obstacles = None
    if t.has("robot"):
        r = _Table(t.get("robot"), t.key("robot"), t.file)
        links = r.int_range("links", low=1) if r.has("links") else None
        robot = RobotDraw(
            links=links,
            lengths=r.range("lengths", low=0.0) if r.has("lengths") else None,
            masses=r.range("masses", low=0.0) if r.has("masses") else None,
            q0=r.range("q0", angle=True) if r.has("q0") else None)
        for name in ("lengths", "masses"):
            rng = getattr(robot, name)
            if rng is not None and rng[0] <= 0:
                raise r.fail(name, f"must be > 0, got {rng[0]:g}")
        if links is not None:
            for name in ("lengths", "masses", "q0"):
                if getattr(robot, name) is None:
                    raise r.fail(name, "needed when links is drawn (the base's values have the "
                                 "base's number of links)")
            for name in ("inertias", "com", "dq0"):
                if name in base.get("robot", {}):
                    raise r.fail("links", f"the base problem sets robot.{name} for "
                                 f"{len(base['robot'][name])} links; drop it to draw links")
        r.done()
    if t.has("control"):
        c = _Table(t.get("control"), t.key("control"), t.file)
        items = []
        for name in c.value:
            if name not in _CONTROL_KEYS:
                raise c.fail(name, f"not a [control] key (one of {', '.join(_CONTROL_KEYS)})")
            lo, hi = c.range(name, low=0.0)
            items.append((name, (lo, hi)))
        c.done()
        control = tuple(items)
    if t.has("line"):
        ln = _Table(t.get("line"), t.key("line"), t.file)
        line = LineDraw(start=ln.box("start") if ln.has("start") else None,
                        end=ln.box("end") if ln.has("end") else None,
                        clearance=ln.number("clearance", ln.get("clearance", 0.0), low=0.0))
        ln.done()
    if t.has("obstacles"):
        o = _Table(t.get("obstacles"), t.key("obstacles"), t.file)
        keep = o.get("keep_base", False)
        if not isinstance(keep, bool):
            raise o.fail("keep_base", f"expected true or false, got {keep!r}")
        obstacles = ObstacleDraw(
            count=o.int_range("count", low=0), centre=o.box("centre"),
            size=o.box("size", low=0.0),
            angle=o.range("angle", angle=True) if o.has("angle") else None,
            velocity=o.box("velocity") if o.has("velocity") else None, keep_base=keep)
        if min(obstacles.size[0]) <= 0:
            raise o.fail("size", "widths and heights must be > 0")
        o.done()
    t.done()
    return RandomDraws(robot=robot, control=control or (), line=line, obstacles=obstacles)


def _random_columns(draws: RandomDraws, base: dict[str, Any]) -> list[str]:
    """The row columns of the random factors, in draw order."""
    cols: list[str] = []
    if draws.robot is not None:
        rb = draws.robot
        n = rb.links[1] if rb.links else len(base["robot"]["lengths"])
        if rb.links:
            cols.append("links")
        for name, key in (("lengths", "length"), ("masses", "mass"), ("q0", "q0_")):
            if getattr(rb, name) is not None:
                cols += [f"{key}{i + 1}" for i in range(n)]
    cols += [name for name, _ in draws.control]
    if draws.line is not None:
        for end in ("start", "end"):
            if getattr(draws.line, end) is not None:
                cols += [f"{end}_x", f"{end}_y"]
    if draws.obstacles is not None:
        ob = draws.obstacles
        cols.append("obstacles")
        for j in range(ob.count[1]):
            names = ["x", "y", "w", "h"] + (["angle"] if ob.angle else []) \
                + (["vx", "vy"] if ob.velocity else [])
            cols += [f"obstacle{j + 1}_{k}" for k in names]
    return cols


def sweep_from_dict(data: Mapping[str, Any], *, source: str = "<dict>",
                    folder: str | Path | None = None) -> SweepSpec:
    """Validate a sweep given as a dict with the file's layout.

    ``folder`` is where a relative ``base`` path is looked for first (the sweep file's folder);
    a name that is no file there is a bundled problem.
    """
    top = _Table(data, "", source)
    if isinstance(data, Mapping) and "robot" in data and "base" not in data:
        raise top.fail("robot", "this is a problem file (it has a [robot] table), not a "
                       "sweep: run it with planner run, or name it as a sweep's base")
    name = top.text("name")
    if not name.strip():
        raise top.fail("name", "expected a non-empty string")
    description = top.text("description", "")
    base_name = top.text("base")
    base = _read_base(top, base_name, folder)
    base["name"] = name  # the scenes' problem name: the sweep's, so a scene's hash is its physics
    seed = top.whole("seed", 0)
    engine = top.text("engine", "auto")
    if engine not in ENGINES:
        raise top.fail("engine", f"must be one of {', '.join(ENGINES)}; got {engine!r}")
    chunk = top.whole("chunk", 0)
    max_redraws = top.whole("max_redraws", 1000, low=1)
    sets = top.get("set", {})
    if not isinstance(sets, Mapping):
        raise top.fail("set", "expected a table of dotted keys")
    for key, value in sets.items():
        if key == "obstacles":  # the whole list (e.g. [] for a scene of random obstacles only)
            base["obstacles"] = copy.deepcopy(value)
            continue
        path = _path(key) if "." in key else None
        if path is None:
            raise ProblemFileError(source, f"set.{key}", "expected a dotted problem key such "
                                   "as \"trajectory.approach\" (tables: "
                                   f"{', '.join(t for t in _TABLES if t != 'obstacles')})")
        _set_key(base, path, copy.deepcopy(value))
    _check_problem(base, source, "set", base_name)
    metric_base = base.get("avoidance", {}).get("metric", "describing")
    factors, points = _grid(_Table(top.get("grid", {}), "grid", source), metric_base)
    for point in points:  # each grid point on the base: errors name the grid factor
        trial = copy.deepcopy(base)
        for factor, value in point:
            _set_key(trial, _path(factor), value)  # type: ignore[arg-type]
        try:
            from_dict(trial, source=source)
        except ProblemFileError as exc:
            culprit = next((f for f, _ in point if ".".join(_path(f) or ()) == exc.key),
                           point[0][0] if point else "grid")
            raise ProblemFileError(source, f"grid.{culprit}",
                                   f"{dict(point)}: {exc.key}: {exc.what}") from None
    robot = base.get("robot", {})
    if top.get("random", {}) and isinstance(robot, Mapping) and ("model" in robot
                                                                  or "urdf" in robot):
        # The draws are written for the plane (2-D lines, boxes by x, y, w, h, link lengths).
        raise top.fail("random", "random draws are for planar problems (2-D lines and boxes, "
                       "link lengths); a spatial base (a [robot] model or urdf) sweeps grid "
                       "factors only, e.g. [grid] j_min = [0.03, 0.05]")
    draws = _draws(_Table(top.get("random", {}), "random", source), base)
    drawn = set(_random_columns(draws, base))
    for f in factors:
        if f in drawn:
            raise ProblemFileError(source, f"grid.{f}", "also drawn in [random]")
    scenes = top.whole("scenes", 1 if not draws.any else ..., low=1)
    if scenes > 1 and not draws.any:
        raise top.fail("scenes", f"{scenes} scenes without a [random] table would all be the "
                       "same scene")
    top.done()
    base_json = canonical_json(base)
    content = {"base": base, "grid": [list(map(list, p)) for p in points],
               "draws": _plain(draws), "seed": seed, "engine": engine,
               "max_redraws": max_redraws}
    return SweepSpec(name=name, source=source, base_name=base_name, base_json=base_json,
                     seed=seed, scenes=scenes, grid=tuple(points), factors=factors, draws=draws,
                     engine=engine, chunk=chunk, max_redraws=max_redraws,
                     description=description, digest=digest(content))


def _plain(value: Any) -> Any:
    """A dataclass tree as plain JSON-able values."""
    if hasattr(value, "__dataclass_fields__"):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def _read_base(top: _Table, name: str, folder: str | Path | None) -> dict[str, Any]:
    candidates = []
    if folder is not None and not Path(name).is_absolute():
        candidates.append(Path(folder) / name)
    try:
        path = next((c for c in candidates if c.is_file()), None) or resolve_problem(name)
    except InputError as exc:
        raise top.fail("base", str(exc).removeprefix("problem: ")) from None
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise top.fail("base", f"cannot read {str(path)!r}: {exc}") from None
    try:
        from_dict(data, source=str(path))
    except ProblemFileError as exc:
        raise top.fail("base", str(exc)) from None
    data.pop("name", None)
    data.pop("description", None)
    # The base's own files are relative to the base file (as `planner run` reads them), not
    # to the sweep file that names it; absolute, the scenes' rows load from anywhere.
    robot = data.get("robot")
    if isinstance(robot, dict):
        here = path.resolve().parent
        for key in ("urdf", "srdf"):
            if isinstance(robot.get(key), str):
                robot[key] = str((here / robot[key]).resolve())
        if isinstance(robot.get("package_dirs"), list):
            robot["package_dirs"] = [str((here / d).resolve()) if isinstance(d, str) else d
                                     for d in robot["package_dirs"]]
    return data


def _check_problem(base: dict[str, Any], source: str, key: str, base_name: str) -> None:
    try:
        from_dict(base, source=source)
    except ProblemFileError as exc:
        raise ProblemFileError(source, f"{key}.{exc.key}", f"{exc.what} (base {base_name})"
                               ) from None


# --------------------------------------------------------------------------- files


def bundled_sweep_dir() -> Path:
    """``planner/sweeps`` in an installed wheel, ``sweeps/`` at the top of a checkout."""
    here = Path(__file__).resolve().parent.parent
    for folder in (here / "sweeps", here.parent / "sweeps"):
        if folder.is_dir():
            return folder
    return Path.cwd() / "sweeps"


def bundled_sweeps() -> dict[str, Path]:
    """Bundled sweep names (file stem with '_' as '-') and their paths."""
    folder = bundled_sweep_dir()
    if not folder.is_dir():
        return {}
    return {p.stem.replace("_", "-"): p for p in sorted(folder.glob("*.toml"))}


def resolve_sweep(path_or_name: str | Path) -> Path:
    """A sweep file's path, or a bundled sweep's by name."""
    path = Path(path_or_name)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise InputError(f"sweep: no such file {str(path)!r}")
        return path
    bundled = bundled_sweeps()
    if str(path_or_name) in bundled:
        return bundled[str(path_or_name)]
    raise InputError(f"sweep: {str(path_or_name)!r} is neither a file nor a bundled sweep "
                     f"(bundled: {', '.join(bundled) or 'none found'})")


def load_sweep(path_or_name: str | Path) -> SweepSpec:
    """Load and validate a sweep file, or a bundled sweep by name (``planner sweep --list``).

    Raises:
        InputError: no such file or name.
        ProblemFileError: not valid TOML, or breaks the layout (``file: key: what``).
    """
    path = resolve_sweep(path_or_name)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"sweep: cannot read {str(path)!r}: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemFileError(str(path), "(syntax)", f"not valid TOML: {exc}") from None
    return sweep_from_dict(data, source=str(path), folder=path.parent)
