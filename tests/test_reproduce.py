"""fieldkit reproduce: single runs stored as recordings, the sweep folder, the table against the paper."""

from __future__ import annotations

import pytest

from fieldkit.cli import main
from fieldkit.io.store import load_recording, read_result
from fieldkit.metrics import tracking_metrics
from fieldkit.replay.study import format_table, paper_table, reproduce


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
    assert table["single run: effort, MPC"]["unit"] == "N (1000 samples)"


def test_reproduce_stores_single_runs_sweep_and_table(tmp_path):
    out = tmp_path / "repro"
    result = reproduce(out, controllers=("mpc", "mpc-cbf"), scales="0.8,2.4", duration_s=10.0)
    stored = read_result(out)
    assert stored["kind"] == "reproduce" and stored["table"] == result["table"]
    assert read_result(out / "sweep")["kind"] == "sweep"
    table = {r["quantity"]: r["fieldkit"] for r in result["table"]}
    for name, label in (("mpc", "MPC"), ("mpc-cbf", "MPC-CBF")):
        rec = load_recording(out / "single" / name)
        assert rec.meta["controller"] == name and rec.meta["scale"] == 1.0 and rec.meta["seed"] == 0
        metrics = tracking_metrics(rec)
        assert table[f"single run: MAE, {label}"] == metrics.mae_m
        assert table[f"single run: effort, {label}"] == metrics.effort_n
    assert table["sweep: mean MAE change, MPC-CBF vs MPC"] == -result["sweep"]["mean_mae_reduction_pct"]
    text = format_table(result)
    assert "single run: MAE, MPC-CBF" in text and "0.270" in text and "-17.82" in text


def test_reproduce_refuses_a_folder_of_another_kind(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("field notes")
    assert main(["reproduce", "--out", str(tmp_path), "--workers", "1", "--quick"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fieldkit: error: ") and "not a reproduction folder written by fieldkit" in err and err.count("\n") == 1
