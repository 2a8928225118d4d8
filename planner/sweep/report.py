"""The report of a sweep: tables per factor level and figures, from its results folder.

:func:`level_tables` computes (per grid factor, per grid cell, per varying whole-number random
factor such as ``links``) the collision rate with its Wilson 95% interval and quantiles of
clearance, tracking RMS and wall time (:mod:`planner.sweep.stats`); :func:`format_report`
prints them; :func:`plot_clearance_ecdf`, :func:`plot_collision_rate` and
:func:`plot_rms_against_clearance` draw the figures; :func:`write_report` writes the text, a
CSV of the tables and the figures (PNG) into a folder. Nothing here runs a scene.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from planner._io import atomic_write
from planner.sweep.stats import LevelStats, level_table
from planner.sweep.store import Results

__all__ = ["format_report", "level_tables", "plot_clearance_ecdf", "plot_collision_rate",
           "plot_rms_against_clearance", "write_report"]

_METRIC_COLOURS = {"describing": "tab:blue", "l1": "tab:orange", "distance": "tab:green"}
_METRIC_NAMES = {"describing": "describing J (paper)", "l1": "L1 form", "distance": "distance D"}


def _grid_factors(results: Results) -> list[str]:
    return list(results.manifest.get("factors", []))


def _groupings(results: Results) -> dict[str, list[str]]:
    """What each table groups by, keyed by its name (see :func:`level_tables`)."""
    cols = results.columns()
    factors = _grid_factors(results)
    out: dict[str, list[str]] = {"all": []}
    for f in factors:
        out[f] = [f]
    if len(factors) > 1:
        out[" x ".join(factors)] = factors
    for f in ("links", "obstacles"):
        if f in cols and len({v for v in cols[f] if v is not None}) > 1:
            out[f] = [f]
    return out


def level_tables(results: Results) -> dict[str, list[LevelStats]]:
    """Tables keyed by what they group by: "all", each grid factor, the grid cell (all grid
    factors at once, when there are two or more) and each whole-number random factor that
    takes more than one value."""
    cols = results.columns()
    return {name: level_table(cols, by) for name, by in _groupings(results).items()}


def _clearance_left_out(cols: dict[str, np.ndarray], by: Sequence[str]
                        ) -> dict[tuple[Any, ...], tuple[int, int]]:
    """Per level of ``by`` (keyed as :attr:`LevelStats.level`'s values): the completed runs
    whose min clearance the quantiles leave out, as (inf: no obstacle to keep clear of, NaN)."""
    clearance = np.asarray(cols["min_clearance"], dtype=float)
    ok = cols["status"] == "completed"
    out: dict[tuple[Any, ...], tuple[int, int]] = {}
    for i in np.flatnonzero(ok & ~np.isfinite(clearance)):
        key = tuple(_py(cols[b][i]) for b in by)
        inf, nan = out.get(key, (0, 0))
        out[key] = (inf + 1, nan) if np.isinf(clearance[i]) else (inf, nan + 1)
    return out


def _py(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _left_out_text(inf: int, nan: int) -> str:
    return ", ".join([f"{inf} inf"] * bool(inf) + [f"{nan} NaN"] * bool(nan))


def _q(values: Sequence[float], unit: str = "") -> str:
    if all(math.isnan(v) for v in values):
        return "-"
    return " / ".join(f"{v:.3g}" for v in values) + (f" {unit}" if unit else "")


def _scenes(cols: dict[str, np.ndarray]) -> tuple[int, int, dict[str, int]]:
    """(scenes, re-draws, re-draws by reason) over the distinct scenes of the rows."""
    seen: dict[int, tuple[int, str]] = {}
    for s, r, why in zip(cols["scene"], cols["redraws"], cols["rejected"], strict=True):
        if r is not None:
            seen[int(s)] = (int(r), why or "")
    reasons: dict[str, int] = {}
    for _, why in seen.values():
        for part in filter(None, why.split("; ")):
            key, _, count = part.rpartition(": ")
            reasons[key] = reasons.get(key, 0) + int(count)
    return len(set(int(s) for s in cols["scene"])), sum(r for r, _ in seen.values()), reasons


def format_report(results: Results) -> str:
    """The report as text: what ran, re-draws, failures, the tables, the build cost."""
    m = results.manifest
    cols = results.columns()
    unit = m.get("length_unit", "m")
    points = int(m.get("grid_points", 1))
    total = int(m.get("scenes", 0)) * points
    status = cols["status"]
    failed = int(np.sum(status != "completed"))
    scenes, redraws, reasons = _scenes(cols) if results.rows else (0, 0, {})
    # `scenes` is not part of a sweep's digest, so a folder can hold rows of a sweep file that
    # since asked for fewer scenes: those rows are beyond the run count the file gives.
    beyond = np.asarray(cols["run"]) >= total
    on_disk = (f"{results.rows} of {total} scene-runs on disk ({scenes} scenes x {points} "
               f"grid points)" if not beyond.any() else
               f"{results.rows} scene-runs on disk ({scenes} scenes x {points} grid points)")
    lines = [f"sweep {m.get('name')} ({m.get('description', '')})",
             f"  base {m.get('base')}, seed {m.get('seed')}, engine {m.get('engine')}, "
             f"digest {str(m.get('digest'))[:12]}; lengths in {unit}",
             f"  {on_disk}, {failed} failed or diverged"]
    if beyond.any():
        extra = sorted({int(v) for v in np.asarray(cols["scene"])[beyond]})
        which = f"scene {extra[0]}" if len(extra) == 1 else f"scenes {extra[0]}-{extra[-1]}"
        lines.append(f"  the sweep file now asks for {total} ({m.get('scenes')} scenes x "
                     f"{points} grid points), {results.rows - int(beyond.sum())} of them on "
                     f"disk; {int(beyond.sum())} rows ({which}) are beyond it, from when it "
                     "had more scenes, and are counted below")
    lines += [
             f"  re-drawn invalid scenes: {redraws}"
             + (" (" + ", ".join(f"{k}: {v}" for k, v in sorted(reasons.items())) + ")"
                if reasons else "")]
    if failed:
        errs: dict[str, int] = {}
        for st, et, e in zip(status, cols["error_type"], cols["error"], strict=True):
            if st != "completed":
                key = f"{st}: {et}: {(e or '')[:90]}"
                errs[key] = errs.get(key, 0) + 1
        lines += ["  failures (first kinds):"] + [f"    {v} x {k}" for k, v in
                                                  sorted(errs.items(), key=lambda kv: -kv[1])[:5]]
    lines.append("")
    lines.append("collision: a link touched an obstacle (geometric check, completed runs); "
                 "rate with its Wilson 95% interval; quantiles 5% / 50% / 95%")
    inf, nan = _clearance_left_out(cols, []).get((), (0, 0))
    if inf or nan:
        why = ", ".join([f"{inf} inf (no obstacle in the scene: nothing to keep clear of)"]
                        * bool(inf) + [f"{nan} NaN (not measured)"] * bool(nan))
        lines.append(f"min clearance: quantiles of the finite values; {inf + nan} of "
                     f"{int(np.sum(status == 'completed'))} completed runs left out: {why}; "
                     "each level says how many of its own")
    for name, by in _groupings(results).items():
        table = level_table(cols, by)
        left_out = _clearance_left_out(cols, by)
        clear = []
        for row in table:
            counts = left_out.get(tuple(v for _, v in row.level))
            clear.append(_q(row.clearance) + (f" ({_left_out_text(*counts)} left out)"
                                              if counts else ""))
        width = max([24] + [len(c) for c in clear])
        lines.append("")
        lines.append(f"by {name}:")
        head = (f"  {'level':34s} {'runs':>5s} {'done':>5s} {'hit':>4s} "
                f"{'rate [95% CI]':>20s}  {'min clearance (' + unit + ')':{width}s} "
                f"{'tracking RMS (' + unit + ')':24s} {'wall (s)':18s}")
        lines.append(head)
        for row, c in zip(table, clear, strict=True):
            rate = "-" if row.n == 0 else \
                f"{row.rate:.3f} [{row.low:.3f}, {row.high:.3f}]"
            lines.append(f"  {row.label():34s} {row.runs:5d} {row.n:5d} {row.collisions:4d} "
                         f"{rate:>20s}  {c:{width}s} {_q(row.rms):24s} "
                         f"{_q(row.wall):18s}")
    ok = status == "completed"
    if np.any(ok):
        setup = np.asarray(cols["setup"], dtype=float)
        wall = np.asarray(cols["wall"], dtype=float)
        origin = cols.get("functions")  # absent from sweeps run before it was recorded
        lines += ["", "per-run setup (arm, controller and the engine's Functions, built once "
                  "per problem shape and worker; planner.rollout.shape_key):" if origin is not None
                  else "per-run setup (arm, controller and the problem's Functions; these rows "
                  "are older than Functions shared per problem shape: built for every scene):"]
        for engine in sorted({str(e) for e in cols["engine"][ok]}):
            sel = ok & (cols["engine"] == engine)
            s_, w_ = float(np.median(setup[sel])), float(np.median(wall[sel]))
            line = (f"  engine {engine:9s} median {s_:.3g} s of a median run of {w_:.3g} s "
                    f"({s_ / w_:.0%}), {int(sel.sum())} runs")
            if origin is not None:
                counts = {k: int(np.sum(sel & (origin == k)))
                          for k in ("built", "loaded", "reused")}
                what = "compiled libraries" if engine in ("compiled", "horizon") else \
                    "Function sets"
                line += (f"; {what} built {counts['built']}, loaded {counts['loaded']}, "
                         f"reused {counts['reused']}")
            lines.append(line)
    notes = _figure_notes(cols)
    if notes:
        lines += ["", "figures (planner sweep report RESULTS --out DIR):"] + \
            [f"  {n}" for n in notes]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _by_metric(cols: dict[str, np.ndarray]) -> list[tuple[str | None, np.ndarray]]:
    ok = cols["status"] == "completed"
    if "metric" not in cols:
        return [(None, ok)]
    metrics = list(dict.fromkeys(cols["metric"]))
    return [(m, ok & (cols["metric"] == m)) for m in metrics]


def _plotted(cols: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Masks of the completed runs: with a finite min clearance (an ECDF has no place for
    inf, a scene without obstacles), and with that and a positive finite tracking RMS (what
    a log axis can show)."""
    ok = cols["status"] == "completed"
    clearance = np.asarray(cols["min_clearance"], dtype=float)
    rms = np.asarray(cols["rms_error"], dtype=float)
    finite = ok & np.isfinite(clearance)
    return ok, finite, finite & np.isfinite(rms) & (rms > 0)


def _figure_notes(cols: dict[str, np.ndarray]) -> list[str]:
    """What the figures leave out, one line per figure that leaves something out."""
    ok, finite, both = _plotted(cols)
    n, no_clearance, no_rms = int(ok.sum()), int((ok & ~finite).sum()), int((finite & ~both)
                                                                            .sum())
    notes = []
    if no_clearance:
        notes.append(f"clearance_ecdf.png: {no_clearance} of {n} completed runs left out (no "
                     "finite min clearance: inf where the scene has no obstacle)")
    if no_clearance or no_rms:
        why = [f"{no_clearance} with no finite min clearance"] * bool(no_clearance) + \
            [f"{no_rms} with a tracking RMS not finite or not > 0, which the log axis cannot "
             "show"] * bool(no_rms)
        notes.append(f"rms_vs_clearance.png: {no_clearance + no_rms} of {n} completed runs "
                     f"left out ({', '.join(why)})")
    return notes


def _axes(count: int, width: float = 4.2, height: float = 3.4):
    fig, axes = plt.subplots(1, count, figsize=(width * count, height), squeeze=False,
                             layout="constrained")
    return fig, list(axes[0])


def plot_clearance_ecdf(results: Results) -> Figure:
    """ECDF of each run's minimum clearance, one panel per metric, a line per J_min (runs
    without a finite clearance, such as scenes without obstacles, are left out and counted
    in the title)."""
    cols = results.columns()
    unit = results.manifest.get("length_unit", "m")
    groups = _by_metric(cols)
    fig, axes = _axes(len(groups))
    clearance = np.asarray(cols["min_clearance"], dtype=float)
    ok, finite, _ = _plotted(cols)
    for ax, (metric, sel) in zip(axes, groups, strict=True):
        levels = list(dict.fromkeys(cols["j_min"][sel])) if "j_min" in cols else [None]
        for level in levels:
            mask = sel if level is None else sel & (cols["j_min"] == level)
            v = np.sort(clearance[mask & finite])
            if v.size == 0:
                continue
            label = "all" if level is None else f"J_min = {level:g}"
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=label)
        ax.axvline(0.0, color="k", lw=0.8, ls=":")
        ax.set_xlabel(f"min clearance over the run ({unit})")
        ax.set_title(_METRIC_NAMES.get(metric, metric or "all runs"))
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="lower right")
        else:
            ax.text(0.5, 0.5, "no run with a finite clearance\n(no obstacle in the scenes?)",
                    transform=ax.transAxes, ha="center", va="center", fontsize=9)
    axes[0].set_ylabel("fraction of runs")
    left = int((ok & ~finite).sum())
    fig.suptitle(f"{results.manifest.get('name')}: clearance kept, {int(ok.sum())} runs"
                 + (f" ({left} without a finite clearance left out)" if left else ""))
    return fig


