"""Figures fit for a paper: 200-dpi PNG plus SVG and PDF on request, a unit on every axis, the frame named on
every disturbance plot, and an ensemble figure built from each member's difference against its closure replay."""

from __future__ import annotations

import struct
import zlib

import pandas as pd
import pytest
import reportkit

from fieldkit.cli import main
from fieldkit.report import figures as figs


def _png_dpi(data: bytes) -> float:
    """Dots per inch from the PNG's pHYs chunk (pixels per metre)."""
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    pos = 8
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind == b"pHYs":
            ppm_x, _ppm_y, unit = struct.unpack(">IIB", data[pos + 8:pos + 17])
            assert unit == 1
            return ppm_x * 0.0254
        pos += 12 + length
    raise AssertionError("no pHYs chunk")


def test_report_writes_png_svg_and_pdf(tmp_path, capsys):
    folder, _ = reportkit.replay_folder(tmp_path)
    out = tmp_path / "rep"
    assert main(["report", str(folder), "--out", str(out), "--figures", "png,svg,pdf"]) == 0
    assert "figure files" in capsys.readouterr().out
    stems = {p.stem for p in (out / "figures").iterdir()}
    assert {"trajectory", "error", "thrust", "disturbance", "ensemble"} <= stems
    for stem in stems:
        png = (out / "figures" / f"{stem}.png").read_bytes()
        assert _png_dpi(png) == pytest.approx(200, abs=0.5)
        width_px = struct.unpack(">I", png[16:20])[0]
        assert width_px >= 1200                                       # 6 in at 200 dpi
        svg = (out / "figures" / f"{stem}.svg").read_text()
        assert svg.lstrip().startswith("<?xml") and "<svg" in svg
        pdf = (out / "figures" / f"{stem}.pdf").read_bytes()
        assert pdf.startswith(b"%PDF-") and b"%%EOF" in pdf[-64:]
    # the same figures, byte for byte, when rendered again (no dates, fixed ids): reproducible paper files
    again = tmp_path / "again"
    assert main(["report", str(folder), "--out", str(again), "--figures", "svg"]) == 0
    assert (again / "figures" / "trajectory.svg").read_bytes() == (out / "figures" / "trajectory.svg").read_bytes()
    assert not (again / "figures" / "trajectory.pdf").exists() and (again / "figures" / "trajectory.png").exists()


def test_an_unknown_figure_format_is_one_line_and_exit_2(tmp_path, capsys):
    folder, _ = reportkit.replay_folder(tmp_path)
    assert main(["report", str(folder), "--out", str(tmp_path / "rep"), "--figures", "png,tiff"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--figures 'png,tiff'" in err and "png, svg, pdf" in err
    assert not (tmp_path / "rep").exists()


def test_every_axis_names_its_unit():
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.subplots()
    ax.set_xlabel("t [s]")
    figs.check_units(fig)
    ax.set_ylabel("position error")
    with pytest.raises(ValueError, match="names no unit"):
        figs.check_units(fig)


def test_disturbance_plots_name_their_frame():
    assert figs.disturbance_labels("body frame (logged ground truth)") == ("X surge [N]", "Y sway [N]", "N yaw [N·m]")
    assert figs.disturbance_labels("inertial frame (reconstructed)") == ("X north [N]", "Y east [N]", "N yaw [N·m]")


def test_ensemble_figure_uses_each_members_difference_to_its_own_closure():
    rows = []
    for m in range(4):
        rows.append({"member": m, "controller": "mpc", "mae_m": 0.2, "effort_n": 50.0, "failed_solves": 0})
        rows.append({"member": m, "controller": "mpc-cbf", "mae_m": 0.18 + 0.001 * m, "effort_n": 51.0 + m,
                     "failed_solves": 1 if m == 3 else 0})
    df = pd.DataFrame(rows)
    d = figs.member_differences(df, "mpc")
    assert list(d) == ["mpc-cbf"]
    # (0.18 + 0.001 m − 0.2) / 0.2 = −10 + 0.5 m %; (51 + m − 50) / 50 = 2 + 2 m %; member 3 failed: left out
    assert d["mpc-cbf"]["mae_pct"].tolist() == pytest.approx([-10.0, -9.5, -9.0])
    assert d["mpc-cbf"]["effort_pct"].tolist() == pytest.approx([2.0, 4.0, 6.0])
    fig = figs.ensemble_figure(df, baseline="mpc", differences={"mpc-cbf": {
        "mae_pct": -9.6, "effort_pct": 3.0, "band95": {"mae_pct": [-10.0, -9.0], "effort_pct": [2.0, 6.0]}}})
    assert fig.png.startswith(b"\x89PNG") and fig.name == "ensemble.png"
    assert zlib.crc32(fig.png) != zlib.crc32(figs.ensemble_figure(df, baseline="mpc").png)  # the band is drawn
