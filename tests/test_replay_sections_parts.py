"""The sections of a replay folder (`replay_sections`), built without rasterising a figure.

`tests/test_result_report_parts.py` checks the same function with the real PNGs (four to six figures a call,
seconds each under load, too slow for a per-mutant run). Here every figure is still built by
:mod:`fieldkit.report.figures` — its axes, lines, labels, unit check, name, title and caption — but its PNG
is a text listing of what was plotted (``_plotted``) instead of the Agg raster, so two figures are equal when
they plot the same data with the same labels. The pixels themselves are checked in `tests/test_figures.py`.
The stored runs are 4-second straight tracks written here (no simulation).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from test_result_report_parts import N, T, _track  # the same hand-made runs

from fieldkit.errors import RecordingError
from fieldkit.recording.recording import Recording
from fieldkit.recording.store import save_recording
from fieldkit.report import figures as figs
from fieldkit.report import result_report as rr
from fieldkit.report.document import Number, ReportBuilder
from fieldkit.report.headline import replay_answer
from fieldkit.report.recording_report import run_sections
from fieldkit.results.types import ReplaySummary


def _plotted(fig: Any, fmt: str) -> bytes:
    """What a figure shows, as text: per axis its title and labels, every line's label and data, every filled
    area's outline (the bands)."""
    out = [fmt]
    for ax in fig.axes:
        out.append(f"axis {ax.get_title(loc='left')!r} {ax.get_xlabel()!r} {ax.get_ylabel()!r}")
        out += [f"line {ln.get_label()!r} {np.round(ln.get_xydata(), 9).tolist()}" for ln in ax.get_lines()]
        out += [f"area {np.round(p.vertices, 9).tolist()}" for c in ax.collections for p in c.get_paths()]
    return "\n".join(out).encode()