def plot_collision_rate(results: Results) -> Figure:
    """Collision rate against J_min (in each metric's own unit), with Wilson 95% intervals."""
    cols = results.columns()
    unit = results.manifest.get("length_unit", "m")
    groups = _by_metric(cols)
    fig, axes = _axes(len(groups))
    for ax, (metric, _) in zip(axes, groups, strict=True):
        by = ["metric", "j_min"] if metric is not None and "j_min" in cols else \
            ["j_min"] if "j_min" in cols else []
        table = [r for r in level_table(cols, by) if metric is None or
                 dict(r.level).get("metric") == metric]
        x = np.array([dict(r.level).get("j_min", 0.0) for r in table], dtype=float)
        rate = np.array([r.rate for r in table])
        err = np.array([[r.rate - r.low for r in table], [r.high - r.rate for r in table]])
        ax.errorbar(x, rate, yerr=err, marker="o", capsize=4,
                    color=_METRIC_COLOURS.get(metric, "k"))
        for xi, r in zip(x, table, strict=True):
            ax.annotate(f"{r.collisions}/{r.n}", (xi, r.rate), textcoords="offset points",
                        xytext=(5, 5), fontsize=8)
        kind = "" if metric == "describing" else f" ({unit})"
        ax.set_xlabel(f"J_min{kind}")
        ax.set_title(_METRIC_NAMES.get(metric, metric or "all runs"))
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("collision rate (Wilson 95%)")
    fig.suptitle(f"{results.manifest.get('name')}: how often a link touches an obstacle")
    return fig


