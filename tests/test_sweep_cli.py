"""`planner sweep`: run, resume, report, list; exit codes; Ctrl-C keeps finished chunks."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import pytest

from planner.cli import main
from planner.sweep.store import read_results
from tests.sweeps import write_tiny

pytest.importorskip("distributed")


def test_list_names_the_bundled_sweeps(capsys):
    assert main(["sweep", "--list"]) == 0
    out = capsys.readouterr().out
    assert "fig4-metrics" in out and "fig4-quick" in out


def test_run_then_report(tmp_path, capsys):
    path = write_tiny(tmp_path)
    code = main(["sweep", str(path), "--out", str(tmp_path / "out"), "--limit", "3",
                 "--workers", "1", "--csv", str(tmp_path / "rows.csv"), "--quiet"])
    assert code == 0
    out = capsys.readouterr().out
    assert "3 of 3 scene-runs" in out
    with open(tmp_path / "rows.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 3
    assert main(["sweep", "report", str(tmp_path / "out"), "--out", str(tmp_path / "rep")]) == 0
    assert "by metric" in capsys.readouterr().out
    assert (tmp_path / "rep" / "collision_rate.png").is_file()


@pytest.mark.parametrize("argv", [
    ["sweep", "no-such-sweep", "--out", "x"],
    ["sweep", "fig4-quick"],
    ["sweep", "report"],
    ["sweep", "report", "."],
    ["sweep", "a.toml", "b.toml", "--out", "x"],
])
def test_bad_input_exits_2_naming_it(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert capsys.readouterr().err.startswith("planner: error: ")


def test_the_command_line_does_not_import_dask_until_a_sweep_runs():
    code = ("import sys, planner.cli; planner.cli.build_parser(); "
            "print(sorted(m for m in ('distributed', 'dask', 'pyarrow') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "[]"


def test_ctrl_c_keeps_finished_chunks_and_the_same_command_resumes(tmp_path):
    path = write_tiny(tmp_path, scenes=2, duration=0.05)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "planner.cli", "sweep", str(path), "--out", str(out),
           "--workers", "1", "--chunk", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # its own group: Ctrl-C hits all of it
    try:
        deadline = time.monotonic() + 60
        while not list(out.glob("runs-*.parquet")) and time.monotonic() < deadline:
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    if proc.returncode == 0:  # finished before the signal landed: nothing to resume
        pytest.skip("the sweep finished before Ctrl-C arrived")
    assert proc.returncode == 130, err
    assert "run the same command to resume" in err
    kept = read_results(out).rows
    assert 1 <= kept < 4
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert f"({kept} already there" in again.stdout
    rows = read_results(out).table.column("run").to_pylist()
    assert rows == list(range(4))
