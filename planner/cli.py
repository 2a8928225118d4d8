"""The ``planner`` command line: ``j``, ``run``, ``problems``, ``bench``, ``figures``, ``sweep``.

Exit codes: 0 success; 2 bad input (a file, key or argument, named in one line, before any
work); 3 a link touched an obstacle and ``--fail-on-collision`` was given; 1 anything else (a
solver failure, a diverged simulation); 130 interrupted; 141 the reader of the output went
away (``planner run ... | head -3``: quiet, as for any program stopped by SIGPIPE).
``--debug`` shows the traceback instead of one line.

Numbers are printed without solver noise: the LP answers to 7 significant digits (the
certificate checks them to 1e-7), entries below 1e-7 of their vector's largest printed as 0;
the run summary to 4 significant digits in text and 6 in JSON. Links are numbered from 1 at
the base in every message, as in the paper and the CSV's columns (the Python API indexes
them from 0).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from planner import __version__
from planner._io import checked_output as _output
from planner.errors import InputError, PlannerError

# planner.rollout.ENGINES and planner.describing.BACKENDS, spelled out so that --help does not
# import CasADi (both tested equal).
ENGINES = ("auto", "plain", "fused", "compiled", "horizon")
BACKENDS = ("daqp", "qpsolvers:daqp", "qpsolvers:highs", "casadi:highs", "casadi:clp",
            "reference")
METRICS = ("describing", "l1", "distance")

EXIT_OK, EXIT_ERROR, EXIT_INPUT, EXIT_COLLISION, EXIT_INTERRUPTED, EXIT_PIPE = \
    0, 1, 2, 3, 130, 141


# --------------------------------------------------------------------------- numbers



# What the time line adds about the run's Functions (Summary.functions, compiled or not): the
# first run of a problem shape builds them, later ones of any scene of that shape reuse them.
_FUNCTIONS = {
    ("built", True): " (compiled this problem shape's library; later runs of the shape load it)",
    ("loaded", True): " (this problem shape's library, compiled earlier, loaded)",
}


def significant(value: float, digits: int) -> float:
    """``value`` rounded to ``digits`` significant digits; -0.0 becomes 0.0, inf stays."""
    if not math.isfinite(value) or value == 0.0:
        return 0.0 if value == 0.0 else value
    return float(f"{value:.{digits}g}") + 0.0


def tidy(values: Any, digits: int = 7) -> Any:
    """An array as a list with ``digits`` significant digits relative to its largest entry:
    entries below 10^-digits of it are noise (the LP answers are certified to 1e-7) and print
    as 0. None stays None."""
    if values is None:
        return None
    arr = np.asarray(values, dtype=float)
    top = float(np.max(np.abs(arr))) if arr.size else 0.0
    if top == 0.0 or not math.isfinite(top):
        return (arr + 0.0).tolist()
    decimals = digits - 1 - math.floor(math.log10(top))
    return (np.round(arr, decimals) + 0.0).tolist()  # + 0.0: no -0.0


def _json_numbers(value: Any, digits: int = 6) -> Any:
    """Every float in a JSON-able structure to ``digits`` significant digits; inf -> null."""
    if isinstance(value, float):
        return significant(value, digits) if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_numbers(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_numbers(v, digits) for v in value]
    return value


def _snap(value: float, scale: float) -> float:
    """0 for a value within 1e-9 of ``scale`` of zero (rounding, not a measurement)."""
    return 0.0 if abs(value) <= 1e-9 * scale else value


def _g(value: float, digits: int = 4) -> str:
    """A number for text output: ``digits`` significant digits, never "-0"."""
    return f"{significant(value, digits):.{digits}g}"


# --------------------------------------------------------------------------- inputs


def _points(text: str, flag: str) -> np.ndarray:
    """"30,20 30,50 60,50" -> (3, 2) array (or 3D points "x,y,z ..."); errors name ``flag``."""
    from planner.geometry import as_points

    example = "\"30,20 30,50 60,50\" (x,y pairs, or x,y,z, separated by spaces)"
    items = text.replace(";", " ").split()
    if not items:
        raise InputError(f"{flag}: no points given; write them as {example}")
    try:
        pts = [[float(c) for c in item.split(",")] for item in items]
    except ValueError:
        raise InputError(f"{flag}: cannot read {text!r}; write points as {example}") from None
    sizes = sorted({len(p) for p in pts})
    if len(sizes) != 1:
        raise InputError(f"{flag}: every point needs the same number of coordinates; {text!r} "
                         f"mixes {' and '.join(map(str, sizes))}")
    try:
        return as_points(flag, pts)
    except InputError as exc:
        raise InputError(str(exc).replace("p = 2 or 3 coordinates", "2 or 3 coordinates")
                         ) from None


def _folder(flag: str, value: str) -> Path:
    """An output folder, created (with its parents) if missing; an error if a file is there."""
    if not value.strip():
        raise InputError(f"{flag}: empty path; give a folder such as figures")
    path = Path(value).expanduser()
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag}: {value!r} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{flag}: cannot create {value!r}: {exc.strerror or exc}") from None
    return path


# --------------------------------------------------------------------------- commands


def _cmd_j(args: argparse.Namespace) -> int:
    link, obstacle = _points(args.link, "--link"), _points(args.obstacle, "--obstacle")
    if link.shape[1] != obstacle.shape[1]:
        raise InputError(f"--obstacle: points have {obstacle.shape[1]} coordinates, --link's "
                         f"have {link.shape[1]}")
    from planner.describing import describing_function

    r = describing_function(link, obstacle, form=args.form, backend=args.backend)
    out = {"J": significant(r.value, 7), "form": r.form, "backend": r.backend,
           "status": r.status, "beta": tidy(r.beta), "mu": tidy(r.mu), "slack": tidy(r.slack),
           "link_point": tidy(r.link_point), "obstacle_point": tidy(r.obstacle_point)}
    if args.json:
        print(json.dumps(out, indent=2))
        return EXIT_OK
    print(f"J = {out['J']:.7g}   ({r.form} form, back-end {r.backend}, {r.status})")
    print(f"beta = {out['beta']}   (weights of the --link vertices)")
    print(f"mu   = {out['mu']}   (weights of the --obstacle vertices)")
    for name in ("link_point", "obstacle_point"):
        v = out[name]
        text = "none (that hull takes no part: J = 2 on its side)" if v is None else v
        print(f"{name.replace('_', ' ')}: {text}")
    return EXIT_OK


def _cmd_problems(args: argparse.Namespace) -> int:
    from planner.problem import bundled_problems, problem_listing

    for name, (description, needs) in problem_listing(bundled_problems()).items():
        print(f"{name:28s} {description}" + (f"  [needs {needs}]" if needs else ""))
    return EXIT_OK


def _cmd_robots(args: argparse.Namespace) -> int:
    from planner.robots.catalog import ROBOTS, example_robot_data, robot_files

    try:
        share = example_robot_data()
    except ImportError as exc:
        share = None
        note = str(exc)
    for name, robot in ROBOTS.items():
        print(f"{name:8s} {robot.about}; tip {robot.tip}")
        if share is not None:
            urdf, srdf = robot_files(name)
            print(f"{'':8s} urdf {urdf}")
            if srdf is not None:
                print(f"{'':8s} srdf {srdf}")
        if robot.fixed_joints:  # what a copy of the URDF needs in its [robot] table
            fixed = ", ".join(f"{j} = {v:.1f}" for j, v in robot.fixed_joints.items())
            print(f"{'':8s} fixed_joints = {{ {fixed} }}")
    if share is None:
        print(f"(files not listed: {note})")
    else:
        print(f"package_dirs for these URDFs, copied or edited: [\"{share}\"]")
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


def _with_overrides(problem, args: argparse.Namespace):
    """The problem with --metric / --j-min / --law applied (checked before any work)."""
    if getattr(args, "law", None) is not None:  # compare the laws on one problem
        problem = problem.replace(avoidance=dataclasses.replace(problem.avoidance, law=args.law))
    if args.metric is None and args.j_min is None:
        return problem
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
    return problem.replace(avoidance=dataclasses.replace(av, metric=metric, j_min=j_min))


def _contacts_text(contacts, limit: int = 4, bodies: Sequence[str] | None = None) -> str:
    """Who touched whom and when; a spatial arm's bodies by their URDF link names."""
    def who(c) -> str:
        return f"link {c.link}" if bodies is None else bodies[c.link - 1]

    parts = [f"{who(c)} with {c.obstacle} at t = {c.first:.3f} s"
             + (f" (until {c.last:.3f} s)" if c.last > c.first else "") for c in contacts]
    more = f", and {len(parts) - limit} more pairs" if len(parts) > limit else ""
    return ", ".join(parts[:limit]) + more


