"""The trust block's numbers on hand-built tracks: the closure window, the best trajectory, verdicts and reasons.

Fast, in-process checks of ``fieldkit.replay.trust`` against answers written out by hand (a straight track
offset by known amounts before and after the window start; a cubic that a cubic smoother must reproduce), so the
mutation run can rerun them per mutant; the replays that exercise the same code end to end are in
``test_counterfactual_truth.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fieldkit.recording.recording import Recording
from fieldkit.replay.calibrate import TwinCalibration
from fieldkit.replay.result import ReplayResult
from fieldkit.replay.trust import (
    CLOSURE_LIMIT_M,
    CLOSURE_RATIO_MAX,
    best_trajectory,
    closure_errors,
    verdict,
    with_verdicts,
)

T = np.round(np.arange(0.0, 20.0, 0.1), 10)  # 200 samples at 10 Hz, 100 before t = 10 s and 100 from it


def _track(y_early: float, y_late: float) -> pd.DataFrame:
    """The straight track x = t, y = 0 offset sideways by ``y_early`` before t = 10 s and ``y_late`` from it."""
    return pd.DataFrame({"x": T, "y": np.where(T < 10.0, y_early, y_late)}, index=pd.Index(T, name="t_s"))


def test_the_closure_error_is_measured_over_the_window_only():
    logged = _track(0.0, 0.0)
    closure = Recording({"state": _track(0.1, 0.3)}, {})
    whole = closure_errors(closure, logged, 0.0)
    assert whole["closure_error_m"] == pytest.approx(0.2, abs=1e-12)  # (100 · 0.1 + 100 · 0.3) / 200
    assert whole["closure_error_vs_log_m"] == pytest.approx(0.2, abs=1e-12)
    late = closure_errors(closure, logged, 10.0)
    assert late["closure_error_m"] == pytest.approx(0.3, abs=1e-12)  # t ≥ 10 s: the late offset alone
    assert late["closure_error_vs_log_m"] == pytest.approx(0.3, abs=1e-12)
    mid = closure_errors(closure, logged, 15.0)
    assert mid["closure_error_m"] == pytest.approx(0.3, abs=1e-12)
    assert closure_errors(closure, logged, 5.0)["closure_error_m"] == pytest.approx((50 * 0.1 + 100 * 0.3) / 150)
    assert whole["noise_floor_m"] == pytest.approx(0.0, abs=1e-12)  # a straight log is its own best estimate
    assert math.isnan(closure_errors(closure, logged, 30.0)["closure_error_m"])  # nothing in the window


def test_the_closure_error_vs_the_best_estimate_and_vs_the_log_differ_by_the_log_noise():
    rng = np.random.default_rng(3)
    logged = _track(0.0, 0.0)
    noisy = logged.assign(y=0.02 * rng.standard_normal(len(T)))
    closure = Recording({"state": _track(0.1, 0.1)}, {})
    e = closure_errors(closure, noisy, 0.0)
    best = best_trajectory(noisy)
    assert e["closure_error_m"] == pytest.approx(float(np.mean(np.abs(0.1 - best["y"]))), rel=1e-9)
    assert e["closure_error_vs_log_m"] == pytest.approx(float(np.mean(np.abs(0.1 - noisy["y"]))), rel=1e-9)
    assert e["noise_floor_m"] == pytest.approx(float(np.mean(np.abs(noisy["y"] - best["y"]))), rel=1e-9)
    assert 0.005 < e["noise_floor_m"] < 0.02


def test_the_best_trajectory_keeps_a_cubic_and_removes_white_noise():
    t = T
    x, y = 0.5 * t - 0.02 * t**2 + 0.001 * t**3, 3.0 - 0.1 * t**2
    logged = pd.DataFrame({"x": x, "y": y, "psi": 0.0}, index=pd.Index(t, name="t_s"))
    best = best_trajectory(logged)
    assert list(best.columns) == ["x", "y"] and best.index.equals(logged.index)
    np.testing.assert_allclose(best["x"], x, atol=1e-9)
    np.testing.assert_allclose(best["y"], y, atol=1e-9)
    rng = np.random.default_rng(0)
    noise = 0.05 * rng.standard_normal(len(t))
    smoothed = best_trajectory(logged.assign(x=x + noise))
    middle = slice(20, -20)  # away from the ends, where the fit is a one-sided polynomial
    # a cubic Savitzky–Golay over 2 s (21 samples) passes (3 (3 · 21² − 7)) / (4 · 21 (21² − 4)) ≈ 0.105 of the
    # white noise's variance at its centre: about a third of its standard deviation
    ratio = float(np.std(smoothed["x"].to_numpy()[middle] - x[middle]) / np.std(noise[middle]))
    assert 0.25 < ratio < 0.42
    short = logged.iloc[:10]  # shorter than the window: kept as logged
    pd.testing.assert_frame_equal(best_trajectory(short), short[["x", "y"]])


def test_the_smoothing_window_is_two_seconds_at_the_logs_rate():
    rng = np.random.default_rng(1)
    t = np.round(np.arange(0.0, 200.0, 0.05), 10)  # 20 Hz: a 41-sample window (long: the noise's std is averaged)
    noise = 0.05 * rng.standard_normal(len(t))
    log = pd.DataFrame({"x": noise, "y": 0.0}, index=pd.Index(t, name="t_s"))
    ratio = float(np.std(best_trajectory(log)["x"].to_numpy()[40:-40]) / np.std(noise[40:-40]))
    w = 41
    expect = math.sqrt(3 * (3 * w**2 - 7) / (4 * w * (w**2 - 4)))  # ≈ 0.23
    assert ratio == pytest.approx(expect, rel=0.08)  # 21 samples would pass 0.33, 81 samples 0.17


@pytest.mark.parametrize(("band", "trustworthy", "want"), [
    ([-3.0, -1.0], True, "resolved"), ([1.0, 2.0], True, "resolved"), ([-1.0, 0.5], True, "not resolved"),
    ([0.0, 2.0], True, "not resolved"), ([-2.0, 0.0], True, "not resolved"), (None, True, "not resolved"),
    ([math.nan, 1.0], True, "not resolved"), ([1.0, math.inf], True, "not resolved"),
    ([-3.0, -1.0], False, "not trustworthy"), (None, False, "not trustworthy"),
])
def test_a_difference_is_resolved_only_when_its_band_excludes_zero(band, trustworthy, want):
    assert verdict(band, trustworthy) == want


def _result(closure: float | None, differences: dict, failures: dict | None = None) -> ReplayResult:
    info = {"closure_error_m": closure, "closure_error_vs_log_m": None if closure is None else closure + 0.01,
            "noise_floor_m": 0.004, "solver_failures": failures or {}}
    return ReplayResult("closed-loop", "src", "mpc", tuple(differences), {}, {}, differences, None, info=info)


def _calibration(ratio: float, lo: float = -20.0, hi: float = -5.0) -> TwinCalibration:
    d = {"mae_pct": {"median": -12.0, "band95": [lo, hi]}, "effort_pct": {"median": 3.0, "band95": [-1.0, 6.0]}}
    return TwinCalibration(8, pd.DataFrame(), {"mpc-cbf": d}, ratio, 0.01)


def test_a_trustworthy_replay_takes_the_twins_bands_and_its_verdicts():
    res = with_verdicts(_result(0.02, {"mpc-cbf": {"mae_pct": -10.0, "effort_pct": 2.0}}), _calibration(1.5))
    d = res.differences["mpc-cbf"]
    assert d["band95"] == {"mae_pct": [-20.0, -5.0], "effort_pct": [-1.0, 6.0]}
    assert d["median"] == {"mae_pct": -12.0, "effort_pct": 3.0} and d["band_method"] == "twin calibration"
    assert (d["verdict"], d["verdict_effort"]) == ("resolved", "not resolved")
    assert d["verdict_reason"] == "the 95 % band -20.0 to -5.0 % excludes 0"
    assert res.closure_error_m == 0.02
    trust = res.info["trust"]
    assert trust == {"closure_error_m": 0.02, "closure_error_vs_log_m": 0.03, "noise_floor_m": 0.004,
                     "closure_limit_m": CLOSURE_LIMIT_M, "trustworthy": True, "reasons": []}
    assert res.info["calibration"]["closure_ratio"] == 1.5
    res = with_verdicts(_result(0.02, {"mpc-cbf": {"mae_pct": -1.0}}), _calibration(1.5, -4.0, 2.5))
    assert res.differences["mpc-cbf"]["verdict_reason"] == ("the 95 % band -4.0 to +2.5 % includes 0: the data "
                                                            "cannot tell the controllers apart")


def test_the_parameter_band_is_kept_when_there_are_no_twins():
    band = {"mae_pct": [-9.0, -2.0], "effort_pct": [0.5, 1.5]}
    d = with_verdicts(_result(0.01, {"mpc-cbf": {"mae_pct": -5.0, "band95": band}}), None).differences["mpc-cbf"]
    assert d["band95"] == band and d["band95_parameters"] == band and d["band_method"] == "parameter ensemble only"
    assert (d["verdict"], d["verdict_effort"]) == ("resolved", "resolved")
    d = with_verdicts(_result(0.01, {"mpc-cbf": {"mae_pct": -5.0}}), None).differences["mpc-cbf"]
    assert d["verdict"] == "not resolved" and "band_method" not in d
    assert d["verdict_reason"] == "no band: replay with --calibrate K (twin calibration) or --ensemble N to decide"


@pytest.mark.parametrize(("closure", "ratio", "failures", "limit", "reason"), [
    (0.051, 1.0, {}, None, "the closure error 5.1 cm exceeds the limit 5.0 cm: the model or the reconstructed "
                           "water does not reproduce the run"),
    (0.03, 1.0, {}, 0.02, "the closure error 3.0 cm exceeds the limit 2.0 cm: the model or the reconstructed "
                          "water does not reproduce the run"),
    (None, 1.0, {}, None, "no closure error could be measured"),
    (math.nan, 1.0, {}, None, "no closure error could be measured"),
    (0.01, CLOSURE_RATIO_MAX + 0.1, {}, None, "the closure error is 3.1 times the calibration twins' (limit 3): "
                                              "the model is worse than the band assumes"),
    (0.01, 1.0, {"mpc-cbf": 2, "mpc": 0}, None, "failed solves in mpc-cbf (2)"),
])
def test_what_makes_a_replay_not_trustworthy(closure, ratio, failures, limit, reason):
    res = with_verdicts(_result(closure, {"mpc-cbf": {"mae_pct": -10.0}}, failures), _calibration(ratio), limit)
    trust = res.info["trust"]
    assert trust["trustworthy"] is False and trust["reasons"] == [reason]
    assert trust["closure_limit_m"] == (CLOSURE_LIMIT_M if limit is None else limit)
    d = res.differences["mpc-cbf"]
    assert d["verdict"] == d["verdict_effort"] == "not trustworthy" and d["verdict_reason"] == reason


def test_within_the_limits_the_replay_is_trustworthy():
    for closure, ratio, limit in ((0.05, 1.0, None), (0.01, CLOSURE_RATIO_MAX, None), (0.02, 1.0, 0.02)):
        trust = with_verdicts(_result(closure, {}), _calibration(ratio), limit).info["trust"]
        assert trust["trustworthy"] is True and trust["reasons"] == [], (closure, ratio, limit)
    assert with_verdicts(_result(0.01, {}), _calibration(math.nan)).info["trust"]["trustworthy"] is True


def test_a_log_of_one_window_is_smoothed_and_a_log_of_fewer_samples_kept():
    rng = np.random.default_rng(2)
    for n, smoothed in ((21, True), (20, False), (1, False), (0, False)):  # 21 samples: one 2 s window at 10 Hz
        t = np.arange(n) * 0.1
        log = pd.DataFrame({"x": rng.standard_normal(n), "y": t}, index=pd.Index(t, name="t_s"))
        best = best_trajectory(log)
        assert len(best) == n and list(best.columns) == ["x", "y"]
        assert (not np.allclose(best["x"], log["x"])) is smoothed, n
        np.testing.assert_allclose(best["y"], t, atol=1e-9)  # a line is kept either way


def test_a_slow_log_is_smoothed_over_five_samples():
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 4000.0, 0.5)  # 2 Hz: 2 s are 4 samples, widened to the smallest cubic window, 5
    noise = rng.standard_normal(len(t))
    out = best_trajectory(pd.DataFrame({"x": noise, "y": 0.0}, index=pd.Index(t, name="t_s")))["x"].to_numpy()
    m = 2  # a 5-sample cubic passes 3 (3 m² + 3 m − 1) / ((2m − 1)(2m + 1)(2m + 3)) = 17/35 of the variance
    vrf = 3 * (3 * m**2 + 3 * m - 1) / ((2 * m - 1) * (2 * m + 1) * (2 * m + 3))
    assert float(np.std(out[10:-10]) / np.std(noise[10:-10])) == pytest.approx(math.sqrt(vrf), rel=0.03)


def test_every_reason_is_given_and_every_failed_controller_named():
    res = with_verdicts(_result(0.09, {"mpc-cbf": {"mae_pct": -10.0}}, {"mpc-cbf": 2, "mpc": 1}), None)
    reasons = res.info["trust"]["reasons"]
    assert reasons == ["the closure error 9.0 cm exceeds the limit 5.0 cm: the model or the reconstructed water "
                       "does not reproduce the run", "failed solves in mpc-cbf (2), mpc (1)"]
    assert res.differences["mpc-cbf"]["verdict_reason"] == "; ".join(reasons)
