"""From a :class:`~fieldkit.recording.recording.Recording` to fit-ready segments.

* The simulation timebase is the state table's own (possibly irregular)
  timebase. The thrust applied over each interval ``[t_k, t_k+1)`` is the
  time average of the zero-order-held thrust log over that interval (computed
  exactly from its running integral): when thrust and state share a clock, as
  in simulated runs, this *is* ``f_k``; when a state sample is missing or the
  thrust is stamped a few ms late, it blends the commands that were active.
  Commanded thrust is clipped to ``±f_max`` before entering the model.
* A run is split where the state timebase has a gap longer than ``max_gap_s``
  or no thrust sample was received for ``max_gap_s``. Samples whose
  ``u, v, r`` contain NaN/Inf stay in the timebase but carry no residual.
* The last ``holdout`` fraction of the usable time is kept for validation; the
  rest is cut into segments of about ``segment_s`` (each contiguous run into
  ``round(span / segment_s)`` equal parts; a run shorter than half a segment
  is dropped). Segments are padded to one length with zero-length steps.
* :func:`smooth_and_differentiate` gives the equation-error regressors:
  Savitzky–Golay smoothing (cubic, ``window_s`` ≈ 1 s) of the velocities, then
  *midpoint* differences ``(v_k+1 - v_k) / h_k`` so that every acceleration
  sample lies inside one zero-order-hold thrust interval (a derivative taken
  at a sample time straddles a thrust step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fieldkit.errors import RecordingError, SysidError
from fieldkit.recording.recording import Recording

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Segments", "Prepared", "prepare", "smooth_and_differentiate", "savgol_smooth", "interval_thrust"]

_VEL = ("u", "v", "r")
_POSE = ("x", "y", "psi")
_THRUST = ("f1", "f2", "f3", "f4")


@dataclass(frozen=True)
class Segments:
    """Padded arrays of ``nseg`` segments of at most ``L`` intervals.

    Attributes:
        t: Sample times ``(nseg, L + 1)`` (padding repeats the last time).
        y: Measured ``u, v, r`` ``(nseg, L + 1, 3)`` (0 where not valid).
        pose: Measured ``x, y, psi`` ``(nseg, L + 1, 3)`` (NaN where missing).
        mask: Valid velocity measurement ``(nseg, L + 1)``.
        F: Thrust applied over each interval ``(nseg, L, 4)``.
        H: Interval lengths ``(nseg, L)``; 0 for padding.
        n: Number of samples of each segment ``(nseg,)``.
        follows: ``follows[s]`` is True when segment ``s`` starts right where
            ``s - 1`` ends (same contiguous run).
    """

    t: np.ndarray
    y: np.ndarray
    pose: np.ndarray
    mask: np.ndarray
    F: np.ndarray
    H: np.ndarray
    n: np.ndarray
    follows: np.ndarray

    @property
    def count(self) -> int:
        return int(self.H.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.H.sum())

    @property
    def samples(self) -> int:
        return int(self.mask.sum())


@dataclass(frozen=True)
class Prepared:
    """Fit and validation segments plus notes on what was dropped."""

    fit: Segments
    holdout: Segments | None
    notes: tuple[str, ...]
    dt_s: float


def interval_thrust(t: np.ndarray, thrust_t: np.ndarray, thrust: np.ndarray, max_gap_s: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Mean zero-order-held thrust over each interval of ``t`` and whether it is known.

    Returns ``(F, ok)`` with ``F`` of shape ``(len(t) - 1, 4)``; ``ok`` is False
    for an interval that starts before the first thrust sample or more than
    ``max_gap_s`` after the last one received.
    """
    # running integral of the ZOH thrust at the thrust sample times
    cum = np.vstack([np.zeros((1, thrust.shape[1])), np.cumsum(thrust[:-1] * np.diff(thrust_t)[:, None], axis=0)])

    def integral(tq: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(thrust_t, tq, side="right") - 1, 0, len(thrust_t) - 1)
        return cum[k] + thrust[k] * np.maximum(tq - thrust_t[k], 0.0)[:, None]

    h = np.diff(t)
    with np.errstate(invalid="ignore", divide="ignore"):
        F = (integral(t[1:]) - integral(t[:-1])) / h[:, None]
    k0 = np.searchsorted(thrust_t, t[:-1], side="right") - 1
    age = t[:-1] - thrust_t[np.maximum(k0, 0)]
    ok = (k0 >= 0) & (age <= max_gap_s) & (h > 0)
    return np.where(ok[:, None], F, 0.0), ok


def _state_arrays(rec: Recording) -> tuple[pd.DataFrame, pd.DataFrame]:
    if not rec.has("state"):
        raise SysidError("the recording has no state samples (x, y, psi, u, v, r); identification needs them")
    state = rec.table("state")
    missing = [c for c in _VEL if c not in state.columns]
    if missing:
        raise SysidError(f"the state table lacks column(s) {', '.join(missing)}; identification needs u, v, r")
    if not rec.has("thrust"):
        raise SysidError("the recording has no thrust: identification needs the commanded thruster forces "
                         "f1..f4 (map the thrust topic in the topic mapping)")
    thrust = rec.table("thrust")
    missing = [c for c in _THRUST if c not in thrust.columns]
    if missing:
        raise SysidError(f"the thrust table lacks column(s) {', '.join(missing)}; identification needs f1..f4")
    return state, thrust


