"""The report's figures, all in one style (matplotlib, Agg, no pyplot and no global state).

Each function returns a :class:`~fieldkit.report.document.Figure`: a PNG at
:data:`DPI` (what the page embeds) and a ``render`` that draws the same figure
as SVG or PDF for a paper. Figures are :data:`WIDTH_IN` wide with fonts that
stay legible at a column's width, and every axis carries its unit. Maps are in
chart orientation — east to the right, north up, equal aspect, with a north
arrow and a scale bar — from the internal frame (x north, y east, DESIGN §2).
Every run has the colour and line style of :mod:`fieldkit.viz.palette`, the
same as in the ``.rrd``.
"""

from __future__ import annotations

import io
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from fieldkit.recording.recording import THRUST_COLUMNS, Recording
from fieldkit.report.document import Figure
from fieldkit.viz.palette import REFERENCE, THRUSTER_COLORS, TUBE, run_style

__all__ = ["STYLE", "DPI", "WIDTH_IN", "trajectory_figure", "error_figure", "thrust_figure", "disturbance_figure",
           "sweep_figure", "params_figure", "validation_figure", "ensemble_figure", "openloop_figure",
           "tube_offsets", "disturbance_labels", "member_differences", "check_units"]

#: Resolution of every PNG [dots per inch].
DPI = 200
#: Width of every figure [in]: fonts of 10-11 pt read as ≥ 6 pt when it is shrunk to a 3.5 in column.
WIDTH_IN = 6.0
#: The one style of every figure.
STYLE: dict[str, Any] = {
    "figure.dpi": DPI, "savefig.dpi": DPI, "font.size": 10.5, "axes.titlesize": 10.5, "axes.labelsize": 10.5,
    "xtick.labelsize": 9.5, "ytick.labelsize": 9.5, "axes.grid": True, "grid.alpha": 0.3,
    "axes.spines.top": False, "axes.spines.right": False, "legend.fontsize": 9, "legend.frameon": False,
    "lines.linewidth": 1.4, "svg.hashsalt": "fieldkit", "pdf.fonttype": 42,
}
_SAVE_META = {"png": {"Software": None}, "svg": {"Date": None, "Creator": None},
              "pdf": {"CreationDate": None, "Creator": None, "Producer": None}}


@contextmanager
def _figure(width: float, height: float, nrows: int = 1, ncols: int = 1, **kw: Any) -> Iterator[tuple[Any, Any]]:
    """A figure and its axes made under :data:`STYLE`; matplotlib's settings are restored on leaving."""
    import matplotlib
    from matplotlib.figure import Figure as MplFigure

    with matplotlib.rc_context(STYLE):  # type: ignore[arg-type]
        fig = MplFigure(figsize=(width, height), layout="constrained")
        yield fig, fig.subplots(nrows, ncols, squeeze=False, **kw)


def _save(fig: Any, fmt: str) -> bytes:
    import matplotlib

    buf = io.BytesIO()
    with matplotlib.rc_context(STYLE):  # type: ignore[arg-type]
        fig.savefig(buf, format=fmt, dpi=DPI, metadata=_SAVE_META[fmt])
    return buf.getvalue()


def check_units(fig: Any) -> None:
    """Refuse a figure with an axis label that names no unit (``[m]``, ``[N]``, ``[–]`` for a ratio).

    Raises:
        ValueError: a labelled axis without ``[...]`` (a programming error, caught by the report tests).
    """
    for ax in fig.axes:
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            if label and not ("[" in label and label.rstrip().endswith("]")):
                raise ValueError(f"figure axis {label!r} names no unit: end it with [unit] ([–] for a ratio)")


def _done(fig: Any, name: str, title: str, caption: str = "") -> Figure:
    check_units(fig)
    return Figure(name, title, _save(fig, "png"), caption, render=lambda fmt: _save(fig, fmt))


def _line(ax: Any, x: Any, y: Any, run: str, gid: bool = False, **kw: Any) -> Any:
    """One run's line in its palette style; with ``gid`` the SVG names it ``run-<name>``."""
    st = run_style(run)
    (line,) = ax.plot(x, y, color=st.color, ls=st.dash, lw=st.width, zorder=st.zorder, label=run, **kw)
    if gid:
        line.set_gid(f"run-{run}")
    return line


