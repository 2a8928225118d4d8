"""The results folder of a sweep: one Parquet file per finished chunk, written atomically.

A folder holds ``sweep.json`` (the manifest: the sweep's digest, its columns, the machine and
the package revision that started it) and files ``runs-<first>-<count>-<hash>.parquet``, one per
finished chunk, named by the chunk's content (the sweep's digest and its run indices): a chunk
that runs twice (a worker lost after it finished, a retry) overwrites its own file instead of
adding a second. Each file is written to a temporary name in the folder and moved into place
(:func:`planner._io.atomic_write`), so a reader never sees half a chunk, and an interrupted
sweep keeps every chunk that finished. Resuming reads the ``run`` column of the files present
and runs only the rest (:meth:`ResultStore.done_runs`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner._io import atomic_write
from planner.errors import InputError, PlannerError
from planner.sweep.runs import columns
from planner.sweep.spec import SweepSpec

__all__ = ["MANIFEST", "ResultStore", "Results", "chunk_name", "compact", "read_results",
           "require_pyarrow"]

MANIFEST = "sweep.json"
LOCK = "sweep.lock"
_GLOB = "runs-*.parquet"


def require_pyarrow():
    """pyarrow and pyarrow.parquet, or a :class:`PlannerError` saying how to install them."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:  # pragma: no cover - the dev extra has it
        raise PlannerError("sweep results need pyarrow: pip install \"planner[sweep]\" "
                           f"({exc})") from None
    return pa, pq


def _schema(cols: Sequence[Sequence[str]]):
    pa, _ = require_pyarrow()
    types = {"int64": pa.int64(), "double": pa.float64(), "string": pa.string(),
             "bool": pa.bool_()}
    return pa.schema([(name, types[kind]) for name, kind in cols])


