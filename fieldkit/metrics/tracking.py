"""Tracking metrics of the paper (DESIGN §6) and the ones a field engineer asks for next.

The two figures of the paper are kept exactly:

- position MAE  e_MAE = (1/N) Σ_k √((x_k^e)² + (y_k^e)²)  [m];
- control effort ‖F_CE‖ = √(Σ_k (|f1,k| + |f2,k| + |f3,k| + |f4,k|)²)  [N].

The effort grows with √N, so every figure here carries the number of
samples, the rate and the time window it was computed over
(:class:`RunMetrics`). On top come the RMS and largest position error, the
signed cross-track error to the reference path, the time spent outside the
CBF tube |h| > c, the effort of each thruster and the time at the thrust
bound.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.recording.recording import THRUST_COLUMNS, Recording

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["TrackingMetrics", "RunMetrics", "tracking_metrics", "run_metrics", "position_mae", "position_rmse",
           "control_effort", "thruster_effort", "cross_track_error", "position_errors"]


def position_mae(err_x: Any, err_y: Any) -> float:
    """e_MAE = mean of the Euclidean position error [m] (DESIGN §6)."""
    return float(np.mean(np.hypot(err_x, err_y)))


def position_rmse(err_x: Any, err_y: Any) -> float:
    """Root mean square of the Euclidean position error [m]."""
    return float(np.sqrt(np.mean(np.square(err_x) + np.square(err_y))))


def control_effort(thrust: Any) -> float:
    """‖F_CE‖ = sqrt(Σ_k (Σ_i |f_i,k|)²) [N] (DESIGN §6); grows with √N, so report N with it."""
    thrust = np.asarray(thrust, float)
    return float(np.sqrt(np.sum(np.sum(np.abs(thrust), axis=1) ** 2)))


def thruster_effort(thrust: Any) -> tuple[float, ...]:
    """The paper's effort of each thruster on its own, √(Σ_k f_i,k²) [N], one value per column."""
    thrust = np.asarray(thrust, float)
    return tuple(float(v) for v in np.sqrt(np.sum(thrust ** 2, axis=0)))


def cross_track_error(x: Any, y: Any, path_x: Any, path_y: Any) -> np.ndarray:
    """Signed distance of each point (x, y) to the polyline through (path_x, path_y) [m].

    The distance is to the nearest point of the nearest segment (the first of equally near ones). The sign is
    that of the 2-D cross product of the segment's direction and the offset:
    positive on the +y side of a path running along +x (starboard in the
    internal frame), the sign of the CBF residual h = y − sin(x) of the
    paper's sine. A point that is not finite gets an infinite distance (NaN for a NaN).

    Exact, without measuring every point against every segment: a k-d tree of the segments' midpoints
    gives each point the segment of the nearest midpoint, whose distance U bounds the answer; a segment of
    half-length at most H can only be nearer if its midpoint lies within U + H, so those are the only ones
    measured. The distances are the brute-force formula's, term for term.
    """
    from scipy.spatial import cKDTree

    px, py = np.asarray(path_x, float), np.asarray(path_y, float)
    keep = np.isfinite(px) & np.isfinite(py)
    px, py = px[keep], py[keep]
    if px.size < 2:
        raise RecordingError("cross-track error needs a reference path of at least two points")
    step = np.hypot(np.diff(px), np.diff(py)) > 0  # drop repeated points (a held reference)
    idx = np.concatenate([[0], 1 + np.flatnonzero(step)])
    px, py = px[idx], py[idx]
    if px.size < 2:
        px, py = np.append(px, px[0] + 1e-9), np.append(py, py[0])
    seg = _Segments(px[:-1], py[:-1], np.diff(px), np.diff(py))
    x, y = np.asarray(x, float), np.asarray(y, float)
    out = np.empty(x.shape)
    finite = np.isfinite(x) & np.isfinite(y)
    if not finite.all():  # as far from every segment: the first one's formula (inf, or NaN for a NaN)
        dist, sign = seg.distance(x[~finite], y[~finite], np.zeros(int((~finite).sum()), dtype=np.int64))
        out[~finite] = sign * dist
    ok = np.flatnonzero(finite)
    if not ok.size:
        return out
    qx, qy = x[ok], y[ok]
    mids = np.c_[seg.ax + 0.5 * seg.dx, seg.ay + 0.5 * seg.dy]
    tree = cKDTree(mids)
    _, nearest = tree.query(np.c_[qx, qy])
    bound, _ = seg.distance(qx, qy, nearest)
    reach = bound + 0.5 * float(np.sqrt(seg.seg2.max())) + 1e-9 * (1.0 + bound)
    lists = tree.query_ball_point(np.c_[qx, qy], reach)
    counts = np.fromiter((len(c) for c in lists), dtype=np.int64, count=len(lists))
    point = np.repeat(np.arange(ok.size), counts)
    cand = np.fromiter((k for c in lists for k in c), dtype=np.int64, count=int(counts.sum()))
    dist, sign = seg.distance(qx[point], qy[point], cand)
    order = np.lexsort((cand, dist, point))  # by point, then distance, then segment: the first of the nearest
    first = order[np.flatnonzero(np.r_[True, np.diff(point[order]) != 0])]
    out[ok] = sign[first] * dist[first]
    return out


