"""The report's figures, all in one style (matplotlib, Agg, no pyplot and no global state).

Each function returns a :class:`~fieldkit.report.model.Figure` (PNG bytes).
Plots use the paper's axes: x [m] to the right, y [m] up.
"""

from __future__ import annotations

import io
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from fieldkit.io.recording import THRUST_COLUMNS, Recording
from fieldkit.report.model import Figure

__all__ = ["STYLE", "trajectory_figure", "error_figure", "thrust_figure", "disturbance_figure", "sweep_figure",
           "params_figure", "validation_figure", "ensemble_figure", "openloop_figure", "tube_offsets"]

#: The one style of every figure.
STYLE: dict[str, Any] = {
    "figure.dpi": 96, "savefig.dpi": 96, "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9,
    "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False, "axes.spines.right": False,
    "legend.fontsize": 8, "legend.frameon": False, "lines.linewidth": 1.2,
}
_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]
_THRUST_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd"]


@contextmanager
def _figure(width: float, height: float, nrows: int = 1, ncols: int = 1, **kw: Any) -> Iterator[tuple[Any, Any]]:
    """A figure and its axes made under :data:`STYLE`; matplotlib's settings are restored on leaving."""
    import matplotlib
    from cycler import cycler
    from matplotlib.figure import Figure as MplFigure

    style = dict(STYLE, **{"axes.prop_cycle": cycler(color=_COLORS)})
    with matplotlib.rc_context(style):  # type: ignore[arg-type]
        fig = MplFigure(figsize=(width, height), layout="constrained")
        yield fig, fig.subplots(nrows, ncols, squeeze=False, **kw)


def _done(fig: Any, name: str, title: str, caption: str = "") -> Figure:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return Figure(name, title, buf.getvalue(), caption)


