"""``planner sweep``: the sweep subcommand's work (the parser lives in :mod:`planner.cli`).

Called by :func:`planner.cli._cmd_sweep` with the parsed arguments; returns the exit code
(0 done; 2 bad input; 1 chunks that could not run; 130 interrupted, finished chunks kept).
This module is imported only when the subcommand runs, so ``planner --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from planner.errors import InputError

EXIT_OK, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 130


def main(args: argparse.Namespace) -> int:
    if args.list:
        return _list()
    target = list(args.target)
    if target and target[0] == "report":
        if len(target) != 2:
            raise InputError("report: give one results folder: planner sweep report RESULTS")
        return _report(target[1], args.out)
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


def _report(folder: str, out: str | None) -> int:
    from planner.sweep.report import format_report, write_report
    from planner.sweep.store import read_results

    results = read_results(folder)
    print(format_report(results))
    if out is not None:
        for path in write_report(results, out):
            print(f"wrote {path}")
    return EXIT_OK


def _run(name: str, args: argparse.Namespace) -> int:
    from planner.sweep.runner import run_sweep
    from planner.sweep.spec import load_sweep
    from planner.sweep.store import read_results

    if args.out is None:
        raise InputError("--out: give the results folder (a new or an earlier one to resume)")
    spec = load_sweep(name)
    if args.csv is not None and not Path(args.csv).resolve().parent.is_dir():
        raise InputError(f"--csv: folder {str(Path(args.csv).parent)!r} does not exist")
    done = run_sweep(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                     limit=args.limit, chunk=args.chunk,
                     progress=sys.stderr.isatty() and not args.quiet)
    where = f"{done.workers} workers" if done.workers else "nothing left to run"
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
    if args.csv is not None:
        print(f"wrote     {read_results(done.folder).to_csv(args.csv)}")
    if done.interrupted:
        print(f"planner: interrupted: {done.skipped + done.ran} of {done.total} scene-runs kept; "
              "run the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    if done.lost:
        print(f"planner: {done.lost} chunks could not run on the cluster (not recorded; run "
              f"the same command to retry): {done.errors[0]}", file=sys.stderr)
        return EXIT_ERROR
    return EXIT_OK