def _nice_length(span: float) -> float:
    """A round scale-bar length near a fifth of ``span`` (1, 2 or 5 × 10^k)."""
    target = max(span / 5.0, 1e-3)
    k = 10.0 ** np.floor(np.log10(target))
    return float(min((m * k for m in (1.0, 2.0, 5.0, 10.0)), key=lambda v: abs(v - target)))


def _chart(ax: Any, span: float) -> None:
    """Chart orientation: axes east/north [m], equal aspect, a north arrow and a scale bar (about a fifth of
    ``span``, the larger extent of the data: the equal aspect widens the shorter one to it)."""
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar  # type: ignore[import-untyped]

    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.annotate("N", xy=(0.04, 0.97), xytext=(0.04, 0.82), xycoords="axes fraction", ha="center", va="center",
                fontweight="bold", arrowprops={"arrowstyle": "-|>", "color": "0.15", "lw": 1.2})
    bar = _nice_length(span)
    ax.add_artist(AnchoredSizeBar(ax.transData, bar, f"{bar:g} m", loc="lower right", frameon=False,
                                  size_vertical=0, pad=0.4, color="0.15"))


def tube_offsets(x: np.ndarray, y: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points at ±c along the path's normal: (x−, y−, x+, y+); + is the positive cross-track side."""
    tx, ty = np.gradient(x), np.gradient(y)
    norm = np.hypot(tx, ty)
    norm[norm == 0] = 1.0
    nx, ny = -ty / norm, tx / norm
    return x - c * nx, y - c * ny, x + c * nx, y + c * ny


def trajectory_figure(runs: Mapping[str, Recording], c: float | None = 0.2, name: str = "trajectory.png",
                      title: str = "Trajectory and reference") -> Figure:
    """Every run's path over the reference, with the CBF tube |h| ≤ c shaded, as a chart (east right, north up)."""
    ref_rec = next((r for r in runs.values() if r.has("reference")), None)
    pts = [np.c_[r.table("state")["y"].to_numpy(float), r.table("state")["x"].to_numpy(float)] for r in runs.values()]
    allp = np.concatenate(pts) if pts else np.zeros((1, 2))
    allp = allp[np.all(np.isfinite(allp), axis=1)] if np.isfinite(allp).any() else np.zeros((1, 2))
    east_span = max(float(np.ptp(allp[:, 0])), 1.0)
    north_span = max(float(np.ptp(allp[:, 1])), 1.0)
    height = float(np.clip((WIDTH_IN - 1.7) * north_span / east_span + 0.7, 3.0, 6.0))
    with _figure(WIDTH_IN, height) as (fig, axes):
        ax = axes[0, 0]
        if ref_rec is not None:
            ref = ref_rec.table("reference")
            rx, ry = ref["x"].to_numpy(float), ref["y"].to_numpy(float)
            ok = np.isfinite(rx) & np.isfinite(ry)
            rx, ry = rx[ok], ry[ok]
            if c and len(rx) > 2:
                x1, y1, x2, y2 = tube_offsets(rx, ry, c)
                ax.fill(np.r_[y1, y2[::-1]], np.r_[x1, x2[::-1]], color=TUBE, lw=0, zorder=0,
                        label=f"tube |h| ≤ {c:g} m")
            ax.plot(ry, rx, color=REFERENCE.color, ls=REFERENCE.dash, lw=REFERENCE.width, zorder=REFERENCE.zorder,
                    label="reference")
        for run, rec in runs.items():
            st = rec.table("state")
            _line(ax, st["y"], st["x"], run, gid=True)
        _chart(ax, max(east_span, north_span))
        ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5))
        return _done(fig, name, title, "Chart orientation: east to the right, north up (internal x north, y east, "
                     "DESIGN §2)" + ("; shaded: the CBF tube around the reference." if c and ref_rec is not None
                                     else "."))


