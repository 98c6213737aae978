"""The campaign's paired differences from the counterfactual replays, against hand-computed answers.

Tiny tables of runs (observed metric of the controller that flew), closure replays and counterfactual replays
whose answers are computed by hand here: the calibrated counterfactual (the headline), observed vs replay and
counterfactual vs closure replay; and a campaign whose replays are off by a controller-dependent constant, where
only the calibrated counterfactual gives the true effect.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import t

from fieldkit.catalog.campaign import CampaignError, compare_campaign
from fieldkit.catalog.paired import HEADLINE_REASON, calibrated_difference, paired_difference

PAIR = ("mpc", "mpc-cbf")


def _table() -> tuple[list[dict], list[dict]]:
    """Three runs per controller: observed y, closure replay c, the other controller's replay r (effort, N)."""
    table = [("a1", "mpc", 80.0, 79.0, 84.0), ("b1", "mpc-cbf", 95.0, 92.0, 90.0),
             ("b2", "mpc-cbf", 90.0, 88.0, 87.0), ("a2", "mpc", 70.0, 68.0, 73.0),
             ("a3", "mpc", 75.0, 74.5, 80.0), ("b3", "mpc-cbf", 85.0, 84.0, 81.0)]
    runs = [{"run_id": i, "controller": ctl, "effort_field_n": y, "mae_field_m": 0.2} for i, ctl, y, _, _ in table]
    cf = [{"run_id": i, "error": None, "effort_field_n": r, "closure_effort_field_n": c} for i, _, _, c, r in table]
    return runs, cf


def test_the_calibrated_counterfactual_is_the_hand_computed_one():
    """Each controller's replays corrected by its mean closure error over the runs it flew, the interval from the
    scatter of each controller's runs with Welch–Satterthwaite degrees of freedom."""
    runs, cf = _table()
    iv, per_run, bias = calibrated_difference(runs, cf, PAIR, "effort_field_n")
    # closure error c − y: mpc −1, −2, −0.5 (mean −7/6); mpc-cbf −3, −2, −1 (mean −2)
    assert bias == pytest.approx({"mpc": -7 / 6, "mpc-cbf": -2.0})
    # mpc's runs: (r − μ_B) − y = 84 + 2 − 80, ...; mpc-cbf's runs: y − (r − μ_A) = 95 − (90 + 7/6), ...
    assert per_run == pytest.approx((6.0, 95 - 90 - 7 / 6, 90 - 87 - 7 / 6, 5.0, 7.0, 85 - 81 - 7 / 6))
    assert iv.estimate == pytest.approx(53 / 12) and iv.n == 6           # (6 + 5 + 7 + 23/6 + 11/6 + 17/6) / 6
    # z = s + e on mpc's runs (3, 1, 4.5: variance 37/12), s − e on mpc-cbf's (8, 5, 5: variance 3), n_A = n_B
    var = (3 * 37 / 12 + 3 * 3.0) / 36                                   # 73/144
    dof = var**2 / ((3 * 37 / 12 / 36) ** 2 / 2 + (3 * 3.0 / 36) ** 2 / 2)  # 5329 / 1332.5
    assert dof == pytest.approx(5329 / 1332.5)
    half = t.ppf(0.975, dof) * math.sqrt(var)
    assert (iv.lo, iv.hi) == pytest.approx((53 / 12 - half, 53 / 12 + half))
    assert "closure error" in iv.method and "Welch" in iv.method


def test_unequal_groups_weigh_each_correction_by_the_other_controllers_share():
    """Four mpc runs, two mpc-cbf runs: the estimate is mean(s) − (n_A / n) μ_B + (n_B / n) μ_A."""
    runs, cf = _table()
    runs = runs + [{"run_id": "a4", "controller": "mpc", "effort_field_n": 60.0}]
    cf = [c for c in cf if c["run_id"] != "b3"] + [{"run_id": "a4", "effort_field_n": 66.0,
                                                    "closure_effort_field_n": 61.0}]
    iv, _, bias = calibrated_difference(runs, cf, PAIR, "effort_field_n")
    s = [84 - 80, 95 - 90, 90 - 87, 73 - 70, 80 - 75, 66 - 60]           # observed vs replay, B − A
    mu_a, mu_b = (-1 - 2 - 0.5 + 1) / 4, (-3 - 2) / 2
    assert bias == pytest.approx({"mpc": mu_a, "mpc-cbf": mu_b})
    assert iv.estimate == pytest.approx(np.mean(s) - 4 / 6 * mu_b + 2 / 6 * mu_a)
    with pytest.raises(CampaignError, match="at least two runs of each controller.*got 4 of mpc and 1 of mpc-cbf"):
        calibrated_difference(runs, [c for c in cf if c["run_id"] != "b2"], PAIR, "effort_field_n")


