"""Audit: rates, dropouts, gaps, duplicates, non-monotonic stamps, NaN/Inf, clock jumps, offsets, empty topics."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from bagkit import Msgs, store, write_bag

from fieldkit.io import open_recording
from fieldkit.io.audit import AuditLimits, audit_topic, inspect_recording

T0 = 1_781_510_400 * 10**9
REAL = Path(__file__).parent / "data" / "real"


def stamps(n: int, rate: float) -> np.ndarray:
    return T0 + np.rint(np.arange(n) / rate * 1e9).astype(np.int64)


def kinds(findings) -> dict[str, object]:
    return {f.kind: f for f in findings}


def test_clean_topic_reports_only_its_rate():
    t = stamps(500, 20.0)
    st, fs = audit_topic("/a", "x/msg/Y", t, t - 3_000_000, {"v": np.zeros(500)})
    assert [f.kind for f in fs] == ["rate"] and fs[0].severity == "info"
    assert st.count == 500 and st.rate_hz == pytest.approx(20.0) and st.nominal_rate_hz == pytest.approx(20.0)
    assert st.duration_s == pytest.approx(24.95)
    assert st.header_offset_s == pytest.approx(0.003) and st.time_source == "header"
    assert (st.dropouts, st.gaps, st.duplicates, st.non_monotonic, st.clock_jumps, st.nonfinite_rows) == (0,) * 6


def test_dropouts_and_gaps():
    t = stamps(400, 20.0)
    t = np.delete(t, [50, 120, 121])  # 3 lost messages in 2 holes
    t = t[(t < T0 + 10 * 10**9) | (t > T0 + 13 * 10**9)]  # a 3 s gap
    st, fs = audit_topic("/a", "x", t)
    k = kinds(fs)
    assert st.dropouts == 3 and st.gaps == 1
    assert st.longest_hole_s == pytest.approx(3.1, abs=1e-9)
    assert k["dropout"].severity == "info" and "about 3 messages missing in 2 holes" in k["dropout"].detail
    assert k["gap"].severity == "warning" and "longest 3.10 s from t = 9.95 s" in k["gap"].detail
    st, fs = audit_topic("/b", "x", np.delete(stamps(100, 10.0), np.arange(10, 90, 3)))
    assert kinds(fs)["dropout"].severity == "warning"  # over 1 % missing


def test_duplicates_non_monotonic_and_clock_jumps():
    log = stamps(100, 10.0)
    head = log - 1_000_000
    head[20] = head[19]  # duplicate
    head[40], head[41] = head[41], head[40]  # out of order
    head[70:] += 50 * 10**9  # the sender's clock jumps 50 s forward, the recorder's does not
    st, fs = audit_topic("/a", "x", log, head)
    k = kinds(fs)
    assert st.duplicates == 1 and k["duplicate-stamps"].severity == "warning"
    assert st.non_monotonic == 1 and k["non-monotonic"].severity == "warning"
    assert st.clock_jumps == 1 and k["clock-jump"].severity == "error" and "largest 50 s" in k["clock-jump"].detail


def test_header_offset_nan_and_empty():
    log = stamps(50, 10.0)
    cols = {"pose.x": np.r_[np.nan, np.zeros(49)], "pose.covariance": np.zeros((50, 36)), "name": np.array(["a"] * 50)}
    cols["pose.covariance"][3, 7] = np.inf
    st, fs = audit_topic("/a", "x", log, log - 2 * 10**9, cols)
    k = kinds(fs)
    assert k["header-offset"].severity == "warning" and "+2.000 s" in k["header-offset"].detail
    assert st.nonfinite_rows == 2 and "pose.x, pose.covariance" in k["nonfinite"].detail
    _, fs = audit_topic("/a", "x", log, log - 200_000_000, limits=AuditLimits(offset_warn_s=5.0))
    assert kinds(fs)["header-offset"].severity == "info"
    st, fs = audit_topic("/e", "std_msgs/msg/String", np.zeros(0, np.int64))
    assert st.count == 0 and [f.kind for f in fs] == ["empty-topic"]


def test_nonfinite_counts_rows_whatever_the_sums_do():
    """The audit clears a column by its sum; huge finite values whose sum overflows, and +Inf with -Inf
    (a NaN sum), still give the exact rows and names, with no warning."""
    log = stamps(6, 10.0)
    cols = {"big": np.full(6, 1.7e308), "pm": np.r_[np.inf, -np.inf, np.zeros(4)],
            "f32": np.r_[np.full(5, 3e38), np.nan].astype(np.float32), "fine": np.ones((6, 3)),
            "strided": np.ones((6, 9))[:, ::3]}
    cols["strided"][5, 2] = np.nan  # a view's NaN
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        st, fs = audit_topic("/a", "x", log, log, cols)
    assert st.nonfinite_rows == 3
    assert kinds(fs)["nonfinite"].detail == "3 of 6 messages hold NaN/Inf (pm, f32, strided)"

def test_audit_of_a_damaged_bag(tmp_path):
    """Defects planted in a real ROS1 bag come out of open_recording's audit."""
    ts = store(True)
    mk = Msgs(ts, True)
    log = stamps(200, 20.0)
    keep = np.ones(200, bool)
    keep[[30, 31, 90]] = False  # dropouts
    keep[(log > T0 + 6 * 10**9) & (log < T0 + 8 * 10**9)] = False  # 2 s gap
    msgs = []
    for k in np.flatnonzero(keep):
        x = np.nan if k == 100 else 0.1 * k
        hdr = log[k] - (log[1] - log[0]) if k == 180 else log[k]  # repeats the previous stamp
        msgs.append((int(log[k]), mk.odometry(int(hdr), x, 0.0, 0.0, 1.0, 0.0, 0.0, seq=int(k))))
    topics = [("/odom", "nav_msgs/msg/Odometry", msgs), ("/empty", "std_msgs/msg/String", [])]
    rec = open_recording(write_bag(tmp_path / "bad.bag", ts, topics, True))
    k = {(f.kind, f.topic): f for f in rec.findings}
    # 3 lost messages, plus the stamp the duplicate should have had
    assert "about 4 messages missing in 3 holes" in k[("dropout", "/odom")].detail
    assert k[("gap", "/odom")].severity == "warning"
    assert ("duplicate-stamps", "/odom") in k
    assert k[("nonfinite", "/odom")].detail.startswith("1 of")
    assert k[("empty-topic", "/empty")].severity == "warning"
    stats = {t["topic"]: t for t in rec.meta["topics"]}
    assert stats["/odom"]["nominal_rate_hz"] == pytest.approx(20.0) and stats["/empty"]["count"] == 0
    al = rec.aligned(20.0)
    assert (~al["valid"]).sum() == 39  # the 2 s gap is flagged, not invented (the NaN sample is bridged: 0.1 s)


def test_inspect_real_fixtures():
    rep = inspect_recording(REAL / "robot_localization_jackal_test2.bag")
    assert rep["format"] == "ros1" and rep["message_count"] == 6121
    assert rep["duration_s"] == pytest.approx(61.201, abs=1e-3)
    topics = {t["name"]: t for t in rep["topics"]}
    assert topics["/jackal_velocity_controller/odom"]["count"] == 3060
    assert topics["/jackal_velocity_controller/odom"]["rate_hz"] == pytest.approx(50.0, rel=1e-4)
    assert topics["/imu/data"]["type"] == "sensor_msgs/msg/Imu"
    assert all(f["severity"] == "info" for f in rep["findings"])