def error_figure(runs: Mapping[str, Recording], t_start_s: float = 0.0, name: str = "error.png") -> Figure:
    """Position error |p − p_ref| over time per run; the metrics window starts at the dotted line."""
    from fieldkit.metrics import position_errors

    with _figure(WIDTH_IN, 2.8) as (fig, axes):
        ax = axes[0, 0]
        sampled = ""
        for run, rec in runs.items():
            if rec.has("reference"):
                t, ex, ey = position_errors(rec)
                _line(ax, t, np.hypot(ex, ey), run)
                if not sampled and len(t) > 1:
                    sampled = f"{run}: N = {len(t)} samples at {1.0 / float(np.median(np.diff(t))):.3g} Hz."
        if t_start_s > 0:
            ax.axvline(t_start_s, color="0.4", ls=":", lw=1.0, label=f"window t ≥ {t_start_s:g} s")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("position error [m]")
        ax.set_ylim(bottom=0)
        ax.legend(loc="upper right", ncols=min(3, len(runs) + 1))
        return _done(fig, name, "Position error over time", sampled)


def thrust_figure(runs: Mapping[str, Recording], f_max: float = 6.0, name: str = "thrust.png") -> Figure:
    """The four thruster forces of every run (one panel per run), with the bounds ±f_max."""
    with_thrust = {k: r for k, r in runs.items() if r.has("thrust")}
    n = max(1, len(with_thrust))
    with _figure(WIDTH_IN, 1.3 + 1.4 * n, n, 1, sharex=True) as (fig, axes):
        for ax, (run, rec) in zip(axes[:, 0], with_thrust.items()):
            th = rec.table("thrust")
            for j, col in enumerate(THRUST_COLUMNS):
                ax.plot(th.index, th[col], color=THRUSTER_COLORS[j], lw=0.9, label=col)
            for s in (-1, 1):
                ax.axhline(s * f_max, color="0.5", ls="--", lw=0.8)
            ax.set_ylabel("f [N]")
            ax.set_title(f"{run} (body frame, along each thruster)", loc="left", color=run_style(run).color)
        axes[0, 0].legend(loc="upper right", ncols=4)
        axes[-1, 0].set_xlabel("t [s]")
        return _done(fig, name, "Thruster forces", "Body frame: f1 left, f2 right (surge), f3 anterior, f4 rear "
                     f"(sway); dashed: the bounds ±{f_max:g} N.")


def disturbance_labels(frame: str) -> tuple[str, str, str]:
    """Axis labels of X, Y, N in ``frame``: surge/sway in the body frame, north/east in the inertial one."""
    if "body" in frame:
        return "X surge [N]", "Y sway [N]", "N yaw [N·m]"
    return "X north [N]", "Y east [N]", "N yaw [N·m]"


def disturbance_figure(table: Any, name: str = "disturbance.png", frame: str = "inertial frame") -> Figure:
    """Disturbance X, Y [N] and N [N·m] over time: reconstructed and, when known, true; the frame is named."""
    with _figure(WIDTH_IN, 4.6, 3, 1, sharex=True) as (fig, axes):
        t = table.index.to_numpy(float)
        for ax, axis, label in zip(axes[:, 0], ("X", "Y", "N"), disturbance_labels(frame)):
            if f"{axis}_true" in table:
                ax.plot(t, table[f"{axis}_true"], color="0.55", lw=1.0, label="true")
            if axis in table:
                ax.plot(t, table[axis], color="#0072b2", lw=1.0, label="reconstructed" if f"{axis}_true" in table
                        or "reconstructed" in frame else "logged")
            ax.set_ylabel(label)
        axes[0, 0].set_title(f"τ_env, {frame}", loc="left")
        axes[0, 0].legend(loc="upper right", ncols=2)
        axes[-1, 0].set_xlabel("t [s]")
        return _done(fig, name, "Disturbance", f"τ_env in the {frame}; all three panels in that one frame.")


