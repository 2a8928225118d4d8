"""One scene-run of a sweep, as one row of the results table.

:func:`run_one` draws the scene, applies the grid point, rolls it out
(:func:`planner.rollout.rollout`) and returns a row: a dict with the columns of
:func:`columns`. A run that fails (a :class:`~planner.errors.PlannerError`, a diverged
simulation, or any other exception) is a row too, with ``status`` "failed" or "diverged" and
the error's type and message; its measurements are NaN. Only an interruption (Ctrl-C reaching
a worker) raises, so that an interrupted chunk is never recorded as done.

Collisions are judged by the rollout's independent geometric check
(:attr:`planner.rollout.Trajectory.collided`: closed-form polygon distances), never by the J
the controller used. Lengths are in the base problem's ``length_unit``.
"""

from __future__ import annotations

import math
import os
import socket
import time
from typing import Any

import numpy as np

from planner.errors import PlannerError
from planner.sweep.scenes import draw_scene, run_hash, run_problem
from planner.sweep.spec import SweepSpec, _random_columns, canonical_json

__all__ = ["RunInterrupted", "columns", "failed_row", "run_chunk", "run_one"]

# Columns every sweep has, with their Arrow types (the factors' columns come first).
FIXED_COLUMNS: tuple[tuple[str, str], ...] = (
    ("run", "int64"),            # scene-run index: scene * grid points + point
    ("scene", "int64"),
    ("point", "int64"),          # grid point index
    ("seed", "int64"),
    ("scene_hash", "string"),    # SHA-256 of the scene's problem (before the grid point)
    ("run_hash", "string"),      # ... of the run's problem and engine
    ("redraws", "int64"),        # invalid draws rejected before this scene
    ("rejected", "string"),      # why: "problem key: count; ..."
    ("status", "string"),        # completed, diverged, failed
    ("collided", "bool"),        # geometric: some link touched an obstacle
    ("first_contact", "double"),  # s, NaN when none
    ("min_clearance", "double"),  # geometric, length_unit
    ("min_j", "double"),         # the controller's measure (J, L1 or D)
    ("start_ratio", "double"),   # J / J_min at t = 0 (< 1: the scene started inside the band)
    ("rms_error", "double"),     # tracking, after the first 0.2 s, length_unit
    ("max_error", "double"),
    ("active_max", "int64"),     # avoidance channels active at once, the most
    ("active_mean", "double"),   # ... on average over the samples
    ("active_fraction", "double"),  # share of samples with a channel active
    ("gave_way", "double"),      # s the law let the end effector give way (nullspace law)
    ("min_ratio", "double"),     # least J / J_min (the law's floor: 1 - margin)
    ("left_limits", "bool"),     # spatial: a joint left its URDF range (a failure)
    ("min_joint_margin", "double"),  # rad to the nearest joint limit (spatial; inf planar)
    ("min_self_clearance", "double"),  # length_unit, the arm's own meshes (spatial; inf planar)
    ("saturated", "int64"),      # samples with a torque at its URDF effort (spatial; 0 planar)
    ("max_speed_ratio", "double"),  # largest |dq_j| / velocity limit (spatial; 0 planar)
    ("simulated", "double"),     # s
    ("wall", "double"),          # s, the whole run (drawing, validating, rollout)
    ("setup", "double"),         # s of the rollout before its first sample (building Functions)
    ("engine", "string"),        # the engine that ran
    ("functions", "string"),     # its Functions: built (compiled: a library), loaded, reused
    ("error_type", "string"),
    ("error", "string"),
    ("worker", "string"),        # host:pid that ran it
    ("problem", "string"),       # the run's problem dict, canonical JSON (from_dict reads it)
)


def _grid_type(values: list[Any]) -> str:
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, str) for v in values):
        return "string"
    if all(isinstance(v, int) for v in values):
        return "int64"
    return "double"


def columns(spec: SweepSpec) -> list[tuple[str, str]]:
    """(name, Arrow type) of every column: grid factors, random factors, then the fixed ones."""
    out = []
    for i, factor in enumerate(spec.factors):
        out.append((factor, _grid_type([p[i][1] for p in spec.grid])))
    base = spec.base()
    for name in _random_columns(spec.draws, base):
        whole = name in ("links", "obstacles")
        out.append((name, "int64" if whole else "double"))
    return out + list(FIXED_COLUMNS)


