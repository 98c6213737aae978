"""Rerun recordings: valid .rrd files (rerun rrd verify), the expected entities and rows on time_s read back with
Rerun's own reader, thrusters where the thrust matrix puts them, and fieldkit view without a display."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import reportkit

from fieldkit.errors import ConfigError
from fieldkit.model.dynamics import thrust_matrix
from fieldkit.model.params import VesselParams
from fieldkit.viz import write_rrd
from fieldkit.viz.rrd import thruster_positions
from fieldkit.viz.view import open_viewer

RERUN = Path(sys.executable).with_name("rerun")


def _read(path):
    from rerun.chunk import RrdReader

    return RrdReader(str(path)).stream().collect().reader(index="time_s").to_pandas()


def test_rrd_verifies_and_reads_back(tmp_path):
    a, b = reportkit.sim(1, duration=6.0), reportkit.sim(2, duration=4.0)
    dist = a.table("disturbance")[["X", "Y", "N"]].assign(X_true=lambda d: d["X"])
    path = write_rrd(tmp_path / "runs.rrd", {"logged": a, "mpc-cbf": b}, disturbance=dist)
    assert subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True).returncode == 0
    df = _read(path)
    assert "time_s" in df and len(df) == 60            # the union of both runs' 10 Hz samples
    col = {c.split(":")[0]: c for c in df.columns}
    counts = {c: int(df[c].notna().sum()) for c in df.columns if c != "time_s"}

    def rows(entity, component):
        return counts[f"{entity}:{component}"]

    assert rows("/map/logged/vessel", "Transform3D:translation") == 60
    assert rows("/map/mpc-cbf/vessel", "Transform3D:translation") == 40
    assert rows("/map/logged/vessel/thrusters", "Arrows2D:vectors") == 60
    for f in ("f1", "f2", "f3", "f4"):
        assert rows(f"/series/thrust/logged/{f}", "Scalars:scalars") == 60
        assert rows(f"/series/thrust/mpc-cbf/{f}", "Scalars:scalars") == 40
    assert rows("/series/error/logged", "Scalars:scalars") == 60
    assert rows("/series/cross_track/mpc-cbf", "Scalars:scalars") == 40
    assert rows("/series/disturbance/Y/reconstructed", "Scalars:scalars") == 60
    assert rows("/series/disturbance/X/true", "Scalars:scalars") == 60
    for static in ("/map/reference", "/map/tube/left", "/map/tube/right", "/map/logged/path",
                   "/map/logged/vessel/hull", "/map/logged/vessel/heading"):
        assert static in col
    # the values survive: the surge thrust series equals the run's f1 at its sample times
    t = df["time_s"].dt.total_seconds().to_numpy()
    f1 = df["/series/thrust/logged/f1:Scalars:scalars"].to_numpy()
    got = np.array([np.asarray(v).ravel()[0] for v in f1[:60]], float)
    want = np.interp(t[:60], a.table("thrust").index, a.table("thrust")["f1"])
    assert np.allclose(got, want)


def test_rrd_write_is_atomic(tmp_path, monkeypatch):
    a = reportkit.sim(1, duration=2.0)
    path = write_rrd(tmp_path / "x.rrd", {"logged": a})
    before = path.read_bytes()
    import fieldkit.viz.rrd as rrd

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rrd, "log_run", boom)
    with pytest.raises(KeyboardInterrupt):
        write_rrd(path, {"logged": a})
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["x.rrd"]


def test_thrusters_sit_where_the_thrust_matrix_puts_them():
    p = VesselParams(a_d=0.5, b_d=1.1)
    B = thrust_matrix(p)
    pos = thruster_positions(p.a_d, p.b_d)
    dirs = np.array([[1, 0], [1, 0], [0, 1], [0, 1]], float)
    assert np.allclose(B[0], dirs[:, 0]) and np.allclose(B[1], dirs[:, 1])
    # yaw moment of a unit force at each position: N = x F_y - y F_x
    assert np.allclose(B[2], pos[:, 0] * dirs[:, 1] - pos[:, 1] * dirs[:, 0])


def test_view_without_a_display_says_how_to_open(tmp_path, monkeypatch):
    a = reportkit.sim(1, duration=1.0)
    path = write_rrd(tmp_path / "x.rrd", {"logged": a})
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    res = open_viewer(path)
    assert not res.spawned and f"rerun {path}" in res.message and "web viewer" in res.message
    with pytest.raises(ConfigError, match="does not exist"):
        open_viewer(tmp_path / "missing.rrd")
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(ConfigError, match="not a Rerun recording"):
        open_viewer(tmp_path / "a.txt")
