"""planner.sweep.report: tables and figures from a results folder."""

from __future__ import annotations

import csv
import math

import pytest

from planner.errors import PlannerError
from planner.sweep import report
from planner.sweep.report import format_report, level_tables, write_report
from planner.sweep.runs import run_one
from planner.sweep.spec import load_sweep
from planner.sweep.stats import wilson_interval
from planner.sweep.store import ResultStore, read_results
from tests.sweeps import TINY, write_tiny

REPORT_FILES = ["clearance_ecdf.png", "collision_rate.png", "levels.csv", "report.txt",
                "rms_vs_clearance.png"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The rows of a 3-scene tiny sweep (run once for the module) and its folder."""
    folder = tmp_path_factory.mktemp("sweep")
    spec = load_sweep(write_tiny(folder, scenes=3))
    rows = [run_one(spec, r) for r in range(spec.total)]
    rows[0]["collided"] = True  # one contact, to see it counted
    rows[5].update(status="failed", error_type="SolverError", error="no optimum")
    return folder, spec, rows


@pytest.fixture(scope="module")
def results(runs):
    folder, spec, rows = runs
    ResultStore(folder / "out", spec).write(rows)
    return read_results(folder / "out")


@pytest.fixture(scope="module")
def obstacle_free(tmp_path_factory):
    """A sweep whose scenes have no obstacle: every min clearance is inf."""
    folder = tmp_path_factory.mktemp("empty")
    path = folder / "empty.toml"
    path.write_text(TINY.format(seed=3, scenes=2, duration=0.05)
                    .replace("count = [1, 1]", "count = [0, 0]"), encoding="utf-8")
    spec = load_sweep(path)
    ResultStore(folder / "out", spec).write([run_one(spec, r) for r in range(spec.total)])
    return read_results(folder / "out")


def test_tables_per_factor_level_count_collisions_of_completed_runs(results):
    tables = level_tables(results)
    assert list(tables) == ["all", "metric", "j_min", "metric x j_min"]
    describing, l1 = tables["metric"]
    assert (describing.runs, describing.n, describing.collisions) == (3, 3, 1)
    assert (l1.runs, l1.n, l1.failed) == (3, 2, 1)
    assert (describing.low, describing.high) == pytest.approx(wilson_interval(1, 3)[1:])


def test_the_report_says_what_ran_and_what_failed(results):
    text = format_report(results)
    assert "6 of 6 scene-runs" in text and "1 failed" in text
    assert "SolverError: no optimum" in text
    assert "metric=describing" in text and "[" in text
    assert "per-run setup" in text and "engine fused" in text


def test_write_report_writes_text_tables_and_figures(results, tmp_path):
    from PIL import Image

    written = write_report(results, tmp_path / "rep")
    assert sorted(p.name for p in written) == REPORT_FILES
    for p in written:
        if p.suffix == ".png":
            assert Image.open(p).size[0] > 300
    assert "by metric" in (tmp_path / "rep" / "report.txt").read_text()


def test_a_sweep_without_obstacles_writes_every_report_file(obstacle_free, tmp_path):
    assert all(math.isinf(v) for v in obstacle_free.columns()["min_clearance"])
    written = write_report(obstacle_free, tmp_path / "rep")
    assert sorted(p.name for p in written) == REPORT_FILES
    text = (tmp_path / "rep" / "report.txt").read_text()
    assert "rms_vs_clearance.png: 4 of 4 completed runs left out" in text
    assert "clearance_ecdf.png: 4 of 4 completed runs left out" in text


def test_clearance_quantiles_say_how_many_runs_without_a_finite_clearance_they_leave_out(
        runs, tmp_path):
    _, spec, rows = runs
    rows = [dict(r) for r in rows]
    rows[1]["min_clearance"] = rows[2]["min_clearance"] = math.inf  # scenes without obstacles
    ResultStore(tmp_path / "out", spec).write(rows)
    results = read_results(tmp_path / "out")
    text = format_report(results)
    assert "2 of 5 completed runs left out: 2 inf (no obstacle in the scene" in text
    all_row = next(line for line in text.splitlines() if line.startswith("  all "))
    assert "(2 inf left out)" in all_row
    write_report(results, tmp_path / "rep")
    with open(tmp_path / "rep" / "levels.csv", newline="") as fh:
        levels = {(r["by"], r["level"]): r for r in csv.DictReader(fh)}
    assert levels[("all", "all")]["clearance_left_out"] == "2"
    # rows 1 and 2 are scene 0's l1 run and scene 1's describing run
    assert levels[("metric", "metric=describing")]["clearance_left_out"] == "1"


def test_the_header_counts_rows_beyond_a_sweep_whose_scenes_were_reduced(runs, tmp_path):
    _, spec, rows = runs
    ResultStore(tmp_path / "out", spec).write(rows)  # 3 scenes x 2 grid points
    fewer = load_sweep(write_tiny(tmp_path, scenes=2))  # the same sweep, one scene less
    assert fewer.digest == spec.digest
    ResultStore(tmp_path / "out", fewer)  # re-run into the same folder: manifest updated
    text = format_report(read_results(tmp_path / "out"))
    assert "6 of 4" not in text
    assert "6 scene-runs on disk (3 scenes x 2 grid points)" in text
    assert ("the sweep file now asks for 4 (2 scenes x 2 grid points), 4 of them on disk; "
            "2 rows (scene 2) are beyond it") in text


def test_a_figure_that_cannot_be_drawn_costs_no_other_file(results, tmp_path, monkeypatch):
    def broken(results):
        raise ValueError("cannot draw this")

    monkeypatch.setitem(report.FIGURES, "clearance_ecdf.png", broken)
    with pytest.raises(PlannerError, match="could not draw clearance_ecdf.png "
                                           r"\(ValueError: cannot draw this\)"):
        write_report(results, tmp_path / "rep")
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == \
        [n for n in REPORT_FILES if n != "clearance_ecdf.png"]
