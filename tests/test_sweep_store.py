"""planner.sweep.store: chunks written atomically, named by content, read back once each."""

from __future__ import annotations

import json

import pytest

from planner.errors import InputError, PlannerError
from planner.sweep.runs import run_one
from planner.sweep.spec import load_sweep
from planner.sweep.store import MANIFEST, ResultStore, read_results
from tests.sweeps import stable, write_tiny


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return load_sweep(write_tiny(tmp_path_factory.mktemp("spec"), scenes=2))


@pytest.fixture(scope="module")
def rows(spec):
    return [run_one(spec, r) for r in range(spec.total)]


def test_rows_read_back_as_written(tmp_path, spec, rows):
    store = ResultStore(tmp_path / "out", spec)
    store.write(rows[2:])
    store.write(rows[:2])
    assert store.done_runs() == set(range(spec.total))
    back = read_results(tmp_path / "out")
    assert back.rows == spec.total
    assert [stable(r) for r in back.table.to_pylist()] == [stable(r) for r in rows]
    assert back.manifest["digest"] == spec.digest and back.manifest["length_unit"] == "mm"
    problem = back.problem(1)
    assert problem.avoidance.metric == "l1"


def test_a_chunk_written_twice_overwrites_its_own_file(tmp_path, spec, rows):
    store = ResultStore(tmp_path / "out", spec)
    first = store.write(rows[:2])
    again = store.write(list(reversed(rows[:2])))  # the same runs, another order
    assert first == again
    assert len(list((tmp_path / "out").glob("runs-*.parquet"))) == 1
    assert read_results(tmp_path / "out").rows == 2


def test_a_run_in_two_files_is_reported(tmp_path, spec, rows):
    store = ResultStore(tmp_path / "out", spec)
    store.write(rows[:2])
    store.write(rows[1:3])
    with pytest.raises(PlannerError, match="run 1 appears twice"):
        read_results(tmp_path / "out")


def test_a_failed_write_leaves_no_file(tmp_path, spec, rows, monkeypatch):
    import pyarrow.parquet as pq

    store = ResultStore(tmp_path / "out", spec)

    def broken(table, where, **kw):
        with open(where, "wb") as fh:
            fh.write(b"PAR1 half a file")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", broken)
    with pytest.raises(OSError, match="disk full"):
        store.write(rows[:2])
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [MANIFEST]
    assert store.done_runs() == set()


def test_another_sweeps_folder_is_refused_once_it_holds_rows(tmp_path, spec, rows):
    ResultStore(tmp_path / "out", spec).write(rows[:1])
    other = load_sweep(write_tiny(tmp_path, seed=99, name="other.toml"))
    with pytest.raises(InputError, match="holds the results of another sweep") as err:
        ResultStore(tmp_path / "out", other)
    assert f"changed: seed {spec.seed!r} -> 99" in str(err.value)  # says what differs


def test_a_folder_with_no_rows_yet_is_taken_by_the_next_sweep(tmp_path, spec):
    # a first attempt that failed before its first chunk (no scene could be drawn, no
    # scheduler, Ctrl-C) must not block the folder for the corrected sweep file
    ResultStore(tmp_path / "out", spec)
    other = load_sweep(write_tiny(tmp_path, seed=99, name="other.toml"))
    ResultStore(tmp_path / "out", other)
    assert json.loads((tmp_path / "out" / MANIFEST).read_text())["digest"] == other.digest


def test_more_scenes_of_the_same_sweep_keep_the_folder_and_who_started_it(tmp_path, spec,
                                                                        rows, monkeypatch):
    import planner.sweep.store as store_module

    ResultStore(tmp_path / "out", spec).write(rows[:1])
    first = json.loads((tmp_path / "out" / MANIFEST).read_text())
    more = load_sweep(write_tiny(tmp_path, scenes=5, name="more.toml"))
    assert more.digest == spec.digest
    real = store_module.provenance
    monkeypatch.setattr(store_module, "provenance", lambda: {**real(), "commit": "later"})
    ResultStore(tmp_path / "out", more)
    data = json.loads((tmp_path / "out" / MANIFEST).read_text())
    assert data["scenes"] == 5 and data["machine"] == first["machine"]
    assert data["created"] == first["created"]
    assert [(x["scenes"], x["machine"]["commit"]) for x in data["sessions"]] == [(5, "later")]
    ResultStore(tmp_path / "out", more)  # the same session again adds nothing
    assert len(json.loads((tmp_path / "out" / MANIFEST).read_text())["sessions"]) == 1