def plot_rms_against_clearance(results: Results) -> Figure:
    """Tracking RMS against min clearance, a colour per metric (log y); runs without a
    finite clearance or a positive finite RMS are left out and counted in the title."""
    cols = results.columns()
    unit = results.manifest.get("length_unit", "m")
    fig, axes = _axes(1, width=6.0, height=4.2)
    ax = axes[0]
    clearance = np.asarray(cols["min_clearance"], dtype=float)
    rms = np.asarray(cols["rms_error"], dtype=float)
    ok, _, shown = _plotted(cols)
    for metric, sel in _by_metric(cols):
        if np.any(sel & shown):
            ax.scatter(clearance[sel & shown], rms[sel & shown], s=6, alpha=0.4,
                       color=_METRIC_COLOURS.get(metric, "k"),
                       label=_METRIC_NAMES.get(metric, metric or "runs"))
    ax.axvline(0.0, color="k", lw=0.8, ls=":")
    if np.any(shown):  # matplotlib refuses a log axis with no positive data
        ax.set_yscale("log")
        ax.legend(fontsize=8, markerscale=3)
    else:
        ax.text(0.5, 0.5, "no run with a finite clearance and tracking RMS\n(no obstacle in "
                "the scenes?)", transform=ax.transAxes, ha="center", va="center", fontsize=9)
    ax.set_xlabel(f"min clearance over the run ({unit})")
    ax.set_ylabel(f"tracking RMS after 0.2 s ({unit})")
    ax.grid(alpha=0.3)
    left = int((ok & ~shown).sum())
    ax.set_title(f"{results.manifest.get('name')}: what the clearance costs in tracking"
                 + (f"\n({left} of {int(ok.sum())} runs left out: no finite clearance or "
                    "RMS)" if left else ""))
    return fig


