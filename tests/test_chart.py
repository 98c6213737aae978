"""One picture of the water: the same run has the same orientation — east to the right, north up — in the HTML
figure (PNG), the SVG and the Rerun map; each run has one colour in every output; the .rrd says what it is."""

from __future__ import annotations

import io
import re

import numpy as np
import pandas as pd
import pytest

from fieldkit.recording.recording import Recording
from fieldkit.report import figures as figs
from fieldkit.viz import write_rrd
from fieldkit.viz.palette import hex_to_rgb, run_style

NORTH_M, EAST_M = 10.0, 4.0


def _l_shaped_run() -> Recording:
    """North 10 m along the internal x axis, then east 4 m along y: an L whose short leg is at the top right."""
    s = np.linspace(0.0, 1.0, 101)
    x = np.r_[NORTH_M * s, np.full(100, NORTH_M)]
    y = np.r_[np.zeros(101), EAST_M * s[1:]]
    t = np.arange(len(x)) * 0.1
    psi = np.r_[np.zeros(101), np.full(100, np.pi / 2)]
    state = pd.DataFrame({"x": x, "y": y, "psi": psi, "u": 1.0, "v": 0.0, "r": 0.0}, index=pd.Index(t, name="t_s"))
    return Recording({"state": state}, {"source": "l_shape.mcap", "t0_ns": 0})


def _svg_points(svg: str, gid: str) -> np.ndarray:
    group = re.search(rf'<g id="{re.escape(gid)}">(.*?)</g>', svg, re.S)
    assert group, f"no {gid} in the SVG"
    d = re.search(r'd="([^"]+)"', group.group(1))
    assert d
    return np.array([[float(a), float(b)] for a, b in re.findall(r"(-?[\d.]+) (-?[\d.]+)", d.group(1))])


def _rrd_path(path) -> np.ndarray:
    from rerun.chunk import RrdReader

    df = RrdReader(str(path)).stream().collect().reader(index="time_s").to_pandas()
    strip = df["/map/mpc-cbf/path:LineStrips2D:strips"].dropna().iloc[0]
    return np.array([list(p) for p in np.asarray(strip[0])], float)


def _properties(path) -> dict[str, object]:
    from rerun.chunk import RrdReader

    out: dict[str, object] = {}
    for chunk in RrdReader(str(path)).stream():
        if str(chunk.entity_path).startswith("/__properties"):
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name != "RowId" and not name.startswith("rerun."):
                    value = batch.column(name).to_pylist()[0]
                    while isinstance(value, list) and len(value) == 1:
                        value = value[0]
                    out[name.split(":")[-1]] = value
    return out


def test_same_orientation_in_png_svg_and_rrd(tmp_path):
    run = {"mpc-cbf": _l_shaped_run()}
    fig = figs.trajectory_figure(run, c=None)
    # SVG: y grows downwards. East is +svg x, north is −svg y; the run ends east of and north of its start
    p = _svg_points(fig.render("svg").decode() if fig.render else "", "run-mpc-cbf")
    svg_east, svg_north = p[-1, 0] - p[0, 0], -(p[-1, 1] - p[0, 1])
    assert svg_east > 0 and svg_north > 0
    assert svg_north / svg_east == pytest.approx(NORTH_M / EAST_M, rel=0.02)      # equal aspect
    # PNG (what the HTML embeds): the run's colour forms the long leg on the left and the short leg at the top
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(fig.png)).convert("RGB")).astype(int)
    from scipy import ndimage

    mask = np.all(np.abs(img - np.array(run_style("mpc-cbf").rgb)) < 40, axis=2)
    labels, _ = ndimage.label(mask, structure=np.ones((3, 3)))
    biggest = np.argmax(np.bincount(labels.ravel())[1:]) + 1        # the path, not its legend sample
    rows, cols = np.nonzero(labels == biggest)
    top, bottom, left, right = rows.min(), rows.max(), cols.min(), cols.max()
    assert (bottom - top) / (right - left) == pytest.approx(NORTH_M / EAST_M, rel=0.1)
    lower_half = cols[rows > (top + bottom) / 2]
    assert lower_half.max() < left + 0.1 * (right - left)          # the northbound leg is at the west side
    top_rows = cols[rows < top + 0.05 * (bottom - top)]
    assert top_rows.max() > right - 0.1 * (right - left)           # the eastbound leg runs along the top
    # Rerun map: view x is east, view y points down, so north is −y; same signs and the same ratio
    rrd = write_rrd(tmp_path / "l.rrd", run, command="pytest")
    q = _rrd_path(rrd)
    rr_east, rr_north = q[-1, 0] - q[0, 0], -(q[-1, 1] - q[0, 1])
    assert np.sign([rr_east, rr_north]).tolist() == np.sign([svg_east, svg_north]).tolist() == [1.0, 1.0]
    assert (rr_east, rr_north) == pytest.approx((EAST_M, NORTH_M))


