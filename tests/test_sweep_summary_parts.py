"""The sweep summary's edges (``study.sweep_summary``), each against an answer worked out by hand.

The survivors of the summary's mutation run were the summaries of nothing (no pair, one scale, a constant
reduction), the per-controller step counts, the rows a summary leaves out and the optional parts of the printed
lines; these tests give each of them a known answer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import t as student_t

from fieldkit.study import sweep_summary as ss


def _row(scale: float, controller: str, mae: float, effort: float, seed: int = 0, **extra: object) -> dict:
    return {"scale": scale, "seed": seed, "controller": controller, "mae_m": mae, "effort_n": effort, **extra}


EMPTY_SPREAD = {"n": 0, "mean": None, "min": None, "max": None, "ci95": None}


def test_the_spread_of_nothing_of_one_value_and_of_three():
    assert ss.spread([]) == EMPTY_SPREAD
    assert ss.spread([None, math.nan]) == EMPTY_SPREAD  # missing and undefined values are left out
    assert ss.spread([2.5]) == {"n": 1, "mean": 2.5, "min": 2.5, "max": 2.5, "ci95": None}
    assert ss.spread([1.0, 1.0]) == {"n": 2, "mean": 1.0, "min": 1.0, "max": 1.0, "ci95": [1.0, 1.0]}
    three = ss.spread([1.0, 2.0, 3.0, None])
    half = 4.30265273 * 1.0 / math.sqrt(3)  # t(0.975, 2) · sd 1 / √3
    assert (three["n"], three["mean"], three["min"], three["max"]) == (3, 2.0, 1.0, 3.0)
    assert three["ci95"] == pytest.approx([2.0 - half, 2.0 + half], rel=1e-9)


def test_the_sign_test_by_the_binomial_counts():
    assert ss.sign_test_p(0, 0) is None
    assert ss.sign_test_p(3, 1) == pytest.approx(10 / 16)  # P(X ≤ 1) + P(X ≥ 3) of Bin(4, ½)
    assert ss.sign_test_p(5, 0) == pytest.approx(2 / 32)
    assert ss.sign_test_p(1, 4) == pytest.approx(12 / 32)  # (1 + 5 + 5 + 1) / 32


def test_the_pair_statistics_of_no_pair_and_of_ties():
    assert ss.pair_stats([_row(1.0, "mpc", 0.2, 10.0)], "mpc", "mpc-cbf") == {
        "pairs": 0, "mean_mae_reduction_pct": None, "mean_effort_increase_pct": None, "fraction_better": None,
        "better": 0, "sign_test_p": None, "mae_reduction": EMPTY_SPREAD, "effort_increase": EMPTY_SPREAD}
    rows = [_row(1.0, "mpc", 0.2, 10.0), _row(1.0, "mpc-cbf", 0.2, 12.0),       # a tie: neither better nor worse
            _row(2.0, "mpc", 0.4, 10.0), _row(2.0, "mpc-cbf", 0.3, 11.0),       # better
            _row(3.0, "mpc", 0.4, 10.0), _row(3.0, "mpc-cbf", 0.5, 9.0)]        # worse
    s = ss.pair_stats(rows, "mpc", "mpc-cbf")
    assert (s["pairs"], s["better"], s["fraction_better"]) == (3, 1, 1 / 3)
    assert s["sign_test_p"] == pytest.approx(1.0)  # 1 win, 1 loss, the tie left out
    assert s["mean_mae_reduction_pct"] == pytest.approx((0.0 + 25.0 - 25.0) / 3)
    assert s["mean_effort_increase_pct"] == pytest.approx((20.0 + 10.0 - 10.0) / 3)


TREND_KEYS = ("pairs_spearman_rho", "pairs_spearman_p", "spearman_rho", "spearman_p", "slope_pct_per_scale",
              "grows_with_scale")


def test_the_trend_of_no_pair_of_two_scales_and_of_a_constant_reduction():
    assert ss.scale_trend([], "mpc", "mpc-cbf") == {
        "scales": 0, "pairs": 0, **{k: None for k in TREND_KEYS}, "at_smallest_scale_pct": None,
        "at_largest_scale_pct": None, "largest_pct": None, "scale_of_largest": None}
    two = [_row(1.0, "mpc", 0.2, 1.0), _row(1.0, "mpc-cbf", 0.18, 1.0),  # 10 %
           _row(2.0, "mpc", 0.2, 1.0), _row(2.0, "mpc-cbf", 0.15, 1.0)]  # 25 %
    assert ss.scale_trend(two, "mpc", "mpc-cbf") == pytest.approx({
        "scales": 2, "pairs": 2, **{k: None for k in TREND_KEYS}, "at_smallest_scale_pct": 10.0,
        "at_largest_scale_pct": 25.0, "largest_pct": 25.0, "scale_of_largest": 2.0})
    flat = [r for s in (1.0, 2.0, 3.0) for r in (_row(s, "mpc", 0.2, 1.0), _row(s, "mpc-cbf", 0.15, 1.0))]
    t = ss.scale_trend(flat, "mpc", "mpc-cbf")
    assert (t["scales"], t["spearman_rho"], t["spearman_p"], t["grows_with_scale"]) == (3, None, None, False)
    assert t["slope_pct_per_scale"] == pytest.approx(0.0, abs=1e-9) and t["largest_pct"] == pytest.approx(25.0)
    assert t["scale_of_largest"] == 1.0  # the first of equal reductions


def test_a_trend_that_rises_and_falls_is_no_growth_and_names_its_peak():
    rows = [r for s, c in ((1.0, 0.18), (2.0, 0.10), (3.0, 0.19), (4.0, 0.15))
            for r in (_row(s, "mpc", 0.2, 1.0), _row(s, "mpc-cbf", c, 1.0))]  # 10, 50, 5, 25 %
    t = ss.scale_trend(rows, "mpc", "mpc-cbf")
    assert t["spearman_rho"] == pytest.approx(0.0, abs=1e-12)  # ranks 2 4 1 3 against 1 2 3 4: 1 − 6·10/60
    assert t["grows_with_scale"] is False
    assert (t["largest_pct"], t["scale_of_largest"]) == (pytest.approx(50.0), 2.0)
    assert t["pairs_spearman_rho"] is None  # one seed: the pairs are the scales


def test_the_controllers_runs_failures_and_relaxed_fraction():
    rows = [_row(1.0, "mpc", 0.2, 10.0, steps=100), _row(2.0, "mpc", 0.4, 20.0, steps=100),
            _row(1.0, "mpc-cbf", 0.1, 11.0, steps=100, relaxed_steps=5),
            _row(2.0, "mpc-cbf", 0.1, 11.0, steps=100, relaxed_steps=15, error="diverged"),  # finite, but failed
            {"scale": 3.0, "seed": 0, "controller": "mpc-cbf", "effort_n": 3.0}]             # no MAE: left out
    s = ss.summarize(rows)
    assert s["controllers"]["mpc"] == {"runs": 2, "failed": 0, "mean_mae_m": pytest.approx(0.3),
                                       "mean_effort_n": pytest.approx(15.0), "relaxed_steps": 0,
                                       "relaxed_fraction": 0.0}
    assert s["controllers"]["mpc-cbf"] == {"runs": 3, "failed": 2, "mean_mae_m": pytest.approx(0.1),
                                           "mean_effort_n": pytest.approx(11.0), "relaxed_steps": 20,
                                           "relaxed_fraction": pytest.approx(20 / 200)}
    assert (s["pairs"], s["better"], s["baseline"], s["candidate"]) == (1, 1, "mpc", "mpc-cbf")
    assert s["mean_effort_increase_pct"] == pytest.approx(10.0)
    assert ss.summarize([_row(1.0, "mpc", 0.2, 1.0)])["controllers"]["mpc"]["relaxed_fraction"] == 0.0  # no steps


def test_the_printed_lines_without_interval_sign_test_trend_or_seed_spread():
    rows = [_row(1.0, "mpc", 0.2, 10.0), _row(1.0, "mpc-cbf", 0.21, 12.0)]  # one pair, the candidate worse
    text = ss.format_summary({"summary": ss.summarize(rows), "scales": [1.0], "scenario": "paper", "seeds": [0],
                              "controllers": ["mpc", "mpc-cbf"], "duration_s": 2.5, "tasks": 2, "resumed": 1})
    assert text.splitlines() == [
        "sweep of paper: 1 scale(s) 1–1 × 1 seed(s) × 2 controller(s), 2.5 s runs (2 tasks, 1 already done)",
        "controller          runs failed  mean MAE m  mean effort N  relaxed",
        "mpc                    1      0      0.2000          10.00        0",
        "mpc-cbf                1      0      0.2100          12.00        0",
        "mpc-cbf vs mpc over 1 independent (scale, seed) pair(s): MAE +5.0 %, lower in 0 of 1 (sign test p = 1); "
        "effort +20.0 %"]
    tie = [_row(1.0, "mpc", 0.2, 10.0), _row(1.0, "mpc-cbf", 0.2, 12.0)]  # a tie: no win, no loss, no sign test
    tied = ss.format_summary({"summary": ss.summarize(tie), "scales": [1.0], "scenario": "paper", "seeds": [0],
                              "controllers": ["mpc", "mpc-cbf"], "duration_s": 2.5, "tasks": 2, "resumed": 0})
    assert tied.splitlines()[-1].endswith(" %, lower in 0 of 1; effort +20.0 %")
    three = [r for s, c in ((1.0, 0.18), (2.0, 0.10), (3.0, 0.19))
             for r in (_row(s, "mpc", 0.2, 1.0), _row(s, "mpc-cbf", c, 1.0))]
    line = ss.format_summary({"summary": ss.summarize(three), "scales": [1.0, 2.0, 3.0], "scenario": "paper",
                              "seeds": [0], "controllers": ["mpc", "mpc-cbf"], "duration_s": 1.0, "tasks": 6,
                              "resumed": 0}).splitlines()[-1]
    assert line.endswith("; reduction vs scale: Spearman rho -0.50 (p = 0.67), slope -2.5 % per unit scale; "
                         "reduction 10.0 % at the smallest scale, 5.0 % at the largest, at most 50.0 % (scale 2)")
    assert ss._pct(None) == "—" and ss._pct(-1.25) == "-1.2 %"


def test_a_tied_pair_prints_no_negative_zero():
    rows = [_row(1.0, "mpc", 0.2, 10.0), _row(1.0, "mpc-cbf", 0.2, 12.0)]
    text = ss.format_summary({"summary": ss.summarize(rows), "scales": [1.0], "scenario": "paper", "seeds": [0],
                              "controllers": ["mpc", "mpc-cbf"], "duration_s": 2.5, "tasks": 2, "resumed": 0})
    assert "MAE +0.0 %, lower in 0 of 1;" in text.splitlines()[-1]


def test_every_controller_against_the_baseline_has_its_own_spread_over_the_seeds():
    rows = []
    for seed, (cbf, stiff) in enumerate(((0.9, 0.5), (0.7, 0.6))):  # MAE reductions 10 %/30 % and 50 %/40 %
        rows += [_row(1.0, "mpc", 1.0, 10.0, seed), _row(1.0, "mpc-cbf", cbf, 12.0, seed),
                 _row(1.0, "mpc-stiff", stiff, 10.0 + 5 * seed, seed)]
    s = ss.summarize(rows)
    assert s["versus_baseline"]["mpc-cbf"]["seed_spread"] == s["seed_spread"]  # the candidate's is the summary's
    stiff = s["versus_baseline"]["mpc-stiff"]["seed_spread"]
    assert stiff["seeds"] == 2
    red, inc = stiff["mean_mae_reduction_pct"], stiff["mean_effort_increase_pct"]
    assert (red["min"], red["max"], red["mean"]) == pytest.approx((40.0, 50.0, 45.0))
    assert (inc["min"], inc["max"]) == pytest.approx((0.0, 50.0))
    # the summary's spread of the effort increases over the pairs: 20 % in both
    assert s["effort_increase"] == {"n": 2, "mean": pytest.approx(20.0), "min": pytest.approx(20.0),
                                    "max": pytest.approx(20.0), "ci95": pytest.approx([20.0, 20.0])}


def test_a_signed_change_rounds_once_to_one_decimal():
    assert (ss._signed(0.049), ss._signed(-0.04), ss._signed(0.051), ss._signed(-0.25)) == \
        ("+0.0", "+0.0", "+0.1", "-0.2")  # 0.049 is not rounded to 0.05 first; -0.25 is a binary tie, to even


def test_a_controller_without_pairs_leaves_out_only_its_own_line():
    rows = [_row(1.0, "mpc", 0.2, 10.0), _row(1.0, "pd", 0.3, 8.0, error="diverged"), _row(1.0, "mpc-cbf", 0.1, 11.0)]
    s = ss.summarize(rows)
    assert list(s["versus_baseline"]) == ["pd", "mpc-cbf"] and s["versus_baseline"]["pd"]["pairs"] == 0
    lines = ss.format_summary({"summary": s, "scales": [1.0], "scenario": "paper", "seeds": [0],
                               "controllers": ["mpc", "pd", "mpc-cbf"], "duration_s": 2.5, "tasks": 3,
                               "resumed": 0}).splitlines()
    assert lines[-1].startswith("mpc-cbf vs mpc over 1 independent (scale, seed) pair(s): MAE -50.0 %")
    assert not any(line.startswith("pd vs") for line in lines)


def test_a_summary_without_a_seed_spread_prints_without_its_line():
    s = ss.summarize([_row(1.0, "mpc", 0.2, 10.0), _row(1.0, "mpc-cbf", 0.1, 11.0)])
    del s["seed_spread"]  # a summary written before the spread over seeds existed
    text = ss.format_summary({"summary": s, "scales": [1.0], "scenario": "paper", "seeds": [0],
                              "controllers": ["mpc", "mpc-cbf"], "duration_s": 2.5, "tasks": 2, "resumed": 0})
    assert text.splitlines()[-1].startswith("mpc-cbf vs mpc over 1 independent") and "each seed" not in text


def test_a_rank_correlation_that_is_positive_but_not_significant_is_no_growth():
    rows = [r for s, c in ((1.0, 0.18), (2.0, 0.19), (3.0, 0.16))
            for r in (_row(s, "mpc", 0.2, 1.0), _row(s, "mpc-cbf", c, 1.0))]  # 10, 5, 20 %
    t = ss.scale_trend(rows, "mpc", "mpc-cbf")
    # ranks 2 1 3 against 1 2 3: rho = 1 − 6·2/(3·8) = 0.5; for n = 3 the exact p of |rho| ≥ 0.5 is 4 of 6 orders
    assert t["spearman_rho"] == pytest.approx(0.5) and t["spearman_p"] > 0.05
    assert t["grows_with_scale"] is False


def test_the_rank_correlation_over_every_pair_with_its_p_value():
    # two seeds per scale, reductions 0.1/0.2, 0.4/0.45, 0.8/0.85 % (all within one point): rising with the scale
    rows = [r for s, reds in ((1.0, (0.1, 0.2)), (2.0, (0.4, 0.45)), (3.0, (0.8, 0.85))) for k, red in enumerate(reds)
            for r in (_row(s, "mpc", 1.0, 1.0, seed=k), _row(s, "mpc-cbf", 1.0 - red / 100, 1.0, seed=k))]
    t = ss.scale_trend(rows, "mpc", "mpc-cbf")
    # scale ranks 1.5 1.5 3.5 3.5 5.5 5.5 against reduction ranks 1..6: Pearson's r of the ranks, and its t test
    sx, sy = np.array([1.5, 1.5, 3.5, 3.5, 5.5, 5.5]), np.arange(1.0, 7.0)
    r = float(np.corrcoef(sx, sy)[0, 1])
    p = 2 * student_t.sf(abs(r) * math.sqrt(4 / (1 - r * r)), 4)
    assert (t["pairs"], t["pairs_spearman_rho"], t["pairs_spearman_p"]) == (6, pytest.approx(r), pytest.approx(p))
    assert r == pytest.approx(0.95618, abs=1e-5)
    assert (t["spearman_rho"], t["grows_with_scale"]) == (pytest.approx(1.0), True)  # the three means rise
