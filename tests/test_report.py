"""Reports of every result kind: the numbers on the page are the result's, strings are escaped, writing is atomic."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pandas as pd
import pytest
import reportkit

from fieldkit.cli import main
from fieldkit.errors import ConfigError, FieldkitError, RecordingError
from fieldkit.report import build_report, render_report

PNG = b"\x89PNG\r\n\x1a\n"


def _read(files):
    return files.html.read_text(), files.markdown.read_text(), json.loads(files.json.read_text())


def _self_contained(html: str) -> None:
    assert not re.search(r"""(?:src|href)\s*=\s*["']?(?:https?:|//)""", html, re.I)
    assert "<script" not in html.lower() and "<link" not in html.lower()
    imgs = re.findall(r'<img[^>]*src="data:image/png;base64,([^"]+)"', html)
    assert imgs and all(base64.b64decode(i).startswith(PNG) for i in imgs)


def test_replay_report_shows_the_results_numbers(tmp_path):
    folder, result = reportkit.replay_folder(tmp_path)
    files = render_report(folder, tmp_path / "rep", rrd=tmp_path / "rep.rrd")
    html, md, data = _read(files)
    _self_contained(html)
    n = data["numbers"]
    assert data["kind"] == "replay"
    # headline: the replay's own closure error, difference and ensemble band, next to each other
    assert n["closure_error_m"] == result["closure_error_m"]
    assert n["differences.mpc-cbf.mae_pct"] == pytest.approx(result["differences"]["mpc-cbf"]["mae_pct"])
    assert n["differences.mpc-cbf.band95.mae_pct.lo"] == -30.0 and n["differences.mpc-cbf.band95.mae_pct.hi"] == -10.0
    assert "(95 % band -30.0 to -10.0 %)" in md and "Closure error 0.0123 m" in md
    # metrics over the result's window t >= 5 s, recomputed from the stored runs, equal a direct computation
    rec = pd.read_parquet(folder / "runs" / "mpc-cbf" / "state.parquet")
    ref = pd.read_parquet(folder / "runs" / "mpc-cbf" / "reference.parquet")
    keep = rec.index >= reportkit.T_START
    mae = np.mean(np.hypot(rec["x"][keep] - ref["x"][keep], rec["y"][keep] - ref["y"][keep]))
    assert n["runs.t5.mpc-cbf.mae_m"] == pytest.approx(mae, rel=1e-12)
    assert n["runs.t5.mpc-cbf.samples"] == int(keep.sum()) == 150
    # every figure the issue asks for, as files beside the Markdown and embedded in the HTML
    names = {p.name for p in files.figures}
    assert {"trajectory.png", "error.png", "thrust.png", "disturbance.png", "ensemble.png"} <= names
    for p in files.figures:
        assert p.read_bytes().startswith(PNG) and f"(figures/{p.name})" in md
    assert files.rrd is not None and files.rrd.stat().st_size > 0


def test_sweep_report_means_over_seeds(tmp_path):
    folder, result = reportkit.sweep_folder(tmp_path)
    data = json.loads(render_report(folder, tmp_path / "rep").json.read_text())
    n = data["numbers"]
    rows = pd.DataFrame(result["rows"])
    want = rows[(rows.controller == "mpc-cbf") & (rows.scale == 2.5)]["mae_m"].mean()
    assert n["sweep.mean.mpc-cbf.2.5.mae_m"] == pytest.approx(want)
    assert n["sweep.mean_mae_reduction_pct"] == 19.5 and n["sweep.fraction_cbf_better_pct"] == 100.0
    assert n["sweep.seeds"] == 2 and n["sweep.scales"] == 3
    titles = [s["title"] for s in data["sections"]]
    assert titles == ["Answer", "Sweep over the disturbance scale"]
    assert data["sections"][1]["figures"] == ["figures/sweep.png"]


def test_reproduce_report_has_the_paper_table(tmp_path):
    folder, result = reportkit.reproduce_folder(tmp_path)
    files = render_report(folder, tmp_path / "rep", rrd=tmp_path / "r.rrd")
    html, md, data = _read(files)
    table = data["sections"][0]["tables"][0]
    assert table["columns"] == ["quantity", "paper", "fieldkit", "min over seeds", "max over seeds", "unit"]
    assert table["rows"][0] == ["single run MAE, MPC", 0.27, 0.2018, 0.1861, 0.2191, "m"]
    assert table["rows"][1][3:5] == [None, None]  # a row without a spread (older results) shows none
    assert "| single run MAE, MPC | 0.27 | 0.20 | 0.19 | 0.22 | m |" in md
    assert "over 5 seed(s)" in md
    assert {"single_trajectory.png", "sweep.png"} <= {p.name for p in files.figures}
    assert data["numbers"]["single.t0.mpc-cbf.mae_m"] == pytest.approx(result["single"]["mpc-cbf"]["mae_m"])


