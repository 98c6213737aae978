"""The reproduction's parts: the sweep and baseline rows of the table, its number formats, and a small real
``reproduce`` (the PD baseline only, 2 s runs: well under a second once imported).

Every expected figure is written out by hand from the inputs (signs flipped for a reduction shown as a
change, intervals swapped with the sign, means and ranges over the seeds); the reproduction's single runs
are checked against ``simulate`` called here directly.
"""

from __future__ import annotations

import json

import pytest

from fieldkit.control import make_controller
from fieldkit.errors import ConfigError
from fieldkit.metrics import tracking_metrics
from fieldkit.recording.store import load_recording
from fieldkit.sim import get_scenario, simulate
from fieldkit.study import paper
from fieldkit.study.paper import format_table, paper_table, reproduce

SUMMARY = {"mean_mae_reduction_pct": 18.0, "mean_effort_increase_pct": 7.5, "fraction_cbf_better": 0.9,
           "pairs": 20, "better": 17, "sign_test_p": 0.0026, "mae_reduction": {"ci95": [12.0, 24.0]},
           "trend": {"scales": 4, "pairs": 20, "spearman_rho": 0.8, "spearman_p": 0.2, "pairs_spearman_rho": 0.5,
                     "pairs_spearman_p": 0.03, "slope_pct_per_scale": 4.5, "at_smallest_scale_pct": 10.0,
                     "at_largest_scale_pct": 25.0, "largest_pct": 26.0, "scale_of_largest": 2.2},
           "seed_spread": {"mean_mae_reduction_pct": {"n": 2, "mean": 18.0, "min": 15.0, "max": 21.0},
                           "mean_effort_increase_pct": {"n": 2, "mean": 7.5, "min": 7.0, "max": 8.0},
                           "fraction_better": {"n": 2, "mean": 0.9, "min": 0.8, "max": 1.0},
                           "spearman_rho": {"n": 2, "mean": 0.8, "min": 0.6, "max": 1.0},
                           "slope_pct_per_scale": {"n": 2, "mean": 4.5, "min": 4.0, "max": 5.0}},
           "versus_baseline": {"mpc-cbf": {"mean_mae_reduction_pct": 18.0},
                               "mpc-stiff": {"mean_mae_reduction_pct": 30.0, "mean_effort_increase_pct": 12.0,
                                             "seed_spread": {"mean_mae_reduction_pct":
                                                             {"n": 2, "mean": 30.0, "min": 25.0, "max": 35.0},
                                                             "mean_effort_increase_pct":
                                                             {"n": 2, "mean": 12.0, "min": 11.0, "max": 13.0}}}}}
SINGLE = {"mpc": {"mae_m": 0.30, "effort_n": 50.0}, "mpc-cbf": {"mae_m": 0.24, "effort_n": 55.0},
          "mpc-stiff": {"mae_m": 0.15, "effort_n": 60.0}}
SEEDS = {"mpc": [{"seed": 0, "mae_m": 0.30, "effort_n": 50.0}, {"seed": 1, "mae_m": 0.20, "effort_n": 40.0}],
         "mpc-cbf": [{"seed": 0, "mae_m": 0.24, "effort_n": 55.0}, {"seed": 1, "mae_m": 0.19, "effort_n": 46.0}],
         "mpc-stiff": [{"seed": 0, "mae_m": 0.15, "effort_n": 60.0}, {"seed": 1, "mae_m": 0.12, "effort_n": 52.0}]}


def _rows() -> dict[str, dict[str, object]]:
    return {r["quantity"]: r for r in paper_table(SINGLE, SUMMARY, SEEDS)}


def _row(rows: dict[str, dict[str, object]], quantity: str) -> tuple[object, ...]:
    r = rows[quantity]
    return r["paper"], r["fieldkit"], r["min"], r["max"], r["n"], r["unit"]


