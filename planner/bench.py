"""Benchmarks behind ``planner bench``: medians, ranges and same-run ratios, as rows.

Each item is one function returning :class:`Row` objects, registered in :data:`ITEMS`:

* ``j``: all-pairs J of a 4-link segment arm against 3 boxes (12 pairs, mm) in one
  :func:`~planner.describing.describing_matrix` call, cold and with a reused
  :class:`~planner.describing.DescribingWorkspace` over slowly changing poses, against scipy's
  ``linprog`` (HiGHS) and CasADi's conic HiGHS on the same 12 LPs (and coal's GJK distance
  when ``coal`` is importable).
* ``scaling``: J of one pair as the total vertex count grows, with the fitted growth exponent.
* ``model``: the robot model (joint positions, Je, link vertices, H, l + g) at one state.
* ``step``: one control step of the paper's Fig. 4 problem, broken down into its parts, next
  to the rollout's fused engine (:class:`planner.step.FusedStep`) where the package has it.
* ``geometry3d``: the exact 3D intersection test against the brute-force separating axes, the
  Panda's collision check (:class:`planner.geometry.ArmCollision`: coal through Pinocchio,
  certified) against 3 boxes and over its self pairs, and how often coal's GJK answers fail the
  separating-plane certificate on adversarial convex pairs.
* ``rollout``: wall time and real-time factor of the Fig. 4 rollout, its fixed cost and (full
  mode) each engine; peak memory and real-time factor of a 10 s rollout at 1 kHz in a fresh
  process (peak = the process's own VmHWM: on Linux ru_maxrss is inherited across fork/exec).
* ``sweep``: :mod:`planner.sweep` on a LocalCluster of 1 and 2 workers against a plain loop of
  rollout() calls on the same 200 random Fig. 4-shaped scenes; the per-scene setup; (full
  mode) the compiled engine's per-scene time on new scenes against the default engine's.

The machine is shared and noisy, so every number is a median over many timed calls (each call
timed alone with :func:`time.perf_counter_ns`, after a warm-up, with the garbage collector
off), and every ratio compares contenders measured in the same run, interleaved round by round
(alternating their order), so that a slow spell of the machine hits all of them alike. A
ratio is always this row's median over the median of the row named in ``ratio_to``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import gc
import importlib.metadata
import importlib.util
import inspect
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.errors import InputError

__all__ = ["ITEMS", "Row", "format_table", "machine", "run", "write_json"]


@dataclass(frozen=True)
class Row:
    """One measured quantity.

    Attributes:
        item: the bench item that produced it (a key of :data:`ITEMS`).
        what: what was measured.
        median, min, max: over the timed repeats, in ``unit``.
        unit: e.g. ``"us"``, ``"s"``, ``"MB"``; ``""`` for a pure number.
        ratio: this row's median / the median of the row named ``ratio_to`` (same run), or None.
        ratio_to: the ``what`` of the reference row, or None.
        note: repeats, targets (met or not, with the measured figure) and caveats.
    """

    item: str
    what: str
    median: float
    min: float
    max: float
    unit: str
    ratio: float | None = None
    ratio_to: str | None = None
    note: str = ""


# --------------------------------------------------------------------------- timing


def _time_calls(fn: Callable[[], object], reps: int) -> list[int]:
    out = []
    for _ in range(reps):
        t0 = time.perf_counter_ns()
        fn()
        out.append(time.perf_counter_ns() - t0)
    return out


def _interleaved(contenders: dict[str, tuple[Callable[[], object], int]], rounds: int,
                 warmup: int = 3) -> dict[str, np.ndarray]:
    """Time each contender ``reps`` calls per round, the order reversed every other round.

    Returns each contender's per-call times in nanoseconds, all rounds concatenated (round r's
    calls are ``[r * reps, (r + 1) * reps)``).
    """
    for fn, _ in contenders.values():
        for _ in range(warmup):
            fn()
    samples: dict[str, list[int]] = {name: [] for name in contenders}
    order = list(contenders.items())
    enabled = gc.isenabled()
    gc.disable()
    try:
        for r in range(rounds):
            for name, (fn, reps) in order if r % 2 == 0 else reversed(order):
                samples[name] += _time_calls(fn, reps)
    finally:
        if enabled:
            gc.enable()
    return {name: np.asarray(v, dtype=float) for name, v in samples.items()}


def _cycle(fns: Sequence[Callable[[], object]]) -> Callable[[], object]:
    """A callable that calls fns[0], fns[1], ... in turn, wrapping around."""
    state = [0]

    def call() -> object:
        k = state[0]
        state[0] = k + 1 if k + 1 < len(fns) else 0
        return fns[k]()

    return call


def _row(item: str, what: str, samples_ns: np.ndarray, *, unit: str = "us", per: float = 1.0,
         note: str = "", ref: Row | None = None) -> Row:
    """A Row from raw call times (ns), divided by ``per`` (e.g. the number of pairs)."""
    scale = {"ns": 1.0, "us": 1e3, "ms": 1e6, "s": 1e9}[unit] * per
    v = np.asarray(samples_ns, dtype=float) / scale
    median = float(np.median(v))
    ratio = median / ref.median if ref is not None else None
    text = f"n={v.size}, mean {_number(float(v.mean()))}" + (f"; {note}" if note else "")
    return Row(item, what, median, float(v.min()), float(v.max()), unit, ratio,
               ref.what if ref is not None else None, text)


def _target(value: float, op: str, limit: float, unit: str, label: str = "target") -> str:
    """``"target <= 5 us: met (2.5 us)"`` or ``"target <= 5 us: not met (9.1 us, 1.83x the
    target)"``.

    The targets are the project's own goals, stated beside the figure they judge: a reader
    sees what was measured, what it is compared to, and by how much it is off.
    """
    ok = {"<": value < limit, "<=": value <= limit, ">": value > limit,
          ">=": value >= limit}[op]
    unit_text = f" {unit}" if unit else ""
    head = f"{label} {op} {limit:g}{unit_text}"
    measured = f"{value:.3g}{unit_text}"
    if ok:
        return f"{head}: met ({measured})"
    ratio = value / limit if limit != 0 else math.inf
    return f"{head}: not met ({measured}, {ratio:.3g}x the target)"


# --------------------------------------------------------------------------- machine


def _revision() -> str:
    """The package version and, in a git checkout, its commit and how many files differ."""
    text = importlib.metadata.version("planner")
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}  # read-only: never touch the index
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, env=env,
                             capture_output=True, text=True, timeout=10, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, env=env, capture_output=True, text=True, timeout=10,
                               check=True)
    except (OSError, subprocess.SubprocessError):
        return text
    changed = len(dirty.stdout.splitlines())
    return f"{text} at {sha.stdout.strip()}" + (f" + {changed} modified files" if changed else "")


def machine() -> dict[str, str]:
    """The machine and the versions that the numbers depend on."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                if key.strip() == "model name":
                    cpu = value.strip()
                elif key.strip() == "cpu MHz":
                    cpu += f" @ {float(value):.0f} MHz"
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count() or 0
    info = {
        "platform": platform.platform(),
        "cpu": cpu,
        "cores": f"{os.cpu_count()} ({usable} usable)",
        "python": platform.python_version(),
    }
    for dist in ("numpy", "scipy", "casadi", "daqp", "highspy", "coal"):
        try:
            info[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            info[dist] = "not installed" if importlib.util.find_spec(dist) is None else \
                "importable, no package metadata"
    info["planner"] = _revision()
    try:
        info["load average"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        pass
    return info


# --------------------------------------------------------------------------- item: j


_Q0 = np.array([np.pi / 4, -np.pi / 2, np.pi / 2, -np.pi / 2])  # the Fig. 4 start pose


def _box(x0: float, y0: float, w: float, h: float) -> np.ndarray:
    return np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]], dtype=float)


# Three boxes (mm) around the arm's Fig. 4 workspace: the paper's block, one below the arm and
# one beyond the tip. Over the pose sequence the pairs range from contact (J = 0) to J = 2.
_J_OBSTACLES = (_box(175, 105, 60, 30), _box(60, -70, 60, 40), _box(300, 20, 40, 60))


def _arm_poses(count: int) -> list[list[np.ndarray]]:
    """Link vertex sets (mm) of a 4-link segment arm (0.1 m links) at ``count`` poses.

    Each joint swings 0.25 rad about the Fig. 4 start pose with a period of ``count`` poses
    (at most 1.6 mrad from one pose to the next: what a 1 kHz loop sees at ~1.6 rad/s).
    """
    from planner.robots import PlanarArm

    arm = PlanarArm([0.1] * 4, [1.0] * 4)
    k = np.arange(count)[:, None]
    qs = _Q0 + 0.25 * np.sin(2 * np.pi * k / count + np.arange(4))
    return [[v * 1000.0 for v in arm.link_vertices(q)] for q in qs]


def _coal_pairs(links: list[np.ndarray], obstacles: Sequence[np.ndarray]
                ) -> Callable[[], object]:
    """GJK distance of every (segment, box) pair with coal, the plane embedded in 3D.

    A segment is a capsule of radius 0 lying in the z = 0 plane, a box a coal Box of height
    1 mm centred on that plane; the distance is the same planar Euclidean distance.
    """
    import coal

    request, result = coal.DistanceRequest(), coal.DistanceResult()
    shapes = []
    for h in links:
        a, b = h[0], h[-1]
        d = b - a
        length = float(np.hypot(*d))
        angle = math.atan2(d[1], d[0])
        c, s = math.cos(angle), math.sin(angle)
        # Capsule axis is local z: rotate z onto the link direction in the xy plane.
        rot = np.array([[0.0, -s, c], [0.0, c, s], [-1.0, 0.0, 0.0]])
        tf = coal.Transform3s(rot, np.r_[(a + b) / 2, 0.0])
        shapes.append((coal.Capsule(0.0, length), tf))
    targets = []
    for f in obstacles:
        lo, hi = f.min(axis=0), f.max(axis=0)
        tf = coal.Transform3s(np.eye(3), np.r_[(lo + hi) / 2, 0.0])
        targets.append((coal.Box(float(hi[0] - lo[0]), float(hi[1] - lo[1]), 1.0), tf))

    def call() -> list[float]:
        out = []
        for shape, tf in shapes:
            for box, tf_box in targets:
                result.clear()
                out.append(coal.distance(shape, tf, box, tf_box, request, result))
        return out

    return call