def tube_offsets(x: np.ndarray, y: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points at ±c along the path's normal: (x−, y−, x+, y+); + is the positive cross-track side."""
    tx, ty = np.gradient(x), np.gradient(y)
    norm = np.hypot(tx, ty)
    norm[norm == 0] = 1.0
    nx, ny = -ty / norm, tx / norm
    return x - c * nx, y - c * ny, x + c * nx, y + c * ny


def trajectory_figure(runs: Mapping[str, Recording], c: float | None = 0.2, name: str = "trajectory.png",
                      title: str = "Trajectory and reference") -> Figure:
    """Every run's path over the reference, with the CBF tube |h| ≤ c shaded."""
    with _figure(7.5, 3.6) as (fig, axes):
        ax = axes[0, 0]
        ref_rec = next((r for r in runs.values() if r.has("reference")), None)
        if ref_rec is not None:
            ref = ref_rec.table("reference")
            rx, ry = ref["x"].to_numpy(float), ref["y"].to_numpy(float)
            ok = np.isfinite(rx) & np.isfinite(ry)
            rx, ry = rx[ok], ry[ok]
            if c and len(rx) > 2:
                x1, y1, x2, y2 = tube_offsets(rx, ry, c)
                ax.fill(np.r_[x1, x2[::-1]], np.r_[y1, y2[::-1]], color="0.85", lw=0, label=f"tube |h| ≤ {c:g} m")
            ax.plot(rx, ry, color="0.2", ls="--", lw=1.0, label="reference")
        for i, (run, rec) in enumerate(runs.items()):
            st = rec.table("state")
            ax.plot(st["x"], st["y"], color=_COLORS[i % len(_COLORS)], label=run)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best", ncols=min(4, len(runs) + 2))
        return _done(fig, name, title, "Internal frame (DESIGN §2)" + (
            "; shaded: the CBF tube around the reference." if c and ref_rec is not None else "."))


def error_figure(runs: Mapping[str, Recording], t_start_s: float = 0.0, name: str = "error.png") -> Figure:
    """Position error |p − p_ref| over time per run; the metrics window starts at the dotted line."""
    from fieldkit.metrics import position_errors

    with _figure(7.5, 2.6) as (fig, axes):
        ax = axes[0, 0]
        sampled = ""
        for i, (run, rec) in enumerate(runs.items()):
            if rec.has("reference"):
                t, ex, ey = position_errors(rec)
                ax.plot(t, np.hypot(ex, ey), color=_COLORS[i % len(_COLORS)], label=run)
                if not sampled and len(t) > 1:
                    sampled = f"{run}: N = {len(t)} samples at {1.0 / float(np.median(np.diff(t))):.3g} Hz."
        if t_start_s > 0:
            ax.axvline(t_start_s, color="0.4", ls=":", lw=1.0, label=f"window t ≥ {t_start_s:g} s")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("position error [m]")
        ax.set_ylim(bottom=0)
        ax.legend(loc="upper right", ncols=min(4, len(runs) + 1))
        return _done(fig, name, "Position error over time", sampled)


def thrust_figure(runs: Mapping[str, Recording], f_max: float = 6.0, name: str = "thrust.png") -> Figure:
    """The four thruster forces of every run (one panel per run), with the bounds ±f_max."""
    with_thrust = {k: r for k, r in runs.items() if r.has("thrust")}
    n = max(1, len(with_thrust))
    with _figure(7.5, 1.6 + 1.3 * n, n, 1, sharex=True) as (fig, axes):
        for ax, (run, rec) in zip(axes[:, 0], with_thrust.items()):
            th = rec.table("thrust")
            for j, col in enumerate(THRUST_COLUMNS):
                ax.plot(th.index, th[col], color=_THRUST_COLORS[j], lw=0.9, label=col)
            for s in (-1, 1):
                ax.axhline(s * f_max, color="0.5", ls="--", lw=0.8)
            ax.set_ylabel("f [N]")
            ax.set_title(run, loc="left")
        axes[0, 0].legend(loc="upper right", ncols=4)
        axes[-1, 0].set_xlabel("t [s]")
        return _done(fig, name, "Thruster forces", "f1 left, f2 right (surge), f3 anterior, f4 rear (sway); "
                     f"dashed: the bounds ±{f_max:g} N.")


def disturbance_figure(table: Any, name: str = "disturbance.png", frame: str = "inertial frame") -> Figure:
    """Disturbance X, Y [N] and N [N·m] over time: reconstructed and, when known, true."""
    with _figure(7.5, 4.6, 3, 1, sharex=True) as (fig, axes):
        t = table.index.to_numpy(float)
        for ax, axis, unit in zip(axes[:, 0], ("X", "Y", "N"), ("N", "N", "N·m")):
            if f"{axis}_true" in table:
                ax.plot(t, table[f"{axis}_true"], color="0.55", lw=1.0, label="true")
            if axis in table:
                ax.plot(t, table[axis], color=_COLORS[0], lw=1.0, label="reconstructed" if f"{axis}_true" in table
                        or "reconstructed" in frame else "logged")
            ax.set_ylabel(f"{axis} [{unit}]")
        axes[0, 0].legend(loc="upper right", ncols=2)
        axes[-1, 0].set_xlabel("t [s]")
        return _done(fig, name, "Disturbance", f"τ_env in the {frame}.")


def sweep_figure(rows: Sequence[Mapping[str, Any]], name: str = "sweep.png") -> Figure:
    """Like the paper's Fig. 5: MAE and effort against the disturbance scale per controller (band: seed range)."""
    import pandas as pd

    df = pd.DataFrame(list(rows))
    with _figure(7.5, 3.0, 1, 2) as (fig, axes):
        for i, (ctrl, g) in enumerate(df.groupby("controller", sort=False)):
            color = _COLORS[i % len(_COLORS)]
            for ax, col in zip(axes[0], ("mae_m", "effort_n")):
                stats = g.groupby("scale")[col].agg(["mean", "min", "max"]).sort_index()
                ax.plot(stats.index, stats["mean"], color=color, marker="o", ms=2.5, label=str(ctrl))
                if g["seed"].nunique() > 1:
                    ax.fill_between(stats.index, stats["min"], stats["max"], color=color, alpha=0.2, lw=0)
        axes[0, 0].set_ylabel("position MAE [m]")
        axes[0, 1].set_ylabel("control effort [N]")
        for ax in axes[0]:
            ax.set_xlabel("disturbance scale")
        axes[0, 0].legend(loc="upper left")
        seeds = int(df["seed"].nunique()) if len(df) else 0
        return _done(fig, name, "MAE and effort against the disturbance scale",
                     f"Mean over {seeds} seed(s) per scale; band: min–max over the seeds.")


def params_figure(names: Sequence[str], values: Sequence[float], ci: Sequence[tuple[float, float]],
                  prior: Sequence[float], name: str = "parameters.png") -> Figure:
    """Each identified parameter relative to the paper's value, with its 95 % interval."""
    with _figure(7.5, 2.8) as (fig, axes):
        ax = axes[0, 0]
        prior_a = np.asarray(prior, float)
        rel = np.asarray(values, float) / prior_a
        lo = np.asarray([c[0] for c in ci], float) / prior_a
        hi = np.asarray([c[1] for c in ci], float) / prior_a
        pos = np.arange(len(names))
        ax.errorbar(pos, rel, yerr=[rel - lo, hi - rel], fmt="o", color=_COLORS[0], capsize=3, label="identified, 95 %")
        ax.axhline(1.0, color="0.3", ls="--", lw=1.0, label="paper / prior")
        ax.set_xticks(pos, list(names))
        ax.set_ylabel("value / paper value")
        ax.legend(loc="best")
        return _done(fig, name, "Identified parameters relative to the paper's")


def validation_figure(t: np.ndarray, logged: np.ndarray, fitted: np.ndarray, prior: np.ndarray,
                      name: str = "validation.png") -> Figure:
    """Free simulation of a held-back window: logged u, v, r against the identified and the prior model."""
    with _figure(7.5, 4.6, 3, 1, sharex=True) as (fig, axes):
        for j, (ax, lab) in enumerate(zip(axes[:, 0], ("u [m/s]", "v [m/s]", "r [rad/s]"))):
            ax.plot(t, logged[:, j], color="0.3", lw=1.0, label="logged")
            ax.plot(t, fitted[:, j], color=_COLORS[0], label="identified model")
            ax.plot(t, prior[:, j], color=_COLORS[1], ls="--", label="paper model")
            ax.set_ylabel(lab)
        axes[0, 0].legend(loc="upper right", ncols=3)
        axes[-1, 0].set_xlabel("t [s]")
        return _done(fig, name, "Validation: free simulation on held-back data",
                     "Simulated from the logged state under the logged thrust; no disturbance model.")


def residual_figure(residuals: Mapping[str, np.ndarray], name: str = "residuals.png") -> Figure:
    """Histograms of the validation residuals (logged − simulated) of u, v, r."""
    with _figure(7.5, 2.4, 1, len(residuals)) as (fig, axes):
        for ax, (lab, r) in zip(axes[0], residuals.items()):
            r = np.asarray(r, float)
            r = r[np.isfinite(r)]
            ax.hist(r, bins=40, color=_COLORS[0], alpha=0.8)
            ax.set_xlabel(lab)
        axes[0, 0].set_ylabel("samples")
        return _done(fig, name, "Validation residuals (logged − identified model)")


def ensemble_figure(df: Any, name: str = "ensemble.png") -> Figure:
    """MAE and effort of every ensemble member per controller (parameter uncertainty)."""
    with _figure(7.5, 2.8, 1, 2) as (fig, axes):
        ctrls = list(dict.fromkeys(df["controller"]))
        for ax, col, lab in zip(axes[0], ("mae_m", "effort_n"), ("position MAE [m]", "control effort [N]")):
            data = [df.loc[df["controller"] == c, col].to_numpy(float) for c in ctrls]
            ax.boxplot(data, tick_labels=ctrls, whis=(2.5, 97.5), showfliers=True)
            ax.set_ylabel(lab)
        return _done(fig, name, "Ensemble over the identified parameters",
                     "Boxes: quartiles; whiskers: the 95 % band of the members.")


def openloop_figure(logged: Any, commands: Mapping[str, Any], name: str = "openloop.png") -> Figure:
    """Open loop: logged thrust against each controller's command at the logged states, per thruster."""
    with _figure(7.5, 5.0, 4, 1, sharex=True) as (fig, axes):
        for ax, col in zip(axes[:, 0], THRUST_COLUMNS):
            ax.plot(logged.index, logged[col], color="0.3", lw=1.0, label="logged")
            for i, (ctrl, th) in enumerate(commands.items()):
                ax.plot(th.index, th[col], color=_COLORS[(i + 1) % len(_COLORS)], lw=0.9, label=ctrl)
            ax.set_ylabel(f"{col} [N]")
        axes[0, 0].legend(loc="upper right", ncols=len(commands) + 1)
        axes[-1, 0].set_xlabel("t [s]")
        return _done(fig, name, "Open loop: commands at the logged states")
