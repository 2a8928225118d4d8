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


def level_tables(results: Results) -> dict[str, list[LevelStats]]:
    """Tables keyed by what they group by: "all", each grid factor, the grid cell (all grid
    factors at once, when there are two or more) and each whole-number random factor that
    takes more than one value."""
    cols = results.columns()
    factors = _grid_factors(results)
    tables = {"all": level_table(cols, [])}
    for f in factors:
        tables[f] = level_table(cols, [f])
    if len(factors) > 1:
        tables[" x ".join(factors)] = level_table(cols, factors)
    for f in ("links", "obstacles"):
        if f in cols and len({v for v in cols[f] if v is not None}) > 1:
            tables[f] = level_table(cols, [f])
    return tables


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
    total = int(m.get("scenes", 0)) * int(m.get("grid_points", 1))
    status = cols["status"]
    failed = int(np.sum(status != "completed"))
    scenes, redraws, reasons = _scenes(cols) if results.rows else (0, 0, {})
    lines = [f"sweep {m.get('name')} ({m.get('description', '')})",
             f"  base {m.get('base')}, seed {m.get('seed')}, engine {m.get('engine')}, "
             f"digest {str(m.get('digest'))[:12]}; lengths in {unit}",
             f"  {results.rows} of {total} scene-runs on disk ({scenes} scenes x "
             f"{m.get('grid_points')} grid points), {failed} failed or diverged",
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
    for by, table in level_tables(results).items():
        lines.append("")
        lines.append(f"by {by}:")
        head = (f"  {'level':34s} {'runs':>5s} {'done':>5s} {'hit':>4s} "
                f"{'rate [95% CI]':>20s}  {'min clearance (' + unit + ')':24s} "
                f"{'tracking RMS (' + unit + ')':24s} {'wall (s)':18s}")
        lines.append(head)
        for row in table:
            rate = "-" if row.n == 0 else \
                f"{row.rate:.3f} [{row.low:.3f}, {row.high:.3f}]"
            lines.append(f"  {row.label():34s} {row.runs:5d} {row.n:5d} {row.collisions:4d} "
                         f"{rate:>20s}  {_q(row.clearance):24s} {_q(row.rms):24s} "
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
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _by_metric(cols: dict[str, np.ndarray]) -> list[tuple[str | None, np.ndarray]]:
    ok = cols["status"] == "completed"
    if "metric" not in cols:
        return [(None, ok)]
    metrics = list(dict.fromkeys(cols["metric"]))
    return [(m, ok & (cols["metric"] == m)) for m in metrics]


def _axes(count: int, width: float = 4.2, height: float = 3.4):
    fig, axes = plt.subplots(1, count, figsize=(width * count, height), squeeze=False,
                             layout="constrained")
    return fig, list(axes[0])


def plot_clearance_ecdf(results: Results) -> Figure:
    """ECDF of each run's minimum clearance, one panel per metric, a line per J_min."""
    cols = results.columns()
    unit = results.manifest.get("length_unit", "m")
    groups = _by_metric(cols)
    fig, axes = _axes(len(groups))
    clearance = np.asarray(cols["min_clearance"], dtype=float)
    for ax, (metric, sel) in zip(axes, groups, strict=True):
        levels = list(dict.fromkeys(cols["j_min"][sel])) if "j_min" in cols else [None]
        for level in levels:
            mask = sel if level is None else sel & (cols["j_min"] == level)
            v = np.sort(clearance[mask & np.isfinite(clearance)])
            if v.size == 0:
                continue
            label = "all" if level is None else f"J_min = {level:g}"
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=label)
        ax.axvline(0.0, color="k", lw=0.8, ls=":")
        ax.set_xlabel(f"min clearance over the run ({unit})")
        ax.set_title(_METRIC_NAMES.get(metric, metric or "all runs"))
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[0].set_ylabel("fraction of runs")
    fig.suptitle(f"{results.manifest.get('name')}: clearance kept, "
                 f"{int(np.sum(cols['status'] == 'completed'))} runs")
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
    """Tracking RMS against min clearance, a colour per metric (log y)."""
    cols = results.columns()
    unit = results.manifest.get("length_unit", "m")
    fig, axes = _axes(1, width=6.0, height=4.2)
    ax = axes[0]
    clearance = np.asarray(cols["min_clearance"], dtype=float)
    rms = np.asarray(cols["rms_error"], dtype=float)
    for metric, sel in _by_metric(cols):
        ok = sel & np.isfinite(clearance) & np.isfinite(rms)
        ax.scatter(clearance[ok], rms[ok], s=6, alpha=0.4,
                   color=_METRIC_COLOURS.get(metric, "k"),
                   label=_METRIC_NAMES.get(metric, metric or "runs"))
    ax.axvline(0.0, color="k", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel(f"min clearance over the run ({unit})")
    ax.set_ylabel(f"tracking RMS after 0.2 s ({unit})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, markerscale=3)
    ax.set_title(f"{results.manifest.get('name')}: what the clearance costs in tracking")
    return fig


FIGURES = {"clearance_ecdf.png": plot_clearance_ecdf,
           "collision_rate.png": plot_collision_rate,
           "rms_vs_clearance.png": plot_rms_against_clearance}


def _table_rows(results: Results) -> list[dict[str, Any]]:
    out = []
    for by, table in level_tables(results).items():
        for r in table:
            out.append({"by": by, "level": r.label(), "runs": r.runs, "completed": r.n,
                        "failed": r.failed, "collisions": r.collisions, "rate": r.rate,
                        "rate_low": r.low, "rate_high": r.high,
                        **{f"clearance_q{int(q * 100):02d}": v
                           for q, v in zip((0.05, 0.5, 0.95), r.clearance, strict=True)},
                        **{f"rms_q{int(q * 100):02d}": v
                           for q, v in zip((0.05, 0.5, 0.95), r.rms, strict=True)},
                        **{f"wall_q{int(q * 100):02d}": v
                           for q, v in zip((0.05, 0.5, 0.95), r.wall, strict=True)}})
    return out


def write_report(results: Results, folder: str | Path) -> list[Path]:
    """Write ``report.txt``, ``levels.csv`` (the tables) and the figures into ``folder``
    (created if missing; its parent must exist). Returns the files written."""
    from planner.errors import InputError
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
    if results.rows:
        for name, plot in FIGURES.items():
            written.append(save_figure(plot(results), folder / name))
    return written
