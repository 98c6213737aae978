"""decode_topic: columns named by field path, equal to rosbags' own deserializer field by field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldkit.io.decode.topic import decode_topic
from fieldkit.io.readers.raw import open_raw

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


# -- bulk decoder == rosbags, field by field, on random messages of every bundled type ----------------

from fieldkit.io.decode.bulk import bulk_supported  # noqa: E402
from fieldkit.io.decode.topic import BULK_TYPES, decode_generic  # noqa: E402
from fieldkit.io.readers.raw import Channel, RawTopic  # noqa: E402
from fieldkit.io.readers.typestores import default_store  # noqa: E402
from tests.conftest import random_message, same_column  # noqa: E402

PACKAGES = ("std_msgs", "geometry_msgs", "sensor_msgs", "nav_msgs", "diagnostic_msgs", "builtin_interfaces",
            "shape_msgs", "trajectory_msgs", "visualization_msgs", "tf2_msgs", "rosgraph_msgs", "stereo_msgs")


def _serialize(store, msg, msgtype: str, encoding: str, little: bool = True) -> bytes:
    if encoding == "ros1":
        return bytes(store.serialize_ros1(msg, msgtype))
    return bytes(store.serialize_cdr(msg, msgtype, little_endian=little))


def _compare(raw: RawTopic) -> None:
    """decode_bulk itself (no fallback) and decode_topic (the public entry) must each equal rosbags."""
    from fieldkit.io.decode.bulk import decode_bulk

    store = default_store(raw.channel.encoding)
    got = decode_bulk(store, raw.channel.msgtype, raw.channel.encoding, raw.payloads)
    want = decode_generic(raw)  # rosbags' deserializer, message by message
    topic = decode_topic(raw)
    assert list(got) == list(want) == list(topic)
    bad = [name for name in want if not same_column(got[name], want[name])]
    assert not bad, f"{raw.channel.msgtype}: bulk columns differ from rosbags: {bad}"
    bad = [name for name in want if not same_column(topic[name], want[name])]
    assert not bad, f"{raw.channel.msgtype}: decode_topic columns differ from rosbags: {bad}"


def _raw(msgtype: str, encoding: str, payloads: list[bytes]) -> RawTopic:
    chan = Channel(topic="/t", msgtype=msgtype, encoding=encoding, msgdef="", count=len(payloads), msgdef_format="")
    return RawTopic(chan, np.arange(len(payloads), dtype=np.int64), payloads)


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
def test_bulk_equals_rosbags_on_every_bundled_type(encoding):
    store = default_store(encoding)
    rng = np.random.default_rng(7)
    types = sorted(t for t in store.fielddefs if t.split("/")[0] in PACKAGES)
    checked = 0
    for msgtype in types:
        if not bulk_supported(store, msgtype):
            continue
        msgs = [random_message(store, msgtype, rng) for _ in range(9)]
        payloads = [_serialize(store, m, msgtype, encoding) for m in msgs]
        _compare(_raw(msgtype, encoding, payloads))
        checked += 1
    assert checked > 80


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
@pytest.mark.parametrize("msgtype", sorted(BULK_TYPES))
def test_bulk_analysis_types_many_layouts(encoding, msgtype):
    """Uniform frame_ids (the fast path), varying lengths, and equal lengths with different string splits."""
    store = default_store(encoding)
    rng = np.random.default_rng(11)
    msgs = [random_message(store, msgtype, rng, max_len=2) for _ in range(40)]
    payloads = [_serialize(store, m, msgtype, encoding) for m in msgs]
    _compare(_raw(msgtype, encoding, payloads))
    same_frame = []
    for i, m in enumerate(msgs[:30]):
        if hasattr(m, "header"):
            m.header.frame_id = ["map", "ab", "odom_frame"][i // 10]
        same_frame.append(_serialize(store, m, msgtype, encoding))
    _compare(_raw(msgtype, encoding, same_frame))
    # many messages of one layout: the block (transposed) path of the bulk decoder
    many = [random_message(store, msgtype, rng, max_len=2) for _ in range(300)]
    for i, m in enumerate(many):
        if hasattr(m, "header"):
            m.header.frame_id = "map" if i < 200 else "odom"
        if hasattr(m, "child_frame_id"):
            m.child_frame_id = "base_link"
    _compare(_raw(msgtype, encoding, [_serialize(store, m, msgtype, encoding) for m in many]))


def test_bulk_equal_lengths_different_string_splits():
    store = default_store("cdr")
    rng = np.random.default_rng(3)
    payloads = []
    for frame, child in [("ab", "c"), ("a", "bc"), ("abc", ""), ("", "abc")] * 5:
        m = random_message(store, "nav_msgs/msg/Odometry", rng)
        m.header.frame_id, m.child_frame_id = frame, child
        payloads.append(_serialize(store, m, "nav_msgs/msg/Odometry", "cdr"))
    assert len({len(p) for p in payloads}) == 1
    _compare(_raw("nav_msgs/msg/Odometry", "cdr", payloads))


def test_big_endian_cdr_is_decoded():
    store = default_store("cdr")
    rng = np.random.default_rng(5)
    for msgtype in ("nav_msgs/msg/Odometry", "sensor_msgs/msg/Imu", "std_msgs/msg/Float32MultiArray"):
        msgs = [random_message(store, msgtype, rng) for _ in range(10)]
        payloads = [_serialize(store, m, msgtype, "cdr", little=(i % 3 != 0)) for i, m in enumerate(msgs)]
        assert any(p[1] == 0 for p in payloads) and any(p[1] == 1 for p in payloads)
        _compare(_raw(msgtype, "cdr", payloads))
        cols = decode_topic(_raw(msgtype, "cdr", payloads))
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs] if hasattr(msgs[0], "header") else None
        if stamps:
            np.testing.assert_array_equal(cols["header.stamp"], stamps)


def test_multiarray_data_shapes():
    store = default_store("cdr")
    cls = store.types["std_msgs/msg/Float32MultiArray"]
    layout = store.types["std_msgs/msg/MultiArrayLayout"]
    dim = store.types["std_msgs/msg/MultiArrayDimension"]
    def ser(values, dims=()):
        msg = cls(layout([dim(*d) for d in dims], 0), np.array(values, np.float32))
        return bytes(store.serialize_cdr(msg, "std_msgs/msg/Float32MultiArray"))
    four = decode_topic(_raw("std_msgs/msg/Float32MultiArray", "cdr",
                             [ser([1, 2, 3, 4]), ser([5, 6, 7, 8], [("thrusters", 4, 4)])]))
    assert four["data"].shape == (2, 4) and four["data"].dtype == np.float32
    np.testing.assert_array_equal(four["data"][1], [5, 6, 7, 8])
    assert four["layout.dim"][0] == () and four["layout.dim"][1][0]["label"] == "thrusters"
    ragged = decode_topic(_raw("std_msgs/msg/Float32MultiArray", "cdr", [ser([1, 2]), ser([1, 2, 3])]))
    assert ragged["data"].dtype == object and [len(a) for a in ragged["data"]] == [2, 3]


def test_damaged_payload_raises_decode_error():
    from fieldkit.io.readers.typestores import DecodeError

    store = default_store("cdr")
    rng = np.random.default_rng(1)
    good = [_serialize(store, random_message(store, "nav_msgs/msg/Odometry", rng), "nav_msgs/msg/Odometry", "cdr")
            for _ in range(5)]
    bad = good[:2] + [good[2][:40]] + good[3:]
    with pytest.raises(DecodeError, match="message 2 of 5"):
        decode_topic(_raw("nav_msgs/msg/Odometry", "cdr", bad))


# -- damaged payloads: skipped and counted, the valid messages kept -----------------------------------

from fieldkit.io.decode.topic import decode_valid  # noqa: E402
from fieldkit.io.readers.typestores import DecodeError  # noqa: E402


def _damage(payloads: list[bytes], encoding: str, msgtype: str) -> dict[int, bytes]:
    """Damaged copies of a few payloads: cut short, a length field running past the end, empty, garbage."""
    n = len(payloads)
    cdr = 4 if encoding == "cdr" else 0
    # header.frame_id length (after the CDR header, ROS1 seq and the stamp), or MultiArray's dim count
    at = cdr + (0 if "MultiArray" in msgtype else 8 + (4 if encoding == "ros1" else 0))
    big = bytearray(payloads[n // 3])
    big[at:at + 4] = (10**6).to_bytes(4, "little")  # a million elements: runs past the payload
    return {0: payloads[0][:-5], n // 3: bytes(big), n // 2: b"", n - 1: bytes(range(7)) * 3}


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
@pytest.mark.parametrize("msgtype", ["nav_msgs/msg/Odometry", "sensor_msgs/msg/Imu",
                                     "std_msgs/msg/Float32MultiArray"])
def test_damaged_messages_are_skipped_and_counted(encoding, msgtype):
    """First, last and two middle messages damaged (including the probes used to pick the definition)."""
    store = default_store(encoding)
    rng = np.random.default_rng(11)
    msgs = [random_message(store, msgtype, rng, max_len=2) for _ in range(300)]
    payloads = [_serialize(store, m, msgtype, encoding) for m in msgs]
    damaged = _damage(payloads, encoding, msgtype)
    for i, p in damaged.items():
        payloads[i] = p
    raw = _raw(msgtype, encoding, payloads)
    raw = RawTopic(raw.channel, 1_000 + 10 * np.arange(300, dtype=np.int64), payloads)
    got = decode_valid(raw)
    bad = sorted(damaged)
    np.testing.assert_array_equal(got.skipped, bad)
    keep = [i for i in range(300) if i not in damaged]
    np.testing.assert_array_equal(got.raw.log_time_ns, raw.log_time_ns[keep])
    want = decode_generic(_raw(msgtype, encoding, [payloads[i] for i in keep]))  # rosbags on the valid ones
    assert list(got.columns) == list(want)
    assert not [k for k in want if not same_column(got.columns[k], want[k])]
    (finding,) = got.findings
    assert (finding.severity, finding.kind, finding.topic) == ("warning", "corrupt_message", "/t")
    assert finding.detail.startswith(f"4 of 300 messages cannot be decoded as {msgtype} and were skipped "
                                     "(first: message 0 at log time 1000 ns")
    assert "the other 296 are kept" in finding.detail
    with pytest.raises(DecodeError, match="message 0 of 300"):  # the strict form names the first one
        decode_topic(raw)


def test_all_messages_damaged_is_a_decode_error():
    store = default_store("cdr")
    good = _serialize(store, random_message(store, "nav_msgs/msg/Odometry", np.random.default_rng(1)),
                      "nav_msgs/msg/Odometry", "cdr")
    with pytest.raises(DecodeError, match="messages do not match any known definition") as err:
        decode_valid(_raw("nav_msgs/msg/Odometry", "cdr", [good[:30]] * 50))
    assert "\n" not in str(err.value)


def test_damaged_json_messages_are_skipped():
    chan = Channel(topic="/j", msgtype="Thing", encoding="json", msgdef="", count=4, msgdef_format="jsonschema")
    raw = RawTopic(chan, np.array([5, 6, 7, 8]), [b'{"x": 1.5}', b'{"x": 2', b'{"x": 3.5}', b"\xff\xfe"])
    got = decode_valid(raw)
    np.testing.assert_array_equal(got.columns["x"], [1.5, 3.5])
    np.testing.assert_array_equal(got.raw.log_time_ns, [5, 7])
    assert got.findings[0].kind == "corrupt_message" and "2 of 4 messages" in got.findings[0].detail
    assert "log time 6 ns" in got.findings[0].detail