def sweep_figure(rows: Sequence[Mapping[str, Any]], name: str = "sweep.png") -> Figure:
    """Like the paper's Fig. 5: MAE and effort against the disturbance scale per controller (band: seed range)."""
    import pandas as pd

    df = pd.DataFrame(list(rows))
    with _figure(WIDTH_IN, 3.0, 1, 2) as (fig, axes):
        for ctrl, g in df.groupby("controller", sort=False):
            color = run_style(str(ctrl)).color
            for ax, col in zip(axes[0], ("mae_m", "effort_n")):
                stats = g.groupby("scale")[col].agg(["mean", "min", "max"]).sort_index()
                _line(ax, stats.index, stats["mean"], str(ctrl), marker="o", ms=3)
                if g["seed"].nunique() > 1:
                    ax.fill_between(stats.index, stats["min"], stats["max"], color=color, alpha=0.2, lw=0)
        axes[0, 0].set_ylabel("position MAE [m]")
        axes[0, 1].set_ylabel("control effort [N]")
        for ax in axes[0]:
            ax.set_xlabel("disturbance scale [–]")
        axes[0, 0].legend(loc="upper left")
        seeds = int(df["seed"].nunique()) if len(df) else 0
        return _done(fig, name, "MAE and effort against the disturbance scale",
                     f"Mean over {seeds} seed(s) per scale; band: min–max over the seeds.")


def params_figure(names: Sequence[str], values: Sequence[float], ci: Sequence[tuple[float, float]],
                  prior: Sequence[float], name: str = "parameters.png") -> Figure:
    """Each identified parameter relative to the paper's value, with its 95 % interval."""
    with _figure(WIDTH_IN, 2.8) as (fig, axes):
        ax = axes[0, 0]
        prior_a = np.asarray(prior, float)
        rel = np.asarray(values, float) / prior_a
        lo = np.asarray([c[0] for c in ci], float) / prior_a
        hi = np.asarray([c[1] for c in ci], float) / prior_a
        pos = np.arange(len(names))
        ax.errorbar(pos, rel, yerr=[rel - lo, hi - rel], fmt="o", color="#0072b2", capsize=3,
                    label="identified, 95 %")
        ax.axhline(1.0, color="0.3", ls="--", lw=1.0, label="paper / prior")
        ax.set_xticks(pos, list(names))
        ax.set_ylabel("value / paper value [–]")
        ax.legend(loc="best")
        return _done(fig, name, "Identified parameters relative to the paper's")


def validation_figure(t: np.ndarray, logged: np.ndarray, fitted: np.ndarray, prior: np.ndarray,
                      name: str = "validation.png") -> Figure:
    """Free simulation of a held-back window: logged u, v, r against the identified and the prior model."""
    with _figure(WIDTH_IN, 4.6, 3, 1, sharex=True) as (fig, axes):
        for j, (ax, lab) in enumerate(zip(axes[:, 0], ("u surge [m/s]", "v sway [m/s]", "r yaw [rad/s]"))):
            ax.plot(t, logged[:, j], color="#000000", lw=1.6, label="logged")
            ax.plot(t, fitted[:, j], color="#0072b2", label="identified model")
            ax.plot(t, prior[:, j], color="#d55e00", ls="--", label="paper model")
            ax.set_ylabel(lab)
        axes[0, 0].set_title("body frame", loc="left")
        axes[0, 0].legend(loc="upper right", ncols=3)
        axes[-1, 0].set_xlabel("t [s]")
        return _done(fig, name, "Validation: free simulation on held-back data",
                     "Body-frame velocities simulated from the logged state under the logged thrust; no "
                     "disturbance model.")


def residual_figure(residuals: Mapping[str, np.ndarray], name: str = "residuals.png") -> Figure:
    """Histograms of the validation residuals (logged − simulated) of u, v, r."""
    with _figure(WIDTH_IN, 2.4, 1, len(residuals)) as (fig, axes):
        for ax, (lab, r) in zip(axes[0], residuals.items()):
            r = np.asarray(r, float)
            r = r[np.isfinite(r)]
            ax.hist(r, bins=40, color="#0072b2", alpha=0.8)
            ax.set_xlabel(lab)
        axes[0, 0].set_ylabel("samples [–]")
        return _done(fig, name, "Validation residuals (logged − identified model)")


