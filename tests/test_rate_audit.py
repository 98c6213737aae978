"""Rate audit that is never absurd (issue 11): bursts, multi-frame, event and latched topics, heavy dropouts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldkit.io.audit import audit_topic, dominant_interval, inspect_recording

T0 = 1_781_510_400 * 10**9
REAL = [Path(__file__).parent / "data" / "real", Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "real",
        Path("/work/shared/fixtures/real")]


def kinds(findings):
    return {f.kind: f for f in findings}


def percent(detail: str) -> float:
    return float(detail.split("(")[1].split(" %")[0])


def test_bursts_of_a_generic_topic_give_the_burst_rate_and_no_dropouts():
    bursts = T0 + np.repeat(np.arange(200) * 100_000_000, 4) + np.tile(np.arange(4) * 20_000, 200)
    st, fs = audit_topic("/points", "geometry_msgs/msg/PointStamped", bursts)
    assert st.rate_kind == "bursty" and st.nominal_rate_hz == pytest.approx(10.0)
    assert "800 messages in 200 bursts" in kinds(fs)["rate-irregular"].detail
    assert st.dropouts == 0 and "dropout" not in kinds(fs) and "duplicate-stamps" not in kinds(fs)


def test_bursts_with_a_lost_burst_count_bursts_not_messages():
    t = np.arange(300) * 100_000_000
    t = np.delete(t, [100])
    stamps = T0 + np.repeat(t, 2) + np.tile([0, 10_000], len(t))
    st, fs = audit_topic("/a", "x/msg/Y", stamps)
    assert st.nominal_rate_hz == pytest.approx(10.0)
    assert st.rate_kind == "bursty"  # two messages per 0.1 s


def test_heavy_dropouts_never_exceed_100_percent():
    rng = np.random.default_rng(11)
    t = T0 + np.arange(2000) * 10_000_000  # 100 Hz, 60 % lost at random
    kept = t[rng.uniform(size=len(t)) > 0.6]
    st, fs = audit_topic("/a", "x/msg/Y", kept)
    d = kinds(fs)["dropout"]
    assert st.nominal_rate_hz == pytest.approx(100.0) and d.severity == "warning"
    assert 55.0 < percent(d.detail) < 65.0  # of the messages expected, not of those received (150 %)


def test_dominant_interval_by_time_and_by_count():
    dt = np.array([1e-5] * 1000 + [0.1] * 50)
    assert dominant_interval(dt) == pytest.approx(0.1)  # the bursts' spacing holds the time
    assert dominant_interval(dt, by_time=False) == pytest.approx(1e-5)
    assert dominant_interval(np.zeros(3)) == 0.0


@pytest.mark.parametrize("topic, msgtype, kind", [
    ("/rosout", "rcl_interfaces/msg/Log", "event"), ("/parameter_events", "rcl_interfaces/msg/ParameterEvent", "event"),
    ("/mavros/mission/waypoints", "mavros_msgs/msg/WaypointList", "event"),
    ("/mavros/state", "mavros_msgs/msg/State", "event"), ("/tf", "tf2_msgs/msg/TFMessage", "multi-frame"),
    ("/tf_static", "tf2_msgs/msg/TFMessage", "latched"), ("/robot_description", "std_msgs/msg/String", "latched")])
def test_event_multi_frame_and_latched_topics_get_no_dropout_figure(topic, msgtype, kind):
    rng = np.random.default_rng(3)
    stamps = T0 + np.sort(rng.integers(0, 60 * 10**9, 40))
    st, fs = audit_topic(topic, msgtype, stamps)
    assert st.rate_kind == kind and st.dropouts == 0 and "dropout" not in kinds(fs)
    assert "no dropout figure" in kinds(fs)["rate-irregular"].detail


def test_irregular_topic_of_an_unknown_type():
    rng = np.random.default_rng(5)
    stamps = T0 + np.cumsum(rng.exponential(0.5e9, 200)).astype(np.int64)  # Poisson arrivals
    st, fs = audit_topic("/detections", "vision_msgs/msg/Detection2DArray", stamps)
    assert st.rate_kind in ("irregular", "bursty") and "dropout" not in kinds(fs)
    uneven = T0 + np.cumsum(rng.uniform(0.4e9, 1.6e9, 200)).astype(np.int64)  # no bursts, no grid
    st, fs = audit_topic("/detections", "vision_msgs/msg/Detection2DArray", uneven)
    assert st.rate_kind == "irregular" and "are multiples of the dominant" in kinds(fs)["rate-irregular"].detail


def test_real_fixtures_never_report_more_than_100_percent_missing():
    seen = 0
    for folder in REAL:
        if not folder.is_dir():
            continue
        for path in sorted(folder.iterdir()):
            if path.name == "README.md":
                continue
            rep = inspect_recording(path)
            seen += 1
            for f in rep["findings"]:
                if f["kind"] == "dropout":
                    assert percent(f["detail"]) <= 100.0, (path, f)
            kinds_ = {(f["kind"], f["topic"]) for f in rep["findings"]}
            if "talker" in path.name:
                assert ("rate-irregular", "/rosout") in kinds_
    assert seen >= 3
