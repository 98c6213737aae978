"""Tracking metrics of the paper (DESIGN §6): position MAE and control effort."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io.recording import Recording

__all__ = ["TrackingMetrics", "tracking_metrics", "position_mae", "control_effort"]


def position_mae(err_x, err_y) -> float:
    """e_MAE = mean of the Euclidean position error [m]."""
    return float(np.mean(np.hypot(err_x, err_y)))


def control_effort(thrust) -> float:
    """‖F_CE‖ = sqrt(Σ_k (Σ_i |f_i,k|)²) [N]; grows with √N, so report N with it."""
    thrust = np.asarray(thrust, float)
    return float(np.sqrt(np.sum(np.sum(np.abs(thrust), axis=1) ** 2)))


@dataclass(frozen=True)
class TrackingMetrics:
    mae_m: float
    effort_n: float
    samples: int
    rate_hz: float
    duration_s: float
    t_start_s: float

    def to_dict(self) -> dict:
        return asdict(self)


def tracking_metrics(rec: Recording, t_start_s: float = 0.0) -> TrackingMetrics:
    """MAE of the state against the reference and effort of the thrust over ``t >= t_start_s``."""
    if not rec.has("reference"):
        raise RecordingError("tracking metrics need a reference table (map a reference topic)")
    st, ref, th = rec.table("state"), rec.table("reference"), rec.table("thrust")
    st = st[st.index >= t_start_s]
    th = th[th.index >= t_start_s]
    if len(st) < 2:
        raise RecordingError(f"fewer than two state samples after t = {t_start_s} s")
    rx = np.interp(st.index, ref.index, ref["x"])
    ry = np.interp(st.index, ref.index, ref["y"])
    dt = np.median(np.diff(st.index.to_numpy()))
    return TrackingMetrics(
        mae_m=position_mae(st["x"] - rx, st["y"] - ry),
        effort_n=control_effort(th[["f1", "f2", "f3", "f4"]].to_numpy()),
        samples=len(st), rate_hz=float(1.0 / dt), duration_s=float(st.index[-1] - st.index[0] + dt),
        t_start_s=float(t_start_s))