def bench_j(quick: bool) -> list[Row]:
    """All-pairs J (12 pairs) against linprog, CasADi's conic HiGHS and (if present) coal."""
    from scipy.optimize import linprog

    from planner import describing
    from planner.describing import DescribingWorkspace, describing_matrix, primal_lp

    poses = _arm_poses(1000)
    obstacles = list(_J_OBSTACLES)
    pairs = len(poses[0]) * len(obstacles)
    workspace = DescribingWorkspace("paper")
    s, p = poses[0][0].shape
    k = obstacles[0].shape[0]
    slow_poses = poses[::10]  # the slow contenders walk the same path in coarser steps
    lps = [[primal_lp(h, f, "paper") for h in links for f in obstacles] for links in slow_poses]

    def ours(links, ws=None, form="paper", compiled=False):
        return lambda: describing_matrix(links, obstacles, form=form, workspace=ws,
                                         compiled=compiled)

    def with_linprog(lp):
        return lambda: [linprog(c, A_eq=a, b_eq=b, bounds=(0, None), method="highs")
                        for c, a, b in lp]

    def with_casadi(links):
        return lambda: describing_matrix(links, obstacles, backend="casadi:highs")

    def conic_only(conic, items):
        return lambda: [conic(g=c, a=a, lba=b, uba=b, lbx=0.0, ubx=np.inf) for c, a, b in items]

    names = {"cold": "J, 12 pairs, one describing_matrix call, cold (per pair)",
             "warm": "J, same, reused DescribingWorkspace over moving poses (per pair)",
             "cold_l1": "J, l1 form, same 12 pairs, one call, cold (per pair)",
             "linprog": "scipy linprog(highs) on the same 12 primal LPs (per pair)",
             "casadi": "describing_matrix(backend='casadi:highs') (per pair)",
             "conic": "casadi conic highs solver call only, data prebuilt (per pair)",
             "coal": "coal GJK distance, same segment-box pairs (per pair)",
             "cold_c": "  the same cold call, compiled=True (generated C)",
             "warm_c": "  the same warm loop, DescribingWorkspace(compiled=True)",
             "cold_l1_c": "  the same l1 cold call, compiled=True"}
    fast, slow = (5, 1) if quick else (20, 1)
    contenders = {
        "cold": (_cycle([ours(links) for links in poses]), fast),
        "warm": (_cycle([ours(links, workspace) for links in poses]), fast),
        "cold_l1": (_cycle([ours(links, form="l1") for links in poses]), fast),
        "linprog": (_cycle([with_linprog(lp) for lp in lps]), slow),
        "casadi": (_cycle([with_casadi(links) for links in slow_poses]), slow),
    }
    notes = []
    workspace_c = DescribingWorkspace("paper", compiled=True)
    try:  # compiled once per shape (seconds), before the timing; needs a C compiler
        describing_matrix(poses[0], obstacles, compiled=True)
        describing_matrix(poses[0], obstacles, form="l1", compiled=True)
        describing_matrix(poses[0], obstacles, workspace=DescribingWorkspace("paper",
                                                                             compiled=True))
        contenders["cold_c"] = (_cycle([ours(links, compiled=True) for links in poses]), fast)
        contenders["warm_c"] = (_cycle([ours(links, workspace_c) for links in poses]), fast)
        contenders["cold_l1_c"] = (_cycle([ours(links, form="l1", compiled=True)
                                          for links in poses]), fast)
    except Exception as exc:  # e.g. no C compiler: the VM rows stand alone
        notes.append(f"compiled rows skipped: {type(exc).__name__}: {exc}")
    # The bare solver call, through the private helpers that describing's casadi back-end uses
    # (skipped with a note should they be renamed).
    solver = getattr(describing, "_casadi_solver", None)
    data = getattr(describing, "casadi_primal_data", None)
    if solver is not None and data is not None:
        conic, build = solver("highs", s, k, p, "paper"), data(s, k, p, "paper")
        conic_data = [[(c, build(h, f), b) for (c, _, b), (h, f) in
                       zip(lp, [(h, f) for h in links for f in obstacles], strict=True)]
                      for lp, links in zip(lps, slow_poses, strict=True)]
        contenders["conic"] = (_cycle([conic_only(conic, items) for items in conic_data]), slow)
    else:
        notes.append("bare casadi conic call skipped: describing._casadi_solver is gone")
    if importlib.util.find_spec("coal") is not None:
        try:
            _coal_pairs(poses[0], obstacles)()
            contenders["coal"] = (_cycle([_coal_pairs(links, obstacles) for links in poses]),
                                  fast)
        except Exception as exc:  # an optional comparison must not sink the bench
            notes.append(f"coal comparison skipped: {type(exc).__name__}: {exc}")
    else:
        notes.append("coal not installed: GJK comparison skipped")

    # Same answers, checked once outside the timing: ours against linprog on the first pose.
    ref = np.array([linprog(c, A_eq=a, b_eq=b, bounds=(0, None), method="highs").fun
                    for c, a, b in lps[0]])
    agree = float(np.abs(describing_matrix(slow_poses[0], obstacles).values.ravel() - ref).max())

    t = _interleaved(contenders, rounds=3 if quick else 100)
    cold = _row("j", names["cold"], t["cold"], per=pairs, note="; ".join(filter(None, [
        _target(float(np.median(t["cold"])) / 1e3 / pairs, "<=", 5, "us", "first target"),
        _target(float(np.median(t["cold"])) / 1e3 / pairs, "<=", 3, "us", "target"),
        *notes])))
    reused = workspace.stats["vertex"] / max(1, sum(workspace.stats.values()))
    warm = _row("j", names["warm"], t["warm"], per=pairs, ref=cold, note="; ".join([
        _target(float(np.median(t["warm"])) / 1e3 / pairs, "<=", 5, "us", "first target"),
        _target(float(np.median(t["warm"])) / 1e3 / pairs, "<=", 3, "us", "target"),
        f"{100 * reused:.1f}% of pair-solves on the last basis, the rest by daqp"]))
    cold_l1 = _row("j", names["cold_l1"], t["cold_l1"], per=pairs, ref=cold, note=_target(
        float(np.median(t["cold_l1"])) / 1e3 / pairs, "<=", 3, "us", "target"))
    rows = [cold, warm, cold_l1]
    compiled_rows: dict[str, Row] = {}
    for name, ref in (("cold_c", cold), ("warm_c", warm), ("cold_l1_c", cold_l1)):
        if name in t:
            value = float(np.median(t[name])) / 1e3 / pairs
            note = _target(value, "<=", 3, "us") if name != "warm_c" else \
                "ratio to coal: see the coal row"
            compiled_rows[name] = _row("j", names[name], t[name], per=pairs, ref=ref,
                                       note=note)
            rows.append(compiled_rows[name])
    for name in ("linprog", "casadi", "conic"):
        if name not in t:
            continue
        # Long calls absorb more of a loaded machine's preemptions than short ones, so the
        # ratio of the minima (the uncontended costs) is given beside the ratio of medians.
        row = _row("j", names[name], t[name], per=pairs, ref=cold,
                   note=f"ratio of minima {min(t[name]) / min(t['cold']):.3g}x")
        if name == "linprog":
            vs_warm = row.median / warm.median
            row = dataclasses.replace(row, note=f"{row.note}; "
                                      + _target(row.ratio, ">=", 200, "x",
                                                "first target vs cold") + "; "
                                      + _target(row.ratio, ">=", 300, "x", "target vs cold")
                                      + f"; {vs_warm:.3g}x vs warm, "
                                      + _target(vs_warm, ">=", 300, "x", "target vs warm")
                                      + f"; {row.median / cold_l1.median:.3g}x vs cold l1 "
                                      "(the paper form's LPs; the l1 form's are as large)"
                                      + (f"; {row.median / compiled_rows['cold_c'].median:.3g}x"
                                         " vs cold compiled" if "cold_c" in compiled_rows
                                         else "")
                                      + f"; max |J - J_linprog| = {agree:.1e}")
        rows.append(row)
    if "coal" in t:
        from planner.geometry import polygon_distance

        gjk = np.maximum(_coal_pairs(poses[0], obstacles)(), 0.0)  # < 0: penetration depth
        exact = np.array([polygon_distance(h, f) for h in poses[0] for f in obstacles])
        coal_row = _row("j", names["coal"], t["coal"], per=pairs, ref=cold)
        vs_cold, vs_warm = cold.median / coal_row.median, warm.median / coal_row.median
        vs_l1 = cold_l1.median / coal_row.median
        rows.append(dataclasses.replace(coal_row, note=f"{coal_row.note}; cold J takes "
                    f"{vs_cold:.3g}x this, " + _target(vs_cold, "<=", 3, "x", "target")
                    + f" (ratio of minima {min(t['cold']) / min(t['coal']):.3g}x); l1 form "
                    f"{vs_l1:.3g}x, " + _target(vs_l1, "<=", 3, "x", "target")
                    + f"; warm J {vs_warm:.3g}x, " + _target(vs_warm, "<=", 1.5, "x", "target")
                    + "".join(
                        f"; {label} {compiled_rows[key].median / coal_row.median:.3g}x "
                        + _target(compiled_rows[key].median / coal_row.median, "<=", limit,
                                  "x", "target") + f" (ratio of minima "
                        f"{min(t[key]) / min(t['coal']):.3g}x)"
                        for key, label, limit in (("cold_c", "compiled cold J", 3),
                                                  ("cold_l1_c", "compiled l1", 3),
                                                  ("warm_c", "compiled warm J", 1.5))
                        if key in compiled_rows)
                    + "; Euclidean distance, a different quantity; max |d - closed form| = "
                    f"{np.abs(gjk - exact).max():.1e} mm"))
    return rows


# --------------------------------------------------------------------------- item: scaling


def _sphere_points(rng: np.random.Generator, count: int, centre: Sequence[float],
                   radius: float) -> np.ndarray:
    """``count`` random points on a circle (p = 2) or sphere (p = 3): all are hull vertices."""
    p = len(centre)
    if p == 2:
        angle = np.sort(rng.uniform(0.0, 2 * np.pi, count))
        d = np.column_stack([np.cos(angle), np.sin(angle)])
    else:
        d = rng.standard_normal((count, p))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(centre, dtype=float) + radius * d


def _slope(sizes: Sequence[int], times: Sequence[float]) -> float:
    """Least-squares slope of log(time) against log(size)."""
    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])