def test_the_sweep_rows_show_the_summary_signed_as_changes_with_their_spread_over_the_seeds():
    rows = _rows()
    assert _row(rows, "sweep: mean MAE change, MPC-CBF vs MPC") == (-17.82, -18.0, -21.0, -15.0, 2, "%")
    # the interval of a reduction [12, 24] is a change of [-24, -12]: low and high swap with the sign
    assert _row(rows, "sweep: 95 % interval of that mean over the pairs, low") == (None, -24.0, None, None, None, "%")
    assert _row(rows, "sweep: 95 % interval of that mean over the pairs, high") == (None, -12.0, None, None, None, "%")
    assert _row(rows, "sweep: mean effort change, MPC-CBF vs MPC") == (7.78, 7.5, 7.0, 8.0, 2, "%")
    assert _row(rows, "sweep: fraction of points where MPC-CBF has the lower MAE") == (None, 0.9, 0.8, 1.0, 2, "1")
    assert _row(rows, "sweep: independent (scale, seed) pairs where MPC-CBF has the lower MAE") == \
        (None, 17.0, None, None, None, "of 20 pairs")
    assert _row(rows, "sweep: sign-test p-value of that count") == (None, 0.0026, None, None, None, "1")
    assert _row(rows, "sweep: Spearman rho of the MAE reduction vs scale (means per scale)") == \
        (None, 0.8, 0.6, 1.0, 2, "1 (4 scales)")
    assert _row(rows, "sweep: p-value of that rho") == (None, 0.2, None, None, None, "1")
    assert _row(rows, "sweep: Spearman rho over every independent pair") == (None, 0.5, None, None, None,
                                                                             "1 (20 pairs)")
    assert _row(rows, "sweep: p-value of that rho over every pair") == (None, 0.03, None, None, None, "1")
    assert _row(rows, "sweep: slope of the MAE reduction vs scale") == (None, 4.5, 4.0, 5.0, 2, "% per unit scale")
    # a spread over no seeds is no spread, over one seed no range
    none = {"slope_pct_per_scale": {"n": 0, "mean": None, "min": None, "max": None},
            "spearman_rho": {"n": 1, "mean": 0.3, "min": 0.3, "max": 0.3}}
    few = {r["quantity"]: r for r in paper_table({}, {"trend": {"slope_pct_per_scale": 4.5, "spearman_rho": 0.3},
                                                      "seed_spread": none}, None)}
    assert _row(few, "sweep: slope of the MAE reduction vs scale")[1:5] == (4.5, None, None, None)
    assert _row(few, "sweep: Spearman rho of the MAE reduction vs scale (means per scale)")[1:5] == (0.3, None,
                                                                                                 None, 1)
    assert _row(rows, "sweep: MAE change at the smallest scale")[1] == -10.0
    assert _row(rows, "sweep: MAE change at the largest scale")[1] == -25.0
    assert _row(rows, "sweep: largest MAE reduction over the scales")[1] == 26.0
    assert _row(rows, "sweep: scale of the largest MAE reduction")[1:] == (2.2, None, None, None, "1")


