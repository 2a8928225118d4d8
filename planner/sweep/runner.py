"""Run a sweep on Dask: an embedded ``LocalCluster`` by default, or an existing scheduler.

:func:`run_sweep` splits the scene-runs still missing from the results folder into chunks,
submits one Dask task per chunk and writes each chunk's rows as soon as it comes back (on the
client: workers need no shared file system). Dask re-runs the tasks of a worker that dies
(``distributed.scheduler.allowed-failures`` times, 3 by default); a chunk that still kills its
workers is split into single runs, a single run that does is tried alone (twice; tasks
merely waiting on a dying worker are blamed too), and if it kills its worker both times it is
recorded as a failed row (``KilledWorker``), so one bad scene does not stop the sweep. A
chunk whose task fails for a reason that is not the scene's (e.g. a worker that cannot
import planner) is not recorded: the same command runs it again. Ctrl-C cancels the tasks,
stops an embedded cluster and keeps every finished chunk; the same command resumes.

Chunk size: per task Dask costs ~13 ms here and a Fig. 4 run 0.2-0.6 s, so even one run a task
would cost a few percent; chunks of several runs make that < 1%, and about four chunks per
worker (at most ``MAX_CHUNK`` runs each) keep the workers evenly loaded to the end and lose
little work when a worker dies.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from planner.errors import InputError, PlannerError
from planner.sweep.runs import failed_row, run_chunk
from planner.sweep.scenes import draw_scene
from planner.sweep.spec import SweepSpec
from planner.sweep.store import ResultStore

__all__ = ["MAX_CHUNK", "SweepRun", "chunk_size", "chunks", "run_sweep"]

MAX_CHUNK = 25
CONNECT_TIMEOUT = "10s"  # to reach a --scheduler
CHUNKS_PER_WORKER = 4
SUSPECT_TRIES = 2  # a run blamed for killed workers is re-run alone this often before it is a row


@dataclass(frozen=True)
class SweepRun:
    """What one :func:`run_sweep` call did.

    Attributes:
        folder: the results folder.
        total: scene-runs wanted (``limit`` applied).
        skipped: of those, already on disk at the start (resumed).
        ran: rows written by this call; ``failed`` of them with status other than completed.
        chunks: chunk files written; ``split``: chunks split into single runs after they
            killed their workers.
        lost: chunks whose task failed for a reason that is not the scene's (not recorded:
            rerun the same command), with ``errors`` their first messages.
        interrupted: stopped by Ctrl-C (the finished chunks are kept).
        workers: the cluster's workers; ``startup``: s to start or reach it; ``wall``: s.
        chunk: runs per chunk.
    """

    folder: Path
    total: int
    skipped: int
    ran: int
    failed: int
    chunks: int
    split: int
    lost: int
    interrupted: bool
    workers: int
    startup: float
    wall: float
    chunk: int
    errors: tuple[str, ...] = field(default=())
    # How the runs got their Functions: {"built": k, "loaded": k, "reused": k} (a compiled
    # engine's "built" is a library compiled; each worker builds a shape once).
    functions: dict[str, int] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.interrupted and self.lost == 0 and self.skipped + self.ran == self.total


def chunk_size(runs: int, workers: int) -> int:
    """Runs per chunk: about ``CHUNKS_PER_WORKER`` chunks per worker, 1 to ``MAX_CHUNK``."""
    return max(1, min(MAX_CHUNK, math.ceil(runs / max(1, workers * CHUNKS_PER_WORKER))))


def chunks(runs: Sequence[int], size: int) -> list[tuple[int, ...]]:
    """Consecutive runs in chunks of ``size`` (the last may be shorter)."""
    return [tuple(runs[i:i + size]) for i in range(0, len(runs), size)]


def _require_distributed():
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - the dev extra has it
        raise PlannerError("planner sweep needs Dask: pip install \"planner[sweep]\" "
                           f"({exc})") from None
    return distributed


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def _cluster(workers: int | None, scheduler: str | None):
    """A connected Client (and the embedded cluster, if any), closed on exit."""
    distributed = _require_distributed()
    cluster = None
    if scheduler is None:
        n = workers or _cores()
        # ":0": the scheduler's HTTP server (always started) on a free port, not on 8787,
        # which another cluster on the machine may hold.
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=logging.ERROR)
        client = distributed.Client(cluster)
    else:
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler: cannot reach {scheduler!r}: {exc}") from None
    try:
        if scheduler is not None:
            try:
                client.wait_for_workers(workers or 1, timeout=60)
            except TimeoutError:
                raise InputError(f"--scheduler: {scheduler!r} has fewer than {workers or 1} "
                                 "workers after 60 s") from None
        yield client, cluster
    finally:
        with contextlib.suppress(Exception):
            client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()


def run_sweep(spec: SweepSpec, out: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, limit: int | None = None,
              chunk: int | None = None, progress: bool = False,
              callback: Callable[[int, int], None] | None = None) -> SweepRun:
    """Run the scene-runs of ``spec`` that ``out`` does not hold yet; write them there.

    Args:
        spec: the sweep.
        out: the results folder (created; its parent must exist).
        workers: workers of the embedded cluster (default: one per usable core); with
            ``scheduler``, wait for at least this many.
        scheduler: the address of a running Dask scheduler (``tcp://host:8786``) instead of
            an embedded cluster.
        limit: only the first ``limit`` scene-runs (the same ones whatever the workers).
        chunk: runs per task (default :func:`chunk_size`, or the sweep file's ``chunk``).
        progress: a progress bar on stderr (done, failed, estimated time left).
        callback: ``callback(rows_written, rows_wanted)`` after each chunk is written.

    Raises:
        InputError: a bad argument, a results folder of another sweep, an unreachable
            scheduler, or a sweep whose first scene cannot be drawn.
    """
    start = time.perf_counter()
    for name, value in (("--workers", workers), ("--limit", limit), ("--chunk", chunk)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                  or value < 1):
            raise InputError(f"{name}: expected a whole number >= 1, got {value!r}")
    if workers is not None and scheduler is None and workers > 256:
        raise InputError(f"--workers: {workers} workers on one machine is surely a typo")
    total = spec.total if limit is None else min(limit, spec.total)
    store = ResultStore(out, spec)
    with store.writing():  # one sweep writes a folder at a time
        return _sweep(spec, store, total, start, workers, scheduler, chunk, progress, callback)


def _sweep(spec: SweepSpec, store: ResultStore, total: int, start: float,
           workers: int | None, scheduler: str | None, chunk: int | None, progress: bool,
           callback: Callable[[int, int], None] | None) -> SweepRun:
    """:func:`run_sweep` once its folder is open and held."""
    draw_scene(spec, 0)  # a sweep whose draws are always invalid fails here, before a cluster
    done = store.done_runs()
    todo = [r for r in range(total) if r not in done]
    skipped = total - len(todo)
    if not todo:
        return SweepRun(folder=store.folder, total=total, skipped=skipped, ran=0, failed=0,
                        chunks=0, split=0, lost=0, interrupted=False, workers=0, startup=0.0,
                        wall=time.perf_counter() - start, chunk=0)
    distributed = _require_distributed()
    bar = None
    ran = failed = written = split = lost = 0
    origins: dict[str, int] = {}
    errors: list[str] = []
    interrupted = False
    size = 0
    n_workers = 0
    t_cluster = time.perf_counter()
    startup = 0.0
    try:
        with _cluster(workers, scheduler) as (client, _):
            startup = time.perf_counter() - t_cluster
            n_workers = len(client.scheduler_info().get("workers", {})) or (workers or 1)
            size = chunk or spec.chunk or chunk_size(len(todo), n_workers)
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=total, initial=skipped, unit="run", file=sys.stderr,
                           desc=spec.name, dynamic_ncols=True, smoothing=0.05)
            pending: dict[str, tuple[int, ...]] = {}
            futures = []
            for part in chunks(todo, size):
                fut = client.submit(run_chunk, spec, part, pure=False)
                pending[fut.key] = part
                futures.append(fut)
            queue = distributed.as_completed(futures)
            suspects: list[int] = []

            def record(rows: list[dict]) -> None:
                nonlocal written, ran, failed
                store.write(rows)
                written += 1
                ran += len(rows)
                failed += sum(r["status"] != "completed" for r in rows)
                for r in rows:
                    if r.get("functions"):
                        origins[r["functions"]] = origins.get(r["functions"], 0) + 1
                if bar is not None:
                    bar.update(len(rows))
                    bar.set_postfix(done=skipped + ran, failed=failed, refresh=False)
                if callback is not None:
                    callback(skipped + ran, total)

            def outcome(fut) -> list[dict] | None:
                """The rows of a finished task; None when it must not be recorded."""
                nonlocal lost
                try:
                    return fut.result()
                except distributed.KilledWorker:
                    raise
                except Exception as exc:
                    if type(exc).__name__ == "RunInterrupted":
                        raise KeyboardInterrupt from None
                    lost += 1
                    errors.append(f"{type(exc).__name__}: {exc}")
                    return None

            try:
                for fut in queue:
                    part = pending.pop(fut.key)
                    try:
                        rows = outcome(fut)
                    except distributed.KilledWorker:
                        if len(part) > 1:  # find the run that kills workers: one run a task
                            split += 1
                            for r in part:
                                f = client.submit(run_chunk, spec, (r,), pure=False)
                                pending[f.key] = (r,)
                                queue.add(f)
                        else:  # maybe only waiting on a dying worker: try it alone, below
                            suspects.append(part[0])
                        continue
                    if rows is not None:
                        record(rows)
                # One at a time, so that no task of ours shares a worker with a suspect: a run
                # that kills its worker SUSPECT_TRIES times alone is the killer, and becomes a
                # failed row. Not once: Dask may be recomputing a result lost with the last
                # dead worker on the same worker (measured under load: an innocent run blamed
                # on its one retry).
                for r in sorted(suspects):
                    for attempt in range(SUSPECT_TRIES):
                        fut = client.submit(run_chunk, spec, (r,), pure=False)
                        try:
                            rows = outcome(fut)
                            break
                        except distributed.KilledWorker as exc:
                            rows = [failed_row(spec, r, "KilledWorker", "its worker died every "
                                               f"time it ran this scene alone ({attempt + 1} "
                                               f"times: {exc})")]
                    if rows is not None:
                        record(rows)
            except KeyboardInterrupt:
                interrupted = True
                with contextlib.suppress(Exception):
                    client.cancel(list(queue.futures))
    except KeyboardInterrupt:  # during start-up or shut-down
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
    return SweepRun(folder=store.folder, total=total, skipped=skipped, ran=ran, failed=failed,
                    chunks=written, split=split, lost=lost, interrupted=interrupted,
                    workers=n_workers, startup=startup, wall=time.perf_counter() - start,
                    chunk=size, errors=tuple(errors[:5]), functions=dict(origins))