def test_the_rrd_vessel_turns_with_its_heading(tmp_path):
    """Heading east (ψ = 90°) the hull's surge axis points along the view's +x (east): a rotation, no mirror."""
    from rerun.chunk import RrdReader

    rrd = write_rrd(tmp_path / "l.rrd", {"mpc-cbf": _l_shaped_run()})
    df = RrdReader(str(rrd)).stream().collect().reader(index="time_s").to_pandas()
    aa = df["/map/mpc-cbf/vessel:Transform3D:rotation_axis_angle"].dropna()
    first, last = (np.asarray(v).ravel()[0] for v in (aa.iloc[0], aa.iloc[-1]))
    # about +z (into the view); ψ = 0 (north) is −90° (view −y is up), ψ = 90° (east) is 0
    for v, want in ((first, -np.pi / 2), (last, 0.0)):
        assert np.allclose(v["axis"], [0, 0, 1]) and v["angle"] == pytest.approx(want, abs=1e-6)
        surge = np.array([np.cos(v["angle"]), np.sin(v["angle"])])   # body x in view coordinates
        assert np.allclose(surge, [0, -1] if want < 0 else [1, 0], atol=1e-6)


def test_rrd_is_named_after_its_source_with_properties(tmp_path):
    from fieldkit import __version__

    rrd = write_rrd(tmp_path / "l.rrd", {"mpc-cbf": _l_shaped_run()}, command="fieldkit report x --rrd l.rrd")
    props = _properties(rrd)
    assert props["name"] == "l_shape.mcap"
    assert props["version"] == __version__ and props["source"] == "l_shape.mcap"
    assert props["command"] == "fieldkit report x --rrd l.rrd"


def test_one_colour_per_run_in_figures_and_rrd(tmp_path):
    """A controller keeps its colour whatever the order of the runs, in the figure and in the .rrd."""
    from rerun.chunk import RrdReader

    a, b = _l_shaped_run(), _l_shaped_run()
    for order in (("mpc", "mpc-cbf"), ("mpc-cbf", "mpc")):
        runs = {n: (a if n == "mpc" else b) for n in order}
        svg = figs.trajectory_figure(runs, c=None).render("svg").decode()  # type: ignore[misc]
        for n in order:
            group = re.search(rf'<g id="run-{n}">(.*?)</g>', svg, re.S)
            assert group and f"stroke: {run_style(n).color}" in group.group(1)
        rrd = write_rrd(tmp_path / f"{order[0]}.rrd", runs)
        df = RrdReader(str(rrd)).stream().collect().reader(index="time_s").to_pandas()
        for n in order:
            packed = int(np.asarray(df[f"/map/{n}/path:LineStrips2D:colors"].dropna().iloc[0]).ravel()[0])
            assert (packed >> 24, (packed >> 16) & 255, (packed >> 8) & 255) == hex_to_rgb(run_style(n).color)
    assert run_style("closure").dash != "-" and run_style("closure").zorder > run_style("logged").zorder


def test_sim_time_near_the_epoch_gets_a_relative_timeline(tmp_path):
    """A recording stamped in sim time (t0 a few seconds after 1970-01-01) is scrubbed in seconds, not dates."""
    from rerun.chunk import RrdReader

    def timeline(t0_ns: int):
        rec = _l_shaped_run()
        path = write_rrd(tmp_path / f"{t0_ns}.rrd", {"mpc-cbf": rec}, t0_ns=t0_ns)
        reader = RrdReader(str(path)).stream().collect()
        names = [n for n in ("bag_time", "time_s") if _has_timeline(reader, n)]
        assert len(names) == 1, names                # one timeline per recording
        return names[0], reader.reader(index=names[0]).to_pandas()[names[0]]

    name, sim = timeline(12 * 10**9)                 # /clock started 12 s after the epoch
    assert name == "time_s" and str(sim.dtype).startswith("timedelta") and sim.min().total_seconds() == 0.0
    name, wall = timeline(1_781_510_400 * 10**9)     # a real trial, 2026-06-15
    assert name == "bag_time" and str(wall.dtype).startswith("datetime64") and str(wall.min().date()) == "2026-06-15"


def _has_timeline(reader, name: str) -> bool:
    try:
        return len(reader.reader(index=name).to_pandas()) > 0
    except Exception:  # the reader refuses an index that is not a timeline of the recording
        return False


def test_report_on_a_raw_recording_says_how_to_make_a_result(tmp_path, capsys):
    from fieldkit.cli import main

    bag = tmp_path / "trial.mcap"
    bag.write_bytes(b"\x89MCAP0\r\n")
    assert main(["report", str(bag), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert "not a fieldkit result" in err and f"fieldkit import {bag} --out trial_import" in err
    assert "fieldkit replay" in err and err.count("\n") == 1
