"""Validation on the held-back part of a run: free simulation against the logged states.

Every validation window (segments of the holdout, ≈ ``segment_s`` long) is
simulated with the full 3-DOF model (the compiled segment simulator of
:mod:`fieldkit.sysid.segment_sim` in pose mode; no current, no disturbance,
no fitted bias: the model alone) from the logged
state at its first valid sample under the logged thrust, and compared with
the log:

* ``nrmse[c]`` = RMS(simulated − logged) / std(logged) for c in u, v, r
  (0 is perfect, 1 is as bad as predicting the mean);
* ``sim_mae_m`` = mean horizontal distance between simulated and logged
  positions.

The same is done with the paper's parameters (the baseline model), so a
user sees whether re-identifying was worth it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fieldkit.model.params import VesselParams
from fieldkit.sysid.prepare import Segments
from fieldkit.sysid.segment_sim import SegmentBatch, SegmentSimulator

__all__ = ["Validation", "simulate_windows", "validate"]

_CHANNELS = ("u", "v", "r")


@dataclass(frozen=True)
class Validation:
    """Validation metrics of the identified and of the baseline (paper) model."""

    nrmse: dict[str, float]
    sim_mae_m: float
    baseline_nrmse: dict[str, float]
    baseline_sim_mae_m: float
    windows: int
    duration_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"nrmse": dict(self.nrmse), "sim_mae_m": self.sim_mae_m,
                "baseline_nrmse": dict(self.baseline_nrmse), "baseline_sim_mae_m": self.baseline_sim_mae_m,
                "windows": self.windows, "duration_s": self.duration_s}


def simulate_windows(seg: Segments, params: VesselParams, gains: Sequence[float] = (1.0, 1.0, 1.0, 1.0)
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Free simulation of every window from its first fully valid sample.

    Returns ``(X, start)``: simulated states ``(nseg, L + 1, 6)`` and the
    start index of each window (-1 when the window has no valid sample).
    """
    valid = seg.mask & np.all(np.isfinite(seg.pose), axis=2)
    has = valid.any(axis=1)
    start = np.where(has, np.argmax(valid, axis=1), -1)
    rows = np.arange(seg.count)
    s0 = np.maximum(start, 0)
    x0 = np.concatenate([np.nan_to_num(seg.pose[rows, s0]), seg.y[rows, s0]], axis=1)
    k = np.arange(seg.H.shape[1])
    H = np.where(k[None, :] >= s0[:, None], seg.H, 0.0)  # hold the start state until the window starts
    p = np.concatenate([params.to_vector()[:8], np.asarray(gains, float)])
    X = SegmentSimulator((), pose=True).run(x0, np.zeros((seg.count, 5)), SegmentBatch(seg.F, H), p)
    return X, start


def _metrics(seg: Segments, X: np.ndarray, start: np.ndarray) -> tuple[dict[str, float], float]:
    k = np.arange(seg.H.shape[1] + 1)
    after = (k[None, :] > start[:, None]) & (start[:, None] >= 0)
    vel_ok = seg.mask & after
    pos_ok = vel_ok & np.all(np.isfinite(seg.pose[..., :2]), axis=2)
    nrmse = {}
    for c, name in enumerate(_CHANNELS):
        meas = seg.y[..., c][vel_ok]
        err = X[..., 3 + c][vel_ok] - meas
        spread = float(np.std(meas)) if meas.size else 0.0
        nrmse[name] = float(np.sqrt(np.mean(err**2)) / spread) if spread > 0 else float("nan")
    dist = np.hypot(X[..., 0] - seg.pose[..., 0], X[..., 1] - seg.pose[..., 1])[pos_ok]
    mae = float(np.mean(dist)) if dist.size else float("nan")
    return nrmse, mae


def validate(seg: Segments, params: VesselParams, gains: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
             baseline: VesselParams | None = None) -> Validation:
    """Validate ``params`` (and the baseline, default: the paper's values) on the windows ``seg``."""
    X, start = simulate_windows(seg, params, gains)
    nrmse, mae = _metrics(seg, X, start)
    Xb, _ = simulate_windows(seg, baseline or VesselParams())
    nrmse_b, mae_b = _metrics(seg, Xb, start)
    return Validation(nrmse=nrmse, sim_mae_m=mae, baseline_nrmse=nrmse_b, baseline_sim_mae_m=mae_b,
                      windows=int(np.sum(start >= 0)), duration_s=seg.duration_s)