@pytest.fixture(autouse=True)
def _no_raster(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(figs, "_save", _plotted)


def _store(folder: Path, **runs: Recording) -> dict[str, Recording]:
    folder.mkdir(parents=True, exist_ok=True)
    for name, rec in runs.items():
        save_recording(rec, folder / name)
    return runs


def _text(cells: tuple) -> str:
    return "".join(c.text if isinstance(c, Number) else str(c or "") for c in cells)


def _row(cells: tuple) -> list[str]:
    return [c.text if isinstance(c, Number) else str(c) for c in cells]


DIFFS = {"mpc": {"mae_pct": -40.0, "effort_pct": 25.0, "band95": {"mae_pct": [-50.0, -30.0],
                                                                   "effort_pct": [10.0, 40.0]},
                 "verdict": "lower MAE"}}


def _closed_loop(tmp_path: Path) -> tuple[dict[str, Recording], pd.DataFrame, pd.DataFrame]:
    runs = _store(tmp_path / "runs", zeta=_track(0.3, 3.0), logged=_track(0.10), extra=_track(0.2),
                  closure=_track(0.12), mpc=_track(0.05, 2.0))
    ens = pd.DataFrame({"member": [0, 0, 0, 1, 1, 1, 2, 2, 2], "controller": ["closure", "mpc-cbf", "mpc"] * 3,
                        "mae_m": [0.1, 0.2, 0.05, 0.1, 0.25, 0.04, 0.11, 0.2, 0.06],
                        "effort_n": [30.0, 20.0, 40.0, 31.0, 22.0, 39.0, 30.0, 21.0, 41.0],
                        "closure_error_m": [0.01] * 9, "failed_solves": [0] * 9})
    ens.to_parquet(tmp_path / "ensemble.parquet")
    dist = pd.DataFrame({"X": np.linspace(0.0, 1.0, N), "Y": np.full(N, -0.5), "N": np.zeros(N)},
                        index=pd.Index(T, name="t_s"))
    dist.to_parquet(tmp_path / "disturbance.parquet")
    return runs, ens, dist


def test_the_closed_loop_sections_are_the_answer_with_bands_the_provenance_and_the_runs(tmp_path):
    runs, ens, dist = _closed_loop(tmp_path)
    result = ReplaySummary(source="day1.mcap", logged_controller="mpc-cbf", controllers=["mpc", "zeta"],
                           t_start_s=2.5, runs={"mpc": {"mae_m": 0.05, "effort_n": 50.0}}, differences=DIFFS,
                           closure_error_m=0.02)
    b = ReportBuilder("t", "replay", "s")
    sections = rr.replay_sections(b, tmp_path, result, tag="x_")
    assert [(s.title, s.role) for s in sections] == [
        ("Answer", "answer"), ("Provenance", "provenance"), ("Trajectories", "trajectories"), ("Errors", "errors"),
        ("Thrust", "thrust"), ("Disturbance", "disturbance")]
    # the answer: the headline of the result, the ensemble figure against the logged controller, the bands' line
    e = ReportBuilder("t", "replay", "s")
    drawn = figs.ensemble_figure(ens, name="x_ensemble.png", baseline="mpc-cbf", differences=DIFFS)
    head = replay_answer(e, result, (drawn,))
    answer = sections[0]
    assert answer.paragraphs[:-1] == head.paragraphs and answer.tables == head.tables and answer.items == ()
    assert answer.figures == (drawn,)
    assert b"[[-40.0, 1.0]]" in drawn.png and b"area [[-30.0, 0.7], [-50.0, 0.7]" in drawn.png  # mpc's estimate, band
    assert _text(answer.paragraphs[-1]) == ("Bands: every controller replayed with 3 parameter sets drawn from the "
                                            "identification's covariance (figure: one dot per member).")
    assert b.numbers["ensemble.members"] == 3
    assert _text(sections[1].paragraphs[0]) == ("Replay of day1.mcap (closed-loop), logged controller mpc-cbf, "
                                                "parameters the paper's.")
    # the runs: the log, its closure, the counterfactuals in the result's order, then the rest; both windows
    ordered = {n: runs[n] for n in ("logged", "closure", "mpc", "zeta", "extra")}
    expected = run_sections(e, ordered, prefix="runs", t_start_s=2.5, baselines=("closure", "logged"),
                            disturbance=dist, disturbance_frame="inertial frame (reconstructed τ̂ from the log)",
                            tag="x_")
    errors = sections[3]
    assert sections[2] == expected[0] and sections[4:] == expected[2:]
    assert (errors.paragraphs, errors.figures, errors.items) == (expected[1].paragraphs, expected[1].figures, ())
    assert errors.tables[:-1] == expected[1].tables
    assert [t.title for t in errors.tables] == ["Tracking, t ≥ 0 s", "Tracking, t ≥ 2.5 s",
                                                "Metrics as computed by the replay"]
    tracking = errors.tables[1]
    assert [r[0] for r in tracking.rows] == ["logged", "closure", "mpc", "zeta", "extra"]
    assert tracking.columns[-4:] == ("MAE vs closure replay [%]", "effort vs closure replay [%]", "MAE vs log [%]",
                                     "effort vs log [%]")
    assert _row(errors.tables[-1].rows[0]) == ["mpc", "0.0500", "50.00", "–", "–"]
    assert errors.tables[-1].note == "Window t ≥ 2.5 s."
    assert [f.name for s in sections for f in s.figures] == ["x_ensemble.png", "x_trajectory.png", "x_error.png",
                                                             "x_thrust.png", "x_disturbance.png"]
    assert b.numbers["runs.t2.5.zeta.mae_pct_vs_closure"] == pytest.approx((0.3 - 0.12) / 0.12 * 100)
    assert b.numbers["runs.t0.mpc.mae_pct_vs_logged"] == pytest.approx((0.05 - 0.10) / 0.10 * 100)
    assert b.numbers["result.runs.mpc.mae_m"] == 0.05
    assert set(b.numbers) == set(e.numbers) | {"ensemble.members", "result.runs.mpc.mae_m",
                                               "result.runs.mpc.effort_n", "result.runs.mpc.samples",
                                               "result.runs.mpc.rate_hz"}


def test_the_ensemble_is_drawn_against_the_closure_when_it_lacks_the_logged_controller(tmp_path):
    _, ens, _ = _closed_loop(tmp_path)
    for logged in ("pd", None):
        result = ReplaySummary(logged_controller=logged, controllers=["mpc"], differences=DIFFS)
        answer = rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, result)[0]
        (drawn,) = answer.figures
        assert drawn == figs.ensemble_figure(ens, baseline="closure", differences=DIFFS)
        assert drawn != figs.ensemble_figure(ens, baseline="mpc-cbf", differences=DIFFS)
    bare = ReplaySummary(logged_controller="mpc-cbf", controllers=["mpc"])  # no differences: no diamond, no band
    (drawn,) = rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, bare)[0].figures
    assert drawn == figs.ensemble_figure(ens, baseline="mpc-cbf") and b"[[-40.0, 1.0]]" not in drawn.png


