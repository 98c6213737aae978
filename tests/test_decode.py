"""decode_topic: columns named by field path, equal to rosbags' own deserializer field by field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldkit.io.decode import decode_topic
from fieldkit.io.raw import open_raw

REAL = Path(__file__).parent / "data" / "real"
JACKAL = REAL / "robot_localization_jackal_test2.bag"


def _rosbags_messages(path: Path, topic: str) -> list:
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages(connections=conns)]


def test_jackal_odometry_columns_match_rosbags():
    src = open_raw(JACKAL)
    topic = "/jackal_velocity_controller/odom"
    cols = decode_topic(src.read([topic])[topic])
    msgs = _rosbags_messages(JACKAL, topic)
    assert len(cols["header.stamp"]) == len(msgs) == 3060
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs], dtype=np.int64)
    np.testing.assert_array_equal(cols["header.stamp"], stamps)
    assert cols["header.stamp"].dtype == np.int64
    assert set(cols["header.frame_id"]) == {m.header.frame_id for m in msgs}
    assert list(cols["child_frame_id"][:3]) == [m.child_frame_id for m in msgs[:3]]
    np.testing.assert_array_equal(cols["pose.pose.position.x"], [m.pose.pose.position.x for m in msgs])
    np.testing.assert_array_equal(cols["pose.pose.orientation.w"], [m.pose.pose.orientation.w for m in msgs])
    np.testing.assert_array_equal(cols["twist.twist.angular.z"], [m.twist.twist.angular.z for m in msgs])
    assert cols["pose.covariance"].shape == (3060, 36)
    np.testing.assert_array_equal(cols["pose.covariance"], np.stack([m.pose.covariance for m in msgs]))


@pytest.mark.parametrize("name", ["rosbag2_talker_mcap", "rosbag2_talker_sqlite3"])
def test_talker_strings_and_log(name):
    src = open_raw(REAL / name)
    raw = src.read(["/topic", "/rosout", "/parameter_events"])
    topic = decode_topic(raw["/topic"])
    assert list(topic["data"]) == [f"Hello, world! {i}" for i in range(10)]
    log = decode_topic(raw["/rosout"])
    assert list(log["level"]) == [20] * 10 and log["stamp"].dtype == np.int64
    assert log["msg"][3] == "Publishing: 'Hello, world! 3'"
    empty = decode_topic(raw["/parameter_events"])
    assert all(len(v) == 0 for v in empty.values()) and "node" in empty