def provenance() -> dict[str, str]:
    """What the rows depend on besides the sweep: the machine, the versions, the package's
    commit (and whether files differ from it), so that a study can be re-run."""
    import importlib.metadata
    import os
    import platform
    import subprocess

    info = {"platform": platform.platform(), "cpu_count": str(os.cpu_count()),
            "python": platform.python_version()}
    for dist in ("planner", "numpy", "scipy", "casadi", "daqp", "dask", "distributed",
                 "pyarrow"):
        try:
            info[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            info[dist] = "not installed"
    root = Path(__file__).resolve().parent.parent.parent
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}  # read-only: never touch the index
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, env=env, text=True,
                             capture_output=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, env=env, text=True, capture_output=True, timeout=10,
                               check=True).stdout.splitlines()
        info["commit"] = sha + (f" + {len(dirty)} modified files" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        info["commit"] = "unknown (not a git checkout)"
    return info


def _changes(old: Mapping[str, Any], spec: SweepSpec) -> str:
    """What differs between a folder's manifest and ``spec``, as far as the manifest says
    (the digest covers more: the base problem's and the draws' every number)."""
    now = {"name": spec.name, "base": spec.base_name, "seed": spec.seed, "engine": spec.engine,
           "factors": list(spec.factors), "grid_points": len(spec.grid)}
    diff = [f"{k} {old.get(k)!r} -> {v!r}" for k, v in now.items() if old.get(k) != v]
    return ("; changed: " + ", ".join(diff)) if diff else (
        "; the same name, base, seed, engine and grid: the base problem, [set] or the draws "
        "differ")


def _alive(pid: int) -> bool:
    """A process of this machine with that id exists."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's: alive
        return True
    return True


def chunk_name(digest: str, runs: Sequence[int]) -> str:
    """A chunk's file name: its first run, its size and a hash of the sweep's digest and its
    runs, so that the same chunk always gets the same name."""
    h = hashlib.sha256(f"{digest}:{','.join(map(str, runs))}".encode()).hexdigest()[:12]
    return f"runs-{runs[0]:07d}-{len(runs):05d}-{h}.parquet"


class ResultStore:
    """The results folder of one sweep (created if missing; its parent must exist).

    Raises:
        InputError: the folder holds the results of a different sweep (another digest), or
            cannot be created.
    """

    def __init__(self, folder: str | Path, spec: SweepSpec) -> None:
        require_pyarrow()
        self.folder = Path(folder)
        self.spec = spec
        self.columns = columns(spec)
        self.schema = _schema(self.columns)
        if self.folder.exists() and not self.folder.is_dir():
            raise InputError(f"--out: {str(self.folder)!r} is a file, not a results folder")
        if not self.folder.parent.is_dir():
            raise InputError(f"--out: folder {str(self.folder.parent)!r} does not exist")
        self.folder.mkdir(exist_ok=True)
        manifest = self.folder / MANIFEST
        if manifest.is_file():
            old = json.loads(manifest.read_text(encoding="utf-8"))
            chunks = sorted(self.folder.glob(_GLOB))
            if not chunks and not (self.folder / LOCK).exists():
                # nothing to lose: a first attempt that wrote no row (and is not running)
                self._write_manifest()
                return
            if old.get("digest") != spec.digest:
                raise InputError(
                    f"--out: {str(self.folder)!r} holds the results of another sweep "
                    f"({old.get('name')!r}, digest {str(old.get('digest'))[:12]}; this one is "
                    f"{spec.digest[:12]}{_changes(old, spec)}): choose another folder")
            if [list(c) for c in old.get("columns", [])] != [list(c) for c in self.columns]:
                have = {c[0] for c in old.get("columns", [])}
                new = [c for c, _ in self.columns if c not in have]
                raise InputError(
                    f"--out: {str(self.folder)!r} was written by a planner whose rows have "
                    f"other columns (this one adds {', '.join(new) or 'none'}): resume it "
                    f"with that version ({old.get('machine', {}).get('commit', 'unknown')}), "
                    "or run into another folder")
            self._extend_manifest(old)
            return
        elif any(self.folder.iterdir()):
            raise InputError(f"--out: {str(self.folder)!r} is not empty and has no {MANIFEST}: "
                             "choose an empty or new folder")
        self._write_manifest()

    @contextlib.contextmanager
    def writing(self) -> Iterator[None]:
        """Hold the folder for one sweep: a second sweep writing it at the same time (another
        chunking of the same runs) would put a run in two files. The lock file names who holds
        it; one left by a process of this machine that is gone is taken over."""
        lock = self.folder / LOCK
        me = f"{socket.gethostname()}:{os.getpid()}"
        for _ in range(2):
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
                break
            except FileExistsError:
                holder = lock.read_text(encoding="utf-8", errors="replace").strip()
                host, _, pid = holder.partition(":")
                if host == socket.gethostname() and pid.isdigit() and not _alive(int(pid)):
                    lock.unlink(missing_ok=True)  # left by a process that was killed
                    continue
                raise InputError(f"--out: {str(self.folder)!r} is being written by another "
                                 f"sweep ({holder or 'unknown'}, {LOCK}): wait for it to end, "
                                 f"or delete {str(lock)!r} if that process is gone") from None
        else:  # pragma: no cover - taken over and lost again at once
            raise InputError(f"--out: cannot hold {str(self.folder)!r} ({LOCK})")
        try:
            os.write(fd, me.encode())
            os.close(fd)
            yield
        finally:
            with contextlib.suppress(OSError):
                if lock.read_text(encoding="utf-8").strip() == me:
                    lock.unlink()

    def _extend_manifest(self, old: dict[str, Any]) -> None:
        """A resumed or extended sweep: the manifest keeps who started it (``machine``,
        ``created``); a session with more scenes or another code revision is added to its
        ``sessions``, so that rows from two revisions are never labelled as one."""
        now = provenance()
        last = (old.get("sessions") or [old])[-1]
        if old.get("scenes") == self.spec.scenes and \
                last.get("machine", {}).get("commit") == now.get("commit"):
            return
        data = dict(old, scenes=self.spec.scenes)
        data["sessions"] = [*old.get("sessions", []),
                            {"scenes": self.spec.scenes, "machine": now,
                             "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}]
        text = json.dumps(data, indent=2) + "\n"
        atomic_write(self.folder / MANIFEST,
                     lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), "--out")

    def _write_manifest(self) -> None:
        spec = self.spec
        data = {"name": spec.name, "description": spec.description, "digest": spec.digest,
                "source": spec.source, "base": spec.base_name, "seed": spec.seed,
                "scenes": spec.scenes, "grid_points": len(spec.grid),
                "factors": list(spec.factors), "engine": spec.engine,
                "length_unit": spec.base().get("length_unit", "m"),
                "columns": [list(c) for c in self.columns], "machine": provenance(),
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}

        def write(tmp: str) -> None:
            Path(tmp).write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")

        atomic_write(self.folder / MANIFEST, write, "--out")

    def chunk_path(self, runs: Sequence[int]) -> Path:
        """The file of a chunk: named by its first run, its size and a hash of its content."""
        return self.folder / chunk_name(self.spec.digest, runs)

    def done_runs(self) -> set[int]:
        """Run indices already on disk."""
        done: set[int] = set()
        for path in sorted(self.folder.glob(_GLOB)):
            done.update(_read_chunk(path, columns=["run"]).column("run").to_pylist())
        return done

    def write(self, rows: Sequence[Mapping[str, Any]]) -> Path:
        """Write one chunk's rows (sorted by run) atomically; returns the file."""
        pa, pq = require_pyarrow()
        rows = sorted(rows, key=lambda r: r["run"])
        table = pa.Table.from_pylist([{k: r.get(k) for k, _ in self.columns} for r in rows],
                                     schema=self.schema)
        path = self.chunk_path([r["run"] for r in rows])
        atomic_write(path, lambda tmp: pq.write_table(table, tmp), "--out")
        return path


@dataclass(frozen=True)
class Results:
    """Every row of a results folder, sorted by run (a ``pyarrow.Table``), and its manifest."""

    folder: Path
    manifest: dict[str, Any]
    table: Any

    @property
    def rows(self) -> int:
        return self.table.num_rows

    def columns(self) -> dict[str, np.ndarray]:
        """Each column as a NumPy array (strings and booleans as object arrays, where a
        missing value is None)."""
        out = {}
        for name in self.table.column_names:
            col = self.table.column(name)
            kind = str(col.type)
            if kind in ("double", "float") or (kind == "int64" and col.null_count == 0):
                out[name] = col.to_numpy()
            else:
                arr = np.empty(len(col), dtype=object)
                arr[:] = col.to_pylist()
                out[name] = arr
        return out

    def problem(self, run: int):
        """The :class:`~planner.problem.Problem` of scene-run ``run`` (re-run it with
        :func:`planner.rollout.rollout` to look at it)."""
        from planner.problem import from_dict

        runs = self.table.column("run").to_pylist()
        if run not in runs:
            raise InputError(f"run: no run {run} in {str(self.folder)!r}")
        text = self.table.column("problem")[runs.index(run)].as_py()
        if not text:
            raise InputError(f"run: run {run} failed before its problem was built")
        return from_dict(json.loads(text), source=f"{self.folder} run {run}")

    def to_csv(self, path: str | Path, *, drop: Iterable[str] = ("problem",)) -> Path:
        """Write the rows as CSV atomically (without the long ``problem`` column by default)."""
        import pyarrow.csv as pcsv

        keep = [c for c in self.table.column_names if c not in set(drop)]
        table = self.table.select(keep)
        return atomic_write(path, lambda tmp: pcsv.write_csv(table, tmp), "--csv")


def _read_chunk(path: Path, **kw):
    """One chunk file as a table; a file that is not one (cut short by a full disk, edited)
    is a :class:`PlannerError` naming it and what to do (the store itself never leaves one:
    it writes each chunk to a temporary name first)."""
    _, pq = require_pyarrow()
    try:
        return pq.read_table(path, **kw)
    except (OSError, ValueError) as exc:  # pyarrow.ArrowInvalid is a ValueError
        raise PlannerError(f"results: {str(path)!r} is not a readable chunk ({exc}); delete "
                           "it and run the sweep again: its runs are run again") from None


def read_results(folder: str | Path) -> Results:
    """Read every finished chunk of a results folder.

    Raises:
        InputError: not a results folder (no manifest).
        PlannerError: a run appears in two files (it never should: the store names chunks by
            their content and a resumed sweep runs only the missing runs).
    """
    pa, _ = require_pyarrow()
    folder = Path(folder)
    manifest = folder / MANIFEST
    if not manifest.is_file():
        raise InputError(f"results: {str(folder)!r} is not a sweep's results folder (no "
                         f"{MANIFEST})")
    meta = json.loads(manifest.read_text(encoding="utf-8"))
    schema = _schema(meta["columns"])
    parts = [_read_chunk(p, schema=schema) for p in sorted(folder.glob(_GLOB))]
    table = pa.concat_tables(parts) if parts else schema.empty_table()
    table = table.sort_by("run")
    runs = table.column("run").to_numpy()
    if runs.size and np.any(np.diff(runs) == 0):
        dup = int(runs[1:][np.diff(runs) == 0][0])
        raise PlannerError(f"results: run {dup} appears twice in {str(folder)!r}")
    return Results(folder=folder, manifest=meta, table=table)


def compact(source: str | Path, target: str | Path) -> Path:
    """Copy a results folder into ``target`` (a new folder) as one chunk file: the same rows
    and manifest, a valid results folder (e.g. to commit or to send), which a sweep can also
    resume into. Returns the chunk file."""
    _, pq = require_pyarrow()
    results = read_results(source)
    target = Path(target)
    if target.exists():
        raise InputError(f"target: {str(target)!r} exists; give a new folder")
    if not target.parent.is_dir():
        raise InputError(f"target: folder {str(target.parent)!r} does not exist")
    target.mkdir()
    text = json.dumps(results.manifest, indent=2) + "\n"
    atomic_write(target / MANIFEST, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"),
                 "target")
    runs = results.table.column("run").to_pylist()
    if not runs:
        return target / MANIFEST
    path = target / chunk_name(results.manifest["digest"], runs)
    atomic_write(path, lambda tmp: pq.write_table(results.table, tmp, compression="zstd"),
                 "target")
    return path
