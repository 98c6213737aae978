"""The .rrd opens on the panels that have data, and nothing else; a run with GPS fixes is also on the globe
(Rerun's map view, ``GeoPoints``), the same way round as on the chart. Read back from the files with Rerun's
own reader, blueprint included, on the real Jackal bag and on bags written here with rosbags."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from bagkit import Msgs, store, write_bag

from fieldkit.cli import main

JACKAL = Path(__file__).parent / "data" / "real" / "robot_localization_jackal_test2.bag"
PAPER_RUN = Path(__file__).resolve().parents[1] / "recordings" / "paper_run"
T0 = 1_781_510_400 * 10**9
LAT0, LON0 = 47.3769, 8.5417


def views(rrd: Path) -> list[tuple[str, str, str]]:
    """(kind, origin, name) of every view in the .rrd's blueprint, sorted."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(rrd))
    (bp,) = reader.blueprints()
    out = []
    for chunk in reader.stream(store=bp).to_chunks():
        d = chunk.to_record_batch().to_pydict()
        if "ViewBlueprint:class_identifier" in d:
            out.append((d["ViewBlueprint:class_identifier"][0][0], d["ViewBlueprint:space_origin"][0][0],
                        d["ViewBlueprint:display_name"][0][0]))
    return sorted(out)


def entities(rrd: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {str(c.entity_path) for c in RrdReader(str(rrd)).stream().to_chunks()}


def import_and_report(capsys, bag: Path, tmp: Path) -> tuple[Path, Path]:
    for argv in (["import", bag, "--out", tmp / "imp"], ["report", tmp / "imp", "--out", tmp / "rep",
                                                         "--rrd", tmp / "run.rrd"]):
        code = main([str(a) for a in argv])
        assert code == 0, capsys.readouterr().err
    capsys.readouterr()
    return tmp / "run.rrd", tmp / "rep"


def test_a_bag_without_thrust_or_reference_opens_on_the_map_alone(capsys, tmp_path):
    """The Jackal bag (odometry and IMU, sim-time stamps 47 s after the epoch): no empty plot, no 1970 date."""
    from rerun.chunk import RrdReader

    rrd, rep = import_and_report(capsys, JACKAL, tmp_path)
    assert views(rrd) == [("2D", "map", "map (east right, north up) [m]")]
    assert not [e for e in entities(rrd) if e.startswith("/series") or e.startswith("/geo")]
    t = RrdReader(str(rrd)).stream().collect().reader(index="time_s").to_pandas()["time_s"]
    assert str(t.dtype).startswith("timedelta") and t.min().total_seconds() == pytest.approx(0.0, abs=0.01)
    assert t.max().total_seconds() == pytest.approx(61.18, abs=0.02)
    page = (rep / "report.md").read_text()
    assert "1970" not in page and "## Thrust" not in page and "## Errors" not in page
    assert "**What this recording can answer**" in page and "| identification | no | no thrust topic;" in page


def test_a_logged_run_with_everything_gets_every_plot(capsys, tmp_path):
    rrd, _ = import_and_report(capsys, PAPER_RUN, tmp_path)
    kinds = views(rrd)
    assert [v[:2] for v in kinds] == [("2D", "map"), ("TimeSeries", "series/cross_track"),
                                      ("TimeSeries", "series/disturbance"), ("TimeSeries", "series/error"),
                                      ("TimeSeries", "series/thrust")]


def _gps_bag(tmp_path: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """20 s of a boat heading north-north-east from (LAT0, LON0): NavSatFix fixes and an IMU heading."""
    ts = store(False)
    mk = Msgs(ts, False)
    t = np.arange(40) * 0.5
    north, east = 1.5 * t, 0.5 * t
    lat = LAT0 + np.degrees(north / 6_371_000.0)
    lon = LON0 + np.degrees(east / (6_371_000.0 * math.cos(math.radians(LAT0))))
    psi = math.atan2(0.5, 1.5)
    stamps = T0 + np.rint(t * 1e9).astype(np.int64)
    bag = write_bag(tmp_path / "gps", ts, [
        ("/fix", "sensor_msgs/msg/NavSatFix", [(int(k), mk.navsatfix(int(k), a, b)) for k, a, b in zip(stamps, lat, lon)]),
        ("/imu", "sensor_msgs/msg/Imu", [(int(k), mk.imu(int(k), np.pi / 2 - psi)) for k in stamps])], False)
    return bag, lat, lon


def test_a_run_with_gps_is_on_the_globe_the_same_way_round_as_on_the_chart(capsys, tmp_path):
    from rerun.chunk import RrdReader

    bag, lat, lon = _gps_bag(tmp_path)
    rrd, _ = import_and_report(capsys, bag, tmp_path)
    assert ("Map", "geo", "GPS track on the globe") in views(rrd)
    df = RrdReader(str(rrd)).stream().collect().reader(index="bag_time").to_pandas()
    fixes = np.array([np.asarray(list(v[0]), float) for v in df["/geo/logged/fix:GeoPoints:positions"].dropna()])
    np.testing.assert_allclose(fixes, np.c_[lat, lon], rtol=0, atol=1e-12)    # the fixes as recorded, in order
    assert str(df["bag_time"].min().date()) == "2026-06-15"                    # a real clock keeps its date
    track = np.asarray(list(df["/geo/logged/track:GeoLineStrings:line_strings"].dropna().iloc[0][0]))
    assert len(track) == len(lat)
    # the chart: view x is east, view y points down (north is −y); the globe: lon east, lat north
    strip = df["/map/logged/path:LineStrips2D:strips"].dropna().iloc[0]
    path = np.array([list(p) for p in np.asarray(strip[0])], float)
    view_east, view_north = path[-1, 0] - path[0, 0], -(path[-1, 1] - path[0, 1])
    assert np.sign([view_east, view_north]).tolist() == np.sign([lon[-1] - lon[0], lat[-1] - lat[0]]).tolist() \
        == [1.0, 1.0]
    audit = json.loads((tmp_path / "imp" / "audit.json").read_text())
    assert {c["name"]: c["ok"] for c in audit["capabilities"]}["identification"] is False
