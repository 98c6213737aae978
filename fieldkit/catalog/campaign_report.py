"""The campaign report: the field comparison across runs (``fieldkit campaign``) as sections, tables and figures.

Sections, in the day-after order: the answer (the headline difference — the
calibrated counterfactual with ``--counterfactual``, else the one adjusted for
the water — with its interval, verdict and why it is the headline, the other
differences beside it), every
run's trajectory on one chart-oriented map (east right, north up), the
position error over time per controller, the effort after t ≥ 15 s per run
(the paper's Fig. 7), MAE against the disturbance level (why adjusting
matters), the per-run table, and with ``--trend`` each identified parameter
against date with its fitted line. Every number shown is registered under a
key, so ``report.json`` holds exactly what the page says.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from fieldkit.catalog.campaign import PAIRINGS
from fieldkit.report.document import Cell, Figure, Report, ReportBuilder, Section, Table
from fieldkit.report.figures import WIDTH_IN, _chart, _done, _figure
from fieldkit.viz.palette import REFERENCE, run_style

if TYPE_CHECKING:
    from fieldkit.catalog.campaign import CampaignResult, Interval, Trend
    from fieldkit.recording.recording import Recording

__all__ = ["campaign_report", "FIELD_WINDOW_S"]

FIELD_WINDOW_S = 15.0
_LABELS = {"mae_field_m": ("MAE", "m", 4), "effort_field_n": ("effort", "N", 2)}
_UNITS = {"m11": "kg", "m22": "kg", "m33": "kg m²", "d11": "kg/s", "d22": "kg/s", "d33": "kg m²/s"}


def _map_figure(runs: Mapping[str, Recording], controller_of: Mapping[str, str]) -> Figure:
    with _figure(WIDTH_IN, 4.2) as (fig, axes):
        ax = axes[0, 0]
        ref = next((r for r in runs.values() if r.has("reference")), None)
        if ref is not None:
            t = ref.table("reference")
            ax.plot(t["y"], t["x"], color=REFERENCE.color, ls=REFERENCE.dash, lw=REFERENCE.width, zorder=5,
                    label="reference (first run)")
        seen: set[str] = set()
        pts = []
        for run_id, rec in runs.items():
            c = controller_of[run_id]
            st = rec.table("state")
            style = run_style(c)
            ax.plot(st["y"], st["x"], color=style.color, lw=0.8, alpha=0.6, zorder=3,
                    label=None if c in seen else c, gid=f"run-{run_id}")
            seen.add(c)
            pts.append(np.c_[st["y"].to_numpy(float), st["x"].to_numpy(float)])
        allp = np.concatenate(pts) if pts else np.zeros((1, 2))
        allp = allp[np.all(np.isfinite(allp), axis=1)]
        span = max(float(np.ptp(allp[:, 0])) if len(allp) else 1.0, float(np.ptp(allp[:, 1])) if len(allp) else 1.0,
                   1.0)
        _chart(ax, span)
        ax.legend(loc="upper right")
        return _done(fig, "campaign_map.png", "Every run on one map",
                     f"{len(runs)} runs, coloured by controller. Chart orientation: east to the right, north up "
                     "(internal x north, y east, DESIGN §2).")


def _error_figure(runs: Mapping[str, Recording], controller_of: Mapping[str, str]) -> Figure:
    from fieldkit.metrics import position_errors

    with _figure(WIDTH_IN, 3.0) as (fig, axes):
        ax = axes[0, 0]
        curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        for run_id, rec in runs.items():
            if not (rec.has("reference") and rec.has("thrust")):
                continue
            t, ex, ey = position_errors(rec)
            c = controller_of[run_id]
            ax.plot(t, np.hypot(ex, ey), color=run_style(c).color, lw=0.5, alpha=0.25, zorder=2)
            curves.setdefault(c, []).append((t, np.hypot(ex, ey)))
        for c, items in curves.items():  # the mean at each time over the runs that reached it (a truncated run
            grid = np.linspace(0.0, max(float(t[-1]) for t, _ in items), 400)  # ends early)
            stack = np.array([np.where((grid >= t[0]) & (grid <= t[-1]), np.interp(grid, t, e), np.nan)
                              for t, e in items])
            mean = np.nanmean(stack, axis=0)
            ax.plot(grid, mean, color=run_style(c).color, lw=2.0, zorder=4, label=f"{c} (mean of {len(items)})")
        ax.axvline(FIELD_WINDOW_S, color="0.4", ls=":", lw=1.0, label=f"window t ≥ {FIELD_WINDOW_S:g} s")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("position error [m]")
        ax.set_ylim(bottom=0)
        ax.legend(loc="upper right")
        return _done(fig, "campaign_error.png", "Position error over time per controller",
                     "Thin lines: each run; thick: the controller's mean over its runs.")


def _effort_figure(result: CampaignResult) -> Figure:
    runs = sorted((r for r in result.runs if r["effort_field_n"] is not None),
                  key=lambda r: (result.controllers.index(r["controller"]), str(r["start_utc"])))
    with _figure(WIDTH_IN, 3.0) as (fig, axes):
        ax = axes[0, 0]
        x = np.arange(len(runs))
        colors = [run_style(r["controller"]).color for r in runs]
        ax.bar(x, [r["effort_field_n"] for r in runs], color=colors, width=0.8)
        for c in result.controllers:
            idx = [i for i, r in enumerate(runs) if r["controller"] == c]
            if idx:
                mean = float(np.mean([runs[i]["effort_field_n"] for i in idx]))
                ax.hlines(mean, idx[0] - 0.4, idx[-1] + 0.4, color="0.1", lw=1.4, ls="--")
                ax.annotate(f"{c}: mean {mean:.1f} N", (idx[0], mean), xytext=(0, 4), textcoords="offset points",
                            fontsize=8.5)
        ax.set_xticks(x, [r["run_id"][:6] for r in runs], rotation=90, fontsize=7)
        ax.set_xlabel("run [–]")
        ax.set_ylabel("control effort ‖F_CE‖, t ≥ 15 s [N]")
        return _done(fig, "campaign_effort.png", "Control effort after t = 15 s, per run",
                     "The paper's Fig. 7 over a campaign: one bar per run, coloured by controller; dashed: the "
                     "controller's mean.")


def _water_figure(result: CampaignResult) -> Figure:
    with _figure(WIDTH_IN, 3.2) as (fig, axes):
        ax = axes[0, 0]
        for c in result.controllers:
            pts = [(r["disturbance_rms_n"], r["mae_field_m"]) for r in result.runs
                   if r["controller"] == c and r["disturbance_rms_n"] is not None]
            if pts:
                xs, ys = zip(*pts)
                ax.scatter(xs, ys, color=run_style(c).color, s=18, label=c, zorder=3)
        adj = result.adjusted.get("mae_field_m")
        slope = result.level_slope.get("mae_field_m")
        if adj is not None and slope is not None:
            lv = [r["disturbance_rms_n"] for r in result.runs if r["disturbance_rms_n"] is not None]
            grid = np.linspace(min(lv), max(lv), 20)
            a_runs = [r for r in result.runs if r["controller"] == result.controllers[0]
                      and r["disturbance_rms_n"] is not None]
            base = float(np.mean([r["mae_field_m"] - slope * r["disturbance_rms_n"] for r in a_runs])) if a_runs \
                else 0.0
            for c, shift in zip(result.controllers, (0.0, adj.estimate)):
                ax.plot(grid, base + shift + slope * grid, color=run_style(c).color, lw=1.0, ls="--")
        ax.set_xlabel("disturbance level (RMS reconstructed force) [N]")
        ax.set_ylabel("MAE, t ≥ 15 s [m]")
        ax.legend(loc="upper left")
        return _done(fig, "campaign_water.png", "MAE against the water each run met",
                     "Dashed: the regression of the adjustment (parallel lines; their vertical distance is the "
                     "adjusted difference).")


def _trend_figure(trends: Sequence[Trend]) -> Figure:
    n = len(trends)
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    with _figure(WIDTH_IN, 2.2 * rows + 0.4, rows, cols) as (fig, axes):
        for k, tr in enumerate(trends):
            ax = axes[k // cols, k % cols]
            d, v = np.asarray(tr.days), np.asarray(tr.values)
            err = np.vstack([v - np.asarray(tr.lo), np.asarray(tr.hi) - v]) if tr.lo else None
            ax.errorbar(d, v, yerr=err, fmt="o", ms=3.5, color="#0072b2", ecolor="0.5", lw=0.8)
            grid = np.linspace(d.min(), d.max(), 10)
            sig = tr.slope_per_day.excludes_zero
            ax.plot(grid, tr.intercept + tr.slope_per_day.estimate * grid, color="#d55e00" if sig else "0.4",
                    ls="-" if sig else "--", lw=1.2)
            ax.set_title(f"{tr.name}: {tr.slope_per_day.estimate:+.3g}/day" + (" (significant)" if sig else ""))
            ax.set_xlabel("days since the first run [d]")
            ax.set_ylabel(f"{tr.name} [{_UNITS.get(tr.name, '–')}]")
        for k in range(n, rows * cols):
            axes[k // cols, k % cols].set_visible(False)
        return _done(fig, "campaign_trend.png", "Identified parameters over the campaign",
                     "Each identified run with its 95 % interval; the weighted line through them (solid when its "
                     "slope's 95 % interval excludes zero).")


def _interval_cells(b: ReportBuilder, key: str, iv: Interval | None, digits: int) -> list[Cell]:
    if iv is None:
        return [None, None, None, None]
    return [b.num(f"{key}.estimate", iv.estimate, digits, signed=True), b.num(f"{key}.lo", iv.lo, digits, signed=True),
            b.num(f"{key}.hi", iv.hi, digits, signed=True), b.num(f"{key}.n", iv.n)]


def campaign_report(result: CampaignResult, runs: Mapping[str, Recording], source: str,
                    truth: Mapping[str, float] | None = None) -> Report:
    """The report of ``result``; ``runs`` (run id -> recording) feed the map and the error figure."""
    a, bname = result.controllers
    b = ReportBuilder(f"Campaign: {bname} against {a}", "campaign", source)
    b.data.update(result.to_dict())
    rows: list[tuple[Cell, ...]] = []
    for key, (label, unit, digits) in _LABELS.items():
        paired = ((kind, getattr(result, kind)) for kind in PAIRINGS if getattr(result, kind))
        for kind, table in (*paired, ("adjusted", result.adjusted), ("unadjusted", result.unadjusted)):
            name = (PAIRINGS[kind][1] if kind in PAIRINGS else kind) + (" (headline)" if kind == result.headline
                                                                        else "")
            rows.append((f"{label} [{unit}]", name, *_interval_cells(b, f"{kind}.{key}", table.get(key), digits)))
    pairing_note = "".join(f"{name}: {method}; " for kind, (_, name, method) in PAIRINGS.items()
                           if getattr(result, kind))
    answer = Table(f"{bname} − {a}, t ≥ 15 s", ("metric", "difference", "estimate", "95 % lo", "95 % hi", "runs"),
                   tuple(rows), note=pairing_note + "adjusted: " + result.to_dict()["adjustment_method"] + "; unadjusted: "
                   + (result.unadjusted["mae_field_m"].method if "mae_field_m" in result.unadjusted else ""))
    paras: list[tuple[Cell, ...]] = [(result.verdict + ".",), (f"Headline: {result.headline_label}. "
                                                                 f"{result.headline_reason}",)]
    if truth:
        paras.append(("True effect of this synthetic campaign (both controllers on every run's water): MAE ",
                      b.num("truth.mae_m", truth.get("mae_m"), 4, "m", signed=True), " m, effort ",
                      b.num("truth.effort_n", truth.get("effort_n"), 2, "N", signed=True), " N."))
    b.add(Section("Answer", tuple(paras), (answer,), items=tuple((n,) for n in result.notes), role="answer"))
    controller_of = {r["run_id"]: r["controller"] for r in result.runs}
    shown = {k: v for k, v in runs.items() if k in controller_of}
    if shown:
        b.add(Section("Trajectories", figures=(_map_figure(shown, controller_of),), role="trajectories"))
        b.add(Section("Position error", figures=(_error_figure(shown, controller_of),), role="errors"))
    if any(r["effort_field_n"] is not None for r in result.runs):
        b.add(Section("Control effort after t = 15 s", figures=(_effort_figure(result),), role="thrust"))
    b.add(Section("The water", figures=(_water_figure(result),), role="disturbance"))
    per_run = tuple((str(r["run_id"]), str(r["start_utc"] or "–"), str(r["controller"]), str(r["format"] or "–"),
                     b.num(f"runs.{r['run_id']}.mae_field_m", r["mae_field_m"], 4),
                     b.num(f"runs.{r['run_id']}.effort_field_n", r["effort_field_n"], 2),
                     b.num(f"runs.{r['run_id']}.disturbance_rms_n", r["disturbance_rms_n"], 3),
                     b.num(f"runs.{r['run_id']}.current_speed_mps", r["current_speed_mps"], 3))
                    for r in result.runs)
    b.add(Section("Runs", tables=(Table("Every compared run (t ≥ 15 s)", ("run", "start (UTC)", "controller", "format",
                                                                           "MAE [m]", "effort [N]", "disturbance [N]",
                                                                           "current [m/s]"), per_run),),
                  role="study"))
    if result.trends:
        trows = tuple((t.name, b.num(f"trend.{t.name}.slope", t.slope_per_day.estimate, 4, signed=True),
                       b.num(f"trend.{t.name}.lo", t.slope_per_day.lo, 4, signed=True),
                       b.num(f"trend.{t.name}.hi", t.slope_per_day.hi, 4, signed=True),
                       b.num(f"trend.{t.name}.change_pct", t.change_pct, 1, signed=True),
                       b.num(f"trend.{t.name}.n", t.slope_per_day.n)) for t in result.trends)
        b.add(Section("The boat over time", tables=(Table("Trend per parameter", (
            "parameter", "slope [/day]", "95 % lo", "95 % hi", "change over the campaign [%]", "runs"), trows),),
            figures=(_trend_figure(result.trends),), items=tuple((f["detail"],) for f in result.findings),
            role="identification"))
    return b.build()

