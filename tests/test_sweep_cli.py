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


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])  # Ctrl-C; a time limit
def test_ctrl_c_keeps_finished_chunks_and_the_same_command_resumes(tmp_path, sig):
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
        os.killpg(proc.pid, sig)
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


def _no_sweep(monkeypatch):
    import planner.sweep.runner
    import planner.sweep.store

    def refuse(*args, **kwargs):
        raise AssertionError("work started before the options were checked")

    monkeypatch.setattr(planner.sweep.runner, "run_sweep", refuse)
    monkeypatch.setattr(planner.sweep.store, "read_results", refuse)


@pytest.mark.parametrize("address", ["localhost:8786x", "localhost", "foo://host:8786",
                                     "tcp://host:70000", ""])
def test_a_bad_scheduler_address_is_refused_naming_it_before_any_work(address, tmp_path,
                                                                       monkeypatch, capsys):
    _no_sweep(monkeypatch)
    path = write_tiny(tmp_path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--scheduler", address,
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("planner: error: --scheduler: ")
    assert not (tmp_path / "out").exists()


def test_output_paths_are_refused_naming_the_option_before_any_work(tmp_path, monkeypatch,
                                                                    capsys):
    _no_sweep(monkeypatch)
    path = write_tiny(tmp_path)
    (tmp_path / "adir").mkdir()
    for csv_path, words in ((tmp_path / "adir", "is a folder"),
                            (tmp_path / "missing" / "rows.csv", "does not exist")):
        assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--csv",
                     str(csv_path), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("planner: error: --csv: ") and words in err
    assert not (tmp_path / "out").exists()
    (tmp_path / "afile").write_text("")
    for out, words in ((tmp_path / "missing" / "rep", "does not exist"),
                       (tmp_path / "afile", "is a file")):
        assert main(["sweep", "report", str(tmp_path / "results"), "--out", str(out)]) == 2
        captured = capsys.readouterr()
        assert captured.err.startswith("planner: error: --out: ") and words in captured.err
        assert captured.out == ""  # refused before the report was printed


@pytest.mark.parametrize("limit", ["0", "-1"])
def test_a_limit_below_1_is_refused_before_any_work(limit, tmp_path, capsys):
    path = write_tiny(tmp_path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--limit", limit,
                 "--quiet"]) == 2
    assert f"--limit: expected a whole number >= 1, got {limit}" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
