"""The paper's metrics (DESIGN §6) pinned by hand-computed cases.

Every expected number below is worked out in the comment next to it, never
produced by fieldkit: a position MAE (not an RMSE, not a squared error), the
control effort ‖F_CE‖ = sqrt(Σ_k (Σ_i |f_i,k|)²), and the evaluation window
``t >= t_start`` applied to both the error and the effort.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fieldkit.errors import FieldkitError
from fieldkit.metrics import control_effort, position_mae, tracking_metrics
from fieldkit.recording.recording import Recording


def test_position_mae_is_the_mean_euclidean_error():
    # errors (3, 4), (0, 0), (6, 8), (-1, 0): distances 5, 0, 10, 1 -> mean 16 / 4 = 4
    # (an RMSE would be sqrt((25 + 0 + 100 + 1) / 4) = 5.61; a per-axis MAE (4 + 12) / 4 / ... differs too)
    assert position_mae([3.0, 0.0, 6.0, -1.0], [4.0, 0.0, 8.0, 0.0]) == pytest.approx(4.0, abs=1e-12)


def test_position_mae_of_one_axis_error():
    # a constant 0.5 m cross-track error and a 0.1 m along-track error: hypot = sqrt(0.26) at every sample
    assert position_mae(np.full(7, 0.1), np.full(7, -0.5)) == pytest.approx(math.sqrt(0.26), abs=1e-12)


def test_control_effort_is_the_norm_of_the_per_step_absolute_sums():
    thrust = np.array([[1.0, -1.0, 0.0, 0.0],    # Σ|f| = 2
                       [0.0, 0.0, 3.0, -1.0],    # 4
                       [-0.5, 0.5, 0.5, -0.5]])  # 2
    # sqrt(2² + 4² + 2²) = sqrt(24); summing signed forces would give sqrt(0 + 4 + 0) = 2
    assert control_effort(thrust) == pytest.approx(math.sqrt(24.0), abs=1e-12)


def _recording(t_err_start: float = 3.0) -> Recording:
    """A 10 Hz run 0..6 s on the reference y = 0, x = 0.2 t.

    Before ``t_err_start`` the boat is 2 m off the path and pushes 6 N on
    every thruster; from then on it is 0.3 m to the side and 0.4 m behind
    (error 0.5 m) and commands (1, 1, -0.5, 0.5) N (Σ|f| = 3 N).
    """
    t = np.round(np.arange(61) * 0.1, 10)
    late = t >= t_err_start - 1e-9
    ref = pd.DataFrame({"x": 0.2 * t, "y": 0.0 * t, "psi": 0.0 * t, "u": 0.2 + 0 * t, "v": 0 * t, "r": 0 * t},
                       index=t)
    state = ref.copy()
    state["x"] = np.where(late, 0.2 * t - 0.4, 0.2 * t)
    state["y"] = np.where(late, 0.3, 2.0)
    thrust = pd.DataFrame(np.where(late[:, None], [1.0, 1.0, -0.5, 0.5], [6.0, 6.0, 6.0, 6.0]),
                          index=t, columns=["f1", "f2", "f3", "f4"])
    return Recording({"state": state, "thrust": thrust, "reference": ref})


def test_tracking_metrics_use_only_the_window_after_t_start():
    m = tracking_metrics(_recording(), t_start_s=3.0)
    # samples t = 3.0 .. 6.0 at 10 Hz: 31 (t_start included)
    assert m.samples == 31
    # every sample in the window is 0.5 m off: MAE = 0.5 (the 2 m before t = 3 s must not count)
    assert m.mae_m == pytest.approx(0.5, abs=1e-9)
    # effort over the window only: sqrt(31 · 3²) = 3 sqrt(31); with the 6 N · 4 rows before it would be ~ 240 N
    assert m.effort_n == pytest.approx(3.0 * math.sqrt(31.0), rel=1e-12)
    assert m.t_start_s == 3.0
    assert m.rate_hz == pytest.approx(10.0)
    # duration counts the window's samples times the period: 31 · 0.1 s
    assert m.duration_s == pytest.approx(3.1)


def test_tracking_metrics_whole_run_from_zero():
    m = tracking_metrics(_recording(), t_start_s=0.0)
    # 30 samples at hypot(0, 2) = 2 m, 31 at 0.5 m: (60 + 15.5) / 61
    assert m.mae_m == pytest.approx(75.5 / 61.0, abs=1e-9)
    # 30 rows with Σ|f| = 24 N, 31 with 3 N: sqrt(30 · 576 + 31 · 9)
    assert m.effort_n == pytest.approx(math.sqrt(30 * 576 + 31 * 9), rel=1e-12)
    assert m.samples == 61


def test_tracking_metrics_interpolate_a_slower_reference():
    # reference at 2 Hz on x = 0.2 t, y = 0; state at 10 Hz exactly on it except y = 0.1: the interpolated
    # reference is exact (linear), so the MAE is exactly 0.1 -- a nearest-sample reference would add up to 0.05 m
    t = np.round(np.arange(41) * 0.1, 10)
    tr = np.arange(9) * 0.5
    ref = pd.DataFrame({c: 0.0 * tr for c in ("psi", "u", "v", "r")} | {"x": 0.2 * tr, "y": 0.0 * tr}, index=tr)
    state = pd.DataFrame({"x": 0.2 * t, "y": 0.1 + 0 * t, "psi": 0 * t, "u": 0 * t, "v": 0 * t, "r": 0 * t}, index=t)
    thrust = pd.DataFrame(np.zeros((41, 4)), index=t, columns=["f1", "f2", "f3", "f4"])
    m = tracking_metrics(Recording({"state": state, "thrust": thrust, "reference": ref}))
    assert m.mae_m == pytest.approx(0.1, abs=1e-12)
    assert m.effort_n == 0.0


def test_tracking_metrics_refuse_what_they_cannot_measure():
    rec = _recording()
    with pytest.raises(FieldkitError, match="reference"):
        tracking_metrics(Recording({"state": rec.state, "thrust": rec.thrust}))
    with pytest.raises(FieldkitError, match="fewer than two state samples"):
        tracking_metrics(rec, t_start_s=6.0)


def test_tracking_metrics_error_on_both_axes_and_two_samples():
    # reference on y = 1 + 0.1 t; the boat 0.3 m behind in x and 0.4 m above in y: error 0.5 m at both samples
    t = np.array([0.0, 0.1])
    ref = pd.DataFrame({"x": 0.2 * t, "y": 1.0 + 0.1 * t, "psi": 0 * t, "u": 0 * t, "v": 0 * t, "r": 0 * t}, index=t)
    state = ref.copy()
    state["x"] = ref["x"] - 0.3
    state["y"] = ref["y"] + 0.4
    thrust = pd.DataFrame([[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, -2.0]], index=t, columns=["f1", "f2", "f3", "f4"])
    m = tracking_metrics(Recording({"state": state, "thrust": thrust, "reference": ref}))
    assert m.samples == 2  # two samples are enough
    assert m.mae_m == pytest.approx(0.5, abs=1e-12)
    assert m.effort_n == pytest.approx(math.sqrt(100.0 + 4.0), rel=1e-12)  # Σ|f| = 10, then 2
    assert m.to_dict() == {"mae_m": m.mae_m, "effort_n": m.effort_n, "samples": 2, "rate_hz": m.rate_hz,
                           "duration_s": m.duration_s, "t_start_s": 0.0}


def test_tracking_metrics_error_messages():
    rec = _recording()
    with pytest.raises(FieldkitError, match=r"^tracking metrics need a reference table \(map a reference topic\)$"):
        tracking_metrics(Recording({"state": rec.state, "thrust": rec.thrust}))
    with pytest.raises(FieldkitError, match=r"^fewer than two state samples in the window t ≥ 6 s$"):
        tracking_metrics(rec, t_start_s=6.0)