FIGURES = {"clearance_ecdf.png": plot_clearance_ecdf,
           "collision_rate.png": plot_collision_rate,
           "rms_vs_clearance.png": plot_rms_against_clearance}


def _table_rows(results: Results) -> list[dict[str, Any]]:
    cols = results.columns()
    out = []
    for name, by in _groupings(results).items():
        left_out = _clearance_left_out(cols, by)
        for r in level_table(cols, by):
            out.append({"by": name, "level": r.label(), "runs": r.runs, "completed": r.n,
                        "failed": r.failed, "collisions": r.collisions, "rate": r.rate,
                        "rate_low": r.low, "rate_high": r.high,
                        **{f"clearance_q{int(q * 100):02d}": v
                           for q, v in zip((0.05, 0.5, 0.95), r.clearance, strict=True)},
                        # completed runs without a finite clearance (inf: no obstacle),
                        # which the quantiles leave out
                        "clearance_left_out": sum(left_out.get(tuple(v for _, v in r.level),
                                                               (0, 0))),
                        **{f"rms_q{int(q * 100):02d}": v
                           for q, v in zip((0.05, 0.5, 0.95), r.rms, strict=True)},
                        **{f"wall_q{int(q * 100):02d}": v
                           for q, v in zip((0.05, 0.5, 0.95), r.wall, strict=True)}})
    return out


