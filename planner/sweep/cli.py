"""``planner sweep``: the sweep subcommand's work (the parser lives in :mod:`planner.cli`).

Called by :func:`planner.cli._cmd_sweep` with the parsed arguments; returns the exit code
(0 done; 2 bad input; 1 chunks that could not run; 130 interrupted, finished chunks kept).
This module is imported only when the subcommand runs, so ``planner --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from planner._io import probe_writable
from planner.errors import InputError

EXIT_OK, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 130


def main(args: argparse.Namespace) -> int:
    if args.list:
        return _list()
    target = list(args.target)
    if target and target[0] == "report":
        if len(target) != 2:
            raise InputError("report: give one results folder: planner sweep report RESULTS")
        return _report(target[1], _report_folder(args.out))
    if len(target) != 1:
        raise InputError("sweep: give one sweep file or bundled name (planner sweep --list), "
                         "or: planner sweep report RESULTS")
    return _run(target[0], args)


def _list() -> int:
    from planner.sweep.spec import bundled_sweeps, load_sweep

    for name, path in bundled_sweeps().items():
        spec = load_sweep(path)
        print(f"{name:18s} {spec.total:6d} runs  {spec.description}")
    return EXIT_OK


def _report_folder(value: str | None) -> Path | None:
    """The report's ``--out`` folder, checked before the results are read: not a file, its
    parent exists (it is created, but not its parents, as :func:`write_report` does) and takes
    new files (probed with a temporary file, removed at once)."""
    if value is None:
        return None
    if not value.strip():
        raise InputError("--out: empty path; give a folder for the report such as report")
    folder = Path(value).expanduser()
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--out: {value!r} is a file, not a folder")
    if not folder.parent.is_dir():
        raise InputError(f"--out: folder {str(folder.parent)!r} does not exist")
    probe_writable("--out", folder if folder.is_dir() else folder.parent)
    return folder


def _scheduler(value: str | None) -> str | None:
    """A ``--scheduler`` address Dask can read, checked before any work (Dask itself would
    say only ``invalid literal for int()``, after the results folder was made)."""
    if value is None:
        return None
    example = "tcp://host:8786 (or host:8786)"
    if not value.strip():
        raise InputError(f"--scheduler: empty address; give one such as {example}")
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
        from distributed.comm.registry import backends
    except ImportError:  # the runner says how to install Dask
        return value
    scheme, location = parse_address(value)  # no scheme: Dask's default, tcp
    if scheme not in backends:
        raise InputError(f"--scheduler: unknown scheme {scheme + '://'!r} in {value!r}; use "
                         f"one of {', '.join(s + '://' for s in sorted(backends))}, such as "
                         f"{example}")
    if scheme == "inproc":  # an address within this process: no host or port to check
        return value
    try:
        port = parse_host_port(location)[1]
    except ValueError:
        port = -1
    if not 0 < port < 65536:
        raise InputError(f"--scheduler: cannot read {value!r} as host:port (a port from 1 to "
                         f"65535); write it as {example}")
    return value


def _report(folder: str, out: Path | None) -> int:
    from planner.sweep.report import format_report, write_report
    from planner.sweep.store import read_results

    results = read_results(folder)
    print(format_report(results))
    if out is not None:
        for path in write_report(results, out):
            print(f"wrote {path}")
    return EXIT_OK


def _run(name: str, args: argparse.Namespace) -> int:
    from planner._io import checked_output as _output
    from planner.sweep.runner import run_sweep
    from planner.sweep.spec import load_sweep
    from planner.sweep.store import read_results

    if args.out is None:
        raise InputError("--out: give the results folder (a new or an earlier one to resume)")
    # The Python API's limit = 0 makes an empty results folder; on the command line it is
    # surely a typo, refused as -1 is.
    if args.limit is not None and args.limit < 1:
        raise InputError(f"--limit: expected a whole number >= 1, got {args.limit}")
    scheduler = _scheduler(args.scheduler)
    # Checked as `planner run` checks its outputs, so that a bad path costs no sweep.
    csv_path = _output("--csv", args.csv, "rows.csv")
    spec = load_sweep(name)
    done = run_sweep(spec, args.out, workers=args.workers, scheduler=scheduler,
                     limit=args.limit, chunk=args.chunk,
                     progress=sys.stderr.isatty() and not args.quiet)
    where = (f"{done.workers} worker{'s' if done.workers != 1 else ''}" if done.workers
             else "nothing left to run")
    print(f"sweep     {spec.name}: {done.skipped + done.ran} of {done.total} scene-runs in "
          f"{done.folder} ({done.skipped} already there, {done.ran} run now, {done.failed} "
          f"of them failed or diverged)")
    if done.ran or done.workers:
        print(f"time      {done.wall:.1f} s on {where} ({done.startup:.1f} s starting the "
              f"cluster), chunks of {done.chunk}, {done.chunks} written"
              + (f", {done.split} split after killing workers" if done.split else ""))
    if done.functions:
        kind = "compiled libraries" if spec.engine in ("compiled", "horizon") else "Function sets"
        f = done.functions
        print(f"functions {kind}: {f.get('built', 0)} built, {f.get('loaded', 0)} loaded from "
              f"the cache, {f.get('reused', 0)} runs reused one (one per problem shape and "
              "worker)")
    if csv_path is not None:
        print(f"wrote     {read_results(done.folder).to_csv(csv_path)}")
    if done.interrupted:
        print(f"planner: interrupted: {done.skipped + done.ran} of {done.total} scene-runs kept; "
              "run the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    if done.lost:
        print(f"planner: {done.lost} chunks could not run on the cluster (not recorded; run "
              f"the same command to retry): {done.errors[0]}", file=sys.stderr)
        return EXIT_ERROR
    return EXIT_OK
