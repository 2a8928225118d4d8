"""planner.sweep.runs: one scene-run as one row; failures are rows, interruptions are not."""

from __future__ import annotations

import dataclasses
import math

import pytest

from planner.sweep import runs as runs_module
from planner.sweep.runs import FIXED_COLUMNS, RunInterrupted, columns, failed_row, run_one
from planner.sweep.spec import load_sweep
from tests.sweeps import write_tiny


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return load_sweep(write_tiny(tmp_path_factory.mktemp("spec"), scenes=2))


def test_a_row_has_every_column_and_the_rollouts_verdict(spec):
    from planner.rollout import rollout
    from planner.sweep.scenes import run_problem

    row = run_one(spec, 1)
    assert set(row) == {name for name, _ in columns(spec)}
    assert [c for c, _ in columns(spec)][:2] == ["metric", "j_min"]
    assert (row["metric"], row["j_min"], row["scene"], row["point"]) == ("l1", 5.0, 0, 1)
    traj = rollout(run_problem(spec, 1)[2])
    s = traj.summary()
    assert row["collided"] == traj.collided
    assert row["min_clearance"] == s.min_clearance and row["rms_error"] == s.rms_error
    assert row["start_ratio"] == s.start_ratio and row["min_j"] == s.min_j
    assert row["active_max"] == int(traj.active.max())
    assert row["status"] == "completed" and row["error"] == ""
    assert row["gave_way"] == s.gave_way and row["min_ratio"] == s.min_ratio
    # a planar arm has no joint limits, own meshes or efforts: the spatial columns say so
    assert row["left_limits"] is False and row["saturated"] == 0
    assert row["min_joint_margin"] == math.inf and row["max_speed_ratio"] == 0.0


def test_a_diverged_run_is_a_row_whose_tracking_is_not_judged(spec, monkeypatch):
    # planner run prints "tracking not judged" for a diverged run; its row has no errors
    import planner.rollout
    from planner.sweep.scenes import run_problem

    real = planner.rollout.rollout
    traj = real(run_problem(spec, 0)[2])

    def diverged(problem, **kw):
        return dataclasses.replace(traj, status="diverged",
                                   message="state not finite at t = 0.008 s")

    monkeypatch.setattr(planner.rollout, "rollout", diverged)
    row = run_one(spec, 0)
    assert row["status"] == "diverged" and row["error_type"] == "SimulationError"
    assert math.isnan(row["rms_error"]) and math.isnan(row["max_error"])
    assert row["min_clearance"] == traj.summary().min_clearance  # what it measured stays


def test_scenes_of_one_shape_build_their_functions_once_per_process(spec):
    # Runs 0, 1 are scene 0 under the two metrics (two shapes), runs 2, 3 scene 1: a new
    # random scene of the same shapes reuses what scene 0 built.
    import planner.rollout as ro

    ro.clear_functions()
    rows = [run_one(spec, r) for r in range(4)]
    ro.clear_functions()
    assert [r["status"] for r in rows] == ["completed"] * 4
    assert rows[0]["scene_hash"] != rows[2]["scene_hash"]
    assert [r["functions"] for r in rows] == ["built", "built", "reused", "reused"]
    assert rows[2]["setup"] < rows[0]["setup"] and rows[3]["setup"] < rows[1]["setup"]


def test_a_failing_run_is_a_row_with_its_error(spec, monkeypatch):
    import planner.rollout

    def boom(problem, **kw):
        raise ZeroDivisionError("a bug somewhere")

    monkeypatch.setattr(planner.rollout, "rollout", boom)
    row = run_one(spec, 0)
    assert (row["status"], row["error_type"], row["error"]) == \
        ("failed", "ZeroDivisionError", "a bug somewhere")
    assert math.isnan(row["min_clearance"]) and row["scene_hash"]


def test_an_interrupted_run_raises_instead_of_giving_a_row(spec, monkeypatch):
    import planner.rollout

    def interrupted(problem, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(planner.rollout, "rollout", interrupted)
    with pytest.raises(RunInterrupted):
        run_one(spec, 0)


def test_the_row_of_a_run_that_never_returned(spec):
    row = failed_row(spec, 3, "KilledWorker", "died")
    assert set(row) == {name for name, _ in columns(spec)}
    assert (row["run"], row["scene"], row["point"], row["status"]) == (3, 1, 1, "failed")


def test_fixed_columns_are_unique():
    names = [n for n, _ in FIXED_COLUMNS]
    assert len(set(names)) == len(names)
    assert runs_module.__all__
