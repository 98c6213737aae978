"""open_recording: everything the writers write imports back; real fixtures; missing definitions; aligned tables."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from bagkit import Msgs, store, write_bag

from fieldkit.control.registry import make_controller
from fieldkit.io import Recording, open_recording, write_recording
from fieldkit.io.writers.bags import FORMATS
from fieldkit.model.frames import wrap_angle
from fieldkit.sim import get_scenario, simulate

REAL = Path(__file__).parent / "data" / "real"
JACKAL = REAL / "robot_localization_jackal_test2.bag"
TALKERS = [REAL / "rosbag2_talker_mcap", REAL / "rosbag2_talker_sqlite3"]
T0 = 1_781_510_400 * 10**9


@pytest.fixture(scope="module")
def runs() -> dict[str, Recording]:
    return {
        "calm": simulate(make_controller("baseline"), get_scenario("calm"), duration_s=5.0, seed=0),
        "paper": simulate(make_controller("baseline"), get_scenario("paper"), duration_s=5.0, seed=2),
    }


def assert_table_close(got: pd.DataFrame, want: pd.DataFrame, tol: float = 1e-6) -> None:
    assert list(got.columns)[: len(want.columns)] == list(want.columns)
    np.testing.assert_allclose(got.index.to_numpy(), want.index.to_numpy(), atol=1e-9, rtol=0)
    for c in want.columns:
        if pd.api.types.is_numeric_dtype(want[c]):
            diff = got[c].to_numpy(float) - want[c].to_numpy(float)
            if c == "psi":
                diff = wrap_angle(diff)
            assert np.nanmax(np.abs(diff)) < tol, c
            assert np.array_equal(np.isnan(got[c].to_numpy(float)), np.isnan(want[c].to_numpy(float))), c
        else:
            assert got[c].astype(str).tolist() == want[c].astype(str).tolist(), c


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("scenario", ["calm", "paper"])
def test_writer_output_imports_back(runs, tmp_path, fmt, scenario):
    rec = runs[scenario]
    imported = open_recording(write_recording(rec, tmp_path / "run", format=fmt, odom_noise=False))
    assert imported.meta["format"] == fmt
    assert imported.meta["t0_ns"] == T0
    assert set(imported.tables) == set(rec.tables)
    for role in rec.tables:
        assert_table_close(imported.table(role), rec.table(role))
    assert imported.meta["controller"] == rec.meta["controller"]
    assert not [f for f in imported.findings if f.severity != "info"]
    al = imported.aligned(10.0)
    assert al["valid"].all() and len(al) == len(rec.state)
    want = rec.to_pandas()
    for c in ("x", "y", "u", "v", "r", "f1", "f2", "f3", "f4"):
        np.testing.assert_allclose(al[c], want[c], atol=1e-6)
    np.testing.assert_allclose(wrap_angle(al["psi"].to_numpy() - want["psi"].to_numpy()), 0, atol=1e-6)
    np.testing.assert_allclose(al["reference_y"], rec.reference["y"], atol=1e-6)


def test_noisy_odometry_imports_as_noisy(runs, tmp_path):
    rec = runs["paper"]
    imported = open_recording(write_recording(rec, tmp_path / "n.mcap", format="mcap", seed=4))
    err = imported.states() - rec.states()
    assert 0.005 < np.sqrt(np.mean(err[:, 0] ** 2)) < 0.1
    assert_table_close(imported.reference, rec.reference)  # the reference is exact


def test_jackal_ros1_bag():
    rec = open_recording(JACKAL)
    assert rec.meta["format"] == "ros1"
    assert rec.meta["mapping"]["odom"]["topic"] == "/jackal_velocity_controller/odom"
    st = rec.state
    assert len(st) == 3060
    assert st.index[-1] - st.index[0] == pytest.approx(61.2, abs=0.05)
    assert len(rec.table("imu")) == 3061
    assert np.isfinite(st.to_numpy()).all()
    topics = {t["topic"]: t for t in rec.meta["topics"]}
    assert topics["/jackal_velocity_controller/odom"]["rate_hz"] == pytest.approx(50.0, rel=1e-3)
    assert topics["/imu/data"]["nominal_rate_hz"] == pytest.approx(50.0, rel=1e-3)
    rates = [f for f in rec.findings if f.kind == "rate"]
    assert {f.topic for f in rates} == {"/jackal_velocity_controller/odom", "/imu/data"}
    assert all("50.000 Hz" in f.detail for f in rates)
    al = rec.aligned(50.0)
    assert len(al) == 3060 and al["valid"].all()
    # a ground robot driving forward: surge dominates sway, heading changes smoothly
    assert np.abs(st["u"]).max() > 0.1 and np.abs(st["v"]).max() < 1e-6
    assert np.abs(np.diff(np.unwrap(st["psi"]))).max() < 0.1


@pytest.mark.parametrize("path", TALKERS, ids=lambda p: p.name)
def test_talker_bags_open(path):
    rec = open_recording(path)
    assert rec.meta["message_count"] == 20
    empty = [f for f in rec.findings if f.kind == "empty-topic"]
    assert [f.topic for f in empty] == ["/parameter_events"] and empty[0].severity == "warning"
    assert not rec.has("state")
    assert any(f.kind == "no-state" and f.severity == "error" for f in rec.findings)
    counts = {t["topic"]: t["count"] for t in rec.meta["topics"]}
    assert counts == {"/topic": 10, "/rosout": 10, "/parameter_events": 0}


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "rosbag2"])
def test_missing_definition_is_a_finding(tmp_path, ros1):
    ts = store(ros1)
    mk = Msgs(ts, ros1)
    stamps = [T0 + k * 100_000_000 for k in range(10)]
    path = tmp_path / ("nodef.bag" if ros1 else "nodef")
    if ros1:
        from rosbags.rosbag1 import Writer

        with Writer(path) as w:
            odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
            mystery = w.add_connection("/acme/thrust", "acme_msgs/msg/Thrust", msgdef="", md5sum="0" * 32)
            for k, t in enumerate(stamps):
                w.write(odom, t, ts.serialize_ros1(mk.odometry(t, k * 0.1, 0, 0, 1, 0, 0), "nav_msgs/msg/Odometry"))
                w.write(mystery, t, b"\x01\x02\x03\x04")
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
            mystery = w.add_connection("/acme/thrust", "acme_msgs/msg/Thrust", msgdef="", rihs01="RIHS01_" + "0" * 64)
            for k, t in enumerate(stamps):
                w.write(odom, t, ts.serialize_cdr(mk.odometry(t, k * 0.1, 0, 0, 1, 0, 0), "nav_msgs/msg/Odometry"))
                w.write(mystery, t, b"\x00\x01\x00\x00\x01\x02\x03\x04")
    rec = open_recording(path)
    assert len(rec.state) == 10
    assert any(f.kind == "missing_definition" and f.topic == "/acme/thrust" for f in rec.findings)
    # mapped on purpose: the role is skipped with an error finding, the rest still imports
    rec = open_recording(path, {"thrust": {"topic": "/acme/thrust"}})
    assert not rec.has("thrust") and len(rec.state) == 10
    failed = [f for f in rec.findings if f.kind == "decode-failed"]
    assert failed and failed[0].topic == "/acme/thrust" and failed[0].severity == "error"
    assert "\n" not in failed[0].detail


def test_clock_mismatch_falls_back_to_log_time(tmp_path):
    ts = store(False)
    mk = Msgs(ts, False)
    log = [T0 + k * 100_000_000 for k in range(30)]
    sim_clock = [k * 100_000_000 + 5 * 10**9 for k in range(30)]  # header stamps in "sim time"
    topics = [("/odom", "nav_msgs/msg/Odometry", [(lt, mk.odometry(st, 0.1 * k, 0, 0, 1, 0, 0))
                                                  for k, (lt, st) in enumerate(zip(log, sim_clock))]),
              ("/thrusters", "std_msgs/msg/Float64MultiArray", [(lt, mk.float64_array([k, k, 0, 0]))
                                                                for k, lt in enumerate(log)])]
    rec = open_recording(write_bag(tmp_path / "clk", ts, topics, False))
    assert any(f.kind == "clock-mismatch" and f.severity == "warning" for f in rec.findings)
    assert rec.meta["time_sources"] == {"odom": "log", "thrust": "log"}
    assert rec.meta["t0_ns"] == T0
    al = rec.aligned(10.0)
    assert al["valid"].all() and len(al) == 30
    np.testing.assert_allclose(al["f1"], np.arange(30))


def test_aligned_flags_gaps_and_unwraps(runs, tmp_path):
    rec = runs["paper"]
    st = rec.state
    holed = rec.with_tables(state=st[(st.index < 2.0) | (st.index > 3.45)])
    imported = open_recording(write_recording(holed, tmp_path / "gap.bag", format="ros1", odom_noise=False))
    al = imported.aligned(10.0)
    t = al.index.to_numpy()
    hole = (t > 1.95) & (t < 3.45)
    assert len(al) == 50 and (~al["valid"]).sum() == hole.sum() == 15
    assert al.loc[hole, ["x", "y", "psi", "u", "v", "r"]].isna().all().all()
    assert not al.loc[~hole, "x"].isna().any()
    np.testing.assert_allclose(al.loc[~hole, "x"], st.loc[(st.index < 2.0) | (st.index > 3.45), "x"], atol=1e-6)
    bridged = imported.aligned(10.0, max_gap_s=2.0)
    assert bridged["valid"].all()
    # zero-order hold of the thrust at 20 Hz; linear state in between
    al20 = imported.aligned(20.0)
    np.testing.assert_allclose(al20["f1"].iloc[1::2].to_numpy()[:30], rec.thrust["f1"].to_numpy()[:30], atol=1e-6)
    mid = 0.5 * (rec.state["x"].iloc[0] + rec.state["x"].iloc[1])
    assert al20["x"].iloc[1] == pytest.approx(mid, abs=1e-6)


def test_aligned_heading_across_pi():
    t = np.arange(6) * 1.0
    psi = wrap_angle(np.pi - 0.2 + 0.1 * t)  # crosses +π -> -π between t = 1 and t = 3
    state = pd.DataFrame({"x": t, "y": 0 * t, "psi": psi, "u": 1 + 0 * t, "v": 0 * t, "r": 0.1 + 0 * t}, index=t)
    al = Recording({"state": state}).aligned(2.0, max_gap_s=1.5)
    want = wrap_angle(np.pi - 0.2 + 0.1 * al.index.to_numpy())
    np.testing.assert_allclose(wrap_angle(al["psi"] - want), 0, atol=1e-12)
    assert np.abs(al["psi"]).min() > 2.8  # never interpolated through 0
    assert al["valid"].all()
    with pytest.raises(Exception, match="rate_hz must be a positive number"):
        Recording({"state": state}).aligned(-1.0)


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_truncated_recording_imports_what_survives(tmp_path, fmt, capsys):
    from fieldkit.cli import main

    rec = simulate(make_controller("baseline"), get_scenario("calm"), duration_s=40.0, seed=1)
    full = write_recording(rec, tmp_path / "full", format=fmt, odom_noise=False).read_bytes()
    cut = tmp_path / f"cut{'.bag' if fmt == 'ros1' else '.mcap'}"
    cut.write_bytes(full[: int(len(full) * 0.8)])  # the battery died
    got = open_recording(cut)
    n = len(got.state)
    assert 0 < n < len(rec.state)
    assert_table_close(got.state, rec.state.iloc[:n])  # a clean prefix, nothing invented
    assert any(f.kind == "truncated" and f.severity in ("warning", "error") for f in got.findings)
    assert main(["import", str(cut), "--out", str(tmp_path / "o"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rows"] == n and any(f["kind"] == "truncated" for f in summary["findings"])


def test_split_ros1_bags_import_as_one(runs, tmp_path):
    rec = runs["paper"].with_meta(t0_ns=T0)
    first = write_recording(rec.window(None, 2.45), tmp_path / "run_0.bag", format="ros1", odom_noise=False)
    second = write_recording(rec.window(2.45, None), tmp_path / "run_1.bag", format="ros1", odom_noise=False)
    got = open_recording([first, second])
    assert got.meta["paths"] == [str(first), str(second)]
    for role in ("state", "thrust", "reference", "imu"):
        assert_table_close(got.table(role), rec.table(role))


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "rosbag2"])
def test_damaged_odometry_messages_are_skipped_with_a_finding(tmp_path, ros1):
    """Two cut-short odometry payloads in a real bag: the other 48 states import, one corrupt_message finding."""
    ts = store(ros1)
    mk = Msgs(ts, ros1)
    path = tmp_path / ("bad.bag" if ros1 else "bad")
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer as w:
        odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        for k in range(50):
            t = T0 + k * 100_000_000
            data = bytes(ser(mk.odometry(t, 0.1 * k, 0, 0, 1, 0, 0), "nav_msgs/msg/Odometry"))
            w.write(odom, t, data[:50] if k in (7, 31) else data)
    rec = open_recording(path)
    state = rec.state
    assert len(state) == 48
    kept = [k for k in range(50) if k not in (7, 31)]
    np.testing.assert_allclose(state.index.to_numpy(), 0.1 * np.array(kept), atol=1e-9)
    np.testing.assert_allclose(state["y"].to_numpy(), 0.1 * np.array(kept), atol=1e-12)  # y_int = x_enu
    bad = [f for f in rec.findings if f.kind == "corrupt_message"]
    assert len(bad) == 1 and bad[0].topic == "/odom" and bad[0].severity == "warning"
    assert bad[0].detail.startswith("2 of 50 messages cannot be decoded as nav_msgs/msg/Odometry and were "
                                    f"skipped (first: message 7 at log time {T0 + 7 * 100_000_000} ns")
    rate = next(s for s in rec.meta["topics"] if s["topic"] == "/odom")
    assert rate["count"] == 48 and rate["dropouts"] == 2  # the audit sees the two holes they leave
    al = rec.aligned(10.0)
    assert len(al) == 50 and al["valid"].all()  # 0.2 s holes are bridged (limit 0.5 s)