def _scaling_rows(p: int, sizes: Sequence[int], quick: bool) -> list[Row]:
    from planner.describing import describing_matrix

    rng = np.random.default_rng(1)
    centres = ((100.0, 100.0), (170.0, 130.0)) if p == 2 else \
        ((100.0, 100.0, 100.0), (170.0, 130.0, 110.0))
    reps, rounds = (3, 3) if quick else (10, 30)
    contenders = {}
    for n in sizes:
        h = _sphere_points(rng, n // 2, centres[0], 30.0)
        f = _sphere_points(rng, n - n // 2, centres[1], 30.0)
        contenders[n] = ((lambda h=h, f=f: describing_matrix([h], [f])), reps)
    t = _interleaved(contenders, rounds)
    rows = [_row("scaling", f"J, one pair, p = {p}, {n} vertices in all", t[n]) for n in sizes]
    medians = dict(zip(sizes, (r.median for r in rows), strict=True))
    fits = [("all sizes", list(sizes))]
    if p == 2:
        fits.append(("sizes >= 128", [n for n in sizes if n >= 128]))
    for label, subset in fits:
        slope = _slope(subset, [medians[n] for n in subset])
        per_round = [_slope(subset, [np.median(t[n][r * reps:(r + 1) * reps]) for n in subset])
                     for r in range(rounds)]
        added = (medians[subset[-1]] - medians[subset[0]]) / (subset[-1] - subset[0])
        exponent = float(np.median(per_round))
        rows.append(Row("scaling", f"growth exponent, p = {p}, {label} ({subset[0]}-{subset[-1]})",
                        exponent, float(min(per_round)), float(max(per_round)), "", None, None,
                        f"n={rounds} rounds, each fitted (log time vs log vertices); fit of the "
                        f"medians {slope:.3g}; {added:.3g} us per added vertex; "
                        + _target(max(exponent, slope), "<=", 1.2, "")))
    return rows


def bench_scaling(quick: bool) -> list[Row]:
    """J of one pair as the vertex count grows (2D: 8..1024; 3D: a few sizes)."""
    sizes_2d = [8, 32, 128, 512] if quick else [8, 16, 32, 64, 128, 256, 512, 1024]
    sizes_3d = [8, 64] if quick else [8, 32, 128, 512]
    return _scaling_rows(2, sizes_2d, quick) + _scaling_rows(3, sizes_3d, quick)


# --------------------------------------------------------------------------- item: batch


def bench_batch(quick: bool) -> list[Row]:
    """J (and D) of the Fig. 4 arm against 3 boxes at K random configurations in one
    :func:`planner.clearance.clearance` call, as K grows, against one call per configuration."""
    from planner.clearance import clearance
    from planner.describing import describing_matrix

    problem = _fig4_three_boxes()
    rng = np.random.default_rng(4)
    sizes = [1, 10, 100] if quick else [1, 10, 100, 1000, 10000]
    qs = rng.uniform(-np.pi, np.pi, (max(sizes), problem.robot.n))
    pairs = problem.robot.n * len(problem.obstacles)
    clearance(problem, qs[:64], distance=False)  # build the Functions outside the timing
    rows: list[Row] = []
    compiled = not quick  # quick mode (the tests): no compiles
    if compiled:
        try:  # compiled once per chunk size (seconds), before the timing
            for size in (1, 8, 64):
                clearance(problem, qs[:size], distance=False, compiled=True)
        except Exception as exc:  # e.g. no C compiler: the VM rows stand alone
            compiled = False
            failed = f"compiled rows skipped: {type(exc).__name__}: {exc}"
    one = None
    for size in sizes:
        reps = max(3, min(50, 2000 // size)) if not quick else 2
        contenders = {"vm": (functools.partial(clearance, problem, qs[:size], distance=False),
                             1)}
        if compiled:
            contenders["c"] = (functools.partial(clearance, problem, qs[:size], distance=False,
                                                 compiled=True), 1)
        t = _interleaved(contenders, rounds=reps, warmup=1 if size >= 1000 else 3)
        for name in t:
            note = [f"{size * pairs} pair-queries a call"]
            if size == max(sizes):
                total = float(np.median(t[name])) / 1e9
                note.append(_target(total, "<", 0.5, "s", "target for K = 10000")
                            if size == 10000 else "quick mode: K = 10000 not run")
                note.append(f"{size * pairs / total:.3g} pair-queries/s, "
                            + _target(size * pairs / total, ">=", 1e5, "/s"))
            if name == "vm":
                what = (f"clearance(), J only, K = {size} configurations x {pairs} pairs "
                        "(per pair-query)")
                row = _row("batch", what, t[name], per=size * pairs, ref=one,
                           note="; ".join(note))
                vm_row = row
                if one is None:
                    one = row
            else:
                row = _row("batch", f"  the same, compiled=True, K = {size}", t[name],
                           per=size * pairs, ref=vm_row, note="; ".join(note))
            rows.append(row)
    if not quick and not compiled:
        rows[-1] = dataclasses.replace(rows[-1], note=f"{rows[-1].note}; {failed}")
    # The same answers as one describing_matrix call per configuration (checked, not timed).
    from planner.rollout import build_arm

    arm = build_arm(problem)
    obstacles = [o.vertices_at(0.0) for o in problem.obstacles]
    sample = qs[: min(200, max(sizes))]
    batch = clearance(problem, sample, distance=False)
    diff = max(float(np.abs(describing_matrix([v / problem.scale for v in arm.link_vertices(q)],
                                              obstacles).values - batch.values[c]).max())
               for c, q in enumerate(sample))
    if compiled:
        again = clearance(problem, sample, distance=False, compiled=True)
        diff = max(diff, float(np.abs(again.values - batch.values).max()))
    rows[-1] = dataclasses.replace(rows[-1], note=rows[-1].note + f"; max |J - one call per "
                                   f"configuration| = {diff:.1e} over {len(sample)}"
                                   + (" (VM and compiled)" if compiled else ""))
    size = 1000 if not quick else 100
    t = _interleaved({"jd": (functools.partial(clearance, problem, qs[:size]), 1)},
                     rounds=3 if not quick else 1, warmup=1)["jd"]
    rows.append(_row("batch", f"clearance(), J and D, K = {size} (per pair-query)", t,
                     per=size * pairs, ref=one, note="D from one distance_matrix call over "
                     "all K n links: separated pairs by a vectorised face enumeration, the "
                     "pairs that meet by daqp"))
    return rows


# --------------------------------------------------------------------------- item: hulls


def _ellipsoid_points(rng: np.random.Generator, count: int, centre: np.ndarray,
                      axes: np.ndarray) -> np.ndarray:
    """``count`` random points on an ellipsoid: every one is a vertex of their hull."""
    d = rng.standard_normal((count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return centre + d * axes


def _box3(lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])], dtype=float)


def _coal_hulls(hulls: Sequence[np.ndarray], boxes: Sequence[np.ndarray]) -> Callable[[], object]:
    """coal's GJK distance of every (hull, box) pair: the hulls as coal Convex (qhull via
    coal's BVH model), the boxes as coal Box."""
    import coal

    request, result = coal.DistanceRequest(), coal.DistanceResult()
    shapes = []
    for points in hulls:
        model = coal.BVHModelOBBRSS()
        model.beginModel(0, points.shape[0])
        model.addVertices(points)
        model.endModel()
        model.buildConvexHull(True, "Qt")
        shapes.append((model.convex, coal.Transform3s()))
    targets = []
    for b in boxes:
        lo, hi = b.min(axis=0), b.max(axis=0)
        targets.append((coal.Box(*(hi - lo)), coal.Transform3s(np.eye(3), (lo + hi) / 2)))

    def call() -> list[float]:
        out = []
        for shape, tf in shapes:
            for box, tf_box in targets:
                result.clear()
                out.append(coal.distance(shape, tf, box, tf_box, request, result))
        return out

    return call


def bench_hulls(quick: bool) -> list[Row]:
    """J and D of 3D convex hulls (32-256 vertices) against boxes, cold, and coal's GJK on
    the same pairs (``[bench]`` extra): 4 hulls x 3 boxes in one call."""
    from planner.describing import describing_matrix
    from planner.distance import distance_matrix

    rng = np.random.default_rng(5)
    sizes = [16, 32] if quick else [32, 64, 128, 256]  # quick: small builds, for tests
    boxes = [_box3((150, -20, 0), (190, 20, 60)), _box3((-60, 140, 10), (-20, 180, 90)),
             _box3((40, 40, 160), (90, 90, 200))]
    coal_ok = importlib.util.find_spec("coal") is not None
    rows: list[Row] = []
    medians: dict[str, list[float]] = {"J": [], "D": []}
    compile_note = ""
    for size in sizes:
        scenes = []
        for _ in range(8 if not quick else 1):  # 4 hulls a scene, random sizes and places
            scenes.append([_ellipsoid_points(rng, size, rng.uniform(-40, 60, 3),
                                             rng.uniform(15, 45, 3)) for _ in range(4)])
        contenders = {
            "J": (_cycle([functools.partial(describing_matrix, h, boxes) for h in scenes]), 3),
            "D": (_cycle([functools.partial(distance_matrix, h, boxes) for h in scenes]), 3),
        }
        if not quick:  # quick mode (the tests): no compiles
            try:  # compiled once per hull size (seconds to a minute), before the timing
                describing_matrix(scenes[0], boxes, compiled=True)
                contenders["Jc"] = (_cycle([functools.partial(describing_matrix, h, boxes,
                                                              compiled=True) for h in scenes]), 3)
            except Exception as exc:  # e.g. no C compiler
                medians.pop("Jc", None)
                compile_note = f"compiled J skipped: {type(exc).__name__}: {exc}"
        note = ""
        if coal_ok:
            try:
                contenders["coal"] = (_cycle([_coal_hulls(h, boxes) for h in scenes]), 3)
            except Exception as exc:  # an optional comparison must not sink the bench
                note = f"coal comparison skipped: {type(exc).__name__}: {exc}"
        else:
            note = "coal not installed (pip install -e '.[bench]'): GJK comparison skipped"
        t = _interleaved(contenders, rounds=2 if quick else 20)
        pairs = 4 * len(boxes)
        ref = None
        if "coal" in t:
            ref = _row("hulls", f"coal GJK distance, {size}-vertex hull vs box (per pair)",
                       t["coal"], per=pairs)
        for name, label in (("J", "J (paper form), describing_matrix, cold"),
                            ("Jc", "  J, the same, compiled=True"),
                            ("D", "D, distance_matrix, cold")):
            if name not in t:
                continue
            if ref is not None:
                ratio = float(np.median(t[name])) / float(np.median(t["coal"]))
                text = _target(ratio, "<=", 3, "x", "target vs coal")
            else:
                text = note
            row = _row("hulls", f"{label}, {size}-vertex hulls x boxes, 3D (per pair)",
                       t[name], per=pairs, ref=ref, note=text)
            medians.setdefault(name, []).append(row.median)
            rows.append(row)
        if ref is not None:
            rows.append(ref)
    if compile_note:
        rows[-1] = dataclasses.replace(rows[-1], note=f"{rows[-1].note}; {compile_note}")
    for name in ("J", "Jc", "D"):
        if len(medians.get(name, [])) != len(sizes):
            continue
        slope = _slope(sizes, medians[name])
        label = {"Jc": "J compiled"}.get(name, name)
        rows.append(Row("hulls", f"growth exponent of {label} with the hull's vertex count "
                        f"({sizes[0]}-{sizes[-1]})", slope, slope, slope, "", None, None,
                        "least squares of log time against log vertices; "
                        + _target(slope, "<=", 0.5, "")))
    return rows


# --------------------------------------------------------------------------- item: model


def bench_model(quick: bool) -> list[Row]:
    """The whole robot model at one state (n = 4): model_buffer against a plain call."""
    from planner.robots import PlanarArm

    arm = PlanarArm([0.1] * 4, [1.0] * 4, gravity=9.81)
    rng = np.random.default_rng(2)
    states = [(rng.uniform(-np.pi, np.pi, 4), rng.uniform(-2.0, 2.0, 4)) for _ in range(64)]
    buf = arm.model_buffer()
    model = arm.functions.model

    def checked(q, qd):
        return lambda: buf(q, qd)

    def in_place(q, qd):
        def call():
            buf.q[:] = q
            buf.qd[:] = qd
            return buf.evaluate()
        return call

    def plain(q, qd):
        return lambda: model(q, qd)

    reps, rounds = (20, 3) if quick else (200, 10)
    t = _interleaved({
        "buffer": (_cycle([checked(*s) for s in states]), reps),
        "evaluate": (_cycle([in_place(*s) for s in states]), reps),
        "plain": (_cycle([plain(*s) for s in states]), reps),
    }, rounds)
    what = "P, Je, link vertices, H, l+g at one state"
    buffer = _row("model", f"model_buffer buf(q, qd): {what}", t["buffer"], note=_target(
        float(np.median(t["buffer"])) / 1e3, "<", 20, "us"))
    return [
        buffer,
        _row("model", "model_buffer: write buf.q, buf.qd in place + buf.evaluate()",
             t["evaluate"], ref=buffer),
        _row("model", "plain arm.functions.model(q, qd) call (DM outputs)", t["plain"],
             ref=buffer),
    ]


# --------------------------------------------------------------------------- item: step


def _fig4(duration: float | None = None):
    from planner.problem import load

    p = load("paper-fig4")
    if duration is not None:
        p = p.replace(simulation=dataclasses.replace(p.simulation, duration=duration))
    return p


def _clearance_of(ctl) -> Callable[[Any, float], object]:
    """``(kin, t) -> Clearance`` of a controller: ``ctl.clearance(kin, t)`` when it is a
    method, or its clearance evaluator called on the link vertices, ``(kin.vertices, t)``."""
    clearance = ctl.clearance
    if clearance is None:
        return lambda kin, t: None
    if inspect.ismethod(clearance):
        return clearance
    return lambda kin, t: clearance(kin.vertices, t)


def _replay(actions: Sequence[Callable[[float, Any, Any], tuple[int, ...]]],
            states: Sequence[tuple[float, Any, Any]]) -> list[list[tuple[int, ...]]]:
    """Each action ``(t, q, qd) -> its timings (ns)`` at every state in order, gc off.

    The actions' order rotates from one state to the next, so none always runs first.
    """
    out: list[list[tuple[int, ...]]] = [[] for _ in actions]
    enabled = gc.isenabled()
    gc.disable()
    try:
        for k, (t, q, qd) in enumerate(states):
            for i in range(len(actions)):
                a = (i + k) % len(actions)
                out[a].append(actions[a](t, q, qd))
    finally:
        if enabled:
            gc.enable()
    return out


def _step_actions(p, arm, dt: float, quick: bool = False) -> tuple[list[Callable], list[str]]:
    """Timed actions on fresh controllers: the whole ``ctl.step``, its parts and, where the
    package has it, the rollout's fused engine (:class:`planner.step.FusedStep`); not in
    ``quick`` mode (the tests), the compiled step and the fused controller too (compiling
    two libraries a problem is most of this item's cost, and the engines' tests cover them)."""
    from planner.rollout import build_controller

    whole, parts = build_controller(p, arm), build_controller(p, arm)
    clearance = _clearance_of(parts)

    def run_whole(t, q, qd):
        t0 = time.perf_counter_ns()
        whole.step(t, q, qd, dt)
        return (time.perf_counter_ns() - t0,)

    def run_parts(t, q, qd):
        t0 = time.perf_counter_ns()
        kin = parts.kinematics(q, qd)
        t1 = time.perf_counter_ns()
        clearance(kin, t)
        return t1 - t0, time.perf_counter_ns() - t1

    actions, notes = [run_whole, run_parts], []
    # Then the fused step (plant included, the rollout's engine) and the fused controller
    # (no plant: what a robot runs), each in CasADi's VM and compiled.
    kinds = (("step", False),) if quick else (("step", False), ("step", True),
                                              ("controller", False), ("controller", True))
    for kind, compiled in kinds:
        try:
            from planner.step import FusedController, FusedStep

            ctl = build_controller(p, arm)
            if kind == "step":
                actions.append(_fused_action(FusedStep(arm, ctl, compiled=compiled),
                                             ctl.state.copy(), dt))
            else:
                actions.append(_controller_action(FusedController(arm, ctl,
                                                                  compiled=compiled), dt))
        except Exception as exc:  # the fused engines are optional here
            notes.append(f"{'compiled' if compiled else 'fused'} {kind} skipped: "
                         f"{type(exc).__name__}: {exc}")
            break
    return actions, notes


def _controller_action(fused, dt: float) -> Callable:
    def run_controller(t, q, qd):
        t0 = time.perf_counter_ns()
        fused.step(t, q, qd, dt)
        return (time.perf_counter_ns() - t0,)

    return run_controller


def _fused_action(fused, state0: np.ndarray, dt: float) -> Callable:
    state = [state0]

    def run_fused(t, q, qd):
        x = np.concatenate([q, qd])
        t0 = time.perf_counter_ns()
        out = fused(x, t, dt, state[0])
        elapsed = time.perf_counter_ns() - t0
        state[0] = np.array(out[1])
        return (elapsed,)

    return run_fused


def _fig4_three_boxes(duration: float | None = None):
    """Fig. 4 against the J bench's three boxes (the paper's block, one below the arm, one
    beyond the tip): the issue's 4-link arm against 3 obstacles, on a path that uses them
    (up to 2 channels active; collision-free, measured)."""
    from planner.problem import ObstacleSpec

    p = _fig4(duration)
    boxes = tuple(ObstacleSpec(f"box{i}", tuple(map(tuple, b.tolist())))
                  for i, b in enumerate(_J_OBSTACLES))
    return p.replace(obstacles=boxes, name="paper-fig4-three-boxes")


def _step_timings(p, quick: bool) -> tuple[list[list[tuple[int, ...]]], list[str]]:
    """Every action of :func:`_step_actions` replaying the states of p's rollout, in rounds
    on fresh controllers: per action, its timing tuples (ns), and the actions' notes."""
    from planner.rollout import build_arm, rollout

    traj = rollout(p)
    arm = build_arm(p)
    dt = 1.0 / p.control.rate_hz
    states = list(zip(traj.t.tolist(), traj.q, traj.dq, strict=True))
    timings: list[list[tuple[int, ...]]] = []
    notes: list[str] = []
    for _ in range(1 if quick else 3):
        actions, notes = _step_actions(p, arm, dt, quick)
        _replay(_step_actions(p, arm, dt, quick)[0], states[:5])  # warm-up, thrown away
        for i, times in enumerate(_replay(actions, states)):
            if i < len(timings):
                timings[i] += times
            else:
                timings.append(times)
    return timings, notes


def _replayed_step_rows(p, quick: bool, label: str) -> list[Row]:
    """ctl.step and the fused (and compiled) step replaying the states of p's rollout."""
    timings, notes = _step_timings(p, quick)
    step_ns = np.array([t[0] for t in timings[0]], dtype=float)
    step = _row("step", f"controller step ctl.step, {label}", step_ns, note="; ".join([
        _target(float(np.median(step_ns)) / 1e3, "<=", 50, "us", "target"), *notes]))
    rows = [step]
    for i, what in ((2, "fused step (engine 'fused')"), (3, "compiled step (engine 'compiled')"),
                    (4, "fused controller, no plant (FusedController)"),
                    (5, "the same compiled (FusedController(compiled=True))")):
        if len(timings) > i:
            ns = np.array([t[0] for t in timings[i]], dtype=float)
            rows.append(_row("step", f"  {what}, {label}", ns, ref=step,
                             note=_target(float(np.median(ns)) / 1e3, "<=", 50, "us",
                                          "target")))
    return rows


def bench_step(quick: bool) -> list[Row]:
    """One control step of the Fig. 4 problem at the states of its rollout, and its parts.

    Fresh controllers replay the rollout's states in order: one runs whole steps, another its
    parts (so each one's warm starts and adaptation see the sequence once, as in the loop),
    and the rollout's fused engine, where present, runs the same states too.
    """
    timings, notes = _step_timings(_fig4(0.2 if quick else None), quick)
    step_ns = np.array([t[0] for t in timings[0]], dtype=float)
    kin_ns = np.array([t[0] for t in timings[1]], dtype=float)
    clr_ns = np.array([t[1] for t in timings[1]], dtype=float)
    step = _row("step", "controller step ctl.step(t, q, qd, dt), Fig. 4 states", step_ns,
                note="; ".join([_target(float(np.median(step_ns)) / 1e3, "<=", 50, "us",
                                        "target"), *notes]))
    rows = [
        step,
        _row("step", "  kinematics ctl.kinematics(q, qd)", kin_ns, ref=step),
        _row("step", "  clearance: J of the 4 link-obstacle pairs + directions", clr_ns,
             ref=step),
        _row("step", "  the rest (the control law: tracking, damping, avoidance; outputs)",
             step_ns - kin_ns - clr_ns, ref=step,
             note="per state: step - kinematics - clearance (separate calls)"),
    ]
    if len(timings) > 2:
        fused_ns = np.array([t[0] for t in timings[2]], dtype=float)
        rows.append(_row("step", "fused step (rollout engine): LPs on their bases (daqp where "
                         "stale), law, plant RK4", fused_ns, ref=step,
                         note=_target(float(np.median(fused_ns)) / 1e3, "<=", 50, "us",
                                      "target")))
    for i, what in ((3, "  the same, compiled to C (engine 'compiled')"),
                    (4, "fused controller, no plant (FusedController): what a robot runs"),
                    (5, "  the same, compiled to C")):
        if len(timings) > i:
            ns = np.array([t[0] for t in timings[i]], dtype=float)
            rows.append(_row("step", what, ns, ref=step, note=_target(
                float(np.median(ns)) / 1e3, "<=", 50, "us", "target")))
    three = _fig4_three_boxes(0.2 if quick else None)
    return rows + _replayed_step_rows(three, quick, "4 links x 3 boxes (Fig. 4 + 2 boxes)")


def _scene(n: int, k: int) -> Any:
    """A problem with an n-link arm (400 mm reach, held still) and k boxes on a ring just out of
    its reach, for timing the step as the sizes grow."""
    from planner.problem import from_dict

    q0 = [0.4] + [-0.8 / max(n - 1, 1)] * (n - 1)
    lengths = [400.0 / n] * n
    ang = np.cumsum(q0)
    tip = [float(np.sum(np.asarray(lengths) * np.cos(ang))),
           float(np.sum(np.asarray(lengths) * np.sin(ang)))]
    boxes = []
    for j in range(k):
        a = 2 * np.pi * j / k
        x, y = 460.0 * np.cos(a), 460.0 * np.sin(a)
        boxes.append({"vertices": _box(x - 10, y - 10, 20, 20).tolist()})
    return from_dict({"name": f"scene-{n}x{k}", "length_unit": "mm",
                      "robot": {"lengths": lengths, "masses": [4.0 / n] * n, "q0": q0},
                      "trajectory": {"start": tip, "end": tip, "duration": 1.0},
                      "obstacles": boxes, "avoidance": {"j_min": 0.05}})


def bench_step_scaling(quick: bool) -> list[Row]:
    """The fused step's time as links (2..12, 3 boxes) and obstacles (1..32, 4 links) grow."""
    from planner.rollout import build_arm, build_controller
    from planner.step import FusedStep

    rows: list[Row] = []
    reps = 30 if quick else 300
    for label, sizes, make in (("links", (2, 4, 8, 12) if not quick else (2, 4),
                                lambda v: _scene(v, 3)),
                               ("obstacles", (1, 4, 16, 32) if not quick else (1, 4),
                                lambda v: _scene(4, v))):
        medians = []
        for v in sizes:
            p = make(v)
            arm = build_arm(p)
            ctl = build_controller(p, arm)
            step = FusedStep(arm, ctl)
            x = np.r_[p.robot.q0, p.robot.dq0]
            state = ctl.state.copy()
            dt = 1.0 / p.control.rate_hz
            call = functools.partial(step, x, 0.0, dt, state)
            _time_calls(call, 10)
            ns = np.array(_time_calls(call, reps), dtype=float)
            pairs = p.robot.n * len(p.obstacles)
            rows.append(_row("step-scaling", f"fused step, {p.robot.n} links x {len(p.obstacles)} "
                             f"boxes ({pairs} pairs), bases held", ns))
            medians.append(float(np.median(ns)))
        slope = _slope(sizes, medians)
        rows.append(Row("step-scaling", f"growth exponent of the step time with {label} "
                        f"({sizes[0]}-{sizes[-1]})", slope, slope, slope, "", None, None,
                        "least squares of log time against log size"))
    return rows


# --------------------------------------------------------------------------- item: rollout


_MEMORY_SCRIPT = """
import dataclasses, json, resource
from planner.problem import load
from planner.rollout import rollout

def peak():
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024, "VmHWM"
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "ru_maxrss"

p = load("paper-fig4")
p = p.replace(simulation=dataclasses.replace(p.simulation, duration={duration!r}))
before, source = peak()
traj = rollout(p)
after, _ = peak()
print(json.dumps({{"before": before, "after": after, "source": source, "wall": traj.wall_time,
                   "simulated": float(traj.t[-1]),
                   "ru_maxrss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                   "samples": int(traj.t.size), "status": traj.status}}))
"""


def _peak_memory(duration: float) -> dict[str, Any]:
    """Peak resident memory (bytes) of a fresh Python process rolling Fig. 4 out.

    Linux: the process's own high-water mark VmHWM (/proc/self/status), because ru_maxrss
    survives fork and exec there, so a child of a big parent reports at least the parent's RSS
    (measured: a 10 MB child of a 310 MB parent reports 312 MB). Elsewhere ru_maxrss.
    """
    out = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT.format(duration=duration)],
                         capture_output=True, text=True, check=True, timeout=1800)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if result["source"] == "ru_maxrss" and sys.platform != "darwin":  # KiB except on macOS
        result["before"] *= 1024
        result["after"] *= 1024
    return result


def bench_rollout(quick: bool) -> list[Row]:
    """Wall time and real-time factor of the Fig. 4 rollout, its fixed cost, the engines
    side by side (full mode); peak memory of a 10 s rollout."""
    from planner import rollout as ro

    p = _fig4(0.05 if quick else None)
    tiny = _fig4(1.0 / p.control.rate_hz)  # one step: the build of arm, controller, engine
    engines = [None]
    if not quick and "engine" in inspect.signature(ro.rollout).parameters:
        engines += [e for e in getattr(ro, "ENGINES", ()) if e != "auto"]
    runs = 1 if quick else 9  # bimodal on a shared machine: enough runs for a median
    walls: dict[str | None, list[int]] = {e: [] for e in engines}
    builds: list[int] = []
    failed: dict[str, str] = {}
    simulated, samples = 0.0, 0
    ro.rollout(tiny)  # warm-up: the process's first rollout also fills caches of Functions
    for r in range(runs):  # interleaved: the fixed cost, then each engine, order rotating
        t0 = time.perf_counter_ns()
        ro.rollout(tiny)
        builds.append(time.perf_counter_ns() - t0)
        for i in range(len(engines)):
            engine = engines[(i + r) % len(engines)]
            if engine in failed:
                continue
            try:
                t0 = time.perf_counter_ns()
                traj = ro.rollout(p) if engine is None else ro.rollout(p, engine=engine)
                walls[engine].append(time.perf_counter_ns() - t0)
            except Exception as exc:  # e.g. no C compiler for "compiled"
                failed[engine] = f"{type(exc).__name__}: {exc}"
                continue
            if engine is None:
                simulated, samples = float(traj.t[-1]), int(traj.t.size)
    wall = np.asarray(walls[None], dtype=float)
    median_s = float(np.median(wall)) / 1e9
    # Quick mode's rollout is 0.05 s, dominated by fixed costs: its targets are not judged.
    judged = [_target(median_s, "<", simulated, "s", "faster than real time"),
              _target(median_s, "<=", 0.1, "s", "target")] if not quick else \
        ["quick mode: a 0.05 s rollout, mostly fixed costs, so its targets (faster than real "
         "time; <= 0.1 s for the full 1.7 s) are not judged"]
    wall_row = _row("rollout", f"rollout({p.name}) wall time, the whole call", wall, unit="s",
                    note="; ".join([
                        f"{simulated:g} s simulated, {samples} samples, "
                        f"{median_s / samples * 1e6:.0f} us wall per sample",
                        "the first run builds the problem's Functions, the others reuse them",
                        *judged]))
    factor = simulated / (wall / 1e9)
    rows = [
        wall_row,
        _row("rollout", "  fixed cost: rollout of a one-step problem (builds arm, controller, "
             "engine)", np.asarray(builds, dtype=float), unit="s", ref=wall_row),
        Row("rollout", "real-time factor (simulated / wall)", float(np.median(factor)),
            float(factor.min()), float(factor.max()), "x", None, None,
            f"n={runs}" + ("" if quick else "; " + _target(float(np.median(factor)), ">", 1.0,
                                                            "x"))),
    ]
    for engine in engines[1:]:
        if walls[engine]:
            med = float(np.median(walls[engine])) / 1e9
            notes = [f"{simulated / med:.0f}x real time",
                     _target(med, "<=", 0.1, "s", "target")]
            if engine == "horizon":
                notes.append(_target(simulated / med, ">=", 100, "x", "stretch target"))
            rows.append(_row("rollout", f"  rollout(..., engine={engine!r}) wall time",
                             np.asarray(walls[engine], dtype=float), unit="s", ref=wall_row,
                             note="; ".join(notes)))
        else:
            rows[0] = dataclasses.replace(rows[0], note=f"{rows[0].note}; engine {engine!r} "
                                          f"failed: {failed.get(engine, '?')}")
    duration = 0.05 if quick else 10.0
    mem = _peak_memory(duration)
    mb = 1024.0 * 1024.0
    peak, before = mem["after"] / mb, mem["before"] / mb
    rows.append(Row("rollout", f"peak RSS of a {duration:g} s rollout at 1 kHz (own process)",
                    peak, peak, peak, "MB", None, None,
                    f"n=1; {mem['samples']} samples, {mem['status']}, {mem['source']}; "
                    + _target(peak, "<", 300, "MB")
                    + ("; quick mode: a short rollout, not the 10 s one" if quick else "")))
    rows.append(Row("rollout", "  of which reached before rollout() (imports, problem)",
                    before, before, before, "MB", None, None, "n=1; same process"))
    cold = mem["simulated"] / mem["wall"]
    rows.append(Row("rollout", f"  real-time factor of that {duration:g} s rollout, fresh process",
                    cold, cold, cold, "x", None, None, f"n=1; {mem['wall']:.3g} s wall, first "
                    "rollout of its process (no warm caches)"))
    return rows


# --------------------------------------------------------------------------- item: geometry3d


def _ellipsoid_points(rng: np.random.Generator, count: int, centre: Sequence[float],
                      radii: Sequence[float]) -> np.ndarray:
    """``count`` random points on an ellipsoid: all are hull vertices."""
    d = rng.standard_normal((count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(centre, dtype=float) + d * np.asarray(radii, dtype=float)


def _near_pairs(rng: np.random.Generator, count: int, vertices: int
                ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Pairs of random polyhedra, half overlapping and half apart by 1 % of their size along a
    random direction (so that neither a coordinate axis nor the centres' line need separate)."""
    out = []
    for k in range(count):
        a = _ellipsoid_points(rng, vertices, (0.0, 0.0, 0.0), rng.uniform(0.5, 1.5, 3))
        b = _ellipsoid_points(rng, vertices, (0.0, 0.0, 0.0), rng.uniform(0.5, 1.5, 3))
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        gap = 0.01 if k % 2 else -0.3
        out.append((a, b + ((a @ u).max() - (b @ u).min() + gap) * u))
    return out


def _adversarial_pair(rng: np.random.Generator, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """A convex pair coal's GJK finds hard: touching or nearly (gaps 0, 1e-12 .. 1e-3 of the
    size, or overlapping), nearly parallel faces, far from the origin, or one large hull."""
    gap = float(rng.choice([0.0, 1e-12, 1e-9, 1e-6, 1e-3, -1e-3]))
    if kind == "parallel faces":
        angle = 10 ** rng.uniform(-9, -3)
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        turn = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        a = corners * rng.uniform(0.2, 1.0, 3)
        b = (corners * rng.uniform(0.2, 1.0, 3)) @ turn.T
        u = np.array([0.0, 0.0, 1.0])
    else:
        size = int(rng.integers(500, 2000)) if kind == "large hull" else int(rng.integers(4, 40))
        a = rng.uniform(-1.0, 1.0, (size, 3)) if kind != "large hull" else _ellipsoid_points(
            rng, size, (0.0, 0.0, 0.0), rng.uniform(0.5, 2.0, 3))
        b = rng.uniform(-1.0, 1.0, (int(rng.integers(4, 40)), 3))
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
    lateral = rng.uniform(-0.3, 0.3, 3)
    b = b + ((a @ u).max() - (b @ u).min() + gap) * u + (lateral - (lateral @ u) * u)
    if kind == "far from the origin":
        offset = rng.standard_normal(3) * 10 ** rng.uniform(3, 5)
        a, b = a + offset, b + offset
    return a, b


_ADVERSARIAL = ("touching", "parallel faces", "far from the origin", "large hull")


def _certificate_rows(quick: bool) -> list[Row]:
    """How often coal's GJK answers fail the separating-plane certificate, by kind of pair."""
    import coal

    from planner.geometry import convex_shape, polyhedron_distance, spatial

    rng = np.random.default_rng(11)
    count = 12 if quick else 200
    rows = []
    for label, tol in (("coal's default GJK tolerance 1e-6", 1e-6),
                       (f"planner's GJK tolerance {spatial._GJK_TOL:g}", spatial._GJK_TOL)):
        failed, wrong, accepted_wrong, total = 0, 0, 0, 0
        by_kind = []
        for kind in _ADVERSARIAL:
            kind_failed = 0
            for _ in range(count if kind != "large hull" else max(4, count // 4)):
                a, b = _adversarial_pair(rng, kind)
                sa, sb = convex_shape(a), convex_shape(b)
                req, res = coal.DistanceRequest(), coal.DistanceResult()
                req.gjk_tolerance = tol
                ident = coal.Transform3s()
                d = coal.distance(sa.geometry, ident, sb.geometry, ident, req, res)
                pa, pb = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2())
                size = spatial._pair_size(sa.vertices, sb.vertices)
                lower, upper = spatial._bracket(sa.hull, (np.eye(3), np.zeros(3)), sb.hull,
                                                (np.eye(3), np.zeros(3)), sa.vertices,
                                                sb.vertices, d, pa, pb, 1e-9 * size)
                lower = max(lower, 0.0)
                ok = upper - lower <= 1e-9 * size
                exact = polyhedron_distance(a, b)
                reported = min(max(d, lower), upper)  # what certified_distance keeps
                total += 1
                failed += not ok
                kind_failed += not ok
                wrong += abs(max(d, 0.0) - exact) > 1e-9 * size
                accepted_wrong += ok and abs(reported - exact) > 1e-9 * size
            by_kind.append(f"{kind} {kind_failed}")
        rate = failed / total
        rows.append(Row("geometry3d", f"coal GJK, adversarial convex pairs, {label}: share "
                        "failing the certificate (1e-9 of the pair's size)", rate, rate, rate, "",
                        None, None,
                        f"n={total} pairs; failed by kind: {', '.join(by_kind)}; coal's raw "
                        f"answers off the exact distance by > 1e-9 L: {wrong}; certified "
                        f"answers off: {accepted_wrong} (must be 0); failures fall back to "
                        "planner.distance"))
    return rows


def bench_geometry3d(quick: bool) -> list[Row]:
    """3D intersection (new exact test vs the brute-force SAT) and the Panda's collision check
    (coal through Pinocchio, certified) against 3 boxes and over its self pairs."""
    from planner.geometry import polyhedra_intersect, separating_axes_intersect

    rng = np.random.default_rng(9)
    reps, rounds = (2, 2) if quick else (5, 10)
    small = _near_pairs(rng, 4, 8)
    large = _near_pairs(rng, 4, 32)
    t = _interleaved({
        "new8": (_cycle([(lambda a=a, b=b: polyhedra_intersect(a, b)) for a, b in small]),
                 4 * reps),
        "old8": (_cycle([(lambda a=a, b=b: separating_axes_intersect(a, b)) for a, b in small]),
                 reps),
        "new32": (_cycle([(lambda a=a, b=b: polyhedra_intersect(a, b)) for a, b in large]),
                  4 * reps),
    }, rounds, warmup=1)
    new8 = _row("geometry3d", "3D intersection, two 8-vertex polyhedra: polyhedra_intersect "
                "(Minkowski-difference hull)", t["new8"], unit="ms",
                note="half overlapping, half 1 % apart along a random direction")
    rows = [
        new8,
        _row("geometry3d", "3D intersection, two 8-vertex polyhedra: separating_axes_intersect "
             "(brute-force SAT, the previous p = 3 path)", t["old8"], unit="ms", ref=new8),
        _row("geometry3d", "3D intersection, two 32-vertex polyhedra: polyhedra_intersect", t[
            "new32"], unit="ms", ref=new8, note="the brute-force SAT took 29 s on this pair size "
             "(issue 11); not timed here"),
    ]
    if importlib.util.find_spec("pinocchio") is None:
        return [*rows, Row("geometry3d", "Panda collision check: skipped", 0.0, 0.0, 0.0, "",
                           note="Pinocchio/coal not installed (pip install \"planner[spatial]\")")]
    return rows + _panda_check_rows(quick) + _certificate_rows(quick)


def _panda_check_rows(quick: bool) -> list[Row]:
    from planner.geometry import ArmCollision

    t0 = time.perf_counter_ns()
    arm = ArmCollision.panda()
    load = time.perf_counter_ns() - t0
    samples = 50 if quick else 400
    ready = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])
    other = np.array([0.8, 0.3, -0.4, -1.8, 0.3, 2.2, 0.2])
    s = np.linspace(0.0, 1.0, samples)[:, None]
    q = ready + (10 * s**3 - 15 * s**4 + 6 * s**5) * (other - ready)  # a smooth 7-joint move
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    boxes = [corners * (0.05, 0.05, 0.1) + c for c in ((0.55, 0.0, 0.3), (0.3, 0.45, 0.5),
                                                       (0.0, -0.5, 0.4))]
    nb, npair_self = len(arm.bodies), len(arm.self_pairs)
    npair = nb * len(boxes)
    qp = arm._configurations(q)
    reps, rounds = (1, 2) if quick else (1, 8)
    t = _interleaved({
        "raw": (lambda: arm._raw(qp, arm._geom, npair_self, []), reps),
        "obstacles": (lambda: arm.obstacle_clearance(q, boxes), reps),
        "stride": (lambda: arm.obstacle_clearance(q, boxes, stride=10), reps),
        "self": (lambda: arm.self_clearance(q), reps),
    }, rounds, warmup=1)
    strided = arm.obstacle_clearance(q, boxes, stride=10)
    full = _row("geometry3d", f"Panda vs 3 boxes, one sample ({npair} body-box pairs, coal via "
                "Pinocchio, certified)", t["obstacles"], per=samples,
                note=f"{samples} samples of a smooth move per call; every sample checked; a 2 s "
                "rollout at 1 kHz costs 2000 such samples")
    return [
        Row("geometry3d", f"ArmCollision.panda(): load the URDF, {nb} bodies, {npair_self} SRDF "
            "self pairs", load / 1e6, load / 1e6, load / 1e6, "ms", note="one load"),
        full,
        _row("geometry3d", "Panda vs 3 boxes, per body-box pair", t["obstacles"],
             per=samples * npair),
        _row("geometry3d", "Panda vs 3 boxes, stride=10 (skipped samples proven free by the "
             "swept-distance bound), per sample of the move", t["stride"], per=samples, ref=full,
             note=f"{int(strided.measured.sum())} of {samples} samples measured; least "
             f"clearance {float(np.nanmin(strided.clearance)) * 1e3:.1f} mm"),
        _row("geometry3d", f"Panda self pairs, one sample ({npair_self} pairs, certified)",
             t["self"], per=samples, ref=full),
        _row("geometry3d", "Panda self pairs, coal alone on every pair (Pinocchio FK + "
             "computeDistances + reading every answer), one sample", t["raw"], per=samples,
             ref=full, note="no screen, no certificate; the certified rows above screen pairs "
             "by their bounding spheres first (reading coal's answers costs more than its GJK)"),
    ]


# --------------------------------------------------------------------------- item: spatial


_PANDA_Q0 = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
_PANDA_BOXES = (((0.55, 0.0, 0.2), (0.1, 0.1, 0.2)), ((0.3, 0.35, 0.55), (0.1, 0.1, 0.2)),
                ((0.0, -0.45, 0.4), (0.1, 0.1, 0.2)))


def _panda_scene(duration: float = 2.0):
    """The Panda tracking a 0.4 m line (a 0.5 s approach, then 1.5 s) beside 3 boxes: every
    moving body against every box and the 20 SRDF self pairs are the controller's pairs."""
    from planner.problem import from_dict

    return from_dict({
        "name": "panda-three-boxes",
        "robot": {"model": "panda", "q0": _PANDA_Q0},
        "trajectory": {"start": [0.45, -0.2, 0.45], "end": [0.45, 0.2, 0.45], "duration": 1.5,
                       "profile": "quintic", "approach": 0.5},
        "obstacles": [{"name": f"box{i}", "centre": list(c), "size": list(z)}
                      for i, (c, z) in enumerate(_PANDA_BOXES)],
        "avoidance": {"j_min": 0.03},
        "simulation": {"duration": duration}})


def _pink_solver(problem, closest: int | None):
    """pink's differential IK with its collision barrier on the same Panda and boxes: the
    URDF's collision meshes (as Pinocchio loads them) against coal boxes, every body-box pair
    and the SRDF's self pairs; ``closest``: the barrier's dimension (None: all pairs).
    Returns (step(q) -> velocity, the number of pairs)."""
    import coal
    import pink
    import pinocchio as pin
    from pink.barriers import SelfCollisionBarrier
    from pink.tasks import FrameTask, PostureTask

    from planner.geometry.spatial import panda_paths

    urdf, srdf, share = panda_paths()
    full = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(full, str(urdf), pin.COLLISION, package_dirs=[str(share)])
    fingers = [full.getJointId(j) for j in ("panda_finger_joint1", "panda_finger_joint2")]
    model, geom = pin.buildReducedModel(full, geom, fingers, pin.neutral(full))
    geom.addAllCollisionPairs()
    pin.removeCollisionPairs(model, geom, str(srdf))
    bodies = geom.ngeoms
    for j, obs in enumerate(problem.obstacles):
        verts = np.asarray(obs.vertices)
        centre, size = (verts.max(0) + verts.min(0)) / 2, verts.max(0) - verts.min(0)
        gid = geom.addGeometryObject(pin.GeometryObject(
            f"box{j}", 0, pin.SE3(np.eye(3), centre), coal.Box(*size)))
        for b in range(bodies):
            geom.addCollisionPair(pin.CollisionPair(b, gid))
    pairs = len(geom.collisionPairs)
    q0 = np.asarray(problem.robot.q0, dtype=float)
    config = pink.Configuration(model, model.createData(), q0, collision_model=geom)
    hand = FrameTask("panda_hand", position_cost=1.0, orientation_cost=0.0)
    hand.set_target(config.get_transform_frame_to_world("panda_hand"))
    posture = PostureTask(cost=1e-3)
    posture.set_target(q0)
    barrier = SelfCollisionBarrier(n_collision_pairs=pairs if closest is None else closest,
                                   gain=20.0, safe_displacement_gain=1.0, d_min=0.03)
    dt = 1.0 / problem.control.rate_hz

    def step(q):
        config.update(q)
        return pink.solve_ik(config, [hand, posture], dt, solver="daqp", barriers=[barrier],
                             safety_break=False)

    return step, pairs


def bench_spatial(quick: bool) -> list[Row]:
    """The Panda against 3 boxes (all body-box and self pairs): the controller's step as a
    robot runs it (FusedController, VM and compiled), a 2 s rollout at 1 kHz with each
    engine, and in the same run pink's solve_ik with its collision barrier on the same Panda
    and boxes (all pairs, and its 4 closest), at the same states."""
    if importlib.util.find_spec("pinocchio") is None:
        return [Row("spatial", "Panda: skipped", 0.0, 0.0, 0.0, "",
                    note="Pinocchio/coal not installed (pip install \"planner[spatial]\")")]
    from planner.rollout import build_arm, build_controller, rollout
    from planner.step import FusedController
    from planner.verdict import spatial_verdict

    p = _panda_scene(0.4 if quick else 2.0)
    arm = build_arm(p)
    ctl0 = build_controller(p, arm)
    pairs = ctl0.clearance.pairs
    dt = 1.0 / p.control.rate_hz
    reference = rollout(p, engine="fused")
    stride = 20 if quick else 2
    states = list(zip(reference.t.tolist()[::stride], reference.q[::stride],
                      reference.dq[::stride], strict=True))
    contenders: dict[str, Callable[[float, Any, Any], object]] = {}
    notes: dict[str, str] = {}
    plain = build_controller(p, arm)
    contenders["plain"] = lambda t, q, qd: plain.step(t, q, qd, dt)
    vm = FusedController(arm, build_controller(p, arm))
    contenders["fused"] = lambda t, q, qd: vm.step(t, q, qd, dt)
    try:  # quick mode (the test suite) compiles nothing
        if quick:
            raise RuntimeError("not compiled in quick mode")
        compiled = FusedController(arm, build_controller(p, arm), compiled=True)
        contenders["compiled"] = lambda t, q, qd, f=compiled: f.step(t, q, qd, dt)
    except Exception as exc:  # no C compiler
        notes["compiled"] = f"compiled controller skipped: {type(exc).__name__}: {exc}"
    pink_pairs = {}
    if importlib.util.find_spec("pink") is not None:
        for key, closest in (("pink", None), ("pink4", 4)):
            step, count = _pink_solver(p, closest)
            pink_pairs[key] = count
            contenders[key] = lambda t, q, qd, step=step: step(q)
    else:
        notes["pink"] = "pink not installed (pip install \"planner[bench]\")"
    names = list(contenders)
    actions = [(lambda t, q, qd, fn=contenders[k]: _timed(fn, t, q, qd)) for k in names]
    _replay(actions, states[:3])
    timings = _replay(actions, states)
    ns = {k: np.array([v[0] for v in timings[i]], dtype=float) for i, k in enumerate(names)}
    what = f"Panda x 3 boxes, {pairs} pairs ({len(ctl0.paired) * 3} body-box, " \
           f"{len(ctl0.self_pairs)} self)"
    fused = _row("spatial", f"FusedController.step (torque control step), {what}", ns["fused"],
                 note=_target(float(np.median(ns["fused"])) / 1e3, "<=", 100, "us",
                              "target (VM)"))
    rows = [fused]
    if "compiled" in ns:
        rows.append(_row("spatial", "  the same compiled (FusedController(compiled=True))",
                         ns["compiled"], ref=fused, note=_target(
                             float(np.median(ns["compiled"])) / 1e3, "<=", 40, "us", "target")))
    rows.append(_row("spatial", "  the plain controller ctl.step (the reference path)",
                     ns["plain"], ref=fused, note=notes.get("compiled", "")))
    fastest = rows[1] if "compiled" in ns else fused
    for key, label in (("pink", "all pairs"), ("pink4", "its 4 closest pairs")):
        if key in ns:
            row = _row("spatial", f"pink solve_ik + collision barrier (velocity IK step: FK, "
                       f"coal distances, QP), {label} of {pink_pairs['pink']}", ns[key],
                       ref=fastest, note="pink.Configuration.update(q) + solve_ik(daqp), the "
                       "Panda's meshes against coal boxes, d_min = 3 cm")
            rows.append(row)
    if "pink" in ns:
        ratio = float(np.median(ns["pink"]) / np.median(ns[fastest_key(ns)]))
        rows.append(Row("spatial", "pink (all pairs) / planner's fastest controller step, same "
                        "run", ratio, ratio, ratio, "x", note=_target(ratio, ">=", 30, "x",
                                                                      "target")))
    elif "pink" in notes:
        rows.append(Row("spatial", "pink: skipped", 0.0, 0.0, 0.0, "", note=notes["pink"]))
    rows += _alone_rows(names, actions, states)
    rows += _spatial_rollout_rows(p, arm, quick, spatial_verdict)
    return rows


_ALONE = {"fused": "FusedController.step", "compiled": "the same compiled",
          "pink": "pink solve_ik + collision barrier, all pairs"}


def _alone_rows(names: list[str], actions: list, states) -> list[Row]:
    """Each of planner's controller steps (and pink's, all pairs) replayed on its own, one
    state after the other: its code and data stay in the caches, as in a loop that
    busy-waits for the next sample. Interleaved with the other contenders (the rows above)
    the compiled step fetches its code afresh each time (the generated C of the Panda's law
    alone is ~0.6 MB of straight-line code), and so it does after the core slept: measured
    on the EPYC (the README's Speed), 61 us back to back, 142-190 us after a 1 ms sleep,
    540-670 us after 5 ms."""
    rows: list[Row] = []
    medians: dict[str, float] = {}
    for key in ("fused", "compiled", "pink"):
        if key not in names:
            continue
        action = actions[names.index(key)]
        _replay([action], states[:3])
        ns = np.array([v[0] for v in _replay([action], states)[0]], dtype=float)
        medians[key] = float(np.median(ns)) / 1e3
        target = {"fused": _target(medians[key], "<=", 100, "us", "target (VM)"),
                  "compiled": _target(medians[key], "<=", 40, "us", "target")}.get(key, "")
        rows.append(_row("spatial", f"  {_ALONE[key]}, alone (back to back, caches warm)", ns,
                         ref=rows[0] if rows else None, note=target))
    mine = [medians[k] for k in ("fused", "compiled") if k in medians]
    if "pink" in medians and mine:
        ratio = medians["pink"] / min(mine)
        rows.append(Row("spatial", "pink (all pairs) / planner's fastest step, each alone", ratio,
                        ratio, ratio, "x", note=_target(ratio, ">=", 30, "x", "target")))
    return rows


def fastest_key(ns: dict[str, np.ndarray]) -> str:
    """The planner contender with the smallest median (compiled where present)."""
    return min((k for k in ("fused", "compiled") if k in ns), key=lambda k: np.median(ns[k]))


def _timed(fn, t, q, qd) -> tuple[int]:
    t0 = time.perf_counter_ns()
    fn(t, q, qd)
    return (time.perf_counter_ns() - t0,)


def _spatial_rollout_rows(p, arm, quick: bool, verdict) -> list[Row]:
    """A 2 s rollout at 1 kHz with each engine (its mesh check included), and the check
    alone."""
    from planner.rollout import rollout

    runs = 1 if quick else 3
    engines = ("fused",) if quick else ("fused", "compiled", "horizon")
    walls: dict[str, list[int]] = {e: [] for e in engines}
    failed: dict[str, str] = {}
    for e in engines:  # first runs build and compile (cached per problem and process/disk)
        try:
            rollout(p, engine=e)
        except Exception as exc:
            failed[e] = f"{type(exc).__name__}: {exc}"
    traj = None
    for r in range(runs):
        for i in range(len(engines)):
            e = engines[(i + r) % len(engines)]
            if e in failed:
                continue
            t0 = time.perf_counter_ns()
            traj = rollout(p, engine=e)
            walls[e].append(time.perf_counter_ns() - t0)
    simulated = float(traj.t[-1]) if traj is not None else 0.0
    obstacles = [(np.asarray(o.vertices)[None] + traj.t[:, None, None] * np.asarray(o.velocity))
                 for o in p.obstacles]
    check = []
    for _ in range(runs):
        t0 = time.perf_counter_ns()
        verdict(p.robot, arm, traj.q, obstacles, [o.name for o in p.obstacles],
                stride=p.simulation.check_stride)
        check.append(time.perf_counter_ns() - t0)
    rows = []
    best = None
    for e in engines:
        if e in failed or not walls[e]:
            rows.append(Row("spatial", f"{simulated:g} s rollout, engine {e}: skipped", 0.0, 0.0,
                            0.0, "", note=failed.get(e, "")))
            continue
        wall = np.array(walls[e], dtype=float)
        factor = simulated / (float(np.median(wall)) / 1e9)
        row = _row("spatial", f"{simulated:g} s rollout at 1 kHz, engine {e} (mesh check "
                   "included)", wall, unit="s", note=f"{factor:.1f}x real time")
        rows.append(row)
        if best is None or np.median(wall) < best[1]:
            best = (e, float(np.median(wall)))
    check_ns = np.array(check, dtype=float)
    rows.append(_row("spatial", f"  of which the mesh check (stride {p.simulation.check_stride}, "
                     "obstacles and self pairs, certified)", check_ns, unit="s"))
    if best is not None:
        factor = simulated / (best[1] / 1e9)
        without = simulated / max((best[1] - float(np.median(check_ns))) / 1e9, 1e-9)
        rows.append(Row("spatial", f"real-time factor of the fastest engine ({best[0]})", factor,
                        factor, factor, "x", note="; ".join([
                            _target(factor, ">=", 10, "x", "target"),
                            f"{without:.1f}x without the mesh check"])))
    return rows


# --------------------------------------------------------------------------- item: sweep


def _sweep_spec(seed: int, scenes: int, duration: float | None, engine: str = "auto"):
    """The fig4-metrics sweep's random Fig. 4-like scenes at one grid point (the paper's J,
    J_min = 0.05): ``scenes`` of them, drawn with ``seed``."""
    import tomllib

    from planner.sweep.spec import bundled_sweeps, sweep_from_dict

    path = bundled_sweeps()["fig4-metrics"]
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    data.update(seed=seed, scenes=scenes, engine=engine, grid={})
    if duration is not None:
        # Shorter runs, inside the approach (a line start away from the end effector needs it)
        data["set"] = {**data.get("set", {}), "simulation.duration": duration}
    return sweep_from_dict(data, source=str(path), folder=path.parent)


def _warm_worker() -> None:
    """Imports and a one-sample rollout in a fresh worker (what a loop's process has done)."""
    from planner.rollout import rollout

    rollout(_fig4(1e-3))


def bench_sweep(quick: bool) -> list[Row]:
    """Sweep throughput: a plain loop of rollout() calls against planner.sweep on a LocalCluster
    with 1 and 2 workers, on the same random Fig. 4-shaped scenes, block by block (the order
    rotating), the clusters started beforehand (their start-up is its own row); the per-scene
    setup (building the Functions of a new problem) in those runs; and (full mode) the
    compiled engine's per-scene time in a sweep against the default engine's."""
    import shutil
    import tempfile

    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - the dev extra has it
        return [Row("sweep", "sweep: not measured", 0.0, 0.0, 0.0, "", None, None,
                    f"needs dask[distributed] and pyarrow (pip install planner[sweep]): {exc}")]
    from planner.rollout import rollout
    from planner.sweep.runner import run_sweep
    from planner.sweep.scenes import run_problem
    from planner.sweep.store import read_results

    blocks, per_block = (2, 3) if quick else (4, 50)
    duration = 0.05 if quick else None
    sizes = (1,) if quick else (1, 2)
    folder = Path(tempfile.mkdtemp(prefix="planner-bench-sweep-"))
    clusters: dict[int, Any] = {}
    starts: dict[int, float] = {}
    loop_s: list[float] = []
    sweep_s: dict[int, list[float]] = {n: [] for n in sizes}
    setups: list[float] = []
    walls: list[float] = []
    try:
        for n in sizes:
            t0 = time.perf_counter()
            cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1,
                                               processes=True, dashboard_address=":0",
                                               silence_logs=40)
            with distributed.Client(cluster, set_as_default=False) as client:
                client.run(_warm_worker)
            starts[n] = time.perf_counter() - t0
            clusters[n] = cluster
        for b in range(blocks):
            spec = _sweep_spec(1000 + b, per_block, duration)
            problems = [run_problem(spec, r)[2] for r in range(spec.total)]
            contenders = ["loop", *sizes]
            for c in contenders[b % len(contenders):] + contenders[:b % len(contenders)]:
                t0 = time.perf_counter()
                if c == "loop":
                    for p in problems:
                        rollout(p)
                    loop_s.append((time.perf_counter() - t0) / spec.total)
                    continue
                out = folder / f"b{b}-w{c}"
                done = run_sweep(spec, out, scheduler=clusters[c].scheduler_address,
                                 workers=c)
                if done.interrupted:  # run_sweep keeps Ctrl-C to itself; the bench stops
                    raise KeyboardInterrupt
                sweep_s[c].append((time.perf_counter() - t0) / spec.total)
                cols = read_results(out).columns()
                setups += list(cols["setup"])
                walls += list(cols["wall"])
    finally:
        for cluster in clusters.values():
            with contextlib.suppress(Exception):
                cluster.close()
        shutil.rmtree(folder, ignore_errors=True)
    scenes = blocks * per_block
    sim = "0.05 s simulated" if quick else "2.0 s simulated each (0.3 s approach + the line)"
    loop = _row("sweep", f"plain loop of rollout() over {scenes} random Fig. 4-shaped scenes, "
                "per scene", np.asarray(loop_s) * 1e9, unit="s",
                note=f"{blocks} blocks of {per_block} scenes, {sim}; the median over blocks")
    rows = [loop]
    for n in sizes:
        r = _row("sweep", f"  planner.sweep on a LocalCluster of {n} worker{'s' * (n > 1)}, "
                 "per scene", np.asarray(sweep_s[n]) * 1e9, unit="s", ref=loop)
        if n == 1:
            over = r.ratio - 1.0
            note = (f"sweep machinery (tasks, drawing and validating scenes, Parquet, "
                    f"run_sweep's set-up) {over:+.1%} of a rollout; "
                    + _target(over * 100, "<=", 10, "%", "target overhead"))
        else:
            speed = 1.0 / r.ratio
            note = (f"throughput {speed:.2f}x the loop; "
                    + _target(speed, ">=", 1.7, "x", "target"))
        rows.append(dataclasses.replace(r, note=f"{r.note}; {note}"))
    for n in sizes:
        rows.append(Row("sweep", f"  cluster start-up, {n} worker{'s' * (n > 1)} (LocalCluster "
                        "+ imports + a first rollout in each worker)", starts[n], starts[n],
                        starts[n], "s", None, None, "n=1; paid once per `planner sweep`"))
    setup, wall = float(np.median(setups)), float(np.median(walls))
    rows.append(Row("sweep", "  per-run setup inside those sweeps (arm and controller; the "
                    "Functions are built once per problem shape and worker)", setup,
                    float(np.min(setups)), float(np.max(setups)), "s", None, None,
                    f"n={len(setups)}; {setup / wall:.0%} of the median run ({wall:.3g} s)"))
    if not quick:
        rows += _sweep_engines()
    return rows


def _sweep_engines() -> list[Row]:
    """The compiled engine against the default one in a sweep of one shape, per scene: the
    first scene builds (compiles) the shape's Functions, every later one reuses them
    (:func:`planner.rollout.shape_key`); a fresh library cache and a fresh function cache."""
    import shutil
    import tempfile

    from planner.rollout import clear_functions

    spec = _sweep_spec(77, 6, None)
    times: dict[str, list[float]] = {"fused": [], "compiled": []}
    failed = ""
    # A fresh library cache: a shape compiled by an earlier bench run would load in 0.02 s.
    cache, saved = tempfile.mkdtemp(prefix="planner-bench-cache-"), os.environ.get(
        "PLANNER_CACHE_DIR")
    os.environ["PLANNER_CACHE_DIR"] = cache
    clear_functions()
    try:
        _time_engines(spec, times)
    except Exception as exc:  # e.g. no C compiler
        failed = f"{type(exc).__name__}: {exc}"
    finally:
        clear_functions()
        if saved is None:
            os.environ.pop("PLANNER_CACHE_DIR", None)
        else:
            os.environ["PLANNER_CACHE_DIR"] = saved
        shutil.rmtree(cache, ignore_errors=True)
    return _engine_rows(times, failed)


def _time_engines(spec, times: dict[str, list[float]]) -> None:
    from planner.rollout import rollout
    from planner.sweep.scenes import run_problem

    for engine in times:  # engine by engine: each builds on its first scene
        for r in range(spec.total):
            problem = run_problem(spec, r)[2]
            t0 = time.perf_counter()
            rollout(problem, engine=engine)
            times[engine].append(time.perf_counter() - t0)


def _engine_rows(times: dict[str, list[float]], failed: str) -> list[Row]:
    if len(times["fused"]) < 2:
        return [Row("sweep", "  engines on new scenes: not measured", 0.0, 0.0, 0.0, "", None,
                    None, failed)]
    n = len(times["fused"]) - 1
    first = times["fused"][0]
    fused = _row("sweep", "  default engine (fused) in a sweep of one shape, each scene after "
                 "the first, per scene", np.asarray(times["fused"][1:]) * 1e9, unit="s",
                 note=f"{n} new random scenes, in-process; the first (building the shape's "
                 f"Functions) took {first:.3g} s")
    rows = [fused]
    if len(times["compiled"]) > 1:
        built = times["compiled"][0]
        rows.append(_row("sweep", "  compiled engine, the same scenes, per scene",
                         np.asarray(times["compiled"][1:]) * 1e9, unit="s", ref=fused,
                         note=f"one library for the shape: the first scene compiled it in "
                         f"{built:.3g} s ({built / first:.1f}x the fused build), the others "
                         "compiled nothing"))
    else:
        rows[0] = dataclasses.replace(fused, note=f"{fused.note}; compiled failed: {failed}")
    return rows


# --------------------------------------------------------------------------- API


ITEMS: dict[str, Callable[[bool], list[Row]]] = {
    "j": bench_j,
    "scaling": bench_scaling,
    "batch": bench_batch,
    "hulls": bench_hulls,
    "model": bench_model,
    "step": bench_step,
    "step-scaling": bench_step_scaling,
    "rollout": bench_rollout,
    "geometry3d": bench_geometry3d,
    "spatial": bench_spatial,
    "sweep": bench_sweep,
}
"""Bench items by name, in the order ``run(None)`` runs them."""


def run(items: list[str] | None = None, quick: bool = False) -> list[Row]:
    """Run the named items (None, [] or ["all"]: every item) and return their rows.

    ``quick`` takes far fewer repeats (and a short rollout), for tests and smoke runs.

    Raises:
        InputError: an unknown item name.
    """
    names = list(ITEMS) if not items or "all" in items else list(dict.fromkeys(items))
    unknown = [n for n in names if n not in ITEMS]
    if unknown:
        raise InputError(f"items: unknown bench item {unknown[0]!r}; choose from "
                         f"{', '.join([*ITEMS, 'all'])}")
    rows: list[Row] = []
    for name in names:
        rows += ITEMS[name](quick)
    return rows


def _number(value: float) -> str:
    if not math.isfinite(value):
        return str(value)
    if abs(value) >= 1000:
        return f"{value:.0f}"
    return f"{value:.4g}"


def format_table(rows: Sequence[Row]) -> str:
    """The rows as a plain-text table, headed by the machine description."""
    info = machine()
    head = [f"machine: {info['platform']}; {info['cpu']}; {info['cores']} cores; "
            f"load {info.get('load average', '?')}",
            "versions: " + ", ".join(f"{k} {info[k]}" for k in
                                     ("python", "numpy", "scipy", "casadi", "daqp", "highspy",
                                      "coal")) + f"; planner {info['planner']}",
            "median, min, max over n timed repeats; ratio = this row's median / row #k's "
            "median, both measured interleaved in the same run",
            "targets (in the notes): the project's own speed goals, each beside the figure it "
            "judges; 'not met' says by how much. They are goals, not requirements: the "
            "results do not depend on them"]
    index = {r.what: k for k, r in enumerate(rows, 1)}
    table = [("#", "item", "what", "median", "min", "max", "unit", "ratio", "note")]
    for k, r in enumerate(rows, 1):
        ratio = ""
        if r.ratio is not None:
            ref = f"#{index[r.ratio_to]}" if r.ratio_to in index else (r.ratio_to or "")
            ratio = f"{r.ratio:.3g}x {ref}".rstrip()
        table.append((str(k), r.item, r.what, _number(r.median), _number(r.min),
                      _number(r.max), r.unit, ratio, r.note))
    widths = [max(len(line[c]) for line in table) for c in range(len(table[0]) - 1)]
    lines = []
    for k, line in enumerate(table):
        cells = [cell.rjust(w) if c == 0 or 3 <= c <= 5 else cell.ljust(w)
                 for c, (cell, w) in enumerate(zip(line[:-1], widths, strict=True))]
        lines.append("  ".join([*cells, line[-1]]).rstrip())
        if k == 0:
            lines.append("-" * len(lines[0]))
    return "\n".join(head + [""] + lines)


def _finite(value: Any) -> Any:
    return value if not isinstance(value, float) or math.isfinite(value) else None


def write_json(rows: Sequence[Row], path: str | os.PathLike[str]) -> Path:
    """Write ``{"machine": ..., "created": ..., "rows": [...]}`` to ``path``; returns the path.

    Each row is its :class:`Row` fields; non-finite numbers are written as null.
    """
    target = Path(path)
    payload = {
        "machine": machine(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "rows": [{k: _finite(v) for k, v in dataclasses.asdict(r).items()} for r in rows],
    }
    target.write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    return target
