"""planner.sweep.runner on real Dask clusters: an embedded LocalCluster, and a scheduler with
two workers started as separate processes, one of them killed mid-sweep."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest

from planner.errors import InputError
from planner.sweep.runner import chunk_size, chunks, run_sweep
from planner.sweep.runs import run_one
from planner.sweep.spec import load_sweep
from planner.sweep.store import read_results
from tests.sweeps import stable, write_tiny

distributed = pytest.importorskip("distributed")


def _rows(folder) -> list[dict]:
    return read_results(folder).table.to_pylist()


def _rows_on_disk(folder) -> list[int]:
    """Every run index in every chunk file, duplicates kept."""
    runs: list[int] = []
    for path in sorted(folder.glob("runs-*.parquet")):
        runs += pq.read_table(path, columns=["run"]).column("run").to_pylist()
    return runs


def test_chunks_cover_every_run_once():
    runs = list(range(23))
    parts = chunks(runs, 5)
    assert [r for p in parts for r in p] == runs and len(parts[-1]) == 3
    assert chunk_size(10_000, 2) == 25 and chunk_size(3, 2) == 1 and chunk_size(40, 2) == 5


def test_a_local_cluster_sweep_gives_the_rows_of_a_plain_loop(tmp_path):
    spec = load_sweep(write_tiny(tmp_path))
    done = run_sweep(spec, tmp_path / "out", workers=2, limit=4, chunk=2)
    assert (done.total, done.ran, done.skipped, done.failed, done.chunks) == (4, 4, 0, 0, 2)
    assert done.complete and done.workers == 2
    rows = _rows(tmp_path / "out")
    # --limit 4: the first four scene-runs, whatever the workers: those of a plain loop.
    assert [r["run"] for r in rows] == list(range(4))
    for row in rows:
        assert row["status"] == "completed" and isinstance(row["collided"], bool)
        assert stable(row) == stable(run_one(spec, row["run"]))
    assert len({r["worker"] for r in rows}) >= 1
    # Run again: nothing left to do, nothing written twice.
    again = run_sweep(spec, tmp_path / "out", workers=2, limit=4)
    assert (again.ran, again.skipped) == (0, 4)
    assert sorted(_rows_on_disk(tmp_path / "out")) == list(range(4))


def test_an_interrupted_sweep_resumes_to_the_rows_of_an_uninterrupted_one(tmp_path):
    spec = load_sweep(write_tiny(tmp_path, scenes=2))

    def stop_after_two_chunks(written: int, total: int) -> None:
        if written >= 2:
            raise KeyboardInterrupt

    first = run_sweep(spec, tmp_path / "out", workers=1, chunk=1,
                      callback=stop_after_two_chunks)
    assert first.interrupted and not first.complete
    kept = _rows_on_disk(tmp_path / "out")
    assert 2 <= len(kept) < spec.total and len(set(kept)) == len(kept)
    second = run_sweep(spec, tmp_path / "out", workers=1, chunk=2)
    assert second.complete and second.skipped == len(kept)
    assert sorted(_rows_on_disk(tmp_path / "out")) == list(range(spec.total))
    resumed = [stable(r) for r in _rows(tmp_path / "out")]
    assert resumed == [stable(run_one(spec, r)) for r in range(spec.total)]


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=os.environ.copy())


def test_a_worker_killed_mid_sweep_loses_no_row_and_writes_none_twice(tmp_path):
    scheduler_file = tmp_path / "scheduler.json"
    procs = [_start(["distributed.cli.dask_scheduler", "--scheduler-file", str(scheduler_file),
                     "--host", "127.0.0.1", "--port", "0", "--no-dashboard"])]
    try:
        for name in ("w0", "w1"):
            procs.append(_start(["distributed.cli.dask_worker", "--scheduler-file",
                                 str(scheduler_file), "--host", "127.0.0.1", "--nthreads", "1",
                                 "--no-nanny", "--no-dashboard", "--name", name]))
        deadline = time.monotonic() + 30
        while not scheduler_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        spec = load_sweep(write_tiny(tmp_path, scenes=5, duration=0.2))
        killed: dict[str, object] = {}

        def kill_a_busy_worker(written: int, total: int) -> None:
            if killed:
                return
            with distributed.Client(address, set_as_default=False) as client:
                info = client.scheduler_info()["workers"]
                busy = [a for a, tasks in client.processing().items() if tasks]
                if not busy:
                    return
                name = info[busy[0]]["name"]
                pid = info[busy[0]].get("pid")
            proc = procs[1 + ["w0", "w1"].index(name)]
            proc.send_signal(signal.SIGKILL)  # no goodbye: the scheduler finds it gone
            proc.wait(timeout=10)
            killed.update(name=name, written=written, pid=pid)

        done = run_sweep(spec, tmp_path / "out", scheduler=address, workers=2, chunk=2,
                         callback=kill_a_busy_worker)
        assert killed, "no worker was busy when a chunk finished"
        assert done.complete, done
        assert sorted(_rows_on_disk(tmp_path / "out")) == list(range(spec.total))
        rows = _rows(tmp_path / "out")
        assert all(r["status"] == "completed" for r in rows)
        # The dead worker's unfinished chunk was run again by the other one.
        if killed.get("pid") is not None:
            by_dead = [r for r in rows if r["worker"].endswith(f":{killed['pid']}")]
            assert len(by_dead) <= killed["written"]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)


def test_an_unreachable_scheduler_is_an_input_error(tmp_path, monkeypatch):
    from planner.sweep import runner

    monkeypatch.setattr(runner, "CONNECT_TIMEOUT", "1s")
    spec = load_sweep(write_tiny(tmp_path))
    with pytest.raises(InputError, match="--scheduler"):
        run_sweep(spec, tmp_path / "out", scheduler="tcp://127.0.0.1:9")


@pytest.mark.parametrize(("kw", "name"), [({"workers": 0}, "--workers"),
                                          ({"limit": -1}, "--limit"),
                                          ({"chunk": 1.5}, "--chunk")])
def test_bad_arguments_are_named(tmp_path, kw, name):
    spec = load_sweep(write_tiny(tmp_path))
    with pytest.raises(InputError, match=name):
        run_sweep(spec, tmp_path / "out", **kw)
    assert not (tmp_path / "out").exists()


class _DieOnRun(distributed.WorkerPlugin):
    """A worker plugin: the worker process exits (as a segfault would) when it reaches run
    ``run``."""

    name = "die-on-run"

    def __init__(self, run: int) -> None:
        super().__init__()
        self.run = run

    def setup(self, worker) -> None:
        import os

        from planner.sweep import runs

        original, poison = runs.run_one, self.run

        def run_one(spec, run):
            if run == poison:
                os._exit(3)
            return original(spec, run)

        runs.run_one = run_one


def test_a_scene_that_kills_its_worker_becomes_a_failed_row(tmp_path, monkeypatch):
    import contextlib

    import dask

    from planner.sweep import runner

    spec = load_sweep(write_tiny(tmp_path, scenes=2))
    real_cluster = runner._cluster

    @contextlib.contextmanager
    def cluster_with_poison(workers, scheduler):
        with real_cluster(workers, scheduler) as (client, cluster):
            client.register_plugin(_DieOnRun(2))
            yield client, cluster

    monkeypatch.setattr(runner, "_cluster", cluster_with_poison)
    # One death makes a task a killer (the default, 3, only makes this slower). That also
    # blames the innocent runs waiting on the dying worker: the runner retries those alone.
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        done = run_sweep(spec, tmp_path / "out", workers=1, chunk=4)
    assert done.complete and done.split == 1, done
    rows = _rows(tmp_path / "out")
    assert [r["run"] for r in rows] == list(range(spec.total))
    bad = [r for r in rows if r["status"] != "completed"]
    assert [(r["run"], r["error_type"]) for r in bad] == [(2, "KilledWorker")]
