"""planner.sweep.report: tables and figures from a results folder."""

from __future__ import annotations

import pytest

from planner.sweep.report import format_report, level_tables, write_report
from planner.sweep.runs import run_one
from planner.sweep.spec import load_sweep
from planner.sweep.stats import wilson_interval
from planner.sweep.store import ResultStore, read_results
from tests.sweeps import write_tiny


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sweep")
    spec = load_sweep(write_tiny(folder, scenes=3))
    rows = [run_one(spec, r) for r in range(spec.total)]
    rows[0]["collided"] = True  # one contact, to see it counted
    rows[5].update(status="failed", error_type="SolverError", error="no optimum")
    ResultStore(folder / "out", spec).write(rows)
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
    names = sorted(p.name for p in written)
    assert names == ["clearance_ecdf.png", "collision_rate.png", "levels.csv", "report.txt",
                     "rms_vs_clearance.png"]
    for p in written:
        if p.suffix == ".png":
            assert Image.open(p).size[0] > 300
    assert "by metric" in (tmp_path / "rep" / "report.txt").read_text()