def test_the_extra_controllers_get_their_own_rows_against_mpc():
    rows = _rows()
    assert _row(rows, "single run: MAE, stiff NMPC") == (None, pytest.approx(0.135), 0.12, 0.15, 2, "m")
    assert _row(rows, "single run: effort, stiff NMPC") == (None, 56.0, 52.0, 60.0, 2, "N")
    # per seed: (0.15 - 0.30) / 0.30 = -50 %, (0.12 - 0.20) / 0.20 = -40 %
    assert _row(rows, "single run: MAE change, stiff NMPC vs MPC") == (None, pytest.approx(-45.0),
                                                                       pytest.approx(-50.0), pytest.approx(-40.0),
                                                                       2, "%")
    assert _row(rows, "sweep: mean MAE change, stiff NMPC vs MPC") == (None, -30.0, -35.0, -25.0, 2, "%")
    assert _row(rows, "sweep: mean effort change, stiff NMPC vs MPC") == (None, 12.0, 11.0, 13.0, 2, "%")
    assert not any("MPC-CBF vs MPC" in q and q.startswith("sweep: mean MAE change, MPC-CBF vs MPC ")
                   for q in rows)
    assert sum(q.startswith("sweep: mean MAE change") for q in rows) == 2  # MPC-CBF once, stiff NMPC once
    assert not any("single run: MAE, MPC-CBF vs" in q or "single run: MAE, mpc" in q for q in rows)
    unknown = {r["quantity"] for r in paper_table({**SINGLE, "my-ctrl": {"mae_m": 0.5}},
                                                  {"versus_baseline": {"my-ctrl": {"mean_mae_reduction_pct": 1.0}}},
                                                  None)}
    assert "single run: MAE, my-ctrl" in unknown and "single run: MAE change, my-ctrl vs MPC" in unknown
    assert "sweep: mean MAE change, my-ctrl vs MPC" in unknown
    # every extra controller keeps its rows, in the order given
    assert [q for q in unknown if q.startswith("single run: MAE, ")] and \
        {"single run: MAE, stiff NMPC", "single run: effort, stiff NMPC", "single run: MAE, my-ctrl"} <= unknown


def test_a_change_needs_both_numbers_and_a_non_zero_base():
    assert paper._change(None, 0.3) is None and paper._change(0.3, None) is None and paper._change(0.3, 0.0) is None
    assert paper._change(0.3, 0.2) == pytest.approx(50.0)
    assert paper._neg(None) is None and paper._neg(2.5) == -2.5


def test_a_single_run_change_needs_both_runs_and_a_non_zero_mpc():
    seeds = {"mpc": [{"seed": 0, "mae_m": 0.0, "effort_n": 50.0}, {"seed": 1, "mae_m": 0.2, "effort_n": 40.0}],
             "mpc-cbf": [{"seed": 0, "mae_m": 0.1, "effort_n": 55.0}, {"seed": 2, "mae_m": 0.1, "effort_n": 1.0}]}
    rows = {r["quantity"]: r for r in paper_table({"mpc": {}, "mpc-cbf": {}}, {}, seeds)}
    # seed 0: MPC's MAE is 0, no change; seed 2 has no MPC run: nothing to pair with; only seed 1's is left
    mae = rows["single run: MAE change, MPC-CBF vs MPC"]
    assert (mae["fieldkit"], mae["n"], mae["min"]) == (None, None, None)
    effort = rows["single run: effort change, MPC-CBF vs MPC"]
    assert (effort["fieldkit"], effort["n"]) == (pytest.approx(10.0), 1)
    alone = {r["quantity"]: r for r in paper_table({"mpc-cbf": {"mae_m": 0.2}}, {}, None)}
    assert alone["single run: MAE change, MPC-CBF vs MPC"]["fieldkit"] is None
    assert alone["single run: MAE, MPC"]["fieldkit"] is None and alone["single run: MAE, MPC"]["n"] is None
    assert alone["single run: MAE, MPC-CBF"]["fieldkit"] == 0.2
    empty = {r["quantity"]: r for r in paper_table({}, {}, None)}
    assert empty["sweep: 95 % interval of that mean over the pairs, low"]["fieldkit"] is None
    assert empty["sweep: independent (scale, seed) pairs where MPC-CBF has the lower MAE"]["unit"] == "of None pairs"
    assert empty["single run: effort, MPC"]["unit"] == "N"


@pytest.mark.parametrize(("value", "unit", "quantity", "text"), [
    (None, "m", "", "—"), (0.000123456, "1", "sweep: sign-test p-value of that count", "0.00012"), (0.000123456, "1", "", "0.000"),
    (17.0, "of 20 pairs", "", "17"), (-4.0, "%", "", "-4.00"), (4.0, "% per unit scale", "", "+4.00"),
    (12.3456, "N", "", "12.35"), (-12.3456, "N", "", "-12.35"), (9.87654, "N", "", "9.877"), (10.0, "m", "", "10.00"),
    (-0.5, "m", "", "-0.500")])