def test_without_an_ensemble_or_a_window_the_answer_is_the_headline_alone(tmp_path):
    runs = _store(tmp_path / "runs", logged=_track(0.10), closure=_track(0.12), mpc=_track(0.05, 2.0))
    result = ReplaySummary(logged_controller="mpc-cbf", controllers=["mpc"], differences=DIFFS, t_start_s=0.0,
                           closure_error_m=0.02)
    b, e = ReportBuilder("t", "replay", "s"), ReportBuilder("t", "replay", "s")
    sections = rr.replay_sections(b, tmp_path, result)
    assert sections[0] == replay_answer(e, result, ())
    assert [s.title for s in sections] == ["Answer", "Provenance", "Trajectories", "Errors", "Thrust"]
    assert sections[2:] == run_sections(e, runs, prefix="runs", t_start_s=0.0, baselines=("closure", "logged"),
                                        disturbance=None)
    assert [t.title for t in sections[3].tables] == ["Tracking, t ≥ 0 s"]  # no result metrics: no second table
    assert "ensemble.members" not in b.numbers and set(b.numbers) == set(e.numbers)
    unset = rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, ReplaySummary(t_start_s=None))
    assert [t.title for t in unset[3].tables] == ["Tracking, t ≥ 0 s"]


def test_an_empty_mode_is_a_closed_loop_replay(tmp_path):
    _store(tmp_path / "runs", logged=_track(0.10), closure=_track(0.12))
    sections = rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, ReplaySummary(mode=""))
    assert [s.title for s in sections][:2] == ["Answer", "Provenance"]
    assert _text(sections[1].paragraphs[0]) == ("Replay of ? (closed-loop), logged controller unknown, parameters "
                                                "the paper's.")


def test_the_open_loop_answer_draws_every_controllers_commands_against_the_log(tmp_path):
    runs = _store(tmp_path / "runs", logged=_track(0.0, 1.0), mpc=_track(0.0, 2.0), zeta=_track(0.0, 3.0))
    result = ReplaySummary(mode="open-loop", source="day1.mcap", controllers=["zeta", "mpc"],
                           disturbance_rms_error={"X": 0.25},
                           runs={"zeta": {"rms_diff_n": [2.0, 2.0, 2.0, 2.0], "effort_n": 60.0,
                                          "logged_effort_n": 20.0},
                                 "mpc": {"effort_n": 40.0}})
    b = ReportBuilder("t", "replay", "s")
    sections = rr.replay_sections(b, tmp_path, result, tag="o_")
    assert [(s.title, s.role) for s in sections] == [
        ("Provenance", "provenance"), ("Answer: commands at the logged states (open loop)", "answer")]
    assert _text(sections[0].paragraphs[0]) == ("Replay of day1.mcap (open-loop), logged controller unknown, "
                                                "parameters the paper's.")
    assert _text(sections[0].paragraphs[1]).endswith("RMS error X 0.250.")  # its number is in the report's JSON
    answer = sections[1]
    assert answer.paragraphs == (("Question: at the states the boat was in, how far would each controller's commands "
                                  "have been from the logged ones? (Open loop: no closure error, the states are the "
                                  "log's.)",),)
    (table,) = answer.tables
    assert (table.title, table.note) == ("RMS difference to the logged commands", "")
    assert table.columns == ("controller", "f1 [N]", "f2 [N]", "f3 [N]", "f4 [N]", "effort [N]", "logged effort [N]")
    assert [_row(r) for r in table.rows] == [["zeta", "2.000", "2.000", "2.000", "2.000", "60.00", "20.00"],
                                             ["mpc", "–", "–", "–", "–", "40.00", "–"]]
    assert set(b.numbers) == {f"result.runs.{n}.{k}" for n in ("zeta", "mpc")
                              for k in ("rms_diff_n.f1", "rms_diff_n.f2", "rms_diff_n.f3", "rms_diff_n.f4",
                                        "effort_n", "logged_effort_n")} | {"disturbance_rms_error.X"}
    assert b.numbers["result.runs.zeta.rms_diff_n.f4"] == 2.0 and b.numbers["result.runs.mpc.effort_n"] == 40.0
    (fig,) = answer.figures
    commands = {n: runs[n].table("thrust") for n in ("zeta", "mpc")}  # the result's order, the log not among them
    assert fig == figs.openloop_figure(runs["logged"].table("thrust"), commands, name="o_openloop.png")
    assert fig.png.count(b"line 'logged'") == 4 and fig.png.count(b"line 'zeta'") == 4
    assert answer.items == ()


