"""The report sections of replay, sweep and reproduce folders, fed small typed results written here.

Each expected sentence, number key and table row is written out by hand from the result given; the stored
runs are a few 4-second straight tracks (no simulation), so every test takes well under a second.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fieldkit.errors import RecordingError
from fieldkit.recording.recording import Recording
from fieldkit.recording.store import save_recording
from fieldkit.report import result_report as rr
from fieldkit.report.document import Number, ReportBuilder, Section
from fieldkit.report.render import render_markdown
from fieldkit.results.types import ReplaySummary, ReproduceSummary, SweepSummary

N = 40
T = np.round(np.arange(N) * 0.1, 9)


def _track(offset: float, f: float = 1.0) -> Recording:
    zeros = np.zeros(N)
    ref = pd.DataFrame({"x": T, "y": zeros, "psi": zeros, "u": np.ones(N), "v": zeros, "r": zeros},
                       index=pd.Index(T, name="t_s"))
    state = ref.copy()
    state["y"] = offset
    thrust = pd.DataFrame({c: np.full(N, f) for c in ("f1", "f2", "f3", "f4")}, index=pd.Index(T, name="t_s"))
    return Recording({"state": state, "reference": ref, "thrust": thrust}, {"source": "test"})


def _store(folder: Path, **runs: Recording) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name, rec in runs.items():
        save_recording(rec, folder / name)


def _md(b: ReportBuilder, sections: list[Section]) -> str:
    for s in sections:
        b.add(s)
    return render_markdown(b.build())


def _cells(section: Section) -> list[str]:
    return ["".join(c.text if isinstance(c, Number) else str(c or "") for c in p) for p in section.paragraphs]


def test_stored_runs_are_loaded_named_ones_first_then_the_rest_sorted(tmp_path):
    assert rr.load_runs(tmp_path / "absent") == {}
    _store(tmp_path, zeta=_track(0.1), closure=_track(0.2), alpha=_track(0.3), logged=_track(0.4))
    (tmp_path / "notes").mkdir()  # a folder without meta.json is not a run
    runs = rr.load_runs(tmp_path, ["logged", "closure", "missing"])
    assert list(runs) == ["logged", "closure", "alpha", "zeta"]
    assert runs["alpha"].table("state")["y"].iloc[0] == pytest.approx(0.3)
    assert list(rr.load_runs(tmp_path)) == ["alpha", "closure", "logged", "zeta"]


def test_the_metrics_table_shows_each_runs_numbers_with_their_digits():
    b = ReportBuilder("t", "replay", "src")
    result = ReplaySummary(runs={"logged": {"mae_m": 0.123456, "effort_n": 31.987, "samples": 400, "rate_hz": 10.0},
                                 "mpc": {"mae_m": 0.2, "effort_n": 20.0}}, t_start_s=15.0)
    table = rr._run_metric_rows(b, result)
    assert table.title == "Metrics as computed by the replay"
    assert table.columns == ("run", "MAE [m]", "effort [N]", "N", "rate [Hz]")
    assert table.note == "Window t ≥ 15 s."
    assert [c if isinstance(c, str) else c.text for c in table.rows[0]] == ["logged", "0.1235", "31.99", "400", "10.00"]
    assert [c if isinstance(c, str) else c.text for c in table.rows[1]] == ["mpc", "0.2000", "20.00", "–", "–"]
    assert b.numbers["result.runs.logged.mae_m"] == 0.123456 and b.numbers["result.runs.mpc.effort_n"] == 20.0
    assert rr._run_metric_rows(b, ReplaySummary(runs={})) is None
    assert rr._run_metric_rows(b, ReplaySummary(runs={"a": {"mae_m": 1.0}, "b": 3.0})) is None
    assert rr._run_metric_rows(ReportBuilder("t", "r", "s"), ReplaySummary(runs={"a": {}})).note == "Window t ≥ 0 s."


def test_the_provenance_names_source_controller_parameters_and_ensemble():
    b = ReportBuilder("t", "replay", "src")
    full = ReplaySummary(source="day1.mcap", logged_controller="mpc", params="boat.toml", ensemble=20,
                         disturbance_rms_error={"X_n": 0.1234, "force_rel": 0.05})
    s = rr._provenance(b, full, "closed-loop")
    assert (s.title, s.role) == ("Provenance", "provenance")
    assert _cells(s) == ["Replay of day1.mcap (closed-loop), logged controller mpc, parameters boat.toml, ensemble of "
                         "20 parameter draws.",
                         "Reconstructed disturbance against the truth (simulated recording): RMS error X_n 0.123, "
                         "force_rel 0.050."]
    assert b.numbers["disturbance_rms_error.X_n"] == 0.1234 and b.numbers["disturbance_rms_error.force_rel"] == 0.05
    bare = rr._provenance(ReportBuilder("t", "r", "s"), ReplaySummary(), "open-loop")
    assert _cells(bare) == ["Replay of ? (open-loop), logged controller unknown, parameters the paper's."]
    stand_in = rr._provenance(ReportBuilder("t", "r", "s"), ReplaySummary.from_dict({"stand_in": True}), "closed-loop")
    assert _cells(stand_in)[0].endswith(
        ". Stand-in replay: the runs were re-simulated under the recording's own generated disturbance "
        "(seed known), not under a disturbance reconstructed from the log.")
    assert len(rr._provenance(ReportBuilder("t", "r", "s"), ReplaySummary(disturbance_rms_error={}),
                              "closed-loop").paragraphs) == 1


def test_a_replay_folder_without_runs_is_refused(tmp_path):
    with pytest.raises(RecordingError, match=r"holds no stored runs \(runs/<name>/\): it is not a complete replay"):
        rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, ReplaySummary(controllers=["mpc"]))


def test_the_open_loop_answer_lists_the_command_differences(tmp_path):
    _store(tmp_path / "runs", logged=_track(0.0, 1.0), mpc=_track(0.0, 2.0))
    result = ReplaySummary(mode="open-loop", controllers=["mpc"],
                           runs={"mpc": {"rms_diff_n": [0.5, 0.25, 1.0, 0.0], "effort_n": 40.0,
                                         "logged_effort_n": 20.0}, "other": {}})
    b = ReportBuilder("t", "replay", "s")
    sections = rr.replay_sections(b, tmp_path, result, tag="x_")
    assert [s.title for s in sections] == ["Provenance", "Answer: commands at the logged states (open loop)"]
    answer = sections[1]
    assert answer.role == "answer" and _cells(answer)[0].startswith("Question: at the states the boat was in")
    table = answer.tables[0]
    assert table.columns == ("controller", "f1 [N]", "f2 [N]", "f3 [N]", "f4 [N]", "effort [N]", "logged effort [N]")
    assert [c if isinstance(c, str) else c.text for c in table.rows[0]] == ["mpc", "0.500", "0.250", "1.000", "0.000",
                                                                           "40.00", "20.00"]
    assert [c if isinstance(c, str) else c.text for c in table.rows[1]] == ["other", "–", "–", "–", "–", "–", "–"]
    assert b.numbers["result.runs.mpc.rms_diff_n.f3"] == 1.0 and b.numbers["result.runs.mpc.logged_effort_n"] == 20.0
    assert [f.name for f in answer.figures] == ["x_openloop.png"]
    _store(tmp_path / "no_log" / "runs", mpc=_track(0.0, 2.0))  # without the logged run: nothing to draw against
    assert rr.replay_sections(ReportBuilder("t", "r", "s"), tmp_path / "no_log", result)[1].figures == ()


def test_the_closed_loop_sections_carry_the_answer_the_bands_and_the_runs(tmp_path):
    _store(tmp_path / "runs", logged=_track(0.10), closure=_track(0.12), mpc=_track(0.05, 2.0))
    ens = pd.DataFrame({"member": [0, 0, 1, 1, 2, 2], "controller": ["mpc-cbf", "mpc"] * 3,
                        "mae_m": [0.1, 0.05, 0.11, 0.06, 0.12, 0.04], "effort_n": [30.0, 40.0, 31.0, 41.0, 29.0, 39.0],
                        "closure_error_m": [0.01] * 6, "failed_solves": [0] * 6})
    ens.to_parquet(tmp_path / "ensemble.parquet")
    dist = pd.DataFrame({"X": np.ones(N), "Y": np.zeros(N), "N": np.zeros(N)}, index=pd.Index(T, name="t_s"))
    dist.to_parquet(tmp_path / "disturbance.parquet")
    result = ReplaySummary(source="day1", logged_controller="mpc-cbf", controllers=["mpc"], t_start_s=1.0,
                           runs={"logged": {"mae_m": 0.1, "effort_n": 25.0}, "mpc": {"mae_m": 0.05, "effort_n": 50.0}},
                           differences={"mpc": {"mae_pct": -58.3, "effort_pct": 100.0}}, closure_error_m=0.02)
    b = ReportBuilder("t", "replay", "s")
    sections = rr.replay_sections(b, tmp_path, result, tag="r_")
    titles = [s.title for s in sections]
    assert sections[0].role == "answer" and titles[1] == "Provenance"
    assert {"Trajectories", "Errors", "Thrust", "Disturbance"} <= set(titles)
    answer = _cells(sections[0])
    assert answer[-1] == ("Bands: every controller replayed with 3 parameter sets drawn from the identification's "
                          "covariance (figure: one dot per member).")
    assert b.numbers["ensemble.members"] == 3
    assert "r_ensemble.png" in [f.name for f in sections[0].figures]
    errors = next(s for s in sections if s.role == "errors")
    assert errors.tables[-1].title == "Metrics as computed by the replay"
    assert errors.tables[-1].note == "Window t ≥ 1 s."
    assert sum(t.title == "Metrics as computed by the replay" for s in sections for t in s.tables) == 1
    assert any(t.title == "Tracking, t ≥ 1 s" for t in errors.tables)
    assert any(t.title == "Tracking, t ≥ 0 s" for t in errors.tables)
    assert [f.name for f in next(s for s in sections if s.title == "Disturbance").figures] == ["r_disturbance.png"]


def test_a_disturbance_table_without_its_columns_is_refused(tmp_path):
    _store(tmp_path / "runs", logged=_track(0.1), closure=_track(0.1))
    pd.DataFrame({"X": np.ones(N)}, index=pd.Index(T, name="t_s")).to_parquet(tmp_path / "disturbance.parquet")
    with pytest.raises(RecordingError, match="disturbance"):
        rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, ReplaySummary(logged_controller="mpc"))
    assert rr.DISTURBANCE_COLUMNS == ("X", "Y", "N")


ROWS = [{"controller": c, "scale": s, "seed": k, "mae_m": m, "effort_n": e, "relaxed_steps": r}
        for c, s, k, m, e, r in [("mpc", 1.0, 0, 0.2, 10.0, 0), ("mpc", 2.0, 0, 0.4, 12.0, 0),
                                 ("mpc-cbf", 1.0, 0, 0.1, 11.0, 2), ("mpc-cbf", 2.0, 0, 0.3, 13.0, 1)]]


def test_the_sweep_section_without_a_sign_test_or_an_answer(tmp_path):
    result = SweepSummary(rows=ROWS, scenario="paper", duration_s=30.0,
                          summary={"mean_mae_reduction_pct": 33.3, "mean_effort_increase_pct": 9.5})
    b = ReportBuilder("t", "sweep", "s")
    sections = rr.sweep_sections(b, tmp_path, result, prefix="sw", answer=False)
    assert [s.title for s in sections] == ["Sweep over the disturbance scale"] and sections[0].role == "study"
    text = _cells(sections[0])[0]
    assert text == ("Scenario paper, 2 scale(s) × 1 seed(s) × 2 controller(s), 30 s per run. MPC-CBF against MPC: mean "
                    "MAE reduction 33.30 %, mean effort increase 9.50 %, MPC-CBF better in – % of the points.")
    assert b.numbers["sw.fraction_cbf_better_pct"] is None and "sw.better" not in b.numbers
    assert [f.name for f in sections[0].figures] == ["sw.png"]
    table = sections[0].tables[0]
    assert (table.title, table.columns) == ("Mean over seeds", ("controller", "scale", "MAE [m]", "effort [N]",
                                                                "relaxed steps"))
    assert [[c if isinstance(c, str) else c.text for c in r] for r in table.rows] == [
        ["mpc", "1.00", "0.2000", "10.00", "0"], ["mpc", "2.00", "0.4000", "12.00", "0"],
        ["mpc-cbf", "1.00", "0.1000", "11.00", "2"], ["mpc-cbf", "2.00", "0.3000", "13.00", "1"]]
    assert b.numbers["sw.mean.mpc-cbf.2.relaxed"] == 1
    with_answer = rr.sweep_sections(ReportBuilder("t", "sweep", "s"), tmp_path, result)
    assert [s.role for s in with_answer] == ["answer", "study"]
    with pytest.raises(RecordingError, match="the sweep result holds no rows"):
        rr.sweep_sections(ReportBuilder("t", "sweep", "s"), tmp_path, SweepSummary())


def test_the_reproduction_table_shows_p_values_in_significant_digits_and_counts_whole(tmp_path):
    table = [{"quantity": "single run: MAE, MPC", "paper": 0.27, "fieldkit": 0.2512, "unit": "m", "min": 0.2,
              "max": 0.3},
             {"quantity": "sweep: sign-test p-value of that count", "paper": None, "fieldkit": 0.000123, "unit": "1"},
             {"quantity": "sweep: pairs", "paper": None, "fieldkit": 17.0, "unit": "of 20 pairs"},
             {"quantity": "sweep: p-value missing", "paper": None, "fieldkit": None, "unit": None}]
    result = ReproduceSummary(table=table, single_settings={"seeds": [0, 1, 2]})
    b = ReportBuilder("t", "reproduce", "s")
    sections = rr.reproduce_sections(b, tmp_path, result)
    assert [s.title for s in sections] == ["Answer"] and sections[0].role == "answer"
    t = sections[0].tables[0]
    assert t.columns == ("quantity", "paper", "fieldkit", "min over seeds", "max over seeds", "unit")
    shown = [[c if isinstance(c, str) else c.text for c in r] for r in t.rows]
    assert shown == [["single run: MAE, MPC", "0.27", "0.25", "0.20", "0.30", "m"],
                     ["sweep: sign-test p-value of that count", "–", "0.00012", "–", "–", "1"],
                     ["sweep: pairs", "–", "17", "–", "–", "of 20 pairs"],
                     ["sweep: p-value missing", "–", "–", "–", "–", ""]]
    assert b.numbers["table.0.fieldkit"] == 0.2512 and b.numbers["table.2.count"] == 17
    assert b.numbers["table.1.fieldkit"] == 0.000123 and b.numbers["table.0.max"] == 0.3
    assert t.note.startswith("Sim single runs and sweep of the paper's scenario over 3 seed(s): fieldkit is the mean")
    texts = _cells(sections[0])
    assert texts[0].startswith("Question: does fieldkit reproduce the paper's simulation study")
    assert texts[2] == "Closure error: not applicable — a simulation, there is no log to close on."
    one = rr.reproduce_sections(ReportBuilder("t", "r", "s"), tmp_path, ReproduceSummary(table=[]))
    assert "over 1 seed(s)" in one[0].tables[0].note


def test_the_reproduction_adds_its_single_runs_and_its_sweep(tmp_path):
    _store(tmp_path / "single", **{"mpc-cbf": _track(0.1), "mpc": _track(0.2)})
    (tmp_path / "sweep").mkdir()
    SweepSummary(rows=ROWS, scenario="paper", duration_s=30.0, summary={}).save(tmp_path / "sweep")
    result = ReproduceSummary(table=[], single={"mpc": {}, "mpc-cbf": {}}, single_settings={"seeds": [0]})
    b = ReportBuilder("t", "reproduce", "s")
    sections = rr.reproduce_sections(b, tmp_path, result)
    titles = [s.title for s in sections]
    assert titles[0] == "Answer" and titles[-1] == "Sweep over the disturbance scale"
    assert "Trajectories" in titles and titles.count("Sweep over the disturbance scale") == 1
    assert not any(s.role == "answer" for s in sections[1:])  # the sweep's own answer block is left out
    traj = next(s for s in sections if s.title == "Trajectories")
    assert [f.name for f in traj.figures] == ["single_trajectory.png"]
    assert b.numbers["sweep.scales"] == 2
    md = _md(b, sections)
    assert "| mpc-cbf | 2.00 | 0.3000 | 13.00 | 1 |" in md


# --- what a reader sees, word for word (the survivors of the mutation run of result_report.py called for these)


def test_the_reproduction_answer_reads_word_for_word(tmp_path):
    result = ReproduceSummary(table=[{"quantity": "sweep: better", "paper": 15, "fieldkit": 12.0, "unit": None}],
                              single_settings={"seeds": [0, 1]})
    s = rr.reproduce_sections(ReportBuilder("t", "reproduce", "s"), tmp_path, result)[0]
    assert _cells(s) == [
        "Question: does fieldkit reproduce the paper's simulation study — its single run and its sweep of MPC "
        "against MPC-CBF (DESIGN §6)?",
        "Answer: the paper's numbers and fieldkit's, side by side (MPC-CBF vs MPC in the same simulated water), "
        "with fieldkit's range over the seeds.",
        "Closure error: not applicable — a simulation, there is no log to close on.",
        "What limits trust: the reproduction uses the paper's model and scenario; it checks fieldkit's controllers "
        "and metrics, not any real boat."]
    t = s.tables[0]
    assert t.title == "Paper (DESIGN §6) and this reproduction"
    assert t.note == (
        "Sim single runs and sweep of the paper's scenario over 2 seed(s): fieldkit is the mean over the seeds "
        "(single runs) or over every (scale, seed) pair (sweep), min and max its range over the seeds; every "
        "(scale, seed) is an independent realisation. Stiff NMPC and weighted-QP filter as extra rows.")
    # a quantity without a unit is not a count: two decimals, and an empty unit cell
    assert [c if isinstance(c, str) else c.text for c in t.rows[0]] == ["sweep: better", "15", "12.00", "–", "–",
                                                                       ""]


def test_the_open_loop_answer_reads_word_for_word(tmp_path):
    _store(tmp_path / "runs", logged=_track(0.0, 1.0), mpc=_track(0.0, 2.0))
    result = ReplaySummary(mode="open-loop", controllers=["mpc"], runs={"mpc": {"rms_diff_n": [1.0, 1.0, 1.0, 1.0]}})
    answer = rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, result)[1]
    assert answer.title == "Answer: commands at the logged states (open loop)"
    assert _cells(answer) == [
        "Question: at the states the boat was in, how far would each controller's commands have been from the "
        "logged ones? (Open loop: no closure error, the states are the log's.)"]
    assert answer.tables[0].title == "RMS difference to the logged commands"
    assert [f.name for f in answer.figures] == ["openloop.png"]


def _ensemble(tmp_path: Path) -> pd.DataFrame:
    _store(tmp_path / "runs", logged=_track(0.10), closure=_track(0.12), mpc=_track(0.05, 2.0))
    ens = pd.DataFrame({"member": [0, 0, 0, 1, 1, 1], "controller": ["closure", "mpc-cbf", "mpc"] * 2,
                        "mae_m": [0.1, 0.2, 0.05, 0.1, 0.25, 0.04], "effort_n": [30.0, 20.0, 40.0, 31.0, 22.0, 39.0],
                        "closure_error_m": [0.01] * 6, "failed_solves": [0] * 6})
    ens.to_parquet(tmp_path / "ensemble.parquet")
    return ens


def test_the_ensemble_figure_is_drawn_against_the_logged_controller_when_the_ensemble_has_it(tmp_path):
    from fieldkit.report import figures as figs

    ens = _ensemble(tmp_path)
    runs = {"logged": {"mae_m": 0.1, "effort_n": 25.0}, "mpc": {"mae_m": 0.05, "effort_n": 50.0}}
    by_log = rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path,
                                ReplaySummary(logged_controller="mpc-cbf", controllers=["mpc"], runs=runs))
    drawn = next(f for f in by_log[0].figures if f.name == "ensemble.png")
    assert drawn.png == figs.ensemble_figure(ens, baseline="mpc-cbf").png
    other = rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path,
                               ReplaySummary(logged_controller="pd", controllers=["mpc"], runs=runs))
    fallback = next(f for f in other[0].figures if f.name == "ensemble.png")
    assert fallback.png == figs.ensemble_figure(ens, baseline="closure").png != drawn.png
    assert _cells(other[0])[-1].startswith("Bands: every controller replayed with 2 parameter sets drawn")


SIGN = {"mean_mae_reduction_pct": 12.5, "mean_effort_increase_pct": -3.25, "fraction_cbf_better": 0.75,
        "sign_test_p": 0.03125, "better": 3, "pairs": 4}


def test_the_sweep_paragraph_with_its_sign_test_reads_word_for_word(tmp_path):
    result = SweepSummary(rows=ROWS, scenario="paper", duration_s=12.0, summary=SIGN)
    b = ReportBuilder("t", "sweep", "s")
    study = rr.sweep_sections(b, tmp_path, result, answer=False)[0]
    assert (study.title, study.role) == ("Sweep over the disturbance scale", "study")
    assert _cells(study) == [
        "Scenario paper, 2 scale(s) × 1 seed(s) × 2 controller(s), 12 s per run. MPC-CBF against MPC: mean MAE "
        "reduction 12.50 %, mean effort increase -3.25 %, MPC-CBF better in 75 % of the points. Lower MAE in 3 of "
        "4 independent (scale, seed) pairs (two-sided sign test p = 0.031)."]
    assert (b.numbers["sweep.fraction_cbf_better_pct"], b.numbers["sweep.better"], b.numbers["sweep.pairs"]) == \
        (75.0, 3, 4)
    assert b.numbers["sweep.seeds"] == 1 and b.numbers["sweep.controllers"] == 2
    assert (b.numbers["sweep.scales"], b.numbers["sweep.duration_s"]) == (2, 12.0)  # report.json's number keys
    assert (b.numbers["sweep.mean_mae_reduction_pct"], b.numbers["sweep.mean_effort_increase_pct"]) == (12.5, -3.25)
    assert (b.numbers["sweep.mean.mpc-cbf.2.scale"], b.numbers["sweep.mean.mpc-cbf.2.effort_n"]) == (2.0, 13.0)
    assert b.numbers["sweep.mean.mpc.1.mae_m"] == pytest.approx(0.2)
    assert study.tables[0].title == "Mean over seeds"
    unnamed = rr.sweep_sections(ReportBuilder("t", "sweep", "s"), tmp_path, SweepSummary(rows=ROWS, scenario=""),
                               answer=False)
    assert _cells(unnamed[0]) == ["Scenario ?, 2 scale(s) × 1 seed(s) × 2 controller(s), – s per run. MPC-CBF against "
                                  "MPC: mean MAE reduction – %, mean effort increase – %, MPC-CBF better in – % of the "
                                  "points."]


def test_a_sweep_row_that_is_not_a_run_is_refused_by_its_number(tmp_path):
    bad = [*ROWS[:2], {"scale": 1.0, "seed": 0}]
    with pytest.raises(RecordingError) as err:
        rr.sweep_sections(ReportBuilder("t", "sweep", "s"), tmp_path, SweepSummary(rows=bad))
    assert str(err.value) == (f"{tmp_path}: row 2 of the sweep result is not a run (an object with scale, seed and "
                              "controller); rerun the sweep to rewrite its result.json")
    with pytest.raises(RecordingError, match="row 0 of the sweep result is not a run"):
        rr.sweep_sections(ReportBuilder("t", "sweep", "s"), tmp_path, SweepSummary(rows=[[1.0, 0, "mpc"]]))


def test_the_closed_loop_sections_in_order_with_their_baselines_keys_and_captions(tmp_path):
    _store(tmp_path / "runs", mpc=_track(0.05, 2.0), closure=_track(0.12), logged=_track(0.10))
    dist = pd.DataFrame({"X": np.ones(N), "Y": np.zeros(N), "N": np.zeros(N)}, index=pd.Index(T, name="t_s"))
    dist.to_parquet(tmp_path / "disturbance.parquet")
    result = ReplaySummary(logged_controller="mpc-cbf", controllers=["mpc"], t_start_s=1.0,
                           runs={"mpc": {"mae_m": 0.05, "effort_n": 50.0}})
    b = ReportBuilder("t", "replay", "s")
    sections = rr.replay_sections(b, tmp_path, result)
    assert [s.title for s in sections] == ["Answer", "Provenance", "Trajectories", "Errors", "Thrust", "Disturbance"]
    assert _cells(sections[1])[0].startswith("Replay of ? (closed-loop), logged controller mpc-cbf")
    errors = sections[3]
    assert [t.title for t in errors.tables] == ["Tracking, t ≥ 0 s", "Tracking, t ≥ 1 s",
                                                "Metrics as computed by the replay"]
    tracking = errors.tables[1]
    assert [r[0] for r in tracking.rows] == ["logged", "closure", "mpc"]  # the log, its closure, then the others
    assert {"MAE vs closure replay [%]", "MAE vs log [%]"} <= set(tracking.columns)
    assert b.numbers["runs.t1.logged.mae_m"] == pytest.approx(0.10)
    assert b.numbers["runs.t1.mpc.mae_pct_vs_closure"] == pytest.approx((0.05 - 0.12) / 0.12 * 100)
    assert b.numbers["runs.t1.mpc.mae_pct_vs_logged"] == pytest.approx((0.05 - 0.10) / 0.10 * 100)
    (fig,) = sections[5].figures
    assert (fig.name, fig.caption) == ("disturbance.png", "τ_env in the inertial frame (reconstructed τ̂ from the "
                                                          "log); all three panels in that one frame.")
    (tmp_path / "disturbance.parquet").unlink()
    _store(tmp_path / "bare" / "runs", logged=_track(0.10), mpc=_track(0.05, 2.0))
    b2 = ReportBuilder("t", "replay", "s")
    bare = rr.replay_sections(b2, tmp_path / "bare", ReplaySummary(controllers=["mpc"]))
    assert [s.title for s in bare] == ["Answer", "Provenance", "Trajectories", "Errors", "Thrust"]
    assert "runs.t0.mpc.mae_pct_vs_logged" in b2.numbers and not any("vs_closure" in k for k in b2.numbers)


def test_a_replay_folder_without_runs_says_so_in_full(tmp_path):
    with pytest.raises(RecordingError) as err:
        rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, ReplaySummary())
    assert str(err.value) == f"{tmp_path} holds no stored runs (runs/<name>/): it is not a complete replay result"


def test_the_reproductions_single_runs_keep_the_order_of_its_result(tmp_path):
    _store(tmp_path / "single", **{"mpc-cbf": _track(0.1), "mpc": _track(0.2), "baseline": _track(0.3)})
    result = ReproduceSummary(table=[], single={"mpc-cbf": {}, "baseline": {}, "mpc": {}})
    b = ReportBuilder("t", "reproduce", "s")
    sections = rr.reproduce_sections(b, tmp_path, result)
    errors = next(s for s in sections if s.title == "Errors")
    assert [t.title for t in errors.tables] == ["Tracking, t ≥ 0 s"]  # no metrics window given: the whole run
    tracking = errors.tables[0]
    assert [r[0] for r in tracking.rows] == ["mpc-cbf", "baseline", "mpc"]
    assert b.numbers["single.t0.mpc-cbf.mae_pct_vs_mpc"] == pytest.approx((0.1 - 0.2) / 0.2 * 100)


def test_a_reproduction_whose_sweep_has_no_rows_names_the_sweep_folder(tmp_path):
    (tmp_path / "sweep").mkdir()
    SweepSummary(rows=[], scenario="paper", duration_s=30.0, summary={}).save(tmp_path / "sweep")
    with pytest.raises(RecordingError) as err:
        rr.reproduce_sections(ReportBuilder("t", "reproduce", "s"), tmp_path, ReproduceSummary(table=[]))
    assert str(err.value) == f"{tmp_path / 'sweep'}: the sweep result holds no rows"


def test_the_mean_table_keeps_the_order_of_the_sweeps_rows(tmp_path):
    rows = [dict(r) for r in reversed(ROWS)]  # mpc-cbf at scale 2 first
    study = rr.sweep_sections(ReportBuilder("t", "sweep", "s"), tmp_path, SweepSummary(rows=rows), answer=False)[0]
    assert [[c if isinstance(c, str) else c.text for c in r][:2] for r in study.tables[0].rows] == [
        ["mpc-cbf", "2.00"], ["mpc-cbf", "1.00"], ["mpc", "2.00"], ["mpc", "1.00"]]
