"""How far a replay can be trusted: the closure error against the best estimate of the truth, and verdicts.

**Closure error.** Replaying the controller that ran must reproduce the run.
The log itself is noisy, so the closure error is measured against the best
estimate of the true trajectory — the logged positions smoothed by a
zero-phase local cubic fit (Savitzky–Golay, :data:`SMOOTH_S`
wide), which removes the odometry's white jitter but not its slow drift —
and the log's own **noise floor** is reported beside it: the position MAE of
the log against that estimate, the error a perfect replay would still show
against the raw log. Both honour the metrics window (``t_start_s``).

**Verdict.** Every difference between controllers gets one:

- *not trustworthy*: a diagnostic is outside its stated limit — the closure
  error above :data:`CLOSURE_LIMIT_M`, the closure error more than
  :data:`CLOSURE_RATIO_MAX` times the one the calibration twins show (the
  model is worse than the band assumes), failed solves in a run compared;
- *resolved*: its 95 % band excludes 0;
- *not resolved*: otherwise, or when there is no band to decide with.

The band is the twin-calibrated one (:mod:`fieldkit.replay.calibrate`) when
the replay was calibrated, else the parameter ensemble's.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.metrics import position_mae
from fieldkit.recording.recording import Recording

__all__ = ["best_trajectory", "closure_errors", "with_verdicts", "verdict", "CLOSURE_LIMIT_M",
           "CLOSURE_RATIO_MAX", "SMOOTH_S", "VERDICTS"]

#: Closure error [m] above which a replay's differences are not trustworthy.
CLOSURE_LIMIT_M = 0.05
#: Largest ratio of the trial's closure error to the calibration twins' median closure error.
CLOSURE_RATIO_MAX = 3.0
#: Width of the smoothing window of the best trajectory estimate [s].
SMOOTH_S = 2.0
VERDICTS: tuple[str, ...] = ("resolved", "not resolved", "not trustworthy")


def best_trajectory(logged: pd.DataFrame) -> pd.DataFrame:
    """The logged ``x, y`` smoothed (zero-phase cubic Savitzky–Golay over :data:`SMOOTH_S`): the truth's estimate."""
    from fieldkit.replay.filters import savgol_filter

    t = logged.index.to_numpy(float)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    w = max(5, int(round(SMOOTH_S / dt)) | 1)
    xy = logged[["x", "y"]].to_numpy(float)
    if len(xy) < w:
        return logged[["x", "y"]].copy()
    return pd.DataFrame(savgol_filter(xy, w, 3, axis=0, mode="interp"), index=logged.index, columns=["x", "y"])


def _mae_against(run: Recording | pd.DataFrame, target: pd.DataFrame, t_start_s: float) -> float:
    st = run.table("state") if isinstance(run, Recording) else run
    st = st[st.index >= t_start_s]
    t = st.index.to_numpy(float)
    if not len(t):
        return float("nan")
    tx = np.interp(t, target.index.to_numpy(float), target["x"].to_numpy(float))
    ty = np.interp(t, target.index.to_numpy(float), target["y"].to_numpy(float))
    return position_mae(st["x"].to_numpy(float) - tx, st["y"].to_numpy(float) - ty)


def closure_errors(closure: Recording, logged: pd.DataFrame, t_start_s: float) -> dict[str, float]:
    """``closure_error_m`` (vs the best estimate), ``closure_error_vs_log_m`` and ``noise_floor_m`` [m]."""
    best = best_trajectory(logged)
    return {"closure_error_m": _mae_against(closure, best, t_start_s),
            "closure_error_vs_log_m": _mae_against(closure, logged, t_start_s),
            "noise_floor_m": _mae_against(logged, best, t_start_s)}


def verdict(band: Any, trustworthy: bool) -> str:
    """*not trustworthy*, *resolved* (the band excludes 0) or *not resolved* (or no band)."""
    if not trustworthy:
        return "not trustworthy"
    if band is None or not all(np.isfinite(band)):
        return "not resolved"
    lo, hi = float(band[0]), float(band[1])
    return "resolved" if lo > 0 or hi < 0 else "not resolved"


def with_verdicts(result: Any, calibration: Any, closure_limit_m: float | None = None) -> Any:
    """``result`` (a ReplayResult) with the trust block, the calibrated bands and a verdict per difference."""
    limit = CLOSURE_LIMIT_M if closure_limit_m is None else float(closure_limit_m)
    info = dict(result.info)
    closure = {k: info.get(k) for k in ("closure_error_m", "closure_error_vs_log_m", "noise_floor_m")}
    reasons: list[str] = []
    c = closure["closure_error_m"]
    if c is None or not np.isfinite(c):
        reasons.append("no closure error could be measured")
    elif c > limit:
        reasons.append(f"the closure error {100 * c:.1f} cm exceeds the limit {100 * limit:.1f} cm: the model or the "
                       "reconstructed water does not reproduce the run")
    if calibration is not None:
        info["calibration"] = calibration.to_dict()
        ratio = calibration.closure_ratio
        if c is not None and np.isfinite(ratio) and ratio > CLOSURE_RATIO_MAX:
            reasons.append(f"the closure error is {ratio:.1f} times the calibration twins' (limit "
                           f"{CLOSURE_RATIO_MAX:g}): the model is worse than the band assumes")
    failed = {k: v for k, v in (info.get("solver_failures") or {}).items() if v}
    if failed:
        reasons.append("failed solves in " + ", ".join(f"{k} ({v})" for k, v in failed.items()))
    trustworthy = not reasons
    info["trust"] = {**closure, "closure_limit_m": limit, "trustworthy": trustworthy, "reasons": reasons}
    differences: dict[str, dict[str, Any]] = {}
    for name, d in result.differences.items():
        d = dict(d)
        if d.get("band95"):
            d["band95_parameters"] = d["band95"]
        cal = calibration.differences.get(name) if calibration is not None else None
        if cal is not None:
            d["median"] = {"mae_pct": cal["mae_pct"]["median"], "effort_pct": cal["effort_pct"]["median"]}
            d["band95"] = {"mae_pct": cal["mae_pct"]["band95"], "effort_pct": cal["effort_pct"]["band95"]}
            d["band_method"] = "twin calibration"
        elif d.get("band95"):
            d["band_method"] = "parameter ensemble only"
        band = d["band95"]["mae_pct"] if d.get("band95") else None
        band_e = d["band95"]["effort_pct"] if d.get("band95") else None
        d["verdict"] = verdict(band, trustworthy)
        d["verdict_effort"] = verdict(band_e, trustworthy)
        d["verdict_reason"] = _reason(d["verdict"], band, reasons)
        differences[name] = d
    return dataclasses.replace(result, differences=differences, info=info,
                               closure_error_m=closure["closure_error_m"])


def _reason(v: str, band: Any, reasons: list[str]) -> str:
    if v == "not trustworthy":
        return "; ".join(reasons)
    if band is None:
        return "no band: replay with --calibrate K (twin calibration) or --ensemble N to decide"
    lo, hi = band
    if v == "resolved":
        return f"the 95 % band {lo:+.1f} to {hi:+.1f} % excludes 0"
    return f"the 95 % band {lo:+.1f} to {hi:+.1f} % includes 0: the data cannot tell the controllers apart"