class _Segments:
    """The polyline's segments: start points ``ax, ay``, directions ``dx, dy`` and squared lengths."""

    def __init__(self, ax: np.ndarray, ay: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> None:
        self.ax, self.ay, self.dx, self.dy = ax, ay, dx, dy
        self.seg2 = dx * dx + dy * dy

    def distance(self, x: np.ndarray, y: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance of each point (x, y) to segment ``k`` (one per point), and its side (+1 or -1)."""
        dx, dy = self.dx[k], self.dy[k]
        qx, qy = x - self.ax[k], y - self.ay[k]
        s = np.clip((qx * dx + qy * dy) / self.seg2[k], 0.0, 1.0)
        dist = np.hypot(qx - s * dx, qy - s * dy)
        sign = np.sign(dx * qy - dy * qx)
        return dist, np.where(sign == 0, 1.0, sign)


@dataclass(frozen=True)
class TrackingMetrics:
    """The paper's two figures over a window, with the sample count and rate they depend on."""

    mae_m: float
    effort_n: float
    samples: int
    rate_hz: float
    duration_s: float
    t_start_s: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class RunMetrics:
    """Every tracking figure of one run over one window ``t_start_s <= t <= t_end_s``.

    Attributes:
        mae_m: Position MAE (DESIGN §6).
        effort_n: Control effort ‖F_CE‖ (DESIGN §6).
        rmse_m: RMS position error.
        max_error_m: Largest position error.
        cross_track_mae_m: Mean |signed cross-track error| to the reference path.
        cross_track_max_m: Largest |cross-track error|.
        tube_c_m: Tube half-width c the next two figures use.
        time_outside_tube_s: Time with |cross-track error| > c (samples × 1/rate).
        fraction_outside_tube: The same as a fraction of the window's samples.
        effort_per_thruster_n: √(Σ_k f_i,k²) of f1..f4.
        f_max_n: Thrust bound the saturation figures use.
        saturation_time_s: Time with at least one thruster at the bound.
        saturation_fraction: The same as a fraction of the thrust samples.
        samples: State samples N in the window.
        thrust_samples: Thrust samples in the window (the effort's N).
        rate_hz: Sample rate of the state (1 / median step).
        duration_s: Length of the window covered (N samples of 1/rate).
        t_start_s: Start of the window.
        t_end_s: End of the window (None: the end of the run).
    """

    mae_m: float
    effort_n: float
    rmse_m: float
    max_error_m: float
    cross_track_mae_m: float
    cross_track_max_m: float
    tube_c_m: float
    time_outside_tube_s: float
    fraction_outside_tube: float
    effort_per_thruster_n: tuple[float, float, float, float]
    f_max_n: float
    saturation_time_s: float
    saturation_fraction: float
    samples: int
    thrust_samples: int
    rate_hz: float
    duration_s: float
    t_start_s: float
    t_end_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["effort_per_thruster_n"] = list(self.effort_per_thruster_n)
        return out

    @property
    def window(self) -> str:
        """The window as a user reads it: ``"t ≥ 15 s, N = 851 at 10 Hz"``."""
        end = "" if self.t_end_s is None else f" ≤ {self.t_end_s:g}"
        return f"t ≥ {self.t_start_s:g}{end} s, N = {self.samples} at {self.rate_hz:.3g} Hz"


def _windowed(rec: Recording, t_start_s: float,
              t_end_s: float | None) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    if not rec.has("reference"):
        raise RecordingError("tracking metrics need a reference table (map a reference topic)")
    hi = np.inf if t_end_s is None else t_end_s
    st, ref, th = rec.table("state"), rec.table("reference"), rec.table("thrust")
    st = st[(st.index >= t_start_s) & (st.index <= hi)]
    th = th[(th.index >= t_start_s) & (th.index <= hi)]
    if len(st) < 2:
        raise RecordingError(f"fewer than two state samples in the window t ≥ {t_start_s:g} s")
    return st, ref, th


def position_errors(rec: Recording, t_start_s: float = 0.0,
                    t_end_s: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t_s, ex, ey)``: state minus reference (interpolated to the state times) over the window."""
    st, ref, _ = _windowed(rec, t_start_s, t_end_s)
    t = st.index.to_numpy()
    return t, st["x"].to_numpy() - np.interp(t, ref.index, ref["x"]), st["y"].to_numpy() - np.interp(
        t, ref.index, ref["y"])


def tracking_metrics(rec: Recording, t_start_s: float = 0.0) -> TrackingMetrics:
    """MAE of the state against the reference and effort of the thrust over ``t >= t_start_s``."""
    st, ref, th = _windowed(rec, t_start_s, None)
    rx = np.interp(st.index, ref.index, ref["x"])
    ry = np.interp(st.index, ref.index, ref["y"])
    dt = np.median(np.diff(st.index.to_numpy()))
    return TrackingMetrics(
        mae_m=position_mae(st["x"] - rx, st["y"] - ry),
        effort_n=control_effort(th[list(THRUST_COLUMNS)].to_numpy()),
        samples=len(st), rate_hz=float(1.0 / dt), duration_s=float(st.index[-1] - st.index[0] + dt),
        t_start_s=float(t_start_s))


def run_metrics(rec: Recording, t_start_s: float = 0.0, t_end_s: float | None = None, *, c: float = 0.2,
                f_max: float | None = None) -> RunMetrics:
    """All tracking figures of ``rec`` over ``t_start_s <= t <= t_end_s``.

    Args:
        rec: A recording with state, thrust and reference tables.
        t_start_s: Start of the window (the paper's field numbers use 15 s).
        t_end_s: End of the window; None for the end of the run.
        c: Half-width of the CBF tube [m] (the filter's default 0.2 m).
        f_max: Thrust bound [N]; default the recording's parameters' (6 N for the paper's boat).

    Raises:
        RecordingError: no reference, or fewer than two samples in the window.
    """
    st, ref, th = _windowed(rec, t_start_s, t_end_s)
    t = st.index.to_numpy()
    ex = st["x"].to_numpy() - np.interp(t, ref.index, ref["x"])
    ey = st["y"].to_numpy() - np.interp(t, ref.index, ref["y"])
    err = np.hypot(ex, ey)
    dt = float(np.median(np.diff(t)))
    xte = np.abs(cross_track_error(st["x"], st["y"], ref["x"], ref["y"]))
    f = th[list(THRUST_COLUMNS)].to_numpy(dtype=float)
    if f_max is None:
        f_max = float(dict(rec.meta.get("params") or {}).get("f_max", 6.0))
    saturated = np.any(np.abs(f) >= f_max * (1 - 1e-6), axis=1)
    dt_f = float(np.median(np.diff(th.index.to_numpy()))) if len(th) > 1 else dt
    outside = xte > c
    effort = thruster_effort(f) if len(f) else (0.0, 0.0, 0.0, 0.0)
    return RunMetrics(
        mae_m=float(np.mean(err)), effort_n=control_effort(f), rmse_m=position_rmse(ex, ey),
        max_error_m=float(np.max(err)), cross_track_mae_m=float(np.mean(xte)), cross_track_max_m=float(np.max(xte)),
        tube_c_m=float(c), time_outside_tube_s=float(outside.sum() * dt), fraction_outside_tube=float(outside.mean()),
        effort_per_thruster_n=effort,  # type: ignore[arg-type]
        f_max_n=float(f_max), saturation_time_s=float(saturated.sum() * dt_f),
        saturation_fraction=float(saturated.mean()) if len(f) else 0.0,
        samples=len(st), thrust_samples=len(th), rate_hz=1.0 / dt, duration_s=float(len(st) * dt),
        t_start_s=float(t_start_s), t_end_s=None if t_end_s is None else float(t_end_s))