def test_a_folder_written_with_other_columns_is_refused_naming_them(tmp_path, spec, rows):
    ResultStore(tmp_path / "out", spec).write(rows[:1])
    path = tmp_path / "out" / MANIFEST
    data = json.loads(path.read_text())
    data["columns"] = [c for c in data["columns"] if c[0] != "gave_way"]
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=r"other columns \(this one adds gave_way"):
        ResultStore(tmp_path / "out", spec)


@pytest.mark.parametrize("make", ["file", "full", "no-parent"])
def test_a_bad_results_folder_is_an_input_error(tmp_path, spec, make):
    target = tmp_path / "out"
    if make == "file":
        target.write_text("x")
    elif make == "full":
        target.mkdir()
        (target / "notes.txt").write_text("mine")
    else:
        target = tmp_path / "missing" / "out"
    with pytest.raises(InputError, match="--out"):
        ResultStore(target, spec)


def test_a_folder_without_manifest_is_not_results(tmp_path):
    with pytest.raises(InputError, match="not a sweep's results folder"):
        read_results(tmp_path)


def test_csv_has_every_row(tmp_path, spec, rows):
    import csv

    store = ResultStore(tmp_path / "out", spec)
    store.write(rows)
    path = read_results(tmp_path / "out").to_csv(tmp_path / "rows.csv")
    with open(path, newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [int(r["run"]) for r in table] == list(range(spec.total))
    assert "problem" not in table[0] and {"metric", "collided", "min_clearance"} <= set(table[0])


def test_a_compacted_folder_has_the_same_rows_in_one_file(tmp_path, spec, rows):
    from planner.sweep.store import compact

    store = ResultStore(tmp_path / "out", spec)
    store.write(rows[:1])
    store.write(rows[1:])
    compact(tmp_path / "out", tmp_path / "one")
    assert len(list((tmp_path / "one").glob("runs-*.parquet"))) == 1
    a, b = read_results(tmp_path / "out"), read_results(tmp_path / "one")
    assert [stable(r) for r in a.table.to_pylist()] == [stable(r) for r in b.table.to_pylist()]
    assert a.manifest == b.manifest
    assert ResultStore(tmp_path / "one", spec).done_runs() == set(range(spec.total))


def test_a_chunk_file_that_is_not_one_is_named_with_what_to_do(tmp_path, spec, rows):
    from planner.errors import PlannerError

    store = ResultStore(tmp_path / "out", spec)
    path = store.write(rows[:2])
    path.write_bytes(path.read_bytes()[:40])  # cut short, as by a full disk or a copy
    for read in (store.done_runs, lambda: read_results(tmp_path / "out")):
        with pytest.raises(PlannerError, match=r"is not a readable chunk .*delete it"):
            read()


def test_one_sweep_writes_a_folder_at_a_time_and_a_dead_ones_lock_is_taken_over(tmp_path,
                                                                                spec):
    import socket

    from planner.sweep.store import LOCK

    store = ResultStore(tmp_path / "out", spec)
    with store.writing():
        holder = (tmp_path / "out" / LOCK).read_text()
        with pytest.raises(InputError, match=r"being written by another sweep \(" + holder):
            with ResultStore(tmp_path / "out", spec).writing():
                pass
        other = load_sweep(write_tiny(tmp_path, seed=99, name="other.toml"))
        with pytest.raises(InputError, match="another sweep"):  # its manifest is kept
            ResultStore(tmp_path / "out", other)
    assert not (tmp_path / "out" / LOCK).exists()  # released
    (tmp_path / "out" / LOCK).write_text(f"{socket.gethostname()}:999999999")  # killed
    with store.writing():
        assert (tmp_path / "out" / LOCK).read_text() != f"{socket.gethostname()}:999999999"