def _cmd_run(args: argparse.Namespace) -> int:
    from planner.problem import load

    # Everything that can be wrong is checked before the run, so that a typo costs nothing.
    csv_path = _output("--csv", args.csv, "run.csv")
    plot_path = _output("--plot", args.plot, "run.png")
    if csv_path is not None and plot_path is not None and \
            csv_path.resolve() == plot_path.resolve():
        raise InputError(f"--plot: the same file as --csv ({args.csv!r})")
    if plot_path is not None:
        from planner.plotting import figure_format

        # figure_format reads no suffix as png (for the Python API); on the command line
        # `--plot fig4` is more likely a forgotten suffix than a wish for a PNG named fig4.
        if not plot_path.suffix:
            from matplotlib.backend_bases import FigureCanvasBase

            formats = ", ".join(sorted(FigureCanvasBase.get_supported_filetypes()))
            raise InputError(f"--plot: {args.plot!r} has no suffix to name its format; add "
                             f"one, such as {args.plot + '.png'!r} (formats: {formats})")
        figure_format(plot_path, "--plot")
    problem = _with_overrides(load(args.problem), args)

    from planner.rollout import rollout, write_csv

    update, bar = _progress(sys.stderr.isatty() and not args.quiet)
    traj = rollout(problem, avoidance=False if args.no_avoidance else None, progress=update,
                   engine=args.engine)
    if bar is not None:
        bar.close()
    s = traj.summary()
    problem = traj.problem  # as it was run (--no-avoidance recorded)
    unit = problem.length_unit
    written = []
    if csv_path is not None:
        target = csv_path
        if not traj.ok:  # keep a previous good file; name the partial one plainly
            target = target.with_name(f"{target.stem}.partial{target.suffix or '.csv'}")
        written.append(write_csv(traj, target))
    if plot_path is not None and traj.t.size:
        from planner.plotting import plot_run, save_figure

        target = plot_path
        if not traj.ok:
            target = target.with_name(f"{target.stem}.partial{target.suffix or '.png'}")
        written.append(save_figure(plot_run(traj), target))
    av = problem.avoidance
    # J, D and the clearance are >= 0 exactly; a last-bit negative value is rounding, and a
    # value below 1e-9 of its scale (j_min; the arm's reach) prints as 0.
    bodies = None
    if problem.spatial:
        from planner.problem import build_arm

        arm = build_arm(problem)
        bodies, reach = arm.bodies, arm.reach / problem.scale
    else:
        reach = float(sum(problem.robot.lengths))
    s = dataclasses.replace(s, min_j=_snap(s.min_j, av.j_min),
                            min_clearance=_snap(s.min_clearance, reach))
    step, joint, when = traj.largest_torque_step()
    names = getattr(arm, "joint_names", None) if problem.spatial else None
    joint_name = names[joint] if names else f"joint {joint + 1}"
    effort = float(arm.limits.effort[joint]) if problem.spatial else math.inf
    if args.json:
        summary = dataclasses.asdict(s)
        summary["largest_torque_step"] = {"n_m": step, "joint": joint_name, "t": when}
        summary["contacts"] = [dataclasses.asdict(c) for c in s.contacts]
        print(json.dumps(_json_numbers({
            "problem": problem.name, "length_unit": unit,
            "avoidance": {"enabled": av.enabled, "metric": av.metric, "j_min": av.j_min},
            **summary, "outputs": [str(w) for w in written]}), indent=2))
    else:
        # The paper's J is dimensionless; the l1 and distance measures are lengths.
        name, of = {"describing": ("J", ""), "l1": ("J_l1", f" {unit}"),
                    "distance": ("D", f" {unit}")}[av.metric]
        state = f"on ({av.metric}, {name}_min = {_g(av.j_min)}{of})" if av.enabled else "off"
        print(f"problem   {problem.name}   avoidance {state}")
        if traj.status != "completed":
            print(f"status    {traj.status.upper()}: {traj.message}; what follows covers "
                  f"the {s.simulated:.3f} s simulated of {problem.simulation.duration:g} s")
        if math.isfinite(s.min_j):
            print(f"min {name:<5} {_g(s.min_j)}{of} (the controller's clearance measure)")
        if problem.obstacles:
            where = ("the URDF's collision meshes to any obstacle (coal, certified)"
                     if problem.spatial else "geometric, any link to any obstacle")
            print(f"clearance min {_g(s.min_clearance)} {unit} ({where})")
        else:
            print("clearance no obstacles")
        if problem.spatial:
            print(f"self      min {_g(s.min_self_clearance)} {unit} (between the arm's own "
                  "bodies, meshes)")
            for line in s.self_pairs_left_out:
                print(f"self      {line}")
            limits = ("LEFT a joint limit" if s.left_limits else "inside every joint limit")
            print(f"limits    {limits}: min margin {_g(s.min_joint_margin)} rad; torques "
                  f"saturated in {s.saturated} samples")
            if s.fastest_joint:
                print(f"speed     max |dq| {_g(s.max_speed_ratio, 3)} of its URDF velocity "
                      f"limit ({s.fastest_joint})")
        if step > 0:
            share = (f", {_g(step / effort, 2)}x its {_g(effort)} N m effort"
                     if math.isfinite(effort) and effort > 0 else "")
            print(f"torques   largest change in one sample {_g(step, 3)} N m ({joint_name}"
                  f"{share}) at t = {when:.3f} s")
        contact = f"yes: {_contacts_text(s.contacts, bodies=bodies)}" if s.collided else "no"
        print(f"collided  {contact}")
        if s.simulated > s.settle:
            print(f"tracking  RMS {_g(s.rms_error)} {unit}, max {_g(s.max_error)} {unit} "
                  f"(after {s.settle:g} s)")
        else:
            print(f"tracking  not judged: the run ended at t = {s.simulated:.3f} s, within the "
                  f"approach ({s.settle:g} s)")
        if problem.avoidance.enabled and not args.no_avoidance and problem.obstacles:
            floor = f", floor {s.floor:.2f}" if s.floor else " (the paper's law: no floor)"
            if s.floor and s.start_ratio < s.floor:
                floor += f" (started inside it, at {s.start_ratio:.3g}: held from there)"
            gave = (f"for {s.gave_way:.3f} s from t = {s.gave_way_from:.3f} s"
                    if s.gave_way_from is not None else "never")
            if traj.yielding.size and traj.yielding[-1] > 0:
                gave += (f", and was still giving way at the end ({_g(traj.error[-1])} "
                         f"{unit} from where it should be)")
            print(f"law       {problem.avoidance.law}: min {name}/{name}_min {s.min_ratio:.3g}"
                  f"{floor}; the end effector gave way {gave}")
        origin = _FUNCTIONS.get((s.functions, s.engine in ("compiled", "horizon")), "")
        print(f"time      {s.simulated:.3f} s simulated in {s.wall:.3f} s wall "
              f"({_g(s.simulated / max(s.wall, 1e-9), 3)}x real time), engine {s.engine}; "
              f"{s.setup:.3f} s of it setting up{origin}")
        for w in written:
            print(f"wrote     {w}")
    if traj.status == "interrupted":
        print(f"planner: {traj.message}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not traj.ok:
        print(f"planner: simulation {traj.status}: {traj.message}", file=sys.stderr)
        return EXIT_ERROR
    if args.fail_on_collision and s.failed:
        if s.collided:
            print(f"planner: collision: {_contacts_text(s.contacts, limit=1, bodies=bodies)}",
                  file=sys.stderr)
        if s.left_limits:
            print(f"planner: a joint left its limits (margin {_g(s.min_joint_margin)} rad)",
                  file=sys.stderr)
        return EXIT_COLLISION
    return EXIT_OK


# planner.bench.ITEMS' names, written out so that `planner --help` does not import the bench
# (tests/test_cli.py checks that the two agree).
BENCH_ITEMS = ("j", "scaling", "batch", "hulls", "model", "step", "step-scaling", "rollout",
               "geometry3d", "spatial", "sweep")


def _cmd_bench(args: argparse.Namespace) -> int:
    json_path = _output("--json", args.json, "bench.json")
    from planner import bench

    rows = bench.run(args.items or None, quick=args.quick)
    print(bench.format_table(rows))
    if json_path is not None:
        bench.write_json(rows, json_path)
    return EXIT_OK


def _cmd_figures(args: argparse.Namespace) -> int:
    out = _folder("--out", args.out)
    from planner.figures import make_figures

    for path in make_figures(out):
        print(f"wrote {path}")
    return EXIT_OK


def _cmd_sweep(args: argparse.Namespace) -> int:
    """``planner sweep SWEEP --out RESULTS``, ``planner sweep report RESULTS``, ``--list``."""
    from planner.sweep import cli as sweep_cli  # lazily: Dask and pyarrow load only here

    return sweep_cli.main(args)


# --------------------------------------------------------------------------- parser


class _Parser(argparse.ArgumentParser):
    """argparse's parser with its errors in one line, like every other planner error."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _sub(sub, name: str, help: str, description: str) -> argparse.ArgumentParser:
    return sub.add_parser(name, help=help, description=description,
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="planner", description="Collision-free motion of redundant arms with the paper's "
        "describing function J and configuration control.",
        epilog="Exit codes: 0 ok, 2 bad input, 3 a collision with --fail-on-collision, "
               "1 anything else, 130 interrupted. Links are numbered from 1 at the base, as "
               "in the paper.")
    parser.add_argument("--version", action="version", version=f"planner {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    j = _sub(sub, "j", "the describing function J of one link and one obstacle",
             "The paper's describing function J (eq. 16-18) of one link and one obstacle, "
             "each given\nby its vertices; prints J, the weights beta (link) and mu "
             "(obstacle) and the two\ncritical points (eq. 35).\n\n"
             "example: planner j --link \"30,20 30,50 60,50 60,20\" --obstacle \"5,30 15,70 "
             "25,40\"\n         (the paper's Fig. 1 pair at d = 5: J = 1/6)")
    j.add_argument("--link", required=True,
                   help='link vertices, e.g. "30,20 30,50 60,50 60,20" (2D or 3D points)')
    j.add_argument("--obstacle", required=True, help='obstacle vertices, e.g. "5,30 15,70 25,40"')
    j.add_argument("--form", choices=("paper", "l1"), default="paper",
                   help="paper: eq. 16-18 as printed; l1: the same LP with Y free in sign and "
                        "no slacks, which is the L1 distance between the hulls (default paper)")
    j.add_argument("--backend", choices=BACKENDS, default=None, metavar="BACKEND",
                   help="LP back-end: " + ", ".join(BACKENDS) + " (default daqp; reference "
                        "is scipy's linprog)")
    j.add_argument("--json", action="store_true", help="print JSON")
    j.set_defaults(func=_cmd_j)

    run = _sub(sub, "run", "roll a problem out and report, export, plot",
               "Roll a problem out: the configuration controller against the arm's full "
               "Lagrangian\ndynamics, sampled at the problem's rate. Prints the summary "
               "(clearance, which link\ntouched which obstacle and when, tracking error, "
               "timing); writes the trajectory as\nCSV (lengths in the problem's unit, "
               "stated in the file's # lines) and a figure.\nOutput paths are checked before "
               "the run.\n\n"
               "example: planner run paper-fig4 --csv fig4.csv --plot fig4.png")
    run.add_argument("problem", help="a problem file or a bundled name (see `planner problems`)")
    run.add_argument("--csv", metavar="FILE", help="write the trajectory as CSV")
    run.add_argument("--plot", metavar="FILE",
                     help="write a figure of the run (format from the suffix: png, pdf, svg...)")
    run.add_argument("--no-avoidance", action="store_true", help="switch obstacle avoidance off")
    run.add_argument("--metric", choices=METRICS,
                     help="override the problem's clearance measure: describing (the paper's "
                          "J), l1 or distance (lengths; give --j-min in the problem's unit)")
    run.add_argument("--j-min", type=float, default=None,
                     help="override the threshold (needed when --metric changes its meaning)")
    run.add_argument("--law", choices=("nullspace", "paper"), default=None,
                     help="the avoidance law: nullspace (default) or paper (eq. 12 as printed)")
    run.add_argument("--fail-on-collision", action="store_true",
                     help="exit 3 when any link touches an obstacle; for a spatial arm also "
                          "when two of its bodies touch or a joint leaves its URDF limits")
    run.add_argument("--engine", choices=ENGINES, default="auto",
                     help="how the loop is evaluated (same results). auto: fused where it "
                          "applies (an LP metric and an obstacle), else plain. compiled and "
                          "horizon generate C and need a C compiler: the first run of a "
                          "problem compiles it (seconds), later runs load it from a cache")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)

    probs = _sub(sub, "problems", "list the bundled problems",
                 "List the bundled problems (the files in problems/, installed with the "
                 "package):\nany of these names works where `planner run` takes a problem.")
    probs.set_defaults(func=_cmd_problems)

    robots = _sub(sub, "robots", "list the named robots and where their files are",
                  "List the named robots ([robot] model = NAME) with their URDF and SRDF as "
                  "installed\n(example-robot-data), and the package_dirs a copy of one needs "
                  "(urdf = \"my_arm.urdf\").")
    robots.set_defaults(func=_cmd_robots)

    bench = _sub(sub, "bench", "benchmarks: medians and ratios, as a table",
                 "Time J, the robot model, the control step and whole rollouts: medians "
                 "(min, max) over\nrepeats, ratios measured in the same run, and the "
                 "project's speed targets beside\nthe measured figures.")
    bench.add_argument("items", nargs="*",
                       help=f"{', '.join(BENCH_ITEMS)} (default all)")
    bench.add_argument("--json", metavar="FILE", help="also write the table as JSON")
    bench.add_argument("--quick", action="store_true", help="fewer repeats")
    bench.set_defaults(func=_cmd_bench)

    sw = _sub(sub, "sweep", "run a sweep of scenes on Dask, or report its results",
              "planner sweep SWEEP.toml --out RESULTS: run every scene-run of a sweep (a file or "
              "a bundled\nname) on an embedded Dask cluster or --scheduler, results as Parquet; "
              "the same command\nresumes. planner sweep report RESULTS [--out DIR]: tables and "
              "figures.\nplanner sweep --list: the bundled sweeps.")
    sw.add_argument("target", nargs="*", metavar="SWEEP | report RESULTS",
                    help="a sweep file or bundled sweep; or the word report and a results "
                         "folder (write ./report for a sweep file named report)")
    sw.add_argument("--out", help="the results folder (run) or the report's folder (report)")
    sw.add_argument("--workers", type=int, help="workers (default: one per core)")
    sw.add_argument("--scheduler", help="address of a running Dask scheduler "
                    "(tcp://host:8786) instead of an embedded cluster")
    sw.add_argument("--limit", type=int, help="only the first N scene-runs")
    sw.add_argument("--chunk", type=int, help="scene-runs per Dask task (default automatic)")
    sw.add_argument("--csv", help="also write every row as CSV")
    sw.add_argument("--list", action="store_true", help="list the bundled sweeps")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=_cmd_sweep)

    figs = _sub(sub, "figures", "regenerate the README's figures",
                "Draw every figure of the README (the paper's Fig. 1, 3 and 4 reproduced, "
                "each bundled\nscene with and without avoidance, where J stops being a "
                "distance) into a folder,\ncreated if missing.")
    figs.add_argument("--out", default="figures",
                      help="output folder, created with its parents (default ./figures)")
    figs.set_defaults(func=_cmd_figures)
    return parser


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so that the interpreter's final flush
    does not print a second BrokenPipeError."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout without a file descriptor (captured, closed)
        pass


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # --help, --version, a bad option: argparse has printed
        return done.code if isinstance(done.code, int) else EXIT_OK if done.code is None \
            else EXIT_INPUT
    terminated = _terminate_as_interrupt()
    try:
        code = args.func(args)
        sys.stdout.flush()  # here, so that a closed pipe is reported below, not at exit
        return code
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_PIPE
    except KeyboardInterrupt as exc:
        print(f"planner: interrupted{f' {exc}' if str(exc) else ''}", file=sys.stderr)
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
    finally:
        if terminated is not None:
            signal.signal(signal.SIGTERM, terminated)


def _terminate_as_interrupt():
    """SIGTERM (a batch scheduler's time limit, `kill`) handled as Ctrl-C is: a run keeps its
    partial CSV, a sweep its finished chunks and says how to resume, instead of dying
    mid-write. Returns the previous handler (None where none can be set: not the main
    thread)."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt("(SIGTERM)")

    try:
        return signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # signal only works in the main thread
        return None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
