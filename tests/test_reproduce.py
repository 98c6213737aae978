"""fieldkit reproduce: single runs stored as recordings, the sweep folder, the table against the paper."""

from __future__ import annotations

import pytest

from fieldkit.cli import main
from fieldkit.metrics import tracking_metrics
from fieldkit.recording.store import load_recording
from fieldkit.results.files import read_result
from fieldkit.study.paper import format_table, paper_table, reproduce


def test_paper_column_holds_the_papers_numbers_and_changes_are_signed():
    single = {"mpc": {"mae_m": 0.30, "effort_n": 50.0, "samples": 1000},
              "mpc-cbf": {"mae_m": 0.24, "effort_n": 55.0, "samples": 1000},
              "mpc-stiff": {"mae_m": 0.15, "effort_n": 60.0, "samples": 1000}}
    summary = {"mean_mae_reduction_pct": 18.0, "mean_effort_increase_pct": 7.0, "fraction_cbf_better": 0.96,
               "trend": {"spearman_rho": 0.8, "slope_pct_per_scale": 4.0},
               "versus_baseline": {"mpc-cbf": {}, "mpc-stiff": {"mean_mae_reduction_pct": 40.0,
                                                                "mean_effort_increase_pct": 12.0}}}
    table = {r["quantity"]: r for r in paper_table(single, summary)}
    expected = {  # DESIGN §6: paper, fieldkit
        "single run: MAE, MPC": (0.27, 0.30), "single run: MAE, MPC-CBF": (0.20, 0.24),
        "single run: MAE change, MPC-CBF vs MPC": (-25.9, -20.0),
        "single run: effort, MPC": (48.81, 50.0), "single run: effort, MPC-CBF": (54.41, 55.0),
        "single run: effort change, MPC-CBF vs MPC": (11.48, 10.0),
        "sweep: mean MAE change, MPC-CBF vs MPC": (-17.82, -18.0),
        "sweep: mean effort change, MPC-CBF vs MPC": (7.78, 7.0),
        "single run: MAE change, stiff NMPC vs MPC": (None, -50.0),
        "sweep: mean MAE change, stiff NMPC vs MPC": (None, -40.0)}
    for quantity, (paper, fieldkit) in expected.items():
        assert table[quantity]["paper"] == paper
        assert table[quantity]["fieldkit"] == pytest.approx(fieldkit)
        assert table[quantity]["min"] is None  # one run: no spread to show
    assert table["single run: effort, MPC"]["unit"] == "N (1000 samples)"


def test_single_run_figures_are_means_over_the_seeds_with_their_range():
    single = {"mpc": {"mae_m": 0.30, "effort_n": 50.0, "samples": 1000},
              "mpc-cbf": {"mae_m": 0.24, "effort_n": 55.0, "samples": 1000}}
    seeds = {"mpc": [{"seed": 0, "mae_m": 0.30, "effort_n": 50.0}, {"seed": 1, "mae_m": 0.20, "effort_n": 40.0}],
             "mpc-cbf": [{"seed": 0, "mae_m": 0.24, "effort_n": 55.0}, {"seed": 1, "mae_m": 0.19, "effort_n": 46.0}]}
    summary = {"mean_mae_reduction_pct": 18.0, "pairs": 10, "better": 9, "sign_test_p": 0.0215,
               "mae_reduction": {"ci95": [12.0, 24.0]},
               "seed_spread": {"mean_mae_reduction_pct": {"n": 2, "mean": 18.0, "min": 15.0, "max": 21.0}}}
    table = {r["quantity"]: r for r in paper_table(single, summary, seeds)}
    mae = table["single run: MAE, MPC"]
    assert (mae["fieldkit"], mae["min"], mae["max"], mae["n"]) == pytest.approx((0.25, 0.20, 0.30, 2))
    # the change is paired per seed: -20 % (seed 0) and -5 % (seed 1), mean -12.5 %
    change = table["single run: MAE change, MPC-CBF vs MPC"]
    assert (change["fieldkit"], change["min"], change["max"]) == pytest.approx((-12.5, -20.0, -5.0))
    effort = table["single run: effort change, MPC-CBF vs MPC"]
    assert (effort["min"], effort["max"]) == pytest.approx((10.0, 15.0))
    # a sweep reduction of 15 … 21 % over the seeds is a change of -21 … -15 %
    sweep = table["sweep: mean MAE change, MPC-CBF vs MPC"]
    assert (sweep["fieldkit"], sweep["min"], sweep["max"]) == pytest.approx((-18.0, -21.0, -15.0))
    assert table["sweep: 95 % interval of that mean over the pairs, low"]["fieldkit"] == -24.0
    pairs = table["sweep: independent (scale, seed) pairs where MPC-CBF has the lower MAE"]
    assert (pairs["fieldkit"], pairs["unit"]) == (9.0, "of 10 pairs")
    assert table["sweep: sign-test p-value of that count"]["fieldkit"] == 0.0215


