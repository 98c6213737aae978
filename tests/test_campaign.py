"""``fieldkit campaign``: the statistics against hand-computed and independent answers, and the report's numbers.

The bootstrap, the water-adjusted regression and the trend are pinned on
small data whose answer is known without the code under test (an exactly
linear campaign, scipy's ``linregress``, a hand-computed mean difference);
the report is checked end to end on the seeded in-test campaign: every number
the HTML and the Markdown show is the number its JSON holds, which is the
number the comparison computed, and the ``.rrd`` holds every run under its
own entity path.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path

import campaignkit
import numpy as np
import pytest

from fieldkit.catalog.campaign import (
    CampaignError,
    adjusted_difference,
    bootstrap_difference,
    compare_campaign,
    parameter_trend,
)
from fieldkit.catalog.db import list_runs
from fieldkit.catalog.outputs import run_campaign
from fieldkit.catalog.paired import HEADLINE_REASON

ROOT = Path(__file__).resolve().parents[1]


def test_bootstrap_is_seeded_and_brackets_the_hand_computed_difference():
    a, b = [1.0, 2.0, 3.0, 4.0], [2.0, 3.5, 4.0, 6.5]
    iv = bootstrap_difference(a, b, seed=3)
    assert iv.estimate == pytest.approx((16.0 - 10.0) / 4)       # mean(b) − mean(a) = 1.5
    assert iv.lo < 1.5 < iv.hi and iv.n == 8
    assert bootstrap_difference(a, b, seed=3) == iv and bootstrap_difference(a, b, seed=4) != iv
    # the interval is no wider than the span of all resampled differences: max(b) − min(a), min(b) − max(a)
    assert -2.0 <= iv.lo and iv.hi <= 5.5
    with pytest.raises(CampaignError, match="at least two runs per controller"):
        bootstrap_difference([1.0], b)


def test_adjusted_difference_removes_the_water_that_the_raw_average_mixes_in():
    """B is 0.05 m better at equal water but flew the rough days: the raw average says B is worse."""
    level = np.array([0.5, 0.7, 0.9, 1.1, 1.5, 1.8, 2.0, 2.2])
    is_b = np.array([0, 0, 0, 0, 1, 1, 1, 1], bool)
    mae = 0.1 + 0.1 * level - 0.05 * is_b                       # exactly linear: the answer is exact
    adj, slope = adjusted_difference(mae, is_b, level)
    assert adj.estimate == pytest.approx(-0.05, abs=1e-12) and slope == pytest.approx(0.1, abs=1e-12)
    assert adj.hi - adj.lo == pytest.approx(0.0, abs=1e-9)      # no residual: a zero-width interval
    raw = bootstrap_difference(mae[~is_b], mae[is_b], seed=0)
    assert raw.estimate == pytest.approx(0.1 * (level[is_b].mean() - level[~is_b].mean()) - 0.05)
    assert raw.estimate > 0 > adj.estimate                      # the sign flips once the water is accounted for


def test_adjusted_interval_is_the_hc1_interval_computed_by_hand():
    rng = np.random.default_rng(5)
    level = rng.uniform(0.4, 2.0, 12)
    is_b = np.arange(12) % 2 == 0
    y = 0.1 + 0.1 * level - 0.03 * is_b + rng.normal(0, 0.01, 12)
    adj, _ = adjusted_difference(y, is_b, level)
    X = np.column_stack([np.ones(12), is_b, level])
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    e = y - X @ beta
    bread = np.linalg.inv(X.T @ X)
    cov = bread @ (X.T * e**2) @ X @ bread * 12 / 9              # HC1: n / (n − k)
    from scipy.stats import t

    half = t.ppf(0.975, 9) * np.sqrt(cov[1, 1])
    assert adj.estimate == pytest.approx(beta[1], rel=1e-10)
    assert (adj.lo, adj.hi) == pytest.approx((beta[1] - half, beta[1] + half), rel=1e-10)


def test_trend_is_scipy_linregress():
    from scipy.stats import linregress, t

    days = np.array([0.0, 0.1, 1.0, 1.1, 2.0, 2.2, 3.0])
    d11 = 6.0 + 0.6 * days + np.array([0.1, -0.2, 0.05, 0.15, -0.1, 0.0, 0.08])
    tr = parameter_trend("d11", days, d11)
    ref = linregress(days, d11)
    assert tr.slope_per_day.estimate == pytest.approx(ref.slope, rel=1e-10)
    assert tr.intercept == pytest.approx(ref.intercept, rel=1e-10)
    half = t.ppf(0.975, 5) * ref.stderr
    assert (tr.slope_per_day.lo, tr.slope_per_day.hi) == pytest.approx((ref.slope - half, ref.slope + half))
    assert tr.slope_per_day.excludes_zero
    flat = parameter_trend("d11", days, 6.0 + (d11 - 6.0 - 0.6 * days))
    assert not flat.slope_per_day.excludes_zero


def _row(i: int, controller: str, day: float, d11: float | None = None, **kw) -> dict:
    base = {"run_id": f"r{i:02d}", "controller": controller, "start_utc": datetime(2026, 6, 15, tzinfo=UTC)
            + timedelta(days=day), "mae_field_m": 0.2 + 0.01 * i, "effort_field_n": 80.0 + i,
            "disturbance_rms_n": 1.0 + 0.1 * i, "identified": d11 is not None, "error": None}
    if d11 is not None:
        for p in ("m11", "m22", "m33", "d11", "d22", "d33"):
            v = d11 if p == "d11" else 1.0
            base.update({p: v, f"{p}_std": 0.1, f"{p}_lo": v - 0.2, f"{p}_hi": v + 0.2})
    return {**base, **kw}


def test_a_significant_drift_is_a_finding_that_says_by_how_much_and_why():
    rows = [_row(i, "mpc" if i % 2 else "mpc-cbf", day=i / 2) for i in range(8)]
    rows += [_row(10 + k, "excitation", day=k, d11=6.0 * (1 + 0.1 * k) + 0.02 * (-1) ** k) for k in range(4)]
    res = compare_campaign(rows, ("mpc", "mpc-cbf"), trend=True)
    (finding,) = res.findings
    assert finding["topic"] == "d11" and finding["kind"] == "parameter-trend"
    assert finding["detail"].startswith("d11 rose 30 % over 3.0 days: hull fouling or payload?")
    assert {t.name for t in res.trends} == {"m11", "m22", "m33", "d11", "d22", "d33"}
    with pytest.raises(CampaignError, match="no measured run of controller 'baseline'"):
        compare_campaign(rows, ("mpc", "baseline"))


@pytest.fixture(scope="module")
def campaign_catalog(tmp_path_factory):
    _, manifest = campaignkit.shared(tmp_path_factory)
    return campaignkit.shared_catalog(tmp_path_factory), manifest


def _shown(text: str) -> dict[str, str]:
    return dict(re.findall(r'<span class="num" data-key="([^"]+)">([^<]*)</span>', text))


def test_the_campaign_report_shows_the_numbers_of_its_json_and_of_the_comparison(campaign_catalog, tmp_path):
    db, manifest = campaign_catalog
    out = tmp_path / "report"
    res = run_campaign(db, ("mpc", "mpc-cbf"), out, truth=manifest["true_effect"])
    data = json.loads((out / "report.json").read_text())
    numbers = data["numbers"]
    adj, raw = res.adjusted["mae_field_m"], res.unadjusted["mae_field_m"]
    assert numbers["adjusted.mae_field_m.estimate"] == adj.estimate and numbers["adjusted.mae_field_m.lo"] == adj.lo
    assert numbers["unadjusted.mae_field_m.hi"] == raw.hi and numbers["unadjusted.effort_field_n.n"] == 4
    assert numbers["truth.mae_m"] == manifest["true_effect"]["mae_m"]
    assert data["data"]["adjusted"]["mae_field_m"]["estimate"] == adj.estimate
    per_run = {r["run_id"]: r for r in list_runs(db)}
    for r in res.runs:
        assert numbers[f"runs.{r['run_id']}.mae_field_m"] == per_run[r["run_id"]]["mae_field_m"]
    html = (out / "report.html").read_text()
    shown = _shown(html)
    assert set(shown) == set(numbers)
    digits = {"mae_field_m": 4, "effort_field_n": 2, "disturbance_rms_n": 3, "current_speed_mps": 3, "mae_m": 4,
              "effort_n": 2}
    for key, text in shown.items():
        value = numbers[key]
        if value is None:
            assert text == "–"
        elif isinstance(value, int):
            assert text == str(value)
        else:
            d = digits[next(k for k in digits if f".{k}" in key)] if key.startswith(("runs.", "truth.")) else (
                4 if "mae" in key else 2)
            assert float(text) == pytest.approx(value, abs=0.51 * 10 ** -d), key
    md = (out / "report.md").read_text()
    assert f"{adj.estimate:+.4f}" in md and f"{raw.estimate:+.4f}" in md and f"{adj.estimate:+.4f}" in html
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "campaign_effort.png", "campaign_error.png", "campaign_map.png", "campaign_water.png"]


def test_the_campaign_rrd_holds_every_run_under_its_own_entity_path(campaign_catalog, tmp_path):
    from rerun.chunk import RrdReader

    db, _ = campaign_catalog
    res = run_campaign(db, ("mpc", "mpc-cbf"), tmp_path / "r")
    df = RrdReader(str(tmp_path / "r" / "campaign.rrd")).stream().collect().reader(index="bag_time").to_pandas()
    entities = {c.split(":")[0] for c in df.columns}
    for r in res.runs:
        assert f"/map/{r['controller']}/{r['run_id']}/vessel" in entities
    assert len(res.runs) == 5


def test_campaign_where_is_read_only_and_a_bad_pair_is_one_line(campaign_catalog, tmp_path):
    db, _ = campaign_catalog
    for args, message in ((["--where", "true); DROP TABLE runs; SELECT (1"], "one SQL statement"),
                          (["--compare", "mpc"], "two different controllers"),
                          (["--compare", "mpc,baseline"], "no measured run of controller 'baseline'")):
        res = subprocess.run([sys.executable, "-m", "fieldkit", "campaign", str(db), "--out", str(tmp_path / "o"),
                              *args], capture_output=True, text=True, cwd=ROOT)
        assert res.returncode == 2 and message in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert len(list_runs(db)) == 6
    res = subprocess.run([sys.executable, "-m", "fieldkit", "campaign", str(db), "--out", str(tmp_path / "o"),
                          "--where", "format <> 'ros1'", "--json"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout)
    assert all(r["format"] != "ros1" for r in got["runs"]) and len(got["runs"]) == 4


def test_each_runs_counterfactual_is_the_other_controller_on_its_water(campaign_catalog, tmp_path):
    """The replay of the controller that did not fly, on the run's reconstructed water, against the campaign's
    truth (that controller simulated on the same water); the paired differences (the calibrated counterfactual,
    the verdict's, and beside it vs the closure replay and vs the observed run) are the report's numbers."""
    from fieldkit.catalog.counterfactual import replay_counterfactuals

    db, manifest = campaign_catalog
    res = compare_campaign(list_runs(db), ("mpc", "mpc-cbf"))
    cf = replay_counterfactuals(res.runs, ("mpc", "mpc-cbf"), db, workers=1)
    truth = {r["name"]: r["truth"] for r in manifest["runs"]}
    source = {r["run_id"]: Path(r["source_path"]).name.split(".")[0] for r in res.runs}
    complete = {r["name"] for r in manifest["runs"] if not r["truncated"]}
    assert len(cf) == 4 and all(c["error"] is None for c in cf)  # every compared run with thrust, none without
    checked = 0
    for c in cf:  # 30-s runs: a 15-s window, so the replay is held to 4 % (effort) and 8 % (MAE) of the truth
        name = source[c["run_id"]]
        if name not in complete:  # a truncated bag: its window ends early, the truth's does not
            continue
        true = truth[name][c["other"]]
        assert c["effort_field_n"] == pytest.approx(true["effort_n"], rel=0.04), name
        assert c["mae_field_m"] == pytest.approx(true["mae_m"], rel=0.08), name
        checked += 1
    assert checked == sum(source[c["run_id"]] in complete for c in cf) >= 3
    paired = compare_campaign(list_runs(db), ("mpc", "mpc-cbf"), counterfactuals=cf)
    assert paired.vs_closure["effort_field_n"].n == paired.vs_log["effort_field_n"].n == 4
    assert paired.headline == "calibrated" and paired.calibrated["effort_field_n"].n == 4
    assert "(calibrated counterfactual)" in paired.verdict
    mae = paired.calibrated["mae_field_m"]
    assert f"{mae.estimate:+.4f} m, 95 % interval [{mae.lo:+.4f}, {mae.hi:+.4f}] m" in paired.verdict
    for kind in ("calibrated", "vs_closure"):
        assert getattr(paired, kind)["effort_field_n"].holds(manifest["true_effect"]["effort_n"]), kind
        assert getattr(paired, kind)["mae_field_m"].holds(manifest["true_effect"]["mae_m"]), kind
    out = tmp_path / "r"
    run_campaign(db, ("mpc", "mpc-cbf"), out, counterfactual=True)
    doc = json.loads((out / "report.json").read_text())
    numbers = doc["numbers"]
    for kind in ("calibrated", "vs_closure", "vs_log"):
        for key in ("effort_field_n", "mae_field_m"):
            assert numbers[f"{kind}.{key}.estimate"] == getattr(paired, kind)[key].estimate
            assert doc["data"][kind][key]["estimate"] == getattr(paired, kind)[key].estimate
    # which difference is the headline, and why, in the JSON and on the page
    assert doc["data"]["headline"]["kind"] == "calibrated" and doc["data"]["headline"]["why"] == HEADLINE_REASON
    md = (out / "report.md").read_text()
    assert "calibrated counterfactual (headline)" in md and HEADLINE_REASON in md


def _no_drift() -> list[dict]:
    """d11 per run of no-drift campaigns (true d11 = 6.0), each run through the catalog's steps
    (scripts/bench_catalog.py --null-direct: simulated, written as an MCAP with odometry noise, read, identified)."""
    return json.loads((ROOT / "tests" / "data" / "d11_no_drift.json").read_text())["campaigns"]


def test_the_no_drift_trend_interval_holds_zero_in_at_least_90_percent_of_seeds():
    camps = _no_drift()
    assert len(camps) == 100 and all(len(c["d11"]) == 6 for c in camps)
    held = [not parameter_trend("d11", c["days"], c["d11"]).slope_per_day.excludes_zero for c in camps]
    assert np.mean(held) >= 0.90
    # campaigns of six runs drawn (seeded) from all the runs' estimates: the coverage of the nominal 95 %
    # interval, neither too narrow (a z quantile in place of the t of n − 2 = 4 dof gives 87 % here) nor needlessly wide
    pool = np.array([v for c in camps for v in c["d11"]])
    rng = np.random.default_rng(19)
    days = camps[0]["days"]
    draws = rng.choice(pool, (2000, 6))
    cover = np.mean([not parameter_trend("d11", days, y).slope_per_day.excludes_zero for y in draws])
    assert 0.925 <= cover <= 0.975


def test_a_drift_of_ten_percent_a_day_is_found_in_the_same_campaigns():
    """d11 = 6.0 (1 + 0.10 day), the same runs' estimation errors: the interval excludes zero, above zero."""
    camps = _no_drift()
    found = []
    for c in camps:
        d11 = [v + 0.6 * d for v, d in zip(c["d11"], c["days"])]
        s = parameter_trend("d11", c["days"], d11).slope_per_day
        found.append(s.lo > 0)
    assert np.mean(found) >= 0.95


def test_runs_simulated_together_equal_the_runs_simulated_one_at_a_time(tmp_path):
    """make_campaign steps a chunk of runs in lockstep (controllers batched): every run keeps its own seed, water
    and parameters, so the truth and the recordings equal a campaign simulated one run at a time."""
    from fieldkit.catalog.synthetic import CampaignSpec, make_campaign
    from fieldkit.errors import ConfigError
    from fieldkit.io.importer import open_recording

    spec = CampaignSpec(runs=4, days=2, duration_s=20.0, seed=11, ident_every=3, no_thrust_every=0,
                        truncate=False, split=False)
    alone = make_campaign(tmp_path / "alone", spec, chunk=1)
    together = make_campaign(tmp_path / "together", spec)
    assert [r["kind"] for r in together["runs"]] == ["identification", "tracking", "tracking", "identification"]
    for a, b in zip(alone["runs"], together["runs"]):
        assert (a["name"], a["scale"], a["seed"], a["d11"]) == (b["name"], b["scale"], b["seed"], b["d11"])
        for name, metrics in a["truth"].items():
            assert b["truth"][name] == pytest.approx(metrics, rel=1e-9, abs=1e-12), (a["name"], name)
    for path in sorted((tmp_path / "alone").glob("run*")):
        x = open_recording(path).table("state")
        y = open_recording(tmp_path / "together" / path.name).table("state")
        assert x.index.equals(y.index) and np.allclose(x.to_numpy(), y.to_numpy(), rtol=0, atol=1e-9), path.name
    assert together["true_effect"]["effort_n"] == pytest.approx(alone["true_effect"]["effort_n"], rel=1e-9)
    with pytest.raises(ConfigError, match="chunk"):
        make_campaign(tmp_path / "none", spec, chunk=0)
