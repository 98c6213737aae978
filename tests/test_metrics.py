"""Metric definitions pinned by hand-computed cases (DESIGN §6 and the figures around it)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fieldkit.errors import RecordingError
from fieldkit.metrics import (
    compare_runs,
    control_effort,
    controller_summary,
    cross_track_error,
    pct_change,
    position_mae,
    run_metrics,
    thruster_effort,
    tracking_metrics,
)
from fieldkit.recording.recording import Recording


def _rec(state_xy, ref_xy, thrust, t=None, controller=None, f_max=6.0):
    n = len(state_xy)
    t = np.arange(n) * 0.1 if t is None else np.asarray(t, float)
    st = np.zeros((n, 6))
    st[:, :2] = state_xy
    ref = np.zeros((n, 6))
    ref[:, :2] = ref_xy
    tables = {"state": pd.DataFrame(st, index=t, columns=list("x y psi u v r".split())),
              "reference": pd.DataFrame(ref, index=t, columns=list("x y psi u v r".split())),
              "thrust": pd.DataFrame(np.asarray(thrust, float), index=t, columns=["f1", "f2", "f3", "f4"])}
    if controller is not None:
        tables["controller"] = pd.DataFrame(controller, index=t[:len(next(iter(controller.values())))])
    return Recording(tables, {"params": {"f_max": f_max}})


def test_paper_mae_and_effort_by_hand():
    # errors (3,4) -> 5, (0,0) -> 0, (0,-1) -> 1: MAE = 2
    assert position_mae([3, 0, 0], [4, 0, -1]) == pytest.approx(2.0)
    # row sums of |f|: 1+2+3+4 = 10, 0, |-1|+1+1+1 = 4 -> sqrt(100 + 0 + 16)
    f = [[1, 2, 3, -4], [0, 0, 0, 0], [-1, 1, 1, 1]]
    assert control_effort(f) == pytest.approx(math.sqrt(116))
    # per thruster sqrt(sum f_i^2): f1 sqrt(2), f2 sqrt(5), f3 sqrt(10), f4 sqrt(17)
    assert thruster_effort(f) == pytest.approx((math.sqrt(2), math.sqrt(5), math.sqrt(10), math.sqrt(17)))


def test_cross_track_sign_and_distance():
    # path along +x on y = 0; a point at y = +0.3 is on the +y (starboard) side: +0.3; y = -0.5 -> -0.5
    px, py = [0, 1, 2, 3], [0, 0, 0, 0]
    out = cross_track_error([0.5, 1.5, 2.5], [0.3, -0.5, 0.0], px, py)
    assert out == pytest.approx([0.3, -0.5, 0.0])
    # a diagonal path y = x: point (1, 0) is at distance 1/sqrt(2), on the right side of the direction (1,1)
    d = cross_track_error([1.0], [0.0], [0, 2], [0, 2])
    assert d == pytest.approx([-1 / math.sqrt(2)])
    # beyond the end the distance is to the end point: (4, 0) from (3, 0) -> 1
    assert abs(cross_track_error([4.0], [0.0], px, py)[0]) == pytest.approx(1.0)
    with pytest.raises(RecordingError):
        cross_track_error([0.0], [0.0], [1.0], [1.0])


def _cross_track_brute_force(x, y, px, py):
    """Every point against every segment (the textbook definition; the first of equally near segments)."""
    keep = np.isfinite(px) & np.isfinite(py)
    px, py = px[keep], py[keep]
    idx = np.concatenate([[0], 1 + np.flatnonzero(np.hypot(np.diff(px), np.diff(py)) > 0)])
    px, py = px[idx], py[idx]
    ax, ay, dx, dy = px[:-1], py[:-1], np.diff(px), np.diff(py)
    qx, qy = x[:, None] - ax, y[:, None] - ay
    s = np.clip((qx * dx + qy * dy) / (dx * dx + dy * dy), 0.0, 1.0)
    dist = np.hypot(qx - s * dx, qy - s * dy)
    best = np.argmin(np.where(np.isfinite(dist), dist, np.inf), axis=1)
    rows = np.arange(len(x))
    sign = np.sign(dx[best] * qy[rows, best] - dy[best] * qx[rows, best])
    return np.where(sign == 0, 1.0, sign) * dist[rows, best]


def test_cross_track_error_equals_every_point_against_every_segment():
    """The k-d tree only skips segments that cannot be nearest: the same numbers, bit for bit, on sines, random
    walks, held (repeated) points, a NaN in the path, grid-aligned paths with points on vertices (ties), and
    points that are not finite."""
    rng = np.random.default_rng(51)
    for trial in range(300):
        m, n = int(rng.integers(2, 60)), int(rng.integers(1, 300))
        if trial % 3 == 0:
            px = np.cumsum(rng.uniform(0.0, 1.0, m))
            py = np.sin(px)
        else:
            px, py = rng.normal(size=m).cumsum(), rng.normal(size=m).cumsum()
        x, y = rng.normal(size=n) * 3.0, rng.normal(size=n) * 3.0
        if trial % 7 == 0:
            px, py = np.repeat(px, 2), np.repeat(py, 2)
        if trial % 11 == 0:
            px, py, x, y = np.round(px), np.round(py), np.round(x), np.round(y)
        if trial % 5 == 0:
            px[rng.integers(0, len(px))] = np.nan
        if trial % 4 == 0:
            x[rng.integers(0, n)] = np.inf if trial % 8 else np.nan
        if np.isfinite(px).sum() < 2:
            continue
        with np.errstate(invalid="ignore"):
            want = _cross_track_brute_force(x, y, px, py)
            got = cross_track_error(x, y, px, py)
        assert np.array_equal(got, want, equal_nan=True), trial


def test_run_metrics_window_tube_and_saturation_by_hand():
    # 10 samples at 10 Hz along y = 0; the boat sits at y = e_k with e = 0,0,0.1,0.3,-0.3,0.25,0,0,0,0
    e = np.array([0, 0, 0.1, 0.3, -0.3, 0.25, 0, 0, 0, 0])
    x = np.arange(10) * 0.1
    thrust = np.zeros((10, 4))
    thrust[3] = [6, 0, 0, 0]      # at the bound
    thrust[4] = [1, -6, 0, 0]     # at the bound
    thrust[5] = [1, 1, 1, 1]
    rec = _rec(np.c_[x, e], np.c_[x, np.zeros(10)], thrust)
    m = run_metrics(rec, c=0.2)
    assert m.samples == 10 and m.rate_hz == pytest.approx(10.0) and m.duration_s == pytest.approx(1.0)
    assert m.mae_m == pytest.approx(np.abs(e).mean())
    assert m.rmse_m == pytest.approx(math.sqrt((0.01 + 0.09 + 0.09 + 0.0625) / 10))
    assert m.max_error_m == pytest.approx(0.3)
    assert m.cross_track_max_m == pytest.approx(0.3)
    # |e| > 0.2 at three samples -> 0.3 s, 30 %
    assert m.time_outside_tube_s == pytest.approx(0.3) and m.fraction_outside_tube == pytest.approx(0.3)
    assert m.saturation_time_s == pytest.approx(0.2) and m.saturation_fraction == pytest.approx(0.2)
    assert m.effort_n == pytest.approx(math.sqrt(36 + 49 + 16))
    # window t >= 0.35 s: samples 4..9 (6 samples), MAE over them
    w = run_metrics(rec, t_start_s=0.35, c=0.2)
    assert w.samples == 6 and w.mae_m == pytest.approx((0.3 + 0.25) / 6)
    assert w.effort_n == pytest.approx(math.sqrt(49 + 16)) and w.thrust_samples == 6
    assert w.time_outside_tube_s == pytest.approx(0.2)
    assert "t ≥ 0.35 s, N = 6 at 10 Hz" == w.window
    # the paper's two figures agree with tracking_metrics over the same window
    tm = tracking_metrics(rec, 0.35)
    assert (tm.mae_m, tm.effort_n, tm.samples) == pytest.approx((w.mae_m, w.effort_n, w.samples))
    with pytest.raises(RecordingError, match="fewer than two"):
        run_metrics(rec, t_start_s=5.0)


def test_reference_is_interpolated_to_state_times():
    # reference at 0, 1 s: (0,0) -> (1,0); state sampled at 0.5 s exactly on it -> zero error there
    t = [0.0, 0.5, 1.0]
    st = np.zeros((3, 6)); st[:, 0] = [0, 0.5, 1.0]; st[1, 1] = 0.4
    ref = np.zeros((2, 6)); ref[:, 0] = [0, 1]
    cols = "x y psi u v r".split()
    rec = Recording({"state": pd.DataFrame(st, index=t, columns=cols),
                     "reference": pd.DataFrame(ref, index=[0.0, 1.0], columns=cols),
                     "thrust": pd.DataFrame(np.zeros((3, 4)), index=t, columns=["f1", "f2", "f3", "f4"])})
    assert run_metrics(rec).mae_m == pytest.approx(0.4 / 3)


def test_percentage_change_and_comparison():
    assert pct_change(0.20, 0.27) == pytest.approx(-25.925925, rel=1e-6)   # the paper's -25.9 %
    assert pct_change(54.41, 48.81) == pytest.approx(11.473, rel=1e-3)     # the paper's +11.48 %
    assert math.isnan(pct_change(1.0, 0.0))
    runs = {"mpc": {"mae_m": 0.27, "effort_n": 48.81, "rmse_m": 0.3, "max_error_m": 0.5, "samples": 10,
                    "t_start_s": 0.0},
            "mpc-cbf": {"mae_m": 0.20, "effort_n": 54.41, "rmse_m": 0.3, "max_error_m": 0.25, "samples": 10,
                        "t_start_s": 0.0}}
    diff = compare_runs(runs, "mpc")
    assert list(diff) == ["mpc-cbf"]
    assert diff["mpc-cbf"]["mae_m_pct"] == pytest.approx(-25.926, rel=1e-4)
    assert diff["mpc-cbf"]["max_error_m_pct"] == pytest.approx(-50.0)
    runs["mpc-cbf"]["samples"] = 9
    with pytest.raises(ValueError, match="different windows"):
        compare_runs(runs, "mpc")


def test_controller_summary_reads_the_step_info_not_the_name():
    xy = np.zeros((4, 2))
    th = np.zeros((4, 4))
    plain = _rec(xy, xy, th, controller={"solve_ms": [1.0, 2.0, 3.0, np.nan], "status": ["ok", "ok",
                                                                                        "fallback: x", "ok"]})
    s = controller_summary(plain)
    assert s["solve_ms"]["median"] == pytest.approx(2.0) and s["failed_solves"] == 1
    assert "relaxed_steps" not in s
    # a filter that records `relaxed` per step, whatever its name
    flt = _rec(xy, xy, th, controller={"solve_ms": [1.0] * 4, "status": ["ok", "relaxed", "ok", "ok"],
                                       "relaxed": [False, True, False, False]})
    s = controller_summary(flt)
    assert s["relaxed_steps"] == 1 and s["relaxed_fraction"] == pytest.approx(0.25) and s["relaxed_flag"] is True
    zero = _rec(xy, xy, th, controller={"solve_ms": [1.0] * 4, "status": ["ok"] * 4, "relaxed": [False] * 4})
    assert controller_summary(zero)["relaxed_steps"] == 0 and controller_summary(zero)["relaxed_flag"] is False