def _clean_times(df: pd.DataFrame, what: str, notes: list[str]) -> tuple[pd.DataFrame, np.ndarray]:
    t = np.asarray(df.index, dtype=float)
    keep = np.isfinite(t)
    keep[1:] &= np.diff(t) > 0  # index is sorted: drop repeated stamps
    if not keep.all():
        notes.append(f"dropped {int((~keep).sum())} {what} sample(s) with repeated or invalid time stamps")
    return df[keep], t[keep]


def prepare(rec: Recording, *, segment_s: float = 20.0, holdout: float = 0.2, max_gap_s: float = 0.5,
            f_max: float = 6.0) -> Prepared:
    """Cut ``rec`` into fit segments and validation windows (see the module docstring)."""
    if not (math.isfinite(segment_s) and segment_s > 0):
        raise SysidError(f"segment length must be a positive number of seconds, got {segment_s}")
    if not (0.0 <= holdout < 0.9):
        raise SysidError(f"holdout must be a fraction in [0, 0.9), got {holdout}")
    try:
        state, thrust = _state_arrays(rec)
    except RecordingError as err:
        raise SysidError(str(err)) from err
    notes: list[str] = []
    state, t = _clean_times(state, "state", notes)
    thrust, tt = _clean_times(thrust, "thrust", notes)
    fvals = thrust[list(_THRUST)].to_numpy(float)
    good_f = np.isfinite(fvals).all(axis=1)
    if not good_f.all():
        notes.append(f"dropped {int((~good_f).sum())} thrust sample(s) with NaN/Inf (the previous command is held)")
        fvals, tt = fvals[good_f], tt[good_f]
    if fvals.shape[0] == 0:
        raise SysidError("the thrust table has no finite samples; identification needs the commanded thrust")
    clipped = np.abs(fvals) > f_max
    if clipped.any():
        notes.append(f"clipped {int(clipped.any(axis=1).sum())} thrust sample(s) to the bound ±{f_max:g} N")
        fvals = np.clip(fvals, -f_max, f_max)
    vel = state[list(_VEL)].to_numpy(float)
    pose = np.column_stack([state[c].to_numpy(float) if c in state.columns else np.full(len(t), np.nan)
                            for c in _POSE])
    valid = np.isfinite(vel).all(axis=1)
    if len(t) < 3 or valid.sum() < 3:
        raise SysidError(f"the recording has only {int(valid.sum())} valid state sample(s); identification needs "
                         f"at least a few segments of {segment_s:g} s")
    if not valid.all():
        notes.append(f"{int((~valid).sum())} of {len(t)} state samples have NaN/Inf in u, v, r: "
                     "they are kept in the timebase (thrust integrated through them) but carry no residual")
    dt = float(np.median(np.diff(t)))
    F, ok = interval_thrust(t, tt, fvals, max_gap_s)
    ok &= np.diff(t) <= max_gap_s
    # contiguous runs of usable intervals, trimmed to valid measurements at both ends
    runs = []
    breaks = np.flatnonzero(~ok)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(t) - 1]])
    for a, b in zip(starts, ends):
        idx = np.flatnonzero(valid[a:b + 1])
        if idx.size >= 2:
            runs.append((a + idx[0], a + idx[-1]))
    if len(breaks):
        notes.append(f"the run was split at {len(breaks)} place(s) where state samples or thrust were missing "
                     f"for more than {max_gap_s:g} s")
    usable = sum(t[b] - t[a] for a, b in runs)
    if usable <= 0:
        raise SysidError("no contiguous stretch of state with thrust was found in the recording")
    # split off the holdout by usable time
    fit_runs, hold_runs = runs, []
    if holdout > 0:
        target, acc, fit_runs = (1.0 - holdout) * usable, 0.0, []
        for a, b in runs:
            span = t[b] - t[a]
            if acc + span <= target:
                fit_runs.append((a, b))
            elif acc >= target:
                hold_runs.append((a, b))
            else:
                cut = int(np.searchsorted(t, t[a] + (target - acc)))
                cut = min(max(cut, a + 1), b)
                fit_runs.append((a, cut - 1))
                hold_runs.append((cut, b))
            acc += span
    fit = _segments(t, vel, pose, valid, F, fit_runs, segment_s, notes, "fit")
    if fit is None:
        raise SysidError(f"the recording is too short: {usable * (1 - holdout):.1f} s of usable data for the fit, "
                         f"but a segment is {segment_s:g} s; record a longer run or lower the segment length")
    hold = _segments(t, vel, pose, valid, F, hold_runs, segment_s, notes, "validation") if hold_runs else None
    return Prepared(fit, hold, tuple(notes), dt)