class RunInterrupted(Exception):
    """Ctrl-C reached the process running a scene: its chunk must not be recorded."""


def _worker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_one(spec: SweepSpec, run: int) -> dict[str, Any]:
    """Scene-run ``run`` of ``spec`` as a row (see :func:`columns`)."""
    start = time.perf_counter()
    scene_index, point = spec.locate(run)
    row: dict[str, Any] = {name: None for name, _ in columns(spec)}
    row.update(dict(spec.grid[point]))
    row.update(run=run, scene=scene_index, point=point, seed=spec.seed, status="failed",
               collided=None, first_contact=math.nan, min_clearance=math.nan, min_j=math.nan,
               start_ratio=math.nan,
               rms_error=math.nan, max_error=math.nan, active_max=None, active_mean=math.nan,
               active_fraction=math.nan, gave_way=math.nan, min_ratio=math.nan,
               left_limits=None, min_joint_margin=math.nan, min_self_clearance=math.nan,
               saturated=None, max_speed_ratio=math.nan, simulated=math.nan, setup=math.nan,
               engine=spec.engine, functions="", error_type="", error="", worker=_worker(),
               problem="")
    try:
        scene = draw_scene(spec, scene_index)
        row.update(dict(scene.values), scene_hash=scene.hash, redraws=scene.redraws,
                   rejected="; ".join(f"{k}: {v}" for k, v in scene.rejected))
        from planner.rollout import rollout

        _, data, problem = run_problem(spec, run)
        row.update(problem=canonical_json(data), run_hash=run_hash(data, spec.engine))
        traj = rollout(problem, engine=spec.engine)
        if traj.status == "interrupted":
            raise RunInterrupted(traj.message)
        s = traj.summary()
        active = np.asarray(traj.active)
        row.update(
            status=traj.status, collided=s.collided,
            first_contact=math.nan if s.first_contact is None else s.first_contact,
            min_clearance=s.min_clearance, min_j=s.min_j, start_ratio=s.start_ratio,
            rms_error=s.rms_error,
            max_error=s.max_error, active_max=int(active.max()) if active.size else 0,
            active_mean=float(active.mean()) if active.size else 0.0,
            active_fraction=float(np.mean(active > 0)) if active.size else 0.0,
            gave_way=s.gave_way, min_ratio=s.min_ratio, left_limits=s.left_limits,
            min_joint_margin=s.min_joint_margin, min_self_clearance=s.min_self_clearance,
            saturated=s.saturated, max_speed_ratio=s.max_speed_ratio,
            simulated=s.simulated, setup=s.setup, engine=s.engine, functions=s.functions)
        if not traj.ok:
            # a diverged run's tracking is not judged (planner run says so): no error numbers
            row.update(error_type="SimulationError", error=traj.message, rms_error=math.nan,
                       max_error=math.nan)
    except KeyboardInterrupt as exc:
        raise RunInterrupted("interrupted") from exc
    except RunInterrupted:
        raise
    except PlannerError as exc:
        row.update(status="failed", error_type=type(exc).__name__, error=str(exc))
    except Exception as exc:  # a bug or a library failure: the sweep goes on, the row says it
        row.update(status="failed", error_type=type(exc).__name__, error=str(exc) or repr(exc))
    for key in ("min_clearance", "min_j", "start_ratio", "min_ratio", "min_joint_margin",
                "min_self_clearance"):  # Parquet keeps inf; CSV mostly too
        if row[key] is not None and not math.isfinite(row[key]) and row[key] > 0:
            row[key] = math.inf
    row["wall"] = time.perf_counter() - start
    return row


def run_chunk(spec: SweepSpec, runs: tuple[int, ...]) -> list[dict[str, Any]]:
    """Rows of the given scene-runs, in order (a Dask task runs one chunk)."""
    return [run_one(spec, r) for r in runs]


def failed_row(spec: SweepSpec, run: int, error_type: str, error: str) -> dict[str, Any]:
    """The row of a run that never returned (e.g. its worker died every time it ran it)."""
    scene_index, point = spec.locate(run)
    row: dict[str, Any] = {name: None for name, _ in columns(spec)}
    row.update(dict(spec.grid[point]))
    row.update(run=run, scene=scene_index, point=point, seed=spec.seed, status="failed",
               engine=spec.engine, functions="", error_type=error_type, error=error, problem="",
               wall=math.nan)
    return row