def write_report(results: Results, folder: str | Path) -> list[Path]:
    """Write ``report.txt``, ``levels.csv`` (the tables) and the figures into ``folder``
    (created if missing; its parent must exist). Returns the files written."""
    from planner.errors import InputError, PlannerError
    from planner.plotting import save_figure

    folder = Path(folder)
    if not folder.parent.is_dir():
        raise InputError(f"--out: folder {str(folder.parent)!r} does not exist")
    folder.mkdir(exist_ok=True)
    text = format_report(results)
    written = [atomic_write(folder / "report.txt",
                            lambda tmp: Path(tmp).write_text(text + "\n", encoding="utf-8"),
                            "--out")]
    rows = _table_rows(results)

    def write_csv(tmp: str) -> None:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: f"{v:.6g}" if isinstance(v, float) else v for k, v in r.items()})

    if rows:
        written.append(atomic_write(folder / "levels.csv", write_csv, "--out"))
    failed = []
    if results.rows:
        for name, plot in FIGURES.items():
            # One figure that cannot be drawn must not cost the others (nor the text); a
            # PlannerError (a file that cannot be written) is about the folder, not the figure.
            before = set(plt.get_fignums())
            try:
                written.append(save_figure(plot(results), folder / name))
            except PlannerError:
                raise
            except Exception as exc:
                for number in set(plt.get_fignums()) - before:  # not the caller's figures
                    plt.close(number)
                failed.append(f"{name} ({type(exc).__name__}: {exc})")
    if failed:
        raise PlannerError(f"report: could not draw {'; '.join(failed)}; wrote "
                           f"{', '.join(p.name for p in written)} in {str(folder)!r}")
    return written
