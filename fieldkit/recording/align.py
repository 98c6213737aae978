"""One table on a uniform timebase: :meth:`Recording.aligned`.

Signals arrive at their own rates and with their own holes. The aligned
table resamples the state (``x, y, psi, u, v, r``), the thrust (``f1..f4``)
and, when present, the reference (``reference_x ... reference_r``, the names of
:meth:`Recording.to_pandas`) onto
``t = t_start + k / rate_hz``:

* states and references are interpolated linearly; headings are unwrapped
  first and wrapped again after, so a crossing of ±π is not a spin;
* thrusts are commands, held until the next one (zero-order hold);
* nothing is bridged across a hole longer than ``max_gap_s`` or extrapolated
  past a signal's ends: those rows get NaN for that signal and
  ``valid = False``. Samples that are NaN/Inf count as holes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.model.frames import wrap_angle
from fieldkit.recording.arrays import median
from fieldkit.recording.columns import REFERENCE_PREFIX, STATE_COLUMNS, THRUST_COLUMNS
from fieldkit.recording.table import Columns

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["aligned", "align_columns", "resample", "default_max_gap", "median_rate"]

MIN_GAP_S = 0.5
_TIME_EPS_S = 1e-9  # stamps are integer ns: targets within 1 ns of a sample are that sample


def median_rate(t_s: np.ndarray) -> float:
    """1 / the median positive sample interval (0 when undefined)."""
    dt = np.diff(np.asarray(t_s, float))
    dt = dt[dt > 0]
    return float(1.0 / median(dt)) if len(dt) else 0.0


def default_max_gap(t_s: np.ndarray) -> float:
    """The default hole limit of a signal: 3 median sample intervals, at least 0.5 s."""
    rate = median_rate(t_s)
    return max(MIN_GAP_S, 3.0 / rate) if rate > 0 else MIN_GAP_S


class _Plan:
    """Where target times fall among finite, de-duplicated source samples (shared by columns)."""

    def __init__(self, t_src: np.ndarray, keep: np.ndarray, t_new: np.ndarray, max_gap_s: float, method: str) -> None:
        if method not in ("linear", "previous"):
            raise ValueError(f"unknown resampling method {method!r}")
        t = t_src[keep]
        sel = np.flatnonzero(keep)
        if len(t) > 1:
            last = np.r_[np.diff(t) > 0, True]  # of equal stamps keep the last
            t, sel = t[last], sel[last]
        self.t, self.sel, self.method, self.t_new = t, sel, method, t_new
        if len(t) == 0:
            self.ok = np.zeros(len(t_new), dtype=bool)
            return
        i = np.searchsorted(t, t_new + _TIME_EPS_S, side="right") - 1
        inside = i >= 0
        ii = np.clip(i, 0, len(t) - 1)
        if method == "previous":
            self.ok = inside & (t_new - t[ii] <= max_gap_s + _TIME_EPS_S)
            self.ii = ii
        else:
            exact = inside & (np.abs(t_new - t[ii]) <= _TIME_EPS_S)
            nxt = np.clip(ii + 1, 0, len(t) - 1)
            self.ok = exact | (inside & (ii + 1 < len(t)) & (t[nxt] - t[ii] <= max_gap_s + _TIME_EPS_S))

    def apply(self, values: np.ndarray, angle: bool) -> np.ndarray:
        out = np.full(len(self.t_new), np.nan)
        if len(self.t) == 0:
            return out
        v = values[self.sel]
        if angle:
            v = np.unwrap(v)
        ok = self.ok
        if self.method == "previous":
            out[ok] = v[self.ii[ok]]
        else:
            out[ok] = np.interp(self.t_new[ok], self.t, v)
        if angle:
            out[ok] = wrap_angle(out[ok])
        return out


def resample(t_src: np.ndarray, values: np.ndarray, t_new: np.ndarray, max_gap_s: float, *,
             method: str = "linear", angle: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Values of one column at ``t_new`` and a mask of where they are backed by data.

    Args:
        t_src: Sample times (increasing; duplicates keep the last sample).
        values: Samples; non-finite ones are treated as missing.
        t_new: Target times.
        max_gap_s: Holes longer than this are not bridged.
        method: ``"linear"`` or ``"previous"`` (zero-order hold).
        angle: Unwrap before interpolating and wrap after (radians).
    """
    t_src = np.asarray(t_src, float)
    values = np.asarray(values, float)
    t_new = np.asarray(t_new, float)
    plan = _Plan(t_src, np.isfinite(values) & np.isfinite(t_src), t_new, max_gap_s, method)
    return plan.apply(values, angle), plan.ok