def test_each_kind_of_number_has_its_format(value, unit, quantity, text):
    assert paper._fmt(value, unit, quantity) == text


def test_the_printed_table_aligns_its_columns_under_the_longest_quantity():
    table = [{"quantity": "a", "paper": 1.0, "fieldkit": 2.0, "unit": "m", "min": None, "max": None},
             {"quantity": "a longer one", "paper": None, "fieldkit": -3.0, "unit": "%", "min": -4.0, "max": -2.0},
             {"quantity": "p-value", "paper": None, "fieldkit": 0.000123, "unit": "1", "min": 0.0001, "max": 0.00034},
             {"quantity": "half", "paper": None, "fieldkit": 1.0, "unit": "m", "min": 0.5, "max": None}]
    text = format_table({"table": table, "single_settings": {"seeds": [3]},
                         "sweep_settings": {"scales": [2.0, 0.5], "seeds": [3], "controllers": ["mpc"],
                                            "duration_s": 12.5}})
    lines = text.splitlines()
    assert lines[0] == f"{'quantity':12s}  {'paper':>8s}  {'fieldkit':>9s}  {'over seeds (min … max)':>22s}  unit"
    assert lines[1] == f"{'a':12s}  {'1.000':>8s}  {'2.000':>9s}  {'':>22s}  m"
    assert lines[2] == f"a longer one  {'—':>8s}  {'-3.00':>9s}  {'-4.00 … -2.00':>22s}  %"
    assert lines[3] == f"{'p-value':12s}  {'—':>8s}  {'0.00012':>9s}  {'0.0001 … 0.00034':>22s}  1"
    assert lines[4] == f"{'half':12s}  {'—':>8s}  {'1.000':>9s}  {'':>22s}  m"  # a range needs both ends
    assert lines[5].startswith("sweep: 2 scales 0.5–2 × seeds [3] ") and ", 12.5 s runs;" in lines[5]


SCENARIO = get_scenario("paper")