def test_reproduce_stores_single_runs_sweep_and_table(tmp_path):
    from fieldkit.sim import get_scenario, simulate
    from fieldkit.study.sweep import SweepTask, task_controller

    out = tmp_path / "repro"
    result = reproduce(out, controllers=("mpc", "mpc-cbf"), scales="0.8,1.6,2.4", duration_s=10.0)
    stored = read_result(out)
    assert stored["kind"] == "reproduce" and stored["table"] == result["table"]
    sweep = read_result(out / "sweep")
    assert sweep["kind"] == "sweep" and sweep["seeds"] == [0, 1, 2, 3, 4]
    assert result["single_settings"]["seeds"] == [0, 1, 2, 3, 4]
    table = {r["quantity"]: r for r in result["table"]}
    scenario = get_scenario("paper", 1.0)
    for name, label in (("mpc", "MPC"), ("mpc-cbf", "MPC-CBF")):
        rec = load_recording(out / "single" / name)
        assert rec.meta["controller"] == name and rec.meta["scale"] == 1.0 and rec.meta["seed"] == 0
        assert result["single"][name]["mae_m"] == tracking_metrics(rec).mae_m
        # the table's figure: the mean of five single runs, each `fieldkit simulate --seed k`
        maes = [tracking_metrics(simulate(task_controller(SweepTask("paper", 1.0, k, name, 10.0), scenario),
                                          scenario, duration_s=10.0, seed=k)).mae_m for k in range(5)]
        assert len(set(maes)) == 5  # five different waters
        row = table[f"single run: MAE, {label}"]
        assert row["fieldkit"] == pytest.approx(sum(maes) / 5, rel=1e-12)
        assert (row["min"], row["max"], row["n"]) == (min(maes), max(maes), 5)
    summary = result["sweep"]
    assert summary["pairs"] == 15  # 3 scales x 5 seeds, each an independent (scale, seed) realisation
    assert table["sweep: mean MAE change, MPC-CBF vs MPC"]["fieldkit"] == -summary["mean_mae_reduction_pct"]
    count = table["sweep: independent (scale, seed) pairs where MPC-CBF has the lower MAE"]
    assert count["fieldkit"] == summary["better"] and count["unit"] == "of 15 pairs"
    text = format_table(result)
    assert "single run: MAE, MPC-CBF" in text and "0.270" in text and "-17.82" in text and "seeds [0, 1, 2, 3, 4]" in text


