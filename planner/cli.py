"""The ``planner`` command line: ``j``, ``run``, ``problems``, ``bench`` and ``figures``.

Exit codes: 0 success; 2 bad input (a file, key or argument, named in one line); 3 a link
touched an obstacle and ``--fail-on-collision`` was given; 1 anything else (a solver failure, a
diverged simulation); 130 interrupted. ``--debug`` shows the traceback instead of one line.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from planner.errors import InputError, PlannerError

# planner.rollout.ENGINES, spelled out so that --help does not import CasADi (tested equal).
ENGINES = ("auto", "plain", "fused", "compiled", "horizon")

EXIT_OK, EXIT_ERROR, EXIT_INPUT, EXIT_COLLISION, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def _points(text: str, name: str) -> np.ndarray:
    """"30,20 30,50 60,50" -> (3, 2) array (or 3D points "x,y,z ...")."""
    try:
        pts = [[float(c) for c in item.split(",")] for item in text.replace(";", " ").split()]
    except ValueError:
        raise InputError(f"{name}: cannot read {text!r}; write points as \"x,y x,y ...\"") from None
    if not pts or len({len(p) for p in pts}) != 1:
        raise InputError(f"{name}: points must all have the same number of coordinates")
    return np.array(pts)


def _cmd_j(args: argparse.Namespace) -> int:
    from planner.describing import describing_function

    r = describing_function(_points(args.link, "--link"), _points(args.obstacle, "--obstacle"),
                            form=args.form, backend=args.backend)

    def listify(v):
        return None if v is None else np.asarray(v).tolist()

    out = {"J": r.value, "form": r.form, "backend": r.backend, "status": r.status,
           "beta": listify(r.beta), "mu": listify(r.mu), "slack": listify(r.slack),
           "link_point": listify(r.link_point), "obstacle_point": listify(r.obstacle_point)}
    if args.json:
        print(json.dumps(out, indent=2))
        return EXIT_OK
    print(f"J = {r.value:.10g}   ({r.form} form, back-end {r.backend}, {r.status})")
    print(f"beta = {np.round(r.beta, 10).tolist()}")
    print(f"mu   = {np.round(r.mu, 10).tolist()}")
    for name in ("link_point", "obstacle_point"):
        v = getattr(r, name)
        text = "none (that hull takes no part: J = 2 on its side)" if v is None else \
            np.round(v, 10).tolist()
        print(f"{name.replace('_', ' ')}: {text}")
    return EXIT_OK


def _cmd_problems(args: argparse.Namespace) -> int:
    from planner.problem import bundled_problems, load

    for name, path in bundled_problems().items():
        p = load(path)
        print(f"{name:28s} {p.description}")
    return EXIT_OK


def _progress(enabled: bool):
    if not enabled:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=0, unit="step", file=sys.stderr, leave=False)

    def update(k: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.update(k - bar.n)

    return update, bar


def _cmd_run(args: argparse.Namespace) -> int:
    from planner.problem import load
    from planner.rollout import rollout, write_csv

    problem = load(args.problem)
    if args.metric is not None or args.j_min is not None:
        from dataclasses import replace

        av = problem.avoidance
        metric = args.metric or av.metric
        if (metric == "describing") != (av.metric == "describing") and args.j_min is None:
            kind = "the paper's dimensionless J" if av.metric == "describing" else \
                f"a length in {problem.length_unit}"
            raise InputError(f"--j-min: --metric {metric} changes what j_min means (the "
                             f"problem's j_min = {av.j_min:g} is {kind}); give --j-min too")
        j_min = av.j_min if args.j_min is None else args.j_min
        if not j_min > 0 or (metric == "describing" and j_min >= 2):
            raise InputError(f"--j-min: must be > 0 (and < 2 for the paper's J), got {j_min:g}")
        problem = problem.replace(avoidance=replace(av, metric=metric, j_min=j_min))
    if args.law is not None:  # compare the laws on one problem (README, the results table)
        from dataclasses import replace

        problem = problem.replace(avoidance=replace(problem.avoidance, law=args.law))
    for out in (args.csv, args.plot):
        if out is not None and not Path(out).resolve().parent.is_dir():
            raise InputError(f"output: folder {str(Path(out).parent)!r} does not exist")
    if args.plot is not None:  # a typo in the format must not cost the run
        from planner.plotting import figure_format

        figure_format(args.plot)
    update, bar = _progress(sys.stderr.isatty() and not args.quiet)
    traj = rollout(problem, avoidance=False if args.no_avoidance else None, progress=update,
                   engine=args.engine)
    if bar is not None:
        bar.close()
    s = traj.summary()
    unit = problem.length_unit
    written = []
    if args.csv:
        target = Path(args.csv)
        if not traj.ok:  # keep a previous good file; name the partial one plainly
            target = target.with_name(f"{target.stem}.partial{target.suffix or '.csv'}")
        written.append(write_csv(traj, target))
    if args.plot and traj.t.size:
        from planner.plotting import plot_run, save_figure

        target = Path(args.plot)
        if not traj.ok:
            target = target.with_name(f"{target.stem}.partial{target.suffix or '.png'}")
        written.append(save_figure(plot_run(traj), target))
    if args.json:
        print(json.dumps({"problem": problem.name, **s.__dict__, "length_unit": unit,
                          "outputs": [str(w) for w in written]}, indent=2))
    else:
        metric = problem.avoidance.metric
        # The paper's J is dimensionless; the l1 and distance measures are lengths.
        name, of = {"describing": ("J", ""), "l1": ("J_l1", f" {unit}"),
                    "distance": ("D", f" {unit}")}[metric]
        av = "off" if args.no_avoidance or not problem.avoidance.enabled else \
            f"on ({metric}, {name}_min = {problem.avoidance.j_min:g}{of})"
        print(f"problem   {problem.name}   avoidance {av}")
        print(f"min {name:<5} {s.min_j:.4g}{of} (the controller's clearance measure)")
        print(f"clearance min {s.min_clearance:.4g} {unit} (geometric, any link to any obstacle)")
        contact = f"yes, first at t = {s.first_contact:.3f} s" if s.collided else "no"
        print(f"collided  {contact}")
        print(f"tracking  RMS {s.rms_error:.4g} {unit}, max {s.max_error:.4g} {unit} "
              "(after 0.2 s)")
        if problem.avoidance.enabled and not args.no_avoidance and problem.obstacles:
            floor = f", floor {s.floor:.2f}" if s.floor else " (the paper's law: no floor)"
            gave = (f"for {s.gave_way:.3f} s from t = {s.gave_way_from:.3f} s"
                    if s.gave_way_from is not None else "never")
            print(f"law       {problem.avoidance.law}: min {name}/{name}_min {s.min_ratio:.3g}"
                  f"{floor}; the end effector gave way {gave}")
        print(f"time      {s.simulated:.3f} s simulated in {s.wall:.3f} s wall "
              f"({s.simulated / max(s.wall, 1e-9):.1f}x real time), engine {s.engine}; "
              f"{s.setup:.3f} s of it setting up")
        for w in written:
            print(f"wrote     {w}")
    if traj.status == "interrupted":
        print(f"planner: {traj.message}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not traj.ok:
        print(f"planner: simulation {traj.status}: {traj.message}", file=sys.stderr)
        return EXIT_ERROR
    if args.fail_on_collision and s.collided:
        print(f"planner: collision at t = {s.first_contact:.3f} s", file=sys.stderr)
        return EXIT_COLLISION
    return EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    from planner import bench

    rows = bench.run(args.items or None, quick=args.quick)
    print(bench.format_table(rows))
    if args.json:
        bench.write_json(rows, args.json)
    return EXIT_OK


def _cmd_figures(args: argparse.Namespace) -> int:
    from planner.figures import make_figures

    for path in make_figures(Path(args.out)):
        print(f"wrote {path}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="planner", description="Collision-free motion of redundant arms with the paper's "
        "describing function J and configuration control.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)

    j = sub.add_parser("j", help="the describing function J of one link and one obstacle")
    j.add_argument("--link", required=True, help='link vertices, e.g. "30,20 30,50 60,50 60,20"')
    j.add_argument("--obstacle", required=True, help='obstacle vertices, e.g. "10,30 20,70 30,40"')
    j.add_argument("--form", choices=("paper", "l1"), default="paper",
                   help="paper: eq. 16-18 as printed; l1: the same LP with Y free in sign and "
                        "no slacks, which is the L1 distance between the hulls")
    j.add_argument("--backend", default=None, help="LP back-end (default daqp)")
    j.add_argument("--json", action="store_true", help="print JSON")
    j.set_defaults(func=_cmd_j)

    run = sub.add_parser("run", help="roll a problem out and report, export, plot")
    run.add_argument("problem", help="a problem file or a bundled name (see `planner problems`)")
    run.add_argument("--csv", help="write the trajectory as CSV")
    run.add_argument("--plot", help="write a PNG of the run")
    run.add_argument("--no-avoidance", action="store_true", help="switch obstacle avoidance off")
    run.add_argument("--metric", choices=("describing", "l1", "distance"),
                     help="override the problem's clearance measure")
    run.add_argument("--j-min", type=float, default=None,
                     help="override the threshold (needed when --metric changes its meaning)")
    run.add_argument("--law", choices=("nullspace", "paper"), default=None,
                     help="the avoidance law: nullspace (default) or paper (eq. 12 as printed)")
    run.add_argument("--fail-on-collision", action="store_true",
                     help="exit 3 when any link touches an obstacle")
    run.add_argument("--engine", choices=ENGINES, default="auto",
                     help="how the loop is evaluated (same results). auto: fused where it "
                          "applies (an LP metric and an obstacle), else plain. compiled and "
                          "horizon generate C and need a C compiler: the first run of a "
                          "problem compiles it (seconds), later runs load it from a cache")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)

    probs = sub.add_parser("problems", help="list the bundled problems")
    probs.set_defaults(func=_cmd_problems)

    bench = sub.add_parser("bench", help="benchmarks: medians and ratios, as a table")
    bench.add_argument("items", nargs="*",
                       help="j, scaling, model, step, step-scaling, rollout (default all)")
    bench.add_argument("--json", help="also write the table as JSON")
    bench.add_argument("--quick", action="store_true", help="fewer repeats")
    bench.set_defaults(func=_cmd_bench)

    figs = sub.add_parser("figures", help="regenerate every figure in figures/")
    figs.add_argument("--out", default="figures", help="output folder (default figures)")
    figs.set_defaults(func=_cmd_figures)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("planner: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except InputError as exc:
        if args.debug:
            raise
        print(f"planner: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except PlannerError as exc:
        if args.debug:
            raise
        print(f"planner: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except Exception as exc:  # a bug, but the user gets one line unless --debug
        if args.debug:
            raise
        print(f"planner: unexpected error: {type(exc).__name__}: {exc} (rerun with --debug)",
              file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