def test_a_small_reproduction_stores_its_runs_and_its_table(tmp_path):
    out = tmp_path / "repro"
    seen: list[float] = []
    result = reproduce(out, seed=3, seeds=2, controllers=("baseline",), scales="1.0,2.0", duration_s=2.0,
                       progress=seen.append)
    # each seed's single run is `simulate --seed k` at scale 1
    truth = [tracking_metrics(simulate(make_controller("baseline"), SCENARIO, duration_s=2.0, seed=k)) for k in (3, 4)]
    runs = result["single_seeds"]["baseline"]
    assert [r["seed"] for r in runs] == [3, 4]
    assert [r["mae_m"] for r in runs] == pytest.approx([m.mae_m for m in truth])
    assert [r["effort_n"] for r in runs] == pytest.approx([m.effort_n for m in truth])
    assert [r["relaxed_steps"] for r in runs] == [0, 0]
    # the first seed's run is stored, with its full metrics
    assert result["single"]["baseline"]["mae_m"] == pytest.approx(truth[0].mae_m)
    assert result["single"]["baseline"]["samples"] == truth[0].samples and "t_start_s" not in result["single"]["baseline"]
    stored = load_recording(out / "single" / "baseline")
    assert tracking_metrics(stored).mae_m == pytest.approx(truth[0].mae_m)
    assert (stored.meta["controller"], stored.meta["seed"], stored.meta["scale"]) == ("baseline", 3, 1.0)
    assert result["single"]["baseline"]["relaxed_steps"] == 0
    assert sorted(p.name for p in (out / "single").iterdir()) == ["baseline"]
    assert result["single_settings"] == {"scenario": "paper", "scale": 1.0, "seed": 3, "seeds": [3, 4],
                                         "duration_s": 2.0}
    assert result["sweep_settings"] == {"scales": [1.0, 2.0], "seeds": [3, 4], "controllers": ["baseline"],
                                        "duration_s": 2.0, "scenario": "paper"}
    assert result["sweep"]["controllers"]["baseline"]["runs"] == 4 and result["quick"] is False
    row = {r["quantity"]: r for r in result["table"]}["single run: MAE, PD baseline"]
    assert (row["fieldkit"], row["min"], row["max"], row["n"]) == pytest.approx(
        (sum(m.mae_m for m in truth) / 2, min(m.mae_m for m in truth), max(m.mae_m for m in truth), 2))
    # 2 single runs then 4 sweep runs, each reported once as it ends
    assert seen == pytest.approx([1 / 6, 2 / 6, 2 / 6, 3 / 6, 4 / 6, 5 / 6, 1.0])
    saved = json.loads((out / "result.json").read_text())
    assert saved["kind"] == "reproduce" and saved["single_seeds"] == json.loads(json.dumps(result["single_seeds"]))
    assert (out / "sweep" / "result.json").is_file()
    again = reproduce(out, seed=3, seeds=2, controllers=("baseline",), scales="1.0,2.0", duration_s=2.0)
    assert again["single_seeds"] == result["single_seeds"]  # a rerun into its own folder is allowed, same answer
    # an earlier reproduction whose sweep folder is no longer fieldkit's is refused before any run
    marker = next(p for p in (out / "sweep").iterdir() if p.name.startswith("."))
    import shutil

    shutil.rmtree(marker) if marker.is_dir() else marker.unlink()
    (out / "sweep" / "thesis.tex").write_text("mine")
    before = (out / "single" / "baseline" / "meta.json").stat().st_mtime_ns
    with pytest.raises(ConfigError, match="sweep"):
        reproduce(out, seed=3, seeds=2, controllers=("baseline",), scales="1.0,2.0", duration_s=2.0)
    assert (out / "single" / "baseline" / "meta.json").stat().st_mtime_ns == before


def test_quick_sweeps_three_scales_and_the_seeds_must_be_a_count(tmp_path):
    quick = reproduce(tmp_path / "q", seeds=1, controllers=("baseline",), quick=True, duration_s=2.0)
    assert quick["sweep_settings"]["scales"] == [0.7, 1.6, 2.5] and quick["quick"] is True
    assert quick["single_settings"]["seeds"] == [0] and quick["sweep_settings"]["seeds"] == [0]
    assert paper.QUICK_SCALES == "0.7:2.5:3" and paper.SCALES == "0.7:2.5:10" and paper.SEEDS == 5
    full = reproduce(tmp_path / "f", seeds=1, controllers=("baseline",), duration_s=2.0)
    assert full["sweep_settings"]["scales"] == pytest.approx([0.7 + 0.2 * k for k in range(10)])
    assert full["quick"] is False
    for bad in (0, -1, True, 2.0, "3"):
        with pytest.raises(ConfigError, match=f"the number of seeds must be an integer of at least 1, got {bad!r}"):
            reproduce(tmp_path / "bad", seeds=bad, controllers=("baseline",), duration_s=2.0)
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ConfigError, match="unknown controller|controller"):
        reproduce(tmp_path / "bad2", seeds=1, controllers=("warp",), duration_s=2.0)


def test_a_reproduction_refuses_a_sweep_folder_that_is_not_fieldkits(tmp_path):
    out = tmp_path / "r"
    (out / "sweep").mkdir(parents=True)
    (out / "sweep" / "thesis.tex").write_text("mine")
    with pytest.raises(ConfigError, match="sweep"):
        reproduce(out, seeds=1, controllers=("baseline",), duration_s=2.0)
    assert (out / "sweep" / "thesis.tex").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir()) == ["sweep"]  # refused before any run: nothing else written