def test_reproduce_refuses_a_folder_of_another_kind(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("field notes")
    assert main(["reproduce", "--out", str(tmp_path), "--workers", "1", "--quick"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fieldkit: error: ") and "not a reproduction folder written by fieldkit" in err and err.count("\n") == 1


def _seeded_table():
    single = {"mpc": {"mae_m": 0.30, "effort_n": 50.0, "samples": 1000},
              "mpc-cbf": {"mae_m": 0.24, "effort_n": 55.0, "samples": 1000}}
    seeds = {"mpc": [{"seed": 0, "mae_m": 0.30, "effort_n": 50.0}, {"seed": 1, "mae_m": 0.20, "effort_n": 40.0}],
             "mpc-cbf": [{"seed": 0, "mae_m": 0.24, "effort_n": 55.0}, {"seed": 1, "mae_m": 0.19, "effort_n": 46.0}]}
    summary = {"mean_mae_reduction_pct": 18.0, "mean_effort_increase_pct": 7.0, "pairs": 10, "better": 9,
               "sign_test_p": 0.0215, "mae_reduction": {"ci95": [12.0, 24.0]},
               "seed_spread": {"mean_mae_reduction_pct": {"n": 2, "mean": 18.0, "min": 15.0, "max": 21.0}}}
    return paper_table(single, summary, seeds)


def test_the_printed_table_shows_each_kind_of_number_in_its_format():
    """Metres below 10 with three decimals, newtons with two, changes signed, a count whole, a p-value in two
    significant digits, a missing value as a dash; the settings line last (checked by hand)."""
    text = format_table({"table": _seeded_table(), "single_settings": {"seeds": [0, 1]},
                         "sweep_settings": {"scales": [0.5, 1.0, 3.0], "seeds": [0, 1],
                                            "controllers": ["mpc", "mpc-cbf"], "duration_s": 100.0}})
    lines = [" ".join(line.split()) for line in text.splitlines()]
    assert lines[0] == "quantity paper fieldkit over seeds (min … max) unit"
    assert lines[1:8] == [
        "single run: MAE, MPC 0.270 0.250 0.200 … 0.300 m",
        "single run: MAE, MPC-CBF 0.200 0.215 0.190 … 0.240 m",
        "single run: MAE change, MPC-CBF vs MPC -25.90 -12.50 -20.00 … -5.00 %",
        "single run: effort, MPC 48.81 45.00 40.00 … 50.00 N (1000 samples)",
        "single run: effort, MPC-CBF 54.41 50.50 46.00 … 55.00 N (1000 samples)",
        "single run: effort change, MPC-CBF vs MPC +11.48 +12.50 +10.00 … +15.00 %",
        "sweep: mean MAE change, MPC-CBF vs MPC -17.82 -18.00 -21.00 … -15.00 %"]
    assert "sweep: 95 % interval of that mean over the pairs, low — -24.00 %" in lines
    assert "sweep: independent (scale, seed) pairs where MPC-CBF has the lower MAE — 9 of 10 pairs" in lines
    assert "sweep: sign-test p-value of that count — 0.021 1" in lines
    assert lines[-1] == ("sweep: 3 scales 0.5–3 × seeds [0, 1] (an independent realisation per scale and seed) × mpc, "
                         "mpc-cbf, 100 s runs; single runs: scale 1, seeds [0, 1] (fieldkit: the mean over the seeds)")
    old = format_table({"table": _seeded_table()[:1], "single_settings": {"seed": 7},
                        "sweep_settings": {"scales": [1.0], "seeds": [0], "controllers": ["mpc"], "duration_s": 5.0}})
    assert old.endswith("single runs: scale 1, seeds [7] (fieldkit: the mean over the seeds)")


def test_the_table_lists_every_quantity_with_its_unit():
    rows = _seeded_table()
    assert [(r["quantity"], r["unit"]) for r in rows] == [
        ("single run: MAE, MPC", "m"), ("single run: MAE, MPC-CBF", "m"),
        ("single run: MAE change, MPC-CBF vs MPC", "%"), ("single run: effort, MPC", "N (1000 samples)"),
        ("single run: effort, MPC-CBF", "N (1000 samples)"), ("single run: effort change, MPC-CBF vs MPC", "%"),
        ("sweep: mean MAE change, MPC-CBF vs MPC", "%"),
        ("sweep: 95 % interval of that mean over the pairs, low", "%"),
        ("sweep: 95 % interval of that mean over the pairs, high", "%"),
        ("sweep: mean effort change, MPC-CBF vs MPC", "%"),
        ("sweep: fraction of points where MPC-CBF has the lower MAE", "1"),
        ("sweep: independent (scale, seed) pairs where MPC-CBF has the lower MAE", "of 10 pairs"),
        ("sweep: sign-test p-value of that count", "1"),
        ("sweep: Spearman rho of the MAE reduction vs scale (means per scale)", "1 (None scales)"),
        ("sweep: p-value of that rho", "1"), ("sweep: Spearman rho over every independent pair", "1 (None pairs)"),
        ("sweep: p-value of that rho over every pair", "1"), ("sweep: slope of the MAE reduction vs scale",
                                                              "% per unit scale"),
        ("sweep: MAE change at the smallest scale", "%"), ("sweep: MAE change at the largest scale", "%"),
        ("sweep: largest MAE reduction over the scales", "%"), ("sweep: scale of the largest MAE reduction", "1")]
    assert [r["paper"] for r in rows[:7]] == [0.27, 0.20, -25.9, 48.81, 54.41, 11.48, -17.82]
    assert rows[8]["fieldkit"] == -12.0 and rows[9]["paper"] == 7.78 and rows[9]["fieldkit"] == 7.0