def _resample_table(df: Columns, columns: tuple[str, ...], prefix: str, t_new: np.ndarray,
                    max_gap: float | None, method: str) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """``columns`` of ``df`` resampled at ``t_new`` (named ``prefix + column``) and where all of them are valid."""
    t_src = np.asarray(df.t_s, dtype=float)
    gap = default_max_gap(t_src) if max_gap is None else max_gap
    cols, ok_all = {}, np.ones(len(t_new), dtype=bool)
    shared: _Plan | None = None  # columns without NaN/Inf share one plan
    for c in columns:
        if c not in df:
            continue
        values = np.asarray(df.data[c], dtype=float)
        finite = np.isfinite(values)
        if finite.all():
            if shared is None:
                shared = _Plan(t_src, np.isfinite(t_src), t_new, gap, method)
            vals, ok = shared.apply(values, c == "psi"), shared.ok
        else:
            vals, ok = resample(t_src, values, t_new, gap, method=method, angle=(c == "psi"))
        cols[prefix + c] = vals
        ok_all &= ok
    return cols, ok_all


def aligned(tables: Mapping[str, pd.DataFrame], rate_hz: float | None = None,
            max_gap_s: float | None = None) -> pd.DataFrame:
    """:func:`align_columns` of DataFrames, as a DataFrame (index ``t_s``)."""
    return align_columns({r: Columns.from_frame(df) for r, df in tables.items()}, rate_hz, max_gap_s).to_frame()


def align_columns(tables: Mapping[str, Columns], rate_hz: float | None = None,
                  max_gap_s: float | None = None) -> Columns:
    """The state, thrust and reference tables of a recording on one uniform timebase.

    The recording calls this (``Recording.aligned``) with its tables; this
    module never imports the recording type.

    Args:
        tables: A recording's tables by role, with a non-empty ``state`` table.
        rate_hz: Output rate (default: the state's median rate).
        max_gap_s: Longest hole bridged by interpolation or hold (default per
            signal: 3 median sample intervals, at least 0.5 s).

    Returns:
        A table indexed by ``t_s`` (from the first state sample) with
        ``x, y, psi, u, v, r``, ``f1..f4`` when a thrust table exists,
        ``reference_*`` columns when a reference exists, and a boolean ``valid``
        column (every included signal backed by data within the limit).
    """
    def present(role: str) -> bool:
        return role in tables and not tables[role].empty

    if not present("state"):
        raise RecordingError("cannot align a recording without a state table (map an odometry or pose topic)")
    state = tables["state"]
    t_state = np.asarray(state.t_s, dtype=float)
    if rate_hz is None:
        rate_hz = median_rate(t_state)
        if rate_hz <= 0:
            raise RecordingError("cannot infer an output rate from a state table with fewer than 2 samples; "
                                 "give rate_hz")
        rate_hz = float(f"{rate_hz:.6g}")
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise RecordingError(f"rate_hz must be a positive number, got {rate_hz!r}")
    if max_gap_s is not None and not (math.isfinite(max_gap_s) and max_gap_s >= 0):
        raise RecordingError(f"max_gap_s must be a number >= 0, got {max_gap_s!r}")
    start, end = float(t_state[0]), float(t_state[-1])
    n = int(math.floor((end - start) * rate_hz + 1e-6)) + 1
    t_new = start + np.arange(n) / rate_hz
    cols, valid = _resample_table(state, STATE_COLUMNS, "", t_new, max_gap_s, "linear")
    if present("thrust"):
        more, ok = _resample_table(tables["thrust"], THRUST_COLUMNS, "", t_new, max_gap_s, "previous")
        cols.update(more)
        valid &= ok
    if present("reference"):
        more, ok = _resample_table(tables["reference"], STATE_COLUMNS, REFERENCE_PREFIX, t_new, max_gap_s,
                                   "linear")
        cols.update(more)
        valid &= ok
    cols["valid"] = valid
    return Columns(t_new, cols)
