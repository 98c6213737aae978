"""open_raw: format detection, channels, byte access, one-line errors (real fixtures and bags written here)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldkit.errors import RecordingError
from fieldkit.io.raw import open_raw

REAL = Path(__file__).parent / "data" / "real"
JACKAL = REAL / "robot_localization_jackal_test2.bag"
TALKERS = [REAL / "rosbag2_talker_mcap", REAL / "rosbag2_talker_sqlite3"]


def test_jackal_ros1_channels_and_times():
    src = open_raw(JACKAL)
    assert src.format == "ros1"
    chans = {c.topic: c for c in src.channels}
    assert chans["/jackal_velocity_controller/odom"].msgtype == "nav_msgs/msg/Odometry"
    assert chans["/jackal_velocity_controller/odom"].count == 3060
    assert chans["/imu/data"].msgtype == "sensor_msgs/msg/Imu"
    assert chans["/imu/data"].count == 3061
    assert all(c.encoding == "ros1" and "MSG: std_msgs/Header" in c.msgdef for c in chans.values())
    assert src.message_count == 6121
    assert (src.end_ns - src.start_ns) == pytest.approx(61.201e9, abs=1.1e6)
    raw = src.read(["/jackal_velocity_controller/odom"])
    assert list(raw) == ["/jackal_velocity_controller/odom"]
    odom = raw["/jackal_velocity_controller/odom"]
    assert len(odom.payloads) == 3060 and odom.log_time_ns.dtype == np.int64
    assert np.all(np.diff(odom.log_time_ns) >= 0)
    assert odom.log_time_ns[0] >= src.start_ns and odom.log_time_ns[-1] <= src.end_ns


@pytest.mark.parametrize("path", TALKERS + [REAL / "rosbag2_talker_mcap" / "talker.mcap",
                                            REAL / "rosbag2_talker_sqlite3" / "talker.db3"], ids=lambda p: p.name)
def test_talker_bags_open_with_empty_topic(path):
    src = open_raw(path)
    assert src.format == ("rosbag2-mcap" if "mcap" in path.name else "rosbag2-sqlite3")
    counts = {c.topic: c.count for c in src.channels}
    assert counts == {"/topic": 10, "/rosout": 10, "/parameter_events": 0}
    assert {c.msgtype for c in src.channels} == {"std_msgs/msg/String", "rcl_interfaces/msg/Log",
                                                   "rcl_interfaces/msg/ParameterEvent"}
    assert src.message_count == 20
    assert src.end_ns - src.start_ns == 4_531_096_768
    raw = src.read(["/parameter_events", "/topic"])
    assert len(raw["/parameter_events"].payloads) == 0
    assert raw["/parameter_events"].log_time_ns.shape == (0,)
    assert len(raw["/topic"].payloads) == 10
    assert b"Hello, world! 0" in bytes(raw["/topic"].payloads[0])


def test_unknown_topic_is_a_clear_error():
    src = open_raw(JACKAL)
    with pytest.raises(RecordingError, match=r"no topic '/nope'.*/imu/data"):
        src.read(["/nope"])


def _one_line(err: pytest.ExceptionInfo) -> str:
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def test_errors_for_paths_that_are_not_recordings(tmp_path):
    with pytest.raises(RecordingError) as err:
        open_raw(tmp_path / "missing.bag")
    assert "does not exist" in _one_line(err)

    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError) as err:
        open_raw(empty)
    assert "is empty" in _one_line(err)

    text = tmp_path / "notes.mcap"
    text.write_text("these are my field notes, not a recording\n")
    with pytest.raises(RecordingError) as err:
        open_raw(text)
    assert "not an MCAP file" in _one_line(err) and "notes.mcap" in str(err.value)

    text_bag = tmp_path / "notes.bag"
    text_bag.write_text("hello\n")
    with pytest.raises(RecordingError) as err:
        open_raw(text_bag)
    assert "not a ROS1 bag" in _one_line(err)

    plain = tmp_path / "plain_dir"
    plain.mkdir()
    (plain / "readme.txt").write_text("x")
    with pytest.raises(RecordingError) as err:
        open_raw(plain)
    assert "not a rosbag2 recording" in _one_line(err)

    with pytest.raises(RecordingError) as err:
        open_raw([JACKAL, REAL / "rosbag2_talker_mcap" / "talker.mcap"])
    assert "mixed formats" in _one_line(err)

    with pytest.raises(RecordingError) as err:
        open_raw([])
    _one_line(err)