def _segments(t: np.ndarray, vel: np.ndarray, pose: np.ndarray, valid: np.ndarray, F: np.ndarray,
              runs: list[tuple[int, int]], segment_s: float, notes: list[str], what: str) -> Segments | None:
    pieces: list[tuple[int, int, bool]] = []
    dropped = 0.0
    for a, b in runs:
        span = t[b] - t[a]
        if span < 0.5 * segment_s:
            dropped += span
            continue
        n = max(1, int(round(span / segment_s)))
        edges = [a] + [int(np.searchsorted(t, t[a] + j * span / n)) for j in range(1, n)] + [b + 1]
        for j in range(n):
            if edges[j + 1] - edges[j] >= 2:
                pieces.append((edges[j], edges[j + 1] - 1, j > 0))
    if dropped > 0:
        notes.append(f"{dropped:.1f} s of {what} data in stretches shorter than half a segment were not used")
    if not pieces:
        return None
    L = max(b - a for a, b, _ in pieces)
    nseg = len(pieces)
    T = np.zeros((nseg, L + 1))
    Y = np.zeros((nseg, L + 1, 3))
    P = np.full((nseg, L + 1, 3), np.nan)
    M = np.zeros((nseg, L + 1), bool)
    Fs = np.zeros((nseg, L, 4))
    Hs = np.zeros((nseg, L))
    lengths = np.zeros(nseg, int)
    for s, (a, b, _) in enumerate(pieces):
        m = b - a + 1
        lengths[s] = m
        T[s, :m], T[s, m:] = t[a:b + 1], t[b]
        Y[s, :m] = np.where(valid[a:b + 1, None], vel[a:b + 1], 0.0)
        P[s, :m] = pose[a:b + 1]
        M[s, :m] = valid[a:b + 1]
        Fs[s, :m - 1] = F[a:b]
        Hs[s, :m - 1] = np.diff(t[a:b + 1])
    follows = np.array([f for _, _, f in pieces], bool)
    return Segments(T, Y, P, M, Fs, Hs, lengths, follows)


def savgol_smooth(y: np.ndarray, window: int, order: int) -> np.ndarray:
    """Savitzky–Golay smoothing along axis 1 of ``y`` (odd ``window``; the edges from the polynomial
    fitted to the first/last window, like scipy's ``mode="interp"``)."""
    half = window // 2
    x = np.arange(-half, half + 1, dtype=float)
    V = np.vander(x, order + 1, increasing=True)
    P = np.linalg.pinv(V)  # (order + 1, window): polynomial coefficients from a window of samples
    windows = np.lib.stride_tricks.sliding_window_view(y, window, axis=1)  # (..., n - window + 1, ..., window)
    out = np.empty_like(y)
    out[:, half:y.shape[1] - half] = windows @ P[0]
    head = np.einsum("cw,swk->sck", P, y[:, :window])
    tail = np.einsum("cw,swk->sck", P, y[:, -window:])
    out[:, :half] = np.einsum("ic,sck->sik", V[:half], head)
    out[:, y.shape[1] - half:] = np.einsum("ic,sck->sik", V[half + 1:], tail)
    return out


def smooth_and_differentiate(seg: Segments, window_s: float = 1.0, polyorder: int = 3
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed midpoint velocities, midpoint accelerations and a validity mask.

    Returns ``(nu_mid, nudot_mid, ok)`` of shapes ``(nseg, L, 3)``, ``(nseg, L, 3)``
    and ``(nseg, L)``: for interval ``k`` of a segment, the mean of the smoothed
    velocities at both ends, their difference over ``h_k``, and whether both ends
    were measured. Missing samples are bridged by linear interpolation before
    smoothing (their intervals are then marked not ok).
    """
    filled = seg.y.copy()
    for s in np.flatnonzero(~np.all(seg.mask | (np.arange(seg.mask.shape[1])[None, :] >= seg.n[:, None]), axis=1)):
        m, mk = int(seg.n[s]), seg.mask[s, :int(seg.n[s])]
        if mk.sum() >= 2:
            for c in range(3):
                filled[s, :m, c] = np.interp(seg.t[s, :m], seg.t[s, :m][mk], seg.y[s, :m, c][mk])
    positive = seg.H[seg.H > 0]
    dt = float(np.median(positive)) if positive.size else 1.0
    smooth = np.zeros_like(seg.y)
    for m in np.unique(seg.n):  # segments of one length are filtered together
        rows = np.flatnonzero(seg.n == m)
        win = min(int(round(window_s / dt)) | 1, m if m % 2 else m - 1)
        block = filled[rows, :m]
        smooth[rows, :m] = savgol_smooth(block, win, polyorder) if win > polyorder else block
    h = seg.H
    with np.errstate(invalid="ignore", divide="ignore"):
        nudot = np.diff(smooth, axis=1) / h[..., None]
    nu_mid = 0.5 * (smooth[:, 1:] + smooth[:, :-1])
    ok = (h > 0) & seg.mask[:, 1:] & seg.mask[:, :-1]
    return nu_mid, np.where(ok[..., None], nudot, 0.0), ok