def test_an_open_loop_folder_without_the_logged_run_has_no_figure(tmp_path):
    _store(tmp_path / "runs", mpc=_track(0.0, 2.0))
    result = ReplaySummary(mode="open-loop", controllers=["mpc"], runs={"mpc": {"rms_diff_n": [1.0] * 4}})
    answer = rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, result)[1]
    assert answer.figures == () and _row(answer.tables[0].rows[0])[:2] == ["mpc", "1.000"]
    _store(tmp_path / "log_only" / "runs", logged=_track(0.0, 1.0))  # the log alone: nothing to draw against it
    alone = rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path / "log_only",
                               ReplaySummary(mode="open-loop"))[1]
    assert alone.figures == () and alone.tables[0].rows == ()


def test_an_ensemble_table_without_members_is_refused_by_name(tmp_path):
    _store(tmp_path / "runs", logged=_track(0.10), closure=_track(0.12))
    pd.DataFrame({"controller": ["closure"], "mae_m": [0.1]}).to_parquet(tmp_path / "ensemble.parquet")
    with pytest.raises(RecordingError) as err:
        rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, ReplaySummary())
    assert str(err.value) == (f"ensemble table {tmp_path / 'ensemble.parquet'} lacks the column(s) member; was it "
                              "written by fieldkit?")


def test_a_disturbance_table_of_text_or_without_its_columns_is_refused_by_name(tmp_path):
    _store(tmp_path / "runs", logged=_track(0.10), closure=_track(0.12))
    path = tmp_path / "disturbance.parquet"
    pd.DataFrame({"X": np.ones(N), "Y": ["calm"] * N, "N": np.zeros(N)}).to_parquet(path)
    with pytest.raises(RecordingError) as err:
        rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, ReplaySummary())
    assert str(err.value) == f"disturbance table {path}: column Y must hold numbers, it holds str"
    pd.DataFrame({"X": np.ones(N)}).to_parquet(path)
    with pytest.raises(RecordingError) as err:
        rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, ReplaySummary())
    assert str(err.value) == f"disturbance table {path} lacks the column(s) Y, N; was it written by fieldkit?"



def test_a_folder_without_stored_runs_is_refused_in_full(tmp_path):
    (tmp_path / "runs" / "mpc").mkdir(parents=True)  # a run folder without its meta.json is no stored run
    with pytest.raises(RecordingError) as err:
        rr.replay_sections(ReportBuilder("t", "replay", "s"), tmp_path, ReplaySummary(controllers=["mpc"]))
    assert str(err.value) == f"{tmp_path} holds no stored runs (runs/<name>/): it is not a complete replay result"