def test_identify_report_intervals_next_to_the_paper(tmp_path):
    path = tmp_path / "params.toml"
    path.write_text(reportkit.IDENTIFIED_TOML)
    files = render_report(path, tmp_path / "rep")
    html, md, data = _read(files)
    n = data["numbers"]
    assert n["params.m22.value"] == 23.5 and n["params.m22.paper"] == 24.0
    assert n["params.m22.vs_paper_pct"] == pytest.approx(100 * (23.5 - 24) / 24)
    rows = {r[0]: r for r in data["sections"][0]["tables"][0]["rows"]}
    assert rows["m22"][-1] == "yes" and rows["m33"][-1] == "yes" and rows["d22"][-1] == "yes"
    assert rows["m11"][3:5] == [11.9, 12.3]
    assert n["validation.sim_mae_m"] == 0.12 and n["validation.baseline_sim_mae_m"] == 0.15
    assert "sway barely excited &lt;b&gt;" in html
    assert [p.name for p in files.figures] == ["parameters.png"]


def test_import_report_audit_worst_first_and_hostile_strings_escaped(tmp_path):
    folder = reportkit.hostile_import(tmp_path)
    audit = json.loads((folder / "audit.json").read_text())
    audit["findings"] = [{"severity": "info", "kind": "rate", "topic": "/a", "detail": "fine"},
                         {"severity": "error", "kind": "gap", "topic": "/b", "detail": "<b>bad</b>"},
                         {"severity": "warning", "kind": "offset", "topic": "/c", "detail": "meh"}]
    (folder / "audit.json").write_text(json.dumps(audit))
    files = render_report(folder, tmp_path / "rep")
    html, md, data = _read(files)
    for text in (html, md):
        assert "<script>alert(1)</script>" not in text and "<img src=x" not in text and "<b>bad" not in text
        assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text and "&lt;img src=x onerror=alert(2)&gt;" in text
    findings = data["sections"][0]["tables"][1]["rows"]
    assert [f[0] for f in findings] == ["error", "warning", "info"]
    assert data["numbers"]["audit.errors"] == 1


def test_interrupted_write_keeps_the_previous_report(tmp_path, monkeypatch):
    folder, _ = reportkit.sweep_folder(tmp_path)
    out = tmp_path / "rep"
    first = render_report(folder, out)
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    import fieldkit.report.render as render

    def boom(report):
        raise KeyboardInterrupt

    monkeypatch.setattr(render, "render_markdown", boom)
    with pytest.raises(KeyboardInterrupt):
        render_report(folder, out)
    after = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before and first.html.is_file()
    assert [p.name for p in tmp_path.iterdir() if "fieldkit-tmp" in p.name] == []


def test_errors_are_one_line(tmp_path, capsys):
    with pytest.raises(RecordingError, match="not a fieldkit result folder"):
        build_report(tmp_path)
    (tmp_path / "x.toml").write_text("[vessel]\nm11 = 12.0\n")
    with pytest.raises(RecordingError, match="no \\[sysid\\] table"):
        build_report(tmp_path / "x.toml")
    folder, _ = reportkit.sweep_folder(tmp_path)
    with pytest.raises(ConfigError, match="no trajectories"):
        render_report(folder, tmp_path / "rep", rrd=tmp_path / "x.rrd")
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not a report folder written by fieldkit"):
        render_report(folder, foreign)
    assert (foreign / "notes.txt").read_text() == "mine"
    assert main(["report", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fieldkit: error:") and "does not exist" in err[0]
    assert issubclass(RecordingError, FieldkitError)


def test_cli_report_json(tmp_path, capsys):
    folder, _ = reportkit.sweep_folder(tmp_path)
    assert main(["report", str(folder), "--out", str(tmp_path / "rep"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "sweep" and out["html"].endswith("report.html") and out["rrd"] is None


def test_open_loop_replay_report(tmp_path):
    folder = tmp_path / "openloop"
    (folder / "runs").mkdir(parents=True)
    from fieldkit.recording.store import save_recording
    from fieldkit.results.files import write_result

    logged = reportkit.sim(1, duration=5.0)
    commanded = logged.with_tables(thrust=logged.table("thrust") * 0.9)
    save_recording(logged, folder / "runs" / "logged")
    save_recording(commanded, folder / "runs" / "mpc")
    rms = np.sqrt(np.mean((0.1 * logged.table("thrust").to_numpy()) ** 2, axis=0))
    write_result(folder, "replay", {"mode": "open-loop", "source": "run.bag", "logged_controller": "mpc",
                                    "controllers": ["mpc"], "params": None, "ensemble": None, "t_start_s": 0.0,
                                    "runs": {"mpc": {"rms_diff_n": rms.tolist(), "effort_n": 9.0,
                                                     "logged_effort_n": 10.0}}})
    files = render_report(folder, tmp_path / "rep")
    data = json.loads(files.json.read_text())
    assert data["numbers"]["result.runs.mpc.rms_diff_n.f3"] == pytest.approx(rms[2])
    assert data["numbers"]["result.runs.mpc.logged_effort_n"] == 10.0
    assert [p.name for p in files.figures] == ["openloop.png"]
