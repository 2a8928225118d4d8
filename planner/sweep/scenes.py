"""Scenes of a sweep: the random draws of one scene index, its problem and a stable hash.

Scene ``i`` of a sweep is drawn by its own generator, ``numpy.random.Generator(PCG64(
SeedSequence(seed, spawn_key=(i,))))``: no global state and no ``hash()``, so the same file and
seed give the same scenes in any process, on any machine, in any order, and scene ``i`` does
not depend on how many scenes the sweep has. An invalid draw (rejected by
:func:`planner.problem.from_dict`: an obstacle over the arm at t = 0, a line out of reach; or a
desired line closer than ``random.line.clearance`` to an obstacle's swept area) is drawn again
with the same generator, and the count is kept with the scene.

A scene's hash is the SHA-256 of the canonical JSON of its problem dict (the problem file's
layout, named after the sweep), before the grid point is applied; a run's hash adds the grid
point and the engine. Two sweeps with the same base, draws and seed draw the same scenes
(``fig4-jmin`` runs the first scenes of ``fig4-metrics``), with hashes that differ by the name.
"""

from __future__ import annotations

import copy
import functools
import json
import math
import re
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.errors import ProblemFileError
from planner.geometry import polygon_distance
from planner.problem import Problem, from_dict
from planner.sweep.spec import SweepSpec, _path, _set_key, canonical_json, digest

__all__ = ["Scene", "draw_scene", "run_hash", "run_problem", "scene_generator"]


@dataclass(frozen=True)
class Scene:
    """One drawn scene.

    Attributes:
        index: the scene index in the sweep.
        problem_json: its problem dict (the file's layout), canonical JSON.
        values: the random factors' values, ``((column, value), ...)`` in draw order.
        redraws: invalid draws rejected before this one.
        rejected: why, ``((problem key, count), ...)``, e.g. ``("obstacles[].vertices", 3)``.
        hash: SHA-256 (hex, 16 digits) of ``problem_json``.
    """

    index: int
    problem_json: str
    values: tuple[tuple[str, float | int], ...]
    redraws: int
    rejected: tuple[tuple[str, int], ...]
    hash: str

    def problem_dict(self, spec: SweepSpec, point: int) -> dict[str, Any]:
        """The problem dict at grid point ``point``."""
        data = json.loads(self.problem_json)
        for factor, value in spec.grid[point]:
            _set_key(data, _path(factor), value)  # type: ignore[arg-type]
        return data


