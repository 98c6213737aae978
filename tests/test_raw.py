"""open_raw: format detection, channels, byte access, one-line errors (real fixtures and bags written here)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldkit.errors import RecordingError
from fieldkit.io.readers.raw import open_raw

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
    assert (src.start_ns, src.end_ns) == (47_580_000_000, 108_781_000_000)  # first and last log time, exactly
    assert src.duration_s == 61.201
    raw = src.read(["/jackal_velocity_controller/odom"])
    assert list(raw) == ["/jackal_velocity_controller/odom"]
    odom = raw["/jackal_velocity_controller/odom"]
    assert len(odom.payloads) == 3060 and odom.log_time_ns.dtype == np.int64
    assert np.all(np.diff(odom.log_time_ns) >= 0)
    assert odom.log_time_ns[0] >= src.start_ns and odom.log_time_ns[-1] <= src.end_ns


def test_jackal_time_span_is_first_to_last_message_on_every_path(tmp_path):
    """start/end are the first and last log times (rosbags' reader reports end + 1 ns: an exclusive bound)."""
    from rosbags.rosbag1 import Reader

    with Reader(JACKAL) as reader:
        stamps = [t for _c, t, _d in reader.messages()]
        assert reader.end_time == max(stamps) + 1
    want = (min(stamps), max(stamps))
    indexed = open_raw(JACKAL)
    data = bytearray(JACKAL.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at:at + 8] = bytes(8)  # as left by a recorder that died: no index, every chunk walked
    walked_path = tmp_path / "jackal.bag.active"
    walked_path.write_bytes(bytes(data))
    walked = open_raw(walked_path)
    assert "truncated" not in {f.kind for f in indexed.findings}
    for src in (indexed, walked):
        assert (src.start_ns, src.end_ns) == want and src.duration_s == 61.201
        raw = src.read(src.topics)
        assert max(int(r.log_time_ns[-1]) for r in raw.values()) == want[1]
    from fieldkit.io import open_recording

    rec = open_recording(JACKAL)
    assert rec.meta["duration_s"] == 61.201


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
    assert "not a recording" in _one_line(err)

    with pytest.raises(RecordingError) as err:
        open_raw([JACKAL, REAL / "rosbag2_talker_mcap" / "talker.mcap"])
    assert "mixed formats" in _one_line(err)

    with pytest.raises(RecordingError) as err:
        open_raw([])
    _one_line(err)


# -- bags written here -------------------------------------------------------------------------------

from fieldkit.io.decode.topic import decode_topic  # noqa: E402
from fieldkit.io.readers.typestores import DecodeError, default_store  # noqa: E402
from tests.bags import float32_array, odom_stream, write_mcap, write_ros1, write_rosbag2  # noqa: E402


def _schema_mcap(path: Path, name: str, encoding: str, schema: bytes, msg_encoding: str, payloads: list[bytes]):
    from mcap.writer import Writer

    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(name, encoding, schema)
        cid = w.register_channel("/custom", msg_encoding, sid)
        good = w.register_schema("std_msgs/msg/Float32MultiArray", "ros2msg",
                                 default_store("cdr").generate_msgdef("std_msgs/msg/Float32MultiArray", 2)[0].encode())
        gid = w.register_channel("/thrusters", "cdr", good)
        for i, p in enumerate(payloads):
            w.add_message(cid, log_time=i, data=p, publish_time=i)
            w.add_message(gid, log_time=i, data=bytes(default_store("cdr").serialize_cdr(
                float32_array(default_store("cdr"), [i, 0, 0, 0]), "std_msgs/msg/Float32MultiArray")),
                publish_time=i)
        w.finish()
    return path


@pytest.mark.parametrize("schema", [b"", b"this is ( not a message definition"])
def test_missing_or_broken_definition_is_a_finding(tmp_path, schema):
    path = _schema_mcap(tmp_path / "x.mcap", "acme_msgs/msg/Thing", "ros2msg", schema, "cdr", [b"\x00\x01\x00\x00abcd"] * 3)
    src = open_raw(path)
    found = [f for f in src.findings if f.kind == "missing_definition"]
    assert len(found) == 1 and found[0].topic == "/custom" and "acme_msgs/msg/Thing" in found[0].detail
    raw = src.read(["/custom", "/thrusters"])
    with pytest.raises(DecodeError) as err:
        decode_topic(raw["/custom"])
    assert isinstance(err.value, RecordingError) and "\n" not in str(err.value)
    np.testing.assert_array_equal(decode_topic(raw["/thrusters"])["data"][:, 0], [0, 1, 2])


def test_unsupported_encoding_is_a_finding(tmp_path):
    path = _schema_mcap(tmp_path / "p.mcap", "acme.Thing", "protobuf", b"\x0a\x00", "protobuf", [b"\x08\x01"] * 2)
    src = open_raw(path)
    assert [f.kind for f in src.findings if f.topic == "/custom"] == ["unsupported_encoding"]
    with pytest.raises(DecodeError, match="protobuf"):
        decode_topic(src.read(["/custom"])["/custom"])


def test_custom_type_decoded_from_the_recordings_definition(tmp_path):
    """A vendor message (not in rosbags' bundle) decodes from the definition the ROS1 bag carries."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    text = "Header header\nuint16[8] channels\nstring label\nfloat32[] gains\n"
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(text, "acme_msgs/msg/Pwm"))
    cls = store.types["acme_msgs/msg/Pwm"]
    T = store.types
    msgs = [cls(T["std_msgs/msg/Header"](i, T["builtin_interfaces/msg/Time"](100 + i, 5), "base"),
                np.arange(8, dtype=np.uint16) + i, f"run{i % 3}", np.full(i % 4, 0.5, np.float32)) for i in range(100)]
    from rosbags.rosbag1 import Writer

    path = tmp_path / "pwm.bag"
    with Writer(path) as w:
        conn = w.add_connection("/pwm", "acme_msgs/msg/Pwm", typestore=store)
        for i, m in enumerate(msgs):
            w.write(conn, 10**9 + i, store.serialize_ros1(m, "acme_msgs/msg/Pwm"))
    src = open_raw(path)
    assert src.findings == ()
    cols = decode_topic(src.read(["/pwm"])["/pwm"])
    np.testing.assert_array_equal(cols["channels"], np.stack([m.channels for m in msgs]))
    assert cols["channels"].dtype == np.uint16
    assert list(cols["label"][:4]) == ["run0", "run1", "run2", "run0"]
    np.testing.assert_array_equal(cols["header.stamp"], [(100 + i) * 10**9 + 5 for i in range(100)])
    assert [len(g) for g in cols["gains"][:5]] == [0, 1, 2, 3, 0]


def test_rosbag2_sqlite_without_metadata_and_db3_alone(tmp_path):
    store = default_store("cdr")
    bag = write_rosbag2(tmp_path / "r2", [odom_stream(store, n=25)], storage="sqlite3")
    db3 = next(bag.glob("*.db3"))
    src = open_raw(db3)
    assert src.format == "rosbag2-sqlite3" and src.paths == (bag,)
    assert [(c.topic, c.count) for c in src.channels] == [("/vessel/odom", 25)]
    (bag / "metadata.yaml").unlink()
    src = open_raw(bag)
    assert [f.kind for f in src.findings] == ["missing_metadata"]
    cols = decode_topic(src.read(["/vessel/odom"])["/vessel/odom"])
    np.testing.assert_allclose(cols["pose.pose.position.x"], 0.5 * np.arange(25))
    alone = open_raw(db3)
    assert alone.format == "rosbag2-sqlite3" and alone.paths == (db3,)


def test_broken_metadata_yaml_is_a_one_line_error(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [this, is: not: right\n")
    with pytest.raises(RecordingError) as err:
        open_raw(bag)
    assert "metadata.yaml is not rosbag2 metadata" in _one_line(err)


def test_several_bare_mcap_files_and_profiles(tmp_path):
    ros1, cdr = default_store("ros1"), default_store("cdr")
    a = write_mcap(tmp_path / "a.mcap", [odom_stream(cdr, n=20, t0=10**18)], compression="lz4")
    b = write_mcap(tmp_path / "b.mcap", [odom_stream(cdr, n=20, t0=10**18 + 2 * 10**9)], compression="")
    src = open_raw([b, a])
    assert src.format == "mcap" and [(c.topic, c.count) for c in src.channels] == [("/vessel/odom", 40)]
    cols = decode_topic(src.read(["/vessel/odom"])["/vessel/odom"])
    np.testing.assert_array_equal(cols["header.stamp"], 10**18 + np.arange(40) * 10**8 + 7)
    r1 = write_mcap(tmp_path / "r1.mcap", [odom_stream(ros1, n=10)], profile="ros1")
    chan = open_raw(r1).channels[0]
    assert (chan.encoding, chan.msgtype) == ("ros1", "nav_msgs/msg/Odometry")
    r1cols = decode_topic(open_raw(r1).read(["/vessel/odom"])["/vessel/odom"])
    assert "header.seq" in r1cols and r1cols["child_frame_id"][0] == "base_link"


def test_json_channels_are_flattened(tmp_path):
    msgs = [(10**9 + i, {"header": {"stamp": {"sec": 5, "nanosec": i}, "frame_id": "gps"}, "fix": {"lat": 48.1 + i,
             "lon": 11.5}, "sats": [1, 2, i], "ok": i % 2 == 0}) for i in range(6)]
    path = write_mcap(tmp_path / "j.mcap", [("/gps", "acme/Fix", msgs)], profile="json")
    src = open_raw(path)
    assert src.channels[0].encoding == "json" and src.findings == ()
    cols = decode_topic(src.read(["/gps"])["/gps"])
    np.testing.assert_array_equal(cols["header.stamp"], 5 * 10**9 + np.arange(6))
    np.testing.assert_allclose(cols["fix.lat"], 48.1 + np.arange(6))
    assert cols["sats"].shape == (6, 3) and list(cols["ok"]) == [True, False] * 3
    assert list(cols["header.frame_id"]) == ["gps"] * 6


def test_only_requested_topics_are_read(tmp_path):
    store = default_store("ros1")
    thr = ("/vessel/thrusters", "std_msgs/msg/Float32MultiArray",
           [(10**18 + i * 10**8 + 1, float32_array(store, [i, 0, 0, 0])) for i in range(30)])
    path = write_ros1(tmp_path / "two.bag", [odom_stream(store, n=30, t0=10**18), thr], chunk_threshold=2000)
    raw = open_raw(path).read(["/vessel/thrusters"])
    assert list(raw) == ["/vessel/thrusters"] and len(raw["/vessel/thrusters"].payloads) == 30


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_rosbag2_zstd_message_compression(tmp_path, storage):
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    store = default_store("cdr")
    _topic, msgtype, msgs = odom_stream(store, n=30)
    path = tmp_path / "zbag"
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection("/vessel/odom", msgtype, typestore=store)
        for t, m in msgs:
            writer.write(conn, t, store.serialize_cdr(m, msgtype))
    cols = decode_topic(open_raw(path).read(["/vessel/odom"])["/vessel/odom"])
    np.testing.assert_allclose(cols["pose.pose.position.x"], 0.5 * np.arange(30))


def test_renamed_files_are_recognised_by_content(tmp_path):
    import shutil

    shutil.copy(JACKAL, tmp_path / "jackal_run")
    assert open_raw(tmp_path / "jackal_run").format == "ros1"
    shutil.copy(REAL / "rosbag2_talker_mcap" / "talker.mcap", tmp_path / "talker.mcap.bak")
    src = open_raw(tmp_path / "talker.mcap.bak")
    assert src.format == "mcap" and src.message_count == 20
    (tmp_path / "notes.txt").write_text("not a recording")
    with pytest.raises(RecordingError, match="content is not a ROS1 bag, MCAP or sqlite3 file"):
        open_raw(tmp_path / "notes.txt")


def test_payloads_behave_like_a_list_of_views():
    """Payloads (spans of a few buffers): indexing, iteration, take, concat and the bulk row gather."""
    from fieldkit.io.readers.payloads import Payloads, payload_rows

    rng = np.random.default_rng(3)
    bufs = [rng.integers(0, 256, 4000, dtype=np.uint8).tobytes() for _ in range(3)]
    which = rng.integers(0, 3, 400)
    lengths = rng.integers(0, 3, 400) * 4 + 8  # three message lengths
    offsets = np.array([rng.integers(0, 4000 - n) for n in lengths])
    p = Payloads(bufs, which, offsets, lengths)
    want = [bufs[w][o:o + n] for w, o, n in zip(which, offsets, lengths)]
    assert len(p) == 400 and [bytes(x) for x in p] == want and bytes(p[-1]) == want[-1]
    order = rng.permutation(400)
    assert [bytes(x) for x in p.take(order)] == [want[i] for i in order]
    assert [bytes(x) for x in p[10:20]] == want[10:20]
    both = Payloads.concat([p, Payloads.spans(bufs[0], [0, 5], [3, 3])])
    assert [bytes(x) for x in both] == want + [bufs[0][:3], bufs[0][5:8]]
    for n in (8, 12, 16):
        idx = np.flatnonzero(lengths == n)[::-1]
        m = p.rows(idx, n)
        assert m.shape == (len(idx), n) and [bytes(r) for r in m] == [want[i] for i in idx]
        assert np.array_equal(payload_rows([bytes(x) for x in p], idx, n), m)  # the list path agrees