def test_a_replay_off_by_a_constant_per_controller_leaves_only_the_calibrated_counterfactual_true():
    """The replay of mpc 0.5 N low, of mpc-cbf 2 N low, on every run: the calibrated counterfactual gives the true
    effect; counterfactual vs closure replay misses it by the difference of the errors (1.5 N) and observed vs replay
    by mpc-cbf's error on mpc's runs and mpc's on mpc-cbf's."""
    rng = np.random.default_rng(7)
    true = {"mpc": rng.uniform(60, 90, 10), "mpc-cbf": None}
    true["mpc-cbf"] = true["mpc"] + rng.normal(3.0, 2.0, 10)            # the effect differs from run to run
    error = {"mpc": -0.5, "mpc-cbf": -2.0}
    flown = ["mpc", "mpc-cbf"] * 5
    runs, cf = [], []
    for i, ctl in enumerate(flown):
        other = PAIR[1] if ctl == PAIR[0] else PAIR[0]
        runs.append({"run_id": f"r{i}", "controller": ctl, "effort_field_n": true[ctl][i], "mae_field_m": 0.2,
                     "disturbance_rms_n": 1.0 + 0.1 * i})
        cf.append({"run_id": f"r{i}", "effort_field_n": true[other][i] + error[other],
                   "closure_effort_field_n": true[ctl][i] + error[ctl]})
    effect = float(np.mean(true["mpc-cbf"] - true["mpc"]))
    cal = calibrated_difference(runs, cf, PAIR, "effort_field_n")[0]
    assert cal.estimate == pytest.approx(effect, abs=1e-12) and cal.holds(effect)
    closure = paired_difference(runs, cf, PAIR, "effort_field_n", "closure")[0]
    assert closure.estimate == pytest.approx(effect - 1.5, abs=1e-12)
    observed = paired_difference(runs, cf, PAIR, "effort_field_n", "observed")[0]
    assert observed.estimate == pytest.approx(effect + (5 * -2.0 - 5 * -0.5) / 10, abs=1e-12)
    res = compare_campaign(runs, PAIR, counterfactuals=[{**c, "mae_field_m": 0.2, "closure_mae_field_m": 0.2}
                                                         for c in cf])
    assert res.headline == "calibrated" and res.calibrated["effort_field_n"].estimate == cal.estimate
    doc = res.to_dict()
    assert doc["headline"]["kind"] == "calibrated" and doc["headline"]["why"] == HEADLINE_REASON
    assert doc["headline"]["effort_field_n"]["estimate"] == cal.estimate
    assert "(calibrated counterfactual)" in res.verdict
    assert ("effort: the closure replay differs from the log by -0.5 N on mpc's 5 runs, -2 N on mpc-cbf's 5 runs "
            "(mean)") in "\n".join(res.notes)


def test_without_replays_the_headline_is_the_adjusted_difference_and_says_why():
    runs, _ = _table()
    rows = [{**r, "mae_field_m": 0.1 + 0.01 * k, "disturbance_rms_n": 1.0 + 0.3 * k} for k, r in enumerate(runs)]
    res = compare_campaign(rows, PAIR)
    assert res.headline == "adjusted" and "(adjusted)" in res.verdict
    assert res.to_dict()["headline"]["why"].startswith("no counterfactual replays")


def test_paired_difference_is_the_other_replay_minus_the_closure_replay_with_a_t_interval():
    """Issue 18's "vs": both sides replayed (same model, same water); the observed side is the second figure."""
    runs = [{"run_id": "a1", "controller": "mpc", "effort_field_n": 80.0},
            {"run_id": "b1", "controller": "mpc-cbf", "effort_field_n": 95.0},
            {"run_id": "b2", "controller": "mpc-cbf", "effort_field_n": 90.0},
            {"run_id": "a2", "controller": "mpc", "effort_field_n": 70.0}]
    # each run's replay of the other controller, and of the one that flew (closure; the log differs by 1-5 N)
    cf = [{"run_id": "a1", "effort_field_n": 83.0, "closure_effort_field_n": 81.0},
          {"run_id": "b1", "effort_field_n": 91.0, "closure_effort_field_n": 92.0},
          {"run_id": "b2", "effort_field_n": 88.0, "closure_effort_field_n": 93.0},
          {"run_id": "a2", "effort_field_n": 71.0, "closure_effort_field_n": 66.0, "error": None}]
    iv, diffs = paired_difference(runs, cf, PAIR, "effort_field_n")
    assert diffs == (2.0, 1.0, 5.0, 5.0)              # B − A: 83 − 81, 92 − 91, 93 − 88, 71 − 66
    half = t.ppf(0.975, 3) * np.std([2, 1, 5, 5], ddof=1) / 2
    assert iv.estimate == 3.25 and (iv.lo, iv.hi) == pytest.approx((3.25 - half, 3.25 + half)) and iv.n == 4
    assert "closure replay" in iv.method
    obs, obs_diffs = paired_difference(runs, cf, PAIR, "effort_field_n", "observed")
    assert obs_diffs == (3.0, 4.0, 2.0, 1.0)           # B − A with the observed side: 83 − 80, 95 − 91, ...
    assert obs.estimate == 2.5 and "observed" in obs.method
    no_closure = [{k: v for k, v in c.items() if k != "closure_effort_field_n"} for c in cf[:2]] + cf[2:]
    assert paired_difference(runs, no_closure, PAIR, "effort_field_n")[1] == (5.0, 5.0)
    with pytest.raises(CampaignError, match="at least two runs with a counterfactual"):
        paired_difference(runs, [{"run_id": "a1", "effort_field_n": 1.0, "closure_effort_field_n": 1.0},
                                 {"run_id": "b1", "error": "no thrust"}], PAIR, "effort_field_n")
    with pytest.raises(CampaignError, match="'closure' or 'observed'"):
        paired_difference(runs, cf, PAIR, "effort_field_n", "logged")