def scene_generator(seed: int, index: int) -> np.random.Generator:
    """The generator of scene ``index``: independent of every other scene's."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(index,))))


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


def _in_box(rng: np.random.Generator, box) -> tuple[float, float]:
    (x0, y0), (x1, y1) = box
    return _uniform(rng, x0, x1), _uniform(rng, y0, y1)


def _integer(rng: np.random.Generator, lo: int, hi: int) -> int:
    return int(rng.integers(lo, hi + 1)) if hi > lo else int(lo)


def _box_vertices(cx: float, cy: float, w: float, h: float, angle: float) -> list[list[float]]:
    """A w x h rectangle centred at (cx, cy) rotated by ``angle`` (rad), counter-clockwise."""
    c, s = math.cos(angle), math.sin(angle)
    out = []
    for u, v in ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)):
        out.append([cx + c * u - s * v, cy + s * u + c * v])
    return out


def _draw(spec: SweepSpec, rng: np.random.Generator) -> tuple[dict[str, Any], dict[str, Any]]:
    """One draw: (problem dict, random factor values). The order of draws is fixed."""
    data = spec.base()
    values: dict[str, Any] = {}
    dr = spec.draws
    robot = data["robot"]
    if dr.robot is not None:
        rb = dr.robot
        n = len(robot["lengths"])
        if rb.links is not None:
            n = _integer(rng, *rb.links)
            values["links"] = n
        for name, key in (("lengths", "length"), ("masses", "mass"), ("q0", "q0_")):
            rng_ = getattr(rb, name)
            if rng_ is not None:
                drawn = [_uniform(rng, *rng_) for _ in range(n)]
                robot[name] = drawn
                values.update({f"{key}{i + 1}": v for i, v in enumerate(drawn)})
        if rb.links is not None:
            robot.pop("dq0", None)
    for name, (lo, hi) in dr.control:
        values[name] = _uniform(rng, lo, hi)
        data.setdefault("control", {})[name] = values[name]
    if dr.line is not None:
        for end in ("start", "end"):
            box = getattr(dr.line, end)
            if box is not None:
                x, y = _in_box(rng, box)
                data["trajectory"][end] = [x, y]
                values[f"{end}_x"], values[f"{end}_y"] = x, y
    if dr.obstacles is not None:
        ob = dr.obstacles
        count = _integer(rng, *ob.count)
        values["obstacles"] = count
        drawn_obstacles = []
        for j in range(count):
            cx, cy = _in_box(rng, ob.centre)
            w, h = _in_box(rng, ob.size)
            angle = _uniform(rng, *ob.angle) if ob.angle is not None else 0.0
            item: dict[str, Any] = {"name": f"box{j + 1}",
                                    "vertices": _box_vertices(cx, cy, w, h, angle)}
            p = f"obstacle{j + 1}_"
            values.update({p + "x": cx, p + "y": cy, p + "w": w, p + "h": h})
            if ob.angle is not None:
                values[p + "angle"] = angle
            if ob.velocity is not None:
                vx, vy = _in_box(rng, ob.velocity)
                item["velocity"] = [vx, vy]
                values[p + "vx"], values[p + "vy"] = vx, vy
            drawn_obstacles.append(item)
        data["obstacles"] = (list(data.get("obstacles", [])) if ob.keep_base else []) \
            + drawn_obstacles
    return data, values


def _line_blocked(problem: Problem, clearance: float) -> int | None:
    """The first obstacle whose swept area (its hull at t = 0 and at the end) comes within
    ``clearance`` of the desired straight line, or None."""
    tr = problem.trajectory
    line = np.array([tr.start, tr.end], dtype=float)
    end = problem.simulation.duration
    for j, obs in enumerate(problem.obstacles):
        swept = np.vstack([obs.vertices_at(0.0), obs.vertices_at(end)])
        if polygon_distance(line, swept) <= clearance:
            return j
    return None


def _reason(key: str) -> str:
    return re.sub(r"\[\d+\]", "[]", key)


@functools.lru_cache(maxsize=64)
def draw_scene(spec: SweepSpec, index: int) -> Scene:
    """Scene ``index`` of ``spec`` (cached per process: its grid points reuse it).

    Raises:
        ProblemFileError: ``max_redraws`` draws in a row were invalid (names the sweep file).
    """
    if not 0 <= index < max(spec.scenes, 1) and spec.draws.any:
        raise ValueError(f"scene index {index} out of range")
    rng = scene_generator(spec.seed, index)
    rejected: Counter[str] = Counter()
    last = ""
    for _ in range(spec.max_redraws + 1):
        data, values = _draw(spec, rng)
        try:
            problem = from_dict(data, source=f"{spec.source} scene {index}")
        except ProblemFileError as exc:
            rejected[_reason(exc.key)] += 1
            last = f"{exc.key}: {exc.what}"
            continue
        if spec.draws.line is not None:
            blocked = _line_blocked(problem, spec.draws.line.clearance)
            if blocked is not None:
                rejected["line through an obstacle"] += 1
                last = f"the desired line meets obstacle {blocked}"
                continue
        text = canonical_json(data)
        return Scene(index=index, problem_json=text, values=tuple(values.items()),
                     redraws=sum(rejected.values()), rejected=tuple(sorted(rejected.items())),
                     hash=digest(data)[:16])
    raise ProblemFileError(spec.source, "random", f"{spec.max_redraws + 1} draws in a row gave "
                           f"invalid scenes (scene {index}; last: {last}); widen the ranges")


def run_problem(spec: SweepSpec, run: int) -> tuple[Scene, dict[str, Any], Problem]:
    """Scene-run ``run``: its scene, its problem dict and the validated :class:`Problem`."""
    scene_index, point = spec.locate(run)
    scene = draw_scene(spec, scene_index)
    data = scene.problem_dict(spec, point)
    return scene, data, from_dict(copy.deepcopy(data), source=f"{spec.source} scene {scene_index}")


def run_hash(data: dict[str, Any], engine: str) -> str:
    """SHA-256 (16 hex digits) of what a run depends on: its problem dict and the engine."""
    return digest({"problem": data, "engine": engine})[:16]