def member_differences(df: Any, baseline: str) -> dict[str, Any]:
    """Per controller, the % change of MAE and effort against ``baseline`` within each ensemble member.

    Members with failed solves are left out, as the replay leaves them out of its bands. Returns
    ``{controller: DataFrame(member → mae_pct, effort_pct)}``.
    """
    if "failed_solves" in df:
        failed = set(df.loc[df["failed_solves"] > 0, "member"])
        df = df[~df["member"].isin(failed)]
    base = df[df["controller"] == baseline].set_index("member")
    out = {}
    for ctrl in dict.fromkeys(df["controller"]):
        if ctrl in (baseline, "logged"):
            continue
        sub = df[df["controller"] == ctrl].set_index("member")
        out[str(ctrl)] = ((sub[["mae_m", "effort_n"]] - base[["mae_m", "effort_n"]]) / base[["mae_m", "effort_n"]]
                          * 100.0).dropna().rename(columns={"mae_m": "mae_pct", "effort_n": "effort_pct"})
    return out


def ensemble_figure(df: Any, name: str = "ensemble.png", baseline: str = "closure",
                    differences: Mapping[str, Mapping[str, Any]] | None = None) -> Figure:
    """The distribution of each counterfactual's difference over the ensemble members, with its 95 % band.

    One row per controller: every member's MAE (left) and effort (right) change against the closure replay
    in the same member (dots), the 95 % band (shaded, the replay's own when ``differences`` holds it), the
    median (bar) and the point estimate of the nominal parameters (diamond).
    """
    diffs = member_differences(df, baseline)
    ctrls = list(diffs)
    with _figure(WIDTH_IN, 1.8 + 0.7 * max(1, len(ctrls)), 1, 2, sharey=True) as (fig, axes):
        for ax, col, lab in zip(axes[0], ("mae_pct", "effort_pct"), ("MAE", "effort")):
            ax.axvline(0.0, color="0.3", lw=0.9)
            for i, ctrl in enumerate(ctrls):
                v = diffs[ctrl][col].to_numpy(float)
                color = run_style(ctrl).color
                d = dict((differences or {}).get(ctrl) or {})
                band = (d.get("band95") or {}).get(col) if isinstance(d.get("band95"), Mapping) else None
                lo, hi = (float(band[0]), float(band[1])) if band else (
                    (float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))) if len(v) else (np.nan, np.nan))
                how = f" ({d['band_method']})" if d.get("band_method") else ""
                ax.fill_betweenx([i - 0.3, i + 0.3], lo, hi, color=color, alpha=0.18, lw=0,
                                 label=f"95 % band{how}" if i == 0 else None)
                offsets = (np.arange(len(v)) % 5 - 2) * 0.06
                ax.plot(v, i + offsets, "o", ms=3.5, color=color, alpha=0.85, label="members" if i == 0 else None)
                if len(v):
                    ax.plot([np.median(v)] * 2, [i - 0.3, i + 0.3], color=color, lw=2.0,
                            label="median" if i == 0 else None)
                if d.get(col) is not None:
                    ax.plot([float(d[col])], [i], "D", ms=6, mfc="white", mec=color,
                            label="nominal parameters" if i == 0 else None)
            ax.set_xlabel(f"{lab} vs closure replay [%]")
            ax.grid(axis="y", visible=False)
        axes[0, 0].set_yticks(range(len(ctrls)), ctrls)
        axes[0, 0].set_ylim(-0.6, len(ctrls) - 0.4)
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncols=2)
        n = int(df["member"].nunique()) if len(df) else 0
        return _done(fig, name, "Counterfactual differences over the parameter ensemble",
                     f"{n} parameter sets drawn from the identification's covariance; each dot is one member's "
                     "change against the closure replay with the same parameters.")


def openloop_figure(logged: Any, commands: Mapping[str, Any], name: str = "openloop.png") -> Figure:
    """Open loop: logged thrust against each controller's command at the logged states, per thruster."""
    with _figure(WIDTH_IN, 5.2, 4, 1, sharex=True) as (fig, axes):
        for ax, col in zip(axes[:, 0], THRUST_COLUMNS):
            _line(ax, logged.index, logged[col], "logged")
            for ctrl, th in commands.items():
                _line(ax, th.index, th[col], ctrl)
            ax.set_ylabel(f"{col} [N]")
        axes[0, 0].set_title("thruster forces, body frame", loc="left")
        axes[0, 0].legend(loc="upper right", ncols=len(commands) + 1)
        axes[-1, 0].set_xlabel("t [s]")
        return _done(fig, name, "Open loop: commands at the logged states")
